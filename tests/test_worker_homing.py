"""Homing (`Home`, `StartRun(home_first=True)`) and the recovery after a soft-limit trip, on
the loop core with a fake clock: the default simulator (friction, backlash, noise) and the
emulated DAS-1600. Homing times are written to test-output/homing-figures.json."""

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, Loop, col, place

from backend.control.homing import HOME_SPEED_RAD_S
from backend.simulation.reference import Reference
from backend.worker import Enable, EStop, Home, ResetEStop, SelectController, StartRun
from backend.worker.commands import PreparedRun
from hardware.plant import PlantOptions
from hardware.sensors import ADC_LSB_V, SensorCalibration

FIGURES: dict[str, float] = {}
START_READING_DEG = 0.5 + math.degrees(
    (ADC_LSB_V + 3.0 * PlantOptions().noise_std_v[0]) / SensorCalibration().angle_v_per_rad
)
"""Where a homed run's recorded start may read: homing leaves the arm at rest with its mean
reading over 0.1 s within 0.5 deg; the run's first sample is one more reading, off by up
to one A/D step of the pot (0.14 deg) and three sigma of its noise (0.17 deg)."""


def run_until(loop: Loop, kinds: set[str], max_ticks: int, at=None) -> np.ndarray:
    """Ticks (and `at` commands) until an event of `kinds` arrives; the samples."""
    chunks, seen = [loop.run(1, at=at)], len(loop.events)
    while not any(e["event"] in kinds for e in loop.events[seen - 1 :]):
        assert loop.core.tick < max_ticks, f"no {kinds} within {max_ticks} ticks"
        chunks.append(loop.run(50))
    return np.concatenate(chunks)


def event(loop: Loop, kind: str) -> dict:
    return next(e for e in reversed(loop.events) if e["event"] == kind)


@pytest.fixture(autouse=True, scope="module")
def write_figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "homing-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


@pytest.mark.parametrize("start_deg", [100.0, 170.0, -170.0, 3.0, -0.8])
def test_home_brings_the_arm_to_0_gently_and_leaves_it_there(start_deg):
    loop = Loop()
    place(loop, start_deg)
    samples = run_until(loop, {"homed", "home_failed"}, 5000, at={0: [Home()]})
    homed = event(loop, "homed")
    # At rest: at 0.05 rad/s homing ended on an arm crawling through 0 (0.03-0.044 rad/s
    # over 12 seeds), which then coasted up to 0.56 deg past.
    assert abs(homed["angle_deg"]) <= 0.5 and abs(homed["speed_rad_s"]) <= 0.015
    assert homed["elapsed_s"] < 8.0  # well within the 15 s timeout
    FIGURES[f"home_from_{start_deg:g}_deg_s"] = homed["elapsed_s"]
    assert np.max(np.abs(col(samples, "effort"))) <= 2.0 + 1e-12
    assert np.all(col(samples, "run_id") == 0)  # homing is not a run
    assert not loop.core.homing and not loop.core.enabled  # the state it found: disabled
    after = loop.run(333)
    assert np.all(col(after, "effort") == 0.0)
    # Friction keeps it there, at rest: the mean reading stays home (single readings of an
    # arm resting near 0.5 deg flicker across it by A/D steps and noise).
    assert abs(np.degrees(np.mean(col(after, "angle")))) <= 0.5
    assert np.max(np.abs(col(after, "speed"))) <= HOME_SPEED_RAD_S
    loop.close()


def test_home_on_the_emulated_das1600():
    loop = Loop("das1600-emulated")
    place(loop, 100.0)
    run_until(loop, {"homed", "home_failed"}, 5000, at={0: [Home()]})
    homed = event(loop, "homed")
    assert abs(homed["angle_deg"]) <= 0.5 and homed["elapsed_s"] < 8.0
    assert loop.daq.rig.card.dac_codes[0] == 0  # zero current once home
    loop.close()


def test_a_home_first_run_starts_at_home_on_the_next_tick_without_the_homing_ticks():
    loop = Loop()
    place(loop, 100.0)
    start = StartRun(1, Reference("step", 30.0), duration_s=1.0, home_first=True)
    samples = run_until(
        loop, {"run_ended"}, 6000, at={0: [SelectController("pd", PD_GAINS), start]}
    )
    homed, started = event(loop, "homed"), event(loop, "run_started")
    assert started["tick"] == homed["tick"] + 1 and started["home_first"]
    record = loop.recorder.runs[1]
    assert record.first_tick == started["tick"] and record.status == "completed"
    assert abs(math.degrees(record.signal("angle")[0])) <= 0.5
    homing = samples[: homed["tick"] + 1]
    assert np.all(col(homing, "run_id") == 0) and np.any(col(homing, "effort") != 0.0)
    loop.close()


