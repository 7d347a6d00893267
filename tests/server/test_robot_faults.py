"""Robot mode under the faults an adversarial test found (issue 18, items 2 and 3), over a
real server and the emulated servo bus driven by the real dynamixel-sdk:

* a servo that loses torque (a power cycle, an overload alarm shutdown) is a fault — read back
  from its registers — that stays until an explicit torque on re-arms it, from where it is;
* after any fault clears, every joint holds where it *is*: nothing moves without a command.
"""

from __future__ import annotations

import time
from collections.abc import Iterator

import httpx
import pytest

from tests.server.conftest import Avatar, run_robot_avatar, settle
from tests.server.dxl_emulator import DxlBusEmulator
from tests.server.test_robot_mode import (
    HEALTHY,
    IDS,
    emulator,
    expected_ticks,
    goal_ticks,
    present_ticks,
    wait_for,
)


@pytest.fixture
def robot(dxl_protocol: float) -> Iterator[Avatar]:
    with run_robot_avatar(dxl_protocol) as url:
        yield url


def torque_register(emu: DxlBusEmulator, joint: str) -> int:
    return emu.register(IDS[joint], emu.servos[IDS[joint]].table.torque_enable.address, 1)


def place(emu: DxlBusEmulator, avatar: Avatar, joint: str, q: float) -> None:
    """The servo is moved (by hand, by its own reset): present position and goal register."""
    ticks = expected_ticks(avatar, joint, q)
    s = emu.servos[IDS[joint]]
    with emu.lock:
        s.position = float(ticks)
        s.set(s.table.goal_position.address, s.table.goal_position.size, ticks)


@pytest.mark.parametrize("attack", ["power_cycle", "overload_shutdown"])
def test_lost_torque_is_a_fault_until_an_explicit_re_arm(robot: Avatar, attack: str) -> None:
    emu = emulator(robot)
    with httpx.Client(base_url=robot + "/v1", timeout=10) as c:
        assert c.put("/joints/elbow", json={"position_rad": 1.5,
                                           "duration_s": 0.3}).status_code == 202
        wait_for(lambda: not c.get("/joints/elbow").json()["moving"], what="the first move")
        getattr(emu, attack)(IDS["elbow"])
        assert torque_register(emu, "elbow") == 0
        wait_for(lambda: c.get("/joints/elbow").json()["fault"] is not None, 3.0, "the fault")
        assert c.get("/health").json()["status"] == "fault"
        r = c.put("/joints/elbow", json={"position_rad": 2.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
        r = c.put("/joints/wrist", json={"position_rad": 0.1})
        assert r.status_code == 503  # the arm is halted while a joint is faulted
        if attack == "overload_shutdown":
            assert "overload" in c.get("/joints/elbow").json()["fault"]
            # the alarm still on: torque cannot be re-armed
            r = c.put("/joints/elbow/torque", json={"enabled": True})
            assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
            emu.clear_faults()
        # the servo answers cleanly now, and the fault stays: it is not a passing glitch
        time.sleep(0.3)
        elbow = c.get("/joints/elbow").json()
        assert elbow["torque_enabled"] is False
        assert "torque is off in the servo" in elbow["fault"], elbow
        assert c.get("/health").json()["status"] == "fault"
        assert c.put("/joints/elbow", json={"position_rad": 2.0}).status_code == 503
        # limp, it is moved by hand; the explicit re-arm holds it where it is now
        place(emu, robot, "elbow", 1.2)
        r = c.put("/joints/elbow/torque", json={"enabled": True})
        assert r.status_code == 200, r.text
        assert r.json()["torque_enabled"] is True and torque_register(emu, "elbow") == 1
        wait_for(lambda: c.get("/health").json()["status"] in HEALTHY, what="the re-arm")
        time.sleep(0.2)
        elbow = c.get("/joints/elbow").json()
        assert elbow["fault"] is None
        assert abs(elbow["position_rad"] - 1.2) < robot.tolerance_rad("elbow")
        assert abs(elbow["goal_rad"] - 1.2) < robot.tolerance_rad("elbow")
        assert c.put("/joints/elbow", json={"position_rad": 1.6,
                                           "duration_s": 0.3}).status_code == 202
        wait_for(lambda: not c.get("/joints/elbow").json()["moving"], what="the new move")
        assert abs(settle(c, "elbow", 1.6, 2e-3) - 1.6) < 2e-3
        assert goal_ticks(emu, "elbow") == expected_ticks(robot, "elbow", 1.6)


def test_after_a_fault_clears_the_arm_holds_where_it_is(robot: Avatar) -> None:
    """The attack: a wrist moved 0.6 rad while its servo was silent was driven back to its
    pre-fault goal at top speed once it answered again, with no command."""
    emu = emulator(robot)
    with httpx.Client(base_url=robot + "/v1", timeout=10) as c:
        assert c.put("/joints/wrist", json={"position_rad": -0.3,
                                           "duration_s": 0.3}).status_code == 202
        wait_for(lambda: not c.get("/joints/wrist").json()["moving"], what="the first move")
        emu.set_fault(IDS["wrist"], silent=True)
        wait_for(lambda: c.get("/joints/wrist").json()["fault"] is not None, what="the fault")
        place(emu, robot, "wrist", 0.3)  # moved 0.6 rad while silent
        moved = present_ticks(emu, "wrist")
        others = {n: present_ticks(emu, n) for n in ("shoulder", "elbow")}
        emu.clear_faults()
        wait_for(lambda: c.get("/health").json()["status"] in HEALTHY, what="the recovery")
        for _ in range(10):  # 0.5 s: nothing moves
            time.sleep(0.05)
            assert abs(present_ticks(emu, "wrist") - moved) <= 1
            assert all(abs(present_ticks(emu, n) - t) <= 1 for n, t in others.items())
        wrist = c.get("/joints/wrist").json()
        assert abs(wrist["position_rad"] - 0.3) < robot.tolerance_rad("wrist")
        assert abs(wrist["goal_rad"] - 0.3) < robot.tolerance_rad("wrist")
        assert not wrist["moving"]
        # a new command is obeyed
        assert c.put("/joints/wrist", json={"position_rad": 0.0,
                                           "duration_s": 0.3}).status_code == 202
        wait_for(lambda: not c.get("/joints/wrist").json()["moving"], what="the new move")
        assert abs(settle(c, "wrist", 0.0, 2e-3)) < 2e-3
