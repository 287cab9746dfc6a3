"""The quality gate of a strain fit, on real fits of the simulator."""

import dataclasses
import re

import numpy as np
import pytest
from garbage_gears import (
    CANCELLATION,
    GARBAGE_DELAY,
    GARBAGE_PLAN,
    assert_garbage_reasons,
    garbage_run,
)

from backend.identification.analysis import identify_strain
from backend.identification.driver import run_plan
from backend.identification.fitting import Mode
from backend.identification.gate import (
    DEFAULT_MIN_FIT_PERCENT,
    check_threshold,
    modes_reasons,
    strain_reasons,
)
from hardware.params import PAYLOADS
from hardware.plant import Plant, PlantOptions


@pytest.fixture(scope="module")
def garbage():
    return identify_strain(garbage_run(), GARBAGE_PLAN, delay_samples=GARBAGE_DELAY)


@pytest.fixture(scope="module")
def good():
    """The same multisine on the gears with backlash off: every mode of Table 2-2 / 2-3
    within 0.3 %."""
    s = run_plan(GARBAGE_PLAN, Plant(0, options=PlantOptions(backlash=False), seed=4))
    return identify_strain(s, GARBAGE_PLAN, delay_samples=0)


def test_the_rigid_gears_multisine_is_rejected_naming_the_cancelling_pair(garbage):
    """The issue's garbage (base-strain modes 28.2 / 28.4 / 45.9 Hz; on this LAPACK build a
    22.4 Hz pair, tests/garbage_gears.py): rejected, each output's fit named, and the pair
    that cancels named by the fitted modes' own frequencies and gains."""
    assert garbage.base.goodness.fit_percent < -200.0
    reasons = strain_reasons(garbage)
    assert_garbage_reasons(reasons)
    pair = re.fullmatch(
        r"base strain G_2: modes (\d) and (\d) at ([\d.]+) and ([\d.]+) Hz cancel each other"
        r" \(gains (\S+) and (\S+) sum to (\S+)\): two modes fitted to one feature\.",
        reasons[1],
    )
    assert pair, reasons[1]
    a, b = (garbage.base.modes[int(pair[i]) - 1] for i in (1, 2))
    assert (f"{a.frequency_hz:.1f}", f"{b.frequency_hz:.1f}") == (pair[3], pair[4])
    assert (f"{a.gain:+.3g}", f"{b.gain:+.3g}") == (pair[5], pair[6])
    assert abs(a.gain + b.gain) < 0.05 * max(abs(a.gain), abs(b.gain))


def test_a_mode_cancelled_by_a_zero_is_named(good):
    """A mode of almost no gain added to the good fit (the float32 garbage of an earlier
    LAPACK build: 24.3 Hz, gain -0.0267) puts a zero of G next to its pole: named."""
    spurious = Mode(24.3, 0.05, -0.0267)
    fit = dataclasses.replace(good.base, modes=(*good.base.modes, spurious))
    f = good.response.frequency_hz
    reasons = modes_reasons("base strain G_2", fit, f, np.ones(len(f), bool), 0.0)
    assert len(reasons) == 1 and CANCELLATION.fullmatch(reasons[0]), reasons
    assert reasons[0].startswith(
        f"base strain G_2: mode {len(fit.modes)} at 24.3 Hz (gain -0.0267) is cancelled by a zero"
    )


def test_no_thesis_model_has_a_mode_cancelled_by_a_zero(good):
    """Tables 2-1…2-3, every payload: the nearest zero of G_2, G_3 is 14 % of a pole or
    more away, as on the good fit."""
    f = good.response.frequency_hz
    for model in PAYLOADS.values():
        for table in (model.base_modes, model.second_modes):
            modes = tuple(Mode(m.frequency_hz, m.damping, m.gain) for m in table)
            fit = dataclasses.replace(good.base, modes=modes)
            assert modes_reasons("G", fit, f, np.ones(len(f), bool), 0.0) == []


