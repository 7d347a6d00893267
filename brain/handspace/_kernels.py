"""Numba kernels of the rasterised occupancy: one cell against one scene instant.

Three tiers: :func:`classify_cell` (kernel), :func:`label_grid` (parallel driver over
cells, all time samples) and :func:`label_grid_coherent` (the same labels, skipping the tests
that an object's speed rules out), :func:`count_runs` / :func:`fill_runs` (parallel drivers that
merge samples into intervals), :func:`sweep_bounds` (the cell geometry's bounds). The typed,
validated wrapper is :mod:`brain.handspace.occupancy`.

Each piece of the limb at a cell is a convex hull of 8 corners (see
:class:`brain.handspace.occupancy.CellGeometry`; grown for the time window by the caller), and
an object touches the piece when no separating axis parts them. The arithmetic repeats
:func:`brain.contact.classify_hulls` (the NumPy reference) operation for operation, so the two
agree cell for cell; keep them in step.

Scene arrays (one row per time sample):
* ``blade (n, 2, 2)`` m, ``n_blade (n,)`` 0 (absent), 1 (point) or 2 (segment);
* ``body (n, 4)`` = (x_lo, x_hi, y_lo, y_hi) m, ``has_body (n,)``;
* obstacles: ``obs_kind (m,)`` 0 point, 1 segment, 2 rect; ``obs (n, m, 2, 2)`` m, their
  points at each sample (static on the piste, they move relative to a shoulder that the
  wheeled base carries).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from brain._numba import KERNEL, driver, kernel, prange
from brain.contact import (
    ARM_PIECES,
    FOIL_FIRST,
    FOIL_PIECES,
    N_PIECES,
    TIP_FRACTION,
    TIP_ZONE,
)

_FREE, _ATTACK, _DEFENCE, _HIT, _BLOCK = 0, 1, 2, 3, 4


@kernel
def _vertex(kind: int, i: int, x0: float, y0: float, x1: float, y1: float
            ) -> tuple[float, float]:
    """Vertex i of an object: kind 0 a point (x0, y0), 1 the segment (x0, y0)–(x1, y1), 2 the
    rectangle [x0, x1] × [y0, y1] (corners in the order of brain.contact._object_shape)."""
    if kind == 0:
        return x0, y0
    if kind == 1:
        return (x0, y0) if i == 0 else (x1, y1)
    if i == 0:
        return x0, y0
    if i == 1:
        return x1, y0
    if i == 2:
        return x1, y1
    return x0, y1


@kernel
def _piece_hits(kind: int, x0: float, y0: float, x1: float, y1: float,
                hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray, p: int) -> bool:
    """Does an object (see :func:`_vertex`) meet the hull of piece p (``hull (P, 8, 2)``,
    separating-axis candidates ``axes (P, K, 2)``, world bounding box ``aabb (P, 4)``)? As
    :func:`brain.contact.hulls_meet`, with the same arithmetic."""
    if kind == 2:
        ox0, ox1, oy0, oy1 = x0, x1, y0, y1
    else:
        ox0, ox1 = min(x0, x1), max(x0, x1)
        oy0, oy1 = min(y0, y1), max(y0, y1)
    # a world bounding box that misses the object's skips the exact test (same result)
    if aabb[p, 0] > ox1 or aabb[p, 1] < ox0 or aabb[p, 2] > oy1 or aabb[p, 3] < oy0:
        return False
    if kind == 2:
        # a corner of the hull inside the rectangle: they meet (the test below agrees)
        for i in range(8):
            cx, cy = hull[p, i, 0], hull[p, i, 1]
            if x0 <= cx <= x1 and y0 <= cy <= y1:
                return True
    nv = 1 if kind == 0 else (2 if kind == 1 else 4)
    n_axes = axes.shape[1]
    extra_axes = 0 if kind == 0 else (1 if kind == 1 else 2)
    for b in range(n_axes + extra_axes):
        # the object's own axes first: a long thin blade is most often separated along its
        # normal (the order does not change the result)
        a = (b + n_axes) % (n_axes + extra_axes)
        if a < n_axes:
            ax, ay = axes[p, a, 0], axes[p, a, 1]
        elif kind == 1:
            ax, ay = -(y1 - y0), x1 - x0
        elif a == n_axes:
            ax, ay = 1.0, 0.0
        else:
            ax, ay = 0.0, 1.0
        lo = hi = hull[p, 0, 0] * ax + hull[p, 0, 1] * ay
        for i in range(1, 8):
            d = hull[p, i, 0] * ax + hull[p, i, 1] * ay
            lo = min(lo, d)
            hi = max(hi, d)
        vx, vy = _vertex(kind, 0, x0, y0, x1, y1)
        vlo = vhi = vx * ax + vy * ay
        for i in range(1, nv):
            vx, vy = _vertex(kind, i, x0, y0, x1, y1)
            d = vx * ax + vy * ay
            vlo = min(vlo, d)
            vhi = max(vhi, d)
        if hi < vlo or vhi < lo:
            return False
    return True


@kernel
def _piece_gap(kind: int, x0: float, y0: float, x1: float, y1: float,
               hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray, p: int) -> float:
    """0 when the object meets the hull of piece p (exactly as :func:`_piece_hits`), else a
    positive lower bound of the distance between them, m (the widest gap found on a
    separating axis)."""
    if kind == 2:
        ox0, ox1, oy0, oy1 = x0, x1, y0, y1
    else:
        ox0, ox1 = min(x0, x1), max(x0, x1)
        oy0, oy1 = min(y0, y1), max(y0, y1)
    gx = max(aabb[p, 0] - ox1, ox0 - aabb[p, 1])
    gy = max(aabb[p, 2] - oy1, oy0 - aabb[p, 3])
    if gx > 0 or gy > 0:
        # the bounding box is grown by at most a hair beyond the hull: still a lower bound
        return max(gx, gy)
    if _piece_hits(kind, x0, y0, x1, y1, hull, axes, aabb, p):
        return 0.0
    # separated: the widest gap over the candidate axes, each normalised
    nv = 1 if kind == 0 else (2 if kind == 1 else 4)
    n_axes = axes.shape[1]
    extra_axes = 0 if kind == 0 else (1 if kind == 1 else 2)
    best = 0.0
    for a in range(n_axes + extra_axes):
        if a < n_axes:
            ax, ay = axes[p, a, 0], axes[p, a, 1]
        elif kind == 1:
            ax, ay = -(y1 - y0), x1 - x0
        elif a == n_axes:
            ax, ay = 1.0, 0.0
        else:
            ax, ay = 0.0, 1.0
        norm = np.sqrt(ax * ax + ay * ay)
        if norm == 0:
            continue
        lo = hi = hull[p, 0, 0] * ax + hull[p, 0, 1] * ay
        for i in range(1, 8):
            d = hull[p, i, 0] * ax + hull[p, i, 1] * ay
            lo = min(lo, d)
            hi = max(hi, d)
        vx, vy = _vertex(kind, 0, x0, y0, x1, y1)
        vlo = vhi = vx * ax + vy * ay
        for i in range(1, nv):
            vx, vy = _vertex(kind, i, x0, y0, x1, y1)
            d = vx * ax + vy * ay
            vlo = min(vlo, d)
            vhi = max(vhi, d)
        best = max(best, max(vlo - hi, lo - vhi) / norm)
    return best


@kernel
def _obstacle(kind: int, pts: np.ndarray) -> tuple[float, float, float, float]:
    """An obstacle's row ``pts (2, 2)`` as the (x0, y0, x1, y1) of :func:`_vertex`: a
    rectangle's corners sorted, a point's second corner its first."""
    if kind == 2:
        return (min(pts[0, 0], pts[1, 0]), min(pts[0, 1], pts[1, 1]),
                max(pts[0, 0], pts[1, 0]), max(pts[0, 1], pts[1, 1]))
    last = 0 if kind == 0 else 1
    return pts[0, 0], pts[0, 1], pts[last, 0], pts[last, 1]


@kernel
def classify_cell(hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray, tip_y: float,
                  blade: np.ndarray, n_blade: int, body: np.ndarray, has_body: bool,
                  obs_kind: np.ndarray, obs: np.ndarray) -> tuple[int, float]:
    """Label (and the attack's height fraction, NaN otherwise) of one cell, given the hulls of
    its pieces (one cell's rows of :class:`~brain.handspace.occupancy.CellGeometry`, already
    grown for the time window) and ``tip_y`` the tip's height, m; the scene's rows of one
    sample (``obs (m, 2, 2)``: the obstacles at that sample). Semantics and priority of
    :func:`brain.contact.classify_hulls`."""
    hit = defence = attack = block = False
    if n_blade > 0:
        kind = 0 if n_blade == 1 else 1
        last = n_blade - 1
        bx0, by0, bx1, by1 = blade[0, 0], blade[0, 1], blade[last, 0], blade[last, 1]
        for p in range(N_PIECES):
            if p < FOIL_FIRST and hit:
                continue
            if p >= FOIL_FIRST and defence:
                break
            if _piece_hits(kind, bx0, by0, bx1, by1, hull, axes, aabb, p):
                if p < FOIL_FIRST:
                    hit = True
                else:
                    defence = True
    if hit:
        return _HIT, np.nan
    if has_body:
        for p in range(N_PIECES):
            if p != TIP_ZONE and block:
                continue
            if _piece_hits(2, body[0], body[2], body[1], body[3], hull, axes, aabb, p):
                if p == TIP_ZONE:
                    attack = True
                else:
                    block = True
    if defence:
        return _DEFENCE, np.nan
    if attack:
        y = min(max(tip_y, body[2]), body[3])
        return _ATTACK, (y - body[2]) / (body[3] - body[2])
    if block:
        return _BLOCK, np.nan
    for o in range(obs_kind.shape[0]):
        k = obs_kind[o]
        x0, y0, x1, y1 = _obstacle(k, obs[o])
        for p in range(N_PIECES):
            if _piece_hits(k, x0, y0, x1, y1, hull, axes, aabb, p):
                return _BLOCK, np.nan
    return _FREE, np.nan


def _full_spans(n_cells: int, n_samples: int) -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(n_cells, np.int64), np.full(n_cells, n_samples, np.int64)


def label_grid(hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray, tip_y: np.ndarray,
               blade: np.ndarray, n_blade: np.ndarray, body: np.ndarray, has_body: np.ndarray,
               obs_kind: np.ndarray, obs: np.ndarray) -> np.ndarray:
    """Labels ``(n_cells, n_samples)`` uint8 of every cell (arrays of :func:`classify_cell`
    with a leading cell axis) against every sample of the scene, over ``prange`` of cells."""
    lo, hi = _full_spans(hull.shape[0], n_blade.shape[0])
    return label_span(hull, axes, aabb, tip_y, blade, n_blade, body, has_body, obs_kind, obs,
                      lo, hi)


@driver
def label_span(hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray, tip_y: np.ndarray,
               blade: np.ndarray, n_blade: np.ndarray, body: np.ndarray, has_body: np.ndarray,
               obs_kind: np.ndarray, obs: np.ndarray, lo: np.ndarray, hi: np.ndarray
               ) -> np.ndarray:
    """:func:`label_grid` over the samples ``lo[c] .. hi[c] − 1`` of each cell c only (0,
    free, elsewhere): the subdivision tests children only where their parent is undecided."""
    n_cells, n_samples = hull.shape[0], n_blade.shape[0]
    out = np.zeros((n_cells, n_samples), dtype=np.uint8)
    for c in prange(n_cells):
        for s in range(lo[c], hi[c]):
            lab, _ = classify_cell(hull[c], axes[c], aabb[c], tip_y[c], blade[s], n_blade[s],
                                   body[s], has_body[s], obs_kind, obs[s])
            out[c, s] = lab
    return out


@kernel
def _skip(s: int, gap: float, step: float, n_samples: int) -> int:
    """The last sample through which an object ``gap`` m away at sample s, moving at most
    ``step`` m per sample, cannot touch: s + ⌊gap / step⌋, with a margin for round-off."""
    g = gap * (1 - 1e-9) - 1e-12
    if g <= 0:
        return s
    if step <= 0:
        return n_samples
    k = g / step
    return s + int(min(k, float(n_samples)))


def label_grid_coherent(hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray,
                        blade: np.ndarray, n_blade: np.ndarray, body: np.ndarray,
                        has_body: np.ndarray, obs_kind: np.ndarray, obs: np.ndarray,
                        blade_step: float, body_step: float, obs_step: float) -> np.ndarray:
    """:func:`label_grid` with time coherence: an object found a gap G away from every piece
    of a cell, and moving at most ``blade_step``/``body_step``/``obs_step`` (the obstacles) m
    between samples, is not tested against that cell again for ⌊G / step⌋ samples (while it
    stays in the plane); obstacles that do not move (``obs_step`` 0) are tested once per cell,
    and so are a blade and a body that do not move (their contacts hold while they stay).
    The result is the same; the steps must bound the motion between consecutive samples."""
    lo, hi = _full_spans(hull.shape[0], n_blade.shape[0])
    return label_span_coherent(hull, axes, aabb, blade, n_blade, body, has_body, obs_kind, obs,
                               blade_step, body_step, obs_step, lo, hi)


@driver
def label_span_coherent(hull: np.ndarray, axes: np.ndarray, aabb: np.ndarray,
                        blade: np.ndarray, n_blade: np.ndarray, body: np.ndarray,
                        has_body: np.ndarray, obs_kind: np.ndarray, obs: np.ndarray,
                        blade_step: float, body_step: float, obs_step: float,
                        lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """:func:`label_grid_coherent` over the samples ``lo[c] .. hi[c] − 1`` of each cell c
    only (0, free, elsewhere)."""
    n_cells, n_samples = hull.shape[0], n_blade.shape[0]
    n_obs = obs_kind.shape[0]
    out = np.zeros((n_cells, n_samples), dtype=np.uint8)
    for c in prange(n_cells):
        blade_free_to = -1
        body_free_to = -1
        obs_free_to = -1 if n_obs > 0 else n_samples
        obs_block_to = -1  # static obstacles touching the cell: through the last sample
        # a motionless blade or body found touching: its contacts, while it stays in the plane
        blade_held = body_held = False
        held_hit = held_defence = held_attack = held_block = False
        for s in range(lo[c], hi[c]):
            hit = defence = attack = block = False
            if n_blade[s] == 0:
                blade_free_to = -1  # out of the plane: no promise carries over
                blade_held = False
            elif blade_held:
                hit, defence = held_hit, held_defence
            elif s > blade_free_to:
                kind = 0 if n_blade[s] == 1 else 1
                last = n_blade[s] - 1
                bx0, by0 = blade[s, 0, 0], blade[s, 0, 1]
                bx1, by1 = blade[s, last, 0], blade[s, last, 1]
                gap = np.inf
                for p in range(N_PIECES):
                    g = _piece_gap(kind, bx0, by0, bx1, by1, hull[c], axes[c], aabb[c], p)
                    if g == 0.0:
                        if p < FOIL_FIRST:
                            hit = True
                        else:
                            defence = True
                    gap = min(gap, g)
                if not (hit or defence):
                    blade_free_to = _skip(s, gap, blade_step, n_samples)
                elif blade_step <= 0:
                    blade_held, held_hit, held_defence = True, hit, defence
            if hit:
                out[c, s] = _HIT
                continue
            if not has_body[s]:
                body_free_to = -1
                body_held = False
            elif body_held:
                attack, block = held_attack, held_block
            elif s > body_free_to:
                gap = np.inf
                for p in range(N_PIECES):
                    g = _piece_gap(2, body[s, 0], body[s, 2], body[s, 1], body[s, 3], hull[c],
                                   axes[c], aabb[c], p)
                    if g == 0.0:
                        if p == TIP_ZONE:
                            attack = True
                        else:
                            block = True
                    gap = min(gap, g)
                if not (attack or block):
                    body_free_to = _skip(s, gap, body_step, n_samples)
                elif body_step <= 0:
                    body_held, held_attack, held_block = True, attack, block
            if defence:
                out[c, s] = _DEFENCE
            elif attack:
                out[c, s] = _ATTACK
            elif block:
                out[c, s] = _BLOCK
            elif s <= obs_block_to:
                out[c, s] = _BLOCK
            elif s > obs_free_to:
                # obstacles matter only when nothing else touches: tested lazily, and a
                # promise made at an earlier sample still holds (it is about time)
                gap = np.inf
                touch = False
                for o in range(n_obs):
                    x0, y0, x1, y1 = _obstacle(obs_kind[o], obs[s, o])
                    for p in range(N_PIECES):
                        g = _piece_gap(obs_kind[o], x0, y0, x1, y1, hull[c], axes[c], aabb[c],
                                       p)
                        if g == 0.0:
                            touch = True
                            break
                        gap = min(gap, g)
                    if touch:
                        break
                if touch:
                    out[c, s] = _BLOCK
                    if obs_step <= 0:
                        obs_block_to = n_samples
                else:
                    obs_free_to = _skip(s, gap, obs_step, n_samples)
    return out


@driver
def count_runs(labels: np.ndarray) -> np.ndarray:
    """Number of maximal runs of equal, non-free labels per cell: ``(n_cells,)`` int64."""
    n_cells, n_samples = labels.shape
    out = np.zeros(n_cells, dtype=np.int64)
    for c in prange(n_cells):
        prev = 0
        k = 0
        for s in range(n_samples):
            lab = labels[c, s]
            if lab != 0 and lab != prev:
                k += 1
            prev = lab
        out[c] = k
    return out


@driver
def fill_runs(labels: np.ndarray, first: np.ndarray, times: np.ndarray, half: float,
              t_lo: float, t_hi: float, tip_y: np.ndarray, body: np.ndarray,
              t_start: np.ndarray, t_end: np.ndarray, label: np.ndarray, height: np.ndarray
              ) -> None:
    """Write the runs of :func:`count_runs` as closed intervals
    ``[t_a − half, t_b + half] ∩ [t_lo, t_hi]`` (samples a..b of the run); an
    attack interval's height is the one at its first sample (the tip's height at the cell's
    centre clipped to the body, as :func:`classify_cell`). ``first (n_cells,)``: the index
    of each cell's first interval."""
    n_cells, n_samples = labels.shape
    for c in prange(n_cells):
        m = first[c]
        s = 0
        while s < n_samples:
            lab = labels[c, s]
            if lab == 0:
                s += 1
                continue
            a = s
            while s + 1 < n_samples and labels[c, s + 1] == lab:
                s += 1
            t_start[m] = max(times[a] - half, t_lo)
            t_end[m] = min(times[s] + half, t_hi)
            label[m] = lab
            height[m] = np.nan
            if lab == _ATTACK:
                y = min(max(tip_y[c], body[a, 2]), body[a, 3])
                height[m] = (y - body[a, 2]) / (body[a, 3] - body[a, 2])
            m += 1
            s += 1


