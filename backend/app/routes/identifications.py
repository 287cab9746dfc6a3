"""Identifications: launch an experiment (or the analysis of a stored run), follow its
progress, read its results, cancel it."""

from typing import Annotated, Any

from fastapi import APIRouter, Query, Request, status

from backend.app.deps import ROW_ID_MAX, ControlDep, RowId, SessionDep
from backend.app.errors import NotFound
from backend.app.identify import IdentificationRequest, Identifications
from backend.storage.identifications import (
    Identification,
    IdentificationKind,
    IdentificationStatus,
    list_identifications,
)
from hardware.params import PAYLOADS

router = APIRouter(prefix="/api/identifications", tags=["identification"])

MAX_PAGE = 500


def service(request: Request) -> Identifications:
    return request.app.state.identifications


def public(row: Identification) -> dict[str, Any]:
    """The identification as the API shows it: progress with elapsed and ETA (null once
    not running), the results (None until completed or rejected), the quality gate's
    `rejection_reasons` and `accepted_at` (null until an operator accepts a rejected one)
    and the thesis's values for the same payload."""
    duration_s = float(row.config.get("duration_s") or 0.0)
    fraction = float(row.progress)
    running = row.status == IdentificationStatus.running
    results = None
    if row.status in (IdentificationStatus.completed, IdentificationStatus.rejected):
        results = {
            "frequency_response": row.frequency_response,
            "parameters": row.parameters,
            "residuals": row.residuals,
            "goodness": row.goodness,
        }
    thesis = PAYLOADS.get(row.payload_g)
    return {
        "id": row.id,
        "kind": row.kind,
        "status": row.status,
        "payload_label": row.payload_label,
        "payload_g": row.payload_g,
        "config": row.config,
        "run_id": row.run_id,
        "progress": {
            "fraction": fraction,
            # Once not running: the experiment time it took (until it stopped, if
            # cancelled or aborted), and no ETA.
            "elapsed_s": fraction * duration_s if running else row.experiment_s,
            "eta_s": (1.0 - fraction) * duration_s if running else None,
        },
        "error": row.error,
        "rejection_reasons": row.rejection_reasons,
        "accepted_at": row.accepted_at,
        "experiment_s": row.experiment_s,
        "analysis_s": row.analysis_s,
        "created_at": row.created_at,
        "ended_at": row.ended_at,
        "results": results,
        "thesis": None
        if thesis is None
        else {
            "payload_g": thesis.payload_g,
            "rigid": {"b1": thesis.rigid.b1, "a2": thesis.rigid.a2, "a3": thesis.rigid.a3},
            "base_modes": [_mode(m) for m in thesis.base_modes],
            "second_modes": [_mode(m) for m in thesis.second_modes],
        },
    }


def _mode(m: Any) -> dict[str, float]:
    return {"frequency_hz": m.frequency_hz, "gain": m.gain, "damping": m.damping}


def _get(session: SessionDep, identification_id: int) -> Identification:
    row = session.get(Identification, identification_id)
    if row is None:
        raise NotFound(f"no identification {identification_id}")
    return row


@router.post("", status_code=status.HTTP_202_ACCEPTED)
def start_identification(
    body: IdentificationRequest, request: Request, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Start the experiment on the worker (or, with `run_id`, analyse that stored run);
    202 at once with the identification (`id`, `status`, `progress`)."""
    identification_id = service(request).start(body)
    return public(_get(session, identification_id))


@router.get("")
def get_identifications(
    session: SessionDep,
    kind: IdentificationKind | None = None,
    payload_label: str | None = None,
    identification_status: Annotated[IdentificationStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: Annotated[int, Query(ge=0, le=ROW_ID_MAX)] = 0,
) -> dict[str, Any]:
    """Newest first; `kind`, `payload_label` and `status` match exactly."""
    page, total = list_identifications(
        session,
        kind=kind,
        payload_label=payload_label or None,
        status=identification_status,
        limit=limit,
        offset=offset,
    )
    return {"items": [public(r) for r in page], "total": total, "limit": limit, "offset": offset}


@router.get("/{identification_id}")
def get_identification(identification_id: RowId, session: SessionDep) -> dict[str, Any]:
    return public(_get(session, identification_id))


@router.post("/{identification_id}/cancel")
def cancel_identification(
    identification_id: RowId, request: Request, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """Stop the running experiment: the zero-current safe state; it ends `cancelled`."""
    service(request).cancel(identification_id)
    session.expire_all()
    return public(_get(session, identification_id))


@router.post("/{identification_id}/accept")
def accept_identification(
    identification_id: RowId, request: Request, session: SessionDep, _: ControlDep
) -> dict[str, Any]:
    """An operator accepts a `rejected` identification despite its `rejection_reasons`:
    `accepted_at` is stored and a model is made of it (`/api/models`) like of a completed
    one; 409 unless it is rejected and not yet accepted."""
    service(request).accept(identification_id)
    session.expire_all()
    return public(_get(session, identification_id))
