"""Robot mode over a real server and the emulated servo bus: the goal registers hold the
ticks of the settings, torque reaches the servos, and every bus fault — a silent servo, corrupted
packets, each hardware error bit, a vanished adapter — is reported in ``GET /v1/joints`` and in
telemetry, halts the arm, makes commands answer 503 naming the joint and the error, and clears
when the servo answers again, while the server keeps answering."""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from typing import Any

import httpx
import pytest

from server.backends.dynamixel.control_tables import control_table
from tests.server.conftest import Avatar, run_robot_avatar, settle, telemetry
from tests.server.dxl_emulator import DxlBusEmulator

IDS = {"shoulder": 51, "elbow": 54, "wrist": 55}
# health once a fault has cleared: "ok", or "degraded" where the shared test machine makes the
# real-time loop run late (a state of its own, tested in test_health.py; the faults are empty)
HEALTHY = ("ok", "degraded")


@pytest.fixture
def robot(dxl_protocol: float) -> Iterator[Avatar]:
    """A real-time Avatar in robot mode on the emulated bus (poppy-torso.toml)."""
    with run_robot_avatar(dxl_protocol) as url:
        yield url


def emulator(avatar: Avatar) -> DxlBusEmulator:
    assert avatar.emulator is not None
    return avatar.emulator


def expected_ticks(avatar: Avatar, joint: str, q: float) -> int:
    """The settings' relation s = direction·(q − zero_offset), in ticks from the centre."""
    servo = getattr(avatar.settings.joints, joint).servo
    table = control_table(servo.model)
    s = servo.direction * (q - servo.zero_offset_rad)
    return table.centre_tick + round(s / table.rad_per_tick)


def wait_for(check: Callable[[], bool], timeout_s: float = 5.0, what: str = "") -> None:
    deadline = time.monotonic() + timeout_s
    while not check():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.01)


def present_ticks(emu: DxlBusEmulator, joint: str) -> int:
    reg = emu.servos[IDS[joint]].table.present_position
    return emu.register(IDS[joint], reg.address, reg.size)


def goal_ticks(emu: DxlBusEmulator, joint: str) -> int:
    reg = emu.servos[IDS[joint]].table.goal_position
    return emu.register(IDS[joint], reg.address, reg.size)


def test_goal_registers_hold_the_ticks_of_the_settings(robot: Avatar) -> None:
    emu = emulator(robot)
    targets = {"shoulder": 0.4, "elbow": 1.8, "wrist": -0.5}
    with httpx.Client(base_url=robot + "/v1") as c:
        for name, q in targets.items():
            assert c.put(f"/joints/{name}", json={"position_rad": q}).status_code == 202
            wait_for(lambda n=name: not c.get(f"/joints/{n}").json()["moving"], what=name)
        time.sleep(0.1)
        joints = {j["name"]: j for j in c.get("/joints").json()}
    for name, q in targets.items():
        assert goal_ticks(emu, name) == expected_ticks(robot, name, q), name
        assert abs(joints[name]["position_rad"] - q) < robot.tolerance_rad(name)
        assert joints[name]["voltage_v"] == 12.0 and joints[name]["temperature_c"] == 35.0
        assert joints[name]["fault"] is None and joints[name]["error"] is None
    # the elbow's servo turns the other way (direction −1, centre = straight arm): bending
    # the elbow to 1.8 rad puts its servo above the centre tick
    assert goal_ticks(emu, "elbow") > emu.servos[54].table.centre_tick


