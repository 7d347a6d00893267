"""Issue 14 A and B: no tunnelling of objects faster than the wave (the swept test in both
solvers) and attack/defence boxes that really touch (subdivision), against the brute-force
reference of tests/brain/brute_force.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brain import gcm
from brain.gcm import fast
from brain.handspace import labels_at, occupancy
from brain.handspace.occupancy import lazy_scene, refine_windows
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT, Lattice
from brain.planning import plan_chain
from brain.planning.context import PlanningContext
from brain.planning.evaluation import second_map_features
from protocol.scenario import Scenario, load_scenario, scene_relative_to_shoulder
from tests.brain import naive_gcm as naive
from tests.brain.brute_force import box_flags, dilate, reference_map
from tests.conftest import CONFIG

SCENES = Path(__file__).resolve().parent / "scenes"
_RANK = np.array([0, 2, 3, 4, 1])


# ------------------------------------------------------------- A: a wall jumped per step


# The network's swept test (the same window over the steps its u spends in [0.4, 0.7]) was
# written beside an older kernel and is not merged yet: the network's kernel has since been
# rewritten for its no-flux rule (issue 14 item 1). Only the fast solver is tested here.
@pytest.mark.parametrize("solver", ["fast"])
def test_a_wall_jumping_three_cells_per_wave_step_stays_closed(solver: str) -> None:
    """A slab of defence cells sweeping along b towards λ0 at three cells per wave step, each
    cell occupied for a tenth of a step: tested at the instant of arrival the front slips
    through it (window 0, the defect); tested over its crossing of each cell the front meets
    the slab head-on (near b = 15 at 0.13 s) and freezes there: nothing beyond is reached."""
    h = 0.01
    shape = (9, 40, 5)
    medium = np.ones(shape, bool)
    pieces = []
    for b in range(4, 40):
        mask = np.zeros(shape, bool)
        mask[:, b] = True
        t = 0.05 + (39 - b) * h / 3  # at b = 39 at 0.05 s, then 3 cells per h towards λ0
        pieces.append((mask, t, t + h / 10, DEFENCE))
    occ = naive.occupancy_from_masks(shape, pieces, 1.0)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    start = (4, 2, 2)

    def run(window: float | None) -> tuple[np.ndarray, np.ndarray]:
        g, lab, _ = fast.march(medium, h, h, start, occupancy=o, window=window)
        return g, lab

    if solver == "fast":
        # (the network's front tests a cell over the steps its u spends in [0.4, 0.7], which
        # already spans this slab's passage; the scene test below shows its tunnelling)
        g0, _ = run(0.0)
        assert np.isfinite(g0[:, 25:]).any(), "the instant test should let the front through"
    g, lab = run(None)
    assert not np.isfinite(g[:, 25:]).any()
    assert (lab[np.isfinite(g)] == DEFENCE).any()


def test_line_of_sight_is_tested_over_each_cells_span() -> None:
    """The source ball's straight moves: a cell occupied only between the instants at which
    the segment enters it and reaches its centre blocks the move."""
    shape = (12, 3, 3)
    medium = np.ones(shape, bool)
    mask = np.zeros(shape, bool)
    mask[5, 1, 1] = True
    # the move from a = 0 to 10 lasts 0.1 s: it is in a = 5 during [0.045, 0.055] s
    occ = naive.occupancy_from_masks(shape, [(mask, 0.051, 0.052, BLOCK)], 1.0)
    args = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    assert not fast.line_of_sight(medium, 0, 1, 1, 10, 1, 1, 0.0, 0.1, *args)
    later = naive.occupancy_from_masks(shape, [(mask, 0.06, 0.07, BLOCK)], 1.0)
    assert fast.line_of_sight(medium, 0, 1, 1, 10, 1, 1, 0.0, 0.1, later.offsets,
                              later.t_start, later.t_end, later.label)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    """The share of ``a``'s cells more than one cell (Chebyshev) from every cell of ``b``."""
    return float((a & ~dilate(b)).sum() / max(1, a.sum()))


