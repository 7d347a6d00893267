"""From requests to joint-space references: validation, inverse kinematics (eq 16), timing.

Everything here is pure (no robot, no clock) and raises :class:`server.errors.FieldError` or
:class:`protocol.errors.KinematicsError` naming the field and the reason, so that the API can
answer 422 before anything moves.

A :class:`Plan` is a piecewise-linear reference in joint space: knot times ``(n,)`` s from the
motion's start and joint angles ``(n, 3)`` rad, the first knot at t = 0 being where the arm was.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.errors import JointLimitError, KinematicsError
from protocol.kinematics import JOINT_NAMES, Limb, check_joint_limits, inverse
from protocol.messages import MAX_MOTION_S, TrajectoryPoint
from server.errors import FieldError, NotFound

FloatArray = NDArray[np.float64]

# A first point at t = 0 may differ from where the arm is by this much (rad): the round-off of
# a client that read the position and sends it back.
SNAP_TOLERANCE_RAD = 0.02
# Relative slack on speed limits, for points computed exactly at the limit.
_SPEED_RTOL = 1e-6


@dataclass
class Plan:
    """A joint-space reference: ``times`` ``(n,)`` s, increasing from 0; ``q`` ``(n, 3)`` rad."""

    times: FloatArray
    q: FloatArray

    @property
    def duration_s(self) -> float:
        return float(self.times[-1])

    def at(self, t: float) -> FloatArray:
        """The reference at t (s), ``(3,)`` rad: linear between knots, held outside them."""
        times, q = self.times, self.q
        if t <= times[0]:
            return q[0].copy()
        if t >= times[-1]:
            return q[-1].copy()
        k = int(np.searchsorted(times, t, side="right"))
        t0, t1 = times[k - 1], times[k]
        w = (t - t0) / (t1 - t0)
        return np.asarray(q[k - 1] + w * (q[k] - q[k - 1]), dtype=np.float64)

    def append(self, t: float, q: FloatArray) -> None:
        self.times = np.append(self.times, t)
        self.q = np.vstack([self.q, q[None, :]])


def joint_index(name: str) -> int:
    try:
        return JOINT_NAMES.index(name)
    except ValueError:
        raise NotFound(name, f"unknown joint (the joints are {', '.join(JOINT_NAMES)})") from None


def joints_vector(joints: Mapping[str, float], field: str) -> FloatArray:
    """``{"shoulder": φ, ...}`` → ``(3,)``; every joint must be named once, and only those."""
    for name in joints:
        if name not in JOINT_NAMES:
            raise FieldError(f"{field}.{name}",
                             f"unknown joint (the joints are {', '.join(JOINT_NAMES)})")
    for name in JOINT_NAMES:
        if name not in joints:
            raise FieldError(f"{field}.{name}", "missing: every joint needs a value")
    return np.array([float(joints[n]) for n in JOINT_NAMES])


def _shift(field: str, offset: int) -> str:
    """``points[i]...`` → ``points[i + offset]...`` (streams validate one point at a time)."""
    if not offset or not field.startswith("points["):
        return field
    close = field.index("]")
    return f"points[{int(field[7:close]) + offset}]{field[close + 1:]}"


def check_segment_speeds(times: FloatArray, q: FloatArray, t_start: float, q_start: FloatArray,
                         max_speed: FloatArray, space: str, offset: int = 0) -> None:
    """Every segment's joint speeds within the limits; the segment into point i is named by i.

    ``times``/``q`` are the client's points (``(n,)``, ``(n, 3)``); before them the arm is at
    ``q_start`` at ``t_start`` (0 and where the arm is, for a whole trajectory). ``offset`` is
    the index of the first of these points in the client's sequence.
    """
    prev_t = np.concatenate([[t_start], times[:-1]])
    prev_q = np.vstack([q_start[None, :], q[:-1]])
    dq = np.abs(q - prev_q)
    dt = times - prev_t
    for i in range(len(times)):
        k = i + offset
        origin = "the arm's position" if k == 0 else f"points[{k - 1}]"
        if dt[i] <= 0:
            j = int(np.argmax(dq[i]))
            if dq[i, j] > SNAP_TOLERANCE_RAD:
                raise FieldError(
                    _speed_field(space, k, JOINT_NAMES[j]),
                    f"at t_s = 0 the {JOINT_NAMES[j]} must be where the arm is "
                    f"({prev_q[i, j]:.4f} rad), not {q[i, j]:.4f} rad: give the first point a "
                    "later time")
            continue
        speed = dq[i] / dt[i]
        over = speed > max_speed * (1 + _SPEED_RTOL)
        if over.any():
            j = int(np.argmax(speed / max_speed))
            raise FieldError(
                _speed_field(space, k, JOINT_NAMES[j]),
                f"reaching it from {origin} needs {speed[j]:.3f} rad/s at the "
                f"{JOINT_NAMES[j]}, above its limit {max_speed[j]:.3f} rad/s")


def _speed_field(space: str, index: int, joint: str) -> str:
    return f"points[{index}]" if space == "hand" else f"points[{index}].joints_rad.{joint}"


def points_to_joints(limb: Limb, space: str, points: Sequence[TrajectoryPoint],
                     offset: int = 0, t_before: float | None = None
                     ) -> tuple[FloatArray, FloatArray]:
    """The client's points as ``(times (n,), q (n, 3))``, each checked: its space, its joints,
    increasing times (after ``t_before`` when given), reach (eq 16) and joint limits. Indices
    in messages start at ``offset``."""
    n = len(points)
    times = np.empty(n)
    q = np.empty((n, 3))
    hands = np.empty((n, 2))
    alphas = np.empty(n)
    for i, p in enumerate(points):
        k = i + offset
        times[i] = p.t_s
        if space == "hand":
            if p.hand_m is None or p.alpha_rad is None:
                raise FieldError(f"points[{k}]", "a hand-space trajectory needs hand_m and "
                                 "alpha_rad at every point")
            hands[i] = p.hand_m
            alphas[i] = p.alpha_rad
        else:
            if p.joints_rad is None:
                raise FieldError(f"points[{k}]", "a joint-space trajectory needs joints_rad "
                                 "at every point")
            q[i] = joints_vector(p.joints_rad, f"points[{k}].joints_rad")
        previous = times[i - 1] if i else t_before
        if previous is not None and not times[i] > previous:
            raise FieldError(f"points[{k}].t_s",
                             f"{times[i]} s must be greater than points[{k - 1}].t_s = "
                             f"{previous} s: times must increase")
    try:
        if space == "hand":
            q = inverse(limb, hands, alphas, field="points")
        else:
            check_joint_limits(limb, q, field="points")
    except KinematicsError as err:
        field = _shift(err.field, offset)
        if space == "joint":
            # "points[i].elbow" → "points[i].joints_rad.elbow"
            head, _, joint = field.rpartition(".")
            field = f"{head}.joints_rad.{joint}"
        raise type(err)(field, err.value, err.bound, err.reason) from None
    return times, q


def plan_trajectory(limb: Limb, max_speed: FloatArray, space: str,
                    points: Sequence[TrajectoryPoint], q_start: FloatArray) -> Plan:
    """A trajectory request as a :class:`Plan` starting at ``q_start`` (where the arm is)."""
    times, q = points_to_joints(limb, space, points)
    check_segment_speeds(times, q, 0.0, q_start, max_speed, space)
    if times[0] > 0:
        return Plan(np.concatenate([[0.0], times]), np.vstack([q_start[None, :], q]))
    return Plan(times.copy(), q.copy())


def plan_pose(limb: Limb, max_speed: FloatArray, hand: tuple[float, float], alpha: float,
              duration: float | None, q_start: FloatArray, min_duration: float) -> Plan:
    """A straight joint-space move to the pose (xh, α) solved by eq 16.

    Without ``duration`` the move is as fast as the slowest joint allows (and at least
    ``min_duration``, one control period); a ``duration`` too short for the speed limits is a
    422 naming the joint."""
    target = inverse(limb, np.asarray(hand, dtype=np.float64), alpha, field="hand_m")
    need = np.abs(target - q_start) / max_speed
    j = int(np.argmax(need))
    fastest = float(need[j])
    if duration is None:
        duration = max(fastest, min_duration)
    elif duration < fastest * (1 - _SPEED_RTOL):
        raise FieldError("duration_s", f"{duration} s is too short: the {JOINT_NAMES[j]} needs "
                         f"{fastest:.3f} s at its limit {max_speed[j]:.3f} rad/s")
    return Plan(np.array([0.0, duration]), np.vstack([q_start, target]))


@dataclass(frozen=True)
class JointMove:
    """A low-level rotation of one joint: from ``start_rad`` to ``target_rad`` in
    ``duration_s``, starting at control time ``t0_s``."""

    index: int
    start_rad: float
    target_rad: float
    duration_s: float
    t0_s: float

    def at(self, t: float) -> float:
        if self.duration_s <= 0 or t >= self.t0_s + self.duration_s:
            return self.target_rad
        w = max(0.0, (t - self.t0_s) / self.duration_s)
        return self.start_rad + w * (self.target_rad - self.start_rad)

    @property
    def speed_rad_s(self) -> float:
        if self.duration_s <= 0:
            return 0.0
        return abs(self.target_rad - self.start_rad) / self.duration_s


def plan_joint_move(limb: Limb, max_speed: FloatArray, name: str, start: float, target: float,
                    duration: float | None, speed: float | None, t0: float,
                    min_duration: float) -> JointMove:
    """A low-level rotation, checked against the joint's limits and speed limit."""
    i = joint_index(name)
    lo, hi = limb.limits[i]
    if target < lo - 1e-9:
        raise JointLimitError("position_rad", target, lo,
                              f"{target:.4f} rad is below the {name}'s lower limit {lo:.4f} rad")
    if target > hi + 1e-9:
        raise JointLimitError("position_rad", target, hi,
                              f"{target:.4f} rad is above the {name}'s upper limit {hi:.4f} rad")
    vmax = float(max_speed[i])
    delta = abs(target - start)
    if speed is not None:
        if speed > vmax * (1 + _SPEED_RTOL):
            raise FieldError("speed_rad_s", f"{speed} rad/s is above the {name}'s limit "
                             f"{vmax:.3f} rad/s")
        # a speed so low that the move would outlast any horizon (5e-324 rad/s: an infinite
        # duration) would keep the joint "moving" for ever
        if delta > speed * MAX_MOTION_S:
            raise FieldError("speed_rad_s", f"{speed:g} rad/s is too slow: moving the {name} by "
                             f"{delta:.4f} rad would take more than {MAX_MOTION_S:g} s "
                             f"(the longest motion); give at least "
                             f"{delta / MAX_MOTION_S:.3g} rad/s")
        duration = delta / speed
    elif duration is not None:
        if delta / duration > vmax * (1 + _SPEED_RTOL):
            raise FieldError("duration_s", f"{duration} s is too short: moving the {name} by "
                             f"{delta:.4f} rad needs {delta / vmax:.3f} s at its limit "
                             f"{vmax:.3f} rad/s")
    else:
        duration = delta / vmax
    return JointMove(i, start, target, max(duration, min_duration if delta > 0 else 0.0), t0)
