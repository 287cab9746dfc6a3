"""Identification experiments on the loop core (fake clock, no process): the excitation is
plan.value(k) at every tick, progress, cancel, E-stop, the safe state after."""

import numpy as np
import pytest
from test_worker_core import PD_GAINS, Loop, assert_tick_keeps_nothing, col, flags, place

from backend.identification.plans import (
    MultisinePlan,
    RampPlan,
    SquareWavePlan,
    SteppedSinePlan,
)
from backend.simulation.reference import Reference
from backend.worker import (
    Enable,
    EStop,
    SelectController,
    SetReference,
    StartExperiment,
    StopRun,
    UpdateGains,
)
from backend.worker.ring import FLAG_ENABLED, FLAG_RUN
from backend.worker.supervisor import _progress

SINE = SteppedSinePlan((2.0, 9.0), amplitude_a=1.0, periods=2, settle_s=0.2)
SQUARE = SquareWavePlan(amplitude_deg=20.0, period_s=0.6, periods=2)


@pytest.fixture(name="loop", params=["sim", "das1600-emulated"])
def loop_on(request):
    core_loop = Loop(request.param)
    yield core_loop
    core_loop.close()


def expected(plan):
    return np.array([plan.value(k) for k in range(plan.n_ticks)])


@pytest.mark.parametrize(
    "plan",
    [
        SINE,
        RampPlan(peak_a=0.4, rate_a_per_s=2.0, rest_s=0.05),
        MultisinePlan(f_min_hz=2.0, f_max_hz=20.0, components=5, period_s=0.3, peak_a=1.0),
    ],
    ids=["stepped-sine", "ramp", "multisine"],
)
def test_an_open_loop_plan_drives_the_current_tick_by_tick(loop, plan):
    n = plan.n_ticks
    samples = loop.run(n + 20, at={5: [StartExperiment(1, plan)]})
    record = loop.recorder.runs[1]
    assert record.status == "completed" and record.lost == 0
    assert (record.first_tick, record.last_tick) == (5, 5 + n - 1)
    # The sim takes the current as it is; the emulated card's 12-bit D/A quantises it.
    lsb = 0.0 if loop.config.backend == "sim" else 10.0 / 4096
    np.testing.assert_allclose(record.signal("effort"), expected(plan), rtol=0, atol=lsb)
    assert np.all(record.signal("reference") == 0.0)
    effort = col(samples, "effort")
    assert np.all(effort[:5] == 0.0) and np.all(effort[5 + n :] == 0.0)  # safe after
    assert not np.any(flags(samples)[5 + n :] & (FLAG_ENABLED | FLAG_RUN))
    assert record.experiment == {"plan": type(plan).__name__, "mode": plan.mode, "n_ticks": n}


def test_a_closed_loop_plan_is_the_reference_of_its_own_pd(loop):
    n = SQUARE.n_ticks
    loop.run(
        n + 10,
        at={0: [SelectController("pd", PD_GAINS), SetReference(Reference("step", 5.0))]},
    )
    loop.collect()
    # Restart from the first tick of an experiment started after the live controller.
    start = loop.core.tick
    loop.run(n + 10, at={start + 2: [StartExperiment(2, SQUARE)]})
    record = loop.recorder.runs[2]
    assert record.status == "completed" and record.controller == "pd"
    assert record.gains == {"kp": 1.3, "kd": 0.62}
    np.testing.assert_array_equal(record.signal("reference"), expected(SQUARE))
    # PD 1.3/0.62 on the recorded samples gives the recorded effort.
    ref, angle, speed = (record.signal(c) for c in ("reference", "angle", "speed"))
    lsb = 1e-9 if loop.config.backend == "sim" else 10.0 / 4096
    np.testing.assert_allclose(
        record.signal("effort"), np.clip(1.3 * (ref - angle) - 0.62 * speed, -5, 5), atol=lsb
    )
    assert loop.core.controller_name == "pd" and loop.core.gains == PD_GAINS  # live one kept
    assert not loop.core.enabled


