"""The loop core on a fake clock: states, commands, runs, safety, on the simulator and the
emulated DAS-1600. No process, no sleeping: each tick advances the clock one period."""

import dataclasses
import errno
import math
import tracemalloc

import numpy as np
import pytest

from backend.control.base import Controller
from backend.control.pd import PD, PDGains
from backend.control.registry import CONTROLLERS, build_controller
from backend.simulation.reference import Reference
from backend.simulation.runner import simulate
from backend.worker import (
    Disable,
    Enable,
    EStop,
    LoopCore,
    ResetEStop,
    RunRecorder,
    SampleRing,
    SelectController,
    SetReference,
    StartRun,
    StopRun,
    UpdateGains,
    WorkerConfig,
    run_loop,
)
from backend.worker.commands import CommandPreparer, ControllerChange, PreparedRun, retune
from backend.worker.ring import (
    FIELD,
    FLAG_DAQ_FAULT,
    FLAG_ENABLED,
    FLAG_ESTOP,
    FLAG_OVERRUN,
    TERM_SLOTS,
)
from backend.worker.supervisor import outputs_enabled
from hardware.daq import DaqConfig, SimConfig, create_daq
from hardware.plant import Plant, PlantOptions

PERIOD_NS = 3_000_000
STEP = Reference("step", 100.0)
PD_GAINS = {"kp": 2.9, "kd": 1.4}


def place(loop: "Loop", angle_deg: float) -> None:
    """The arm at rest at `angle_deg` (the plant behind either backend)."""
    if loop.config.backend == "sim":
        loop.daq.plant.reset(math.radians(angle_deg))
    else:
        loop.daq.rig.plant.reset(math.radians(angle_deg))
        loop.daq.rig.refresh_inputs()


class FakeClock:
    """Time moves only in the loop's own calls: each read of the clock advances `step_ns`
    (lateness and compute time), a wait jumps to the deadline plus `delays_ns[k]`."""

    def __init__(self, step_ns: int = 20_000, delays_ns: dict[int, int] | None = None):
        self.t = 0
        self.step_ns = step_ns
        self.delays_ns = delays_ns or {}
        self.waits = 0

    def now_ns(self) -> int:
        self.t += self.step_ns
        return self.t

    def wait_until(self, deadline_ns: int) -> None:
        self.t = max(self.t, deadline_ns) + self.delays_ns.get(self.waits, 0)
        self.waits += 1


class Loop:
    """A core on a DAQ, with the ring, the events and a recorder, driven tick by tick."""

    def __init__(self, backend="sim", clock=None, daq_config=None, **config):
        self.config = WorkerConfig(
            backend=backend,
            daq=daq_config or DaqConfig(),
            realtime=False,
            ring_capacity=8192,
            **config,
        )
        self.daq = create_daq(backend, self.config.daq).open()
        self.ring = SampleRing.create(self.config.ring_capacity)
        self.events = []
        self.core = LoopCore(self.config, self.daq, self.ring, self.events.append)
        self.preparer = self.config.command_preparer()
        self.recorder = RunRecorder(self.config.period_s)
        self.clock = clock or FakeClock()
        self._read = 0
        self._events_fed = 0

    def send(self, *commands):
        for command in commands:
            self.core.submit(self.preparer.prepare(command))

    def run(self, ticks: int, at: dict | None = None) -> np.ndarray:
        """`ticks` more ticks; `at[k]` (commands) are sent just before tick k. New samples."""
        at = at or {}
        stop_at = self.core.tick + ticks

        def should_stop():
            self.send(*at.get(self.core.tick, ()))
            return self.core.tick >= stop_at

        first = self.ring.write_index
        run_loop(self.core, self.clock, PERIOD_NS, should_stop)
        self.collect()
        return self.ring.read_since(first).data

    def collect(self):
        for event in self.events[self._events_fed :]:
            self.recorder.feed_event(event)
        self._events_fed = len(self.events)
        batch = self.ring.read_since(self._read)
        self._read = batch.next_index
        self.recorder.feed_samples(batch)

    def kinds(self):
        return [e["event"] for e in self.events]

    def close(self):
        self.core.shutdown("test over")
        self.ring.close()


@pytest.fixture(params=["sim", "das1600-emulated"])
def loop(request):
    loop = Loop(request.param)
    yield loop
    loop.close()