SWEEP_BLOCK = 256
"""Configurations per scratch array in :func:`sweep_bounds` (per thread of the prange)."""


@driver
def sweep_bounds(q: np.ndarray, sub: np.ndarray, upper: float, fore: float, foil: float,
                 ends0: np.ndarray, along: np.ndarray, normal: np.ndarray, bounds: np.ndarray
                 ) -> None:
    """Fold the configurations ``q (m, 3)`` (φ, θ, α) of cells ``sub (m,)`` into the sweep
    bounds ``bounds (n, N_PIECES, 2 ends, 4)`` = (forward, back, left, right) m of each piece's
    ends, measured from ``ends0 (n, N_PIECES + 1, 2)`` in the frames ``along, normal
    (n, N_PIECES, 2)``. Forward kinematics and piece ends as protocol.kinematics.forward and
    brain.contact.piece_ends."""
    n_ends = N_PIECES + 1
    # one scratch per block of configurations, not per configuration: an allocation in the
    # loop cost ~10x the arithmetic (measured 0.41 s against 0.045 s for 128k configurations,
    # serial); the numbers are the same
    n = sub.shape[0]
    n_blocks = (n + SWEEP_BLOCK - 1) // SWEEP_BLOCK
    for blk in prange(n_blocks):
        ends = np.empty((n_ends, 2))
        for i in range(blk * SWEEP_BLOCK, min(n, (blk + 1) * SWEEP_BLOCK)):
            c = sub[i]
            phi, theta, alpha = q[i, 0], q[i, 1], q[i, 2]
            fdir = phi + np.pi - theta
            tdir = fdir - alpha
            ex, ey = upper * np.cos(phi), upper * np.sin(phi)
            hx, hy = ex + fore * np.cos(fdir), ey + fore * np.sin(fdir)
            tx, ty = hx + foil * np.cos(tdir), hy + foil * np.sin(tdir)
            zx, zy = tx - TIP_FRACTION * (tx - hx), ty - TIP_FRACTION * (ty - hy)
            k = 0
            for seg in range(3):
                if seg == 0:
                    ax, ay, bx, by, parts = 0.0, 0.0, ex, ey, ARM_PIECES
                elif seg == 1:
                    ax, ay, bx, by, parts = ex, ey, hx, hy, ARM_PIECES
                else:
                    ax, ay, bx, by, parts = hx, hy, zx, zy, FOIL_PIECES
                for j in range(parts):
                    s = j / parts
                    ends[k, 0], ends[k, 1] = ax + s * (bx - ax), ay + s * (by - ay)
                    k += 1
            ends[k, 0], ends[k, 1] = zx, zy
            ends[k + 1, 0], ends[k + 1, 1] = tx, ty
            for p in range(N_PIECES):
                for e in range(2):
                    mx = ends[p + e, 0] - ends0[c, p + e, 0]
                    my = ends[p + e, 1] - ends0[c, p + e, 1]
                    u = mx * along[c, p, 0] + my * along[c, p, 1]
                    v = mx * normal[c, p, 0] + my * normal[c, p, 1]
                    bounds[c, p, e, 0] = max(bounds[c, p, e, 0], u)
                    bounds[c, p, e, 1] = max(bounds[c, p, e, 1], -u)
                    bounds[c, p, e, 2] = max(bounds[c, p, e, 2], v)
                    bounds[c, p, e, 3] = max(bounds[c, p, e, 3], -v)


