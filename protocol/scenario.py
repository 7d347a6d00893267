"""Scenarios: the dynamic situations the brain plans in and the Avatar plays (SPEC section 5).

A scenario file (YAML or JSON) holds the subject's limb, its start configuration and speeds,
the lattice, a horizon, and the objects of the plane P:

* ``body`` — the opponent's body, a rectangle (the target), with a lethality profile L over its
  height (piecewise linear; by default 0 at the feet, 1 at the neck, 0.4 at the top of the
  head, paper section 3.2.3);
* ``blade`` — the opponent's foil where it crosses P: a point or a segment (the threat), present
  only during a time window;
* ``obstacles`` — static points, segments or rectangles;
* ``after_parry`` — how the opponent reacts to each parry, times relative to the parry instant
  (the blade leaves the plane, the body steps back, and optionally the opponent attacks again);
* ``footwork`` — the subject's own advance or retreat on its wheeled base: the shoulder's
  offset along x1 by keyframes (m, s).

Every object's geometry is given at rest, in metres relative to the subject's shoulder (x1
towards the opponent, x2 up), and moved by a rigid *motion*: ``keyframes`` (offset and angle,
interpolated linearly, held before the first and after the last) or an ``arc`` (rotation about a
pivot at constant angular velocity, the paper's "circular displacement").

:func:`scene_at` evaluates where everything is at a time t, after none, one or several
parries; both the brain and the Avatar use it, so the opponent moves on the same script on
both sides. Its coordinates are the *piste's*: relative to the shoulder where it stands at
rest. With footwork the shoulder moves; :func:`scene_relative_to_shoulder` gives the scene as
the moving shoulder sees it (every object translated by minus the shoulder's offset), which is
what the brain's maps use. The Avatar plays :func:`scene_at` (its ghosts stand on the piste)
while its base carries the limb.
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, PrivateAttr, ValidationError, model_validator

from protocol.errors import SettingsError
from protocol.kinematics import Limb
from protocol.settings import (
    DEFAULT_SETTINGS,
    format_validation_error,
    load_settings,
    read_text_file,
)

Finite = Annotated[float, Field(allow_inf_nan=False)]
Positive = Annotated[float, Field(gt=0, allow_inf_nan=False)]
NonNegative = Annotated[float, Field(ge=0, allow_inf_nan=False)]
Point = tuple[Finite, Finite]

MAX_KEYFRAMES = 1000
MAX_OBSTACLES = 64


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


# ---------------------------------------------------------------------------------- motions


class Keyframe(_Strict):
    t_s: NonNegative
    offset_m: Point = (0.0, 0.0)
    angle_rad: Finite = 0.0


class Keyframes(_Strict):
    """Piecewise-linear rigid motion: offset (m) and rotation about the geometry's ``pivot_m``."""

    kind: Literal["keyframes"] = "keyframes"
    pivot_m: Point = (0.0, 0.0)
    frames: Annotated[list[Keyframe], Field(min_length=1, max_length=MAX_KEYFRAMES)]

    @model_validator(mode="after")
    def _increasing(self) -> Keyframes:
        for i in range(1, len(self.frames)):
            if not self.frames[i].t_s > self.frames[i - 1].t_s:
                raise ValueError(
                    f"frames[{i}].t_s: {self.frames[i].t_s} s must be greater than "
                    f"frames[{i - 1}].t_s = {self.frames[i - 1].t_s} s"
                )
        return self

    def pose(self, t: float) -> tuple[float, float, float]:
        ts = [f.t_s for f in self.frames]
        dx = float(np.interp(t, ts, [f.offset_m[0] for f in self.frames]))
        dy = float(np.interp(t, ts, [f.offset_m[1] for f in self.frames]))
        a = float(np.interp(t, ts, [f.angle_rad for f in self.frames]))
        return dx, dy, a

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`pose` at every time of ``t`` (``(n,)`` s): ``(dx, dy, angle)``, each
        ``(n,)``."""
        ts = [f.t_s for f in self.frames]
        return (np.interp(t, ts, [f.offset_m[0] for f in self.frames]),
                np.interp(t, ts, [f.offset_m[1] for f in self.frames]),
                np.interp(t, ts, [f.angle_rad for f in self.frames]))

    def max_speed(self, reach: float) -> float:
        """Upper bound of the speed (m/s) of a point within ``reach`` m of the pivot."""
        best = 0.0
        for f0, f1 in zip(self.frames, self.frames[1:], strict=False):
            dt = f1.t_s - f0.t_s
            lin = math.hypot(f1.offset_m[0] - f0.offset_m[0], f1.offset_m[1] - f0.offset_m[1])
            ang = abs(f1.angle_rad - f0.angle_rad)
            best = max(best, (lin + ang * reach) / dt)
        return best


class Arc(_Strict):
    """Rotation about ``pivot_m`` at constant angular velocity (counter-clockwise positive)
    between ``start_s`` and ``end_s``; the geometry is at rest before and frozen after."""

    kind: Literal["arc"] = "arc"
    pivot_m: Point
    angular_velocity_rad_s: Finite
    start_s: NonNegative = 0.0
    end_s: Positive | None = None

    @model_validator(mode="after")
    def _ordered(self) -> Arc:
        if self.end_s is not None and not self.end_s > self.start_s:
            raise ValueError(f"end_s: {self.end_s} s must be after start_s = {self.start_s} s")
        return self

    def pose(self, t: float) -> tuple[float, float, float]:
        end = math.inf if self.end_s is None else self.end_s
        tau = min(max(t, self.start_s), end) - self.start_s
        return 0.0, 0.0, self.angular_velocity_rad_s * tau

    def poses(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`pose` at every time of ``t`` (``(n,)`` s)."""
        end = math.inf if self.end_s is None else self.end_s
        tau = np.minimum(np.maximum(t, self.start_s), end) - self.start_s
        zero = np.zeros(np.shape(t))
        return zero, zero.copy(), self.angular_velocity_rad_s * tau

    def max_speed(self, reach: float) -> float:
        return abs(self.angular_velocity_rad_s) * reach


