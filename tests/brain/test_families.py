"""Families of situations (issue 20): the family file, its situations, the descriptor, the
learner on processes (resumed after a kill), and recall by similarity with the re-timed,
continuous-time check of a learned chain on a new situation."""

from __future__ import annotations

import contextlib
import json
import math
import os
import signal
import sqlite3
import subprocess
import sys
import time
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from brain.families import (
    DESCRIPTOR_NAMES,
    DESCRIPTOR_SCALES,
    FAMILY_MAPS,
    FIT_SPAN_S,
    FamilyError,
    SituationFamily,
    check_chain,
    describe,
    describe_prediction,
    distances,
    evaluate_recall,
    load_family,
    nearest,
    observed_scenario,
    recall_observed,
    recall_similar,
    retimed,
    situation,
)
from brain.learning import learn_situation, recalled_trajectory
from brain.memory import SemanticMemory
from brain.predict import Observation, Predictor
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario, load_scenario, scene_at
from tests.conftest import CONFIG

SHIPPED = CONFIG / "families" / "arcs-and-thrusts.yaml"
BASE = (CONFIG / "scenarios" / "parry-riposte.yaml").resolve()
LIMITS = (6.0, 6.0, 8.0)
BIN = Path(sys.executable).parent


def _family(tmp_path: Path, text: str, name: str = "f.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


GOOD = f"""name: small
base: {BASE}
seed: 7
mix: {{arc-above: 1, thrust: 1}}
lattice: {{r: 8, k: 8}}
"""


@pytest.mark.parametrize(("change", "message"), [
    ("mix: {arc-above: 1, thrust: 1}", None),
    ("mix: {sabre: 1}", "mix: Value error, 'sabre' is not one of"),
    ("mix: {arc-above: -1}", "mix: Value error, weights must be finite, >= 0"),
    ("mix: {arc-above: 0}", "not all 0"),
    ("mix: {arc-above: 1}\nranges: {arc_speed_rad_s: [2.0, 1.0]}",
     "ranges.arc_speed_rad_s: [2.0, 1.0] must be finite, 0 <= low <= high"),
    ("mix: {arc-above: 1}\nranges: {arc_sped: [1, 2]}", "ranges: "),
    ("mix: {arc-above: 1}\nranges: {attack_start_s: [0.3, 3.5]}", "leaves less than 1 s"),
    ("mix: {arc-above: 1}\ncolour: red", "colour: Extra inputs are not permitted"),
])
def test_a_family_file_names_what_is_wrong(tmp_path: Path, change: str,
                                           message: str | None) -> None:
    p = _family(tmp_path, GOOD.replace("mix: {arc-above: 1, thrust: 1}", change))
    if message is None:
        assert load_family(p).name == "small"
        return
    with pytest.raises(FamilyError) as info:
        load_family(p)
    assert str(info.value).startswith(f"{p}: ") and message in str(info.value), info.value


def test_a_family_file_that_is_not_one(tmp_path: Path) -> None:
    with pytest.raises(FamilyError, match="no such family file"):
        load_family(tmp_path / "none.yaml")
    with pytest.raises(FamilyError, match="not valid YAML"):
        load_family(_family(tmp_path, "name: [x"))
    with pytest.raises(FamilyError, match="a family file is a mapping"):
        load_family(_family(tmp_path, "- 1\n- 2\n"))
    with pytest.raises(FamilyError, match="base: "):
        load_family(_family(tmp_path, GOOD.replace(str(BASE), "missing.yaml")))


def test_the_shipped_family_draws_the_same_situations_every_time() -> None:
    fam = load_family(SHIPPED)
    a, b = situation(fam, 3), situation(fam, 3)
    assert a.model_dump() == b.model_dump() and a.name == "arcs-and-thrusts/00003"
    kinds = [situation(fam, i).description.split(": ")[1].split(",")[0] for i in range(80)]
    counts = {k: kinds.count(k) for k in set(kinds)}
    # the file's weights 2 : 1 : 1, and no kind it leaves out
    assert set(counts) == {"arc-above", "arc-below", "thrust"}, counts
    assert counts["arc-above"] > counts["arc-below"] and counts["arc-above"] > counts["thrust"]
    descs = np.array([describe(situation(fam, i)) for i in range(80)])
    assert len({tuple(d.round(9)) for d in descs}) == 80  # all different
    # the ranges hold: the attack starts within [0.3, 1.0] s
    assert descs[:, 0].min() >= 0.3 and descs[:, 0].max() <= 1.0
    with pytest.raises(ValueError, match="index"):
        situation(fam, -1)


def _arc_scene(omega: float, pivot: tuple[float, float], start: float) -> Scenario:
    data = load_scenario(BASE).model_dump(mode="json")
    data["objects"]["blade"] = {
        "shape": "segment", "points_m": [[0.62, 0.15], [0.22, 0.45]],
        "window_s": [start, 3.0],
        "motion": {"kind": "arc", "pivot_m": list(pivot), "angular_velocity_rad_s": omega,
                   "start_s": start, "end_s": 3.0}}
    return Scenario.model_validate(data)


def test_the_descriptor_of_an_arc_and_of_a_thrust() -> None:
    """Analytic: an arc about p at ω: the near end moves at ω × (hand − p) and the blade turns
    at ω; a thrust translates: ω = 0 and the end's velocity is the thrust's."""
    for omega, pivot in ((0.6, (0.62, 0.15)), (-1.3, (0.70, 0.10)), (0.9, (0.5, 0.3))):
        d = describe(_arc_scene(omega, pivot, 0.6))
        assert d[0] == 0.6
        np.testing.assert_allclose(d[1:5], [0.62, 0.15, 0.22, 0.45], atol=1e-12)
        assert d[7] == pytest.approx(omega, rel=1e-9)
        r = np.array([0.62, 0.15]) - np.array(pivot)
        tangent = omega * np.array([-r[1], r[0]])
        # a chord over FIT_SPAN_S of the circle, not the tangent: within ω²·|r|·span/2
        assert np.linalg.norm(d[5:7] - tangent) <= omega ** 2 * np.linalg.norm(r) * FIT_SPAN_S
    fam = load_family(SHIPPED)
    thrust = next(s for s in (situation(fam, i) for i in range(40))
                  if ": thrust," in s.description)
    frames = thrust.objects.blade.motion.frames  # type: ignore[union-attr]
    v = (np.array(frames[1].offset_m) - frames[0].offset_m) / (frames[1].t_s - frames[0].t_s)
    d = describe(thrust)
    assert d[7] == pytest.approx(0.0, abs=1e-9)
    np.testing.assert_allclose(d[5:7], v, atol=1e-9)
    assert len(d) == len(DESCRIPTOR_NAMES)


def test_nearest_is_the_sorted_distances() -> None:
    rng = np.random.default_rng(5)
    desc = rng.normal(size=(5000, len(DESCRIPTOR_NAMES)))
    desc[100] = desc[200]  # a tie
    q = rng.normal(size=len(DESCRIPTOR_NAMES))
    d = distances(q, desc)
    brute = np.array([math.dist(q / DESCRIPTOR_SCALES, row / DESCRIPTOR_SCALES)
                      for row in desc])
    np.testing.assert_allclose(d, brute, rtol=1e-12)
    for k in (1, 8, 5000, 6000):
        got = nearest(q, desc, k)
        assert len(got) == min(k, 5000)
        assert np.all(np.diff(d[got]) >= 0)
        assert d[got].max() <= np.sort(d)[min(k, 5000) - 1]  # none nearer was left out
    assert nearest(q, desc[:0], 3).size == 0


@pytest.fixture(scope="module")
def learned(tmp_path_factory: pytest.TempPathFactory) -> tuple[Scenario, Path, ChainTrajectoryMsg]:
    """Situation 5 of the shipped family at r = K = 16, learned into a memory (~30 s)."""
    fam = load_family(SHIPPED)
    sc = situation(fam, 5)
    sc = sc.model_copy(update={"lattice": sc.lattice.model_copy(update={"r": 16, "k": 16})})
    # on the family's maps, as learn_family learns it (whatever the offline default)
    record = learn_situation(sc, joint_speed_limits=LIMITS, workers=1,
                             descriptor=describe(sc).tolist(), **asdict(FAMILY_MAPS))
    assert record.chains, "the fixture's situation must have chains to recall"
    db = tmp_path_factory.mktemp("families") / "m.db"
    with SemanticMemory(db) as mem:
        mem.learn(record)
    chain = next(c for c in record.chains if c.attributes == "I")
    return sc, db, recalled_trajectory(chain.trajectory)


def _moved(scenario: Scenario, *, later_s: float = 0.0, body_dx: float = 0.0,
           blade: bool = True) -> Scenario:
    data = scenario.model_dump(mode="json")
    b = data["objects"]["blade"]
    if not blade:
        data["objects"]["blade"] = None
    else:
        b["window_s"] = [b["window_s"][0] + later_s, b["window_s"][1] + later_s]
        if b["motion"]["kind"] == "arc":
            b["motion"]["start_s"] += later_s
            b["motion"]["end_s"] += later_s
        else:
            for f in b["motion"]["frames"]:
                f["t_s"] += later_s
    data["objects"]["body"]["x_m"] = [x + body_dx for x in data["objects"]["body"]["x_m"]]
    data["name"] = scenario.name + " moved"
    return Scenario.model_validate(data)


@pytest.mark.slow
def test_a_learned_chain_passes_its_own_situation_at_its_planned_times(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg]) -> None:
    sc, _, msg = learned
    check = check_chain(msg, sc, 0.0)
    assert check.ok, check
    assert check.parry_s == pytest.approx(msg.parry_times_s[0], abs=0.005)
    assert check.hit_s is not None and abs(check.hit_s - msg.hit_time_s) <= 0.03


