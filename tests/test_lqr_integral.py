"""The LQR's optional conditional integral (Sec 3.1's conditional I on Eq 4-5's K): ki 0 is
the thesis's LQR bit for bit; the integral runs inside its window and stops while saturated;
the linear analysis (pre-flight, margins) sees it; with the recommended ki and window the
default simulator's 60 and 100 deg steps at 0 g (5 s, through the worker's loop core, its
oscillation watchdog on) end within 2 deg, where Eq 4-5's K alone stops 7.8 and 3.8 deg
short (tests/test_lqr_rig.py). Figures to test-output/lqr-integral-figures.json.
"""

import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing
from test_lqr_rig import STEPS_DEG, step_run, write_figures

from backend.app.preflight import STABLE, UNSTABLE, preflight
from backend.control.base import ANGLE, REFERENCE, new_sample
from backend.control.lqr import LQR, OBSERVERS, RECOMMENDED_KI, LQRGains
from backend.control.registry import build_controller
from backend.design.frequency import analyse_loop
from hardware.params import payload_model
from hardware.plant import PlantOptions

WINDOW_RAD = LQRGains(K=(0.0,) * 9).e_window_rad
RUNS = {
    "lqr": ("lqr", {}),
    "lqr+i": ("lqr", {"ki": RECOMMENDED_KI, "e_window_rad": WINDOW_RAD}),
    "pidp": ("pidp", {}),
}


@pytest.mark.parametrize("observer", OBSERVERS)
def test_ki_zero_is_eq_4_5s_lqr_bit_for_bit(observer):
    """With ki 0 (the default, any window) every effort is exactly the saturated -K X of
    the nine state terms, the integral term stays 0.0, and the linear form has no extra
    state. (Against the code before the integral, commit 19ef6f5: 3000 efforts of each
    observer identical byte for byte.)"""
    rng = np.random.default_rng(5)
    samples = rng.normal(scale=[1.0, 0.5, 2.0, 0.3, 0.3], size=(3000, 5))
    default = build_controller("lqr", {"observer": observer})
    wide = build_controller("lqr", {"observer": observer, "ki": 0.0, "e_window_rad": 1.0})
    for s in samples:
        u = default.step(s)
        assert u == default.saturate(float(default.terms[:9].sum())) and default.terms[9] == 0.0
        assert np.float64(wide.step(s)).tobytes() == np.float64(u).tobytes()
    with_integral = build_controller("lqr", {"observer": observer, "ki": 1.0})
    assert with_integral.linear_system().nstates == default.linear_system().nstates + 1


def _error_sample(e_rad):
    s = new_sample()
    s[REFERENCE], s[ANGLE] = e_rad, 0.0
    return s


def test_the_integral_runs_inside_its_window_and_stops_while_saturated():
    """Sec 3.1's rules, PID's code: I += ki e dt while |e| < window, frozen outside, no
    wind-up while the effort is saturated the way the error pushes."""
    lqr = build_controller("lqr", {"ki": 2.0, "e_window_rad": 0.1})
    for _ in range(100):
        lqr.step(_error_sample(0.05))
    inside = lqr.terms[9]
    assert inside == pytest.approx(100 * 2.0 * 0.05 * 0.003)
    for _ in range(100):
        lqr.step(_error_sample(0.5))
    assert lqr.terms[9] == inside
    lqr.reset()
    assert lqr.terms[9] == 0.0
    saturating = LQR(current_limit_a=0.01)
    saturating.set_gains(LQRGains(saturating.gains.K, ki=50.0, e_window_rad=1.0))
    for _ in range(200):
        assert saturating.step(_error_sample(0.5)) == 0.01
    assert saturating.terms[9] == 0.0  # -K X alone saturates: no wind-up


def test_the_integrals_step_allocates_nothing_that_stays():
    """The loop's hot path with the integral running (inside its window): as without it,
    3000 steps keep no more than 300 steps' tracer bytes, peak under 2 KiB."""
    controller = build_controller("lqr", RUNS["lqr+i"][1])
    sample = _error_sample(0.05)
    controller.step(sample)
    assert_steps_keep_nothing(controller, sample)
    assert controller.terms[9] > 0.0