# ----------------------------------------------------------------------------- lazy labels
#
# The same labels as the eager occupancy (:func:`label_span_coherent` then :func:`fill_runs`),
# computed for one cell at the samples that one query needs (brain.handspace.occupancy.
# LazyScene; docs/occupancy.md). ``lz`` is the tuple of LazyScene.kernel_args():
#   0 corners (n, P, 8, 2), 1 offsets (n, P, 4, 2), 2 axes (n, P, 6, 2), 3 aabb (n, P, 4),
#   4 tip_y (n,), 5 row_of (lattice size,) geometry row of a flat cell (−1: none),
#   6 blade, 7 n_blade, 8 body, 9 has_body, 10 obs_kind, 11 obs (the scene at every sample),
#   12 times (N + 1,), 13 params (half, t_from, end, extra, shift, step),
#   14 hull scratch (P, 8, 2), 15 aabb scratch (P, 4), 16 the row grown in the scratch (1,),
#   17 yseg (N + 1,) the first sample from which the body's height range is that of sample s,
#   18 runs (N + 1, 4) the first and last sample of the blade's and of the body's presence
#      run (constant n_blade / has_body) through sample s, 19 free (n,) int64, per geometry
#      row a range of samples lo..hi (packed lo << 32 | hi) at which the row is known free.
# params: half, t_from, end, extra, shift, step, then the blade's, the body's and the
# obstacles' motion bound per sample, m (as label_span_coherent), and 1.0 where those bounds
# hold across the whole scene (no body jump at a parry), else 0.0.
# The helpers are inlined: a call that passes this tuple on costs a reference count per array
# (measured: a march 10x slower than with the occupancy, the calls most of it).
# The query times are scene times of the (shifted) eager occupancy; sample s stands for the
# closed window [max(t_s − half, t_from), min(t_s + half, end)] + shift, exactly the floats of
# :func:`fill_runs` followed by brain.planning.context.shifted.


