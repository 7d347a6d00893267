"""Prediction of an observed opponent (brain/predict.py, issue 16 part 2).

The true motions are the shipped scenarios' scripts and the generator's opponents
(brain/opponents.py), observed through the scenario's sensor model
(``ObservationSpec.perturb``) at the telemetry's 50 Hz. The stated bounds, asserted here:

* without noise, an arc or a thrust is predicted exactly (≤ 1e-6 m) from
  ``MIN_BLADE_FRAMES`` frames on, over the rest of the motion the fit describes;
* with σ = 2 mm per coordinate, after 0.2 s of the attack the blade is predicted within
  :data:`NOISY_BOUND_M` over the next 0.3 s (every seed of :data:`SEEDS`);
* the re-plan trigger stays silent while the opponent keeps to its motion and fires within
  a few frames once it leaves it.
"""

from __future__ import annotations

import numpy as np
import pytest

from brain import opponents as opp
from brain.predict import (
    MIN_BLADE_FRAMES,
    Observation,
    Predictor,
    fit_arc,
    fit_blade,
    fit_thrust,
    predict_all,
    predicted_scenario,
)
from protocol.scenario import ObservationSpec, Scenario, load_scenario, scene_at
from tests.conftest import CONFIG

DT = 0.02  # telemetry at 50 Hz
SEEDS = range(20)
NOISE_M = 0.002
NOISY_BOUND_M = 0.02
"""With σ = 2 mm, after 0.2 s of the attack, the blade over the next 0.3 s, m."""
EXACT_M = 1e-6


def shipped(name: str = "parry-riposte") -> Scenario:
    return load_scenario(CONFIG / "scenarios" / f"{name}.yaml")


def observe(scenario: Scenario, t0: float, t1: float, noise_m: float = 0.0,
            seed: int = 0) -> list[Observation]:
    spec = ObservationSpec(noise_m=noise_m, seed=seed)
    times = np.arange(t0, t1 + DT / 2, DT)
    return [Observation.of_state(spec.perturb(scene_at(scenario, float(t)))) for t in times]


def audit(scenario: Scenario, t0: float, t1: float, noise_m: float, seed: int,
          commit_at: float) -> list[tuple[float, bool, float, float]]:
    """Observe ``scenario`` from t0 to t1, commit to the fit at ``commit_at`` (the brain
    plans), and for each frame give ``(t, trigger fired, true error of the prediction in force
    before the frame (blade and body, m), bound (m))``: the true error is against the noise-free
    script, which the predictor never sees."""
    p = Predictor(noise_m=noise_m)
    out = []
    for o in observe(scenario, t0, t1, noise_m, seed):
        ref = p.in_force()
        # the same measure as the trigger's (blade points and body edges), against the truth
        err = 0.0 if ref is None else ref.deviation(Observation.of_state(scene_at(scenario,
                                                                                   o.t)))
        u = p.add(o)
        out.append((o.t, u.replan, err, u.bound_m))
        if o.t >= commit_at - 1e-9 and p._committed is None and p.prediction is not None \
                and p.prediction.blade is not None:
            p.commit()
            commit_at = np.inf
    return out


def check_trigger(rows: list[tuple[float, bool, float, float]], floor_m: float = 0.01) -> None:
    """No false alarm: whenever the trigger fires, the prediction in force is really off (by
    more than half the floor). No miss: a prediction off by more than twice the bound has
    fired the trigger at that frame or the one before."""
    for i, (t, fired, err, bound) in enumerate(rows):
        if fired:
            assert err > floor_m / 2, f"false alarm at {t:.3f} s: the prediction is off by " \
                                      f"{err * 1e3:.1f} mm only"
        if err > 2 * bound:
            assert fired or (i and rows[i - 1][1]), f"missed at {t:.3f} s: off by {err:.3f} m"


def true_blade(scenario: Scenario, times: np.ndarray) -> np.ndarray:
    out = []
    for t in times:
        b = scene_at(scenario, float(t)).blade
        assert b is not None
        out.append(b)
    return np.stack(out)


# ------------------------------------------------------------------------- the fits themselves


def test_the_arc_fit_recovers_the_pivot_and_angular_velocity_of_the_shipped_attack() -> None:
    s = shipped()
    obs = observe(s, 0.62, 0.62 + DT * (MIN_BLADE_FRAMES - 1))
    times = np.array([o.t for o in obs])
    pts = np.stack([o.blade for o in obs if o.blade is not None])
    fit, _ = fit_arc(times, pts)
    assert fit.omega == pytest.approx(0.6, abs=1e-9)
    assert fit.pivot == pytest.approx([0.62, 0.15], abs=1e-7)
    assert fit_blade(times, pts).kind == "arc"


