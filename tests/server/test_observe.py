"""The opponent observed, not read (issue 16 part 1): a withheld script, the sensor in the
telemetry, and an external tracker's poses in robot mode."""

from __future__ import annotations

import contextlib
import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from brain.predict import Observation, Predictor
from protocol.messages import OpponentObservation
from protocol.scenario import ObservationSpec, Scenario, load_scenario, scene_at
from protocol.settings import Settings
from server.backends import Backend
from server.backends.dynamixel import DynamixelBackend
from tests.conftest import CONFIG
from tests.server.conftest import (
    Avatar,
    dxl_settings_for,
    emulator_for,
    run_avatar,
    telemetry,
    with_avatar,
)

TOKEN = "tracker-secret"

# A script whose every number of the motion to come is distinctive: none of these strings may
# appear in anything a client receives while the script is withheld.
SECRETS = {"name": "zq-secret-bout", "description": "zq-hidden-plan",
           "numbers": ["0.61731", "0.73192", "8.59173", "0.43179", "0.04317", "0.06137",
                       "0.98761", "1.31719", "0.21773"]}


# a long wait per telemetry frame: building /openapi.json holds the server's event loop for a
# while on a loaded machine, and the frames must go on being read after it
RECV_S = 15.0

def secret_scenario() -> dict[str, Any]:
    return {
        "name": SECRETS["name"], "description": SECRETS["description"],
        "start": {"joints_rad": [-0.9, 2.0, 1.03]},
        "speeds": {"hand_m_s": 0.3, "wrist_rad_s": 2.0}, "horizon_s": 10.0,
        "objects": {
            "body": {"x_m": [0.74, 0.98], "y_m": [-1.40, 0.35],
                     "motion": {"kind": "keyframes", "frames": [
                         {"t_s": 0.0}, {"t_s": 0.98761, "offset_m": [-0.06137, 0.0]}]}},
            "blade": {"shape": "segment", "points_m": [[0.62, 0.15], [0.22, 0.45]],
                      "window_s": [0.2, 8.59173],
                      "motion": {"kind": "arc", "pivot_m": [0.61731, 0.21773],
                                 "angular_velocity_rad_s": 0.73192, "start_s": 0.2,
                                 "end_s": 8.59173}}},
        "after_parry": {"blade_exit_s": 0.04317, "renewal_s": 1.31719,
                        "body_motion": {"kind": "keyframes", "frames": [
                            {"t_s": 0.0}, {"t_s": 0.43179, "offset_m": [0.03, 0.0]}]}},
        "observation": {"noise_m": 0.004, "seed": 3},
    }


def leaks(text: str) -> list[str]:
    """The secrets found in ``text``."""
    found = [s for s in (SECRETS["name"], SECRETS["description"]) if s in text]
    return found + [n for n in SECRETS["numbers"] if n in text]


def test_the_leak_detector_finds_the_script() -> None:
    """The detector below can fail: the script itself, dumped, is full of secrets."""
    text = Scenario.model_validate(secret_scenario()).model_dump_json()
    assert set(leaks(text)) == {SECRETS["name"], SECRETS["description"], *SECRETS["numbers"]}


def every_read(c: httpx.Client) -> dict[str, str]:
    """The body of every GET route the API documents without path parameters, and of the
    page and the documentation themselves."""
    spec = c.get("/openapi.json").json()
    paths = [p for p, ops in spec["paths"].items() if "get" in ops and "{" not in p]
    assert "/v1/scene" in paths and "/v1/opponent" in paths and "/v1/events" in paths
    out = {"/openapi.json": json.dumps(spec)}
    for path in [*paths, "/", "/docs"]:
        if path.endswith(".png"):
            continue  # an image
        r = c.get(path)
        assert r.status_code < 500, (path, r.text)
        out[path] = r.text
    return out


@pytest.mark.parametrize("how", ["query", "settings"])
def test_no_route_gives_away_a_withheld_script(virtual_settings: Settings, how: str) -> None:
    # real time: the reads happen while the blade moves through P
    settings = with_avatar(virtual_settings, observe_only=how == "settings")
    params = {"observe_only": "true"} if how == "query" else {}
    with run_avatar(settings) as avatar, httpx.Client(base_url=avatar, timeout=10) as c, \
            telemetry(avatar, recv_timeout_s=RECV_S) as frames:
        put = c.put("/v1/scene", json=secret_scenario(), params=params)
        assert put.status_code == 200, put.text
        assert put.json()["name"] is None
        bodies = {"PUT /v1/scene": put.text}
        bodies.update({f"before: {k}": v for k, v in every_read(c).items()})
        bodies["POST /v1/scene/start"] = c.post("/v1/scene/start").text
        time.sleep(0.3)  # the clock runs; the blade is in P
        bodies.update({f"running: {k}": v for k, v in every_read(c).items()})
        time.sleep(0.3)
    assert any(f.get("opponent") and f["opponent"]["blade_m"] for f in frames), [
        (f["scene_t_s"], f.get("opponent")) for f in frames[-3:]]
    bodies.update({f"telemetry {i}": json.dumps(f) for i, f in enumerate(frames)})
    found = {k: leaks(v) for k, v in bodies.items() if leaks(v)}
    assert found == {}
    # the scene's status shows the sensor's present state (noisy), not the truth
    status = json.loads(bodies["running: /v1/scene"])
    assert status["name"] is None and status["blade_m"] is not None
    scenario = Scenario.model_validate(secret_scenario())
    truth = scene_at(scenario, status["t_s"], status["parry_times_s"])
    assert tuple(status["body_m"]) != pytest.approx(truth.body, abs=1e-6)
    assert tuple(status["body_m"]) == pytest.approx(
        scenario.observation.perturb(truth).body, abs=1e-12)


