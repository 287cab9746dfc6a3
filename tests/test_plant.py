"""The plant simulator: linear part, friction, backlash, limits, sensors and batches."""

import dataclasses

import control
import numpy as np
import pytest
from scipy.signal import find_peaks

from hardware.linear import linear_plant
from hardware.params import (
    BACKLASH,
    FRICTION,
    GEAR_FILM,
    GEAR_MODELS,
    PAYLOADS,
    GearFilm,
    payload_model,
)
from hardware.plant import M_FILM, BatchPlant, Plant, PlantOptions
from hardware.sensors import ADC_LSB_V, SensorCalibration, adc_code, code_volts

LINEAR = PlantOptions(friction=False, backlash=False, noise=False, quantisation=False)


def run_open_loop(plant, currents):
    out = np.empty((len(currents), 4))
    for k, u in enumerate(currents):
        out[k] = plant.true_outputs
        plant.step(u)
    return out


@pytest.mark.parametrize("dt", [0.001, 0.003, 0.01])
def test_linear_plant_is_the_exact_zoh_discretisation(dt):
    """Any period: the plant equals python-control's c2d(zoh) of G_L driven by the same u."""
    rng = np.random.default_rng(1)
    u = rng.uniform(-3, 3, 400)
    y = run_open_loop(Plant(0, dt=dt, options=LINEAR), u)
    sysd = control.c2d(linear_plant(payload_model(0)).sys(), dt, "zoh")
    resp = control.forced_response(sysd, T=np.arange(len(u)) * dt, U=u)
    np.testing.assert_allclose(y.T, resp.outputs, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
def test_current_pulse_rings_at_the_tabulated_mode_frequencies(payload):
    """Tables 2-2 and 2-3: spectral peaks of both strains at each mode, within 3 %.

    The two heavily damped second-gauge modes (75 g and 150 g, z ~ 0.2) are the exception:
    damping and the large opposite-sign first mode move their composite magnitude peak
    4-7 % below the tabulated w in the model itself. For those the simulated peak is
    compared with the peak of the continuous model's |G_3(jw)| (python-control), within 1 %.
    """
    dt = 0.003
    pulse = np.zeros(int(20 / dt))
    pulse[:3] = 1.0
    y = run_open_loop(Plant(payload, dt=dt, options=LINEAR), pulse)
    freqs = np.fft.rfftfreq(len(pulse), dt)
    model = payload_model(payload)
    sys = linear_plant(model).sys()
    for channel, modes in ((2, model.base_modes), (3, model.second_modes)):
        spectrum = np.abs(np.fft.rfft(y[:, channel]))
        peaks = freqs[find_peaks(spectrum)[0]]
        for mode in modes:
            nearest = peaks[np.argmin(np.abs(peaks - mode.frequency_hz))]
            if mode.damping < 0.1:
                assert nearest == pytest.approx(mode.frequency_hz, rel=0.03)
                continue
            band = np.linspace(0.8, 1.1, 601) * mode.frequency_hz
            gain = np.abs(sys.frequency_response(2 * np.pi * band).frdata[channel, 0])
            model_peak = band[np.argmax(gain)]
            assert nearest == pytest.approx(model_peak, rel=0.01)
            assert 0.03 < 1 - model_peak / mode.frequency_hz < 0.08


def test_motor_current_is_limited_to_5_a():
    plant = Plant(0)
    plant.step(100.0)
    assert plant.applied_current == 5.0
    plant.step(-7.0)
    assert plant.applied_current == -5.0


def test_current_limit_switches_off_like_the_other_nonlinear_parts():
    """Off, the commanded current reaches the drive unclamped: from rest, one tick of
    100 A gives exactly 20 times the speed of one tick of 5 A (the linear model, so the
    response scales with u), while with the limit on 100 A is 5 A. Below the limit the
    switch changes nothing."""

    def plant(limit):
        return Plant(0, options=dataclasses.replace(LINEAR, current_limit=limit))

    on, off, five = plant(True), plant(False), plant(True)
    on.step(100.0)
    off.step(100.0)
    five.step(5.0)
    assert off.applied_current == 100.0 and on.applied_current == 5.0
    np.testing.assert_array_equal(on.x, five.x)
    assert off.true_outputs[1] == pytest.approx(20.0 * five.true_outputs[1], rel=1e-12)
    below = [plant(True), plant(False)]
    for p in below:
        run_open_loop(p, np.linspace(-4.9, 4.9, 300))
    np.testing.assert_array_equal(below[0].x, below[1].x)


FRICTION_ONLY = PlantOptions(backlash=False, noise=False, quantisation=False)


@pytest.mark.parametrize("current", [0.31, -0.31, 0.2, 0.0])
def test_stiction_holds_the_arm_below_breakaway(current):
    """Eq 2-19: at rest the arm stays exactly at rest while |u| < 0.32 A, every tick."""
    plant = Plant(0, options=FRICTION_ONLY)
    plant.reset(0.5)
    y = run_open_loop(plant, np.full(2000, current))
    assert np.all(y[:, 0] == 0.5)
    assert np.all(y[:, 1] == 0.0)


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_slow_ramp_breaks_away_at_0_32_a(sign):
    dt, rate = 0.003, 0.05  # A/s
    plant = Plant(0, options=FRICTION_ONLY)
    ramp = sign * rate * dt * np.arange(int(10 / dt))
    y = run_open_loop(plant, ramp)
    moved = np.flatnonzero(y[:, 1] != 0.0)[0]
    # The sample at tick k shows the effect of the current held during tick k - 1.
    breakaway = abs(ramp[moved - 1])
    assert FRICTION.breakaway_a < breakaway <= FRICTION.breakaway_a + rate * dt


@pytest.mark.parametrize("payload", sorted(PAYLOADS))
@pytest.mark.parametrize("current", [1.5, -1.0])
def test_viscous_term_lowers_the_steady_speed_as_eq_2_19_predicts(payload, current):
    """Eq 2-19, u_T = u - u_C sgn(w) - K w, drives G_1, whose DC gain is g = b1 / a3
    (Table 2-1). Under a constant u the speed settles where w = g u_T:
    w = g (u - u_C sgn u) / (1 + g K), and with K = 0 at g (u - u_C sgn u). At 0 g,
    g = 2.264 (rad/s)/A and K = 0.1 A/(rad/s) slow the arm by 1 + g K = 1.226.
    After 20 s the transient has decayed below exp(-0.79 * 20) = 1.4e-7 of the step (the
    slowest decay rate of G_1 is 0.79 1/s, at 380 g; K only speeds it up), and the ZOH
    steady state is exact, so both speeds are held to rel 1e-5."""
    rigid = payload_model(payload).rigid
    gain = rigid.b1 / rigid.a3
    drive = current - FRICTION.kinetic_a * np.sign(current)
    ticks = round(20.0 / 0.003)
    for viscous in (FRICTION.viscous_a_per_rad_s, 0.0):
        params = dataclasses.replace(FRICTION, viscous_a_per_rad_s=viscous)
        plant = Plant(payload, options=dataclasses.replace(FRICTION_ONLY, friction_params=params))
        speed = run_open_loop(plant, np.full(ticks, current))[-1, 1]
        assert speed == pytest.approx(gain * drive / (1.0 + gain * viscous), rel=1e-5)


def test_stiction_holds_with_backlash_when_the_loaded_flank_pushes():
    options = PlantOptions(noise=False, quantisation=False, initial_contact=1)
    plant = Plant(0, options=options)
    y = run_open_loop(plant, np.full(1000, 0.3))
    assert np.all(y[:, 0] == 0.0) and np.all(y[:, 1] == 0.0)


def test_a_moving_arm_coasting_to_rest_sticks_and_stays():
    plant = Plant(0, options=FRICTION_ONLY)
    u = np.concatenate([np.full(300, 2.0), np.zeros(2000)])
    y = run_open_loop(plant, u)
    assert np.abs(y[300:, 1]).max() > 0.5
    assert np.all(y[-500:, 1] == 0.0)
    assert np.ptp(y[-500:, 0]) == 0.0


@pytest.mark.parametrize("gear_model", GEAR_MODELS)
def test_engagement_conserves_momentum(gear_model):
    """Eq 2-22: J_M w_M + J_A w_A before the impact = (J_M + J_A) w_MA after it, with
    either gear model (the film of A6 forms at the impact, it does not change it).

    A short period (1 us) keeps the linear dynamics after the impact negligible.
    """
    options = PlantOptions(
        friction=False, noise=False, quantisation=False, substeps=1, gear_model=gear_model
    )
    plant = Plant(0, dt=1e-6, options=options)
    half = BACKLASH.gap_rad / 2
    plant.x[0, 1] = 0.2  # arm speed
    plant.mech[0, :3] = [plant.x[0, 0] + half - 1e-9, 3.0, 0.0]  # motor free, closing fast
    jm, ja = BACKLASH.motor_inertia_kg_m2, BACKLASH.arm_inertia_kg_m2
    before = jm * 3.0 + ja * 0.2
    plant.step(0.0)
    assert plant.engaged_flank[0] == 1.0
    common = before / (jm + ja)
    assert plant.x[0, 1] == pytest.approx(common, rel=1e-5)
    assert plant.mech[0, 1] == pytest.approx(common, rel=1e-5)
    # The impact rang the beam: the strain-mode velocities are no longer zero.
    assert np.abs(plant.x[0, 3:]).max() > 0.0


@pytest.mark.parametrize("gear_model", GEAR_MODELS)
def test_disengaged_motor_crosses_the_gap_before_the_arm_moves(gear_model):
    """A3 at reset (no film holds yet, A6: the thesis's "gears start from being unengaged")."""
    options = PlantOptions(friction=False, noise=False, quantisation=False, gear_model=gear_model)
    plant = Plant(0, options=options)
    y = run_open_loop(plant, np.full(40, 2.0))
    flank = []
    plant.reset()
    for _ in range(40):
        flank.append(plant.engaged_flank[0])
        plant.step(2.0)
    first_contact = flank.index(1.0)
    # k_t / J_M * u = 41.6 rad/s^2 crosses 3 deg in sqrt(2 * 0.0524 / 41.6) = 50 ms.
    assert first_contact * 0.003 == pytest.approx(0.050, abs=0.004)
    assert np.all(y[:first_contact, 0] == 0.0)
    # Tachometer on the motor shaft (Sec 2.1) sees the free motor speed meanwhile.
    assert y[first_contact - 1, 1] > 1.0


def test_sensor_volts_are_12_bit_codes_and_noise_is_seeded():
    a, b, c = (Plant(0, seed=s) for s in (7, 7, 8))
    for plant in (a, b, c):
        for _ in range(50):
            plant.step(1.0)
    np.testing.assert_array_equal(a.volts, b.volts)
    assert not np.array_equal(a.analog_volts, c.analog_volts)
    codes = a.volts / ADC_LSB_V
    np.testing.assert_array_equal(codes, np.round(codes))
    assert np.all(np.abs(a.volts - a.analog_volts) <= ADC_LSB_V / 2 + 1e-12)


def test_adc_saturates_and_round_trips():
    np.testing.assert_array_equal(adc_code(np.array([-20.0, 0.0, 20.0])), [0, 2048, 4095])
    assert code_volts(adc_code(1.0)) == pytest.approx(1.0, abs=ADC_LSB_V / 2)


def test_calibration_maps_si_to_volts_and_back():
    cal = SensorCalibration(angle_v_per_rad=3.0, angle_offset_v=0.5, speed_v_per_rad_s=-2.0)
    si = np.array([0.4, 1.5, -0.2, 0.7])
    volts = cal.to_volts(si)
    assert volts[0] == pytest.approx(1.7) and volts[1] == pytest.approx(-3.0)
    np.testing.assert_allclose(cal.to_si(volts), si)
    with pytest.raises(ValueError, match="angle"):
        SensorCalibration(angle_v_per_rad=0.0)


def test_measured_signals_use_the_calibration():
    options = PlantOptions(noise=False, quantisation=False, calibration=SensorCalibration(2.5))
    plant = Plant(0, options=options)
    plant.reset(1.0)
    assert plant.volts[0] == pytest.approx(2.5)
    assert plant.measured[0] == pytest.approx(1.0)


def test_batch_equals_the_same_runs_one_at_a_time():
    models = [0, 75, 380]
    options = [
        PlantOptions(),
        PlantOptions(friction=False),
        PlantOptions(backlash=False, noise=False, substeps=6),
    ]
    seeds = [3, 4, 5]
    rng = np.random.default_rng(0)
    u = rng.uniform(-4, 4, (600, 3))
    batch = BatchPlant(models, options=options, seeds=seeds)
    singles = [Plant(m, options=o, seed=s) for m, o, s in zip(models, options, seeds, strict=True)]
    for k in range(len(u)):
        batch.step(u[k])
        for i, plant in enumerate(singles):
            plant.step(u[k, i])
            np.testing.assert_array_equal(batch.measured[i], plant.measured)
            np.testing.assert_array_equal(batch.x[i], plant.x[0])


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"current_limit_a": -1.0}, "current_limit_a"),
        ({"current_limit_a": float("inf")}, "current_limit=False"),
        ({"substeps": 0}, "substeps"),
        ({"initial_contact": 0}, "initial_contact"),
        ({"noise_std_v": (1.0, 1.0, 1.0)}, "noise_std_v"),
        ({"gear_model": "compliant"}, "gear_model must be one of lubricated, rigid"),
        ({"film_params": GearFilm(break_deg=3.0)}, "film"),
        ({"film_params": GearFilm(viscous_nm_s_per_rad=0.0)}, "film"),
        ({"film_params": GearFilm(lapse_s=-1.0)}, "film"),
    ],
)
def test_bad_options_are_refused_by_name(kwargs, field):
    with pytest.raises(ValueError, match=field):
        PlantOptions(**kwargs)


