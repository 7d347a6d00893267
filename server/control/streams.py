"""Stream sessions: a trajectory fed point by point over ``/v1/ws/trajectory``, and its
watchdog. Called with the control loop's lock held, like the motion supervisor.

The watchdog judges the client by when its bytes *arrive* at the server's socket, not by when
the event loop gets to them: under a flood of reads the event loop can be a quarter of a second
behind (it serves every ready request before it reads the stream's next frame), and a client
sending a point every 40 ms was aborted for "no frame for 0.251 s" (issue 18 item 9). Each tick
the watchdog asks the stream's :class:`~server.control.motion.ArrivalProbe` whether bytes came
since the last tick (the socket's unread bytes plus those read: a dead client sends none, and
the watchdog fires 0.25 s after its last byte as before); a frame the app processes feeds it too.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from protocol.messages import TrajectoryPoint
from server.control.errors import StreamOver
from server.control.motion import ArrivalProbe, MotionSupervisor, Space, Trajectory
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
             listener: Callable[[Trajectory], None] | None = None,
             arrivals: ArrivalProbe | None = None) -> Trajectory:
        """A streamed trajectory, empty until its first point: the arm holds where it is.
        ``listener`` is called (on whichever thread ends it) when the trajectory ends;
        ``arrivals`` tells the watchdog when the client's bytes reach the socket (None: only
        the frames the app processes feed it). The caller has run the guard
        (``motion.check_can_move()``)."""
        m = self.motion
        plan = Plan(np.array([0.0]), m.goal.copy()[None, :])
        traj = m.install("stream", space, plan, 0, start_with_scene)
        if listener is not None:
            traj.listeners.append(listener)
        traj.stream_open = True
        traj.last_frame_wall_s = time.monotonic()
        traj.arrivals = arrivals
        if arrivals is not None:
            arrivals.arrived()  # what came before the stream opened is not evidence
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
        now = time.monotonic()
        if traj.arrivals is not None and traj.arrivals.arrived():
            traj.last_frame_wall_s = now  # bytes came within the last tick
        silent = now - traj.last_frame_wall_s
        if silent <= self.watchdog_s:
            return False
        self.motion.finish(traj, "aborted", f"watchdog: no frame from the streaming client "
                           f"for {silent:.3f} s (watchdog_timeout_s = {self.watchdog_s} s)")
        return True
