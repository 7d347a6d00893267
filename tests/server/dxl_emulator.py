"""A Dynamixel servo bus on a pseudo-terminal, for tests and benchmarks.

:class:`DxlBusEmulator` opens a pty, keeps its own slave descriptor open (without one, reads
on the master give EIO, and the SDK closes and reopens the port when it sets the baud rate)
and exposes a stable path (a symlink to the slave, like ``/dev/serial/by-id/...``) for the SDK
to open. A thread reads the master side and answers as the servos would:

* protocol 1.0 — ``FF FF id len instr params checksum``; protocol 2.0 — ``FF FF FD 00 id
  len_l len_h instr params crc_l crc_h`` with CRC-16 (polynomial 0x8005) and byte stuffing
  (``FF FF FD`` → ``FF FF FD FD``) removed on reception and added to replies;
* PING, READ, WRITE, SYNC_WRITE, SYNC_READ (2.0), BULK_READ (1.0 for MX models only, as the
  real AX series; and 2.0); a bad instruction checksum/CRC is answered with the checksum
  (1.0) or CRC (2.0) error;
* one register file per servo, initialised from its control table; with torque on, present
  position moves toward the goal at the goal speed (Moving Speed / Profile Velocity, 0 meaning
  the top speed), capped at the model's no-load speed, by wall time, at each read;
* faults per servo (:meth:`DxlBusEmulator.set_fault`): ``silent`` (neither hears nor
  answers), ``corrupt`` (answers with a bad checksum/CRC), ``errors`` (hardware error bits
  in every status packet; on 2.0 the alert bit and Hardware Error Status), ``delay_ms``
  (answers late; a late answer still pending when the next instruction packet arrives is
  lost, as it would collide with it); and :meth:`DxlBusEmulator.unplug` /
  :meth:`DxlBusEmulator.replug` (the adapter vanishes: the SDK's port gives EIO; then a new
  pty appears behind the same path); :meth:`DxlBusEmulator.power_cycle` (RAM back to its
  power-on values: torque off, goal speed 0) and :meth:`DxlBusEmulator.overload_shutdown`
  (the alarm: the overload bit, torque off, on 1.0 Torque Limit 0).

There is no baud-rate timing: bytes cross the pty as fast as the kernel moves them.
"""

from __future__ import annotations

import math
import os
import select
import shutil
import tempfile
import threading
import time
import tty
from collections import deque
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

from server.backends.dynamixel.control_tables import (
    BAUD_REGISTER_1,
    BAUD_REGISTER_2,
    ERROR_BITS_1,
    HARDWARE_ERROR_BITS_2,
    ControlTable,
    control_table,
    encode_present_speed,
)

INST_PING, INST_READ, INST_WRITE = 0x01, 0x02, 0x03
INST_SYNC_READ, INST_SYNC_WRITE, INST_BULK_READ = 0x82, 0x83, 0x92
INST_STATUS = 0x55
BROADCAST = 0xFE
# protocol 1.0 error bits / 2.0 error numbers the emulator answers with
ERR1_CHECKSUM, ERR1_INSTRUCTION = 16, 64
ERR2_INSTRUCTION, ERR2_CRC, ERR2_DATA_LENGTH = 2, 3, 5
_BITS_1 = {name: bit for bit, name in ERROR_BITS_1.items()}
_BITS_2 = {name: bit for bit, name in HARDWARE_ERROR_BITS_2.items()}


# --- framing ---------------------------------------------------------------------------------

def checksum1(body: bytes | bytearray) -> int:
    """Protocol 1.0 checksum of id, length, instruction/error and parameters."""
    return ~sum(body) & 0xFF


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        crc = i << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes | bytearray) -> int:
    """CRC-16 of protocol 2.0 (polynomial 0x8005, initial value 0, no reflection)."""
    crc = 0
    for b in data:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]) & 0xFFFF
    return crc


