"""The Dynamixel servo bus of robot mode, over ROBOTIS dynamixel-sdk (paper section 2.4).

:class:`DynamixelBus` owns one serial port and the three servos of the limb. Its surface is
what a control loop needs: :meth:`~DynamixelBus.open`, :meth:`~DynamixelBus.read_state`,
:meth:`~DynamixelBus.write_goals`, :meth:`~DynamixelBus.set_torque`,
:meth:`~DynamixelBus.close`. Angles are the joint angles of the settings (rad), speeds rad/s.

Faults. A servo that does not answer, answers with a corrupted packet or reports a hardware
error (overload, overheating, input voltage …) marks its joint faulted with a message such as
``"elbow (id 54): no status packet (timeout)"``. While any joint is faulted the arm is
halted: every servo that still answers gets its present position as goal, and
:meth:`~DynamixelBus.write_goals` refuses with :class:`BusFaultError`. Each
:meth:`~DynamixelBus.read_state` probes faulted servos again; a clean answer clears the fault
and the servo holds where it is. A port error (the adapter unplugged: EIO) faults every joint;
later cycles close and reopen the port. :meth:`~DynamixelBus.read_state` never raises for bus
faults: it reports them.

Read-back. What the driver wrote is checked against the servo: each cycle one servo in turn
(round robin, so each every ``len(joints)`` cycles) has its command registers read — Torque
Enable, Goal Position, the goal speed, and on 1.0 Torque Limit. A servo that was power cycled
(torque off, goal speed 0 = top speed) or shut down by its overload alarm (torque off; on 1.0
Torque Limit 0) no longer matches: the joint is faulted with what differs, the arm halts, and
the fault is *latched* — it stays when the servo answers cleanly, until an explicit
:meth:`~DynamixelBus.set_torque` on re-arms the servo from its present position.

SDK 4.1.0 details this module works around (see the SDK's source):

* ``PortHandler`` waits for replies by busy-polling a pyserial port opened with
  ``timeout=0``, with a fixed ~34 ms timeout. :class:`_PortHandler` uses the settings'
  ``timeout_ms`` and sleeps in ``select`` while nothing has arrived, which frees a CPU core
  and (in tests) the GIL for the bus emulator.
* Protocol 1.0 ``GroupBulkRead.txRxPacket`` raises ``TypeError``; and the group classes drop
  each status packet's error byte. Telemetry therefore sends the group's instruction
  (``GroupSyncRead.txPacket`` on 2.0, ``bulkReadTx`` with ``GroupBulkRead.param`` on 1.0) and
  reads the status packets with ``readRx``, which returns the error byte.
* After an exception inside a transaction ``port.is_using`` stays True (every later call
  answers ``COMM_PORT_BUSY``): it is reset before each transaction and on reconnection.
* The SDK is not thread-safe: one lock is held around every bus transaction.
"""

from __future__ import annotations

import math
import select
import termios
import threading
import time
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import dynamixel_sdk as sdk
from serial import SerialException

from protocol.errors import JointLimitError
from protocol.settings import BusSettings, JointSettings, ServoSettings, Settings
from server.backends.dynamixel.control_tables import (
    ALERT_BIT_2,
    HARDWARE_FAULTS,
    MODEL_BY_NUMBER,
    ControlTable,
    Register,
    control_table,
    decode_current_a,
    decode_hardware_error,
    decode_load,
    decode_present_speed,
    decode_status_error,
    decode_temperature,
    decode_voltage,
    from_le,
    rad_s_to_speed_units,
    rad_to_ticks,
    ticks_to_rad,
)

# What a vanished adapter raises from inside the SDK (pyserial read/write, tcflush, ioctl).
PORT_ERRORS: tuple[type[BaseException], ...] = (SerialException, OSError, termios.error)
# Slack on joint limits (rad) so that a goal computed exactly on a limit is not refused.
_LIMIT_ATOL = 1e-9
# Longest single sleep while waiting for a status packet (s).
_MAX_SELECT_S = 0.005
# Protocol 1.0 (AX, MX) Torque Limit (RAM; 0 after an overload shutdown) and Max Torque
# (EEPROM, its value at power on).
TORQUE_LIMIT_1 = Register(34, 2)
MAX_TORQUE_1 = Register(14, 2)

