"""Footwork (issue 10): the subject's shoulder moves on its base; the maps see the objects
relative to the moving shoulder."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from brain.handspace import cell_geometry, labels_at, occupancy
from brain.handspace.occupancy import object_speed, object_speeds, obstacle_speed, sample_times
from brain.lattice import ATTACK, BLOCK, FREE, Lattice
from protocol.scenario import (
    Scenario,
    SceneState,
    load_scenario,
    parse_scenario,
    scene_at,
    scene_relative_to_shoulder,
)
from protocol.settings import load_settings
from tests.brain.naive import naive_labels
from tests.brain.test_handspace import plain_and_coherent_labels
from tests.server.conftest import run_avatar, wait_trajectory, with_avatar
from tests.server.test_scene import en_garde, level

CONFIG = Path(__file__).resolve().parents[2] / "config"


@pytest.fixture(scope="module")
def advance() -> tuple:
    s = load_scenario(CONFIG / "scenarios" / "advance.yaml")
    return s, Lattice(s.limb_model(), 10, 8)


def test_the_scene_relative_to_the_shoulder_is_shifted_by_the_footwork(advance: tuple) -> None:
    s, _ = advance
    assert s.shoulder_offset(0.0) == 0.0 and s.shoulder_offset(0.4) == pytest.approx(0.1)
    piste, seen = scene_at(s, 0.8), scene_relative_to_shoulder(s, 0.8)
    assert piste.body is not None and seen.body is not None
    assert seen.body == pytest.approx((piste.body[0] - 0.2, piste.body[1] - 0.2,
                                       piste.body[2], piste.body[3]))


def test_an_advance_makes_a_target_out_of_reach_reachable(advance: tuple) -> None:
    s, lat = advance
    static = s.model_copy(update={"footwork": None})
    assert not np.any(occupancy(static, lat).label == ATTACK)
    assert not np.any(labels_at(s, lat, 0.1) == ATTACK)  # not yet advanced
    occ = occupancy(s, lat)
    assert np.any(occ.label == ATTACK)
    assert np.any(labels_at(s, lat, 0.8) == ATTACK)
    # no attack before the shoulder has come within reach (0.85 − 0.75 = 0.1 m: at t = 0.4 s)
    assert occ.t_start[occ.label == ATTACK].min() > 0.25  # less the cells' tolerance


def test_the_map_equals_the_static_one_with_the_objects_shifted_by_the_displacement(
        advance: tuple) -> None:
    s, lat = advance
    # the same relative motion, as the body's own: it steps towards a motionless subject
    moved = parse_scenario({
        **s.model_dump(exclude={"footwork"}),
        "objects": {"body": {**s.objects.body.model_dump(exclude={"motion"}),  # type: ignore
                             "motion": {"kind": "keyframes", "frames": [
                                 {"t_s": 0.2, "offset_m": [0.0, 0.0]},
                                 {"t_s": 0.6, "offset_m": [-0.2, 0.0]}]}}}})
    assert object_speeds(s) == object_speeds(moved) == (0.0, pytest.approx(0.5))
    a, b = occupancy(s, lat), occupancy(moved, lat)
    for field in ("offsets", "t_start", "t_end", "label", "height"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field), err_msg=field)
    for t in (0.0, 0.35, 0.5, 1.0):
        np.testing.assert_array_equal(labels_at(s, lat, t), labels_at(moved, lat, t))


def _walking_among_obstacles(speed: float = 0.5) -> Scenario:
    """A subject advancing 0.2 m at ``speed`` past three static obstacles (a point ahead of
    the foil, a segment above, a rectangle at the feet) and a stepping body; no blade, so the
    scene of each time window is exactly the scene at its sample."""
    return parse_scenario({
        "name": "obstacles", "limb": {"upper_arm_m": 0.15, "forearm_m": 0.15, "foil_m": 0.45},
        "start": {"joints_rad": [-0.9, 2.0, 0.59]},
        "speeds": {"hand_m_s": 1.0, "wrist_rad_s": 6.0}, "horizon_s": 0.6,
        "objects": {
            "body": {"x_m": [0.9, 1.14], "y_m": [-1.4, 0.35], "motion": {
                "kind": "keyframes", "frames": [{"t_s": 0.0, "offset_m": [0.0, 0.0]},
                                                {"t_s": 0.6, "offset_m": [-0.03, 0.0]}]}},
            "obstacles": [{"shape": "point", "points_m": [[0.62, -0.05]]},
                          {"shape": "segment", "points_m": [[0.2, 0.42], [0.55, 0.3]]},
                          {"shape": "rect", "points_m": [[0.3, -0.5], [0.45, -0.38]]}]},
        "footwork": {"frames": [{"t_s": 0.1, "offset_m": 0.0},
                                {"t_s": 0.1 + 0.2 / speed, "offset_m": 0.2}]}})


def _relative_reference(s: Scenario, lat: Lattice, times: np.ndarray, extra: float
                        ) -> list[np.ndarray]:
    """The NumPy brute force at each time, on the scene as the shoulder sees it, computed
    here from the piste's scene and the footwork (not through the occupancy's own scenes)."""
    geo = cell_geometry(lat)
    out = []
    for t in times:
        piste = scene_at(s, float(t))
        dx = s.shoulder_offset(float(t))
        assert piste.body is not None
        seen = SceneState(t=float(t), body=(piste.body[0] - dx, piste.body[1] - dx,
                                            piste.body[2], piste.body[3]), blade=None,
                          obstacles=[(k, p - np.array([dx, 0.0])) for k, p in piste.obstacles])
        out.append(naive_labels(geo, seen, extra)[0])
    return out


def test_static_obstacles_move_with_the_footwork_and_match_the_reference() -> None:
    """With footwork an obstacle stands still on the piste and moves relative to the shoulder:
    the occupancy equals the brute force on the shoulder's scene at every time sample."""
    s = _walking_among_obstacles()
    lat = Lattice(s.limb_model(), 10, 8)
    geo = cell_geometry(lat)
    # the obstacles move at the footwork's speed, the body at its own plus the footwork's
    assert obstacle_speed(s) == pytest.approx(0.5)
    assert object_speed(s) == pytest.approx(0.5 + 0.05)
    occ = occupancy(s, lat)
    times, dt = sample_times(s, lat, 0.0, s.horizon_s)
    want = _relative_reference(s, lat, times, object_speed(s) * dt / 2)
    changed = 0
    for t, ref in zip(times, want, strict=True):
        np.testing.assert_array_equal(occ.labels_at(float(t), lat.shape).ravel()[geo.cells],
                                      ref, err_msg=f"t = {t}")
    for a, b in zip(want, want[1:], strict=False):
        changed += int(((a == BLOCK) != (b == BLOCK)).sum())
    assert changed > 0, "the obstacles' cells never change: a vacuous comparison"
    # one instant, no time inflation
    for t in (0.0, 0.3, 0.6):
        ref = _relative_reference(s, lat, np.array([t]), 0.0)[0]
        np.testing.assert_array_equal(labels_at(s, lat, t).ravel()[geo.cells], ref)
    # the piste's obstacles seen from a shoulder 0.2 m ahead are 0.2 m nearer
    static = s.model_copy(update={"footwork": None})
    assert (labels_at(s, lat, 0.6) != labels_at(static, lat, 0.6)).any()


