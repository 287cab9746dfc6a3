"""The digital twin (backend.control.twin) offline, tick by tick as the worker runs it:
measured = plant.measured, u = controller.step(...), applied = the clamped u,
twin.step(measured, applied), plant.step(u); the simulator with friction, backlash and noise."""

from __future__ import annotations

import math
import pickle
import threading
import time
from dataclasses import replace

import numpy as np
import pytest
from test_lqr_observer import assert_steps_keep_nothing

from backend.control.base import new_sample
from backend.control.registry import build_controller
from backend.control.twin import (
    PREDICTED_FIELDS,
    TWIN_SIGNALS,
    Twin,
    design_twin,
    frozen_run_ticks,
    normal_levels,
)
from hardware.params import FRICTION, SAMPLE_PERIOD_S, Friction, payload_model
from hardware.plant import Plant, PlantOptions

DT = SAMPLE_PERIOD_S
ANGLE, SPEED, BASE, SECOND = range(4)


def design(payload_g: int):
    return design_twin(f"thesis:{payload_g}", payload_model(payload_g), FRICTION)


def drive(twin, plant, segments, stuck=None):
    """Run segments ((controller, set point [deg], hold [s]) ...) tick by tick, the twin
    beside; stuck = (channel, t): from time t the channel's measured value is frozen at its
    value then (the DAS-1600's stuck A/D returns the code it last converted). Returns the
    twin's changes [(t, mismatch, signals, reason)] and the largest residual RMS."""
    sample = new_sample()
    y = np.zeros(4)
    events, peaks = [], np.zeros(3)
    frozen = None
    tick = 0
    for controller, target_deg, hold_s in segments:
        sample[0] = math.radians(target_deg)
        limit = controller.current_limit_a
        for _ in range(round(hold_s / DT)):
            y[:] = plant.measured
            if stuck is not None and tick * DT >= stuck[1]:
                frozen = y[stuck[0]] if frozen is None else frozen
                y[stuck[0]] = frozen
            sample[1:] = y
            u = controller.step(sample)
            if twin.step(y, min(max(u, -limit), limit)):
                events.append((tick * DT, twin.mismatch, twin.mismatched_signals(), twin.reason()))
            np.maximum(peaks, twin.residual_rms, out=peaks)
            plant.step(u)
            tick += 1
    return events, peaks


@pytest.mark.parametrize("controller", ["pd", "scheduled"])
def test_a_0g_twin_on_a_380g_plant_mismatches_within_1s_of_a_30deg_step(controller):
    """Twin thesis:0 on the 380 g plant: a 30 deg step from rest (0.3 s after the start)
    raises the mismatch within 1 s of the step, naming the strains (measured after a
    0.5 s rest: PD 0.18 s, second strain 0.42 V rms > 0.22 V; scheduled 0.25 s)."""
    twin = Twin(design(0))
    plant = Plant(payload_model(380), DT, PlantOptions(), seed=5)
    c = build_controller(controller, model=payload_model(380))
    events, _ = drive(twin, plant, [(c, 0.0, 0.3), (c, 30.0, 1.3)])
    assert events, "no mismatch"
    t, on, signals, reason = events[0]
    assert on and t <= 0.3 + 1.0
    assert signals and set(signals) <= {"base_strain", "second_strain"}
    for s in signals:
        assert f"{s} residual" in reason and " V rms > " in reason


@pytest.mark.parametrize(
    ("twin_g", "plant_g", "controller", "within_s"),
    [(0, 150, "pd", 0.6), (0, 75, "scheduled", 0.6), (150, 380, "pd", 0.6)],
)
def test_other_wrong_payloads_mismatch_after_a_30deg_step(twin_g, plant_g, controller, within_s):
    """A few rows of the detection table (docs): a wrong twin is flagged within within_s
    of a 30 deg step (measured 0.27, 0.33, 0.30 s)."""
    twin = Twin(design(twin_g))
    plant = Plant(payload_model(plant_g), DT, PlantOptions(), seed=5)
    c = build_controller(controller, model=payload_model(plant_g))
    events, _ = drive(twin, plant, [(c, 0.0, 0.5), (c, 30.0, within_s + 0.1)])
    assert events and events[0][1] and 0.5 <= events[0][0] <= 0.5 + within_s


