"""Generalized cognitive maps (paper section 2.3, eqs 15 and 17–19; SPEC section 7).

A map M = {(λ, G(λ))} (eq 18) holds, for every cell λ of the lattice, the time G(λ) the subject
needs to move its limb from λ0 to λ (s, since the map's start t0), and a label: free, or the
effective object the wave froze there — attack A, defence D (eq 19), hit or block. Two solvers
compute it with the same definitions:

* ``"fast"`` (the default): group marching on the subject's metric (:mod:`brain.gcm.fast`);
* ``"wave"``: the paper's excitable network, eq 15 (:mod:`brain.gcm.wave`).

In both a cell's occupancy is tested at scene time t0 + G(λ) (the fast solver's default;
``compute_map(window=None)`` tests it over the time the front takes to cross the cell, which
no object faster than the wave tunnels through, and ``refine_depth=`` refines the attack and
defence cells a map freezes: :func:`refined_march`, docs/occupancy.md); an occupied cell
becomes an effective object with its label and does not propagate the wave.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from numba import njit
from numpy.typing import NDArray

from brain._numba import NJIT
from brain.gcm import fast, wave
from brain.handspace.occupancy import LazyScene
from brain.lattice import ATTACK, DEFENCE, FREE, OUTSIDE, Lattice, Occupancy
from protocol.kinematics import Limb, forward

SOLVERS = ("fast", "wave")


class SpeedsLike(Protocol):
    """The subject's speeds (``protocol.scenario.Speeds``)."""

    @property
    def hand_m_s(self) -> float: ...

    @property
    def wrist_rad_s(self) -> float: ...


@dataclass(frozen=True)
class Piece:
    """A connected component (26-connectivity) of A or D: one of the paper's "Tetris-like
    pieces".

    Attributes:
        label: ATTACK or DEFENCE.
        size: number of cells.
        t_min, t_max: earliest and latest arrival in the piece, s since the map's start.
        cell: the representative cell ``(a, b, k)``, the piece's earliest arrival.
        hand_m: its hand position, m; ``alpha_rad`` its wrist angle; ``joints_rad`` (φ, θ, α).
    """

    label: int
    size: int
    t_min: float
    t_max: float
    cell: tuple[int, int, int]
    hand_m: tuple[float, float]
    alpha_rad: float
    joints_rad: tuple[float, float, float]

    def as_dict(self) -> dict[str, Any]:
        return {"label": "attack" if self.label == ATTACK else "defence", "size": self.size,
                "t_min_s": self.t_min, "t_max_s": self.t_max, "cell": list(self.cell),
                "hand_m": list(self.hand_m), "alpha_rad": self.alpha_rad,
                "joints_rad": list(self.joints_rad)}


