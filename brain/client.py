"""A typed client of the Avatar: httpx for REST, websockets for the streams.

The brain talks to the Avatar only through this module and the messages of
``protocol.messages``; it never imports the server. Every call has a timeout; connecting is
retried while the server comes up; an answer other than success raises :class:`AvatarError`
carrying what the server said (its status, its one-line message, and the per-field details).
"""

from __future__ import annotations

import asyncio
import contextlib
import gc
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from types import TracebackType
from typing import Any, Literal

import httpx
import websockets
from websockets.sync.client import connect as ws_connect

from brain.footwork import (  # noqa: F401 - the footwork's names, as the client had them
    FOOTWORK_CORRECTION_M,
    FOOTWORK_SAFETY_S,
    BaseVelocity,
    footwork_commands,
    footwork_deviation_bound,
    footwork_velocities,
)
from protocol.messages import (
    API_PREFIX,
    BaseState,
    BoutAnnotation,
    ContactEvent,
    Health,
    JointState,
    RobotInfo,
    SceneStatus,
    StopStatus,
    StreamAck,
    StreamFrame,
    Telemetry,
    TrajectoryCreate,
    TrajectoryPoint,
    TrajectoryStatus,
)
from protocol.scenario import Footwork


class AvatarError(RuntimeError):
    """The Avatar answered with an error, or could not be reached.

    Attributes:
        status: the HTTP status (None when there was no answer).
        message: the server's one-line message (or why there was no answer).
        detail: the server's per-field items, as sent.
    """

    def __init__(self, status: int | None, message: str,
                 detail: list[dict[str, Any]] | None = None) -> None:
        self.status = status
        self.message = message
        self.detail = detail or []
        prefix = f"Avatar answered {status}" if status is not None else "Avatar unreachable"
        super().__init__(f"{prefix}: {message}")


START_WAIT_S = 0.3
"""How long :meth:`AvatarClient.follow_footwork` waits for its last, short move to start, s."""

