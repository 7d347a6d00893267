"""Anytime two-step planning for the live bout (issue 16, part 3): a parry first, the riposte
while the arm moves.

The offline strategy (:func:`brain.planning.plan_two_step`) evaluates the second-order map of
every cell of D1 before choosing (seconds at r = K = 32). A fencer that has 250 ms to react
cannot wait for that, so the live bout splits the same pipeline in two stages:

1. **The parry** (:meth:`AnytimePlanner.parry`): compile the context on the predicted scene
   (the lattice and its cell geometry are warm, :func:`warm_lattice`), compute the first map
   M1, rank the cells λ1 of D1 by a cheap screen computed from M1 alone (:func:`screen_d1`),
   and verify them in that order with :func:`brain.planning.legs.parry_leg` (the same
   continuous-time checks as the offline chooser) until one executes. Its leg — the motion
   from the arm's configuration to λ1, the hold, the contact — can be streamed at once.
2. **The riposte** (:meth:`AnytimePlanner.riposte`): while the arm moves to the parry, the
   second-order map M2(λ1) from the chosen parry on the exact scene after its contact
   (:func:`brain.planning.chooser.extend_with`), and its attacks tried in
   :func:`brain.planning.chooser.riposte_order` with :func:`brain.planning.legs.attack_leg`
   (:func:`brain.planning.chooser.first_executable`): the chain, joined, as a
   :class:`brain.planning.result.Plan`.

The screen (stated, cheap, from M1 only; no second-order map):

* **held contact** — the limb held at λ1's configuration from the instant M1 reaches it for
  the parry's follow-through (:data:`brain.planning.legs.FOLLOW_THROUGH_S`), sampled every
  :data:`SCREEN_STEP_S`, first touches the blade with the foil (not the arm), with the
  bodies' thickness. A parry leg ends by holding at its cell, so a cell that fails this
  rarely makes its contact (the check the offline chooser's earliest candidates fail most);
  cells that fail are still tried, after those that pass.
* **estimated riposte time** T̂(λ1) — the least time from λ1 to an attack cell of M1 at the
  limb's speeds (the larger of the hand's distance over the hand speed and the wrist's turn
  over the wrist speed). Eq 22's imminence is 1 − T(λ1)/max T, and versatility grows with the
  attack cells within reach, so a parry close to the opponent's body scores well on both
  (measured on parry-riposte.yaml: Spearman ρ ≈ 0.96 between −T̂ and eq 25 "opening" over D1,
  docs/anytime.md). Ties: the earlier parry first.

Its maps test the scene as the offline planner did before issue 14 A/B: each cell at its
arrival instant, on its hull (:data:`LIVE_MAPS`), not the swept test and refinement
(:data:`brain.planning.context.OFFLINE_MAPS`), which cost seconds per map against the bout's
250 ms (measured: :data:`LIVE_MAPS`), whatever the offline default.

What the screen loses against the exhaustive choice is measured, not assumed: the benchmark
``bench/bench_fence.py`` and ``tests/brain/test_anytime.py`` compare eq 25 of the chosen λ1
with the exhaustive plan's, both read from the exhaustive evaluation of D1 on the same
predicted scenario (on the same instant maps).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from functools import partial
from typing import Any

import numpy as np
from numpy.typing import NDArray

from brain._numba import kernel
from brain.contact import (
    FOIL_FIRST,
    UPPER_ARM,
    physical_tolerance,
    pieces,
    point_segment_distance,
    segment_distance,
)
from brain.contact_kernels import blade_piece_distance
from brain.fitness import ATTRIBUTE_THRESHOLD, PRESETS, Motivation
from brain.gcm import MapResult, compute_map
from brain.handspace.occupancy import cell_geometry
from brain.lattice import DEFENCE, Lattice
from brain.planning.chooser import (
    DEFAULT_MAX_TRIES,
    AttackLeg,
    _choose_level,
    extend_with,
    root,
)
from brain.planning.context import (
    DEEP_PARRY,
    INSTANT_MAPS,
    Cell,
    PlanningContext,
    check_lattice_size,
)
from brain.planning.legs import FOLLOW_THROUGH_S, Leg, Rejection, attack_leg, parry_leg
from brain.planning.result import ChainTrajectory, Plan, join
from protocol.kinematics import JOINT_NAMES, Limb, forward
from protocol.scenario import Keyframes, Scenario, scene_series

LIVE_MAPS = INSTANT_MAPS
"""The live planner's maps: each cell tested at its arrival instant, on its hull
(``window=0``, ``refine_depth=0``), given explicitly whatever the offline default
(:data:`brain.planning.context.DEFAULT_MAPS`), not :data:`brain.planning.context.OFFLINE_MAPS`
(the swept test, the frozen cells refined). Measured (docs/occupancy.md, "The offline default,
tried"): at r = K = 32 a refined map on a new
scene costs seconds (renewed-attack's M1 ~4 s in a fresh process, each reaction map after a
parry 9–12 s) against the lazy instant M1's ~0.1–0.15 s, far beyond the bout's 250 ms; and
the swept test without the refinement loses whole pieces of D1 whose first cell is
hull-only (renewed-attack's low line), so it is not taken alone either. The cost is a map
that may tunnel where an object is faster than the wave (issue 14 A) and over-inflated
attack and defence boxes at the edge of reach (issue 14 B); every leg is still verified in
continuous time on the exact limb before it is streamed. (The riposte budget is
:attr:`AnytimePlanner.count_speed_refusals`, False in :func:`live_planner`.)"""

SCREEN_STEP_S = 0.01
"""Sampling of the held-contact screen, s."""
PARRY_HORIZON_S = 1.2
"""How far ahead of its start the anytime first map looks, s: parries later than this after
the deadline are not considered (the prediction is then an extrapolation of 1.5 s or more,
and a blade may leave before: the predictor cannot know when a pass ends). The map of the
whole bout reaches up to the whole lattice; this one stops sooner — at r = K = 32 the first
map's median went from 173 to 95 ms in ``bench_fence`` (load ~4), with the same parries on the
shipped scenarios (docs/anytime.md)."""
RIPOSTE_HORIZON_S = 1.0
"""How far ahead of the parry the anytime second-order map looks, s: the riposte must be
streamed before the parry's points run out, and a riposte later than this after the parry is
not one (the same map where it reaches; eq 23's lethality and the riposte order by imminence
are unchanged on the attacks it keeps)."""
LIVE_PARRY_HOLD_S = 0.06
"""How long the live parry holds its cell after its planned contact before the riposte
leaves, s (the offline legs: :data:`brain.planning.legs.AFTER_CONTACT_S`, 10 ms). Against a
live Avatar the arm runs 20–40 ms behind the plan (measured, docs/anytime.md): with 10 ms the
riposte pulled the foil away before it reached the blade, and PyBullet never saw the parry."""

LIVE_PARRY_DEPTH = DEEP_PARRY
"""The fraction of the contact distance (the foil's radius plus the blade's) at which the live
parry must also meet the blade (:attr:`PlanningContext.parry_depth`), and at which the screen
asks for a held contact. A parry that only touches at the full distance grazes: the arm tracks
its stream a few mm off, and the blade passes. Measured on ``bench_fence``'s 22 situations at
r = K = 32 (``bench.parry_depth``, load ~1.7): asking for no depth, 17 parries, of which 7 are
still made at half the distance and 5 at a quarter; with 0.5, 17 parries, 16 made at half the
distance (the 17th is the fallback graze of :meth:`AnytimePlanner.parry`) and 7 at a quarter,
the first parry tried passing in 15; the parry stage's median 35 ms against 26 ms. Over real
processes every parry streamed in time was then made in PyBullet (9 of 9; docs/anytime.md)."""

LIVE_RIPOSTE_MARGIN_M = 0.03
"""How much further back than predicted the live riposte must still hit the opponent's body
after the parry, m (:func:`retreated`). The prediction cannot see the reaction to a parry,
and its prior is that the body stops there (:func:`brain.predict.predicted_scenario`); a
parried opponent steps back (the paper's situation, ``parry-riposte.yaml``: 3 cm in 1 s, the
riposte horizon :data:`RIPOSTE_HORIZON_S`), and a step the predictor extrapolates for up to
0.5 s may end sooner. Measured on the 20 opponents of ``tests/e2e/test_live_bouts.py``:
3 of the 5 ripostes planned without a margin missed the true body by 0.9–1.5 cm (its step
back after the parry) and one by 2.7 cm (a step in that ended before the predictor's
extrapolation); docs/anytime.md."""
# the pieces of :func:`brain.contact.pieces`: the arm's, then the foil's
_ARM = slice(UPPER_ARM, FOIL_FIRST)
_FOIL = slice(FOIL_FIRST, None)


def warm_lattice(limb: Limb, r: int, k: int) -> Lattice:
    """The lattice of ``limb`` at (r, K) with what every context on it shares computed now:
    the feasible cells, their joints, and the per-cell geometry of the lazy labels (cached per
    (limb, r, K) by :mod:`brain.handspace.occupancy`; ~2 s at r = K = 32). Keep it: the next
    :meth:`PlanningContext.compile` on it is then cheap."""
    check_lattice_size(r, k)
    lat = Lattice(limb, r, k)
    _ = lat.feasible, lat.joints, lat.hand_grid, lat.alphas
    cell_geometry(lat)
    return lat


@dataclass
class Screen:
    """The ranking of D1 by the module's screen.

    Attributes:
        d1: ``(n, 3)`` the cells of D1; arrival ``(n,)`` G_λ0(λ1), s since M1's start.
        held_contact: ``(n,)`` whether the held limb meets the blade with the foil first.
        riposte_estimate: ``(n,)`` T̂(λ1), s (inf when M1 has no attack cell).
        order: indices into ``d1``, the order in which the parries are tried.
    """

    d1: NDArray[np.int64]
    arrival: NDArray[np.float64]
    held_contact: NDArray[np.bool_]
    riposte_estimate: NDArray[np.float64]
    order: NDArray[np.int64]

    def cell(self, i: int) -> Cell:
        return (int(self.d1[i, 0]), int(self.d1[i, 1]), int(self.d1[i, 2]))


def _held_inputs(ctx: PlanningContext, d1: NDArray[np.int64], arrival: NDArray[np.float64],
                 hold_s: float, step_s: float
                 ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64],
                            NDArray[np.bool_], int] | None:
    """(piece starts (n, P, 2), ends, blade (n·m, k, 2), present (n·m,), m) of the screen, the
    blade sampled at each cell's own instants; None when no blade is in the plane then."""
    lat = ctx.lattice
    offsets = np.arange(0.0, hold_s + 1e-9, step_s)
    times = ctx.t0 + (arrival[:, None] + offsets[None, :]).ravel()
    series = scene_series(ctx.scenario, times, ctx.parries or None)
    if series.blade is None or not series.present.any():
        return None
    pts = forward(lat.limb, lat.joints[tuple(d1.T)]).points()  # (n, 4, 2)
    start, end = pieces(pts)  # (n, P, 2)
    return (np.ascontiguousarray(start), np.ascontiguousarray(end),
            np.ascontiguousarray(series.blade, dtype=np.float64),
            np.ascontiguousarray(series.present), len(offsets))


@kernel
def _held_kernel(start: NDArray[np.float64], end: NDArray[np.float64],
                 blade: NDArray[np.float64], present: NDArray[np.bool_],
                 tol: NDArray[np.float64], m: int, foil_first: int
                 ) -> NDArray[np.bool_]:  # pragma: no cover - compiled
    n, n_pieces = start.shape[0], start.shape[1]
    out = np.zeros(n, dtype=np.bool_)
    for c in range(n):
        for j in range(m):
            s = c * m + j
            if not present[s]:
                continue
            foil = False
            arm = False
            for q in range(n_pieces):
                if blade_piece_distance(blade, s, start, end, c, q) <= tol[q]:
                    if q >= foil_first:
                        foil = True
                    else:
                        arm = True
            if foil or arm:
                out[c] = foil and not arm
                break
    return out


def held_contact(ctx: PlanningContext, d1: NDArray[np.int64], arrival: NDArray[np.float64],
                 hold_s: float = FOLLOW_THROUGH_S[DEFENCE], step_s: float = SCREEN_STEP_S,
                 depth: float = 1.0) -> NDArray[np.bool_]:
    """The held-contact screen (:func:`held_contact_reference`), compiled: the same
    answer, a loop that stops at each cell's first touch."""
    if len(d1) == 0:
        return np.zeros(0, dtype=bool)
    got = _held_inputs(ctx, d1, arrival, hold_s, step_s)
    if got is None:
        return np.zeros(len(d1), dtype=bool)
    start, end, blade, present, m = got
    return _held_kernel(start, end, blade, present, depth * physical_tolerance(), m, FOIL_FIRST)


def held_contact_reference(ctx: PlanningContext, d1: NDArray[np.int64],
                           arrival: NDArray[np.float64],
                           hold_s: float = FOLLOW_THROUGH_S[DEFENCE],
                           step_s: float = SCREEN_STEP_S, depth: float = 1.0
                           ) -> NDArray[np.bool_]:
    """``(n,)`` for each cell of ``d1`` reached at ``arrival`` (s since the context's first
    map started): whether the limb held at the cell's configuration over
    [arrival, arrival + hold_s] first touches the blade with its foil (the blade within the
    pieces' radii plus its own, :func:`brain.contact.physical_tolerance`, times ``depth``),
    not with the arm. The blade only: the body and obstacles are the leg's verification's
    business. Plain NumPy (:mod:`brain.contact`'s distances), the reference of
    :func:`held_contact`."""
    n = len(d1)
    if n == 0:
        return np.zeros(0, dtype=bool)
    got = _held_inputs(ctx, d1, arrival, hold_s, step_s)
    if got is None:
        return np.zeros(n, dtype=bool)
    start, end, blade, present, m = got
    a = np.repeat(start, m, axis=0)
    b = np.repeat(end, m, axis=0)
    if blade.shape[1] == 1:
        d = point_segment_distance(blade[:, None, 0], a, b)
    else:
        d = segment_distance(a, b, blade[:, None, 0], blade[:, None, 1])
    near = (d <= depth * physical_tolerance()[None, :]) & present[:, None]
    foil = near[:, _FOIL].any(-1).reshape(n, m)
    arm = near[:, _ARM].any(-1).reshape(n, m)
    touched = foil | arm
    first = np.argmax(touched, axis=1)
    rows = np.arange(n)
    return touched.any(axis=1) & foil[rows, first] & ~arm[rows, first]


def riposte_estimate(ctx: PlanningContext, m1: MapResult, d1: NDArray[np.int64]
                     ) -> NDArray[np.float64]:
    """``(n,)`` T̂(λ1), s: the least time from each cell of ``d1`` to an attack cell of M1 in
    the maps' own metric, a straight move at the scenario's speeds (τ = hypot(|Δhand| / v,
    |Δα| / ω), as :func:`brain.trajectory._metric`); inf when M1 has no attack cell."""
    lat = ctx.lattice
    a1 = np.argwhere(m1.attack)
    if len(a1) == 0 or len(d1) == 0:
        return np.full(len(d1), np.inf)
    speeds = ctx.scenario.speeds
    hand = lat.hand_grid[d1[:, 0], d1[:, 1]] / speeds.hand_m_s
    alpha = lat.alphas[d1[:, 2]] / speeds.wrist_rad_s
    target = lat.hand_grid[a1[:, 0], a1[:, 1]] / speeds.hand_m_s
    talpha = lat.alphas[a1[:, 2]] / speeds.wrist_rad_s
    out = np.empty(len(d1))
    for lo in range(0, len(d1), 256):  # bounded memory: 256 × |A1| at a time
        hi = min(lo + 256, len(d1))
        dx = hand[lo:hi, None, 0] - target[None, :, 0]
        dy = hand[lo:hi, None, 1] - target[None, :, 1]
        da = alpha[lo:hi, None] - talpha[None, :]
        out[lo:hi] = np.sqrt((dx * dx + dy * dy + da * da).min(axis=1))
    return out


def screen_d1(ctx: PlanningContext, m1: MapResult) -> Screen:
    """D1 of ``m1`` ranked by the module's screen: cells with a held contact first, each group
    by the estimated riposte time, then the earlier parry. With a parry depth below 1
    (:attr:`PlanningContext.parry_depth`) a held contact must also be made, foil first, at
    that fraction of the contact distance (the check the parry's leg will have to pass); the
    cells held at the full distance only come next, then the others."""
    d1 = np.argwhere(m1.defence).astype(np.int64)
    arrival = m1.arrival[tuple(d1.T)].astype(np.float64) if len(d1) else np.zeros(0)
    touched = held_contact(ctx, d1, arrival)
    held = touched.copy()
    if ctx.parry_depth < 1.0:
        held &= held_contact(ctx, d1, arrival, depth=ctx.parry_depth)
    est = riposte_estimate(ctx, m1, d1)
    # the deep held contacts, then those that only touch (the grazes the planner falls back
    # on when no parry is deep enough), then the rest
    level = held.astype(np.int64) + touched.astype(np.int64)
    order = np.lexsort((arrival, est, -level)).astype(np.int64)
    return Screen(d1, arrival, held, est, order)


def retreated(scenario: Scenario, margin_m: float, over_s: float = RIPOSTE_HORIZON_S
              ) -> Scenario:
    """``scenario`` with the opponent's body further back: it comes no nearer (along −x1)
    than where it stands at t = 0 (a step in the prediction extrapolates may end sooner),
    and from the first parry on it steps back ``margin_m`` in ``over_s`` at a constant speed,
    then holds, on top of its own reaction (``after_parry.body_motion``): the scene the live
    riposte must also hit (:data:`LIVE_RIPOSTE_MARGIN_M`). The blade unchanged.

    Raises:
        ValueError: naming ``margin_m`` or ``over_s`` when out of range.
    """
    if not (np.isfinite(margin_m) and margin_m >= 0):
        raise ValueError(f"margin_m: {margin_m} must be a finite distance >= 0, m")
    if not (np.isfinite(over_s) and over_s > 0):
        raise ValueError(f"over_s: {over_s} must be a positive duration, s")
    after = scenario.after_parry
    own = after.body_motion
    # the sum of two piecewise-linear motions is piecewise linear on the union of their knots
    knots = np.unique(np.concatenate([[0.0, over_s],
                                      [] if own is None else [f.t_s for f in own.frames]]))
    dx, dy, angle = ((np.zeros_like(knots),) * 3 if own is None else own.poses(knots))
    back = margin_m * np.clip(knots / over_s, 0.0, 1.0)
    motion: dict[str, Any] = {
        "kind": "keyframes",
        "pivot_m": [0.0, 0.0] if own is None else [own.pivot_m[0], own.pivot_m[1]],
        "frames": [{"t_s": float(t), "offset_m": [float(x + d), float(y)], "angle_rad": float(a)}
                   for t, x, y, a, d in zip(knots, dx, dy, angle, back, strict=True)]}
    data = scenario.model_dump()
    data["after_parry"] = {**after.model_dump(), "body_motion": motion}
    body = scenario.objects.body
    if body is not None and isinstance(body.motion, Keyframes):
        frames = [{**f.model_dump(), "offset_m": [max(f.offset_m[0], body.motion.frames[0]
                                                      .offset_m[0]), f.offset_m[1]]}
                  for f in body.motion.frames]
        data["objects"]["body"]["motion"] = {**body.motion.model_dump(), "frames": frames}
    return Scenario.model_validate(data)


@dataclass
class ParryChoice:
    """Stage 1: the chosen parry, or none.

    Attributes:
        context, m1, screen: what it was chosen on.
        index: into ``screen.d1`` (−1: none executed); leg: its verified leg.
        tried: parries verified; rejected: why the others were refused.
        shallow: the parry only grazes (below).
        timings: seconds per stage ("compile_s", "first_map_s", "screen_s", "parry_s",
            "total_s").
    """

    context: PlanningContext
    m1: MapResult
    screen: Screen
    index: int
    leg: Leg | None
    tried: int
    rejected: list[Rejection] = field(default_factory=list)
    timings: dict[str, float] = field(default_factory=dict)
    shallow: bool = False
    """Whether the parry only grazes: no parry tried met the blade at the planner's
    :attr:`~AnytimePlanner.parry_depth`, and this one, the first that failed only that
    check, is taken rather than none (its rejection stays in ``rejected``)."""

    @property
    def cell(self) -> Cell | None:
        return None if self.index < 0 else self.screen.cell(self.index)

    def trajectory(self) -> ChainTrajectory | None:
        """The parry leg alone as a joined motion (scene time from the context's 0): what can
        be streamed before the riposte is chosen. Its ``hit_time_s`` is NaN (none yet)."""
        if self.leg is None:
            return None
        tp = self.leg.contact_time
        assert tp is not None
        return join([self.leg.trajectory], (tp,), float("nan"))


@dataclass
class AnytimePlanner:
    """The two stages of the module's docstring, on one warm lattice kept across bouts.

    Args:
        lattice: from :func:`warm_lattice` (the brain's limb at its r and K).
        parry_horizon_s: the first map's horizon (:data:`PARRY_HORIZON_S`; None: the
            scenario's whole horizon, as the offline M1).
        riposte_horizon_s: the second-order map's (:data:`RIPOSTE_HORIZON_S`; None: the
            context's span, as the offline M2).
        parry_hold_s: how long the parry holds after its contact (:data:`LIVE_PARRY_HOLD_S`).
        motivation: eq 25's weights for the riposte's order (and the fitness it reports).
        joint_speed_limits: (shoulder, elbow, wrist) rad/s every leg must keep.
        max_tries: parries verified at most, and ripostes per parry.
        count_speed_refusals: whether a riposte refused for a joint's speed counts among
            the ``max_tries`` (:attr:`PlanningContext.count_speed_refusals`; the live bout:
            False, :data:`LIVE_OPTIONS`).
        riposte_margin_m: the riposte must also hit the body this much further back after
            the parry (:func:`retreated`; 0: no second check, as offline; the live bout:
            :data:`LIVE_RIPOSTE_MARGIN_M`).
        parry_depth: the fraction of the contact distance at which the parry must also meet
            the blade (:attr:`PlanningContext.parry_depth`; 1, as offline; the live bout:
            :data:`LIVE_PARRY_DEPTH`).
    """

    lattice: Lattice
    motivation: Motivation = field(default_factory=lambda: PRESETS["opening"])
    joint_speed_limits: Sequence[float] | None = None
    max_tries: int = DEFAULT_MAX_TRIES
    threshold: float = ATTRIBUTE_THRESHOLD
    parry_horizon_s: float | None = PARRY_HORIZON_S
    riposte_horizon_s: float | None = RIPOSTE_HORIZON_S
    parry_hold_s: float = LIVE_PARRY_HOLD_S
    count_speed_refusals: bool = True
    riposte_margin_m: float = 0.0
    parry_depth: float = 1.0

    def context(self, scenario: Scenario) -> PlanningContext:
        if scenario.limb_model() != self.lattice.limb:
            raise ValueError("scenario: its limb is not the warm lattice's")
        # the instant test on the hulls (LIVE_MAPS), whatever the offline default: LIVE_MAPS
        return PlanningContext.compile(scenario, self.lattice,
                                       joint_speed_limits=self.joint_speed_limits,
                                       labels="lazy", window=LIVE_MAPS.window,
                                       refine_depth=LIVE_MAPS.refine_depth,
                                       count_speed_refusals=self.count_speed_refusals,
                                       parry_depth=self.parry_depth,
                                       parry_crisp_s=LIVE_MAPS.parry_crisp_s,
                                       order=LIVE_MAPS.order)

    def first_map(self, ctx: PlanningContext) -> MapResult:
        """M1, looking :attr:`parry_horizon_s` ahead (None: the context's whole span). The
        march is Dijkstra's: a shorter horizon gives the same arrival and labels to every
        cell it reaches, and stops sooner (the map of the whole bout labels up to the whole
        lattice, ~45,000 cells at r = K = 32)."""
        span = ctx.span_s if self.parry_horizon_s is None else min(ctx.span_s,
                                                                    self.parry_horizon_s)
        return compute_map(ctx.lattice, ctx.occ1, ctx.scenario.speeds, ctx.start, t0=ctx.t0,
                           horizon=ctx.t0 + span, solver=ctx.solver, window=ctx.window,
                           refine_depth=ctx.refine_depth, order=ctx.order)

    def parry(self, scenario: Scenario, give_up_at: float | None = None) -> ParryChoice:
        """Stage 1 (the module's docstring).

        ``give_up_at``: a ``time.monotonic()`` instant after which no more parries are tried
        (a rejection "deadline" says so; a graze found before is still taken): the live
        bout's, so that a search finding nothing ends while a parry could still be streamed
        (measured before it: 0.84 s once, lunging, against the bout's 0.25 s)."""
        t_all = t = time.perf_counter()
        ctx = self.context(scenario)
        timings = {"compile_s": time.perf_counter() - t}
        t = time.perf_counter()
        m1 = self.first_map(ctx)
        timings["first_map_s"] = time.perf_counter() - t
        t = time.perf_counter()
        screen = screen_d1(ctx, m1)
        timings["screen_s"] = time.perf_counter() - t
        t = time.perf_counter()
        rejected: list[Rejection] = []
        index, leg, tried, grazing = -1, None, 0, -1
        for i in screen.order[:self.max_tries]:
            if give_up_at is not None and time.monotonic() > give_up_at:
                rejected.append(Rejection("parry 1", ctx.start, "deadline",
                                          f"the search ran out of time after {tried} tried"))
                break
            tried += 1
            got = parry_leg(ctx, m1, screen.cell(int(i)), ctx.occ1, ctx.parries, "parry 1",
                            self.parry_hold_s)
            if isinstance(got, Rejection):
                rejected.append(got)
                if got.check == "depth":
                    grazing = int(i) if grazing < 0 else grazing
                    if not screen.held_contact[i]:
                        # past the cells the screen held deep: the rest are held at the full
                        # distance at best, so the first graze is taken now (measured: going
                        # on through max_tries found no deeper parry, and took 1.3 s)
                        break
                continue
            index, leg = int(i), got
            break
        shallow = False
        if leg is None and grazing >= 0:
            # none meets the blade that deep: the first that grazes it, rather than no parry
            # at all (a graze may still be made; an arm that stands still is hit). Its leg is
            # made again without the depth check (one leg, the only extra cost)
            got = parry_leg(replace(ctx, parry_depth=1.0), m1, screen.cell(grazing), ctx.occ1,
                            ctx.parries, "parry 1", self.parry_hold_s)
            if not isinstance(got, Rejection):
                index, leg, shallow = grazing, got, True
        timings["parry_s"] = time.perf_counter() - t
        timings["total_s"] = time.perf_counter() - t_all
        return ParryChoice(ctx, m1, screen, index, leg, tried, rejected, timings, shallow)

    def riposte(self, choice: ParryChoice, give_up_at: float | None = None,
                cancel: Callable[[], bool] | None = None) -> Plan:
        """Stage 2: the chain through the chosen parry (:class:`Plan`, ``best`` −1 when no
        riposte executes or there was no parry). Its ``features`` and ``compound`` are over
        this one parry: eq 25's imminence and versatility are relative to the other cells of
        D1, which the anytime planner does not evaluate, so compare chains by the exhaustive
        evaluation's fitness at the chosen cell (docs/anytime.md).

        ``give_up_at``: a ``time.monotonic()`` instant after which no more ripostes are tried
        (a rejection "deadline" says so): the live bout's, when the riposte could no longer
        be streamed before the parry's points run out. With :attr:`riposte_margin_m`, each
        riposte must also hit :func:`retreated`'s body (check "margin"). ``cancel``: once it
        answers true, no more ripostes are tried either (the bout re-plans)."""
        t = time.perf_counter()
        attack: AttackLeg | None = None  # the chooser's attack_leg
        if self.riposte_margin_m > 0:
            attack = partial(attack_leg,
                             also_on=retreated(choice.context.scenario, self.riposte_margin_m))
        stop = None
        if give_up_at is not None or cancel is not None:
            def stop() -> bool:
                return ((give_up_at is not None and time.monotonic() > give_up_at)
                        or (cancel is not None and cancel()))
        ctx, m1 = choice.context, choice.m1
        timings = {f"parry_{k}": v for k, v in choice.timings.items()}
        rejected = list(choice.rejected)
        level = []
        if choice.leg is not None and choice.cell is not None:
            level = [extend_with(ctx, root(ctx, m1), choice.cell, choice.leg,
                                 self.riposte_horizon_s)]
        timings["second_map_s"] = time.perf_counter() - t
        plan = _choose_level(ctx, self.motivation, 2, m1, None, level, False, self.threshold,
                             self.max_tries, rejected, timings, attack=attack, stop=stop)
        plan.timings["riposte_s"] = time.perf_counter() - t
        return plan

    def plan(self, scenario: Scenario) -> tuple[ParryChoice, Plan]:
        """Both stages at once (the tests and the benchmark)."""
        choice = self.parry(scenario)
        return choice, self.riposte(choice)



def live_planner(lattice: Lattice, joint_speed_limits: Sequence[float] | None = None
                 ) -> AnytimePlanner:
    """The planner of the live bout (``brain fence``, ``bench_fence``) on a warm lattice: the
    defaults of :class:`AnytimePlanner` are the offline pipeline's (the tests compare the
    two); live, ripostes refused for a joint's speed (cheap: a check on the extracted leg)
    do not use up the tries, each riposte keeps its margin (:data:`LIVE_RIPOSTE_MARGIN_M`),
    and each parry meets the blade at :data:`LIVE_PARRY_DEPTH` of the contact distance."""
    return AnytimePlanner(lattice, joint_speed_limits=joint_speed_limits,
                          count_speed_refusals=False, riposte_margin_m=LIVE_RIPOSTE_MARGIN_M,
                          parry_depth=LIVE_PARRY_DEPTH)


def lead_in(trajectory: ChainTrajectory, limb: Limb, joints: Sequence[float], t_from: float,
            limits: Sequence[float] | None = None) -> ChainTrajectory:
    """The chain preceded by the arm's own configuration ``joints`` (rad) at scene time
    ``t_from`` (s, before the chain's first sample): what is streamed, so that its first
    point is where the arm stands (the Avatar requires it). The plan starts at the centre of
    λ0, the cell nearest the arm; the straight move there must keep ``limits`` (rad/s).

    Raises:
        ValueError: naming ``t_from`` when it is not before the chain, or the joint whose
            speed the lead-in would exceed.
    """
    q0 = np.asarray(joints, dtype=float).reshape(3)
    t1 = float(trajectory.t_s[0])
    if not t_from < t1:
        raise ValueError(f"t_from: {t_from:.4f} s is not before the chain's start "
                         f"{t1:.4f} s")
    if limits is not None:
        need = np.abs(trajectory.joints_rad[0] - q0) / (t1 - t_from)
        fast = need > np.asarray(limits, dtype=float)
        if fast.any():
            j = int(np.argmax(fast))
            raise ValueError(f"t_from: the lead-in to the plan's start asks "
                             f"{need[j]:.2f} rad/s of the {JOINT_NAMES[j]}, above its limit")
    hand = np.asarray(forward(limb, q0).hand, dtype=float).reshape(2)
    return ChainTrajectory(np.concatenate([[t_from], trajectory.t_s]),
                           np.concatenate([q0[None], trajectory.joints_rad]),
                           np.concatenate([hand[None], trajectory.hand_m]),
                           np.concatenate([[q0[2]], trajectory.alpha_rad]),
                           trajectory.parry_times_s, trajectory.hit_time_s)
