"""A Docker engine for the compose test: the one running, or one started here and stopped after.

The engine started here (``dockerd``, as root) makes no network of its own (``--bridge=none``)
and leaves the host's firewall alone (``--iptables=false``): every container of the test runs
on the host's network and talks to 127.0.0.1 only. It keeps its images in its usual data root,
so the base image and the build cache survive it for the next run.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

START_TIMEOUT_S = 60.0
STOP_TIMEOUT_S = 60.0


def engine_answers() -> bool:
    """True when ``docker info`` reaches a running engine."""
    if shutil.which("docker") is None:
        return False
    try:
        return subprocess.run(["docker", "info"], capture_output=True,
                              timeout=30).returncode == 0
    except subprocess.TimeoutExpired:
        return False


def compose_command() -> list[str] | None:
    """``docker compose`` (v2) where its plugin exists, else ``docker-compose`` (v1), else None."""
    if shutil.which("docker") is not None and subprocess.run(
            ["docker", "compose", "version"], capture_output=True, timeout=30).returncode == 0:
        return ["docker", "compose"]
    if shutil.which("docker-compose") is not None:
        return ["docker-compose"]
    return None


class NoEngine(Exception):
    """No engine runs and none can be started here; the message says why."""


@contextlib.contextmanager
def docker_engine(log: Path) -> Iterator[bool]:
    """A running engine for the block; yields True when it was started here (and is stopped at
    the end: only that one, by its process id), False when one was running already.

    Raises :class:`NoEngine` when none runs and none can be started (no client, no ``dockerd``,
    not root, or it did not answer within :data:`START_TIMEOUT_S`)."""
    if engine_answers():
        yield False
        return
    if shutil.which("docker") is None:
        raise NoEngine("no docker client on this machine (scripts/ensure-docker.sh installs it "
                       "as root)")
    dockerd = shutil.which("dockerd")
    if dockerd is None:
        raise NoEngine("no Docker engine running and no dockerd to start (scripts/"
                       "ensure-docker.sh installs docker.io as root)")
    if os.geteuid() != 0:
        raise NoEngine("no Docker engine running, and starting dockerd needs root")
    with log.open("wb") as out:
        proc = subprocess.Popen([dockerd, "--bridge=none", "--iptables=false"],
                                stdout=out, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                start_new_session=True)
    try:
        deadline = time.monotonic() + START_TIMEOUT_S
        while not engine_answers():
            if proc.poll() is not None:
                raise NoEngine(f"dockerd exited with status {proc.returncode}: "
                               f"{log.read_text(errors='replace')[-1500:]}")
            if time.monotonic() > deadline:
                raise NoEngine(f"dockerd did not answer within {START_TIMEOUT_S:g} s: "
                               f"{log.read_text(errors='replace')[-1500:]}")
            time.sleep(0.5)
        yield True
    finally:
        # SIGTERM: dockerd stops its containers and the containerd it started, then exits
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(timeout=STOP_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
