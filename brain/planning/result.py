"""The result of planning: the chain's joined motion and the :class:`Plan`.

:class:`ChainTrajectory` is the chosen chain's legs joined into one executable joint motion;
on the wire (``chain.json``, the memory, ``brain memory recall --out``) it is
:class:`protocol.messages.ChainTrajectoryMsg`, shaped like ROS ``trajectory_msgs/
JointTrajectory`` (:meth:`ChainTrajectory.to_message`); the old format of ``t_s`` /
``joints_rad`` arrays is still read (:meth:`ChainTrajectory.from_wire`).

:class:`Plan` is the one result type of the planners, for chains of 1 to 4 motifs; its
:meth:`Plan.to_model` is :class:`protocol.messages.PlannedChain`.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from brain.fitness import Fitness, Motivation
from brain.gcm import MapResult
from brain.lattice import Lattice
from brain.planning.context import Cell, PlanningContext
from brain.planning.evaluation import D1Evaluation
from brain.planning.legs import CHECKS, Leg, Rejection
from brain.trajectory import Trajectory
from protocol.kinematics import JOINT_NAMES, Limb, forward
from protocol.messages import (
    ChainTrajectoryMsg,
    JointTrajectoryPointMsg,
    PlannedChain,
    PlannedMotif,
)
from protocol.scenario import Scenario


@dataclass
class ChainTrajectory:
    """The chain's legs joined into one executable motion, in scene time from 0.

    Attributes:
        t_s: ``(n,)`` s; joints_rad ``(n, 3)``; hand_m ``(n, 2)``; alpha_rad ``(n,)``.
        parry_times_s: planned instants of the parries (first contact of each defence leg), s;
            empty for a direct attack.
        hit_time_s: planned instant of the hit, s.
    """

    t_s: NDArray[np.float64]
    joints_rad: NDArray[np.float64]
    hand_m: NDArray[np.float64]
    alpha_rad: NDArray[np.float64]
    parry_times_s: tuple[float, ...]
    hit_time_s: float

    @property
    def parry_time_s(self) -> float | None:
        """The first parry's planned instant, s (None for a direct attack)."""
        return self.parry_times_s[0] if self.parry_times_s else None

    def decimated(self, step_s: float = 0.01) -> ChainTrajectory:
        """Every ``step_s`` (and the last sample), for streaming to the Avatar."""
        keep = np.unique(np.concatenate([
            np.searchsorted(self.t_s, np.arange(0.0, self.t_s[-1], step_s)),
            [len(self.t_s) - 1]]))
        return ChainTrajectory(self.t_s[keep], self.joints_rad[keep], self.hand_m[keep],
                               self.alpha_rad[keep], self.parry_times_s, self.hit_time_s)

    def velocities(self) -> NDArray[np.float64]:
        """``(n, 3)`` joint velocities, rad/s (finite differences; 0 for a single point)."""
        if len(self.t_s) < 2:
            return np.zeros_like(self.joints_rad)
        return np.gradient(self.joints_rad, self.t_s, axis=0)

    def to_message(self, velocities: bool = True) -> ChainTrajectoryMsg:
        """The wire form (ROS ``JointTrajectory``-shaped)."""
        vel = self.velocities() if velocities else None
        points = [JointTrajectoryPointMsg(
            positions=[float(v) for v in q],
            velocities=None if vel is None else [float(v) for v in vel[i]],
            time_from_start_s=float(t)) for i, (t, q) in enumerate(zip(self.t_s,
                                                                        self.joints_rad,
                                                                        strict=True))]
        return ChainTrajectoryMsg(joint_names=list(JOINT_NAMES), points=points,
                                  parry_times_s=list(self.parry_times_s),
                                  hit_time_s=float(self.hit_time_s))

    @staticmethod
    def from_message(msg: ChainTrajectoryMsg, limb: Limb) -> ChainTrajectory:
        """The inverse of :meth:`to_message`; the hand follows from ``limb`` (eq 16)."""
        if list(msg.joint_names) != list(JOINT_NAMES):
            order = {n: i for i, n in enumerate(msg.joint_names)}
            missing = [n for n in JOINT_NAMES if n not in order]
            if missing:
                raise ValueError(f"joint_names: {', '.join(missing)} missing")
            idx = [order[n] for n in JOINT_NAMES]
        else:
            idx = [0, 1, 2]
        q = np.array([[p.positions[i] for i in idx] for p in msg.points], dtype=float)
        t = np.array([p.time_from_start_s for p in msg.points], dtype=float)
        hand = np.asarray(forward(limb, q).hand, dtype=float).reshape(len(t), 2)
        return ChainTrajectory(t, q, hand, q[:, 2].copy(), tuple(msg.parry_times_s),
                               float(msg.hit_time_s))

    def to_json(self) -> dict[str, object]:
        """The old format (arrays of ``t_s``, ``joints_rad``, ``hand_m``, ``alpha_rad``)."""
        return {"t_s": self.t_s.tolist(), "joints_rad": self.joints_rad.tolist(),
                "hand_m": self.hand_m.tolist(), "alpha_rad": self.alpha_rad.tolist(),
                "parry_time_s": self.parry_time_s, "parry_times_s": list(self.parry_times_s),
                "hit_time_s": self.hit_time_s}

    @staticmethod
    def from_json(data: dict[str, Any]) -> ChainTrajectory:
        """The inverse of :meth:`to_json` (also reads the two-step format of one parry)."""
        parries = data.get("parry_times_s")
        if parries is None:
            parries = [] if data.get("parry_time_s") is None else [data["parry_time_s"]]
        return ChainTrajectory(np.asarray(data["t_s"], float),
                               np.asarray(data["joints_rad"], float),
                               np.asarray(data["hand_m"], float),
                               np.asarray(data["alpha_rad"], float),
                               tuple(float(p) for p in parries), float(data["hit_time_s"]))

    @staticmethod
    def wire(data: dict[str, Any]) -> ChainTrajectoryMsg:
        """Either format, as the wire model (validated): the ROS-shaped one as it is, the
        old arrays converted."""
        if "joint_names" in data:
            return ChainTrajectoryMsg.model_validate(data)
        return ChainTrajectory.from_json(data).to_message()


