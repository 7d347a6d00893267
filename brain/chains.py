"""Chains of one to four motifs, by beam search over the compound fitness (eqs 20–21, 25).

A chain m1 → … → mn is n − 1 parries and an attack (an attack motif ends a chain): the paper's
two-step parry–riposte is n = 2, a direct attack n = 1, and when the opponent attacks again
after a parry (``after_parry.renewal_s``) the subject can parry two or three times before its
riposte (d1 → d2 → a3, d1 → d2 → d3 → a4).

Every prefix P = (λ1, …, λk) of parries has its map M_{k+1}(P): from λk, at the instant it is
reached, on the scene after the k parries. Its attack set A_{k+1}(P) gives P the features of
eqs 22–24 exactly as A2(λ1) gives them to λ1 — the earliest attack T(P) (or the whole chain's
time, ``whole_chain``), the mean lethality over A_{k+1}(P) and its size, normalised over the
prefixes of the same length — and the compound fitness of eq 25 for a motivation. A chain of n
motifs is its prefix of n − 1 parries and an attack in that prefix's map, the best by
:func:`brain.strategy.riposte_order`.

Search. Length 1 is the single map M1. Prefixes of one parry are every cell of D1
(:func:`brain.strategy.parry_riposte`, as in the two-step strategy). Longer prefixes come by
beam search: the ``beam`` best prefixes of one length, by compound fitness, among those whose
map has defence cells, are each extended by one parry per defence piece of their map (the
piece's earliest cell: the pruning by pieces), at most ``beam`` pieces each, largest first;
every extension's map is computed.

Choice. Chains are tried best first; each is re-planned leg by leg on the exact scene (a
parry's instant is its leg's first contact; the next map starts where the leg ends) and
verified in continuous time, as :func:`brain.strategy.parry_riposte` does for two motifs; an
intermediate parry must still be a defence cell of its re-planned map. The first chain whose
every leg passes is chosen.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from brain.fitness import ATTRIBUTE_THRESHOLD, PRESETS, Fitness, Motivation, fitness
from brain.gcm import MapResult, Piece, compute_map
from brain.handspace import occupancy
from brain.lattice import ATTACK, DEFENCE, Lattice, Occupancy
from brain.strategy import (
    REACTION_START_S,
    Cell,
    JointTrajectory,
    Leg,
    ParryRiposte,
    _leg,
    _touches_after,
    attack_lethality,
    join,
    parry_riposte,
    riposte_order,
    start_cell,
)
from protocol.scenario import Scenario

MAX_STEPS = 4
"""The longest chain searched: three parries and an attack."""
DEFAULT_BEAM = 4
"""Prefixes kept per length, and defence pieces extended per prefix."""


@dataclass
class _Prefix:
    """A prefix of parries with its map's attack set (see the module docstring)."""

    cells: tuple[Cell, ...]
    times: tuple[float, ...]  # planned instant of each parry (the cell's arrival), s
    attack_times: NDArray[np.float64]  # G over the attack set of its map, s since its start
    attack_lethality: NDArray[np.float64]
    m: MapResult | None = None


