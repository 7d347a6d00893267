"""The OpenAPI schema as the server really answers (checked by tests/server/test_fuzz.py).

FastAPI documents its own ``HTTPValidationError`` for every 422, but the Avatar answers every
error with :class:`protocol.messages.ErrorBody` (``server/errors.py``); and the answers of the
middlewares — 413 for a body over the limit (``server/limits.py``), 401/403 for a missing or
wrong token and 403 for a foreign origin (``server/auth.py``) — are documented here too.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from protocol.messages import ErrorBody
from server.auth import OPEN_COMMANDS, OPEN_METHODS

ERROR_REF = {"$ref": "#/components/schemas/ErrorBody"}


def _error(description: str) -> dict[str, Any]:
    return {"description": description, "content": {"application/json": {"schema": ERROR_REF}}}


def install_openapi(app: FastAPI) -> None:
    def openapi() -> dict[str, Any]:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = get_openapi(title=app.title, version=app.version, summary=app.summary,
                             routes=app.routes)
        components = schema.setdefault("components", {}).setdefault("schemas", {})
        components["ErrorBody"] = ErrorBody.model_json_schema(
            ref_template="#/components/schemas/{model}")
        for name, sub in components["ErrorBody"].pop("$defs", {}).items():
            components.setdefault(name, sub)
        for path, item in schema.get("paths", {}).items():
            for method, operation in item.items():
                responses = operation.setdefault("responses", {})
                if "422" in responses:
                    responses["422"] = _error(responses["422"].get("description",
                                                                   "invalid input"))
                if "requestBody" in operation:
                    responses["413"] = _error("the body is over server.max_body_bytes")
                if method.upper() not in OPEN_METHODS:
                    responses["403"] = _error("a wrong bearer token, or a foreign Origin")
                    if (method.upper(), path) not in OPEN_COMMANDS:
                        responses["401"] = _error("no bearer token (when the server has one)")
        for unused in ("HTTPValidationError", "ValidationError"):
            components.pop(unused, None)
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]