def col(samples, name):
    return samples[:, FIELD[name]]


def flags(samples):
    return col(samples, "flags").astype(int)


# -- states ----------------------------------------------------------------------------------


def test_the_loop_samples_and_publishes_from_start_up_with_zero_current(loop):
    samples = loop.run(50)
    np.testing.assert_array_equal(col(samples, "tick"), np.arange(50))
    np.testing.assert_allclose(col(samples, "t"), np.arange(50) * 0.003)
    assert np.all(col(samples, "effort") == 0.0)
    assert np.all(np.isfinite(col(samples, "angle")))
    assert not np.any(flags(samples) & FLAG_ENABLED)
    assert np.all(col(samples, "lateness_s") > 0.0) and np.all(col(samples, "compute_s") > 0.0)


def test_enable_drives_the_controller_and_disable_zeroes_it(loop):
    samples = loop.run(
        300,
        at={
            0: [SelectController("pd", PD_GAINS), SetReference(STEP)],
            10: [Enable()],
            200: [Disable()],
        },
    )
    effort = col(samples, "effort")
    assert np.all(effort[:10] == 0.0) and np.all(effort[200:] == 0.0)
    assert effort[10] == pytest.approx(5.0, abs=0.01)  # 2.9 * 1.75 rad saturates at 5 A
    assert np.all(flags(samples)[10:200] & FLAG_ENABLED)
    assert col(samples, "angle")[199] > 0.5
    assert col(samples, "term_0")[10] == pytest.approx(2.9 * math.radians(100.0), abs=0.03)


def test_enable_without_a_controller_is_refused():
    loop = Loop()
    with pytest.raises(ValueError, match="no controller selected"):
        loop.send(Enable())
    loop.core.submit(Enable())  # past the preparer, the core refuses it too
    loop.run(2)
    assert loop.kinds() == ["rejected"] and loop.events[0]["run_id"] is None
    loop.close()


def test_commands_apply_at_a_tick_boundary_in_order():
    loop = Loop()
    loop.run(5, at={2: [SelectController("pd", PD_GAINS), Enable(), Disable(), Enable()]})
    applied = [(e["event"], e["tick"]) for e in loop.events]
    assert applied == [("controller", 2), ("enabled", 2), ("disabled", 2), ("enabled", 2)]
    loop.close()


# -- runs ------------------------------------------------------------------------------------


def test_a_timed_run_records_every_tick_and_matches_the_offline_simulation():
    options = PlantOptions()
    loop = Loop(daq_config=DaqConfig(sim=SimConfig(payload_g=0, seed=4, plant_options=options)))
    loop.run(700, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP, duration_s=2.0)]})
    record = loop.recorder.runs[1]
    assert record.status == "completed" and record.finished and record.lost == 0
    assert (record.first_tick, record.last_tick) == (0, 667)
    np.testing.assert_array_equal(record.signal("tick"), np.arange(668))
    offline = simulate(Plant(0, options=options, seed=4), PD(PDGains(2.9, 1.4)), STEP, 2.0)
    np.testing.assert_allclose(record.signal("angle"), offline.angle, atol=1e-9)
    np.testing.assert_allclose(record.signal("effort"), offline.effort, atol=1e-9)
    np.testing.assert_allclose(record.signal("t"), offline.t, atol=1e-12)
    assert record.controller == "pd" and record.gains == PD_GAINS
    assert record.timing["ticks"] == 668 and record.timing["overruns"] == 0
    assert loop.core.holding and loop.core.enabled  # the hold after a normal end
    loop.run(1000)
    assert not loop.core.holding and not loop.core.enabled  # back to the state it found
    loop.close()


def test_a_run_returns_to_the_enabled_state_it_found(loop):
    loop.run(
        60,
        at={
            0: [SelectController("pd", PD_GAINS), Enable()],
            10: [StartRun(1, STEP)],
            40: [StopRun()],
        },
    )
    record = loop.recorder.runs[1]
    assert (record.status, record.first_tick, record.last_tick) == ("stopped", 10, 39)
    assert len(record.samples) == 30 and record.lost == 0
    assert loop.core.enabled


