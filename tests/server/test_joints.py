"""The low level over a real server: read joints, rotate one, torque on/off."""

from __future__ import annotations

import contextlib
import json
import threading
import time
from typing import Any

import httpx
import numpy as np
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.server.conftest import Avatar


def ws_url(avatar: str, path: str) -> str:
    return avatar.replace("http://", "ws://") + "/v1" + path


def test_robot_describes_the_limb_and_joints(client: httpx.Client) -> None:
    info = client.get("/robot").json()
    assert info["mode"] == "virtual"
    assert [j["name"] for j in info["joints"]] == ["shoulder", "elbow", "wrist"]
    assert info["limb"]["reach_max_m"] == 0.3
    assert info["joints"][1]["lower_rad"] == 0.5236
    health = client.get("/health").json()
    assert health["status"] == "ok" and health["control_steps"] > 0


def test_rotation_reaches_its_target_and_telemetry_shows_the_motion(
        realtime_avatar: Avatar) -> None:
    frames: list[dict[str, Any]] = []
    stop = threading.Event()
    with connect(ws_url(realtime_avatar, "/ws/telemetry")) as ws:
        def collect() -> None:
            with contextlib.suppress(ConnectionClosed, TimeoutError):
                while not stop.is_set():
                    frames.append(json.loads(ws.recv(timeout=2)))

        reader = threading.Thread(target=collect)
        reader.start()
        with httpx.Client(base_url=realtime_avatar + "/v1") as c:
            start = c.get("/joints/shoulder").json()["position_rad"]
            r = c.put("/joints/shoulder", json={"position_rad": 0.4, "duration_s": 0.6})
            assert r.status_code == 202, r.text
            assert abs(r.json()["speed_rad_s"] - (0.4 - start) / 0.6) < 1e-3
            time.sleep(1.0)
            final = c.get("/joints/shoulder").json()
        stop.set()
        reader.join(timeout=5)
    assert abs(final["position_rad"] - 0.4) < 2e-3
    assert not final["moving"]
    shoulder = np.array([f["joints"][0]["position_rad"] for f in frames])
    speed = np.array([f["joints"][0]["velocity_rad_s"] for f in frames])
    t = np.array([f["t_s"] for f in frames])
    assert len(frames) >= 25  # 50 Hz asked; loose, the machine is shared
    assert np.all(np.diff(t) >= 0)
    # the motion seen in between: intermediate positions, at about the commanded speed
    between = (shoulder > start + 0.1) & (shoulder < 0.3)
    assert between.sum() >= 5
    assert abs(np.median(speed[between]) - (0.4 - start) / 0.6) < 0.3
    assert np.all(np.diff(shoulder) > -1e-3)  # monotonic up to the servo's noise
    # the hand follows: telemetry carries the hand and tip as the simulator measures them
    assert frames[0]["hand_m"] != frames[-1]["hand_m"]


def test_rotation_at_a_speed_and_at_the_limit(client: httpx.Client) -> None:
    r = client.put("/joints/wrist", json={"position_rad": 1.5708, "speed_rad_s": 2.0})
    assert r.status_code == 202
    assert abs(r.json()["duration_s"] - (1.5708 - 0.3) / 2.0) < 1e-9
    deadline = time.monotonic() + 10
    while client.get("/joints/wrist").json()["moving"]:
        assert time.monotonic() < deadline
        time.sleep(0.01)
    time.sleep(0.05)
    assert abs(client.get("/joints/wrist").json()["position_rad"] - 1.5708) < 2e-3


def test_torque_off_makes_the_joint_limp_and_refuse_motion(client: httpx.Client) -> None:
    before = client.get("/joints/shoulder").json()["position_rad"]
    r = client.put("/joints/shoulder/torque", json={"enabled": False})
    assert r.status_code == 200 and r.json()["torque_enabled"] is False
    time.sleep(0.3)
    limp = client.get("/joints/shoulder").json()["position_rad"]
    assert limp < before - 0.05  # the arm falls under gravity
    r = client.put("/joints/shoulder", json={"position_rad": 0.0})
    assert r.status_code == 409 and r.json()["detail"][0]["field"] == "shoulder"
    assert "torque is off" in r.json()["message"]
    r = client.put("/joints/shoulder/torque", json={"enabled": True})
    assert r.json()["torque_enabled"] is True
    held = client.get("/joints/shoulder").json()["position_rad"]
    time.sleep(0.2)
    assert abs(client.get("/joints/shoulder").json()["position_rad"] - held) < 5e-3
    assert client.put("/joints/shoulder", json={"position_rad": 0.0}).status_code == 202
