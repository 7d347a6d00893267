"""The planning context: what every map of a strategy shares, compiled once.

A :class:`PlanningContext` holds, for one (scenario, lattice, parries) situation, the limb
(resolved once), the lattice, the start cell λ0, the first occupancy and the reaction
occupancies after parries (:class:`ReactionOccupancies`, which owns its cache), the solver and
the joint speed limits. Every stage of the pipeline (legs, the evaluation of D1, the chooser)
reads them from here rather than asking the scenario again.

Second-order maps need the scene after a parry at their own instant. Once the opponent's own
script has ended, that scene depends on the instant only through a shift in time, and one
reaction occupancy serves them all exactly (:func:`shift_invariant_from`). Before that, parry
instants are rounded down to bins in which the body moves by at most a quarter of a cell
(:func:`auto_bin`); the chosen chain is always re-planned on the exact reaction
(:meth:`ReactionOccupancies.exact`).
"""

from __future__ import annotations

import enum
import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Final

import numpy as np
from numpy.typing import NDArray

from brain.gcm import (
    MapResult,
    SpeedsLike,
    compute_map,
    fast,
    scenario_start,
    spacing,
    start_cell_of,
)
from brain.handspace import occupancy
from brain.handspace.occupancy import LazyScene, lazy_scene
from brain.lattice import Lattice, Occupancy
from protocol.errors import SettingsError
from protocol.kinematics import Limb
from protocol.scenario import Scenario, parry_instants

log = logging.getLogger(__name__)

Cell = tuple[int, int, int]
SOLVERS = ("fast", "wave")
LABELS = ("auto", "lazy", "eager")
"""How the maps learn the scene. ``"lazy"``: each map labels the cells it reaches when it
reaches them (:class:`brain.handspace.occupancy.LazyScene`); ``"eager"``: the occupancy of
the whole lattice is computed first (the network needs it); ``"auto"``, the fast solver's
default: lazy for the first map and for the maps re-planned one at a time (the chosen
chain's, the beam's), and for each reaction scene of the evaluation of D1 by how many
second-order maps share it (:data:`AUTO_EAGER_MAPS`): one eager occupancy, with its time
coherence over the whole lattice, costs less than labelling the ~47,000 reached cells of each
of many maps, and more than doing so for a few (docs/occupancy.md). Every choice gives the
same maps."""

AUTO_EAGER_MAPS = 8
"""With ``labels="auto"``, a reaction scene that at least this many second-order maps share is
an eager occupancy, one that fewer share a lazy scene: at r = K = 32 on two cores an eager
reaction occupancy costs ~0.7–1 s and labelling lazily adds ~0.1 s to each map that uses it
(docs/occupancy.md), so the break-even is near 8 maps."""


@dataclass(frozen=True)
class MapOptions:
    """How the maps of a plan test the scene, how much the riposte search may refuse, and
    how deep a parry must meet the blade: the options of issue 14 A and B
    (docs/occupancy.md) and of the parries that only graze (docs/anytime.md).

    Attributes:
        window: the fast solver's occupancy test of a cell (``compute_map(window=)``): None,
            over the time the front takes to cross it (``fast.crossing_half_time``: an object
            faster than the wave cannot tunnel through the wall of effective objects); 0, at
            its arrival instant alone.
        refine_depth: levels of subdivision of the cells M1 and the re-planned maps freeze as
            attack or defence (``compute_map(refine_depth=)`` on lazy scenes): boxes whose
            hull touches an object but whose configurations may not are cut into 3×3×3
            children; 0: the hulls alone (over-inflated at the edge of reach).
        count_speed_refusals: whether a riposte refused for a joint's speed counts against
            ``max_tries``. The riposte search tries the attacks in one fixed order either way,
            so False never changes a riposte the budget would have found; it only goes on past
            the budget where the cheap speed refusals (the straight arm at the edge of reach)
            would have spent it.
        parry_depth: the fraction of the contact distance at which every parry must also
            meet the blade (:attr:`PlanningContext.parry_depth`; 1, a touch is enough).
        parry_crisp_s: the longest a parry asked for a depth may take from its first touch
            to that depth, s (:attr:`PlanningContext.parry_crisp_s`; None, no bound).
        order: the fast solver's upwind update (``compute_map(order=)``): 1, first order;
            2, second order (the detours around objects ~0.7 % too long where first order
            makes them ~3 %, for ~30–45 % more time per march: docs/solvers.md).
    """

    window: float | None
    refine_depth: int
    count_speed_refusals: bool
    parry_depth: float = 1.0
    parry_crisp_s: float | None = None
    order: int = 1