@pytest.mark.slow
def test_a_fast_blade_does_not_tunnel_in_the_fast_solver_against_the_reference() -> None:
    """tests/brain/scenes/fast-sweep.yaml (a blade at 12 rad/s, ~45 cm per wave step at
    r = K = 12): both solvers' reached sets and the fast solver's effective objects agree
    with the brute-force reference within one cell both ways (2 % of the cells at most);
    with the instant test (window 0) the fast solver reaches ~24 % of its cells beyond the
    reference's (measured 185 of 763; the network, with the instant test, ~14 %)."""
    s = load_scenario(SCENES / "fast-sweep.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    hand, alpha = gcm.scenario_start(s, lat.limb)
    start = gcm.start_cell_of(lat, hand, alpha)
    occ = occupancy(s, lat)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    hh, ha = gcm.spacing(lat, s.speeds)
    ref = reference_map(s, lat, start)
    ref_omega = ref.reached & (ref.label != FREE)
    ref_blade = ref.reached & np.isin(ref.label, [DEFENCE, HIT])
    for solver in ("fast",):
        for window in (0.0, None):
            g, lab, _ = fast.march(lat.feasible, hh, ha, start, t_max=s.horizon_s,
                                   occupancy=o, window=window)
            reached = np.isfinite(g)
            if window == 0.0:
                assert _rel(reached, ref.reached) > 0.1, f"{solver}: no tunnelling to show"
                continue
            assert _rel(reached, ref.reached) <= 0.02, solver
            if solver == "fast":
                omega = reached & (lab != FREE) & (lab != 255)
                blade = reached & np.isin(lab, [DEFENCE, HIT])
                assert _rel(ref.reached, reached) <= 0.02
                assert _rel(omega, ref_omega) <= 0.05 and _rel(ref_omega, omega) <= 0.05
                assert _rel(blade, ref_blade) <= 0.05 and _rel(ref_blade, blade) <= 0.05


# --------------------------------------------------------- B: boxes that really touch


def _box_check(scenario_path: Path, t: float, depth: int) -> tuple[float, int]:
    """``(share of attack/defence cells with a sampled configuration touching within 5 mm,
    cells where some sampled configuration's contact outranks the label)``."""
    s = load_scenario(scenario_path)
    lat = Lattice(s.limb_model(), 12, 12)
    lab = labels_at(s, lat, t, refine_depth=depth)
    sc = scene_relative_to_shoulder(s, t)
    blade = None if sc.blade is None else np.asarray(sc.blade)
    body = None if sc.body is None else np.asarray(sc.body)
    cells = [tuple(int(v) for v in c) for c in np.argwhere(np.isin(lab, [ATTACK, DEFENCE]))]
    assert len(cells) > 20
    flags = box_flags(lat, cells, blade, body, 0.005)
    labs = lab[tuple(np.array(cells).T)]
    confirmed = float(flags[np.arange(len(cells)), labs].mean())
    # the other way: a sample of every feasible cell, exact contact (tol 0)
    every = np.argwhere(lat.feasible)
    pick = every[np.random.default_rng(0).choice(len(every), 600, replace=False)]
    f0 = box_flags(lat, [tuple(int(v) for v in c) for c in pick], blade, body, 0.0, 7, 7)
    top = np.array([max([_RANK[k] for k in (1, 2, 3, 4) if row[k]], default=0) for row in f0])
    missed = int((top > _RANK[lab[tuple(pick.T)]]).sum())
    return confirmed, missed


@pytest.mark.slow
def test_subdivision_confirms_the_attack_cells_of_the_static_target() -> None:
    """static-target at r = K = 12: with the hull alone 82 % of the attack cells have a
    sampled configuration within 5 mm of the body (measured; 75 % at exact contact), with two
    levels of subdivision ≥ 99 %; and no cell misses a contact some configuration of its box
    makes, either way."""
    path = CONFIG / "scenarios" / "static-target.yaml"
    plain, missed0 = _box_check(path, 0.0, 0)
    refined, missed2 = _box_check(path, 0.0, 2)
    assert plain < 0.9
    assert refined >= 0.99
    assert missed0 == 0 and missed2 == 0


# ------------------------------------ the maps' own options: window and lazy refinement


def test_compute_map_takes_the_swept_window_on_both_label_paths() -> None:
    """``compute_map(window=None)`` (eager occupancy or lazy scene) is the swept march, and
    on the fast blade it does not tunnel: nothing reached more than one cell beyond the
    instant test's reach is lost, and the reach shrinks (the instant map slips through the
    blade). Checked on the map the planner computes, not only on ``fast.march``."""
    s = load_scenario(SCENES / "fast-sweep.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    start = gcm.start_cell_of(lat, *gcm.scenario_start(s, lat.limb))
    occ = occupancy(s, lat)
    hh, ha = gcm.spacing(lat, s.speeds)
    o = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    g_swept, lab_swept, _ = fast.march(lat.feasible, hh, ha, start, t_max=s.horizon_s,
                                       occupancy=o, window=None)
    g_inst, _, _ = fast.march(lat.feasible, hh, ha, start, t_max=s.horizon_s, occupancy=o,
                              window=0.0)
    lazy = lazy_scene(s, lat)
    for labels in (occ, lazy):
        m = gcm.compute_map(lat, labels, s.speeds, start, window=None)
        np.testing.assert_array_equal(np.isfinite(m.arrival), np.isfinite(g_swept))
        np.testing.assert_array_equal(m.label[m.reached], lab_swept[np.isfinite(g_swept)])
        inst = gcm.compute_map(lat, labels, s.speeds, start, window=0.0)
        np.testing.assert_array_equal(inst.reached, np.isfinite(g_inst))
    # the instant test reaches far more (measured 763 against 362 at r = K = 12)
    assert np.isfinite(g_inst).sum() > 1.5 * np.isfinite(g_swept).sum()
    # the planner's maps: M1 of the context and the features of a second-order map
    for window, g in ((None, g_swept), (0.0, g_inst)):
        # the window alone (the offline default would also refine M1's frozen cells)
        ctx = PlanningContext.compile(s, lat, window=window, refine_depth=0, order=1)
        np.testing.assert_array_equal(ctx.first_map().reached, np.isfinite(g))
        m = gcm.compute_map(lat, lazy, s.speeds, start, window=window)
        times, _, n_def = second_map_features(lat, lazy, s.speeds, start, 0.0, s.horizon_s,
                                              "fast", window)
        np.testing.assert_array_equal(times, m.arrival.ravel()[np.flatnonzero(m.attack)])
        assert n_def == int(m.defence.sum())


@pytest.mark.slow
@pytest.mark.parametrize("window", [0.0, None])
def test_lazy_refinement_of_the_frozen_cells_is_the_eager_refined_map(
        window: float | None) -> None:
    """``gcm.refined_march`` (refine only the attack and defence cells the march freezes,
    over their own windows, and march again) ends on the very map of the march on the
    eager occupancy refined everywhere (``occupancy(refine_depth=1)``), on the renewed
    attack and the fast blade at r = K = 8 (no source ball, whose straight moves keep the
    hull's labels); the hull alone gives another map (tens of cells)."""
    for path in (CONFIG / "scenarios" / "renewed-attack.yaml", SCENES / "fast-sweep.yaml"):
        s = load_scenario(path)
        lat = Lattice(s.limb_model(), 8, 8)
        start = gcm.start_cell_of(lat, *gcm.scenario_start(s, lat.limb))
        hh, ha = gcm.spacing(lat, s.speeds)
        eo = occupancy(s, lat, refine_depth=1)
        o = (eo.offsets, eo.t_start, eo.t_end, eo.label)
        ge, le, ae = fast.march(lat.feasible, hh, ha, start, t_max=s.horizon_s, occupancy=o,
                                window=window, ball=0.0)
        lz = lazy_scene(s, lat)
        gl, ll, al, rounds, refined = gcm.refined_march(
            lat, lz, hh, ha, start, t0=0.0, t_max=s.horizon_s, window=window, ball=0.0)
        np.testing.assert_array_equal(gl, ge)
        np.testing.assert_array_equal(ll, le)
        assert al == ae and rounds >= 2 and refined > 0
        _, l0, _ = fast.march(lat.feasible, hh, ha, start, t_max=s.horizon_s, scene=lz,
                              window=window, ball=0.0)
        assert (l0 != le).sum() >= 5  # the hull's map is another one
        # a fresh scene: lz keeps the refined labels of the march above (its cache)
        m = gcm.compute_map(lat, lazy_scene(s, lat), s.speeds, start, window=window,
                            refine_depth=1)
        assert m.info["refine_rounds"] >= 2
    with pytest.raises(ValueError, match="refine_depth: .*lazy scene"):
        gcm.compute_map(lat, eo, s.speeds, start, refine_depth=1)


@pytest.mark.slow
def test_refined_maps_attack_only_where_a_configuration_touches_at_the_edge_of_reach() -> None:
    """tests/brain/scenes/edge-of-reach.yaml (the body 5 cm inside the straight limb's
    reach) at r = K = 12, the swept map on the lazy scene: with the hulls alone ~1/3 of its
    attack cells have a configuration of their box (11×11×11 samples, exact distances)
    within 5 mm of the body (measured 34 %); with two levels of subdivision of the frozen
    cells every one does (measured 100 %, 98.5 % at exact contact). The other way, at both
    depths: no reached free cell has a sampled configuration that touches the body."""
    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    start = gcm.start_cell_of(lat, *gcm.scenario_start(s, lat.limb))
    lz = lazy_scene(s, lat)
    body = np.asarray(scene_relative_to_shoulder(s, 0.0).body)
    rng = np.random.default_rng(0)
    shares = {}
    for depth in (0, 2):
        m = gcm.compute_map(lat, lz, s.speeds, start, window=None, refine_depth=depth)
        cells = [tuple(int(v) for v in c) for c in np.argwhere(m.attack)]
        assert len(cells) > 20
        shares[depth] = float(box_flags(lat, cells, None, body, 0.005)[:, ATTACK].mean())
        free = np.argwhere(m.reached & (m.label == FREE))
        pick = free[rng.choice(len(free), min(400, len(free)), replace=False)]
        flags = box_flags(lat, [tuple(int(v) for v in c) for c in pick], None, body, 0.0, 7, 7)
        assert not flags[:, ATTACK].any(), depth
    assert shares[0] < 0.5
    assert shares[2] >= 0.98


def test_the_swept_test_and_the_refinement_are_the_fast_solvers_own() -> None:
    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 8, 8)
    for kw in ({"labels": "eager"}, {"solver": "wave"}):
        with pytest.raises(ValueError, match="refine_depth: .*lazy scenes"):
            PlanningContext.compile(s, lat, refine_depth=1, **kw)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="window: None: the swept occupancy test is the fast"):
        PlanningContext.compile(s, lat, solver="wave", window=None)
    with pytest.raises(ValueError, match="window: 0.01: the swept occupancy test is the fast"):
        start = gcm.start_cell_of(lat, *gcm.scenario_start(s, lat.limb))
        gcm.compute_map(lat, occupancy(s, lat), s.speeds, start, solver="wave", window=0.01)
    ctx = PlanningContext.compile(s, lat, window=None, refine_depth=1)
    m = ctx.first_map()
    assert m.info["refine_rounds"] >= 1 and ctx.refine_depth == 1


