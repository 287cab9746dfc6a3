"""Identification building blocks: plans, driver, frequency response, fits, bad input."""

from __future__ import annotations

import math
import tracemalloc

import control
import numpy as np
import pytest

from backend.identification.analysis import identify_friction, identify_rigid
from backend.identification.driver import run_plan
from backend.identification.fitting import (
    Mode,
    best_delay,
    first_order_response,
    fit_first_order,
    fit_modes,
    fit_second_order,
    modes_response,
    modes_ss,
    rigid_response,
)
from backend.identification.frequency import frequency_response
from backend.identification.plans import (
    MultisinePlan,
    RampPlan,
    SquareWavePlan,
    SteppedSinePlan,
    samples,
)
from hardware.params import SAMPLE_PERIOD_S as DT
from hardware.params import payload_model
from hardware.plant import Plant, PlantOptions

LINEAR = PlantOptions(friction=False, backlash=False, noise=False, quantisation=False)


def test_square_wave_plan_is_algorithm_i():
    """Sec 2.2.1: PD 1.3 / 0.62, four periods of 10 s, 0 -> 100 deg -> 0."""
    plan = SquareWavePlan()
    assert plan.mode == "closed_loop_reference"
    assert (plan.controller, plan.gains) == ("pd", {"kp": 1.3, "kd": 0.62})
    assert plan.n_ticks == round(40.0 / DT)
    assert plan.value(0) == pytest.approx(math.radians(100.0))
    assert plan.value(round(6.0 / DT)) == 0.0


def test_stepped_sine_segments_hold_whole_periods():
    """Algorithm II: each segment settles, then four whole periods (snapped to ticks)."""
    plan = SteppedSinePlan((0.5, 7.3, 60.0), settle_s=1.0)
    assert plan.mode == "open_loop_current"
    for i, f in enumerate(plan.frequencies_hz):
        window = plan.window(i)
        assert (window.stop - window.start) * DT * f == pytest.approx(4.0, abs=1e-9)
        assert window.start - plan.starts[i] >= round(1.0 / DT) - 1
    assert plan.n_ticks == plan.starts[-1]
    x = samples(plan)
    assert np.max(np.abs(x)) == pytest.approx(4.0, rel=1e-3)
    assert plan.value(plan.n_ticks) == 0.0


def test_ramp_plan_rises_and_falls_both_ways():
    plan = RampPlan(peak_a=0.5, rate_a_per_s=0.25, rest_s=0.3)
    x = samples(plan)
    assert x.max() == pytest.approx(0.5) and x.min() == pytest.approx(-0.5)
    assert np.max(np.abs(np.diff(x))) == pytest.approx(0.25 * DT, rel=1e-3)
    assert x[0] == 0.0 and x[plan.half_ticks - 1] == pytest.approx(0.0, abs=1e-3)


def test_schroeder_multisine_has_a_low_crest_factor():
    """Schroeder phases keep peak / rms low: < 3, against sqrt(2 N) ~ 11 for aligned phases."""
    plan = MultisinePlan()
    x = np.array(plan.table)
    assert len(set(plan.harmonics)) == plan.components == 60
    assert max(abs(x)) / np.sqrt(np.mean(x**2)) < 3.0
    assert plan.frequencies_hz[0] == pytest.approx(0.5, rel=1e-3)
    assert plan.frequencies_hz[-1] == pytest.approx(60.0, rel=1e-2)
    assert plan.value(plan.period_ticks + 5) == plan.value(5)


