"""The oscillation watchdog on the loop core (fake clock), on the simulator (full model:
friction, backlash, noise) and the emulated DAS-1600: the LQR with the Kalman observer and
the thesis's LQR with the difference observer chatter and trip, so does synthetic chatter
of any duty cycle, frequency and large amplitude; the designed controllers (a seeded
family of payloads, steps and noise seeds), homing, the identification experiments and a
bang-bang move do not. Trip times go to test-output/oscillation-figures.json."""

import json
import math
import time
from pathlib import Path

import numpy as np
import pytest
from test_worker_core import PD_GAINS, STEP, Loop, col

from backend.control.base import Controller
from backend.control.pd import PDGains
from backend.simulation.reference import Reference
from backend.worker import Home, SelectController, StartRun
from backend.worker.commands import ControllerChange, PreparedRun, StartExperiment
from backend.worker.core import CHATTER_RMS, CHATTER_WINDOW_S
from bench.bench_chatter import CONTROLLERS, drive, experiments, stable
from hardware.daq import DaqConfig, Das1600Config
from hardware.params import PAYLOADS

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
    assert record.status == "aborted" and record.reason.startswith("oscillation: effort chattering")
    assert loop.core.estopped and loop.core.estop_reason == record.reason
    effort = col(samples, "effort")
    assert np.all(effort[record.last_tick + 1 :] == 0.0)
    chatter = np.flatnonzero(np.abs(effort) >= 4.99)[0]  # the D/A quantises 5 A a little
    FIGURES[f"lqr_chatter_to_trip_{backend}_s"] = (record.last_tick - chatter + 1) * 0.003
    assert (record.last_tick - chatter + 1) * 0.003 <= 0.31
    loop.close()


@pytest.mark.parametrize("backend", ["sim", "das1600-emulated"])
def test_the_forced_kalman_lqr_chatters_and_trips_within_1_s(backend):
    """The Kalman observer's LQR (predicted unstable, forced) chatters at +-5 A on a 100 deg
    step on most of its ticks, not all: the watchdog trips it all the same."""
    loop = Loop(backend)
    kalman = SelectController("lqr", {"observer": "kalman"})
    samples = loop.run(400, at={0: [kalman, StartRun(1, STEP, duration_s=6.0)]})
    record = loop.recorder.runs[1]
    assert record.status == "aborted", record.reason
    assert record.reason.startswith("oscillation: effort chattering at")
    assert " A limit on " in record.reason and " A RMS above 20 Hz" in record.reason
    trip_s = (record.last_tick - record.first_tick + 1) * 0.003
    FIGURES[f"lqr_kalman_step_to_trip_{backend}_s"] = trip_s
    assert trip_s <= 1.0
    assert np.all(col(samples, "effort")[record.last_tick + 1 :] == 0.0)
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


# -- the chatter criterion over the family ---------------------------------------------------

DESIGNED = [
    (controller, payload)
    for controller in CONTROLLERS
    for payload in PAYLOADS
    if controller == "vssmc" or (not controller.startswith("lqr ") and stable(controller, payload))
]
"""Every registry controller with its default gains on each payload whose linear closed loop
is stable there (what the pre-flight passes unforced), and the sliding mode (watched by its
strains only). Left out: PIDP's 0 g strain gains and the thesis-weight LQR on 75/150 g,
unstable there (they may trip), and the LQR's Kalman and difference observers."""


def designed_draws(count: int, seed: int) -> list[tuple[str, int, float, int]]:
    """Seeded draws of (controller, payload, step [deg], noise seed)."""
    rng = np.random.default_rng(seed)
    draws = []
    for _ in range(count):
        controller, payload = DESIGNED[rng.integers(len(DESIGNED))]
        step = float(rng.choice([-1.0, 1.0]) * rng.uniform(10.0, 120.0))
        draws.append((controller, payload, round(step, 1), int(rng.integers(1000))))
    return draws


@pytest.mark.parametrize(
    ("controller", "payload", "step_deg", "seed"),
    designed_draws(16, seed=18),
)
def test_a_designed_controller_never_trips_the_watchdog(controller, payload, step_deg, seed):
    """(Where the sliding mode's overshoot reaches a soft limit, that limit stops it.)"""
    name, gains = CONTROLLERS[controller]
    select = SelectController(name, gains)
    outcome = drive(
        [select, StartRun(1, Reference("step", step_deg), duration_s=5.0)], 2100, payload, seed
    )
    assert not (outcome.reason or "").startswith("oscillation"), outcome.reason
    assert controller == "vssmc" or outcome.peak < 1.0  # the sliding mode's is not judged


