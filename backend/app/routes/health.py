"""Health and status: what a load balancer, the dashboard and a script poll."""

from typing import Any

import sqlalchemy as sa
from fastapi import APIRouter, Response
from fastapi.responses import JSONResponse

from backend.app.controllers import catalogue
from backend.app.deps import LabDep, OperatorDep

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/health")
def health(lab: LabDep) -> JSONResponse:
    """200 when the worker runs and the database answers; 503 otherwise."""
    worker_alive = lab.worker.status()["alive"]
    try:
        with lab.engine.connect() as connection:
            connection.execute(sa.text("SELECT 1"))
        database = "ok"
    except sa.exc.DBAPIError as exc:
        database = f"unavailable: {type(exc.orig).__name__}"
    healthy = worker_alive and database == "ok"
    return JSONResponse(
        status_code=200 if healthy else 503,
        content={
            "status": "ok" if healthy else "unhealthy",
            "worker_alive": worker_alive,
            "database": database,
        },
    )


@router.get("/status")
def status(lab: LabDep) -> dict[str, Any]:
    """Backend, E-stop, controller and gains, reference, active run, loop timing, lease."""
    return lab.status()


@router.get("/controllers")
def controllers() -> list[dict[str, Any]]:
    """Every controller type with each gain's default and valid range."""
    return catalogue()


@router.post("/token", status_code=204)
def check_token(_: OperatorDep) -> Response:
    """204 if the request's operator token is right, 401 otherwise; changes nothing (a page
    checks a token as it is entered)."""
    return Response(status_code=204)
