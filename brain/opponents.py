"""A seeded generator of opponents the brain has not seen (issue 16, part 5).

:func:`generate` draws an opponent of a *family* from a seed and writes it as a
:class:`protocol.scenario.Scenario` on the brain's own side (limb, start, speeds, lattice of a
base scenario): a body that stands, steps in or steps back, and a blade attack:

==================  ======================================================================
family              the attack
==================  ======================================================================
``arc-above``       the blade, held up from the opponent's hand, turns down onto the
                    subject (counter-clockwise, as ``parry-riposte.yaml``), about a pivot
                    drawn near the hand, at a drawn speed and start time
``arc-below``       the mirror image: held low, it turns up (clockwise)
``thrust``          a straight thrust: the blade, held level or slanted, translates towards
                    the subject at a drawn velocity (keyframes)
``flash``           *cannot be parried in time*: a cut so fast and so close (upright,
                    1–3 cm above the subject's upper arm at its start configuration,
                    coming down at 1.5–2 m/s) that the blade touches the arm within
                    :data:`FLASH_HIT_S` of entering P — before the brain has the
                    :data:`brain.predict.MIN_BLADE_FRAMES` frames it needs to predict at
                    50 Hz telemetry, let alone move
==================  ======================================================================

The other families leave the brain at least :data:`PARRY_TIME_S` between the blade's entry
into P and its first touch of the limb held still (checked by the tests over many seeds).
Every family's body steps in, steps back or stands (drawn). The draws are uniform in stated
ranges (the constants below); the same (family, seed) always gives the same opponent.
:func:`time_to_touch` says when the blade first touches the subject's arm or foil held at its
start configuration, by dense sampling (1 ms) of the exact segment distances — what the
``flash`` family guarantees is checked with it, and the tests check it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from brain.contact import segment_distance
from protocol.bodies import BLADE_RADIUS_M, SEGMENT_RADIUS_M
from protocol.kinematics import forward, inverse
from protocol.scenario import Scenario, scene_at

Family = Literal["arc-above", "arc-below", "thrust", "flash"]
FAMILIES: tuple[Family, ...] = ("arc-above", "arc-below", "thrust", "flash")

PARRY_TIME_S = 0.2
"""The parryable families' blade touches the limb held still no sooner than this, s."""
FLASH_HIT_S = 0.04
"""A ``flash`` attack touches the subject within this long of entering P, s."""
ARC_SPEED_RAD_S = (0.4, 1.6)
THRUST_SPEED_M_S = (0.15, 0.5)
ATTACK_START_S = (0.3, 1.0)
BODY_STEP_M = (0.03, 0.08)
BLADE_LENGTH_M = (0.4, 0.55)
PIVOT_JITTER_M = 0.05
HORIZON_S = 4.0
BODY_FRONT_M = (0.72, 0.80)


@dataclass(frozen=True)
class Ranges:
    """The intervals the draws are uniform in (a family file of situations may narrow or
    widen them, :mod:`brain.families`); the defaults are the module's constants."""

    arc_speed_rad_s: tuple[float, float] = ARC_SPEED_RAD_S
    thrust_speed_m_s: tuple[float, float] = THRUST_SPEED_M_S
    attack_start_s: tuple[float, float] = ATTACK_START_S
    body_step_m: tuple[float, float] = BODY_STEP_M
    body_front_m: tuple[float, float] = BODY_FRONT_M
    blade_length_m: tuple[float, float] = BLADE_LENGTH_M
    pivot_jitter_m: float = PIVOT_JITTER_M

    def __post_init__(self) -> None:
        for name in ("arc_speed_rad_s", "thrust_speed_m_s", "attack_start_s", "body_step_m",
                     "body_front_m", "blade_length_m"):
            lo, hi = getattr(self, name)
            if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo <= hi):
                raise ValueError(f"{name}: [{lo}, {hi}] must be finite, 0 <= low <= high")
        if not (math.isfinite(self.pivot_jitter_m) and 0.0 <= self.pivot_jitter_m <= 0.2):
            raise ValueError(f"pivot_jitter_m: {self.pivot_jitter_m} must be in [0, 0.2] m")
        if self.attack_start_s[1] > HORIZON_S - 1.0:
            raise ValueError(f"attack_start_s: {self.attack_start_s[1]} s leaves less than 1 s "
                             f"of the {HORIZON_S} s bout for the attack")


