"""E-stop: latch it (token only, never the lease: anyone with the token can stop the rig)
and reset it (any token holder while no lease is held, else only the lease holder)."""

from typing import Any

from fastapi import APIRouter

from backend.app.deps import ControlDep, LabDep, OperatorDep
from backend.app.schemas import EStopRequest

router = APIRouter(prefix="/api/estop", tags=["estop"])


@router.post("")
async def estop(lab: LabDep, _: OperatorDep, request: EStopRequest | None = None) -> dict[str, Any]:
    """Zero the output and latch the E-stop; an active run aborts. Served on the event
    loop, dependencies included: it never waits for a thread of the pool."""
    return await lab.estop((request or EStopRequest()).reason)


@router.post("/reset")
def reset(lab: LabDep, _: ControlDep) -> dict[str, Any]:
    """Clear the E-stop; 409 while another operator holds the lease."""
    return lab.reset_estop()
