"""Identification experiments as the app runs them: request -> plan -> experiment on the
worker (a stored run) -> analysis in the process pool -> results in the identification
table. Or, with `run_id`, the analysis of a stored run (e.g. an imported one).

One service thread per identification waits for its run (writing the progress to its row
about twice a second) and then for the pool; nothing here runs on the event loop thread.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from typing import Any, Literal

from pydantic import Field
from sqlmodel import Session

from backend.app.errors import Conflict, InvalidInput, NotFound
from backend.app.jobs import Jobs
from backend.app.lab import Lab
from backend.app.persister import TrackedRun
from backend.app.plant_models import PlantModel
from backend.app.schemas import RequestBody
from backend.app.tasks import analyse_identification
from backend.identification.driver import run_plan
from backend.identification.gate import DEFAULT_MIN_FIT_PERCENT
from backend.identification.plans import (
    MultisinePlan,
    RampPlan,
    SquareWavePlan,
    SteppedSinePlan,
    log_frequencies,
)
from backend.storage.identifications import (
    Identification,
    IdentificationKind,
    IdentificationStatus,
    create_identification,
    list_identifications,
    update_identification,
)
from backend.storage.models import Run, RunCreate, utc_now
from backend.storage.signals import read_signals
from backend.worker import SIGNALS
from hardware.params import FRICTION
from hardware.plant import Plant, PlantOptions

log = logging.getLogger(__name__)

PROGRESS_EVERY_S = 0.5
ANALYSIS_TIMEOUT_S = 600.0

DEFAULTS: dict[str, dict[str, Any]] = {
    "rigid": {
        "amplitude_deg": 100.0,
        "period_s": 10.0,
        "periods": 4,
        "kp": 1.3,
        "kd": 0.62,
        "max_frequency_hz": 1.0,
        "settle_periods": 1,
        "kinetic_a": None,
        "viscous_a_per_rad_s": None,
    },
    "strain": {
        "f_min_hz": 0.5,
        "f_max_hz": 60.0,
        "points": 80,
        "frequencies_hz": None,
        "amplitude_a": 4.0,
        "periods": 4,
        "settle_s": 3.0,
        "base_modes": 3,
        "second_modes": 2,
        "min_fit_percent": None,
    },
    "friction": {"peak_a": 0.8, "rate_a_per_s": 0.02, "rest_s": 2.0, "settle_s": 2.0},
    "multisine": {
        "f_min_hz": 0.5,
        "f_max_hz": 60.0,
        "components": 60,
        "period_s": 2.0,
        "periods": 4,
        "settle_periods": 2,
        "peak_a": 4.0,
        "base_modes": 3,
        "second_modes": 2,
        "min_fit_percent": None,
    },
}
"""Each kind's parameters with the thesis's values (Sec 2.2.1-2.2.3; multisine: ours).
Rigid's `kinetic_a` / `viscous_a_per_rad_s` (None: looked up, see `rigid_friction`) are the
friction the compensated fit takes off. Strain's and multisine's `min_fit_percent` (None:
the setting `FLEXLAB_IDENTIFICATION_MIN_FIT_PERCENT`) is the quality gate's threshold."""
FAST: dict[str, dict[str, Any]] = {
    "friction": {"peak_a": 0.6, "rate_a_per_s": 0.1, "rest_s": 1.0, "settle_s": 1.0},
}
"""Parameter sets (overrides of DEFAULTS) for a run against the clock, as commissioning uses
them: the friction ramps in 26 s instead of 164 s, as accurate (the motion equation of
`identify_friction` takes the lag of the speed behind the fast ramp into account; on the
default simulator both ramps find breakaway and kinetic within 6 mA at 0 ... 380 g)."""
COMMON = ("kind", "payload_label", "payload_g", "run_id", "delay_samples")


