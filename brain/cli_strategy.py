"""The commands of ``brain`` that plan chains: ``strategy``, ``run`` and ``memory`` (their
options are built in :mod:`brain.cli`). Each parses its options, calls the library
(:mod:`brain.planning`, :mod:`brain.run`, :mod:`brain.learning`) and prints."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from protocol.settings import load_settings, resolve_settings_path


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


def map_options(args: argparse.Namespace) -> dict[str, Any]:
    """The keyword arguments of ``--occupancy`` and ``--order`` for the planner: none for the
    default (:data:`brain.planning.DEFAULT_MAPS`, as the solver takes them),
    :data:`brain.planning.OFFLINE_MAPS`' for ``swept``, :data:`brain.planning.INSTANT_MAPS`'
    for ``instant``; ``--order`` replaces the preset's order.

    Raises:
        ValueError: ``--occupancy swept`` or ``--order 2`` with the network, which has
            neither the swept test nor an order.
    """
    from dataclasses import asdict

    from brain.planning import INSTANT_MAPS, OFFLINE_MAPS

    out: dict[str, Any] = {}
    if args.occupancy == "instant":
        out = asdict(INSTANT_MAPS)
    if args.occupancy == "swept":
        if args.solver != "fast":
            raise ValueError(f"--occupancy: swept: the swept test and the refinement are the "
                             f"fast solver's; --solver {args.solver} tests each cell at its "
                             "arrival instant (--occupancy instant)")
        out = asdict(OFFLINE_MAPS)
    order = getattr(args, "order", None)
    if order is not None:
        if order != 1 and args.solver != "fast":
            raise ValueError(f"--order: {order}: the second-order update is the fast "
                             f"solver's; --solver {args.solver} has no order")
        out["order"] = order
    return out


def _plan(args: argparse.Namespace, scenario: Any,
          joint_speed_limits: tuple[float, float, float] | None) -> Any:
    """The chain the options ask for (:func:`brain.planning.plan_chain`)."""
    from brain.fitness import PRESETS, parse_motivation
    from brain.memory import canonical_attributes
    from brain.planning import check_chain_options, make_lattice, plan_chain

    try:
        check_chain_options(args.steps, args.beam)
    except ValueError as err:
        raise ValueError(f"--{err}") from None
    motivation = parse_motivation(args.motivation) if args.motivation else PRESETS[args.preset]
    require = canonical_attributes(args.require) if args.require else ""
    return plan_chain(scenario, args.steps, lattice=make_lattice(scenario, args.r, args.k),
                      motivation=motivation, beam=args.beam, solver=args.solver,
                      sample=args.sample, whole_chain=args.whole_chain,
                      threshold=args.threshold, joint_speed_limits=joint_speed_limits,
                      require=require, progress=_progress_bar("second-order maps"),
                      **map_options(args))


def _settings_speeds(path: str | None) -> tuple[float, float, float]:
    settings = load_settings(resolve_settings_path(path))
    sh, el, wr = (j.max_speed_rad_s for _, j in settings.joints.items())
    return (sh, el, wr)


def cmd_strategy(args: argparse.Namespace) -> int:
    from brain.planning import report
    from protocol.scenario import load_scenario

    scenario = load_scenario(args.scenario)
    plan = _plan(args, scenario, _settings_speeds(args.settings))
    summary = report.summary(plan)
    if args.out:
        summary["files"] = report.write_files(plan, args.out)
    if args.json:
        print(report.dumps(summary))
    else:
        print("\n".join(report.lines(summary)))
        for f in summary.get("files", []):
            print(f"wrote      {f}")
    return 0 if plan.trajectory is not None else 1


def cmd_run(args: argparse.Namespace) -> int:
    from pathlib import Path

    from brain.client import AvatarClient
    from brain.planning import report
    from brain.run import check_footwork, check_limb, execute
    from protocol.scenario import load_scenario

    if args.camera and not args.out:
        raise ValueError("--camera: the run's figure needs --out DIR to be written to")
    scenario = load_scenario(args.scenario)
    text: list[str] | None = [] if args.json else None
    say: Any = print if text is None else text.append
    with AvatarClient(args.avatar, token=args.token) as client:
        health = client.wait_healthy(timeout_s=args.wait)
        say(f"avatar     {args.avatar}: mode {health.mode}, status {health.status}")
        check_limb(scenario, client)
        check_footwork(scenario, client.base())  # before the planning: it takes a while
        robot = client.robot()
        speeds = tuple(j.max_speed_rad_s for j in robot.joints)
        plan = _plan(args, scenario, (speeds[0], speeds[1], speeds[2]))
        summary = report.summary(plan)
        for line in report.lines(summary):
            say(line)
        if plan.trajectory is None:
            if args.json:
                print(report.dumps({"strategy": summary, "outcome": None}))
            print("outcome: nothing to execute", file=sys.stderr)
            return 1
        camera = None
        if args.camera:
            from brain.camera import CameraGrabber

            camera = CameraGrabber(client, _camera_moments(plan.trajectory))
        outcome = execute(client, scenario, plan.trajectory, camera=camera)
    for line in outcome.lines():
        say(line)
    result: dict[str, Any] = {"strategy": summary, "outcome": outcome.as_dict()}
    camera_failed = False
    if camera is not None:
        camera_failed = camera.error is not None or len(camera.frames) < len(camera.moments)
        result["camera"] = {"error": camera.error, "frames": len(camera.frames)}
        for frame, _ in camera.frames:
            say(f"camera     {frame.name} planned at {frame.planned_t_s:.3f} s, drawn from the "
                f"scene between {frame.requested_t_s:.3f} and {frame.answered_t_s:.3f} s "
                f"({frame.tries} tries)")
        if camera_failed:
            say(f"camera     failed: {camera.error or 'the stream ended before every frame'}")
    if args.out:
        files = report.write_files(plan, args.out)
        if camera is not None and camera.frames:
            files += [str(f) for f in _camera_files(camera, scenario, plan.trajectory,
                                                    Path(args.out))]
        (Path(args.out) / "outcome.json").write_text(report.dumps(result))
        files.append(str(Path(args.out) / "outcome.json"))
        result["files"] = files
        for f in files:
            say(f"wrote      {f}")
    if args.json:
        print(report.dumps(result))
    return 0 if outcome.ok and not camera_failed else 1


def _camera_moments(trajectory: Any) -> list[tuple[str, float]]:
    """The planned instants the camera is grabbed at: each parry, and the hit (scene s)."""
    parries = list(trajectory.parry_times_s)
    names = ["parry"] if len(parries) == 1 else [f"parry{i + 1}" for i in range(len(parries))]
    return [*zip(names, map(float, parries), strict=True), ("hit", float(trajectory.hit_time_s))]


def _camera_files(camera: Any, scenario: Any, trajectory: Any, out: Any) -> list[Any]:
    """``run-camera.png`` and its sidecar: the Avatar's frames beside the planned poses."""
    import numpy as np

    from brain.camera import camera_figure
    from protocol.scenario import scene_at

    times = [f.planned_t_s for f, _ in camera.frames]
    parries = tuple(trajectory.parry_times_s)
    joints = np.array([[np.interp(t, trajectory.t_s, trajectory.joints_rad[:, j])
                        for j in range(3)] for t in times])
    return camera_figure(camera.frames, [scene_at(scenario, t, parries) for t in times],
                         joints, scenario.limb_model(), out,
                         title=f"{scenario.name}: the Avatar's camera (top), the plan (bottom)")


