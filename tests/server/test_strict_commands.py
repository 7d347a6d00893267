"""Commands that move hardware mean what they say (issue 18, items 7 and 8).

Item 7: ``{"position_rad": true}`` moved the elbow to 1.0 rad and ``"2.5"`` was taken for 2.5.
Every moving route (joints, torque, pose, trajectories, stream points, base) takes a JSON
number for a number and a JSON boolean for a flag: anything else is a 422 naming the field,
and nothing moves. A JSON integer is a number (``2`` is 2.0).

Item 8: ``speed_rad_s: 5e-324`` answered ``duration_s: null`` and left the joint "moving" for
ever; a point at ``t_s: 1e308`` held the arm until aborted. Times and durations are bounded by
``MAX_MOTION_S``, a speed by the time its move would take."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from typing import Any

import httpx
import pytest
from websockets.sync.client import connect

from protocol.messages import MAX_MOTION_S, MotionAccepted
from protocol.settings import load_settings
from tests.conftest import CONFIG
from tests.server.conftest import Avatar, run_avatar, with_avatar


@pytest.fixture(scope="module")
def shared() -> Iterator[Avatar]:
    """One virtual Avatar for the module's many refusals (each checks that nothing moved)."""
    settings = with_avatar(load_settings(CONFIG / "virtual.toml"), realtime=False)
    with run_avatar(settings) as url:
        yield url


@pytest.fixture
def shared_client(shared: Avatar) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=shared + "/v1", timeout=10) as c:
        yield c

HOME = {"shoulder": -0.6, "elbow": 2.2, "wrist": 0.3}


def jpoint(t: Any = 0.5, **joints: Any) -> dict[str, Any]:
    return {"t_s": t, "joints_rad": {**HOME, **joints}}


POSE = {"hand_m": [0.25, 0.1], "alpha_rad": 0.0, "duration_s": 1.0}

# (method, path, body, the field the 422 must name)
WRONG_TYPES: list[tuple[str, str, Any, str]] = [
    ("PUT", "/joints/elbow", {"position_rad": True}, "position_rad"),
    ("PUT", "/joints/elbow", {"position_rad": False}, "position_rad"),
    ("PUT", "/joints/elbow", {"position_rad": "2.5"}, "position_rad"),
    ("PUT", "/joints/elbow", {"position_rad": [2.5]}, "position_rad"),
    ("PUT", "/joints/elbow", {"position_rad": 2.0, "duration_s": "1"}, "duration_s"),
    ("PUT", "/joints/elbow", {"position_rad": 2.0, "duration_s": True}, "duration_s"),
    ("PUT", "/joints/elbow", {"position_rad": 2.0, "speed_rad_s": True}, "speed_rad_s"),
    ("PUT", "/joints/elbow", {"position_rad": 2.0, "speed_rad_s": "1.0"}, "speed_rad_s"),
    ("PUT", "/joints/wrist/torque", {"enabled": 0}, "enabled"),
    ("PUT", "/joints/wrist/torque", {"enabled": "false"}, "enabled"),
    ("PUT", "/joints/wrist/torque", {"enabled": "no"}, "enabled"),
    ("POST", "/arm/pose", {**POSE, "hand_m": [True, 0.1]}, "hand_m[0]"),
    ("POST", "/arm/pose", {**POSE, "hand_m": ["0.25", 0.1]}, "hand_m[0]"),
    ("POST", "/arm/pose", {**POSE, "alpha_rad": "0"}, "alpha_rad"),
    ("POST", "/arm/pose", {**POSE, "duration_s": True}, "duration_s"),
    ("POST", "/arm/pose", {**POSE, "start_with_scene": "true"}, "start_with_scene"),
    ("POST", "/arm/pose", {**POSE, "start_with_scene": 1}, "start_with_scene"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint(elbow=True)]},
     "points[0].joints_rad.elbow"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint(wrist="0.4")]},
     "points[0].joints_rad.wrist"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint(t="0.5")]},
     "points[0].t_s"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint(t=True)]},
     "points[0].t_s"),
    ("POST", "/arm/trajectories", {"space": "hand", "points": [
        {"t_s": 0.5, "hand_m": [0.25, "0.1"], "alpha_rad": 0.0}]}, "points[0].hand_m[1]"),
    ("POST", "/arm/trajectories", {"space": "hand", "points": [
        {"t_s": 0.5, "hand_m": [0.25, 0.1], "alpha_rad": False}]}, "points[0].alpha_rad"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint()],
                                   "start_with_scene": "false"}, "start_with_scene"),
    ("PUT", "/base/velocity", {"velocity_m_s": True}, "velocity_m_s"),
    ("PUT", "/base/velocity", {"velocity_m_s": "0.1"}, "velocity_m_s"),
    ("PUT", "/base/velocity", {"velocity_m_s": 0.1, "duration_s": "2"}, "duration_s"),
    ("POST", "/base/move", {"distance_m": True}, "distance_m"),
    ("POST", "/base/move", {"distance_m": "0.1"}, "distance_m"),
]

