"""``avatar.control_process = true``: the control loop in a process of its own (issue 17),
over real sockets. The opt-in server must behave as the threaded one, so the threaded tests'
own bodies run against it (virtual mode, and robot mode on the emulated bus): goals reach their
targets within the limits, trajectories, streams, the stop, the watchdog, a backend fault that
never moves the arm by itself afterwards, bad input refused with 4xx. Then what only a process
has: its death (503 with the reason, a stream aborted, health ``fault``), the web side's death
(the control process halts and leaves), and no process left behind by a shutdown.

Cost: 14 servers started, each spawning its control process: ~75 s on 2 cores at load 4.7.
"""

from __future__ import annotations

import asyncio
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from protocol.settings import Settings
from server.control.process import ProcessController
from tests.server.conftest import Avatar, run_avatar, run_robot_avatar, with_avatar
from tests.server.test_arm import (
    test_emergency_stop_halts_and_refuses_motion_until_released as stop_halts,
)
from tests.server.test_arm import test_joint_trajectory_passes_its_points as trajectory_passes
from tests.server.test_joints import (
    test_rotation_at_a_speed_and_at_the_limit as rotation_at_the_limit,
)
from tests.server.test_joints import (
    test_rotation_reaches_its_target_and_telemetry_shows_the_motion as rotation_reaches,
)
from tests.server.test_render import test_render_is_bounded_in_size_and_rate as render_bounded
from tests.server.test_robot_faults import (
    test_after_a_fault_clears_the_arm_holds_where_it_is as fault_clears_holds,
)
from tests.server.test_streams import test_a_disconnected_stream_is_aborted as disconnected
from tests.server.test_streams import (
    test_silent_streaming_client_halts_the_arm_within_100_ms as silent_client_halts,
)
from tests.server.test_streams import (
    test_streamed_hand_points_are_acknowledged_and_executed as stream_executed,
)
from tests.server.test_strict_commands import (
    test_stream_points_take_strict_types_and_bounded_times as strict_stream_points,
)
from tests.server.test_validation import CASES
from tests.server.test_validation import test_bad_input_gets_its_4xx as gets_its_4xx

pytestmark = pytest.mark.slow
REPO = Path(__file__).resolve().parents[2]