def test_the_thrust_fit_recovers_a_velocity_and_is_chosen_for_a_straight_motion() -> None:
    rng = np.random.default_rng(1)
    rest = rng.uniform(-0.5, 0.5, (2, 2))
    v = np.array([-0.4, 0.15])
    times = np.arange(6) * DT
    pts = rest[None] + (times - times[-1])[:, None, None] * v
    fit = fit_thrust(times, pts)
    assert fit.velocity == pytest.approx(v, abs=1e-12)
    assert fit.rest == pytest.approx(rest, abs=1e-12)
    assert fit_blade(times, pts).kind == "thrust"


def test_a_blade_standing_still_is_a_thrust_of_zero_velocity() -> None:
    pts = np.repeat(np.array([[[0.5, 0.1], [0.1, 0.3]]]), 5, axis=0)
    fit = fit_blade(np.arange(5) * DT, pts)
    assert fit.kind == "thrust" and np.abs(fit.velocity).max() < 1e-12
    assert fit.at(10.0) == pytest.approx(pts[0], abs=1e-12)


def test_an_arc_fit_is_exact_both_ways_against_the_protocols_own_arc() -> None:
    """fit → scenario → protocol playback, against the truth, at instants the fit never saw."""
    s = shipped()
    obs = observe(s, 0.6, 0.68)
    pred = Predictor()
    for o in obs:
        pred.add(o)
    assert pred.prediction is not None and pred.prediction.blade is not None
    t0 = obs[-1].t
    scen = predicted_scenario(pred.prediction, s, t0)
    Scenario.model_validate(scen.model_dump())  # a valid scenario for the maps
    taus = np.linspace(0.0, 2.6 - t0 - 1e-3, 97)
    predicted = np.stack([scene_at(scen, float(tau)).blade for tau in taus])
    truth = true_blade(s, t0 + taus)
    assert np.abs(predicted - truth).max() < EXACT_M
    # and the fit's own evaluation agrees with the protocol's playback of it
    assert np.abs(pred.prediction.blade.at(t0 + taus) - predicted).max() < EXACT_M


def test_the_predicted_scenario_starts_at_the_present_and_keeps_the_brains_own_side() -> None:
    s = shipped()
    pred = Predictor()
    for o in observe(s, 0.6, 0.7):
        pred.add(o)
    assert pred.prediction is not None
    scen = predicted_scenario(pred.prediction, s, 0.7, start_joints=(-0.8, 1.9, 1.0))
    assert scen.horizon_s == pytest.approx(s.horizon_s - 0.7)
    assert scen.objects.blade is not None and scen.objects.blade.window_s[0] == 0.0
    assert scen.start.joints_rad == (-0.8, 1.9, 1.0)
    assert (scen.limb, scen.speeds, scen.lattice) == (s.limb, s.speeds, s.lattice)
    # the opponent's reaction is the prior, not the script's (3 cm step back): not observed
    assert scen.after_parry.body_motion is None
    # the body stepping forward 6 cm/s: predicted at 0.7 + 0.2 s exactly (still in the step)
    body = scene_at(scen, 0.2).body
    assert body is not None and body[0] == pytest.approx(scene_at(s, 0.9).body[0], abs=1e-9)


# ------------------------------------------------------------------------- against true motions


def test_the_shipped_attack_is_predicted_exactly_without_noise_from_the_third_frame() -> None:
    for name in ("parry-riposte", "renewed-attack"):
        s = shipped(name)
        ups = predict_all(observe(s, 0.0, 1.2))
        first = next(u for u in ups if u.prediction is not None and u.prediction.blade)
        assert first.t == pytest.approx(0.6 + DT * (MIN_BLADE_FRAMES - 1))
        for u in ups:
            if u.prediction is None or u.prediction.blade is None:
                continue
            ahead = np.linspace(u.t, 2.6 - 1e-6, 50)
            err = np.abs(u.prediction.blade.at(ahead) - true_blade(s, ahead)).max()
            assert err < EXACT_M, (name, u.t, err)
            assert not u.replan


@pytest.mark.parametrize("family", ["arc-above", "arc-below", "thrust"])
def test_unseen_opponents_are_predicted_exactly_without_noise(family: opp.Family) -> None:
    base = shipped()
    for seed in range(10):
        o = opp.generate(family, seed, base)
        s = o.scenario
        blade = s.objects.blade
        assert blade is not None
        lo, hi = blade.window_s
        ups = predict_all(observe(s, lo, lo + 0.3), commit_at=lo + 0.1)
        u = ups[-1]
        assert u.prediction is not None and u.prediction.blade is not None
        assert u.prediction.blade.kind == ("thrust" if family == "thrust" else "arc")
        ahead = np.linspace(u.t, min(u.t + 0.5, hi - 1e-6), 40)
        err = np.abs(u.prediction.blade.at(ahead) - true_blade(s, ahead)).max()
        assert err < EXACT_M, (family, seed, err)
        check_trigger(audit(s, lo, lo + 0.5, 0.0, seed, lo + 0.1))


