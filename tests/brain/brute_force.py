"""An independent reference for the maps: brute-force limb sampling against the objects' exact
shapes, and a time-ordered Dijkstra with exact metric steps (plain NumPy, no numba, no hulls).

Nothing here uses the rasterised occupancy or the solvers: the limb is sampled as exact
configurations (:mod:`protocol.kinematics`), the objects are the scene's exact segments and
rectangles (:mod:`protocol.scenario`), and distances are :mod:`brain.contact`'s exact
segment/rectangle distances.

* :func:`box_flags` — which contacts some configuration of each cell's Voronoi box makes with
  the scene at one instant (a grid over the box, exact distances, a contact distance ``tol``);
* :func:`reference_map` — Dijkstra over the lattice whose edges are straight moves between
  cell centres (the 26 neighbours, or with ``stencil=2`` the 98 primitive moves of at most
  two cells along each axis), each taking its exact metric time, and each *replayed*:
  the limb is sampled along the move, in time, against the scene at each sample's time. A cell
  whose earliest move into it touches an object is an effective object with the label of the
  first contact along that move and does not propagate; the others are free and propagate.
"""

from __future__ import annotations

import heapq
import itertools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from brain.contact import FOIL_FIRST, TIP_ZONE, pieces, segment_distance, segment_rect_distance
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT, Lattice
from protocol.kinematics import feasible, forward, inverse
from protocol.scenario import Parries, Scenario, scene_relative_to_shoulder

REFERENCE_TOL_M = 0.003
"""Contact distance of the reference, m: a contact between two samples of a move is found as
long as the relative motion of limb and object between samples stays under twice this."""


