"""Commissioning: the whole identification, design and verification of a rig
whose payload nobody told us, as one procedure on a `Rig`.

home -> friction (fast ramps, both directions) -> home -> rigid (Algorithm I, the friction
just found taken off by the compensated fit) -> home -> strain (a multisine) -> each result
through the quality gate (a rejected step ends the procedure `failed` with its reasons,
nothing assembled) -> the model (`plant_models.model_from_parameters`, payload unknown) ->
the controller designed on it (`design.design_controller`) -> the verification run (home,
then the step) beside the model's prediction of the same run, judged with the benchmark's
metrics.

The Rig does the driving: `SimulatedRig` offline (simulated_rig.py), `LabRig` in the app
(lab_rig.py). Progress is the share of the planned rig time done (each step weighted by
the time its plan drives the arm); the ETA is the planned rig time left.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from backend.app.commissioning.design import (
    agreement,
    design_controller,
    predict_run,
    verification_duration_s,
)
from backend.app.identify import FAST, IdentificationRequest, build_plan, configuration
from backend.app.plant_models import COMMISSIONED_PREFIX, PlantModel, model_from_parameters
from backend.control.registry import build_controller
from backend.design.time_optimal import time_optimal_move
from backend.simulation.metrics import step_metrics
from backend.simulation.runner import Signals, SimulationResult
from hardware.params import PAYLOADS

STEPS = ("home", "friction", "rigid", "strain", "model", "design", "verification")

OFFLINE_MODEL_ID = f"{COMMISSIONED_PREFIX}offline"
"""The assembled model's id where no service stored it (the CLI)."""

MULTISINE_MIN_FIT_PERCENT = 75.0
"""The quality gate's threshold for the commissioning multisine [%]. On the default
simulator its good fits (every mode within 2.3 % in frequency and 15 % in damping at 75,
150 and 380 g) have a median-point fit of 82 ... 96 % (G_3 at 380 g: 82 %, its lines near
the antiresonance between the opposite-sign modes), the garbage fits the gate was made for
12 % or less (backend.identification.gate); 75 % keeps both apart."""
PLAN: dict[str, dict[str, Any]] = {
    "friction": dict(FAST["friction"]),
    "rigid": {"periods": 3},
    "multisine": {"periods": 4, "settle_periods": 1, "min_fit_percent": MULTISINE_MIN_FIT_PERCENT},
}
"""The procedure's overrides of each kind's DEFAULTS (the rig-time budget is 120 s):
friction 26 s, rigid 30 s (two analysed periods), multisine 10 s (four analysed)."""
IDENTIFY_KIND = {"friction": "friction", "rigid": "rigid", "strain": "multisine"}
"""The identification kind each identifying step runs."""

HOME_PLAN_S = 5.0
"""The rig time planned for one homing [s] (the homing controller: ~5 s from far off)."""
VERIFY_PLAN_S = 8.0
"""The verification run's planned time before the design gives its duration [s]."""
SIGNAL_POINTS = 1000
"""At most this many points per verification signal in the results (decimated)."""
AGREEMENT_TARGET_DEG = 2.0


@dataclass(frozen=True)
class CommissioningRequest:
    payload_label: str
    verify_step_deg: float = 100.0

    def __post_init__(self) -> None:
        if not isinstance(self.payload_label, str) or not 1 <= len(self.payload_label) <= 100:
            raise ValueError("payload_label must be a text of 1 to 100 characters")
        step = self.verify_step_deg
        if not (math.isfinite(step) and 5.0 <= abs(step) <= 120.0):
            raise ValueError(f"verify_step_deg must be within 5..120 deg in size, got {step!r}")


class Cancelled(Exception):
    """Raised by a Rig when the procedure was cancelled, with what the cancelled step ran:
    its rig time [s] and its identification and run (None where none started)."""

    def __init__(
        self,
        reason: str = "cancelled",
        rig_time_s: float = 0.0,
        identification_id: int | None = None,
        run_id: int | None = None,
    ) -> None:
        super().__init__(reason)
        self.rig_time_s = rig_time_s
        self.identification_id = identification_id
        self.run_id = run_id


