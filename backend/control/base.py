"""The interface every controller shares.

A controller takes one measurement sample, a float64 array indexed by the constants
below in SI units (rad, rad/s, strain gauge volts), and returns the motor current [A],
saturated at +-current_limit_a. Each channel is clamped to +-MEASUREMENT_BOUND first, so
every finite sample gives a finite effort (a NaN stays NaN: the worker trips on it).
Gains are a frozen dataclass replaced as one reference (`set_gains`), so a step sees
either the old or the new set, never a mixture. Subclasses implement `_step`. The
internal terms of the last step are in `terms`, named by `term_names`, for plotting.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import fields
from typing import TYPE_CHECKING, Any, ClassVar

import numba
import numpy as np

from backend.control.names import SAMPLE_FIELDS
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S

if TYPE_CHECKING:
    import control

REFERENCE, ANGLE, SPEED, BASE_STRAIN, SECOND_STRAIN = range(5)
MEASUREMENT_BOUND = 1e6
"""Far beyond any reading (the A/D spans +-10 V, the arm a few rad), and small enough that
no gain, filter or observer term can overflow to inf (where inf - inf would give NaN)."""


def new_sample() -> np.ndarray:
    """A zeroed measurement sample, to be filled in place each tick."""
    return np.zeros(len(SAMPLE_FIELDS))


@numba.njit("void(float64[:], float64[:], float64)", cache=True, boundscheck=True)
def clamp(sample: np.ndarray, out: np.ndarray, bound: float) -> None:
    """out = sample[:len(out)] clamped to +-bound, NaN kept; IndexError if sample is shorter.
    Compiled: 0.23 us a call against 0.87 us for np.minimum + np.maximum with out= (paid on
    every controller step)."""
    for k in range(out.shape[0]):
        v = sample[k]
        out[k] = bound if v > bound else -bound if v < -bound else v


class NoLinearForm(ValueError):
    """The controller has no linear form to analyse (a switching law: the VSSMC)."""


def check_gains(gains: Any) -> None:
    """Every gain of a gains dataclass must be a finite number."""
    for f in fields(gains):
        value = getattr(gains, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        if not math.isfinite(value):
            raise ValueError(f"gain {f.name} must be finite, got {value!r}")


class Controller(ABC):
    """Discrete-time controller with period `dt` [s] and output limit [A]."""

    name: ClassVar[str]
    term_names: ClassVar[tuple[str, ...]]
    switching_law: ClassVar[bool] = False
    """True for a law that switches the current's sign at the limit by design (sliding
    mode): the worker's oscillation watchdog then judges it by the strains only."""

    def __init__(
        self,
        gains: Any,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
    ) -> None:
        if not dt > 0.0:
            raise ValueError(f"controller period dt must be positive, got {dt!r}")
        if not current_limit_a > 0.0:
            raise ValueError(f"current limit must be positive, got {current_limit_a!r}")
        self.dt = dt
        self.current_limit_a = current_limit_a
        self.terms = np.zeros(len(self.term_names))
        self._bounded = new_sample()
        self._gains = gains
        self.set_gains(gains)
        self.reset()

    @property
    def gains(self) -> Any:
        return self._gains

    def set_gains(self, gains: Any) -> None:
        """Replace the whole gain set at once (between two steps)."""
        check_gains(gains)
        self._gains = gains

    def saturate(self, u: float) -> float:
        """Clamp an effort to the current limit."""
        limit = self.current_limit_a
        return limit if u > limit else -limit if u < -limit else u

    def step(self, sample: np.ndarray) -> float:
        """One period: the measurement sample in, the saturated effort [A] out."""
        clamp(sample, self._bounded, MEASUREMENT_BOUND)
        return self._step(self._bounded)

    @abstractmethod
    def _step(self, sample: np.ndarray) -> float:
        """`step` on a sample within +-MEASUREMENT_BOUND."""

    def reset(self) -> None:
        """Forget all internal state (integrators, filters, previous samples)."""
        self.terms[:] = 0.0

    def linear_system(self) -> control.StateSpace:
        """The step as a discrete-time system (period dt): inputs the five sample channels,
        output the effort [A] before saturation, valid while no limit or switch acts."""
        raise NoLinearForm(f"controller {self.name!r} has no linear form: it cannot be analysed")


class Wrapper(Controller):
    """A controller around `inner` whose gains, name and terms are `inner`'s: `set_gains`
    passes them on and `reset` resets both. Subclasses make their own buffers before
    calling this `__init__` (which resets)."""

    def __init__(self, inner: Controller) -> None:
        self.inner = inner
        self.name = inner.name
        self.term_names = inner.term_names
        self.switching_law = inner.switching_law
        super().__init__(inner.gains, inner.dt, inner.current_limit_a)

    def set_gains(self, gains: Any) -> None:
        super().set_gains(gains)
        self.inner.set_gains(gains)

    def reset(self) -> None:
        super().reset()
        self.inner.reset()
