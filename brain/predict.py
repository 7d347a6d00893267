"""Predicting an opponent the brain only observes (issue 16, part 2).

The brain sees the opponent through a sensor: at each telemetry frame the body's box and the
blade's segment (or point) where it crosses P, stamped on the scene clock
(:class:`protocol.messages.OpponentObservation`), perhaps with measurement noise. It never
reads the script. This module fits the motion seen so far, extrapolates it, and writes the
extrapolation as a :class:`protocol.scenario.Scenario` that the maps plan on.

**Models.** The blade is a rigid body of P. Over one pass through P it is fitted by least
squares with one of two rigid motions, the ones the scenarios script (SPEC section 5):

* *arc* — rotation at constant angular velocity ω about a fixed pivot c (the paper's
  "circular displacement"): every point p_i(t) = c + R(ω (t − t_ref)) (P_i − c). The angle of
  the segment is linear in time; ω is its slope (a line fit of the unwrapped angles). Given
  ω, the rest pose P (at t_ref) and the pivot c enter linearly: p_i(t_k) = R_k P_i + (I − R_k) c
  is one linear least-squares problem in (P, c).
* *thrust* — translation at constant velocity v, the angle held: p_i(t) = P_i + v (t − t_ref),
  linear in (P, v). A blade standing still is a thrust with v = 0.

The arc is chosen when ω is significant (|ω| > :data:`OMEGA_SIGMAS` standard errors of its
line fit, and at least :data:`MIN_OMEGA_RAD_S`) and it fits no worse than the thrust; otherwise
the thrust. A point blade has no angle: it is fitted by the thrust only. The body is a box that
translates: its centre is fitted by a line in time (size held), and the velocity is kept only
when significant; the prediction extrapolates it for at most :data:`BODY_EXTRAPOLATION_S`
(a step lasts about that long) and holds it afterwards.

**Re-fitting and the re-plan trigger.** The fit is refreshed at every observation. Each
observation is also compared with the *prediction in force* — the one the brain committed to
when it planned (:meth:`Predictor.commit`), else the previous frame's fit; the *deviation* is
the largest distance between an observed blade point and its predicted place, and between the
observed and predicted body edges (m). The stated bound is ``floor_m + k · σ(t)`` with

    σ(t)² = max(noise_m, RMS of the fit)² + (speed_se · (t − t_ref))²,

the sensor's noise (the noise the brain is told, or what the fit's residuals show) and the
spread of the prediction extrapolated from the instant it was made (the standard error of the
fitted speed of the blade's furthest point times the time since; defaults: 1 cm and k = 4).
A deviation past the bound says the opponent has left the model (an arc that ends, a
keyframe corner): the trigger fires, the fit forgets the observations older than
:data:`REFIT_WINDOW_S` so that it follows the new motion, and the commitment is dropped (the
brain re-plans and commits again).

**Time origin.** :func:`predicted_scenario` writes the prediction made at scene time t0 as a
scenario whose t = 0 is t0 (the present): the blade enters P at 0 and moves on from its
fitted pose now, the body from its box now, the horizon is what is left of the bout. The
brain's own side (limb, speeds, lattice, its start configuration now) comes from the brain's
own scenario, and the opponent's reaction to a parry — which no observation of the attack
shows — is the prior :class:`protocol.scenario.AfterParry` default: the parried blade leaves P
at once and the body goes on as predicted.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from pydantic import ValidationError

from protocol.messages import OpponentObservation
from protocol.scenario import (
    AfterParry,
    Arc,
    Blade,
    Body,
    Keyframe,
    Keyframes,
    Objects,
    Scenario,
    SceneState,
    Start,
    scene_at,
)

Array = NDArray[np.float64]

OMEGA_SIGMAS = 4.0
"""An angular velocity counts (an arc) when it exceeds this many standard errors."""
MIN_OMEGA_RAD_S = 0.05
"""... and this much, rad/s: slower, the arc and a straight motion differ by less than a
millimetre over the bout."""
VELOCITY_SIGMAS = 4.0
"""A body velocity counts when it exceeds this many standard errors (else the body stands)."""
BODY_EXTRAPOLATION_S = 0.5
"""The body's fitted velocity is extrapolated this long at most, then the body holds, s."""
REFIT_WINDOW_S = 0.06
"""After the trigger the fit keeps the observations of the last this-many seconds, s."""
MIN_BLADE_FRAMES = 3
"""Frames of the blade needed before a prediction is given (two give a velocity, the third a
residual)."""
MIN_HORIZON_S = 0.05
"""A predicted scenario looks at least this far ahead, s."""


