"""Rasterised occupancy of the lattice Λ (eq 14) by the scene's objects, with contact classes.

Cell λ is occupied at time t when the limb at λ — the shrinkage C(L) = λ inverted by eq 16 —
meets an object at t, each piece of the limb inflated by its tolerance (SPEC section 4; labels
attack, defence, hit, block with the priority of :mod:`brain.contact`).

No tunnelling
-------------
A cell stands for every configuration in its Voronoi box: hand within ±cell_m/2 in x1 and x2,
wrist within ±alpha_step/2. The limb is cut into pieces (:data:`brain.contact.N_PIECES`: upper
arm, forearm, the foil's side, the tip zone). :func:`cell_geometry` samples each box
(:func:`_stencil`: a 5 × 5 grid of hand offsets clipped into the annulus of reach, points of the
circles of reach inside the box, three wrist offsets) and bounds, for each end of each piece,
how far it moves forward/back along the piece and left/right across it — which takes in the
hand's step, the wrist's step times the foil's length and the forearm's rotation caused by moving
the hand (large and one-sided near a straight or folded arm). Every point of a piece is a convex
combination of its two ends with the same weights in every configuration, so what the piece
sweeps over the box lies in the convex hull of the two ends' bounding boxes: an occupied cell is
one whose pieces' hulls meet an object (separating-axis test, :mod:`._kernels`). Hence every
configuration that touches an object marks its own cell, and the inflation follows the geometry
of each piece instead of one radius for the whole limb (the tip moves ten times further than the
elbow). The bound is sampled, not proved: the tests check it against the analytic extension and
against brute force with fine time sub-sampling.

Time is sampled at t_n = t_from + n·dt, n = 0 … N (t_N = horizon) with
dt ≤ MOTION_FRACTION·cell_m / v_max, v_max from :func:`object_speed` (the objects present then)
— at most DT_MAX: within
[t_n − dt/2, t_n + dt/2] no object point moves more than v_max·dt/2 ≤ cell_m/4 from where it is
at t_n, and every hull is grown by that distance on every side. A blade present at any time of
the window (its window of presence overlaps it) is taken as present, at its position at the
nearest time it is. So the label computed at t_n holds, conservatively, over the closed window;
the kernel skips the tests that an object's speed rules out (an object a gap G away from a
cell's hulls cannot touch them for ⌊G / (v·dt)⌋ samples), which changes no label. Runs of equal
labels over consecutive samples merge into one closed interval
[t_a − dt/2, t_b + dt/2] clipped to [t_from, horizon] — intervals of different labels of one
cell may share an end point.
"""

from __future__ import annotations

import math
import threading
import weakref
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from functools import cached_property, lru_cache

import numpy as np
from numpy.typing import NDArray

import brain.handspace._kernels as _kernels
from brain.contact import N_PIECES, piece_ends
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT, OUTSIDE, Lattice, Occupancy
from protocol.kinematics import Limb, forward, inverse
from protocol.scenario import (
    Parries,
    Scenario,
    SceneState,
    blade_passes,
    parry_instants,
    scene_relative_to_shoulder,
    scene_series,
)

MOTION_FRACTION = 0.5
"""An object moves at most this many cells (cell_m) between two time samples."""
DT_MAX = 0.01
"""Longest time step, s (static scenes still resolve a blade's entry and exit)."""

_OBS_KIND = {"point": 0, "segment": 1, "rect": 2}


