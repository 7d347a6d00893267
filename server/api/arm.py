"""The high level: kinematics (eq 16), poses, trajectories, and the emergency stop."""

from __future__ import annotations

import numpy as np
from fastapi import APIRouter

from protocol.errors import JointLimitError
from protocol.kinematics import JOINT_NAMES, check_joint_limits, forward, inverse, shrink
from protocol.messages import (
    ArmState,
    ErrorBody,
    FKRequest,
    IKRequest,
    LimbPoints,
    PoseCommand,
    StopStatus,
    TrajectoryCreate,
    TrajectoryStatus,
)
from server.api.deps import ControllerDep, SettingsDep
from server.planning import joints_vector

router = APIRouter(tags=["arm"])

ERRORS: dict[int | str, dict[str, object]] = {
    404: {"model": ErrorBody, "description": "no such trajectory"},
    409: {"model": ErrorBody, "description": "emergency stop engaged, a trajectory already "
          "running, torque off, or no scene for start_with_scene"},
    422: {"model": ErrorBody, "description": "invalid input: the field and the reason"},
    503: {"model": ErrorBody, "description": "a joint reports a fault"},
}


def _limb_points(settings: SettingsDep, q: np.ndarray) -> LimbPoints:
    limb = settings.limb_model()
    pose = forward(limb, q)
    _, alpha = shrink(pose)
    try:
        check_joint_limits(limb, q)
        within = True
    except JointLimitError:
        within = False
    return LimbPoints(joints_rad={n: float(v) for n, v in zip(JOINT_NAMES, q, strict=True)},
                      elbow_m=(float(pose.elbow[0]), float(pose.elbow[1])),
                      hand_m=(float(pose.hand[0]), float(pose.hand[1])),
                      tip_m=(float(pose.tip[0]), float(pose.tip[1])),
                      alpha_rad=float(alpha), within_limits=within)


@router.post("/arm/ik", response_model=LimbPoints, responses=ERRORS)
async def ik(request: IKRequest, settings: SettingsDep) -> LimbPoints:
    """Inverse kinematics by eq 16 (no motion): the joints for a hand point and wrist angle.
    422 when the point is out of reach or the joints would pass their limits."""
    q = inverse(settings.limb_model(), np.asarray(request.hand_m), request.alpha_rad,
                field="hand_m")
    return _limb_points(settings, q)


@router.post("/arm/fk", response_model=LimbPoints, responses=ERRORS)
async def fk(request: FKRequest, settings: SettingsDep) -> LimbPoints:
    """Forward kinematics (no motion); ``within_limits`` says whether the robot could take it."""
    return _limb_points(settings, joints_vector(request.joints_rad, "joints_rad"))


@router.get("/arm", response_model=ArmState)
async def arm_state(controller: ControllerDep) -> ArmState:
    """Where the arm is: joints, and hand and tip as measured (the simulator's link state in
    virtual mode)."""
    snap = controller.wait_snapshot()
    q = [snap.readings[n].position_rad for n in JOINT_NAMES]
    _, alpha = shrink(forward(controller.limb, q))
    return ArmState(t_s=snap.t_s, joints_rad=dict(zip(JOINT_NAMES, q, strict=True)),
                    hand_m=snap.links.hand_m, tip_m=snap.links.tip_m, alpha_rad=float(alpha),
                    source=snap.links.source)


@router.post("/arm/pose", response_model=TrajectoryStatus, status_code=202, responses=ERRORS)
async def pose(command: PoseCommand, controller: ControllerDep) -> TrajectoryStatus:
    """Move hand and wrist to (hand_m, alpha_rad), solved by eq 16, in a straight joint-space
    line; poll ``GET /v1/arm/trajectories/{id}`` for its end."""
    return controller.start_pose(command.hand_m, command.alpha_rad, command.duration_s,
                                 command.start_with_scene)


@router.post("/arm/trajectories", response_model=TrajectoryStatus, status_code=202,
             responses=ERRORS)
async def create_trajectory(request: TrajectoryCreate,
                            controller: ControllerDep) -> TrajectoryStatus:
    """A hand-space (t, xh, α) or joint-space trajectory. Every point is checked before
    anything moves: times increasing, reach, joint limits, speed limits (the index is named)."""
    return controller.start_trajectory(request.space, request.points, request.start_with_scene)


@router.get("/arm/trajectories", response_model=list[TrajectoryStatus])
async def list_trajectories(controller: ControllerDep) -> list[TrajectoryStatus]:
    """The recent trajectories, oldest first."""
    return controller.trajectory_list()


@router.get("/arm/trajectories/{traj_id}", response_model=TrajectoryStatus, responses=ERRORS)
async def get_trajectory(traj_id: str, controller: ControllerDep) -> TrajectoryStatus:
    """State, progress and tracking error (hand measured vs reference, m)."""
    return controller.trajectory_status(traj_id)


@router.delete("/arm/trajectories/{traj_id}", response_model=TrajectoryStatus, responses=ERRORS)
async def abort_trajectory(traj_id: str, controller: ControllerDep) -> TrajectoryStatus:
    """Abort a running trajectory: the arm halts where it is."""
    return controller.abort(traj_id)


@router.post("/stop", response_model=StopStatus)
async def emergency_stop(controller: ControllerDep) -> StopStatus:
    """Emergency stop: abort everything and hold the arm; motion commands answer 409 until
    ``DELETE /v1/stop``."""
    aborted = controller.emergency_stop()
    return StopStatus(estopped=True, aborted=aborted)


@router.delete("/stop", response_model=StopStatus)
async def release_stop(controller: ControllerDep) -> StopStatus:
    """Release the emergency stop."""
    controller.release_stop()
    return StopStatus(estopped=False)
