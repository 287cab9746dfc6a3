"""The input shaper in front of every controller: `Shaped` (the reference of each
sample through the shaper's taps) against the inner controller fed a pre-shaped reference,
its hot path, its first step, its linear form; the registry's `shaper` / `shaper_payload`
keys; and a `flexlab simulate --shaper zvd` run on the full 0 g model."""

from __future__ import annotations

import contextlib
import io
import json

import control
import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing

from backend.cli import main
from backend.control.base import ANGLE, REFERENCE, new_sample
from backend.control.pid import PID, PIDGains
from backend.control.registry import CONTROLLERS, build_controller
from backend.control.shaped import Shaped
from backend.design.shaping import shaper_for_model
from backend.design.time_optimal import time_optimal_table
from hardware.params import payload_model

ZVD_0G = shaper_for_model("zvd", payload_model(0))


def samples(n: int = 400, seed: int = 1) -> np.ndarray:
    """Samples (reference, angle, speed, strains): a random staircase reference and noise."""
    rng = np.random.default_rng(seed)
    out = rng.normal(0.0, 0.05, (n, 5))
    out[:, REFERENCE] = np.repeat(rng.uniform(-1.0, 1.0, n // 50), 50)
    out[0, ANGLE] = 0.3
    return out


def pre_shaped(reference: np.ndarray, taps: np.ndarray, before: float) -> np.ndarray:
    """sum_i taps[i] r[k - i] in the order the wrapper sums, r before the first = `before`."""
    out = np.empty(len(reference))
    for k in range(len(reference)):
        acc = 0.0
        for i, tap in enumerate(taps):
            acc += tap * (reference[k - i] if k - i >= 0 else before)
        out[k] = acc
    return out


def test_shaped_is_the_inner_controller_fed_the_shaped_reference_exactly():
    """A PID (its integral keeps state) behind the 0 g ZVD, against the same PID fed the
    reference convolved with the taps beforehand (history = the first angle): the same
    effort and terms at every step, bit for bit, before and after a reset."""
    gains = PIDGains(ki=1.5, e_window_rad=0.5)
    shaped, inner = Shaped(PID(gains), ZVD_0G, "zvd", 0), PID(gains)
    data = samples()
    fed = data.copy()
    fed[:, REFERENCE] = pre_shaped(data[:, REFERENCE], ZVD_0G.taps(), data[0, ANGLE])
    for _ in range(2):
        for sample, reference in zip(data, fed, strict=True):
            assert shaped.step(sample) == inner.step(reference)
            assert np.array_equal(shaped.terms, inner.terms)
        shaped.reset()
        inner.reset()
    assert shaped.term_names == inner.term_names and shaped.name == "pid"


def test_the_first_step_after_a_reset_fills_the_history_with_the_arm_angle():
    """Holding at r0 = 0.5 rad with the arm there: the shaped reference is 0.5 from the first
    step on (the PD's effort within 1e-12 A of 0, not the 1.45 A of a ramp from 0: the taps
    sum to 1 to rounding); a step from rest at 0 starts at taps[0] of the step."""
    shaped = build_controller("pd", {"shaper": "zvd"})
    sample = new_sample()
    sample[REFERENCE] = sample[ANGLE] = 0.5
    assert max(abs(shaped.step(sample)) for _ in range(100)) < 1e-12
    shaped.reset()
    sample[ANGLE] = 0.0
    kp = shaped.gains.kp
    assert shaped.step(sample) == pytest.approx(kp * ZVD_0G.taps()[0] * 0.5, rel=1e-12)


def test_the_shaped_step_allocates_nothing_that_stays():
    """The loop's hot path, the 380 g ZVD (111 taps) in front of a PD: 3000 steps keep no
    more than 300 (the tracer's own bytes), peak under 2 KiB (the LQR's bound)."""
    controller = build_controller("pd", {"shaper": "zvd", "shaper_payload": 380})
    assert len(controller.shaper.taps()) == 111
    sample = new_sample()
    sample[:] = (1.0, 0.2, 0.1, 0.05, -0.05)
    controller.step(sample)
    assert_steps_keep_nothing(controller, sample)


def test_the_linear_system_is_the_fir_in_series_with_the_inner_one():
    """`linear_system()` of a shaped PID driven by the samples (no limit reached) gives the
    wrapper's efforts to 1e-9 A; the gains set on the wrapper reach the inner PID; the
    closed loop's poles on the 0 g model are the PID's (the FIR's are at z = 0)."""
    from backend.design.frequency import closed_loop_poles

    shaped = build_controller("pid", {"shaper": "ei", "ki": 1.5, "e_window_rad": 10.0})
    data = samples(300) * 0.2
    data[0, ANGLE] = 0.0  # the system's initial state: history 0
    efforts = [shaped.step(s) for s in data]
    sys = shaped.linear_system()
    assert sys.dt == shaped.dt and sys.ninputs == 5
    _, y = control.forced_response(sys, np.arange(len(data)) * shaped.dt, data.T)
    assert np.max(np.abs(y - efforts)) < 1e-9 and np.max(np.abs(efforts)) < 4.0
    shaped.set_gains(PIDGains(kp=3.3))
    assert shaped.inner.gains.kp == 3.3 and shaped.gains.kp == 3.3
    poles = closed_loop_poles(shaped, payload_model(0))
    inner = np.sort_complex(closed_loop_poles(shaped.inner, payload_model(0)))
    big = np.sort_complex(poles[np.abs(poles) > 0.5])
    assert len(big) == len(inner[np.abs(inner) > 0.5])
    assert np.allclose(big, inner[np.abs(inner) > 0.5], atol=1e-6)


def test_every_controller_takes_a_shaper_on_the_model_given_or_the_payload_named():
    """Each controller of the registry: `shaper` wraps it (outermost, its gains its own);
    the modes are the `model`'s given to build_controller, else 0 g's, unless
    `shaper_payload` names a thesis payload; None and "none" mean no shaper."""
    for name in CONTROLLERS:
        built = build_controller(name, {"shaper": "zv"}, model=payload_model(150))
        assert isinstance(built, Shaped) and built.name == name
        assert built.shaper == shaper_for_model("zv", payload_model(150))
        assert built.payload_g == 150 and built.kind == "zv"
    plain = build_controller("pd", {"shaper": "ei"})
    assert plain.payload_g == 0 and plain.shaper == shaper_for_model("ei", payload_model(0))
    named = build_controller("pd", {"shaper": "zvd", "shaper_payload": 380}, model=payload_model(0))
    assert named.payload_g == 380
    for off in (None, "none"):
        assert not isinstance(build_controller("pd", {"shaper": off}), Shaped)


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ({"shaper": "zvdd"}, "gain shaper must be one of none, zv, zvd, ei"),
        ({"shaper": 1}, "gain shaper must be one of"),
        ({"shaper": "zv", "shaper_payload": 100}, r"gain shaper_payload must be a thesis payload"),
        ({"shaper": "zv", "shaper_payload": True}, "gain shaper_payload"),
        ({"shaper": "zv", "shaper_payload": "0"}, "gain shaper_payload"),
    ],
)
def test_bad_shaper_gains_are_named(gains, message):
    with pytest.raises(ValueError, match=message):
        build_controller("pd", gains)


