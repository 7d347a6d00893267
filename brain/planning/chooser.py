"""The chooser: the best executable chain of 1 to 4 motifs (eqs 20–21, 25).

A chain m1 → … → mn is n − 1 parries and an attack (an attack motif ends a chain). Every
candidate is a :class:`Prefix` of parries, *executed*: each parry's leg passed the checks of
:func:`brain.planning.legs.parry_leg`, and its next map starts at the parry's cell where and
when that leg ends, on the exact scene after the parries' contacts. One function,
:func:`first_executable`, chooses among candidates for every length: in order of compound
fitness, the first prefix that executes with an attack of its map that executes, the attacks
tried in :func:`riposte_order` (at most ``max_tries`` of each).

* One motif (a direct attack): the single prefix of no parry, M1 itself.
* Two motifs (the paper's parry–riposte): the candidates are the cells of D1, ranked by their
  evaluation (:mod:`brain.planning.evaluation`) and executed lazily as they are tried
  (:func:`choose_two_step`, which also serves other motivations and attribute queries from the
  same evaluation).
* Three and four: a beam over D1 (:func:`beam_search`). It starts with the ``beam`` best cells
  of D1 whose parry executes and whose re-planned map has defence cells; each prefix is
  extended by one parry per defence piece of its map (the ``beam`` largest pieces; in each, the
  earliest cell, or the next earliest around it when that parry fails), and the ``beam`` best
  extensions by compound fitness, among those with defence cells left, go on.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from brain.fitness import Fitness, Motivation, fitness
from brain.gcm import MapResult
from brain.lattice import DEFENCE
from brain.planning.context import Cell, PlanningContext, SceneLabels
from brain.planning.evaluation import D1Evaluation, attack_lethality, attack_times
from brain.planning.legs import Leg, Rejection, attack_leg, parry_leg
from brain.planning.result import Plan, join

log = logging.getLogger(__name__)

MAX_STEPS = 4
"""The longest chain searched: three parries and an attack."""
DEFAULT_BEAM = 4
"""Prefixes kept per length, and defence pieces extended per prefix."""
DEFAULT_MAX_TRIES = 40
"""Candidates tried per place, and attacks per candidate."""


@dataclass
class Prefix:
    """A prefix of parries, executed: its legs passed the continuous-time check, and its next
    map ``m`` starts where and when the last leg ends, on ``occ``, the scene after the
    parries' contacts."""

    cells: tuple[Cell, ...]
    planned: tuple[float, ...]  # the instant each parry cell is reached in its map, s
    legs: list[Leg]
    parries: tuple[float, ...]  # every parry's contact instant, s (the context's first)
    m: MapResult
    occ: SceneLabels
    attack_times: NDArray[np.float64]  # G over the attack set of m, s since its start
    attack_lethality: NDArray[np.float64]


Found = tuple[int, Prefix | None, Leg | None, tuple[Cell, float, float] | None, list[Rejection]]
"""What :func:`first_executable` returns: the index of the chosen candidate (−1: none), its
prefix, its attack leg, the attack (cell, G s, L) and the rejections met on the way."""


def check_chain_options(steps: int, beam: int = DEFAULT_BEAM) -> None:
    """Raises ValueError naming ``steps`` or ``beam`` when out of range."""
    if not 1 <= steps <= MAX_STEPS:
        raise ValueError(f"steps: {steps}: a chain has 1 to {MAX_STEPS} motifs (parries, "
                         "then an attack)")
    if beam < 1:
        raise ValueError(f"beam: {beam}: keep at least one prefix")


def root(ctx: PlanningContext, m1: MapResult) -> Prefix:
    """The empty prefix: M1 on the first occupancy."""
    return Prefix((), (), [], ctx.parries, m1, ctx.occ1, attack_times(m1),
                  attack_lethality(m1, ctx.occ1, ctx.label_window))


