"""Items 2 and 4 without a worker: a run's metrics over its stored `t` and its
actual travel, and the pre-flight verdicts and their cost."""

import math

import numpy as np
import pytest
from sqlmodel import Session

from backend.app.controllers import default_gains
from backend.app.identify import planned_travel_rad
from backend.app.persister import run_metrics
from backend.app.plant_models import current_model, thesis_models
from backend.app.preflight import NOT_ANALYSABLE, STABLE, UNSTABLE, _preflight, preflight
from backend.control.registry import CONTROLLERS
from backend.identification.plans import RampPlan, SquareWavePlan
from backend.simulation.metrics import step_metrics
from backend.storage.identifications import (
    Identification,
    IdentificationKind,
    IdentificationStatus,
    create_identification,
)
from backend.worker import RunRecord
from backend.worker.ring import FIELD
from hardware.params import PAYLOADS

DT = 0.003
MODEL = PAYLOADS[0]


def response(t: np.ndarray, start_rad: float, target_rad: float) -> np.ndarray:
    """A damped step response from `start_rad` to `target_rad` with 10 % overshoot."""
    zeta, omega = 0.59, 4.0
    wd = omega * math.sqrt(1 - zeta**2)
    shape = 1 - np.exp(-zeta * omega * t) * (
        np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)
    )
    return start_rad + (target_rad - start_rad) * shape


def columns(t: np.ndarray, start_deg: float, target_deg: float) -> dict[str, np.ndarray]:
    angle = response(t, math.radians(start_deg), math.radians(target_deg))
    zero = np.zeros_like(t)
    return {
        "reference": np.full_like(t, math.radians(target_deg)),
        "angle": angle,
        "effort": zero + 1.0,
        "base_strain": zero,
        "second_strain": np.exp(-t),
    }


def metrics_of(t: np.ndarray, c: dict[str, np.ndarray]):
    return step_metrics(
        DT, c["reference"], c["angle"], c["effort"], c["base_strain"], c["second_strain"], t=t
    )[0]


def test_skipped_deadlines_do_not_change_iae_or_settling():
    """Ten 200 ms gaps (a loaded loop skipped deadlines), half of them in the transient: the
    IAE over the stored t is that of the gap-free run within 2 % (the trapezoid across each
    gap); counted at 3 ms per tick (the old way) it is more than 10 % low."""
    full = np.arange(round(5.0 / DT)) * DT
    keep = np.ones(len(full), bool)
    for start in np.linspace(0.05, 3.0, 10):
        keep[(full > start) & (full < start + 0.2)] = False
    gaps = full[keep]
    assert np.max(np.diff(gaps)) == pytest.approx(0.2, abs=2 * DT)
    whole = metrics_of(full, columns(full, 0.0, 100.0))
    c = columns(gaps, 0.0, 100.0)
    gapped = metrics_of(gaps, c)
    assert gapped.iae == pytest.approx(whole.iae, rel=0.02)
    per_tick = np.sum(np.abs(c["reference"] - c["angle"])) * DT  # "3 ms per tick"
    assert per_tick < 0.9 * whole.iae
    assert gapped.settling_time_s == pytest.approx(whole.settling_time_s, abs=0.21)
    assert gapped.steady_state_error_deg == pytest.approx(whole.steady_state_error_deg, abs=1e-6)


def test_metrics_judge_the_travel_from_the_start_angle():
    """A run from 90 deg toward 100 deg is a 10 deg step: its 10 % overshoot is 1 deg, its
    settling band 2 % of 10 deg; judged as a 100 deg step it would show ~1 %."""
    t = np.arange(round(4.0 / DT)) * DT
    short = metrics_of(t, columns(t, 90.0, 100.0))
    full = metrics_of(t, columns(t, 0.0, 100.0))
    assert short.step_deg == pytest.approx(10.0)
    assert short.overshoot == pytest.approx(full.overshoot, rel=1e-6)
    assert short.overshoot == pytest.approx(0.1, abs=0.01)
    assert short.settling_time_s == pytest.approx(full.settling_time_s, abs=DT)


def record_of(t: np.ndarray, start_deg: float, requested_s: float) -> RunRecord:
    c = columns(t, start_deg, 100.0)
    samples = np.zeros((len(t), len(FIELD)))
    samples[:, FIELD["t"]] = 100.0 + t  # the loop's clock: not from 0
    for name in ("reference", "angle", "effort", "base_strain", "second_strain"):
        samples[:, FIELD[name]] = c[name]
    record = RunRecord(1, 0, "pd", {}, [], None, requested_s)
    record.samples = samples
    return record


