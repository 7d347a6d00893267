"""Chains of maps and the parry–riposte strategy (eqs 20–25, sections 3.2–3.3).

After a motif (λk, nk) the next map M_{k+1} starts at λk at scene time nk, with the scene on its
reaction script: after a defence motif the opponent reacts as ``after_parry`` says (its blade
leaves the plane, its body steps back). A chain m1 → … → mk is a path in the strategy graph of
motifs; an attack motif ends it.

:func:`parry_riposte` evaluates the two-step strategy d1 → a2 over **every** cell λ1 of D1 (or
a sample when asked): for each, the second-order map M2(λ1), its attack set A2(λ1), and the
features of eqs 22–24, then chooses the chain that maximises the compound fitness of eq 25 for
a motivation. :func:`brain.chains.beam_chains` explores other lengths (a direct attack, or
up to three parries before the attack) by beam search.

Second-order maps need the scene after a parry at their own instant. Once the opponent's own
script has ended, that scene depends on the instant only through a shift in time, and one
reaction occupancy serves them all exactly (:func:`shift_invariant_from`). Before that, parry
instants are rounded down to bins in which the body moves by at most a quarter of a cell
(:func:`auto_bin`). The chosen chain is always re-planned on the exact reaction.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace
from typing import Any

import numba
import numpy as np
from numpy.typing import NDArray

from brain.contact import classify_series, physical_tolerance
from brain.fitness import ATTRIBUTE_THRESHOLD, PRESETS, Fitness, Motivation, fitness
from brain.gcm import (
    MapResult,
    SpeedsLike,
    compute_map,
    fast,
    scenario_start,
    spacing,
    start_cell_of,
)
from brain.handspace import occupancy
from brain.lattice import ATTACK, DEFENCE, FREE, LABEL_NAMES, Lattice, Occupancy
from brain.trajectory import Trajectory, Verification, extract, verify
from protocol.kinematics import JOINT_NAMES, feasible, forward, inverse
from protocol.scenario import Parries, Scenario, parry_instants, scene_relative_to_shoulder

Cell = tuple[int, int, int]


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


def attack_lethality(m: MapResult, occ: Occupancy) -> NDArray[np.float64]:
    """L(λ2) (eq 23's operator) of every attack cell of a map, in the order of
    ``np.flatnonzero(m.attack)``: the lethality of the occupancy interval the cell was met in."""
    flat = np.flatnonzero(m.attack.ravel())
    return _lethality(occ, flat, m.t0 + m.arrival.ravel()[flat].astype(np.float64))


def _lethality(occ: Occupancy, flat: NDArray[np.intp], times: NDArray[np.float64]
               ) -> NDArray[np.float64]:
    """The lethality of the occupancy interval that flat cell ``flat[i]`` is in at scene time
    ``times[i]`` (0 where none)."""
    if occ.lethality.size == 0 or flat.size == 0:
        return np.zeros(len(flat))
    values = _interval_values(occ.offsets, occ.t_start, occ.t_end, occ.lethality,
                              flat.astype(np.int64), times)
    return np.nan_to_num(values, nan=0.0)


def second_map_features(lat: Lattice, occ: Occupancy, speeds: SpeedsLike, cell: Cell,
                        t0: float, horizon: float, solver: str = "fast"
                        ) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
    """What eqs 22–24 need of a second-order map: ``(G over A (s since t0), L over A, |D|)``,
    A in the order of ``np.flatnonzero``. With the fast solver the march is run alone (no
    pieces, no map object): the same numbers as :func:`brain.gcm.compute_map` gives."""
    if solver != "fast":
        m = compute_map(lat, occ, speeds, cell, t0=t0, horizon=horizon, solver=solver)
        g = m.arrival.ravel()[np.flatnonzero(m.attack.ravel())].astype(np.float64)
        return g, attack_lethality(m, occ), int(m.defence.sum())
    h_hand, h_alpha = spacing(lat, speeds)
    g, lab, _ = fast.march(lat.feasible, h_hand, h_alpha, cell, t0=t0, t_max=horizon - t0,
                           occupancy=(occ.offsets, occ.t_start, occ.t_end, occ.label))
    g, lab = g.ravel(), lab.ravel()
    reached = np.isfinite(g)
    flat = np.flatnonzero((lab == ATTACK) & reached)
    n_defences = int(np.count_nonzero((lab == DEFENCE) & reached))
    return g[flat], _lethality(occ, flat, t0 + g[flat]), n_defences


def shifted(occ: Occupancy, dt: float) -> Occupancy:
    """The same occupancy ``dt`` seconds later."""
    return Occupancy(offsets=occ.offsets, t_start=occ.t_start + dt, t_end=occ.t_end + dt,
                     label=occ.label, horizon=occ.horizon + dt, height=occ.height,
                     lethality=occ.lethality)


def shift_invariant_from(scenario: Scenario) -> float:
    """The earliest parry instant from which the scene after a parry depends on the instant
    only through a shift in time (inf: never): the blade leaves at the parry, the body's own
    script has ended, and so has the subject's footwork (the maps see the objects from the
    moving shoulder). From then on one reaction occupancy, shifted, serves every parry instant
    exactly."""
    if scenario.after_parry.blade_exit_s != 0.0:
        return math.inf
    t = 0.0
    body = scenario.objects.body
    if body is not None and body.motion is not None:
        t = float(body.motion.frames[-1].t_s)
    if scenario.footwork is not None:
        t = max(t, float(scenario.footwork.frames[-1].t_s))
    return t


def auto_bin(scenario: Scenario, lattice: Lattice) -> float:
    """The rounding of parry instants before :func:`shift_invariant_from`: the time in which
    the body's own script and the footwork together move the body by a quarter of a cell
    relative to the shoulder (at least 5 ms). The blade plays no part: it leaves the plane at
    the parry, before the second map starts."""
    body = scenario.objects.body
    speed = 0.0 if body is None or body.motion is None else body.motion.max_speed(0.0)
    if scenario.footwork is not None:
        speed += scenario.footwork.max_speed()
    if speed == 0.0:
        return 0.05
    return max(0.005, 0.25 * lattice.cell_m / speed)


class ReactionOccupancies:
    """The occupancy after a parry at t_p, for many t_p, computed as few times as possible.

    For t_p at or after :func:`shift_invariant_from` one occupancy is computed and shifted,
    exactly. Before it, parry instants are rounded down to a grid of ``bin_s`` and one
    occupancy is computed per bin.
    """

    def __init__(self, scenario: Scenario, lattice: Lattice, span_s: float,
                 bin_s: float | None = None) -> None:
        if bin_s is None:
            bin_s = auto_bin(scenario, lattice)
        self.scenario, self.lattice, self.span_s, self.bin_s = scenario, lattice, span_s, bin_s
        self.invariant_from = shift_invariant_from(scenario)
        self._cache: dict[float, Occupancy] = {}
        self._reference: float | None = None
        self.computed = 0

    def _compute(self, tp: float) -> Occupancy:
        if tp not in self._cache:
            self._cache[tp] = reaction_occupancy(self.scenario, self.lattice, tp, self.span_s)
            self.computed += 1
        return self._cache[tp]

    def at(self, tp: float) -> tuple[Occupancy, float]:
        """``(occupancy, parry time it stands for)`` for a parry at ``tp``."""
        if tp >= self.invariant_from:
            if self._reference is None:
                self._reference = tp
            base = self._compute(self._reference)
            return shifted(base, tp - self._reference), tp
        b = math.floor(tp / self.bin_s) * self.bin_s
        return self._compute(b), b

    def exact(self, tp: float) -> Occupancy:
        """The reaction occupancy for exactly ``tp`` (never rounded)."""
        if tp >= self.invariant_from:
            return self.at(tp)[0]
        return reaction_occupancy(self.scenario, self.lattice, tp, self.span_s)


REACTION_START_S = 1e-6
"""The scene after a parry starts this long after its instant: at the instant itself the
parried blade is still in the plane (it leaves *at* the parry), and a second map starting there
must not see it."""


def reaction_occupancy(scenario: Scenario, lattice: Lattice, parries: Parries,
                       span: float) -> Occupancy:
    """The occupancy after the parries (one instant or several), from just after the last of
    them (:data:`REACTION_START_S`) for ``span`` s."""
    tp = max(parry_instants(parries))
    return occupancy(scenario, lattice, parry_time=parries, t_from=tp + REACTION_START_S,
                     horizon=tp + span)


def start_cell(scenario: Scenario, lattice: Lattice) -> Cell:
    """λ0: the feasible cell nearest to the scenario's start configuration."""
    hand, alpha = scenario_start(scenario, lattice.limb)
    return start_cell_of(lattice, hand, alpha)


