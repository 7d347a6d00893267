"""Footwork planning: the wheeled base's commands that play a scenario's footwork script
(the subject's advance or retreat along the piste), and how far the base may fall behind it.

:func:`footwork_velocities` plans the velocity commands :meth:`brain.client.AvatarClient.
follow_footwork` sends on the scene clock; :func:`footwork_commands` the plain moves of
:meth:`~brain.client.AvatarClient.play_footwork`; :func:`footwork_deviation_bound` the most the
base can differ from the script when it follows it on time.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from protocol.scenario import Footwork


def footwork_commands(footwork: Footwork) -> list[tuple[float, float, float]]:
    """``(t_s, distance_m, duration_s)``: one base move per keyframe segment that moves, at
    the segment's start time (segments at rest send nothing)."""
    out = []
    for f0, f1 in zip(footwork.frames, footwork.frames[1:], strict=False):
        d = f1.offset_m - f0.offset_m
        if d != 0.0:
            out.append((f0.t_s, d, f1.t_s - f0.t_s))
    return out


FOOTWORK_CORRECTION_M = 5e-4
"""After a footwork the base is moved by what is left to its last offset when that is at
least this far, m (the ramps and the ticks leave a few tenths of a millimetre)."""
FOOTWORK_SAFETY_S = 0.25
"""Each velocity command of a footwork lasts until the next one is due plus this long, s: a
client that dies mid-script leaves a base that stops by itself."""


@dataclass(frozen=True)
class BaseVelocity:
    """One velocity command of a footwork: sent at ``t_s`` s of the script's clock, for
    ``duration_s`` s (None: until the next command; the last one, 0 m/s, brings the base to
    rest)."""

    t_s: float
    velocity_m_s: float
    duration_s: float | None


def footwork_velocities(footwork: Footwork, max_speed_m_s: float,
                        max_accel_m_s2: float) -> list[BaseVelocity]:
    """Velocity commands that make a base with these limits follow a footwork script.

    The script's offset is piecewise linear: its velocity is v_i on the segment from frame i
    to frame i + 1, and 0 before and after. The base ramps its velocity at ``max_accel_m_s2``
    (a): a change Δv takes |Δv|/a seconds. Each change is sent |Δv|/(2a) before the frame at
    which the script makes it, so that the ramp is centred on it: the base's position then
    equals the script's once each ramp is over, and differs from it by at most Δv²/(8a)
    during a ramp (:func:`footwork_deviation_bound`). Each command but the last carries a
    duration to the next one plus :data:`FOOTWORK_SAFETY_S`.

    Raises:
        ValueError: naming the frame, when a segment is faster than ``max_speed_m_s``, when
            two ramps would overlap (a segment shorter than the ramps at its ends), or when a
            ramp would have to start before t = 0.
    """
    frames = footwork.frames
    if max_accel_m_s2 <= 0:
        raise ValueError("footwork: the Avatar has no wheeled base to follow it")
    speeds = [(f1.offset_m - f0.offset_m) / (f1.t_s - f0.t_s)
              for f0, f1 in zip(frames, frames[1:], strict=False)]
    for i, v in enumerate(speeds):
        if abs(v) > max_speed_m_s * (1 + 1e-9):
            raise ValueError(f"footwork.frames[{i + 1}]: the segment from frames[{i}] moves "
                             f"at {abs(v):.3f} m/s, beyond the base's max_speed_m_s "
                             f"{max_speed_m_s} m/s")
    # (frame index, new velocity, half the ramp's time) at every change of velocity
    changes = []
    before = 0.0
    for i in range(len(frames)):
        v = speeds[i] if i < len(speeds) else 0.0
        if v != before:
            changes.append((i, v, abs(v - before) / (2 * max_accel_m_s2)))
        before = v
    for (i, _, hi), (j, _, hj) in zip(changes, changes[1:], strict=False):
        if frames[i].t_s + hi > frames[j].t_s - hj + 1e-9:
            raise ValueError(
                f"footwork.frames[{j}]: at {frames[j].t_s} s, {frames[j].t_s - frames[i].t_s:.3f}"
                f" s after frames[{i}]; the base needs {2 * hi:.3f} s and {2 * hj:.3f} s to "
                f"change its speed there (max_accel_m_s2 {max_accel_m_s2} m/s²): the ramps "
                "would overlap")
    if changes and frames[changes[0][0]].t_s - changes[0][2] < -1e-9:
        i, _, h = changes[0]
        raise ValueError(f"footwork.frames[{i}]: the base needs {2 * h:.3f} s to reach its "
                         f"speed, centred on {frames[i].t_s} s: start the motion at t_s ≥ "
                         f"{h:.3f} s")
    out = []
    for k, (i, v, h) in enumerate(changes):
        t = max(0.0, frames[i].t_s - h)
        duration = None
        if k + 1 < len(changes):
            j, _, hj = changes[k + 1]
            duration = frames[j].t_s - hj - t + FOOTWORK_SAFETY_S
        out.append(BaseVelocity(t, v, None if v == 0.0 else duration))
    return out


