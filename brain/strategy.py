"""The two-step parry–riposte strategy (eqs 20–25, section 3.3): the names of the pipeline
(:mod:`brain.planning`) under which the strategy was first written.

:func:`parry_riposte` is :func:`brain.planning.plan_two_step`; :func:`rechoose` chooses again
from the same evaluation of D1 for another motivation or attribute query. New code should
import :mod:`brain.planning`.
"""

from __future__ import annotations

from brain.fitness import Motivation
from brain.planning import (
    Cell,
    ChainTrajectory,
    Leg,
    Plan,
    ReactionOccupancies,
    attack_lethality,
    choose_two_step,
    join,
    joint_speeds,
    reaction_occupancy,
    riposte_order,
    second_map_features,
    shift_invariant_from,
    shifted,
    start_cell,
)
from brain.planning import plan_two_step as parry_riposte
from brain.planning.context import REACTION_START_S, auto_bin
from brain.planning.legs import AFTER_CONTACT_S, FOLLOW_THROUGH_S

ParryRiposte = Plan
JointTrajectory = ChainTrajectory

__all__ = [
    "AFTER_CONTACT_S", "FOLLOW_THROUGH_S", "REACTION_START_S", "Cell", "JointTrajectory", "Leg",
    "ParryRiposte", "ReactionOccupancies", "attack_lethality", "auto_bin",
    "features_at_maximum", "join", "joint_speeds", "parry_riposte", "reaction_occupancy",
    "rechoose", "riposte_order", "second_map_features", "shift_invariant_from", "shifted",
    "start_cell",
]


def rechoose(result: Plan, motivation: Motivation, require: str = "",
             max_tries: int | None = None) -> Plan:
    """The same evaluation of D1 with the chain chosen for another motivation (eq 25's
    weights change; the maps and the features do not), among the motifs whose attributes
    include every letter of ``require``; ``max_tries`` parries at most (default: the plan's
    own budget)."""
    if result.evaluation is None:
        raise ValueError("rechoose: a direct attack has no D1 to choose from")
    return choose_two_step(result.evaluation, motivation, require=require,
                           max_tries=result.max_tries if max_tries is None else max_tries)


def features_at_maximum(result: Plan) -> dict[str, Cell]:
    """The cell of D1 where each feature peaks (the paper: they peak in different places)."""
    if result.evaluation is None:
        raise ValueError("features_at_maximum: a direct attack has no D1")
    return result.evaluation.maxima()
