"""The anytime planner of the live bout (issue 16 part 3, ``brain/planning/anytime.py``): the
chain it returns executes (checked again here, independently of the planner's own checks, in
continuous time against the predicted scene and, for the parry, against the true one), starts
where the arm stands, keeps the joints' speeds; and its fitness (eq 25) is compared with the
exhaustive plan's on the same predicted scenario, both ways. No timing is asserted (the
figures are ``bench/bench_fence.py``'s).

At r = K = 16 (the exhaustive plan at 32 takes ~16 s a scenario); about 30 s in all on two
cores."""

from __future__ import annotations

import time
from dataclasses import asdict, replace
from functools import cache

import numpy as np
import pytest

from brain.contact import physical_tolerance
from brain.fitness import PRESETS
from brain.lattice import ATTACK, DEFENCE
from brain.opponents import generate
from brain.planning import plan_two_step
from brain.planning.anytime import (
    LIVE_MAPS,
    LIVE_PARRY_DEPTH,
    LIVE_RIPOSTE_MARGIN_M,
    AnytimePlanner,
    held_contact,
    held_contact_reference,
    lead_in,
    live_planner,
    retreated,
    warm_lattice,
)
from brain.planning.context import PlanningContext
from brain.planning.legs import Rejection, follow_through, joint_speeds, parry_leg
from brain.predict import detect, predicted_scenario
from brain.trajectory import SAMPLE_DT, Trajectory, verify
from protocol.kinematics import check_joint_limits, inverse
from protocol.scenario import Scenario, load_scenario, scene_series
from tests.conftest import CONFIG

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml
BUDGET_S = 0.25
R = K = 16


def _base() -> Scenario:
    return load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")


def _cases() -> dict[str, Scenario]:
    base = _base()
    out = {"parry-riposte": base}
    for family, seed in (("arc-above", 3), ("arc-below", 5), ("thrust", 7), ("arc-above", 11)):
        out[f"{family}-{seed}"] = generate(family, seed, base).scenario  # type: ignore[arg-type]
    return out


CASES = _cases()


@cache
def _planner() -> AnytimePlanner:
    return AnytimePlanner(warm_lattice(_base().limb_model(), R, K), joint_speed_limits=LIMITS)


@cache
def _situation(name: str) -> tuple[Scenario, float]:
    """The predicted scenario the bout plans on (t = 0 at detection + the budget), and its
    t = 0 on the scene clock."""
    truth = CASES[name]
    got = detect(truth)
    assert got is not None, name
    prediction, t_detect = got
    t0 = t_detect + BUDGET_S
    scenario = predicted_scenario(prediction, truth, t0)
    return scenario.model_copy(update={"lattice": scenario.lattice.model_copy(
        update={"r": R, "k": K})}), t0


@cache
def _anytime(name: str):  # type: ignore[no-untyped-def]
    return _planner().plan(_situation(name)[0])


@cache
def _exhaustive(name: str):  # type: ignore[no-untyped-def]
    # on the live planner's maps (LIVE_MAPS, whatever the offline default): the screen is
    # compared with the exhaustive choice over the same first map and D1
    return plan_two_step(_situation(name)[0], lattice=_planner().lattice,
                         joint_speed_limits=LIMITS, **asdict(LIVE_MAPS))


