"""Property tests of the pure layers (Hypothesis): for any finite measurement every
controller of the registry, alone, dithered and pre-filtered, returns a finite current
within the limit, and the simulator never leaves the current limit or
produces a NaN whatever finite current it is commanded."""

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


OMEGA = np.linspace(1.0, 50.0, 20)
RESPONSE = 1.0 / (1j * OMEGA + 3.0)
DEGENERATE = {
    "no points": (OMEGA[:0], RESPONSE[:0], "cannot fit"),
    "one point": (OMEGA[:1], RESPONSE[:1], "cannot fit"),
    "a NaN": (OMEGA, np.where(np.arange(20) == 3, np.nan, RESPONSE), "NaN or infinite"),
    "an infinite frequency": (np.where(OMEGA > 40, np.inf, OMEGA), RESPONSE, "NaN or infinite"),
    "no output": (OMEGA, 0.0 * RESPONSE, "zero points"),
    "one frequency repeated": (np.full(20, 5.0), RESPONSE, "repeat a frequency"),
}


@pytest.mark.parametrize("fit", [fit_first_order, fit_second_order, "modes"])
@pytest.mark.parametrize("case", DEGENERATE)
def test_fits_reject_degenerate_data_with_a_clear_error(fit, case):
    omega, data, message = DEGENERATE[case]
    with pytest.raises(ValueError, match=message):
        if fit == "modes":
            fit_modes(omega / (2.0 * np.pi), data, 2, SAMPLE_PERIOD_S)
        else:
            fit(omega, data, SAMPLE_PERIOD_S)
