"""The wheeled base in virtual mode over a real server: the shoulder rides on it, the scene's
contacts follow, and the server's limits and stops hold."""

from __future__ import annotations

import time
from typing import Any

import httpx
import pybullet
import pytest

from protocol.settings import Settings
from server.backends.interface import Backend
from server.controller import Controller
from tests.server.conftest import Avatar, run_avatar
from tests.server.test_scene import en_garde, scenario


def wait_base(c: httpx.Client, timeout_s: float = 10.0) -> dict[str, Any]:
    """Poll the base until it is at rest; return its state."""
    deadline = time.monotonic() + timeout_s
    while True:
        state: dict[str, Any] = c.get("/base").json()
        if not state["moving"]:
            return state
        if time.monotonic() > deadline:
            raise AssertionError(f"the base still moves: {state}")
        time.sleep(0.01)


def shoulder_world_x(controller: Controller) -> float:
    def read(backend: Backend) -> float:
        body = backend.body  # type: ignore[attr-defined]
        pos, _ = pybullet.getBasePositionAndOrientation(
            body, physicsClientId=backend.client)  # type: ignore[attr-defined]
        return float(pos[0])

    return controller.call(read).result(timeout=5)


def test_an_advance_moves_the_shoulder_by_the_commanded_distance(
        client: httpx.Client, virtual_avatar: Avatar) -> None:
    hand_before = client.get("/arm").json()["hand_m"]
    r = client.post("/base/move", json={"distance_m": 0.25})
    assert r.status_code == 202 and r.json()["goal_m"] == pytest.approx(0.25)
    state = wait_base(client)
    assert state["position_m"] == pytest.approx(0.25, abs=2e-3)
    assert shoulder_world_x(virtual_avatar.controller()) == pytest.approx(0.25, abs=2e-3)
    # the hand is reported relative to the shoulder: the arm did not move on the base
    assert client.get("/arm").json()["hand_m"] == pytest.approx(hand_before, abs=1e-3)
    client.post("/base/move", json={"distance_m": -0.4})
    assert wait_base(client)["position_m"] == pytest.approx(-0.15, abs=2e-3)
    assert shoulder_world_x(virtual_avatar.controller()) == pytest.approx(-0.15, abs=2e-3)


def test_an_advance_brings_a_body_out_of_reach_into_reach(
        client: httpx.Client, fast_settings: Settings) -> None:
    en_garde(client, fast_settings.limb_model())  # the foil level, its tip at x1 = 0.60 m
    body = {"x_m": [0.70, 0.90], "y_m": [-1.40, 0.35]}
    assert client.put("/scene", json=scenario(body=body)).json()["loaded"]
    client.post("/scene/start")
    time.sleep(0.2)
    assert client.get("/events").json() == []  # 10 cm out of reach at rest
    client.post("/base/move", json={"distance_m": 0.15})
    wait_base(client)
    events = client.get("/events").json()
    assert [(e["kind"], e["object"]) for e in events] == [("attack", "body")]
    # relative to the shoulder, which had advanced 10 cm when the tip met the body
    assert events[0]["point_m"][0] == pytest.approx(0.60, abs=5e-3)
    assert events[0]["height_m"] == pytest.approx(0.0, abs=0.01)


def test_the_server_keeps_the_base_within_its_speed_and_the_piste(
        client: httpx.Client) -> None:
    r = client.put("/base/velocity", json={"velocity_m_s": 0.6})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "velocity_m_s"
    r = client.post("/base/move", json={"distance_m": 1.2})
    assert r.status_code == 422 and "limits_m" in r.json()["detail"][0]["reason"]
    r = client.put("/base/velocity", json={"velocity_m_s": 0.5, "duration_s": 3.0})
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "duration_s"
    # a velocity without a duration runs until the base must brake for the limit
    assert client.put("/base/velocity", json={"velocity_m_s": 0.5}).status_code == 202
    state = wait_base(client)
    assert 0.7 < state["position_m"] <= 1.0 + 1e-9


def test_a_velocity_for_a_duration_travels_v_times_t(client: httpx.Client) -> None:
    # 0.2 m/s for 1 s with 0.5 m/s² ramps: 0.2·1 m (the ramp up and down cancel)
    client.put("/base/velocity", json={"velocity_m_s": 0.2, "duration_s": 1.0})
    assert wait_base(client)["position_m"] == pytest.approx(0.2, abs=5e-3)


def test_the_emergency_stop_halts_the_base(realtime_avatar: Avatar) -> None:
    with httpx.Client(base_url=realtime_avatar + "/v1") as client:
        client.put("/base/velocity", json={"velocity_m_s": -0.3})
        time.sleep(0.3)
        assert client.get("/base").json()["velocity_m_s"] < -0.05
        client.post("/stop")
        stopped = wait_base(client)
        assert stopped["commanded_m_s"] == 0.0 and stopped["velocity_m_s"] == 0.0
        assert stopped["position_m"] > -0.9  # it did not run on to the limit
        assert client.post("/base/move", json={"distance_m": 0.1}).status_code == 409
        client.delete("/stop")
        assert client.post("/base/move", json={"distance_m": 0.1}).status_code == 202


def test_without_a_base_table_the_base_is_none_at_zero(fast_settings: Settings) -> None:
    settings = fast_settings.model_copy(update={"base": None})
    with run_avatar(settings) as url, httpx.Client(base_url=url + "/v1") as c:
        state = c.get("/base").json()
        assert state["mode"] == "none" and state["position_m"] == 0.0
        r = c.post("/base/move", json={"distance_m": 0.1})
        assert r.status_code == 409 and "[base]" in r.json()["message"]


def test_the_watchdog_of_a_silent_stream_halts_the_base(realtime_avatar: Avatar) -> None:
    from websockets.sync.client import connect

    timeout = realtime_avatar.settings.avatar.watchdog_timeout_s
    url = realtime_avatar.replace("http://", "ws://") + "/v1/ws/trajectory"
    with connect(url) as ws, httpx.Client(base_url=realtime_avatar + "/v1") as c:
        # the client's last frame: the watchdog counts from its arrival, no earlier than this
        # (CI once took 21 ms for the ack and the PUT below, which an instant taken after them
        # wrongly counted as silence not yet begun)
        last_frame = time.monotonic()
        ws.send('{"type": "start", "space": "joint"}')
        ws.recv(timeout=5)
        assert c.put("/base/velocity", json={"velocity_m_s": 0.2}).status_code == 202
        silent_since = time.monotonic()  # the client sends nothing more
        time.sleep(timeout / 2)
        assert c.get("/base").json()["commanded_m_s"] == 0.2  # still going
        deadline = silent_since + timeout + 1.0
        while c.get("/base").json()["commanded_m_s"] != 0.0:
            assert time.monotonic() < deadline, "the base never halted"
            time.sleep(0.005)
        assert time.monotonic() - last_frame > timeout - 0.02
        assert "watchdog" in ws.recv(timeout=2)
