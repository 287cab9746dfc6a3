"""Homing: bring the arm to 0 deg under the worker's gentle homing controller."""

from typing import Any

from fastapi import APIRouter

from backend.app.deps import ControlDep, LabDep

router = APIRouter(prefix="/api/home", tags=["control"])


@router.post("")
def home(lab: LabDep, _: ControlDep) -> dict[str, Any]:
    """200 `{angle_deg, speed_rad_s, elapsed_s}` once home (|angle| <= 0.5 deg, |speed| <=
    0.015 rad/s); 409 when refused (run active, E-stop latched, busy); 504 when not home
    within 15 s."""
    return lab.home()
