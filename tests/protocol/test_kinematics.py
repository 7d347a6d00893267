"""The limb model: eq 16 on hand-worked cases, round trips, vectorisation and errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import JointLimitError, UnreachableError
from protocol.kinematics import (
    Limb,
    LimbPose,
    feasible,
    forward,
    inverse,
    phi_max,
    reachable,
    shrink,
    unshrink,
)

# A generic limb, not the paper's: ρ ≠ 1 so that the inner radius of the annulus is not 0.
GENERIC = Limb(upper_arm=0.155, forearm=0.15, foil=0.45,
               limits=((-math.pi, math.pi), (0.0, math.pi), (-1.5, 1.5)))
PAPER = Limb(upper_arm=1.0, forearm=1.0, foil=3.0,
             limits=((-math.pi, math.pi), (0.0, math.pi), (-1.5, 1.5)))


def test_straight_arm_along_x1() -> None:
    pose = forward(PAPER, [0.0, math.pi, 0.0])
    np.testing.assert_allclose(pose.elbow, [1, 0], atol=1e-15)
    np.testing.assert_allclose(pose.hand, [2, 0], atol=1e-15)
    np.testing.assert_allclose(pose.tip, [5, 0], atol=1e-15)


def test_right_angle_elbow_turns_forearm_counter_clockwise() -> None:
    # φ = 0, θ = π/2: upper arm along x1, forearm straight up; α = π/2 clockwise: foil along x1.
    pose = forward(PAPER, [0.0, math.pi / 2, math.pi / 2])
    np.testing.assert_allclose(pose.elbow, [1, 0], atol=1e-15)
    np.testing.assert_allclose(pose.hand, [1, 1], atol=1e-15)
    np.testing.assert_allclose(pose.tip, [4, 1], atol=1e-15)


def test_eq16_hand_worked_case() -> None:
    # ρ = l = 1, hand at (1, 1): ‖xh‖² = 2, θ = π − arccos(0) = π/2,
    # φmax = arccos((1 + 2 − 1)/(2·√2)) = π/4, φ = atan2(1, 1) − π/4 = 0.
    q = inverse(PAPER, [1.0, 1.0], 0.25)
    np.testing.assert_allclose(q, [0.0, math.pi / 2, 0.25], atol=1e-15)
    # hand at (0, 2): straight arm pointing up, φmax = 0.
    np.testing.assert_allclose(inverse(PAPER, [0.0, 2.0], 0.0), [math.pi / 2, math.pi, 0],
                               atol=1e-7)
    # eq 9 directly: ρ = 1, ‖x‖ = 1 → arccos(1/2) = π/3.
    assert phi_max(PAPER, [1.0, 0.0]) == pytest.approx(math.pi / 3)


def test_eq16_si_units_with_unequal_segments() -> None:
    # upper arm 0.155, forearm 0.15, elbow at right angle: ‖xh‖ = hypot(0.155, 0.15).
    q = inverse(GENERIC, [0.155, 0.15], 0.0)
    np.testing.assert_allclose(q[:2], [0.0, math.pi / 2], atol=1e-12)


def _feasible_hand(limb: Limb) -> st.SearchStrategy[tuple[float, float, float]]:
    lo, hi = limb.reach_min, limb.reach_max
    return st.tuples(
        st.floats(lo + 1e-6 * hi, hi, allow_nan=False),
        st.floats(-math.pi, math.pi),
        st.floats(*limb.limits[2]),
    )


@given(_feasible_hand(GENERIC))
def test_fk_of_ik_returns_the_hand(sample: tuple[float, float, float]) -> None:
    r, ang, alpha = sample
    xh = np.array([r * math.cos(ang), r * math.sin(ang)])
    q = inverse(GENERIC, xh, alpha)
    pose = forward(GENERIC, q)
    np.testing.assert_allclose(pose.hand, xh, atol=1e-9)
    assert 0.0 <= q[1] <= math.pi


@given(st.floats(-math.pi + 1e-6, math.pi - 1e-6), st.floats(1e-3, math.pi),
       st.floats(-1.5, 1.5))
def test_ik_of_fk_returns_the_joints(phi: float, theta: float, alpha: float) -> None:
    pose = forward(GENERIC, [phi, theta, alpha])
    q = inverse(GENERIC, pose.hand, alpha)
    # φ is defined modulo 2π; compare on the circle
    assert math.remainder(q[0] - phi, 2 * math.pi) == pytest.approx(0.0, abs=1e-7)
    assert q[1] == pytest.approx(theta, abs=1e-7)
    # and the whole limb comes back: positions to 1e-9 m
    back = forward(GENERIC, q)
    np.testing.assert_allclose(back.points(), pose.points(), atol=1e-9)


@given(st.floats(-math.pi, math.pi), st.floats(0.05, math.pi), st.floats(-1.5, 1.5))
def test_shrink_unshrink_round_trip(phi: float, theta: float, alpha: float) -> None:
    pose = forward(PAPER, [phi, theta, alpha])
    xh, a = shrink(pose)
    assert a == pytest.approx(alpha, abs=1e-9)
    again = unshrink(PAPER, xh, a)
    np.testing.assert_allclose(again.points(), pose.points(), atol=1e-9)


def test_vectorised_over_batches() -> None:
    rng = np.random.default_rng(0)
    q = np.stack([rng.uniform(-3, 3, (4, 5)), rng.uniform(0.1, 3.1, (4, 5)),
                  rng.uniform(-1.5, 1.5, (4, 5))], axis=-1)
    pose = forward(GENERIC, q)
    assert pose.hand.shape == (4, 5, 2) and pose.points().shape == (4, 5, 4, 2)
    back = inverse(GENERIC, pose.hand, q[..., 2])
    assert back.shape == (4, 5, 3)
    for idx in np.ndindex(4, 5):
        single = inverse(GENERIC, pose.hand[idx], q[idx][2])
        np.testing.assert_allclose(back[idx], single, atol=1e-15)
    assert isinstance(pose, LimbPose)


def test_unreachable_hand_names_index_value_and_bound() -> None:
    hands = np.array([[0.2, 0.0], [0.41, 0.02], [0.1, 0.1]])
    with pytest.raises(UnreachableError) as info:
        inverse(GENERIC, hands, 0.0, field="points")
    err = info.value
    assert err.field == "points[1]"
    assert err.bound == pytest.approx(0.305)
    assert "points[1]: hand (0.41, 0.02) m is beyond reach 0.305 m" in str(err)


def test_a_hand_too_far_for_a_float_is_beyond_reach_without_a_warning() -> None:
    # found by the schema fuzzing (POST /v1/arm/ik): hypot overflows to inf; the suite's
    # warnings are errors, so an overflow warning here would be a 500 in the server's tests
    huge = 1.7976931348623157e308
    with pytest.raises(UnreachableError, match=r"hand: .* is beyond reach .* \(distance inf m\)"):
        inverse(GENERIC, [huge, huge], 1.0e16)
    assert not reachable(GENERIC, [huge, huge])


def test_hand_inside_inner_radius_rejected() -> None:
    with pytest.raises(UnreachableError, match=r"hand: .*inside the inner reach 0.005 m"):
        inverse(GENERIC, [0.001, 0.0], 0.0)
    with pytest.raises(UnreachableError, match="not a finite point"):
        inverse(GENERIC, [math.nan, 0.1], 0.0)


def test_joint_limit_violation_names_joint_value_and_bound() -> None:
    limb = Limb(0.15, 0.15, 0.45, limits=((-1.0, 1.0), (0.5, math.pi), (-1.0, 1.0)))
    with pytest.raises(JointLimitError) as info:
        inverse(limb, [[0.2, 0.1], [0.0, 0.3]], [0.0, 0.0])
    # the second point needs φ = π/2 − φmax > 1.0 rad
    assert info.value.field == "hand[1].shoulder"
    assert info.value.bound == 1.0
    assert "above the upper limit 1.0000 rad" in str(info.value)
    with pytest.raises(JointLimitError, match=r"hand\.wrist: 1.2000 rad is above"):
        inverse(limb, [0.2, 0.1], 1.2)
    # the elbow cannot fold below 0.5 rad: a hand close to the shoulder is out of limits
    with pytest.raises(JointLimitError, match=r"hand\.elbow: .* below the lower limit 0.5000"):
        inverse(limb, [0.05, 0.05], 0.0)


def test_feasible_mask_agrees_with_inverse() -> None:
    limb = Limb(0.15, 0.15, 0.45, limits=((-1.0, 1.0), (0.5, math.pi), (-1.0, 1.0)))
    rng = np.random.default_rng(1)
    hands = rng.uniform(-0.35, 0.35, (400, 2))
    alphas = rng.uniform(-1.2, 1.2, 400)
    mask = feasible(limb, hands, alphas)
    assert 0 < mask.sum() < len(mask)
    for xh, a, ok in zip(hands, alphas, mask, strict=True):
        try:
            inverse(limb, xh, a)
            assert ok
        except (UnreachableError, JointLimitError):
            assert not ok


def test_bad_lengths_and_limits_rejected() -> None:
    with pytest.raises(ValueError, match="forearm: length must be a positive"):
        Limb(0.15, -0.1, 0.45)
    with pytest.raises(ValueError, match="limits.elbow: lower 2.0 must be below upper 1.0"):
        Limb(0.15, 0.15, 0.45, limits=((-1, 1), (2.0, 1.0), (-1, 1)))
