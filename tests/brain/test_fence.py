"""``brain fence`` against a live virtual Avatar whose script is withheld (issue 16 parts 4 and
6, first version): it detects the attack from the telemetry, predicts, plans, and either
streams the chain at its deadline or — too late — sends nothing."""

from __future__ import annotations

import gc
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import matplotlib.image
import numpy as np
import pytest

from brain.client import AvatarClient
from brain.fence import GUARD_JOINTS, Bout, BoutBoard, BoutReport
from brain.planning.result import ChainTrajectory
from brain.predict import MIN_BLADE_FRAMES
from protocol.kinematics import forward
from protocol.messages import TrajectoryPoint
from protocol.scenario import Scenario, load_scenario
from protocol.settings import Settings
from tests.conftest import CONFIG
from tests.server.conftest import Avatar, run_avatar

ATTACK_S = 0.6  # parry-riposte.yaml: the blade enters P
SCENES = Path(__file__).resolve().parent / "scenes"


@pytest.fixture
def avatar(virtual_settings: Settings) -> Iterator[Avatar]:
    with run_avatar(virtual_settings) as url:
        yield url


class Spy:
    """A planner that records the scenarios it is given and passes them to ``inner``."""

    def __init__(self, inner: Any) -> None:
        self.inner, self.seen = inner, []
        self.give_ups: list[tuple[float, float | None]] = []
        """(when each parry search began, the instant it was to give up at), monotonic."""

    def parry(self, scenario: Scenario, give_up_at: float | None = None) -> Any:
        self.seen.append(scenario)
        self.give_ups.append((time.monotonic(), give_up_at))
        return self.inner.parry(scenario, give_up_at=give_up_at)

    def riposte(self, choice: Any, give_up_at: float | None = None,
                cancel: Any = None) -> Any:
        return self.inner.riposte(choice, give_up_at=give_up_at, cancel=cancel)


def bout_against(avatar: Avatar, scene: Path = CONFIG / "scenarios" / "parry-riposte.yaml",
                 figure: Path | None = None, ran: list[Bout] | None = None, **options: Any
                 ) -> tuple[BoutReport, list[Scenario]]:
    """One bout on a thread while the opponent (this test) loads ``scene`` (parry-riposte)
    withheld and starts the clock; the report and the scenarios the planner was given (and
    the bout's figure written to ``figure``; the bout itself appended to ``ran``)."""
    rep, seen, _ = _bout_spied(avatar, scene, figure, ran, **options)
    return rep, seen


def _bout_spied(avatar: Avatar, scene: Path = CONFIG / "scenarios" / "parry-riposte.yaml",
                figure: Path | None = None, ran: list[Bout] | None = None, **options: Any
                ) -> tuple[BoutReport, list[Scenario], Spy]:
    """:func:`bout_against`, and the spy on its planner."""
    spy = Spy(options.pop("planner"))
    out: list[BoutReport] = []
    with AvatarClient(avatar) as client:
        bout = Bout(client, 1, planner=spy, timeout_s=20, **options)
        if ran is not None:
            ran.append(bout)
        t = threading.Thread(target=lambda: out.append(bout.run()))
        t.start()
        time.sleep(0.5)  # the brain is watching
        data = load_scenario(scene).model_dump(mode="json")
        data["horizon_s"] = 3.0
        with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
            assert c.put("/scene", json=data, params={"observe_only": "true"}).status_code == 200
            assert c.post("/scene/start").status_code == 200
        t.join(timeout=60)
    assert out, "the bout did not end"
    if figure is not None:
        bout.figure(figure)
    return out[0], spy.seen, spy


class Still:
    """A planner double: a 'parry' that holds the arm where it is for 0.5 s (its planned
    contact at 0.3 s) and no riposte, so that the streaming path runs without the real
    planner."""

    delay_s = 0.0
    hold_s = 0.5
    parry_at_s = 0.3

    def parry(self, scenario: Scenario, give_up_at: float | None = None) -> Any:
        time.sleep(self.delay_s)
        q = np.asarray(scenario.start.joints_rad, dtype=float)
        t = np.linspace(0.0, self.hold_s, int(round(self.hold_s * 100)) + 1)
        traj = ChainTrajectory(t, np.repeat(q[None], len(t), 0), np.zeros((len(t), 2)),
                               np.repeat(q[2], len(t)), (self.parry_at_s,), float("nan"))

        class Choice:
            @staticmethod
            def trajectory() -> ChainTrajectory:
                return traj
        return Choice()

    def riposte(self, choice: Any, give_up_at: float | None = None,
                cancel: Any = None) -> Any:
        class NoChain:
            trajectory = None
        return NoChain()