@dataclass
class Leg:
    """One motif of the chosen chain: its trajectory and its continuous-time check."""

    trajectory: Trajectory
    verification: Verification
    parry_time: Parries

    @property
    def contact_time(self) -> float | None:
        """Scene time of the leg's first contact, s."""
        v = self.verification
        return None if v.first_contact_s is None else self.trajectory.t0 + v.first_contact_s


@dataclass
class JointTrajectory:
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

    def decimated(self, step_s: float = 0.01) -> JointTrajectory:
        """Every ``step_s`` (and the last sample), for streaming to the Avatar."""
        keep = np.unique(np.concatenate([
            np.searchsorted(self.t_s, np.arange(0.0, self.t_s[-1], step_s)),
            [len(self.t_s) - 1]]))
        return JointTrajectory(self.t_s[keep], self.joints_rad[keep], self.hand_m[keep],
                               self.alpha_rad[keep], self.parry_times_s, self.hit_time_s)

    def to_json(self) -> dict[str, object]:
        return {"t_s": self.t_s.tolist(), "joints_rad": self.joints_rad.tolist(),
                "hand_m": self.hand_m.tolist(), "alpha_rad": self.alpha_rad.tolist(),
                "parry_time_s": self.parry_time_s, "parry_times_s": list(self.parry_times_s),
                "hit_time_s": self.hit_time_s}

    @staticmethod
    def from_json(data: dict[str, Any]) -> JointTrajectory:
        """The inverse of :meth:`to_json` (also reads the two-step format of one parry)."""
        parries = data.get("parry_times_s")
        if parries is None:
            parries = [] if data.get("parry_time_s") is None else [data["parry_time_s"]]
        return JointTrajectory(np.asarray(data["t_s"], float),
                               np.asarray(data["joints_rad"], float),
                               np.asarray(data["hand_m"], float),
                               np.asarray(data["alpha_rad"], float),
                               tuple(float(p) for p in parries), float(data["hit_time_s"]))


