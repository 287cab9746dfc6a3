"""Reference trajectories: step, square wave and sine, in radians at the loop's tick times."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

ReferenceKind = Literal["step", "square", "sine"]


@dataclass(frozen=True)
class Reference:
    """r(t) = amplitude for a step; +-amplitude/2 about amplitude/2 for a square wave
    (0 -> amplitude -> 0 …, as Algorithm I's square wave); amplitude sin(2 pi t / period)."""

    kind: ReferenceKind = "step"
    amplitude_deg: float = 100.0
    period_s: float | None = None

    def __post_init__(self) -> None:
        if self.kind not in ("step", "square", "sine"):
            raise ValueError(f"reference kind must be step, square or sine, got {self.kind!r}")
        if not math.isfinite(self.amplitude_deg):
            raise ValueError(f"reference amplitude_deg must be finite, got {self.amplitude_deg!r}")
        if self.kind != "step" and not (
            self.period_s is not None and 0.0 < self.period_s < math.inf
        ):
            raise ValueError(f"a {self.kind} reference needs a positive period_s")

    @property
    def amplitude_rad(self) -> float:
        return math.radians(self.amplitude_deg)

    def value(self, t: float) -> float:
        """r at time t [s] after the start of the run, in rad."""
        a = self.amplitude_rad
        if self.kind == "step":
            return a
        phase = (t / self.period_s) % 1.0
        if self.kind == "square":
            return a if phase < 0.5 else 0.0
        return a * math.sin(2.0 * math.pi * phase)

    def samples(self, t: np.ndarray) -> np.ndarray:
        """r at every time of the array t, in rad."""
        return np.array([self.value(float(tk)) for tk in t])