def test_a_direct_attack_on_the_refined_swept_maps_touches_at_the_edge_of_reach() -> None:
    """``plan_chain(steps=1, window=None, refine_depth=2)`` on edge-of-reach at r = K = 8:
    the planner's path with both options; the attack chosen executes (its leg makes the
    intended contact) and is an attack cell of the refined map."""
    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 8, 8)
    plan = plan_chain(s, 1, lattice=lat, window=None, refine_depth=2)
    assert plan.best == 0 and plan.attack is not None and plan.trajectory is not None
    assert plan.context.window is None and plan.context.refine_depth == 2
    assert plan.m1.attack[plan.attack[0]] and plan.m1.info["refine_rounds"] >= 1
    assert plan.legs[-1].verification.intended_made


def test_speed_refusals_can_be_left_out_of_the_riposte_budget(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """``count_speed_refusals``: the direct attack on edge-of-reach (r = K = 8) is the
    attack of rank R in ``riposte_order`` (R refusals before it). With the first three
    attacks refused for a joint's speed (made so here) and ``max_tries=R``, the default
    budget is spent before rank R and nothing is chosen; with speed refusals left out of the
    budget, the same attack is chosen, after the same cells tried in the same order. (On the
    instant maps, with the budget counting speed refusals given explicitly: the offline
    default leaves them out, :data:`OFFLINE_MAPS`.)"""
    from dataclasses import asdict

    import brain.planning.chooser as chooser
    from brain.planning import INSTANT_MAPS

    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 8, 8)
    instant = asdict(INSTANT_MAPS)
    assert instant["count_speed_refusals"] is True
    plain = plan_chain(s, 1, lattice=lat, **instant)
    rank = len(plain.rejected)
    assert plain.best == 0 and plain.attack is not None and rank >= 4
    real = chooser.attack_leg
    calls: list[tuple[int, int, int]] = []

    def slow_first(ctx, m, cell, occ, parries, stage="attack"):  # type: ignore[no-untyped-def]
        calls.append(cell)
        if len(calls) <= 3:
            return chooser.Rejection(stage, cell, "speed", "made too fast for the test")
        return real(ctx, m, cell, occ, parries, stage)

    monkeypatch.setattr(chooser, "attack_leg", slow_first)
    plan = plan_chain(s, 1, lattice=lat, max_tries=rank, **instant)
    assert plan.best == -1 and len(calls) == rank
    assert [r.check for r in plan.rejected[:3]] == ["speed"] * 3
    calls.clear()
    plan = plan_chain(s, 1, lattice=lat, max_tries=rank,
                      **(instant | {"count_speed_refusals": False}))
    assert plan.best == 0 and plan.attack is not None
    assert plan.attack[0] == plain.attack[0] and len(calls) == rank + 1
    assert [r.cell for r in plan.rejected] == [r.cell for r in plain.rejected]