@dataclass
class ChainPlan:
    """The chain of ``steps`` motifs chosen by beam search.

    Attributes:
        steps: motifs per chain (parries + 1).
        first: the evaluation of D1 the search started from (None for a direct attack).
        m1: the first map M1 from λ0.
        prefixes: the cells of each evaluated prefix of ``steps − 1`` parries (one empty
            prefix for a direct attack); ``prefix_times`` their planned parry instants, s.
        features: eqs 22–24 per prefix; ``compound`` eq 25; ``attributes`` "I", "LV", ….
        best: index into ``prefixes`` of the chosen chain; −1 when none could be executed.
        legs: the chosen chain's legs (its parries, then its attack) with their checks.
        attack: the chosen attack cell, its time in its map (s) and its lethality.
        trajectory: the legs joined into one executable motion, or None.
        maps: second- and higher-order maps computed by the search (beyond ``first``).
    """

    scenario: Scenario
    lattice: Lattice
    motivation: Motivation
    steps: int
    beam: int
    threshold: float
    first: ParryRiposte | None
    m1: MapResult
    prefixes: list[tuple[Cell, ...]]
    prefix_times: list[tuple[float, ...]]
    features: Fitness
    compound: NDArray[np.float64]
    attributes: list[str]
    best: int
    legs: list[Leg]
    attack: tuple[Cell, float, float] | None
    trajectory: JointTrajectory | None
    maps: int
    rejected: list[str] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    def chosen(self) -> dict[str, object]:
        """The chosen chain as plain data (for JSON)."""
        if self.best < 0 or self.trajectory is None or self.attack is None:
            return {"motifs": [], "fitness": 0.0, "steps": self.steps}
        i = self.best
        motifs: list[dict[str, object]] = []
        for k, cell in enumerate(self.prefixes[i]):
            motifs.append({"kind": "defence", "cell": list(cell),
                           "time_s": float(self.prefix_times[i][k]),
                           "contact_s": self.trajectory.parry_times_s[k]})
        feats = {"imminence": float(self.features.imminence[i]),
                 "lethality": float(self.features.lethality[i]),
                 "versatility": float(self.features.versatility[i]),
                 "attributes": self.attributes[i]}
        if motifs:  # the features are those of the last parry, as in the two-step chain
            motifs[-1].update(feats)
        cell, g, leth = self.attack
        last = self.legs[-1].trajectory
        motifs.append({"kind": "attack", "cell": list(cell), "time_s": float(last.t0 + g),
                       "contact_s": self.trajectory.hit_time_s, "riposte_time_s": float(g),
                       "lethality": float(leth)})
        return {"steps": self.steps, "motifs": motifs, "fitness": float(self.compound[i]),
                "features": feats,
                "motivation": {"imminence": self.motivation.imminence,
                               "lethality": self.motivation.lethality,
                               "versatility": self.motivation.versatility}}


def reaction_occupancy(scenario: Scenario, lattice: Lattice, parries: tuple[float, ...],
                       span: float) -> Occupancy:
    """The occupancy after the parries, from just after the last of them (see
    :data:`brain.strategy.REACTION_START_S`) for ``span`` s."""
    tp = parries[-1]
    return occupancy(scenario, lattice, parry_time=parries, t_from=tp + REACTION_START_S,
                     horizon=tp + span)


def _evaluate(scenario: Scenario, lat: Lattice, cells: tuple[Cell, ...],
              times: tuple[float, ...], solver: str) -> _Prefix:
    """A prefix's map from its last parry, planned at that cell's arrival instant."""
    span = scenario.horizon_s
    occ = reaction_occupancy(scenario, lat, times, span)
    m = compute_map(lat, occ, scenario.speeds, cells[-1], t0=times[-1],
                    horizon=times[-1] + span, solver=solver)
    g = m.arrival.ravel()[np.flatnonzero(m.attack.ravel())].astype(np.float64)
    return _Prefix(cells, times, g, attack_lethality(m, occ), m)


def _features(level: list[_Prefix], whole_chain: bool) -> Fitness:
    return fitness([p.attack_times for p in level], [p.attack_lethality for p in level],
                   parry_times=np.array([p.times[-1] if p.times else 0.0 for p in level])
                   if whole_chain else None)


