"""``GET /``: the live page — the plane P drawn from telemetry (limb, foil, the opponent's body
and blade), joint readouts, the event log, sliders for low-level joint moves within limits and
an emergency-stop button. Plain HTML and JavaScript in ``server/static``: no build step."""

from __future__ import annotations

from pathlib import Path

from fastapi import APIRouter
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

STATIC_DIR = Path(__file__).resolve().parents[1] / "static"

router = APIRouter(tags=["page"])


@router.get("/", include_in_schema=False)
async def page() -> FileResponse:
    return FileResponse(STATIC_DIR / "index.html", media_type="text/html")


def static_files() -> StaticFiles:
    """The page's script and style sheet, mounted at ``/static``."""
    return StaticFiles(directory=STATIC_DIR)