@njit(inline="always", **KERNEL)
def _grow_row(lz: tuple, row: int) -> None:
    """The hulls of geometry row ``row`` grown by ``extra`` into the scratch arrays, with the
    arithmetic of CellGeometry.grown (corners + extra·offsets; the bounding box ± 1.5·extra
    + 1e-12)."""
    if lz[16][0] == row:
        return
    corners, offsets, aabb, hull, box = lz[0], lz[1], lz[3], lz[14], lz[15]
    extra = lz[13][3]
    g = 1.5 * extra + 1e-12
    for p in range(N_PIECES):
        for i in range(8):
            for d in range(2):
                if extra == 0:
                    hull[p, i, d] = corners[row, p, i, d]
                else:
                    hull[p, i, d] = corners[row, p, i, d] + extra * offsets[row, p, i % 4, d]
        if extra == 0:
            for j in range(4):
                box[p, j] = aabb[row, p, j]
        else:
            box[p, 0] = aabb[row, p, 0] + (-g)
            box[p, 1] = aabb[row, p, 1] + g
            box[p, 2] = aabb[row, p, 2] + (-g)
            box[p, 3] = aabb[row, p, 3] + g
    lz[16][0] = row


@njit(inline="always", **KERNEL)
def _reach(gap: float, step: float, n: int) -> int:
    """How many samples an object ``gap`` m away, moving at most ``step`` m per sample, takes
    at least to touch: ⌊gap / step⌋ with :func:`_skip`'s margin for round-off."""
    g = gap * (1 - 1e-9) - 1e-12
    if g <= 0:
        return 0
    if step <= 0:
        return n
    return int(min(g / step, float(n)))