DEEP_PARRY = 0.5
"""The parry depth the swept maps (:data:`OFFLINE_MAPS`) and the live planner
(:data:`brain.planning.anytime.LIVE_PARRY_DEPTH`) ask for: the centre lines of the foil and
the blade within half the sum of their radii. A parry made only at the full distance grazes,
and the arm, a few mm off its plan, misses it: the swept maps' advance-riposte parry
(41, 9, 2) did so in PyBullet; asked for this depth they choose (38, 10, 3) (docs/anytime.md,
"How deep the parries meet the blade")."""


CRISP_PARRY_S = 0.04
"""How soon after its first touch a parry of the offline maps must reach :data:`DEEP_PARRY`,
s. Where the held foil stands a few mm off its plan (the arm's steady error), the contact
moves by that offset over the relative speed of foil and blade; the depth's margin is half
the contact distance (4.5 mm), so a parry deep within 40 ms of its first touch is made
within ~40 ms of its planned instant. Without it, renewed-attack's first parry was met by a
blade creeping onto the foil (first touch 1.067 s, half depth 1.159 s) and PyBullet saw it
at 1.140 s (docs/occupancy.md, "The offline default")."""


OFFLINE_MAPS = MapOptions(window=None, refine_depth=1, count_speed_refusals=False,
                          parry_depth=DEEP_PARRY, parry_crisp_s=CRISP_PARRY_S, order=2)
"""The right maps (issue 14 A, B and C), and the offline default (:data:`DEFAULT_MAPS`): the
swept test (no tunnelling), the frozen cells refined one level (the attack and defence boxes
really touch), the speed refusals outside the riposte budget (together they give
renewed-attack's three-motif chain back), parries that meet the blade at
:data:`DEEP_PARRY` of the contact distance within :data:`CRISP_PARRY_S` of their first touch
(a graze, or a blade creeping onto the foil, was made in PyBullet late or not at all), and
the second-order update (detours around objects as long as they are, not ~3 % longer).
Slower than :data:`INSTANT_MAPS` (parry-riposte's two-step ~1.6×, renewed-attack's beam ~5×);
``--occupancy instant`` of ``brain strategy``, ``run``, ``memory learn`` asks for those.
Where a solver or labelling cannot take an option it falls back, stated by
:func:`resolve_map_options` (docs/occupancy.md, "The offline default")."""

INSTANT_MAPS = MapOptions(window=0.0, refine_depth=0, count_speed_refusals=True,
                          parry_depth=1.0, parry_crisp_s=None, order=1)
"""Each cell tested at its arrival instant, on its hull, by the first-order update; every
riposte refusal counted; a
parry that touches the blade is enough (on the hulls, most of D1's fittest cells never make
contact at all, and the chooser by fitness ran out of tries before a deep one: on a predicted
parry-riposte at r = K = 32, 105 of the first 120 never touched, docs/anytime.md): the
maps of the live anytime planner (:mod:`brain.planning.anytime`, 250 ms to decide) and of
the memory at scale (:data:`brain.families.FAMILY_MAPS`), the offline default before 17 Dec
2026. They may tunnel where an object outruns the wave and over-inflate the
attack and defence cells at the edge of reach (issue 14 A, B)."""

