"""Executing a strategy on the Avatar (the paper's validation in virtual reality, Figure 6A).

The brain brings the wheeled base to the scenario's start and the arm to λ0, uploads the scene,
streams the chain's joint trajectory with the scene clock starting at its first point — and,
when the scenario has footwork, drives the base along it on the same clock — and reads back the
contacts the Avatar's physics engine reported. The outcome is judged on those events alone —
not on the brain's own prediction.

The scenario's start, for the base: the position on the Avatar's piste (``position_m`` of
``/v1/base``, 0 where the base stood when the Avatar opened it) equal to the footwork's offset
at scene time 0 (0 without footwork). The scenario's coordinates are relative to the shoulder
at rest, and the Avatar's virtual scene stands its opponent on the piste at those coordinates:
with the base anywhere else the opponent would be nearer or farther than planned.

Footwork runs on the scene clock. The scene's t = 0 is the control clock's time when the
Avatar takes the stream's ``start`` frame (the trajectory's t = 0 too: both are set in the same
locked step, between two ticks; the scene is first posed one tick later). The brain's estimate
of it is the instant the acknowledgement of that frame arrives, and a thread sends the base its
velocity commands (:func:`brain.client.footwork_velocities`) from there, each early by the
latency measured before the run (:func:`command_latency`: the acknowledgement's way back plus
the command's way there). The Avatar applies a command at its next tick, so what remains is the
tick's quantisation: without the lead a command lands one tick late whenever the latency
carries it past the tick it was meant for. The telemetry recorded meanwhile (scene time and
base position in one frame) gives the misalignment actually seen (:class:`FootworkReport`).
"""

from __future__ import annotations

import contextlib
import threading
import time

import numpy as np

from brain.camera import CameraGrabber
from brain.client import AvatarClient, AvatarError, TelemetryRecorder, steady_memory
from brain.footwork import footwork_deviation_bound, footwork_velocities
from brain.outcome import FootworkReport, Outcome, judge, parries_of
from brain.planning.result import ChainTrajectory as JointTrajectory
from protocol.kinematics import JOINT_NAMES
from protocol.messages import (
    BaseState,
    StreamAck,
    Telemetry,
    TrajectoryCreate,
    TrajectoryPoint,
)
from protocol.scenario import Footwork, Scenario

LIMB_TOLERANCE_M = 1e-3
STREAM_STEP_S = 0.01
BASE_START_TOLERANCE_M = 2e-3
"""The base is at the scenario's start when this close to it, m (the Avatar's own bound for a
finished move)."""
FOOTWORK_TOLERANCE_M = 5e-3
"""A run whose base travels a distance this far from the footwork's, m, is a problem: the
follower's last move leaves at most 0.5 mm in virtual mode; a real base's odometry and its
last move add a few millimetres."""


def command_latency(client: AvatarClient, n: int = 5) -> float:
    """The median round trip of ``GET /v1/base``, s: about the time from the Avatar taking the
    stream's ``start`` frame to a base command sent on its acknowledgement reaching the Avatar
    (the acknowledgement's way back, then the command's way there)."""
    trips = []
    for _ in range(n):
        t = time.monotonic()
        client.base()
        trips.append(time.monotonic() - t)
    return float(np.median(trips))


def check_limb(scenario: Scenario, client: AvatarClient) -> None:
    """The Avatar's limb must be the scenario's: the plan is made for one geometry."""
    limb = scenario.limb_model()
    info = client.robot().limb
    for name, ours, theirs in (("upper_arm_m", limb.upper_arm, info.upper_arm_m),
                               ("forearm_m", limb.forearm, info.forearm_m),
                               ("foil_m", limb.foil, info.foil_m)):
        if abs(ours - theirs) > LIMB_TOLERANCE_M:
            raise AvatarError(None, f"limb.{name}: the scenario's {ours} m differs from the "
                              f"Avatar's {theirs} m; plan with the Avatar's settings")


def move_to(client: AvatarClient, q: np.ndarray, speed_fraction: float = 0.5) -> None:
    """Bring the arm to the joint configuration ``q`` (rad) at a fraction of its limits."""
    robot = client.robot()
    now = {j.name: j.position_rad for j in client.joints()}
    limits = {j.name: j.max_speed_rad_s for j in robot.joints}
    duration = max(abs(float(q[i]) - now[n]) / (speed_fraction * limits[n])
                   for i, n in enumerate(JOINT_NAMES))
    traj = TrajectoryCreate(space="joint", points=[TrajectoryPoint(
        t_s=max(duration, 0.05), joints_rad=dict(zip(JOINT_NAMES, map(float, q), strict=True)))])
    status = client.wait_trajectory(client.send_trajectory(traj).id)
    if status.state != "done":
        raise AvatarError(None, f"moving to the start: trajectory {status.state}"
                          + (f" ({status.reason})" if status.reason else ""))


