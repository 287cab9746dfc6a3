"""The full-model LQG (Sec 4.1's "challenging topic"): a discrete LQR and a
steady-state Kalman filter on all of G_L (Eq 2-24, Tables 2-1...2-3: the rigid body, three
base and two second-gauge modes), its registry entry, and its closed loops: on every
payload's linear model (stable by separation, with margins), and on the nonlinear model
(friction Eq 2-19, backlash Eq 2-20...2-23)."""

import json
import math

import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing

from backend.app.controllers import catalogue, default_gains
from backend.cli import main
from backend.control.base import new_sample
from backend.control.lqg import LQG, LQGGains
from backend.control.registry import CONTROLLERS, build_controller, gain_names
from backend.design.frequency import analyse_loop, closed_loop_poles
from backend.design.lqg import LQGWeights, design_lqg, sensor_noise_std
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from hardware.linear import linear_plant
from hardware.params import PAYLOADS, payload_model
from hardware.plant import Plant, PlantOptions

NO_NOISE = PlantOptions(noise=False)


@pytest.fixture(scope="module")
def designed():
    """The default LQG of each payload, designed on that payload's thesis model."""
    return {p: build_controller("lqg", model=payload_model(p)) for p in PAYLOADS}


def test_lqg_is_registered_after_vssmc_with_its_gains():
    assert CONTROLLERS.index("lqg") == CONTROLLERS.index("vssmc") + 1
    assert gain_names("lqg")[:7] == (
        "q_angle",
        "q_speed",
        "q_strain",
        "r",
        "kalman_input_a",
        "ki",
        "e_window_rad",
    )
    defaults = default_gains("lqg")
    assert defaults["q_angle"] == LQGWeights().q_angle and defaults["ki"] == LQGGains().ki
    entry = next(c for c in catalogue() if c["type"] == "lqg")
    assert set(entry["gains"]) == set(gain_names("lqg"))


def test_the_design_is_on_the_whole_linear_model():
    """13 states (3 rigid + 2 x (3 + 2) modes) at 0 g, one current input, the four
    measured outputs; the Kalman filter's noise the simulator's (0.002 V / 2 V/rad on the
    pot with the 4.88 mV LSB / sqrt(12): 1.22 mrad; strains 0.0101 V)."""
    d = design_lqg(payload_model(0))
    assert d.n_states == linear_plant(payload_model(0)).n_states == 13
    assert d.K.shape == (13,) and d.L.shape == (13, 4)
    np.testing.assert_allclose(sensor_noise_std()[[0, 2]], [1.2234e-3, 1.0099e-2], rtol=1e-3)


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
def test_closed_loop_on_the_full_linear_model_is_stable_by_separation(payload):
    """Plant G_L (ZOH 3 ms, `backend.design.frequency`) with the LQG's own linear_system
    (integral off): its 26 poles are the regulator's and the estimator's (separation, to
    1e-6), all inside the unit circle (largest |z| measured 0.998 at 380 g)."""
    model = payload_model(payload)
    controller = build_controller("lqg", {"ki": 0.0}, model=model)
    poles = closed_loop_poles(controller, model)
    expected = controller.design.closed_loop_poles
    assert len(poles) == len(expected) == 26
    assert np.max(np.abs(poles)) < 1.0
    # every loop pole is one of the separation's (matched by nearest distance)
    distance = np.abs(poles[:, None] - expected[None, :]).min(axis=1)
    assert distance.max() < 1e-6


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
def test_margins_at_the_plant_input_on_the_design_model(payload, designed):
    """The benchmark's target, gain margin >= 2 and phase margin >= 40 deg, on the model the
    LQG was designed on, the conditional integral included (as running inside its window).
    Measured: GM 65 / 29 / 29 / 23 and PM 67 / 68 / 68 / 69 deg at 0 / 75 / 150 / 380 g."""
    result = analyse_loop(designed[payload], payload_model(payload))
    assert result.stable
    assert result.gain_margin >= 2.0 and result.phase_margin_deg >= 40.0


def settle_1deg_s(result, band_deg=1.0):
    """Time after which the angle stays within band_deg of the reference (inf if never)."""
    outside = np.abs(np.degrees(result.reference - result.angle)) > band_deg
    if outside[-1]:
        return math.inf
    return float(result.t[np.nonzero(outside)[0][-1] + 1]) if outside.any() else 0.0


