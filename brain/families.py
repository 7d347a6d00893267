"""Families of situations, learned at scale and recalled by similarity (issue 20).

A *family* is a text file (YAML) that describes how the opponent's attack varies — arcs from
above or below, straight thrusts, the unparryable ``flash``; their speeds, start times, blade
lengths, the pivot's jitter, the body's distance and step — with a seed, on the brain's side of
a base scenario (limb, start, speeds, lattice)::

    name: arcs-and-thrusts
    base: ../scenarios/parry-riposte.yaml
    seed: 2026
    mix: {arc-above: 2, arc-below: 1, thrust: 1}     # weights of brain.opponents' families
    ranges: {arc_speed_rad_s: [0.4, 1.2]}              # any of brain.opponents.Ranges
    lattice: {r: 32, k: 32}                            # optional: the base's otherwise

Situation ``i`` of a family is always the same scenario (:func:`situation`), named
``NAME/00042``, so that a learner killed half-way resumes where it stopped.

**The descriptor** (:func:`describe`) is what a sensor can estimate early in the attack, from
the first few frames of the blade and the body (what :mod:`brain.predict` fits): when the blade
enters the plane, where its two ends are then, the velocity of its near end and its angular
velocity (a rigid motion of the segment: an arc about a pivot p has v = ω × (hand − p), a
thrust ω = 0 — one description for both), the body's front and its velocity then. Each entry is
divided by a scale (:data:`DESCRIPTOR_SCALES`: what a sensor resolves, and what changes a plan),
so that situations are compared by the Euclidean distance of their descriptors.

**Recall by similarity** (:func:`recall_similar`): the nearest learned situations by descriptor
(a flat scan of the descriptors, numpy: 10⁵ situations are one matrix of 10⁶ numbers), then each
one's chain for the asked attributes is *re-timed and verified* against the new situation: held
at the start for a delay δ (0 to :data:`MAX_DELAY_S`), replayed every sample against the new
scene in continuous time (:func:`brain.trajectory.verify`): its first contact must be the parry,
then, on the scene after that parry, its next contact the hit. The nearest that passes is
returned, with its distance, its delay and the fitness it had when learned; or none passes.
"""

from __future__ import annotations

import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from brain.contact import physical_tolerance
from brain.lattice import ATTACK, DEFENCE
from brain.memory import SemanticMemory, SituationRecord
from brain.opponents import FAMILIES, Family, Ranges, generate
from protocol.errors import SettingsError
from protocol.kinematics import forward
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario, load_scenario, scene_at

DESCRIPTOR_NAMES = ("t_enter_s", "hand_x_m", "hand_y_m", "tip_x_m", "tip_y_m",
                    "hand_vx_m_s", "hand_vy_m_s", "omega_rad_s", "body_front_m",
                    "body_vx_m_s")
"""What each entry of a descriptor is (:func:`describe`)."""
DESCRIPTOR_SCALES = np.array([0.1, 0.05, 0.05, 0.05, 0.05, 0.1, 0.1, 0.2, 0.05, 0.05])
"""The unit of each entry: a difference this large counts as 1 in the distance."""
FIT_SPAN_S = 0.04
"""The descriptor's velocities are differences over this span after the blade enters (two
frames of 50 Hz telemetry), as a sensor would first see them."""
MAX_DELAY_S = 0.6
DELAY_STEP_S = 0.01
DEFAULT_NEAREST = 8


# ------------------------------------------------------------------------------ family files

class _Lattice(BaseModel):
    model_config = ConfigDict(extra="forbid")
    r: int = Field(ge=4, le=128)
    k: int = Field(ge=4, le=128)


class FamilyFile(BaseModel):
    """A family of situations (the module's docstring)."""

    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=80, pattern=r"^[A-Za-z0-9_.-]+$")
    description: str = ""
    base: str
    seed: int = Field(ge=0)
    mix: dict[str, float]
    ranges: dict[str, Any] = {}
    lattice: _Lattice | None = None

    @field_validator("mix")
    @classmethod
    def _mix(cls, mix: dict[str, float]) -> dict[str, float]:
        bad = [k for k in mix if k not in FAMILIES]
        if bad:
            raise ValueError(f"{bad[0]!r} is not one of {', '.join(FAMILIES)}")
        if any(not (math.isfinite(w) and w >= 0) for w in mix.values()) or \
                sum(mix.values()) <= 0:
            raise ValueError("weights must be finite, >= 0, and not all 0")
        return mix


