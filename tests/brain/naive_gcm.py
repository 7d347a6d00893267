"""Plain references for the GCM kernels (no numba): slow, obviously right, for tests only."""

from __future__ import annotations

import heapq
import math

import numpy as np
from numpy.typing import NDArray

from brain.contact import classify
from brain.lattice import Lattice, Occupancy
from protocol.kinematics import forward
from protocol.scenario import Scenario, scene_at


def fmm(medium: NDArray[np.bool_], h_hand: float, h_alpha: float,
        start: tuple[int, int, int], labels_at: object = None, order: int = 1
        ) -> NDArray[np.float64]:
    """Classic fast marching with a binary heap in exact arrival order, 6-neighbour upwind
    update, no source ball. ``labels_at(cell, t)`` (optional) returns the occupancy
    label of a cell at time t: occupied cells keep their arrival and do not propagate.

    ``order=1``: the first-order update. ``order=2``: the FMM-2 rule of ``brain.gcm.fast``
    (:func:`second_order_value`), and a cell is accepted at no less than its straight-line
    distance from ``start``."""
    n0, n1, n2 = medium.shape
    g = np.full(medium.shape, math.inf)
    done = np.zeros(medium.shape, bool)
    free = np.zeros(medium.shape, bool)
    g[start] = 0.0
    heap = [(0.0, start)]
    hs = (h_hand, h_hand, h_alpha)
    while heap:
        t, c = heapq.heappop(heap)
        if done[c] or t != g[c]:
            continue
        done[c] = True
        if order == 2:
            t = max(t, math.sqrt(sum(((c[i] - start[i]) * hs[i]) ** 2 for i in range(3))))
            g[c] = t
        if labels_at is not None and labels_at(c, t) != 0:  # type: ignore[operator]
            continue
        free[c] = True
        for axis in range(3):
            for step in (-1, 1, -2, 2):
                nb = list(c)
                nb[axis] += step
                if abs(step) == 2:
                    # second order reads the cell beyond an upwind neighbour: when c is
                    # accepted after a neighbour mid of no earlier time (a tie), the cell
                    # beyond mid is updated again
                    mid = list(c)
                    mid[axis] += step // 2
                    if (order != 2 or not 0 <= mid[axis] < medium.shape[axis]
                            or not free[tuple(mid)] or g[tuple(mid)] < t):
                        continue
                if not (0 <= nb[0] < n0 and 0 <= nb[1] < n1 and 0 <= nb[2] < n2):
                    continue
                nbt = (nb[0], nb[1], nb[2])
                if not medium[nbt] or done[nbt]:
                    continue
                # upwind values per axis from accepted free cells
                pairs = []
                for ax in range(3):
                    best = math.inf
                    for s in (-1, 1):
                        q = list(nbt)
                        q[ax] += s
                        if 0 <= q[0] < n0 and 0 <= q[1] < n1 and 0 <= q[2] < n2:
                            qt = (q[0], q[1], q[2])
                            if free[qt]:
                                best = min(best, g[qt])
                    pairs.append((best, hs[ax]))
                pairs.sort()
                value = pairs[0][0] + pairs[0][1]
                for m in (2, 3):
                    if not value > pairs[m - 1][0]:
                        break  # the next axis is not upwind of this value
                    use = pairs[:m]
                    sa = sum(1 / h**2 for _, h in use)
                    sb = sum(v / h**2 for v, h in use)
                    sc = sum(v * v / h**2 for v, h in use)
                    value = (sb + math.sqrt(max(sb * sb - sa * (sc - 1), 0.0))) / sa
                if order == 2:
                    value = second_order_value(g, free, nbt, hs)
                if value < g[nbt] or (order == 2 and value != g[nbt]):
                    g[nbt] = value
                    heapq.heappush(heap, (value, nbt))
    return g


def second_order_value(g: NDArray[np.float64], free: NDArray[np.bool_],
                       cell: tuple[int, int, int], hs: tuple[float, float, float]) -> float:
    """The FMM-2 value of ``cell`` (Sethian's rule), written plainly: per axis, the smaller
    accepted free neighbour T1 (the lower index on a tie); where the next cell beyond it on
    the same side is accepted free with T2 ≤ T1, the one-sided difference
    (3G − 4T1 + T2)/(2h) = (G − m)/(2h/3) with m = (4T1 − T2)/3, else (G − T1)/h. The axes
    join in the order of m while the root lies above the next m (each one-sided difference
    ≥ 0)."""
    terms = []  # (m, weight): the axis' term weight·(G − m)²
    for ax in range(3):
        best = (math.inf, 0)
        for s in (-1, 1):
            q = list(cell)
            q[ax] += s
            if 0 <= q[ax] < g.shape[ax] and free[tuple(q)] and g[tuple(q)] < best[0]:
                best = (float(g[tuple(q)]), s)
        t1, s = best
        t2 = math.inf
        if t1 < math.inf:
            q = list(cell)
            q[ax] += 2 * s
            if 0 <= q[ax] < g.shape[ax] and free[tuple(q)]:
                t2 = float(g[tuple(q)])
        h = hs[ax]
        if t2 <= t1 < math.inf:
            terms.append(((4 * t1 - t2) / 3, 9 / (4 * h * h)))
        else:
            terms.append((t1, 1 / (h * h)))
    terms.sort(key=lambda x: x[0])
    value = math.inf
    for n in (1, 2, 3):
        if n > 1 and not value > terms[n - 1][0]:
            break
        use = terms[:n]
        a = sum(w for _, w in use)
        b = sum(m * w for m, w in use)
        c = sum(m * m * w for m, w in use)
        value = (b + math.sqrt(max(b * b - a * (c - 1), 0.0))) / a
    return value