def stuff(body: bytes | bytearray) -> bytes:
    """Insert 0xFD after every ``FF FF FD`` of a 2.0 packet's instruction…parameters."""
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes | bytearray) -> bytes:
    """Inverse of :func:`stuff`: drop the 0xFD that follows each ``FF FF FD``."""
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if body[i] == 0xFD and out[-3:-1] == b"\xff\xff" and len(out) >= 3 \
                and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def packet1(servo_id: int, instr_or_error: int, params: bytes = b"") -> bytes:
    body = bytes([servo_id, len(params) + 2, instr_or_error]) + params
    return b"\xff\xff" + body + bytes([checksum1(body)])


def packet2(servo_id: int, instr: int, params: bytes = b"") -> bytes:
    body = stuff(bytes([instr]) + params)
    head = b"\xff\xff\xfd\x00" + bytes([servo_id]) + (len(body) + 2).to_bytes(2, "little")
    crc = crc16(head + body)
    return head + body + crc.to_bytes(2, "little")


# --- servos ----------------------------------------------------------------------------------

@dataclass
class ServoFaults:
    silent: bool = False
    corrupt: bool = False
    errors: frozenset[str] = frozenset()
    delay_s: float = 0.0


@dataclass(frozen=True)
class WriteRecord:
    """A register write the emulator executed: instruction name, servo id, address, bytes."""

    instruction: str
    servo_id: int
    address: int
    data: bytes


class EmulatedServo:
    """Register file and motion of one servo."""

    def __init__(self, servo_id: int, table: ControlTable, initial_tick: int | None = None):
        self.id = servo_id
        self.table = table
        self.regs = bytearray(256 if table.protocol == 1.0 else 1024)
        self.faults = ServoFaults()
        t = table
        tick = t.centre_tick if initial_tick is None else initial_tick
        self.set(0, 2, t.model_number)
        self.set(t.id.address, 1, servo_id)
        if t.protocol == 1.0:
            self.set(2, 1, 36)  # firmware
            self.set(t.baud_rate.address, 1, BAUD_REGISTER_1[1000000])
            self.set(6, 2, t.min_tick)  # CW angle limit
            self.set(8, 2, t.max_tick)  # CCW angle limit (both 0 would be wheel mode)
            self.set(11, 1, 80)  # highest limit temperature
            self.set(14, 2, 1023)  # max torque
            self.set(16, 1, 2)  # status return level: answer every instruction
            self.set(34, 2, 1023)  # torque limit
        else:
            self.set(6, 1, 46)  # firmware
            self.set(t.baud_rate.address, 1, BAUD_REGISTER_2[1000000])
            self.set(11, 1, 3)  # operating mode: position control
            self.set(31, 1, 80)  # temperature limit
            self.set(38, 2, t.current_limit_units)
            self.set(44, 4, 200)  # velocity limit
            self.set(48, 4, t.max_tick)
            self.set(52, 4, t.min_tick)
            self.set(68, 1, 2)  # status return level
        self.set(t.goal_position.address, t.goal_position.size, tick)
        self.set(t.present_voltage.address, t.present_voltage.size, 120)  # 12.0 V
        self.set(t.present_temperature.address, 1, 35)
        self.position = float(tick)
        self.velocity_ticks_s = 0.0
        self._t = time.monotonic()
        self._write_present()

    def get(self, address: int, size: int) -> int:
        return int.from_bytes(self.regs[address:address + size], "little")

    def set(self, address: int, size: int, value: int) -> None:
        self.regs[address:address + size] = (value & ((1 << (8 * size)) - 1)).to_bytes(
            size, "little")

    @property
    def torque_enabled(self) -> bool:
        return self.get(self.table.torque_enable.address, 1) == 1

    @property
    def goal_tick(self) -> int:
        return self.get(self.table.goal_position.address, self.table.goal_position.size)

    @property
    def speed_cap_ticks_s(self) -> float:
        t = self.table
        units = self.get(t.goal_speed.address, t.goal_speed.size)
        rpm = t.no_load_speed_rpm if units == 0 else min(units * t.speed_unit_rpm,
                                                         t.no_load_speed_rpm)
        return rpm / 60 * (2 * math.pi / t.rad_per_tick)

    def update(self, now: float | None = None) -> None:
        """Move present position toward the goal by the wall time since the last update."""
        now = time.monotonic() if now is None else now
        dt, self._t = max(now - self._t, 0.0), now
        if self.torque_enabled and dt > 0:
            err = self.goal_tick - self.position
            step = self.speed_cap_ticks_s * dt
            if abs(err) <= step:
                self.position = float(self.goal_tick)
                self.velocity_ticks_s = 0.0
            else:
                self.position += math.copysign(step, err)
                self.velocity_ticks_s = math.copysign(self.speed_cap_ticks_s, err)
        elif not self.torque_enabled:
            self.velocity_ticks_s = 0.0
        self._write_present()

    def _write_present(self) -> None:
        t = self.table
        self.set(t.present_position.address, t.present_position.size, round(self.position))
        speed_rad_s = self.velocity_ticks_s * t.rad_per_tick
        self.set(t.present_speed.address, t.present_speed.size,
                 encode_present_speed(speed_rad_s, t))
        self.set(122 if t.protocol == 2.0 else 46, 1, 1 if self.velocity_ticks_s else 0)
        if t.hardware_error is not None:
            bits = sum(_BITS_2[e] for e in self.faults.errors if e in _BITS_2)
            self.set(t.hardware_error.address, 1, bits)

    def read(self, address: int, size: int) -> bytes:
        self.update()
        return bytes(self.regs[address:address + size])

    def write(self, address: int, data: bytes) -> None:
        self.update()
        self.regs[address:address + len(data)] = data
        t = self.table
        goal = self.goal_tick
        clamped = min(max(goal, t.min_tick), t.max_tick)
        if clamped != goal:  # the servo ignores goals beyond its angle limits
            self.set(t.goal_position.address, t.goal_position.size, clamped)

    def status_error(self) -> int:
        """The error byte of this servo's status packets."""
        if self.table.protocol == 1.0:
            return sum(_BITS_1[e] for e in self.faults.errors if e in _BITS_1)
        return 0x80 if any(e in _BITS_2 for e in self.faults.errors) else 0


