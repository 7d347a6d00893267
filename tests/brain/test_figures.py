"""The scenarios of the paper's figures and the ``brain figures`` command (issue 14)."""

from __future__ import annotations

import numpy as np
import pytest

from brain import gcm
from brain.cli import main
from brain.handspace import occupancy as rasterised
from brain.lattice import Lattice
from protocol.scenario import load_scenario
from tests.conftest import CONFIG


def _first_attack(scenario: object, r: int) -> float:
    lat = Lattice(scenario.limb_model(), r=r, k=r)  # type: ignore[attr-defined]
    occ = rasterised(scenario, lat)  # type: ignore[arg-type]
    hand, alpha = gcm.scenario_start(scenario, lat.limb)
    m = gcm.compute_map(lat, occ, scenario.speeds,  # type: ignore[attr-defined]
                        gcm.start_cell_of(lat, hand, alpha))
    assert m.attack.any()
    return float(np.nanmin(m.arrival[m.attack]))


def test_the_attack_of_figure_3d_must_go_around_the_blade() -> None:
    # around-the-blade is static-target with a still blade in front of the body: the attack
    # set exists, but the direct lunge is cut off, so the earliest attack comes much later
    sc = load_scenario(CONFIG / "scenarios" / "around-the-blade.yaml")
    no_blade = sc.model_copy(update={"objects": sc.objects.model_copy(update={"blade": None})})
    with_blade, direct = _first_attack(sc, 16), _first_attack(no_blade, 16)
    assert with_blade > direct + 0.2


def test_brain_figures_refuses_bad_input(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["figures", "7", "--out", "/nonexistent"]) == 2
    assert "figures: 7 not among 3, 5, 6a" in capsys.readouterr().err
    assert main(["figures", "3", "--fig3-scenario", "nowhere", "--r", "4", "--k", "4",
                 "--out", "/nonexistent"]) == 2
    assert "scenario: 'nowhere'" in capsys.readouterr().err
    assert main(["figures", "3", "--r", "1"]) == 2
    assert "--r 1" in capsys.readouterr().err