def test_bad_period_is_refused():
    with pytest.raises(ValueError, match="period"):
        Plant(0, dt=0.0)


def test_sub_steps_place_the_backlash_impact_inside_the_tick():
    """A3/A4: the free motor crosses the 3 deg gap under 2 A and hits the arm's flank at
    t_i = sqrt(2 gap J_M / (k_t u)) = 50.15 ms, 72 % into the 17th 3 ms tick. The impact
    is found at the end of the phase in which it happens, so a plant lags the true impact
    by ceil(t_i / h) h - t_i for phases of h: 0.85 ms with one phase per tick, 0.098 ms
    with 12 sub-steps (0.25 ms). The arm starts moving late by that lag, so the angle error
    after 0.3 s against a 5 us reference (lag under 5 us) is first-order in it, and the
    sub-steps should shrink it by the ratio of the lags, 8.7 (measured: 3.4e-4 rad against
    3.9e-5 rad, 8.9). Asserted: at least half that ratio (room for the second-order terms
    of the lag), and the sub-stepped error under 1e-4 rad."""
    u, duration_s, dt = 2.0, 0.3, 0.003
    options = PlantOptions(friction=False, noise=False, quantisation=False, gear_model="rigid")
    jm, kt = BACKLASH.motor_inertia_kg_m2, BACKLASH.torque_constant_nm_per_a
    t_impact = np.sqrt(2 * BACKLASH.gap_rad * jm / (kt * u))

    def angle(period, substeps):
        plant = Plant(0, dt=period, options=dataclasses.replace(options, substeps=substeps))
        for _ in range(round(duration_s / period)):
            plant.step(u)
        assert plant.engaged_flank[0] == 1.0  # the impact happened
        return plant.x[0, 0]

    def lag(substeps):
        h = dt / substeps
        return np.ceil(t_impact / h) * h - t_impact

    reference = angle(5e-6, 1)
    coarse, fine = (abs(angle(dt, s) - reference) for s in (1, 12))
    assert 0.04 < t_impact % dt / dt < 0.96  # the impact is well inside a tick
    assert coarse / fine > 0.5 * lag(1) / lag(12)
    assert fine < 1e-4


