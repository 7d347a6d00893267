"""Semantic memory in SQLite: round trip, schema version, WAL, a concurrent reader, and a
process killed mid-learn losing nothing committed."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import pytest

from brain.memory import (
    SCHEMA_VERSION,
    ChainRecord,
    MapRecord,
    MemoryDatabaseError,
    MotifRecord,
    SemanticMemory,
    SituationRecord,
    canonical_attributes,
)


def situation(name: str, n_motifs: int = 3) -> SituationRecord:
    motifs = [MotifRecord("defence", (i, 2, 3), 0.1 * i, 0.9, 0.2, 0.5, "IV", 4)
              for i in range(n_motifs)]
    chain = ChainRecord(
        attributes="VI", fitness=1.4,
        motifs=[{"kind": "defence", "cell": [1, 2, 3], "time_s": 0.31},
                {"kind": "attack", "cell": [4, 5, 6], "time_s": 0.62}],
        trajectory={"t_s": [0.0, 0.5], "joints_rad": [[0.0, 2.0, 0.5], [0.1, 2.1, 0.4]]},
    )
    return SituationRecord(name=name, scenario={"name": name, "horizon_s": 1.0},
                           maps=[MapRecord("M1", (3, 3, 3), 0.0, {"reached": 10})],
                           motifs=motifs, chains=[chain])


def test_learn_then_recall_round_trip(tmp_path: Path) -> None:
    with SemanticMemory(tmp_path / "m.db") as mem:
        assert mem.schema_version == SCHEMA_VERSION and mem.journal_mode == "wal"
        mem.learn(situation("parry-riposte"))
    with SemanticMemory(tmp_path / "m.db") as mem:  # reopened: it persisted
        got = mem.recall("parry-riposte", "iv")
        assert got.attributes == "IV" and got.fitness == 1.4
        assert got.trajectory["joints_rad"][1] == [0.1, 2.1, 0.4]
        assert got.motifs[1]["kind"] == "attack"
        assert len(mem.motifs("parry-riposte")) == 3
        # by scenario content instead of name
        assert mem.recall({"name": "parry-riposte", "horizon_s": 1.0}, "IV").fitness == 1.4
        with pytest.raises(LookupError, match="no motif has the attributes L; stored: IV"):
            mem.recall("parry-riposte", "L")
        with pytest.raises(LookupError, match="'lunge' has not been learned"):
            mem.recall("lunge", "I")


def test_learning_again_replaces(tmp_path: Path) -> None:
    with SemanticMemory(tmp_path / "m.db") as mem:
        mem.learn(situation("a", n_motifs=3))
        mem.learn(situation("a", n_motifs=5))
        assert [s["motifs"] for s in mem.situations()] == [5]


def test_attribute_letters() -> None:
    assert canonical_attributes("vLi") == "ILV"
    with pytest.raises(ValueError, match="'X' is not one of I"):
        canonical_attributes("IX")


def test_newer_schema_and_foreign_file_refused(tmp_path: Path) -> None:
    p = tmp_path / "m.db"
    SemanticMemory(p).close()
    import sqlite3

    with sqlite3.connect(p) as db:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(MemoryDatabaseError, match="newer than this program's"):
        SemanticMemory(p)
    junk = tmp_path / "junk.db"
    junk.write_bytes(b"this is not sqlite" * 100)
    with pytest.raises(MemoryDatabaseError, match="not a semantic-memory database"):
        SemanticMemory(junk)


WRITER = textwrap.dedent("""
    import sys, time
    from tests.brain.test_memory import situation
    from brain.memory import SemanticMemory
    mem = SemanticMemory(sys.argv[1])
    i = 0
    while True:
        mem.learn(situation(f"s{i}", n_motifs=200))
        print(i, flush=True)
        i += 1
""")


def test_killed_writer_loses_nothing_committed_and_reader_reads_meanwhile(
    tmp_path: Path,
) -> None:
    db = tmp_path / "m.db"
    SemanticMemory(db).close()
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.Popen([sys.executable, "-c", WRITER, str(db)], cwd=repo,
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(repo)})
    try:
        assert proc.stdout is not None
        committed = -1
        reads = 0
        deadline = time.monotonic() + 60
        with SemanticMemory(db) as reader:
            while committed < 20 and time.monotonic() < deadline:
                committed = int(proc.stdout.readline())
                # a second process reads while the first writes
                assert len(reader.situations()) >= committed + 1
                reads += 1
        proc.send_signal(signal.SIGKILL)  # killed at an arbitrary point, maybe mid-learn
        proc.wait(timeout=10)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()
    assert reads >= 20
    with SemanticMemory(db) as mem:
        rows = mem.situations()
        assert len(rows) >= committed + 1
        # every situation present is whole: 200 motifs and its chain, never half
        assert all(r["motifs"] == 200 and r["chains"] == 1 for r in rows)
        assert mem.recall(f"s{committed}", "IV").fitness == 1.4
