"""The control loop and the thread-safe controller that the routes talk to.

One thread, the *control loop*, owns the backend (and so PyBullet): it is the only code that
calls it. Each tick, at ``control_rate_hz``, it

1. computes the joint goals from what is active — low-level joint rotations, or one trajectory
   (a request, a pose or a stream) — at the end of the tick,
2. clamps them: inside the joint limits, and no faster than the speed limits from the current
   goal (the safety clamp: nothing a client sends moves a joint past its limits),
3. writes them to the backend, poses the scene at the scene clock, steps the backend,
4. reads the joints, the hand and tip, the contacts; updates tracking errors and events.

With ``realtime = true`` ticks are paced by the wall clock; with ``false`` they run back to
back while something moves (tests, fast simulation) and at the control rate when idle. The
*control clock* (``t_s`` everywhere) is ticks × period, so trajectories and the scene run on the
same clock in both cases.

The routes call :class:`Controller` methods from the asyncio thread. They take a lock, check and
change the controller's state, and return at once; they never touch the backend. What must
run on the backend (the camera, the scene's bodies) is submitted to the loop as a callable
and awaited as a future.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import itertools
import logging
import math
import threading
import time
from collections import OrderedDict, deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import JOINT_NAMES, forward
from protocol.messages import (
    BaseState,
    ContactEvent,
    JointState,
    SceneStatus,
    Telemetry,
    TelemetryJoint,
    TrajectoryPoint,
    TrajectoryStatus,
)
from protocol.scenario import Scenario
from protocol.settings import Settings
from server.backends.base import Backend, JointFault, JointReading, LinkPoints
from server.base.control import BaseControl
from server.base.drive import create_drive
from server.errors import Conflict, NotFound, Unavailable
from server.planning import (
    JointMove,
    Plan,
    check_segment_speeds,
    joint_index,
    plan_joint_move,
    plan_pose,
    plan_trajectory,
    points_to_joints,
)
from server.scene import OpponentFeed, SceneRunner

log = logging.getLogger("avatar.control")
T = TypeVar("T")
FloatArray = NDArray[np.float64]

# A finished trajectory is done once every joint is this close to its last point (rad) ...
SETTLE_TOLERANCE_RAD = 2e-3
# ... or this long after its last point (s of control time), whichever comes first.
SETTLE_TIMEOUT_S = 0.5
# How many finished trajectories and contact events are kept for GET.
KEEP_TRAJECTORIES = 200
KEEP_EVENTS = 10_000
# How many recent ticks the loop statistics of /v1/health cover.
LOOP_STATS_TICKS = 1000
# A joint counts as moving above this speed (rad/s), for ``JointState.moving``.
MOVING_SPEED_RAD_S = 1e-3


@dataclass
class Snapshot:
    """The state read at the end of one tick."""

    step: int
    t_s: float
    wall_time_s: float
    readings: dict[str, JointReading]
    goals: FloatArray
    links: LinkPoints
    scene_t_s: float | None = None


@dataclass
class Trajectory:
    """An executing or finished motion of the whole arm."""

    id: str
    kind: Literal["trajectory", "pose", "stream"]
    space: Literal["hand", "joint"]
    plan: Plan
    n_points: int
    t0_s: float
    start_with_scene: bool = False
    state: Literal["running", "done", "aborted", "failed"] = "running"
    reason: str | None = None
    elapsed_s: float = 0.0
    err_now_m: float = 0.0
    err_max_m: float = 0.0
    err_sq_sum: float = 0.0
    err_count: int = 0
    joint_err_max_rad: float = 0.0
    final_error_rad: float | None = None
    # streams
    stream_open: bool = False
    last_frame_wall_s: float = 0.0
    ended_t_s: float | None = None  # control time at the stream's "end"
    listeners: list[Callable[[Trajectory], None]] = field(default_factory=list)

    def status(self) -> TrajectoryStatus:
        duration = self.plan.duration_s
        progress = 1.0 if duration <= 0 else min(1.0, self.elapsed_s / duration)
        if self.state == "done":
            progress = 1.0
        rms = math.sqrt(self.err_sq_sum / self.err_count) if self.err_count else 0.0
        return TrajectoryStatus(
            id=self.id, kind=self.kind, space=self.space, state=self.state,
            n_points=self.n_points, duration_s=duration, elapsed_s=self.elapsed_s,
            progress=progress, tracking_error_m=self.err_now_m,
            max_tracking_error_m=self.err_max_m, rms_tracking_error_m=rms,
            max_joint_error_rad=self.joint_err_max_rad, final_error_rad=self.final_error_rad,
            start_with_scene=self.start_with_scene, reason=self.reason)


class Controller:
    """The robot as the API sees it; see the module docstring."""

    def __init__(self, settings: Settings, backend_factory: Callable[[Settings], Backend]) -> None:
        self.settings = settings
        self.limb = settings.limb_model()
        self.dt_s = 1.0 / settings.avatar.control_rate_hz
        self.realtime = settings.avatar.realtime
        self.watchdog_s = settings.avatar.watchdog_timeout_s
        self.max_speed = np.array([j.max_speed_rad_s for _, j in settings.joints.items()])
        self.lower = self.limb.limits_array()[:, 0]
        self.upper = self.limb.limits_array()[:, 1]
        self._factory = backend_factory
        self._backend: Backend | None = None
        self._lock = threading.RLock()
        self._wanting = 0
        self._wanting_lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._calls: deque[tuple[Callable[[Backend], Any], concurrent.futures.Future[Any]]] = (
            deque())
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._started = threading.Event()
        self._start_error: BaseException | None = None
        self._ids = itertools.count(1)
        self._event_seq = itertools.count(1)
        self.start_wall_s = time.time()
        self.step = 0
        self.t_s = 0.0
        self.goal = np.array(settings.home(), dtype=np.float64)
        self.moves: dict[int, JointMove] = {}
        # where a finished trajectory left the reference: the arm keeps going there
        self.hold: FloatArray | None = None
        self.active: Trajectory | None = None
        self.trajectories: OrderedDict[str, Trajectory] = OrderedDict()
        self.estopped = False
        self.events: deque[ContactEvent] = deque(maxlen=KEEP_EVENTS)
        self.snapshot: Snapshot | None = None
        # wall-clock periods of the last ticks, s (the loop's jitter in real time)
        self.tick_periods: deque[float] = deque(maxlen=LOOP_STATS_TICKS)
        self.torque = dict.fromkeys(JOINT_NAMES, True)
        self.faults: dict[str, str] = {}
        # the backend halts the whole arm while any joint is faulted (real servos): every
        # motion is refused then, not only the faulted joint's
        self.fault_halts_arm = False
        self.loop_error: str | None = None
        # the scene clock and contacts (virtual mode), set once the backend exists
        self.scene: SceneRunner | None = None
        self.opponent = OpponentFeed()  # the observed opponent in telemetry (issue 16)
        # the wheeled base (settings [base]), set once the backend exists
        self.base: BaseControl | None = None

    # ------------------------------------------------------------------------ lifecycle

    def start(self) -> None:
        """Start the loop thread, which creates the backend; raise what creation raised."""
        self._thread = threading.Thread(target=self._run, name="avatar-control", daemon=True)
        self._thread.start()
        self._started.wait()
        if self._start_error is not None:
            self._thread.join()
            raise self._start_error

    def stop(self) -> None:
        self._stop.set()
        with self._wake:
            self._wake.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=10)

    @contextlib.contextmanager
    def _api(self) -> Iterator[None]:
        """The lock, for callers outside the loop. When the loop runs flat out (``realtime =
        false``) it would win the lock again and again; it steps aside while someone waits."""
        with self._wanting_lock:
            self._wanting += 1
        try:
            with self._wake:
                yield
        finally:
            with self._wanting_lock:
                self._wanting -= 1

    def call(self, fn: Callable[[Backend], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(backend)`` on the loop thread at the start of the next tick."""
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        with self._wake:
            if self._stop.is_set():
                future.set_exception(Unavailable("backend", "the control loop has stopped"))
                return future
            self._calls.append((fn, future))
            self._wake.notify_all()
        return future

    # ------------------------------------------------------------------------ queries

    def wait_snapshot(self) -> Snapshot:
        snap = self.snapshot
        if snap is None:  # pragma: no cover - start() waits for the first tick
            raise Unavailable("backend", "no reading yet")
        return snap

    def joint_states(self) -> list[JointState]:
        with self._api():
            snap = self.wait_snapshot()
            moving = self._moving_joints()
            return [self._joint_state(i, name, snap, moving) for i, name in enumerate(JOINT_NAMES)]

    def joint_state(self, name: str) -> JointState:
        i = joint_index(name)
        with self._api():
            snap = self.wait_snapshot()
            return self._joint_state(i, name, snap, self._moving_joints())

    def _joint_state(self, i: int, name: str, snap: Snapshot, moving: set[int]) -> JointState:
        r = snap.readings[name]
        return JointState(name=name, position_rad=r.position_rad, velocity_rad_s=r.velocity_rad_s,
                          goal_rad=float(snap.goals[i]), torque_enabled=r.torque_enabled,
                          moving=i in moving, load=r.load, voltage_v=r.voltage_v,
                          temperature_c=r.temperature_c, error=r.error, fault=r.fault)

    def _moving_joints(self) -> set[int]:
        if self.active is not None and self.active.state == "running":
            return {0, 1, 2}
        return set(self.moves)

    def telemetry(self, since_seq: int) -> tuple[Telemetry, int]:
        """A telemetry frame with the events after ``since_seq``, and the new cursor."""
        with self._api():
            snap = self.wait_snapshot()
            events = self._events_after(since_seq)
            cursor = events[-1].seq if events else since_seq
            active = self.active.id if self.active is not None else None
            estopped = self.estopped
        base = self.base.state() if self.base is not None else None
        joints = [TelemetryJoint(name=n, position_rad=r.position_rad,
                                 velocity_rad_s=r.velocity_rad_s, load=r.load,
                                 voltage_v=r.voltage_v, temperature_c=r.temperature_c,
                                 error=r.error, fault=r.fault)
                  for n, r in snap.readings.items()]
        return Telemetry(t_s=snap.t_s, wall_time_s=snap.wall_time_s, step=snap.step,
                         joints=joints, hand_m=snap.links.hand_m, tip_m=snap.links.tip_m,
                         scene_t_s=snap.scene_t_s, trajectory_id=active, estopped=estopped,
                         base=base, events=events,
                         opponent=self.opponent.current(self.scene)), cursor

    def loop_stats(self, ticks: int = LOOP_STATS_TICKS) -> tuple[int, float, float, float]:
        """``(ticks, p50, p99, max)`` of the wall-clock tick periods (s) over the last
        ``ticks`` ticks (at most :data:`LOOP_STATS_TICKS`)."""
        with self._api():
            periods = np.array(self.tick_periods)[-ticks:]
        if not len(periods):
            return 0, 0.0, 0.0, 0.0
        p50, p99 = np.percentile(periods, [50, 99])
        return len(periods), float(p50), float(p99), float(periods.max())

    def trajectory_status(self, traj_id: str) -> TrajectoryStatus:
        with self._api():
            traj = self.trajectories.get(traj_id)
            if traj is None:
                raise NotFound("id", f"no trajectory {traj_id!r}")
            return traj.status()

    def trajectory_list(self) -> list[TrajectoryStatus]:
        with self._api():
            return [t.status() for t in self.trajectories.values()]

    def event_list(self, since_seq: int = 0, kind: str | None = None) -> list[ContactEvent]:
        with self._api():
            return [e for e in self._events_after(since_seq) if kind is None or e.kind == kind]

    def _events_after(self, seq: int) -> list[ContactEvent]:
        """The events with a larger seq, oldest first, scanning from the newest (the lock is
        held): a telemetry frame costs what it sends, not the length of the log."""
        out = []
        for event in reversed(self.events):
            if event.seq <= seq:
                break
            out.append(event)
        out.reverse()
        return out

    # ------------------------------------------------------------------------ commands

    def _check_can_move(self, joints: list[int]) -> None:
        if self.loop_error is not None:
            raise Unavailable("backend", self.loop_error)
        if self.estopped:
            raise Conflict("stop", "the emergency stop is engaged: DELETE /v1/stop releases it")
        for i in joints:
            name = JOINT_NAMES[i]
            if name in self.faults:
                raise JointFault(name, self.faults[name])
        if self.fault_halts_arm and self.faults:
            name, reason = next(iter(self.faults.items()))
            raise JointFault(name, f"{reason} (the arm is halted until it recovers)")
        for i in joints:
            name = JOINT_NAMES[i]
            if not self.torque[name]:
                raise Conflict(name, f"torque is off: PUT /v1/joints/{name}/torque "
                               "{\"enabled\": true} first")

    def _check_no_trajectory(self) -> None:
        if self.active is not None and self.active.state == "running":
            raise Conflict("trajectory", f"trajectory {self.active.id} is running: wait for it "
                           f"or DELETE /v1/arm/trajectories/{self.active.id}")

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        i = joint_index(name)
        with self._api():
            self._check_can_move([i])
            self._check_no_trajectory()
            move = plan_joint_move(self.limb, self.max_speed, name, float(self.goal[i]),
                                   position, duration, speed, self.t_s, self.dt_s)
            if self.hold is not None:
                # the other joints keep going to where the last trajectory left them
                self.hold[i] = move.target_rad
            self.moves[i] = move
            self._wake.notify_all()
            return move

    def set_torque(self, name: str, enabled: bool) -> concurrent.futures.Future[None]:
        """Switch a joint's torque; the future completes once the backend has done it.

        Torque off aborts what drives the joint; torque on holds the joint where it is."""
        i = joint_index(name)

        def apply(backend: Backend) -> None:
            try:
                backend.set_torque(name, enabled)
            except BaseException:
                with self._lock:
                    self.torque[name] = was
                raise
            snap = self._read_state(backend)  # so that the answer shows the new state
            if enabled:
                with self._lock:
                    self.goal[i] = snap.readings[name].position_rad
                    if self.hold is not None:
                        self.hold[i] = self.goal[i]

        with self._api():
            if name in self.faults and enabled:
                raise JointFault(name, self.faults[name])
            was = self.torque[name]
            self.torque[name] = enabled
            if not enabled:
                self.moves.pop(i, None)
                if self.active is not None and self.active.state == "running":
                    self._finish(self.active, "aborted", f"torque off on the {name}")
            return self.call(apply)

    def start_trajectory(self, space: Literal["hand", "joint"],
                         points: list[TrajectoryPoint], start_with_scene: bool,
                         kind: Literal["trajectory", "pose"] = "trajectory") -> TrajectoryStatus:
        with self._api():
            self._check_can_move([0, 1, 2])
            self._check_no_trajectory()
            if start_with_scene:
                self._check_scene_startable()
            plan = plan_trajectory(self.limb, self.max_speed, space, points, self.goal.copy())
            traj = self._install(kind, space, plan, len(points), start_with_scene)
            return traj.status()

    def start_pose(self, hand: tuple[float, float], alpha: float, duration: float | None,
                   start_with_scene: bool) -> TrajectoryStatus:
        with self._api():
            self._check_can_move([0, 1, 2])
            self._check_no_trajectory()
            if start_with_scene:
                self._check_scene_startable()
            plan = plan_pose(self.limb, self.max_speed, hand, alpha, duration, self.goal.copy(),
                             self.dt_s)
            traj = self._install("pose", "hand", plan, 1, start_with_scene)
            return traj.status()

    def _install(self, kind: Literal["trajectory", "pose", "stream"],
                 space: Literal["hand", "joint"], plan: Plan, n_points: int,
                 start_with_scene: bool) -> Trajectory:
        traj_id = f"t{next(self._ids)}"
        traj = Trajectory(id=traj_id, kind=kind, space=space, plan=plan, n_points=n_points,
                          t0_s=self.t_s, start_with_scene=start_with_scene)
        self.moves.clear()
        self.hold = None
        self.active = traj
        self.trajectories[traj_id] = traj
        while len(self.trajectories) > KEEP_TRAJECTORIES:
            self.trajectories.popitem(last=False)
        if start_with_scene and self.scene is not None:
            # the shared scene clock: the scene's t = 0 is this trajectory's t = 0
            self.scene.start_clock(self.t_s, traj_id)
        self._wake.notify_all()
        return traj

    def _check_scene_startable(self) -> None:
        if self.scene is None or not self.scene.loaded():
            raise Conflict("start_with_scene", "no scene is loaded: PUT /v1/scene first")

    def abort(self, traj_id: str, reason: str = "aborted by the client") -> TrajectoryStatus:
        with self._api():
            traj = self.trajectories.get(traj_id)
            if traj is None:
                raise NotFound("id", f"no trajectory {traj_id!r}")
            if traj.state != "running":
                raise Conflict("id", f"trajectory {traj_id} is already {traj.state}")
            self._finish(traj, "aborted", reason)
            return traj.status()

    def emergency_stop(self) -> list[str]:
        """Abort everything and hold the arm where it is until :meth:`release_stop`."""
        with self._api():
            self.estopped = True
            aborted = []
            if self.active is not None and self.active.state == "running":
                aborted.append(self.active.id)
                self._finish(self.active, "aborted", "emergency stop")
            self.moves.clear()
            self._halt()
            if self.base is not None:
                self.base.halt("emergency stop")
            self._wake.notify_all()
            return aborted

    def release_stop(self) -> None:
        with self._api():
            self.estopped = False

    def _halt(self) -> None:
        """Goals := where the joints are now (the lock is held)."""
        snap = self.snapshot
        if snap is not None:
            self.goal = np.array([snap.readings[n].position_rad for n in JOINT_NAMES])
        self.moves.clear()
        self.hold = None

    def _finish(self, traj: Trajectory, state: Literal["done", "aborted", "failed"],
                reason: str | None) -> None:
        """End a trajectory (the lock is held); an aborted or failed one halts the arm."""
        if traj.state != "running":
            return
        traj.state = state
        traj.reason = reason
        traj.stream_open = False
        if self.active is traj:
            self.active = None
            self.hold = traj.plan.q[-1].copy() if state == "done" else None
        if state != "done":
            self._halt()
            log.info("trajectory %s %s: %s", traj.id, state, reason)
        for listener in traj.listeners:
            listener(traj)

    # ------------------------------------------------------------------------ the scene

    def _runner(self) -> SceneRunner:
        if self.scene is None:
            raise Unavailable("scene", f"there is no virtual scene in "
                              f"{self.settings.avatar.mode} mode")
        return self.scene

    def load_scene(self, scenario: Scenario | None) -> concurrent.futures.Future[SceneStatus]:
        """Replace the scene (None clears it); the future completes once its bodies exist."""
        runner = self._runner()
        with self._api():
            if (self.active is not None and self.active.state == "running"
                    and self.active.start_with_scene):
                raise Conflict("scene", f"trajectory {self.active.id} runs on the scene's "
                               "clock: wait for it or abort it first")

        def build(backend: Backend) -> SceneStatus:
            host = backend.scene_host()
            assert host is not None
            if scenario is None:
                host.clear()
            else:
                host.load(scenario)
            runner.use(scenario)
            state = runner.state_at(self.t_s)
            if state is not None:
                host.pose(state)
            return runner.status(self.t_s)

        return self.call(build)

    def start_scene(self) -> SceneStatus:
        """Start the scene clock now (t = 0), without a trajectory."""
        runner = self._runner()
        with self._api():
            if not runner.loaded():
                raise Conflict("scene", "no scene is loaded: PUT /v1/scene first")
            runner.start_clock(self.t_s, None)
            self._wake.notify_all()
            return runner.status(self.t_s)

    def scene_status(self) -> SceneStatus:
        return self._runner().status(self.t_s)

    # ------------------------------------------------------------------------ the base

    def _base(self) -> BaseControl:
        if self.base is None:
            raise Conflict("base", "these settings have no wheeled base: add a [base] table "
                           "(see config/virtual.toml)")
        return self.base

    def base_state(self) -> BaseState:
        """The base's state; mode "none" (position 0, at rest) where there is no base."""
        if self.base is None:
            return BaseState(mode="none", position_m=0.0, heading_rad=0.0, velocity_m_s=0.0)
        return self.base.state()

    def _check_base_can_move(self) -> BaseControl:
        base = self._base()
        with self._api():
            if self.loop_error is not None:
                raise Unavailable("backend", self.loop_error)
            if self.estopped:
                raise Conflict("stop", "the emergency stop is engaged: DELETE /v1/stop "
                               "releases it")
            self._wake.notify_all()
        return base

    def base_velocity(self, velocity_m_s: float, duration_s: float | None) -> BaseState:
        return self._check_base_can_move().request_velocity(velocity_m_s, duration_s)

    def base_move(self, distance_m: float) -> BaseState:
        return self._check_base_can_move().request_move(distance_m)

    def base_stop(self) -> BaseState:
        """Stop the base (allowed whatever the state: stopping is always safe)."""
        state = self._base().request_stop()
        with self._api():
            self._wake.notify_all()
        return state

    # ------------------------------------------------------------------------ streams

    def open_stream(self, space: Literal["hand", "joint"], start_with_scene: bool,
                    listener: Callable[[Trajectory], None] | None = None) -> Trajectory:
        """A streamed trajectory, empty until its first point: the arm holds where it is.
        ``listener`` is called (on whichever thread ends it) when the trajectory ends."""
        with self._api():
            self._check_can_move([0, 1, 2])
            self._check_no_trajectory()
            if start_with_scene:
                self._check_scene_startable()
            plan = Plan(np.array([0.0]), self.goal.copy()[None, :])
            traj = self._install("stream", space, plan, 0, start_with_scene)
            if listener is not None:
                traj.listeners.append(listener)
            traj.stream_open = True
            traj.last_frame_wall_s = time.monotonic()
            return traj

    def stream_frame(self, traj: Trajectory) -> None:
        """Any frame from the client: feed the watchdog."""
        with self._api():
            traj.last_frame_wall_s = time.monotonic()

    def stream_point(self, traj: Trajectory, point: TrajectoryPoint) -> int:
        """Validate and append one point; return its index. Raises like a trajectory request.

        The stream's t = 0 is the moment it opened; a point whose time is already past makes the
        arm go there at its speed limit (the safety clamp), not jump."""
        with self._api():
            traj.last_frame_wall_s = time.monotonic()
            if traj.state != "running":
                raise Conflict("stream", f"the stream is {traj.state}: {traj.reason}")
            if not traj.stream_open:
                raise Conflict("stream", "the stream has ended: no points after \"end\"")
            index = traj.n_points
            t_prev = float(traj.plan.times[-1]) if index else None
            times, q = points_to_joints(self.limb, traj.space, [point], offset=index,
                                        t_before=t_prev)
            check_segment_speeds(times, q, float(traj.plan.times[-1]), traj.plan.q[-1],
                                 self.max_speed, traj.space, offset=index)
            if index == 0 and times[0] <= 0:
                traj.plan = Plan(times.copy(), q.copy())
            else:
                traj.plan.append(float(times[0]), q[0])
            traj.n_points += 1
            self._wake.notify_all()
            return index

    def end_stream(self, traj: Trajectory) -> None:
        with self._api():
            traj.stream_open = False
            traj.ended_t_s = self.t_s

    def drop_stream(self, traj: Trajectory, reason: str) -> None:
        with self._api():
            if traj.state == "running" and traj.stream_open:
                self._finish(traj, "aborted", reason)

    # ------------------------------------------------------------------------ the loop

    def _run(self) -> None:
        try:
            self._backend = self._factory(self.settings)
            self.fault_halts_arm = self._backend.fault_halts_arm
            if self._backend.scene_host() is not None:
                self.scene = SceneRunner()
            drive = create_drive(self.settings, self._backend)
            if drive is not None and self.settings.base is not None:
                self.base = BaseControl(self.settings.base, drive)
            first = self._read_state(self._backend)
            with self._lock:
                # start from where the arm is (a real arm is not at home when switched on)
                self.goal = np.clip([first.readings[n].position_rad for n in JOINT_NAMES],
                                    self.lower, self.upper)
        except BaseException as err:  # report it to start() and end the thread
            if self._backend is not None:
                self._backend.close()  # the base failed after the backend opened
            self._start_error = err
            self._started.set()
            return
        self._started.set()
        backend = self._backend
        next_tick = time.perf_counter()
        last_tick = next_tick
        try:
            while not self._stop.is_set():
                if not self.realtime:
                    self._step_aside()
                self._run_calls(backend)
                self._tick(backend)
                now = time.perf_counter()
                with self._lock:
                    self.tick_periods.append(now - last_tick)
                last_tick = now
                if self.realtime:
                    next_tick += self.dt_s
                    delay = next_tick - time.perf_counter()
                    if delay > 0:
                        self._sleep(delay)
                    elif delay < -0.25:  # far behind (a debugger, a stall): do not catch up
                        next_tick = time.perf_counter()
                elif self._idle():
                    self._sleep(self.dt_s)
        except Exception as err:
            # a backend that failed (the simulator died, the bus vanished) or a bug: say so,
            # refuse commands from now on, keep answering reads
            log.exception("control loop failed; the arm is no longer controlled")
            with self._lock:
                self.loop_error = f"the control loop stopped: {err!r}"
                if self.active is not None and self.active.state == "running":
                    self._finish(self.active, "failed", self.loop_error)
        finally:
            with self._lock:
                self._stop.set()  # later calls fail at once instead of waiting for a tick
                moving = [JOINT_NAMES[i] for i in self.moves] + (
                    [f"trajectory {self.active.id}"] if self.active else [])
                if self.active is not None:
                    self._finish(self.active, "aborted", "the server stopped")
                self._halt()
            if moving:
                log.warning("stopped while the arm moved (%s): the arm is halted",
                            ", ".join(map(str, moving)))
            self._fail_calls()
            if self.base is not None:
                self.base.close()
            backend.close()  # a real arm: goal := present position, then the port is released

    def _step_aside(self) -> None:
        """Let the API threads in: give up the GIL, and wait (up to ~10 ms) while one of them
        waits for the lock."""
        time.sleep(0)
        for _ in range(100):
            if not self._wanting:
                return
            time.sleep(0.0001)

    def _sleep(self, seconds: float) -> None:
        with self._wake:
            if self._calls or self._stop.is_set():
                return
            if not self.realtime:
                self._wake.wait(seconds)  # woken early by a command
                return
        time.sleep(seconds)

    def _idle(self) -> bool:
        with self._lock:
            if self.moves or (self.active is not None and self.active.state == "running"):
                return False
            if self.scene is not None and self.scene.running(self.t_s):
                return False
            if self.base is not None and self.base.moving():
                return False
            snap = self.snapshot
            if snap is None:
                return False
            return all(abs(r.velocity_rad_s) < MOVING_SPEED_RAD_S
                       for r in snap.readings.values())

    def _run_calls(self, backend: Backend) -> None:
        while True:
            with self._lock:
                if not self._calls:
                    return
                fn, future = self._calls.popleft()
            if not future.set_running_or_notify_cancel():
                continue
            try:
                future.set_result(fn(backend))
            except BaseException as err:
                future.set_exception(err)

    def _fail_calls(self) -> None:
        with self._lock:
            while self._calls:
                _, future = self._calls.popleft()
                if future.set_running_or_notify_cancel():
                    future.set_exception(Unavailable("backend", "the control loop has stopped"))

    def _tick(self, backend: Backend) -> None:
        dt = self.dt_s
        t_next = self.t_s + dt
        with self._lock:
            self._watchdog()
            target = self._reference(t_next)
            # the safety clamp: within the limits, and within the speed limits of the goal
            step = self.max_speed * dt
            goal = np.clip(target, self.goal - step, self.goal + step)
            goal = np.clip(goal, self.lower, self.upper)
            self.goal = goal
            goals = {n: float(goal[i]) for i, n in enumerate(JOINT_NAMES) if self.torque[n]}
            speeds = dict(zip(JOINT_NAMES, self.max_speed.tolist(), strict=True))
            scene = self.scene
        backend.write_goals(goals, speeds)
        host = backend.scene_host() if scene is not None else None
        if scene is not None and host is not None:
            state = scene.state_at(t_next)
            if state is not None:
                host.pose(state)
        if self.base is not None:
            # before the physics step: the limb is carried to where the base is at t_next
            self.base.tick(t_next, dt)
        backend.step()
        with self._lock:
            self.step += 1
            self.t_s = self.step * dt
        snap = self._read_state(backend)
        events: list[ContactEvent] = []
        if scene is not None and host is not None and scene.loaded():
            events = scene.classify(host.contacts(), snap.t_s, snap.links.tip_m,
                                    snap.links.hand_m)
        with self._lock:
            self._track(snap, target)
            self._end_moves()
            for event in events:
                self._add_event(event)

    def _reference(self, t: float) -> FloatArray:
        """The goal that what is active asks for at control time t (the lock is held)."""
        q = self.goal.copy() if self.hold is None else self.hold.copy()
        traj = self.active
        if traj is not None and traj.state == "running":
            return traj.plan.at(t - traj.t0_s)
        for i, move in self.moves.items():
            q[i] = move.at(t)
        return q

    def _end_moves(self) -> None:
        # over once its time is past and the goal is at its target: a move that began while
        # a tick was under way trails its plan by one step (the safety clamp), and would
        # otherwise end one step short
        for i in [i for i, m in self.moves.items()
                  if self.t_s >= m.t0_s + m.duration_s
                  and self.goal[i] == min(max(m.target_rad, self.lower[i]), self.upper[i])]:
            del self.moves[i]

    def _read_state(self, backend: Backend) -> Snapshot:
        readings = backend.read()
        links = backend.link_points()
        if links is None:
            q = [readings[n].position_rad for n in JOINT_NAMES]
            pose = forward(self.limb, q)
            links = LinkPoints(hand_m=(float(pose.hand[0]), float(pose.hand[1])),
                               tip_m=(float(pose.tip[0]), float(pose.tip[1])),
                               source="forward kinematics of the joint readings")
        with self._lock:
            scene_t = self.scene.clock(self.t_s) if self.scene is not None else None
            snap = Snapshot(step=self.step, t_s=self.t_s, wall_time_s=time.time(),
                            readings=readings, goals=self.goal.copy(), links=links,
                            scene_t_s=scene_t)
            self.snapshot = snap
            self._faults(readings)
        return snap

    def _faults(self, readings: dict[str, JointReading]) -> None:
        faults = {n: r.fault for n, r in readings.items() if r.fault}
        for name, reason in faults.items():
            if name not in self.faults:
                log.warning("joint %s fault: %s", name, reason)
                i = JOINT_NAMES.index(name)
                self.moves.pop(i, None)
                if self.active is not None and self.active.state == "running":
                    self._finish(self.active, "failed", f"{name}: joint fault: {reason}")
                elif self.fault_halts_arm:
                    self._halt()
        for name in self.faults.keys() - faults.keys():
            log.warning("joint %s recovered", name)
        self.faults = faults

    def _track(self, snap: Snapshot, target: FloatArray) -> None:
        traj = self.active
        if traj is None or traj.state != "running":
            return
        q = np.array([snap.readings[n].position_rad for n in JOINT_NAMES])
        traj.elapsed_s = self.t_s - traj.t0_s
        ref_hand = forward(self.limb, target).hand
        err = float(np.hypot(snap.links.hand_m[0] - ref_hand[0],
                             snap.links.hand_m[1] - ref_hand[1]))
        traj.err_now_m = err
        traj.err_max_m = max(traj.err_max_m, err)
        traj.err_sq_sum += err * err
        traj.err_count += 1
        traj.joint_err_max_rad = max(traj.joint_err_max_rad, float(np.abs(q - target).max()))
        if traj.stream_open or traj.elapsed_s < traj.plan.duration_s:
            return
        final = float(np.abs(q - traj.plan.q[-1]).max())
        settled = final < SETTLE_TOLERANCE_RAD
        # a stream that ended late settles from its end, not from its last point's time
        ended = traj.plan.duration_s
        if traj.ended_t_s is not None:
            ended = max(ended, traj.ended_t_s - traj.t0_s)
        if settled or traj.elapsed_s >= ended + SETTLE_TIMEOUT_S:
            traj.final_error_rad = final
            self._finish(traj, "done", None)

    def _watchdog(self) -> None:
        traj = self.active
        if traj is None or traj.state != "running" or not traj.stream_open:
            return
        silent = time.monotonic() - traj.last_frame_wall_s
        if silent > self.watchdog_s:
            self._finish(traj, "aborted", f"watchdog: no frame from the streaming client for "
                         f"{silent:.3f} s (watchdog_timeout_s = {self.watchdog_s} s)")
            if self.base is not None:
                self.base.halt("watchdog")

    def _add_event(self, event: ContactEvent) -> None:
        traj = self.active
        self.events.append(event.model_copy(update={
            "seq": next(self._event_seq),
            "trajectory_id": traj.id if traj is not None else None}))