@pytest.mark.parametrize("name", list(CASES))
def test_the_anytime_chain_executes(name: str) -> None:
    """Every case has a parry (the screen finds one); where a riposte exists (the exhaustive
    plan finds a chain) the anytime planner finds one too, and both legs execute; where none
    does (two of these opponents stand out of reach after the parry at r = K = 16) it says
    so and the parry alone is what the arm makes."""
    scenario, t0 = _situation(name)
    choice, plan = _anytime(name)
    assert choice.leg is not None, f"{name}: no parry ({choice.rejected[:3]})"
    limb = scenario.limb_model()
    tol = physical_tolerance()
    parry = choice.leg
    # the parry, replayed on the predicted scene: the foil meets the blade, nothing before
    check = verify(parry.trajectory, scenario, limb, intended=DEFENCE, tol=tol)
    assert check.ok and check.intended_made, (name, check)
    tp = parry.contact_time
    assert tp is not None
    # and on the true scene (the opponent's script, which the brain never saw), at the same
    # instants of the scene clock: the prediction was right, so is the parry
    truth = CASES[name]
    on_truth = verify(replace(parry.trajectory, t0=parry.trajectory.t0 + t0), truth, limb,
                      intended=DEFENCE, tol=tol)
    assert on_truth.ok and on_truth.intended_made, (name, on_truth)
    assert on_truth.first_contact_s == pytest.approx(check.first_contact_s, abs=2e-3)
    assert (joint_speeds(parry.trajectory) <= np.asarray(LIMITS)).all()
    first = choice.trajectory()
    assert first is not None and first.parry_times_s == (tp,)
    exhaustive = _exhaustive(name)
    assert (plan.best >= 0) == (exhaustive.best >= 0), (name, plan.why_none())
    if plan.best < 0:
        assert plan.trajectory is None and plan.why_none()
        return
    assert plan.trajectory is not None
    assert plan.legs[0] is parry and plan.trajectory.parry_times_s == (tp,)
    riposte = plan.legs[1]
    # the riposte, on the scene after that parry: it hits, nothing before
    hit = verify(riposte.trajectory, scenario, limb, parry_time=(tp,), intended=ATTACK)
    assert hit.ok and hit.intended_made, (name, hit)
    assert riposte.trajectory.t0 == pytest.approx(parry.end_time)  # one continuous motion
    # the streamed parry is the chain's beginning
    n = len(first.t_s)
    np.testing.assert_array_equal(plan.trajectory.joints_rad[:n], first.joints_rad)
    # streamed as the bout streams it: from where the arm stands, within limits and speeds
    sent = lead_in(plan.trajectory, limb, scenario.start.joints_rad, -0.05, LIMITS)
    assert sent.joints_rad[0] == pytest.approx(scenario.start.joints_rad, abs=1e-12)
    check_joint_limits(limb, sent.joints_rad, field="chain")
    speeds = np.abs(np.diff(sent.joints_rad, axis=0) / np.diff(sent.t_s)[:, None]).max(0)
    assert (speeds <= np.asarray(LIMITS) + 1e-9).all(), (name, speeds)


@pytest.mark.parametrize("name", list(CASES))
def test_the_anytime_fitness_against_the_exhaustive_plan(name: str) -> None:
    """Eq 25 of the anytime parry, read in the exhaustive evaluation of D1 (the features are
    relative to the whole of D1): never above the exhaustive choice's (that one is the best
    executable parry in fitness order, and the anytime parry executes with a riposte on the
    same checks: above it, one of the two is wrong). How far below is the benchmark's figure
    (at r = K = 16 it loses up to ~10 % on these cases; at 32, the slow test below)."""
    choice, plan = _anytime(name)
    exhaustive = _exhaustive(name)
    if plan.best < 0:
        assert exhaustive.best < 0
        return
    ev = exhaustive.evaluation
    assert ev is not None and exhaustive.best >= 0
    f = ev.compound(PRESETS["opening"])
    cells = [ev.cell(i) for i in range(len(ev.d1))]
    assert choice.cell in cells  # the same first map, the same D1
    f_any = f[cells.index(choice.cell)]
    f_ex = f[exhaustive.best]
    assert f_any <= f_ex + 1e-12, (name, f_any, f_ex)
    assert f_any > 0