@dataclass(frozen=True)
class SituationFamily:
    """A loaded family: its file, the base scenario, the ranges of the draws."""

    spec: FamilyFile
    base: Scenario
    ranges: Ranges
    path: Path | None = None

    @property
    def name(self) -> str:
        return self.spec.name

    def kinds(self) -> tuple[tuple[Family, ...], NDArray[np.float64]]:
        kinds = tuple(k for k in FAMILIES if self.spec.mix.get(k, 0.0) > 0)
        w = np.array([self.spec.mix[k] for k in kinds], dtype=float)
        return kinds, w / w.sum()


class FamilyError(ValueError):
    """A family file that cannot be used: the message names the file, the field and why."""


def load_family(path: str | Path) -> SituationFamily:
    """Read a family file; a :class:`FamilyError` names the field and the reason for anything
    wrong in it (or in its base scenario)."""
    p = Path(path)
    try:
        data = yaml.safe_load(p.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FamilyError(f"{p}: no such family file") from None
    except (OSError, UnicodeDecodeError) as err:
        raise FamilyError(f"{p}: cannot read: {err}") from None
    except yaml.YAMLError as err:
        raise FamilyError(f"{p}: not valid YAML: {err}") from None
    if not isinstance(data, dict):
        raise FamilyError(f"{p}: a family file is a mapping (name, base, seed, mix, ...)")
    try:
        spec = FamilyFile.model_validate(data)
    except ValidationError as err:
        e = err.errors()[0]
        where = ".".join(str(x) for x in e["loc"]) or "(top level)"
        raise FamilyError(f"{p}: {where}: {e['msg']}") from None
    try:
        given: dict[str, Any] = {k: (tuple(v) if isinstance(v, list) else v)
                                 for k, v in spec.ranges.items()}
        ranges = Ranges(**given)
    except TypeError as err:
        raise FamilyError(f"{p}: ranges: {err} (known: "
                            f"{', '.join(Ranges.__dataclass_fields__)})") from None
    except ValueError as err:
        raise FamilyError(f"{p}: ranges.{err}") from None
    base_path = (p.parent / spec.base) if not Path(spec.base).is_absolute() else Path(spec.base)
    try:
        base = load_scenario(base_path)
    except SettingsError as err:
        raise FamilyError(f"{p}: base: {err}") from None
    if spec.lattice is not None:
        base = base.model_copy(update={"lattice": base.lattice.model_copy(
            update={"r": spec.lattice.r, "k": spec.lattice.k})})
    return SituationFamily(spec, base, ranges, p)


def situation_name(family: SituationFamily, index: int) -> str:
    return f"{family.name}/{index:05d}"


def situation(family: SituationFamily, index: int) -> Scenario:
    """Situation ``index`` of the family: the same scenario every time."""
    if index < 0:
        raise ValueError(f"index: {index} must be >= 0")
    rng = np.random.default_rng([family.spec.seed, index])
    kinds, w = family.kinds()
    kind = kinds[int(rng.choice(len(kinds), p=w))]
    seed = int(rng.integers(2**31))
    scenario = generate(kind, seed, family.base, family.ranges).scenario
    return scenario.model_copy(update={
        "name": situation_name(family, index),
        "description": f"situation {index} of family {family.name}: {kind}, seed {seed}"})


# ------------------------------------------------------------------------------ descriptors

def describe(scenario: Scenario) -> NDArray[np.float64]:
    """``(10,)`` the situation's descriptor (:data:`DESCRIPTOR_NAMES`, the module's
    docstring), from the scene as a sensor sees it in the first :data:`FIT_SPAN_S` of the
    attack. A scene without a blade describes its body only (the blade's entries 0)."""
    blade = scenario.objects.blade
    t_in = float(blade.window_s[0]) if blade is not None else 0.0
    a, b = scene_at(scenario, t_in), scene_at(scenario, t_in + FIT_SPAN_S)
    out = np.zeros(len(DESCRIPTOR_NAMES))
    out[0] = t_in
    if a.blade is not None and b.blade is not None and len(a.blade) >= 2:
        h0, p0 = np.asarray(a.blade[0], float), np.asarray(a.blade[-1], float)
        h1, p1 = np.asarray(b.blade[0], float), np.asarray(b.blade[-1], float)
        out[1:3], out[3:5] = h0, p0
        out[5:7] = (h1 - h0) / FIT_SPAN_S
        ang0 = math.atan2(*(p0 - h0)[::-1])
        ang1 = math.atan2(*(p1 - h1)[::-1])
        out[7] = math.remainder(ang1 - ang0, 2 * math.pi) / FIT_SPAN_S
    if a.body is not None and b.body is not None:
        out[8] = a.body[0]
        out[9] = (b.body[0] - a.body[0]) / FIT_SPAN_S
    return out


def distances(query: NDArray[np.float64], descriptors: NDArray[np.float64]
              ) -> NDArray[np.float64]:
    """``(n,)`` scaled Euclidean distances of ``(n, 10)`` descriptors to ``query``."""
    d = (np.asarray(descriptors, float) - np.asarray(query, float)) / DESCRIPTOR_SCALES
    return np.sqrt(np.einsum("ij,ij->i", d, d))


def nearest(query: NDArray[np.float64], descriptors: NDArray[np.float64],
            k: int = DEFAULT_NEAREST) -> NDArray[np.intp]:
    """Indices of the ``k`` nearest descriptors, nearest first (a flat scan: O(n))."""
    dist = distances(query, descriptors)
    k = min(k, len(dist))
    if k <= 0:
        return np.zeros(0, np.intp)
    idx = np.argpartition(dist, k - 1)[:k]
    return idx[np.argsort(dist[idx], kind="stable")]


# ------------------------------------------------------------------------------ learning

@dataclass
class LearnSummary:
    family: str
    db: str
    n: int
    learned: list[str] = field(default_factory=list)
    resumed: int = 0  # already in the memory, skipped
    with_chains: int = 0
    failed: list[tuple[str, str]] = field(default_factory=list)
    workers: int = 1
    engine: str = "processes"
    wall_s: float = 0.0

    def as_dict(self) -> dict[str, Any]:
        return {"family": self.family, "db": self.db, "n": self.n,
                "learned": len(self.learned), "resumed": self.resumed,
                "with_chains": self.with_chains,
                "failed": [{"situation": s, "error": e} for s, e in self.failed],
                "workers": self.workers, "engine": self.engine,
                "wall_s": round(self.wall_s, 3),
                "per_situation_s": (round(self.wall_s / len(self.learned), 3)
                                    if self.learned else None)}


def _learn_one(scenario_json: dict[str, Any], sample: int | None,
               limits: tuple[float, ...] | None) -> SituationRecord:
    """One situation, in a worker: the full offline evaluation, one thread (the workers are
    the parallelism)."""
    from brain.learning import learn_situation  # in the worker process

    scenario = Scenario.model_validate(scenario_json)
    return learn_situation(scenario, sample=sample, joint_speed_limits=limits, workers=1,
                           descriptor=describe(scenario).tolist())


class _Engine:
    """Where situations are learned: local processes (the default) or a Ray cluster."""

    def __init__(self, workers: int, ray_address: str | None) -> None:
        self.workers = workers
        self.ray_address = ray_address
        self._pool: ProcessPoolExecutor | None = None
        self._ray: Any = None
        self.name = "processes"

    def __enter__(self) -> _Engine:
        if self.ray_address is not None:
            try:
                import ray
            except ImportError:
                raise RuntimeError("--ray needs the ray package: pip install 'ray[default]' "
                                   "(or learn on this machine's cores without --ray)") from None
            ray.init(address=self.ray_address, ignore_reinit_error=True,
                     log_to_driver=False)
            self._ray = ray
            self._remote = ray.remote(_learn_one)
            self.name = f"ray ({self.ray_address})"
        else:
            # spawn: numba's threads and a forked child do not mix
            self._pool = ProcessPoolExecutor(self.workers,
                                             mp_context=multiprocessing.get_context("spawn"))
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)

    def submit(self, *args: Any) -> Future[SituationRecord]:
        if self._pool is not None:
            return self._pool.submit(_learn_one, *args)
        ref = self._remote.remote(*args)
        future: Future[SituationRecord] = ref.future()
        return future


