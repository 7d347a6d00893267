"""Build the Fencing Avatar's Docker image, with or without a registry of container images.

    python scripts/build_image.py [--tag fencing-avatar:latest] [--local-base]

1. The wheelhouse: every wheel the image installs (the project's dependencies at the versions
   of the venv that runs this script, and setuptools/wheel to build the project), made by
   ``pip wheel`` and cached in ``CACHE/wheels-KEY``; KEY hashes pyproject.toml and the venv's
   ``pip freeze``, so a new dependency or version makes a new wheelhouse. It is hard-linked
   into ``build/wheels``, the folder the Dockerfile copies (the image installs offline from it).
2. The base image: ``python:3.11-slim`` from a registry by default; with ``--local-base`` (no
   registry reachable) a minimal Debian bookworm made by ``debootstrap`` from the mirror apt
   already uses, imported as ``fencing-avatar-base:bookworm-KEY`` and kept by the engine (KEY
   hashes the package list, so it is made once per machine).
3. ``docker build --network none --build-arg BASE=...``: nothing is downloaded while building.

CACHE is ``$FENCING_AVATAR_CACHE``, else /var/cache/fencing-avatar when writable (root), else
~/.cache/fencing-avatar. Progress and the time of each step go to stderr; the exit status is
non-zero, with a message, when a step fails.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
WHEELS = REPO / "build" / "wheels"
SUITE = "bookworm"
# python3-venv: the image's venv; libgomp1: numba's OpenMP threading layer (prange)
PACKAGES = ("python3", "python3-venv", "libgomp1")
# the base image's PATH and locale, as python:3.11-slim sets them (an imported root has none)
BASE_CHANGES = ("ENV PATH=/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin",
                "ENV LANG=C.UTF-8")
# what the image never needs: apt's downloaded packages and lists, documentation, locales
TRIM = ("var/cache/apt/archives", "var/lib/apt/lists", "usr/share/doc", "usr/share/man",
        "usr/share/info", "usr/share/locale")
KEEP_WHEELHOUSES = 2
LABEL = "org.fencing-avatar.image=1"


class BuildError(Exception):
    """A step failed; the message says which and why."""


def log(msg: str) -> None:
    print(f"build_image: {msg}", file=sys.stderr, flush=True)


def cache_dir() -> Path:
    env = os.environ.get("FENCING_AVATAR_CACHE")
    if env:
        return Path(env)
    system = Path("/var/cache/fencing-avatar")
    if os.access(system.parent, os.W_OK) or os.access(system, os.W_OK):
        return system
    return Path.home() / ".cache" / "fencing-avatar"


def _run(cmd: list[str], what: str, **kw: object) -> subprocess.CompletedProcess[str]:
    res = subprocess.run(cmd, capture_output=True, text=True, **kw)  # type: ignore[call-overload]
    if res.returncode != 0:
        raise BuildError(f"{what} failed (exit {res.returncode}): {cmd[0]} ...\n"
                         f"{(res.stdout + res.stderr)[-3000:]}")
    return res  # type: ignore[no-any-return]


def _digest(*parts: bytes) -> str:
    h = hashlib.sha256()
    for p in parts:
        h.update(hashlib.sha256(p).digest())
    return h.hexdigest()[:16]


def wheelhouse(cache: Path) -> Path:
    """The cached wheelhouse for this pyproject.toml and this venv's versions (made if missing)."""
    py = sys.executable
    freeze = _run([py, "-m", "pip", "freeze", "--exclude-editable"], "pip freeze").stdout
    # the project itself is installed from its source in the image, not from the wheelhouse
    constraints = "\n".join(line for line in freeze.splitlines()
                            if line and not line.lower().startswith("fencing-avatar"))
    key = _digest((REPO / "pyproject.toml").read_bytes(), constraints.encode(),
                  sys.version.encode())
    target = cache / f"wheels-{key}"
    if (target / "COMPLETE").exists():
        log(f"wheelhouse cached: {target}")
        return target
    cache.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    log(f"making the wheelhouse {target} (pip wheel; a few minutes the first time)")
    tmp = Path(tempfile.mkdtemp(prefix="wheels-tmp-", dir=cache))
    try:
        cfile = tmp / "constraints.txt"
        cfile.write_text(constraints + "\n")
        _run([py, "-m", "pip", "wheel", "--quiet", "-w", str(tmp), "-c", str(cfile),
              "setuptools>=68", "wheel", str(REPO)], "pip wheel", cwd=tmp)
        cfile.unlink()
        for own in tmp.glob("fencing_avatar-*.whl"):
            own.unlink()
        (tmp / "COMPLETE").write_text(constraints + "\n")
        if target.exists():  # a partial one from an interrupted run
            shutil.rmtree(target)
        tmp.rename(target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp)
    size = sum(f.stat().st_size for f in target.iterdir()) / 1e6
    log(f"wheelhouse made in {time.monotonic() - t0:.0f} s: {len(list(target.glob('*.whl')))} "
        f"wheels, {size:.0f} MB")
    # keep the newest few: the cache must not grow with every dependency change
    old = sorted(cache.glob("wheels-*"), key=lambda p: p.stat().st_mtime, reverse=True)
    for stale in old[KEEP_WHEELHOUSES:]:
        if stale != target and not stale.name.startswith("wheels-tmp-"):
            shutil.rmtree(stale, ignore_errors=True)
    return target


