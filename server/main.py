"""The Avatar's web application: ``create_app(settings)`` (SPEC section 10).

The lifespan starts the control loop (a thread that owns the backend) and stops it; every
route reaches the robot through the :class:`server.controller.Controller` only.
"""

from __future__ import annotations

from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager

from fastapi import FastAPI

from protocol.messages import API_PREFIX
from protocol.settings import Settings
from server.api import arm, health, joints, page, scene, streams
from server.backends import Backend, create_backend
from server.controller import Controller
from server.errors import install_handlers


def create_app(settings: Settings,
               backend_factory: Callable[[Settings], Backend] = create_backend) -> FastAPI:
    """The FastAPI app for these settings. ``backend_factory`` builds the backend on the
    control thread (tests pass a fake one)."""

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
    for module in (health, joints, arm, scene, streams):
        app.include_router(module.router, prefix=API_PREFIX)
    app.include_router(page.router)
    return app