@pytest.mark.parametrize("family", ["shipped", "arc-above", "arc-below", "thrust"])
def test_with_noise_the_blade_is_predicted_within_the_stated_bound(family: str) -> None:
    base = shipped()
    worst = 0.0
    for seed in SEEDS:
        s = base if family == "shipped" else opp.generate(family, seed, base).scenario  # type: ignore[arg-type]
        blade = s.objects.blade
        assert blade is not None
        lo = blade.window_s[0]
        ups = predict_all(observe(s, lo, lo + 0.2, NOISE_M, seed), noise_m=NOISE_M)
        u = ups[-1]
        # the brain plans 0.1 s into the attack: over the next 0.4 s the trigger neither
        # fires for nothing nor misses a prediction gone wrong
        check_trigger(audit(s, lo, lo + 0.5, NOISE_M, seed, lo + 0.1))
        assert u.prediction is not None and u.prediction.blade is not None
        ahead = np.linspace(u.t, u.t + 0.3, 16)
        err = float(np.linalg.norm(u.prediction.blade.at(ahead) - true_blade(s, ahead),
                                   axis=-1).max())
        worst = max(worst, err)

    print(f"{family}: worst blade error over 0.3 s ahead with σ = 2 mm: {worst * 1e3:.1f} mm")
    assert worst < NOISY_BOUND_M


def test_the_error_shrinks_with_the_noise() -> None:
    """The noisy bound is not slack: with a tenth of the noise the error is a tenth."""
    s = shipped()

    def worst(noise: float) -> float:
        out = 0.0
        for seed in SEEDS:
            u = predict_all(observe(s, 0.6, 0.8, noise, seed), noise_m=noise)[-1]
            assert u.prediction is not None and u.prediction.blade is not None
            ahead = np.linspace(u.t, u.t + 0.3, 16)
            out = max(out, float(np.abs(u.prediction.blade.at(ahead)
                                        - true_blade(s, ahead)).max()))
        return out

    big, small = worst(NOISE_M), worst(NOISE_M / 10)
    assert small < big / 5
    assert small < NOISY_BOUND_M / 10


# ------------------------------------------------------------------------- the re-plan trigger


def test_the_trigger_fires_when_the_arc_ends_and_the_fit_follows_the_new_motion() -> None:
    s = shipped()
    s = s.model_copy(update={"objects": s.objects.model_copy(update={
        "blade": s.objects.blade.model_copy(update={  # type: ignore[union-attr]
            "motion": s.objects.blade.motion.model_copy(update={"end_s": 1.0}),  # type: ignore[union-attr]
        })})})
    for noise in (0.0, NOISE_M):
        # the brain planned at 0.8 s on the arc; the arc ends at 1.0 s
        ups = predict_all(observe(s, 0.6, 1.6, noise, 3), commit_at=0.8, noise_m=noise)
        fired = [u.t for u in ups if u.replan]
        assert fired, noise
        # not before the arc ends, and soon after: the tip (0.5 m from the pivot) at
        # 0.6 rad/s leaves the prediction by 0.3 m/s × the time since the end, past 1 cm
        # (no noise) after 34 ms, past 1 cm + 4 × 2 mm and the spread after < 0.1 s
        assert 1.0 < fired[0] <= (1.04 if noise == 0 else 1.1) + 1e-9, (noise, fired)
        # then the fit follows the frozen blade: the last prediction is right
        last = ups[-1].prediction
        assert last is not None and last.blade is not None
        err = np.abs(last.blade.at(1.8) - scene_at(s, 1.8).blade).max()
        assert err < (EXACT_M if noise == 0 else 0.01), (noise, err)


def test_the_bound_is_the_floor_plus_k_sigma() -> None:
    p = Predictor(noise_m=0.003, floor_m=0.01, k=4.0)
    assert p.bound_m() == pytest.approx(0.022)
    assert Predictor().bound_m() == pytest.approx(0.01)


def test_a_renewed_attack_is_a_new_pass_with_its_own_detection_time() -> None:
    s = shipped()
    frames = observe(s, 0.6, 0.8)
    gone = [Observation(0.82 + i * DT, o.body, None) for i, o in enumerate(frames[:3])]
    again = [Observation(o.t + 1.0, o.body, o.blade) for o in frames]
    p = Predictor()
    for o in frames:
        p.add(o)
    assert p.attack_t == pytest.approx(0.6)
    for o in gone:
        p.add(o)
    assert p.attack_t is None and p.blade_frames() == 0
    assert p.prediction is not None and p.prediction.blade is None
    for o in again:
        u = p.add(o)
        assert not u.replan  # the start of a new pass is not a deviation of the fit
    assert p.attack_t == pytest.approx(1.6)


def test_a_point_blade_is_predicted_by_its_velocity() -> None:
    times = np.arange(5) * DT
    pts = np.array([[0.5, 0.2]])[None] + times[:, None, None] * np.array([-0.3, -0.1])
    fit = fit_blade(times, pts)
    assert fit.kind == "thrust"
    assert fit.at(1.0)[0] == pytest.approx([0.5 - 0.3, 0.2 - 0.1], abs=1e-12)
