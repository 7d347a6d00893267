"""Compile the brain's numba kernels into the cache, once, with a small plan.

    python scripts/warm_kernels.py

The kernels are compiled on first use and cached on disk (``cache=True``): in a fresh
install the first plan pays ~1–2 min of compilation on two cores. The image runs this at
build time (Dockerfile), as the user the containers run as, so that `docker compose up`
plans at once. The cache is for this machine's CPU; on another, numba compiles again.
"""

from __future__ import annotations

import time

from brain.lattice import Lattice
from brain.planning import plan_two_step
from protocol.scenario import load_scenario
from protocol.settings import DEFAULT_SETTINGS


def main() -> None:
    t = time.perf_counter()
    scenario = load_scenario(DEFAULT_SETTINGS.parent / "scenarios" / "parry-riposte.yaml")
    # the default maps (swept, refined, verified in continuous time) on a small lattice
    plan_two_step(scenario, lattice=Lattice(scenario.limb_model(), 8, 8), sample=4,
                  workers=1, joint_speed_limits=(6.0, 6.0, 8.0))
    print(f"warm_kernels: the kernels are compiled and cached ({time.perf_counter() - t:.0f} s)")


if __name__ == "__main__":
    main()
