"""Access control (server/auth.py): commands need the token when the server has one (none: 401,
wrong: 403, right: through), over REST and the trajectory WebSocket (close 4401 / 4403);
reading, the kinematics and the emergency stop stay open; foreign browser origins are refused.
The refusal to listen beyond loopback without a token is in test_cli.py."""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from protocol.settings import Settings
from tests.server.conftest import Avatar, run_avatar

TOKEN = "s3cret-token"
RIGHT = {"Authorization": f"Bearer {TOKEN}"}
WRONG = {"Authorization": "Bearer s3cret-tokem"}


@pytest.fixture
def guarded(fast_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(fast_settings, token=TOKEN) as url:
        yield url


# every command that moves the arm or changes the scene, with a body that would be valid
COMMANDS: list[tuple[str, str, Any]] = [
    ("PUT", "/joints/wrist", {"position_rad": 0.2}),
    ("PUT", "/joints/wrist/torque", {"enabled": True}),
    ("POST", "/arm/pose", {"hand_m": [0.25, 0.1], "alpha_rad": 0.0, "duration_s": 0.5}),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [
        {"t_s": 0.5, "joints_rad": {"shoulder": -0.6, "elbow": 2.2, "wrist": 0.3}}]}),
    ("DELETE", "/arm/trajectories/nope", None),
    ("PUT", "/scene", {}),
    ("DELETE", "/scene", None),
    ("POST", "/scene/start", None),
    ("DELETE", "/stop", None),
]


@pytest.mark.parametrize(("method", "path", "body"), COMMANDS,
                         ids=[f"{m} {p}" for m, p, _ in COMMANDS])
def test_each_command_needs_the_right_token(guarded: Avatar, method: str, path: str,
                                            body: Any) -> None:
    with httpx.Client(base_url=guarded + "/v1", timeout=10) as c:
        r = c.request(method, path, json=body)
        assert r.status_code == 401, r.text
        assert r.headers["www-authenticate"].startswith("Bearer")
        assert r.json()["message"] == "Authorization: a bearer token is required for commands"
        r = c.request(method, path, json=body, headers=WRONG)
        assert r.status_code == 403, r.text
        assert r.json()["message"] == "Authorization: the bearer token is wrong"
        r = c.request(method, path, json=body, headers=RIGHT)
        # through the guard: the route's own answer (404 for an unknown trajectory, 409 for a
        # scene start without a scene, 422 for an empty scenario ...), never 401/403
        assert r.status_code not in (401, 403), r.text
        assert r.status_code < 500, r.text


def test_reads_kinematics_and_the_emergency_stop_stay_open(guarded: Avatar) -> None:
    with httpx.Client(base_url=guarded + "/v1", timeout=10) as c:
        for path in ("/health", "/robot", "/joints", "/joints/elbow", "/arm", "/events",
                     "/arm/trajectories"):
            assert c.get(path).status_code == 200, path
        assert c.post("/arm/fk", json={"joints_rad": {"shoulder": 0, "elbow": 1.5,
                                                      "wrist": 0}}).status_code == 200
        assert c.post("/arm/ik", json={"hand_m": [0.25, 0.1], "alpha_rad": 0}).status_code \
            == 200
        # anyone who sees the arm can stop it; releasing the stop needs the token
        r = c.post("/stop")
        assert r.status_code == 200 and r.json()["estopped"] is True
        assert c.delete("/stop").status_code == 401
        assert c.get("/health").json()["estopped"] is True
        assert c.delete("/stop", headers=RIGHT).json()["estopped"] is False


def closed_with(url: str, **kwargs: Any) -> tuple[int, str]:
    """Open a WebSocket, send a start frame, and return the close code and reason."""
    with connect(url, **kwargs) as ws:
        try:
            ws.send(json.dumps({"type": "start", "space": "hand"}))
            while True:
                ws.recv(timeout=5)
        except ConnectionClosed as closed:
            assert closed.rcvd is not None
            return closed.rcvd.code, closed.rcvd.reason
    raise AssertionError("not closed")


def test_the_trajectory_stream_needs_the_right_token(guarded: Avatar) -> None:
    ws = guarded.replace("http://", "ws://") + "/v1/ws"
    assert closed_with(ws + "/trajectory") == (4401, "a bearer token is required for commands")
    assert closed_with(ws + "/trajectory?token=nope") == (4403, "the bearer token is wrong")
    assert closed_with(ws + "/trajectory", additional_headers=WRONG) == \
        (4403, "the bearer token is wrong")
    for kwargs, url in (({"additional_headers": RIGHT}, ws + "/trajectory"),
                        ({}, ws + f"/trajectory?token={TOKEN}")):
        with connect(url, **kwargs) as stream:
            stream.send(json.dumps({"type": "start", "space": "hand"}))
            assert json.loads(stream.recv(timeout=5))["type"] == "ack"
            stream.send(json.dumps({"type": "end"}))
    with connect(ws + "/telemetry") as telemetry:  # reading: open
        assert json.loads(telemetry.recv(timeout=5))["type"] == "telemetry"


def test_foreign_origins_are_refused_the_pages_own_is_not(virtual_avatar: Avatar) -> None:
    """Without a token too: a page elsewhere cannot drive the arm through the browser."""
    host = virtual_avatar.removeprefix("http://")
    own, foreign = {"Origin": virtual_avatar}, {"Origin": "https://evil.example"}
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        r = c.post("/scene/start", headers=foreign)
        assert r.status_code == 403 and r.json()["detail"][0]["field"] == "Origin"
        assert c.post("/scene/start", headers=own).status_code == 409  # no scene: through
        assert c.get("/health", headers=foreign).status_code == 200
        # no CORS grant by default: the browser will not hand the answer to the foreign page
        assert "access-control-allow-origin" not in c.get("/health", headers=foreign).headers
    ws = f"ws://{host}/v1/ws"
    code, reason = closed_with(ws + "/telemetry", origin="https://evil.example")
    assert code == 4403 and "https://evil.example" in reason
    with connect(ws + "/telemetry", origin=virtual_avatar) as telemetry:
        assert json.loads(telemetry.recv(timeout=5))["type"] == "telemetry"


def test_extra_origins_come_from_the_settings(fast_settings: Settings) -> None:
    other = "http://localhost:5173"
    settings = fast_settings.model_copy(update={"server": fast_settings.server.model_copy(
        update={"cors_origins": [other]})})
    with run_avatar(settings) as url, httpx.Client(base_url=url + "/v1", timeout=10) as c:
        pre = c.options("/joints/wrist", headers={"Origin": other,
                                                  "Access-Control-Request-Method": "PUT"})
        assert pre.status_code == 200 and pre.headers["access-control-allow-origin"] == other
        assert c.put("/joints/wrist", json={"position_rad": 0.2},
                     headers={"Origin": other}).status_code == 202