_COMM_MESSAGES = {
    sdk.COMM_RX_TIMEOUT: "no status packet (timeout)",
    sdk.COMM_RX_CORRUPT: "corrupted status packet",
    sdk.COMM_TX_FAIL: "instruction packet not sent",
    sdk.COMM_TX_ERROR: "incorrect instruction packet",
    sdk.COMM_PORT_BUSY: "port busy",
    sdk.COMM_RX_FAIL: "no status packet",
    sdk.COMM_NOT_AVAILABLE: "instruction not available",
}


class DynamixelError(RuntimeError):
    """A problem of the servo bus."""


class ServosMissingError(DynamixelError):
    """Configured servos that do not answer a ping (or answer as another model) at start."""

    def __init__(self, message: str, missing: list[tuple[str, int]]) -> None:
        self.missing = missing
        super().__init__(message)


class BusFaultError(DynamixelError):
    """Motion refused or an instruction failed because of faulted joints.

    Attributes:
        faults: joint name -> human message, e.g. ``"wrist (id 55): overheating"``.
    """

    def __init__(self, faults: Mapping[str, str], action: str = "motion halted") -> None:
        self.faults = dict(faults)
        super().__init__(f"{action}: " + "; ".join(self.faults.values()))


@dataclass(frozen=True)
class JointState:
    """One joint as the bus saw it in one :meth:`DynamixelBus.read_state` cycle.

    The measured fields are None when the servo did not answer this cycle.

    Attributes:
        name: joint name (``shoulder``, ``elbow``, ``wrist``).
        servo_id: the servo's bus id.
        position_rad: joint angle, rad (settings' zero offset and direction applied).
        velocity_rad_s: joint velocity, rad/s.
        load: signed fraction of the maximum torque (1.0 models: Present Load; 2.0 models:
            Present Current over the Current Limit), in the joint's sense.
        current_a: motor current, A (2.0 models only).
        voltage_v: supply voltage at the servo, V.
        temperature_c: internal temperature, °C.
        errors: names of the error bits reported this cycle (e.g. ``("overheating",)``).
        fault: why the joint is faulted, None when healthy.
        torque_enabled: Torque Enable as last read back from the servo, else as this driver
            last wrote it (None: never written).
        stamp: ``time.monotonic()`` of the read, s.
        torque_lost: the fault is latched (the servo's command registers read back changed:
            a power cycle, an alarm shutdown); only torque on re-arms it.
    """

    name: str
    servo_id: int
    position_rad: float | None
    velocity_rad_s: float | None
    load: float | None
    current_a: float | None
    voltage_v: float | None
    temperature_c: float | None
    errors: tuple[str, ...]
    fault: str | None
    torque_enabled: bool | None
    stamp: float
    torque_lost: bool = False


class _PortHandler(sdk.PortHandler):
    """PortHandler with the settings' reply timeout and a sleeping wait for replies."""

    def __init__(self, port_name: str, timeout_ms: float) -> None:
        super().__init__(port_name)
        self.timeout_ms = timeout_ms

    def setPacketTimeout(self, packet_length: int) -> None:  # noqa: N802 (SDK name)
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.timeout_ms

    def readPort(self, length: int) -> bytes:  # noqa: N802 (SDK name)
        # the SDK polls with timeout=0: wait in select instead, until data or the deadline
        remaining_ms = self.packet_timeout - self.getTimeSinceStart()
        if remaining_ms > 0:
            select.select([self.ser.fileno()], [], [], min(remaining_ms / 1000, _MAX_SELECT_S))
        data: bytes = self.ser.read(length)
        return data


@dataclass
class _Joint:
    name: str
    settings: JointSettings
    servo: ServoSettings
    table: ControlTable
    fault: str | None = None
    torque: bool | None = None
    # what the command registers were last set to: goal ticks and speed units; Torque Enable
    # as last read back (None: not read yet)
    goal: tuple[int, int] | None = None
    torque_read: bool | None = None
    # a latched fault: the command registers read back changed (cleared by torque on only)
    lost: str | None = None

    @property
    def label(self) -> str:
        return f"{self.name} (id {self.servo.id})"

    def ticks(self, q: float) -> int:
        return rad_to_ticks(q, self.table, self.servo.zero_offset_rad, self.servo.direction)

    def rad(self, ticks: int) -> float:
        return ticks_to_rad(ticks, self.table, self.servo.zero_offset_rad, self.servo.direction)


