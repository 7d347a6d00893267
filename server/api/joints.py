"""The low level: list joints, read one, rotate one, torque on/off."""

from __future__ import annotations

from fastapi import APIRouter

from protocol.messages import ErrorBody, JointCommand, JointState, MotionAccepted, TorqueCommand
from server.api.deps import ControllerDep, move_joint, on_loop

router = APIRouter(prefix="/joints", tags=["joints"])

ERRORS: dict[int | str, dict[str, object]] = {
    404: {"model": ErrorBody, "description": "unknown joint"},
    409: {"model": ErrorBody, "description": "emergency stop, torque off or a trajectory "
          "running"},
    422: {"model": ErrorBody, "description": "a value beyond a limit"},
    503: {"model": ErrorBody, "description": "the joint reports a fault"},
}


@router.get("", response_model=list[JointState])
async def list_joints(controller: ControllerDep) -> list[JointState]:
    """Every joint's state as last read by the control loop."""
    return controller.joint_states()


@router.get("/{name}", response_model=JointState, responses=ERRORS)
async def get_joint(name: str, controller: ControllerDep) -> JointState:
    return controller.joint_state(name)


@router.put("/{name}", response_model=MotionAccepted, status_code=202, responses=ERRORS)
async def rotate_joint(name: str, command: JointCommand,
                       controller: ControllerDep) -> MotionAccepted:
    """Rotate one joint to ``position_rad`` within ``duration_s`` or at ``speed_rad_s``
    (default: its maximum speed). Answers at once; the motion runs in the control loop."""
    move = await move_joint(controller, name, command.position_rad, command.duration_s,
                            command.speed_rad_s)
    return MotionAccepted(name=name, start_rad=move.start_rad, target_rad=move.target_rad,
                          duration_s=move.duration_s, speed_rad_s=move.speed_rad_s)


@router.put("/{name}/torque", response_model=JointState, responses=ERRORS)
async def set_torque(name: str, command: TorqueCommand, controller: ControllerDep) -> JointState:
    """Torque on (the joint holds where it is) or off (limp)."""
    await on_loop(controller.set_torque(name, command.enabled), name)
    return controller.joint_state(name)
