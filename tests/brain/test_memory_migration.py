"""The semantic memory's schema is versioned and migrated (issue 20, last item), tested with a
database written by the version-1 code: ``tests/brain/data/memory-v1.db``.

That fixture was made at commit a98b63a (brain/memory.py at schema version 1, before any
migration existed) by this script, run from the repository root as
``PYTHONPATH=. python3 make_v1.py tests/brain/data/memory-v1.db``; it is left as that code wrote
it (WAL journal, 32 KiB: eight 4-KiB pages, 1.8 KB gzipped)::

    import sys
    from brain.memory import (SCHEMA_VERSION, ChainRecord, MapRecord, MotifRecord,
                              SemanticMemory, SituationRecord)

    assert SCHEMA_VERSION == 1


    def record(name, n_motifs, chains):
        motifs = [MotifRecord("defence", (i, 2, 3), 0.1 * i, 0.9, 0.2 + 0.1 * i, 0.5, "IV", 4)
                  for i in range(n_motifs)]
        return SituationRecord(
            name=name, scenario={"name": name, "horizon_s": 1.0}, settings={"r": 8, "k": 6},
            maps=[MapRecord("M1", (3, 3, 3), 0.0, {"reached": 10 + n_motifs})], motifs=motifs,
            chains=[ChainRecord(a, f, [{"kind": "defence", "cell": [1, 2, 3], "time_s": 0.31},
                                       {"kind": "attack", "cell": [4, 5, 6], "time_s": 0.62}],
                                {"t_s": [0.0, 0.5],
                                 "joints_rad": [[0.0, 2.0, 0.5], [0.1, 2.1, f]]})
                    for a, f in chains])


    with SemanticMemory(sys.argv[1]) as mem:
        mem.learn(record("parry-riposte", 3, [("IV", 1.4), ("I", 1.1)]))
        mem.learn(record("lunge", 2, [("L", 0.7)]))
        mem.learn(record("feint", 4, [("V", 0.5)]))
        mem.learn(record("lunge", 5, [("L", 0.8), ("IL", 0.9)]))  # learned again: replaces

It holds situations 1 (parry-riposte), 3 (feint) and 4 (lunge: id 2 was replaced), 12 motifs
and 5 chains. Cost of this file: about 2 s on 2 loaded cores.
"""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import shutil
import sqlite3
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import brain.learning
import brain.memory as memory
from brain.cli import main as brain_main
from brain.memory import (
    SCHEMA_VERSION,
    MemoryDatabaseError,
    Migration,
    SemanticMemory,
)
from tests.brain.test_memory import situation

FIXTURE = Path(__file__).resolve().parent / "data" / "memory-v1.db"
SCENARIO = Path(__file__).resolve().parents[2] / "config" / "scenarios" / "parry-riposte.yaml"
# what the fixture holds: (situation, attributes) -> fitness
CHAINS = {("parry-riposte", "IV"): 1.4, ("parry-riposte", "I"): 1.1, ("feint", "V"): 0.5,
          ("lunge", "L"): 0.8, ("lunge", "IL"): 0.9}
V1_TABLES = ("situations", "maps", "motifs", "chains")


def v1_copy(tmp_path: Path) -> Path:
    path = tmp_path / "m.db"
    shutil.copyfile(FIXTURE, path)
    return path


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def raw(path: Path, sql: str) -> list[tuple[object, ...]]:
    db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        return db.execute(sql).fetchall()
    finally:
        db.close()


def v1_rows(path: Path) -> dict[str, list[tuple[object, ...]]]:
    """Every row of every version-1 table, its version-1 columns only, by id."""
    out = {}
    for table in V1_TABLES:
        cols = [str(r[1]) for r in raw(FIXTURE, f"PRAGMA table_info({table})")]
        out[table] = raw(path, f"SELECT {', '.join(cols)} FROM {table} ORDER BY id")
    return out


def dump(path: Path) -> str:
    db = sqlite3.connect(f"{path.resolve().as_uri()}?mode=ro", uri=True)
    try:
        return "\n".join(db.iterdump())
    finally:
        db.close()