def inflation(lattice: Lattice, max_object_speed: float, dt: float) -> float:
    """A contact tolerance (m) for a sampled occupancy that no configuration between lattice
    cells, nor any object between time samples, can slip through: half the largest displacement
    of a limb point between a cell and its neighbours along the three axes (summed: the far
    corner of the cell's box), plus the objects' travel in half a sample."""
    q = lattice.joints
    f = lattice.feasible
    pts = np.full(f.shape + (4, 2), np.nan)
    pts[f] = forward(lattice.limb, q[f]).points()
    worst = 0.0
    for axis in range(3):
        sl0 = [slice(None)] * 3
        sl1 = [slice(None)] * 3
        sl0[axis] = slice(0, -1)
        sl1[axis] = slice(1, None)
        d = np.linalg.norm(pts[tuple(sl1)] - pts[tuple(sl0)], axis=-1).max(axis=-1)
        worst += float(np.nanmax(d))
    return 0.5 * worst + max_object_speed * dt / 2


def sampled_occupancy(scenario: Scenario, lattice: Lattice, *, dt: float = 0.01,
                      parry_time: float | None = None, t_from: float = 0.0,
                      horizon: float | None = None, tol: float | None = None) -> Occupancy:
    """A stand-in for the rasterised occupancy: the exact contact classes of every feasible
    cell's limb (``brain.contact.classify``, objects inflated by ``tol``) at times t_from,
    t_from + dt, …; each sample holds for ±dt/2. The default tolerance is 1 cm plus the
    objects' travel in half a sample: enough for these tests' verification, not a bound on
    tunnelling between cells (the real rasterised occupancy's job)."""
    horizon = scenario.horizon_s if horizon is None else horizon
    if tol is None:
        tol = 0.01 + scenario.max_object_speed() * dt / 2
    feas = lattice.feasible.ravel()
    idx = np.flatnonzero(feas)
    pts = forward(lattice.limb, lattice.joints.reshape(-1, 3)[idx]).points()
    times = np.arange(t_from, horizon + dt / 2, dt)
    labs = np.stack([classify(pts, scene_at(scenario, float(t), parry_time), tol)[0]
                     for t in times])  # (T, m)
    starts: list[list[tuple[float, float, int]]] = [[] for _ in range(lattice.size)]
    for j, cell in enumerate(idx):
        col = labs[:, j]
        if not col.any():
            continue
        i = 0
        while i < len(col):
            if col[i] == 0:
                i += 1
                continue
            e = i
            while e + 1 < len(col) and col[e + 1] == col[i]:
                e += 1
            starts[cell].append((float(times[i] - dt / 2), float(times[e] + dt / 2),
                                 int(col[i])))
            i = e + 1
    offsets = np.zeros(lattice.size + 1, np.int64)
    offsets[1:] = np.cumsum([len(s) for s in starts])
    flat = [iv for s in starts for iv in s]
    return Occupancy(offsets=offsets,
                     t_start=np.array([iv[0] for iv in flat], dtype=float),
                     t_end=np.array([iv[1] for iv in flat], dtype=float),
                     label=np.array([iv[2] for iv in flat], dtype=np.uint8),
                     horizon=float(horizon))


def occupancy_from_masks(shape: tuple[int, int, int],
                         pieces: list[tuple[NDArray[np.bool_], float, float, int]],
                         horizon: float) -> Occupancy:
    """A synthetic occupancy: each ``(mask, t_start, t_end, label)`` occupies its cells during
    [t_start, t_end]. Intervals of one cell must not overlap."""
    size = int(np.prod(shape))
    per: list[list[tuple[float, float, int]]] = [[] for _ in range(size)]
    for mask, t0, t1, lab in pieces:
        for c in np.flatnonzero(mask.ravel()):
            per[c].append((t0, t1, lab))
    for s in per:
        s.sort()
    offsets = np.zeros(size + 1, np.int64)
    offsets[1:] = np.cumsum([len(s) for s in per])
    flat = [iv for s in per for iv in s]
    return Occupancy(offsets=offsets, t_start=np.array([iv[0] for iv in flat], dtype=float),
                     t_end=np.array([iv[1] for iv in flat], dtype=float),
                     label=np.array([iv[2] for iv in flat], dtype=np.uint8),
                     horizon=float(horizon))