class IdentificationRequest(RequestBody):
    """`kind` and the parameters of that kind (see DEFAULTS); unset ones take defaults."""

    kind: IdentificationKind = Field(strict=False)  # the kind's name
    payload_label: str | None = Field(default=None, min_length=1, max_length=100)
    payload_g: int | None = Field(default=None, ge=0, le=10000)
    run_id: int | None = Field(
        default=None, ge=1, description="Analyse this stored run instead of running an experiment"
    )
    delay_samples: int | None = Field(
        default=None,
        ge=0,
        le=100,
        description="Rig delay [ticks] for the analysis; unset: estimated (strain, "
        "multisine: 0-3), 0 (rigid)",
    )
    amplitude_deg: float | None = Field(default=None, ge=-180.0, le=180.0)
    period_s: float | None = Field(default=None, gt=0.0, le=600.0)
    periods: int | None = Field(default=None, ge=1, le=1000)
    kp: float | None = Field(default=None, gt=0.0, le=20.0)
    kd: float | None = Field(default=None, ge=0.0, le=10.0)
    max_frequency_hz: float | None = Field(default=None, gt=0.0, le=80.0)
    settle_periods: int | None = Field(default=None, ge=0, le=100)
    f_min_hz: float | None = Field(default=None, gt=0.0, le=80.0)
    f_max_hz: float | None = Field(default=None, gt=0.0, le=80.0)
    points: int | None = Field(default=None, ge=2, le=1000)
    frequencies_hz: list[float] | None = Field(default=None, min_length=1, max_length=1000)
    amplitude_a: float | None = Field(default=None, gt=0.0, le=5.0)
    settle_s: float | None = Field(default=None, ge=0.0, le=600.0)
    base_modes: int | None = Field(default=None, ge=1, le=6)
    second_modes: int | None = Field(default=None, ge=1, le=6)
    peak_a: float | None = Field(default=None, gt=0.0, le=5.0)
    rate_a_per_s: float | None = Field(default=None, gt=0.0, le=50.0)
    rest_s: float | None = Field(default=None, ge=0.0, le=600.0)
    components: int | None = Field(default=None, ge=1, le=1000)
    kinetic_a: float | None = Field(
        default=None, ge=0.0, le=5.0, description="Rigid: Coulomb current while moving [A]"
    )
    viscous_a_per_rad_s: float | None = Field(
        default=None, ge=0.0, le=10.0, description="Rigid: viscous friction K [A/(rad/s)]"
    )
    min_fit_percent: float | None = Field(
        default=None,
        ge=0.0,
        le=100.0,
        description="Strain, multisine: the quality gate's lowest median-point fit per output"
        " [%]; below it the identification ends `rejected` (unset: the server's setting)",
    )


def configuration(
    request: IdentificationRequest, min_fit_percent: float = DEFAULT_MIN_FIT_PERCENT
) -> dict[str, Any]:
    """The kind's parameters, defaults filled in (`min_fit_percent`: the gate threshold's);
    InvalidInput for one of another kind."""
    kind = request.kind.value
    defaults = DEFAULTS[kind]
    for name in request.model_fields_set:
        if name not in COMMON and name not in defaults:
            raise InvalidInput(
                name, f"does not apply to kind {kind} (its parameters: {', '.join(defaults)})"
            )
    config = {
        name: getattr(request, name) if getattr(request, name) is not None else default
        for name, default in defaults.items()
    }
    if "min_fit_percent" in config and config["min_fit_percent"] is None:
        config["min_fit_percent"] = min_fit_percent
    config["delay_samples"] = request.delay_samples
    return config


def build_plan(kind: str, config: dict[str, Any]) -> Any:
    """The excitation plan; InvalidInput naming the parameter the plan refuses."""
    c = config
    try:
        if kind == "rigid":
            if c["amplitude_deg"] == 0.0:
                raise InvalidInput("amplitude_deg", "must be non-zero")
            if c["periods"] <= c["settle_periods"]:
                raise InvalidInput(
                    "periods", f"must exceed settle_periods ({c['settle_periods']}): none analysed"
                )
            if len(range(1, int(c["max_frequency_hz"] * c["period_s"]) + 1, 2)) < 4:
                raise InvalidInput(
                    "max_frequency_hz",
                    f"leaves fewer than 4 odd harmonics of 1/{c['period_s']:g} s: needs at least"
                    f" {7 / c['period_s']:g} Hz",
                )
            return SquareWavePlan(c["amplitude_deg"], c["period_s"], c["periods"], c["kp"], c["kd"])
        if kind == "strain":
            if c["frequencies_hz"] is not None:
                freqs = tuple(sorted(c["frequencies_hz"]))
            else:
                freqs = log_frequencies(c["f_min_hz"], c["f_max_hz"], c["points"])
            return SteppedSinePlan(freqs, c["amplitude_a"], c["periods"], c["settle_s"])
        if kind == "friction":
            return RampPlan(c["peak_a"], c["rate_a_per_s"], c["rest_s"])
        return MultisinePlan(
            c["f_min_hz"],
            c["f_max_hz"],
            c["components"],
            c["period_s"],
            c["periods"],
            c["settle_periods"],
            c["peak_a"],
        )
    except ValueError as exc:
        if isinstance(exc, InvalidInput):
            raise
        message = str(exc)
        named = [name for name in c if name in message]
        fallback = {"rigid": "period_s", "strain": "f_max_hz", "friction": "peak_a"}
        field = max(named, key=len) if named else fallback.get(kind, "f_max_hz")
        if kind == "strain" and c["frequencies_hz"] is not None and "frequenc" in message:
            field = "frequencies_hz"
        raise InvalidInput(field, message) from None


