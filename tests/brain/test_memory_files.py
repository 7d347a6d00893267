"""The semantic memory and bad files (issue 18, item 10): each is one message (the library's
:class:`MemoryDatabaseError`, the command line's ``brain: error: ...`` and status 2), never a
traceback; a foreign SQLite file is refused untouched (no schema added, no WAL); reads open
the file read-only; processes creating one database at once all succeed."""

from __future__ import annotations

import hashlib
import multiprocessing
import os
import sqlite3
from pathlib import Path

import pytest

from brain.cli import main as brain_main
from brain.memory import SCHEMA_VERSION, MemoryDatabaseError, SemanticMemory
from tests.brain.test_memory import situation

SCENARIO = Path(__file__).resolve().parents[2] / "config" / "scenarios" / "parry-riposte.yaml"


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def learned(path: Path) -> Path:
    with SemanticMemory(path) as mem:
        mem.learn(situation("parry-riposte"))
    return path


def foreign(path: Path) -> Path:
    """Another program's SQLite file (rollback journal, user_version 0, its own table)."""
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE invoices (id INTEGER PRIMARY KEY, total REAL)")
        db.execute("INSERT INTO invoices (total) VALUES (12.5)")
    db.close()
    return path


def newer(path: Path) -> Path:
    learned(path)
    with sqlite3.connect(path) as db:
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    db.close()
    return path


def random_bytes(path: Path) -> Path:
    path.write_bytes(os.urandom(8192))
    return path


def truncated(path: Path) -> Path:
    learned(path)
    _checkpoint(path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2 + 100])
    return path


def header_only(path: Path) -> Path:
    path.write_bytes(b"SQLite format 3\x00" + b"\x00" * 40)
    return path