@pytest.mark.slow
def test_a_chain_is_refused_where_it_would_not_parry_or_not_hit(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg]) -> None:
    sc, _, msg = learned
    no_blade = check_chain(msg, _moved(sc, blade=False), 0.0)
    assert not no_blade.ok and no_blade.parry_s is None
    far = retimed(msg, _moved(sc, body_dx=0.5))
    assert not far.ok and "riposte never touches" in far.reason, far


@pytest.mark.slow
def test_recall_by_similarity_retimes_the_chain_to_a_later_attack(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg]) -> None:
    sc, db, msg = learned
    with SemanticMemory(db, readonly=True) as mem:
        same = recall_similar(mem, sc, "I")
        assert same.situation == sc.name and same.distance == pytest.approx(0.0, abs=1e-9)
        assert same.check is not None and same.check.delay_s == 0.0
        later = _moved(sc, later_s=0.05)
        got = recall_similar(mem, later, "I")
        much_later = recall_similar(mem, _moved(sc, later_s=0.3), "I")
    assert got.situation == sc.name and got.distance == pytest.approx(0.05 / 0.1, rel=1e-6)
    assert got.check is not None and got.check.ok
    # the attack comes 50 ms later: the chain (re-timed or holding its parry) meets it then,
    # or sooner where its foil met the blade still on its way to the parry's cell (the later
    # blade meets it further on: measured, this chain's parry at 0.522 s meets the later
    # blade at 0.552 s; the chain learned before the follow-through kept the speed limits,
    # 0.502 s, at 0.552 s too)
    parry = msg.parry_times_s[0]
    assert parry < got.check.parry_s <= parry + 0.05 + 0.012, (parry, got.check)
    assert got.check.hit_s is not None and got.check.hit_s > got.check.parry_s
    print("later by 0.05 s:", got.check, "by 0.3 s:", much_later.check)
    assert much_later.check is not None
    if much_later.check.ok:  # re-timed: held at the start until the attack is near
        assert much_later.check.delay_s > 0.1
        assert much_later.check.parry_s == pytest.approx(msg.parry_times_s[0] + 0.3, abs=0.03)