def test_run_metrics_say_duration_and_completeness():
    t = np.arange(round(2.0 / DT)) * DT
    metrics = run_metrics(record_of(t, 0.0, 2.0), DT, 2.0)
    assert metrics["duration_s"] == pytest.approx(2.0, abs=DT) and metrics["complete"] is True
    cut = run_metrics(record_of(t[:100], 0.0, 2.0), DT, 2.0)
    assert cut["duration_s"] == pytest.approx(0.3) and cut["complete"] is False
    assert cut["step_deg"] == pytest.approx(100.0)


# -- pre-flight ------------------------------------------------------------------------------


def test_thesis_lqr_with_differences_is_predicted_unstable_with_its_margins():
    gains = {**default_gains("lqr"), "observer": "difference"}
    verdict = preflight("lqr", gains, MODEL, "thesis:0")
    assert verdict.verdict == UNSTABLE and verdict.refused
    assert verdict.detail.startswith("predicted unstable")
    analysis = verdict.analysis
    assert analysis["stable"] is False
    assert analysis["gain_margin"] == pytest.approx(0.29, abs=0.01)  # the GM 0.29
    assert analysis["unstable_modes"] and all(m["damping"] < 0 for m in analysis["unstable_modes"])
    assert set(analysis["unstable_modes"][0]) == {"frequency_hz", "damping"}


def test_thesis_pd_is_stable_and_vssmc_not_analysable():
    pd = preflight("pd", {"kp": 2.9, "kd": 1.4}, MODEL, "thesis:0")
    assert pd.verdict == STABLE and pd.analysis["stable"] and not pd.refused
    assert pd.analysis["unstable_modes"] == []
    assert pd.analysis["gain_margin"] > 2.0
    vssmc = preflight("vssmc", default_gains("vssmc"), MODEL, "thesis:0")
    assert vssmc.verdict == NOT_ANALYSABLE and vssmc.analysis is None and not vssmc.refused


@pytest.mark.parametrize("controller_type", CONTROLLERS)
def test_a_repeated_preflight_comes_from_the_cache(controller_type):
    """The gate of PUT / PATCH / a run's start analyses fresh gains once; the same gains
    again are a cache hit returning the same verdict (its cost, fresh and cached, is
    measured by `make bench`: bench_control's preflight_* figures)."""
    gains = {**default_gains(controller_type), "dither_hz": 11.5}
    first = preflight(controller_type, gains, MODEL, "thesis:0", margins=False)
    hits = _preflight.cache_info().hits
    again = preflight(controller_type, dict(gains), MODEL, "thesis:0", margins=False)
    assert again is first
    assert _preflight.cache_info().hits == hits + 1


def test_the_gate_and_the_full_verdict_agree():
    for controller_type, gains in (("pd", {"kp": 2.9, "kd": 1.4}), ("pd", {"kp": 11.0})):
        gate = preflight(controller_type, gains, MODEL, "thesis:0", margins=False)
        full = preflight(controller_type, gains, MODEL, "thesis:0")
        assert gate.verdict == full.verdict
    assert gate.analysis == full.analysis  # refused: the 409 carries the margins
    assert full.analysis["gain_margin"] is not None


# -- planned travel of the experiments -----------------------------------------------------


def test_planned_travel_is_predicted_from_the_start_angle():
    model = thesis_models()[0]
    low, high = planned_travel_rad(RampPlan(0.7, 0.2), model, math.radians(100.0))
    assert math.degrees(low) == pytest.approx(100.0, abs=1.0)
    assert math.degrees(high) > 180.0  # the ramps push on past the soft limit
    low, high = planned_travel_rad(RampPlan(0.7, 0.2), model, 0.0)
    assert 60.0 < math.degrees(high) < 170.0
    # Algorithm I's square wave is absolute (0 -> 100 deg): from 100 deg it swings to 0.
    low, high = planned_travel_rad(SquareWavePlan(periods=1), model, math.radians(100.0))
    assert math.degrees(low) < 10.0 and math.degrees(high) < 110.0


# -- the model the pre-flight judges on ------------------------------------------------------


def test_the_rig_is_judged_on_its_newest_identified_model_else_the_thesis(db_engine):
    def model(plant_id, payload_g):
        with Session(db_engine) as session:
            return current_model(session, plant_id, payload_g)

    assert model(None, 75).id == "thesis:75" and model(None, None).id == "thesis:0"
    assert model("thesis:380", 75).id == "thesis:380"
    with Session(db_engine) as session:
        for label, payload_g in (("rig 75 g", 75), ("other 0 g", 0), ("newer 75 g", 75)):
            create_identification(
                session,
                Identification(
                    kind=IdentificationKind.friction,
                    payload_label=label,
                    payload_g=payload_g,
                    config={},
                    status=IdentificationStatus.completed,
                    parameters={"breakaway_a": 0.4, "kinetic_a": 0.3},
                ),
            )
    chosen = model(None, 75)
    assert chosen.id == "identified:newer 75 g" and chosen.friction.kinetic_a == 0.3
    assert model(None, 0).id == "identified:other 0 g"
