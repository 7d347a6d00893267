"""The virtual scene: the scenario's opponent, its contact events, and the camera."""

from __future__ import annotations

import struct
import zlib
from typing import Annotated

import numpy as np
from fastapi import APIRouter, Query, Response

from protocol.messages import (
    ContactEvent,
    ContactKind,
    ErrorBody,
    PuppetPose,
    PuppetStatus,
    SceneStatus,
)
from protocol.scenario import Scenario
from server.api.deps import ControllerDep, SettingsDep, on_loop
from server.control.render import RENDER_TIMEOUT_S

router = APIRouter(tags=["scene"])

SCENE_ERRORS: dict[int | str, dict[str, object]] = {
    409: {"model": ErrorBody, "description": "a trajectory runs on the scene's clock, or no "
          "scene is loaded"},
    422: {"model": ErrorBody, "description": "the scenario fails validation: the field and "
          "the reason"},
    503: {"model": ErrorBody, "description": "no virtual scene (robot mode)"},
}


@router.put("/scene", response_model=SceneStatus, responses=SCENE_ERRORS)
async def put_scene(scenario: Scenario, controller: ControllerDep, settings: SettingsDep,
                    start: Annotated[bool, Query(description="start the scene clock now")]
                    = False,
                    observe_only: Annotated[bool | None, Query(
                        description="withhold the script: every route gives the present "
                        "state only, as a sensor sees it (default: avatar.observe_only of "
                        "the settings)")] = None,
                    puppet: Annotated[bool, Query(
                        description="a person moves the blade (PUT /v1/scene/puppet), not "
                        "its script; implies observe_only")] = False) -> SceneStatus:
    """Load a scenario (the brain's schema, ``protocol.scenario.Scenario``): the opponent's body,
    blade and the obstacles become PyBullet bodies, posed at scene time 0. The clock starts
    with a trajectory that has ``start_with_scene``, with ``POST /v1/scene/start``, or at once
    with ``?start=true``. The scenario's ``limb``, ``start``, ``speeds`` and ``lattice`` are
    the brain's business: the Avatar's limb is the one of its settings.

    With ``?observe_only=true`` the opponent's script (keyframes, arcs, windows,
    ``after_parry``, and the scenario's name) is never given back: the scene's status and the
    telemetry carry only where the body and the blade are now, through the scenario's
    ``observation`` noise.

    With ``?puppet=true`` the blade is a person's puppet (the live page's "play the
    opponent"): it is out of P until ``PUT /v1/scene/puppet`` poses it, and its script is
    not used; the scene is withheld as with ``observe_only``."""
    withhold = settings.avatar.observe_only if observe_only is None else observe_only
    status = await on_loop(controller.load_scene(scenario, observe_only=withhold,
                                                 puppet=puppet), "scene")
    if start:
        status = controller.start_scene()
    return status


@router.get("/scene", response_model=SceneStatus, responses=SCENE_ERRORS)
async def get_scene(controller: ControllerDep) -> SceneStatus:
    """The scene now: clock, parry time, where the body and blade are."""
    return controller.scene_status()


@router.delete("/scene", response_model=SceneStatus, responses=SCENE_ERRORS)
async def delete_scene(controller: ControllerDep) -> SceneStatus:
    """Remove the scene's bodies."""
    return await on_loop(controller.load_scene(None), "scene")


@router.post("/scene/start", response_model=SceneStatus, responses=SCENE_ERRORS)
async def start_scene(controller: ControllerDep) -> SceneStatus:
    """Start (or restart) the scene clock at t = 0 now."""
    return controller.start_scene()


PUPPET_ERRORS: dict[int | str, dict[str, object]] = {
    409: {"model": ErrorBody, "description": "the scene is not a puppet scene"},
    422: {"model": ErrorBody, "description": "the pose is refused: out of reach, the wrong "
          "number of points, or not the blade's length (the field and the reason)"},
    503: {"model": ErrorBody, "description": "no virtual scene (robot mode)"},
}


@router.put("/scene/puppet", response_model=PuppetStatus, responses=PUPPET_ERRORS)
async def pose_puppet(pose: PuppetPose, controller: ControllerDep) -> PuppetStatus:
    """Where a person puts the puppet blade (a scene loaded with ``?puppet=true``): the
    Avatar moves the blade there as a rigid body, no point of it faster than
    ``protocol.messages.PUPPET_SPEED_M_S`` (2 m/s), and PyBullet judges its contacts like
    any opponent's. Null takes it out of P; a parried blade stays out until a null pose ends
    its pass. A pose stamped ``t_s`` (the sender's clock) is played on that clock, 0.1 s
    behind it (``PUPPET_DELAY_S``: a jitter buffer); a stamp must increase (422 ``t_s``)."""
    return controller.pose_puppet(None if pose.blade_m is None else list(pose.blade_m),
                                  pose.t_s)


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
                       429: {"model": ErrorBody, "description": "a frame is being drawn, or "
                             "the last began less than 0.2 s ago"},
                       503: {"model": ErrorBody, "description": "no camera (robot mode)"}})
async def render(controller: ControllerDep,
                 width: Annotated[int, Query(ge=16, le=1920)] = 640,
                 height: Annotated[int, Query(ge=16, le=1080)] = 480) -> Response:
    """A camera image of the virtual scene, seen from the side of the plane P; drawn off the
    control loop from a snapshot, at most 1280 × 720 pixels and 5 frames a second (429)."""
    image = await on_loop(controller.render(width, height), "render", RENDER_TIMEOUT_S)
    return Response(png(image), media_type="image/png")
