"""``brain``: the command line of the cognitive client."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

from brain.cli_strategy import cmd_memory, cmd_run, cmd_strategy
from brain.client import AvatarError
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
    out: dict[str, Any] = {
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
    from pathlib import Path

    from brain.scene import draw_scene_figures
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    out = draw_scene_figures(scenario, Path(args.out), r=args.r, k=args.k, times=args.times,
                             parry_time=args.parry_time)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for p in out["files"]:
        print(p)
    print(f"lattice r = {out['r']}, K = {out['k']}: {out['feasible']} feasible cells; "
          f"labels_at {out['labels_ms_per_time']:.1f} ms per time (with drawing), "
          f"occupancy {out['occupancy_s']:.2f} s, {out['intervals']} intervals")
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
    from brain.planning.context import make_lattice
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    limb = scenario.limb_model()
    lattice = make_lattice(scenario, args.r, args.k)
    r, k = lattice.r, lattice.k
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


# --------------------------------------------------------------------------- the parser


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("fencing-avatar")
    except PackageNotFoundError:  # pragma: no cover - run from a checkout not installed
        return "unknown"


def _add_lattice_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--r", type=int, help="lattice radius r, 4 to 128 (default: the scenario's)")
    p.add_argument("--k", type=int, help="wrist divisions K, 4 to 128 (default: the "
                   "scenario's)")


def _add_solver_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--solver", choices=("fast", "wave"), default="fast",
                   help="fast: group marching (default); wave: the network of eq 15 (slow)")


def _add_occupancy_option(p: argparse.ArgumentParser) -> None:
    p.add_argument("--occupancy", choices=("swept", "instant"), default=None,
                   help="how the maps test the scene: swept (the default with the fast "
                   "solver: each cell over the time the front crosses it, the attack and "
                   "defence cells refined, speed refusals outside the riposte budget, "
                   "parries deep within 40 ms of their touch, the second-order update, "
                   "brain.planning.OFFLINE_MAPS) or instant (each cell at its arrival, on its "
                   "hull, first order; faster, may tunnel where an object outruns the wave; "
                   "the network's only test; docs/occupancy.md)")
    p.add_argument("--order", type=int, choices=(1, 2), default=None,
                   help="the fast solver's upwind update in every map: 2 (the default with "
                   "--occupancy swept: detours around objects as long as they are) or 1 "
                   "(instant's: ~30-45%% faster per march, detours ~3%% too long; "
                   "docs/solvers.md)")


def _add_strategy_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--motivation", help="weights of eq 25, e.g. imm=1,let=0,ver=1")
    g.add_argument("--preset", choices=("opening", "closing", "safe"), default="opening",
                   help="a named motivation (default: opening, imminence and versatility)")
    p.add_argument("--require", metavar="ATTRS",
                   help="choose among the parries whose semantic attributes include these "
                   "letters (I, L, V; e.g. IL); --steps 2 only")
    p.add_argument("--steps", type=int, default=2,
                   help="motifs per chain, 1 to 4 (1: a direct attack; 2, the default: parry, "
                   "riposte; 3 and 4: more parries of renewed attacks, by beam search)")
    p.add_argument("--beam", type=int, default=4,
                   help="beam width for --steps 3 and 4: chains kept per length and defence "
                   "pieces extended per chain (default 4)")
    p.add_argument("--sample", type=int, help="evaluate only N cells of D1 (default: all)")
    p.add_argument("--whole-chain", action="store_true",
                   help="imminence from the whole chain's time, not the riposte's alone")
    p.add_argument("--threshold", type=float, default=0.3,
                   help="attribute threshold of the semantic labels (default 0.3)")
    _add_solver_option(p)
    _add_occupancy_option(p)
    _add_lattice_options(p)


def _common() -> argparse.ArgumentParser:
    """Options every command takes (after its name, too)."""
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("-v", "--verbose", action="count", default=argparse.SUPPRESS,
                        help="log what the library does (-vv: in detail)")
    return common


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="brain", description=__doc__)
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    parser.add_argument("-v", "--verbose", action="count", default=0,
                        help="log what the library does (-vv: in detail)")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    common = [_common()]

    p = sub.add_parser("limb", parents=common,
                       help="the limb model: forward or inverse kinematics (eq 16)")
    p.add_argument("--settings", help="settings file (default: $AVATAR_SETTINGS, "
                   "then the packaged config/virtual.toml)")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--joints", nargs=3, type=float, metavar=("PHI", "THETA", "ALPHA"),
                   help="joint angles, rad: forward kinematics")
    g.add_argument("--hand", nargs=2, type=float, metavar=("X1", "X2"),
                   help="hand position, m: inverse kinematics (with --alpha)")
    p.add_argument("--alpha", type=float, default=0.0, help="wrist angle with --hand, rad")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_limb)

    p = sub.add_parser("scene", parents=common, help="draw a scenario in the workspace and its "
                       "occupancy in hand-space (PNG)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    p.add_argument("--out", required=True, help="output directory for the PNG files")
    p.add_argument("--times", nargs="+", type=float, metavar="T",
                   help="times to draw, s (default: 5 from 0 to the horizon)")
    _add_lattice_options(p)
    p.add_argument("--parry-time", type=float, default=None,
                   help="draw the scene after a parry at this time, s")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_scene)

    p = sub.add_parser("gcm", parents=common,
                       help="the generalized cognitive map of a scenario (eqs 15, 17-19)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    _add_solver_option(p)
    _add_lattice_options(p)
    p.add_argument("--save", metavar="MAP.npz", help="write the map (SPEC section 7 format)")
    p.add_argument("--plot", metavar="DIR", help="write Figure 3B/3C/3D-like PNGs to DIR")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_gcm)

    p = sub.add_parser("strategy", parents=common,
                       help="the two-step parry-riposte over D1 (eqs 20-25)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    _add_strategy_options(p)
    p.add_argument("--settings", help="settings whose joint speed limits the chain must keep "
                   "(default: $AVATAR_SETTINGS, then the packaged config/virtual.toml)")
    p.add_argument("--out", help="write Figure 5A/5C/5D-like PNGs and the chain's GIF here")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=cmd_strategy)

    p = sub.add_parser("run", parents=common, help="plan the parry-riposte and execute it on "
                       "the Avatar (the scenario's footwork on its base)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    p.add_argument("--avatar", required=True, help="the Avatar's URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="bearer token, when the Avatar asks for one")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the Avatar")
    p.add_argument("--out", help="write the figures, the GIF and outcome.json here")
    p.add_argument("--camera", action="store_true", help="grab the Avatar's camera "
                   "(/v1/render.png) at the planned parry and hit and write run-camera.png "
                   "beside the planned poses (needs --out; virtual mode only)")
    p.add_argument("--json", action="store_true", help="print the strategy and the outcome "
                   "as JSON")
    _add_strategy_options(p)
    p.set_defaults(func=cmd_run)
    __import__("brain.fence").fence.add_parser(sub)  # brain fence (brain/fence.py)

    p = sub.add_parser("memory", parents=common,
                       help="semantic memory: learn situations, recall chains")
    msub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    m = msub.add_parser("learn", parents=common,
                        help="learn scenarios: motifs, attributes, best chains")
    m.add_argument("scenarios", nargs="+", help="scenario files")
    m.add_argument("--sample", type=int, help="evaluate only N cells of D1 (default: all)")
    _add_solver_option(m)
    _add_occupancy_option(m)
    _add_lattice_options(m)
    r = msub.add_parser("recall", parents=common, help="the best chain with given "
                        "attributes, for a learned situation or by similarity for a new one")
    f = msub.add_parser("learn-family", parents=common,
                        help="learn N situations of a family (config/families/), on all "
                        "cores or a Ray cluster")
    f.add_argument("family", help="family file (YAML), e.g. config/families/arcs-and-thrusts.yaml")
    f.add_argument("--n", type=int, required=True, help="situations 0 … N−1 of the family")
    f.add_argument("--workers", type=int, help="processes (default: every core)")
    f.add_argument("--ray", metavar="ADDRESS", help="plan on the Ray cluster at ADDRESS "
                   "(e.g. ray://head:10001, or auto); needs the ray package")
    f.add_argument("--resume", action="store_true", help="skip the situations the memory "
                   "already holds (after a learner was stopped)")
    f.add_argument("--sample", type=int, help="evaluate only N cells of D1 (default: all)")
    f.add_argument("--live", action="store_true", help="learn each situation as the live "
                   "bout sees it (planned from the prediction at its detection, t = 0 at "
                   "the decision's deadline), for brain fence --memory")
    f.add_argument("--budget-s", type=float, default=0.25, help="with --live: the decision "
                   "budget the situations are learned for (brain fence --budget-s; default "
                   "0.25 s)")
    r.add_argument("situation", nargs="?", help="a learned situation's name, or its scenario "
                   "file (an exact recall)")
    r.add_argument("--situation", dest="similar", metavar="SCENARIO|RECORDING", help="a new "
                   "situation: its scenario file, or a recorded motion of the opponent (.jsonl,"
                   " one observation per line as a tracker posts them to /v1/opponent: what brain "
                   "fence --memory would recall at its detection, from live situations): "
                   "recall by similarity from the nearest learned ones, verified on it")
    r.add_argument("--own", metavar="SCENARIO", help="with a recording: the brain's own "
                   "scenario (limb, speeds, lattice, start, prior reaction to a parry; default "
                   "the packaged parry-riposte.yaml)")
    r.add_argument("--budget-s", type=float, default=0.25, help="with a recording: the "
                   "decision budget, as brain fence --budget-s; the live situations learned "
                   "for it are recalled (default 0.25 s)")
    r.add_argument("--nearest", type=int, default=8, help="with --situation: how many of the "
                   "nearest learned situations to try (default 8)")
    r.add_argument("--attributes", required=True, help="letters among I, L, V, e.g. IV")
    r.add_argument("--out", help="write the recalled joint trajectory here (JSON shaped like "
                   "ROS trajectory_msgs/JointTrajectory)")
    for q in (m, r, f):
        q.add_argument("--db", help="database file (default: memory.db_path of the settings)")
        q.add_argument("--settings", help="settings file (default: $AVATAR_SETTINGS, then "
                       "the packaged config/virtual.toml)")
        q.add_argument("--json", action="store_true", help="print JSON")
        q.set_defaults(func=cmd_memory)
    from brain import figures  # the paper's Figures 3, 5 and 6A (brain/figures.py)

    figures.add_arguments(sub.add_parser("figures", parents=common, help="regenerate the "
                                         "paper's Figures 3, 5 and 6A with the network"))
    return parser


def _logging(verbose: int) -> None:
    level = logging.WARNING if verbose <= 0 else logging.INFO if verbose == 1 else logging.DEBUG
    logging.basicConfig(level=level, stream=sys.stderr,
                        format="brain: %(levelname)s %(name)s: %(message)s")


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    _logging(getattr(args, "verbose", 0))
    try:
        return int(args.func(args))
    except (SettingsError, KinematicsError, ValueError) as err:
        print(f"brain: error: {err}", file=sys.stderr)
        return 2
    except AvatarError as err:
        print(f"brain: error: {err}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
