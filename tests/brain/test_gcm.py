"""Generalized cognitive maps: the fast solver, the network of eq 15, pieces and files."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from brain import gcm
from brain.contact import classify, segment_distance
from brain.gcm import fast, wave
from brain.handspace import occupancy as rasterised
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, OUTSIDE, Lattice
from protocol.kinematics import Limb, forward
from protocol.scenario import Speeds, parse_scenario, scene_at
from tests.brain import naive_gcm as naive
from tests.brain.conftest import World, make_world, world

H_HAND = 0.3 / 32  # s per hand step: 9.4 mm cells at 1 m/s
H_ALPHA = np.pi / 32 / 6.0  # s per wrist step: 0.098 rad at 6 rad/s


def exact(shape: tuple[int, int, int], start: tuple[int, int, int], hh: float, ha: float
          ) -> np.ndarray:
    a, b, k = np.indices(shape)
    return np.sqrt(((a - start[0]) ** 2 + (b - start[1]) ** 2) * hh**2
                   + ((k - start[2]) * ha) ** 2)


# ------------------------------------------------------------------------------- network


def test_planar_front_speed_matches_the_bistable_speed_on_a_fine_lattice() -> None:
    # A planar front of the 7-point 3-D lattice along an axis is the 1-D chain's front. On a
    # fine lattice (D = 25 cells²/τ: the front spans many cells) it moves at sqrt(2D)(1/2 − a).
    fine = wave.planar_speed(25.0, 0.01)
    assert fine == pytest.approx(wave.continuum_speed(25.0), rel=0.01)
    # On the coarse lattice the discrete front is slower, which is why it is measured.
    coarse = wave.planar_speed(1.0, 0.1)
    assert 0.95 * wave.continuum_speed(1.0) < coarse < wave.continuum_speed(1.0)
    assert wave.continuum_speed(1.0) == pytest.approx(np.sqrt(2) * 0.4)


def test_planar_front_of_the_3d_network_moves_at_the_measured_speed() -> None:
    # a 3-D slab: the whole face a = 0 clamped, the front crosses the box along a
    cal = wave.calibrate(0.01, 0.01, d0=1.0, radius=5.0, box=8)
    medium = np.ones((60, 6, 6), bool)
    lin = (np.array([0.0, 1e9]), np.array([0.0, 1e9]))
    start = (0, 3, 3)
    g_tau, *_ = wave._run(medium, cal, start, 0.0, 100.0, None, lin[0], lin[1], 10**6)
    row = g_tau[15:45, 3, 3]
    assert np.isfinite(row).all()
    speed = 1.0 / np.polyfit(np.arange(15, 45), row, 1)[0]
    assert speed == pytest.approx(cal.speed_hand, rel=0.03)


def test_ignition_fails_below_the_critical_nucleus() -> None:
    # a free nucleus (u = 1 at τ = 0, not held) at D = 1, dt = 0.1: dies at radius 3.5 cells,
    # propagates at 4
    cal = wave.calibrate(0.01, 0.01, d0=1.0, radius=5.0, box=8)
    lin = (np.array([0.0, 1e9]), np.array([0.0, 1e9]))
    box = np.ones((31, 31, 31), bool)
    reached = {}
    for radius in (3.0, 3.5, 4.0):
        c = dataclasses.replace(cal, radius=radius)
        g, *_ = wave._run(box, c, (15, 15, 15), 0.0, np.inf, None, *lin, 10**6, clamp=False)
        reached[radius] = np.isfinite(g).mean()
    assert reached[3.0] < 0.01 and reached[3.5] < 0.01 and reached[4.0] == 1.0
    # eq 15's clamped spheroid keeps feeding the front: one cell is not enough, seven are
    with pytest.raises(ValueError, match="critical nucleus"):
        wave.calibrate(0.01, 0.01, d0=1.0, dt=0.1, radius=0.5, box=8)
    wave.calibrate(0.01, 0.01, d0=1.0, dt=0.1, radius=1.0, box=8)
    assert cal.speed_hand == pytest.approx(cal.speed_alpha)
    assert cal.seconds_per_tau == pytest.approx(cal.speed_hand * 0.01)


def test_calibration_matches_the_subjects_speed_ratio() -> None:
    cal = wave.calibrate(H_HAND, H_ALPHA)
    # cells per second along α over cells per second along the hand
    want = (1 / H_ALPHA) / (1 / H_HAND)
    assert cal.speed_alpha / cal.speed_hand == pytest.approx(want, rel=0.01)
    assert 0 < cal.gamma < 0.5 and cal.d0 == pytest.approx(cal.d_hand + cal.d_alpha)
    assert cal.speed_hand < cal.theory_hand  # the discrete front is slower


def test_network_on_an_empty_box_follows_the_metric() -> None:
    shape, start = (41, 41, 25), (20, 20, 12)
    g, label, steps, cal = wave.network(np.ones(shape, bool), H_HAND, H_ALPHA, start)
    d = exact(shape, start, H_HAND, H_ALPHA)
    far = d > 5 * H_ALPHA
    rel = np.abs(g[far] - d[far]) / d[far]
    assert np.isfinite(g).all() and (label == FREE).all() and steps > 0
    assert np.median(rel) < 0.02 and np.percentile(rel, 95) < 0.06


def test_network_on_the_empty_lattice_never_arrives_before_the_subject_could(
        paper_limb: Limb) -> None:
    # Issue 14, item 2: calibrated on a box, the network ran ahead of the straight-line metric
    # bound on the lattice's own walls (r = K = 24: 45 % of the cells more than 1 % early,
    # 5th percentile −5.9 %). Calibrated on the empty feasible lattice, G ≥ the bound everywhere
    # and stays close to it.
    lat = Lattice(paper_limb, r=16, k=16)
    speeds = Speeds(hand_m_s=0.3, wrist_rad_s=2.0)
    start = gcm.start_cell_of(lat, forward(paper_limb, [-0.9, 2.0, 1.03]).hand, 1.03)
    m = gcm.compute_map(lat, gcm.empty_occupancy(lat, 5.0), speeds, start, solver="wave")
    hh, ha = gcm.spacing(lat, speeds)
    d = exact(lat.shape, start, hh, ha)
    sel = m.reached & (d > 0)
    rel = m.arrival[sel] / d[sel] - 1
    assert m.reached.sum() > 0.99 * lat.feasible.sum()
    assert rel.min() >= -1e-9
    assert np.median(rel[d[sel] > 5 * max(hh, ha)]) < 0.04
    # the paper's c and γ0 (eq 13) and its γ formula are reported beside the calibrated γ
    info = m.info
    v = speeds.hand_m_s / paper_limb.forearm
    assert info["paper_c"] * np.sqrt(1 - info["paper_gamma0"]) == pytest.approx(v)
    assert info["paper_c"] * np.sqrt(info["paper_gamma0"]) == pytest.approx(2.0)
    lo, hi = paper_limb.wrist_range
    assert info["paper_gamma_formula"] == pytest.approx(
        info["paper_gamma0"] * (paper_limb.rho + 1) ** 2 * 16**2 / (16**2 * (hi - lo) ** 2))
    assert 0 < info["gamma"] < 1 and 0 < info["gamma_continuum"] < 1


def test_network_states_are_the_networks_own_u_at_the_asked_times(paper_limb: Limb) -> None:
    lat = Lattice(paper_limb, r=10, k=10)
    speeds = Speeds(hand_m_s=0.3, wrist_rad_s=2.0)
    start = gcm.start_cell_of(lat, forward(paper_limb, [-0.9, 2.0, 1.03]).hand, 1.03)
    times = (1.2, 0.6, 0.9)  # a hand cell takes 0.1 s; the spheroid's radius is 0.3 s
    m = gcm.compute_map(lat, gcm.empty_occupancy(lat, 2.0), speeds, start, solver="wave",
                        snapshots_s=times)
    assert m.states is not None and m.states.shape == (3,) + lat.shape
    assert m.states_s == times
    # with one calibration curve for every cell (a box's), a snapshot's time and each cell's
    # G are read off the same curve: the state and the map must agree to a step
    hh, ha = gcm.spacing(lat, speeds)
    cal = wave.calibrate(hh, ha, shape=lat.shape, start=start)
    g, _, _, _, states = wave.network_states(lat.feasible, hh, ha, start, calibration=cal,
                                             snapshots_s=times)
    u = {t: states[i] for i, t in enumerate(times)}
    feas = lat.feasible
    assert np.isnan(m.states[1][~feas]).all() and np.isfinite(m.states[1][feas]).all()
    # the excited region grows with time, and the cells above 1/2 at t are those the map
    # says were reached by t (the state is taken at the first step at or after t)
    excited = [(u[t][feas] >= 0.5).sum() for t in (0.6, 0.9, 1.2)]
    assert 0 < excited[0] < excited[1] < excited[2]
    step = cal.dt * cal.seconds_per_tau * 3
    for t in (0.6, 0.9):
        on = feas & (u[t] >= 0.5)
        assert (g[on] <= t + step).all()
        assert (u[t][feas & (g <= t)] >= 0.5).all()


# ------------------------------------------------------------------------------- fast


@pytest.mark.parametrize("order", [1, 2])
def test_fast_solver_is_within_3_percent_of_the_exact_metric_on_an_empty_lattice(
        order: int) -> None:
    shape, s = (65, 65, 32), (32, 32, 16)
    g, label, accepted = fast.march(np.ones(shape, bool), H_HAND, H_ALPHA, s, order=order)
    d = exact(shape, s, H_HAND, H_ALPHA)
    far = d > 5 * max(H_HAND, H_ALPHA)
    assert accepted == g.size and (label == FREE).all()
    rel = (g[far] - d[far]) / d[far]
    assert np.abs(rel).max() < 0.03
    a, b, k = s
    lines = {
        "hand axis": g[a + 6:, b, k] / d[a + 6:, b, k],
        "pure wrist": g[a, b, k + 6:] / d[a, b, k + 6:],
        "hand diagonal": np.array([g[a + i, b + i, k] / d[a + i, b + i, k] for i in (6, 20, 30)]),
        "3-D diagonal": np.array([g[a + i, b - i, k + i] / d[a + i, b - i, k + i]
                                  for i in (4, 10, 15)]),
    }
    for name, ratio in lines.items():
        assert np.all(np.abs(ratio - 1) < 0.03), name


@pytest.mark.parametrize("order", [1, 2])
def test_fast_solver_on_a_real_lattice_matches_the_metric_where_the_line_is_clear(
        paper_limb: Limb, order: int) -> None:
    lat = Lattice(paper_limb, r=24, k=24)
    speeds = Speeds(hand_m_s=1.0, wrist_rad_s=6.0)
    start = gcm.start_cell_of(lat, forward(paper_limb, [-0.9, 2.0, 0.59]).hand, 0.59)
    result = gcm.compute_map(lat, gcm.empty_occupancy(lat, 5.0), speeds, start, order=order)
    hh, ha = gcm.spacing(lat, speeds)
    d = exact(lat.shape, start, hh, ha)
    empty = (np.zeros(lat.size + 1, np.int64), np.zeros(0), np.zeros(0), np.zeros(0, np.uint8))
    cells = np.argwhere(lat.feasible & (d > 5 * max(hh, ha)))[::7]
    clear = [c for c in cells if fast.line_of_sight(lat.feasible, *start, *c, 0.0, 0.0, *empty)]
    assert len(clear) > 200
    rel = np.array([result.arrival[tuple(c)] / d[tuple(c)] - 1 for c in clear])
    # the lattice's own walls (reach, joint limits) cut the upwind stencil: a little worse than
    # in open space, never shorter than the straight line
    assert np.median(rel) < 0.02 and rel.max() < 0.06 and rel.min() > -1e-9
    assert result.reached.sum() > 0.99 * lat.feasible.sum()  # a few cells are islands


@pytest.mark.parametrize("order", [1, 2])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_solver_matches_a_naive_fast_marching_on_random_media(seed: int, order: int
                                                                   ) -> None:
    rng = np.random.default_rng(seed)
    medium = rng.random((13, 13, 9)) > 0.3
    start = (6, 6, 4)
    medium[start] = True
    busy = rng.random(medium.shape) > 0.85
    occ = naive.occupancy_from_masks(medium.shape, [(busy, 0.02, 0.05, BLOCK)], 1.0)

    def labels_at(cell: tuple[int, int, int], t: float) -> int:
        return occ.label_at(int(np.ravel_multi_index(cell, medium.shape)), t)

    ref = naive.fmm(medium, 0.01, 0.016, start, labels_at, order=order)
    g, label, _ = fast.march(medium, 0.01, 0.016, start, ball=1e-12,
                             occupancy=(occ.offsets, occ.t_start, occ.t_end, occ.label),
                             order=order)
    np.testing.assert_array_equal(np.isfinite(g), np.isfinite(ref))
    m = np.isfinite(ref)
    np.testing.assert_allclose(g[m], ref[m], rtol=1e-3, atol=1e-12)
    frozen = m & (label == BLOCK)
    assert frozen.any()
    for c in np.argwhere(frozen):
        assert labels_at(tuple(c), g[tuple(c)]) == BLOCK


# ------------------------------------------------------------------------------- objects


def _wall_world() -> tuple[np.ndarray, tuple[int, int, int], np.ndarray, np.ndarray]:
    """A box with a static wall at a = 20 pierced by a hole at b ∈ [4, 7], all α."""
    shape = (36, 36, 9)
    medium = np.ones(shape, bool)
    wall = np.zeros(shape, bool)
    wall[20] = True
    wall[20, 4:8] = False
    return medium, (8, 28, 4), wall, ~wall[20, :, 0]


@pytest.mark.parametrize("solver", ["fast", "wave"])
def test_a_wall_with_a_hole_is_passed_through_the_hole(solver: str) -> None:
    medium, start, wall, _ = _wall_world()
    occ = naive.occupancy_from_masks(medium.shape, [(wall, 0.0, 10.0, BLOCK)], 10.0)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    if solver == "fast":
        g, label, _ = fast.march(medium, H_HAND, H_HAND, start, occupancy=o)
    else:
        g, label, _, _ = wave.network(medium, H_HAND, H_HAND, start, occupancy=o)
    d = exact(medium.shape, start, H_HAND, H_HAND)
    hole = np.argwhere(~wall[20:21] & medium[20:21])
    hole[:, 0] = 20
    behind = np.zeros(medium.shape, bool)
    behind[24:] = True
    # the shortest way behind the wall goes through a hole cell
    via = np.full(medium.shape, np.inf)
    for c in hole:
        via = np.minimum(via, d[tuple(c)] + exact(medium.shape, tuple(c), H_HAND, H_HAND))
    assert np.isfinite(g[behind]).all()
    assert (g[behind] >= 0.95 * via[behind]).all()
    straight_blocked = behind & (via > 1.3 * d)
    assert straight_blocked.sum() > 100
    assert (g[straight_blocked] > 1.2 * d[straight_blocked]).all()  # not through the wall
    assert (label[wall & np.isfinite(g)] == BLOCK).all()
    assert (label[~wall] == FREE).all()


@pytest.mark.parametrize("solver", ["fast", "wave"])
def test_a_moving_slab_freezes_cells_exactly_when_it_is_there(solver: str) -> None:
    # a slab of defence cells sweeping along b: at time t it occupies the row b = 30 − t/0.01
    shape = (30, 34, 7)
    medium = np.ones(shape, bool)
    pieces = []
    for b in range(5, 31):
        mask = np.zeros(shape, bool)
        mask[:, b] = True
        t = (30 - b) * 0.01
        pieces.append((mask, t, t + 0.01, DEFENCE))
    occ = naive.occupancy_from_masks(shape, pieces, 2.0)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    start = (15, 2, 3)
    if solver == "fast":
        g, label, _ = fast.march(medium, H_HAND, H_HAND, start, occupancy=o)
    else:
        g, label, _, _ = wave.network(medium, H_HAND, H_HAND, start, occupancy=o)
    frozen = np.argwhere(label == DEFENCE)
    assert len(frozen) > 20
    for c in frozen:
        flat = int(np.ravel_multi_index(tuple(c), shape))
        t_slab = (30 - c[1]) * 0.01
        assert occ.label_at(flat, g[tuple(c)]) == DEFENCE
        assert t_slab <= g[tuple(c)] <= t_slab + 0.01
    # and nowhere else: every other reached cell was free when the wave got there
    for c in np.argwhere(np.isfinite(g) & (label == FREE)):
        flat = int(np.ravel_multi_index(tuple(c), shape))
        assert occ.label_at(flat, g[tuple(c)]) == FREE


def test_a_moving_blade_makes_a_defence_set_where_and_when_it_crosses_the_reach(
        parry_world: World) -> None:
    w = parry_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    assert m.defence.any() and m.attack.any()
    lo, hi = w.scenario.objects.blade.window_s  # type: ignore[union-attr]
    q = w.lattice.joints
    pts = forward(w.limb, q[m.defence]).points()
    times = m.arrival[m.defence]
    assert times.min() >= lo - 0.01 and times.max() <= hi + 0.01
    # the occupancy inflates objects by up to half a cell's sweep of the limb and samples time
    # in steps (an interval holds half a step either side): the foil of a D cell is within
    # that sweep of the blade, at its arrival clipped to the blade's window
    bound = naive.inflation(w.lattice, w.scenario.max_object_speed(), 0.01)
    dist = []
    for p, t in zip(pts, times, strict=True):
        blade = scene_at(w.scenario, float(np.clip(t, lo, hi))).blade
        assert blade is not None
        dist.append(float(segment_distance(p[2], p[3], blade[0], blade[1])))
    assert max(dist) <= bound and np.median(dist) < 0.05
    # and nowhere else: no free reached cell is in contact with the blade at its arrival
    free = np.argwhere(m.reached & (m.label == FREE))[::5]
    for c in free:
        t = m.arrival[tuple(c)]
        scene = scene_at(w.scenario, t)
        lab, _ = classify(forward(w.limb, q[tuple(c)]).points(), scene, 0.0)
        assert int(lab) == FREE


def test_a_target_out_of_reach_makes_no_attack(paper_limb: Limb) -> None:
    sc = parse_scenario({
        "name": "far", "start": {"joints_rad": [-0.9, 2.0, 0.59]},
        "speeds": {"hand_m_s": 1.0, "wrist_rad_s": 6.0}, "horizon_s": 0.6,
        "lattice": {"r": 8, "k": 8},
        "objects": {"body": {"x_m": [1.2, 1.5], "y_m": [-1.4, 0.35]}},
    })
    lat = Lattice(sc.limb_model(), r=8, k=8)
    occ = rasterised(sc, lat)
    start = gcm.start_cell_of(lat, *gcm.scenario_start(sc, sc.limb_model()))
    for solver in gcm.SOLVERS:
        m = gcm.compute_map(lat, occ, sc.speeds, start, solver=solver)
        alone = gcm.compute_map(lat, gcm.empty_occupancy(lat, 0.6), sc.speeds, start,
                                solver=solver)
        np.testing.assert_array_equal(m.reached, alone.reached)
        assert not m.attack.any() and not m.defence.any() and m.pieces == []
    # the same body within reach is attacked
    near = sc.model_copy(update={"objects": parse_scenario({
        "name": "near", "start": {"joints_rad": [0, 3, 0]}, "speeds": {"hand_m_s": 1,
                                                                        "wrist_rad_s": 1},
        "horizon_s": 1, "objects": {"body": {"x_m": [0.55, 0.8], "y_m": [-1.4, 0.35]}}
    }).objects})
    occ = rasterised(near, lat)
    assert gcm.compute_map(lat, occ, near.speeds, start).attack.any()


# ------------------------------------------------------------------------------- fast vs wave


def _within_one_cell(ours: np.ndarray, theirs: np.ndarray) -> float:
    """Share of ``ours`` cells with a ``theirs`` cell in their 26-neighbourhood."""
    if not ours.any():
        return 1.0
    grown = theirs.copy()
    for da in (-1, 0, 1):
        for db in (-1, 0, 1):
            for dk in (-1, 0, 1):
                grown |= np.roll(theirs, (da, db, dk), axis=(0, 1, 2))
    return float((ours & grown).sum() / ours.sum())


@pytest.mark.slow
@pytest.mark.parametrize("name", [
    "empty", "static-target", "parry-riposte",
])
def test_fast_and_network_agree_on_the_example_scenarios(name: str) -> None:
    # Both ways: each solver's A and D (and hit cells) within one cell of the other's, and
    # their reach within 8 %. One way only ("fast within the network") hid the network's leak
    # through the moving wall of defence cells (issue 14, item 1): before the no-flux rule on
    # occupied cells, on parry-riposte the network reached 19992 cells (fast 4751), D 5127
    # (376), 1350 hit cells (0), and only 26 % of its D lay within one cell of the fast D.
    w = world(name, 24, 24)
    f = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    n = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start, solver="wave")
    both = f.reached & n.reached & (f.arrival > 0)
    rel = np.abs(n.arrival[both] - f.arrival[both]) / f.arrival[both]
    assert both.sum() > 0.9 * max(f.reached.sum(), n.reached.sum())
    assert abs(int(n.reached.sum()) - int(f.reached.sum())) <= 0.08 * f.reached.sum()
    assert np.median(rel) <= 0.05
    for ours, theirs in ((f, n), (n, f)):
        assert _within_one_cell(ours.attack, theirs.attack) >= 0.99
        assert _within_one_cell(ours.defence, theirs.defence) >= 0.99
        hit = lambda m: (m.label == 3) & m.reached  # noqa: E731
        assert _within_one_cell(hit(ours), hit(theirs)) >= 0.99
    # the counts themselves: the network's sets are thicker (its front is wider than a cell)
    # but of the same extent
    for attr in ("attack", "defence"):
        nf, nn = int(getattr(f, attr).sum()), int(getattr(n, attr).sum())
        assert (nf == 0) == (nn == 0)
        assert nn <= 2.5 * nf + 5 and nf <= 2.5 * nn + 5


def test_an_occupied_cell_passes_no_flux_to_its_neighbours() -> None:
    # Eq 15's Neumann condition on extended objects: a static one-cell wall across the whole
    # box (occupied from the start): the cells behind it never see any u, not even the
    # sub-threshold rise that an occupied but not yet frozen cell passed on before the fix.
    shape = (30, 9, 9)
    medium = np.ones(shape, bool)
    wall = np.zeros(shape, bool)
    wall[15] = True
    occ = naive.occupancy_from_masks(shape, [(wall, 0.0, 10.0, BLOCK)], 10.0)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    cal = wave.calibrate(H_HAND, H_HAND, shape=shape, start=(5, 4, 4))
    snaps_at = np.array([20.0, 60.0, 200.0])
    g_tau, _, label, _, _, snaps = wave._run(medium, cal, (5, 4, 4), 0.0, np.inf, o,
                                             cal.tau_grid, cal.sec_grid, 10**6,
                                             snap_tau=snaps_at)
    assert np.isfinite(snaps[0]).all() and (snaps[0][:15] > 0).any()
    assert (label[15] == BLOCK).any()
    assert (snaps[np.isfinite(snaps[:, 0, 0, 0])][:, 16:] == 0.0).all()
    assert not np.isfinite(g_tau[16:]).any()


# ------------------------------------------------------------------------------- results


def test_pieces_are_26_connected_components_with_their_time_range(paper_limb: Limb) -> None:
    lat = Lattice(paper_limb, r=6, k=6)
    arrival = np.full(lat.shape, np.nan)
    label = np.zeros(lat.shape, np.uint8)
    label[~lat.feasible] = OUTSIDE
    cells = np.argwhere(lat.feasible)
    a, b = cells[0], cells[-1]
    label[tuple(a)] = ATTACK
    arrival[tuple(a)] = 0.3
    nb = a + np.array([1, 1, 1])  # a diagonal neighbour: same piece under 26-connectivity
    label[tuple(nb)] = ATTACK
    arrival[tuple(nb)] = 0.2
    label[tuple(b)] = DEFENCE
    arrival[tuple(b)] = 0.1
    pieces = gcm.find_pieces(lat, arrival, label)
    assert [(p.label, p.size) for p in pieces] == [(DEFENCE, 1), (ATTACK, 2)]
    att = pieces[1]
    assert (att.t_min, att.t_max) == (0.2, 0.3) and att.cell == tuple(int(v) for v in nb)
    np.testing.assert_allclose(att.hand_m, lat.hand_grid[nb[0], nb[1]])
    comp, count = gcm.components(label == ATTACK)
    assert count == 1 and comp[tuple(a)] == comp[tuple(nb)] == 1


def test_a_saved_map_loads_back(tmp_path: Path, target_world: World) -> None:
    w = target_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start)
    path = gcm.save_map(m, tmp_path / "map.npz")
    with np.load(path) as z:
        assert z["arrival"].dtype == np.float32 and z["label"].dtype == np.uint8
        assert z["arrival"].shape == w.lattice.shape
        assert int(z["r"]) == w.lattice.r and int(z["K"]) == w.lattice.k
        assert float(z["rho"]) == pytest.approx(w.limb.rho)
        assert float(z["forearm_m"]) == pytest.approx(w.limb.forearm)
        assert tuple(z["start"]) == m.start
        assert (float(z["alpha_min"]), float(z["alpha_max"])) == w.limb.wrist_range
    back = gcm.load_map(path)
    np.testing.assert_array_equal(back.label, m.label)
    np.testing.assert_allclose(back.arrival, m.arrival, rtol=1e-6)
    np.testing.assert_array_equal(back.lattice.feasible, w.lattice.feasible)
    assert back.start == m.start and back.solver == "fast" and back.t0 == m.t0
    assert [(p.label, p.size, p.cell) for p in back.pieces] == \
        [(p.label, p.size, p.cell) for p in m.pieces]
    # the saved grid's cells sit where SPEC section 7 says
    a, b, k = m.start
    hand = np.array([a - w.lattice.r, b - w.lattice.r]) * (1 + w.limb.rho) / w.lattice.r \
        * w.limb.forearm
    np.testing.assert_allclose(w.lattice.hand_grid[a, b], hand)
    lo, hi = w.limb.wrist_range
    assert w.lattice.alphas[k] == pytest.approx(lo + (k + 0.5) * (hi - lo) / w.lattice.k)


def test_compute_map_refuses_bad_input(paper_limb: Limb) -> None:
    lat = Lattice(paper_limb, r=6, k=6)
    occ = gcm.empty_occupancy(lat, 1.0)
    sp = Speeds(hand_m_s=1.0, wrist_rad_s=6.0)
    with pytest.raises(ValueError, match="not a feasible cell"):
        gcm.compute_map(lat, occ, sp, (6, 6, 0))
    with pytest.raises(ValueError, match="solver"):
        gcm.compute_map(lat, occ, sp, gcm.start_cell_of(lat, (0.2, 0.0), 0.0), solver="bfs")
    with pytest.raises(ValueError, match="occupancy"):
        gcm.compute_map(Lattice(paper_limb, r=7, k=6), occ, sp, (10, 7, 2))


def test_a_map_stops_at_its_horizon(target_world: World) -> None:
    w = target_world
    m = gcm.compute_map(w.lattice, w.occupancy, w.scenario.speeds, w.start, t0=0.1,
                        horizon=0.25)
    assert np.nanmax(m.arrival) <= 0.15 + 1e-12
    assert m.reached.sum() < w.lattice.feasible.sum()


def test_worlds_are_built_from_the_example_files() -> None:
    w = make_world("empty", 6, 6)
    assert len(w.occupancy.label) == 0 and w.lattice.feasible[w.start]