@njit(inline="always", **KERNEL)
def _sample_label(lz: tuple, row: int, s: int) -> int:
    """The label of geometry row ``row`` at sample s (:func:`classify_cell` on the grown
    hulls, grown here when the row is not the one in the scratch).

    Time coherence, lazily (as :func:`label_span_coherent`, in both directions of time): a
    row found free at s with every object a gap away is free at every sample that no object
    can have crossed its gap by (within the object's presence run), and that range is kept in
    ``free`` for later queries of the row — other maps on the same scene reach the same cells
    at nearby times. The ranges only ever say free where :func:`classify_cell` does."""
    free = lz[19]
    packed = free[row]
    if (packed >> 32) <= s <= (packed & 0xFFFFFFFF):
        return 0
    _grow_row(lz, row)
    par = lz[13]
    hull, axes, box = lz[14], lz[2][row], lz[15]
    if par[9] == 0.0:
        lab, _ = classify_cell(hull, axes, box, lz[4][row], lz[6][s], lz[7][s], lz[8][s],
                               lz[9][s], lz[10], lz[11][s])
        return lab
    runs = lz[18]
    n = lz[12].shape[0]
    lo = 0
    hi = n - 1
    touch = False
    nb = lz[7][s]
    if nb > 0:
        blade = lz[6][s]
        kind = 0 if nb == 1 else 1
        gap = np.inf
        for p in range(N_PIECES):
            g = _piece_gap(kind, blade[0, 0], blade[0, 1], blade[nb - 1, 0], blade[nb - 1, 1],
                           hull, axes, box, p)
            if g == 0.0:
                touch = True
                break
            gap = min(gap, g)
        k = _reach(gap, par[6], n)
        lo = max(lo, s - k)
        hi = min(hi, s + k)
    lo = max(lo, runs[s, 0])
    hi = min(hi, runs[s, 1])
    if not touch and lz[9][s]:
        body = lz[8][s]
        gap = np.inf
        for p in range(N_PIECES):
            g = _piece_gap(2, body[0], body[2], body[1], body[3], hull, axes, box, p)
            if g == 0.0:
                touch = True
                break
            gap = min(gap, g)
        k = _reach(gap, par[7], n)
        lo = max(lo, s - k)
        hi = min(hi, s + k)
    lo = max(lo, runs[s, 2])
    hi = min(hi, runs[s, 3])
    obs_kind = lz[10]
    if not touch and obs_kind.shape[0] > 0:
        obs = lz[11][s]
        gap = np.inf
        for o in range(obs_kind.shape[0]):
            x0, y0, x1, y1 = _obstacle(obs_kind[o], obs[o])
            for p in range(N_PIECES):
                g = _piece_gap(obs_kind[o], x0, y0, x1, y1, hull, axes, box, p)
                if g == 0.0:
                    touch = True
                    break
                gap = min(gap, g)
            if touch:
                break
        k = _reach(gap, par[8], n)
        lo = max(lo, s - k)
        hi = min(hi, s + k)
    if touch:
        # something meets a hull: the label of classify_cell (its priorities)
        lab, _ = classify_cell(hull, axes, box, lz[4][row], lz[6][s], nb, lz[8][s], lz[9][s],
                               obs_kind, lz[11][s])
        return lab
    if hi > lo:
        free[row] = (lo << 32) | hi
    return 0


