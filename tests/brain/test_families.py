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
from pathlib import Path

import numpy as np
import pytest

from brain.families import (
    DESCRIPTOR_NAMES,
    DESCRIPTOR_SCALES,
    FIT_SPAN_S,
    FamilyError,
    check_chain,
    describe,
    distances,
    load_family,
    nearest,
    recall_similar,
    retimed,
    situation,
)
from brain.learning import learn_situation, recalled_trajectory
from brain.memory import SemanticMemory
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario, load_scenario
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
    record = learn_situation(sc, joint_speed_limits=LIMITS, workers=1,
                             descriptor=describe(sc).tolist())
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
    # the attack comes 50 ms later: the chain (re-timed or holding its parry) meets it then
    assert got.check.parry_s == pytest.approx(msg.parry_times_s[0] + 0.05, abs=0.012)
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
    # a learner killed (with its workers) once it has committed something
    proc = subprocess.Popen([str(BIN / "brain"), "memory", "learn-family", str(fam),
                             "--n", "4", "--workers", "1", "--sample", "2", "--db", str(db)],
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
            time.sleep(0.2)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
    with SemanticMemory(db, readonly=True) as mem:
        before = [s["name"] for s in mem.situations()]
    assert 1 <= len(before) < 4
    again = _cli("memory", "learn-family", str(fam), "--n", "4", "--sample", "2", "--db",
                 str(db))
    assert again.returncode == 2 and "pass --resume" in again.stderr, again.stderr
    assert "Traceback" not in again.stderr
    done = _cli("memory", "learn-family", str(fam), "--n", "4", "--workers", "2", "--sample",
                "2", "--db", str(db), "--resume", "--json")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["resumed"] == len(before) and summary["learned"] == 4 - len(before)
    with SemanticMemory(db, readonly=True) as mem:
        names = [s["name"] for s in mem.situations()]
        assert sorted(names) == [f"small/{i:05d}" for i in range(4)]
        assert len(mem.descriptors()) == 4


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