def test_every_gain_change_in_a_run_is_recorded_with_its_tick(loop):
    samples = loop.run(
        100,
        at={
            0: [SelectController("pd", PD_GAINS)],
            5: [StartRun(7, Reference("step", 10.0))],
            50: [UpdateGains({"kp": 1.3})],
            70: [StopRun()],
        },
    )
    record = loop.recorder.runs[7]
    assert [(c["event"], c["tick"], c["gains"]) for c in record.changes] == [
        ("controller", 50, {"kp": 1.3, "kd": 1.4})
    ]
    p_term, error = col(samples, "term_0"), col(samples, "reference") - col(samples, "angle")
    np.testing.assert_allclose(p_term[49], 2.9 * error[49], rtol=1e-9)
    np.testing.assert_allclose(p_term[50], 1.3 * error[50], rtol=1e-9)


# -- safety ----------------------------------------------------------------------------------


def test_estop_zeroes_aborts_the_run_keeps_its_data_and_latches(loop):
    samples = loop.run(
        80,
        at={
            0: [SelectController("pd", PD_GAINS), Enable()],
            5: [StartRun(1, STEP)],
            30: [EStop("operator pressed E-stop")],
            40: [Enable(), StartRun(2, STEP)],
            50: [ResetEStop()],
        },
    )
    record = loop.recorder.runs[1]
    assert (record.status, record.reason) == ("aborted", "operator pressed E-stop")
    assert (record.first_tick, record.last_tick, len(record.samples)) == (5, 29, 25)
    effort = col(samples, "effort")
    assert np.all(effort[30:] == 0.0) and np.any(effort[5:30] != 0.0)
    assert np.all(flags(samples)[30:50] & FLAG_ESTOP) and not np.any(
        flags(samples)[50:] & FLAG_ESTOP
    )
    assert [e["event"] for e in loop.events if e.get("tick") == 40] == ["rejected", "rejected"]
    assert 2 not in loop.recorder.runs
    assert not loop.core.enabled  # reset does not re-enable


def test_the_software_clamp_limits_the_current():
    loop = Loop(current_limit_a=1.5)
    samples = loop.run(
        100, at={0: [SelectController("pd", {"kp": 50.0, "kd": 0.0}), SetReference(STEP), Enable()]}
    )
    effort = col(samples, "effort")
    assert np.max(np.abs(effort)) <= 1.5 + 1e-12 and effort[0] == pytest.approx(1.5)
    loop.close()


def test_angle_soft_limit_trips_to_the_safe_state_and_keeps_the_faulting_tick(loop):
    """The last resort, for an arm the controlled stop could not keep inside (here: put
    past the limit mid-run)."""
    loop = Loop(loop.config.backend, angle_limits_rad=(-0.3, 0.3))
    loop.run(100, at={0: [SelectController("pd", PD_GAINS), StartRun(1, Reference("step", 5.0))]})
    place(loop, math.degrees(0.32))
    samples = loop.run(300)
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason.startswith("angle soft limit")
    assert record.signal("angle")[-1] > 0.3 and np.all(record.signal("angle")[:-1] <= 0.3)
    assert np.all(col(samples, "effort")[record.last_tick :] == 0.0)
    assert loop.core.estopped
    loop.close()


