"""Variable-structure sliding-mode control of the rigid body, Sec 4.2.

Surface S = c1 x1 + c2 x2 + c3 x3 over x = (theta - r, omega, alpha) (Eq 4-6); effort
u = sum_i K_i x_i with K_i = k_pos[i] where S x_i > 0, else k_neg[i] (Eq 4-7). Written as
K_i x_i = m_i x_i + d_i |x_i| sgn(S), m = (k_pos + k_neg)/2, d = (k_pos - k_neg)/2, so a
boundary layer of width phi replaces sgn(S) by sat(S / phi). (At S = 0 exactly this gives
m_i x_i where Eq 4-7 gives k_neg x_i: a set of measure zero.) alpha is the backward
difference of the measured speed. The thesis's gains need far more than the 5 A motor
limit (Figure 4-8), so the effort saturates on the rig.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SPEED, Controller
from backend.control.filters import BackwardDifference
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S


@dataclass(frozen=True)
class VSSMCGains:
    """Eq 4-6 surface, Eq 4-7 switching gains, boundary-layer width in units of S."""

    c: tuple[float, float, float] = (1.0508, 0.2830, 0.0152)
    k_pos: tuple[float, float, float] = (-0.0951, -14.0131, -9.7031)
    k_neg: tuple[float, float, float] = (0.0987, 1.4196, 7.0533)
    boundary_layer: float = 0.0

    def __post_init__(self) -> None:
        for name in ("c", "k_pos", "k_neg"):
            value = getattr(self, name)
            if len(value) != 3 or not all(math.isfinite(v) for v in value):
                raise ValueError(f"gain {name} must be three finite numbers, got {value!r}")
        if not self.boundary_layer >= 0.0:
            raise ValueError(f"gain boundary_layer must be >= 0, got {self.boundary_layer!r}")

    def surface(self, x1, x2, x3):
        """S for floats or arrays."""
        c1, c2, c3 = self.c
        return c1 * x1 + c2 * x2 + c3 * x3

    def switch(self, s):
        """sgn(S), or sat(S / phi) inside the boundary layer; floats or arrays."""
        if self.boundary_layer > 0.0:
            return np.clip(s / self.boundary_layer, -1.0, 1.0)
        return np.sign(s)

    def terms(self, x1, x2, x3, switch) -> tuple:
        """(K_1 x1, K_2 x2, K_3 x3) of Eq 4-7 given sgn(S) or its boundary-layer
        replacement; floats or arrays."""
        return tuple(
            0.5 * ((p + n) * x + (p - n) * abs(x) * switch)
            for p, n, x in zip(self.k_pos, self.k_neg, (x1, x2, x3), strict=True)
        )


class VSSMC(Controller):
    """Sliding-mode rigid-body controller; terms: S and the three K_i x_i."""

    name = "vssmc"
    term_names = ("surface", "angle", "speed", "acceleration")
    switching_law = True

    def __init__(
        self,
        gains: VSSMCGains | None = None,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
    ) -> None:
        self._acceleration = BackwardDifference(dt)
        super().__init__(VSSMCGains() if gains is None else gains, dt, current_limit_a)

    def reset(self) -> None:
        super().reset()
        self._acceleration.reset()

    def _step(self, sample: np.ndarray) -> float:
        g = self._gains
        x1 = sample[ANGLE] - sample[REFERENCE]
        x2 = sample[SPEED]
        x3 = self._acceleration.step(x2)
        s = g.surface(x1, x2, x3)
        k1, k2, k3 = g.terms(x1, x2, x3, float(g.switch(s)))
        terms = self.terms
        terms[0], terms[1], terms[2], terms[3] = s, k1, k2, k3
        return self.saturate(k1 + k2 + k3)