def test_a_late_decision_sends_nothing_and_says_so(avatar: Avatar) -> None:
    """A planner slower than the budget (this double takes 0.1 s against a 10 ms budget):
    the brain must not stream a stale plan (part 6), and the bout still reports the
    detection and the latency."""

    class Slow(Still):
        delay_s = 0.1

    rep, seen = bout_against(avatar, budget_s=0.01, planner=Slow())
    assert rep.detected
    # detected at the third frame of the blade: 50 Hz telemetry, within a frame or two
    assert ATTACK_S + (MIN_BLADE_FRAMES - 1) * 0.02 - 1e-9 <= rep.detection_t_s <= ATTACK_S + 0.12
    assert rep.predicted_kind == "arc"
    assert rep.late and not rep.streamed and not rep.ok
    assert rep.decision_latency_s is not None and rep.planning_s is not None
    assert rep.decision_latency_s >= rep.planning_s >= 0.1
    with httpx.Client(base_url=avatar + "/v1") as c:
        # nothing was sent but the move to the guard
        assert [t["kind"] for t in c.get("/arm/trajectories").json()] == ["trajectory"]
    # the planner saw the prediction, not the script: t = 0 at the deadline, the prior
    # reaction, no name from the scene
    (scenario,) = seen
    assert scenario.after_parry.body_motion is None and "parry-riposte" not in scenario.name
    blade = scenario.objects.blade
    assert blade is not None and blade.motion is not None and blade.motion.kind == "arc"
    assert blade.motion.angular_velocity_rad_s == pytest.approx(0.6, abs=1e-6)
    assert blade.motion.pivot_m == pytest.approx((0.62, 0.15), abs=1e-6)


def test_a_stream_that_opens_too_late_is_ended_empty_at_once(
        avatar: Avatar, monkeypatch: pytest.MonkeyPatch) -> None:
    """The decision in time, but the stream's opening past the deadline (a loaded machine:
    seen in the person's bout, the stream opened 43 ms after the check): nothing is sent,
    the bout says why, and the stream it opened is ended at once, empty, not left open to
    the bout's end (before: the Avatar's record showed a stream open through the bout)."""
    from brain import fence

    opened: list[float] = []
    enter = fence.TrajectoryStream.__enter__

    def slow_enter(self: Any) -> Any:
        time.sleep(0.4)  # the stream's start comes past the deadline (budget 0.2 s)
        opened.append(time.monotonic())
        return enter(self)

    ended: list[float] = []
    finish = fence.TrajectoryStream.finish

    def timed_finish(self: Any) -> None:
        ended.append(time.monotonic())
        finish(self)

    monkeypatch.setattr(fence.TrajectoryStream, "__enter__", slow_enter)
    monkeypatch.setattr(fence.TrajectoryStream, "finish", timed_finish)
    rep, _ = bout_against(avatar, budget_s=0.2, planner=Still())
    bout_over = time.monotonic()
    # ended when found late, ~0.4 s after it was asked to open; the bout went on for seconds
    assert len(opened) == 1 and len(ended) == 1
    assert ended[0] - opened[0] < 1.0 and bout_over - ended[0] > 1.0
    assert rep.detected and rep.late and not rep.streamed and not rep.ok, rep
    assert any(p.startswith("the parry cannot start in time") for p in rep.problems), rep
    assert not [p for p in rep.problems if p.startswith("the stream ")], rep
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    streams = [t for t in trajs if t["kind"] == "stream"]
    assert [t["n_points"] for t in streams] == [0], trajs
    assert streams[0]["state"] != "running", streams


