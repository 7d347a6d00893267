"""What happened on the Avatar, judged on the contact events it reported (Figure 6A's
validation): :class:`Outcome`, :func:`judge`, and how the base followed the footwork
(:class:`FootworkReport`)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from protocol.messages import ContactEvent


@dataclass
class FootworkReport:
    """How the base followed the scenario's footwork.

    Attributes:
        planned_m: the footwork's distance (its last offset less its offset at t = 0), m.
        travelled_m: the base's, from the start of the run to its end, m.
        start_m, end_m: the base's position (``position_m``) then, m.
        bound_m: the most the base may differ from the script when it follows it on time
            (:func:`brain.client.footwork_deviation_bound`), m.
        max_deviation_m: the most it did, over the telemetry frames while the scene ran, m.
        lag_s: the time shift that best lays the base's positions onto the script (positive:
            the base runs late), s.
        frames: telemetry frames the last two figures come from.
    """

    planned_m: float
    travelled_m: float
    start_m: float
    end_m: float
    bound_m: float
    max_deviation_m: float | None = None
    lag_s: float | None = None
    frames: int = 0

    def lines(self) -> list[str]:
        out = [f"footwork   planned {self.planned_m:+.4f} m, the base travelled "
               f"{self.travelled_m:+.4f} m ({self.start_m:+.4f} → {self.end_m:+.4f} m)"]
        if self.max_deviation_m is not None and self.lag_s is not None:
            out.append(f"           at most {self.max_deviation_m * 1e3:.1f} mm from the script "
                       f"(bound on time {self.bound_m * 1e3:.1f} mm), lag "
                       f"{self.lag_s * 1e3:+.1f} ms, over {self.frames} telemetry frames")
        return out

    def as_dict(self) -> dict[str, Any]:
        return {"planned_m": self.planned_m, "travelled_m": self.travelled_m,
                "start_m": self.start_m, "end_m": self.end_m, "bound_m": self.bound_m,
                "max_deviation_m": self.max_deviation_m, "lag_s": self.lag_s,
                "frames": self.frames}


@dataclass
class Outcome:
    """What happened on the Avatar.

    Attributes:
        ok: the planned parries, then a hit on the opponent's body, and nothing touched the
            subject first.
        hit: the first attack event after the last parry, or None.
        events: every contact event of the run, in order.
        problems: what went wrong, in words.
        parries: the plan's parries as the Avatar recorded them, in order.
        planned_parries_s, planned_hit_s: the plan's instants, s.
    """

    ok: bool
    hit: ContactEvent | None
    events: list[ContactEvent]
    problems: list[str] = field(default_factory=list)
    planned_hit_s: float | None = None
    parries: list[ContactEvent] = field(default_factory=list)
    planned_parries_s: tuple[float, ...] = ()
    footwork: FootworkReport | None = None

    @property
    def parry(self) -> ContactEvent | None:
        """The first parry event, or None."""
        return self.parries[0] if self.parries else None

    @property
    def planned_parry_s(self) -> float | None:
        """The first parry's planned instant, s, or None."""
        return self.planned_parries_s[0] if self.planned_parries_s else None

    def lines(self) -> list[str]:
        out = [] if self.footwork is None else self.footwork.lines()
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
                "planned_hit_s": self.planned_hit_s,
                "footwork": None if self.footwork is None else self.footwork.as_dict()}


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
    # the Avatar stamps a parry with its defence event's own scene time: equal floats
    if parry_times is None:
        return defences[:1]
    return [next(e for e in defences if e.t_s == t) for t in parry_times
            if any(e.t_s == t for e in defences)]
