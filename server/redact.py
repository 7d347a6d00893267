"""Credentials never reach the server's log (issue 18, item 6).

A browser can only pass the bearer token in the URL (``/?token=…`` for the page,
``/v1/ws/trajectory?token=…`` for the stream), and uvicorn's access log writes every URL in
full; a debug log of the WebSocket handshake writes its headers, ``Authorization`` included.
:func:`install` makes every log record of the process go through :func:`redact` when it is
created — whichever logger, handler or formatter prints it later (uvicorn configures its own),
so that no line can carry:

- a ``token=`` (or ``access_token=``) query parameter's value;
- the credential of an ``Authorization:`` header or of a ``Bearer``/``Basic`` scheme;
- the server's token itself, wherever it appears.

Each is replaced by ``***``.
"""

from __future__ import annotations

import logging
import re
from typing import Any

MASK = "***"

_QUERY = re.compile(r"(?i)((?:^|[?&;\s\"'])(?:access_)?token=)[^&\s\"';#]*")
_SCHEME = re.compile(r"(?i)\b(bearer|basic)(\s+|%20|\+)[^\s\"',;&]+")
_HEADER = re.compile(r"(?i)(authorization\s*[:=]\s*['\"]?)(?!bearer\b|basic\b)[^\s\"',;&]+")
_HEADER_TUPLE = re.compile(r"(?i)(b?['\"]authorization['\"],\s*b?['\"])[^'\"]*")

_secrets: list[str] = []
_installed = False


def redact(text: str) -> str:
    """``text`` with every credential replaced by ``***``."""
    for secret in _secrets:
        text = text.replace(secret, MASK)
    text = _QUERY.sub(rf"\1{MASK}", text)
    text = _SCHEME.sub(rf"\1\2{MASK}", text)
    text = _HEADER.sub(rf"\1{MASK}", text)
    return _HEADER_TUPLE.sub(rf"\1{MASK}", text)


def _clean(value: Any) -> Any:
    if isinstance(value, str):
        return redact(value)
    if isinstance(value, bytes):
        return redact(value.decode("latin-1")).encode("latin-1")
    if isinstance(value, int | float | type(None)):
        return value  # keep %d and %f working
    text = str(value)
    cleaned = redact(text)
    return value if cleaned == text else cleaned


def redact_record(record: logging.LogRecord) -> None:
    """Redact a record's message, arguments and exception text in place."""
    if isinstance(record.msg, str):
        record.msg = redact(record.msg)
    if isinstance(record.args, tuple):
        record.args = tuple(_clean(a) for a in record.args)
    elif isinstance(record.args, dict):
        record.args = {k: _clean(v) for k, v in record.args.items()}
    if record.exc_info and record.exc_info[1] is not None:
        # format the traceback now, redacted, so that no formatter prints the raw one
        record.exc_text = redact(logging.Formatter().formatException(record.exc_info))
        record.exc_info = None


def install(secret: str | None = None) -> None:
    """Redact every log record created from now on in this process; ``secret``: a token to
    mask wherever it appears (besides the patterns). Idempotent."""
    global _installed
    if secret and secret not in _secrets:
        _secrets.append(secret)
    if _installed:
        return
    _installed = True
    previous = logging.getLogRecordFactory()

    def factory(*args: Any, **kwargs: Any) -> logging.LogRecord:
        record = previous(*args, **kwargs)
        redact_record(record)
        return record

    logging.setLogRecordFactory(factory)
