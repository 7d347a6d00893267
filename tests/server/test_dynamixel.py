"""DynamixelBus over the real dynamixel-sdk, against the servo-bus emulator on a pty.

Every test that takes ``dxl_bus`` runs twice: protocol 1.0 (MX-28, MX-28, AX-12 as in
poppy-torso.toml) and protocol 2.0 (three XM430-W350).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import pytest

from protocol.errors import JointLimitError
from protocol.settings import Settings
from server.backends.dynamixel.bus import (
    BusFaultError,
    DynamixelBus,
    DynamixelError,
    JointState,
    ServosMissingError,
)
from server.backends.dynamixel.control_tables import control_table
from tests.server.conftest import TEST_TIMEOUT_MS, dxl_settings_for
from tests.server.dxl_emulator import INST_BULK_READ, INST_READ, INST_SYNC_READ, DxlBusEmulator

SHOULDER, ELBOW, WRIST = 51, 54, 55


def expected_ticks(q: float, model: str, zero: float = 0.0, direction: int = 1) -> int:
    """Hand-written oracle: centre + direction·(q − zero) / resolution."""
    per_rad = {"MX-28": 4096 / (2 * math.pi), "XM430-W350": 4096 / (2 * math.pi),
               "AX-12": 1024 / math.radians(300)}[model]
    centre = {"MX-28": 2048, "XM430-W350": 2048, "AX-12": 512}[model]
    return centre + round(direction * (q - zero) * per_rad)


def goal_register(emu: DxlBusEmulator, servo_id: int) -> tuple[int, int]:
    t = emu.servos[servo_id].table
    return (emu.register(servo_id, t.goal_position.address, t.goal_position.size),
            emu.register(servo_id, t.goal_speed.address, t.goal_speed.size))


def settle(bus: DynamixelBus) -> None:
    """A Sync Write has no answer to wait for: the emulator handles packets in order, so
    once a read is answered, everything sent before it has been handled."""
    bus.read_state()


def wait_for(bus: DynamixelBus, done: Callable[[dict[str, JointState]], bool],
             timeout_s: float = 2.0) -> dict[str, JointState]:
    deadline = time.monotonic() + timeout_s
    while True:
        state = bus.read_state()
        if done(state) or time.monotonic() > deadline:
            return state
        time.sleep(0.005)


# --- start-up --------------------------------------------------------------------------------

def test_open_reads_every_joint(dxl_bus: DynamixelBus, dxl_settings: Settings) -> None:
    state = dxl_bus.read_state()
    assert list(state) == ["shoulder", "elbow", "wrist"]
    for (name, j), home in zip(dxl_settings.joints.items(), dxl_settings.home(), strict=True):
        s = state[name]
        assert s.fault is None and s.errors == ()
        assert j.servo is not None and s.servo_id == j.servo.id
        # the emulator starts each servo at the tick nearest its joint's home
        assert s.position_rad == pytest.approx(home, abs=control_table(
            j.servo.model).rad_per_tick)
        assert s.velocity_rad_s == 0.0
        assert s.voltage_v == pytest.approx(12.0)
        assert s.temperature_c == 35.0


def test_missing_servos_are_listed(dxl_emulator: DxlBusEmulator, dxl_settings: Settings,
                                   dxl_protocol: float) -> None:
    dxl_emulator.set_fault(SHOULDER, silent=True)
    dxl_emulator.set_fault(WRIST, silent=True)
    bus = DynamixelBus(dxl_settings)
    with pytest.raises(ServosMissingError) as info:
        bus.open()
    assert str(info.value) == (
        f"servos not answering on {dxl_emulator.port} at 1000000 baud "
        f"(protocol {dxl_protocol}): shoulder (id 51), wrist (id 55)")
    assert info.value.missing == [("shoulder", 51), ("wrist", 55)]
    assert not bus.is_open


def test_servo_of_another_model_is_named(dxl_emulator: DxlBusEmulator,
                                         dxl_settings: Settings) -> None:
    other = 29 if dxl_emulator.protocol == 1.0 else 1060  # MX-28 / XL430-W250
    dxl_emulator.poke(WRIST, 0, 2, other)
    with pytest.raises(ServosMissingError, match=rf"wrist \(id 55\) answers as model number "
                       rf"{other} \(.*\), the settings say"):
        DynamixelBus(dxl_settings).open()


def test_open_fails_clearly_without_a_port(dxl_protocol: float) -> None:
    bus = DynamixelBus(dxl_settings_for(dxl_protocol, "/nonexistent/ttyUSB9"))
    with pytest.raises(DynamixelError, match="bus.port: cannot open /nonexistent/ttyUSB9"):
        bus.open()


def test_settings_that_do_not_match_the_protocol_are_refused() -> None:
    settings = dxl_settings_for(1.0).model_copy(
        update={"bus": dxl_settings_for(2.0).bus})
    with pytest.raises(ValueError, match=r"joints.shoulder.servo.model: MX-28 speaks "
                                         r"protocol 1.0, the bus is set to protocol 2.0"):
        DynamixelBus(settings)


# --- goals -----------------------------------------------------------------------------------

def test_goal_registers_hold_the_ticks_of_the_settings(dxl_bus: DynamixelBus,
                                                       dxl_emulator: DxlBusEmulator,
                                                       dxl_settings: Settings) -> None:
    before = len(dxl_emulator.writes)
    goals = {"shoulder": 0.5, "elbow": 2.0, "wrist": -0.7}
    dxl_bus.write_goals(goals, {"elbow": 1.0})
    settle(dxl_bus)
    new = dxl_emulator.writes[before:]
    assert {w.instruction for w in new} == {"SYNC_WRITE"}
    assert sorted(w.servo_id for w in new) == [SHOULDER, ELBOW, WRIST]
    for name, q in goals.items():
        servo = getattr(dxl_settings.joints, name).servo
        ticks, _ = goal_register(dxl_emulator, servo.id)
        assert ticks == expected_ticks(q, servo.model, servo.zero_offset_rad, servo.direction)
    # 1 rad/s = 9.549 rpm; a joint left out moves at its max_speed_rad_s (5 and 6 rad/s),
    # which the XM430 gets capped at its Velocity Limit (200 units)
    speeds = {sid: goal_register(dxl_emulator, sid)[1] for sid in (SHOULDER, ELBOW, WRIST)}
    if dxl_emulator.protocol == 1.0:
        assert speeds == {SHOULDER: 419, ELBOW: 84, WRIST: 516}
    else:
        assert speeds == {SHOULDER: 200, ELBOW: 42, WRIST: 200}
    # the elbow turns the other way: θ from 2.2 down to 2.0 is a positive servo turn
    if dxl_emulator.protocol == 1.0:
        assert goal_register(dxl_emulator, ELBOW)[0] == 2048 + round((math.pi - 2.0) * 4096
                                                                     / (2 * math.pi))


def test_present_position_follows_the_goal(dxl_bus: DynamixelBus,
                                           dxl_emulator: DxlBusEmulator) -> None:
    start = dxl_bus.read_state()
    # torque off: a goal is stored but nothing moves
    dxl_bus.write_goals({"shoulder": -0.3})
    settle(dxl_bus)
    time.sleep(0.05)
    assert dxl_bus.read_state()["shoulder"].position_rad == start["shoulder"].position_rad
    for name in dxl_bus.joint_names:
        dxl_bus.set_torque(name, True)
    # set_torque(on) made the goal the present position: still nothing moves
    time.sleep(0.05)
    assert dxl_bus.read_state()["shoulder"].position_rad == start["shoulder"].position_rad

    dxl_bus.write_goals({"shoulder": 0.6, "elbow": 3.0}, {"shoulder": 2.0, "elbow": 2.0})
    t0 = time.monotonic()
    time.sleep(0.06)
    mid = dxl_bus.read_state()
    elapsed = time.monotonic() - t0
    for name, target in (("shoulder", 0.6), ("elbow", 3.0)):
        s, s0 = mid[name], start[name]
        assert s.position_rad is not None and s0.position_rad is not None
        moved = s.position_rad - s0.position_rad
        # toward the goal, not there yet, no faster than the bounded speed
        assert 0 < moved < target - s0.position_rad
        assert moved <= 2.0 * elapsed * 1.05 + 0.01
        # the elbow's servo turns negative, its joint velocity is still positive
        assert s.velocity_rad_s == pytest.approx(2.0, rel=0.05)
    final = wait_for(dxl_bus, lambda st: st["shoulder"].velocity_rad_s == 0
                     and st["elbow"].velocity_rad_s == 0)
    assert final["shoulder"].position_rad == pytest.approx(0.6, abs=0.002)
    assert final["elbow"].position_rad == pytest.approx(3.0, abs=0.002)
    assert final["wrist"].position_rad == pytest.approx(start["wrist"].position_rad)


def test_limits_are_refused_before_any_write(dxl_bus: DynamixelBus,
                                             dxl_emulator: DxlBusEmulator) -> None:
    before = list(dxl_emulator.writes)
    with pytest.raises(JointLimitError) as info:
        dxl_bus.write_goals({"shoulder": 0.0, "elbow": 3.3})
    assert info.value.field == "elbow.position"
    assert info.value.value == 3.3
    assert info.value.bound == (0.5236, 3.14159)
    with pytest.raises(JointLimitError, match=r"wrist.speed: 6.5 rad/s is outside \(0, 6.0\]"):
        dxl_bus.write_goals({"shoulder": 0.0, "wrist": 0.0}, {"wrist": 6.5})
    with pytest.raises(JointLimitError, match="shoulder.speed"):
        dxl_bus.write_goals({"shoulder": 0.0}, {"shoulder": 0.0})
    with pytest.raises(JointLimitError, match="shoulder.position"):
        dxl_bus.write_goals({"shoulder": math.nan})
    with pytest.raises(ValueError, match="knee: unknown joint"):
        dxl_bus.write_goals({"shoulder": 0.0, "knee": 0.0})
    settle(dxl_bus)
    assert dxl_emulator.writes == before


def test_set_torque(dxl_bus: DynamixelBus, dxl_emulator: DxlBusEmulator) -> None:
    t = dxl_emulator.servos[ELBOW].table
    dxl_bus.write_goals({"elbow": 1.0})  # a stale goal far from the present position
    dxl_bus.set_torque("elbow", True)
    assert dxl_emulator.register(ELBOW, t.torque_enable.address, 1) == 1
    present = dxl_emulator.register(ELBOW, t.present_position.address, t.present_position.size)
    assert goal_register(dxl_emulator, ELBOW)[0] == present
    assert dxl_bus.read_state()["elbow"].torque_enabled is True
    dxl_bus.set_torque("elbow", False)
    assert dxl_emulator.register(ELBOW, t.torque_enable.address, 1) == 0
    dxl_emulator.set_fault(ELBOW, silent=True)
    with pytest.raises(BusFaultError, match=r"torque off refused: elbow \(id 54\): no status"):
        dxl_bus.set_torque("elbow", False)


def test_protocol1_reads_mx_by_bulk_read_and_ax_singly(dxl_bus: DynamixelBus,
                                                       dxl_emulator: DxlBusEmulator) -> None:
    ids = [dxl_emulator.servos[i].id for i in sorted(dxl_emulator.servos)]
    for cycle in range(4):
        n = len(dxl_emulator.stats.instructions)
        dxl_bus.read_state()
        seen = dxl_emulator.stats.instructions[n:]
        if dxl_emulator.protocol == 1.0:
            # the read-back of one servo's command registers, each in turn, comes in the same
            # packet as its telemetry (the registers run on from 24 to 43): no round trip of
            # its own
            assert seen == [(INST_BULK_READ, 0xFE), (INST_READ, WRIST)]
        else:  # the last: the read-back, a read of its own (Sync Read: one block for all)
            assert seen == [(INST_SYNC_READ, 0xFE), (INST_READ, ids[cycle % 3])]


@pytest.mark.parametrize(("servo", "name"), [(ELBOW, "elbow"), (WRIST, "wrist")])
def test_the_command_registers_are_checked_with_the_telemetry(
        dxl_bus: DynamixelBus, dxl_emulator: DxlBusEmulator, servo: int, name: str) -> None:
    """A goal register changed behind the bus's back (a servo power-cycled or overwritten) is
    found on the cycle that checks that servo: on protocol 1.0 though no read of the command
    registers goes out on its own (they come with the telemetry, for the elbow in the Bulk
    Read and for the wrist, an AX, in its single read); on 2.0 by the read-back's own read."""
    for joint in dxl_bus.joint_names:
        dxl_bus.set_torque(joint, True)
    dxl_bus.write_goals({"shoulder": 0.2, "elbow": 1.5, "wrist": 0.2})
    settle(dxl_bus)
    goal = dxl_emulator.servos[servo].table.goal_position
    dxl_emulator.poke(servo, goal.address, goal.size,
                      dxl_emulator.register(servo, goal.address, goal.size) + 40)
    found = None
    for _ in range(3):  # each servo in turn
        n = len(dxl_emulator.stats.instructions)
        found = dxl_bus.read_state()[name].fault
        reads = dxl_emulator.stats.instructions[n:]
        if dxl_emulator.protocol == 1.0:  # (then the halt that the fault sets off)
            assert reads[:2] == [(INST_BULK_READ, 0xFE), (INST_READ, WRIST)], reads
        if found:
            break
    assert found and "goal position reads" in found, found


