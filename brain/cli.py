"""``brain``: the command line of the cognitive client."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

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


def _cmd_scene(args: argparse.Namespace) -> int:
    import time
    from pathlib import Path

    from brain import plots
    from brain.handspace import labels_at, occupancy
    from brain.lattice import ATTACK, DEFENCE, HIT, LABEL_NAMES, Lattice
    from protocol.scenario import load_scenario, scene_at

    scenario = load_scenario(args.scenario)
    limb = scenario.limb_model()
    r = args.r if args.r is not None else scenario.lattice.r
    k = args.k if args.k is not None else scenario.lattice.k
    for name, value in (("--r", r), ("--k", k)):
        if not 4 <= value <= 128:
            raise SettingsError(f"{name}: {value} must lie in 4 .. 128")
    if args.times:
        times = [float(t) for t in args.times]
    else:
        times = [float(t) for t in np.linspace(0.0, scenario.horizon_s, 5)]
    for i, t in enumerate(times):
        if not 0.0 <= t <= scenario.horizon_s:
            raise SettingsError(f"--times[{i}]: {t} s lies outside [0, {scenario.horizon_s}] s, "
                                "the scenario's horizon")
    tp = args.parry_time
    start = scenario.start
    if start.joints_rad is not None:
        q0 = np.array(start.joints_rad, dtype=float)
        hand0 = forward(limb, q0).hand
        alpha0 = float(q0[2])
    else:
        assert start.hand_m is not None and start.alpha_rad is not None
        hand0, alpha0 = np.array(start.hand_m, dtype=float), float(start.alpha_rad)
        q0 = inverse(limb, hand0, alpha0, field="start.hand_m")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    lattice = Lattice(limb, r, k)
    written = [plots.workspace_figure(limb, [scene_at(scenario, t, tp) for t in times], q0,
                                      out / "workspace.png",
                                      title=f"{scenario.name}: workspace")]
    t0 = time.perf_counter()
    for t in times:
        labels = labels_at(scenario, lattice, t, tp)
        counts = ", ".join(f"{LABEL_NAMES[lab]} {int((labels == lab).sum())}"
                           for lab in (ATTACK, DEFENCE, HIT))
        written.append(plots.handspace_figure(
            lattice, labels, out / f"handspace_t{t:.3f}.png", start=(hand0, alpha0),
            title=f"{scenario.name}: hand-space at t = {t:.3f} s (r = {r}, K = {k}; {counts})"))
    t1 = time.perf_counter()
    occ = occupancy(scenario, lattice, parry_time=tp, t_from=tp or 0.0)
    t2 = time.perf_counter()
    ever = np.zeros(lattice.size, dtype=np.uint8)
    cell = np.repeat(np.arange(lattice.size), np.diff(occ.offsets))
    for lab in (4, ATTACK, DEFENCE, HIT):  # later labels win, as the priority
        ever[cell[occ.label == lab]] = lab
    ever = ever.reshape(lattice.shape)
    ever[~lattice.feasible] = 255
    written.append(plots.handspace_figure(
        lattice, ever, out / "handspace_union.png", start=(hand0, alpha0),
        title=f"{scenario.name}: cells ever occupied up to {occ.horizon:.2f} s "
              "(highest-priority label)"))
    # the analytic extension (eqs 5–12) of one point of the scene: the blade's tip when the
    # blade is in the plane at a drawn time, else the body's upper front corner
    point, what = None, ""
    for t in times:
        blade = scene_at(scenario, t, tp).blade
        if blade is not None:
            point, what = blade[-1], f"the blade's tip at t = {t:.3f} s"
            break
    body = scene_at(scenario, times[0], tp).body
    if point is None and body is not None:
        point, what = np.array([body[0], body[3]]), "the body's upper front corner"
    if point is not None:
        written.append(plots.extension_figure(limb, point, out / "extension.png",
                                              title=f"E(x) of {what}"))
    for p in written:
        print(p)
    print(f"lattice r = {r}, K = {k}: {int(lattice.feasible.sum())} feasible cells; "
          f"labels_at {1e3 * (t1 - t0) / len(times):.1f} ms per time (with drawing), "
          f"occupancy {t2 - t1:.2f} s, {len(occ.label)} intervals")
    return 0


def _occupancy_for(scenario: Any, lattice: Any, source: str) -> Any:
    """The scenario's occupancy of the lattice (the rasterised extension of its objects)."""
    from brain.handspace import occupancy

    try:
        return occupancy(scenario, lattice)
    except ValueError as err:
        raise SettingsError(f"{source}: {err}") from None


