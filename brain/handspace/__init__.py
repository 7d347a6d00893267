"""Hand-space: the extension of objects (eqs 4–12) and the rasterised occupancy of Λ (eq 14).

* :func:`extension` — the analytic E1, E2, E3 of a point (the reference);
* :func:`occupancy` — per-cell time intervals of contact, numba, no tunnelling;
* :func:`labels_at` — the label of every cell at one instant.
"""

from brain.handspace.extension import (
    Extension,
    SegmentExtension,
    extension,
    extension_of_shape,
    segment_through,
)
from brain.handspace.occupancy import CellGeometry, cell_geometry, labels_at, occupancy

__all__ = ["CellGeometry", "Extension", "SegmentExtension", "cell_geometry", "extension",
           "extension_of_shape", "labels_at", "occupancy", "segment_through"]
