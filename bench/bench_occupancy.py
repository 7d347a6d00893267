"""Occupancy throughput: the numba kernel against the NumPy reference, in the same run.

Counts cell·time evaluations per second on parry-riposte at r = K = 32: the numba drivers
(:func:`brain.handspace._kernels.label_grid`, prange over cells, and its time-coherent variant
that :func:`occupancy` uses) and the plain-NumPy reference
(:func:`brain.contact.classify_hulls`, vectorised over all cells, one time sample at a time) on
the same cells, hulls and scenes; then the total time of :func:`brain.handspace.occupancy`.
"""

from __future__ import annotations

import time
from pathlib import Path

import numba

from bench._timing import best_of
from brain.contact import classify_hulls
from brain.handspace import _kernels, cell_geometry, occupancy
from brain.handspace.occupancy import (
    object_speeds,
    obstacle_speed,
    pack_scenes,
    sample_times,
    window_scenes,
)
from brain.lattice import Lattice
from protocol.scenario import load_scenario

SCENARIO = Path(__file__).resolve().parents[1] / "config" / "scenarios" / "parry-riposte.yaml"


def main() -> None:
    s = load_scenario(SCENARIO)
    lat = Lattice(s.limb_model(), 32, 32)
    t0 = time.perf_counter()
    geo = cell_geometry(lat)
    t_geo = time.perf_counter() - t0
    times, dt = sample_times(s, lat, 0.0, s.horizon_s)
    scenes = window_scenes(s, times, dt / 2)
    sc = pack_scenes(scenes)
    hull, aabb = geo.grown(s.max_object_speed() * dt / 2)
    args = (hull, geo.axes, aabb, geo.tip_y, sc.blade, sc.n_blade, sc.body, sc.has_body,
            sc.obs_kind, sc.obs)
    _kernels.label_grid(*(a[:1] if i < 4 else a for i, a in enumerate(args)))  # compile
    t_numba = best_of(lambda: _kernels.label_grid(*args))
    n_cells, n_t = len(geo.cells), len(times)
    # the reference on a subset of the time samples (it is slow), same cells
    sub = scenes[:: max(1, n_t // 16)]
    t_ref = best_of(lambda: [classify_hulls(hull, geo.axes, geo.points[:, 3], sc_)
                             for sc_ in sub], repeat=1)
    v_blade, v_body = object_speeds(s)
    coherent = (hull, geo.axes, aabb, sc.blade, sc.n_blade, sc.body, sc.has_body, sc.obs_kind,
                sc.obs, v_blade * dt, v_body * dt, obstacle_speed(s) * dt)
    _kernels.label_grid_coherent(*coherent)  # compile
    t_coh = best_of(lambda: _kernels.label_grid_coherent(*coherent))
    numba_rate = n_cells * n_t / t_numba
    ref_rate = n_cells * len(sub) / t_ref
    occupancy(s, lat)  # warm
    t_occ = best_of(lambda: occupancy(s, lat))
    t_m2 = best_of(lambda: occupancy(s, lat, parry_time=0.4, t_from=0.4))
    print(f"occupancy, parry-riposte, r = K = 32: {n_cells} feasible cells × {n_t} time "
          f"samples (dt = {dt * 1e3:.2f} ms), {numba.get_num_threads()} numba threads")
    print(f"  numba label_grid   {numba_rate / 1e6:8.2f} M cell·time/s  ({t_numba:.2f} s)")
    print(f"  numba coherent     {n_cells * n_t / t_coh / 1e6:8.2f} M cell·time/s  "
          f"({t_coh:.2f} s; skips tests ruled out by the objects' speeds, same labels)")
    print(f"  NumPy reference    {ref_rate / 1e6:8.3f} M cell·time/s  "
          f"({len(sub)} samples in {t_ref:.2f} s)")
    print(f"  ratio {numba_rate / ref_rate:.0f}x (coherent "
          f"{n_cells * n_t / t_coh / ref_rate:.0f}x); cell geometry (once per lattice) "
          f"{t_geo:.2f} s; occupancy() total {t_occ:.2f} s; after a parry at 0.4 s "
          f"(parry_time = t_from = 0.4) {t_m2:.2f} s")
