"""The memory as a reflex for the live bout (brain/reflex.py, issue 20).

One live situation — the shipped attack as ``brain fence`` sees it at its deadline — is
learned once for the module (r = K = 16, ~10-20 s) and recalled: by itself, on the true
scene, by a live bout over a real socket (the reflex streams its whole chain, the planner is
never asked, PyBullet shows the parry then the hit), and refused where it must be.
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from brain.client import AvatarClient
from brain.families import (
    check_chain,
    live_budget,
    live_name,
    load_family,
    recall_similar,
    situation,
)
from brain.fence import Bout, BoutReport
from brain.learning import COMBINATIONS, recalled_trajectory
from brain.memory import SemanticMemory
from brain.planning.anytime import LIVE_PARRY_HOLD_S, PARRY_HORIZON_S, live_planner
from brain.planning.context import make_lattice
from brain.predict import detect, predicted_scenario
from brain.reflex import Reflex, learn_live_situation, live_situation
from protocol.messages import OpponentObservation
from protocol.scenario import Scenario, load_scenario, scene_at
from protocol.settings import Settings
from tests.conftest import CONFIG
from tests.server.conftest import run_avatar

BUDGET_S = 0.25
BOUT_BUDGET_S = 0.4
LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml


def _shipped(r: int = 16) -> Scenario:
    data = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml").model_dump(mode="json")
    data.update(horizon_s=3.0, lattice={"r": r, "k": r})
    return Scenario.model_validate(data)


@pytest.fixture(scope="module")
def live_db(tmp_path_factory: pytest.TempPathFactory) -> Path:
    db = tmp_path_factory.mktemp("reflex") / "live.db"
    record = learn_live_situation(_shipped(), BUDGET_S, joint_speed_limits=LIMITS)
    assert record is not None and record.chains, "the shipped attack's live situation"
    with SemanticMemory(db) as mem:
        mem.learn(record)
    return db


def test_live_names_carry_their_budget() -> None:
    assert live_budget(live_name("arcs-and-thrusts/00003", 0.25)) == 0.25
    assert live_budget(live_name("x @live", 0.1)) == 0.1
    assert live_budget("arcs-and-thrusts/00003") is None
    assert live_budget("parry-riposte @live") is None


def test_a_live_situation_is_the_prediction_at_the_deadline() -> None:
    """t = 0 at detection + budget, the blade as predicted then, the limb at the start."""
    truth = _shipped()
    live = live_situation(truth, BUDGET_S)
    assert live is not None
    pred, t_det = detect(truth)  # type: ignore[misc]
    assert live.detection_s == t_det and live.deadline_s == pytest.approx(t_det + BUDGET_S)
    assert 0.6 < t_det < 0.7  # the blade enters at 0.6 s, seen from its third frame
    want = predicted_scenario(pred, truth, t_det + BUDGET_S).model_dump(mode="json")
    got = live.scenario.model_dump(mode="json")
    assert got.pop("name") == live_name(truth.name, BUDGET_S)
    want.pop("name")
    assert got == want
    assert live.scenario.start == truth.start
    # a scene whose blade never comes: nothing to learn
    data = truth.model_dump(mode="json")
    data["objects"]["blade"] = None
    assert live_situation(Scenario.model_validate(data), BUDGET_S) is None


def test_live_chains_hold_the_parry_as_the_live_parry_does(live_db: Path) -> None:
    """The arm runs 20-40 ms behind the plan: a parry leg asked to hold (the live parry's
    LIVE_PARRY_HOLD_S) goes on that long after its contact before the riposte may start; the
    offline legs for 10 ms. The same cells, the same contacts: the learned chain's parry and
    the 30 earliest cells of D1 of the shipped attack's live situation (r = K = 16)."""
    from dataclasses import asdict

    from brain.planning.anytime import LIVE_MAPS
    from brain.planning.chooser import extend, root
    from brain.planning.context import PlanningContext

    live = live_situation(_shipped(), BUDGET_S)
    assert live is not None
    with SemanticMemory(live_db, readonly=True) as mem:
        chain = mem.recall(live.scenario.name, "I")
    parry = tuple(chain.motifs[0]["cell"])
    ends = {}
    for hold in (None, LIVE_PARRY_HOLD_S):
        # the live situation's maps, as the reflex learns them (whatever the offline default)
        ctx = PlanningContext.compile(live.scenario, joint_speed_limits=LIMITS,
                                      parry_hold_s=hold, **asdict(LIVE_MAPS))
        m1 = ctx.first_map()
        start = root(ctx, m1)
        cells = [tuple(int(v) for v in c) for c in np.argwhere(m1.defence)]
        cells.sort(key=lambda c: float(m1.arrival[c]))
        out = {}
        for cell in [parry] + cells[:30]:
            got = extend(ctx, start, cell)
            if hasattr(got, "legs"):
                leg = got.legs[-1]
                assert leg.contact_time is not None
                out[cell] = (leg.contact_time, leg.end_time)
        ends[hold] = out
    assert parry in ends[None] and parry in ends[LIVE_PARRY_HOLD_S]
    for cell in set(ends[None]) & set(ends[LIVE_PARRY_HOLD_S]):
        (c0, e0), (c1, e1) = ends[None][cell], ends[LIVE_PARRY_HOLD_S][cell]
        assert c1 == pytest.approx(c0, abs=1e-9)
        # held the whole time asked for (to a sample, 1 ms), even when the blade comes at the
        # follow-through's end (before: cut there; the learned parry (26, 8, 4) left 1 ms
        # after its contact, and was missed in PyBullet), and never before the cell is
        # reached (then both legs end there)
        dt = 1.5e-3
        assert c1 + LIVE_PARRY_HOLD_S - dt <= e1 <= max(e0, c1 + LIVE_PARRY_HOLD_S) + dt, \
            (cell, c0, e0, c1, e1)