def cmd_memory(args: argparse.Namespace) -> int:
    from pathlib import Path

    from brain.learning import learn_situation, recalled_trajectory
    from brain.memory import SemanticMemory, canonical_attributes
    from brain.planning import make_lattice
    from protocol.scenario import load_scenario

    db = args.db or load_settings(resolve_settings_path(args.settings)).memory.db_path
    if args.action == "learn":
        maps = map_options(args)  # a bad combination fails before the database is opened
        limits = _settings_speeds(args.settings)
        learned = []
        with SemanticMemory(db) as mem:
            if mem.migrated is not None:  # one line, on stderr: the standard output is unchanged
                print(f"brain: {mem.migrated}", file=sys.stderr)
            for path in args.scenarios:
                scenario = load_scenario(path)
                record = learn_situation(scenario, make_lattice(scenario, args.r, args.k),
                                         solver=args.solver, sample=args.sample,
                                         joint_speed_limits=limits,
                                         progress=_progress_bar("second-order maps"), **maps)
                sid = mem.learn(record)
                combos = [c.attributes for c in record.chains]
                learned.append({"situation": scenario.name, "id": sid, "db": str(db),
                                "motifs": len(record.motifs), "chains": combos})
                if not args.json:
                    print(f"learned    {scenario.name} (id {sid}): {len(record.motifs)} motifs, "
                          f"chains for {', '.join(combos) or 'no attribute'} in {db}")
        if args.json:
            print(json.dumps({"learned": learned}, indent=2))
        return 0
    if args.action == "learn-family":
        return _learn_family(args, db)
    wanted = canonical_attributes(args.attributes)
    if args.similar is not None:
        if args.situation is not None:
            print("brain: recall: give a learned situation or --situation SCENARIO, not both",
                  file=sys.stderr)
            return 2
        return _recall_similar(args, db, wanted)
    if args.own is not None:
        raise ValueError("--own: only with --situation RECORDING (.jsonl)")
    if args.situation is None:
        print("brain: recall: name a learned situation (or its scenario file), or give "
              "--situation SCENARIO to recall by similarity", file=sys.stderr)
        return 2
    situation: str | dict[str, Any] = args.situation
    if Path(args.situation).exists():
        situation = load_scenario(args.situation).model_dump(mode="json")
    with SemanticMemory(db, readonly=True) as mem:  # a recall writes nothing
        try:
            got = mem.recall(situation, wanted)
        except LookupError as err:
            print(f"brain: {err}", file=sys.stderr)
            return 1
    trajectory = recalled_trajectory(got.trajectory)
    out: dict[str, Any] = {"situation": got.situation, "attributes": got.attributes,
                           "fitness": got.fitness, "motifs": got.motifs}
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(trajectory.model_dump_json())
        out["wrote"] = str(args.out)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    print(f"recalled   {got.situation}: chain for {got.attributes}, fitness {got.fitness:.3f}")
    for m in got.motifs:
        print(f"           {m['kind']} at {tuple(m['cell'])}, t = {m['time_s']:.3f} s")
    if args.out:
        print(f"wrote      {args.out} (the joint trajectory, ROS JointTrajectory-shaped, ready "
              "to execute)")
    return 0




