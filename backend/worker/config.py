"""Configuration of the hardware worker: one frozen dataclass, validated at construction."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from backend.control.twin import TwinDesign
from backend.worker.commands import CommandPreparer, check_twin
from hardware.daq import BACKENDS, DaqConfig
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S, PayloadModel, payload_model

MAX_SPIN_S = 0.001
"""The longest busy wait before a deadline: the last fraction of a millisecond."""
SIM_SPEED_MAX = "max"
"""The simulator's speed without pacing: as fast as the CPU allows."""
SimSpeed = int | float | str


def sim_speed(value: object) -> SimSpeed:
    """A simulator speed from a setting, an option or a request: 1 (real time), a number
    N >= 1 (N x real time; "20" as well as 20) or "max"; ValueError naming the value
    otherwise. Whole numbers come back as int."""
    if isinstance(value, str) and value.strip().lower() == SIM_SPEED_MAX:
        return SIM_SPEED_MAX
    number = value
    if isinstance(value, str):
        try:
            number = float(value)
        except ValueError:
            number = None
    if isinstance(number, bool) or not isinstance(number, int | float):
        number = None
    if number is None or not (math.isfinite(number) and number >= 1.0):
        raise ValueError(
            f'the simulator speed must be 1 (real time), a number N >= 1 or "max", got {value!r}'
        )
    return int(number) if float(number).is_integer() else float(number)