def test_progress_cancel_ends_stopped_with_zero_current():
    loop = Loop()
    samples = loop.run(400, at={10: [StartExperiment(1, SINE)], 210: [StopRun()]})
    record = loop.recorder.runs[1]
    assert record.status == "stopped" and record.last_tick == 209
    effort = col(samples, "effort")
    assert np.any(effort[10:210] != 0.0) and np.all(effort[210:] == 0.0)
    assert not loop.core.enabled and loop.core.run_id == 0
    loop.close()


def test_progress_fraction_elapsed_and_eta_from_the_newest_tick():
    loop = Loop()
    loop.run(10 + 100, at={10: [StartExperiment(1, SINE)]})
    record = loop.recorder.active
    recent = loop.ring.latest(5)
    progress = _progress(record, recent, 0.003)
    assert progress["run_id"] == 1 and progress["n_ticks"] == SINE.n_ticks
    assert progress["ticks_done"] == 100
    assert progress["fraction"] == pytest.approx(100 / SINE.n_ticks)
    assert progress["elapsed_s"] == pytest.approx(0.3)
    assert progress["eta_s"] == pytest.approx((SINE.n_ticks - 100) * 0.003)
    loop.close()


def test_an_estop_during_an_experiment_aborts_it_and_refuses_a_new_one():
    loop = Loop()
    samples = loop.run(300, at={0: [StartExperiment(1, SINE)], 100: [EStop("test")]})
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason == "test"
    assert np.all(col(samples, "effort")[100:] == 0.0)
    loop.run(5, at={loop.core.tick: [StartExperiment(2, SINE)]})
    assert 2 not in loop.recorder.runs and loop.kinds()[-1] == "rejected"
    assert loop.events[-1]["run_id"] == 2 and "E-stop latched" in loop.events[-1]["reason"]
    loop.close()


def test_the_angle_soft_limit_trips_an_open_loop_experiment():
    """The last resort (the controlled stop before the limit: tests/test_worker_limit_stop.py),
    for an arm put past the limit mid-experiment."""
    loop = Loop(angle_limits_rad=(-0.5, 0.5))
    push = RampPlan(peak_a=0.3, rate_a_per_s=3.0, rest_s=0.0)
    loop.run(50, at={0: [StartExperiment(1, push)]})
    place(loop, 30.0)
    samples = loop.run(push.n_ticks - 50)
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason.startswith("angle soft limit")
    trip = record.last_tick
    assert np.all(col(samples, "effort")[trip + 1 :] == 0.0)
    loop.close()


def test_the_experiment_ends_disabled_even_if_the_loop_was_enabled():
    loop = Loop()
    loop.send(SelectController("pd", PD_GAINS), Enable())
    loop.run(SINE.n_ticks + 20, at={5: [StartExperiment(1, SINE)], 50: [UpdateGains({"kp": 3.0})]})
    assert not loop.core.enabled and loop.core.gains == {"kp": 3.0, "kd": 1.4}
    loop.close()


def test_the_preparer_rejects_plans_that_cannot_run():
    loop = Loop()
    fast = SteppedSinePlan((2.0,), amplitude_a=1.0, dt=0.001)
    with pytest.raises(ValueError, match="period"):
        loop.send(StartExperiment(1, fast))
    with pytest.raises(ValueError, match="run_id"):
        StartExperiment(0, SINE)
    with pytest.raises(ValueError, match="not an excitation plan"):
        StartExperiment(1, Reference())
    loop.close()


def test_an_experiment_tick_allocates_nothing_but_floats():
    loop = Loop()
    plan = SteppedSinePlan((3.0,), amplitude_a=1.0, periods=60, settle_s=0.0)
    loop.run(50, at={0: [StartExperiment(1, plan)]})
    core = loop.core

    assert_tick_keeps_nothing(core, first_tick=50)
    assert core.run_id == 1
    loop.close()