DEFAULT_RANGES = Ranges()


@dataclass(frozen=True)
class Opponent:
    """A generated opponent: its family and seed, the scenario, and whether a parry is
    possible in time (False only for ``flash``)."""

    family: Family
    seed: int
    scenario: Scenario
    parryable: bool
    body_step: Literal["in", "back", "none"]


def _body(rng: np.random.Generator, rg: Ranges
          ) -> tuple[dict[str, Any], Literal["in", "back", "none"]]:
    front = float(rng.uniform(*rg.body_front_m))
    body: dict[str, Any] = {"x_m": [front, front + 0.24], "y_m": [-1.40, 0.35]}
    step: Literal["in", "back", "none"] = ("in", "back", "none")[int(rng.integers(3))]
    if step != "none":
        d = float(rng.uniform(*rg.body_step_m)) * (-1 if step == "in" else 1)
        t0 = float(rng.uniform(0.0, 0.5))
        body["motion"] = {"kind": "keyframes", "frames": [
            {"t_s": t0, "offset_m": [0.0, 0.0]},
            {"t_s": t0 + float(rng.uniform(0.4, 1.0)), "offset_m": [d, 0.0]}]}
    return body, step


def _arc(rng: np.random.Generator, above: bool, rg: Ranges) -> dict[str, Any]:
    length = float(rng.uniform(*rg.blade_length_m))
    if above:
        # held up, the tip back towards the subject and up 30–50 degrees
        hand = np.array([rng.uniform(0.55, 0.68), rng.uniform(0.10, 0.25)])
        lean = math.radians(float(rng.uniform(30.0, 50.0)))
    else:
        # held low, below the subject's foil (en garde it points down-forward to about
        # (0.56, -0.40) m), the tip back and down 5–20 degrees
        hand = np.array([rng.uniform(0.55, 0.68), rng.uniform(-0.60, -0.50)])
        lean = -math.radians(float(rng.uniform(5.0, 20.0)))
    sign = 1.0 if above else -1.0
    tip = hand + length * np.array([-math.cos(lean), math.sin(lean)])
    pivot = hand + rng.uniform(-rg.pivot_jitter_m, rg.pivot_jitter_m, 2)
    start = float(rng.uniform(*rg.attack_start_s))
    omega = sign * float(rng.uniform(*rg.arc_speed_rad_s))
    return {"shape": "segment", "points_m": [hand.tolist(), tip.tolist()],
            "window_s": [start, HORIZON_S - 0.5],
            "motion": {"kind": "arc", "pivot_m": pivot.tolist(), "angular_velocity_rad_s": omega,
                       "start_s": start, "end_s": HORIZON_S - 0.5}}


def _thrust(rng: np.random.Generator, rg: Ranges) -> dict[str, Any]:
    length = float(rng.uniform(*rg.blade_length_m))
    tip = np.array([rng.uniform(0.40, 0.55), rng.uniform(-0.10, 0.25)])
    speed = float(rng.uniform(*rg.thrust_speed_m_s))
    slant = math.radians(float(rng.uniform(-20.0, 20.0)))
    start = float(rng.uniform(*rg.attack_start_s))
    duration = 1.5
    direction = np.array([-math.cos(slant), -math.sin(slant)])  # towards the subject
    hand = tip - length * direction
    travel = (speed * duration * direction).tolist()
    return {"shape": "segment", "points_m": [hand.tolist(), tip.tolist()],
            "window_s": [start, start + duration],
            "motion": {"kind": "keyframes", "frames": [
                {"t_s": start, "offset_m": [0.0, 0.0]},
                {"t_s": start + duration, "offset_m": travel}]}}


