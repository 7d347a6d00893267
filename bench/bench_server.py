"""The Avatar server: REST latency, control-loop jitter, telemetry delivery to 10 clients.

Starts ``avatar-server`` with ``config/virtual.toml`` (real time, 100 Hz control, 50 Hz
telemetry) as its own process, and a bare FastAPI app (``bench/bare_app.py``) under the same
uvicorn as the baseline. Figures are printed, never asserted.

* REST: ``GET /v1/joints`` and ``PUT /v1/joints/wrist`` at a fixed request rate from one
  keep-alive client; the baseline is ``GET /v1/health`` of the bare app at the same rate.
* Control loop: the wall-clock tick period over each phase (``GET /v1/health?ticks=N``);
  the baseline is a bare Python thread paced the same way (sleep to the next deadline).
* Telemetry: 10 WebSocket clients for a few seconds: frame rate per client, and the age of a
  frame on arrival (arrival time − the server's ``wall_time_s``, same machine clock).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import numpy as np
from websockets.asyncio.client import connect

REPO = Path(__file__).resolve().parents[1]
RATE_HZ = 100.0  # REST requests per second
REQUESTS = 300
TELEMETRY_CLIENTS = 10
TELEMETRY_S = 4.0
LOOP_HZ = 100.0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


@contextlib.contextmanager
def _serve(args: list[str], health: str) -> Iterator[str]:
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    proc = subprocess.Popen([*args, "--port", str(port)], cwd=REPO, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        deadline = time.monotonic() + 30
        while True:
            try:
                if httpx.get(url + health, timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"{args[0]} did not start")
            time.sleep(0.1)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _paced(n: int, rate_hz: float, request: Callable[[int], None]) -> np.ndarray:
    """Latencies (s) of ``n`` requests started every 1/rate s (late ones at once)."""
    out = np.empty(n)
    period = 1.0 / rate_hz
    start = time.perf_counter()
    for i in range(n):
        delay = start + i * period - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        t0 = time.perf_counter()
        request(i)
        out[i] = time.perf_counter() - t0
    return out


def _ms(values: np.ndarray) -> str:
    p50, p99 = np.percentile(values, [50, 99]) * 1e3
    return f"p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  max {values.max() * 1e3:6.2f} ms"


def _loop_baseline(seconds: float) -> np.ndarray:
    """A bare thread paced at LOOP_HZ like the control loop: the floor of the jitter here."""
    periods: list[float] = []

    def run() -> None:
        dt = 1.0 / LOOP_HZ
        next_tick = last = time.perf_counter()
        end = last + seconds
        while last < end:
            next_tick += dt
            delay = next_tick - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
            now = time.perf_counter()
            periods.append(now - last)
            last = now

    t = threading.Thread(target=run)
    t.start()
    t.join()
    return np.array(periods)


def _loop_line(name: str, health: dict[str, float]) -> str:
    target = health["control_period_target_s"]
    return (f"  {name:<34} period p50 {health['control_period_p50_s'] * 1e3:6.2f} ms  p99 "
            f"{health['control_period_p99_s'] * 1e3:6.2f} ms  max "
            f"{health['control_period_max_s'] * 1e3:6.2f} ms  (target {target * 1e3:.1f} ms, "
            f"{health['control_period_ticks']} ticks)")


async def _telemetry(url: str) -> tuple[list[int], np.ndarray, np.ndarray]:
    ws_url = url.replace("http://", "ws://") + "/v1/ws/telemetry"
    counts = [0] * TELEMETRY_CLIENTS
    ages: list[float] = []
    gaps: list[float] = []

    async def client(k: int) -> None:
        async with connect(ws_url) as ws:
            end = time.monotonic() + TELEMETRY_S
            last = None
            while time.monotonic() < end:
                frame = json.loads(await ws.recv())
                now = time.time()
                ages.append(now - frame["wall_time_s"])
                if last is not None:
                    gaps.append(now - last)
                last = now
                counts[k] += 1

    await asyncio.gather(*(client(k) for k in range(TELEMETRY_CLIENTS)))
    return counts, np.array(ages), np.array(gaps)


def main() -> None:
    settings = REPO / "config" / "virtual.toml"
    server = [sys.executable, "-m", "server.cli", "--settings", str(settings),
              "--log-level", "warning"]
    bare = [sys.executable, "-m", "uvicorn", "bench.bare_app:app", "--log-level", "warning"]
    print(f"REST: one keep-alive client, {REQUESTS} requests at {RATE_HZ:g} req/s each")
    with _serve(bare, "/v1/health") as url, httpx.Client(base_url=url) as c:
        base = _paced(REQUESTS, RATE_HZ, lambda i: c.get("/v1/health").raise_for_status())
    print(f"  {'baseline: bare FastAPI GET':<34} {_ms(base)}")
    with _serve(server, "/v1/health") as url, httpx.Client(base_url=url + "/v1") as c:
        time.sleep(3.0)  # idle: the loop alone
        idle = c.get("/health", params={"ticks": 250}).json()
        t0 = time.perf_counter()
        get = _paced(REQUESTS, RATE_HZ, lambda i: c.get("/joints").raise_for_status())
        put = _paced(REQUESTS, RATE_HZ, lambda i: c.put(
            "/joints/wrist", json={"position_rad": 0.2 + 0.2 * (i % 2)}).raise_for_status())
        rest_ticks = int((time.perf_counter() - t0) * LOOP_HZ)
        busy = c.get("/health", params={"ticks": min(rest_ticks, 1000)}).json()
        print(f"  {'Avatar GET /v1/joints':<34} {_ms(get)}")
        print(f"  {'Avatar PUT /v1/joints/wrist':<34} {_ms(put)}")
        print(f"  GET vs baseline p50: x{np.median(get) / np.median(base):.2f}")
        counts, ages, gaps = asyncio.run(_telemetry(url))
        tele = c.get("/health", params={"ticks": int(TELEMETRY_S * LOOP_HZ)}).json()
        rate = c.get("/robot").json()["telemetry_rate_hz"]
    print(f"\nTelemetry: {TELEMETRY_CLIENTS} WebSocket clients for {TELEMETRY_S:g} s, "
          f"{rate:g} Hz asked")
    per_client = np.array(counts) / TELEMETRY_S
    print(f"  frames per client per s: min {per_client.min():.1f}  mean {per_client.mean():.1f}")
    print(f"  frame age on arrival      {_ms(ages)}")
    print(f"  gap between frames        {_ms(gaps)}")
    print(f"\nControl loop at {LOOP_HZ:g} Hz (real time), wall-clock tick period:")
    floor = _loop_baseline(2.5)
    p50, p99 = np.percentile(floor, [50, 99]) * 1e3
    print(f"  {'baseline: bare paced thread':<34} period p50 {p50:6.2f} ms  p99 {p99:6.2f} ms  "
          f"max {floor.max() * 1e3:6.2f} ms")
    print(_loop_line("Avatar, idle", idle))
    print(_loop_line("Avatar, during the REST load", busy))
    print(_loop_line("Avatar, during 10 telemetry clients", tele))
    print("\npypot baseline: skipped — pypot 5.0.2 does not install trivially (it pulls "
          "opencv-contrib-python, scipy, sympy, tornado and a pinned ikpy).")


if __name__ == "__main__":
    main()
