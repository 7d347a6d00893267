"""Plain-NumPy references for the hand-space occupancy (no numba).

Per cell brute force with :func:`brain.contact.classify` — the exact workspace geometry — over
all feasible cells of a lattice, at one instant or finely sub-sampled in time.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from brain.contact import classify_hulls
from brain.handspace.occupancy import CellGeometry
from protocol.scenario import Scenario, SceneState, scene_at


def naive_labels(geo: CellGeometry, scene: SceneState, extra: float = 0.0
                 ) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """``(label (n,), height (n,))`` of the feasible cells of ``geo`` against one scene, each
    piece inflated by its tolerance plus ``extra`` m."""
    return classify_hulls(geo.grown(extra)[0], geo.axes, geo.points[:, 3], scene)


def naive_occupied_over(scenario: Scenario, geo: CellGeometry, t0: float, t1: float,
                        sub: int, parry_time: float | None = None) -> NDArray[np.bool_]:
    """``(n,)``: cells occupied (any label) at some of ``sub`` times evenly spread over
    [t0, t1], with the cell tolerances and no time inflation."""
    out = np.zeros(len(geo.cells), dtype=bool)
    for t in np.linspace(t0, t1, sub):
        out |= naive_labels(geo, scene_at(scenario, float(t), parry_time))[0] != 0
    return out
