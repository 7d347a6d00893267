"""Contact classes on hand-built cases (SPEC section 4) and the distance primitives."""

from __future__ import annotations

import numpy as np
import pytest

from brain.contact import (
    N_PIECES,
    _as_series,
    classify,
    classify_hulls,
    classify_series,
    physical_tolerance,
    pieces,
    segment_distance,
    segment_rect_distance,
)
from brain.contact_kernels import classify_series_compiled
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT
from protocol.kinematics import Limb, forward
from protocol.scenario import SceneState

# a straight limb along x1: shoulder 0, elbow 0.15, hand 0.3, tip 0.75
LIMB = np.array([[0.0, 0.0], [0.15, 0.0], [0.3, 0.0], [0.75, 0.0]])


def scene(body: tuple[float, float, float, float] | None = None,
          blade: list[list[float]] | None = None) -> SceneState:
    return SceneState(t=0.0, body=body, blade=None if blade is None else np.array(blade),
                      obstacles=[])


def test_tip_on_body_is_an_attack_with_its_height() -> None:
    label, height = classify(LIMB, scene(body=(0.74, 1.0, -1.0, 0.25)))
    assert label == ATTACK
    assert height == pytest.approx(1.0 / 1.25)


def test_foil_side_on_body_is_a_block() -> None:
    # the body's front at 0.5: the foil's middle enters it, and so does its tip
    label, _ = classify(LIMB, scene(body=(0.5, 0.6, -1.0, 0.25)))
    assert label == BLOCK  # the tip at 0.75 is beyond the body's back at 0.6
    label, _ = classify(LIMB, scene(body=(0.5, 1.0, -1.0, 0.25)))
    assert label == ATTACK  # the tip inside the body wins over the side


def test_foil_on_blade_is_a_parry_and_blade_on_forearm_a_hit() -> None:
    assert classify(LIMB, scene(blade=[[0.5, -0.1], [0.5, 0.1]]))[0] == DEFENCE
    assert classify(LIMB, scene(blade=[[0.2, -0.1], [0.2, 0.1]]))[0] == HIT
    assert classify(LIMB, scene(blade=[[0.5, 0.05], [0.5, 0.2]]))[0] == FREE
    assert classify(LIMB, scene(blade=[[0.5, 0.05], [0.5, 0.2]]), tol=0.06)[0] == DEFENCE


def test_distances_against_brute_force() -> None:
    rng = np.random.default_rng(3)
    s = np.linspace(0, 1, 2001)[:, None]
    for _ in range(30):
        p0, p1, q0, q1 = rng.uniform(-1, 1, (4, 2))
        brute = np.min(np.linalg.norm((p0 + s * (p1 - p0))[:, None] - (q0 + s * (q1 - q0))[None],
                                      axis=-1))
        assert segment_distance(p0, p1, q0, q1) == pytest.approx(brute, abs=2e-3)
        rect = (-0.2, 0.3, -0.1, 0.4)
        pts = p0 + s * (p1 - p0)
        dx = np.maximum.reduce([rect[0] - pts[:, 0], pts[:, 0] - rect[1], np.zeros(len(s))])
        dy = np.maximum.reduce([rect[2] - pts[:, 1], pts[:, 1] - rect[3], np.zeros(len(s))])
        assert segment_rect_distance(p0, p1, rect) == pytest.approx(np.hypot(dx, dy).min(),
                                                                    abs=2e-3)


def _point_hulls(points: np.ndarray, grow: float) -> tuple[np.ndarray, np.ndarray]:
    """Hulls of the pieces of limbs that do not move (each end's box is the end itself),
    grown by ``grow`` m on every side, and their separating-axis candidates."""
    start, end = pieces(points)
    e = end - start
    e = e / np.linalg.norm(e, axis=-1, keepdims=True)
    n = np.stack([-e[..., 1], e[..., 0]], axis=-1)
    su = np.array([-1.0, 1.0, 1.0, -1.0])[:, None]
    sv = np.array([-1.0, -1.0, 1.0, 1.0])[:, None]
    off = su * e[..., None, :] + sv * n[..., None, :]
    corners = np.concatenate([start[..., None, :] + grow * off, end[..., None, :] + grow * off],
                             axis=-2)
    axes = np.stack([e, n, n, n, n, n], axis=-2)
    return corners, axes


