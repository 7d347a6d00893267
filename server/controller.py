"""The controller the routes talk to: one facade over the parts of the Avatar's control.

* :mod:`server.control.loop` — the control loop: the thread that owns the backend and the
  clock, and the lock;
* :mod:`server.control.motion` — the motion supervisor: joint moves, trajectories, the guard,
  the safety clamp, the emergency stop, faults;
* :mod:`server.control.streams` — stream sessions and their watchdog;
* :mod:`server.control.events` — the event log.

The routes call :class:`Controller` methods from the asyncio thread. Each takes the loop's lock,
checks and changes the state, and returns at once; none touches the backend. What must run on
the backend (torque, the scene's bodies) is submitted to the loop as a callable and awaited as
a future. Refusals are the domain exceptions of :mod:`server.control.errors` (and
:class:`~server.backends.interface.JointFault`); :mod:`server.errors` turns them into answers.
"""

from __future__ import annotations

import concurrent.futures
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import JOINT_NAMES
from protocol.messages import (
    BaseState,
    BoutAnnotation,
    ContactEvent,
    JointState,
    PuppetStatus,
    SceneStatus,
    Telemetry,
    TelemetryJoint,
    TrajectoryPoint,
    TrajectoryStatus,
)
from protocol.scenario import Scenario
from protocol.settings import Settings
from server.backends.interface import Backend, JointFault
from server.base.control import BaseControl
from server.control.errors import (
    LoopStopped,
    NoBase,
    NoScene,
    PuppetPoseRefused,
    SceneInUse,
    SceneNotLoaded,
)
from server.control.events import EventLog
from server.control.loop import LOOP_STATS_TICKS, ControlLoop, Snapshot
from server.control.motion import JOINT_INDEX, ArrivalProbe, Space, Trajectory
from server.control.render import Renderer, RenderRequest
from server.planning import JointMove, joint_index
from server.scene import OpponentFeed, SceneRunner

T = TypeVar("T")
__all__ = ["LOOP_STATS_TICKS", "Controller", "HealthView", "Snapshot", "Trajectory", "health_of"]

# The loop is degraded when the p99 of its tick periods over the last LOOP_STATS_TICKS ticks
# exceeds this many control periods (50 ms at 100 Hz): a stream's points then arrive late at
# the motors, and the watchdog (0.25 s by default) is a few such ticks away.
DEGRADED_P99_PERIODS = 5.0
# ... judged once the window holds this many ticks (the first ticks, a handful, would make
# the p99 the slowest of them: the start-up)
DEGRADED_MIN_TICKS = 100


@dataclass(frozen=True)
class HealthView:
    """What ``GET /v1/health`` reports, read whole under the lock."""

    status: Literal["ok", "stopped", "degraded", "fault"]
    faults: dict[str, str]
    estopped: bool
    t_s: float
    step: int
    degraded_p99_s: float


def health_of(faults: dict[str, str], base_fault: str | None, loop_error: str | None,
              estopped: bool, realtime: bool, ticks: int, p99_s: float, dt_s: float,
              t_s: float, step: int) -> HealthView:
    """The health of a controller from its state (shared by :class:`Controller` and
    :class:`server.control.process.ProcessController`): faults, then the stop, then a
    degraded loop, else ok."""
    if base_fault is not None:
        faults = {**faults, "base": base_fault}
    if loop_error:
        faults = {**faults, "control": loop_error}  # the reason, where a client can read it
    bound = DEGRADED_P99_PERIODS * dt_s
    status: Literal["ok", "stopped", "degraded", "fault"] = "ok"
    if faults or loop_error:
        status = "fault"
    elif estopped:
        status = "stopped"
    elif realtime and ticks >= DEGRADED_MIN_TICKS and p99_s > bound:
        status = "degraded"
    return HealthView(status=status, faults=faults, estopped=estopped, t_s=t_s, step=step,
                      degraded_p99_s=bound)


