"""The virtual scene: contact events and the camera (the scenario's opponent comes with the
scene work)."""

from __future__ import annotations

import asyncio
import struct
import zlib
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response

from protocol.messages import ContactEvent, ContactKind, ErrorBody
from server.api.deps import ControllerDep
from server.backends.base import Backend
from server.errors import Unavailable

router = APIRouter(tags=["scene"])


@router.get("/events", response_model=list[ContactEvent])
async def events(controller: ControllerDep,
                 since: Annotated[int, Query(ge=0, description="only events with a larger seq")]
                 = 0,
                 kind: ContactKind | None = None) -> list[ContactEvent]:
    """Contact events, oldest first: one per contact episode, timestamped on the scene clock."""
    return controller.event_list(since, kind)


def png(rgb: np.ndarray) -> bytes:
    """A PNG file of an ``(h, w, 3)`` uint8 image (no imaging library needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[row].tobytes() for row in range(h))

    def chunk(kind: bytes, data: bytes) -> bytes:
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    header = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", header) + chunk(b"IDAT", zlib.compress(raw, 6))
            + chunk(b"IEND", b""))


@router.get("/render.png", response_class=Response,
            responses={200: {"content": {"image/png": {}}},
                       503: {"model": ErrorBody, "description": "no camera (robot mode)"}})
async def render(controller: ControllerDep,
                 width: Annotated[int, Query(ge=16, le=1920)] = 640,
                 height: Annotated[int, Query(ge=16, le=1080)] = 480) -> Response:
    """A camera image of the virtual scene, seen from the side of the plane P."""

    def shoot(backend: Backend) -> np.ndarray:
        host = backend.scene_host()
        if host is None:
            raise Unavailable("render", "there is no virtual scene in this mode")
        return host.render(width, height)

    image = await asyncio.wrap_future(controller.call(shoot))
    return Response(png(image), media_type="image/png")
