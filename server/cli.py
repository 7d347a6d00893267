"""``avatar-server``: run the Avatar (REST and WebSocket API, SPEC section 10).

    avatar-server [--settings FILE] [--host H] [--port P] [--allowed-host NAME] [--check]

The settings come from ``--settings``, else ``$AVATAR_SETTINGS``, else ``config/virtual.toml``.
A bad settings file prints one message and exits with status 2; so does robot mode when the
servo bus cannot be opened or a configured servo does not answer its ping (the message lists
the missing ids).
"""

from __future__ import annotations

import argparse
import ipaddress
import logging
import os
import signal
import sys
from collections.abc import Sequence

from protocol.errors import SettingsError
from protocol.settings import Settings, load_settings, resolve_settings_path

SWITCH_INTERVAL_S = 0.0005


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="avatar-server", description=__doc__.split("\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--settings", help="settings file (default: $AVATAR_SETTINGS, then "
                        "config/virtual.toml)")
    parser.add_argument("--host", help="interface to listen on (default: server.host of the "
                        "settings)")
    parser.add_argument("--port", type=int, help="TCP port (default: server.port of the "
                        "settings)")
    parser.add_argument("--allowed-host", action="append", default=[], metavar="NAME",
                        help="a name requests may give as their Host besides the listening "
                        "address (repeatable; added to server.allowed_hosts), e.g. a compose "
                        "service's name")
    parser.add_argument("--check", action="store_true",
                        help="validate the settings, print a summary and exit")
    parser.add_argument("--log-level", default="info",
                        choices=["critical", "error", "warning", "info", "debug"])
    return parser


def probe_bus(settings: Settings) -> str | None:
    """Open the servo bus, ping every configured id and close it again: the reason it cannot
    be used (the port, the missing ids), or None. Done before serving, so that a missing servo
    is one message rather than a failed start-up inside the web server."""
    from server.backends.dynamixel import DynamixelBus, DynamixelError

    try:
        with DynamixelBus(settings):
            return None
    except (DynamixelError, ValueError) as err:
        return str(err)


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback interface (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def probe_base(settings: Settings) -> str | None:
    """Open the Pioneer, shake hands and close it again (as :func:`probe_bus` does for the
    servos): the reason it cannot be used, or None."""
    from server.backends import BackendError
    from server.base.pioneer import PioneerDrive

    assert settings.base is not None
    try:
        PioneerDrive(settings.base).close()
        return None
    except BackendError as err:
        return str(err)


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    path = resolve_settings_path(args.settings)
    try:
        settings = load_settings(path)
    except SettingsError as err:
        print(f"avatar-server: error: {err}", file=sys.stderr)
        return 2
    limb = settings.limb_model()
    host = args.host or settings.server.host
    port = settings.server.port if args.port is None else args.port
    if not 0 <= port <= 65535:
        print(f"avatar-server: error: --port: {port} is not a TCP port (0..65535)",
              file=sys.stderr)
        return 2
    a = settings.avatar
    print(f"avatar-server: settings {path}: mode {a.mode}, limb "
          f"{limb.upper_arm}/{limb.forearm}/{limb.foil} m, control {a.control_rate_hz:g} Hz"
          f"{'' if a.realtime else ' (as fast as possible)'}, telemetry "
          f"{a.telemetry_rate_hz:g} Hz", flush=True)
    env = settings.server.token_env
    if not is_loopback(host) and not os.environ.get(env):
        print(f"avatar-server: error: --host {host} is beyond loopback: set ${env} to the "
              "bearer token that commands must present (or listen on 127.0.0.1)",
              file=sys.stderr)
        return 2
    if args.check:
        return 0
    # the app checks each request's Host against the address it really listens on
    s = settings.server
    settings = settings.model_copy(update={"server": s.model_copy(update={
        "host": host, "allowed_hosts": [*s.allowed_hosts, *args.allowed_host]})})

    import uvicorn

    from server.backends import BackendError, check_backend
    from server.main import create_app, fast_http_missing, uvicorn_options

    try:
        check_backend(settings)
    except BackendError as err:
        print(f"avatar-server: error: {err}", file=sys.stderr)
        return 2
    if settings.avatar.mode == "robot":
        problem = probe_bus(settings)
        if problem is not None:
            print(f"avatar-server: error: {problem}", file=sys.stderr)
            return 2
    if settings.base is not None and settings.base.mode == "pioneer":
        problem = probe_base(settings)
        if problem is not None:
            print(f"avatar-server: error: {problem}", file=sys.stderr)
            return 2

    # the control thread shares the GIL with the web server's: hand it over sooner than the
    # default 5 ms when the loop wakes for its tick (see the README's benchmark)
    sys.setswitchinterval(SWITCH_INTERVAL_S)
    logging.basicConfig(level=args.log_level.upper(), format="%(levelname)s %(name)s: %(message)s")
    app = create_app(settings)
    if app.state.token_required:
        print(f"avatar-server: commands need the bearer token in ${env}", flush=True)
    else:
        print(f"avatar-server: ${env} is not set: commands need no token (loopback only)",
              flush=True)
    missing = fast_http_missing()
    if missing:
        print(f"avatar-server: {' and '.join(missing)} not installed (a venv older than the "
              "dependency): serving with uvicorn's slower h11/asyncio; `make "
              ".venv/.installed-stamp` installs them", flush=True)
    print(f"avatar-server: listening on http://{host}:{port} (API under /v1, docs at /docs)",
          flush=True)
    # uvicorn shuts down on SIGINT/SIGTERM (the lifespan halts the arm and releases the bus),
    # then raises the signal again for the handler that was there before it: make that a no-op,
    # so that a stop asked for is a normal exit (status 0), not a death by signal
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: None)
    # uvicorn's access log is written at INFO: above that level no line of it is printed, but
    # each request still formatted its arguments (the client, the quoted path) for the call;
    # a few per cent of a read's cost under load (issue 17)
    access_log = logging.getLevelName(args.log_level.upper()) <= logging.INFO
    uvicorn.run(app, host=host, port=port, log_level=args.log_level, access_log=access_log,
                **uvicorn_options(settings))
    return 0


if __name__ == "__main__":
    sys.exit(main())
