"""The API over another backend than PyBullet: faults answer 503, the servo fields reach the
client, and the safety clamp holds whatever the client streams."""

from __future__ import annotations

import json
import time
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from websockets.sync.client import connect

from protocol.settings import Settings
from tests.server.conftest import Avatar, run_avatar, wait_trajectory, with_avatar
from tests.server.fake_backend import FakeBackend


@pytest.fixture
def fake() -> Iterator[tuple[Avatar, list[FakeBackend]]]:
    from protocol.settings import load_settings
    from tests.conftest import CONFIG

    # a thread: the fake backend's factory, a closure, could not cross to a control process
    settings = with_avatar(load_settings(CONFIG / "virtual.toml"), realtime=False,
                           control_process=False)
    made: list[FakeBackend] = []

    def factory(s: Settings) -> FakeBackend:
        made.append(FakeBackend(s))
        return made[-1]

    with run_avatar(settings, factory) as url:
        yield url, made
    assert made[0].closed  # the lifespan closed the backend


def test_servo_fields_and_forward_kinematics_without_link_state(
        fake: tuple[Avatar, list[FakeBackend]]) -> None:
    url, _ = fake
    with httpx.Client(base_url=url + "/v1") as c:
        elbow = c.get("/joints/elbow").json()
        assert elbow["voltage_v"] == 12.0 and elbow["temperature_c"] == 40.0
        arm = c.get("/arm").json()
        assert arm["source"] == "forward kinematics of the joint readings"


def test_a_faulted_joint_answers_503_naming_the_joint(
        fake: tuple[Avatar, list[FakeBackend]]) -> None:
    url, made = fake
    backend = made[0]
    with httpx.Client(base_url=url + "/v1") as c:
        traj = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 500.0, "joints_rad": {"shoulder": 0.5, "elbow": 2.2, "wrist": 0.3}}]}).json()
        backend.fault["elbow"] = "overload"
        deadline = time.monotonic() + 5
        while c.get("/health").json()["status"] != "fault":
            assert time.monotonic() < deadline
            time.sleep(0.01)
        status = c.get(f"/arm/trajectories/{traj['id']}").json()
        assert status["state"] == "failed" and status["reason"] == "elbow: joint fault: overload"
        r = c.put("/joints/elbow", json={"position_rad": 2.0})
        assert r.status_code == 503
        assert r.json()["message"] == "elbow: joint fault: overload"
        r = c.post("/arm/pose", json={"hand_m": [0.2, 0.0], "alpha_rad": 0.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "elbow"
        assert c.get("/joints/elbow").json()["fault"] == "overload"
        # the healthy joints still obey
        assert c.put("/joints/wrist", json={"position_rad": 0.0}).status_code == 202
        backend.fault["elbow"] = None
        while c.get("/health").json()["status"] != "ok":
            assert time.monotonic() < deadline
            time.sleep(0.01)
        assert c.put("/joints/elbow", json={"position_rad": 2.0}).status_code == 202


def test_the_safety_clamp_holds_limits_and_speeds(fast_settings: Settings,
                                                  fake: tuple[Avatar, list[FakeBackend]]) -> None:
    """Streamed points whose times are already past ask for jumps; the control loop still
    moves every joint within its limits and no faster than its speed limit."""
    url, made = fake
    backend = made[0]
    lim = fast_settings.limb_model().limits_array()
    vmax = np.array([j.max_speed_rad_s for _, j in fast_settings.joints.items()])
    dt = 1.0 / fast_settings.avatar.control_rate_hz
    with connect(url.replace("http://", "ws://") + "/v1/ws/trajectory") as ws, \
            httpx.Client(base_url=url + "/v1") as c:
        ws.send(json.dumps({"type": "start", "space": "joint"}))
        traj = json.loads(ws.recv(timeout=5))["trajectory_id"]
        # the stream's clock runs on past both points' times (keepalives hold the 0.25 s
        # watchdog off meanwhile): the points are late on arrival. Waiting for it, not a fixed
        # sleep: the flat-out loop's pace depends on the machine's load
        deadline = time.monotonic() + 30
        while c.get(f"/arm/trajectories/{traj}").json()["elapsed_s"] <= 1.3:
            assert time.monotonic() < deadline
            ws.send(json.dumps({"type": "keepalive"}))
            time.sleep(0.02)
        # nominally within the speed limits, but both already in the past on arrival
        for t, q in ((0.5, (1.5708, 3.14159, -1.5708)), (1.2, (-1.5708, 0.5236, 1.5708))):
            ws.send(json.dumps({"t_s": t, "joints_rad": dict(zip(
                ("shoulder", "elbow", "wrist"), q, strict=True))}))
            assert json.loads(ws.recv(timeout=5))["accepted"]
        assert c.get(f"/arm/trajectories/{traj}").json()["elapsed_s"] > 1.2
        ws.send(json.dumps({"type": "end"}))
        json.loads(ws.recv(timeout=5))
        wait_trajectory(c, traj)
    sent = np.array([[g["shoulder"], g["elbow"], g["wrist"]] for g in backend.sent])
    assert np.all(sent >= lim[:, 0] - 1e-12) and np.all(sent <= lim[:, 1] + 1e-12)
    assert np.all(np.abs(np.diff(sent, axis=0)) <= vmax * dt * (1 + 1e-9))
    assert np.allclose(sent[-1], [-1.5708, 0.5236, 1.5708])


def test_no_scene_without_a_simulator(fake: tuple[Avatar, list[FakeBackend]]) -> None:
    url, _ = fake
    with httpx.Client(base_url=url + "/v1") as c:
        r = c.put("/scene", json={"name": "x", "start": {"joints_rad": [0, 2, 0]},
                                  "speeds": {"hand_m_s": 1, "wrist_rad_s": 1},
                                  "horizon_s": 1})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "scene"
        assert c.get("/render.png").status_code == 503
        assert c.get("/scene").status_code == 503


class DyingBackend(FakeBackend):
    """A backend whose bus vanishes after a while."""

    def __init__(self, settings: Settings) -> None:
        super().__init__(settings)
        self.steps = 0
        self.gone = False

    def step(self) -> None:
        if self.gone:
            raise OSError(5, "Input/output error")
        super().step()


def test_a_dead_backend_is_reported_and_commands_fail_fast(fast_settings: Settings) -> None:
    made: list[DyingBackend] = []

    def factory(s: Settings) -> DyingBackend:
        made.append(DyingBackend(s))
        return made[-1]

    with run_avatar(fast_settings, factory) as url, \
            httpx.Client(base_url=url + "/v1", timeout=30) as c:
        traj = c.post("/arm/trajectories", json={"space": "joint", "points": [
            {"t_s": 500.0, "joints_rad": {"shoulder": 0.5, "elbow": 2.2, "wrist": 0.3}}]}).json()
        made[0].gone = True
        deadline = time.monotonic() + 5
        while c.get("/health").json()["status"] != "fault":
            assert time.monotonic() < deadline
            time.sleep(0.01)
        status = c.get(f"/arm/trajectories/{traj['id']}").json()
        assert status["state"] == "failed" and "Input/output error" in status["reason"]
        r = c.put("/joints/wrist", json={"position_rad": 0.0})
        assert r.status_code == 503 and r.json()["detail"][0]["field"] == "backend"
        t0 = time.monotonic()
        r = c.put("/joints/wrist/torque", json={"enabled": False})
        assert r.status_code == 503 and time.monotonic() - t0 < 2  # no wait for a dead loop
        assert c.get("/joints").status_code == 200  # the last reading is still served
    assert made[0].closed
