"""The benchmark as a job: every controller (or those named) on the full
nonlinear model with noise per payload and step, rows measured against the time-optimal
limit, with the step responses the Benchmark page overlays; the newest finished one kept."""

from __future__ import annotations

import threading
from collections import deque
from functools import partial
from typing import Any

from fastapi import APIRouter, Request, status
from pydantic import Field, field_validator

from backend.app.deps import OperatorDep
from backend.app.errors import InvalidInput, NotFound
from backend.app.jobs import Job
from backend.app.schemas import RequestBody
from backend.app.tasks import benchmark_combine, benchmark_part
from backend.control.registry import CONTROLLERS
from hardware.params import PAYLOADS

router = APIRouter(prefix="/api/benchmark", tags=["benchmark"])

MAX_SIMULATIONS = 320
"""Simulations (controllers x payloads x steps x seeds) one benchmark may ask for: the
default grid of seven controllers is 56; 320 is that grid with five seeds, and a little."""
MAX_SIMULATED_S = 3200.0
"""Simulated seconds one benchmark may ask for (the default grid: 560 s)."""
MIN_DURATION_S = 2.0
"""The shortest simulation: a 30 deg step at 0 g takes 0.73 s at the physical limit, and
the second-strain residual is measured from that + 0.5 s to the end."""
MAX_ROBUSTNESS_DRAWS = 50
"""Draws of model uncertainty per payload one robustness study may ask for: with the default
grid, 50 draws on four payloads (and PIDP's reference run) keep the job within
`MAX_SIMULATIONS` (257 simulations)."""
KEEP_BENCHMARKS = 20
"""Benchmark jobs remembered for `latest` (the newest finished one is kept regardless)."""


class RobustnessRequest(RequestBody):
    """The Monte Carlo robustness study beside the benchmark: `controller`
    (its registry defaults) on `draws` draws of model uncertainty per payload of the
    benchmark (mode frequencies +-10 %, damping +-30 %, friction +-30 %, backlash 0-4 deg),
    100 deg steps of the benchmark's duration; the draws are those of study `seed`."""

    controller: str = Field(description="registry name")
    draws: int = Field(ge=1, le=MAX_ROBUSTNESS_DRAWS, description="draws per payload")
    seed: int = Field(default=0, ge=0, le=2**31 - 1, description="the study's seed")

    @field_validator("controller")
    @classmethod
    def _known(cls, value: str) -> str:
        if value not in CONTROLLERS:
            raise ValueError(f"unknown controller {value!r} (known: {', '.join(CONTROLLERS)})")
        return value


class BenchmarkRequest(RequestBody):
    payloads: list[int] = Field(
        default=[0, 75, 150, 380], min_length=1, max_length=len(PAYLOADS), description="[g]"
    )
    steps_deg: list[float] = Field(default=[30.0, 100.0], min_length=1, max_length=4)
    seeds: int = Field(default=1, ge=1, le=10, description="noise seeds; metrics are means")
    controllers: list[str] | None = Field(
        default=None, min_length=1, description="registry names; null: every controller"
    )
    duration_s: float = Field(default=10.0, ge=MIN_DURATION_S, le=30.0)
    robustness: RobustnessRequest | None = Field(
        default=None, description="the robustness study too (the result's `robustness`)"
    )

    @field_validator("payloads")
    @classmethod
    def _thesis_payloads(cls, values: list[int]) -> list[int]:
        for value in values:
            if value not in PAYLOADS:
                known = ", ".join(str(p) for p in PAYLOADS)
                raise ValueError(f"{value} g is not a thesis payload ({known})")
        return _unique(values)

    @field_validator("steps_deg")
    @classmethod
    def _steps(cls, values: list[float]) -> list[float]:
        for value in values:
            if value == 0.0 or abs(value) > 180.0:
                raise ValueError(f"{value:g} deg: a step must be non-zero and within 180 deg")
        return _unique(values)

    @field_validator("controllers")
    @classmethod
    def _known(cls, values: list[str] | None) -> list[str] | None:
        if values is None:
            return None
        for value in values:
            if value not in CONTROLLERS:
                raise ValueError(f"unknown controller {value!r} (known: {', '.join(CONTROLLERS)})")
        return _unique(values)


def _unique(values: list) -> list:
    if len(set(values)) != len(values):
        raise ValueError("each value once")
    return values


