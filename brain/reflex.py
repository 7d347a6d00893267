"""The semantic memory as a reflex for the live bout (issue 20: "the online fencing can start
from a recalled chain while it plans").

Why a memory of its own kind. The offline memory (``brain memory learn``,
``learn-family``) stores chains planned from t = 0 of a known script: the arm starts moving
at once, often before the attack appears. A live brain sees the attack only at its
detection and cannot move before its deadline (the detection plus the decision budget), so
such a chain, held until the deadline, comes 0.6–1.3 s late (the family's attacks start
0.3–1.0 s into the bout). A chain a live brain can replay must be planned as the live brain
plans: on the prediction at the detection, with t = 0 at the deadline.

So a **live situation** is what ``brain fence`` would plan on (:func:`live_situation`): the
true scene observed at the telemetry's 50 Hz until the predictor's first fit of the blade
(:func:`brain.predict.detect`), and the predicted scenario whose t = 0 is detection +
``budget_s`` (:func:`brain.predict.predicted_scenario`, the limb at the situation's start, en
garde). The memory stores its full offline evaluation (``learn_situation``: every cell of
D1, chains per attribute combination), with the live planner's two limits: D1 only as far
ahead as its first map looks (:data:`brain.planning.anytime.PARRY_HORIZON_S`, 1.2 s after the
deadline: past it the blade is an extrapolation of the predictor, which cannot know when a
pass ends), its ripostes hitting the body also when it steps back further than predicted
(:data:`brain.planning.anytime.LIVE_RIPOSTE_MARGIN_M`), and its parries holding after their
contact as the live parry does (:data:`brain.planning.anytime.LIVE_PARRY_HOLD_S`), under the name
``NAME @live0.250`` (:func:`brain.families.live_name`) and the descriptor
:func:`brain.families.describe` of the predicted scenario — which the live bout computes
from its own prediction in the same way, so both ends describe the same kind of scene.
``brain memory learn-family FAMILY --live`` learns a family so
(:func:`brain.families.learn_family`'s ``live_budget_s``).

The **reflex** (:class:`Reflex`, ``brain fence --memory DB``): at the detection, before the
anytime planner, the chains of the nearest live situations that have one for the query
(``k``) are checked in continuous time on the bout's own predicted scenario
(:func:`brain.families.check_chain`: the parry first, then the hit, every joint within its
limits) at delays 0, 20, 40 ms after the deadline, in order of distance, until one passes or
``reflex_s`` of wall time is spent (checked before each check). A chain that passes is
streamed whole — parry and riposte known before the arm moves; otherwise the bout goes on
with the planner that much later, in the same decision budget. The figures (pass rate,
latency with and without the memory, on unseen opponents) are ``bench/bench_reflex.py``'s
(docs/memory.md).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from brain.families import (
    DESCRIPTOR_NAMES,
    ChainCheck,
    check_chain,
    describe,
    distances,
    live_budget,
    live_name,
)
from brain.gcm import scenario_start
from brain.lattice import Lattice
from brain.learning import learn_situation, recalled_trajectory
from brain.memory import SemanticMemory, SituationRecord, canonical_attributes
from brain.planning.anytime import (
    LIVE_MAPS,
    LIVE_PARRY_HOLD_S,
    LIVE_RIPOSTE_MARGIN_M,
    PARRY_HORIZON_S,
    retreated,
)
from brain.planning.legs import attack_leg
from brain.predict import Observation, Prediction, detect, detect_observed, predicted_scenario
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario

DEFAULT_BUDGET_S = 0.25
"""The live bout's decision budget (``brain fence --budget-s``' default), s."""
REFLEX_DELAYS_S = (0.0, 0.02, 0.04)
"""Delays after the deadline at which a recalled chain is checked, s, in this order."""
DEFAULT_REFLEX_S = 0.05
"""Wall time the reflex may spend before the planner takes over, s."""
DEFAULT_REFLEX_K = 4
"""Nearest live situations tried."""
PRELOAD_MAX = 2000
"""Up to this many live situations, every chain for the query is read when the reflex is
made (before the bouts); beyond, each is read at its first recall (and kept)."""
START_TOLERANCE_M = 0.01
START_TOLERANCE_RAD = 0.02
"""A recalled chain was planned from its situation's start (en garde); the bout's start (where
the arm stands) must be within these of it, hand (m) and wrist (rad). The chain's first point
is the centre of that start's cell, like the planner's (``brain fence`` leads in to it)."""


@dataclass(frozen=True)
class LiveSituation:
    """What the live brain plans on for ``truth`` (the module's docstring).

    Attributes:
        prediction: the predictor's first fit of the blade.
        detection_s: the detection frame's scene time, s.
        deadline_s: detection + budget: the predicted scenario's t = 0 on the scene clock, s.
        scenario: the predicted scenario (t = 0 at the deadline), named
            :func:`brain.families.live_name`.
    """

    prediction: Prediction
    detection_s: float
    deadline_s: float
    scenario: Scenario


def live_situation(truth: Scenario, budget_s: float = DEFAULT_BUDGET_S,
                   frame_s: float = 0.02) -> LiveSituation | None:
    """``truth`` as the live bout sees it at its deadline; None when no attack is detected
    within its horizon. The limb starts at ``truth``'s start (``brain fence`` takes guard
    at the shipped scenarios' start before each bout)."""
    got = detect(truth, frame_s)
    if got is None:
        return None
    prediction, detection_s = got
    deadline = detection_s + budget_s
    scenario = predicted_scenario(prediction, truth, deadline)
    data = scenario.model_dump(mode="json")
    data["name"] = live_name(truth.name, budget_s)
    return LiveSituation(prediction, detection_s, deadline, Scenario.model_validate(data))


def learn_live_situation(truth: Scenario, budget_s: float = DEFAULT_BUDGET_S, *,
                         lattice: Lattice | None = None, sample: int | None = None,
                         joint_speed_limits: Sequence[float] | None = None,
                         workers: int | None = None) -> SituationRecord | None:
    """What the memory keeps of ``truth``'s live situation (:func:`learn_predicted` of
    :func:`live_situation`'s scenario); None when no attack is detected. Store it with
    :meth:`brain.memory.SemanticMemory.learn`."""
    live = live_situation(truth, budget_s)
    if live is None:
        return None
    return learn_predicted(live.scenario, lattice=lattice, sample=sample, workers=workers,
                           joint_speed_limits=joint_speed_limits)


def learn_predicted(scenario: Scenario, *, lattice: Lattice | None = None,
                    sample: int | None = None,
                    joint_speed_limits: Sequence[float] | None = None,
                    workers: int | None = None) -> SituationRecord:
    """The full offline evaluation of a live situation's predicted ``scenario`` (t = 0 at
    the deadline) with the live planner's limits (the module's docstring): D1 within
    :data:`~brain.planning.anytime.PARRY_HORIZON_S`, ripostes that also hit the body stepped
    back :data:`~brain.planning.anytime.LIVE_RIPOSTE_MARGIN_M`, parries holding
    :data:`~brain.planning.anytime.LIVE_PARRY_HOLD_S`, its maps'
    (:data:`~brain.planning.anytime.LIVE_MAPS`, whatever the offline default) and its riposte
    search (joint-speed refusals not counted, :func:`~brain.planning.anytime.live_planner`);
    its descriptor the scenario's."""
    also_on = retreated(scenario, LIVE_RIPOSTE_MARGIN_M)
    return learn_situation(scenario, lattice, sample=sample, workers=workers,
                           joint_speed_limits=joint_speed_limits,
                           descriptor=describe(scenario).tolist(),
                           parry_hold_s=LIVE_PARRY_HOLD_S, parry_horizon_s=PARRY_HORIZON_S,
                           attack=partial(attack_leg, also_on=also_on),
                           window=LIVE_MAPS.window, refine_depth=LIVE_MAPS.refine_depth,
                           count_speed_refusals=False,  # as live_planner's riposte search
                           # a touch, not the live parry's depth: by fitness on the hulls the
                           # chooser finds no parry that deep within its tries (docs/memory.md)
                           parry_depth=LIVE_MAPS.parry_depth,
                           parry_crisp_s=LIVE_MAPS.parry_crisp_s, order=LIVE_MAPS.order)


@dataclass
class ReflexRecall:
    """What :meth:`Reflex.recall` found: the chain that passed (``check.ok``) on the bout's
    scenario, or none (``situation`` None), with every candidate tried and the wall time."""

    situation: str | None = None
    distance: float | None = None
    check: ChainCheck | None = None
    trajectory: ChainTrajectoryMsg | None = None
    fitness: float | None = None
    tried: list[dict[str, Any]] = field(default_factory=list)
    elapsed_s: float = 0.0

    @property
    def ok(self) -> bool:
        return self.check is not None and self.check.ok


class Reflex:
    """The live situations of a memory, for one decision budget and one query of attributes,
    held in this process: their descriptors and (up to :data:`PRELOAD_MAX` situations) their
    chains read once, so that a recall is a scan and a few continuous-time checks. The wall
    time :attr:`reflex_s` is checked before each check: a recall may overrun it by one check
    (25-180 ms measured, with the load).

    Raises:
        ValueError: naming ``db`` when it holds no live situation for ``budget_s``, or none
            with a chain for ``attributes``; naming ``k``, ``reflex_s`` or ``attributes``
            when out of range.
    """

    def __init__(self, db: str, attributes: str, budget_s: float = DEFAULT_BUDGET_S, *,
                 k: int = DEFAULT_REFLEX_K, reflex_s: float = DEFAULT_REFLEX_S) -> None:
        if k < 1:
            raise ValueError(f"k: {k} must be at least 1")
        if not reflex_s > 0:
            raise ValueError(f"reflex_s: must be positive, got {reflex_s}")
        self.attributes = canonical_attributes(attributes)
        self.db, self.k, self.reflex_s = db, k, reflex_s
        with SemanticMemory(db, readonly=True) as mem:
            names, table = mem.descriptor_table()
            live = [(name, table[i]) for i, name in enumerate(names)
                    if (b := live_budget(name)) is not None and abs(b - budget_s) < 5e-4]
            have = mem.with_chain(self.attributes)
        if not live:
            raise ValueError(f"db: {db} holds no live situation for a {budget_s:g} s budget "
                             "(learn some with brain memory learn-family FAMILY --live)")
        # only the situations with a chain for the query are candidates (of 80 learned at
        # r = K = 16, 24 had one for I: the nearest four were most often chainless)
        rows = [(name, d) for name, d in live if name in have]
        if not rows:
            raise ValueError(f"db: none of its {len(live)} live situations for a "
                             f"{budget_s:g} s budget has a chain for {self.attributes}")
        self.names = [name for name, _ in rows]
        self.descriptors: NDArray[np.float64] = np.array([d for _, d in rows], float)
        if self.descriptors.shape[1] != len(DESCRIPTOR_NAMES):
            raise ValueError(f"db: its descriptors have {self.descriptors.shape[1]} entries, "
                             f"this program's {len(DESCRIPTOR_NAMES)}")
        self._chains: dict[str, tuple[ChainTrajectoryMsg, float, Scenario] | str] = {}
        if len(self.names) <= PRELOAD_MAX:
            # read and validated once, before any bout: 40-90 ms a chain (measured at load 5),
            # which a 0.25 s decision cannot pay at its detection
            with SemanticMemory(db, readonly=True) as mem:
                for name in self.names:
                    self._read(mem, name)

    def close(self) -> None:
        """Forget the chains read (no connection stays open between recalls)."""
        self._chains.clear()

    def __enter__(self) -> Reflex:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _chain(self, name: str) -> tuple[ChainTrajectoryMsg, float, Scenario] | str:
        """A situation's chain for the query, its fitness and the scenario it was learned on
        (read once, on a connection of the calling thread's, closed at once: SQLite's belong
        to their thread, and a bout may run on another than the reflex's maker); or why there
        is none."""
        if name not in self._chains:
            with SemanticMemory(self.db, readonly=True) as mem:
                self._read(mem, name)
        return self._chains[name]

    def _read(self, mem: SemanticMemory, name: str) -> None:
        try:
            got = mem.recall(name, self.attributes)
            learned = Scenario.model_validate(mem.scenario_of(name))
        except LookupError as err:
            self._chains[name] = str(err)
        else:
            self._chains[name] = (recalled_trajectory(got.trajectory), got.fitness, learned)

    def recall(self, scenario: Scenario) -> ReflexRecall:
        """The first of the nearest live situations' chains that passes on ``scenario`` (the
        bout's predicted scenario, t = 0 at its deadline, its start where the arm stands),
        within :attr:`reflex_s` of wall time. A chain learned from another start (further
        than :data:`START_TOLERANCE_M` / :data:`START_TOLERANCE_RAD`) is not tried."""
        t0 = time.perf_counter()
        out = ReflexRecall()
        query = describe(scenario)
        limb = scenario.limb_model()
        hand, alpha = scenario_start(scenario, limb)
        dist = distances(query, self.descriptors)
        order = np.argsort(dist, kind="stable")[:self.k]
        for i in order:
            name = self.names[int(i)]
            entry: dict[str, Any] = {"situation": name, "distance": float(dist[i])}
            out.tried.append(entry)
            got = self._chain(name)
            if isinstance(got, str):
                entry["result"] = got
                continue
            msg, fitness, learned = got
            hand0, alpha0 = scenario_start(learned, limb)
            if (np.linalg.norm(hand0 - hand) > START_TOLERANCE_M
                    or abs(alpha0 - alpha) > START_TOLERANCE_RAD):
                entry["result"] = "learned from another start than where the arm stands"
                continue
            for delay in REFLEX_DELAYS_S:
                if time.perf_counter() - t0 > self.reflex_s:
                    entry.setdefault("result", "out of time")
                    out.elapsed_s = time.perf_counter() - t0
                    return out
                check = check_chain(msg, scenario, delay)
                entry["result"] = "passes" if check.ok else check.reason
                if check.ok:
                    entry["delay_s"] = delay
                    out.situation, out.distance, out.check = name, float(dist[i]), check
                    out.trajectory, out.fitness = msg, fitness
                    out.elapsed_s = time.perf_counter() - t0
                    return out
        out.elapsed_s = time.perf_counter() - t0
        return out


@dataclass(frozen=True)
class RecordedRecall:
    """What :func:`recall_recording` found: when the attack entered and was detected, the
    deadline (the predicted scenario's t = 0), all on the recording's clock, s; and the
    reflex's answer there (its check's times from the deadline)."""

    attack_t: float
    detected_s: float
    deadline_s: float
    recall: ReflexRecall


def recall_recording(db: str, observations: Sequence[Observation], own: Scenario,
                     attributes: str, budget_s: float = DEFAULT_BUDGET_S, *,
                     k: int = DEFAULT_REFLEX_K, noise_m: float = 0.0) -> RecordedRecall | None:
    """What ``brain fence --memory DB`` would recall for a recorded motion of the opponent
    (:func:`brain.predict.read_recording`): the observations fed to the predictor until its
    first fit of the blade (the detection), the predicted scenario at the deadline (detection
    + ``budget_s``) with ``own``'s limb, start and speeds, and the reflex's recall on it —
    without its wall-time limit (this is not a bout). None when no attack is detected.

    Raises:
        ValueError: as :class:`Reflex` (no live situation for ``budget_s`` in ``db``, …).
    """
    seen = detect_observed(observations, noise_m)
    with Reflex(db, attributes, budget_s, k=k, reflex_s=1e9) as reflex:
        if seen is None:
            return None
        prediction, detected_s, attack_t = seen
        deadline = detected_s + budget_s
        scenario = predicted_scenario(prediction, own, deadline)
        return RecordedRecall(attack_t, detected_s, deadline, reflex.recall(scenario))

