"""A backend without a simulator, for tests of the controller and the API: each joint moves
towards its goal at its speed limit per step, and records every goal it was sent. A test may
set a joint's ``fault`` (as a servo in an error state would report)."""

from __future__ import annotations

from collections.abc import Mapping

from protocol.kinematics import JOINT_NAMES
from protocol.settings import Settings
from server.backends.interface import Backend, JointReading


class FakeBackend(Backend):
    joint_names = JOINT_NAMES

    def __init__(self, settings: Settings) -> None:
        self.dt = 1.0 / settings.avatar.control_rate_hz
        self.q = dict(zip(JOINT_NAMES, settings.home(), strict=True))
        self.v = dict.fromkeys(JOINT_NAMES, 0.0)
        self.goal = dict(self.q)
        self.speed = {n: j.max_speed_rad_s for n, j in settings.joints.items()}
        self.torque = dict.fromkeys(JOINT_NAMES, True)
        self.fault: dict[str, str | None] = dict.fromkeys(JOINT_NAMES, None)
        self.sent: list[dict[str, float]] = []
        self.closed = False

    def read(self) -> dict[str, JointReading]:
        return {n: JointReading(position_rad=self.q[n], velocity_rad_s=self.v[n],
                                torque_enabled=self.torque[n], voltage_v=12.0,
                                temperature_c=40.0, load=0.1, fault=self.fault[n])
                for n in JOINT_NAMES}

    def write_goals(self, goals_rad: Mapping[str, float],
                    speeds_rad_s: Mapping[str, float]) -> None:
        self.sent.append(dict(goals_rad))
        self.goal.update(goals_rad)

    def set_torque(self, name: str, enabled: bool) -> None:
        self.torque[name] = enabled

    def step(self) -> None:
        for n in JOINT_NAMES:
            step = self.speed[n] * self.dt
            delta = min(max(self.goal[n] - self.q[n], -step), step) if self.torque[n] else 0.0
            self.q[n] += delta
            self.v[n] = delta / self.dt

    def close(self) -> None:
        self.closed = True