@pytest.mark.slow
def test_at_the_shipped_lattice_the_anytime_parry_is_within_5_percent() -> None:
    """parry-riposte.yaml at r = K = 32 (the bout's lattice): the anytime chain's eq 25
    within 5 % of the exhaustive one's (the issue's figure for a coarse ranking), and not
    above it (~20 s: one exhaustive plan)."""
    truth = _base()
    got = detect(truth)
    assert got is not None
    scenario = predicted_scenario(got[0], truth, got[1] + BUDGET_S)
    planner = AnytimePlanner(warm_lattice(truth.limb_model(), 32, 32), joint_speed_limits=LIMITS)
    choice, plan = planner.plan(scenario)
    assert plan.best == 0 and plan.trajectory is not None
    exhaustive = plan_two_step(scenario, lattice=planner.lattice, joint_speed_limits=LIMITS,
                               **asdict(LIVE_MAPS))  # the same maps (as _exhaustive)
    ev = exhaustive.evaluation
    assert ev is not None and exhaustive.best >= 0
    f = ev.compound(PRESETS["opening"])
    f_any = f[[ev.cell(i) for i in range(len(ev.d1))].index(choice.cell)]
    f_ex = f[exhaustive.best]
    assert 0.95 * f_ex <= f_any <= f_ex + 1e-12, (f_any, f_ex)


def test_the_screen_kernel_is_its_reference() -> None:
    """The compiled held-contact screen against the plain-NumPy one, on every cell of D1 of
    each case, and on a blade held in the way (every cell then touches) and one far off."""
    planner = _planner()
    n_true = n_all = 0
    for name in CASES:
        choice = _anytime(name)[0]
        s = choice.screen
        for depth in (1.0, LIVE_PARRY_DEPTH):
            got = held_contact(choice.context, s.d1, s.arrival, depth=depth)
            ref = held_contact_reference(choice.context, s.d1, s.arrival, depth=depth)
            np.testing.assert_array_equal(got, ref)
            n_true += int(got.sum())
            n_all += len(got)
    assert 0 < n_true < n_all  # neither all nor none: the comparison is not vacuous
    del planner


def _made_at(trajectory, scenario: Scenario, f: float) -> bool:  # type: ignore[no-untyped-def]
    """Whether the parry's first contact, with the contact distance scaled by ``f``, is the
    foil on the blade (nothing before it)."""
    check = verify(trajectory, scenario, scenario.limb_model(), intended=DEFENCE,
                   tol=f * physical_tolerance())
    return check.ok and check.intended_made


def test_the_live_parry_meets_the_blade_at_its_depth() -> None:
    """The defect (issues 14 and 16): a parry accepted when the surfaces only touch is lost to
    the few mm the arm tracks its stream off. On ``thrust-7`` the planner that asks for no
    depth parries at a cell where the blade only grazes the foil (made at the full contact
    distance, not at half of it); the live planner's parry is made at
    ``LIVE_PARRY_DEPTH`` of it, on the prediction and on the opponent's true script, and on
    every case it parries. The check is replayed here, not read from the planner."""
    graze = _anytime("thrust-7")[0]
    assert graze.leg is not None and graze.context.parry_depth == 1.0
    scenario, t0 = _situation("thrust-7")
    assert _made_at(graze.leg.trajectory, scenario, 1.0)
    assert not _made_at(graze.leg.trajectory, scenario, LIVE_PARRY_DEPTH)
    live = live_planner(_planner().lattice, LIMITS)
    assert live.parry_depth == LIVE_PARRY_DEPTH < 1.0
    deep, shallow = [], []
    for name in CASES:
        scenario, t0 = _situation(name)
        choice = live.parry(scenario)
        assert choice.context.parry_depth == LIVE_PARRY_DEPTH
        assert choice.leg is not None, name  # every case has at least a graze
        traj = choice.leg.trajectory
        if choice.shallow:
            # none met the blade that deep: the first grazing parry rather than none, which
            # was refused for its depth alone and is made at the full distance
            shallow.append(name)
            assert [r.check for r in choice.rejected if r.cell == choice.cell] == ["depth"]
            assert _made_at(traj, scenario, 1.0) and not _made_at(traj, scenario,
                                                                  LIVE_PARRY_DEPTH), name
            continue
        deep.append(name)
        assert _made_at(traj, scenario, LIVE_PARRY_DEPTH), name
        assert _made_at(replace(traj, t0=traj.t0 + t0), CASES[name], LIVE_PARRY_DEPTH), name
        assert choice.cell is not None and bool(
            choice.screen.held_contact[choice.index]), name  # the screen held it deep too
    # measured at r = K = 16: arc-above-3 has only grazes; thrust-7 a deeper parry elsewhere
    assert "thrust-7" in deep and len(deep) >= 4 and shallow == ["arc-above-3"], (deep, shallow)
    assert live.parry(_situation("thrust-7")[0]).cell != graze.cell


