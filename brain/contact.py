"""Contacts between the limb and the scene in the workspace, classified as in SPEC section 4.

This is the exact, plain-NumPy geometry: distances between segments and rectangles in the
plane. It is the reference that the rasterised occupancy is tested against, and what verifies
trajectories in continuous time.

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

import numpy as np
from numpy.typing import NDArray

from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT
from protocol.scenario import SceneState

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


def segment_rect_distance(p0: Array, p1: Array, rect: tuple[float, float, float, float]
                          ) -> Array:
    """Distance from segments ``[p0, p1]`` to an axis-aligned rectangle
    ``(x_lo, x_hi, y_lo, y_hi)`` (0 when the segment enters it)."""
    x0, x1, y0, y1 = rect
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    edges = [segment_distance(p0, p1, corners[i], corners[(i + 1) % 4]) for i in range(4)]
    d = np.minimum.reduce(edges)
    inside = (p0[..., 0] >= x0) & (p0[..., 0] <= x1) & (p0[..., 1] >= y0) & (p0[..., 1] <= y1)
    return np.where(inside, 0.0, d)


def _object_distance(p0: Array, p1: Array, shape: str, pts: Array) -> Array:
    if shape == "point":
        return point_segment_distance(pts[0], p0, p1)
    if shape == "segment":
        return segment_distance(p0, p1, pts[0], pts[1])
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    return segment_rect_distance(p0, p1, (lo[0], hi[0], lo[1], hi[1]))


def classify(points: Array, scene: SceneState, tol: float = 0.0
             ) -> tuple[NDArray[np.uint8], Array]:
    """Contact label of limbs against a scene.

    Args:
        points: ``(..., 4, 2)`` shoulder, elbow, hand, tip, m (``LimbPose.points()``).
        scene: the objects at one instant (:func:`protocol.scenario.scene_at`).
        tol: contact distance, m: objects are inflated by it.

    Returns:
        ``(label (...) uint8, height (...) float)``: the label, and for an attack the touched
        height as a fraction of the body (0 feet, 1 top of the head), NaN otherwise.
    """
    pts = np.asarray(points, dtype=np.float64)
    shoulder, elbow, hand, tip = (pts[..., i, :] for i in range(4))
    zone = tip - TIP_FRACTION * (tip - hand)  # start of the tip zone
    batch = pts.shape[:-2]
    hit = np.zeros(batch, bool)
    defence = np.zeros(batch, bool)
    attack = np.zeros(batch, bool)
    block = np.zeros(batch, bool)
    height = np.full(batch, np.nan)
    if scene.blade is not None:
        shape = "point" if len(scene.blade) == 1 else "segment"
        defence |= _object_distance(hand, tip, shape, scene.blade) <= tol
        hit |= _object_distance(shoulder, elbow, shape, scene.blade) <= tol
        hit |= _object_distance(elbow, hand, shape, scene.blade) <= tol
    if scene.body is not None:
        body = scene.body
        attack |= segment_rect_distance(zone, tip, body) <= tol
        block |= segment_rect_distance(hand, zone, body) <= tol
        block |= segment_rect_distance(shoulder, elbow, body) <= tol
        block |= segment_rect_distance(elbow, hand, body) <= tol
        y = np.clip(tip[..., 1], body[2], body[3])
        height = np.where(attack, (y - body[2]) / (body[3] - body[2]), np.nan)
    for shape, opts in scene.obstacles:
        for a, b in ((shoulder, elbow), (elbow, hand), (hand, tip)):
            block |= _object_distance(a, b, shape, opts) <= tol
    label = np.full(batch, FREE, dtype=np.uint8)
    for flag, value in ((block, BLOCK), (attack, ATTACK), (defence, DEFENCE), (hit, HIT)):
        label[flag] = value  # later assignments win: hit > defence > attack > block
    return label, height
