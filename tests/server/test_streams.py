"""/v1/ws/trajectory over a real server: acknowledgements, a finished stream, the watchdog; over
every backend (virtual, and robot mode on the emulated bus)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

from tests.server.conftest import Avatar, wait_trajectory


def ws_url(avatar: str, path: str) -> str:
    return avatar.replace("http://", "ws://") + "/v1" + path


def send(ws: ClientConnection, frame: dict[str, Any]) -> dict[str, Any]:
    ws.send(json.dumps(frame))
    answer: dict[str, Any] = json.loads(ws.recv(timeout=5))
    return answer


def test_streamed_hand_points_are_acknowledged_and_executed(avatar: Avatar) -> None:
    with connect(ws_url(avatar, "/ws/trajectory")) as ws, \
            httpx.Client(base_url=avatar + "/v1") as c:
        start = send(ws, {"type": "start", "space": "hand"})
        assert start["type"] == "ack" and start["trajectory_id"]
        traj = start["trajectory_id"]
        # from home (hand ≈ (0.264, −0.070) m) to (0.2, 0.1) m along a straight line
        a = np.array(c.get("/arm").json()["hand_m"])
        b = np.array([0.2, 0.1])
        for i in range(1, 21):
            p = a + (b - a) * i / 20
            ack = send(ws, {"t_s": 0.05 * i, "hand_m": p.tolist(), "alpha_rad": 0.3})
            assert ack == {"type": "ack", "index": i - 1, "trajectory_id": traj,
                           "accepted": True, "detail": []}
        # a bad point is refused with its index and the field; the stream goes on
        bad = send(ws, {"t_s": 1.5, "hand_m": [0.5, 0.0], "alpha_rad": 0.3})
        assert bad["type"] == "error" and bad["accepted"] is False
        assert bad["detail"][0]["field"] == "points[20]"
        assert "beyond reach" in bad["message"]
        late = send(ws, {"t_s": 0.5, "hand_m": b.tolist(), "alpha_rad": 0.3})
        assert late["detail"][0]["field"] == "points[20].t_s"
        ws.send(b"\xff not json")  # a binary frame that is not JSON: an error, not a crash
        garbage = json.loads(ws.recv(timeout=5))
        assert garbage["type"] == "error" and garbage["detail"][0]["field"] == "frame"
        unknown = send(ws, {"type": "point", "t_s": 2.0, "hand_m": [0.2, 0.1],
                            "alpha_rad": 0.3, "speed": 1})
        assert unknown["detail"][0] == {"field": "speed",
                                        "reason": "unknown field (check its spelling)"}
        ws.send(json.dumps({"type": "end"}))
        assert json.loads(ws.recv(timeout=10))["message"] == "end"
        after = {"t_s": 1.5, "hand_m": b.tolist(), "alpha_rad": 0.3}
        ws.send(json.dumps(after))
        answers = [json.loads(ws.recv(timeout=10)) for _ in range(2)]
        refused = next(a for a in answers if a["type"] == "error")
        assert "the stream has ended" in refused["message"]
        assert answers[-1]["type"] == "done"
        status = wait_trajectory(c, traj)
        assert status["state"] == "done" and status["kind"] == "stream"
        assert status["n_points"] == 20 and status["duration_s"] == 1.0
        assert 0 < status["max_tracking_error_m"] < 0.02
        hand = np.array(c.get("/arm").json()["hand_m"])
        assert np.hypot(*(hand - b)) < 1e-3


def test_silent_streaming_client_halts_the_arm_within_100_ms(avatar: Avatar) -> None:
    timeout = avatar.settings.avatar.watchdog_timeout_s
    with connect(ws_url(avatar, "/ws/trajectory")) as ws, \
            httpx.Client(base_url=avatar + "/v1") as c:
        traj = send(ws, {"type": "start", "space": "joint"})["trajectory_id"]
        # the client plans 1 s ahead: the shoulder rises from home at 1 rad/s ... (at 0.1 rad/s,
        # as this test first had it for its first second, an emulated servo reaches each goal
        # within an update, a step of 1.5 mrad, and reads 0 rad/s between two: CI saw 0.0)
        q0 = {"shoulder": -0.6, "elbow": 2.2, "wrist": 0.3}
        t_start = time.monotonic()
        last_sent = t_start
        k = 0
        while time.monotonic() - t_start < 0.5:
            t = 0.05 * k + 1.0
            k += 1
            send(ws, {"t_s": t, "joints_rad": {**q0, "shoulder": -0.6 + 1.0 * t}})
            last_sent = time.monotonic()
            time.sleep(0.04)
        # ... and then goes silent while the arm is still moving
        assert c.get("/joints/shoulder").json()["velocity_rad_s"] > 0.05
        halted = None
        while time.monotonic() - last_sent < timeout + 1.0:
            state = c.get("/joints/shoulder").json()
            if abs(state["velocity_rad_s"]) < 0.01 and not state["moving"]:
                halted = time.monotonic()
                break
            time.sleep(0.005)
        assert halted is not None, "the arm never halted"
        assert timeout - 0.02 < halted - last_sent < timeout + 0.1, halted - last_sent
        # the stream is reported aborted, on the socket and by the status
        aborted = json.loads(ws.recv(timeout=2))
        assert aborted["type"] == "aborted" and "watchdog" in aborted["message"]
        status = c.get(f"/arm/trajectories/{traj}").json()
        assert status["state"] == "aborted" and "watchdog" in status["reason"]
        try:
            ws.recv(timeout=2)
            raise AssertionError("the server kept the stream open")
        except ConnectionClosed as closed:
            assert closed.rcvd is not None and closed.rcvd.code == 4000
        a = c.get("/joints/shoulder").json()["position_rad"]
        time.sleep(0.2)
        assert abs(c.get("/joints/shoulder").json()["position_rad"] - a) < 2e-3


def test_a_disconnected_stream_is_aborted(avatar: Avatar) -> None:
    with httpx.Client(base_url=avatar + "/v1") as c:
        with connect(ws_url(avatar, "/ws/trajectory")) as ws:
            ack = send(ws, {"t_s": 30.0, "joints_rad": {"shoulder": 0.5, "elbow": 2.2,
                                                         "wrist": 0.3}})
            assert ack["index"] == 0
        deadline = time.monotonic() + 5
        while (status := c.get(f"/arm/trajectories/{ack['trajectory_id']}").json())[
                "state"] == "running":
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert status["state"] == "aborted" and "disconnected" in status["reason"]


def test_stream_refused_while_a_trajectory_runs(avatar: Avatar) -> None:
    with httpx.Client(base_url=avatar + "/v1") as c:
        traj = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 3.0, "joints_rad": {"shoulder": 0.5, "elbow": 2.2, "wrist": 0.3}}]}).json()
        with connect(ws_url(avatar, "/ws/trajectory")) as ws:
            answer = send(ws, {"type": "start", "space": "hand"})
            assert answer["type"] == "error" and answer["detail"][0]["field"] == "trajectory"
            try:
                ws.recv(timeout=2)
                raise AssertionError("the server kept the stream open")
            except ConnectionClosed as closed:
                assert closed.rcvd is not None and closed.rcvd.code == 4009
        c.delete(f"/arm/trajectories/{traj['id']}")


BRAIN = """
import sys
from brain.client import AvatarClient
from protocol.messages import TrajectoryPoint

