"""The wheel works outside the checkout: built from the sources, installed in a fresh venv,
its ``brain`` finds the default settings and the example scenarios as package data.

The fresh venv borrows the third-party packages of this venv (a path in a ``.pth``; the
editable install of the project itself is not on it) and installs the wheel alone, so that the
test needs no network and no index. About a minute and a half on two loaded cores (the build).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

from tests.conftest import REPO

SOURCES = ("protocol", "server", "brain", "config", "pyproject.toml", "setup.py", "README.md")


def _run(*cmd: str | Path, cwd: Path) -> subprocess.CompletedProcess[str]:
    res = subprocess.run([str(c) for c in cmd], cwd=cwd, capture_output=True, text=True,
                         timeout=600)
    assert res.returncode == 0, res.stdout + res.stderr
    return res


@pytest.mark.slow
def test_the_installed_wheel_finds_its_settings_and_scenarios(tmp_path: Path) -> None:
    src = tmp_path / "src"
    src.mkdir()
    for name in SOURCES:
        p = REPO / name
        if p.is_dir():
            shutil.copytree(p, src / name, ignore=shutil.ignore_patterns("__pycache__"))
        else:
            shutil.copy2(p, src / name)
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", tmp_path / "dist", ".",
         cwd=src)
    wheel = next((tmp_path / "dist").glob("fencing_avatar-*.whl"))
    fresh = tmp_path / "fresh"
    venv.create(fresh, with_pip=False)
    py = fresh / "bin" / "python"
    site = Path(_run(py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])",
                     cwd=tmp_path).stdout.strip())
    (site / "borrowed.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    _run(sys.executable, "-m", "pip", "--python", py, "install", "--no-deps", "--no-index", "-q",
         wheel, cwd=tmp_path)
    away = tmp_path / "elsewhere"
    away.mkdir()
    where = _run(py, "-c", "import brain, protocol.settings as s; print(brain.__file__); "
                 "print(s.DEFAULT_SETTINGS)", cwd=away).stdout.split()
    assert where[0].startswith(str(fresh)), where  # the wheel's copy, not the checkout's
    assert where[1].startswith(str(fresh)) and where[1].endswith("virtual.toml"), where
    limb = json.loads(_run(fresh / "bin" / "brain", "limb", "--json", cwd=away).stdout)
    assert limb["settings"].startswith(str(fresh)) and limb["geometry_m"]["foil"] == 0.45
    example = Path(where[1]).parent / "scenarios" / "static-target.yaml"
    out = json.loads(_run(fresh / "bin" / "brain", "gcm", example, "--r", "8", "--k", "8",
                          "--json", cwd=away).stdout)
    assert out["scenario"] == "static-target" and out["attack"] > 0
