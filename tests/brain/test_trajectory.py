"""Trajectories from λ0 along a map, unfolded by eq 16 and verified in continuous time."""

from __future__ import annotations

import numpy as np
import pytest

from brain import gcm, trajectory
from brain.lattice import ATTACK, DEFENCE, FREE
from protocol.kinematics import forward
from tests.brain import naive_gcm as naive
from tests.brain.conftest import World


def _targets(m: gcm.MapResult, rng: np.random.Generator, per_set: int = 6
             ) -> list[tuple[int, int, int]]:
    """Every piece's representative and a seeded sample of A and D cells."""
    out = [p.cell for p in m.pieces]
    for mask in (m.attack, m.defence):
        cells = np.argwhere(mask)
        if len(cells):
            pick = rng.choice(len(cells), size=min(per_set, len(cells)), replace=False)
            out += [(int(a), int(b), int(k)) for a, b, k in cells[pick]]
    return out


@pytest.mark.parametrize("solver", ["fast", pytest.param("wave", marks=pytest.mark.slow)])
@pytest.mark.parametrize("name", ["parry_world", "target_world"])
def test_every_extracted_trajectory_passes_the_continuous_time_check(
        name: str, solver: str, request: pytest.FixtureRequest) -> None:
    w: World = request.getfixturevalue(name)
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start, solver=solver)
    targets = _targets(m, np.random.default_rng(7))
    assert len(targets) >= 4
    sp = w.scenario.speeds
    stuck = 0
    for target in targets:
        try:
            tr = trajectory.extract(m, target, sp, occupancy=w.occupancy)
        except ValueError as err:
            # some cells the network reaches in the moving scene have no descent through free
            # cells back to λ0 (README, 'Accuracy'): no trajectory is claimed for them
            assert solver == "wave" and "no descent" in str(err)
            stuck += 1
            continue
        v = trajectory.verify(tr, w.scenario, w.limb)
        assert v.ok, (target, v)
        assert v.within_limits
        # starts at λ0, ends at the target, no earlier than the map says
        np.testing.assert_allclose(tr.hand[0], w.lattice.hand_grid[w.start[0], w.start[1]])
        np.testing.assert_allclose(tr.hand[-1], w.lattice.hand_grid[target[0], target[1]])
        assert tr.alpha[-1] == pytest.approx(w.lattice.alphas[target[2]])
        assert tr.arrival_s >= tr.map_arrival_s - 1e-12
        assert tr.label in (ATTACK, DEFENCE)
        # within the subject's speeds
        hv, wv = tr.speeds()
        assert hv <= sp.hand_m_s * (1 + 1e-9) and wv <= sp.wrist_rad_s * (1 + 1e-9)
        # unfolded by eq 16: the joints put the hand where the trajectory says
        np.testing.assert_allclose(forward(w.limb, tr.joints).hand, tr.hand, atol=1e-9)
        assert np.all(np.diff(tr.times) > 0) and tr.times[-1] == pytest.approx(tr.arrival_s)
    print(f"{name} {solver}: {len(targets) - stuck} of {len(targets)} targets extracted")
    # all of the fast solver's targets; the network's leaks strand some (README)
    assert stuck == 0 if solver == "fast" else stuck < len(targets)


def test_the_fast_map_trajectories_mostly_arrive_on_time(parry_world: World) -> None:
    w = parry_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    late = []
    for p in m.pieces:
        tr = trajectory.extract(m, p.cell, w.scenario.speeds, occupancy=w.occupancy)
        late.append(tr.arrival_s - tr.map_arrival_s)
    # the smoothed path is no longer than the map's geodesic allows, up to the stencil's error
    assert max(late) <= 0.03 * max(p.t_max for p in m.pieces) + 1e-9


def test_verification_catches_a_contact_before_the_intended_one(parry_world: World) -> None:
    w = parry_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    target = m.pieces[-1].cell
    tr = trajectory.extract(m, target, w.scenario.speeds)
    assert trajectory.verify(tr, w.scenario, w.limb).ok
    # the same motion, claimed to intend a plain free move: its contact at the end now counts
    reach = naive.inflation(w.lattice, w.scenario.max_object_speed(), 0.01)
    v = trajectory.verify(tr, w.scenario, w.limb, intended=FREE, tol=reach)
    assert not v.ok and v.first_contact in ("attack", "defence") and "before" in v.reason
    # and a motion started late, when the blade sweeps through, is caught too
    late = trajectory.Trajectory(**{**tr.__dict__, "t0": 0.35})
    v = trajectory.verify(late, w.scenario, w.limb, tol=reach)
    assert v.first_contact is not None


def test_descent_follows_decreasing_arrival(target_world: World) -> None:
    w = target_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    target = m.pieces[0].cell
    path = trajectory.descend(m, target, w.scenario.speeds)
    assert tuple(path[0]) == w.start and tuple(path[-1]) == target
    g = np.array([m.arrival[tuple(c)] for c in path])
    assert np.all(np.diff(g) > 0)
    assert np.all(np.abs(np.diff(path, axis=0)).max(axis=1) == 1)  # 26-neighbour steps
    assert all(m.label[tuple(c)] == FREE for c in path[:-1])


def test_extract_refuses_an_unreached_cell(target_world: World) -> None:
    w = target_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start, horizon=0.05)
    cell = tuple(int(v) for v in np.argwhere(w.lattice.feasible & ~m.reached)[0])
    with pytest.raises(ValueError, match="not reached"):
        trajectory.extract(m, cell, w.scenario.speeds)
