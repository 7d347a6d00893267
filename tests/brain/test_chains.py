"""Chains of one, three and four motifs by beam search: the chosen chain replays in
continuous time as planned (its parries in order, then the hit, nothing else)."""

from __future__ import annotations

import numpy as np
import pytest

from brain.chains import MAX_STEPS, ChainPlan, beam_chains
from brain.contact import classify, physical_tolerance
from brain.lattice import ATTACK, DEFENCE, FREE, Lattice
from brain.strategy import JointTrajectory, joint_speeds, parry_riposte
from protocol.kinematics import forward
from protocol.scenario import Scenario, load_scenario, scene_at
from tests.conftest import CONFIG

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml


def replay(plan: JointTrajectory, scenario: Scenario, thick: bool = True
           ) -> list[tuple[float, int]]:
    """Where the joined trajectory's contacts begin, on the scene after the parries that have
    happened: ``(t, label)`` each time a contact begins. Parries are checked with the bodies'
    thickness (as planned), and so is everything after them with ``thick`` (what the planner's
    verification asks: nothing unintended before the intended contact); without, everything
    after the last parry's 50 ms is checked on the bare lines (where the hit is timed)."""
    pts = forward(scenario.limb_model(), plan.joints_rad).points()
    last = plan.parry_times_s[-1] if plan.parry_times_s else -1.0
    out: list[tuple[float, int]] = []
    before = FREE
    for i, t in enumerate(plan.t_s):
        parries = [p for p in plan.parry_times_s if t > p]
        tol = physical_tolerance() if thick or t <= last + 0.05 else 0.0
        label, _ = classify(pts[i], scene_at(scenario, float(t), parries), tol)
        if int(label) not in (FREE, before):
            out.append((float(t), int(label)))
        before = int(label)
    return out


def check_executable(result: ChainPlan, scenario: Scenario, n_parries: int) -> None:
    assert result.best >= 0 and result.trajectory is not None, result.rejected[:5]
    plan = result.trajectory
    assert len(plan.parry_times_s) == n_parries and len(result.legs) == n_parries + 1
    contacts = replay(plan, scenario)
    assert [c[1] for c in contacts] == [DEFENCE] * n_parries + [ATTACK], contacts
    for (t, _), p in zip(contacts, plan.parry_times_s, strict=False):
        assert t == pytest.approx(p, abs=1e-9)
    # the hit, on the bare lines: the first touch of the body once the parries' 50 ms are
    # past (the foil's side may come within its thickness of the body sooner: measured on
    # the four-motif chain, 30 ms after its last parry and 115 ms before the hit)
    last = plan.parry_times_s[-1] if plan.parry_times_s else -1.0
    hits = [t for t, label in replay(plan, scenario, thick=False)
            if label == ATTACK and t > last + 0.05]
    assert hits and hits[0] == pytest.approx(plan.hit_time_s, abs=2e-3), hits
    assert contacts[-1][0] <= plan.hit_time_s + 2e-3
    for leg in result.legs:
        assert (joint_speeds(leg.trajectory) <= LIMITS).all()
    assert plan.t_s[0] == 0.0 and (np.diff(plan.t_s) > 0).all()
    chosen = result.chosen()
    kinds = [m["kind"] for m in chosen["motifs"]]  # type: ignore[attr-defined]
    assert kinds == ["defence"] * n_parries + ["attack"]


def test_a_direct_attack_is_a_chain_of_one() -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "static-target.yaml")
    result = beam_chains(scenario, 1, joint_speed_limits=LIMITS)
    assert result.first is None and result.prefixes == [()]
    check_executable(result, scenario, 0)
    # the attack is the earliest of A1 that executes: nothing in A1 is much earlier
    g = result.m1.arrival[result.m1.attack]
    assert result.attack is not None and result.attack[1] <= np.quantile(g, 0.05)


@pytest.fixture(scope="module")
def renewed() -> Scenario:
    return load_scenario(CONFIG / "scenarios" / "renewed-attack.yaml")


