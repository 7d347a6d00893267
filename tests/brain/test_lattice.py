"""The lattice Λ of eq 14 and the occupancy container."""

from __future__ import annotations

import numpy as np

from brain.lattice import ATTACK, DEFENCE, FREE, Lattice, Occupancy
from protocol.kinematics import Limb, forward


def test_cells_sit_where_eq14_says_and_feasibility_follows_the_limits() -> None:
    limb = Limb(0.15, 0.15, 0.45, limits=((-1.5, 1.5), (0.6, 3.14159), (-1.2, 1.2)))
    lat = Lattice(limb, r=8, k=6)
    assert lat.shape == (17, 17, 6)
    np.testing.assert_allclose(lat.hand_grid[8 + 3, 8 - 2], [3 * 0.3 / 8, -2 * 0.3 / 8])
    np.testing.assert_allclose(lat.alphas, -1.2 + (np.arange(6) + 0.5) * 0.4)
    f = lat.feasible
    assert not f[8, 8].any()  # the shoulder itself
    assert not f[0, 0].any()  # outside the disk
    assert not f[8 - 8, 8].any()  # straight behind: φ = π is beyond the shoulder limit 1.5
    q = lat.joints[f]
    assert np.isfinite(q).all() and np.isnan(lat.joints[~f]).all()
    hands = forward(limb, q).hand
    np.testing.assert_allclose(hands, np.broadcast_to(lat.hand_grid[:, :, None], f.shape + (2,))[f],
                               atol=1e-12)
    assert lat.nearest((0.0375 * 3, -0.0375 * 2), -1.0) == (11, 6, 0)


def test_occupancy_intervals_per_cell() -> None:
    occ = Occupancy(offsets=np.array([0, 2, 2, 3]), t_start=np.array([0.1, 0.5, 0.0]),
                    t_end=np.array([0.2, 0.6, 1.0]),
                    label=np.array([DEFENCE, ATTACK, ATTACK], dtype=np.uint8), horizon=1.0)
    assert occ.label_at(0, 0.15) == DEFENCE
    assert occ.label_at(0, 0.3) == FREE
    assert occ.label_at(0, 0.6) == ATTACK
    assert occ.label_at(1, 0.5) == FREE
    np.testing.assert_array_equal(occ.labels_at(0.55, (3, 1, 1)).ravel(), [ATTACK, FREE, ATTACK])