def test_a_timely_parry_is_streamed_at_once_and_moves_at_its_deadline(avatar: Avatar) -> None:
    """The parry is streamed as soon as it is chosen (the old first version waited for the
    deadline to send anything: its test asserted a latency of the whole budget); the plan's
    t = 0 is still the deadline, so the motion itself starts then."""
    # a budget of 1.5 s: even a loaded machine's requests fit in it — this test is about
    # the path, not the timing
    rep, seen = bout_against(avatar, budget_s=1.5, planner=Still())
    assert rep.detected and rep.streamed and not rep.late, rep
    # it took guard first, and planned from there
    (scenario,) = seen
    assert scenario.start.joints_rad == pytest.approx(GUARD_JOINTS, abs=0.01)
    assert rep.decision_latency_s is not None and rep.decision_latency_s < 1.5
    assert rep.detection_t_s is not None
    assert rep.planned_parry_s == pytest.approx(rep.detection_t_s + 1.5 + 0.3)
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    assert [t["kind"] for t in trajs] == ["trajectory", "stream"]  # guard, then the chain
    assert trajs[-1]["state"] == "done", trajs[-1]
    # a still 'parry' with no riposte: the bout says so, and is not a success (the blade may
    # still meet the foil held at guard, late in the bout)
    assert any("no riposte" in p for p in rep.problems), rep.problems
    assert not rep.ok and rep.hit_s is None and rep.planned_hit_s is None


def test_a_full_collection_during_the_bout_does_not_stall_the_stream(avatar: Avatar) -> None:
    """A process holding millions of objects, whose full garbage collection holds the GIL
    longer than the Avatar's stream watchdog (0.25 s), collects again and again during the
    bout: the stream still runs to its end (this failed before :func:`steady_memory`: the
    watchdog halted the arm, "the stream ended with error", as in a CI run of 17 Dec 2026
    where the test process's own collection took that long)."""
    heap = [[i] for i in range(3_000_000)]
    t = time.perf_counter()
    gc.collect()
    pause = time.perf_counter() - t
    if pause < 0.3:
        pytest.skip(f"a full collection takes {pause:.3f} s here: too quick to stall the "
                    "stream past its watchdog")
    done = threading.Event()

    def collect() -> None:
        while not done.wait(0.05):
            gc.collect()

    collector = threading.Thread(target=collect)
    collector.start()
    try:
        rep, _ = bout_against(avatar, budget_s=1.5, planner=Still())
    finally:
        done.set()
        collector.join()
    del heap
    assert rep.detected and rep.streamed, rep
    assert not any(p.startswith("the stream ") for p in rep.problems), rep.problems
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    assert trajs[-1]["kind"] == "stream" and trajs[-1]["state"] == "done", trajs[-1]


def test_a_scene_left_frozen_at_its_horizon_is_not_a_start(avatar: Avatar) -> None:
    """A previous bout's scene stands at its horizon, its clock reading > 0: the brain waits
    for a clock that moves (this failed before: the bout ended at once, seeing nothing)."""
    data = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml").model_dump(mode="json")
    data["horizon_s"] = 0.2
    with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
        c.put("/scene", json=data)
        c.post("/scene/start")
        time.sleep(0.5)
        assert c.get("/scene").json()["t_s"] == pytest.approx(0.2)
    rep, _ = bout_against(avatar, budget_s=1.5, planner=Still())
    assert rep.detected and rep.streamed, rep


@pytest.mark.parametrize("r", ["0", "500"])
def test_a_bad_lattice_is_refused_before_anything_moves(
        r: str, capsys: pytest.CaptureFixture[str]) -> None:
    """The lattice is checked before the brain connects (the arm would take guard first)."""
    from brain.cli import main

    assert main(["fence", "--avatar", "http://127.0.0.1:9", "--r", r]) == 2
    err = capsys.readouterr().err
    assert "r" in err and "Traceback" not in err and "127.0.0.1:9" not in err


