"""The packages of the distribution (the metadata is in pyproject.toml).

``config/`` — the default settings and the example scenarios, which the user edits in the
checkout — ships in the wheel as the package ``fencing_avatar_config`` (``package_dir`` maps
it onto the folder: one copy of the files, no build step), so that an installed ``brain`` or
``avatar-server`` finds its defaults outside the checkout (:mod:`protocol.settings`,
``importlib.resources``). pyproject.toml alone cannot map a package onto a folder of another
name while also finding the others, hence this file.
"""

from setuptools import find_packages, setup

setup(
    packages=find_packages(include=["protocol*", "server*", "brain*"])
    + ["fencing_avatar_config"],
    package_dir={"fencing_avatar_config": "config"},
    package_data={"server": ["static/*"],
                  "fencing_avatar_config": ["*.toml", "scenarios/*.yaml", "scenarios/*.json"]},
)
