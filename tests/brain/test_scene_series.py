"""The vectorised scene (``protocol.scenario.scene_series``) against the scene one instant at a
time (``scene_relative_to_shoulder``, the reference), and ``classify_series`` on it against
``classify`` one limb at a time: every shipped scenario, generated opponents, parries (one,
several, renewed attacks), footwork; at dense times and exactly at every boundary."""

from __future__ import annotations

import numpy as np
import pytest

from brain.contact import classify, classify_series, physical_tolerance
from brain.opponents import FAMILIES, generate
from protocol.kinematics import forward
from protocol.scenario import (
    Scenario,
    blade_passes,
    load_scenario,
    scene_relative_to_shoulder,
    scene_series,
)
from tests.conftest import CONFIG

SHIPPED = sorted((CONFIG / "scenarios").glob("*.yaml"))


def _boundaries(scenario: Scenario, parries: tuple[float, ...]) -> list[float]:
    """Instants where something switches: the passes' ends, the parries, keyframes."""
    out = list(parries)
    for bp in blade_passes(scenario, parries):
        out += [bp.start_s, bp.end_s]
    objs = scenario.objects
    if objs.body is not None and objs.body.motion is not None:
        out += [f.t_s for f in objs.body.motion.frames]
    if scenario.footwork is not None:
        out += [f.t_s for f in scenario.footwork.frames]
    return out


def _times(scenario: Scenario, parries: tuple[float, ...]) -> np.ndarray:
    rng = np.random.default_rng(0)
    edges = np.array(_boundaries(scenario, parries))
    near = np.concatenate([edges, np.nextafter(edges, -np.inf), np.nextafter(edges, np.inf)])
    return np.concatenate([np.linspace(0.0, scenario.horizon_s, 301), near,
                           rng.uniform(0.0, scenario.horizon_s, 200)])


def _cases() -> list[tuple[str, Scenario, tuple[float, ...]]]:
    cases = []
    for path in SHIPPED:
        sc = load_scenario(path)
        cases += [(path.stem, sc, ()), (path.stem + " parried", sc, (1.0,)),
                  (path.stem + " parried twice", sc, (0.9, 1.7))]
    base = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    # obstacles of each shape, seen from a shoulder that advances then retreats
    data = base.model_dump(mode="json")
    data["objects"]["obstacles"] = [
        {"shape": "point", "points_m": [[0.5, 0.3]]},
        {"shape": "segment", "points_m": [[0.4, -0.5], [0.6, -0.3]]},
        {"shape": "rect", "points_m": [[0.45, 0.5], [0.55, 0.6]]}]
    data["footwork"] = {"frames": [{"t_s": 0.2, "offset_m": 0.0}, {"t_s": 0.8, "offset_m": 0.1},
                                   {"t_s": 2.0, "offset_m": -0.05}]}
    obstacles = Scenario.model_validate(data)
    cases += [("obstacles, footwork", obstacles, ()),
              ("obstacles, footwork, parried", obstacles, (1.1,))]
    for family in FAMILIES:
        for seed in (1, 2):
            sc = generate(family, seed, base).scenario
            cases += [(f"{family}-{seed}", sc, ()), (f"{family}-{seed} parried", sc, (1.2,))]
    return cases


CASES = _cases()


@pytest.mark.parametrize(("name", "scenario", "parries"), CASES, ids=[c[0] for c in CASES])
def test_the_series_is_the_scene_at_each_instant(name: str, scenario: Scenario,
                                                 parries: tuple[float, ...]) -> None:
    times = _times(scenario, parries)
    series = scene_series(scenario, times, parries)
    assert len(series) == len(times)
    for i, t in enumerate(times):
        ref = scene_relative_to_shoulder(scenario, float(t), parries)
        got = series.state(i)
        assert (got.blade is None) == (ref.blade is None), (name, t)
        if ref.blade is not None:
            np.testing.assert_allclose(got.blade, ref.blade, rtol=0, atol=1e-12)
        assert (got.body is None) == (ref.body is None)
        if ref.body is not None:
            np.testing.assert_allclose(got.body, ref.body, rtol=0, atol=1e-12)
        assert len(got.obstacles) == len(ref.obstacles)
        for (k1, p1), (k2, p2) in zip(got.obstacles, ref.obstacles, strict=True):
            assert k1 == k2
            np.testing.assert_allclose(p1, p2, rtol=0, atol=1e-12)


def test_the_shipped_cases_cover_footwork_renewal_and_obstacles() -> None:
    """The comparison above would pass vacuously on scenes without the parts it vectorises."""
    scenarios = [c[1] for c in CASES]
    assert any(s.footwork is not None for s in scenarios)
    assert any(s.after_parry.renewal_s is not None for s in scenarios)
    assert any(s.objects.obstacles for s in scenarios)
    assert any(s.objects.body is not None and s.objects.body.motion is not None
               for s in scenarios)


@pytest.mark.parametrize("case", ["parry-riposte", "renewed-attack", "advance-riposte",
                                  "obstacles, footwork"])