def test_hull_classes_agree_with_the_exact_distances() -> None:
    """With zero-size sweeps the hull test is the exact contact; grown by δ it holds whenever
    the exact distance is ≤ δ, and never beyond √2·δ."""
    rng = np.random.default_rng(11)
    q = np.stack([rng.uniform(-1.5, 1.5, 400), rng.uniform(0.6, 3.1, 400),
                  rng.uniform(-1.5, 1.5, 400)], axis=-1)
    pts = forward(Limb(0.15, 0.15, 0.45), q).points()
    tip = pts[:, 3]
    for i in range(20):
        a, b = rng.uniform(-0.4, 0.8, (2, 2))
        body = tuple(sorted(rng.uniform(0.2, 0.9, 2))) + tuple(sorted(rng.uniform(-0.6, 0.5, 2)))
        sc = scene(body=body, blade=[a.tolist(), b.tolist()] if i % 3 else [a.tolist()])
        corners, axes = _point_hulls(pts, 0.0)
        np.testing.assert_array_equal(classify_hulls(corners, axes, tip, sc)[0],
                                      classify(pts, sc)[0])
        corners, axes = _point_hulls(pts, 0.02)
        grown = classify_hulls(corners, axes, tip, sc)[0] != FREE
        assert not ((classify(pts, sc, tol=0.02)[0] != FREE) & ~grown).any()
        assert not (grown & (classify(pts, sc, tol=0.02 * np.sqrt(2) + 1e-12)[0] == FREE)).any()


def _random_scenes(blade: str | None, n: int, seed: int) -> tuple[np.ndarray,
                                                                  list[SceneState]]:
    """``n`` limbs all over the workspace, against objects that move from sample to sample
    (the blade out of the plane in some, no body in others)."""
    rng = np.random.default_rng(seed)
    q = np.stack([rng.uniform(-2.5, 1.0, n), rng.uniform(0.0, 2.6, n),
                  rng.uniform(-1.5, 1.5, n)], axis=-1)
    pts = forward(Limb(0.15, 0.15, 0.45), q).points()
    scenes = []
    for i in range(n):
        shift = rng.uniform(-0.3, 0.3, 2)
        pts_b = None  # in some scenes the blade is out of the plane
        if blade == "point" and i % 7:
            pts_b = np.array([[0.3, 0.2]]) + shift
        elif blade == "segment" and i % 7:
            pts_b = np.array([[0.45, 0.1], [0.2, 0.35]]) + shift
        scenes.append(SceneState(
            t=0.0, body=(0.5 + shift[0], 0.74 + shift[0], -1.4, 0.35) if i % 3 else None,
            blade=pts_b,
            obstacles=[("point", np.array([[0.1, 0.3]]) + shift),
                       ("segment", np.array([[0.0, -0.3], [0.3, -0.25]]) - shift),
                       ("rect", np.array([[0.2, 0.4], [0.3, 0.5]]) + shift)]))
    return pts, scenes


@pytest.mark.parametrize("blade", [None, "point", "segment"])
def test_a_series_of_scenes_is_classified_as_one_by_one(blade: str | None) -> None:
    n = 200
    pts, scenes = _random_scenes(blade, n, 7)
    for tol in (0.0, physical_tolerance()):
        labels, heights = classify_series(pts, scenes, tol)
        for i in range(n):
            lab, h = classify(pts[i], scenes[i], tol)
            assert labels[i] == lab, (i, tol)
            np.testing.assert_equal(heights[i], h)
        assert len(set(labels.tolist())) >= 3  # the case exercises several classes


@pytest.mark.parametrize("blade", [None, "point", "segment"])
@pytest.mark.parametrize("seed", [1, 2, 3])
def test_the_compiled_series_is_the_numpy_one(blade: str | None, seed: int) -> None:
    """:func:`brain.contact_kernels.classify_series_compiled` against its reference,
    :func:`classify_series`, both ways on the same random scenes: every label and height
    equal, at no tolerance, at the physical one, at tolerances drawn per piece, and at a
    tolerance that puts many samples within a millimetre of the contact distance."""
    n = 600
    pts, scenes = _random_scenes(blade, n, seed)
    series = _as_series(scenes)
    rng = np.random.default_rng(seed)
    tols = [0.0, physical_tolerance(), rng.uniform(0.0, 0.05, N_PIECES), 0.1]
    seen: set[int] = set()
    for tol in tols:
        want, want_h = classify_series(pts, series, tol)
        got, got_h = classify_series_compiled(pts, series, tol)
        np.testing.assert_array_equal(got, want, err_msg=f"tol {tol}")
        np.testing.assert_array_equal(got_h, want_h, err_msg=f"tol {tol}")
        seen |= set(want.tolist())
    assert {FREE, BLOCK, ATTACK} <= seen  # the case exercises the classes
    if blade is not None:
        assert {DEFENCE, HIT} <= seen
    with pytest.raises(ValueError, match="points"):
        classify_series_compiled(pts[:-1], series)