@pytest.mark.slow
def test_the_anytime_planner_fences_the_shipped_attack(avatar: Avatar) -> None:
    """The real planner (warmed first, as ``brain fence`` does before its first bout) over a
    real socket, at the shipped lattice r = K = 32 and a budget of 0.6 s (this test is about
    the path, not the latency: ``bench_fence`` has the figures): the parry is streamed at
    once, the riposte follows on the same stream before it runs out, and the Avatar plays
    the whole chain (~15 s), and PyBullet shows the planned parry, then the hit. (With the
    offline legs' 10 ms between the parry's contact and the riposte, the arm, 20-40 ms behind
    the plan, left before it reached the blade: the parry was missed in every run of 16 Dec;
    the live parry now holds ``LIVE_PARRY_HOLD_S``.)"""
    from brain.fence import make_planner

    with AvatarClient(avatar) as client:
        planner = make_planner(client.robot(), (0.3, 2.0), (32, 32))
    rep, _ = bout_against(avatar, budget_s=0.6, planner=planner)
    assert rep.detected and rep.streamed and not rep.late, rep
    assert rep.decision_latency_s is not None and rep.decision_latency_s < 0.6
    assert rep.riposte_s is not None and rep.planned_hit_s is not None, rep.problems
    assert rep.planned_parry_s is not None and rep.planned_parry_s < rep.planned_hit_s
    assert not any(p.startswith("the stream ") for p in rep.problems), rep.problems
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    assert [t["kind"] for t in trajs] == ["trajectory", "stream"]  # one stream: the chain
    assert trajs[-1]["state"] == "done", trajs[-1]
    # the stream ran past the planned hit: the riposte's points were played, not dropped
    assert rep.detection_t_s is not None
    print(f"anytime bout: latency {rep.decision_latency_s:.3f} s, planned parry "
          f"{rep.planned_parry_s:.3f} s / hit {rep.planned_hit_s:.3f} s; happened parry "
          f"{rep.parry_s} hit {rep.hit_s}; {rep.problems}")
    assert rep.ok and rep.parry_s is not None and rep.hit_s is not None, rep
    assert rep.parry_s < rep.hit_s


def _joint_points(q0: list[float], t0: float, n: int, wrist_step: float = 0.0
                  ) -> list[TrajectoryPoint]:
    """``n`` joint-space points every 10 ms after ``t0`` (s), from ``q0`` (shoulder, elbow,
    wrist), the wrist turning ``wrist_step`` rad at each."""
    return [TrajectoryPoint(t_s=t0 + 0.01 * (i + 1), joints_rad={
        "shoulder": q0[0], "elbow": q0[1], "wrist": q0[2] + wrist_step * (i + 1)})
        for i in range(n)]


def test_a_stream_switches_to_new_points_only_where_it_has_not_sent_yet(
        avatar: Avatar) -> None:
    """:meth:`TrajectoryStream.replace_after`, the switch a re-plan makes: refused at a
    point already sent (the arm has it), done at one still queued; the Avatar then plays the
    new points, and the stream, open again, ends when finished."""
    from brain.client import TrajectoryStream

    with AvatarClient(avatar) as client:
        q0 = [j.position_rad for j in client.joints()]
        with TrajectoryStream(client, space="joint") as stream:
            stream.push(_joint_points(q0, 0.0, 150))  # hold still for 1.5 s
            stream.finish()
            time.sleep(0.35)  # the points are sent about 0.2 s ahead: up to ~0.55 s
            assert not stream.replace_after(3, _joint_points(q0, 0.04, 5))  # t = 0.04 s: sent
            found = stream.switch_point(1.0)
            assert found is not None
            index, keep = found
            assert keep.t_s == pytest.approx(1.0, abs=0.011)
            with pytest.raises(ValueError, match=r"points\[0\]\.t_s"):
                stream.replace_after(index, _joint_points(q0, 0.5, 5))
            assert stream.replace_after(index, _joint_points(q0, keep.t_s, 20, 0.01))
            stream.finish()
        assert stream.error is None and stream.acks[-1].type == "done", stream.acks[-3:]
        wrist = next(j for j in client.joints() if j.name == "wrist")
        assert wrist.position_rad == pytest.approx(q0[2] + 0.2, abs=0.02)


def test_a_re_plan_ready_too_late_is_not_sent_and_the_chain_streamed_goes_on(
        avatar: Avatar) -> None:
    """Part 6 while re-planning: the feint's trigger comes, but the new parry takes longer
    than its take-over point allows (this double: 1 s against a 0.4 s budget): nothing of it
    is sent, the chain streamed is played to its end, and the bout says why."""

    class LateSecond(Still):
        hold_s, parry_at_s = 2.0, 1.5
        calls = 0

        def parry(self, scenario: Scenario, give_up_at: float | None = None) -> Any:
            LateSecond.calls += 1
            self.delay_s = 0.0 if LateSecond.calls == 1 else 1.0
            return super().parry(scenario)

    rep, seen = bout_against(avatar, SCENES / "feint.yaml", budget_s=0.4, planner=LateSecond())
    assert rep.detected and rep.streamed and rep.replan_triggers >= 1, rep
    assert len(seen) >= 2 and rep.switches == 0, rep
    assert any("ready too late" in p for p in rep.problems), rep.problems
    assert not any(p.startswith("the stream ") for p in rep.problems), rep.problems
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    assert [t["kind"] for t in trajs] == ["trajectory", "stream"]
    assert trajs[-1]["state"] == "done", trajs[-1]


