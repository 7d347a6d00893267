"""The paper's network (eq 15): an excitable medium over the lattice whose wave builds the GCM.

    du_λ/dτ = q_λ (f(u_λ) + D_hand Δ_hand u_λ + D_alpha Δ_α u_λ),   f(u) = u(u − a)(1 − u), a = 0.1

with explicit Euler steps of ``dt`` mental time units, 7-point Laplacians (4 hand neighbours with
``D_hand``, 2 wrist neighbours with ``D_alpha``; the paper writes them d0(1 − γ) and d0·γ, so
d0 = D_hand + D_alpha and γ = D_alpha/d0), and no flux (Neumann) across the lattice border,
infeasible cells and frozen cells. u = 1 is clamped (q = 0) on a spheroid L around λ0 whose
semi-axes, in cells, scale as sqrt(D) per axis (a sphere in the medium's own scaling), larger
than the critical nucleus; only its cells free at their metric distance from λ0 and joined to
λ0 through such cells are clamped (a spheroid must not leap over an effective object next to
λ0); the others are ordinary cells.
A cell whose u passes through [0.4, 0.7] while it is occupied (at the
scene time of that step) joins Ω and freezes (q = 0) with its contact label. The arrival G(λ) is
the first time u(λ) ≥ 0.5 (linear interpolation between steps); for a frozen cell the step at
which it froze (the time the front and the object meet there).

Calibration: mental time to seconds
-----------------------------------
The subject's metric says a hand step takes ``h_hand`` s and a wrist step ``h_alpha`` s. The
bistable front's continuum speed is sqrt(2D)(1/2 − a) cells per unit τ, but the discrete front
is slower and depends on D and dt, so it is *measured*: :func:`planar_speed` runs a 1-D chain
and fits the front's position against time. The faster axis (in cells per second) gets
D = ``d0``; the other axis's D is found by bisection so that the measured planar speeds stand in
the ratio of the subject's speeds in cells per second. One unit of τ is then
``S = c_fast · h_fast`` seconds for a planar front.

A front started from a spheroid is curved, and a curved bistable front is slower than a planar
one (c ≈ c0 − 2D/R in 3-D), so τ is not proportional to the metric distance near λ0. The second
calibration step therefore runs the same network, with the same spheroid, on an empty box and
records the mental arrival time against the exact metric distance; beyond the box the curve is
extended by the asymptotic form τ(d) = d/S + k·ln d + b fitted on its outer half. G in seconds is
this curve read backwards: the metric time at which an empty-scene front reaches the same
mental time. Cells of the spheroid get their exact metric distance from λ0.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from brain._numba import NJIT, NJIT_PARALLEL
from brain.gcm.fast import occupied_label

A_THRESHOLD = 0.1
"""a in f(u) = u(u − a)(1 − u) (eq 15)."""

FRONT = (0.4, 0.7)
"""The front: a cell freezes when its u passes through this interval while occupied (eq 15)."""

ARRIVAL_LEVEL = 0.5
"""G(λ) is the first time u(λ) reaches this level."""

DEFAULT_D0 = 0.3
"""D of the faster axis, cells²/τ. A thinner front (small D in cells) is less slowed by its
curvature (c ≈ c0 − 2D/R), so that walls which flatten it (the lattice's narrow α range, the
joint limits) change its speed less: at D = 1 the network runs ~5 % ahead of the metric on the
example lattices, at 0.3 ~3 % (README)."""

DEFAULT_DT = 0.1
"""Euler step, τ units."""

DEFAULT_RADIUS = 3.0
"""The spheroid's radius, cells of the faster axis: above the critical nucleus at D = 0.3
(which scales as sqrt(D): between 3 and 4 cells at D = 1, dt = 0.1)."""

# cell states
_OUT = 0
_ACTIVE = 1
_CLAMPED = 2
_FROZEN = 3


def continuum_speed(d: float, a: float = A_THRESHOLD) -> float:
    """Speed of the bistable (Nagumo) front in the continuum, sqrt(2D)(1/2 − a), cells/τ."""
    return float(np.sqrt(2.0 * d) * (0.5 - a))


@njit(**NJIT)
def _planar_kernel(d: float, dt: float, a: float, length: int, width: int,
                   max_steps: int) -> NDArray[np.float64]:
    """1-D chain: u = 1 clamped on the first ``width`` cells; returns each cell's arrival time
    (u ≥ 1/2, interpolated), NaN where never reached."""
    u = np.zeros(length)
    v = np.zeros(length)
    g = np.full(length, np.nan)
    for i in range(width):
        u[i] = 1.0
        g[i] = 0.0
    for n in range(max_steps):
        for i in range(width, length):
            left = u[i - 1]
            right = u[i + 1] if i + 1 < length else u[i]
            uc = u[i]
            v[i] = uc + dt * (uc * (uc - a) * (1.0 - uc) + d * (left + right - 2.0 * uc))
        for i in range(width, length):
            if np.isnan(g[i]) and v[i] >= 0.5:
                g[i] = (n + (0.5 - u[i]) / (v[i] - u[i])) * dt
            u[i] = v[i]
        if not np.isnan(g[length - 2]):
            break
    return g


def planar_speed(d: float, dt: float, a: float = A_THRESHOLD, length: int = 160) -> float:
    """The measured speed of a planar front of the discrete network, cells per unit τ.

    A 1-D chain (the planar front of the 3-D lattice along one axis) is ignited at one end and
    the arrival times of the cells in its middle half are fitted by a straight line; its slope's
    inverse is the speed. 0 when the front does not propagate (pinned, D too small for a).
    """
    if not dt * (2 * d + 0.25) < 1.0:
        raise ValueError(f"dt: {dt} is beyond the explicit-Euler stability limit for D = {d}")
    c0 = continuum_speed(d, a)
    steps = int(4 * length / max(c0, 1e-3) / dt) + 100
    g = _planar_kernel(float(d), float(dt), float(a), length, 10, steps)
    lo, hi = length // 4, 3 * length // 4
    seg = g[lo:hi]
    if np.isnan(seg).any():
        return 0.0
    slope = np.polyfit(np.arange(lo, hi, dtype=float), seg, 1)[0]
    return float(1.0 / slope)


@njit(**NJIT_PARALLEL)
def _wave_kernel(state: NDArray[np.uint8], u: NDArray[np.float64], sa: int, sb: int,
                 d_hand: float, d_alpha: float, dt: float, a: float,
                 cell_index: NDArray[np.int32], offsets: NDArray[np.int64],
                 t_start: NDArray[np.float64], t_end: NDArray[np.float64],
                 label: NDArray[np.uint8], curve_of: NDArray[np.int32],
                 grid_off: NDArray[np.int64],
                 tau_all: NDArray[np.float64], sec_all: NDArray[np.float64], t0: float,
                 t_max: float, max_steps: int,
                 patience: int, g_tau: NDArray[np.float64], out_label: NDArray[np.uint8],
                 snap_tau: NDArray[np.float64], snaps: NDArray[np.float64]) -> int:
    """Explicit Euler steps of eq 15 over the padded lattice until no front remains, no cell
    has arrived or frozen for ``patience`` steps (a front pinned for good, e.g. a source too
    small to ignite), the map's time passes ``t_max`` (s) or ``max_steps``. Fills ``g_tau``
    (mental time of arrival, NaN unreached) and ``out_label``; returns the number of steps.

    No flux (Neumann) across the faces of the cells that are not in the medium: outside the
    lattice, frozen, and — eq 15's "Neumann boundary conditions on ... extended objects" —
    occupied by an object at the current step. An occupied cell still takes flux from its free
    neighbours (so that the front reaches it and it can freeze), but gives none back: without
    this, a cell covered by a moving object passed the wave on until the moment it froze, and
    the network leaked through walls of defence cells (issue 14, item 1).

    Mental time becomes seconds per class of cells: padded cell c reads its curve
    j = ``curve_of[c]`` in ``tau_all[grid_off[j]:grid_off[j + 1]]`` → ``sec_all[...]`` (see
    :func:`_calibrate_cached`).

    ``snaps`` ``(len(snap_tau), size)`` receives u at the first step at or after each mental
    time of ``snap_tau`` (increasing; Figure 3B's instants), NaN rows for instants not reached.
    """
    # only the cells of the medium are visited: a compact list (the padded box holds the
    # lattice's infeasible cells and its border, about half of it at r = K = 32)
    n_cells = 0
    for c in range(state.size):
        if state[c] == _ACTIVE:
            n_cells += 1
    cells = np.empty(n_cells, np.int64)
    n_occ = 0
    i = 0
    for c in range(state.size):
        if state[c] == _ACTIVE:
            cells[i] = c
            i += 1
            ci = cell_index[c]
            if offsets[ci + 1] > offsets[ci]:
                n_occ += 1
    # the cells an object ever covers: only their flux mask can change during the run
    occ_cells = np.empty(n_occ, np.int64)
    i = 0
    for j in range(n_cells):
        ci = cell_index[cells[j]]
        if offsets[ci + 1] > offsets[ci]:
            occ_cells[i] = cells[j]
            i += 1
    # double buffer of u, swapped every step, so that one parallel pass per step suffices
    u_next = u.copy()
    medium = np.zeros(state.size, np.float64)  # 1 where flux flows: free active or clamped
    for c in range(state.size):
        if state[c] == _ACTIVE or state[c] == _CLAMPED:
            medium[c] = 1.0
    n_curves = len(grid_off) - 1
    t_curve = np.zeros(n_curves)  # seconds since t0 of this step, per class of cells
    seg = grid_off[:-1].copy()  # per curve, the start of the segment holding this step's τ
    lo, hi = FRONT
    steps = 0
    last_event = 0
    next_snap = 0
    for n in range(max_steps):
        tau = (n + 1) * dt
        t_now = np.inf  # the earliest plane's time: the run ends when all pass t_max
        for j in range(n_curves):
            # τ only grows: each curve's segment is found by moving its pointer forward (an
            # np.interp per curve and step cost as much as the whole update at r = K = 16)
            gh = grid_off[j + 1]
            p = seg[j]
            while p + 2 < gh and tau_all[p + 1] <= tau:
                p += 1
            seg[j] = p
            if p + 1 >= gh:
                t_curve[j] = sec_all[p]
            else:
                x0, x1 = tau_all[p], tau_all[p + 1]
                w = 0.0 if tau <= x0 else min((tau - x0) / (x1 - x0), 1.0)
                t_curve[j] = sec_all[p] + w * (sec_all[p + 1] - sec_all[p])
            t_now = min(t_now, t_curve[j])
        # the flux mask of this step: frozen cells and cells occupied now pass no flux
        for j in range(n_occ):
            c = occ_cells[j]
            if state[c] != _ACTIVE:
                medium[c] = 0.0
            elif occupied_label(offsets, t_start, t_end, label, cell_index[c],
                                t0 + t_curve[curve_of[c]]) != 0:
                medium[c] = 0.0
            else:
                medium[c] = 1.0
        front = 0
        events = 0
        for j in prange(n_cells):
            c = cells[j]
            if state[c] != _ACTIVE:
                continue
            old = u[c]
            lap = d_hand * ((u[c - sa] - old) * medium[c - sa]
                            + (u[c + sa] - old) * medium[c + sa]
                            + (u[c - sb] - old) * medium[c - sb]
                            + (u[c + sb] - old) * medium[c + sb])
            lap += d_alpha * ((u[c - 1] - old) * medium[c - 1] + (u[c + 1] - old) * medium[c + 1])
            new = old + dt * (old * (old - a) * (1.0 - old) + lap)
            # the front passes through [0.4, 0.7] during this step: an occupied cell freezes
            if new >= lo and old <= hi and medium[c] == 0.0:
                lab = occupied_label(offsets, t_start, t_end, label, cell_index[c],
                                     t0 + t_curve[curve_of[c]])
                if lab != 0:
                    state[c] = _FROZEN
                    out_label[c] = lab
                    g_tau[c] = tau  # the effective object's time: when it froze
                    u_next[c] = old  # frozen at its value, in both buffers
                    events += 1
                    continue
            if np.isnan(g_tau[c]) and new >= 0.5:
                g_tau[c] = (n + (0.5 - old) / (new - old)) * dt
                events += 1
            if new > 0.05 and new < 0.95:
                front += 1
            u_next[c] = new
        u, u_next = u_next, u
        while next_snap < len(snap_tau) and tau >= snap_tau[next_snap]:
            snaps[next_snap, :] = u
            next_snap += 1
        steps = n + 1
        if events > 0:
            last_event = n
        if front == 0 or t_now > t_max or n - last_event > patience:
            break
    return steps


@dataclass(frozen=True)
class Calibration:
    """How the network is set up for a subject and how its mental time becomes seconds.

    Attributes:
        h_hand, h_alpha: seconds per hand step and per wrist step (the subject's metric).
        d_hand, d_alpha: diffusion along the hand axes and along α, cells²/τ; the paper's
            d0 = d_hand + d_alpha and γ = d_alpha / d0.
        dt: Euler step, τ units.
        radius: the spheroid's radius in cells of the faster axis.
        speed_hand, speed_alpha: measured planar front speeds, cells/τ.
        theory_hand, theory_alpha: continuum speeds sqrt(2D)(1/2 − a), cells/τ.
        seconds_per_tau: S, seconds of the subject's metric per unit τ for a planar front.
        tau_grid, sec_grid: the empty-scene arrival curve, mental time → seconds (increasing),
            over the whole calibration medium.
        plane_off, plane_tau, plane_sec: the same curve per class of cells (CSR: class j's
            points are ``[plane_off[j], plane_off[j + 1])``); a cell's class is its wrist plane
            and the sector of its hand direction from λ0 (:func:`curve_classes`); empty when
            the calibration ran on a box (one curve for every cell). See
            :func:`_calibrate_cached`.
        classes_for: the lattice shape and λ0 the classes were made for.
    """

    h_hand: float
    h_alpha: float
    d_hand: float
    d_alpha: float
    dt: float
    radius: float
    speed_hand: float
    speed_alpha: float
    theory_hand: float
    theory_alpha: float
    seconds_per_tau: float
    tau_grid: NDArray[np.float64]
    sec_grid: NDArray[np.float64]
    plane_off: NDArray[np.int64] = dataclasses.field(
        default_factory=lambda: np.zeros(1, np.int64))
    plane_tau: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.zeros(0))
    plane_sec: NDArray[np.float64] = dataclasses.field(default_factory=lambda: np.zeros(0))
    classes_for: tuple[tuple[int, int, int], tuple[int, int, int]] | None = None

    @property
    def d0(self) -> float:
        return self.d_hand + self.d_alpha

    @property
    def gamma(self) -> float:
        """The paper's bias γ (eq 15): the share of diffusion along α."""
        return self.d_alpha / self.d0

    def seconds(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """Mental time τ to seconds of the subject's metric (the whole medium's curve)."""
        return np.interp(tau, self.tau_grid, self.sec_grid)

    def curves(self, shape: tuple[int, int, int], start: tuple[int, int, int]
               ) -> tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.float64],
                          NDArray[np.float64]]:
        """``(class of each cell (n, n, K), CSR offsets, τ points, s points)``, as the kernel
        reads them: the calibrated classes when the calibration was made for this lattice
        shape and λ0, else the whole medium's curve for every cell."""
        if self.classes_for == (tuple(shape), tuple(start)):
            return (curve_classes(shape, start), self.plane_off, self.plane_tau,
                    self.plane_sec)
        n = len(self.tau_grid)
        return (np.zeros(shape, np.int32), np.array([0, n], np.int64),
                np.asarray(self.tau_grid, float), np.asarray(self.sec_grid, float))

    def to_seconds(self, g_tau: NDArray[np.float64], start: tuple[int, int, int]
                   ) -> NDArray[np.float64]:
        """``(n, n, K)`` mental arrival times to seconds, each cell by its class's curve."""
        cls, off, tg, sg = self.curves(g_tau.shape, start)
        out = np.empty_like(g_tau)
        for j in range(len(off) - 1):
            m = cls == j
            out[m] = np.interp(g_tau[m], tg[off[j]:off[j + 1]], sg[off[j]:off[j + 1]])
        return out

    def tau_at(self, seconds: float) -> float:
        """The mental time at which the whole medium's curve reaches ``seconds``."""
        return float(np.interp(seconds, self.sec_grid, self.tau_grid))

    def spheroid(self, shape: tuple[int, int, int], start: tuple[int, int, int]
                 ) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
        """The spheroid L around ``start`` (mask) and every cell's exact metric distance (s)."""
        a, b, k = np.indices(shape)
        d = np.sqrt((np.hypot(a - start[0], b - start[1]) * self.h_hand) ** 2
                    + ((k - start[2]) * self.h_alpha) ** 2)
        return d <= self.radius_s + 1e-12, d

    @property
    def radius_s(self) -> float:
        """The spheroid's radius in seconds of the metric."""
        return self.radius * min(self.h_hand, self.h_alpha)


SECTORS = 8
"""Hand-plane direction sectors (of 45°) per wrist plane in the calibration's classes."""


def curve_classes(shape: tuple[int, int, int], start: tuple[int, int, int]) -> NDArray[np.int32]:
    """The calibration class of every cell: ``k · SECTORS + sector``, where the sector is the
    direction of the cell's hand from λ0's in the hand plane (λ0's own column: sector 0)."""
    a, b, k = np.indices(shape)
    ang = np.arctan2(b - start[1], a - start[0])
    sector = np.floor((ang + np.pi) / (2 * np.pi) * SECTORS).astype(np.int32) % SECTORS
    return (k * SECTORS + sector).astype(np.int32)


def _pad_state(medium: NDArray[np.bool_]) -> tuple[NDArray[np.uint8], NDArray[np.int32]]:
    n0, n1, nk = medium.shape
    state = np.full((n0 + 2, n1 + 2, nk + 2), _OUT, np.uint8)
    state[1:-1, 1:-1, 1:-1][medium] = _ACTIVE
    cell_index = np.zeros(state.shape, np.int32)
    cell_index[1:-1, 1:-1, 1:-1] = np.arange(medium.size, dtype=np.int32).reshape(medium.shape)
    return state, cell_index


_NO_OCC = (np.zeros(1, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))


def _run(medium: NDArray[np.bool_], cal: Calibration, start: tuple[int, int, int], t0: float,
         t_max: float, occupancy: tuple[NDArray[np.int64], NDArray[np.float64],
                                        NDArray[np.float64], NDArray[np.uint8]] | None,
         tau_grid: NDArray[np.float64], sec_grid: NDArray[np.float64], max_steps: int,
         clamp: bool = True, snap_tau: NDArray[np.float64] | None = None,
         curves: tuple[NDArray[np.int32], NDArray[np.int64], NDArray[np.float64],
                       NDArray[np.float64]] | None = None
         ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.uint8], int,
                    NDArray[np.bool_], NDArray[np.float64]]:
    """One network run; returns (g_tau, exact distance, label, steps, spheroid mask,
    snapshots): the snapshots ``(len(snap_tau), n, n, K)`` are u at the first step at or after
    each mental time of ``snap_tau`` (NaN where the run ended before it).

    ``clamp=False`` starts from u = 1 on the spheroid without holding it there (a free
    nucleus, which dies below the critical radius), instead of eq 15's clamped source.
    ``curves`` (classes and CSR curves, :meth:`Calibration.curves`) replaces ``tau_grid`` and
    ``sec_grid`` (one curve for every cell) when given."""
    if curves is None:
        curves = (np.zeros(medium.shape, np.int32), np.array([0, len(tau_grid)], np.int64),
                  np.asarray(tau_grid, float), np.asarray(sec_grid, float))
    if occupancy is None:
        occupancy = (np.zeros(medium.size + 1, np.int64),) + _NO_OCC[1:]
    offsets, ts, te, lab = occupancy
    state, cell_index = _pad_state(medium)
    inner = state[1:-1, 1:-1, 1:-1]
    ball, dist = cal.spheroid(medium.shape, start)
    ball &= medium
    out = np.zeros(state.shape, np.uint8)
    g_tau = np.full(state.shape, np.nan)
    u = np.zeros(state.shape)
    # a spheroid cell is a source when it is free when the subject would be there and joined
    # to λ0 through such cells (6-connected): the spheroid must not leap over an effective
    # object next to λ0; the other cells of the spheroid are ordinary cells
    flat = np.flatnonzero(ball)
    src_flat = int(np.ravel_multi_index(start, medium.shape))
    offs = np.ascontiguousarray(offsets, np.int64)
    tsc = np.ascontiguousarray(ts, np.float64)
    tec = np.ascontiguousarray(te, np.float64)
    labc = np.ascontiguousarray(lab, np.uint8)
    free = {int(c) for c in flat
            if c == src_flat or occupied_label(offs, tsc, tec, labc, int(c),
                                               t0 + float(dist.flat[c])) == 0}
    strides = (medium.shape[1] * medium.shape[2], medium.shape[2], 1)
    joined = {src_flat}
    todo = [src_flat]
    while todo:
        c = todo.pop()
        idx = np.unravel_index(c, medium.shape)
        for axis in range(3):
            for step in (-1, 1):
                if not 0 <= idx[axis] + step < medium.shape[axis]:
                    continue
                nb = c + step * strides[axis]
                if nb in free and nb not in joined:
                    joined.add(nb)
                    todo.append(nb)
    clear = np.array([int(c) in joined for c in flat], dtype=bool)
    occ_lab = np.zeros(len(flat), np.uint8)
    keep = clear & (occ_lab == 0)
    ball.flat[flat[~keep]] = False
    ib = np.unravel_index(flat[keep], medium.shape)
    pb = tuple(x + 1 for x in ib)
    inner[ib] = _CLAMPED if clamp else _ACTIVE
    u[pb] = 1.0
    g_tau[pb] = 0.0
    pn, pk = state.shape[1], state.shape[2]
    # give up after the time a planar front needs to cross 20 cells of the slower axis
    patience = int(20.0 / max(min(cal.speed_hand, cal.speed_alpha), 1e-3) / cal.dt) + 10
    curve_of = np.zeros(state.shape, np.int32)
    curve_of[1:-1, 1:-1, 1:-1] = curves[0]
    snap_t = np.sort(np.asarray([] if snap_tau is None else snap_tau, np.float64))
    snaps = np.full((len(snap_t), state.size), np.nan)
    steps = _wave_kernel(state.ravel(), u.ravel(), pn * pk, pk, cal.d_hand, cal.d_alpha,
                         cal.dt, A_THRESHOLD, cell_index.ravel(),
                         np.ascontiguousarray(offsets, np.int64),
                         np.ascontiguousarray(ts, np.float64),
                         np.ascontiguousarray(te, np.float64),
                         np.ascontiguousarray(lab, np.uint8),
                         curve_of.ravel(), np.ascontiguousarray(curves[1], np.int64),
                         np.ascontiguousarray(curves[2], np.float64),
                         np.ascontiguousarray(curves[3], np.float64), float(t0),
                         float(t_max), int(max_steps), patience, g_tau.ravel(), out.ravel(),
                         snap_t, snaps)
    snaps_inner = snaps.reshape((len(snap_t),) + state.shape)[:, 1:-1, 1:-1, 1:-1].copy()
    return (g_tau[1:-1, 1:-1, 1:-1].copy(), dist, out[1:-1, 1:-1, 1:-1].copy(), int(steps),
            ball, snaps_inner)


