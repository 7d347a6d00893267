"""Fencing in real time against an opponent the brain only observes (issue 16, parts 4 and 6;
a first version).

``brain fence --avatar URL [--bouts N] [--json]``, per bout:

0. **take guard** (``--guard``, default en garde as the shipped scenarios start);
1. **wait** for the scene clock to start (whoever starts it: ``POST /v1/scene/start``, the
   opponent, a tracker whose poses begin to arrive);
2. **watch**: every telemetry frame's ``opponent`` observation goes to a
   :class:`brain.predict.Predictor` (the script is never read: the Avatar may withhold it,
   ``PUT /v1/scene?observe_only=true``, and the brain asks for nothing but the telemetry, the
   robot's description and the scene's clock and horizon);
3. **detect**: the attack is detected at the frame from which the predictor has a fit of the
   blade (:data:`brain.predict.MIN_BLADE_FRAMES` frames of it);
4. **recall, with ``--memory``** (issue 20, :mod:`brain.reflex`): the chains of the nearest
   live situations of the memory are checked in continuous time on the prediction (below)
   for up to ``--reflex-s``; one that passes is streamed whole and the planner is not asked;
   **decide, anytime** (issue 16 part 3): the prediction becomes a scenario whose t = 0 is
   the *deadline* — the detection instant plus the decision budget (``--budget-s``, default
   0.25 s) — with the arm where it stands now. The anytime planner
   (:class:`brain.planning.anytime.AnytimePlanner`, built and warmed once before the first
   bout: the lattice, its cell geometry, the kernels) chooses a parry from the first map
   alone and verifies it in continuous time;
5. **act, or refuse a stale plan** (part 6): the parry is streamed at once on
   ``/v1/ws/trajectory`` (:class:`brain.client.TrajectoryStream`; the arm holds where it is
   until the deadline, then moves) — unless the deadline is already too near, when nothing
   is sent and the bout reports ``late``. While the arm moves, the planner computes the
   second-order map from the chosen parry on the exact scene after it and picks a riposte;
   its points follow the parry's on the same stream, so the chain is one continuous
   motion. A riposte ready too late to stream, or none that executes, is not sent: the arm
   holds the parry, and the bout says so. The stream's watchdog halts the arm if the brain
   falls silent;
6. **re-plan** (parts 2 and 6): the riposte is planned on a thread of its own, and the bout
   goes on watching. When the observations leave the prediction the chain was planned on
   (a re-plan trigger, :class:`brain.predict.Update`) and the predictor has a new fit, a new
   parry and riposte are planned from a point of the streamed chain not yet sent (the
   stream's lead plus the budget ahead), and they replace the rest of it on the same
   stream (:meth:`brain.client.TrajectoryStream.replace_after`): the arm never leaves the
   motion it was sent, the new lead-in keeps the joints' speed limits (the Avatar checks
   them again), and a new chain that cannot take over in time is not sent: the old one goes
   on, without its riposte if that was still being planned. At most
   :data:`MAX_SWITCHES` a bout; none that would take over after the planned parry;
7. **report**: detection time (scene clock), ``decision_latency_s`` (wall clock from the
   detection frame's arrival to the first point of the chain sent on the stream, or to the
   moment the brain gave up), ``planning_s`` (the parry's stage) and ``riposte_s`` (the
   riposte's), the planned parry and hit against what happened, judged on the Avatar's
   contact events as ``brain run`` does (:func:`brain.run.judge`).

Known limits, reported rather than hidden: a re-plan is the anytime planner's first verified
parry on the new fit, and it starts only once the stream's points already sent have been
played (about 0.2 s, plus the budget). The latency figures are ``bench/bench_fence.py``'s
(docs/anytime.md).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from brain.client import (
    AvatarClient,
    AvatarError,
    TelemetryRecorder,
    TrajectoryStream,
    steady_memory,
)
from brain.footwork import footwork_from, footwork_velocities, lunge
from brain.planning.anytime import AnytimePlanner, lead_in, live_planner, warm_lattice
from brain.planning.context import check_lattice_size
from brain.planning.result import ChainTrajectory
from brain.predict import Observation, Prediction, Predictor, predicted_scenario
from brain.reflex import DEFAULT_REFLEX_K, DEFAULT_REFLEX_S, Reflex
from brain.run import judge, move_to
from protocol.kinematics import JOINT_NAMES, Limb, forward
from protocol.messages import (
    MAX_BOUT_SAMPLES,
    BladeSample,
    BoutAnnotation,
    BoutPhase,
    ContactEvent,
    FoilSample,
    RobotInfo,
    Telemetry,
    TrajectoryPoint,
)
from protocol.scenario import Footwork, Scenario, load_scenario
from protocol.settings import config_dir

DEFAULT_BUDGET_S = 0.25
GUARD_JOINTS = (-0.9, 2.0, 1.03)
"""En garde (the shipped scenarios' start): hand at (0.24, -0.08) m, foil 45° down-forward."""
STREAM_STEP_S = 0.01
FIRST_POINT_S = 0.01
"""The stream's first point — the arm where it stands — is at this time of the stream's
clock, s: sent at once, it is the first point of the chain streamed (the decision)."""
OPEN_MARGIN_S = 0.03
"""A parry is streamed only if the stream can open this long before its start, s."""
SWITCH_GAP_S = 0.02
"""A chain switched to while another streams (a re-plan) starts this long after the point of
the old one where it takes over, s: the lead-in to its first cell."""
MAX_SWITCHES = 2
"""At most this many switches to a new chain in a bout, in at most twice as many tries."""
PARRY_RESERVE_S = 0.02
"""The parry's search gives up this long before the stream must open (:data:`OPEN_MARGIN_S`
before the deadline), s: time for the one leg of a graze taken when no deeper parry was found
(a leg's verification, ~10–20 ms)."""
STALE_MARGIN_S = 0.02
"""The riposte is streamed only if its first point is still this far ahead of the stream's
clock, s; later, the arm holds the parry (part 6: no stale plan)."""
DEFAULT_REFLEX_ATTRIBUTES = "I"
"""``--attributes``' default: imminence alone, the query a situation most often has a chain
for (the memory learns one chain per combination of attributes, and a combination needs a
parry with all of them)."""
IDLE_END_S = 1.0
"""A bout ends once its clock has not moved on for this long, s (a tracker gone quiet)."""
BASE_REST_M = 0.002
"""Before a bout with a lunge the base is brought back to its start on the piste (where the
scene's coordinates have the shoulder at rest) when it stands further than this, m."""
BASE_SETTLE_S = 10.0
"""The longest a bout waits for the base to come to rest (before it, after the lunge), s."""
PREDICTION_SAMPLES = 8
"""The predicted blade is shown on the live page at this many instants."""
PREDICTION_SHOWN_S = 1.0
"""… from the detection to the planned parry, or this long after the detection, s."""


class BoutBoard:
    """Tells the Avatar what the brain decided, for the live page (``PUT /v1/bout``, issue 16
    part 7), off the decision path: :meth:`post` only hands the annotation to a thread of
    its own, with its own connection, that sends the latest one (an older one still waiting
    is dropped). A failure is told once on stderr and never stops the bout (an Avatar
    without the route, a dropped connection)."""

    def __init__(self, base_url: str, token: str | None = None) -> None:
        self.base_url, self.token = base_url, token
        self._pending: BoutAnnotation | None = None
        self._cond = threading.Condition()
        self._closed = False
        self.sent = 0
        self.error: str | None = None
        self._thread = threading.Thread(target=self._run, name="bout-board", daemon=True)
        self._thread.start()

    def post(self, annotation: BoutAnnotation) -> None:
        with self._cond:
            self._pending = annotation
            self._cond.notify()

    def close(self, timeout_s: float = 5.0) -> None:
        """Send what is pending, then stop."""
        with self._cond:
            self._closed = True
            self._cond.notify()
        self._thread.join(timeout=timeout_s)

    def _run(self) -> None:
        with AvatarClient(self.base_url, token=self.token, timeout_s=2.0,
                          connect_retries=1) as client:
            while True:
                with self._cond:
                    while self._pending is None and not self._closed:
                        self._cond.wait()
                    note, self._pending = self._pending, None
                    if note is None:
                        return
                try:
                    client.put_bout(note)
                    self.sent += 1
                except (AvatarError, ValueError) as err:  # ValueError: an answer misread
                    if self.error is None:
                        self.error = str(err)
                        print(f"brain fence: the live page is not told of the bout: {err}",
                              file=sys.stderr, flush=True)


@dataclass
class BoutReport:
    """One bout, as ``brain fence`` prints it (``--json``: one object per bout)."""

    bout: int
    detected: bool = False
    detection_t_s: float | None = None
    """Scene time of the frame at which the attack was detected, s."""
    decision_latency_s: float | None = None
    """Wall clock from the detection frame's arrival to the first point streamed (or to the
    plan's end when it came too late to stream), s."""
    planning_s: float | None = None
    """The parry's stage of the anytime planner (detection to a verified parry), s."""
    riposte_s: float | None = None
    """The riposte's stage (while the arm moves to the parry), s."""
    source: str = "planner"
    """"planner" (the anytime planner's chain) or "memory" (the reflex's, ``--memory``)."""
    recall_s: float | None = None
    """The reflex's recall (``--memory``), s: spent before the planner when it fails."""
    recalled: str | None = None
    """The live situation whose chain the reflex streamed."""
    recall_tried: list[dict[str, Any]] = field(default_factory=list)
    """The reflex's candidates: situation, distance, and "passes" or why not."""
    budget_s: float = DEFAULT_BUDGET_S
    late: bool = False
    streamed: bool = False
    predicted_kind: str | None = None
    replan_triggers: int = 0
    switches: int = 0
    """Times the brain switched to a new chain while one streamed (re-plan triggers)."""
    switched_at_s: list[float] = field(default_factory=list)
    """Scene times of the frames on which it re-planned and switched, s."""
    planned_parry_s: float | None = None
    planned_hit_s: float | None = None
    parry_s: float | None = None
    hit_s: float | None = None
    lethality: float | None = None
    ok: bool = False
    problems: list[str] = field(default_factory=list)
    figure: str | None = None
    """The bout's figure (``--figures``), when written."""
    lunge_m: float | None = None
    """The base's advance planned with the chain and driven from its deadline (``--lunge``),
    m; None: the base stood still."""
    lunge_s: float | None = None
    """Over how long, s."""
    lunge_delay_s: float | None = None
    """How long after the deadline it started, s."""

    def lines(self) -> list[str]:
        out = [f"bout {self.bout}"]
        if not self.detected:
            out.append("  no attack seen")
        else:
            out.append(f"  attack detected at t = {self.detection_t_s:.3f} s "
                       f"({self.predicted_kind} predicted)")
            planning = ("" if self.planning_s is None
                        else f"parry chosen in {self.planning_s:.3f} s, ")
            if self.recall_s is not None:
                planning = (f"recalled from {self.recalled} in {self.recall_s:.3f} s, "
                            if self.source == "memory" else
                            f"nothing recalled in {self.recall_s:.3f} s, ") + planning
            riposte = ("" if self.riposte_s is None
                       else f", riposte chosen {self.riposte_s:.3f} s later")
            latency = ("n/a" if self.decision_latency_s is None
                       else f"{self.decision_latency_s:.3f} s")
            out.append(f"  decision latency {latency} ({planning}budget "
                       f"{self.budget_s:.3f} s{riposte})"
                       + (": too late, no stale plan sent" if self.late else ""))
        if self.switches:
            when = ", ".join(f"{t:.3f}" for t in self.switched_at_s)
            out.append(f"  re-planned while streaming: switched to a new chain at t = {when} s "
                       f"({self.replan_triggers} re-plan triggers)")
        if self.planned_parry_s is not None:
            hit_at = ("none" if self.planned_hit_s is None
                      else f"{self.planned_hit_s:.3f} s")
            out.append(f"  planned parry at {self.planned_parry_s:.3f} s, hit at {hit_at}")
        if self.lunge_m is not None:
            out.append(f"  lunged {self.lunge_m:.3f} m on the base over {self.lunge_s:.2f} s, "
                       f"from {self.lunge_delay_s:.2f} s after the deadline")
        happened = "none" if self.parry_s is None else f"{self.parry_s:.3f} s"
        hit = "none" if self.hit_s is None else f"{self.hit_s:.3f} s"
        leth = "" if self.lethality is None else f" (lethality {self.lethality:.2f})"
        out.append(f"  happened: parry {happened}, hit {hit}{leth}")
        out += [f"  {p}" for p in self.problems]
        out.append("  outcome: " + ("the planned parry and riposte happened" if self.ok
                                     else "not as planned"))
        if self.figure is not None:
            out.append(f"  figure: {self.figure}")
        return out

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def own_scenario(client: AvatarClient, horizon_s: float, speeds: tuple[float, float],
                 lattice: tuple[int, int], joints: tuple[float, float, float]) -> Scenario:
    """The brain's own side, from the Avatar's description of the robot (limb, joint
    limits), the arm where it stands, and the brain's own speeds and lattice; no opponent."""
    return own_scenario_of(client.robot(), horizon_s, speeds, lattice, joints)


def own_scenario_of(robot: RobotInfo, horizon_s: float, speeds: tuple[float, float],
                    lattice: tuple[int, int], joints: tuple[float, float, float]) -> Scenario:
    """:func:`own_scenario` from a description of the robot already fetched."""
    limits = {j.name: (j.lower_rad, j.upper_rad) for j in robot.joints}
    return Scenario.model_validate({
        "name": "fence", "start": {"joints_rad": list(joints)},
        "limb": {"upper_arm_m": robot.limb.upper_arm_m, "forearm_m": robot.limb.forearm_m,
                 "foil_m": robot.limb.foil_m, "limits_rad": limits},
        "speeds": {"hand_m_s": speeds[0], "wrist_rad_s": speeds[1]},
        "lattice": {"r": lattice[0], "k": lattice[1]}, "horizon_s": horizon_s})


def joints_of(frame: Telemetry) -> tuple[float, float, float]:
    by_name = {j.name: j.position_rad for j in frame.joints}
    return (by_name[JOINT_NAMES[0]], by_name[JOINT_NAMES[1]], by_name[JOINT_NAMES[2]])


def stop_if_moving(client: AvatarClient, trajectory_id: str | None) -> bool:
    """Part 6: halt the arm when a motion of the brain's is under way (the emergency stop,
    the one command that needs no state); whether it did."""
    if trajectory_id is None:
        return False
    if client.trajectory(trajectory_id).state != "running":
        return False
    client.stop()
    return True


class Bout:
    """One bout on a live Avatar (module docstring).

    ``planner``: the anytime planner (:class:`brain.planning.anytime.AnytimePlanner`, built
    and warmed from the Avatar's robot when None) or any object with its two methods
    ``parry(scenario)`` (an object with ``trajectory()``: the first part of the chain to
    stream, or None) and ``riposte(choice, give_up_at=)`` (an object with ``trajectory``: the
    whole chain, or None; ``give_up_at``: the ``time.monotonic()`` instant past which a
    riposte could no longer be streamed) — tests pass doubles."""

    def __init__(self, client: AvatarClient, index: int, *, budget_s: float = DEFAULT_BUDGET_S,
                 speeds: tuple[float, float] = (0.3, 2.0), lattice: tuple[int, int] = (32, 32),
                 noise_m: float = 0.0, timeout_s: float = 60.0,
                 planner: Any = None,
                 guard: tuple[float, float, float] | None = GUARD_JOINTS,
                 on_watch: Callable[[int], None] | None = None,
                 reflex: Reflex | None = None,
                 board: BoutBoard | None = None,
                 lunge: tuple[float, ...] | None = None) -> None:
        self.client = client
        self.report = BoutReport(bout=index, budget_s=budget_s)
        self.speeds, self.lattice = speeds, lattice
        self.predictor = Predictor(noise_m=noise_m)
        self.timeout_s = timeout_s
        self.planner = planner
        self.guard = guard
        # the streamed chain's deadline (scene time) and the stream's t = 0 on its clock
        self._deadline = self._origin = math.nan
        # the chain streamed (None: none yet), and the riposte's stage on its thread: a
        # switch to a new chain bumps the generation, and a riposte found for an older one
        # is not streamed
        self._lock = threading.Lock()
        self._generation = 0
        self._chain: ChainTrajectory | None = None
        self._riposte: tuple[threading.Thread, threading.Event] | None = None
        self._riposte_streamed = False
        self._riposte_error: BaseException | None = None
        # for the bout's figure: each chain streamed (label, deadline, chain, prediction),
        # the telemetry and the Avatar's contact events
        self.plans: list[list[Any]] = []
        self.frames: list[Telemetry] = []
        self.events: list[ContactEvent] = []
        # told the bout's number once the arm is on guard and the telemetry is watched (an
        # opponent that starts the clock then is seen from its first frame)
        self.on_watch = on_watch
        # the memory as a reflex (brain.reflex): a whole chain recalled before the planner
        self.reflex = reflex
        self.stream: TrajectoryStream | None = None
        # the live page's account of the bout (None: nobody is told)
        self.board = board
        self.limb: Limb | None = None  # the Avatar's, once the bout runs
        self._shown: dict[str, Any] = {}
        # the base's advance (length m, duration s, delay s after the deadline; the delay 0
        # when not given) planned with every chain (None: the base stands still); once
        # driven, its footwork on the scene clock and the thread that drives it
        self.lunge = None if lunge is None else (
            float(lunge[0]), float(lunge[1]), float(lunge[2]) if len(lunge) > 2 else 0.0)
        self._footwork: Footwork | None = None
        self._base: threading.Thread | None = None
        self._base_error: str | None = None

    def _tell(self, phase: BoutPhase, **shown: Any) -> None:
        """Post the bout's state to the board (off the decision path), adding ``shown`` (the
        predicted blade, the chain) to what was shown before."""
        if self.board is None:
            return
        self._shown.update(shown)
        rep = self.report
        self.board.post(BoutAnnotation(
            bout=rep.bout, phase=phase, budget_s=rep.budget_s,
            detection_t_s=rep.detection_t_s, decision_latency_s=rep.decision_latency_s,
            predicted_kind=rep.predicted_kind,  # type: ignore[arg-type]
            planned_parry_s=rep.planned_parry_s, planned_hit_s=rep.planned_hit_s,
            parry_s=rep.parry_s, hit_s=rep.hit_s,
            ok=rep.ok if phase == "over" else None,
            problems=[p[:300] for p in rep.problems[:10]], **self._shown))

    def figure(self, path: Path) -> Path:
        """The bout as observed, planned and played (:func:`brain.plots.bout_figure`)."""
        from brain.plots import bout_figure  # matplotlib: only when a figure is asked for

        rep = self.report
        assert self.limb is not None, "the bout has not run"
        title = (f"bout {rep.bout}: " + ("as planned" if rep.ok else "not as planned")
                 + (f", {rep.switches} re-plan(s)" if rep.switches else ""))
        return bout_figure(self.frames, [tuple(p) for p in self.plans], self.events,
                           self.limb, path, title)

    def _chain_shown(self, chain: ChainTrajectory, deadline: float) -> list[FoilSample]:
        """The chain's hand and foil tip at up to :data:`MAX_BOUT_SAMPLES` instants, on the
        scene clock (the chain's t = 0 is the deadline)."""
        idx = np.unique(np.linspace(0, len(chain.t_s) - 1, MAX_BOUT_SAMPLES).astype(int))
        # the chain's alpha_rad is the wrist's joint angle, not the foil's direction
        assert self.limb is not None
        tips = forward(self.limb, chain.joints_rad[idx]).tip
        return [FoilSample(t_s=float(deadline + chain.t_s[i]),
                           hand_m=(float(chain.hand_m[i, 0]), float(chain.hand_m[i, 1])),
                           tip_m=(float(tip[0]), float(tip[1])))
                for i, tip in zip(idx, tips, strict=True)]

    def _prediction_shown(self, pred: Prediction, t_det: float) -> list[BladeSample]:
        """The predicted blade from the detection to the planned parry (or
        :data:`PREDICTION_SHOWN_S` on), at :data:`PREDICTION_SAMPLES` instants."""
        assert pred.blade is not None
        end = self.report.planned_parry_s or t_det + PREDICTION_SHOWN_S
        times = np.linspace(t_det, max(end, t_det + 0.05), PREDICTION_SAMPLES)
        pts = pred.blade.at(times)
        return [BladeSample(t_s=float(t), blade_m=[(float(x), float(y)) for x, y in p])
                for t, p in zip(times, pts, strict=True)]

    def run(self) -> BoutReport:
        robot = self.client.robot()  # once: the limb and limits do not change during a bout
        self.limb = Limb(robot.limb.upper_arm_m, robot.limb.forearm_m, robot.limb.foil_m)
        if self.planner is None:
            self.planner = make_planner(robot, self.speeds, self.lattice)
        with steady_memory():
            return self._run(robot)

    def _run(self, robot: RobotInfo) -> BoutReport:
        client, rep = self.client, self.report
        if self.guard is not None:
            # take guard before the bout (a fencer does): the plan starts from where the arm
            # stands at the detection, whatever that is
            move_to(client, np.asarray(self.guard, dtype=float))
        if self.lunge is not None:
            self._base_to_rest()
        since = max((e.seq for e in client.events()), default=0)
        try:
            with TelemetryRecorder(client) as rec:
                self.frames = rec.frames
                frames = _Frames(rec)
                if self.on_watch is not None:
                    self.on_watch(self.report.bout)
                self._tell("watching")
                self._wait_start(frames)
                frames.restart()
                horizon = self._horizon()  # the scene's, now that it runs
                progress = (-1.0, time.monotonic())  # the last clock reading that moved on
                pending = False  # a re-plan trigger since the chain was streamed
                tries = 0  # switches tried (each costs a parry's planning on this thread)
                while True:
                    f = frames.next(timeout_s=IDLE_END_S)
                    if f is None or self._over(f, horizon):
                        break
                    clock = _clock(f)
                    if clock is None:
                        clock = -1.0
                    if clock > progress[0]:
                        progress = (clock, time.monotonic())
                    elif time.monotonic() - progress[1] > IDLE_END_S:
                        break  # the clock stopped (a tracker gone quiet, a scene removed)
                    obs = f.opponent
                    if obs is None or (self.predictor.prediction is not None
                                       and obs.t_s <= self.predictor.prediction.t_ref):
                        continue
                    update = self.predictor.add(Observation.of(obs))
                    rep.replan_triggers += int(update.replan)
                    pending |= update.replan and self._chain is not None
                    pred = update.prediction
                    if pred is None or pred.blade is None:
                        continue
                    if not rep.detected:
                        self._decide(robot, frames, f, pred, horizon)
                    elif pending and rep.switches < MAX_SWITCHES and tries < 2 * MAX_SWITCHES:
                        pending, tries = False, tries + 1
                        self._switch(robot, frames, f, pred, horizon)
        finally:
            if self._riposte is not None:
                self._riposte[0].join()
                if self._riposte_error is not None:
                    raise self._riposte_error
            if self._base is not None:
                self._base.join(timeout=BASE_SETTLE_S + (self.report.lunge_s or 0.0))
                if self._base_error is not None:
                    rep.problems.append(f"the base did not follow the lunge: "
                                        f"{self._base_error}")
            if self.stream is not None:
                self.stream.finish()
                acks = self.stream.close()
                last = acks[-1] if acks else None
                if self.stream.error is not None:
                    rep.problems.append(f"the stream failed: {self.stream.error}")
                elif last is None:
                    rep.problems.append("the stream ended with no acknowledgement")
                elif last.type != "done":
                    why = f" (point {last.index})" if last.index is not None else ""
                    rep.problems.append(f"the stream ended with {last.type}{why}: "
                                        f"{last.message or last.detail}")
        events = self.events = client.events(since=since)
        status = client.scene() if client.health().mode == "virtual" else None
        parry_times = status.parry_times_s if status is not None else None
        plan = self._chain
        n_parries = 1 if plan is None else len(plan.parry_times_s)
        ok, parry, hit, problems = judge(events, n_parries, parry_times)
        rep.parry_s = None if parry is None else parry.t_s
        rep.hit_s = None if hit is None else hit.t_s
        rep.lethality = None if hit is None else hit.lethality
        rep.problems += problems
        rep.ok = ok and rep.streamed and rep.planned_hit_s is not None
        self._tell("over")
        return rep

    def _decide(self, robot: RobotInfo, frames: _Frames, f: Telemetry, pred: Prediction,
                horizon: float) -> None:
        """Detected at frame ``f``: plan for the deadline (detection + budget), stream the
        parry as soon as it is chosen, then the riposte, planned on a thread of its own
        while the bout goes on watching (:meth:`_start_riposte`); the chain streamed is
        :attr:`_chain` (None: none). The live page is told (:class:`BoutBoard`) once the
        parry is streamed (or refused), and again once the riposte is."""
        self._decide_and_stream(robot, frames, f, pred, horizon)
        if self.board is not None:
            rep = self.report
            assert rep.detection_t_s is not None
            deadline = rep.detection_t_s + rep.budget_s
            shown: dict[str, Any] = {"predicted_blade": self._prediction_shown(
                pred, rep.detection_t_s)}
            with self._lock:  # the riposte's thread may have told its chain already
                if self._chain is not None:
                    shown["chain"] = self._chain_shown(self._chain, deadline)
                self._tell("streamed" if rep.streamed else "late" if rep.late
                           else "detected", **shown)

    def _decide_and_stream(self, robot: RobotInfo, frames: _Frames, f: Telemetry,
                           pred: Prediction, horizon: float) -> None:
        """:meth:`_decide`'s work."""
        rep = self.report
        obs = f.opponent
        assert obs is not None and pred.blade is not None
        detect_wall = frames.arrival[-1]
        rep.detected, rep.detection_t_s = True, obs.t_s
        rep.predicted_kind = pred.blade.kind
        deadline = obs.t_s + rep.budget_s
        q_now = joints_of(f)
        own = own_scenario_of(robot, horizon, self.speeds, self.lattice, q_now)
        scenario = predicted_scenario(pred, own, deadline)
        self.predictor.commit(pred)
        limits = [j.max_speed_rad_s for j in sorted(robot.joints, key=lambda j: j.index)]
        limb = scenario.limb_model()
        if self.reflex is not None:
            recalled = self._recall(scenario)
            if recalled is not None:
                rep.planned_parry_s = deadline + float(recalled.parry_times_s[0])
                if self._send_first(frames, recalled, deadline, q_now, limb, limits,
                                    detect_wall) is None:
                    return
                assert self.stream is not None
                self.stream.finish()
                rep.planned_hit_s = deadline + recalled.hit_time_s
                self._chain, self._riposte_streamed = recalled, True
                self.plans.append(["recalled", deadline, recalled, pred])
                return
        t0 = time.monotonic()
        # the wall-clock instant past which the parry could no longer be streamed in time. A
        # lunging search has the whole of it: one that held time back for a standing search
        # (80 ms) was cut short on a parry it finds in ~0.2 s, and the bout then parried
        # standing, out of reach for its riposte (measured over the 20 bouts of
        # tests/e2e/test_live_bouts.py)
        give_up = t0 + (deadline - OPEN_MARGIN_S - PARRY_RESERVE_S - frames.scene_now())
        lunging = self.lunge is not None
        if lunging:  # the chain is planned from the moving shoulder
            assert self.lunge is not None
            choice = self.planner.parry(
                scenario.model_copy(update={"footwork": self._lunge_at(0.0)}),
                give_up_at=give_up)
            lunging = choice.trajectory() is not None
            if not lunging and frames.scene_now() > deadline - OPEN_MARGIN_S:
                # no time left to plan standing: nothing is sent (part 6)
                rep.late = True
                rep.planning_s = time.monotonic() - t0
                rep.problems.append(f"no executable parry with the lunge "
                                    f"({rep.planning_s:.3f} s): too late to plan standing")
                rep.decision_latency_s = time.monotonic() - detect_wall
                return
            if not lunging:  # the base stands still, and the parry is planned again
                rep.problems.append("no executable parry with the lunge: planned standing")
        if not lunging:
            choice = self.planner.parry(scenario, give_up_at=give_up)
        rep.planning_s = time.monotonic() - t0
        first = choice.trajectory()
        if first is None:
            rep.problems.append("no executable parry on the prediction")
            rep.decision_latency_s = time.monotonic() - detect_wall
            return
        if getattr(choice, "shallow", False):  # a ParryChoice's (a planner is duck-typed)
            rep.problems.append(
                f"the parry only grazes the blade: none of the {choice.tried} tried met it at "
                f"{choice.context.parry_depth:.2f} of the contact distance")
        rep.planned_parry_s = deadline + float(first.parry_times_s[0])
        origin = self._send_first(frames, first, deadline, q_now, limb, limits, detect_wall)
        if origin is None:
            return
        if lunging:
            assert self.lunge is not None
            self._start_base(self._lunge_at(deadline), frames.offset)
        self.plans.append(["planned at the detection", deadline, first, pred])
        if self.board is not None:  # the parry is under way: the page sees it now
            self._tell("streamed", predicted_blade=self._prediction_shown(pred, obs.t_s),
                       chain=self._chain_shown(first, deadline))
        self._start_riposte(choice, first, deadline, origin)

    def _start_riposte(self, choice: Any, first: ChainTrajectory, deadline: float,
                       origin: float) -> None:
        """Stage 2 on a thread of its own, while the arm moves and the bout goes on watching
        (a re-plan may cancel it): :meth:`_stream_riposte`."""
        with self._lock:
            self._generation += 1
            generation = self._generation
            self._chain = first
        cancel = threading.Event()
        job = threading.Thread(
            target=self._stream_riposte, name="riposte", daemon=True,
            args=(choice, first, deadline, origin, generation, cancel))
        self._riposte = (job, cancel)
        job.start()

    def _stop_riposte(self) -> bool:
        """Cancel the riposte's stage if it runs and wait for it; whether its chain was
        streamed already."""
        with self._lock:
            self._generation += 1  # whatever it finds now is not streamed
        if self._riposte is None:
            return True
        job, cancel = self._riposte
        cancel.set()
        job.join()
        self._riposte = None
        return self._riposte_streamed

    def _stream_riposte(self, choice: Any, first: ChainTrajectory, deadline: float,
                        origin: float, generation: int, cancel: threading.Event) -> None:
        """The riposte from the chosen parry (``first``, on the plan's clock, t = 0 at
        ``deadline``; the stream's t = 0 at ``origin`` of it), streamed after the parry
        unless a re-plan came meanwhile (``generation`` is no longer the bout's); the stream
        is finished either way (a switch opens it again)."""
        rep, stream = self.report, self.stream
        assert stream is not None and stream.t_start is not None
        self._riposte_streamed = False
        t1 = time.monotonic()
        # past this instant a riposte could not be streamed ahead of the stream's clock
        # (STALE_MARGIN_S before the parry's last point): the search stops there
        give_up_at = stream.t_start + float(first.t_s[-1]) - origin - STALE_MARGIN_S
        try:
            plan = self.planner.riposte(choice, give_up_at=give_up_at, cancel=cancel.is_set)
        except BaseException as err:  # raised again on the bout's thread, once joined
            self._riposte_error = err
            stream.finish()
            return
        with self._lock:
            if generation != self._generation:
                return  # a re-plan: the bout goes on from the new parry
            rep.riposte_s = time.monotonic() - t1
            chain = plan.trajectory
            if chain is None:
                rep.problems.append("no riposte executes after the chosen parry: the arm "
                                    "holds the parry")
                stream.finish()
                return
            rest = chain.t_s > float(first.t_s[-1]) + 1e-12
            points = _points(ChainTrajectory(chain.t_s[rest], chain.joints_rad[rest],
                                             chain.hand_m[rest], chain.alpha_rad[rest],
                                             chain.parry_times_s, chain.hit_time_s), origin)
            if not points or points[0].t_s - stream.elapsed_s < STALE_MARGIN_S:
                rep.problems.append("the riposte was ready too late to stream: the arm holds "
                                    "the parry")
                stream.finish()
                return
            stream.push(points)
            stream.finish()
            self._riposte_streamed = True
            self._chain = self.plans[-1][2] = chain
            rep.planned_hit_s = deadline + chain.hit_time_s
            if self.board is not None:
                self._tell("streamed", chain=self._chain_shown(chain, deadline))

    def _switch(self, robot: RobotInfo, frames: _Frames, f: Telemetry, pred: Prediction,
                horizon: float) -> None:
        """The opponent left the prediction the streamed chain was planned on (a re-plan
        trigger, part 2) and a new one is fitted: plan a new parry, and then a riposte, on
        it, from where the streamed chain will have the arm when the new one can take over,
        and switch to it there (part 6). When the switch cannot be made the chain streamed
        goes on (without its riposte if that was still being planned), and the report says
        why.

        The take-over is a point of the streamed chain not sent yet, at least the stream's
        lead plus the budget plus :data:`STALE_MARGIN_S` ahead of the stream's clock: the
        points before it are played as they are; the new chain starts there, after a
        lead-in of :data:`SWITCH_GAP_S` to its first cell within the joints' speed limits
        (the Avatar checks them again)."""
        rep, stream = self.report, self.stream
        assert stream is not None and stream.t_start is not None
        obs = f.opponent
        assert obs is not None and pred.blade is not None
        at = f"a re-plan trigger at t = {obs.t_s:.3f} s"
        zero = self._origin + self._deadline  # the stream's t = 0 on the scene clock
        if rep.planned_parry_s is not None and frames.scene_now() >= rep.planned_parry_s:
            rep.problems.append(f"{at}, after the planned parry: not followed")
            return
        def take_over() -> tuple[int, TrajectoryPoint] | str:
            found = stream.switch_point(frames.scene_now() - zero + stream.lead_s
                                        + rep.budget_s + STALE_MARGIN_S)
            if found is None:
                return "the chain streamed ends before a new one could take over"
            if rep.planned_parry_s is not None and zero + found[1].t_s >= rep.planned_parry_s:
                return "a new chain could take over only after the planned parry"
            return found

        found = take_over()
        if isinstance(found, str):  # the chain streamed goes on as it is, riposte included
            rep.problems.append(f"{at}: {found}: not followed")
            return
        # the riposte planned on the old prediction is of no use now (and its thread would
        # slow the new plan down); once it has stopped, the take-over point again
        lost = "" if self._stop_riposte() else ", with no riposte"
        found = take_over()
        if isinstance(found, str):
            rep.problems.append(f"{at}: {found}: the chain streamed goes on{lost}")
            stream.finish()
            return
        index, keep = found
        assert keep.joints_rad is not None
        j = keep.joints_rad
        q_keep = (float(j[JOINT_NAMES[0]]), float(j[JOINT_NAMES[1]]), float(j[JOINT_NAMES[2]]))
        deadline = zero + keep.t_s + SWITCH_GAP_S
        own = own_scenario_of(robot, horizon, self.speeds, self.lattice, q_keep)
        scenario = predicted_scenario(pred, own, deadline)
        if self._footwork is not None:  # the base goes on with its lunge: seen from it
            scenario = scenario.model_copy(
                update={"footwork": footwork_from(self._footwork, deadline)})
        self.predictor.commit(pred)
        limits = [j.max_speed_rad_s for j in sorted(robot.joints, key=lambda j: j.index)]
        t0 = time.monotonic()
        # the new chain must be streamed before its take-over point (a budget ahead) is played
        choice = self.planner.parry(scenario, give_up_at=t0 + rep.budget_s - PARRY_RESERVE_S)
        first = choice.trajectory()
        took = time.monotonic() - t0
        if first is None:
            rep.problems.append(f"{at}: no executable parry on the new prediction, the chain "
                                f"streamed goes on{lost}")
            stream.finish()
            return
        origin = zero - deadline
        try:
            sent = lead_in(first, scenario.limb_model(), q_keep, -SWITCH_GAP_S, limits)
        except ValueError as err:
            rep.problems.append(f"{at}: the new parry cannot take over in time ({err}), the "
                                f"chain streamed goes on{lost}")
            stream.finish()
            return
        points = _points(sent, origin)[1:]  # its first is the point kept
        if not stream.replace_after(index, points):
            rep.problems.append(f"{at}: the new parry was ready too late ({took:.3f} s), the "
                                f"chain streamed goes on{lost}")
            stream.finish()
            return
        rep.switches += 1
        rep.switched_at_s.append(obs.t_s)
        rep.source = "planner"
        rep.predicted_kind = pred.blade.kind
        rep.planned_parry_s = deadline + float(first.parry_times_s[0])
        rep.planned_hit_s = None
        self._deadline, self._origin = deadline, origin
        self.plans.append([f"re-planned at {obs.t_s:.2f} s", deadline, first, pred])
        if self.board is not None:
            self._tell("streamed", predicted_blade=self._prediction_shown(pred, obs.t_s),
                       chain=self._chain_shown(first, deadline))
        self._start_riposte(choice, first, deadline, origin)

    def _lunge_at(self, deadline: float) -> Footwork:
        """The lunge of a chain whose deadline is ``deadline`` on the clock wanted (0: the
        plan's own)."""
        assert self.lunge is not None
        length, over, delay = self.lunge
        return lunge(length, over, start_s=deadline + delay)

    def _base_to_rest(self) -> None:
        """Bring the base back to its start on the piste (a lunge of the bout before left it
        forward) and wait until it is at rest: the scene's coordinates have the shoulder
        there."""
        state = self.client.base()
        if abs(state.position_m) > BASE_REST_M:
            self.client.base_move(-state.position_m)
            time.sleep(0.05)
        end = time.monotonic() + BASE_SETTLE_S
        while self.client.base().moving and time.monotonic() < end:
            time.sleep(0.02)

    def _start_base(self, footwork: Footwork, clock_zero: float) -> None:
        """Drive the base along ``footwork`` (scene clock) on a thread of its own, the scene's
        t = 0 being the ``time.monotonic()`` instant ``clock_zero`` (what the frames say)."""
        assert self.lunge is not None
        self._footwork = footwork
        rep = self.report
        rep.lunge_m, rep.lunge_s, rep.lunge_delay_s = self.lunge

        def drive() -> None:
            try:
                self.client.follow_footwork(footwork, clock_zero,
                                            settle_timeout_s=BASE_SETTLE_S)
            except (AvatarError, ValueError) as err:
                self._base_error = str(err)

        self._base = threading.Thread(target=drive, name="brain-fence-base", daemon=True)
        self._base.start()

    def _recall(self, scenario: Scenario) -> ChainTrajectory | None:
        """The reflex: a whole chain recalled and checked on the bout's predicted scenario
        (t = 0 at the deadline), played from its delay; None when none passes in time."""
        assert self.reflex is not None
        rep = self.report
        got = self.reflex.recall(scenario)
        rep.recall_s, rep.recall_tried = got.elapsed_s, got.tried
        if not got.ok:
            return None
        assert got.trajectory is not None and got.check is not None
        chain = ChainTrajectory.from_message(got.trajectory, scenario.limb_model())
        delay = got.check.delay_s
        rep.source, rep.recalled = "memory", got.situation
        assert got.check.parry_s is not None and got.check.hit_s is not None
        # the check's times: of the chain held ``delay`` at its start (the lead-in holds it)
        return ChainTrajectory(chain.t_s + delay, chain.joints_rad, chain.hand_m,
                               chain.alpha_rad, (got.check.parry_s,), got.check.hit_s)

    def _send_first(self, frames: _Frames, first: ChainTrajectory, deadline: float,
                    q_now: tuple[float, float, float], limb: Any, limits: list[float],
                    detect_wall: float) -> float | None:
        """Open the stream and send ``first`` (plan clock: t = 0 at ``deadline``) after a
        lead-in from where the arm stands; the stream's origin on the plan's clock, or None
        (nothing moves, the reason in the report) when it is too late or refused."""
        rep = self.report
        # the scene clock runs with the wall clock (realtime); its offset is the frames' least
        # (arrival − clock): the detection frame itself may have waited in the socket
        if frames.scene_now() > deadline - OPEN_MARGIN_S:
            # part 6: a plan whose start has passed is stale; the arm stays where it is
            rep.late = True
            rep.decision_latency_s = time.monotonic() - detect_wall
            return None
        stream = TrajectoryStream(self.client, space="joint")
        try:
            stream.__enter__()
        except AvatarError as err:
            rep.problems.append(str(err))
            rep.decision_latency_s = time.monotonic() - detect_wall
            return None
        self.stream = stream
        assert stream.t_start is not None
        # the stream's t = 0 on the plan's clock (scene time − deadline)
        origin = (stream.t_start - frames.offset) - deadline
        try:
            sent = lead_in(first, limb, q_now, origin + FIRST_POINT_S, limits)
        except ValueError as err:  # too late to get to λ0 in time: nothing moves
            rep.late = True
            rep.problems.append(f"the parry cannot start in time: {err}")
            rep.decision_latency_s = time.monotonic() - detect_wall
            # the stream opened (it took the time) and carries nothing: end it now, not at
            # the bout's end, so that the Avatar's record of it is an empty stream, ended
            self.stream = None
            stream.finish()
            stream.close()
            return None
        # the lead-in's first point is where the arm stands, FIRST_POINT_S into the stream:
        # sent at once (the arm holds there until the deadline, then goes to λ0 and on)
        stream.push(_points(sent, origin))
        end = time.monotonic() + 0.5
        while stream.first_sent is None and stream.error is None and time.monotonic() < end:
            time.sleep(0.001)
        rep.decision_latency_s = (stream.first_sent or time.monotonic()) - detect_wall
        rep.streamed = stream.first_sent is not None
        self._deadline, self._origin = deadline, origin
        return origin

    def _horizon(self) -> float:
        try:
            status = self.client.scene()
        except AvatarError:  # robot mode: no scene; the tracker's bout has no stated length
            return self.timeout_s
        return status.horizon_s or self.timeout_s

    def _wait_start(self, frames: _Frames) -> Telemetry:
        """The first frame at which the bout's clock moves on: the scene clock (a scene
        frozen at its horizon from a previous bout does not count) or a tracker's poses."""
        deadline = time.monotonic() + self.timeout_s
        last: float | None = None
        while time.monotonic() < deadline:
            f = frames.next(timeout_s=0.5)
            if f is None:
                continue
            clock = _clock(f)
            if clock is not None and last is not None and clock > last:
                return f
            last = clock
        raise AvatarError(None, f"the scene clock did not start within {self.timeout_s:g} s "
                          "(--wait)")

    @staticmethod
    def _over(f: Telemetry, horizon: float) -> bool:
        return f.scene_t_s is not None and f.scene_t_s >= horizon - 1e-9


def _points(chain: ChainTrajectory, origin: float) -> list[TrajectoryPoint]:
    """The chain's samples every :data:`STREAM_STEP_S` from its first (kept) to its last
    (kept) as stream points, at ``t − origin`` on the stream's clock."""
    t = chain.t_s
    keep = np.unique(np.concatenate([[0], np.searchsorted(t, np.arange(t[0], t[-1],
                                                                       STREAM_STEP_S)),
                                     [len(t) - 1]]))
    return [TrajectoryPoint(t_s=float(t[i] - origin),
                            joints_rad=dict(zip(JOINT_NAMES, map(float, chain.joints_rad[i]),
                                                strict=True)))
            for i in keep]


def make_planner(robot: RobotInfo, speeds: tuple[float, float], lattice: tuple[int, int]
                 ) -> AnytimePlanner:
    """The anytime planner for the Avatar's limb at (r, K), warm: its lattice and cell
    geometry built and every kernel compiled (or loaded) by one plan on the shipped
    parry-riposte situation, so that the first bout pays none of it (~2–10 s, before the
    bout)."""
    own = own_scenario_of(robot, 4.0, speeds, lattice, GUARD_JOINTS)
    planner = live_planner(warm_lattice(own.limb_model(), *lattice),
                           [j.max_speed_rad_s for j in sorted(robot.joints, key=lambda j: j.index)])
    shipped = load_scenario(config_dir() / "scenarios" / "parry-riposte.yaml")
    data = shipped.model_dump()
    data.update(limb=own.model_dump()["limb"], start=own.model_dump()["start"],
                speeds=own.model_dump()["speeds"], lattice=own.model_dump()["lattice"])
    planner.plan(Scenario.model_validate(data))
    return planner


def _clock(f: Telemetry) -> float | None:
    """The bout's clock in a frame: the scene's, else the tracker's latest pose's."""
    if f.scene_t_s is not None:
        return f.scene_t_s
    return None if f.opponent is None else f.opponent.t_s


class _Frames:
    """New telemetry frames from a :class:`TelemetryRecorder`, in order, with the wall-clock
    instant each was taken from the list (``time.monotonic()``)."""

    def __init__(self, rec: TelemetryRecorder) -> None:
        self.rec = rec
        self.i = 0
        self.arrival: list[float] = []
        self.offset = math.inf
        """min over the frames since :meth:`restart` of (arrival − the frame's clock), s: the
        wall clock minus the bout's clock, up to the fastest frame's transit (frames queued
        behind a busy brain only raise it)."""

    def restart(self) -> None:
        """Forget the clock offset (the bout's clock has just started moving)."""
        self.offset = math.inf

    def scene_now(self) -> float:
        """The bout's clock now, from the wall clock and :attr:`offset`, s."""
        return time.monotonic() - self.offset

    def next(self, timeout_s: float) -> Telemetry | None:
        end = time.monotonic() + timeout_s
        while self.i >= len(self.rec.frames):
            if time.monotonic() > end or self.rec.error is not None:
                return None
            time.sleep(0.001)
        f = self.rec.frames[self.i]
        self.i += 1
        self.arrival.append(time.monotonic())
        clock = _clock(f)
        if clock is not None:
            self.offset = min(self.offset, self.arrival[-1] - clock)
        return f

    def latest_scene_t(self) -> float | None:
        return _clock(self.rec.frames[-1]) if self.rec.frames else None

    def wait_scene_t(self, t: float, timeout_s: float) -> bool:
        """Wait until the scene clock reaches t (s); False if it has not within
        ``timeout_s``. The frames in between are skipped."""
        end = time.monotonic() + timeout_s
        while (self.latest_scene_t() or 0.0) < t:
            if time.monotonic() > end:
                return False
            time.sleep(0.001)
        self.i = len(self.rec.frames)
        self.arrival.append(time.monotonic())
        return True


def fence(client: AvatarClient, bouts: int = 1, **options: Any) -> list[BoutReport]:
    """``bouts`` bouts in a row on one warm planner; their reports."""
    if options.get("planner") is None:
        options["planner"] = make_planner(client.robot(), options.get("speeds", (0.3, 2.0)),
                                          options.get("lattice", (32, 32)))
    return [Bout(client, i + 1, **options).run() for i in range(bouts)]


def latency_summary(reports: list[BoutReport]) -> dict[str, float]:
    lat = np.array([r.decision_latency_s for r in reports if r.decision_latency_s is not None])
    if not len(lat):
        return {}
    return {"p50_s": float(np.percentile(lat, 50)), "p99_s": float(np.percentile(lat, 99)),
            "max_s": float(lat.max()), "n": float(len(lat))}


# ---------------------------------------------------------------------------------- command


def add_parser(sub: Any) -> None:
    """Register ``brain fence`` on the command line's subparsers."""
    p = sub.add_parser("fence", help="fence live: watch the opponent, predict, parry and "
                       "riposte on the Avatar (its script unread)")
    p.add_argument("--avatar", required=True, help="the Avatar's URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="bearer token, when the Avatar asks for one")
    p.add_argument("--bouts", type=int, default=1, help="bouts in a row (default 1)")
    p.add_argument("--json", action="store_true", help="one JSON object per bout")
    p.add_argument("--figures", metavar="DIR", default="out/fence",
                   help="write each bout's figure to DIR/bout-N.png (default out/fence)")
    p.add_argument("--no-figures", dest="figures", action="store_const", const=None,
                   help="write no figures")
    p.add_argument("--budget-s", type=float, default=DEFAULT_BUDGET_S,
                   help="decision budget: the plan starts this long after the detection, or "
                   "not at all (default 0.25 s)")
    p.add_argument("--noise-m", type=float, default=0.0,
                   help="the sensor's noise the predictor assumes, m (default 0)")
    p.add_argument("--hand-speed", type=float, default=0.3, help="m/s (default 0.3)")
    p.add_argument("--wrist-speed", type=float, default=2.0, help="rad/s (default 2.0)")
    p.add_argument("--r", type=int, default=32, help="lattice radius r (default 32)")
    p.add_argument("--k", type=int, default=32, help="wrist divisions K (default 32)")
    p.add_argument("--guard", type=float, nargs=3, default=list(GUARD_JOINTS),
                   metavar=("SHOULDER", "ELBOW", "WRIST"),
                   help="joints to take guard at before each bout, rad (default: en garde "
                   "-0.9 2.0 1.03)")
    p.add_argument("--wait", type=float, default=60.0,
                   help="seconds to wait for each bout's clock to start (default 60)")
    p.add_argument("--memory", metavar="DB", help="the memory as a reflex: at each detection "
                   "first try the chains of the nearest live situations of DB (learned with "
                   "brain memory learn-family FAMILY --live), then the planner")
    p.add_argument("--attributes", default=DEFAULT_REFLEX_ATTRIBUTES,
                   help="with --memory: the recalled chains' attributes, letters among I, L, "
                   f"V (default {DEFAULT_REFLEX_ATTRIBUTES})")
    p.add_argument("--reflex-s", type=float, default=DEFAULT_REFLEX_S,
                   help="with --memory: wall time the recall may take before the planner "
                   f"(default {DEFAULT_REFLEX_S:g} s)")
    p.add_argument("--reflex-k", type=int, default=DEFAULT_REFLEX_K,
                   help="with --memory: nearest live situations tried (default "
                   f"{DEFAULT_REFLEX_K})")
    p.add_argument("--lunge", metavar="M,S[,D]", type=_lunge_arg, default=None,
                   help="advance the wheeled base by M metres over S seconds from rest to "
                   "rest with every chain, from D seconds after its deadline (default 0), "
                   "the chain planned from the moving shoulder (e.g. 0.15,1.2,0.2: bodies "
                   "beyond the arm's reach; the base is brought back to its start before "
                   "each bout; planned chains only, not --memory's)")
    p.set_defaults(func=command)


def _lunge_arg(text: str) -> tuple[float, float, float]:
    """``--lunge M,S[,D]`` as ``(metres, seconds, delay)``; argparse names the option on an
    error."""
    parts = text.split(",")
    if len(parts) not in (2, 3):
        raise argparse.ArgumentTypeError(f"{text!r}: expected M,S or M,S,D (metres, seconds, "
                                         "seconds after the deadline)")
    try:
        length, over = float(parts[0]), float(parts[1])
        delay = float(parts[2]) if len(parts) == 3 else 0.0
        lunge(length, over, start_s=delay)
    except ValueError as err:
        raise argparse.ArgumentTypeError(f"{text!r}: {err}") from None
    return length, over, delay


def check_lunge(client: AvatarClient, length_m: float, over_s: float) -> None:
    """That the Avatar's base can follow the lunge (:func:`brain.footwork.lunge`) within its
    speed, acceleration and piste.

    Raises:
        ValueError: beginning "--lunge:", naming the limit the lunge breaks.
    """
    try:
        state = client.base()
    except AvatarError as err:
        raise ValueError(f"--lunge: the Avatar has no wheeled base to lunge with ({err})"
                         ) from None
    if state.mode == "none":
        raise ValueError("--lunge: the Avatar has no wheeled base to lunge with (its [base] "
                         "mode is none)")
    try:
        # from a start late enough for the first ramp (centred on it), as every bout's is
        footwork_velocities(lunge(length_m, over_s, start_s=1.0), state.max_speed_m_s,
                            state.max_accel_m_s2)
    except ValueError as err:
        raise ValueError(f"--lunge: {length_m:g} m over {over_s:g} s: {err}") from None
    accel = 4 * length_m / over_s**2
    if accel > state.max_accel_m_s2 + 1e-9:
        raise ValueError(f"--lunge: {length_m:g} m over {over_s:g} s needs {accel:.3f} m/s², "
                         f"more than the base's {state.max_accel_m_s2:g} m/s²")
    lo, hi = state.limits_m
    if not lo <= length_m <= hi:
        raise ValueError(f"--lunge: {length_m:g} m is beyond the base's piste "
                         f"[{lo:g}, {hi:g}] m from its start")


def command(args: argparse.Namespace) -> int:
    if args.bouts < 1:
        raise ValueError(f"--bouts: must be at least 1, got {args.bouts}")
    check_lattice_size(args.r, args.k)  # before the arm moves to guard
    if not args.budget_s > 0:
        raise ValueError(f"--budget-s: must be positive, got {args.budget_s}")
    options = {"budget_s": args.budget_s, "speeds": (args.hand_speed, args.wrist_speed),
               "lattice": (args.r, args.k), "noise_m": args.noise_m, "timeout_s": args.wait,
               "guard": tuple(args.guard),
               # on stderr, for a person or a program playing the opponent: start the clock now
               "on_watch": lambda n: print(f"brain fence: bout {n}: on guard, watching",
                                           file=sys.stderr, flush=True)}
    if args.reflex_k < 1:
        raise ValueError(f"--reflex-k: must be at least 1, got {args.reflex_k}")
    if not args.reflex_s > 0:
        raise ValueError(f"--reflex-s: must be positive, got {args.reflex_s}")
    reflex = None
    if args.memory is not None:
        # before the arm moves: a memory without live situations is refused here
        reflex = Reflex(args.memory, args.attributes, args.budget_s, k=args.reflex_k,
                        reflex_s=args.reflex_s)
        options["reflex"] = reflex
    if args.lunge is not None:
        options["lunge"] = args.lunge
    reports = []
    with contextlib.ExitStack() as stack, AvatarClient(args.avatar, token=args.token) as client:
        if reflex is not None:
            stack.enter_context(reflex)
        client.wait_healthy(timeout_s=args.wait)
        if args.lunge is not None:
            check_lunge(client, *args.lunge[:2])  # before the arm moves to guard
        # warm before the first bout: the lattice, its geometry, the kernels (kept across
        # bouts: they depend on the limb and (r, K) only)
        options["planner"] = make_planner(client.robot(), options["speeds"],
                                          options["lattice"])
        # the live page's account of each bout (PUT /v1/bout), from a thread of its own
        board = BoutBoard(args.avatar, token=args.token)
        stack.callback(board.close)
        options["board"] = board
        for i in range(args.bouts):
            bout = Bout(client, i + 1, **options)
            rep = bout.run()
            if args.figures is not None:
                rep.figure = str(bout.figure(Path(args.figures) / f"bout-{i + 1}.png"))
            reports.append(rep)
            if args.json:
                print(json.dumps(rep.as_dict(), default=float), flush=True)
            else:
                print("\n".join(rep.lines()), flush=True)
    if not args.json:
        summary = latency_summary(reports)
        if summary:
            print(f"decision latency: p50 {summary['p50_s']:.3f} s, p99 {summary['p99_s']:.3f} "
                  f"s, max {summary['max_s']:.3f} s over {int(summary['n'])} bout(s)")
    return 0 if all(r.ok for r in reports) else 1