@njit(inline="always", **KERNEL)
def _sample_span(lz: tuple, t_lo: float, t_hi: float) -> tuple[int, int]:
    """``(s_lo, s_hi)``: the first sample whose window ends at or after ``t_lo`` and the last
    whose window starts at or before ``t_hi`` (scene times); an interval of samples a..b of
    the eager occupancy overlaps [t_lo, t_hi] iff a ≤ s_hi and b ≥ s_lo."""
    times, par = lz[12], lz[13]
    half, t_from, end, shift, step = par[0], par[1], par[2], par[4], par[5]
    last = times.shape[0] - 1
    # a guess from the uniform step, then exact comparisons with fill_runs' floats
    s = int(min(max((t_hi - shift - t_from) / step, -1.0), float(last)))
    while s + 1 <= last and max(times[s + 1] - half, t_from) + shift <= t_hi:
        s += 1
    while s >= 0 and max(times[s] - half, t_from) + shift > t_hi:
        s -= 1
    s_hi = s
    s = int(min(max((t_lo - shift - t_from) / step, 0.0), float(last + 1)))
    while s - 1 >= 0 and min(times[s - 1] + half, end) + shift >= t_lo:
        s -= 1
    while s <= last and min(times[s] + half, end) + shift < t_lo:
        s += 1
    return s, s_hi


