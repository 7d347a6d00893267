"""The Avatar in robot mode on the emulated bus: control-loop rate and command-to-telemetry
latency, three servos at the 1 Mbps setting.

``avatar-server`` runs as its own process with ``config/poppy-torso.toml`` (protocol 1.0:
MX-28, MX-28, AX-12; and the same with three XM430-W350 on protocol 2.0), its bus on the
servo emulator (``tests/server/dxl_emulator.py``), which runs on a pseudo-terminal in this
process, beside the HTTP and WebSocket clients. A pty has no baud-rate timing: bytes cross at
kernel speed, so the figures measure software (server, SDK, driver, emulator, kernel), not the
wire.

* Loop rate: at the file's 100 Hz the tick period while idle and during a trajectory, from
  ``GET /v1/health?ticks=N``; and the ticks per second during a trajectory with
  :data:`FLAT_OUT_HZ` asked — the most the bus cycle allows. (Robot mode refuses
  ``realtime = false``, the loop flat out, which this measured until 16 Dec 2026: since then
  ``make bench`` stopped here with "avatar-server did not start".)
* The loop is what the file ships: ``avatar.control_process = true`` since 17 Dec 2026.
* Latency: ``PUT /v1/joints/shoulder`` sent → the first ``/v1/ws/telemetry`` frame (50 Hz)
  whose shoulder velocity is in the commanded direction. Baseline: the same measurement
  against ``config/virtual.toml`` (PyBullet) in the same run.

Figures are printed, never asserted.
"""

from __future__ import annotations

import json
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np
from websockets.sync.client import connect

from bench._timing import without_base
from bench.bench_server import _serve
from tests.server.conftest import dxl_settings_for, emulator_for

REPO = Path(__file__).resolve().parents[1]
SERVER = [str(Path(sys.executable).parent / "avatar-server"), "--log-level", "warning"]
LATENCY_TRIALS = 20
PHASE_S = 2.0
LONG = {"space": "joint", "points": [
    {"t_s": 60.0, "joints_rad": {"shoulder": 0.9, "elbow": 1.2, "wrist": -0.3}}]}


FLAT_OUT_HZ = 2000
"""The control rate asked to see the most the bus cycle allows (the settings' highest)."""


def _settings_file(folder: Path, protocol: float, port: str, flat_out: bool) -> Path:
    text = (REPO / "config" / "poppy-torso.toml").read_text(encoding="utf-8")
    text = without_base(text.replace('port = "/dev/ttyUSB0"', f'port = "{port}"'))
    if protocol == 2.0:
        text = text.replace("protocol = 1.0", "protocol = 2.0")
        text = text.replace('"MX-28"', '"XM430-W350"').replace('"AX-12"', '"XM430-W350"')
    if flat_out:
        assert "control_rate_hz = 100\n" in text
        text = text.replace("control_rate_hz = 100\n", f"control_rate_hz = {FLAT_OUT_HZ}\n")
    path = folder / f"robot-{protocol}-{'flat' if flat_out else 'rt'}.toml"
    path.write_text(text, encoding="utf-8")
    return path


def _periods(c: httpx.Client, ticks: int) -> tuple[float, float]:
    h = c.get("/health", params={"ticks": ticks}).json()
    return h["control_period_p50_s"] * 1e3, h["control_period_p99_s"] * 1e3


def _loop_realtime(url: str) -> dict[str, tuple[float, float]]:
    out = {}
    with httpx.Client(base_url=url + "/v1", timeout=10) as c:
        time.sleep(PHASE_S)
        out["idle"] = _periods(c, int(PHASE_S * 100))
        traj = c.post("/arm/trajectories", json=LONG).json()["id"]
        time.sleep(PHASE_S)
        out["trajectory"] = _periods(c, int(PHASE_S * 100))
        c.delete(f"/arm/trajectories/{traj}")
    return out


