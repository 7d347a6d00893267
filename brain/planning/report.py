"""What ``brain strategy`` and ``brain run`` report of a :class:`~brain.planning.Plan`: a
summary as plain data (the ``--json`` output), its lines of text, and the files written."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from brain.planning.result import Plan


def summary(plan: Plan) -> dict[str, Any]:
    """The plan as plain data: the chosen chain (:class:`protocol.messages.PlannedChain`),
    the evaluation of D1's counts, why nothing executes (when so), the timings."""
    out: dict[str, Any] = {
        "scenario": plan.scenario.name,
        "lattice": {"r": plan.lattice.r, "K": plan.lattice.k},
        "solver": plan.context.solver,
        "occupancy": {"window": "swept" if plan.context.window is None else
                      plan.context.window, "refine_depth": plan.context.refine_depth,
                      "count_speed_refusals": plan.context.count_speed_refusals,
                      "parry_depth": plan.context.parry_depth,
                      "parry_crisp_s": plan.context.parry_crisp_s,
                      "order": plan.context.order},
        "steps": plan.steps,
        "chain": plan.chosen(),
        "rejected": [str(r) for r in plan.rejected],
        "timings_s": plan.timings,
    }
    out["motivation"] = out["chain"].get("motivation")
    if plan.require:
        out["require"] = plan.require
    if plan.trajectory is None:
        out["why_none"] = plan.why_none()
    if plan.steps > 2:
        out["beam"] = {"width": plan.beam, "prefixes": len(plan.prefixes), "maps": plan.maps}
    ev = plan.evaluation
    if ev is not None:
        counts: dict[str, int] = {}
        for a in ev.attributes:
            counts[a or "-"] = counts.get(a or "-", 0) + 1
        out.update({
            "d1": int(len(ev.d1)),
            "d1_with_ripostes": int((ev.features.n_attacks > 0).sum()),
            "a2_max": int(ev.features.n_attacks.max()) if len(ev.d1) else 0,
            "attributes": counts,
            "maxima": {k: list(v) for k, v in ev.maxima().items()} if len(ev.d1) else {},
            "reaction_occupancies": ev.reaction_occupancies,
            "per_second_map_s": ev.timings.get("per_second_map_s"),
        })
    return out


def occupancy_words(o: dict[str, Any]) -> str:
    """The maps' occupancy test of a summary in words, e.g. "swept occupancy, refined 1,
    parries 0.5 deep within 40 ms, second order" (the parry depth said when a parry must meet
    the blade deeper than a touch, how soon after its first touch where that is bounded, and
    the upwind update where it is not the first order)."""
    test = ("swept occupancy" if o["window"] == "swept" else
            "instant occupancy" if o["window"] == 0 else f"occupancy ±{o['window']:g} s")
    depth = o.get("parry_depth", 1.0)
    crisp = o.get("parry_crisp_s")
    within = "" if crisp is None else f" within {crisp * 1e3:.0f} ms"
    return (test + (f", refined {o['refine_depth']}" if o["refine_depth"] else "")
            + (f", parries {depth:g} deep{within}" if depth < 1.0 else "")
            + (", second order" if o.get("order", 1) == 2 else ""))


def lines(s: dict[str, Any]) -> list[str]:
    """The summary of :func:`summary` in words, one line each."""
    out = []
    chain = s["chain"]
    t = s["timings_s"]
    if "d1" in s:
        out.append(f"scenario   {s['scenario']}: |D1| = {s['d1']} parries, "
                   f"{s['d1_with_ripostes']} with a riposte (|A2| up to {s['a2_max']})")
        per = s["per_second_map_s"] or 0.0
        out.append(f"time       {t['total_s']:.1f} s in all ({s['solver']} solver, "
                   f"{occupancy_words(s['occupancy'])}); "
                   f"{per * 1e3:.1f} ms per second-order map; {s['reaction_occupancies']} "
                   "reaction occupancies")
        out.append("attributes " + ", ".join(f"{k}: {v}"
                                             for k, v in sorted(s["attributes"].items())))
        out.append("maxima     " + ", ".join(f"{k} at {tuple(v)}"
                                             for k, v in s["maxima"].items()))
    else:
        out.append(f"scenario   {s['scenario']}: a direct attack from the first map; "
                   f"{t['total_s']:.1f} s in all ({s['solver']} solver, "
                   f"{occupancy_words(s['occupancy'])})")
    if "beam" in s:
        b = s["beam"]
        out.append(f"beam       width {b['width']}: {b['prefixes']} chains of {s['steps']} "
                   f"motifs evaluated, {b['maps']} more maps")
    if not chain["motifs"]:
        query = f" with the attributes {s['require']}" if s.get("require") else ""
        out.append(f"chain      none: no chain of {s['steps']} motifs{query} can be executed")
        for why in s.get("why_none", []):
            out.append(f"           {why}")
        for why in s["rejected"][:3]:
            out.append(f"           e.g. {why}")
        return out
    n_d = 0
    for m in chain["motifs"]:
        head = "chain     " if m is chain["motifs"][0] else "          "
        if m["kind"] == "defence":
            n_d += 1
            feats = (f"; I {m['imminence']:.2f}, L {m['lethality']:.2f}, V "
                     f"{m['versatility']:.2f}: {m['attributes'] or '-'}"
                     if "imminence" in m else "")
            out.append(f"{head} d{n_d} {tuple(m['cell'])} at {m['time_s']:.3f} s (contact "
                       f"{m['contact_s']:.3f} s{feats})")
        else:
            out.append(f"{head} a{n_d + 1} {tuple(m['cell'])} at {m['time_s']:.3f} s (contact "
                       f"{m['contact_s']:.3f} s; {'riposte' if n_d else 'attack'} "
                       f"{m['riposte_time_s']:.3f} s, lethality {m['lethality']:.2f})")
    out.append(f"fitness    F = {chain['fitness']:.3f} (eq 25)")
    return out


def write_files(plan: Plan, out: str | Path) -> list[str]:
    """Figure 5A/5C/5D-like PNGs of D1 (when there is one), the chain's animation and its
    trajectory (``chain.json``, :class:`protocol.messages.ChainTrajectoryMsg`) in ``out``."""
    from brain.plots import chain_animation, fitness_figure, semantic_figure, strategy_maps_figure

    d = Path(out)
    d.mkdir(parents=True, exist_ok=True)
    view: Any = plan if plan.steps == 2 else plan.evaluation
    paths = [] if view is None else [strategy_maps_figure(view, d / "strategy-maps.png"),
                                     fitness_figure(view, d / "strategy-fitness.png"),
                                     semantic_figure(view, d / "strategy-semantics.png")]
    if plan.trajectory is not None:
        paths.append(chain_animation(plan.scenario, plan.lattice.limb, plan.trajectory,
                                     plan.trajectory.parry_times_s, d / "chain.gif"))
        (d / "chain.json").write_text(plan.trajectory.to_message().model_dump_json())
        paths.append(d / "chain.json")
    return [str(p) for p in paths]


def dumps(data: Any) -> str:
    """JSON of a report (numbers of numpy as floats)."""
    return json.dumps(data, indent=2, default=float)
