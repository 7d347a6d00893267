"""Benchmark of the strategies (`make bench`).

1. The full two-step parry–riposte on ``config/scenarios/parry-riposte.yaml`` at r = K = 32,
   every cell of D1, on all cores and, as the baseline, on one thread: |D1|, time per
   second-order map, the time of each stage and in all, the speed-up of the threads, and the
   ratio to the target of 1 s in all; then the same plan with the eager occupancy (the
   labels of the whole lattice before the maps) for comparison.
2. A chain of three motifs by beam search on ``config/scenarios/renewed-attack.yaml`` (the
   opponent attacks again after each parry), on a sample of D1: its stages and maps.

Each plan runs once, warm (a small plan first compiles the kernels). ``BENCH_STRATEGY_SAMPLE``
evaluates only that many cells of D1 in part 1 (default: all of them).

The plans run on the instant test on the hulls (:data:`brain.planning.INSTANT_MAPS`, the live
planner's maps, ``--occupancy instant``: the speed figures and the eager comparison); each part
then runs the same plan on the default maps, swept and refined
(:data:`brain.planning.DEFAULT_MAPS` = :data:`brain.planning.OFFLINE_MAPS`), for the ratio.
"""

from __future__ import annotations

import os
import time
from dataclasses import asdict

from brain.chains import beam_chains
from brain.lattice import Lattice
from brain.planning import INSTANT_MAPS, OFFLINE_MAPS
from brain.strategy import parry_riposte
from protocol.scenario import load_scenario

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml
TARGET_S = 1.0
INSTANT = asdict(INSTANT_MAPS)


def _stages(timings: dict[str, float]) -> str:
    # lazily (the default) the maps label the cells they reach: "first_scene" and
    # "reaction_scenes" only sample the scene, the labelling is inside first_map and
    # second_maps; eagerly "first_occupancy" and "reaction_occupancy" label the whole lattice;
    # "reaction_labels" (labels="auto"): eager where many maps share a reaction scene
    keys = ("first_scene_s", "first_occupancy_s", "first_map_s", "reaction_scenes_s",
            "reaction_occupancy_s", "reaction_labels_s", "second_maps_s", "choice_s")
    return ", ".join(f"{k.removesuffix('_s')} {timings[k]:.2f} s" for k in keys if k in timings)


def main() -> None:
    scenario = load_scenario("config/scenarios/parry-riposte.yaml")
    sample_env = os.environ.get("BENCH_STRATEGY_SAMPLE")
    sample = int(sample_env) if sample_env else None
    # compile (or load from the cache) every kernel on a small lattice first
    parry_riposte(scenario, lattice=Lattice(scenario.limb_model(), 8, 8), sample=4)
    cores = os.cpu_count() or 1
    runs = {}
    for workers in (1, cores) if cores > 1 else (1,):
        t = time.perf_counter()
        res = parry_riposte(scenario, workers=workers, sample=sample,
                            joint_speed_limits=LIMITS, **INSTANT)
        wall = time.perf_counter() - t
        runs[workers] = (res, wall)
        print(f"parry-riposte r = K = 32, instant maps, {workers} thread(s): |D1| = {len(res.d1)}, "
              f"{res.timings['per_second_map_s'] * 1e3:.1f} ms per second-order map "
              f"(wall / maps), {res.reaction_occupancies} reaction occupancies; "
              f"total {wall:.2f} s ({_stages(res.timings)})")
    one = runs[1][1]
    best_workers = max(runs)
    total = runs[best_workers][1]
    if best_workers > 1:
        maps_1 = runs[1][0].timings["second_maps_s"]
        maps_n = runs[best_workers][0].timings["second_maps_s"]
        print(f"threads: {best_workers} are {one / total:.2f}x one thread in all, "
              f"{maps_1 / maps_n:.2f}x on the second-order maps")
    print(f"target: {TARGET_S:.0f} s in all; measured {total:.2f} s = {total / TARGET_S:.1f}x the "
          "target" + (" (met)" if total <= TARGET_S else " (not met)"))
    # the eager path (the occupancy of the whole lattice, then the maps), same plan
    t = time.perf_counter()
    eager = parry_riposte(scenario, workers=best_workers, sample=sample,
                          joint_speed_limits=LIMITS, labels="eager", **INSTANT)
    wall = time.perf_counter() - t
    same = (eager.best == runs[best_workers][0].best
            and (eager.d1 == runs[best_workers][0].d1).all())
    print(f"eager labels, {best_workers} thread(s): total {wall:.2f} s "
          f"({_stages(eager.timings)}); labels \"auto\" are {wall / total:.2f}x "
          "faster; "
          f"same D1 and choice: {bool(same)}")
    chosen = runs[best_workers][0]
    print(f"chosen: parry {tuple(int(v) for v in chosen.d1[chosen.best])} "
          if chosen.best >= 0 else "chosen: none", end="")
    print(f"F = {chosen.compound[chosen.best]:.3f}" if chosen.best >= 0 else "")
    t = time.perf_counter()
    swept = parry_riposte(scenario, workers=best_workers, sample=sample,
                          joint_speed_limits=LIMITS, **asdict(OFFLINE_MAPS))
    wall = time.perf_counter() - t
    print(f"the default maps, swept and refined (OFFLINE_MAPS), {best_workers} thread(s): |D1| = "
          f"{len(swept.d1)}, total {wall:.2f} s ({_stages(swept.timings)}), {wall / total:.2f}x "
          "the instant maps; " + (f"parry {tuple(int(v) for v in swept.d1[swept.best])} "
                              f"F = {swept.compound[swept.best]:.3f}" if swept.best >= 0
                              else "no chain"))

    renewed = load_scenario("config/scenarios/renewed-attack.yaml")
    for name, options in (("instant maps", INSTANT),
                          ("the default maps, swept and refined", asdict(OFFLINE_MAPS))):
        t = time.perf_counter()
        plan = beam_chains(renewed, 3, beam=2, joint_speed_limits=LIMITS, **options)
        wall = time.perf_counter() - t
        d1 = plan.first
        assert d1 is not None
        print(f"renewed-attack, 3 motifs, beam 2, all {len(d1.d1)} cells of D1, {name}: "
              f"{wall:.2f} s in all "
              f"(D1 {d1.timings['total_s']:.2f} s: {_stages(d1.timings)}; beam "
              f"{plan.timings['beam_s']:.2f} s, {plan.maps} re-planned maps; choice "
              f"{plan.timings['choice_s']:.2f} s); {len(plan.prefixes)} chains, "
              + (f"chosen F = {plan.compound[plan.best]:.3f}" if plan.best >= 0
                 else "none chosen"))


if __name__ == "__main__":
    main()
