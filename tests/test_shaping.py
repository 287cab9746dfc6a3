"""Input shaping designed on the 3 ms grid: ZV, ZVD and EI for every mode of
Tables 2-2/2-3, their residual vibration on the sampled grid against textbook times
rounded, EI's insensitivity against ZVD's, and the shaper of a whole plant model."""

from __future__ import annotations

import dataclasses
import math

import control
import numpy as np
import pytest

from backend.design.shaping import (
    EI_VTOL,
    Shaper,
    design_shaper,
    model_modes,
    residual,
    shaper_for_model,
)
from hardware.params import PAYLOADS, SAMPLE_PERIOD_S, Mode, payload_model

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
    """Rounding the textbook ZV's impulse times to the 3 ms grid leaves residual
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
    with pytest.raises(ValueError, match="shaper must be one of zv, zvd, ei"):
        design_shaper("ei2", modes(0))
    with pytest.raises(ValueError, match="at least one mode"):
        design_shaper("zv", [])
    with pytest.raises(ValueError, match="damping"):
        design_shaper("zv", [(50.0, 1.5)])
    with pytest.raises(ValueError, match="cannot be shaped on this grid"):
        design_shaper("zv", [(2 * math.pi * 200.0, 0.05)])


def _grid_residual(shaper: Shaper, omega: float, damping: float) -> float:
    """The mode w^2 / (s^2 + 2 zeta w s + w^2), ZOH at 3 ms, driven by the shaped unit step:
    the amplitude of its vibration after the shaper's last impulse relative to that of the
    unshaped step started at that impulse (V's normalisation). After the last input change
    the response is 1 + Re(c p^k) exactly (p the sampled pole): c fitted by least squares."""
    mode = control.c2d(control.tf([omega**2], [1.0, 2 * damping * omega, omega**2]), DT)
    pole = complex(max(mode.poles(), key=lambda p: p.imag))
    n, last = 300, shaper.ticks[-1]
    k = np.arange(n - last)

    def amplitude(u: np.ndarray) -> float:
        _, y = control.forced_response(mode, np.arange(n) * DT, u)
        basis = np.column_stack([(pole**k).real, (pole**k).imag])
        coef, *_ = np.linalg.lstsq(basis, y[last:] - 1.0, rcond=None)
        return float(np.hypot(*coef))

    delayed = np.r_[np.zeros(last), np.ones(n - last)]
    return amplitude(np.convolve(np.ones(n), shaper.taps())[:n]) / amplitude(delayed)


@pytest.mark.parametrize("payload", [0, 380])
def test_ei_leaves_vtol_at_the_design_frequency_on_the_sampled_grid(payload):
    """Singhose's EI, Vtol 5 %: each mode's own EI, simulated on the 3 ms grid, leaves 5 %
    (+-1e-6) of the vibration at the design frequency; with the mode 20 % off either way it
    still leaves at most 5 % where ZVD leaves more (measured ZVD 6.2..8.6 %, EI 1.6..4.1 %)."""
    for w, z in modes(payload):
        ei, zvd = (design_shaper(kind, [(w, z)]) for kind in ("ei", "zvd"))
        assert min(ei.amplitudes) >= 0.0 and sum(ei.amplitudes) == pytest.approx(1.0)
        assert _grid_residual(ei, w, z) == pytest.approx(EI_VTOL, abs=1e-6)
        assert residual(ei, w, z) == pytest.approx(EI_VTOL, abs=1e-9)
        for scale in (0.8, 1.2):
            assert _grid_residual(ei, w * scale, z) <= EI_VTOL
            assert _grid_residual(zvd, w * scale, z) > EI_VTOL


def _band(shaper: Shaper, omega: float, damping: float, vtol: float = EI_VTOL) -> tuple:
    """The frequencies (relative to omega) around omega where V <= vtol (+1e-6: EI's V is
    vtol at omega itself): (low, high)."""
    ratios = np.linspace(0.5, 1.5, 1001)
    ok = [residual(shaper, omega * r, damping) <= vtol + 1e-6 for r in ratios]
    low = high = int(np.argmin(abs(ratios - 1.0)))
    assert ok[low]
    while low > 0 and ok[low - 1]:
        low -= 1
    while high < len(ratios) - 1 and ok[high + 1]:
        high += 1
    return float(ratios[low]), float(ratios[high])


def test_ei_is_more_insensitive_than_zvd_and_zvd_than_zv():
    """Width of the 5 % insensitivity band (V <= 5 %, relative frequency) of each mode's own
    shaper, every mode of Tables 2-2/2-3 at 0 g and 380 g. Measured: ZV 0.068..0.076
    (0.96..1.04), ZVD 0.31..0.34 (0.83..1.18), EI 0.43..0.48 (0.77..1.25), as the
    textbook's ordering (undamped: ZV 0.06, ZVD 0.28, EI 0.40); EI's at least 1.3x ZVD's."""
    for payload in (0, 380):
        for w, z in modes(payload):
            widths = {}
            for kind in ("zv", "zvd", "ei"):
                low, high = _band(design_shaper(kind, [(w, z)]), w, z)
                assert low < 1.0 < high < 1.5
                widths[kind] = high - low
            assert 0.06 < widths["zv"] < 0.08
            assert 0.30 < widths["zvd"] < 0.35
            assert 0.42 < widths["ei"] < 0.50
            assert widths["ei"] > 1.3 * widths["zvd"]


@pytest.mark.parametrize("kind", ["zv", "zvd", "ei"])
def test_shaper_for_a_model_shapes_its_distinct_modes(kind):
    """A thesis model's five modes (base and second gauge) are three or four distinct ones
    (0 g: 8.5 Hz in both gauges, 22 / 21 Hz within 5 %; 380 g: 7.5 / 8.0 Hz kept apart);
    every one of the five is left under 5 % by ZV / ZVD (mode 2 % from the merged one) and
    EI, simulated on the grid. An identified model (any PayloadModel) works the same way."""
    for payload in (0, 380):
        model = payload_model(payload)
        distinct = model_modes(model)
        assert len(distinct) == (3 if payload == 0 else 4)
        shaper = shaper_for_model(kind, model)
        assert shaper == design_shaper(kind, distinct)
        for w, z in modes(payload):
            assert _grid_residual(shaper, w, z) <= EI_VTOL
    identified = dataclasses.replace(
        payload_model(0),
        base_modes=(Mode(9.1, 0.3, 0.05, "identified"),),
        second_modes=(Mode(9.0, -0.4, 0.07, "identified"), Mode(24.0, 0.2, 0.08, "identified")),
    )
    assert [round(w / (2 * math.pi), 2) for w, _ in model_modes(identified)] == [9.05, 24.0]
    assert [z for _, z in model_modes(identified)] == [0.05, 0.08]
