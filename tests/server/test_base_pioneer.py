"""The Avatar in robot mode with a Pioneer base: servos on an emulated Dynamixel bus, the base
on the P2OS emulator (``tests/server/pioneer_emulator.py``), over a real server."""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterator

import httpx
import pytest
from websockets.sync.client import connect

from protocol.settings import BaseSettings, Settings
from server.backends.dynamixel import DynamixelBackend
from server.backends.interface import Backend
from server.base import p2os
from tests.server.conftest import Avatar, dxl_settings_for, emulator_for, run_avatar
from tests.server.pioneer_emulator import PioneerEmulator
from tests.server.test_base_virtual import wait_base


def wait_for(check: Callable[[], bool], timeout_s: float = 3.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


@pytest.fixture
def pioneer() -> Iterator[PioneerEmulator]:
    with PioneerEmulator() as emu:
        yield emu


@pytest.fixture
def robot(pioneer: PioneerEmulator) -> Iterator[Avatar]:
    with emulator_for(dxl_settings_for(1.0)) as dxl:
        settings: Settings = dxl_settings_for(1.0, dxl.port)
        base = BaseSettings(mode="pioneer", port=pioneer.port, max_speed_m_s=0.4,
                            max_accel_m_s2=0.5, sip_timeout_s=0.3, reconnect_interval_s=0.1)
        settings = settings.model_copy(update={"base": base})

        def factory(s: Settings) -> Backend:
            return DynamixelBackend(s, reconnect_interval_s=0.05)

        with run_avatar(settings, factory) as url:
            url.emulator = dxl
            yield url


@pytest.fixture
def client(robot: Avatar) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=robot + "/v1", timeout=10) as c:
        yield c


def test_opening_shakes_hands_and_sends_the_limits(client: httpx.Client,
                                                   pioneer: PioneerEmulator) -> None:
    assert pioneer.state == "open"
    assert pioneer.received(p2os.ENABLE) == [1]
    assert pioneer.received(p2os.SETV) == [400]  # mm/s
    assert pioneer.received(p2os.SETA) == [500, -500]  # mm/s²: acceleration, deceleration
    assert pioneer.bad_packets == 0
    state = client.get("/base").json()
    assert state["mode"] == "pioneer" and state["fault"] is None
    assert state["position_m"] == 0.0


def test_a_velocity_for_a_duration_sends_vel_then_stop_and_the_odometry_follows(
        client: httpx.Client, pioneer: PioneerEmulator) -> None:
    assert client.put("/base/velocity", json={"velocity_m_s": 0.2,
                                              "duration_s": 0.5}).status_code == 202
    wait_for(lambda: pioneer.received(p2os.STOP) != [], what="STOP")
    assert pioneer.received(p2os.VEL) == [200]
    wait_for(lambda: pioneer.v_mm_s == 0.0, what="the robot at rest")
    # the STOP comes 0.5 s of control time after the VEL (later in wall time on a loaded
    # machine, where the loop lags); the robot covers 0.2 m/s times that: the ramps up and
    # down at 0.5 m/s² cancel
    [t_vel], [t_stop] = pioneer.received_at(p2os.VEL), pioneer.received_at(p2os.STOP)
    # (as the emulator's thread saw them: it shares the GIL with the server, and may read a
    # command some tens of ms late). 0.28-0.40 s here was a defect: a loop late at start
    # caught up with ticks back to back, its clock ahead of the wall clock
    assert 0.45 <= t_stop - t_vel < 1.0
    assert pioneer.x_mm == pytest.approx(200.0 * (t_stop - t_vel), abs=8.0)
    wait_for(lambda: abs(client.get("/base").json()["position_m"] - pioneer.x_mm / 1000) < 2e-3,
             what="the reported odometry at the robot's")
    assert not wait_base(client)["moving"]


