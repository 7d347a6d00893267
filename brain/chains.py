"""Chains of one to four motifs, by beam search over the compound fitness (eqs 20–21, 25).

A chain m1 → … → mn is n − 1 parries and an attack (an attack motif ends a chain): the paper's
two-step parry–riposte is n = 2, a direct attack n = 1, and when the opponent attacks again
after a parry (``after_parry.renewal_s``) the subject can parry two or three times before its
riposte (d1 → d2 → a3, d1 → d2 → d3 → a4).

Every prefix P = (λ1, …, λk) of parries is *executed*: each parry's leg is extracted from its
map, verified in continuous time (it makes the parry and touches nothing before, nor after
until the next leg) and cut shortly after its contact, as :func:`brain.strategy.parry_riposte`
does for its chosen parry; the next map M_{k+1}(P) starts at λk where and when that leg ends,
on the scene after the parries' contacts. Its attack set A_{k+1}(P) gives P the features of
eqs 22–24 exactly as A2(λ1) gives them to λ1 — the earliest attack T(P) (or the whole chain's
time, ``whole_chain``), the mean lethality over A_{k+1}(P) and its size, normalised over the
prefixes of the same length — and the compound fitness of eq 25 for a motivation. A chain of n
motifs is a prefix of n − 1 parries and an attack of its map, the best by
:func:`brain.strategy.riposte_order` whose leg passes the same check.

Search. Length 1 is the single map M1. For more, every cell of D1 is evaluated as in the
two-step strategy (:func:`brain.strategy.parry_riposte`); the beam starts with the ``beam`` best
of them by that fitness whose parry executes and whose re-planned map has defence cells. Each
prefix in the beam is extended by one parry per defence piece of its map (the ``beam``
largest pieces; in each, the earliest cell, or the next earliest around it when that parry
fails: the pruning by pieces), and the ``beam`` best extensions by compound fitness, among
those with defence cells left, go on to the next length. The chosen chain is the best prefix
of n − 1 parries with an attack that executes.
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
from brain.gcm import MapResult, compute_map
from brain.handspace import occupancy
from brain.lattice import ATTACK, DEFENCE, Lattice, Occupancy
from brain.strategy import (
    Cell,
    JointTrajectory,
    Leg,
    ParryRiposte,
    _leg,
    attack_lethality,
    join,
    parry_leg,
    parry_riposte,
    reaction_occupancy,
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
    """A prefix of parries, executed: its legs passed the continuous-time check, and its next
    map starts where and when the last leg ends, on the scene after the parries' contacts."""

    cells: tuple[Cell, ...]
    planned: tuple[float, ...]  # the instant each parry cell is reached in its map, s
    legs: list[Leg]
    parries: tuple[float, ...]  # the parries' contact instants, s
    m: MapResult
    occ: Occupancy
    attack_times: NDArray[np.float64]  # G over the attack set of m, s since its start
    attack_lethality: NDArray[np.float64]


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
        maps: re-planned maps of executed prefixes computed by the search (beyond ``first``).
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


def _root(m1: MapResult, occ1: Occupancy) -> _Prefix:
    g = m1.arrival.ravel()[np.flatnonzero(m1.attack.ravel())].astype(np.float64)
    return _Prefix((), (), [], (), m1, occ1, g, attack_lethality(m1, occ1))


def _extend(scenario: Scenario, lat: Lattice, parent: _Prefix, cell: Cell, solver: str,
            limits: NDArray[np.float64] | None) -> _Prefix | str:
    """The parent followed by a parry at ``cell`` of its map, executed and re-planned (as
    :func:`brain.strategy.parry_riposte` does for its chosen parry); a string says why not."""
    k = len(parent.cells) + 1
    if not parent.m.defence[cell]:
        return f"parry {k} {cell}: not a defence cell of its map"
    leg = parry_leg(parent.m, cell, scenario, lat, parent.occ, parent.parries, limits)
    if isinstance(leg, str):
        return f"parry {k} {leg}"
    tp = leg.contact_time
    assert tp is not None
    parries = parent.parries + (tp,)
    t_end = leg.trajectory.t0 + float(leg.trajectory.times[-1])
    span = scenario.horizon_s
    occ = reaction_occupancy(scenario, lat, parries, span)
    m = compute_map(lat, occ, scenario.speeds, cell, t0=t_end, horizon=t_end + span,
                    solver=solver)
    g = m.arrival.ravel()[np.flatnonzero(m.attack.ravel())].astype(np.float64)
    return _Prefix(parent.cells + (cell,),
                   parent.planned + (parent.m.t0 + float(parent.m.arrival[cell]),),
                   parent.legs + [leg], parries, m, occ, g, attack_lethality(m, occ))