def join(legs: Sequence[Trajectory], parry_times: Sequence[float], hit_time: float
         ) -> JointTrajectory:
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
    return JointTrajectory(np.concatenate(ts),
                           np.concatenate([first.joints] + [g.joints[1:] for g in rest]),
                           np.concatenate([first.hand] + [g.hand[1:] for g in rest]),
                           np.concatenate([first.alpha] + [g.alpha[1:] for g in rest]),
                           tuple(float(p) for p in parry_times), float(hit_time))


@dataclass
class ParryRiposte:
    """The two-step strategy over D1 and the chosen chain.

    Attributes:
        lattice: the lattice of all maps.
        m1: the first map M1 from λ0.
        d1: ``(n, 3)`` cells λ1 of D1 (all of them, or the sample asked for).
        parry_times: ``(n,)`` G_λ0(λ1), s.
        features: eqs 22–24 per λ1; ``attributes`` "I", "LV", … per λ1; ``compound`` eq 25.
        best: index into d1 of the chosen parry; −1 when no parry could be executed.
        riposte: the chosen λ2 and its riposte time G_λ1(λ2) (s) and lethality, or None.
        n_defences: ``(n,)`` |D2(λ1)|: the defence cells of each second-order map (a renewed
            attack to parry again).
        m2_best: the second-order map of the chosen parry, as executed.
        legs: the chosen chain's two legs with their continuous-time checks.
        trajectory: the legs joined into one executable motion, or None.
        timings: seconds spent per stage.
    """

    scenario: Scenario
    lattice: Lattice
    motivation: Motivation
    threshold: float
    m1: MapResult
    d1: NDArray[np.int64]
    parry_times: NDArray[np.float64]
    features: Fitness
    attributes: list[str]
    compound: NDArray[np.float64]
    best: int
    riposte: tuple[Cell, float, float] | None
    m2_best: MapResult | None
    legs: list[Leg]
    trajectory: JointTrajectory | None
    reaction_occupancies: int
    n_defences: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    timings: dict[str, float] = field(default_factory=dict)
    rejected: list[str] = field(default_factory=list)
    # what a new choice needs (see rechoose)
    _occ1: Occupancy | None = None
    _reactions: ReactionOccupancies | None = None
    _solver: str = "fast"
    _max_tries: int = 40
    _limits: NDArray[np.float64] | None = None
    _choices: dict[Any, Any] = field(default_factory=dict)

    def chosen(self) -> dict[str, object]:
        """The chosen chain as plain data (for JSON and the semantic memory)."""
        if self.best < 0 or self.riposte is None or self.trajectory is None:
            return {"motifs": [], "fitness": 0.0}
        i = self.best
        cell2, t2, leth = self.riposte
        return {
            "motifs": [
                {"kind": "defence", "cell": [int(v) for v in self.d1[i]],
                 "time_s": float(self.parry_times[i]),
                 "contact_s": self.trajectory.parry_time_s,
                 "imminence": float(self.features.imminence[i]),
                 "lethality": float(self.features.lethality[i]),
                 "versatility": float(self.features.versatility[i]),
                 "attributes": self.attributes[i]},
                {"kind": "attack", "cell": list(cell2),
                 "time_s": float(self.legs[1].trajectory.t0 + t2),
                 "contact_s": self.trajectory.hit_time_s,
                 "riposte_time_s": float(t2), "lethality": float(leth)},
            ],
            "fitness": float(self.compound[i]),
            "motivation": {"imminence": self.motivation.imminence,
                           "lethality": self.motivation.lethality,
                           "versatility": self.motivation.versatility},
        }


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


