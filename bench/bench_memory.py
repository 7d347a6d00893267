"""Benchmark of recall by similarity at scale (`make bench`; issue 20).

1. The index: the ``k`` nearest of ``n`` descriptors (:func:`brain.families.nearest`, a flat
   numpy scan) at n = 10³ … 10⁵ (``BENCH_MEMORY_N``, the largest), against the baseline of a
   plain Python sort of the distances, in the same run.
2. The memory: ``n`` situations with descriptors written to a SQLite memory, one transaction
   each (what ``learn-family`` does), and :meth:`SemanticMemory.descriptors` read back (what a
   recall reads first), at ``BENCH_MEMORY_DB_N`` situations (default 20 000).
3. The check: one re-timed, continuous-time check of a learned chain on a new situation
   (:func:`brain.families.check_chain`), which recall runs per delay tried.

Figures are wall-clock medians of repeated runs on this machine.
"""

from __future__ import annotations

import math
import os
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from brain.families import DESCRIPTOR_NAMES, DESCRIPTOR_SCALES, nearest
from brain.memory import SemanticMemory, SituationRecord

K = 8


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
            read = _median_s(mem.descriptors, 3)
            rows = mem.descriptors()
        size = db.stat().st_size
        print(f"memory n = {n:,}: written {n / write:,.0f} situations/s (one transaction "
              f"each, no plans: the storage alone); descriptors read back in "
              f"{read * 1e3:.0f} ms ({len(rows):,} rows; file {size / 1e6:.1f} MB)")


def main() -> None:
    n_max = int(os.environ.get("BENCH_MEMORY_N", "100000"))
    _index(n_max)
    _database(int(os.environ.get("BENCH_MEMORY_DB_N", "20000")))


if __name__ == "__main__":
    main()