QUIET_FRICTION = PlantOptions(noise=False, quantisation=False, initial_contact=1)


def held_on_the_positive_flank(gear_model: str, film: GearFilm = GEAR_FILM) -> Plant:
    """An arm at rest (stuck) with the motor on the +1 flank, held by a film (lubricated),
    as right after a push with the forming torque."""
    options = dataclasses.replace(QUIET_FRICTION, gear_model=gear_model, film_params=film)
    plant = Plant(0, options=options)
    if gear_model == "lubricated":
        plant.mech[0, M_FILM] = 0.0
    return plant


def pull_until_the_film_goes(plant: Plant, u: float, check_at: int, rate: float) -> int:
    """Ticks of `u` until no film holds; at tick `check_at` the flank's opening is
    rate * t and the motor still on it."""
    half = BACKLASH.gap_rad / 2
    k = 0
    while plant.film_holds[0]:
        plant.step(u)
        k += 1
        if k == check_at:
            opening = half - (plant.motor_angle_rad[0] - plant.x[0, 0])
            assert opening == pytest.approx(rate * k * plant.dt, rel=1e-9)
            assert plant.engaged_flank[0] == 1.0
    return k


TENSION_A = -0.3
"""Below the 0.32 A breakaway: the arm stays stuck (alpha = 0), T_c = k_t u exactly."""
OPENING_RATE = BACKLASH.torque_constant_nm_per_a * abs(TENSION_A) / GEAR_FILM.viscous_nm_s_per_rad


