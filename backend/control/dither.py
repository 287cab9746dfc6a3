"""Dither (Sec 3.1): an additive sine on the effort of any controller, 0.35 A at 11 Hz.

The frequency lies between the beam's first and second modes (8.5 and 22 Hz), where the
dither excites the strain least. Time is the tick count times dt, so runs are repeatable.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import Controller

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class DitherGains:
    amplitude_a: float = 0.35
    frequency_hz: float = 11.0

    def __post_init__(self) -> None:
        if not self.amplitude_a >= 0.0:
            raise ValueError(f"gain dither_a must be >= 0, got {self.amplitude_a!r}")
        if not self.frequency_hz > 0.0:
            raise ValueError(f"gain dither_hz must be positive, got {self.frequency_hz!r}")


class Dithered(Controller):
    """`inner`'s effort plus amplitude sin(2 pi f k dt), saturated; `gains` are the
    dither's, `inner.set_gains` changes the controller's."""

    def __init__(self, inner: Controller, gains: DitherGains | None = None) -> None:
        self.inner = inner
        self.name = inner.name
        self.term_names = (*inner.term_names, "dither")
        super().__init__(DitherGains() if gains is None else gains, inner.dt, inner.current_limit_a)

    def reset(self) -> None:
        super().reset()
        self.inner.reset()
        self._tick = 0

    def _step(self, sample: np.ndarray) -> float:
        g = self._gains
        u = self.inner._step(sample)  # already clamped by our step
        dither = g.amplitude_a * math.sin(2.0 * math.pi * g.frequency_hz * self._tick * self.dt)
        self._tick += 1
        terms = self.terms
        terms[:-1] = self.inner.terms
        terms[-1] = dither
        return self.saturate(u + dither)

    def linear_system(self) -> control.StateSpace:
        """The inner controller's: the dither is an exogenous input, not feedback."""
        return self.inner.linear_system()
