"""The bearer token: commands need it when the server has one; reading does not."""

from __future__ import annotations

import json
from collections.abc import Iterator

import httpx
import pytest
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from protocol.settings import Settings
from tests.server.conftest import Avatar, run_avatar

TOKEN = "s3cret-token"


@pytest.fixture
def guarded(fast_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(fast_settings, token=TOKEN) as url:
        yield url


def test_commands_need_the_token_reads_do_not(guarded: Avatar) -> None:
    with httpx.Client(base_url=guarded + "/v1") as c:
        assert c.get("/health").status_code == 200
        assert c.get("/joints").status_code == 200
        r = c.put("/joints/wrist", json={"position_rad": 0.0})
        assert r.status_code == 401 and r.headers["www-authenticate"].startswith("Bearer")
        assert r.json()["message"] == "Authorization: a bearer token is required for commands"
        r = c.post("/stop", headers={"Authorization": "Bearer nope"})
        assert r.status_code == 401 and "wrong" in r.json()["message"]
        assert c.get("/health").json()["estopped"] is False
        ok = {"Authorization": f"Bearer {TOKEN}"}
        assert c.put("/joints/wrist", json={"position_rad": 0.0}, headers=ok).status_code == 202


def test_the_trajectory_stream_needs_the_token(guarded: Avatar) -> None:
    ws = guarded.replace("http://", "ws://") + "/v1/ws"
    with pytest.raises(InvalidStatus) as refused:
        with connect(ws + "/trajectory"):
            pass
    assert refused.value.response.status_code == 403
    for kwargs, url in (({"additional_headers": {"Authorization": f"Bearer {TOKEN}"}},
                         ws + "/trajectory"), ({}, ws + f"/trajectory?token={TOKEN}")):
        with connect(url, **kwargs) as stream:  # type: ignore[arg-type]
            stream.send(json.dumps({"type": "start", "space": "hand"}))
            assert json.loads(stream.recv(timeout=5))["type"] == "ack"
            stream.send(json.dumps({"type": "end"}))
    with connect(ws + "/telemetry") as telemetry:  # reading: open
        assert json.loads(telemetry.recv(timeout=5))["type"] == "telemetry"
