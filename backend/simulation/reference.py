"""Reference trajectories: step, square wave and sine, in radians at the loop's tick times."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

ReferenceKind = Literal["step", "square", "sine"]

LIMIT_ROOM_DEG = 5.0
"""A reference keeps this far inside the soft limits: a controller's overshoot, and the
controlled stop before a limit, need the room."""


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

    def extremes_deg(self) -> tuple[float, float]:
        """The lowest and highest value r takes [deg]."""
        a = self.amplitude_deg
        if self.kind == "sine":
            return -abs(a), abs(a)
        if self.kind == "square":
            return min(a, 0.0), max(a, 0.0)
        return a, a

    def limit_refusal(self, limits_rad: tuple[float, float] | None) -> str | None:
        """Why the soft limits refuse this reference (None: they do not)."""
        what = "target" if self.kind == "step" else f"the {self.kind} reference's extreme"
        return limit_refusal(what, *self.extremes_deg(), limits_rad)

    def samples(self, t: np.ndarray) -> np.ndarray:
        """r at every time of the array t, in rad."""
        return np.array([self.value(float(tk)) for tk in t])


def limit_refusal(
    what: str, low_deg: float, high_deg: float, limits_rad: tuple[float, float] | None
) -> str | None:
    """Why references spanning `low_deg`..`high_deg` are refused: a value beyond a soft
    limit or within LIMIT_ROOM_DEG of it (None: all keep the room, or there are no limits)."""
    if limits_rad is None:
        return None
    for value, limit, side in ((high_deg, limits_rad[1], 1.0), (low_deg, limits_rad[0], -1.0)):
        limit_deg = math.degrees(limit)
        room = side * (limit_deg - value)
        if room < LIMIT_ROOM_DEG:
            where = "beyond" if room < 0.0 else f"within {LIMIT_ROOM_DEG:g} deg of"
            return f"{what} {value:.1f} deg is {where} the soft limit {limit_deg:+.0f} deg"
    return None