def check_footwork(scenario: Scenario, base: BaseState) -> None:
    """Can this base play the scenario's footwork? Raises ValueError naming the field."""
    fw = scenario.footwork
    if fw is None:
        return
    if base.mode == "none":
        raise ValueError("footwork: the scenario moves the subject on its base, but the "
                         "Avatar has no wheeled base (its settings have no [base] table)")
    lo, hi = base.limits_m
    for i, f in enumerate(fw.frames):
        if not lo <= f.offset_m <= hi:
            raise ValueError(f"footwork.frames[{i}].offset_m: {f.offset_m} m is beyond the "
                             f"base's piste limits_m [{lo}, {hi}]")
    footwork_velocities(fw, base.max_speed_m_s, base.max_accel_m_s2)


def base_to_start(client: AvatarClient, scenario: Scenario, timeout_s: float = 30.0
                  ) -> BaseState | None:
    """Bring the base to the scenario's start (the module's docstring); None without a base.

    Raises:
        AvatarError: the base refused (a fault, the emergency stop) or did not get there.
    """
    base = client.base()
    if base.mode == "none":
        return None
    target = scenario.shoulder_offset(0.0)
    if abs(base.position_m - target) > BASE_START_TOLERANCE_M or base.moving:
        if abs(base.position_m - target) > BASE_START_TOLERANCE_M:
            client.base_move(target - base.position_m)
        deadline = time.monotonic() + timeout_s
        base = client.base()
        while base.moving:
            if time.monotonic() > deadline:
                raise AvatarError(None, f"base: still moving to the start ({target} m) after "
                                  f"{timeout_s} s, at {base.position_m:.3f} m")
            time.sleep(0.02)
            base = client.base()
    if abs(base.position_m - target) > BASE_START_TOLERANCE_M:
        raise AvatarError(None, f"base: stopped at {base.position_m:.4f} m, not at the "
                          f"scenario's start {target} m")
    return base


def footwork_alignment(footwork: Footwork, frames: list[Telemetry], trajectory_id: str | None,
                       horizon_s: float) -> tuple[float | None, float | None, int]:
    """``(max deviation m, lag s, frames used)`` of the base against the script, from the
    telemetry frames of the run (those after the scene started with ``trajectory_id``, before
    its horizon). The lag is the shift δ, on a 0.5 ms grid within ±0.2 s, that minimises the
    squared distance between the base's positions and the script's offsets at t − δ while the
    script moves."""
    started = False
    ts: list[float] = []
    xs: list[float] = []
    for f in frames:
        if not started:
            started = (f.trajectory_id is not None and f.trajectory_id == trajectory_id
                       and (f.scene_t_s or 0.0) > 0.0)
        if not started or f.base is None or f.scene_t_s is None:
            continue
        if f.scene_t_s >= horizon_s or (ts and f.scene_t_s <= ts[-1]):
            continue
        ts.append(f.scene_t_s)
        xs.append(f.base.position_m)
    if not ts:
        return None, None, 0
    t, x = np.asarray(ts), np.asarray(xs)
    kt = [fr.t_s for fr in footwork.frames]
    ko = [fr.offset_m for fr in footwork.frames]
    deviation = float(np.max(np.abs(x - np.interp(t, kt, ko))))
    moving = (t >= kt[0] - 0.3) & (t <= kt[-1] + 0.3)
    lag = None
    if moving.sum() >= 3 and footwork.max_speed() > 0:
        shifts = np.arange(-0.2, 0.2 + 1e-9, 0.0005)
        cost = [float(np.sum((x[moving] - np.interp(t[moving] - d, kt, ko)) ** 2))
                for d in shifts]
        lag = float(shifts[int(np.argmin(cost))])
    return deviation, lag, len(ts)


class _Follower(threading.Thread):
    """Plays the footwork on the base from the scene's start, on a client of its own."""

    def __init__(self, client: AvatarClient, footwork: Footwork, lead_s: float) -> None:
        super().__init__(name="footwork", daemon=True)
        self.client = AvatarClient(client.base_url, token=client.token)
        self.footwork = footwork
        self.lead_s = lead_s
        self.t0: float | None = None
        self.started = threading.Event()
        self.cancel = threading.Event()
        self.error: str | None = None

    def start_clock(self, t0: float) -> None:
        self.t0 = t0
        self.started.set()

    def run(self) -> None:
        try:
            while not self.started.wait(0.05):
                if self.cancel.is_set():
                    return
            assert self.t0 is not None
            self.client.follow_footwork(self.footwork, self.t0, lead_s=self.lead_s,
                                        cancel=self.cancel)
        except (AvatarError, ValueError) as err:
            self.error = str(err)
            with contextlib.suppress(AvatarError):
                self.client.base_stop()
        finally:
            self.client.close()


