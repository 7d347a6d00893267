"""The virtual scene over a real server: a scenario's opponent in PyBullet, moving on the shared
scene clock, and the contacts classified as in SPEC section 4."""

from __future__ import annotations

from typing import Any

import httpx
import numpy as np
import pytest

from protocol.kinematics import Limb, inverse
from protocol.scenario import Body
from protocol.settings import Settings
from server.scene import KINDS, RawContact, SceneRunner
from tests.server.conftest import wait_trajectory

GUARD = (0.15, 0.0)  # hand, m: the foil held level at shoulder height, tip at (0.60, 0)


def level(limb: Limb, hand: tuple[float, float]) -> float:
    """The wrist angle α that holds the foil horizontal with the hand at ``hand`` (eq 16)."""
    q = inverse(limb, np.array(hand), 0.0, check_limits=False)
    return float(q[0] + np.pi - q[1])


def scenario(**objects: Any) -> dict[str, Any]:
    return {"name": "test", "start": {"joints_rad": [-0.9, 2.0, 0.59]},
            "speeds": {"hand_m_s": 1.0, "wrist_rad_s": 6.0}, "horizon_s": 2.0,
            "objects": objects}


def en_garde(c: httpx.Client, limb: Limb) -> None:
    r = c.post("/arm/pose", json={"hand_m": GUARD, "alpha_rad": level(limb, GUARD)})
    assert wait_trajectory(c, r.json()["id"])["state"] == "done"


def hold(limb: Limb, duration: float) -> dict[str, Any]:
    """A trajectory that keeps the guard for ``duration`` s on the scene's clock."""
    return {"space": "hand", "start_with_scene": True,
            "points": [{"t_s": duration, "hand_m": GUARD, "alpha_rad": level(limb, GUARD)}]}


def test_a_lunge_at_the_body_is_an_attack_with_its_height_and_lethality(
        client: httpx.Client, fast_settings: Settings) -> None:
    limb = fast_settings.limb_model()
    en_garde(c := client, limb)
    body = {"x_m": [0.62, 0.86], "y_m": [-1.40, 0.35]}
    status = c.put("/scene", json=scenario(body=body)).json()
    assert status["loaded"] and not status["running"] and status["body_m"] == [0.62, 0.86,
                                                                               -1.4, 0.35]
    # the hand goes forward 11 cm in 1 s, the foil level: the tip reaches 0.62 m at t ≈ 0.18 s
    xs = 0.15 + 0.11 * np.arange(1, 51) / 50
    points = [{"t_s": 0.02 * (i + 1), "hand_m": [float(x), 0.0],
               "alpha_rad": level(limb, (float(x), 0.0))} for i, x in enumerate(xs)]
    traj = c.post("/arm/trajectories", json={"space": "hand", "points": points,
                                             "start_with_scene": True}).json()
    assert wait_trajectory(c, traj["id"])["state"] == "done"
    events = c.get("/events").json()
    assert [(e["kind"], e["object"], e["link"]) for e in events] == [("attack", "body", "foil")]
    hit = events[0]
    assert hit["trajectory_id"] == traj["id"]
    assert hit["t_s"] == pytest.approx(0.18, abs=0.04)  # scene time = the trajectory's time
    assert hit["point_m"][0] == pytest.approx(0.62, abs=1e-3)
    assert hit["height_m"] == pytest.approx(0.0, abs=0.01)  # ± the foil's radius
    fraction = (0.0 + 1.40) / 1.75
    assert hit["height_fraction"] == pytest.approx(fraction, abs=0.01)
    expected = float(Body.model_validate(body).lethality_at(hit["height_fraction"]))
    assert hit["lethality"] == pytest.approx(expected, abs=1e-12)
    assert hit["lethality"] == pytest.approx(fraction / 0.85, abs=0.015)  # default profile
    assert hit["foil_fraction"] > 0.95
    assert c.get("/events", params={"since": hit["seq"]}).json() == []


