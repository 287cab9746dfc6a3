"""The digital twin in the loop core on a fake clock: its predictions and residual
RMS in the ring (NaN without a twin), FLAG_TWIN_MISMATCH and the twin_mismatch / twin_match
events, SetTwin prepared off the tick and installed at a tick boundary, a stuck A/D input of
the emulated DAS-1600, a failing twin dropped while the loop runs on, no allocation per
tick with the twin on, the stored predicted channels; on a real worker process, a restart
after a death keeps the twin."""

import dataclasses
import errno
import os
import signal

import numpy as np
import pytest
from test_api import wait_for
from test_worker_core import PD_GAINS, Loop, assert_tick_keeps_nothing, col, flags

from backend.app.plant_models import thesis_models
from backend.control.twin import PREDICTED_FIELDS, Twin, design_twin
from backend.simulation.reference import Reference
from backend.storage.recorder import columns_of
from backend.storage.signals import CHANNELS, EXTRA_CHANNELS
from backend.worker import (
    Enable,
    HardwareWorker,
    InjectFault,
    ResetEStop,
    SelectController,
    SetReference,
    SetTwin,
    StartRun,
    StopRun,
    WorkerConfig,
)
from backend.worker.commands import PreparedTwin
from backend.worker.ring import FLAG_TWIN_MISMATCH, TWIN_RMS_FIELDS
from hardware.daq import DaqConfig

PERIOD_S = 0.003
BASE_STRAIN_INPUT = DaqConfig().das1600.channels.base_strain


@pytest.fixture(scope="module")
def design():
    model = {m.id: m for m in thesis_models()}["thesis:0"]
    return design_twin(model.id, model.model, model.friction, PERIOD_S)


def predicted(samples):
    return np.column_stack([col(samples, name) for name in PREDICTED_FIELDS])


def twin_events(loop):
    return [e for e in loop.events if e["event"].startswith("twin")]


def test_without_a_twin_the_predicted_fields_are_nan_and_never_flagged():
    loop = Loop()
    samples = loop.run(50)
    assert np.isnan(predicted(samples)).all()
    assert np.isnan(np.column_stack([col(samples, n) for n in TWIN_RMS_FIELDS])).all()
    assert not (flags(samples) & FLAG_TWIN_MISMATCH).any()
    loop.close()


def test_a_configured_twin_predicts_every_tick_of_a_matching_plant(design):
    loop = Loop(twin=design)
    samples = loop.run(
        600,
        at={
            0: [SelectController("pd", PD_GAINS), Enable()],
            50: [SetReference(Reference("step", 30.0))],
        },
    )
    guess = predicted(samples)
    assert np.isfinite(guess).all()
    # the prediction (before this tick's correction) follows the 30 deg move
    angle = col(samples, "angle")
    error = guess[:, 0] - angle
    assert np.sqrt(np.mean(error**2)) < np.radians(1.0) and np.abs(error).max() < np.radians(5.0)
    assert angle[-1] > np.radians(25.0)
    rms = np.column_stack([col(samples, n) for n in TWIN_RMS_FIELDS])
    assert np.isfinite(rms).all() and (rms[-1] < design.thresholds).all()
    assert not (flags(samples) & FLAG_TWIN_MISMATCH).any() and twin_events(loop) == []
    assert loop.core.twin_model == "thesis:0"
    loop.close()


def test_set_twin_applies_at_a_tick_boundary_and_none_removes_it(design):
    loop = Loop()
    samples = loop.run(100, at={40: [SetTwin(design)], 80: [SetTwin(None)]})
    ticks = col(samples, "tick").astype(int)
    on = np.isfinite(predicted(samples)).all(axis=1)
    assert not on[ticks < 40].any() and on[(ticks >= 40) & (ticks < 80)].all()
    assert not on[ticks >= 80].any()
    events = [e for e in loop.events if e["event"] == "twin"]
    assert [(e["tick"], e["model"]) for e in events] == [(40, "thesis:0"), (80, None)]
    assert events[0]["design"]["thresholds"].keys() == {"angle", "base_strain", "second_strain"}
    loop.close()


def test_bad_twins_are_refused_before_they_reach_the_loop(design):
    loop = Loop()
    other_period = dataclasses.replace(design, dt=0.001)
    with pytest.raises(ValueError, match="period"):
        loop.send(SetTwin(other_period))
    with pytest.raises(ValueError, match="TwinDesign"):
        loop.send(SetTwin("thesis:0"))
    with pytest.raises(ValueError, match="twin"):
        WorkerConfig(twin=other_period)
    with pytest.raises(ValueError, match="fault must be one of"):
        InjectFault("melt_card")
    loop.close()


