"""What one client can make the server hold (server/limits.py): body size, trajectory points,
scenario objects, WebSocket message size and rate; each refusal a 4xx or a close code with a
reason."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from protocol.messages import MAX_TRAJECTORY_POINTS
from protocol.scenario import MAX_KEYFRAMES, MAX_OBSTACLES
from protocol.settings import Settings
from tests.server.conftest import Avatar, run_avatar, wait_trajectory
from tests.server.test_scene import scenario

Q0 = {"shoulder": -0.6, "elbow": 2.2, "wrist": 0.3}


def joint_points(n: int) -> list[dict[str, object]]:
    return [{"t_s": 0.5 + 0.01 * k, "joints_rad": Q0} for k in range(n)]


def test_a_body_over_the_limit_is_413_naming_it(client: httpx.Client) -> None:
    limit = 2 * 1024 * 1024
    big = b'{"space": "joint", "points": [' + b" " * limit + b"]}"
    r = client.post("/arm/trajectories", content=big,
                    headers={"content-type": "application/json"})
    assert r.status_code == 413
    assert r.json()["message"] == (f"body: a body of {len(big)} bytes is over the limit of "
                                   f"2 MiB ({limit} bytes)")

    def chunks() -> Iterator[bytes]:  # no Content-Length: counted as it comes
        yield b'{"space": "joint", "points": ['
        for _ in range(64):
            yield b" " * 65536

    r = client.post("/arm/trajectories", content=chunks(),
                    headers={"content-type": "application/json"})
    assert r.status_code == 413 and "over the limit of 2 MiB" in r.json()["message"]
    assert client.get("/health").status_code == 200


def test_the_largest_trajectory_fits_the_body_limit_one_more_point_is_422(
        client: httpx.Client) -> None:
    points = joint_points(MAX_TRAJECTORY_POINTS + 1)
    body = json.dumps({"space": "joint", "points": points}).encode()
    assert len(body) < 2 * 1024 * 1024  # the limits agree: the schema's bound answers first
    r = client.post("/arm/trajectories", content=body,
                    headers={"content-type": "application/json"})
    assert r.status_code == 422
    assert r.json()["detail"][0]["field"] == "points"
    assert str(MAX_TRAJECTORY_POINTS) in r.json()["message"]


def test_scenario_objects_and_keyframes_are_bounded(client: httpx.Client) -> None:
    obstacles = [{"shape": "point", "points_m": [[0.5, 0.1 * i]]}
                 for i in range(MAX_OBSTACLES + 1)]
    r = client.put("/scene", json=scenario(obstacles=obstacles))
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["field"] == "objects.obstacles"
    assert str(MAX_OBSTACLES) in r.json()["message"]
    frames = [{"t_s": 0.001 * k, "offset_m": [0.0, 0.0]} for k in range(MAX_KEYFRAMES + 1)]
    body = {"x_m": [0.5, 0.7], "y_m": [-1.0, 0.5], "motion": {"frames": frames}}
    r = client.put("/scene", json=scenario(body=body))
    assert r.status_code == 422, r.text
    assert str(MAX_KEYFRAMES) in r.json()["message"], r.text


def close_of(ws: ClientConnection) -> tuple[int, str]:
    try:
        while True:
            ws.recv(timeout=5)
    except ConnectionClosed as closed:
        assert closed.rcvd is not None
        return closed.rcvd.code, closed.rcvd.reason


def test_a_websocket_message_too_big_closes_1009(virtual_avatar: Avatar) -> None:
    ws = virtual_avatar.replace("http://", "ws://") + "/v1/ws"
    for path in ("/trajectory", "/telemetry"):
        with connect(ws + path) as stream:
            stream.send(json.dumps({"type": "keepalive", "pad": "x" * 70_000}))
            assert close_of(stream) == (1009, "a message of 70032 bytes is over the limit of "
                                        "65536 bytes")


@pytest.fixture
def slow_limit(fast_settings: Settings) -> Iterator[Avatar]:
    server = fast_settings.server.model_copy(update={"ws_max_frames_per_s": 20.0})
    with run_avatar(fast_settings.model_copy(update={"server": server})) as url:
        yield url


def test_too_many_websocket_messages_close_1008_and_halt_the_stream(
        slow_limit: Avatar) -> None:
    ws = slow_limit.replace("http://", "ws://") + "/v1/ws/trajectory"
    with connect(ws) as stream, httpx.Client(base_url=slow_limit + "/v1") as c:
        stream.send(json.dumps({"type": "start", "space": "joint"}))
        traj = json.loads(stream.recv(timeout=5))["trajectory_id"]
        # within the rate: 10 frames at 10 per second, all acknowledged
        for k in range(10):
            stream.send(json.dumps({"t_s": 1.0 + 0.1 * k, "joints_rad": Q0}))
            assert json.loads(stream.recv(timeout=5))["type"] == "ack"
            time.sleep(0.1)
        # then a burst of 100 without waiting
        for _ in range(100):
            try:
                stream.send(json.dumps({"type": "keepalive"}))
            except ConnectionClosed:
                break
        assert close_of(stream) == (1008, "more than 20 messages per second")
        status = wait_trajectory(c, traj, timeout_s=5)
        assert status["state"] == "aborted"
