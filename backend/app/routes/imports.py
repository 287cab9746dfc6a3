"""Importing a run file (CSV or MAT, the columns the signals endpoint writes) as a stored
run: listed, analysed (POST /api/identifications with `run_id`) and compared like any run."""

import asyncio
import io
from typing import Annotated, Any

import numpy as np
import scipy.io
from fastapi import APIRouter, Query, Request, status
from sqlmodel import Session
from starlette.concurrency import run_in_threadpool

from backend.app.deps import LabDep, OperatorDep
from backend.app.errors import InvalidInput
from backend.simulation.metrics import step_metrics
from backend.storage.models import Run, RunCreate, RunPublic, RunStatus
from backend.storage.recorder import RunRecorder
from backend.storage.signals import CHANNELS, EXTRA_CHANNELS

router = APIRouter(prefix="/api/runs", tags=["runs"])

MAT_MAGIC = b"MATLAB"
IMPORT_BODY = {
    "requestBody": {
        "required": True,
        "content": {
            "text/csv": {"schema": {"type": "string"}},
            "application/x-matlab-data": {"schema": {"type": "string", "format": "binary"}},
        },
    }
}


def parse_run_file(content: bytes, file_format: str | None) -> np.ndarray:
    """The samples (T, 7) in CHANNELS order; InvalidInput naming the column or `file`."""
    if not content:
        raise InvalidInput("file", "the request body is empty: send the CSV or MAT file")
    if file_format == "mat" or (file_format is None and content.startswith(MAT_MAGIC)):
        return _mat(content)
    return _csv(content)


def _csv(content: bytes) -> np.ndarray:
    try:
        text = content.decode("utf-8-sig")
    except UnicodeDecodeError:
        raise InvalidInput("file", "not UTF-8 text: a CSV with a header line expected") from None
    header, _, rest = text.partition("\n")
    names = [h.strip() for h in header.strip().split(",")]
    # an exported run's CSV may carry the twin's predicted channels after them: not imported
    if sorted(names) not in (sorted(CHANNELS), sorted(CHANNELS + EXTRA_CHANNELS)):
        raise InvalidInput("file", f"header must be {','.join(CHANNELS)}, got {header.strip()!r}")
    try:
        data = np.loadtxt(io.StringIO(rest), delimiter=",", ndmin=2)
    except ValueError as exc:
        raise InvalidInput("file", f"a row is not {len(names)} numbers: {exc}") from None
    if data.shape[1] != len(names):
        raise InvalidInput("file", f"rows need {len(names)} values, got {data.shape[1]}")
    return data[:, [names.index(c) for c in CHANNELS]]


def _mat(content: bytes) -> np.ndarray:
    try:
        mat = scipy.io.loadmat(io.BytesIO(content))
    except Exception as exc:  # scipy raises many kinds for a bad file
        raise InvalidInput("file", f"not a MATLAB v5 file: {exc}") from None
    columns = []
    for name in CHANNELS:
        if name not in mat:
            raise InvalidInput(name, f"the MAT file has no variable {name!r}")
        column = np.asarray(mat[name], dtype=float).ravel()
        columns.append(column)
    lengths = {len(c) for c in columns}
    if len(lengths) != 1:
        raise InvalidInput("file", f"the variables differ in length: {sorted(lengths)}")
    return np.column_stack(columns)


def check_samples(data: np.ndarray) -> float:
    """The period of the samples; InvalidInput for NaN, too few rows or a bad time column."""
    if len(data) < 2:
        raise InvalidInput("file", f"needs at least 2 samples, got {len(data)}")
    for i, name in enumerate(CHANNELS):
        if not np.all(np.isfinite(data[:, i])):
            raise InvalidInput(name, "contains NaN or infinite values")
    dt = np.diff(data[:, 0])
    if not np.all(dt > 0.0):
        raise InvalidInput("t", "must increase from sample to sample")
    return float(np.median(dt))


def parse_import(content: bytes, file_format: str | None) -> tuple[np.ndarray, dict[str, Any]]:
    """The file's samples and their step metrics (in the app's process pool: parsing a
    large file is seconds of CPU that would hold the web process's interpreter)."""
    data = parse_run_file(content, file_format)
    dt = check_samples(data)
    column = {name: data[:, i] for i, name in enumerate(CHANNELS)}
    metrics = step_metrics(
        dt,
        column["reference"],
        column["angle"],
        column["effort"],
        column["base_strain"],
        column["second_strain"],
        t=column["t"],  # over the file's own times
    )[0]
    return data, metrics.as_dict()


def store_import(lab: Any, data: np.ndarray, metrics: dict[str, Any], run: RunCreate) -> RunPublic:
    stored = RunRecorder(lab.engine, run)
    stored.append(data)
    stored.finish(RunStatus.completed, "imported", metrics=metrics)
    with Session(lab.engine) as session:
        return RunPublic.model_validate(session.get(Run, stored.run_id))


@router.post("/import", status_code=status.HTTP_201_CREATED, openapi_extra=IMPORT_BODY)
async def import_run(
    request: Request,
    lab: LabDep,
    _: OperatorDep,
    label: Annotated[str | None, Query(max_length=200)] = None,
    payload_g: Annotated[int | None, Query(ge=0, le=10000)] = None,
    controller: Annotated[str, Query(max_length=40)] = "unknown",
    file_format: Annotated[str | None, Query(alias="format", pattern="^(csv|mat)$")] = None,
) -> RunPublic:
    """The body is the file itself (`text/csv` or a MAT file); 201 the stored run
    (`backend: "import"`, status completed, metrics computed, `t` from 0)."""
    content = await request.body()  # at most FLEXLAB_MAX_UPLOAD_MB (413 beyond)
    media = request.headers.get("content-type", "")
    if file_format is None and "matlab" in media:
        file_format = "mat"
    jobs = request.app.state.jobs
    data, metrics = await asyncio.wrap_future(jobs.submit_one(parse_import, content, file_format))
    run = RunCreate(
        label=label,
        tags=["imported"],
        backend="import",
        payload_g=payload_g,
        controller_type=controller,
        reference={"type": "imported", "format": file_format or "csv"},
    )
    return await run_in_threadpool(store_import, lab, data, metrics, run)
