"""Honest records without a worker: the one settling rule (a settling time exists only where
the record stays in the band for 0.5 s after entering it), in the step metrics and the
benchmark's rows; the verdict and findings of a run; read-time defaults of old runs."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from backend.control.registry import build_controller
from backend.simulation.benchmark import benchmark_metrics
from backend.simulation.metrics import SETTLE_HOLD_S, step_metrics
from backend.simulation.reference import Reference
from backend.simulation.runner import SimulationResult, simulate
from backend.storage.models import RunPublic, RunStatus
from backend.storage.verdict import honest_metrics, judge
from hardware.params import MOTOR_CURRENT_LIMIT_A, PAYLOADS
from hardware.plant import Plant, PlantOptions

DT = 0.003
STEP = {"type": "step", "amplitude_deg": 60.0}


def approach(t, step_rad, tau_s, sign):
    """A first-order approach to the target `step_rad` (from 0) with time constant tau_s."""
    return sign * step_rad * (1.0 - np.exp(-t / tau_s))


def metrics_of(angle, target, effort=None):
    zero = np.zeros_like(angle)
    effort = zero if effort is None else effort
    return step_metrics(DT, np.full_like(angle, target), angle, effort, zero, zero)[0]


@settings(max_examples=40, deadline=None)
@given(
    step_deg=st.floats(5.0, 120.0),
    sign=st.sampled_from([-1.0, 1.0]),
    tau_s=st.floats(0.05, 0.6),
    extra_s=st.floats(-0.45, 1.5),
)
def test_a_settling_time_exists_only_when_the_record_holds_the_band_for_half_a_second(
    step_deg, sign, tau_s, extra_s
):
    """Both ways, any step: the record ends `extra_s` after the 1 deg band is entered for
    good; its settling time is that entry when extra_s >= 0.5 s, else null (inf)."""
    step = math.radians(step_deg)
    entry_s = tau_s * math.log(step / math.radians(1.0))  # |error| = 1 deg
    n = max(2, round((entry_s + extra_s) / DT))
    t = np.arange(n) * DT
    m = metrics_of(approach(t, step, tau_s, sign), sign * step)
    if n * DT - entry_s >= SETTLE_HOLD_S + 2 * DT:
        assert m.settle_1deg_s == pytest.approx(entry_s, abs=2 * DT)
        assert m.as_dict()["settle_1deg_s"] is not None
    elif n * DT - entry_s < SETTLE_HOLD_S - 2 * DT:
        assert m.as_dict()["settle_1deg_s"] is None


def test_a_record_that_ends_outside_the_band_never_settled():
    t = np.arange(round(2.0 / DT)) * DT
    swinging = math.radians(60.0) + math.radians(2.0) * np.sin(2 * np.pi * 1.5 * t)
    m = metrics_of(swinging, math.radians(60.0)).as_dict()
    assert m["settle_1deg_s"] is None and m["settling_time_s"] is None


@pytest.mark.parametrize("payload_g", [0, 75, 150, 380])
def test_the_benchmark_row_has_no_settling_time_for_a_record_cut_short(payload_g):
    """The benchmark's settle_1deg_s is the metrics' (one function): the whole 4 s record
    of the scheduled move settles, the same record cut 0.2 s after its entry into the band
    does not; a commissioning's verification is judged by the same function."""
    model = PAYLOADS[payload_g]
    controller = build_controller("scheduled", {}, model=model)
    plant = Plant(model, options=PlantOptions(), seed=payload_g)
    result = simulate(plant, controller, Reference("step", 30.0), 4.0)
    whole = benchmark_metrics(result, controller, model, 30.0)
    assert whole["settle_1deg_s"] is not None
    cut_at = whole["settle_1deg_s"] + 0.2
    n = round(cut_at / DT)
    fields = ("t", "reference", "angle", "speed", "base_strain", "second_strain", "effort")
    cut = [getattr(result, name)[:n] for name in fields]
    metrics = step_metrics(DT, cut[1], cut[2], cut[6], cut[4], cut[5])[0]
    short = benchmark_metrics(SimulationResult(*cut, metrics), controller, model, 30.0)
    assert short["settle_1deg_s"] is None and short["settle_ratio_to_optimal"] is None


