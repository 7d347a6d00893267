"""Executing a strategy on the Avatar (the paper's validation in virtual reality, Figure 6A).

The brain uploads the scene, brings the arm to λ0, streams the chain's joint trajectory with the
scene clock starting at its first point, and reads back the contacts the Avatar's physics engine
reported. The outcome is judged on those events alone — not on the brain's own prediction.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from brain.client import AvatarClient, AvatarError
from brain.strategy import JointTrajectory
from protocol.kinematics import JOINT_NAMES
from protocol.messages import ContactEvent, TrajectoryCreate, TrajectoryPoint
from protocol.scenario import Scenario

LIMB_TOLERANCE_M = 1e-3
STREAM_STEP_S = 0.01


@dataclass
class Outcome:
    """What happened on the Avatar.

    Attributes:
        ok: the planned parries, then a hit on the opponent's body, and nothing touched the
            subject first.
        parry: the first parry event, or None; ``parries`` every parry the Avatar recorded, in
            order; ``hit`` the first attack event after the last parry.
        events: every contact event of the run, in order.
        problems: what went wrong, in words.
    """

    ok: bool
    parry: ContactEvent | None
    hit: ContactEvent | None
    events: list[ContactEvent]
    problems: list[str] = field(default_factory=list)
    planned_parry_s: float | None = None
    planned_hit_s: float | None = None
    parries: list[ContactEvent] = field(default_factory=list)
    planned_parries_s: tuple[float, ...] = ()

    def lines(self) -> list[str]:
        out = []
        planned = self.planned_parries_s
        for k, p in enumerate(self.parries):
            note = f" (planned {planned[k]:.3f} s)" if k < len(planned) else ""
            name = "parry" if len(self.parries) == 1 else f"parry {k + 1}"
            out.append(f"{name} at t = {p.t_s:.3f} s{note}: {p.link} on the {p.object}")
        if self.hit is not None:
            note = f" (planned {self.planned_hit_s:.3f} s)" if self.planned_hit_s else ""
            h = self.hit
            frac = "" if h.height_fraction is None else f" ({h.height_fraction:.0%} of the body)"
            leth = "" if h.lethality is None else f" with lethality {h.lethality:.2f}"
            out.append(f"hit at height {h.height_m:+.3f} m{frac}{leth}, t = {h.t_s:.3f} s"
                       f"{note}")
        out += self.problems
        what = ("the planned attack" if not planned else "the planned parry and riposte"
                if len(planned) == 1 else f"the planned {len(planned)} parries and riposte")
        out.append("outcome: " + (f"{what} happened in the simulation"
                                  if self.ok else "the plan did not happen as intended"))
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"ok": self.ok,
                "parry": None if self.parry is None else self.parry.model_dump(mode="json"),
                "parries": [p.model_dump(mode="json") for p in self.parries],
                "hit": None if self.hit is None else self.hit.model_dump(mode="json"),
                "events": [e.model_dump(mode="json") for e in self.events],
                "problems": self.problems, "planned_parry_s": self.planned_parry_s,
                "planned_parries_s": list(self.planned_parries_s),
                "planned_hit_s": self.planned_hit_s}


def judge(events: list[ContactEvent], n_parries: int = 1,
          parry_times: list[float] | None = None
          ) -> tuple[bool, ContactEvent | None, ContactEvent | None, list[str]]:
    """``n_parries`` parries first, then an attack on the body; no hit on the subject before
    the attack.

    The parries are the defence events at the instants the Avatar recorded as parries
    (``parry_times``, its scene's ``parry_times_s``); without them, the first defence event.
    Returns ``(ok, first parry, hit, problems)``; :func:`parries_of` gives every parry.
    """
    problems = []
    parries = parries_of(events, parry_times)
    if len(parries) < n_parries:
        problems.append("no parry: the foil never met the blade" if not parries else
                        f"{len(parries)} parries of the {n_parries} planned")
    parries = parries[:n_parries]
    parry = parries[0] if parries else None
    hit = None
    if len(parries) == n_parries:
        after = parries[-1].seq if parries else -1
        hit = next((e for e in events if e.kind == "attack" and e.seq > after), None)
        if hit is None:
            problems.append("no riposte: the foil's tip never touched the body after the parry"
                            if n_parries else "no hit: the foil's tip never touched the body")
    before = hit.seq if hit is not None else (events[-1].seq + 1 if events else 0)
    hits = [e for e in events if e.kind == "hit" and e.seq < before]
    if hits:
        problems.append(f"the subject was hit first: the blade touched the {hits[0].link} at "
                        f"t = {hits[0].t_s:.3f} s")
    last = parries[-1].seq if len(parries) == n_parries and parries else None
    early = [e for e in events if e.kind == "attack" and last is not None and e.seq < last]
    if early:
        problems.append(f"the tip touched the body before the parry, at t = {early[0].t_s:.3f} s")
    return not problems, parry, hit, problems


def parries_of(events: list[ContactEvent], parry_times: list[float] | None = None
               ) -> list[ContactEvent]:
    """The parry events: those at the Avatar's recorded parry instants, in order (without
    them, the first defence event)."""
    defences = [e for e in events if e.kind == "defence"]
    if parry_times is None:
        return defences[:1]
    return [next(e for e in defences if e.t_s == t) for t in parry_times
            if any(e.t_s == t for e in defences)]


def check_limb(scenario: Scenario, client: AvatarClient) -> None:
    """The Avatar's limb must be the scenario's: the plan is made for one geometry."""
    limb = scenario.limb_model()
    info = client.robot().limb
    for name, ours, theirs in (("upper_arm_m", limb.upper_arm, info.upper_arm_m),
                               ("forearm_m", limb.forearm, info.forearm_m),
                               ("foil_m", limb.foil, info.foil_m)):
        if abs(ours - theirs) > LIMB_TOLERANCE_M:
            raise AvatarError(None, f"limb.{name}: the scenario's {ours} m differs from the "
                              f"Avatar's {theirs} m; plan with the Avatar's settings")


def move_to(client: AvatarClient, q: np.ndarray, speed_fraction: float = 0.5) -> None:
    """Bring the arm to the joint configuration ``q`` (rad) at a fraction of its limits."""
    robot = client.robot()
    now = {j.name: j.position_rad for j in client.joints()}
    limits = {j.name: j.max_speed_rad_s for j in robot.joints}
    duration = max(abs(float(q[i]) - now[n]) / (speed_fraction * limits[n])
                   for i, n in enumerate(JOINT_NAMES))
    traj = TrajectoryCreate(space="joint", points=[TrajectoryPoint(
        t_s=max(duration, 0.05), joints_rad=dict(zip(JOINT_NAMES, map(float, q), strict=True)))])
    status = client.wait_trajectory(client.send_trajectory(traj).id)
    if status.state != "done":
        raise AvatarError(None, f"moving to the start: trajectory {status.state}"
                          + (f" ({status.reason})" if status.reason else ""))


def execute(client: AvatarClient, scenario: Scenario, plan: JointTrajectory,
            settle_s: float = 0.5) -> Outcome:
    """Run a planned chain on the Avatar and judge it by the events the Avatar reports."""
    check_limb(scenario, client)
    move_to(client, plan.joints_rad[0])
    client.put_scene(scenario.model_dump(mode="json"))
    since = max((e.seq for e in client.events()), default=0)
    sent = plan.decimated(STREAM_STEP_S)
    points = [TrajectoryPoint(t_s=float(t), joints_rad=dict(zip(JOINT_NAMES, map(float, q),
                                                                 strict=True)))
              for t, q in zip(sent.t_s, sent.joints_rad, strict=True)]
    acks = client.stream_trajectory(points, space="joint", start_with_scene=True)
    last = acks[-1] if acks else {}
    problems = []
    if last.get("type") != "done":
        problems.append(f"the stream ended with {last.get('type')}: "
                        f"{last.get('message') or last.get('detail') or ''}".strip())
    time.sleep(settle_s)  # contacts of the last samples, and the scene's reaction
    events = client.events(since=since)
    parry_times = client.scene().parry_times_s
    n = len(plan.parry_times_s)
    ok, parry, hit, judged = judge(events, n, parry_times)
    problems += judged
    return Outcome(ok=ok and not problems, parry=parry, hit=hit, events=events,
                   problems=problems, planned_parry_s=plan.parry_time_s,
                   planned_hit_s=plan.hit_time_s,
                   parries=parries_of(events, parry_times)[:n],
                   planned_parries_s=plan.parry_times_s)