@pytest.mark.slow
def test_live_situations_parry_within_the_live_planners_horizon() -> None:
    """A live situation is learned as the live planner plans: D1 only as far ahead as its
    first map looks (PARRY_HORIZON_S after the deadline) and the ripostes on the body that
    steps back further than predicted too. Before: learned for a 0.6 s budget, D1 reached
    1.58 s past the deadline and the I chain parried at 1.37 s, on a predicted blade the true
    one had left by then (on the truth the attack struck at 3.18 s, never parried; in
    PyBullet too, docs/memory.md). Now that chain is the live planner's on the same
    prediction, and its parry happens on the truth (its riposte misses the true body there,
    as the live planner's does: the predictor's limit, not the memory's)."""
    truth = _shipped()
    budget = 0.6
    live = live_situation(truth, budget)
    assert live is not None
    record = learn_live_situation(truth, budget, joint_speed_limits=LIMITS)
    assert record is not None and record.motifs
    times = [m.time_s for m in record.motifs]
    assert max(times) <= PARRY_HORIZON_S + 1e-9, max(times)
    chains = {c.attributes: c for c in record.chains}
    planner = live_planner(make_lattice(live.scenario), LIMITS)
    choice, plan = planner.plan(live.scenario)
    assert plan.trajectory is not None
    want = [tuple(m["cell"]) for m in plan.chosen()["motifs"]]
    assert [tuple(m["cell"]) for m in chains["I"].motifs] == want
    got = check_chain(recalled_trajectory(chains["I"].trajectory), truth, live.deadline_s)
    assert got.parry_s is not None, got.reason


def test_the_reflex_recalls_a_learned_situation_and_it_executes_on_the_truth(
        live_db: Path) -> None:
    truth = _shipped()
    live = live_situation(truth, BUDGET_S)
    assert live is not None
    with Reflex(str(live_db), "I", BUDGET_S, reflex_s=5.0) as reflex:
        got = reflex.recall(live.scenario)
    assert got.ok and got.distance == pytest.approx(0.0, abs=1e-12), got.tried
    assert got.check is not None and got.check.delay_s == 0.0
    assert got.trajectory is not None and got.check.parry_s is not None
    assert got.check.hit_s is not None and got.check.parry_s < got.check.hit_s
    # the true scene, which the chain was never checked on: the chain held until the deadline
    true = check_chain(got.trajectory, truth, live.deadline_s)
    assert true.ok, true.reason
    assert true.parry_s == pytest.approx(live.deadline_s + got.check.parry_s, abs=0.03)


