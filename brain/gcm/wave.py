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
A cell whose u passes through [0.4, 0.7] while it is occupied (at any
scene time within the front's crossing half-time of that step: the swept test of
:func:`brain.gcm.fast.crossing_half_time`) joins Ω and freezes (q = 0) with its contact
label. The arrival G(λ) is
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

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numba import njit, prange
from numpy.typing import NDArray

from brain._numba import NJIT, NJIT_PARALLEL
from brain.gcm.fast import crossing_half_time, occupied_during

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
                 label: NDArray[np.uint8], tau_grid: NDArray[np.float64],
                 sec_grid: NDArray[np.float64], t0: float, t_max: float, max_steps: int,
                 patience: int, g_tau: NDArray[np.float64], out_label: NDArray[np.uint8],
                 window: float = 0.0) -> int:
    """Explicit Euler steps of eq 15 over the padded lattice until no front remains, no cell
    has arrived or frozen for ``patience`` steps (a front pinned for good, e.g. a source too
    small to ignite), the map's time passes ``t_max`` (s) or ``max_steps``. Fills ``g_tau``
    (mental time of arrival, NaN unreached) and ``out_label``; returns the number of steps.
    A cell's occupancy is tested over [t0 + t − window, t0 + t + window] (t the step's time, s):
    the swept test of :func:`brain.gcm.fast.crossing_half_time`."""
    size = state.size
    # double buffers, swapped every step, so that one parallel pass per step suffices: the
    # next u and the next flux mask are written, the current ones only read
    u_next = u.copy()
    medium = np.zeros(size, np.float64)  # 1 where flux flows: active or clamped cells
    for c in range(size):
        if state[c] == _ACTIVE or state[c] == _CLAMPED:
            medium[c] = 1.0
    medium_next = medium.copy()
    lo, hi = 0.4, 0.7
    steps = 0
    last_event = 0
    for n in range(max_steps):
        tau = (n + 1) * dt
        t_now = np.interp(tau, tau_grid, sec_grid)
        front = 0
        events = 0
        for c in prange(size):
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
            if new >= lo and old <= hi:
                lab = occupied_during(offsets, t_start, t_end, label, cell_index[c],
                                      t0 + t_now - window, t0 + t_now + window)
                if lab != 0:
                    state[c] = _FROZEN
                    out_label[c] = lab
                    g_tau[c] = tau  # the effective object's time: when it froze
                    medium_next[c] = 0.0
                    u_next[c] = old  # frozen at its value, in both buffers
                    events += 1
                    continue
            if np.isnan(g_tau[c]) and new >= 0.5:
                g_tau[c] = (n + (0.5 - old) / (new - old)) * dt
                events += 1
            if new > 0.05 and new < 0.95:
                front += 1
            u_next[c] = new
        # the cells frozen this step leave the flux mask of the next one
        u, u_next = u_next, u
        medium, medium_next = medium_next, medium
        for c in prange(size):
            if medium[c] != medium_next[c]:
                medium_next[c] = medium[c]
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
        tau_grid, sec_grid: the empty-scene arrival curve, mental time → seconds (increasing).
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

    @property
    def d0(self) -> float:
        return self.d_hand + self.d_alpha

    @property
    def gamma(self) -> float:
        """The paper's bias γ (eq 15): the share of diffusion along α."""
        return self.d_alpha / self.d0

    def seconds(self, tau: NDArray[np.float64]) -> NDArray[np.float64]:
        """Mental time τ to seconds of the subject's metric."""
        return np.interp(tau, self.tau_grid, self.sec_grid)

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
         clamp: bool = True, window: float = 0.0) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                      NDArray[np.uint8], int, NDArray[np.bool_]]:
    """One network run; returns (g_tau, exact distance, label, steps, spheroid mask).

    ``clamp=False`` starts from u = 1 on the spheroid without holding it there (a free
    nucleus, which dies below the critical radius), instead of eq 15's clamped source."""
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
            if c == src_flat or occupied_during(offs, tsc, tec, labc, int(c),
                                                t0 + float(dist.flat[c]) - window,
                                                t0 + float(dist.flat[c]) + window) == 0}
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
    steps = _wave_kernel(state.ravel(), u.ravel(), pn * pk, pk, cal.d_hand, cal.d_alpha,
                         cal.dt, A_THRESHOLD, cell_index.ravel(),
                         np.ascontiguousarray(offsets, np.int64),
                         np.ascontiguousarray(ts, np.float64),
                         np.ascontiguousarray(te, np.float64),
                         np.ascontiguousarray(lab, np.uint8), tau_grid, sec_grid, float(t0),
                         float(t_max), int(max_steps), patience, g_tau.ravel(), out.ravel(),
                         float(window))
    return (g_tau[1:-1, 1:-1, 1:-1].copy(), dist, out[1:-1, 1:-1, 1:-1].copy(), int(steps),
            ball)


