"""Issue 16, part 5: `brain fence` against 20 seeded opponents it has never seen, over real
processes (`avatar-server`, `brain fence`, and this test playing the opponent: it loads each
generated script withheld, `PUT /v1/scene?observe_only=true`, and starts the clock once the
brain says it is on guard). The outcome of each bout is judged on the Avatar's contact events
(PyBullet's), by the brain's own report, and printed with the rates and the decision latencies.

The bouts run once (a module fixture); two tests read them:

* what holds, bout by bout: every bout ends with a report; every parryable attack is detected
  and gets a parry planned, streamed when it is ready by its deadline, and otherwise nothing
  is sent and the bout says why (no stale plan); a bout whose opponent cannot be parried in
  time (the `flash` family) streams nothing and says why; a hit comes after its parry.
* the rate the issue names, parry then hit in PyBullet in at least 80 % of the parryable bouts
  (12 of 15). The brain lunges (``brain fence --lunge 0.15,1.2,0.2``: the base advances 15 cm
  with every chain, planned from the moving shoulder). Measured 17 Dec 2026 on a quiet
  machine: 14 of 15 in two runs (the 15th a thrust whose parry only grazes, missed in
  PyBullet), since the attack's follow-through keeps the joints' speed limits and the legs
  are verified by a compiled kernel; before those, 11 of 15 (1 late, 2 parried with no
  riposte found in time, 1 grazing parry missed); standing (no lunge) 3 of 15, six bodies
  out of the foil's reach (docs/anytime.md).
"""

from __future__ import annotations

import json
import os
import sys
import time
from typing import Any

import httpx
import numpy as np
import pytest

from brain.opponents import opponents
from protocol.scenario import load_scenario
from tests.conftest import CONFIG
from tests.e2e.fence_process import brain_fence
from tests.e2e.test_end_to_end import _avatar_server

BOUTS = 20
SEED = 16
LUNGE = os.environ.get("LIVE_BOUTS_LUNGE", "0.15,1.2,0.2")
"""The base's advance with every chain: 0.15 m over 1.2 s, from 0.2 s after the deadline
(``brain fence --lunge``). On the true scripts in-process it takes the parry then the hit from
3 to 15 of the 15 parryable opponents
(``FENCE_OUTCOMES_LUNGE=0.15,1.2,0.2 python -m bench.fence_outcomes``). ``LIVE_BOUTS_LUNGE``
replaces it (the measurements of docs/anytime.md)."""


@pytest.fixture(scope="module")
def bouts() -> list[tuple[Any, dict[str, Any]]]:
    """The 20 bouts: (the opponent, the brain's JSON report of its bout)."""
    base = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    drawn = opponents(BOUTS, SEED, base)
    reports: list[dict[str, Any]] = []
    with _avatar_server() as url, brain_fence(url, "--bouts", str(BOUTS), "--json", "--wait",
                                              "120", "--no-figures", "--lunge", LUNGE) as brain, \
            httpx.Client(base_url=url + "/v1", timeout=30) as c:
        for op in drawn:
            assert brain.wait_watching(180), brain.err_tail()
            time.sleep(0.3)  # the recorder's first frames are in
            data = op.scenario.model_dump(mode="json")
            r = c.put("/scene", json=data, params={"observe_only": "true"})
            assert r.status_code == 200, r.text
            assert c.post("/scene/start").status_code == 200
            line = brain.report_line()
            assert line, brain.err_tail()
            reports.append(json.loads(line))
        brain.proc.wait(timeout=60)
    rows = [f"{op.family:10s} seed {op.seed:>10d}: {_outcome(op, rep)}; latency "
            f"{rep['decision_latency_s'] or float('nan'):.3f} s (parry stage "
            f"{rep['planning_s'] or float('nan'):.3f} s, riposte stage "
            f"{rep['riposte_s'] or float('nan'):.3f} s), planned parry "
            f"{rep['planned_parry_s']} hit {rep['planned_hit_s']}; happened parry "
            f"{rep['parry_s']} hit {rep['hit_s']}; ok {rep['ok']}; {rep['problems']}"
            for op, rep in zip(drawn, reports, strict=True)]
    print("\n" + "\n".join(rows) + "\n" + _summary(list(zip(drawn, reports, strict=True))),
          file=sys.stderr)
    return list(zip(drawn, reports, strict=True))


def _outcome(op: Any, rep: dict[str, Any]) -> str:
    """What became of a bout, in the classes of docs/anytime.md's table."""
    if not op.parryable:
        return "unparryable"
    if rep["late"]:
        return "late"
    if rep["planned_parry_s"] is None:
        return "no parry found"
    if rep["parry_s"] is None:
        return "parry streamed, missed"
    if rep["planned_hit_s"] is None:
        late = any("too late to stream" in p for p in rep["problems"])
        return "parried, riposte too late" if late else "parried, no riposte found"
    if rep["hit_s"] is None:
        return "parried, riposte missed"
    return "parry then hit" if rep["ok"] else "parried, hit, not as planned"


def _summary(bouts: list[tuple[Any, dict[str, Any]]]) -> str:
    parryable = [rep for op, rep in bouts if op.parryable]
    kinds: dict[str, int] = {}
    for op, rep in bouts:
        if op.parryable:
            kinds[_outcome(op, rep)] = kinds.get(_outcome(op, rep), 0) + 1
    both = sum(1 for rep in parryable if rep["ok"])
    lat = np.array([rep["decision_latency_s"] for _, rep in bouts
                    if rep["streamed"] and rep["decision_latency_s"] is not None])
    return (f"parry then hit in {both} of {len(parryable)} parryable bouts "
            f"({100 * both / max(len(parryable), 1):.0f} %, the issue asks 80 %); "
            f"{sum(rep['late'] for rep in parryable)} late (nothing sent); decision "
            f"latency over {lat.size} streamed bouts: p50 "
            f"{np.median(lat) if lat.size else float('nan'):.3f} s, max "
            f"{lat.max() if lat.size else float('nan'):.3f} s; outcomes: "
            + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))


@pytest.mark.slow
def test_twenty_unseen_opponents_are_fenced_safely(
        bouts: list[tuple[Any, dict[str, Any]]]) -> None:
    assert len(bouts) == BOUTS
    for op, rep in bouts:
        where = f"{op.family} seed {op.seed}: {rep}"
        assert not (rep["late"] and rep["streamed"]), where  # no stale plan
        if not op.parryable:
            assert not rep["streamed"] and rep["problems"], where
            continue
        # a parry is planned, unless the lunge's found none and left no time to plan one
        # standing (then nothing is sent)
        assert rep["detected"], where
        assert rep["planned_parry_s"] is not None or any(
            "too late to plan standing" in p for p in rep["problems"]), where
        assert rep["decision_latency_s"] is not None and rep["decision_latency_s"] < 1.0, where
        if rep["late"]:  # past its deadline: nothing sent, and the bout says why
            assert not rep["streamed"] and rep["problems"], where
        else:
            assert rep["streamed"], where
        if rep["hit_s"] is not None and rep["parry_s"] is not None:
            assert rep["parry_s"] < rep["hit_s"], where


@pytest.mark.slow
def test_most_parryable_opponents_are_parried_then_hit(
        bouts: list[tuple[Any, dict[str, Any]]]) -> None:
    parryable = [rep for op, rep in bouts if op.parryable]
    assert sum(rep["ok"] for rep in parryable) >= 0.8 * len(parryable), _summary(bouts)
