"""Identification acceptance: the thesis's experiments on the default
simulator (friction, backlash with its gear film, noise and 12-bit quantisation on:
`PlantOptions()`), fixed seeds, recover its model.
"""

from __future__ import annotations

import functools
from dataclasses import replace

import numpy as np
import pytest

from backend.identification.analysis import (
    check_rigid,
    identify_friction,
    identify_rigid,
    identify_strain,
)
from backend.identification.driver import run_plan
from backend.identification.frequency import frequency_response
from backend.identification.plans import (
    MultisinePlan,
    RampPlan,
    SquareWavePlan,
    SteppedSinePlan,
    algorithm_ii_plan,
)
from hardware.params import FRICTION, Friction, payload_model
from hardware.plant import Plant, PlantOptions

SWEEP = algorithm_ii_plan()


@functools.cache
def identified(payload: int, plan, seed: int = 3, late: int = 0, told: bool = False):
    """identify_strain of `plan` run on the default simulator (cached: tests share runs);
    `late` ticks of rig delay, given to the analysis when `told`."""
    run = run_plan(plan, Plant(payload, seed=seed), delay_samples=late)
    return identify_strain(run, plan, delay_samples=late if told else None)


DELAY_PLAN = algorithm_ii_plan(f_min_hz=5.0, points=40)


def rel(a: float, b: float) -> float:
    return abs(a / b - 1.0)


@pytest.fixture(scope="module")
def identified_friction() -> Friction:
    """The friction experiment first (ramps, same seed, noise and nonlinearities on): its
    breakaway and kinetic currents, with K of Eq 2-19 (the thesis chose K, it did not
    identify it, and the ramps cannot tell it from a3)."""
    found = identify_friction(run_plan(RampPlan(), Plant(0, seed=1)))
    return Friction(found.breakaway_a, found.kinetic_a, FRICTION.viscous_a_per_rad_s)


@pytest.fixture(scope="module")
def rigid(identified_friction):
    run = run_plan(SquareWavePlan(), Plant(0, seed=1))
    return identify_rigid(run, friction=identified_friction)


@pytest.fixture(scope="module", params=[0, 380])
def sweep(request):
    return request.param, identified(request.param, SWEEP)


def test_algorithm_i_recovers_eq_2_4_within_5_percent(rigid, identified_friction):
    """Eq 2-4: G_1 = 9.5097 / (s^2 + 4.6645 s + 4.2001), each coefficient within 5 %.

    The friction-compensated fit does, with the friction the ramp experiment identified
    (u_C within 10 % of the simulator's 0.22 A; not the simulator's own value); the plain
    frequency-response fits are biased by friction and backlash (b1 about -51 %, reported).
    """
    assert rel(identified_friction.kinetic_a, FRICTION.kinetic_a) < 0.10
    assert identified_friction.kinetic_a != FRICTION.kinetic_a
    g1 = payload_model(0).rigid
    fit = rigid.compensated
    assert fit.friction == identified_friction
    assert rel(fit.b1, g1.b1) < 0.05
    assert rel(fit.a2, g1.a2) < 0.05
    assert rel(fit.a3, g1.a3) < 0.05
    assert fit.segments == 8
    assert rel(rigid.second_order.b1, g1.b1) > 0.3  # the plain fit: biased by friction


def test_algorithm_i_does_not_depend_on_where_the_arm_starts(rigid, identified_friction):
    """An arm left at 0.576 rad by an earlier run (the audit's case: b1 ~ 1e-7 before)
    gives the fit of an arm starting at 0, each coefficient within 3 %, and Eq 2-4 within
    5 %. 3 %: only the first step differs (1.17 rad instead of 1.75), and this estimator's
    spread from the noise alone is about +-3 % (seeds 1-6: b1 -1.7 … +2.9 %)."""
    plant = Plant(0, seed=1)
    plant.reset(0.576)
    moved = identify_rigid(run_plan(SquareWavePlan(), plant), friction=identified_friction)
    g1 = payload_model(0).rigid
    for name in ("b1", "a2", "a3"):
        assert rel(getattr(moved.compensated, name), getattr(rigid.compensated, name)) < 0.03
        assert rel(getattr(moved.compensated, name), getattr(g1, name)) < 0.05
    assert moved.compensated.segments == 8


def test_a_degenerate_rigid_fit_is_rejected(rigid):
    """A square wave of 25 deg barely beats stiction (PD peak 0.57 A against 0.32 A): the
    frequency-domain fit collapses (a pole far beyond Nyquist) and the run is refused with
    the reason; so is a compensated fit with b1 ~ 0 (the audit's 9.7e-07, 2.54, 3.29)."""
    small = run_plan(SquareWavePlan(amplitude_deg=25.0), Plant(0, seed=1))
    with pytest.raises(ValueError, match=r"degenerate .* fit of G_1: a pole at .* the Nyquist"):
        identify_rigid(small)
    stuck = replace(rigid, compensated=replace(rigid.compensated, b1=9.7e-07, a2=2.54, a3=3.29))
    with pytest.raises(ValueError, match=r"degenerate friction-compensated .* b1 = 9\.7e-07"):
        check_rigid(stuck, SquareWavePlan().dt)
    check_rigid(rigid, SquareWavePlan().dt)