FOLLOW_THROUGH_S = {DEFENCE: 0.15, ATTACK: 0.2}
"""How long a leg may go on after reaching its cell to make the contact: a parry holds its
position and lets the blade come onto the foil; an attack carries on in its last direction."""
AFTER_CONTACT_S = {DEFENCE: 0.01, ATTACK: 0.1}
"""How long a leg goes on after its contact: the riposte starts 10 ms after the parry's
contact; the attack presses for 100 ms (the arm's tracking lags the plan by about 10 ms)."""


def _follow_through(traj: Trajectory, intended: int, lattice: Lattice) -> Trajectory:
    """The leg extended by its follow-through (:data:`FOLLOW_THROUGH_S`), sampled as the leg."""
    dt = float(traj.times[1] - traj.times[0]) if len(traj.times) > 1 else 0.001
    n = int(round(FOLLOW_THROUGH_S[intended] / dt))
    hand = np.repeat(traj.hand[-1:], n, axis=0)
    alpha = np.repeat(traj.alpha[-1:], n)
    if intended == ATTACK and len(traj.times) > 1:
        # carry on at the leg's last velocity, as far as the limb stays feasible
        k = max(1, min(len(traj.times) - 1, int(round(0.02 / dt))))
        vh = (traj.hand[-1] - traj.hand[-1 - k]) / (k * dt)
        va = (traj.alpha[-1] - traj.alpha[-1 - k]) / (k * dt)
        steps = np.arange(1, n + 1)[:, None] * dt
        hand = traj.hand[-1] + steps * vh
        alpha = traj.alpha[-1] + steps[:, 0] * va
        ok = feasible(lattice.limb, hand, alpha)
        stop = int(np.argmin(ok)) if not ok.all() else n
        hand, alpha = hand[:stop], alpha[:stop]
        hold = n - stop
        hand = np.concatenate([hand, np.repeat((hand[-1:] if stop else traj.hand[-1:]), hold,
                                                 axis=0)])
        alpha = np.concatenate([alpha, np.repeat(alpha[-1:] if stop else traj.alpha[-1:],
                                                 hold)])
    joints = inverse(lattice.limb, hand, alpha, check_limits=False, field="follow-through")
    times = traj.times[-1] + dt * np.arange(1, n + 1)
    return replace(traj, times=np.concatenate([traj.times, times]),
                   hand=np.concatenate([traj.hand, hand]),
                   alpha=np.concatenate([traj.alpha, alpha]),
                   joints=np.concatenate([traj.joints, joints]))


def _truncated(traj: Trajectory, t_end: float) -> Trajectory:
    """The leg up to ``t_end`` (s since the map's start)."""
    keep = traj.times <= t_end + 1e-12
    return replace(traj, times=traj.times[keep], hand=traj.hand[keep],
                   alpha=traj.alpha[keep], joints=traj.joints[keep])


