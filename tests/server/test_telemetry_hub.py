"""The telemetry hub (server/api/telemetry_hub.py): one frame built per period for every
client at that rate, and each client still gets what it got from its own task before: every
event after its cursor exactly once, in order, a slow client included; the controller's
failure ends every stream. Plus, over a real server, clients at the same rate receive the same
frames and a client at another rate its own."""

from __future__ import annotations

import asyncio
import json
import time
from typing import Any

import pytest
from websockets.sync.client import connect

from protocol.messages import ContactEvent, Telemetry, TelemetryJoint
from server.api.telemetry_hub import (
    MAX_CATCH_UP_PERIODS,
    Subscriber,
    TelemetryHub,
    hub_for,
    next_deadline,
)
from tests.server.conftest import Avatar

PERIOD_S = 0.002


def _event(seq: int) -> ContactEvent:
    return ContactEvent(seq=seq, kind="hit", t_s=seq * 0.1, control_time_s=seq * 0.1,
                        link="foil", object="body", point_m=(0.3, 0.1), height_m=0.1)


class FakeController:
    """``telemetry(since)`` as the controllers have it: a frame with the events after
    ``since``; a new event every few frames; ``fail`` makes it raise."""

    def __init__(self) -> None:
        self.events: list[ContactEvent] = []
        self.calls = 0
        self.fail: BaseException | None = None

    def add_event(self) -> None:
        self.events.append(_event(len(self.events) + 1))

    def telemetry(self, since_seq: int) -> tuple[Telemetry, int]:
        self.calls += 1
        if self.fail is not None:
            raise self.fail
        if self.calls % 3 == 0:
            self.add_event()
        events = [e for e in self.events if e.seq > since_seq]
        frame = Telemetry(t_s=self.calls * PERIOD_S, wall_time_s=1e9 + self.calls,
                          step=self.calls, hand_m=(0.1, 0.2), tip_m=(0.4, 0.5),
                          joints=[TelemetryJoint(name="shoulder", position_rad=0.1,
                                                 velocity_rad_s=0.0)], events=events)
        return frame, events[-1].seq if events else since_seq


async def _drain(sub: Subscriber, n: int) -> list[dict[str, Any]]:
    return [json.loads(await sub.next_text()) for _ in range(n)]


def _seqs(frames: list[dict[str, Any]]) -> list[int]:
    return [e["seq"] for f in frames for e in f["events"]]


def test_every_client_gets_every_newer_event_once_and_one_frame_serves_all() -> None:
    async def go() -> None:
        c = FakeController()
        for _ in range(4):
            c.add_event()  # events 1..4 before anyone listens
        hub = TelemetryHub(c, PERIOD_S)
        early = hub.subscribe(4)
        frames_early = await _drain(early, 10)
        c.add_event()  # after the hub's last frame, before the late client connects
        late_cursor = max(e.seq for e in c.events)
        late = hub.subscribe(late_cursor)
        calls = c.calls
        pairs = [(await early.next_text(), await late.next_text()) for _ in range(20)]
        both_calls = c.calls - calls
        hub.unsubscribe(early)
        hub.unsubscribe(late)
        frames_early += [json.loads(t) for t, _ in pairs]
        frames_late = [json.loads(t) for _, t in pairs]
        # the early client: 5, 6, 7, ... each once, in order, none of 1..4
        seqs = _seqs(frames_early)
        assert seqs == list(range(5, 5 + len(seqs))) and len(seqs) >= 8
        # the late one: only the events after its cursor, each once, in order
        late_seqs = _seqs(frames_late)
        assert late_seqs == list(range(late_cursor + 1, late_cursor + 1 + len(late_seqs)))
        assert len(late_seqs) >= 5
        # one frame built per period for both (not one each): ~20 builds for 20 pairs
        assert both_calls <= 22
        # the same text to both, but where the late one's cursor cut an event off (the first)
        assert pairs[0][0] != pairs[0][1] and late_cursor in _seqs([json.loads(pairs[0][0])])
        assert sum(a == b for a, b in pairs) >= 19
        assert [json.loads(a)["step"] for a, _ in pairs] == [f["step"] for f in frames_late]

    asyncio.run(go())


def test_a_slow_client_skips_frames_never_events() -> None:
    async def go() -> None:
        c = FakeController()
        hub = TelemetryHub(c, PERIOD_S)
        fast = hub.subscribe(0)
        slow = hub.subscribe(0)
        fast_frames: list[dict[str, Any]] = []
        slow_frames: list[dict[str, Any]] = []
        for k in range(40):
            fast_frames.append(json.loads(await fast.next_text()))
            if k % 10 == 9:  # the slow one reads one frame in ten
                slow_frames.append(json.loads(await slow.next_text()))
        hub.unsubscribe(fast)
        hub.unsubscribe(slow)
        assert len(slow_frames) == 4
        # the slow one got the newest frame each time (frames skipped) ...
        assert [f["step"] for f in slow_frames] == sorted({f["step"] for f in slow_frames})
        assert slow_frames[-1]["step"] > 30
        # ... and every event of the frames it skipped, once, in order
        slow_seqs = _seqs(slow_frames)
        last_step = slow_frames[-1]["step"]
        expected = [e.seq for e in c.events if e.seq <= max(slow_seqs, default=0)]
        assert slow_seqs == expected and len(slow_seqs) >= last_step // 3 - 1
        assert _seqs(fast_frames)[: len(expected)] == expected

    asyncio.run(go())


