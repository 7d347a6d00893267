""":func:`brain.contact.classify_series` compiled: the contact labels of a trajectory's samples,
each against the scene at its own instant, with the same geometry and the same arithmetic.

Every leg the planners keep is verified in continuous time (:func:`brain.trajectory.verify`):
a sample every millisecond against the scene, three or four times per leg. In NumPy each
call builds a dozen temporary arrays per distance; measured on a live riposte near the edge
of reach, the verification was 80 % of the riposte stage (2.1 of 2.6 s, 1,095 calls of
``classify_series``). The kernel computes the same distances one sample at a time; the tests
compare it with the NumPy function, which stays the reference, on random limbs and scenes
(labels equal, heights equal).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from brain._numba import kernel
from brain.contact import FOIL_FIRST, N_PIECES, TIP_ZONE, pieces
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT
from protocol.scenario import SceneSeries

_POINT, _SEGMENT, _RECT = 0, 1, 2


@kernel
def point_segment_pair(px: float, py: float, ax: float, ay: float, bx: float, by: float
                       ) -> float:  # pragma: no cover - compiled
    # brain.contact.point_segment_distance, one pair (the same arithmetic)
    abx, aby = bx - ax, by - ay
    denom = abx * abx + aby * aby
    u = ((px - ax) * abx + (py - ay) * aby) / denom if denom > 0 else 0.0
    u = min(max(u, 0.0), 1.0)
    dx, dy = px - (ax + u * abx), py - (ay + u * aby)
    return np.sqrt(dx * dx + dy * dy)


@kernel
def segment_segment_pair(p0x: float, p0y: float, p1x: float, p1y: float, q0x: float,
                         q0y: float, q1x: float, q1y: float
                         ) -> float:  # pragma: no cover - compiled
    # brain.contact.segment_distance, one pair
    d1 = (q1x - q0x) * (p0y - q0y) - (q1y - q0y) * (p0x - q0x)
    d2 = (q1x - q0x) * (p1y - q0y) - (q1y - q0y) * (p1x - q0x)
    d3 = (p1x - p0x) * (q0y - p0y) - (p1y - p0y) * (q0x - p0x)
    d4 = (p1x - p0x) * (q1y - p0y) - (p1y - p0y) * (q1x - p0x)
    if d1 * d2 <= 0 and d3 * d4 <= 0 and not (d1 == 0 and d2 == 0):
        return 0.0
    return min(point_segment_pair(p0x, p0y, q0x, q0y, q1x, q1y),
               point_segment_pair(p1x, p1y, q0x, q0y, q1x, q1y),
               point_segment_pair(q0x, q0y, p0x, p0y, p1x, p1y),
               point_segment_pair(q1x, q1y, p0x, p0y, p1x, p1y))


@kernel
def blade_piece_distance(blade: NDArray[np.float64], s: int, start: NDArray[np.float64],
                         end: NDArray[np.float64], c: int, q: int
                         ) -> float:  # pragma: no cover - compiled
    """The distance from the blade at instant ``s`` (``(n, m, 2)``: a point, m = 1, or a
    segment) to piece ``q`` of limb ``c`` (``start``/``end``: ``(limbs, pieces, 2)``)."""
    if blade.shape[1] == 1:
        return point_segment_pair(blade[s, 0, 0], blade[s, 0, 1], start[c, q, 0],
                                  start[c, q, 1], end[c, q, 0], end[c, q, 1])
    return segment_segment_pair(start[c, q, 0], start[c, q, 1], end[c, q, 0], end[c, q, 1],
                                blade[s, 0, 0], blade[s, 0, 1], blade[s, 1, 0], blade[s, 1, 1])


@kernel
def _to_rect(px: float, py: float, x0: float, x1: float, y0: float, y1: float
             ) -> float:  # pragma: no cover - compiled
    dx = max(max(x0 - px, px - x1), 0.0)
    dy = max(max(y0 - py, py - y1), 0.0)
    return np.hypot(dx, dy)


@kernel
def _segment_rect(p0x: float, p0y: float, p1x: float, p1y: float, x0: float, x1: float,
                  y0: float, y1: float) -> float:  # pragma: no cover - compiled
    # brain.contact.segment_rect_distance, one pair: Liang–Barsky first (0 inside)
    ex, ey = p1x - p0x, p1y - p0y
    lo, hi = 0.0, 1.0
    outside = False
    for k in range(4):
        if k == 0:
            pk, qk = -ex, p0x - x0
        elif k == 1:
            pk, qk = ex, x1 - p0x
        elif k == 2:
            pk, qk = -ey, p0y - y0
        else:
            pk, qk = ey, y1 - p0y
        if pk < 0:
            lo = max(lo, qk / pk)
        elif pk > 0:
            hi = min(hi, qk / pk)
        elif qk < 0:
            outside = True
    if not outside and lo <= hi:
        return 0.0
    d = min(_to_rect(p0x, p0y, x0, x1, y0, y1), _to_rect(p1x, p1y, x0, x1, y0, y1))
    d = min(d, point_segment_pair(x0, y0, p0x, p0y, p1x, p1y))
    d = min(d, point_segment_pair(x1, y0, p0x, p0y, p1x, p1y))
    d = min(d, point_segment_pair(x1, y1, p0x, p0y, p1x, p1y))
    return min(d, point_segment_pair(x0, y1, p0x, p0y, p1x, p1y))


@kernel
def _classify_kernel(start: NDArray[np.float64], end: NDArray[np.float64],
                     tip_y: NDArray[np.float64], tol: NDArray[np.float64],
                     blade: NDArray[np.float64], present: NDArray[np.bool_],
                     body: NDArray[np.float64], kinds: NDArray[np.int64],
                     obstacles: NDArray[np.float64], foil_first: int, tip_zone: int,
                     labels: NDArray[np.uint8], height: NDArray[np.float64]
                     ) -> None:  # pragma: no cover - compiled
    n, n_pieces = start.shape[0], start.shape[1]
    for i in range(n):
        hit = defence = attack = block = False
        if blade.shape[0] > 0 and present[i]:
            for q in range(n_pieces):
                if blade_piece_distance(blade, i, start, end, i, q) <= tol[q]:
                    if q >= foil_first:
                        defence = True
                    else:
                        hit = True
        if body.shape[0] > 0 and not np.isnan(body[i, 0]):
            x0, x1, y0, y1 = body[i, 0], body[i, 1], body[i, 2], body[i, 3]
            for q in range(n_pieces):
                d = _segment_rect(start[i, q, 0], start[i, q, 1], end[i, q, 0], end[i, q, 1],
                                  x0, x1, y0, y1)
                if d <= tol[q]:
                    if q == tip_zone:
                        attack = True
                    else:
                        block = True
            if attack:
                y = min(max(tip_y[i], y0), y1)
                height[i] = (y - y0) / (y1 - y0)
        for j in range(kinds.shape[0]):
            o = obstacles[j, i]
            for q in range(n_pieces):
                if kinds[j] == 0:
                    d = point_segment_pair(o[0], o[1], start[i, q, 0], start[i, q, 1],
                                           end[i, q, 0], end[i, q, 1])
                elif kinds[j] == 1:
                    d = segment_segment_pair(start[i, q, 0], start[i, q, 1], end[i, q, 0],
                                             end[i, q, 1], o[0], o[1], o[2], o[3])
                else:
                    d = _segment_rect(start[i, q, 0], start[i, q, 1], end[i, q, 0],
                                      end[i, q, 1], o[0], o[1], o[2], o[3])
                if d <= tol[q]:
                    block = True
        # hit > defence > attack > block (brain.contact.LABEL_PRIORITY)
        if hit:
            labels[i] = 4
        elif defence:
            labels[i] = 3
        elif attack:
            labels[i] = 2
        elif block:
            labels[i] = 1


_LABELS = (FREE, BLOCK, ATTACK, DEFENCE, HIT)


def _obstacle_rows(series: SceneSeries) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The obstacles as (kinds, (n_obstacles, n, 4) parameters): a point (x, y), a segment
    (x0, y0, x1, y1), a rectangle (x_lo, x_hi, y_lo, y_hi) from its points' extent."""
    n = len(series)
    kinds = np.empty(len(series.obstacles), dtype=np.int64)
    rows = np.zeros((len(series.obstacles), n, 4))
    for j, (shape, opts) in enumerate(series.obstacles):
        if shape == "point":
            kinds[j] = _POINT
            rows[j, :, :2] = opts[:, 0]
        elif shape == "segment":
            kinds[j] = _SEGMENT
            rows[j, :, :2], rows[j, :, 2:] = opts[:, 0], opts[:, 1]
        else:
            kinds[j] = _RECT
            lo, hi = opts.min(axis=1), opts.max(axis=1)
            rows[j] = np.stack([lo[:, 0], hi[:, 0], lo[:, 1], hi[:, 1]], axis=-1)
    return kinds, rows


