"""Lazy labels (issue 16 part 3, issue 14 A): the march that labels each cell when it accepts
it (``fast.march(scene=...)``, :class:`brain.handspace.occupancy.LazyScene`) must give what the
eager occupancy of the whole lattice, then the march, gives — identically, on every shipped
scenario and the test scenes, from several start cells and times, after parries, with the
instant test (window 0) and the swept one (window None). The eager path is the reference."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from brain.gcm import fast, scenario_start, spacing, start_cell_of
from brain.handspace.occupancy import lazy_scene, occupancy
from brain.lattice import Lattice, Occupancy
from brain.planning.context import REACTION_START_S, shifted
from brain.planning.evaluation import lethality_at
from protocol.scenario import Scenario, load_scenario
from tests.conftest import CONFIG

SCENES = Path(__file__).resolve().parent / "scenes"
SCENARIOS = sorted((CONFIG / "scenarios").glob("*.yaml")) + sorted(SCENES.glob("*.yaml"))
R = 12


def _starts(sc: Scenario, lat: Lattice, n: int = 2) -> list[tuple[int, int, int]]:
    """The scenario's λ0 and ``n`` seeded feasible cells."""
    first = start_cell_of(lat, *scenario_start(sc, lat.limb))
    idx = np.argwhere(lat.feasible)
    rng = np.random.default_rng(len(sc.name))
    others = [tuple(int(v) for v in idx[i]) for i in rng.choice(len(idx), n, replace=False)]
    return [first, *others]  # type: ignore[list-item]


def _parry_instant(sc: Scenario) -> float:
    """A parry instant in the blade's window (the middle), else mid-horizon."""
    blade = sc.objects.blade
    if blade is not None:
        return 0.5 * (blade.window_s[0] + min(blade.window_s[1], sc.horizon_s))
    return 0.5 * sc.horizon_s


def _compare(lat: Lattice, sc: Scenario, occ: Occupancy, lazy: object, t0: float,
             starts: list[tuple[int, int, int]]) -> int:
    """March eagerly and lazily from each start at ``t0`` with both windows; assert the
    results identical, cell for cell both ways; returns the cells reached in all."""
    h_hand, h_alpha = spacing(lat, sc.speeds)
    csr = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    reached = 0
    for start in starts:
        for window in (0.0, None):
            ge, le, ae = fast.march(lat.feasible, h_hand, h_alpha, start, t0=t0,
                                    t_max=occ.horizon - t0, occupancy=csr, window=window)
            gl, ll, al = fast.march(lat.feasible, h_hand, h_alpha, start, t0=t0,
                                    t_max=occ.horizon - t0, scene=lazy, window=window)
            where = f"{sc.name} from {start} at t0 = {t0} s, window {window}"
            assert ae == al, where
            assert np.array_equal(ge, gl), where  # inf where unreached, on both sides
            assert np.array_equal(le, ll), where
            reached += int(np.isfinite(ge).sum())
            # the point lookups of the legs and the lethality of the evaluation, at every
            # reached cell's arrival and at other times
            flat = np.flatnonzero(np.isfinite(ge.ravel()) & lat.feasible.ravel())
            rng = np.random.default_rng(len(flat))
            times = np.concatenate([t0 + ge.ravel()[flat],
                                    rng.uniform(t0, occ.horizon, len(flat))])
            cells = np.concatenate([flat, flat])
            labels, _ = lazy.points(cells, times)  # type: ignore[attr-defined]
            eager = np.array([fast.occupied_label(*csr, int(c), float(t))
                              for c, t in zip(cells, times, strict=True)])
            assert np.array_equal(labels, eager), where
            lz = np.nan_to_num(lazy.lethality_at(cells, times), nan=0.0)  # type: ignore
            assert np.array_equal(lz, lethality_at(occ, cells, times)), where
    return reached


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_lazy_march_is_the_eager_march(path: Path) -> None:
    """First maps at t0 = 0 and later, and the map after one parry and after two (the scene
    from just after the last, as the planner's reaction occupancies), shifted too."""
    sc = load_scenario(path)
    lat = Lattice(sc.limb_model(), R, R)
    starts = _starts(sc, lat)
    reached = 0
    for t0 in (0.0, 0.35 * sc.horizon_s):
        occ = occupancy(sc, lat, horizon=t0 + sc.horizon_s)
        reached += _compare(lat, sc, occ, lazy_scene(sc, lat, horizon=t0 + sc.horizon_s), t0,
                            starts)
    tp = _parry_instant(sc)
    for parries in ((tp,), (tp, tp + 0.3)):
        last = parries[-1]
        kw = {"parry_time": parries, "t_from": last + REACTION_START_S,
              "horizon": last + sc.horizon_s}
        occ = occupancy(sc, lat, **kw)  # type: ignore[arg-type]
        lazy = lazy_scene(sc, lat, **kw)  # type: ignore[arg-type]
        reached += _compare(lat, sc, occ, lazy, last, starts)
        # one reaction occupancy serves later parries shifted (ReactionOccupancies.at)
        reached += _compare(lat, sc, shifted(occ, 0.37), lazy.shifted(0.37), last + 0.37,
                            starts[:1])
    assert reached > 0


def test_the_jumping_blade_is_met_lazily_where_the_eager_march_meets_it() -> None:
    """The adversarial scene: a blade at 40 rad/s jumps many cells per wave step. The lazy
    march freezes exactly the cells the eager one does — the defence and hit cells of the
    swept test included, so the lazy path tunnels no more than the eager one."""
    sc = load_scenario(SCENES / "jumping-blade.yaml")
    lat = Lattice(sc.limb_model(), 16, 16)
    occ = occupancy(sc, lat)
    lazy = lazy_scene(sc, lat)
    h_hand, h_alpha = spacing(lat, sc.speeds)
    start = start_cell_of(lat, *scenario_start(sc, lat.limb))
    csr = (occ.offsets, occ.t_start, occ.t_end, occ.label)
    for window in (0.0, None):
        ge, le, _ = fast.march(lat.feasible, h_hand, h_alpha, start, occupancy=csr,
                               window=window, t_max=sc.horizon_s)
        gl, ll, _ = fast.march(lat.feasible, h_hand, h_alpha, start, scene=lazy,
                               window=window, t_max=sc.horizon_s)
        assert np.array_equal(ge, gl) and np.array_equal(le, ll)
        blade_cells = np.isin(le, (2, 3)) & np.isfinite(ge)
        assert blade_cells.any(), "the blade should freeze some cells"


def test_march_refuses_an_occupancy_and_a_scene_together() -> None:
    sc = load_scenario(CONFIG / "scenarios" / "static-target.yaml")
    lat = Lattice(sc.limb_model(), 8, 8)
    occ = occupancy(sc, lat)
    start = start_cell_of(lat, *scenario_start(sc, lat.limb))
    with pytest.raises(ValueError, match="not both"):
        fast.march(lat.feasible, 0.1, 0.1, start, scene=lazy_scene(sc, lat),
                   occupancy=(occ.offsets, occ.t_start, occ.t_end, occ.label))
    other = Lattice(sc.limb_model(), 9, 8)
    with pytest.raises(ValueError, match="scene"):
        fast.march(other.feasible, 0.1, 0.1, (9, 9, 4), scene=lazy_scene(sc, lat))
