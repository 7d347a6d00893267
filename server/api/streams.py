"""WebSocket streams: ``/v1/ws/telemetry`` (state out) and ``/v1/ws/trajectory`` (points in).

Frames are JSON text: :class:`protocol.messages.Telemetry` out on the first; on the second,
:class:`protocol.messages.StreamFrame` in and :class:`protocol.messages.StreamAck` out.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
from typing import Any, Literal

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError
from starlette.types import Message

from protocol.errors import KinematicsError
from protocol.messages import ErrorItem, StreamAck, StreamFrame
from server.api.deps import ws_controller
from server.api.telemetry_hub import hub_for
from server.backends.interface import JointFault
from server.control.errors import ControlError
from server.controller import Controller, Trajectory
from server.errors import ApiError, answer_for, validation_items
from server.limits import FrameLimiter, frame_limiter, socket_arrivals

router = APIRouter(tags=["streams"])
log = logging.getLogger("avatar.streams")

# Close codes: 1000 normal; 4000 the stream was aborted (watchdog, stop); 4009 a conflict
# when opening (emergency stop, a trajectory running); 1009 a message too big and 1008 too
# many messages per second (server/limits.py); 4401/4403 no token, a wrong one
# (server/auth.py).
CLOSE_ABORTED = 4000
CLOSE_CONFLICT = 4009


def _limiter(websocket: WebSocket) -> FrameLimiter:
    s = ws_controller(websocket).settings.server
    return frame_limiter(websocket.scope, s.ws_max_message_bytes, s.ws_max_frames_per_s)


async def _receive(websocket: WebSocket, limiter: FrameLimiter) -> Message | None:
    """The next message within the limits; None when the client has gone, or when it broke a
    limit (the connection is then closed with the code and the reason)."""
    message = await websocket.receive()
    if message["type"] == "websocket.disconnect":
        return None
    refusal = limiter.check(message)
    if refusal is not None:
        with contextlib.suppress(WebSocketDisconnect, OSError, RuntimeError):
            await websocket.close(code=refusal[0], reason=refusal[1])
        return None
    return message


async def _until_disconnect(websocket: WebSocket) -> None:
    limiter = _limiter(websocket)
    while await _receive(websocket, limiter) is not None:
        pass


@router.websocket("/ws/telemetry")
async def telemetry(websocket: WebSocket) -> None:
    """State at ``telemetry_rate_hz``: time, joints, hand and tip, and the contact events
    since the previous frame. Optional query ``rate_hz`` asks for a lower rate."""
    controller = ws_controller(websocket)
    rate = controller.settings.avatar.telemetry_rate_hz
    asked = websocket.query_params.get("rate_hz")
    await websocket.accept()
    with contextlib.suppress(ValueError, TypeError):
        if asked is not None and 0 < float(asked) < rate:
            rate = float(asked)
    period = 1.0 / rate
    # the newest event now, and the subscription, with no await between (telemetry_hub.py)
    cursor = max((e.seq for e in controller.event_list()), default=0)
    hub = hub_for(websocket.app.state, controller, period)
    subscriber = hub.subscribe(cursor)

    async def send() -> None:
        while True:
            await websocket.send_text(await subscriber.next_text())

    sender = asyncio.ensure_future(send())
    closer = asyncio.ensure_future(_until_disconnect(websocket))
    try:
        await asyncio.wait({sender, closer}, return_when=asyncio.FIRST_COMPLETED)
    finally:
        hub.unsubscribe(subscriber)
        for task in (sender, closer):
            task.cancel()
        for task in (sender, closer):
            with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, OSError,
                                     RuntimeError):
                await task


def _error_ack(index: int | None, traj: Trajectory | None, items: list[ErrorItem]) -> StreamAck:
    first = items[0]
    return StreamAck(type="error", index=index, trajectory_id=traj.id if traj else None,
                     accepted=False, message=f"{first.field}: {first.reason}", detail=items)


@router.websocket("/ws/trajectory")
async def trajectory(websocket: WebSocket) -> None:
    """Points streamed by a client, each acknowledged (``ack`` with its index, or ``error``
    naming the field; a refused point is dropped and the stream goes on).

    The stream opens on a ``start`` frame or on the first point; its t = 0 is that moment. A
    client silent for longer than ``watchdog_timeout_s`` makes the arm halt: the server sends
    ``aborted`` and closes with code 4000. ``end`` lets the arm finish its points; the server
    sends ``done`` when it has."""
    controller: Controller = ws_controller(websocket)
    await websocket.accept()
    loop = asyncio.get_running_loop()
    finished: asyncio.Future[Trajectory] = loop.create_future()
    traj: Trajectory | None = None

    def on_finish(t: Trajectory) -> None:  # called on the control thread
        def resolve() -> None:
            if not finished.done():
                finished.set_result(t)
        loop.call_soon_threadsafe(resolve)

    async def send(ack: StreamAck) -> None:
        await websocket.send_text(ack.model_dump_json(exclude_none=True))

    async def receive_frames() -> None:
        nonlocal traj
        limiter = _limiter(websocket)
        while True:
            message = await _receive(websocket, limiter)
            if message is None:
                return
            text = message.get("text")
            if text is None:
                text = (message.get("bytes") or b"").decode("utf-8", errors="replace")
            try:
                data: Any = json.loads(text)
                frame = StreamFrame.model_validate(data)
            except json.JSONDecodeError as err:
                if traj is not None:
                    controller.stream_frame(traj)
                await send(_error_ack(None, traj, [ErrorItem(field="frame",
                                                             reason=f"not JSON: {err}")]))
                continue
            except ValidationError as err:
                if traj is not None:
                    controller.stream_frame(traj)
                await send(_error_ack(None, traj, validation_items(err.errors())))
                continue
            try:
                if traj is None and frame.type in ("start", "point"):
                    space = frame.space or ("joint" if frame.joints_rad is not None else "hand")
                    traj = controller.open_stream(space, frame.start_with_scene, on_finish,
                                                  socket_arrivals(websocket.scope))
                    if frame.type == "start":
                        await send(StreamAck(type="ack", trajectory_id=traj.id))
                        continue
                if traj is None:
                    if frame.type == "end":
                        return
                    continue  # a keepalive before anything started
                if frame.type == "point":
                    index = controller.stream_point(traj, frame.point())
                    await send(StreamAck(type="ack", index=index, trajectory_id=traj.id))
                elif frame.type == "end":
                    controller.end_stream(traj)
                    await send(StreamAck(type="ack", trajectory_id=traj.id, message="end"))
                else:
                    controller.stream_frame(traj)
            except ValidationError as err:
                await send(_error_ack(traj.n_points if traj else None, traj,
                                      validation_items(err.errors())))
            except JointFault as err:
                await send(_error_ack(None, traj, [ErrorItem(field=err.joint,
                                                             reason=err.reason)]))
            except (ControlError, ApiError, KinematicsError) as err:
                found = answer_for(err)
                assert found is not None
                status, item = found
                await send(_error_ack(traj.n_points if traj else None, traj, [item]))
                if traj is None and status == 409:
                    await websocket.close(code=CLOSE_CONFLICT, reason=item.reason[:120])
                    return

    receiver = asyncio.ensure_future(receive_frames())
    try:
        waiting: set[asyncio.Future[Any]] = {receiver, finished}
        done, _ = await asyncio.wait(waiting, return_when=asyncio.FIRST_COMPLETED)
        if finished in done:
            t = finished.result()
            status = t.status()
            kind: Literal["done", "aborted"] = "done" if status.state == "done" else "aborted"
            with contextlib.suppress(WebSocketDisconnect, OSError, RuntimeError):
                await send(StreamAck(type=kind, trajectory_id=t.id, accepted=kind == "done",
                                     message=status.reason))
                await websocket.close(code=1000 if kind == "done" else CLOSE_ABORTED)
        else:
            with contextlib.suppress(WebSocketDisconnect, OSError, RuntimeError):
                await websocket.close()  # an "end" before any point; a gone client: no-op
            exc = receiver.exception()
            if exc is not None and not isinstance(exc, WebSocketDisconnect | OSError |
                                                  RuntimeError):
                log.error("trajectory stream failed: %r", exc)
    finally:
        receiver.cancel()
        with contextlib.suppress(asyncio.CancelledError, WebSocketDisconnect, OSError,
                                 RuntimeError):
            await receiver
        if traj is not None:
            controller.drop_stream(traj, "the streaming client disconnected")
