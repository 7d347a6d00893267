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
import re
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field, replace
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
from brain.planning.context import INSTANT_MAPS, MapOptions
from brain.predict import Prediction
from protocol.errors import SettingsError
from protocol.kinematics import forward
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario, load_scenario, scene_at

FAMILY_MAPS: MapOptions = INSTANT_MAPS
"""The maps of the memory at scale (its situations learned, and the full planning its recall
is checked against): the instant test on the hulls, whatever the offline default. Learning a
family is thousands of plans; the swept, refined maps cost 1.6–5× a plan
(docs/occupancy.md), and the figures of the memory at scale (docs/memory.md) were measured on
these."""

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


_LIVE = re.compile(r" @live(\d+\.\d{3})$")


def live_name(name: str, budget_s: float) -> str:
    """The memory's name of situation ``name`` learned as the live bout sees it with a
    decision budget ``budget_s`` (s) (:mod:`brain.reflex`)."""
    return f"{name} @live{budget_s:.3f}"


def live_budget(name: str) -> float | None:
    """The decision budget in a live situation's name (s); None for an offline one."""
    m = _LIVE.search(name)
    return None if m is None else float(m.group(1))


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


def describe_prediction(prediction: Prediction, attack_t: float) -> NDArray[np.float64]:
    """``(10,)`` the descriptor of an opponent only observed: :func:`describe`'s entries
    computed from the fits of :class:`brain.predict.Predictor` (no scenario needed), the
    blade entering at ``attack_t`` (scene time, s: the predictor's ``attack_t``, when the
    blade was first seen; it is at most one frame later than the true entry).

    The positions are the fitted motion at ``attack_t``, the velocities the same
    :data:`FIT_SPAN_S` differences as :func:`describe` takes on the fitted motion. From
    noiseless frames of a rigid arc or thrust, with a frame at the entry and the body's motion
    linear over the predictor's body window, this is :func:`describe` of the true scenario
    to rounding (tests/brain/test_families.py)."""
    out = np.zeros(len(DESCRIPTOR_NAMES))
    out[0] = attack_t
    blade = prediction.blade
    if blade is not None and len(blade.rest) >= 2:
        pts = blade.at(np.array([attack_t, attack_t + FIT_SPAN_S]))  # (2, n, 2)
        h0, p0, h1, p1 = pts[0, 0], pts[0, -1], pts[1, 0], pts[1, -1]
        out[1:3], out[3:5] = h0, p0
        out[5:7] = (h1 - h0) / FIT_SPAN_S
        ang0 = math.atan2(*(p0 - h0)[::-1])
        ang1 = math.atan2(*(p1 - h1)[::-1])
        out[7] = math.remainder(ang1 - ang0, 2 * math.pi) / FIT_SPAN_S
    elif blade is not None:  # a point blade: its place and velocity, no angle
        pts = blade.at(np.array([attack_t, attack_t + FIT_SPAN_S]))
        out[1:3] = out[3:5] = pts[0, 0]
        out[5:7] = (pts[1, 0] - pts[0, 0]) / FIT_SPAN_S
    if prediction.body is not None:
        a, b = prediction.body.at(attack_t), prediction.body.at(attack_t + FIT_SPAN_S)
        out[8] = a[0]
        out[9] = (b[0] - a[0]) / FIT_SPAN_S
    return out


def _later(motion: dict[str, Any] | None, dt: float) -> None:
    if motion is None:
        return
    if motion["kind"] == "arc":
        motion["start_s"] += dt
        if motion.get("end_s") is not None:
            motion["end_s"] += dt
    else:
        for f in motion["frames"]:
            f["t_s"] += dt