def extend(ctx: PlanningContext, parent: Prefix, cell: Cell) -> Prefix | Rejection:
    """The parent followed by a parry at ``cell`` of its map, executed and re-planned on the
    exact scene after it; a :class:`Rejection` says why not."""
    stage = f"parry {len(parent.cells) + 1}"
    if not parent.m.defence[cell]:
        return Rejection(stage, cell, "map", "not a defence cell of its map")
    leg = parry_leg(ctx, parent.m, cell, parent.occ, parent.parries, stage, ctx.parry_hold_s)
    if isinstance(leg, Rejection):
        return leg
    return extend_with(ctx, parent, cell, leg)


def extend_with(ctx: PlanningContext, parent: Prefix, cell: Cell, leg: Leg,
                span_s: float | None = None) -> Prefix:
    """The parent followed by the parry ``leg`` to ``cell`` (already executed:
    :func:`brain.planning.legs.parry_leg` passed it), re-planned on the exact scene after its
    contact: the second half of :func:`extend`, for a caller that verified the leg first (the
    anytime planner streams it before the map after it is computed). ``span_s``: how far
    the map after it looks (default: the context's span)."""
    tp = leg.contact_time
    assert tp is not None
    parries = parent.parries + (tp,)
    occ = ctx.reaction(parries)
    m = ctx.map_from(cell, occ, leg.end_time, span_s)
    return Prefix(parent.cells + (cell,),
                  parent.planned + (parent.m.t0 + float(parent.m.arrival[cell]),),
                  parent.legs + [leg], parries, m, occ, attack_times(m),
                  attack_lethality(m, occ, ctx.label_window))


def riposte_order(m2: MapResult, lethality: NDArray[np.float64], motivation: Motivation
                  ) -> list[tuple[Cell, float, float]]:
    """The cells of A2, best first: by a_imm (1 − G/max G) + a_let L, earliest on ties.

    Versatility is a property of λ1, not of λ2, so it plays no part here.
    """
    flat = np.flatnonzero(m2.attack.ravel())
    if flat.size == 0:
        return []
    g = m2.arrival.ravel()[flat].astype(np.float64)
    g_max = g.max()
    score = motivation.imminence * (1 - g / g_max if g_max > 0 else np.ones_like(g))
    score = score + motivation.lethality * lethality
    out = []
    for j in np.lexsort((g, -score)):
        a, b, k = np.unravel_index(int(flat[j]), m2.arrival.shape)
        out.append(((int(a), int(b), int(k)), float(g[j]), float(lethality[j])))
    return out


AttackLeg = Callable[[PlanningContext, MapResult, Cell, SceneLabels, tuple[float, ...], str],
                     Leg | Rejection]
"""How a candidate attack is made a leg (:func:`brain.planning.legs.attack_leg`'s
signature)."""


def first_executable(ctx: PlanningContext, order: Sequence[int],
                     prefix_of: Callable[[int], Prefix | Rejection], motivation: Motivation,
                     max_tries: int, *, attack: AttackLeg | None = None,
                     stop: Callable[[], bool] | None = None) -> Found:
    """The one chooser: the first candidate of ``order`` (at most ``max_tries``) whose prefix
    executes (``prefix_of``) with an attack of its map, among the first ``max_tries`` by
    :func:`riposte_order`, whose leg passes the checks (with
    ``ctx.count_speed_refusals`` False, the ripostes refused for a joint's speed do not count
    among the ``max_tries``).

    ``attack``: how an attack becomes a leg (None: :func:`attack_leg`, looked up at the call;
    the live riposte adds a margin). ``stop``: asked before each attack is tried; True ends
    the search with what was refused so far (the live riposte's deadline; default: never)."""
    leg_of = attack_leg if attack is None else attack
    rejected: list[Rejection] = []
    for i in list(order)[:max_tries]:
        p = prefix_of(i)
        if isinstance(p, Rejection):
            rejected.append(p)
            continue
        stage = f"riposte after {p.cells}" if p.cells else "attack"
        tried = 0
        for cell, g, leth in riposte_order(p.m, p.attack_lethality, motivation):
            if tried >= max_tries:
                break
            if stop is not None and stop():
                rejected.append(Rejection("chain", p.cells[-1] if p.cells else ctx.start,
                                          "deadline", f"{p.cells}: the search ran out of time"
                                          f" after {tried} refused"))
                return -1, None, None, None, rejected
            leg = leg_of(ctx, p.m, cell, p.occ, p.parries, stage)
            if isinstance(leg, Rejection):
                rejected.append(leg)
                if ctx.count_speed_refusals or leg.check != "speed":
                    tried += 1
                continue
            return i, p, leg, (cell, g, leth), rejected
        last = p.cells[-1] if p.cells else ctx.start
        rejected.append(Rejection("chain", last, "no-riposte",
                                  f"{p.cells}: no attack of its map passes the checks"))
    return -1, None, None, None, rejected


