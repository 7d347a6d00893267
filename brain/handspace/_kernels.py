"""Numba kernels of the rasterised occupancy: one cell against one scene instant.

Three tiers (STYLE.md): :func:`classify_cell` (kernel), :func:`label_grid` (parallel driver over
cells, all time samples), :func:`count_runs` / :func:`fill_runs` (parallel drivers that merge
samples into intervals). The typed, validated wrapper is :mod:`brain.handspace.occupancy`.

Each piece of the limb at a cell is a convex hull of 8 corners (see
:class:`brain.handspace.occupancy.CellGeometry`), and an object touches the piece when no
separating axis parts it from the hull grown by ``extra``. The arithmetic repeats
:func:`brain.contact.classify_hulls` (the NumPy reference) operation for operation, so the two
agree cell for cell; keep them in step.

Scene arrays (one row per time sample):
* ``blade (n, 2, 2)`` m, ``n_blade (n,)`` 0 (absent), 1 (point) or 2 (segment);
* ``body (n, 4)`` = (x_lo, x_hi, y_lo, y_hi) m, ``has_body (n,)``;
* obstacles (static): ``obs_kind (m,)`` 0 point, 1 segment, 2 rect; ``obs (m, 2, 2)`` m.
"""

from __future__ import annotations

import numpy as np

from brain._numba import driver, kernel, prange
from brain.contact import FOIL_FIRST, N_PIECES, TIP_ZONE

_FREE, _ATTACK, _DEFENCE, _HIT, _BLOCK = 0, 1, 2, 3, 4


@kernel
def _piece_hits(kind: int, obj: np.ndarray, corners: np.ndarray, offsets: np.ndarray,
                axes: np.ndarray, aabb: np.ndarray, p: int, extra: float,
                ox0: float, ox1: float, oy0: float, oy1: float) -> bool:
    """Does an object (kind 0 point, 1 segment, 2 rect by two corners; world bounding box
    ox0..oy1) meet the hull of piece p grown by ``extra``? Separating axes, as
    :func:`brain.contact.hulls_meet`."""
    # a world bounding box that misses the object's skips the exact test (same result): the
    # hull grown by extra along its own diagonals grows its world bounding box by ≤ √2·extra
    g = 1.5 * extra + 1e-12
    if aabb[p, 0] - g > ox1 or aabb[p, 1] + g < ox0 or aabb[p, 2] - g > oy1 or aabb[p, 3] + g < oy0:
        return False
    cx = np.empty(8)
    cy = np.empty(8)
    for i in range(8):
        cx[i] = corners[p, i, 0] + extra * offsets[p, i % 4, 0]
        cy[i] = corners[p, i, 1] + extra * offsets[p, i % 4, 1]
    vx = np.empty(4)
    vy = np.empty(4)
    if kind == 0:
        nv = 1
        vx[0], vy[0] = obj[0, 0], obj[0, 1]
    elif kind == 1:
        nv = 2
        vx[0], vy[0], vx[1], vy[1] = obj[0, 0], obj[0, 1], obj[1, 0], obj[1, 1]
    else:
        nv = 4
        lx, hx = min(obj[0, 0], obj[1, 0]), max(obj[0, 0], obj[1, 0])
        ly, hy = min(obj[0, 1], obj[1, 1]), max(obj[0, 1], obj[1, 1])
        vx[0], vy[0], vx[1], vy[1] = lx, ly, hx, ly
        vx[2], vy[2], vx[3], vy[3] = hx, hy, lx, hy
    n_axes = axes.shape[1]
    extra_axes = 0 if kind == 0 else (1 if kind == 1 else 2)
    for a in range(n_axes + extra_axes):
        if a < n_axes:
            ax, ay = axes[p, a, 0], axes[p, a, 1]
        elif kind == 1:
            ax, ay = -(obj[1, 1] - obj[0, 1]), obj[1, 0] - obj[0, 0]
        elif a == n_axes:
            ax, ay = 1.0, 0.0
        else:
            ax, ay = 0.0, 1.0
        lo = hi = cx[0] * ax + cy[0] * ay
        for i in range(1, 8):
            d = cx[i] * ax + cy[i] * ay
            lo = min(lo, d)
            hi = max(hi, d)
        vlo = vhi = vx[0] * ax + vy[0] * ay
        for i in range(1, nv):
            d = vx[i] * ax + vy[i] * ay
            vlo = min(vlo, d)
            vhi = max(vhi, d)
        if hi < vlo or vhi < lo:
            return False
    return True


