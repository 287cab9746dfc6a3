"""The live controller: select it with its gains, or change some gains."""

from typing import Annotated, Any

from fastapi import APIRouter, Body

from backend.app.deps import ControlDep, LabDep
from backend.app.errors import NotFound
from backend.app.schemas import ControllerSpec, ControllerState

router = APIRouter(prefix="/api/controller", tags=["controller"])


@router.get("")
def get_controller(lab: LabDep) -> ControllerState:
    current = lab.controller()
    if current is None:
        raise NotFound("no controller selected")
    return current


@router.put("")
def put_controller(spec: ControllerSpec, lab: LabDep, _: ControlDep) -> ControllerState:
    """Select the controller (missing gains take their defaults), applied at the next tick."""
    return lab.select_controller(spec)


@router.patch("/gains")
def patch_gains(
    lab: LabDep, _: ControlDep, gains: Annotated[dict[str, Any], Body(examples=[{"kp": 3.2}])]
) -> ControllerState:
    """Change some gains of the live controller; the others keep their values."""
    return lab.update_gains(gains)
