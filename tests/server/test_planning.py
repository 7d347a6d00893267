"""The pure part of the Avatar: requests to joint-space references, with the fields named."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.errors import JointLimitError, UnreachableError
from protocol.kinematics import forward
from protocol.messages import TrajectoryPoint
from protocol.settings import Settings
from server.errors import FieldError, NotFound
from server.planning import (
    Plan,
    plan_joint_move,
    plan_pose,
    plan_trajectory,
    points_to_joints,
)


def test_plan_interpolates_linearly_and_holds_outside() -> None:
    plan = Plan(np.array([0.0, 1.0, 3.0]), np.array([[0, 0, 0], [1, 2, 3], [3, 2, 1.0]]))
    assert np.allclose(plan.at(-1), [0, 0, 0])
    assert np.allclose(plan.at(0.5), [0.5, 1, 1.5])
    assert np.allclose(plan.at(2.0), [2, 2, 2])
    assert np.allclose(plan.at(10), [3, 2, 1])
    plan.append(4.0, np.array([0.0, 0, 0]))
    assert plan.duration_s == 4.0 and np.allclose(plan.at(3.5), [1.5, 1, 0.5])


@given(st.lists(st.floats(0.01, 1.0), min_size=1, max_size=20), st.floats(0, 5))
def test_plan_stays_within_the_hull_of_its_knots(gaps: list[float], t: float) -> None:
    rng = np.random.default_rng(len(gaps))
    times = np.concatenate([[0.0], np.cumsum(gaps)])
    q = rng.uniform(-1, 1, (len(times), 3))
    ref = Plan(times, q).at(t)
    assert np.all(ref >= q.min(axis=0) - 1e-12) and np.all(ref <= q.max(axis=0) + 1e-12)


def test_hand_points_are_solved_by_eq_16(virtual_settings: Settings) -> None:
    limb = virtual_settings.limb_model()
    pts = [TrajectoryPoint(t_s=0.5 * (i + 1), hand_m=(0.2, 0.05 * i), alpha_rad=0.1 * i)
           for i in range(3)]
    times, q = points_to_joints(limb, "hand", pts)
    assert np.allclose(times, [0.5, 1.0, 1.5])
    assert np.allclose(forward(limb, q).hand, [[0.2, 0.0], [0.2, 0.05], [0.2, 0.1]])


def test_a_trajectory_starts_where_the_arm_is(virtual_settings: Settings) -> None:
    limb = virtual_settings.limb_model()
    vmax = np.array([6.0, 6.0, 8.0])
    home = np.array(virtual_settings.home())
    later = [TrajectoryPoint(t_s=1.0, joints_rad={"shoulder": 0, "elbow": 2, "wrist": 0})]
    plan = plan_trajectory(limb, vmax, "joint", later, home)
    assert np.allclose(plan.times, [0, 1]) and np.allclose(plan.q[0], home)
    now = [TrajectoryPoint(t_s=0.0, joints_rad={"shoulder": -0.59, "elbow": 2.2, "wrist": 0.3})]
    plan = plan_trajectory(limb, vmax, "joint", now, home)
    assert np.allclose(plan.times, [0]) and np.allclose(plan.q[0], [-0.59, 2.2, 0.3])


def test_stream_indices_are_offset(virtual_settings: Settings) -> None:
    limb = virtual_settings.limb_model()
    far = [TrajectoryPoint(t_s=3.0, hand_m=(0.4, 0.0), alpha_rad=0.0)]
    with pytest.raises(UnreachableError) as err:
        points_to_joints(limb, "hand", far, offset=17)
    assert str(err.value) == "points[17]: hand (0.4, 0) m is beyond reach 0.3 m (distance 0.4 m)"
    bent = [TrajectoryPoint(t_s=3.0, joints_rad={"shoulder": 0, "elbow": 0.1, "wrist": 0})]
    with pytest.raises(JointLimitError) as err2:
        points_to_joints(limb, "joint", bent, offset=4)
    assert err2.value.field == "points[4].joints_rad.elbow"
    with pytest.raises(FieldError) as err3:
        points_to_joints(limb, "joint", bent, offset=4, t_before=3.0)
    assert err3.value.field == "points[4].t_s"


def test_pose_and_joint_move_timing(virtual_settings: Settings) -> None:
    limb = virtual_settings.limb_model()
    vmax = np.array([6.0, 6.0, 8.0])
    home = np.array(virtual_settings.home())
    plan = plan_pose(limb, vmax, (0.2, 0.1), 0.3, None, home, 0.01)
    assert plan.duration_s == pytest.approx(np.max(np.abs(plan.q[1] - home) / vmax))
    move = plan_joint_move(limb, vmax, "wrist", 0.3, -0.5, None, 2.0, 1.0, 0.01)
    assert move.duration_s == pytest.approx(0.4) and move.at(1.2) == pytest.approx(-0.1)
    assert move.at(5.0) == -0.5 and move.at(0.0) == 0.3
    with pytest.raises(NotFound):
        plan_joint_move(limb, vmax, "knee", 0, 0, None, None, 0, 0.01)