@dataclass
class _Reading:
    """The telemetry block of one servo (or why there is none)."""

    data: list[int] | None
    error: int = 0
    problem: str | None = None
    command: list[int] | None = None
    """The servo's command registers, from its torque enable on, when they were read in the
    same packet as the telemetry (:meth:`DynamixelBus._command_span`); None: not read."""


class DynamixelBus:
    """The limb's servos on one serial bus.

    Args:
        settings: robot-mode settings: ``bus`` and a ``servo`` for every joint.
        reconnect_interval_s: least time between two attempts to reopen a failed port.

    Raises:
        ValueError: the settings lack the bus or a servo, a model does not speak the bus's
            protocol, or a joint's limits fall outside its servo's position range.
    """

    def __init__(self, settings: Settings, *, reconnect_interval_s: float = 0.5) -> None:
        if settings.bus is None:
            raise ValueError("bus: a [bus] table is required for the Dynamixel backend")
        self.bus: BusSettings = settings.bus
        self.reconnect_interval_s = reconnect_interval_s
        self._joints: dict[str, _Joint] = {}
        for name, js in settings.joints.items():
            if js.servo is None:
                raise ValueError(f"joints.{name}.servo: required for the Dynamixel backend")
            table = control_table(js.servo.model)
            if table.protocol != self.bus.protocol:
                raise ValueError(
                    f"joints.{name}.servo.model: {table.model} speaks protocol "
                    f"{table.protocol}, the bus is set to protocol {self.bus.protocol}")
            joint = _Joint(name, js, js.servo, table)
            for bound in js.limits_rad:
                try:
                    joint.ticks(bound)
                except ValueError as err:
                    raise ValueError(f"joints.{name}.limits_rad: limit {err}") from None
            self._joints[name] = joint
        self._lock = threading.RLock()
        self._ph: Any = sdk.PacketHandler(self.bus.protocol)
        self._port: _PortHandler | None = None
        self._port_ok = False
        self._last_reconnect = -math.inf
        self._last_readings: dict[str, _Reading] = {}
        self._check_next = 0  # the next joint whose command registers are read back

    # --- life cycle --------------------------------------------------------------------------

    @property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(self._joints)

    @property
    def is_open(self) -> bool:
        return self._port is not None

    def open(self) -> None:
        """Open the port at the configured baud rate and ping every configured servo.

        Torque is left as it is.

        Raises:
            DynamixelError: the port cannot be opened.
            ServosMissingError: some servos do not answer (or answer as another model); the
                message lists them, e.g. ``servos not answering on /dev/ttyUSB0 at 1000000
                baud (protocol 1.0): shoulder (id 51), wrist (id 55)``.
        """
        with self._lock:
            self.close()
            port = _PortHandler(self.bus.port, self.bus.timeout_ms)
            try:
                # setBaudRate opens the port (openPort would open it a second time)
                ok = port.setBaudRate(self.bus.baud_rate)
            except PORT_ERRORS as err:
                raise DynamixelError(f"bus.port: cannot open {self.bus.port}: {err}") from None
            if not ok:
                raise DynamixelError(f"bus.baud_rate: {self.bus.baud_rate} is not accepted")
            self._port = port
            self._port_ok = True
            try:
                missing, wrong = self._ping_all()
            except PORT_ERRORS as err:
                self.close()
                raise DynamixelError(f"bus.port: {self.bus.port} failed: {err}") from None
            if missing or wrong:
                self.close()
                where = (f"{self.bus.port} at {self.bus.baud_rate} baud "
                         f"(protocol {self.bus.protocol})")
                parts = []
                if missing:
                    parts.append(f"servos not answering on {where}: "
                                 + ", ".join(j.label for j in missing))
                parts.extend(wrong)
                raise ServosMissingError("; ".join(parts),
                                         [(j.name, j.servo.id) for j in missing])
            for j in self._joints.values():
                j.fault = None

    def _ping_all(self) -> tuple[list[_Joint], list[str]]:
        missing: list[_Joint] = []
        wrong: list[str] = []
        for j in self._joints.values():
            model_number = None
            for _ in range(1 + self.bus.retries):
                self._reset_busy()
                number, result, _error = self._ph.ping(self._port, j.servo.id)
                if result == sdk.COMM_SUCCESS:
                    model_number = number
                    break
            if model_number is None:
                missing.append(j)
            elif model_number != j.table.model_number:
                seen = MODEL_BY_NUMBER.get(model_number, "unknown model")
                wrong.append(f"{j.label} answers as model number {model_number} ({seen}), "
                             f"the settings say {j.table.model} ({j.table.model_number})")
        return missing, wrong

    def close(self) -> None:
        """Close the port (torque is left as it is). Idempotent."""
        with self._lock:
            port, self._port = self._port, None
            self._port_ok = False
            if port is not None:
                _close_quietly(port)

    def __enter__(self) -> DynamixelBus:
        self.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- telemetry ---------------------------------------------------------------------------

    def read_state(self) -> dict[str, JointState]:
        """Read every joint's telemetry; never raises for bus faults.

        Healthy servos are read in one group transaction (2.0: Sync Read; 1.0: Bulk Read for
        the MX servos, single reads for AX servos, which do not answer Bulk Read), each
        retried ``bus.retries`` times with single reads when the group fails; faulted servos
        get one single read per call. A new fault halts the arm (goal := present position on
        every servo that answered); a recovered servo holds its present position.

        Returns:
            joint name -> :class:`JointState`, in the order of the settings.

        Raises:
            DynamixelError: the bus was never opened (or was closed).
        """
        with self._lock:
            if self._port is None:
                raise DynamixelError("read_state: the bus is not open (call open())")
            now = time.monotonic()
            if not self._port_ok and not self._reconnect(now):
                return {n: self._state(j, None, now) for n, j in self._joints.items()}
            try:
                readings = self._read_all()
                self._last_readings = readings
                states, hold = self._evaluate(readings, now)
                if hold:
                    self._hold(hold, readings)
            except PORT_ERRORS as err:
                self._port_failed(err)
                return {n: self._state(j, None, now) for n, j in self._joints.items()}
            return states

    def _read_all(self) -> dict[str, _Reading]:
        healthy = [j for j in self._joints.values() if j.fault is None]
        readings: dict[str, _Reading] = {}
        if self.bus.protocol == 2.0:
            group_members = healthy
        else:
            group_members = [j for j in healthy if j.table.supports_bulk_read]
        if group_members:
            readings.update(self._group_read(group_members))
        for j in self._joints.values():
            if j.name in readings and readings[j.name].data is not None:
                continue
            tries = 1 if j.fault is not None else 1 + self.bus.retries
            reg = self._read_register(j)
            readings[j.name] = self._split(j, reg, self._single_read(j, reg, tries))
        return readings

    def _command_span(self, j: _Joint) -> Register | None:
        """The block from the servo's torque enable to the end of its telemetry, when its
        command registers (:meth:`_read_back`'s) and its telemetry are one run of registers:
        protocol 1.0 (24–35, then 36–43). Read in the telemetry's place on the cycle that
        checks the servo, it saves the read-back's own round trip on the bus, whose tail on a
        loaded kernel is the tty layer's (docs/controller.md). None elsewhere (protocol 2.0's
        Sync Read takes one block for every servo)."""
        if self.bus.protocol != 1.0:
            return None
        t = j.table
        start = t.torque_enable.address
        end = max(t.goal_block.address + t.goal_block.size,
                  TORQUE_LIMIT_1.address + TORQUE_LIMIT_1.size)
        tele = t.telemetry
        if not start < end <= tele.address:
            return None
        return Register(start, tele.address + tele.size - start)

    def _read_register(self, j: _Joint) -> Register:
        """What this cycle reads of servo ``j``: its telemetry, or its command registers and
        its telemetry at once on the cycle that checks it (:meth:`_command_span`)."""
        if j.fault is None and self._checks_now(j):
            span = self._command_span(j)
            if span is not None:
                return span
        return j.table.telemetry

    @staticmethod
    def _split(j: _Joint, reg: Register, r: _Reading) -> _Reading:
        """A reading of ``reg`` as its telemetry and, when ``reg`` began before it, the
        command registers read with it."""
        tele = j.table.telemetry
        if r.data is None or reg == tele:
            return r
        cut = tele.address - reg.address
        return _Reading(r.data[cut:], r.error, r.problem, command=r.data[:cut])

    def _group_read(self, joints: list[_Joint]) -> dict[str, _Reading]:
        """One group instruction, then each status packet in turn; stops at the first
        failure (later packets may be lost or shifted) and leaves the rest to single reads."""
        port = self._port
        self._reset_busy()
        if self.bus.protocol == 2.0:
            tele = joints[0].table.telemetry
            if any(j.table.telemetry != tele for j in joints):
                return {}
            group = sdk.GroupSyncRead(port, self._ph, tele.address, tele.size)
            for j in joints:
                group.addParam(j.servo.id)
            result = group.txPacket()
        else:
            bulk = sdk.GroupBulkRead(port, self._ph)
            for j in joints:
                reg = self._read_register(j)
                bulk.addParam(j.servo.id, reg.address, reg.size)
            bulk.makeParam()
            # GroupBulkRead.txPacket passes one argument too many on 1.0 (TypeError)
            result = self._ph.bulkReadTx(port, bulk.param, 3 * len(bulk.data_dict))
        out: dict[str, _Reading] = {}
        if result != sdk.COMM_SUCCESS:
            return out
        for j in joints:
            reg = j.table.telemetry if self.bus.protocol == 2.0 else self._read_register(j)
            data, result, error = self._ph.readRx(port, j.servo.id, reg.size)
            if result != sdk.COMM_SUCCESS or len(data) != reg.size:
                break
            out[j.name] = self._split(j, reg, _Reading(list(data), error))
        self._reset_busy()
        return out

    def _single_read(self, j: _Joint, reg: Register, tries: int) -> _Reading:
        problem = "no status packet"
        for _ in range(tries):
            self._reset_busy()
            data, result, error = self._ph.readTxRx(self._port, j.servo.id, reg.address,
                                                    reg.size)
            if result == sdk.COMM_SUCCESS and len(data) == reg.size:
                return _Reading(list(data), error)
            problem = (_COMM_MESSAGES.get(result, self._ph.getTxRxResult(result))
                       if result != sdk.COMM_SUCCESS else "status packet of the wrong length")
        return _Reading(None, 0, problem)

    def _evaluate(self, readings: dict[str, _Reading],
                  now: float) -> tuple[dict[str, JointState], list[_Joint]]:
        states: dict[str, JointState] = {}
        newly_faulted = False
        recovered: list[_Joint] = []
        answered: list[_Joint] = []
        for name, j in self._joints.items():
            r = readings[name]
            errors: tuple[str, ...] = ()
            if r.data is None:
                fault: str | None = f"{j.label}: {r.problem}"
            else:
                answered.append(j)
                errors = decode_status_error(r.error, self.bus.protocol)
                if self.bus.protocol == 2.0 and r.error & ALERT_BIT_2:
                    errors = tuple(e for e in errors if e != "alert") + self._hardware_error(j)
                hardware = [e for e in errors if e in HARDWARE_FAULTS]
                if hardware:
                    if j.lost is None:
                        self._read_back(j)  # an alarm shutdown: latch its torque loss now
                    fault = f"{j.label}: {', '.join(hardware)}"
                elif j.lost is not None:
                    fault = j.lost
                elif j.fault is None and self._checks_now(j):
                    # (a servo recovering now is re-held below; it is checked from next turn)
                    fault = self._read_back(j, r.command)
                else:
                    fault = None
            if fault is not None and j.fault is None:
                newly_faulted = True
            if fault is None and j.fault is not None:
                recovered.append(j)
            j.fault = fault
            states[name] = self._state(j, r.data, now, errors)
        self._check_next = (self._check_next + 1) % len(self._joints)
        hold = answered if newly_faulted else recovered
        return states, hold

    def _checks_now(self, j: _Joint) -> bool:
        return list(self._joints).index(j.name) == self._check_next

    def _read_back(self, j: _Joint, command: list[int] | None = None) -> str | None:
        """Read the servo's command registers (``command``: as read with its telemetry this
        cycle, from its torque enable on) and compare them with what was written; on a
        difference latch the fault (:attr:`_Joint.lost`) and return it."""
        t = j.table
        start = t.torque_enable.address
        end = max(t.goal_block.address + t.goal_block.size,
                  (TORQUE_LIMIT_1.address + TORQUE_LIMIT_1.size) if t.protocol == 1.0 else 0)
        if command is not None and len(command) >= end - start:
            r = _Reading(command)
        else:
            r = self._single_read(j, Register(start, end - start), 1 + self.bus.retries)
        if r.data is None:
            return None  # not answering: the next cycle's telemetry says so

        def value(reg: Register) -> int:
            assert r.data is not None
            return from_le(r.data, reg.address - start, reg.size)

        problems = []
        torque = value(t.torque_enable) == 1
        j.torque_read = torque
        if j.torque is not None and torque != j.torque:
            problems.append(f"torque is {'on' if torque else 'off'} in the servo, "
                            f"{'on' if j.torque else 'off'} as commanded (a power cycle or an "
                            "alarm shutdown)")
        if j.goal is not None:
            ticks, units = j.goal
            if value(t.goal_position) != ticks:
                problems.append(f"goal position reads {value(t.goal_position)} ticks, "
                                f"{ticks} written")
            if value(t.goal_speed) != units:
                problems.append(f"goal speed reads {value(t.goal_speed)}, {units} written")
        if t.protocol == 1.0 and j.torque and value(TORQUE_LIMIT_1) == 0:
            problems.append("torque limit is 0 (an overload shutdown)")
        if not problems:
            return None
        j.lost = f"{j.label}: {'; '.join(problems)}; switch torque on to re-arm"
        return j.lost

    def _hardware_error(self, j: _Joint) -> tuple[str, ...]:
        reg = j.table.hardware_error
        if reg is None:
            return ("alert",)
        r = self._single_read(j, reg, 1 + self.bus.retries)
        if r.data is None:
            return ("alert",)
        return decode_hardware_error(from_le(r.data, 0, reg.size)) or ("alert",)

    def _state(self, j: _Joint, data: list[int] | None, now: float,
               errors: tuple[str, ...] = ()) -> JointState:
        t = j.table
        if data is None:
            return JointState(j.name, j.servo.id, None, None, None, None, None, None, errors,
                              j.fault, j.torque, now, j.lost is not None and j.fault == j.lost)
        base = t.telemetry.address

        def field(reg: Register) -> int:
            return from_le(data, reg.address - base, reg.size)

        d = j.servo.direction
        return JointState(
            name=j.name, servo_id=j.servo.id,
            position_rad=j.rad(_signed_position(field(t.present_position), t)),
            velocity_rad_s=decode_present_speed(field(t.present_speed), t, d),
            load=decode_load(field(t.present_load), t, d),
            current_a=decode_current_a(field(t.present_load), t, d),
            voltage_v=decode_voltage(field(t.present_voltage)),
            temperature_c=decode_temperature(field(t.present_temperature)),
            errors=errors, fault=j.fault,
            torque_enabled=j.torque if j.torque_read is None else j.torque_read, stamp=now,
            torque_lost=j.lost is not None and j.fault == j.lost,
        )

    def _hold(self, joints: list[_Joint], readings: dict[str, _Reading]) -> None:
        """Goal := present position (at the joint's top speed) on the given servos."""
        goals: dict[str, tuple[int, int]] = {}
        for j in joints:
            data = readings[j.name].data
            if data is None:
                continue
            reg = j.table.present_position
            ticks = _signed_position(from_le(data, reg.address - j.table.telemetry.address,
                                             reg.size), j.table)
            ticks = min(max(ticks, j.table.min_tick), j.table.max_tick)
            goals[j.name] = (ticks, rad_s_to_speed_units(j.settings.max_speed_rad_s, j.table))
        self._sync_write_goals(goals)

    # --- commands ----------------------------------------------------------------------------

    def halt(self) -> dict[str, JointState]:
        """Stop where the arm is (emergency stop): read every joint and give each servo that
        answers its present position as goal. Torque stays on, so the arm does not drop.
        Never raises for bus faults.

        Returns:
            the state read, as :meth:`read_state`.
        """
        with self._lock:
            states = self.read_state()
            if self._port_ok:
                answered = [j for n, j in self._joints.items()
                            if states[n].position_rad is not None]
                try:
                    self._hold(answered, self._last_readings)
                except PORT_ERRORS as err:
                    self._port_failed(err)
            return states

    def write_goals(self, positions_rad: Mapping[str, float],
                    speeds_rad_s: Mapping[str, float] | None = None) -> None:
        """Send goal positions (and speeds) of some or all joints in one Sync Write.

        Every value is checked against the settings before anything is written.

        Args:
            positions_rad: joint name -> goal joint angle, rad.
            speeds_rad_s: joint name -> speed of the move, rad/s, in (0, max_speed_rad_s];
                a joint left out moves at its ``max_speed_rad_s``.

        Raises:
            ValueError: an unknown joint name.
            JointLimitError: a position outside ``limits_rad`` or a speed outside
                (0, ``max_speed_rad_s``]; ``field`` is ``"<joint>.position"`` or
                ``"<joint>.speed"``. Nothing is written.
            BusFaultError: a joint is faulted (the arm is halted) or the port failed.
        """
        speeds = dict(speeds_rad_s or {})
        for name in [*positions_rad, *speeds]:
            if name not in self._joints:
                raise ValueError(f"{name}: unknown joint; joints are "
                                 + ", ".join(self._joints))
        goals: dict[str, tuple[int, int]] = {}
        for name, q in positions_rad.items():
            j = self._joints[name]
            lo, hi = j.settings.limits_rad
            if not (math.isfinite(q) and lo - _LIMIT_ATOL <= q <= hi + _LIMIT_ATOL):
                raise JointLimitError(f"{name}.position", q, (lo, hi),
                                      f"{q} rad is outside the joint limits [{lo}, {hi}] rad")
            vmax = j.settings.max_speed_rad_s
            v = speeds.get(name, vmax)
            if not (math.isfinite(v) and 0 < v <= vmax):
                raise JointLimitError(f"{name}.speed", v, (0.0, vmax),
                                      f"{v} rad/s is outside (0, {vmax}] rad/s")
            q = min(max(q, lo), hi)
            goals[name] = (j.ticks(q), rad_s_to_speed_units(v, j.table))
        if not goals:
            return
        with self._lock:
            self._require_healthy("motion halted")
            try:
                self._sync_write_goals(goals)
            except PORT_ERRORS as err:
                self._port_failed(err)
                self._require_healthy("motion halted")

    def _sync_write_goals(self, goals: Mapping[str, tuple[int, int]]) -> None:
        by_block: dict[Register, list[tuple[_Joint, int, int]]] = {}
        for name, (ticks, units) in goals.items():
            j = self._joints[name]
            by_block.setdefault(j.table.goal_block, []).append((j, ticks, units))
        for block, items in by_block.items():
            group = sdk.GroupSyncWrite(self._port, self._ph, block.address, block.size)
            for j, ticks, units in items:
                group.addParam(j.servo.id, _goal_bytes(j.table, block, ticks, units))
            self._reset_busy()
            result = group.txPacket()
            if result != sdk.COMM_SUCCESS:
                raise SerialException(f"sync write failed: {self._ph.getTxRxResult(result)}")
            for j, ticks, units in items:
                j.goal = (ticks, units)

    def set_torque(self, joint: str, enabled: bool) -> None:
        """Switch a servo's torque on or off.

        Before switching on, the goal is set to the present position (at the joint's top
        speed), so that the servo holds where it is instead of jumping to an old goal. Switching
        on is also what re-arms a servo whose command registers read back changed (a latched
        fault, see the module docstring); on 1.0 its Torque Limit is restored from Max Torque.

        Raises:
            ValueError: an unknown joint name.
            BusFaultError: switching on a faulted joint, or the servo did not confirm.
        """
        if joint not in self._joints:
            raise ValueError(f"{joint}: unknown joint; joints are " + ", ".join(self._joints))
        j = self._joints[joint]
        with self._lock:
            action = f"torque {'on' if enabled else 'off'} refused"
            if self._port is None or not self._port_ok:
                raise BusFaultError({joint: j.fault or f"{j.label}: port not open"}, action)
            try:
                if enabled:
                    if j.fault is not None and j.fault != j.lost:
                        raise BusFaultError({joint: j.fault}, action)
                    r = self._single_read(j, j.table.telemetry, 1 + self.bus.retries)
                    if r.data is None:
                        raise BusFaultError({joint: f"{j.label}: {r.problem}"}, action)
                    hardware = [e for e in decode_status_error(r.error, self.bus.protocol)
                                if e in HARDWARE_FAULTS]
                    if hardware:
                        raise BusFaultError({joint: f"{j.label}: {', '.join(hardware)}"}, action)
                    self._hold([j], {joint: r})
                    if j.table.protocol == 1.0:
                        self._restore_torque_limit(j)
                problem = self._write_byte(j, j.table.torque_enable, 1 if enabled else 0)
            except PORT_ERRORS as err:
                self._port_failed(err)
                raise BusFaultError({joint: j.fault or str(err)}, action) from None
            if problem is not None:
                raise BusFaultError({joint: f"{j.label}: {problem}"}, action)
            j.torque = enabled
            j.torque_read = enabled
            if enabled and j.lost is not None:
                # re-armed, from where the servo is (the hold above)
                j.fault = j.lost = None

    def _restore_torque_limit(self, j: _Joint) -> None:
        """Torque Limit := Max Torque (an overload shutdown leaves it 0 on 1.0 servos)."""
        r = self._single_read(j, MAX_TORQUE_1, 1 + self.bus.retries)
        if r.data is None:
            raise BusFaultError({j.name: f"{j.label}: {r.problem}"}, "torque on refused")
        self._reset_busy()
        result, _ = self._ph.write2ByteTxRx(self._port, j.servo.id, TORQUE_LIMIT_1.address,
                                            from_le(r.data, 0, MAX_TORQUE_1.size))
        if result != sdk.COMM_SUCCESS:
            raise BusFaultError({j.name: f"{j.label}: torque limit not restored"},
                                "torque on refused")

    def _write_byte(self, j: _Joint, reg: Register, value: int) -> str | None:
        problem: str | None = None
        for _ in range(1 + self.bus.retries):
            self._reset_busy()
            result, error = self._ph.write1ByteTxRx(self._port, j.servo.id, reg.address, value)
            if result == sdk.COMM_SUCCESS:
                hardware = [e for e in decode_status_error(error, self.bus.protocol)
                            if e in HARDWARE_FAULTS or e == "alert"]
                return ", ".join(hardware) if hardware and value else None
            problem = _COMM_MESSAGES.get(result, self._ph.getTxRxResult(result))
        return problem

    # --- faults ------------------------------------------------------------------------------

    def faults(self) -> dict[str, str]:
        """joint name -> fault message, for the faulted joints."""
        with self._lock:
            return {n: j.fault for n, j in self._joints.items() if j.fault is not None}

    def _require_healthy(self, action: str) -> None:
        if self._port is None:
            raise BusFaultError({n: f"{j.label}: bus not open" for n, j in self._joints.items()},
                                action)
        faults = {n: j.fault for n, j in self._joints.items() if j.fault is not None}
        if faults:
            raise BusFaultError(faults, action)

    def _reset_busy(self) -> None:
        # the SDK leaves is_using set when an exception escapes a transaction
        if self._port is not None:
            self._port.is_using = False

    def _port_failed(self, err: BaseException) -> None:
        for j in self._joints.values():
            j.fault = f"{j.label}: port {self.bus.port} failed ({_describe(err)})"
        self._port_ok = False
        if self._port is not None:
            _close_quietly(self._port)

    def _reconnect(self, now: float) -> bool:
        if now - self._last_reconnect < self.reconnect_interval_s:
            return False
        self._last_reconnect = now
        port = self._port
        assert port is not None
        _close_quietly(port)
        try:
            if not port.setBaudRate(self.bus.baud_rate):
                return False
        except PORT_ERRORS as err:
            for j in self._joints.values():
                j.fault = f"{j.label}: port {self.bus.port} unavailable ({_describe(err)})"
            return False
        self._port_ok = True
        return True


def _describe(err: BaseException) -> str:
    # termios.error carries (errno, text) without formatting it
    if isinstance(err, termios.error) and len(err.args) == 2:
        return f"[Errno {err.args[0]}] {err.args[1]}"
    return str(err)


def _close_quietly(port: _PortHandler) -> None:
    port.is_using = False
    if port.ser is not None:
        try:
            port.ser.close()
        except PORT_ERRORS:
            pass
    port.is_open = False


def _signed_position(raw: int, table: ControlTable) -> int:
    # 2.0 Present Position is a signed 32-bit value
    if table.protocol == 2.0 and raw & 0x80000000:
        return raw - (1 << 32)
    return raw


def _goal_bytes(table: ControlTable, block: Register, ticks: int, units: int) -> list[int]:
    out = [0] * block.size
    for reg, value in ((table.goal_position, ticks), (table.goal_speed, units)):
        off = reg.address - block.address
        out[off:off + reg.size] = list(value.to_bytes(reg.size, "little"))
    return out