def observed_scenario(prediction: Prediction, own: Scenario, attack_t: float) -> Scenario:
    """The opponent as predicted, on the *scene* clock: :func:`brain.predict.predicted_scenario`
    of the prediction at ``attack_t`` (the blade entering P then, on its fitted motion; the
    body on its fitted one), its times moved by ``attack_t`` back to the scene clock, with
    ``own``'s start, horizon, obstacles and reaction to a parry (``after_parry``: a prior,
    which no observation of the attack shows; with the default prior of
    :func:`~brain.predict.predicted_scenario` a chain held late for a family's opponent, who
    steps back after a parry, passed here and missed the true body). This is the scene a
    chain recalled for this opponent is checked on (:func:`recall_observed`): the limb at its
    start at t = 0, as in the learned situations."""
    from brain.predict import predicted_scenario

    sc = predicted_scenario(prediction, own, attack_t)
    data = sc.model_dump(mode="json")
    objects = data["objects"]
    if objects["blade"] is not None:
        b = objects["blade"]
        b["window_s"] = [b["window_s"][0] + attack_t, b["window_s"][1] + attack_t]
        _later(b["motion"], attack_t)
    if objects["body"] is not None:
        _later(objects["body"]["motion"], attack_t)
    objects["obstacles"] = own.model_dump(mode="json")["objects"]["obstacles"]
    mine = own.model_dump(mode="json")
    # the reaction to a parry no observation of the attack shows: own's prior (the learned
    # situations were planned with their family's), not predicted_scenario's default
    data.update(name=f"{own.name} (observed, attack at {attack_t:.3f} s)"[:200],
                horizon_s=own.horizon_s, start=mine["start"], after_parry=mine["after_parry"])
    return Scenario.model_validate(data)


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
               limits: tuple[float, ...] | None, live: bool = False) -> SituationRecord:
    """One situation, in a worker: the full offline evaluation, one thread (the workers are
    the parallelism); ``live``: of a live situation's predicted scenario, with the live
    planner's limits (:func:`brain.reflex.learn_predicted`)."""
    scenario = Scenario.model_validate(scenario_json)
    if live:
        from brain.reflex import learn_predicted  # in the worker process

        return learn_predicted(scenario, sample=sample, joint_speed_limits=limits, workers=1)
    from brain.learning import learn_situation

    return learn_situation(scenario, sample=sample, joint_speed_limits=limits, workers=1,
                           descriptor=describe(scenario).tolist(), **asdict(FAMILY_MAPS))