def test_a_grazing_parry_is_refused_by_its_depth_and_named() -> None:
    """The graze of ``thrust-7`` made into a leg in a context that asks for a depth: refused
    with check "depth" (the reason a user reads), accepted in one that does not."""
    graze = _anytime("thrust-7")[0]
    assert graze.cell is not None
    scenario = _situation("thrust-7")[0]
    for depth, refused in ((1.0, False), (LIVE_PARRY_DEPTH, True)):
        ctx = PlanningContext.compile(scenario, _planner().lattice, joint_speed_limits=LIMITS,
                                      labels="lazy",
                                      **(asdict(LIVE_MAPS) | {"parry_depth": depth}))
        m1 = _planner().first_map(ctx)
        got = parry_leg(ctx, m1, graze.cell, ctx.occ1, ctx.parries, "parry 1", 0.06)
        assert isinstance(got, Rejection) is refused, (depth, got)
        if refused:
            assert isinstance(got, Rejection) and got.check == "depth"
            assert "grazes" in got.detail and "0.50 of the contact distance" in got.detail


@pytest.mark.parametrize("depth", [0.0, -0.5, 1.5, float("nan")])
def test_a_parry_depth_outside_0_1_is_refused(depth: float) -> None:
    with pytest.raises(ValueError, match="parry_depth"):
        PlanningContext.compile(_base(), _planner().lattice, parry_depth=depth)


def test_the_screen_orders_the_held_contacts_first() -> None:
    choice = _anytime("parry-riposte")[0]
    s = choice.screen
    held = s.held_contact[s.order]
    assert held.any() and not held[np.argmax(~held):].any()  # True..., then False...
    est = s.riposte_estimate[s.order][held]
    assert (np.diff(est) >= 0).all()
    assert choice.tried >= 1 and choice.index == s.order[choice.tried - 1]


def test_the_lead_in_refuses_a_move_too_fast() -> None:
    scenario, _ = _situation("parry-riposte")
    plan = _anytime("parry-riposte")[1]
    assert plan.trajectory is not None
    limb = scenario.limb_model()
    far = np.asarray(plan.trajectory.joints_rad[0]) + np.array([0.5, 0.0, 0.0])
    with pytest.raises(ValueError, match="shoulder"):
        lead_in(plan.trajectory, limb, far, -0.05, LIMITS)  # 10 rad/s
    with pytest.raises(ValueError, match="t_from"):
        lead_in(plan.trajectory, limb, far, plan.trajectory.t_s[0], LIMITS)
    ok = lead_in(plan.trajectory, limb, far, -0.1, LIMITS)  # 5 rad/s
    assert ok.joints_rad[0] == pytest.approx(far)


def test_a_flash_attack_gets_no_chain_and_says_why() -> None:
    """An opponent that touches within 40 ms of entering P (brain.opponents' flash): by the
    time it is detected and the budget spent, nothing parries it — the planner says so."""
    truth = generate("flash", 2, _base()).scenario
    got = detect(truth)
    assert got is not None
    scenario = predicted_scenario(got[0], truth, got[1] + BUDGET_S)
    scenario = scenario.model_copy(update={"lattice": scenario.lattice.model_copy(
        update={"r": R, "k": K})})
    choice, plan = _planner().plan(scenario)
    assert plan.best == -1 and plan.trajectory is None
    assert plan.why_none()


@pytest.mark.parametrize("name", ["parry-riposte", "thrust-7"])
def test_the_shorter_first_map_is_the_full_one_where_it_reaches(name: str) -> None:
    """The anytime M1 looks PARRY_HORIZON_S ahead: every cell it reaches has the arrival and
    the label of the offline M1 (the whole bout's), and it reaches exactly the cells the full
    one reaches by then — so its D1 is the part of the exhaustive D1 within the horizon."""
    choice = _anytime(name)[0]
    ctx = choice.context
    short = choice.m1
    full = ctx.first_map()
    assert _planner().parry_horizon_s is not None
    assert ctx.span_s > _planner().parry_horizon_s  # the horizon does cut something
    within = np.isfinite(full.arrival) & (full.arrival <= _planner().parry_horizon_s)
    reached = np.isfinite(short.arrival)
    np.testing.assert_array_equal(reached, within)
    np.testing.assert_array_equal(short.arrival[reached], full.arrival[reached])
    np.testing.assert_array_equal(short.label[reached], full.label[reached])
    assert reached.sum() < np.isfinite(full.arrival).sum()  # the horizon did cut the map