def schema(path: Path) -> set[tuple[object, ...]]:
    return set(raw(path, "SELECT type, name, tbl_name, sql FROM sqlite_master"))


def recalled(path: Path, readonly: bool = True) -> dict[tuple[str, str], tuple[object, ...]]:
    with SemanticMemory(path, readonly=readonly) as mem:
        out: dict[tuple[str, str], tuple[object, ...]] = {}
        for (name, attrs) in CHAINS:
            got = mem.recall(name, attrs)
            out[name, attrs] = (got.situation, got.attributes, got.fitness, got.motifs,
                                got.trajectory)
        return out


def test_the_fixture_is_a_version_1_database() -> None:
    assert raw(FIXTURE, "PRAGMA user_version") == [(1,)]
    assert {r[0] for r in raw(FIXTURE, "SELECT name FROM sqlite_master WHERE type = 'table'")
            } == set(V1_TABLES)
    assert "descriptor_json" not in {r[1] for r in raw(FIXTURE, "PRAGMA table_info(situations)")}
    assert raw(FIXTURE, "SELECT id, name FROM situations ORDER BY id") == [
        (1, "parry-riposte"), (3, "feint"), (4, "lunge")]
    assert len(raw(FIXTURE, "SELECT * FROM motifs")) == 12
    assert SCHEMA_VERSION == 3


