"""The brain's planning pipeline: strategies as chains of motifs (sections 3.2–3.3).

One pipeline serves the offline strategy (``brain strategy``), its execution (``brain run``),
the semantic memory (``brain memory``) and the online fencing built on it. Its parts, each a
module:

* :mod:`~brain.planning.context` — :class:`PlanningContext`, compiled once per (scenario,
  lattice, parries): the limb, λ0, the first occupancy, the reaction occupancies after parries,
  the solver and the joint speed limits; :func:`make_lattice` with the one validation of a
  lattice's size (:func:`check_lattice_size`).
* :mod:`~brain.planning.legs` — a motif made executable: extract, follow through, verify in
  continuous time, cut (:func:`make_leg`, :func:`parry_leg`), or a :class:`Rejection` naming
  the check that failed.
* :mod:`~brain.planning.evaluation` — the evaluation of D1 (:func:`evaluate_d1`): every
  parry's second-order map and the features of eqs 22–24 (:class:`D1Evaluation`, which owns
  the cache of choices).
* :mod:`~brain.planning.chooser` — the one chooser of chains of 1 to 4 motifs
  (:func:`first_executable`): a direct attack, the two-step parry–riposte over D1
  (:func:`choose_two_step`), and the beam over D1 for three and four motifs
  (:func:`beam_search`).
* :mod:`~brain.planning.anytime` — the live bout's two stages on the same parts: a parry
  chosen from the first map by a stated screen and verified, then the riposte from its
  second-order map while the arm moves (:class:`~brain.planning.anytime.AnytimePlanner`,
  docs/anytime.md).
* :mod:`~brain.planning.result` — :class:`Plan`, the one result type, serialised as
  :class:`protocol.messages.PlannedChain`; :class:`ChainTrajectory`, the chain's motion, on
  the wire as :class:`protocol.messages.ChainTrajectoryMsg` (ROS ``JointTrajectory``-shaped).

Entry points: :func:`plan_two_step` (the paper's strategy from a scenario) and
:func:`plan_chain` (any length); :func:`learn_situation` (:mod:`brain.memory`) builds the
memory's record from a two-step evaluation.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

from brain.fitness import ATTRIBUTE_THRESHOLD, PRESETS, Motivation
from brain.lattice import Lattice
from brain.planning.chooser import (
    DEFAULT_BEAM,
    DEFAULT_MAX_TRIES,
    MAX_STEPS,
    Prefix,
    beam_search,
    check_chain_options,
    choose_two_step,
    direct_attack,
    extend,
    first_executable,
    riposte_order,
    root,
)
from brain.planning.context import (
    DEFAULT,
    DEFAULT_MAPS,
    INSTANT_MAPS,
    OFFLINE_MAPS,
    Cell,
    MapOptions,
    PlanningContext,
    Preset,
    ReactionOccupancies,
    check_lattice_size,
    make_lattice,
    reaction_occupancy,
    resolve_map_options,
    shift_invariant_from,
    shifted,
    start_cell,
)
from brain.planning.evaluation import (
    D1Evaluation,
    attack_lethality,
    evaluate_d1,
    second_map_features,
)
from brain.planning.legs import Leg, Rejection, joint_speeds, make_leg, parry_leg
from brain.planning.result import ChainTrajectory, Plan, join
from protocol.scenario import Scenario

__all__ = [
    "DEFAULT_BEAM", "DEFAULT_MAX_TRIES", "DEFAULT", "DEFAULT_MAPS", "INSTANT_MAPS", "MAX_STEPS",
    "OFFLINE_MAPS",
    "Cell", "MapOptions", "Preset", "ChainTrajectory", "D1Evaluation",
    "Leg", "Plan", "PlanningContext", "Prefix", "ReactionOccupancies", "Rejection",
    "attack_lethality", "beam_search", "check_chain_options", "check_lattice_size",
    "choose_two_step", "direct_attack", "evaluate_d1", "extend", "first_executable", "join",
    "joint_speeds", "make_lattice", "make_leg", "parry_leg", "plan_chain", "plan_two_step",
    "reaction_occupancy", "resolve_map_options", "riposte_order", "root", "second_map_features",
    "shift_invariant_from", "shifted", "start_cell",
]


def plan_two_step(
    scenario: Scenario,
    *,
    lattice: Lattice | None = None,
    motivation: Motivation = PRESETS["opening"],
    solver: str = "fast",
    sample: int | None = None,
    whole_chain: bool = False,
    threshold: float = ATTRIBUTE_THRESHOLD,
    workers: int | None = None,
    parry_bin_s: float | None = None,
    progress: Callable[[int, int], None] | None = None,
    seed: int = 0,
    max_tries: int = DEFAULT_MAX_TRIES,
    joint_speed_limits: Sequence[float] | None = None,
    require: str = "",
    choose: bool = True,
    labels: str | None = None,
    window: float | None | Preset = DEFAULT,
    refine_depth: int | Preset = DEFAULT,
    count_speed_refusals: bool | Preset = DEFAULT,
    parry_depth: float | Preset = DEFAULT,
    parry_crisp_s: float | None | Preset = DEFAULT,
    order: int | Preset = DEFAULT,
) -> Plan:
    """The two-step parry–riposte over D1 (section 3.3) from a scenario.

    Every map looks ``scenario.horizon_s`` ahead of its own start. The chosen chain is the
    parry with the best compound fitness (eq 25), among those whose attributes include every
    letter of ``require``, whose two legs pass the continuous-time verification — the exact
    limb makes the intended contact and nothing else before it; candidates are tried in order
    of fitness (at most ``max_tries`` parries and ripostes each).

    Args:
        scenario: the situation (its ``after_parry`` script makes M2 differ from M1).
        lattice: defaults to the scenario's (r, K).
        motivation: weights of eq 25.
        solver: "fast" or "wave", for every map.
        sample: evaluate only this many cells of D1 (seeded random sample); None: all of them.
        whole_chain: imminence from G_λ0(λ1) + T(λ1) instead of T(λ1) alone.
        workers: threads for the second-order maps (default: all cores).
        parry_bin_s: rounding of parry instants when the reaction is not shift invariant.
        progress: called as ``progress(done, total)`` after each second-order map.
        joint_speed_limits: (shoulder, elbow, wrist) rad/s: legs that would need more are not
            chosen (the Avatar refuses them). None: not checked.
        require: attribute letters among I, L, V the chosen parry must have ("" for any).
        choose: False: evaluate D1 only (``best`` −1, no legs).
        labels: "auto" (the default with the fast solver: the first map and the re-planned
            ones label the cells they reach, the D1 evaluation's shared reaction scenes are
            eager occupancies), "lazy" (every map) or "eager" (every occupancy of the whole
            lattice first; the network's only choice); the same plan every way
            (:data:`brain.planning.context.LABELS`, docs/occupancy.md).
        window: the fast solver's occupancy test in every map
            (:attr:`brain.planning.context.PlanningContext.window`): None the swept test,
            0 the instant one.
        refine_depth: subdivision of the cells frozen as attack or defence in M1 and the
            re-planned maps (:attr:`brain.planning.context.PlanningContext.refine_depth`; 0:
            the hulls alone).
        count_speed_refusals: whether ripostes refused for a joint's speed count against
            ``max_tries`` (:attr:`brain.planning.context.PlanningContext.count_speed_refusals`).
        parry_depth: the fraction of the contact distance at which every parry must also meet
            the blade (:attr:`brain.planning.context.PlanningContext.parry_depth`; 1: a touch;
            by default :data:`brain.planning.context.DEFAULT_MAPS`').
        parry_crisp_s: with a depth, the longest a parry may take from its first touch to
            it, s (:attr:`brain.planning.context.PlanningContext.parry_crisp_s`; None: no
            bound).
        order: the fast solver's upwind update in every map, 1 or 2
            (:attr:`brain.planning.context.PlanningContext.order`).

    The maps' options default to :data:`brain.planning.context.DEFAULT_MAPS` (the swept,
    refined maps, ``OFFLINE_MAPS``: no tunnelling, boxes that touch, deep parries, the
    second-order update;
    :func:`brain.planning.context.resolve_map_options`); pass
    :data:`brain.planning.context.INSTANT_MAPS`' values for the instant test on the hulls
    (faster; it may tunnel and over-inflate: docs/occupancy.md).
    """
    t = time.perf_counter()
    ctx = PlanningContext.compile(scenario, lattice, solver=solver,
                                  joint_speed_limits=joint_speed_limits,
                                  parry_bin_s=parry_bin_s, labels=labels, window=window,
                                  refine_depth=refine_depth,
                                  count_speed_refusals=count_speed_refusals,
                                  parry_depth=parry_depth, parry_crisp_s=parry_crisp_s,
                                  order=order)
    ev = evaluate_d1(ctx, sample=sample, seed=seed, whole_chain=whole_chain,
                     threshold=threshold, workers=workers, progress=progress)
    plan = choose_two_step(ev, motivation, require=require,
                           max_tries=max_tries if choose else 0)
    plan.timings["total_s"] = time.perf_counter() - t
    return plan


def plan_chain(
    scenario: Scenario,
    steps: int = 2,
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
    max_tries: int = DEFAULT_MAX_TRIES,
    joint_speed_limits: Sequence[float] | None = None,
    require: str = "",
    labels: str | None = None,
    window: float | None | Preset = DEFAULT,
    refine_depth: int | Preset = DEFAULT,
    count_speed_refusals: bool | Preset = DEFAULT,
    parry_depth: float | Preset = DEFAULT,
    parry_crisp_s: float | None | Preset = DEFAULT,
    order: int | Preset = DEFAULT,
) -> Plan:
    """The best executable chain of ``steps`` motifs (1 to :data:`MAX_STEPS`): a direct
    attack, the two-step strategy (:func:`plan_two_step`), or the beam over D1.

    ``require`` applies to the two-step choice (the attributes of its parry); ``beam`` is the
    beam's width for 3 and 4 motifs; the other arguments (``labels``, ``window``,
    ``refine_depth``, ``count_speed_refusals``, ``parry_depth``, ``parry_crisp_s``, ``order``
    too) are :func:`plan_two_step`'s.
    """
    check_chain_options(steps, beam)
    if require and steps != 2:
        raise ValueError(f"require: {require!r}: attribute queries choose among the parries "
                         "of D1, for chains of two motifs (--steps 2)")
    if steps == 2:
        return plan_two_step(scenario, lattice=lattice, motivation=motivation, solver=solver,
                             sample=sample, whole_chain=whole_chain, threshold=threshold,
                             workers=workers, progress=progress, max_tries=max_tries,
                             joint_speed_limits=joint_speed_limits, require=require,
                             labels=labels, window=window, refine_depth=refine_depth,
                             count_speed_refusals=count_speed_refusals,
                             parry_depth=parry_depth, parry_crisp_s=parry_crisp_s,
                             order=order)
    t = time.perf_counter()
    ctx = PlanningContext.compile(scenario, lattice, solver=solver,
                                  joint_speed_limits=joint_speed_limits, labels=labels,
                                  window=window, refine_depth=refine_depth,
                                  count_speed_refusals=count_speed_refusals,
                                  parry_depth=parry_depth, parry_crisp_s=parry_crisp_s,
                                  order=order)
    if steps == 1:
        plan = direct_attack(ctx, motivation, threshold=threshold, max_tries=max_tries)
    else:
        ev = evaluate_d1(ctx, sample=sample, whole_chain=whole_chain, threshold=threshold,
                         workers=workers, progress=progress)
        plan = beam_search(ev, steps, motivation, beam=beam, max_tries=max_tries,
                           workers=workers)
    plan.timings["total_s"] = time.perf_counter() - t
    return plan
