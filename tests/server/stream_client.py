"""A trajectory-streaming client in a process of its own (issue 18 item 9): ``python -m
tests.server.stream_client WS_BASE SECONDS [--period P] [--lead L]``.

It opens ``WS_BASE/ws/trajectory``, streams a slow shoulder wave (a joint point every ``P``
seconds, each ``L`` ahead of the stream's clock) for ``SECONDS``, ends the stream, and prints
one JSON line: the trajectory id, the points sent, the indices of the points acknowledged, the
stream's final frame (or how its connection closed), and the largest gap between two of its own
sends (``max_send_gap_s``, wall clock, from the start frame on).

Why a process: a client thread in the server's process shares its GIL. Under a read flood and a
CPU burner on two cores the server's process is descheduled while a thread of it holds the
GIL, and a client thread in it cannot send either: the watchdog then sees a client that really
was silent (a fresh-clone CI run saw "no frame for 0.253 s"). The largest send gap tells the
test whether the client itself kept its period.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from typing import Any

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect


def read_acks(ws: ClientConnection, acks: list[dict[str, Any]], end: dict[str, Any]) -> None:
    """Read a trajectory stream's answers into ``acks`` until its final frame (``done`` or
    ``aborted``, copied into ``end``) or its close (``end["closed"]``)."""
    try:
        for raw in ws:
            ack = json.loads(raw)
            acks.append(ack)
            if ack["type"] in ("done", "aborted"):
                end.update(ack)
                return
    except ConnectionClosed as closed:
        end.setdefault("closed", repr(closed))


def stream(ws_base: str, seconds: float, period_s: float, lead_s: float) -> dict[str, Any]:
    acks: list[dict[str, Any]] = []
    end: dict[str, Any] = {}
    sent = 0
    sends: list[float] = []
    with connect(ws_base + "/ws/trajectory") as ws:
        ws.send(json.dumps({"type": "start", "space": "joint"}))
        sends.append(time.monotonic())
        start = json.loads(ws.recv(timeout=5))
        if start.get("type") != "ack":
            return {"start": start}

        reader = threading.Thread(target=read_acks, args=(ws, acks, end))
        reader.start()
        t0 = time.monotonic()
        while (t := time.monotonic() - t0) < seconds and not end:
            s = t + lead_s
            ws.send(json.dumps({"type": "point", "t_s": s, "joints_rad": {
                "shoulder": -0.6 + 0.2 * (s / seconds), "elbow": 2.2, "wrist": 0.3}}))
            sends.append(time.monotonic())
            sent += 1
            time.sleep(max(0.0, t0 + sent * period_s - time.monotonic()))
        if not end:
            ws.send(json.dumps({"type": "end"}))
            sends.append(time.monotonic())
        reader.join(timeout=15)
    gaps = [b - a for a, b in zip(sends, sends[1:], strict=False)]
    return {"trajectory_id": start["trajectory_id"], "sent": sent,
            "acked": [a["index"] for a in acks
                      if a["type"] == "ack" and a.get("index") is not None],
            "end": end, "max_send_gap_s": max(gaps, default=0.0)}


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("ws_base", help="ws://host:port/v1")
    p.add_argument("seconds", type=float)
    p.add_argument("--period", type=float, default=0.04, help="s between points")
    p.add_argument("--lead", type=float, default=0.15, help="s each point is ahead")
    a = p.parse_args(argv)
    print(json.dumps(stream(a.ws_base, a.seconds, a.period, a.lead)), flush=True)


if __name__ == "__main__":
    main()
