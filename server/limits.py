"""Limits on what one client can make the server hold.

- a request body: at most ``server.max_body_bytes`` (2 MiB by default: a trajectory of
  ``MAX_TRAJECTORY_POINTS`` joint-space points fits), else 413 naming the limit — refused on
  its ``Content-Length`` before it is read, or as soon as a chunked body passes the limit;
- a trajectory's points and a scenario's keyframes and obstacles: bounded by their schemas
  (``MAX_TRAJECTORY_POINTS``, ``MAX_KEYFRAMES``, ``MAX_OBSTACLES``), 422 naming the field;
- a WebSocket message: at most ``server.ws_max_message_bytes``, else close 1009 with the
  limit as reason (uvicorn drops anything over twice that before it is even assembled);
- WebSocket messages per second, per connection: ``server.ws_max_frames_per_s`` on average
  over a burst of one second's worth, else close 1008 with the limit as reason. Control frames
  (ping, pong) count too: they never reach the app, so :class:`LimitedWebSocketProtocol`
  (the WebSocket protocol ``uvicorn_options`` gives uvicorn) charges them to the same
  connection's :class:`FrameLimiter`, and feeds its parser at most :data:`FEED_BYTES` at a
  time (a ping is 6 bytes: one 256 KiB read held ~43,000 pings, all answered in one go,
  which stalled the event loop for about a second and starved every other client; issue 18
  item 9).
"""

from __future__ import annotations

import asyncio
import json
import os
import socket
import struct
import threading
import time
from typing import Any

try:  # FIONREAD: POSIX (the Avatar runs on Linux); elsewhere the watchdog counts frames only
    import fcntl
    import termios
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]
    termios = None  # type: ignore[assignment]

from starlette.types import ASGIApp, Message, Receive, Scope, Send
from uvicorn.protocols.websockets.websockets_sansio_impl import WebSocketsSansIOProtocol
from websockets.frames import Frame
from websockets.http11 import Request

from protocol.messages import ErrorItem
from server.errors import error_body

CLOSE_TOO_BIG = 1009
CLOSE_POLICY = 1008
# The WebSocket parser is fed at most this many bytes at a time, the limits checked between:
# the parser (websockets) answers every ping of a slice as it parses it, so a flood gets the
# burst's pongs plus at most one slice's worth (1 KiB: 170 pings) before it is closed.
FEED_BYTES = 1024
# How long a connection refused for its frames' rate waits for its peer to close, s.
REFUSED_CLOSE_S = 1.0
# The scope extensions under which the protocol hands the app its connection's FrameLimiter and
# its SocketArrivals.
LIMITER_EXTENSION = "avatar.frame_limiter"
ARRIVALS_EXTENSION = "avatar.socket_arrivals"


def _mib(n: int) -> str:
    return f"{n / 1024 / 1024:g} MiB" if n >= 1024 * 1024 else f"{n / 1024:g} KiB"


class BodyLimit:
    """Refuses HTTP request bodies over ``max_bytes`` with 413."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def _refuse(self, send: Send, size: str) -> None:
        reason = f"{size} is over the limit of {_mib(self.max_bytes)} ({self.max_bytes} bytes)"
        body = json.dumps(error_body([ErrorItem(field="body", reason=reason)])).encode()
        await send({"type": "http.response.start", "status": 413, "headers": [
            (b"content-type", b"application/json"),
            (b"content-length", str(len(body)).encode()), (b"connection", b"close")]})
        await send({"type": "http.response.body", "body": body})

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        for name, value in scope.get("headers", []):
            if name == b"content-length":
                try:
                    declared = int(value)
                except ValueError:
                    declared = 0
                if declared > self.max_bytes:
                    await self._refuse(send, f"a body of {declared} bytes")
                    return
        # read the body here (bounded), so that a chunked one is refused before the app sees it
        chunks: list[bytes] = []
        size = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away mid-body
                return
            chunk: bytes = message.get("body", b"")
            size += len(chunk)
            if size > self.max_bytes:
                await self._refuse(send, f"a body of more than {self.max_bytes} bytes")
                return
            chunks.append(chunk)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)


class FrameLimiter:
    """Per WebSocket connection: the size and the rate of received messages. ``check`` answers
    None, or the (close code, reason) the connection must close with."""

    def __init__(self, max_bytes: int, max_per_s: float) -> None:
        self.max_bytes = max_bytes
        self.rate = max_per_s
        self.burst = max(max_per_s, 1.0)  # one second's worth
        self.tokens = self.burst
        self.last = time.monotonic()

    def check(self, message: Message) -> tuple[int, str] | None:
        data = message.get("text")
        size = len(data.encode()) if data is not None else len(message.get("bytes") or b"")
        if size > self.max_bytes:
            return CLOSE_TOO_BIG, (f"a message of {size} bytes is over the limit of "
                                   f"{self.max_bytes} bytes")
        return self.charge()

    def charge(self) -> tuple[int, str] | None:
        """Count one frame against the rate (a control frame: its payload is at most 125
        bytes by the protocol); None, or the (close code, reason)."""
        now = time.monotonic()
        self.tokens = min(self.burst, self.tokens + (now - self.last) * self.rate)
        self.last = now
        if self.tokens < 1.0:
            return CLOSE_POLICY, f"more than {self.rate:g} messages per second"
        self.tokens -= 1.0
        return None


def frame_limiter(scope: Scope, max_bytes: int, max_per_s: float) -> FrameLimiter:
    """The connection's limiter: the one :class:`LimitedWebSocketProtocol` charges pings to
    (so that messages and control frames share one budget), else a new one (another server,
    a test client)."""
    limiter = scope.get("extensions", {}).get(LIMITER_EXTENSION)
    if isinstance(limiter, FrameLimiter):
        return limiter
    return FrameLimiter(max_bytes, max_per_s)


class SocketArrivals:
    """The bytes a WebSocket client has sent that reached the server's socket, read by the
    event loop or still waiting in the kernel (``FIONREAD``): :meth:`arrived` says whether
    more came since its last call, whenever the event loop gets to them (the stream watchdog,
    :mod:`server.control.streams`). Thread-safe: the event loop notes what it reads, the
    control thread asks.

    A reading can undercount for an instant (bytes between the kernel and ``data_received``)
    and never overcounts; the high-water mark only grows, so once a client is silent at most
    one late "arrived" follows its last bytes."""

    def __init__(self, sock: socket.socket) -> None:
        self._fd = sock.fileno()
        self._lock = threading.Lock()
        self._read = 0
        self._seen = -1
        self._open = True

    def note_read(self, n: int) -> None:
        with self._lock:
            self._read += n

    def read_total(self) -> int:
        """The bytes the event loop has read so far."""
        with self._lock:
            return self._read

    def dup_socket(self) -> socket.socket | None:
        """A socket on a duplicate of the connection's descriptor (for the control process's
        watchdog, which asks the kernel itself); None once the connection is lost."""
        with self._lock:
            if not self._open:
                return None
            return socket.socket(fileno=os.dup(self._fd))

    def close(self) -> None:
        """The connection is lost (called before its socket closes: its number is not ours
        from then on)."""
        with self._lock:
            self._open = False

    def arrived(self) -> bool:
        with self._lock:
            if not self._open:
                return False
            try:
                buf = fcntl.ioctl(self._fd, termios.FIONREAD, b"\0\0\0\0")
            except OSError:
                return False
            total = self._read + struct.unpack("i", buf)[0]
            new = total > self._seen
            self._seen = max(self._seen, total)
            return new


def socket_arrivals(scope: Scope) -> SocketArrivals | None:
    """The connection's :class:`SocketArrivals` (None under another server)."""
    found = scope.get("extensions", {}).get(ARRIVALS_EXTENSION)
    return found if isinstance(found, SocketArrivals) else None


