"""The fast GCM solver: fast marching on the subject's metric (SPEC sections 6, 7), first- or
second-order upwind.

The subject moves by (Δxh, Δα) in τ = sqrt((‖Δxh‖/v_max)² + (Δα/ω_max)²) seconds. On the lattice
one hand step (``cell_m`` metres) therefore takes ``h_hand = cell_m / v_max`` s and one wrist step
(``alpha_step`` rad) ``h_alpha = alpha_step / ω_max`` s: with these per-axis spacings in seconds
the medium is isotropic and the arrival time G solves the eikonal equation |∇G| = 1.

The solver is event-driven, as the network's wave is: cells are accepted in order of arrival
(group marching: narrow buckets, see :data:`BUCKET_FRACTION`), and each accepted cell's
occupancy is tested over the time the front takes to cross it,
[t0 + G(λ) − w, t0 + G(λ) + w] (:func:`crossing_half_time`; at the instant t0 + G(λ) alone an
object faster than the wave tunnels through a wall of effective objects). A free cell
propagates; an occupied one becomes an effective object with its label (attack, defence, hit,
block) and takes no part in later updates (Neumann, like the network's frozen cells).

Accuracy. A plain first-order fast-marching update is off by up to ~15 % near a point source,
where the front's curvature is large compared to the cells (measured: 3 % at five cells with
no source treatment is out of reach; a 26-neighbour Dijkstra is off by ~8 % everywhere). The
cells within ``ball`` (default six cells of the coarser axis) of λ0 therefore get their exact
metric distance when the straight move from λ0 is clear (:func:`line_of_sight`), the usual
source treatment of fast marching; beyond it the first-order error stays within 2.7 % on an
empty box (``tests/brain/test_gcm.py``, README). The second-order update (:func:`_update2`,
FMM-2: the one-sided difference (3G − 4T1 + T2)/(2h) where two upwind cells allow it) brings
that to 0.3 %, and detours around obstacles from ~3 % to ~0.7 % too long, as scikit-fmm's
(``tests/brain/test_gcm_second_order.py``, docs/solvers.md); ``order=2`` selects it, first
order is still the default.

Three tiers: :func:`_update` / :func:`_update2` (one cell's upwind update, first / second
order), :func:`_march_kernel` (the bucket loop), and :func:`march` (validated, typed).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit
from numpy.typing import NDArray

from brain._numba import NJIT
from brain.handspace._kernels import _LABEL_RANK, _sample_span, lazy_window_label

if TYPE_CHECKING:
    from brain.handspace.occupancy import LazyScene

# cell states during the march
_FAR = 0
_TRIAL = 1
_FREE = 2  # accepted and free: propagates
_FROZEN = 3  # accepted and occupied: an effective object
_OUT = 4  # not in the medium
_FIXED = 5  # trial with its exact value (the source ball): never updated

BUCKET_FRACTION = 0.1
"""Bucket width as a fraction of the smallest three-axis update increment. Cells of one bucket
are accepted in arrival order only up to the bucket's width; at 0.1 the result differs from an
exactly ordered heap by ~1e-4 relative (1.0, Kim's group width, gives ~2 % on cluttered media,
because a three-axis update can lie arbitrarily close above its largest upwind value)."""

DEFAULT_BALL = 6.0
"""Radius of the exactly initialised source ball, in cells of the coarser axis (in seconds)."""


@njit(**NJIT)
def occupied_label(offsets: NDArray[np.int64], t_start: NDArray[np.float64],
                   t_end: NDArray[np.float64], label: NDArray[np.uint8], cell: int,
                   t: float) -> int:
    """The label of flat cell ``cell`` at scene time t in a CSR occupancy; 0 when free."""
    for m in range(offsets[cell], offsets[cell + 1]):
        if t_start[m] > t:
            break
        if t <= t_end[m]:
            return int(label[m])
    return 0


# rank of each label when several intervals overlap one window: hit > defence > attack > block
# (brain.lattice.LABEL_PRIORITY); index = label (0 free, 1 attack, 2 defence, 3 hit, 4 block)
_RANK = np.array([0, 2, 3, 4, 1], np.int64)


@njit(**NJIT)
def occupied_during(offsets: NDArray[np.int64], t_start: NDArray[np.float64],
                    t_end: NDArray[np.float64], label: NDArray[np.uint8], cell: int,
                    t_lo: float, t_hi: float) -> int:
    """The label of flat cell ``cell`` over the scene-time window [t_lo, t_hi] in a CSR
    occupancy: of the intervals that overlap the window, the label first in
    ``LABEL_PRIORITY``; 0 when none does (the swept test of :func:`crossing_half_time`)."""
    best = 0
    rank = 0
    for m in range(offsets[cell], offsets[cell + 1]):
        if t_start[m] > t_hi:
            break
        if t_end[m] >= t_lo:
            lab = label[m]
            r = _RANK[lab] if lab < 5 else 0
            if r > rank:
                rank = r
                best = int(lab)
    return best


def crossing_half_time(h_hand: float, h_alpha: float) -> float:
    """Half the longest time the front can take to cross a cell, s: the half-diagonal of the
    cell's box in the subject's metric, ½·sqrt(2·h_hand² + h_alpha²).

    G is 1-Lipschitz in that metric, so every configuration of a cell's box is reached (by the
    front, and by any trajectory the map's descent extracts through it) within this time of
    G(λ). A cell is therefore tested over [t0 + G − w, t0 + G + w], not at the instant
    t0 + G: an object faster than the wave (a blade that jumps several cells per wave step)
    that crosses the box while the front does is met, and a wall of effective objects stays
    closed (docs/occupancy.md)."""
    return 0.5 * float(np.sqrt(2.0 * h_hand * h_hand + h_alpha * h_alpha))


@njit(inline="always", **NJIT)
def _update(gf: NDArray[np.float64], c: int, sa: int, sb: int, h_hand: float,
            h_alpha: float, w_hand: float, w_alpha: float) -> float:
    """First-order upwind (fast-marching) value of padded flat cell c: the largest root of
    Σ_axes ((G − m_axis)/h_axis)² = 1 over the upwind axes. ``gf`` holds G of accepted free cells
    and +inf elsewhere, so the upwind values are plain minima (no state tests, no bounds tests:
    the lattice is padded by a border of outside cells); ``w_* = 1/h_*²``."""
    m0 = min(gf[c - sa], gf[c + sa])
    m1 = min(gf[c - sb], gf[c + sb])
    m2 = min(gf[c - 1], gf[c + 1])
    # axes 0 and 1 share the hand spacing: only the wrist axis needs its spacing carried along
    h0 = h_hand
    h1 = h_hand
    h2 = h_alpha
    w0 = w_hand
    w1 = w_hand
    w2 = w_alpha
    if m1 < m0:
        m0, m1 = m1, m0
    if m2 < m1:
        m1, m2 = m2, m1
        h1, h2 = h2, h1
        w1, w2 = w2, w1
        if m1 < m0:
            m0, m1 = m1, m0
            h0, h1 = h1, h0
            w0, w1 = w1, w0
    t = m0 + h0
    if not t > m1:
        return t
    # the front comes from two axes: solve qa·t² − 2·qb·t + qc − 1 = 0
    qa = w0 + w1
    qb = m0 * w0 + m1 * w1
    qc = m0 * m0 * w0 + m1 * m1 * w1
    t = (qb + np.sqrt(max(qb * qb - qa * (qc - 1.0), 0.0))) / qa
    if not t > m2:
        return t
    qa += w2
    qb += m2 * w2
    qc += m2 * m2 * w2
    return (qb + np.sqrt(max(qb * qb - qa * (qc - 1.0), 0.0))) / qa


@njit(inline="always", **NJIT)
def _upwind2(gf: NDArray[np.float64], c: int, s: int, h: float, w: float
             ) -> tuple[float, float, float]:
    """One axis of the second-order update of padded flat cell c (axis stride ``s``, spacing
    ``h`` s, ``w = 1/h²``): ``(m1, m, wt)`` with m1 the upwind value (the smaller accepted free
    neighbour, the first-order term) and the axis' term wt·(G − m)² of the eikonal sum.

    Second order where the upwind side has two accepted free cells with T2 ≤ T1 (the standard
    FMM-2 rule, Sethian 1999): the one-sided difference (3G − 4T1 + T2)/(2h), i.e.
    m = (4T1 − T2)/3 and wt = 9/(4h²); first order (m = T1, wt = w) otherwise, and where the
    upwind cell is +inf. The second cell is read only when the first is an accepted cell of the
    medium, which lies inside the one-cell border, so the read stays inside the padded array."""
    lo = gf[c - s]
    hi = gf[c + s]
    if lo <= hi:
        t1 = lo
        t2 = gf[c - 2 * s] if lo < np.inf else np.inf
    else:
        t1 = hi
        t2 = gf[c + 2 * s]
    if t2 <= t1 < np.inf:
        return t1, (4.0 * t1 - t2) / 3.0, 2.25 * w
    return t1, t1, w


@njit(inline="always", **NJIT)
def _update2(gf: NDArray[np.float64], c: int, sa: int, sb: int, h_hand: float,
             h_alpha: float, w_hand: float, w_alpha: float) -> float:
    """Second-order upwind (FMM-2) value of padded flat cell c: the largest root of
    Σ_axes wt_axis·(G − m_axis)² = 1 with each axis' term from :func:`_upwind2` (second order
    where the upwind side allows it, first order elsewhere).

    The axes join in the order of m, each while the root so far lies above its m, i.e. while
    its one-sided difference is ≥ 0 (upwind): the first-order rule of :func:`_update` with
    m in place of T1. A root so found always exists and lies at or above every m it uses
    (with the axes so far at root t > m_next, the sum at G = m_next is below 1), so no
    fallback is needed. Joining by T1 instead (an axis with T1 < t < m joins, and raises G)
    made the result depend on the order in which one bucket's cells are accepted (up to 1.3 %
    against an exactly ordered heap on random media)."""
    t0_, m0, w0 = _upwind2(gf, c, sa, h_hand, w_hand)
    t1_, m1, w1 = _upwind2(gf, c, sb, h_hand, w_hand)
    t2_, m2, w2 = _upwind2(gf, c, 1, h_alpha, w_alpha)
    if m1 < m0:
        m0, m1 = m1, m0
        w0, w1 = w1, w0
    if m2 < m1:
        m1, m2 = m2, m1
        w1, w2 = w2, w1
        if m1 < m0:
            m0, m1 = m1, m0
            w0, w1 = w1, w0
    t = m0 + 1.0 / np.sqrt(w0)
    if not t > m1:
        return t
    qa = w0 + w1
    qb = m0 * w0 + m1 * w1
    qc = m0 * m0 * w0 + m1 * m1 * w1
    t = (qb + np.sqrt(max(qb * qb - qa * (qc - 1.0), 0.0))) / qa
    if not t > m2:
        return t
    qa += w2
    qb += m2 * w2
    qc += m2 * m2 * w2
    return (qb + np.sqrt(max(qb * qb - qa * (qc - 1.0), 0.0))) / qa


@njit(**NJIT)
def line_of_sight(medium: NDArray[np.bool_], a0: int, b0: int, k0: int, a1: int, b1: int,
                  k1: int, t0: float, dist: float, offsets: NDArray[np.int64],
                  t_start: NDArray[np.float64], t_end: NDArray[np.float64],
                  label: NDArray[np.uint8]) -> bool:
    """:func:`_line_of_sight` on a CSR occupancy."""
    return _line_of_sight(medium, a0, b0, k0, a1, b1, k1, t0, dist, offsets, t_start, t_end,
                          label, False, _no_scene())


@njit(**NJIT)
def _no_scene() -> tuple:
    """An empty ``lz`` tuple of the lazy kernels' types, for the eager path."""
    f4 = np.zeros((0, 1, 1, 1))
    return (f4, f4.copy(), f4.copy(), np.zeros((0, 1, 1)), np.zeros(0),
            np.zeros(0, np.int64), np.zeros((0, 1, 1)), np.zeros(0, np.int64),
            np.zeros((0, 1)), np.zeros(0, np.bool_), np.zeros(0, np.int64), f4.copy(),
            np.zeros(0), np.zeros(10), np.zeros((0, 1, 1)), np.zeros((0, 1)),
            np.full(1, -1, np.int64), np.zeros(0, np.int64), np.zeros((0, 4), np.int64),
            np.zeros(0, np.int64))


