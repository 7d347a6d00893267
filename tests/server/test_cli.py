"""``avatar-server`` as the README starts it: a process serving the API, docs and page."""

from __future__ import annotations

import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx

from server.backends.dynamixel.bus import DynamixelBus
from server.backends.dynamixel.control_tables import control_table, rad_to_ticks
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


def test_beyond_loopback_without_a_token_is_one_message_and_status_2() -> None:
    env = {k: v for k, v in os.environ.items() if k != "AVATAR_TOKEN"}
    for host in ("0.0.0.0", "192.168.1.20", "::"):
        res = subprocess.run([str(BIN / "avatar-server"), "--host", host, "--check"],
                             capture_output=True, text=True, cwd=REPO, timeout=60, env=env)
        assert res.returncode == 2, res
        lines = [x for x in res.stderr.splitlines() if not x.startswith("pybullet build time")]
        assert lines == [f"avatar-server: error: --host {host} is beyond loopback: set "
                         "$AVATAR_TOKEN to the bearer token that commands must present (or "
                         "listen on 127.0.0.1)"]
    # with a token it goes on; on loopback none is needed
    res = subprocess.run([str(BIN / "avatar-server"), "--host", "0.0.0.0", "--check"],
                         capture_output=True, text=True, cwd=REPO, timeout=60,
                         env={**env, "AVATAR_TOKEN": "t0ken"})
    assert res.returncode == 0, res.stderr
    res = subprocess.run([str(BIN / "avatar-server"), "--host", "127.0.0.2", "--check"],
                         capture_output=True, text=True, cwd=REPO, timeout=60, env=env)
    assert res.returncode == 0, res.stderr


def start_server(settings_file: Path, port: int) -> subprocess.Popen[str]:
    proc = subprocess.Popen([str(BIN / "avatar-server"), "--settings", str(settings_file),
                             "--port", str(port), "--log-level", "warning"], cwd=REPO,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while True:
        try:
            httpx.get(f"http://127.0.0.1:{port}/v1/health", timeout=1)
            return proc
        except httpx.TransportError:
            assert proc.poll() is None, proc.communicate()
            assert time.monotonic() < deadline, "avatar-server did not start"
            time.sleep(0.1)


def sigterm_mid_motion(proc: subprocess.Popen[str], port: int) -> str:
    """Start a 3 s shoulder move, SIGTERM the server while it runs; the process must exit 0
    within 5 s with the halt logged and the TCP port free again. Returns stderr."""
    url = f"http://127.0.0.1:{port}/v1"
    try:
        r = httpx.put(url + "/joints/shoulder", json={"position_rad": 1.2, "duration_s": 3.0})
        assert r.status_code == 202, r.text
        time.sleep(0.4)
        assert httpx.get(url + "/joints/shoulder").json()["moving"] is True
        proc.send_signal(signal.SIGTERM)
        sent = time.monotonic()
        out, err = proc.communicate(timeout=10)
        took = time.monotonic() - sent
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 0, err
    assert took < 5.0, took
    assert "stopped while the arm moved (shoulder): the arm is halted" in err, err
    with socket.socket() as s:  # the TCP port is released
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
    return err


def test_sigterm_mid_motion_halts_the_arm_and_exits_0_virtual() -> None:
    port = free_port()
    sigterm_mid_motion(start_server(CONFIG / "virtual.toml", port), port)


def test_sigterm_mid_motion_halts_the_servos_and_releases_the_bus(tmp_path: Path) -> None:
    settings = dxl_settings_for(1.0)
    with emulator_for(settings) as emu:
        port = free_port()
        path = robot_settings_file(tmp_path, emu.port)
        sigterm_mid_motion(start_server(path, port), port)
        # the shoulder (id 51, MX-28: goal at 30, present at 36) was halted where it was, far
        # from the 1.2 rad it was heading to, and stays there
        goal, present = emu.register(51, 30, 2), emu.register(51, 36, 2)
        target = rad_to_ticks(1.2, control_table("MX-28"), 0.0, 1)
        assert abs(goal - present) <= 2, (goal, present)
        assert abs(present - target) > 50, (present, target)
        time.sleep(0.3)
        assert abs(emu.register(51, 36, 2) - present) <= 2
        # the port is free: another process opens it and finds every servo
        bus = DynamixelBus(dxl_settings_for(1.0, emu.port))
        bus.open()
        bus.close()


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
