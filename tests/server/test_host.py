"""DNS rebinding (issue 18, item 1): a page whose name rebinds to 127.0.0.1 reaches the Avatar
with ``Host`` and ``Origin`` both its own, so the origin check sees the page's own origin. The
server must refuse every ``Host`` that is not an address it listens on (or a configured name),
over HTTP and WebSocket, reads included — before anything moves.

Over a real socket: uvicorn on 127.0.0.1; the rebinding is played by sending the attacker's
name in ``Host`` (httpx) or by opening the attacker's URL on a socket connected to 127.0.0.1
(websockets), as the browser would after the rebinding."""

from __future__ import annotations

import json
import socket
import time
from typing import Any
from urllib.parse import urlsplit

import httpx
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from protocol.settings import Settings
from server.auth import HostPolicy, host_name
from tests.server.conftest import Avatar, run_avatar

EVIL = "attacker.example"


def rebound(avatar: Avatar) -> dict[str, str]:
    """The headers of a request from the rebound page: its own Host and Origin."""
    port = urlsplit(avatar).port
    return {"Host": f"{EVIL}:{port}", "Origin": f"http://{EVIL}:{port}"}


def ws_close(avatar: Avatar, path: str, host: str, **kwargs: Any) -> tuple[int, str] | None:
    """Open ``ws://host:port/path`` on a socket connected to the Avatar (the browser after the
    rebinding), send a start frame; the close code and reason, None if it stayed open."""
    port = urlsplit(avatar).port
    assert port is not None
    sock = socket.create_connection(("127.0.0.1", port), timeout=5)
    with connect(f"ws://{host}:{port}{path}", sock=sock, **kwargs) as ws:
        try:
            ws.send(json.dumps({"type": "start", "space": "hand"}))
            ws.recv(timeout=5)
            ws.recv(timeout=0.5)
        except ConnectionClosed as closed:
            assert closed.rcvd is not None
            return closed.rcvd.code, closed.rcvd.reason
        except TimeoutError:
            return None
    return None


def test_a_rebound_page_moves_nothing(virtual_avatar: Avatar) -> None:
    """The attack of the issue: the wrist PUT, the stop released, the stream opened."""
    evil = rebound(virtual_avatar)
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        wrist = c.get("/joints/wrist").json()["position_rad"]
        r = c.put("/joints/wrist", json={"position_rad": wrist + 0.5}, headers=evil)
        assert r.status_code == 400, r.text
        assert r.json()["detail"][0]["field"] == "Host"
        assert EVIL in r.json()["message"]
        # reads too: the page must not see the telemetry either
        assert c.get("/health", headers=evil).status_code == 400
        assert c.get("/", headers={"Host": EVIL}).status_code == 400
        # the stop is engaged from the real address, the rebound page cannot release it
        assert c.post("/stop").json()["estopped"] is True
        assert c.delete("/stop", headers=evil).status_code == 400
        assert c.get("/health").json()["estopped"] is True
        assert c.delete("/stop").json()["estopped"] is False
        time.sleep(0.3)
        after = c.get("/joints/wrist").json()
        assert after["position_rad"] == pytest.approx(wrist, abs=2e-3)
        assert after["moving"] is False
    for path in ("/v1/ws/trajectory", "/v1/ws/telemetry"):
        closed = ws_close(virtual_avatar, path, EVIL, origin=f"http://{EVIL}")
        assert closed is not None and closed[0] == 4400, (path, closed)
        assert EVIL in closed[1]


def test_the_listening_address_and_loopback_names_are_served(virtual_avatar: Avatar) -> None:
    port = urlsplit(virtual_avatar).port
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        for host in (f"127.0.0.1:{port}", f"localhost:{port}", "localhost", f"[::1]:{port}",
                     f"LOCALHOST:{port}"):
            assert c.get("/health", headers={"Host": host}).status_code == 200, host
        # the page's own origin on a loopback name: a command goes through
        own = {"Host": f"localhost:{port}", "Origin": f"http://localhost:{port}"}
        assert c.put("/joints/wrist", json={"position_rad": 0.3}, headers=own).status_code \
            == 202
    # the stream from the real address opens (acknowledges its start frame)
    assert ws_close(virtual_avatar, "/v1/ws/trajectory", "127.0.0.1") is None


def test_extra_host_names_come_from_the_settings(fast_settings: Settings) -> None:
    settings = fast_settings.model_copy(update={"server": fast_settings.server.model_copy(
        update={"allowed_hosts": ["avatar", "Robot.Lab.Example"]})})
    with run_avatar(settings) as url, httpx.Client(base_url=url + "/v1", timeout=10) as c:
        port = urlsplit(url).port
        for host in (f"avatar:{port}", "robot.lab.example", f"localhost:{port}"):
            assert c.get("/health", headers={"Host": host}).status_code == 200, host
        assert c.get("/health", headers={"Host": EVIL}).status_code == 400


@pytest.mark.parametrize(("listen", "allowed", "host", "ok"), [
    ("127.0.0.1", [], "127.0.0.1:8000", True),
    ("127.0.0.1", [], "localhost:8000", True),
    ("127.0.0.1", [], "[::1]:8000", True),
    ("127.0.0.1", [], "attacker.example:8000", False),
    ("127.0.0.1", [], "127.0.0.1.attacker.example", False),
    ("127.0.0.1", [], "10.0.0.5:8000", False),
    ("localhost", [], "127.0.0.1", True),
    ("10.0.0.5", [], "10.0.0.5:8000", True),
    ("10.0.0.5", [], "localhost:8000", False),
    ("10.0.0.5", [], "10.0.0.6:8000", False),
    ("0.0.0.0", [], "192.168.1.20:8000", True),
    ("0.0.0.0", [], "[fe80::1]:8000", True),
    ("0.0.0.0", [], "avatar:8000", False),
    # a wildcard listens on loopback too: the page and the stop at localhost must answer
    ("0.0.0.0", [], "localhost:8000", True),
    ("::", [], "localhost", True),
    ("0.0.0.0", ["avatar"], "avatar:8000", True),
    ("0.0.0.0", ["avatar"], "attacker.example", False),
    ("::", [], "attacker.example", False),
    ("::1", [], "localhost", True),
    ("127.0.0.1", ["lab.example."], "LAB.example:80", True),
])
def test_host_policy(listen: str, allowed: list[str], host: str, ok: bool) -> None:
    assert HostPolicy(listen, allowed).allows(host) is ok


def test_host_name() -> None:
    assert host_name("[::1]:8000") == "::1"
    assert host_name("::1") == "::1"
    assert host_name("Example.COM.:80") == "example.com"
    assert host_name("localhost") == "localhost"