def classify_series_compiled(points: NDArray[np.float64], series: SceneSeries,
                             tol: float | NDArray[np.float64] = 0.0
                             ) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """:func:`brain.contact.classify_series` of limb ``i`` against ``series``'s instant ``i``
    (a :class:`protocol.scenario.SceneSeries`), compiled: the same labels and heights.

    Args:
        points: ``(n, 4, 2)`` m, one limb per instant.
        series: ``n`` instants of one scenario (:func:`protocol.scenario.scene_series`).
        tol: as :func:`brain.contact.classify`: a scalar or ``(N_PIECES,)``.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(series)
    if pts.shape != (n, 4, 2):
        raise ValueError(f"points: expected ({n}, 4, 2) for {n} scenes, got {pts.shape}")
    start, end = pieces(pts)
    tol_p = np.ascontiguousarray(np.broadcast_to(np.asarray(tol, dtype=np.float64),
                                                 (N_PIECES,)))
    blade = (np.zeros((0, 1, 2)) if series.blade is None
             else np.ascontiguousarray(series.blade, dtype=np.float64))
    body = (np.zeros((0, 4)) if series.body is None
            else np.ascontiguousarray(series.body, dtype=np.float64))
    kinds, obstacles = _obstacle_rows(series)
    codes = np.zeros(n, dtype=np.uint8)
    height = np.full(n, np.nan)
    _classify_kernel(np.ascontiguousarray(start), np.ascontiguousarray(end),
                     np.ascontiguousarray(pts[:, 3, 1]), tol_p, blade,
                     np.ascontiguousarray(series.present, dtype=np.bool_), body, kinds,
                     obstacles, FOIL_FIRST, TIP_ZONE, codes, height)
    return np.asarray(_LABELS, dtype=np.uint8)[codes], height