@njit(**NJIT)
def _line_of_sight(medium: NDArray[np.bool_], a0: int, b0: int, k0: int, a1: int, b1: int,
                   k1: int, t0: float, dist: float, offsets: NDArray[np.int64],
                   t_start: NDArray[np.float64], t_end: NDArray[np.float64],
                   label: NDArray[np.uint8], lazy: bool, lz: tuple) -> bool:
    """Whether the straight move from cell (a0, b0, k0) to (a1, b1, k1) of the ``(n, n, K)``
    medium, made at full speed (``dist`` s), stays clear: every cell the segment passes
    through (a 3-D voxel walk, one axis at a time, so that a line never slips diagonally
    between two occupied cells) is in the medium and free when the segment enters it (scene
    time t0 + fraction·dist, and free over the whole span the segment spends in it). The start
    cell, the subject's configuration at t0, is not tested. With ``lazy`` the cells are
    labelled on demand from the scene ``lz`` (:class:`brain.handspace.occupancy.LazyScene`)
    instead of the CSR occupancy, with the same result."""
    n1 = medium.shape[1]
    nk = medium.shape[2]
    cur0, cur1, cur2 = a0, b0, k0
    d0, d1, d2 = a1 - a0, b1 - b0, k1 - k0
    s0 = 1 if d0 > 0 else -1
    s1 = 1 if d1 > 0 else -1
    s2 = 1 if d2 > 0 else -1
    inf = np.inf
    td0 = 1.0 / abs(d0) if d0 != 0 else inf
    td1 = 1.0 / abs(d1) if d1 != 0 else inf
    td2 = 1.0 / abs(d2) if d2 != 0 else inf
    tm0 = 0.5 * td0
    tm1 = 0.5 * td1
    tm2 = 0.5 * td2
    for _ in range(abs(d0) + abs(d1) + abs(d2)):
        if tm0 <= tm1 and tm0 <= tm2:
            f = tm0
            cur0 += s0
            tm0 += td0
        elif tm1 <= tm2:
            f = tm1
            cur1 += s1
            tm1 += td1
        else:
            f = tm2
            cur2 += s2
            tm2 += td2
        if not medium[cur0, cur1, cur2]:
            return False
        # the segment is in this cell from f until its next crossing: tested over that span
        # (occupied_during, written out: a call per step cost half of the source ball), so an
        # object that crosses the cell while the segment does is met
        c = (cur0 * n1 + cur1) * nk + cur2
        t_lo = t0 + min(f, 1.0) * dist
        t_hi = t0 + min(tm0, tm1, tm2, 1.0) * dist
        if lazy:
            if lazy_window_label(lz, c, t_lo, t_hi) != 0:
                return False
            continue
        for m in range(offsets[c], offsets[c + 1]):
            if t_start[m] > t_hi:
                break
            if t_end[m] >= t_lo and label[m] != 0:
                return False
    return True