def test_the_reflex_refuses_what_it_must(live_db: Path, tmp_path: Path) -> None:
    truth = _shipped()
    live = live_situation(truth, BUDGET_S)
    assert live is not None
    with Reflex(str(live_db), "I", BUDGET_S, reflex_s=5.0) as reflex:
        # the arm elsewhere than the chains' start: not tried
        data = live.scenario.model_dump(mode="json")
        data["start"] = {"joints_rad": [-0.9, 2.1, 1.03]}
        far = reflex.recall(Scenario.model_validate(data))
        assert not far.ok and far.tried[0]["result"].startswith("learned from another start")
        # no blade on the scene: the chain never parries (it reaches the body first)
        data = live.scenario.model_dump(mode="json")
        data["objects"]["blade"] = None
        none = reflex.recall(Scenario.model_validate(data))
        assert not none.ok and "before the intended defence" in none.tried[0]["result"]
        # a recall that may take no time gives up before the first check
    with Reflex(str(live_db), "I", BUDGET_S, reflex_s=1e-9) as quick:
        late = quick.recall(live.scenario)
        assert not late.ok and late.tried[0]["result"] == "out of time"
    # another budget's memory, a bad query, an offline memory: refused, naming why
    with pytest.raises(ValueError, match="no live situation for a 0.1 s budget"):
        Reflex(str(live_db), "I", 0.1)
    with pytest.raises(ValueError, match="attributes"):
        Reflex(str(live_db), "IX", BUDGET_S)
    offline = tmp_path / "offline.db"
    with SemanticMemory(offline):
        pass
    with pytest.raises(ValueError, match="learn-family FAMILY --live"):
        Reflex(str(offline), "I", BUDGET_S)


def _record(path: Path, scenario: Scenario, rate_hz: float = 50.0) -> None:
    """A recorded motion of ``scenario``'s opponent, as a tracker posts it: one JSON
    observation per line from t = 0."""
    with path.open("w") as f:
        for t in np.arange(0.0, scenario.horizon_s, 1.0 / rate_hz):
            state = scene_at(scenario, round(float(t), 9))
            f.write(OpponentObservation(
                t_s=round(float(t), 9), body_m=state.body,
                blade_m=None if state.blade is None else [tuple(p) for p in state.blade.tolist()],
            ).model_dump_json() + "\n")


