"""`brain strategy` and `brain memory` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from brain.cli import main
from protocol.messages import ChainTrajectoryMsg
from tests.conftest import CONFIG, REPO

BIN = Path(sys.executable).parent
SCENARIO = str(CONFIG / "scenarios" / "parry-riposte.yaml")


def brain(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / "brain"), *args], capture_output=True, text=True,
                          cwd=REPO, timeout=600)


@pytest.mark.slow
def test_strategy_json_and_figures(tmp_path: Path) -> None:
    res = brain("strategy", SCENARIO, "--sample", "60", "--preset", "closing", "--json",
                "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["d1"] == 60 and out["motivation"] == {"imminence": 1.0, "lethality": 1.0,
                                                     "versatility": 0.0}
    kinds = [m["kind"] for m in out["chain"]["motifs"]]
    assert kinds == ["defence", "attack"]
    for f in ("strategy-maps.png", "strategy-fitness.png", "strategy-semantics.png",
              "chain.gif", "chain.json"):
        assert (tmp_path / f).stat().st_size > 1000, f


def test_strategy_bad_options_are_messages() -> None:
    res = brain("strategy", SCENARIO, "--steps", "5")
    assert res.returncode == 2
    assert "--steps: 5: a chain has 1 to 4 motifs" in res.stderr and "Traceback" not in res.stderr
    res = brain("strategy", SCENARIO, "--steps", "3", "--beam", "0")
    assert res.returncode == 2 and "--beam: 0" in res.stderr
    res = brain("strategy", SCENARIO, "--motivation", "speed=1")
    assert res.returncode == 2 and "'speed=1' is not imm=W" in res.stderr


def test_strategy_direct_attack(tmp_path: Path) -> None:
    res = brain("strategy", str(CONFIG / "scenarios" / "static-target.yaml"), "--steps", "1",
                "--out", str(tmp_path))
    assert res.returncode == 0, res.stderr
    assert "a direct attack from the first map" in res.stdout
    assert "chain      a1 (" in res.stdout and "fitness    F =" in res.stdout
    # no D1 to draw: the chain's animation and trajectory only
    assert sorted(p.name for p in tmp_path.iterdir()) == ["chain.gif", "chain.json"]
    traj = json.loads((tmp_path / "chain.json").read_text())
    assert traj["parry_times_s"] == [] and traj["hit_time_s"] > 0


@pytest.mark.slow
def test_memory_learn_then_recall(tmp_path: Path) -> None:
    db = str(tmp_path / "m.db")
    res = brain("memory", "learn", SCENARIO, "--sample", "40", "--db", db)
    assert res.returncode == 0, res.stderr
    assert "learned    parry-riposte" in res.stdout
    res = brain("memory", "recall", "parry-riposte", "--attributes", "IV", "--db", db,
                "--out", str(tmp_path / "traj.json"))
    assert res.returncode == 0, res.stderr
    assert "recalled   parry-riposte: chain for IV" in res.stdout
    # the wire format, shaped like ROS trajectory_msgs/JointTrajectory, validated by its model
    traj = ChainTrajectoryMsg.model_validate_json((tmp_path / "traj.json").read_text())
    assert traj.joint_names == ["shoulder", "elbow", "wrist"] and len(traj.points) > 100
    assert all(len(p.positions) == 3 for p in traj.points)
    assert len(traj.parry_times_s) == 1 and traj.parry_times_s[0] < traj.hit_time_s
    # by the scenario file, too
    res = brain("memory", "recall", SCENARIO, "--attributes", "VI", "--db", db)
    assert res.returncode == 0, res.stderr
    res = brain("memory", "recall", "lunge", "--attributes", "I", "--db", db)
    assert res.returncode == 1 and "'lunge' has not been learned" in res.stderr


def test_run_camera_needs_an_output_directory(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", str(CONFIG / "scenarios" / "parry-riposte.yaml"), "--avatar",
                 "http://127.0.0.1:9", "--camera"]) == 2
    assert "--camera: the run's figure needs --out DIR" in capsys.readouterr().err