def beam_chains(
    scenario: Scenario,
    steps: int,
    *,
    lattice: Lattice | None = None,
    motivation: Motivation = PRESETS["opening"],
    beam: int = DEFAULT_BEAM,
    solver: str = "fast",
    sample: int | None = None,
    whole_chain: bool = False,
    threshold: float = ATTRIBUTE_THRESHOLD,
    workers: int | None = None,
    progress: Callable[[int, int], None] | None = None,
    max_tries: int = 40,
    joint_speed_limits: tuple[float, float, float] | None = None,
) -> ChainPlan:
    """The best executable chain of ``steps`` motifs (see the module docstring).

    Args:
        steps: 1 (a direct attack) to :data:`MAX_STEPS`; 2 is the two-step parry–riposte.
        beam: prefixes kept per length, and defence pieces extended per prefix.
        Others: as :func:`brain.strategy.parry_riposte` (``sample`` and ``progress`` apply
            to its evaluation of D1).
    """
    if not 1 <= steps <= MAX_STEPS:
        raise ValueError(f"steps: {steps}: a chain has 1 to {MAX_STEPS} motifs (parries, "
                         "then an attack)")
    if beam < 1:
        raise ValueError(f"beam: {beam}: keep at least one prefix")
    timings: dict[str, float] = {}
    t_all = time.perf_counter()
    lat = lattice or Lattice(scenario.limb_model(), scenario.lattice.r, scenario.lattice.k)
    span = scenario.horizon_s
    limits = None if joint_speed_limits is None else np.asarray(joint_speed_limits, float)
    first: ParryRiposte | None = None
    maps = 0
    if steps == 1:
        t = time.perf_counter()
        occ1 = occupancy(scenario, lat, horizon=span)
        m1 = compute_map(lat, occ1, scenario.speeds, start_cell(scenario, lat), t0=0.0,
                         horizon=span, solver=solver)
        g = m1.arrival.ravel()[np.flatnonzero(m1.attack.ravel())].astype(np.float64)
        level = [_Prefix((), (), g, attack_lethality(m1, occ1), m1)]
        timings["first_map_s"] = time.perf_counter() - t
    else:
        first = parry_riposte(scenario, lattice=lat, motivation=motivation, solver=solver,
                              sample=sample, whole_chain=whole_chain, threshold=threshold,
                              workers=workers, progress=progress, max_tries=max_tries,
                              joint_speed_limits=joint_speed_limits, choose=steps == 2)
        timings.update({f"d1_{k}": v for k, v in first.timings.items()})
        m1 = first.m1
        assert first._occ1 is not None
        occ1 = first._occ1
        if steps == 2:
            return _from_parry_riposte(first, beam)
        order = np.argsort(-first.compound, kind="stable")
        level = [_Prefix(((int(first.d1[i, 0]), int(first.d1[i, 1]), int(first.d1[i, 2])),),
                         (float(first.parry_times[i]),), np.zeros(0), np.zeros(0))
                 for i in order if first.n_defences[i] > 0]
        t = time.perf_counter()
        with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            for _depth in range(2, steps):
                parents, computed = _parents(scenario, lat, level, beam, solver, pool)
                maps += computed
                children = [(p.cells + (pc.cell,), p.times + (p.m.t0 + float(p.m.arrival[
                    pc.cell]),)) for p in parents for pc in _defence_pieces(p.m, beam)
                            if p.m is not None]
                level = list(pool.map(lambda c: _evaluate(scenario, lat, c[0], c[1], solver),
                                      children))
                maps += len(level)
                feats = _features(level, whole_chain)
                order = np.argsort(-feats.compound(motivation), kind="stable")
                level = [level[i] for i in order]
        timings["beam_s"] = time.perf_counter() - t
    feats = _features(level, whole_chain)
    compound = feats.compound(motivation)
    t = time.perf_counter()
    chosen = _choose(scenario, lat, level, compound, feats, motivation, solver, max_tries,
                     limits, m1, occ1)
    timings["choice_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    best, legs, attack, joined, rejected = chosen
    return ChainPlan(scenario=scenario, lattice=lat, motivation=motivation, steps=steps,
                     beam=beam, threshold=threshold, first=first, m1=m1,
                     prefixes=[p.cells for p in level], prefix_times=[p.times for p in level],
                     features=feats, compound=compound, attributes=feats.attributes(threshold),
                     best=best, legs=legs, attack=attack, trajectory=joined, maps=maps,
                     rejected=rejected, timings=timings)


def _parents(scenario: Scenario, lat: Lattice, level: list[_Prefix], beam: int, solver: str,
             pool: ThreadPoolExecutor) -> tuple[list[_Prefix], int]:
    """The ``beam`` best prefixes of ``level`` (already in order) whose map has defence
    cells, their maps computed where missing (a few at a time, in order), and the number of
    maps computed."""
    out: list[_Prefix] = []
    computed = 0
    i = 0
    while len(out) < beam and i < len(level):
        batch = level[i:i + beam - len(out)]
        i += len(batch)
        computed += sum(1 for p in batch if p.m is None)
        done = pool.map(lambda p: p if p.m is not None else
                        _evaluate(scenario, lat, p.cells, p.times, solver), batch)
        for p, q in zip(batch, done, strict=True):
            p.m = q.m
            if q.m is not None and q.m.defence.any():
                out.append(p)
    return out, computed


def _defence_pieces(m: MapResult, beam: int) -> list[Piece]:
    pieces = [p for p in m.pieces if p.label == DEFENCE]
    return sorted(pieces, key=lambda p: (-p.size, p.t_min))[:beam]


def _choose(scenario: Scenario, lat: Lattice, level: list[_Prefix],
            compound: NDArray[np.float64], feats: Fitness, motivation: Motivation,
            solver: str, max_tries: int, limits: NDArray[np.float64] | None, m1: MapResult,
            occ1: Occupancy) -> tuple[int, list[Leg], tuple[Cell, float, float] | None,
                                      JointTrajectory | None, list[str]]:
    """The best prefix whose chain passes leg by leg on the exact scene."""
    span = scenario.horizon_s
    rejected: list[str] = []
    order = [int(i) for i in np.argsort(-compound, kind="stable") if feats.n_attacks[i] > 0]
    if not order:
        rejected.append(f"{len(level)} chains evaluated, none with an attack in its last map"
                        if level else "no prefix of parries: the maps have no defence cells "
                        "to parry again (a renewed attack needs after_parry.renewal_s)")
    for i in order[:max_tries]:
        prefix = level[i]
        legs: list[Leg] = []
        parries: list[float] = []
        m, occ = m1, occ1
        why = None
        for k, cell in enumerate(prefix.cells):
            if not m.defence[cell]:
                why = f"parry {k + 1} {cell}: not a defence cell of its re-planned map"
                break
            leg = _leg(m, cell, scenario, lat, occ, DEFENCE, tuple(parries) or None, limits)
            if isinstance(leg, str):
                why = f"parry {k + 1} {leg}"
                break
            tp = leg.contact_time
            assert tp is not None
            parries.append(tp)
            after = _touches_after(leg.trajectory, scenario, lat, tp, tuple(parries))
            end_cell = lat.nearest(leg.trajectory.hand[-1], float(leg.trajectory.alpha[-1]))
            if after is not None or end_cell != cell:
                why = (f"parry {k + 1} {cell}: "
                       + (after or f"the parry holds at {end_cell}, not at its cell"))
                break
            legs.append(leg)
            t_end = leg.trajectory.t0 + float(leg.trajectory.times[-1])
            occ = reaction_occupancy(scenario, lat, tuple(parries), span)
            m = compute_map(lat, occ, scenario.speeds, cell, t0=t_end, horizon=t_end + span,
                            solver=solver)
        if why is not None:
            rejected.append(why)
            continue
        for cell2, g2, leth in riposte_order(m, attack_lethality(m, occ), motivation
                                             )[:max_tries]:
            last = _leg(m, cell2, scenario, lat, occ, ATTACK, tuple(parries) or None, limits)
            if isinstance(last, str):
                rejected.append(f"attack after {prefix.cells}: {last}")
                continue
            hit = last.contact_time
            assert hit is not None
            joined = join([g.trajectory for g in legs + [last]], parries, hit)
            return i, legs + [last], (cell2, g2, leth), joined, rejected
        rejected.append(f"chain {prefix.cells}: no attack passes the verification")
    return -1, [], None, None, rejected


def _from_parry_riposte(first: ParryRiposte, beam: int) -> ChainPlan:
    """The two-step evaluation as a chain plan."""
    prefixes = [((int(c[0]), int(c[1]), int(c[2])),) for c in first.d1]
    return ChainPlan(scenario=first.scenario, lattice=first.lattice,
                     motivation=first.motivation, steps=2, beam=beam,
                     threshold=first.threshold, first=first, m1=first.m1, prefixes=prefixes,
                     prefix_times=[(float(t),) for t in first.parry_times],
                     features=first.features, compound=first.compound,
                     attributes=first.attributes, best=first.best, legs=first.legs,
                     attack=first.riposte, trajectory=first.trajectory, maps=0,
                     rejected=first.rejected, timings=first.timings)
