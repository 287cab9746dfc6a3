"""The fast friction ramps (commissioning's, 26 s) find breakaway and kinetic currents as
accurately as the slow thesis ramps (164 s) on the default simulator."""

from __future__ import annotations

import pytest

from backend.app.identify import DEFAULTS, FAST
from backend.identification.analysis import identify_friction
from backend.identification.driver import run_plan
from backend.identification.plans import RampPlan
from hardware.params import FRICTION, payload_model
from hardware.plant import Plant, PlantOptions

TOLERANCE_A = 0.006
"""What the slow ramp holds to on the default simulator (its errors: 0.4 mA or less)."""


def _ramp(parameters: dict) -> tuple[RampPlan, float]:
    return (
        RampPlan(parameters["peak_a"], parameters["rate_a_per_s"], parameters["rest_s"]),
        parameters["settle_s"],
    )


def test_fast_ramp_lasts_at_most_30_s() -> None:
    fast, _ = _ramp(DEFAULTS["friction"] | FAST["friction"])
    slow, _ = _ramp(DEFAULTS["friction"])
    assert fast.n_ticks * fast.dt <= 30.0
    assert slow.n_ticks * slow.dt > 150.0


@pytest.mark.parametrize("payload_g", [75, 380])
def test_fast_ramp_as_accurate_as_slow(payload_g: int) -> None:
    plan, settle_s = _ramp(DEFAULTS["friction"] | FAST["friction"])
    plant = Plant(payload_model(payload_g), options=PlantOptions(), seed=3)
    found = identify_friction(run_plan(plan, plant), settle_s)
    assert found.breakaway_a == pytest.approx(FRICTION.breakaway_a, abs=TOLERANCE_A)
    assert found.kinetic_a == pytest.approx(FRICTION.kinetic_a, abs=TOLERANCE_A)
    # One direction alone is noisier (380 g: 9 mA at worst); their mean is the result.
    for direction in found.directions:
        assert direction.kinetic_a == pytest.approx(FRICTION.kinetic_a, abs=2.5 * TOLERANCE_A)


def test_slow_ramp_keeps_its_accuracy() -> None:
    plan, settle_s = _ramp(DEFAULTS["friction"])
    found = identify_friction(run_plan(plan, Plant(payload_model(150), seed=2)), settle_s)
    assert found.breakaway_a == pytest.approx(FRICTION.breakaway_a, abs=0.002)
    assert found.kinetic_a == pytest.approx(FRICTION.kinetic_a, abs=0.002)