def test_a_mode_fitted_beyond_the_sweep_is_named():
    """The same run fitted at delay 0: G_3's second mode lands at 90 Hz, above the 60 Hz
    the multisine reaches."""
    result = identify_strain(garbage_run(), GARBAGE_PLAN, delay_samples=0)
    assert (
        "second strain G_3: mode 2 at 90.0 Hz lies outside the swept band 0.5–60 Hz."
        in strain_reasons(result)
    )


def test_a_good_fit_passes_though_friction_bends_its_lowest_lines(good):
    """The gate's fit is the median point's: the rms fit of this good multisine is below
    90 % (its lines below 5 Hz, about 0.4 A each, are bent by the 0.22 A Coulomb
    friction), the median point fits within 5 %."""
    for fit, table in (
        (good.base, PAYLOADS[0].base_modes),
        (good.second, PAYLOADS[0].second_modes),
    ):
        got = [m.frequency_hz for m in fit.modes]
        assert got == pytest.approx([m.frequency_hz for m in table], rel=0.003)
        assert fit.goodness.fit_percent < DEFAULT_MIN_FIT_PERCENT < 95.0
        assert fit.goodness.median_fit_percent > 95.0
    assert strain_reasons(good) == []


def test_the_threshold_is_the_caller_s(good):
    fit = good.base.goodness.median_fit_percent
    reasons = strain_reasons(good, min_fit_percent=99.0)
    assert reasons[0] == (
        f"base strain G_2: the fit is {fit:.1f} % (median point), below the 99 % threshold."
    )
    assert len(reasons) == 2 and reasons[1].startswith("second strain G_3: the fit is")
    for bad in (-1.0, 100.5, float("nan")):
        with pytest.raises(ValueError, match=r"min_fit_percent must be in 0\.\.100 %"):
            check_threshold(bad)


def test_more_than_a_third_of_the_points_clipped_is_named(good):
    """A third of the points clipped passes, one more is named."""
    f = good.response.frequency_hz
    valid = np.ones(len(f), bool)
    valid[: len(f) // 3] = False
    assert modes_reasons("base strain G_2", good.base, f, valid) == []
    valid[len(f) // 3] = False
    assert modes_reasons("base strain G_2", good.base, f, valid) == [
        "base strain G_2: 21 of 60 points clipped at the A/D limit (more than a third)."
    ]


def test_only_close_opposite_pairs_whose_gains_cancel_are_a_cancelling_pair(good):
    """The thesis's G_3 (8.5 Hz at -0.4975, 21 Hz at +0.2547) has opposite signs, far
    apart; close modes of one sign, or of opposite signs that do not cancel, are no pair
    (two modes 2.5 % apart put a zero between them: the pole-zero rule names those)."""
    f, valid = good.response.frequency_hz, good.response.valid[1]

    def pairs(*modes: Mode) -> list[str]:
        fit = dataclasses.replace(good.second, modes=modes)
        return [r for r in modes_reasons("G_3", fit, f, valid) if "cancel each other" in r]

    thesis = PAYLOADS[0].second_modes
    assert pairs(*(Mode(m.frequency_hz, m.damping, m.gain) for m in thesis)) == []
    assert pairs(Mode(20.0, 0.05, 1.0), Mode(20.5, 0.05, 1.0)) == []
    assert pairs(Mode(20.0, 0.05, 1.0), Mode(20.5, 0.05, -0.5)) == []
    assert pairs(Mode(20.0, 0.05, 1.0), Mode(22.0, 0.05, -0.95)) == []
    assert pairs(Mode(20.0, 0.05, 1.0), Mode(20.5, 0.05, -0.95)) == [
        "G_3: modes 1 and 2 at 20.0 and 20.5 Hz cancel each other (gains +1 and -0.95 sum"
        " to +0.05): two modes fitted to one feature."
    ]
