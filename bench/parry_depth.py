"""How deep the live planner's parries meet the blade (issues 14 and 16): a diagnosis, not in
``make bench``.

For ``bench_fence``'s situations (the two shipped attacks and 20 generated opponents), the
bout's prediction at its detection as ``brain fence`` makes it
(:func:`bench.bench_fence.predicted_at_detection`), the live planner's parry
(:func:`brain.planning.anytime.live_planner` at r = K = 32, which asks for a parry made at
:data:`brain.planning.anytime.LIVE_PARRY_DEPTH` of the contact distance, and beside it the
same planner asking for no depth, the baseline), and that parry leg verified in continuous
time with the contact distance — the sum of the foil's and the blade's radii,
:func:`brain.contact.physical_tolerance` — scaled by f = 1, 0.75, 0.5, 0.25: on the predicted
scene and on the opponent's true script (the leg moved to the deadline on its clock). A parry
made at f = 1 only grazes the blade; deeper ones still touch at smaller f. Prints one line per
situation and planner (x: the intended parry is made at that f; the parries tried; the parry
stage's time) and the counts.
"""

from __future__ import annotations

import os
from dataclasses import replace

from bench.bench_fence import BUDGET_S, LIMITS, _observe, _situations, predicted_at_detection
from brain.contact import physical_tolerance
from brain.lattice import DEFENCE
from brain.planning.anytime import LIVE_PARRY_DEPTH, live_planner, warm_lattice
from brain.trajectory import verify

SCALES = (1.0, 0.75, 0.5, 0.25)


def main() -> None:
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    situations = _situations(int(os.environ.get("BENCH_FENCE_N", "20")))
    limb = situations[0][1].limb_model()
    live = live_planner(warm_lattice(limb, 32, 32), LIMITS)
    planners = {f"depth {LIVE_PARRY_DEPTH:.2f} (live)": live,
                "depth 1.00 (baseline)": replace(live, parry_depth=1.0)}
    tol = physical_tolerance()
    rows: dict[str, list[list[list[bool]]]] = {k: [] for k in planners}
    for name, truth in situations:
        seen = _observe(truth)
        if seen is None:
            print(f"  {name}: no attack seen")
            continue
        _, scenario = predicted_at_detection(seen, truth)
        for label, planner in planners.items():
            choice = planner.parry(scenario)
            leg = choice.leg
            if leg is None:
                print(f"  {name:28s} {label}: no parry ({choice.tried} tried)")
                continue
            moved = replace(leg.trajectory, t0=leg.trajectory.t0 + seen[-1].t + BUDGET_S)
            made = [[verify(tr, sc, limb, intended=DEFENCE, tol=tol * f).intended_made
                     for f in SCALES] for tr, sc in ((leg.trajectory, scenario), (moved, truth))]
            rows[label].append(made)
            print(f"  {name:28s} {label}: predicted "
                  f"{''.join('x' if m else '.' for m in made[0])}   truth "
                  f"{''.join('x' if m else '.' for m in made[1])}   {choice.tried} tried, "
                  f"parry stage {choice.timings['parry_s'] * 1e3:.0f} ms", flush=True)
    for label, got in rows.items():
        print(f"{label}: {len(got)} parries")
        for j, f in enumerate(SCALES):
            print(f"  contact distance x {f:.2f}: the parry is made on the prediction in "
                  f"{sum(r[0][j] for r in got)} of {len(got)}, on the truth in "
                  f"{sum(r[1][j] for r in got)} of {len(got)}")

if __name__ == "__main__":
    main()
