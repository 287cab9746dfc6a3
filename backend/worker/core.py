"""The loop core: one tick = apply pending commands, read, control, enforce safety, write,
publish. No clock inside: `run_loop` (timing.py) calls it against deadlines, tests call it
with a fake clock.

State: the loop always samples and publishes. The controller drives the motor only while
`enabled` (an operator's Enable, or a run); otherwise the current is zero. A run records
from `StartRun` to its end (with its own controller if the command gives one). A normal end
(completed, stopped) is followed by a hold: the run's controller keeps the final reference
until the arm is still (or `run_hold_s`), then the state the run found is restored - the
enabled state and the controller. E-stop overrides everything and latches until
`ResetEStop`; every safety trip (current NaN, angle soft limit, stall watchdog, oscillation
watchdog, DAQ error, controller exception) is a latched E-stop with its reason, cuts the
current at once and aborts the active run (its samples up to the fault are published).
A reset with the arm outside the soft limits enters recovery: only `Home` moves the arm
(at most `RECOVERY_CURRENT_A`, only toward the range) until it is back inside.

Homing (`Home`, or `StartRun(home_first=True)` before the run) drives the homing controller
(backend/control/homing.py) to 0 rad until home or its timeout, then restores the state it
found; its ticks, like the hold's, carry run_id 0.

An identification experiment (`StartExperiment`, prepared off the tick into a tuple of
values) is a run whose tick k takes value k of the plan: the reference of its own
controller (closed loop) or the current itself (open loop), under the same limits; it ends
after the plan's last tick, or by StopRun or a trip, always disabled (zero current).

The digital twin (`WorkerConfig.twin`, or `SetTwin` prepared off the tick into a `Twin`)
steps after the write of every tick whose read succeeded, on the measurement and the
current the DAQ applied; its cost is part of the tick's compute time. Its prediction and
windowed innovation RMS go into the row (NaN without a twin), `FLAG_TWIN_MISMATCH` while
its residual monitor reports a mismatch, and a `twin_mismatch` / `twin_match` event at
each change. A mismatch is a notice, never a trip; a twin that raises is dropped
(`twin_failed`), the loop runs on.

Hot path: per tick nothing is allocated but Python floats, nothing is logged; events
(`emit`) are sent only when the state changes.
"""

from __future__ import annotations

import math
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SPEED, Controller
from backend.control.base import SAMPLE_FIELDS as CONTROLLER_FIELDS
from backend.control.braking import braking_table
from backend.control.filters import butterworth2
from backend.control.homing import (
    HOME_ANGLE_RAD,
    HOME_SETTLE_S,
    HOME_SPEED_RAD_S,
    HOMING_CURRENT_A,
    RECOVERY_CURRENT_A,
)
from backend.control.registry import ran_gains
from backend.control.twin import Twin
from backend.simulation.reference import Reference
from backend.worker.commands import (
    CommandPreparer,
    ControllerChange,
    Disable,
    Enable,
    EStop,
    InjectFault,
    PreparedExperiment,
    PreparedHome,
    PreparedRun,
    PreparedTwin,
    ResetEStop,
    SetReference,
    StopRun,
    rejection,
    retune,
)
from backend.worker.config import WorkerConfig
from backend.worker.ring import (
    FIELD,
    FLAG_DAQ_FAULT,
    FLAG_ENABLED,
    FLAG_ESTOP,
    FLAG_OVERRUN,
    FLAG_RUN,
    FLAG_TWIN_MISMATCH,
    PREDICTED_FIELDS,
    SAMPLE_FIELDS,
    TERM_SLOTS,
    TWIN_RMS_FIELDS,
    SampleRing,
)
from hardware.daq import Daq, DaqError
from hardware.sensors import ADC_BITS, ADC_RANGE_V

Event = dict[str, Any]

STILL_SPEED_RAD_S = 0.05
STILL_S = 0.2
"""A hold ends once |speed| <= STILL_SPEED_RAD_S for STILL_S."""
RECOVERED_RAD = math.radians(1.0)
"""Recovery ends once the arm is this far inside the soft limits (not on the edge, where
noise alone would trip the limit again)."""
HOLD_BRAKE_FRACTION = 1.0 / 3.0
"""The last third of a hold that has not found the arm still brakes instead: a controller
in a limit cycle (a PD with kp 11, say) never stills it, and cutting the current then lets
the arm coast."""
BRAKE_A_PER_RAD_S = 2.0
"""The brake: effort = -BRAKE_A_PER_RAD_S * speed, within the homing current."""
CHATTER_HZ = 20.0
"""Chatter is judged on the effort above this frequency (a second-order Butterworth
high-pass): twice the 10 Hz low-pass of the designed loops and over twice the beam's first
mode that they damp, so a designed controller puts little there and briefly (a step's
edge, a gear impact's ring), while chatter of any duty cycle puts most of its power there."""
CHATTER_WINDOW_S = 0.5
CHATTER_RMS = 0.4
"""Large: the high-passed effort's RMS over the window reaches this fraction of the current
limit (a full-scale square wave's is about 1, a sine's at the limit 0.7) ..."""
CHATTER_REVERSALS = 10
"""... and fast: it reverses at least this often in the window (five cycles; each edge of a
designed move, a step or a bang-bang reversal, reverses it once) ..."""
CHATTER_HYSTERESIS = 0.1
"""... a reversal being a swing past the opposite +-this fraction of the limit (noise is
not one)."""
STOP_MARGIN_RAD = math.radians(2.0)
"""A controlled stop starts when braking from this tick on could carry the arm within
this of a soft limit (the braking bound of backend/control/braking.py)."""
APPROACH_RAD = math.radians(1.0)
"""... and the arm could still travel more than this toward it (an arm at rest in that
margin, its speed reading noise, is not approaching: the current cut at the limit stays)."""
LIMIT_BRAKE_A_PER_RAD_S = 5.0
"""The controlled stop's brake: effort = -LIMIT_BRAKE_A_PER_RAD_S * speed, within the
current limit (the limit itself above 1 rad/s at 5 A)."""
LIMIT_STOP_S = 3.0
"""The longest controlled stop: still by then, or the current is cut."""
LIMIT_STOPPING = "a controlled stop before a soft limit is braking the arm: wait for it"
POT_SPEED_TICKS = 10
"""The arm's speed from the pot over this many ticks (and the model's acceleration over
half of them): the tachometer measures the motor, which crosses the gears' backlash ahead
of the arm or falls behind a coasting one."""
STRAIN_SATURATED_S = 0.15
SATURATED_CODES = 2
"""A strain within this many A/D counts of full scale is at the A/D limit."""