@pytest.mark.slow
def test_an_attack_that_changes_course_is_re_planned_while_the_chain_streams(
        avatar: Avatar, tmp_path: Path) -> None:
    """Issue 16 parts 2 and 6 on a scene the brain has never seen (``feint.yaml``: the
    swing speeds up once under way): the observations leave the prediction, the brain plans
    a new parry from where the streamed chain will have the arm, and switches to it on the
    same stream where it can; the Avatar takes every point it is sent (speeds and limits
    checked there again) and plays the one stream to its end. Strict: the re-plan, the one
    stream, every trigger accounted for, the figure. The outcome — a switch, and the parry
    at the new plan's instant (without re-planning it met the blade 126 ms early in 6 of 6
    bouts) — is strict too since 17 Dec 2026: it held in 15 of 15 runs in a row on a quiet
    machine, and in every CI run before (it was an expected failure when it did not)."""
    from brain.fence import make_planner

    with AvatarClient(avatar) as client:
        planner = make_planner(client.robot(), (0.3, 2.0), (32, 32))
    png = tmp_path / "bout.png"
    rep, seen = bout_against(avatar, SCENES / "feint.yaml", png, budget_s=0.4, planner=planner)
    print("\n".join(rep.lines()))
    assert rep.detected, rep
    assert rep.streamed, rep
    assert rep.replan_triggers >= 1, rep
    assert rep.switches == len(rep.switched_at_s) and rep.switches <= 2
    followed = [p for p in rep.problems if p.startswith("a re-plan trigger")]
    assert rep.switches + len(followed) >= 1, rep.problems  # each trigger acted on, or why not
    # the new plans start from the streamed chain's own points, later than the first
    assert len(seen) >= 1 + rep.switches
    assert all(s.start.joints_rad != seen[0].start.joints_rad for s in seen[1:])
    assert not any(p.startswith("the stream ") for p in rep.problems), rep.problems
    with httpx.Client(base_url=avatar + "/v1") as c:
        trajs = c.get("/arm/trajectories").json()
    assert [t["kind"] for t in trajs] == ["trajectory", "stream"]  # one stream, switched
    assert trajs[-1]["state"] == "done", trajs[-1]
    # the bout's figure: observed, planned (each chain) and played
    image = matplotlib.image.imread(png)
    assert image.shape[0] > 400 and image.shape[1] > 900 and image.std() > 0.05
    # the re-planned parry made at its instant
    assert rep.switches >= 1 and rep.parry_s is not None and rep.planned_parry_s is not None, rep
    assert abs(rep.parry_s - rep.planned_parry_s) < 0.06, rep