@dataclass(frozen=True)
class Observation:
    """One frame of the sensor: scene time t (s), the body box ``(x_front, x_back, y_feet,
    y_top)`` (m) or None, the blade's points ``(n, 2)`` (m, n = 1 or 2) or None (out of P)."""

    t: float
    body: tuple[float, float, float, float] | None
    blade: Array | None

    @staticmethod
    def of(message: OpponentObservation) -> Observation:
        blade = None if message.blade_m is None else np.asarray(message.blade_m, dtype=float)
        return Observation(message.t_s, message.body_m, blade)

    @staticmethod
    def of_state(state: SceneState) -> Observation:
        return Observation(state.t, state.body,
                           None if state.blade is None else np.asarray(state.blade, float))


# ---------------------------------------------------------------------------------- blade fits


@dataclass(frozen=True)
class BladeFit:
    """A fitted rigid motion of the blade (module docstring).

    Attributes:
        kind: "arc" or "thrust".
        t_ref: the instant of the rest pose, s (the latest observation).
        rest: ``(n, 2)`` the blade's points at ``t_ref``, m.
        pivot: ``(2,)`` the arc's centre, m (None for a thrust).
        omega: the arc's angular velocity, rad/s, counter-clockwise positive (0 for a thrust).
        velocity: ``(2,)`` the thrust's velocity, m/s (zeros for an arc).
        rms_m: RMS distance of the observed points from the fit, m.
        n: the number of frames fitted.
        speed_se_m_s: the standard error of the furthest point's speed (the arc's reach × the
            standard error of ω, or the thrust velocity's), m/s: the prediction's spread grows
            as ``speed_se_m_s · |t − t_ref|``.
    """

    kind: Literal["arc", "thrust"]
    t_ref: float
    rest: Array
    pivot: Array | None
    omega: float
    velocity: Array
    rms_m: float
    n: int
    speed_se_m_s: float = 0.0

    def at(self, t: float | Array) -> Array:
        """The predicted points at time(s) t: ``(n, 2)`` for a scalar t, ``(m, n, 2)`` for an
        array of m times."""
        tt = np.atleast_1d(np.asarray(t, dtype=float)) - self.t_ref
        if self.kind == "arc":
            assert self.pivot is not None
            a = self.omega * tt
            c, s = np.cos(a)[:, None], np.sin(a)[:, None]
            rel = self.rest - self.pivot  # (n, 2)
            x = c * rel[None, :, 0] - s * rel[None, :, 1]
            y = s * rel[None, :, 0] + c * rel[None, :, 1]
            out = np.stack([x, y], axis=-1) + self.pivot
        else:
            out = self.rest[None] + tt[:, None, None] * self.velocity[None, None, :]
        return out[0] if np.ndim(t) == 0 else out


def _rot(a: Array) -> Array:
    """``(m, 2, 2)`` rotation matrices of angles a (rad)."""
    c, s = np.cos(a), np.sin(a)
    return np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)


def _line(t: Array, y: Array) -> tuple[float, float, float]:
    """Least-squares y = a + b t: ``(a, b, standard error of b)`` (inf with < 3 samples)."""
    A = np.stack([np.ones_like(t), t], axis=1)
    coef, *_ = np.linalg.lstsq(A, y, rcond=None)
    res = y - A @ coef
    n = len(t)
    sxx = float(np.sum((t - t.mean()) ** 2))
    if n < 3 or sxx <= 0:
        return float(coef[0]), float(coef[1]), math.inf
    sigma2 = float(res @ res) / (n - 2)
    return float(coef[0]), float(coef[1]), math.sqrt(sigma2 / sxx)