def _plan(ctx: PlanningContext, motivation: Motivation, steps: int, m1: MapResult,
          evaluation: D1Evaluation | None, level_cells: list[tuple[Cell, ...]],
          level_times: list[tuple[float, ...]], feats: Fitness, compound: NDArray[np.float64],
          attributes: list[str], threshold: float, found: Found, *, require: str = "",
          beam: int = 0, maps: int = 0, rejected_before: Sequence[Rejection] = (),
          timings: dict[str, float] | None = None, max_tries: int = DEFAULT_MAX_TRIES) -> Plan:
    """The :class:`Plan` of a choice: the chosen prefix's legs and its attack, joined."""
    best, prefix, leg, attack, rejected = found
    legs: list[Leg] = []
    joined = None
    if best >= 0 and prefix is not None and leg is not None:
        legs = prefix.legs + [leg]
        hit = leg.contact_time
        assert hit is not None
        joined = join([g.trajectory for g in legs], prefix.parries[len(ctx.parries):], hit)
    return Plan(context=ctx, motivation=motivation, steps=steps, m1=m1, evaluation=evaluation,
                prefixes=level_cells, prefix_times=level_times, features=feats,
                compound=compound, attributes=attributes, threshold=threshold, best=best,
                legs=legs, attack=attack, last_map=None if prefix is None else prefix.m,
                trajectory=joined, beam=beam, maps=maps, require=require, max_tries=max_tries,
                rejected=list(rejected_before) + rejected, timings=dict(timings or {}))


def choose_two_step(evaluation: D1Evaluation, motivation: Motivation, *, require: str = "",
                    max_tries: int = DEFAULT_MAX_TRIES, attack: AttackLeg | None = None
                    ) -> Plan:
    """The two-step chain d1 → a2 for ``motivation`` among the cells of D1 whose attributes
    include every letter of ``require``: parries by compound fitness (eq 25), each executed
    and re-planned on the exact reaction, then ripostes by :func:`riposte_order`
    (``attack``: how a riposte becomes a leg, :func:`first_executable`'s).

    The evaluation's cache serves a later call that would try the same parries in the same
    order with the same riposte weights and ``attack``; and every call reuses the parries
    and ripostes an earlier one executed or refused (a leg depends on its cells, not on the
    query: learning seven queries verified the same pairs up to seven times)."""
    ctx = evaluation.context
    t = time.perf_counter()
    compound = evaluation.compound(motivation)
    allowed = evaluation.allowed(require) if require else None
    feats = evaluation.features
    order = [int(i) for i in np.argsort(-compound, kind="stable")
             if feats.n_attacks[i] > 0 and (allowed is None or allowed[i])]
    # the riposte order depends on the imminence and lethality weights only
    key = (tuple(order[:max_tries]), motivation.imminence, motivation.lethality, attack)
    found = evaluation.choices.get(key)
    if found is None:
        start = root(ctx, evaluation.m1)
        memo = evaluation.legs
        made = memo.get("made in")
        if made is None or made[0] is not ctx or made[1] is not evaluation.m1:
            # legs depend on the context and M1 only: not an evaluation's copy with others
            # (dataclasses.replace shares the dict)
            memo.clear()
            memo["made in"] = (ctx, evaluation.m1)
        leg_of = attack_leg if attack is None else attack

        def prefix(i: int) -> Prefix | Rejection:
            cell = evaluation.cell(i)
            if ("parry", cell) not in memo:
                memo["parry", cell] = extend(ctx, start, cell)
            got: Prefix | Rejection = memo["parry", cell]
            return got

        def riposte(ctx: PlanningContext, m: MapResult, cell: Cell, occ: SceneLabels,
                    parries: tuple[float, ...], stage: str) -> Leg | Rejection:
            # m is a memoized prefix's own map: its identity names the prefix
            key = ("riposte", attack, id(m), cell)
            if key not in memo:
                memo[key] = leg_of(ctx, m, cell, occ, parries, stage)
            got: Leg | Rejection = memo[key]
            return got

        found = first_executable(ctx, order, prefix, motivation, max_tries, attack=riposte)
        evaluation.choices[key] = found
    timings = dict(evaluation.timings)
    timings["choice_s"] = time.perf_counter() - t
    return _plan(ctx, motivation, 2, evaluation.m1, evaluation,
                 [(evaluation.cell(i),) for i in range(len(evaluation.d1))],
                 [(float(v),) for v in evaluation.parry_times], feats, compound,
                 evaluation.attributes, evaluation.threshold, found, require=require,
                 timings=timings, max_tries=max_tries)