@pytest.mark.parametrize("kind", ["friction", "rigid", "multisine", "stepped sine"])
def test_the_identification_experiments_never_trip_the_watchdog(kind):
    """The commissioning's plans and a 4 A stepped sine up to 60 Hz, at a drawn payload: an
    open-loop plan's current is the plan, not feedback; the rigid plan's PD follows a 100 deg
    square wave."""
    plan = experiments()[kind]
    rng = np.random.default_rng(len(kind))
    payload = int(rng.choice(list(PAYLOADS)))
    outcome = drive([StartExperiment(1, plan)], plan.n_ticks + 1, payload)
    assert outcome.trip_s is None, (payload, outcome.reason)


def test_homing_never_trips_the_watchdog():
    rng = np.random.default_rng(7)
    for start_deg in (*rng.uniform(-175.0, 175.0, size=3), 170.0, -3.0):
        outcome = drive([Home()], 3000, int(rng.choice(list(PAYLOADS))), start_deg=float(start_deg))
        assert outcome.trip_s is None, (start_deg, outcome.reason)


class Chatter(Controller):
    """Synthetic chatter: `amplitude` sin(2 pi f t + phase) clipped at the limit (an
    amplitude beyond the limit puts the effort at the limit on a share of the ticks: the
    duty)."""

    name = "chatter"
    term_names = ("u",)

    def __init__(self, amplitude_a: float, frequency_hz: float, phase: float) -> None:
        self.wave = (amplitude_a, 2.0 * math.pi * frequency_hz * 0.003, phase)
        super().__init__(PDGains())

    def reset(self):
        super().reset()
        self.k = 0

    def _step(self, sample):
        amplitude, omega, phase = self.wave
        self.k += 1
        return self.saturate(amplitude * math.sin(omega * self.k + phase))


def chatter_run(amplitude_a: float, frequency_hz: float, phase: float, ticks: int):
    loop = Loop()
    controller = Chatter(amplitude_a, frequency_hz, phase)
    loop.core.submit(ControllerChange(controller, "chatter", {}, retune=False))
    loop.core.submit(PreparedRun(StartRun(1, duration_s=ticks * 0.003), None))
    loop.run(ticks + 1)
    record = loop.recorder.runs[1]
    loop.close()
    return record


def chatter_draws(count: int, seed: int, scale: float = 1.0) -> list:
    """(amplitude [A], frequency [Hz], phase): half at the limit on 50-99 % of the ticks,
    half below the limit (0.7-0.95 of it), at 25-120 Hz; with `scale`, the amplitudes (at
    most the limit) times it."""
    rng = np.random.default_rng(seed)
    draws = []
    for k in range(count):
        if k % 2:
            duty = rng.uniform(0.5, 0.99)
            amplitude = 5.0 / math.sin(math.pi * (1.0 - duty) / 2.0)
        else:
            amplitude = 5.0 * rng.uniform(0.7, 0.95)
        amplitude = amplitude if scale == 1.0 else min(amplitude, 5.0) * scale
        frequency = float(rng.uniform(25.0, 120.0))
        draw = (amplitude, frequency, float(rng.uniform(0, 2 * math.pi)))
        draws.append(pytest.param(*draw, id=f"{amplitude:.1f}A-{frequency:.0f}Hz"))
    return draws


@pytest.mark.parametrize(("amplitude_a", "frequency_hz", "phase"), chatter_draws(16, seed=4))
def test_chatter_of_any_duty_cycle_trips_within_1_s_and_says_what_it_saw(
    amplitude_a, frequency_hz, phase
):
    record = chatter_run(amplitude_a, frequency_hz, phase, ticks=1000)
    assert record.status == "aborted" and record.reason.startswith("oscillation: effort chattering")
    trip_s = (record.last_tick - record.first_tick + 1) * 0.003
    FIGURES["synthetic_chatter_to_trip_max_s"] = max(
        trip_s, FIGURES.get("synthetic_chatter_to_trip_max_s", 0.0)
    )
    assert trip_s <= 1.0
    seen_hz = float(record.reason.split("chattering at ")[1].split(" Hz")[0])
    assert abs(seen_hz - frequency_hz) <= 0.15 * frequency_hz + 2.0, record.reason
    duty = float(record.reason.split(" A limit on ")[1].split(" %")[0]) / 100
    expected = 1.0 - 2.0 / math.pi * math.asin(min(1.0, 5.0 / amplitude_a))
    assert abs(duty - expected) <= 0.1, record.reason


SMALL = 0.7 * math.sqrt(2.0) * CHATTER_RMS
"""A sine at the limit times this has 0.7 of the RMS that trips."""


@pytest.mark.parametrize(
    ("amplitude_a", "frequency_hz", "phase"), chatter_draws(6, seed=5, scale=SMALL)
)
def test_small_fast_effort_does_not_trip(amplitude_a, frequency_hz, phase):
    """Below the criterion's RMS fast effort runs on (noise, a dither): a sine of at most
    0.7 of the RMS that trips."""
    record = chatter_run(
        amplitude_a, frequency_hz, phase, ticks=round(3 * CHATTER_WINDOW_S / 0.003)
    )
    assert record.status == "completed", record.reason
