"""Benchmark of the memory as a reflex for the live bout (issue 20, `make bench`).

The memory: ``BENCH_REFLEX_DB`` (a live memory already learned, ``brain memory learn-family
FAMILY --live``), or one learned here: situations 0 … ``BENCH_REFLEX_LEARN`` − 1 (default 24)
of the shipped family ``config/families/arcs-and-thrusts.yaml`` as the live bout sees them
(:func:`brain.reflex.live_situation`, budget 0.25 s), at r = K = ``BENCH_REFLEX_R`` (default
16), on every core, into a temporary file (its time is printed).

The bouts: :mod:`bench.bench_fence`'s situations — the shipped attacks and ``BENCH_FENCE_N``
(default 20) generated opponents of another seed than the family's, so never learned — each
observed at 50 Hz up to its detection as ``brain fence`` sees it. For each, timed from the
detection frame's arrival, in the same run and on the same predicted scenario:

* **the reflex** (:class:`brain.reflex.Reflex`, what ``brain fence --memory`` does first):
  the fit, the predicted scenario, the recall (nearest live situations' chains checked in
  continuous time, within its 0.05 s), the lead-in: **detection → first point ready** when it
  passes; when it does not, its time is what the planner starts late by;
* **the baseline, the anytime planner alone** (:func:`brain.planning.anytime.live_planner`
  at r = K = 32, as ``brain fence`` without ``--memory``): detection → its parry ready, then
  its riposte stage (with no deadline: the whole search).

Each chain is then checked on the *true* scene (the opponent's script, which neither saw):
does it parry, then hit (:func:`brain.families.check_chain`, the chain held until the
deadline)? Printed: latencies p50 / p99 / max, how often each has a whole chain ready and how
often that chain executes on the truth. Nothing is asserted.
"""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np

from bench.bench_fence import BUDGET_S, LIMITS, _observe, _situations, predicted_at_detection
from brain.families import check_chain, learn_family, load_family
from brain.planning.anytime import lead_in, live_planner, warm_lattice
from brain.reflex import Reflex
from protocol.scenario import Scenario

FAMILY = Path("config/families/arcs-and-thrusts.yaml")


def _family_at(r: int, directory: Path) -> Path:
    """The shipped family's file at lattice r = K = ``r`` (its base made absolute)."""
    text = FAMILY.read_text()
    base = (FAMILY.parent / "../scenarios/parry-riposte.yaml").resolve()
    text = text.replace("base: ../scenarios/parry-riposte.yaml",
                        f"base: {base}\nlattice: {{r: {r}, k: {r}}}")
    out = directory / f"family-{r}.yaml"
    out.write_text(text)
    return out


def _stats(values: list[float]) -> str:
    if not values:
        return "none"
    v = np.array(values) * 1e3
    return (f"p50 {np.percentile(v, 50):.0f} ms, p99 {np.percentile(v, 99):.0f} ms, "
            f"max {v.max():.0f} ms")


def _on_truth(msg: object, truth: Scenario, delay_s: float) -> bool:
    return bool(check_chain(msg, truth, delay_s).ok)  # type: ignore[arg-type]


def main() -> None:
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    n_learn = int(os.environ.get("BENCH_REFLEX_LEARN", "24"))
    r_learn = int(os.environ.get("BENCH_REFLEX_R", "16"))
    n = int(os.environ.get("BENCH_FENCE_N", "20"))
    with tempfile.TemporaryDirectory() as tmp:
        db = os.environ.get("BENCH_REFLEX_DB")
        if db is None:
            db = str(Path(tmp) / "live.db")
            t = time.perf_counter()
            summary = learn_family(load_family(_family_at(r_learn, Path(tmp))), n_learn, db,
                                   joint_speed_limits=LIMITS, live_budget_s=BUDGET_S)
            print(f"memory: {n_learn} live situations of {FAMILY.name} at r = K = {r_learn} "
                  f"learned in {time.perf_counter() - t:.0f} s on {summary.workers} "
                  f"processes, {summary.with_chains} with a chain")
        else:
            print(f"memory: {db}")
        situations = _situations(n)
        limb = situations[0][1].limb_model()
        planner = live_planner(warm_lattice(limb, 32, 32), LIMITS)  # as brain fence's
        planner.plan(situations[0][1])  # warm, as brain fence is before its first bout
        rows = []
        t = time.perf_counter()
        try:
            reflex = Reflex(db, "I", BUDGET_S)
        except ValueError as err:  # e.g. a small memory with no chain for I
            print(f"reflex: {err}: nothing to measure")
            return
        with reflex:
            print(f"reflex: {len(reflex.names)} live situations, their chains read in "
                  f"{time.perf_counter() - t:.2f} s (before the bouts)")
            for name, truth in situations:
                seen = _observe(truth)
                if seen is None:
                    continue
                deadline = seen[-1].t + BUDGET_S
                start, scenario = predicted_at_detection(seen, truth)
                got = reflex.recall(scenario)
                reflex_s = time.perf_counter() - start
                # the planner alone, from the same detection frame's fit
                start, scenario2 = predicted_at_detection(seen, truth)
                choice = planner.parry(scenario2)
                first = choice.trajectory()
                if first is not None:
                    lead_in(first, limb, scenario2.start.joints_rad, -0.5 * BUDGET_S, LIMITS)
                plan_s = time.perf_counter() - start
                plan = planner.riposte(choice)
                chain = plan.trajectory
                reflex_true = (got.ok and got.trajectory is not None and got.check is not None
                               and _on_truth(got.trajectory, truth,
                                             deadline + got.check.delay_s))
                plan_true = chain is not None and _on_truth(chain.to_message(), truth,
                                                            deadline)
                rows.append((name, got, reflex_s, first is not None, chain is not None,
                             plan_s, plan.timings.get("riposte_s", 0.0), reflex_true,
                             plan_true))
                print(f"  {name}: reflex {reflex_s * 1e3:.0f} ms "
                      + (f"recalled {got.situation} (distance {got.distance:.2f}, delay "
                         f"{got.check.delay_s * 1e3:.0f} ms), on the truth "
                         f"{'executes' if reflex_true else 'FAILS'}"
                         if got.ok and got.check is not None and got.distance is not None
                         else "nothing passes (" + ", ".join(
                             f"{e['distance']:.2f}: {e.get('result', '?')}"
                             for e in got.tried) + ")")
                      + f"; planner parry {plan_s * 1e3:.0f} ms, "
                      + ("no parry" if first is None else "no riposte" if chain is None else
                         f"chain, on the truth {'executes' if plan_true else 'FAILS'}"),
                      flush=True)
    bouts = len(rows)
    passed = [r for r in rows if r[1].ok]
    print(f"reflex: a whole chain recalled in {len(passed)} of {bouts} bouts, detection → "
          f"first point ready {_stats([r[2] for r in passed])}; it executes on the true "
          f"scene in {sum(r[7] for r in rows)}; when nothing passes the planner starts "
          f"{_stats([r[2] for r in rows if not r[1].ok])} late")
    print(f"baseline, the anytime planner alone: parry ready {_stats([r[5] for r in rows])} "
          f"(in {sum(r[3] for r in rows)} of {bouts}), a whole chain in "
          f"{sum(r[4] for r in rows)} (riposte stage {_stats([r[6] for r in rows if r[3]])}"
          f"), executing on the true scene in {sum(r[8] for r in rows)}")
    both = sum(r[7] or r[8] for r in rows)
    print(f"reflex, then the planner where it fails: a chain executing on the truth in "
          f"{both} of {bouts}")
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