def corrupted(path: Path) -> Path:
    """A database whose table pages (not the header) are overwritten with junk."""
    with SemanticMemory(path) as mem:
        for i in range(30):
            mem.learn(situation(f"s{i}", n_motifs=50))
    _checkpoint(path)
    data = bytearray(path.read_bytes())
    page = int.from_bytes(data[16:18], "big")
    for k in range(2, len(data) // page, 2):
        data[k * page + 8: k * page + 200] = os.urandom(192)
    path.write_bytes(bytes(data))
    return path


def _checkpoint(path: Path) -> None:
    """Fold the WAL into the main file, and go back to a plain journal, so that what the
    test damages is what SQLite reads."""
    db = sqlite3.connect(path)
    db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    db.execute("PRAGMA journal_mode = DELETE")
    db.close()


BAD = {
    "random": (random_bytes, "not an SQLite file"),
    "truncated": (truncated, "damaged"),
    "header only": (header_only, "not a semantic-memory database"),
    "newer version": (newer, "newer than this program's"),
    "corrupted pages": (corrupted, "damaged"),
    "foreign sqlite": (foreign, "another program"),
}


@pytest.mark.parametrize("kind", BAD, ids=list(BAD))
@pytest.mark.parametrize("readonly", [True, False], ids=["read", "write"])
def test_each_bad_file_is_one_message_and_stays_untouched(tmp_path: Path, kind: str,
                                                          readonly: bool) -> None:
    make, words = BAD[kind]
    path = make(tmp_path / "m.db")
    before = digest(path)
    with pytest.raises(MemoryDatabaseError, match=words) as err:
        SemanticMemory(path, readonly=readonly)
    assert str(path) in str(err.value) and "\n" not in str(err.value)
    assert digest(path) == before


def test_a_foreign_sqlite_file_keeps_its_journal_and_gets_no_schema(tmp_path: Path) -> None:
    path = foreign(tmp_path / "theirs.db")
    for readonly in (True, False):
        with pytest.raises(MemoryDatabaseError, match="left untouched"):
            SemanticMemory(path, readonly=readonly)
    db = sqlite3.connect(path)
    assert db.execute("PRAGMA journal_mode").fetchone()[0] == "delete"
    assert db.execute("PRAGMA user_version").fetchone()[0] == 0
    assert [r[0] for r in db.execute("SELECT name FROM sqlite_master")] == ["invoices"]
    db.close()


def test_reads_open_read_only_and_create_nothing(tmp_path: Path) -> None:
    missing = tmp_path / "sub" / "none.db"
    with SemanticMemory(missing, readonly=True) as mem:
        assert mem.situations() == []
        with pytest.raises(LookupError, match="has not been learned"):
            mem.recall("parry-riposte", "IV")
    assert not missing.parent.exists()
    path = learned(tmp_path / "m.db")
    with SemanticMemory(path, readonly=True) as mem:
        assert mem.recall("parry-riposte", "IV").fitness == 1.4
        with pytest.raises(sqlite3.OperationalError, match="readonly"):
            mem.learn(situation("other"))


def test_a_directory_and_an_unwritable_path_are_one_message(tmp_path: Path) -> None:
    with pytest.raises(MemoryDatabaseError, match="is a directory"):
        SemanticMemory(tmp_path)
    with pytest.raises(MemoryDatabaseError, match="is a directory"):
        SemanticMemory(tmp_path, readonly=True)
    a_file = tmp_path / "plain.txt"
    a_file.write_text("x")
    with pytest.raises(MemoryDatabaseError, match="cannot create its folder"):
        SemanticMemory(a_file / "m.db")
    if os.geteuid() != 0:  # root writes anywhere
        locked = tmp_path / "locked"
        locked.mkdir()
        locked.chmod(0o500)
        try:
            with pytest.raises(MemoryDatabaseError, match="cannot"):
                SemanticMemory(locked / "m.db")
        finally:
            locked.chmod(0o700)


def _create(path: str, barrier: multiprocessing.synchronize.Barrier,
            results: multiprocessing.Queue[str]) -> None:
    barrier.wait()
    try:
        with SemanticMemory(path) as mem:
            results.put(f"ok {mem.schema_version}")
    except Exception as err:  # noqa: BLE001 - reported to the test
        results.put(f"{type(err).__name__}: {err}")


def test_processes_creating_one_database_at_once_all_succeed(tmp_path: Path) -> None:
    ctx = multiprocessing.get_context("fork")
    # (6 processes, 10 files: before the WAL switch retried, about one file in 15 failed)
    n = 6
    for trial in range(10):
        path = tmp_path / f"race{trial}.db"
        barrier, results = ctx.Barrier(n), ctx.Queue()
        procs = [ctx.Process(target=_create, args=(str(path), barrier, results))
                 for _ in range(n)]
        for p in procs:
            p.start()
        for p in procs:
            p.join(timeout=60)
        got = sorted(results.get(timeout=5) for _ in range(n))
        assert got == [f"ok {SCHEMA_VERSION}"] * n, got
        with SemanticMemory(path) as mem:
            assert mem.situations() == []


CLI_CASES = ["random", "truncated", "newer version", "corrupted pages", "foreign sqlite",
             "directory", "unwritable"]


@pytest.mark.parametrize("kind", CLI_CASES)
@pytest.mark.parametrize("action", ["recall", "learn"])
def test_the_command_line_prints_one_message_and_exits_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], kind: str, action: str) -> None:
    if kind == "directory":
        path = tmp_path
    elif kind == "unwritable":
        (tmp_path / "plain.txt").write_text("x")
        path = tmp_path / "plain.txt" / "m.db"
    else:
        path = BAD[kind][0](tmp_path / "m.db")
    args = (["memory", "recall", "parry-riposte", "--attributes", "IV"] if action == "recall"
            else ["memory", "learn", str(SCENARIO)])
    if kind == "unwritable" and action == "recall":
        # nothing there: an empty memory (a read creates nothing), so "not learned"
        assert brain_main([*args, "--db", str(path)]) == 1
        assert "has not been learned" in capsys.readouterr().err
        return
    assert brain_main([*args, "--db", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"brain: error: {path}: ") and err.count("\n") == 1, err
