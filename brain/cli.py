"""``brain``: the command line of the cognitive client."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from protocol.errors import KinematicsError, SettingsError
from protocol.kinematics import JOINT_NAMES, forward, inverse
from protocol.settings import load_settings, resolve_settings_path


def _cmd_limb(args: argparse.Namespace) -> int:
    path = resolve_settings_path(args.settings)
    settings = load_settings(path)
    limb = settings.limb_model()
    if args.hand is not None:
        q = inverse(limb, np.array(args.hand), args.alpha)
    elif args.joints is not None:
        q = np.array(args.joints, dtype=float)
        from protocol.kinematics import check_joint_limits

        check_joint_limits(limb, q, field="joints")
    else:
        q = np.array(settings.home())
    pose = forward(limb, q)
    out = {
        "settings": str(path),
        "geometry_m": {"upper_arm": limb.upper_arm, "forearm": limb.forearm, "foil": limb.foil},
        "paper_units": {"rho": limb.rho, "h": limb.h},
        "hand_reach_m": [limb.reach_min, limb.reach_max],
        "joints_rad": dict(zip(JOINT_NAMES, map(float, q), strict=True)),
        "points_m": {
            name: [float(v) for v in getattr(pose, name)]
            for name in ("shoulder", "elbow", "hand", "tip")
        },
    }
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"settings   {out['settings']}")
    print(f"limb       upper arm {limb.upper_arm} m, forearm {limb.forearm} m, foil {limb.foil} m"
          f"  (rho = {limb.rho:.4g}, h = {limb.h:.4g})")
    print(f"hand reach {limb.reach_min:.4g} .. {limb.reach_max:.4g} m")
    print("joints     " + ", ".join(f"{n} {v:+.4f} rad" for n, v in out["joints_rad"].items()))
    for name, p in out["points_m"].items():
        print(f"{name:<10} ({p[0]:+.4f}, {p[1]:+.4f}) m")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brain", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("limb", help="the limb model: forward or inverse kinematics (eq 16)")
    p.add_argument("--settings", help="settings file (default: $AVATAR_SETTINGS, "
                   "then config/virtual.toml)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--joints", nargs=3, type=float, metavar=("PHI", "THETA", "ALPHA"),
                   help="joint angles, rad: forward kinematics")
    g.add_argument("--hand", nargs=2, type=float, metavar=("X1", "X2"),
                   help="hand position, m: inverse kinematics (with --alpha)")
    p.add_argument("--alpha", type=float, default=0.0, help="wrist angle with --hand, rad")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_limb)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except (SettingsError, KinematicsError) as err:
        print(f"brain: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