def _cli(*args: str, **kw: object) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "brain"), *args], capture_output=True,
                          text=True, timeout=600, **kw)  # type: ignore[call-overload]


@pytest.mark.slow
def test_learn_family_on_processes_resumes_after_a_kill(tmp_path: Path) -> None:
    fam = _family(tmp_path, GOOD)
    db = tmp_path / "m.db"
    # a learner killed (with its workers) once it has committed something. Many of these
    # situations plan in tens of ms once the worker is warm (they finish in bursts), so n is
    # large enough that the kill always lands before the last one: with n = 4 a quiet machine
    # committed all four between two looks (CI of 17 Dec 2026)
    n = 24
    proc = subprocess.Popen([str(BIN / "brain"), "memory", "learn-family", str(fam),
                             "--n", str(n), "--workers", "1", "--sample", "2", "--db", str(db)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            start_new_session=True)
    deadline = time.monotonic() + 300
    try:
        while True:
            assert proc.poll() is None or proc.returncode == 0
            if db.exists():
                try:
                    with contextlib.closing(sqlite3.connect(db, timeout=5)) as con:
                        if con.execute("SELECT COUNT(*) FROM situations").fetchone()[0] >= 1:
                            break
                except sqlite3.OperationalError:
                    pass
            assert time.monotonic() < deadline, "the learner committed nothing"
            time.sleep(0.02)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    with SemanticMemory(db, readonly=True) as mem:
        before = [s["name"] for s in mem.situations()]
    print("committed before the kill:", len(before), "of", n)
    assert 1 <= len(before) < n
    again = _cli("memory", "learn-family", str(fam), "--n", str(n), "--sample", "2", "--db",
                 str(db))
    assert again.returncode == 2 and "pass --resume" in again.stderr, again.stderr
    assert "Traceback" not in again.stderr
    done = _cli("memory", "learn-family", str(fam), "--n", str(n), "--workers", "2", "--sample",
                "2", "--db", str(db), "--resume", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["resumed"] == len(before) and summary["learned"] == n - len(before)
    with SemanticMemory(db, readonly=True) as mem:
        names = [s["name"] for s in mem.situations()]
        assert sorted(names) == [f"small/{i:05d}" for i in range(n)]
        assert len(mem.descriptors()) == n


@pytest.mark.slow
def test_recall_by_similarity_from_the_command_line(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg], tmp_path: Path) -> None:
    sc, db, _ = learned
    new = tmp_path / "new.json"
    new.write_text(json.dumps(_moved(sc, later_s=0.05).model_dump(mode="json")))
    out = tmp_path / "chain.json"
    res = _cli("memory", "recall", "--situation", str(new), "--attributes", "I", "--db",
               str(db), "--out", str(out), "--json")
    assert res.returncode == 0, res.stderr
    got = json.loads(res.stdout)
    assert got["recalled"] == sc.name and got["distance"] == pytest.approx(0.5)
    assert got["parry_s"] < got["hit_s"] and out.exists()
    text = _cli("memory", "recall", "--situation", str(new), "--attributes", "I", "--db",
                str(db))
    assert text.returncode == 0 and text.stdout.startswith(f"recalled   {sc.name}")
    # nothing passes on a scene without a blade: exit 1, one message, no traceback
    bare = tmp_path / "bare.json"
    bare.write_text(json.dumps(_moved(sc, blade=False).model_dump(mode="json")))
    none = _cli("memory", "recall", "--situation", str(bare), "--attributes", "I", "--db",
                str(db))
    assert none.returncode == 1 and "passes on" in none.stderr
    assert "Traceback" not in none.stderr
    both = _cli("memory", "recall", sc.name, "--situation", str(new), "--attributes", "I",
                "--db", str(db))
    assert both.returncode == 2 and "not both" in both.stderr


def _family16(tmp_path: Path) -> SituationFamily:
    """The shipped family at r = K = 16: its situation 5 is the ``learned`` fixture's."""
    text = SHIPPED.read_text().replace("base: ../scenarios/", f"base: {BASE.parent}/")
    return load_family(_family(tmp_path, text + "lattice: {r: 16, k: 16}\n"))


@pytest.mark.slow
def test_held_out_recall_counts_only_chains_that_execute(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg], tmp_path: Path) -> None:
    """evaluate_recall's numbers, re-checked independently: the learned seed recalls its own
    chain with the full plan's fitness (ratio 1); a chain counted as executing verifies on the
    held-out scenario; one counted as failing fails at every delay (~40 s: one full plan at
    r = K = 16 and two cheap ones)."""
    sc5, db, _ = learned
    family = _family16(tmp_path)
    assert situation(family, 5).model_dump() == sc5.model_dump()
    seeds = [5, 3, 6]
    with SemanticMemory(db, readonly=True) as mem:
        ev = evaluate_recall(mem, family, seeds, "I", joint_speed_limits=LIMITS)
        stored = recalled_trajectory(mem.recall(sc5.name, "I").trajectory)
    assert [t.seed for t in ev.trials] == seeds and ev.learned == 1
    same, *held = ev.trials
    assert same.learned and not any(t.learned for t in held)
    assert same.recalled == sc5.name and same.distance == pytest.approx(0.0, abs=1e-12)
    assert same.recall_ok and same.full_ok and same.full_verified
    assert same.recalled_fitness == same.full_fitness  # the same plan: the ratio is exactly 1
    assert same.recall_hit_s == pytest.approx(same.full_hit_s, abs=1e-9)
    for t in ev.trials:
        sc = situation(family, t.seed)
        if t.recall_ok:
            # re-checked here: the chain as recalled, held its delay, on the scenario itself
            assert t.trajectory is not None and t.delay_s is not None
            again = check_chain(t.trajectory, sc, t.delay_s)
            assert again.ok and again.hit_s == pytest.approx(t.recall_hit_s, abs=1e-12)
        else:
            # counted as failing: the memory's one chain passes at no delay
            assert t.recall_hit_s is None and t.delay_s is None and t.recalled is None
            assert not retimed(stored, sc).ok, t
        assert t.full_ok == (t.full_fitness is not None)
        if t.full_ok:
            assert t.full_verified  # the planner's own chain passes the same check
        assert t.recall_s > 0 and t.full_s > 0
    s = ev.summary()
    assert s["held_out"] == 3
    assert s["recall_rate"] == sum(t.recall_ok for t in ev.trials) / 3
    assert s["full_rate"] == sum(t.full_ok for t in ev.trials) / 3
    ratios = [t.recalled_fitness / t.full_fitness for t in ev.trials  # type: ignore[operator]
              if t.recall_ok and t.full_ok and t.full_fitness]
    assert 1.0 in ratios
    assert s["fitness_ratio_median"] == pytest.approx(float(np.median(ratios)))