def _loop_flat_out(url: str) -> float:
    with httpx.Client(base_url=url + "/v1", timeout=10) as c:
        traj = c.post("/arm/trajectories", json=LONG).json()["id"]
        time.sleep(0.2)
        s0, t0 = c.get("/health").json()["control_steps"], time.perf_counter()
        time.sleep(PHASE_S)
        s1, t1 = c.get("/health").json()["control_steps"], time.perf_counter()
        c.delete(f"/arm/trajectories/{traj}")
    return (s1 - s0) / (t1 - t0)


def _latency(url: str) -> list[float]:
    """Seconds from sending PUT /v1/joints/shoulder to the first telemetry frame showing the
    shoulder moving the commanded way."""
    out = []
    ws_url = url.replace("http://", "ws://") + "/v1/ws/telemetry"
    with httpx.Client(base_url=url + "/v1", timeout=10) as c, connect(ws_url) as ws:
        for i in range(LATENCY_TRIALS):
            time.sleep(0.25)  # the previous move is over
            start = c.get("/joints/shoulder").json()["position_rad"]
            goal = -0.6 + (0.3 if i % 2 else -0.3)
            sign = 1.0 if goal > start else -1.0
            t0_wall, t0 = time.time(), time.perf_counter()
            c.put("/joints/shoulder", json={"position_rad": goal, "duration_s": 0.15})
            while True:
                frame = json.loads(ws.recv(timeout=2))
                if frame["wall_time_s"] < t0_wall:
                    continue  # read before the command
                if frame["joints"][0]["velocity_rad_s"] * sign > 0.01:
                    out.append(time.perf_counter() - t0)
                    break
                if time.perf_counter() - t0 > 1.0:
                    out.append(float("nan"))
                    break
    return out


def _ms(xs: list[float]) -> str:
    ok = sorted(x for x in xs if x == x)
    if not ok:
        return "never seen"
    p99 = float(np.percentile(ok, 99))
    return (f"median {statistics.median(ok) * 1e3:6.2f} ms, p99 {p99 * 1e3:6.2f} ms "
            f"({len(xs) - len(ok)} of {len(xs)} never seen)")


def main() -> None:
    print("avatar-server in its own process; the servo emulator on a pseudo-terminal and the "
          "clients in this one. The pty has no baud-rate timing (bytes cross at kernel "
          "speed): figures are software, not the 1 Mbps wire.")
    print(f"load average at start: {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")
    with _serve([*SERVER, "--settings", str(REPO / "config" / "virtual.toml")],
                "/v1/health") as url:
        base = _latency(url)
    print(f"baseline, virtual mode (PyBullet): command-to-telemetry {_ms(base)}")
    base_ok = [x for x in base if x == x]
    with tempfile.TemporaryDirectory(prefix="bench-robot-") as tmp:
        for protocol in (1.0, 2.0):
            models = "MX-28, MX-28, AX-12" if protocol == 1.0 else "3 x XM430-W350"
            print(f"protocol {protocol} ({models}), 1 Mbps setting, 100 Hz control asked:")
            with emulator_for(dxl_settings_for(protocol)) as emu:
                rt = _settings_file(Path(tmp), protocol, emu.port, flat_out=False)
                with _serve([*SERVER, "--settings", str(rt)], "/v1/health") as url:
                    loop = _loop_realtime(url)
                    lat = _latency(url)
                flat = _settings_file(Path(tmp), protocol, emu.port, flat_out=True)
                with _serve([*SERVER, "--settings", str(flat)], "/v1/health") as url:
                    rate = _loop_flat_out(url)
            for phase, (p50, p99) in loop.items():
                print(f"  tick period, real time, {phase:10s}: p50 {p50:6.2f} ms, "
                      f"p99 {p99:6.2f} ms (target 10 ms)")
            print(f"  loop flat out ({FLAT_OUT_HZ:.0f} Hz asked), during a trajectory: "
                  f"{rate:6.0f} ticks/s")
            print(f"  command-to-telemetry: {_ms(lat)}")
            ok = [x for x in lat if x == x]
            if ok and base_ok:
                print(f"  robot/virtual median latency = "
                      f"{statistics.median(ok) / statistics.median(base_ok):.2f}")


if __name__ == "__main__":
    main()