@dataclass(frozen=True, eq=False)
class MapResult:
    """A generalized cognitive map (eqs 17–19).

    Attributes:
        lattice: the lattice Λ it lives on.
        arrival: ``(2r+1, 2r+1, K)`` float64, G(λ) in seconds since ``t0``; NaN where the wave
            never arrived (beyond the horizon, cut off by effective objects) and outside Λ.
        label: ``(2r+1, 2r+1, K)`` uint8: 0 free, 1 attack, 2 defence, 3 hit, 4 block (the
            effective objects Ω), 255 outside Λ. Unreached cells of Λ are 0 with NaN arrival.
        start: λ0, array indices ``(a, b, k)``.
        t0: scene time of the map's start, s.
        horizon: scene time at which the map stops, s.
        solver: ``"fast"`` or ``"wave"``.
        wall_s: wall-clock time of the solver, s.
        pieces: the connected components of A and of D, earliest first.
        info: solver details (the network's calibration, step counts).
        states: for the network with ``snapshots_s``, its state u at those times,
            ``(len(snapshots_s), 2r+1, 2r+1, K)`` (NaN outside Λ or after the run ended).
        states_s: the times of ``states``, s since ``t0``.
    """

    lattice: Lattice
    arrival: NDArray[np.float64]
    label: NDArray[np.uint8]
    start: tuple[int, int, int]
    t0: float
    horizon: float
    solver: str
    wall_s: float
    pieces: list[Piece] = field(default_factory=list)
    info: dict[str, Any] = field(default_factory=dict)
    states: NDArray[np.float64] | None = None
    states_s: tuple[float, ...] = ()

    @property
    def reached(self) -> NDArray[np.bool_]:
        return np.isfinite(self.arrival)

    @property
    def attack(self) -> NDArray[np.bool_]:
        """The set A (eq 19): effective objects where the foil's tip touches the body."""
        return (self.label == ATTACK) & self.reached

    @property
    def defence(self) -> NDArray[np.bool_]:
        """The set D (eq 19): effective objects where the foil meets the opponent's blade."""
        return (self.label == DEFENCE) & self.reached

    @property
    def effective_objects(self) -> NDArray[np.bool_]:
        """Ω: every cell where the wave froze on an occupied cell (A, D, hit and block)."""
        return (self.label != FREE) & (self.label != OUTSIDE) & self.reached

    def summary(self) -> dict[str, Any]:
        lat = self.lattice
        return {
            "solver": self.solver, "r": lat.r, "K": lat.k, "cells": int(lat.feasible.sum()),
            "lattice_cells": lat.size, "reached": int(self.reached.sum()),
            "attack": int(self.attack.sum()), "defence": int(self.defence.sum()),
            "hit": int(((self.label == 3) & self.reached).sum()),
            "block": int(((self.label == 4) & self.reached).sum()),
            "pieces": [p.as_dict() for p in self.pieces], "start": list(self.start),
            "t0_s": self.t0, "horizon_s": self.horizon,
            "max_arrival_s": float(np.nanmax(self.arrival)) if self.reached.any() else None,
            "wall_s": self.wall_s, "info": self.info,
        }


# ------------------------------------------------------------------------------- pieces


@njit(**NJIT)
def _components_kernel(mask: NDArray[np.bool_], out: NDArray[np.int32]) -> int:
    """Label the 26-connected components of ``mask`` (3-D) in ``out`` (1, 2, …; 0 elsewhere)
    by breadth-first search; returns their number."""
    n0, n1, n2 = mask.shape
    queue = np.empty((mask.sum(), 3), np.int64)
    count = 0
    for a in range(n0):
        for b in range(n1):
            for k in range(n2):
                if not mask[a, b, k] or out[a, b, k] != 0:
                    continue
                count += 1
                out[a, b, k] = count
                head = 0
                tail = 1
                queue[0, 0] = a
                queue[0, 1] = b
                queue[0, 2] = k
                while head < tail:
                    x, y, z = queue[head, 0], queue[head, 1], queue[head, 2]
                    head += 1
                    for dx in range(-1, 2):
                        for dy in range(-1, 2):
                            for dz in range(-1, 2):
                                xx, yy, zz = x + dx, y + dy, z + dz
                                if (0 <= xx < n0 and 0 <= yy < n1 and 0 <= zz < n2
                                        and mask[xx, yy, zz] and out[xx, yy, zz] == 0):
                                    out[xx, yy, zz] = count
                                    queue[tail, 0] = xx
                                    queue[tail, 1] = yy
                                    queue[tail, 2] = zz
                                    tail += 1
    return count


def components(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int32], int]:
    """26-connected components of a 3-D mask: ``(labels int32, count)``; 0 is background."""
    m = np.ascontiguousarray(mask, dtype=np.bool_)
    if m.ndim != 3:
        raise ValueError(f"mask: expected a 3-D array, got shape {m.shape}")
    out = np.zeros(m.shape, np.int32)
    count = _components_kernel(m, out)
    return out, int(count)