def _learn_family(args: argparse.Namespace, db: str) -> int:
    import time

    from brain.families import learn_family, load_family

    family = load_family(args.family)
    if args.n < 1:
        raise ValueError(f"--n: {args.n} must be at least 1")
    if args.workers is not None and args.workers < 1:
        raise ValueError(f"--workers: {args.workers} must be at least 1")
    if args.live and not args.budget_s > 0:
        raise ValueError(f"--budget-s: must be positive, got {args.budget_s}")
    t0 = time.monotonic()

    def progress(done: int, total: int, elapsed_s: float) -> None:
        eta = elapsed_s / done * (total - done)
        print(f"\rlearn-family {family.name}: {done}/{total} situations, "
              f"{elapsed_s:.0f} s, ETA {eta:.0f} s", end="" if done < total else "\n",
              file=sys.stderr, flush=True)

    try:
        summary = learn_family(family, args.n, db, workers=args.workers,
                               ray_address=args.ray, resume=args.resume, sample=args.sample,
                               joint_speed_limits=_settings_speeds(args.settings),
                               progress=progress,
                               live_budget_s=args.budget_s if args.live else None)
    except RuntimeError as err:  # the engine: ray missing, a worker process died
        print(f"brain: {err}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(summary.as_dict(), indent=2))
    else:
        d = summary.as_dict()
        print(f"learned    {d['learned']} situations of {family.name} in {db} "
              f"({d['resumed']} already there), {d['with_chains']} with a chain; "
              f"{time.monotonic() - t0:.1f} s on " + (d["engine"] if d["engine"] != "processes"
                                                        else f"{d['workers']} local processes")
              + (f", {d['per_situation_s']:.1f} s per situation" if d["learned"] else ""))
        for name, why in summary.failed:
            print(f"failed     {name}: {why}")
    return 1 if summary.failed else 0


def _recall_similar(args: argparse.Namespace, db: str, wanted: str) -> int:
    from pathlib import Path

    from brain.families import recall_similar
    from brain.memory import SemanticMemory
    from protocol.scenario import load_scenario

    if args.nearest < 1:
        raise ValueError(f"--nearest: {args.nearest} must be at least 1")
    if args.similar.endswith(".jsonl"):  # a recorded motion: what a sensor saw
        return _recall_recording(args, db, wanted)
    if args.own is not None:
        raise ValueError("--own: only with a recording (.jsonl); a scenario file has its "
                         "own limb and start")
    scenario = load_scenario(args.similar)
    with SemanticMemory(db, readonly=True) as mem:
        got = recall_similar(mem, scenario, wanted, k=args.nearest)
    out: dict[str, Any] = {"situation": scenario.name, "attributes": wanted,
                           "recalled": got.situation, "distance": got.distance,
                           "fitness_learned": got.fitness, "tried": got.tried}
    if got.check is not None:
        out.update(delay_s=got.check.delay_s, parry_s=got.check.parry_s,
                   hit_s=got.check.hit_s)
    if got.trajectory is not None and args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        shifted = got.trajectory.model_copy(update={"points": [
            p.model_copy(update={"time_from_start_s": p.time_from_start_s + got.check.delay_s})
            for p in got.trajectory.points]}) if got.check is not None else got.trajectory
        Path(args.out).write_text(shifted.model_dump_json())
        out["wrote"] = str(args.out)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0 if got.situation is not None else 1
    if got.situation is None:
        print(f"brain: no learned chain for {wanted} passes on {scenario.name} "
              f"({len(got.tried)} nearest situations tried"
              + (": " + "; ".join(f"{t['situation']} ({t['distance']:.2f}): {t['result']}"
                                  for t in got.tried[:3]) if got.tried else
                 ": the memory holds no situation with a descriptor") + ")", file=sys.stderr)
        return 1
    assert got.check is not None and got.distance is not None and got.fitness is not None
    print(f"recalled   {got.situation} for {scenario.name} (distance {got.distance:.2f}, "
          f"{len(got.tried)} tried): chain for {wanted}, learned fitness {got.fitness:.3f}")
    print(f"           held {got.check.delay_s:.2f} s, then parry at {got.check.parry_s:.3f} s, "
          f"hit at {got.check.hit_s:.3f} s on the new situation (continuous-time check)")
    if args.out:
        print(f"wrote      {args.out} (the re-timed joint trajectory, ROS JointTrajectory-shaped)")
    return 0


def _recall_recording(args: argparse.Namespace, db: str, wanted: str) -> int:
    """``memory recall --situation RECORDING``: what ``brain fence --memory`` would recall
    at the detection of a recorded attack (:func:`brain.reflex.recall_recording`)."""
    from pathlib import Path

    from brain.predict import read_recording
    from brain.reflex import recall_recording
    from protocol.scenario import load_scenario
    from protocol.settings import config_dir

    if not args.budget_s > 0:
        raise ValueError(f"--budget-s: must be positive, got {args.budget_s}")
    own = load_scenario(args.own or config_dir() / "scenarios" / "parry-riposte.yaml")
    seen = recall_recording(db, read_recording(args.similar), own, wanted, args.budget_s,
                            k=args.nearest)
    if seen is None:
        print(f"brain: no attack is detected in {args.similar} (the blade is never seen in "
              "the plane for 3 observations in a row)", file=sys.stderr)
        return 1
    got = seen.recall
    out: dict[str, Any] = {"recording": args.similar, "attributes": wanted,
                           "attack_t_s": seen.attack_t, "detected_s": seen.detected_s,
                           "deadline_s": seen.deadline_s, "recalled": got.situation,
                           "distance": got.distance, "fitness_learned": got.fitness,
                           "tried": got.tried}
    check = got.check
    if (check is not None and got.ok and check.parry_s is not None
            and check.hit_s is not None):
        # on the recording's clock: the chain starts at the deadline, held check.delay_s
        out.update(delay_s=check.delay_s, parry_s=seen.deadline_s + check.parry_s,
                   hit_s=seen.deadline_s + check.hit_s)
    if got.trajectory is not None and args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(got.trajectory.model_dump_json())
        out["wrote"] = str(args.out)
    if args.json:
        print(json.dumps(out, indent=2))
        return 0 if got.ok else 1
    print(f"observed   the attack from {seen.attack_t:.3f} s, detected at "
          f"{seen.detected_s:.3f} s; deadline {seen.deadline_s:.3f} s")
    if not got.ok:
        print(f"brain: no live chain for {wanted} passes on the predicted attack "
              f"({len(got.tried)} nearest tried"
              + (": " + "; ".join(f"{t['situation']} ({t['distance']:.2f}): "
                                  f"{t.get('result', '?')}" for t in got.tried[:3])
                 if got.tried else "") + ")", file=sys.stderr)
        return 1
    assert got.check is not None and got.distance is not None and got.fitness is not None
    print(f"recalled   {got.situation} (distance {got.distance:.2f}, {len(got.tried)} tried): "
          f"chain for {wanted}, learned fitness {got.fitness:.3f}")
    print(f"           from the deadline, held {got.check.delay_s:.2f} s: parry at "
          f"{out['parry_s']:.3f} s, hit at {out['hit_s']:.3f} s on the predicted attack "
          "(continuous-time check; the recording's clock)")
    if args.out:
        print(f"wrote      {args.out} (the joint trajectory from the deadline, ROS "
              "JointTrajectory-shaped)")
    return 0