def test_without_observe_only_the_name_shows_and_the_state_is_exact(
        fast_settings: Settings) -> None:
    """The other side of the test above: the same checks see the script's name when it is not
    withheld (the detector works on these routes)."""
    with run_avatar(fast_settings) as avatar, httpx.Client(base_url=avatar, timeout=10) as c:
        assert c.put("/v1/scene", json=secret_scenario()).json()["name"] == SECRETS["name"]
        assert SECRETS["name"] in leaks(c.get("/v1/scene").text)
        scenario = Scenario.model_validate(secret_scenario())
        truth = scene_at(scenario, 0.0)
        assert tuple(c.get("/v1/scene").json()["body_m"]) == truth.body


def test_telemetry_carries_the_sensor_stamped_on_the_scene_clock(
        virtual_settings: Settings) -> None:
    """Real time: each frame's opponent is the scene at its own scene time through the
    scenario's noise — exactly (the same seeded draw) — and within a tick of the frame's
    scene clock."""
    data = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml").model_dump(mode="json")
    data["observation"] = {"noise_m": 0.004, "seed": 11}
    scenario = Scenario.model_validate(data)
    dt = 1.0 / virtual_settings.avatar.control_rate_hz
    with run_avatar(virtual_settings) as avatar, httpx.Client(base_url=avatar + "/v1",
                                                              timeout=10) as c:
        with telemetry(avatar, recv_timeout_s=RECV_S) as frames:
            assert c.put("/scene", json=data, params={"observe_only": "true"}).status_code == 200
            c.post("/scene/start")
            time.sleep(1.0)
        parries = c.get("/scene").json()["parry_times_s"]
    seen = [f for f in frames if f.get("opponent") and f["scene_t_s"] is not None
            and f["scene_t_s"] > 0]
    assert len(seen) > 20
    with_blade = 0
    for f in seen:
        o = OpponentObservation.model_validate(f["opponent"])
        assert o.source == "simulation"
        assert abs(o.t_s - f["scene_t_s"]) <= dt + 1e-9
        expected = ObservationSpec(noise_m=0.004, seed=11).perturb(
            scene_at(scenario, o.t_s, [p for p in parries if p <= o.t_s]))
        truth = scene_at(scenario, o.t_s, [p for p in parries if p <= o.t_s])
        assert o.body_m == pytest.approx(expected.body, abs=1e-12)
        assert o.body_m != pytest.approx(truth.body, abs=1e-6)  # the noise is there ...
        assert np.abs(np.subtract(o.body_m, truth.body)).max() < 6 * 0.004  # ... at its size
        if expected.blade is None:
            assert o.blade_m is None
        else:
            with_blade += 1
            assert np.asarray(o.blade_m) == pytest.approx(expected.blade, abs=1e-12)
    assert with_blade > 5
    times = [f["opponent"]["t_s"] for f in seen]
    assert times == sorted(times)


# ------------------------------------------------------------------------------- the tracker


def record(path: Path, scenario: Scenario, t0: float, t1: float, rate_hz: float) -> None:
    """A recorded motion: the opponent at ``rate_hz``, one JSON observation per line."""
    with path.open("w") as f:
        for t in np.arange(t0, t1, 1.0 / rate_hz):
            state = scene_at(scenario, float(t))
            f.write(OpponentObservation(
                t_s=float(t) - t0, body_m=state.body,
                blade_m=None if state.blade is None else [tuple(p) for p in state.blade.tolist()],
            ).model_dump_json() + "\n")


def play(url: str, path: Path, token: str) -> list[dict[str, Any]]:
    """A tracker client: post each recorded pose at its time (real time); the answers."""
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    answers = []
    with httpx.Client(base_url=url + "/v1", timeout=10,
                      headers={"Authorization": f"Bearer {token}"}) as c:
        start = time.monotonic()
        for obs in lines:
            delay = obs["t_s"] - (time.monotonic() - start)
            if delay > 0:
                time.sleep(delay)
            r = c.post("/opponent", json=obs)
            assert r.status_code == 200, r.text
            answers.append(r.json())
    return answers


