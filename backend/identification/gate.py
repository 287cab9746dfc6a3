"""The quality gate of a strain identification: is a mode fit good enough to be a model?

An analysis that runs to the end can still return garbage (the rigid gears of
the thesis's Eq 2-20…2-23 leave a zero-mean multisine's beam undriven, and the fit then
puts two modes at 28.2 / 28.4 Hz that cancel each other). `strain_reasons` says why a fit
fails, one sentence per reason naming the output, the mode and the number; no reason
means it passes. Per output (G_2 base strain, G_3 second strain):

- fit: the median point's fit, 100 (1 - median |G_model / G - 1|)
  (`Goodness.median_fit_percent`), below `min_fit_percent` (default 90 %). The median,
  not the rms of `Goodness.fit_percent`: on a good default multisine (backlash off, every
  mode within 0.3 %) the seven lines below 5 Hz, about 0.4 A each, are bent by the 0.22 A
  Coulomb friction, which leaves the rms fit at 84 % and the median at 96.6 %; the garbage
  fits of the rigid gears have a median fit of 12 % or less.
- a mode pair that cancels, either of two kinds:
  - two modes whose frequencies lie within CANCEL_SPACING (5 %) of the higher one, with
    gains of opposite sign whose sum is under CANCEL_RESIDUE (10 %) of the larger gain:
    together they add little to the response (what the data support), each gain alone is
    meaningless, two of the model's modes describe one feature (a beam's modes lie a
    factor 2.5 apart; the thesis's opposite-sign G_3 modes 8.5 / 21 Hz are no pair);
  - a mode's pole and a zero of the fitted G closer than PZ_DISTANCE (5 % of the pole's
    magnitude), a near pole-zero cancellation: a mode of almost no gain, a dipole the data
    do not support (every thesis model and good fit: 14 % or more; the rigid gears'
    multisine rounded to float32, as the app stores a run: a 24.3 Hz mode of gain -0.027,
    1.6 %).
- a mode outside the swept band, below the lowest or above the highest excitation
  frequency: no point constrains it.
- more than MAX_CLIPPED_FRACTION (a third) of the points clipped at the A/D limit: the
  fit rests on the few points left.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from backend.identification.analysis import StrainIdentification
    from backend.identification.fitting import ModesFit

DEFAULT_MIN_FIT_PERCENT = 90.0
"""The lowest median-point fit of an output that passes [%]."""
CANCEL_SPACING = 0.05
"""Two modes this close in frequency (relative to the higher) may cancel."""
CANCEL_RESIDUE = 0.1
"""A close opposite-sign pair cancels when |A_i + A_j| is below this share of max |A|."""
PZ_DISTANCE = 0.05
"""A mode's pole and a zero of G this close (relative to |pole|) cancel."""
MAX_CLIPPED_FRACTION = 1.0 / 3.0
"""The largest share of an output's points that may be clipped."""

OUTPUTS = ("base strain G_2", "second strain G_3")


def modes_reasons(
    output: str,
    fit: ModesFit,
    frequency_hz: Sequence[float],
    valid: Sequence[bool],
    min_fit_percent: float = DEFAULT_MIN_FIT_PERCENT,
) -> list[str]:
    """Why one output's mode fit fails the gate (empty: it passes).

    `frequency_hz`: every excitation frequency of the experiment, `valid`: False where the
    output clipped (as `FrequencyResponse.valid`)."""
    reasons = []
    fit_percent = fit.goodness.median_fit_percent
    if not fit_percent >= min_fit_percent:
        reasons.append(
            f"{output}: the fit is {fit_percent:.1f} % (median point), below the"
            f" {min_fit_percent:g} % threshold."
        )
    modes = fit.modes
    for i, a in enumerate(modes):
        for j in range(i + 1, len(modes)):
            b = modes[j]
            close = abs(a.frequency_hz - b.frequency_hz) <= CANCEL_SPACING * max(
                a.frequency_hz, b.frequency_hz
            )
            total = a.gain + b.gain
            if (
                close
                and a.gain * b.gain < 0.0
                and abs(total) < CANCEL_RESIDUE * max(abs(a.gain), abs(b.gain))
            ):
                reasons.append(
                    f"{output}: modes {i + 1} and {j + 1} at {a.frequency_hz:.1f} and"
                    f" {b.frequency_hz:.1f} Hz cancel each other (gains {a.gain:+.3g} and"
                    f" {b.gain:+.3g} sum to {total:+.3g}): two modes fitted to one feature."
                )
    zeros = fit.sys().zeros()
    for i, m in enumerate(modes if len(zeros) else ()):
        w = m.omega
        pole = complex(-m.damping * w, w * math.sqrt(max(1.0 - m.damping**2, 0.0)))
        zero = zeros[np.argmin(np.abs(zeros - pole))]
        distance = abs(zero - pole) / abs(pole)
        if distance < PZ_DISTANCE:
            reasons.append(
                f"{output}: mode {i + 1} at {m.frequency_hz:.1f} Hz (gain {m.gain:+.3g}) is"
                f" cancelled by a zero at {abs(zero) / (2.0 * math.pi):.1f} Hz"
                f" ({100.0 * distance:.1f} % apart): a mode the data do not support."
            )
    low, high = float(np.min(frequency_hz)), float(np.max(frequency_hz))
    for i, m in enumerate(modes):
        if not low <= m.frequency_hz <= high:
            reasons.append(
                f"{output}: mode {i + 1} at {m.frequency_hz:.1f} Hz lies outside the swept"
                f" band {low:.3g}–{high:.3g} Hz."
            )
    clipped = int(np.count_nonzero(~np.asarray(valid, bool)))
    if clipped > MAX_CLIPPED_FRACTION * len(valid):
        reasons.append(
            f"{output}: {clipped} of {len(valid)} points clipped at the A/D limit (more"
            " than a third)."
        )
    return reasons


def strain_reasons(
    r: StrainIdentification, min_fit_percent: float = DEFAULT_MIN_FIT_PERCENT
) -> list[str]:
    """Why a strain or multisine identification fails the gate, G_2 then G_3."""
    check_threshold(min_fit_percent)
    f = r.response.frequency_hz
    return [
        reason
        for output, fit, valid in zip(OUTPUTS, (r.base, r.second), r.response.valid, strict=True)
        for reason in modes_reasons(output, fit, f, valid, min_fit_percent)
    ]


def check_threshold(min_fit_percent: float) -> None:
    """ValueError unless the threshold is a percentage in [0, 100]."""
    if not 0.0 <= min_fit_percent <= 100.0:
        raise ValueError(f"min_fit_percent must be in 0..100 %, got {min_fit_percent!r}")