def _features(level: list[_Prefix], whole_chain: bool) -> Fitness:
    return fitness([p.attack_times for p in level], [p.attack_lethality for p in level],
                   parry_times=np.array([p.m.t0 for p in level]) if whole_chain else None)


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
        max_tries: parries tried per place in the beam, and attacks per chain.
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
    limits = None if joint_speed_limits is None else np.asarray(joint_speed_limits, float)
    first: ParryRiposte | None = None
    rejected: list[str] = []
    maps = 0
    if steps == 1:
        t = time.perf_counter()
        occ1 = occupancy(scenario, lat, horizon=scenario.horizon_s)
        m1 = compute_map(lat, occ1, scenario.speeds, start_cell(scenario, lat), t0=0.0,
                         horizon=scenario.horizon_s, solver=solver)
        level = [_root(m1, occ1)]
        timings["first_map_s"] = time.perf_counter() - t
    else:
        first = parry_riposte(scenario, lattice=lat, motivation=motivation, solver=solver,
                              sample=sample, whole_chain=whole_chain, threshold=threshold,
                              workers=workers, progress=progress, max_tries=max_tries,
                              joint_speed_limits=joint_speed_limits, choose=steps == 2)
        timings.update({f"d1_{k}": v for k, v in first.timings.items()})
        if steps == 2:
            return _from_parry_riposte(first, beam)
        assert first._occ1 is not None
        m1 = first.m1
        root = _root(m1, first._occ1)
        t = time.perf_counter()
        d1 = [(int(first.d1[i, 0]), int(first.d1[i, 1]), int(first.d1[i, 2]))
              for i in np.argsort(-first.compound, kind="stable") if first.n_defences[i] > 0]
        with ThreadPoolExecutor(max_workers=workers or os.cpu_count() or 1) as pool:
            level, maps = _first_parries(scenario, lat, root, d1, beam, max_tries, solver,
                                         limits, pool, rejected)
            for depth in range(2, steps):
                jobs = [(p, group) for p in level for group in _piece_cells(p.m, beam)]
                found = pool.map(lambda job: _first_passing(scenario, lat, job[0], job[1],
                                                            solver, limits), jobs)
                children = []
                for got, why in found:
                    rejected.extend(why)
                    if got is not None:
                        children.append(got)
                maps += len(children)
                order = np.argsort(-_features(children, whole_chain).compound(motivation),
                                   kind="stable")
                level = [children[i] for i in order]
                if depth < steps - 1:
                    level = [p for p in level if p.m.defence.any()][:beam]
        timings["beam_s"] = time.perf_counter() - t
    feats = _features(level, whole_chain)
    compound = feats.compound(motivation)
    t = time.perf_counter()
    best, attack_leg, attack = _choose(scenario, lat, level, compound, feats, motivation,
                                       max_tries, limits, rejected)
    timings["choice_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    legs, joined = [], None
    if best >= 0 and attack_leg is not None:
        prefix = level[best]
        legs = prefix.legs + [attack_leg]
        hit = attack_leg.contact_time
        assert hit is not None
        joined = join([g.trajectory for g in legs], prefix.parries, hit)
    return ChainPlan(scenario=scenario, lattice=lat, motivation=motivation, steps=steps,
                     beam=beam, threshold=threshold, first=first, m1=m1,
                     prefixes=[p.cells for p in level], prefix_times=[p.planned for p in level],
                     features=feats, compound=compound, attributes=feats.attributes(threshold),
                     best=best, legs=legs, attack=attack, trajectory=joined, maps=maps,
                     rejected=rejected, timings=timings)


def _first_parries(scenario: Scenario, lat: Lattice, root: _Prefix, cells: list[Cell],
                   beam: int, max_tries: int, solver: str,
                   limits: NDArray[np.float64] | None, pool: ThreadPoolExecutor,
                   rejected: list[str]) -> tuple[list[_Prefix], int]:
    """The first ``beam`` cells of D1, in order, whose parry executes and whose re-planned
    map has parries to make (at most ``max_tries`` tried); and the maps computed."""
    out: list[_Prefix] = []
    maps = 0
    todo = cells[:max_tries]
    i = 0
    while len(out) < beam and i < len(todo):
        batch = todo[i:i + beam - len(out)]
        i += len(batch)
        for got in pool.map(lambda c: _extend(scenario, lat, root, c, solver, limits), batch):
            if isinstance(got, str):
                rejected.append(got)
                continue
            maps += 1
            if got.m.defence.any():
                out.append(got)
            else:
                rejected.append(f"parry 1 {got.cells[0]}: nothing to parry after it")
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


def _first_passing(scenario: Scenario, lat: Lattice, parent: _Prefix, cells: list[Cell],
                   solver: str, limits: NDArray[np.float64] | None
                   ) -> tuple[_Prefix | None, list[str]]:
    """The parent extended by the first of ``cells`` whose parry executes."""
    why = []
    for c in cells:
        got = _extend(scenario, lat, parent, c, solver, limits)
        if not isinstance(got, str):
            return got, why
        why.append(got)
    return None, why


def _choose(scenario: Scenario, lat: Lattice, level: list[_Prefix],
            compound: NDArray[np.float64], feats: Fitness, motivation: Motivation,
            max_tries: int, limits: NDArray[np.float64] | None, rejected: list[str]
            ) -> tuple[int, Leg | None, tuple[Cell, float, float] | None]:
    """The best executed prefix with an attack that executes from its map."""
    order = [int(i) for i in np.argsort(-compound, kind="stable") if feats.n_attacks[i] > 0]
    if not order:
        rejected.append(f"{len(level)} chains evaluated, none with an attack in its last map"
                        if level else "no prefix of parries: the maps have no defence cells "
                        "to parry again (a renewed attack needs after_parry.renewal_s)")
    for i in order[:max_tries]:
        p = level[i]
        for cell, g, leth in riposte_order(p.m, attack_lethality(p.m, p.occ), motivation
                                           )[:max_tries]:
            leg = _leg(p.m, cell, scenario, lat, p.occ, ATTACK, p.parries or None, limits)
            if isinstance(leg, str):
                rejected.append(f"attack after {p.cells}: {leg}")
                continue
            return i, leg, (cell, g, leth)
        rejected.append(f"chain {p.cells}: no attack passes the verification")
    return -1, None, None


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