def fit_thrust(times: Array, points: Array) -> BladeFit:
    """Rigid translation at constant velocity through ``points`` ``(m, n, 2)`` seen at
    ``times`` ``(m,)``: the rest pose at the last time and the shared velocity."""
    t_ref = float(times[-1])
    tau = times - t_ref
    m, n, _ = points.shape
    # per coordinate: p_ik = P_i + v tau_k; unknowns (P_1..P_n, v), the same design per axis
    A = np.zeros((m * n, n + 1))
    for i in range(n):
        A[i::n, i] = 1.0
    A[:, n] = np.repeat(tau, n)
    rest = np.zeros((n, 2))
    vel = np.zeros(2)
    for axis in range(2):
        coef, *_ = np.linalg.lstsq(A, points[:, :, axis].reshape(-1), rcond=None)
        rest[:, axis] = coef[:n]
        vel[axis] = coef[n]
    fit = _with_rms(BladeFit("thrust", t_ref, rest, None, 0.0, vel, 0.0, m), times, points)
    # the velocity's standard error per axis: residual variance over Σ (τ − τ̄)² of the design
    dof = m * n * 2 - 2 * (n + 1)
    sxx = n * float(np.sum((tau - tau.mean()) ** 2))
    if dof <= 0 or sxx <= 0:
        se = math.inf
    else:
        ssr = float(np.sum(np.linalg.norm(fit.at(times) - points, axis=-1) ** 2))
        se = math.sqrt(ssr / dof / sxx)
    return replace(fit, speed_se_m_s=se)


def fit_arc(times: Array, points: Array) -> tuple[BladeFit, float]:
    """Rotation at constant ω about a fixed pivot through segment ``points`` ``(m, 2, 2)`` at
    ``times``; also the standard error of ω (rad/s)."""
    t_ref = float(times[-1])
    tau = times - t_ref
    d = points[:, 1] - points[:, 0]
    theta = np.unwrap(np.arctan2(d[:, 1], d[:, 0]))
    _, omega, se = _line(tau, theta)
    m, n, _ = points.shape
    R = _rot(omega * tau)  # (m, 2, 2)
    # p_ik = R_k P_i + (I - R_k) c: unknowns (P_1, ..., P_n, c), 2 (n + 1) of them
    A = np.zeros((m, n, 2, 2 * (n + 1)))
    for i in range(n):
        A[:, i, :, 2 * i:2 * i + 2] = R
        A[:, i, :, 2 * n:] = np.eye(2)[None] - R
    coef, *_ = np.linalg.lstsq(A.reshape(m * n * 2, -1), points.reshape(-1), rcond=None)
    rest = np.asarray(coef[:2 * n].reshape(n, 2), dtype=np.float64)
    pivot = np.asarray(coef[2 * n:], dtype=np.float64)
    reach = float(np.linalg.norm(rest - pivot, axis=-1).max())
    fit = BladeFit("arc", t_ref, rest, pivot, float(omega), np.zeros(2), 0.0, m,
                   reach * se if math.isfinite(se) else math.inf)
    return _with_rms(fit, times, points), se


def _with_rms(fit: BladeFit, times: Array, points: Array) -> BladeFit:
    err = np.linalg.norm(fit.at(times) - points, axis=-1)
    return replace(fit, rms_m=float(np.sqrt(np.mean(err ** 2))))


def fit_blade(times: Array, points: Array) -> BladeFit:
    """The better of the arc and the thrust (module docstring) for ``points`` ``(m, n, 2)``."""
    thrust = fit_thrust(times, points)
    if points.shape[1] < 2 or len(times) < 3:
        return thrust
    arc, se = fit_arc(times, points)
    significant = abs(arc.omega) > max(OMEGA_SIGMAS * se, MIN_OMEGA_RAD_S)
    if significant and arc.rms_m <= thrust.rms_m * (1 + 1e-9) + 1e-12:
        return arc
    return thrust


# ---------------------------------------------------------------------------------- body fit


@dataclass(frozen=True)
class BodyFit:
    """The body's box at ``t_ref`` (m) and its velocity (m/s, zero unless significant),
    extrapolated for at most :data:`BODY_EXTRAPOLATION_S`."""

    t_ref: float
    box: tuple[float, float, float, float]
    velocity: Array

    def at(self, t: float) -> tuple[float, float, float, float]:
        tau = min(max(t - self.t_ref, -BODY_EXTRAPOLATION_S), BODY_EXTRAPOLATION_S)
        dx, dy = self.velocity * tau
        x0, x1, y0, y1 = self.box
        return (x0 + dx, x1 + dx, y0 + dy, y1 + dy)


