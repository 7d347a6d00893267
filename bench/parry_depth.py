"""How deep the live planner's parries meet the blade (issues 14 and 16): a diagnosis, not in
``make bench``.

For ``bench_fence``'s situations (the two shipped attacks and 20 generated opponents), the
bout's prediction at its detection as ``brain fence`` makes it
(:func:`bench.bench_fence.predicted_at_detection`), the live planner's parry
(:func:`brain.planning.anytime.live_planner` at r = K = 32), and that parry leg verified in
continuous time with the contact distance — the sum of the foil's and the blade's radii,
:func:`brain.contact.physical_tolerance` — scaled by f = 1, 0.75, 0.5, 0.25: on the predicted
scene and on the opponent's true script (the leg moved to the deadline on its clock). A parry
made at f = 1 only grazes the blade; deeper ones still touch at smaller f. Prints one line per
situation (x: the intended parry is made at that f) and the counts.
"""

from __future__ import annotations

import os
from dataclasses import replace

from bench.bench_fence import BUDGET_S, LIMITS, _observe, _situations, predicted_at_detection
from brain.contact import physical_tolerance
from brain.lattice import DEFENCE
from brain.planning.anytime import live_planner, warm_lattice
from brain.trajectory import verify

SCALES = (1.0, 0.75, 0.5, 0.25)


def main() -> None:
    print(f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    situations = _situations(int(os.environ.get("BENCH_FENCE_N", "20")))
    limb = situations[0][1].limb_model()
    planner = live_planner(warm_lattice(limb, 32, 32), LIMITS)
    tol = physical_tolerance()
    rows = []
    for name, truth in situations:
        seen = _observe(truth)
        if seen is None:
            print(f"  {name}: no attack seen")
            continue
        _, scenario = predicted_at_detection(seen, truth)
        leg = planner.parry(scenario).leg
        if leg is None:
            print(f"  {name}: no parry")
            continue
        moved = replace(leg.trajectory, t0=leg.trajectory.t0 + seen[-1].t + BUDGET_S)
        made = [[verify(tr, sc, limb, intended=DEFENCE, tol=tol * f).intended_made
                 for f in SCALES] for tr, sc in ((leg.trajectory, scenario), (moved, truth))]
        rows.append(made)
        print(f"  {name:28s} predicted {''.join('x' if m else '.' for m in made[0])}   "
              f"truth {''.join('x' if m else '.' for m in made[1])}", flush=True)
    for j, f in enumerate(SCALES):
        print(f"contact distance x {f:.2f}: the parry is made on the prediction in "
              f"{sum(r[0][j] for r in rows)} of {len(rows)}, on the truth in "
              f"{sum(r[1][j] for r in rows)} of {len(rows)}")


if __name__ == "__main__":
    main()
