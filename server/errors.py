"""Errors the API turns into 4xx/5xx answers, and the handlers that do it.

Every error body is a :class:`protocol.messages.ErrorBody`: ``message`` ("field: reason") and
``detail``, a list of ``{"field", "reason"}``. Field paths are written the way a client would
write them in its own code: ``points[3].t_s``, ``joints_rad.elbow``.

This module is the one place where a refusal becomes an answer: :data:`DOMAIN_ANSWERS` maps
each domain exception of :mod:`server.control.errors` to its HTTP status and to the hint that
names the route clearing it; :func:`answer_for` applies it (the HTTP handlers and the
trajectory stream's error frames both use it).
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from protocol.errors import KinematicsError
from protocol.messages import API_PREFIX, ErrorBody, ErrorItem
from server.backends.interface import BackendError, JointFault
from server.control import errors as domain

log = logging.getLogger("avatar")


class ApiError(Exception):
    """An answer other than success: the status, the field and the reason."""

    status = 400

    def __init__(self, field: str, reason: str) -> None:
        self.field = field
        self.reason = reason
        super().__init__(f"{field}: {reason}")


class FieldError(ApiError):
    """Input that is well formed but cannot be executed (a time not increasing, a speed beyond
    its limit): 422."""

    status = 422


class NotFound(ApiError):
    status = 404


class Conflict(ApiError):
    """The request is valid but the robot's state forbids it now (emergency stop engaged, a
    trajectory already running, torque off): 409."""

    status = 409


class Unavailable(ApiError):
    """The hardware cannot do it (a faulted joint, no scene in robot mode): 503."""

    status = 503


# domain exception -> (status, hint or None); the hint is formatted with the exception's
# attributes and follows the reason after a colon
DOMAIN_ANSWERS: dict[type[domain.ControlError], tuple[int, str | None]] = {
    domain.LoopStopped: (503, None),
    domain.EmergencyStopEngaged: (409, f"DELETE {API_PREFIX}/stop releases it"),
    domain.TrajectoryRunning: (409, f"wait for it or DELETE {API_PREFIX}/arm/trajectories/"
                               "{traj_id}"),
    domain.TorqueOff: (409, f"PUT {API_PREFIX}/joints/{{joint}}/torque "
                       '{{"enabled": true}} first'),
    domain.UnknownTrajectory: (404, None),
    domain.TrajectoryOver: (409, None),
    domain.NoScene: (503, None),
    domain.SceneNotLoaded: (409, f"PUT {API_PREFIX}/scene first"),
    domain.SceneInUse: (409, "wait for it or abort it first"),
    domain.SceneIsTheOpponent: (409, f"DELETE {API_PREFIX}/scene before posting tracked poses"),
    domain.ObservationOutOfOrder: (422, f"DELETE {API_PREFIX}/opponent starts a new bout"),
    domain.NotAPuppet: (409, f"PUT {API_PREFIX}/scene?puppet=true first"),
    domain.PuppetPoseRefused: (422, None),
    domain.NoBase: (409, "add a [base] table (see config/virtual.toml)"),
    domain.BaseFault: (503, None),
    domain.StreamOver: (409, None),
    domain.RenderRefused: (429, None),
    domain.RenderTooLarge: (422, None),
}


def answer_for(exc: BaseException) -> tuple[int, ErrorItem] | None:
    """The status and the error item for a refusal (a domain exception, an :class:`ApiError`,
    a kinematics error, a joint fault, a backend error); None for anything else (a bug)."""
    if isinstance(exc, domain.ControlError):
        for kind in type(exc).__mro__:
            if kind in DOMAIN_ANSWERS:
                status, hint = DOMAIN_ANSWERS[kind]
                break
        else:  # pragma: no cover - every domain exception is in the table (tested)
            status, hint = 409, None
        reason = exc.reason if hint is None else f"{exc.reason}: {hint.format(**vars(exc))}"
        return status, ErrorItem(field=exc.field, reason=reason)
    if isinstance(exc, ApiError):
        return exc.status, ErrorItem(field=exc.field, reason=exc.reason)
    if isinstance(exc, KinematicsError):
        return 422, ErrorItem(field=exc.field, reason=exc.reason)
    if isinstance(exc, JointFault):
        return 503, ErrorItem(field=exc.joint, reason=f"joint fault: {exc.reason}")
    if isinstance(exc, BackendError):
        return 503, ErrorItem(field="backend", reason=str(exc))
    return None


def field_path(loc: Sequence[str | int]) -> str:
    """``("body", "points", 3, "t_s")`` → ``"points[3].t_s"``; the request part is dropped."""
    parts = list(loc)
    if parts and parts[0] in ("body", "query", "path", "header"):
        parts = parts[1:]
    out = ""
    for p in parts:
        if isinstance(p, int):
            out += f"[{p}]"
        else:
            out += ("." if out else "") + str(p)
    return out or "body"


def _reason(err: dict[str, Any]) -> str:
    msg = str(err.get("msg", "invalid")).removeprefix("Value error, ")
    kind = err.get("type")
    if kind == "missing":
        return "missing required field"
    if kind == "extra_forbidden":
        return "unknown field (check its spelling)"
    if kind == "finite_number":
        return f"must be a finite number, got {err.get('input')!r}"
    if kind not in ("value_error", "json_invalid") and "input" in err:
        shown = repr(err["input"])
        if len(shown) <= 60:
            msg += f" (got {shown})"
    return msg


def validation_items(errors: Sequence[Any]) -> list[ErrorItem]:
    items = []
    for e in errors:
        if e.get("type") == "json_invalid":
            # loc is ("body", character offset)
            where = e.get("loc", ())[-1:]
            at = f" at character {where[0]}" if where and isinstance(where[0], int) else ""
            cause = (e.get("ctx") or {}).get("error", "")
            items.append(ErrorItem(field="body", reason=f"not valid JSON{at}"
                                   + (f": {cause}" if cause else "")))
        else:
            items.append(ErrorItem(field=field_path(e.get("loc", ())), reason=_reason(e)))
    return items


def error_body(items: list[ErrorItem]) -> dict[str, Any]:
    first = items[0] if items else ErrorItem(field="body", reason="invalid request")
    return ErrorBody(message=f"{first.field}: {first.reason}", detail=items).model_dump()


def _answer(status: int, items: list[ErrorItem]) -> JSONResponse:
    return JSONResponse(error_body(items), status_code=status)


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _answer(422, validation_items(exc.errors()))

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        # starlette's own refusals (an unknown path, a method not allowed, a body that is not
        # even text) in the one error shape; a body FastAPI could not parse is bad input: 422
        if exc.status_code == 400:
            return _answer(422, [ErrorItem(field="body", reason=f"not valid JSON ({exc.detail})")])
        answer = _answer(exc.status_code, [ErrorItem(field="request", reason=str(exc.detail))])
        for name, value in (exc.headers or {}).items():
            answer.headers[name] = value
        return answer

    async def _refusal(request: Request, exc: Exception) -> JSONResponse:
        found = answer_for(exc)
        assert found is not None  # registered only for the kinds answer_for knows
        return _answer(found[0], [found[1]])

    for kind in (domain.ControlError, ApiError, KinematicsError, BackendError):
        app.add_exception_handler(kind, _refusal)