def alive(pid: int) -> bool:
    """Whether a process exists and is not a zombie."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().split(") ", 1)[1][0] != "Z"
    except (FileNotFoundError, IndexError):
        return False


def control_pid(avatar: Avatar) -> int:
    controller = avatar.controller()
    assert isinstance(controller, ProcessController)  # the opt-in took effect
    assert controller.pid is not None and controller.pid != os.getpid()
    return controller.pid


@contextmanager
def process_avatar(kind: str, virtual_settings: Settings, realtime: bool = True
                   ) -> Iterator[Avatar]:
    """An Avatar whose loop is a process of its own; after it stops, that process is gone."""
    if kind == "virtual":
        settings = with_avatar(virtual_settings, control_process=True, realtime=realtime)
        with run_avatar(settings) as url:
            pid = control_pid(url)
            yield url
    else:
        with run_robot_avatar(2.0, control_process=True) as url:
            pid = control_pid(url)
            yield url
    assert not alive(pid), "the control process outlived the server"


# The threaded tests' bodies, over each backend (robot mode: protocol 2.0 only, for time)
SHARED: list[tuple[Callable[[Avatar], None], str, bool]] = [
    (rotation_reaches, "virtual", True),
    (rotation_at_the_limit, "robot", True),
    (trajectory_passes, "robot", True),
    (stop_halts, "virtual", True),
    (stream_executed, "virtual", True),
    (silent_client_halts, "virtual", True),
    (silent_client_halts, "robot", True),
    (disconnected, "virtual", True),
    (strict_stream_points, "virtual", False),
    (render_bounded, "virtual", False),
    (fault_clears_holds, "robot", True),
]


@pytest.mark.parametrize(("body", "kind", "realtime"), SHARED,
                         ids=[f"{b.__name__}-{k}" for b, k, _ in SHARED])
def test_the_process_behaves_as_the_thread(body: Callable[[Avatar], None], kind: str,
                                           realtime: bool, virtual_settings: Settings) -> None:
    with process_avatar(kind, virtual_settings, realtime) as url:
        body(url)


def test_a_read_after_a_goals_answer_sees_the_joint_moving(virtual_settings: Settings) -> None:
    """A goal's answer carries the joints moving, not a whole view (the one thing a goal
    changes of it; ``_ChildServer.answer_move``): a read right after each answer says the
    joint moves, towards the goal the answer gave, and once the motion is over the next
    ticks' views say it no longer does (the patch does not stick)."""
    with process_avatar("virtual", virtual_settings) as url, \
            httpx.Client(base_url=url + "/v1") as c:
        for i in range(40):
            target = 0.3 if i % 2 else -0.3
            r = c.put("/joints/wrist", json={"position_rad": target, "duration_s": 1.0})
            assert r.status_code == 202, r.text
            assert r.json()["target_rad"] == pytest.approx(target)
            got = c.get("/joints/wrist").json()
            assert got["moving"], (i, got)
            others = {j["name"]: j["moving"] for j in c.get("/joints").json()}
            assert others == {"shoulder": False, "elbow": False, "wrist": True}, (i, others)
        r = c.put("/joints/wrist", json={"position_rad": 0.0, "duration_s": 0.1})
        assert r.status_code == 202, r.text
        end = time.monotonic() + 3.0
        while c.get("/joints/wrist").json()["moving"] and time.monotonic() < end:
            time.sleep(0.02)
        assert not c.get("/joints/wrist").json()["moving"]
        time.sleep(0.3)  # the simulated joint settles behind its setpoint
        final = c.get("/joints/wrist").json()
        assert not final["moving"] and final["position_rad"] == pytest.approx(0.0, abs=0.02)


def test_concurrent_goals_each_get_their_own_answer(virtual_settings: Settings) -> None:
    """Goals from many connections at once, in the goals' records (several of them in one
    read, on both sides): each answer is its own goal's, and a refused one among them gets its
    422 naming the field while the others go on."""
    async def bout(url: str) -> None:
        limits = httpx.Limits(max_connections=16)
        async with httpx.AsyncClient(base_url=url + "/v1", limits=limits, timeout=30) as c:
            async def goal(i: int) -> None:
                if i % 10 == 7:  # past the wrist's limit
                    r = await c.put("/joints/wrist", json={"position_rad": 10.0 + i})
                    assert r.status_code == 422, r.text
                    assert r.json()["detail"][0]["field"] == "position_rad", r.text
                    return
                target, duration = (i % 50) / 200 - 0.125, 0.5 + (i % 7) / 10
                name = ("shoulder", "elbow", "wrist")[i % 3] if i % 3 != 1 else "wrist"
                r = await c.put(f"/joints/{name}", json={"position_rad": target + 2.2 * (
                    name == "elbow"), "duration_s": duration})
                assert r.status_code == 202, r.text
                got = r.json()
                assert got["name"] == name
                assert got["target_rad"] == pytest.approx(target + 2.2 * (name == "elbow"))
                assert got["duration_s"] == pytest.approx(duration)

            for start in range(0, 600, 100):
                await asyncio.gather(*(goal(i) for i in range(start, start + 100)))

    with process_avatar("virtual", virtual_settings) as url:
        asyncio.run(bout(url))
        assert httpx.get(url + "/v1/health").json()["status"] == "ok"


def test_bad_input_is_refused_with_4xx(virtual_settings: Settings) -> None:
    """Every case of tests/server/test_validation.py, on one server (none changes its state)."""
    settings = with_avatar(virtual_settings, control_process=True, realtime=False)
    with run_avatar(settings) as url, httpx.Client(base_url=url + "/v1", timeout=30) as c:
        for _, method, path, body, status, field, words in CASES:
            gets_its_4xx(c, method, path, body, status, field, words)
        r = c.get("/arm/trajectories/t999")
        assert r.status_code == 404 and r.json()["detail"][0]["field"] == "id"


