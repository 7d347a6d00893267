"""The Avatar's web application: ``create_app(settings)`` (SPEC section 10).

The lifespan starts the control loop (a thread that owns the backend) and stops it; every
route reaches the robot through the :class:`server.controller.Controller` only.
"""

from __future__ import annotations

import os
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from enum import Enum

from fastapi import FastAPI

from protocol.messages import API_PREFIX
from protocol.settings import Settings
from server.api import arm, base, health, joints, page, scene, streams
from server.auth import BearerToken
from server.backends import Backend, create_backend
from server.controller import Controller
from server.errors import install_handlers


class EnvToken(Enum):
    """The default of ``create_app(token=...)``: read it from the environment."""

    FROM_ENV = "from the environment"


ENV = EnvToken.FROM_ENV


def create_app(settings: Settings,
               backend_factory: Callable[[Settings], Backend] = create_backend,
               token: str | None | EnvToken = ENV) -> FastAPI:
    """The FastAPI app for these settings. ``backend_factory`` builds the backend on the
    control thread (tests pass a fake one). ``token``: the bearer token commands need (see
    ``server/auth.py``); by default the value of the variable ``server.token_env`` names,
    None for none."""
    if isinstance(token, EnvToken):
        token = os.environ.get(settings.server.token_env) or None

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        controller = Controller(settings, backend_factory)
        controller.start()
        app.state.controller = controller
        try:
            yield
        finally:
            controller.stop()

    app = FastAPI(
        title="Fencing Avatar",
        version="1",
        summary="The robot (or its PyBullet twin) that embodies the fencing brain. SI units: "
        "metres, radians, seconds.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    install_handlers(app)
    for module in (health, joints, arm, scene, streams, base):
        app.include_router(module.router, prefix=API_PREFIX)
    app.include_router(page.router)
    app.mount("/static", page.static_files(), name="static")
    app.state.token_required = token is not None
    if token is not None:
        app.add_middleware(BearerToken, token=token)
    return app
