"""``avatar-server`` as the README starts it: a process serving the API, docs and page."""

from __future__ import annotations

import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from tests.conftest import CONFIG, REPO
from tests.server.conftest import dxl_settings_for, emulator_for
from tests.server.dxl_emulator import DxlBusEmulator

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


def robot_settings_file(tmp_path: Path, port: str) -> Path:
    """config/poppy-torso.toml with the bus on ``port`` and a short reply timeout."""
    text = (CONFIG / "poppy-torso.toml").read_text(encoding="utf-8")
    text = text.replace('port = "/dev/ttyUSB0"', f'port = "{port}"')
    text = text.replace("timeout_ms = 34", "timeout_ms = 25")
    # without the Pioneer base: these tests are about the servos
    text = re.sub(r"\n# The Pioneer.*?\n(?=\[server\])", "\n", text, flags=re.S)
    assert "[base]" not in text
    path = tmp_path / "robot.toml"
    path.write_text(text, encoding="utf-8")
    return path


def run_robot(path: Path) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "avatar-server"), "--settings", str(path)],
                          capture_output=True, text=True, cwd=REPO, timeout=60)


def test_robot_mode_with_missing_servos_is_one_message_listing_them(tmp_path: Path) -> None:
    # the wrist (id 55) is not on the bus, the shoulder and elbow answer
    with DxlBusEmulator(1.0, {51: "MX-28", 54: "MX-28"}) as emu:
        res = run_robot(robot_settings_file(tmp_path, emu.port))
    assert res.returncode == 2, res.stderr
    assert "Traceback" not in res.stderr
    assert (f"avatar-server: error: servos not answering on {emu.port} at 1000000 baud "
            "(protocol 1.0): wrist (id 55)") in res.stderr
    assert "shoulder" not in res.stderr and "listening" not in res.stdout


def test_robot_mode_with_a_port_that_cannot_be_opened_is_one_message(tmp_path: Path) -> None:
    port = str(tmp_path / "ttyUSB9")
    res = run_robot(robot_settings_file(tmp_path, port))
    assert res.returncode == 2 and "Traceback" not in res.stderr
    # pybullet's import prints its build time to stderr from C; the rest is one line
    lines = [x for x in res.stderr.splitlines() if not x.startswith("pybullet build time")]
    assert len(lines) == 1
    assert lines[0].startswith(f"avatar-server: error: bus.port: cannot open {port}: ")


def test_avatar_server_in_robot_mode_serves_the_emulated_arm(tmp_path: Path) -> None:
    settings = dxl_settings_for(1.0)
    with emulator_for(settings) as emu:
        port = free_port()
        proc = subprocess.Popen([str(BIN / "avatar-server"), "--settings",
                                 str(robot_settings_file(tmp_path, emu.port)), "--port",
                                 str(port), "--log-level", "warning"], cwd=REPO,
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        url = f"http://127.0.0.1:{port}/v1"
        try:
            deadline = time.monotonic() + 60
            while True:
                try:
                    health = httpx.get(url + "/health", timeout=1)
                    break
                except httpx.TransportError:
                    assert proc.poll() is None, proc.communicate()
                    assert time.monotonic() < deadline, "avatar-server did not start"
                    time.sleep(0.1)
            assert health.json()["mode"] == "robot" and health.json()["status"] == "ok"
            elbow = httpx.get(url + "/joints/elbow").json()
            assert abs(elbow["position_rad"] - 2.2) < 5e-3 and elbow["voltage_v"] == 12.0
        finally:
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
    assert proc.returncode == 0, err
    # the servos were left holding (torque on), not limp
    assert emu.register(54, 24, 1) == 1


def test_a_pioneer_port_that_cannot_be_opened_is_one_message(tmp_path: Path) -> None:
    port = str(tmp_path / "ttyUSB1")
    text = (CONFIG / "virtual.toml").read_text(encoding="utf-8")
    text = text.replace('[base]\nmode = "virtual"', f'[base]\nmode = "pioneer"\nport = "{port}"')
    path = tmp_path / "pioneer.toml"
    path.write_text(text, encoding="utf-8")
    res = run_robot(path)
    assert res.returncode == 2 and "Traceback" not in res.stderr
    lines = [x for x in res.stderr.splitlines() if not x.startswith("pybullet build time")]
    assert len(lines) == 1
    assert lines[0].startswith(f"avatar-server: error: base.port {port}: cannot open the Pioneer")