@dataclass(frozen=True)
class WorkerConfig:
    """The loop's backend, period, safety limits, real-time settings and buffers.

    - `current_limit_a`: software clamp of every commanded current.
    - `angle_limits_rad`: (low, high) soft limits of the measured angle; None: none.
      Outside them the worker trips to the safe state (E-stop latched).
    - `watchdog_s`: the stall watchdog trips when no tick completed for this long while the
      loop drives the motor (a tick that merely overruns its deadline does not trip it);
      the backend's stall watch kills a worker whose tick is not completed this long after
      its deadline while it drives the motor (HardwareWorker).
    - `oscillation_watchdog`: trip on a chattering effort (its feedback part above 20 Hz at
      >= 0.4 of the current limit RMS over a 0.5 s window, reversing >= 10 times in it) or a
      strain at the A/D limit for 0.15 s.
    - `run_hold_s`: the longest hold after a run's normal end (the run's controller keeps
      the final reference until the arm is still).
    - `spin_s`: the loop sleeps to `spin_s` before a deadline, then spins: at most
      `MAX_SPIN_S` and less than the period, so the loop's CPU use stays a fraction.
    - `realtime`: try SCHED_FIFO at `fifo_priority`, pin the loop thread to `cpu` (None:
      the last allowed CPU) and lock memory; each is skipped with a logged notice where the
      system refuses it.
    - `ring_capacity`: samples the shared-memory ring holds (65536 = 196 s at 3 ms).
    - `parent_check_s`: how often the worker checks that the backend is alive (the
      fallback: a thread waiting on the backend's pidfd signals its death at once).
    - `start_estop_reason`: the loop starts with the E-stop latched for this reason (the
      supervisor's restart after a worker death); None: it starts clear.
    - `spare_worker`: the supervisor keeps a spare worker process started and waiting,
      so a restart after a death takes a DAQ open, not a process start (a fork of the
      workers' forkserver, or with spawn ~2 s of imports); it is started `spare_delay_s`
      after a worker is ready, never competing with a start-up or a plant switch's.
    - `twin`: the digital twin the loop runs beside the controller (backend.control.twin,
      designed for `period_s`); None: none (the predicted fields are NaN).
    - `sim_speed`: the simulator's speed (`sim_speed()`): 1 real time; N: a tick every
      period / N of wall time; "max": no wait. The loop's time stays simulated (tick *
      period): nothing is skipped, and a host stall only makes it wait. The DAS-1600
      backends run at 1 only.
    """

    backend: str = "sim"
    daq: DaqConfig = field(default_factory=DaqConfig)
    period_s: float = SAMPLE_PERIOD_S
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A
    angle_limits_rad: tuple[float, float] | None = (-math.pi, math.pi)
    watchdog_s: float = 0.030
    oscillation_watchdog: bool = True
    run_hold_s: float = 3.0
    spin_s: float = 0.0005
    realtime: bool = True
    fifo_priority: int = 50
    cpu: int | None = None
    ring_capacity: int = 65536
    parent_check_s: float = 0.05
    start_estop_reason: str | None = None
    spare_worker: bool = False
    spare_delay_s: float = 30.0
    twin: TwinDesign | None = None
    sim_speed: SimSpeed = 1

    def __post_init__(self) -> None:
        if self.backend not in BACKENDS:
            raise ValueError(f"backend must be one of {', '.join(BACKENDS)}, got {self.backend!r}")
        if not isinstance(self.daq, DaqConfig):
            raise ValueError(f"daq must be a DaqConfig, got {self.daq!r}")
        _check_positive("period_s", self.period_s)
        _check_positive("current_limit_a", self.current_limit_a)
        if self.angle_limits_rad is not None:
            low, high = self.angle_limits_rad
            if not (math.isfinite(low) and math.isfinite(high) and low < high):
                raise ValueError(
                    f"angle_limits_rad must be finite (low, high) with low < high,"
                    f" got {self.angle_limits_rad!r}"
                )
        _check_positive("watchdog_s", self.watchdog_s)
        if not isinstance(self.oscillation_watchdog, bool):
            raise ValueError(
                f"oscillation_watchdog must be a bool, got {self.oscillation_watchdog!r}"
            )
        if not (isinstance(self.run_hold_s, int | float) and 0.0 <= self.run_hold_s <= 60.0):
            raise ValueError(f"run_hold_s must be in [0, 60] s, got {self.run_hold_s!r}")
        spin_max = min(MAX_SPIN_S, self.period_s / 2)
        if not (isinstance(self.spin_s, int | float) and 0.0 <= self.spin_s <= spin_max):
            raise ValueError(f"spin_s must be in [0, {spin_max:g}] s, got {self.spin_s!r}")
        _check_count("fifo_priority", self.fifo_priority, 1)
        if self.cpu is not None:
            _check_count("cpu", self.cpu, 0)
        _check_count("ring_capacity", self.ring_capacity, 2)
        _check_positive("parent_check_s", self.parent_check_s)
        if not (isinstance(self.spare_delay_s, int | float) and 0.0 <= self.spare_delay_s < 3600):
            raise ValueError(f"spare_delay_s must be in [0, 3600) s, got {self.spare_delay_s!r}")
        check_twin(self.twin, self.period_s)
        speed = sim_speed(self.sim_speed)
        if speed != 1 and self.backend != "sim":
            raise ValueError(
                f"the {self.backend} backend runs in real time only: sim_speed must be 1,"
                f" got {self.sim_speed!r}"
            )
        object.__setattr__(self, "sim_speed", speed)

    @property
    def period_ns(self) -> int:
        return round(self.period_s * 1e9)

    @property
    def paced(self) -> bool:
        """Whether the loop keeps real time (speed 1): a missed deadline is lost, a stall
        trips, as on the rig."""
        return self.sim_speed == 1

    @property
    def tick_wall_ns(self) -> int:
        """Wall time between ticks: the period / speed (0 at "max")."""
        if self.sim_speed == SIM_SPEED_MAX:
            return 0
        return round(self.period_ns / self.sim_speed)

    @property
    def plant_model(self) -> PayloadModel:
        """The plant model in use: the simulated plant's (an identified one, or the thesis
        model of its payload)."""
        sim = self.daq.sim
        return sim.model if sim.model is not None else payload_model(sim.payload_g)

    def command_preparer(self) -> CommandPreparer:
        """A preparer for this loop's period, clamp, soft limits and plant model."""
        return CommandPreparer(
            self.period_s, self.current_limit_a, self.plant_model, self.angle_limits_rad
        )


def _check_positive(name: str, value: object) -> None:
    if not (isinstance(value, int | float) and math.isfinite(value) and value > 0.0):
        raise ValueError(f"{name} must be a positive finite number, got {value!r}")


def _check_count(name: str, value: object, low: int) -> None:
    if isinstance(value, bool) or not isinstance(value, int) or value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
