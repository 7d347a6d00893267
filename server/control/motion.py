"""The motion supervisor: what the arm is asked to do, the guard, the safety clamp, stop.

It owns the joint goals and what drives them: low-level joint moves, one trajectory at a time
(a request, a pose or a stream), the registry of trajectories, the emergency stop, the torque
flags and the faults the backend reports. It does no I/O and has no thread: every method is
called with the control loop's lock held (by the loop at each tick, or by the controller for
a request), so its state is always seen whole.

Joints are named (``"shoulder"``, ``"elbow"``, ``"wrist"``); vectors of the three are in the
order of :data:`protocol.kinematics.JOINT_NAMES`.
"""

from __future__ import annotations

import itertools
import logging
import math
from collections import OrderedDict
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from typing import Literal, Protocol

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import JOINT_NAMES, forward
from protocol.messages import TrajectoryPoint, TrajectoryStatus
from protocol.settings import Settings
from server.backends.interface import JointFault, JointReading
from server.control.errors import (
    EmergencyStopEngaged,
    LoopStopped,
    TorqueOff,
    TrajectoryOver,
    TrajectoryRunning,
    UnknownTrajectory,
)
from server.control.smoothing import JerkLimiter
from server.planning import JointMove, Plan, plan_joint_move, plan_pose, plan_trajectory

log = logging.getLogger("avatar.control")
FloatArray = NDArray[np.float64]
JOINT_INDEX = {name: i for i, name in enumerate(JOINT_NAMES)}

# A finished trajectory is done once every joint is this close to its last point (rad) ...
SETTLE_TOLERANCE_RAD = 2e-3
# ... or this long after its last point (s of control time), whichever comes first.
SETTLE_TIMEOUT_S = 0.5
# How many finished trajectories are kept for GET.
KEEP_TRAJECTORIES = 200

Kind = Literal["trajectory", "pose", "stream"]
Space = Literal["hand", "joint"]


class ArrivalProbe(Protocol):
    """Whether bytes from a streaming client reached the server since the last call (called
    by the watchdog on the control thread): see :class:`server.limits.SocketArrivals`."""

    def arrived(self) -> bool: ...


@dataclass
class Trajectory:
    """An executing or finished motion of the whole arm."""

    id: str
    kind: Kind
    space: Space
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
    # bytes from the streaming client at the server's socket, read or not (the watchdog's
    # evidence that the client is alive while the event loop has not got to its frames)
    arrivals: ArrivalProbe | None = None
    ended_t_s: float | None = None  # control time at the stream's "end"
    listeners: list[Callable[[Trajectory], None]] = field(default_factory=list)

    @property
    def running(self) -> bool:
        return self.state == "running"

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


def positions(readings: Mapping[str, JointReading]) -> FloatArray:
    """The joints' present positions, ``(3,)`` rad, in the order of ``JOINT_NAMES``."""
    return np.array([readings[n].position_rad for n in JOINT_NAMES], dtype=np.float64)


