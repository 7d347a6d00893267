"""Benchmark of the GCM solvers (`make bench`).

1. For r = K = 16, 32, 48, 64 on the paper's limb (config/virtual.toml), empty scene, λ0 at en
   garde: cells, time per map of the fast solver (first order, the default, and second order:
   "fast o2") and of the network (warm: compiled, calibrated),
   their ratio, and the memory per lattice cell: the bytes of the working arrays each solver
   allocates (counted from their shapes and dtypes, padded lattice included; numba's
   allocations are invisible to tracemalloc and too small against the compiler's footprint to
   show in the process's peak RSS). Each case runs in its own process.
2. A static obstacle (a wall with a hole) on a 65 × 65 × 32 box with the metric's anisotropic
   spacing: accuracy against the geodesic through the hole, and time, of the fast solver (both
   orders) and of
   scikit-fmm's ``travel_time`` on the same grid.

``BENCH_GCM_SIZES`` (e.g. ``16,32``) limits the sizes; ``BENCH_GCM_WAVE_MAX`` (default 64) the
largest r at which the network is timed; ``BENCH_GCM_THREADS`` (default 1) the numba threads.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

REPEAT_FAST = 7


def _case(solver: str, r: int) -> dict[str, float]:
    """One solver at one size, in this process: warm-up, then timed maps. ``fast2`` is the
    fast solver with its second-order update (``fast.march(..., order=2)``)."""
    import functools

    from brain import gcm
    from brain.gcm import fast
    from brain.lattice import Lattice
    from protocol.kinematics import forward
    from protocol.scenario import Speeds
    from protocol.settings import load_settings

    limb = load_settings("config/virtual.toml").limb_model()
    speeds = Speeds(hand_m_s=1.0, wrist_rad_s=6.0)
    q = [-0.9, 2.0, 0.59]

    def setup(rr: int) -> tuple[Lattice, tuple[int, int, int]]:
        lat = Lattice(limb, r=rr, k=rr)
        _ = lat.feasible
        return lat, gcm.start_cell_of(lat, forward(limb, q).hand, q[2])

    if solver == "fast2":
        fast.march = functools.partial(fast.march, order=2)  # type: ignore[assignment]
        solver = "fast"
    small, s0 = setup(8)
    gcm.compute_map(small, gcm.empty_occupancy(small, 5.0), speeds, s0, solver=solver)
    lat, start = setup(r)
    occ = gcm.empty_occupancy(lat, 5.0)
    first = gcm.compute_map(lat, occ, speeds, start, solver=solver)  # calibrates the network
    times = []
    for _ in range(REPEAT_FAST if solver == "fast" else 1):
        t = time.perf_counter()
        gcm.compute_map(lat, occ, speeds, start, solver=solver)
        times.append(time.perf_counter() - t)
    return {"cells": int(lat.feasible.sum()), "lattice_cells": lat.size,
            "time_s": float(np.median(times)), "reached": int(first.reached.sum()),
            "peak_bytes_per_cell": _working_bytes(solver, lat.shape) / lat.size}


def _working_bytes(solver: str, shape: tuple[int, int, int]) -> int:
    """Bytes of the arrays a map allocates (see the module's docstring)."""
    n = int(np.prod(shape))
    padded = (shape[0] + 2) * (shape[1] + 2) * (shape[2] + 2)
    if solver == "fast":
        # wrapper: state u1, cell_index i4, g f8, label u1; results g f8 + label u1;
        # kernel: gf f8, bucket_of i4, FIFO pool 7 entries × (next i4 + cell i4) per cell
        return padded * (1 + 4 + 8 + 1 + 8 + 4 + 7 * 8) + n * (8 + 1)
    # wrapper: state u1, cell_index i4, label u1, g_tau f8, u f8; kernel: v f8, medium f8;
    # results g_tau, distance and G f8, label u1, spheroid mask
    return padded * (1 + 4 + 1 + 8 + 8 + 8 + 8) + n * (8 * 3 + 1 + 1)


def _run_case(solver: str, r: int) -> dict[str, float]:
    # one core each: the machines this runs on are shared, and a parallel kernel whose threads
    # wait at a barrier for a descheduled one says more about the neighbours than about itself
    env = {**os.environ, "NUMBA_NUM_THREADS": os.environ.get("BENCH_GCM_THREADS", "1")}
    out = subprocess.run([sys.executable, "-m", "bench.bench_gcm", "--case", solver, str(r)],
                         capture_output=True, text=True, check=True, env=env)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _wall_case() -> None:
    import skfmm

    from brain.gcm import fast

    hh, ha = 0.3 / 32, np.pi / 32 / 6.0
    shape = (65, 65, 32)
    start = (12, 32, 16)
    wall = np.zeros(shape, bool)
    wall[32] = True
    wall[32, 40:48, 8:24] = False  # the hole
    medium = ~wall
    idx = np.indices(shape)

    def dist(p: tuple[int, ...]) -> np.ndarray:
        return np.sqrt(((idx[0] - p[0]) ** 2 + (idx[1] - p[1]) ** 2) * hh**2
                       + ((idx[2] - p[2]) * ha) ** 2)

    # reference behind the wall: the shortest way through one of the hole's cells (a cell's
    # width of slack), or the straight line where it passes through the hole
    d0 = dist(start)
    ref = np.full(shape, np.inf)
    for c in np.argwhere(~wall[32:33]):
        c[0] = 32
        ref = np.minimum(ref, d0[tuple(c)] + dist(tuple(c)))
    behind = np.zeros(shape, bool)
    behind[40:] = True
    rows = []
    for order in (1, 2):
        fast.march(medium, hh, ha, start, order=order)  # compile
        t = time.perf_counter()
        for _ in range(REPEAT_FAST):
            g, _, _ = fast.march(medium, hh, ha, start, order=order)
        rows.append((f"fast, order {order}", g, (time.perf_counter() - t) / REPEAT_FAST))
    phi = np.ones(shape)
    phi[start] = -1.0
    phi = np.ma.MaskedArray(phi, wall)
    t = time.perf_counter()
    for _ in range(REPEAT_FAST):
        sk = skfmm.travel_time(phi, np.ones(shape), dx=[hh, hh, ha], order=2)
    t_sk = (time.perf_counter() - t) / REPEAT_FAST
    sk = np.ma.filled(sk, np.inf)
    # scikit-fmm puts the zero level set half-way between the source and its neighbours:
    # compare its times shifted by its own value at a neighbour of the source
    print("static obstacle: a wall with a hole, 65 × 65 × 32 box, spacing "
          f"({hh * 1000:.2f}, {hh * 1000:.2f}, {ha * 1000:.2f}) ms")
    print(f"{'solver':<24}{'time/map':>12}{'median err':>12}{'p95 err':>10}{'max err':>10}")
    for name, arr, tt in rows + [("scikit-fmm travel_time", sk, t_sk)]:
        m = behind & np.isfinite(arr) & np.isfinite(ref)
        rel = (arr[m] - ref[m]) / ref[m]
        print(f"{name:<24}{tt * 1000:>10.1f}ms{np.median(np.abs(rel)) * 100:>11.2f}%"
              f"{np.percentile(np.abs(rel), 95) * 100:>9.2f}%{np.abs(rel).max() * 100:>9.2f}%")
    print("(errors against the geodesic through the hole, cells behind the wall; scikit-fmm "
          "order 2, its source is the zero level set around λ0)")


def main() -> None:
    sizes = [int(v) for v in os.environ.get("BENCH_GCM_SIZES", "16,32,48,64").split(",")]
    wave_max = int(os.environ.get("BENCH_GCM_WAVE_MAX", "64"))
    threads = os.environ.get("BENCH_GCM_THREADS", "1")
    print("GCM maps, empty scene, paper limb, v = 1 m/s, ω = 6 rad/s "
          f"(fast: median of {REPEAT_FAST} warm maps; wave: one warm map; "
          f"{threads} numba thread(s))")
    print(f"{'r=K':>4}{'cells':>10}{'feasible':>10}{'fast':>11}{'fast o2':>11}{'wave':>11}"
          f"{'ratio':>8}{'B/cell fast':>13}{'B/cell wave':>13}")
    for r in sizes:
        f = _run_case("fast", r)
        f2 = _run_case("fast2", r)
        w = _run_case("wave", r) if r <= wave_max else None
        wave_t = f"{w['time_s'] * 1000:>9.0f}ms" if w else f"{'-':>11}"
        ratio = f"{w['time_s'] / f['time_s']:>7.0f}x" if w else f"{'-':>8}"
        wave_b = f"{w['peak_bytes_per_cell']:>13.0f}" if w else f"{'-':>13}"
        print(f"{r:>4}{f['lattice_cells']:>10}{f['cells']:>10}{f['time_s'] * 1000:>9.1f}ms"
              f"{f2['time_s'] * 1000:>9.1f}ms{wave_t}{ratio}"
              f"{f['peak_bytes_per_cell']:>13.0f}{wave_b}")
    print()
    _wall_case()


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--case":
        print(json.dumps(_case(sys.argv[2], int(sys.argv[3]))))
    else:
        main()