def find_pieces(lattice: Lattice, arrival: NDArray[np.float64], label: NDArray[np.uint8]
                ) -> list[Piece]:
    """The pieces of A and D with size, time range and the earliest cell's configuration."""
    pieces: list[Piece] = []
    reached = np.isfinite(arrival)
    for lab in (ATTACK, DEFENCE):
        comp, count = components((label == lab) & reached)
        for i in range(1, count + 1):
            cells = np.argwhere(comp == i)
            times = arrival[comp == i]
            first = cells[int(np.argmin(times))]
            a, b, k = (int(v) for v in first)
            hand, alpha = lattice.config(a, b, k)
            q = lattice.joints[a, b, k]
            pieces.append(Piece(label=lab, size=len(cells), t_min=float(times.min()),
                                t_max=float(times.max()), cell=(a, b, k),
                                hand_m=(float(hand[0]), float(hand[1])), alpha_rad=alpha,
                                joints_rad=(float(q[0]), float(q[1]), float(q[2]))))
    pieces.sort(key=lambda p: (p.t_min, p.label))
    return pieces


# ------------------------------------------------------------------------------- solvers


def spacing(lattice: Lattice, speeds: SpeedsLike) -> tuple[float, float]:
    """Seconds per hand step and per wrist step: ``(cell_m / v_max, alpha_step / ω_max)``."""
    v, w = float(speeds.hand_m_s), float(speeds.wrist_rad_s)
    if not (v > 0 and w > 0 and np.isfinite(v) and np.isfinite(w)):
        raise ValueError(f"speeds: hand {v} m/s and wrist {w} rad/s must be positive")
    return lattice.cell_m / v, lattice.alpha_step / w


