"""A read flood against an Avatar, in a process of its own (issue 18 item 9): ``python -m
tests.server.read_flood URL SECONDS [--rate R] [--connections N] [--pingers P] [--burn B]``.

* **reads**: ``N`` keep-alive HTTP/1.1 connections issue ``GET``s of the read routes in turn
  (``/v1/joints``, ``/v1/joints/elbow``, ``/v1/health``, ``/v1/arm``, ``/v1/robot``,
  ``/v1/events``), paced to ``R`` requests per second in all (each connection keeps one request
  in flight: one behind its schedule sends its next at once, it does not skip);
* **pings**: ``P`` WebSocket connections (``/v1/ws/telemetry?rate_hz=1``) that send masked
  ping frames as fast as the socket takes them, in batches of 1000 frames (6 kB); a
  connection the server closes is opened again;
* **burn**: ``B`` processes that spin on the CPU (the busy machine of the issue).

It prints ``ready`` (stdout) once every connection is open, then at the end one JSON line:
requests sent and answered, their status codes, errors, pings handed to the socket (not all
reach the server: those after a close are lost), the pingers' connections and the close codes
they saw. Raw sockets keep the generator cheap (a Python HTTP client would
spend the CPU the server needs). No timing is judged here.
"""

from __future__ import annotations

import argparse
import asyncio
import base64
import contextlib
import json
import multiprocessing
import os
import struct
import sys
import time
from collections import Counter
from urllib.parse import urlsplit

READS = ("/v1/joints", "/v1/joints/elbow", "/v1/health", "/v1/arm", "/v1/robot",
         "/v1/events")
PING_BATCH = 1000
# a masked client ping with an empty payload: FIN + opcode 9, MASK bit + length 0, the key
PING = b"\x89\x80" + b"\x00\x00\x00\x00"


class Stats:
    def __init__(self) -> None:
        self.sent = 0
        self.answered = 0
        self.status: Counter[int] = Counter()
        self.errors: Counter[str] = Counter()
        self.pings = 0
        self.ping_connections = 0
        self.ping_closes: Counter[str] = Counter()


async def _read_response(reader: asyncio.StreamReader) -> int:
    """One HTTP/1.1 response with a Content-Length; its status code."""
    head = await reader.readuntil(b"\r\n\r\n")
    lines = head.split(b"\r\n")
    status = int(lines[0].split()[1])
    length = 0
    for line in lines[1:]:
        name, _, value = line.partition(b":")
        if name.strip().lower() == b"content-length":
            length = int(value)
    await reader.readexactly(length)
    return status


async def _reader_conn(host: str, port: int, k: int, n_conns: int, rate: float, end: float,
                       stats: Stats, ready: asyncio.Event) -> None:
    reader, writer = await asyncio.open_connection(host, port)
    period = n_conns / rate
    next_t = time.monotonic() + k * period / n_conns
    await ready.wait()
    i = k
    try:
        while (now := time.monotonic()) < end:
            if next_t > now:
                await asyncio.sleep(next_t - now)
            next_t += period
            path = READS[i % len(READS)]
            i += 1
            writer.write(f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode())
            stats.sent += 1
            try:
                stats.status[await _read_response(reader)] += 1
                stats.answered += 1
            except (OSError, asyncio.IncompleteReadError, ValueError) as err:
                stats.errors[type(err).__name__] += 1
                writer.close()
                reader, writer = await asyncio.open_connection(host, port)
    finally:
        writer.close()


async def _ws_open(host: str, port: int, path: str) -> tuple[asyncio.StreamReader,
                                                              asyncio.StreamWriter]:
    reader, writer = await asyncio.open_connection(host, port)
    key = base64.b64encode(os.urandom(16)).decode()
    writer.write((f"GET {path} HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
                  f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
                  "Sec-WebSocket-Version: 13\r\n\r\n").encode())
    head = await reader.readuntil(b"\r\n\r\n")
    if b" 101 " not in head.split(b"\r\n")[0]:
        raise OSError(f"no WebSocket upgrade: {head[:60]!r}")
    return reader, writer


def _close_code(data: bytes) -> str | None:
    """The code of a close frame from the server (unmasked) in ``data``, if one is there."""
    i = 0
    while i + 2 <= len(data):
        opcode, length = data[i] & 0x0F, data[i + 1] & 0x7F
        j = i + 2
        if length == 126:
            if j + 2 > len(data):
                return None
            length = struct.unpack("!H", data[j:j + 2])[0]
            j += 2
        elif length == 127:
            if j + 8 > len(data):
                return None
            length = struct.unpack("!Q", data[j:j + 8])[0]
            j += 8
        if opcode == 0x8:
            return str(struct.unpack("!H", data[j:j + 2])[0]) if length >= 2 else "1005"
        i = j + length
    return None


