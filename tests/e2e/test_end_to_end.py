"""The whole system as the README starts it: `avatar-server` and `brain run` as two processes
over TCP. The outcome — a parry, then a hit on the opponent — is read from the contact events
that PyBullet reported to the Avatar, not from the brain's own prediction."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest

from tests.conftest import CONFIG, REPO

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.slow
def test_brain_plans_and_the_avatar_parries_then_hits(tmp_path: Path) -> None:
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    server = subprocess.Popen([str(BIN / "avatar-server"), "--settings",
                               str(CONFIG / "virtual.toml"), "--port", str(port)], cwd=REPO,
                              stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url + "/v1/health", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            assert server.poll() is None, server.communicate()[1]
            assert time.monotonic() < deadline, "avatar-server did not start"
            time.sleep(0.2)
        brain = subprocess.run([str(BIN / "brain"), "run",
                                str(CONFIG / "scenarios" / "parry-riposte.yaml"),
                                "--avatar", url, "--out", str(tmp_path)], cwd=REPO,
                               capture_output=True, text=True, timeout=900)
        assert brain.returncode == 0, brain.stdout + brain.stderr
        assert "parry at t =" in brain.stdout and "hit at height" in brain.stdout
        assert "the planned parry and riposte happened in the simulation" in brain.stdout
        # the Avatar's own record of the contacts
        events = httpx.get(url + "/v1/events", timeout=5).json()
        kinds = [e["kind"] for e in events]
        assert "defence" in kinds and "attack" in kinds
        assert kinds.index("defence") < kinds.index("attack")
        assert "hit" not in kinds[:kinds.index("attack")]
        hit = next(e for e in events if e["kind"] == "attack")
        assert hit["object"] == "body" and 0.0 < hit["lethality"] <= 1.0
        outcome = json.loads((tmp_path / "outcome.json").read_text())
        assert outcome["outcome"]["ok"] is True
        for name in ("strategy-maps.png", "strategy-fitness.png", "strategy-semantics.png",
                     "chain.gif"):
            assert (tmp_path / name).stat().st_size > 5_000, name
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        if server.stderr is not None:
            server.stderr.close()


def test_brain_run_against_no_avatar_is_a_message(tmp_path: Path) -> None:
    port = _free_port()
    res = subprocess.run([str(BIN / "brain"), "run",
                          str(CONFIG / "scenarios" / "parry-riposte.yaml"), "--avatar",
                          f"http://127.0.0.1:{port}", "--wait", "1"], cwd=REPO,
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 1
    assert "Traceback" not in res.stderr
    assert f"brain: error: Avatar unreachable: cannot connect to http://127.0.0.1:{port}" \
        in res.stderr
