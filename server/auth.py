"""Bearer-token check for commands.

When the environment variable named by ``server.token_env`` (``AVATAR_TOKEN`` by default) is
set, every request that commands the robot needs ``Authorization: Bearer <token>``: the HTTP
methods other than GET/HEAD/OPTIONS under ``/v1``, and the ``/v1/ws/trajectory`` stream (where
``?token=`` is accepted too, for clients that cannot set headers). Reading — health, joints,
events, the camera, telemetry, the docs and the page — stays open. Without the variable the
server asks for nothing (a machine of one's own); the command line says which.

A pure ASGI middleware, so that it costs a dictionary look-up per request.
"""

from __future__ import annotations

import json
import secrets
from urllib.parse import parse_qs

from starlette.types import ASGIApp, Receive, Scope, Send

from protocol.messages import API_PREFIX, ErrorItem
from server.errors import error_body

OPEN_METHODS = {"GET", "HEAD", "OPTIONS"}
COMMAND_STREAMS = {API_PREFIX + "/ws/trajectory"}


class BearerToken:
    def __init__(self, app: ASGIApp, token: str) -> None:
        self.app = app
        self.token = token.encode()

    def _presented(self, scope: Scope) -> bytes | None:
        for name, value in scope.get("headers", []):
            if name == b"authorization":
                scheme, _, credential = value.partition(b" ")
                if scheme.lower() == b"bearer":
                    return credential.strip()
        if scope["type"] == "websocket":
            query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
            if "token" in query:
                return query["token"][0].encode()
        return None

    def _allowed(self, scope: Scope) -> bool:
        presented = self._presented(scope)
        return presented is not None and secrets.compare_digest(presented, self.token)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        path = scope.get("path", "")
        if scope["type"] == "http" and path.startswith(API_PREFIX) \
                and scope["method"] not in OPEN_METHODS and not self._allowed(scope):
            reason = ("a bearer token is required for commands"
                      if self._presented(scope) is None else "the bearer token is wrong")
            body = json.dumps(error_body([ErrorItem(field="Authorization",
                                                    reason=reason)])).encode()
            await send({"type": "http.response.start", "status": 401, "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                (b"www-authenticate", b'Bearer realm="avatar"')]})
            await send({"type": "http.response.body", "body": body})
            return
        if scope["type"] == "websocket" and path in COMMAND_STREAMS and not self._allowed(scope):
            # refuse the handshake (the client sees HTTP 403)
            await send({"type": "websocket.close", "code": 1008,
                        "reason": "a valid bearer token is required"})
            return
        await self.app(scope, receive, send)
