"""The evaluation of D1: every parry's second-order map and its features (eqs 22–24).

For each cell λ1 of the defence set D1 of the first map M1, the second-order map M2(λ1) starts
at λ1 at G_λ0(λ1) on the scene after a parry then (the reaction occupancy of
:class:`brain.planning.context.ReactionOccupancies`); its attack set A2(λ1) gives the riposte
times and lethalities from which :func:`brain.fitness.fitness` makes the imminence, lethality
and versatility of λ1. :class:`D1Evaluation` holds them, with what a later choice needs (its
cache of choices, keyed by what a choice depends on); the compound fitness of eq 25 is
:meth:`D1Evaluation.compound` for any motivation, without recomputing a map.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from brain.fitness import ATTRIBUTE_THRESHOLD, Fitness, Motivation, fitness
from brain.gcm import MapResult, SpeedsLike, compute_map, fast, spacing
from brain.handspace.occupancy import LazyScene
from brain.lattice import ATTACK, DEFENCE, Lattice
from brain.planning.context import Cell, PlanningContext, SceneLabels, label_window

log = logging.getLogger(__name__)


@numba.njit(cache=True, nogil=True)
def _interval_values(offsets: NDArray[np.int64], t_start: NDArray[np.float64],
                     t_end: NDArray[np.float64], values: NDArray[np.float64],
                     cells: NDArray[np.int64], times: NDArray[np.float64]
                     ) -> NDArray[np.float64]:  # pragma: no cover - compiled
    out = np.full(cells.shape[0], np.nan)
    for i in range(cells.shape[0]):
        c = cells[i]
        for m in range(offsets[c], offsets[c + 1]):
            if t_start[m] <= times[i] <= t_end[m]:
                out[i] = values[m]
                break
    return out


def attack_lethality(m: MapResult, occ: SceneLabels, window: float = 0.0
                     ) -> NDArray[np.float64]:
    """L(λ2) (eq 23's operator) of every attack cell of a map, in the order of
    ``np.flatnonzero(m.attack)``: the lethality of the occupancy interval the cell was met in
    (``window``: the half-width of the map's swept test, s,
    :func:`brain.planning.context.label_window`)."""
    flat = np.flatnonzero(m.attack.ravel())
    return lethality_at(occ, flat, m.t0 + m.arrival.ravel()[flat].astype(np.float64), window)


WINDOW_STEPS = 8
"""Times tried on each side of a cell's arrival within its window, for its lethality
(:func:`lethality_at`); the windows are ~30 ms and the scene's samples ~10 ms apart."""


def lethality_at(occ: SceneLabels, flat: NDArray[np.intp], times: NDArray[np.float64],
                 window: float = 0.0) -> NDArray[np.float64]:
    """The lethality of the occupancy interval that flat cell ``flat[i]`` is in at scene time
    ``times[i]`` (0 where none); of a lazy scene, the same value labelled on demand.

    With ``window`` > 0 (a swept map, which labelled the cell attack if it was occupied
    anywhere in ``[t − window, t + window]``), a cell in no attack interval at ``t`` itself
    takes that of the attack interval nearest to ``t`` within its window: before, such
    cells had L = 0 (3 of the 258 attack cells of parry-riposte's swept M1; over the D1 of
    dangerous-ripostes, 4 motifs IL and 7 ILV, against 78 and 120 with the window), and the
    demo's riposte, planned "lethality 0.00", hit at 0.84."""
    out = _lethality_now(occ, flat, times)
    if window > 0.0 and flat.size:
        miss = np.flatnonzero(np.isnan(out))
        for k in range(1, WINDOW_STEPS + 1):
            if miss.size == 0:
                break
            d = window * k / WINDOW_STEPS
            for shift in (-d, d):
                if miss.size == 0:
                    break
                got = _lethality_now(occ, flat[miss], times[miss] + shift)
                hit = np.isfinite(got)
                out[miss[hit]] = got[hit]
                miss = miss[~hit]
    return np.nan_to_num(out, nan=0.0)


def _lethality_now(occ: SceneLabels, flat: NDArray[np.intp], times: NDArray[np.float64]
                   ) -> NDArray[np.float64]:
    """:func:`lethality_at` at the instants themselves, NaN where no attack interval holds."""
    if flat.size == 0:
        return np.zeros(0)
    if isinstance(occ, LazyScene):
        return occ.lethality_at(flat.astype(np.int64), times)
    if occ.lethality.size == 0:
        return np.full(len(flat), np.nan)
    return _interval_values(occ.offsets, occ.t_start, occ.t_end, occ.lethality,
                            flat.astype(np.int64), np.ascontiguousarray(times))


def attack_times(m: MapResult) -> NDArray[np.float64]:
    """G over the attack set of a map, s since its start, in ``np.flatnonzero`` order."""
    return m.arrival.ravel()[np.flatnonzero(m.attack.ravel())].astype(np.float64)


def second_map_features(lat: Lattice, occ: SceneLabels, speeds: SpeedsLike, cell: Cell,
                        t0: float, horizon: float, solver: str = "fast",
                        window: float | None = 0.0, order: int = 1
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """What eqs 22–24 need of a second-order map: ``(G over A (s since t0), L over A, |D|)``,
    A in the order of ``np.flatnonzero``. With the fast solver the march is run alone (no
    pieces, no map object): the same numbers as :func:`brain.gcm.compute_map` gives
    (``window``: its swept occupancy test; ``order``: its upwind update)."""
    if solver != "fast":
        m = compute_map(lat, occ, speeds, cell, t0=t0, horizon=horizon, solver=solver)
        return attack_times(m), attack_lethality(m, occ), int(m.defence.sum())
    h_hand, h_alpha = spacing(lat, speeds)
    if isinstance(occ, LazyScene):
        g, lab, _ = fast.march(lat.feasible, h_hand, h_alpha, cell, t0=t0, t_max=horizon - t0,
                               scene=occ, window=window, order=order)
    else:
        g, lab, _ = fast.march(lat.feasible, h_hand, h_alpha, cell, t0=t0, t_max=horizon - t0,
                               occupancy=(occ.offsets, occ.t_start, occ.t_end, occ.label),
                               window=window, order=order)
    g, lab = g.ravel(), lab.ravel()
    reached = np.isfinite(g)
    flat = np.flatnonzero((lab == ATTACK) & reached)
    n_defences = int(np.count_nonzero((lab == DEFENCE) & reached))
    return (g[flat], lethality_at(occ, flat, t0 + g[flat], label_window(lat, speeds, window)),
            n_defences)


@dataclass
class D1Evaluation:
    """Every cell λ1 of D1 (or the sample asked for) with its features.

    Attributes:
        context: the planning context the maps ran in.
        m1: the first map M1 from λ0.
        d1: ``(n, 3)`` cells λ1; parry_times ``(n,)`` G_λ0(λ1), s (scene time).
        features: eqs 22–24 per λ1; attributes "I", "LV", … per λ1 at ``threshold``.
        n_defences: ``(n,)`` |D2(λ1)|: the defence cells of each second-order map.
        whole_chain: imminence from G_λ0(λ1) + T(λ1) instead of T(λ1) alone.
        reaction_occupancies: reaction occupancies computed for the second-order maps (of
            a first parry; after earlier parries, one per distinct instant).
        timings: seconds per stage.
        choices: the chooser's cache (see :func:`brain.planning.chooser.choose_two_step`).
        legs: its cache of executed parries and ripostes, shared by every query.
    """

    context: PlanningContext
    m1: MapResult
    d1: NDArray[np.int64]
    parry_times: NDArray[np.float64]
    features: Fitness
    attributes: list[str]
    threshold: float
    n_defences: NDArray[np.int64]
    whole_chain: bool
    reaction_occupancies: int
    timings: dict[str, float] = field(default_factory=dict)
    choices: dict[Any, Any] = field(default_factory=dict, repr=False)
    legs: dict[Any, Any] = field(default_factory=dict, repr=False)

    def compound(self, motivation: Motivation) -> NDArray[np.float64]:
        """Eq 25 per λ1 for ``motivation``."""
        return self.features.compound(motivation)

    def cell(self, i: int) -> Cell:
        return (int(self.d1[i, 0]), int(self.d1[i, 1]), int(self.d1[i, 2]))

    @property
    def lattice(self) -> Lattice:
        return self.context.lattice

    # the figures of D1 (brain.plots) draw an evaluation as a plan that chose nothing
    best = -1
    m2_best = None
    riposte = None

    def maxima(self) -> dict[str, Cell]:
        """The cell of D1 where each feature peaks (the paper: they peak in different
        places)."""
        out = {}
        for name in ("imminence", "lethality", "versatility"):
            i = int(np.argmax(getattr(self.features, name)))
            out[name] = self.cell(i)
        return out

    def allowed(self, require: str) -> NDArray[np.bool_]:
        """Which λ1 have every attribute letter of ``require`` (e.g. "IL")."""
        return np.array([set(require) <= set(a) for a in self.attributes], dtype=bool)


def evaluate_d1(ctx: PlanningContext, m1: MapResult | None = None, *,
                sample: int | None = None, seed: int = 0, whole_chain: bool = False,
                threshold: float = ATTRIBUTE_THRESHOLD, workers: int | None = None,
                progress: Callable[[int, int], None] | None = None) -> D1Evaluation:
    """Evaluate every cell of D1 of the first map (section 3.3; see the module's docstring).

    Args:
        ctx: the planning context.
        m1: the first map, when already computed (default: :meth:`PlanningContext.first_map`).
        sample: evaluate only this many cells of D1 (seeded random sample); None: all of them.
        whole_chain: imminence from G_λ0(λ1) + T(λ1) instead of T(λ1) alone.
        threshold: of the semantic attributes.
        workers: threads for the second-order maps (default: all cores).
        progress: called as ``progress(done, total)`` after each second-order map.
    """
    timings = dict(ctx.timings)
    t_all = t = time.perf_counter()
    if m1 is None:
        m1 = ctx.first_map()
    timings["first_map_s"] = time.perf_counter() - t
    d1 = np.argwhere(m1.defence)
    if sample is not None and sample < len(d1):
        rng = np.random.default_rng(seed)
        d1 = d1[np.sort(rng.choice(len(d1), size=sample, replace=False))]
    t1 = m1.t0 + m1.arrival[tuple(d1.T)].astype(np.float64) if len(d1) else np.zeros(0)

    t = time.perf_counter()
    reactions = ctx.reactions
    # after parries that happened before the first map, each instant's scene is computed
    # exactly (the shifts and bins of ReactionOccupancies are for a first parry)
    after_earlier: dict[float, SceneLabels] = {}
    if not ctx.parries:
        reactions.expect(t1.tolist())  # "auto" labels: eager where many maps share a scene
    for tp in sorted(set(t1.tolist())):
        if ctx.parries:
            after_earlier[tp] = ctx.reaction(ctx.parries + (tp,))
        else:
            reactions.at(tp)  # fill the cache before the threads start
    # lazily, only the scenes after the parries are sampled here (labels: in the maps)
    stage = ("reaction_scenes_s" if (ctx.labels if ctx.parries else reactions.labels) == "lazy"
             else "reaction_occupancy_s")
    if not ctx.parries and reactions.labels == "auto":
        stage = "reaction_labels_s"  # eager occupancies and lazy scenes, by their use
    timings[stage] = time.perf_counter() - t

    lat, speeds, span, solver = ctx.lattice, ctx.scenario.speeds, ctx.span_s, ctx.solver

    def second(i: int) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        cell = (int(d1[i, 0]), int(d1[i, 1]), int(d1[i, 2]))
        tp = float(t1[i])
        occ = after_earlier[tp] if ctx.parries else reactions.at(tp)[0]
        return second_map_features(lat, occ, speeds, cell, tp, tp + span, solver,
                                   ctx.window, ctx.order)

    t = time.perf_counter()
    n = len(d1)
    times: list[NDArray[np.float64]] = [np.zeros(0)] * n
    lethal: list[NDArray[np.float64]] = [np.zeros(0)] * n
    n_defences = np.zeros(n, dtype=np.int64)
    log.info("evaluating %d cells of D1 (%s solver)", n, solver)
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        for done, (i, (g, leth, nd)) in enumerate(
            zip(range(n), pool.map(second, range(n)), strict=True), start=1
        ):
            times[i], lethal[i], n_defences[i] = g, leth, nd
            if progress is not None:
                progress(done, n)
    timings["second_maps_s"] = time.perf_counter() - t
    timings["per_second_map_s"] = timings["second_maps_s"] / max(n, 1)
    feats = fitness(times, lethal, parry_times=t1 if whole_chain else None)
    # the evaluation's own wall time, with the context's first occupancy
    timings["total_s"] = (timings.get("first_occupancy_s", timings.get("first_scene_s", 0.0))
                          + time.perf_counter() - t_all)
    return D1Evaluation(context=ctx, m1=m1, d1=d1, parry_times=t1, features=feats,
                        attributes=feats.attributes(threshold), threshold=threshold,
                        n_defences=n_defences, whole_chain=whole_chain,
                        reaction_occupancies=reactions.computed + len(after_earlier),
                        timings=timings)