def compute_map(lattice: Lattice, occupancy: Occupancy | LazyScene, speeds: SpeedsLike,
                start_cell: tuple[int, int, int], *, t0: float = 0.0,
                horizon: float | None = None, solver: str = "fast",
                calibration: wave.Calibration | None = None,
                snapshots_s: tuple[float, ...] = (), order: int = 1,
                window: float | None = 0.0, refine_depth: int = 0) -> MapResult:
    """The GCM from λ0 = ``start_cell`` at scene time ``t0`` (eqs 15, 17–19).

    Args:
        lattice: Λ.
        occupancy: the time-resolved occupancy of Λ's cells (scene seconds), or, for the
            fast solver, the scene it would be computed from
            (:func:`brain.handspace.occupancy.lazy_scene`): the march then labels only the
            cells it reaches, at their arrival — the same map (docs/occupancy.md).
        speeds: the subject's v_max (m/s) and ω_max (rad/s), SPEC section 6.
        start_cell: λ0 as array indices ``(a, b, k)``; must be a feasible cell.
        t0: scene time of the map's start, s.
        horizon: scene time at which the map stops, s; default the occupancy's horizon.
        solver: ``"fast"`` (default) or ``"wave"`` (the network of eq 15).
        calibration: for ``"wave"``, a :class:`brain.gcm.wave.Calibration` to reuse (by
            default the network is calibrated on the empty feasible lattice from λ0: one more
            network run per new λ0, cached).
        snapshots_s: for ``"wave"``, times since t0 (s) at which to keep the network's state
            u (Figure 3B); in ``MapResult.states``.
        order: for ``"fast"``, the upwind update's order (:func:`brain.gcm.fast.march`): 1,
            the default, or 2 (shorter, more accurate detours; docs/solvers.md).
        window: for ``"fast"``, the half-width of the swept occupancy test, s
            (:func:`brain.gcm.fast.march`): None for the crossing time of a cell (no
            tunnelling of objects faster than the wave), 0 (still the default) the instant
            test of arrival (docs/occupancy.md).
        refine_depth: for ``"fast"`` on a lazy scene, levels of subdivision of the attack
            and defence cells the march freezes, over their own windows
            (:func:`refined_march`); 0: the hulls alone.

    Returns:
        :class:`MapResult` with arrival in seconds since t0.
    """
    if solver not in SOLVERS:
        raise ValueError(f"solver: {solver!r} is not one of {', '.join(SOLVERS)}")
    a, b, k = (int(v) for v in start_cell)
    n, _, nk = lattice.shape
    if not (0 <= a < n and 0 <= b < n and 0 <= k < nk):
        raise ValueError(f"start_cell: {start_cell} is outside the lattice {lattice.shape}")
    if not lattice.feasible[a, b, k]:
        raise ValueError(f"start_cell: {start_cell} is not a feasible cell of the lattice "
                         "(outside the reach or beyond a joint limit)")
    lazy = isinstance(occupancy, LazyScene)
    if lazy and solver != "fast":
        raise ValueError(f"occupancy: the {solver!r} solver needs the eager occupancy of the "
                         "whole lattice (brain.handspace.occupancy.occupancy), not a lazy scene")
    cells = (len(occupancy.row_of) if isinstance(occupancy, LazyScene)
             else len(occupancy.offsets) - 1)
    if cells != lattice.size:
        raise ValueError(f"occupancy: {cells} cells, the lattice has {lattice.size}")
    horizon = float(occupancy.horizon if horizon is None else horizon)
    if not horizon > t0:
        raise ValueError(f"horizon: {horizon} s must be after t0 = {t0} s")
    h_hand, h_alpha = spacing(lattice, speeds)
    info: dict[str, Any] = {"h_hand_s": h_hand, "h_alpha_s": h_alpha}
    clock = time.perf_counter()
    if solver != "fast" and (window is None or window != 0):
        raise ValueError(f"window: {window!r}: the swept occupancy test is the fast solver's "
                         "(the network's is not merged, docs/occupancy.md)")
    if refine_depth and not lazy:
        raise ValueError("refine_depth: refining the frozen cells needs a lazy scene "
                         "(brain.handspace.occupancy.lazy_scene); an eager occupancy is "
                         "refined when computed (occupancy(..., refine_depth=))")
    if isinstance(occupancy, LazyScene):
        if refine_depth:
            g, lab, accepted, rounds, refined = refined_march(
                lattice, occupancy, h_hand, h_alpha, (a, b, k), t0=t0, t_max=horizon - t0,
                order=order, window=window, depth=refine_depth)
            info.update(refine_rounds=rounds, refined_cells=refined,
                        refine_capped=rounds >= MAX_REFINE_ROUNDS)
        else:
            g, lab, accepted = fast.march(lattice.feasible, h_hand, h_alpha, (a, b, k),
                                          t0=t0, t_max=horizon - t0, scene=occupancy,
                                          order=order, window=window)
        info["accepted"] = accepted
        info["order"] = order
    elif solver == "fast":
        occ = (occupancy.offsets, occupancy.t_start, occupancy.t_end, occupancy.label)
        g, lab, accepted = fast.march(lattice.feasible, h_hand, h_alpha, (a, b, k), t0=t0,
                                      t_max=horizon - t0, occupancy=occ, order=order,
                                      window=window)
        info["accepted"] = accepted
        info["order"] = order
    else:
        occ = (occupancy.offsets, occupancy.t_start, occupancy.t_end, occupancy.label)
        g, lab, steps, cal, states = wave.network_states(
            lattice.feasible, h_hand, h_alpha, (a, b, k), t0=t0, t_max=horizon - t0,
            occupancy=occ, calibration=calibration, snapshots_s=tuple(snapshots_s))
        info.update(steps=steps, d_hand=cal.d_hand, d_alpha=cal.d_alpha, d0=cal.d0,
                    gamma=cal.gamma, dt=cal.dt, spheroid_cells=cal.radius,
                    front_speed_hand=cal.speed_hand, front_speed_alpha=cal.speed_alpha,
                    continuum_speed_hand=cal.theory_hand,
                    continuum_speed_alpha=cal.theory_alpha,
                    seconds_per_tau=cal.seconds_per_tau,
                    calibration_classes=len(cal.plane_off) - 1 if cal.classes_for else 1,
                    **paper_bias(lattice, speeds))
    wall = time.perf_counter() - clock
    arrival = np.where(np.isfinite(g), g, np.nan)
    label = lab.astype(np.uint8)
    label[~np.isfinite(g) & (label != OUTSIDE)] = FREE
    if solver == "wave" and snapshots_s:
        states[:, ~lattice.feasible] = np.nan
    return MapResult(lattice=lattice, arrival=arrival, label=label, start=(a, b, k), t0=t0,
                     horizon=horizon, solver=solver, wall_s=wall,
                     pieces=find_pieces(lattice, arrival, label), info=info,
                     states=states if solver == "wave" and snapshots_s else None,
                     states_s=tuple(float(t) for t in snapshots_s) if solver == "wave" else ())