def test_algorithm_i_second_order_fits_better_in_phase(rigid):
    """Figure 2-7: the second-order G_1 fits the measured G_c better than the first order,
    most of all in phase."""
    first, second = rigid.first_order.goodness, rigid.second_order.goodness
    assert second.rms_phase_deg < 0.5 * first.rms_phase_deg
    assert second.residual < first.residual
    assert second.fit_percent > first.fit_percent


def assert_tables(result, payload: int, min_fit_percent: float = 80.0) -> None:
    """Every mode of Tables 2-2/2-3: frequency within 3 %, damping ratio within 25 %."""
    model = payload_model(payload)
    for fit, true in ((result.base, model.base_modes), (result.second, model.second_modes)):
        assert len(fit.modes) == len(true)
        for got, want in zip(fit.modes, true, strict=True):
            assert rel(got.frequency_hz, want.frequency_hz) < 0.03
            assert rel(got.damping, want.damping) < 0.25
            assert got.gain * want.gain > 0.0
        assert fit.goodness.fit_percent > min_fit_percent


def test_algorithm_ii_recovers_modes(sweep):
    """Tables 2-2/2-3 (Eq 2-11, 2-15 at 0 g; 2-14, 2-18 at 380 g) on the default
    simulator: every mode's frequency within 3 %, its damping ratio within 25 %.
    Measured (seed 3): at most 0.16 % / 2.9 % at 0 g, 0.4 % / 11.2 % at 380 g (the rigid
    gear model: 42 % / 350 % at 0 g, 383 % / 2760 % at 380 g, fits below -90 %)."""
    assert_tables(sweep[1], sweep[0])


def test_the_multisine_recovers_modes():
    """Tables 2-2/2-3 at 0 g (Eq 2-11, 2-15) from the multisine on the default simulator:
    every mode's frequency within 3 %, damping within 25 % (measured 0.52 % / 7.8 %; rigid
    gears 14 % / 100 %). Its fit is noise-limited, 84 % on the backlash-free drive and
    79.8 % here, so it is held above 75 %."""
    assert_tables(identified(0, MultisinePlan()), 0, min_fit_percent=75.0)


def test_friction_recovered_within_10_percent():
    """Sec 2.2.3.1: breakaway 0.32 A and kinetic 0.22 A, each within 10 %, both ways."""
    result = identify_friction(run_plan(RampPlan(), Plant(0, seed=5)))
    for found in (result, *result.directions):
        assert rel(found.breakaway_a, FRICTION.breakaway_a) < 0.10
        assert rel(found.kinetic_a, FRICTION.kinetic_a) < 0.10


def mode_errors(result, payload: int) -> tuple[float, float]:
    """The worst relative frequency and damping errors of all modes of G_2 and G_3."""
    model = payload_model(payload)
    pairs = [
        (got, want)
        for fit, true in ((result.base, model.base_modes), (result.second, model.second_modes))
        for got, want in zip(fit.modes, true, strict=True)
    ]
    return (
        max(rel(g.frequency_hz, w.frequency_hz) for g, w in pairs),
        max(rel(g.damping, w.damping) for g, w in pairs),
    )


def test_multisine_matches_stepped_sine_in_a_fifth_of_the_time():
    """Identification acceptance, beyond the thesis: on the same simulator seed (0 g), the
    Schroeder multisine finds the modes of Tables 2-2/2-3 as the stepped sine does
    (frequency within 3 %, damping within 25 %) in at most 20 % of its experiment time.

    Measured (seeds 3, 4): 12.0 s vs 391.6 s (3.1 %); frequency 0.52 … 0.58 % vs 0.16 %,
    damping 7.8 … 9.3 % vs 2.9 %. The gear film changed what this pins: on the linear drive the
    multisine was also the more accurate (0.14 % vs 0.34 %, 1.3 % vs 3.5 %); on the default
    simulator its lines below 3 Hz tear the gear film (hardware.plant, A6) and the rattle's
    distortion reaches every line, where the stepped sine keeps it in its low segments.
    """
    stepped, multi = identified(0, SWEEP), identified(0, MultisinePlan())
    assert multi.experiment_s <= 0.2 * stepped.experiment_s
    for result in (stepped, multi):
        frequency_error, damping_error = mode_errors(result, 0)
        assert frequency_error < 0.03 and damping_error < 0.25


