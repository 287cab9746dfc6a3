"""Property tests of the pure layers (Hypothesis): for any finite measurement every
controller of the registry, alone, dithered and pre-filtered, returns a finite current
within the limit, the simulator never leaves the current limit or produces a NaN whatever
finite current it is commanded, and every fit refuses degenerate frequency responses."""

import math
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from backend.control.base import MEASUREMENT_BOUND
from backend.control.registry import CONTROLLERS, build_controller
from backend.identification.fitting import fit_first_order, fit_modes, fit_second_order
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S
from hardware.plant import BatchPlant, Plant, PlantOptions

ANY_FINITE = st.floats(allow_nan=False, allow_infinity=False)
EXTREMES = st.sampled_from([sys.float_info.max, 1e306, MEASUREMENT_BOUND, 5e-324, 0.0])
FINITE = st.one_of(
    ANY_FINITE, st.builds(lambda v, sign: sign * v, EXTREMES, st.sampled_from([-1, 1]))
)
"""Every finite double, subnormals included, with the largest (where inf - inf used to give a
NaN) and the clamping bound drawn often."""
SAMPLE = st.lists(FINITE, min_size=5, max_size=5)
SAMPLES = st.lists(SAMPLE, min_size=1, max_size=40)
CONFIGS = [
    (name, extra)
    for name in CONTROLLERS
    for extra in ({}, {"dither_a": 0.35, "dither_hz": 11.0}, {"prefilter": ["angle", "speed"]})
]
LIMITS_A = (MOTOR_CURRENT_LIMIT_A, 1.5)
PROPERTY = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow], database=None
)

# Built once: the LQR's design (dlqr, observer) is the expensive part; `reset` between
# examples gives each sequence a fresh controller.
CONTROLLER_SET = [
    (name, gains, limit, build_controller(name, gains, current_limit_a=limit))
    for name, gains in CONFIGS
    for limit in LIMITS_A
]


@PROPERTY
@given(samples=SAMPLES, which=st.integers(0, len(CONTROLLER_SET) - 1))
def test_every_controller_returns_a_finite_current_within_the_limit(samples, which):
    name, gains, limit, controller = CONTROLLER_SET[which]
    controller.reset()
    sample = np.zeros(5)
    with np.errstate(all="ignore"):  # overflow inside a term is fine; the output must not be
        for values in samples:
            sample[:] = values
            effort = controller.step(sample)
            assert math.isfinite(effort), (name, gains, values, effort)
            assert abs(effort) <= limit, (name, gains, limit, values, effort)


@PROPERTY
@given(values=SAMPLE, repeat=st.integers(1, 400))
def test_a_huge_measurement_held_for_many_ticks_stays_bounded(values, repeat):
    """Integrators, filters and the observer fed the same extreme sample tick after tick."""
    sample = np.asarray(values)
    with np.errstate(all="ignore"):
        for name, gains, limit, controller in CONTROLLER_SET[:: len(LIMITS_A)]:
            controller.reset()
            for _ in range(repeat):
                effort = controller.step(sample)
            assert math.isfinite(effort) and abs(effort) <= limit, (name, gains, values, effort)


PLANT = Plant(0, options=PlantOptions(), seed=1)
BATCH = BatchPlant([0, 75, 150, 380], options=PlantOptions())
CURRENTS = st.lists(ANY_FINITE, min_size=1, max_size=200)


@PROPERTY
@given(currents=CURRENTS)
def test_the_simulator_holds_the_current_limit_and_stays_finite(currents):
    PLANT.reset()
    for current in currents:
        PLANT.step(current)
        assert abs(PLANT.applied_current) <= MOTOR_CURRENT_LIMIT_A, current
        assert np.all(np.isfinite(PLANT.measured)) and np.all(np.isfinite(PLANT.true_outputs))


@PROPERTY
@given(currents=st.lists(st.lists(ANY_FINITE, min_size=4, max_size=4), min_size=1, max_size=100))
def test_the_batch_simulator_holds_the_limit_for_every_payload(currents):
    BATCH.reset()
    for row in currents:
        BATCH.step(np.asarray(row))
        assert np.all(np.abs(BATCH.applied_current_a) <= MOTOR_CURRENT_LIMIT_A), row
        assert np.all(np.isfinite(BATCH.measured)) and np.all(np.isfinite(BATCH.x))


FITS = {
    "first order": (lambda w, h: fit_first_order(w, h, SAMPLE_PERIOD_S), 2),
    "second order": (lambda w, h: fit_second_order(w, h, SAMPLE_PERIOD_S), 3),
    "two modes": (lambda w, h: fit_modes(w / (2.0 * np.pi), h, 2, SAMPLE_PERIOD_S), 6),
}
"""Each fit and its number of parameters (it needs one point more)."""
FLAWS = {
    "too few points": "cannot fit",
    "a NaN or inf": "NaN or infinite",
    "no output at a frequency": "zero points",
    "a frequency twice": "repeat a frequency",
}
GOOD_VALUE = st.floats(1e-6, 1e6) | st.floats(-1e6, -1e-6)


@st.composite
def degenerate(draw):
    """A frequency response (rad/s, complex) with one flaw; the fit; the flaw's message."""
    fit, n_params = FITS[draw(st.sampled_from(sorted(FITS)))]
    n = draw(st.integers(n_params + 1, 40))
    # Frequencies on a 1 mrad/s grid: distinct even after the Hz <-> rad/s round trip.
    grid = draw(st.lists(st.integers(100, 1_000_000), min_size=n, max_size=n, unique=True))
    omega = np.array(sorted(grid)) / 1000.0
    parts = draw(st.lists(st.tuples(GOOD_VALUE, GOOD_VALUE), min_size=n, max_size=n))
    data = np.array([complex(re, im) for re, im in parts])
    flaw = draw(st.sampled_from(sorted(FLAWS)))
    k = draw(st.integers(0, n - 1))
    if flaw == "too few points":
        keep = draw(st.integers(0, n_params))
        omega, data = omega[:keep], data[:keep]
    elif flaw == "a NaN or inf":
        bad = draw(st.sampled_from([math.nan, math.inf, -math.inf]))
        if draw(st.booleans()):
            data[k] = (
                complex(bad, data[k].imag) if draw(st.booleans()) else complex(data[k].real, bad)
            )
        else:
            omega[k] = bad
    elif flaw == "no output at a frequency":
        data[k] = 0.0
    else:
        omega[k] = omega[(k + draw(st.integers(1, n - 1))) % n]
    return fit, omega, data, FLAWS[flaw]


@PROPERTY
@given(case=degenerate())
def test_fits_reject_degenerate_data_with_a_clear_error(case):
    """Any response with too few points, a NaN/inf, a zero point or a repeated frequency
    is refused with the message naming the flaw, for every fit structure."""
    fit, omega, data, message = case
    with pytest.raises(ValueError, match=message):
        fit(omega, data)