def joint_speeds(traj: Trajectory) -> NDArray[np.float64]:
    """``(3,)`` the largest speed of each joint along a trajectory, rad/s."""
    dt = np.diff(traj.times)
    ok = dt > 0
    if not ok.any():
        return np.zeros(3)
    return np.abs(np.diff(traj.joints, axis=0)[ok] / dt[ok, None]).max(axis=0)


def _leg(m: MapResult, cell: Cell, scenario: Scenario, lattice: Lattice, occ: Occupancy,
         intended: int, parry_time: Parries,
         joint_speed_limits: NDArray[np.float64] | None = None) -> Leg | str:
    """Extract, extend by the follow-through, verify in continuous time with the bodies'
    thickness, and cut shortly after the contact; a string says why the leg was rejected."""
    try:
        traj = extract(m, cell, scenario.speeds, occupancy=occ)
    except ValueError as err:
        return f"{cell}: {err}"
    traj = _follow_through(traj, intended, lattice)
    check = verify(traj, scenario, lattice.limb, parry_time=parry_time, intended=intended,
                   tol=physical_tolerance())  # type: ignore[arg-type]
    if not check.ok:
        return f"{cell}: {check.reason}"
    if intended == ATTACK and check.intended_made:
        # the hit itself is timed on the bare lines: the foil is a cylinder with a flat end, so
        # its tip touches the body no later than the line does (and possibly not before)
        check = verify(traj, scenario, lattice.limb, parry_time=parry_time, intended=intended)
    if not check.intended_made or check.first_contact_s is None:
        return f"{cell}: the limb never makes the intended contact"
    # never before the cell is reached: the next leg starts there
    traj = _truncated(traj, max(traj.arrival_s, check.first_contact_s + AFTER_CONTACT_S[intended]))
    if joint_speed_limits is not None:
        fast = joint_speeds(traj) > joint_speed_limits
        if fast.any():
            j = int(np.argmax(fast))
            return (f"{cell}: the {JOINT_NAMES[j]} would need {joint_speeds(traj)[j]:.2f} "
                    f"rad/s, above its limit {joint_speed_limits[j]:.2f} rad/s")
    return Leg(traj, check, parry_time)


def _touches_after(traj: Trajectory, scenario: Scenario, lattice: Lattice, t_from: float,
                   parry_time: Parries) -> str | None:
    """What the limb touches after scene time ``t_from`` on the scene after the parries at
    ``parry_time``, as the (possibly moving) shoulder sees it (None: nothing) — the rest of a
    parry, once the blade has been deflected."""
    pts = forward(lattice.limb, traj.joints).points()
    times = traj.t0 + traj.times
    later = np.flatnonzero(times > t_from)
    if later.size == 0:
        return None
    scenes = [scene_relative_to_shoulder(scenario, float(times[i]), parry_time) for i in later]
    labels, _ = classify_series(pts[later], scenes, physical_tolerance())
    touched = np.flatnonzero(labels != FREE)
    if touched.size:
        i = int(touched[0])
        return f"{LABEL_NAMES[int(labels[i])]} contact at {times[later[i]]:.3f} s after the parry"
    return None


def parry_leg(m: MapResult, cell: Cell, scenario: Scenario, lattice: Lattice, occ: Occupancy,
              parries: tuple[float, ...], limits: NDArray[np.float64] | None) -> Leg | str:
    """A parry at ``cell`` of map ``m``, after the earlier ``parries``: its leg (:func:`_leg`),
    which must also touch nothing after its contact, on the scene after it, and hold at its
    cell (the next leg starts there); a string says why not."""
    leg = _leg(m, cell, scenario, lattice, occ, DEFENCE, parries or None, limits)
    if isinstance(leg, str):
        return leg
    tp = leg.contact_time
    assert tp is not None
    after = _touches_after(leg.trajectory, scenario, lattice, tp, parries + (tp,))
    if after is not None:
        return f"{cell}: {after}"
    end = lattice.nearest(leg.trajectory.hand[-1], float(leg.trajectory.alpha[-1]))
    if end != cell:
        return f"{cell}: the parry holds at {end}, not at its cell"
    return leg


