"""The limb model shared by the brain and the Avatar (paper section 2.2, eqs 3, 9 and 16).

Frames and conventions
----------------------
The workspace is the plane P: the shoulder at the origin, x1 towards the opponent, x2 up.
The limb has three segments: upper arm (length ρ·l), forearm (l) and foil (h·l).

Joint angles, in radians, in the order ``(φ, θ, α)`` = ``(shoulder, elbow, wrist)``:

* φ, the shoulder: angle of the upper arm from the x1 axis, counter-clockwise positive;
* θ ∈ [0, π], the elbow: the interior angle between upper arm and forearm (π: straight arm).
  The forearm turns counter-clockwise from the upper arm by π − θ — the elbow branch of eq 16;
* α, the wrist: the foil's angle to the forearm, **clockwise** positive (eq 11 uses the
  clockwise rotation R_α).

Lengths and positions on this interface are in metres. Every function is vectorised: joint
arrays have shape ``(..., 3)``, hand points ``(..., 2)`` and wrist angles ``(...)``.

The shrinkage C(L) = (xh, α) (eq 3) reduces the whole limb to one point of the hand-space;
:func:`unshrink` is its inverse.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from protocol.errors import JointLimitError, UnreachableError

JOINT_NAMES: tuple[str, str, str] = ("shoulder", "elbow", "wrist")

# Relative slack on the reach of the annulus, so that points computed by FK on the boundary
# (straight arm) are not rejected by round-off.
_REACH_RTOL = 1e-9
# Absolute slack on joint limits (rad), for the same reason.
_LIMIT_ATOL = 1e-9

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class Limb:
    """Geometry and joint limits of the three-segment limb.

    Attributes:
        upper_arm: shoulder to elbow, m (ρ·l in the paper).
        forearm: elbow to hand, m (l, the paper's unit of length).
        foil: hand to foil tip, m (h·l).
        limits: ``(3, 2)`` array of ``[lower, upper]`` joint limits in rad, rows in the order
            of :data:`JOINT_NAMES`.
    """

    upper_arm: float
    forearm: float
    foil: float
    limits: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-np.pi, np.pi),
        (0.0, np.pi),
        (-np.pi / 2, np.pi / 2),
    )

    def __post_init__(self) -> None:
        for name in ("upper_arm", "forearm", "foil"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"{name}: length must be a positive number of metres, got {value}")
        for name, (lo, hi) in zip(JOINT_NAMES, self.limits, strict=True):
            if not lo < hi:
                raise ValueError(f"limits.{name}: lower {lo} must be below upper {hi}")

    @property
    def rho(self) -> float:
        """ρ: upper arm in units of the forearm (paper's a.u.)."""
        return self.upper_arm / self.forearm

    @property
    def h(self) -> float:
        """h: foil in units of the forearm."""
        return self.foil / self.forearm

    @property
    def reach_min(self) -> float:
        """Inner radius of the hand annulus, m: |ρ − l|."""
        return abs(self.upper_arm - self.forearm)

    @property
    def reach_max(self) -> float:
        """Outer radius of the hand annulus, m: ρ + l."""
        return self.upper_arm + self.forearm

    @property
    def wrist_range(self) -> tuple[float, float]:
        """J = [α_min, α_max], rad."""
        lo, hi = self.limits[2]
        return (lo, hi)

    def limits_array(self) -> FloatArray:
        return np.asarray(self.limits, dtype=np.float64)


@dataclass(frozen=True)
class LimbPose:
    """The limb L in the workspace: the four joint points, each ``(..., 2)`` in metres."""

    shoulder: FloatArray
    elbow: FloatArray
    hand: FloatArray
    tip: FloatArray

    def points(self) -> FloatArray:
        """``(..., 4, 2)``: shoulder, elbow, hand, tip."""
        return np.stack([self.shoulder, self.elbow, self.hand, self.tip], axis=-2)


def _where(shape: tuple[int, ...], flat_index: int) -> str:
    """``[i, j]`` for an element of an array input, empty for a scalar one."""
    if not shape:
        return ""
    return "[" + ", ".join(str(int(i)) for i in np.unravel_index(flat_index, shape)) + "]"


def check_joint_limits(limb: Limb, joints: ArrayLike, field: str = "joints") -> None:
    """Raise :class:`JointLimitError` naming the first joint angle outside its limits.

    Args:
        joints: ``(..., 3)`` joint angles (φ, θ, α), rad.
        field: name of the input in the message (e.g. ``"points"``).
    """
    q = np.asarray(joints, dtype=np.float64)
    lim = limb.limits_array()
    batch = q.shape[:-1]
    flat = q.reshape(-1, 3)
    bad_nan = ~np.isfinite(flat)
    low = flat < lim[:, 0] - _LIMIT_ATOL
    high = flat > lim[:, 1] + _LIMIT_ATOL
    bad = bad_nan | low | high
    if not bad.any():
        return
    row, col = np.argwhere(bad)[0]
    value = float(flat[row, col])
    name = f"{field}{_where(batch, int(row))}.{JOINT_NAMES[col]}"
    if bad_nan[row, col]:
        raise JointLimitError(name, value, None, f"{value} is not a finite angle")
    if low[row, col]:
        bound = float(lim[col, 0])
        raise JointLimitError(
            name, value, bound, f"{value:.4f} rad is below the lower limit {bound:.4f} rad"
        )
    bound = float(lim[col, 1])
    raise JointLimitError(
        name, value, bound, f"{value:.4f} rad is above the upper limit {bound:.4f} rad"
    )


def forward(limb: Limb, joints: ArrayLike) -> LimbPose:
    """Forward kinematics: joint angles to the limb's points in the plane.

    Args:
        joints: ``(..., 3)`` angles (φ, θ, α), rad. Limits are not checked here.

    Returns:
        :class:`LimbPose` with shoulder, elbow, hand and tip, each ``(..., 2)`` m.
    """
    q = np.asarray(joints, dtype=np.float64)
    if q.shape[-1:] != (3,):
        raise ValueError(f"joints: expected shape (..., 3), got {q.shape}")
    phi, theta, alpha = q[..., 0], q[..., 1], q[..., 2]
    forearm_dir = phi + np.pi - theta  # the forearm turns counter-clockwise by π − θ
    foil_dir = forearm_dir - alpha  # the wrist flexes clockwise
    shoulder = np.zeros(q.shape[:-1] + (2,))
    elbow = limb.upper_arm * np.stack([np.cos(phi), np.sin(phi)], axis=-1)
    hand = elbow + limb.forearm * np.stack([np.cos(forearm_dir), np.sin(forearm_dir)], axis=-1)
    tip = hand + limb.foil * np.stack([np.cos(foil_dir), np.sin(foil_dir)], axis=-1)
    return LimbPose(shoulder=shoulder, elbow=elbow, hand=hand, tip=tip)


def reachable(limb: Limb, hand: ArrayLike) -> NDArray[np.bool_]:
    """``(...)`` mask of hand points inside the annulus of reach (and off the central line)."""
    xh = np.asarray(hand, dtype=np.float64)
    with np.errstate(over="ignore"):  # a point too far for a float is beyond reach: inf
        r = np.hypot(xh[..., 0], xh[..., 1])
    scale = limb.reach_max
    return (
        np.isfinite(r)
        & (r <= limb.reach_max * (1 + _REACH_RTOL))
        & (r >= limb.reach_min - _REACH_RTOL * scale)
        & (r > _REACH_RTOL * scale)
    )


def _check_reach(limb: Limb, xh: FloatArray, field: str) -> None:
    with np.errstate(over="ignore"):  # as in reachable()
        r = np.hypot(xh[..., 0], xh[..., 1])
    ok = reachable(limb, xh)
    if ok.all():
        return
    flat = int(np.argmin(ok.reshape(-1)))
    point = xh.reshape(-1, 2)[flat]
    value = float(r.reshape(-1)[flat])
    name = f"{field}{_where(xh.shape[:-1], flat)}"
    shown = f"({point[0]:.4g}, {point[1]:.4g}) m"
    if not np.isfinite(point).all():
        raise UnreachableError(name, value, None, f"hand {shown} is not a finite point")
    if value > limb.reach_max * (1 + _REACH_RTOL):
        raise UnreachableError(
            name, value, limb.reach_max,
            f"hand {shown} is beyond reach {limb.reach_max:.4g} m (distance {value:.4g} m)",
        )
    bound = max(limb.reach_min, _REACH_RTOL * limb.reach_max)
    raise UnreachableError(
        name, value, bound,
        f"hand {shown} is inside the inner reach {bound:.4g} m (distance {value:.4g} m)",
    )


def _half_angle_factors(limb: Limb, r: FloatArray) -> tuple[FloatArray, ...]:
    """The four factors of Heron's formula for the triangle (ρ, l, ‖x‖), clipped at 0.

    Half-angle formulas on these factors give the angles of eqs 9 and 16 without the
    cancellation that arccos suffers near a straight or folded arm (where it loses half the
    digits: 1e-8 rad instead of 1e-16).
    """
    rho, ell = limb.upper_arm, limb.forearm
    s_all = rho + ell + r
    s_rho = np.maximum(ell + r - rho, 0.0)  # 2(s − ρ)
    s_ell = np.maximum(rho + r - ell, 0.0)  # 2(s − l)
    s_r = np.maximum(rho + ell - r, 0.0)  # 2(s − ‖x‖)
    return s_all, s_rho, s_ell, s_r


def phi_max(limb: Limb, point: ArrayLike) -> FloatArray:
    """Eq 9: angle at the shoulder between the upper arm and the line to ``point``, rad.

    φmax = arccos((ρ² + ‖x‖² − l²)/(2ρ‖x‖)), evaluated by the half-angle formula
    tan(φmax/2) = sqrt((s − ρ)(s − ‖x‖) / (s (s − l))) for accuracy. ``point`` is ``(..., 2)``
    in metres and must be reachable by the hand.
    """
    x = np.asarray(point, dtype=np.float64)
    r = np.hypot(x[..., 0], x[..., 1])
    s_all, s_rho, s_ell, s_r = _half_angle_factors(limb, r)
    return 2.0 * np.arctan2(np.sqrt(s_rho * s_r), np.sqrt(s_all * s_ell))


def elbow_angle(limb: Limb, point: ArrayLike) -> FloatArray:
    """Eq 16: θ = π − arccos((‖xh‖² − ρ² − l²)/(2ρl)) ∈ [0, π], the elbow's interior angle,
    evaluated by tan(θ/2) = sqrt((s − ρ)(s − l) / (s (s − ‖xh‖))) for accuracy."""
    x = np.asarray(point, dtype=np.float64)
    r = np.hypot(x[..., 0], x[..., 1])
    s_all, s_rho, s_ell, s_r = _half_angle_factors(limb, r)
    return 2.0 * np.arctan2(np.sqrt(s_rho * s_ell), np.sqrt(s_all * s_r))


def _wrap(angle: FloatArray, lower: float, upper: float) -> FloatArray:
    """The representative of ``angle`` modulo 2π inside [lower, upper] when there is one, else
    the one nearest to the interval's centre (so that a limit error reports a telling value)."""
    centre = (lower + upper) / 2
    near = centre + np.remainder(angle - centre + np.pi, 2 * np.pi) - np.pi
    for shift in (-2 * np.pi, 2 * np.pi):
        alt = near + shift
        inside = (alt >= lower - _LIMIT_ATOL) & (alt <= upper + _LIMIT_ATOL)
        near = np.where(inside & ~((near >= lower - _LIMIT_ATOL) & (near <= upper + _LIMIT_ATOL)),
                        alt, near)
    return near


def inverse(
    limb: Limb,
    hand: ArrayLike,
    alpha: ArrayLike,
    *,
    check_limits: bool = True,
    field: str = "hand",
) -> FloatArray:
    """Inverse kinematics by eq 16, with the paper's elbow branch (θ ∈ [0, π]).

    φ = atan2(xh2, xh1) − φmax(xh),   θ = π − arccos((‖xh‖² − ρ² − l²)/(2ρl)),

    written here with the forearm l in metres rather than 1 a.u., and evaluated by half-angle
    formulas (see :func:`elbow_angle`) to keep full precision near a straight arm. φ is shifted
    by 2π into the shoulder's limit interval when it can be.

    Args:
        hand: ``(..., 2)`` hand positions xh, m.
        alpha: ``(...)`` wrist angles, rad (broadcast against the hand's batch shape).
        check_limits: raise :class:`JointLimitError` when a result lies beyond the limits.
        field: name of the input in error messages.

    Returns:
        ``(..., 3)`` joint angles (φ, θ, α), rad.

    Raises:
        UnreachableError: a hand point outside the annulus (the index is named).
        JointLimitError: with ``check_limits``, a joint beyond its limits.
    """
    xh = np.asarray(hand, dtype=np.float64)
    if xh.shape[-1:] != (2,):
        raise ValueError(f"{field}: expected shape (..., 2), got {xh.shape}")
    a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), xh.shape[:-1])
    _check_reach(limb, xh, field)
    theta = elbow_angle(limb, xh)
    phi = np.arctan2(xh[..., 1], xh[..., 0]) - phi_max(limb, xh)
    phi = _wrap(phi, *limb.limits[0])
    q = np.stack([phi, theta, a], axis=-1)
    if check_limits:
        check_joint_limits(limb, q, field=field)
    return q