# --- faults ----------------------------------------------------------------------------------

def test_silent_servo_faults_its_joint_halts_and_recovers(dxl_bus: DynamixelBus,
                                                          dxl_emulator: DxlBusEmulator) -> None:
    for name in dxl_bus.joint_names:
        dxl_bus.set_torque(name, True)
    dxl_bus.write_goals({"shoulder": 1.5}, {"shoulder": 0.5})  # a slow, long move
    time.sleep(0.03)
    dxl_emulator.set_fault(ELBOW, silent=True)
    state = dxl_bus.read_state()
    assert state["elbow"].fault == "elbow (id 54): no status packet (timeout)"
    assert state["elbow"].position_rad is None
    assert state["shoulder"].fault is None and state["wrist"].fault is None
    assert dxl_bus.faults() == {"elbow": "elbow (id 54): no status packet (timeout)"}
    # halted: the shoulder holds where it was read
    t = dxl_emulator.servos[SHOULDER].table
    settle(dxl_bus)
    held = goal_register(dxl_emulator, SHOULDER)[0]
    assert held == expected_ticks(state["shoulder"].position_rad or 0.0, "MX-28"
                                  if dxl_emulator.protocol == 1.0 else "XM430-W350")
    time.sleep(0.03)
    assert dxl_emulator.register(SHOULDER, t.present_position.address,
                                 t.present_position.size) == held
    with pytest.raises(BusFaultError, match=r"motion halted: elbow \(id 54\): no status"):
        dxl_bus.write_goals({"shoulder": 1.0})
    assert dxl_bus.read_state()["elbow"].fault is not None  # retried, still silent

    dxl_emulator.set_fault(ELBOW, silent=False)
    state = dxl_bus.read_state()
    assert state["elbow"].fault is None and state["elbow"].position_rad is not None
    assert dxl_bus.faults() == {}
    dxl_bus.write_goals({"shoulder": 1.0})  # accepted again


