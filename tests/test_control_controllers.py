"""Controllers: linear forms equal the steps, saturation, atomic gains, conditional I,
dither, registry errors."""

import math
import threading

import control
import numpy as np
import pytest

from backend.control.base import REFERENCE, SPEED, NoLinearForm, new_sample
from backend.control.dither import Dithered, DitherGains
from backend.control.lqr import LQR, OBSERVERS
from backend.control.pd import PD, PDGains
from backend.control.pid import PID, PIDP, PIDGains, PIDPGains
from backend.control.prefilter import Prefiltered
from backend.control.registry import CONTROLLERS, build_controller
from backend.control.vssmc import VSSMC

UNLIMITED = 1e9
WIDE = 1e9  # an integrator window that never closes


def linear_controllers():
    return {
        "pd": PD(PDGains(), current_limit_a=UNLIMITED),
        "pid": PID(PIDGains(e_window_rad=WIDE), current_limit_a=UNLIMITED),
        "pidp": PIDP(PIDPGains(e_window_rad=WIDE), current_limit_a=UNLIMITED),
        "pidp-no-lpf": PIDP(PIDPGains(e_window_rad=WIDE), current_limit_a=UNLIMITED, lpf_hz=None),
        "pidp-raw": PIDP(PIDPGains(e_window_rad=WIDE), current_limit_a=UNLIMITED, noise_alpha=None),
        "lqr": LQR(current_limit_a=UNLIMITED),
        "lqr-difference": LQR(current_limit_a=UNLIMITED, observer="difference"),
        "lqr-kalman": LQR(current_limit_a=UNLIMITED, observer="kalman"),
        **{
            f"lqr-{observer}-integral": build_controller(
                "lqr",
                {"observer": observer, "ki": 1.5, "e_window_rad": WIDE},
                current_limit_a=UNLIMITED,
            )
            for observer in OBSERVERS
        },
        "lqg": build_controller("lqg", {"e_window_rad": WIDE}, current_limit_a=UNLIMITED),
        "dithered-pd": Dithered(PD(PDGains(), current_limit_a=UNLIMITED), DitherGains(0.0, 11.0)),
    }


@pytest.mark.parametrize("name", list(linear_controllers()))
def test_linear_system_is_exactly_the_step(name):
    """The frequency analysis analyses the implemented controller: linear_system()
    reproduces step() on random samples to 1e-9 A."""
    controller = linear_controllers()[name]
    rng = np.random.default_rng(1)
    samples = rng.normal(scale=0.05, size=(400, 5))
    samples[0] = 0.0
    stepped = [controller.step(s) for s in samples]
    sys = controller.linear_system()
    resp = control.forced_response(sys, T=np.arange(len(samples)) * controller.dt, U=samples.T)
    np.testing.assert_allclose(np.ravel(resp.outputs), stepped, atol=1e-9)


def test_vssmc_has_no_linear_form():
    with pytest.raises(NoLinearForm, match="has no linear form"):
        VSSMC().linear_system()


@pytest.mark.parametrize("name", CONTROLLERS)
def test_no_controller_commands_beyond_the_limit(name):
    controller = build_controller(name, {"dither_a": 0.35})
    rng = np.random.default_rng(2)
    efforts = [controller.step(s) for s in rng.normal(scale=[3, 3, 20, 10, 10], size=(2000, 5))]
    assert max(abs(u) for u in efforts) <= 5.0
    assert max(abs(u) for u in efforts) == 5.0  # the limit is reached, and held


@pytest.mark.parametrize(
    ("make", "a", "b"),
    [
        (PD, PDGains(1.0, 0.1), PDGains(3.0, 0.7)),
        (PIDP, PIDPGains(1.0, 0.1, 0.0, kb=0.2, ks=0.3), PIDPGains(3.0, 0.7, 0.0, kb=2.0, ks=4.0)),
    ],
)
def test_gain_update_between_steps_is_atomic(make, a, b):
    """A thread swapping gain sets while the loop steps: every effort comes from one
    whole set (what a controller holding that set gives at the same step), never from
    the rigid gains of one and the strain gains of the other."""
    sample = new_sample()
    sample[:] = 1.0, 0.25, 2.0, 0.05, -0.04
    steps = 30_000
    alone = {}
    for gains in (a, b):
        reference = make(gains, current_limit_a=UNLIMITED)
        alone[gains] = np.array([reference.step(sample) for _ in range(steps)])
    controller = make(a, current_limit_a=UNLIMITED)
    stop = threading.Event()

    def swap():
        while not stop.is_set():
            controller.set_gains(b)
            controller.set_gains(a)

    thread = threading.Thread(target=swap)
    thread.start()
    try:
        efforts = np.array([controller.step(sample) for _ in range(steps)])
    finally:
        stop.set()
        thread.join()
    from_a, from_b = efforts == alone[a], efforts == alone[b]
    assert np.all(from_a | from_b)


def test_rejected_gains_leave_the_old_set():
    controller = PD(PDGains(2.0, 1.0))
    with pytest.raises(ValueError, match="kd"):
        controller.set_gains(PDGains(2.0, math.inf))
    assert controller.gains == PDGains(2.0, 1.0)


