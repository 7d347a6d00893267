"""The wire messages: JSON round trips, and what they refuse before any server code runs."""

from __future__ import annotations

import json

import pytest
from pydantic import ValidationError

from protocol.messages import (
    ContactEvent,
    JointCommand,
    StreamFrame,
    Telemetry,
    TelemetryJoint,
    TrajectoryCreate,
    TrajectoryPoint,
)


def test_trajectory_round_trip() -> None:
    traj = TrajectoryCreate(space="hand", start_with_scene=True, points=[
        TrajectoryPoint(t_s=0.1, hand_m=(0.2, 0.0), alpha_rad=0.3)])
    again = TrajectoryCreate.model_validate_json(traj.model_dump_json())
    assert again == traj


def test_telemetry_round_trip() -> None:
    event = ContactEvent(seq=3, kind="attack", t_s=0.2, control_time_s=1.2, link="foil",
                         object="body", point_m=(0.62, 0.0), height_m=0.0,
                         height_fraction=0.8, lethality=0.94, foil_fraction=1.0)
    frame = Telemetry(t_s=1.0, wall_time_s=2.0, step=100, hand_m=(0.2, 0.0), tip_m=(0.6, 0.0),
                      joints=[TelemetryJoint(name="elbow", position_rad=2.0,
                                             velocity_rad_s=0.0)], events=[event])
    assert Telemetry.model_validate(json.loads(frame.model_dump_json())) == frame


@pytest.mark.parametrize("bad", [
    {"position_rad": float("nan")},
    {"position_rad": float("inf")},
    {"position_rad": 1.0, "duration_s": 0.0},
    {"position_rad": 1.0, "duration_s": 1.0, "speed_rad_s": 1.0},
    {"position_rad": 1.0, "speedy": 1.0},
])
def test_joint_command_refuses(bad: dict[str, float]) -> None:
    with pytest.raises(ValidationError):
        JointCommand.model_validate(bad)


@pytest.mark.parametrize("point", [
    {"t_s": 1.0},
    {"t_s": 1.0, "hand_m": [0.2, 0.0]},
    {"t_s": 1.0, "hand_m": [0.2, 0.0], "alpha_rad": 0.0, "joints_rad": {"elbow": 1.0}},
    {"t_s": -0.1, "joints_rad": {"elbow": 1.0}},
])
def test_trajectory_point_is_one_space(point: dict[str, object]) -> None:
    with pytest.raises(ValidationError):
        TrajectoryPoint.model_validate(point)


def test_stream_frame_as_point() -> None:
    frame = StreamFrame.model_validate({"t_s": 0.5, "joints_rad": {"shoulder": 0.1}})
    assert frame.type == "point"
    assert frame.point() == TrajectoryPoint(t_s=0.5, joints_rad={"shoulder": 0.1})
    with pytest.raises(ValidationError):
        StreamFrame.model_validate({"type": "point"}).point()
