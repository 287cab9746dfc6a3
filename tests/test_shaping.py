"""Issue 12 §2, input shaping designed on the 3 ms grid: ZV and ZVD for every mode of Tables
2-2/2-3, their residual vibration on the sampled grid against textbook times rounded."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest

from backend.design.shaping import Shaper, design_shaper, residual
from hardware.params import PAYLOADS, SAMPLE_PERIOD_S, payload_model

DT = SAMPLE_PERIOD_S


def modes(payload: int) -> list[tuple[float, float]]:
    m = payload_model(payload)
    return [(x.omega, x.damping) for x in (*m.base_modes, *m.second_modes)]


@pytest.mark.parametrize("payload", PAYLOADS)
@pytest.mark.parametrize("kind", ["zv", "zvd"])
def test_one_shaper_cancels_every_mode_of_the_payload_on_the_grid(kind, payload):
    """All five modes at once (the shapers of each convolved): impulses on 3 ms ticks,
    non-negative, summing to 1, each mode's residual vibration V below 1e-9."""
    shaper = design_shaper(kind, modes(payload))
    assert all(isinstance(k, int) for k in shaper.ticks) and shaper.dt == DT
    assert min(shaper.amplitudes) >= 0.0 and sum(shaper.amplitudes) == pytest.approx(1.0)
    assert max(residual(shaper, w, z) for w, z in modes(payload)) < 1e-9
    assert shaper.duration_s < (0.2 if kind == "zv" else 0.4)


def _ringing(shaper: Shaper, omega: float, damping: float) -> float:
    """Peak-to-peak of a mode w^2 / (s^2 + 2 zeta w s + w^2), ZOH at 3 ms, driven by the
    shaped unit step, after the shaper's last impulse, relative to the unshaped step's."""
    mode = control.c2d(control.tf([omega**2], [1.0, 2 * damping * omega, omega**2]), DT)
    n = 400
    step = np.ones(n)
    shaped = np.convolve(step, shaper.taps())[:n]
    after = shaper.ticks[-1] + 1
    _, y = control.forced_response(mode, np.arange(n) * DT, shaped)
    _, y0 = control.forced_response(mode, np.arange(n) * DT, step)
    return float(np.ptp(y[after:]) / np.ptp(y0[after:]))


def test_designed_on_the_grid_leaves_no_ringing_where_rounded_times_leave_a_tenth():
    """Issue 12 §2: rounding the textbook ZV's impulse times to the 3 ms grid leaves residual
    vibration; the grid design leaves none. 46 Hz mode of Eq 2-11 (half period 10.9 ms):
    rounded to 12 ms it rings at over 10 % of the unshaped step (measured 19 %), on the grid
    design under 1e-6."""
    omega, damping = modes(0)[2]
    wd = omega * math.sqrt(1 - damping**2)
    k = math.exp(-damping * math.pi / math.sqrt(1 - damping**2))
    rounded = Shaper((0, round(math.pi / wd / DT)), (1 / (1 + k), k / (1 + k)), DT)
    assert _ringing(rounded, omega, damping) > 0.10
    assert _ringing(design_shaper("zv", [(omega, damping)]), omega, damping) < 1e-6


@pytest.mark.parametrize("payload", [0, 380])
def test_zvd_is_robust_to_a_10_percent_frequency_error_where_zv_is_not(payload):
    """Each mode's own shaper with the frequency 10 % off: ZVD's residual under 3 %, ZV's
    over 10 % (textbook: ZV ~15 %, ZVD ~2 %). (The all-mode ZV of the tables is robust by
    accident: the two gauges' near-equal modes make it a ZVD there.)"""
    for w, z in modes(payload):
        zv, zvd = (design_shaper(kind, [(w, z)]) for kind in ("zv", "zvd"))
        for scale in (0.9, 1.1):
            assert residual(zvd, w * scale, z) < 0.03
            assert residual(zv, w * scale, z) > 0.10


def test_bad_shaper_requests_are_named():
    with pytest.raises(ValueError, match="shaper must be one of zv, zvd"):
        design_shaper("ei2", modes(0))
    with pytest.raises(ValueError, match="at least one mode"):
        design_shaper("zv", [])
    with pytest.raises(ValueError, match="damping"):
        design_shaper("zv", [(50.0, 1.5)])
    with pytest.raises(ValueError, match="cannot be shaped on this grid"):
        design_shaper("zv", [(2 * math.pi * 200.0, 0.05)])