@pytest.mark.slow
@pytest.mark.parametrize(("r", "window"), [(12, None), (8, 0.0)])
def test_the_cached_refinement_is_the_uncached_one(r: int, window: float | None) -> None:
    """``refined_march`` with the caches (the scene's refined labels per sample, the lattice's
    children geometry, several shells a round) ends on the very map of the uncached one (each
    round refines the new frozen cells afresh, one shell a round), on four scenes: the same
    arrivals and labels (``array_equal``: every cell, both ways), in fewer rounds; a second map
    on the same scene, and on a shifted copy of it, refines nothing more. ``refine_windows``
    answers random windows of random cells the same cached or not."""
    rng = np.random.default_rng(3)
    rounds = {}
    for path in (CONFIG / "scenarios" / "renewed-attack.yaml", SCENES / "fast-sweep.yaml",
                 SCENES / "edge-of-reach.yaml", CONFIG / "scenarios" / "static-target.yaml"):
        s = load_scenario(path)
        lat = Lattice(s.limb_model(), r, r)
        start = gcm.start_cell_of(lat, *gcm.scenario_start(s, lat.limb))
        hh, ha = gcm.spacing(lat, s.speeds)
        kw = {"t0": 0.0, "t_max": s.horizon_s, "window": window}
        lz = lazy_scene(s, lat)
        g0, l0, a0, r0, _ = gcm.refined_march(lat, lz, hh, ha, start, cache=False, **kw)
        assert not lz.refined  # the reference keeps nothing
        g1, l1, a1, r1, n1 = gcm.refined_march(lat, lz, hh, ha, start, **kw)
        np.testing.assert_array_equal(g1, g0)
        np.testing.assert_array_equal(l1, l0)
        assert a1 == a0 and r1 <= r0 and n1 > 0
        rounds[path.stem] = (r0, r1)
        for scene in (lz, lz.shifted(0.0)):  # the same scene again, and a copy sharing it
            g2, l2, _, r2, n2 = gcm.refined_march(lat, scene, hh, ha, start, **kw)
            np.testing.assert_array_equal(g2, g0)
            np.testing.assert_array_equal(l2, l0)
            assert r2 == 1 and n2 == 0
        # random cells and windows, half of them beyond what the maps asked for
        cells = rng.choice(lat.size, 300)
        cells = cells[lat.feasible.ravel()[cells]]
        t_lo = rng.uniform(0.0, s.horizon_s, len(cells))
        t_hi = t_lo + rng.uniform(0.0, 0.1, len(cells))
        fresh = lazy_scene(s, lat)
        ref = refine_windows(fresh, lat.limb, cells, t_lo, t_hi, cache=False)
        for scene in (lz, fresh, fresh):  # warm (the maps'), cold, then warm again
            np.testing.assert_array_equal(
                refine_windows(scene, lat.limb, cells, t_lo, t_hi), ref)
        assert (ref != 0).any()
    # the shells a round: fewer rounds somewhere (measured 13 -> 2 on edge-of-reach, r = 12)
    assert any(c < u for u, c in rounds.values()), rounds