@njit(**NJIT)
def _bucket_push(head: NDArray[np.int32], tail: NDArray[np.int32], nxt: NDArray[np.int32],
                 ncell: NDArray[np.int32], bucket_of: NDArray[np.int32], used: int,
                 cell: int, bucket: int, ring_mask: int) -> int:
    """Append ``cell`` to bucket ``bucket`` (FIFO) of the ring (``ring_mask + 1`` buckets, a
    power of two); returns the entries used."""
    slot = bucket & ring_mask
    ncell[used] = cell
    nxt[used] = -1
    if tail[slot] < 0:
        head[slot] = used
    else:
        nxt[tail[slot]] = used
    tail[slot] = used
    bucket_of[cell] = bucket
    return used + 1


@njit(**NJIT)
def _march_kernel(medium: NDArray[np.bool_], state: NDArray[np.uint8],
                  cell_index: NDArray[np.int32], sa: int, sb: int,
                  h_hand: float, h_alpha: float, start: int, t0: float, t_max: float,
                  ball: float, window: float, offsets: NDArray[np.int64],
                  t_start: NDArray[np.float64],
                  t_end: NDArray[np.float64], label: NDArray[np.uint8],
                  g: NDArray[np.float64], gf: NDArray[np.float64], bucket_of: NDArray[np.int32],
                  nxt: NDArray[np.int32], ncell: NDArray[np.int32],
                  g_out: NDArray[np.float64], label_out: NDArray[np.uint8],
                  lazy: bool, lz: tuple, order: int, ov_lo: NDArray[np.float64],
                  ov_hi: NDArray[np.float64], ov_label: NDArray[np.uint8],
                  rf_first: NDArray[np.int64],
                  rf_off: NDArray[np.int64], rf_count: NDArray[np.int64],
                  rf_label: NDArray[np.uint8]) -> int:
    """Group marching from padded flat cell ``start`` (a cell of the medium) over the padded
    lattice.

    ``medium`` is the unpadded ``(n, n, K)`` medium; ``cell_index`` maps a padded cell to its
    flat index in the unpadded lattice (for the occupancy). ``state``, ``g``, ``gf`` and
    ``bucket_of`` (padded size) and the entry pool ``nxt``, ``ncell`` (7 entries a padded cell)
    are work arrays of any content, reset here: :func:`march` keeps them from one march to the
    next (see :func:`_work`). Fills the unpadded ``g_out`` (s since t0; +inf unreached) and
    ``label_out`` (0 free, the occupancy label of effective objects, 255 outside). Returns the
    number of accepted cells. With ``lazy`` each cell is labelled when it is accepted, from
    the scene ``lz`` (:meth:`brain.handspace.occupancy.LazyScene.kernel_args`), and the CSR
    arrays are not read: the same labels as the eager occupancy's, for the cells reached only.
    ``order`` selects the upwind update: 2 :func:`_update2`, else :func:`_update`.
    ``ov_lo``, ``ov_hi``, ``ov_label`` (unpadded flat, or empty): a cell whose window lies
    within [ov_lo, ov_hi] takes ``ov_label`` instead of its occupancy's label (the label
    refined over that window: the uncached reference of :func:`brain.gcm.refined_march`).
    ``rf_first``, ``rf_off``, ``rf_count`` (unpadded flat, or empty) and ``rf_label``: the
    refined labels of a cell at its samples ``rf_first .. rf_first + rf_count − 1`` of the
    lazy scene (``rf_first`` −1: none), at ``rf_label[rf_off ..]``; a cell whose window's
    samples (those :func:`brain.handspace.occupancy.refine_windows` takes) lie there takes the
    label first in LABEL_PRIORITY over them instead of the scene's
    (:func:`brain.gcm.refined_march`).

    Trial cells sit in buckets of width δ = BUCKET_FRACTION/sqrt(Σ_axes 1/h²), a fraction of the
    smallest increment of an upwind update (after Kim's group marching): a bucket is accepted in
    FIFO order, at O(1) per cell instead of a heap's O(log n), within ~1e-4 of exact order.
    The buckets form a ring (every trial key lies within max(h) of the current bucket),
    each a FIFO linked list; a cell is re-queued only when its value drops to another bucket.
    """
    n0, n1, nk = medium.shape
    pn1 = sa // sb
    # state: _FAR for cells of the medium, _OUT elsewhere (the one-cell border included)
    state[:] = _OUT
    for a in range(n0):
        for b in range(n1):
            row = ((a + 1) * pn1 + b + 1) * sb + 1
            for k in range(nk):
                if medium[a, b, k]:
                    state[row + k] = _FAR
    g[:] = np.inf
    gf[:] = np.inf  # G of accepted free cells, +inf elsewhere
    bucket_of[:] = -1
    size_all = state.size
    w_hand = 1.0 / (h_hand * h_hand)
    w_alpha = 1.0 / (h_alpha * h_alpha)
    delta = BUCKET_FRACTION / np.sqrt(2.0 * w_hand + w_alpha)
    # a power of two, so that a bucket's slot is a mask: the modulo (a 64-bit division per push
    # and per pop) cost ~20 % of the march
    nb_needed = int(np.ceil(max(h_hand, h_alpha, ball) / delta)) + 3
    nb_ring = 1
    while nb_ring < nb_needed:
        nb_ring *= 2
    ring_mask = nb_ring - 1
    steps = (-sa, sa, -sb, sb, -1, 1)  # the six neighbours' offsets
    head = np.full(nb_ring, -1, np.int32)
    tail = np.full(nb_ring, -1, np.int32)
    g[start] = 0.0
    state[start] = _FIXED
    used = _bucket_push(head, tail, nxt, ncell, bucket_of, 0, start, 0, ring_mask)
    # the source ball: exact metric distances where the straight line from λ0 is free
    ra = int(np.ceil(ball / h_hand))
    rk = int(np.ceil(ball / h_alpha))
    pn0 = size_all // sa
    a0 = start // sa
    b0 = (start // sb) % pn1
    k0 = start % sb
    for da in range(max(-ra, -a0), min(ra, pn0 - 1 - a0) + 1):
        for db in range(max(-ra, -b0), min(ra, pn1 - 1 - b0) + 1):
            dh = np.hypot(da, db) * h_hand
            if dh > ball:
                continue
            for dk in range(max(-rk, -k0), min(rk, sb - 1 - k0) + 1):
                d = np.sqrt(dh * dh + (dk * h_alpha) ** 2)
                if d > ball:
                    continue
                c = start + da * sa + db * sb + dk
                if state[c] != _FAR:
                    continue
                # padded (a0, b0, k0) is unpadded (a0 − 1, b0 − 1, k0 − 1)
                if _line_of_sight(medium, a0 - 1, b0 - 1, k0 - 1, a0 - 1 + da, b0 - 1 + db,
                                  k0 - 1 + dk, t0, d, offsets, t_start, t_end, label, lazy,
                                  lz):
                    g[c] = d
                    state[c] = _FIXED
                    used = _bucket_push(head, tail, nxt, ncell, bucket_of, used, c,
                                        int(d / delta), ring_mask)
    pending = used
    accepted = 0
    current = 0
    while pending > 0:
        slot = current & ring_mask
        e = head[slot]
        if e < 0:
            current += 1
            continue
        head[slot] = nxt[e]
        if nxt[e] < 0:
            tail[slot] = -1
        pending -= 1
        c = ncell[e]
        if bucket_of[c] != current or (state[c] != _TRIAL and state[c] != _FIXED):
            continue  # stale: the cell moved to an earlier bucket or was accepted
        key = g[c]
        if order == 2:
            # second order undershoots the straight move from λ0 by up to ~0.3 % (measured on
            # an empty box); no movement beats it, so G is kept at or above it (this only
            # brings G closer to the true arrival, which is ≥ the straight move)
            key = max(key, np.sqrt(((c // sa - a0) ** 2 + ((c // sb) % pn1 - b0) ** 2)
                                   * h_hand * h_hand + ((c % sb - k0) * h_alpha) ** 2))
            g[c] = key
        if key > t_max:
            break
        bucket_of[c] = -1
        accepted += 1
        # λ0 itself is the subject's configuration at t0: the source, never an effective object
        lab = 0
        ci = cell_index[c]
        if c != start:
            # the swept test (occupied_during, written out: as a call, the four arrays' 28
            # fields cost ~15 % of the march): the cell is crossed during
            # [t0 + G − window, t0 + G + window], and any interval overlapping that span makes it
            # an effective object, the label first in LABEL_PRIORITY
            t_lo = t0 + key - window
            t_hi = t0 + key + window
            rank = 0
            refined = False
            if ov_lo.shape[0] > 0 and ov_lo[ci] <= t_lo and t_hi <= ov_hi[ci]:
                # the label refined over a window that holds this one
                lab = ov_label[ci]
                rank = 5
                refined = True
            elif rf_first.shape[0] > 0 and rf_first[ci] >= 0:
                # the window's samples as refine_windows takes them (both samples when the
                # window falls between two; clipped to the scene's)
                s_lo, s_hi = _sample_span(lz, t_lo, t_hi)
                last = lz[12].shape[0] - 1
                lo_s = min(max(min(s_lo, s_hi), 0), last)
                hi_s = min(max(max(s_lo, s_hi), 0), last)
                f = rf_first[ci]
                if f <= lo_s and hi_s < f + rf_count[ci]:
                    # the label refined at every sample of the window (no CSR read below:
                    # the eager arrays are empty on the lazy path, and skipped here)
                    refined = True
                    best = 0
                    for s in range(rf_off[ci] + lo_s - f, rf_off[ci] + hi_s - f + 1):
                        lm = rf_label[s]
                        if _LABEL_RANK[lm] > _LABEL_RANK[best]:
                            best = lm
                    lab = best
                    rank = 5
            if lazy and not refined:
                lab = lazy_window_label(lz, ci, t_lo, t_hi)
            for m in range(offsets[ci], offsets[ci + 1] if rank < 5 else offsets[ci]):
                if t_start[m] > t_hi:
                    break
                if t_end[m] >= t_lo:
                    lm = label[m]
                    rm = _RANK[lm] if lm < 5 else 0
                    if rm > rank:
                        rank = rm
                        lab = lm
        if lab != 0:
            state[c] = _FROZEN
            label_out[ci] = lab
            continue
        state[c] = _FREE
        gf[c] = key
        # the six neighbours, and with second order the cell beyond each accepted free
        # neighbour mid that was accepted before c with a later time (in one bucket cells are
        # accepted in FIFO order, not in exact order): c is now the second upwind cell of that
        # cell's stencil, which exact-order FMM-2 would have read at mid's acceptance
        for j in range(12 if order == 2 else 6):
            if j < 6:
                nb = c + steps[j]
            else:
                mid = c + steps[j - 6]
                if not (key <= gf[mid] < np.inf):
                    continue
                nb = mid + steps[j - 6]
            s = state[nb]
            if s != _FAR and s != _TRIAL:
                continue
            if order == 2:
                t = _update2(gf, nb, sa, sb, h_hand, h_alpha, w_hand, w_alpha)
            else:
                t = _update(gf, nb, sa, sb, h_hand, h_alpha, w_hand, w_alpha)
            # first order: a new value is never above an earlier one (keep the least);
            # second order: the latest value, from the cells accepted so far, replaces the
            # earlier one, which may lie below it (a first-order term an axis had before its
            # second upwind cell was accepted), as in exact-order FMM-2
            if t < g[nb] or (order == 2 and t != g[nb]):
                g[nb] = t
                state[nb] = _TRIAL
                bk = max(int(t / delta), current)
                if bk != bucket_of[nb]:
                    # _bucket_push, written out: called here, numba increfs and decrefs its
                    # four arrays (atomic operations) at every push
                    slot = bk & ring_mask
                    ncell[used] = nb
                    nxt[used] = -1
                    if tail[slot] < 0:
                        head[slot] = used
                    else:
                        nxt[tail[slot]] = used
                    tail[slot] = used
                    bucket_of[nb] = bk
                    used += 1
                    pending += 1
    # the unpadded results; cells still queued (beyond t_max) are unreached
    u = 0
    for a in range(n0):
        for b in range(n1):
            row = ((a + 1) * pn1 + b + 1) * sb + 1
            for k in range(nk):
                s = state[row + k]
                g_out[u] = g[row + k] if s == _FREE or s == _FROZEN else np.inf
                if s == _OUT:
                    label_out[u] = 255
                elif s != _FROZEN:
                    label_out[u] = 0
                u += 1
    return accepted


def march(medium: NDArray[np.bool_], h_hand: float, h_alpha: float,
          start: tuple[int, int, int], *, t0: float = 0.0, t_max: float = np.inf,
          occupancy: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                           NDArray[np.uint8]] | None = None,
          ball: float | None = None, window: float | None = 0.0,
          scene: LazyScene | None = None, order: int = 1,
          refined: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64],
                         NDArray[np.uint8]] | None = None,
          refuted: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8]]
          | None = None) -> tuple[NDArray[np.float64], NDArray[np.uint8], int]:
    """Arrival times of the subject's metric on a lattice with moving effective objects.

    Args:
        medium: ``(n, n, K)`` bool, the cells of the medium (feasible).
        h_hand, h_alpha: seconds per hand step and per wrist step.
        start: λ0 as array indices ``(a, b, k)``.
        t0: scene time of the map's start, s (occupancy is queried at t0 + G).
        t_max: cells arriving later than this (s since t0) stay unreached.
        occupancy: CSR ``(offsets, t_start, t_end, label)`` as in :class:`brain.lattice.Occupancy`;
            None for an empty scene (or when ``scene`` is given).
        ball: radius of the exact source ball, s; default :data:`DEFAULT_BALL` cells of the
            coarser axis.
        window: half-width of the swept occupancy test, s: a cell accepted at G is an
            effective object when occupied at any time of [t0 + G − window, t0 + G + window];
            None for :func:`crossing_half_time`, which keeps a wall of effective objects
            closed against an object faster than the wave. The default is still 0, the instant
            test of arrival: with the swept test the front stops one cell earlier at a
            blade, at cells whose *hull* the blade reaches within ``window`` but whose centre
            configuration it does not touch (the hull's over-inflation, issue 14 B), and on
            renewed-attack the beam then loses the low-line parry its chain needs. Refining
            the frozen cells (``compute_map(refine_depth=)``) brings it back, too slowly yet
            to be the default (issue 14 A/B, docs/occupancy.md, "Why the swept maps lose the
            chain").
        scene: instead of ``occupancy``, the scene it would be computed from
            (:func:`brain.handspace.occupancy.lazy_scene`, same lattice): each cell is
            labelled when the march accepts it, at the samples its window meets only — the
            same ``(g, label, accepted)`` as on the eager occupancy, without labelling the
            cells the march never reaches (docs/occupancy.md, "Lazy labels").
        order: 1 (default) for the first-order upwind update (:func:`_update`), 2 for the
            second-order one (:func:`_update2`, FMM-2: first order on an axis without two
            upwind cells). Measured: detours through a wall's hole 2.91 % → 0.70 % too long
            (scikit-fmm 0.67 %), the empty box 1.9 % → 0.0 % (median), for ~30–45 % more time
            per march. First order stays the default until the references that agree with
            it only because they err the same way are fixed (docs/solvers.md).

        refined: with ``scene`` only, ``(first, offset, count, labels)``: per flat cell
            (C order, ``(n·n·K,)`` each) its refined labels at the scene's samples
            ``first .. first + count − 1`` (``first`` −1 where none), stored at
            ``labels[offset ..]`` (:meth:`brain.handspace.occupancy.LazyScene.refined_csr`): a
            cell accepted with the samples of its window
            [t0 + G − window, t0 + G + window] among them takes the label first in
            LABEL_PRIORITY over them instead of the scene's (:func:`brain.gcm.refined_march`).
            The source ball's straight moves keep the scene's labels (conservative).
        refuted: ``(lo, hi, label)``, each ``(n·n·K,)`` (flat, C order; ``lo`` +inf where
            none): a cell accepted with its window inside [lo, hi] takes ``label``, its label
            refined over [lo, hi] (the uncached reference of :func:`brain.gcm.refined_march`,
            ``cache=False``).

    Returns:
        ``(g, label, accepted)``: ``g`` ``(n, n, K)`` s since t0, ``inf`` where unreached;
        ``label`` ``(n, n, K)`` uint8 (0 free, effective-object label, 255 outside); the number
        of accepted cells.
    """
    med = np.ascontiguousarray(medium, dtype=np.bool_)
    if med.ndim != 3:
        raise ValueError(f"medium: expected a 3-D array (n, n, K), got shape {med.shape}")
    if not (h_hand > 0 and h_alpha > 0 and np.isfinite(h_hand) and np.isfinite(h_alpha)):
        raise ValueError(f"spacing: h_hand {h_hand} s and h_alpha {h_alpha} s must be > 0")
    n0, n, nk = med.shape
    a, b, k = (int(v) for v in start)
    if not (0 <= a < n0 and 0 <= b < n and 0 <= k < nk):
        raise ValueError(f"start: {start} is outside the lattice {med.shape}")
    if scene is not None:
        if occupancy is not None:
            raise ValueError("occupancy: give an occupancy or a lazy scene, not both")
        if len(scene.row_of) != med.size:
            raise ValueError(f"scene: {len(scene.row_of)} cells, the lattice has {med.size}")
        lz = scene.kernel_args()
    else:
        lz = _eager_scene()
    if occupancy is None:
        occupancy = (np.zeros(med.size + 1, np.int64), np.zeros(0), np.zeros(0),
                     np.zeros(0, np.uint8))
    offsets, ts, te, lab = occupancy
    if len(offsets) != med.size + 1:
        raise ValueError(f"occupancy: {len(offsets) - 1} cells, the lattice has {med.size}")
    if ball is None:
        ball = DEFAULT_BALL * max(h_hand, h_alpha)
    if window is None:
        window = crossing_half_time(h_hand, h_alpha)
    if not (window >= 0 and np.isfinite(window)):
        raise ValueError(f"window: {window} s must be a finite time ≥ 0")
    if order not in (1, 2):
        raise ValueError(f"order: {order!r} must be 1 (first-order upwind) or 2 (second-order)")
    old: tuple[NDArray[Any], ...]
    ov: tuple[NDArray[Any], ...]
    if refuted is None:
        old = (_NO_T, _NO_T, np.zeros(0, np.uint8))
    else:
        old = tuple(np.ascontiguousarray(v, dt) for v, dt in
                    zip(refuted, (np.float64, np.float64, np.uint8), strict=True))
        if any(len(v) != med.size for v in old):
            raise ValueError(f"refuted: expected three arrays of {med.size} cells")
    if refined is None:
        ov = (_NO_OV, _NO_OV, _NO_OV, np.zeros(0, np.uint8))
    else:
        if scene is None:
            raise ValueError("refined: refined labels are a lazy scene's samples (scene=)")
        ov = tuple(np.ascontiguousarray(v, dt) for v, dt in
                   zip(refined, (np.int64, np.int64, np.int64, np.uint8), strict=True))
        if any(len(v) != med.size for v in ov[:3]):
            raise ValueError(f"refined: expected three arrays of {med.size} cells and labels")
    if not med[a, b, k]:
        out = np.zeros(med.shape, np.uint8)
        out[~med] = 255
        return np.full(med.shape, np.inf), out, 0
    g = np.empty(med.shape)
    out = np.empty(med.shape, np.uint8)
    # padded by one outside cell on every side: the kernel then needs no bounds tests
    pn, pk = n + 2, nk + 2
    w = _work((n0 + 2, pn, pk))
    accepted = _march_kernel(med, w.state, w.cell_index, pn * pk, pk, float(h_hand),
                             float(h_alpha), ((a + 1) * pn + b + 1) * pk + k + 1, float(t0),
                             float(t_max), float(ball), float(window),
                             np.ascontiguousarray(offsets, np.int64),
                             np.ascontiguousarray(ts, np.float64),
                             np.ascontiguousarray(te, np.float64),
                             np.ascontiguousarray(lab, np.uint8), w.g, w.gf, w.bucket_of, w.nxt,
                             w.ncell, g.ravel(), out.ravel(), scene is not None, lz,
                             int(order), *old, *ov)
    return g, out, int(accepted)