def test_the_current_limit_share_counts_samples_at_the_limit():
    t = np.arange(1000) * DT
    effort = np.where(t < 0.78 * t[-1] + DT / 2, MOTOR_CURRENT_LIMIT_A, 1.0)
    effort[::2] *= -1.0
    m = metrics_of(np.zeros_like(t), 0.0, effort)
    assert m.current_limit_fraction == pytest.approx(0.78, abs=0.002)


GOOD = {
    "overshoot": 0.03,
    "settle_1deg_s": 1.1,
    "settling_time_s": 1.2,
    "steady_state_error_deg": 0.1,
    "current_limit_fraction": 0.1,
    "step_deg": 60.0,
    "complete": True,
}


def test_a_good_step_is_ok_with_no_finding():
    assert judge("completed", None, STEP, GOOD) == ("ok", [])


def test_the_issues_vssmc_run_is_failed_with_each_finding():
    """VSSMC 100 deg: 55 % overshoot, +-5 A throughout, 19 deg off, completed."""
    metrics = {
        **GOOD,
        "overshoot": 0.55,
        "settle_1deg_s": None,
        "steady_state_error_deg": -19.0,
        "current_limit_fraction": 0.78,
    }
    verdict, findings = judge("completed", None, STEP, metrics)
    assert verdict == "failed"
    assert findings == [
        "ended 19.0° from the target",
        "never settled within ±1°",
        "overshoot 55 %",
        "at the current limit 78 % of the time",
    ]


@pytest.mark.parametrize("error_deg", [-4.0, -1.5, 1.5, 4.0])
def test_ending_a_few_degrees_off_is_missed(error_deg):
    verdict, findings = judge(
        "completed", None, STEP, {**GOOD, "steady_state_error_deg": error_deg}
    )
    assert verdict == "missed" and findings == [f"ended {abs(error_deg):.1f}° from the target"]


def test_aborted_stopped_and_forced_runs_say_so():
    verdict, findings = judge("aborted", "E-stop: operator E-stop", STEP, GOOD, forced=True)
    assert verdict == "failed"
    assert findings == ["aborted: E-stop: operator E-stop", "forced past an unstable pre-flight"]
    assert judge("stopped", "stopped by operator", STEP, GOOD)[0] == "missed"
    assert judge("completed", None, STEP, GOOD, forced=True) == (
        "ok",
        ["forced past an unstable pre-flight"],
    )
    assert judge("running", None, STEP, None) == (None, [])


def test_a_periodic_reference_is_judged_by_its_end_and_the_current_limit_only():
    square = {"type": "square", "amplitude_deg": 30.0, "period_s": 4.0}
    swinging = {**GOOD, "overshoot": 0.9, "settle_1deg_s": None, "steady_state_error_deg": 30}
    assert judge("completed", None, square, swinging) == ("ok", [])
    at_limit = {**swinging, "current_limit_fraction": 0.6}
    assert judge("completed", None, square, at_limit)[0] == "missed"


def test_an_aborted_or_incomplete_run_has_no_settling_time():
    for status, metrics in (("aborted", GOOD), ("completed", {**GOOD, "complete": False})):
        honest = honest_metrics(status, metrics)
        assert honest["settle_1deg_s"] is None and honest["settling_time_s"] is None
        assert honest["overshoot"] == GOOD["overshoot"]
    assert honest_metrics("completed", GOOD) == GOOD


def test_an_old_run_reads_with_the_shaper_none_and_without_the_settling_of_its_abort():
    """A run stored before the shaper existed (no key) and before the rule (an E-stopped
    run with a settling time) reads as it ran: shaper none, settling null, failed."""
    from datetime import UTC, datetime

    old = RunPublic(
        id=5,
        status=RunStatus.aborted,
        reason="E-stop: operator E-stop",
        start_angle_deg=0.0,
        started_at=datetime(2026, 12, 1, tzinfo=UTC),
        ended_at=None,
        metrics={"settling_time_s": 2.895, "overshoot": 0.0, "steady_state_error_deg": 0.2},
        timing=None,
        backend="sim",
        controller_type="pd",
        gains={"kp": 2.9, "kd": 1.4},
        reference=STEP,
    )
    assert old.gains["shaper"] == "none" and old.metrics["settling_time_s"] is None
    assert old.verdict == "failed" and old.findings == ["aborted: E-stop: operator E-stop"]