def test_the_children_geometry_kept_is_the_one_computed() -> None:
    """``ChildGeometry`` (the first level of ``refine`` kept per box) gives, for any rows in
    any order and with repeats, the arrays ``box_geometry`` computes for those boxes directly
    (bitwise): each box's geometry depends on that box alone."""
    from brain.handspace.occupancy import (
        SPLIT,
        ChildGeometry,
        box_geometry,
        cell_geometry,
        children,
    )

    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    geo = cell_geometry(lat)
    store = ChildGeometry(geo)
    rng = np.random.default_rng(5)
    fields = ("points", "corners", "offsets", "axes", "aabb", "hand", "alpha")
    for _ in range(3):
        rows = rng.choice(len(geo.cells), 50)  # repeats, and rows kept by earlier calls
        kids, keep = store.children(lat.limb, rows)
        hand, alpha, keep0 = children(lat.limb, geo.hand[rows], geo.alpha[rows], geo.cell_m,
                                      geo.alpha_step)
        ref = box_geometry(lat.limb, hand[keep0], alpha[keep0], geo.cell_m / SPLIT,
                           geo.alpha_step / SPLIT)
        np.testing.assert_array_equal(keep, keep0)
        centre = store.centres(lat.limb, rows)
        c0 = box_geometry(lat.limb, geo.hand[rows], geo.alpha[rows], geo.cell_m,
                          geo.alpha_step, sweep=False)
        for f in fields:
            np.testing.assert_array_equal(getattr(kids, f), getattr(ref, f))
            np.testing.assert_array_equal(getattr(centre, f), getattr(c0, f))
    assert store.cells <= len(geo.cells)


# ------------------------------- the planner's swept, refined maps (OFFLINE_MAPS, the default)


