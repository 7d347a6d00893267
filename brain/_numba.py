"""Numba options for every kernel of the brain, in one place.

``cache=True`` keeps compiled kernels on disk between runs; ``fastmath`` is off because the
solvers compare arrival times and thresholds exactly (u ≥ 0.5, heap order) and must give the same
answer on every machine.
"""

from __future__ import annotations

NJIT = {"cache": True, "fastmath": False, "nogil": True}
"""Options of a serial kernel."""

NJIT_PARALLEL = {"cache": True, "fastmath": False, "nogil": True, "parallel": True}
"""Options of a driver that loops over the lattice with ``prange``."""
