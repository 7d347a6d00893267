"""The issue-17 benchmarks run against a real ``avatar-server`` for a second and print their
figures (no timing is asserted: figures go to ``make bench``); wrk's output is parsed right;
the Python load generator (used where wrk is missing) counts its requests and their answers."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from bench import _load, bench_loop, bench_pypot
from bench.bench_server import _serve

REPO = Path(__file__).resolve().parents[1]

WRK_OUTPUT = """Running 5s test @ http://127.0.0.1:8000/v1/joints/shoulder
  2 threads and 8 connections
  Thread Stats   Avg      Stdev     Max   +/- Stdev
    Latency     4.61ms    3.02ms  41.20ms   91.99%
    Req/Sec     0.90k   120.00     1.10k    70.50%
  Latency Distribution
     50%    3.95ms
     75%    4.80ms
     90%    6.51ms
     99%    1.02s
  8990 requests in 5.01s, 2.10MB read
  Non-2xx or 3xx responses: 12
Requests/sec:   1794.41
Transfer/sec:    429.42KB
"""


def test_parse_wrk() -> None:
    load = _load.parse_wrk(WRK_OUTPUT)
    assert load.requests_per_s == pytest.approx(1794.41)
    assert load.p50_s == pytest.approx(3.95e-3)
    assert load.p99_s == pytest.approx(1.02)
    assert load.non_2xx == 12
    no_errors = WRK_OUTPUT.replace("  Non-2xx or 3xx responses: 12\n", "").replace(
        "99%    1.02s", "99%  850.00us")
    assert _load.parse_wrk(no_errors).non_2xx == 0
    assert _load.parse_wrk(no_errors).p99_s == pytest.approx(850e-6)


@pytest.fixture(scope="module")
def avatar() -> object:
    server = [str(Path(bench_loop.sys.executable).parent / "avatar-server"),
              "--log-level", "warning", "--settings", str(REPO / "config" / "virtual.toml")]
    with _serve(server, "/v1/health") as url:
        yield url


def test_python_load_generator_counts(avatar: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(_load, "wrk_path", lambda: None)
    with _load.start(avatar, "/v1/joints/shoulder", 2, 1.0) as run:
        reads = run.result()
    with _load.start(avatar, "/v1/joints/wrist", 2, 1.0,
                     ({"position_rad": 0.2}, {"position_rad": 0.4})) as run:
        goals = run.result()
    with _load.start(avatar, "/v1/joints/nope", 1, 1.0) as run:
        missing = run.result()
    for load in (reads, goals, missing):
        assert load.tool == "python"
        assert load.requests_per_s > 0
        assert 0 < load.p50_s <= load.p99_s
    assert reads.non_2xx == 0 and goals.non_2xx == 0
    assert missing.non_2xx > 0  # a 404 is counted, not taken for a success


def test_bench_pypot_skips_without_its_venv(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(bench_pypot, "VENV", tmp_path / "no-venv")
    monkeypatch.setattr(bench_pypot, "SEQUENTIAL", 30)
    bench_pypot.main(["--seconds", "1"])
    out = capsys.readouterr().out
    assert "pypot skipped: pypot is not installed in" in out
    assert "one client, sequential, read one joint: p50 / p99 |" in out
    assert out.count("| skipped |") == 8  # four figures, each design (process, thread)
    assert not (tmp_path / "no-venv").exists()  # nothing installed unless asked


@pytest.mark.slow
def test_bench_loop_prints_its_figures(capsys: pytest.CaptureFixture[str]) -> None:
    # both designs in the same run (issue 17): the loop a thread, and a process of its own;
    # robot mode only, for time (virtual mode: the flood test below, and tests/server)
    # (the kernel's tty workers as they are, for time; the bench measures both by default)
    bench_loop.main(["--seconds", "1", "--modes", "robot", "--tty-workers", "default"])
    out = capsys.readouterr().out
    assert out.count("robot mode (config/poppy-torso.toml") == 2
    assert out.count("the loop a thread of the web server") == 1
    assert out.count("the loop in a process of its own") == 1
    assert out.count("the kernel's workers at their default priority") == 2
    assert out.count("control period over") == 6  # idle + two loaded phases, two designs
    assert out.count("telemetry, 10 clients at 100 Hz") == 4
    assert len(re.findall(r"trajectory stream: \d+ points", out)) == 2
    assert "client failures" not in out


def test_bench_loop_refuses_an_unknown_tty_workers_value(capsys: pytest.CaptureFixture[str]
                                                         ) -> None:
    with pytest.raises(SystemExit) as exit_:
        bench_loop.main(["--modes", "robot", "--tty-workers", "default,fif"])
    assert exit_.value.code == 2
    assert "--tty-workers: fif is none of default, fifo" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_robot_mode_prints_its_figures(capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    """Every server it starts starts: robot mode refused the settings it wrote for the loop
    flat out (``realtime = false``) from 16 Dec 2026, and ``make bench`` stopped there ("did
    not start") until this test was written."""
    from bench import bench_robot_mode

    monkeypatch.setattr(bench_robot_mode, "PHASE_S", 0.5)
    monkeypatch.setattr(bench_robot_mode, "LATENCY_TRIALS", 3)
    bench_robot_mode.main()
    out = capsys.readouterr().out
    assert out.count("tick period, real time") == 4, out
    assert len(re.findall(r"loop flat out \(2000 Hz asked\), during a trajectory: +\d+ "
                          r"ticks/s", out)) == 2, out
    assert out.count("command-to-telemetry: median") == 2, out


@pytest.mark.slow
def test_bench_loop_prints_the_read_flood_phase(capsys: pytest.CaptureFixture[str]) -> None:
    """``--flood`` (issue 18 item 9, docs/load.md): the read and ping flood of
    tests/server/read_flood.py, with the stream's largest gap between acknowledgements; over
    the control process, whose stream watchdog reads the client's socket from its own process
    (the thread's is tests/server/test_read_load.py's)."""
    bench_loop.main(["--seconds", "1", "--modes", "virtual", "--flood", "--designs", "process"])
    out = capsys.readouterr().out
    assert out.count("control period over") == 4  # idle + three loaded phases
    assert re.search(r"read flood: \d+ reads/s answered", out), out
    assert out.count("largest gap between its acks") == 2
    assert "client failures" not in out


def test_bench_memory_prints_the_index_and_the_storage(capsys: pytest.CaptureFixture[str],
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    from bench import bench_memory

    monkeypatch.setenv("BENCH_MEMORY_N", "2000")
    monkeypatch.setenv("BENCH_MEMORY_DB_N", "50")
    monkeypatch.setenv("BENCH_RECALL_N", "0")  # the held-out part plans for minutes
    monkeypatch.setenv("BENCH_SCALE_N", "2")
    monkeypatch.setenv("BENCH_SCALE_R", "6")
    bench_memory.main()
    out = capsys.readouterr().out
    assert "scaling: 2 situations of arcs-and-thrusts at r = K = 6" in out
    assert "speed-up 1 → 2 cores x" in out and "the engine's overhead" in out
    assert "index n =   2,000: nearest 8 in" in out and "plain Python sort" in out
    assert "memory n = 50: written" in out and "(50 rows;" in out


@pytest.mark.slow
def test_bench_reflex_prints_both_beside_each_other(
        capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        tmp_path: Path) -> None:
    """A memory of one live situation (the shipped attack at r = K = 16) and three bouts
    (~60 s): the lines are there, and the shipped attack is recalled from itself."""
    from bench import bench_reflex
    from brain.memory import SemanticMemory
    from brain.reflex import learn_live_situation
    from protocol.scenario import Scenario, load_scenario

    data = load_scenario("config/scenarios/parry-riposte.yaml").model_dump(mode="json")
    data["lattice"] = {"r": 16, "k": 16}
    record = learn_live_situation(Scenario.model_validate(data),
                                  joint_speed_limits=bench_reflex.LIMITS)
    assert record is not None
    db = tmp_path / "live.db"
    with SemanticMemory(db) as mem:
        mem.learn(record)
    monkeypatch.setenv("BENCH_REFLEX_DB", str(db))
    monkeypatch.setenv("BENCH_FENCE_N", "1")
    bench_reflex.main()
    out = capsys.readouterr().out
    assert "reflex: 1 live situations, their chains read in" in out
    assert out.count("; planner parry ") == 3, out
    assert "parry-riposte: reflex" in out and "recalled parry-riposte @live0.250" in out, out
    assert "reflex: a whole chain recalled in" in out and "of 3 bouts" in out
    assert "baseline, the anytime planner alone: parry ready" in out


def test_bench_smoothing_prints_both_motions_within_the_limits(
        capsys: pytest.CaptureFixture[str]) -> None:
    from bench import bench_smoothing

    bench_smoothing.main()
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2
    for line in lines:
        # "... jerk-limited A, J, ..." : the peaks over their limits, at most 1 (3 decimals)
        a, j = re.search(r"jerk-limited ([\d.]+), ([\d.]+),", line).groups()  # type: ignore[union-attr]
        assert float(a) <= 1.0005 and float(j) <= 1.0005, line
        baseline = re.search(r"\(baseline\) ([\d.]+),", line).group(1)  # type: ignore[union-attr]
        assert float(baseline) > 10, line