def test_the_stall_watchdog_trips_on_a_200_ms_gap_between_ticks():
    """No tick completed for 200 ms (limit 30 ms): the next tick trips before it drives."""
    loop = Loop(clock=FakeClock(delays_ns={20: 200_000_000}))
    samples = loop.run(40, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    record = loop.recorder.runs[1]
    assert loop.core.estopped and record.status == "aborted" and record.last_tick == 20
    assert (
        record.reason.startswith("watchdog: no tick completed for 20") and "30 ms" in record.reason
    )
    effort = col(samples, "effort")
    assert np.all(effort[:20] != 0.0) and np.all(effort[20:] == 0.0)
    loop.close()


def test_many_slightly_late_ticks_do_not_trip_the_stall_watchdog():
    """Each of 200 ticks overruns its deadline by 1 ms (the old watchdog tripped on the
    5th in a row): the loop keeps running, the overruns are counted."""
    late = {k: PERIOD_NS + 1_000_000 for k in range(20, 220)}
    loop = Loop(clock=FakeClock(delays_ns=late))
    samples = loop.run(300, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    assert np.count_nonzero(flags(samples) & FLAG_OVERRUN) >= 190
    assert not loop.core.estopped and loop.recorder.runs[1].status == "running"
    loop.close()


def test_a_stall_while_idle_does_not_latch_the_estop():
    """Zero current: a stall harms nothing, so it does not leave an E-stop to reset."""
    loop = Loop(clock=FakeClock(delays_ns={5: 200_000_000}))
    loop.run(20, at={0: [SelectController("pd", PD_GAINS)]})
    assert not loop.core.estopped
    loop.close()


def test_a_late_tick_skips_the_missed_deadlines_without_drift():
    loop = Loop(clock=FakeClock(delays_ns={10: 2 * PERIOD_NS + 500_000}))
    samples = loop.run(20)
    t = col(samples, "t")
    np.testing.assert_allclose(np.diff(t)[10], 3 * 0.003)  # two deadlines were past
    np.testing.assert_allclose(t / 0.003, np.round(t / 0.003), atol=1e-9)  # still on the grid
    loop.close()


class Raising(Controller):
    name = "raising"
    term_names = ("x",)

    def _step(self, sample):
        raise ZeroDivisionError("division by zero in the test controller")


class ReturnsNaN(Raising):
    def _step(self, sample):
        return math.nan


@pytest.mark.parametrize("controller_class", [Raising, ReturnsNaN])
def test_a_controller_exception_or_nan_zeroes_the_output_and_aborts_the_run(loop, controller_class):
    change = ControllerChange(controller_class(PDGains()), controller_class.name, {}, retune=False)
    loop.core.submit(change)
    loop.core.submit(PreparedRun(StartRun(1), None))
    samples = loop.run(10)
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason.startswith(f"controller {change.name}")
    assert np.all(col(samples, "effort") == 0.0) and loop.core.estopped


def test_a_daq_error_mid_run_zeroes_the_card_aborts_and_recovers_only_by_reset():
    loop = Loop("das1600-emulated")
    card = loop.daq.rig.card
    loop.run(20, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    assert card.dac_codes[0] != 0  # 0..10 V D/A: code 0 is 0 V
    card.fail_io(count=None, error=errno.EIO)
    samples = loop.run(10)
    record = loop.recorder.runs[1]
    assert record.status == "aborted" and record.reason.startswith("DAQ error")
    assert record.last_tick == 20 and np.all(np.isfinite(record.signal("angle")[:-1]))
    assert np.all(flags(samples) & FLAG_DAQ_FAULT) and np.all(np.isnan(col(samples, "angle")[1:]))
    loop.run(5, at={loop.core.tick: [ResetEStop()]})
    assert loop.core.estopped and loop.kinds()[-1] == "rejected"  # the card still fails
    card.fail_io(count=0)
    card.dac_codes = [4000, 4000]  # what a held value would look like; reopening zeroes it
    samples = loop.run(5, at={loop.core.tick: [ResetEStop()]})
    assert not loop.core.estopped and not loop.core.daq_failed
    assert card.dac_codes == [0, 0] and np.all(np.isfinite(col(samples, "angle")))
    loop.close()


def test_a_stalled_conversion_is_a_daq_error_with_the_outputs_zero():
    loop = Loop("das1600-emulated")
    loop.run(10, at={0: [SelectController("pd", PD_GAINS), Enable()]})
    loop.daq.rig.card.stall_conversions = True
    loop.run(3)
    assert "did not finish" in loop.core.estop_reason
    assert loop.daq.rig.card.dac_codes == [0, 0]
    loop.close()


def test_shutdown_aborts_the_run_and_zeroes_the_card():
    loop = Loop("das1600-emulated")
    loop.run(30, at={0: [SelectController("pd", PD_GAINS), StartRun(1, STEP)]})
    loop.core.shutdown("backend died")
    loop.collect()
    record = loop.recorder.runs[1]
    assert (record.status, record.reason, record.last_tick) == (
        "aborted",
        "worker stopped: backend died",
        29,
    )
    assert loop.daq.rig.card.dac_codes == [0, 0] and not loop.daq.is_open
    loop.ring.close()


# -- hot path --------------------------------------------------------------------------------


def traced_ticks(core, first_tick: int, ticks: int) -> tuple[int, int]:
    """Net and peak bytes traced while `core` runs `ticks` cycles from `first_tick`."""
    tracemalloc.start()
    before, _ = tracemalloc.get_traced_memory()
    for k in range(first_tick, first_tick + ticks):
        core.cycle(k * 0.003, 1e-5)
        core.publish(1e-4, False)
    after, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    return after - before, peak - before


def assert_tick_keeps_nothing(core, first_tick: int) -> None:
    """3000 ticks keep no more memory than 500 (floats come and go), peak under 4 KiB."""
    short_net, _ = traced_ticks(core, first_tick, 500)
    long_net, long_peak = traced_ticks(core, first_tick, 3000)
    assert abs(long_net - short_net) <= 64 and long_peak < 4096


def test_the_tick_allocates_nothing_that_stays():
    loop = Loop()
    loop.run(200, at={0: [SelectController("pd", PD_GAINS), SetReference(STEP), Enable()]})
    core, ring = loop.core, loop.ring

    assert_tick_keeps_nothing(core, first_tick=0)
    assert ring.write_index == 3700
    loop.close()


# -- configuration and commands ---------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("backend", "nidaq"),
        ("period_s", 0.0),
        ("current_limit_a", -1.0),
        ("angle_limits_rad", (1.0, -1.0)),
        ("watchdog_s", 0.0),
        ("run_hold_s", -1.0),
        ("oscillation_watchdog", "yes"),
        ("spin_s", 0.01),
        ("cpu", -1),
        ("ring_capacity", 1),
    ],
)
def test_bad_configuration_names_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        WorkerConfig(**{field: value})


def test_bad_commands_are_refused_before_they_reach_the_loop():
    preparer = CommandPreparer(0.003, 5.0)
    with pytest.raises(ValueError, match="select one"):
        preparer.prepare(UpdateGains({"kp": 1.0}))
    with pytest.raises(ValueError, match="unknown controller"):
        preparer.prepare(SelectController("pdq"))
    preparer.prepare(SelectController("pd", PD_GAINS))
    with pytest.raises(ValueError, match="gain ki does not apply"):
        preparer.prepare(UpdateGains({"ki": 1.0}))
    with pytest.raises(ValueError, match="duration_s"):
        StartRun(1, duration_s=-1.0)
    assert preparer.prepare(UpdateGains({"kp": 1.0})).retune
    assert not preparer.prepare(UpdateGains({"dither_a": 0.2})).retune
    assert dataclasses.is_dataclass(preparer.prepare(StopRun()))


@pytest.mark.parametrize(
    "wrappers",
    [{}, {"dither_a": 0.35}, {"prefilter": ["angle"]}, {"dither_a": 0.35, "prefilter": ["angle"]}],
)
def test_a_live_gain_change_reaches_the_controller_inside_every_wrapper(wrappers):
    """Retuned in place, the controller then steps exactly as one built with the new gains."""
    preparer = CommandPreparer(0.003, 5.0)
    active = preparer.prepare(SelectController("pid", {"kp": 1.0, **wrappers})).controller
    update = preparer.prepare(UpdateGains({"kp": 2.5, "ki": 4.0}))
    assert update.retune
    retune(active, update.controller)
    sample = np.array([0.5, 0.1, 0.2, 0.01, -0.02])
    efforts = [(active.step(sample), update.controller.step(sample)) for _ in range(20)]
    assert efforts[0][0] != pytest.approx(0.0)
    np.testing.assert_array_equal(*zip(*efforts, strict=True))


def test_the_run_end_shows_in_the_status_before_the_next_tick_is_published():
    """A run that ended in tick 100 (the controller still ran in it: its flag is set):
    while tick 100 is the newest published, the status shows the state the run left."""
    on, off = FLAG_ENABLED, 0
    assert outputs_enabled(on, 100, run_active=False, after_run=(100, False)) is False
    assert outputs_enabled(on, 100, run_active=False, after_run=(100, True)) is True
    assert outputs_enabled(off, 101, run_active=False, after_run=(100, False)) is False
    assert outputs_enabled(on, 101, run_active=False, after_run=(100, False)) is True  # Enable
    assert outputs_enabled(on, 100, run_active=True, after_run=(90, False)) is True  # next run
    assert outputs_enabled(off, 5, run_active=False, after_run=None) is False


@pytest.mark.parametrize("name", CONTROLLERS)
def test_every_controller_s_terms_fit_the_ring_with_dither_on(name):
    """The ring records each term of the loop's controller: none may be cut off, the
    dither's included (an LQR with its integral and dither has 11)."""
    controller = build_controller(name, {"dither_a": 0.35})
    assert len(controller.term_names) <= TERM_SLOTS, controller.term_names