def test_recall_from_a_recorded_motion_on_the_command_line(
        live_db: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``memory recall --situation bout.jsonl``: what ``brain fence --memory`` would recall at
    the detection of a recorded attack — the shipped attack recalls its own live situation,
    its chain's parry and hit on the recording's clock; bad recordings are refused by line."""
    from brain.cli import main

    truth = _shipped()
    live = live_situation(truth, BUDGET_S)
    assert live is not None
    own = tmp_path / "own.json"
    own.write_text(json.dumps(truth.model_dump(mode="json")))
    rec = tmp_path / "bout.jsonl"
    _record(rec, truth)
    argv = ["memory", "recall", "--situation", str(rec), "--own", str(own), "--attributes",
            "I", "--db", str(live_db)]
    assert main([*argv, "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["recalled"] == live.scenario.name and got["distance"] < 1e-6, got
    assert got["detected_s"] == pytest.approx(live.detection_s, abs=1e-9)
    assert got["deadline_s"] == pytest.approx(live.deadline_s, abs=1e-9)
    # the reflex's own answer on the same prediction, moved to the recording's clock
    with Reflex(str(live_db), "I", BUDGET_S, reflex_s=5.0) as reflex:
        want = reflex.recall(live.scenario)
    assert want.ok and want.check is not None
    assert got["parry_s"] == pytest.approx(live.deadline_s + want.check.parry_s, abs=1e-9)
    assert got["deadline_s"] < got["parry_s"] < got["hit_s"]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert text.startswith("observed   the attack from 0.6") and "recalled   " in text
    # refused, one line each, nothing written: a broken line, a clock going back, no blade,
    # an offline memory, --own without a recording
    lines = rec.read_text().splitlines()
    broken = json.loads(lines[5])
    broken["body_m"] = [1.0, 0.5, 0.0, 1.0]
    for name, body, field, code in (
            ("broken.jsonl", lines[:5] + [json.dumps(broken)] + lines[6:],
             "broken.jsonl:6: body_m", 2),
            ("back.jsonl", lines[:5] + [lines[3]] + lines[6:], "back.jsonl:6: t_s", 2),
            ("empty.jsonl", [], "no observation", 2)):
        bad = tmp_path / name
        bad.write_text("\n".join(body) + "\n")
        assert main(["memory", "recall", "--situation", str(bad), "--attributes", "I", "--db",
                     str(live_db)]) == code
        err = capsys.readouterr().err
        assert field in err and "Traceback" not in err and err.count("\n") == 1, err
    missing = str(tmp_path / "missing.jsonl")
    assert main(["memory", "recall", "--situation", missing, "--attributes", "I", "--db",
                 str(live_db)]) == 2
    err = capsys.readouterr().err
    assert "missing.jsonl: cannot read the recording" in err and "Traceback" not in err
    blind = tmp_path / "blind.jsonl"
    data = truth.model_dump(mode="json")
    data["objects"]["blade"] = None
    _record(blind, Scenario.model_validate(data))
    assert main(["memory", "recall", "--situation", str(blind), "--own", str(own),
                 "--attributes", "I", "--db", str(live_db)]) == 1
    assert "no attack is detected" in capsys.readouterr().err
    offline = tmp_path / "offline.db"
    with SemanticMemory(offline):
        pass
    assert main(["memory", "recall", "--situation", str(rec), "--attributes", "I", "--db",
                 str(offline)]) == 2
    assert "no live situation" in capsys.readouterr().err
    assert main(["memory", "recall", live.scenario.name, "--own", str(own), "--attributes",
                 "I", "--db", str(live_db)]) == 2
    assert "--own" in capsys.readouterr().err


def test_the_offline_recall_never_takes_a_live_situation(live_db: Path) -> None:
    """A live chain is on another clock (t = 0 at a deadline): recall by similarity for a
    scenario ignores it, even for the scenario it came from."""
    with SemanticMemory(live_db, readonly=True) as mem:
        got = recall_similar(mem, _shipped(), "I")
    assert got.situation is None and got.tried == []


class NoPlanner:
    """The planner a bout must not need when its reflex passes."""

    asked = 0

    def parry(self, scenario: Scenario, give_up_at: float | None = None) -> Any:
        NoPlanner.asked += 1

        class NoParry:
            @staticmethod
            def trajectory() -> None:
                return None
        return NoParry()

    def riposte(self, choice: Any) -> Any:
        raise AssertionError("the planner was asked although the reflex passed")


@pytest.mark.slow
def test_a_live_bout_streams_the_recalled_chain_and_it_happens_in_pybullet(
        virtual_settings: Settings, tmp_path: Path) -> None:
    """Over a real socket, the opponent's script withheld: the reflex recalls the shipped
    attack's live chain, streams it whole at once (parry and riposte known before the arm
    moves), the planner is never asked, and the Avatar's contact events show the planned
    parry, then the hit. With a 0.4 s budget, learned for it (this test is about the path, as
    the anytime planner's is; at 0.25 s a fresh-clone CI run saw the bout late: the recall
    took 36 ms, but the brain read the detection frame 0.36 s late under the suite's load)."""
    budget = BOUT_BUDGET_S
    db = tmp_path / "live.db"
    record = learn_live_situation(_shipped(), budget, joint_speed_limits=LIMITS)
    assert record is not None and record.chains
    with SemanticMemory(db) as mem:
        mem.learn(record)
    out: list[BoutReport] = []
    with run_avatar(virtual_settings) as url, AvatarClient(url) as client, \
            Reflex(str(db), "I", budget, reflex_s=0.2) as reflex:
        bout = Bout(client, 1, planner=NoPlanner(), timeout_s=20, reflex=reflex,
                    budget_s=budget)
        t = threading.Thread(target=lambda: out.append(bout.run()))
        t.start()
        time.sleep(0.5)  # the brain is watching
        data = _shipped(32).model_dump(mode="json")
        with httpx.Client(base_url=url + "/v1", timeout=10) as c:
            assert c.put("/scene", json=data, params={"observe_only": "true"}).status_code == 200
            assert c.post("/scene/start").status_code == 200
        t.join(timeout=60)
        with httpx.Client(base_url=url + "/v1") as c:
            trajs = c.get("/arm/trajectories").json()
    assert out, "the bout did not end"
    rep = out[0]
    print(f"reflex bout: recall {rep.recall_s}, latency {rep.decision_latency_s}, planned "
          f"parry {rep.planned_parry_s} hit {rep.planned_hit_s}; happened parry {rep.parry_s} "
          f"hit {rep.hit_s}; {rep.problems}; tried {rep.recall_tried}")
    assert NoPlanner.asked == 0
    assert rep.source == "memory" and rep.recalled == live_name(_shipped().name, budget)
    assert rep.recall_s is not None and rep.decision_latency_s is not None
    assert rep.streamed and not rep.late and rep.decision_latency_s < budget
    assert [t["kind"] for t in trajs] == ["trajectory", "stream"]  # guard, then the chain
    assert trajs[-1]["state"] == "done", trajs[-1]
    assert rep.ok and rep.parry_s is not None and rep.hit_s is not None, rep
    assert rep.planned_parry_s is not None and rep.planned_hit_s is not None
    assert abs(rep.parry_s - rep.planned_parry_s) < 0.05
    assert rep.parry_s < rep.hit_s


def test_learning_live_and_fencing_from_memory_on_the_command_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``learn-family --live`` stores live situations (named for their budget); ``fence
    --memory`` refuses, before it connects, a memory without any, and bad numbers."""
    from brain.cli import main

    family = (CONFIG / "families" / "arcs-and-thrusts.yaml").read_text().replace(
        "base: ../scenarios/parry-riposte.yaml",
        f"base: {CONFIG / 'scenarios' / 'parry-riposte.yaml'}\nlattice: {{r: 8, k: 8}}")
    path = tmp_path / "family.yaml"
    path.write_text(family)
    db = tmp_path / "live.db"
    assert main(["memory", "learn-family", str(path), "--n", "2", "--live", "--workers", "1",
                 "--db", str(db)]) == 0
    with SemanticMemory(db, readonly=True) as mem:
        names = [s["name"] for s in mem.situations()]
    assert names == [live_name(f"arcs-and-thrusts/0000{i}", BUDGET_S) for i in range(2)]
    # one way to learn a live situation: the family's workers learn what learn_live_situation
    # does (before, they kept neither the parry horizon nor the riposte margin)
    fam = load_family(path)
    with SemanticMemory(db, readonly=True) as mem:
        for i, name in enumerate(names):
            want = learn_live_situation(situation(fam, i), BUDGET_S)
            assert want is not None
            assert mem.motifs(name) == want.motifs, name
            stored = {c for c in COMBINATIONS if name in mem.with_chain(c)}
            assert stored == {c.attributes for c in want.chains}, name
            for chain in want.chains:
                rec = mem.recall(name, chain.attributes)
                assert rec.fitness == pytest.approx(chain.fitness, abs=1e-12)
                assert rec.motifs == chain.motifs, (name, chain.attributes)
    capsys.readouterr()
    assert main(["memory", "learn-family", str(path), "--n", "2", "--live", "--budget-s", "0",
                 "--db", str(tmp_path / "x.db")]) == 2
    assert "--budget-s" in capsys.readouterr().err
    offline = tmp_path / "offline.db"
    with SemanticMemory(offline):
        pass
    for argv, field in ((["--memory", str(offline)], "--live"),
                        (["--memory", str(db), "--budget-s", "0.3"], "0.3 s budget"),
                        (["--memory", str(db), "--attributes", "Q"], "attributes"),
                        (["--memory", str(db), "--reflex-k", "0"], "--reflex-k"),
                        (["--memory", str(db), "--reflex-s", "0"], "--reflex-s")):
        assert main(["fence", "--avatar", "http://127.0.0.1:9", *argv]) == 2, argv
        err = capsys.readouterr().err
        assert field in err and "Traceback" not in err and "127.0.0.1:9" not in err, err
