"""Numba options for every kernel of the brain, in one place.

* ``cache=True``: compiled code is kept in ``__pycache__`` so that a second process starts fast;
* ``fastmath=False``: the rasterised occupancy must agree with the NumPy reference
  (:mod:`brain.contact`) cell for cell, so no reassociation of the distance arithmetic;
* ``parallel=True`` only on the drivers (``prange`` over cells), never on the small kernels.
"""

from __future__ import annotations

from typing import Any

import numba

KERNEL: dict[str, Any] = {"cache": True, "fastmath": False, "nogil": True}
DRIVER: dict[str, Any] = {**KERNEL, "parallel": True}

kernel = numba.njit(**KERNEL)
driver = numba.njit(**DRIVER)
prange = numba.prange

# the GCM solvers' names for the same options
NJIT = KERNEL
NJIT_PARALLEL = DRIVER
