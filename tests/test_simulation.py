"""Closed-loop behaviour of the simulator against the thesis (Ch. 2 and Sec 3.1), and metrics."""

import math

import numpy as np
import pytest

from backend.control.base import new_sample
from backend.control.pd import PD, PDGains
from backend.simulation.metrics import band_rms, step_metrics
from backend.simulation.reference import Reference
from backend.simulation.runner import COLUMNS, simulate, simulate_batch
from hardware.params import FRICTION, GEAR_MODELS
from hardware.plant import BatchPlant, Plant, PlantOptions

STEP = Reference("step", 100.0)
QUIET = {"noise": False, "quantisation": False}


def test_linear_pd_1_3_0_62_overshoots_about_10_percent():
    """Figure 2-10's simulation: 100 deg step, PD 1.3 / 0.62, linear model: ~10 % overshoot.

    Read off a figure, so the band is 8-14 %; this model gives 12.0 %.
    """
    plant = Plant(0, options=PlantOptions(friction=False, backlash=False, **QUIET))
    m = simulate(plant, PD(PDGains(1.3, 0.62)), STEP, 10.0).metrics
    assert 0.08 <= m.overshoot <= 0.14
    assert abs(m.steady_state_error_deg) < 0.05


@pytest.mark.parametrize("backlash", [False, True])
def test_friction_removes_the_overshoot_and_leaves_a_bounded_error(backlash):
    """Figure 2-26 / Sec 3.1: with friction the overshoot mostly disappears and PD stops
    short of the setpoint with an error no larger than u_C / Kp."""
    plant = Plant(0, options=PlantOptions(backlash=backlash, **QUIET))
    m = simulate(plant, PD(PDGains(1.3, 0.62)), STEP, 10.0).metrics
    assert m.overshoot < 0.03
    bound_deg = math.degrees(FRICTION.breakaway_a / 1.3)
    assert 0.1 < abs(m.steady_state_error_deg) <= bound_deg


def test_optimised_pd_is_about_30_percent_faster_in_iae():
    """Sec 3.1: PD 2.9 / 1.4 peaks at the 5 A limit and cuts the error about 30 %."""
    slow = simulate(Plant(0), PD(PDGains(1.3, 0.62)), STEP, 10.0).metrics
    fast = simulate(Plant(0), PD(PDGains(2.9, 1.4)), STEP, 10.0).metrics
    assert fast.peak_current_a == pytest.approx(5.0)
    assert 0.2 < 1 - fast.iae / slow.iae < 0.4


def run_pd(options, duration_s=4.0, step_deg=100.0):
    plant = Plant(0, options=options)
    controller = PD(PDGains(2.9, 1.4))
    sample = new_sample()
    n = int(duration_s / plant.dt)
    strain, effort, flank = np.empty(n), np.empty(n), np.empty(n)
    for k in range(n):
        sample[0] = math.radians(step_deg)
        sample[1:] = plant.measured
        effort[k] = controller.step(sample)
        strain[k] = plant.true_outputs[3]
        flank[k] = plant.engaged_flank[0]
        plant.step(effort[k])
    return strain, effort, flank


@pytest.mark.parametrize("gear_model", GEAR_MODELS)
def test_backlash_rings_the_beam_at_the_setpoint_change_and_at_effort_reversal(gear_model):
    """Sec 2.2.3.2, Figure 2-31: gear hitting at the setpoint change and when the effort
    reverses, with either gear model (hardware.plant A6: the PD's effort has decayed below
    the film's forming current long before it reverses).

    An impact is an impulse into the strain-mode velocities: the second strain gets a kink
    (a large second difference) within a tick of each engagement, more than 3x the same
    moment's without backlash (measured: lubricated 4.6x and 127x, rigid 4.6x and 179x).
    """
    strain_on, effort, flank = run_pd(PlantOptions(gear_model=gear_model, **QUIET))
    strain_off, _, _ = run_pd(PlantOptions(backlash=False, **QUIET))
    impacts = np.flatnonzero((flank[1:] != 0) & (flank[:-1] == 0)) + 1
    reversal = np.flatnonzero(np.sign(effort[1:]) != np.sign(effort[:-1]))[0] + 1
    first_after_reversal = impacts[impacts > reversal][0]
    assert impacts[0] * 0.003 < 0.1  # the setpoint change: the gap is crossed first
    for k in (impacts[0], first_after_reversal):
        window = slice(k - 2, k + 4)
        kink_on = np.abs(np.diff(strain_on[window], 2)).max()
        kink_off = np.abs(np.diff(strain_off[window], 2)).max()
        assert kink_on > 3 * kink_off