# --- the bus ---------------------------------------------------------------------------------

@dataclass
class _Pending:
    due: float
    data: bytes


@dataclass
class EmulatorStats:
    packets: int = 0
    bad_packets: int = 0
    replies: int = 0
    dropped_replies: int = 0
    bytes_in: int = 0  # instruction bytes received
    bytes_out: int = 0  # status bytes sent
    instructions: list[tuple[int, int]] = field(default_factory=list)  # (instr, id)


class DxlBusEmulator:
    """Servos answering on a pseudo-terminal.

    Args:
        protocol: 1.0 or 2.0 (one protocol per bus, as on a real bus).
        servos: id -> model name (``"MX-28"``, ``"AX-12"``, ``"XM430-W350"``).
        initial_ticks: id -> starting present position (default: the centre tick).

    Use as a context manager or call :meth:`close`; :attr:`port` is the path to open.
    """

    def __init__(self, protocol: float, servos: Mapping[int, str],
                 initial_ticks: Mapping[int, int] | None = None) -> None:
        if protocol not in (1.0, 2.0):
            raise ValueError(f"protocol: {protocol} is not 1.0 or 2.0")
        self.protocol = protocol
        self.servos: dict[int, EmulatedServo] = {}
        for sid, model in servos.items():
            table = control_table(model)
            if table.protocol != protocol:
                raise ValueError(f"servo {sid}: {model} does not speak protocol {protocol}")
            self.servos[sid] = EmulatedServo(sid, table, (initial_ticks or {}).get(sid))
        self.lock = threading.Lock()
        self.writes: list[WriteRecord] = []
        self.stats = EmulatorStats()
        self._dir = tempfile.mkdtemp(prefix="dxl-emu-")
        self.port = os.path.join(self._dir, "ttyDXL0")
        self._master = -1
        self._slave = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._plug()

    @property
    def thread_id(self) -> int | None:
        """The kernel's id of the thread that answers the bus (for a scheduling policy: the
        bench runs it as a real-time thread, as hardware answers in its own time)."""
        return self._thread.native_id if self._thread is not None else None

    # --- life cycle --------------------------------------------------------------------------

    def _plug(self) -> None:
        self._master, self._slave = os.openpty()
        # raw before anyone opens it: no echo of our replies, no CR/LF translation
        tty.setraw(self._slave)
        self.device = os.ttyname(self._slave)
        if os.path.lexists(self.port):
            os.unlink(self.port)
        os.symlink(self.device, self.port)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="dxl-emulator", daemon=True)
        self._thread.start()

    def _unplug(self) -> None:
        if self._thread is not None:
            self._stop.set()
            os.write(self._wake_w, b"x")
            self._thread.join(timeout=5)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if os.path.lexists(self.port):
            os.unlink(self.port)

    def unplug(self) -> None:
        """The adapter vanishes: the path disappears and the open port gives EIO."""
        self._unplug()

    def replug(self) -> None:
        """A new adapter appears behind the same path (a new pty); servos keep their state."""
        if self._thread is None:
            self._plug()

    def close(self) -> None:
        self._unplug()
        for fd in (self._wake_r, self._wake_w):
            try:
                os.close(fd)
            except OSError:
                pass
        self._wake_r = self._wake_w = -1
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> DxlBusEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # --- test hooks --------------------------------------------------------------------------

    def set_fault(self, servo_id: int, *, silent: bool | None = None,
                  corrupt: bool | None = None, errors: Iterable[str] | None = None,
                  delay_ms: float | None = None) -> None:
        """Change the injected faults of one servo (arguments left None stay as they are)."""
        with self.lock:
            f = self.servos[servo_id].faults
            if silent is not None:
                f.silent = silent
            if corrupt is not None:
                f.corrupt = corrupt
            if errors is not None:
                names = frozenset(errors)
                known = set(_BITS_1) | set(_BITS_2)
                if not names <= known:
                    raise ValueError(f"errors: unknown {sorted(names - known)}")
                f.errors = names
            if delay_ms is not None:
                f.delay_s = delay_ms / 1000

    def power_cycle(self, servo_id: int) -> None:
        """The servo loses power and comes back: its RAM is re-initialised as at power on —
        Torque Enable 0, goal speed 0 (the top speed), Goal Position := Present Position, on
        1.0 Torque Limit := Max Torque — and its injected faults are gone. It does not move."""
        with self.lock:
            s = self.servos[servo_id]
            s.update()
            t = s.table
            s.faults = ServoFaults()
            s.set(t.torque_enable.address, 1, 0)
            s.set(t.goal_speed.address, t.goal_speed.size, 0)
            s.set(t.goal_position.address, t.goal_position.size, round(s.position))
            if t.protocol == 1.0:
                s.set(34, 2, s.get(14, 2))
            s.velocity_ticks_s = 0.0
            s.update()

    def overload_shutdown(self, servo_id: int) -> None:
        """The overload alarm shuts the servo down: the overload error bit is set (until
        :meth:`clear_faults`), Torque Enable 0, and on 1.0 Torque Limit 0 (as an AX/MX does)."""
        self.set_fault(servo_id, errors=["overload"])
        with self.lock:
            s = self.servos[servo_id]
            s.update()
            s.set(s.table.torque_enable.address, 1, 0)
            if s.table.protocol == 1.0:
                s.set(34, 2, 0)
            s.update()

    def clear_faults(self) -> None:
        with self.lock:
            for s in self.servos.values():
                s.faults = ServoFaults()

    def register(self, servo_id: int, address: int, size: int) -> int:
        """A register's value now (present position updated first)."""
        with self.lock:
            s = self.servos[servo_id]
            s.update()
            return s.get(address, size)

    def poke(self, servo_id: int, address: int, size: int, value: int) -> None:
        """Set a register directly (not through the bus)."""
        with self.lock:
            self.servos[servo_id].set(address, size, value)

    # --- the thread --------------------------------------------------------------------------

    def _run(self) -> None:
        buf = bytearray()
        pending: deque[_Pending] = deque()
        master = self._master
        while not self._stop.is_set():
            timeout = max(pending[0].due - time.monotonic(), 0.0) if pending else None
            ready, _, _ = select.select([master, self._wake_r], [], [], timeout)
            if self._wake_r in ready:
                os.read(self._wake_r, 64)
                continue
            now = time.monotonic()
            if master in ready:
                with self.lock:
                    try:
                        chunk = os.read(master, 4096)
                    except OSError:  # no slave open: cannot happen while we hold ours
                        chunk = b""
                    if chunk and pending:  # a late answer would collide with the new packet
                        self.stats.dropped_replies += len(pending)
                        pending.clear()
                    buf.extend(chunk)
                    self.stats.bytes_in += len(chunk)
                    for servo_id, instr, params, ok in self._packets(buf):
                        due = now
                        try:
                            replies = self._handle(servo_id, instr, params, ok)
                        except (IndexError, ValueError):  # parameters too short: ignore it
                            self.stats.bad_packets += 1
                            continue
                        for delay, data in replies:
                            due = max(due, now + delay)
                            pending.append(_Pending(due, data))
                if not chunk:
                    time.sleep(0.001)
            while pending and pending[0].due <= time.monotonic():
                data = pending.popleft().data
                try:
                    os.write(master, data)
                except OSError:
                    pass
                with self.lock:
                    self.stats.replies += 1
                    self.stats.bytes_out += len(data)

    def _packets(self, buf: bytearray) -> list[tuple[int, int, bytes, bool]]:
        """Take the complete instruction packets out of ``buf``: (id, instr, params, ok)."""
        out: list[tuple[int, int, bytes, bool]] = []
        if self.protocol == 1.0:
            while True:
                i = buf.find(b"\xff\xff")
                if i < 0:
                    del buf[:-1 if buf[-1:] == b"\xff" else len(buf)]
                    return out
                del buf[:i]
                if len(buf) < 4:
                    return out
                if buf[2] == 0xFF or buf[3] < 2:
                    del buf[0]
                    continue
                total = buf[3] + 4
                if len(buf) < total:
                    return out
                pkt = bytes(buf[:total])
                del buf[:total]
                ok = checksum1(pkt[2:-1]) == pkt[-1]
                out.append((pkt[2], pkt[4], pkt[5:-1], ok))
        while True:
            i = buf.find(b"\xff\xff\xfd")
            if i < 0:
                keep = 2 if buf[-2:] == b"\xff\xff" else 1 if buf[-1:] == b"\xff" else 0
                del buf[:len(buf) - keep]
                return out
            del buf[:i]
            if len(buf) < 7:
                return out
            length = int.from_bytes(buf[5:7], "little")
            if buf[3] != 0x00 or length < 3:
                del buf[0]
                continue
            total = 7 + length
            if len(buf) < total:
                return out
            pkt = bytes(buf[:total])
            del buf[:total]
            ok = crc16(pkt[:-2]) == int.from_bytes(pkt[-2:], "little")
            body = unstuff(pkt[7:-2])
            out.append((pkt[4], body[0], body[1:], ok))

    # --- instructions (called with self.lock held) --------------------------------------------

    def _status(self, s: EmulatedServo, params: bytes = b"", error: int = 0) -> tuple[float,
                                                                                      bytes]:
        error |= s.status_error()
        if self.protocol == 1.0:
            data = bytearray(packet1(s.id, error, params))
        else:
            data = bytearray(packet2(s.id, INST_STATUS, bytes([error]) + params))
        if s.faults.corrupt:
            data[-1] ^= 0x5A
        return s.faults.delay_s, bytes(data)

    def _listening(self, servo_id: int) -> EmulatedServo | None:
        s = self.servos.get(servo_id)
        return None if s is None or s.faults.silent else s

    def _handle(self, servo_id: int, instr: int, params: bytes,
                ok: bool) -> list[tuple[float, bytes]]:
        self.stats.packets += 1
        self.stats.instructions.append((instr, servo_id))
        p1 = self.protocol == 1.0
        if not ok:
            self.stats.bad_packets += 1
            s = self._listening(servo_id)
            if s is None:
                return []
            return [self._status(s, error=ERR1_CHECKSUM if p1 else ERR2_CRC)]
        if instr == INST_SYNC_WRITE and servo_id == BROADCAST:
            self._sync_write(params)
            return []
        if instr in (INST_SYNC_READ, INST_BULK_READ) and servo_id == BROADCAST:
            return self._group_read(instr, params)
        if servo_id == BROADCAST:
            if instr == INST_PING and not p1:
                return [self._ping(s) for s in self.servos.values() if not s.faults.silent]
            if instr == INST_WRITE:
                for s in self.servos.values():
                    if not s.faults.silent:
                        self._write(s, params, "WRITE")
            return []
        s = self._listening(servo_id)
        if s is None:
            return []
        if instr == INST_PING:
            return [self._ping(s)]
        expected = {INST_READ: 2 if p1 else 4}.get(instr)
        if expected is not None and len(params) != expected or \
                instr == INST_WRITE and len(params) < (2 if p1 else 3):
            self.stats.bad_packets += 1
            return [] if p1 else [self._status(s, error=ERR2_DATA_LENGTH)]
        if instr == INST_READ:
            addr, size = (params[0], params[1]) if p1 else (
                int.from_bytes(params[0:2], "little"), int.from_bytes(params[2:4], "little"))
            return [self._status(s, s.read(addr, size))]
        if instr == INST_WRITE:
            self._write(s, params, "WRITE")
            return [self._status(s)]
        return [self._status(s, error=ERR1_INSTRUCTION if p1 else ERR2_INSTRUCTION)]

    def _ping(self, s: EmulatedServo) -> tuple[float, bytes]:
        if self.protocol == 1.0:
            return self._status(s)
        # the model number register, so that a test can make a servo pose as another model
        return self._status(s, s.get(0, 2).to_bytes(2, "little") + bytes([s.get(6, 1)]))

    def _write(self, s: EmulatedServo, params: bytes, name: str) -> None:
        if self.protocol == 1.0:
            addr, data = params[0], params[1:]
        else:
            addr, data = int.from_bytes(params[0:2], "little"), params[2:]
        s.write(addr, bytes(data))
        self.writes.append(WriteRecord(name, s.id, addr, bytes(data)))

    def _sync_write(self, params: bytes) -> None:
        if self.protocol == 1.0:
            addr, size, rest = params[0], params[1], params[2:]
        else:
            addr = int.from_bytes(params[0:2], "little")
            size = int.from_bytes(params[2:4], "little")
            rest = params[4:]
        for i in range(0, len(rest) - size, size + 1):
            s = self._listening(rest[i])
            if s is not None:
                data = bytes(rest[i + 1:i + 1 + size])
                s.write(addr, data)
                self.writes.append(WriteRecord("SYNC_WRITE", s.id, addr, data))

    def _group_read(self, instr: int, params: bytes) -> list[tuple[float, bytes]]:
        items: list[tuple[int, int, int]] = []  # (id, address, size)
        if instr == INST_SYNC_READ:
            if self.protocol == 1.0:
                return []  # not a protocol 1.0 instruction
            addr = int.from_bytes(params[0:2], "little")
            size = int.from_bytes(params[2:4], "little")
            items = [(sid, addr, size) for sid in params[4:]]
        elif self.protocol == 1.0:
            body = params[1:]  # params[0] is 0x00
            items = [(body[i + 1], body[i + 2], body[i]) for i in range(0, len(body) - 2, 3)]
        else:
            items = [(params[i], int.from_bytes(params[i + 1:i + 3], "little"),
                      int.from_bytes(params[i + 3:i + 5], "little"))
                     for i in range(0, len(params) - 4, 5)]
        replies = []
        for sid, addr, size in items:
            s = self._listening(sid)
            if s is None:
                continue
            if self.protocol == 1.0 and instr == INST_BULK_READ and not s.table.supports_bulk_read:
                continue  # AX series: Bulk Read is an MX/X instruction
            replies.append(self._status(s, s.read(addr, size)))
        return replies
