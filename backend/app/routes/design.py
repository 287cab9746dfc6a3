"""Design and analysis in the process pool: the PD gain surface (a job with progress),
the LQR design and the loop margins (answered when computed)."""

import math
from typing import Any

import numpy as np
from fastapi import APIRouter, Request, status
from pydantic import Field, field_validator

from backend.app.controllers import full_gains
from backend.app.deps import OperatorDep, SessionDep
from backend.app.errors import InvalidInput
from backend.app.plant_models import DEFAULT_MODEL, resolve
from backend.app.schemas import ControllerSpec, RequestBody
from backend.app.tasks import loop_margins, lqr_design, pd_surface_combine, pd_surface_part
from backend.control.lqr import N_STATES, STATE_NAMES, THESIS_Q, THESIS_R
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S

router = APIRouter(tags=["design"])

DESIGN_ERRORS = (ValueError, TypeError, ArithmeticError)
"""What python-control / numpy raise for a design they cannot make (ControlArgument is a
TypeError, LinAlgError a ValueError): the request's numbers, so 422."""

SURFACE_PARTS = 10
"""Tasks a gain surface is split into (along Kp) at least: its progress steps."""
PART_SIM_S = 500.0
"""Simulated seconds per task at most (~0.7 s of work) where the Kp rows allow."""


def _parts(body: "PDSurfaceRequest") -> int:
    work = body.kp_points * body.kd_points * body.duration_s
    return min(body.kp_points, max(SURFACE_PARTS, math.ceil(work / PART_SIM_S)))


class PDSurfaceRequest(RequestBody):
    model: str = Field(default=DEFAULT_MODEL, description="An id of GET /api/models")
    step_deg: float = Field(default=100.0, ge=-180.0, le=180.0)
    linear: bool = Field(default=False, description="Linear model only (no friction, backlash)")
    kp_min: float = Field(default=0.1, gt=0.0, le=20.0)
    kp_max: float = Field(default=5.0, gt=0.0, le=20.0)
    kd_min: float = Field(default=0.1, ge=0.0, le=10.0)
    kd_max: float = Field(default=3.0, ge=0.0, le=10.0)
    kp_points: int = Field(default=50, ge=2, le=100)
    kd_points: int = Field(default=50, ge=2, le=100)
    current_limit_a: float = Field(default=MOTOR_CURRENT_LIMIT_A, gt=0.0, le=MOTOR_CURRENT_LIMIT_A)
    duration_s: float = Field(default=10.0, gt=0.0, le=30.0)

    @field_validator("step_deg")
    @classmethod
    def _non_zero(cls, value: float) -> float:
        if value == 0.0:
            raise ValueError("must be non-zero")
        return value


class LQRRequest(RequestBody):
    model: str = DEFAULT_MODEL
    Q: list[float] | list[list[float]] | None = Field(
        default=None, description="9 diagonal values or a 9x9 matrix (default Eq 4-4)"
    )
    R: float = Field(default=1.0, gt=0.0, le=1e6)
    dt: float = Field(default=SAMPLE_PERIOD_S, gt=0.0, le=0.1)


class MarginsRequest(RequestBody):
    model: str = DEFAULT_MODEL
    controller: ControllerSpec = Field(default_factory=lambda: ControllerSpec(type="pidp"))
    points: int = Field(default=400, ge=50, le=4000)


def _jobs(request: Request):
    return request.app.state.jobs


@router.post("/api/design/pd-surface", status_code=status.HTTP_202_ACCEPTED)
def pd_surface(
    body: PDSurfaceRequest, request: Request, session: SessionDep, _: OperatorDep
) -> dict[str, Any]:
    """F = IAE + penalties on the Kp x Kd grid (Sec 3.1, Figures 3-1...3-4) for a step on the
    model: 202 with the job (`GET /api/jobs/{id}` for progress and the surface)."""
    for low, high in (("kp_min", "kp_max"), ("kd_min", "kd_max")):
        if getattr(body, low) >= getattr(body, high):
            raise InvalidInput(high, f"must exceed {low} ({getattr(body, low)})")
    plant = resolve(session, body.model)
    kp = np.linspace(body.kp_min, body.kp_max, body.kp_points)
    kd = np.linspace(body.kd_min, body.kd_max, body.kd_points).tolist()
    parts = [
        (
            pd_surface_part,
            (
                plant.model,
                plant.friction,
                body.linear,
                body.step_deg,
                chunk.tolist(),
                kd,
                body.current_limit_a,
                body.duration_s,
            ),
        )
        for chunk in np.array_split(kp, _parts(body))
    ]
    return _jobs(request).submit("pd-surface", parts, pd_surface_combine).public()


def _q_matrix(Q: list | None) -> list[list[float]]:
    if Q is None:
        return THESIS_Q.tolist()
    if all(isinstance(v, float | int) for v in Q):
        if len(Q) != N_STATES:
            raise InvalidInput("Q", f"needs {N_STATES} diagonal values, got {len(Q)}")
        return np.diag(Q).tolist()
    if len(Q) != N_STATES or any(len(row) != N_STATES for row in Q):
        raise InvalidInput("Q", f"must be {N_STATES}x{N_STATES}")
    return Q


@router.get("/api/design/lqr/defaults")
def lqr_defaults() -> dict[str, Any]:
    """The LQR design's defaults (Q, R of Eq 4-4, the loop's dt) and the state names of
    Eq 4-3, for anyone (the Design page fills its Q grid before a first design)."""
    return {
        "states": list(STATE_NAMES),
        "Q": THESIS_Q.tolist(),
        "R": float(THESIS_R[0, 0]),
        "dt": SAMPLE_PERIOD_S,
    }


@router.post("/api/design/lqr")
def lqr(body: LQRRequest, request: Request, session: SessionDep, _: OperatorDep) -> dict[str, Any]:
    """Discrete LQR on the nine-state model of Eq 4-3 (Q, R of Eq 4-4 by default: K of
    Eq 4-5 for thesis:0)."""
    plant = resolve(session, body.model)
    Q = _q_matrix(body.Q)
    try:
        result = _jobs(request).run(lqr_design, plant.model, Q, body.R, body.dt)
    except DESIGN_ERRORS as exc:
        raise InvalidInput("Q", f"no LQR for this Q, R: {exc}") from None
    return {"model": plant.id, **result}


@router.post("/api/analysis/margins")
def margins(
    body: MarginsRequest, request: Request, session: SessionDep, _: OperatorDep
) -> dict[str, Any]:
    """Margins, Nyquist/Bode data of the loop broken at the plant input, closed-loop poles
    and beam-mode damping for a controller on a model (`"lpf_hz": null`: no low-pass)."""
    plant = resolve(session, body.model)
    spec = body.controller
    gains = spec.gains
    no_lpf = "lpf_hz" in gains and gains["lpf_hz"] is None
    checked = {k: v for k, v in gains.items() if not (k == "lpf_hz" and v is None)}
    full = full_gains(spec.type, checked, "controller.")
    if no_lpf:
        full["lpf_hz"] = None
    try:
        result = _jobs(request).run(loop_margins, spec.type, full, plant.model, body.points)
    except DESIGN_ERRORS as exc:
        raise InvalidInput("controller", str(exc)) from None
    return {"model": plant.id, "controller": {"type": spec.type, "gains": full}, **result}