DEFAULT_MAPS = OFFLINE_MAPS
"""The maps the planner's entry points use unless told otherwise (:data:`DEFAULT`): the one
place that holds the offline default (docs/occupancy.md, "The offline default")."""


class Preset(enum.Enum):
    """The type of :data:`DEFAULT` (a default that is not a value of the option)."""

    DEFAULT = "default"


DEFAULT: Final = Preset.DEFAULT
"""The default of ``window``, ``refine_depth``, ``count_speed_refusals``, ``parry_depth``,
``parry_crisp_s`` and ``order`` in the planner's entry points: :data:`DEFAULT_MAPS`' value,
as :func:`resolve_map_options` applies it."""


def resolve_map_options(solver: str, labels: str,
                        window: float | None | Preset = DEFAULT,
                        refine_depth: int | Preset = DEFAULT,
                        count_speed_refusals: bool | Preset = DEFAULT,
                        parry_depth: float | Preset = DEFAULT,
                        parry_crisp_s: float | None | Preset = DEFAULT,
                        order: int | Preset = DEFAULT) -> MapOptions:
    """The options a plan's maps run with: each given one as given, each left at
    :data:`DEFAULT` from :data:`DEFAULT_MAPS`, or from :data:`INSTANT_MAPS` where the solver
    or the labelling cannot take the default whole (never an error for a default): the
    network (``solver="wave"``) has no swept test merged and no refinement, and the
    refinement is of lazy scenes (``labels="eager"``). The default's parts go together — a
    deep parry is found by fitness on refined boxes, not on the hulls (docs/anytime.md) — so
    such a plan takes the instant maps for all of them."""
    base = DEFAULT_MAPS if solver == "fast" and labels != "eager" else INSTANT_MAPS
    if window is DEFAULT:
        window = base.window
    if refine_depth is DEFAULT:
        refine_depth = base.refine_depth
    if count_speed_refusals is DEFAULT:
        count_speed_refusals = base.count_speed_refusals
    if parry_depth is DEFAULT:
        parry_depth = base.parry_depth
    if parry_crisp_s is DEFAULT:
        parry_crisp_s = base.parry_crisp_s
    if order is DEFAULT:
        order = base.order
    assert not isinstance(window, Preset) and not isinstance(refine_depth, Preset)
    assert not isinstance(count_speed_refusals, Preset) and not isinstance(parry_depth, Preset)
    assert not isinstance(parry_crisp_s, Preset) and not isinstance(order, Preset)
    return MapOptions(window, int(refine_depth), bool(count_speed_refusals), float(parry_depth),
                      None if parry_crisp_s is None else float(parry_crisp_s), int(order))


def astuple_options(o: MapOptions
                    ) -> tuple[float | None, int, bool, float, float | None, int]:
    """``(window, refine_depth, count_speed_refusals, parry_depth, parry_crisp_s, order)`` of
    ``o``."""
    return (o.window, o.refine_depth, o.count_speed_refusals, o.parry_depth, o.parry_crisp_s,
            o.order)


def label_window(lattice: Lattice, speeds: SpeedsLike, window: float | None) -> float:
    """The half-width, s, over which a map with the occupancy test ``window`` labelled its
    cells (``compute_map(window=)``): 0 for the instant test, the cell's crossing half-time
    for the swept one (None)."""
    if window is not None:
        return float(window)
    return fast.crossing_half_time(*spacing(lattice, speeds))


SceneLabels = Occupancy | LazyScene
"""What a map is computed on: the eager occupancy or the lazy scene (the same map)."""

REACTION_START_S = 1e-6
"""The scene after a parry starts this long after its instant: at the instant itself the
parried blade is still in the plane (it leaves *at* the parry), and a second map starting there
must not see it."""

MAX_LATTICE_SIDE = 128
"""The largest r and K a scenario file may ask for (``LatticeSpec``); the CLI's options obey
the same bound and the memory bound of :func:`check_lattice_size`."""
BYTES_PER_CELL = 64
"""What one cell of the lattice costs a map and its occupancy, bytes, counted generously: the
arrival (8), the label (1), the feasibility (1), the march's work arrays (~24) and about two
occupancy intervals (offsets, start, end, label, height, lethality: ~30)."""


