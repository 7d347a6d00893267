"""``brain``: the command line of the cognitive client."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from typing import Any

import numpy as np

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


# --------------------------------------------------------------------------- strategies


def _lattice_for(args: argparse.Namespace, scenario: Any) -> Any:
    from brain.lattice import Lattice

    r = getattr(args, "r", None) or scenario.lattice.r
    k = getattr(args, "k", None) or scenario.lattice.k
    return Lattice(scenario.limb_model(), r, k)


def _progress_bar(total_hint: str) -> Any:
    """A tqdm bar on stderr for the second-order maps (silent when stderr is not a tty)."""
    from tqdm import tqdm

    bar: dict[str, Any] = {}

    def update(done: int, total: int) -> None:
        if "bar" not in bar:
            bar["bar"] = tqdm(total=total, desc=total_hint, unit="map", file=sys.stderr,
                              disable=not sys.stderr.isatty(), leave=False)
        bar["bar"].update(1)
        if done == total:
            bar["bar"].close()

    return update


def _plan(args: argparse.Namespace, scenario: Any,
          joint_speed_limits: tuple[float, float, float] | None) -> Any:
    """The two-step strategy over D1 (``--steps 2``, a ParryRiposte), or a chain of another
    length by beam search (a ChainPlan)."""
    from brain.chains import MAX_STEPS, beam_chains
    from brain.fitness import PRESETS, parse_motivation
    from brain.strategy import parry_riposte

    if not 1 <= args.steps <= MAX_STEPS:
        raise ValueError(f"--steps: {args.steps}: a chain has 1 to {MAX_STEPS} motifs "
                         "(parries, then an attack)")
    if args.beam < 1:
        raise ValueError(f"--beam: {args.beam}: keep at least one prefix")
    motivation = parse_motivation(args.motivation) if args.motivation else PRESETS[args.preset]
    common = dict(lattice=_lattice_for(args, scenario), motivation=motivation,
                  sample=args.sample, whole_chain=args.whole_chain, threshold=args.threshold,
                  joint_speed_limits=joint_speed_limits,
                  progress=_progress_bar("second-order maps"))
    if args.steps == 2:
        return parry_riposte(scenario, **common)  # type: ignore[arg-type]
    return beam_chains(scenario, args.steps, beam=args.beam, **common)  # type: ignore[arg-type]


def _settings_speeds(path: str | None) -> tuple[float, float, float]:
    settings = load_settings(resolve_settings_path(path))
    sh, el, wr = (j.max_speed_rad_s for _, j in settings.joints.items())
    return (sh, el, wr)


def _strategy_summary(result: Any) -> dict[str, Any]:
    from brain.chains import ChainPlan
    from brain.strategy import features_at_maximum

    plan = result if isinstance(result, ChainPlan) else None
    d1 = plan.first if plan is not None else result
    summary: dict[str, Any] = {
        "scenario": result.scenario.name,
        "lattice": {"r": result.lattice.r, "K": result.lattice.k},
        "steps": plan.steps if plan is not None else 2,
        "chain": result.chosen(),
        "rejected": result.rejected,
        "timings_s": result.timings,
    }
    summary["motivation"] = summary["chain"].get("motivation")
    if plan is not None:
        summary["beam"] = {"width": plan.beam, "prefixes": len(plan.prefixes),
                           "maps": plan.maps}
    if d1 is not None:
        counts: dict[str, int] = {}
        for a in d1.attributes:
            counts[a or "-"] = counts.get(a or "-", 0) + 1
        summary.update({
            "d1": int(len(d1.d1)),
            "d1_with_ripostes": int((d1.features.n_attacks > 0).sum()),
            "a2_max": int(d1.features.n_attacks.max()) if len(d1.d1) else 0,
            "attributes": counts,
            "maxima": {k: list(v) for k, v in features_at_maximum(d1).items()}
            if len(d1.d1) else {},
            "reaction_occupancies": d1.reaction_occupancies,
            "per_second_map_s": d1.timings.get("per_second_map_s"),
        })
    return summary


def _write_strategy_figures(result: Any, out: str) -> list[str]:
    from pathlib import Path

    from brain.chains import ChainPlan
    from brain.plots import (
        chain_animation,
        fitness_figure,
        semantic_figure,
        strategy_maps_figure,
    )

    d = Path(out)
    d1 = result.first if isinstance(result, ChainPlan) else result
    paths = [] if d1 is None else [strategy_maps_figure(d1, d / "strategy-maps.png"),
                                   fitness_figure(d1, d / "strategy-fitness.png"),
                                   semantic_figure(d1, d / "strategy-semantics.png")]
    if result.trajectory is not None:
        paths.append(chain_animation(result.scenario, result.lattice.limb, result.trajectory,
                                     result.trajectory.parry_times_s, d / "chain.gif"))
        (d / "chain.json").write_text(json.dumps(result.trajectory.to_json()))
        paths.append(d / "chain.json")
    return [str(p) for p in paths]


def _print_chain(summary: dict[str, Any]) -> None:
    chain = summary["chain"]
    t = summary["timings_s"]
    if "d1" in summary:
        print(f"scenario   {summary['scenario']}: |D1| = {summary['d1']} parries, "
              f"{summary['d1_with_ripostes']} with a riposte (|A2| up to {summary['a2_max']})")
        print(f"time       {t['total_s']:.1f} s in all; {summary['per_second_map_s'] * 1e3:.1f} "
              f"ms per second-order map; {summary['reaction_occupancies']} reaction "
              "occupancies")
        print("attributes " + ", ".join(f"{k}: {v}"
                                        for k, v in sorted(summary["attributes"].items())))
        print("maxima     " + ", ".join(f"{k} at {tuple(v)}"
                                        for k, v in summary["maxima"].items()))
    else:
        print(f"scenario   {summary['scenario']}: a direct attack from the first map; "
              f"{t['total_s']:.1f} s in all")
    if "beam" in summary:
        b = summary["beam"]
        print(f"beam       width {b['width']}: {b['prefixes']} chains of {summary['steps']} "
              f"motifs evaluated, {b['maps']} more maps")
    if not chain["motifs"]:
        print(f"chain      none: no chain of {summary['steps']} motifs can be executed")
        for why in summary["rejected"][:5]:
            print(f"           rejected {why}")
        return
    n_d = 0
    for m in chain["motifs"]:
        head = "chain     " if m is chain["motifs"][0] else "          "
        if m["kind"] == "defence":
            n_d += 1
            feats = (f"; I {m['imminence']:.2f}, L {m['lethality']:.2f}, V "
                     f"{m['versatility']:.2f}: {m['attributes'] or '-'}"
                     if "imminence" in m else "")
            print(f"{head} d{n_d} {tuple(m['cell'])} at {m['time_s']:.3f} s (contact "
                  f"{m['contact_s']:.3f} s{feats})")
        else:
            print(f"{head} a{n_d + 1} {tuple(m['cell'])} at {m['time_s']:.3f} s (contact "
                  f"{m['contact_s']:.3f} s; {'riposte' if n_d else 'attack'} "
                  f"{m['riposte_time_s']:.3f} s, lethality {m['lethality']:.2f})")
    print(f"fitness    F = {chain['fitness']:.3f} (eq 25)")


def _cmd_strategy(args: argparse.Namespace) -> int:
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    result = _plan(args, scenario, _settings_speeds(args.settings))
    summary = _strategy_summary(result)
    if args.out:
        summary["files"] = _write_strategy_figures(result, args.out)
    if args.json:
        print(json.dumps(summary, indent=2, default=float))
    else:
        _print_chain(summary)
        for f in summary.get("files", []):
            print(f"wrote      {f}")
    return 0 if result.trajectory is not None else 1


def _cmd_run(args: argparse.Namespace) -> int:
    from brain.client import AvatarClient
    from brain.run import check_footwork, check_limb, execute
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    with AvatarClient(args.avatar, token=args.token) as client:
        health = client.wait_healthy(timeout_s=args.wait)
        print(f"avatar     {args.avatar}: mode {health.mode}, status {health.status}")
        check_limb(scenario, client)
        check_footwork(scenario, client.base())  # before the planning: it takes a while
        robot = client.robot()
        speeds = tuple(j.max_speed_rad_s for j in robot.joints)
        result = _plan(args, scenario, (speeds[0], speeds[1], speeds[2]))
        summary = _strategy_summary(result)
        _print_chain(summary)
        if result.trajectory is None:
            print("outcome: nothing to execute", file=sys.stderr)
            return 1
        outcome = execute(client, scenario, result.trajectory)
    for line in outcome.lines():
        print(line)
    if args.out:
        from pathlib import Path

        files = _write_strategy_figures(result, args.out)
        (Path(args.out) / "outcome.json").write_text(json.dumps(
            {"strategy": summary, "outcome": outcome.as_dict()}, indent=2, default=float))
        files.append(str(Path(args.out) / "outcome.json"))
        for f in files:
            print(f"wrote      {f}")
    return 0 if outcome.ok else 1


def _cmd_memory(args: argparse.Namespace) -> int:
    from pathlib import Path

    from brain.fitness import Motivation
    from brain.memory import (
        ChainRecord,
        MapRecord,
        MotifRecord,
        SemanticMemory,
        SituationRecord,
        canonical_attributes,
    )
    from brain.strategy import parry_riposte, rechoose
    from protocol.scenario import load_scenario

    db = args.db or load_settings(resolve_settings_path(args.settings)).memory.db_path
    if args.action == "learn":
        limits = _settings_speeds(args.settings)
        with SemanticMemory(db) as mem:
            for path in args.scenarios:
                scenario = load_scenario(path)
                best_by: dict[str, ChainRecord] = {}
                records: list[MotifRecord] = []
                maps: list[MapRecord] = []
                first = parry_riposte(scenario, lattice=_lattice_for(args, scenario),
                                      sample=args.sample, joint_speed_limits=limits,
                                      progress=_progress_bar("second-order maps"))
                for combo in ("I", "L", "V", "IL", "IV", "LV", "ILV"):
                    # the chain for a query: its attributes weighted 1, the others 0
                    w = Motivation(*(1.0 if c in combo else 0.0 for c in "ILV"))
                    res = rechoose(first, w, require=combo)
                    if not records:
                        maps.append(MapRecord("M1", res.m1.start, 0.0, res.m1.summary()))
                        for i, cell in enumerate(res.d1):
                            records.append(MotifRecord(
                                "defence", (int(cell[0]), int(cell[1]), int(cell[2])),
                                float(res.parry_times[i]), float(res.features.imminence[i]),
                                float(res.features.lethality[i]),
                                float(res.features.versatility[i]), res.attributes[i],
                                int(res.features.n_attacks[i])))
                    if res.trajectory is not None:
                        chosen = res.chosen()
                        best_by[combo] = ChainRecord(combo, float(chosen["fitness"]),
                                                     list(chosen["motifs"]),  # type: ignore
                                                     res.trajectory.to_json())
                sid = mem.learn(SituationRecord(
                    name=scenario.name, scenario=scenario.model_dump(mode="json"), maps=maps,
                    motifs=records, chains=list(best_by.values())))
                print(f"learned    {scenario.name} (id {sid}): {len(records)} motifs, chains for "
                      f"{', '.join(best_by) or 'no attribute'} in {db}")
        return 0
    wanted = canonical_attributes(args.attributes)
    situation: str | dict[str, Any] = args.situation
    if Path(args.situation).exists():
        situation = load_scenario(args.situation).model_dump(mode="json")
    with SemanticMemory(db) as mem:
        try:
            got = mem.recall(situation, wanted)
        except LookupError as err:
            print(f"brain: {err}", file=sys.stderr)
            return 1
    print(f"recalled   {got.situation}: chain for {got.attributes}, fitness {got.fitness:.3f}")
    for m in got.motifs:
        print(f"           {m['kind']} at {tuple(m['cell'])}, t = {m['time_s']:.3f} s")
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(json.dumps(got.trajectory))
        print(f"wrote      {args.out} (the joint trajectory, ready to execute)")
    return 0


def _add_strategy_options(p: argparse.ArgumentParser) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--motivation", help="weights of eq 25, e.g. imm=1,let=0,ver=1")
    g.add_argument("--preset", choices=("opening", "closing", "safe"), default="opening",
                   help="a named motivation (default: opening, imminence and versatility)")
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
    p.add_argument("--r", type=int, help="lattice radius r (default: the scenario's)")
    p.add_argument("--k", type=int, help="wrist divisions K (default: the scenario's)")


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

    p = sub.add_parser("strategy", help="the two-step parry-riposte over D1 (eqs 20-25)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    _add_strategy_options(p)
    p.add_argument("--settings", help="settings whose joint speed limits the chain must keep "
                   "(default: $AVATAR_SETTINGS, then config/virtual.toml)")
    p.add_argument("--out", help="write Figure 5A/5C/5D-like PNGs and the chain's GIF here")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=_cmd_strategy)

    p = sub.add_parser("run", help="plan the parry-riposte and execute it on the Avatar (the "
                       "scenario's footwork on its base)")
    p.add_argument("scenario", help="scenario file (YAML or JSON)")
    p.add_argument("--avatar", required=True, help="the Avatar's URL, e.g. http://127.0.0.1:8000")
    p.add_argument("--token", help="bearer token, when the Avatar asks for one")
    p.add_argument("--wait", type=float, default=30.0, help="seconds to wait for the Avatar")
    p.add_argument("--out", help="write the figures, the GIF and outcome.json here")
    _add_strategy_options(p)
    p.set_defaults(func=_cmd_run)
    __import__("brain.fence").fence.add_parser(sub)  # brain fence (brain/fence.py)

    p = sub.add_parser("memory", help="semantic memory: learn situations, recall chains")
    msub = p.add_subparsers(dest="action", required=True, metavar="ACTION")
    m = msub.add_parser("learn", help="learn scenarios: motifs, attributes, best chains")
    m.add_argument("scenarios", nargs="+", help="scenario files")
    m.add_argument("--sample", type=int, help="evaluate only N cells of D1 (default: all)")
    m.add_argument("--r", type=int)
    m.add_argument("--k", type=int)
    for q in (m, msub.add_parser("recall", help="the best chain with given attributes")):
        q.add_argument("--db", help="database file (default: memory.db_path of the settings)")
        q.add_argument("--settings", help="settings file (default: config/virtual.toml)")
        q.set_defaults(func=_cmd_memory)
    r = msub.choices["recall"]
    r.add_argument("situation", help="a learned situation's name, or its scenario file")
    r.add_argument("--attributes", required=True, help="letters among I, L, V, e.g. IV")
    r.add_argument("--out", help="write the recalled joint trajectory (JSON) here")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
