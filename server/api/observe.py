"""The observed opponent from an external tracker (issue 16): ``/v1/opponent``.

In robot mode there is no simulator: a camera or a motion-capture system that tracks the
opponent posts each pose it sees (:class:`protocol.messages.OpponentObservation`, on its own
scene clock, increasing), and the telemetry carries the latest one to the brain exactly as it
carries the simulated scene's sensor in virtual mode. ``POST`` and ``DELETE`` change what the
brain sees, so they need the bearer token like the other commands (``server/auth.py``).
"""

from __future__ import annotations

from fastapi import APIRouter

from protocol.messages import ErrorBody, OpponentAccepted, OpponentObservation
from server.api.deps import ControllerDep

router = APIRouter(tags=["opponent"])

OPPONENT_ERRORS: dict[int | str, dict[str, object]] = {
    409: {"model": ErrorBody, "description": "a simulated scene is loaded: it plays the "
          "opponent"},
    422: {"model": ErrorBody, "description": "a field fails validation, or t_s does not "
          "increase"},
}


@router.post("/opponent", response_model=OpponentAccepted, responses=OPPONENT_ERRORS)
async def post_opponent(observation: OpponentObservation,
                        controller: ControllerDep) -> OpponentAccepted:
    """One observed pose of the opponent (body box, blade points) at ``t_s`` on the tracker's
    scene clock; it must be later than the previous one."""
    accepted, t_s = controller.opponent.post(observation, controller.scene)
    return OpponentAccepted(accepted=accepted, t_s=t_s)


@router.get("/opponent", response_model=OpponentObservation | None)
async def get_opponent(controller: ControllerDep) -> OpponentObservation | None:
    """The opponent as the telemetry reports it now (the scene's sensor or the tracker's last
    pose); null when there is none."""
    return controller.opponent.current(controller.scene)


@router.delete("/opponent", response_model=OpponentAccepted)
async def delete_opponent(controller: ControllerDep) -> OpponentAccepted:
    """Forget the tracker's poses (a new bout: its clock may start again from 0)."""
    controller.opponent.reset()
    return OpponentAccepted(accepted=0, t_s=0.0)
