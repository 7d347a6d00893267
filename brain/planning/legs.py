"""Legs: one motif made executable — extract, follow through, verify, cut.

A leg is the trajectory of one motif of a chain, from the cell where its map starts to the cell
of the motif, extended by a follow-through to make the contact, verified in continuous time
against the exact limb and the scene (with the bodies' thickness), and cut shortly after its
contact, where the next leg starts. :func:`make_leg` does that for any motif;
:func:`parry_leg` adds what a parry must also satisfy (touch nothing after its contact, hold
at its cell). Each refusal is a :class:`Rejection` naming the check that failed, so that a
user can count them (``brain strategy`` prints the counts when no chain executes).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from brain.contact import physical_tolerance
from brain.contact_kernels import classify_series_compiled
from brain.gcm import MapResult
from brain.lattice import ATTACK, DEFENCE, FREE, LABEL_NAMES, Lattice
from brain.planning.context import Cell, PlanningContext, SceneLabels
from brain.trajectory import Trajectory, Verification, extract, verify
from protocol.kinematics import JOINT_NAMES, feasible, forward, inverse
from protocol.scenario import Scenario, scene_series

FOLLOW_THROUGH_S = {DEFENCE: 0.15, ATTACK: 0.2}
"""How long a leg may go on after reaching its cell to make the contact: a parry holds its
position and lets the blade come onto the foil; an attack carries on in its last direction."""
AFTER_CONTACT_S = {DEFENCE: 0.01, ATTACK: 0.1}
"""How long a leg goes on after its contact: the riposte starts 10 ms after the parry's
contact; the attack presses for 100 ms (the arm's tracking lags the plan by about 10 ms)."""

CHECKS = {
    "extract": "no trajectory to the cell",
    "verify": "an unintended contact or a joint limit on the way",
    "contact": "the limb never makes the intended contact",
    "speed": "a joint would exceed its speed limit",
    "after": "the parry touches something after its contact",
    "depth": "the parry only grazes the blade (not made at the context's parry depth)",
    "crisp": "the blade creeps onto the foil (the parry's depth comes too long after its "
             "first touch)",
    "hold": "the parry does not hold at its cell",
    "map": "not a defence cell of its map",
    "margin": "the attack misses the body standing further back (the live riposte's margin)",
    "deadline": "the search ran out of time (the live parry must be streamed by its deadline, "
                "the riposte before the parry's points run out)",
    "no-riposte": "no riposte (attack) of its map passes the checks",
    "nothing-to-parry": "nothing to parry after it",
}
"""The checks a motif can fail, by key (:attr:`Rejection.check`), in words."""


@dataclass(frozen=True)
class Rejection:
    """Why a motif was not chosen: ``stage`` ("parry 1", "riposte after (a, b, k)", …), the
    motif's cell, the key of the check it failed (:data:`CHECKS`) and the details."""

    stage: str
    cell: Cell
    check: str
    detail: str

    def __str__(self) -> str:
        return f"{self.stage} {self.cell}: {self.detail}"


@dataclass
class Leg:
    """One motif of a chain: its trajectory and its continuous-time check.

    ``parry_time`` is the parries that happened before it (a tuple, empty for the first)."""

    trajectory: Trajectory
    verification: Verification
    parry_time: tuple[float, ...]

    @property
    def contact_time(self) -> float | None:
        """Scene time of the leg's first contact, s."""
        v = self.verification
        return None if v.first_contact_s is None else self.trajectory.t0 + v.first_contact_s

    @property
    def end_time(self) -> float:
        """Scene time of the leg's last sample (where the next leg starts), s."""
        return self.trajectory.t0 + float(self.trajectory.times[-1])


def follow_through(traj: Trajectory, intended: int, lattice: Lattice,
                   limits: NDArray[np.float64] | None = None) -> Trajectory:
    """The leg extended by its follow-through (:data:`FOLLOW_THROUGH_S`), sampled as the leg.

    An attack carries on at the leg's last velocity while the limb stays feasible and, given
    joint speed ``limits`` (rad/s), while no joint would exceed them: then it holds."""
    dt = float(traj.times[1] - traj.times[0]) if len(traj.times) > 1 else 0.001
    n = int(round(FOLLOW_THROUGH_S[intended] / dt))
    hand = np.repeat(traj.hand[-1:], n, axis=0)
    alpha = np.repeat(traj.alpha[-1:], n)
    if intended == ATTACK and len(traj.times) > 1:
        # carry on at the leg's last velocity, as far as the limb stays feasible
        k = max(1, min(len(traj.times) - 1, int(round(0.02 / dt))))
        vh = (traj.hand[-1] - traj.hand[-1 - k]) / (k * dt)
        va = (traj.alpha[-1] - traj.alpha[-1 - k]) / (k * dt)
        steps = np.arange(1, n + 1)[:, None] * dt
        hand = traj.hand[-1] + steps * vh
        alpha = traj.alpha[-1] + steps[:, 0] * va
        ok = feasible(lattice.limb, hand, alpha)
        stop = int(np.argmin(ok)) if not ok.all() else n
        if limits is not None and stop:
            # near the edge of reach a steady hand needs ever faster joints (measured: a
            # riposte's shoulder at 22 rad/s, refused for it after three verifications)
            q = inverse(lattice.limb, hand[:stop], alpha[:stop], check_limits=False,
                        field="follow-through")
            rate = np.abs(np.diff(np.vstack([traj.joints[-1:], q]), axis=0)) / dt
            fast = (rate > limits).any(axis=1)
            stop = int(np.argmax(fast)) if fast.any() else stop
        hand, alpha = hand[:stop], alpha[:stop]
        hold = n - stop
        hand = np.concatenate([hand, np.repeat((hand[-1:] if stop else traj.hand[-1:]), hold,
                                                 axis=0)])
        alpha = np.concatenate([alpha, np.repeat(alpha[-1:] if stop else traj.alpha[-1:],
                                                 hold)])
    joints = inverse(lattice.limb, hand, alpha, check_limits=False, field="follow-through")
    times = traj.times[-1] + dt * np.arange(1, n + 1)
    return replace(traj, times=np.concatenate([traj.times, times]),
                   hand=np.concatenate([traj.hand, hand]),
                   alpha=np.concatenate([traj.alpha, alpha]),
                   joints=np.concatenate([traj.joints, joints]))


def held(traj: Trajectory, t_end: float) -> Trajectory:
    """The leg held still at its last sample until ``t_end`` (s since the map's start),
    sampled as the leg."""
    dt = float(traj.times[1] - traj.times[0]) if len(traj.times) > 1 else 0.001
    n = int(math.ceil((t_end - float(traj.times[-1])) / dt - 1e-9))
    if n <= 0:
        return traj
    times = traj.times[-1] + dt * np.arange(1, n + 1)
    return replace(traj, times=np.concatenate([traj.times, times]),
                   hand=np.concatenate([traj.hand, np.repeat(traj.hand[-1:], n, axis=0)]),
                   alpha=np.concatenate([traj.alpha, np.repeat(traj.alpha[-1:], n)]),
                   joints=np.concatenate([traj.joints, np.repeat(traj.joints[-1:], n, axis=0)]))


def truncated(traj: Trajectory, t_end: float) -> Trajectory:
    """The leg up to ``t_end`` (s since the map's start)."""
    keep = traj.times <= t_end + 1e-12
    return replace(traj, times=traj.times[keep], hand=traj.hand[keep],
                   alpha=traj.alpha[keep], joints=traj.joints[keep])


def joint_speeds(traj: Trajectory) -> NDArray[np.float64]:
    """``(3,)`` the largest speed of each joint along a trajectory, rad/s."""
    dt = np.diff(traj.times)
    ok = dt > 0
    if not ok.any():
        return np.zeros(3)
    return np.abs(np.diff(traj.joints, axis=0)[ok] / dt[ok, None]).max(axis=0)


def make_leg(ctx: PlanningContext, m: MapResult, cell: Cell, occ: SceneLabels, intended: int,
             parries: tuple[float, ...], stage: str, after_contact_s: float | None = None,
             also_on: Scenario | None = None) -> Leg | Rejection:
    """Extract, extend by the follow-through, verify in continuous time with the bodies'
    thickness, and cut ``after_contact_s`` after the contact (default
    :data:`AFTER_CONTACT_S`, at most the follow-through's end); a :class:`Rejection` says why
    not.

    ``also_on`` (an attack only; None: no second check): a second scene the same leg must
    also make its hit on, with nothing unintended before (check "margin") — the live
    riposte's body standing further back than predicted
    (:func:`brain.planning.anytime.retreated`). The leg is then cut after the later of the
    two contacts, so that the motion streamed reaches either body; its planned hit is the
    first scene's."""
    scenario, lattice, limb = ctx.scenario, ctx.lattice, ctx.limb
    parry_time = parries or None
    try:
        traj = extract(m, cell, scenario.speeds, occupancy=occ)
    except ValueError as err:
        return Rejection(stage, cell, "extract", str(err))
    # the leg keeps its extraction whole (it is cut no sooner than its arrival, below): a joint
    # too fast there is too fast in the leg, and is refused before the costly verification
    # (the same refusal, measured ~25 ms each on a riposte near the edge of reach)
    too_fast = _too_fast(ctx, traj, stage, cell)
    if too_fast is not None:
        return too_fast
    traj = follow_through(traj, intended, lattice, ctx.limits)
    check = verify(traj, scenario, limb, parry_time=parry_time, intended=intended,
                   tol=physical_tolerance())
    if not check.ok:
        return Rejection(stage, cell, "verify", check.reason)
    after = AFTER_CONTACT_S[intended] if after_contact_s is None else after_contact_s
    if intended == ATTACK and check.intended_made and check.first_contact_s is not None:
        # the cut below comes no sooner than this (the bare lines touch no sooner than the
        # thick ones): a joint too fast up to it is refused before the second verification.
        # Measured: a riposte near the edge of reach follows through fast, and most of the
        # ripostes of such a bout (74 of 85) were refused for speed after three verifications
        too_fast = _too_fast(ctx, truncated(traj, max(traj.arrival_s,
                                                      check.first_contact_s + after)),
                             stage, cell)
        if too_fast is not None:
            return too_fast
    if intended == ATTACK and check.intended_made:
        # the hit itself is timed on the bare lines: the foil is a cylinder with a flat end, so
        # its tip touches the body no later than the line does (and possibly not before)
        check = verify(traj, scenario, limb, parry_time=parry_time, intended=intended)
    if not check.intended_made or check.first_contact_s is None:
        return Rejection(stage, cell, "contact", CHECKS["contact"])
    last_contact = check.first_contact_s
    deep_s = 0.0  # the parry's contact at the context's depth (its first touch: 1)
    if intended == DEFENCE and ctx.parry_depth < 1.0:
        deep = verify(traj, scenario, limb, parry_time=parry_time, intended=intended,
                      tol=ctx.parry_depth * physical_tolerance())
        if not deep.intended_made or deep.first_contact_s is None:
            return Rejection(stage, cell, "depth",
                             f"{CHECKS['depth']}: the blade passes further than "
                             f"{ctx.parry_depth:.2f} of the contact distance from the limb")
        deep_s = deep.first_contact_s
        crisp = ctx.parry_crisp_s
        if crisp is not None and deep_s - last_contact > crisp + 1e-9:
            return Rejection(stage, cell, "crisp",
                             f"{CHECKS['crisp']}: {ctx.parry_depth:.2f} of the contact distance "
                             f"{(deep_s - last_contact) * 1e3:.0f} ms after the first touch, "
                             f"more than {crisp * 1e3:.0f} ms")
    if also_on is not None and intended == ATTACK:
        other = verify(traj, also_on, limb, parry_time=parry_time, intended=intended)
        if not (other.ok and other.intended_made) or other.first_contact_s is None:
            return Rejection(stage, cell, "margin", CHECKS["margin"])
        last_contact = max(last_contact, other.first_contact_s)
    # never before the cell is reached: the next leg starts there
    # held from its first touch, and never cut before its deep contact: the streamed motion
    # must reach that too
    t_cut = max(traj.arrival_s, last_contact + after, deep_s)
    if ctx.parry_hold_s is not None and intended == DEFENCE and t_cut > traj.times[-1]:
        # the context's parry hold (the reflex's learned chains: the arm runs behind the plan)
        # is kept even when the blade comes onto the foil at the end of the follow-through,
        # which would cut it short (measured: a learned parry left 1 ms after its contact
        # instead of 60, and was missed in PyBullet). The anytime planner's own hold keeps
        # the cut (its chain on the shipped attack was tuned and tested with it).
        traj = held(traj, t_cut)
    traj = truncated(traj, t_cut)
    too_fast = _too_fast(ctx, traj, stage, cell)
    if too_fast is not None:
        return too_fast
    return Leg(traj, check, parries)


def _too_fast(ctx: PlanningContext, traj: Trajectory, stage: str, cell: Cell
              ) -> Rejection | None:
    """The refusal "speed" of a leg one of whose joints exceeds the context's limits along
    ``traj`` (None: within them, or no limits)."""
    if ctx.limits is None:
        return None
    speeds = joint_speeds(traj)
    fast = speeds > ctx.limits
    if not fast.any():
        return None
    j = int(np.argmax(fast))
    return Rejection(stage, cell, "speed",
                     f"the {JOINT_NAMES[j]} would need {speeds[j]:.2f} rad/s, above its "
                     f"limit {ctx.limits[j]:.2f} rad/s")


def touches_after(traj: Trajectory, scenario: Scenario, lattice: Lattice, t_from: float,
                  parries: tuple[float, ...]) -> str | None:
    """What the limb touches after scene time ``t_from`` on the scene after ``parries``, as
    the (possibly moving) shoulder sees it (None: nothing) — the rest of a parry, once the
    blade has been deflected."""
    pts = forward(lattice.limb, traj.joints).points()
    times = traj.t0 + traj.times
    later = np.flatnonzero(times > t_from)
    if later.size == 0:
        return None
    scenes = scene_series(scenario, times[later], parries)
    labels, _ = classify_series_compiled(pts[later], scenes, physical_tolerance())
    touched = np.flatnonzero(labels != FREE)
    if touched.size:
        i = int(touched[0])
        return f"{LABEL_NAMES[int(labels[i])]} contact at {times[later[i]]:.3f} s after the parry"
    return None


def parry_leg(ctx: PlanningContext, m: MapResult, cell: Cell, occ: SceneLabels,
              parries: tuple[float, ...], stage: str = "parry",
              after_contact_s: float | None = None) -> Leg | Rejection:
    """A parry at ``cell`` of map ``m``, after the earlier ``parries``: its leg
    (:func:`make_leg`, held ``after_contact_s`` after its contact), which must also touch
    nothing after its contact, on the scene after it, and hold at its cell (the next leg
    starts there)."""
    leg = make_leg(ctx, m, cell, occ, DEFENCE, parries, stage, after_contact_s)
    if isinstance(leg, Rejection):
        return leg
    tp = leg.contact_time
    assert tp is not None
    after = touches_after(leg.trajectory, ctx.scenario, ctx.lattice, tp, parries + (tp,))
    if after is not None:
        return Rejection(stage, cell, "after", after)
    end = ctx.lattice.nearest(leg.trajectory.hand[-1], float(leg.trajectory.alpha[-1]))
    if end != cell:
        return Rejection(stage, cell, "hold", f"the parry holds at {end}, not at its cell")
    return leg


def attack_leg(ctx: PlanningContext, m: MapResult, cell: Cell, occ: SceneLabels,
               parries: tuple[float, ...], stage: str = "attack",
               also_on: Scenario | None = None) -> Leg | Rejection:
    """An attack (a riposte after ``parries``) at ``cell`` of map ``m`` (:func:`make_leg`;
    ``also_on``: the second scene it must hit too)."""
    return make_leg(ctx, m, cell, occ, ATTACK, parries, stage, also_on=also_on)
