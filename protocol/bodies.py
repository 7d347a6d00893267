"""The physical thickness of the limb and of the scene's objects, m.

Both sides use these numbers: the Avatar builds its PyBullet bodies with them, and the brain
checks its trajectories with the same thickness, so that a contact the brain plans is a contact
the simulator reports. The segments are cylinders about the lines of the kinematic model.
"""

from __future__ import annotations

SEGMENT_RADIUS_M: dict[str, float] = {"upper_arm": 0.03, "forearm": 0.025, "foil": 0.005}
"""Radii of the limb's segments (the foil is thin, like a toy foil)."""

BLADE_RADIUS_M = 0.004
"""Radius of the opponent's blade (a capsule about its segment)."""

OBSTACLE_RADIUS_M = 0.01
"""Radius of a point obstacle (a sphere)."""