@lru_cache(maxsize=16)
def _planar_calibration(h_hand: float, h_alpha: float, d0: float, dt: float, radius: float
                        ) -> Calibration:
    """Step 1: the diffusion coefficients from the measured planar speeds; a linear τ→s."""
    a = A_THRESHOLD
    fast_hand = h_hand <= h_alpha  # the faster axis in cells per second gets D = d0
    c_fast = planar_speed(d0, dt)
    if c_fast <= 0:
        raise ValueError(f"network: no planar front at D = {d0}, dt = {dt}")
    ratio = min(h_hand, h_alpha) / max(h_hand, h_alpha)  # slow/fast in cells per second
    target = c_fast * ratio
    lo, hi = 1e-4, d0
    for _ in range(30):
        mid = 0.5 * (lo + hi)
        if planar_speed(mid, dt) < target:
            lo = mid
        else:
            hi = mid
    d_slow = 0.5 * (lo + hi)
    c_slow = planar_speed(d_slow, dt)
    if c_slow <= 0 or abs(c_slow / target - 1) > 0.01:
        raise ValueError(f"network: cannot match the speed ratio {ratio:.3g} (the slow axis "
                         f"pins at D = {d_slow:.3g}); refine the lattice along the slow axis")
    d_hand, d_alpha = (d0, d_slow) if fast_hand else (d_slow, d0)
    s_hand, s_alpha = (c_fast, c_slow) if fast_hand else (c_slow, c_fast)
    seconds_per_tau = c_fast * min(h_hand, h_alpha)
    return Calibration(h_hand, h_alpha, d_hand, d_alpha, dt, radius, s_hand, s_alpha,
                       continuum_speed(d_hand, a), continuum_speed(d_alpha, a),
                       seconds_per_tau, np.array([0.0, 1.0]), np.array([0.0, seconds_per_tau]))