@dataclass(frozen=True, eq=False)
class CellGeometry:
    """The limb at every feasible cell of a lattice, and the convex sets its pieces sweep.

    Piece p of cell c sweeps, over the cell's Voronoi box of configurations, a subset of the
    convex hull of ``corners[c, p]``: the four corners of the box (in the piece's own frame,
    axis u along the piece and v across it) that bounds the moves of its first end, then the
    four of its second end.

    Attributes:
        cells: ``(n,)`` int64 flat indices (C order of ``Lattice.shape``) of the feasible cells.
        points: ``(n, 4, 2)`` shoulder, elbow, hand, tip at the cell's centre, m.
        corners: ``(n, N_PIECES, 8, 2)`` m.
        offsets: ``(n, N_PIECES, 4, 2)`` the outward diagonal (±u ± v) of each box corner: the
            hull grown by ``extra`` on every side has corners ``corners + extra·offsets``.
        axes: ``(n, N_PIECES, 6, 2)`` the separating-axis candidates of each hull: u, v and the
            normals of the four bridges between the two boxes' corresponding corners.
        aabb: ``(n, N_PIECES, 4)`` (x0, x1, y0, y1) m, the world bounding box of each hull.
        hand, alpha: ``(n, 2)`` m and ``(n,)`` rad, the centres of the boxes.
        cell_m, alpha_step: the boxes' sides, m (hand, both axes) and rad (wrist).
    """

    cells: NDArray[np.int64]
    points: NDArray[np.float64]
    corners: NDArray[np.float64]
    offsets: NDArray[np.float64]
    axes: NDArray[np.float64]
    aabb: NDArray[np.float64]
    hand: NDArray[np.float64]
    alpha: NDArray[np.float64]
    cell_m: float
    alpha_step: float

    @cached_property
    def tip_y(self) -> NDArray[np.float64]:
        # cached: the lazy kernels ask for it at every query (a copy of every feasible cell's
        # tip height each time was most of the cost of a single-cell label, issue 16)
        return np.ascontiguousarray(self.points[:, 3, 1])

    def grown(self, extra: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(corners, aabb)`` of the hulls grown by ``extra`` m on every side (the bounding
        boxes grown by √2·extra and a hair, which keeps them conservative)."""
        if extra == 0:
            return self.corners, self.aabb
        corners = self.corners + extra * self.offsets[..., [0, 1, 2, 3, 0, 1, 2, 3], :]
        g = 1.5 * extra + 1e-12
        return np.ascontiguousarray(corners), self.aabb + np.array([-g, g, -g, g])


STENCIL_HAND = (-0.5, -0.25, 0.0, 0.25, 0.5)
"""Hand offsets (in cells, along x1 and x2) at which a cell's Voronoi box is sampled."""
STENCIL_WRIST = (-0.5, 0.0, 0.5)
"""Wrist offsets (in wrist steps): the foil turns rigidly about the hand, so three suffice."""
ARC_SAMPLES = 9
"""Points on each circle of reach (straight arm, and the folded one when ρ ≠ l) across a box."""


def _stencil(limb: Limb, cell_m: float, hand: NDArray[np.float64]
             ) -> list[tuple[NDArray[np.intp], NDArray[np.float64]]]:
    """Hand positions that sample the cells' Voronoi boxes, as ``(cells, hands (m, 2) m)``
    pairs (each for a subset of the cells): a grid of hand offsets, clipped radially into the
    annulus of reach (the part of a box beyond reach holds no configuration), and, for boxes
    that a circle of reach crosses, points of that circle inside the box — where the elbow
    turns fastest (its angle goes as the square root of the distance to the circle)."""
    lo, hi = max(limb.reach_min, 1e-9 * limb.reach_max), limb.reach_max
    half = cell_m / 2
    every = np.arange(len(hand))
    out = []
    for dx in STENCIL_HAND:
        for dy in STENCIL_HAND:
            if dx == dy == 0.0:
                continue
            h = hand + np.array([dx, dy]) * cell_m
            rad = np.hypot(h[:, 0], h[:, 1])
            clipped = np.clip(rad, lo, hi * (1 - 1e-12))
            out.append((every, h * (clipped / np.where(rad > 0, rad, 1.0))[:, None]))
    dist = np.hypot(hand[:, 0], hand[:, 1])
    for radius in sorted({hi * (1 - 1e-12), lo * (1 + 1e-12)}):
        if radius < half:
            continue  # a circle smaller than a cell: the grid samples it
        near = np.flatnonzero(np.abs(dist - radius) <= half * np.sqrt(2))
        if not len(near):
            continue
        centre_angle = np.arctan2(hand[near, 1], hand[near, 0])
        spread = np.arcsin(min(1.0, 1.5 * half / radius))
        for f in np.linspace(-1.0, 1.0, ARC_SAMPLES):
            ang = centre_angle + f * spread
            h = radius * np.stack([np.cos(ang), np.sin(ang)], axis=-1)
            inside = (np.abs(h - hand[near]) <= half * (1 + 1e-9)).all(-1)
            out.append((near[inside], h[inside]))
    return out


@lru_cache(maxsize=8)
def _geometry(limb: Limb, r: int, k: int) -> CellGeometry:
    lat = Lattice(limb, r, k)
    idx = np.nonzero(lat.feasible)
    cells = np.flatnonzero(lat.feasible).astype(np.int64)
    geo = box_geometry(limb, lat.hand_grid[idx[0], idx[1]], lat.alphas[idx[2]], lat.cell_m,
                       lat.alpha_step, lat.joints[idx])
    return replace(geo, cells=cells)


def box_geometry(limb: Limb, hand: NDArray[np.float64], alpha: NDArray[np.float64],
                 cell_m: float, alpha_step: float, joints: NDArray[np.float64] | None = None,
                 *, sweep: bool = True) -> CellGeometry:
    """The limb at the centres ``hand (n, 2)`` m, ``alpha (n,)`` rad of boxes of side
    ``cell_m`` (hand) × ``alpha_step`` (wrist), and the hulls its pieces sweep over each box
    (``joints (n, 3)``: the centres' inverse kinematics, computed when None). With
    ``sweep=False`` the hulls are the centre's pieces themselves (no sweep): the test of the
    centre configuration alone. ``cells`` is ``arange(n)``."""
    hand = np.ascontiguousarray(hand, dtype=np.float64).reshape(-1, 2)
    alpha = np.ascontiguousarray(alpha, dtype=np.float64).reshape(-1)
    if joints is None:
        joints = inverse(limb, hand, alpha, check_limits=False)
    centre = forward(limb, joints).points()
    ends0 = piece_ends(centre)
    a0, b0 = ends0[:, :-1], ends0[:, 1:]
    length = np.linalg.norm(b0 - a0, axis=-1, keepdims=True)
    along = (b0 - a0) / np.where(length > 0, length, 1.0)  # (n, P, 2) unit directions
    normal = np.stack([-along[..., 1], along[..., 0]], axis=-1)
    # signed bounds of each end's moves over the stencil (:func:`_stencil`), in the piece's
    # frame: forward/back along it, left/right across it (one-sided near a straight or folded
    # arm: the elbow bends one way only). The centre is in the stencil: all bounds are ≥ 0.
    bounds = np.zeros(along.shape[:-1] + (2, 4))  # (n, P, end, fwd/back/left/right)
    along, normal = np.ascontiguousarray(along), np.ascontiguousarray(normal)

    # small work in one thread (a parallel launch costs more than it saves, _kernels)
    fold = _kernels.sweep_bounds if len(hand) >= SERIAL_BELOW else _kernels.sweep_bounds_serial

    def bound(sub: NDArray[np.intp], q: NDArray[np.float64]) -> None:
        fold(np.ascontiguousarray(q), sub.astype(np.int64), limb.upper_arm, limb.forearm,
              limb.foil, ends0, along, normal, bounds)

    if sweep and len(hand):
        for da in STENCIL_WRIST:  # the centre's hand with the wrist's offsets
            if da != 0.0:
                bound(np.arange(len(hand)), joints + np.array([0.0, 0.0, da * alpha_step]))
        for sub, h in _stencil(limb, cell_m, hand):
            # the arm depends on the hand only: one inverse kinematics per hand offset
            q = inverse(limb, h, alpha[sub], check_limits=False)
            for da in STENCIL_WRIST:
                bound(sub, q + np.array([0.0, 0.0, da * alpha_step]))
    fwd, back, left, right = (bounds[..., i] for i in range(4))
    su = np.array([-1.0, 1.0, 1.0, -1.0])
    sv = np.array([-1.0, -1.0, 1.0, 1.0])
    e, nrm = along[..., None, :], normal[..., None, :]
    corners = []
    for end, pt in ((0, a0), (1, b0)):
        u = np.where(su > 0, fwd[..., end, None], -back[..., end, None])  # (n, P, 4)
        v = np.where(sv > 0, left[..., end, None], -right[..., end, None])
        corners.append(pt[..., None, :] + u[..., None] * e + v[..., None] * nrm)
    hull = np.concatenate(corners, axis=-2)  # (n, P, 8, 2)
    offsets = su[:, None] * e + sv[:, None] * nrm  # (n, P, 4, 2)
    bridge = hull[..., 4:, :] - hull[..., :4, :]
    axes = np.concatenate([e, nrm, np.stack([-bridge[..., 1], bridge[..., 0]], axis=-1)],
                          axis=-2)
    aabb = np.stack([hull[..., 0].min(-1), hull[..., 0].max(-1), hull[..., 1].min(-1),
                     hull[..., 1].max(-1)], axis=-1)
    assert hull.shape[1] == N_PIECES
    c = np.ascontiguousarray
    return CellGeometry(np.arange(len(hand), dtype=np.int64), c(centre), c(hull), c(offsets),
                        c(axes), c(aabb), hand, alpha, float(cell_m), float(alpha_step))


SERIAL_BELOW = 4096
"""Boxes below which :func:`box_geometry` bounds the sweep in one thread (the same numbers;
a parallel launch costs a time slice on loaded cores)."""
SPLIT = 3
"""A refined box is cut into SPLIT³ children (odd: the centre child keeps the centre)."""
REFINE_DEPTH = 0
"""Default levels of subdivision of the boxes whose attack or defence the hull cannot decide
(``refine_depth`` of :func:`occupancy` and :func:`labels_at`). 0 (off) by default: at
r = K = 32 one level costs ~6× the occupancy on static-target and far more on parry-riposte
(the children's geometry, docs/occupancy.md); 2 levels bring the attack cells that have a
touching configuration from 75 % to 95 % (99.6 % within 5 mm) on static-target at r = K = 12."""
REFINED_LABELS = (ATTACK, DEFENCE)
"""The labels that subdivision confirms or removes (hit and block stay conservative)."""
# rank of the labels in LABEL_PRIORITY order (index = label), and back
_RANK = np.array([0, 2, 3, 4, 1], dtype=np.uint8)
_OF_RANK = np.array([FREE, BLOCK, ATTACK, DEFENCE, HIT], dtype=np.uint8)


def children(limb: Limb, hand: NDArray[np.float64], alpha: NDArray[np.float64],
             cell_m: float, alpha_step: float
             ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
    """The SPLIT³ children of boxes centred at ``hand (n, 2)``, ``alpha (n,)`` with sides
    ``cell_m`` × ``alpha_step``: ``(hand (n, S³, 2), alpha (n, S³), keep (n, S³))``. A child
    whose box lies wholly outside the annulus of reach holds no configuration (``keep``
    False); a kept child's centre is moved radially into the annulus (as :func:`_stencil`
    clips its samples), so that its limb exists."""
    off = (np.arange(SPLIT) - (SPLIT - 1) / 2) / SPLIT
    dx, dy, da = (g.ravel() for g in np.meshgrid(off, off, off, indexing="ij"))
    h = hand[:, None, :] + np.stack([dx, dy], axis=-1)[None] * cell_m
    a = alpha[:, None] + da[None] * alpha_step
    lo, hi = max(limb.reach_min, 1e-9 * limb.reach_max), limb.reach_max * (1 - 1e-12)
    rad = np.hypot(h[..., 0], h[..., 1])
    clipped = np.clip(rad, lo, hi)
    keep = np.abs(rad - clipped) <= cell_m / SPLIT * np.sqrt(0.5) + 1e-12
    h = h * (clipped / np.where(rad > 0, rad, 1.0))[..., None]
    return h, a, keep


Classifier = Callable[[CellGeometry, NDArray[np.int64], NDArray[np.int64]], NDArray[np.uint8]]


def _spans(mask: NDArray[np.bool_]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """Per row of ``mask (n, S)``: the first sample set and one past the last (0, 0 if none)."""
    any_ = mask.any(axis=1)
    lo = np.where(any_, np.argmax(mask, axis=1), 0).astype(np.int64)
    hi = np.where(any_, mask.shape[1] - np.argmax(mask[:, ::-1], axis=1), 0).astype(np.int64)
    return lo, hi


def refine(labels: NDArray[np.uint8], geo: CellGeometry, limb: Limb, run: Classifier,
           depth: int = REFINE_DEPTH, *,
           store: tuple[ChildGeometry, NDArray[np.int64]] | None = None) -> NDArray[np.uint8]:
    """Bound the sweep per box: the labels ``(n, S)`` of the boxes of ``geo`` at S samples,
    with the attacks and defences (:data:`REFINED_LABELS`) that the hull alone cannot decide
    replaced by what the box's children find.

    A box's label is confirmed where its centre configuration alone (``sweep=False``) gives
    the same label; elsewhere the box is cut into SPLIT³ children, each with its own (tighter)
    hull, and its label becomes the first in LABEL_PRIORITY of its children's labels,
    themselves refined, ``depth`` levels down. ``run`` labels the boxes of a geometry at the
    S samples (the same scene and time inflation as ``labels``). The hulls at every level
    bound their box's sweep, so a box with a configuration that touches keeps the label; one
    labelled attack or defence has, within the last level's hull extent, a configuration that
    touches (docs/occupancy.md). ``run(geo, lo, hi)`` labels box c only at the samples
    ``lo[c] .. hi[c] − 1`` (free elsewhere): each level is tested only where it matters.
    ``store``: ``(ChildGeometry of the lattice's geometry, the geometry row of each box of
    geo)``: the first level's centre and children geometry come from it (the same arrays,
    computed once per box and kept: :class:`ChildGeometry`)."""
    candidate = np.isin(labels, REFINED_LABELS)
    rows = np.flatnonzero(candidate.any(axis=1))
    if depth <= 0 or not len(rows):
        return labels
    sub = labels[rows]
    if store is None:
        centre_geo = box_geometry(limb, geo.hand[rows], geo.alpha[rows], geo.cell_m,
                                  geo.alpha_step, sweep=False)
    else:
        centre_geo = store[0].centres(limb, store[1][rows])
    centre = run(centre_geo, *_spans(candidate[rows]))
    undecided = candidate[rows] & (sub != centre)
    todo = np.flatnonzero(undecided.any(axis=1))
    if not len(todo):
        return labels
    if store is None:
        hand, alpha, keep = children(limb, geo.hand[rows[todo]], geo.alpha[rows[todo]],
                                     geo.cell_m, geo.alpha_step)
        kids = box_geometry(limb, hand[keep], alpha[keep], geo.cell_m / SPLIT,
                            geo.alpha_step / SPLIT)
    else:
        kids, keep = store[0].children(limb, store[1][rows[todo]])
    lo, hi = _spans(undecided[todo])
    per_kid = np.broadcast_to(np.arange(len(todo))[:, None], keep.shape)[keep]
    kid_labels = refine(run(kids, lo[per_kid], hi[per_kid]), kids, limb, run, depth - 1)
    rank = np.zeros(keep.shape + (labels.shape[1],), dtype=np.uint8)
    rank[keep] = _RANK[kid_labels]
    best = _OF_RANK[rank.max(axis=1)]
    out = labels.copy()
    und = undecided[todo]
    out[rows[todo]] = np.where(und, best, sub[todo])
    return out


_GEOMETRY_ARRAYS = ("points", "corners", "offsets", "axes", "aabb", "hand", "alpha")


class _RowStore:
    """Arrays kept per geometry row, ``per_row`` boxes each (1: the centre; SPLIT³: the
    children, ``keep`` saying which exist), in slots allocated as rows come (doubling)."""

    def __init__(self, n_rows: int, per_row: int) -> None:
        self.slot = np.full(n_rows, -1, dtype=np.int64)
        self.per_row = per_row
        self.count = 0
        self.arrays: dict[str, NDArray] = {}
        self.keep = np.zeros((0, per_row), dtype=bool)

    def missing(self, rows: NDArray[np.int64]) -> NDArray[np.int64]:
        return np.unique(rows[self.slot[rows] < 0])

    def put(self, rows: NDArray[np.int64], geo: CellGeometry, keep: NDArray[np.bool_]) -> None:
        """Keep ``geo``'s boxes (row-major over ``keep (len(rows), per_row)``'s True) for
        ``rows`` (unique, none kept yet)."""
        need = self.count + len(rows)
        cap = len(self.keep)
        if need > cap:
            cap = max(need, 2 * cap, 64)
            grown = {}
            for name in _GEOMETRY_ARRAYS:
                src = getattr(geo, name)
                arr = np.zeros((cap, self.per_row) + src.shape[1:], dtype=src.dtype)
                if name in self.arrays:
                    arr[:self.count] = self.arrays[name][:self.count]
                grown[name] = arr
            keep_all = np.zeros((cap, self.per_row), dtype=bool)
            keep_all[:self.count] = self.keep[:self.count]
            self.arrays, self.keep = grown, keep_all
        slots = np.arange(self.count, need)
        for name in _GEOMETRY_ARRAYS:
            part = self.arrays[name][slots]
            part[keep] = getattr(geo, name)
            self.arrays[name][slots] = part
        self.keep[slots] = keep
        self.count = need
        self.slot[rows] = slots  # last: a reader sees a row only once its arrays are there

    def get(self, rows: NDArray[np.int64], cell_m: float, alpha_step: float
            ) -> tuple[CellGeometry, NDArray[np.bool_]]:
        s = self.slot[rows]
        keep = self.keep[s]
        parts = [np.ascontiguousarray(self.arrays[name][s][keep]) for name in _GEOMETRY_ARRAYS]
        points, corners, offsets, axes, aabb, hand, alpha = parts
        return CellGeometry(np.arange(len(points), dtype=np.int64), points, corners, offsets,
                            axes, aabb, hand, alpha, cell_m, alpha_step), keep


class ChildGeometry:
    """The first level of :func:`refine` for the boxes of one lattice's
    :class:`CellGeometry`, computed once per box and kept: the centre configuration's
    geometry (``box_geometry(sweep=False)``) and the SPLIT³ children's (:func:`children`,
    :func:`box_geometry` at a third of the side). Both depend on the lattice only, not on the
    scene: every map of every scene on that lattice reuses them (they were ~2–4 ms a refined
    cell, most of the lazy refinement's cost, docs/occupancy.md). The arrays are those
    ``refine`` computes without the store (each box's geometry is computed from that box
    alone). Memory: ~38 KB a refined cell (its 27 children). Thread-safe."""

    def __init__(self, geo: CellGeometry) -> None:
        self.geo = geo
        self.lock = threading.Lock()
        self._centre = _RowStore(len(geo.cells), 1)
        self._kids = _RowStore(len(geo.cells), SPLIT ** 3)

    @property
    def cells(self) -> int:
        """Rows whose children are kept."""
        return self._kids.count

    def centres(self, limb: Limb, rows: NDArray[np.int64]) -> CellGeometry:
        """The centre configurations (no sweep) of geometry ``rows``, one box each."""
        rows = np.asarray(rows, dtype=np.int64)
        g = self.geo
        with self.lock:
            missing = self._centre.missing(rows)
        if len(missing):
            c = box_geometry(limb, g.hand[missing], g.alpha[missing], g.cell_m, g.alpha_step,
                             sweep=False)
            with self.lock:
                new = self._centre.slot[missing] < 0
                if new.any():
                    self._centre.put(missing[new], _subset(c, np.flatnonzero(new)),
                                     np.ones((int(new.sum()), 1), dtype=bool))
        with self.lock:
            return self._centre.get(rows, g.cell_m, g.alpha_step)[0]

    def children(self, limb: Limb, rows: NDArray[np.int64]
                 ) -> tuple[CellGeometry, NDArray[np.bool_]]:
        """``(the kept children of geometry rows, row-major; keep (len(rows), SPLIT³))``."""
        rows = np.asarray(rows, dtype=np.int64)
        g = self.geo
        with self.lock:
            missing = self._kids.missing(rows)
        if len(missing):
            hand, alpha, keep = children(limb, g.hand[missing], g.alpha[missing], g.cell_m,
                                         g.alpha_step)
            kids = box_geometry(limb, hand[keep], alpha[keep], g.cell_m / SPLIT,
                                g.alpha_step / SPLIT)
            with self.lock:
                new = self._kids.slot[missing] < 0
                if new.any():
                    # the kids of the rows still missing (another thread may have put some)
                    first = np.concatenate([[0], np.cumsum(keep.sum(axis=1))])
                    pick = np.concatenate([np.arange(first[i], first[i + 1])
                                           for i in np.flatnonzero(new)])
                    self._kids.put(missing[new], _subset(kids, pick.astype(np.int64)),
                                   keep[new])
        with self.lock:
            return self._kids.get(rows, g.cell_m / SPLIT, g.alpha_step / SPLIT)


_CHILDREN: weakref.WeakKeyDictionary[CellGeometry, ChildGeometry] = weakref.WeakKeyDictionary()
_CHILDREN_LOCK = threading.Lock()


def child_geometry(geo: CellGeometry) -> ChildGeometry:
    """The :class:`ChildGeometry` store of a lattice's geometry (one per geometry object,
    kept as long as it is: :func:`cell_geometry` caches it per lattice)."""
    with _CHILDREN_LOCK:
        store = _CHILDREN.get(geo)
        if store is None:
            store = _CHILDREN[geo] = ChildGeometry(geo)
        return store


def cell_geometry(lattice: Lattice) -> CellGeometry:
    """The limb and per-piece tolerances at the feasible cells (cached per limb, r, K)."""
    return _geometry(lattice.limb, lattice.r, lattice.k)


# ----------------------------------------------------------------------------- the scene


@dataclass(frozen=True)
class SceneArrays:
    """The scene at ``n`` time samples, packed for the kernels (see :mod:`._kernels`):
    ``obs (n, m, 2, 2)`` holds the ``m`` obstacles at every sample."""

    times: NDArray[np.float64]
    blade: NDArray[np.float64]
    n_blade: NDArray[np.int64]
    body: NDArray[np.float64]
    has_body: NDArray[np.bool_]
    obs_kind: NDArray[np.int64]
    obs: NDArray[np.float64]


def _blade_windows(scenario: Scenario, parry_time: Parries) -> list[tuple[float, float]]:
    """The intervals (s) in which the blade is in P, given the parries."""
    return [(bp.start_s, bp.end_s) for bp in blade_passes(scenario, parry_time)]


def _overlaps(windows: list[tuple[float, float]], lo: float, hi: float) -> bool:
    return any(w0 < hi and w1 > lo for w0, w1 in windows)


def window_scenes(scenario: Scenario, times: NDArray[np.float64], half: float,
                  parry_time: Parries = None, t_from: float = -math.inf,
                  horizon: float = math.inf) -> list[SceneState]:
    """The scene that stands for each window [t − half, t + half] ∩ [t_from, horizon]: the
    objects at t, and the blade, when one of its passes overlaps the window, at the nearest
    time it is present. (The bounds matter after a parry: the blade leaves at the parry
    instant, and a map starting just after it must not see the blade in its first window.)

    Vectorised with :func:`protocol.scenario.scene_series` (the scenes of a context were a
    third of the live bout's decision, one :func:`scene_relative_to_shoulder` per sample);
    the same scenes, bit for bit, as :func:`window_scenes_reference`."""
    wins = _blade_windows(scenario, parry_time)
    t = np.asarray(times, dtype=float).reshape(-1)
    if len(t) == 0:
        return []
    series = scene_series(scenario, t, parry_time)
    out = [series.state(i) for i in range(len(t))]
    nearest: dict[int, float] = {}
    for i, s in enumerate(out):
        if s.blade is not None:
            continue
        ti = float(t[i])
        lo, hi = max(ti - half, t_from), min(ti + half, horizon)
        near = [min(max(ti, w0), w1) for w0, w1 in wins if w0 <= hi and w1 >= lo]
        if near:
            nearest[i] = min(near, key=lambda x: abs(x - ti))
    if nearest:
        idx = list(nearest)
        blades = scene_series(scenario, np.array([nearest[i] for i in idx]), parry_time)
        for j, i in enumerate(idx):
            s = out[i]
            out[i] = SceneState(t=s.t, body=s.body, blade=blades.state(j).blade,
                                obstacles=s.obstacles)
    return out


def window_scenes_reference(scenario: Scenario, times: NDArray[np.float64], half: float,
                            parry_time: Parries = None, t_from: float = -math.inf,
                            horizon: float = math.inf) -> list[SceneState]:
    """:func:`window_scenes` one sample at a time (:func:`scene_relative_to_shoulder`): its
    reference in the tests."""
    wins = _blade_windows(scenario, parry_time)
    out = []
    for t in times:
        s = scene_relative_to_shoulder(scenario, float(t), parry_time)
        lo, hi = max(t - half, t_from), min(t + half, horizon)
        if s.blade is None:
            near = [min(max(float(t), w0), w1) for w0, w1 in wins if w0 <= hi and w1 >= lo]
            if near:
                tb = min(near, key=lambda x: abs(x - float(t)))
                blade = scene_relative_to_shoulder(scenario, tb, parry_time).blade
                s = SceneState(t=s.t, body=s.body, blade=blade, obstacles=s.obstacles)
        out.append(s)
    return out


def pack_scenes(scenes: list[SceneState]) -> SceneArrays:
    n = len(scenes)
    blade = np.zeros((n, 2, 2))
    n_blade = np.zeros(n, dtype=np.int64)
    body = np.zeros((n, 4))
    has_body = np.zeros(n, dtype=bool)
    for i, s in enumerate(scenes):
        if s.blade is not None:
            n_blade[i] = len(s.blade)
            blade[i, : len(s.blade)] = s.blade
        if s.body is not None:
            has_body[i] = True
            body[i] = s.body
    # the obstacles at every sample: static on the piste, they move relative to a shoulder
    # that footwork carries
    kinds = [k for k, _ in scenes[0].obstacles] if scenes else []
    obs_kind = np.array([_OBS_KIND[k] for k in kinds], dtype=np.int64)
    obs = np.zeros((n, len(kinds), 2, 2))
    for i, s in enumerate(scenes):
        for j, (_, p) in enumerate(s.obstacles):
            obs[i, j, : len(p)] = p
    return SceneArrays(np.array([s.t for s in scenes], dtype=float), blade, n_blade, body,
                       has_body, obs_kind, obs)


# ----------------------------------------------------------------------------- public API


def _check_lattice(scenario: Scenario, lattice: Lattice) -> None:
    limb = scenario.limb_model()
    if limb != lattice.limb:
        raise ValueError(f"lattice: built for {lattice.limb}, the scenario's limb is {limb}")


def object_speeds(scenario: Scenario, t_from: float = 0.0, horizon: float | None = None,
                  parry_time: Parries = None) -> tuple[float, float]:
    """``(blade, body)``: upper bounds of the speed (m/s) of the points of the blade and of the
    body while they are in the plane between ``t_from`` and ``horizon`` (see
    :func:`object_speed`)."""
    end = scenario.horizon_s if horizon is None else horizon
    objs = scenario.objects
    blade = body = 0.0
    # a blade present at a single instant of [t_from, horizon] (parried at t_from) is drawn at
    # its exact position there (:func:`window_scenes`): it needs no allowance for motion
    blade_in = _overlaps(_blade_windows(scenario, parry_time), t_from, end)
    if objs.blade is not None and objs.blade.motion is not None and blade_in:
        pivot = np.asarray(objs.blade.motion.pivot_m)
        reach = max(float(np.hypot(*(np.asarray(p) - pivot))) for p in objs.blade.points_m)
        blade = objs.blade.motion.max_speed(reach)
    parries = [p for p in parry_instants(parry_time) if p <= end]
    react = scenario.after_parry.body_motion
    if react is not None and parries:
        # the reactions to the parries add up while they overlap
        moving = [p for p in parries if p + react.frames[-1].t_s > t_from]
        body = len(moving) * react.max_speed(0.0)
    if not parries or t_from < parries[0] or react is None:
        own = objs.body.motion if objs.body is not None else None
        if own is not None:
            body = max(body, own.max_speed(0.0))
    if scenario.footwork is not None:
        # the maps see the objects relative to the moving shoulder
        walk = scenario.footwork.max_speed()
        body += walk
        if objs.blade is not None and blade_in:
            blade += walk
    return blade, body


def object_speed(scenario: Scenario, t_from: float = 0.0, horizon: float | None = None,
                 parry_time: Parries = None) -> float:
    """Upper bound of the speed (m/s), relative to the shoulder, of any object point present
    between ``t_from`` and ``horizon``: :meth:`Scenario.max_object_speed` (plus the
    footwork's speed: :func:`object_speeds`, :func:`obstacle_speed`) without the blade when
    it is out of the plane all that time (a chained map after a parry), and without the
    body's own motion when the body follows only its reaction to the parry."""
    return max(*object_speeds(scenario, t_from, horizon, parry_time),
               obstacle_speed(scenario))


def obstacle_speed(scenario: Scenario) -> float:
    """Upper bound of the speed (m/s) of the obstacles relative to the shoulder: they stand on
    the piste, so the footwork's fastest speed when there are obstacles and footwork, else 0."""
    if scenario.footwork is None or not scenario.objects.obstacles:
        return 0.0
    return scenario.footwork.max_speed()


def _body_jumps(scenario: Scenario, t_from: float, end: float,
                parry_time: Parries) -> bool:
    """Whether the body jumps at a parry (a reaction script that does not start at offset
    0): then no motion bound holds across that instant."""
    react = scenario.after_parry.body_motion
    if react is None or not any(t_from < p <= end for p in parry_instants(parry_time)):
        return False
    dx, dy, _ = react.pose(0.0)
    return bool(dx != 0.0 or dy != 0.0)


def time_step(scenario: Scenario, lattice: Lattice, span: float, t_from: float = 0.0,
              parry_time: Parries = None) -> tuple[float, int]:
    """``(dt s, N)``: the step of the time samples over ``span`` s from ``t_from`` and their
    number minus one (:func:`object_speed` sets it)."""
    v = object_speed(scenario, t_from, t_from + span, parry_time)
    target = DT_MAX if v == 0 else min(DT_MAX, MOTION_FRACTION * lattice.cell_m / v)
    n = max(1, math.ceil(span / target - 1e-9))
    return span / n, n


def sample_times(scenario: Scenario, lattice: Lattice, t_from: float, horizon: float,
                 dt: float | None = None, parry_time: Parries = None
                 ) -> tuple[NDArray[np.float64], float]:
    """``(times (N + 1,) s, dt s)``: the time samples t_n = t_from + n·dt of :func:`occupancy`,
    the last one exactly ``horizon``; ``dt`` by default from :func:`time_step`."""
    step, n = time_step(scenario, lattice, horizon - t_from, t_from, parry_time)
    if dt is not None:
        if not (dt > 0 and dt <= step * (1 + 1e-9)):
            raise ValueError(f"dt: {dt} s must be positive and at most {step:.4g} s, the step "
                             "that keeps objects from tunnelling between samples")
        n = max(1, math.ceil((horizon - t_from) / dt - 1e-9))
        step = (horizon - t_from) / n
    times = np.asarray(t_from + step * np.arange(n + 1), dtype=np.float64)
    times[-1] = horizon
    return times, step


def labels_at(scenario: Scenario, lattice: Lattice, t: float,
              parry_time: Parries = None, refine_depth: int = REFINE_DEPTH
              ) -> NDArray[np.uint8]:
    """The label of every cell at the instant t (s): ``(2r+1, 2r+1, K)`` uint8, FREE, ATTACK,
    DEFENCE, HIT or BLOCK on feasible cells and OUTSIDE (255) elsewhere.

    Each piece of the limb is inflated by its cell tolerance (no time inflation: one instant);
    ``refine_depth`` levels of subdivision decide the attacks and defences (:func:`refine`).
    """
    _check_lattice(scenario, lattice)
    if not math.isfinite(t):
        raise ValueError(f"t: {t} is not a finite time")
    geo = cell_geometry(lattice)
    sc = pack_scenes([scene_relative_to_shoulder(scenario, float(t), parry_time)])

    def run(g: CellGeometry, lo: NDArray[np.int64], hi: NDArray[np.int64]
            ) -> NDArray[np.uint8]:
        return _kernels.label_span(g.corners, g.axes, g.aabb, g.tip_y, sc.blade, sc.n_blade,
                                   sc.body, sc.has_body, sc.obs_kind, sc.obs, lo, hi)

    n = len(geo.cells)
    lab = refine(run(geo, np.zeros(n, np.int64), np.ones(n, np.int64)), geo, lattice.limb, run,
                 refine_depth)
    out = np.full(lattice.size, OUTSIDE, dtype=np.uint8)
    out[geo.cells] = lab[:, 0]
    return out.reshape(lattice.shape)


def occupancy(scenario: Scenario, lattice: Lattice, *, parry_time: Parries = None,
              t_from: float = 0.0, horizon: float | None = None,
              dt: float | None = None, refine_depth: int = REFINE_DEPTH) -> Occupancy:
    """The occupancy of every cell from ``t_from`` to ``horizon`` (s) as closed intervals.

    Args:
        scenario: the situation (its limb must be the lattice's).
        lattice: Λ.
        parry_time: the scene after a parry at this time (s), for second-order maps.
        t_from: first time, s (a chained map starts at its parry: ``t_from = parry_time``).
        horizon: last time, s; the scenario's ``horizon_s`` by default.
        dt: the time step, s; by default the one of :func:`time_step` (no tunnelling). A
            larger step is refused.
        refine_depth: levels of subdivision of the boxes whose attack or defence the hull
            cannot decide (:func:`refine`; 0: the hull alone).

    Returns:
        :class:`brain.lattice.Occupancy` (the time convention is in the module's docstring);
        ``height``/``lethality`` hold, for attack intervals, the touched height fraction and
        L (:meth:`Body.lethality_at`) at the interval's first sample.
    """
    _check_lattice(scenario, lattice)
    end = scenario.horizon_s if horizon is None else float(horizon)
    if not (math.isfinite(t_from) and math.isfinite(end) and end > t_from):
        raise ValueError(f"horizon: {end} s must be a finite time after t_from = {t_from} s")
    times, step = sample_times(scenario, lattice, t_from, end, dt, parry_time)
    half = step / 2
    extra = object_speed(scenario, t_from, end, parry_time) * half
    geo = cell_geometry(lattice)
    sc = pack_scenes(window_scenes(scenario, times, half, parry_time, t_from, end))
    jumps = _body_jumps(scenario, t_from, end, parry_time)
    v_blade, v_body = object_speeds(scenario, t_from, end, parry_time)

    def run(g: CellGeometry, lo: NDArray[np.int64], hi: NDArray[np.int64]
            ) -> NDArray[np.uint8]:
        hull, aabb = g.grown(extra)
        if jumps:
            return _kernels.label_span(hull, g.axes, aabb, g.tip_y, sc.blade, sc.n_blade,
                                       sc.body, sc.has_body, sc.obs_kind, sc.obs, lo, hi)
        # time coherence: an object far from a cell is not tested again until it can have
        # come near (same labels, fewer tests)
        return _kernels.label_span_coherent(hull, g.axes, aabb, sc.blade, sc.n_blade,
                                            sc.body, sc.has_body, sc.obs_kind, sc.obs,
                                            v_blade * step, v_body * step,
                                            obstacle_speed(scenario) * step, lo, hi)

    n = len(geo.cells)
    labels = refine(run(geo, np.zeros(n, np.int64), np.full(n, len(times), np.int64)), geo,
                    lattice.limb, run, refine_depth)
    counts = _kernels.count_runs(labels)
    offsets = np.zeros(lattice.size + 1, dtype=np.int64)
    per_cell = np.zeros(lattice.size, dtype=np.int64)
    per_cell[geo.cells] = counts
    np.cumsum(per_cell, out=offsets[1:])
    m = int(offsets[-1])
    t_start, t_end = np.empty(m), np.empty(m)
    label, height = np.empty(m, dtype=np.uint8), np.empty(m)
    _kernels.fill_runs(labels, offsets[geo.cells], times, half, t_from, end, geo.tip_y,
                       sc.body, t_start, t_end, label, height)
    body = scenario.objects.body
    leth = np.full(m, np.nan)
    if body is not None:
        att = np.isfinite(height)
        leth[att] = body.lethality_at(height[att])
    return Occupancy(offsets=offsets, t_start=t_start, t_end=t_end, label=label, horizon=end,
                     height=height, lethality=leth)


# ----------------------------------------------------------------------------- lazy labels


@lru_cache(maxsize=8)
def _rows(limb: Limb, r: int, k: int) -> NDArray[np.int64]:
    lat = Lattice(limb, r, k)
    rows = np.full(lat.size, -1, dtype=np.int64)
    rows[_geometry(limb, r, k).cells] = np.arange(len(_geometry(limb, r, k).cells))
    return rows


@dataclass(frozen=True, eq=False)
class LazyScene:
    """The occupancy of :func:`occupancy`, not computed: what it needs to label any cell at
    any time on demand, with the same result (docs/occupancy.md, "Lazy labels").

    The scene is sampled at the very times of the eager occupancy (:func:`sample_times`, the
    blade of :func:`window_scenes`, the hulls grown by the same ``extra``); a query labels
    only the samples whose windows it meets, so a map tests only the cells it reaches, each
    around its own arrival. Use it wherever an :class:`~brain.lattice.Occupancy` is read at a
    few (cell, time) pairs: ``brain.gcm.fast.march(scene=...)``, :meth:`label_at`,
    :meth:`lethality_at`. Times are scene seconds, ``shift`` added (as
    ``brain.planning.context.shifted`` adds it to an occupancy's intervals).

    Attributes:
        geometry: the lattice's :class:`CellGeometry` (scene-independent, cached per lattice).
        row_of: ``(lattice.size,)`` int64, the geometry row of each flat cell (−1 infeasible).
        scene: the scene at the samples; times: ``(N + 1,)`` the samples, s, before ``shift``
            (those of :func:`sample_times`).
        half: half the time step, s; t_from, end: the eager occupancy's first and last time.
        extra: the hulls' growth for the motion within a window, m.
        shift: s added to every time; body: the scenario's body (its lethality profile).
        free: per geometry row, samples known free (the lazy time coherence).
        refined: ``{depth: {geometry row: (first sample, labels)}}``, the refined labels
            (:func:`refine_windows`) of the rows refined so far over one contiguous range of
            samples each; like ``free``, shared by every map, thread and shifted copy.
    """

    geometry: CellGeometry
    row_of: NDArray[np.int64]
    scene: SceneArrays
    times: NDArray[np.float64]
    half: float
    t_from: float
    end: float
    extra: float
    shift: float = 0.0
    body: object = None
    motion_steps: tuple[float, float, float] = (0.0, 0.0, 0.0)
    jumps: bool = True
    free: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    refined: dict[int, dict[int, tuple[int, NDArray[np.uint8]]]] = field(default_factory=dict)

    @cached_property
    def runs(self) -> NDArray[np.int64]:
        """``(N + 1, 4)``: for each sample, the first and last sample of the run of samples
        with the same blade presence (``n_blade``) through it, then the same for the body."""
        out = np.empty((len(self.times), 4), dtype=np.int64)
        for j, v in enumerate((self.scene.n_blade, self.scene.has_body.astype(np.int64))):
            idx = np.arange(len(v))
            start = np.ones(len(v), dtype=bool)
            start[1:] = v[1:] != v[:-1]
            first = np.maximum.accumulate(np.where(start, idx, 0))
            end = np.ones(len(v), dtype=bool)
            end[:-1] = v[1:] != v[:-1]
            last = np.minimum.accumulate(np.where(end, idx, len(v))[::-1])[::-1]
            out[:, 2 * j], out[:, 2 * j + 1] = first, last
        return out

    @cached_property
    def yseg(self) -> NDArray[np.int64]:
        """``(N + 1,)`` for each sample, the first sample from which the body's height range
        (y_lo, y_hi) has stayed what it is there: an attack's height (of its interval's first
        sample) is then the one at any sample of the interval after that."""
        y = self.scene.body[:, 2:4]
        change = np.ones(len(y), dtype=bool)
        change[1:] = (y[1:] != y[:-1]).any(axis=1)
        return np.maximum.accumulate(np.where(change, np.arange(len(y)), 0)).astype(np.int64)

    @property
    def horizon(self) -> float:
        """The last time it knows, s (an :class:`Occupancy`'s ``horizon``)."""
        return self.end + self.shift

    def shifted(self, dt: float) -> LazyScene:
        """The same scene ``dt`` seconds later."""
        return replace(self, shift=self.shift + dt)

    def kernel_args(self) -> tuple:
        """The tuple ``lz`` of the lazy kernels (:mod:`._kernels`), with fresh scratch arrays
        (one tuple per thread: the kernels write the grown hulls of the last cell there)."""
        g, sc = self.geometry, self.scene
        step = 2.0 * self.half if self.half > 0 else 1.0
        par = np.array([self.half, self.t_from, self.end, self.extra, self.shift, step,
                        *self.motion_steps, 0.0 if self.jumps else 1.0])
        return (g.corners, g.offsets, g.axes, g.aabb, g.tip_y, self.row_of, sc.blade,
                sc.n_blade, sc.body, sc.has_body, sc.obs_kind, sc.obs, self.times, par,
                np.zeros((N_PIECES, 8, 2)), np.zeros((N_PIECES, 4)),
                np.full(1, -1, dtype=np.int64), self.yseg, self.runs, self.free)

    def refined_csr(self, depth: int) -> tuple[NDArray[np.int64], NDArray[np.int64],
                                               NDArray[np.int64], NDArray[np.uint8]]:
        """The refined labels kept (``refined[depth]``) as ``refined=`` of
        :func:`brain.gcm.fast.march`: ``(first, offset, count, labels)``, per flat cell
        (−1, 0, 0 where none)."""
        size = len(self.row_of)
        first = np.full(size, -1, dtype=np.int64)
        off = np.zeros(size, dtype=np.int64)
        count = np.zeros(size, dtype=np.int64)
        known = dict(self.refined.get(depth, {}))  # a snapshot: other threads may add
        if not known:
            return first, off, count, np.zeros(0, np.uint8)
        rows = np.fromiter(known.keys(), dtype=np.int64, count=len(known))
        cells = self.geometry.cells[rows]
        parts = list(known.values())
        first[cells] = np.fromiter((p[0] for p in parts), np.int64, count=len(parts))
        count[cells] = np.fromiter((len(p[1]) for p in parts), np.int64, count=len(parts))
        off[cells] = np.concatenate([[0], np.cumsum(count[cells])[:-1]])
        return first, off, count, np.concatenate([p[1] for p in parts])

    def label_at(self, cell: int, t: float) -> int:
        """The label of flat cell ``cell`` at scene time t (:meth:`Occupancy.label_at`)."""
        return int(_kernels.lazy_point(self.kernel_args(), int(cell), float(t))[0])

    def points(self, cells: NDArray[np.int64], times: NDArray[np.float64]
               ) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
        """``(labels, heights)`` of flat ``cells[i]`` at scene ``times[i]``: the label and the
        attack height fraction (NaN otherwise) of the first eager interval holding that time."""
        return _kernels.lazy_points(self.kernel_args(),
                                    np.ascontiguousarray(cells, dtype=np.int64),
                                    np.ascontiguousarray(times, dtype=np.float64))

    def lethality_at(self, cells: NDArray[np.int64], times: NDArray[np.float64]
                     ) -> NDArray[np.float64]:
        """L of the interval that flat ``cells[i]`` is in at scene ``times[i]``, NaN where it
        is in none or in one that is not an attack (an :class:`Occupancy`'s ``lethality``)."""
        _, height = self.points(cells, times)
        leth = np.full(len(height), np.nan)
        if self.body is not None:
            att = np.isfinite(height)
            leth[att] = self.body.lethality_at(height[att])  # type: ignore[attr-defined]
        return leth


def lazy_scene(scenario: Scenario, lattice: Lattice, *, parry_time: Parries = None,
               t_from: float = 0.0, horizon: float | None = None,
               dt: float | None = None) -> LazyScene:
    """What :func:`occupancy` with the same arguments would label, ready to be labelled on
    demand (:class:`LazyScene`): the same sample times, scenes and hull growth; no label is
    computed here. Only the hulls' own bound (``refine_depth`` 0) is offered lazily."""
    _check_lattice(scenario, lattice)
    end = scenario.horizon_s if horizon is None else float(horizon)
    if not (math.isfinite(t_from) and math.isfinite(end) and end > t_from):
        raise ValueError(f"horizon: {end} s must be a finite time after t_from = {t_from} s")
    times, step = sample_times(scenario, lattice, t_from, end, dt, parry_time)
    half = step / 2
    extra = object_speed(scenario, t_from, end, parry_time) * half
    sc = pack_scenes(window_scenes(scenario, times, half, parry_time, t_from, end))
    v_blade, v_body = object_speeds(scenario, t_from, end, parry_time)
    geo = cell_geometry(lattice)
    # each row's samples known free (empty: lo 1 > hi 0), shared by every map on this scene
    free = np.full(len(geo.cells), 1 << 32, dtype=np.int64)
    return LazyScene(geometry=geo,
                     row_of=_rows(lattice.limb, lattice.r, lattice.k), scene=sc, times=times,
                     half=half,
                     t_from=float(t_from), end=end, extra=float(extra),
                     body=scenario.objects.body,
                     motion_steps=(v_blade * step, v_body * step,
                                   obstacle_speed(scenario) * step),
                     jumps=_body_jumps(scenario, t_from, end, parry_time), free=free)


REFINE_CHUNK = 64
"""Cells refined together by :func:`refine_windows` (bounds its work arrays: a chunk's
children × its samples)."""


def _subset(geo: CellGeometry, rows: NDArray[np.int64]) -> CellGeometry:
    """The rows ``rows`` of a geometry (``cells`` renumbered 0 .. len − 1)."""
    return CellGeometry(np.arange(len(rows), dtype=np.int64), geo.points[rows],
                        geo.corners[rows], geo.offsets[rows], geo.axes[rows], geo.aabb[rows],
                        geo.hand[rows], geo.alpha[rows], geo.cell_m, geo.alpha_step)


def _window_samples(scene: LazyScene, t_lo: NDArray[np.float64], t_hi: NDArray[np.float64]
                    ) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """The first and last sample whose windows meet each [t_lo[i], t_hi[i]] (scene time)."""
    # the samples' windows (fill_runs' floats, then the shift): s meets [lo, hi] iff its
    # window starts at or before hi and ends at or after lo
    start = np.maximum(scene.times - scene.half, scene.t_from) + scene.shift
    end = np.minimum(scene.times + scene.half, scene.end) + scene.shift
    s_hi = np.searchsorted(start, np.asarray(t_hi, float), side="right") - 1
    s_lo = np.searchsorted(end, np.asarray(t_lo, float), side="left")
    # a query between two samples' windows (s_lo = s_hi + 1, a rounding): both samples
    s_lo, s_hi = np.minimum(s_lo, s_hi), np.maximum(s_lo, s_hi)
    s_lo = np.clip(s_lo, 0, len(start) - 1)
    s_hi = np.clip(s_hi, 0, len(start) - 1)
    return s_lo.astype(np.int64), s_hi.astype(np.int64)


def _refined_samples(scene: LazyScene, limb: Limb, rows: NDArray[np.int64],
                     lo: NDArray[np.int64], hi: NDArray[np.int64], depth: int,
                     store: ChildGeometry | None) -> list[NDArray[np.uint8]]:
    """The refined labels of geometry ``rows[i]`` at its samples ``lo[i] .. hi[i] − 1``
    (:func:`refine` ``depth`` levels over the lazy scene's own samples and hull growth)."""
    sc = scene.scene
    out: list[NDArray[np.uint8]] = [np.zeros(0, np.uint8)] * len(rows)
    order = np.argsort(lo, kind="stable")
    for c0 in range(0, len(order), REFINE_CHUNK):
        idx = order[c0:c0 + REFINE_CHUNK]
        a, b = int(lo[idx].min()), int(hi[idx].max())
        part = SceneArrays(sc.times[a:b], sc.blade[a:b], sc.n_blade[a:b], sc.body[a:b],
                           sc.has_body[a:b], sc.obs_kind, sc.obs[a:b])

        def run(g: CellGeometry, lo: NDArray[np.int64], hi: NDArray[np.int64],
                part: SceneArrays = part) -> NDArray[np.uint8]:
            hull, aabb = g.grown(scene.extra)
            return _kernels.label_span_serial(hull, g.axes, aabb, g.tip_y, part.blade,
                                              part.n_blade, part.body, part.has_body,
                                              part.obs_kind, part.obs,
                                              np.ascontiguousarray(lo, np.int64),
                                              np.ascontiguousarray(hi, np.int64))

        geo = _subset(scene.geometry, rows[idx])
        labels = refine(run(geo, lo[idx] - a, hi[idx] - a), geo, limb, run, depth,
                        store=None if store is None else (store, rows[idx]))
        for j, i in enumerate(idx):
            out[i] = labels[j, lo[i] - a:hi[i] - a]
    return out


def refine_windows(scene: LazyScene, limb: Limb, cells: NDArray[np.int64],
                   t_lo: NDArray[np.float64], t_hi: NDArray[np.float64],
                   depth: int = 1, *, cache: bool = True,
                   stats: dict[str, int] | None = None) -> NDArray[np.uint8]:
    """The label of each flat cell ``cells[i]`` over the scene-time window
    [t_lo[i], t_hi[i]] with its attacks and defences refined ``depth`` levels
    (:func:`refine`): the label first in LABEL_PRIORITY over the samples whose windows meet
    it — what the eager ``occupancy(..., refine_depth=depth)`` gives there (docs/occupancy.md,
    "Refinement where the maps freeze").

    Only those samples of those cells are labelled: the lazy counterpart of the eager
    subdivision, for the few cells a map freezes (:func:`brain.gcm.refined_march`).

    ``cache`` (default): each cell's refined label per sample is kept in the scene
    (``LazyScene.refined``, shared by its shifted copies, every map and thread on it: the
    label at a sample depends on the cell and the sample only), one contiguous range of
    samples per cell, extended as windows ask for more; and the first level's geometry comes
    from the lattice's :class:`ChildGeometry` (shared by every scene). The labels are those
    of ``cache=False``, which computes everything afresh (the reference). ``stats``: its
    ``"computed"`` grows by the cells whose samples were not all kept yet."""
    cells = np.asarray(cells, dtype=np.int64)
    out = np.zeros(len(cells), dtype=np.uint8)
    if not len(cells):
        return out
    s_lo, s_hi = _window_samples(scene, t_lo, t_hi)
    rows_all = scene.row_of[cells]
    if (rows_all < 0).any():
        raise ValueError("cells: refine_windows needs feasible cells")
    if not cache:
        got = _refined_samples(scene, limb, rows_all, s_lo, s_hi + 1, depth, None)
        for i, lab in enumerate(got):
            out[i] = _OF_RANK[_RANK[lab].max()]
        return out
    known = scene.refined.setdefault(depth, {})
    # per row, the samples its windows ask for (the hull of them, if it is asked twice)
    uniq, inv = np.unique(rows_all, return_inverse=True)
    need_lo = np.full(len(uniq), np.iinfo(np.int64).max)
    need_hi = np.zeros(len(uniq), dtype=np.int64)
    np.minimum.at(need_lo, inv, s_lo)
    np.maximum.at(need_hi, inv, s_hi + 1)
    p_row, p_lo, p_hi, p_at = [], [], [], []  # the pieces to compute, and where they go
    entries: dict[int, tuple[int, NDArray[np.uint8]]] = {}
    for u, row in enumerate(uniq.tolist()):
        lo, hi = int(need_lo[u]), int(need_hi[u])
        e = known.get(row)
        if e is None or hi < e[0] or lo > e[0] + len(e[1]):
            # nothing kept, or a range apart from this one: start afresh
            e = (lo, np.zeros(0, np.uint8))
            pieces = [(lo, hi, 0)]
        else:
            a, b = e[0], e[0] + len(e[1])
            pieces = [(lo, a, -1)] if lo < a else []
            if hi > b:
                pieces.append((b, hi, 1))
        entries[row] = e
        for plo, phi, side in pieces:
            p_row.append(row)
            p_lo.append(plo)
            p_hi.append(phi)
            p_at.append(side)
    if p_row:
        got = _refined_samples(scene, limb, np.array(p_row, np.int64), np.array(p_lo, np.int64),
                               np.array(p_hi, np.int64), depth, child_geometry(scene.geometry))
        for row, plo, side, lab in zip(p_row, p_lo, p_at, got, strict=True):
            a, labs = entries[row]
            if side == 0:
                entries[row] = (plo, lab)
            elif side < 0:
                entries[row] = (plo, np.concatenate([lab, labs]))
            else:
                entries[row] = (a, np.concatenate([labs, lab]))
        for row in set(p_row):
            known[row] = entries[row]  # one assignment: a reader sees the old or the new
        if stats is not None:
            stats["computed"] = stats.get("computed", 0) + len(set(p_row))
    parts = [entries[row] for row in uniq.tolist()]
    first = np.array([p[0] for p in parts], dtype=np.int64)
    size = np.array([len(p[1]) for p in parts], dtype=np.int64)
    base = np.concatenate([[0], np.cumsum(size)[:-1]]).astype(np.int64)
    ranks = _RANK[np.concatenate([p[1] for p in parts])]
    begin = base[inv] + s_lo - first[inv]
    return _OF_RANK[_segment_max(ranks, begin, base[inv] + s_hi + 1 - first[inv])]


def _segment_max(values: NDArray[np.uint8], begin: NDArray[np.int64], end: NDArray[np.int64]
                 ) -> NDArray[np.uint8]:
    """``values[begin[i]:end[i]].max()`` for each i (every segment non-empty)."""
    # reduceat over (begin, end) pairs: the odd segments (end_i .. begin_i+1) are dropped; a
    # sentinel keeps every index inside the array
    padded = np.concatenate([values, np.zeros(1, values.dtype)])
    idx = np.empty(2 * len(begin), dtype=np.int64)
    idx[0::2], idx[1::2] = begin, end
    return np.maximum.reduceat(padded, idx)[0::2]