def test_a_killed_control_process_halts_everything_and_answers_503(
        virtual_settings: Settings) -> None:
    settings = with_avatar(virtual_settings, control_process=True)
    with run_avatar(settings) as url:
        pid = control_pid(url)
        ws_url = url.replace("http://", "ws://") + "/v1/ws/trajectory"
        with httpx.Client(base_url=url + "/v1", timeout=10) as c, connect(ws_url) as ws:
            ws.send(json.dumps({"type": "start", "space": "joint"}))
            assert json.loads(ws.recv(timeout=5))["type"] == "ack"
            os.kill(pid, signal.SIGKILL)
            deadline = time.monotonic() + 5
            while c.get("/health").json()["status"] != "fault":
                assert time.monotonic() < deadline, "health never said fault"
                time.sleep(0.02)
            # the stream is aborted with the reason and closed
            aborted = json.loads(ws.recv(timeout=5))
            assert aborted["type"] == "aborted" and "control process died" in aborted["message"]
            with pytest.raises(ConnectionClosed) as closed:
                ws.recv(timeout=5)
            assert closed.value.rcvd is not None and closed.value.rcvd.code == 4000
            # every command: 503 naming the reason, never a traceback
            for r in (c.put("/joints/shoulder", json={"position_rad": 0.1}),
                      c.post("/arm/trajectories", json={"space": "joint", "points": [
                          {"t_s": 0.5, "joints_rad": {"shoulder": 0.0, "elbow": 2.2,
                                                      "wrist": 0.3}}]}),
                      c.put("/joints/elbow/torque", json={"enabled": False}),
                      c.post("/stop"), c.delete("/scene")):
                assert r.status_code == 503, (r.request.url, r.text)
                assert "control process died" in r.json()["message"], r.text
            with connect(ws_url) as ws2:
                ws2.send(json.dumps({"type": "start", "space": "joint"}))
                refused = json.loads(ws2.recv(timeout=5))
                assert refused["type"] == "error" and "control process died" in refused["message"]
            # reads still answer (the last state), and say the loop is gone
            assert c.get("/joints/shoulder").status_code == 200
            health = c.get("/health").json()
            assert health["status"] == "fault"
            assert "control process died" in health["faults"]["control"], health


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


def _children(pid: int) -> list[int]:
    with open(f"/proc/{pid}/task/{pid}/children", encoding="ascii") as f:
        return [int(p) for p in f.read().split()]


def _cmdline(pid: int) -> str:
    with open(f"/proc/{pid}/cmdline", "rb") as f:
        return f.read().replace(b"\0", b" ").decode(errors="replace")


def test_a_killed_web_server_leaves_no_control_process() -> None:
    """SIGKILL the server (no shutdown of its own): the control process sees its pipe close,
    halts the arm and leaves."""
    path = REPO / "config" / "virtual.toml"  # it ships the process
    assert "\ncontrol_process = true " in path.read_text(encoding="utf-8")
    port = _free_port()
    server = subprocess.Popen([str(Path(sys.executable).parent / "avatar-server"),
                               "--settings", str(path), "--port", str(port),
                               "--log-level", "warning"], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(f"http://127.0.0.1:{port}/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert server.poll() is None and time.monotonic() < deadline, "no server"
            time.sleep(0.1)
        control: list[Any] = [p for p in _children(server.pid)
                              if "resource_tracker" not in _cmdline(p)]
        assert len(control) == 1, [_cmdline(p) for p in _children(server.pid)]
        server.kill()
        server.wait(timeout=10)
        deadline = time.monotonic() + 15
        while alive(control[0]):
            assert time.monotonic() < deadline, "the control process outlived the server"
            time.sleep(0.05)
    finally:
        if server.poll() is None:
            server.kill()
            server.wait()
