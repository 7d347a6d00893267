"""The two-step parry–riposte (section 3.3) on the example scenario, the exact reaction
occupancy, and the choice of riposte on a case worked out by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from brain.contact import classify, physical_tolerance
from brain.fitness import PRESETS, Motivation
from brain.gcm import MapResult, compute_map
from brain.handspace import occupancy
from brain.lattice import ATTACK, DEFENCE, FREE, Lattice
from brain.strategy import (
    ParryRiposte,
    ReactionOccupancies,
    attack_lethality,
    features_at_maximum,
    joint_speeds,
    parry_riposte,
    rechoose,
    riposte_order,
    second_map_features,
    shift_invariant_from,
    shifted,
)
from protocol.kinematics import forward
from protocol.scenario import Scenario, load_scenario, scene_at
from tests.conftest import CONFIG

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml


@pytest.fixture(scope="module")
def scenario() -> Scenario:
    return load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")


@pytest.fixture(scope="module")
def result(scenario: Scenario) -> ParryRiposte:
    """The whole strategy: every cell of D1 at r = K = 32 (about a minute on two cores)."""
    return parry_riposte(scenario, joint_speed_limits=LIMITS)


@pytest.mark.slow
def test_d1_and_a2_non_empty_and_features_peak_apart(result: ParryRiposte) -> None:
    assert len(result.d1) > 100
    assert (result.features.n_attacks > 0).sum() > 100
    peaks = features_at_maximum(result)
    cells = list(peaks.values())
    assert len(set(cells)) == 3, peaks  # three different motifs of D1
    spread = max(math.dist(a, b) for a in cells for b in cells)
    assert spread >= 5, peaks  # and not neighbours: different parts of D1
    f = result.features.features()
    assert (f >= 0).all() and (f <= 1).all()
    assert result.features.versatility.max() == 1.0  # eq 24 is relative to the largest A2
    assert result.features.imminence.min() == 0.0  # eq 22 is 0 at the slowest riposte


@pytest.mark.slow
def test_chosen_chain_parries_first_hits_second_touches_nothing_else(
    result: ParryRiposte, scenario: Scenario
) -> None:
    assert result.best >= 0 and result.trajectory is not None
    plan = result.trajectory
    limb = scenario.limb_model()
    pts = forward(limb, plan.joints_rad).points()
    contacts = []
    for i, t in enumerate(plan.t_s):
        parry = plan.parry_time_s if t > plan.parry_time_s else None
        label, _ = classify(pts[i], scene_at(scenario, float(t), parry),
                            physical_tolerance() if t <= plan.parry_time_s + 0.05 else 0.0)
        if int(label) != FREE and (not contacts or contacts[-1][1] != int(label)):
            contacts.append((float(t), int(label)))
    assert [c[1] for c in contacts][:2] == [DEFENCE, ATTACK], contacts
    assert contacts[0][0] == pytest.approx(plan.parry_time_s, abs=1e-9)
    assert contacts[1][0] == pytest.approx(plan.hit_time_s, abs=2e-3)
    for leg in result.legs:
        assert (joint_speeds(leg.trajectory) <= LIMITS).all()
    # one continuous motion: no step faster than the joints allow (each step's own Δq/Δt:
    # where the legs meet, samples may lie 0.5 ms apart, so the largest step of the whole
    # chain over its shortest interval is no speed of the arm)
    step = (np.abs(np.diff(plan.joints_rad, axis=0)) / np.diff(plan.t_s)[:, None]).max(axis=0)
    assert (step <= np.array(LIMITS) * 1.001).all(), step
    assert plan.t_s[0] == 0.0 and (np.diff(plan.t_s) > 0).all()


@pytest.mark.slow
def test_another_motivation_chooses_among_its_attributes(result: ParryRiposte) -> None:
    closing = rechoose(result, PRESETS["closing"], require="L")
    assert closing.best >= 0
    assert "L" in closing.attributes[closing.best]
    assert closing.compound[closing.best] == pytest.approx(
        np.max(np.where(result.features.n_attacks > 0, closing.compound, -np.inf)), abs=0.2)


def test_reaction_after_the_opponents_script_is_an_exact_shift(scenario: Scenario) -> None:
    lat = Lattice(scenario.limb_model(), 16, 16)
    t_inv = shift_invariant_from(scenario)
    assert t_inv == 1.0  # the body's step forward ends at 1.0 s; the blade leaves at the parry
    span = 1.0
    direct = occupancy(scenario, lat, parry_time=1.3, t_from=1.3 + 1e-6, horizon=1.3 + span)
    react = ReactionOccupancies(scenario, lat, span)
    react.at(1.1)
    moved, tp = react.at(1.3)
    assert tp == 1.3 and react.computed == 1
    assert direct.labels_at(1.3 + 1e-6, lat.shape).any()  # the body is there, the blade not
    for t in (1.3 + 1e-6, 1.5, 1.9, 2.3):
        np.testing.assert_array_equal(moved.labels_at(t, lat.shape),
                                      direct.labels_at(t, lat.shape))
    base = occupancy(scenario, lat, parry_time=1.1, t_from=1.1 + 1e-6, horizon=1.1 + span)
    np.testing.assert_allclose(shifted(base, 0.2).t_start, base.t_start + 0.2)


def test_riposte_order_by_hand() -> None:
    # three attack cells: G = 0.1 s (L 0.2), 0.2 s (L 0.9), 0.4 s (L 1.0)
    lat = Lattice(load_scenario(CONFIG / "scenarios" / "empty.yaml").limb_model(), 4, 4)
    arrival = np.full(lat.shape, np.nan)
    label = np.zeros(lat.shape, np.uint8)
    cells = [(5, 4, 1), (6, 4, 1), (7, 4, 1)]
    for c, g in zip(cells, (0.1, 0.2, 0.4), strict=True):
        arrival[c], label[c] = g, ATTACK
    m = MapResult(lattice=lat, arrival=arrival, label=label, start=(5, 4, 0), t0=0.0,
                  horizon=1.0, solver="fast", wall_s=0.0)
    leth = np.array([0.2, 0.9, 1.0])  # in the order of np.flatnonzero(m.attack)
    # imminence only: the earliest first
    assert [c for c, _, _ in riposte_order(m, leth, Motivation(1, 0, 0))] == cells
    # lethality only: the most lethal first
    assert riposte_order(m, leth, Motivation(0, 1, 0))[0][0] == cells[2]
    # both: 1 − G/0.4 + L = 0.95, 1.4, 1.0
    assert [c for c, _, _ in riposte_order(m, leth, Motivation(1, 1, 0))] == [
        cells[1], cells[2], cells[0]]


def test_second_map_features_are_those_of_the_whole_map(scenario: Scenario) -> None:
    lat = Lattice(scenario.limb_model(), 16, 16)
    occ1 = occupancy(scenario, lat)
    m1 = compute_map(lat, occ1, scenario.speeds, (25, 12, 9))
    d1 = np.argwhere(m1.defence)
    assert len(d1) > 3
    for cell in d1[:: max(1, len(d1) // 4)]:
        c = (int(cell[0]), int(cell[1]), int(cell[2]))
        tp = float(m1.arrival[c])
        occ = occupancy(scenario, lat, parry_time=tp, t_from=tp + 1e-6, horizon=tp + 2.0)
        m2 = compute_map(lat, occ, scenario.speeds, c, t0=tp, horizon=tp + 2.0)
        g, leth, n_d = second_map_features(lat, occ, scenario.speeds, c, tp, tp + 2.0)
        np.testing.assert_array_equal(g, m2.arrival[m2.attack])
        np.testing.assert_array_equal(leth, attack_lethality(m2, occ))
        assert n_d == int(m2.defence.sum())
        assert len(g) > 0