class Controller:
    """The robot as the API sees it; see the module docstring."""

    def __init__(self, settings: Settings, backend_factory: Callable[[Settings], Backend]) -> None:
        self.settings = settings
        self.limb = settings.limb_model()
        self.events = EventLog()
        self.loop = ControlLoop(settings, backend_factory, self.events)
        self.motion = self.loop.motion
        self.streams = self.loop.streams
        self.dt_s = self.loop.dt_s
        self.start_wall_s = time.time()
        self.renderer = Renderer(settings)
        self.opponent = OpponentFeed()  # the observed opponent in telemetry (issue 16)
        # what the brain says it decided in the bout it fences (PUT /v1/bout, for the page);
        # one reference, replaced whole, so a reader never sees half of one
        self.bout: BoutAnnotation | None = None

    # -- lifecycle and the loop ------------------------------------------------------------

    def start(self) -> None:
        self.loop.start()

    def stop(self) -> None:
        self.loop.stop()
        self.renderer.close()

    def call(self, fn: Callable[[Backend], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(backend)`` on the loop thread at the start of the next tick."""
        return self.loop.call(fn)

    @property
    def scene(self) -> SceneRunner | None:
        return self.loop.scene

    @property
    def base(self) -> BaseControl | None:
        return self.loop.base

    # -- queries ---------------------------------------------------------------------------

    def wait_snapshot(self) -> Snapshot:
        snap = self.loop.snapshot
        if snap is None:  # pragma: no cover - start() waits for the first tick
            raise LoopStopped("no reading yet")
        return snap

    def _read_view(self) -> tuple[Snapshot, set[str]]:
        """The published snapshot and the moving joints, under the lock for no longer than it
        takes to copy them: the answer is built outside it (a reader holding the lock makes
        the control thread wait for it, and then for the GIL)."""
        with self.loop.api():
            return self.wait_snapshot(), self.motion.moving_joints()

    def joint_states(self) -> list[JointState]:
        snap, moving = self._read_view()
        return [self._joint_state(name, snap, moving) for name in JOINT_NAMES]

    def joint_state(self, name: str) -> JointState:
        joint_index(name)  # an unknown joint: 404
        snap, moving = self._read_view()
        return self._joint_state(name, snap, moving)

    @staticmethod
    def _joint_state(name: str, snap: Snapshot, moving: set[str]) -> JointState:
        r = snap.readings[name]
        return JointState(name=name, position_rad=r.position_rad, velocity_rad_s=r.velocity_rad_s,
                          goal_rad=float(snap.goals[JOINT_INDEX[name]]),
                          torque_enabled=r.torque_enabled, moving=name in moving, load=r.load,
                          voltage_v=r.voltage_v, temperature_c=r.temperature_c, error=r.error,
                          fault=r.fault)

    def telemetry(self, since_seq: int) -> tuple[Telemetry, int]:
        """A telemetry frame with the events after ``since_seq``, and the new cursor."""
        with self.loop.api():
            snap = self.wait_snapshot()
            active = self.motion.active.id if self.motion.active is not None else None
            estopped = self.motion.estopped
        events = self.events.after(since_seq)
        cursor = events[-1].seq if events else since_seq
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
        return self.loop.loop_stats(ticks)

    def health(self) -> HealthView:
        """Faults (joints, the base, a stopped loop) first, then the stop, then a degraded
        loop (see :data:`DEGRADED_P99_PERIODS`; only with ``realtime = true``: a loop that runs
        flat out has no pace to miss), else ok."""
        base_fault = self.base.state().fault if self.base is not None else None
        ticks, _, p99, _ = self.loop.loop_stats()
        with self.loop.api():
            m = self.motion
            return health_of(dict(m.faults), base_fault, m.loop_error, m.estopped,
                             self.loop.realtime, ticks, p99, self.dt_s, self.loop.t_s,
                             self.loop.step)

    def trajectory_status(self, traj_id: str) -> TrajectoryStatus:
        with self.loop.api():
            return self.motion.get(traj_id).status()

    def trajectory_list(self) -> list[TrajectoryStatus]:
        with self.loop.api():
            return [t.status() for t in self.motion.trajectories.values()]

    def event_list(self, since_seq: int = 0, kind: str | None = None) -> list[ContactEvent]:
        return self.events.list(since_seq, kind)

    # -- commands --------------------------------------------------------------------------

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        joint_index(name)
        with self.loop.api(wake=True):
            return self.motion.move_joint(name, position, duration, speed)

    def set_torque(self, name: str, enabled: bool) -> concurrent.futures.Future[None]:
        """Switch a joint's torque; the future completes once the backend has done it.

        Torque off aborts what drives the joint; torque on holds the joint where it is, and is
        the explicit command that re-arms a servo whose torque was lost (the backend refuses
        it, as a :class:`JointFault`, while the servo cannot be re-armed)."""
        joint_index(name)
        m = self.motion

        def apply(backend: Backend) -> None:
            try:
                backend.set_torque(name, enabled)
            except BaseException:
                with self.loop.api():
                    m.torque[name] = was
                raise
            snap = self.loop.read_state(backend)  # so that the answer shows the new state
            if enabled:
                with self.loop.api():
                    m.torque_on_at(name, snap.readings[name].position_rad)

        with self.loop.api(wake=True):
            reading = self.wait_snapshot().readings[name]
            if enabled and name in m.faults and not reading.torque_lost:
                raise JointFault(name, m.faults[name])
            was = m.torque[name]
            m.torque_changing(name, enabled)
            return self.loop.call(apply)

    def _check_scene_startable(self) -> None:
        if self.scene is None or not self.scene.loaded():
            raise SceneNotLoaded("start_with_scene")

    def _started(self, traj: Trajectory) -> TrajectoryStatus:
        if traj.start_with_scene and self.scene is not None:
            # the shared scene clock: the scene's t = 0 is this trajectory's t = 0
            self.scene.start_clock(traj.t0_s, traj.id)
        return traj.status()

    def start_trajectory(self, space: Space, points: list[TrajectoryPoint],
                         start_with_scene: bool,
                         kind: Literal["trajectory", "pose"] = "trajectory") -> TrajectoryStatus:
        with self.loop.api(wake=True):
            self.motion.check_can_move()
            if start_with_scene:
                self._check_scene_startable()
            return self._started(self.motion.start_trajectory(space, points, start_with_scene,
                                                              kind))

    def start_pose(self, hand: tuple[float, float], alpha: float, duration: float | None,
                   start_with_scene: bool) -> TrajectoryStatus:
        with self.loop.api(wake=True):
            self.motion.check_can_move()
            if start_with_scene:
                self._check_scene_startable()
            return self._started(self.motion.start_pose(hand, alpha, duration,
                                                        start_with_scene))

    def abort(self, traj_id: str, reason: str = "aborted by the client") -> TrajectoryStatus:
        with self.loop.api(wake=True):
            return self.motion.abort(traj_id, reason).status()

    def emergency_stop(self) -> list[str]:
        """Abort everything and hold the arm (and the base) where it is until
        :meth:`release_stop`."""
        with self.loop.api(wake=True):
            aborted = self.motion.emergency_stop()
            if self.base is not None:
                self.base.halt("emergency stop")
            return aborted

    def release_stop(self) -> None:
        with self.loop.api():
            self.motion.release_stop()

    # -- the scene -------------------------------------------------------------------------

    def _runner(self) -> SceneRunner:
        if self.scene is None:
            raise NoScene(self.settings.avatar.mode)
        return self.scene

    def load_scene(self, scenario: Scenario | None, observe_only: bool = False,
                   puppet: bool = False) -> concurrent.futures.Future[SceneStatus]:
        """Replace the scene (None clears it), its script withheld from clients when
        ``observe_only``; with ``puppet`` its blade is moved by a person
        (:meth:`pose_puppet`) and withheld too. The future completes once its bodies exist.
        A refused load leaves the scene there as it was, withheld or not."""
        runner = self._runner()
        if puppet and scenario is not None and scenario.objects.blade is None:
            raise PuppetPoseRefused("objects.blade", "a puppet scene needs a blade to move")
        with self.loop.api():
            active = self.motion.active
            if active is not None and active.running and active.start_with_scene:
                raise SceneInUse(active.id)

        def build(backend: Backend) -> SceneStatus:
            host = backend.scene_host()
            assert host is not None
            if scenario is None:
                host.clear()
            else:
                host.load(scenario)
            runner.use(scenario, observe_only=observe_only, puppet=puppet)
            state = runner.state_at(self.loop.t_s)
            if state is not None:
                host.pose(state)
            return runner.status(self.loop.t_s)

        return self.loop.call(build)

    def start_scene(self) -> SceneStatus:
        """Start the scene clock now (t = 0), without a trajectory."""
        runner = self._runner()
        with self.loop.api(wake=True):
            if not runner.loaded():
                raise SceneNotLoaded("scene")
            runner.start_clock(self.loop.t_s, None)
            return runner.status(self.loop.t_s)

    def render(self, width: int, height: int) -> concurrent.futures.Future[NDArray[np.uint8]]:
        """A camera image ``(height, width, 3)`` of the scene as it is now, drawn by the
        renderer process from a snapshot (:mod:`server.control.render`): the loop does not
        wait for it. Refused when too large or too soon after the last."""
        self._runner()
        self.renderer.admit(width, height)
        return self.renderer.draw(self.render_request(width, height))

    def render_request(self, width: int, height: int) -> RenderRequest:
        """What the renderer draws of the scene as it is now (the snapshot, the scenario)."""
        runner = self._runner()
        with self.loop.api():
            snap = self.wait_snapshot()
        with runner.lock:
            scenario = runner.scenario
            parries = tuple(runner.parry_times_s)
        return RenderRequest(
            width=width, height=height,
            joints_rad=tuple(snap.readings[n].position_rad for n in JOINT_NAMES),
            base_x_m=snap.base_x_m if self.base is not None else None,
            scenario_json=None if scenario is None else scenario.model_dump_json(),
            scene_t_s=snap.scene_t_s, parry_times_s=parries)

    def scene_status(self) -> SceneStatus:
        return self._runner().status(self.loop.t_s)

    def pose_puppet(self, blade_m: list[tuple[float, float]] | None,
                    stamp_s: float | None = None) -> PuppetStatus:
        """A person's pose of the puppet blade (made at ``stamp_s`` on the sender's clock);
        the loop moves the blade towards it once its time has come."""
        return self._runner().pose_puppet(blade_m, stamp_s, self.loop.t_s)

    # -- the base --------------------------------------------------------------------------

    def _base(self) -> BaseControl:
        if self.base is None:
            raise NoBase()
        return self.base

    def base_state(self) -> BaseState:
        """The base's state; mode "none" (position 0, at rest) where there is no base."""
        if self.base is None:
            return BaseState(mode="none", position_m=0.0, heading_rad=0.0, velocity_m_s=0.0)
        return self.base.state()

    def _base_can_move(self) -> BaseControl:
        base = self._base()
        with self.loop.api(wake=True):
            self.motion.check_not_halted()
        return base

    def base_velocity(self, velocity_m_s: float, duration_s: float | None) -> BaseState:
        return self._base_can_move().request_velocity(velocity_m_s, duration_s)

    def base_move(self, distance_m: float) -> BaseState:
        return self._base_can_move().request_move(distance_m)

    def base_stop(self) -> BaseState:
        """Stop the base (allowed whatever the state: stopping is always safe)."""
        state = self._base().request_stop()
        with self.loop.api(wake=True):
            pass
        return state

    # -- streams ---------------------------------------------------------------------------

    def open_stream(self, space: Space, start_with_scene: bool,
                    listener: Callable[[Trajectory], None] | None = None,
                    arrivals: ArrivalProbe | None = None) -> Trajectory:
        """A streamed trajectory, empty until its first point: the arm holds where it is.
        ``listener`` is called (on whichever thread ends it) when the trajectory ends;
        ``arrivals`` feeds the watchdog with the client's bytes as they reach the socket."""
        with self.loop.api(wake=True):
            self.motion.check_can_move()
            if start_with_scene:
                self._check_scene_startable()
            traj = self.streams.open(space, start_with_scene, listener, arrivals)
            self._started(traj)
            return traj

    def stream_frame(self, traj: Trajectory) -> None:
        with self.loop.api():
            self.streams.frame(traj)

    def stream_point(self, traj: Trajectory, point: TrajectoryPoint) -> int:
        with self.loop.api(wake=True):
            return self.streams.point(traj, point)

    def end_stream(self, traj: Trajectory) -> None:
        with self.loop.api():
            self.streams.end(traj)

    def drop_stream(self, traj: Trajectory, reason: str) -> None:
        with self.loop.api():
            self.streams.drop(traj, reason)
