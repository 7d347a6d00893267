"""What becomes of the parryable bouts of ``tests/e2e/test_live_bouts.py``, in-process
(issue 16 part 5; docs/anytime.md's table): no servers, no clocks.

For each of the 20 seeded opponents (``brain.opponents.opponents(20, 16, parry-riposte)``)
that can be parried in time: detected as ``brain fence`` detects it (the true scene observed
at 50 Hz, :func:`brain.predict.detect`), planned by the live planner
(:func:`brain.planning.anytime.live_planner`; ``FENCE_OUTCOMES_OFFLINE=1``: the planner with
the offline pipeline's defaults, as before the live riposte's options) on the prediction,
with the deadline at detection + 0.25 s, and each leg replayed on the opponent's true script
(which the brain never saw), in continuous time: does the parry meet the true blade, does
the riposte hit the true body? Also the body's front at the detection (the foil's tip reaches
0.741 m from the shoulder on the r = K = 32 lattice) and the attack cells of the first map.
The arm's lag and the latency are the e2e test's business (this runs no Avatar).

``FENCE_OUTCOMES_LUNGE=L,T,S`` (m, s, s): the subject advances on its base by L over T s
from rest to rest (:func:`brain.footwork.lunge`), starting S s after the deadline, in the
scene the planner plans on and in the true one alike (a footwork: the maps see the objects
from the moving shoulder): what ``brain fence --lunge L,T,S`` plans.
"""

from __future__ import annotations

import collections
import os
from dataclasses import replace

from brain.contact import physical_tolerance
from brain.footwork import lunge
from brain.lattice import ATTACK, DEFENCE
from brain.opponents import opponents
from brain.planning.anytime import AnytimePlanner, live_planner, warm_lattice
from brain.predict import detect, predicted_scenario
from brain.trajectory import verify
from protocol.scenario import Scenario, load_scenario, scene_at

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml
BUDGET_S = 0.25


def lunged(scenario: Scenario, spec: tuple[float, float, float] | None, t0: float
           ) -> Scenario:
    """``scenario`` with the subject's advance ``spec`` = (L m, T s, S s) from ``t0 + S`` of
    its clock (:func:`brain.footwork.lunge`; None: unchanged)."""
    if spec is None:
        return scenario
    length, over, start = spec
    return scenario.model_copy(update={"footwork": lunge(length, over, t0 + start)})


def main() -> None:
    base = load_scenario("config/scenarios/parry-riposte.yaml")
    lattice = warm_lattice(base.limb_model(), 32, 32)
    offline = os.environ.get("FENCE_OUTCOMES_OFFLINE") == "1"
    planner = (AnytimePlanner(lattice, joint_speed_limits=LIMITS) if offline
               else live_planner(lattice, LIMITS))
    spec = os.environ.get("FENCE_OUTCOMES_LUNGE")
    advance: tuple[float, float, float] | None = None
    if spec:
        values = [float(v) for v in spec.split(",")]
        assert len(values) == 3, "FENCE_OUTCOMES_LUNGE=L,T,S"
        advance = (values[0], values[1], values[2])
    print(f"load average at start {os.getloadavg()[0]:.2f}; planner: "
          f"{'offline defaults' if offline else 'live'}; lunge: {advance or 'none'}")
    limb = base.limb_model()
    tol = physical_tolerance()
    outcomes: collections.Counter[str] = collections.Counter()
    for op in opponents(20, 16, base):
        if not op.parryable:
            continue
        got = detect(op.scenario)
        assert got is not None
        pred, t_detect = got
        t0 = t_detect + BUDGET_S
        truth = lunged(op.scenario, advance, t0)
        scenario = lunged(predicted_scenario(pred, op.scenario, t0), advance, 0.0)
        choice, plan = planner.plan(scenario)
        body = scene_at(truth, t_detect).body
        front = float("nan") if body is None else body[0]
        refused = collections.Counter(r.check for r in plan.rejected
                                      if r.stage.startswith("riposte"))
        head = (f"{op.family:9s} {op.seed:>10d} front {front:.3f} m, |A1| "
                f"{int(choice.m1.attack.sum()):4d}: ")
        if choice.leg is None:
            outcome = "no parry found"
            print(head + outcome)
            outcomes[outcome] += 1
            continue
        leg = choice.leg
        tp = leg.contact_time
        assert tp is not None
        parry = verify(replace(leg.trajectory, t0=leg.trajectory.t0 + t0), truth, limb,
                       intended=DEFENCE, tol=tol)
        if not (parry.ok and parry.intended_made):
            outcome = "parry misses the true blade"
        elif plan.best < 0:
            outcome = ("no riposte: no attack cell after the parry" if not refused
                       else "no riposte: all refused")
        else:
            riposte = plan.legs[1]
            hit = verify(replace(riposte.trajectory, t0=riposte.trajectory.t0 + t0), truth,
                         limb, parry_time=(tp + t0,), intended=ATTACK)
            outcome = ("parry then hit" if hit.ok and hit.intended_made
                       else "riposte misses the true body")
        outcomes[outcome] += 1
        print(head + f"{outcome}; ripostes refused: {dict(refused) or '-'}")
    print("; ".join(f"{k}: {v}" for k, v in sorted(outcomes.items())))
    print(f"load average at end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