def learn_family(family: SituationFamily, n: int, db: str | Path, *,
                 workers: int | None = None, ray_address: str | None = None,
                 resume: bool = False, sample: int | None = None,
                 joint_speed_limits: Sequence[float] | None = None,
                 progress: Callable[[int, int, float], None] | None = None) -> LearnSummary:
    """Learn situations 0 … n − 1 of ``family`` into the memory ``db``.

    The plans run in ``workers`` processes (default: every core) or on the Ray cluster at
    ``ray_address``; this process alone writes the memory, one transaction per situation, as
    each is done (a killed worker or learner loses nothing committed). Situations already in
    the memory are skipped with ``resume``; without it a memory that holds some is refused
    (ValueError), so that two runs never mix by mistake.
    """
    if n < 1:
        raise ValueError(f"n: {n} must be at least 1")
    workers = max(1, workers if workers is not None else (os.cpu_count() or 1))
    limits = None if joint_speed_limits is None else tuple(float(v) for v in joint_speed_limits)
    summary = LearnSummary(family.name, str(db), n, workers=workers)
    t_start = time.perf_counter()
    with SemanticMemory(db) as mem:
        known = {s["name"] for s in mem.situations()}
        todo = [i for i in range(n) if situation_name(family, i) not in known]
        summary.resumed = n - len(todo)
        if summary.resumed and not resume:
            raise ValueError(f"db: {db} already holds {summary.resumed} of these {n} "
                             f"situations of family {family.name}: pass --resume to learn "
                             "the others")
        done = 0
        with _Engine(workers, ray_address) as engine:
            summary.engine = engine.name
            pending: dict[Future[SituationRecord], str] = {}
            queue = iter(todo)

            def fill() -> None:
                for i in queue:
                    sc = situation(family, i)
                    pending[engine.submit(sc.model_dump(mode="json"), sample, limits)] = sc.name
                    if len(pending) >= 2 * workers:
                        return

            fill()
            while pending:
                finished, _ = wait(pending, return_when=FIRST_COMPLETED)
                for fut in finished:
                    name = pending.pop(fut)
                    try:
                        record = fut.result()
                    except BrokenProcessPool:
                        raise RuntimeError(
                            f"a worker process died while planning {name} (killed, or out of "
                            f"memory); the {len(summary.learned)} situations learned so far "
                            f"are in {db}: run again with --resume") from None
                    except Exception as err:  # noqa: BLE001 - a situation that fails is named
                        summary.failed.append((name, f"{type(err).__name__}: {err}"))
                    else:
                        mem.learn(record)  # one transaction
                        summary.learned.append(name)
                        summary.with_chains += bool(record.chains)
                    done += 1
                    if progress is not None:
                        progress(done, len(todo), time.perf_counter() - t_start)
                fill()
    summary.wall_s = time.perf_counter() - t_start
    return summary


