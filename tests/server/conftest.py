"""Fixtures of the server tests: a real uvicorn serving the Avatar on an ephemeral port, in a
background thread; a Dynamixel bus emulated on a pseudo-terminal."""

from __future__ import annotations

import asyncio
import contextlib
import functools
import gc
import json
import threading
import time
import tomllib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

import httpx
import pytest
import uvicorn
from fastapi import FastAPI
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from protocol.settings import Settings, parse_settings
from server.backends import Backend, create_backend
from server.backends.dynamixel import DynamixelBackend
from server.backends.dynamixel.bus import DynamixelBus
from server.backends.dynamixel.control_tables import control_table, rad_to_ticks
from server.controller import Controller
from server.main import create_app, uvicorn_options
from tests.conftest import CONFIG, with_avatar
from tests.server.dxl_emulator import DxlBusEmulator

# Short enough for quick fault tests, long enough for a loaded two-core machine.
TEST_TIMEOUT_MS = 25.0


def dxl_settings_for(protocol: float, port: str = "/dev/null", **bus: Any) -> Settings:
    """poppy-torso.toml on the given port; on protocol 2.0 every servo an XM430-W350."""
    data = tomllib.loads((CONFIG / "poppy-torso.toml").read_text(encoding="utf-8"))
    data["bus"].update(port=port, protocol=protocol, timeout_ms=TEST_TIMEOUT_MS, retries=1)
    data["bus"].update(bus)
    # the loop a thread of this process: the tests' backends may be closures, and they reach
    # into the controller (tests/server/test_control_process.py runs their bodies over the
    # control process, and tests/server/test_cli.py the file as shipped)
    data["avatar"]["control_process"] = False
    # no wheeled base unless a test adds one (tests/server/test_base_pioneer.py)
    data.pop("base", None)
    if protocol == 2.0:
        for joint in data["joints"].values():
            joint["servo"]["model"] = "XM430-W350"
    return parse_settings(data, "poppy-torso.toml (test)")


def emulator_for(settings: Settings) -> DxlBusEmulator:
    """An emulator with the settings' servos, each at its joint's home position.

    The emulator is a thread of this test process, and servos answer in their own time. A full
    collection of this process's heap holds the GIL for 20–86 ms (measured with a
    ``gc.callbacks`` probe, the file ``tests/server/test_control_process.py`` run alone), past
    the bus's timeout of 2 × 25 ms: the servo "did not answer", its joint faulted, and a
    command right after got 503 (three runs in seven). So what the process holds now is
    collected once and frozen (:func:`gc.freeze`): later collections scan only what came
    since."""
    gc.collect()
    gc.freeze()
    assert settings.bus is not None
    servos, ticks = {}, {}
    for (_, j), home in zip(settings.joints.items(), settings.home(), strict=True):
        assert j.servo is not None
        servos[j.servo.id] = j.servo.model
        ticks[j.servo.id] = rad_to_ticks(home, control_table(j.servo.model),
                                         j.servo.zero_offset_rad, j.servo.direction)
    return DxlBusEmulator(settings.bus.protocol, servos, ticks)


@pytest.fixture(params=[1.0, 2.0], ids=["protocol1", "protocol2"])
def dxl_protocol(request: pytest.FixtureRequest) -> float:
    """Protocol 1.0: MX-28, MX-28, AX-12 as poppy-torso.toml; 2.0: three XM430-W350."""
    value: float = request.param
    return value


@pytest.fixture
def dxl_emulator(dxl_protocol: float) -> Iterator[DxlBusEmulator]:
    emu = emulator_for(dxl_settings_for(dxl_protocol))
    yield emu
    emu.close()


@pytest.fixture
def dxl_settings(dxl_protocol: float, dxl_emulator: DxlBusEmulator) -> Settings:
    return dxl_settings_for(dxl_protocol, dxl_emulator.port)


@pytest.fixture
def dxl_bus(dxl_settings: Settings) -> Iterator[DynamixelBus]:
    """An opened :class:`DynamixelBus` over the real SDK, talking to ``dxl_emulator``."""
    bus = DynamixelBus(dxl_settings, reconnect_interval_s=0.05)
    bus.open()
    yield bus
    bus.close()


