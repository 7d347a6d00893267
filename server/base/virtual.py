"""A kinematic wheeled base in PyBullet: a box the size of a Pioneer 3DX under the limb.

Each tick the velocity ramps towards what is asked (at ``max_accel_m_s2``, never beyond
``max_speed_m_s``) and the position integrates it; the limb's fixed base is then placed with
``resetBasePositionAndOrientation``, which moves the whole arm rigidly and keeps its joint
states, motors and contacts (see :meth:`server.backends.virtual.VirtualBackend.set_base_x`).
Where the backend is not PyBullet (the tests' fake backend) the base moves alone.
"""

from __future__ import annotations

import math

from protocol.settings import BaseSettings
from server.backends.interface import Backend
from server.base.drive import BaseDrive, BaseReading

# Pioneer 3DX: length × width × height, m
PIONEER_SIZE_M = (0.455, 0.381, 0.237)
# a move ends when this close to its goal and slower than one tick's acceleration
MOVE_TOLERANCE_M = 1e-4


class VirtualBase(BaseDrive):
    mode = "virtual"

    def __init__(self, settings: BaseSettings, backend: Backend) -> None:
        self.max_speed = settings.max_speed_m_s
        self.max_accel = settings.max_accel_m_s2
        self.x = 0.0
        self.v = 0.0
        self.v_target = 0.0
        self.goal: float | None = None
        self._place = getattr(backend, "set_base_x", None)
        self._closed = False
        if self._place is not None:
            self._place(self.x)

    def read(self) -> BaseReading:
        return BaseReading(position_m=self.x, heading_rad=0.0, velocity_m_s=self.v)

    def set_velocity(self, velocity_m_s: float) -> None:
        self.goal = None
        self.v_target = max(-self.max_speed, min(self.max_speed, velocity_m_s))

    def move(self, distance_m: float) -> None:
        self.goal = self.x + distance_m

    def stop(self) -> None:
        self.goal = None
        self.v_target = 0.0

    def step(self, dt_s: float) -> None:
        a = self.max_accel
        if self.goal is not None:
            rest = self.goal - self.x
            if abs(rest) < MOVE_TOLERANCE_M and abs(self.v) <= a * dt_s:
                self.x, self.v, self.goal, self.v_target = self.goal, 0.0, None, 0.0
                self._update()
                return
            # the fastest speed from which the base still stops at the goal: v² = 2·a·d,
            # less one tick's worth so that the discrete ramp does not overshoot
            reach = max(0.0, math.sqrt(2 * a * abs(rest)) - a * dt_s)
            self.v_target = math.copysign(min(self.max_speed, reach, abs(rest) / dt_s), rest)
        dv = max(-a * dt_s, min(a * dt_s, self.v_target - self.v))
        v_new = self.v + dv
        self.x += 0.5 * (self.v + v_new) * dt_s
        self.v = v_new
        self._update()

    def close(self) -> None:
        self._closed = True

    def _update(self) -> None:
        if self._place is not None and not self._closed:
            self._place(self.x)
