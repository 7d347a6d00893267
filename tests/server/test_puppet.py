"""Issue 16 part 7: a person plays the opponent. The puppet blade (``PUT /v1/scene?puppet=
true``, ``PUT /v1/scene/puppet``): a rigid body moved towards each posted pose no faster than
the cap, judged by PyBullet like any opponent, withheld like an observed scene; bad poses
refused naming the field and the reason. The bout's annotation (``/v1/bout``)."""

from __future__ import annotations

import math
import time
from itertools import pairwise
from typing import Any

import httpx
import numpy as np
import pytest

from protocol.messages import PUPPET_DELAY_S, PUPPET_REACH_M, PUPPET_SPEED_M_S
from protocol.scenario import load_scenario
from server.scene import Puppet, _rigid_step
from tests.conftest import CONFIG
from tests.server.conftest import telemetry

LENGTH_M = 0.5


def _segment(c: tuple[float, float], a: float, length: float = LENGTH_M) -> np.ndarray:
    u = length / 2 * np.array([math.cos(a), math.sin(a)])
    return np.array([np.asarray(c) - u, np.asarray(c) + u])


def _max_point_move(p: np.ndarray, q: np.ndarray, samples: int = 201) -> float:
    """Brute force: the largest distance any point of the blade moved between poses p and q
    (``(2, 2)``), over points sampled along it."""
    s = np.linspace(0.0, 1.0, samples)[:, None]
    return float(np.hypot(*((p[0] + s * (p[1] - p[0])) - (q[0] + s * (q[1] - q[0]))).T).max())


# ------------------------------------------------------------------------------ the rigid step


@pytest.mark.parametrize("seed", range(20))
def test_the_rigid_step_caps_every_point_and_keeps_the_blade_rigid(seed: int) -> None:
    """Random pose pairs: each step moves no point (brute force along the blade) more than the
    cap, keeps the length, and reaches the target in the number of steps the bound allows;
    a step within the cap lands exactly on the target."""
    rng = np.random.default_rng(seed)
    pose = _segment(tuple(rng.uniform(-1, 1, 2)), rng.uniform(-math.pi, math.pi))
    target = _segment(tuple(rng.uniform(-1, 1, 2)), rng.uniform(-math.pi, math.pi))
    cap = PUPPET_SPEED_M_S * 0.01
    for _ in range(10_000):
        nxt = _rigid_step(pose, target, cap)
        assert _max_point_move(pose, nxt) <= cap + 1e-12
        assert float(np.hypot(*(nxt[1] - nxt[0]))) == pytest.approx(LENGTH_M, abs=1e-12)
        if np.array_equal(nxt, target):
            break
        # capped: it did move, at least a third of the cap (the bound |Δc| + |Δθ|·L/2 is at
        # most 3 times the true largest displacement), not a crawl
        assert _max_point_move(pose, nxt) >= cap / 3 - 1e-12
        pose = nxt
    else:
        raise AssertionError("never reached the target")
    small = _segment((0.1, 0.2), 0.3)
    near = _segment((0.1 + 0.3 * cap, 0.2), 0.3 + 0.1 * cap)
    assert np.array_equal(_rigid_step(small, near, cap), near)


def test_the_rigid_step_of_a_pure_translation_and_a_pure_rotation_is_exactly_the_cap() -> None:
    cap = 0.02
    a = _segment((0.0, 0.0), 0.4)
    moved = _rigid_step(a, a + np.array([1.0, 0.0]), cap)
    assert np.allclose(moved - a, [[cap, 0.0], [cap, 0.0]], atol=1e-15)
    turned = _rigid_step(a, _segment((0.0, 0.0), 0.4 + 1.0), cap)
    # the tips (L/2 from the centre) move by the cap; the centre stays
    assert np.linalg.norm(turned[1] - a[1]) == pytest.approx(cap, rel=1e-3)
    assert np.allclose(turned.mean(axis=0), 0.0, atol=1e-15)
    # the short way round: from +170° to -170° turns 20° through 180°, not 340°
    b = _segment((0.0, 0.0), math.radians(170))
    t = _rigid_step(b, _segment((0.0, 0.0), math.radians(-170)), 1.0)
    assert np.allclose(t, _segment((0.0, 0.0), math.radians(190)), atol=1e-12)