class AvatarClient:
    """REST and WebSocket client of one Avatar.

    Args:
        base_url: e.g. ``http://127.0.0.1:8000`` (the ``/v1`` prefix is added here).
        token: bearer token for commands when the server asks for one.
        timeout_s: per-request timeout, s.
        connect_retries: attempts to connect before giving up (the server may be starting).
        retry_delay_s: pause between connection attempts, s.
    """

    def __init__(self, base_url: str, *, token: str | None = None, timeout_s: float = 10.0,
                 connect_retries: int = 20, retry_delay_s: float = 0.25) -> None:
        self.base_url = base_url.rstrip("/")
        self.token = token
        self.connect_retries = connect_retries
        self.retry_delay_s = retry_delay_s
        headers = {"Authorization": f"Bearer {token}"} if token else {}
        self._http = httpx.Client(base_url=self.base_url + API_PREFIX, timeout=timeout_s,
                                  headers=headers)

    def close(self) -> None:
        self._http.close()

    def __enter__(self) -> AvatarClient:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()

    # ------------------------------------------------------------------------- plumbing

    def _request(self, method: str, path: str, *, json_body: Any = None,
                 params: dict[str, Any] | None = None) -> Any:
        """One request; a GET (idempotent) is retried while the server cannot be reached (it
        may be starting), a command (POST, PUT, DELETE) is sent once: after a dropped
        connection it may have been executed, and sending it again could execute it twice."""
        last: Exception | None = None
        tries = max(1, self.connect_retries) if method == "GET" else 1
        for attempt in range(tries):
            try:
                res = self._http.request(method, path, json=json_body, params=params)
                break
            except (httpx.ConnectError, httpx.RemoteProtocolError) as err:
                last = err
                if attempt + 1 < tries:
                    time.sleep(self.retry_delay_s * min(4, 1 + attempt))
            except httpx.TimeoutException as err:
                raise AvatarError(None, f"{method} {path}: no answer within "
                                  f"{self._http.timeout.read} s") from err
        else:
            raise AvatarError(None, f"cannot connect to {self.base_url}: {last}") from last
        if res.status_code >= 400:
            try:
                body = res.json()
            except ValueError:
                body = {"message": res.text or res.reason_phrase}
            if isinstance(body, dict):
                raise AvatarError(res.status_code, str(body.get("message") or body),
                                  body.get("detail") if isinstance(body.get("detail"), list)
                                  else None)
            raise AvatarError(res.status_code, str(body))
        if res.headers.get("content-type", "").startswith("application/json"):
            return res.json()
        return res.content

    # ---------------------------------------------------------------------------- REST

    def health(self) -> Health:
        return Health.model_validate(self._request("GET", "/health"))

    def wait_healthy(self, timeout_s: float = 30.0) -> Health:
        """Poll ``/v1/health`` until it answers, or raise :class:`AvatarError`."""
        deadline = time.monotonic() + timeout_s
        while True:
            try:
                return self.health()
            except AvatarError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)

    def robot(self) -> RobotInfo:
        return RobotInfo.model_validate(self._request("GET", "/robot"))

    def joints(self) -> list[JointState]:
        return [JointState.model_validate(j) for j in self._request("GET", "/joints")]

    def put_scene(self, scenario: dict[str, Any]) -> SceneStatus:
        return SceneStatus.model_validate(self._request("PUT", "/scene", json_body=scenario))

    def scene(self) -> SceneStatus:
        return SceneStatus.model_validate(self._request("GET", "/scene"))

    def put_bout(self, annotation: BoutAnnotation) -> BoutAnnotation:
        """Tell the Avatar (and its live page) what the brain decided in this bout."""
        return BoutAnnotation.model_validate(self._request(
            "PUT", "/bout", json_body=annotation.model_dump(mode="json")))

    def events(self, since: int | None = None) -> list[ContactEvent]:
        params = {"since": since} if since is not None else None
        return [ContactEvent.model_validate(e)
                for e in self._request("GET", "/events", params=params)]

    def pose(self, hand_m: tuple[float, float], alpha_rad: float,
             duration_s: float | None = None) -> TrajectoryStatus:
        body = {"hand_m": list(hand_m), "alpha_rad": alpha_rad}
        if duration_s is not None:
            body["duration_s"] = duration_s
        return TrajectoryStatus.model_validate(self._request("POST", "/arm/pose",
                                                             json_body=body))

    def send_trajectory(self, trajectory: TrajectoryCreate) -> TrajectoryStatus:
        return TrajectoryStatus.model_validate(self._request(
            "POST", "/arm/trajectories", json_body=trajectory.model_dump(mode="json",
                                                                         exclude_none=True)))

    def trajectory(self, traj_id: str) -> TrajectoryStatus:
        return TrajectoryStatus.model_validate(self._request("GET",
                                                             f"/arm/trajectories/{traj_id}"))

    def wait_trajectory(self, traj_id: str, timeout_s: float = 60.0,
                        poll_s: float = 0.05) -> TrajectoryStatus:
        """Poll a trajectory until it is no longer running."""
        deadline = time.monotonic() + timeout_s
        while True:
            st = self.trajectory(traj_id)
            if st.state != "running":
                return st
            if time.monotonic() > deadline:
                raise AvatarError(None, f"trajectory {traj_id} still running after "
                                  f"{timeout_s} s")
            time.sleep(poll_s)

    def stop(self) -> StopStatus:
        return StopStatus.model_validate(self._request("POST", "/stop"))

    def release(self) -> StopStatus:
        return StopStatus.model_validate(self._request("DELETE", "/stop"))

    # ---------------------------------------------------------------------------- base

    def base(self) -> BaseState:
        """The wheeled base (mode "none" where the Avatar has none)."""
        return BaseState.model_validate(self._request("GET", "/base"))

    def base_velocity(self, velocity_m_s: float, duration_s: float | None = None) -> BaseState:
        body: dict[str, float] = {"velocity_m_s": velocity_m_s}
        if duration_s is not None:
            body["duration_s"] = duration_s
        return BaseState.model_validate(self._request("PUT", "/base/velocity", json_body=body))

    def base_move(self, distance_m: float) -> BaseState:
        return BaseState.model_validate(self._request("POST", "/base/move",
                                                      json_body={"distance_m": distance_m}))

    def base_stop(self) -> BaseState:
        return BaseState.model_validate(self._request("POST", "/base/stop"))

    def play_footwork(self, footwork: Footwork, *, t0: float | None = None) -> list[BaseState]:
        """Execute a scenario's footwork on the base: each keyframe segment that moves as a
        move by its distance (:func:`footwork_commands`), sent at the segment's start time from
        ``t0`` (a ``time.monotonic()`` instant, default now). Blocks until the last is sent;
        returns the server's answers.

        A move covers its distance exactly, but on the base's own profile (its speed and
        acceleration limits): a segment faster than the base can go ends late, and a move
        sent while the previous one still runs replaces it from where the base is."""
        start = time.monotonic() if t0 is None else t0
        answers = []
        for t_s, distance, _ in footwork_commands(footwork):
            wait = start + t_s - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            answers.append(self.base_move(distance))
        return answers

    def follow_footwork(self, footwork: Footwork, t0: float, *, lead_s: float = 0.0,
                        cancel: threading.Event | None = None,
                        settle_timeout_s: float = 10.0) -> list[BaseState]:
        """Make the base follow a footwork script on a clock whose t = 0 is the
        ``time.monotonic()`` instant ``t0`` (the scene's start): the velocity commands of
        :func:`footwork_velocities`, each sent ``lead_s`` before its time, then, once the base
        is at rest, one move by what is left to the script's last offset. The offsets are the
        base's positions on the piste (``position_m``): the base should stand at the script's
        offset at t = 0 when the clock starts. Blocks until the base is at rest at the end (or
        ``cancel`` is set: the base is then stopped); returns the server's answers.

        Raises:
            ValueError: the base cannot follow the script (:func:`footwork_velocities`).
            AvatarError: a command was refused (a fault, the emergency stop, the piste).
        """
        state = self.base()
        commands = footwork_velocities(footwork, state.max_speed_m_s, state.max_accel_m_s2)
        answers: list[BaseState] = []

        def wait_until(t: float) -> bool:
            delay = t0 + t - time.monotonic()
            if cancel is not None:
                return not cancel.wait(max(delay, 0.0))
            if delay > 0:
                time.sleep(delay)
            return True

        for cmd in commands:
            if not wait_until(cmd.t_s - lead_s):
                self.base_stop()
                return answers
            answers.append(self.base_velocity(cmd.velocity_m_s, cmd.duration_s))
        deadline = time.monotonic() + settle_timeout_s
        now = self.base()
        while now.moving and time.monotonic() < deadline:
            if cancel is not None and cancel.is_set():
                self.base_stop()
                return answers
            time.sleep(0.02)
            now = self.base()
        rest = footwork.frames[-1].offset_m - now.position_m
        if abs(rest) >= FOOTWORK_CORRECTION_M:
            answers.append(self.base_move(rest))
            # a move of less than the Avatar's "done" tolerance (2 mm) reads "not moving"
            # until its first tick has sped the base up: wait a moment for it to start (a
            # fresh-clone CI run saw this return with the base 0.7 mm short and moving)
            started = time.monotonic() + START_WAIT_S
            while not self.base().moving and time.monotonic() < min(started, deadline):
                time.sleep(0.01)
            while self.base().moving and time.monotonic() < deadline:
                time.sleep(0.02)
        return answers

    # ------------------------------------------------------------------------- streams

    def _ws_url(self, path: str) -> str:
        return ("ws" + self.base_url.removeprefix("http")) + API_PREFIX + path

    async def stream_trajectory_async(self, points: Sequence[TrajectoryPoint], *,
                                      space: Literal["hand", "joint"],
                                      start_with_scene: bool = False, lead_s: float = 0.2,
                                      on_start: Callable[[float], None] | None = None
                                      ) -> list[StreamAck]:
        """Stream points over ``/v1/ws/trajectory``, keeping about ``lead_s`` ahead of the
        control clock, and return the server's acknowledgements (the last says how the
        stream ended). Frames are built as :class:`protocol.messages.StreamFrame` and answers
        read as :class:`protocol.messages.StreamAck`.

        The stream's t = 0 (and the scene's, with ``start_with_scene``) is the instant the
        server takes the ``start`` frame; ``on_start`` is called with the ``time.monotonic()``
        instant its acknowledgement arrived, the client's best estimate of that t = 0."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        acks: list[StreamAck] = []

        def frame(f: StreamFrame) -> str:
            return f.model_dump_json(exclude_none=True)

        async with websockets.connect(self._ws_url("/ws/trajectory"),
                                      additional_headers=headers, open_timeout=10) as ws:
            await ws.send(frame(StreamFrame(type="start", space=space,
                                            start_with_scene=start_with_scene)))
            acks.append(StreamAck.model_validate_json(await ws.recv()))
            t_start = time.monotonic()
            if on_start is not None and acks[-1].type == "ack":
                on_start(t_start)
            for p in points:
                # keep lead_s ahead of the arm: the watchdog wants frames, not a flood
                wait = p.t_s - lead_s - (time.monotonic() - t_start)
                if wait > 0:
                    await asyncio.sleep(wait)
                await ws.send(frame(StreamFrame(type="point", t_s=p.t_s, hand_m=p.hand_m,
                                                alpha_rad=p.alpha_rad,
                                                joints_rad=p.joints_rad)))
                ack = StreamAck.model_validate_json(await ws.recv())
                acks.append(ack)
                if ack.type in ("error", "aborted"):
                    return acks
            await ws.send(frame(StreamFrame(type="end")))
            while True:
                ack = StreamAck.model_validate_json(
                    await asyncio.wait_for(ws.recv(), timeout=points[-1].t_s + 30))
                acks.append(ack)
                if ack.type in ("done", "aborted", "error"):
                    return acks

    def stream_trajectory(self, points: Sequence[TrajectoryPoint], *,
                          space: Literal["hand", "joint"], start_with_scene: bool = False,
                          on_start: Callable[[float], None] | None = None
                          ) -> list[StreamAck]:
        """:meth:`stream_trajectory_async`, blocking."""
        return asyncio.run(self.stream_trajectory_async(points, space=space,
                                                        start_with_scene=start_with_scene,
                                                        on_start=on_start))


class TelemetryRecorder:
    """The Avatar's telemetry frames, recorded on a thread of their own while the ``with``
    block runs (``/v1/ws/telemetry``).

    Attributes:
        frames: the frames received, in order.
        error: why the recording stopped early, or None.
    """

    def __init__(self, client: AvatarClient, open_timeout_s: float = 10.0) -> None:
        self.url = client._ws_url("/ws/telemetry")
        self.headers = {"Authorization": f"Bearer {client.token}"} if client.token else None
        self.open_timeout_s = open_timeout_s
        self.frames: list[Telemetry] = []
        self.error: str | None = None
        self._stop = threading.Event()
        self._open = threading.Event()
        self._thread = threading.Thread(target=self._run, name="telemetry", daemon=True)

    def __enter__(self) -> TelemetryRecorder:
        self._thread.start()
        self._open.wait(self.open_timeout_s + 1.0)
        if self.error is not None:
            raise AvatarError(None, f"telemetry: {self.error}")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        self._thread.join(timeout=5.0)

    def _run(self) -> None:
        try:
            with ws_connect(self.url, additional_headers=self.headers,
                            open_timeout=self.open_timeout_s) as ws:
                self._open.set()
                while not self._stop.is_set():
                    try:
                        message = ws.recv(timeout=0.1)
                    except TimeoutError:
                        continue
                    self.frames.append(Telemetry.model_validate_json(message))
        except Exception as err:  # the recording is evidence, not control: say why it ended
            self.error = f"{type(err).__name__}: {err}"
        finally:
            self._open.set()


@contextlib.contextmanager
def steady_memory() -> Iterator[None]:
    """No long garbage-collection pause while a stream runs (a bout, a chain played): what
    the process holds is collected once, before, and frozen (:func:`gc.freeze`), so that a
    collection meanwhile walks only what is allocated since; unfrozen after.

    A full collection walks every object the process tracks and holds the GIL meanwhile: in
    the test process (the Avatar on a thread of it) one took 0.42 s on two loaded cores,
    longer than the Avatar's stream watchdog (0.25 s): the trajectory stream's thread sent
    nothing, the watchdog halted the arm before the riposte, and the next point was refused
    (a fresh-clone CI run of 17 Dec 2026: "the stream ended with error")."""
    gc.collect()
    gc.freeze()
    try:
        yield
    finally:
        gc.unfreeze()


class TrajectoryStream:
    """A ``/v1/ws/trajectory`` stream fed while it runs: points are :meth:`push`-ed from any
    thread as the brain plans them (the anytime bout streams its parry, then its riposte),
    and a thread of its own sends each about ``lead_s`` ahead of its time, and a keepalive
    whenever it has had nothing to send for ``keepalive_s`` (the Avatar's watchdog halts the
    arm after 0.25 s of silence). With no points left the arm holds the last one.

    The stream's t = 0 is when the Avatar took the ``start`` frame; :attr:`t_start` is the
    ``time.monotonic()`` instant its acknowledgement came back. :meth:`finish` says no more
    points will come (``end`` is sent after the last); :meth:`close` waits for the Avatar's
    last word. Use it as a context manager.

    Attributes:
        acks: the Avatar's answers, in order; first_sent: ``time.monotonic()`` when the first
            point was sent (None before); sent: points sent; error: why it stopped early.
    """

    def __init__(self, client: AvatarClient, *, space: Literal["hand", "joint"] = "joint",
                 lead_s: float = 0.2, keepalive_s: float = 0.1,
                 open_timeout_s: float = 10.0) -> None:
        self.url = client._ws_url("/ws/trajectory")
        self.headers = {"Authorization": f"Bearer {client.token}"} if client.token else None
        self.space, self.lead_s, self.keepalive_s = space, lead_s, keepalive_s
        self.open_timeout_s = open_timeout_s
        self.acks: list[StreamAck] = []
        self.t_start: float | None = None
        self.first_sent: float | None = None
        self.sent = 0
        self.error: str | None = None
        self._points: list[TrajectoryPoint] = []
        self._lock = threading.Lock()
        self._finished = False
        self._open = threading.Event()
        self._thread = threading.Thread(target=lambda: asyncio.run(self._run()),
                                        name="trajectory-stream", daemon=True)

    def __enter__(self) -> TrajectoryStream:
        self._thread.start()
        self._open.wait(self.open_timeout_s + 1.0)
        if self.t_start is None:
            raise AvatarError(None, f"trajectory stream: {self.error or 'did not open'}")
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.finish()
        self.close()

    def push(self, points: Sequence[TrajectoryPoint]) -> None:
        """Queue points (times after the ones before, s on the stream's clock)."""
        with self._lock:
            if self._finished:
                raise ValueError("points: the stream is finished")
            self._points.extend(points)

    def finish(self) -> None:
        """No more points: ``end`` follows the last one queued."""
        with self._lock:
            self._finished = True

    @property
    def elapsed_s(self) -> float:
        """The stream's clock now, as the client estimates it, s (0 before it opened)."""
        return 0.0 if self.t_start is None else time.monotonic() - self.t_start

    @property
    def last_sent_t_s(self) -> float | None:
        """The time of the last point sent, s on the stream's clock."""
        with self._lock:
            return self._points[self.sent - 1].t_s if self.sent else None

    def switch_point(self, after_s: float) -> tuple[int, TrajectoryPoint] | None:
        """The first point queued and not yet sent whose time is ``after_s`` or later (s on
        the stream's clock), with its index: where a new chain can take over
        (:meth:`replace_after`); None when there is none."""
        with self._lock:
            for i in range(self.sent, len(self._points)):
                if self._points[i].t_s >= after_s:
                    return i, self._points[i]
        return None

    def replace_after(self, index: int, points: Sequence[TrajectoryPoint]) -> bool:
        """Keep the points up to ``index``, drop those queued after it and queue ``points``
        instead (times after ``index``'s), unless ``index`` has been sent already; whether
        it was done. The stream is open again for :meth:`push` until :meth:`finish`."""
        with self._lock:
            if self.sent > index or index >= len(self._points):
                return False
            if points and not points[0].t_s > self._points[index].t_s:
                raise ValueError(f"points[0].t_s: {points[0].t_s} s is not after the point "
                                 f"kept, at {self._points[index].t_s} s")
            del self._points[index + 1:]
            self._points.extend(points)
            self._finished = False
            return True

    def close(self, timeout_s: float = 30.0) -> list[StreamAck]:
        """Wait for the stream to end (after :meth:`finish`); the answers."""
        self._thread.join(timeout=timeout_s)
        return self.acks

    async def _run(self) -> None:
        try:
            async with websockets.connect(self.url, additional_headers=self.headers,
                                          open_timeout=self.open_timeout_s) as ws:
                await self._stream(ws)
        except Exception as err:  # the thread reports, the bout decides
            self.error = f"{type(err).__name__}: {err}"
        finally:
            self._open.set()

    async def _stream(self, ws: Any) -> None:
        def frame(f: StreamFrame) -> str:
            return f.model_dump_json(exclude_none=True)

        await ws.send(frame(StreamFrame(type="start", space=self.space)))
        ack = StreamAck.model_validate_json(await ws.recv())
        self.acks.append(ack)
        if ack.type != "ack":
            self.error = f"the stream was refused: {ack.message or ack.detail}"
            return
        self.t_start = time.monotonic()
        self._open.set()
        last_frame = time.monotonic()
        while True:
            with self._lock:
                nxt = self._points[self.sent] if self.sent < len(self._points) else None
                done = self._finished and nxt is None
            if done:
                break
            now = time.monotonic()
            if nxt is not None and nxt.t_s - self.lead_s <= now - self.t_start:
                await ws.send(frame(StreamFrame(type="point", t_s=nxt.t_s, hand_m=nxt.hand_m,
                                                alpha_rad=nxt.alpha_rad,
                                                joints_rad=nxt.joints_rad)))
                if self.first_sent is None:
                    self.first_sent = time.monotonic()
                last_frame = time.monotonic()
                ack = StreamAck.model_validate_json(await ws.recv())
                self.acks.append(ack)
                with self._lock:
                    self.sent += 1
                if ack.type in ("error", "aborted"):
                    return
                continue
            if now - last_frame >= self.keepalive_s:
                await ws.send(frame(StreamFrame(type="keepalive")))
                last_frame = now
            await asyncio.sleep(0.002)
        await ws.send(frame(StreamFrame(type="end")))
        horizon = self._points[-1].t_s if self._points else 0.0
        while True:
            ack = StreamAck.model_validate_json(
                await asyncio.wait_for(ws.recv(), timeout=horizon + 30))
            self.acks.append(ack)
            if ack.type in ("done", "aborted", "error"):
                return