@pytest.mark.parametrize("channel", [BASE, SECOND])
@pytest.mark.parametrize("at_s", [0.45, 2.5], ids=["moving", "at-rest"])
def test_b_a_stuck_strain_channel_mismatches_within_half_a_second_naming_it(channel, at_s):
    """The plant is the twin's model; one strain channel freezes (the stuck A/D returns the
    code last converted) while the arm moves (0.45 s into a 30 deg PD step) or after it has
    settled (2.5 s): mismatch within 0.5 s naming that channel (measured 0.05 s, the stuck
    check: at 10 mV noise a live strain code repeats 18 ticks with p < 1e-12)."""
    twin = Twin(design(0))
    plant = Plant(payload_model(0), DT, PlantOptions(), seed=7)
    pd = build_controller("pd")
    events, _ = drive(twin, plant, [(pd, 30.0, at_s + 0.6)], stuck=(channel, at_s))
    name = TWIN_SIGNALS[{ANGLE: 0, BASE: 1, SECOND: 2}[channel]]
    assert events, "no mismatch"
    t, on, signals, reason = events[0]
    assert on and at_s <= t <= at_s + 0.5
    assert signals == (name,) and reason.startswith(f"{name} stuck at ")


def test_a_stuck_angle_is_found_more_slowly_and_a_noise_free_channel_not_at_all():
    """The angle's 2 mV noise keeps it on one code (4.88 mV) with q = 0.79: 111 ticks
    (0.33 s) are needed, found 0.33 s after it freezes; with noise below an LSB the check
    cannot tell a stuck code from a quiet one and is off (0)."""
    twin = Twin(design(0))
    plant = Plant(payload_model(0), DT, PlantOptions(), seed=7)
    events, _ = drive(twin, plant, [(build_controller("pd"), 30.0, 1.2)], stuck=(ANGLE, 0.45))
    assert events[0][2] == ("angle",) and 0.45 + 0.3 <= events[0][0] <= 0.45 + 0.4
    assert frozen_run_ticks(0.0, 150) == 0 and frozen_run_ticks(0.001, 150) == 0
    assert frozen_run_ticks(0.01, 150) == 18 and frozen_run_ticks(0.002, 150) == 111


def test_c_a_minute_on_matching_plants_raises_no_mismatch():
    """60 s at each of 0/75/150/380 g on its own twin, noise on: 30 deg and 100 deg steps
    every 4 s, PD for the first half, the scheduled controller for the second (no reset
    between): no mismatch; the largest residual stays below its threshold."""
    targets = (30, 130, 100, 0, -100, -70, 30)
    for payload in (0, 75, 150, 380):
        d = design(payload)
        twin = Twin(d)
        plant = Plant(payload_model(payload), DT, PlantOptions(), seed=100 + payload)
        pd = build_controller("pd")
        scheduled = build_controller("scheduled", model=payload_model(payload))
        segments = [(pd, a, 30.0 / len(targets)) for a in targets]
        segments += [(scheduled, a, 30.0 / len(targets)) for a in reversed(targets)]
        events, peaks = drive(twin, plant, segments)
        assert events == [], (payload, events)
        assert np.all(peaks < d.thresholds), (payload, peaks, d.thresholds)


def test_prediction_is_this_ticks_model_output_before_the_correction():
    """predicted = C x_pred of this tick: with the rigid body at rest (stuck, u = 0) the
    prediction is the last corrected angle; the fields name the signals in order."""
    assert tuple(f"predicted_{s}" for s in TWIN_SIGNALS) == PREDICTED_FIELDS
    twin = Twin(design(0))
    y = np.array([0.3, 0.0, 0.01, -0.02])
    twin.step(y, 0.0)
    corrected = twin.x[0]
    twin.step(y, 0.0)
    assert twin.predicted[0] == pytest.approx(corrected, abs=1e-12)
    assert twin.innovation[0] == pytest.approx(y[0] - corrected, abs=1e-12)