def execute(client: AvatarClient, scenario: Scenario, plan: JointTrajectory,
            settle_s: float = 0.5, footwork_lead_s: float | None = None,
            camera: CameraGrabber | None = None) -> Outcome:
    """Run a planned chain on the Avatar and judge it by the events the Avatar reports.

    The base (where the Avatar has one) goes to the scenario's start first; a scenario's
    footwork is played on it on the scene clock (see the module's docstring) and reported in
    :attr:`Outcome.footwork`. Each base command is sent ``footwork_lead_s`` early (default:
    :func:`command_latency`, measured before the run). A ``camera``
    (:class:`brain.camera.CameraGrabber`) is started on the same scene clock and joined
    before the contacts are read (its renderer warmed up once the scene is uploaded); its
    frames and error stay on it.

    Raises:
        ValueError: the scenario's footwork is one the Avatar's base cannot play (naming the
            field), before anything moves.
        AvatarError: the Avatar refused a command or could not be reached.
    """
    check_limb(scenario, client)
    base = client.base()
    check_footwork(scenario, base)
    start = base_to_start(client, scenario)
    move_to(client, plan.joints_rad[0])
    client.put_scene(scenario.model_dump(mode="json"))
    if camera is not None:
        camera.warm_up()  # the renderer's first frame takes seconds: not during the run
    since = max((e.seq for e in client.events()), default=0)
    sent = plan.decimated(STREAM_STEP_S)
    points = [TrajectoryPoint(t_s=float(t), joints_rad=dict(zip(JOINT_NAMES, map(float, q),
                                                                 strict=True)))
              for t, q in zip(sent.t_s, sent.joints_rad, strict=True)]
    footwork = scenario.footwork
    follower = None
    if footwork is not None:
        # each base command goes out early by the latency measured now (the module's
        # docstring): what is left is the control tick's quantisation
        lead = command_latency(client) if footwork_lead_s is None else footwork_lead_s
        follower = _Follower(client, footwork, lead)
    problems = []
    # the telemetry is the evidence of how the base followed the footwork
    recorder = TelemetryRecorder(client) if follower is not None else None
    with steady_memory(), recorder if recorder is not None else contextlib.nullcontext():
        if follower is not None:
            follower.start()
        clocks = [c.start_clock for c in (follower, camera) if c is not None]

        def start_clocks(t0: float) -> None:
            for start_clock in clocks:
                start_clock(t0)
        if camera is not None:
            camera.start()
        acks: list[StreamAck] = []
        try:
            acks = client.stream_trajectory(
                points, space="joint", start_with_scene=True,
                on_start=start_clocks if clocks else None)
        finally:
            if camera is not None:
                if not (acks and acks[-1].type == "done"):
                    camera.cancel.set()
                camera.join()
            if follower is not None:
                # a stream that did not finish (an abort, the stop, an error) ends the
                # footwork too: the base is stopped
                if not (acks and acks[-1].type == "done"):
                    follower.cancel.set()
                follower.join()
        last = acks[-1] if acks else None
        if last is None or last.type != "done":
            what = "nothing" if last is None else last.type
            why = "" if last is None else last.message or "; ".join(
                f"{d.field}: {d.reason}" for d in last.detail)
            problems.append(f"the stream ended with {what}: {why}".strip())
        time.sleep(settle_s)  # contacts of the last samples, and the scene's reaction
    events = client.events(since=since)
    parry_times = client.scene().parry_times_s
    n_parries = len(plan.parry_times_s)
    ok, _, hit, judged = judge(events, n_parries, parry_times)
    problems += judged
    report = None
    if footwork is not None and start is not None and follower is not None:
        if follower.error is not None:
            problems.append(f"footwork: {follower.error}")
        end = client.base()
        traj_id = acks[0].trajectory_id if acks else None
        assert recorder is not None
        deviation, lag, n = footwork_alignment(footwork, recorder.frames, traj_id,
                                               scenario.horizon_s)
        report = FootworkReport(
            planned_m=footwork.frames[-1].offset_m - footwork.offset(0.0),
            travelled_m=end.position_m - start.position_m, start_m=start.position_m,
            end_m=end.position_m, bound_m=footwork_deviation_bound(footwork,
                                                                   end.max_accel_m_s2),
            max_deviation_m=deviation, lag_s=lag, frames=n)
        if abs(report.travelled_m - report.planned_m) > FOOTWORK_TOLERANCE_M:
            problems.append(f"footwork: the base travelled {report.travelled_m:+.4f} m, not the "
                            f"footwork's {report.planned_m:+.4f} m")
        if recorder.error is not None:
            problems.append(f"telemetry: {recorder.error}")
    return Outcome(ok=ok and not problems, hit=hit, events=events, problems=problems,
                   planned_hit_s=plan.hit_time_s,
                   parries=parries_of(events, parry_times)[:n_parries],
                   planned_parries_s=plan.parry_times_s, footwork=report)