def memory_bytes() -> int | None:
    """Physical memory of this machine, bytes (None where the OS does not say)."""
    try:
        import os

        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def check_lattice_size(r: int, k: int, *, workers: int = 1, memory: int | None = None) -> None:
    """The one validation of a lattice's size (r, K), before anything is allocated.

    A lattice has (2r + 1)² · K cells (:class:`brain.lattice.Lattice`). Both sides must lie
    in 4 .. :data:`MAX_LATTICE_SIDE` (a smaller r cannot resolve the limb's reach, and the
    scenario files have the same bound), and the maps that run at once (``workers``) must fit
    in a quarter of the physical memory at :data:`BYTES_PER_CELL` bytes per cell.

    Raises:
        SettingsError: naming the option and the bound it breaks.
    """
    for name, value in (("r", r), ("K", k)):
        if not isinstance(value, int | np.integer) or not 4 <= value <= MAX_LATTICE_SIDE:
            raise SettingsError(f"lattice {name}: {value} must be an integer in 4 .. "
                                f"{MAX_LATTICE_SIDE}")
    cells = (2 * r + 1) ** 2 * k
    total = memory_bytes() if memory is None else memory
    if total is not None:
        need = cells * BYTES_PER_CELL * max(1, workers)
        if need > total // 4:
            raise SettingsError(
                f"lattice r = {r}, K = {k}: {cells:,} cells need about {need / 2**30:.1f} GiB "
                f"for {max(1, workers)} map(s) at once, more than a quarter of this machine's "
                f"{total / 2**30:.1f} GiB; use a smaller r or K")


def make_lattice(scenario: Scenario, r: int | None = None, k: int | None = None, *,
                 workers: int = 1) -> Lattice:
    """The scenario's lattice (its own r and K unless given), validated by
    :func:`check_lattice_size`. ``r = 0`` is refused, never taken for the default."""
    r = scenario.lattice.r if r is None else r
    k = scenario.lattice.k if k is None else k
    check_lattice_size(r, k, workers=workers)
    return Lattice(scenario.limb_model(), r, k)


def as_parries(parries: float | Sequence[float] | None) -> tuple[float, ...]:
    """Parries as a tuple of instants, s (none: the empty tuple)."""
    return tuple(float(p) for p in parry_instants(parries))


def shifted(occ: SceneLabels, dt: float) -> SceneLabels:
    """The same occupancy (or lazy scene) ``dt`` seconds later."""
    if isinstance(occ, LazyScene):
        return occ.shifted(dt)
    return Occupancy(offsets=occ.offsets, t_start=occ.t_start + dt, t_end=occ.t_end + dt,
                     label=occ.label, horizon=occ.horizon + dt, height=occ.height,
                     lethality=occ.lethality)


def shift_invariant_from(scenario: Scenario) -> float:
    """The earliest parry instant from which the scene after a parry depends on the instant
    only through a shift in time (inf: never): the blade leaves at the parry, the body's own
    script has ended, and so has the subject's footwork (the maps see the objects from the
    moving shoulder). From then on one reaction occupancy, shifted, serves every parry instant
    exactly."""
    if scenario.after_parry.blade_exit_s != 0.0:
        return math.inf
    t = 0.0
    body = scenario.objects.body
    if body is not None and body.motion is not None:
        t = float(body.motion.frames[-1].t_s)
    if scenario.footwork is not None:
        t = max(t, float(scenario.footwork.frames[-1].t_s))
    return t


def auto_bin(scenario: Scenario, lattice: Lattice) -> float:
    """The rounding of parry instants before :func:`shift_invariant_from`: the time in which
    the body's own script and the footwork together move the body by a quarter of a cell
    relative to the shoulder (at least 5 ms). The blade plays no part: it leaves the plane at
    the parry, before the second map starts."""
    body = scenario.objects.body
    speed = 0.0 if body is None or body.motion is None else body.motion.max_speed(0.0)
    if scenario.footwork is not None:
        speed += scenario.footwork.max_speed()
    if speed == 0.0:
        return 0.05
    return max(0.005, 0.25 * lattice.cell_m / speed)