# the elbow is read in the group transaction (Sync/Bulk Read), the wrist on 1.0 singly (AX-12)
@pytest.mark.parametrize(("joint", "servo_id"), [("elbow", ELBOW), ("wrist", WRIST)])
def test_corrupted_status_packets_fault_and_recover(dxl_bus: DynamixelBus,
                                                    dxl_emulator: DxlBusEmulator,
                                                    joint: str, servo_id: int) -> None:
    dxl_emulator.set_fault(servo_id, corrupt=True)
    state = dxl_bus.read_state()
    assert state[joint].fault == f"{joint} (id {servo_id}): corrupted status packet"
    assert [n for n, s in state.items() if s.fault is not None] == [joint]
    dxl_emulator.set_fault(servo_id, corrupt=False)
    assert dxl_bus.read_state()[joint].fault is None


@pytest.mark.parametrize(("joint", "servo_id", "errors", "message"), [
    ("wrist", WRIST, ("overheating",), "wrist (id 55): overheating"),
    ("wrist", WRIST, ("overload", "input_voltage"), "wrist (id 55): input_voltage, overload"),
    ("elbow", ELBOW, ("overload",), "elbow (id 54): overload"),
])
def test_hardware_error_bits_name_the_fault(dxl_bus: DynamixelBus,
                                            dxl_emulator: DxlBusEmulator, joint: str,
                                            servo_id: int, errors: tuple[str, ...],
                                            message: str) -> None:
    dxl_emulator.set_fault(servo_id, errors=errors)
    state = dxl_bus.read_state()
    assert state[joint].fault == message
    assert set(errors) <= set(state[joint].errors)
    assert state[joint].position_rad is not None  # it still answers
    assert [n for n, s in state.items() if s.fault is not None] == [joint]
    with pytest.raises(BusFaultError, match="motion halted"):
        dxl_bus.write_goals({"shoulder": 0.0})
    with pytest.raises(BusFaultError, match="torque on refused"):
        dxl_bus.set_torque(joint, True)
    dxl_emulator.set_fault(servo_id, errors=())
    state = dxl_bus.read_state()
    assert state[joint].fault is None and state[joint].errors == ()
    dxl_bus.write_goals({"shoulder": 0.0})


