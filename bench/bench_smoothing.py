"""Benchmark of the jerk-limited goals (`make bench`; issue 17, smooth motion on servos).

The goals the control loop sends for two motions — a 1.2 rad shoulder move at full speed,
and a joint trajectory that reverses at 4.8 rad/s and runs into the upper limits — with the
safety clamp alone (the baseline: the default) and with the generator of
``server/control/smoothing.py`` before it (acceleration 40/40/60 rad/s², jerk
800/800/1200 rad/s³): the largest acceleration and jerk of the goals (finite differences at
100 Hz), the largest lag behind the reference, and the time per tick of the goal step.
"""

from __future__ import annotations

import time

import numpy as np

from protocol.kinematics import JOINT_NAMES
from protocol.messages import TrajectoryPoint
from protocol.settings import Settings, load_settings, parse_settings
from server.control.motion import MotionSupervisor

DT = 0.01
ACC = np.array([40.0, 40.0, 60.0])
JERK = np.array([800.0, 800.0, 1200.0])


def _settings(smoothed: bool) -> Settings:
    data = load_settings("config/virtual.toml").model_dump()
    if smoothed:
        for i, name in enumerate(JOINT_NAMES):
            data["joints"][name]["max_acceleration_rad_s2"] = float(ACC[i])
            data["joints"][name]["max_jerk_rad_s3"] = float(JERK[i])
    return parse_settings(data)


def _run(smoothed: bool, motion: str) -> tuple[np.ndarray, np.ndarray, float]:
    clock = [0.0]
    m = MotionSupervisor(_settings(smoothed), DT, lambda: clock[0])
    q0 = m.goal.copy()
    if motion == "move":
        m.move_joint("shoulder", float(q0[0]) + 1.2, None, None)
    else:
        m.start_trajectory("joint", [
            TrajectoryPoint(t_s=0.25, joints_rad={"shoulder": float(q0[0]) + 1.2,
                                                  "elbow": float(q0[1]) - 1.2,
                                                  "wrist": float(q0[2]) + 1.0}),
            TrajectoryPoint(t_s=0.5, joints_rad=dict(zip(JOINT_NAMES, q0.tolist(),
                                                         strict=True))),
            TrajectoryPoint(t_s=1.0, joints_rad=dict(zip(JOINT_NAMES, m.upper.tolist(),
                                                         strict=True)))], False)
    goals, refs = [m.goal.copy()], [m.goal.copy()]
    spent = 0.0
    for _ in range(300):
        clock[0] += DT
        ref = m.reference(clock[0])
        t = time.perf_counter()
        goals.append(m.next_goal(ref).copy())
        spent += time.perf_counter() - t
        refs.append(np.clip(ref, m.lower, m.upper))
        m.end_moves()
    return np.array(goals), np.array(refs), spent / 300


def main() -> None:
    for motion, label in (("move", "shoulder move 1.2 rad at 6 rad/s"),
                          ("trajectory", "trajectory reversing at 4.8 rad/s, into the limits")):
        rows = {}
        for smoothed in (False, True):
            goals, refs, per_tick = _run(smoothed, motion)
            v = np.diff(goals, axis=0) / DT
            a = np.diff(v, axis=0) / DT
            j = np.diff(a, axis=0) / DT
            # the largest of each joint's peak over its own limit
            rows[smoothed] = ((np.abs(a).max(axis=0) / ACC).max(),
                              (np.abs(j).max(axis=0) / JERK).max(),
                              np.abs(goals - refs).max(), per_tick)
        (a0, j0, lag0, t0), (a1, j1, lag1, t1) = rows[False], rows[True]
        print(f"{label}: peak acceleration / limit, jerk / limit, lag behind the reference, "
              f"time per tick: clamp alone (baseline) {a0:.1f}, {j0:.0f}, {lag0 * 1e3:.1f} "
              f"mrad, {t0 * 1e6:.1f} µs; jerk-limited {a1:.3f}, {j1:.3f}, {lag1 * 1e3:.0f} "
              f"mrad, {t1 * 1e6:.1f} µs; acceleration {a0 / a1:.0f}x lower")


if __name__ == "__main__":
    main()
