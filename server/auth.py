"""Access control: the bearer token for commands, and the origin of browsers' requests.

**The token.** When the environment variable named by ``server.token_env`` (``AVATAR_TOKEN``
by default) is set, every request that moves the robot or changes the scene needs
``Authorization: Bearer <token>``: the HTTP methods other than GET/HEAD/OPTIONS under ``/v1``
(the joints, torque, poses, trajectories and their abort, the scene, releasing the emergency
stop) and the ``/v1/ws/trajectory`` stream, where ``?token=`` is accepted too (a browser cannot
set headers on a WebSocket; the live page passes on the ``?token=`` of its own URL). The
token is compared in constant time (``hmac.compare_digest``).

- no token presented: HTTP 401 with ``WWW-Authenticate: Bearer``; WebSocket close 4401;
- a wrong token: HTTP 403; WebSocket close 4403; both with a reason.

Open whatever the token: reading (health, joints, events, the camera, telemetry, the docs and
the page), the kinematics that move nothing (``POST /v1/arm/ik``, ``/v1/arm/fk``) and the
emergency stop ``POST /v1/stop`` and the base's ``POST /v1/base/stop`` — anyone who sees the
robot must be able to halt it; releasing the stop (``DELETE /v1/stop``) needs the token.
Without the variable the server asks for nothing, and the command line refuses to listen
beyond loopback (``server/cli.py``).

**The origin.** A browser sends ``Origin`` with a WebSocket handshake and with any request but
a plain GET, and it lets any page open a WebSocket or post a body-less form to the loopback
address. So a command (or any WebSocket) whose ``Origin`` is neither the page's own (the
``Host`` it was sent to) nor in ``server.cors_origins`` is refused with 403 / close 4403,
token or not. Clients that are not browsers send no ``Origin`` and are not concerned.

**The host.** The origin check trusts ``Host``, and a page can make ``Host`` its own: under
DNS rebinding, ``attacker.example`` first resolves to the attacker's server (which serves the
page) and then to 127.0.0.1, so that the page's requests reach the Avatar with
``Host: attacker.example`` and ``Origin: http://attacker.example`` — the same origin, in the
browser's eyes and in the origin check's. So every request (HTTP and WebSocket, reads
included: the page would read the telemetry too) must name in ``Host`` an address the server
listens on: the interface it was started on; ``localhost``, ``127.0.0.1`` and ``[::1]`` when
that is loopback; any IP literal when it is a wildcard (``0.0.0.0``, ``::``: an IP literal
cannot be rebound); plus the names in ``server.allowed_hosts`` (a DNS name the lab uses, a
compose service's name). Anything else is HTTP 400 / WebSocket close 4400, naming the host.
The port is not compared: a proxy may forward another one. A request without ``Host``
(HTTP/1.0, not a browser) is let through.

A pure ASGI middleware, so that it costs a few dictionary look-ups per request.
"""

from __future__ import annotations

import hmac
import ipaddress
import json
from collections.abc import Iterable
from urllib.parse import parse_qs, urlsplit

from starlette.types import ASGIApp, Receive, Scope, Send

from protocol.messages import API_PREFIX, ErrorItem
from server.errors import error_body

OPEN_METHODS = {"GET", "HEAD", "OPTIONS"}
# commands that move nothing, or that only stop: open to anyone who reaches the server
OPEN_COMMANDS = {("POST", API_PREFIX + "/stop"), ("POST", API_PREFIX + "/base/stop"),
                 ("POST", API_PREFIX + "/arm/ik"), ("POST", API_PREFIX + "/arm/fk")}
COMMAND_STREAMS = {API_PREFIX + "/ws/trajectory"}

# WebSocket close codes (the 4000 range is the application's): HTTP's 401 and 403
CLOSE_BAD_HOST = 4400
CLOSE_UNAUTHORIZED = 4401
CLOSE_FORBIDDEN = 4403

MISSING = "a bearer token is required for commands"
WRONG = "the bearer token is wrong"


LOOPBACK_NAMES = frozenset({"localhost", "127.0.0.1", "::1"})
WILDCARDS = frozenset({"0.0.0.0", "::", ""})


def _ip(text: str) -> ipaddress.IPv4Address | ipaddress.IPv6Address | None:
    try:
        return ipaddress.ip_address(text)
    except ValueError:
        return None


def host_name(value: str) -> str:
    """The host of a ``Host`` header (or of a listening address), lower case, without the
    port and the brackets of an IPv6 literal: ``[::1]:8000`` → ``::1``."""
    text = value.strip().lower()
    if text.startswith("["):
        return text[1:].partition("]")[0]
    if text.count(":") == 1:  # name:port (an IPv6 literal has several colons, and brackets)
        text = text.partition(":")[0]
    return text.rstrip(".")  # "example.com." is example.com