@pytest.mark.parametrize(
    ("payload", "step_deg", "duration_s", "by_s"),
    [(0, 30.0, 3.0, 2.2), (75, 30.0, 3.0, 2.8), (150, 30.0, 3.0, 2.0), (380, 100.0, 4.0, 3.3)],
)
def test_a_step_on_the_nonlinear_model_settles(payload, step_deg, duration_s, by_s, designed):
    """Friction and backlash on, noise off, designed on the payload's own model: within
    +-1 deg by `by_s` (measured 1.70 / 2.31 / 1.49 s for the 30 deg step, 2.63 s for 380 g's
    100 deg step), overshoot under 5 %, peak current within the 5 A limit. At 380 g the
    30 deg step is NOT the one tested: it overshoots 27 % (README, "Full-model LQG")."""
    controller = designed[payload]
    controller.reset()
    plant = Plant(payload, options=NO_NOISE)
    result = simulate(plant, controller, Reference("step", step_deg), duration_s)
    assert settle_1deg_s(result) <= by_s
    assert result.metrics.overshoot < 0.05
    assert result.metrics.peak_current_a <= 5.0


@pytest.mark.parametrize(
    ("gains", "message"),
    [
        ({"q_angle": 0.0}, "gain q_angle must be a positive"),
        ({"r": -1.0}, "gain r must be a positive"),
        ({"kalman_input_a": 0.0}, "gain kalman_input_a must be a positive"),
        ({"q_speed": -1.0}, "gain q_speed must be a finite number >= 0"),
        ({"q_strain": math.inf}, "gain q_strain must be finite"),
        ({"ki": -1.0}, "gain ki must be a finite number >= 0"),
        ({"e_window_rad": -0.1}, "gain e_window_rad must be >= 0"),
        ({"q_angle": "60"}, "gain q_angle must be a number"),
        ({"kp": 1.0}, "gain kp does not apply to controller lqg"),
        ({"observer": "model"}, "gain observer does not apply to controller lqg"),
    ],
)
def test_registry_names_the_bad_gain(gains, message):
    with pytest.raises(ValueError, match=message):
        build_controller("lqg", gains)


def test_cli_simulates_the_lqg_and_names_a_bad_flag(capsys):
    """`flexlab simulate --controller lqg` with its gain flags: the 0 g 30 deg step without
    noise as in test_a_step_on_the_nonlinear_model_settles, the gains in the JSON."""
    code = main(
        ["simulate", "--controller", "lqg", "--no-noise", "--step-deg", "30", "--duration",
         "2", "--q-angle", "60", "--ki", "4", "--json"]
    )  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and out["controller"] == "lqg" and out["gains"]["q_angle"] == 60.0
    assert out["peak_current_a"] <= 5.0
    with pytest.raises(SystemExit) as exc:
        main(["simulate", "--controller", "lqg", "--kalman-input-a", "0"])
    assert exc.value.code == 2 and "--kalman-input-a" in capsys.readouterr().err


def test_new_weights_redesign_and_keep_the_estimate():
    """set_gains with other weights takes their design (K as a fresh build's) and keeps the
    observer's state; ki alone changes no design."""
    controller = LQG()
    sample = new_sample()
    sample[:] = (0.5, 0.1, 0.0, 0.02, -0.01)
    controller.step(sample)
    before = controller._x.copy()
    heavier = LQGGains(q_angle=200.0)
    controller.set_gains(heavier)
    np.testing.assert_array_equal(controller.design.K, LQG(heavier).design.K)
    np.testing.assert_array_equal(controller._x, before)
    design = controller.design
    controller.set_gains(LQGGains(q_angle=200.0, ki=1.0))
    assert controller.design is design


def test_the_step_allocates_nothing_that_stays():
    """The loop's hot path, as the LQR's (tests/test_lqr_observer.py): 3000 steps keep no
    more than 300 did (within 64 B, the tracer's own), peak under 2 KiB; a clipped strain
    (the A/D's end code) included."""
    controller = LQG()
    sample = new_sample()
    sample[:] = (1.0, 0.2, 0.1, 0.05, 9.995)
    controller.step(sample)
    assert_steps_keep_nothing(controller, sample)


@pytest.mark.parametrize("payload", [75, 150, 380])
def test_the_0_g_design_holds_the_heavier_payloads(payload, designed):
    """Robustness: the default LQG designed on 0 g closes a stable loop on each heavier
    payload's full linear model (largest |z| measured 0.9990 at 380 g; gain margin 3.2 /
    4.1 / 1.84 at 75 / 150 / 380 g, README)."""
    poles = closed_loop_poles(designed[0], payload_model(payload))
    assert np.max(np.abs(poles)) < 1.0