class MotionSupervisor:
    """See the module docstring. ``clock()`` is the control loop's clock, s."""

    def __init__(self, settings: Settings, dt_s: float, clock: Callable[[], float]) -> None:
        self.limb = settings.limb_model()
        self.dt_s = dt_s
        self._clock = clock
        self.max_speed = np.array([j.max_speed_rad_s for _, j in settings.joints.items()])
        self.lower = self.limb.limits_array()[:, 0]
        self.upper = self.limb.limits_array()[:, 1]
        self.goal: FloatArray = np.array(settings.home(), dtype=np.float64)
        self.moves: dict[str, JointMove] = {}
        # where a finished trajectory left the reference: the arm keeps going there
        self.hold: FloatArray | None = None
        self.active: Trajectory | None = None
        self.trajectories: OrderedDict[str, Trajectory] = OrderedDict()
        self.estopped = False
        self.torque = dict.fromkeys(JOINT_NAMES, True)
        self.faults: dict[str, str] = {}
        # the backend halts the whole arm while any joint is faulted (real servos): every
        # motion is refused then, not only the faulted joint's
        self.fault_halts_arm = False
        self.loop_error: str | None = None
        # the present positions, as last read (None before the first reading)
        self.present: FloatArray | None = None
        self._ids = itertools.count(1)
        # jerk-limited goals before the clamp, where the settings give the limits
        self.smoother: JerkLimiter | None = None
        if settings.joints.smoothed:
            joints = [j for _, j in settings.joints.items()]
            self.smoother = JerkLimiter(
                dt_s, self.lower, self.upper, self.max_speed,
                np.array([j.max_acceleration_rad_s2 for j in joints], dtype=np.float64),
                np.array([j.max_jerk_rad_s3 for j in joints], dtype=np.float64), self.goal)

    # -- the guard --------------------------------------------------------------------------

    def check_not_halted(self) -> None:
        """What refuses any motion, of the arm or the base: a dead loop, the stop."""
        if self.loop_error is not None:
            raise LoopStopped(self.loop_error)
        if self.estopped:
            raise EmergencyStopEngaged()

    def check_can_move(self, joints: Iterable[str] = JOINT_NAMES, *,
                       trajectory_free: bool = True) -> None:
        """Refuse a motion of these joints: the loop, the stop, a fault (of these joints, or
        of any where a fault halts the arm), torque off, and (``trajectory_free``) a running
        trajectory."""
        joints = list(joints)
        self.check_not_halted()
        for name in joints:
            if name in self.faults:
                raise JointFault(name, self.faults[name])
        if self.fault_halts_arm and self.faults:
            name, reason = next(iter(self.faults.items()))
            raise JointFault(name, f"{reason} (the arm is halted until it recovers)")
        for name in joints:
            if not self.torque[name]:
                raise TorqueOff(name)
        if trajectory_free and self.active is not None and self.active.running:
            raise TrajectoryRunning(self.active.id)

    # -- commands ---------------------------------------------------------------------------

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        self.check_can_move([name])
        i = JOINT_INDEX[name]
        move = plan_joint_move(self.limb, self.max_speed, name, float(self.goal[i]),
                               position, duration, speed, self._clock(), self.dt_s)
        if self.hold is not None:
            # the other joints keep going to where the last trajectory left them
            self.hold[i] = move.target_rad
        self.moves[name] = move
        return move

    def start_trajectory(self, space: Space, points: list[TrajectoryPoint],
                         start_with_scene: bool, kind: Kind = "trajectory") -> Trajectory:
        self.check_can_move()
        plan = plan_trajectory(self.limb, self.max_speed, space, points, self.goal.copy())
        return self.install(kind, space, plan, len(points), start_with_scene)

    def start_pose(self, hand: tuple[float, float], alpha: float, duration: float | None,
                   start_with_scene: bool) -> Trajectory:
        self.check_can_move()
        plan = plan_pose(self.limb, self.max_speed, hand, alpha, duration, self.goal.copy(),
                         self.dt_s)
        return self.install("pose", "hand", plan, 1, start_with_scene)

    def install(self, kind: Kind, space: Space, plan: Plan, n_points: int,
                start_with_scene: bool) -> Trajectory:
        """Make this the active trajectory (the guard has passed); it starts now."""
        traj_id = f"t{next(self._ids)}"
        traj = Trajectory(id=traj_id, kind=kind, space=space, plan=plan, n_points=n_points,
                          t0_s=self._clock(), start_with_scene=start_with_scene)
        self.moves.clear()
        self.hold = None
        self.active = traj
        self.trajectories[traj_id] = traj
        while len(self.trajectories) > KEEP_TRAJECTORIES:
            self.trajectories.popitem(last=False)
        return traj

    def get(self, traj_id: str) -> Trajectory:
        traj = self.trajectories.get(traj_id)
        if traj is None:
            raise UnknownTrajectory(traj_id)
        return traj

    def abort(self, traj_id: str, reason: str) -> Trajectory:
        traj = self.get(traj_id)
        if not traj.running:
            raise TrajectoryOver(traj_id, traj.state)
        self.finish(traj, "aborted", reason)
        return traj

    def emergency_stop(self) -> list[str]:
        """Abort everything and hold where the arm is until :meth:`release_stop`; the ids of
        what was aborted."""
        self.estopped = True
        aborted = []
        if self.active is not None and self.active.running:
            aborted.append(self.active.id)
            self.finish(self.active, "aborted", "emergency stop")
        self.halt()
        return aborted

    def release_stop(self) -> None:
        self.estopped = False

    def torque_changing(self, name: str, enabled: bool) -> None:
        """Torque off aborts what drives the joint (torque on is applied by the backend)."""
        self.torque[name] = enabled
        if not enabled:
            self.moves.pop(name, None)
            if self.active is not None and self.active.running:
                self.finish(self.active, "aborted", f"torque off on the {name}")

    def torque_on_at(self, name: str, position_rad: float) -> None:
        """Torque is on again: the joint holds where it is."""
        i = JOINT_INDEX[name]
        self.goal[i] = position_rad
        if self.hold is not None:
            self.hold[i] = position_rad
        if self.smoother is not None:
            self.smoother.reset(self.goal)

    def halt(self) -> None:
        """Goals := where the joints are now; nothing moves until a new command."""
        if self.present is not None:
            self.goal = self.present.copy()
        if self.smoother is not None:
            self.smoother.reset(self.goal)  # a stop is not smoothed (server/control/smoothing)
        self.moves.clear()
        self.hold = None

    def finish(self, traj: Trajectory, state: Literal["done", "aborted", "failed"],
               reason: str | None) -> None:
        """End a trajectory; an aborted or failed one halts the arm."""
        if not traj.running:
            return
        traj.state = state
        traj.reason = reason
        traj.stream_open = False
        if self.active is traj:
            self.active = None
            self.hold = traj.plan.q[-1].copy() if state == "done" else None
        if state != "done":
            self.halt()
            log.info("trajectory %s %s: %s", traj.id, state, reason)
        for listener in traj.listeners:
            listener(traj)

    # -- the loop's side --------------------------------------------------------------------

    def moving_joints(self) -> set[str]:
        if self.active is not None and self.active.running:
            return set(JOINT_NAMES)
        return set(self.moves)

    def busy(self) -> bool:
        return bool(self.moves) or (self.active is not None and self.active.running)

    def reference(self, t: float) -> FloatArray:
        """The goal that what is active asks for at control time t."""
        traj = self.active
        if traj is not None and traj.running:
            return traj.plan.at(t - traj.t0_s)
        q = self.goal.copy() if self.hold is None else self.hold.copy()
        for name, move in self.moves.items():
            q[JOINT_INDEX[name]] = move.at(t)
        return q

    def next_goal(self, target: FloatArray) -> FloatArray:
        """The safety clamp: within the joint limits, and within one period's speed limit
        of the present goal. Nothing a client sends moves a goal past these. With jerk-limited
        goals (``self.smoother``) the generator's next state comes first, then the clamp."""
        previous = self.goal
        if self.smoother is not None:
            target = self.smoother.step(np.clip(target, self.lower, self.upper))
        step = self.max_speed * self.dt_s
        goal = np.clip(target, previous - step, previous + step)
        self.goal = np.clip(goal, self.lower, self.upper)
        if self.smoother is not None:
            self.smoother.sync(self.goal, previous)
        return self.goal

    def end_moves(self) -> None:
        # over once its time is past and the goal is at its target: a move that began while
        # a tick was under way trails its plan by one step (the safety clamp), and would
        # otherwise end one step short
        t = self._clock()
        for name in [n for n, m in self.moves.items()
                     if t >= m.t0_s + m.duration_s
                     and self.goal[JOINT_INDEX[n]] == min(max(m.target_rad,
                                                              self.lower[JOINT_INDEX[n]]),
                                                          self.upper[JOINT_INDEX[n]])]:
            del self.moves[name]

    def observe(self, readings: Mapping[str, JointReading]) -> None:
        """A new reading: note the present positions and the faults.

        A new fault drops what moves the joint (the whole arm where a fault halts it). When a
        fault clears, every joint holds where it *is* now — not where its goal was before the
        fault (a servo moved while it was silent would be driven back) — and nothing moves
        until a new command."""
        self.present = positions(readings)
        faults = {n: r.fault for n, r in readings.items() if r.fault}
        for name, reason in faults.items():
            if name not in self.faults:
                log.warning("joint %s fault: %s", name, reason)
                self.moves.pop(name, None)
                if self.active is not None and self.active.running:
                    self.finish(self.active, "failed", f"{name}: joint fault: {reason}")
                elif self.fault_halts_arm:
                    self.halt()
        recovered = self.faults.keys() - faults.keys()
        for name in recovered:
            log.warning("joint %s recovered: holding where it is", name)
        if recovered:
            self.halt()
        self.faults = faults

    def track(self, readings: Mapping[str, JointReading], hand_m: tuple[float, float],
              target: FloatArray) -> None:
        """Tracking errors of the active trajectory, and its end once it has settled."""
        traj = self.active
        if traj is None or not traj.running:
            return
        q = positions(readings)
        traj.elapsed_s = self._clock() - traj.t0_s
        ref_hand = forward(self.limb, target).hand
        err = float(np.hypot(hand_m[0] - ref_hand[0], hand_m[1] - ref_hand[1]))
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
            self.finish(traj, "done", None)
