"""Contacts between the limb and the scene in the workspace, classified as in SPEC section 4.

This is the exact, plain-NumPy geometry: distances between segments and rectangles in the
plane (:func:`classify`), what verifies trajectories in continuous time. The rasterised
occupancy inflates each piece of the limb (:func:`pieces`) into the convex set it sweeps over a
cell; :func:`classify_hulls` is the plain-NumPy reference for that test (separating axes), with
the same classes and priority, and the numba kernels are tested against it.

| label   | contact |
| ------- | ------- |
| attack  | the foil's tip zone (its last :data:`TIP_FRACTION`) touches the opponent's body |
| defence | the subject's foil touches the opponent's blade: a parry |
| hit     | the blade touches the subject's upper arm or forearm |
| block   | any other contact: the foil's side or the arm on the body, anything on an obstacle |

When several hold at once the label is the first in ``LABEL_PRIORITY`` (hit, defence, attack,
block).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT
from protocol.scenario import SceneSeries, SceneState

TIP_FRACTION = 0.05
"""The tip zone: the last 5 % of the foil."""

Array = NDArray[np.float64]


def point_segment_distance(p: Array, a: Array, b: Array) -> Array:
    """Distance from points ``p`` to segments ``[a, b]``; all ``(..., 2)``, broadcast."""
    ab = b - a
    denom = (ab * ab).sum(-1)
    u = np.where(denom > 0, ((p - a) * ab).sum(-1) / np.where(denom > 0, denom, 1.0), 0.0)
    u = np.clip(u, 0.0, 1.0)
    return np.linalg.norm(p - (a + u[..., None] * ab), axis=-1)


def _cross(u: Array, v: Array) -> Array:
    return u[..., 0] * v[..., 1] - u[..., 1] * v[..., 0]


def segments_intersect(p0: Array, p1: Array, q0: Array, q1: Array) -> NDArray[np.bool_]:
    """Whether segments ``[p0, p1]`` and ``[q0, q1]`` cross (proper or touching)."""
    d1 = _cross(q1 - q0, p0 - q0)
    d2 = _cross(q1 - q0, p1 - q0)
    d3 = _cross(p1 - p0, q0 - p0)
    d4 = _cross(p1 - p0, q1 - p0)
    return (d1 * d2 <= 0) & (d3 * d4 <= 0) & ~((d1 == 0) & (d2 == 0))


def segment_distance(p0: Array, p1: Array, q0: Array, q1: Array) -> Array:
    """Distance between segments ``[p0, p1]`` and ``[q0, q1]``; ``(..., 2)`` broadcast."""
    d = np.minimum.reduce([
        point_segment_distance(p0, q0, q1), point_segment_distance(p1, q0, q1),
        point_segment_distance(q0, p0, p1), point_segment_distance(q1, p0, p1),
    ])
    return np.where(segments_intersect(p0, p1, q0, q1), 0.0, d)


def segment_rect_distance(p0: Array, p1: Array,
                          rect: tuple[float, float, float, float] | Array) -> Array:
    """Distance from segments ``[p0, p1]`` to an axis-aligned rectangle
    ``(x_lo, x_hi, y_lo, y_hi)`` (0 when the segment enters it). ``rect`` may also be an array
    ``(m, 4)`` of rectangles, one per leading row of ``p0``/``p1`` (``(m, ..., 2)``).

    0 where the segment meets the rectangle (Liang–Barsky clipping); elsewhere the closest
    pair of two disjoint convex sets has an end of the segment or a corner of the rectangle in
    it: the smaller of the ends' distances to the rectangle and the corners' to the segment
    (the same value as the minimum over the four edges, :func:`segment_distance`, at a
    quarter of the arithmetic; the tests compare both)."""
    r = np.asarray(rect, dtype=np.float64)
    x0, x1, y0, y1 = (r[..., i] for i in range(4))
    if r.ndim > 1:  # one rectangle per row: broadcast over the other axes of the segments
        extra = (1,) * (np.ndim(p0) - 2)
        x0, x1, y0, y1 = (v.reshape(v.shape + extra) for v in (x0, x1, y0, y1))
    p0 = np.asarray(p0, dtype=np.float64)
    p1 = np.asarray(p1, dtype=np.float64)

    def to_rect(p: Array) -> Array:
        dx = np.maximum(np.maximum(x0 - p[..., 0], p[..., 0] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - p[..., 1], p[..., 1] - y1), 0.0)
        return np.hypot(dx, dy)

    d = np.minimum(to_rect(p0), to_rect(p1))
    for cx, cy in ((x0, y0), (x1, y0), (x1, y1), (x0, y1)):
        corner = np.stack(np.broadcast_arrays(cx, cy), axis=-1)
        d = np.minimum(d, point_segment_distance(corner, p0, p1))
    # Liang–Barsky: the parameter interval of the segment inside the rectangle
    ex, ey = p1[..., 0] - p0[..., 0], p1[..., 1] - p0[..., 1]
    lo = np.zeros(np.broadcast_shapes(d.shape))
    hi = np.ones_like(lo)
    outside = np.zeros(lo.shape, bool)
    with np.errstate(divide="ignore", invalid="ignore"):
        for pk, qk in ((-ex, p0[..., 0] - x0), (ex, x1 - p0[..., 0]),
                       (-ey, p0[..., 1] - y0), (ey, y1 - p0[..., 1])):
            ratio = qk / pk
            lo = np.where(pk < 0, np.maximum(lo, ratio), lo)
            hi = np.where(pk > 0, np.minimum(hi, ratio), hi)
            outside |= (pk == 0) & (qk < 0)
    meets = ~outside & (lo <= hi)
    return np.where(meets, 0.0, d)


def _object_distance(p0: Array, p1: Array, shape: str, pts: Array) -> Array:
    if shape == "point":
        return point_segment_distance(pts[0], p0, p1)
    if shape == "segment":
        return segment_distance(p0, p1, pts[0], pts[1])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return segment_rect_distance(p0, p1, (lo[0], hi[0], lo[1], hi[1]))


ARM_PIECES = 1
"""The upper arm and the forearm are each split into this many equal pieces."""
FOIL_PIECES = 1
"""The foil from the hand to the tip zone is split into this many equal pieces."""
# Each piece has its own inflation in the rasterised occupancy (brain.handspace.occupancy):
# the tip moves much further than the hand between cells. More pieces give a tighter bound.

UPPER_ARM = 0
FOREARM = ARM_PIECES
FOIL_FIRST = 2 * ARM_PIECES
TIP_ZONE = FOIL_FIRST + FOIL_PIECES
N_PIECES = TIP_ZONE + 1
"""Pieces of the limb, in order: the upper arm's, the forearm's, those of the foil's side
(hand to the tip zone), the tip zone. Pieces ``[0, FOIL_FIRST)`` are the arm."""


def piece_ends(points: Array) -> Array:
    """``(..., N_PIECES + 1, 2)`` m: the end points of the pieces in order; piece p runs from
    end p to end p + 1.

    Args:
        points: ``(..., 4, 2)`` shoulder, elbow, hand, tip, m.
    """
    pts = np.asarray(points, dtype=np.float64)
    shoulder, elbow, hand, tip = (pts[..., i, :] for i in range(4))
    zone = tip - TIP_FRACTION * (tip - hand)  # start of the tip zone

    def split(a: Array, b: Array, n: int) -> Array:
        s = np.linspace(0.0, 1.0, n + 1)[:-1, None]
        return a[..., None, :] + s * (b - a)[..., None, :]

    return np.concatenate([split(shoulder, elbow, ARM_PIECES), split(elbow, hand, ARM_PIECES),
                           split(hand, zone, FOIL_PIECES), zone[..., None, :],
                           tip[..., None, :]], axis=-2)


def pieces(points: Array) -> tuple[Array, Array]:
    """The limb cut into its :data:`N_PIECES` pieces.

    Args:
        points: ``(..., 4, 2)`` shoulder, elbow, hand, tip, m.

    Returns:
        ``(start, end)``, each ``(..., N_PIECES, 2)`` m.
    """
    ends = piece_ends(points)
    return ends[..., :-1, :], ends[..., 1:, :]


def classify(points: Array, scene: SceneState, tol: float | Array = 0.0
             ) -> tuple[NDArray[np.uint8], Array]:
    """Contact label of limbs against a scene.

    Args:
        points: ``(..., 4, 2)`` shoulder, elbow, hand, tip, m (``LimbPose.points()``).
        scene: the objects at one instant (:func:`protocol.scenario.scene_at`).
        tol: contact distance, m: objects are inflated by it. A scalar, or an array that
            broadcasts against ``(..., N_PIECES)`` — one tolerance per piece of the limb (see
            :func:`pieces`); a per-limb scalar array of shape ``(...)`` is passed as
            ``tol[..., None]``.

    Returns:
        ``(label (...) uint8, height (...) float)``: the label, and for an attack the touched
        height as a fraction of the body (0 feet, 1 top of the head), NaN otherwise.
    """
    pts = np.asarray(points, dtype=np.float64)
    start, end = pieces(pts)
    tip = pts[..., 3, :]
    tol_p = np.broadcast_to(np.asarray(tol, dtype=np.float64), start.shape[:-1])
    arm = slice(UPPER_ARM, FOIL_FIRST)
    side = slice(FOIL_FIRST, TIP_ZONE)
    foil = slice(FOIL_FIRST, N_PIECES)
    batch = pts.shape[:-2]
    hit = np.zeros(batch, bool)
    defence = np.zeros(batch, bool)
    attack = np.zeros(batch, bool)
    block = np.zeros(batch, bool)
    height = np.full(batch, np.nan)
    if scene.blade is not None:
        shape = "point" if len(scene.blade) == 1 else "segment"
        near = _object_distance(start, end, shape, scene.blade) <= tol_p
        defence |= near[..., foil].any(-1)
        hit |= near[..., arm].any(-1)
    if scene.body is not None:
        body = scene.body
        near = segment_rect_distance(start, end, body) <= tol_p
        attack |= near[..., TIP_ZONE]
        block |= near[..., arm].any(-1) | near[..., side].any(-1)
        y = np.clip(tip[..., 1], body[2], body[3])
        height = np.where(attack, (y - body[2]) / (body[3] - body[2]), np.nan)
    for shape, opts in scene.obstacles:
        block |= (_object_distance(start, end, shape, opts) <= tol_p).any(-1)
    label = np.full(batch, FREE, dtype=np.uint8)
    for flag, value in ((block, BLOCK), (attack, ATTACK), (defence, DEFENCE), (hit, HIT)):
        label[flag] = value  # later assignments win: hit > defence > attack > block
    return label, height


def _as_series(scenes: Sequence[SceneState]) -> SceneSeries:
    """A list of scenes of one scenario as a :class:`protocol.scenario.SceneSeries`."""
    n = len(scenes)
    t = np.array([sc.t for sc in scenes], dtype=np.float64)
    present = np.array([sc.blade is not None for sc in scenes], dtype=bool)
    blade = None
    if present.any():
        m = len(next(sc.blade for sc in scenes if sc.blade is not None))
        blade = np.full((n, m, 2), np.nan)
        for i, sc in enumerate(scenes):
            if sc.blade is not None:
                blade[i] = sc.blade
    body = None
    if any(sc.body is not None for sc in scenes):
        body = np.array([sc.body if sc.body is not None else (np.nan,) * 4 for sc in scenes],
                        dtype=np.float64)
    obstacles = [(shape, np.stack([np.asarray(sc.obstacles[j][1], dtype=np.float64)
                                   for sc in scenes]))
                 for j, (shape, _) in enumerate(scenes[0].obstacles if n else [])]
    return SceneSeries(t=t, body=body, blade=blade, present=present, obstacles=obstacles)


def classify_series(points: Array, scenes: Sequence[SceneState] | SceneSeries,
                    tol: float | Array = 0.0) -> tuple[NDArray[np.uint8], Array]:
    """:func:`classify` of limb ``i`` against ``scenes[i]``, for all i at once (a trajectory's
    samples against the scene at each sample's time): the same geometry, vectorised.

    Args:
        points: ``(n, 4, 2)`` m, one limb per scene.
        scenes: ``n`` scenes of one scenario (the same blade shape and obstacles throughout;
            the blade may be out of P in some), or the same as a
            :class:`protocol.scenario.SceneSeries` (:func:`protocol.scenario.scene_series`,
            much faster to build).
        tol: as :func:`classify`: a scalar or ``(N_PIECES,)``.

    Returns:
        ``(label (n,) uint8, height (n,) float)`` as :func:`classify` gives them one by one.
    """
    series = scenes if isinstance(scenes, SceneSeries) else _as_series(scenes)
    pts = np.asarray(points, dtype=np.float64)
    n = len(series)
    if pts.shape != (n, 4, 2):
        raise ValueError(f"points: expected ({n}, 4, 2) for {n} scenes, got {pts.shape}")
    start, end = pieces(pts)
    tip = pts[:, 3, :]
    tol_p = np.broadcast_to(np.asarray(tol, dtype=np.float64), start.shape[:-1])
    arm = slice(UPPER_ARM, FOIL_FIRST)
    side = slice(FOIL_FIRST, TIP_ZONE)
    foil = slice(FOIL_FIRST, N_PIECES)
    hit = np.zeros(n, bool)
    defence = np.zeros(n, bool)
    attack = np.zeros(n, bool)
    block = np.zeros(n, bool)
    height = np.full(n, np.nan)
    if series.blade is not None and series.present.any():
        idx = np.flatnonzero(series.present)
        blade = series.blade[idx]
        a, b = start[idx], end[idx]
        if blade.shape[1] == 1:
            d = point_segment_distance(blade[:, None, 0], a, b)
        else:
            d = segment_distance(a, b, blade[:, None, 0], blade[:, None, 1])
        near = d <= tol_p[idx]
        defence[idx] = near[:, foil].any(-1)
        hit[idx] = near[:, arm].any(-1)
    if series.body is not None and n:
        idx = np.flatnonzero(~np.isnan(series.body[:, 0]))  # NaN: no body in that scene
        body = series.body[idx]
        near = segment_rect_distance(start[idx], end[idx], body) <= tol_p[idx]
        attack[idx] = near[:, TIP_ZONE]
        block[idx] = near[:, arm].any(-1) | near[:, side].any(-1)
        y = np.clip(tip[idx, 1], body[:, 2], body[:, 3])
        height[idx] = np.where(attack[idx], (y - body[:, 2]) / (body[:, 3] - body[:, 2]),
                               np.nan)
    for shape, opts in series.obstacles:
        if shape == "point":
            d = point_segment_distance(opts[:, None, 0], start, end)
        elif shape == "segment":
            d = segment_distance(start, end, opts[:, None, 0], opts[:, None, 1])
        else:
            lo, hi = opts.min(axis=1), opts.max(axis=1)
            d = segment_rect_distance(start, end, np.stack([lo[:, 0], hi[:, 0], lo[:, 1],
                                                            hi[:, 1]], axis=-1))
        block |= (d <= tol_p).any(-1)
    label = np.full(n, FREE, dtype=np.uint8)
    for flag, value in ((block, BLOCK), (attack, ATTACK), (defence, DEFENCE), (hit, HIT)):
        label[flag] = value  # later assignments win: hit > defence > attack > block
    return label, height


def _dot(p: Array, a: Array) -> Array:
    # written out (no einsum) so that the numba kernel's arithmetic is the same
    return p[..., 0] * a[..., 0] + p[..., 1] * a[..., 1]


def hulls_meet(corners: Array, axes: Array, vertices: Array, obj_axes: Array
               ) -> NDArray[np.bool_]:
    """Separating-axis test between convex sets and one convex object.

    Args:
        corners: ``(..., 8, 2)`` points whose convex hull is the set, m.
        axes: ``(..., K, 2)`` candidate separating directions for the set (its edges' normals).
        vertices: ``(m, 2)`` the object's vertices (a point, a segment, a rectangle), m.
        obj_axes: ``(j, 2)`` the object's edge normals.

    Returns:
        ``(...)`` True where no candidate axis separates them (they meet).
    """
    meet = np.ones(corners.shape[:-2], dtype=bool)
    all_axes = [axes[..., i, :] for i in range(axes.shape[-2])] + list(obj_axes)
    for ax in all_axes:
        ax = np.asarray(ax)
        proj = _dot(corners, ax[..., None, :])
        vproj = _dot(vertices, ax[..., None, :]) if ax.ndim > 1 else _dot(vertices, ax)
        lo, hi = proj.min(-1), proj.max(-1)
        vlo, vhi = vproj.min(-1), vproj.max(-1)
        meet &= ~((hi < vlo) | (vhi < lo))
    return meet


def _object_shape(shape: str, pts: Array) -> tuple[Array, Array]:
    """Vertices ``(m, 2)`` and edge normals ``(j, 2)`` of a point, segment or rectangle."""
    pts = np.asarray(pts, dtype=np.float64)
    if shape == "point":
        return pts[:1], np.zeros((0, 2))
    if shape == "segment":
        d = pts[1] - pts[0]
        return pts[:2], np.array([[-d[1], d[0]]])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return (np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]]]),
            np.array([[1.0, 0.0], [0.0, 1.0]]))


def classify_hulls(corners: Array, axes: Array, tip: Array, scene: SceneState
                   ) -> tuple[NDArray[np.uint8], Array]:
    """:func:`classify` with each piece of the limb replaced by a convex set: the region the
    piece sweeps over a set of configurations (the rasterised occupancy's inflation).

    Args:
        corners: ``(..., N_PIECES, 8, 2)`` m, points whose hull is each piece's set.
        axes: ``(..., N_PIECES, K, 2)`` the normals of the hulls' edges (SAT candidates).
        tip: ``(..., 2)`` m, the tip (the attack's height).
        scene: the objects at one instant.

    Returns:
        as :func:`classify`: same contact classes, same priority.
    """
    corners, axes, tip = (np.asarray(a, dtype=np.float64) for a in (corners, axes, tip))
    arm = slice(UPPER_ARM, FOIL_FIRST)
    side = slice(FOIL_FIRST, TIP_ZONE)
    foil = slice(FOIL_FIRST, N_PIECES)
    batch = corners.shape[:-3]
    hit = np.zeros(batch, bool)
    defence = np.zeros(batch, bool)
    attack = np.zeros(batch, bool)
    block = np.zeros(batch, bool)
    height = np.full(batch, np.nan)
    if scene.blade is not None:
        shape = "point" if len(scene.blade) == 1 else "segment"
        near = hulls_meet(corners, axes, *_object_shape(shape, scene.blade))
        defence |= near[..., foil].any(-1)
        hit |= near[..., arm].any(-1)
    if scene.body is not None:
        b = scene.body
        rect = np.array([[b[0], b[2]], [b[1], b[3]]])
        near = hulls_meet(corners, axes, *_object_shape("rect", rect))
        attack |= near[..., TIP_ZONE]
        block |= near[..., arm].any(-1) | near[..., side].any(-1)
        y = np.clip(tip[..., 1], b[2], b[3])
        height = np.where(attack, (y - b[2]) / (b[3] - b[2]), np.nan)
    for shape, opts in scene.obstacles:
        block |= hulls_meet(corners, axes, *_object_shape(shape, opts)).any(-1)
    label = np.full(batch, FREE, dtype=np.uint8)
    for flag, value in ((block, BLOCK), (attack, ATTACK), (defence, DEFENCE), (hit, HIT)):
        label[flag] = value  # later assignments win: hit > defence > attack > block
    return label, height


def physical_tolerance() -> Array:
    """``(N_PIECES,)`` m: each piece's radius plus the blade's — the distance between centre
    lines at which the Avatar's segments meet its blade (``protocol.bodies``). With it,
    :func:`classify` on the kinematic lines predicts a parry or a hit no later than the
    simulator reports it (the segments are cylinders: along their sides this is exact)."""
    from protocol.bodies import BLADE_RADIUS_M, SEGMENT_RADIUS_M

    r = np.empty(N_PIECES)
    r[UPPER_ARM:FOREARM] = SEGMENT_RADIUS_M["upper_arm"]
    r[FOREARM:FOIL_FIRST] = SEGMENT_RADIUS_M["forearm"]
    r[FOIL_FIRST:] = SEGMENT_RADIUS_M["foil"]
    return r + BLADE_RADIUS_M