def test_moves_send_move_in_mm_and_the_odometry_follows(
        client: httpx.Client, pioneer: PioneerEmulator) -> None:
    client.post("/base/move", json={"distance_m": 0.15})
    wait_for(lambda: pioneer.received(p2os.MOVE) == [150], what="MOVE 150")
    wait_for(lambda: pioneer.goal_mm is None and pioneer.v_mm_s == 0.0, what="the robot at rest")
    assert pioneer.x_mm == pytest.approx(150.0, abs=1.0)
    # the SIP's integer millimetres at rest: a reading 2 mm short is a SIP from before the
    # robot stopped, and a move asked from it ends 2 mm further (the goal is where the base
    # was asked from, plus the distance; the MOVE sent is the rest from where it stands)
    wait_for(lambda: abs(client.get("/base").json()["position_m"] - 0.15) < 0.5e-3,
             what="the odometry at 0.150 m")
    r = client.post("/base/move", json={"distance_m": -0.25})  # a negative int arg (0x1B)
    assert r.status_code == 202, r.text
    wait_for(lambda: pioneer.received(p2os.MOVE) == [150, -250], what="MOVE -250")
    # the position wraps below 0 in the SIP (modulo 4096 mm): the driver unwraps it
    wait_for(lambda: abs(client.get("/base").json()["position_m"] + 0.10) < 2e-3,
             what="the odometry at -0.10 m")
    wait_for(lambda: pioneer.goal_mm is None, what="the robot at rest")
    assert pioneer.x_mm == pytest.approx(-100.0, abs=2.0)


def test_telemetry_carries_the_base(robot: Avatar, client: httpx.Client) -> None:
    client.post("/base/move", json={"distance_m": 0.05})
    with connect(robot.replace("http", "ws", 1) + "/v1/ws/telemetry") as ws:
        frame = json.loads(ws.recv(timeout=5))
    assert frame["base"]["mode"] == "pioneer"
    assert frame["base"]["limits_m"] == [-1.0, 1.0]


def test_a_silent_base_is_a_fault_that_halts_and_recovers(
        client: httpx.Client, pioneer: PioneerEmulator) -> None:
    health = client.get("/health").json()
    assert health["status"] == "ok" and health["faults"] == {}
    client.put("/base/velocity", json={"velocity_m_s": 0.2})
    wait_for(lambda: client.get("/base").json()["velocity_m_s"] > 0.05, what="moving")
    pioneer.silent = True
    wait_for(lambda: client.get("/base").json()["fault"] is not None, what="the fault")
    state = client.get("/base").json()
    assert "no SIP" in state["fault"] and state["commanded_m_s"] == 0.0
    # halted: the robot heard the STOP the server sent when the fault began
    assert pioneer.received(p2os.STOP) != []
    r = client.post("/base/move", json={"distance_m": 0.1})
    assert r.status_code == 503 and "no SIP" in r.json()["message"]
    # /v1/health reports it as it reports a servo's fault: status, and what and why
    health = client.get("/health").json()
    assert health["status"] == "fault" and list(health["faults"]) == ["base"]
    assert "no SIP" in health["faults"]["base"]
    # the arm is another device: it is not halted by the base's fault
    assert client.put("/joints/wrist", json={"position_rad": 0.1}).status_code == 202
    pioneer.silent = False
    wait_for(lambda: client.get("/base").json()["fault"] is None, what="the recovery")
    health = client.get("/health").json()
    assert health["status"] == "ok" and health["faults"] == {}
    assert pioneer.v_target == 0.0
    assert client.post("/base/move", json={"distance_m": 0.05}).status_code == 202


def test_an_unplugged_base_is_a_fault_and_it_reconnects(
        client: httpx.Client, pioneer: PioneerEmulator) -> None:
    client.post("/base/move", json={"distance_m": 0.1})
    wait_for(lambda: abs(client.get("/base").json()["position_m"] - 0.1) < 2e-3, what="0.1 m")
    pioneer.unplug()
    wait_for(lambda: "port" in (client.get("/base").json()["fault"] or ""), what="the fault")
    assert "port" in client.get("/health").json()["faults"]["base"]
    pioneer.replug()
    wait_for(lambda: client.get("/base").json()["fault"] is None, what="the reconnection")
    assert pioneer.state == "open"
    # the position stays continuous over the reconnection
    assert client.get("/base").json()["position_m"] == pytest.approx(0.1, abs=2e-3)
