"""No credential in the server's log (issue 18, item 6): the real ``avatar-server`` process,
its uvicorn access log at debug level captured from its output, while the token travels as
``?token=`` (the page, the stream) and as ``Authorization`` headers, right and wrong; then the
redaction patterns on their own."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
from websockets.sync.client import connect

from server.redact import redact
from tests.conftest import CONFIG, REPO
from tests.server.test_cli import free_port

BIN = Path(sys.executable).parent
TOKEN = "tok-7f3a9c1e-LOGME"
GUESS = "guess-4b2d-LOGME"


def test_the_servers_log_carries_no_credential() -> None:
    port = free_port()
    env = {**os.environ, "AVATAR_TOKEN": TOKEN}
    proc = subprocess.Popen([str(BIN / "avatar-server"), "--settings",
                             str(CONFIG / "virtual.toml"), "--port", str(port),
                             "--log-level", "debug"], cwd=REPO, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    url = f"http://127.0.0.1:{port}"
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                httpx.get(url + "/v1/health", timeout=1)
                break
            except httpx.TransportError:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "avatar-server did not start"
                time.sleep(0.1)
        bearer = {"Authorization": f"Bearer {TOKEN}"}
        assert httpx.get(f"{url}/?token={TOKEN}").status_code == 200
        assert httpx.get(f"{url}/?lang=en&token={GUESS}&x=1").status_code == 200
        assert httpx.put(url + "/v1/joints/wrist", json={"position_rad": 0.3},
                         headers=bearer).status_code == 202
        assert httpx.put(url + "/v1/joints/wrist", json={"position_rad": 0.3},
                         headers={"Authorization": f"Bearer {GUESS}"}).status_code == 403
        assert httpx.get(url + "/v1/nothing-here", params={"token": TOKEN}).status_code == 404
        ws = f"ws://127.0.0.1:{port}/v1/ws/trajectory"
        with connect(f"{ws}?token={TOKEN}") as stream:
            stream.send(json.dumps({"type": "start", "space": "hand"}))
            assert json.loads(stream.recv(timeout=5))["type"] == "ack"
            stream.send(json.dumps({"type": "end"}))
        with connect(ws, additional_headers=bearer) as stream:
            stream.send(json.dumps({"type": "end"}))
    finally:
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=30)
    assert proc.returncode == 0, out
    # the log was captured: the access lines are there, their credentials masked
    assert '"GET /?token=*** HTTP/1.1" 200' in out, out
    assert '"GET /?lang=en&token=***&x=1 HTTP/1.1" 200' in out, out
    assert "/v1/ws/trajectory?token=***" in out, out
    assert TOKEN not in out, [line for line in out.splitlines() if TOKEN in line]
    assert GUESS not in out, [line for line in out.splitlines() if GUESS in line]


@pytest.mark.parametrize(("line", "clean"), [
    ('127.0.0.1:5 - "GET /?token=abc HTTP/1.1" 200',
     '127.0.0.1:5 - "GET /?token=*** HTTP/1.1" 200'),
    ("GET /v1/ws/trajectory?space=hand&token=a%20b&x=1",
     "GET /v1/ws/trajectory?space=hand&token=***&x=1"),
    ("?access_token=xyz#frag", "?access_token=***#frag"),
    ("Authorization: Bearer abc.def", "Authorization: Bearer ***"),
    ("authorization=Basic dXNlcjpwdw==", "authorization=Basic ***"),
    ("Authorization: abcdef", "Authorization: ***"),
    ("[(b'host', b'x'), (b'authorization', b'Bearer s3cret')]",
     "[(b'host', b'x'), (b'authorization', b'***')]"),
    ("('authorization', 'raw-token')", "('authorization', '***')"),
    ("no credential here: tokens=3 retoken", "no credential here: tokens=3 retoken"),
])
def test_redaction_patterns(line: str, clean: str) -> None:
    assert redact(line) == clean
