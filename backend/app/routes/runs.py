"""Runs: start one on the worker, list and read the stored ones, their signals, delete."""

import io
from typing import Annotated, Literal

import numpy as np
import scipy.io
from fastapi import APIRouter, Query, Response, status
from sqlmodel import Session

from backend.app.deps import ROW_ID_MAX, ControlDep, LabDep, OperatorDep, RowId, SessionDep
from backend.app.errors import Conflict, NotFound
from backend.app.schemas import RunPage, RunRequest
from backend.storage.errors import RunNotFound
from backend.storage.models import Run, RunPublic, RunStatus
from backend.storage.runs import delete_run, list_runs
from backend.storage.signals import read_signals

router = APIRouter(prefix="/api/runs", tags=["runs"])

MAX_PAGE = 500


def _run(session: Session, run_id: int) -> Run:
    run = session.get(Run, run_id)
    if run is None:
        raise NotFound(f"no run {run_id}")
    return run


@router.post("", status_code=status.HTTP_201_CREATED)
def start_run(request: RunRequest, lab: LabDep, session: SessionDep, _: ControlDep) -> RunPublic:
    """Start a run on the worker (409 if a run is active or the E-stop is latched)."""
    return _run(session, lab.start_run(request))


@router.get("")
def get_runs(
    session: SessionDep,
    label: str | None = None,
    tag: str | None = None,
    controller: str | None = None,
    run_status: Annotated[RunStatus | None, Query(alias="status")] = None,
    limit: Annotated[int, Query(ge=1, le=MAX_PAGE)] = 50,
    offset: Annotated[int, Query(ge=0, le=ROW_ID_MAX)] = 0,
) -> RunPage:
    """Newest first; `label` matches a substring, `tag` one tag, `controller` the type."""
    page, total = list_runs(
        session,
        label=label or None,
        tag=tag or None,
        controller_type=controller or None,
        status=run_status,
        limit=limit,
        offset=offset,
    )
    return RunPage(
        items=[RunPublic.model_validate(run) for run in page],
        total=total,
        limit=limit,
        offset=offset,
    )


@router.get("/{run_id}")
def get_run(run_id: RowId, session: SessionDep) -> RunPublic:
    return _run(session, run_id)


@router.post("/{run_id}/stop")
def stop_run(run_id: RowId, lab: LabDep, session: SessionDep, _: ControlDep) -> RunPublic:
    """Stop the executing run; it is stored as stopped."""
    _run(session, run_id)
    lab.stop_run(run_id)
    session.expire_all()
    return _run(session, run_id)


@router.get("/{run_id}/signals", response_model=None)
def get_signals(
    run_id: RowId, session: SessionDep, format: Literal["json", "csv", "mat"] = "json"
) -> Response | dict[str, list[float]]:
    """Columns t, reference, angle, speed, base_strain, second_strain, effort (SI units),
    then, for a run recorded beside the digital twin, predicted_angle,
    predicted_base_strain, predicted_second_strain (null in JSON, nan in CSV where it had none)."""
    try:
        signals = read_signals(session, run_id)
    except RunNotFound:
        raise NotFound(f"no run {run_id}") from None
    if format == "json":
        return {
            channel: [None if v != v else v for v in values.tolist()]
            for channel, values in signals.items()
        }
    channels = list(signals)
    if format == "csv":
        text = io.StringIO()
        table = np.column_stack([signals[channel] for channel in channels])
        np.savetxt(text, table, delimiter=",", header=",".join(channels), comments="", fmt="%.9g")
        return _download(text.getvalue().encode(), "text/csv", f"run-{run_id}.csv")
    data = io.BytesIO()
    scipy.io.savemat(data, {channel: signals[channel].reshape(-1, 1) for channel in channels})
    return _download(data.getvalue(), "application/x-matlab-data", f"run-{run_id}.mat")


def _download(content: bytes, media_type: str, filename: str) -> Response:
    headers = {"Content-Disposition": f'attachment; filename="{filename}"'}
    return Response(content, media_type=media_type, headers=headers)


@router.delete("/{run_id}", status_code=status.HTTP_204_NO_CONTENT)
def remove_run(run_id: RowId, lab: LabDep, session: SessionDep, _: OperatorDep) -> Response:
    """Delete the run with its signals; 409 while it executes."""
    if lab.persister.tracked(run_id) is not None:
        raise Conflict(f"run {run_id} is executing: stop it first")
    if not delete_run(session, run_id):
        raise NotFound(f"no run {run_id}")
    return Response(status_code=status.HTTP_204_NO_CONTENT)