class BenchmarkRecord:
    """The benchmark jobs this app started (their requests beside them) and the newest one
    that completed: in memory, for `GET /api/benchmark/latest`."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._jobs: deque[tuple[Job, dict[str, Any]]] = deque(maxlen=KEEP_BENCHMARKS)
        self._latest: tuple[Job, dict[str, Any]] | None = None

    def add(self, job: Job, request: dict[str, Any]) -> None:
        with self._lock:
            self._remember_finished()
            self._jobs.append((job, request))

    def latest(self) -> tuple[Job, dict[str, Any]] | None:
        with self._lock:
            self._remember_finished()
            return self._latest

    def _remember_finished(self) -> None:
        done = [entry for entry in self._jobs if entry[0].status == "completed"]
        if self._latest is not None:
            done.append(self._latest)
        if done:
            self._latest = max(done, key=lambda entry: entry[0].ended or 0.0)


def record(request: Request) -> BenchmarkRecord:
    return request.app.state.benchmarks


@router.post("", status_code=status.HTTP_202_ACCEPTED)
def start_benchmark(body: BenchmarkRequest, request: Request, _: OperatorDep) -> dict[str, Any]:
    """The benchmark of the grid as a job: 202 with it (`GET /api/jobs/{id}` for progress
    and, once completed, `{"time_optimal_s", "rows", "responses"}`, and "robustness" when
    asked). One pool task per row (a controller on a payload and a step, all its seeds),
    then one per robustness draw (and PIDP's reference run)."""
    controllers = body.controllers or list(CONTROLLERS)
    rows = len(controllers) * len(body.payloads) * len(body.steps_deg)
    simulations = rows * body.seeds
    if simulations > MAX_SIMULATIONS:
        raise InvalidInput(
            "seeds" if body.seeds > 1 else "steps_deg",
            f"{simulations} simulations ({len(controllers)} controllers x {len(body.payloads)}"
            f" payloads x {len(body.steps_deg)} steps x {body.seeds} seeds): at most"
            f" {MAX_SIMULATIONS}",
        )
    if simulations * body.duration_s > MAX_SIMULATED_S:
        raise InvalidInput(
            "duration_s",
            f"{simulations} simulations of {body.duration_s:g} s: at most {MAX_SIMULATED_S:g}"
            " simulated seconds in all",
        )
    parts = [
        (benchmark_part, (controller, payload_g, step_deg, body.seeds, body.duration_s))
        for payload_g in body.payloads
        for step_deg in body.steps_deg
        for controller in controllers
    ]
    combine = partial(benchmark_combine, payloads=body.payloads, steps_deg=body.steps_deg)
    if body.robustness is not None:
        robust_parts, robust_combine = _robustness_job(body, body.robustness, simulations)
        parts += robust_parts
        combine = partial(
            combine, robustness_parts=len(robust_parts), robustness_combine=robust_combine
        )
    job = request.app.state.jobs.submit("benchmark", parts, combine)
    kept = body.model_dump(exclude={"robustness"} if body.robustness is None else set())
    record(request).add(job, {**kept, "controllers": controllers})
    return job.public()


def _robustness_job(
    body: BenchmarkRequest, study: RobustnessRequest, simulations: int
) -> tuple[list, Any]:
    """The robustness study's parts and combine (`robustness_job`), within the benchmark's
    budget of simulations (`simulations` its rows' already) and simulated seconds."""
    from backend.simulation.benchmark import robustness_job  # the web process needs it only here

    draws = study.draws * len(body.payloads) + 1  # and PIDP's reference run
    total = simulations + draws
    if total > MAX_SIMULATIONS:
        raise InvalidInput(
            "robustness.draws",
            f"{simulations} benchmark simulations and {draws} of the robustness study"
            f" ({study.draws} draws x {len(body.payloads)} payloads, and PIDP's reference):"
            f" at most {MAX_SIMULATIONS}",
        )
    if total * body.duration_s > MAX_SIMULATED_S:
        raise InvalidInput(
            "robustness.draws",
            f"{total} simulations (the robustness study's included) of {body.duration_s:g} s:"
            f" at most {MAX_SIMULATED_S:g} simulated seconds in all",
        )
    return robustness_job(
        study.controller, body.payloads, study.draws, study.seed, duration_s=body.duration_s
    )


@router.get("/latest")
def latest_benchmark(request: Request) -> dict[str, Any]:
    """The newest completed benchmark of this app's life: the job (as `GET /api/jobs/{id}`)
    and the `request` it ran; 404 before any completed."""
    latest = record(request).latest()
    if latest is None:
        raise NotFound("no benchmark has completed since the app started")
    job, body = latest
    return {**job.public(), "request": body}
