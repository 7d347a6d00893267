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
4. **decide**: the prediction becomes a scenario whose t = 0 is the *deadline* — the detection
   instant plus the decision budget (``--budget-s``, default 0.25 s, the issue's target) — with
   the arm where it stands now, and the existing planner plans on it
   (:func:`brain.strategy.parry_riposte`, its public function, unchanged);
5. **act, or refuse a stale plan** (part 6): the plan is valid only if it starts at the
   deadline. If the planner is done before it, the brain waits for the deadline on the scene
   clock and streams the chain then; if not, it sends nothing — the arm stays where it is
   (and :func:`stop_if_moving` halts it if a motion of the brain's is under way) — and the
   bout reports ``late``;
6. **report**: detection time (scene clock), ``decision_latency_s`` (wall clock from the
   detection frame's arrival to the first point streamed, or to the plan's completion when
   it was too late to stream), the planned parry and hit against what happened, judged on
   the Avatar's contact events as ``brain run`` does (:func:`brain.run.judge`).

Known limits of this first version, reported rather than hidden: the planner takes seconds at
the shipped lattice (r = K = 32), far over the 250 ms budget, so at the default budget every
bout is ``late`` and the brain does not move; a smaller lattice (``--r``, ``--k``) or a
larger budget trades resolution or reaction time for it. The prediction is planned once per
bout; a re-plan trigger during the bout is counted and reported, not yet acted on.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from brain.client import AvatarClient, AvatarError, TelemetryRecorder
from brain.planning.context import check_lattice_size
from brain.predict import Observation, Predictor, predicted_scenario
from brain.run import judge, move_to
from protocol.kinematics import JOINT_NAMES
from protocol.messages import Telemetry, TrajectoryPoint
from protocol.scenario import Scenario

DEFAULT_BUDGET_S = 0.25
GUARD_JOINTS = (-0.9, 2.0, 1.03)
"""En garde (the shipped scenarios' start): hand at (0.24, -0.08) m, foil 45° down-forward."""
STREAM_STEP_S = 0.01
IDLE_END_S = 1.0
"""A bout ends once its clock has not moved on for this long, s (a tracker gone quiet)."""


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
    budget_s: float = DEFAULT_BUDGET_S
    late: bool = False
    streamed: bool = False
    predicted_kind: str | None = None
    replan_triggers: int = 0
    planned_parry_s: float | None = None
    planned_hit_s: float | None = None
    parry_s: float | None = None
    hit_s: float | None = None
    lethality: float | None = None
    ok: bool = False
    problems: list[str] = field(default_factory=list)

    def lines(self) -> list[str]:
        out = [f"bout {self.bout}"]
        if not self.detected:
            out.append("  no attack seen")
        else:
            out.append(f"  attack detected at t = {self.detection_t_s:.3f} s "
                       f"({self.predicted_kind} predicted)")
            out.append(f"  decision latency {self.decision_latency_s:.3f} s (planning "
                       f"{self.planning_s:.3f} s, budget {self.budget_s:.3f} s)"
                       + (": too late, no stale plan sent" if self.late else ""))
        if self.planned_parry_s is not None:
            out.append(f"  planned parry at {self.planned_parry_s:.3f} s, hit at "
                       f"{self.planned_hit_s:.3f} s")
        happened = "none" if self.parry_s is None else f"{self.parry_s:.3f} s"
        hit = "none" if self.hit_s is None else f"{self.hit_s:.3f} s"
        leth = "" if self.lethality is None else f" (lethality {self.lethality:.2f})"
        out.append(f"  happened: parry {happened}, hit {hit}{leth}")
        out += [f"  {p}" for p in self.problems]
        out.append("  outcome: " + ("the planned parry and riposte happened" if self.ok
                                     else "not as planned"))
        return out

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)


def own_scenario(client: AvatarClient, horizon_s: float, speeds: tuple[float, float],
                 lattice: tuple[int, int], joints: tuple[float, float, float]) -> Scenario:
    """The brain's own side, from the Avatar's description of the robot (limb, joint
    limits), the arm where it stands, and the brain's own speeds and lattice; no opponent."""
    robot = client.robot()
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
    """One bout on a live Avatar (module docstring)."""

    def __init__(self, client: AvatarClient, index: int, *, budget_s: float = DEFAULT_BUDGET_S,
                 speeds: tuple[float, float] = (0.3, 2.0), lattice: tuple[int, int] = (32, 32),
                 noise_m: float = 0.0, timeout_s: float = 60.0,
                 plan_options: dict[str, Any] | None = None,
                 planner: Callable[..., Any] | None = None,
                 guard: tuple[float, float, float] | None = GUARD_JOINTS) -> None:
        self.client = client
        self.report = BoutReport(bout=index, budget_s=budget_s)
        self.speeds, self.lattice = speeds, lattice
        self.predictor = Predictor(noise_m=noise_m)
        self.timeout_s = timeout_s
        self.plan_options = plan_options or {}
        # the planner: brain.strategy.parry_riposte (tests pass a double to exercise the
        # streaming path without the seconds the real one takes)
        self.planner = planner
        self.guard = guard

    def run(self) -> BoutReport:
        if self.planner is None:
            from brain.strategy import parry_riposte
            self.planner = parry_riposte
        client, rep = self.client, self.report
        if self.guard is not None:
            # take guard before the bout (a fencer does): the plan starts from where the arm
            # stands at the detection, whatever that is
            move_to(client, np.asarray(self.guard, dtype=float))
        since = max((e.seq for e in client.events()), default=0)
        with TelemetryRecorder(client) as rec:
            frames = _Frames(rec)
            self._wait_start(frames)
            horizon = self._horizon()  # the scene's, now that it runs
            plan = None
            progress = (-1.0, time.monotonic())  # the last clock reading that moved on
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
                pred = update.prediction
                if rep.detected or pred is None or pred.blade is None:
                    continue
                # detected: decide for the deadline, on the scene clock
                detect_wall = frames.arrival[-1]
                rep.detected, rep.detection_t_s = True, obs.t_s
                rep.predicted_kind = pred.blade.kind
                deadline = obs.t_s + rep.budget_s
                own = own_scenario(client, horizon, self.speeds, self.lattice, joints_of(f))
                scenario = predicted_scenario(pred, own, deadline)
                self.predictor.commit(pred)
                t0 = time.monotonic()
                result = self.planner(scenario, **self.plan_options)
                rep.planning_s = time.monotonic() - t0
                plan = result.trajectory
                now = frames.latest_scene_t()
                rep.late = now is None or now > deadline
                if plan is None:
                    rep.problems.append("the planner found no executable parry and riposte "
                                        "on the prediction")
                    rep.decision_latency_s = time.monotonic() - detect_wall
                    continue
                rep.planned_parry_s = (None if plan.parry_time_s is None
                                       else deadline + plan.parry_time_s)
                rep.planned_hit_s = deadline + plan.hit_time_s
                if rep.late:
                    rep.decision_latency_s = time.monotonic() - detect_wall
                    stop_if_moving(client, None)  # nothing of ours moves in this version
                    continue
                if not frames.wait_scene_t(deadline, timeout_s=rep.budget_s + 1.0):
                    rep.problems.append("the scene clock stopped before the deadline")
                    continue
                rep.decision_latency_s = time.monotonic() - detect_wall
                rep.streamed = True
                self._stream(plan)
        events = client.events(since=since)
        status = client.scene() if client.health().mode == "virtual" else None
        parry_times = status.parry_times_s if status is not None else None
        n_parries = 1 if plan is None else len(plan.parry_times_s)
        ok, parry, hit, problems = judge(events, n_parries, parry_times)
        rep.parry_s = None if parry is None else parry.t_s
        rep.hit_s = None if hit is None else hit.t_s
        rep.lethality = None if hit is None else hit.lethality
        rep.problems += problems
        rep.ok = ok and rep.streamed
        return rep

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

    def _stream(self, plan: Any) -> None:
        sent = plan.decimated(STREAM_STEP_S)
        points = [TrajectoryPoint(t_s=float(t), joints_rad=dict(zip(JOINT_NAMES, map(float, q),
                                                                     strict=True)))
                  for t, q in zip(sent.t_s, sent.joints_rad, strict=True)]
        acks = self.client.stream_trajectory(points, space="joint")
        last = acks[-1].type if acks else "no acknowledgement"
        if last != "done":
            self.report.problems.append(f"the stream ended with {last}")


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

    def next(self, timeout_s: float) -> Telemetry | None:
        end = time.monotonic() + timeout_s
        while self.i >= len(self.rec.frames):
            if time.monotonic() > end or self.rec.error is not None:
                return None
            time.sleep(0.001)
        f = self.rec.frames[self.i]
        self.i += 1
        self.arrival.append(time.monotonic())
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
    """``bouts`` bouts in a row; their reports."""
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
    p.add_argument("--budget-s", type=float, default=DEFAULT_BUDGET_S,
                   help="decision budget: the plan starts this long after the detection, or "
                   "not at all (default 0.25 s)")
    p.add_argument("--noise-m", type=float, default=0.0,
                   help="the sensor's noise the predictor assumes, m (default 0)")
    p.add_argument("--hand-speed", type=float, default=0.3, help="m/s (default 0.3)")
    p.add_argument("--wrist-speed", type=float, default=2.0, help="rad/s (default 2.0)")
    p.add_argument("--r", type=int, default=32, help="lattice radius r (default 32)")
    p.add_argument("--k", type=int, default=32, help="wrist divisions K (default 32)")
    p.add_argument("--sample", type=int, help="evaluate only N cells of D1 (default: all)")
    p.add_argument("--guard", type=float, nargs=3, default=list(GUARD_JOINTS),
                   metavar=("SHOULDER", "ELBOW", "WRIST"),
                   help="joints to take guard at before each bout, rad (default: en garde "
                   "-0.9 2.0 1.03)")
    p.add_argument("--wait", type=float, default=60.0,
                   help="seconds to wait for each bout's clock to start (default 60)")
    p.set_defaults(func=command)


def command(args: argparse.Namespace) -> int:
    if args.bouts < 1:
        raise ValueError(f"--bouts: must be at least 1, got {args.bouts}")
    check_lattice_size(args.r, args.k)  # before the arm moves to guard
    if not args.budget_s > 0:
        raise ValueError(f"--budget-s: must be positive, got {args.budget_s}")
    options = {"budget_s": args.budget_s, "speeds": (args.hand_speed, args.wrist_speed),
               "lattice": (args.r, args.k), "noise_m": args.noise_m, "timeout_s": args.wait,
               "plan_options": {} if args.sample is None else {"sample": args.sample},
               "guard": tuple(args.guard)}
    reports = []
    with AvatarClient(args.avatar, token=args.token) as client:
        client.wait_healthy(timeout_s=args.wait)
        for i in range(args.bouts):
            rep = Bout(client, i + 1, **options).run()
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
