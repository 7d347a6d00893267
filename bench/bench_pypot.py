"""The Avatar's REST beside pypot's, side by side in the same run (issue 17).

Starts ``avatar-server --settings config/virtual.toml`` (the loop in a process of its own, as
the file ships it, then a thread of the web server: ``--designs``) and pypot's dummy Poppy
Torso (what ``poppy-services --dummy --http poppy-torso`` starts, by a three-line launcher that
binds its HTTP server to 127.0.0.1: pypot's own ``HTTPRobotServer.run`` listens on every
interface) as two processes on loopback, both up for the whole run, and measures the same
things on both:

* one client, sequential (one keep-alive connection, back to back): read one joint
  (Avatar ``GET /v1/joints/shoulder``; pypot ``GET /motors/<m>/registers/present_position/
  value.json``) and set one goal (Avatar ``PUT /v1/joints/wrist``; pypot ``POST
  /motors/<m>/registers/goal_position/value.json``, pypot/server/httpserver.py's routes),
  p50 / p99;
* saturated: wrk with 8 connections for a bounded time (a Python load generator when wrk is
  missing), reads and goals: requests/s and p99.

pypot lives in its own virtual environment (``$FENCING_AVATAR_PYPOT_VENV``, default
``~/.cache/fencing-avatar/pypot-venv``), made only when asked (``--install``, or
``BENCH_PYPOT=1`` under ``make bench``; ``make bench-pypot`` does both); without it the
pypot column is skipped with the reason. Targets (issue 17): the Avatar's one-client p50 and
p99 ≤ pypot's; saturated req/s ≥ pypot's with p99 ≤ 5 ms; printed pass / miss, never asserted.
"""

from __future__ import annotations

import argparse
import contextlib
import http.client
import json
import os
import subprocess
import sys
import tempfile
import time
import venv
from collections.abc import Callable, Iterator
from pathlib import Path

import httpx
import numpy as np

from bench import _load
from bench._timing import with_control_process
from bench.bench_server import _free_port, _serve

REPO = Path(__file__).resolve().parents[1]
SERVER = [str(Path(sys.executable).parent / "avatar-server"), "--log-level", "warning"]
VENV = Path(os.environ.get("FENCING_AVATAR_PYPOT_VENV",
                           Path.home() / ".cache" / "fencing-avatar" / "pypot-venv"))
PACKAGES = ["pypot", "poppy-torso"]  # what PyPI serves for this Python (5.0.2 in issue 17)
SEQUENTIAL = 400  # requests per one-client figure
SATURATE_S = 5.0
CONNECTIONS = 8
SATURATED_P99_S = 0.005
PYPOT_MOTOR = "r_shoulder_y"

# Run in pypot's venv: the dummy Poppy Torso with its HTTP API, on loopback only.
_LAUNCHER = """
import sys, time, tornado.web
_listen = tornado.web.Application.listen
tornado.web.Application.listen = lambda self, port, *a, **k: _listen(self, port, '127.0.0.1')
from poppy_torso import PoppyTorso
robot = PoppyTorso(simulator='dummy', use_http=True, http_port=int(sys.argv[1]), camera='dummy')
print('pypot dummy Poppy Torso up', flush=True)
while True:
    time.sleep(3600)
"""


def _venv_python() -> Path:
    return VENV / "bin" / "python"


def install() -> str | None:
    """Make pypot's venv if it is missing; None, or why it could not be made."""
    if _venv_python().exists() and _pypot_version() is not None:
        return None
    print(f"installing {' '.join(PACKAGES)} into {VENV} (once; cached) ...", flush=True)
    try:
        venv.EnvBuilder(with_pip=True, clear=True).create(VENV)
        r = subprocess.run([str(_venv_python()), "-m", "pip", "install", "--quiet", *PACKAGES],
                           capture_output=True, text=True, timeout=1800)
    except (OSError, subprocess.TimeoutExpired) as err:
        return f"pip install {' '.join(PACKAGES)} failed: {err}"
    if r.returncode != 0:
        lines = [ln for ln in r.stderr.splitlines() if "is ignored" not in ln]
        return f"pip install {' '.join(PACKAGES)} failed: {' '.join(lines)[-400:]}"
    return None


def _pypot_version() -> str | None:
    if not _venv_python().exists():
        return None
    r = subprocess.run([str(_venv_python()), "-c",
                        "import pypot, poppy_torso; print(pypot.__version__)"],
                       capture_output=True, text=True, timeout=120)
    return r.stdout.strip() if r.returncode == 0 else None


