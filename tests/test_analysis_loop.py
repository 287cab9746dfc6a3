"""Frequency analysis of the loop broken at the plant input (Sec 3.2, Figures 3-26/3-27)."""

import math

import numpy as np
import pytest

from backend.control.pd import PD, PDGains
from backend.control.pid import PIDP, PIDPGains
from backend.design.frequency import analyse_loop, frequency_grid
from hardware.params import payload_model

MODEL = payload_model(0)


def test_grid_is_dense_around_every_mode():
    f = frequency_grid(MODEL, 0.003) / (2 * math.pi)
    for m in MODEL.base_modes + MODEL.second_modes:
        half_power = m.damping * m.frequency_hz  # half the -3 dB bandwidth
        assert np.sum(np.abs(f - m.frequency_hz) < half_power) >= 20
    assert f.max() < 0.5 / 0.003


def test_pd_leaves_the_beam_modes_alone():
    """G_R carries no mode, so with PD the closed-loop beam poles are the open-loop ones
    (Tables 2-2, 2-3) to 1e-6, and the rigid loop is stable."""
    result = analyse_loop(PD(PDGains(2.9, 1.4)), MODEL)
    assert result.stable
    modes = MODEL.base_modes + MODEL.second_modes
    for got, m in zip(result.mode_damping, modes, strict=True):
        assert got.frequency_hz == pytest.approx(m.frequency_hz, rel=1e-6)
        assert got.damping == pytest.approx(m.damping, rel=1e-6)
    assert result.gain_margin > 50.0 and 25.0 < result.phase_margin_deg < 45.0


def test_nyquist_data_is_the_loop_gain():
    result = analyse_loop(PD(PDGains(2.9, 1.4)), MODEL)
    assert result.response.shape == result.omega.shape
    nearest = np.argmin(np.abs(np.abs(result.response) - 1.0))
    assert result.frequency_hz[nearest] == pytest.approx(result.gain_crossover_hz, rel=0.05)


def test_thesis_pidp_is_stable_with_the_low_pass_and_not_without():
    """Thesis gains (Kp 2.9, Kd 1.2, Ki 1.5, Kb 0.7, Ks 1.3, noise filter alpha 0.5).

    With the 10 Hz low-pass: stable; gain margin 1.32 (at ~24 Hz, the second mode), phase
    margin 14 deg, and the second gauge's first mode damped from 0.086 to ~0.29.
    Without it the same Ks feeds the 21-25 Hz second mode back through only the noise
    filter's lag: gain margin 0.71 (< 1), phase margin -8.7 deg, a closed-loop pair near
    25 Hz with negative damping - unstable, as the thesis found on the rig (Sec 3.2)."""
    with_lpf = analyse_loop(PIDP(), MODEL)
    assert with_lpf.stable
    assert with_lpf.gain_margin == pytest.approx(1.32, abs=0.05)
    assert with_lpf.phase_margin_deg == pytest.approx(14.0, abs=1.5)
    assert max(m.damping for m in with_lpf.mode_damping) > 0.25
    without = analyse_loop(PIDP(lpf_hz=None), MODEL)
    assert not without.stable
    assert without.gain_margin < 1.0 and without.phase_margin_deg < 0.0
    assert max(np.abs(without.closed_loop_poles)) > 1.0
    worst = min(without.mode_damping, key=lambda m: m.damping)
    assert worst.damping < 0.0 and 20.0 < worst.frequency_hz < 30.0


@pytest.mark.parametrize(("kb", "ks"), [(-0.7, 1.3), (0.7, -1.3), (-0.7, -1.3)])
def test_the_other_strain_signs_destabilise(kb, ks):
    """The sign convention of backend.control.pid is the only one of the four under
    which the thesis's gains give a stable loop (with the low-pass)."""
    assert not analyse_loop(PIDP(PIDPGains(kb=kb, ks=ks)), MODEL).stable


def test_stability_comes_from_the_poles():
    result = analyse_loop(PIDP(), MODEL)
    assert result.stable == bool(np.all(np.abs(result.closed_loop_poles) < 1.0))
    n = PIDP().linear_system().nstates + 3 + 2 * 5  # controller + rigid + five modes
    assert len(result.closed_loop_poles) == n