def test_classify_series_on_the_series_is_classify_one_by_one(case: str) -> None:
    """Random limbs near the objects, against the series and against each scene."""
    scenario = next(c[1] for c in CASES if c[0] == case)
    rng = np.random.default_rng(1)
    n = 400
    times = rng.uniform(0.0, scenario.horizon_s, n)
    limb = scenario.limb_model()
    lo, hi = limb.limits_array()[:, 0], limb.limits_array()[:, 1]
    joints = lo + rng.uniform(0, 1, (n, 3)) * (hi - lo)
    pts = forward(limb, joints).points()
    tol = physical_tolerance()
    for parries in ((), (1.0,), (0.9, 1.7)):
        got, h = classify_series(pts, scene_series(scenario, times, parries), tol)
        ref = [classify(pts[i], scene_relative_to_shoulder(scenario, float(times[i]), parries),
                        tol) for i in range(n)]
        np.testing.assert_array_equal(got, [int(r[0]) for r in ref])
        np.testing.assert_allclose(h, [float(r[1]) for r in ref], equal_nan=True, atol=1e-12)
        assert len(set(got.tolist())) >= 2  # not all free: the case tests something


def _segment_rect_by_edges(p0: np.ndarray, p1: np.ndarray, rect: np.ndarray) -> np.ndarray:
    """The reference: the minimum over the rectangle's four edges, 0 with an end inside."""
    from brain.contact import segment_distance

    x0, x1, y0, y1 = (rect[..., i] for i in range(4))
    corners = [np.stack([x, y], axis=-1) for x, y in ((x0, y0), (x1, y0), (x1, y1), (x0, y1))]
    d = np.minimum.reduce([segment_distance(p0, p1, corners[i], corners[(i + 1) % 4])
                           for i in range(4)])
    inside = (p0[..., 0] >= x0) & (p0[..., 0] <= x1) & (p0[..., 1] >= y0) & (p0[..., 1] <= y1)
    return np.where(inside, 0.0, d)


def test_segment_rect_distance_against_the_edges() -> None:
    """Random segments and rectangles, through, touching, inside, parallel, degenerate."""
    from brain.contact import segment_rect_distance

    rng = np.random.default_rng(3)
    n = 20000
    rect = np.sort(rng.uniform(-1, 1, (n, 2, 2)), axis=1).transpose(0, 2, 1).reshape(n, 4)
    p0, p1 = rng.uniform(-1.5, 1.5, (n, 2)), rng.uniform(-1.5, 1.5, (n, 2))
    # axis-parallel segments on the rectangles' edge lines, points, a segment on an edge
    p1[:2000, 0] = p0[:2000, 0]
    p0[2000:3000, 1] = p1[2000:3000, 1] = rect[2000:3000, 2]
    p1[3000:4000] = p0[3000:4000]
    p0[4000:5000] = rect[4000:5000][:, [0, 2]]
    p1[4000:5000] = rect[4000:5000][:, [1, 2]]
    got = segment_rect_distance(p0, p1, rect)
    ref = _segment_rect_by_edges(p0, p1, rect)
    np.testing.assert_allclose(got, ref, rtol=0, atol=1e-12)
    assert (ref == 0).sum() > 1000 and (ref > 0.1).sum() > 1000  # both kinds are tested
    # one rectangle for all, broadcast over pieces: ``(m, pieces, 2)``
    r0 = np.array([0.74, 0.98, -1.4, 0.35])
    a, b = rng.uniform(-1, 1.5, (50, 5, 2)), rng.uniform(-1, 1.5, (50, 5, 2))
    np.testing.assert_allclose(segment_rect_distance(a, b, r0),
                               _segment_rect_by_edges(a, b, np.broadcast_to(r0, (50, 5, 4))),
                               rtol=0, atol=1e-12)
    rows = np.broadcast_to(r0, (50, 4))
    np.testing.assert_allclose(segment_rect_distance(a, b, rows),
                               _segment_rect_by_edges(a, b, rows[:, None, :]), atol=1e-12)


def test_the_window_scenes_are_their_reference_bit_for_bit() -> None:
    """The occupancy's scenes per time window (``window_scenes``, vectorised for the live
    bout) against the one-sample-at-a-time reference, packed as the kernels read them: equal
    bit for bit (not within a tolerance: a label on a boundary must not move), on every case
    above, the generated opponents of every family, before and after a parry."""
    from brain.handspace.occupancy import (
        pack_scenes,
        sample_times,
        window_scenes,
        window_scenes_reference,
    )
    from brain.lattice import Lattice
    from brain.opponents import opponents

    base = load_scenario(CONFIG / "scenarios" / "parry-riposte.yaml")
    scenarios = [c[1] for c in CASES] + [o.scenario for o in opponents(8, 3, base)]
    compared = 0
    for scenario in scenarios:
        lat = Lattice(scenario.limb_model(), 8, 8)
        for parries, t_from in ((None, 0.0), ((0.9,), 0.9 + 1e-6)):
            times, step = sample_times(scenario, lat, t_from, scenario.horizon_s, None, parries)
            args = (scenario, times, step / 2, parries, t_from, scenario.horizon_s)
            got = pack_scenes(window_scenes(*args))
            ref = pack_scenes(window_scenes_reference(*args))
            for name in ("times", "blade", "n_blade", "body", "has_body", "obs_kind", "obs"):
                np.testing.assert_array_equal(getattr(got, name), getattr(ref, name), name)
            compared += int(ref.n_blade.sum() > 0)
    assert compared > 10  # blades in view in most: the comparison is not vacuous