@contextlib.contextmanager
def _pypot() -> Iterator[str]:
    port = _free_port()
    url = f"http://127.0.0.1:{port}"
    log = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 - closed in the finally
    proc = subprocess.Popen([str(_venv_python()), "-c", _LAUNCHER, str(port)],
                            stdout=subprocess.DEVNULL, stderr=log, text=True)
    try:
        deadline = time.monotonic() + 60
        while True:
            try:
                if httpx.get(url + "/motors/list.json", timeout=1).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if proc.poll() is not None or time.monotonic() > deadline:
                log.seek(0)
                raise RuntimeError("pypot's dummy Poppy Torso did not start: "
                                   f"{log.read()[-300:].strip()}")
            time.sleep(0.2)
        yield url
    finally:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
        log.close()


def _sequential(url: str, method: str, path: str, bodies: tuple[object, object] | None,
                n: int = SEQUENTIAL) -> np.ndarray:
    """Latencies (s) of ``n`` requests back to back on one keep-alive connection."""
    host, port = url.removeprefix("http://").split(":")
    conn = http.client.HTTPConnection(host, int(port), timeout=10)
    payload = [json.dumps(b).encode() for b in bodies] if bodies else None
    out = np.empty(n)
    try:
        for i in range(n + 20):  # 20 warm-up requests
            t0 = time.perf_counter()
            if payload is None:
                conn.request(method, path)
            else:
                conn.request(method, path, body=payload[i % 2],
                             headers={"Content-Type": "application/json"})
            r = conn.getresponse()
            r.read()
            if not 200 <= r.status < 300:
                raise RuntimeError(f"{method} {path}: HTTP {r.status}")
            if i >= 20:
                out[i - 20] = time.perf_counter() - t0
    finally:
        conn.close()
    return out


class Target:
    """One server's routes for the figures."""

    def __init__(self, url: str, read: str, goal: tuple[str, str, tuple[object, object]]):
        self.url, self.read, self.goal = url, read, goal

    def seq_read(self) -> np.ndarray:
        return _sequential(self.url, "GET", self.read, None)

    def seq_goal(self) -> np.ndarray:
        method, path, bodies = self.goal
        return _sequential(self.url, method, path, bodies)

    def sat_read(self, seconds: float) -> _load.Load:
        with _load.start(self.url, self.read, CONNECTIONS, seconds) as run:
            return run.result()

    def sat_goal(self, seconds: float) -> _load.Load:
        method, path, bodies = self.goal
        with _load.start(self.url, path, CONNECTIONS, seconds, bodies, method) as run:
            return run.result()


def _ms(x: float) -> str:
    return f"{x * 1e3:.2f} ms"


def _mark(ok: bool) -> str:
    return "pass" if ok else "MISS"


def _seq_row(name: str, a: np.ndarray, p: np.ndarray | None) -> None:
    a50, a99 = np.percentile(a, [50, 99])
    if p is None:
        print(f"| {name}: p50 / p99 | {_ms(a50)} / {_ms(a99)} | skipped | |")
        return
    p50, p99 = np.percentile(p, [50, 99])
    print(f"| {name}: p50 / p99 | {_ms(a50)} / {_ms(a99)} | {_ms(p50)} / {_ms(p99)} | "
          f"{a50 / p50:.2f} / {a99 / p99:.2f} | "
          f"{_mark(a50 <= p50)} / {_mark(a99 <= p99)} (<= pypot) |")


def _sat_row(name: str, a: _load.Load, p: _load.Load | None) -> None:
    bad = f" ({a.non_2xx} non-2xx)" if a.non_2xx else ""
    cell = f"{a.requests_per_s:,.0f} /s, p99 {_ms(a.p99_s)}{bad}"
    if p is None:
        print(f"| {name}: req/s, p99 | {cell} | skipped | | "
              f"p99 {_mark(a.p99_s <= SATURATED_P99_S)} (<= 5 ms) |")
        return
    pbad = f" ({p.non_2xx} non-2xx)" if p.non_2xx else ""
    print(f"| {name}: req/s, p99 | {cell} | {p.requests_per_s:,.0f} /s, p99 {_ms(p.p99_s)}{pbad}"
          f" | {a.requests_per_s / p.requests_per_s:.2f}x, {a.p99_s / p.p99_s:.2f}x | "
          f"{_mark(a.requests_per_s >= p.requests_per_s)} (>= pypot) / "
          f"{_mark(a.p99_s <= SATURATED_P99_S)} (<= 5 ms) |")