_EAGER: list[tuple] = []
_NO_OV = np.zeros(0, np.int64)
_NO_T = np.zeros(0)


def _eager_scene() -> tuple:
    """The (empty) lazy-scene tuple the kernel takes on the eager path, made once."""
    if not _EAGER:
        _EAGER.append(_no_scene())
    return _EAGER[0]


@dataclass
class _Work:
    """One thread's work arrays for marches on one padded shape (flat)."""

    shape: tuple[int, int, int]
    state: NDArray[np.uint8]
    cell_index: NDArray[np.int32]
    g: NDArray[np.float64]
    gf: NDArray[np.float64]
    bucket_of: NDArray[np.int32]
    nxt: NDArray[np.int32]
    ncell: NDArray[np.int32]


_thread = threading.local()


def _work(padded: tuple[int, int, int]) -> _Work:
    """This thread's work arrays for the padded shape, kept from its previous march.

    Allocated afresh, the ~10 MB of them at r = K = 32 (the entry pool, seven entries a cell, is
    most of it) came back from the allocator as new pages at every map: with the padding and
    unpadding copies in NumPy, ~0.6 ms of a ~6 ms map. One set a thread (maps run on a thread
    pool; a march runs to its end on its own thread), for the last shape it marched on."""
    w: _Work | None = getattr(_thread, "work", None)
    if w is None or w.shape != padded:
        size = padded[0] * padded[1] * padded[2]
        cell_index = np.zeros(padded, np.int32)
        n0, n, nk = padded[0] - 2, padded[1] - 2, padded[2] - 2
        cell_index[1:-1, 1:-1, 1:-1] = np.arange(n0 * n * nk, dtype=np.int32).reshape(n0, n, nk)
        w = _Work(padded, np.empty(size, np.uint8), cell_index.ravel(), np.empty(size),
                  np.empty(size), np.empty(size, np.int32), np.empty(7 * size + 16, np.int32),
                  np.empty(7 * size + 16, np.int32))
        _thread.work = w
    return w
