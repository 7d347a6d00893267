"""The control loop in a process of its own (``avatar.control_process = true``, issue 17).

With the loop as a thread of the web server, every request the server parses, validates and
answers holds the GIL that the loop needs at each tick: under load its period slipped from
10 ms to a p99 of 39-91 ms (docs/benchmarks.md). Here the loop, its backend (PyBullet, or the
Dynamixel bus), the motion supervisor, the scene and the base live in a child process (spawned:
no fork of a threaded server) with a GIL of their own, and the web side holds a
:class:`ProcessController`, which has the routes' interface of
:class:`server.controller.Controller`:

* **state out** — after every tick, and after every command before its answer (a goal's
  answer carries the joints moving instead, the one thing a goal changes), the child sends
  a :class:`View` (the tick's snapshot, the supervisor's flags, the tick's period, the base,
  the scene's opponent, the new contact events) down one pipe. The web side keeps the last one:
  reads (joints, telemetry, health) never reach the child, so a flood of them costs the loop
  nothing. One pipe carries views and answers in order, so a read after a command's answer
  sees what the command did;
* **commands in** — a command (goal, trajectory, stream point, stop, torque, scene) is a
  request on the pipe, answered by the child's server thread under the loop's lock, as the
  threaded controller answers it; a refusal comes back as the same domain exception, so the
  same 4xx. A goal awaited by a route crosses as a fixed-size record on a pipe of its own and
  is answered, as another record, down a pipe that the event loop reads itself
  (``loop.add_reader``): no pickling, and no thread to wake between the answer and the route;
  its sequence number among the views keeps a read after it seeing the joint moving;
* **faults** — a child that dies (killed, crashed) closes the pipe: the web side marks the loop
  stopped, every command and stream gets 503 with the reason, health says ``fault``; a web side
  that dies closes it too, and the child halts the arm (the backend's close: goals := present
  positions) and exits. Servos keep the last goal written (one period's step from where they
  were) when the child is killed outright; the PyBullet twin dies with it.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import contextlib
import dataclasses
import fcntl
import functools
import gc
import itertools
import logging
import multiprocessing
import multiprocessing.connection
import os
import pickle
import select
import socket
import struct
import sys
import termios
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.reduction import ForkingPickler
from typing import Any, Literal, TypeVar

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import JOINT_NAMES
from protocol.messages import (
    BaseState,
    BoutAnnotation,
    ContactEvent,
    JointState,
    OpponentObservation,
    PuppetStatus,
    SceneStatus,
    Telemetry,
    TelemetryJoint,
    TrajectoryPoint,
    TrajectoryStatus,
)
from protocol.scenario import Scenario
from protocol.settings import Settings
from server.backends.interface import Backend
from server.control.errors import LoopStopped, NoBase, NoScene
from server.control.events import KEEP_EVENTS
from server.control.loop import LOOP_STATS_TICKS, SCHED_ENV, Snapshot, apply_scheduling
from server.control.motion import JOINT_INDEX, ArrivalProbe, Space
from server.control.render import Renderer
from server.controller import Controller, HealthView, health_of
from server.limits import SocketArrivals
from server.planning import JointMove, joint_index
from server.scene import OpponentFeed

log = logging.getLogger("avatar.control")
T = TypeVar("T")

# How long the web side waits for the child to answer a command, s (a tick is 10 ms; a
# command is answered between ticks).
ANSWER_TIMEOUT_S = 5.0
# How long the web side waits for the child to open its backend, s (PyBullet, a serial bus).
START_TIMEOUT_S = 60.0
# The child sends a view at least this often, s, even with no tick (a loop that stopped).
IDLE_VIEW_S = 0.05
# The child's GIL switch interval, s: its server thread (answering commands) gives the GIL
# back to the loop this soon, instead of Python's default 5 ms.
CHILD_SWITCH_INTERVAL_S = 0.0005


# ------------------------------------------------------------------ what crosses the pipe


@dataclass(frozen=True)
class View:
    """The child's state as the web side reads it, made under the loop's lock."""

    snapshot: Snapshot
    moving: frozenset[str]
    active_id: str | None
    estopped: bool
    faults: dict[str, str]
    loop_error: str | None
    t_s: float
    step: int
    periods_s: tuple[float, ...]  # the wall-clock periods of the ticks since the last view
    base: BaseState | None
    has_scene: bool
    scene_loaded: bool
    observation: OpponentObservation | None
    events: tuple[ContactEvent, ...]  # the events since the last view
    seq: int = 0  # the child's count of what it sent (views and goals' answers), in order


@dataclass(frozen=True)
class _Refusal:
    """An exception, sent as its class and its attributes (the domain exceptions' ``__init__``
    takes other arguments than their ``args``, so they do not unpickle as themselves)."""

    cls: type[BaseException]
    message: str
    attrs: dict[str, Any]

    @staticmethod
    def of(err: BaseException) -> _Refusal:
        attrs = {k: v for k, v in vars(err).items() if _picklable(v)}
        refusal = _Refusal(type(err), str(err), attrs)
        if not _picklable(refusal):
            return _Refusal(RuntimeError, f"{type(err).__name__}: {err}", {})
        return refusal

    def exception(self) -> BaseException:
        err = self.cls.__new__(self.cls)
        BaseException.__init__(err, self.message)
        vars(err).update(self.attrs)
        return err


def _picklable(value: object) -> bool:
    try:
        pickle.dumps(value)
    except Exception:  # noqa: BLE001 - any failure means "no"
        return False
    return True


# A goal awaited by the web side's event loop, and its answer, cross in fixed-size records on
# two pipes of their own, not as pickled ``Connection`` messages: a Connection's ``poll`` builds
# a selector each call, its ``recv`` reads twice, and pickling a ``JointMove`` and a frozenset
# costs more than the goal itself. Measured on the 2-core bench machine, both ends in one
# process: a request sent, polled, received and unpickled 38.9 us, as a record 4.3 us; an
# answer 73.9 against 10.3 us. Each record is far under PIPE_BUF (4096 bytes), so each write is
# atomic and a pipe holds whole records only. A refusal still comes back as any command's (a
# pickled ``_Refusal`` on the main pipe): the same exception, so the same 4xx.
#   a goal: request id, joint index, which of duration and speed are given, position,
#           duration, speed;
#   its answer: request id, sequence number among the views, the move's joint index, the
#           joints moving (a bit per joint), the move's start, target, duration and t0.
GOAL_RECORD = struct.Struct("<QBBddd")
MOVED_RECORD = struct.Struct("<QQBBdddd")
_HAS_DURATION, _HAS_SPEED = 1, 2
_RECORDS_PER_READ = 256


def pack_goal(req_id: int, index: int, position: float, duration: float | None,
              speed: float | None) -> bytes:
    flags = (_HAS_DURATION if duration is not None else 0) | (_HAS_SPEED if speed is not None
                                                               else 0)
    return GOAL_RECORD.pack(req_id, index, flags, position,
                            duration if duration is not None else 0.0,
                            speed if speed is not None else 0.0)


def unpack_goal(record: tuple[Any, ...]) -> tuple[int, int, float, float | None, float | None]:
    """``(req_id, joint index, position, duration, speed)`` of an unpacked goal record."""
    req_id, index, flags, position, duration, speed = record
    return (req_id, index, position, duration if flags & _HAS_DURATION else None,
            speed if flags & _HAS_SPEED else None)


def pack_moved(req_id: int, seq: int, move: JointMove, moving: frozenset[str]) -> bytes:
    mask = sum(1 << JOINT_INDEX[name] for name in moving)
    return MOVED_RECORD.pack(req_id, seq, move.index, mask, move.start_rad, move.target_rad,
                             move.duration_s, move.t0_s)


def unpack_moved(record: tuple[Any, ...]) -> tuple[Any, ...]:
    """The ``("moved", req_id, move, moving, seq)`` message of an unpacked answer record."""
    req_id, seq, index, mask, start, target, duration, t0 = record
    moving = frozenset(name for i, name in enumerate(JOINT_NAMES) if mask >> i & 1)
    return ("moved", req_id, JointMove(index, start, target, duration, t0), moving, seq)


class RecordReader:
    """Whole records out of the bytes read from a pipe (a read may end inside one)."""

    def __init__(self, record: struct.Struct) -> None:
        self.record = record
        self.chunk = record.size * _RECORDS_PER_READ
        self._rest = b""

    def feed(self, data: bytes) -> list[tuple[Any, ...]]:
        data = self._rest + data if self._rest else data
        whole = len(data) - len(data) % self.record.size
        self._rest = data[whole:]
        return list(self.record.iter_unpack(data[:whole])) if whole else []


# ------------------------------------------------------------------ the child

# The control process's scheduling, where the system allows it (root, CAP_SYS_NICE): with a
# few processes per core (a 2-core machine under load) the OS scheduler, not the GIL, decides
# when a tick runs; a real-time policy runs the loop's thread as soon as its sleep ends. The
# loop sleeps ~90 % of each period in real time; Linux's RT throttling (95 % of each second by
# default) bounds what a runaway could take. Not with ``realtime = false`` (a flat-out loop).
# The environment variable AVATAR_CONTROL_SCHED (fifo, nice, default) overrides it, for the
# bench's comparisons (bench/bench_loop.py --designs).
DEFAULT_CHILD_POLICY = "fifo"


class _RemoteArrivals:
    """The stream watchdog's probe in the control process (see
    :class:`server.limits.SocketArrivals`): the bytes the web side has read (it sends its count
    each tick) plus those still in the kernel, asked on a duplicate of the client's socket
    here, so that a web side stalled by the scheduler does not look like a silent client."""

    def __init__(self, sock: socket.socket | None) -> None:
        self._sock = sock
        self._lock = threading.Lock()
        self._read = 0
        self._seen = -1

    def note_total(self, n: int) -> None:
        with self._lock:
            self._read = max(self._read, n)

    def arrived(self) -> bool:
        with self._lock:
            waiting = 0
            if self._sock is not None:
                try:
                    buf = fcntl.ioctl(self._sock.fileno(), termios.FIONREAD, b"\0\0\0\0")
                    waiting = struct.unpack("i", buf)[0]
                except (OSError, ValueError):
                    waiting = 0
            total = self._read + waiting
            new = total > self._seen
            self._seen = max(self._seen, total)
            return new

    def close(self) -> None:
        with self._lock:
            if self._sock is not None:
                self._sock.close()  # the connection closes once the web side's copy does
                self._sock = None


class _ChildServer:
    """The child's side of the pipe: answers commands on its own thread, sends views from the
    loop thread (``on_tick``) and from its own; one lock orders what goes down the pipe."""

    def __init__(self, conn: multiprocessing.connection.Connection,
                 controller: Controller,
                 fast: multiprocessing.connection.Connection | None = None,
                 goals: multiprocessing.connection.Connection | None = None) -> None:
        self.conn = conn
        self.fast = fast  # the goals' answers awaited by the web side's event loop (records)
        self.goals = goals  # those goals (records)
        self._goal_records = RecordReader(GOAL_RECORD)
        self.seq = 0  # under the send lock: the order of views and goals' answers
        self.c = controller
        self.send_lock = threading.Lock()
        self.periods: list[float] = []
        self.event_seq = 0
        self.streams: dict[str, Any] = {}  # id -> Trajectory, the streams the web side holds
        self.arrivals: dict[str, _RemoteArrivals] = {}
        self.finished: deque[tuple[str, TrajectoryStatus]] = deque()
        self.last_view = time.monotonic()

    # -- out

    def _send(self, message: tuple[Any, ...]) -> None:
        """Send with the send lock held: first the ends of streams, then the message."""
        try:
            while self.finished:
                traj_id, status = self.finished.popleft()
                self.conn.send(("finished", traj_id, status))
            self.conn.send(message)
        except (OSError, EOFError, ValueError):
            pass  # the web side is gone: serve() sees it and stops

    def _view(self) -> View:
        """The state now (send lock held)."""
        c = self.c
        loop, m = c.loop, c.motion
        base = c.base.state() if c.base is not None else None
        with loop.api():
            snap = loop.snapshot
            assert snap is not None
            moving = frozenset(m.moving_joints())
            active = m.active.id if m.active is not None else None
            estopped, faults, error = m.estopped, dict(m.faults), m.loop_error
            t_s, step = loop.t_s, loop.step
            periods, self.periods = tuple(self.periods), []
        scene = c.scene
        events = tuple(c.events.after(self.event_seq))
        if events:
            self.event_seq = events[-1].seq
        self.last_view = time.monotonic()
        self.seq += 1
        return View(snapshot=snap, moving=moving, active_id=active, estopped=estopped,
                    faults=faults, loop_error=error, t_s=t_s, step=step, periods_s=periods,
                    base=base, has_scene=scene is not None,
                    scene_loaded=scene is not None and scene.loaded(),
                    observation=scene.observation() if scene is not None else None,
                    events=events, seq=self.seq)

    def publish(self) -> None:
        with self.send_lock:
            self._send(("view", self._view()))

    def on_tick(self, period_s: float) -> None:
        """The loop thread, after each tick."""
        with self.send_lock:
            self.periods.append(period_s)
            self._send(("view", self._view()))

    def answer(self, req_id: int, ok: bool, value: Any) -> None:
        """A view, then the answer: a read after the answer sees what the command did."""
        with self.send_lock:
            view = self._view()
            if ok and not _picklable(value):
                ok, value = False, RuntimeError(f"an unpicklable answer: {type(value).__name__}")
            self._send(("view", view))
            self._send(("answer", req_id, ok, value if ok else _Refusal.of(value)))

    def answer_move(self, req_id: int, move: JointMove, fast: bool = False) -> None:
        """A goal's answer, with the one thing a goal changes of the view: the joints moving
        (the web side patches its last view with it, so a read after the answer sees the
        joint moving). No whole view: its build, pickling and unpickling were about a third of
        a goal's round trip (0.15 of 0.43 ms measured), and the next tick's view follows
        within 10 ms. ``fast``: a record on the pipe the web side's event loop reads (a goal
        it awaits); its place among the views is its sequence number."""
        with self.send_lock:
            with self.c.loop.api():
                moving = frozenset(self.c.motion.moving_joints())
            self.seq += 1
            if fast and self.fast is not None:
                # the ends of streams stay on the other pipe, ahead of the next message there
                with contextlib.suppress(OSError, ValueError):
                    os.write(self.fast.fileno(), pack_moved(req_id, self.seq, move, moving))
            else:
                self._send(("moved", req_id, move, moving, self.seq))

    # -- in

    def _stream_listener(self, traj: Any) -> None:
        """A stream ended (called with the loop's lock held, on any thread of the child): its
        end goes out before the next message."""
        self.finished.append((traj.id, traj.status()))

    def _dispatch(self, method: str, args: tuple[Any, ...]) -> Any:
        c = self.c
        if method == "open_stream":
            space, start_with_scene, sock = args
            probe = _RemoteArrivals(sock) if sock is not None else None
            try:
                traj = c.open_stream(space, start_with_scene, self._stream_listener, probe)
            except BaseException:
                if probe is not None:
                    probe.close()
                raise
            self.streams[traj.id] = traj
            if probe is not None:
                self.arrivals[traj.id] = probe
            return traj.id, traj.status()
        if method == "stream_read":
            found = self.arrivals.get(args[0])
            if found is not None:
                found.note_total(args[1])
            return None
        if method == "drop_stream":
            gone = self.arrivals.pop(args[0], None)
            if gone is not None:
                gone.close()
        if method in ("stream_point", "end_stream", "drop_stream", "stream_frame"):
            # kept until the web side drops it: a point after its end is refused as the
            # threaded controller refuses it
            held = self.streams.pop(args[0], None) if method == "drop_stream" else (
                self.streams.get(args[0]))
            if held is None:
                return None
            return getattr(c, method)(held, *args[1:])
        if method == "call":
            return c.call(args[0])
        if method not in _COMMANDS:
            raise RuntimeError(f"no such command: {method}")
        return getattr(c, method)(*args)

    def serve(self) -> None:
        """Answer until the web side says stop or goes away."""
        waited = [self.conn] if self.goals is None else [self.conn, self.goals]
        while True:
            try:
                ready = select.select(waited, [], [], IDLE_VIEW_S)[0]
            except (OSError, ValueError):
                return
            if not ready:
                if time.monotonic() - self.last_view >= IDLE_VIEW_S:
                    self.publish()  # the loop has stopped (a fault): still say so
                continue
            if self.goals in ready and not self._take_goals():
                return
            if self.conn in ready and not self._take_message():
                return

    def _take_message(self) -> bool:
        """Answer one message of the main pipe; False: stop serving."""
        try:
            data = self.conn.recv_bytes()
        except (EOFError, OSError):
            return False
        try:
            # a socket in the message is fetched from the web side as it unpickles
            message = ForkingPickler.loads(data)
        except Exception:  # noqa: BLE001 - one bad message is no reason to stop the arm
            log.exception("a message from the web side could not be read: dropped")
            return True
        kind = message[0]
        if kind == "stop":
            return False
        _, req_id, method, args = message
        try:
            result = self._dispatch(method, args)
        except Exception as err:  # noqa: BLE001 - every refusal goes back as itself
            if req_id is not None:
                self.answer(req_id, False, err)
            return True
        if req_id is None:
            return True
        if isinstance(result, concurrent.futures.Future):
            result.add_done_callback(functools.partial(self._answer_future, req_id))
        elif method == "move_joint":
            self.answer_move(req_id, result)
        else:
            self.answer(req_id, True, result)
        return True

    def _take_goals(self) -> bool:
        """Answer the goal records waiting (every one a single read brings); False: the web
        side has gone."""
        assert self.goals is not None
        try:
            data = os.read(self.goals.fileno(), self._goal_records.chunk)
        except OSError:
            return False
        if not data:
            return False
        for record in self._goal_records.feed(data):
            req_id, index, position, duration, speed = unpack_goal(record)
            try:
                if not 0 <= index < len(JOINT_NAMES):
                    raise RuntimeError(f"a goal for joint index {index}: there is none")
                move = self.c.move_joint(JOINT_NAMES[index], position, duration, speed)
            except Exception as err:  # noqa: BLE001 - every refusal goes back as itself
                self.answer(req_id, False, err)
                continue
            self.answer_move(req_id, move, fast=True)
        return True

    def _answer_future(self, req_id: int, future: concurrent.futures.Future[Any]) -> None:
        err = future.exception()
        if err is not None:
            self.answer(req_id, False, err)
        else:
            self.answer(req_id, True, future.result())


# The controller's methods the web side may call (and stream_*, open_stream, call).
_COMMANDS = frozenset({
    "move_joint", "set_torque", "start_trajectory", "start_pose", "abort", "emergency_stop",
    "release_stop", "trajectory_status", "trajectory_list", "load_scene", "start_scene",
    "scene_status", "render_request", "base_velocity", "base_move", "base_stop", "pose_puppet",
})


def _child(conn: multiprocessing.connection.Connection, settings: Settings,
           backend_factory: Callable[[Settings], Backend],
           fast: multiprocessing.connection.Connection | None = None,
           goals: multiprocessing.connection.Connection | None = None) -> None:
    """The control process: the loop (a thread), and this thread answering the web side."""
    sys.setswitchinterval(CHILD_SWITCH_INTERVAL_S)
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    policy = os.environ.get(SCHED_ENV, DEFAULT_CHILD_POLICY)
    granted = (apply_scheduling(policy) if settings.avatar.realtime
               else "the default (realtime = false)")
    log.info("control process %d: scheduling %s", os.getpid(), granted)
    try:
        controller = Controller(settings, backend_factory)
        controller.start()
    except BaseException as err:  # noqa: BLE001 - the web side raises it
        with contextlib.suppress(OSError):
            conn.send(("start_error", _Refusal.of(err)))
        return
    # what start-up made (modules, PyBullet's world, the settings) is never garbage: out of the
    # collector's sight, a full collection scans only what came since, not the whole heap
    gc.freeze()
    server = _ChildServer(conn, controller, fast, goals)
    controller.loop.on_tick = server.on_tick
    try:
        server.publish()  # the first view before "ready": reads work from the start
        with server.send_lock:
            server._send(("ready",))
        server.serve()
    finally:
        controller.loop.on_tick = None
        controller.stop()  # the arm halted, the bus released
        for probe in server.arrivals.values():
            probe.close()
        conn.close()
        for end in (fast, goals):
            if end is not None:
                end.close()


# ------------------------------------------------------------------ the web side


def _settle(future: asyncio.Future[Any], value: Any, error: BaseException | None) -> None:
    """Answer an awaited goal (on its loop's thread), unless it was given up (a timeout)."""
    if future.done():
        return
    if error is None:
        future.set_result(value)
    else:
        future.set_exception(error)


def _expire(future: asyncio.Future[Any]) -> None:
    """An awaited goal the child did not answer in time."""
    _settle(future, None, LoopStopped(f"the control process did not answer within "
                                      f"{ANSWER_TIMEOUT_S:g} s"))


class _SceneView:
    """What :class:`server.scene.OpponentFeed` asks of the scene, from the last view."""

    def __init__(self, owner: ProcessController) -> None:
        self._owner = owner

    def loaded(self) -> bool:
        return self._owner._view_now().scene_loaded

    def observation(self) -> OpponentObservation | None:
        return self._owner._view_now().observation


@dataclass
class StreamHandle:
    """A streamed trajectory as the web side holds it (the child holds the trajectory)."""

    id: str
    n_points: int
    last: TrajectoryStatus
    listener: Callable[[StreamHandle], None] | None
    arrivals: SocketArrivals | None
    ended: bool = field(default=False)
    read_sent: int = field(default=-1)

    def status(self) -> TrajectoryStatus:
        return self.last


class ProcessController:
    """The routes' controller over a control process; see the module docstring.

    Its public methods are those of :class:`server.controller.Controller` that the routes
    use, with the same answers and the same refusals."""

    def __init__(self, settings: Settings, backend_factory: Callable[[Settings], Backend]) -> None:
        self.settings = settings
        self.limb = settings.limb_model()
        self.dt_s = 1.0 / settings.avatar.control_rate_hz
        self.realtime = settings.avatar.realtime
        self.start_wall_s = time.time()
        self.renderer = Renderer(settings)
        self.opponent = OpponentFeed()
        self.bout: BoutAnnotation | None = None  # the brain's account of its bout (/v1/bout)
        self._factory = backend_factory
        self._proc: multiprocessing.process.BaseProcess | None = None
        self._conn: multiprocessing.connection.Connection | None = None
        self._send_lock = threading.Lock()
        self._lock = threading.Lock()  # the view, the answers waited for, the streams
        self._view: View | None = None
        self._periods: deque[float] = deque(maxlen=LOOP_STATS_TICKS)
        self._events: deque[ContactEvent] = deque(maxlen=KEEP_EVENTS)
        self._waiting: dict[int, concurrent.futures.Future[Any]] = {}
        # goals awaited on the event loop, answered down the fast pipe that it reads itself
        self._awaiting: dict[int, asyncio.Future[Any]] = {}
        self._fast: multiprocessing.connection.Connection | None = None  # their answers
        self._fast_loop: asyncio.AbstractEventLoop | None = None
        self._moved_records = RecordReader(MOVED_RECORD)
        self._goals: multiprocessing.connection.Connection | None = None  # those goals
        self._patch: tuple[int, frozenset[str]] | None = None  # (seq, moving) of a goal
        self._ids = itertools.count(1)
        self._streams: dict[str, StreamHandle] = {}
        self._ready = threading.Event()
        self._start_error: BaseException | None = None
        self._dead: str | None = None
        self._stopping = False
        self._reader: threading.Thread | None = None
        self._watcher: threading.Thread | None = None
        self._scene_view = _SceneView(self)

    # -- lifecycle

    def start(self) -> None:
        """Spawn the control process and wait for its first view; raise what opening the
        backend raised there."""
        if not _picklable(self._factory):
            raise RuntimeError("avatar.control_process: the backend factory must be picklable "
                               "(a module-level function) to reach the control process; "
                               f"{self._factory!r} is not")
        ctx = multiprocessing.get_context("spawn")  # no fork of a threaded server
        parent, child = ctx.Pipe()
        fast_in, fast_out = ctx.Pipe(duplex=False)
        goals_in, goals_out = ctx.Pipe(duplex=False)
        self._proc = ctx.Process(target=_child,
                                 args=(child, self.settings, self._factory, fast_out, goals_in),
                                 name="avatar-control", daemon=True)
        self._proc.start()
        for end in (child, fast_out, goals_in):
            end.close()
        os.set_blocking(fast_in.fileno(), False)  # read by an event loop (_read_fast)
        self._conn, self._fast, self._goals = parent, fast_in, goals_out
        self._reader = threading.Thread(target=self._read, name="avatar-control-pipe",
                                        daemon=True)
        self._reader.start()
        if not self._ready.wait(START_TIMEOUT_S):
            self.stop()
            raise RuntimeError(f"the control process did not start within {START_TIMEOUT_S} s")
        if self._start_error is not None:
            self.stop()
            raise self._start_error
        if self._dead is not None:
            self.stop()
            raise RuntimeError(self._dead)
        self._watcher = threading.Thread(target=self._watch_arrivals,
                                         name="avatar-stream-arrivals", daemon=True)
        self._watcher.start()

    def stop(self) -> None:
        """Ask the child to halt and leave; kill it if it does not. Idempotent."""
        self._stopping = True
        proc = self._proc
        if proc is not None:
            with contextlib.suppress(OSError, ValueError):
                self._post(("stop",))
            proc.join(timeout=10)
            if proc.is_alive():
                log.error("the control process did not stop within 10 s: killed")
                proc.kill()
                proc.join(timeout=5)
        if self._conn is not None:
            self._conn.close()
        if self._goals is not None:
            self._goals.close()
        self._unlisten_fast()
        if self._reader is not None:
            self._reader.join(timeout=5)
        if self._watcher is not None:
            self._watcher.join(timeout=5)
        self.renderer.close()

    @property
    def pid(self) -> int | None:
        """The control process's id (tests, the bench)."""
        return self._proc.pid if self._proc is not None else None

    # -- the pipe

    def _post(self, message: tuple[Any, ...]) -> None:
        conn = self._conn
        if conn is None:
            raise LoopStopped("the control process has not started")
        with self._send_lock:
            conn.send(message)

    def _read(self) -> None:
        """The reader thread: views, answers, the ends of streams; the child's death."""
        conn = self._conn
        assert conn is not None
        while True:
            try:
                message = conn.recv()
            except (EOFError, OSError):
                break
            kind = message[0]
            if kind == "view":
                self._take(message[1])
            elif kind == "answer":
                _, req_id, ok, value = message
                if ok:
                    self._resolve(req_id, value)
                else:
                    self._resolve(req_id, None, value.exception())
            elif kind == "moved":  # a goal's answer (_ChildServer.answer_move)
                self._moved(message, on_loop=False)
            elif kind == "finished":
                self._finished(message[1], message[2])
            elif kind == "ready":
                self._ready.set()
            elif kind == "start_error":
                self._start_error = message[1].exception()
                self._ready.set()
        self._died()

    def _take(self, view: View) -> None:
        with self._lock:
            patch = self._patch
            if patch is not None:
                if patch[0] > view.seq:  # a goal answered after this view was made
                    view = dataclasses.replace(view, moving=patch[1])
                else:
                    self._patch = None
            self._view = view
            self._periods.extend(view.periods_s)
            self._events.extend(view.events)

    def _moved(self, message: tuple[Any, ...], on_loop: bool) -> None:
        """A goal's answer (:meth:`_ChildServer.answer_move`): the view patched with the
        joints moving, then the goal answered. From either pipe: the sequence number puts it
        among the views (a view made before it, read after it, keeps its ``moving``)."""
        _, req_id, move, moving, seq = message
        with self._lock:
            view = self._view
            if view is not None and view.seq < seq and view.moving != moving:
                self._view = dataclasses.replace(view, moving=moving)
            if self._patch is None or self._patch[0] < seq:
                self._patch = (seq, moving)
        self._resolve(req_id, move, on_loop=on_loop)

    def _resolve(self, req_id: int, value: Any, error: BaseException | None = None,
                 on_loop: bool = False) -> None:
        """Answer request ``req_id``, waited for on a thread or awaited on the event loop
        (``on_loop``: this runs on that loop's thread)."""
        with self._lock:
            future = self._waiting.pop(req_id, None)
            awaited = self._awaiting.pop(req_id, None) if future is None else None
        if future is not None:
            if error is None:
                future.set_result(value)
            else:
                future.set_exception(error)
        elif awaited is not None:
            if on_loop:
                _settle(awaited, value, error)
            else:
                with contextlib.suppress(RuntimeError):  # the loop has closed
                    awaited.get_loop().call_soon_threadsafe(_settle, awaited, value, error)

    def _listen_fast(self, loop: asyncio.AbstractEventLoop) -> bool:
        """Read the fast pipe on ``loop`` (from its first awaited goal on); whether it is
        (another loop than the first: no, its goals take the other pipe)."""
        if self._fast_loop is loop:
            return True
        if self._fast_loop is not None or self._fast is None or self._dead is not None:
            return False
        loop.add_reader(self._fast.fileno(), self._read_fast)
        self._fast_loop = loop
        return True

    def _read_fast(self) -> None:
        """The event loop's reader of the fast pipe: every goal's answer waiting in it."""
        conn, reader = self._fast, self._moved_records
        if conn is None:
            return
        while True:
            try:
                data = os.read(conn.fileno(), reader.chunk)
            except BlockingIOError:
                return
            except OSError:  # the child has gone: the reader thread says why
                data = b""
            if not data:
                self._unlisten_fast()
                return
            for record in reader.feed(data):
                self._moved(unpack_moved(record), on_loop=True)
            if len(data) < reader.chunk:
                return  # all there was (no second read only to hear EAGAIN)

    def _unlisten_fast(self) -> None:
        """Stop reading the fast pipe and close it, on its loop's thread."""
        loop, conn = self._fast_loop, self._fast
        self._fast_loop, self._fast = None, None  # later goals take the other pipe
        if conn is None:
            return

        def close() -> None:
            if loop is not None and not loop.is_closed():
                with contextlib.suppress(ValueError, OSError):
                    loop.remove_reader(conn.fileno())
            conn.close()

        try:
            here = asyncio.get_running_loop()
        except RuntimeError:
            here = None
        if loop is None or here is loop or loop.is_closed():
            close()
        else:
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(close)

    def _finished(self, traj_id: str, status: TrajectoryStatus) -> None:
        with self._lock:
            handle = self._streams.pop(traj_id, None)
        if handle is not None:
            handle.last = status
            handle.ended = True
            if handle.listener is not None:
                handle.listener(handle)

    def _died(self) -> None:
        """The pipe closed: the child has gone (asked to, or not)."""
        proc = self._proc
        code = None
        if proc is not None:
            proc.join(timeout=1)
            code = proc.exitcode
        reason = ("the control loop stopped: the server is shutting down" if self._stopping
                  else f"the control loop stopped: the control process died (exit code {code})")
        if not self._stopping:
            log.error("%s; the arm is no longer controlled", reason)
        with self._lock:
            self._dead = reason
            waiting, self._waiting = self._waiting, {}
            awaiting, self._awaiting = self._awaiting, {}
            streams, self._streams = self._streams, {}
        self._ready.set()
        for future in waiting.values():
            future.set_exception(LoopStopped(reason))
        for awaited in awaiting.values():
            with contextlib.suppress(RuntimeError):
                awaited.get_loop().call_soon_threadsafe(_settle, awaited, None,
                                                        LoopStopped(reason))
        for handle in streams.values():
            handle.last = handle.last.model_copy(update={"state": "failed", "reason": reason})
            handle.ended = True
            if handle.listener is not None:
                handle.listener(handle)

    def _request(self, method: str, *args: Any) -> concurrent.futures.Future[Any]:
        future: concurrent.futures.Future[Any] = concurrent.futures.Future()
        req_id = next(self._ids)
        with self._lock:
            if self._dead is not None:
                future.set_exception(LoopStopped(self._dead))
                return future
            self._waiting[req_id] = future
        try:
            self._post(("call", req_id, method, args))
        except (OSError, ValueError) as err:
            with self._lock:
                self._waiting.pop(req_id, None)
            future.set_exception(LoopStopped(f"the control process cannot be reached: {err}"))
        return future

    def _ask(self, method: str, *args: Any) -> Any:
        """A command, answered (or refused) by the child."""
        try:
            return self._request(method, *args).result(ANSWER_TIMEOUT_S)
        except concurrent.futures.TimeoutError:
            raise LoopStopped(f"the control process did not answer within "
                              f"{ANSWER_TIMEOUT_S:g} s") from None

    def _notify(self, method: str, *args: Any) -> None:
        """A message with no answer (a stream's frames)."""
        if self._dead is None:
            with contextlib.suppress(OSError, ValueError):
                self._post(("call", None, method, args))

    def _watch_arrivals(self) -> None:
        """The stream watchdog's evidence (server/control/streams.py): each tick, the bytes the
        event loop has read from each streaming client go to the control process, which adds
        those still in the kernel (its copy of the socket)."""
        while not self._stopping and self._dead is None:
            with self._lock:
                handles = list(self._streams.values())
            for h in handles:
                if h.arrivals is not None and not h.ended:
                    total = h.arrivals.read_total()
                    if total != h.read_sent:
                        h.read_sent = total
                        self._notify("stream_read", h.id, total)
            time.sleep(self.dt_s)

    # -- reads (from the last view: they never reach the child)

    def _view_now(self) -> View:
        with self._lock:
            view = self._view
        if view is None:  # pragma: no cover - start() waits for the first view
            raise LoopStopped("no reading yet")
        return view

    def _loop_error(self, view: View) -> str | None:
        return self._dead or view.loop_error

    def wait_snapshot(self) -> Snapshot:
        return self._view_now().snapshot

    @property
    def scene(self) -> _SceneView | None:
        return self._scene_view if self._view_now().has_scene else None

    def joint_states(self) -> list[JointState]:
        view = self._view_now()
        return [Controller._joint_state(n, view.snapshot, set(view.moving)) for n in JOINT_NAMES]

    def joint_state(self, name: str) -> JointState:
        joint_index(name)
        view = self._view_now()
        return Controller._joint_state(name, view.snapshot, set(view.moving))

    def telemetry(self, since_seq: int) -> tuple[Telemetry, int]:
        view = self._view_now()
        snap = view.snapshot
        events = self.event_list(since_seq)
        cursor = events[-1].seq if events else since_seq
        joints = [TelemetryJoint(name=n, position_rad=r.position_rad,
                                 velocity_rad_s=r.velocity_rad_s, load=r.load,
                                 voltage_v=r.voltage_v, temperature_c=r.temperature_c,
                                 error=r.error, fault=r.fault)
                  for n, r in snap.readings.items()]
        return (Telemetry(t_s=snap.t_s, wall_time_s=snap.wall_time_s, step=snap.step,
                         joints=joints, hand_m=snap.links.hand_m, tip_m=snap.links.tip_m,
                         scene_t_s=snap.scene_t_s, trajectory_id=view.active_id,
                         estopped=view.estopped, base=view.base, events=events,
                         opponent=self.opponent.current(self.scene)),  # type: ignore[arg-type]
                cursor)

    def loop_stats(self, ticks: int = LOOP_STATS_TICKS) -> tuple[int, float, float, float]:
        with self._lock:
            periods = np.array(self._periods)[-ticks:]
        if not len(periods):
            return 0, 0.0, 0.0, 0.0
        p50, p99 = np.percentile(periods, [50, 99])
        return len(periods), float(p50), float(p99), float(periods.max())

    def health(self) -> HealthView:
        view = self._view_now()
        ticks, _, p99, _ = self.loop_stats()
        base_fault = view.base.fault if view.base is not None else None
        return health_of(dict(view.faults), base_fault, self._loop_error(view), view.estopped,
                         self.realtime, ticks, p99, self.dt_s, view.t_s, view.step)

    def event_list(self, since_seq: int = 0, kind: str | None = None) -> list[ContactEvent]:
        with self._lock:
            out = []
            for event in reversed(self._events):
                if event.seq <= since_seq:
                    break
                out.append(event)
        out.reverse()
        return [e for e in out if kind is None or e.kind == kind]

    def base_state(self) -> BaseState:
        base = self._view_now().base
        if base is None:
            return BaseState(mode="none", position_m=0.0, heading_rad=0.0, velocity_m_s=0.0)
        return base

    # -- commands (answered by the child)

    def call(self, fn: Callable[[Backend], T]) -> concurrent.futures.Future[T]:
        """Run ``fn(backend)`` in the control process at its next tick (``fn`` must be
        picklable: a module-level function)."""
        return self._request("call", fn)

    def move_joint(self, name: str, position: float, duration: float | None,
                   speed: float | None) -> JointMove:
        joint_index(name)
        move: JointMove = self._ask("move_joint", name, position, duration, speed)
        return move

    async def move_joint_async(self, name: str, position: float, duration: float | None,
                               speed: float | None) -> JointMove:
        """:meth:`move_joint` awaited, not waited for: the event loop answers other requests
        during the round trip to the child (~2 ms on the bench machine, more under load),
        instead of every request and telemetry frame queueing behind each goal (saturated
        goals: 220-820 /s with the loop blocked, docs/benchmarks.md). The same answer, the
        same refusals, the same timeout as :meth:`move_joint`."""
        index = joint_index(name)
        loop = asyncio.get_running_loop()
        if not self._listen_fast(loop) or self._goals is None:
            future = self._request("move_joint", name, position, duration, speed)
            try:
                move: JointMove = await asyncio.wait_for(asyncio.wrap_future(future),
                                                         ANSWER_TIMEOUT_S)
            except TimeoutError:
                raise LoopStopped(f"the control process did not answer within "
                                  f"{ANSWER_TIMEOUT_S:g} s") from None
            return move
        # a record down the goals' pipe; the answer comes down the fast pipe, read by this
        # loop itself (_read_fast): no thread in between to wake (a refusal comes down the
        # main pipe, as any command's)
        awaited: asyncio.Future[JointMove] = loop.create_future()
        req_id = next(self._ids)
        with self._lock:
            if self._dead is not None:
                raise LoopStopped(self._dead)
            self._awaiting[req_id] = awaited
        # a timer, not asyncio.wait_for: that wraps the future in a task of its own, two more
        # turns of the loop for every goal
        timer = loop.call_later(ANSWER_TIMEOUT_S, _expire, awaited)
        try:
            try:
                os.write(self._goals.fileno(),
                         pack_goal(req_id, index, position, duration, speed))
            except (OSError, ValueError) as err:
                raise LoopStopped(f"the control process cannot be reached: {err}") from None
            # the goal's refusals (a limit, a stop, a fault) come out of here as they are
            return await awaited
        finally:
            timer.cancel()
            with self._lock:
                self._awaiting.pop(req_id, None)

    def set_torque(self, name: str, enabled: bool) -> concurrent.futures.Future[None]:
        joint_index(name)
        return self._request("set_torque", name, enabled)

    def start_trajectory(self, space: Space, points: list[TrajectoryPoint],
                         start_with_scene: bool,
                         kind: Literal["trajectory", "pose"] = "trajectory") -> TrajectoryStatus:
        status: TrajectoryStatus = self._ask("start_trajectory", space, points,
                                             start_with_scene, kind)
        return status

    def start_pose(self, hand: tuple[float, float], alpha: float, duration: float | None,
                   start_with_scene: bool) -> TrajectoryStatus:
        status: TrajectoryStatus = self._ask("start_pose", hand, alpha, duration,
                                             start_with_scene)
        return status

    def abort(self, traj_id: str, reason: str = "aborted by the client") -> TrajectoryStatus:
        status: TrajectoryStatus = self._ask("abort", traj_id, reason)
        return status

    def trajectory_status(self, traj_id: str) -> TrajectoryStatus:
        status: TrajectoryStatus = self._ask("trajectory_status", traj_id)
        return status

    def trajectory_list(self) -> list[TrajectoryStatus]:
        out: list[TrajectoryStatus] = self._ask("trajectory_list")
        return out

    def emergency_stop(self) -> list[str]:
        aborted: list[str] = self._ask("emergency_stop")
        return aborted

    def release_stop(self) -> None:
        self._ask("release_stop")

    # -- the scene

    def load_scene(self, scenario: Scenario | None, observe_only: bool = False,
                   puppet: bool = False) -> concurrent.futures.Future[SceneStatus]:
        return self._request("load_scene", scenario, observe_only, puppet)

    def pose_puppet(self, blade_m: list[tuple[float, float]] | None,
                    stamp_s: float | None = None) -> PuppetStatus:
        status: PuppetStatus = self._ask("pose_puppet", blade_m, stamp_s)
        return status

    def start_scene(self) -> SceneStatus:
        status: SceneStatus = self._ask("start_scene")
        return status

    def scene_status(self) -> SceneStatus:
        status: SceneStatus = self._ask("scene_status")
        return status

    def render(self, width: int, height: int) -> concurrent.futures.Future[NDArray[np.uint8]]:
        if not self._view_now().has_scene:
            raise NoScene(self.settings.avatar.mode)
        self.renderer.admit(width, height)
        try:
            request = self._ask("render_request", width, height)
        except BaseException:
            self.renderer.cancel_admission()
            raise
        return self.renderer.draw(request)

    # -- the base

    def base_velocity(self, velocity_m_s: float, duration_s: float | None) -> BaseState:
        self._check_base()
        state: BaseState = self._ask("base_velocity", velocity_m_s, duration_s)
        return state

    def base_move(self, distance_m: float) -> BaseState:
        self._check_base()
        state: BaseState = self._ask("base_move", distance_m)
        return state

    def base_stop(self) -> BaseState:
        self._check_base()
        state: BaseState = self._ask("base_stop")
        return state

    def _check_base(self) -> None:
        if self._view_now().base is None:
            raise NoBase()

    # -- streams

    def open_stream(self, space: Space, start_with_scene: bool,
                    listener: Callable[[Any], None] | None = None,
                    arrivals: ArrivalProbe | None = None) -> StreamHandle:
        probe = arrivals if isinstance(arrivals, SocketArrivals) else None
        sock = probe.dup_socket() if probe is not None else None
        try:
            # the socket crosses the pipe as a descriptor (multiprocessing's resource sharer)
            traj_id, status = self._ask("open_stream", space, start_with_scene, sock)
        finally:
            if sock is not None:
                sock.close()
        handle = StreamHandle(id=traj_id, n_points=0, last=status, listener=listener,
                              arrivals=probe)
        with self._lock:
            if self._dead is not None:
                raise LoopStopped(self._dead)
            self._streams[traj_id] = handle
        return handle

    def stream_frame(self, traj: StreamHandle) -> None:
        self._notify("stream_frame", traj.id)

    def stream_point(self, traj: StreamHandle, point: TrajectoryPoint) -> int:
        index: int = self._ask("stream_point", traj.id, point)
        traj.n_points = index + 1
        return index

    def end_stream(self, traj: StreamHandle) -> None:
        self._ask("end_stream", traj.id)

    def drop_stream(self, traj: StreamHandle, reason: str) -> None:
        with contextlib.suppress(LoopStopped):
            self._ask("drop_stream", traj.id, reason)


__all__ = ["JOINT_INDEX", "ProcessController", "StreamHandle", "View"]
