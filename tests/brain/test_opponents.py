"""The seeded generator of opponents (brain/opponents.py, issue 16 part 5)."""

from __future__ import annotations

import numpy as np
import pytest

from brain import opponents as opp
from protocol.scenario import Scenario, load_scenario, scene_at
from tests.conftest import CONFIG

BASE = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")


@pytest.mark.parametrize("family", opp.FAMILIES)
def test_every_family_gives_valid_repeatable_scenarios_on_the_brains_side(
        family: opp.Family) -> None:
    seen = set()
    for seed in range(10):
        o = opp.generate(family, seed, BASE)
        # a valid scenario: it survives the wire (dump, validate) unchanged
        assert Scenario.model_validate(o.scenario.model_dump(mode="json")) == o.scenario
        assert opp.generate(family, seed, BASE) == o  # the same seed, the same opponent
        assert (o.scenario.limb, o.scenario.start, o.scenario.speeds) == (
            BASE.limb, BASE.start, BASE.speeds)
        assert o.parryable == (family != "flash")
        blade = o.scenario.objects.blade
        assert blade is not None
        seen.add(tuple(blade.points_m[0]))
    assert len(seen) == 10  # different seeds, different opponents


def test_arcs_come_from_above_turning_down_and_from_below_turning_up() -> None:
    for seed in range(10):
        above = opp.generate("arc-above", seed, BASE).scenario.objects.blade
        below = opp.generate("arc-below", seed, BASE).scenario.objects.blade
        assert above is not None and below is not None
        assert above.motion is not None and above.motion.kind == "arc"
        assert below.motion is not None and below.motion.kind == "arc"
        assert above.motion.angular_velocity_rad_s > 0 > below.motion.angular_velocity_rad_s
        assert min(p[1] for p in above.points_m) > 0 > max(p[1] for p in below.points_m)
        assert scene_at(opp.generate("arc-below", seed, BASE).scenario,
                        below.window_s[0] + 0.3).blade[1][1] > below.points_m[1][1]  # type: ignore[index]
        # the tip (second point) goes down for the attack from above, up from below
        lo = above.window_s[0]
        s = opp.generate("arc-above", seed, BASE).scenario
        tip0, tip1 = scene_at(s, lo).blade[1], scene_at(s, lo + 0.3).blade[1]  # type: ignore[index]
        assert tip1[1] < tip0[1]


def test_the_speeds_start_times_and_pivots_vary_within_their_stated_ranges() -> None:
    omegas, starts, pivots = [], [], []
    for seed in range(30):
        b = opp.generate("arc-above", seed, BASE).scenario.objects.blade
        assert b is not None and b.motion is not None and b.motion.kind == "arc"
        omegas.append(b.motion.angular_velocity_rad_s)
        starts.append(b.window_s[0])
        pivots.append(b.motion.pivot_m)
    assert opp.ARC_SPEED_RAD_S[0] <= min(omegas) and max(omegas) <= opp.ARC_SPEED_RAD_S[1]
    assert opp.ATTACK_START_S[0] <= min(starts) and max(starts) <= opp.ATTACK_START_S[1]
    assert np.ptp(omegas) > 0.5 and np.ptp(starts) > 0.3 and np.ptp(np.array(pivots)[:, 1]) > 0.1


def test_bodies_step_in_step_back_or_stand() -> None:
    steps = {opp.generate("thrust", seed, BASE).body_step for seed in range(30)}
    assert steps == {"in", "back", "none"}
    for seed in range(30):
        o = opp.generate("arc-above", seed, BASE)
        body = o.scenario.objects.body
        assert body is not None
        x_end = scene_at(o.scenario, 3.0).body[0]  # type: ignore[index]
        moved = x_end - body.x_m[0]
        assert {"in": moved < 0, "back": moved > 0, "none": moved == 0}[o.body_step]


def test_thrusts_translate_towards_the_subject() -> None:
    for seed in range(10):
        s = opp.generate("thrust", seed, BASE).scenario
        b = s.objects.blade
        assert b is not None
        lo, hi = b.window_s
        p0, p1 = scene_at(s, lo).blade, scene_at(s, lo + 0.5).blade
        assert p0 is not None and p1 is not None
        d = p1 - p0
        assert np.allclose(d[0], d[1])  # a translation
        assert d[0][0] < 0  # towards the subject (x1 decreases)


def test_time_to_touch_on_an_analytic_case() -> None:
    """A vertical blade coming down at 1 m/s onto the upper arm's shoulder end: it touches
    when its lower end is the arm's radius plus the blade's above the shoulder."""
    data = BASE.model_dump(mode="json")
    data["objects"] = {"blade": {"shape": "segment", "points_m": [[0.0, 0.5], [0.0, 1.0]],
                                 "window_s": [0.0, 2.0],
                                 "motion": {"kind": "keyframes", "frames": [
                                     {"t_s": 0.0}, {"t_s": 1.0, "offset_m": [0.0, -1.0]}]}}}
    s = Scenario.model_validate(data)
    t = opp.time_to_touch(s, until_s=0.6)
    assert t is not None
    from protocol.bodies import BLADE_RADIUS_M, SEGMENT_RADIUS_M
    # the arm goes down-forward from the shoulder: nothing of it is above the shoulder
    assert t == pytest.approx(0.5 - SEGMENT_RADIUS_M["upper_arm"] - BLADE_RADIUS_M, abs=1.5e-3)
    # and a blade that passes far away never touches
    data["objects"]["blade"]["points_m"] = [[2.0, 0.5], [2.0, 1.0]]
    assert opp.time_to_touch(Scenario.model_validate(data), step_s=5e-3) is None


def test_a_flash_cannot_be_parried_in_time_and_the_other_families_can() -> None:
    """The flash touches the arm within FLASH_HIT_S of entering P (before a third 50 Hz frame
    of it exists); the other families leave the brain at least PARRY_TIME_S."""
    for seed in range(15):
        s = opp.generate("flash", seed, BASE).scenario
        assert s.objects.blade is not None
        t = opp.time_to_touch(s, until_s=0.1)
        assert t is not None and t - s.objects.blade.window_s[0] <= opp.FLASH_HIT_S, seed
    for family in ("arc-above", "arc-below", "thrust"):
        for seed in range(8):
            s = opp.generate(family, seed, BASE).scenario  # type: ignore[arg-type]
            assert s.objects.blade is not None
            t = opp.time_to_touch(s, step_s=2e-3, until_s=opp.PARRY_TIME_S)
            assert t is None or t - s.objects.blade.window_s[0] >= opp.PARRY_TIME_S, (
                family, seed, t)


def test_an_unknown_family_is_refused_by_name() -> None:
    with pytest.raises(ValueError, match="family: 'lunge'"):
        opp.generate("lunge", 0, BASE)  # type: ignore[arg-type]


def test_opponents_cycles_the_families() -> None:
    got = opp.opponents(8, 5, BASE)
    assert [o.family for o in got] == list(opp.FAMILIES) * 2
    assert got == opp.opponents(8, 5, BASE)