def _sample(e_rad, speed=0.0):
    s = new_sample()
    s[REFERENCE], s[SPEED] = e_rad, speed
    return s


def test_conditional_integral_runs_only_inside_the_window():
    pid = PID(PIDGains(kp=2.9, kd=1.2, ki=1.5, e_window_rad=0.11))
    for _ in range(100):
        pid.step(_sample(0.05))
    inside = pid.integral
    assert inside == pytest.approx(100 * 1.5 * 0.05 * 0.003)
    for _ in range(100):
        pid.step(_sample(0.5))  # outside: frozen
    assert pid.integral == inside
    pid.set_gains(PIDGains(reset_outside=True))
    pid.step(_sample(0.5))
    assert pid.integral == 0.0


def test_integrator_stops_while_saturated():
    pid = PID(PIDGains(kp=100.0, kd=0.0, ki=10.0, e_window_rad=0.11))
    for _ in range(1000):
        assert pid.step(_sample(0.1)) == 5.0
    assert pid.integral == 0.0  # P alone saturates: no wind-up


def test_pidp_terms_and_signs():
    """u = P + I + D - kb base_f - ks second_lpf (positive gains; see backend.control.pid)."""
    pidp = PIDP(PIDPGains(kp=0.0, kd=0.0, ki=0.0), noise_alpha=None, lpf_hz=None)
    s = new_sample()
    s[3], s[4] = 0.5, 0.25
    assert pidp.step(s) == pytest.approx(-0.7 * 0.5 - 1.3 * 0.25)
    np.testing.assert_allclose(pidp.terms, [0.0, 0.0, 0.0, -0.35, -0.325])


def test_dither_is_an_additive_sine_at_tick_times():
    inner = PD(PDGains(0.0, 0.0))
    dithered = Dithered(inner, DitherGains(0.35, 11.0))
    u = [dithered.step(new_sample()) for _ in range(200)]
    t = np.arange(200) * 0.003
    np.testing.assert_allclose(u, 0.35 * np.sin(2 * np.pi * 11.0 * t), atol=1e-12)
    assert dithered.term_names == ("p", "d", "dither")


def test_registry_builds_every_controller_with_thesis_defaults():
    for name in CONTROLLERS:
        assert build_controller(name).name == name
    assert build_controller("pidp").gains == PIDPGains(2.9, 1.2, 1.5, 0.11, False, 0.7, 1.3)
    assert isinstance(build_controller("pd", {"dither_a": 0.35}), Dithered)


@pytest.mark.parametrize(
    ("name", "gains", "message"),
    [
        ("pd", {"ki": 1.0}, "gain ki does not apply to controller pd"),
        ("pid", {"e_window_rad": -0.1}, "gain e_window_rad must be >= 0"),
        ("pidp", {"kb": math.nan}, "gain kb must be finite"),
        ("pidp", {"ks": "1.3"}, "gain ks must be a number"),
        ("lqr", {"lpf_hz": None}, "gain lpf_hz"),
        ("pd", {"dither_hz": 0.0}, "gain dither_hz must be positive"),
        ("nope", {}, "unknown controller 'nope'"),
    ],
)
def test_registry_names_the_bad_gain(name, gains, message):
    with pytest.raises(ValueError, match=message):
        build_controller(name, gains)


def test_prefilter_filters_only_the_chosen_channels_eq_3_2():
    """Eq 3-2 with alpha 0.5 on angle and speed in front of PD; the strains pass untouched."""
    pd = Prefiltered(PD(PDGains(2.0, 1.0)), ("angle", "speed"), alpha=0.5)
    first = np.array([1.0, 0.2, 0.4, 0.0, 0.0])
    second = np.array([1.0, 0.6, 0.0, 0.0, 0.0])
    assert pd.step(first) == pytest.approx(2.0 * (1.0 - 0.2) - 1.0 * 0.4)  # primed
    # angle 0.2 + 0.5 (0.6 - 0.2) = 0.4; speed 0.4 + 0.5 (0 - 0.4) = 0.2
    assert pd.step(second) == pytest.approx(2.0 * (1.0 - 0.4) - 1.0 * 0.2)
    pd.set_gains(PDGains(1.0, 0.0))
    assert pd.inner.gains == PDGains(1.0, 0.0)
    with pytest.raises(ValueError, match="prefilter channels"):
        Prefiltered(PD(PDGains()), ("tip",))


def test_prefilter_linear_form_matches_its_steps():
    rng = np.random.default_rng(3)
    samples = rng.normal(scale=0.3, size=(200, 5))  # inside the current limit
    c = Prefiltered(PD(PDGains(2.9, 1.4)), ("angle", "speed"))
    c.step(np.zeros(5))  # prime the filters at zero, the linear form's initial state
    stepped = np.array([c.step(s) for s in samples])
    sys = c.linear_system()
    t = np.arange(201) * c.dt
    u = np.vstack([np.zeros(5), samples]).T
    resp = control.forced_response(sys, T=t, U=u)
    np.testing.assert_allclose(np.ravel(resp.outputs)[1:], stepped, atol=1e-9)
