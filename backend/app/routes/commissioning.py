"""Commissioning: one action that identifies the mounted payload, assembles its
model, designs the controller on it and verifies it; its progress and results, cancel, the
report, and "use this controller"."""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, Response, status
from pydantic import Field, field_validator

from backend.app.commissioning.procedure import CommissioningRequest
from backend.app.commissioning.report import render_report
from backend.app.commissioning.service import Commissionings
from backend.app.deps import ROW_ID_MAX, ControlDep, LabDep, RowId, SessionDep
from backend.app.errors import Conflict, NotFound
from backend.app.schemas import ControllerSpec, RequestBody
from backend.storage.commissionings import (
    Commissioning,
    CommissioningStatus,
    list_commissionings,
)

router = APIRouter(prefix="/api/commissioning", tags=["commissioning"])

MAX_PAGE = 500
RESULT_KEYS = (
    "friction",
    "rigid",
    "strain",
    "model_id",
    "controller",
    "predicted",
    "measured",
    "agreement",
)
"""The results every commissioning shows (None until the step gave them)."""
MIN_STEP_DEG, MAX_STEP_DEG = 5.0, 120.0


class CommissioningBody(RequestBody):
    """`POST /api/commissioning`: what is mounted (a label only: the procedure is told no
    payload mass) and the verification run's step."""

    payload_label: str = Field(min_length=1, max_length=100, examples=["150 g cup"])
    verify_step_deg: float = Field(
        default=100.0,
        description=f"The verification run's step [deg]: {MIN_STEP_DEG:g} <= |x| <="
        f" {MAX_STEP_DEG:g}",
        examples=[100.0],
    )

    @field_validator("payload_label")
    @classmethod
    def _not_blank(cls, value: str) -> str:
        if not value.strip():
            raise ValueError("must not be blank")
        return value

    @field_validator("verify_step_deg")
    @classmethod
    def _step_magnitude(cls, value: float) -> float:
        if not MIN_STEP_DEG <= abs(value) <= MAX_STEP_DEG:
            raise ValueError(
                f"the step's magnitude must be {MIN_STEP_DEG:g}..{MAX_STEP_DEG:g} deg, got"
                f" {value:g}"
            )
        return value


def service(request: Request) -> Commissionings:
    return request.app.state.commissionings


def public(row: Commissioning, signals: bool = True) -> dict[str, Any]:
    """The commissioning as the API shows it (`signals` False: the predicted and measured
    metrics without their signals, as the list shows them)."""
    results = {key: None for key in RESULT_KEYS} | dict(row.results or {})
    if not signals:
        for key in ("predicted", "measured"):
            if isinstance(results[key], dict):
                results[key] = {k: v for k, v in results[key].items() if k != "signals"}
    return {
        "id": row.id,
        "payload_label": row.payload_label,
        "verify_step_deg": row.verify_step_deg,
        "status": row.status,
        "step": row.step,
        "progress": {"fraction": row.progress, "eta_s": row.eta_s},
        "results": results,
        "reason": row.reason,
        "rig_time_s": row.rig_time_s,
        "model": row.model,
        "created_at": row.created_at,
        "ended_at": row.ended_at,
    }


def _get(session: SessionDep, commissioning_id: int) -> Commissioning:
    row = session.get(Commissioning, commissioning_id)
    if row is None:
        raise NotFound(f"no commissioning {commissioning_id}")
    return row


@router.post("", status_code=status.HTTP_202_ACCEPTED)
def start_commissioning(body: CommissioningBody, request: Request, _: ControlDep) -> dict[str, int]:
    """Start the procedure (home, friction, Algorithm I, multisine, model, design,
    verification) on the rig; 202 at once with its `id`. 409 while a run, an
    identification or another commissioning is active or the E-stop is latched."""
    commissioning_id = service(request).start(
        CommissioningRequest(body.payload_label, body.verify_step_deg)
    )
    return {"id": commissioning_id}


@router.get("")
def get_commissionings(
    session: SessionDep,
    commissioning_status: Annotated[CommissioningStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: Annotated[int, Query(ge=0, le=ROW_ID_MAX)] = 0,
) -> dict[str, Any]:
    """Newest first; each without the verification's signals (GET one for them)."""
    rows, total = list_commissionings(session, commissioning_status, limit=limit, offset=offset)
    return {
        "items": [public(row, signals=False) for row in rows],
        "total": total,
        "limit": limit,
        "offset": offset,
    }


@router.get("/{commissioning_id}")
def get_commissioning(commissioning_id: RowId, session: SessionDep) -> dict[str, Any]:
    return public(_get(session, commissioning_id))


@router.post("/{commissioning_id}/cancel")
def cancel_commissioning(
    commissioning_id: RowId, request: Request, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Stop the running step (zero current); it ends `cancelled` and no model is stored.
    409 unless running."""
    service(request).cancel(commissioning_id)
    session.expire_all()
    return public(_get(session, commissioning_id))


@router.get("/{commissioning_id}/report", response_class=Response)
def get_report(commissioning_id: RowId, session: SessionDep) -> Response:
    """A self-contained HTML file (`commissioning-<id>.html`, Plotly inlined, nothing
    loaded from the network): the identified tables beside the thesis's, the design, the
    verification and each step's rig time; for a failed or cancelled one what it reached."""
    html = render_report(public(_get(session, commissioning_id)))
    filename = f"commissioning-{commissioning_id}.html"
    return Response(
        html,
        media_type="text/html; charset=utf-8",
        headers={"Content-Disposition": f'attachment; filename="{filename}"'},
    )


@router.post("/{commissioning_id}/use")
def use_controller(
    commissioning_id: RowId, lab: LabDep, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Select the designed controller with its gains as the live one (pre-flighted like
    `PUT /api/controller`); 409 unless the commissioning completed."""
    row = _get(session, commissioning_id)
    if row.status != CommissioningStatus.completed:
        raise Conflict(
            f"commissioning {commissioning_id} is {row.status.value}: only a completed one's"
            " controller can be used"
        )
    designed = (row.results or {}).get("controller") or {}
    spec = ControllerSpec(type=designed["type"], **designed.get("gains", {}))
    state = lab.select_controller(spec, field_prefix="controller.", force=False)
    return {"commissioning_id": commissioning_id, "controller": state.model_dump()}
