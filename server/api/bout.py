"""What the brain decided in the bout it fences (issue 16 part 7): ``/v1/bout``.

``brain fence`` posts a small annotation after each step of a bout (on guard, attack
detected, chain streamed or too late, the bout's outcome): the detection time, the decision
latency, the planned parry and hit, the predicted blade and the planned foil, sampled. The
Avatar only keeps the latest and gives it to the live page; it never reads it.
"""

from __future__ import annotations

from fastapi import APIRouter

from protocol.messages import BoutAnnotation, ErrorBody
from server.api.deps import ControllerDep

router = APIRouter(tags=["bout"])


@router.put("/bout", response_model=BoutAnnotation,
            responses={422: {"model": ErrorBody, "description": "a field fails validation"}})
async def put_bout(annotation: BoutAnnotation, controller: ControllerDep) -> BoutAnnotation:
    """The brain's account of the bout now (replaces the previous one)."""
    controller.bout = annotation
    return annotation


@router.get("/bout", response_model=BoutAnnotation | None)
async def get_bout(controller: ControllerDep) -> BoutAnnotation | None:
    """The latest account of the bout; null when none was posted."""
    return controller.bout


@router.delete("/bout", response_model=None, status_code=204)
async def delete_bout(controller: ControllerDep) -> None:
    """Forget the account of the bout."""
    controller.bout = None
