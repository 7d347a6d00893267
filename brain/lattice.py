"""The lattice Λ of eq 14: the discrete hand-space, and the time-resolved occupancy of its cells.

Λ = {(i, j, k) ∈ Z³ : i² + j² ≤ r², 1 ≤ k ≤ K}. Cell (i, j, k) is the hand at
(i, j)·(ρ + 1)/r forearms — ``(i, j)·reach_max/r`` metres — and the wrist at the centre of the
k-th of K equal parts of J = [α_min, α_max]. Arrays over the lattice have shape
``(2r + 1, 2r + 1, K)`` and index ``[a, b, k]`` with ``i = a − r``, ``j = b − r`` and k 0-based.

Cells outside the disk, outside the annulus of reach, or whose inverse kinematics (eq 16) breaks
a joint limit are not part of the medium: ``feasible`` is False there (no-flux boundary).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numpy.typing import NDArray

from protocol.kinematics import Limb, feasible, inverse

# Labels of cells (SPEC section 4 and the saved map format of section 7).
FREE = 0
ATTACK = 1
DEFENCE = 2
HIT = 3
BLOCK = 4
OUTSIDE = 255
LABEL_NAMES = {FREE: "free", ATTACK: "attack", DEFENCE: "defence", HIT: "hit", BLOCK: "block",
               OUTSIDE: "outside"}
# When several contacts hold at once in a cell, the label is the first of this order: being hit
# matters most; a parry holds even if the tip also grazes the body; the tip on the body is an
# attack even if the foil's side also touches it.
LABEL_PRIORITY = (HIT, DEFENCE, ATTACK, BLOCK)


@dataclass(frozen=True, eq=False)
class Lattice:
    """The discrete hand-space for a limb at resolution (r, K)."""

    limb: Limb
    r: int
    k: int

    def __post_init__(self) -> None:
        if self.r < 2 or self.k < 1:
            raise ValueError(f"lattice: r = {self.r} must be ≥ 2 and K = {self.k} ≥ 1")

    @property
    def shape(self) -> tuple[int, int, int]:
        n = 2 * self.r + 1
        return (n, n, self.k)

    @property
    def size(self) -> int:
        n, _, k = self.shape
        return n * n * k

    @property
    def cell_m(self) -> float:
        """Spacing of the hand grid, m: reach_max / r."""
        return self.limb.reach_max / self.r

    @property
    def alpha_step(self) -> float:
        """Spacing of the wrist grid, rad: |J| / K."""
        lo, hi = self.limb.wrist_range
        return (hi - lo) / self.k

    @cached_property
    def hand_grid(self) -> NDArray[np.float64]:
        """``(2r+1, 2r+1, 2)`` hand positions of the cells, m."""
        i = np.arange(-self.r, self.r + 1) * self.cell_m
        return np.stack(np.meshgrid(i, i, indexing="ij"), axis=-1)

    @cached_property
    def alphas(self) -> NDArray[np.float64]:
        """``(K,)`` wrist angles of the cells, rad (centres of K equal parts of J)."""
        lo, _ = self.limb.wrist_range
        return np.asarray(lo + (np.arange(self.k) + 0.5) * self.alpha_step, dtype=np.float64)

    @cached_property
    def feasible(self) -> NDArray[np.bool_]:
        """``(2r+1, 2r+1, K)``: in the disk i² + j² ≤ r², reachable, within joint limits."""
        n, _, k = self.shape
        i = np.arange(-self.r, self.r + 1)
        disk = (i[:, None] ** 2 + i[None, :] ** 2) <= self.r**2
        hands = np.broadcast_to(self.hand_grid[:, :, None, :], (n, n, k, 2))
        alphas = np.broadcast_to(self.alphas, (n, n, k))
        return disk[:, :, None] & feasible(self.limb, hands, alphas)

    @cached_property
    def joints(self) -> NDArray[np.float64]:
        """``(2r+1, 2r+1, K, 3)`` joint angles (φ, θ, α) of the cells; NaN where infeasible."""
        n, _, k = self.shape
        out = np.full((n, n, k, 3), np.nan)
        idx = np.nonzero(self.feasible)
        hands = self.hand_grid[idx[0], idx[1]]
        out[idx] = inverse(self.limb, hands, self.alphas[idx[2]], check_limits=False)
        return out

    def config(self, a: int, b: int, k: int) -> tuple[NDArray[np.float64], float]:
        """``(hand (2,) m, α rad)`` of cell ``[a, b, k]``."""
        return self.hand_grid[a, b].copy(), float(self.alphas[k])

    def nearest(self, hand: NDArray[np.float64] | tuple[float, float], alpha: float
                ) -> tuple[int, int, int]:
        """The cell ``[a, b, k]`` nearest to a hand-space point (not checked for feasibility)."""
        h = np.asarray(hand, dtype=float) / self.cell_m
        a, b = (int(np.clip(np.rint(v), -self.r, self.r)) + self.r for v in h)
        lo, _ = self.limb.wrist_range
        k = int(np.clip(np.floor((alpha - lo) / self.alpha_step), 0, self.k - 1))
        return (a, b, k)


@dataclass(frozen=True, eq=False)
class Occupancy:
    """Time-resolved occupancy of a lattice, as per-cell closed time intervals.

    Cell λ (flat index in C order of ``Lattice.shape``) is occupied with label ``label[m]``
    during ``[t_start[m], t_end[m]]`` for ``m`` in ``offsets[λ] .. offsets[λ + 1] − 1``;
    intervals of one cell are sorted by start and do not overlap. Times are scene seconds.
    A cell with no interval is free at every time up to ``horizon``.

    Attributes:
        offsets: ``(n_cells + 1,)`` int64, CSR row pointers.
        t_start, t_end: ``(m,)`` float64, s.
        label: ``(m,)`` uint8, one of ATTACK, DEFENCE, HIT, BLOCK.
        horizon: s; occupancy beyond it is not known.
        height: ``(m,)`` float64, for ATTACK intervals the touched height as a fraction of the
            body (0 feet, 1 top of the head), NaN otherwise.
        lethality: ``(m,)`` float64, L at that height for ATTACK intervals, NaN otherwise.
    """

    offsets: NDArray[np.int64]
    t_start: NDArray[np.float64]
    t_end: NDArray[np.float64]
    label: NDArray[np.uint8]
    horizon: float
    height: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    lethality: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    def label_at(self, cell: int, t: float) -> int:
        """The label of flat cell ``cell`` at time t (FREE when unoccupied)."""
        for m in range(self.offsets[cell], self.offsets[cell + 1]):
            if self.t_start[m] <= t <= self.t_end[m]:
                return int(self.label[m])
            if self.t_start[m] > t:
                break
        return FREE

    def labels_at(self, t: float, shape: tuple[int, int, int]) -> NDArray[np.uint8]:
        """Labels of every cell at time t, shaped like the lattice."""
        n = len(self.offsets) - 1
        out = np.zeros(n, dtype=np.uint8)
        cell = np.repeat(np.arange(n), np.diff(self.offsets))
        hold = (self.t_start <= t) & (t <= self.t_end)
        out[cell[hold]] = self.label[hold]
        return out.reshape(shape)
