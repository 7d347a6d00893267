"""The high level over a real server: kinematics, poses, trajectories, abort, emergency stop."""

from __future__ import annotations

import time

import httpx
import numpy as np
import pybullet

from protocol.kinematics import forward, inverse
from protocol.settings import Settings
from server.backends.virtual import VirtualBackend
from tests.server.conftest import Avatar, wait_trajectory


def test_ik_and_fk_round_trip(client: httpx.Client, virtual_settings: Settings) -> None:
    ik = client.post("/arm/ik", json={"hand_m": [0.2, 0.05], "alpha_rad": 0.3})
    assert ik.status_code == 200, ik.text
    body = ik.json()
    expected = inverse(virtual_settings.limb_model(), np.array([0.2, 0.05]), 0.3)
    assert list(body["joints_rad"].values()) == list(expected)
    fk = client.post("/arm/fk", json={"joints_rad": body["joints_rad"]}).json()
    assert np.allclose(fk["hand_m"], [0.2, 0.05], atol=1e-12)
    assert abs(fk["alpha_rad"] - 0.3) < 1e-12 and fk["within_limits"]
    # out of limits is reported, not refused, by FK; refused by IK
    fk = client.post("/arm/fk", json={"joints_rad": {"shoulder": 3.0, "elbow": 2.0,
                                                     "wrist": 0.0}}).json()
    assert fk["within_limits"] is False


def pybullet_hand(avatar: Avatar, shoulder_height_m: float) -> np.ndarray:
    """The hand's position in P straight from PyBullet's link state (on the control thread)."""
    def read(backend: VirtualBackend) -> tuple[float, ...]:
        state = pybullet.getLinkState(backend.body, 2, computeForwardKinematics=True,
                                      physicsClientId=backend.client)
        return tuple(state[4])

    x, _, z = avatar.controller().call(read).result(timeout=5)  # type: ignore[arg-type]
    return np.array([x, z - shoulder_height_m])


def test_pose_reaches_its_hand_position_within_1_mm(virtual_avatar: Avatar,
                                                     fast_settings: Settings) -> None:
    z0 = fast_settings.avatar.shoulder_height_m
    with httpx.Client(base_url=virtual_avatar + "/v1") as c:
        for hand, alpha in (((0.2, 0.1), 0.2), ((0.25, -0.1), -0.4), ((0.05, 0.2), 1.0)):
            r = c.post("/arm/pose", json={"hand_m": hand, "alpha_rad": alpha})
            assert r.status_code == 202, r.text
            status = wait_trajectory(c, r.json()["id"])
            assert status["state"] == "done", status
            time.sleep(0.05)
            measured = pybullet_hand(virtual_avatar, z0)
            assert np.hypot(*(measured - hand)) < 1e-3, (hand, measured)
            arm = c.get("/arm").json()
            assert arm["source"] == "pybullet link state"
            assert np.hypot(*(np.array(arm["hand_m"]) - hand)) < 1e-3


def circle(center: tuple[float, float], radius: float, duration: float,
           n: int) -> list[dict[str, object]]:
    t = np.linspace(0, duration, n + 1)[1:]
    a = 2 * np.pi * t / duration
    return [{"t_s": float(ti), "hand_m": [center[0] + radius * float(np.cos(ai)),
                                          center[1] + radius * float(np.sin(ai))],
             "alpha_rad": 0.2 + 0.2 * float(np.sin(ai))} for ti, ai in zip(t, a, strict=True)]


def test_hand_trajectory_is_tracked_with_its_error_reported(client: httpx.Client,
                                                            fast_settings: Settings) -> None:
    limb = fast_settings.limb_model()
    start = client.post("/arm/pose", json={"hand_m": [0.26, 0.0], "alpha_rad": 0.2}).json()
    wait_trajectory(client, start["id"])
    points = circle((0.2, 0.0), 0.06, 2.0, 200)
    r = client.post("/arm/trajectories", json={"space": "hand", "points": points})
    assert r.status_code == 202, r.text
    assert r.json()["state"] == "running" and r.json()["n_points"] == 200
    status = wait_trajectory(client, r.json()["id"])
    assert status["state"] == "done", status
    assert status["progress"] == 1.0 and status["duration_s"] == 2.0
    # a 0.38 m/s circle: the servo lags by a few mm and the server says so
    assert 1e-4 < status["max_tracking_error_m"] < 0.02
    assert 0 < status["rms_tracking_error_m"] <= status["max_tracking_error_m"]
    assert status["final_error_rad"] < 2e-3
    arm = client.get("/arm").json()
    assert np.hypot(*(np.array(arm["hand_m"]) - points[-1]["hand_m"])) < 1e-3  # type: ignore
    q = inverse(limb, np.array(points[-1]["hand_m"]), points[-1]["alpha_rad"])  # type: ignore
    assert np.allclose(forward(limb, q).hand, points[-1]["hand_m"])  # type: ignore