def test_the_pre_flight_judges_the_loop_with_the_integral_running():
    """The full 0 g model G_L, ZOH 3 ms (as tests/test_lqr_observer.py): Eq 4-5's K gain
    margin 1.66, phase margin 47.2 deg; with the recommended ki 2.0 the gain margin is
    unchanged (the integral acts below the crossover) and the phase margin 21.0 +- 0.5 deg,
    more than PIDP's with the thesis's gains (14.0); ki 5 is predicted unstable and
    refused."""
    model = payload_model(0)
    plain = analyse_loop(build_controller("lqr"), model)
    chosen = analyse_loop(build_controller("lqr", RUNS["lqr+i"][1]), model)
    pidp = analyse_loop(build_controller("pidp"), model)
    assert plain.phase_margin_deg == pytest.approx(47.2, abs=0.5)
    assert chosen.stable and chosen.gain_margin == pytest.approx(plain.gain_margin, rel=1e-3)
    assert chosen.phase_margin_deg == pytest.approx(21.0, abs=0.5)
    assert chosen.phase_margin_deg >= pidp.phase_margin_deg
    ok = preflight("lqr", RUNS["lqr+i"][1], model, "thesis:0")
    assert ok.verdict == STABLE
    refused = preflight("lqr", {"ki": 5.0}, model, "thesis:0")
    assert refused.verdict == UNSTABLE and refused.refused


@pytest.fixture(scope="module")
def runs():
    options = PlantOptions()
    results = {
        f"{c} {step:g}": step_run(options, c, step, RUNS) for c in RUNS for step in STEPS_DEG
    }
    model = payload_model(0)
    for c, (name, gains) in RUNS.items():
        results[f"{c} gain margin"] = analyse_loop(build_controller(name, gains), model).gain_margin
    write_figures("lqr-integral-figures.json", results)
    return results


@pytest.mark.parametrize("step", STEPS_DEG)
def test_with_the_recommended_integral_the_lqr_reaches_the_setpoint(runs, step):
    """The acceptance on the default simulator (lubricated gear, friction Eq 2-19,
    noise), 5 s steps at 0 g: |final error| <= 2 deg, the watchdog never trips, 6-11 Hz RMS
    of the second strain from 0.5 s below PIDP's, 20-24 Hz over the run still there.
    Measured [deg, mV] at 60/100 deg, ki 0 -> 2.0: final 7.82 -> -0.71 / 3.76 -> 0.26
    (held to 20 s); 8 Hz 6.7 -> 5.5 / 9.7 -> 7.4 (PIDP 28.1 / 32.4); 22 Hz 72 / 95 both."""
    plain, chosen, pidp = (runs[f"{c} {step:g}"] for c in RUNS)
    assert plain["final_error_deg"] > 2.0  # without the integral it stops short
    assert chosen["completed"] and pidp["completed"]
    assert abs(chosen["final_error_deg"]) <= 2.0
    assert chosen["rms_8hz_v"] < pidp["rms_8hz_v"]
    assert chosen["rms_22hz_v"] > 0.9 * plain["rms_22hz_v"]


def test_the_recommended_window_holds_the_setpoint_where_a_narrower_one_hunts():
    """Why 0.5 rad: held 12 s, the 60 and 100 deg steps stay within 2 deg (measured -0.71,
    +0.26: the integral never breaks the arm loose again), while with 0.4 rad (and ki 2.4,
    PIDP's phase margin) the 100 deg step, at +1.2 deg from 3 to 10 s, breaks loose and
    stops 3.7 deg over: stick-slip (stiction 0.32 A above the kinetic 0.22 A)."""
    options = PlantOptions()
    held = {"chosen": RUNS["lqr+i"], "narrow": ("lqr", {"ki": 2.4, "e_window_rad": 0.4})}
    for step in STEPS_DEG:
        chosen = step_run(options, "chosen", step, held, duration_s=12.0)
        assert chosen["completed"] and abs(chosen["final_error_deg"]) <= 2.0, step
    narrow = step_run(options, "narrow", 100.0, held, duration_s=12.0)
    assert narrow["final_error_deg"] < -2.0
