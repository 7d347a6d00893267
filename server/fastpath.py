"""The hot routes without FastAPI's per-request machinery (issue 17).

``GET /v1/joints/{name}`` (read one joint) and ``PUT /v1/joints/{name}`` (set one goal) are
what a client polls and commands at the control rate. Through FastAPI each paid for its router's
matching (every route of every router, tried in turn), the dependency solver, the request
body's content-type parsing and a re-validation of the response model before its
serialisation: about 0.45 ms of a read's and 0.75 ms of a goal's CPU time on the bench machine,
beside a few tens of microseconds of the Avatar's own work (docs/rest-speed.md).

:class:`JointFastPath` is a pure ASGI middleware, the innermost one: the access guard (host,
origin, token), the body limit and CORS have run before it, exactly as for any route. It answers
the **success** of the two routes itself, with the same controller calls, the same models and
the same serialisation (``model_dump_json``, what FastAPI's ``dump_json`` writes for a
``response_model``), the same status (200, 202) and headers. Everything else goes on to the
application, untouched, so that it answers as before:

* a joint name that is not one of the limb's, a method other than GET and PUT, a
  ``root_path`` (a mount), another content type than ``application/json``;
* a body that is not JSON or does not validate as :class:`protocol.messages.JointCommand`:
  the body is replayed to the application, whose validation answers 422 naming the field (no
  controller call has been made: nothing happened twice);
* a refusal by the controller (409 stop, 422 limit, 503 fault, 503 loop stopped): answered by
  the application's own exception handler for it (``app.exception_handlers``, looked up by
  the exception's class hierarchy as Starlette's exception middleware does), so the same body;
  an exception no handler knows is raised, as from a route (the server's 500).

``tests/server/test_fastpath.py`` compares every answer of the fast path with the
application's own, byte for byte.
"""

from __future__ import annotations

import json
from typing import Any

from pydantic import ValidationError
from starlette.requests import Request
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from protocol.kinematics import JOINT_NAMES
from protocol.messages import API_PREFIX, JointCommand, MotionAccepted
from server.api.deps import move_joint

PREFIX = API_PREFIX + "/joints/"
NAMES = frozenset(JOINT_NAMES)
_JSON_HEADERS = (b"content-type", b"application/json")


def _is_json(scope: Scope) -> bool:
    """Whether the request's ``Content-Type`` is exactly ``application/json`` (the case every
    client sends; FastAPI parses a few more spellings: those go to the application)."""
    for key, value in scope.get("headers", []):
        if key == b"content-type":
            return bool(value.strip().lower() == b"application/json")
    return False


async def _answer(send: Send, status: int, body: bytes) -> None:
    await send({"type": "http.response.start", "status": status,
                "headers": [(b"content-length", str(len(body)).encode()), _JSON_HEADERS]})
    await send({"type": "http.response.body", "body": body})


class JointFastPath:
    """See the module docstring. ``app``: the next ASGI application (FastAPI's exception
    middleware and router)."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or scope.get("root_path"):
            await self.app(scope, receive, send)
            return
        path: str = scope["path"]
        method = scope["method"]
        if not path.startswith(PREFIX) or method not in ("GET", "PUT"):
            await self.app(scope, receive, send)
            return
        name = path[len(PREFIX):]
        owner = scope.get("app")
        controller = getattr(getattr(owner, "state", None), "controller", None)
        if name not in NAMES or controller is None:
            await self.app(scope, receive, send)
            return
        if method == "GET":
            try:
                state = controller.joint_state(name)
            except Exception as err:  # noqa: BLE001 - answered as the application would
                await self._refused(owner, err, scope, receive, send)
                return
            await _answer(send, 200, state.model_dump_json().encode())
            return
        await self._put(owner, controller, name, scope, receive, send)

    async def _put(self, owner: Any, controller: Any, name: str, scope: Scope,
                   receive: Receive, send: Send) -> None:
        chunks: list[bytes] = []
        while True:
            message = await receive()
            if message["type"] != "http.request":  # the client went away mid-body
                return
            chunks.append(message.get("body", b""))
            if not message.get("more_body", False):
                break
        body = b"".join(chunks)
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": body, "more_body": False}
            return await receive()

        command: JointCommand | None = None
        if _is_json(scope):
            try:
                # what FastAPI does with a JSON body: json.loads, then the model's validation
                command = JointCommand.model_validate(json.loads(body))
            except (ValueError, ValidationError):  # JSONDecodeError is a ValueError
                command = None
        if command is None:  # the application answers (422 naming the field)
            await self.app(scope, replay, send)
            return
        try:
            move = await move_joint(controller, name, command.position_rad, command.duration_s,
                                    command.speed_rad_s)
        except Exception as err:  # noqa: BLE001 - answered as the application would
            await self._refused(owner, err, scope, replay, send)
            return
        accepted = MotionAccepted(name=name, start_rad=move.start_rad,
                                  target_rad=move.target_rad, duration_s=move.duration_s,
                                  speed_rad_s=move.speed_rad_s)
        await _answer(send, 202, accepted.model_dump_json().encode())

    @staticmethod
    async def _refused(owner: Any, err: Exception, scope: Scope, receive: Receive,
                       send: Send) -> None:
        """Answer ``err`` with the application's handler for it, or raise it."""
        handlers = getattr(owner, "exception_handlers", {})
        for kind in type(err).__mro__:
            handler = handlers.get(kind)
            if handler is not None:
                response = await handler(Request(scope, receive), err)
                await response(scope, receive, send)
                return
        raise err
