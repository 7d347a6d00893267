"""The planning pipeline's own contracts (issue 15): one lattice validation, the chain on the
wire, why no chain executes, attribute queries, the solver plumbing, the limb resolved once."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import yaml
from pydantic import ValidationError

import protocol.scenario as scenario_module
from brain.cli import main
from brain.fitness import PRESETS, Motivation
from brain.lattice import Lattice
from brain.planning import (
    ChainTrajectory,
    Plan,
    check_lattice_size,
    choose_two_step,
    make_lattice,
    plan_chain,
    plan_two_step,
    report,
)
from protocol.errors import SettingsError
from protocol.messages import ChainTrajectoryMsg
from protocol.scenario import Scenario, load_scenario, parse_scenario
from tests.conftest import CONFIG

LIMITS = (6.0, 6.0, 8.0)  # config/virtual.toml
SCENARIO = str(CONFIG / "scenarios" / "parry-riposte.yaml")


# ------------------------------------------------------------------ the lattice's size, once


@pytest.mark.parametrize("r, k", [(0, 32), (3, 32), (129, 32), (500, 500), (32, 0), (32, -1)])
def test_lattice_sizes_out_of_bounds_are_refused(r: int, k: int) -> None:
    with pytest.raises(SettingsError, match=r"lattice (r|K): -?\d+ must be an integer in 4 .. 128"):
        check_lattice_size(r, k)


def test_the_lattice_bound_follows_the_memory() -> None:
    check_lattice_size(32, 32, memory=2**30)
    with pytest.raises(SettingsError, match=r"r = 128, K = 128: 8,454,272 cells need about "
                       r"1\.0 GiB for 2 map\(s\) at once, more than a quarter of this "
                       r"machine's 1\.0 GiB"):
        check_lattice_size(128, 128, workers=2, memory=2**30)


def test_r_zero_is_refused_not_taken_for_the_default() -> None:
    scenario = load_scenario(SCENARIO)
    with pytest.raises(SettingsError, match="lattice r: 0"):
        make_lattice(scenario, 0, None)
    lat = make_lattice(scenario)
    assert (lat.r, lat.k) == (scenario.lattice.r, scenario.lattice.k)


@pytest.mark.parametrize("command", ["gcm", "strategy", "scene"])
@pytest.mark.parametrize("size", [["--r", "0"], ["--r", "500", "--k", "500"]])
def test_the_cli_refuses_bad_lattices_in_one_line(command: str, size: list[str],
                                                  capsys: pytest.CaptureFixture[str],
                                                  tmp_path: object) -> None:
    extra = ["--out", str(tmp_path)] if command == "scene" else []
    assert main([command, SCENARIO, *size, *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("brain: error: lattice r: "), err
    assert "Traceback" not in err and "MemoryError" not in err


def test_version_and_verbose(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as stop:
        main(["--version"])
    assert stop.value.code == 0 and capsys.readouterr().out.startswith("brain 0.1.0")
    assert main(["-v", "limb", "--json"]) == 0 and main(["limb", "-vv", "--json"]) == 0


def test_attribute_queries_are_checked_before_planning(capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    assert main(["strategy", SCENARIO, "--require", "IX"]) == 2
    assert "'X' is not one of I" in capsys.readouterr().err
    assert main(["strategy", SCENARIO, "--require", "IL", "--steps", "3"]) == 2
    assert "for chains of two motifs" in capsys.readouterr().err


# ------------------------------------------------------------------------ the chain on the wire


def _chain() -> ChainTrajectory:
    t = np.array([0.0, 0.25, 0.5])
    q = np.array([[0.1, 2.0, 0.3], [0.2, 1.9, 0.2], [0.4, 1.7, 0.0]])
    limb = load_scenario(SCENARIO).limb_model()
    from protocol.kinematics import forward

    return ChainTrajectory(t, q, np.asarray(forward(limb, q).hand), q[:, 2].copy(), (0.25,), 0.5)


def test_the_wire_format_is_a_ros_joint_trajectory_and_round_trips() -> None:
    chain = _chain()
    msg = chain.to_message()
    data = msg.model_dump(mode="json")
    assert data["joint_names"] == ["shoulder", "elbow", "wrist"]
    assert [p["time_from_start_s"] for p in data["points"]] == [0.0, 0.25, 0.5]
    assert data["points"][1]["positions"] == [0.2, 1.9, 0.2]
    # velocities by central differences: (0.4 - 0.1) / 0.5 at the middle point
    assert data["points"][1]["velocities"][0] == pytest.approx(0.6)
    assert data["parry_times_s"] == [0.25] and data["hit_time_s"] == 0.5
    back = ChainTrajectory.from_message(ChainTrajectoryMsg.model_validate(data),
                                        load_scenario(SCENARIO).limb_model())
    np.testing.assert_array_equal(back.joints_rad, chain.joints_rad)
    np.testing.assert_allclose(back.hand_m, chain.hand_m, atol=1e-12)
    assert back.parry_times_s == (0.25,) and back.hit_time_s == 0.5
    # joint names in another order are read by name
    shuffled = dict(data, joint_names=["wrist", "shoulder", "elbow"],
                    points=[dict(p, positions=[p["positions"][2], p["positions"][0],
                                               p["positions"][1]], velocities=None)
                            for p in data["points"]])
    again = ChainTrajectory.from_message(ChainTrajectoryMsg.model_validate(shuffled),
                                         load_scenario(SCENARIO).limb_model())
    np.testing.assert_array_equal(again.joints_rad, chain.joints_rad)


def test_the_old_format_is_still_read() -> None:
    chain = _chain()
    old = chain.to_json()
    msg = ChainTrajectory.wire(old)
    assert msg == chain.to_message()
    assert ChainTrajectory.wire(msg.model_dump(mode="json")) == msg


@pytest.mark.parametrize("broken, field", [
    (lambda d: d["points"][1].update(positions=[0.0, 1.0]), "points.1.positions"),
    (lambda d: d["points"][2].update(time_from_start_s=0.25), "points.2.time_from_start_s"),
    (lambda d: d.update(speed=1.0), "speed"),
    (lambda d: d["points"][0].update(positions=[float("nan"), 0.0, 0.0]), "points.0.positions"),
    (lambda d: d.update(points=[]), "points"),
])
def test_the_wire_model_refuses_broken_chains(broken: object, field: str) -> None:
    data = _chain().to_message().model_dump(mode="json")
    broken(data)  # type: ignore[operator]
    with pytest.raises(ValidationError) as err:
        ChainTrajectoryMsg.model_validate(data)
    text = str(err.value)
    assert field.split(".")[0] in text, text


# ------------------------------------------------------- why nothing executes; attribute queries


@pytest.fixture(scope="module")
def frozen_arm() -> Plan:
    """D1 of the demo on a small lattice with joints that can hardly move: no leg executes."""
    scenario = load_scenario(SCENARIO)
    lat = Lattice(scenario.limb_model(), 16, 16)
    return plan_two_step(scenario, lattice=lat, sample=12, joint_speed_limits=(1e-3,) * 3)


def test_no_chain_says_why_with_counts(frozen_arm: Plan) -> None:
    plan = frozen_arm
    assert plan.trajectory is None and plan.best == -1
    why = plan.why_none()
    n_attacks = int((plan.features.n_attacks > 0).sum())
    assert why[0] == f"12 cells in D1, {n_attacks} with an attack in their second-order map"
    counted = 0
    for line in why[1:]:
        n, _, rest = line.partition(" × ")
        counted += int(n)
        assert rest.startswith(("parry 1: ", "riposte: ", "chain: ")), line
    assert counted == len(plan.rejected) > 0
    assert any(line.endswith("a joint would exceed its speed limit") for line in why)
    text = report.lines(report.summary(plan))
    assert any("chain      none: no chain of 2 motifs can be executed" in t for t in text)
    assert f"           {why[1]}" in text


def test_a_query_chooses_among_the_motifs_with_its_attributes(frozen_arm: Plan) -> None:
    ev = frozen_arm.evaluation
    assert ev is not None
    # the same evaluation, with the joints of the Avatar
    able = dataclasses.replace(ev, context=dataclasses.replace(
        ev.context, limits=np.asarray(LIMITS)), choices={})
    free = choose_two_step(able, PRESETS["opening"])
    assert free.trajectory is not None
    for query in ("IL", "L", "ILV"):
        plan = choose_two_step(able, PRESETS["opening"], require=query)
        allowed = able.allowed(query)
        candidates = allowed & (able.features.n_attacks > 0)
        if plan.best >= 0:
            assert set(query) <= set(able.attributes[plan.best])
            # every allowed parry ranked above it was tried and refused
            better = int((candidates & (plan.compound > plan.compound[plan.best])).sum())
            refused = {r.cell for r in plan.rejected if r.stage in ("parry 1", "chain")}
            assert len(refused) >= better
        else:
            assert plan.why_none()[1].startswith(f"{int(candidates.sum())} of them")
    # an impossible query: no motif has every attribute
    none = dataclasses.replace(able, attributes=["LV"] * len(able.attributes), choices={})
    plan = choose_two_step(none, PRESETS["opening"], require="I")
    assert plan.trajectory is None and plan.why_none()[1] == "0 of them with the attributes I"


def test_queries_sharing_their_legs_choose_what_each_alone_would() -> None:
    """The legs executed or refused for one query serve the next (learning asks seven):
    every query's chain, fitness and refusals are those of a fresh evaluation that shares
    nothing; asked again in another order, the same."""
    from brain.learning import COMBINATIONS
    from brain.planning import PlanningContext, evaluate_d1

    scenario = load_scenario(SCENARIO)
    ctx = PlanningContext.compile(scenario, Lattice(scenario.limb_model(), 12, 12),
                                  joint_speed_limits=LIMITS)
    ev = evaluate_d1(ctx, sample=24)

    def seen(plan: Plan) -> tuple[object, ...]:
        chosen = plan.chosen() if plan.best >= 0 else None
        return (plan.best, None if chosen is None else chosen["motifs"],
                [(r.stage, r.cell, r.check) for r in plan.rejected])

    def query(combo: str) -> Motivation:
        return Motivation(*(float(c in combo) for c in "ILV"))

    alone = {c: seen(choose_two_step(dataclasses.replace(ev, choices={}, legs={}), query(c),
                                     require=c)) for c in COMBINATIONS}
    assert any(v[0] >= 0 for v in alone.values()) and any(v[2] for v in alone.values())
    for combos in (COMBINATIONS, COMBINATIONS[::-1]):
        shared = dataclasses.replace(ev, choices={}, legs={})
        for combo in combos:
            assert seen(choose_two_step(shared, query(combo), require=combo)) == alone[combo]
        assert len(shared.legs) > 1  # it did share


def test_the_solver_reaches_every_map() -> None:
    scenario = load_scenario(CONFIG / "scenarios" / "static-target.yaml")
    lat = Lattice(scenario.limb_model(), 8, 8)
    plan = plan_chain(scenario, 1, lattice=lat, solver="wave", joint_speed_limits=LIMITS)
    assert plan.m1.solver == "wave" and plan.context.solver == "wave"
    if plan.last_map is not None:
        assert plan.last_map.solver == "wave"
    with pytest.raises(ValueError, match="solver: 'bogus'"):
        plan_chain(scenario, 1, lattice=lat, solver="bogus")


def test_the_order_reaches_every_offline_map_and_the_live_maps_keep_the_first() -> None:
    """Issue 14 C: the offline maps (the default) march the second-order update — M1, the
    re-planned maps and D1's second-order maps alike — and the instant maps of the live
    planner and the memory at scale the first order; a wrong order is refused by name."""
    from brain.families import FAMILY_MAPS
    from brain.gcm import compute_map
    from brain.planning import (
        INSTANT_MAPS,
        OFFLINE_MAPS,
        PlanningContext,
        evaluate_d1,
        second_map_features,
    )
    from brain.planning.anytime import LIVE_MAPS

    scenario = load_scenario(SCENARIO)
    lat = Lattice(scenario.limb_model(), 12, 12)
    assert (OFFLINE_MAPS.order, INSTANT_MAPS.order) == (2, 1)
    assert LIVE_MAPS.order == FAMILY_MAPS.order == 1
    ctx = PlanningContext.compile(scenario, lat)
    assert ctx.order == 2 and ctx.options == OFFLINE_MAPS
    m1 = ctx.first_map()
    same = dict(t0=ctx.t0, horizon=ctx.t0 + ctx.span_s, window=None, refine_depth=1)
    for order in (2, 1):
        ref = compute_map(lat, ctx.occ1, scenario.speeds, ctx.start, order=order, **same)
        assert np.array_equal(m1.arrival, ref.arrival, equal_nan=True) == (order == 2), order
    ev = evaluate_d1(ctx, m1, sample=4)
    differ = 0
    for i in range(len(ev.d1)):
        tp = float(ev.parry_times[i])
        occ = ctx.reactions.at(tp)[0]
        first, second = (second_map_features(lat, occ, scenario.speeds, ev.cell(i), tp,
                                             tp + ctx.span_s, "fast", ctx.window, order)
                         for order in (1, 2))
        assert (ev.features.n_attacks[i], ev.n_defences[i]) == (len(second[0]), second[2])
        differ += (len(first[0]) != len(second[0])
                   or not np.array_equal(first[0], second[0]))
    assert len(ev.d1) == 4 and differ  # the two orders are told apart
    live = PlanningContext.compile(scenario, lat, **dataclasses.asdict(INSTANT_MAPS))
    assert live.order == 1 and live.options == INSTANT_MAPS
    # the network has no order: its default is the first; asked for the second, refused
    assert PlanningContext.compile(scenario, lat, solver="wave").order == 1
    with pytest.raises(ValueError, match="order: 2: the second-order update is the fast"):
        PlanningContext.compile(scenario, lat, solver="wave", order=2)
    with pytest.raises(ValueError, match="order: 3 is not 1 or 2"):
        PlanningContext.compile(scenario, lat, order=3)


# --------------------------------------------------------------------- the limb, resolved once


def test_the_limb_is_resolved_once(monkeypatch: pytest.MonkeyPatch) -> None:
    reads: list[object] = []
    load = scenario_module.load_settings

    def counting(path: object) -> object:
        reads.append(path)
        return load(path)  # type: ignore[arg-type]

    monkeypatch.setattr(scenario_module, "load_settings", counting)
    monkeypatch.setattr(scenario_module, "_default_limits",
                        scenario_module._default_limits.__wrapped__)
    data = yaml.safe_load((CONFIG / "scenarios" / "parry-riposte.yaml").read_text())
    data["limb"] = {"settings": str(CONFIG / "virtual.toml")}
    by_reference: Scenario = parse_scenario(data)
    limbs = [by_reference.limb_model() for _ in range(100)]
    assert len(reads) == 1 and all(limb == limbs[0] for limb in limbs)
    data["limb"] = {"upper_arm_m": 0.15, "forearm_m": 0.15, "foil_m": 0.45}
    inline = parse_scenario(data)
    reads.clear()
    for _ in range(100):
        inline.limb_model()
    assert len(reads) == 1
    # another limb, another answer: the cache follows the spec
    longer = inline.model_copy(update={"limb": inline.limb.model_copy(update={"foil_m": 0.5})})
    assert longer.limb_model().foil == 0.5 and inline.limb_model().foil == 0.45
    assert parse_scenario(data) == inline  # the cache plays no part in equality


# ------------------------------------------------------------- a context after earlier parries


def test_a_context_after_a_parry_evaluates_d1_on_the_scene_after_both() -> None:
    """The online use: the first map starts after a parry that already happened; each second
    map's scene is the one after that parry and its own (renewed-attack: the opponent attacks
    again 0.5 s after each parry)."""
    from brain.handspace import occupancy
    from brain.planning import PlanningContext, evaluate_d1, second_map_features
    from brain.planning.context import REACTION_START_S

    scenario = load_scenario(CONFIG / "scenarios" / "renewed-attack.yaml")
    lat = Lattice(scenario.limb_model(), 16, 16)
    ctx = PlanningContext.compile(scenario, lat, parries=1.07, t0=1.1)
    # lazily (the default) the scene is sampled from t0; eagerly its intervals start there
    assert ctx.parries == (1.07,) and ctx.labels == "lazy"  # "auto": M1 lazily
    assert ctx.occ1.times.min() >= 1.1 - 1e-9 and ctx.occ1.t_from == 1.1
    eager = PlanningContext.compile(scenario, lat, parries=1.07, t0=1.1, labels="eager")
    assert eager.occ1.t_start.min() >= 1.1 - 1e-9
    ev = evaluate_d1(ctx, sample=3)
    assert len(ev.d1) == 3 and ev.m1.t0 == 1.1
    for i in range(3):
        tp = float(ev.parry_times[i])
        assert tp > 1.1  # scene time: the map's start plus G
        occ = occupancy(scenario, lat, parry_time=(1.07, tp), t_from=tp + REACTION_START_S,
                        horizon=tp + scenario.horizon_s)
        g, _, _ = second_map_features(lat, occ, scenario.speeds, ev.cell(i), tp,
                                      tp + scenario.horizon_s, "fast", ctx.window, ctx.order)
        assert ev.features.n_attacks[i] == len(g)


def test_the_cli_options_reach_the_library(tmp_path: object, capsys: pytest.CaptureFixture[str]
                                           ) -> None:
    """The commands of docs/planning.md, in process, on small lattices."""
    import json
    from pathlib import Path

    out = Path(str(tmp_path))
    assert main(["-v", "strategy", SCENARIO, "--require", "IL", "--r", "16", "--k", "16",
                 "--sample", "12", "--json"]) in (0, 1)
    got = json.loads(capsys.readouterr().out)
    assert got["require"] == "IL" and got["lattice"] == {"r": 16, "K": 16} and got["d1"] == 12
    if got["chain"]["motifs"]:
        assert set("IL") <= set(got["chain"]["motifs"][0]["attributes"])
    else:
        assert got["why_none"][1].endswith("with the attributes IL")
    static = str(CONFIG / "scenarios" / "static-target.yaml")
    assert main(["strategy", static, "--steps", "1", "--solver", "wave", "--r", "8", "--k", "8",
                 "--json"]) in (0, 1)
    got = json.loads(capsys.readouterr().out)
    assert got["solver"] == "wave" and got["steps"] == 1
    # the network has no swept test and no order: its maps are the instant ones
    assert got["occupancy"] == {"window": 0.0, "refine_depth": 0, "count_speed_refusals": True,
                                "parry_depth": 1.0, "parry_crisp_s": None, "order": 1}
    db = str(out / "memory.db")
    assert main(["memory", "learn", SCENARIO, "--r", "16", "--k", "16", "--sample", "12",
                 "--db", db, "--json"]) == 0
    learned = json.loads(capsys.readouterr().out)["learned"][0]
    assert learned["situation"] == "parry-riposte" and learned["motifs"] == 12
    assert "IV" in learned["chains"], learned
    assert main(["memory", "recall", "parry-riposte", "--attributes", "IV", "--db", db,
                 "--out", str(out / "iv.json"), "--json"]) == 0
    recalled = json.loads(capsys.readouterr().out)
    assert recalled["attributes"] == "IV" and recalled["wrote"] == str(out / "iv.json")
    ChainTrajectoryMsg.model_validate_json((out / "iv.json").read_text())


def test_the_occupancy_option_reaches_the_maps(capsys: pytest.CaptureFixture[str]) -> None:
    """``--occupancy``: by default and with ``swept`` the swept, refined maps
    (:data:`brain.planning.DEFAULT_MAPS`, :data:`brain.planning.OFFLINE_MAPS`), with
    ``instant`` the instant test on the hulls (:data:`brain.planning.INSTANT_MAPS`), said in
    the report; ``swept`` with the network is refused in one line, before any map."""
    import json

    from brain.planning import DEFAULT_MAPS, INSTANT_MAPS, OFFLINE_MAPS

    edge = str(CONFIG.parent / "tests" / "brain" / "scenes" / "edge-of-reach.yaml")
    size = ["--steps", "1", "--r", "8", "--k", "8"]
    want = {"swept": dataclasses.asdict(OFFLINE_MAPS) | {"window": "swept"},
            "instant": dataclasses.asdict(INSTANT_MAPS)}
    assert DEFAULT_MAPS == OFFLINE_MAPS
    swept = "swept occupancy, refined 1, parries 0.5 deep within 40 ms, second order)"
    for flag, words in ((None, swept), ("swept", swept), ("instant", "instant occupancy)")):
        extra = [] if flag is None else ["--occupancy", flag]
        assert main(["strategy", edge, *size, *extra, "--json"]) in (0, 1)
        got = json.loads(capsys.readouterr().out)
        assert got["occupancy"] == want[flag or "swept"], flag
        assert main(["strategy", edge, *size, *extra]) in (0, 1)
        assert words in capsys.readouterr().out, flag
    assert main(["strategy", edge, *size, "--solver", "wave", "--occupancy", "swept"]) == 2
    err = capsys.readouterr().err
    assert "--occupancy: swept: the swept test and the refinement are the fast solver's" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    # --order replaces the preset's: the swept maps on the first order, said in words
    assert main(["strategy", edge, *size, "--order", "1", "--json"]) in (0, 1)
    got = json.loads(capsys.readouterr().out)
    assert got["occupancy"] == want["swept"] | {"order": 1}
    assert main(["strategy", edge, *size, "--order", "1"]) in (0, 1)
    assert "parries 0.5 deep within 40 ms)" in capsys.readouterr().out
    assert main(["strategy", edge, *size, "--solver", "wave", "--order", "2"]) == 2
    err = capsys.readouterr().err
    assert "--order: 2: the second-order update is the fast solver's" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