@lru_cache(maxsize=16)
def _calibrate_cached(h_hand: float, h_alpha: float, d0: float, dt: float, radius: float,
                      box: int, shape: tuple[int, int, int] | None,
                      start: tuple[int, int, int] | None) -> Calibration:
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
    partial = Calibration(h_hand, h_alpha, d_hand, d_alpha, dt, radius, s_hand, s_alpha,
                          continuum_speed(d_hand, a), continuum_speed(d_alpha, a),
                          seconds_per_tau, np.array([0.0, 1.0]),
                          np.array([0.0, seconds_per_tau]))
    # an empty box (convex: the exact metric distance is the straight line) with the spheroid:
    # mental arrival against the exact metric distance
    if shape is None or start is None:
        t_box = box * min(h_hand, h_alpha)
        mh = int(np.ceil(t_box / h_hand)) + 1
        ma = int(np.ceil(t_box / h_alpha)) + 1
        shape = (2 * mh + 1, 2 * mh + 1, 2 * ma + 1)
        start = (mh, mh, ma)
    medium = np.ones(shape, bool)
    lin_tau = np.array([0.0, 1e9])
    lin_sec = np.array([0.0, 1e9 * seconds_per_tau])
    g_tau, dist, _, _, ball = _run(medium, partial, start, 0.0, np.inf, None,
                                   lin_tau, lin_sec, 10**7)
    t_box = float(dist[np.isfinite(g_tau)].max())
    sel = ~ball & (dist <= t_box) & np.isfinite(g_tau)
    if np.isfinite(g_tau).mean() < 0.9:
        raise ValueError(f"network: the spheroid of radius {radius} cells does not ignite a "
                         "wave (below the critical nucleus)")
    d_sel, t_sel = dist[sel], g_tau[sel]
    width = 0.5 * min(h_hand, h_alpha)
    edges = np.arange(partial.radius_s, t_box + width, width)
    idx = np.digitize(d_sel, edges)
    d_tab, t_tab = [partial.radius_s], [0.0]
    for i in range(1, len(edges)):
        m = idx == i
        if m.any():
            d_tab.append(float(d_sel[m].mean()))
            t_tab.append(float(t_sel[m].mean()))
    d_arr = np.array(d_tab)
    t_arr = np.maximum.accumulate(np.array(t_tab))
    # asymptotic extension: τ(d) = d/S + k·ln d + b on the outer half
    outer = d_arr >= 0.5 * t_box
    basis = np.stack([np.log(d_arr[outer]), np.ones(outer.sum())], axis=1)
    coef, *_ = np.linalg.lstsq(basis, t_arr[outer] - d_arr[outer] / seconds_per_tau,
                               rcond=None)
    d_ext = np.linspace(d_arr[-1], 200 * t_box, 400)[1:]
    t_ext = d_ext / seconds_per_tau + coef[0] * np.log(d_ext) + coef[1]
    t_ext += t_arr[-1] - (d_arr[-1] / seconds_per_tau + coef[0] * np.log(d_arr[-1]) + coef[1])
    tau_grid = np.concatenate([t_arr, t_ext])
    sec_grid = np.concatenate([d_arr, d_ext])
    keep = np.concatenate([[True], np.diff(tau_grid) > 1e-12])
    return Calibration(h_hand, h_alpha, d_hand, d_alpha, dt, radius, s_hand, s_alpha,
                       partial.theory_hand, partial.theory_alpha, seconds_per_tau,
                       tau_grid[keep], sec_grid[keep])


