"""Hand-space: the analytic extension (eqs 4–12) and the rasterised occupancy against it and
against the plain-NumPy brute force (tests/brain/naive.py)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from numpy.typing import NDArray

from brain.handspace import (
    cell_geometry,
    extension,
    extension_of_shape,
    labels_at,
    occupancy,
    segment_through,
)
from brain.handspace.extension import extension_foil, extension_forearm
from brain.handspace.occupancy import (
    object_speed,
    pack_scenes,
    sample_times,
    time_step,
    window_scenes,
)
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT, OUTSIDE, Lattice
from protocol.kinematics import Limb, check_joint_limits, forward, inverse
from protocol.scenario import Scenario, load_scenario, parse_scenario, scene_at
from tests.brain.naive import naive_labels, naive_occupied_over
from tests.conftest import CONFIG  # noqa: F401

LIMB = Limb(0.15, 0.15, 0.45, limits=((-1.5708, 1.5708), (0.5236, 3.14159), (-1.5708, 1.5708)))
UNLIMITED = Limb(0.15, 0.15, 0.45, limits=((-np.pi, np.pi), (0.0, np.pi), LIMB.limits[2]))
ROBOT = Limb(0.155, 0.15, 0.45, limits=((-2.0, 2.5), (0.3, 3.1), (-1.2, 1.4)))

coord = st.floats(-0.8, 0.8, allow_nan=False)


def _scenario(objects: dict, horizon: float = 0.4, **extra: object) -> Scenario:
    limits = {"shoulder": LIMB.limits[0], "elbow": LIMB.limits[1], "wrist": LIMB.limits[2]}
    return parse_scenario({
        "name": "t", "limb": {"upper_arm_m": 0.15, "forearm_m": 0.15, "foil_m": 0.45,
                              "limits_rad": limits},
        "start": {"joints_rad": [-0.9, 2.0, 0.59]},
        "speeds": {"hand_m_s": 1.0, "wrist_rad_s": 6.0},
        "horizon_s": horizon, "objects": objects, **extra})


# ------------------------------------------------------------------------------ extension


@pytest.mark.parametrize("limb", [LIMB, ROBOT], ids=["paper", "robot"])
@given(x1=coord, x2=coord)
def test_every_point_of_ej_puts_segment_j_through_x(limb: Limb, x1: float, x2: float) -> None:
    x = np.array([x1, x2])
    assume(np.hypot(x1, x2) > 1e-6)
    ext = extension(limb, x, n=24)
    for j, seg in enumerate(ext.segments, start=1):
        hand, alpha = seg.points()
        if len(hand) == 0:
            continue
        assert segment_through(limb, hand, alpha, j, x).max() <= 1e-9
        # raises on a limit broken by more than 1e-9 rad
        check_joint_limits(limb, inverse(limb, hand, alpha, check_limits=False))


@given(x1=coord, x2=coord)
def test_extensions_are_empty_out_of_each_segments_reach(x1: float, x2: float) -> None:
    x = np.array([x1, x2])
    r = float(np.hypot(x1, x2))
    assume(r > 1e-6)
    ext = extension(ROBOT, x, n=16)
    if r > ROBOT.upper_arm:
        assert ext.upper_arm.empty
    if r > ROBOT.reach_max or r < ROBOT.upper_arm - ROBOT.forearm:
        assert ext.forearm.empty
    if r > ROBOT.reach_max + ROBOT.foil:
        assert ext.foil.empty


def test_reachable_points_have_extensions() -> None:
    # a point on the upper arm's path, one on the forearm's, one only the foil reaches
    assert not extension(LIMB, np.array([0.1, 0.02])).upper_arm.empty
    assert not extension(LIMB, np.array([0.25, -0.1])).forearm.empty
    ext = extension(LIMB, np.array([0.6, 0.1]))
    assert ext.upper_arm.empty and ext.forearm.empty and not ext.foil.empty


# strictly inside the joint limits: at a corner of two limits the admissible part of E_j(x) can
# shrink to one point, which a sampled surface misses
_config = st.tuples(st.floats(0.02, 0.98), st.floats(0.02, 0.98), st.floats(0.0, 1.0),
                    st.floats(0.02, 0.98), st.sampled_from([1, 2, 3]))


@settings(max_examples=40)
@given(_config)
def test_extension_is_complete(c: tuple[float, float, float, float, int]) -> None:
    """A limb within its limits whose segment j passes through x is (near) a point of E_j(x):
    no valid branch is lost (eqs 11–12 as printed keep one elbow only)."""
    u_phi, u_theta, u_alpha, s, j = c
    lim = LIMB.limits_array()
    q = lim[:, 0] + np.array([u_phi, u_theta, u_alpha]) * (lim[:, 1] - lim[:, 0])
    pts = forward(LIMB, q).points()
    x = pts[j - 1] + s * (pts[j] - pts[j - 1])
    seg = extension(LIMB, x, n=120).segments[j - 1]
    hand, alpha = seg.points()
    assert len(hand) > 0
    # the nearest sample, in units of 1 cm of hand and 0.05 rad of wrist
    gap = np.maximum(np.linalg.norm(hand - pts[2], axis=-1) / 0.01, np.abs(alpha - q[2]) / 0.05)
    assert gap.min() <= 1.0


def test_forearm_branch_is_the_printed_range_and_foil_needs_both_elbows() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        x = rng.uniform(-0.3, 0.3, 2)
        both = extension_forearm(LIMB, x, n=41, both_signs=True)
        if both.empty:
            continue
        hand, _ = both.points()
        # the valid points are those with the elbow clockwise of x (relative φ ≤ 0)
        q = inverse(LIMB, hand, 0.0, check_limits=False)
        rel = np.angle(np.exp(1j * (q[:, 0] - np.arctan2(x[1], x[0]))))
        assert (rel <= 1e-9).all()
    foil = extension_foil(LIMB, np.array([0.45, 0.05]), n=64)
    # e− (printed eq 12) and e+ both give configurations of our branch
    assert foil.valid[0].any() and foil.valid[1].any()


# ------------------------------------------------------------------- rasterised vs analytic


def _cells_of(lat: Lattice, hand: np.ndarray, alpha: np.ndarray) -> np.ndarray:
    """Boolean lattice mask of the cells whose Voronoi boxes hold the given points."""
    mask = np.zeros(lat.shape, dtype=bool)
    a = np.clip(np.rint(hand / lat.cell_m).astype(int), -lat.r, lat.r) + lat.r
    lo, _ = lat.limb.wrist_range
    k = np.clip(np.floor((alpha - lo) / lat.alpha_step).astype(int), 0, lat.k - 1)
    mask[a[:, 0], a[:, 1], k] = True
    return mask


def _dilate(mask: np.ndarray) -> np.ndarray:
    out = mask.copy()
    for axis in range(3):
        shifted = np.moveaxis(out, axis, 0)
        g = shifted.copy()
        g[1:] |= shifted[:-1]
        g[:-1] |= shifted[1:]
        out = np.moveaxis(g, 0, axis)
    return out


@pytest.mark.parametrize("x", [(0.08, 0.05), (0.22, -0.12), (0.45, 0.1), (0.6, -0.25),
                               (0.3, 0.4)])
def test_rasterised_extension_matches_the_analytic_one(x: tuple[float, float]) -> None:
    lat = Lattice(LIMB, 16, 12)
    s = _scenario({"obstacles": [{"shape": "point", "points_m": [list(x)]}]})
    occupied = labels_at(s, lat, 0.0) == BLOCK
    hand, alpha = extension(LIMB, np.array(x), n=240).points()
    touched = _cells_of(lat, hand, alpha) & lat.feasible
    assert touched.any()
    # every cell holding a point of E(x) is occupied ...
    assert not (touched & ~occupied).any()
    # ... and every occupied cell is within one cell of E(x) — of the limb without its joint
    # limits: a cell at a limit stands for the configurations of its box beyond it too
    hand, alpha = extension(UNLIMITED, np.array(x), n=240).points()
    near = _dilate(_cells_of(lat, hand, alpha))
    assert not (occupied & ~near).any()
    assert occupied.sum() <= 1.5 * touched.sum()


# ------------------------------------------------------------------ occupancy vs brute force


def _random_scenario(seed: int) -> Scenario:
    rng = np.random.default_rng(seed)
    front = float(rng.uniform(0.35, 0.7))
    top = float(rng.uniform(0.05, 0.4))
    hand = rng.uniform([0.4, -0.1], [0.8, 0.3])
    tip = hand + 0.45 * np.array([np.cos(a := rng.uniform(2.2, 4.0)), np.sin(a)])
    lo = float(rng.uniform(0.0, 0.1))
    objects = {
        "body": {"x_m": [front, front + 0.25], "y_m": [-1.4, top],
                 "motion": {"kind": "keyframes", "frames": [
                     {"t_s": 0.0, "offset_m": [0.0, 0.0]},
                     {"t_s": 0.3, "offset_m": [float(rng.uniform(-0.08, 0.0)), 0.0]}]}},
        "blade": {"shape": "segment", "points_m": [hand.tolist(), tip.tolist()],
                  "window_s": [lo, float(lo + rng.uniform(0.15, 0.3))],
                  "motion": {"kind": "arc", "pivot_m": hand.tolist(),
                             "angular_velocity_rad_s": float(rng.uniform(-4, 4)),
                             "start_s": lo}},
        "obstacles": [{"shape": "point", "points_m": [rng.uniform(-0.3, 0.3, 2).tolist()]},
                      {"shape": "rect", "points_m": [[-0.3, -0.5], [0.2, -0.45]]}],
    }
    return _scenario(objects, horizon=0.35)


@pytest.mark.parametrize("seed", range(4))
def test_labels_at_equals_the_numpy_reference(seed: int) -> None:
    s = _random_scenario(seed)
    lat = Lattice(LIMB, 10, 8)
    geo = cell_geometry(lat)
    for t in np.random.default_rng(seed).uniform(0.0, 0.35, 4):
        got = labels_at(s, lat, float(t)).ravel()
        want, _ = naive_labels(geo, scene_at(s, float(t)))
        np.testing.assert_array_equal(got[geo.cells], want)
        assert (got[np.setdiff1d(np.arange(lat.size), geo.cells)] == OUTSIDE).all()


def _check_against_reference(s: Scenario, lat: Lattice, parry_time: float | None,
                             t_from: float) -> None:
    occ = occupancy(s, lat, parry_time=parry_time, t_from=t_from)
    geo = cell_geometry(lat)
    times, dt = sample_times(s, lat, t_from, s.horizon_s, parry_time=parry_time)
    n = len(times) - 1
    extra = object_speed(s, t_from, s.horizon_s, parry_time) * dt / 2
    scenes = window_scenes(s, times, dt / 2, parry_time)
    assert len(pack_scenes(scenes).times) == n + 1
    seen = set()
    for t, scene in zip(times, scenes, strict=True):
        want, height = naive_labels(geo, scene, extra)
        got = occ.labels_at(float(t), lat.shape).ravel()[geo.cells]
        np.testing.assert_array_equal(got, want)
        seen |= set(np.unique(want).tolist())
    # an attack interval carries the height and lethality at its first sample
    body = s.objects.body
    assert body is not None
    cell_of = np.repeat(np.arange(lat.size), np.diff(occ.offsets))
    att = np.flatnonzero(occ.label == ATTACK)
    for m in att[:: max(1, len(att) // 20)]:
        j = int(np.searchsorted(geo.cells, cell_of[m]))
        first = int(np.argmin(np.abs(times - max(occ.t_start[m], times[0]))))
        first = first if occ.t_start[m] <= times[first] else first + 1
        _, h = naive_labels(geo, scenes[first], extra)
        assert occ.height[m] == pytest.approx(h[j], abs=1e-12)
        assert occ.lethality[m] == pytest.approx(float(body.lethality_at(h[j])), abs=1e-12)
    assert (occ.t_start >= t_from).all() and (occ.t_end <= s.horizon_s).all()
    assert (occ.t_start <= occ.t_end).all()
    assert seen - {FREE}, "the scene touches nothing: a vacuous comparison"


@pytest.mark.parametrize("seed", range(3))
def test_occupancy_equals_the_reference_at_every_sample(seed: int) -> None:
    _check_against_reference(_random_scenario(seed), Lattice(LIMB, 10, 8), None, 0.0)


def test_second_order_occupancy_after_a_parry() -> None:
    s = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    lat = Lattice(s.limb_model(), 10, 8)
    tp = 0.8  # within the blade's window (0.6–2.6 s)
    _check_against_reference(s, lat, tp, tp)
    occ = occupancy(s, lat, parry_time=tp, t_from=tp)
    _, dt = sample_times(s, lat, tp, s.horizon_s, parry_time=tp)
    # the parried blade leaves the plane at once: parries and hits end with the first window
    blade = np.isin(occ.label, [DEFENCE, HIT])
    assert blade.any() and (occ.t_end[blade] <= tp + dt / 2 + 1e-12).all()
    # while the body, stepping back, can still be reached
    assert ((occ.label == ATTACK) & (occ.t_end == s.horizon_s)).any()


# ------------------------------------------------------------------------- no tunnelling


def _fast_blade(omega: float) -> Scenario:
    return _scenario({"blade": {"shape": "segment", "points_m": [[0.65, 0.1], [0.2, 0.35]],
                                "window_s": [0.0, 0.3],
                                "motion": {"kind": "arc", "pivot_m": [0.65, 0.1],
                                           "angular_velocity_rad_s": omega}}},
                     horizon=0.3)


def test_a_thin_fast_blade_never_tunnels() -> None:
    """A blade sweeping at 12 rad/s (its tip at 5.4 m/s): every configuration that touches
    it at any time — points of E(x) for x on the blade at random times between samples — has
    its cell occupied at that time, and the fine-time brute force finds nothing the
    occupancy lacks."""
    s = _fast_blade(12.0)
    lat = Lattice(LIMB, 10, 8)
    geo = cell_geometry(lat)
    occ = occupancy(s, lat)
    rng = np.random.default_rng(1)
    checked = 0
    for t in rng.uniform(0.0, 0.3, 8):
        blade = scene_at(s, float(t)).blade
        assert blade is not None
        now = occ.labels_at(float(t), lat.shape)
        for f in rng.uniform(0, 1, 3):
            x = blade[0] + f * (blade[1] - blade[0])
            hand, alpha = extension(LIMB, x, n=60).points()
            cells = _cells_of(lat, hand, alpha) & lat.feasible
            assert np.isin(now[cells], [DEFENCE, HIT]).all()
            checked += int(cells.sum())
    assert checked > 100
    times, dt = sample_times(s, lat, 0.0, 0.3)
    for t in times:
        fine = naive_occupied_over(s, geo, max(0.0, t - dt / 2), min(0.3, t + dt / 2), 5)
        assert (occ.labels_at(float(t), lat.shape).ravel()[geo.cells][fine] != FREE).all()


def test_the_time_step_follows_the_fastest_object_present() -> None:
    lat = Lattice(LIMB, 12, 10)
    slow, fast = _fast_blade(2.0), _fast_blade(12.0)
    dt_slow, _ = time_step(slow, lat, 0.3)
    dt_fast, _ = time_step(fast, lat, 0.3)
    assert dt_fast * fast.max_object_speed() <= 0.5 * lat.cell_m * (1 + 1e-9)
    assert dt_fast < dt_slow
    # after a parry the blade leaves: a chained map samples at the body's pace
    s = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    # the blade's tip: 0.6 rad/s at 0.5 m; the body's step back: 3 cm in 1 s
    assert object_speed(s) == s.max_object_speed() == pytest.approx(0.3)
    assert object_speed(s, 1.0, None, parry_time=1.0) == pytest.approx(0.03)
    assert object_speed(s, 0.7, None, parry_time=1.0) == pytest.approx(0.3)


# ----------------------------------------------------------------------- contact classes


def _limb_cell(lat: Lattice) -> tuple[int, np.ndarray]:
    """A feasible cell with a bent arm and the foil pointing forward, and its points."""
    geo = cell_geometry(lat)
    cell = np.ravel_multi_index(lat.nearest((0.2, -0.1), 0.3), lat.shape)
    j = int(np.searchsorted(geo.cells, cell))
    assert geo.cells[j] == cell
    return int(cell), geo.points[j]


@pytest.mark.parametrize("case", ["attack", "defence", "hit", "block", "free"])
def test_contact_classes_on_hand_built_cases(case: str) -> None:
    lat = Lattice(LIMB, 16, 12)
    cell, p = _limb_cell(lat)
    shoulder, elbow, hand, tip = p
    foil_mid = (hand + tip) / 2
    across = np.array([-(tip - hand)[1], (tip - hand)[0]]) / np.linalg.norm(tip - hand)
    if case == "attack":  # the tip inside the body, the foil's side outside
        objects = {"body": {"x_m": [tip[0] - 0.005, tip[0] + 0.2],
                            "y_m": [tip[1] - 0.3, tip[1] + 0.3]}}
        want = ATTACK
    elif case == "defence":  # a blade across the foil's middle
        objects = {"blade": {"shape": "segment", "window_s": [0.0, 1.0],
                             "points_m": [(foil_mid - 0.03 * across).tolist(),
                                          (foil_mid + 0.03 * across).tolist()]}}
        want = DEFENCE
    elif case == "hit":  # a blade across the forearm
        mid = (elbow + hand) / 2
        objects = {"blade": {"shape": "point", "window_s": [0.0, 1.0],
                             "points_m": [mid.tolist()]}}
        want = HIT
    elif case == "block":  # the foil's side through a body, the tip beyond it
        objects = {"body": {"x_m": [foil_mid[0] - 0.01, foil_mid[0] + 0.01],
                            "y_m": [foil_mid[1] - 0.5, foil_mid[1] + 0.5]}}
        want = BLOCK
    else:  # a blade far away
        objects = {"blade": {"shape": "point", "window_s": [0.0, 1.0],
                             "points_m": [[-0.6, 0.6]]}}
        want = FREE
    s = _scenario(objects)
    assert labels_at(s, lat, 0.5).ravel()[cell] == want
    # the exact workspace classes agree at the cell's own configuration
    from brain.contact import classify
    assert classify(p, scene_at(s, 0.5))[0] == want


def test_bad_arguments_name_the_field() -> None:
    s = _fast_blade(2.0)
    lat = Lattice(LIMB, 8, 6)
    with pytest.raises(ValueError, match="dt: "):
        occupancy(s, lat, dt=1.0)
    with pytest.raises(ValueError, match="horizon: "):
        occupancy(s, lat, t_from=0.5, horizon=0.2)
    with pytest.raises(ValueError, match="lattice: "):
        occupancy(s, Lattice(ROBOT, 8, 6))


@pytest.mark.parametrize("shape,points", [("segment", [[0.35, -0.3], [0.5, 0.2]]),
                                          ("rect", [[0.4, -0.1], [0.55, 0.05]])])
def test_shapes_extend_by_their_boundary(shape: str, points: list[list[float]]) -> None:
    lat = Lattice(LIMB, 10, 8)
    s = _scenario({"obstacles": [{"shape": shape, "points_m": points}]})
    occupied = labels_at(s, lat, 0.0) == BLOCK
    hand, alpha = extension_of_shape(LIMB, shape, np.array(points), spacing=0.01, n=40)
    touched = _cells_of(lat, hand, alpha) & lat.feasible
    assert touched.sum() > 20
    assert not (touched & ~occupied).any()
    hand, alpha = extension_of_shape(UNLIMITED, shape, np.array(points), spacing=0.01, n=40)
    assert not (occupied & ~_dilate(_cells_of(lat, hand, alpha))).any()


@pytest.mark.parametrize("seed", range(3))
def test_time_coherence_changes_no_label(seed: int) -> None:
    """The coherent driver skips tests an object's speed rules out; the labels stay those of
    the plain driver, sample for sample."""
    s = _random_scenario(seed) if seed else _fast_blade(12.0)
    plain, coherent = plain_and_coherent_labels(s, Lattice(LIMB, 10, 8))
    np.testing.assert_array_equal(coherent, plain)
    assert (plain != FREE).any()


def plain_and_coherent_labels(s: Scenario, lat: Lattice
                              ) -> tuple[NDArray[np.uint8], NDArray[np.uint8]]:
    """The labels of the scenario's time samples by the plain and by the time-coherent
    driver (the occupancy's time inflation, no runs)."""
    from brain.handspace import _kernels
    from brain.handspace.occupancy import object_speeds, obstacle_speed

    geo = cell_geometry(lat)
    times, dt = sample_times(s, lat, 0.0, s.horizon_s)
    sc = pack_scenes(window_scenes(s, times, dt / 2))
    hull, aabb = geo.grown(object_speed(s) * dt / 2)
    plain = _kernels.label_grid(hull, geo.axes, aabb, geo.tip_y, sc.blade, sc.n_blade, sc.body,
                                sc.has_body, sc.obs_kind, sc.obs)
    v_blade, v_body = object_speeds(s)
    coherent = _kernels.label_grid_coherent(hull, geo.axes, aabb, sc.blade, sc.n_blade,
                                            sc.body, sc.has_body, sc.obs_kind, sc.obs,
                                            v_blade * dt, v_body * dt,
                                            obstacle_speed(s) * dt)
    return plain, coherent