@dataclass(frozen=True)
class Track:
    """The scene on a fine time grid: ``times (n,)`` s, ``blade (n, 2, 2)`` m (NaN when out of
    the plane; a point blade has its two ends equal), ``body (n, 4)`` (NaN when absent)."""

    times: NDArray[np.float64]
    blade: NDArray[np.float64]
    body: NDArray[np.float64]

    def at(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(blade (m, 2, 2), body (m, 4))`` at times ``t (m,)``: linear between grid samples
        (a rotating blade's chord error is ~R(ωΔt)²/8, micrometres at Δt = 0.5 ms), absent
        where either neighbouring sample is absent."""
        dt = self.times[1] - self.times[0]
        u = np.clip((t - self.times[0]) / dt, 0.0, len(self.times) - 1.0)
        i = np.minimum(np.floor(u).astype(int), len(self.times) - 2)
        f = (u - i)[:, None]
        blade = self.blade[i] * (1 - f[..., None]) + self.blade[i + 1] * f[..., None]
        body = self.body[i] * (1 - f) + self.body[i + 1] * f
        return blade, body


def track(scenario: Scenario, t0: float, t1: float, dt: float = 5e-4,
          parry_time: Parries = None) -> Track:
    """The scene (relative to the shoulder) every ``dt`` s over [t0, t1]."""
    if scenario.objects.obstacles or scenario.footwork is not None:
        raise ValueError("the reference handles a blade and a body only")
    n = int(np.ceil((t1 - t0) / dt)) + 2
    times = t0 + dt * np.arange(n)
    blade = np.full((n, 2, 2), np.nan)
    body = np.full((n, 4), np.nan)
    for i, t in enumerate(times):
        s = scene_relative_to_shoulder(scenario, float(t), parry_time)
        if s.blade is not None:
            b = np.asarray(s.blade, dtype=float)
            blade[i] = b if len(b) == 2 else np.stack([b[0], b[0]])
        if s.body is not None:
            body[i] = s.body
    return Track(times, blade, body)


def contact_labels(points: NDArray[np.float64], blade: NDArray[np.float64],
                   body: NDArray[np.float64], tol: float) -> NDArray[np.uint8]:
    """Label of each limb ``points (m, 4, 2)`` against its own blade ``(m, 2, 2)`` and body
    ``(m, 4)`` (NaN: absent), exact distances within ``tol`` m; priority hit > defence >
    attack > block (SPEC section 4)."""
    start, end = pieces(points)  # (m, P, 2)
    m = len(points)
    lab = np.zeros(m, np.uint8)
    has_blade = np.isfinite(blade).all(axis=(1, 2))
    has_body = np.isfinite(body).all(axis=1)
    hit = np.zeros(m, bool)
    defence = np.zeros(m, bool)
    attack = np.zeros(m, bool)
    block = np.zeros(m, bool)
    if has_blade.any():
        i = np.flatnonzero(has_blade)
        d = segment_distance(start[i], end[i], blade[i, None, 0], blade[i, None, 1]) <= tol
        hit[i] = d[:, :FOIL_FIRST].any(-1)
        defence[i] = d[:, FOIL_FIRST:].any(-1)
    if has_body.any():
        i = np.flatnonzero(has_body)
        d = segment_rect_distance(start[i], end[i], body[i]) <= tol
        attack[i] = d[:, TIP_ZONE]
        block[i] = d[:, :TIP_ZONE].any(-1)
    for flag, value in ((block, BLOCK), (attack, ATTACK), (defence, DEFENCE), (hit, HIT)):
        lab[flag] = value
    return lab


def box_samples(lattice: Lattice, cell: tuple[int, int, int], n_hand: int = 11,
                n_alpha: int = 11) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Feasible configurations on an ``n_hand² × n_alpha`` grid over the Voronoi box of
    ``cell`` (its faces included): ``(hand (m, 2) m, alpha (m,) rad)``."""
    a, b, k = cell
    hand, alpha = lattice.config(a, b, k)
    u = np.linspace(-0.5, 0.5, n_hand) * lattice.cell_m
    w = np.linspace(-0.5, 0.5, n_alpha) * lattice.alpha_step
    dx, dy, da = (g.ravel() for g in np.meshgrid(u, u, w, indexing="ij"))
    h = hand + np.stack([dx, dy], axis=-1)
    al = alpha + da
    ok = feasible(lattice.limb, h, al)
    return h[ok], al[ok]


def box_flags(lattice: Lattice, cells: list[tuple[int, int, int]], blade: NDArray | None,
              body: NDArray | None, tol: float, n_hand: int = 11, n_alpha: int = 11
              ) -> NDArray[np.bool_]:
    """``(len(cells), 5)`` bool: whether some sampled configuration of each cell's box makes
    contact ``label`` (column = label: 1 attack, 2 defence, 3 hit, 4 block; column 0 unused)
    within ``tol`` m with the scene ``blade (2, 2)``/``body (4,)`` (None: absent). Each label
    is a flag of its own (a box may touch the body with its tip in one place and the blade in
    another)."""
    out = np.zeros((len(cells), 5), bool)
    for i, c in enumerate(cells):
        h, al = box_samples(lattice, c, n_hand, n_alpha)
        if not len(h):
            continue
        pts = forward(lattice.limb, inverse(lattice.limb, h, al, check_limits=False)).points()
        start, end = pieces(pts)
        if blade is not None:
            d = segment_distance(start, end, blade[0], blade[1]) <= tol
            out[i, HIT] = d[:, :FOIL_FIRST].any()
            out[i, DEFENCE] = d[:, FOIL_FIRST:].any()
        if body is not None:
            d = segment_rect_distance(start, end, tuple(body)) <= tol
            out[i, ATTACK] = d[:, TIP_ZONE].any()
            out[i, BLOCK] = d[:, :TIP_ZONE].any()
    return out


@dataclass(frozen=True)
class ReferenceMap:
    """``arrival (2r+1, 2r+1, K)`` s since t0 (NaN unreached), ``label`` as the solvers'."""

    arrival: NDArray[np.float64]
    label: NDArray[np.uint8]

    @property
    def reached(self) -> NDArray[np.bool_]:
        return np.isfinite(self.arrival)


def reference_map(scenario: Scenario, lattice: Lattice, start: tuple[int, int, int], *,
                  t0: float = 0.0, horizon: float | None = None, parry_time: Parries = None,
                  tol: float = REFERENCE_TOL_M, dt_fast: float = 5e-4, dt_slow: float = 2e-3,
                  stencil: int = 1) -> ReferenceMap:
    """Time-ordered Dijkstra with exact metric steps and replayed moves (module docstring).

    A move lasting d s is sampled every ``dt_fast`` s while the blade is in the plane during it,
    else every ``dt_slow`` s, at the sample's own scene time. λ0 is the subject at t0: never
    an effective object. ``stencil``: the longest move along each axis, cells. With 1 (the 26
    neighbours) a path of straight moves between neighbours is up to ~8 % longer than the
    metric's geodesic (22.5° off a lattice direction), later than the second-order solver
    everywhere off those directions; with 2 (moves such as (2, 1, 0), the primitive offsets
    of {-2 … 2}³: 98) ~2.5 % at most (13.3° off), ~4× the moves to replay."""
    end = scenario.horizon_s if horizon is None else float(horizon)
    h_hand = lattice.cell_m / scenario.speeds.hand_m_s
    h_alpha = lattice.alpha_step / scenario.speeds.wrist_rad_s
    tr = track(scenario, t0, end, dt_fast, parry_time)
    blade_on = np.isfinite(tr.blade).all(axis=(1, 2))
    feas = lattice.feasible
    shape = feas.shape
    arrival = np.full(shape, np.inf)
    edge_label = np.zeros(shape, np.uint8)
    done = np.zeros(shape, bool)
    span = range(-stencil, stencil + 1)
    offs = np.array([o for o in itertools.product(span, repeat=3)
                     if any(o) and math.gcd(*(abs(v) for v in o)) == 1])
    dur = np.sqrt((np.hypot(offs[:, 0], offs[:, 1]) * h_hand) ** 2 + (offs[:, 2] * h_alpha) ** 2)
    arrival[start] = 0.0
    heap: list[tuple[float, tuple[int, int, int]]] = [(0.0, start)]
    while heap:
        t, c = heapq.heappop(heap)
        if done[c] or t > arrival[c]:
            continue
        done[c] = True
        if edge_label[c] != FREE:
            continue  # an effective object: the wave stops here
        nb = np.asarray(c) + offs
        ok = ((nb >= 0) & (nb < shape)).all(axis=1)
        nb, d = nb[ok], dur[ok]
        idx = tuple(nb.T)
        ok = feas[idx] & ~done[idx] & (t + d < arrival[idx]) & (t + d <= end - t0 + 1e-12)
        nb, d = nb[ok], d[ok]
        if not len(nb):
            continue
        hand0, alpha0 = lattice.config(*c)
        hands, alphas, times, owner = [], [], [], []
        for j, (v, dj) in enumerate(zip(nb, d, strict=True)):
            t_a, t_b = t0 + t, t0 + t + dj
            ia = int((t_a - tr.times[0]) / dt_fast)
            ib = int(np.ceil((t_b - tr.times[0]) / dt_fast)) + 1
            step = dt_fast if blade_on[max(ia, 0):ib + 1].any() else dt_slow
            n = max(2, int(np.ceil(dj / step)))
            s = np.arange(1, n + 1) / n
            hv, av = lattice.config(*v)
            hands.append(hand0 + s[:, None] * (hv - hand0))
            alphas.append(alpha0 + s * (av - alpha0))
            times.append(t_a + s * dj)
            owner.append(np.full(n, j))
        h = np.concatenate(hands)
        al = np.concatenate(alphas)
        tt = np.concatenate(times)
        own = np.concatenate(owner)
        inside = feasible(lattice.limb, h, al)
        lab = np.zeros(len(h), np.uint8)
        if inside.any():
            pts = forward(lattice.limb,
                          inverse(lattice.limb, h[inside], al[inside], check_limits=False)
                          ).points()
            blade, body = tr.at(tt[inside])
            lab[inside] = contact_labels(pts, blade, body, tol)
        for j, (v, dj) in enumerate(zip(nb, d, strict=True)):
            mine = own == j
            if not inside[mine].all():
                continue  # the straight move leaves the medium
            hits = np.flatnonzero(lab[mine] != FREE)
            vv = tuple(int(x) for x in v)
            arrival[vv] = t + dj
            edge_label[vv] = lab[mine][hits[0]] if len(hits) else FREE
            heapq.heappush(heap, (t + dj, vv))
    out = np.where(done, arrival, np.nan)
    label = np.where(done, edge_label, 0).astype(np.uint8)
    label[~feas] = 255
    return ReferenceMap(out, label)


def dilate(mask: NDArray[np.bool_], cells: int = 1) -> NDArray[np.bool_]:
    """``mask`` grown by ``cells`` in every direction (Chebyshev distance, 3-D, no wrap)."""
    out = mask.copy()
    for _ in range(cells):
        for axis in range(out.ndim):
            grown = out.copy()
            lo = [slice(None)] * out.ndim
            hi = [slice(None)] * out.ndim
            lo[axis], hi[axis] = slice(0, -1), slice(1, None)
            grown[tuple(lo)] |= out[tuple(hi)]
            grown[tuple(hi)] |= out[tuple(lo)]
            out = grown
    return out
