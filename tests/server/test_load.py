"""A bounded load on loopback: a fixed mixed REST rate (reads, kinematics, joint moves) from
several clients while several telemetry WebSocket clients listen, for DURATION_S on a real-time
virtual Avatar. No request may fail, no WebSocket may drop; the latency percentiles are
printed (stderr) and recorded as properties of the test report."""

from __future__ import annotations

import json
import sys
import threading
import time
from typing import Any

import httpx
import numpy as np
import pytest
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from tests.server.conftest import Avatar

DURATION_S = 20.0
REST_CLIENTS = 4
RATE_PER_CLIENT_HZ = 10.0  # 40 requests/s in all
TELEMETRY_CLIENTS = 4

# one cycle of each REST client: mostly reads, some kinematics, a joint move
MIX: list[tuple[str, str, Any]] = [
    ("GET", "/health", None), ("GET", "/joints", None), ("GET", "/arm", None),
    ("GET", "/events", None), ("GET", "/joints/elbow", None), ("GET", "/scene", None),
    ("POST", "/arm/fk", {"joints_rad": {"shoulder": -0.5, "elbow": 2.0, "wrist": 0.3}}),
    ("POST", "/arm/ik", {"hand_m": [0.25, 0.1], "alpha_rad": 0.0}),
    ("PUT", "/joints/wrist", "move"), ("GET", "/robot", None),
]


@pytest.mark.slow
def test_mixed_rest_rate_and_telemetry_clients_hold(realtime_avatar: Avatar,
                                                    record_property: Any) -> None:
    base = realtime_avatar + "/v1"
    telemetry_rate = realtime_avatar.settings.avatar.telemetry_rate_hz
    stop = threading.Event()
    latencies: list[float] = []
    failures: list[str] = []
    frames = [0] * TELEMETRY_CLIENTS
    dropped: list[str] = []
    lock = threading.Lock()

    def rest(k: int) -> None:
        period = 1.0 / RATE_PER_CLIENT_HZ
        with httpx.Client(base_url=base, timeout=5) as c:
            n = 0
            next_t = time.perf_counter() + k * period / REST_CLIENTS
            while not stop.is_set():
                method, path, body = MIX[(n + k) % len(MIX)]
                if body == "move":
                    body = {"position_rad": 0.3 + 0.2 * ((n // len(MIX)) % 2),
                            "duration_s": 0.2}
                delay = next_t - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                next_t += period
                t0 = time.perf_counter()
                try:
                    r = c.request(method, path, json=body)
                    ok = r.status_code < 300 or (path == "/scene" and r.status_code == 503)
                    if not ok:
                        failures.append(f"{method} {path}: {r.status_code} {r.text[:200]}")
                except httpx.HTTPError as err:
                    failures.append(f"{method} {path}: {err!r}")
                with lock:
                    latencies.append(time.perf_counter() - t0)
                n += 1

    def listen(k: int) -> None:
        url = base.replace("http://", "ws://") + "/ws/telemetry"
        try:
            with connect(url) as ws:
                while not stop.is_set():
                    frame = json.loads(ws.recv(timeout=2))
                    assert frame["type"] == "telemetry"
                    frames[k] += 1
        except (ConnectionClosed, TimeoutError, OSError, AssertionError) as err:
            dropped.append(f"telemetry client {k}: {err!r}")

    threads = [threading.Thread(target=rest, args=(k,)) for k in range(REST_CLIENTS)]
    threads += [threading.Thread(target=listen, args=(k,)) for k in range(TELEMETRY_CLIENTS)]
    for t in threads:
        t.start()
    time.sleep(DURATION_S)
    stop.set()
    for t in threads:
        t.join(timeout=10)
    with httpx.Client(base_url=base) as c:
        health = c.get("/health").json()
    ms = np.percentile(np.array(latencies), [50, 95, 99]) * 1000
    expected = telemetry_rate * DURATION_S
    summary = (f"load {DURATION_S:g} s: {len(latencies)} requests "
               f"({len(latencies) / DURATION_S:.1f}/s), failed {len(failures)}; latency p50 "
               f"{ms[0]:.1f} ms, p95 {ms[1]:.1f} ms, p99 {ms[2]:.1f} ms, max "
               f"{max(latencies) * 1000:.1f} ms; {TELEMETRY_CLIENTS} telemetry clients, "
               f"frames {min(frames)}..{max(frames)} of {expected:.0f} expected, dropped "
               f"{len(dropped)}; control period p99 {health['control_period_p99_s'] * 1000:.2f} "
               "ms")
    print("\n" + summary, file=sys.stderr)
    record_property("load", summary)
    assert not failures, failures[:5]
    assert not dropped, dropped
    assert len(latencies) > 0.9 * REST_CLIENTS * RATE_PER_CLIENT_HZ * DURATION_S
    # telemetry kept coming to every client (a slow one skips frames rather than bursting)
    assert min(frames) > 0.8 * expected, frames
