"""Dependencies shared by the routers: the controller and the settings of the running app."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request, WebSocket

from protocol.settings import Settings
from server.controller import Controller


def get_controller(request: Request) -> Controller:
    controller: Controller = request.app.state.controller
    return controller


def get_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


def ws_controller(websocket: WebSocket) -> Controller:
    controller: Controller = websocket.app.state.controller
    return controller


ControllerDep = Annotated[Controller, Depends(get_controller)]
SettingsDep = Annotated[Settings, Depends(get_settings)]