def test_torque_reaches_the_servo(robot: Avatar) -> None:
    emu = emulator(robot)
    torque = emu.servos[55].table.torque_enable.address
    assert emu.register(55, torque, 1) == 1  # switched on at start: the arm holds
    with httpx.Client(base_url=robot + "/v1") as c:
        r = c.put("/joints/wrist/torque", json={"enabled": False})
        assert r.status_code == 200 and r.json()["torque_enabled"] is False
        assert emu.register(55, torque, 1) == 0
        assert c.put("/joints/wrist", json={"position_rad": 0.0}).status_code == 409
        # a limp servo moved by hand: the reading follows, and torque on holds it there
        with emu.lock:
            emu.servos[55].position = float(expected_ticks(robot, "wrist", -0.4))
        wait_for(lambda: abs(c.get("/joints/wrist").json()["position_rad"] + 0.4) < 6e-3,
                 what="the moved wrist")
        r = c.put("/joints/wrist/torque", json={"enabled": True})
        assert r.json()["torque_enabled"] is True and emu.register(55, torque, 1) == 1
        time.sleep(0.2)
        wrist = c.get("/joints/wrist").json()
        assert abs(wrist["position_rad"] + 0.4) < 6e-3 and abs(wrist["goal_rad"] + 0.4) < 6e-3
        assert c.put("/joints/wrist", json={"position_rad": 0.0}).status_code == 202


# what each fault does to the elbow's servo (id 54), and the words of its message
FAULTS: dict[str, tuple[dict[str, Any], str]] = {
    "timeout": ({"silent": True}, "servo id 54: no status packet (timeout)"),
    "corrupt": ({"corrupt": True}, "servo id 54: corrupted status packet"),
    "overload": ({"errors": ["overload"]}, "servo id 54: overload"),
    "overheating": ({"errors": ["overheating"]}, "servo id 54: overheating"),
    "input_voltage": ({"errors": ["input_voltage"]}, "servo id 54: input_voltage"),
}


def long_move(c: httpx.Client, kind: str) -> str | None:
    """Set the arm moving for a few seconds: a trajectory for the hardware errors, a single
    joint's rotation for the others (both must be halted). The trajectory's id, if any."""
    if kind in ("timeout", "corrupt"):
        r = c.put("/joints/elbow", json={"position_rad": 1.0, "duration_s": 4.0})
        assert r.status_code == 202, r.text
        return None
    r = c.post("/arm/trajectories", json={"space": "joint", "points": [
        {"t_s": 4.0, "joints_rad": {"shoulder": 0.9, "elbow": 1.0, "wrist": 0.3}}]})
    assert r.status_code == 202, r.text
    traj: str = r.json()["id"]
    return traj


def assert_halted(emu: DxlBusEmulator) -> None:
    """No servo moves: their positions stay put (within a tick) for 0.2 s."""
    before = {n: present_ticks(emu, n) for n in IDS}
    time.sleep(0.2)
    after = {n: present_ticks(emu, n) for n in IDS}
    assert all(abs(after[n] - before[n]) <= 1 for n in IDS), (before, after)


