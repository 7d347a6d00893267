"""The Avatar's own camera during a run (Figure 6A of the run, issue 14 item 5).

While :func:`brain.run.execute` streams a chain, a :class:`CameraGrabber` thread asks the
Avatar for ``GET /v1/render.png`` at the planned instants of the parry and of the hit, on the
scene clock. The scene's t = 0 is the client's estimate of it (the acknowledgement of the
stream's ``start`` frame, as for the footwork, :mod:`brain.run`); the Avatar draws a frame
from a snapshot of its state taken when the request arrives (``server/control/render.py``),
so the frame shows the scene between the request's departure and its answer: both scene
times are recorded (:class:`CameraFrame`). The Avatar draws one frame at a time, at most one
every 0.2 s; a 429 is retried after 0.2 s (a parry and a hit closer than that give a later
second frame, and its recorded times say so). Its first frame starts the renderer (seconds):
:meth:`CameraGrabber.warm_up` asks for one before the run.

:func:`camera_figure` writes ``run-camera.png``: the Avatar's frames (top) above the planned
poses at the same instants (bottom, drawn with :mod:`brain.plots`), and ``run-camera.json``
(each frame's instant, its source URL, its decoded size and the PNG file it was saved as).
"""

from __future__ import annotations

import hashlib
import io
import json
import struct
import threading
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from brain.client import AvatarClient, AvatarError

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
RENDER_RETRY_S = 0.2
"""Wait before asking again after a 429, s: the Avatar's minimum interval between frames."""
RENDER_TRIES = 10
"""Attempts per frame before giving up (2 s of 429s)."""
CAMERA_SIZE = (640, 360)
"""Width, height of the frames asked for, px (within the Avatar's 1280 × 720)."""


@dataclass
class CameraFrame:
    """One camera image of the run.

    Attributes:
        name: "parry" or "hit".
        planned_t_s: the planned scene time of the moment, s.
        requested_t_s: scene time (client's estimate) when the request that succeeded left, s.
        answered_t_s: scene time (client's estimate) when its answer arrived, s.
        url: the request's URL.
        width, height: the decoded PNG's size, px.
        tries: requests sent (1 + the 429s).
        file: where the PNG was saved (set by :func:`camera_figure`).
        sha256: the PNG's digest (what was saved is what the Avatar sent).
    """

    name: str
    planned_t_s: float
    requested_t_s: float
    answered_t_s: float
    url: str
    width: int
    height: int
    tries: int
    file: str = ""
    sha256: str = ""


def png_size(data: bytes) -> tuple[int, int]:
    """``(width, height)`` px from a PNG's IHDR chunk; ValueError when it is not a PNG."""
    if not data.startswith(PNG_SIGNATURE) or data[12:16] != b"IHDR":
        raise ValueError("/render.png: the answer is not a PNG")
    width, height = struct.unpack(">II", data[16:24])
    return int(width), int(height)


def decode_png(data: bytes) -> np.ndarray:
    """An RGB(A) image array ``(height, width, channels)`` from PNG bytes (matplotlib's
    reader); ValueError when they are not a PNG."""
    import matplotlib.image as mpimg

    png_size(data)
    return np.asarray(mpimg.imread(io.BytesIO(data), format="png"))


