"""What one client can make the server hold (server/limits.py): body size, trajectory points,
scenario objects, WebSocket message size and rate; each refusal a 4xx or a close code with a
reason."""

from __future__ import annotations

import base64
import contextlib
import json
import os
import socket
import struct
import time
from collections.abc import Iterator
from urllib.parse import urlsplit

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from protocol.messages import MAX_TRAJECTORY_POINTS
from protocol.scenario import MAX_KEYFRAMES, MAX_OBSTACLES
from protocol.settings import Settings
from server.limits import FEED_BYTES, SocketArrivals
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


def _ws_handshake(url: str, path: str) -> socket.socket:
    """A raw WebSocket connection (no client library: nothing answers or batches for us)."""
    parts = urlsplit(url)
    sock = socket.create_connection((parts.hostname, parts.port), timeout=10)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall((f"GET {path} HTTP/1.1\r\nHost: {parts.netloc}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    head = b""
    while b"\r\n\r\n" not in head:
        head += sock.recv(1)
    assert b" 101 " in head.split(b"\r\n")[0], head
    return sock


def _frames_until_eof(sock: socket.socket) -> list[tuple[int, bytes]]:
    """Every frame the server sends until it closes the connection, or is silent for 3 s:
    (opcode, payload)."""
    data = b""
    sock.settimeout(3)
    with contextlib.suppress(TimeoutError):
        while chunk := sock.recv(1 << 16):
            data += chunk
    frames, i = [], 0
    while i + 2 <= len(data):
        opcode, length, j = data[i] & 0x0F, data[i + 1] & 0x7F, i + 2
        if length == 126:
            length, j = struct.unpack("!H", data[j:j + 2])[0], j + 2
        elif length == 127:
            length, j = struct.unpack("!Q", data[j:j + 8])[0], j + 8
        frames.append((opcode, data[j:j + length]))
        i = j + length
    return frames


PING_FRAME = b"\x89\x80" + b"\x00" * 4  # a masked client ping, empty payload (6 bytes)


@pytest.mark.parametrize("path", ["/v1/ws/telemetry?rate_hz=1", "/v1/ws/trajectory"])
def test_a_ping_flood_closes_1008_and_gets_no_more_pongs_than_the_limit(
        slow_limit: Avatar, path: str) -> None:
    """Pings never reach the app, so they used to skip the rate limit: 2000 pings sent at once
    were all answered, and a ~120,000 pings/s flood starved every other client (issue 18
    item 9). They count like messages now: the first second's worth (20) are answered, with
    at most the rest of the 1 KiB slice being parsed (the parser answers a slice's pings as
    it parses them: 170 pings), then the connection closes 1008."""
    sock = _ws_handshake(slow_limit, path)
    with sock:
        sock.sendall(PING_FRAME * 2000)
        frames = _frames_until_eof(sock)
    pongs = sum(1 for opcode, _ in frames if opcode == 0xA)
    closes = [payload for opcode, payload in frames if opcode == 0x8]
    assert closes, f"no close frame, {pongs} pongs"
    code = struct.unpack("!H", closes[0][:2])[0]
    assert (code, closes[0][2:].decode()) == (1008, "more than 20 messages per second")
    # the burst (20) answered, and at most the slice it ended in (give or take the refill)
    assert 15 <= pongs <= 20 + FEED_BYTES // len(PING_FRAME) + 5, pongs


def test_pings_and_points_share_one_budget(slow_limit: Avatar) -> None:
    """On a stream, pings within the limit are answered and the stream goes on; pings and
    points together beyond the limit close it 1008 and abort the trajectory."""
    ws = slow_limit.replace("http://", "ws://") + "/v1/ws/trajectory"
    with connect(ws) as stream, httpx.Client(base_url=slow_limit + "/v1") as c:
        stream.send(json.dumps({"type": "start", "space": "joint"}))
        traj = json.loads(stream.recv(timeout=5))["trajectory_id"]
        for _ in range(3):  # a keepalive ping or two: answered
            assert stream.ping().wait(timeout=5)
        for k in range(12):
            stream.send(json.dumps({"t_s": 1.0 + 0.1 * k, "joints_rad": Q0}))
            assert json.loads(stream.recv(timeout=5))["type"] == "ack"
        # 16 messages so far, within one second: ten pings more exceed 20
        for _ in range(10):
            with contextlib.suppress(ConnectionClosed):
                stream.ping()
        assert close_of(stream) == (1008, "more than 20 messages per second")
        status = wait_trajectory(c, traj, timeout_s=5)
        assert status["state"] == "aborted"


def test_socket_arrivals_counts_bytes_read_or_waiting_and_nothing_else() -> None:
    """SocketArrivals (the stream watchdog's evidence): new bytes in the kernel or read by the
    event loop are an arrival, once; nothing new is none; a lost connection is none."""
    server, client = socket.socketpair()
    with server, client:
        arrivals = SocketArrivals(server)
        assert arrivals.arrived() is True  # the first call sets the mark (the stream opens)
        assert arrivals.arrived() is False
        client.sendall(b"x" * 10)
        time.sleep(0.01)
        assert arrivals.arrived() is True  # waiting in the kernel, not read
        assert arrivals.arrived() is False
        data = server.recv(100)  # the event loop reads them: not a new arrival
        arrivals.note_read(len(data))
        assert arrivals.arrived() is False
        client.sendall(b"y" * 10)  # the same size again: still new
        time.sleep(0.01)
        assert arrivals.arrived() is True
        arrivals.note_read(len(server.recv(100)))
        arrivals.close()
        client.sendall(b"z")
        time.sleep(0.01)
        assert arrivals.arrived() is False  # its socket number is not ours any more


def test_a_refused_flood_is_closed_without_a_reset(slow_limit: Avatar) -> None:
    """After the 1008 close frame the server writes nothing more (a FIN) but reads and drops
    what the client still sends, until the client closes (at most a second). It used to close
    the socket at once: the frames still arriving drew a reset, and a client still sending
    (the websockets client, pinging) could lose the close frame it had not read yet and see
    the connection lost instead of 1008 (test_pings_and_points_share_one_budget, 1 run in
    20)."""
    sock = _ws_handshake(slow_limit, "/v1/ws/trajectory")
    with sock:
        sock.sendall(PING_FRAME * 100)
        closes = [payload for opcode, payload in _frames_until_eof(sock) if opcode == 0x8]
        assert closes and struct.unpack("!H", closes[0][:2])[0] == 1008
        for _ in range(4):  # the client's frames in flight, read and dropped: no reset
            sock.sendall(PING_FRAME * 10)
            time.sleep(0.05)
        assert sock.getsockopt(socket.SOL_SOCKET, socket.SO_ERROR) == 0
