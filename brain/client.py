"""A typed client of the Avatar: httpx for REST, websockets for the streams.

The brain talks to the Avatar only through this module and the messages of
``protocol.messages``; it never imports the server. Every call has a timeout; connecting is
retried while the server comes up; an answer other than success raises :class:`AvatarError`
carrying what the server said (its status, its one-line message, and the per-field details).
"""

from __future__ import annotations

import asyncio
import json
import time
from collections.abc import Sequence
from types import TracebackType
from typing import Any

import httpx
import websockets

from protocol.messages import (
    API_PREFIX,
    BaseState,
    ContactEvent,
    Health,
    JointState,
    RobotInfo,
    SceneStatus,
    StopStatus,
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
        last: Exception | None = None
        for attempt in range(max(1, self.connect_retries)):
            try:
                res = self._http.request(method, path, json=json_body, params=params)
                break
            except (httpx.ConnectError, httpx.RemoteProtocolError) as err:
                last = err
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

    # ------------------------------------------------------------------------- streams

    def _ws_url(self, path: str) -> str:
        return ("ws" + self.base_url.removeprefix("http")) + API_PREFIX + path

    async def stream_trajectory_async(self, points: Sequence[TrajectoryPoint], *,
                                      space: str, start_with_scene: bool = False,
                                      lead_s: float = 0.2) -> list[dict[str, Any]]:
        """Stream points over ``/v1/ws/trajectory``, keeping about ``lead_s`` ahead of the
        control clock, and return the server's acknowledgements (the last says how the
        stream ended)."""
        headers = {"Authorization": f"Bearer {self.token}"} if self.token else None
        acks: list[dict[str, Any]] = []
        async with websockets.connect(self._ws_url("/ws/trajectory"),
                                      additional_headers=headers, open_timeout=10) as ws:
            await ws.send(json.dumps({"type": "start", "space": space,
                                      "start_with_scene": start_with_scene}))
            acks.append(json.loads(await ws.recv()))
            t_start = time.monotonic()
            for p in points:
                # keep lead_s ahead of the arm: the watchdog wants frames, not a flood
                wait = p.t_s - lead_s - (time.monotonic() - t_start)
                if wait > 0:
                    await asyncio.sleep(wait)
                frame = {"type": "point", **p.model_dump(mode="json", exclude_none=True)}
                await ws.send(json.dumps(frame))
                ack = json.loads(await ws.recv())
                acks.append(ack)
                if ack.get("type") in ("error", "aborted"):
                    return acks
            await ws.send(json.dumps({"type": "end"}))
            while True:
                ack = json.loads(await asyncio.wait_for(ws.recv(), timeout=points[-1].t_s + 30))
                acks.append(ack)
                if ack.get("type") in ("done", "aborted", "error"):
                    return acks

    def stream_trajectory(self, points: Sequence[TrajectoryPoint], *, space: str,
                          start_with_scene: bool = False) -> list[dict[str, Any]]:
        return asyncio.run(self.stream_trajectory_async(points, space=space,
                                                        start_with_scene=start_with_scene))


def footwork_commands(footwork: Footwork) -> list[tuple[float, float, float]]:
    """``(t_s, distance_m, duration_s)``: one base move per keyframe segment that moves, at
    the segment's start time (segments at rest send nothing)."""
    out = []
    for f0, f1 in zip(footwork.frames, footwork.frames[1:], strict=False):
        d = f1.offset_m - f0.offset_m
        if d != 0.0:
            out.append((f0.t_s, d, f1.t_s - f0.t_s))
    return out
