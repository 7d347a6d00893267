"""Telemetry built once per frame and sent to every client (issue 17).

Each ``/v1/ws/telemetry`` client had a task of its own that, every period, read the controller
(under the loop's lock in the threaded design), built a :class:`protocol.messages.Telemetry`
and serialised it: ten clients at 100 Hz were a thousand frames built and serialised a second,
on the event loop that also answers the REST. Under a saturating request load that loop fell
more than a period behind, the clients' pacing skipped frames (a third of them, docs/
benchmarks.md) and gaps reached ~50 ms.

A :class:`TelemetryHub` per rate (a client may ask for a lower ``rate_hz``) builds each frame
once and serialises it once; every client at that rate is sent the same text. What a client
receives is what it received before:

* **the events since its previous frame, each once**: a frame carries the events after the
  hub's cursor. A client that joined after some of those (its cursor is the newest event when
  it connects, as before) gets a copy of the frame with only the newer ones (its first frame
  at most);
* **a slow client skips frames, never events**: each client has its own sender task and a
  one-frame slot; a frame not yet sent when the next comes is replaced by the next, with the
  events of both (a copy, for that client only), so a client whose socket is full does not
  delay the others and is not sent a burst;
* **a failure of the controller** (a loop that stopped: 503 elsewhere) ends every client's
  stream with that exception, as each client's own read ended it before;
* **the pacing keeps the rate**: a deadline per period, on a fixed grid. A hub that was held
  up (the event loop busy, the process waiting for a core: on the 2-core bench machine under
  a saturating load it woke 10-26 ms late now and then) sends the frames it owes at once,
  each built from the state at that moment, and goes on on the grid: those frames are late,
  not dropped (the gap a client sees says how late). Only a hub more than
  :data:`MAX_CATCH_UP_PERIODS` behind starts a new grid from now, dropping the frames of the
  stall rather than sending a burst of them. Each client's sender still sends only the
  newest frame it has (above), so a slow client gets no burst either. (Each client's own task
  reset its pacing when more than one period late: a third of the frames were lost that
  way under load.)

Each frame carries its number (``frame``): one more per period of the grid, and the periods a
new grid skipped, so a client counts the frames it was not sent from the jumps (bench/
bench_loop.py does).

The hub runs while it has clients: it starts with the first (whose first frame is built at
once) and stops after the last has gone.
"""

from __future__ import annotations

import asyncio
from typing import Any

from protocol.messages import Telemetry

# How far behind its grid the hub may fall and still send the frames it owes (periods); past
# that, a stall, it starts a new grid from now.
MAX_CATCH_UP_PERIODS = 5


def next_deadline(deadline_s: float, now_s: float, period_s: float) -> tuple[float, float]:
    """The next frame's deadline on the grid after ``deadline_s`` and how long to wait for it
    from ``now_s`` (0: the frame is owed, send it at once); a new grid from now when more than
    :data:`MAX_CATCH_UP_PERIODS` behind. Seconds on the event loop's clock."""
    deadline_s += period_s
    if deadline_s - now_s < -MAX_CATCH_UP_PERIODS * period_s:
        deadline_s = now_s
    return deadline_s, max(deadline_s - now_s, 0.0)


class Subscriber:
    """One client of a hub: its cursor (the newest event it has been given), its one-frame
    slot and the event that wakes its sender."""

    def __init__(self, cursor: int) -> None:
        self.cursor = cursor
        self.frame: Telemetry | None = None  # the frame waiting to be sent, if any
        self.text: str | None = None  # ... and its text
        self.error: BaseException | None = None
        self.ready = asyncio.Event()

    def offer(self, frame: Telemetry, text: str, cursor: int) -> None:
        """A new frame (``text`` its serialisation, ``cursor`` the newest event in it or
        before it); this client's own copy only where its events differ: some are older than
        its cursor, or the frame it has not been sent yet carried some."""
        new = [e for e in frame.events if e.seq > self.cursor]
        carried = self.frame.events if self.frame is not None else []
        if carried or len(new) != len(frame.events):
            frame = frame.model_copy(update={"events": [*carried, *new]})
            text = frame.model_dump_json()
        self.frame, self.text = frame, text
        self.cursor = max(self.cursor, cursor)
        self.ready.set()

    def fail(self, error: BaseException) -> None:
        self.error = error
        self.ready.set()

    async def next_text(self) -> str:
        """The next text to send (the newest frame); raises the hub's failure."""
        while True:
            await self.ready.wait()
            self.ready.clear()
            if self.error is not None:
                raise self.error
            if self.text is not None:
                text, self.text, self.frame = self.text, None, None
                return text


class TelemetryHub:
    """The frames of one rate for every client at it. ``controller``: what has
    ``telemetry(since_seq) -> (Telemetry, cursor)``; ``period_s``: 1 / rate."""

    def __init__(self, controller: Any, period_s: float) -> None:
        self.controller = controller
        self.period_s = period_s
        self.subscribers: set[Subscriber] = set()
        self.cursor = 0
        self.frame = 0  # the number of the next frame: its period's on the grid
        self._task: asyncio.Task[None] | None = None

    def subscribe(self, cursor: int) -> Subscriber:
        """A new client whose newest event seen is ``cursor``. Call it on the event loop
        right after reading the cursor (no ``await`` between): the hub cannot build a frame in
        between."""
        sub = Subscriber(cursor)
        if not self.subscribers:
            self.cursor = cursor
        self.cursor = min(self.cursor, cursor)
        self.subscribers.add(sub)
        if self._task is None or self._task.done():
            self._task = asyncio.ensure_future(self._run())
        return sub

    def unsubscribe(self, sub: Subscriber) -> None:
        self.subscribers.discard(sub)
        if not self.subscribers and self._task is not None:
            self._task.cancel()
            self._task = None

    def _publish(self) -> None:
        frame, cursor = self.controller.telemetry(self.cursor)
        frame = frame.model_copy(update={"frame": self.frame})
        text = frame.model_dump_json()
        for sub in list(self.subscribers):
            sub.offer(frame, text, cursor)
        self.cursor = cursor

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        deadline = loop.time()
        while self.subscribers:
            try:
                self._publish()
            except Exception as err:  # noqa: BLE001 - every client's stream ends with it
                for sub in list(self.subscribers):
                    sub.fail(err)
                return
            on_grid = deadline + self.period_s
            deadline, delay = next_deadline(deadline, loop.time(), self.period_s)
            # a new grid after a stall: the periods it skipped are frames no client was sent
            self.frame += 1 + max(0, int((deadline - on_grid) // self.period_s))
            await asyncio.sleep(delay)  # 0: a frame owed, at once (after the clients' sends)


def hub_for(state: Any, controller: Any, period_s: float) -> TelemetryHub:
    """The app's hub for this controller and period (``state``: the app's ``state``)."""
    hubs: dict[float, TelemetryHub] | None = getattr(state, "telemetry_hubs", None)
    if hubs is None:
        hubs = {}
        state.telemetry_hubs = hubs
    hub = hubs.get(period_s)
    if hub is None or hub.controller is not controller:  # a new lifespan: a new controller
        hub = hubs[period_s] = TelemetryHub(controller, period_s)
    return hub
