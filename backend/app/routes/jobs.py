"""Long computations in the process pool: their status, progress and result."""

from typing import Any

from fastapi import APIRouter, Request

from backend.app.errors import NotFound

router = APIRouter(prefix="/api/jobs", tags=["jobs"])


@router.get("/{job_id}")
def get_job(job_id: str, request: Request) -> dict[str, Any]:
    """`status` running|completed|failed, `progress` {fraction, elapsed_s, eta_s}, `result`
    once completed, `error` if failed."""
    job = request.app.state.jobs.get(job_id)
    if job is None:
        raise NotFound(f"no job {job_id}")
    return job.public()