@pytest.mark.parametrize("kind", list(FAULTS))
def test_a_bus_fault_is_reported_halts_the_arm_refuses_commands_and_recovers(
        robot: Avatar, kind: str) -> None:
    emu = emulator(robot)
    inject, message = FAULTS[kind]
    with httpx.Client(base_url=robot + "/v1", timeout=10) as c, telemetry(robot) as frames:
        traj = long_move(c, kind)
        time.sleep(0.5)
        assert c.get("/joints/elbow").json()["moving"]
        emu.set_fault(54, **inject)
        wait_for(lambda: c.get("/joints/elbow").json()["fault"] is not None, what="the fault")
        elbow = c.get("/joints/elbow").json()
        assert elbow["fault"] == message and not elbow["moving"]
        if kind not in ("timeout", "corrupt"):
            assert elbow["error"] == kind  # the decoded error bits
        health = c.get("/health").json()
        assert health["status"] == "fault" and health["faults"] == {"elbow": message}
        if traj is not None:
            status = c.get(f"/arm/trajectories/{traj}").json()
            assert status["state"] == "failed"
            assert status["reason"] == f"elbow: joint fault: {message}"
        assert_halted(emu)
        # commands: the faulted joint, another joint, the whole arm — 503 naming the elbow
        r = c.put("/joints/elbow", json={"position_rad": 2.0})
        assert r.status_code == 503 and r.json()["message"] == f"elbow: joint fault: {message}"
        r = c.put("/joints/wrist", json={"position_rad": 0.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
        assert message in r.json()["message"] and "halted" in r.json()["message"]
        r = c.post("/arm/pose", json={"hand_m": [0.2, 0.0], "alpha_rad": 0.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
        r = c.put("/joints/elbow/torque", json={"enabled": True})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
        healthy = c.get("/joints/shoulder").json()
        assert healthy["fault"] is None and healthy["voltage_v"] == 12.0
        n_faulted = len(frames)
        # the servo answers again: the fault clears, commands are obeyed
        emu.clear_faults()
        wait_for(lambda: c.get("/health").json()["status"] in HEALTHY, what="the recovery")
        assert c.get("/health").json()["faults"] == {}
        assert c.get("/joints/elbow").json()["fault"] is None
        r = c.put("/joints/elbow", json={"position_rad": 2.0, "duration_s": 0.3})
        assert r.status_code == 202, r.text
        wait_for(lambda: not c.get("/joints/elbow").json()["moving"], what="the new move")
        assert abs(settle(c, "elbow", 2.0, 2e-3) - 2.0) < 2e-3
        assert goal_ticks(emu, "elbow") == expected_ticks(robot, "elbow", 2.0)
        time.sleep(0.1)
    elbows = [f["joints"][1] for f in frames]
    assert all(e["name"] == "elbow" for e in elbows)
    seen = [e["fault"] for e in elbows]
    assert message in seen[:n_faulted], "telemetry never showed the fault"
    assert seen[-1] is None, "telemetry still shows the fault after the recovery"
    first = seen.index(message)
    assert None in seen[first:], "no healthy frame after the fault"


def test_an_unplugged_adapter_faults_every_joint_and_the_server_reconnects(
        robot: Avatar) -> None:
    emu = emulator(robot)
    with httpx.Client(base_url=robot + "/v1", timeout=10) as c, telemetry(robot) as frames:
        assert c.put("/joints/shoulder", json={"position_rad": 0.8,
                                              "duration_s": 4.0}).status_code == 202
        time.sleep(0.3)
        emu.unplug()
        wait_for(lambda: all(j["fault"] for j in c.get("/joints").json()), what="the faults")
        joints = c.get("/joints").json()
        for j in joints:
            assert j["fault"].startswith(f"servo id {IDS[j['name']]}: port {emu.port}")
            assert not j["moving"]
        # the server keeps answering while the adapter is gone
        for _ in range(5):
            assert c.get("/health").json()["status"] == "fault"
            time.sleep(0.05)
        r = c.put("/joints/wrist", json={"position_rad": 0.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "wrist"
        assert f"port {emu.port}" in r.json()["message"]
        n_faulted = len(frames)
        emu.replug()
        wait_for(lambda: c.get("/health").json()["status"] in HEALTHY, what="the reconnection")
        assert c.get("/health").json()["faults"] == {}
        assert all(j["fault"] is None for j in c.get("/joints").json())
        shoulder = c.get("/joints/shoulder").json()["position_rad"]
        assert -0.6 < shoulder < 0.8 and not math.isclose(shoulder, 0.8, abs_tol=0.05)
        assert c.put("/joints/shoulder", json={"position_rad": 0.0,
                                              "duration_s": 0.3}).status_code == 202
        wait_for(lambda: not c.get("/joints/shoulder").json()["moving"], what="the new move")
        assert abs(settle(c, "shoulder", 0.0, 2e-3)) < 2e-3
        time.sleep(0.1)
    seen = [f["joints"][0]["fault"] for f in frames]
    assert any(s and "port" in s for s in seen[:n_faulted])
    assert seen[-1] is None
