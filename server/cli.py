"""``avatar-server``: run the Avatar with a settings file."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from protocol.errors import SettingsError
from protocol.settings import load_settings, resolve_settings_path


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="avatar-server", description=__doc__)
    parser.add_argument("--settings", help="settings file (default: $AVATAR_SETTINGS, then "
                        "config/virtual.toml)")
    parser.add_argument("--host", help="interface to listen on (default: from the settings)")
    parser.add_argument("--port", type=int, help="TCP port (default: from the settings)")
    parser.add_argument("--check", action="store_true",
                        help="validate the settings, print a summary and exit")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    path = resolve_settings_path(args.settings)
    try:
        settings = load_settings(path)
    except SettingsError as err:
        print(f"avatar-server: error: {err}", file=sys.stderr)
        return 2
    limb = settings.limb_model()
    print(f"avatar-server: settings {path}: mode {settings.avatar.mode}, limb "
          f"{limb.upper_arm}/{limb.forearm}/{limb.foil} m")
    if args.check:
        return 0
    print("avatar-server: error: the HTTP server is not built yet; only --check works",
          file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main())