@pytest.mark.parametrize(
    "plan",
    [SquareWavePlan(), SteppedSinePlan((1.0, 30.0)), RampPlan(), MultisinePlan()],
    ids=["square", "stepped", "ramp", "multisine"],
)
def test_plan_value_allocates_nothing_lasting(plan):
    """The worker calls value(k) in its 3 ms loop: a float out, no arrays, no growth."""
    assert isinstance(plan.value(7), float)
    tracemalloc.start()
    for k in range(0, plan.n_ticks, max(plan.n_ticks // 2000, 1)):
        plan.value(k)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 2048


@pytest.mark.parametrize(
    "bad",
    [
        lambda: SteppedSinePlan((1.0,), amplitude_a=6.0),
        lambda: SteppedSinePlan(()),
        lambda: SteppedSinePlan((100.0,)),
        lambda: RampPlan(rate_a_per_s=0.0),
        lambda: MultisinePlan(components=500),
        lambda: SquareWavePlan(periods=0),
    ],
)
def test_bad_plans_are_refused(bad):
    with pytest.raises(ValueError):
        bad()


def test_driver_records_the_loop_and_delays_the_effort():
    """Closed loop: reference recorded, effort = PD of the sample; a delay of one tick
    makes the plant see effort k at tick k + 1."""
    plan = SquareWavePlan(period_s=1.0, periods=1)
    s = run_plan(plan, Plant(0, options=LINEAR))
    assert s.effort[0] == pytest.approx(1.3 * math.radians(100.0))
    assert s.reference[0] == pytest.approx(math.radians(100.0))
    late = run_plan(plan, Plant(0, options=LINEAR), delay_samples=1)
    assert late.angle[1] == 0.0 < s.angle[1]
    with pytest.raises(ValueError, match="delay_samples"):
        run_plan(plan, Plant(0), delay_samples=-1)


def test_frequency_response_is_the_zoh_model_not_the_continuous_one():
    """The results (hold): on the noise-free linear plant the bandpass-RLS estimate of G_2
    equals the ZOH-sampled model to 0.1 %, while the continuous G_2 is off by the hold's
    half sample (> 20 deg at 46 Hz); the DFT cross-check agrees."""
    plan = SteppedSinePlan((2.0, 8.5, 22.0, 46.0), amplitude_a=1.0, settle_s=2.0)
    s = run_plan(plan, Plant(0, options=LINEAR))
    windows = [plan.window(i) for i in range(4)]
    fr = frequency_response(
        s.effort, s.base_strain, plan.frequencies_hz, DT, windows, plan.starts[:-1]
    )
    modes = [Mode(m.frequency_hz, m.damping, m.gain) for m in payload_model(0).base_modes]
    omega = 2 * np.pi * np.array(plan.frequencies_hz)
    sampled = modes_response(modes, omega, DT, 0)
    np.testing.assert_allclose(fr.response[0], sampled, rtol=1e-3)
    np.testing.assert_allclose(fr.dft[0], sampled, rtol=2e-2)
    A, B, C = modes_ss(modes)
    continuous = control.frequency_response(control.ss(A, B[:, None], C, 0), omega).complex.ravel()
    assert abs(np.degrees(np.angle(fr.response[0, -1] / continuous[-1]))) > 20.0


def test_held_responses_match_python_control_c2d():
    """The closed-form ZOH responses of G_1, G_R = G_1 / s (Eq 2-4, 2-5), Eq 2-6 and a
    mode equal python-control's c2d(..., "zoh"), two ticks late."""
    omega = np.array([0.3, 3.0, 30.0, 300.0])
    late = np.exp(-2j * omega * DT)

    def c2d(num, den):
        sysd = control.c2d(control.tf(num, den), DT, "zoh")
        return control.frequency_response(sysd, omega).complex.ravel() * late

    g1, gr = rigid_response(9.5097, 4.6645, 4.2001, omega, DT, 2)
    np.testing.assert_allclose(g1, c2d([9.5097], [1, 4.6645, 4.2001]), rtol=1e-8)
    np.testing.assert_allclose(gr, c2d([9.5097], [1, 4.6645, 4.2001, 0]), rtol=1e-6)
    first = first_order_response(2.0817, 0.8746, omega, DT, 2)
    np.testing.assert_allclose(first, c2d([2.0817], [1, 0.8746]), rtol=1e-8)
    w = 2 * np.pi * 22.0
    mode = modes_response([Mode(22.0, 0.0681, 0.3537)], omega, DT, 2)
    np.testing.assert_allclose(mode, c2d([0.3537 * w**2], [1, 2 * 0.0681 * w, w**2]), rtol=1e-8)


def test_fits_recover_exact_models():
    """Noise-free points of Eq 2-6, Eq 2-4 and Eq 2-11 (behind a hold, one tick late)."""
    omega = 2 * np.pi * np.geomspace(0.1, 3.0, 12)
    g1 = rigid_response(9.5097, 4.6645, 4.2001, omega, DT, 1)[0]
    second = fit_second_order(omega, g1, DT, delay_samples=1)
    assert (second.b1, second.a2, second.a3) == pytest.approx((9.5097, 4.6645, 4.2001), rel=1e-3)
    assert second.goodness.fit_percent > 99.9
    g0 = first_order_response(2.0817, 0.8746, omega, DT, 0)
    first = fit_first_order(omega, g0, DT)
    assert (first.b1, first.a1) == pytest.approx((2.0817, 0.8746), rel=1e-4)
    f = np.geomspace(1.0, 60.0, 50)
    true = [Mode(m.frequency_hz, m.damping, m.gain) for m in payload_model(0).base_modes]
    fit = fit_modes(f, modes_response(true, 2 * np.pi * f, DT, 1), 3, DT, delay_samples=1)
    for got, want in zip(fit.modes, true, strict=True):
        assert (got.frequency_hz, got.damping, got.gain) == pytest.approx(
            (want.frequency_hz, want.damping, want.gain), rel=1e-3
        )


@pytest.mark.parametrize("late", [0, 2])
def test_best_delay_finds_the_delay_of_exact_points(late):
    """Noise-free Eq 2-11 points `late` ticks late: the fit with that delay is exact, every
    other leaves a residual; a delay whose fit fails is skipped, all failing raise."""
    f = np.geomspace(1.0, 60.0, 50)
    true = list(payload_model(0).base_modes)
    data = modes_response(true, 2 * np.pi * f, DT, late)
    delay, fit, tried = best_delay(
        lambda d: fit_modes(f, data, 3, DT, d), lambda r: r.goodness.residual
    )
    assert delay == late and fit.goodness.fit_percent > 99.9
    assert all(tried[d] > 1e3 * tried[late] for d in tried if d != late)

    def failing_at_one(d: int) -> int:
        if d == 1:
            raise ValueError("no fit")
        return d

    assert best_delay(failing_at_one, lambda d: abs(d - 1.5))[:2] == (2, 2)
    with pytest.raises(ValueError, match="no fit"):
        best_delay(failing_at_one, float, delays=[1])


@pytest.mark.parametrize(
    ("omega", "data", "message"),
    [
        (np.array([1.0, 2.0]), np.array([1.0, 0.5j]), "cannot fit"),
        (np.array([1.0, 2.0, 3.0]), np.array([1.0, np.nan, 0.5]), "NaN"),
        (np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.5]), "zero points"),
        (np.array([1.0, 1.0, 3.0]), np.array([1.0, 0.8, 0.5]), "repeat"),
    ],
)
def test_degenerate_points_are_refused(omega, data, message):
    with pytest.raises(ValueError, match=message):
        fit_first_order(omega, data, DT)


