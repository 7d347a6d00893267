"""Semantic memory: learned situations, their maps and motifs, in SQLite (section 3.3.2).

What the brain learns about a situation is stored as plain records: the situation (its name and
the scenario, canonical JSON, with its hash), a summary of each map, every motif of D1 with its
fitness and attributes, and for each combination of attributes the best chain with its joined
trajectory, ready to execute. Recall asks for "an imminent and versatile parry for this
situation" (``attributes="IV"``) and gets that chain back.

The database is an embedded SQLite file: WAL journal (a reader in another process does not
block a writer), a versioned schema (``PRAGMA user_version``), and one transaction per learned
situation, so that a process killed mid-learn leaves every committed situation intact and no
half-written one. A file is checked before anything is written to it: a directory, random or
truncated bytes, a damaged database, another program's SQLite file and a newer schema are each
refused with one message (:class:`MemoryDatabaseError`), the file untouched. Reads open it
read-only (``SemanticMemory(path, readonly=True)``); processes creating one database at once
create its schema once.

The schema is migrated: version 1 is :data:`_SCHEMA_V1`, and :data:`MIGRATIONS` lists the steps
from each version to the next, in order. A database of an older version is upgraded when it is
first opened for writing: under the write lock, the file is first copied with SQLite's backup
API to ``FILE.vN.bak`` (never over an existing backup: ``FILE.vN-2.bak``, ... then), and every
step then runs in ONE transaction with the new ``user_version``, so that a step that fails (or a
process killed mid-migration) leaves the database as it was. A read-only open never migrates:
it reads an older database as it is when every step since is marked ``read_compatible`` (the
step only adds what a reader can do without), and otherwise refuses it with one message saying
it needs upgrading. A new database is created as version 1 and taken through every step, so a
new database and a migrated one have the same schema.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import random
import sqlite3
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

_SCHEMA_V1 = """
CREATE TABLE situations (
    id INTEGER PRIMARY KEY,
    name TEXT NOT NULL,
    scenario_hash TEXT NOT NULL UNIQUE,
    scenario_json TEXT NOT NULL,
    learned_at REAL NOT NULL,
    settings_json TEXT NOT NULL
);
CREATE TABLE maps (
    id INTEGER PRIMARY KEY,
    situation_id INTEGER NOT NULL REFERENCES situations(id) ON DELETE CASCADE,
    role TEXT NOT NULL,              -- "M1", or "M2" for a second-order map
    start_cell TEXT NOT NULL,        -- JSON [a, b, k]
    t0_s REAL NOT NULL,
    summary_json TEXT NOT NULL
);
CREATE TABLE motifs (
    id INTEGER PRIMARY KEY,
    situation_id INTEGER NOT NULL REFERENCES situations(id) ON DELETE CASCADE,
    kind TEXT NOT NULL,              -- "defence" (a parry of D1)
    cell TEXT NOT NULL,              -- JSON [a, b, k]
    time_s REAL NOT NULL,            -- G_λ0(λ1)
    imminence REAL NOT NULL,
    lethality REAL NOT NULL,
    versatility REAL NOT NULL,
    attributes TEXT NOT NULL,        -- "", "I", "IV", ...
    n_attacks INTEGER NOT NULL
);
CREATE INDEX motifs_by_situation ON motifs(situation_id, attributes);
CREATE TABLE chains (
    id INTEGER PRIMARY KEY,
    situation_id INTEGER NOT NULL REFERENCES situations(id) ON DELETE CASCADE,
    attributes TEXT NOT NULL,        -- the query this chain answers best, e.g. "IV"
    fitness REAL NOT NULL,
    motifs_json TEXT NOT NULL,       -- [{kind, cell, time_s, ...}, ...]
    trajectory_json TEXT NOT NULL,   -- {t_s: [...], joints_rad: [[...], ...], ...}
    UNIQUE (situation_id, attributes)
);
"""


def _statements(script: str) -> list[str]:
    """The statements of a schema script (ours: no trigger, no ';' inside a string). Run one by
    one, as ``executescript`` would commit the transaction they belong to."""
    return [s for s in script.split(";") if s.strip()]


@dataclass(frozen=True)
class Migration:
    """One step of the schema, from version ``to_version - 1`` to ``to_version``.

    ``apply`` runs inside the migration's transaction (it must not commit); ``read_compatible``
    says that this program can read a database that has not had this step, as it is (the step
    only adds a column, a table or an index that the reading code does without), so a
    read-only open need not refuse it."""

    to_version: int
    description: str
    apply: Callable[[sqlite3.Connection], None]
    read_compatible: bool


def _to_v2(db: sqlite3.Connection) -> None:
    # The situation's descriptor, for recall by similarity (issue 20): a JSON array of numbers
    # that places the situation in a space where near situations have near chains. Nullable:
    # the situations learned before have none (the learner that computes one can fill them in
    # later); the partial index lists the described situations without reading the others.
    for statement in _statements("""
        ALTER TABLE situations ADD COLUMN descriptor_json TEXT;
        CREATE INDEX situations_described ON situations(id) WHERE descriptor_json IS NOT NULL
    """):
        db.execute(statement)


def _to_v3(db: sqlite3.Connection) -> None:
    # The descriptor again as little-endian 8-byte floats, the copy recall reads: parsing
    # the JSON of 10^5 descriptors took ~2 s (bench_memory), the blobs are one buffer.
    # descriptor_json stays the record, readable by any tool; both are written together.
    db.execute("ALTER TABLE situations ADD COLUMN descriptor_f64 BLOB")
    rows = db.execute("SELECT id, descriptor_json FROM situations "
                      "WHERE descriptor_json IS NOT NULL").fetchall()
    db.executemany("UPDATE situations SET descriptor_f64 = ? WHERE id = ?",
                   [(_descriptor_blob(json.loads(d)), i) for i, d in rows])


MIGRATIONS: Sequence[Migration] = (
    Migration(2, "situation descriptors (situations.descriptor_json, nullable, and an index)",
              _to_v2, read_compatible=True),
    Migration(3, "descriptors as binary floats too (situations.descriptor_f64)", _to_v3,
              read_compatible=True),
)
# the version this program writes: 1, then one per step
SCHEMA_VERSION = 1 + len(MIGRATIONS)


@dataclass(frozen=True)
class Migrated:
    """What opening a database for writing did to its schema (``SemanticMemory.migrated``)."""

    path: Path
    from_version: int
    to_version: int
    backup: Path

    def __str__(self) -> str:
        return (f"{self.path}: upgraded the memory's schema from version {self.from_version} "
                f"to {self.to_version} (backup of version {self.from_version}: {self.backup})")


def canonical_attributes(text: str) -> str:
    """``"vi"`` → ``"IV"``; raises ValueError on letters other than I, L, V."""
    letters = set(text.upper())
    unknown = letters - set("ILV")
    if unknown:
        raise ValueError(f"attributes: {''.join(sorted(unknown))!r} is not one of I "
                         "(imminence), L (lethality), V (versatility)")
    return "".join(c for c in "ILV" if c in letters)


def scenario_hash(scenario_json: dict[str, Any]) -> str:
    """SHA-256 of the scenario's canonical JSON: the same situation, the same hash."""
    text = json.dumps(scenario_json, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class MotifRecord:
    kind: str
    cell: tuple[int, int, int]
    time_s: float
    imminence: float
    lethality: float
    versatility: float
    attributes: str
    n_attacks: int


@dataclass
class MapRecord:
    role: str
    start_cell: tuple[int, int, int]
    t0_s: float
    summary: dict[str, Any]


@dataclass
class ChainRecord:
    attributes: str
    fitness: float
    motifs: list[dict[str, Any]]
    trajectory: dict[str, Any]


@dataclass
class SituationRecord:
    """``descriptor``: the situation's place among situations for recall by similarity, a
    vector of finite numbers (its meaning is the learner's; schema version 2), or None."""

    name: str
    scenario: dict[str, Any]
    settings: dict[str, Any] = field(default_factory=dict)
    maps: list[MapRecord] = field(default_factory=list)
    motifs: list[MotifRecord] = field(default_factory=list)
    chains: list[ChainRecord] = field(default_factory=list)
    descriptor: list[float] | None = None


def _descriptor_json(descriptor: Sequence[float] | None) -> str | None:
    if descriptor is None:
        return None
    values = [float(x) for x in descriptor]
    if not values or not all(math.isfinite(x) for x in values):
        raise ValueError("descriptor: must be a non-empty vector of finite numbers, "
                         f"got {list(descriptor)!r}")
    return json.dumps(values)


def _descriptor_blob(values: Sequence[float]) -> bytes:
    """A descriptor as ``situations.descriptor_f64`` holds it: little-endian 8-byte floats,
    the same numbers as its JSON exactly (JSON round-trips a float's repr)."""
    return np.asarray(values, dtype="<f8").tobytes()


@dataclass
class Recalled:
    """A chain recalled from memory, ready to execute."""

    situation: str
    attributes: str
    fitness: float
    motifs: list[dict[str, Any]]
    trajectory: dict[str, Any]


class MemoryDatabaseError(ValueError):
    """A database that cannot be used: a directory, an unreadable or unwritable path, not an
    SQLite file (random bytes, truncated), a damaged one, another program's SQLite file, a
    newer schema. The message names the path and says which; the command line prints it
    (``brain: error: ...``, status 2)."""


# the first 16 bytes of every SQLite 3 database file
SQLITE_HEADER = b"SQLite format 3\x00"
_TABLES = ("situations", "maps", "motifs", "chains")


class SemanticMemory:
    """The semantic memory in one SQLite file. Use as a context manager.

    ``readonly=True`` (recall, listing) opens the file read-only and never creates, migrates
    or switches it to WAL: a file that does not exist is an empty memory, an older schema is
    read as it is (or refused, when a step since is not ``read_compatible``). Otherwise the
    file is created if need be, with its schema, in one transaction that any number of
    processes may race for, and an older schema is backed up and migrated (``migrated`` then
    says so; it is None when nothing was migrated). Either way a file that exists is checked
    before anything is written to it (:meth:`_inspect`): a foreign or damaged file is refused
    untouched.

    Raises:
        MemoryDatabaseError: the path cannot be used; the message says why.
    """

    def __init__(self, path: str | Path, readonly: bool = False) -> None:
        self.path = Path(path)
        self.readonly = readonly
        self.migrated: Migrated | None = None
        version = self._inspect()
        if readonly:
            if version:
                stale = [m for m in MIGRATIONS if m.to_version > version
                         and not m.read_compatible]
                if stale:
                    raise MemoryDatabaseError(
                        f"{self.path}: schema version {version} needs upgrading to "
                        f"{SCHEMA_VERSION} before it can be read ({stale[0].description}); "
                        "open it once for writing (e.g. brain memory learn), which upgrades "
                        f"it and keeps a backup as {self.path.name}.v{version}.bak")
                self._db = self._connect_ro()
            else:
                # no file, or no schema yet: an empty memory, and nothing written to the path
                self._db = sqlite3.connect(":memory:", isolation_level=None)
                self._db.execute("BEGIN")
                self._build(self._db)
                self._db.execute("COMMIT")
            self.journal_mode = str(self._db.execute("PRAGMA journal_mode").fetchone()[0])
            return
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as err:
            raise MemoryDatabaseError(f"{self.path}: cannot create its folder: "
                                      f"{err.strerror or err}") from None
        try:
            self._db = sqlite3.connect(self.path, timeout=30.0, isolation_level=None)
        except sqlite3.Error as err:
            raise MemoryDatabaseError(f"{self.path}: cannot open for writing: {err}") from None
        try:
            self._db.execute("PRAGMA foreign_keys = ON")
            self._create_or_migrate()
            self.journal_mode = self._switch_to_wal()
            self._db.execute("PRAGMA synchronous = NORMAL")
        except sqlite3.Error as err:
            self._db.close()
            raise MemoryDatabaseError(f"{self.path}: cannot write: {err}") from None
        except MemoryDatabaseError:
            self._db.close()
            raise

    # ---------------------------------------------------------------------- opening, checks

    def _switch_to_wal(self, patience_s: float = 30.0) -> str:
        """Put the database in write-ahead-log mode; the mode it is in after.

        SQLite answers "database is locked" to ``PRAGMA journal_mode = WAL`` at once, without
        calling the busy handler, while another process holds a lock on the file (as several
        processes opening one new database at once do): so this retries, with a short
        random pause, for up to ``patience_s``, as the connection's own timeout would."""
        deadline = time.monotonic() + patience_s
        while True:
            try:
                return str(self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0])
            except sqlite3.OperationalError as err:
                if "locked" not in str(err) or time.monotonic() > deadline:
                    raise
            time.sleep(random.uniform(0.005, 0.05))

    def _connect_ro(self) -> sqlite3.Connection:
        try:
            return sqlite3.connect(f"{self.path.resolve().as_uri()}?mode=ro", uri=True,
                                   timeout=30.0, isolation_level=None)
        except sqlite3.Error as err:
            raise MemoryDatabaseError(f"{self.path}: cannot open: {err}") from None

    def _inspect(self) -> int | None:
        """Check the file without changing it: its schema version (0: an SQLite file with no
        table yet, as another process has just created it), None when there is no file or
        an empty one. Refuses what is not a semantic memory this program can read."""
        p = self.path
        if p.is_dir():
            raise MemoryDatabaseError(f"{p}: is a directory, not a semantic-memory database")
        try:
            with p.open("rb") as f:
                head = f.read(len(SQLITE_HEADER))
        except (FileNotFoundError, NotADirectoryError):
            return None  # nothing there (a write says why it cannot create it)
        except OSError as err:
            raise MemoryDatabaseError(f"{p}: cannot read: {err.strerror or err}") from None
        if not head:
            return None  # created by a process that has not written its schema yet
        if head != SQLITE_HEADER:
            raise MemoryDatabaseError(f"{p}: not a semantic-memory database (not an SQLite "
                                      "file: random or truncated content)")
        db = self._connect_ro()
        try:
            version = int(db.execute("PRAGMA user_version").fetchone()[0])
            tables = {r[0] for r in db.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()}
            problems = [r[0] for r in db.execute("PRAGMA quick_check").fetchall()]
        except sqlite3.DatabaseError as err:
            raise MemoryDatabaseError(f"{p}: not a semantic-memory database (a damaged or "
                                      f"truncated SQLite file: {err})") from None
        finally:
            db.close()
        if problems != ["ok"]:
            lines = [line.strip() for text in problems for line in str(text).splitlines()
                     if line.strip() and not line.startswith("***")]
            raise MemoryDatabaseError(f"{p}: a damaged semantic-memory database (SQLite's "
                                      f"check found {len(lines)} problems, the first: "
                                      f"{lines[0] if lines else problems[0]})")
        if version > SCHEMA_VERSION:
            raise MemoryDatabaseError(f"{p}: schema version {version} is newer than this "
                                      f"program's {SCHEMA_VERSION}")
        if version == 0 and tables:
            raise MemoryDatabaseError(
                f"{p}: not a semantic-memory database (an SQLite file of another program, "
                f"tables {', '.join(sorted(tables))}); left untouched")
        if version > 0 and not set(_TABLES) <= tables:
            raise MemoryDatabaseError(
                f"{p}: not a semantic-memory database (schema version {version} but tables "
                f"{', '.join(sorted(tables)) or 'none'}); left untouched")
        return version

    @staticmethod
    def _build(db: sqlite3.Connection) -> None:
        """The schema of a new database, inside the caller's transaction: version 1 and every
        step after it, so that it is the schema a migrated database has."""
        for statement in _statements(_SCHEMA_V1):
            db.execute(statement)
        for step in MIGRATIONS:
            step.apply(db)
        db.execute(f"PRAGMA user_version = {SCHEMA_VERSION}")

    def _create_or_migrate(self) -> None:
        """Create the schema unless it is there, or bring an older one up to date, in one
        immediate transaction: of processes opening one database at once, the first creates
        (or backs up and migrates) it and the others find it done."""
        with self._transaction():
            version = int(self._db.execute("PRAGMA user_version").fetchone()[0])
            tables = {r[0] for r in self._db.execute(
                "SELECT name FROM sqlite_master WHERE type = 'table'").fetchall()}
            if version > SCHEMA_VERSION:
                raise MemoryDatabaseError(f"{self.path}: schema version {version} is newer "
                                          f"than this program's {SCHEMA_VERSION}")
            if version == 0:
                if tables:
                    raise MemoryDatabaseError(
                        f"{self.path}: not a semantic-memory database (an SQLite file of "
                        f"another program, tables {', '.join(sorted(tables))}); left untouched")
                self._build(self._db)
            elif version < SCHEMA_VERSION:
                self.migrated = self._migrate(version)

    def _migrate(self, version: int) -> Migrated:
        """Back the database up, then run every step after ``version``, inside the open write
        transaction (the caller commits, or rolls everything back if anything here fails)."""
        backup = self._backup(version)
        at = version
        try:
            for step in MIGRATIONS:
                if step.to_version <= version:
                    continue
                step.apply(self._db)
                at = step.to_version
                self._db.execute(f"PRAGMA user_version = {at}")
        except Exception as err:  # noqa: BLE001 - any failure of a step is one message
            raise MemoryDatabaseError(
                f"{self.path}: migrating the schema from version {at} to {at + 1} failed "
                f"({type(err).__name__}: {err}); rolled back, the database is unchanged at "
                f"version {version} (backup: {backup})") from None
        return Migrated(self.path, version, SCHEMA_VERSION, backup)

    def _backup(self, version: int) -> Path:
        """Copy the database (as committed, the WAL included) to a new file
        ``FILE.vN.bak`` with SQLite's backup API, checked, never over an existing file:
        ``FILE.vN-2.bak``, ``-3``, ... when that name is taken."""
        tmp = self.path.with_name(f"{self.path.name}.v{version}.bak.tmp{os.getpid()}")
        try:
            tmp.unlink(missing_ok=True)
            # From a second, read-only connection: SQLite does not back up from a connection
            # inside a write transaction (busy forever). It reads what this one does, as this
            # one holds the write lock and has written nothing yet.
            source = self._connect_ro()
            dest = sqlite3.connect(tmp, isolation_level=None)
            try:
                source.backup(dest)
                # a single self-contained file, whatever the journal of the original
                dest.execute("PRAGMA journal_mode = DELETE")
                ok = dest.execute("PRAGMA quick_check").fetchone()[0]
                got = int(dest.execute("PRAGMA user_version").fetchone()[0])
            finally:
                dest.close()
                source.close()
            if ok != "ok" or got != version:
                raise sqlite3.DatabaseError(f"the copy does not check ({ok}, version {got})")
            for n in range(1, 1000):
                backup = self.path.with_name(
                    f"{self.path.name}.v{version}{'' if n == 1 else f'-{n}'}.bak")
                try:
                    os.link(tmp, backup)  # atomic, and fails rather than overwrite
                    return backup
                except FileExistsError:
                    continue
            raise OSError("999 backups already there")
        except (OSError, sqlite3.Error) as err:
            raise MemoryDatabaseError(
                f"{self.path}: cannot back up schema version {version} before upgrading it to "
                f"{SCHEMA_VERSION} ({err}); the database is unchanged") from None
        finally:
            tmp.unlink(missing_ok=True)

    @contextmanager
    def _transaction(self) -> Iterator[sqlite3.Connection]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> SemanticMemory:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def schema_version(self) -> int:
        return int(self._db.execute("PRAGMA user_version").fetchone()[0])

    def learn(self, record: SituationRecord) -> int:
        """Store one situation with everything learned about it, in one transaction.

        Learning the same scenario again replaces what was stored for it. Returns its id.
        """
        digest = scenario_hash(record.scenario)
        descriptor = _descriptor_json(record.descriptor)
        blob = None if descriptor is None else _descriptor_blob(json.loads(descriptor))
        with self._transaction() as db:
            db.execute("DELETE FROM situations WHERE scenario_hash = ?", (digest,))
            cur = db.execute(
                "INSERT INTO situations (name, scenario_hash, scenario_json, learned_at, "
                "settings_json, descriptor_json, descriptor_f64) VALUES (?, ?, ?, ?, ?, ?, ?)",
                (record.name, digest, json.dumps(record.scenario, sort_keys=True), time.time(),
                 json.dumps(record.settings, sort_keys=True), descriptor, blob),
            )
            sid = int(cur.lastrowid or 0)
            db.executemany(
                "INSERT INTO maps (situation_id, role, start_cell, t0_s, summary_json) "
                "VALUES (?, ?, ?, ?, ?)",
                [(sid, m.role, json.dumps(list(m.start_cell)), m.t0_s, json.dumps(m.summary))
                 for m in record.maps],
            )
            db.executemany(
                "INSERT INTO motifs (situation_id, kind, cell, time_s, imminence, lethality, "
                "versatility, attributes, n_attacks) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [(sid, m.kind, json.dumps(list(m.cell)), m.time_s, m.imminence, m.lethality,
                  m.versatility, m.attributes, m.n_attacks) for m in record.motifs],
            )
            db.executemany(
                "INSERT INTO chains (situation_id, attributes, fitness, motifs_json, "
                "trajectory_json) VALUES (?, ?, ?, ?, ?)",
                [(sid, canonical_attributes(c.attributes), c.fitness, json.dumps(c.motifs),
                  json.dumps(c.trajectory)) for c in record.chains],
            )
        return sid

    def situations(self) -> list[dict[str, Any]]:
        rows = self._db.execute(
            "SELECT s.id, s.name, s.scenario_hash, s.learned_at, "
            "(SELECT COUNT(*) FROM motifs m WHERE m.situation_id = s.id), "
            "(SELECT COUNT(*) FROM chains c WHERE c.situation_id = s.id) "
            "FROM situations s ORDER BY s.id").fetchall()
        return [dict(id=r[0], name=r[1], hash=r[2], learned_at=r[3], motifs=r[4], chains=r[5])
                for r in rows]

    def with_chain(self, attributes: str) -> set[str]:
        """The names of the situations that hold a chain for ``attributes``."""
        wanted = canonical_attributes(attributes)
        rows = self._db.execute(
            "SELECT s.name FROM situations s JOIN chains c ON c.situation_id = s.id "
            "WHERE c.attributes = ?", (wanted,)).fetchall()
        return {str(r[0]) for r in rows}

    def scenario_of(self, name: str) -> dict[str, Any]:
        """The scenario a situation was learned from, as JSON data.

        Raises:
            LookupError: no situation of that name."""
        row = self._db.execute("SELECT scenario_json FROM situations WHERE name = ?",
                               (name,)).fetchone()
        if row is None:
            raise LookupError(f"situation {name!r} has not been learned")
        return dict(json.loads(row[0]))

    def descriptors(self) -> list[tuple[int, str, list[float]]]:
        """``(id, name, descriptor)`` of every situation that has a descriptor, by id; none in
        a version-1 database read as it is (it has no descriptor column)."""
        rows, binary = self._descriptor_rows()
        return [(int(i), str(n), (np.frombuffer(v, dtype="<f8").tolist() if binary
                                  else json.loads(v))) for i, n, v in rows]

    def descriptor_table(self) -> tuple[list[str], NDArray[np.float64]]:
        """The names of the situations that have a descriptor and their descriptors as one
        ``(n, d)`` array, by id — what recall by similarity scans (``(0, 0)`` when none).

        Raises:
            MemoryDatabaseError: the descriptors do not all have the same length."""
        rows, binary = self._descriptor_rows()
        names = [str(r[1]) for r in rows]
        if not rows:
            return names, np.zeros((0, 0))
        if binary:
            sizes = {len(r[2]) // 8 for r in rows}
        else:
            values = [json.loads(r[2]) for r in rows]
            sizes = {len(v) for v in values}
        if len(sizes) > 1:
            raise MemoryDatabaseError(f"{self.path}: its descriptors differ in length "
                                      f"({sorted(sizes)} entries): learned by different "
                                      "programs")
        table = (np.frombuffer(b"".join(r[2] for r in rows), dtype="<f8")
                 .astype(np.float64).reshape(len(rows), sizes.pop()) if binary
                 else np.array(values, dtype=np.float64))
        return names, table

    def _descriptor_rows(self) -> tuple[list[tuple[int, str, Any]], bool]:
        """``(id, name, stored descriptor)`` by id, and whether it is the binary copy
        (version 3 on) or the JSON (a version-2 database read as it is)."""
        if self.schema_version < 2:
            return [], False
        binary = self.schema_version >= 3
        column = "descriptor_f64" if binary else "descriptor_json"
        rows = self._db.execute(
            f"SELECT id, name, {column} FROM situations "
            "WHERE descriptor_json IS NOT NULL ORDER BY id").fetchall()
        return rows, binary

    def _situation_id(self, situation: str | dict[str, Any]) -> tuple[int, str] | None:
        if isinstance(situation, dict):
            row = self._db.execute("SELECT id, name FROM situations WHERE scenario_hash = ?",
                                   (scenario_hash(situation),)).fetchone()
        else:
            row = self._db.execute("SELECT id, name FROM situations WHERE name = ? "
                                   "ORDER BY id DESC LIMIT 1", (situation,)).fetchone()
        return None if row is None else (int(row[0]), str(row[1]))

    def motifs(self, situation: str | dict[str, Any]) -> list[MotifRecord]:
        found = self._situation_id(situation)
        if found is None:
            return []
        rows = self._db.execute(
            "SELECT kind, cell, time_s, imminence, lethality, versatility, attributes, "
            "n_attacks FROM motifs WHERE situation_id = ? ORDER BY id", (found[0],)).fetchall()
        return [MotifRecord(r[0], tuple(json.loads(r[1])), r[2], r[3], r[4], r[5], r[6], r[7])
                for r in rows]

    def recall(self, situation: str | dict[str, Any], attributes: str) -> Recalled:
        """The stored chain that best answers ``attributes`` for a situation.

        Args:
            situation: the situation's name, or its scenario as JSON data.
            attributes: letters among I, L, V (e.g. ``"IV"``).

        Raises:
            LookupError: the situation was never learned, or no motif has those attributes;
                the message says which.
        """
        wanted = canonical_attributes(attributes)
        found = self._situation_id(situation)
        name = situation if isinstance(situation, str) else "the given scenario"
        if found is None:
            known = ", ".join(s["name"] for s in self.situations()) or "none"
            raise LookupError(f"situation {name!r} has not been learned (learned: {known})")
        sid, sname = found
        row = self._db.execute(
            "SELECT attributes, fitness, motifs_json, trajectory_json FROM chains "
            "WHERE situation_id = ? AND attributes = ?", (sid, wanted)).fetchone()
        if row is None:
            have = [r[0] for r in self._db.execute(
                "SELECT attributes FROM chains WHERE situation_id = ? ORDER BY attributes",
                (sid,)).fetchall()]
            raise LookupError(f"situation {sname!r}: no motif has the attributes "
                              f"{wanted or '(none)'}; stored: {', '.join(have) or 'none'}")
        return Recalled(situation=sname, attributes=row[0], fitness=row[1],
                        motifs=json.loads(row[2]), trajectory=json.loads(row[3]))
