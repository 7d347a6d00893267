"""Load generators for the benchmarks: wrk (Debian's ``wrk``) when it is installed, else a small
Python one; both bounded in time, on loopback.

:func:`saturate` drives ``connections`` keep-alive connections flat out for ``seconds`` with
one request (``GET`` or a ``PUT`` of a JSON body alternating between two goals) and returns
the requests per second, the p50/p99 latency (s) and the count of non-2xx answers.
"""

from __future__ import annotations

import contextlib
import dataclasses
import http.client
import json
import re
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import numpy as np

# two request bodies sent in turn (JSON values: a goal that moves, not one already reached)
Bodies = tuple[object, object]

# wrk's Lua: PUT the two bodies in turn (a goal that moves, not one already reached)
_WRK_LUA = """
local bodies = {%s, %s}
local n = 0
wrk.method = "%s"
wrk.headers["Content-Type"] = "application/json"
request = function()
  n = n + 1
  return wrk.format(nil, nil, nil, bodies[(n %% 2) + 1])
end
"""


@dataclasses.dataclass
class Load:
    """What one saturation run measured."""

    tool: str
    requests_per_s: float
    p50_s: float
    p99_s: float
    non_2xx: int

    def line(self) -> str:
        bad = f", {self.non_2xx} non-2xx" if self.non_2xx else ""
        return (f"{self.requests_per_s:7.0f} req/s, p50 {self.p50_s * 1e3:6.2f} ms, "
                f"p99 {self.p99_s * 1e3:6.2f} ms{bad} ({self.tool})")


def wrk_path() -> str | None:
    return shutil.which("wrk")


def _wrk_seconds(text: str) -> float:
    m = re.fullmatch(r"([\d.]+)(us|ms|s|m)", text.strip())
    if m is None:
        raise ValueError(f"wrk latency {text!r}")
    return float(m.group(1)) * {"us": 1e-6, "ms": 1e-3, "s": 1.0, "m": 60.0}[m.group(2)]


def parse_wrk(out: str) -> Load:
    """Requests/s, p50, p99 and non-2xx count from ``wrk --latency`` output."""
    rps = float(re.search(r"Requests/sec:\s+([\d.]+)", out).group(1))  # type: ignore[union-attr]
    # the lines of the "Latency Distribution" (a "+/- Stdev" column can read "91.99%" too)
    p50 = _wrk_seconds(re.search(r"^\s+50%\s+(\S+)$", out, re.M).group(1))  # type: ignore[union-attr]
    p99 = _wrk_seconds(re.search(r"^\s+99%\s+(\S+)$", out, re.M).group(1))  # type: ignore[union-attr]
    bad = re.search(r"Non-2xx or 3xx responses:\s+(\d+)", out)
    return Load("wrk", rps, p50, p99, int(bad.group(1)) if bad else 0)


@contextlib.contextmanager
def start(url: str, path: str, connections: int, seconds: float,
          bodies: Bodies | None = None, method: str = "PUT") -> Iterator[Running]:
    """Start a saturation run in the background; ``.result()`` waits for its figures."""
    run = Running(url, path, connections, seconds, bodies, method)
    try:
        yield run
    finally:
        run.stop()


class Running:
    """A saturation run under way (wrk as a child process, or Python threads in a child)."""

    def __init__(self, url: str, path: str, connections: int, seconds: float,
                 bodies: Bodies | None, method: str = "PUT") -> None:
        self._tmp = tempfile.TemporaryDirectory(prefix="bench-load-")
        wrk = wrk_path()
        secs = max(1, round(seconds))
        if wrk is not None:
            self.tool = "wrk"
            cmd = [wrk, "--latency", f"-t{min(connections, 2)}", f"-c{connections}",
                   f"-d{secs}s", "--timeout", "5s"]
            if bodies is not None:
                lua = Path(self._tmp.name) / "put.lua"
                lua.write_text(_WRK_LUA % (json.dumps(json.dumps(bodies[0])),
                                           json.dumps(json.dumps(bodies[1])), method),
                               encoding="utf-8")
                cmd += ["-s", str(lua)]
            cmd.append(url + path)
        else:
            self.tool = "python"
            cmd = [sys.executable, "-m", "bench._load", url + path, str(connections), str(secs),
                   json.dumps(bodies), method]
        self._proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                      text=True)
        self._deadline = time.monotonic() + secs + 30

    def result(self) -> Load:
        out, err = self._proc.communicate(timeout=max(1.0, self._deadline - time.monotonic()))
        if self._proc.returncode != 0:
            raise RuntimeError(f"load generator failed: {err.strip()[-300:]}")
        if self.tool == "wrk":
            return parse_wrk(out)
        d = json.loads(out)
        return Load("python", d["rps"], d["p50"], d["p99"], d["non_2xx"])

    def stop(self) -> None:
        if self._proc.poll() is None:
            self._proc.kill()
            self._proc.wait()
        for pipe in (self._proc.stdout, self._proc.stderr):
            if pipe is not None:
                pipe.close()
        self._tmp.cleanup()


def _python_load(url: str, connections: int, seconds: float,
                 bodies: Bodies | None, method: str) -> dict[str, float]:
    """The fallback generator: ``connections`` threads, each one keep-alive connection."""
    parts = urlsplit(url)
    lat: list[list[float]] = [[] for _ in range(connections)]
    bad = [0] * connections
    end = time.perf_counter() + seconds

    def worker(k: int) -> None:
        conn = http.client.HTTPConnection(parts.hostname or "127.0.0.1", parts.port, timeout=5)
        payload = [json.dumps(b).encode() for b in bodies] if bodies else None
        n = 0
        while time.perf_counter() < end:
            t0 = time.perf_counter()
            if payload is None:
                conn.request("GET", parts.path)
            else:
                conn.request(method, parts.path, body=payload[n % 2],
                             headers={"Content-Type": "application/json"})
            r = conn.getresponse()
            r.read()
            lat[k].append(time.perf_counter() - t0)
            bad[k] += not 200 <= r.status < 300
            n += 1
        conn.close()

    t0 = time.perf_counter()
    threads = [threading.Thread(target=worker, args=(k,)) for k in range(connections)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    all_lat = np.concatenate([np.array(x) for x in lat if x]) if any(lat) else np.zeros(1)
    return {"rps": len(all_lat) / (time.perf_counter() - t0),
            "p50": float(np.percentile(all_lat, 50)), "p99": float(np.percentile(all_lat, 99)),
            "non_2xx": sum(bad)}


if __name__ == "__main__":
    _url, _conns, _secs, _bodies, _method = sys.argv[1:6]
    print(json.dumps(_python_load(_url, int(_conns), float(_secs), json.loads(_bodies), _method)))