def _envelope(g_tau: NDArray[np.float64], dist: NDArray[np.float64], seconds_per_tau: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The least increasing τ→s curve that puts no cell of a calibration run before its
    straight-line metric distance: s(τ) = max{dist(λ) : τ(λ) ≤ τ}, kept at its record points
    (linear interpolation between two records stays above the step function), then extended
    with the planar front's S seconds per τ (beyond the lattice's own arrivals: detours)."""
    m = np.isfinite(g_tau)
    t, d = g_tau[m], dist[m]
    order = np.lexsort((d, t))
    t, d = t[order], np.maximum.accumulate(d[order])
    # one point per τ (the largest distance: the last after the sort), records only
    last = np.concatenate([t[1:] > t[:-1], [True]])
    t, d = t[last], d[last]
    rec = np.concatenate([[True], d[1:] > d[:-1]])
    t, d = t[rec], d[rec]
    if t[0] > 0:
        t, d = np.concatenate([[0.0], t]), np.concatenate([[0.0], d])
    far = 1e9
    return (np.concatenate([t, [t[-1] + far]]),
            np.concatenate([d, [d[-1] + far * seconds_per_tau]]))


@lru_cache(maxsize=16)
def _calibrate_cached(h_hand: float, h_alpha: float, d0: float, dt: float, radius: float,
                      box: int, shape: tuple[int, int, int] | None,
                      start: tuple[int, int, int] | None, medium_bytes: bytes | None
                      ) -> Calibration:
    partial = _planar_calibration(h_hand, h_alpha, d0, dt, radius)
    seconds_per_tau = partial.seconds_per_tau
    # step 2: the same network, with the same spheroid, on the empty medium the maps run on
    # (or an empty box): mental arrival against the straight-line metric distance
    if shape is None or start is None:
        t_box = box * min(h_hand, h_alpha)
        mh = int(np.ceil(t_box / h_hand)) + 1
        ma = int(np.ceil(t_box / h_alpha)) + 1
        shape = (2 * mh + 1, 2 * mh + 1, 2 * ma + 1)
        start = (mh, mh, ma)
    if medium_bytes is None:
        medium = np.ones(shape, bool)
    else:
        medium = np.frombuffer(medium_bytes, np.bool_).reshape(shape).copy()
    lin_tau = np.array([0.0, 1e9])
    lin_sec = np.array([0.0, 1e9 * seconds_per_tau])
    g_tau, dist, _, _, ball, _ = _run(medium, partial, start, 0.0, np.inf, None,
                                      lin_tau, lin_sec, 10**7)
    reach = np.isfinite(g_tau[medium]).mean()
    if medium_bytes is None and reach < 0.9:
        raise ValueError(f"network: the spheroid of radius {radius} cells does not ignite a "
                         "wave (below the critical nucleus)")
    if not np.isfinite(g_tau[medium & ~ball]).any():
        raise ValueError(f"network: the spheroid of radius {radius} cells does not ignite a "
                         "wave (below the critical nucleus)")
    g_cal = np.where(ball, np.nan, g_tau)  # the spheroid's cells get their exact distance
    tau_grid, sec_grid = _envelope(g_cal, dist, seconds_per_tau)
    if medium_bytes is None:
        return dataclasses.replace(partial, tau_grid=tau_grid, sec_grid=sec_grid)
    # on the lattice, one curve per class of cells (wrist plane × hand direction from λ0): the
    # front's speed depends on its direction on the lattice — it runs ahead along the lattice's
    # walls (a Neumann wall flattens it), most near the α limits — so one curve for every cell,
    # held above the metric bound where the front is fastest, put the others late. Measured at
    # r = K = 24 from en garde (median over the straight-line bound; static-target, median
    # |G_wave − G_fast| / G_fast): one curve 6.55 % (9 %); per plane 3.24 % (5.5 %); per plane
    # and 8 sectors 1.33 % (3.95 %); the box's single curve of before: 0.73 % *below* the bound,
    # and 45 % of the cells more than 1 % below it (issue 14, item 2)
    cls = curve_classes(shape, start)
    off, taus, secs = [0], [], []
    for j in range(shape[2] * SECTORS):
        m = cls == j
        tg, sg = ((tau_grid, sec_grid) if not np.isfinite(g_cal[m]).any()
                  else _envelope(np.where(m, g_cal, np.nan), dist, seconds_per_tau))
        taus.append(tg)
        secs.append(sg)
        off.append(off[-1] + len(tg))
    return dataclasses.replace(partial, tau_grid=tau_grid, sec_grid=sec_grid,
                               plane_off=np.array(off, np.int64),
                               plane_tau=np.concatenate(taus), plane_sec=np.concatenate(secs),
                               classes_for=(tuple(shape), tuple(start)))  # type: ignore[arg-type]


def calibrate(h_hand: float, h_alpha: float, *, d0: float = DEFAULT_D0,
              dt: float = DEFAULT_DT, radius: float = DEFAULT_RADIUS, box: int = 24,
              shape: tuple[int, int, int] | None = None,
              start: tuple[int, int, int] | None = None,
              medium: NDArray[np.bool_] | None = None) -> Calibration:
    """Set the network up for a subject whose hand step takes ``h_hand`` s and wrist step
    ``h_alpha`` s (see the module's docstring). Cached: a repeated call costs nothing.

    Args:
        d0: D of the faster axis, cells²/τ (:data:`DEFAULT_D0`).
        dt: Euler step, τ units (stable for dt·(4·D_hand + 2·D_alpha) < 1).
        radius: the spheroid's radius in cells of the faster axis (the critical nucleus at
            D = 1, dt = 0.1 lies between 3 and 4 cells, and scales as sqrt(D)).
        box: the calibration box's half width, cells of the faster axis, centred on λ0.
        shape, start: instead, the calibration box's shape and λ0 in it.
        medium: with ``start``, the calibration runs on this medium itself (the empty feasible
            lattice the maps run on: its walls flatten the front and make it faster than in a
            box, so a box's curve put the network ahead of the subject on the lattice).
    """
    if not (h_hand > 0 and h_alpha > 0):
        raise ValueError(f"spacing: h_hand {h_hand} s and h_alpha {h_alpha} s must be > 0")
    if not dt * (6 * d0 + 0.25) < 1.0:
        raise ValueError(f"dt: {dt} τ is beyond the stability limit for d0 = {d0}")
    med_bytes = None
    if medium is not None:
        med = np.ascontiguousarray(medium, dtype=np.bool_)
        if start is None:
            raise ValueError("start: the calibration on a medium needs λ0")
        if not med[tuple(start)]:
            raise ValueError(f"start: {start} is not a cell of the medium")
        shape = med.shape
        med_bytes = med.tobytes()
    return _calibrate_cached(round(float(h_hand), 15), round(float(h_alpha), 15), float(d0),
                             float(dt), float(radius), int(box),
                             None if shape is None else tuple(int(v) for v in shape),
                             None if start is None else tuple(int(v) for v in start),
                             med_bytes)


def network(medium: NDArray[np.bool_], h_hand: float, h_alpha: float,
            start: tuple[int, int, int], *, t0: float = 0.0, t_max: float = np.inf,
            occupancy: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.uint8]] | None = None,
            calibration: Calibration | None = None, max_steps: int = 200_000
            ) -> tuple[NDArray[np.float64], NDArray[np.uint8], int, Calibration]:
    """Run the network of eq 15 from λ0 = ``start`` and return the map in seconds.

    See :func:`network_states`, which also returns the network's state u at given times."""
    g, out, steps, cal, _ = network_states(medium, h_hand, h_alpha, start, t0=t0, t_max=t_max,
                                           occupancy=occupancy, calibration=calibration,
                                           max_steps=max_steps)
    return g, out, steps, cal


def network_states(medium: NDArray[np.bool_], h_hand: float, h_alpha: float,
                   start: tuple[int, int, int], *, t0: float = 0.0, t_max: float = np.inf,
                   occupancy: tuple[NDArray[np.int64], NDArray[np.float64],
                                    NDArray[np.float64], NDArray[np.uint8]] | None = None,
                   calibration: Calibration | None = None, max_steps: int = 200_000,
                   snapshots_s: tuple[float, ...] = ()
                   ) -> tuple[NDArray[np.float64], NDArray[np.uint8], int, Calibration,
                              NDArray[np.float64]]:
    """Run the network of eq 15 from λ0 = ``start`` and return the map in seconds.

    Args: as :func:`brain.gcm.fast.march`; ``calibration`` defaults to :func:`calibrate` with
        its defaults.

        snapshots_s: times since t0 (s, the whole medium's calibration curve read backwards
            into mental time) at which to keep the network's state u (Figure 3B).

    Returns:
        ``(g, label, steps, calibration, states)``: ``g`` ``(n, n, K)`` seconds since t0 (inf
        where unreached), ``label`` uint8 (0 free, effective-object label, 255 outside), the
        number of Euler steps, and ``states`` ``(len(snapshots_s), n, n, K)``: u at the first
        step at or after each time (in their order; NaN where the run ended before it).
    """
    med = np.ascontiguousarray(medium, dtype=np.bool_)
    if med.ndim != 3:
        raise ValueError(f"medium: expected a 3-D array (n, n, K), got shape {med.shape}")
    a, b, k = (int(v) for v in start)
    if not (0 <= a < med.shape[0] and 0 <= b < med.shape[1] and 0 <= k < med.shape[2]):
        raise ValueError(f"start: {start} is outside the lattice {med.shape}")
    cal = calibration or calibrate(h_hand, h_alpha, medium=med, start=(a, b, k))
    if occupancy is not None and len(occupancy[0]) != med.size + 1:
        raise ValueError(f"occupancy: {len(occupancy[0]) - 1} cells, the lattice has {med.size}")
    snap_tau = np.array([cal.tau_at(float(t)) for t in snapshots_s], float)
    order = np.argsort(snap_tau, kind="stable")
    g_tau, dist, out, steps, ball, snaps = _run(med, cal, (a, b, k), t0, t_max, occupancy,
                                                cal.tau_grid, cal.sec_grid, max_steps,
                                                snap_tau=snap_tau[order],
                                                curves=cal.curves(med.shape, (a, b, k)))
    states = np.empty_like(snaps)
    states[order] = snaps
    g = np.where(np.isfinite(g_tau), cal.to_seconds(np.nan_to_num(g_tau), (a, b, k)), np.inf)
    g[ball] = dist[ball]
    g[g > t_max] = np.inf
    out[g == np.inf] = np.where(out[g == np.inf] == 255, 255, 0)
    out[~med] = 255
    g[~med] = np.inf
    return g, out, steps, cal, states