def test_the_bout_is_told_to_the_page_as_it_goes(avatar: Avatar,
                                                  virtual_settings: Settings) -> None:
    """Issue 16 part 7: with a board, the Avatar's ``/v1/bout`` shows the bout the brain
    fences — watching while on guard, then the detection, the latency, the planned parry and
    the predicted blade from the detection on, and the outcome at the end — exactly the
    report's figures; the board never delays the stream (the latency is measured first)."""
    seen: list[dict[str, Any]] = []
    stop = threading.Event()

    def watch() -> None:
        with httpx.Client(base_url=avatar + "/v1", timeout=10) as c:
            while not stop.is_set():
                got = c.get("/bout").json()
                if got is not None and (not seen or got != seen[-1]):
                    seen.append(got)
                time.sleep(0.01)

    watcher = threading.Thread(target=watch)
    watcher.start()
    board = BoutBoard(avatar)
    try:
        rep, _ = bout_against(avatar, budget_s=1.5, planner=Still(), board=board)
    finally:
        board.close()
        time.sleep(0.1)
        stop.set()
        watcher.join(timeout=10)
    assert board.error is None and board.sent >= 3
    phases = [s["phase"] for s in seen]
    assert phases[0] == "watching" and phases[-1] == "over", phases
    assert "streamed" in phases, phases
    last = seen[-1]
    assert last["detection_t_s"] == rep.detection_t_s
    assert last["decision_latency_s"] == pytest.approx(rep.decision_latency_s, abs=1e-12)
    assert last["planned_parry_s"] == pytest.approx(rep.planned_parry_s, abs=1e-12)
    assert last["ok"] is False and last["problems"] == rep.problems
    assert last["predicted_kind"] == "arc"
    # the predicted blade from the detection to the planned parry, on the fitted arc: its
    # points stay 0.5 m apart (the shipped blade) and turn counter-clockwise
    pred = last["predicted_blade"]
    assert pred[0]["t_s"] == pytest.approx(rep.detection_t_s)
    assert pred[-1]["t_s"] == pytest.approx(rep.planned_parry_s)
    angles = np.unwrap([np.arctan2(*(np.subtract(*p["blade_m"][::-1]))[::-1]) for p in pred])
    assert (np.diff(angles) > 0).all(), angles
    for p in pred:
        assert np.hypot(*np.subtract(*p["blade_m"])) == pytest.approx(0.5, abs=1e-6)
    assert last["chain"] and last["chain"][0]["t_s"] == pytest.approx(
        rep.detection_t_s + 1.5)  # the chain's t = 0 is the deadline
    # the still 'parry' holds the arm where it stood, on guard to within its tracking: its
    # foil tip is the guard's, by the kinematics (the page once drew the wrist's joint angle
    # as the foil's direction: 33 cm off)
    guard = forward(virtual_settings.limb_model(), GUARD_JOINTS)
    assert last["chain"][0]["tip_m"] == pytest.approx(guard.tip, abs=0.01)


def test_a_board_that_cannot_post_never_stops_the_bout(avatar: Avatar,
                                                       capsys: pytest.CaptureFixture[str]
                                                       ) -> None:
    """An Avatar that refuses the annotations (here: a board pointed at a closed port) is told
    once on stderr; the bout runs and reports as without a board."""
    board = BoutBoard("http://127.0.0.1:9")
    try:
        rep, _ = bout_against(avatar, budget_s=1.5, planner=Still(), board=board)
    finally:
        board.close()
    assert rep.detected and rep.streamed, rep
    assert board.error is not None and board.sent == 0
    assert capsys.readouterr().err.count("the live page is not told of the bout") == 1


# ------------------------------------------------------------------ the lunge (issue 16 part 5)


class Lunging(Still):
    """:class:`Still`, refusing to parry on a scene whose subject stands still: with
    ``on_footwork`` False the other way round (a lunge that finds no parry)."""

    on_footwork = True

    def parry(self, scenario: Scenario, give_up_at: float | None = None) -> Any:
        if (scenario.footwork is not None) != self.on_footwork:
            time.sleep(self.delay_s)

            class NoParry:
                @staticmethod
                def trajectory() -> None:
                    return None
            return NoParry()
        return super().parry(scenario)


def _base_track(frames: list[Any]) -> tuple[np.ndarray, np.ndarray]:
    """``(scene times, base positions)`` of the telemetry frames that carry both."""
    rows = [(f.scene_t_s, f.base.position_m) for f in frames
            if f.scene_t_s is not None and f.base is not None]
    t, x = np.array(rows, dtype=float).T
    return t, x