def test_a_blade_coming_down_on_the_foil_is_a_parry_and_the_opponent_reacts(
        client: httpx.Client, fast_settings: Settings) -> None:
    limb = fast_settings.limb_model()
    en_garde(c := client, limb)
    # the blade, a vertical segment at x1 = 0.5 m, comes down 1 m/s from x2 = 0.4 m (lower
    # end); it meets the foil (radius 5 mm, blade 4 mm) at t = (0.4 − 0.009)/1 ≈ 0.39 s
    blade = {"shape": "segment", "points_m": [[0.5, 0.4], [0.5, 0.6]], "window_s": [0.1, 1.5],
             "motion": {"kind": "keyframes", "frames": [
                 {"t_s": 0.0}, {"t_s": 0.5, "offset_m": [0.0, -0.5]}]}}
    body = {"x_m": [0.7, 0.9], "y_m": [-1.4, 0.35]}
    after = {"blade_exit_s": 0.0, "body_motion": {"kind": "keyframes", "frames": [
        {"t_s": 0.0}, {"t_s": 0.2, "offset_m": [0.1, 0.0]}]}}
    assert c.put("/scene", json={**scenario(body=body, blade=blade),
                                 "after_parry": after}).status_code == 200
    traj = c.post("/arm/trajectories", json=hold(limb, 1.0)).json()
    assert wait_trajectory(c, traj["id"])["state"] == "done"
    events = c.get("/events").json()
    assert [(e["kind"], e["object"]) for e in events] == [("defence", "blade")]
    parry = events[0]
    assert parry["t_s"] == pytest.approx(0.391, abs=0.015)
    assert parry["point_m"][0] == pytest.approx(0.5, abs=1e-3)
    assert parry["foil_fraction"] == pytest.approx((0.5 - 0.15) / 0.45, abs=0.01)
    scene = c.get("/scene").json()
    assert scene["parry_time_s"] == parry["t_s"]
    assert scene["blade_m"] is None  # deflected out of P at once
    assert scene["body_m"][0] == pytest.approx(0.8)  # and the opponent stepped back 10 cm


def test_a_blade_on_the_forearm_is_a_hit_on_the_subject(client: httpx.Client,
                                                        fast_settings: Settings) -> None:
    limb = fast_settings.limb_model()
    en_garde(c := client, limb)
    # a point blade (the opponent's foil crossing P) at x1 = 0.11 m comes down at 0.6 m/s from
    # x2 = 0.3 m; the forearm, elbow (0.075, −0.13) to hand (0.15, 0), is there at x2 ≈ −0.07
    blade = {"shape": "point", "points_m": [[0.11, 0.3]], "window_s": [0.0, 1.0],
             "motion": {"kind": "keyframes", "frames": [
                 {"t_s": 0.0}, {"t_s": 1.0, "offset_m": [0.0, -0.6]}]}}
    c.put("/scene", json=scenario(blade=blade))
    traj = c.post("/arm/trajectories", json=hold(limb, 1.2)).json()
    assert wait_trajectory(c, traj["id"])["state"] == "done"
    events = c.get("/events").json()
    assert [(e["kind"], e["link"]) for e in events] == [("hit", "forearm")]
    # the forearm's top at x1 = 0.11: x2 = −0.13 + 0.035/0.075·0.13 + 0.025/cos(60°) ≈ −0.019
    assert events[0]["point_m"][1] == pytest.approx(-0.019, abs=0.01)
    assert events[0]["t_s"] == pytest.approx((0.3 + 0.019 - 0.004) / 0.6, abs=0.03)


def test_scene_errors(client: httpx.Client) -> None:
    bad = scenario(blade={"shape": "segment", "points_m": [[0.5, 0.4], [0.5, 0.6]],
                          "window_s": [1.0, 0.5]})
    r = client.put("/scene", json=bad)
    assert r.status_code == 422 and r.json()["detail"][0]["field"] == "objects.blade"
    assert "must leave after it" in r.json()["message"]
    assert client.post("/scene/start").status_code == 409
    assert client.get("/scene").json() == {
        "loaded": False, "name": None, "running": False, "t_s": 0.0, "horizon_s": None,
        "parry_time_s": None, "parry_times_s": [], "body_m": None, "blade_m": None,
        "puppet": False}
    r = client.get("/render.png", params={"width": 160, "height": 120})
    assert r.status_code == 200 and r.content[:8] == b"\x89PNG\r\n\x1a\n"


def contact(link: int, obj: str, x2: float = 0.0) -> RawContact:
    return RawContact(link, obj, (0.62, x2), (0.62, x2))


