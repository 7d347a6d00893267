"""Trajectories from λ0 to a chosen cell of a map (paper section 3.1, Figure 3C–D; SPEC section 8).

1. *Back along the map*: from the target cell, step to the neighbour (26-connectivity) of the
   reached free cells that minimises G(n) + τ(n → current) with G(n) < G(current) — the discrete
   characteristic of the eikonal equation — until λ0.
2. *Smoothed*: string pulling — from each kept waypoint, jump to the farthest later one whose
   straight hand-space segment crosses only reached free cells (and, with an occupancy, cells
   free at the time they are passed).
3. *Time-parametrised*: a waypoint is reached no earlier than the wave reached it and no faster
   than the subject can move: t_{i+1} = max(t_i + τ(w_i → w_{i+1}), G(w_{i+1})), with the metric
   τ of SPEC section 6, so that the hand speed stays ≤ v_max and the wrist speed ≤ ω_max; the
   target is reached at its arrival time G or, if the path is longer than G allows, at the
   earliest feasible time after it.
4. *Unfolded* to joint trajectories (φ, θ, α)(t) by eq 16, sampled every millisecond.

:func:`verify` then replays the limb every millisecond against the scene
(``protocol.scenario.scene_relative_to_shoulder`` — the script's scene as the shoulder sees it,
which with footwork moves — and :func:`brain.contact_kernels.classify_series_compiled`,
:func:`brain.contact.classify` over the samples, compiled, with no tolerance): no contact may
come before the intended one, and every joint must stay within its limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from brain.contact_kernels import classify_series_compiled
from brain.gcm import MapResult, SpeedsLike
from brain.gcm.fast import occupied_label
from brain.handspace.occupancy import LazyScene
from brain.lattice import FREE, LABEL_NAMES, OUTSIDE, Occupancy
from protocol.kinematics import check_joint_limits, forward, inverse
from protocol.scenario import Parries, Scenario, scene_series

SAMPLE_DT = 0.001
"""Sampling step of trajectories and of their verification, s."""
VERIFY_CHUNK = 128
"""Samples classified at once by :func:`verify` (it stops at the chunk of the first contact)."""


@dataclass(frozen=True)
class Trajectory:
    """A subject's motion from λ0 to a target cell.

    Attributes:
        times: ``(n,)`` s since the map's start (scene time ``t0 + times``), every
            :data:`SAMPLE_DT`, ending at ``arrival_s``.
        hand: ``(n, 2)`` hand positions, m.
        alpha: ``(n,)`` wrist angles, rad.
        joints: ``(n, 3)`` joint angles (φ, θ, α), rad, by eq 16.
        t0: scene time of the map's start, s.
        target: the target cell ``(a, b, k)``; ``label`` its label in the map (the intended
            contact: ATTACK, DEFENCE, … or FREE for a plain move).
        map_arrival_s: G(target) in the map; ``arrival_s`` when the trajectory gets there
            (≥ G).
        waypoints: ``(m, 3)`` cells of the smoothed path, λ0 first; ``waypoint_times`` ``(m,)`` s.
    """

    times: NDArray[np.float64]
    hand: NDArray[np.float64]
    alpha: NDArray[np.float64]
    joints: NDArray[np.float64]
    t0: float
    target: tuple[int, int, int]
    label: int
    map_arrival_s: float
    arrival_s: float
    waypoints: NDArray[np.int64]
    waypoint_times: NDArray[np.float64]

    def speeds(self) -> tuple[float, float]:
        """The largest hand speed (m/s) and wrist speed (rad/s) between samples."""
        dt = np.diff(self.times)
        m = dt > 0
        if not m.any():
            return 0.0, 0.0
        hv = np.linalg.norm(np.diff(self.hand, axis=0), axis=1)[m] / dt[m]
        wv = np.abs(np.diff(self.alpha))[m] / dt[m]
        return float(hv.max()), float(wv.max())


@dataclass(frozen=True)
class Verification:
    """The outcome of :func:`verify`.

    Attributes:
        ok: no contact before the intended one and every joint within its limits.
        within_limits: every sample within the joint limits.
        first_contact_s: time (s since the map's start) of the first contact, or None.
        first_contact: its label (name), or None.
        intended_made: the intended contact happened (at the target or before it).
        reason: why not ok, empty when ok.
    """

    ok: bool
    within_limits: bool
    first_contact_s: float | None
    first_contact: str | None
    intended_made: bool
    reason: str


_NEIGHBOURS = np.array([(i, j, k) for i in (-1, 0, 1) for j in (-1, 0, 1) for k in (-1, 0, 1)
                        if (i, j, k) != (0, 0, 0)], dtype=np.int64)


def _metric(result: MapResult, speeds: SpeedsLike, c0: NDArray[np.float64],
            c1: NDArray[np.float64]) -> float:
    """τ (s) of the straight move between two cells (fractional indices allowed)."""
    lat = result.lattice
    dh = np.hypot(c1[0] - c0[0], c1[1] - c0[1]) * lat.cell_m / speeds.hand_m_s
    da = abs(c1[2] - c0[2]) * lat.alpha_step / speeds.wrist_rad_s
    return float(np.hypot(dh, da))


def descend(result: MapResult, target: tuple[int, int, int], speeds: SpeedsLike
            ) -> NDArray[np.int64]:
    """The discrete path from λ0 to ``target`` along the map, ``(m, 3)`` cells, λ0 first."""
    g = result.arrival
    free = (result.label == FREE) & result.reached
    shape = np.array(g.shape)
    cur = np.array(target, dtype=np.int64)
    start = np.array(result.start, dtype=np.int64)
    path = [cur.copy()]
    lat = result.lattice
    wh = lat.cell_m / speeds.hand_m_s
    wa = lat.alpha_step / speeds.wrist_rad_s
    step_cost = np.hypot(np.hypot(_NEIGHBOURS[:, 0], _NEIGHBOURS[:, 1]) * wh,
                         _NEIGHBOURS[:, 2] * wa)
    for _ in range(g.size):
        if (cur == start).all():
            break
        nbs = cur + _NEIGHBOURS
        ok = ((nbs >= 0) & (nbs < shape)).all(axis=1)
        nbs, cost = nbs[ok], step_cost[ok]
        gi = g[nbs[:, 0], nbs[:, 1], nbs[:, 2]]
        usable = free[nbs[:, 0], nbs[:, 1], nbs[:, 2]] | (nbs == start).all(axis=1)
        usable &= gi < g[tuple(cur)]
        if not usable.any():
            # a local dip of G (the network's G is not an exact distance): look two cells
            # away, along a clear straight segment of free cells
            nxt = _wider_descent(result, cur, free, speeds)
            if nxt is None:
                raise ValueError(f"target: no descent from cell {tuple(int(v) for v in cur)} "
                                 f"(G = {g[tuple(cur)]:.4f} s) towards λ0")
            cur = nxt
            path.append(cur.copy())
            continue
        score = np.where(usable, gi + cost, np.inf)
        cur = nbs[int(np.argmin(score))]
        path.append(cur.copy())
    return np.array(path[::-1], dtype=np.int64)


def _wider_descent(result: MapResult, cur: NDArray[np.int64], free: NDArray[np.bool_],
                   speeds: SpeedsLike) -> NDArray[np.int64] | None:
    """The cell within two cells of ``cur`` with the least G + τ among reached free cells of
    smaller G joined to ``cur`` by a clear segment; None if there is none."""
    g = result.arrival
    shape = np.array(g.shape)
    start = np.array(result.start)
    best, best_score = None, np.inf
    here = float(g[tuple(cur)])
    for da in range(-2, 3):
        for db in range(-2, 3):
            for dk in range(-2, 3):
                nb = cur + np.array([da, db, dk])
                if (nb < 0).any() or (nb >= shape).any() or max(abs(da), abs(db), abs(dk)) < 2:
                    continue
                c = tuple(nb)
                if not ((free[c] or (nb == start).all()) and g[c] < here):
                    continue
                score = g[c] + _metric(result, speeds, nb.astype(float), cur.astype(float))
                if score < best_score and _clear(result, None, nb, cur, g[c], here):
                    best, best_score = nb, score
    return best


def _clear(result: MapResult, occupancy: Occupancy | LazyScene | None, c0: NDArray[np.int64],
           c1: NDArray[np.int64], t_a: float, t_b: float) -> bool:
    """Whether the straight segment c0 → c1 (cells) crosses only reached free cells, each free
    in the occupancy at the time it is passed (linear between t_a and t_b, s since t0)."""
    free = (result.label == FREE) & result.reached
    steps = int(2 * np.abs(c1 - c0).max()) + 1
    n, _, nk = result.label.shape
    for s in range(1, steps):
        f = s / steps
        p = c0 + f * (c1 - c0)
        c = np.floor(p + 0.5).astype(np.int64)
        cell = (int(c[0]), int(c[1]), int(c[2]))
        if not free[cell]:
            return False
        if occupancy is not None:
            flat = (cell[0] * n + cell[1]) * nk + cell[2]
            t = result.t0 + t_a + f * (t_b - t_a)
            if isinstance(occupancy, Occupancy):
                if occupied_label(occupancy.offsets, occupancy.t_start, occupancy.t_end,
                                  occupancy.label, flat, t) != 0:
                    return False
            elif occupancy.label_at(flat, t) != 0:  # a lazy scene: the same label
                return False
    return True


def smooth(result: MapResult, path: NDArray[np.int64],
           occupancy: Occupancy | LazyScene | None = None) -> NDArray[np.int64]:
    """String pulling: the fewest waypoints of ``path`` joined by clear straight segments."""
    g = result.arrival
    keep = [0]
    i = 0
    last = len(path) - 1
    while i < last:
        j = last
        while j > i + 1:
            if _clear(result, occupancy, path[i], path[j], float(g[tuple(path[i])]),
                      float(g[tuple(path[j])])):
                break
            j -= 1
        keep.append(j)
        i = j
    return path[keep]


def extract(result: MapResult, target: tuple[int, int, int], speeds: SpeedsLike, *,
            occupancy: Occupancy | LazyScene | None = None,
            sample_dt: float = SAMPLE_DT) -> Trajectory:
    """The trajectory from λ0 to ``target`` (a reached cell, typically of A or D).

    Args:
        result: the map.
        target: cell ``(a, b, k)``.
        speeds: the subject's v_max (m/s) and ω_max (rad/s).
        occupancy: when given (an occupancy or a lazy scene), smoothing also checks that the
            cells a shortcut crosses are free at the time they are passed.
        sample_dt: sampling step, s.
    """
    cell = tuple(int(v) for v in target)
    if len(cell) != 3 or not all(0 <= c < s for c, s in zip(cell, result.arrival.shape,
                                                            strict=True)):
        raise ValueError(f"target: {target} is outside the lattice {result.arrival.shape}")
    t3 = (cell[0], cell[1], cell[2])
    if result.label[t3] == OUTSIDE or not np.isfinite(result.arrival[t3]):
        raise ValueError(f"target: cell {t3} was not reached by the map")
    path = descend(result, t3, speeds)
    way = smooth(result, path, occupancy)
    lat = result.lattice
    g = result.arrival
    times = [0.0]
    for i in range(1, len(way)):
        tau = _metric(result, speeds, way[i - 1].astype(float), way[i].astype(float))
        times.append(max(times[-1] + tau, float(g[tuple(way[i])])))
    wt = np.array(times)
    hands = lat.hand_grid[way[:, 0], way[:, 1]]
    alphas = lat.alphas[way[:, 2]]
    n = int(np.ceil(wt[-1] / sample_dt - 1e-9))
    ts = np.minimum(np.arange(n + 1) * sample_dt, wt[-1])
    if len(wt) == 1:
        hs = np.repeat(hands, len(ts), axis=0)
        al = np.repeat(alphas, len(ts))
    else:
        hs = np.stack([np.interp(ts, wt, hands[:, 0]), np.interp(ts, wt, hands[:, 1])], axis=1)
        al = np.interp(ts, wt, alphas)
    q = inverse(lat.limb, hs, al, check_limits=False, field="trajectory")
    return Trajectory(times=ts, hand=hs, alpha=al, joints=q, t0=result.t0, target=t3,
                      label=int(result.label[t3]), map_arrival_s=float(g[t3]),
                      arrival_s=float(wt[-1]), waypoints=way, waypoint_times=wt)


def verify(trajectory: Trajectory, scenario: Scenario, limb: object = None, *,
           parry_time: Parries = None, intended: int | None = None,
           tol: float | NDArray[np.float64] = 0.0) -> Verification:
    """Replay the trajectory every sample against the scene (continuous-time check).

    Args:
        trajectory: from :func:`extract`.
        scenario: the scene's script; ``limb`` the subject's :class:`protocol.kinematics.Limb`
            (default: the scenario's own).
        parry_time: scene time of the parry, or of each parry, s, for the scene after them
            (``scene_relative_to_shoulder``: with footwork, the objects as the moving
            shoulder sees them).
        intended: the label of the intended contact (default: the target's label).
        tol: contact distance, m (0: exact contact).
    """
    from protocol.kinematics import Limb

    lb = limb if isinstance(limb, Limb) else scenario.limb_model()
    want = trajectory.label if intended is None else int(intended)
    within = True
    try:
        check_joint_limits(lb, trajectory.joints, field="trajectory")
    except ValueError:
        within = False
    pts = forward(lb, trajectory.joints).points()
    first_t: float | None = None
    first_l: int | None = None
    times = trajectory.times
    for lo in range(0, len(times), VERIFY_CHUNK):
        hi = min(lo + VERIFY_CHUNK, len(times))
        # the limb is the shoulder's: the scene as the shoulder sees it (the footwork's)
        scenes = scene_series(scenario, trajectory.t0 + times[lo:hi], parry_time)
        labels, _ = classify_series_compiled(pts[lo:hi], scenes, tol)
        hits = np.flatnonzero(labels != FREE)
        if hits.size:
            i = lo + int(hits[0])
            first_t, first_l = float(times[i]), int(labels[hits[0]])
            break
    made = first_l is not None and first_l == want
    reason = ""
    if not within:
        reason = "a joint leaves its limits"
    elif first_l is not None and first_l != want:
        reason = (f"{LABEL_NAMES[first_l]} contact at {first_t:.3f} s before the intended "
                  f"{LABEL_NAMES.get(want, want)}")
    return Verification(ok=reason == "", within_limits=within, first_contact_s=first_t,
                        first_contact=None if first_l is None else LABEL_NAMES[first_l],
                        intended_made=made, reason=reason)