def test_the_puppet_enters_where_posted_leaves_on_null_and_a_parry_beats_it_out() -> None:
    p = Puppet(length_m=LENGTH_M)
    assert p.step(0.0) is None
    pose = _segment((0.5, 0.2), 2.0)
    p.set(pose.tolist())
    assert np.array_equal(p.step(0.01), pose)  # enters P at once, where it is posted
    p.set(_segment((1.5, 0.2), 2.0).tolist())
    moved = p.step(0.02)
    assert moved is not None and _max_point_move(pose, moved) == pytest.approx(
        PUPPET_SPEED_M_S * 0.01)
    p.parried = True
    assert p.step(0.03) is None
    p.set(pose.tolist())
    assert p.step(0.04) is None  # beaten out for the rest of the pass
    p.set(None)
    assert p.step(0.05) is None and not p.parried
    p.set(pose.tolist())
    assert np.array_equal(p.step(0.06), pose)  # the next pass
    assert p.accepted == 5


def _played(stamped: bool, seed: int) -> list[tuple[float, float]]:
    """As the live page posts: 0.4 s of null poses (the blade out of P, every 20 ms), then a
    swing posted every 20 ms (angle = 0.6 rad/s × stamp), each arriving 0–60 ms late at
    random, stepped at 100 Hz: (control time, the blade's angle) of every tick it moved."""
    rng = np.random.default_rng(seed)
    p = Puppet(length_m=LENGTH_M)
    sent = [(0.02 * i, 0.02 * i + 1.0 + rng.uniform(0.0, 0.06)) for i in range(-20, 50)]
    arrivals = sorted(sent, key=lambda x: x[1])  # a late one may be overtaken: refused then
    out, last = [], None
    ticks = np.arange(1.0, 2.5, 0.01)
    k = 0
    for t in ticks:
        while k < len(arrivals) and arrivals[k][1] <= t:
            stamp, arrival = arrivals[k]
            k += 1
            pose = None if stamp < 0 else _segment((0.5, 0.2), 0.6 * stamp).tolist()
            try:
                p.set(pose, stamp + 1.0 if stamped else None, arrival)
            except Exception:  # noqa: BLE001 - an overtaken stamp, refused (tested below)
                continue
        pose = p.step(float(t))
        if pose is not None:
            a = math.atan2(*(pose[1] - pose[0])[::-1])
            if last is None or a != last:
                out.append((float(t), a))
            last = a
    return out


@pytest.mark.parametrize("seed", range(5))
def test_the_jitter_buffer_plays_the_persons_motion_on_the_persons_clock(seed: int) -> None:
    """Stamped, the swing is played at its own pace, one fixed delay behind (every angle
    within one tick of 0.6 rad/s × (t − delay)); played on arrival, the same poses are off
    by up to the network's jitter (the reference the buffer must beat)."""
    stamped = _played(True, seed)
    assert len(stamped) > 30
    lag = [t - a / 0.6 for t, a in stamped]
    # one delay: PUPPET_DELAY_S behind the earliest arrival, up to what the 20 null poses'
    # least delay leaves of the estimator's error (between two poses the blade is
    # interpolated, so a tick's phase adds nothing)
    assert max(lag) - min(lag) <= 0.01 + 1e-9, (min(lag), max(lag))
    assert 1.0 + PUPPET_DELAY_S - 1e-9 <= min(lag) <= 1.0 + PUPPET_DELAY_S + 0.03, min(lag)
    unstamped = _played(False, seed)
    lag_u = [t - a / 0.6 for t, a in unstamped]
    assert max(lag_u) - min(lag_u) > 0.03, (min(lag_u), max(lag_u))  # on arrival: jittered


def test_poses_too_late_for_the_buffer_are_counted() -> None:
    p = Puppet(length_m=LENGTH_M)
    p.set(None, 0.0, 1.0)  # the offset: 1.0 s
    p.set(_segment((0.5, 0.2), 0.0).tolist(), 0.02, 1.02 + PUPPET_DELAY_S / 2)  # in time
    assert p.late == 0
    p.set(_segment((0.5, 0.2), 0.0).tolist(), 0.04, 1.04 + 2 * PUPPET_DELAY_S)  # too late
    assert p.late == 1 and p.status().late == 1


def test_a_stamp_must_increase() -> None:
    p = Puppet(length_m=LENGTH_M)
    p.set(_segment((0.5, 0.2), 0.0).tolist(), 1.0, 0.0)
    with pytest.raises(Exception, match="must be later") as err:
        p.set(_segment((0.5, 0.2), 0.0).tolist(), 1.0, 0.01)
    assert getattr(err.value, "field", None) == "t_s"


# -------------------------------------------------------------------------------- the routes


def _shipped() -> dict[str, Any]:
    """The shipped scenario, with a horizon the fast loop does not reach in a test."""
    data = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml").model_dump(mode="json")
    data["horizon_s"] = 600.0
    return data


def _refused(r: httpx.Response, status: int, field: str, words: str) -> None:
    assert r.status_code == status, r.text
    body = r.json()
    fields = [d["field"] for d in body["detail"]]
    assert any(field in f for f in fields), body
    assert words in r.text, body