def test_late_answers_within_the_timeout_are_fine(dxl_bus: DynamixelBus,
                                                  dxl_emulator: DxlBusEmulator) -> None:
    dxl_emulator.set_fault(ELBOW, delay_ms=TEST_TIMEOUT_MS / 5)
    for _ in range(5):
        state = dxl_bus.read_state()
        assert all(s.fault is None for s in state.values()), state


def test_answers_after_the_timeout_fault_and_recover(dxl_bus: DynamixelBus,
                                                     dxl_emulator: DxlBusEmulator) -> None:
    dxl_emulator.set_fault(ELBOW, delay_ms=3 * TEST_TIMEOUT_MS)
    state = dxl_bus.read_state()
    assert state["elbow"].fault == "elbow (id 54): no status packet (timeout)"
    assert state["shoulder"].fault is None and state["wrist"].fault is None
    dxl_emulator.set_fault(ELBOW, delay_ms=0)
    assert dxl_bus.read_state()["elbow"].fault is None


def test_unplugged_adapter_faults_everything_then_reconnects(
        dxl_bus: DynamixelBus, dxl_emulator: DxlBusEmulator) -> None:
    dxl_emulator.unplug()
    state = dxl_bus.read_state()  # must not raise
    assert all(s.fault is not None and "port" in s.fault for s in state.values()), state
    assert state["elbow"].fault is not None and state["elbow"].fault.startswith(
        f"elbow (id 54): port {dxl_emulator.port} ")
    with pytest.raises(BusFaultError):
        dxl_bus.write_goals({"shoulder": 0.0})
    time.sleep(0.06)
    state = dxl_bus.read_state()  # reconnection fails: the path is gone
    assert "unavailable" in (state["shoulder"].fault or "")
    dxl_emulator.replug()
    state = wait_for(dxl_bus, lambda st: all(s.fault is None for s in st.values()), 1.0)
    assert all(s.fault is None for s in state.values()), state
    dxl_bus.write_goals({"shoulder": 0.0})