def fit_body(times: Array, boxes: Array) -> BodyFit:
    """A translating box through ``boxes`` ``(m, 4)`` seen at ``times``."""
    t_ref = float(times[-1])
    tau = times - t_ref
    size = boxes[:, [1, 3]] - boxes[:, [0, 2]]
    centre = (boxes[:, [0, 2]] + boxes[:, [1, 3]]) / 2
    half = size.mean(axis=0) / 2
    vel = np.zeros(2)
    now = centre[-1].copy()
    for axis in range(2):
        a, b, se = _line(tau, centre[:, axis])
        if len(times) >= 3 and abs(b) > VELOCITY_SIGMAS * se:
            vel[axis], now[axis] = b, a
        else:
            now[axis] = float(centre[:, axis].mean())
    box = (float(now[0] - half[0]), float(now[0] + half[0]),
           float(now[1] - half[1]), float(now[1] + half[1]))
    return BodyFit(t_ref, box, vel)


# ---------------------------------------------------------------------------------- predictor


@dataclass(frozen=True)
class Prediction:
    """The opponent's motion as predicted at ``t_ref`` (the latest observation)."""

    t_ref: float
    blade: BladeFit | None
    body: BodyFit | None

    def deviation(self, obs: Observation) -> float:
        """The largest distance (m) between what ``obs`` shows and what this prediction says
        at its instant: blade points and body edges; 0 when there is nothing to compare.
        A blade seen where none was predicted (or the reverse) is not a deviation of the fit:
        the pass's start or end, which the predictor handles."""
        worst = 0.0
        if self.blade is not None and obs.blade is not None and \
                obs.blade.shape == self.blade.rest.shape:
            worst = float(np.linalg.norm(obs.blade - self.blade.at(obs.t), axis=-1).max())
        if self.body is not None and obs.body is not None:
            worst = max(worst, float(np.abs(np.subtract(obs.body, self.body.at(obs.t))).max()))
        return worst


@dataclass(frozen=True)
class Update:
    """What one observation did: its deviation from the prediction before it (m), the bound
    (m), whether the trigger fired, and the prediction after it (None without enough
    frames)."""

    t: float
    deviation_m: float
    bound_m: float
    replan: bool
    prediction: Prediction | None


@dataclass
class Predictor:
    """Fits the opponent frame by frame (module docstring).

    The *prediction in force* is the one the brain acts on: the one given to :meth:`commit`
    (when the brain plans on it), else the fit of the frame before. Each observation is
    compared with it; past :meth:`bound_m` the trigger fires, the fit forgets the old frames,
    and the prediction in force goes back to the latest fit until the next commit.

    Args:
        noise_m: the sensor's noise as the brain is told it (standard deviation, m).
        floor_m: the bound's floor, m.
        k: the bound's multiple of the standard deviation.
        body_window_s: the body is fitted on the last this-many seconds, s.
    """

    noise_m: float = 0.0
    floor_m: float = 0.01
    k: float = 4.0
    body_window_s: float = 0.3
    _blade: list[Observation] = field(default_factory=list)
    _body: list[Observation] = field(default_factory=list)
    _prediction: Prediction | None = None
    _committed: Prediction | None = None
    attack_t: float | None = None
    """When the blade of the present pass was first seen, s (None before any)."""

    def bound_m(self, t: float | None = None) -> float:
        """The re-plan bound for an observation at t (m): ``floor_m + k · σ(t)``, with
        σ(t)² = max(noise_m, the fit's RMS)² + (speed_se · (t − t_ref))², the sensor's noise
        and the spread of the prediction in force extrapolated from its t_ref to t."""
        ref = self.in_force()
        sigma, spread = self.noise_m, 0.0
        if ref is not None and ref.blade is not None:
            sigma = max(sigma, ref.blade.rms_m)
            if t is not None:
                spread = ref.blade.speed_se_m_s * abs(t - ref.blade.t_ref)
        return self.floor_m + self.k * math.sqrt(sigma ** 2 + spread ** 2)

    @property
    def prediction(self) -> Prediction | None:
        """The latest fit."""
        return self._prediction

    def in_force(self) -> Prediction | None:
        """The prediction observations are compared with: the committed one, else the
        latest fit."""
        return self._committed if self._committed is not None else self._prediction

    def commit(self, prediction: Prediction | None = None) -> None:
        """The brain acts on ``prediction`` (default: the latest fit) from now on."""
        self._committed = self._prediction if prediction is None else prediction

    def blade_frames(self) -> int:
        """Frames of the blade in the present fit."""
        return len(self._blade)

    def add(self, obs: Observation) -> Update:
        """Take one observation (times must increase); re-fit; say whether to re-plan."""
        bound = self.bound_m(obs.t)
        before = self.in_force()
        deviation = 0.0 if before is None else before.deviation(obs)
        replan = before is not None and before.blade is not None and deviation > bound
        if obs.blade is None:
            # out of P: the pass (if any) is over; a new one is a new attack
            if self._blade:
                self._committed = None
            self._blade.clear()
            self.attack_t = None
        else:
            if self._blade and self._blade[-1].blade is not None and \
                    self._blade[-1].blade.shape != obs.blade.shape:
                self._blade.clear()
            if not self._blade:
                self.attack_t = obs.t
            if replan:
                self._blade = [o for o in self._blade if o.t >= obs.t - REFIT_WINDOW_S]
                self._committed = None
            self._blade.append(obs)
        if obs.body is not None:
            self._body.append(obs)
            self._body = [o for o in self._body if o.t >= obs.t - self.body_window_s]
        self._prediction = self._fit(obs.t)
        return Update(obs.t, deviation, bound, replan, self._prediction)

    def _fit(self, t: float) -> Prediction | None:
        blade = None
        if len(self._blade) >= MIN_BLADE_FRAMES:
            times = np.array([o.t for o in self._blade])
            pts = np.stack([o.blade for o in self._blade if o.blade is not None])
            blade = fit_blade(times, pts)
        body = None
        if self._body:
            times = np.array([o.t for o in self._body])
            body = fit_body(times, np.array([o.body for o in self._body], dtype=float))
        if blade is None and body is None:
            return None
        return Prediction(t, blade, body)


