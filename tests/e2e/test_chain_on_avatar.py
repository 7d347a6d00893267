"""A chain of three motifs on the Avatar: `brain run --steps 3` parries the opponent's attack,
parries its renewed attack, then ripostes. The Avatar records both parries and the hit."""

from __future__ import annotations

import json
from pathlib import Path

import httpx
import pytest

from tests.e2e.test_end_to_end import _avatar_server, _brain_run


@pytest.mark.slow
def test_two_parries_then_the_riposte_happen_on_the_avatar(tmp_path: Path) -> None:
    with _avatar_server() as url:
        # the whole of D1: samples of 60 or 100 cells find no chain about as often as one
        brain = _brain_run("renewed-attack.yaml", url, tmp_path, "--steps", "3", "--beam", "2")
        assert brain.returncode == 0, brain.stdout + brain.stderr
        assert "the planned 2 parries and riposte happened in the simulation" in brain.stdout
        scene = httpx.get(url + "/v1/scene", timeout=5).json()
        # the opponent goes on attacking after the riposte, and its blade may come onto the
        # foil at rest: any parry after the hit is not the plan's
        p1, p2 = scene["parry_times_s"][:2]
        # the renewed attack comes 0.5 s after the first parry (the scene clock is a sum of
        # 10 ms ticks: 1.59 - 1.09 may come out 1e-15 short of 0.5)
        assert p2 - p1 >= 0.5 - 1e-9
        events = httpx.get(url + "/v1/events", timeout=5).json()
        hit = next(e for e in events if e["kind"] == "attack")
        assert hit["t_s"] > p2 and hit["object"] == "body"
        assert all(t > hit["t_s"] for t in scene["parry_times_s"][2:])
        assert not [e for e in events if e["kind"] == "hit" and e["seq"] < hit["seq"]]
        outcome = json.loads((tmp_path / "outcome.json").read_text())["outcome"]
        assert outcome["ok"] is True and len(outcome["parries"]) == 2
        assert len(outcome["planned_parries_s"]) == 2
        for (planned, got) in zip(outcome["planned_parries_s"], (p1, p2), strict=True):
            assert abs(got - planned) < 0.05  # within the Avatar's tracking lag