class Avatar(str):
    """The base URL of a running Avatar (``http://127.0.0.1:PORT``), carrying its app so that a
    test can check the simulator itself (through ``app.state.controller.call``), and in robot
    mode the emulated bus it drives."""

    app: FastAPI
    emulator: DxlBusEmulator | None = None
    # the event loop uvicorn serves it on (a test may block it: tests/server/test_read_load.py)
    loop: asyncio.AbstractEventLoop

    def controller(self) -> Controller:
        controller: Controller = self.app.state.controller
        return controller

    @property
    def settings(self) -> Settings:
        settings: Settings = self.app.state.settings
        return settings

    def tolerance_rad(self, joint: str) -> float:
        """How close a joint comes to its goal: 2 mRad, or 1.5 ticks of its servo (an AX-12
        tick is 5.1 mrad)."""
        servo = getattr(self.settings.joints, joint).servo
        if self.settings.avatar.mode == "virtual" or servo is None:
            return 2e-3
        return max(2e-3, 1.5 * control_table(servo.model).rad_per_tick)


@contextmanager
def run_avatar(settings: Settings,
               backend_factory: Callable[[Settings], Backend] = create_backend,
               token: str | None = None) -> Iterator[Avatar]:
    """Serve ``create_app(settings)`` on 127.0.0.1 with an ephemeral port; yield its
    :class:`Avatar` (the base URL). No bearer token unless one is given, whatever the
    environment holds."""
    app = create_app(settings, backend_factory, token=token)
    config = uvicorn.Config(app, host="127.0.0.1", port=0, log_level="warning", lifespan="on",
                            **uvicorn_options(settings))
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
    avatar.loop = server.servers[0].get_loop()
    try:
        yield avatar
    finally:
        server.should_exit = True
        thread.join(timeout=20)


#: The backends the API tests run over: PyBullet, and the Dynamixel backend on the emulated bus
#: with either protocol (1.0: MX-28, MX-28, AX-12 as poppy-torso.toml; 2.0: 3 × XM430-W350).
BACKENDS = ("virtual", "dynamixel-1.0", "dynamixel-2.0")


@contextmanager
def run_robot_avatar(protocol: float, **avatar: Any) -> Iterator[Avatar]:
    """An Avatar in robot mode (poppy-torso.toml, real time) driving an emulated bus; the
    :class:`Avatar` carries the emulator."""
    with emulator_for(dxl_settings_for(protocol)) as emu:
        settings = with_avatar(dxl_settings_for(protocol, emu.port), **avatar)

        # a partial, not a closure: it crosses to the control process with
        # avatar.control_process = true (tests/server/test_control_process.py)
        factory = functools.partial(DynamixelBackend, reconnect_interval_s=0.05)
        with run_avatar(settings, factory) as url:
            url.emulator = emu
            yield url


@pytest.fixture(params=BACKENDS)
def avatar(request: pytest.FixtureRequest, virtual_settings: Settings) -> Iterator[Avatar]:
    """A real-time Avatar over each backend: virtual (config/virtual.toml) and robot mode on
    the emulated bus (poppy-torso.toml, the same home pose)."""
    kind: str = request.param
    if kind == "virtual":
        with run_avatar(virtual_settings) as url:
            yield url
    else:
        with run_robot_avatar(float(kind.removeprefix("dynamixel-"))) as url:
            yield url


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


def settle(client: httpx.Client, name: str, q: float, tolerance_rad: float,
           timeout_s: float = 1.0) -> float:
    """Poll a joint until it is within ``tolerance_rad`` of ``q`` (a servo trails its goal by
    a tick or two when its motion ends); return the last position read, in tolerance or not."""
    deadline = time.monotonic() + timeout_s
    while True:
        position: float = client.get(f"/joints/{name}").json()["position_rad"]
        if abs(position - q) < tolerance_rad or time.monotonic() > deadline:
            return position
        time.sleep(0.01)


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


@contextmanager
def telemetry(url: str, recv_timeout_s: float = 2.0) -> Iterator[list[dict[str, Any]]]:
    """The telemetry frames (JSON) of the Avatar at ``url`` received while the block runs.
    ``recv_timeout_s``: how long the reader waits for one frame before it gives up."""
    frames: list[dict[str, Any]] = []
    stop = threading.Event()
    with connect(url.replace("http://", "ws://") + "/v1/ws/telemetry") as ws:
        def collect() -> None:
            with contextlib.suppress(ConnectionClosed, TimeoutError):
                while not stop.is_set():
                    frames.append(json.loads(ws.recv(timeout=recv_timeout_s)))

        reader = threading.Thread(target=collect)
        reader.start()
        try:
            yield frames
        finally:
            stop.set()
            reader.join(timeout=5)