def join(legs: Sequence[Trajectory], parry_times: Sequence[float], hit_time: float
         ) -> ChainTrajectory:
    """Legs in scene time, each starting where and when the one before ends."""
    ts = [legs[0].t0 + legs[0].times]
    for prev, leg in zip(legs, legs[1:], strict=False):
        t = leg.t0 + leg.times
        end = prev.t0 + prev.times[-1]
        if abs(t[0] - end) > 1e-9:
            raise ValueError(f"join: a leg starts at {t[0]:.4f} s, the one before ends at "
                             f"{end:.4f} s")
        ts.append(t[1:])
    first, rest = legs[0], legs[1:]
    return ChainTrajectory(np.concatenate(ts),
                           np.concatenate([first.joints] + [g.joints[1:] for g in rest]),
                           np.concatenate([first.hand] + [g.hand[1:] for g in rest]),
                           np.concatenate([first.alpha] + [g.alpha[1:] for g in rest]),
                           tuple(float(p) for p in parry_times), float(hit_time))


@dataclass
class Plan:
    """A chain of ``steps`` motifs chosen over the evaluated candidates.

    Attributes:
        context: the planning context of every map.
        motivation: eq 25's weights; ``require`` the attribute letters the chosen motif had to
            have ("" for none).
        steps: motifs per chain (parries + 1); beam: the beam width (steps 3 and 4).
        m1: the first map M1 from λ0.
        evaluation: the evaluation of D1 (None for a direct attack).
        prefixes: the cells of each candidate prefix of ``steps − 1`` parries (one empty
            prefix for a direct attack; the cells of D1 for two steps); ``prefix_times`` their
            planned parry instants, s.
        features: eqs 22–24 per prefix; ``compound`` eq 25; ``attributes`` "I", "LV", ….
        best: index into ``prefixes`` of the chosen chain; −1 when none could be executed.
        legs: the chosen chain's legs (its parries, then its attack) with their checks.
        attack: the chosen attack cell, its time in its map (s) and its lethality.
        last_map: the map the attack was chosen in (the re-planned M2 of two steps).
        trajectory: the legs joined into one executable motion, or None.
        maps: re-planned maps computed by the beam search (beyond the evaluation's).
        rejected: why candidates were refused, in the order tried.
        timings: seconds per stage.
    """

    context: PlanningContext
    motivation: Motivation
    steps: int
    m1: MapResult
    evaluation: D1Evaluation | None
    prefixes: list[tuple[Cell, ...]]
    prefix_times: list[tuple[float, ...]]
    features: Fitness
    compound: NDArray[np.float64]
    attributes: list[str]
    threshold: float
    best: int
    legs: list[Leg]
    attack: tuple[Cell, float, float] | None
    last_map: MapResult | None
    trajectory: ChainTrajectory | None
    beam: int = 0
    maps: int = 0
    require: str = ""
    max_tries: int = 40
    rejected: list[Rejection] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)

    # -- the situation
    @property
    def scenario(self) -> Scenario:
        return self.context.scenario

    @property
    def lattice(self) -> Lattice:
        return self.context.lattice

    # -- the two-step view (the names of the paper's section 3.3)
    @property
    def first(self) -> D1Evaluation | None:
        """The evaluation of D1 the chain started from (None for a direct attack)."""
        return self.evaluation

    def _d1(self) -> D1Evaluation:
        if self.evaluation is None:
            raise AttributeError("a direct attack has no D1")
        return self.evaluation

    @property
    def d1(self) -> NDArray[np.int64]:
        return self._d1().d1

    @property
    def parry_times(self) -> NDArray[np.float64]:
        return self._d1().parry_times

    @property
    def n_defences(self) -> NDArray[np.int64]:
        return self._d1().n_defences

    @property
    def reaction_occupancies(self) -> int:
        return self._d1().reaction_occupancies

    @property
    def riposte(self) -> tuple[Cell, float, float] | None:
        return self.attack

    @property
    def m2_best(self) -> MapResult | None:
        return self.last_map if self.steps == 2 else None

    # -- reports
    def to_model(self, with_trajectory: bool = False) -> PlannedChain:
        """The chosen chain as :class:`protocol.messages.PlannedChain`."""
        if self.best < 0 or self.trajectory is None or self.attack is None:
            return PlannedChain(steps=self.steps)
        i = self.best
        motifs = [PlannedMotif(kind="defence", cell=cell, time_s=float(self.prefix_times[i][k]),
                               contact_s=self.trajectory.parry_times_s[k])
                  for k, cell in enumerate(self.prefixes[i])]
        feats: dict[str, float | str] = {
            "imminence": float(self.features.imminence[i]),
            "lethality": float(self.features.lethality[i]),
            "versatility": float(self.features.versatility[i]),
            "attributes": self.attributes[i]}
        if motifs:  # the features are those of the last parry, as in the two-step chain
            motifs[-1] = motifs[-1].model_copy(update=feats)
        cell, g, leth = self.attack
        last = self.legs[-1].trajectory
        motifs.append(PlannedMotif(kind="attack", cell=cell, time_s=float(last.t0 + g),
                                   contact_s=self.trajectory.hit_time_s,
                                   riposte_time_s=float(g), lethality=float(leth)))
        m = self.motivation
        return PlannedChain(
            steps=self.steps, motifs=motifs, fitness=float(self.compound[i]), features=feats,
            motivation={"imminence": m.imminence, "lethality": m.lethality,
                        "versatility": m.versatility},
            trajectory=self.trajectory.to_message() if with_trajectory else None)

    def chosen(self) -> dict[str, Any]:
        """The chosen chain as plain data (for JSON and the semantic memory)."""
        return self.to_model().model_dump(mode="json", exclude_none=True,
                                          exclude={"trajectory"})

    def why_none(self) -> list[str]:
        """Why no chain executes, one line per reason with counts (empty when one does)."""
        if self.trajectory is not None:
            return []
        lines = []
        ev = self.evaluation
        if ev is not None:
            with_a = int((ev.features.n_attacks > 0).sum())
            lines.append(f"{len(ev.d1)} cells in D1, {with_a} with an attack in their "
                         "second-order map")
            if self.require:
                ok = int((ev.allowed(self.require) & (ev.features.n_attacks > 0)).sum())
                lines.append(f"{ok} of them with the attributes {self.require}")
        elif self.steps == 1:
            lines.append(f"{int(self.m1.attack.sum())} attack cells in the first map")
        counts = Counter((r.stage.split(" (")[0].split(" after")[0], r.check)
                         for r in self.rejected)
        for (stage, check), n in sorted(counts.items(), key=lambda kv: -kv[1]):
            lines.append(f"{n} × {stage}: {CHECKS.get(check, check)}")
        return lines