class HostPolicy:
    """Which ``Host`` names the server answers to, from the address it listens on
    (``listen``) and the configured names (``allowed``); see the module's docstring."""

    def __init__(self, listen: str, allowed: Iterable[str] = ()) -> None:
        bound = host_name(listen)
        self.any_ip = bound in WILDCARDS
        ip = _ip(bound)
        loopback = bound == "localhost" or (ip is not None and ip.is_loopback)
        names = {bound} | {host_name(a) for a in allowed}
        # a wildcard listens on loopback too, and no DNS answer can rebind "localhost"
        if loopback or self.any_ip:
            names |= LOOPBACK_NAMES
        self.names = frozenset(names - {""})

    def allows(self, host: str) -> bool:
        name = host_name(host)
        if name in self.names:
            return True
        return self.any_ip and _ip(name) is not None


def _header(scope: Scope, name: bytes) -> bytes | None:
    for key, value in scope.get("headers", []):
        if key == name:
            value_bytes: bytes = value
            return value_bytes
    return None


class AccessGuard:
    """Refuses commands without the right token (when there is one) and from foreign origins.
    ``token`` None: no token asked for."""

    def __init__(self, app: ASGIApp, token: str | None, origins: Iterable[str] = (),
                 hosts: HostPolicy | None = None) -> None:
        self.app = app
        self.token = token.encode() if token is not None else None
        self.origins = {o.rstrip("/").lower() for o in origins}
        self.hosts = hosts

    def _foreign_host(self, scope: Scope) -> str | None:
        """The request's ``Host`` when the server does not answer to it, else None."""
        if self.hosts is None:
            return None
        value = _header(scope, b"host")
        if value is None:
            return None
        host = value.decode("latin-1")
        return None if self.hosts.allows(host) else host

    def _presented(self, scope: Scope) -> bytes | None:
        value = _header(scope, b"authorization")
        if value is not None:
            scheme, _, credential = value.partition(b" ")
            if scheme.lower() == b"bearer":
                return credential.strip()
        if scope["type"] == "websocket":
            query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
            if "token" in query:
                return query["token"][0].encode()
        return None

    def _token_problem(self, scope: Scope) -> tuple[int, str] | None:
        """(HTTP status, reason) when the token is missing or wrong, else None."""
        if self.token is None:
            return None
        presented = self._presented(scope)
        if presented is None:
            return 401, MISSING
        if not hmac.compare_digest(presented, self.token):
            return 403, WRONG
        return None

    def _foreign_origin(self, scope: Scope) -> str | None:
        """The request's ``Origin`` when it is neither the page's own nor allowed, else None."""
        origin = _header(scope, b"origin")
        if origin is None:
            return None
        text = origin.decode("latin-1").rstrip("/").lower()
        host = (_header(scope, b"host") or b"").decode("latin-1").lower()
        if text in self.origins or (host and urlsplit(text).netloc == host):
            return None
        return text

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path: str = scope.get("path", "")
        if scope["type"] in ("http", "websocket"):
            host = self._foreign_host(scope)
            if host is not None:
                reason = (f"{host} is not an address of this server (DNS rebinding?): use the "
                          "address it listens on, or add the name to server.allowed_hosts")
                if scope["type"] == "http":
                    await _refuse_http(send, 400, "Host", reason)
                else:
                    await _refuse_ws(receive, send, CLOSE_BAD_HOST, f"host {host[:40]} is not "
                                     "an address of this server (server.allowed_hosts)")
                return
        if scope["type"] == "http" and path.startswith(API_PREFIX) \
                and scope["method"] not in OPEN_METHODS:
            origin = self._foreign_origin(scope)
            if origin is not None:
                await _refuse_http(send, 403, "Origin", f"{origin} is not allowed to send "
                                   "commands (server.cors_origins)")
                return
            if (scope["method"], path) not in OPEN_COMMANDS:
                problem = self._token_problem(scope)
                if problem is not None:
                    await _refuse_http(send, problem[0], "Authorization", problem[1])
                    return
        elif scope["type"] == "websocket":
            origin = self._foreign_origin(scope)
            refusal: tuple[int, str] | None = None
            if origin is not None:
                refusal = (CLOSE_FORBIDDEN, f"origin {origin} is not allowed")
            elif path in COMMAND_STREAMS:
                problem = self._token_problem(scope)
                if problem is not None:
                    code = CLOSE_UNAUTHORIZED if problem[0] == 401 else CLOSE_FORBIDDEN
                    refusal = (code, problem[1])
            if refusal is not None:
                await _refuse_ws(receive, send, *refusal)
                return
        await self.app(scope, receive, send)


async def _refuse_ws(receive: Receive, send: Send, code: int, reason: str) -> None:
    # accept, then close: a close before accepting reaches the client as a bare HTTP 403,
    # without the code and the reason
    message = await receive()
    if message["type"] == "websocket.connect":
        await send({"type": "websocket.accept"})
        await send({"type": "websocket.close", "code": code, "reason": _close_reason(reason)})


def _close_reason(reason: str) -> str:
    """At most the 123 bytes of UTF-8 a close frame's reason may hold."""
    return reason.encode()[:123].decode(errors="ignore")


async def _refuse_http(send: Send, status: int, field: str, reason: str) -> None:
    body = json.dumps(error_body([ErrorItem(field=field, reason=reason)])).encode()
    headers = [(b"content-type", b"application/json"),
               (b"content-length", str(len(body)).encode())]
    if status == 401:
        headers.append((b"www-authenticate", b'Bearer realm="avatar"'))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})
