"""Chapter 3/4 behaviour on the project's simulator (full nonlinear plant unless stated)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy import signal

from backend.control.dither import Dithered
from backend.control.lqr import LQR
from backend.control.pd import PD, PDGains
from backend.control.pid import PID, PIDP
from backend.control.registry import CONTROLLERS, build_controller
from backend.control.vssmc import VSSMC
from backend.design.pd_gains import LINEAR, NONLINEAR, gain_axis, optimise_pd
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.params import payload_model
from hardware.plant import Plant


def run(controller, step_deg=100.0, duration_s=6.0, model=0, options=NONLINEAR):
    plant = Plant(model, options=options)
    return simulate(plant, controller, Reference("step", step_deg), duration_s)


def error_deg(result, after_s):
    return np.abs(np.degrees(result.reference - result.angle)[result.t > after_s])


@pytest.mark.parametrize("step_deg", [100.0, 60.0])
def test_conditional_integral_removes_the_friction_error(step_deg):
    """Equal rigid gains 2.9 / 1.2 (Figure 3-20), 30 s. PD alone stops ~4 deg short; the
    conditional I brings the mean error of the last 10 s under a third of that, leaving a
    stick-slip limit cycle below 2 deg (thesis Fig 3-14: 'small limit cycles')."""
    pd = error_deg(run(PD(PDGains(2.9, 1.2)), step_deg, 30.0), 20.0)
    pid = error_deg(run(PID(), step_deg, 30.0), 20.0)
    assert pd.mean() > 3.0
    assert pid.mean() < pd.mean() / 3.0
    assert pid.max() < 2.0


def test_dither_reduces_the_steady_state_error_of_a_30_deg_step():
    """PD 2.9 / 1.4 with and without 0.35 A, 11 Hz (Figure 3-16)."""
    plain = error_deg(run(PD(PDGains(2.9, 1.4)), 30.0, 10.0), 8.0).mean()
    dithered = error_deg(run(Dithered(PD(PDGains(2.9, 1.4))), 30.0, 10.0), 8.0).mean()
    assert plain > 1.0
    assert dithered < plain / 4.0


def test_pidp_lowers_strain_peaks_and_rms_against_pid():
    """Equal rigid-body gains (2.9 / 1.2 / Ki 1.5); Figures 3-22, 3-23."""
    pid, pidp = run(PID()), run(PIDP())
    for name in ("base_strain", "second_strain"):
        a, b = getattr(pid, name), getattr(pidp, name)
        assert np.abs(b).max() < np.abs(a).max()
        assert np.sqrt(np.mean(b**2)) < np.sqrt(np.mean(a**2))


def test_lqr_settles_the_8_hz_component_sooner_than_pidp():
    """On the plant the LQR was designed for - the first modes only (Eq 4-3), linear - the
    6-11 Hz band of the second strain stays under 5 % of PIDP's peak from ~0.25 s with LQR
    and ~0.63 s with PIDP (Figure 4-3), and its peak is less than half. (On the full model
    the thesis's LQR is unstable: tests/test_design_lqr.py.)"""
    model = payload_model(0)
    model = dataclasses.replace(
        model, base_modes=model.base_modes[:1], second_modes=model.second_modes[:1]
    )
    sos = signal.butter(2, [6.0, 11.0], btype="bandpass", fs=1 / 0.003, output="sos")
    bands = {
        name: (r.t, signal.sosfilt(sos, r.second_strain))
        for name, r in (
            ("lqr", run(LQR(), model=model, options=LINEAR)),
            ("pidp", run(PIDP(), model=model, options=LINEAR)),
        )
    }
    level = 0.05 * np.abs(bands["pidp"][1]).max()
    settled = {k: t[np.nonzero(np.abs(x) > level)[0][-1]] for k, (t, x) in bands.items()}
    assert settled["lqr"] < 0.6 * settled["pidp"]
    assert np.abs(bands["lqr"][1]).max() < 0.5 * np.abs(bands["pidp"][1]).max()


def test_unsaturated_vssmc_needs_far_more_than_5_a():
    """Eq 4-6/4-7 on the linear model with the limit lifted: hundreds of amps (Fig 4-8),
    while the rigid body settles within about a second (Fig 4-5)."""
    unlimited = dataclasses.replace(LINEAR, current_limit=False)
    result = run(VSSMC(current_limit_a=math.inf), options=unlimited)
    assert result.metrics.peak_current_a > 100.0
    assert result.metrics.settling_time_s < 1.5


@pytest.mark.parametrize("name", CONTROLLERS)
def test_no_controller_exceeds_the_limit_in_closed_loop(name):
    result = run(build_controller(name, {"dither_a": 0.35}), duration_s=3.0)
    assert np.abs(result.effort).max() <= 5.0


def test_pd_optimum_lies_on_the_current_limit_near_2_9_1_4():
    """Sec 3.1 on the grid of `flexlab design pd --payload 0 --step-deg 100 --linear`:
    50 x 50 points, Kp 0.1 … 5 (step 0.1), Kd 0.06 … 3 (step 0.06), linear 0 g model.

    The first tick's effort is Kp r, so the limit caps Kp at 5 A / 1.745 rad = 2.865 and
    the feasible minimum sits on the largest grid Kp below that, 2.8: its peak current lies
    within one Kp step of the boundary, 5 - 0.1 * 1.745 = 4.83 A <= peak <= 5 A (4.89 A).
    The thesis prints 2.9 / 1.4 to one decimal (+-0.05) from a grid it does not give, so
    each gain is held to 0.05 plus one grid step of ours: Kp within 0.15 of 2.9, Kd within
    0.11 of 1.4 (we get 2.8 / 1.5). The valley is flat along Kd: the grid Kd nearest 1.4
    (1.38) costs under 3 % more IAE (2.4 %). IAE about 30 % below PD 1.3 / 0.62 (31 %)."""
    kp, kd = gain_axis(5.0, 50), gain_axis(3.0, 50)
    surface = optimise_pd(kp=kp, kd=kd, options=LINEAR)
    best = surface.best
    step_rad = np.radians(100.0)
    assert best.kp == kp[kp * step_rad <= 5.0].max()
    assert not surface.feasible[kp * step_rad > 5.0].any()  # above the limit: infeasible
    assert 5.0 - 0.1 * step_rad <= best.peak_current_a <= 5.0
    assert best.kp == pytest.approx(2.9, abs=0.05 + 0.1)
    assert best.kd == pytest.approx(1.4, abs=0.05 + 0.06)
    row, near = list(kp).index(best.kp), np.argmin(np.abs(kd - 1.4))
    assert surface.iae[row, near] < 1.03 * best.iae
    reference = optimise_pd(kp=[1.3], kd=[0.62], options=LINEAR).iae[0, 0]
    assert best.iae / reference == pytest.approx(0.70, abs=0.05)