def test_rig_delay_does_not_bias_the_estimates():
    """A rig's sample of delay (plus the hold) must not bias the estimator.

    The same sweep with the effort reaching the motor one tick late, analysed with
    delay_samples=1, recovers the modes as the undelayed run does; ignoring the delay
    leaves a phase misfit and biased modes.
    """
    plan = DELAY_PLAN
    model = payload_model(0)
    run = run_plan(plan, Plant(0, seed=3), delay_samples=1)
    aware = identify_strain(run, plan, delay_samples=1)
    for got, want in zip(aware.base.modes, model.base_modes, strict=True):
        assert rel(got.frequency_hz, want.frequency_hz) < 0.03
        assert rel(got.damping, want.damping) < 0.25
    naive = identify_strain(run, plan, delay_samples=0)
    assert naive.base.goodness.rms_phase_deg > 3.0 * aware.base.goodness.rms_phase_deg
    rigid = identify_rigid(
        run_plan(SquareWavePlan(), Plant(0, seed=1), delay_samples=1), delay_samples=1
    )
    g1 = payload_model(0).rigid
    for name in ("b1", "a2", "a3"):
        assert rel(getattr(rigid.compensated, name), getattr(g1, name)) < 0.05


@pytest.mark.parametrize("late", [0, 1])
@pytest.mark.parametrize("plan", [DELAY_PLAN, MultisinePlan()], ids=["stepped", "multisine"])
def test_the_rig_delay_is_found_without_being_given(plan, late):
    """A recording with 0 or 1 extra tick of delay, analysed without being told
    it, gives Tables 2-2/2-3 (0 g: every mode's frequency within 3 %, damping within
    25 %) and reports the delay it found. Ignoring a tick costs 5 % on the 46 Hz mode."""
    result = identified(0, plan, late=late)
    assert result.delay_samples == late and result.delay_estimated
    assert set(result.delay_residuals) == {0, 1, 2, 3}
    assert min(result.delay_residuals, key=result.delay_residuals.get) == late
    frequency_error, damping_error = mode_errors(result, 0)
    assert frequency_error < 0.03
    assert damping_error < 0.25


def test_the_dft_cross_check_agrees_with_rls_where_the_signal_is_strong(sweep):
    """Sec 2.2's RLS estimate and the plain DFT at the excitation frequency agree within
    5 % (complex, relative) at every point within 10 dB of the output's peak, where the
    response dwarfs what separates them: slow drift of the strain over a window, which the
    band-pass removes and the DFT does not. Measured, the same for seeds 3 and 5 (so not
    noise): at most 1.5 % at 0 g, 4.5 % at 380 g (the 39 Hz point of G_2)."""
    _, result = sweep
    fr = result.response
    for j in range(2):
        magnitude = np.abs(fr.response[j])
        strong = fr.valid[j] & (magnitude > magnitude.max() / 10 ** (10 / 20))
        assert strong.sum() >= 10
        assert np.max(np.abs(fr.dft[j, strong] / fr.response[j, strong] - 1.0)) < 0.05


def test_on_a_multisine_the_dft_is_the_rls_estimate():
    """A periodic steady state over whole periods: the band-pass is one complex factor per
    line, cancelling in the ratio, and least squares over whole periods is the DFT; so
    both estimates agree to rounding at every line."""
    plan = MultisinePlan(3.0, 60.0, 40, 1.0)
    fr = identify_strain(run_plan(plan, Plant(0, seed=4)), plan, delay_samples=0).response
    np.testing.assert_allclose(fr.dft, fr.response, rtol=1e-6)


LINES = SteppedSinePlan((8.5, 22.0, 46.0))


def base_response(options: PlantOptions) -> np.ndarray:
    """Base-strain response of Algorithm II's 4 A sines at the three modes of Eq 2-11."""
    run = run_plan(LINES, Plant(0, options=options, seed=2))
    windows = [LINES.window(i) for i in range(len(LINES.frequencies_hz))]
    fr = frequency_response(
        run.effort, run.base_strain, LINES.frequencies_hz, LINES.dt, windows, LINES.starts[:-1]
    )
    return fr.response[0]


def test_the_gear_film_lets_the_modes_through_where_rigid_gears_float():
    """Sec 2.2.2: the rig showed every mode of Eq 2-11 under a zero-mean 4 A sine. With
    the gear film (A6, the default) the base strain's response at 8.5, 22 and 46 Hz is
    the backlash-free drive's within 3 % (complex; measured 1.2 % at most); under the
    thesis's Eq 2-20 … 2-23 alone ("rigid", A3/A4) the free motor floats in the gap and
    the beam gets almost no drive: 22 and 46 Hz below 10 % of it (measured 0.7 % and
    1.4 %), 8.5 Hz off by more than 30 % (86 %: its phase 51 deg late)."""
    free = base_response(PlantOptions(backlash=False))
    film = base_response(PlantOptions()) / free
    rigid = base_response(PlantOptions(gear_model="rigid")) / free
    assert np.all(np.abs(film - 1.0) < 0.03)
    assert np.all(np.abs(rigid[1:]) < 0.1)
    assert abs(rigid[0] - 1.0) > 0.3