def link_wheels(source: Path) -> None:
    """``build/wheels`` as hard links to the cached wheelhouse (a copy across file systems)."""
    if WHEELS.exists():
        shutil.rmtree(WHEELS)
    WHEELS.mkdir(parents=True)
    for f in source.glob("*.whl"):
        try:
            os.link(f, WHEELS / f.name)
        except OSError:
            shutil.copy2(f, WHEELS / f.name)


def apt_mirror() -> str:
    """The Debian mirror that apt already uses (its sources), for debootstrap."""
    texts = []
    for p in [Path("/etc/apt/sources.list"), *sorted(Path("/etc/apt/sources.list.d").glob("*"))]:
        if p.is_file() and p.suffix in ("", ".list", ".sources"):
            texts.append(p.read_text(errors="replace"))
    for text in texts:
        # deb822 (URIs: ...) and one-line (deb URI suite ...) formats; not the security archive
        for uri in re.findall(r"^\s*URIs:\s*(\S+)", text, re.M) + re.findall(
                r"^\s*deb\s+(?:\[[^]]*\]\s+)?(\S+)\s+" + SUITE + r"\s", text, re.M):
            if "security" not in uri and uri.startswith(("http://", "https://", "file:/")):
                return uri
    raise BuildError("no Debian mirror found in apt's sources (/etc/apt/sources.list*)")


def image_exists(tag: str) -> bool:
    return subprocess.run(["docker", "image", "inspect", tag], capture_output=True).returncode == 0


def local_base() -> str:
    """A minimal Debian with Python 3.11 as a local image (made by debootstrap when missing)."""
    key = _digest(SUITE.encode(), " ".join(PACKAGES).encode(), " ".join(TRIM).encode(),
                  "\n".join(BASE_CHANGES).encode())
    tag = f"fencing-avatar-base:{SUITE}-{key}"
    if image_exists(tag):
        log(f"base image cached: {tag}")
        return tag
    if shutil.which("debootstrap") is None:
        raise BuildError("--local-base needs debootstrap (apt-get install debootstrap)")
    if os.geteuid() != 0:
        raise BuildError("--local-base needs root (debootstrap makes a root file system)")
    mirror = apt_mirror()
    cache = cache_dir()
    cache.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    log(f"making the base image {tag}: debootstrap {SUITE} from {mirror} (minutes)")
    root = Path(tempfile.mkdtemp(prefix="rootfs-", dir=cache))
    try:
        _run(["debootstrap", "--variant=minbase", "--include=" + ",".join(PACKAGES), SUITE,
              str(root), mirror], "debootstrap")
        for rel in TRIM:
            for child in (root / rel).glob("*"):
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child)
                else:
                    child.unlink()
        tar = subprocess.Popen(["tar", "-C", str(root), "-c", "."], stdout=subprocess.PIPE)
        changes = [a for c in BASE_CHANGES for a in ("--change", c)]
        imp = subprocess.run(["docker", "import", *changes, "-", tag], stdin=tar.stdout,
                             capture_output=True, text=True)
        assert tar.stdout is not None
        tar.stdout.close()
        if tar.wait() != 0 or imp.returncode != 0:
            raise BuildError(f"docker import failed: {imp.stderr[-2000:]}")
    finally:
        shutil.rmtree(root, ignore_errors=True)
    log(f"base image made in {time.monotonic() - t0:.0f} s")
    return tag


def build(tag: str, base: str | None, cache: Path) -> None:
    t0 = time.monotonic()
    link_wheels(wheelhouse(cache))
    args = ["docker", "build", "--network", "none", "--label", LABEL, "-t", tag]
    if base is not None:
        args += ["--build-arg", f"BASE={base}"]
    log(f"docker build -t {tag}" + (f" (base {base})" if base else ""))
    t1 = time.monotonic()
    _run([*args, str(REPO)], "docker build", env={**os.environ, "DOCKER_BUILDKIT": "0"})
    log(f"image {tag} built in {time.monotonic() - t1:.0f} s ({time.monotonic() - t0:.0f} s "
        "with the wheelhouse)")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--tag", default="fencing-avatar:latest", help="the image's name")
    p.add_argument("--local-base", action="store_true",
                   help="no registry: a Debian base made by debootstrap instead of "
                   "python:3.11-slim")
    p.add_argument("--base", help="any other base image with Python 3.11 and its venv module")
    args = p.parse_args(argv)
    if shutil.which("docker") is None:
        print("build_image: error: no docker client (apt-get install docker.io)", file=sys.stderr)
        return 1
    try:
        base = local_base() if args.local_base else args.base
        build(args.tag, base, cache_dir())
    except BuildError as err:
        print(f"build_image: error: {err}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