def rigid_friction(session: Session, config: dict[str, Any], payload_label: str) -> dict[str, Any]:
    """The friction Algorithm I's compensated fit takes off, and where it came from.

    u_C: the request's `kinetic_a`, else the kinetic current of the newest completed
    friction identification of the same payload label, else Eq 2-19's 0.22 A. K: the
    request's `viscous_a_per_rad_s`, else Eq 2-19's 0.1 (the thesis chose K, it did not
    identify it; the ramps cannot tell it from a3).
    """
    kinetic, viscous = config["kinetic_a"], config["viscous_a_per_rad_s"]
    source = "request" if kinetic is not None else THESIS_FRICTION
    if kinetic is None:
        rows, _ = list_identifications(
            session,
            kind=IdentificationKind.friction,
            payload_label=payload_label,
            status=IdentificationStatus.completed,
            limit=1,
        )
        if rows and rows[0].parameters:
            kinetic, source = rows[0].parameters["kinetic_a"], f"identification {rows[0].id}"
        else:
            kinetic = FRICTION.kinetic_a
    return {
        "kinetic_a": float(kinetic),
        "viscous_a_per_rad_s": float(FRICTION.viscous_a_per_rad_s if viscous is None else viscous),
        "source": source,
        "viscous_source": "request" if viscous is not None else THESIS_FRICTION,
    }


THESIS_FRICTION = "thesis Eq 2-19 default"


def public_config(kind: str, config: dict[str, Any], plan: Any) -> dict[str, Any]:
    """The stored configuration: the parameters plus what the plan made of them."""
    out = dict(config)
    out["n_ticks"] = plan.n_ticks
    out["duration_s"] = plan.n_ticks * plan.dt
    if kind in ("strain", "multisine"):
        out["plan_frequencies_hz"] = [float(f) for f in plan.frequencies_hz]
    return out


def planned_travel_rad(plan: Any, model: PlantModel, start_rad: float) -> tuple[float, float]:
    """The lowest and highest angle [rad] the plan drives the arm to from `start_rad`,
    predicted on `model` (its linear part, friction and backlash; no sensor noise)."""
    options = PlantOptions(noise=False, quantisation=False, friction_params=model.friction)
    plant = Plant(model.model, plan.dt, options)
    plant.reset(start_rad)
    angle = run_plan(plan, plant).angle
    return float(angle.min()), float(angle.max())


def check_travel(lab: Lab, kind: str, plan: Any) -> None:
    """Conflict naming the start angle where the plan's travel from the arm's angle,
    predicted on the lab's plant model, would cross a soft limit: with the start angles it
    would fit from (`POST /api/home` when 0 is one), or that it fits from none."""
    limits = lab.worker.config.angle_limits_rad
    start = lab.angle_rad()
    if limits is None or start is None:
        return
    low, high = planned_travel_rad(plan, lab.analysis_model(), start)
    low_limit, high_limit = limits
    if low_limit <= low and high <= high_limit:
        return
    value, limit = (low, low_limit) if low < low_limit else (high, high_limit)
    where = (
        f"the {kind} experiment would cross the soft limit {math.degrees(limit):.0f} deg: from"
        f" the start angle {math.degrees(start):.1f} deg its planned travel reaches"
        f" {math.degrees(value):.0f} deg"
    )
    # The model is the same at every angle, so the travel only shifts with the start.
    first, last = low_limit - (low - start), high_limit - (high - start)
    if first > last:
        raise Conflict(
            f"{where}; it spans {math.degrees(high - low):.0f} deg, more than the soft limits"
            " allow from any start: plan less travel"
        )
    fits = f"it fits from start angles {math.degrees(first):.0f}..{math.degrees(last):.0f} deg"
    remedy = (
        "bring the arm home first (POST /api/home)"
        if first <= 0.0 <= last
        else "move the arm there first"
    )
    raise Conflict(f"{where}; {fits}: {remedy}")