def test_a_pose_needs_a_puppet_scene(client: httpx.Client) -> None:
    pose = {"blade_m": _segment((0.5, 0.2), 2.0).tolist()}
    _refused(client.put("/scene/puppet", json=pose), 409, "scene", "no scene is loaded")
    assert client.put("/scene", json=_shipped()).status_code == 200
    assert client.get("/scene").json()["puppet"] is False
    _refused(client.put("/scene/puppet", json=pose), 409, "scene", "follows its script")
    no_blade = _shipped()
    no_blade["objects"]["blade"] = None
    _refused(client.put("/scene", json=no_blade, params={"puppet": "true"}), 422,
             "objects.blade", "needs a blade")
    assert client.get("/scene").json()["puppet"] is False  # the refused load left it


def test_bad_poses_are_refused_naming_the_field(client: httpx.Client) -> None:
    assert client.put("/scene", json=_shipped(), params={"puppet": "true"}).status_code == 200
    good = _segment((0.5, 0.2), 2.0)
    far = good + np.array([PUPPET_REACH_M + 0.5, 0.0])
    _refused(client.put("/scene/puppet", json={"blade_m": far.tolist()}), 422, "blade_m",
             "within 3 m")
    short = _segment((0.5, 0.2), 2.0, LENGTH_M - 0.05)
    _refused(client.put("/scene/puppet", json={"blade_m": short.tolist()}), 422, "blade_m",
             "rigid")
    _refused(client.put("/scene/puppet", json={"blade_m": good[:1].tolist()}), 422,
             "blade_m", "segment")
    _refused(client.put("/scene/puppet", json={"blade_m": [[0, 0]] * 3}), 422, "blade_m", "")
    _refused(client.put("/scene/puppet", json={}), 422, "blade_m", "")
    _refused(client.put("/scene/puppet", json={"blade_m": None, "speed": 9}), 422, "speed", "")
    r = client.put("/scene/puppet", content=b'{"blade_m": [[NaN, 0.1], [0.2, 0.3]]}',
                   headers={"content-type": "application/json"})
    assert r.status_code == 422, r.text
    r = client.put("/scene/puppet", content=b'{"blade_m": ', headers={
        "content-type": "application/json"})
    assert r.status_code == 422, r.text
    _refused(client.put("/scene/puppet", json={"blade_m": None, "t_s": -1.0}), 422, "t_s", "")
    # nothing of it was taken, and the server goes on
    assert client.put("/scene/puppet", json={"blade_m": good.tolist(), "t_s": 5.0}).json()[
        "accepted"] == 1
    _refused(client.put("/scene/puppet", json={"blade_m": good.tolist(), "t_s": 4.0}), 422,
             "t_s", "must be later")
    assert client.get("/health").status_code == 200


def test_the_puppet_blade_moves_at_most_at_the_cap_and_the_scene_is_withheld(
        realtime_avatar: str) -> None:
    """Posted far away, the blade travels there over ticks, no point of it faster than the
    cap in the telemetry's observations (scene clock; real time, for frames along the way);
    GET /v1/scene gives no name and no script; a null pose takes it out of P."""
    with httpx.Client(base_url=realtime_avatar + "/v1", timeout=10) as client:
        _travel(client, realtime_avatar)


def _travel(client: httpx.Client, virtual_avatar: str) -> None:
    r = client.put("/scene", json=_shipped(), params={"puppet": "true"})
    assert r.status_code == 200 and r.json()["name"] is None and r.json()["puppet"] is True
    assert r.json()["blade_m"] is None  # out of P until posed
    assert client.post("/scene/start").status_code == 200
    # both clear of the limb, and so is the way between
    a, b = _segment((1.3, 0.4), 2.0), _segment((1.3, -0.6), 0.5)
    with telemetry(virtual_avatar) as frames:
        assert client.put("/scene/puppet", json={"blade_m": a.tolist()}).json()["in_plane"] \
            is not None
        _wait_for(client, a)
        assert client.put("/scene/puppet", json={"blade_m": b.tolist()}).status_code == 200
        _wait_for(client, b)
    seen = [(f["opponent"]["t_s"], np.asarray(f["opponent"]["blade_m"])) for f in frames
            if f.get("opponent") and f["opponent"]["blade_m"] is not None]
    assert len(seen) > 10
    speeds = [_max_point_move(p, q) / (t1 - t0) for (t0, p), (t1, q) in pairwise(seen)
              if t1 > t0]
    assert max(speeds) <= PUPPET_SPEED_M_S * 1.001, max(speeds)
    assert max(speeds) >= 0.9 * PUPPET_SPEED_M_S  # it did travel at the cap, not jump
    status = client.get("/scene").json()
    assert status["name"] is None and np.allclose(status["blade_m"], b)
    assert "keyframes" not in client.get("/scene").text
    client.put("/scene/puppet", json={"blade_m": None})
    deadline = time.monotonic() + 5
    while client.get("/scene").json()["blade_m"] is not None:
        assert time.monotonic() < deadline
        time.sleep(0.01)


