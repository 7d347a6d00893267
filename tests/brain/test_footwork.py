"""Footwork (issue 10): the subject's shoulder moves on its base; the maps see the objects
relative to the moving shoulder."""

from __future__ import annotations

import time
from pathlib import Path

import httpx
import numpy as np
import pytest

from brain.handspace import labels_at, occupancy
from brain.handspace.occupancy import object_speeds
from brain.lattice import ATTACK, Lattice
from protocol.scenario import load_scenario, parse_scenario, scene_at, scene_relative_to_shoulder
from protocol.settings import load_settings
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


def test_footwork_with_obstacles_is_refused(advance: tuple) -> None:
    s, lat = advance
    with_obstacle = parse_scenario({**s.model_dump(), "objects": {
        **s.objects.model_dump(), "obstacles": [{"shape": "point", "points_m": [[0.3, 0.5]]}]}})
    with pytest.raises(ValueError, match="footwork"):
        occupancy(with_obstacle, lat)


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
