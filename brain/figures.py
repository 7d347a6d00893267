"""The paper's Figures 3, 5 and 6A, regenerated with one command (``brain figures``).

* Figure 3 (emergence of the GCM): A the scene, B the network's own state u(τ) at three instants
  and the final map, C a defence and an attack trajectory in the hand-space, D both unfolded in
  the workspace. Default scenario ``around-the-blade`` (the attack must go around the
  opponent's blade, as in the paper's 3D).
* Figure 5 (semantics of parry-riposte): A M1 with D1 and A1 and the chosen parry's M2, C the
  fitness features over D1, D the semantic map (attributes I, L, V). Default scenario
  ``dangerous-ripostes`` (parries whose ripostes differ in lethality and versatility).
* Figure 6A (the chosen chain in the virtual environment): the chain chosen through the
  semantic map (``--require``, default IL: the paper's "more aggressive" riposte) at the
  moments of the parry and of the hit, and its animation (GIF). The run's figure from the
  Avatar's own camera is ``brain run --camera`` (:mod:`brain.camera`).

Every map is made by the network of eq 15 (``solver="wave"``) unless ``--solver fast``; docs
page ``docs/figures.md`` puts each figure beside the paper's caption.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from brain.planning.context import check_lattice_size
from protocol.settings import config_dir

CONFIG = config_dir() / "scenarios"  # the checkout's, or the installed package data
FIGURES = ("3", "5", "6a")
DEFAULT_REQUIRE = "IL"
"""Figure 6A's attribute query: the paper's "more aggressive" riposte, imminent and lethal."""
FIG6_MOTIVATION = "imm=1,let=1,ver=1"
"""Figure 6A's weights of eq 25: "opening" with lethality as much as imminence and
versatility. The "closing" preset (versatility 0) finds no chain on dangerous-ripostes: the
40 best parries by it all fail to execute (fast solver, r = K = 32, 16 Dec 2026)."""


def _scenario_path(name: str) -> Path:
    p = Path(name)
    if p.suffix in (".yaml", ".yml", ".json") and p.exists():
        return p
    q = CONFIG / f"{name}.yaml"
    if q.exists():
        return q
    raise ValueError(f"scenario: {name!r} is neither a file nor one of "
                     f"{', '.join(sorted(x.stem for x in CONFIG.glob('*.yaml')))}")


def figure3(scenario_name: str, out: Path, *, solver: str = "wave", r: int | None = None,
            k: int | None = None) -> dict[str, Any]:
    """Figure 3A–D on a scenario; returns the files written and the map's summary."""
    from brain import gcm, plots, trajectory
    from brain.handspace import occupancy as rasterised
    from brain.planning.context import make_lattice
    from protocol.scenario import load_scenario, scene_at

    path = _scenario_path(scenario_name)
    sc = load_scenario(path)
    limb = sc.limb_model()
    lat = make_lattice(sc, r, k)  # the one size check (4..128, memory)
    occ = rasterised(sc, lat)
    hand, alpha = gcm.scenario_start(sc, limb)
    start = gcm.start_cell_of(lat, hand, alpha)
    # the three instants of 3B: a quarter, a half and three quarters of the time the fast
    # solver's map needs to cover what it reaches (cheap, and the same for either solver)
    quick = gcm.compute_map(lat, occ, sc.speeds, start, horizon=sc.horizon_s)
    t_end = float(np.nanmax(quick.arrival)) if quick.reached.any() else sc.horizon_s
    instants = tuple(round(t_end * f, 3) for f in (0.15, 0.35, 0.6))
    m = gcm.compute_map(lat, occ, sc.speeds, start, horizon=sc.horizon_s, solver=solver,
                        snapshots_s=instants if solver == "wave" else ())
    out.mkdir(parents=True, exist_ok=True)
    files = []
    q0 = np.asarray(sc.start.joints_rad if sc.start.joints_rad is not None else
                    lat.joints[start], float)
    files.append(plots.workspace_figure(limb, [scene_at(sc, t) for t in (0.0,) + instants], q0,
                                        out / "fig3a-scene.png", title=f"Fig 3A: {sc.name}"))
    if m.states is not None:
        files.append(plots.network_states_figure(m, occ, out / "fig3b-network.png",
                                                 f"Fig 3B: {sc.name}, the network's u(τ)"))
    else:
        files.append(plots.wave_snapshots(m, occ, out / "fig3b-map.png",
                                          f"Fig 3B: {sc.name} ({solver} solver)"))
    chosen, names = [], []
    for label, name in ((2, "defence"), (1, "attack")):
        # the set's cells in order of arrival (40 of them): the first with a descent through
        # free cells back to λ0 (the network's thicker sets hold cells without one)
        cells = np.argwhere((m.label == label) & m.reached)
        cells = cells[np.argsort(m.arrival[tuple(cells.T)], kind="stable")]
        for c in cells[:: max(1, len(cells) // 40)]:
            try:
                tr = trajectory.extract(m, (int(c[0]), int(c[1]), int(c[2])), sc.speeds,
                                       occupancy=occ)
            except ValueError:
                continue
            chosen.append(tr)
            names.append(name)
            break
    files.append(plots.handspace_trajectories(m, chosen, out / "fig3c-trajectories.png",
                                              f"Fig 3C: {sc.name}, trajectories"))
    files.append(plots.workspace_unfoldings(limb, sc, chosen, out / "fig3d-unfoldings.png",
                                            names))
    summary = {k2: v for k2, v in m.summary().items() if k2 != "pieces"}
    return {"figure": "3", "scenario": sc.name, "files": [str(f) for f in files],
            "instants_s": list(instants), "map": summary,
            "trajectories": [{"kind": n, "arrival_s": float(t.arrival_s)}
                             for n, t in zip(names, chosen, strict=True)]}


def figure5_6a(scenario_name: str, out: Path, *, solver: str = "wave", r: int | None = None,
               k: int | None = None, which: tuple[str, ...] = ("5", "6a"),
               motivation: str = "opening", require: str = DEFAULT_REQUIRE,
               fig6_motivation: str = FIG6_MOTIVATION) -> list[dict[str, Any]]:
    """Figures 5A/5C/5D and 6A from one parry-riposte strategy over D1.

    Figure 5 shows the chain chosen for ``motivation``; Figure 6A the chain chosen, from the
    same evaluation of D1, for ``fig6_motivation`` among the parries whose semantic
    attributes include every letter of ``require`` (the paper's "more aggressive" riposte is
    chosen through the semantic map: I and L, with lethality weighed as much as imminence and
    versatility, by default; "" for any)."""
    from brain import plots
    from brain.fitness import parse_motivation
    from brain.memory import canonical_attributes
    from brain.planning.context import make_lattice
    from brain.strategy import parry_riposte
    from protocol.scenario import load_scenario

    # a bad letter or weight fails before the maps are made
    require = canonical_attributes(require)
    parse_motivation(fig6_motivation)
    sc = load_scenario(_scenario_path(scenario_name))
    lat = make_lattice(sc, r, k)
    res = parry_riposte(sc, lattice=lat, solver=solver, motivation=parse_motivation(motivation))
    out.mkdir(parents=True, exist_ok=True)
    counts: dict[str, int] = {}
    for a in res.attributes:
        counts[a or "-"] = counts.get(a or "-", 0) + 1
    reports = []
    if "5" in which:
        files = [plots.strategy_maps_figure(res, out / "fig5a-maps.png"),
                 plots.fitness_figure(res, out / "fig5c-fitness.png"),
                 plots.semantic_figure(res, out / "fig5d-semantics.png")]
        feats = res.features
        reports.append({"figure": "5", "scenario": sc.name, "files": [str(f) for f in files],
                        "d1": int(len(res.d1)), "attributes": counts,
                        "lethality_range": [float(np.min(feats.lethality)),
                                            float(np.max(feats.lethality))],
                        "versatility_range": [float(np.min(feats.versatility)),
                                              float(np.max(feats.versatility))]})
    if "6a" in which:
        reports.append(_figure6a(sc, lat, res, out, fig6_motivation, require))
    return reports


def _figure6a(sc: Any, lat: Any, res: Any, out: Path, motivation: str, require: str
              ) -> dict[str, Any]:
    """Figure 6A: the chain of ``res``'s evaluation chosen with the attributes ``require``,
    at its start, at the parry and at the hit, and animated. The report's ``error`` says why
    there is no chain (no motif with the attributes, or none of them executes)."""
    from brain import plots
    from brain.fitness import parse_motivation
    from brain.strategy import rechoose
    from protocol.scenario import scene_at

    rep: dict[str, Any] = {"figure": "6a", "scenario": sc.name, "files": [],
                           "require": require, "motivation": motivation, "chain": None}
    ev = res.evaluation
    with_attrs = int((ev.allowed(require) & (ev.features.n_attacks > 0)).sum()) if require \
        else int((ev.features.n_attacks > 0).sum())
    rep["candidates"] = with_attrs
    if with_attrs == 0:
        rep["error"] = (f"no motif of D1 ({len(res.d1)} motifs) with a riposte has the "
                        f"attributes {require}")
        return rep
    # every motif of the query may be tried: the figure is the best chain of the query that
    # executes, not the best within the planner's budget of tries. On the swept maps (the
    # default) many of the fittest parries are defence cells over their window whose parry
    # never meets the blade: on dangerous-ripostes (IL, imm=1,let=1,ver=1) none of the 40
    # best executed; the one chosen was about the 100th
    plan = rechoose(res, parse_motivation(motivation), require, max_tries=max(with_attrs, 1))
    if plan.trajectory is None or plan.best < 0:
        tried = min(with_attrs, plan.max_tries)
        rep["error"] = (f"none of the {tried} best by eq 25 ({rep['motivation']}) of the "
                        f"{with_attrs} motifs with the attributes {require or '(any)'} and a "
                        "riposte executes")
        rep["why_none"] = plan.why_none()  # one line per check, with counts (as brain strategy)
        return rep
    tr = plan.trajectory
    parry = tr.parry_times_s
    tp = float(parry[0])
    moments = [0.0, tp, float(tr.t_s[-1])]
    joints = np.array([[np.interp(t, tr.t_s, tr.joints_rad[:, j]) for j in range(3)]
                       for t in moments])
    attrs = plan.attributes[plan.best]
    files = [plots.workspace_figure(
        lat.limb, [scene_at(sc, t, parry) for t in moments], joints, out / "fig6a-chain.png",
        title=f"Fig 6A: {sc.name}, a parry with attributes {attrs or '-'}: start / parry / "
        "hit"),
        plots.chain_animation(sc, lat.limb, tr, parry, out / "fig6a-chain.gif")]
    rep["files"] = [str(f) for f in files]
    rep["chain"] = {"parry_attributes": attrs,
                    "parry_cell": [int(v) for v in plan.d1[plan.best]],
                    "parry_s": tp, "hit_s": float(tr.hit_time_s)}
    return rep


def add_arguments(p: argparse.ArgumentParser) -> None:
    """The options of ``brain figures`` (registered by :mod:`brain.cli`)."""
    p.add_argument("which", nargs="*", default=list(FIGURES), metavar="FIGURE",
                   help=f"figures to make, of {', '.join(FIGURES)} (default: all)")
    p.add_argument("--out", default="out/figures", help="output directory (default: "
                   "out/figures)")
    p.add_argument("--solver", choices=("wave", "fast"), default="wave",
                   help="wave: the network of eq 15 (default, the paper's mechanism; slow); "
                   "fast: group marching")
    p.add_argument("--r", type=int, help="lattice resolution in the hand plane (default: the "
                   "scenario's)")
    p.add_argument("--k", type=int, help="lattice resolution in α (default: the scenario's)")
    p.add_argument("--fig3-scenario", default="around-the-blade")
    p.add_argument("--fig5-scenario", default="dangerous-ripostes")
    p.add_argument("--motivation", default="opening", help="eq 25's weights for the chain of "
                   "Figure 5: a preset or imm=W,let=W,ver=W")
    p.add_argument("--fig6-motivation", default=FIG6_MOTIVATION, help="eq 25's weights for "
                   f"Figure 6A's chain (default {FIG6_MOTIVATION}: lethality weighed as much "
                   "as imminence and versatility)")
    p.add_argument("--require", default=DEFAULT_REQUIRE, metavar="ATTRS",
                   help="Figure 6A's chain is chosen among the parries whose attributes "
                   f"include these letters of I, L, V (default {DEFAULT_REQUIRE}, the paper's "
                   "more aggressive riposte; '' for any)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """``brain figures``: regenerate the paper's figures; prints what was written."""
    which = [w.lower() for w in args.which]
    bad = [w for w in which if w not in FIGURES]
    if bad:
        raise ValueError(f"figures: {', '.join(bad)} not among {', '.join(FIGURES)}")
    if args.r is not None or args.k is not None:  # refused before any map is made
        check_lattice_size(4 if args.r is None else args.r, 4 if args.k is None else args.k)
    out = Path(args.out)
    reports: list[dict[str, Any]] = []
    if "3" in which:
        reports.append(figure3(args.fig3_scenario, out, solver=args.solver, r=args.r, k=args.k))
    later = tuple(w for w in which if w in ("5", "6a"))
    if later:
        reports += figure5_6a(args.fig5_scenario, out, solver=args.solver, r=args.r, k=args.k,
                              which=later, motivation=args.motivation,
                              require=args.require, fig6_motivation=args.fig6_motivation)
    if args.json:
        print(json.dumps(reports, indent=2, default=float))
    else:
        for rep in reports:
            print(f"Figure {rep['figure']} ({rep['scenario']}):")
            for f in rep["files"]:
                print(f"  {f}")
            if "attributes" in rep:
                print(f"  attributes over D1 ({rep['d1']} motifs): {rep['attributes']}")
            if rep.get("chain"):
                c = rep["chain"]
                print(f"  chain chosen for {rep['motivation']} with --require "
                      f"{rep['require'] or '(any)'}: parry at "
                      f"cell {c['parry_cell']}, attributes {c['parry_attributes'] or '-'}, "
                      f"parry {c['parry_s']:.3f} s, hit {c['hit_s']:.3f} s")
    failed = [rep for rep in reports if rep.get("error")]
    for rep in failed:
        print(f"brain: error: Figure {rep['figure']}: {rep['error']}", file=sys.stderr)
        for why in rep.get("why_none", []):
            print(f"  {why}", file=sys.stderr)
    return 1 if failed else 0