_SAMPLE = slice(FIELD["reference"], FIELD["reference"] + len(CONTROLLER_FIELDS))
_TERMS = FIELD["term_0"]
_TERMS_END = _TERMS + TERM_SLOTS
_PREDICTED = FIELD[PREDICTED_FIELDS[0]]
_TWIN_RMS = FIELD[TWIN_RMS_FIELDS[0]]
_TICK, _T, _EFFORT, _FLAGS, _RUN, _LATENESS, _COMPUTE = (
    FIELD[name] for name in ("tick", "t", "effort", "flags", "run_id", "lateness_s", "compute_s")
)


class LoopCore:
    """The state machine and safety of the loop around one opened DAQ."""

    def __init__(
        self, config: WorkerConfig, daq: Daq, ring: SampleRing, emit: Callable[[Event], None]
    ) -> None:
        self.config = config
        self.daq = daq
        self.ring = ring
        self.emit = emit
        self.tick = 0
        self.enabled = False
        self.estop_reason: str | None = None
        self.daq_failed = False
        self.controller: Controller | None = None
        self.live: tuple[str | None, dict[str, Any]] = (None, {})
        """The live controller's name and gains, in one attribute: read from other threads."""
        self.run_id = 0
        self.overruns = 0
        self.homing = False
        self.holding = False
        self.recovery: str | None = None
        self.submitted = 0
        """Commands submitted so far; the tick drains `_pending` only when this moved."""
        self._pending: deque = deque()
        self._applied = 0
        self._reference: Reference | None = None
        self._reference_tick0 = 0
        self._period_s = config.period_s
        self._enabled_before_run = False
        self._run_last_tick = -1
        self._effort = 0.0
        self._row = np.full(len(SAMPLE_FIELDS), np.nan)
        self._sample = self._row[_SAMPLE]
        self._measured = self._sample[ANGLE:]
        self._terms = self._row[_TERMS:_TERMS]
        self._predicted = self._row[_PREDICTED : _PREDICTED + len(PREDICTED_FIELDS)]
        self._twin_rms = self._row[_TWIN_RMS : _TWIN_RMS + len(TWIN_RMS_FIELDS)]
        self.twin: Twin | None = None if config.twin is None else Twin(config.twin)
        self.twin_model: str | None = None if config.twin is None else config.twin.model_id
        """The twin's model id, in one attribute: read from other threads."""
        self._experiment: PreparedExperiment | None = None
        self._experiment_values: tuple[float, ...] = ()
        self._experiment_tick0 = 0
        self._low_rad, self._high_rad = config.angle_limits_rad or (-math.inf, math.inf)
        self._limit_a = config.current_limit_a
        self._command_a = 0.0
        ticks = config.period_s
        self._found: tuple[Controller, str, dict[str, Any]] | None = None
        self._home: PreparedHome | None = None
        self._home_run: PreparedRun | None = None
        self._run_after_home: PreparedRun | None = None
        self._home_tick0 = self._home_last_tick = self._home_settled = 0
        self._home_angle_sum = self._home_angle = 0.0
        self._home_settle_ticks = max(1, round(HOME_SETTLE_S / ticks))
        self._home_limit_a = 0.0
        self._enabled_before_home = False
        self._hold_reference = 0.0
        self._hold_tick0 = self._hold_last_tick = self._hold_still = self._brake_tick = 0
        self._still_ticks = max(1, round(STILL_S / ticks))
        self._braking = braking_table(config.plant_model.rigid, config.current_limit_a)
        self._accel = 0.0
        self._angles = [0.0] * POT_SPEED_TICKS  # preallocated: the last readings of the pot
        self._angle_i = 0
        self._angles_primed = False
        self._limit_stopping = False
        self._brake_gain, self._brake_limit_a = BRAKE_A_PER_RAD_S, HOMING_CURRENT_A
        self._watchdog_s = config.watchdog_s
        n = max(1, round(CHATTER_WINDOW_S / ticks))
        self._osc_on = config.oscillation_watchdog
        self._osc_n = n
        # y = g (x - 2 x1 + x2) - a1 y1 - a2 y2, the cut-off at most a quarter of the rate
        high_pass = butterworth2(min(CHATTER_HZ, 0.25 / ticks), ticks, high_pass=True)
        self._osc_gain, _, _, self._osc_a1, self._osc_a2 = high_pass
        self._osc_power = array("d", bytes(8 * n))  # preallocated windows (C doubles: the
        # tick stores no float object); the sums run over them
        self._osc_reversed = [0] * n
        self._osc_at_limit = [0] * n
        self._osc_i = 0
        self._reset_chatter()
        self._strain_ticks = max(1, round(STRAIN_SATURATED_S / ticks))
        self._base_saturated = self._second_saturated = 0
        ranges = (
            (ADC_RANGE_V,) * 4 if config.backend == "sim" else config.daq.das1600.input_ranges_v
        )
        lsb = 2.0 / 2**ADC_BITS
        self._base_limit_v = ranges[2] * (1.0 - SATURATED_CODES * lsb)
        self._second_limit_v = ranges[3] * (1.0 - SATURATED_CODES * lsb)
        # A restarted worker (the supervisor's, after a death) starts latched.
        if config.start_estop_reason is not None:
            self.trip(config.start_estop_reason)

    @property
    def controller_name(self) -> str | None:
        return self.live[0]

    @property
    def gains(self) -> dict[str, Any]:
        return self.live[1]

    # -- the backend side (another thread) -------------------------------------------------

    def submit(self, prepared: object) -> None:
        """Queue a prepared command for the next tick boundary."""
        self._pending.append(prepared)
        self.submitted += 1

    @property
    def estopped(self) -> bool:
        return self.estop_reason is not None

    def sync(self, preparer: CommandPreparer) -> None:
        """Give `preparer` the live controller, when no submitted command is still pending
        (then the loop's own state is what the next command applies to)."""
        if self.submitted == self._applied:
            preparer.sync(*self.live)

    # -- one tick --------------------------------------------------------------------------

    def cycle(self, t: float, lateness_s: float, stalled_s: float = 0.0) -> None:
        """Commands, read, control, safety, write; the row is published by `publish`.

        `stalled_s`: time since the previous tick completed (the stall watchdog's input)."""
        row = self._row
        row[_TICK] = self.tick
        row[_T] = t
        row[_RUN] = 0.0
        row[_LATENESS] = lateness_s
        if self._run_after_home is not None:
            run, self._run_after_home = self._run_after_home, None
            self._start_run(run, homed=True)
        if self.submitted != self._applied:
            self._apply_pending()
        self.ring.set_driving(self.enabled or self.homing)
        row[_RUN] = self.run_id
        experiment = self._experiment
        if experiment is not None:
            value = self._experiment_values[self.tick - self._experiment_tick0]
            self._sample[REFERENCE] = value if experiment.closed_loop else 0.0
        elif self.homing:
            self._sample[REFERENCE] = 0.0
        elif self.holding:
            self._sample[REFERENCE] = self._hold_reference
        else:
            reference = self._reference
            self._sample[REFERENCE] = (
                0.0
                if reference is None
                else reference.value((self.tick - self._reference_tick0) * self._period_s)
            )
        self._command_a = 0.0
        if self.daq_failed:
            self._measured.fill(np.nan)
            self._predicted.fill(np.nan)
            self._twin_rms.fill(np.nan)
            self._effort = 0.0
            return
        try:
            self.daq.read(out=self._measured)
        except DaqError as exc:
            self._predicted.fill(np.nan)
            self._twin_rms.fill(np.nan)
            self._daq_fault(exc)
            return
        if stalled_s > self._watchdog_s and (self.enabled or self.homing):
            self.trip(
                f"watchdog: no tick completed for {stalled_s * 1e3:.0f} ms"
                f" (limit {self._watchdog_s * 1e3:g} ms)"
            )
        if self.recovery is not None and (
            self._low_rad + RECOVERED_RAD <= self._measured[0] <= self._high_rad - RECOVERED_RAD
        ):
            self.recovery = None
            self.emit({"event": "recovery_ended", "tick": self.tick})
        self._approach()
        effort = 0.0
        if self.homing:
            effort = self._home_step()
        elif self.holding and self.tick >= self._brake_tick:
            effort = self._brake()
        elif self.enabled:
            effort = self._control() if experiment is None else self._excite(experiment, value)
        self._command_a = effort
        try:
            self._effort = self.daq.write(effort)
        except DaqError as exc:
            self._daq_fault(exc)
        if self.twin is not None:
            self._twin_step()

    def _twin_step(self) -> None:
        """The twin on this tick's measurement and applied current; its row fields, and
        an event when its verdict changed."""
        twin = self.twin
        try:
            changed = twin.step(self._measured, self._effort)
        except Exception as exc:
            self._drop_twin(f"the twin raised {type(exc).__name__}: {exc}")
            return
        np.copyto(self._predicted, twin.predicted)
        np.copyto(self._twin_rms, twin.residual_rms)
        if changed:
            if twin.mismatch:
                self.emit(
                    {
                        "event": "twin_mismatch",
                        "tick": self.tick,
                        "signals": list(twin.mismatched_signals()),
                        "reason": twin.reason(),
                    }
                )
            else:
                self.emit({"event": "twin_match", "tick": self.tick})

    def _drop_twin(self, reason: str) -> None:
        mismatched = self.twin is not None and self.twin.mismatch
        self.twin, self.twin_model = None, None
        self._predicted.fill(np.nan)
        self._twin_rms.fill(np.nan)
        if mismatched:
            self.emit({"event": "twin_match", "tick": self.tick})
        self.emit({"event": "twin_failed", "tick": self.tick, "reason": reason})

    def _set_twin(self, prepared: PreparedTwin) -> None:
        """The prepared twin runs from this tick on (primed by its first measurement)."""
        if self.twin is not None and self.twin.mismatch:
            self.emit({"event": "twin_match", "tick": self.tick})
        self.twin = prepared.twin
        self.twin_model = None if prepared.design is None else prepared.design.model_id
        self._predicted.fill(np.nan)
        self._twin_rms.fill(np.nan)
        self.emit(
            {
                "event": "twin",
                "tick": self.tick,
                "model": self.twin_model,
                "design": None if prepared.design is None else prepared.design.public(),
            }
        )

    def _inject(self, command: InjectFault) -> None:
        """A fault test's fault on the backend (the emulated card's `faults`), or a rejection."""
        fault = getattr(getattr(self.daq, "faults", None), command.fault, None)
        if fault is None:
            self._reject(command, f"the {self.config.backend} backend has no {command.fault} fault")
            return
        try:
            fault(*command.args)
        except (TypeError, ValueError) as exc:
            self._reject(command, str(exc))
            return
        self.emit(
            {
                "event": "fault_injected",
                "tick": self.tick,
                "fault": command.fault,
                "args": list(command.args),
            }
        )

    def publish(self, compute_s: float, overrun: bool) -> None:
        """Telemetry, watchdog, the sample into the ring, a timed run's end."""
        row = self._row
        row[_EFFORT] = self._effort
        row[_COMPUTE] = compute_s
        flags = 0
        if overrun:
            flags = FLAG_OVERRUN
            self.overruns += 1
        if self.enabled or self.homing:
            flags |= FLAG_ENABLED
        if row[_RUN]:
            flags |= FLAG_RUN
        if self.estop_reason is not None:
            flags |= FLAG_ESTOP
        if self.daq_failed:
            flags |= FLAG_DAQ_FAULT
        if self.twin is not None and self.twin.mismatch:
            flags |= FLAG_TWIN_MISMATCH
        row[_FLAGS] = flags
        if self.controller is not None and self._experiment is None:
            np.copyto(self._terms, self.controller.terms)
        self.ring.write(row)
        if self._osc_on:
            self._watch_oscillation()
        if self.run_id and self.tick == self._run_last_tick:
            self._end_run("completed", "duration reached")
        elif self.holding:
            self._hold_step()
        self.tick += 1

    def _watch_oscillation(self) -> None:
        """The effort's feedback part (an open-loop plan's current is the plan, not
        feedback) through the high-pass; running sums over the preallocated window of its
        square, its reversals and the ticks at the limit; and how long each strain has been
        at the A/D limit."""
        driving = self.enabled or self.homing
        experiment = self._experiment
        x = self._command_a if driving and (experiment is None or experiment.closed_loop) else 0.0
        y = (
            self._osc_gain * (x - 2.0 * self._osc_x1 + self._osc_x2)
            - self._osc_a1 * self._osc_y1
            - self._osc_a2 * self._osc_y2
        )
        self._osc_x2 = self._osc_x1  # one by one: no tuple in the tick
        self._osc_x1 = x
        self._osc_y2 = self._osc_y1
        self._osc_y1 = y
        limit = self._home_limit_a if self.homing else self._limit_a
        band = CHATTER_HYSTERESIS * limit
        side = 1 if y > band else -1 if y < -band else self._osc_side
        reversal = 1 if side * self._osc_side < 0 else 0
        self._osc_side = side
        at_limit = 1 if x >= limit or x <= -limit else 0
        i = self._osc_i
        power = y * y
        self._osc_power_sum += power - self._osc_power[i]
        self._osc_reversals += reversal - self._osc_reversed[i]
        self._osc_at_limit_count += at_limit - self._osc_at_limit[i]
        self._osc_power[i] = power
        self._osc_reversed[i] = reversal
        self._osc_at_limit[i] = at_limit
        self._osc_i = i + 1 if i + 1 < self._osc_n else 0
        self._osc_driven = self._osc_driven + 1 if driving else 0
        volts = self.daq.volts
        if driving and not self.daq_failed and abs(volts[2]) >= self._base_limit_v:
            self._base_saturated += 1
        else:
            self._base_saturated = 0
        if driving and not self.daq_failed and abs(volts[3]) >= self._second_limit_v:
            self._second_saturated += 1
        else:
            self._second_saturated = 0
        if (
            driving
            and self._osc_reversals >= CHATTER_REVERSALS
            and self._osc_power_sum >= (CHATTER_RMS * limit) ** 2 * self._osc_n
            and not self._switching_law_drives()
        ):
            self.trip(self._chatter_reason(limit))
        elif self._base_saturated >= self._strain_ticks:
            self.trip(f"oscillation: base strain at the A/D limit for {STRAIN_SATURATED_S:g} s")
        elif self._second_saturated >= self._strain_ticks:
            self.trip(f"oscillation: second strain at the A/D limit for {STRAIN_SATURATED_S:g} s")

    @property
    def chatter_levels(self) -> tuple[float, float]:
        """The chatter criterion's two parts now, each as a fraction of what trips (both
        at 1 trip): the high-passed effort's RMS over the window, its reversals."""
        limit = self._home_limit_a if self.homing else self._limit_a
        rms = math.sqrt(max(self._osc_power_sum, 0.0) / self._osc_n)
        return rms / (CHATTER_RMS * limit), self._osc_reversals / CHATTER_REVERSALS

    def _reset_chatter(self) -> None:
        """Empty windows and a resting filter."""
        for k in range(self._osc_n):
            self._osc_power[k] = 0.0
            self._osc_reversed[k] = self._osc_at_limit[k] = 0
        self._osc_power_sum = 0.0
        self._osc_reversals = self._osc_at_limit_count = self._osc_side = self._osc_driven = 0
        self._osc_x1 = self._osc_x2 = self._osc_y1 = self._osc_y2 = 0.0

    def _chatter_reason(self, limit: float) -> str:
        """What the chatter criterion saw (built only when it trips): the reversal rate and
        the share of ticks at the limit since the drive began (at most the window), the
        high-passed effort's RMS over the window."""
        dt = self.config.period_s
        ticks = min(self._osc_driven, self._osc_n)
        rms = math.sqrt(self._osc_power_sum / self._osc_n)
        return (
            f"oscillation: effort chattering at {self._osc_reversals / (2 * ticks * dt):.0f} Hz"
            f" for {ticks * dt:.2f} s, at the {limit:g} A limit on"
            f" {100 * self._osc_at_limit_count / ticks:.0f} % of it; {rms:.2f} A RMS above"
            f" {CHATTER_HZ:g} Hz over the last {CHATTER_WINDOW_S:g} s"
            f" (trips at {CHATTER_RMS * limit:.2f} A)"
        )

    def _switching_law_drives(self) -> bool:
        """Whether a sliding-mode law (or a wrapper around one) drives the motor now: its
        chatter at the limit is its design, not instability (checked only when the effort
        criterion is met)."""
        if self.homing:
            return False
        controller = self.controller if self._experiment is None else self._experiment.controller
        while controller is not None:
            if controller.switching_law:
                return True
            controller = getattr(controller, "inner", None)
        return False

    def _hold_step(self) -> None:
        """A hold tick's end: still long enough, or the longest hold reached."""
        speed = self._measured[SPEED - ANGLE]
        self._hold_still = (
            self._hold_still + 1 if -STILL_SPEED_RAD_S <= speed <= STILL_SPEED_RAD_S else 0
        )
        if self._hold_still >= self._still_ticks:
            self._end_hold(still=True, last_tick=self.tick)
        elif self.tick >= self._hold_last_tick:
            self._end_hold(still=False, last_tick=self.tick)

    def _control(self) -> float:
        if not self._within_limits():
            return 0.0
        try:
            effort = self.controller.step(self._sample)
        except Exception as exc:
            self.trip(f"controller {self.controller_name} raised {type(exc).__name__}: {exc}")
            return 0.0
        return self._clamped(effort, self.controller_name)

    def _excite(self, experiment: PreparedExperiment, value: float) -> float:
        """An experiment's tick: its controller on the plan's reference, or the plan's
        current itself; the same soft limits, clamp and NaN trip as `_control`."""
        if not self._within_limits():
            return 0.0
        if not experiment.closed_loop:
            return self._clamped(value, "open-loop experiment")
        try:
            effort = experiment.controller.step(self._sample)
        except Exception as exc:
            self.trip(f"controller {experiment.name} raised {type(exc).__name__}: {exc}")
            return 0.0
        return self._clamped(effort, experiment.name)

    def _home_step(self) -> float:
        """A homing tick: the homing controller to 0 rad within its limit (in recovery:
        only toward the allowed range); home once within the tolerances for a while."""
        angle = self._measured[0]
        if self.recovery is None and not self._within_limits():
            return 0.0
        controller = self._home.controller
        try:
            effort = self._clamped(controller.step(self._sample), "homing")
        except Exception as exc:
            self.trip(f"homing controller raised {type(exc).__name__}: {exc}")
            return 0.0
        if not self.homing:  # it returned NaN: tripped
            return 0.0
        limit = self._home_limit_a
        effort = limit if effort > limit else -limit if effort < -limit else effort
        if self.recovery is not None and (
            (angle > self._high_rad and effort > 0.0) or (angle < self._low_rad and effort < 0.0)
        ):
            effort = 0.0
        speed = self._measured[SPEED - ANGLE]
        # Home: at rest for HOME_SETTLE_S with the mean reading within the tolerance (one
        # reading of an arm resting at the edge flickers across it by an A/D step).
        if -HOME_SPEED_RAD_S <= speed <= HOME_SPEED_RAD_S:
            self._home_settled += 1
            self._home_angle_sum += angle
            if self._home_settled >= self._home_settle_ticks:
                mean = self._home_angle_sum / self._home_settled
                if -HOME_ANGLE_RAD <= mean <= HOME_ANGLE_RAD:
                    self._home_angle = mean
                    self._end_home(None)
                    return 0.0
                self._home_settled = 0
                self._home_angle_sum = 0.0
        else:
            self._home_settled = 0
            self._home_angle_sum = 0.0
        if self.tick >= self._home_last_tick:
            self._end_home(
                f"not home within {self._home.timeout_s:g} s: at {math.degrees(angle):.2f} deg,"
                f" {speed:.3f} rad/s"
            )
            return 0.0
        return effort

    def _brake(self) -> float:
        """A braking tick of the hold or of a controlled stop: speed feedback only, within
        the brake's current."""
        if not self._within_limits():
            return 0.0
        effort = -self._brake_gain * self._measured[SPEED - ANGLE]
        limit = self._brake_limit_a
        return limit if effort > limit else -limit if effort < -limit else effort

    def _approach(self) -> None:
        """Each read tick: the arm's speed and the model's acceleration; while the motor is
        driven, a controlled stop if braking from now on could carry the arm within
        STOP_MARGIN_RAD of a soft limit (the current cut at the limit is the last resort)."""
        angle = self._measured[0]
        angles, i = self._angles, self._angle_i
        if not self._angles_primed:
            for k in range(POT_SPEED_TICKS):
                angles[k] = angle
            self._angles_primed = True
        window_s = POT_SPEED_TICKS * self.config.period_s
        braking = self._braking
        accel = self._accel
        speed = (angle - angles[i]) / window_s + 0.5 * window_s * accel
        self._accel = accel = braking.accel_step(accel, speed, self._effort, self.config.period_s)
        angles[i] = angle
        self._angle_i = i + 1 if i + 1 < POT_SPEED_TICKS else 0
        if not (self.enabled or self.homing) or self.recovery is not None:
            return
        if self._limit_stopping or not self._low_rad <= angle <= self._high_rad:
            return  # braking already, or outside: the last resort's
        up = braking.travel(speed, accel)
        if up > APPROACH_RAD and angle + up > self._high_rad - STOP_MARGIN_RAD:
            self._limit_stop(self._high_rad, speed, up)
            return
        down = braking.travel(-speed, -accel)
        if down > APPROACH_RAD and angle - down < self._low_rad + STOP_MARGIN_RAD:
            self._limit_stop(self._low_rad, speed, down)

    def _limit_stop(self, limit_rad: float, speed: float, travel_rad: float) -> None:
        """A controlled stop (category 1) from this tick: the run, experiment, homing or
        hold ends, the brake stills the arm (at most LIMIT_STOP_S), then the current is cut."""
        angle = float(self._measured[0])
        reason = (
            f"soft limit approach: braked at {math.degrees(angle):.1f} deg, {speed:+.2f} rad/s"
            f" toward the {math.degrees(limit_rad):+.0f} deg limit (braking bound"
            f" {math.degrees(travel_rad):.1f} deg)"
        )
        self.emit(
            {
                "event": "limit_stop",
                "tick": self.tick,
                "reason": reason,
                "angle_deg": math.degrees(angle),
                "speed_rad_s": speed,
                "limit_deg": math.degrees(limit_rad),
                "travel_bound_deg": math.degrees(travel_rad),
            }
        )
        if self.homing:
            self._end_home(reason)
        if self.run_id:
            self._end_run("stopped", reason, limit_stop=True)
        else:
            if self.holding:
                self._end_hold(still=False, last_tick=self.tick - 1)
            self._start_hold(self.tick - 1, limit_stop=True)

    def _within_limits(self) -> bool:
        angle = self._measured[0]
        if not self._low_rad <= angle <= self._high_rad:
            self.trip(
                f"angle soft limit: {math.degrees(angle):.1f} deg outside"
                f" {math.degrees(self._low_rad):.1f}..{math.degrees(self._high_rad):.1f} deg"
            )
            return False
        return True

    def _clamped(self, effort: float, source: str | None) -> float:
        limit = self._limit_a
        if effort > limit:
            return limit
        if effort < -limit:
            return -limit
        if effort != effort:
            self.trip(f"controller {source} returned NaN")
            return 0.0
        return effort

    # -- safety ------------------------------------------------------------------------------

    def trip(self, reason: str) -> None:
        """Latch the E-stop: zero output, controller disabled, the active run aborted."""
        first = self.estop_reason is None
        if first:
            self.estop_reason = reason
        self.enabled = False
        self._effort = 0.0
        if not self.daq_failed:
            try:
                self.daq.safe()
            except DaqError as exc:
                self._daq_fault(exc)
        if first:
            self.emit({"event": "estop", "tick": self.tick, "reason": reason})
        self.recovery = None
        self._reset_chatter()  # the next drive starts its watch afresh
        if self.homing:
            self._end_home(reason)
        if self._run_after_home is not None:
            run, self._run_after_home = self._run_after_home, None
            self._reject(run.start, f"homing failed: E-stop latched once home ({reason})")
        if self.holding:
            self._end_hold(still=False, last_tick=self.tick)
        if self.run_id:
            self._end_run("aborted", reason)

    def _daq_fault(self, exc: DaqError) -> None:
        self.daq_failed = True
        self._effort = self._accel = 0.0
        self._angles_primed = False  # the pot's speed starts afresh when it reads again
        try:
            self.daq.close()
        except DaqError as close_exc:  # it says the outputs may still be driven
            exc = close_exc
        self.trip(f"DAQ error: {exc}")

    def _reset_estop(self) -> None:
        if self.estop_reason is None:
            return
        if self.daq_failed:
            try:
                self.daq.open()
            except DaqError as exc:
                self._reject(ResetEStop(), f"the DAQ does not reopen: {exc}")
                return
            self.daq_failed = False
            if self.twin is not None:  # it missed the ticks the DAQ was gone
                was = self.twin.mismatch
                self.twin.reset()
                if was and not self.twin.mismatch:
                    self.emit({"event": "twin_match", "tick": self.tick})
        self.estop_reason = None
        self.emit({"event": "estop_reset", "tick": self.tick})
        angle = self._measured[0]
        if angle < self._low_rad or angle > self._high_rad:
            self.recovery = (
                f"the arm is at {math.degrees(angle):.1f} deg, outside the soft limits"
                f" {math.degrees(self._low_rad):.1f}..{math.degrees(self._high_rad):.1f} deg:"
                f" only Home moves it (at most {RECOVERY_CURRENT_A:g} A, toward the range)"
            )
            self.emit({"event": "recovery", "tick": self.tick, "reason": self.recovery})

    # -- commands ----------------------------------------------------------------------------

    def _apply_pending(self) -> None:
        while self._pending:
            command = self._pending.popleft()
            self._applied += 1
            self._apply(command)

    def _apply(self, command: object) -> None:
        moves = isinstance(command, Enable | PreparedRun | PreparedExperiment)
        if isinstance(command, EStop):
            self.trip(command.reason)
        elif isinstance(command, ResetEStop):
            self._reset_estop()
        elif isinstance(command, ControllerChange):
            if self.holding and not self._limit_stopping:
                self._end_hold(still=False, last_tick=self.tick - 1)
            self._change_controller(command)
        elif self._limit_stopping and (moves or isinstance(command, StopRun)):
            self._reject(command, LIMIT_STOPPING)
        elif isinstance(command, SetReference):
            self._set_reference(command.reference)
        elif isinstance(command, PreparedHome):
            self._start_home(command)
        elif isinstance(command, PreparedTwin):
            self._set_twin(command)
        elif isinstance(command, InjectFault):
            self._inject(command)
        elif moves and self.estop_reason is not None:
            self._reject(command, f"E-stop latched ({self.estop_reason}): reset it first")
        elif moves and self.recovery is not None:
            self._reject(command, f"recovery: {self.recovery}")
        elif moves and self.homing:
            self._reject(command, "homing in progress: wait for it or stop it first")
        elif self.homing and isinstance(command, Disable | StopRun):
            self._end_home(f"stopped by {type(command).__name__}")
        elif isinstance(command, Enable | Disable):
            if self.run_id:
                self._enabled_before_run = isinstance(command, Enable)
            else:
                if self.holding:
                    self._end_hold(still=False, last_tick=self.tick - 1)
                self._set_enabled(isinstance(command, Enable))
        elif isinstance(command, PreparedRun):
            self._start_run(command)
        elif isinstance(command, PreparedExperiment):
            self._start_experiment(command)
        elif isinstance(command, StopRun):
            if self.run_id:
                self._end_run("stopped", "stop requested")
            elif self.holding:
                self._end_hold(still=False, last_tick=self.tick - 1)
        else:
            self._reject(command, "unknown command")

    def _reject(self, command: object, reason: str) -> None:
        if isinstance(command, PreparedRun):
            command = command.start
        self.emit(rejection(command, reason) | {"tick": self.tick})

    def _set_enabled(self, enabled: bool) -> None:
        if enabled and self.controller is None:
            self._reject(Enable(), "no controller selected")
            return
        if enabled == self.enabled:
            return
        if enabled:
            self.controller.reset()
        self.enabled = enabled
        self.emit({"event": "enabled" if enabled else "disabled", "tick": self.tick})

    def _change_controller(self, change: ControllerChange) -> None:
        if change.base is not None and change.base != self.live:
            name, gains = change.base
            self._reject(
                change,
                f"gains not changed: they were for {name} {gains}, the live controller is now"
                f" {self.controller_name} {self.gains} (a run started or ended in between):"
                " send them again",
            )
            return
        if change.retune and self.controller is not None:
            retune(self.controller, change.controller)
            self._install(self.controller, change.name, change.gains)
        else:
            self._install(change.controller, change.name, change.gains)

    def _install(
        self, controller: Controller, name: str, gains: dict[str, Any], restored: bool = False
    ) -> None:
        """`controller` becomes the live one; a "controller" event says so (`run_own`: it
        is a run's own, which the run's end replaces by the controller the run found)."""
        self.controller = controller
        self.live = (name, gains)
        names = controller.term_names[:TERM_SLOTS]
        self._row[_TERMS:_TERMS_END] = np.nan
        self._terms = self._row[_TERMS : _TERMS + len(names)]
        ran = ran_gains(controller)
        event = {
            "event": "controller",
            "tick": self.tick,
            "name": name,
            "gains": dict(gains),
            "ran": ran,
            "term_names": list(names),
            "K": ran.get("K"),
            "run_own": self._found is not None,
        }
        if restored:
            event["restored"] = True
        self.emit(event)

    def _set_reference(self, reference: Reference) -> None:
        self._reference = reference
        self._reference_tick0 = self.tick  # its time counts ticks: exact at any start
        self.emit({"event": "reference", "tick": self.tick, "reference": asdict(reference)})

    def _start_run(self, prepared: PreparedRun, homed: bool = False) -> None:
        command = prepared.start
        if prepared.change is None and self.controller is None:
            self._reject(command, "no controller selected")
            return
        if self.run_id:
            self._end_run("stopped", f"run {command.run_id} started", hold=False)
        if self.holding:
            self._end_hold(still=False, last_tick=self.tick - 1)
        if command.home_first and not homed:
            self._start_home(prepared.home, run=prepared)
            return
        if prepared.change is not None:
            self._found = (self.controller, *self.live)
            self._install(prepared.change.controller, prepared.change.name, prepared.change.gains)
        if command.reference is not None:
            self._set_reference(command.reference)
        self._enabled_before_run = self.enabled
        self.run_id = command.run_id
        self._run_last_tick = (
            -1
            if command.duration_s is None
            else self.tick + round(command.duration_s / self.config.period_s)
        )
        self.controller.reset()
        self.enabled = True
        self.emit(
            {
                "event": "run_started",
                "run_id": command.run_id,
                "tick": self.tick,
                "controller": self.controller_name,
                "gains": {**self.gains, **ran_gains(self.controller)},
                "term_names": list(self.controller.term_names[:TERM_SLOTS]),
                "reference": None if self._reference is None else asdict(self._reference),
                "duration_s": command.duration_s,
                "home_first": command.home_first,
                "twin_model": self.twin_model,
            }
        )

    def _start_home(self, home: PreparedHome, run: PreparedRun | None = None) -> None:
        """Homing from this tick; `run` (a home_first StartRun) starts once home."""
        refusal = None
        if self.estop_reason is not None:
            refusal = f"E-stop latched ({self.estop_reason}): reset it first"
        elif self.run_id:
            refusal = f"run {self.run_id} is active: stop it or wait for it to end"
        elif self.homing:
            refusal = "homing already in progress"
        elif self._limit_stopping:
            refusal = LIMIT_STOPPING
        if refusal is not None:
            self._home_failed(refusal, elapsed_s=0.0, run=run)
            return
        if self.holding:
            self._end_hold(still=False, last_tick=self.tick - 1)
        limit = RECOVERY_CURRENT_A if self.recovery is not None else HOMING_CURRENT_A
        self._home_limit_a = min(limit, self._limit_a)
        home.controller.current_limit_a = self._home_limit_a
        home.controller.reset()
        self._home, self._home_run = home, run
        self._enabled_before_home, self.enabled = self.enabled, False
        self._home_tick0 = self.tick
        self._home_last_tick = self.tick + round(home.timeout_s / self.config.period_s)
        self._home_settled = 0
        self._home_angle_sum = 0.0
        self.homing = True
        self.emit({"event": "homing_started", "tick": self.tick})

    def _end_home(self, failure: str | None) -> None:
        """Homing over (`failure` None: home): report, restore the enabled state found, and
        start the waiting home_first run at the next tick (or refuse it)."""
        self.homing = False
        elapsed_s = (self.tick - self._home_tick0) * self.config.period_s
        run, self._home_run, self._home = self._home_run, None, None
        if self._enabled_before_home and self.estop_reason is None and self.recovery is None:
            self.controller.reset()
            self.enabled = True
        if failure is not None:
            self._home_failed(failure, elapsed_s, run)
            return
        self.emit(
            {
                "event": "homed",
                "tick": self.tick,
                "angle_deg": math.degrees(self._home_angle),
                "speed_rad_s": float(self._measured[SPEED - ANGLE]),
                "elapsed_s": elapsed_s,
            }
        )
        self._run_after_home = run

    def _home_failed(self, reason: str, elapsed_s: float, run: PreparedRun | None) -> None:
        angle = float(self._measured[0])
        self.emit(
            {
                "event": "home_failed",
                "tick": self.tick,
                "reason": reason,
                "angle_deg": math.degrees(angle) if angle == angle else None,
                "elapsed_s": elapsed_s,
            }
        )
        if run is not None:
            self._reject(run.start, f"homing failed: {reason}")

    def _start_experiment(self, experiment: PreparedExperiment) -> None:
        if self.run_id:
            self._end_run("stopped", f"experiment {experiment.run_id} started", hold=False)
        if self.holding:
            self._end_hold(still=False, last_tick=self.tick - 1)
        self._enabled_before_run = False  # the safe state after the experiment
        self.run_id = experiment.run_id
        self._experiment = experiment
        self._experiment_values = experiment.values
        self._experiment_tick0 = self.tick
        self._run_last_tick = self.tick + experiment.n_ticks - 1
        if experiment.controller is not None:
            experiment.controller.reset()
        self._row[_TERMS:_TERMS_END] = np.nan
        self.enabled = True
        plan = experiment.plan
        self.emit(
            {
                "event": "run_started",
                "run_id": experiment.run_id,
                "tick": self.tick,
                "controller": experiment.name,
                "gains": dict(experiment.gains),
                "term_names": [],
                "reference": None,
                "duration_s": experiment.n_ticks * self.config.period_s,
                "experiment": {
                    "plan": type(plan).__name__,
                    "mode": plan.mode,
                    "n_ticks": experiment.n_ticks,
                },
                "twin_model": self.twin_model,
            }
        )

    def shutdown(self, reason: str) -> None:
        """After the last tick: abort the active run, zero the outputs, release the DAQ."""
        if self.homing:
            self._end_home(f"worker stopped: {reason}")
        if self.run_id:
            self._end_run("aborted", f"worker stopped: {reason}", last_tick=self.tick - 1)
        if self.holding:
            self._end_hold(still=False, last_tick=self.tick - 1)
        self._run_after_home = None
        self.enabled = False
        self.daq.close()

    def _end_run(
        self,
        status: str,
        reason: str,
        last_tick: int | None = None,
        hold: bool = True,
        limit_stop: bool = False,
    ) -> None:
        """A run holds the ticks whose `run_id` column is its id: a command ends it before
        the tick (the run was not active in it), a fault or its duration within the tick.
        A normal end (completed, stopped) with the motor driven starts the hold (a
        `limit_stop` the controlled stop's); otherwise the state the run found is restored
        at once."""
        run_id, self.run_id = self.run_id, 0
        if last_tick is None:
            last_tick = self.tick if self._row[_RUN] == run_id else self.tick - 1
        experiment = self._experiment is not None
        if experiment:
            self._experiment = None
            self._experiment_values = ()
        hold = limit_stop or (
            hold
            and not experiment
            and status in ("completed", "stopped")
            and self.enabled
            and self.estop_reason is None
            and self.config.run_hold_s > 0.0
        )
        enabled_after = self._enabled_before_run and self.estop_reason is None
        if not hold:
            self.enabled = enabled_after
        self.emit(
            {
                "event": "run_ended",
                "run_id": run_id,
                "last_tick": last_tick,
                "status": status,
                "reason": reason,
                "enabled_after": hold or enabled_after,  # a hold drives the motor
                "hold": hold,
            }
        )
        if hold:
            self._start_hold(last_tick, limit_stop)
        else:
            self._restore_found()

    def _start_hold(self, last_tick: int, limit_stop: bool = False) -> None:
        """A hold from the tick after `last_tick`: the run's controller on its final
        reference, braking in its last part; a controlled stop brakes from its first tick at
        the current limit and ends with the current cut."""
        self.holding = True
        self.enabled = True
        self._limit_stopping = limit_stop
        self._hold_reference = float(self._sample[REFERENCE])
        self._hold_tick0 = last_tick + 1
        hold_s = LIMIT_STOP_S if limit_stop else self.config.run_hold_s
        hold_ticks = round(hold_s / self.config.period_s)
        self._hold_last_tick = last_tick + hold_ticks
        if limit_stop:
            self._enabled_before_run = False
            self._brake_tick = self.tick  # from this tick on
            self._brake_gain, self._brake_limit_a = LIMIT_BRAKE_A_PER_RAD_S, self._limit_a
        else:
            self._brake_tick = self._hold_tick0 + round(hold_ticks * (1.0 - HOLD_BRAKE_FRACTION))
            self._brake_gain, self._brake_limit_a = BRAKE_A_PER_RAD_S, HOMING_CURRENT_A
        self._hold_still = 0

    def _end_hold(self, still: bool, last_tick: int) -> None:
        """The hold is over (after tick `last_tick`): report it, restore the state found."""
        self.holding = False
        limit_stop, self._limit_stopping = self._limit_stopping, False
        hold_s = (last_tick - self._hold_tick0 + 1) * self.config.period_s
        self.enabled = self._enabled_before_run and self.estop_reason is None
        self.emit(
            {
                "event": "hold_ended",
                "tick": self.tick,
                "hold_s": hold_s,
                "still": still,
                "last_tick": last_tick,
                "enabled_after": self.enabled,
                "limit_stop": limit_stop,
            }
        )
        self._restore_found()

    def _restore_found(self) -> None:
        """The controller the run found is live again (if the run had its own)."""
        if self._found is None:
            return
        controller, name, gains = self._found
        self._found = None
        if controller is None:  # the run found none: none again
            self.controller, self.live = None, (None, {})
            self.enabled = False
            self.emit(
                {
                    "event": "controller",
                    "tick": self.tick,
                    "name": None,
                    "gains": {},
                    "term_names": [],
                    "restored": True,
                }
            )
            return
        self._install(controller, name, gains, restored=True)
        if self.enabled:
            controller.reset()
