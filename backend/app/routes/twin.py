"""The digital twin: which model runs beside the loop, and its residual monitor."""

from typing import Any

from fastapi import APIRouter
from pydantic import Field

from backend.app.deps import ControlDep, LabDep
from backend.app.schemas import RequestBody

router = APIRouter(prefix="/api/twin", tags=["twin"])


class TwinRequest(RequestBody):
    model: str = Field(
        examples=["thesis:0", "identified:150 g cup", "commissioned:3"],
        min_length=1,
        max_length=200,
    )


@router.get("")
def get_twin(lab: LabDep) -> dict[str, Any]:
    """The twin's `model`, `residual_rms` per signal (windowed innovation RMS: rad, V, V),
    `mismatch`, the mismatched `signals` and the `reason`, and its design's `window_s`,
    `normal_rms`, `thresholds`; `{"model": null}` without a twin."""
    return lab.twin() or {"model": None}


@router.put("")
def put_twin(body: TwinRequest, lab: LabDep, _: ControlDep) -> dict[str, Any]:
    """Run the twin of `model` (a thesis, identified or commissioned model id) beside the
    loop from now on, kept across plant switches and worker restarts; 400 naming `model`
    for an unknown one. Designing it takes ~1-2 s (off the event loop)."""
    return lab.set_twin(body.model)