@kernel
def classify_cell(corners: np.ndarray, offsets: np.ndarray, axes: np.ndarray,
                  aabb: np.ndarray, tip_y: float, extra: float, blade: np.ndarray, n_blade: int,
                  body: np.ndarray, has_body: bool, obs_kind: np.ndarray, obs: np.ndarray
                  ) -> tuple[int, float]:
    """Label (and the attack's height fraction, NaN otherwise) of one cell, given the hulls of
    its pieces (one cell's rows of :class:`~brain.handspace.occupancy.CellGeometry`) grown by
    ``extra`` m; ``tip_y`` the tip's height, m. Semantics and priority of
    :func:`brain.contact.classify_hulls`."""
    hit = defence = attack = block = False
    if n_blade > 0:
        kind = 0 if n_blade == 1 else 1
        last = n_blade - 1
        bx0, bx1 = min(blade[0, 0], blade[last, 0]), max(blade[0, 0], blade[last, 0])
        by0, by1 = min(blade[0, 1], blade[last, 1]), max(blade[0, 1], blade[last, 1])
        for p in range(N_PIECES):
            if p < FOIL_FIRST and hit:
                continue
            if p >= FOIL_FIRST and defence:
                break
            if _piece_hits(kind, blade, corners, offsets, axes, aabb, p, extra, bx0, bx1, by0, by1):
                if p < FOIL_FIRST:
                    hit = True
                else:
                    defence = True
    if hit:
        return _HIT, np.nan
    if has_body:
        rect = np.empty((2, 2))
        rect[0, 0], rect[1, 0], rect[0, 1], rect[1, 1] = body[0], body[1], body[2], body[3]
        for p in range(N_PIECES):
            if p != TIP_ZONE and block:
                continue
            if _piece_hits(2, rect, corners, offsets, axes, aabb, p, extra,
                           body[0], body[1], body[2], body[3]):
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
        last = 0 if k == 0 else 1
        ox0, ox1 = min(obs[o, 0, 0], obs[o, last, 0]), max(obs[o, 0, 0], obs[o, last, 0])
        oy0, oy1 = min(obs[o, 0, 1], obs[o, last, 1]), max(obs[o, 0, 1], obs[o, last, 1])
        for p in range(N_PIECES):
            if _piece_hits(k, obs[o], corners, offsets, axes, aabb, p, extra, ox0, ox1, oy0, oy1):
                return _BLOCK, np.nan
    return _FREE, np.nan


@driver
def label_grid(corners: np.ndarray, offsets: np.ndarray, axes: np.ndarray, aabb: np.ndarray,
               tip_y: np.ndarray, extra: float, blade: np.ndarray, n_blade: np.ndarray,
               body: np.ndarray, has_body: np.ndarray, obs_kind: np.ndarray, obs: np.ndarray
               ) -> np.ndarray:
    """Labels ``(n_cells, n_samples)`` uint8 of every cell (arrays of :func:`classify_cell`
    with a leading cell axis) against every sample of the scene, over ``prange`` of cells."""
    n_cells, n_samples = corners.shape[0], n_blade.shape[0]
    out = np.zeros((n_cells, n_samples), dtype=np.uint8)
    for c in prange(n_cells):
        for s in range(n_samples):
            lab, _ = classify_cell(corners[c], offsets[c], axes[c], aabb[c], tip_y[c], extra,
                                   blade[s], n_blade[s], body[s], has_body[s], obs_kind, obs)
            out[c, s] = lab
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
              t_lo: float, t_hi: float, corners: np.ndarray, offsets: np.ndarray,
              axes: np.ndarray, aabb: np.ndarray, tip_y: np.ndarray, extra: float,
              blade: np.ndarray, n_blade: np.ndarray, body: np.ndarray, has_body: np.ndarray,
              obs_kind: np.ndarray, obs: np.ndarray, t_start: np.ndarray, t_end: np.ndarray,
              label: np.ndarray, height: np.ndarray) -> None:
    """Write the runs of :func:`count_runs` as closed intervals
    ``[t_a − half, t_b + half] ∩ [t_lo, t_hi]`` (samples a..b of the run); an
    attack interval's height is the one at its first sample. ``first (n_cells,)``: the index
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
                _, hgt = classify_cell(corners[c], offsets[c], axes[c], aabb[c], tip_y[c], extra,
                                       blade[a], n_blade[a], body[a], has_body[a], obs_kind,
                                       obs)
                height[m] = hgt
            m += 1
            s += 1