def test_a_homing_that_times_out_fails_and_refuses_the_home_first_run():
    loop = Loop()
    place(loop, 100.0)
    start = StartRun(1, Reference("step", 30.0), home_first=True)
    loop.send(SelectController("pd", PD_GAINS))
    loop.core.submit(PreparedRun(start, None, loop.preparer.prepare(Home(timeout_s=0.5))))
    samples = loop.run(300)
    failed = event(loop, "home_failed")
    assert failed["reason"].startswith("not home within 0.5 s: at ")
    assert failed["elapsed_s"] == pytest.approx(0.5, abs=0.004)
    rejected = event(loop, "rejected")
    assert rejected["run_id"] == 1 and rejected["reason"].startswith("homing failed: not home")
    assert 1 not in loop.recorder.runs and not loop.core.enabled
    assert np.all(col(samples, "effort")[170:] == 0.0)  # no current after the failure
    loop.close()


def test_home_is_refused_while_a_run_is_active():
    loop = Loop()
    loop.run(10, at={0: [SelectController("pd", PD_GAINS), StartRun(1, Reference("step", 10.0))]})
    loop.run(2, at={loop.core.tick: [Home()]})
    assert event(loop, "home_failed")["reason"] == "run 1 is active: stop it or wait for it to end"
    assert loop.recorder.runs[1].status == "running"
    loop.close()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_recovery_after_the_arm_coasted_past_the_soft_limit(backend):
    """Past 180 deg -> a run trips -> reset enters recovery -> only Home (<= 1 A, toward
    the range) moves it -> back inside ends the recovery -> a normal run works."""
    loop = Loop(backend)
    place(loop, 185.0)  # where the arm coasted to
    step = Reference("step", 30.0)
    loop.run(3, at={0: [SelectController("pd", PD_GAINS), StartRun(1, step)]})
    assert loop.recorder.runs[1].reason.startswith("angle soft limit")
    loop.run(2, at={loop.core.tick: [ResetEStop()]})
    assert not loop.core.estopped and loop.core.recovery.startswith("the arm is at 18")
    assert event(loop, "recovery")["reason"] == loop.core.recovery
    loop.run(
        2, at={loop.core.tick: [Enable(), StartRun(2, step), StartRun(3, step, home_first=True)]}
    )
    refused = [e for e in loop.events if e["event"] == "rejected"]
    assert len(refused) == 3 and all(e["reason"].startswith("recovery: ") for e in refused)
    assert np.all(col(loop.run(20), "effort") == 0.0)
    samples = run_until(loop, {"homed", "home_failed"}, 8000, at={loop.core.tick: [Home()]})
    effort, angle = col(samples, "effort"), col(samples, "angle")
    outside = angle > math.pi
    assert np.any(outside) and np.all(effort[outside] <= 0.0)  # only toward the range
    assert np.max(np.abs(effort)) <= 1.0 + 1e-12
    ended = event(loop, "recovery_ended")
    assert loop.core.recovery is None and ended["tick"] > event(loop, "homing_started")["tick"]
    assert abs(event(loop, "homed")["angle_deg"]) <= 0.5
    FIGURES[f"recovery_home_from_185_deg_{backend}_s"] = event(loop, "homed")["elapsed_s"]
    loop.run(500, at={loop.core.tick: [StartRun(4, step, duration_s=1.0)]})
    assert loop.recorder.runs[4].status == "completed"
    loop.close()


def test_an_estop_during_homing_cuts_the_current_and_refuses_the_waiting_run():
    loop = Loop("das1600-emulated")
    place(loop, 100.0)
    start = StartRun(1, Reference("step", 30.0), home_first=True)
    samples = loop.run(200, at={0: [SelectController("pd", PD_GAINS), start], 100: [EStop()]})
    failed = event(loop, "home_failed")
    assert (failed["tick"], failed["reason"]) == (100, "operator E-stop")
    assert event(loop, "rejected")["reason"] == "homing failed: operator E-stop"
    assert np.any(col(samples, "effort")[:100] != 0.0) and np.all(
        col(samples, "effort")[100:] == 0.0
    )
    assert loop.daq.rig.card.dac_codes[0] == 0 and not loop.core.homing
    loop.close()