MAX_REFINE_ROUNDS = 16
"""Marches of :func:`refined_march` at most; at the cap the cells frozen last keep the hull's
label (conservative). Uncached (one shell a round) the cap was reached at r = K = 32 on
renewed-attack's M1; with the caches and the shells ahead, measured 2 rounds there and 3–10
on its reaction maps (docs/occupancy.md)."""


def refined_march(lattice: Lattice, scene: LazyScene, h_hand: float, h_alpha: float,
                  start: tuple[int, int, int], *, t0: float, t_max: float, order: int = 1,
                  window: float | None = 0.0, depth: int = 1, ball: float | None = None,
                  cache: bool = True
                  ) -> tuple[NDArray[np.float64], NDArray[np.uint8], int, int, int]:
    """The fast march on a lazy scene with the attack and defence cells it freezes refined
    over their own windows (issue 14 B, lazily: only where the front stops).

    A cell the hull labels attack or defence may hold no configuration that touches (the
    hull over-inflates a box, most at the foil's tip and near the straight arm). Each round
    marches, then refines (:func:`brain.handspace.occupancy.refine_windows`, ``depth``
    levels) every frozen attack or defence cell over the window it was tested on, keeping
    the label of each sample in the scene (``LazyScene.refined``); a cell whose window's
    samples are all refined takes the label first in priority over them (``refined`` of
    :func:`brain.gcm.fast.march`) and the march runs again, until no frozen cell needs a
    sample not refined yet. At that fixed point every frozen cell carries the label the eager
    refined occupancy gives it over its window, so the map is the march on
    ``occupancy(..., refine_depth=depth)`` (the source ball's straight moves excepted: they
    keep the hull's labels, conservative). To need few rounds, each round also refines the
    frozen cells :data:`EARLIER_STEPS` before their windows (G only drops round to round)
    and :func:`_prefetch` the shells beyond the refuted cells; that changes the cost, not
    the map. ``cache=False``: the first, uncached version (the tests' reference), one shell
    a round, refining afresh (the same map unless capped).

    Cost (two cores shared with other sessions, load ~4): renewed-attack's M1 at
    r = K = 32 ~7–8 s in a fresh process (2 rounds; most of it the children's geometry,
    kept per lattice after that), 0.2 s again on the same scene, a reaction map on a new
    scene 1–16 s (docs/occupancy.md); 0.16 s unrefined: an option, not the planner's
    default.

    Returns ``(g, label, accepted, rounds, refined)``: :func:`brain.gcm.fast.march`'s, the
    marches made and the cells whose samples were refined (not all kept yet).
    """
    from brain.handspace.occupancy import refine_windows

    w = fast.crossing_half_time(h_hand, h_alpha) if window is None else float(window)
    if not cache:
        return _refined_march_uncached(lattice, scene, h_hand, h_alpha, start, t0=t0,
                                       t_max=t_max, order=order, w=w, depth=depth, ball=ball)
    stats = {"computed": 0}
    rounds = 0
    h_max = max(h_hand, h_alpha)
    csr = scene.refined_csr(depth) if scene.refined.get(depth) else None
    while True:
        g, lab, accepted = fast.march(lattice.feasible, h_hand, h_alpha, start, t0=t0,
                                      t_max=t_max, scene=scene, order=order, window=w,
                                      ball=ball, refined=csr)
        rounds += 1
        gf, lf = g.ravel(), lab.ravel()
        frozen = np.flatnonzero(((lf == ATTACK) | (lf == DEFENCE)) & np.isfinite(gf))
        if not len(frozen):
            break
        t_lo, t_hi = t0 + gf[frozen] - w, t0 + gf[frozen] + w
        before = stats["computed"]
        new = refine_windows(scene, lattice.limb, frozen, t_lo, t_hi, depth, stats=stats)
        if EARLIER_STEPS:
            # G only drops from round to round (a refuted cell lets the front through): keep
            # the labels of the frozen cells some steps earlier too, for their next windows
            refine_windows(scene, lattice.limb, frozen, t_lo - EARLIER_STEPS * h_max, t_hi,
                           depth)
        if stats["computed"] == before or (new == lf[frozen]).all():
            # every frozen cell carries its refined label (or the refinement confirms the
            # hull's everywhere): the march on the refined labels
            break
        if rounds >= MAX_REFINE_ROUNDS:
            # at the cap, the cells found last keep the hull's label: conservative
            break
        opened = frozen[new != lf[frozen]]
        pre, p_lo, p_hi = _prefetch(lattice, gf, opened, t0, w, h_max)
        if len(pre):
            refine_windows(scene, lattice.limb, pre, p_lo, p_hi, depth)
        csr = scene.refined_csr(depth)
    return g, lab, accepted, rounds, stats["computed"]


