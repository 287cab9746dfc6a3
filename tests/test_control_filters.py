"""Signal conditioning: Eq 3-2 noise filter, the 10 Hz low-pass implied by Eq 4-3, and the
state-space forms the frequency analysis uses."""

import math

import control
import numpy as np
import pytest

from backend.control.filters import (
    BackwardDifference,
    LowPass2,
    NoiseFilter,
    append_difference,
)

DT = 0.003


def test_noise_filter_is_eq_3_2():
    f = NoiseFilter(0.5, DT)
    assert f.step(2.0) == 2.0  # starts at the first sample, no ramp from zero
    assert f.step(4.0) == 3.0  # x(k) = x(k-1) + 0.5 (4 - 2)
    assert f.step(4.0) == 3.5
    f.reset()
    assert f.step(-1.0) == -1.0


@pytest.mark.parametrize("alpha", [0.0, -0.1, 1.5])
def test_noise_filter_rejects_bad_alpha(alpha):
    with pytest.raises(ValueError, match="noise_alpha"):
        NoiseFilter(alpha)


def test_low_pass_matches_the_quartic_of_eq_4_3():
    """(G_3 first mode) x (10 Hz, zeta 0.707) reproduces Eq 4-3's last row to 0.1 %."""
    lpf = LowPass2(10.0, 0.707, DT)
    w = 2.0 * math.pi * 8.5
    quartic = np.polymul([1.0, 9.154, w**2], [1.0, -lpf.A[1, 1], -lpf.A[1, 0]])
    np.testing.assert_allclose(quartic[1:], [98.0, 7614.0, 289681.0, 11259125.0], rtol=1e-3)


def test_low_pass_gain_dc_and_corner():
    sys = LowPass2(10.0, 0.707, DT).ss()[0, 0]
    assert abs(sys(1.0)) == pytest.approx(1.0, abs=1e-12)  # unit DC gain
    corner = abs(sys(np.exp(1j * 2 * math.pi * 10.0 * DT)))
    assert corner == pytest.approx(1.0 / (2 * 0.707), rel=0.03)  # |H(w_n)| = 1/(2 zeta)
    assert abs(sys(np.exp(1j * 2 * math.pi * 50.0 * DT))) < 0.05


def test_low_pass_starts_at_rest_on_first_input():
    lpf = LowPass2()
    for _ in range(5):
        assert lpf.step(1.5) == pytest.approx(1.5)
    assert lpf.f_dot == pytest.approx(0.0) and lpf.f_ddot == pytest.approx(0.0)


def test_low_pass_rejects_frequency_above_nyquist():
    with pytest.raises(ValueError, match="lpf_hz"):
        LowPass2(200.0, 0.707, DT)


def test_state_space_forms_equal_the_steps():
    """ss() / append_difference give exactly what step() computes (to 1e-12)."""
    rng = np.random.default_rng(0)
    x = np.concatenate([[0.0], rng.normal(size=300)])
    nf, lpf, diff = NoiseFilter(0.5, DT), LowPass2(10.0, 0.707, DT), BackwardDifference(DT)
    stepped = []
    for xk in x:
        f = lpf.step(nf.step(xk))
        stepped.append((f, lpf.f_dot, lpf.f_ddot, diff.step(lpf.f_ddot)))
    sys = append_difference(lpf.ss() * nf.ss(), 2)
    resp = control.forced_response(sys, T=np.arange(len(x)) * DT, U=x)
    np.testing.assert_allclose(resp.outputs.T, stepped, atol=1e-9, rtol=1e-12)