class Identifications:
    """Starts identifications and carries each to its result (one thread each).

    `min_fit_percent`: the quality gate's threshold where a request gives none."""

    def __init__(
        self, lab: Lab, jobs: Jobs, min_fit_percent: float = DEFAULT_MIN_FIT_PERCENT
    ) -> None:
        self.lab = lab
        self.jobs = jobs
        self.min_fit_percent = min_fit_percent
        self._threads: list[threading.Thread] = []

    def start(self, request: IdentificationRequest) -> int:
        kind = request.kind.value
        config = configuration(request, self.min_fit_percent)
        plan = build_plan(kind, config)
        if request.run_id is not None:
            return self._start_analysis(request, kind, config, plan)
        payload_g = self.lab._payload(request.payload_g)
        label = _label(request.payload_label, payload_g)
        check_travel(self.lab, kind, plan)
        closed = kind == "rigid"
        if closed:
            with Session(self.lab.engine) as session:
                config["friction"] = rigid_friction(session, config, label)
        tracked = self.lab.start_experiment(
            plan,
            RunCreate(
                label=f"identification {kind} ({label})",
                tags=["identification", kind],
                backend=self.lab.worker.config.backend,
                payload_g=payload_g,
                controller_type="pd" if closed else "open_loop",
                gains={"kp": config["kp"], "kd": config["kd"]} if closed else {},
                reference={"type": "identification", "kind": kind, **_plain(config)},
            ),
        )
        with Session(self.lab.engine) as session:
            row = create_identification(
                session,
                Identification(
                    kind=request.kind,
                    payload_label=label,
                    payload_g=payload_g,
                    config=public_config(kind, config, plan),
                    run_id=tracked.run_id,
                ),
            )
            identification_id = row.id
        tracked.identification_id = identification_id
        self._spawn(self._experiment, identification_id, tracked, kind, config, plan)
        return identification_id

    def _start_analysis(
        self, request: IdentificationRequest, kind: str, config: dict[str, Any], plan: Any
    ) -> int:
        with Session(self.lab.engine) as session:
            run = session.get(Run, request.run_id)
            if run is None:
                raise NotFound(f"no run {request.run_id}")
            if run.status == "running":
                raise InvalidInput("run_id", f"run {run.id} is still executing")
            payload_g = request.payload_g if request.payload_g is not None else run.payload_g
            label = _label(request.payload_label, payload_g)
            if kind == "rigid":
                config["friction"] = rigid_friction(session, config, label)
            columns = read_signals(session, run.id)
            row = create_identification(
                session,
                Identification(
                    kind=request.kind,
                    payload_label=label,
                    payload_g=payload_g,
                    config=public_config(kind, config, plan) | {"analysed_run": True},
                    run_id=run.id,
                    status=IdentificationStatus.analysing,
                    progress=1.0,
                    experiment_s=len(columns["t"]) * self.lab.worker.config.period_s,
                ),
            )
            identification_id = row.id
        self._spawn(self._analyse, identification_id, kind, config, plan, columns)
        return identification_id

    def cancel(self, identification_id: int) -> None:
        """Stop the identification's experiment (it ends `cancelled`); Conflict if it is
        not running."""
        with Session(self.lab.engine) as session:
            row = session.get(Identification, identification_id)
            if row is None:
                raise NotFound(f"no identification {identification_id}")
            run_id, status = row.run_id, row.status
        if status != IdentificationStatus.running or run_id is None:
            raise Conflict(f"identification {identification_id} is {status.value}, not running")
        self.lab.stop_run(run_id)

    def accept(self, identification_id: int) -> None:
        """An operator accepts a rejected identification: it is stored, and a model is
        made of it like of a completed one. Conflict unless rejected and not yet accepted."""
        with Session(self.lab.engine) as session:
            row = session.get(Identification, identification_id)
            if row is None:
                raise NotFound(f"no identification {identification_id}")
            if row.status != IdentificationStatus.rejected:
                raise Conflict(
                    f"identification {identification_id} is {row.status.value}: only a rejected"
                    " one can be accepted"
                )
            if row.accepted_at is not None:
                raise Conflict(
                    f"identification {identification_id} was already accepted at"
                    f" {row.accepted_at.isoformat(timespec='seconds')}"
                )
            update_identification(session, identification_id, accepted_at=utc_now())

    def wait_idle(self, timeout_s: float = 5.0) -> None:
        """Join the service threads (shutdown)."""
        deadline = time.monotonic() + timeout_s
        for thread in list(self._threads):
            thread.join(max(deadline - time.monotonic(), 0.0))

    # -- the threads ---------------------------------------------------------------------

    def _spawn(self, target: Any, *args: Any) -> None:
        self._threads = [t for t in self._threads if t.is_alive()]
        thread = threading.Thread(target=self._guarded, args=(target, args[0], *args), daemon=True)
        thread.name = f"identification-{args[0]}"
        self._threads.append(thread)
        thread.start()

    def _guarded(self, target: Any, identification_id: int, *args: Any) -> None:
        try:
            target(*args)
        except Exception as exc:
            log.exception("identification %d failed", identification_id)
            self._update(
                identification_id,
                status=IdentificationStatus.failed,
                error=f"{type(exc).__name__}: {exc}",
            )

    def _update(self, identification_id: int, **values: Any) -> None:
        with Session(self.lab.engine) as session:
            update_identification(session, identification_id, **values)

    def _experiment(
        self,
        identification_id: int,
        tracked: TrackedRun,
        kind: str,
        config: dict[str, Any],
        plan: Any,
    ) -> None:
        worker = self.lab.worker
        while not tracked.done.wait(PROGRESS_EVERY_S):
            progress = worker.status().get("experiment")
            if progress is not None and progress["run_id"] == tracked.worker_run_id:
                self._update(identification_id, progress=progress["fraction"])
        record = worker.run(tracked.worker_run_id)
        if record is None or record.status != "completed":
            status = "aborted" if record is None else record.status
            reason = "the worker is gone" if record is None else record.reason
            ran = None if record is None or record.samples is None else len(record.samples)
            self._update(
                identification_id,
                status=IdentificationStatus.cancelled
                if status == "stopped"
                else IdentificationStatus.failed,
                error=f"experiment {status}: {reason}",
                # Where it stopped: the progress shows this fraction and time as elapsed.
                **(
                    {}
                    if ran is None
                    else {
                        "progress": min(ran / plan.n_ticks, 1.0),
                        "experiment_s": ran * worker.config.period_s,
                    }
                ),
            )
            return
        columns = {name: record.signal(name) for name in SIGNALS}
        self._update(
            identification_id,
            status=IdentificationStatus.analysing,
            progress=1.0,
            experiment_s=len(record.samples) * worker.config.period_s,
        )
        self._analyse(identification_id, kind, config, plan, columns)

    def _analyse(
        self,
        identification_id: int,
        kind: str,
        config: dict[str, Any],
        plan: Any,
        columns: dict[str, Any],
    ) -> None:
        future = self.jobs.submit_one(analyse_identification, kind, config, plan, columns)
        try:
            result = future.result(ANALYSIS_TIMEOUT_S)
        except ValueError as exc:
            self._update(
                identification_id, status=IdentificationStatus.failed, error=f"analysis: {exc}"
            )
            return
        reasons = result.pop("rejection_reasons")
        status = IdentificationStatus.rejected if reasons else IdentificationStatus.completed
        self._update(identification_id, status=status, rejection_reasons=reasons or None, **result)


def _label(payload_label: str | None, payload_g: int | None) -> str:
    if payload_label:
        return payload_label
    return f"{payload_g} g" if payload_g is not None else "unlabelled"


def _plain(config: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in config.items() if v is not None}


Kind = Literal["rigid", "strain", "friction", "multisine"]
