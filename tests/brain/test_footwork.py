"""Footwork (issue 10): the subject's shoulder moves on its base; the maps see the objects
relative to the moving shoulder."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brain.handspace import labels_at, occupancy
from brain.handspace.occupancy import object_speeds
from brain.lattice import ATTACK, Lattice
from protocol.scenario import load_scenario, parse_scenario, scene_at, scene_relative_to_shoulder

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