def _observations(sc: Scenario, until: float, period: float = 0.02) -> list[Observation]:
    """Noiseless 50 Hz frames of the scene up to ``until``, one of them at the blade's entry."""
    assert sc.objects.blade is not None
    t_in = float(sc.objects.blade.window_s[0])
    n_before = int(t_in / period)
    times = t_in + period * np.arange(-n_before, int((until - t_in) / period + 1e-9) + 1)
    return [Observation.of_state(scene_at(sc, float(t))) for t in times]


def _body_linear(sc: Scenario, t0: float, t1: float) -> bool:
    """The body moves at one velocity over [t0, t1] (no keyframe corner inside)."""
    xs = np.array([scene_at(sc, float(t)).body[0] for t in np.linspace(t0, t1, 9)])
    return bool(np.ptp(np.diff(xs)) < 1e-12)


def _predicted(sc: Scenario) -> tuple[Predictor, float]:
    p = Predictor()
    assert sc.objects.blade is not None
    t_in = float(sc.objects.blade.window_s[0])
    for o in _observations(sc, t_in + FIT_SPAN_S + 1e-9):
        p.add(o)
    assert p.prediction is not None and p.attack_t is not None
    return p, t_in


def test_the_descriptor_of_a_prediction_is_the_scenarios() -> None:
    """From noiseless frames, the descriptor of the fit is the scenario's to 1e-6 of its
    scales when a frame falls at the entry and the body moves linearly over the predictor's
    window (else the body's velocity may differ: stated, and checked to be the only entry)."""
    family = load_family(CONFIG / "families" / "arcs-and-thrusts.yaml")
    linear = 0
    for i in range(24):
        sc = situation(family, i)
        p, t_in = _predicted(sc)
        assert p.attack_t == pytest.approx(t_in, abs=1e-12)
        got = describe_prediction(p.prediction, p.attack_t)  # type: ignore[arg-type]
        want = describe(sc)
        err = np.abs(got - want) / DESCRIPTOR_SCALES
        assert err[:8].max() < 1e-6, (i, sc.description, err)  # blade: the fits are exact
        if _body_linear(sc, t_in - p.body_window_s - 0.02, t_in + FIT_SPAN_S):
            linear += 1
            assert err[8:].max() < 1e-6, (i, err)
        # the observed scenario (what the recalled chain is checked on) describes the same
        obs = observed_scenario(p.prediction, sc, p.attack_t)  # type: ignore[arg-type]
        np.testing.assert_allclose(describe(obs)[:8], want[:8], atol=1e-6)
    assert linear >= 8  # the comparison of the body's entries was made often enough


