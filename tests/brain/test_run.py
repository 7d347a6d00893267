"""Judging a run by the Avatar's record: the planned number of parries, then the hit."""

from __future__ import annotations

from brain.run import judge, parries_of
from protocol.messages import ContactEvent


def event(seq: int, kind: str, t: float, link: str = "foil", obj: str = "blade"
          ) -> ContactEvent:
    return ContactEvent(seq=seq, kind=kind, t_s=t, control_time_s=10.0 + t,  # type: ignore[arg-type]
                        link=link, object=obj, point_m=(0.5, 0.0), height_m=0.0)  # type: ignore[arg-type]


def test_two_parries_then_the_hit_and_a_later_parry_is_not_the_plans() -> None:
    events = [event(1, "defence", 1.09), event(2, "defence", 1.12),  # the same parried blade
              event(3, "defence", 1.59), event(4, "attack", 1.93, obj="body"),
              event(5, "defence", 3.97)]
    parry_times = [1.09, 1.59, 3.97]
    ok, first, hit, problems = judge(events, 2, parry_times)
    assert ok and problems == [] and first is events[0] and hit is events[3]
    assert [e.seq for e in parries_of(events, parry_times)] == [1, 3, 5]


def test_a_missing_parry_a_hit_first_and_a_direct_attack() -> None:
    events = [event(1, "defence", 1.09), event(2, "attack", 1.3, obj="body")]
    ok, _, hit, problems = judge(events, 2, [1.09])
    assert not ok and hit is None and problems == ["1 parries of the 2 planned"]
    events = [event(1, "hit", 0.8, link="forearm"), event(2, "defence", 1.0),
              event(3, "attack", 1.3, obj="body")]
    ok, _, _, problems = judge(events, 1, [1.0])
    assert not ok and "the subject was hit first" in problems[0]
    ok, first, hit, problems = judge([event(1, "attack", 0.4, obj="body")], 0, [])
    assert ok and first is None and hit is not None
    ok, _, _, problems = judge([], 0, [])
    assert problems == ["no hit: the foil's tip never touched the body"]