# ------------------------------------------------------------------------------ recall

@dataclass(frozen=True)
class ChainCheck:
    ok: bool
    delay_s: float
    parry_s: float | None
    hit_s: float | None
    reason: str


def _joints(msg: ChainTrajectoryMsg) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    t = np.array([p.time_from_start_s for p in msg.points], float)
    q = np.array([p.positions for p in msg.points], float)
    return t, q


def _resampled(t: NDArray[np.float64], q: NDArray[np.float64], delay: float, step: float
               ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The joint trajectory held at its start for ``delay``, sampled every ``step``."""
    times = np.arange(0.0, t[-1] + delay + step / 2, step)
    src = np.clip(times - delay, t[0], t[-1])
    return times, np.stack([np.interp(src, t, q[:, j]) for j in range(q.shape[1])], axis=1)


def check_chain(msg: ChainTrajectoryMsg, scenario: Scenario, delay_s: float,
                step_s: float = 0.002) -> ChainCheck:
    """Replay a parry–riposte chain, held ``delay_s`` at its start, against ``scenario`` in
    continuous time (every ``step_s``), as the planner checks its legs: its first contact
    (with the bodies' thickness) must be a parry; on the scene after that parry, its next
    contact the hit (nothing else before either, every joint within its limits), the hit
    timed on the bare lines."""
    from brain.trajectory import Trajectory, verify

    t, q = _joints(msg)
    limb = scenario.limb_model()
    times, joints = _resampled(t, q, delay_s, step_s)
    hand = np.asarray(forward(limb, joints).hand, float).reshape(-1, 2)
    traj = Trajectory(times=times, hand=hand, alpha=np.zeros(len(times)), joints=joints,
                      t0=0.0, target=(0, 0, 0), label=DEFENCE, map_arrival_s=float(times[-1]),
                      arrival_s=float(times[-1]), waypoints=np.zeros((0, 3), np.int64),
                      waypoint_times=np.zeros(0))
    tol = physical_tolerance()
    first = verify(traj, scenario, limb, intended=DEFENCE, tol=tol)
    if not first.ok or not first.intended_made or first.first_contact_s is None:
        return ChainCheck(False, delay_s, None, None,
                          first.reason or "the chain never parries the new blade")
    tp = first.first_contact_s
    rest = times > tp
    later = replace(traj, times=times[rest], joints=joints[rest], hand=hand[rest],
                    alpha=traj.alpha[rest], label=ATTACK)
    second = verify(later, scenario, limb, parry_time=(tp,), intended=ATTACK, tol=tol)
    if second.ok and second.intended_made:
        # the hit timed on the bare lines, as the planner times it (brain.planning.legs)
        second = verify(later, scenario, limb, parry_time=(tp,), intended=ATTACK)
    if not second.ok or not second.intended_made or second.first_contact_s is None:
        return ChainCheck(False, delay_s, tp, None,
                          second.reason or "the riposte never touches the new body")
    return ChainCheck(True, delay_s, tp, second.first_contact_s, "")


def retimed(msg: ChainTrajectoryMsg, scenario: Scenario,
            max_delay_s: float = MAX_DELAY_S, step_s: float = DELAY_STEP_S) -> ChainCheck:
    """The smallest delay (0, step, … max) at which the chain passes :func:`check_chain` on
    ``scenario``; the last failure when none does."""
    last = ChainCheck(False, 0.0, None, None, "no delay tried")
    for delay in np.arange(0.0, max_delay_s + step_s / 2, step_s):
        last = check_chain(msg, scenario, float(delay))
        if last.ok:
            return last
    return last


@dataclass
class SimilarRecall:
    """What :func:`recall_similar` found: the chosen situation (None: no chain passed), its
    distance, the check, the fitness it had when learned, and every candidate tried."""

    situation: str | None
    distance: float | None
    check: ChainCheck | None
    fitness: float | None
    trajectory: ChainTrajectoryMsg | None
    tried: list[dict[str, Any]] = field(default_factory=list)


def recall_similar(mem: SemanticMemory, scenario: Scenario, attributes: str,
                   k: int = DEFAULT_NEAREST) -> SimilarRecall:
    """The nearest learned situations' chains for ``attributes``, re-timed and verified on
    ``scenario`` (the module's docstring)."""
    from brain.learning import recalled_trajectory

    rows = mem.descriptors()
    out = SimilarRecall(None, None, None, None, None)
    if not rows:
        return out
    desc = np.array([r[2] for r in rows], float)
    if desc.shape[1] != len(DESCRIPTOR_NAMES):
        raise ValueError(f"the memory's descriptors have {desc.shape[1]} entries, this "
                         f"program's {len(DESCRIPTOR_NAMES)}")
    query = describe(scenario)
    dist = distances(query, desc)
    for i in nearest(query, desc, k):
        name = rows[int(i)][1]
        entry: dict[str, Any] = {"situation": name, "distance": float(dist[i])}
        out.tried.append(entry)
        try:
            got = mem.recall(name, attributes)
        except LookupError as err:
            entry["result"] = str(err)
            continue
        msg = recalled_trajectory(got.trajectory)
        check = retimed(msg, scenario)
        entry["result"] = "passes" if check.ok else check.reason
        if check.ok:
            entry["delay_s"] = check.delay_s
            out.situation, out.distance, out.check = name, float(dist[i]), check
            out.fitness, out.trajectory = got.fitness, msg
            return out
    return out