def test_a_read_only_open_reads_version_1_as_it_is(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    before = digest(path)
    got = recalled(path)
    assert {k: v[2] for k, v in got.items()} == CHAINS
    with SemanticMemory(path, readonly=True) as mem:
        assert mem.schema_version == 1 and mem.migrated is None
        assert [s["name"] for s in mem.situations()] == ["parry-riposte", "feint", "lunge"]
        assert mem.descriptors() == []
    assert digest(path) == before
    assert sorted(p.name for p in tmp_path.iterdir() if ".bak" in p.name) == []


def test_the_first_write_backs_up_and_migrates_keeping_every_row(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    rows, chains = v1_rows(path), recalled(path)
    with SemanticMemory(path) as mem:
        assert mem.migrated is not None
        assert (mem.migrated.from_version, mem.migrated.to_version) == (1, SCHEMA_VERSION)
        assert mem.migrated.backup == tmp_path / "m.db.v1.bak"
        assert "\n" not in str(mem.migrated) and str(path) in str(mem.migrated)
        assert mem.schema_version == SCHEMA_VERSION and mem.journal_mode == "wal"
    assert raw(path, "PRAGMA user_version") == [(SCHEMA_VERSION,)]
    assert v1_rows(path) == rows
    assert raw(path, "SELECT COUNT(*) FROM situations WHERE descriptor_json IS NULL") == [(3,)]
    assert recalled(path) == chains
    assert recalled(path, readonly=False) == chains
    # the backup: a whole, self-contained version-1 database with every row of the original
    bak = tmp_path / "m.db.v1.bak"
    assert raw(bak, "PRAGMA user_version") == [(1,)]
    assert raw(bak, "PRAGMA quick_check") == [("ok",)]
    assert raw(bak, "PRAGMA journal_mode") == [("delete",)]
    assert v1_rows(bak) == rows and schema(bak) == schema(FIXTURE)
    assert recalled(bak) == chains
    assert not [p for p in tmp_path.iterdir() if ".tmp" in p.name]


def test_a_migrated_database_has_a_new_databases_schema(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    SemanticMemory(path).close()
    new = tmp_path / "new.db"
    with SemanticMemory(new) as mem:
        assert mem.migrated is None  # a new database is not a migration: no backup
    assert schema(path) == schema(new)
    assert any(r[1] == "situations_described" for r in schema(path))
    assert not (tmp_path / "new.db.v1.bak").exists()


def test_a_second_open_does_nothing(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    SemanticMemory(path).close()
    before, bak = digest(path), digest(tmp_path / "m.db.v1.bak")
    for readonly in (False, True, False):
        with SemanticMemory(path, readonly=readonly) as mem:
            assert mem.migrated is None and mem.schema_version == SCHEMA_VERSION
    assert digest(path) == before and digest(tmp_path / "m.db.v1.bak") == bak
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.db", "m.db.v1.bak"]


def test_after_migrating_it_learns_and_keeps_descriptors(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    with SemanticMemory(path) as mem:
        record = situation("riposte")
        record.descriptor = [0.5, -1.25, 3.0]
        sid = mem.learn(record)
        assert mem.descriptors() == [(sid, "riposte", [0.5, -1.25, 3.0])]
        assert mem.recall("lunge", "IL").fitness == 0.9
        for bad in ([], [1.0, float("nan")], [float("inf")]):
            record.descriptor = bad
            with pytest.raises(ValueError, match="descriptor: must be a non-empty vector"):
                mem.learn(record)
        assert mem.descriptors() == [(sid, "riposte", [0.5, -1.25, 3.0])]  # refused: unchanged


def _failing(db: sqlite3.Connection) -> None:
    # writes first, then fails: the rollback must undo this and the step before
    db.execute("DELETE FROM motifs")
    db.execute("CREATE TABLE half_done (x INTEGER)")
    raise sqlite3.OperationalError("disk I/O error (simulated)")


def test_a_failing_step_rolls_everything_back_with_one_message(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = v1_copy(tmp_path)
    before, chains = dump(path), recalled(path)
    new = SCHEMA_VERSION + 1
    monkeypatch.setattr(memory, "MIGRATIONS",
                        (*memory.MIGRATIONS, Migration(new, "a step that fails", _failing, True)))
    monkeypatch.setattr(memory, "SCHEMA_VERSION", new)
    with pytest.raises(MemoryDatabaseError) as err:
        SemanticMemory(path)
    msg = str(err.value)
    assert msg.startswith(f"{path}: migrating the schema from version {new - 1} to {new} "
                          "failed (OperationalError: disk I/O error (simulated)); rolled back, "
                          "the database is unchanged at version 1"), msg
    assert "\n" not in msg and "m.db.v1.bak" in msg
    assert dump(path) == before  # the steps before too are undone: one transaction
    assert raw(path, "PRAGMA user_version") == [(1,)]
    assert recalled(path) == chains
    first_bak = digest(tmp_path / "m.db.v1.bak")
    monkeypatch.undo()
    # the next try succeeds, and its backup does not overwrite the first one
    with SemanticMemory(path) as mem:
        assert mem.migrated is not None and mem.migrated.backup == tmp_path / "m.db.v1-2.bak"
    assert digest(tmp_path / "m.db.v1.bak") == first_bak
    assert dump(tmp_path / "m.db.v1-2.bak") == dump(tmp_path / "m.db.v1.bak")
    assert recalled(path) == chains


KILLED = textwrap.dedent("""
    import os, sys
    import brain.memory as memory

    def crash(db):
        db.execute("DELETE FROM chains")
        os._exit(9)  # killed mid-migration, the transaction open

    new = memory.SCHEMA_VERSION + 1
    memory.MIGRATIONS = (*memory.MIGRATIONS, memory.Migration(new, "crash", crash, True))
    memory.SCHEMA_VERSION = new
    memory.SemanticMemory(sys.argv[1])
""")


def test_a_process_killed_mid_migration_leaves_the_original(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    before = dump(path)
    repo = Path(__file__).resolve().parents[2]
    proc = subprocess.run([sys.executable, "-c", KILLED, str(path)], cwd=repo, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(repo)}, capture_output=True)
    assert proc.returncode == 9, proc.stderr
    assert dump(path) == before and raw(path, "PRAGMA user_version") == [(1,)]
    with SemanticMemory(path) as mem:  # and the real migration then runs
        assert mem.migrated is not None and mem.schema_version == SCHEMA_VERSION
    assert v1_rows(path) == v1_rows(FIXTURE)


def test_a_read_only_open_refuses_a_schema_it_cannot_read(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = v1_copy(tmp_path)
    before = digest(path)
    new = SCHEMA_VERSION + 1
    monkeypatch.setattr(memory, "MIGRATIONS", (*memory.MIGRATIONS, Migration(
        new, "chains re-encoded", lambda db: None, read_compatible=False)))
    monkeypatch.setattr(memory, "SCHEMA_VERSION", new)
    with pytest.raises(MemoryDatabaseError) as err:
        SemanticMemory(path, readonly=True)
    assert str(err.value) == (
        f"{path}: schema version 1 needs upgrading to {new} before it can be read (chains "
        "re-encoded); open it once for writing (e.g. brain memory learn), which upgrades it "
        "and keeps a backup as m.db.v1.bak")
    assert digest(path) == before and not (tmp_path / "m.db.v1.bak").exists()
    with SemanticMemory(path) as mem:
        assert mem.migrated is not None and mem.schema_version == new
    with SemanticMemory(path, readonly=True) as mem:
        assert mem.recall("feint", "V").fitness == 0.5


def test_the_migration_steps_are_numbered_in_order() -> None:
    assert [m.to_version for m in memory.MIGRATIONS] == list(range(2, SCHEMA_VERSION + 1))


def _open(path: str, barrier: multiprocessing.synchronize.Barrier,
          results: multiprocessing.Queue[str]) -> None:
    barrier.wait()
    try:
        with SemanticMemory(path) as mem:
            results.put(f"ok {mem.schema_version} {mem.migrated is not None}")
    except Exception as err:  # noqa: BLE001 - reported to the test
        results.put(f"{type(err).__name__}: {err}")


def test_processes_upgrading_one_database_at_once_migrate_it_once(tmp_path: Path) -> None:
    path = v1_copy(tmp_path)
    ctx = multiprocessing.get_context("fork")
    n = 3
    barrier, results = ctx.Barrier(n), ctx.Queue()
    procs = [ctx.Process(target=_open, args=(str(path), barrier, results)) for _ in range(n)]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=60)
    got = sorted(results.get(timeout=5) for _ in range(n))
    v = SCHEMA_VERSION
    assert got == [f"ok {v} False"] * (n - 1) + [f"ok {v} True"], got
    assert sorted(p.name for p in tmp_path.iterdir() if ".bak" in p.name) == ["m.db.v1.bak"]
    assert v1_rows(path) == v1_rows(FIXTURE)


def test_the_command_line_reports_a_migration_in_one_line(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    # the planning itself is tested elsewhere: here a quick record stands for it
    monkeypatch.setattr(brain.learning, "learn_situation",
                        lambda scenario, *a, **k: situation(scenario.name))
    path = v1_copy(tmp_path)
    args = ["memory", "learn", str(SCENARIO), "--db", str(path)]
    assert brain_main(args) == 0
    out, err = capsys.readouterr()
    assert err == (f"brain: {path}: upgraded the memory's schema from version 1 to "
                   f"{SCHEMA_VERSION} (backup of version 1: {tmp_path / 'm.db.v1.bak'})\n")
    assert out.startswith("learned    parry-riposte") and out.count("\n") == 1, out
    assert brain_main(args) == 0  # the second time: nothing to report
    out2, err2 = capsys.readouterr()
    assert err2 == "" and out2.startswith("learned    parry-riposte")


# ------------------------------------------------------------------ version 2 -> 3

V2_FIXTURE = Path(__file__).resolve().parent / "data" / "memory-v2.db"
V2_DESCRIPTORS = [(1, "arc/00000", [0.5, -1.25, 3.0, 1e-300, -0.1]),
                  (3, "arc/00001 @live0.250", [0.1, 0.2, 0.30000000000000004, 123456.789, -7.0])]
"""``tests/brain/data/memory-v2.db`` was written by the version-2 code (commit fad4084,
``brain/memory.py`` at schema version 2) with this script, run from the repository root as
``PYTHONPATH=. python3 make_v2.py tests/brain/data/memory-v2.db`` (36 KiB)::

    import sys
    from brain.memory import (SCHEMA_VERSION, ChainRecord, MapRecord, MotifRecord,
                              SemanticMemory, SituationRecord)

    assert SCHEMA_VERSION == 2


    def record(name, descriptor):
        return SituationRecord(
            name=name, scenario={"name": name, "horizon_s": 1.0}, settings={"r": 8, "k": 6},
            maps=[MapRecord("M1", (3, 3, 3), 0.0, {"reached": 10})],
            motifs=[MotifRecord("defence", (1, 2, 3), 0.3, 0.9, 0.4, 0.5, "IV", 4)],
            chains=[ChainRecord("I", 1.1, [{"kind": "defence", "cell": [1, 2, 3],
                                            "time_s": 0.31},
                                           {"kind": "attack", "cell": [4, 5, 6],
                                            "time_s": 0.62}],
                                {"t_s": [0.0, 0.5],
                                 "joints_rad": [[0.0, 2.0, 0.5], [0.1, 2.1, 0.4]]})],
            descriptor=descriptor)


    with SemanticMemory(sys.argv[1]) as mem:
        mem.learn(record("arc/00000", [0.5, -1.25, 3.0, 1e-300, -0.1]))
        mem.learn(record("bare", None))
        mem.learn(record("arc/00001 @live0.250",
                         [0.1, 0.2, 0.30000000000000004, 123456.789, -7.0]))

Its descriptors: ``V2_DESCRIPTORS`` (situation 2 has none)."""


def test_version_2_is_read_as_it_is_then_upgraded_with_binary_descriptors(
        tmp_path: Path) -> None:
    """The descriptors of a version-2 file (JSON) read the same before its upgrade (read-only,
    from the JSON), after it (from the binary copy the step wrote), and in a new database:
    exactly, as lists and as recall's table."""
    path = tmp_path / "m.db"
    shutil.copyfile(V2_FIXTURE, path)
    assert raw(path, "PRAGMA user_version") == [(2,)]
    table = ([n for _, n, _ in V2_DESCRIPTORS], [d for _, _, d in V2_DESCRIPTORS])
    before = digest(path)
    with SemanticMemory(path, readonly=True) as mem:
        assert mem.schema_version == 2 and mem.descriptors() == V2_DESCRIPTORS
        names, got = mem.descriptor_table()
        assert (names, got.tolist()) == table
    assert digest(path) == before
    with SemanticMemory(path) as mem:
        assert mem.migrated is not None and (mem.migrated.from_version,
                                             mem.migrated.to_version) == (2, SCHEMA_VERSION)
        assert mem.descriptors() == V2_DESCRIPTORS
        names, got = mem.descriptor_table()
        assert (names, got.tolist()) == table and got.dtype == np.float64
        assert mem.recall("arc/00001 @live0.250", "I").fitness == 1.1
    blobs = raw(path, "SELECT id, descriptor_f64 FROM situations ORDER BY id")
    assert [i for i, b in blobs if b is None] == [2]
    assert [np.frombuffer(b, "<f8").tolist() for _, b in blobs if b is not None] == table[1]
    assert raw(tmp_path / "m.db.v2.bak", "PRAGMA user_version") == [(2,)]
    new = tmp_path / "new.db"
    with SemanticMemory(new) as mem:
        for _, name, d in V2_DESCRIPTORS:
            record = situation(name)
            record.descriptor = d
            mem.learn(record)
        assert [(n, d) for _, n, d in mem.descriptors()] == [(n, d) for _, n, d in
                                                             V2_DESCRIPTORS]
    assert schema(path) == schema(new)


def test_descriptors_of_different_lengths_are_refused_as_a_table(tmp_path: Path) -> None:
    with SemanticMemory(tmp_path / "m.db") as mem:
        for name, d in (("a", [1.0, 2.0]), ("b", [1.0, 2.0, 3.0])):
            record = situation(name)
            record.descriptor = d
            mem.learn(record)
        assert [d for _, _, d in mem.descriptors()] == [[1.0, 2.0], [1.0, 2.0, 3.0]]
        with pytest.raises(MemoryDatabaseError, match=r"differ in length \(\[2, 3\] entries"):
            mem.descriptor_table()