def test_reset_primes_from_the_measurement_and_clears_the_state():
    """A fresh or reset twin starts at the measured angle and speed (strains from rest): its
    first prediction is the measurement's angle; reset clears the residuals and a mismatch."""
    twin = Twin(design(0))
    assert not twin.primed and np.all(np.isnan(twin.predicted))
    y = np.array([1.2, 0.0, 0.0, 0.0])
    twin.step(y, 0.0)
    assert twin.primed and twin.predicted[0] == 1.2 and twin.residual_rms[0] == 0.0
    stuck = np.array([1.2, 0.0, 0.3, 0.0])  # base strain frozen at 0.3 V
    changes = [twin.step(stuck, 0.0) for _ in range(30)]
    assert twin.mismatch and changes.count(True) == 1
    assert twin.status()["mismatch"] and twin.status()["reason"].startswith("base_strain")
    twin.reset()
    assert not twin.primed and not twin.mismatch and twin.reason() is None
    assert np.all(twin.residual_rms == 0.0)
    twin.step(np.array([-0.5, 0.0, 0.0, 0.0]), 0.0)
    assert twin.predicted[0] == -0.5


def test_mismatch_clears_with_hysteresis_and_status_names_the_signals():
    """A residual over its threshold starts the mismatch after the hold (30 ms), and it
    clears only once every residual stayed below 0.7 of its threshold for 0.5 s."""
    d = design(0)
    twin = Twin(d)
    rng = np.random.default_rng(1)
    y = np.zeros(4)
    big = 4.0 * d.thresholds[2]
    t_on = t_off = None
    for k in range(900):
        y[:] = rng.normal(0.0, 0.01, 4)
        y[ANGLE] = rng.normal(0.0, 0.001)
        if 100 <= k < 300:
            y[SECOND] += big * math.sin(2 * math.pi * 0.5 * k * DT)  # slow, passes the low-pass
        if twin.step(y, 0.0):
            if twin.mismatch:
                t_on = k
                status = twin.status()
                assert status["model"] == "thesis:0" and status["mismatch"]
                assert set(status["residual_rms"]) == set(TWIN_SIGNALS)
                assert "second_strain" in twin.mismatched_signals()
                assert f"> {d.thresholds[2]:.3g} V" in status["reason"]
            else:
                t_off = k
    assert t_on is not None and 100 < t_on < 300
    assert t_off is not None and t_off - 300 >= round(0.5 / DT)
    assert twin.status() == {
        "model": "thesis:0",
        "residual_rms": dict(zip(TWIN_SIGNALS, map(float, twin.residual_rms), strict=True)),
        "mismatch": False,
        "reason": None,
    }


class _Ticks:
    """The twin behind the `step(sample)` the allocation check drives."""

    def __init__(self, twin):
        self.twin = twin

    def step(self, sample):
        self.twin.step(sample, 0.4)


def test_step_allocates_nothing_that_stays():
    """The loop's hot path: 3000 steps keep no more than 300, peak under 2 KiB."""
    twin = Twin(design(0))
    y = np.array([0.1, 0.2, 0.05, -0.05])
    twin.step(y, 0.4)
    assert_steps_keep_nothing(_Ticks(twin), y)


