"""The oscillation watchdog on the loop core (fake clock), on the simulator (full model:
friction, backlash, noise) and the emulated DAS-1600: the thesis's LQR with the difference
observer chatters at +-5 A and trips; a PD step and a bang-bang move do not. The time from
the chatter's start to the trip goes to test-output/oscillation-figures.json."""

import json
import time
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, STEP, Loop, col

from backend.control.base import Controller
from backend.control.pd import PDGains
from backend.worker import SelectController, StartRun
from backend.worker.commands import ControllerChange, PreparedRun
from hardware.daq import DaqConfig, Das1600Config

FIGURES: dict[str, float] = {}


@pytest.fixture(autouse=True, scope="module")
def write_figures():
    yield
    out = Path("test-output")
    out.mkdir(exist_ok=True)
    (out / "oscillation-figures.json").write_text(json.dumps(FIGURES, indent=2) + "\n")


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_thesis_lqr_chatters_and_trips_the_oscillation_watchdog(backend):
    loop = Loop(backend)
    lqr = SelectController("lqr", {"observer": "difference"})
    samples = loop.run(1000, at={0: [lqr, StartRun(1, STEP, duration_s=3.0)]})
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason.startswith("oscillation: effort at the 5 A")
    assert loop.core.estopped and loop.core.estop_reason == record.reason
    effort = col(samples, "effort")
    assert np.all(effort[record.last_tick + 1 :] == 0.0)
    chatter = np.flatnonzero(np.abs(effort) >= 4.99)[0]  # the D/A quantises 5 A a little
    FIGURES[f"lqr_chatter_to_trip_{backend}_s"] = (record.last_tick - chatter + 1) * 0.003
    assert (record.last_tick - chatter + 1) * 0.003 <= 0.31
    loop.close()


def test_the_watchdog_can_be_switched_off():
    loop = Loop(oscillation_watchdog=False)
    lqr = SelectController("lqr", {"observer": "difference"})
    loop.run(400, at={0: [lqr, StartRun(1, STEP, duration_s=1.0)]})
    assert loop.recorder.runs[1].status == "completed" and not loop.core.estopped
    loop.close()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_a_pd_step_of_100_deg_does_not_trip(backend):
    loop = Loop(backend)
    loop.run(1700, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP, duration_s=5.0)]})
    assert loop.recorder.runs[1].status == "completed" and not loop.core.estopped
    loop.close()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_thesis_sliding_mode_chatters_by_design_and_runs_to_its_end(backend):
    """Sec 4.2's VSSMC switches at +-5 A nearly every tick while it slides: that is its law,
    not instability, so only the strain criterion watches it."""
    loop = Loop(backend)
    samples = loop.run(2800, at={0: [SelectController("vssmc"), StartRun(1, STEP, duration_s=8.0)]})
    record = loop.recorder.runs[1]
    assert record.status == "completed" and not loop.core.estopped
    run_effort = col(samples, "effort")[record.first_tick : record.last_tick + 1]
    assert np.mean(np.abs(run_effort) >= 4.99) > 0.9  # it did chatter at the limit
    assert np.count_nonzero(np.diff(np.sign(run_effort))) > 1000
    loop.close()


class BangBang(Controller):
    """A time-optimal-like move: full current one way, then the other, then off (two sign
    changes: accelerate, brake)."""

    name = "bangbang"
    term_names = ("u",)

    def reset(self):
        super().reset()
        self.k = 0

    def _step(self, sample):
        self.k += 1
        return 5.0 if self.k <= 100 else -5.0 if self.k <= 200 else 5.0 if self.k <= 205 else 0.0


def test_a_bang_bang_move_with_two_sign_changes_does_not_trip():
    loop = Loop()
    loop.core.submit(ControllerChange(BangBang(PDGains()), "bangbang", {}, retune=False))
    loop.core.submit(PreparedRun(StartRun(1, duration_s=1.0), None))
    samples = loop.run(340)
    assert loop.recorder.runs[1].status == "completed" and not loop.core.estopped
    assert np.count_nonzero(np.abs(col(samples, "effort")) >= 5.0) > 200
    loop.close()


def test_the_watchdog_costs_little_per_tick():
    """Per-tick cost of the watchdog while a run drives the motor (reported in the notes)."""
    loop = Loop()
    loop.run(10, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    began = time.perf_counter()
    for _ in range(3000):
        loop.core._watch_oscillation()
    per_tick_s = (time.perf_counter() - began) / 3000
    FIGURES["watchdog_per_tick_us"] = per_tick_s * 1e6
    assert per_tick_s < 50e-6 and not loop.core.estopped
    loop.close()


def test_a_strain_at_the_ad_limit_for_150_ms_trips():
    """A DAS-1601 with the base strain on its +-0.1 V range: a 100 deg step's base strain
    (about 0.8 V/A at up to 5 A) sits at the A/D limit."""
    daq = DaqConfig(das1600=Das1600Config(model="1601", gain_codes=(0, 0, 2, 0)))
    loop = Loop("das1600-emulated", daq_config=daq)
    samples = loop.run(300, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    record = loop.recorder.runs[1]
    assert record.reason == "oscillation: base strain at the A/D limit for 0.15 s"
    saturated = np.abs(col(samples, "base_strain")) >= col(samples, "base_strain").max() * 0.99
    last = record.last_tick
    assert np.all(saturated[last - 49 : last + 1]) and not saturated[last - 50]  # 0.15 s
    assert np.all(col(samples, "effort")[last + 1 :] == 0.0)
    loop.close()