def _cmd_gcm(args: argparse.Namespace) -> int:
    from pathlib import Path

    from brain import gcm
    from brain.lattice import Lattice
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    limb = scenario.limb_model()
    r = args.r if args.r is not None else scenario.lattice.r
    k = args.k if args.k is not None else scenario.lattice.k
    if r < 2 or k < 1:
        raise SettingsError(f"--r {r} / --k {k}: the lattice needs r ≥ 2 and K ≥ 1")
    lattice = Lattice(limb, r=r, k=k)
    occupancy = _occupancy_for(scenario, lattice, args.scenario)
    hand, alpha = gcm.scenario_start(scenario, limb)
    start = gcm.start_cell_of(lattice, hand, alpha)
    # load the compiled kernels first, so that the time printed is the map's own
    tiny = Lattice(limb, r=4, k=4)
    gcm.compute_map(tiny, gcm.empty_occupancy(tiny, 1.0), scenario.speeds,
                    gcm.start_cell_of(tiny, hand, alpha), solver=args.solver)
    result = gcm.compute_map(lattice, occupancy, scenario.speeds, start, solver=args.solver,
                             horizon=scenario.horizon_s)
    out = {"scenario": scenario.name, "file": str(args.scenario), **result.summary()}
    if args.save:
        out["saved"] = str(gcm.save_map(result, args.save))
    if args.plot:
        out["figures"] = [str(p) for p in _gcm_figures(result, scenario, occupancy,
                                                       Path(args.plot))]
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return 0
    info = result.info
    print(f"scenario   {scenario.name} ({args.scenario})")
    print(f"lattice    r = {r}, K = {k}: {lattice.size} cells, {out['cells']} feasible; "
          f"λ0 = cell {list(start)}")
    if result.solver == "wave":
        print(f"solver     wave (eq 15), {info['steps']} steps: d0 = {info['d0']:.3g}, "
              f"γ = {info['gamma']:.3g}, dt = {info['dt']}, front {info['front_speed_hand']:.4f} "
              f"cells/τ measured ({info['continuum_speed_hand']:.4f} continuum), "
              f"1 τ = {info['seconds_per_tau'] * 1000:.3f} ms")
    else:
        print("solver     fast (group marching on the metric)")
    print(f"time       {result.wall_s * 1000:.1f} ms")
    mx = out["max_arrival_s"]
    print(f"reached    {out['reached']} cells" + (f", G up to {mx:.3f} s" if mx else ""))
    n_a = sum(p.label == 1 for p in result.pieces)
    n_d = len(result.pieces) - n_a
    print(f"|A|        {out['attack']} cells in {n_a} pieces")
    print(f"|D|        {out['defence']} cells in {n_d} pieces")
    print(f"hit/block  {out['hit']} / {out['block']} cells")
    for p in result.pieces:
        print(f"  {'attack ' if p.label == 1 else 'defence'} {p.size:6d} cells  "
              f"t {p.t_min:.3f}..{p.t_max:.3f} s  hand ({p.hand_m[0]:+.3f}, {p.hand_m[1]:+.3f}) m"
              f"  α {p.alpha_rad:+.3f} rad")
    if args.save:
        print(f"saved      {out['saved']}")
    for f in out.get("figures", []):
        print(f"figure     {f}")
    return 0


def _gcm_figures(result: Any, scenario: Any, occupancy: Any, folder: Any) -> list[Any]:
    from brain import plots, trajectory

    chosen = []
    names = []
    for label, name in ((2, "defence"), (1, "attack")):
        pieces = [p for p in result.pieces if p.label == label]
        if pieces:
            best = max(pieces, key=lambda p: p.size)
            chosen.append(trajectory.extract(result, best.cell, scenario.speeds,
                                             occupancy=occupancy))
            names.append(name)
    limb = result.lattice.limb
    return [
        plots.wave_snapshots(result, occupancy, folder / "gcm-wave.png",
                             f"{scenario.name}: GCM ({result.solver} solver)"),
        plots.handspace_trajectories(result, chosen, folder / "gcm-trajectories.png",
                                     f"{scenario.name}: trajectories in the hand-space"),
        plots.workspace_unfoldings(limb, scenario, chosen, folder / "gcm-unfoldings.png", names),
    ]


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

    p = sub.add_parser("scene", help="draw a scenario in the workspace and its occupancy in "
                       "hand-space (PNG)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    p.add_argument("--out", required=True, help="output directory for the PNG files")
    p.add_argument("--times", nargs="+", type=float, metavar="T",
                   help="times to draw, s (default: 5 from 0 to the horizon)")
    p.add_argument("--r", type=int, help="lattice radius r (default: the scenario's)")
    p.add_argument("--k", type=int, help="wrist divisions K (default: the scenario's)")
    p.add_argument("--parry-time", type=float, default=None,
                   help="draw the scene after a parry at this time, s")
    p.set_defaults(func=_cmd_scene)

    p = sub.add_parser("gcm", help="the generalized cognitive map of a scenario (eqs 15, 17-19)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    p.add_argument("--solver", choices=("fast", "wave"), default="fast",
                   help="fast: group marching (default); wave: the network of eq 15")
    p.add_argument("--r", type=int, help="lattice resolution in the hand plane (default: "
                   "the scenario's)")
    p.add_argument("--k", type=int, help="lattice resolution in α (default: the scenario's)")
    p.add_argument("--save", metavar="MAP.npz", help="write the map (SPEC section 7 format)")
    p.add_argument("--plot", metavar="DIR", help="write Figure 3B/3C/3D-like PNGs to DIR")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_gcm)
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