def test_the_retreated_scene_moves_the_body_back_after_the_parry_only() -> None:
    """``retreated``: the body comes no nearer than at t = 0, and from the parry on it steps
    back the margin over ``over_s`` on top of its own reaction; the blade is untouched; a bad
    margin is refused naming it."""
    base = _base()  # the body steps in 6 cm over 1 s; after a parry, back 3 cm over 1 s
    far = retreated(base, 0.02, over_s=0.5)
    t = np.array([0.0, 0.5, 1.0, 1.2, 1.5, 2.0, 3.0])
    tp = 1.0
    near = scene_series(base, t, (tp,))
    got = scene_series(far, t, (tp,))
    x0 = base.objects.body.x_m[0] if base.objects.body is not None else np.nan
    # before the parry: held at t = 0 (the step in is dropped); after: the base's reaction
    # from there, plus the margin's ramp (0.04 m/s for 0.5 s, then 2 cm)
    own_after = near.body[:, 0] - near.body[t <= tp][-1, 0]
    ramp = 0.02 * np.clip((t - tp) / 0.5, 0.0, 1.0)
    want = np.where(t <= tp, x0, x0 + own_after + ramp)
    np.testing.assert_allclose(got.body[:, 0], want, atol=1e-12)
    assert (got.body[:, 0] >= near.body[:, 0] - 1e-12).all()
    np.testing.assert_array_equal(got.blade, near.blade)
    np.testing.assert_array_equal(scene_series(far, t, None).present,
                                  scene_series(base, t, None).present)
    for bad in (-0.01, float("nan")):
        with pytest.raises(ValueError, match="margin_m"):
            retreated(base, bad)


def test_the_live_riposte_gives_up_at_its_deadline() -> None:
    """A riposte search asked to stop before it starts tries nothing and says why (the bout
    passes the instant past which the riposte could no longer be streamed)."""
    choice = _anytime("parry-riposte")[0]
    plan = _planner().riposte(choice, give_up_at=time.monotonic() - 1.0)
    assert plan.best == -1 and plan.trajectory is None
    assert any(r.check == "deadline" for r in plan.rejected), plan.rejected
    assert any("ran out of time" in line for line in plan.why_none())


def test_the_live_parry_gives_up_at_its_deadline() -> None:
    """A parry search asked to stop before it starts tries nothing and says why (the bout
    passes the instant past which a parry could no longer be streamed in time); given time,
    the same search finds its parry."""
    scenario = _situation("parry-riposte")[0]
    planner = _planner()
    late = planner.parry(scenario, give_up_at=time.monotonic() - 1.0)
    assert late.leg is None and late.trajectory() is None and late.tried == 0
    assert [r.check for r in late.rejected] == ["deadline"], late.rejected
    assert "ran out of time after 0 tried" in late.rejected[0].detail
    timely = planner.parry(scenario, give_up_at=time.monotonic() + 60.0)
    assert timely.leg is not None and timely.tried >= 1
    assert all(r.check != "deadline" for r in timely.rejected)


def test_the_live_planner_does_not_count_speed_refusals() -> None:
    live = live_planner(_planner().lattice, LIMITS)
    assert live.riposte_margin_m == LIVE_RIPOSTE_MARGIN_M > 0
    ctx = live.context(_situation("parry-riposte")[0])
    assert ctx.count_speed_refusals is False
    assert _planner().context(_situation("parry-riposte")[0]).count_speed_refusals is True
    # the live maps keep the instant test on the hulls (LIVE_MAPS' docstring: the 250 ms),
    # given explicitly, whatever the offline default (DEFAULT_MAPS)
    assert (ctx.window, ctx.refine_depth) == (LIVE_MAPS.window, LIVE_MAPS.refine_depth)
    assert (ctx.window, ctx.refine_depth) == (0.0, 0)
    assert "refine_rounds" not in live.first_map(ctx).info


