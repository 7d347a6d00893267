"""Benchmark of recall by similarity at scale (`make bench`; issue 20).

1. The index: the ``k`` nearest of ``n`` descriptors (:func:`brain.families.nearest`, a flat
   numpy scan) at n = 10³ … 10⁵ (``BENCH_MEMORY_N``, the largest), against the baseline of a
   plain Python sort of the distances, in the same run.
2. The memory: ``n`` situations with descriptors written to a SQLite memory, one transaction
   each (what ``learn-family`` does), and :meth:`SemanticMemory.descriptors` read back (what a
   recall reads first), at ``BENCH_MEMORY_DB_N`` situations (default 20 000).
3. Held-out recall (:func:`brain.families.evaluate_recall`): the shipped family
   ``config/families/arcs-and-thrusts.yaml`` at r = K = ``BENCH_RECALL_R`` (default 12) learned
   on situations 0 … n − 1 (``BENCH_RECALL_N``, default 24; 0 skips this part) on 2 processes,
   then for m held-out situations n … n + m − 1 (``BENCH_RECALL_M``, default 8) recall by
   similarity against a full plan of the same scenario, one thread each: the rate of
   chains that execute, their fitness ratio, and the time of each.

4. Scaling out (``BENCH_SCALE_N`` situations, default 8, of the shipped family at r = K =
   ``BENCH_SCALE_R``, default 12; 0 skips): the same situations learned one after the other in
   this process (one core, no engine: the baseline), by ``learn_family`` on 1 and on 2
   processes (its engine, a spawned process pool, writing the memory as it goes), and by a
   plain ``multiprocessing.Pool(2)`` (spawned) mapping the same worker function, results
   unwritten: the speed-up from 1 to 2 cores and the engine's overhead against plain processes.
   On a machine shared with other work the speed-up reads low: the load is printed.

Figures are wall-clock medians of repeated runs on this machine.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sqlite3
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from brain.families import (
    DESCRIPTOR_NAMES,
    DESCRIPTOR_SCALES,
    evaluate_recall,
    learn_family,
    load_family,
    nearest,
)
from brain.memory import SemanticMemory, SituationRecord

K = 8
FAMILY = Path(__file__).resolve().parents[1] / "config" / "families" / "arcs-and-thrusts.yaml"
LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml's joint speeds, rad/s


def _median_s(fn: object, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def _baseline(q: np.ndarray, rows: list[list[float]]) -> list[int]:
    """The k nearest by a plain Python sort of the scaled distances."""
    scales = DESCRIPTOR_SCALES.tolist()
    qs = [a / s for a, s in zip(q.tolist(), scales, strict=True)]
    dist = [math.dist(qs, [a / s for a, s in zip(r, scales, strict=True)]) for r in rows]
    return sorted(range(len(rows)), key=dist.__getitem__)[:K]


def _index(n_max: int) -> None:
    rng = np.random.default_rng(0)
    d = len(DESCRIPTOR_NAMES)
    for n in sorted({1000, 10_000, n_max}):
        desc = rng.normal(size=(n, d)) * DESCRIPTOR_SCALES
        q = rng.normal(size=d) * DESCRIPTOR_SCALES
        rows = desc.tolist()
        ours = _median_s(lambda q=q, desc=desc: nearest(q, desc, K), 21)
        base = _median_s(lambda q=q, rows=rows: _baseline(q, rows), 3)
        assert nearest(q, desc, K).tolist() == _baseline(q, rows), "index and baseline differ"
        print(f"index n = {n:>7,}: nearest {K} in {ours * 1e3:.2f} ms (numpy scan); plain "
              f"Python sort {base * 1e3:.1f} ms; {base / ours:.0f}x")


def _database(n: int) -> None:
    rng = np.random.default_rng(1)
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "m.db"
        t = time.perf_counter()
        with SemanticMemory(db) as mem:
            for i in range(n):
                mem.learn(SituationRecord(name=f"bench/{i:06d}", scenario={"i": i},
                                          descriptor=rng.normal(size=len(DESCRIPTOR_NAMES))
                                          .tolist()))
        write = time.perf_counter() - t
        with SemanticMemory(db, readonly=True) as mem:
            read = _median_s(mem.descriptor_table, 3)
            names, table = mem.descriptor_table()
            assert table.shape == (n, len(DESCRIPTOR_NAMES))
        # the baseline: the same rows' JSON, parsed, on a connection of the bench's own
        with contextlib.closing(sqlite3.connect(f"file:{db}?mode=ro", uri=True)) as raw:
            with_json = _median_s(lambda: [json.loads(r[0]) for r in raw.execute(
                "SELECT descriptor_json FROM situations ORDER BY id").fetchall()], 3)
        size = db.stat().st_size
        print(f"memory n = {n:,}: written {n / write:,.0f} situations/s (one transaction "
              f"each, no plans: the storage alone); descriptors read back in "
              f"{read * 1e3:.0f} ms as recall reads them (binary column; their JSON parsed "
              f"{with_json * 1e3:.0f} ms, {with_json / read:.1f}x) ({len(names):,} rows; file "
              f"{size / 1e6:.1f} MB)")


def _fmt(v: float | None, spec: str) -> str:
    return "-" if v is None else format(v, spec)


def _recall(n: int, m: int, r: int, attributes: str = "I") -> None:
    with tempfile.TemporaryDirectory() as tmp:
        family = load_family(_family_at(r, Path(tmp)))
        db = Path(tmp) / "family.db"
        learned = learn_family(family, n, db, workers=2, joint_speed_limits=LIMITS)
        print(f"recall: family {family.name} at r = K = {r}: {len(learned.learned)} situations "
              f"learned ({learned.with_chains} with a chain) on 2 processes in "
              f"{learned.wall_s:.0f} s; {m} held out (situations {n} … {n + m - 1}), "
              f"attributes {attributes}, nearest {K}")
        with SemanticMemory(db, readonly=True) as mem:
            ev = evaluate_recall(mem, family, range(n, n + m), attributes, k=K,
                                 joint_speed_limits=LIMITS)
        for t in ev.trials:
            print(f"  {t.situation} {t.kind:9s}: recall "
                  + (f"passes from {t.recalled} (d = {t.distance:.2f}, delay "
                     f"{t.delay_s:.2f} s, F {t.recalled_fitness:.3f}, hit {t.recall_hit_s:.3f} s)"
                     if t.recall_ok else "none passes")
                  + f" in {t.recall_s:.2f} s; full plan "
                  + (f"F {t.full_fitness:.3f}, hit {_fmt(t.full_hit_s, '.3f')} s"
                     + ("" if t.full_verified else " (fails check_chain!)")
                     if t.full_ok else "no chain")
                  + f" in {t.full_s:.1f} s")
        s = ev.summary()
        print(f"recall: {s['recall_rate']:.0%} of held-out situations recall a chain that "
              f"executes, the full planner finds one for {s['full_rate']:.0%} "
              f"(recall where the planner finds one: {_fmt(s['recall_rate_where_full'], '.0%')}); "
              f"fitness recalled / full: median {_fmt(s['fitness_ratio_median'], '.2f')} "
              f"[{_fmt(s['fitness_ratio_min'], '.2f')}, {_fmt(s['fitness_ratio_max'], '.2f')}], "
              f"hit later by {_fmt(s['hit_later_s_median'], '.3f')} s (median); time: recall "
              f"{_fmt(s['recall_s_median'], '.2f')} s, full plan "
              f"{_fmt(s['full_s_median'], '.1f')} s (medians, one thread), "
              f"full / recall {_fmt(s['speedup'], '.2f')}x; recall that passes "
              f"{_fmt(s['recall_s_median_passed'], '.2f')} s, that finds none "
              f"{_fmt(s['recall_s_median_failed'], '.2f')} s (medians)")


def _family_at(r: int, tmp: Path) -> Path:
    fam_file = tmp / "family.yaml"
    text = FAMILY.read_text().replace("base: ../scenarios/",
                                      f"base: {FAMILY.parents[1] / 'scenarios'}/")
    fam_file.write_text(text + f"lattice: {{r: {r}, k: {r}}}\n")
    return fam_file


def _scaling(n: int, r: int) -> None:
    import multiprocessing

    from brain.families import _learn_one, situation

    with tempfile.TemporaryDirectory() as tmp:
        family = load_family(_family_at(r, Path(tmp)))
        jobs = [situation(family, i).model_dump(mode="json") for i in range(n)]
        _learn_one(jobs[0], None, LIMITS)  # the kernels compiled or loaded, in this process
        print(f"scaling: {n} situations of {family.name} at r = K = {r}, load average "
              f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
        t = time.perf_counter()
        for job in jobs:
            _learn_one(job, None, LIMITS)
        serial = time.perf_counter() - t
        walls = {}
        for workers in (1, 2):
            got = learn_family(family, n, Path(tmp) / f"w{workers}.db", workers=workers,
                               joint_speed_limits=LIMITS)
            walls[workers] = got.wall_s
        t = time.perf_counter()
        with multiprocessing.get_context("spawn").Pool(2) as pool:
            pool.starmap(_learn_one, [(job, None, LIMITS) for job in jobs])
        plain = time.perf_counter() - t
        print(f"scaling: one after the other in this process {serial:.1f} s "
              f"({serial / n:.2f} s a situation); learn_family on 1 process {walls[1]:.1f} s, "
              f"on 2 {walls[2]:.1f} s: speed-up 1 → 2 cores x{serial / walls[2]:.2f} "
              f"(x{walls[1] / walls[2]:.2f} against its own 1 process); plain "
              f"multiprocessing.Pool(2) {plain:.1f} s: the engine's overhead "
              f"{(walls[2] / plain - 1) * 100:+.0f} %; load average at end "
              f"{os.getloadavg()[0]:.2f}")


def main() -> None:
    n_max = int(os.environ.get("BENCH_MEMORY_N", "100000"))
    _index(n_max)
    _database(int(os.environ.get("BENCH_MEMORY_DB_N", "20000")))
    n = int(os.environ.get("BENCH_RECALL_N", "24"))
    if n > 0:
        _recall(n, int(os.environ.get("BENCH_RECALL_M", "8")),
                int(os.environ.get("BENCH_RECALL_R", "12")))
    n = int(os.environ.get("BENCH_SCALE_N", "8"))
    if n > 0:
        _scaling(n, int(os.environ.get("BENCH_SCALE_R", "12")))


if __name__ == "__main__":
    main()
