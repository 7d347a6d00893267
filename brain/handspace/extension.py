"""The analytic extension E(x) = E1 ∪ E2 ∪ E3 of a point object x (paper eqs 4–12).

E_j(x) is the set of hand-space points (xh, α) at which segment j of the limb — the upper arm
(j = 1), the forearm (j = 2) or the foil (j = 3) — passes through x. It is computed here as
sampled surfaces, the reference that the rasterised occupancy (:mod:`brain.handspace.occupancy`)
is tested against. Lengths are in metres (the paper's forearm l = 1 a.u. is ``limb.forearm``).

Elbow branch. Our limb's forearm always turns counter-clockwise from the upper arm (θ ∈ [0, π],
the branch of eq 16 that :func:`protocol.kinematics.inverse` takes), so a configuration is
admissible only when cross(elbow, hand − elbow) ≥ 0. The surfaces below are built from the
geometry of each contact and then filtered by that test and by the joint limits (a point whose
(φ, θ, α) breaks a limit is dropped). Where this departs from the printed formulas:

* E1 (eqs 5–6): as printed. F1(θ, x) = M (ρ − cos θ, sin θ) is the hand when the upper arm lies
  along x and the forearm turns by π − θ counter-clockwise: our branch. θ runs over the elbow's
  limits ∩ [0, π] (the paper's [0, π]) and φ = atan2(x2, x1) must lie within the shoulder's.
* E2 (eqs 7–9): as printed. With the elbow at relative angle φ to the line of x, the forearm
  turns counter-clockwise iff cross(e, x − e) = −ρ‖x‖ sin φ ≥ 0, i.e. φ ≤ 0: the printed
  φ ∈ [−φmax, 0] is exactly our branch (φ > 0 would need θ > π). The code nevertheless applies
  the same branch test as for E3, and the tests check both signs. The surface is sampled both
  in φ and in the forearm's direction (see :func:`extension_forearm`).
* E3 (eqs 10–12): not as printed. Eq 12 takes one intersection x_e of the circle |e| = ρ with
  the circle |e − x| = β, and eq 11 patches the orientation with a factor sign(α). Both are
  artefacts of one fixed elbow branch: for a contact at distance d along the foil, x − e =
  (l I + d R_α) u with u the forearm's direction and R_α the clockwise rotation, so
  β² = l² + d² + 2ld cos α and u = (l I + d R_α)ᵀ (x − e)/β² — no sign(α). We take *both*
  intersections e± and keep those that satisfy our branch test (for a given (d, α) zero, one or
  both may). The bound d ≥ dmin of the paper is the condition β ≥ |‖x‖ − ρ|; we also apply
  β ≤ ‖x‖ + ρ (the paper omits it; it matters for x near the shoulder) and, when cos α < 0, the
  second interval of small d that β ≥ |‖x‖ − ρ| allows. d ∈ [0, h].

Sampling: each E_j is a grid over its parameters with the inadmissible points masked, so where a
joint limit leaves only a sliver thinner than the grid step (at a corner of two limits) the
sampled surface can miss it; the rasterised occupancy does not depend on these samples.

Shapes (segments, rectangles) are extended by the extension of points sampled on their boundary
(:func:`extension_of_shape`): a limb that starts outside a shape meets it on its boundary.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import Limb, forward, inverse, reachable

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]

# slack of the branch test cross(elbow, hand − elbow) ≥ 0, relative to ρ·l: a straight or
# folded arm has cross = 0 up to round-off
_BRANCH_RTOL = 1e-12
_LIMIT_ATOL = 1e-9
# a point this close to the shoulder (m) is the shoulder: the upper arm always passes through it
_SHOULDER_M = 1e-9


@dataclass(frozen=True)
class SegmentExtension:
    """E_j(x) for one segment, sampled on a grid of its parameters.

    Attributes:
        segment: ``"upper_arm"`` (E1), ``"forearm"`` (E2) or ``"foil"`` (E3).
        hand: ``(..., 2)`` hand positions xh, m; NaN where not ``valid``.
        alpha: ``(...)`` wrist angles α, rad; NaN where not ``valid``.
        valid: ``(...)`` mask of the grid points that are configurations of the limb (right
            elbow branch, reachable, within joint limits).
    """

    segment: str
    hand: FloatArray
    alpha: FloatArray
    valid: BoolArray

    @property
    def empty(self) -> bool:
        return not bool(self.valid.any())

    def points(self) -> tuple[FloatArray, FloatArray]:
        """The valid points: ``(hand (m, 2) m, alpha (m,) rad)``."""
        return self.hand[self.valid], self.alpha[self.valid]


@dataclass(frozen=True)
class Extension:
    """E(x) = E1 ∪ E2 ∪ E3 (eq 4) of a point x, per segment."""

    x: FloatArray
    upper_arm: SegmentExtension
    forearm: SegmentExtension
    foil: SegmentExtension

    @property
    def segments(self) -> tuple[SegmentExtension, SegmentExtension, SegmentExtension]:
        return (self.upper_arm, self.forearm, self.foil)

    def points(self) -> tuple[FloatArray, FloatArray]:
        """All valid points of E(x): ``(hand (m, 2) m, alpha (m,) rad)``."""
        parts = [s.points() for s in self.segments]
        return (np.concatenate([p[0] for p in parts]).reshape(-1, 2),
                np.concatenate([p[1] for p in parts]))


def _rot(angle: FloatArray, v: FloatArray) -> FloatArray:
    """Rotate ``(..., 2)`` vectors counter-clockwise by ``angle``."""
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def _admissible(limb: Limb, elbow: FloatArray, hand: FloatArray, alpha: FloatArray,
                candidate: BoolArray) -> BoolArray:
    """Which candidate points are configurations: our elbow branch, reach, joint limits."""
    fore = hand - elbow
    cross = elbow[..., 0] * fore[..., 1] - elbow[..., 1] * fore[..., 0]
    ok = candidate & (cross >= -_BRANCH_RTOL * limb.upper_arm * limb.forearm)
    ok &= np.isfinite(hand).all(-1) & np.isfinite(alpha)
    safe_hand = np.where(ok[..., None], hand, [(limb.reach_min + limb.reach_max) / 2, 0.0])
    ok &= reachable(limb, safe_hand)
    safe_hand = np.where(ok[..., None], hand, [(limb.reach_min + limb.reach_max) / 2, 0.0])
    safe_alpha = np.where(ok, alpha, 0.0)
    q = inverse(limb, safe_hand, safe_alpha, check_limits=False)
    lim = limb.limits_array()
    ok &= ((q >= lim[:, 0] - _LIMIT_ATOL) & (q <= lim[:, 1] + _LIMIT_ATOL)).all(-1)
    return ok


def _finish(limb: Limb, name: str, elbow: FloatArray, hand: FloatArray, alpha: FloatArray,
            candidate: BoolArray) -> SegmentExtension:
    ok = _admissible(limb, elbow, hand, alpha, candidate)
    return SegmentExtension(name, np.where(ok[..., None], hand, np.nan),
                            np.where(ok, alpha, np.nan), ok)


def extension_upper_arm(limb: Limb, x: FloatArray, n: int = 64) -> SegmentExtension:
    """E1(x), eqs 5–6: grid ``(n θ, n α)``; empty when ‖x‖ > ρ (beyond the upper arm)."""
    lo_t, hi_t = max(limb.limits[1][0], 0.0), min(limb.limits[1][1], np.pi)
    theta = np.linspace(lo_t, hi_t, n)[:, None]
    alpha = np.broadcast_to(np.linspace(*limb.wrist_range, n)[None, :], (n, n))
    r = float(np.hypot(*x))
    u = x / r if r > 0 else np.array([1.0, 0.0])
    elbow = np.broadcast_to(limb.upper_arm * u, (n, n, 2))
    # eq 6 in metres: xh = M (ρ − l cos θ, l sin θ), M the rotation taking x1 to x/‖x‖
    local = np.stack([limb.upper_arm - limb.forearm * np.cos(theta),
                      limb.forearm * np.sin(theta)], axis=-1)
    hand = np.broadcast_to(_rot(np.arctan2(u[1], u[0]), local), (n, n, 2))
    candidate = np.full((n, n), 0 < r <= limb.upper_arm)
    return _finish(limb, "upper_arm", elbow, hand, alpha, candidate)


def extension_forearm(limb: Limb, x: FloatArray, n: int = 64, *,
                      both_signs: bool = False) -> SegmentExtension:
    """E2(x), eqs 7–9: the forearm through x with the elbow at relative angle φ ∈ [−φmax, 0]
    to the line of x (eq 9's φmax).

    Grid ``(3, n, n α)``: row 0 samples eq 8 uniformly in φ; rows 1–2 sample the same set
    uniformly in the forearm's direction γ (the two roots below), because for x near the elbow
    the hand of eq 8 swings round fast in φ, while in γ it moves fast where the two roots meet
    — together they cover E2 evenly. For a direction u(γ), the elbow e = x − λu lies on
    |e| = ρ for λ = x·u ± sqrt((x·u)² − ‖x‖² + ρ²), kept when 0 ≤ λ ≤ l; the hand is e + l u.
    With ``both_signs`` the printed range φ ≤ 0 is not imposed and the branch test alone drops
    φ > 0 (used by the tests to show that the printed range is the whole of our branch).
    """
    rho, ell = limb.upper_arm, limb.forearm
    r = float(np.hypot(*x))
    psi = np.arctan2(x[1], x[0])
    alpha = np.broadcast_to(np.linspace(*limb.wrist_range, n)[None, None, :], (3, n, n))
    # eq 8 over φ ∈ [−φmax, 0] (or [−φmax, φmax])
    cos_max = np.clip((rho**2 + r**2 - ell**2) / (2 * rho * max(r, 1e-300)), -1.0, 1.0)
    pmax = float(np.arccos(cos_max))  # eq 9
    rel = np.linspace(-pmax, pmax if both_signs else 0.0, n)
    e_phi = rho * np.stack([np.cos(psi + rel), np.sin(psi + rel)], axis=-1)  # ρ M (cos φ, sin φ)
    lam_phi = np.linalg.norm(x - e_phi, axis=-1)  # λ_x(φ) of eq 8
    h_phi = e_phi + ell * (x - e_phi) / np.where(lam_phi > 0, lam_phi, 1.0)[:, None]
    ok_phi = (lam_phi > 0) & (lam_phi <= ell * (1 + 1e-12))
    # the same set over the forearm's direction γ
    gamma = np.linspace(-np.pi, np.pi, n)[:, None]
    u = np.concatenate([np.cos(gamma), np.sin(gamma)], axis=-1)  # (n, 2)
    xu = u @ x
    disc = xu**2 - r**2 + rho**2
    root = np.sqrt(np.maximum(disc, 0.0))
    lam = np.stack([xu - root, xu + root])  # (2, n)
    e_gam = x - lam[..., None] * u
    h_gam = e_gam + ell * u
    ok_gam = (disc >= 0) & (lam >= 0) & (lam <= ell * (1 + 1e-12))
    elbow = np.concatenate([e_phi[None], e_gam])  # (3, n, 2)
    hand = np.concatenate([h_phi[None], h_gam])
    candidate = np.concatenate([ok_phi[None], ok_gam]) & (r > 0)
    if not both_signs:
        rel_e = np.angle(np.exp(1j * (np.arctan2(elbow[..., 1], elbow[..., 0]) - psi)))
        candidate &= rel_e <= 1e-12
    expand = (3, n, n)
    return _finish(limb, "forearm", np.broadcast_to(elbow[:, :, None, :], expand + (2,)),
                   np.broadcast_to(hand[:, :, None, :], expand + (2,)), alpha,
                   np.broadcast_to(candidate[:, :, None], expand))


def _foil_distances(limb: Limb, r: float, alpha: FloatArray, n: int) -> tuple[FloatArray,
                                                                              BoolArray]:
    """The d ∈ [0, h] (m) at which the circles |e| = ρ and |e − x| = β(d, α) meet: up to two
    intervals per α. Returns ``d (2, n, nα)`` and ``valid (2, n, nα)``."""
    rho, ell, h = limb.upper_arm, limb.forearm, limb.foil
    c, s = np.cos(alpha), np.sin(alpha)
    # β² = d² + 2 l d cos α + l² ≤ (‖x‖ + ρ)²  ⇔  d ∈ [dA, dB]
    disc_hi = (r + rho) ** 2 - (ell * s) ** 2
    root_hi = np.sqrt(np.maximum(disc_hi, 0.0))
    d_a, d_b = -ell * c - root_hi, -ell * c + root_hi
    # β² ≥ (‖x‖ − ρ)²  ⇔  d ∉ (dC, dD)  (all d when the discriminant is negative)
    disc_lo = (r - rho) ** 2 - (ell * s) ** 2
    root_lo = np.sqrt(np.maximum(disc_lo, 0.0))
    # (without a cut, the first interval is masked below and the second spans all of [dA, dB])
    d_c = np.where(disc_lo > 0, -ell * c - root_lo, 0.0)
    d_d = np.where(disc_lo > 0, -ell * c + root_lo, 0.0)
    lo1, hi1 = np.maximum(0.0, d_a), np.minimum.reduce([np.full_like(c, h), d_b, d_c])
    lo2 = np.maximum.reduce([np.zeros_like(c), d_a, d_d])  # the paper's dmin when d_a ≤ 0
    hi2 = np.minimum(h, d_b)
    t = np.linspace(0.0, 1.0, n)[:, None]
    d = np.stack([lo1 + t * (hi1 - lo1), lo2 + t * (hi2 - lo2)])
    ok = np.stack([np.broadcast_to((hi1 >= lo1) & (disc_hi >= 0), d.shape[1:]),
                   np.broadcast_to((hi2 >= lo2) & (disc_hi >= 0), d.shape[1:])])
    # the first interval is only distinct from the second when the lower circle bound cuts
    ok[0] &= np.broadcast_to(disc_lo > 0, d.shape[1:])
    return d, ok


def extension_foil(limb: Limb, x: FloatArray, n: int = 64) -> SegmentExtension:
    """E3(x), eqs 10–12 with both elbow candidates (see the module's docstring).

    Grid ``(2 elbows e±, 2 d-intervals, n d, n α)``.
    """
    rho, ell = limb.upper_arm, limb.forearm
    r = float(np.hypot(*x))
    alpha = np.linspace(*limb.wrist_range, n)[None, :]
    shape = (2, 2, n, n)
    if r == 0:
        nan = np.full(shape + (2,), np.nan)
        return SegmentExtension("foil", nan, np.full(shape, np.nan), np.zeros(shape, bool))
    d, ok_d = _foil_distances(limb, r, alpha, n)  # (2, n, n)
    beta2 = d**2 + 2 * ell * d * np.cos(alpha) + ell**2
    # eq 12 generalised: both intersections of |e| = ρ and |e − x| = β, in the frame of x
    a = (r**2 + rho**2 - beta2) / (2 * r)
    height = np.sqrt(np.maximum(rho**2 - a**2, 0.0))
    psi = np.arctan2(x[1], x[0])
    sign = np.array([-1.0, 1.0])[:, None, None, None]  # −: the printed eq 12
    local = np.stack(np.broadcast_arrays(a[None], sign * height[None]), axis=-1)
    elbow = _rot(np.full(shape, psi), local)
    # u = (l I + d R_α)ᵀ (x − e)/β², R_α clockwise: (l I + d R_α)ᵀ = l I + d R_{−α}
    w = x - elbow
    u = (ell * w + d[None, ..., None] * _rot(np.broadcast_to(alpha, shape), w)) / beta2[None, ...,
                                                                                      None]
    hand = elbow + ell * u
    alphas = np.broadcast_to(alpha, shape)
    candidate = np.broadcast_to(ok_d[None], shape)
    return _finish(limb, "foil", elbow, hand, alphas, candidate)


def extension(limb: Limb, x: tuple[float, float] | FloatArray, n: int = 64) -> Extension:
    """E(x) = E1(x) ∪ E2(x) ∪ E3(x) (eq 4) of a point x (``(2,)`` m), each sampled with ``n``
    points per parameter (E1: θ × α, E2: φ × α, E3: d × α with two elbows and up to two
    intervals of d)."""
    p = np.asarray(x, dtype=np.float64)
    if p.shape != (2,) or not np.isfinite(p).all():
        raise ValueError(f"x: expected a finite point (x1, x2) in metres, got {p!r}")
    if n < 2:
        raise ValueError(f"n: at least 2 samples per parameter, got {n}")
    if np.hypot(*p) < _SHOULDER_M:
        raise ValueError(f"x: ({p[0]:.3g}, {p[1]:.3g}) m is the shoulder itself, which every "
                         "configuration touches")
    return Extension(p, extension_upper_arm(limb, p, n), extension_forearm(limb, p, n),
                     extension_foil(limb, p, n))


def boundary_points(shape: str, points: FloatArray, spacing: float) -> FloatArray:
    """Points ``(m, 2)`` m on the boundary of a point, segment or axis-aligned rectangle (two
    corners), at most ``spacing`` m apart."""
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    if shape == "point":
        return pts[:1].copy()
    if shape == "segment":
        edges = [(pts[0], pts[1])]
    elif shape == "rect":
        (x0, y0), (x1, y1) = pts.min(0), pts.max(0)
        c = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
        edges = [(c[i], c[(i + 1) % 4]) for i in range(4)]
    else:
        raise ValueError(f"shape: {shape!r} is not one of point, segment, rect")
    out = []
    for a, b in edges:
        m = max(2, int(np.ceil(np.linalg.norm(b - a) / spacing)) + 1)
        out.append(a + np.linspace(0.0, 1.0, m)[:, None] * (b - a))
    return np.concatenate(out)


def extension_of_shape(limb: Limb, shape: str, points: FloatArray, *, spacing: float = 0.005,
                       n: int = 32) -> tuple[FloatArray, FloatArray]:
    """E of a shape: the union of E(x) over boundary points at most ``spacing`` m apart.

    Returns ``(hand (m, 2) m, alpha (m,) rad)``, the valid points of all the extensions.
    """
    hands, alphas = [], []
    for x in boundary_points(shape, points, spacing):
        h, a = extension(limb, x, n).points()
        hands.append(h)
        alphas.append(a)
    return np.concatenate(hands).reshape(-1, 2), np.concatenate(alphas)


def segment_through(limb: Limb, hand: FloatArray, alpha: FloatArray, segment: int,
                    x: FloatArray) -> FloatArray:
    """Distance (m) from x to segment ``segment`` (1 upper arm, 2 forearm, 3 foil) of the limbs
    at ``(hand (..., 2), alpha (...))``, by eq 16 and forward kinematics: 0 on E_j(x)."""
    pose = forward(limb, inverse(limb, hand, alpha, check_limits=False)).points()
    a, b = pose[..., segment - 1, :], pose[..., segment, :]
    ab = b - a
    t = np.clip(((x - a) * ab).sum(-1) / (ab * ab).sum(-1), 0.0, 1.0)
    return np.linalg.norm(x - (a + t[..., None] * ab), axis=-1)