def test_frames_are_numbered_so_a_client_can_count_what_it_missed() -> None:
    """One number per period of the rate: a client that read every frame sees them one apart;
    a slow one sees each frame it was not sent as a jump; a stall past the catch-up counts
    the periods it skipped."""
    period = 0.02  # a hold-up of the test's own process (a collection) is not a stall

    async def go() -> None:
        c = FakeController()
        hub = TelemetryHub(c, period)
        fast, slow = hub.subscribe(0), hub.subscribe(0)
        fast_frames, slow_frames = [], []
        for k in range(40):
            fast_frames.append(json.loads(await fast.next_text())["frame"])
            if k % 10 == 9:
                slow_frames.append(json.loads(await slow.next_text())["frame"])
        assert fast_frames == list(range(fast_frames[0], fast_frames[0] + 40))
        assert slow_frames == sorted(set(slow_frames)) and slow_frames[-1] >= fast_frames[-1]
        before = json.loads(await fast.next_text())["frame"]
        time.sleep((MAX_CATCH_UP_PERIODS + 10) * period)  # the event loop held: a stall
        after = json.loads(await fast.next_text())["frame"]
        while after == before + 1:  # the frame built as the stall began, if any
            before, after = after, json.loads(await fast.next_text())["frame"]
        assert after - before - 1 >= 9, (before, after)
        hub.unsubscribe(fast)
        hub.unsubscribe(slow)

    asyncio.run(go())


def test_a_failure_ends_every_stream_and_the_hub_restarts_with_a_new_client() -> None:
    async def go() -> None:
        c = FakeController()
        hub = TelemetryHub(c, PERIOD_S)
        a, b = hub.subscribe(0), hub.subscribe(0)
        await a.next_text()
        c.fail = RuntimeError("the control loop has stopped")
        for sub in (a, b):
            with pytest.raises(RuntimeError, match="stopped"):
                for _ in range(5):
                    await sub.next_text()
        hub.unsubscribe(a)
        hub.unsubscribe(b)
        c.fail = None
        again = hub.subscribe(0)
        assert json.loads(await again.next_text())["type"] == "telemetry"
        hub.unsubscribe(again)
        calls = c.calls
        await asyncio.sleep(10 * PERIOD_S)
        assert c.calls == calls, "the hub kept building frames with no client"

    asyncio.run(go())


def test_the_pacing_keeps_the_rate_and_does_not_burst_after_a_stall() -> None:
    period = 0.01
    # on time: wait for the next slot of the grid
    assert next_deadline(1.0, 1.002, period) == pytest.approx((1.01, 0.008))
    # held up 2.5 periods: the frames owed go at once, on the same grid (no frame lost) ...
    deadline, now, owed = 1.0, 1.025, 0
    while True:
        deadline, delay = next_deadline(deadline, now, period)
        if delay > 0:
            break
        owed += 1
    assert owed == 2 and deadline == pytest.approx(1.03)
    # ... and a stall of more than MAX_CATCH_UP_PERIODS starts a new grid from now
    stall = (MAX_CATCH_UP_PERIODS + 2) * period
    assert next_deadline(1.0, 1.0 + stall, period) == pytest.approx((1.0 + stall, 0.0))
    assert next_deadline(1.0 + stall, 1.0 + stall, period)[1] == pytest.approx(period)


def test_one_hub_per_rate_and_per_controller() -> None:
    class State:
        pass

    state, c1, c2 = State(), FakeController(), FakeController()
    h = hub_for(state, c1, 0.01)
    assert hub_for(state, c1, 0.01) is h
    assert hub_for(state, c1, 0.02) is not h
    assert hub_for(state, c2, 0.01) is not h  # a new lifespan's controller


def test_clients_at_one_rate_get_the_same_frames(virtual_avatar: Avatar) -> None:
    ws = virtual_avatar.replace("http://", "ws://") + "/v1/ws/telemetry"
    rate = virtual_avatar.settings.avatar.telemetry_rate_hz
    with connect(ws) as a, connect(ws) as b, connect(ws + f"?rate_hz={rate / 5}") as slow:
        fa = [json.loads(a.recv(timeout=5)) for _ in range(20)]
        fb = [json.loads(b.recv(timeout=5)) for _ in range(20)]
        fs = [json.loads(slow.recv(timeout=5)) for _ in range(3)]
    by_step = {f["step"]: f for f in fa}
    common = [f for f in fb if f["step"] in by_step]
    assert len(common) >= 10 and all(by_step[f["step"]] == f for f in common)
    # the lower rate: about one frame in five of the full rate's steps apart
    a_gap = min(y["wall_time_s"] - x["wall_time_s"] for x, y in zip(fa, fa[1:], strict=False)
                if y["step"] != x["step"])
    s_gap = min(y["wall_time_s"] - x["wall_time_s"] for x, y in zip(fs, fs[1:], strict=False))
    assert s_gap > 2 * a_gap