async def _pinger(host: str, port: int, end: float, stats: Stats, ready: asyncio.Event,
                  opened: asyncio.Event) -> None:
    batch = PING * PING_BATCH
    first = True
    while time.monotonic() < end:
        try:
            reader, writer = await _ws_open(host, port, "/v1/ws/telemetry?rate_hz=1")
        except (OSError, asyncio.IncompleteReadError) as err:
            stats.errors[f"ping connect: {type(err).__name__}"] += 1
            await asyncio.sleep(0.05)
            continue
        stats.ping_connections += 1
        if first:
            opened.set()
            await ready.wait()
            first = False
        closed: asyncio.Future[str] = asyncio.get_running_loop().create_future()

        async def drain_reads(r: asyncio.StreamReader = reader,
                              c: asyncio.Future[str] = closed) -> None:
            # read what the server sends (pongs, telemetry) so that it never blocks on us; a
            # close frame or the end of the stream ends this connection
            tail = b""
            while not c.done():
                data = await r.read(1 << 16)
                if not data:
                    c.set_result("eof")
                    return
                code = _close_code((tail + data)[-256:]) if b"\x88" in data else None
                tail = data[-16:]
                if code is not None:
                    c.set_result(code)
                    return

        drainer = asyncio.ensure_future(drain_reads())
        try:
            while not closed.done() and not writer.is_closing() and time.monotonic() < end:
                writer.write(batch)
                stats.pings += PING_BATCH
                await writer.drain()
                await asyncio.sleep(0)  # drain() does not yield while the socket takes it all
        except OSError as err:
            if not closed.done():
                closed.set_result(type(err).__name__)
        with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError):
            await asyncio.wait_for(asyncio.shield(closed), 0.5)
        stats.ping_closes[closed.result() if closed.done() else "open at the end"] += 1
        drainer.cancel()
        with contextlib.suppress(asyncio.CancelledError, OSError, asyncio.IncompleteReadError):
            await drainer
        writer.close()


def _burn(seconds: float) -> None:
    end = time.monotonic() + seconds
    x = 0
    while time.monotonic() < end:
        x += 1


async def _main(url: str, seconds: float, rate: float, n_conns: int, pingers: int) -> Stats:
    parts = urlsplit(url)
    host, port = parts.hostname or "127.0.0.1", parts.port or 80
    stats = Stats()
    ready = asyncio.Event()  # set once every pinger is connected: the clock starts
    opened = [asyncio.Event() for _ in range(pingers)]
    end = time.monotonic() + seconds + 10.0  # the pingers' connections take a moment
    tasks = [asyncio.ensure_future(_pinger(host, port, end, stats, ready, opened[k]))
             for k in range(pingers)]
    await asyncio.wait_for(asyncio.gather(*(o.wait() for o in opened)), 10.0)
    end = time.monotonic() + seconds
    tasks += [asyncio.ensure_future(_reader_conn(host, port, k, n_conns, rate, end, stats,
                                                 ready)) for k in range(n_conns)]
    ready.set()
    print("ready", flush=True)
    await asyncio.sleep(max(0.0, end - time.monotonic()))
    for task in tasks:  # the pingers stop now, with the reads
        task.cancel()
    await asyncio.gather(*tasks, return_exceptions=True)
    return stats


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("url")
    p.add_argument("seconds", type=float)
    p.add_argument("--rate", type=float, default=500.0, help="reads per second in all")
    p.add_argument("--connections", type=int, default=8)
    p.add_argument("--pingers", type=int, default=1)
    p.add_argument("--burn", type=int, default=0, help="CPU-burning processes")
    args = p.parse_args(argv)
    burners = [multiprocessing.Process(target=_burn, args=(args.seconds + 2.0,), daemon=True)
               for _ in range(args.burn)]
    for b in burners:
        b.start()
    stats = asyncio.run(_main(args.url, args.seconds, args.rate, args.connections,
                              args.pingers))
    for b in burners:
        b.terminate()
        b.join()
    print(json.dumps({"sent": stats.sent, "answered": stats.answered,
                      "rate": stats.answered / args.seconds,
                      "status": {str(k): v for k, v in stats.status.items()},
                      "errors": dict(stats.errors), "pings": stats.pings,
                      "ping_connections": stats.ping_connections,
                      "ping_closes": dict(stats.ping_closes)}), flush=True)


if __name__ == "__main__":
    main(sys.argv[1:])
