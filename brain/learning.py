"""Learning situations into the semantic memory, and reading recalled chains (section 3.3.2).

To learn a situation is to evaluate D1 once (:func:`brain.planning.evaluate_d1`) and, for each
of the seven combinations of attributes, choose the chain that a query for them would want:
its attributes weighted 1 in eq 25, the others 0, among the parries that have all of them
(:func:`brain.planning.choose_two_step`, from the same evaluation). The record holds M1's
summary, every motif of D1 with its features, and each combination's chain with its
trajectory in the wire format (:class:`protocol.messages.ChainTrajectoryMsg`). The storage is
:class:`brain.memory.SemanticMemory`.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any

from brain.fitness import Motivation
from brain.lattice import Lattice
from brain.memory import ChainRecord, MapRecord, MotifRecord, SituationRecord
from brain.planning import D1Evaluation, PlanningContext, choose_two_step, evaluate_d1
from brain.planning.chooser import AttackLeg
from brain.planning.context import DEFAULT, Preset
from brain.planning.result import ChainTrajectory
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario

log = logging.getLogger(__name__)

COMBINATIONS = ("I", "L", "V", "IL", "IV", "LV", "ILV")
"""The queries a situation is learned for."""


def learn_situation(scenario: Scenario, lattice: Lattice | None = None, *,
                    solver: str = "fast", sample: int | None = None,
                    joint_speed_limits: Sequence[float] | None = None,
                    workers: int | None = None, descriptor: Sequence[float] | None = None,
                    progress: Callable[[int, int], None] | None = None,
                    parry_hold_s: float | None = None,
                    parry_horizon_s: float | None = None,
                    attack: AttackLeg | None = None,
                    window: float | None | Preset = DEFAULT,
                    refine_depth: int | Preset = DEFAULT,
                    count_speed_refusals: bool | Preset = DEFAULT,
                    parry_depth: float | Preset = DEFAULT,
                    parry_crisp_s: float | None | Preset = DEFAULT,
                    order: int | Preset = DEFAULT) -> SituationRecord:
    """What the memory keeps of ``scenario`` (the module's docstring); ``workers`` threads
    for the second-order maps (default: all cores), ``descriptor`` the situation's place
    among situations (:func:`brain.families.describe`), stored with it; ``parry_hold_s``
    how long each parry holds after its contact (None: the offline planner's; the live
    reflex's chains hold as the live parry does, :mod:`brain.reflex`); ``parry_horizon_s``
    how far ahead of the scene's start M1 looks, s, so that D1 holds only the parries within
    it (None: the whole horizon; the live situations look as far as the live planner,
    :data:`brain.planning.anytime.PARRY_HORIZON_S`); ``attack`` how a riposte becomes a leg
    (:func:`brain.planning.chooser.first_executable`'s; None: the offline planner's);
    ``window``, ``refine_depth``, ``count_speed_refusals``, ``parry_depth``,
    ``parry_crisp_s``, ``order``: the maps' options, by default
    :data:`brain.planning.DEFAULT_MAPS` (the swept, refined maps; ``INSTANT_MAPS`` for the
    instant test on the hulls)."""
    ctx = PlanningContext.compile(scenario, lattice, solver=solver,
                                  joint_speed_limits=joint_speed_limits,
                                  parry_hold_s=parry_hold_s, window=window,
                                  refine_depth=refine_depth,
                                  count_speed_refusals=count_speed_refusals,
                                  parry_depth=parry_depth, parry_crisp_s=parry_crisp_s,
                                  order=order)
    m1 = ctx.map_from(ctx.start, ctx.occ1, ctx.t0, parry_horizon_s)
    ev = evaluate_d1(ctx, m1, sample=sample, workers=workers, progress=progress)
    maps = [MapRecord("M1", ev.m1.start, 0.0, ev.m1.summary())]
    motifs = [MotifRecord("defence", ev.cell(i), float(ev.parry_times[i]),
                          float(ev.features.imminence[i]), float(ev.features.lethality[i]),
                          float(ev.features.versatility[i]), ev.attributes[i],
                          int(ev.features.n_attacks[i])) for i in range(len(ev.d1))]
    chains = []
    for combo in COMBINATIONS:
        chain = chain_for(ev, combo, attack)
        if chain is None:
            log.info("%s: no chain for %s", scenario.name, combo)
            continue
        chains.append(chain)
    return SituationRecord(name=scenario.name, scenario=scenario.model_dump(mode="json"),
                           maps=maps, motifs=motifs, chains=chains,
                           descriptor=None if descriptor is None else list(descriptor))


def chain_for(ev: D1Evaluation, combo: str, attack: AttackLeg | None = None
              ) -> ChainRecord | None:
    """The chain a query for the attributes ``combo`` wants from the evaluation ``ev``: its
    attributes weighted 1 in eq 25, the others 0, among the parries that have all of them
    (ripostes made legs by ``attack``, :func:`brain.planning.choose_two_step`'s); None when
    no such chain executes. What :func:`learn_situation` stores per combination, and what a
    full plan for one query is (:func:`brain.families.evaluate_recall`)."""
    w = Motivation(*(1.0 if c in combo else 0.0 for c in "ILV"))
    plan = choose_two_step(ev, w, require=combo, attack=attack)
    if plan.trajectory is None:
        return None
    chosen = plan.chosen()
    return ChainRecord(combo, float(chosen["fitness"]), list(chosen["motifs"]),
                       plan.trajectory.to_message().model_dump(mode="json"))


def recalled_trajectory(data: dict[str, Any]) -> ChainTrajectoryMsg:
    """A stored chain's trajectory in the wire format, validated; chains learned before the
    wire format (arrays of ``t_s``, ``joints_rad``, …) are converted."""
    return ChainTrajectory.wire(data)