_LABEL_RANK = np.array([0, 2, 3, 4, 1], np.int64)  # LABEL_PRIORITY rank, index = label


@kernel
def lazy_window_label(lz: tuple, cell: int, t_lo: float, t_hi: float) -> int:
    """The label of flat cell ``cell`` over the scene-time window [t_lo, t_hi]: of the eager
    occupancy's intervals that overlap it, the label first in LABEL_PRIORITY (0 when none
    does) — brain.gcm.fast.occupied_during, without the occupancy."""
    row = lz[5][cell]
    if row < 0:
        return 0
    s_lo, s_hi = _sample_span(lz, t_lo, t_hi)
    last = lz[12].shape[0] - 1
    if s_hi < 0 or s_lo > last:
        return 0
    # s_lo > s_hi: the window falls between two samples' windows (they can part by a
    # rounding), and only a run of one label through both meets it
    between = s_lo > s_hi
    best = 0
    rank = 0
    for s in range(min(s_lo, s_hi), max(s_lo, s_hi) + 1):
        lab = _sample_label(lz, row, s)  # one inlined copy: the march's hot path
        if between:
            if lab == 0 or (best != 0 and lab != best):
                return 0
            best = lab
            continue
        r = _LABEL_RANK[lab]
        if r > rank:
            rank = r
            best = lab
            if r == 4:
                break
    return best