def feasible(limb: Limb, hand: ArrayLike, alpha: ArrayLike) -> NDArray[np.bool_]:
    """``(...)`` mask of hand-space points (xh, α) that the limb can take within its limits."""
    xh = np.asarray(hand, dtype=np.float64)
    a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), xh.shape[:-1])
    ok = reachable(limb, xh)
    mid = (limb.reach_min + limb.reach_max) / 2
    safe = np.where(ok[..., None], xh, np.array([mid, 0.0]))
    q = inverse(limb, safe, a, check_limits=False)
    lim = limb.limits_array()
    within = (q >= lim[:, 0] - _LIMIT_ATOL) & (q <= lim[:, 1] + _LIMIT_ATOL)
    return ok & within.all(axis=-1)


def shrink(pose: LimbPose) -> tuple[FloatArray, FloatArray]:
    """The shrinkage C(L) = (xh, α) of eq 3: the limb reduced to one hand-space point.

    Args:
        pose: the limb's points, each ``(..., 2)`` m.

    Returns:
        ``(hand (..., 2) m, alpha (...) rad)``, α being the clockwise angle from the forearm to
        the foil, in (−π, π].
    """
    forearm = pose.hand - pose.elbow
    foil = pose.tip - pose.hand
    # clockwise angle from forearm to foil = −(counter-clockwise angle)
    cross = forearm[..., 0] * foil[..., 1] - forearm[..., 1] * foil[..., 0]
    dot = (forearm * foil).sum(axis=-1)
    alpha = -np.arctan2(cross, dot)
    return np.array(pose.hand, dtype=np.float64, copy=True), alpha


def unshrink(
    limb: Limb, hand: ArrayLike, alpha: ArrayLike, *, check_limits: bool = True
) -> LimbPose:
    """The inverse of :func:`shrink`: the limb in the workspace for a hand-space point (eq 16)."""
    return forward(limb, inverse(limb, hand, alpha, check_limits=check_limits))


def joints_dict(q: Sequence[float]) -> dict[str, float]:
    """``{"shoulder": φ, "elbow": θ, "wrist": α}`` for one configuration."""
    return {name: float(v) for name, v in zip(JOINT_NAMES, q, strict=True)}