def parry_riposte(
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
    max_tries: int = 40,
    joint_speed_limits: tuple[float, float, float] | None = None,
    choose: bool = True,
) -> ParryRiposte:
    """The two-step parry–riposte over D1 (section 3.3).

    Every map looks ``scenario.horizon_s`` ahead of its own start. The chosen chain is the
    parry with the best compound fitness (eq 25) whose two legs pass the continuous-time
    verification — the exact limb makes the intended contact and nothing else before it;
    candidates are tried in order of fitness (at most ``max_tries`` parries and ripostes each).

    Args:
        scenario: the situation (its ``after_parry`` script makes M2 differ from M1).
        lattice: defaults to the scenario's (r, K).
        motivation: weights of eq 25.
        solver: "fast" or "wave".
        sample: evaluate only this many cells of D1 (seeded random sample); None: all of them.
        whole_chain: imminence from G_λ0(λ1) + T(λ1) instead of T(λ1) alone.
        workers: threads for the second-order maps (default: all cores).
        parry_bin_s: rounding of parry instants when the reaction is not shift invariant
            (default :func:`auto_bin`).
        progress: called as ``progress(done, total)`` after each second-order map.
        joint_speed_limits: (shoulder, elbow, wrist) rad/s: legs that would need more are not
            chosen (the Avatar refuses them). None: not checked.
        choose: False: evaluate D1 only, choose no chain (``best`` −1; see
            :func:`brain.chains.beam_chains`, which goes on from here).
    """
    timings: dict[str, float] = {}
    t_all = time.perf_counter()
    lat = lattice or Lattice(scenario.limb_model(), scenario.lattice.r, scenario.lattice.k)
    span = scenario.horizon_s
    lam0 = start_cell(scenario, lat)

    t = time.perf_counter()
    occ1 = occupancy(scenario, lat, horizon=span)
    timings["first_occupancy_s"] = time.perf_counter() - t
    t = time.perf_counter()
    m1 = compute_map(lat, occ1, scenario.speeds, lam0, t0=0.0, horizon=span, solver=solver)
    timings["first_map_s"] = time.perf_counter() - t

    d1 = np.argwhere(m1.defence)
    if sample is not None and sample < len(d1):
        rng = np.random.default_rng(seed)
        d1 = d1[np.sort(rng.choice(len(d1), size=sample, replace=False))]
    t1 = m1.arrival[tuple(d1.T)].astype(np.float64) if len(d1) else np.zeros(0)

    t = time.perf_counter()
    reactions = ReactionOccupancies(scenario, lat, span, parry_bin_s)
    for tp in sorted(set(t1.tolist())):
        reactions.at(tp)  # fill the cache before the threads start
    timings["reaction_occupancy_s"] = time.perf_counter() - t

    def second(i: int) -> tuple[NDArray[np.float64], NDArray[np.float64], int]:
        cell = (int(d1[i, 0]), int(d1[i, 1]), int(d1[i, 2]))
        occ, tp = reactions.at(float(t1[i]))
        return second_map_features(lat, occ, scenario.speeds, cell, float(t1[i]),
                                   float(t1[i]) + span, solver)

    t = time.perf_counter()
    n = len(d1)
    times: list[NDArray[np.float64]] = [np.zeros(0)] * n
    lethal: list[NDArray[np.float64]] = [np.zeros(0)] * n
    n_defences = np.zeros(n, dtype=np.int64)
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
    compound = feats.compound(motivation)
    attrs = feats.attributes(threshold)

    t = time.perf_counter()
    limits = None if joint_speed_limits is None else np.asarray(joint_speed_limits, float)
    best, riposte, m2_best, legs, joined, rejected = (
        _choose(scenario, lat, m1, occ1, d1, compound, feats, reactions, span, solver,
                motivation, max_tries, limits)
        if choose else (-1, None, None, [], None, []))
    timings["choice_s"] = time.perf_counter() - t
    timings["total_s"] = time.perf_counter() - t_all
    return ParryRiposte(scenario=scenario, lattice=lat, motivation=motivation,
                        threshold=threshold, m1=m1, d1=d1, parry_times=t1, features=feats,
                        attributes=attrs, compound=compound, best=best, riposte=riposte,
                        m2_best=m2_best, legs=legs, trajectory=joined,
                        reaction_occupancies=reactions.computed, n_defences=n_defences,
                        timings=timings,
                        rejected=rejected, _occ1=occ1, _reactions=reactions, _solver=solver,
                        _max_tries=max_tries, _limits=limits)


