"""Dependencies shared by the routers: the controller and the settings of the running app."""

from __future__ import annotations

import asyncio
import concurrent.futures
from typing import Annotated, TypeVar

from fastapi import Depends, Request, WebSocket

from protocol.settings import Settings
from server.controller import Controller
from server.errors import Unavailable
from server.planning import JointMove

T = TypeVar("T")
# How long a route waits for the control loop to run something for it, s.
LOOP_CALL_TIMEOUT_S = 10.0


# The dependencies are ``async def``: FastAPI runs a plain ``def`` dependency in its thread
# pool, so every request crossed to a worker thread and back, each crossing a hand-over of the
# GIL (a thread that gives it up waits up to 5 ms to get it back from a busy one); a flood of
# reads served 1.2-2.3x fewer of them, and a trajectory stream's frames waited behind them
# (issue 18 item 9, docs/load.md).
async def get_controller(request: Request) -> Controller:
    controller: Controller = request.app.state.controller
    return controller


async def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def ws_controller(websocket: WebSocket) -> Controller:
    controller: Controller = websocket.app.state.controller
    return controller


ControllerDep = Annotated[Controller, Depends(get_controller)]
SettingsDep = Annotated[Settings, Depends(get_settings)]


async def move_joint(controller: Controller, name: str, position: float,
                     duration: float | None, speed: float | None) -> JointMove:
    """``controller.move_joint``, awaited where the controller can (the control process's:
    :meth:`server.control.process.ProcessController.move_joint_async`), so that the event
    loop is not held for the round trip; the threaded controller answers at once."""
    awaitable = getattr(controller, "move_joint_async", None)
    if awaitable is not None:
        move: JointMove = await awaitable(name, position, duration, speed)
        return move
    return controller.move_joint(name, position, duration, speed)


async def on_loop(future: concurrent.futures.Future[T], what: str,
                  timeout_s: float = LOOP_CALL_TIMEOUT_S) -> T:
    """Await work submitted to the control loop (``Controller.call``) or to the renderer;
    503 if it does not come within ``timeout_s``."""
    try:
        return await asyncio.wait_for(asyncio.wrap_future(future), timeout_s)
    except TimeoutError:
        raise Unavailable(what, f"no answer within {timeout_s:g} s") from None