def calibrate(h_hand: float, h_alpha: float, *, d0: float = DEFAULT_D0,
              dt: float = DEFAULT_DT, radius: float = DEFAULT_RADIUS, box: int = 24,
              shape: tuple[int, int, int] | None = None,
              start: tuple[int, int, int] | None = None) -> Calibration:
    """Set the network up for a subject whose hand step takes ``h_hand`` s and wrist step
    ``h_alpha`` s (see the module's docstring). Cached: a repeated call costs nothing.

    Args:
        d0: D of the faster axis, cells²/τ (:data:`DEFAULT_D0`).
        dt: Euler step, τ units (stable for dt·(4·D_hand + 2·D_alpha) < 1).
        radius: the spheroid's radius in cells of the faster axis (the critical nucleus at
            D = 1, dt = 0.1 lies between 3 and 4 cells, and scales as sqrt(D)).
        box: the calibration box's half width, cells of the faster axis, centred on λ0.
        shape, start: instead, the calibration box's shape and λ0 in it: the lattice's bounding
            box, so that the front meets the same walls along α and the hand axes as it does
            in the lattice (a front confined between walls is less curved, hence faster, than
            a free spherical one).
    """
    if not (h_hand > 0 and h_alpha > 0):
        raise ValueError(f"spacing: h_hand {h_hand} s and h_alpha {h_alpha} s must be > 0")
    if not dt * (6 * d0 + 0.25) < 1.0:
        raise ValueError(f"dt: {dt} τ is beyond the stability limit for d0 = {d0}")
    return _calibrate_cached(round(float(h_hand), 15), round(float(h_alpha), 15), float(d0),
                             float(dt), float(radius), int(box),
                             None if shape is None else tuple(int(v) for v in shape),
                             None if start is None else tuple(int(v) for v in start))


def network(medium: NDArray[np.bool_], h_hand: float, h_alpha: float,
            start: tuple[int, int, int], *, t0: float = 0.0, t_max: float = np.inf,
            occupancy: tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64],
                             NDArray[np.uint8]] | None = None,
            calibration: Calibration | None = None, max_steps: int = 200_000,
            window: float | None = None
            ) -> tuple[NDArray[np.float64], NDArray[np.uint8], int, Calibration]:
    """Run the network of eq 15 from λ0 = ``start`` and return the map in seconds.

    Args: as :func:`brain.gcm.fast.march` (``window`` too: the swept occupancy test's
        half-width, default :func:`brain.gcm.fast.crossing_half_time`); ``calibration``
        defaults to :func:`calibrate` with its defaults.

    Returns:
        ``(g, label, steps, calibration)``: ``g`` ``(n, n, K)`` seconds since t0 (inf where
        unreached), ``label`` uint8 (0 free, effective-object label, 255 outside), the number of
        Euler steps.
    """
    med = np.ascontiguousarray(medium, dtype=np.bool_)
    if med.ndim != 3:
        raise ValueError(f"medium: expected a 3-D array (n, n, K), got shape {med.shape}")
    a, b, k = (int(v) for v in start)
    if not (0 <= a < med.shape[0] and 0 <= b < med.shape[1] and 0 <= k < med.shape[2]):
        raise ValueError(f"start: {start} is outside the lattice {med.shape}")
    cal = calibration or calibrate(h_hand, h_alpha, shape=med.shape, start=(a, b, k))
    if occupancy is not None and len(occupancy[0]) != med.size + 1:
        raise ValueError(f"occupancy: {len(occupancy[0]) - 1} cells, the lattice has {med.size}")
    if window is None:
        window = crossing_half_time(h_hand, h_alpha)
    if not (window >= 0 and np.isfinite(window)):
        raise ValueError(f"window: {window} s must be a finite time ≥ 0")
    g_tau, dist, out, steps, ball = _run(med, cal, (a, b, k), t0, t_max, occupancy,
                                         cal.tau_grid, cal.sec_grid, max_steps,
                                         window=float(window))
    g = np.where(np.isfinite(g_tau), cal.seconds(np.nan_to_num(g_tau)), np.inf)
    g[ball] = dist[ball]
    g[g > t_max] = np.inf
    out[g == np.inf] = np.where(out[g == np.inf] == 255, 255, 0)
    out[~med] = 255
    g[~med] = np.inf
    return g, out, steps, cal