EARLIER_STEPS = 2.0
"""Steps (of the larger spacing) before a frozen cell's window over which :func:`refined_march`
refines it too: its arrival only drops from round to round."""
PREFETCH_SHELLS = 2
"""Shells of unreached cells beyond the cells a round of :func:`refined_march` refutes that it
refines ahead (:func:`_prefetch`), so that the next march passes them without another round."""


def _prefetch(lattice: Lattice, g: NDArray[np.float64], opened: NDArray[np.int64], t0: float,
              w: float, h: float) -> tuple[NDArray[np.int64], NDArray[np.float64],
                                            NDArray[np.float64]]:
    """The feasible unreached cells within :data:`PREFETCH_SHELLS` (26-neighbour) shells of
    the flat cells ``opened`` (refuted: the front will pass them), and scene-time windows
    their arrivals will likely fall in: [t0 + G − w − h, t0 + G + w + (d + 1)·h], G the
    earliest arrival of an opened cell within d shells, h the larger step, s. A guess that
    only saves rounds: a window it misses is refined when the front gets there."""
    shape = lattice.shape
    src = np.full(shape, np.inf)
    src.ravel()[opened] = g[opened]
    unreached = lattice.feasible & ~np.isfinite(g.reshape(shape))
    cells, lo, hi = [np.zeros(0, np.int64)], [np.zeros(0)], [np.zeros(0)]
    done = np.zeros(shape, dtype=bool)
    cur = src
    for d in range(1, PREFETCH_SHELLS + 1):
        pad = np.pad(cur, 1, constant_values=np.inf)
        nxt = cur.copy()
        for da in (-1, 0, 1):
            for db in (-1, 0, 1):
                for dk in (-1, 0, 1):
                    np.minimum(nxt, pad[1 + da:1 + da + shape[0], 1 + db:1 + db + shape[1],
                                        1 + dk:1 + dk + shape[2]], out=nxt)
        cur = nxt
        pick = unreached & np.isfinite(cur) & ~done
        done |= pick
        flat = np.flatnonzero(pick)
        cells.append(flat)
        lo.append(t0 + cur.ravel()[flat] - w - h)
        hi.append(t0 + cur.ravel()[flat] + w + (d + 1) * h)
    return np.concatenate(cells), np.concatenate(lo), np.concatenate(hi)


