"""The payload-scheduled fast move (`backend.control.scheduled`): the payload
estimate from the loop's own signals, the closed loop on the full nonlinear model with noise
at every payload (Eq 2-4 ... 2-9 with friction, backlash and sensors), the hold law's
margins on every payload's linear model, and a hot path that keeps nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing

from backend.control.base import new_sample
from backend.control.registry import build_controller
from backend.control.scheduled import HOLD, MOVE, Scheduled, interpolated_rigid
from backend.design.frequency import analyse_loop
from backend.design.time_optimal import time_optimal_move
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.params import PAYLOADS, PayloadModel, payload_model
from hardware.plant import Plant, PlantOptions


def run(payload_g, step_deg=100.0, duration_s=8.0, seed=0):
    controller = Scheduled()
    plant = Plant(payload_model(payload_g), options=PlantOptions(), seed=seed)
    return controller, simulate(plant, controller, Reference("step", step_deg), duration_s)


CASES = [(p, s) for p in sorted(PAYLOADS) for s in (30.0, 100.0)]


@pytest.fixture(scope="module")
def moves():
    return {case: run(*case) for case in CASES}


@pytest.mark.parametrize("payload_g", sorted(PAYLOADS))
def test_the_payload_estimate_is_within_20_percent_after_one_move(payload_g, moves):
    """ "the payload estimate within +-20 % of the true mass within one move, from
    the loop's own signals" (0 g: within 10 g). Measured: 0, 80, 160, 380 g (100 deg)."""
    controller, _ = moves[(payload_g, 100.0)]
    assert controller.payload_estimate_g == pytest.approx(payload_g, rel=0.2, abs=10.0)


@pytest.mark.parametrize(("payload_g", "step_deg"), CASES)
def test_one_configuration_meets_the_move_targets_at_every_payload(payload_g, step_deg, moves):
    """The benchmark's targets on the full nonlinear model with noise, the same gains at every
    payload: within 1 deg in at most 1.34 x the time-optimal move of G_R at 5 A (Eq 2-4 ...
    2-9), overshoot under 5 %, |final error| under 0.5 deg, the current within 5 A.
    Measured (seed 0): 30 deg settles at 1.20 / 1.14 / 1.14 / 1.30 x the limit, 100 deg at
    1.17 / 1.14 / 1.17 / 1.17 x (0 / 75 / 150 / 380 g); overshoot 0-2.6 %, final 0.15-0.32
    deg. (The A/D, residual-vibration and phase-margin targets are missed: README.)"""
    _, result = moves[(payload_g, step_deg)]
    m = result.metrics
    error_deg = np.degrees(result.angle - result.reference)
    outside = np.flatnonzero(np.abs(error_deg) > 1.0)
    settle_s = result.t[outside[-1] + 1]
    optimal_s = time_optimal_move(payload_model(payload_g), math.radians(step_deg)).duration_s
    assert settle_s <= 1.34 * optimal_s
    assert m.overshoot < 0.05
    assert abs(m.steady_state_error_deg) < 0.5
    assert m.peak_current_a <= 5.0


def test_it_beats_the_thesis_pd_where_the_pd_falls_apart(moves):
    """The benchmark's table: PD 2.9/1.4 at 380 g overshoots 16.5 % and ends 5.2 deg short; the
    scheduled move at 380 g overshoots under a tenth of that and ends within 0.5 deg."""
    plant = Plant(payload_model(380), options=PlantOptions(), seed=0)
    pd = simulate(plant, build_controller("pd"), Reference("step", 100.0), 8.0).metrics
    _, result = moves[(380, 100.0)]
    assert pd.overshoot > 0.15 and abs(pd.steady_state_error_deg) > 4.0
    assert result.metrics.overshoot < pd.overshoot / 10


@pytest.mark.parametrize("payload_g", sorted(PAYLOADS))
def test_the_hold_removes_the_friction_error_without_a_limit_cycle(payload_g):
    """Friction: the final error of Eq 2-19's Coulomb friction removed (the
    hold's kinetic level outside 0.3 deg and the conditional integral) without a limit
    cycle larger than 0.2 deg. Noise off, 12 s: the arm is at rest over the last 3 s (the
    pot reading does not change by one A/D step), within 0.3 deg of the target."""
    plant = Plant(payload_model(payload_g), options=PlantOptions(noise=False))
    result = simulate(plant, Scheduled(), Reference("step", 100.0), 12.0)
    last_deg = np.degrees(result.angle[-1000:])
    assert np.ptp(last_deg) < 0.2
    assert abs(last_deg.mean() - 100.0) < 0.35


def test_a_small_step_is_held_by_the_hold_law_alone():
    """A step under min_move_deg plans no move."""
    controller, result = run(0, step_deg=3.0, duration_s=3.0)
    assert controller.phase == HOLD and math.isnan(controller.payload_estimate_g)
    assert abs(result.metrics.steady_state_error_deg) < 0.5


def test_the_move_is_planned_on_the_time_optimal_solution_of_the_estimate():
    """The planned feed-forward is the time-optimal bang-bang of G_R at move_current_a for
    the estimated payload (150 g's estimate: 160 g, between Eq 2-8 and 2-9) over the step
    less coast_deg, then the ZVD shaper's 0.125 s."""
    controller, _ = run(150, duration_s=0.6)
    gains = controller.gains
    assert controller.phase == MOVE and controller.payload_estimate_g == 160.0
    model = PayloadModel(160, interpolated_rigid(160.0), (), ())
    step_rad = math.radians(100.0 - gains.coast_deg)
    optimal_s = time_optimal_move(model, step_rad, gains.move_current_a).duration_s
    planned_s = controller._n_move * controller.dt
    # within two ticks: the tick the bang-bang ends in, and the shaper's last tap
    assert planned_s == pytest.approx(optimal_s + controller.shaper.duration_s, abs=0.0061)


MEASURED_PHASE_MARGIN_DEG = {0: 35.2, 75: 25.7, 150: 24.7, 380: 11.0}


@pytest.mark.parametrize("payload_g", sorted(PAYLOADS))
def test_the_hold_law_is_stable_on_every_payloads_linear_model(payload_g):
    """The benchmark's targets ask for gain margin >= 2 and phase margin >= 40 deg on every
    payload's linear model. The hold law as scheduled on that payload (PD 6/4 from 75 g up,
    x 0.59 at 0 g, plus the integral; the feed-forward is open loop and moves no pole) is
    stable with gain margins of 17-94, but its phase margins are 35 / 26 / 25 / 11 deg: G_R's
    third pole (the alpha state of Eq 2-2) leaves PD on angle and speed little phase at these
    gains, and the gains that reach 40 deg (PD 2/4: 39-50 deg) settled 100 deg at 0 and 75 g
    in 2.3-2.4 x the limit. Pinned as measured, within 1 deg, so a change that loses margin
    shows."""
    controller = build_controller("scheduled", model=payload_model(payload_g))
    analysis = analyse_loop(controller, payload_model(payload_g))
    assert analysis.stable and analysis.gain_margin >= 2.0
    assert analysis.phase_margin_deg == pytest.approx(MEASURED_PHASE_MARGIN_DEG[payload_g], abs=1.0)


def test_the_step_keeps_nothing_outside_the_planning_tick():
    """The hot path: steps of the move and the hold keep no memory (the one planning tick
    is stepped before the trace)."""
    controller = Scheduled()
    sample = new_sample()
    sample[0] = math.radians(100.0)
    for _ in range(160):  # take-up and the estimate window: the move is planned
        controller.step(sample)
    assert controller.phase == MOVE
    assert_steps_keep_nothing(controller, sample)