def test_a_film_opens_under_tension_and_tears_at_its_break():
    """A6: a stuck arm pulled by -0.3 A from its held flank (the lapse set long, 10 s): the
    flank opens at k_t |u| / c and the film tears when the opening reaches d_break, at
    t = c d_break / (k_t |u|) = 0.026 / 0.01875 = 1.396 s (to one tick); then the motor is
    free in the gap (A3) and the arm got the held drive, still stuck below breakaway."""
    plant = held_on_the_positive_flank("lubricated", replace_film(lapse_s=10.0))
    ticks = pull_until_the_film_goes(plant, TENSION_A, 300, OPENING_RATE)
    assert abs(ticks * plant.dt - GEAR_FILM.break_rad / OPENING_RATE) <= plant.dt
    assert plant.engaged_flank[0] == 0.0
    assert plant.stuck[0] and plant.x[0, 0] == 0.0


def test_a_film_lapses_when_its_flank_is_no_longer_pushed():
    """A6: with the default film the same pull outlasts the 0.2 s lapse first: the film
    goes after 0.2 s (to one tick), the motor free where the film left it (opened by
    k_t |u| / c * 0.2 s = 0.0215 deg; 2 % for the free motion in the rest of that tick)."""
    plant = held_on_the_positive_flank("lubricated")
    ticks = pull_until_the_film_goes(plant, TENSION_A, 30, OPENING_RATE)
    assert abs(ticks * plant.dt - GEAR_FILM.lapse_s) <= plant.dt
    assert plant.engaged_flank[0] == 0.0
    opening = BACKLASH.gap_rad / 2 - (plant.motor_angle_rad[0] - plant.x[0, 0])
    assert opening == pytest.approx(OPENING_RATE * GEAR_FILM.lapse_s, rel=0.02)


