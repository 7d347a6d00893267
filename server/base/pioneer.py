"""A Pioneer 3DX base over its serial port: the P2OS/ARCOS client (``server.base.p2os``).

Opening: ``SYNC0``, ``SYNC1``, ``SYNC2`` (each echoed by the robot; the SYNC2 reply carries its
name, class and subclass), ``OPEN``, ``PULSE``, ``ENABLE 1`` (the motors), then ``SETV`` and
``SETA`` (acceleration and deceleration) from the settings, so that the robot's own ramps
respect them. From ``OPEN`` on the robot sends a standard SIP about every 100 ms. A velocity
is ``VEL`` (mm/s), a move ``MOVE`` (mm), a stop ``STOP``; ``PULSE`` every
:data:`PULSE_PERIOD_S` keeps the robot's own watchdog (2 s) from stopping it.

The piste position is the odometry's x (mm, wrapped modulo 4096 in the SIP: unwrapped here)
from where the base was at opening; the base is driven straight along the piste.

Faults, as for the servos (``server/backends/dynamixel/bus.py``): :meth:`PioneerDrive.read`
never raises, it reports. No SIP for ``sip_timeout_s`` is a fault (the server halts the base
and refuses commands); it clears when SIPs come again. A port error (the adapter unplugged)
closes the port; it is reopened every ``reconnect_interval_s`` with a new handshake, keeping the
position continuous: the base stays faulted (refuses motion) until the first SIP after the
handshake, which is the new zero of the robot's odometry. Writes that time out are retried
``retries`` times. Everything runs on the control-loop thread except a reconnection's
handshake (up to a few ``timeout_s``), which runs on a thread of its own so that the arm's
loop never waits for it; one lock guards the port.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable
from typing import Any

import serial

from protocol.settings import BaseSettings
from server.backends.interface import BackendError
from server.base import p2os
from server.base.drive import BaseDrive, BaseReading

log = logging.getLogger("avatar.base.pioneer")
PULSE_PERIOD_S = 0.5
SIP_PERIOD_S = 0.1


class PioneerDrive(BaseDrive):
    mode = "pioneer"
    # a SIP every 100 ms, and the command takes a SIP to show: brake this much earlier
    latency_s = 2 * SIP_PERIOD_S

    def __init__(self, settings: BaseSettings,
                 serial_factory: Callable[..., Any] = serial.Serial) -> None:
        assert settings.port is not None
        self.settings = settings
        self._factory = serial_factory
        self._lock = threading.Lock()
        self.port: Any = None
        self.parser = p2os.Parser()
        self.x_mm = 0.0
        self.heading_rad = 0.0
        self.velocity_m_s = 0.0
        self.battery_v: float | None = None
        self.robot_name: str | None = None
        self._raw_x: int | None = None
        self._heading0: float | None = None
        self._last_sip = time.monotonic()
        self._last_pulse = 0.0
        self._next_reconnect = 0.0
        self._reconnecting: threading.Thread | None = None
        self.port_error: str | None = None
        self._closed = False
        try:
            self._connect()
        except (serial.SerialException, OSError, BackendError) as err:
            self._drop_port()
            raise BackendError(f"base.port {settings.port}: cannot open the Pioneer: "
                               f"{err}") from None

    # -- BaseDrive -------------------------------------------------------------------------

    def read(self) -> BaseReading:
        return BaseReading(position_m=self.x_mm / 1000.0, heading_rad=self.heading_rad,
                           velocity_m_s=self.velocity_m_s, fault=self._fault())

    def set_velocity(self, velocity_m_s: float) -> None:
        self._send(p2os.VEL, round(velocity_m_s * 1000))

    def move(self, distance_m: float) -> None:
        self._send(p2os.MOVE, round(distance_m * 1000))

    def stop(self) -> None:
        self._send(p2os.STOP)

    def step(self, dt_s: float) -> None:
        now = time.monotonic()
        with self._lock:
            if self.port is None:
                # the handshake blocks for up to a few timeouts: never on the control loop
                if not self._closed and now >= self._next_reconnect and (
                        self._reconnecting is None or not self._reconnecting.is_alive()):
                    self._next_reconnect = now + self.settings.reconnect_interval_s
                    self._reconnecting = threading.Thread(target=self._reconnect,
                                                          name="pioneer-reconnect", daemon=True)
                    self._reconnecting.start()
                return
            try:
                waiting = self.port.in_waiting
                data = self.port.read(waiting) if waiting else b""
            except (serial.SerialException, OSError) as err:
                self._lost(err)
                return
        for payload in self.parser.feed(data):
            self._handle(payload)
        if now - self._last_pulse > PULSE_PERIOD_S:
            self._send(p2os.PULSE)

    def close(self) -> None:
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self.port is not None:
                try:
                    self.port.write(p2os.command(p2os.STOP) + p2os.command(p2os.CLOSE))
                    self.port.flush()
                except (serial.SerialException, OSError):
                    pass
            self._drop_port()

    # -- internals -------------------------------------------------------------------------

    def _fault(self) -> str | None:
        if self.port_error is not None:
            return self.port_error
        silent = time.monotonic() - self._last_sip
        if silent > self.settings.sip_timeout_s:
            return (f"no SIP from the Pioneer for {silent:.2f} s "
                    f"(sip_timeout_s = {self.settings.sip_timeout_s} s)")
        return None

    def _handle(self, payload: bytes) -> None:
        sip = p2os.parse_sip(payload)
        if sip is None:
            return
        self._last_sip = time.monotonic()
        if self._raw_x is not None:
            self.x_mm += p2os.position_change(self._raw_x, sip.x_raw)
        else:
            # the first SIP of a connection: the zero is taken, motion may resume (the fault
            # of a port that failed again meanwhile is a new one, set by _lost)
            with self._lock:
                if self.port_error is not None and self.port_error.endswith("first SIP"):
                    self.port_error = None
        self._raw_x = sip.x_raw
        if self._heading0 is None:
            self._heading0 = sip.heading_rad
        d = sip.heading_rad - self._heading0
        self.heading_rad = math.atan2(math.sin(d), math.cos(d))
        self.velocity_m_s = sip.velocity_m_s
        self.battery_v = sip.battery_v

    def _send(self, number: int, arg: int | None = None) -> None:
        data = p2os.command(number, arg)
        with self._lock:
            if self.port is None:
                return
            for attempt in range(self.settings.retries + 1):
                try:
                    self.port.write(data)
                    self._last_pulse = time.monotonic()
                    return
                except serial.SerialTimeoutException:
                    if attempt == self.settings.retries:
                        log.warning("base: command %d not sent (write timeout)", number)
                except (serial.SerialException, OSError) as err:
                    self._lost(err)
                    return

    def _lost(self, err: BaseException) -> None:
        """The port failed (the lock is held): close it, reconnect later."""
        log.warning("base: port %s lost: %s", self.settings.port, err)
        self.port_error = f"port {self.settings.port}: {err} (reconnecting)"
        self._drop_port()
        self._next_reconnect = time.monotonic() + self.settings.reconnect_interval_s

    def _drop_port(self) -> None:
        if self.port is not None:
            try:
                self.port.close()
            except (serial.SerialException, OSError):
                pass
        self.port = None

    def _connect(self) -> None:
        """Open the port, shake hands and wait for the first SIP, on this thread (at start):
        the base is ready, not faulted, when the server starts serving."""
        self._adopt(*self._open())
        deadline = time.monotonic() + self.settings.sip_timeout_s
        while self._raw_x is None:
            if time.monotonic() > deadline:
                raise BackendError(f"no SIP within {self.settings.sip_timeout_s} s of OPEN "
                                   "(sip_timeout_s)")
            data = self.port.read(self.port.in_waiting or 1)
            for payload in self.parser.feed(data):
                self._handle(payload)

    def _reconnect(self) -> None:
        """Reopen the port on a thread of its own; adopt it under the lock."""
        try:
            port, parser, name = self._open()
        except (serial.SerialException, OSError, BackendError) as err:
            with self._lock:
                self.port_error = f"port {self.settings.port}: {err} (reconnecting)"
            return
        with self._lock:
            if self._closed:
                port.close()
                return
            self._adopt(port, parser, name)
        log.warning("base: port %s reopened", self.settings.port)

    def _adopt(self, port: Any, parser: p2os.Parser, name: str) -> None:
        self.port, self.parser, self.robot_name = port, parser, name
        self._last_pulse = self._last_sip = time.monotonic()
        # keep the position continuous over a reconnection: the position carries on from
        # x_mm, and the next SIP is the new zero of the robot's odometry. Until that SIP the
        # base stays faulted, so that no motion is commanded (and lost to the odometry)
        # before the zero is taken (issue 18, item 13)
        self._raw_x = None
        self.port_error = (f"port {self.settings.port}: reopened, waiting for the robot's "
                           "first SIP")

    def _open(self) -> tuple[Any, p2os.Parser, str]:
        """A port opened and shaken hands with, its parser and the robot's name. Touches no
        state of the driver (it runs on the reconnection thread)."""
        s = self.settings
        port = self._factory(s.port, baudrate=s.baud_rate, timeout=s.timeout_s,
                             write_timeout=s.timeout_s)
        try:
            for attempt in range(s.retries + 1):
                parser = p2os.Parser()
                try:
                    for number in (p2os.SYNC0, p2os.SYNC1, p2os.SYNC2):
                        reply = self._exchange(port, parser, number)
                    break
                except BackendError:
                    if attempt == s.retries:
                        raise
                    # a robot left open by an earlier client: close it, start over
                    port.write(p2os.command(p2os.CLOSE))
                    time.sleep(s.timeout_s)
                    port.reset_input_buffer()
            names = reply[1:].split(b"\0")
            name = " ".join(n.decode(errors="replace") for n in names if n)
            setup = [(p2os.OPEN, None), (p2os.PULSE, None), (p2os.ENABLE, 1),
                     (p2os.SETV, round(s.max_speed_m_s * 1000)),
                     (p2os.SETA, round(s.max_accel_m_s2 * 1000)),
                     (p2os.SETA, -round(s.max_accel_m_s2 * 1000))]
            port.write(b"".join(p2os.command(n, a) for n, a in setup))
        except BaseException:
            port.close()
            raise
        return port, parser, name

    def _exchange(self, port: Any, parser: p2os.Parser, number: int) -> bytes:
        """Send a SYNC command and wait ``timeout_s`` for its echo."""
        port.write(p2os.command(number))
        deadline = time.monotonic() + self.settings.timeout_s
        while time.monotonic() < deadline:
            data = port.read(port.in_waiting or 1)
            for payload in parser.feed(data):
                if payload and payload[0] == number:
                    return payload
        raise BackendError(f"no reply to SYNC{number} within {self.settings.timeout_s} s")