def _refined_march_uncached(lattice: Lattice, scene: LazyScene, h_hand: float, h_alpha: float,
                            start: tuple[int, int, int], *, t0: float, t_max: float,
                            order: int, w: float, depth: int, ball: float | None
                            ) -> tuple[NDArray[np.float64], NDArray[np.uint8], int, int, int]:
    """:func:`refined_march` as first written (the reference of the cached one): each round
    refines the frozen cells not refined yet over their own windows, afresh
    (``refine_windows(cache=False)``), one shell a round; a cell so refuted takes its label
    refined over that window when its next window lies within it."""
    from brain.handspace.occupancy import refine_windows

    size = lattice.size
    ov_lo = np.full(size, np.inf)
    ov_hi = np.full(size, -np.inf)
    ov_lab = np.zeros(size, np.uint8)
    refined = 0
    rounds = 0
    while True:
        g, lab, accepted = fast.march(lattice.feasible, h_hand, h_alpha, start, t0=t0,
                                      t_max=t_max, scene=scene, order=order, window=w,
                                      ball=ball,
                                      refuted=(ov_lo, ov_hi, ov_lab) if refined else None)
        rounds += 1
        gf, lf = g.ravel(), lab.ravel()
        t_lo, t_hi = t0 + gf - w, t0 + gf + w
        todo = np.flatnonzero(((lf == ATTACK) | (lf == DEFENCE)) & np.isfinite(gf)
                              & ~((ov_lo <= t_lo) & (t_hi <= ov_hi)))
        if not len(todo) or rounds >= MAX_REFINE_ROUNDS:
            # at the cap, the cells found last keep the hull's label: conservative
            break
        new = refine_windows(scene, lattice.limb, todo, t_lo[todo], t_hi[todo], depth,
                             cache=False)
        refined += len(todo)
        ov_lo[todo], ov_hi[todo], ov_lab[todo] = t_lo[todo], t_hi[todo], new
        if (new == lf[todo]).all():
            break
    return g, lab, accepted, rounds, refined


def paper_bias(lattice: Lattice, speeds: SpeedsLike) -> dict[str, float]:
    """The paper's c and γ0 (eq 13) and its lattice bias γ for a subject (SPEC section 6).

    With hand lengths in forearms (the lattice's unit: the hand disc has radius (1 + ρ)),
    v = v_max / forearm and ω = ω_max: v = c·sqrt(1 − γ0), ω = c·sqrt(γ0), so
    c = sqrt(v² + ω²) and γ0 = ω² / (v² + ω²); the paper's bias is
    γ = γ0 (ρ + 1)² K² / (r² |J|²), |J| the wrist range (rad). The calibrated network's γ
    (D_α / d0, :class:`brain.gcm.wave.Calibration`) comes from the measured front speeds
    instead: the printed formula neither accounts for the discrete front being slower than the
    continuum one nor for the front speed's sqrt(D) (it makes D_α/D_hand proportional to the
    speed ratio, not to its square) — both are reported, side by side."""
    limb = lattice.limb
    v = float(speeds.hand_m_s) / limb.forearm
    w = float(speeds.wrist_rad_s)
    lo, hi = limb.wrist_range
    span = hi - lo
    c = float(np.hypot(v, w))
    gamma0 = w * w / (v * v + w * w)
    gamma_paper = gamma0 * (limb.rho + 1) ** 2 * lattice.k**2 / (lattice.r**2 * span**2)
    # the continuum network's γ for the same subject: speeds in cells per second stand as
    # sqrt(D), so D_α / D_hand = (ω K/|J|)² / (v r/(1 + ρ))²
    ratio = (w * lattice.k / span) ** 2 / (v * lattice.r / (1 + limb.rho)) ** 2
    return {"paper_c": c, "paper_gamma0": gamma0, "paper_gamma_formula": float(gamma_paper),
            "gamma_continuum": float(ratio / (1 + ratio))}


# ------------------------------------------------------------------------------- files


