"""The wheeled base (issue 10): its state, a velocity, a move by a distance, stop.

Positions are along the piste (x1), m, from where the base started; the server enforces the
settings' ``[base]`` speed, acceleration and piste limits whatever the client asks. Without a
``[base]`` table ``GET`` answers mode "none" at 0 m and the commands answer 409.
"""

from __future__ import annotations

from fastapi import APIRouter

from protocol.messages import BaseMoveCommand, BaseState, BaseVelocityCommand, ErrorBody
from server.api.deps import ControllerDep

router = APIRouter(prefix="/base", tags=["base"])

ERRORS: dict[int | str, dict[str, object]] = {
    409: {"model": ErrorBody, "description": "no base in the settings, or the emergency stop"},
    422: {"model": ErrorBody, "description": "beyond the speed or the piste limits"},
    503: {"model": ErrorBody, "description": "the base reports a fault"},
}


@router.get("", response_model=BaseState)
async def get_base(controller: ControllerDep) -> BaseState:
    return controller.base_state()


@router.put("/velocity", response_model=BaseState, status_code=202, responses=ERRORS)
async def base_velocity(command: BaseVelocityCommand, controller: ControllerDep) -> BaseState:
    """Ramp to ``velocity_m_s`` (at the acceleration limit) and keep it for ``duration_s``,
    or until a stop, or until the base must brake for a piste limit."""
    return controller.base_velocity(command.velocity_m_s, command.duration_s)


@router.post("/move", response_model=BaseState, status_code=202, responses=ERRORS)
async def base_move(command: BaseMoveCommand, controller: ControllerDep) -> BaseState:
    """Travel ``distance_m`` along x1 (positive: advance towards the opponent), then stop."""
    return controller.base_move(command.distance_m)


@router.post("/stop", response_model=BaseState, responses=ERRORS)
async def base_stop(controller: ControllerDep) -> BaseState:
    return controller.base_stop()
