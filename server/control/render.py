"""Camera images of the virtual scene, drawn off the control loop (issue 18 item 4).

``GET /v1/render.png`` used to render on the control thread: PyBullet holds the GIL while it
draws, so a 1920×1080 frame froze the loop for 370–525 ms. Now a snapshot of the state (the
joints as last read, the base's position, the scenario and its clock) is sent to a renderer
*process* of its own, started on the first request, with its own PyBullet world built from
the same settings; it poses that world from the snapshot and draws it. The control loop never
waits for it, and the GIL it holds is not the server's.

The size is bounded (``RENDER_MAX_PIXELS``, 1280 × 720) and the rate too: one frame at a time,
the next no sooner than ``RENDER_MIN_INTERVAL_S`` (0.2 s) after the last ended (both in
:mod:`server.control.errors`); a request beyond is refused (the API answers 422 and 429).
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import multiprocessing
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from protocol.settings import Settings
from server.control.errors import (
    RENDER_MAX_PIXELS,
    RENDER_MIN_INTERVAL_S,
    RenderRefused,
    RenderTooLarge,
)

log = logging.getLogger("avatar.render")

# How long a frame may take, the renderer's start included, s.
RENDER_TIMEOUT_S = 30.0


@dataclass(frozen=True)
class RenderRequest:
    """What the renderer draws: a snapshot of the state, taken under the loop's lock."""

    width: int
    height: int
    joints_rad: tuple[float, ...]
    base_x_m: float | None
    scenario_json: str | None
    scene_t_s: float | None
    parry_times_s: tuple[float, ...]


def _serve(conn: Connection, settings: Settings) -> None:
    """The renderer process: its own PyBullet world, posed from each request and drawn."""
    import pybullet

    from protocol.scenario import Scenario, scene_at
    from server.backends.virtual import VirtualBackend

    backend = VirtualBackend(settings)
    loaded: str | None = None
    scenario: Scenario | None = None
    try:
        while True:
            req = conn.recv()
            if req is None:
                return
            try:
                for i, q in enumerate(req.joints_rad):
                    pybullet.resetJointState(backend.body, i, q,
                                             physicsClientId=backend.client)
                if req.base_x_m is not None:
                    backend.set_base_x(req.base_x_m)
                if req.scenario_json != loaded:
                    if req.scenario_json is None:
                        backend.scene.clear()
                        scenario = None
                    else:
                        scenario = Scenario.model_validate_json(req.scenario_json)
                        backend.scene.load(scenario)
                    loaded = req.scenario_json
                if scenario is not None and req.scene_t_s is not None:
                    backend.scene.pose(scene_at(scenario, req.scene_t_s,
                                                list(req.parry_times_s)))
                conn.send(("ok", backend.scene.render(req.width, req.height)))
            except Exception as err:  # answer it; the renderer goes on
                conn.send(("error", repr(err)))
    finally:
        backend.close()


class Renderer:
    """The renderer process, seen from the server: admit (rate and size), then draw."""

    def __init__(self, settings: Settings) -> None:
        avatar = settings.avatar.model_copy(update={"gui": False})
        self._settings = settings.model_copy(update={"avatar": avatar})
        self._lock = threading.Lock()
        self._busy = False
        self._last_end = -math.inf
        self._proc: Any = None
        self._conn: Connection | None = None
        self._pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="render")

    def admit(self, width: int, height: int) -> None:
        """Refuse a frame too large or too soon (raises); else count it as started."""
        if width * height > RENDER_MAX_PIXELS:
            raise RenderTooLarge(width, height)
        with self._lock:
            wait = self._last_end + RENDER_MIN_INTERVAL_S - time.monotonic()
            if self._busy or wait > 0:
                raise RenderRefused(max(wait, RENDER_MIN_INTERVAL_S if self._busy else 0.0))
            self._busy = True

    def cancel_admission(self) -> None:
        """An admitted frame that will not be drawn (its request failed)."""
        with self._lock:
            self._busy = False
            self._last_end = time.monotonic()

    def draw(self, request: RenderRequest) -> concurrent.futures.Future[np.ndarray]:
        """Draw an admitted request on the renderer's thread (which waits for the process)."""
        return self._pool.submit(self._draw, request)

    def _draw(self, request: RenderRequest) -> np.ndarray:
        try:
            if self._proc is None or not self._proc.is_alive():
                self._start()
            assert self._conn is not None
            self._conn.send(request)
            if not self._conn.poll(RENDER_TIMEOUT_S):
                self._kill()
                raise RuntimeError(f"the renderer did not answer within {RENDER_TIMEOUT_S} s")
            kind, value = self._conn.recv()
            if kind != "ok":
                raise RuntimeError(f"the renderer failed: {value}")
            image: np.ndarray = value
            return image
        except (EOFError, OSError) as err:
            self._kill()
            raise RuntimeError(f"the renderer process died: {err!r}") from None
        finally:
            with self._lock:
                self._busy = False
                self._last_end = time.monotonic()

    def _start(self) -> None:
        ctx = multiprocessing.get_context("spawn")  # no fork of a threaded server
        parent, child = ctx.Pipe()
        self._proc = ctx.Process(target=_serve, args=(child, self._settings),
                                 name="avatar-render", daemon=True)
        self._proc.start()
        child.close()
        self._conn = parent

    def _kill(self) -> None:
        if self._proc is not None:
            self._proc.kill()
            self._proc.join(timeout=5)
        self._proc = None
        self._conn = None

    def close(self) -> None:
        """Stop the process (a None asks it to leave; then kill). Idempotent."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        if self._proc is not None and self._conn is not None:
            try:
                self._conn.send(None)
                self._proc.join(timeout=3)
            except (OSError, EOFError):
                pass
            if self._proc.is_alive():
                self._kill()
        self._proc = None
        self._conn = None
