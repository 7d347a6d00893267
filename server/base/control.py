"""The server's side of the wheeled base: what a client may ask, and what the loop enforces.

Requests (from the API threads) are checked against the last reading and the settings —
speed, acceleration, the piste's limits — and queued; the control loop applies them to the
:class:`~server.base.drive.BaseDrive` at its next tick (the drive is the loop's alone, like the
backend). Each tick the loop also

* stops a velocity command when its ``duration_s`` is over,
* brakes before a piste limit: a velocity command without a duration runs until the base
  could no longer stop inside ``limits_m`` (braking distance v²/2a plus what the reading's
  age, ``latency_s``, may hide),
* turns a drive fault (a silent Pioneer, its port gone) into a halt: the motion is dropped
  and commands are refused until the fault clears.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable
from dataclasses import dataclass

from protocol.messages import BaseState
from protocol.settings import BaseSettings
from server.base.drive import BaseDrive, BaseReading
from server.control.errors import BaseFault
from server.errors import FieldError

log = logging.getLogger("avatar.base")
# a base counts as moving above this speed, m/s
MOVING_SPEED_M_S = 1e-3
# a command is checked against a piste limit with this much to spare, m
LIMIT_MARGIN_M = 1e-3
# a move is over once the base is at rest this close to its goal, m
MOVE_DONE_M = 2e-3


@dataclass
class _Motion:
    kind: str  # "velocity" | "move" | "stop"
    velocity_m_s: float = 0.0
    goal_m: float | None = None
    duration_s: float | None = None
    until_t_s: float | None = None  # set when the loop applies it: the duration runs from there


class BaseControl:
    def __init__(self, settings: BaseSettings, drive: BaseDrive) -> None:
        self.settings = settings
        self.drive = drive
        self.lock = threading.Lock()
        self.reading = BaseReading(0.0, 0.0, 0.0)
        self.motion = _Motion("stop")
        self.pending: list[_Motion] = []
        self.fault: str | None = None
        self.t_s = 0.0

    # -- API side (any thread) -------------------------------------------------------------

    def state(self) -> BaseState:
        with self.lock:
            r, m = self.reading, self.motion
            commanded = m.velocity_m_s if m.kind == "velocity" else 0.0
            return BaseState(mode=self.drive.mode,  # type: ignore[arg-type]
                             position_m=r.position_m, heading_rad=r.heading_rad,
                             velocity_m_s=r.velocity_m_s,
                             goal_m=m.goal_m if m.kind == "move" else None,
                             commanded_m_s=commanded,
                             moving=self._moving(), limits_m=self.settings.limits_m,
                             max_speed_m_s=self.settings.max_speed_m_s,
                             max_accel_m_s2=self.settings.max_accel_m_s2, fault=self.fault)

    def request_velocity(self, velocity_m_s: float, duration_s: float | None) -> BaseState:
        s = self.settings
        with self.lock:
            self._check_fault()
            # a rounding error is no excess (0.2 m / 0.4 s = 0.5000000000000001 m/s)
            if abs(velocity_m_s) > s.max_speed_m_s * (1 + 1e-9):
                raise FieldError("velocity_m_s", f"{velocity_m_s} m/s is beyond max_speed_m_s "
                                 f"{s.max_speed_m_s} m/s")
            if velocity_m_s != 0.0:
                x = self.reading.position_m
                brake = velocity_m_s ** 2 / (2 * s.max_accel_m_s2)
                travel = (velocity_m_s * duration_s if duration_s is not None
                          else math.copysign(1.0, velocity_m_s) * 1e-3)
                end = x + travel + math.copysign(brake, velocity_m_s)
                lo, hi = s.limits_m
                if not lo - LIMIT_MARGIN_M <= end <= hi + LIMIT_MARGIN_M:
                    raise FieldError("velocity_m_s" if duration_s is None else "duration_s",
                                     f"the base at {x:.3f} m would stop at {end:.3f} m, "
                                     f"beyond the piste limits_m [{lo}, {hi}]")
            self.motion = _Motion("velocity", velocity_m_s=velocity_m_s, duration_s=duration_s)
            self.pending.append(self.motion)
        return self.state()

    def request_move(self, distance_m: float) -> BaseState:
        lo, hi = self.settings.limits_m
        with self.lock:
            self._check_fault()
            x = self.reading.position_m
            goal = x + distance_m
            if not lo - LIMIT_MARGIN_M <= goal <= hi + LIMIT_MARGIN_M:
                raise FieldError("distance_m", f"{distance_m} m from {x:.3f} m ends at "
                                 f"{goal:.3f} m, beyond the piste limits_m [{lo}, {hi}]")
            self.motion = _Motion("move", goal_m=goal)
            self.pending.append(self.motion)
        return self.state()

    def request_stop(self) -> BaseState:
        self.halt(None)
        return self.state()

    def halt(self, reason: str | None) -> None:
        """Stop the base at the next tick (an emergency stop, the watchdog, a fault)."""
        with self.lock:
            if reason is not None and self._moving():
                log.warning("base halted: %s", reason)
            self.motion = _Motion("stop")
            self.pending.append(self.motion)

    def moving(self) -> bool:
        with self.lock:
            return self._moving()

    # -- loop side -------------------------------------------------------------------------

    def tick(self, t_s: float, dt_s: float) -> None:
        """Apply what was asked, step the drive, read it, enforce the limits (loop thread)."""
        with self.lock:
            self.t_s = t_s
            pending, self.pending = self.pending, []
        for m in pending:
            if m.duration_s is not None:
                with self.lock:
                    m.until_t_s = t_s + m.duration_s
            self._apply(m)
        self.drive.step(dt_s)
        reading = self.drive.read()
        stop_now: Callable[[], None] | None = None
        with self.lock:
            self.reading = reading
            if reading.fault and self.fault is None:
                log.warning("base fault: %s", reading.fault)
                self.motion = _Motion("stop")
                stop_now = self.drive.stop
            elif self.fault and not reading.fault:
                log.warning("base recovered")
            self.fault = reading.fault
            m = self.motion
            if m.kind == "velocity" and m.velocity_m_s != 0.0 and stop_now is None:
                if m.until_t_s is not None and t_s >= m.until_t_s:
                    self.motion = _Motion("stop")
                    stop_now = self.drive.stop
                elif self._at_limit(reading, m.velocity_m_s):
                    log.warning("base: braking at the piste limit")
                    self.motion = _Motion("stop")
                    stop_now = self.drive.stop
            elif m.kind == "move" and m.goal_m is not None and not self._moving():
                self.motion = _Motion("stop")
        if stop_now is not None:
            stop_now()

    def close(self) -> None:
        self.drive.close()

    # -- internals ------------------------------------------------------------------------

    def _apply(self, m: _Motion) -> None:
        if m.kind == "velocity":
            self.drive.set_velocity(m.velocity_m_s)
        elif m.kind == "move" and m.goal_m is not None:
            # relative to where the base is now: it may have crept since the request
            self.drive.move(m.goal_m - self.drive.read().position_m)
        else:
            self.drive.stop()

    # the lock is held for these

    def _moving(self) -> bool:
        if abs(self.reading.velocity_m_s) > MOVING_SPEED_M_S:
            return True
        m = self.motion
        if m.kind == "move" and m.goal_m is not None:
            return abs(self.reading.position_m - m.goal_m) >= MOVE_DONE_M
        return m.kind == "velocity" and m.velocity_m_s != 0.0

    def _at_limit(self, r: BaseReading, v: float) -> bool:
        lo, hi = self.settings.limits_m
        speed = max(abs(r.velocity_m_s), abs(v))
        ahead = speed ** 2 / (2 * self.settings.max_accel_m_s2) + speed * self.drive.latency_s
        return r.position_m + ahead >= hi if v > 0 else r.position_m - ahead <= lo

    def _check_fault(self) -> None:
        if self.fault is not None:
            raise BaseFault(self.fault)
