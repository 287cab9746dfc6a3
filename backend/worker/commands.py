"""Commands to the loop, and their preparation off the tick.

The backend sends the plain dataclasses below. `CommandPreparer` turns each into what the
loop applies at a tick boundary - a controller built from the registry, a reference -
so nothing expensive runs inside a tick; it raises ValueError for a command that cannot
apply (unknown controller, bad gain). The backend runs a preparer too, to reject bad
commands synchronously; both see the same commands in the same order. The backend sends
each command with its own preparation (`Prebuilt`): the worker's preparer takes the
controllers, homing, excitation and twin built there instead of building them again, so
the worker process builds nothing while its loop runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from backend.control.base import Controller
from backend.control.homing import HOME_TIMEOUT_S, homing_controller
from backend.control.registry import build_controller
from backend.control.twin import Twin, TwinDesign
from backend.identification.plans import CLOSED_LOOP, OPEN_LOOP, ExcitationPlan
from backend.simulation.reference import Reference, limit_refusal
from hardware.params import PayloadModel

MAX_EXPERIMENT_TICKS = 2_400_000
"""Longest experiment: two hours at 3 ms."""

STRUCTURAL_GAINS = (
    "lpf_hz",
    "observer",
    "dither_a",
    "dither_hz",
    "prefilter",
    "shaper",
    "shaper_payload",
    "model_b1",
    "model_a2",
    "model_a3",
    "shaper_hz",
    "shaper_damping",
)
"""Gains that change a controller's structure: changing one rebuilds the controller."""