def reaction_occupancy(scenario: Scenario, lattice: Lattice,
                       parries: float | Sequence[float], span: float, *,
                       labels: str = "eager") -> SceneLabels:
    """The occupancy after the parries (one instant or several), from just after the last of
    them (:data:`REACTION_START_S`) for ``span`` s; with ``labels="lazy"`` the scene it
    would be computed from (:func:`brain.handspace.occupancy.lazy_scene`)."""
    tp = max(parry_instants(parries))
    make = lazy_scene if labels == "lazy" else occupancy
    return make(scenario, lattice, parry_time=parries, t_from=tp + REACTION_START_S,
                horizon=tp + span)


class ReactionOccupancies:
    """The occupancy after a parry at t_p, for many t_p, computed as few times as possible.

    For t_p at or after :func:`shift_invariant_from` one occupancy is computed and shifted,
    exactly. Before it, parry instants are rounded down to a grid of ``bin_s`` and one
    occupancy is computed per bin. With ``labels="lazy"`` each is a lazy scene (the same
    maps; only its sampling is computed here); ``exact_labels`` is the same choice for the
    exact, unrounded reactions of :meth:`exact` (one map each).
    """

    def __init__(self, scenario: Scenario, lattice: Lattice, span_s: float,
                 bin_s: float | None = None, labels: str = "eager",
                 exact_labels: str | None = None) -> None:
        if bin_s is None:
            bin_s = auto_bin(scenario, lattice)
        self.scenario, self.lattice, self.span_s, self.bin_s = scenario, lattice, span_s, bin_s
        self.labels = labels
        self.exact_labels = labels if exact_labels is None else exact_labels
        self.invariant_from = shift_invariant_from(scenario)
        self._cache: dict[float, SceneLabels] = {}
        self._reference: float | None = None
        self.computed = 0
        self._uses: dict[float, int] = {}

    def _key(self, tp: float) -> float:
        """The parry instant whose scene serves ``tp`` (the reference, or ``tp``'s bin)."""
        if tp >= self.invariant_from:
            return tp if self._reference is None else self._reference
        return math.floor(tp / self.bin_s) * self.bin_s

    def expect(self, tps: Sequence[float]) -> None:
        """Say which parry instants the next maps will ask for: with ``labels="auto"`` a
        scene that serves at least :data:`AUTO_EAGER_MAPS` of them is computed eagerly, the
        others lazily (docs/occupancy.md)."""
        for tp in sorted(tps):  # the reference: the earliest, as :meth:`at` in order takes it
            if tp >= self.invariant_from and self._reference is None:
                self._reference = float(tp)
            k = self._key(float(tp))
            self._uses[k] = self._uses.get(k, 0) + 1

    def _compute(self, tp: float) -> SceneLabels:
        if tp not in self._cache:
            labels = self.labels
            if labels == "auto":
                labels = "eager" if self._uses.get(tp, 0) >= AUTO_EAGER_MAPS else "lazy"
            self._cache[tp] = reaction_occupancy(self.scenario, self.lattice, tp, self.span_s,
                                                 labels=labels)
            self.computed += 1
        return self._cache[tp]

    def at(self, tp: float) -> tuple[SceneLabels, float]:
        """``(occupancy, parry time it stands for)`` for a parry at ``tp``."""
        if tp >= self.invariant_from:
            if self._reference is None:
                self._reference = tp
            base = self._compute(self._reference)
            return shifted(base, tp - self._reference), tp
        b = math.floor(tp / self.bin_s) * self.bin_s
        return self._compute(b), b

    def exact(self, tp: float) -> SceneLabels:
        """The reaction occupancy for exactly ``tp`` (never rounded)."""
        if tp >= self.invariant_from:
            return self.at(tp)[0]
        return reaction_occupancy(self.scenario, self.lattice, tp, self.span_s,
                                  labels=self.exact_labels)