def test_batch_runs_equal_single_runs():
    gains = [(1.3, 0.62), (2.9, 1.4), (2.0, 0.6)]
    payloads = [0, 150, 380]
    kp = np.array([g[0] for g in gains])
    kd = np.array([g[1] for g in gains])

    def batch_pd(samples):
        return np.clip(kp * (samples[:, 0] - samples[:, 1]) - kd * samples[:, 2], -5, 5)

    batch = simulate_batch(BatchPlant(payloads, seeds=[1, 2, 3]), batch_pd, STEP, 3.0)
    for i, (g, p, seed) in enumerate(zip(gains, payloads, [1, 2, 3], strict=True)):
        single = simulate(Plant(p, seed=seed), PD(PDGains(*g)), STEP, 3.0)
        np.testing.assert_array_equal(batch.angle[i], single.angle)
        np.testing.assert_array_equal(batch.effort[i], single.effort)
        for key, value in single.metrics.as_dict().items():
            batch_value = batch.metrics[i].as_dict()[key]
            assert batch_value == (value if value is None else pytest.approx(value, rel=1e-12))


def test_result_table_has_the_csv_columns():
    res = simulate(Plant(0), PD(PDGains()), STEP, 1.0)
    assert COLUMNS == ("t", "reference", "angle", "speed", "base_strain", "second_strain", "effort")
    table = res.table()
    assert table.shape == (len(res.t), 7)
    assert 1.0 - res.t[-1] < 0.003  # whole ticks: 333 periods of 3 ms
    np.testing.assert_array_equal(table[:, 6], res.effort)


def test_metrics_of_a_known_response():
    dt = 0.01
    t = np.arange(0, 12, dt)
    r = np.ones_like(t)
    angle = 1 - np.exp(-t) * np.cos(3 * t)  # overshoots, then settles
    effort = np.where(t < 1, 4.0, -1.5)
    strain = np.exp(-t) * np.sin(20 * t)
    m = step_metrics(dt, r, angle, effort, strain, -2 * strain)[0]
    assert m.iae == pytest.approx(np.sum(np.abs(r - angle)) * dt)
    assert m.overshoot == pytest.approx(np.max(angle) - 1)
    outside = np.flatnonzero(np.abs(angle - 1) > 0.02)
    assert m.settling_time_s == pytest.approx((outside[-1] + 1) * dt)
    assert m.peak_current_a == 4.0
    assert m.second_strain_peak_v == pytest.approx(2 * m.base_strain_peak_v)
    assert m.steady_state_error_deg == pytest.approx(0.0, abs=1e-3)
    assert 2.5 < m.second_strain_settling_time_s < 3.2  # e^-t < 0.05 of the peak


def test_a_run_that_never_settles_reports_none_in_json():
    t = np.arange(0, 2, 0.01)
    m = step_metrics(0.01, np.ones_like(t), 0.5 * np.ones_like(t), t, t, t)[0]
    assert m.settling_time_s == math.inf
    assert m.as_dict()["settling_time_s"] is None


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"kind": "ramp"}, "kind"),
        ({"amplitude_deg": math.nan}, "amplitude_deg"),
        ({"kind": "sine", "period_s": None}, "period_s"),
    ],
)
def test_bad_references_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Reference(**kwargs)


def test_square_and_sine_references():
    sq = Reference("square", 100.0, 10.0)
    assert sq.value(1.0) == pytest.approx(math.radians(100))
    assert sq.value(6.0) == 0.0
    sine = Reference("sine", 30.0, 4.0)
    assert sine.value(1.0) == pytest.approx(math.radians(30))


def test_duration_must_be_positive():
    with pytest.raises(ValueError, match="duration"):
        simulate(Plant(0), PD(PDGains()), STEP, -1.0)


def test_band_rms_is_the_rms_of_the_components_in_the_band():
    """Two sines, 0.3 V at 8 Hz and 0.1 V at 22 Hz, over 4.5 s: each band gives its own
    sine's RMS (amplitude / sqrt 2) to 1e-6 V, a band between them nothing."""
    t = np.arange(0.0, 4.5, 0.003)
    x = 0.3 * np.sin(2 * np.pi * 8 * t) + 0.1 * np.sin(2 * np.pi * 22 * t) + 1.0
    assert band_rms(x, 0.003, 6.0, 11.0) == pytest.approx(0.3 / np.sqrt(2), abs=1e-6)
    assert band_rms(x, 0.003, 20.0, 24.0) == pytest.approx(0.1 / np.sqrt(2), abs=1e-6)
    assert band_rms(x, 0.003, 13.0, 17.0) < 1e-6
    with pytest.raises(ValueError, match="at least two samples"):
        band_rms(x[:1], 0.003, 6.0, 11.0)
