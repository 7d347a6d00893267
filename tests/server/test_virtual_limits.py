"""The virtual backend holds the joint limits in the joints themselves (issue 18 item 11): a
neighbour reversing at top speed must not push a joint held at its limit past it."""

from __future__ import annotations

import numpy as np

from protocol.kinematics import JOINT_NAMES
from protocol.settings import Settings
from server.backends.virtual import VirtualBackend


def test_a_held_joint_is_not_pushed_past_its_limit_by_its_neighbour(
        virtual_settings: Settings) -> None:
    """The elbow held at its upper limit while the shoulder sweeps between its limits at top
    speed, its goals ramped as the controller's safety clamp ramps them (vmax·dt a tick)."""
    backend = VirtualBackend(virtual_settings)
    try:
        lim = virtual_settings.limb_model().limits_array()
        vmax = {n: j.max_speed_rad_s for n, j in virtual_settings.joints.items()}
        dt = 1.0 / virtual_settings.avatar.control_rate_hz
        goal = {"shoulder": float(lim[0, 0]), "elbow": float(lim[1, 1]), "wrist": 0.0}
        target = float(lim[0, 1])
        q = np.zeros((600, 3))
        v = np.zeros((600, 3))
        for k in range(600):
            if k >= 100:  # settled at the start: now sweep, reversing at each limit
                if goal["shoulder"] == target:
                    target = float(lim[0, 0] if target == lim[0, 1] else lim[0, 1])
                step = vmax["shoulder"] * dt
                goal["shoulder"] = float(np.clip(target, goal["shoulder"] - step,
                                                 goal["shoulder"] + step))
            backend.write_goals(goal, vmax)
            backend.step()
            r = backend.read()
            q[k] = [r[n].position_rad for n in JOINT_NAMES]
            v[k] = [r[n].velocity_rad_s for n in JOINT_NAMES]
        assert np.ptp(q[100:, 0]) > 3.0, "the shoulder did not sweep"
        assert np.all(q <= lim[:, 1] + 1e-9), (q.max(axis=0) - lim[:, 1])
        assert np.all(q >= lim[:, 0] - 1e-9), (lim[:, 0] - q.min(axis=0))
        speeds = np.array([vmax[n] for n in JOINT_NAMES])
        assert np.all(np.abs(v) <= speeds * (1 + 1e-9))
    finally:
        backend.close()
