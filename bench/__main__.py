"""`make bench`: run every benchmark module and print its figures.

Each benchmark measures its baseline in the same run and prints the ratio.
"""

from __future__ import annotations

import importlib
import platform
import sys

import numpy as np

MODULES = [
    "bench.bench_kinematics",
    "bench.bench_occupancy",
    "bench.bench_server",
    "bench.bench_dynamixel",
    "bench.bench_robot_mode",
    "bench.bench_gcm",
    "bench.bench_strategy",
    "bench.bench_refine",  # the lazy refinement of the frozen cells, uncached vs cached
    "bench.bench_fence",  # the live bout's decision: detection → first point (issue 16)
    "bench.bench_reflex",  # the memory as its reflex, beside the planner alone (issue 20)
    "bench.bench_memory",
    "bench.bench_footwork",
    "bench.bench_loop",
    "bench.bench_smoothing",
    "bench.bench_pypot",  # pypot's column when its venv exists (BENCH_PYPOT=1 installs it)
]


def main() -> int:
    print(f"machine: {platform.machine()}, {platform.processor() or 'cpu'}, "
          f"python {platform.python_version()}, numpy {np.__version__}")
    for name in MODULES:
        print(f"\n== {name}")
        importlib.import_module(name).main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