def _avatar_settings(design: str, folder: Path) -> Path:
    """``config/virtual.toml`` with ``avatar.control_process`` as the design asks, whatever
    the file says (it ships the process)."""
    if design not in ("thread", "process"):
        raise SystemExit(f"bench_pypot: --designs: {design!r} is neither thread nor process")
    text = (REPO / "config" / "virtual.toml").read_text(encoding="utf-8")
    path = folder / f"virtual-{design}.toml"
    path.write_text(with_control_process(text, design == "process"), encoding="utf-8")
    return path


def run(with_pypot: bool, seconds: float, design: str = "thread") -> None:
    reason = None
    if with_pypot:
        reason = install()
    version = _pypot_version() if reason is None else None
    if version is None and reason is None:
        reason = (f"pypot is not installed in {VENV} (make bench-pypot, or BENCH_PYPOT=1 "
                  "make bench, installs it)")
    print(f"load generator: {'wrk' if _load.wrk_path() else 'Python (wrk not installed)'}; "
          f"load average at start {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs (shared "
          "machine: figures indicative)")
    print(f"pypot: {version}" if version else f"pypot skipped: {reason}")
    print("the Avatar: config/virtual.toml, the control loop "
          + ("in a process of its own (avatar.control_process = true)" if design == "process"
             else "a thread of the web server"))
    with contextlib.ExitStack() as stack:
        folder = Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="bench-pypot-")))
        avatar_args = [*SERVER, "--settings", str(_avatar_settings(design, folder))]
        aurl = stack.enter_context(_serve(avatar_args, "/v1/health"))
        avatar = Target(aurl, "/v1/joints/shoulder",
                        ("PUT", "/v1/joints/wrist", ({"position_rad": 0.2},
                                                     {"position_rad": 0.4})))
        pypot: Target | None = None
        if version:
            try:
                purl = stack.enter_context(_pypot())
                reg = f"/motors/{PYPOT_MOTOR}/registers"
                pypot = Target(purl, f"{reg}/present_position/value.json",
                               ("POST", f"{reg}/goal_position/value.json", (10.0, 20.0)))
            except RuntimeError as err:
                print(f"pypot skipped: {err}")
        both = [t for t in (avatar, pypot) if t is not None]
        # alternate the two servers figure by figure, so that both see the same machine
        figures: dict[str, list[object]] = {}
        steps: list[tuple[str, Callable[[Target], object]]] = [
            ("one client, sequential, read one joint", Target.seq_read),
            ("one client, sequential, set one goal", Target.seq_goal),
            (f"saturated (wrk, {CONNECTIONS} connections, {seconds:.0f} s), reads",
             lambda t: t.sat_read(seconds)),
            (f"saturated ({CONNECTIONS} connections, {seconds:.0f} s), goals",
             lambda t: t.sat_goal(seconds)),
        ]
        for name, fn in steps:
            figures[name] = [fn(t) for t in both]
    print(f"load average at end {os.getloadavg()[0]:.2f}")
    print("| figure | Avatar | pypot | ratio Avatar/pypot | target |")
    print("| --- | --- | --- | --- | --- |")
    for i, (name, _) in enumerate(steps):
        got = figures[name]
        other = got[1] if len(got) > 1 else None
        if i < 2:
            _seq_row(name, got[0], other)  # type: ignore[arg-type]
        else:
            _sat_row(name, got[0], other)  # type: ignore[arg-type]


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--install", action="store_true",
                   help=f"install pypot into its own venv ({VENV}) when it is missing")
    p.add_argument("--seconds", type=float, default=SATURATE_S, help="each saturated run, s")
    p.add_argument("--designs", default="process,thread",
                   help="comma-separated: process (avatar.control_process = true, what "
                   "config/virtual.toml ships), thread (the loop a thread of the web server); "
                   "each a run of its own, pypot beside it")
    args = p.parse_args(argv if argv is not None else [])
    for design in args.designs.split(","):
        run(args.install or os.environ.get("BENCH_PYPOT") == "1", args.seconds,
            design.strip())


if __name__ == "__main__":
    main(sys.argv[1:])