def start_cell(scenario: Scenario, lattice: Lattice) -> Cell:
    """λ0: the feasible cell nearest to the scenario's start configuration."""
    hand, alpha = scenario_start(scenario, lattice.limb)
    return start_cell_of(lattice, hand, alpha)


@dataclass
class PlanningContext:
    """Everything the maps of one strategy share (see the module's docstring).

    Build it with :meth:`compile`. ``parries`` are the parries that have already happened
    before the first map (always a tuple; empty for the offline strategy); ``span_s`` is how
    far each map looks ahead of its own start.

    Attributes:
        scenario, lattice, limb: the situation, Λ, and its limb (resolved once).
        solver: "fast" or "wave" for every map.
        limits: ``(3,)`` joint speed limits, rad/s, that every leg must keep (None: unchecked).
        start: λ0; occ1: the first occupancy (from ``t0`` for ``span_s``), a lazy scene
            when ``labels`` is "lazy"; t0: its start, s.
        reactions: the reaction occupancies after one parry.
        labels: "lazy" or "eager", for the first map and the re-planned ones (:data:`LABELS`;
            the reaction scenes of the D1 evaluation follow ``reactions.labels``).
    """

    scenario: Scenario
    lattice: Lattice
    limb: Limb
    solver: str
    span_s: float
    parries: tuple[float, ...]
    start: Cell
    t0: float
    occ1: SceneLabels
    reactions: ReactionOccupancies
    limits: NDArray[np.float64] | None = None
    labels: str = "eager"
    """"lazy" or "eager": the first map and the re-planned maps (:meth:`reaction`)."""
    timings: dict[str, float] = field(default_factory=dict)
    window: float | None = 0.0
    """The fast solver's occupancy test for every map (``compute_map(window=)``): None, the
    swept test over a cell's crossing time (no tunnelling; :data:`OFFLINE_MAPS`, the default
    of :meth:`compile`); 0 the instant test (:data:`INSTANT_MAPS`)."""
    refine_depth: int = 0
    """Levels of subdivision of the frozen attack and defence cells in the maps computed one
    at a time on lazy scenes (M1, the re-planned ones: ``compute_map(refine_depth=)``); the
    evaluation of D1's second-order maps keeps the hulls. 0: off (:data:`INSTANT_MAPS`);
    :data:`OFFLINE_MAPS` 1 (docs/occupancy.md)."""
    count_speed_refusals: bool = True
    """Whether a riposte refused for a joint's speed counts against ``max_tries``
    (:data:`INSTANT_MAPS` True; :data:`OFFLINE_MAPS`, the default, False). False: only the
    other refusals do, so that the many cells of A at the straight arm, cheap to refuse, do
    not use up the tries before an executable riposte (renewed-attack on refined swept maps:
    the first at rank 65, docs/occupancy.md); at most every cell of A is then tried."""
    parry_hold_s: float | None = None
    """How long every parry leg of the chooser holds after its contact before the next leg,
    s, held still past the follow-through's end if need be (None: the offline
    :data:`brain.planning.legs.AFTER_CONTACT_S`, at most to the follow-through's end). Chains
    learned for the live bout's reflex hold as the live parry does
    (:data:`brain.planning.anytime.LIVE_PARRY_HOLD_S`): the arm runs behind the plan, and a
    parry left at once is never made (docs/memory.md)."""
    parry_depth: float = 1.0
    """The fraction of the contact distance (the foil's radius plus the blade's,
    :func:`brain.contact.physical_tolerance`) at which every parry leg must also meet the
    blade: 1, a touch of the surfaces is enough (a graze); 0.5, the centre lines pass within
    half of it, so that the parry is still made when the arm tracks its plan a few mm off
    (check "depth"). By default :data:`DEFAULT_MAPS`' (1 on the instant hulls,
    :data:`DEEP_PARRY` with the swept maps); the live planner asks for
    :data:`brain.planning.anytime.LIVE_PARRY_DEPTH` (docs/anytime.md)."""
    parry_crisp_s: float | None = None
    """With a :attr:`parry_depth` below 1, the longest a parry may take from its first touch
    to that depth, s (check "crisp"): a blade that creeps onto the foil makes the contact late
    by the arm's offset over their slow relative speed. None: no bound (the live planner,
    whose screen does not know it: docs/occupancy.md); :data:`OFFLINE_MAPS`
    :data:`CRISP_PARRY_S`."""
    order: int = 1
    """The fast solver's upwind update for every map, the second-order maps of D1's
    evaluation included (``compute_map(order=)``): 1 (:data:`INSTANT_MAPS`, the live
    planner's) or 2 (:data:`OFFLINE_MAPS`, the default of :meth:`compile`)."""

    @classmethod
    def compile(cls, scenario: Scenario, lattice: Lattice | None = None, *,
                parries: float | Sequence[float] | None = None, solver: str = "fast",
                joint_speed_limits: Sequence[float] | None = None,
                parry_bin_s: float | None = None, t0: float = 0.0,
                start: Cell | None = None, labels: str | None = None,
                window: float | None | Preset = DEFAULT,
                refine_depth: int | Preset = DEFAULT,
                count_speed_refusals: bool | Preset = DEFAULT,
                parry_hold_s: float | None = None,
                parry_depth: float | Preset = DEFAULT,
                parry_crisp_s: float | None | Preset = DEFAULT,
                order: int | Preset = DEFAULT) -> PlanningContext:
        """The context of ``scenario`` on ``lattice`` (default: the scenario's r and K).
        ``labels``: "auto" (the default with the fast solver), "lazy" or "eager" (the
        network's only choice), see :data:`LABELS`; ``window``, ``refine_depth``,
        ``count_speed_refusals``, ``parry_hold_s``, ``parry_depth``, ``parry_crisp_s``,
        ``order``: the attributes, by default
        :data:`DEFAULT_MAPS` (the swept, refined maps, :data:`OFFLINE_MAPS`), as
        :func:`resolve_map_options` applies them to the solver and labels;
        :data:`INSTANT_MAPS` the instant test on the hulls."""
        import time

        if solver not in SOLVERS:
            raise ValueError(f"solver: {solver!r} is not one of {', '.join(SOLVERS)}")
        if labels is None:
            labels = "auto" if solver == "fast" else "eager"
        if labels not in LABELS:
            raise ValueError(f"labels: {labels!r} is not one of {', '.join(LABELS)}")
        window, refine_depth, count_speed_refusals, parry_depth, parry_crisp_s, order = (
            astuple_options(resolve_map_options(solver, labels, window, refine_depth,
                                                count_speed_refusals, parry_depth,
                                                parry_crisp_s, order)))
        if order not in (1, 2):
            raise ValueError(f"order: {order!r} is not 1 or 2 (the upwind update's order)")
        if order != 1 and solver != "fast":
            raise ValueError(f"order: {order}: the second-order update is the fast solver's; "
                             f"the {solver!r} solver has no order")
        if not 0.0 < parry_depth <= 1.0:
            raise ValueError(f"parry_depth: {parry_depth!r} is not in (0, 1] (a fraction of "
                             "the contact distance)")
        if parry_crisp_s is not None and not parry_crisp_s >= 0.0:
            raise ValueError(f"parry_crisp_s: {parry_crisp_s!r} is not a duration ≥ 0 s "
                             "(or None: no bound)")
        if solver != "fast" and (window is None or window != 0):
            raise ValueError(f"window: {window!r}: the swept occupancy test is the fast "
                             "solver's (the network's is not merged, docs/occupancy.md)")
        if refine_depth and (solver != "fast" or labels == "eager"):
            raise ValueError("refine_depth: the lazy refinement of the frozen cells needs the "
                             "fast solver on lazy scenes (labels 'auto' or 'lazy')")
        if labels != "eager" and solver != "fast":
            raise ValueError(f"labels: {labels!r} needs the fast solver; the {solver!r} "
                             "solver needs the eager occupancy of the whole lattice")
        bulk = labels  # "auto": each reaction scene by how many maps share it
        labels = "lazy" if labels == "auto" else labels
        lat = lattice if lattice is not None else make_lattice(scenario)
        done = as_parries(parries)
        t = time.perf_counter()
        make = lazy_scene if labels == "lazy" else occupancy
        occ1 = (make(scenario, lat, horizon=t0 + scenario.horizon_s) if not done else
                make(scenario, lat, parry_time=done, t_from=t0,
                     horizon=t0 + scenario.horizon_s))
        # lazily, only the scene is sampled here: the labels are computed inside the maps
        stage = "first_scene_s" if labels == "lazy" else "first_occupancy_s"
        timings = {stage: time.perf_counter() - t}
        limits = (None if joint_speed_limits is None
                  else np.asarray(joint_speed_limits, dtype=float))
        return cls(scenario=scenario, lattice=lat, limb=lat.limb, solver=solver,
                   span_s=scenario.horizon_s, parries=done,
                   start=start if start is not None else start_cell(scenario, lat), t0=t0,
                   occ1=occ1,
                   reactions=ReactionOccupancies(scenario, lat, scenario.horizon_s, parry_bin_s,
                                                 bulk, labels),
                   limits=limits, timings=timings, labels=labels, window=window,
                   refine_depth=int(refine_depth),
                   count_speed_refusals=bool(count_speed_refusals),
                   parry_hold_s=None if parry_hold_s is None else float(parry_hold_s),
                   parry_depth=float(parry_depth), parry_crisp_s=parry_crisp_s,
                   order=int(order))

    @property
    def label_window(self) -> float:
        """The half-width, s, over which this context's maps labelled each cell: 0 for the
        instant test, the crossing half-time of a cell for the swept one (``window`` None;
        ``brain.gcm.fast.crossing_half_time``): where a cell's attack lethality is read
        (:func:`brain.planning.evaluation.lethality_at`)."""
        return label_window(self.lattice, self.scenario.speeds, self.window)

    @property
    def options(self) -> MapOptions:
        """The context's :class:`MapOptions` (window, refine_depth, count_speed_refusals,
        parry_depth, parry_crisp_s, order)."""
        return MapOptions(self.window, self.refine_depth, self.count_speed_refusals,
                          self.parry_depth, self.parry_crisp_s, self.order)

    def map_from(self, cell: Cell, occ: SceneLabels, t0: float,
                 span_s: float | None = None) -> MapResult:
        """The map from ``cell`` at scene time ``t0`` on ``occ``, ``span_s`` ahead (default:
        the context's; a shorter one is the same map where it reaches, sooner done)."""
        span = self.span_s if span_s is None else min(span_s, self.span_s)
        if self.solver != "fast":
            return compute_map(self.lattice, occ, self.scenario.speeds, cell, t0=t0,
                               horizon=t0 + span, solver=self.solver)
        return compute_map(self.lattice, occ, self.scenario.speeds, cell, t0=t0,
                           horizon=t0 + span, window=self.window, order=self.order,
                           refine_depth=self.refine_depth if isinstance(occ, LazyScene) else 0)

    def first_map(self) -> MapResult:
        """M1: the map from λ0 at ``t0``."""
        return self.map_from(self.start, self.occ1, self.t0)

    def reaction(self, parries: tuple[float, ...]) -> SceneLabels:
        """The exact occupancy after ``parries`` (every parry so far, the context's own
        included): one parry through :attr:`reactions` (shifted where that is exact),
        several computed."""
        if len(parries) == 1:
            return self.reactions.exact(parries[0])
        return reaction_occupancy(self.scenario, self.lattice, parries, self.span_s,
                                  labels=self.labels)