class CameraGrabber(threading.Thread):
    """Grabs the Avatar's camera at scene instants, on a client of its own.

    Args:
        client: the run's client (its URL and token are reused).
        moments: ``(name, scene time s)`` pairs, in any order.
        size: ``(width, height)`` of the frames, px.
    """

    def __init__(self, client: AvatarClient, moments: list[tuple[str, float]],
                 size: tuple[int, int] = CAMERA_SIZE) -> None:
        super().__init__(name="camera", daemon=True)
        self.client = AvatarClient(client.base_url, token=client.token)
        self.moments = sorted(moments, key=lambda m: m[1])
        self.size = size
        self.t0: float | None = None
        self.started = threading.Event()
        self.cancel = threading.Event()
        self.frames: list[tuple[CameraFrame, bytes]] = []
        self.error: str | None = None

    def start_clock(self, t0: float) -> None:
        """The scene's t = 0 as ``time.monotonic()`` (the stream's ``on_start``)."""
        self.t0 = t0
        self.started.set()

    def warm_up(self) -> None:
        """One small frame before the run, after the scene is uploaded: the Avatar's renderer
        starts its process and builds the scene on its first frame (seconds), and a frame
        asked for during the run must come at once. Then the 0.2 s the next frame waits."""
        for attempt in range(1, RENDER_TRIES + 1):
            try:
                self.client._request("GET", "/render.png", params={"width": 64, "height": 36})
                break
            except AvatarError as err:
                if err.status != 429 or attempt == RENDER_TRIES:
                    raise
                time.sleep(RENDER_RETRY_S)
        time.sleep(RENDER_RETRY_S)

    def _grab(self, name: str, planned: float) -> tuple[CameraFrame, bytes]:
        assert self.t0 is not None
        w, h = self.size
        params = {"width": w, "height": h}
        for attempt in range(1, RENDER_TRIES + 1):
            sent = time.monotonic() - self.t0
            try:
                data = self.client._request("GET", "/render.png", params=params)
            except AvatarError as err:
                if err.status == 429 and attempt < RENDER_TRIES:
                    time.sleep(RENDER_RETRY_S)
                    continue
                raise
            answered = time.monotonic() - self.t0
            if not isinstance(data, bytes):
                raise AvatarError(None, "/render.png: the answer is not an image")
            # the size from the PNG's header: decoding (matplotlib's import, the first
            # time) would delay the next frame; camera_figure decodes them
            width, height = png_size(data)
            url = f"{self.client.base_url}/v1/render.png?width={w}&height={h}"
            return CameraFrame(name, planned, sent, answered, url, width, height,
                               attempt), data
        raise AssertionError("unreachable")  # the loop returns or raises

    def run(self) -> None:
        try:
            while not self.started.wait(0.05):
                if self.cancel.is_set():
                    return
            assert self.t0 is not None
            for name, planned in self.moments:
                wait = self.t0 + planned - time.monotonic()
                if wait > 0 and self.cancel.wait(wait):
                    return
                self.frames.append(self._grab(name, planned))
        except (AvatarError, ValueError) as err:
            self.error = str(err)
        finally:
            self.client.close()


def camera_figure(grabbed: list[tuple[CameraFrame, bytes]], planned_scenes: list[Any],
                  planned_joints: np.ndarray, limb: Any, out: Path, title: str = ""
                  ) -> list[Path]:
    """Write each frame's PNG as the Avatar sent it, ``run-camera.png`` (the frames above the
    planned poses at the same instants) and ``run-camera.json``; returns the paths.

    Args:
        grabbed: the grabber's frames with their PNG bytes.
        planned_scenes: the scene (:class:`protocol.scenario.SceneState`) at each frame's
            planned instant, in the same order.
        planned_joints: ``(len(grabbed), 3)`` planned (φ, θ, α) at those instants, rad.
        limb: the subject's limb model.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from brain import plots

    out.mkdir(parents=True, exist_ok=True)
    paths: list[Path] = []
    n = len(grabbed)
    fig, axes = plt.subplots(2, n, figsize=(4.6 * n, 7.2), squeeze=False)
    ring = np.linspace(0, 2 * np.pi, 256)
    reach = limb.reach_max + limb.foil
    for i, ((frame, data), scene, q) in enumerate(zip(grabbed, planned_scenes, planned_joints,
                                                      strict=True)):
        png = out / f"run-camera-{frame.name}.png"
        png.write_bytes(data)
        frame.file = png.name
        frame.sha256 = hashlib.sha256(data).hexdigest()
        paths.append(png)
        top, bottom = axes[0, i], axes[1, i]
        image = decode_png(data)
        if image.shape[:2] != (frame.height, frame.width):
            raise ValueError(f"{png.name}: decoded {image.shape[1]}×{image.shape[0]}, its header "
                             f"says {frame.width}×{frame.height}")
        top.imshow(image)
        top.set_title(f"Avatar camera, {frame.name}: scene t ≈ {frame.requested_t_s:.3f}–"
                      f"{frame.answered_t_s:.3f} s", fontsize=9)
        top.axis("off")
        bottom.plot(reach * np.cos(ring), reach * np.sin(ring), ":", color="grey", lw=0.8)
        plots.draw_scene(bottom, scene)
        plots.draw_limb(bottom, limb, q)
        bottom.set_xlim(-0.35, 1.0)
        bottom.set_ylim(-0.75, 0.75)
        bottom.set_aspect("equal")
        bottom.set_title(f"planned, {frame.name}: t = {frame.planned_t_s:.3f} s", fontsize=9)
        bottom.set_xlabel("x1 (m)")
        bottom.set_ylabel("x2 (m)")
    fig.suptitle(title or "the run, from the Avatar's camera (top) and as planned (bottom)")
    fig_path = out / "run-camera.png"
    fig.savefig(fig_path, dpi=100, bbox_inches="tight")
    plt.close(fig)
    side = out / "run-camera.json"
    side.write_text(json.dumps({"figure": fig_path.name,
                                "frames": [asdict(f) for f, _ in grabbed]}, indent=2))
    return [fig_path, side, *paths]