def test_an_attack_follows_through_no_faster_than_its_joints_allow() -> None:
    """An attack that ends 6 mm short of full reach, its hand moving straight out at 0.1 m/s
    (its joints within the limits): carried on at that velocity, the follow-through comes to
    the singular stretched arm, where the shoulder and elbow must turn ever faster (10.7 and
    21.4 rad/s, against 6). Given the limits it holds at the last sample within them instead
    (before the fix: ~25 ms of verifications per riposte of a far body, then refused for
    speed)."""
    limb = _base().limb_model()
    lattice = warm_lattice(limb, 12, 12)
    n, reach = 40, limb.reach_max - 0.006
    out = np.array([np.cos(0.3), np.sin(0.3)])
    hand = (reach - 0.1 * SAMPLE_DT * np.arange(n)[::-1])[:, None] * out
    alpha = np.zeros(n)
    times = SAMPLE_DT * np.arange(n)
    leg = Trajectory(times, hand, alpha, inverse(limb, hand, alpha), 0.0, (0, 0, 0), ATTACK,
                     float(times[-1]), float(times[-1]), np.zeros((1, 3), np.int64),
                     np.zeros(1))
    limits = np.array(LIMITS)
    assert (joint_speeds(leg) <= limits).all()
    free = follow_through(leg, ATTACK, lattice)
    assert (joint_speeds(free) > limits).any()  # the singular arm: what the limits prevent
    kept = follow_through(leg, ATTACK, lattice, limits)
    assert (joint_speeds(kept) <= limits + 1e-9).all(), joint_speeds(kept)
    assert len(kept.times) == len(free.times)  # the same follow-through's duration
    reached = np.linalg.norm(kept.hand, axis=1)
    assert reached[-1] > reach + 1e-4  # it still presses on, and then holds
    assert (np.diff(reached) >= -1e-12).all()
    assert np.allclose(kept.hand[-5:], kept.hand[-1])


@pytest.mark.slow
def test_the_live_riposte_hits_the_true_opponent_where_the_offline_one_missed() -> None:
    """``arc-above`` seed 1156579489, one of the 20 opponents of tests/e2e/test_live_bouts.py,
    at r = K = 32: the prediction's body stops at the parry, the true one (its script, never
    seen) steps back after it. The offline legs' riposte, planned on the prediction, misses
    the true body (replayed on its script, the foil's tip never touches it: the defect); the
    live planner's, which must also hit the body further back (``retreated``), hits it
    (~20 s). (Seed 641660357 showed it until the attack's follow-through kept the joints'
    speed limits: its offline riposte now hits too.)"""
    truth = generate("arc-above", 1156579489, _base()).scenario
    got = detect(truth)
    assert got is not None
    t0 = got[1] + BUDGET_S
    scenario = predicted_scenario(got[0], truth, t0)
    lattice = warm_lattice(truth.limb_model(), 32, 32)
    limb = truth.limb_model()
    hits = {}
    for name, planner in (("offline", AnytimePlanner(lattice, joint_speed_limits=LIMITS)),
                          ("live", live_planner(lattice, LIMITS))):
        _, plan = planner.plan(scenario)
        assert plan.best >= 0 and plan.trajectory is not None, (name, plan.why_none())
        parry, riposte = plan.legs
        tp = parry.contact_time
        assert tp is not None
        on_truth = verify(replace(riposte.trajectory, t0=riposte.trajectory.t0 + t0), truth,
                          limb, parry_time=(tp + t0,), intended=ATTACK)
        assert on_truth.ok, (name, on_truth)
        hits[name] = on_truth.intended_made
        # planned on the prediction, both hit there
        assert verify(riposte.trajectory, scenario, limb, parry_time=(tp,),
                      intended=ATTACK).intended_made
    assert hits == {"offline": False, "live": True}
