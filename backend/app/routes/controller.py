"""The live controller: select it with its gains, or change some gains (each pre-flighted:
a predicted-unstable one is refused unless `"force": true`), or ask for the verdict."""

from typing import Annotated, Any

from fastapi import APIRouter, Body

from backend.app.controllers import checked_gains, full_gains
from backend.app.deps import ControlDep, LabDep, OperatorDep
from backend.app.errors import Conflict, InvalidInput, NotFound
from backend.app.schemas import ControllerSelection, ControllerState, PreflightRequest

router = APIRouter(prefix="/api/controller", tags=["controller"])


@router.get("")
def get_controller(lab: LabDep) -> ControllerState:
    current = lab.controller()
    if current is None:
        raise NotFound("no controller selected")
    return current


@router.put("")
def put_controller(spec: ControllerSelection, lab: LabDep, _: ControlDep) -> ControllerState:
    """Select the controller (missing gains take their defaults), applied at the next tick;
    409 `predicted unstable` with the `analysis` unless `"force": true`."""
    return lab.select_controller(spec, force=spec.force)


@router.patch("/gains")
def patch_gains(
    lab: LabDep, _: ControlDep, gains: Annotated[dict[str, Any], Body(examples=[{"kp": 3.2}])]
) -> ControllerState:
    """Change some gains of the live controller; the others keep their values (`"force":
    true` applies a predicted-unstable result)."""
    gains = dict(gains)
    force = gains.pop("force", False)
    if not isinstance(force, bool):
        raise InvalidInput("force", f"must be true or false, got {force!r}")
    return lab.update_gains(gains, force=force)


@router.post("/preflight")
def preflight(body: PreflightRequest, lab: LabDep, _: OperatorDep) -> dict[str, Any]:
    """The pre-flight verdict on a controller (stable, predicted unstable or not
    analysable) on the current plant model; changes nothing."""
    gains = body.gains
    if body.type is None:
        live = lab.controller()
        if live is None:
            raise Conflict("no controller selected: give the type")
        controller_type = live.type
        checked_gains(controller_type, gains)
        full = {**live.gains, **gains}
    else:
        controller_type = body.type
        full = full_gains(controller_type, gains)
    return lab.preflight(controller_type, full).public()
