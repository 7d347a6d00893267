"""``GET /v1/render.png`` off the control loop (issue 18 item 4): drawn by a renderer process
from a snapshot of the state, its size bounded and its rate limited."""

from __future__ import annotations

import time
from typing import Any

import httpx
import pytest

from tests.server.conftest import Avatar


def test_render_does_not_run_on_the_control_loop(virtual_avatar: Avatar,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    """Nothing is submitted to the loop for a frame (on main the frame was drawn there)."""
    controller = virtual_avatar.controller()

    def refuse(fn: Any) -> Any:
        raise AssertionError("render went through the control loop")

    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=60) as c:
        monkeypatch.setattr(controller, "call", refuse)
        if hasattr(controller, "loop"):  # the loop's own entry too, where there is one
            monkeypatch.setattr(controller.loop, "call", refuse)
        r = c.get("/render.png", params={"width": 160, "height": 120})
        assert r.status_code == 200, r.text
        assert r.content[:8] == b"\x89PNG\r\n\x1a\n"


def test_render_is_bounded_in_size_and_rate(virtual_avatar: Avatar) -> None:
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=60) as c:
        r = c.get("/render.png", params={"width": 1281, "height": 720})
        assert r.status_code == 422 and r.json()["detail"][0]["field"] == "width"
        assert "1280 × 720" in r.json()["message"]
        first = c.get("/render.png", params={"width": 64, "height": 48})
        assert first.status_code == 200, first.text
        # at once again: too soon (a frame every 0.2 s at most)
        r = c.get("/render.png", params={"width": 64, "height": 48})
        assert r.status_code == 429 and r.json()["detail"][0]["field"] == "render"
        time.sleep(0.25)
        assert c.get("/render.png", params={"width": 64, "height": 48}).status_code == 200


def test_render_shows_the_state_of_the_snapshot(client: httpx.Client) -> None:
    """The renderer's own world is posed from the snapshot: a moved arm looks different."""
    before = client.get("/render.png", params={"width": 160, "height": 120}).content
    r = client.put("/joints/shoulder", json={"position_rad": 1.2})
    assert r.status_code == 202
    deadline = time.monotonic() + 10
    while client.get("/joints/shoulder").json()["moving"]:
        assert time.monotonic() < deadline
        time.sleep(0.02)
    time.sleep(0.25)
    after = client.get("/render.png", params={"width": 160, "height": 120})
    assert after.status_code == 200 and after.content != before