def test_a_lunge_is_planned_with_the_chain_and_the_base_follows_it_on_the_scene_clock(
        avatar: Avatar) -> None:
    """``Bout(lunge=(0.10, 1.0))``: the parry is planned on the scene with the base's
    advance from the deadline (:func:`brain.footwork.lunge`), and the virtual base follows it
    on the scene clock: within 5 mm of the script at every telemetry frame (measured 2.1 mm
    over 65 frames: the ramps of 20 mm/s every 50 ms, the 10 ms ticks), at rest 0.10 m
    forward after it; the next bout brings it back to its start first."""
    from brain.footwork import lunge

    ran: list[Bout] = []
    rep, seen = bout_against(avatar, planner=Lunging(), budget_s=0.25, lunge=(0.10, 1.0),
                             ran=ran)
    assert rep.streamed and rep.lunge_m == 0.10 and rep.lunge_s == 1.0, rep
    assert rep.lunge_delay_s == 0.0
    assert seen and seen[0].footwork == lunge(0.10, 1.0), seen[0].footwork
    assert not any("base" in p for p in rep.problems), rep.problems
    assert rep.detection_t_s is not None
    deadline = rep.detection_t_s + rep.budget_s
    with AvatarClient(avatar) as client:
        state = client.base()
        assert not state.moving and state.position_m == pytest.approx(0.10, abs=2e-3)
        bout = Bout(client, 2, planner=Lunging(), lunge=(0.10, 1.0))
        bout._base_to_rest()  # as each bout with a lunge begins
        assert client.base().position_m == pytest.approx(0.0, abs=2e-3)
    # the base on the scene clock, against the script (the frames of the bout)
    script = lunge(0.10, 1.0, start_s=deadline)
    t, x = _base_track(ran[0].frames)
    during = (t > deadline - 0.1) & (t < deadline + 1.2)
    assert during.sum() > 30
    dev = np.abs(x[during] - np.interp(t[during], [f.t_s for f in script.frames],
                                      [f.offset_m for f in script.frames]))
    print(f"the base against the lunge: max deviation {dev.max() * 1e3:.1f} mm over "
          f"{during.sum()} frames")
    assert dev.max() < 0.005


def test_a_lunge_that_finds_no_parry_is_planned_standing(avatar: Avatar) -> None:
    """No parry with the lunge: the parry is planned again with the base still, the bout says
    so, and the base does not move. Both searches are bounded: they give up while the parry
    could still be streamed by the deadline (before the bound, a search finding nothing took
    0.84 s of the bout's 0.25)."""
    from brain.fence import OPEN_MARGIN_S, PARRY_RESERVE_S

    planner = Lunging()
    planner.on_footwork = False
    rep, seen, spy = _bout_spied(avatar, planner=planner, budget_s=0.25, lunge=(0.10, 1.0))
    assert [s.footwork is not None for s in seen] == [True, False]
    (began, lunging), (_, standing) = spy.give_ups
    assert lunging is not None and standing is not None
    assert standing == lunging  # the same instant: the standing search only if time is left
    # from the search's start: no later than the budget less the margins (the detection
    # frame came some ms before), and some time was left
    assert began < lunging <= began + 0.25 - OPEN_MARGIN_S - PARRY_RESERVE_S
    assert rep.streamed and rep.lunge_m is None, rep
    assert "no executable parry with the lunge: planned standing" in rep.problems
    with AvatarClient(avatar) as client:
        assert client.base().position_m == pytest.approx(0.0, abs=1e-6)


def test_a_lunge_that_finds_no_parry_by_the_deadline_sends_nothing(avatar: Avatar) -> None:
    """No parry with the lunge, and the deadline has passed: nothing is planned standing,
    nothing is sent, the bout is late and says why."""
    planner = Lunging()
    planner.on_footwork = False
    planner.delay_s = 0.3  # each parry stage: past the 0.25 s budget
    rep, seen = bout_against(avatar, planner=planner, budget_s=0.25, lunge=(0.10, 1.0))
    assert [s.footwork is not None for s in seen] == [True]
    assert rep.late and not rep.streamed and rep.lunge_m is None, rep
    assert any("too late to plan standing" in p for p in rep.problems), rep.problems


def test_a_lunge_the_base_cannot_follow_is_refused_before_anything_moves(
        avatar: Avatar, capsys: pytest.CaptureFixture[str]) -> None:
    from brain.cli import main

    # 0.5 m in 0.8 s needs 3.1 m/s² of a base that has 0.5 (config/virtual.toml)
    assert main(["fence", "--avatar", avatar, "--lunge", "0.5,0.8", "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert "--lunge: 0.5 m over 0.8 s" in err and "Traceback" not in err, err
    for bad in ("0.1", "a,b", "-0.1,1", "0.1,0", "0.1,1,-0.2", "0.1,1,0,0"):
        with pytest.raises(SystemExit) as exit_:
            main(["fence", "--avatar", avatar, "--lunge", bad])
        assert exit_.value.code == 2
        err = capsys.readouterr().err
        assert "--lunge" in err and "Traceback" not in err, (bad, err)
    with httpx.Client(base_url=avatar + "/v1") as c:
        assert c.get("/arm/trajectories").json() == []  # nothing moved
