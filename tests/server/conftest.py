"""Fixtures for the Avatar: a real uvicorn on an ephemeral port, in a background thread."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi import FastAPI

from protocol.settings import Settings
from server.backends import Backend, create_backend
from server.controller import Controller
from server.main import create_app

# uvicorn's WebSocket implementation: the sans-I/O one uses websockets' current API (the
# "websockets" one goes through its deprecated legacy module, an error under -W error).
WS_IMPL = "websockets-sansio"


def with_avatar(settings: Settings, **avatar: Any) -> Settings:
    """The settings with some ``[avatar]`` keys replaced (e.g. ``realtime=False``)."""
    return settings.model_copy(update={"avatar": settings.avatar.model_copy(update=avatar)})


class Avatar(str):
    """The base URL of a running Avatar (``http://127.0.0.1:PORT``), carrying its app so that a
    test can check the simulator itself (through ``app.state.controller.call``)."""

    app: FastAPI

    def controller(self) -> Controller:
        controller: Controller = self.app.state.controller
        return controller


@contextmanager
def run_avatar(settings: Settings,
               backend_factory: Callable[[Settings], Backend] = create_backend) -> Iterator[Avatar]:
    """Serve ``create_app(settings)`` on 127.0.0.1 with an ephemeral port; yield its
    :class:`Avatar` (the base URL)."""
    app = create_app(settings, backend_factory)
    config = uvicorn.Config(app, host="127.0.0.1", port=0, ws=WS_IMPL, log_level="warning",
                            lifespan="on", timeout_graceful_shutdown=2)
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, name="uvicorn", daemon=True)
    thread.start()
    deadline = time.monotonic() + 20
    while not server.started:
        if not thread.is_alive() or time.monotonic() > deadline:
            raise RuntimeError("uvicorn did not start")
        time.sleep(0.01)
    port = server.servers[0].sockets[0].getsockname()[1]
    avatar = Avatar(f"http://127.0.0.1:{port}")
    avatar.app = app
    try:
        yield avatar
    finally:
        server.should_exit = True
        thread.join(timeout=20)


@pytest.fixture
def fast_settings(virtual_settings: Settings) -> Settings:
    """Virtual mode with the control loop running as fast as it can."""
    return with_avatar(virtual_settings, realtime=False)


@pytest.fixture
def virtual_avatar(fast_settings: Settings) -> Iterator[Avatar]:
    """The base URL of a virtual Avatar whose control loop runs as fast as it can."""
    with run_avatar(fast_settings) as url:
        yield url


@pytest.fixture
def realtime_avatar(virtual_settings: Settings) -> Iterator[Avatar]:
    """The base URL of a virtual Avatar running in real time (for timing: the watchdog)."""
    with run_avatar(virtual_settings) as url:
        yield url


@pytest.fixture
def client(virtual_avatar: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        yield c


def wait_trajectory(client: httpx.Client, traj_id: str, timeout_s: float = 30) -> dict[str, Any]:
    """Poll a trajectory until it is no longer running; return its last status."""
    deadline = time.monotonic() + timeout_s
    while True:
        status: dict[str, Any] = client.get(f"/arm/trajectories/{traj_id}").json()
        if status["state"] != "running":
            return status
        if time.monotonic() > deadline:
            raise AssertionError(f"trajectory {traj_id} still running: {status}")
        time.sleep(0.02)