def test_design_is_picklable_public_and_fast():
    """The worker gets the design through multiprocessing: a pickle round trip gives a twin
    that steps identically; public() names the model, window, levels and thresholds; a new
    model's design (the normal-level simulation) takes under 2 s of compute (process CPU
    time: the machine is shared; measured 0.3 s, 1.0 s for a process's first design, which
    builds the scheduled controller)."""
    start = time.process_time()
    d = design_twin("commissioned:7", payload_model(75), Friction(0.3, 0.21, 0.12))
    assert time.process_time() - start < 2.0
    back = pickle.loads(pickle.dumps(d))
    a, b = Twin(d), Twin(back)
    rng = np.random.default_rng(3)
    for _ in range(200):
        y = rng.normal(0.0, 0.05, 4)
        u = float(rng.normal(0.0, 1.0))
        assert a.step(y, u) == b.step(y, u)
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(a.residual_rms, b.residual_rms)
    public = back.public()
    assert public["model"] == "commissioned:7" and public["window_s"] == pytest.approx(0.249)
    assert set(public["normal_rms"]) == set(TWIN_SIGNALS) == set(public["thresholds"])
    for s in TWIN_SIGNALS:
        assert public["thresholds"][s] > public["normal_rms"][s] > 0.0


def test_design_rejects_bad_models_naming_the_values():
    model = payload_model(0)
    bad_rigid = replace(model, rigid=replace(model.rigid, b1=math.nan))
    with pytest.raises(ValueError, match=r"rigid\.b1 must be a positive finite number"):
        design_twin("m", bad_rigid, FRICTION)
    bad_mode = replace(model, second_modes=(replace(model.second_modes[0], frequency_hz=-1.0),))
    with pytest.raises(ValueError, match=r"second_modes\[0\]\.frequency_hz"):
        design_twin("m", bad_mode, FRICTION)
    with pytest.raises(ValueError, match=r"friction\.kinetic_a .*nan"):
        design_twin("m", model, Friction(0.32, math.nan, 0.1))
    with pytest.raises(ValueError, match=r"must not exceed breakaway_a"):
        design_twin("m", model, Friction(0.2, 0.3, 0.1))
    with pytest.raises(ValueError, match="PayloadModel"):
        design_twin("m", {"b1": 1.0}, FRICTION)
    with pytest.raises(ValueError, match="model id"):
        design_twin("", model, FRICTION)
    with pytest.raises(ValueError, match="dt"):
        design_twin("m", model, FRICTION, dt=0.0)


def test_the_windowed_rms_is_the_rms_of_the_last_window_after_large_and_small_residuals():
    """Running sums of squares re-summed once per window: after residuals of 1e3 V the RMS
    of small ones is still exact (against the last window of the low-passed innovations)."""
    d = design(0)
    twin = Twin(d)
    rng = np.random.default_rng(2)
    history = []
    for k in range(5 * d.window_ticks + 17):
        scale = 1e3 if k < d.window_ticks else 1e-3
        y = np.array([rng.normal(0, 1e-3), 0.0, *rng.normal(0.0, scale, 2)])
        twin.step(y, 0.0)
        history.append(twin.filtered.copy())
    last = np.array(history[-d.window_ticks :])
    np.testing.assert_allclose(twin.residual_rms, np.sqrt(np.mean(last**2, axis=0)), rtol=1e-9)


def test_a_channel_at_the_ad_rail_is_not_called_stuck():
    """A saturated strain repeats the A/D's top code legitimately: a residual, not stuck."""
    twin = Twin(design(0))
    rng = np.random.default_rng(4)
    for _ in range(200):
        twin.step(np.array([rng.normal(0, 1e-3), 0.0, 9.995, rng.normal(0, 0.01)]), 0.0)
    assert twin.mismatch and twin.mismatched_signals() == ("base_strain",)
    assert "stuck" not in twin.reason() and "base_strain residual" in twin.reason()


def test_two_designs_at_once_share_no_controller_state():
    """The start-up twin is designed in a thread while a request may design another: the
    normal levels of each are those of a design alone (its controllers are shared)."""
    model = payload_model(75)
    alone = normal_levels.__wrapped__(model, FRICTION, SAMPLE_PERIOD_S)
    results: list[np.ndarray] = []
    threads = [
        threading.Thread(
            target=lambda: results.append(
                normal_levels.__wrapped__(model, FRICTION, SAMPLE_PERIOD_S)
            )
        )
        for _ in range(2)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert len(results) == 2 and all(np.array_equal(r, alone) for r in results)