def test_obstacles_carried_past_by_a_fast_advance_never_tunnel() -> None:
    """A 2 m/s advance: brute force with 5 sub-samples per time window (no time inflation)
    finds no contact the occupancy lacks; the time-coherent driver gives the plain one's
    labels."""
    s = _walking_among_obstacles(speed=2.0)
    lat = Lattice(s.limb_model(), 10, 8)
    geo = cell_geometry(lat)
    occ = occupancy(s, lat)
    times, dt = sample_times(s, lat, 0.0, s.horizon_s)
    assert dt * object_speed(s) <= 0.5 * lat.cell_m * (1 + 1e-9)
    for t in times:
        sub = np.linspace(max(0.0, t - dt / 2), min(s.horizon_s, t + dt / 2), 5)
        fine = np.any([r != FREE for r in _relative_reference(s, lat, sub, 0.0)], axis=0)
        assert (occ.labels_at(float(t), lat.shape).ravel()[geo.cells][fine] != FREE).all()
    plain, coherent = plain_and_coherent_labels(s, lat)
    np.testing.assert_array_equal(coherent, plain)
    assert (plain == BLOCK).any()


def test_the_avatar_agrees_an_attack_exists_only_after_the_advance(advance: tuple) -> None:
    """The brain's map (objects relative to the moving shoulder) and the Avatar's scene (the
    body on the piste, the limb carried by its base) agree on the same configuration."""
    s, _ = advance
    limb = s.limb_model(CONFIG / "scenarios")
    lat = Lattice(limb, 16, 16)
    # a lunge with the foil held level: the cell nearest hand (0.24, 0), tip near x1 = 0.69 m
    cell = lat.nearest((0.24, 0.0), level(limb, (0.24, 0.0)))
    hand, alpha = lat.config(*cell)
    assert labels_at(s, lat, 0.0)[cell] != ATTACK
    assert labels_at(s, lat, 1.0)[cell] == ATTACK  # after the 0.2 m advance
    settings = with_avatar(load_settings(CONFIG / "virtual.toml"), realtime=False)
    for advance_m, expected in ((0.0, []), (0.2, [("attack", "body")])):
        with run_avatar(settings) as url, httpx.Client(base_url=url + "/v1", timeout=10) as c:
            en_garde(c, limb)
            c.put("/scene", json=s.model_dump(mode="json", exclude={"footwork", "limb"}))
            c.post("/scene/start")
            if advance_m:
                c.post("/base/move", json={"distance_m": advance_m})
                deadline = time.monotonic() + 10
                while c.get("/base").json()["moving"]:
                    assert time.monotonic() < deadline
                    time.sleep(0.01)
            r = c.post("/arm/pose", json={"hand_m": [float(hand[0]), float(hand[1])],
                                          "alpha_rad": alpha})
            assert wait_trajectory(c, r.json()["id"])["state"] == "done"
            events = [(e["kind"], e["object"]) for e in c.get("/events").json()]
            assert events == expected, (advance_m, events)


