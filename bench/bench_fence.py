"""Benchmark of the live bout's decision (issue 16 part 3, `make bench`).

For each situation — the shipped scenarios whose opponent attacks (parry-riposte,
renewed-attack) and ``BENCH_FENCE_N`` (default 20) seeded generated opponents
(:func:`brain.opponents.opponents`) — the Predictor is fed the true observations up to the
detection, at the telemetry's 50 Hz (until the predictor has its first fit of the blade, from
its third frame: :data:`brain.predict.MIN_BLADE_FRAMES`, as ``brain fence`` sees them).
Then, timed, as ``brain fence`` does it at detection:
the detection frame's fit, the predicted scenario (t = 0 at detection + 0.25 s), the anytime
planner's parry stage (context, first map, screen, verified parry leg) and the lead-in from
the arm's configuration: **detection → first point ready**, the planner's part of
``decision_latency_s`` (the stream's opening and the socket add a few ms in a bout). Each
situation is decided ``BENCH_FENCE_REPEATS`` times (default 3) on one warm lattice: p50 / p99
/ max over all of them at r = K = 32, against the 250 ms target.

Then the riposte stage (the second-order map from the chosen parry and its attack legs):
its time, and whether it is ready before the parry's points run out on the stream.

Baseline, in the same run: the exhaustive planner (:func:`brain.planning.plan_two_step`, every
cell of D1) on the same predicted scenario, for the shipped situations and the first
``BENCH_FENCE_EXHAUSTIVE`` (default 2) generated ones with an anytime chain and as many with a
parry but no riposte (each takes seconds), with the fitness (eq 25, "opening") the anytime choice
loses against it, both read from the exhaustive evaluation of D1 (on the live planner's maps,
:data:`brain.planning.anytime.LIVE_MAPS`, not the offline default: the same first map and D1).
``BENCH_FENCE_PARRY_HORIZON`` sets the anytime first map's horizon (s, or "none"; default
:data:`brain.planning.anytime.PARRY_HORIZON_S`). ``BENCH_FENCE_LUNGE=M,S,D`` plans every
situation with the base's lunge of ``brain fence --lunge M,S,D`` (the moving shoulder's scene).
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict

import numpy as np

from brain.fitness import PRESETS
from brain.footwork import lunge
from brain.opponents import opponents
from brain.planning import plan_two_step
from brain.planning.anytime import LIVE_MAPS, lead_in, live_planner, warm_lattice
from brain.predict import Observation, Predictor, predicted_scenario
from protocol.scenario import Scenario, load_scenario, scene_at

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml
BUDGET_S = 0.25
TARGET_S = 0.25
FRAME_S = 0.02  # the telemetry's 50 Hz
STREAM_LEAD_S = 0.2  # brain.client.TrajectoryStream's default: points go this far ahead
SHIPPED = ("parry-riposte", "renewed-attack")


_LUNGE_ENV = os.environ.get("BENCH_FENCE_LUNGE")  # M,S,D: as brain fence --lunge M,S,D
LUNGE = None if not _LUNGE_ENV else tuple(float(v) for v in _LUNGE_ENV.split(","))
assert LUNGE is None or len(LUNGE) == 3, "BENCH_FENCE_LUNGE=M,S,D"

def _situations(n: int) -> list[tuple[str, Scenario]]:
    base = load_scenario("config/scenarios/parry-riposte.yaml")
    out = [(name, load_scenario(f"config/scenarios/{name}.yaml")) for name in SHIPPED]
    out += [(f"{o.family}-{o.seed}", o.scenario) for o in opponents(n, seed=16, base=base)]
    return out


def _observe(truth: Scenario) -> list[Observation] | None:
    """The observations of ``truth`` every frame up to the detection frame (the last), or
    None when no attack is detected within the horizon."""
    p = Predictor()
    out = []
    for i in range(int(truth.horizon_s / FRAME_S) + 1):
        obs = Observation.of_state(scene_at(truth, round(i * FRAME_S, 9)))
        out.append(obs)
        pred = p.add(obs).prediction
        if pred is not None and pred.blade is not None:
            return out
    return None


def predicted_at_detection(seen: list[Observation], truth: Scenario
                           ) -> tuple[float, Scenario]:
    """The bout's view at the detection frame: a predictor fed every frame of ``seen`` but
    the last, then (timed from here: the detection frame has arrived) the last frame's fit
    and the predicted scenario whose t = 0 is the deadline (detection + ``BUDGET_S``).
    Returns the ``time.perf_counter()`` at the arrival and that scenario."""
    predictor = Predictor()
    for o in seen[:-1]:
        predictor.add(o)
    obs = seen[-1]
    start = time.perf_counter()
    pred = predictor.add(obs).prediction
    assert pred is not None and pred.blade is not None
    scenario = predicted_scenario(pred, truth, obs.t + BUDGET_S)
    if LUNGE is not None:  # brain fence --lunge M,S,D: planned from the moving shoulder
        scenario = scenario.model_copy(update={"footwork": lunge(LUNGE[0], LUNGE[1],
                                                                 start_s=LUNGE[2])})
    return start, scenario


def main() -> None:
    n = int(os.environ.get("BENCH_FENCE_N", "20"))
    repeats = int(os.environ.get("BENCH_FENCE_REPEATS", "3"))
    n_exhaustive = int(os.environ.get("BENCH_FENCE_EXHAUSTIVE", "2"))
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    situations = _situations(n)
    limb = situations[0][1].limb_model()
    t = time.perf_counter()
    lattice = warm_lattice(limb, 32, 32)
    horizon_env = os.environ.get("BENCH_FENCE_PARRY_HORIZON")
    planner = live_planner(lattice, LIMITS)  # as brain fence builds it
    if horizon_env:  # "none": the bout's whole horizon, as the offline first map
        planner.parry_horizon_s = None if horizon_env == "none" else float(horizon_env)
    print(f"first map's horizon: {planner.parry_horizon_s or 'the bout'}; lunge: "
          f"{LUNGE or 'none'}")
    warm_geometry = time.perf_counter() - t
    t = time.perf_counter()
    planner.plan(situations[0][1])  # the kernels, compiled or loaded from the cache
    print(f"warm before the bout: lattice and cell geometry {warm_geometry:.2f} s, kernels and "
          f"a first plan {time.perf_counter() - t:.2f} s (brain fence does this at its start)")

    latencies: list[float] = []
    stages: dict[str, list[float]] = {}
    rows = []
    per: dict[str, list[float]] = {}
    for name, truth in situations:
        seen = _observe(truth)
        if seen is None:
            print(f"  {name}: no attack seen")
            continue
        obs = seen[-1]
        for rep in range(repeats):
            start, scenario = predicted_at_detection(seen, truth)
            choice = planner.parry(scenario)
            first = choice.trajectory()
            if first is not None:
                lead_in(first, limb, scenario.start.joints_rad, -0.5 * BUDGET_S, LIMITS)
            ready = time.perf_counter() - start
            latencies.append(ready)
            for k, v in choice.timings.items():
                stages.setdefault(k, []).append(v)
            per.setdefault(name, []).append(ready)
            if rep:
                continue
            t = time.perf_counter()
            plan = planner.riposte(choice)
            riposte_s = time.perf_counter() - t
            # the parry's points run out on the stream at the leg's end; the riposte must be
            # queued before the stream reaches its first point less the stream's lead
            slack = None
            if choice.leg is not None:
                run_out = BUDGET_S + choice.leg.end_time - STREAM_LEAD_S  # after detection
                slack = run_out - (ready + riposte_s)
            rows.append((name, obs.t, scenario, choice, plan, ready, riposte_s, slack))

    lat = np.array(latencies)
    p50, p99, mx = (float(np.percentile(lat, 50)), float(np.percentile(lat, 99)),
                    float(lat.max()))
    print(f"detection → first point ready, r = K = 32, {len(rows)} situations × {repeats}: "
          f"p50 {p50 * 1e3:.0f} ms, p99 {p99 * 1e3:.0f} ms, max {mx * 1e3:.0f} ms; target "
          f"{TARGET_S * 1e3:.0f} ms p99: {'met' if p99 <= TARGET_S else 'NOT met'}")
    print("  stages (median ms): " + ", ".join(
        f"{k.removesuffix('_s')} {np.median(v) * 1e3:.0f}" for k, v in stages.items()
        if k != "total_s"))
    for name, _, _, choice, plan, _, riposte_s, slack in rows:
        stage = ", ".join(f"{k.removesuffix('_s')} {v * 1e3:.0f}"
                          for k, v in choice.timings.items() if k != "total_s")
        print(f"  {name}: first point {', '.join(f'{v * 1e3:.0f}' for v in per[name])} ms "
              f"({stage} ms; {choice.tried} parr{'y' if choice.tried == 1 else 'ies'} "
              f"verified); riposte stage {riposte_s * 1e3:.0f} ms, "
              + ("no parry" if choice.leg is None else "no riposte" if plan.best < 0 else
                 f"ready {slack * 1e3:.0f} ms before the parry's points run out"))
    no_parry = [r[0] for r in rows if r[3].leg is None]
    no_riposte = [r[0] for r in rows if r[3].leg is not None and r[4].best < 0]
    late = [r[0] for r in rows if r[7] is not None and r[4].best >= 0 and r[7] < 0]
    rip = np.array([r[6] for r in rows if r[3].leg is not None])
    print(f"  parry found in {len(rows) - len(no_parry)} of {len(rows)} "
          f"(none: {', '.join(no_parry) or '-'}); riposte stage median "
          f"{np.median(rip) * 1e3:.0f} ms, max {rip.max() * 1e3:.0f} ms; no riposte after the "
          f"parry: {', '.join(no_riposte) or '-'}; riposte ready after the parry's points ran "
          f"out: {', '.join(late) or 'none'}")
    tried = [r[3].tried for r in rows if r[3].leg is not None]
    print(f"  parries verified before one passed: median {np.median(tried):.0f}, "
          f"max {max(tried)}")

    # the baseline on the shipped situations, and on the first generated ones where the anytime
    # planner found a chain, and where it found a parry but no riposte (does the exhaustive?)
    chosen = [r for r in rows if r[0] in SHIPPED]
    chosen += [r for r in rows if r[0] not in SHIPPED and r[4].best >= 0][:n_exhaustive]
    chosen += [r for r in rows if r[0] not in SHIPPED and r[3].leg is not None
               and r[4].best < 0][:n_exhaustive]
    print(f"baseline: the exhaustive plan (every cell of D1) on the same predicted scenario, "
          f"{len(chosen)} situations")
    losses = []
    for name, _, scenario, choice, plan, ready, _, _ in chosen:
        t = time.perf_counter()
        # on the live maps (LIVE_MAPS), so that both read the same first map and D1
        ex = plan_two_step(scenario, lattice=lattice, joint_speed_limits=LIMITS,
                           **asdict(LIVE_MAPS))
        ex_s = time.perf_counter() - t
        ev = ex.evaluation
        assert ev is not None
        if ex.best < 0 or choice.cell is None or plan.best < 0:
            print(f"  {name}: exhaustive {ex_s:.1f} s ({'no chain' if ex.best < 0 else 'chain'}"
                  f"), anytime {ready * 1e3:.0f} ms ({'no chain' if plan.best < 0 else 'chain'})")
            continue
        f = ev.compound(PRESETS["opening"])
        cells = [ev.cell(i) for i in range(len(ev.d1))]
        f_any, f_ex = float(f[cells.index(choice.cell)]), float(f[ex.best])
        loss = (f_ex - f_any) / f_ex if f_ex > 0 else 0.0
        losses.append(loss)
        print(f"  {name}: exhaustive {ex_s:.1f} s, F = {f_ex:.3f}; anytime first point "
              f"{ready * 1e3:.0f} ms, F = {f_any:.3f} ({loss * 100:.1f} % lost); |D1| "
              f"{len(ev.d1)}, speed-up ×{ex_s / ready:.0f}")
    if losses:
        print(f"  F lost: mean {np.mean(losses) * 100:.1f} %, worst {max(losses) * 100:.1f} %")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