Motion = Annotated[Keyframes | Arc, Field(discriminator="kind")]


def _apply(motion: Keyframes | Arc | None, t: float, pts: np.ndarray) -> np.ndarray:
    """Points ``(n, 2)`` at rest moved by ``motion`` at time t: rotate about the pivot, then
    translate by the offset."""
    if motion is None:
        return pts.copy()
    dx, dy, a = motion.pose(t)
    c, s = math.cos(a), math.sin(a)
    p = np.asarray(motion.pivot_m, dtype=float)
    rel = pts - p
    rot = np.stack([c * rel[:, 0] - s * rel[:, 1], s * rel[:, 0] + c * rel[:, 1]], axis=-1)
    return rot + p + np.array([dx, dy])


# ---------------------------------------------------------------------------------- objects


def _apply_series(motion: Keyframes | Arc | None, t: np.ndarray, pts: np.ndarray
                  ) -> np.ndarray:
    """:func:`_apply` at every time of ``t`` (``(n,)``): ``(n, m, 2)`` points."""
    if motion is None:
        return np.broadcast_to(pts, (len(t),) + pts.shape).copy()
    dx, dy, a = motion.poses(t)
    c, s = np.cos(a)[:, None], np.sin(a)[:, None]
    p = np.asarray(motion.pivot_m, dtype=float)
    rel = pts - p
    rot = np.stack([c * rel[None, :, 0] - s * rel[None, :, 1],
                    s * rel[None, :, 0] + c * rel[None, :, 1]], axis=-1)
    return rot + p + np.stack([dx, dy], axis=-1)[:, None, :]


def _default_lethality() -> list[tuple[float, float]]:
    # height as a fraction of the body (0 feet, 1 top of the head) → lethality L
    return [(0.0, 0.0), (0.85, 1.0), (1.0, 0.4)]