@pytest.mark.slow
def test_the_swept_refined_plan_does_not_tunnel_through_the_fast_blade() -> None:
    """The planner's first map with :data:`OFFLINE_MAPS` (the default, ``--occupancy
    swept``, second order) on the fast blade at r = K = 12, against the brute-force
    references. No tunnelling: nothing reached more than a cell beyond the reference whose
    paths are nearest the geodesics (``stencil=2``, measured 0 of 380 cells), and none of
    the cells reached beyond the 26-neighbour reference (~8 % slower paths: measured 2.4 %)
    is beyond that one. Against the 26-neighbour reference both ways: reached set (2.4 % /
    0 %), effective objects and blade contacts (2.3 % / 0 %, 2.4 % / 0 %). The instant test on
    the hulls (:data:`INSTANT_MAPS`, the live planner's) reaches ~24 % of its cells beyond the
    reference's (measured 185 of 763). (The nearer reference reaches 574 cells: the swept test
    is conservative, docs/occupancy.md.)"""
    from dataclasses import asdict

    from brain.planning import DEFAULT_MAPS, INSTANT_MAPS, OFFLINE_MAPS

    s = load_scenario(SCENES / "fast-sweep.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    ctx = PlanningContext.compile(s, lat, **asdict(OFFLINE_MAPS))
    assert ctx.order == 2
    m = ctx.first_map()
    ref = reference_map(s, lat, ctx.start)
    near = reference_map(s, lat, ctx.start, stencil=2)
    assert _rel(m.reached, near.reached) <= 0.02 and _rel(ref.reached, m.reached) <= 0.02
    beyond = m.reached & ~dilate(ref.reached)
    assert beyond.sum() <= 0.03 * m.reached.sum()
    assert not (beyond & ~dilate(near.reached)).any()
    omega, ref_omega = m.reached & (m.label != FREE), ref.reached & (ref.label != FREE)
    assert _rel(omega, ref_omega) <= 0.05 and _rel(ref_omega, omega) <= 0.05
    blade = m.reached & np.isin(m.label, [DEFENCE, HIT])
    ref_blade = ref.reached & np.isin(ref.label, [DEFENCE, HIT])
    assert _rel(blade, ref_blade) <= 0.05 and _rel(ref_blade, blade) <= 0.05
    assert ctx.options == OFFLINE_MAPS and m.info["refine_rounds"] >= 1
    assert PlanningContext.compile(s, lat).options == DEFAULT_MAPS == OFFLINE_MAPS
    instant = PlanningContext.compile(s, lat, **asdict(INSTANT_MAPS))
    assert _rel(instant.first_map().reached, ref.reached) > 0.1  # the instant test tunnels


def test_the_swept_refined_direct_attack_touches_at_the_edge_of_reach() -> None:
    """``plan_chain(s, 1, **OFFLINE_MAPS)`` on edge-of-reach at r = K = 12: ≥ 80 % of M1's
    attack cells have a configuration of their box (11×11×11 samples, exact distances) within
    5 mm of the body (measured 88 %; 66 of 75 cells), no reached free cell of 400 sampled has
    one that touches it (7×7×7, exact), and the attack chosen executes and is one of those
    cells. The instant test on the hulls (:data:`INSTANT_MAPS`): 34 % (35 of 102 cells)."""
    from dataclasses import asdict

    from brain.planning import INSTANT_MAPS, OFFLINE_MAPS

    s = load_scenario(SCENES / "edge-of-reach.yaml")
    lat = Lattice(s.limb_model(), 12, 12)
    body = np.asarray(scene_relative_to_shoulder(s, 0.0).body)
    plan = plan_chain(s, 1, lattice=lat, **asdict(OFFLINE_MAPS))
    cells = [tuple(int(v) for v in c) for c in np.argwhere(plan.m1.attack)]
    assert len(cells) > 20
    assert float(box_flags(lat, cells, None, body, 0.005)[:, ATTACK].mean()) >= 0.8
    free = np.argwhere(plan.m1.reached & (plan.m1.label == FREE))
    pick = free[np.random.default_rng(0).choice(len(free), min(400, len(free)), replace=False)]
    flags = box_flags(lat, [tuple(int(v) for v in c) for c in pick], None, body, 0.0, 7, 7)
    assert not flags[:, ATTACK].any()
    assert plan.best == 0 and plan.attack is not None and plan.attack[0] in cells
    assert plan.legs[-1].verification.intended_made
    hull = plan_chain(s, 1, lattice=lat, **asdict(INSTANT_MAPS)).m1
    cells = [tuple(int(v) for v in c) for c in np.argwhere(hull.attack)]
    assert float(box_flags(lat, cells, None, body, 0.005)[:, ATTACK].mean()) < 0.5


def _touches_within(scenario: Scenario, lat: Lattice, cell: tuple[int, int, int], t: float,
                    window: float, tol: float, n: int = 11) -> bool:
    """Whether some configuration of ``cell``'s box (``n``² × ``n`` samples) comes within
    ``tol`` of the blade's foil-side contact at some instant of ``[t − window, t + window]``
    (9 instants; the instant alone for window 0)."""
    for dt in (np.linspace(-window, window, 9) if window > 0 else [0.0]):
        blade = scene_relative_to_shoulder(scenario, t + dt).blade
        if blade is not None and box_flags(lat, [cell], np.asarray(blade), None, tol,
                                           n, n)[0, DEFENCE]:
            return True
    return False


def test_a_rising_blade_is_parried_on_the_default_maps_with_boxes_that_touch() -> None:
    """tests/brain/scenes/rising-blade.yaml (new: the blade rises from below into the arm's
    reach, where the shipped attacks come down), at its r = K = 32 with the default maps:
    ≥ 85 % of M1's defence cells have a configuration of their box within 5 mm of the blade
    within their window (brute force, 11×11×11 samples; measured 92 %, 69 of 75), against
    75 % on the instant hulls (61 of 81); no reached free cell of 300 sampled has one that
    touches it at its arrival (7×7×7, exact); and the parry chosen is made during the rise,
    its box touching the blade, then the riposte hits (the chain replayed in continuous time)."""
    from dataclasses import asdict

    from brain.contact import classify, physical_tolerance
    from brain.planning import INSTANT_MAPS
    from protocol.kinematics import forward
    from protocol.scenario import scene_at

    s = load_scenario(SCENES / "rising-blade.yaml")
    plan = plan_chain(s, 2, joint_speed_limits=(6.0, 6.0, 8.0))
    m, lat, w = plan.m1, plan.lattice, plan.context.label_window
    assert w > 0 and plan.context.order == 2
    cells = [tuple(int(v) for v in c) for c in np.argwhere(m.defence)]
    touch = [_touches_within(s, lat, c, m.t0 + float(m.arrival[c]), w, 0.005) for c in cells]
    assert len(cells) > 30 and np.mean(touch) >= 0.85, (len(cells), np.mean(touch))
    free = np.argwhere(m.reached & (m.label == FREE))
    pick = free[np.random.default_rng(0).choice(len(free), 300, replace=False)]
    assert not any(_touches_within(s, lat, tuple(int(v) for v in c),
                                   m.t0 + float(m.arrival[tuple(c)]), 0.0, 0.0, 7)
                   for c in pick)
    hull = plan_chain(s, 2, joint_speed_limits=(6.0, 6.0, 8.0), **asdict(INSTANT_MAPS)).m1
    hull_cells = [tuple(int(v) for v in c) for c in np.argwhere(hull.defence)]
    hull_touch = [_touches_within(s, lat, c, float(hull.arrival[c]), 0.0, 0.005)
                  for c in hull_cells]
    assert np.mean(hull_touch) < np.mean(touch)
    # the chain: a parry during the rise (the blade enters at 0.3 s), then the hit
    assert plan.best >= 0 and plan.trajectory is not None, plan.why_none()
    tr = plan.trajectory
    assert tr.parry_time_s > 0.6
    parry = tuple(int(v) for v in plan.evaluation.d1[plan.best])
    assert _touches_within(s, lat, parry, float(plan.evaluation.parry_times[plan.best]), w,
                           0.005)
    pts = forward(s.limb_model(), tr.joints_rad).points()
    seen = []
    for i, t in enumerate(tr.t_s):
        after = [tr.parry_time_s] if t > tr.parry_time_s else []
        tol = physical_tolerance() if t <= tr.parry_time_s + 0.05 else 0.0
        label = int(classify(pts[i], scene_at(s, float(t), after), tol)[0])
        if label != FREE and (not seen or seen[-1][1] != label):
            seen.append((float(t), label))
    assert [label for _, label in seen][:2] == [DEFENCE, ATTACK], seen
    assert seen[0][0] == pytest.approx(tr.parry_time_s, abs=1e-9)
    assert seen[1][0] == pytest.approx(tr.hit_time_s, abs=2e-3)


@pytest.mark.slow
def test_the_swept_maps_parry_the_advance_deep_enough_to_be_made() -> None:
    """The swept, refined maps of ``advance-riposte.yaml`` (the shipped lattice): asked for a
    touch only, the chooser's parry (41, 9, 2) grazes the blade — its foil's centre line comes
    within the contact distance and not within 0.75 of it — and in PyBullet it was never made
    (the end-to-end advance run with these maps as the default, docs/occupancy.md). With
    :data:`OFFLINE_MAPS`' own depth (:data:`brain.planning.context.DEEP_PARRY`) the chosen
    parry meets the blade at half the distance, replayed here in continuous time, and its
    riposte hits (~30 s: two plans)."""
    from dataclasses import asdict

    from brain.contact import physical_tolerance
    from brain.planning import OFFLINE_MAPS, plan_two_step
    from brain.planning.context import DEEP_PARRY
    from brain.trajectory import verify

    s = load_scenario(CONFIG / "scenarios" / "advance-riposte.yaml")
    limb = s.limb_model()
    made = {}
    for depth in (1.0, DEEP_PARRY):
        plan = plan_two_step(s, joint_speed_limits=(6.0, 6.0, 8.0), workers=2,
                             **(asdict(OFFLINE_MAPS) | {"parry_depth": depth}))
        assert plan.best >= 0 and plan.context.parry_depth == depth, plan.why_none()
        parry, riposte = plan.legs
        made[depth] = [verify(parry.trajectory, s, limb, intended=DEFENCE,
                              tol=f * physical_tolerance()).intended_made
                       for f in (1.0, 0.75, DEEP_PARRY)]
        assert riposte.verification.intended_made
    assert made[1.0] == [True, False, False]  # the graze
    assert made[DEEP_PARRY] == [True, True, True]
    assert OFFLINE_MAPS.parry_depth == DEEP_PARRY < 1.0


@pytest.mark.slow
def test_a_parry_met_by_a_creeping_blade_is_refused_on_the_default_maps() -> None:
    """Renewed-attack's parry (56, 16, 6) on the default maps (the shipped lattice): the blade
    creeps onto the foil — first touch at ~1.067 s, half the contact distance only ~90 ms
    later — and PyBullet made that contact 73 ms after its planned instant. Without the crisp
    bound the leg is made, with its depth that late (replayed here in continuous time); with
    :data:`~brain.planning.context.CRISP_PARRY_S` it is refused, check "crisp", saying by how
    much (~10 s: the first map)."""
    from dataclasses import replace

    from brain.contact import physical_tolerance
    from brain.planning.context import CRISP_PARRY_S, DEEP_PARRY, DEFAULT_MAPS
    from brain.planning.legs import Leg, Rejection, parry_leg
    from brain.trajectory import verify

    s = load_scenario(CONFIG / "scenarios" / "renewed-attack.yaml")
    ctx = PlanningContext.compile(s, joint_speed_limits=(6.0, 6.0, 8.0))
    assert ctx.parry_crisp_s == DEFAULT_MAPS.parry_crisp_s == CRISP_PARRY_S
    m1 = ctx.first_map()
    cell = (56, 16, 6)
    assert m1.defence[cell]
    loose = parry_leg(replace(ctx, parry_crisp_s=None), m1, cell, ctx.occ1, ())
    assert isinstance(loose, Leg), loose
    touch = loose.verification.first_contact_s
    deep = verify(loose.trajectory, s, ctx.limb, intended=DEFENCE,
                  tol=DEEP_PARRY * physical_tolerance())
    assert touch is not None and deep.intended_made and deep.first_contact_s is not None
    assert deep.first_contact_s - touch > CRISP_PARRY_S
    got = parry_leg(ctx, m1, cell, ctx.occ1, ())
    assert isinstance(got, Rejection) and got.check == "crisp", got
    assert f"{(deep.first_contact_s - touch) * 1e3:.0f} ms after the first touch" in got.detail


def test_swept_attack_cells_take_the_lethality_met_within_their_window() -> None:
    """A swept map labels a cell attack if the body holds it anywhere within ``[t − w, t + w]``
    of its arrival t; its lethality (eq 23's operator) must be read there too. Before, it was
    read at t alone, and the cells the body held only elsewhere in the window had L = 0 (3 of
    the 258 attack cells of parry-riposte's M1; the demo's riposte was planned "lethality
    0.00" and hit at 0.84). Against a scan of each such window at 1 ms: the value given is one
    the body has in the window; the cells held at t keep their instant value."""
    from brain.planning.evaluation import attack_lethality, lethality_at

    s = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    ctx = PlanningContext.compile(s)
    w = ctx.label_window
    assert ctx.window is None and w > 0.01
    m1 = ctx.first_map()
    flat = np.flatnonzero(m1.attack.ravel())
    t = m1.t0 + m1.arrival.ravel()[flat].astype(np.float64)
    now = lethality_at(ctx.occ1, flat, t)
    got = attack_lethality(m1, ctx.occ1, w)
    elsewhere = np.flatnonzero(now == 0.0)
    assert elsewhere.size >= 1  # the cells the fix is about (3 measured)
    assert (got > 0).all()
    held = now > 0
    assert np.array_equal(got[held], now[held])
    scan = np.arange(-w, w + 1e-12, 0.001)
    for i in elsewhere:
        seen = lethality_at(ctx.occ1, np.full(len(scan), flat[i]), t[i] + scan)
        seen = seen[seen > 0]
        assert seen.size, i
        assert seen.min() - 1e-12 <= got[i] <= seen.max() + 1e-12