def test_modes_need_peaks():
    f = np.geomspace(1.0, 10.0, 20)
    with pytest.raises(ValueError, match="resonance peak"):
        fit_modes(f, 1.0 / (1.0 + 1j * f), 1, DT)


def test_frequency_response_refuses_bad_signals():
    t = np.arange(1000) * DT
    u = np.sin(2 * np.pi * 5.0 * t)
    with pytest.raises(ValueError, match="no component at 7"):
        frequency_response(u, u, [7.0], DT, [slice(0, 1000)])
    with pytest.raises(ValueError, match="needs at least one"):
        frequency_response(u, u, [0.1], DT, [slice(0, 1000)])
    with pytest.raises(ValueError, match="NaN"):
        frequency_response(u, np.full(1000, np.nan), [5.0], DT, [slice(0, 1000)])


def test_rigid_needs_a_square_wave_run():
    s = run_plan(SquareWavePlan(amplitude_deg=1e-9), Plant(0, options=LINEAR))
    with pytest.raises(ValueError, match="never moves"):
        identify_rigid(s)


def test_friction_needs_breakaway():
    """A ramp that stays below the 0.32 A breakaway never moves the arm: said so."""
    s = run_plan(RampPlan(peak_a=0.25, rate_a_per_s=0.02), Plant(0, seed=1))
    with pytest.raises(ValueError, match="never breaks away"):
        identify_friction(s)