def _wait_for(client: httpx.Client, pose: np.ndarray, timeout_s: float = 10) -> None:
    deadline = time.monotonic() + timeout_s
    while True:
        blade = client.get("/scene").json()["blade_m"]
        if blade is not None and np.allclose(blade, pose, atol=1e-9):
            return
        assert time.monotonic() < deadline, blade
        time.sleep(0.01)


def test_the_puppet_blade_on_the_foil_is_a_parry_and_is_beaten_out(
        client: httpx.Client) -> None:
    """A pose across the foil: PyBullet reports the parry (the foil on the blade), the blade
    leaves P, further poses of the pass are ignored; a null pose starts the next pass. And a
    pose clear of the limb reports nothing (the test can fail both ways)."""
    assert client.put("/scene", json=_shipped(), params={"puppet": "true"}).status_code == 200
    assert client.post("/scene/start").status_code == 200
    seen = client.get("/opponent").json()
    assert seen["blade_m"] is None and seen["body_m"] is not None  # no blade in P yet
    hand, tip = _foil(client)
    clear = _segment((1.6, 0.4), 1.0)  # beyond the body, far from the limb
    client.put("/scene/puppet", json={"blade_m": clear.tolist()})
    time.sleep(0.3)
    assert [e for e in client.get("/events").json() if e["object"] == "blade"] == []
    client.put("/scene/puppet", json={"blade_m": None})
    mid = (hand + tip) / 2
    d = tip - hand
    across = _segment(tuple(mid), math.atan2(d[1], d[0]) + math.pi / 2)
    st = client.put("/scene/puppet", json={"blade_m": across.tolist()}).json()
    assert st["parried"] is False
    deadline = time.monotonic() + 5
    while not (events := [e for e in client.get("/events").json() if e["kind"] == "defence"]):
        assert time.monotonic() < deadline, "no parry"
        time.sleep(0.01)
    assert events[0]["link"] == "foil" and events[0]["object"] == "blade"
    st = client.put("/scene/puppet", json={"blade_m": across.tolist()}).json()
    assert st["parried"] is True and st["in_plane"] is False
    assert client.get("/scene").json()["blade_m"] is None
    client.put("/scene/puppet", json={"blade_m": None})
    client.put("/scene/puppet", json={"blade_m": clear.tolist()})
    _wait_for(client, clear)  # the next pass
    assert client.put("/scene/puppet", json={"blade_m": clear.tolist()}).json()["parried"] \
        is False


def _foil(client: httpx.Client) -> tuple[np.ndarray, np.ndarray]:
    """The hand and the foil's tip now, m (from a telemetry frame)."""
    base = str(client.base_url).removesuffix("/v1/").removesuffix("/v1")
    with telemetry(base) as frames:
        deadline = time.monotonic() + 5
        while not frames:
            assert time.monotonic() < deadline
            time.sleep(0.01)
    return np.asarray(frames[-1]["hand_m"]), np.asarray(frames[-1]["tip_m"])


# ---------------------------------------------------------------------------------- the bout


def test_the_bout_annotation_is_kept_and_refused_when_bad(client: httpx.Client) -> None:
    assert client.get("/bout").json() is None
    note = {"bout": 1, "phase": "streamed", "budget_s": 0.25, "detection_t_s": 0.66,
            "decision_latency_s": 0.12, "predicted_kind": "arc",
            "predicted_blade": [{"t_s": 0.7, "blade_m": [[0.6, 0.1], [0.2, 0.4]]}],
            "chain": [{"t_s": 0.9, "hand_m": [0.2, 0.0], "tip_m": [0.6, 0.2]}],
            "planned_parry_s": 0.95, "planned_hit_s": 1.6}
    r = client.put("/bout", json=note)
    assert r.status_code == 200, r.text
    assert client.get("/bout").json()["decision_latency_s"] == 0.12
    _refused(client.put("/bout", json={**note, "phase": "asleep"}), 422, "phase", "")
    _refused(client.put("/bout", json={**note, "decision_latency_s": -1}), 422,
             "decision_latency_s", "")
    _refused(client.put("/bout", json={**note, "chain": note["chain"] * 65}), 422, "chain", "")
    _refused(client.put("/bout", json={**note, "bout": 0}), 422, "bout", "")
    assert client.get("/bout").json()["phase"] == "streamed"  # the refused ones changed nothing
    assert client.delete("/bout").status_code == 204
    assert client.get("/bout").json() is None