class _Engine:
    """Where situations are learned: local processes (the default) or a Ray cluster."""

    def __init__(self, workers: int, ray_address: str | None) -> None:
        self.workers = workers
        self.ray_address = ray_address
        self._pool: ProcessPoolExecutor | None = None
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
                 progress: Callable[[int, int, float], None] | None = None,
                 live_budget_s: float | None = None) -> LearnSummary:
    """Learn situations 0 … n − 1 of ``family`` into the memory ``db``.

    With ``live_budget_s`` each is learned as the live bout sees it, for the reflex of
    ``brain fence`` (:mod:`brain.reflex`): on the prediction at its detection, t = 0 at the
    detection + ``live_budget_s``, with the live planner's limits
    (:func:`brain.reflex.learn_predicted`), named
    :func:`brain.reflex.live_name`; a situation whose attack is never detected is reported
    failed.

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
    if live_budget_s is not None and not live_budget_s > 0:
        raise ValueError(f"live_budget_s: must be positive, got {live_budget_s}")

    def name_of(i: int) -> str:
        name = situation_name(family, i)
        return name if live_budget_s is None else live_name(name, live_budget_s)

    if live_budget_s is not None:
        from brain.reflex import live_situation
    with SemanticMemory(db) as mem:
        known = {s["name"] for s in mem.situations()}
        todo = [i for i in range(n) if name_of(i) not in known]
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
                    if live_budget_s is not None:
                        live = live_situation(sc, live_budget_s)
                        if live is None:
                            summary.failed.append((name_of(i), "no attack is detected"))
                            continue
                        sc = live.scenario
                    pending[engine.submit(sc.model_dump(mode="json"), sample, limits,
                                          live_budget_s is not None)] = sc.name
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
            max_delay_s: float = MAX_DELAY_S, step_s: float = DELAY_STEP_S, *,
            min_delay_s: float = 0.0) -> ChainCheck:
    """The smallest delay (0, step, … max; none below ``min_delay_s``) at which the chain
    passes :func:`check_chain` on ``scenario``; the last failure when none does.

    Up to 61 checks per candidate. Classifying the held samples once for every delay (they
    are the same pose against the same scene) gave the same answers and no speed-up (0.8–0.9×
    on 13 scenes, docs/memory.md): the time goes to the riposte's leg, on the scene after a
    parry that moves with the delay."""
    last = ChainCheck(False, 0.0, None, None, "no delay tried")
    first = math.ceil(max(min_delay_s, 0.0) / step_s - 1e-9)
    for delay in np.arange(first * step_s, max_delay_s + step_s / 2, step_s):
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
                   k: int = DEFAULT_NEAREST, *, descriptor: NDArray[np.float64] | None = None,
                   min_delay_s: float = 0.0) -> SimilarRecall:
    """The nearest learned situations' chains for ``attributes``, re-timed and verified on
    ``scenario`` (the module's docstring).

    ``descriptor`` is the query (default :func:`describe` of ``scenario``): from observations
    it is :func:`describe_prediction`'s, the scenario then being :func:`observed_scenario`.
    Delays below ``min_delay_s`` are not tried (a chain cannot start in the past)."""
    from brain.learning import recalled_trajectory

    # the live situations (brain.reflex) are on another clock: t = 0 at a live deadline
    all_names, table = mem.descriptor_table()
    keep = [i for i, name in enumerate(all_names) if live_budget(name) is None]
    out = SimilarRecall(None, None, None, None, None)
    if not keep:
        return out
    names, desc = [all_names[i] for i in keep], table[keep]
    if desc.shape[1] != len(DESCRIPTOR_NAMES):
        raise ValueError(f"the memory's descriptors have {desc.shape[1]} entries, this "
                         f"program's {len(DESCRIPTOR_NAMES)}")
    query = describe(scenario) if descriptor is None else np.asarray(descriptor, float)
    if query.shape != (len(DESCRIPTOR_NAMES),) or not np.all(np.isfinite(query)):
        raise ValueError(f"descriptor: {len(DESCRIPTOR_NAMES)} finite numbers needed, got "
                         f"shape {query.shape}")
    dist = distances(query, desc)
    for i in nearest(query, desc, k):
        name = names[int(i)]
        entry: dict[str, Any] = {"situation": name, "distance": float(dist[i])}
        out.tried.append(entry)
        try:
            got = mem.recall(name, attributes)
        except LookupError as err:
            entry["result"] = str(err)
            continue
        msg = recalled_trajectory(got.trajectory)
        check = retimed(msg, scenario, min_delay_s=min_delay_s)
        entry["result"] = "passes" if check.ok else check.reason
        if check.ok:
            entry["delay_s"] = check.delay_s
            out.situation, out.distance, out.check = name, float(dist[i]), check
            out.fitness, out.trajectory = got.fitness, msg
            return out
    return out




def recall_observed(mem: SemanticMemory, prediction: Prediction, own: Scenario,
                    attributes: str, attack_t: float, *, now_s: float = 0.0,
                    k: int = DEFAULT_NEAREST) -> SimilarRecall:
    """Recall by similarity for an opponent only observed — the entry point for the online
    brain (``brain fence``) to use the memory as a reflex.

    Args:
        mem: the memory, open (read-only is enough).
        prediction: the latest fit of :class:`brain.predict.Predictor` (its blade needed).
        own: the brain's own scenario (limb, speeds, lattice, start, horizon, obstacles).
        attributes: letters among I, L, V.
        attack_t: when the blade of this attack was first seen, scene time (s): the
            predictor's ``attack_t``.
        now_s: the present, scene time (s): the chain is held at the start at least until
            now (a delay below ``now_s`` would have had to move already). The limb must be
            at ``own``'s start now: the chains are learned from there.
        k: how many of the nearest learned situations to try.

    Returns:
        :class:`SimilarRecall`: the chain (``trajectory``, times on the scene clock from
        t = 0, to be played held ``check.delay_s`` at the start) verified in continuous time
        on :func:`observed_scenario`, or ``situation`` None when none passes."""
    scenario = observed_scenario(prediction, own, attack_t)
    return recall_similar(mem, scenario, attributes, k,
                          descriptor=describe_prediction(prediction, attack_t),
                          min_delay_s=now_s)

# ------------------------------------------------------------------------------ held-out recall

@dataclass(frozen=True)
class RecallTrial:
    """One held-out situation: recall by similarity against a full plan on the same scenario.

    ``recalled_fitness`` is the fitness the recalled chain had in the situation it was
    learned in (eqs 22–25 are normalised by maxima over that situation's D1), ``full_fitness``
    the full plan's on this one; ``*_hit_s`` are the hits found by :func:`check_chain` on this
    scenario (the same measure for both); times are wall-clock seconds on one thread."""

    seed: int
    situation: str
    kind: str
    learned: bool
    recalled: str | None
    distance: float | None
    recall_ok: bool
    recalled_fitness: float | None
    recall_hit_s: float | None
    recall_s: float
    full_ok: bool
    full_verified: bool
    full_fitness: float | None
    full_hit_s: float | None
    full_s: float
    trajectory: ChainTrajectoryMsg | None = None
    delay_s: float | None = None

    def as_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in self.__dataclass_fields__ if k != "trajectory"}
        return out


def _median(values: Sequence[float]) -> float | None:
    return float(np.median(values)) if values else None


@dataclass
class RecallEvaluation:
    """Held-out recall (:func:`evaluate_recall`): one :class:`RecallTrial` per seed."""

    family: str
    attributes: str
    learned: int
    trials: list[RecallTrial] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """Rates, fitness ratios (recalled F / full F where both exist) and median times."""
        n = len(self.trials)
        both = [t for t in self.trials if t.recall_ok and t.full_ok]
        ratios = [t.recalled_fitness / t.full_fitness for t in both  # type: ignore[operator]
                  if t.full_fitness]
        later = [t.recall_hit_s - t.full_hit_s for t in both
                 if t.recall_hit_s is not None and t.full_hit_s is not None]
        rec_s = [t.recall_s for t in self.trials]
        full_s = [t.full_s for t in self.trials]
        return {"family": self.family, "attributes": self.attributes, "learned": self.learned,
                "held_out": n,
                "recall_rate": sum(t.recall_ok for t in self.trials) / n if n else None,
                "full_rate": sum(t.full_ok for t in self.trials) / n if n else None,
                "recall_rate_where_full": (len(both) / sum(t.full_ok for t in self.trials)
                                           if any(t.full_ok for t in self.trials) else None),
                "fitness_ratio_median": _median(ratios),
                "fitness_ratio_min": min(ratios) if ratios else None,
                "fitness_ratio_max": max(ratios) if ratios else None,
                "hit_later_s_median": _median(later),
                "recall_s_median": _median(rec_s), "full_s_median": _median(full_s),
                "recall_s_median_passed": _median([t.recall_s for t in self.trials
                                                   if t.recall_ok]),
                "recall_s_median_failed": _median([t.recall_s for t in self.trials
                                                   if not t.recall_ok]),
                "speedup": (_median(full_s) / _median(rec_s)  # type: ignore[operator]
                            if rec_s and _median(rec_s) else None)}


def evaluate_recall(mem: SemanticMemory, family: SituationFamily, seeds: Sequence[int],
                    attributes: str, *, k: int = DEFAULT_NEAREST, sample: int | None = None,
                    joint_speed_limits: Sequence[float] | None = None,
                    progress: Callable[[RecallTrial], None] | None = None) -> RecallEvaluation:
    """For each situation ``seeds`` of ``family`` (held out: not learned; a learned one is
    flagged ``learned``), recall by similarity from ``mem`` and plan it in full, on the same
    scenario, one thread each, timed.

    The full plan is what learning stores for ``attributes`` (:func:`brain.learning.chain_for`
    on the full offline evaluation, with the same ``sample`` and ``joint_speed_limits`` as the
    learner's), so that a situation learned recalls its own chain with the same fitness. The
    full plan's chain is also run through :func:`check_chain` at delay 0 (``full_verified``):
    the two rates are then measured by one check."""
    from brain.learning import chain_for, recalled_trajectory
    from brain.memory import canonical_attributes
    from brain.planning import PlanningContext, evaluate_d1

    combo = canonical_attributes(attributes)
    limits = None if joint_speed_limits is None else tuple(float(v) for v in joint_speed_limits)
    known = {s["name"] for s in mem.situations()}
    out = RecallEvaluation(family.name, combo, len(mem.descriptor_table()[0]))
    for seed in seeds:
        sc = situation(family, seed)
        t = time.perf_counter()
        rec = recall_similar(mem, sc, combo, k)
        recall_s = time.perf_counter() - t
        t = time.perf_counter()
        ctx = PlanningContext.compile(sc, None, joint_speed_limits=limits,
                                      **asdict(FAMILY_MAPS))
        ev = evaluate_d1(ctx, sample=sample, workers=1)
        chain = chain_for(ev, combo)
        full_s = time.perf_counter() - t
        full_check = None
        if chain is not None:
            full_check = check_chain(recalled_trajectory(chain.trajectory), sc, 0.0)
        ok = rec.check is not None and rec.check.ok
        trial = RecallTrial(
            seed=seed, situation=sc.name, kind=sc.description.split(": ")[1].split(",")[0],
            learned=sc.name in known, recalled=rec.situation, distance=rec.distance,
            recall_ok=ok, recalled_fitness=rec.fitness,
            recall_hit_s=rec.check.hit_s if ok and rec.check is not None else None,
            recall_s=recall_s, full_ok=chain is not None,
            full_verified=full_check is not None and full_check.ok,
            full_fitness=None if chain is None else chain.fitness,
            full_hit_s=None if full_check is None else full_check.hit_s, full_s=full_s,
            trajectory=rec.trajectory, delay_s=rec.check.delay_s if ok and rec.check else None)
        out.trials.append(trial)
        if progress is not None:
            progress(trial)
    return out