def test_the_cli_shaper_flags_name_their_errors(capsys):
    """--shaper-payload alone, or naming a payload that is not the thesis's, is refused."""
    base = ["simulate", "--duration", "0.03", "--no-noise", "--json"]
    assert main([*base, "--shaper-payload", "380"]) != 0
    assert "--shaper-payload needs --shaper zv, zvd or ei" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main([*base, "--shaper", "zv", "--shaper-payload", "100"])
    assert "invalid choice: 100" in capsys.readouterr().err
    assert main([*base, "--shaper", "ei", "--shaper-payload", "380"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["gains"]["shaper"] == "ei" and report["gains"]["shaper_payload"] == 380


@pytest.fixture(scope="module")
def simulated(tmp_path_factory):
    """`flexlab simulate` at 0 g, PD 2.9/1.4, 100 deg, 3 s, no noise: full nonlinear model,
    and without backlash, each unshaped and with --shaper zvd (report, signals)."""
    out = {}
    for plant in ("full", "no-backlash"):
        for shaper in (None, "zvd"):
            path = tmp_path_factory.mktemp("shaped") / "run.csv"
            args = ["simulate", "--payload", "0", "--step-deg", "100", "--duration", "3"]
            args += ["--no-noise", "--json", "--csv", str(path)]
            args += [] if plant == "full" else ["--no-backlash"]
            args += [] if shaper is None else ["--shaper", shaper]
            with contextlib.redirect_stdout(io.StringIO()) as text:
                assert main(args) == 0
            signals = np.genfromtxt(path, delimiter=",", names=True)
            out[plant, shaper] = (json.loads(text.getvalue()), signals)
    return out


def vibration_rms(signals: np.ndarray, start_s: float) -> float:
    """RMS of the second strain's vibration: the strain minus its 117 ms moving mean (one
    8.5 Hz period: the quasi-static strain of the current, G_3's DC gain, removed), from
    `start_s` to 0.2 s before the end."""
    strain, t = signals["second_strain"], signals["t"]
    vibration = strain - np.convolve(strain, np.ones(39) / 39, mode="same")
    window = (t >= start_s) & (t <= t[-1] - 0.2)
    return float(np.sqrt(np.mean(vibration[window] ** 2)))


def test_simulate_with_the_zvd_shaper_cuts_the_second_strain_of_the_move(simulated):
    """On the full 0 g model (Eq 2-24, friction, 3 deg backlash), PD 2.9/1.4,
    100 deg. `--shaper zvd` reports its shaper in the gains and cuts the second strain's
    peak from 6.0 to 3.7 V (< 0.7x) and its vibration from 0.4 s on from 0.181 to 0.162 V
    RMS. What stays is the backlash's: without it the shaper cuts that vibration from 0.063
    to 0.020 V (< 0.4x), peak 3.5 -> 1.2 V. Measured too, not asserted: the issue's late
    residual (RMS of the raw second strain from the time-optimal 1.12 s + 0.5 s on) is not
    reduced, 0.023 V unshaped against 0.032 V shaped: there the strain is the quasi-static
    one of the current still flowing and the gear's impacts at rest, not the modes the
    reference excites (the shaped move also arrives 0.19 s later)."""
    report, full = simulated["full", "zvd"]
    assert report["gains"] == {"kp": 2.9, "kd": 1.4, "shaper": "zvd", "shaper_payload": 0}
    _, unshaped = simulated["full", None]
    peak = {key: np.abs(s["second_strain"]).max() for key, (_, s) in simulated.items()}
    assert peak["full", "zvd"] < 0.7 * peak["full", None]
    assert peak["no-backlash", "zvd"] < 0.4 * peak["no-backlash", None]
    assert vibration_rms(full, 0.4) < 0.95 * vibration_rms(unshaped, 0.4)
    quiet, loud = simulated["no-backlash", "zvd"][1], simulated["no-backlash", None][1]
    assert vibration_rms(quiet, 0.4) < 0.4 * vibration_rms(loud, 0.4)
    t_opt = time_optimal_table([0], [100.0])["0"]["100"]
    assert t_opt == pytest.approx(1.12, abs=0.01)