def predict_all(observations: Sequence[Observation], commit_at: float | None = None,
                noise_m: float = 0.0, floor_m: float = 0.01, k: float = 4.0,
                body_window_s: float = 0.3) -> list[Update]:
    """Feed a whole series to a fresh :class:`Predictor`; every update, in order. With
    ``commit_at``, the fit is committed at the first frame at or after that time (as the
    brain does when it plans)."""
    p = Predictor(noise_m=noise_m, floor_m=floor_m, k=k, body_window_s=body_window_s)
    out = []
    for o in observations:
        out.append(p.add(o))
        if commit_at is not None and o.t >= commit_at - 1e-9 and p._committed is None \
                and p.prediction is not None and p.prediction.blade is not None:
            p.commit()
            commit_at = None
    return out


# ---------------------------------------------------------------------------------- to a scenario


def predicted_scenario(prediction: Prediction, own: Scenario, t0: float,
                       start_joints: tuple[float, float, float] | None = None,
                       lethality: Sequence[tuple[float, float]] | None = None) -> Scenario:
    """The prediction made at ``t0`` (scene time, s) as a scenario whose t = 0 is t0.

    Args:
        prediction: from :class:`Predictor`.
        own: the brain's own scenario: limb, speeds, lattice, obstacles, and its horizon on
            the scene clock (the bout's length); its opponent, if any, is ignored.
        t0: the present, s.
        start_joints: the limb's configuration now (default: ``own.start``).
        lethality: the body's profile (default: the scenario default, paper section 3.2.3).

    Returns:
        A scenario with the blade entering P at 0 on its predicted motion, the body on its
        predicted one, the horizon ``max(own.horizon_s − t0, MIN_HORIZON_S)``, and the prior
        ``after_parry`` (module docstring).
    """
    horizon = max(own.horizon_s - t0, MIN_HORIZON_S)
    body = None
    if prediction.body is not None:
        fit = prediction.body
        x0, x1, y0, y1 = fit.at(t0)
        motion = None
        if np.any(fit.velocity != 0):
            # from t0 on: how far the body still goes before the extrapolation holds
            left = max(BODY_EXTRAPOLATION_S - max(t0 - fit.t_ref, 0.0), 0.0)
            if left > 0:
                d = fit.velocity * left
                motion = Keyframes(frames=[Keyframe(t_s=0.0),
                                           Keyframe(t_s=left, offset_m=(float(d[0]),
                                                                        float(d[1])))])
        kwargs = {} if lethality is None else {"lethality": list(lethality)}
        body = Body(x_m=(x0, x1), y_m=(y0, y1), motion=motion, **kwargs)
    blade = None
    if prediction.blade is not None:
        fit_b = prediction.blade
        pts = fit_b.at(t0)
        shape: Literal["point", "segment"] = "point" if len(pts) == 1 else "segment"
        points = [(float(p[0]), float(p[1])) for p in pts]
        blade_motion: Arc | Keyframes | None
        if fit_b.kind == "arc":
            assert fit_b.pivot is not None
            blade_motion = Arc(pivot_m=(float(fit_b.pivot[0]), float(fit_b.pivot[1])),
                               angular_velocity_rad_s=fit_b.omega, start_s=0.0)
        elif np.any(fit_b.velocity != 0):
            d = fit_b.velocity * horizon
            blade_motion = Keyframes(frames=[Keyframe(t_s=0.0),
                                             Keyframe(t_s=horizon,
                                                      offset_m=(float(d[0]), float(d[1])))])
        else:
            blade_motion = None
        blade = Blade(shape=shape, points_m=points, window_s=(0.0, horizon),
                      motion=blade_motion)
    start = own.start if start_joints is None else Start(joints_rad=start_joints)
    objects = Objects(body=body, blade=blade, obstacles=own.objects.obstacles)
    data = own.model_dump()
    data.update(name=f"{own.name} (predicted at {t0:.3f} s)"[:200], start=start.model_dump(),
                horizon_s=horizon, objects=objects.model_dump(),
                after_parry=AfterParry().model_dump(), footwork=None)
    # validated like a scenario file: what the maps get is a scenario they accept
    return Scenario.model_validate(data)