def _flash(rng: np.random.Generator, base: Scenario, rg: Ranges) -> dict[str, Any]:
    """A blade that appears upright just above the subject's upper arm (at its start
    configuration) and comes down on it at 1.5–2 m/s: it touches within 1–3 cm / speed."""
    limb = base.limb_model()
    q = _start_joints(base)
    pose = forward(limb, q)
    u = float(rng.uniform(0.3, 0.7))
    on_arm = np.asarray(pose.shoulder) + u * (np.asarray(pose.elbow) - np.asarray(pose.shoulder))
    gap = float(rng.uniform(0.01, 0.03))
    speed = float(rng.uniform(1.5, 2.0))
    # the arm slopes: the vertical line at x = on_arm[0] meets the arm's axis there, and the
    # capsules touch once the lower end is (r_arm + r_blade) / cos(slope) above it at most
    low = on_arm + np.array([0.0, SEGMENT_RADIUS_M["upper_arm"] + BLADE_RADIUS_M + gap])
    length = float(rng.uniform(*rg.blade_length_m))
    start = float(rng.uniform(*rg.attack_start_s))
    duration = 0.3
    return {"shape": "segment", "points_m": [(low + [0.0, length]).tolist(), low.tolist()],
            "window_s": [start, start + duration],
            "motion": {"kind": "keyframes", "frames": [
                {"t_s": start, "offset_m": [0.0, 0.0]},
                {"t_s": start + duration, "offset_m": [0.0, -speed * duration]}]}}


def _start_joints(scenario: Scenario) -> np.ndarray:
    start = scenario.start
    if start.joints_rad is not None:
        return np.asarray(start.joints_rad, dtype=float)
    assert start.hand_m is not None and start.alpha_rad is not None
    return inverse(scenario.limb_model(), np.asarray(start.hand_m), float(start.alpha_rad))


def generate(family: Family, seed: int, base: Scenario,
             ranges: Ranges = DEFAULT_RANGES) -> Opponent:
    """The opponent of ``family`` drawn from ``seed`` within ``ranges``, on the brain's side
    of ``base`` (its limb, start, speeds, lattice; its opponent, reaction and footwork are
    replaced)."""
    if family not in FAMILIES:
        raise ValueError(f"family: {family!r} is not one of {', '.join(FAMILIES)}")
    rng = np.random.default_rng([FAMILIES.index(family), seed])
    body, step = _body(rng, ranges)
    if family in ("arc-above", "arc-below"):
        blade = _arc(rng, family == "arc-above", ranges)
    elif family == "thrust":
        blade = _thrust(rng, ranges)
    else:
        blade = _flash(rng, base, ranges)
    data = base.model_dump(mode="json")
    data.update(
        name=f"{family}-{seed}", description=f"generated opponent: {family}, seed {seed}",
        horizon_s=HORIZON_S, footwork=None,
        objects={"body": body, "blade": blade},
        after_parry={"blade_exit_s": 0.0, "body_motion": {"kind": "keyframes", "frames": [
            {"t_s": 0.0, "offset_m": [0.0, 0.0]}, {"t_s": 1.0, "offset_m": [0.03, 0.0]}]}})
    scenario = Scenario.model_validate(data)
    return Opponent(family, seed, scenario, family != "flash", step)


def opponents(n: int, seed: int, base: Scenario,
              families: tuple[Family, ...] = FAMILIES) -> list[Opponent]:
    """``n`` opponents, families in turn, seeds drawn from ``seed``."""
    rng = np.random.default_rng(seed)
    return [generate(families[i % len(families)], int(rng.integers(2**31)), base)
            for i in range(n)]


def time_to_touch(scenario: Scenario, step_s: float = 1e-3,
                  until_s: float | None = None) -> float | None:
    """When the blade first touches the subject's limb held still at its start configuration
    (the capsules' radii counted), s on the scene clock; None if it never does. Sampled every
    ``step_s`` over the blade's window (or up to ``until_s`` after its start)."""
    blade = scenario.objects.blade
    if blade is None or len(blade.points_m) != 2:
        return None
    limb = scenario.limb_model()
    pose = forward(limb, _start_joints(scenario))
    links = [(pose.shoulder, pose.elbow, SEGMENT_RADIUS_M["upper_arm"]),
             (pose.elbow, pose.hand, SEGMENT_RADIUS_M["forearm"]),
             (pose.hand, pose.tip, SEGMENT_RADIUS_M["foil"])]
    lo, hi = blade.window_s
    if until_s is not None:
        hi = min(hi, lo + until_s)
    for t in np.arange(lo, hi + step_s / 2, step_s):
        state = scene_at(scenario, float(t))
        if state.blade is None:
            continue
        a, b = state.blade[0], state.blade[1]
        for p, q2, radius in links:
            if float(segment_distance(a, b, np.asarray(p), np.asarray(q2))) <= \
                    radius + BLADE_RADIUS_M:
                return float(t)
    return None
