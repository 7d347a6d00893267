"""Does the Avatar's control loop keep time while its web side is saturated? (issue 17)

Starts ``avatar-server`` from the command line as its own process (so it measures whatever the
server is: the loop in a thread or in a process of its own), with telemetry at 100 Hz, in
virtual mode (``config/virtual.toml``) and in robot mode (``config/poppy-torso.toml``, its bus
on the servo emulator ``tests/server/dxl_emulator.py`` on a pseudo-terminal, in a process of its
own with its thread at SCHED_FIFO priority 20 where allowed: servos answer in their own time).
``--designs thread,process`` (the default) measures the loop as a thread of the web server and
as a process of its own (``avatar.control_process = true``) in the same run.
In each mode, three phases:

* **idle**: nothing but the server;
* **reads + goals**: wrk (or a Python load generator when wrk is missing) flat out with 4
  connections on ``GET /v1/joints/shoulder`` and 4 on ``PUT /v1/joints/wrist``, while 10
  telemetry clients (``/v1/ws/telemetry``, 100 Hz) listen;
* **reads + stream**: 8 connections of reads, the 10 telemetry clients, and a legitimate
  trajectory stream (``/v1/ws/trajectory``, a point every 20 ms, so never near the 0.25 s
  watchdog): is it aborted? (issue 18 item 9 asks for 500 reads/s; the achieved rate is printed.)
* **read flood + pings + stream** (issue 18 item 9, ``--flood``; docs/load.md): the read flood
  of ``tests/server/read_flood.py`` in a process of its own (~500 GETs/s of the read routes,
  paced, over 8 connections, and a client flooding WebSocket pings, reconnecting whenever it
  is closed), the 10 telemetry clients and the stream; beside the stream's outcome the
  largest gap between its acknowledgements (how late the server got to its points).

In robot mode each design is measured twice (``--tty-workers default,fifo``): with the
kernel's tty workers as they are, and at ``SCHED_FIFO`` (``server.control.tty_workers``: the
servos' bytes pass through them). Where the system refuses it, that run says so and measures
them as they are.

Figures: the control period's p50 / p99 / max over the phase's ticks (``GET /v1/health?ticks=N``,
the server's own wall-clock tick periods, over the ticks from the clients' start to the
load's end), and per telemetry client the frames dropped (the jumps in the frames' numbers:
frames the server numbered and did not send it; beside it, the frames short of 100 Hz over the
time it listened, which a late last frame inflates) and the largest gap between arrivals;
beside it the largest gap between consecutive frames' ``wall_time_s`` (the server's clock),
which tells a server that sent late from a client that read late. The WebSocket clients run in
a child process (``--clients``). Targets (issue 17) are printed beside each figure with pass /
miss; nothing is asserted.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
from websockets.asyncio.client import connect

from bench import _load
from bench._timing import with_control_process, without_base
from bench.bench_server import _serve
from server.control.loop import SCHED_ENV
from server.control.tty_workers import DEFAULT_PRIORITY, realtime_tty_workers

REPO = Path(__file__).resolve().parents[1]
SERVER = [str(Path(sys.executable).parent / "avatar-server"), "--log-level", "warning"]
TELEMETRY_HZ = 100
TELEMETRY_CLIENTS = 10
PHASE_S = 8.0  # each loaded phase; the loop stats hold the last 1000 ticks (10 s)
STREAM_PERIOD_S = 0.02
STREAM_LEAD_S = 0.1  # each point is this far ahead of the stream's clock
TARGET_PERIOD_S = 0.010
TARGET_P99_SLACK_S = 0.001
TARGET_MAX_S = 0.015
TARGET_GAP_S = 0.030
FLOOD_READS_PER_S = 500
GOALS = ({"position_rad": 0.2}, {"position_rad": 0.4})


def _mark(ok: bool) -> str:
    return "pass" if ok else "MISS"


# ---------------------------------------------------------------- WebSocket clients (child)


async def _telemetry_client(ws_url: str, seconds: float) -> dict[str, float]:
    gaps_max, n, t_first, t_last = 0.0, 0, math.nan, math.nan
    state_gap, wall_last = 0.0, math.nan
    skipped, frame_last = 0, -1
    async with connect(ws_url + f"/v1/ws/telemetry?rate_hz={TELEMETRY_HZ}",
                       max_size=2**20) as ws:
        end = time.perf_counter() + seconds
        while (left := end - time.perf_counter()) > 0:
            try:
                raw = await asyncio.wait_for(ws.recv(), timeout=left)
            except TimeoutError:
                break
            now = time.perf_counter()
            got = json.loads(raw)
            wall, frame = float(got["wall_time_s"]), int(got.get("frame", 0))
            if frame_last >= 0:
                skipped += max(0, frame - frame_last - 1)  # frames the hub numbered, not sent
            frame_last = frame
            if n:
                gaps_max = max(gaps_max, now - t_last)
                state_gap = max(state_gap, wall - wall_last)
            else:
                t_first = now
            wall_last = wall
            t_last, n = now, n + 1
    span = (t_last - t_first) if n > 1 else 0.0
    expected = span * TELEMETRY_HZ + 1 if n else seconds * TELEMETRY_HZ
    return {"frames": n, "dropped": skipped, "short": max(0.0, round(expected) - n),
            "max_gap_s": gaps_max, "max_state_gap_s": state_gap, "span_s": span}


async def _stream_client(ws_url: str, seconds: float) -> dict[str, object]:
    """Stream a slow shoulder/elbow wave, a point every 20 ms, then ``end``; what came back."""
    outcome: dict[str, object] = {"result": "none", "message": "", "points": 0,
                                  "max_send_gap_s": 0.0, "max_ack_gap_s": 0.0}
    async with connect(ws_url + "/v1/ws/trajectory") as ws:
        await ws.send(json.dumps({"type": "start", "space": "joint"}))

        async def sender() -> None:
            t0 = time.perf_counter()
            last = t0
            k = 0
            while (t := time.perf_counter() - t0) < seconds:
                s = t + STREAM_LEAD_S
                point = {"type": "point", "t_s": s, "joints_rad": {
                    "shoulder": -0.6 + 0.2 * math.sin(2 * math.pi * 0.5 * s),
                    "elbow": 2.2 + 0.2 * math.sin(2 * math.pi * 0.3 * s),
                    "wrist": 0.3}}
                await ws.send(json.dumps(point))
                now = time.perf_counter()
                outcome["max_send_gap_s"] = max(float(outcome["max_send_gap_s"]),  # type: ignore[arg-type]
                                                now - last)
                last, k = now, k + 1
                await asyncio.sleep(max(0.0, t0 + k * STREAM_PERIOD_S - time.perf_counter()))
            outcome["points"] = k
            await ws.send(json.dumps({"type": "end"}))

        async def receiver() -> None:
            last_ack = math.nan
            async for raw in ws:
                ack = json.loads(raw)
                now = time.perf_counter()
                if ack["type"] == "ack" and "index" in ack:
                    if not math.isnan(last_ack):
                        outcome["max_ack_gap_s"] = max(float(outcome["max_ack_gap_s"]),  # type: ignore[arg-type]
                                                       now - last_ack)
                    last_ack = now
                if ack["type"] in ("aborted", "done"):
                    outcome["result"] = ack["type"]
                    outcome["message"] = ack.get("message", "")
                    return
                if ack["type"] == "error" and not outcome["message"]:
                    outcome["message"] = f"error ack: {ack.get('message')}"

        send_task = asyncio.ensure_future(sender())
        try:
            await asyncio.wait_for(receiver(), timeout=seconds + 5 + STREAM_LEAD_S)
        except TimeoutError:
            outcome["result"] = "no answer"
        except Exception as err:  # noqa: BLE001 - the close reason is the figure
            outcome["result"] = f"closed: {err}"
        send_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await send_task
    return outcome


async def _clients(url: str, seconds: float, stream: bool) -> dict[str, object]:
    ws_url = url.replace("http://", "ws://")
    jobs = [_telemetry_client(ws_url, seconds) for _ in range(TELEMETRY_CLIENTS)]
    if stream:
        jobs.append(_stream_client(ws_url, seconds))  # type: ignore[arg-type]
    results = await asyncio.gather(*jobs, return_exceptions=True)
    tele = [r for r in results[:TELEMETRY_CLIENTS] if isinstance(r, dict)]
    failed = [repr(r) for r in results if isinstance(r, BaseException)]
    out: dict[str, object] = {"telemetry": tele, "failed": failed}
    if stream and isinstance(results[-1], dict):
        out["stream"] = results[-1]
    return out


@contextlib.contextmanager
def _clients_process(url: str, seconds: float, stream: bool) -> Iterator[subprocess.Popen[str]]:
    proc = subprocess.Popen([sys.executable, "-m", "bench.bench_loop", "--clients", url,
                             "--seconds", str(seconds), *(["--stream"] if stream else [])],
                            cwd=REPO, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    try:
        yield proc
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


# ------------------------------------------------------------------------- the bench (parent)


def _health(c: httpx.Client, ticks: int | None = None) -> dict[str, float]:
    params = {"ticks": ticks} if ticks else {}
    data: dict[str, float] = c.get("/v1/health", params=params, timeout=10).json()
    return data


def _loop_line(h: dict[str, float]) -> str:
    p50, p99, worst = (h[f"control_period_{k}_s"] for k in ("p50", "p99", "max"))
    ok99 = abs(p99 - TARGET_PERIOD_S) <= TARGET_P99_SLACK_S
    return (f"control period over {int(h['control_period_ticks'])} ticks: "
            f"p50 {p50 * 1e3:6.2f} ms, p99 {p99 * 1e3:6.2f} ms [{_mark(ok99)}: 10 +/- 1 ms], "
            f"max {worst * 1e3:6.2f} ms [{_mark(worst <= TARGET_MAX_S)}: <= 15 ms]")


def _flood(url: str, seconds: float) -> subprocess.Popen[str]:
    return subprocess.Popen([sys.executable, "-m", "tests.server.read_flood", url, str(seconds),
                             "--rate", str(FLOOD_READS_PER_S), "--pingers", "1"], cwd=REPO,
                            stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})


def _phase(url: str, seconds: float, name: str, reads: int, goals: int,
           stream: bool, flood: bool = False) -> dict[str, object]:
    with httpx.Client(base_url=url) as c:
        s0 = _health(c)["control_steps"]
        with contextlib.ExitStack() as stack:
            clients = stack.enter_context(_clients_process(url, seconds, stream))
            time.sleep(0.3)  # the WebSocket clients connect before the load starts
            runs = []
            if reads:
                runs.append(("reads", stack.enter_context(
                    _load.start(url, "/v1/joints/shoulder", reads, seconds))))
            if goals:
                runs.append(("goals", stack.enter_context(
                    _load.start(url, "/v1/joints/wrist", goals, seconds, GOALS))))
            flooding = _flood(url, seconds) if flood else None
            loads = {what: r.result() for what, r in runs}
            flood_out = ""
            if flooding is not None:
                flood_out, _ = flooding.communicate(timeout=seconds + 60)
            out, _ = clients.communicate(timeout=seconds + 30)
        s1 = _health(c)["control_steps"]
        # the ticks of the phase (a few after it, while the health request is answered)
        h = _health(c, ticks=int(max(2, min(1000, s1 - s0))))
    ws: Any = json.loads(out) if out.strip() else {"telemetry": [], "failed": ["no output"]}
    print(f"  {name}:")
    for what, load in loads.items():
        print(f"    {what:5s} {load.line()}")
    if flood:
        lines = flood_out.strip().splitlines()
        f = json.loads(lines[-1]) if lines and lines[-1].startswith("{") else {}
        print(f"    read flood: {f.get('answered', 0) / seconds:.0f} reads/s answered "
              f"(asked {FLOOD_READS_PER_S}), {f.get('sent', 0) - f.get('answered', 0)} "
              f"unanswered, status {f.get('status')}; pinger: {f.get('ping_connections')} "
              f"connections, closed {f.get('ping_closes')}")
    print(f"    {_loop_line(h)}")
    tele = ws["telemetry"]
    if tele:
        dropped = sum(int(t["dropped"]) for t in tele)
        short = sum(int(t["short"]) for t in tele)
        gap = max(float(t["max_gap_s"]) for t in tele)
        frames = sum(int(t["frames"]) for t in tele)
        span = max(float(t["span_s"]) for t in tele)
        state = max(float(t["max_state_gap_s"]) for t in tele)
        print(f"    telemetry, {len(tele)} clients at {TELEMETRY_HZ} Hz: {frames} frames in "
              f"{span:.1f} s, dropped {dropped} [{_mark(dropped == 0)}: 0] ({short} short of "
              f"{TELEMETRY_HZ} Hz over the time each listened), largest gap "
              f"{gap * 1e3:6.1f} ms [{_mark(gap <= TARGET_GAP_S)}: <= 30 ms]; largest gap "
              f"between the frames' server times {state * 1e3:.1f} ms")
    if ws["failed"]:
        print(f"    client failures: {ws['failed']}")
    if "stream" in ws:
        st = ws["stream"]
        aborted = st["result"] != "done"
        print(f"    trajectory stream: {st['points']} points, 1 every "
              f"{STREAM_PERIOD_S * 1e3:.0f} ms (largest send gap "
              f"{st['max_send_gap_s'] * 1e3:.1f} ms; largest gap between its acks "
              f"{st['max_ack_gap_s'] * 1e3:.1f} ms): {st['result']} "
              f"{st['message'] or ''}[{_mark(not aborted)}: not aborted]")
    return {"loop": h, "loads": loads, "ws": ws}


def _settings(folder: Path, source: Path, port: str | None, design: str = "thread") -> Path:
    text = source.read_text(encoding="utf-8")
    text = text.replace("telemetry_rate_hz = 50", f"telemetry_rate_hz = {TELEMETRY_HZ}")
    text = with_control_process(text, design.split("+")[0] == "process")
    if port is not None:
        text = text.replace('port = "/dev/ttyUSB0"', f'port = "{port}"')
        text = without_base(text)  # the arm's loop alone
    path = folder / source.name
    path.write_text(text, encoding="utf-8")
    return path


# The servo emulator stands in for servos, which answer in their own time: on a loaded machine
# its thread would otherwise wait for a core (and, in this process, for a GIL), and every tick
# of the loop, which waits for the bus, with it. It runs in a process of its own, its thread at
# a real-time priority above the control process's where the system allows it (both designs
# alike).
EMULATOR_FIFO_PRIORITY = 20


def _hardware_like(thread_id: int | None) -> str:
    """Ask for SCHED_FIFO for the emulator's thread; what was granted, in words."""
    try:
        assert thread_id is not None
        os.sched_setscheduler(thread_id, os.SCHED_FIFO, os.sched_param(EMULATOR_FIFO_PRIORITY))
    except (OSError, AttributeError, AssertionError) as err:
        return f"at the default priority ({err or 'no thread'})"
    return f"at SCHED_FIFO priority {EMULATOR_FIFO_PRIORITY}"


