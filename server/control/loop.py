"""The control loop: one thread that owns the backend (and so PyBullet) and the clock.

It is the only code that calls the backend. Each tick, at ``control_rate_hz``, it

1. asks the motion supervisor for the joint goals at the end of the tick (low-level joint
   moves, or one trajectory) and clamps them (the safety clamp: inside the joint limits, and no
   faster than the speed limits from the current goal),
2. writes them to the backend, poses the scene at the scene clock, ticks the wheeled base,
   steps the backend,
3. reads the joints, the hand and tip, the contacts, and hands them to the supervisor (faults,
   tracking errors) and the event log.

With ``realtime = true`` ticks are paced by the wall clock, never faster than the control
rate (a late tick delays the control clock, which is never caught up); with ``false`` they
run back to back while something moves (tests, fast simulation) and at the control rate when
idle, which only a virtual Avatar may do (a real arm or base needs ``realtime = true``). The
*control clock* (``t_s`` everywhere) is ticks × period, so trajectories and the scene run on the
same clock in both cases.

Other threads take :meth:`ControlLoop.api` (the lock) to read or change the supervisor's
state, and never touch the backend: what must run on it is submitted with :meth:`call`.
"""

from __future__ import annotations

import concurrent.futures
import contextlib
import logging
import os
import threading
import time
from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any, TypeVar

import numpy as np

from protocol.kinematics import JOINT_NAMES, forward
from protocol.messages import ContactEvent
from protocol.settings import Settings
from server.backends.interface import Backend, JointReading, LinkPoints
from server.base.control import BaseControl
from server.base.factory import create_drive
from server.control.errors import LoopStopped
from server.control.events import EventLog
from server.control.motion import FloatArray, MotionSupervisor
from server.control.streams import StreamSessions
from server.scene import SceneRunner

log = logging.getLogger("avatar.control")
T = TypeVar("T")

# The loop's scheduling policy, for the bench's comparisons (docs/controller.md): "fifo"
# (SCHED_FIFO, priority CONTROL_FIFO_PRIORITY), "nice" (nice CONTROL_NICE) or "default";
# AVATAR_CONTROL_CPU=N pins it to CPU N. The control process asks for "fifo" by default; the
# loop thread asks for nothing unless the variable is set.
SCHED_ENV = "AVATAR_CONTROL_SCHED"
CPU_ENV = "AVATAR_CONTROL_CPU"
CONTROL_FIFO_PRIORITY = 10
CONTROL_NICE = -10


def apply_scheduling(policy: str) -> str:
    """Apply a policy (see :data:`SCHED_ENV`) to the calling thread (and the threads it starts
    from now on); what was granted, in words (a refusal leaves the default, and says why)."""
    granted = "the default"
    try:
        if policy == "fifo":
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(CONTROL_FIFO_PRIORITY))
            granted = f"SCHED_FIFO priority {CONTROL_FIFO_PRIORITY}"
        elif policy == "nice":
            os.setpriority(os.PRIO_PROCESS, 0, CONTROL_NICE)
            granted = f"nice {CONTROL_NICE}"
        elif policy != "default":
            return f"the default ({SCHED_ENV}={policy!r} is none of fifo, nice, default)"
    except (OSError, AttributeError) as err:
        granted = f"the default ({policy} refused: {err})"
    cpu = os.environ.get(CPU_ENV)
    if cpu:
        try:
            os.sched_setaffinity(0, {int(cpu)})
            granted += f", on CPU {int(cpu)}"
        except (OSError, ValueError) as err:
            granted += f" (CPU {cpu!r} refused: {err})"
    return granted


# How many recent ticks the loop statistics of /v1/health cover.
LOOP_STATS_TICKS = 1000
# A joint counts as moving above this speed (rad/s), for ``JointState.moving``.
MOVING_SPEED_RAD_S = 1e-3


