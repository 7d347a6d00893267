"""The Avatar's web application: ``create_app(settings)`` (SPEC section 10).

The lifespan starts the control loop (a thread that owns the backend, or with
``avatar.control_process`` a process of its own) and stops it; every
route reaches the robot through the :class:`server.controller.Controller` only.
"""

from __future__ import annotations

import importlib.util
import os
from collections.abc import AsyncIterator, Callable
from contextlib import asynccontextmanager
from enum import Enum
from typing import Any

from fastapi import FastAPI
from fastapi.middleware.cors import CORSMiddleware

from protocol.messages import API_PREFIX
from protocol.settings import Settings
from server import redact
from server.api import arm, base, bout, health, joints, observe, page, scene, streams
from server.auth import AccessGuard, HostPolicy
from server.backends import Backend, create_backend
from server.control.process import ProcessController
from server.controller import Controller
from server.errors import install_handlers
from server.fastpath import JointFastPath
from server.limits import BodyLimit, websocket_protocol
from server.openapi import install_openapi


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
    # no log line of this process may carry a credential (uvicorn's access log writes
    # /?token=... in full): see server/redact.py
    redact.install(token)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        controller: Controller | ProcessController
        if settings.avatar.control_process:
            controller = ProcessController(settings, backend_factory)
        else:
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
    install_openapi(app)
    for module in (health, joints, arm, scene, streams, base, observe, bout):
        app.include_router(module.router, prefix=API_PREFIX)
    app.include_router(page.router)
    app.mount("/static", page.static_files(), name="static")
    app.state.token_required = token is not None
    s = settings.server
    # the last added is the outermost: CORS answers preflights, the guard refuses before a
    # body is read, the body limit before the app buffers one; innermost, the fast path of
    # the joints' read and goal (server/fastpath.py), inside every check
    app.add_middleware(JointFastPath)
    app.add_middleware(BodyLimit, max_bytes=s.max_body_bytes)
    # the Host names the server answers to: its listening address (server.host; the command
    # line puts its --host there) and server.allowed_hosts
    app.add_middleware(AccessGuard, token=token, origins=s.cors_origins,
                       hosts=HostPolicy(s.host, s.allowed_hosts))
    if s.cors_origins:
        app.add_middleware(CORSMiddleware, allow_origins=s.cors_origins,
                           allow_methods=["*"], allow_headers=["Authorization", "Content-Type"])
    return app


def fast_http_missing() -> list[str]:
    """Which of uvicorn's fast HTTP parser and event loop (``httptools``, ``uvloop``) cannot
    be imported here."""
    return [m for m in ("httptools", "uvloop") if importlib.util.find_spec(m) is None]


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """The ``uvicorn.run``/``uvicorn.Config`` options the app needs: the HTTP parser and the
    event loop (httptools and uvloop, dependencies of the project: a bare FastAPI route
    served 1.8x the requests of h11 + asyncio on the 2-core bench machine, issue 17,
    docs/rest-speed.md; named, h11 and asyncio where a venv made before they were added lacks
    them: :func:`fast_http_missing` says so, and the command line prints it), the WebSocket
    implementation (uvicorn's ``websockets-sansio``, the current websockets API with no
    deprecated legacy module, with pings and pongs counted against ``ws_max_frames_per_s``:
    :class:`server.limits.LimitedWebSocketProtocol`), and a backstop on message size (the
    streams close with a reason at ``ws_max_message_bytes``; uvicorn drops the connection
    past twice that)."""
    s = settings.server
    missing = fast_http_missing()
    return {"http": "h11" if "httptools" in missing else "httptools",
            "loop": "asyncio" if "uvloop" in missing else "uvloop",
            "ws": websocket_protocol(s.ws_max_message_bytes, s.ws_max_frames_per_s),
            "ws_max_size": 2 * settings.server.ws_max_message_bytes,
            "timeout_graceful_shutdown": 2}
