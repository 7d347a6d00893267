"""``avatar-server`` as the README starts it: a process serving the API, docs and page."""

from __future__ import annotations

import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.conftest import CONFIG, REPO

BIN = Path(sys.executable).parent


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def test_avatar_server_serves_the_api_docs_and_page() -> None:
    port = free_port()
    proc = subprocess.Popen([str(BIN / "avatar-server"), "--settings",
                             str(CONFIG / "virtual.toml"), "--port", str(port),
                             "--log-level", "warning"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                health = httpx.get(url + "/v1/health", timeout=1)
                break
            except httpx.TransportError:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "avatar-server did not start"
                time.sleep(0.1)
        assert health.json()["mode"] == "virtual"
        assert httpx.get(url + "/docs").status_code == 200
        paths = httpx.get(url + "/openapi.json").json()["paths"]
        for path in ("/v1/joints/{name}", "/v1/arm/trajectories", "/v1/scene", "/v1/events",
                     "/v1/render.png", "/v1/stop", "/v1/arm/pose"):
            assert path in paths, path
        assert "Fencing Avatar" in httpx.get(url + "/").text
    finally:
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    assert f"listening on http://127.0.0.1:{port}" in out


def test_bad_port_is_a_message() -> None:
    res = subprocess.run([str(BIN / "avatar-server"), "--port", "70000"], capture_output=True,
                         text=True, cwd=REPO, timeout=60)
    assert res.returncode == 2 and "--port: 70000 is not a TCP port" in res.stderr


def test_robot_mode_without_its_backend_is_a_message() -> None:
    import server.backends.dynamixel as dxl

    if hasattr(dxl, "DynamixelBackend"):
        pytest.skip("the Dynamixel backend is built: robot mode would try the serial port")
    res = subprocess.run([str(BIN / "avatar-server"), "--settings",
                          str(CONFIG / "poppy-torso.toml")], capture_output=True, text=True,
                         cwd=REPO, timeout=60)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "the Dynamixel backend is not available" in res.stderr
