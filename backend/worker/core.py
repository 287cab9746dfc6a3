"""The loop core: one tick = apply pending commands, read, control, enforce safety, write,
publish. No clock inside: `run_loop` (timing.py) calls it against deadlines, tests call it
with a fake clock.

State: the loop always samples and publishes. The controller drives the motor only while
`enabled` (an operator's Enable, or a run); otherwise the current is zero. A run records
from `StartRun` to its end and then restores the enabled state it found. E-stop overrides
everything and latches until `ResetEStop`; every safety trip (current NaN, angle soft
limit, watchdog, DAQ error, controller exception) is a latched E-stop with its reason,
and aborts the active run (its samples up to the fault are already published).

An identification experiment (`StartExperiment`, prepared off the tick into a tuple of
values) is a run whose tick k takes value k of the plan: the reference of its own
controller (closed loop) or the current itself (open loop), under the same limits; it ends
after the plan's last tick, or by StopRun or a trip, always disabled (zero current).

Hot path: per tick nothing is allocated but Python floats, nothing is logged; events
(`emit`) are sent only when the state changes.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import asdict
from typing import Any

import numpy as np

from backend.control.base import ANGLE, REFERENCE, Controller
from backend.control.base import SAMPLE_FIELDS as CONTROLLER_FIELDS
from backend.simulation.reference import Reference
from backend.worker.commands import (
    ControllerChange,
    Disable,
    Enable,
    EStop,
    PreparedExperiment,
    ResetEStop,
    SetReference,
    StartRun,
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
    SAMPLE_FIELDS,
    TERM_SLOTS,
    SampleRing,
)
from hardware.daq import Daq, DaqError

Event = dict[str, Any]

_SAMPLE = slice(FIELD["reference"], FIELD["reference"] + len(CONTROLLER_FIELDS))
_TERMS = FIELD["term_0"]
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
        self.controller_name: str | None = None
        self.gains: dict[str, Any] = {}
        self.run_id = 0
        self.overruns = 0
        self.consecutive_overruns = 0
        self.submitted = 0
        """Commands submitted so far; the tick drains `_pending` only when this moved."""
        self._pending: deque = deque()
        self._applied = 0
        self._reference: Reference | None = None
        self._reference_t0 = 0.0
        self._enabled_before_run = False
        self._run_last_tick = -1
        self._t = 0.0
        self._effort = 0.0
        self._row = np.full(len(SAMPLE_FIELDS), np.nan)
        self._sample = self._row[_SAMPLE]
        self._measured = self._sample[ANGLE:]
        self._terms = self._row[_TERMS:_TERMS]
        self._experiment: PreparedExperiment | None = None
        self._experiment_values: tuple[float, ...] = ()
        self._experiment_tick0 = 0
        self._low_rad, self._high_rad = config.angle_limits_rad or (-math.inf, math.inf)
        self._limit_a = config.current_limit_a
        # A restarted worker (the supervisor's, after a death) starts latched.
        if config.start_estop_reason is not None:
            self.trip(config.start_estop_reason)

    # -- the backend side (another thread) -------------------------------------------------

    def submit(self, prepared: object) -> None:
        """Queue a prepared command for the next tick boundary."""
        self._pending.append(prepared)
        self.submitted += 1

    @property
    def estopped(self) -> bool:
        return self.estop_reason is not None

    # -- one tick --------------------------------------------------------------------------

    def cycle(self, t: float, lateness_s: float) -> None:
        """Commands, read, control, safety, write; the row is published by `publish`."""
        row = self._row
        self._t = t
        row[_TICK] = self.tick
        row[_T] = t
        row[_RUN] = 0.0
        row[_LATENESS] = lateness_s
        if self.submitted != self._applied:
            self._apply_pending()
        row[_RUN] = self.run_id
        experiment = self._experiment
        if experiment is not None:
            value = self._experiment_values[self.tick - self._experiment_tick0]
            self._sample[REFERENCE] = value if experiment.closed_loop else 0.0
        else:
            reference = self._reference
            self._sample[REFERENCE] = (
                0.0 if reference is None else reference.value(t - self._reference_t0)
            )
        if self.daq_failed:
            self._measured.fill(np.nan)
            self._effort = 0.0
            return
        try:
            self.daq.read(out=self._measured)
        except DaqError as exc:
            self._daq_fault(exc)
            return
        effort = 0.0
        if self.enabled:
            effort = self._control() if experiment is None else self._excite(experiment, value)
        try:
            self._effort = self.daq.write(effort)
        except DaqError as exc:
            self._daq_fault(exc)

    def publish(self, compute_s: float, overrun: bool) -> None:
        """Telemetry, watchdog, the sample into the ring, a timed run's end."""
        row = self._row
        row[_EFFORT] = self._effort
        row[_COMPUTE] = compute_s
        flags = 0
        if overrun:
            flags = FLAG_OVERRUN
            self.overruns += 1
            self.consecutive_overruns += 1
        else:
            self.consecutive_overruns = 0
        if self.enabled:
            flags |= FLAG_ENABLED
        if row[_RUN]:
            flags |= FLAG_RUN
        if self.estop_reason is not None:
            flags |= FLAG_ESTOP
        if self.daq_failed:
            flags |= FLAG_DAQ_FAULT
        row[_FLAGS] = flags
        if self.controller is not None and self._experiment is None:
            np.copyto(self._terms, self.controller.terms)
        self.ring.write(row)
        if self.consecutive_overruns >= self.config.max_consecutive_overruns:
            self.consecutive_overruns = 0
            self.trip(f"watchdog: {self.config.max_consecutive_overruns} consecutive overruns")
        if self.run_id and self.tick == self._run_last_tick:
            self._end_run("completed", "duration reached")
        self.tick += 1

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
        if self.run_id:
            self._end_run("aborted", reason)

    def _daq_fault(self, exc: DaqError) -> None:
        self.daq_failed = True
        self._effort = 0.0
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
        self.estop_reason = None
        self.consecutive_overruns = 0
        self.emit({"event": "estop_reset", "tick": self.tick})

    # -- commands ----------------------------------------------------------------------------

    def _apply_pending(self) -> None:
        while self._pending:
            command = self._pending.popleft()
            self._applied += 1
            self._apply(command)

    def _apply(self, command: object) -> None:
        if isinstance(command, EStop):
            self.trip(command.reason)
        elif isinstance(command, ResetEStop):
            self._reset_estop()
        elif isinstance(command, ControllerChange):
            self._change_controller(command)
        elif isinstance(command, SetReference):
            self._set_reference(command.reference)
        elif self.estop_reason is not None and isinstance(
            command, Enable | StartRun | PreparedExperiment
        ):
            self._reject(command, f"E-stop latched ({self.estop_reason}): reset it first")
        elif isinstance(command, Enable | Disable):
            if self.run_id:
                self._enabled_before_run = isinstance(command, Enable)
            else:
                self._set_enabled(isinstance(command, Enable))
        elif isinstance(command, StartRun):
            self._start_run(command)
        elif isinstance(command, PreparedExperiment):
            self._start_experiment(command)
        elif isinstance(command, StopRun):
            if self.run_id:
                self._end_run("stopped", "stop requested")
        else:
            self._reject(command, "unknown command")

    def _reject(self, command: object, reason: str) -> None:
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
        if change.retune and self.controller is not None:
            retune(self.controller, change.controller)
        else:
            self.controller = change.controller
        self.controller_name = change.name
        self.gains = change.gains
        names = self.controller.term_names[:TERM_SLOTS]
        self._row[_TERMS:] = np.nan
        self._terms = self._row[_TERMS : _TERMS + len(names)]
        self.emit(
            {
                "event": "controller",
                "tick": self.tick,
                "name": change.name,
                "gains": dict(change.gains),
                "term_names": list(names),
            }
        )

    def _set_reference(self, reference: Reference) -> None:
        self._reference = reference
        self._reference_t0 = self._t
        self.emit({"event": "reference", "tick": self.tick, "reference": asdict(reference)})

    def _start_run(self, command: StartRun) -> None:
        if self.controller is None:
            self._reject(command, "no controller selected")
            return
        if self.run_id:
            self._end_run("stopped", f"run {command.run_id} started")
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
                "gains": dict(self.gains),
                "term_names": list(self.controller.term_names[:TERM_SLOTS]),
                "reference": None if self._reference is None else asdict(self._reference),
                "duration_s": command.duration_s,
            }
        )

    def _start_experiment(self, experiment: PreparedExperiment) -> None:
        if self.run_id:
            self._end_run("stopped", f"experiment {experiment.run_id} started")
        self._enabled_before_run = False  # the safe state after the experiment
        self.run_id = experiment.run_id
        self._experiment = experiment
        self._experiment_values = experiment.values
        self._experiment_tick0 = self.tick
        self._run_last_tick = self.tick + experiment.n_ticks - 1
        if experiment.controller is not None:
            experiment.controller.reset()
        self._row[_TERMS:] = np.nan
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
            }
        )

    def shutdown(self, reason: str) -> None:
        """After the last tick: abort the active run, zero the outputs, release the DAQ."""
        if self.run_id:
            self._end_run("aborted", f"worker stopped: {reason}", last_tick=self.tick - 1)
        self.enabled = False
        self.daq.close()

    def _end_run(self, status: str, reason: str, last_tick: int | None = None) -> None:
        """A run holds the ticks whose `run_id` column is its id: a command ends it before
        the tick (the run was not active in it), a fault or its duration within the tick."""
        run_id, self.run_id = self.run_id, 0
        if last_tick is None:
            last_tick = self.tick if self._row[_RUN] == run_id else self.tick - 1
        if self._experiment is not None:
            self._experiment = None
            self._experiment_values = ()
        self.enabled = self._enabled_before_run and self.estop_reason is None
        self.emit(
            {
                "event": "run_ended",
                "run_id": run_id,
                "last_tick": last_tick,
                "status": status,
                "reason": reason,
                "enabled_after": self.enabled,
            }
        )
