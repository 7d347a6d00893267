"""Stream sessions: a trajectory fed point by point over ``/v1/ws/trajectory``, and its
watchdog. Called with the control loop's lock held, like the motion supervisor."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from protocol.messages import TrajectoryPoint
from server.control.errors import StreamOver
from server.control.motion import MotionSupervisor, Space, Trajectory
from server.planning import Plan, check_segment_speeds, points_to_joints


class StreamSessions:
    """Open, feed, end and drop streamed trajectories; abort one whose client falls silent
    for longer than ``watchdog_s``."""

    def __init__(self, motion: MotionSupervisor, watchdog_s: float,
                 clock: Callable[[], float]) -> None:
        self.motion = motion
        self.watchdog_s = watchdog_s
        self._clock = clock

    def open(self, space: Space, start_with_scene: bool,
             listener: Callable[[Trajectory], None] | None = None) -> Trajectory:
        """A streamed trajectory, empty until its first point: the arm holds where it is.
        ``listener`` is called (on whichever thread ends it) when the trajectory ends. The
        caller has run the guard (``motion.check_can_move()``)."""
        m = self.motion
        plan = Plan(np.array([0.0]), m.goal.copy()[None, :])
        traj = m.install("stream", space, plan, 0, start_with_scene)
        if listener is not None:
            traj.listeners.append(listener)
        traj.stream_open = True
        traj.last_frame_wall_s = time.monotonic()
        return traj

    def frame(self, traj: Trajectory) -> None:
        """Any frame from the client: feed the watchdog."""
        traj.last_frame_wall_s = time.monotonic()

    def point(self, traj: Trajectory, point: TrajectoryPoint) -> int:
        """Validate and append one point; return its index. Raises like a trajectory request.

        The stream's t = 0 is the moment it opened; a point whose time is already past makes the
        arm go there at its speed limit (the safety clamp), not jump."""
        traj.last_frame_wall_s = time.monotonic()
        if not traj.running:
            raise StreamOver(f"the stream is {traj.state}: {traj.reason}")
        if not traj.stream_open:
            raise StreamOver("the stream has ended: no points after \"end\"")
        m = self.motion
        index = traj.n_points
        t_prev = float(traj.plan.times[-1]) if index else None
        times, q = points_to_joints(m.limb, traj.space, [point], offset=index, t_before=t_prev)
        check_segment_speeds(times, q, float(traj.plan.times[-1]), traj.plan.q[-1],
                             m.max_speed, traj.space, offset=index)
        if index == 0 and times[0] <= 0:
            traj.plan = Plan(times.copy(), q.copy())
        else:
            traj.plan.append(float(times[0]), q[0])
        traj.n_points += 1
        return index

    def end(self, traj: Trajectory) -> None:
        traj.stream_open = False
        traj.ended_t_s = self._clock()

    def drop(self, traj: Trajectory, reason: str) -> None:
        if traj.running and traj.stream_open:
            self.motion.finish(traj, "aborted", reason)

    def watchdog(self) -> bool:
        """Abort the active stream if its client has been silent too long; whether it did."""
        traj = self.motion.active
        if traj is None or not traj.running or not traj.stream_open:
            return False
        silent = time.monotonic() - traj.last_frame_wall_s
        if silent <= self.watchdog_s:
            return False
        self.motion.finish(traj, "aborted", f"watchdog: no frame from the streaming client "
                           f"for {silent:.3f} s (watchdog_timeout_s = {self.watchdog_s} s)")
        return True