class Body(_Strict):
    """The opponent's body: an axis-aligned rectangle at rest, moved by translation only."""

    x_m: tuple[Finite, Finite] = Field(description="front and back of the body along x1, m")
    y_m: tuple[Finite, Finite] = Field(description="feet and top of the head along x2, m")
    lethality: Annotated[list[tuple[Finite, Finite]], Field(min_length=2)] = Field(
        default_factory=_default_lethality,
        description="(height fraction 0..1 from the feet, L 0..1), piecewise linear",
    )
    motion: Keyframes | None = None

    @model_validator(mode="after")
    def _check(self) -> Body:
        for name in ("x_m", "y_m"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise ValueError(f"{name}: {lo} must be less than {hi}")
        hs = [h for h, _ in self.lethality]
        for i, (h, v) in enumerate(self.lethality):
            if not (0.0 <= h <= 1.0 and 0.0 <= v <= 1.0):
                raise ValueError(f"lethality[{i}]: ({h}, {v}) must lie in [0, 1] × [0, 1]")
            if i and not h > hs[i - 1]:
                raise ValueError(f"lethality[{i}]: height fraction {h} must increase")
        if hs[0] != 0.0 or hs[-1] != 1.0:
            raise ValueError("lethality: the profile must start at height 0 and end at 1")
        if self.motion is not None and any(f.angle_rad != 0 for f in self.motion.frames):
            raise ValueError("motion: the body translates only (angle_rad must be 0)")
        return self

    def lethality_at(self, fraction: float | np.ndarray) -> float | np.ndarray:
        """L at a height fraction (0 feet, 1 top of the head), eq 23's operator."""
        hs = [h for h, _ in self.lethality]
        vs = [v for _, v in self.lethality]
        return np.interp(fraction, hs, vs)


class Blade(_Strict):
    """The opponent's foil where it crosses P: a point or a segment, present in
    ``window_s``."""

    shape: Literal["point", "segment"] = "segment"
    points_m: Annotated[list[Point], Field(min_length=1, max_length=2)]
    window_s: tuple[NonNegative, NonNegative]
    motion: Motion | None = None

    @model_validator(mode="after")
    def _check(self) -> Blade:
        want = 1 if self.shape == "point" else 2
        if len(self.points_m) != want:
            raise ValueError(f"points_m: a {self.shape} needs {want} point(s), "
                             f"got {len(self.points_m)}")
        if self.shape == "segment" and self.points_m[0] == self.points_m[1]:
            raise ValueError("points_m: the segment's two ends coincide")
        lo, hi = self.window_s
        if not lo < hi:
            raise ValueError(f"window_s: the blade enters at {lo} s and must leave after it, "
                             f"not at {hi} s")
        return self


class Obstacle(_Strict):
    """A static object: point, segment or axis-aligned rectangle (``points_m`` two corners)."""

    shape: Literal["point", "segment", "rect"]
    points_m: Annotated[list[Point], Field(min_length=1, max_length=2)]

    @model_validator(mode="after")
    def _check(self) -> Obstacle:
        want = 1 if self.shape == "point" else 2
        if len(self.points_m) != want:
            raise ValueError(f"points_m: a {self.shape} needs {want} point(s)")
        return self


class Objects(_Strict):
    body: Body | None = None
    blade: Blade | None = None
    obstacles: Annotated[list[Obstacle], Field(max_length=MAX_OBSTACLES)] = []


class AfterParry(_Strict):
    """The opponent's reaction to each parry, at t_p (times relative to t_p).

    The blade leaves P ``blade_exit_s`` after the parry (deflected out of the plane). The body
    stops following its own script at the first parry and, after each parry, adds
    ``body_motion`` at t − t_p to its offset (e.g. a step back per parry). With
    ``renewal_s`` the opponent attacks again: that long after each parry the blade plays its own
    script once more, from the start of its window (a renewed attack, which a chain of several
    parries meets); without it the blade stays out of P after the first parry.
    """

    blade_exit_s: NonNegative = 0.0
    body_motion: Keyframes | None = None
    renewal_s: Positive | None = None

    @model_validator(mode="after")
    def _check(self) -> AfterParry:
        if self.renewal_s is not None and not self.renewal_s > self.blade_exit_s:
            raise ValueError(f"renewal_s: the renewed attack at {self.renewal_s} s after a "
                             f"parry must come after the blade has left, at {self.blade_exit_s}"
                             " s")
        return self


# ---------------------------------------------------------------------------------- scenario


class LimbSpec(_Strict):
    """The subject's limb: a settings file (relative to the scenario file) or inline values."""

    settings: str | None = None
    upper_arm_m: Positive | None = None
    forearm_m: Positive | None = None
    foil_m: Positive | None = None
    limits_rad: dict[Literal["shoulder", "elbow", "wrist"], tuple[Finite, Finite]] | None = None

    @model_validator(mode="after")
    def _one_way(self) -> LimbSpec:
        inline = (self.upper_arm_m, self.forearm_m, self.foil_m)
        if self.settings is not None and any(v is not None for v in inline):
            raise ValueError("give either settings or the inline lengths, not both")
        if self.settings is None and any(v is None for v in inline):
            raise ValueError("inline limb needs upper_arm_m, forearm_m and foil_m")
        if self.limits_rad is not None and set(self.limits_rad) != {"shoulder", "elbow", "wrist"}:
            raise ValueError("limits_rad: give shoulder, elbow and wrist")
        return self


class Start(_Strict):
    """The subject's start configuration: joint angles, or a hand point and a wrist angle."""

    joints_rad: tuple[Finite, Finite, Finite] | None = None
    hand_m: Point | None = None
    alpha_rad: Finite | None = None

    @model_validator(mode="after")
    def _one_way(self) -> Start:
        if (self.joints_rad is None) == (self.hand_m is None):
            raise ValueError("give either joints_rad or hand_m (with alpha_rad)")
        if self.hand_m is not None and self.alpha_rad is None:
            raise ValueError("alpha_rad: required with hand_m")
        return self


class Speeds(_Strict):
    """The subject's maximum hand speed and wrist speed (SPEC section 6)."""

    hand_m_s: Positive
    wrist_rad_s: Positive


class LatticeSpec(_Strict):
    r: Annotated[int, Field(ge=4, le=128)] = 32
    k: Annotated[int, Field(ge=4, le=128)] = 32


class FootworkFrame(_Strict):
    t_s: NonNegative
    offset_m: Finite = Field(description="the shoulder's offset along x1 from rest, m")


class Footwork(_Strict):
    """The subject's advance (positive) or retreat along x1 on its base: the shoulder's offset
    by keyframes, interpolated linearly, held before the first and after the last."""

    frames: Annotated[list[FootworkFrame], Field(min_length=1, max_length=MAX_KEYFRAMES)]

    @model_validator(mode="after")
    def _increasing(self) -> Footwork:
        for i in range(1, len(self.frames)):
            if not self.frames[i].t_s > self.frames[i - 1].t_s:
                raise ValueError(f"frames[{i}].t_s: {self.frames[i].t_s} s must be greater "
                                 f"than frames[{i - 1}].t_s = {self.frames[i - 1].t_s} s")
        return self

    def offset(self, t: float) -> float:
        return float(np.interp(t, [f.t_s for f in self.frames],
                               [f.offset_m for f in self.frames]))

    def max_speed(self) -> float:
        """The fastest the shoulder moves, m/s."""
        return max((abs(f1.offset_m - f0.offset_m) / (f1.t_s - f0.t_s)
                    for f0, f1 in zip(self.frames, self.frames[1:], strict=False)),
                   default=0.0)


class _LimbCache:
    """The limb a :class:`Scenario` resolved, with the spec and base_dir it was resolved for
    (a ``model_copy`` shares the holder: the value is used only while they match). Equal to
    any other, so that two scenarios compare by their fields alone."""

    def __init__(self) -> None:
        self.value: tuple[LimbSpec, Path | None, Limb] | None = None

    def __eq__(self, other: object) -> bool:
        return isinstance(other, _LimbCache)

    def __hash__(self) -> int:
        return 0


class ObservationSpec(_Strict):
    """What a sensor of the opponent adds to the truth (issue 16): independent Gaussian noise of
    standard deviation ``noise_m`` (m) on every coordinate of the body box and of the blade's
    points, drawn from a generator seeded by ``seed`` and the instant (so an observation at a
    given scene time is the same whoever asks and however often)."""

    noise_m: NonNegative = Field(default=0.0, description="standard deviation per coordinate, m")
    seed: Annotated[int, Field(ge=0, le=2**32 - 1)] = 0

    def perturb(self, state: SceneState) -> SceneState:
        """``state`` as the sensor reports it (the same object without noise)."""
        if self.noise_m == 0.0:
            return state
        # the instant in microseconds: distinct draws for distinct frames, repeatable
        rng = np.random.default_rng([self.seed, int(round(max(state.t, 0.0) * 1e6))])
        body = None
        if state.body is not None:
            b = np.asarray(state.body, dtype=float) + rng.normal(0.0, self.noise_m, 4)
            # the box keeps its order (front < back, feet < top) whatever the draw
            xs, ys = sorted(b[:2]), sorted(b[2:])
            body = (float(xs[0]), float(xs[1]), float(ys[0]), float(ys[1]))
        blade = None
        if state.blade is not None:
            blade = state.blade + rng.normal(0.0, self.noise_m, state.blade.shape)
        return SceneState(t=state.t, body=body, blade=blade, obstacles=state.obstacles)


class Scenario(_Strict):
    name: str = Field(min_length=1, max_length=200)
    description: str = ""
    limb: LimbSpec = LimbSpec(settings=None, upper_arm_m=0.15, forearm_m=0.15, foil_m=0.45)
    start: Start
    speeds: Speeds
    lattice: LatticeSpec = LatticeSpec()
    horizon_s: Positive
    objects: Objects = Objects()
    after_parry: AfterParry = AfterParry()
    footwork: Footwork | None = None
    observation: ObservationSpec = ObservationSpec()

    def shoulder_offset(self, t: float) -> float:
        """The shoulder's offset along x1 at time t, m (0 without footwork)."""
        return 0.0 if self.footwork is None else self.footwork.offset(t)

    def shoulder_offsets(self, t: np.ndarray) -> np.ndarray:
        """:meth:`shoulder_offset` at every time of ``t`` (``(n,)`` s)."""
        if self.footwork is None:
            return np.zeros(np.shape(t))
        f = self.footwork.frames
        return np.interp(t, [x.t_s for x in f], [x.offset_m for x in f])

    _limb: _LimbCache = PrivateAttr(default_factory=lambda: _LimbCache())

    def limb_model(self, base_dir: Path | None = None) -> Limb:
        """The subject's limb; a ``settings`` reference is read relative to ``base_dir``.

        Resolved once per scenario: the settings file (a reference, or the default limits of
        an inline limb without its own) is read on the first call only."""
        cached = self._limb.value
        if cached is not None and cached[0] == self.limb and cached[1] == base_dir:
            return cached[2]
        limb = self._resolve_limb(base_dir)
        self._limb.value = (self.limb, base_dir, limb)
        return limb

    def _resolve_limb(self, base_dir: Path | None) -> Limb:
        spec = self.limb
        if spec.settings is not None:
            path = Path(spec.settings)
            if not path.is_absolute():
                path = (base_dir or Path.cwd()) / path
            limb = load_settings(path).limb_model()
        else:
            assert spec.upper_arm_m and spec.forearm_m and spec.foil_m
            limits = (_default_limits() if spec.limits_rad is None else
                      (spec.limits_rad["shoulder"], spec.limits_rad["elbow"],
                       spec.limits_rad["wrist"]))
            limb = Limb(spec.upper_arm_m, spec.forearm_m, spec.foil_m, limits=limits)
        if spec.limits_rad is not None:
            lim = spec.limits_rad
            limb = Limb(limb.upper_arm, limb.forearm, limb.foil,
                        limits=(lim["shoulder"], lim["elbow"], lim["wrist"]))
        return limb

    def resolved(self, base_dir: Path | None = None) -> Scenario:
        """The same scenario with an inline limb, so that it can travel over the wire."""
        limb = self.limb_model(base_dir)
        spec = LimbSpec(upper_arm_m=limb.upper_arm, forearm_m=limb.forearm, foil_m=limb.foil,
                        limits_rad={"shoulder": limb.limits[0], "elbow": limb.limits[1],
                                    "wrist": limb.limits[2]})
        return self.model_copy(update={"limb": spec})

    def max_object_speed(self) -> float:
        """Upper bound of the speed of any point of any object, m/s (for tunnelling bounds)."""
        best = 0.0
        objs = self.objects
        if objs.blade is not None and objs.blade.motion is not None:
            pivot = np.asarray(objs.blade.motion.pivot_m)
            reach = max(float(np.hypot(*(np.asarray(p) - pivot))) for p in objs.blade.points_m)
            best = max(best, objs.blade.motion.max_speed(reach))
        for motion in (objs.body.motion if objs.body else None, self.after_parry.body_motion):
            if motion is not None:
                best = max(best, motion.max_speed(0.0))
        return best

    def max_relative_speed(self) -> float:
        """Upper bound of the speed of any object point relative to the shoulder, m/s: the
        objects' own speed plus the footwork's."""
        footwork = 0.0 if self.footwork is None else self.footwork.max_speed()
        return self.max_object_speed() + footwork


@functools.lru_cache(maxsize=1)
def _default_limits() -> tuple[tuple[float, float], tuple[float, float], tuple[float, float]]:
    """The joint limits of the default settings, for inline limbs without their own (read
    once per process)."""
    return load_settings(DEFAULT_SETTINGS).limb_model().limits


def parse_scenario(data: Any, source: str = "<scenario>") -> Scenario:
    try:
        return Scenario.model_validate(data)
    except ValidationError as err:
        raise SettingsError(format_validation_error(source, err)) from None


# The largest scenario file read, bytes: the examples are 2-6 KB, MAX_KEYFRAMES keyframes with
# their obstacles some hundred KB.
MAX_SCENARIO_BYTES = 1024 * 1024


class _NoAliasLoader(yaml.SafeLoader):
    """PyYAML's safe loader without aliases: ``*name`` repeats a node without copying its text,
    so that nested aliases expand exponentially (a 1 KB "billion laughs" file holds 10⁹
    values). A scenario has no use for them."""

    def compose_node(self, parent: yaml.Node | None, index: int) -> yaml.Node | None:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()
            raise yaml.composer.ComposerError(
                None, None, f"YAML aliases (*{event.anchor}) are not allowed in a scenario: "
                "write the value out", event.start_mark)
        node: yaml.Node | None = super().compose_node(parent, index)
        return node


def load_scenario(path: str | Path) -> Scenario:
    """Read a scenario from YAML (``.yaml``/``.yml``) or JSON, with its limb resolved inline.
    YAML aliases are refused, and files over :data:`MAX_SCENARIO_BYTES`.

    Raises:
        SettingsError: missing or oversized file, bad syntax, an alias, or a field that fails
            validation; the message names the file, the field and the reason.
    """
    p = Path(path)
    try:
        size = p.stat().st_size
    except OSError:
        size = 0  # read_text_file says why
    if size > MAX_SCENARIO_BYTES:
        raise SettingsError(f"{p}: {size} bytes is over the limit of {MAX_SCENARIO_BYTES} "
                            "bytes for a scenario file")
    text = read_text_file(p, "scenario")
    if len(text) > MAX_SCENARIO_BYTES:  # grown since, or not a regular file
        raise SettingsError(f"{p}: over the limit of {MAX_SCENARIO_BYTES} bytes for a "
                            "scenario file")
    try:
        data = json.loads(text) if p.suffix == ".json" else yaml.load(  # noqa: S506
            text, Loader=_NoAliasLoader)
    except (json.JSONDecodeError, yaml.YAMLError) as err:
        raise SettingsError(f"{p}: not valid {'JSON' if p.suffix == '.json' else 'YAML'}: "
                            f"{err}") from None
    if not isinstance(data, dict):
        raise SettingsError(f"{p}: a scenario must be a mapping of keys, got "
                            f"{type(data).__name__}")
    scenario = parse_scenario(data, str(p))
    try:
        # a settings reference is relative to the scenario file: resolve it here, once
        return scenario.resolved(p.parent)
    except SettingsError as err:
        raise SettingsError(f"{p}: limb.settings: {err}") from None


# ---------------------------------------------------------------------------------- playback


@dataclass(frozen=True)
class SceneState:
    """Where the objects are at one instant, m, relative to the shoulder.

    Attributes:
        body: ``(x_front, x_back, y_feet, y_top)`` or None.
        blade: ``(n, 2)`` points (1 for a point, 2 for a segment), or None when out of P.
        obstacles: list of ``(shape, (n, 2) points)``.
    """

    t: float
    body: tuple[float, float, float, float] | None
    blade: np.ndarray | None
    obstacles: list[tuple[str, np.ndarray]]


Parries = float | Sequence[float] | None
"""The parries that have happened: none, one instant, or several instants (s, scene time)."""


def parry_instants(parries: Parries) -> tuple[float, ...]:
    """The parry instants, sorted (``()`` for none)."""
    if parries is None:
        return ()
    if isinstance(parries, (int, float)):
        return (float(parries),)
    return tuple(sorted(float(p) for p in parries))


@dataclass(frozen=True)
class BladePass:
    """One pass of the opponent's blade through P: present from ``start_s`` to ``end_s``
    (inclusive), where it stands as its script says at t − ``shift_s``."""

    start_s: float
    end_s: float
    shift_s: float


def blade_passes(scenario: Scenario, parries: Parries = None) -> list[BladePass]:
    """The blade's passes through P given the parries.

    The first pass is the blade's own window. The j-th parry ends the pass in progress
    ``after_parry.blade_exit_s`` later (if it is still under way) and, with
    ``after_parry.renewal_s``, starts the next pass that long after the parry: the script
    again, shifted. Passes a parry ended before they began are left out."""
    blade = scenario.objects.blade
    if blade is None:
        return []
    lo, hi = blade.window_s
    react = scenario.after_parry
    out = []
    start = lo
    for p in parry_instants(parries):
        end = min(start + (hi - lo), p + react.blade_exit_s)
        if end >= start:
            out.append(BladePass(start, end, start - lo))
        if react.renewal_s is None:
            return out
        start = p + react.renewal_s
    out.append(BladePass(start, start + (hi - lo), start - lo))
    return out


def _body_offset(scenario: Scenario, t: float, parries: Parries) -> tuple[float, float]:
    body = scenario.objects.body
    assert body is not None

    def own(tt: float) -> tuple[float, float]:
        if body.motion is None:
            return (0.0, 0.0)
        dx, dy, _ = body.motion.pose(tt)
        return (dx, dy)

    react = scenario.after_parry.body_motion
    done = [p for p in parry_instants(parries) if p <= t]
    if not done or react is None:
        return own(t)
    bx, by = own(done[0])
    for p in done:
        dx, dy, _ = react.pose(t - p)
        bx, by = bx + dx, by + dy
    return (bx, by)


def scene_at(scenario: Scenario, t: float, parry_time: Parries = None) -> SceneState:
    """The scene at time t (s), after the parries at ``parry_time`` (one instant or several;
    those later than t have not happened yet)."""
    objs = scenario.objects
    body = None
    if objs.body is not None:
        dx, dy = _body_offset(scenario, t, parry_time)
        body = (objs.body.x_m[0] + dx, objs.body.x_m[1] + dx,
                objs.body.y_m[0] + dy, objs.body.y_m[1] + dy)
    blade = None
    if objs.blade is not None:
        for bp in blade_passes(scenario, [p for p in parry_instants(parry_time) if p <= t]):
            if bp.start_s <= t <= bp.end_s:
                blade = _apply(objs.blade.motion, t - bp.shift_s,
                               np.asarray(objs.blade.points_m, dtype=float))
    obstacles: list[tuple[str, np.ndarray]] = [
        (str(o.shape), np.asarray(o.points_m, dtype=float)) for o in objs.obstacles
    ]
    return SceneState(t=t, body=body, blade=blade, obstacles=obstacles)


def scene_relative_to_shoulder(scenario: Scenario, t: float,
                               parry_time: Parries = None) -> SceneState:
    """:func:`scene_at` as the shoulder sees it at time t: every object translated by minus
    the shoulder's offset (the footwork) along x1. Without footwork, :func:`scene_at`."""
    state = scene_at(scenario, t, parry_time)
    dx = scenario.shoulder_offset(t)
    if dx == 0.0:
        return state
    shift = np.array([dx, 0.0])
    body = None if state.body is None else (state.body[0] - dx, state.body[1] - dx,
                                            state.body[2], state.body[3])
    blade = None if state.blade is None else state.blade - shift
    obstacles = [(kind, pts - shift) for kind, pts in state.obstacles]
    return SceneState(t=state.t, body=body, blade=blade, obstacles=obstacles)


@dataclass(frozen=True)
class SceneSeries:
    """The scene at ``n`` instants, as arrays (:func:`scene_series`): what
    :func:`scene_relative_to_shoulder` gives one instant at a time, for all at once.

    Attributes:
        t: ``(n,)`` s.
        body: ``(n, 4)`` ``(x_front, x_back, y_feet, y_top)`` m (a row of NaN: no body at
            that instant), or None without a body.
        blade: ``(n, m, 2)`` points m (NaN where the blade is out of P), or None without one.
        present: ``(n,)`` whether the blade is in P.
        obstacles: ``(shape, (n, k, 2) points)`` per obstacle.
    """

    t: np.ndarray
    body: np.ndarray | None
    blade: np.ndarray | None
    present: np.ndarray
    obstacles: list[tuple[str, np.ndarray]]

    def __len__(self) -> int:
        return len(self.t)

    def state(self, i: int) -> SceneState:
        """Instant ``i`` as a :class:`SceneState`."""
        body = (None if self.body is None or np.isnan(self.body[i, 0])
                else tuple(float(v) for v in self.body[i]))
        blade = None if self.blade is None or not self.present[i] else self.blade[i].copy()
        return SceneState(t=float(self.t[i]), body=body,  # type: ignore[arg-type]
                          blade=blade, obstacles=[(k, p[i].copy()) for k, p in self.obstacles])


def scene_series(scenario: Scenario, times: Sequence[float] | np.ndarray,
                 parry_time: Parries = None) -> SceneSeries:
    """:func:`scene_relative_to_shoulder` at every time of ``times`` at once (vectorised; the
    same arithmetic, tested equal instant by instant): the objects after the parries at
    ``parry_time`` that have happened by each instant, as the (possibly moving) shoulder
    sees them."""
    t = np.asarray(times, dtype=float).reshape(-1)
    n = len(t)
    objs = scenario.objects
    done_all = parry_instants(parry_time)
    # instants between two parries share what has happened: group them by the parries done
    group = np.searchsorted(np.asarray(done_all, dtype=float), t, side="right")
    shift = scenario.shoulder_offsets(t)
    body = None
    if objs.body is not None:
        dx, dy = np.zeros(n), np.zeros(n)
        own = objs.body.motion
        react = scenario.after_parry.body_motion
        for j in np.unique(group):
            m = group == j
            done = done_all[:j]
            if not done or react is None:
                if own is not None:
                    ox, oy, _ = own.poses(t[m])
                    dx[m], dy[m] = ox, oy
                continue
            bx, by = (0.0, 0.0) if own is None else own.pose(done[0])[:2]
            ax, ay = np.full(m.sum(), bx), np.full(m.sum(), by)
            for p in done:
                rx, ry, _ = react.poses(t[m] - p)
                ax, ay = ax + rx, ay + ry
            dx[m], dy[m] = ax, ay
        body = np.stack([objs.body.x_m[0] + dx - shift, objs.body.x_m[1] + dx - shift,
                         objs.body.y_m[0] + dy, objs.body.y_m[1] + dy], axis=-1)
    blade = None
    present = np.zeros(n, dtype=bool)
    if objs.blade is not None:
        rest = np.asarray(objs.blade.points_m, dtype=float)
        blade = np.full((n, len(rest), 2), np.nan)
        for j in np.unique(group):
            in_group = group == j
            for bp in blade_passes(scenario, done_all[:j]):
                m = in_group & (bp.start_s <= t) & (t <= bp.end_s)
                if m.any():  # a later pass overrides an earlier one, as scene_at does
                    blade[m] = _apply_series(objs.blade.motion, t[m] - bp.shift_s, rest)
                    present |= m
        blade[present, :, 0] -= shift[present, None]
    obstacles = []
    for o in objs.obstacles:
        pts = np.broadcast_to(np.asarray(o.points_m, dtype=float),
                              (n, len(o.points_m), 2)).copy()
        pts[:, :, 0] -= shift[:, None]
        obstacles.append((str(o.shape), pts))
    return SceneSeries(t=t, body=body, blade=blade, present=present, obstacles=obstacles)