def rechoose(result: ParryRiposte, motivation: Motivation, require: str = "") -> ParryRiposte:
    """The same evaluation of D1 with the chain chosen for another motivation (eq 25's
    weights change; the maps and the features do not), among the motifs whose attributes
    include every letter of ``require``."""
    assert result._occ1 is not None and result._reactions is not None
    compound = result.features.compound(motivation)
    best, riposte, m2_best, legs, joined, rejected = _choose(
        result.scenario, result.lattice, result.m1, result._occ1, result.d1, compound,
        result.features, result._reactions, result.scenario.horizon_s, result._solver,
        motivation, result._max_tries, result._limits,
        np.array([set(require) <= set(a) for a in result.attributes], dtype=bool),
        result._choices)
    return replace(result, motivation=motivation, compound=compound, best=best,
                   riposte=riposte, m2_best=m2_best, legs=legs, trajectory=joined,
                   rejected=rejected)


def _choose(scenario: Scenario, lat: Lattice, m1: MapResult, occ1: Occupancy,
            d1: NDArray[np.int64], compound: NDArray[np.float64], feats: Fitness,
            reactions: ReactionOccupancies, span: float, solver: str,
            motivation: Motivation, max_tries: int,
            limits: NDArray[np.float64] | None = None,
            allowed: NDArray[np.bool_] | None = None,
            cache: dict[Any, Any] | None = None
            ) -> tuple[int, tuple[Cell, float, float] | None, MapResult | None, list[Leg],
                       JointTrajectory | None, list[str]]:
    """The best executable chain: parries by compound fitness, then ripostes by
    :func:`riposte_order`, each leg verified in continuous time."""
    order = [int(i) for i in np.argsort(-compound, kind="stable")
             if feats.n_attacks[i] > 0 and (allowed is None or allowed[i])]
    # the riposte order depends on the imminence and lethality weights only
    key = (tuple(order[:max_tries]), motivation.imminence, motivation.lethality)
    if cache is not None and key in cache:
        return cache[key]
    found = _first_executable(scenario, lat, m1, occ1, d1, reactions, span, solver, motivation,
                              max_tries, limits, order)
    if cache is not None:
        cache[key] = found
    return found


def _first_executable(scenario: Scenario, lat: Lattice, m1: MapResult, occ1: Occupancy,
                      d1: NDArray[np.int64], reactions: ReactionOccupancies, span: float,
                      solver: str, motivation: Motivation, max_tries: int,
                      limits: NDArray[np.float64] | None, order: list[int]
                      ) -> tuple[int, tuple[Cell, float, float] | None, MapResult | None,
                                 list[Leg], JointTrajectory | None, list[str]]:
    rejected: list[str] = []
    for i in order[:max_tries]:
        cell1 = (int(d1[i, 0]), int(d1[i, 1]), int(d1[i, 2]))
        first = parry_leg(m1, cell1, scenario, lat, occ1, (), limits)
        if isinstance(first, str):
            rejected.append(f"parry {first}")
            continue
        # the reaction starts at the parry's first contact; the riposte where the parry ends
        tp = first.contact_time
        assert tp is not None
        t_end = first.trajectory.t0 + float(first.trajectory.times[-1])
        occ2 = reactions.exact(tp)
        m2 = compute_map(lat, occ2, scenario.speeds, cell1, t0=t_end, horizon=t_end + span,
                         solver=solver)
        for cell2, g2, leth in riposte_order(m2, attack_lethality(m2, occ2), motivation
                                             )[:max_tries]:
            second = _leg(m2, cell2, scenario, lat, occ2, ATTACK, tp, limits)
            if isinstance(second, str):
                rejected.append(f"riposte after {cell1}: {second}")
                continue
            hit = second.contact_time
            assert hit is not None
            joined = join([first.trajectory, second.trajectory], [tp], hit)
            return i, (cell2, g2, leth), m2, [first, second], joined, rejected
        rejected.append(f"parry {cell1}: no riposte passes the verification")
    return -1, None, None, [], None, rejected


def features_at_maximum(result: ParryRiposte) -> dict[str, Cell]:
    """The cell of D1 where each feature peaks (the paper: they peak in different places)."""
    out = {}
    for name in ("imminence", "lethality", "versatility"):
        v = getattr(result.features, name)
        i = int(np.argmax(v))
        out[name] = (int(result.d1[i, 0]), int(result.d1[i, 1]), int(result.d1[i, 2]))
    return out