@contextlib.contextmanager
def _emulator_process() -> Iterator[tuple[str, str]]:
    """The servo emulator (poppy-torso's bus, protocol 1.0) in a child process: its port and
    its thread's scheduling, in words; it leaves when its stdin closes."""
    proc = subprocess.Popen([sys.executable, "-m", "bench.bench_loop", "--emulator"], cwd=REPO,
                            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(REPO)})
    assert proc.stdout is not None and proc.stdin is not None
    port, _, granted = proc.stdout.readline().rstrip("\n").partition("\t")
    if not port:
        proc.kill()
        proc.wait()
        proc.stdin.close()
        proc.stdout.close()
        raise RuntimeError("the servo emulator did not start")
    try:
        yield port, granted
    finally:
        proc.stdin.close()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        proc.stdout.close()


def _serve_emulator() -> None:
    """``--emulator``: serve the bus until stdin closes (see :func:`_emulator_process`)."""
    from tests.server.conftest import dxl_settings_for, emulator_for
    with emulator_for(dxl_settings_for(1.0)) as emu:
        print(f"{emu.port}\t{_hardware_like(emu.thread_id)}", flush=True)
        sys.stdin.read()


def _view_cost(n: int = 2000) -> str:
    """What publishing a tick's state costs the control process (server/control/process.py):
    building its view and pickling it, beside the baseline of a pure-numpy snapshot of the
    same joints written to shared memory (position, velocity, goal, load, ... per joint)."""
    import pickle
    from multiprocessing import shared_memory

    import numpy as np

    from protocol.settings import load_settings
    from server.backends import create_backend
    from server.control.process import _ChildServer
    from server.controller import Controller

    class _Null:
        def send(self, message: object) -> None:
            pass

    c = Controller(load_settings(REPO / "config" / "virtual.toml"), create_backend)
    c.start()
    try:
        server = _ChildServer(_Null(), c)  # type: ignore[arg-type]
        time.sleep(0.2)
        t0 = time.perf_counter()
        for _ in range(n):
            with server.send_lock:
                view = server._view()
        t1 = time.perf_counter()
        for _ in range(n):
            blob = pickle.dumps(("view", view))
        t2 = time.perf_counter()
        shm = shared_memory.SharedMemory(create=True, size=8 * 32)
        try:
            out = np.ndarray((32,), dtype=np.float64, buffer=shm.buf)
            snap = view.snapshot
            for _ in range(n):
                row = [snap.step, snap.t_s]
                for r in snap.readings.values():
                    row += [r.position_rad, r.velocity_rad_s, r.load or 0.0,
                            r.temperature_c or 0.0]
                out[: len(row)] = row
                out[-1] += 1  # the sequence number a reader would check
            t3 = time.perf_counter()
            del out
        finally:
            shm.close()
            shm.unlink()
    finally:
        c.stop()
    us = 1e6 / n
    return (f"a tick's state, published by the control process: view built "
            f"{(t1 - t0) * us:.0f} us, pickled {(t2 - t1) * us:.0f} us ({len(blob)} bytes); "
            f"baseline, the joints as a numpy row in shared memory: {(t3 - t2) * us:.1f} us")