def level_features(level: Sequence[Prefix], whole_chain: bool) -> Fitness:
    """Eqs 22–24 over prefixes of one length, from the attack sets of their last maps."""
    return fitness([p.attack_times for p in level], [p.attack_lethality for p in level],
                   parry_times=np.array([p.m.t0 for p in level]) if whole_chain else None)


def direct_attack(ctx: PlanningContext, motivation: Motivation, m1: MapResult | None = None,
                  *, threshold: float, max_tries: int = DEFAULT_MAX_TRIES) -> Plan:
    """A chain of one motif: the attack of M1 that executes first by :func:`riposte_order`."""
    t = time.perf_counter()
    m1 = ctx.first_map() if m1 is None else m1
    level = [root(ctx, m1)]
    timings = dict(ctx.timings)
    timings["first_map_s"] = time.perf_counter() - t
    return _choose_level(ctx, motivation, 1, m1, None, level, False, threshold, max_tries,
                         [], timings)


def _choose_level(ctx: PlanningContext, motivation: Motivation, steps: int, m1: MapResult,
                  evaluation: D1Evaluation | None, level: list[Prefix], whole_chain: bool,
                  threshold: float, max_tries: int, rejected: list[Rejection],
                  timings: dict[str, float], beam: int = 0, maps: int = 0, *,
                  attack: AttackLeg | None = None, stop: Callable[[], bool] | None = None
                  ) -> Plan:
    feats = level_features(level, whole_chain)
    compound = feats.compound(motivation)
    order = [int(i) for i in np.argsort(-compound, kind="stable") if feats.n_attacks[i] > 0]
    if not order:
        why = (f"{len(level)} chains evaluated, none with an attack in its last map" if level
               else "no prefix of parries: the maps have no defence cells to parry again (a "
               "renewed attack needs after_parry.renewal_s)")
        rejected.append(Rejection("chain", ctx.start, "nothing-to-parry" if not level
                                  else "no-riposte", why))
    t = time.perf_counter()
    found = first_executable(ctx, order, lambda i: level[i], motivation, max_tries,
                             attack=attack, stop=stop)
    timings = {**timings, "choice_s": time.perf_counter() - t}
    return _plan(ctx, motivation, steps, m1, evaluation, [p.cells for p in level],
                 [p.planned for p in level], feats, compound, feats.attributes(threshold),
                 threshold, found, beam=beam, maps=maps, rejected_before=rejected,
                 timings=timings, max_tries=max_tries)