@pytest.mark.slow
def test_parry_the_renewed_attack_then_riposte(renewed: Scenario) -> None:
    # the whole of D1: samples of 60 cells (with either order) and of 100 find no chain
    # about as often as one (the deep, crisp first parries of the creeping blade are few,
    # docs/occupancy.md)
    result = beam_chains(renewed, 3, beam=2, joint_speed_limits=LIMITS)
    assert result.first is not None and len(result.first.d1) > 300
    # the beam: two prefixes of one parry, each extended by at most two defence pieces
    assert 1 <= len(result.prefixes) <= 4 and all(len(p) == 2 for p in result.prefixes)
    assert result.maps >= len(result.prefixes)
    check_executable(result, renewed, 2)
    p1, p2 = result.trajectory.parry_times_s  # type: ignore[union-attr]
    # the second parry meets the renewed attack, which starts 0.5 s after the first
    assert p2 >= p1 + renewed.after_parry.renewal_s - 1e-9  # type: ignore[operator]


@pytest.mark.slow
def test_three_parries_then_riposte_when_the_opponent_holds_its_ground(
        renewed: Scenario) -> None:
    # with its step back after each parry the opponent is out of reach after three (the
    # ripostes found need over 20 rad/s at the shoulder); standing its ground, it is not
    holding = renewed.model_copy(update={"after_parry": renewed.after_parry.model_copy(
        update={"body_motion": None})})
    result = beam_chains(holding, 4, beam=2, sample=24, joint_speed_limits=LIMITS)
    assert all(len(p) == 3 for p in result.prefixes)
    check_executable(result, holding, 3)


def test_without_a_renewed_attack_there_is_nothing_to_parry_twice() -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    result = beam_chains(scenario, 3, beam=2, sample=12, joint_speed_limits=LIMITS)
    assert result.first is not None and (result.first.n_defences == 0).all()
    assert result.prefixes == [] and result.best == -1 and result.trajectory is None
    assert result.chosen()["motifs"] == []


def test_chain_lengths_beyond_the_search_are_refused() -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "static-target.yaml")
    for steps in (0, MAX_STEPS + 1):
        with pytest.raises(ValueError, match="steps: .* 1 to 4 motifs"):
            beam_chains(scenario, steps)
    with pytest.raises(ValueError, match="beam"):
        beam_chains(scenario, 3, beam=0)


def test_joint_trajectory_json_round_trip_and_the_two_step_format() -> None:
    plan = JointTrajectory(np.array([0.0, 0.5, 1.0]), np.zeros((3, 3)), np.zeros((3, 2)),
                           np.zeros(3), (0.4, 0.7), 0.9)
    back = JointTrajectory.from_json(plan.to_json())
    assert back.parry_times_s == (0.4, 0.7) and back.parry_time_s == 0.4
    old = plan.to_json()
    del old["parry_times_s"]
    old["parry_time_s"] = 0.4
    assert JointTrajectory.from_json(old).parry_times_s == (0.4,)
    old["parry_time_s"] = None
    assert JointTrajectory.from_json(old).parry_times_s == ()


def test_two_motifs_are_the_parry_riposte() -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    lat = Lattice(scenario.limb_model(), 16, 16)
    direct = parry_riposte(scenario, lattice=lat, sample=12, joint_speed_limits=LIMITS)
    plan = beam_chains(scenario, 2, lattice=lat, sample=12, joint_speed_limits=LIMITS)
    assert plan.steps == 2 and plan.best == direct.best >= 0
    np.testing.assert_array_equal(plan.compound, direct.compound)
    assert plan.trajectory is not None and direct.trajectory is not None
    np.testing.assert_array_equal(plan.trajectory.joints_rad, direct.trajectory.joints_rad)
    assert [m["kind"] for m in plan.chosen()["motifs"]] == ["defence", "attack"]  # type: ignore[attr-defined]
