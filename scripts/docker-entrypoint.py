"""The image's entry point: hands the bearer token to the Avatar or the brain without putting it
on a command line (where `ps` shows it to every user of the machine).

    python /app/docker-entrypoint.py avatar-server ARGS...   # the Avatar
    python /app/docker-entrypoint.py brain ARGS...           # the brain
    python /app/docker-entrypoint.py PROGRAM ARGS...         # anything else, as it is

The token comes from ``$AVATAR_TOKEN``, or from the file named by ``$AVATAR_TOKEN_FILE`` (a
Docker secret, e.g. /run/secrets/avatar_token; surrounding white space is dropped). The
Avatar reads it from its environment; ``brain run`` gets it as ``--token`` in this process's
own argument list, not in a new process's, so the command line stays free of it.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Sequence

TOKEN_ENV = "AVATAR_TOKEN"
TOKEN_FILE_ENV = "AVATAR_TOKEN_FILE"


class TokenError(Exception):
    """The token's file is unreadable or empty, or the two sources disagree."""


def resolve_token(env: dict[str, str]) -> str | None:
    """The token from ``env``: ``AVATAR_TOKEN``, else the contents of ``AVATAR_TOKEN_FILE``;
    None when neither is set."""
    direct = env.get(TOKEN_ENV) or None
    path = env.get(TOKEN_FILE_ENV)
    if not path:
        return direct
    try:
        with open(path, encoding="utf-8") as f:
            token = f.read().strip()
    except OSError as err:
        raise TokenError(f"${TOKEN_FILE_ENV}: cannot read {path}: {err.strerror}") from err
    if not token:
        raise TokenError(f"${TOKEN_FILE_ENV}: {path} is empty")
    if direct is not None and direct != token:
        raise TokenError(f"${TOKEN_ENV} and ${TOKEN_FILE_ENV} give different tokens")
    return token


def brain_argv(args: Sequence[str], token: str | None) -> list[str]:
    """``brain`` ARGS with ``--token`` added to ``run`` and ``fence`` (the commands that talk
    to the Avatar) when a token is known and ARGS give none."""
    out = list(args)
    given = any(a == "--token" or a.startswith("--token=") for a in out)
    if token and out[:1] in (["run"], ["fence"]) and not given:
        out.append(f"--token={token}")  # one argument: a token may begin with "-"
    return out


def main(argv: Sequence[str]) -> int:
    if not argv:
        print("docker-entrypoint: error: no command (avatar-server, brain, ...)",
              file=sys.stderr)
        return 2
    try:
        token = resolve_token(dict(os.environ))
    except TokenError as err:
        print(f"docker-entrypoint: error: {err}", file=sys.stderr)
        return 2
    program, args = argv[0], list(argv[1:])
    if program == "avatar-server":
        if token:
            os.environ[TOKEN_ENV] = token
        os.environ.pop(TOKEN_FILE_ENV, None)
        from server.cli import main as server_main
        return int(server_main(args))
    if program == "brain":
        from brain.cli import main as brain_main
        return int(brain_main(brain_argv(args, token)))
    os.execvp(program, [program, *args])
    return 127  # not reached: execvp replaces this process or raises


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