def test_rigid_gears_separate_at_once_under_the_same_tension():
    """A3 ("rigid"): the contact torque changes sign, so the gears separate in the first
    tick of the same -0.3 A; no film forms."""
    plant = held_on_the_positive_flank("rigid")
    plant.step(TENSION_A)
    assert plant.engaged_flank[0] == 0.0 and not plant.film_holds[0]


@pytest.mark.parametrize(
    ("gear_model", "push_a"), [("lubricated", 2.0), ("lubricated", 0.9), ("rigid", 2.0)]
)
def test_a_film_forms_where_a_flank_is_pushed_with_the_forming_torque(gear_model, push_a):
    """A6: no film at reset; after the free motor's impact on the far flank (A4) a push of
    2 A forms one with the lubricated gears, 0.9 A (below form_a, 1 A) does not, and the
    rigid gears never get one. Pushing keeps the flank closed."""
    options = PlantOptions(friction=False, noise=False, quantisation=False, gear_model=gear_model)
    plant = Plant(0, options=options)
    assert not plant.film_holds[0]
    run_open_loop(plant, np.full(80, push_a))
    assert plant.engaged_flank[0] == 1.0
    formed = gear_model == "lubricated" and push_a >= GEAR_FILM.form_a
    assert plant.film_holds[0] == formed
    assert plant.motor_angle_rad[0] - plant.x[0, 0] == pytest.approx(BACKLASH.gap_rad / 2)


def replace_film(**changes) -> GearFilm:
    return dataclasses.replace(GEAR_FILM, **changes)