@dataclass(frozen=True)
class Snapshot:
    """The state read at the end of one tick (never changed once made)."""

    step: int
    t_s: float
    wall_time_s: float
    readings: dict[str, JointReading]
    goals: FloatArray
    links: LinkPoints
    scene_t_s: float | None = None
    base_x_m: float = 0.0


class ControlLoop:
    """See the module docstring."""

    def __init__(self, settings: Settings, backend_factory: Callable[[Settings], Backend],
                 events: EventLog) -> None:
        self.settings = settings
        self.dt_s = 1.0 / settings.avatar.control_rate_hz
        self.realtime = settings.avatar.realtime
        self.step = 0
        self.t_s = 0.0
        self.motion = MotionSupervisor(settings, self.dt_s, lambda: self.t_s)
        self.streams = StreamSessions(self.motion, settings.avatar.watchdog_timeout_s,
                                      lambda: self.t_s)
        self.events = events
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
        self.snapshot: Snapshot | None = None
        # wall-clock periods of the last ticks, s (the loop's jitter in real time)
        self.tick_periods: deque[float] = deque(maxlen=LOOP_STATS_TICKS)
        # the scene clock and contacts (virtual mode), set once the backend exists
        self.scene: SceneRunner | None = None
        # the wheeled base (settings [base]), set once the backend exists
        self.base: BaseControl | None = None
        # called on the loop thread after each tick with its wall-clock period (s), outside
        # the lock: the control process publishes its state with it (server/control/process)
        self.on_tick: Callable[[float], None] | None = None

    # -- lifecycle -------------------------------------------------------------------------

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
    def api(self, wake: bool = False) -> Iterator[None]:
        """The lock, for callers outside the loop. When the loop runs flat out (``realtime =
        false``) it would win the lock again and again; it steps aside while someone waits.
        ``wake``: a command that gives the loop something to do wakes it from an idle sleep."""
        with self._wanting_lock:
            self._wanting += 1
        try:
            with self._wake:
                yield
                if wake:
                    self._wake.notify_all()
        finally:
            with self._wanting_lock:
                self._wanting -= 1

    def call(self, fn: Callable[[Backend], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(backend)`` on the loop thread at the start of the next tick."""
        future: concurrent.futures.Future[T] = concurrent.futures.Future()
        with self._wake:
            if self._stop.is_set():
                future.set_exception(LoopStopped("the control loop has stopped"))
                return future
            self._calls.append((fn, future))
            self._wake.notify_all()
        return future

    def loop_stats(self, ticks: int = LOOP_STATS_TICKS) -> tuple[int, float, float, float]:
        """``(ticks, p50, p99, max)`` of the wall-clock tick periods (s) over the last
        ``ticks`` ticks (at most :data:`LOOP_STATS_TICKS`)."""
        with self.api():
            periods = np.array(self.tick_periods)[-ticks:]
        if not len(periods):
            return 0, 0.0, 0.0, 0.0
        p50, p99 = np.percentile(periods, [50, 99])
        return len(periods), float(p50), float(p99), float(periods.max())

    # -- the thread ------------------------------------------------------------------------

    def _open(self) -> Backend:
        backend = self._backend = self._factory(self.settings)
        self.motion.fault_halts_arm = backend.fault_halts_arm
        if backend.scene_host() is not None:
            self.scene = SceneRunner()
        drive = create_drive(self.settings, backend)
        if drive is not None and self.settings.base is not None:
            self.base = BaseControl(self.settings.base, drive)
        first = self.read_state(backend)
        with self._lock:
            # start from where the arm is (a real arm is not at home when switched on)
            m = self.motion
            m.goal = np.clip([first.readings[n].position_rad for n in JOINT_NAMES],
                             m.lower, m.upper)
        return backend

    def _run(self) -> None:
        policy = os.environ.get(SCHED_ENV)
        if policy:  # a thread of its own: Linux schedules threads, not processes
            log.warning("control loop thread: scheduling %s", apply_scheduling(policy))
        try:
            backend = self._open()
        except BaseException as err:  # report it to start() and end the thread
            if self._backend is not None:
                self._backend.close()  # the base failed after the backend opened
            self._start_error = err
            self._started.set()
            return
        self._started.set()
        next_tick = time.perf_counter()
        last_tick = next_tick
        m = self.motion
        try:
            while not self._stop.is_set():
                if not self.realtime:
                    self._step_aside()
                self._run_calls(backend)
                self._tick(backend)
                now = time.perf_counter()
                with self._lock:
                    self.tick_periods.append(now - last_tick)
                if self.on_tick is not None:
                    self.on_tick(now - last_tick)
                last_tick = now
                if self.realtime:
                    next_tick += self.dt_s
                    delay = next_tick - time.perf_counter()
                    if delay > 0:
                        self._sleep(delay)
                    else:
                        # late: the next tick comes one period from now. Never catch up with
                        # ticks back to back: the control clock would run faster than the wall
                        # clock, and a real arm or base with it (a trajectory faster than
                        # planned, past the speed limits per second; a 0.5 s base command
                        # stopped after 0.3 s). A late loop lags the wall clock instead.
                        next_tick = time.perf_counter()
                elif self._idle():
                    self._sleep(self.dt_s)
        except Exception as err:
            # a backend that failed (the simulator died, the bus vanished) or a bug: say so,
            # refuse commands from now on, keep answering reads
            log.exception("control loop failed; the arm is no longer controlled")
            with self._lock:
                m.loop_error = f"the control loop stopped: {err!r}"
                if m.active is not None and m.active.running:
                    m.finish(m.active, "failed", m.loop_error)
        finally:
            with self._lock:
                self._stop.set()  # later calls fail at once instead of waiting for a tick
                moving = sorted(m.moves) + ([f"trajectory {m.active.id}"] if m.active else [])
                if m.active is not None:
                    m.finish(m.active, "aborted", "the server stopped")
                m.halt()
            if moving:
                log.warning("stopped while the arm moved (%s): the arm is halted",
                            ", ".join(moving))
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
            if self.motion.busy():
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
                    future.set_exception(LoopStopped("the control loop has stopped"))

    def _tick(self, backend: Backend) -> None:
        dt = self.dt_s
        t_next = self.t_s + dt
        m = self.motion
        with self._lock:
            if self.streams.watchdog() and self.base is not None:
                self.base.halt("watchdog")
            target = m.reference(t_next)
            goal = m.next_goal(target)
            goals = {n: float(goal[i]) for i, n in enumerate(JOINT_NAMES) if m.torque[n]}
            speeds = dict(zip(JOINT_NAMES, m.max_speed.tolist(), strict=True))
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
        snap = self.read_state(backend)
        events: list[ContactEvent] = []
        if scene is not None and host is not None and scene.loaded():
            events = scene.classify(host.contacts(), snap.t_s, snap.links.tip_m,
                                    snap.links.hand_m)
        with self._lock:
            m.track(snap.readings, snap.links.hand_m, target)
            m.end_moves()
            active = m.active.id if m.active is not None else None
        for event in events:
            self.events.add(event, active)

    def read_state(self, backend: Backend) -> Snapshot:
        """Read the backend (loop thread only), publish the snapshot, tell the supervisor."""
        readings = backend.read()
        links = backend.link_points()
        if links is None:
            pose = forward(self.motion.limb, [readings[n].position_rad for n in JOINT_NAMES])
            links = LinkPoints(hand_m=(float(pose.hand[0]), float(pose.hand[1])),
                               tip_m=(float(pose.tip[0]), float(pose.tip[1])),
                               source="forward kinematics of the joint readings")
        base_x = self.base.state().position_m if self.base is not None else 0.0
        with self._lock:
            scene_t = self.scene.clock(self.t_s) if self.scene is not None else None
            snap = Snapshot(step=self.step, t_s=self.t_s, wall_time_s=time.time(),
                            readings=readings, goals=self.motion.goal.copy(), links=links,
                            scene_t_s=scene_t, base_x_m=base_x)
            self.snapshot = snap
            self.motion.observe(readings)
        return snap