def read_recording(path: str | Path) -> list[Observation]:
    """A recorded motion of the opponent: one :class:`protocol.messages.OpponentObservation`
    per line (JSON), as a tracker posts them to ``POST /v1/opponent`` (``t_s`` from the start
    of its bout, increasing). Blank lines are skipped.

    Raises:
        ValueError: naming the file, the line and the field, for a line that is not an
            observation or a time that does not increase; an empty or unreadable file.
    """
    out: list[Observation] = []
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: cannot read the recording "
                         f"({getattr(err, 'strerror', None) or err})") from None
    for number, line in enumerate(lines, 1):
        if not line.strip():
            continue
        try:
            msg = OpponentObservation.model_validate_json(line)
        except ValidationError as err:
            first = err.errors()[0]
            where = ".".join(str(v) for v in first["loc"])
            # a check of the whole observation names its field in its message
            why = str(first["msg"]).removeprefix("Value error, ")
            raise ValueError(f"{path}:{number}: " + (f"{where}: {why}" if where else why)
                             ) from None
        if out and not msg.t_s > out[-1].t:
            raise ValueError(f"{path}:{number}: t_s: {msg.t_s} s does not increase (the "
                             f"line before: {out[-1].t} s)")
        out.append(Observation.of(msg))
    if not out:
        raise ValueError(f"{path}: no observation in the recording")
    return out


def detect_observed(observations: Iterable[Observation], noise_m: float = 0.0
                    ) -> tuple[Prediction, float, float] | None:
    """:func:`detect` on observations rather than a scene: fed in order to a fresh
    :class:`Predictor` until its first fit of the blade. ``(prediction, detection time,
    attack_t)`` on the observations' clock (``attack_t``: when that pass entered P), or None
    when no attack is detected."""
    p = Predictor(noise_m=noise_m)
    for obs in observations:
        update = p.add(obs)
        if update.prediction is not None and update.prediction.blade is not None:
            assert p.attack_t is not None
            return update.prediction, obs.t, p.attack_t
    return None


def detect(scenario: Scenario, frame_s: float = 0.02, noise_m: float = 0.0,
           until_s: float | None = None) -> tuple[Prediction, float] | None:
    """The attack of ``scenario`` as the brain first sees it: the true scene
    (:func:`protocol.scenario.scene_at`) observed every ``frame_s`` (50 Hz, the telemetry's
    rate) from t = 0, fed to a fresh :class:`Predictor` (``noise_m`` is what it is told of
    the sensor) until its first fit of the blade. ``(prediction, detection time s)``, or None
    when no blade is seen before ``until_s`` (default: the horizon)."""
    end = scenario.horizon_s if until_s is None else until_s
    frames = (round(i * frame_s, 9) for i in range(int(math.floor(end / frame_s + 1e-9)) + 1))
    got = detect_observed((Observation.of_state(scene_at(scenario, t)) for t in frames),
                          noise_m)
    return None if got is None else (got[0], got[1])
