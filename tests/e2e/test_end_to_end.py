"""The whole system as the README starts it: `avatar-server` and `brain run` as two processes
over TCP. The outcome — a parry, then a hit on the opponent — is read from the contact events
that PyBullet reported to the Avatar, not from the brain's own prediction."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.conftest import CONFIG, REPO

BIN = Path(sys.executable).parent


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@contextlib.contextmanager
def _avatar_server() -> Iterator[str]:
    """`avatar-server` with config/virtual.toml in its own process; yields its URL."""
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
        yield url
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=30)
        except subprocess.TimeoutExpired:
            server.kill()
            server.wait()
        if server.stderr is not None:
            server.stderr.close()


def _brain_run(scenario: str, url: str, out: Path, *options: str
               ) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "brain"), "run", str(CONFIG / "scenarios" / scenario),
                           "--avatar", url, "--out", str(out), *options], cwd=REPO,
                          capture_output=True, text=True, timeout=900)


@pytest.mark.slow
def test_brain_plans_and_the_avatar_parries_then_hits(tmp_path: Path) -> None:
    """The run, with the Avatar's camera grabbed at the planned parry and hit (``--camera``,
    issue 14 item 5): the figure's frames are the PNGs the Avatar sent."""
    with _avatar_server() as url:
        brain = _brain_run("parry-riposte.yaml", url, tmp_path, "--camera")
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
        assert outcome["outcome"]["footwork"] is None
        for name in ("strategy-maps.png", "strategy-fitness.png", "strategy-semantics.png",
                     "chain.gif", "run-camera.png"):
            assert (tmp_path / name).stat().st_size > 5_000, name
        _check_camera(tmp_path, url, outcome["outcome"])


def _check_camera(out: Path, url: str, outcome: dict[str, object]) -> None:
    """run-camera.json lists the Avatar's frames at the parry and the hit: their source, their
    scene times (never before the planned instant), and PNGs that are the Avatar's own."""
    import hashlib
    import struct

    side = json.loads((out / "run-camera.json").read_text())
    frames = {f["name"]: f for f in side["frames"]}
    assert sorted(frames) == ["hit", "parry"]
    assert frames["parry"]["planned_t_s"] == pytest.approx(outcome["planned_parries_s"][0])
    assert frames["hit"]["planned_t_s"] == pytest.approx(outcome["planned_hit_s"])
    digests = set()
    for f in frames.values():
        assert f["url"] == f"{url}/v1/render.png?width=640&height=360"
        assert f["planned_t_s"] - 1e-3 <= f["requested_t_s"] <= f["answered_t_s"]
        data = (out / f["file"]).read_bytes()
        assert hashlib.sha256(data).hexdigest() == f["sha256"]
        # the Avatar's encoder (server/api/scene.py): 8-bit RGB, the size asked for
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
        w, h, depth, colour = struct.unpack(">IIBB", data[16:26])
        assert (w, h, depth, colour) == (640, 360, 8, 2) == (f["width"], f["height"], 8, 2)
        digests.add(f["sha256"])
    assert len(digests) == 2  # the arm moved between the parry and the hit


@pytest.mark.slow
def test_the_brain_advances_through_the_parry_and_the_riposte_hits(tmp_path: Path) -> None:
    """config/scenarios/advance-riposte.yaml: the body is out of the foil's reach unless the
    subject advances. `brain run` brings the base back to the scenario's start (it is left
    10 cm behind it here), streams the arm's trajectory and drives the base along the
    footwork on the scene clock; PyBullet's contacts show the parry, then the hit, and nothing
    else; the base has travelled the footwork's 0.15 m.

    The distance's tolerance, 1 mm: the brain's last move is sent whenever 0.5 mm or more is
    left (``brain.client.FOOTWORK_CORRECTION_M``) and the virtual base stops on a move's goal
    within 0.1 mm, so the base ends within 0.5 mm of the footwork's end, whatever the timing."""
    with _avatar_server() as url, httpx.Client(base_url=url + "/v1", timeout=10) as c:
        assert c.post("/base/move", json={"distance_m": -0.1}).status_code == 202
        deadline = time.monotonic() + 10
        while c.get("/base").json()["moving"]:
            assert time.monotonic() < deadline, "the base did not stop"
            time.sleep(0.05)
        assert c.get("/base").json()["position_m"] == pytest.approx(-0.1, abs=1e-3)
        brain = _brain_run("advance-riposte.yaml", url, tmp_path)
        assert brain.returncode == 0, brain.stdout + brain.stderr
        assert "the planned parry and riposte happened in the simulation" in brain.stdout
        assert "footwork   planned +0.1500 m" in brain.stdout
        # the Avatar's own record: the foil on the blade, then its tip on the body; nothing else
        events = c.get("/events").json()
        assert [(e["kind"], e["link"], e["object"]) for e in events] == [
            ("defence", "foil", "blade"), ("attack", "foil", "body")], events
        assert 0.0 < events[1]["lethality"] <= 1.0
        # the base: from the scenario's start (0 on the piste) to the footwork's end
        base = c.get("/base").json()
        assert not base["moving"] and base["fault"] is None
        assert base["position_m"] == pytest.approx(0.15, abs=1e-3)
        report = json.loads((tmp_path / "outcome.json").read_text())["outcome"]
        assert report["ok"] is True and report["problems"] == []
        fw = report["footwork"]
        assert fw["start_m"] == pytest.approx(0.0, abs=1e-3)
        assert fw["travelled_m"] == pytest.approx(fw["planned_m"], abs=1e-3)
        assert fw["planned_m"] == pytest.approx(0.15)
        assert fw["frames"] > 50 and fw["max_deviation_m"] is not None  # measured, not judged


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