class RigFailure(Exception):
    """A rig step failed (E-stop, fault, the worker gone); str(exc) is the reason."""


@dataclass
class Identified:
    kind: str
    status: str
    parameters: dict | None
    rejection_reasons: list[str]
    goodness: dict | None
    error: str | None
    identification_id: int | None
    run_id: int | None
    rig_time_s: float


@dataclass
class Measured:
    signals: Signals
    run_id: int | None
    start_angle_rad: float
    rig_time_s: float


class Rig(Protocol):
    dt: float

    def home(self) -> float: ...

    def identify(
        self, kind: str, config: dict, payload_label: str, progress: Callable[[float], None]
    ) -> Identified: ...

    def verify(
        self,
        controller: str,
        gains: dict,
        step_deg: float,
        duration_s: float,
        progress: Callable[[float], None],
    ) -> Measured: ...

    def cancelled(self) -> bool: ...


Report = Callable[[str, float, float | None, dict], None]


class _Stop(Exception):
    """Ends the procedure: status and reason."""

    def __init__(self, status: str, reason: str) -> None:
        super().__init__(reason)
        self.status, self.reason = status, reason


def step_config(step: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
    """The configuration of an identifying step: its kind's DEFAULTS with PLAN's and
    `overrides`, as the app's `configuration` makes it."""
    kind = IDENTIFY_KIND[step]
    params = {**PLAN.get(kind, {}), **(overrides or {})}
    return configuration(
        IdentificationRequest.model_validate({"kind": kind, **params}, strict=False)
    )


def planned_s(step: str, dt: float, verify_s: float = VERIFY_PLAN_S) -> float:
    """The rig time a step's plan drives the arm (its homing included) [s]."""
    if step == "home":
        return HOME_PLAN_S
    if step in IDENTIFY_KIND:
        plan = build_plan(IDENTIFY_KIND[step], step_config(step))
        return plan.n_ticks * dt + (0.0 if step == "friction" else HOME_PLAN_S)
    if step == "verification":
        return HOME_PLAN_S + verify_s
    return 0.0


class _Progress:
    """The fraction over the whole procedure (rig-time weighted) and the ETA."""

    def __init__(self, dt: float, report: Report, results: dict[str, Any]) -> None:
        self.dt, self.report, self.results = dt, report, results
        self.plan = {step: planned_s(step, dt) for step in STEPS}
        self.step = STEPS[0]
        self.fraction = 0.0

    def replan(self, step: str, seconds: float) -> None:
        self.plan[step] = seconds

    def __call__(self, step: str, within: float) -> None:
        self.step = step
        total = sum(self.plan.values())
        before = sum(self.plan[s] for s in STEPS[: STEPS.index(step)])
        done = before + min(max(within, 0.0), 1.0) * self.plan[step]
        # Never backwards: a replanned step (the verification's length, known after the
        # design) may shift the weights.
        self.fraction = max(self.fraction, min(done / total if total > 0.0 else 1.0, 1.0))
        self.report(step, self.fraction, max(total - done, 0.0), self.results)


def decimated(s: Signals, points: int = SIGNAL_POINTS) -> dict[str, list[float]]:
    """The verification columns for the results, at most `points` points each."""
    stride = max(1, math.ceil(len(s.t) / points))
    return {
        name: np.asarray(getattr(s, name), dtype=float)[::stride].tolist()
        for name in ("t", "angle", "effort", "base_strain", "second_strain")
    }


def as_result(s: Signals) -> SimulationResult:
    """Signals with their step metrics, as benchmark_metrics takes a run."""
    dt = float(s.t[1] - s.t[0])
    metrics = step_metrics(dt, s.reference, s.angle, s.effort, s.base_strain, s.second_strain)[0]
    return SimulationResult(
        s.t, s.reference, s.angle, s.speed, s.base_strain, s.second_strain, s.effort, metrics
    )


def payload_estimate_g(b1: float) -> float:
    """The thesis payload mass whose G_R b1 (Table 2-1) interpolates to `b1` [g] (clamped
    to 0 ... 380 g): b1 falls with the payload's inertia."""
    grams = sorted(PAYLOADS)
    b1s = [PAYLOADS[g].rigid.b1 for g in grams]
    return float(np.interp(b1, b1s[::-1], grams[::-1]))


def model_public(model: PlantModel) -> dict[str, Any]:
    """The results' `model`: G_R, the modes and the friction."""
    public = model.public()
    rigid = public["rigid"]

    def modes(key: str) -> list[dict[str, float]]:
        return [{k: m[k] for k in ("frequency_hz", "damping", "gain")} for m in public[key]]

    return {
        "G_R": {k: rigid[k] for k in ("b1", "a2", "a3")},
        "base_modes": modes("base_modes"),
        "second_modes": modes("second_modes"),
        "friction": {k: v for k, v in public["friction"].items() if k != "source"},
    }


def run_commissioning(rig: Rig, request: CommissioningRequest, report: Report) -> dict:
    """The procedure on `rig` (see the module); report(step, fraction, eta_s, results)
    after every change. Returns {"status", "step", "reason", "results", "model"
    (PlantModel.public() or None), "rig_time_s"}."""
    from backend.simulation.benchmark import benchmark_metrics

    results: dict[str, Any] = {"steps": {}, "model_id": None}
    progress = _Progress(rig.dt, report, results)
    spent = [0.0]
    model: PlantModel | None = None

    def account(step: str, seconds: float, **ids: Any) -> None:
        spent[0] += seconds
        entry = results["steps"].setdefault(step, {"status": "running", "rig_time_s": 0.0})
        entry["rig_time_s"] += seconds
        entry.update({k: v for k, v in ids.items() if v is not None})

    def checkpoint() -> None:
        if rig.cancelled():
            raise Cancelled("cancelled")

    def ran(step: str, exc: Cancelled) -> None:
        """A step cancelled midway: account what it ran."""
        account(step, exc.rig_time_s, identification_id=exc.identification_id, run_id=exc.run_id)

    def home(step: str) -> None:
        checkpoint()
        progress(step, 0.0)
        account(step, rig.home())

    def identify(step: str, overrides: dict[str, Any] | None = None) -> dict[str, Any]:
        checkpoint()
        kind = IDENTIFY_KIND[step]
        share = 1.0 - HOME_PLAN_S / progress.plan[step] if step != "friction" else 1.0
        start = 1.0 - share
        progress(step, start)
        try:
            found = rig.identify(
                kind,
                step_config(step, overrides),
                request.payload_label,
                lambda f: progress(step, start + share * f),
            )
        except Cancelled as exc:
            ran(step, exc)
            raise
        account(
            step,
            found.rig_time_s,
            identification_id=found.identification_id,
            run_id=found.run_id,
        )
        if found.status == "rejected":
            results["steps"][step]["status"] = "rejected"
            reasons = "; ".join(found.rejection_reasons)
            raise _Stop("failed", f"{step} rejected by the quality gate: {reasons}")
        if found.status != "completed" or found.parameters is None:
            results["steps"][step]["status"] = "failed"
            raise _Stop("failed", f"{step} failed: {found.error or found.status}")
        results["steps"][step]["status"] = "completed"
        return {
            "parameters": found.parameters,
            "goodness": found.goodness,
            "identification_id": found.identification_id,
            "rig_time_s": results["steps"][step]["rig_time_s"],
        }

    step = STEPS[0]
    try:
        step = "home"
        home(step)
        results["steps"][step]["status"] = "completed"

        step = "friction"
        found = identify(step)
        p = found["parameters"]
        results["friction"] = {
            "breakaway_a": p["breakaway_a"],
            "kinetic_a": p["kinetic_a"],
            "directions": p["directions"],
            "identification_id": found["identification_id"],
            "rig_time_s": found["rig_time_s"],
        }
        friction_parameters = p
        progress(step, 1.0)

        step = "rigid"
        home(step)
        found = identify(step, {"kinetic_a": friction_parameters["kinetic_a"]})
        p = found["parameters"]
        fit = p["friction_compensated"]
        results["rigid"] = {
            "b1": fit["b1"],
            "a2": fit["a2"],
            "a3": fit["a3"],
            "friction": fit["friction"],
            "second_order": p["second_order"],
            "goodness": found["goodness"],
            "identification_id": found["identification_id"],
            "rig_time_s": found["rig_time_s"],
        }
        rigid_parameters = p
        progress(step, 1.0)

        step = "strain"
        home(step)
        found = identify(step)
        p = found["parameters"]
        results["strain"] = {
            "base_modes": p["base_modes"],
            "second_modes": p["second_modes"],
            "delay_samples": p["delay_samples"],
            "goodness": found["goodness"],
            "identification_id": found["identification_id"],
            "rig_time_s": found["rig_time_s"],
        }
        strain_parameters = p
        progress(step, 1.0)

        step = "model"
        checkpoint()
        ids = {
            part: results[part]["identification_id"]
            for part in ("rigid", "strain", "friction")
            if results[part]["identification_id"] is not None
        }
        model = model_from_parameters(
            OFFLINE_MODEL_ID,
            "commissioned",
            request.payload_label,
            None,
            rigid=rigid_parameters,
            strain=strain_parameters,
            friction=friction_parameters,
            identifications=ids,
            sources={"rigid": "commissioning", "strain": "commissioning"},
        )
        results["model"] = model_public(model)
        results["payload_estimate_g"] = payload_estimate_g(model.model.rigid.b1)
        step_deg = float(request.verify_step_deg)
        results["time_optimal_s"] = time_optimal_move(
            model.model, math.radians(step_deg)
        ).duration_s
        results["steps"][step] = {"status": "completed", "rig_time_s": 0.0}
        progress(step, 1.0)

        step = "design"
        checkpoint()
        controller = design_controller(model)
        results["controller"] = controller
        results["steps"][step] = {"status": "completed", "rig_time_s": 0.0}
        duration_s = float(verification_duration_s(model, step_deg))
        progress.replan("verification", HOME_PLAN_S + duration_s)
        progress(step, 1.0)

        step = "verification"
        checkpoint()
        progress(step, 0.0)
        share = duration_s / progress.plan[step]
        try:
            measured = rig.verify(
                controller["type"],
                controller["gains"],
                step_deg,
                duration_s,
                lambda f: progress(step, 1.0 - share + share * f),
            )
        except Cancelled as exc:
            ran(step, exc)
            raise
        account(step, measured.rig_time_s, run_id=measured.run_id)
        predicted = predict_run(
            model,
            controller["type"],
            controller["gains"],
            step_deg,
            duration_s,
            start_angle_rad=measured.start_angle_rad,
            dt=rig.dt,
        )
        built = build_controller(controller["type"], controller["gains"], dt=rig.dt)
        for key, signals in (("predicted", predicted), ("measured", measured.signals)):
            metrics = benchmark_metrics(as_result(signals), built, model.model, step_deg)
            results[key] = {**metrics, "signals": decimated(signals)}
        # Within target: the prediction agrees and the arm settled (a run still swinging at
        # its end may swing about the prediction).
        settled = results["measured"]["settle_1deg_s"] is not None
        results["agreement"] = agreement(predicted, measured.signals)
        results["agreement"]["within_target"] &= settled
        results["steps"][step]["status"] = "completed"
        progress(step, 1.0)
        status, reason = "completed", None
    except _Stop as stop:
        status, reason = stop.status, stop.reason
    except Cancelled as exc:
        status, reason = "cancelled", str(exc) or "cancelled"
    except RigFailure as exc:
        status, reason = "failed", f"{step}: {exc}"
    except ValueError as exc:
        status, reason = "failed", f"{step} failed: {exc}"
    if status != "completed":
        entry = results["steps"].setdefault(step, {"rig_time_s": 0.0})
        if entry.get("status") in (None, "running"):
            entry["status"] = "cancelled" if status == "cancelled" else "failed"
        model = None
        for key in ("model", "payload_estimate_g", "controller", "predicted", "measured"):
            results.pop(key, None)
    outcome = {
        "status": status,
        "step": step,
        "reason": reason,
        "results": results,
        "model": None if model is None else model.public(),
        "rig_time_s": spent[0],
    }
    report(step, 1.0 if status == "completed" else progress.fraction, 0.0, results)
    return outcome
