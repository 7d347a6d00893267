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
    # the one lattice check of every command (a review found figures skipped it)
    for r in ("1", "500"):
        assert main(["figures", "3", "--r", r, "--k", r]) == 2
        assert f"lattice r: {r} must be" in capsys.readouterr().err


@pytest.mark.slow
def test_figure_6a_is_chosen_through_its_attributes(tmp_path: object,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    """Issue 14 item 5: Figure 6A's chain is the one the attribute query picks, and says which
    attributes it has; a query no motif answers is a message, not a figure of another chain.
    ~10 s on 2 loaded cores."""
    from pathlib import Path

    from brain.figures import _figure6a
    from brain.planning import make_lattice, plan_two_step

    out = Path(str(tmp_path))
    sc = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    lat = make_lattice(sc, 16, 16)
    res = plan_two_step(sc, lattice=lat, sample=12)
    ev = res.evaluation
    assert ev is not None
    rep = _figure6a(sc, lat, res, out, "opening", "IL")
    chain = rep["chain"]
    assert chain is not None and {"I", "L"} <= set(chain["parry_attributes"])
    # the chosen parry is a cell of D1 whose own label has I and L
    i = [tuple(int(v) for v in c) for c in res.d1].index(tuple(chain["parry_cell"]))
    assert {"I", "L"} <= set(res.attributes[i])
    assert rep["candidates"] == sum(1 for a, n in zip(res.attributes, ev.features.n_attacks,
                                                      strict=True) if "I" in a and "L" in a
                                    and n > 0)
    assert (out / "fig6a-chain.png").stat().st_size > 5_000
    # every motif here has L and V, so no real query is empty: the evaluation's answer to the
    # query is patched to "none" to check the message and that no other chain is drawn
    monkeypatch.setattr(type(ev), "allowed", lambda self, q: np.zeros(len(self.d1), bool))
    (out / "fig6a-chain.png").unlink()
    none = _figure6a(sc, lat, res, out, "opening", "IL")
    assert none["chain"] is None and not (out / "fig6a-chain.png").exists()
    assert none["error"] == "no motif of D1 (12 motifs) with a riposte has the attributes IL"
    # no parry of the query executes: the report says why, one line per check with its count
    # (as `brain strategy` does), not only that none did
    monkeypatch.undo()
    from brain.planning import chooser
    from brain.planning.legs import CHECKS, Rejection
    ev.legs.clear()
    ev.choices.clear()
    monkeypatch.setattr(chooser, "extend", lambda ctx, parent, cell: Rejection(
        "parry", cell, "contact", "patched: no parry meets the blade"))
    failed = _figure6a(sc, lat, res, out, "opening", "IL")
    n = rep["candidates"]
    assert failed["chain"] is None and failed["error"].startswith(f"none of the {n} best")
    assert f"{n} × parry: {CHECKS['contact']}" in failed["why_none"]
    assert failed["why_none"][0].startswith("12 cells in D1, ")


def test_brain_figures_refuses_a_bad_attribute_query(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    assert main(["figures", "6a", "--require", "IX", "--r", "4", "--k", "4",
                 "--out", "/nonexistent"]) == 2
    assert "'X' is not one of I (imminence), L (lethality), V (versatility)" \
        in capsys.readouterr().err


def test_camera_frames_sizes_come_from_the_png(tmp_path: object) -> None:
    import io

    import matplotlib.image as mpimg

    from brain.camera import decode_png, png_size

    buf = io.BytesIO()
    mpimg.imsave(buf, np.zeros((36, 64, 3), np.uint8), format="png")
    data = buf.getvalue()
    assert png_size(data) == (64, 36) and decode_png(data).shape[:2] == (36, 64)
    for bad in (b"", b"GIF89a" + data[6:], data[:12] + b"IDAT" + data[16:]):
        with pytest.raises(ValueError, match="not a PNG"):
            png_size(bad)