def save_map(result: MapResult, path: str | Path) -> Path:
    """Write the map in the SPEC section 7 ``.npz`` format.

    Arrays ``arrival`` (float32, s, NaN unreached or outside) and ``label`` (uint8); scalars
    ``r``, ``K``, ``rho``, ``forearm_m``, ``alpha_min``, ``alpha_max`` and ``start`` (λ0's array
    indices). Also, so that :func:`load_map` can rebuild the lattice and the pieces:
    ``upper_arm_m``, ``foil_m``, ``limits_rad`` (3, 2), ``t0``, ``horizon`` and ``solver``.
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    lat = result.lattice
    limb = lat.limb
    lo, hi = limb.wrist_range
    with p.open("wb") as fh:
        np.savez_compressed(
            fh, arrival=result.arrival.astype(np.float32), label=result.label.astype(np.uint8),
            r=np.int64(lat.r), K=np.int64(lat.k), rho=np.float64(limb.rho),
            forearm_m=np.float64(limb.forearm), alpha_min=np.float64(lo),
            alpha_max=np.float64(hi), start=np.asarray(result.start, np.int64),
            upper_arm_m=np.float64(limb.upper_arm), foil_m=np.float64(limb.foil),
            limits_rad=limb.limits_array(), t0=np.float64(result.t0),
            horizon=np.float64(result.horizon), solver=np.str_(result.solver))
    return p


def load_map(path: str | Path) -> MapResult:
    """Read a map written by :func:`save_map` (arrival times come back as float32 values)."""
    with np.load(Path(path), allow_pickle=False) as z:
        r, k = int(z["r"]), int(z["K"])
        forearm = float(z["forearm_m"])
        upper = float(z["upper_arm_m"]) if "upper_arm_m" in z else float(z["rho"]) * forearm
        foil = float(z["foil_m"]) if "foil_m" in z else 3.0 * forearm
        if "limits_rad" in z:
            lim = z["limits_rad"]
            limits = tuple((float(lo), float(hi)) for lo, hi in lim)
        else:
            limits = ((-np.pi, np.pi), (0.0, np.pi),
                      (float(z["alpha_min"]), float(z["alpha_max"])))
        limb = Limb(upper, forearm, foil, limits=limits)  # type: ignore[arg-type]
        lattice = Lattice(limb, r=r, k=k)
        arrival = z["arrival"].astype(np.float64)
        label = z["label"].astype(np.uint8)
        start = tuple(int(v) for v in z["start"])
        t0 = float(z["t0"]) if "t0" in z else 0.0
        horizon = float(z["horizon"]) if "horizon" in z else float("nan")
        solver = str(z["solver"]) if "solver" in z else "unknown"
    if arrival.shape != lattice.shape or label.shape != lattice.shape:
        raise ValueError(f"{path}: arrays of shape {arrival.shape}, expected {lattice.shape} "
                         f"for r = {r}, K = {k}")
    return MapResult(lattice=lattice, arrival=arrival, label=label,
                     start=(start[0], start[1], start[2]), t0=t0, horizon=horizon,
                     solver=solver, wall_s=0.0, pieces=find_pieces(lattice, arrival, label))


# ------------------------------------------------------------------------------- scenarios


def start_cell_of(lattice: Lattice, hand: NDArray[np.float64] | tuple[float, float],
                  alpha: float) -> tuple[int, int, int]:
    """λ0: the feasible cell nearest to the configuration (hand m, α rad)."""
    cell = lattice.nearest(hand, alpha)
    if lattice.feasible[cell]:
        return cell
    # the nearest feasible cell, by the lattice's own metric in cells
    idx = np.argwhere(lattice.feasible)
    if len(idx) == 0:
        raise ValueError("lattice: no feasible cell")
    d = ((idx - np.asarray(cell)) ** 2).sum(axis=1)
    a, b, k = (int(v) for v in idx[int(np.argmin(d))])
    return (a, b, k)


def scenario_start(scenario: Any, limb: Limb) -> tuple[NDArray[np.float64], float]:
    """The subject's start configuration of a scenario as (hand m, α rad)."""
    st = scenario.start
    if st.joints_rad is not None:
        pose = forward(limb, np.asarray(st.joints_rad, dtype=float))
        return np.asarray(pose.hand, dtype=float), float(st.joints_rad[2])
    return np.asarray(st.hand_m, dtype=float), float(st.alpha_rad)


def empty_occupancy(lattice: Lattice, horizon: float) -> Occupancy:
    """An occupancy with no object: every cell free until ``horizon`` (s)."""
    return Occupancy(offsets=np.zeros(lattice.size + 1, np.int64), t_start=np.zeros(0),
                     t_end=np.zeros(0), label=np.zeros(0, np.uint8), horizon=float(horizon))


__all__ = ["SOLVERS", "MapResult", "Piece", "components", "compute_map", "empty_occupancy",
           "find_pieces", "load_map", "paper_bias", "save_map", "scenario_start", "spacing",
           "start_cell_of"]