@contextlib.contextmanager
def _environ(name: str, value: str | None) -> Iterator[None]:
    """The variable set (None: unset) for the server started in the block."""
    old = os.environ.pop(name, None)
    if value is not None:
        os.environ[name] = value
    try:
        yield
    finally:
        os.environ.pop(name, None)
        if old is not None:
            os.environ[name] = old


def run_mode(mode: str, seconds: float, folder: Path, flood: bool = False,
             design: str = "thread", tty_workers: str = "default") -> None:
    source = "virtual.toml" if mode == "virtual" else "poppy-torso.toml"
    kind, _, policy = design.partition("+")
    where = ("the loop in a process of its own (avatar.control_process = true)"
             if kind == "process" else "the loop a thread of the web server")
    if policy:
        where += f", {SCHED_ENV}={policy}"
    with contextlib.ExitStack() as stack:
        if mode == "virtual":
            settings = _settings(folder, REPO / "config" / "virtual.toml", None, design)
        else:
            port, granted = stack.enter_context(_emulator_process())
            where += f"; the servo emulator in a process of its own, {granted}"
            where += "; " + stack.enter_context(realtime_tty_workers(
                DEFAULT_PRIORITY if tty_workers == "fifo" else None))
            settings = _settings(folder, REPO / "config" / "poppy-torso.toml", port, design)
        print(f"{mode} mode (config/{source}, telemetry {TELEMETRY_HZ} Hz), {where}, "
              f"load average {os.getloadavg()[0]:.2f}:")
        stack.enter_context(_environ(SCHED_ENV, policy or None))
        url = stack.enter_context(_serve([*SERVER, "--settings", str(settings)], "/v1/health"))
        with httpx.Client(base_url=url) as c:
            time.sleep(min(2.0, seconds))
            print(f"  idle: {_loop_line(_health(c, ticks=int(min(2.0, seconds) * 100)))}")
        _phase(url, seconds, "reads + goals (4 + 4 connections) + 10 telemetry clients",
               reads=4, goals=4, stream=False)
        _phase(url, seconds, "reads (8 connections) + 10 telemetry clients + a trajectory "
               "stream", reads=8, goals=0, stream=True)
        if flood:
            _phase(url, seconds, f"read flood ({FLOOD_READS_PER_S} reads/s asked) + a ping "
                   "flood + 10 telemetry clients + a trajectory stream", reads=0, goals=0,
                   stream=True, flood=True)


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=PHASE_S, help="each loaded phase, s")
    p.add_argument("--modes", default="virtual,robot", help="comma-separated: virtual,robot")
    p.add_argument("--designs", default="thread,process",
                   help="comma-separated: thread (the loop a thread of the web server), process "
                   "(avatar.control_process = true), each measured in the same run; a suffix "
                   f"+fifo, +nice or +default sets {SCHED_ENV} for the server (the loop's "
                   "scheduling: docs/controller.md)")
    p.add_argument("--tty-workers", default="default,fifo",
                   help="robot mode, comma-separated: default (the kernel's tty workers as "
                   "they are), fifo (at SCHED_FIFO while measured: server.control.tty_workers; "
                   "needs root), each measured in the same run")
    p.add_argument("--flood", action="store_true",
                   help="add the phase of issue 18 item 9: a read flood and a ping flood")
    p.add_argument("--clients", metavar="URL", help=argparse.SUPPRESS)
    p.add_argument("--emulator", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--stream", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv if argv is not None else [])
    unknown = sorted({t.strip() for t in args.tty_workers.split(",")} - {"default", "fifo"})
    if unknown:
        p.error(f"--tty-workers: {', '.join(unknown)} is none of default, fifo")
    if args.emulator:
        _serve_emulator()
        return
    if args.clients:
        print(json.dumps(asyncio.run(_clients(args.clients, args.seconds, args.stream))))
        return
    print(f"load generator: {'wrk ' + str(_load.wrk_path()) if _load.wrk_path() else 'Python'}"
          f"; load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (a "
          "shared machine makes every figure indicative)")
    if "process" in args.designs:
        print(_view_cost())
    with tempfile.TemporaryDirectory(prefix="bench-loop-") as tmp:
        for mode in args.modes.split(","):
            for design in args.designs.split(","):
                for tty in (args.tty_workers.split(",") if mode.strip() == "robot"
                            else ["default"]):
                    run_mode(mode.strip(), args.seconds, Path(tmp), args.flood, design.strip(),
                             tty.strip())


if __name__ == "__main__":
    main(sys.argv[1:])