@kernel
def lazy_point(lz: tuple, cell: int, t: float) -> tuple[int, float]:
    """``(label, height)`` of the first interval (in time) of flat cell ``cell`` that holds
    scene time t — brain.gcm.fast.occupied_label — with, for an attack, the height fraction
    the eager occupancy gives it: the one at the run's first sample (NaN otherwise)."""
    row = lz[5][cell]
    if row < 0:
        return 0, np.nan
    s_lo, s_hi = _sample_span(lz, t, t)
    last = lz[12].shape[0] - 1
    if s_hi < 0 or s_lo > last:
        return 0, np.nan
    x = -1
    lab = 0
    if s_lo <= s_hi:
        for s in range(s_lo, s_hi + 1):
            lab = _sample_label(lz, row, s)
            if lab != 0:
                x = s
                break
    else:
        lab = _sample_label(lz, row, s_hi)
        for s in range(s_hi + 1, s_lo + 1):
            if lab != 0 and _sample_label(lz, row, s) != lab:
                lab = 0
        x = s_hi if lab != 0 else -1
    if x < 0:
        return 0, np.nan
    if lab != _ATTACK:
        return lab, np.nan
    # the height is the one at the run's first sample (fill_runs): the same as at x when the
    # body's height range has not changed since the scene's first sample (yseg 0), else
    # found by walking back along the run
    a = x
    if lz[17][x] > 0:
        while a > 0 and _sample_label(lz, row, a - 1) == _ATTACK:
            a -= 1
    body = lz[8]
    y = min(max(lz[4][row], body[a, 2]), body[a, 3])
    return lab, (y - body[a, 2]) / (body[a, 3] - body[a, 2])


@kernel
def lazy_points(lz: tuple, cells: np.ndarray, times: np.ndarray
                ) -> tuple[np.ndarray, np.ndarray]:
    """:func:`lazy_point` for each ``(cells[i], times[i])``: ``(labels uint8, heights)``."""
    n = cells.shape[0]
    labels = np.zeros(n, np.uint8)
    heights = np.full(n, np.nan)
    for i in range(n):
        lab, h = lazy_point(lz, cells[i], times[i])
        labels[i] = lab
        heights[i] = h
    return labels, heights


# ------------------------------------------------------------------ serial twins, small work
#
# A parallel driver's launch waits for every worker thread: with a few hundred boxes of work
# and cores shared with other processes, that wait (a scheduler's time slice, ~5–15 ms
# measured on two loaded cores) is most of the call. The lazy refinement of a map's frozen
# cells (brain.handspace.occupancy.refine_windows) makes many such small calls; these twins
# run the same code in one thread (prange is range without parallel=True): the same numbers.
sweep_bounds_serial = kernel(sweep_bounds.py_func)
label_span_serial = kernel(label_span.py_func)
