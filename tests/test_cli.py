"""The console scripts: they run, and bad input gives a message and a non-zero exit."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import CONFIG, REPO

BIN = Path(sys.executable).parent


def run(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([str(BIN / args[0]), *args[1:]], capture_output=True, text=True,
                          cwd=REPO, timeout=120)


def test_brain_limb_inverse_kinematics_json() -> None:
    res = run("brain", "limb", "--hand", "0.15", "0.15", "--alpha", "0.2", "--json")
    assert res.returncode == 0, res.stderr
    out = json.loads(res.stdout)
    assert out["joints_rad"]["elbow"] == pytest.approx(1.5707963, abs=1e-6)
    assert out["points_m"]["hand"] == pytest.approx([0.15, 0.15], abs=1e-12)


def test_brain_limb_unreachable_is_a_message_not_a_traceback() -> None:
    res = run("brain", "limb", "--hand", "0.5", "0.0")
    assert res.returncode == 2
    assert res.stderr.strip() == ("brain: error: hand: hand (0.5, 0) m is beyond reach 0.3 m "
                                  "(distance 0.5 m)")


def test_avatar_server_check_and_bad_settings(tmp_path: Path) -> None:
    res = run("avatar-server", "--settings", str(CONFIG / "poppy-torso.toml"), "--check")
    assert res.returncode == 0 and "mode robot" in res.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text((CONFIG / "virtual.toml").read_text().replace("mode = \"virtual\"",
                                                                 "mode = \"dream\""))
    res = run("avatar-server", "--settings", str(bad), "--check")
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert f"{bad}: avatar.mode: Input should be 'virtual' or 'robot'" in res.stderr


def test_brain_scene_draws_the_workspace_and_the_hand_space(tmp_path: Path) -> None:
    res = run("brain", "scene", str(CONFIG / "scenarios" / "parry-riposte.yaml"), "--out",
              str(tmp_path), "--times", "0.3", "0.5", "--r", "10", "--k", "8")
    assert res.returncode == 0, res.stderr
    names = {"workspace.png", "handspace_t0.300.png", "handspace_t0.500.png",
             "handspace_union.png", "extension.png"}
    assert {p.name for p in tmp_path.iterdir()} == names
    for name in names:
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000, name
    assert "lattice r = 10, K = 8" in res.stdout


def test_brain_scene_bad_input_is_a_message(tmp_path: Path) -> None:
    res = run("brain", "scene", str(CONFIG / "scenarios" / "parry-riposte.yaml"), "--out",
              str(tmp_path), "--times", "5.0")
    assert res.returncode == 2
    assert "--times[0]: 5.0 s lies outside [0, 4.0] s" in res.stderr
    res = run("brain", "scene", str(tmp_path / "missing.yaml"), "--out", str(tmp_path))
    assert res.returncode == 2 and "no such scenario file" in res.stderr