def test_runner_classifies_and_counts_one_event_per_episode() -> None:
    from protocol.scenario import Scenario

    runner = SceneRunner()
    runner.use(Scenario.model_validate(scenario(
        body={"x_m": [0.62, 0.86], "y_m": [-1.4, 0.35]},
        blade={"shape": "point", "points_m": [[0.3, 0.0]], "window_s": [0.0, 2.0]},
        obstacles=[{"shape": "point", "points_m": [[0.2, 0.2]]}])))
    runner.start_clock(10.0, None)
    assert runner.running(10.5) and not runner.running(12.5)
    hand, tip = (0.15, 0.0), (0.6, 0.0)

    def kinds(contacts: list[RawContact], t: float) -> list[tuple[str, str, str]]:
        return [(e.kind, e.link, e.object) for e in runner.classify(contacts, t, tip, hand)]

    # the tip zone on the body is an attack, and the foil's side there is the same touch
    assert kinds([contact(2, "body"), contact(3, "body")], 10.1) == [("attack", "foil", "body")]
    assert kinds([contact(2, "body"), contact(3, "body")], 10.11) == []  # the same episode
    assert kinds([], 10.12) == []
    assert kinds([contact(3, "body")], 10.13) == []  # back within 50 ms: still the same
    assert kinds([], 10.15) == []
    assert kinds([contact(3, "body")], 10.4) == [("attack", "foil", "body")]  # a new one
    # the foil's side alone, the arm on the body, anything on an obstacle: block
    assert kinds([contact(2, "body"), contact(1, "body"), contact(0, "obstacles[0]")],
                 11.0) == [("block", "foil", "body"), ("block", "forearm", "body"),
                           ("block", "upper_arm", "obstacles[0]")]
    # the blade: on the arm a hit, on the foil a parry that switches the scene
    assert runner.parry_times_s == []
    assert kinds([contact(0, "blade"), contact(2, "blade")], 11.2) == [
        ("hit", "upper_arm", "blade"), ("defence", "foil", "blade")]
    assert runner.parry_times_s == [pytest.approx(1.2)]
    assert set(KINDS) == {"attack", "defence", "hit", "block"}


def test_runner_records_a_parry_per_renewed_attack() -> None:
    from protocol.scenario import Scenario

    runner = SceneRunner()
    runner.use(Scenario.model_validate({
        **scenario(blade={"shape": "point", "points_m": [[0.3, 0.0]], "window_s": [0.0, 0.5]}),
        "after_parry": {"blade_exit_s": 0.1, "renewal_s": 0.3}}))
    runner.start_clock(0.0, None)
    hand, tip = (0.15, 0.0), (0.6, 0.0)

    def kinds(contacts: list[RawContact], t: float) -> list[str]:
        return [e.kind for e in runner.classify(contacts, t, tip, hand)]

    assert kinds([contact(2, "blade")], 0.2) == ["defence"]
    assert kinds([], 0.21) == []
    # the parried blade is still in the plane for 0.1 s: a new touch of it is no new parry
    assert kinds([contact(2, "blade")], 0.28) == ["defence"]
    assert runner.parry_times_s == [pytest.approx(0.2)]
    state = runner.state_at(0.35)
    assert state is not None and state.blade is None  # gone until the renewal, at 0.5 s
    state = runner.state_at(0.55)
    assert state is not None and state.blade is not None
    assert kinds([], 0.6) == []
    assert kinds([contact(2, "blade")], 0.7) == ["defence"]
    assert runner.parry_times_s == [pytest.approx(0.2), pytest.approx(0.7)]
    status = runner.status(0.8)
    assert status.parry_time_s == pytest.approx(0.2) and len(status.parry_times_s) == 2


def test_obstacles_of_every_shape_and_a_block(client: httpx.Client,
                                              fast_settings: Settings) -> None:
    limb = fast_settings.limb_model()
    en_garde(c := client, limb)  # the foil lies along x2 = 0 from x1 = 0.15 to 0.60 m
    obstacles = [{"shape": "rect", "points_m": [[0.30, -0.02], [0.34, 0.02]]},
                 {"shape": "segment", "points_m": [[0.0, 0.5], [0.2, 0.6]]},
                 {"shape": "point", "points_m": [[-0.3, -0.3]]}]
    status = c.put("/scene", json=scenario(obstacles=obstacles))
    assert status.status_code == 200, status.text
    traj = c.post("/arm/trajectories", json=hold(limb, 0.2)).json()
    assert wait_trajectory(c, traj["id"])["state"] == "done"
    events = c.get("/events").json()
    # one episode: it began when the scene appeared and went on when its clock started
    assert [(e["kind"], e["link"], e["object"]) for e in events] == [
        ("block", "foil", "obstacles[0]")]
    assert 0.30 - 0.005 <= events[0]["point_m"][0] <= 0.34 + 0.005
    assert c.get("/render.png", params={"width": 64, "height": 48}).status_code == 200
    assert c.delete("/scene").json()["loaded"] is False