@contextlib.contextmanager
def robot_with_token() -> Iterator[Avatar]:
    with emulator_for(dxl_settings_for(1.0)) as emu:
        settings = dxl_settings_for(1.0, emu.port)

        def factory(s: Settings) -> Backend:
            return DynamixelBackend(s, reconnect_interval_s=0.05)

        with run_avatar(settings, factory, token=TOKEN) as url:
            url.emulator = emu
            yield url


def test_a_tracker_plays_a_recorded_motion_and_the_brain_sees_it_in_telemetry(
        tmp_path: Path) -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    recording = tmp_path / "bout.jsonl"
    record(recording, scenario, 0.5, 1.1, 100.0)  # 60 poses; the attack starts at 0.1 s
    posted = [json.loads(line) for line in recording.read_text().splitlines()]
    with robot_with_token() as robot:
        with httpx.Client(base_url=robot + "/v1", timeout=10) as c:
            # no simulator in robot mode, and no pose yet
            assert c.get("/scene").status_code == 503
            assert c.get("/opponent").json() is None
            # the tracker's route is a command: it needs the token
            assert c.post("/opponent", json=posted[0]).status_code == 401
            assert c.post("/opponent", json=posted[0],
                          headers={"Authorization": "Bearer wrong"}).status_code == 403
            assert c.delete("/opponent").status_code == 401
        with telemetry(robot, recv_timeout_s=RECV_S) as frames:
            answers = play(robot, recording, TOKEN)
            time.sleep(0.1)
        assert [a["accepted"] for a in answers] == list(range(1, len(posted) + 1))
        with httpx.Client(base_url=robot + "/v1", timeout=10,
                          headers={"Authorization": f"Bearer {TOKEN}"}) as c:
            # time goes forward: the same instant again is refused, naming t_s
            r = c.post("/opponent", json=posted[-1])
            assert r.status_code == 422 and r.json()["detail"][0]["field"] == "t_s"
            bad = {**posted[0], "t_s": 9.0, "body_m": [0.9, 0.7, -1.4, 0.35]}
            r = c.post("/opponent", json=bad)
            assert r.status_code == 422 and "body_m" in r.json()["message"]
            assert c.delete("/opponent").status_code == 200  # a new bout: the clock restarts
            assert c.post("/opponent", json=posted[0]).status_code == 200
    # every observation in telemetry is one that was posted, in order, marked as tracked
    got = [f["opponent"] for f in frames if f.get("opponent")]
    assert len(got) > 20
    by_time = {p["t_s"]: p for p in posted}
    for o in got:
        assert o["source"] == "tracker"
        sent = by_time[o["t_s"]]
        assert o["body_m"] == sent["body_m"] and o["blade_m"] == sent["blade_m"]
    times = [o["t_s"] for o in got]
    assert times == sorted(times)
    # and the brain predicts from them as from the simulated ones: the arc of the script
    p = Predictor()
    last = None
    for o in got:
        if o["t_s"] != last:
            p.add(Observation.of(OpponentObservation.model_validate(o)))
            last = o["t_s"]
    assert p.prediction is not None and p.prediction.blade is not None
    assert p.prediction.blade.kind == "arc"
    assert p.prediction.blade.omega == pytest.approx(0.6, abs=1e-6)


def test_a_tracker_cannot_post_while_a_simulated_scene_plays_the_opponent(
        client: httpx.Client) -> None:
    data = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml").model_dump(mode="json")
    assert client.put("/scene", json=data).status_code == 200
    r = client.post("/opponent", json={"t_s": 0.1, "blade_m": [[0.5, 0.1]]})
    assert r.status_code == 409 and r.json()["detail"][0]["field"] == "scene"
    assert client.get("/opponent").json()["source"] == "simulation"
    assert client.delete("/scene").status_code == 200
    assert client.post("/opponent", json={"t_s": 0.1, "blade_m": [[0.5, 0.1]]}).status_code \
        == 200
    assert client.get("/opponent").json()["blade_m"] == [[0.5, 0.1]]


def test_a_refused_scene_leaves_the_withheld_one_withheld(fast_settings: Settings) -> None:
    """A PUT /v1/scene?observe_only=false refused (409: a trajectory runs on the scene's clock)
    must not change how the scene that stays is shown: before, the flag was set on the old
    scene before the PUT was checked, and GET /v1/scene then gave its name (a review found it)."""
    with run_avatar(fast_settings) as avatar, httpx.Client(base_url=avatar, timeout=10) as c:
        assert c.put("/v1/scene", json=secret_scenario(),
                     params={"observe_only": "true"}).status_code == 200
        joints = {j["name"]: j["position_rad"] for j in c.get("/v1/joints").json()}
        traj = c.post("/v1/arm/trajectories", json={
            "space": "joint", "start_with_scene": True,
            "points": [{"t_s": 5.0, "joints_rad": joints}]})
        assert traj.status_code == 202, traj.text
        refused = c.put("/v1/scene", json=secret_scenario(), params={"observe_only": "false"})
        assert refused.status_code == 409, refused.text
        assert leaks(c.get("/v1/scene").text) == []
        c.delete(f"/v1/arm/trajectories/{traj.json()['id']}")