# the shoulder rises at 1 rad/s for 4 s, streamed 0.2 s ahead of the arm
points = [TrajectoryPoint(t_s=0.05 * k + 0.05, joints_rad={"shoulder": -0.6 + 0.05 * k,
          "elbow": 2.2, "wrist": 0.3}) for k in range(80)]
with AvatarClient(sys.argv[1]) as client:
    print("streaming", flush=True)
    client.stream_trajectory(points, space="joint")
"""


def test_a_brain_killed_mid_stream_leaves_the_arm_halted_within_the_watchdog_time(
        realtime_avatar: Avatar, record_property: Any) -> None:
    """A real brain process (``brain.client``) streaming points is SIGKILLed while the arm
    moves: within the watchdog time (+ 100 ms) the arm is still and the stream aborted."""
    timeout = realtime_avatar.settings.avatar.watchdog_timeout_s
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-c", BRAIN, realtime_avatar], cwd=repo,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(repo)})
    try:
        with httpx.Client(base_url=realtime_avatar + "/v1") as c:
            assert proc.stdout is not None and proc.stdout.readline() == "streaming\n"
            deadline = time.monotonic() + 20
            while c.get("/joints/shoulder").json()["velocity_rad_s"] < 0.5:
                assert proc.poll() is None, proc.communicate()
                assert time.monotonic() < deadline, "the arm never moved"
                time.sleep(0.01)
            time.sleep(0.3)  # well into the motion
            proc.send_signal(signal.SIGKILL)
            killed = time.monotonic()
            proc.wait(timeout=10)
            halted = None
            while time.monotonic() - killed < timeout + 1.0:
                state = c.get("/joints/shoulder").json()
                if abs(state["velocity_rad_s"]) < 0.01 and not state["moving"]:
                    halted = time.monotonic()
                    break
                time.sleep(0.005)
            assert halted is not None, "the arm never halted"
            assert halted - killed < timeout + 0.1, halted - killed
            record_property("halted_after_kill_s", round(halted - killed, 3))
            print(f"\nhalted {halted - killed:.3f} s after the kill", file=sys.stderr)
            last = c.get("/arm/trajectories").json()[-1]
            assert last["state"] == "aborted", last
            a = c.get("/joints/shoulder").json()["position_rad"]
            assert a < -0.6 + 3.0  # it did not run to its end
            time.sleep(0.3)
            assert abs(c.get("/joints/shoulder").json()["position_rad"] - a) < 2e-3
    finally:
        if proc.poll() is None:
            proc.kill()
        proc.communicate()