@pytest.mark.slow
def test_recall_from_observations_executes_on_the_true_scenario(
        learned: tuple[Scenario, Path, ChainTrajectoryMsg]) -> None:
    """Noiseless frames of the learned situation, fitted: the descriptor recalls it, and the
    chain recalled on the observed scenario executes on the true one."""
    sc, db, msg = learned
    p, t_in = _predicted(sc)
    assert p.prediction is not None and p.attack_t is not None
    with SemanticMemory(db, readonly=True) as mem:
        got = recall_observed(mem, p.prediction, sc, "I", p.attack_t)
        now = p.prediction.t_ref
        late = recall_observed(mem, p.prediction, sc, "I", p.attack_t, now_s=now)
    assert got.situation == sc.name and got.distance is not None and got.distance < 1e-5
    assert got.check is not None and got.trajectory is not None
    assert got.trajectory.model_dump() == msg.model_dump()
    true = check_chain(got.trajectory, sc, got.check.delay_s)  # on the TRUE scenario
    assert true.ok, true
    assert true.parry_s == pytest.approx(got.check.parry_s, abs=0.01)
    # asked to start no earlier than now (~0.5 s): held that long the chain misses the body
    # on the observed scene, and on the true one too; whatever passes starts after now
    if late.check is not None:
        assert late.check.delay_s >= now - 1e-9
        assert check_chain(late.trajectory, sc, late.check.delay_s).ok  # type: ignore[arg-type]
    else:
        assert not retimed(msg, sc, min_delay_s=now).ok
    # no delay below the minimum is tried, passing or not
    for lo in (0.0, 0.3, 0.45):
        r = retimed(msg, _moved(sc, later_s=0.3), min_delay_s=lo)
        assert r.delay_s >= lo - 1e-9, (lo, r)
    assert retimed(msg, sc, min_delay_s=1.0).reason == "no delay tried"
