"""Contact classes on hand-built cases (SPEC section 4) and the distance primitives."""

from __future__ import annotations

import numpy as np
import pytest

from brain.contact import classify, segment_distance, segment_rect_distance
from brain.lattice import ATTACK, BLOCK, DEFENCE, FREE, HIT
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
