"""A Pioneer 3DX controller (P2OS/ARCOS) on a pseudo-terminal, for tests.

:class:`PioneerEmulator` opens a pty, keeps its own slave descriptor open, and exposes a
stable path (a symlink to the slave) for pyserial. A thread reads the master side:

* framing ``FA FB count payload checksum``; the checksum is computed here independently of
  ``server.base.p2os`` (16-bit big-endian words summed, an odd last byte XORed, sent high
  byte first); a packet with a bad checksum is counted in :attr:`bad_packets` and ignored;
* the handshake: SYNC0, SYNC1, SYNC2 echoed (SYNC2 with name, class and subclass), then OPEN
  starts a standard SIP every :attr:`sip_period_s`; CLOSE stops it and goes back to NOCONN;
* motion: ENABLE, SETV, SETA (positive: acceleration, negative: deceleration), VEL (mm/s),
  MOVE (mm, relative), STOP; the odometry integrates the commanded velocity in 5 ms steps
  with those limits, by wall time;
* :attr:`commands`: every (number, argument) received once open, and when
  (:attr:`command_times`), for the tests to inspect;
* faults: :attr:`silent` (hears, executes, but sends nothing), :meth:`unplug` / :meth:`replug`.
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

STEP_S = 0.005


def _checksum(payload: bytes) -> int:
    words = [payload[i] * 256 + payload[i + 1] for i in range(0, len(payload) - 1, 2)]
    c = sum(words) % 65536
    return c ^ payload[-1] if len(payload) % 2 else c


def _frame(payload: bytes) -> bytes:
    c = _checksum(payload)
    return bytes([0xFA, 0xFB, len(payload) + 2, *payload, c // 256, c % 256])


class PioneerEmulator:
    def __init__(self, sip_period_s: float = 0.1, x_mm: float = 0.0,
                 first_sip_delay_s: float = 0.0) -> None:
        self.sip_period_s = sip_period_s
        # a real robot's SIP clock runs free: its first SIP comes up to a period after OPEN
        self.first_sip_delay_s = first_sip_delay_s
        self.opened_at = 0.0
        self.lock = threading.Lock()
        self.state = "noconn"  # noconn, sync0, sync1, sync2, open
        self.commands: list[tuple[int, int | None]] = []
        self.command_times: list[float] = []  # time.monotonic() of each of ``commands``
        self.bad_packets = 0
        self.silent = False
        self.enabled = False
        self.x_mm = x_mm
        self.v_mm_s = 0.0
        self.v_target = 0.0
        self.goal_mm: float | None = None
        self.max_speed = 500.0
        self.accel = 300.0
        self.decel = 300.0
        self.sips_sent = 0
        self._dir = tempfile.mkdtemp(prefix="pioneer-emu-")
        self.port = os.path.join(self._dir, "ttyPIONEER")
        self._master = self._slave = -1
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._plug()

    # -- life cycle ------------------------------------------------------------------------

    def _plug(self) -> None:
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        if os.path.lexists(self.port):
            os.unlink(self.port)
        os.symlink(os.ttyname(self._slave), self.port)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="pioneer-emulator", daemon=True)
        self._thread.start()

    def unplug(self) -> None:
        """The adapter vanishes: the path disappears and the open port fails."""
        if self._thread is not None:
            self._stop.set()
            self._thread.join(timeout=5)
            self._thread = None
        for fd in (self._master, self._slave):
            if fd >= 0:
                os.close(fd)
        self._master = self._slave = -1
        if os.path.lexists(self.port):
            os.unlink(self.port)
        with self.lock:
            self.state = "noconn"  # the robot's side of the link is gone too

    def replug(self) -> None:
        if self._thread is None:
            self._plug()

    def close(self) -> None:
        self.unplug()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> PioneerEmulator:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def received_at(self, number: int) -> list[float]:
        """When each command ``number`` arrived, ``time.monotonic()``."""
        with self.lock:
            return [t for (n, _), t in zip(self.commands, self.command_times, strict=True)
                    if n == number]

    def received(self, number: int) -> list[int | None]:
        with self.lock:
            return [a for n, a in self.commands if n == number]

    # -- the thread ------------------------------------------------------------------------

    def _run(self) -> None:
        buf = bytearray()
        master = self._master
        last = next_sip = time.monotonic()
        while not self._stop.is_set():
            ready, _, _ = select.select([master], [], [], STEP_S)
            out = bytearray()
            if ready:
                try:
                    buf += os.read(master, 4096)
                except OSError:
                    buf.clear()
                with self.lock:
                    for payload in self._packets(buf):
                        out += self._handle(payload)
            now = time.monotonic()
            with self.lock:
                while last + STEP_S <= now:
                    self._integrate(STEP_S)
                    last += STEP_S
                if self.state == "open" and now >= next_sip \
                        and now >= self.opened_at + self.first_sip_delay_s:
                    next_sip = now + self.sip_period_s
                    if not self.silent:
                        out += _frame(self._sip())
                        self.sips_sent += 1
                if self.silent:
                    out.clear()
            if out:
                try:
                    os.write(master, bytes(out))
                except OSError:
                    pass

    def _packets(self, buf: bytearray) -> list[bytes]:
        found = []
        while True:
            i = buf.find(b"\xfa\xfb")
            if i < 0 or len(buf) < i + 3:
                return found
            del buf[:i]
            n = buf[2]
            if len(buf) < 3 + n:
                return found
            payload, check = bytes(buf[3:1 + n]), buf[1 + n] * 256 + buf[2 + n]
            if check != _checksum(payload):
                self.bad_packets += 1
                del buf[:2]
                continue
            del buf[:3 + n]
            found.append(payload)

    def _handle(self, payload: bytes) -> bytes:
        number = payload[0]
        arg: int | None = None
        if len(payload) >= 4 and payload[1] in (0x3B, 0x1B):
            arg = payload[2] | payload[3] << 8
            if payload[1] == 0x1B:
                arg = -arg
        if self.state != "open":
            steps = {"noconn": 0, "sync0": 1, "sync1": 2}
            if steps.get(self.state) == number:
                self.state = ("sync0", "sync1", "sync2")[number]
                if number == 2:
                    return _frame(b"\x02Emulated\0Pioneer\0p3dx\0")
                return _frame(bytes([number]))
            if self.state == "sync2" and number == 1:
                self.state = "open"
                self.opened_at = time.monotonic()
            elif number == 0 and self.state != "noconn":
                self.state = "sync0"
                return _frame(b"\x00")
            return b""
        self.commands.append((number, arg))
        self.command_times.append(time.monotonic())
        if number == 2:  # CLOSE
            self.state = "noconn"
            self.v_target, self.goal_mm = 0.0, None
        elif number == 4:
            self.enabled = bool(arg)
        elif number == 5 and arg:
            if arg > 0:
                self.accel = float(arg)
            else:
                self.decel = float(-arg)
        elif number == 6 and arg:
            self.max_speed = float(arg)
        elif number == 11 and arg is not None:
            self.goal_mm = None
            self.v_target = max(-self.max_speed, min(self.max_speed, float(arg)))
        elif number == 8 and arg is not None:
            self.goal_mm = self.x_mm + arg
        elif number == 29:
            self.goal_mm, self.v_target = None, 0.0
        return b""

    def _integrate(self, dt: float) -> None:
        if not self.enabled:
            self.v_mm_s = 0.0
            return
        if self.goal_mm is not None:
            rest = self.goal_mm - self.x_mm
            if abs(rest) < 1.0 and abs(self.v_mm_s) < self.decel * dt * 2:
                self.x_mm, self.v_mm_s, self.goal_mm, self.v_target = self.goal_mm, 0, None, 0
                return
            reach = math.sqrt(2 * self.decel * abs(rest))
            self.v_target = math.copysign(min(self.max_speed, reach), rest)
        speeding_up = abs(self.v_target) > abs(self.v_mm_s) and self.v_target * self.v_mm_s >= 0
        a = (self.accel if speeding_up else self.decel) * dt
        v = self.v_mm_s + max(-a, min(a, self.v_target - self.v_mm_s))
        self.x_mm += 0.5 * (self.v_mm_s + v) * dt
        self.v_mm_s = v

    def _sip(self) -> bytes:
        x = round(self.x_mm) % 4096
        v = round(self.v_mm_s)
        moving = 0x33 if abs(self.v_mm_s) > 0.5 else 0x32

        def s16(value: int) -> bytes:
            return (value & 0xFFFF).to_bytes(2, "little")

        # type, xpos, ypos, th, lvel, rvel, battery (12.5 V), stall, control, flags, compass,
        # sonar count 0
        return (bytes([moving]) + s16(x) + s16(0) + s16(0) + s16(v) + s16(v) + bytes([125])
                + s16(0) + s16(0) + s16(0) + bytes([0, 0]))