@dataclass(frozen=True)
class SelectController:
    name: str
    gains: dict[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class UpdateGains:
    """Change some gains of the active controller; the others keep their values."""

    gains: dict[str, Any]


@dataclass(frozen=True)
class SetReference:
    reference: Reference


@dataclass(frozen=True)
class StartRun:
    """Record every tick from now on; the controller runs (enabled) until the run ends.

    `reference` (if given) becomes the reference at the start; `duration_s` (if given)
    ends the run as completed after that long. `controller` (if given) drives the run and
    the controller the run found is live again after it (None: the live one, as it is).
    `home_first`: the worker homes the arm (as `Home`) before the run's first tick.
    """

    run_id: int
    reference: Reference | None = None
    duration_s: float | None = None
    controller: SelectController | None = None
    home_first: bool = False

    def __post_init__(self) -> None:
        if isinstance(self.run_id, bool) or not isinstance(self.run_id, int) or self.run_id < 1:
            raise ValueError(f"run_id must be a positive integer, got {self.run_id!r}")
        if self.duration_s is not None and not (
            math.isfinite(self.duration_s) and self.duration_s > 0.0
        ):
            raise ValueError(f"duration_s must be positive and finite, got {self.duration_s!r}")
        if self.controller is not None and not isinstance(self.controller, SelectController):
            raise ValueError(f"controller must be a SelectController, got {self.controller!r}")
        if not isinstance(self.home_first, bool):
            raise ValueError(f"home_first must be true or false, got {self.home_first!r}")


@dataclass(frozen=True)
class Home:
    """Bring the arm to 0 deg under the gentle homing controller, then restore the state
    found; fails after `timeout_s`."""

    timeout_s: float = HOME_TIMEOUT_S

    def __post_init__(self) -> None:
        if not (isinstance(self.timeout_s, int | float) and 0.0 < self.timeout_s <= 600.0):
            raise ValueError(f"timeout_s must be in (0, 600] s, got {self.timeout_s!r}")


@dataclass(frozen=True)
class StartExperiment:
    """Run an identification plan as a recorded run, tick by tick, then the safe state.

    `plan` is an `ExcitationPlan` (backend.identification.plans): a closed-loop plan's
    value is the reference [rad] through the controller it names (`plan.controller`,
    `plan.gains`), an open-loop plan's value is the motor current [A] itself (recorded
    reference 0). The run lasts `plan.n_ticks` ticks and ends `completed`; `StopRun`
    cancels it (`stopped`), a trip aborts it; after it the controller is disabled (zero
    current) whatever state it found.
    """

    run_id: int
    plan: ExcitationPlan

    def __post_init__(self) -> None:
        if isinstance(self.run_id, bool) or not isinstance(self.run_id, int) or self.run_id < 1:
            raise ValueError(f"run_id must be a positive integer, got {self.run_id!r}")
        if getattr(self.plan, "mode", None) not in (CLOSED_LOOP, OPEN_LOOP):
            raise ValueError(f"not an excitation plan: {self.plan!r}")


@dataclass(frozen=True)
class StopRun:
    pass


@dataclass(frozen=True)
class SetTwin:
    """Run the digital twin `design` beside the loop from the next tick boundary (primed from
    that tick's measurement); None: no twin (the predicted fields NaN)."""

    design: TwinDesign | None


INJECTABLE_FAULTS = ("stick_channel",)
"""Faults `InjectFault` can give a backend that supports them (the emulated DAS-1600)."""


@dataclass(frozen=True)
class InjectFault:
    """For the fault tests of a running worker: call the backend's fault `fault(*args)`
    (e.g. `InjectFault("stick_channel", (2,))`: A/D input 2 returns its last code forever).
    The loop rejects it on a backend without that fault (the real card has none)."""

    fault: str
    args: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        if self.fault not in INJECTABLE_FAULTS:
            raise ValueError(
                f"fault must be one of {', '.join(INJECTABLE_FAULTS)}, got {self.fault!r}"
            )
        if not all(isinstance(a, int) and not isinstance(a, bool) for a in self.args):
            raise ValueError(f"fault args must be integers, got {self.args!r}")


@dataclass(frozen=True)
class EStop:
    reason: str = "operator E-stop"


@dataclass(frozen=True)
class ResetEStop:
    pass


@dataclass(frozen=True)
class Enable:
    pass


@dataclass(frozen=True)
class Disable:
    pass


Command = (
    SelectController
    | UpdateGains
    | SetReference
    | StartRun
    | Home
    | StartExperiment
    | StopRun
    | EStop
    | ResetEStop
    | Enable
    | Disable
    | SetTwin
    | InjectFault
)


@dataclass(frozen=True)
class Prebuilt:
    """A command as the backend sends it to the worker, with the backend's preparation of it.

    Building a controller holds the interpreter lock in C for up to tens of ms at a time
    (scipy's matrix exponential, LAPACK; numba loading a kernel), and the loop needs the
    lock every tick: in the worker's process such a build stalls the loop, however the
    threads are scheduled. The worker's preparer takes what was built here (`prepare`'s
    `prebuilt`) and does the bookkeeping itself, on its own view of the live controller."""

    command: Command
    prepared: object


@dataclass(frozen=True)
class ControllerChange:
    """A prepared SelectController / UpdateGains: the new controller and its gain values.

    `retune` says the active controller keeps its state and only takes the new gains.
    `base` (an UpdateGains's): the controller name and gains the change was prepared
    against; the loop applies it only if its controller is still that one (a run's end may
    have restored another in between), else it rejects it and changes nothing.
    """

    controller: Controller
    name: str
    gains: dict[str, Any]
    retune: bool
    base: tuple[str, dict[str, Any]] | None = None


@dataclass(frozen=True)
class PreparedRun:
    """A prepared StartRun: the command, its own controller built (None: the live one) and,
    for `home_first`, the homing."""

    start: StartRun
    change: ControllerChange | None
    home: PreparedHome | None = None

    @property
    def run_id(self) -> int:
        return self.start.run_id


@dataclass(frozen=True)
class PreparedHome:
    """A prepared Home: its timeout and the homing controller, built."""

    timeout_s: float
    controller: Controller


@dataclass(frozen=True)
class PreparedExperiment:
    """A prepared StartExperiment: every excitation value precomputed (Python floats, so
    the tick only indexes), and for a closed-loop plan its own controller."""

    run_id: int
    closed_loop: bool
    values: tuple[float, ...]
    controller: Controller | None
    name: str
    gains: dict[str, Any]
    plan: ExcitationPlan

    @property
    def n_ticks(self) -> int:
        return len(self.values)


@dataclass(frozen=True)
class PreparedTwin:
    """A prepared SetTwin: the per-tick twin built (its arrays preallocated), or None."""

    twin: Twin | None
    design: TwinDesign | None


def check_twin(design: object, period_s: float) -> None:
    """ValueError unless `design` is None or a TwinDesign for a loop of `period_s`."""
    if design is None:
        return
    if not isinstance(design, TwinDesign):
        raise ValueError(f"twin must be a TwinDesign or None, got {design!r}")
    if not math.isclose(design.dt, period_s, rel_tol=1e-9):
        raise ValueError(
            f"twin {design.model_id!r} was designed for a {design.dt} s period, the loop's is"
            f" {period_s} s"
        )


def rejection(command: object, reason: str) -> dict[str, Any]:
    """The event that reports a command the worker did not apply; `run_id` names the run a
    refused StartRun / StartExperiment would have been (None for other commands)."""
    return {
        "event": "rejected",
        "command": repr(command),
        "run_id": getattr(command, "run_id", None),
        "reason": reason,
    }


def retune(active: Controller, new: Controller) -> None:
    """Give `active` the gains of `new` (same controller, same structure), keeping its state:
    every layer's, from the outermost wrapper (pre-filter, dither) to the controller inside."""
    while active is not None:
        active.set_gains(new.gains)
        active, new = getattr(active, "inner", None), getattr(new, "inner", None)


class CommandPreparer:
    """Follows the controller the commands select; builds what each command needs.

    Its view of the live controller (`name`, `gains`) follows the commands it prepares and
    is re-synchronised with the loop's truth by `sync` (a run's end restores the controller
    the run found, which no command says). `model` is the LQR's design model (None: the
    registry's default, 0 g). References (of runs, `SetReference`, closed-loop experiments)
    within LIMIT_ROOM_DEG of `angle_limits_rad` (or beyond) are refused."""

    def __init__(
        self,
        dt: float,
        current_limit_a: float,
        model: PayloadModel | None = None,
        angle_limits_rad: tuple[float, float] | None = None,
    ) -> None:
        self.dt = dt
        self.current_limit_a = current_limit_a
        self.model = model
        self.angle_limits_rad = angle_limits_rad
        self.name: str | None = None
        self.gains: dict[str, Any] = {}

    def sync(self, name: str | None, gains: dict[str, Any]) -> None:
        """Take the loop's live controller as the view the next commands build on."""
        self.name, self.gains = name, dict(gains)

    def prepare(
        self, command: Command, prebuilt: object = None
    ) -> Command | ControllerChange | PreparedRun | PreparedTwin:
        """What the loop applies for `command`. `prebuilt`: another preparer's result for
        the same command (the backend's); its controllers, homing, excitation and twin are
        taken instead of built again where they are the ones this preparer would build (an
        UpdateGains's controller only when it has the gains this view gives it)."""
        if isinstance(command, SelectController):
            return self._change(command.name, dict(command.gains), False, prebuilt=prebuilt)
        if isinstance(command, UpdateGains):
            if self.name is None:
                raise ValueError("no controller selected: select one before changing gains")
            gains = {**self.gains, **command.gains}
            same = all(gains.get(k) == self.gains.get(k) for k in STRUCTURAL_GAINS)
            base = (self.name, dict(self.gains))
            return self._change(self.name, gains, retune=same, base=base, prebuilt=prebuilt)
        if isinstance(command, StartExperiment):
            if isinstance(prebuilt, PreparedExperiment):
                return prebuilt
            return self._experiment(command)
        if isinstance(command, Home):
            if isinstance(prebuilt, PreparedHome):
                return prebuilt
            return PreparedHome(command.timeout_s, homing_controller(self.dt))
        if isinstance(command, SetTwin):
            check_twin(command.design, self.dt)
            if isinstance(prebuilt, PreparedTwin):
                return prebuilt
            twin = None if command.design is None else Twin(command.design)
            return PreparedTwin(twin, command.design)
        if not isinstance(command, Command):
            raise ValueError(f"not a loop command: {command!r}")
        reference = getattr(command, "reference", None)
        refusal = None if reference is None else reference.limit_refusal(self.angle_limits_rad)
        if refusal is not None:
            raise ValueError(refusal)
        if isinstance(command, StartRun):
            return self._run(command, prebuilt if isinstance(prebuilt, PreparedRun) else None)
        if self.name is None and isinstance(command, Enable):
            raise ValueError("no controller selected: select one before enabling or a run")
        return command

    def _run(self, command: StartRun, prebuilt: PreparedRun | None) -> PreparedRun:
        selected = command.controller
        if selected is None and self.name is None:
            raise ValueError("no controller selected: select one before enabling or a run")
        change = (
            None
            if selected is None
            else self._change(
                selected.name,
                dict(selected.gains),
                False,
                prebuilt=None if prebuilt is None else prebuilt.change,
            )
        )
        home = None if prebuilt is None else prebuilt.home
        if command.home_first and home is None:
            home = PreparedHome(HOME_TIMEOUT_S, homing_controller(self.dt))
        return PreparedRun(command, change, home if command.home_first else None)

    def _experiment(self, command: StartExperiment) -> PreparedExperiment:
        plan = command.plan
        if not math.isclose(plan.dt, self.dt, rel_tol=1e-9):
            raise ValueError(f"the plan's period {plan.dt} s differs from the loop's {self.dt} s")
        n = plan.n_ticks
        if not 1 <= n <= MAX_EXPERIMENT_TICKS:
            raise ValueError(f"the plan has {n} ticks: must be 1..{MAX_EXPERIMENT_TICKS}")
        values = tuple(float(plan.value(k)) for k in range(n))
        if not all(math.isfinite(v) for v in values):
            raise ValueError("the plan has a value that is not finite")
        if plan.mode == CLOSED_LOOP:
            extremes = (math.degrees(min(values)), math.degrees(max(values)))
            refusal = limit_refusal("the plan's reference", *extremes, self.angle_limits_rad)
            if refusal is not None:
                raise ValueError(refusal)
            gains = dict(plan.gains)
            controller = build_controller(
                plan.controller, gains, dt=self.dt, current_limit_a=self.current_limit_a
            )
            return PreparedExperiment(
                command.run_id, True, values, controller, plan.controller, gains, plan
            )
        if max(abs(v) for v in values) > self.current_limit_a:
            raise ValueError(f"the plan's current exceeds the {self.current_limit_a} A limit")
        return PreparedExperiment(command.run_id, False, values, None, "open_loop", {}, plan)

    def _change(
        self,
        name: str,
        gains: dict[str, Any],
        retune: bool,
        base: tuple[str, dict[str, Any]] | None = None,
        prebuilt: object = None,
    ) -> ControllerChange:
        if (
            isinstance(prebuilt, ControllerChange)
            and prebuilt.name == name
            and prebuilt.gains == gains
        ):
            controller = prebuilt.controller
        else:
            controller = build_controller(
                name, gains, model=self.model, dt=self.dt, current_limit_a=self.current_limit_a
            )
        self.name, self.gains = name, gains
        return ControllerChange(controller, name, gains, retune, base)