# ------------------------------------------------------------- parry, advance, riposte


def _shifted_static(s: Scenario, dx: float) -> Scenario:
    """``s`` without footwork, with the body and the blade (its points and its pivot) moved by
    ``dx`` along x1: the scene a motionless subject would see."""
    objs = s.objects
    assert objs.body is not None and objs.blade is not None and objs.blade.motion is not None
    body = objs.body.model_dump()
    body["x_m"] = [x + dx for x in objs.body.x_m]
    blade = objs.blade.model_dump()
    blade["points_m"] = [[p[0] + dx, p[1]] for p in objs.blade.points_m]
    blade["motion"]["pivot_m"] = [objs.blade.motion.pivot_m[0] + dx,  # type: ignore[union-attr]
                                  objs.blade.motion.pivot_m[1]]  # type: ignore[union-attr]
    return parse_scenario({**s.model_dump(exclude={"footwork"}),
                           "objects": {"body": body, "blade": blade}})


def test_advance_riposte_the_advance_brings_the_body_into_reach() -> None:
    """config/scenarios/advance-riposte.yaml: without the advance the body is never within
    the foil's reach, before or after a parry, and no cell is ever an attack; with it, the
    first map and the map after a parry have attack cells. At every instant the labels are
    those of a motionless subject whose opponent stands nearer by the shoulder's offset."""
    s = load_scenario(CONFIG / "scenarios" / "advance-riposte.yaml")
    limb = s.limb_model()
    reach = limb.upper_arm + limb.forearm + limb.foil
    static = s.model_copy(update={"footwork": None})
    for tp in (None, 0.9, 1.2, 1.5):
        for t in np.linspace(0.0, s.horizon_s, 401):
            body = scene_at(static, float(t), tp).body
            assert body is not None and body[0] >= reach + 0.08 - 1e-9
    lat = Lattice(limb, 10, 8)
    tp = 1.2  # a parry during the advance (0.8–1.8 s)
    for label, occ_static, occ in (
            ("first map", occupancy(static, lat), occupancy(s, lat)),
            ("after a parry", occupancy(static, lat, parry_time=tp, t_from=tp),
             occupancy(s, lat, parry_time=tp, t_from=tp))):
        assert not np.any(occ_static.label == ATTACK), label
        assert np.any(occ.label == ATTACK), label
        assert occ.t_start[occ.label == ATTACK].min() > 0.8, label  # not before the advance
    for t, parry in ((0.5, None), (1.0, None), (1.3, 1.2), (2.5, 1.2)):
        dx = s.shoulder_offset(t)
        np.testing.assert_array_equal(labels_at(s, lat, t, parry),
                                      labels_at(_shifted_static(s, -dx), lat, t, parry),
                                      err_msg=f"t = {t}")
    assert (labels_at(s, lat, 2.5, 1.2) == ATTACK).any()
    assert not (labels_at(static, lat, 2.5, 1.2) == ATTACK).any()


def test_the_lunge_goes_from_rest_to_rest_within_its_acceleration() -> None:
    """``brain.footwork.lunge``: the analytic rest-to-rest profile at its keyframes, the
    speed changes between segments never more than a·step (a = 4·L/T²), a base with that
    acceleration following it within a·step²/8, and ``footwork_from`` the same motion on a
    later clock."""
    from brain.footwork import footwork_deviation_bound, footwork_from, lunge

    fw = lunge(0.15, 1.2, start_s=0.7)
    t = np.array([f.t_s for f in fw.frames])
    x = np.array([f.offset_m for f in fw.frames])
    u = (t - 0.7) / 1.2
    np.testing.assert_allclose(x, 0.15 * np.where(u <= 0.5, 2 * u**2, 1 - 2 * (1 - u)**2),
                               atol=1e-12)
    assert x[0] == 0.0 and x[-1] == pytest.approx(0.15) and t[-1] == pytest.approx(1.9)
    v = np.concatenate([[0.0], np.diff(x) / np.diff(t), [0.0]])
    a = 4 * 0.15 / 1.2**2
    assert np.abs(np.diff(v)).max() <= a * 0.05 * (1 + 1e-9)
    assert v.max() == pytest.approx(2 * 0.15 / 1.2, rel=0.05)
    assert footwork_deviation_bound(fw, a) <= a * 0.05**2 / 8 * (1 + 1e-9)
    later = footwork_from(fw, 1.0)
    for s in np.linspace(0.0, 1.5, 31):
        assert later.offset(s) == pytest.approx(fw.offset(1.0 + s), abs=1e-12)
    assert footwork_from(fw, 5.0).frames[0].offset_m == pytest.approx(0.15)
    for bad in ((0.0, 1.0), (0.1, -1.0), (float("nan"), 1.0), (0.1, float("inf"))):
        with pytest.raises(ValueError, match="must be a positive, finite number"):
            lunge(*bad)
