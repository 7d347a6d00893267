"""The event log: contact events, numbered, kept for ``GET /v1/events`` and telemetry."""

from __future__ import annotations

import itertools
import threading
from collections import deque

from protocol.messages import ContactEvent

# How many contact events are kept.
KEEP_EVENTS = 10_000


class EventLog:
    """A bounded, thread-safe log of :class:`ContactEvent`, each given the next ``seq``."""

    def __init__(self, keep: int = KEEP_EVENTS) -> None:
        self._events: deque[ContactEvent] = deque(maxlen=keep)
        self._seq = itertools.count(1)
        self._lock = threading.Lock()

    def add(self, event: ContactEvent, trajectory_id: str | None) -> ContactEvent:
        with self._lock:
            event = event.model_copy(update={"seq": next(self._seq),
                                             "trajectory_id": trajectory_id})
            self._events.append(event)
            return event

    def after(self, seq: int) -> list[ContactEvent]:
        """The events with a larger seq, oldest first, scanning from the newest: a telemetry
        frame costs what it sends, not the length of the log."""
        out = []
        with self._lock:
            for event in reversed(self._events):
                if event.seq <= seq:
                    break
                out.append(event)
        out.reverse()
        return out

    def list(self, since_seq: int = 0, kind: str | None = None) -> list[ContactEvent]:
        return [e for e in self.after(since_seq) if kind is None or e.kind == kind]

    def last_seq(self) -> int:
        with self._lock:
            return self._events[-1].seq if self._events else 0