def footwork_deviation_bound(footwork: Footwork, max_accel_m_s2: float) -> float:
    """The most the base's position can differ from the script's when it follows
    :func:`footwork_velocities` exactly on time: max Δv²/(8a) over the changes of velocity,
    m (a ramp of |Δv|/a centred on the corner of the script)."""
    frames = footwork.frames
    speeds = [0.0] + [(f1.offset_m - f0.offset_m) / (f1.t_s - f0.t_s)
                      for f0, f1 in zip(frames, frames[1:], strict=False)] + [0.0]
    return max((b - a) ** 2 / (8 * max_accel_m_s2) for a, b in zip(speeds, speeds[1:],
                                                                    strict=False))


LUNGE_STEP_S = 0.05
"""The keyframes of :func:`lunge` are this far apart, s."""


def lunge(length_m: float, over_s: float, start_s: float = 0.0,
          step_s: float = LUNGE_STEP_S) -> Footwork:
    """An advance of the base by ``length_m`` in ``over_s`` s from rest to rest, starting at
    ``start_s``: constant acceleration a = 4·length/over² for the first half, the same
    braking for the second (the peak speed 2·length/over at the middle), as keyframes every
    ``step_s`` s. Consecutive segments differ in speed by at most a·step, so a base that
    accelerates at a follows them within a·step²/8 (:func:`footwork_deviation_bound`).

    Raises:
        ValueError: naming the argument that is not a positive, finite number.
    """
    for name, value in (("length_m", length_m), ("over_s", over_s), ("step_s", step_s)):
        if not (value > 0 and math.isfinite(value)):
            raise ValueError(f"{name}: {value!r} must be a positive, finite number")
    if not (start_s >= 0 and math.isfinite(start_s)):
        raise ValueError(f"start_s: {start_s!r} must be a finite time >= 0")
    n = max(2, round(over_s / step_s))
    frames = []
    for i in range(n + 1):
        u = i / n
        x = 2 * u * u if u <= 0.5 else 1 - 2 * (1 - u) ** 2
        frames.append({"t_s": start_s + u * over_s, "offset_m": length_m * x})
    return Footwork.model_validate({"frames": frames})


def footwork_from(footwork: Footwork, t0: float) -> Footwork:
    """The same footwork on a clock whose t = 0 is ``t0`` of its own: frames after ``t0``
    shifted by −t0, led by the offset at ``t0`` (held before the first frame and after the
    last, as :meth:`Footwork.offset` holds them)."""
    later = [f for f in footwork.frames if f.t_s > t0]
    frames = [{"t_s": 0.0, "offset_m": footwork.offset(t0)}]
    frames += [{"t_s": f.t_s - t0, "offset_m": f.offset_m} for f in later]
    return Footwork.model_validate({"frames": frames})
