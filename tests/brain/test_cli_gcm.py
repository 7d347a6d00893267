"""`brain gcm`: the map of a scenario from the command line."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from brain import gcm
from brain.cli import main
from tests.conftest import CONFIG

EMPTY = str(CONFIG / "scenarios" / "empty.yaml")


def test_gcm_prints_a_summary_and_saves_the_map(tmp_path: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "map.npz"
    assert main(["gcm", EMPTY, "--r", "8", "--k", "8", "--save", str(out)]) == 0
    text = capsys.readouterr().out
    for word in ("lattice", "reached", "|A|", "|D|", "time", "saved"):
        assert word in text
    m = gcm.load_map(out)
    assert m.lattice.r == 8 and m.lattice.k == 8 and m.reached.sum() > 0


def test_gcm_json_and_figures(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gcm", EMPTY, "--r", "8", "--k", "8", "--json", "--solver", "wave",
                 "--plot", str(tmp_path)]) == 0
    data = json.loads(capsys.readouterr().out)
    assert data["solver"] == "wave" and data["r"] == 8 and data["attack"] == 0
    assert data["info"]["front_speed_hand"] < data["info"]["continuum_speed_hand"]
    assert np.isfinite(data["max_arrival_s"])
    for name in ("gcm-wave.png", "gcm-trajectories.png", "gcm-unfoldings.png"):
        assert (tmp_path / name).stat().st_size > 10_000


def test_gcm_reports_a_bad_file_in_one_line(tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["gcm", str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("brain: error:") and "no such scenario file" in err
    assert len(err.strip().splitlines()) == 1


def test_gcm_on_a_scenario_with_objects_needs_the_occupancy(
        capsys: pytest.CaptureFixture[str]) -> None:
    import importlib.util

    rc = main(["gcm", str(CONFIG / "scenarios" / "parry-riposte.yaml"), "--r", "24", "--k",
               "24", "--json"])
    if importlib.util.find_spec("brain.handspace") is None:
        assert rc == 2 and "brain.handspace" in capsys.readouterr().err
    else:
        assert rc == 0
        data = json.loads(capsys.readouterr().out)
        assert data["defence"] > 0 and data["attack"] > 0