def test_joint_trajectory_passes_its_points(client: httpx.Client) -> None:
    pts = [{"t_s": 0.5, "joints_rad": {"shoulder": 0.0, "elbow": 2.5, "wrist": 0.0}},
           {"t_s": 1.0, "joints_rad": {"shoulder": 0.3, "elbow": 2.8, "wrist": -0.3}}]
    r = client.post("/arm/trajectories", json={"space": "joint", "points": pts})
    assert r.status_code == 202, r.text
    assert wait_trajectory(client, r.json()["id"])["state"] == "done"
    joints = {j["name"]: j["position_rad"] for j in client.get("/joints").json()}
    assert np.allclose([joints["shoulder"], joints["elbow"], joints["wrist"]],
                       [0.3, 2.8, -0.3], atol=2e-3)


def long_trajectory() -> dict[str, object]:
    """Shoulder from home (−0.6) to 0.9 rad in 3 s, elbow opening: plenty of time to stop it."""
    return {"space": "joint", "points": [
        {"t_s": 3.0, "joints_rad": {"shoulder": 0.9, "elbow": 2.9, "wrist": 0.3}}]}


def still(c: httpx.Client, wait_s: float = 0.2) -> tuple[float, float]:
    a = c.get("/joints/shoulder").json()["position_rad"]
    time.sleep(wait_s)
    b = c.get("/joints/shoulder").json()["position_rad"]
    return a, b


def test_abort_halts_mid_motion(realtime_avatar: Avatar) -> None:
    with httpx.Client(base_url=realtime_avatar + "/v1") as c:
        r = c.post("/arm/trajectories", json=long_trajectory())
        traj = r.json()["id"]
        time.sleep(0.8)
        assert c.get("/joints/shoulder").json()["moving"]
        r = c.delete(f"/arm/trajectories/{traj}")
        assert r.status_code == 200 and r.json()["state"] == "aborted"
        assert 0.1 < r.json()["progress"] < 0.6
        time.sleep(0.1)
        a, b = still(c)
        assert abs(a - b) < 2e-3 and a < 0.5  # stopped, far from the end
        assert c.delete(f"/arm/trajectories/{traj}").status_code == 409
        assert c.get("/arm/trajectories/nope").status_code == 404
        # the arm takes new commands afterwards
        assert c.put("/joints/wrist", json={"position_rad": 0.0}).status_code == 202


def test_emergency_stop_halts_and_refuses_motion_until_released(realtime_avatar: Avatar) -> None:
    with httpx.Client(base_url=realtime_avatar + "/v1") as c:
        traj = c.post("/arm/trajectories", json=long_trajectory()).json()["id"]
        time.sleep(0.6)
        r = c.post("/stop")
        assert r.json() == {"estopped": True, "aborted": [traj]}
        status = c.get(f"/arm/trajectories/{traj}").json()
        assert status["state"] == "aborted" and status["reason"] == "emergency stop"
        time.sleep(0.1)
        a, b = still(c)
        assert abs(a - b) < 2e-3 and a < 0.5
        assert c.get("/health").json()["status"] == "stopped"
        for method, path, body in (
                ("PUT", "/joints/elbow", {"position_rad": 2.0}),
                ("POST", "/arm/pose", {"hand_m": [0.2, 0.0], "alpha_rad": 0.0}),
                ("POST", "/arm/trajectories", long_trajectory())):
            r = c.request(method, path, json=body)
            assert r.status_code == 409, (path, r.text)
            assert "emergency stop" in r.json()["message"]
        assert c.delete("/stop").json()["estopped"] is False
        assert c.put("/joints/elbow", json={"position_rad": 2.0}).status_code == 202


def test_one_trajectory_at_a_time(realtime_avatar: Avatar) -> None:
    with httpx.Client(base_url=realtime_avatar + "/v1") as c:
        traj = c.post("/arm/trajectories", json=long_trajectory()).json()["id"]
        r = c.put("/joints/wrist", json={"position_rad": 0.0})
        assert r.status_code == 409 and traj in r.json()["message"]
        r = c.post("/arm/trajectories", json=long_trajectory())
        assert r.status_code == 409
        c.delete(f"/arm/trajectories/{traj}")