def beam_search(evaluation: D1Evaluation, steps: int, motivation: Motivation, *,
                beam: int = DEFAULT_BEAM, max_tries: int = DEFAULT_MAX_TRIES,
                workers: int | None = None) -> Plan:
    """A chain of ``steps`` (3 or 4) motifs by beam search over D1 (the module's
    docstring)."""
    check_chain_options(steps, beam)
    if steps < 3:
        raise ValueError(f"steps: {steps}: the beam searches chains of 3 and 4 motifs")
    ctx = evaluation.context
    whole_chain = evaluation.whole_chain
    rejected: list[Rejection] = []
    start = root(ctx, evaluation.m1)
    t = time.perf_counter()
    ranked = evaluation.compound(motivation)
    d1 = [evaluation.cell(int(i)) for i in np.argsort(-ranked, kind="stable")
          if evaluation.n_defences[i] > 0]
    with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
        level, maps = _first_parries(ctx, start, d1, beam, max_tries, pool, rejected)
        for depth in range(2, steps):
            jobs = [(p, group) for p in level for group in _piece_cells(p.m, beam)]
            found = pool.map(lambda job: _first_passing(ctx, job[0], job[1]), jobs)
            children = []
            for got, why in found:
                rejected.extend(why)
                if got is not None:
                    children.append(got)
            maps += len(children)
            order = np.argsort(-level_features(children, whole_chain).compound(motivation),
                               kind="stable")
            level = [children[i] for i in order]
            if depth < steps - 1:
                level = [p for p in level if p.m.defence.any()][:beam]
    timings = {f"d1_{k}": v for k, v in evaluation.timings.items()}
    timings["beam_s"] = time.perf_counter() - t
    log.info("beam: %d chains of %d motifs, %d more maps", len(level), steps, maps)
    return _choose_level(ctx, motivation, steps, evaluation.m1, evaluation, level, whole_chain,
                         evaluation.threshold, max_tries, rejected, timings, beam=beam, maps=maps)


def _first_parries(ctx: PlanningContext, start: Prefix, cells: list[Cell], beam: int,
                   max_tries: int, pool: ThreadPoolExecutor, rejected: list[Rejection]
                   ) -> tuple[list[Prefix], int]:
    """The first ``beam`` cells of D1, in order, whose parry executes and whose re-planned
    map has parries to make (at most ``max_tries`` tried); and the maps computed."""
    out: list[Prefix] = []
    maps = 0
    todo = cells[:max_tries]
    i = 0
    while len(out) < beam and i < len(todo):
        batch = todo[i:i + beam - len(out)]
        i += len(batch)
        for got in pool.map(lambda c: extend(ctx, start, c), batch):
            if isinstance(got, Rejection):
                rejected.append(got)
                continue
            maps += 1
            if got.m.defence.any():
                out.append(got)
            else:
                rejected.append(Rejection("parry 1", got.cells[0], "nothing-to-parry",
                                          "nothing to parry after it"))
    return out, maps


def _piece_cells(m: MapResult, beam: int, per_piece: int = 3) -> list[list[Cell]]:
    """The candidate parries of a map: for each of its ``beam`` largest defence pieces, the
    piece's earliest cell and the next earliest defence cells around it (within two cells),
    ``per_piece`` in all."""
    pieces = sorted((p for p in m.pieces if p.label == DEFENCE),
                    key=lambda p: (-p.size, p.t_min))[:beam]
    d = np.argwhere(m.defence)
    g = m.arrival[m.defence]
    out = []
    for p in pieces:
        near = np.abs(d - np.asarray(p.cell)).max(axis=1) <= 2
        order = np.argsort(g[near], kind="stable")
        cells = [p.cell] + [(int(a), int(b), int(k)) for a, b, k in d[near][order]
                            if (int(a), int(b), int(k)) != p.cell]
        out.append(cells[:per_piece])
    return out


def _first_passing(ctx: PlanningContext, parent: Prefix, cells: list[Cell]
                   ) -> tuple[Prefix | None, list[Rejection]]:
    """The parent extended by the first of ``cells`` whose parry executes."""
    why: list[Rejection] = []
    for c in cells:
        got = extend(ctx, parent, c)
        if not isinstance(got, Rejection):
            return got, why
        why.append(got)
    return None, why