def test_halt_stops_every_joint_where_it_is(dxl_bus: DynamixelBus,
                                            dxl_emulator: DxlBusEmulator) -> None:
    for name in dxl_bus.joint_names:
        dxl_bus.set_torque(name, True)
    dxl_bus.write_goals({"shoulder": 1.5, "elbow": 1.0}, {"shoulder": 0.5, "elbow": 0.5})
    time.sleep(0.03)
    state = dxl_bus.halt()
    settle(dxl_bus)
    for name, sid in (("shoulder", SHOULDER), ("elbow", ELBOW)):
        servo = dxl_emulator.servos[sid]
        j = state[name]
        assert j.position_rad is not None
        assert goal_register(dxl_emulator, sid)[0] == expected_ticks(
            j.position_rad, servo.table.model, math.pi if name == "elbow" else 0.0,
            -1 if name == "elbow" else 1)
    assert dxl_emulator.servos[SHOULDER].torque_enabled


def test_concurrent_callers_share_the_bus_safely(dxl_bus: DynamixelBus) -> None:
    """The SDK is not thread-safe (a second caller gets COMM_PORT_BUSY): the bus's lock must
    serialise a control loop and a telemetry reader."""
    problems: list[str] = []
    stop = time.monotonic() + 0.4

    def reader() -> None:
        while time.monotonic() < stop:
            problems.extend(s.fault for s in dxl_bus.read_state().values() if s.fault)

    def writer() -> None:
        i = 0
        while time.monotonic() < stop:
            dxl_bus.write_goals({"shoulder": -0.5 if i % 2 else -0.7})
            problems.extend(s.fault for s in dxl_bus.read_state().values() if s.fault)
            i += 1

    threads = [threading.Thread(target=reader), threading.Thread(target=writer)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert problems == []