# item 8: times and speeds beyond what the hardware and the horizon allow
DEGENERATE: list[tuple[str, str, Any, str]] = [
    ("PUT", "/joints/wrist", {"position_rad": 0.9, "speed_rad_s": 5e-324}, "speed_rad_s"),
    ("PUT", "/joints/wrist", {"position_rad": 0.9, "speed_rad_s": 1e-4}, "speed_rad_s"),
    ("PUT", "/joints/wrist", {"position_rad": 0.9, "duration_s": 1e308}, "duration_s"),
    ("PUT", "/joints/wrist", {"position_rad": 0.9, "duration_s": MAX_MOTION_S * 1.01},
     "duration_s"),
    ("POST", "/arm/pose", {**POSE, "duration_s": 1e308}, "duration_s"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [jpoint(t=1e308)]},
     "points[0].t_s"),
    ("POST", "/arm/trajectories", {"space": "joint", "points": [
        jpoint(t=1.0), jpoint(t=MAX_MOTION_S + 1.0)]}, "points[1].t_s"),
    ("PUT", "/base/velocity", {"velocity_m_s": 0.1, "duration_s": 1e308}, "duration_s"),
]


def snapshot(c: httpx.Client) -> dict[str, Any]:
    joints = {j["name"]: (round(j["position_rad"], 3), j["torque_enabled"])
              for j in c.get("/joints").json()}
    base = c.get("/base").json()
    return {"joints": joints, "base": round(base["position_m"], 4),
            "trajectories": len(c.get("/arm/trajectories").json())}


@pytest.mark.parametrize(("method", "path", "body", "field"), WRONG_TYPES + DEGENERATE,
                         ids=[f"{m} {p} {json.dumps(b)[:60]}" for m, p, b, _ in
                              WRONG_TYPES + DEGENERATE])
def test_a_wrong_type_or_a_degenerate_time_is_a_422_naming_the_field_and_moves_nothing(
        shared_client: httpx.Client, method: str, path: str, body: Any, field: str) -> None:
    before = snapshot(shared_client)
    r = shared_client.request(method, path, json=body)
    assert r.status_code == 422, r.text
    fields = [d["field"] for d in r.json()["detail"]]
    assert field in fields, r.json()
    time.sleep(0.05)
    assert snapshot(shared_client) == before


def test_json_integers_are_numbers(client: httpx.Client) -> None:
    r = client.put("/joints/elbow", json={"position_rad": 2, "duration_s": 1})
    assert r.status_code == 202, r.text
    assert r.json()["target_rad"] == 2.0
    r = client.put("/joints/wrist/torque", json={"enabled": True})
    assert r.status_code == 200, r.text


def test_a_slow_speed_within_the_horizon_answers_inside_the_schema(client: httpx.Client) -> None:
    wrist = client.get("/joints/wrist").json()["position_rad"]
    # 0.1 rad at 0.01 rad/s: 10 s, a finite duration that the schema can carry
    r = client.put("/joints/wrist", json={"position_rad": wrist + 0.1, "speed_rad_s": 0.01})
    assert r.status_code == 202, r.text
    accepted = MotionAccepted.model_validate(r.json())
    assert accepted.duration_s == pytest.approx(10.0, rel=1e-3)


def test_stream_points_take_strict_types_and_bounded_times(virtual_avatar: Avatar) -> None:
    url = virtual_avatar.replace("http://", "ws://") + "/v1/ws/trajectory"
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        before = snapshot(c)
    bad_frames: list[tuple[dict[str, Any], str]] = [
        ({"type": "point", "t_s": True, "joints_rad": HOME}, "t_s"),
        ({"type": "point", "t_s": "0.5", "joints_rad": HOME}, "t_s"),
        ({"type": "point", "t_s": 0.5, "joints_rad": {**HOME, "elbow": True}},
         "joints_rad.elbow"),
        ({"type": "point", "t_s": 0.5, "hand_m": ["0.25", 0.1], "alpha_rad": 0.0},
         "hand_m[0]"),
        ({"type": "point", "t_s": 1e308, "joints_rad": HOME}, "t_s"),
        ({"type": "start", "space": "joint", "start_with_scene": "yes"}, "start_with_scene"),
    ]
    with connect(url) as ws:
        for frame, field in bad_frames:
            ws.send(json.dumps(frame))
            answer = json.loads(ws.recv(timeout=5))
            assert answer["type"] == "error" and answer["accepted"] is False, (frame, answer)
            assert field in [d["field"] for d in answer["detail"]], (frame, answer)
        ws.send(json.dumps({"type": "end"}))
    with httpx.Client(base_url=virtual_avatar + "/v1", timeout=10) as c:
        after = snapshot(c)
    assert after["joints"] == before["joints"] and after["base"] == before["base"]