def test_a_stuck_strain_input_is_a_mismatch_naming_it_within_half_a_second(design):
    """The emulated card's base-strain input sticks mid-move (its A/D code frozen): the
    twin flags base_strain, the flag is on from that tick, a run records the event."""
    loop = Loop("das1600-emulated", twin=design)
    loop.run(
        300,
        at={
            0: [SelectController("pd", PD_GAINS), Enable()],
            10: [StartRun(1, Reference("sine", 30.0, period_s=2.0))],
        },
    )
    stuck_tick = loop.core.tick
    samples = loop.run(200, at={stuck_tick: [InjectFault("stick_channel", (BASE_STRAIN_INPUT,))]})
    assert [e["event"] for e in loop.events if e["event"] == "fault_injected"] == ["fault_injected"]
    mismatches = [e for e in loop.events if e["event"] == "twin_mismatch"]
    assert len(mismatches) == 1, twin_events(loop)
    event = mismatches[0]
    assert event["signals"] == ["base_strain"] and "base_strain" in event["reason"]
    assert 0 < (event["tick"] - stuck_tick) * PERIOD_S <= 0.5
    flagged = col(samples, "tick")[(flags(samples) & FLAG_TWIN_MISMATCH) != 0]
    assert flagged[0] == event["tick"] and flagged[-1] == samples[-1, 0]
    strain = col(samples, "base_strain")[col(samples, "tick") > stuck_tick]
    assert np.ptp(strain) == 0.0  # the code it last converted, forever

    loop.run(5, at={loop.core.tick: [SetTwin(None)]})  # removing it: the mismatch ends
    assert [e["event"] for e in twin_events(loop)][-2:] == ["twin_match", "twin"]
    loop.send(StopRun())
    loop.run(2)
    record = loop.recorder.runs[1]
    summary = record.twin_summary(PERIOD_S)
    assert summary["model"] == "thesis:0" and summary["mismatch"] is True
    assert summary["events"][0]["signals"] == ["base_strain"]
    assert summary["events"][-1]["match"] is True
    assert summary["events"][0]["t"] > 0.0  # the sample's t from the run's first
    assert summary["residual_rms_max"].keys() == {"angle", "base_strain", "second_strain"}
    loop.close()


def test_a_fault_the_backend_lacks_is_rejected_and_changes_nothing(design):
    loop = Loop("sim", twin=design)
    loop.send(InjectFault("stick_channel", (2,)))
    loop.run(3)
    rejected = [e for e in loop.events if e["event"] == "rejected"]
    assert len(rejected) == 1 and "sim backend has no stick_channel" in rejected[0]["reason"]
    loop.close()


def test_a_daq_error_leaves_the_predictions_nan_and_the_reopened_daq_primes_the_twin(design):
    loop = Loop("das1600-emulated", twin=design)
    card = loop.daq.rig.card
    loop.run(20, at={0: [SelectController("pd", PD_GAINS), Enable()]})
    card.fail_io(count=None, error=errno.EIO)
    failed = loop.run(10)
    assert np.isnan(predicted(failed)).all()
    card.fail_io(count=0)
    reopened = loop.run(10, at={loop.core.tick: [ResetEStop()]})
    assert not loop.core.daq_failed and np.isfinite(predicted(reopened)[1:]).all()
    assert loop.core.twin.primed and not loop.core.twin.mismatch
    loop.close()


class FailingTwin(Twin):
    """A twin whose steps fail once it is in the loop (its constructor's warm-up step runs)."""

    armed = False

    def step(self, measured, applied_a):
        if self.armed:
            raise FloatingPointError("diverged")
        return super().step(measured, applied_a)


def test_a_twin_that_raises_is_dropped_and_the_loop_runs_on(design):
    loop = Loop()
    loop.run(5, at={0: [SelectController("pd", PD_GAINS), Enable()]})
    failing = FailingTwin(design)
    failing.armed = True
    loop.core.submit(PreparedTwin(failing, design))
    samples = loop.run(20)
    failed = [e for e in loop.events if e["event"] == "twin_failed"]
    assert len(failed) == 1 and "FloatingPointError: diverged" in failed[0]["reason"]
    assert loop.core.twin is None and loop.core.enabled and loop.core.estop_reason is None
    assert np.isnan(predicted(samples)).all()
    loop.close()


def test_the_tick_with_the_twin_allocates_nothing_that_stays(design):
    loop = Loop(twin=design)
    loop.run(200, at={0: [SelectController("pd", PD_GAINS), SetReference(Reference()), Enable()]})
    assert_tick_keeps_nothing(loop.core, first_tick=200)
    assert np.isfinite(loop.core._predicted).all()
    loop.close()


def test_a_restarted_worker_runs_the_twin_it_was_given(design):
    """SetTwin on a real worker; SIGKILL; the supervisor's new worker runs the same twin
    (its config keeps it), predictions in the ring again."""
    worker = HardwareWorker(WorkerConfig(realtime=False, watchdog_s=10.0))
    worker.start()
    try:
        worker.set_twin(design)
        assert worker.config.twin is design
        wait_for(lambda: (worker.status()["twin"] or {}).get("model"), 10.0, "the twin")
        pid = worker.pid
        os.kill(pid, signal.SIGKILL)
        wait_for(
            lambda: worker.status()["worker_restarts"] == 1 and worker.status()["alive"],
            60.0,
            "the restart",
        )
        assert worker.pid != pid
        status = worker.status()
        assert status["twin"]["model"] == "thesis:0" and status["twin"]["mismatch"] is False
        index = worker.write_index
        wait_for(lambda: worker.write_index > index + 5, 10.0, "new ticks")
        batch = worker.read_samples(index)
        assert np.isfinite(predicted(batch.data)).all()
    finally:
        worker.stop()


def test_stored_samples_take_the_predicted_channels_after_the_seven_or_none():
    block = np.arange(50.0).reshape(5, 10)
    assert len(columns_of(block)) == 10 and len(columns_of(block[:, :7])) == 7
    mapping = {name: block[:, i] for i, name in enumerate(CHANNELS + EXTRA_CHANNELS)}
    np.testing.assert_array_equal(columns_of(mapping)[9], block[:, 9])
    with pytest.raises(ValueError, match=r"shape \(T, 7\), not \(5, 8\).*predicted_angle"):
        columns_of(block[:, :8])
    del mapping["predicted_base_strain"]
    with pytest.raises(ValueError, match="optionally all of predicted_angle"):
        columns_of(mapping)