class LimitedWebSocketProtocol(WebSocketsSansIOProtocol):
    """uvicorn's sans-I/O WebSocket protocol with ping and pong frames under the connection's
    rate limit, and the connection's :class:`SocketArrivals` for the stream watchdog.
    ``max_bytes`` and ``max_per_s`` are set by :func:`websocket_protocol`."""

    max_bytes = 64 * 1024
    max_per_s = 500.0

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.limiter = FrameLimiter(self.max_bytes, self.max_per_s)
        self.refused = False
        self.arrivals: SocketArrivals | None = None

    def handle_connect(self, event: Request) -> None:
        super().handle_connect(event)
        scope = getattr(self, "scope", None)  # absent when the handshake was refused
        if scope is not None:
            scope["extensions"][LIMITER_EXTENSION] = self.limiter
            sock = self.transport.get_extra_info("socket")
            if sock is not None and fcntl is not None:
                self.arrivals = SocketArrivals(sock)
                scope["extensions"][ARRIVALS_EXTENSION] = self.arrivals

    def connection_lost(self, exc: Exception | None) -> None:
        if self.arrivals is not None:
            self.arrivals.close()
        super().connection_lost(exc)

    def data_received(self, data: bytes) -> None:
        if self.arrivals is not None:
            self.arrivals.note_read(len(data))
        # in slices: a refusal stops the parsing of a flood at the slice it is in
        for start in range(0, len(data), FEED_BYTES):
            if self.refused or self.transport.is_closing():
                return
            super().data_received(data[start:start + FEED_BYTES])

    def handle_ping(self) -> None:
        if not self._admit():
            return
        super().handle_ping()

    def handle_pong(self, event: Frame) -> None:
        if not self._admit():
            return
        super().handle_pong(event)

    def _admit(self) -> bool:
        if self.refused or self.transport.is_closing():
            return False
        refusal = self.limiter.charge()
        if refusal is None:
            return True
        code, reason = refusal
        self.refused = True
        if self.close_sent:  # the app is closing it already
            return False
        self.queue.put_nowait({"type": "websocket.disconnect", "code": code, "reason": reason})
        self.conn.send_close(code, reason)
        self.transport.write(b"".join(self.conn.data_to_send()))
        self.close_sent = True
        self._close_after_peer()
        return False

    def _close_after_peer(self) -> None:
        """After the refusal's close frame: nothing more written (a FIN), what the peer still
        sends read and dropped (:meth:`data_received`, refused) until it closes its end, at
        most :data:`REFUSED_CLOSE_S`. Closed at once, the socket answered the frames still
        arriving with a reset, and a client that was sending then could lose the close frame
        it had not read yet: it saw the connection lost, not 1008 and the reason (1 run in 20
        of tests/server/test_limits.py's ping test)."""
        self.stop_keepalive()  # no ping after the FIN
        transport = self.transport
        if not transport.can_write_eof():
            transport.close()
            return
        transport.write_eof()
        # uvicorn's own close handshake keeps its timer here: with one set, the end of the
        # app (which the disconnect above ends) leaves the transport open
        self.close_timer = asyncio.get_running_loop().call_later(REFUSED_CLOSE_S,
                                                                 transport.close)


def websocket_protocol(max_bytes: int, max_per_s: float) -> type[LimitedWebSocketProtocol]:
    """The protocol class for uvicorn's ``ws`` option, with these limits."""
    return type("LimitedWebSocketProtocol", (LimitedWebSocketProtocol,),
                {"max_bytes": max_bytes, "max_per_s": max_per_s})
