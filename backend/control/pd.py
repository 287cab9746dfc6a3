"""PD control of the rigid body, the thesis's convention: D acts on the measured speed."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SPEED, Controller
from backend.control.lti import channel_system, rigid_row

if TYPE_CHECKING:
    import control


@dataclass(frozen=True)
class PDGains:
    """u = kp (r - theta) - kd omega; thesis values 1.3 / 0.62 (Sec 2.2.1), 2.9 / 1.4 (Sec 3.1)."""

    kp: float = 2.9
    kd: float = 1.4


class PD(Controller):
    """u = Kp (r - theta) - Kd omega, saturated."""

    name = "pd"
    term_names = ("p", "d")

    def _step(self, sample: np.ndarray) -> float:
        g = self._gains
        p = g.kp * (sample[REFERENCE] - sample[ANGLE])
        d = -g.kd * sample[SPEED]
        self.terms[0] = p
        self.terms[1] = d
        return self.saturate(p + d)

    def linear_system(self) -> control.StateSpace:
        g = self._gains
        return channel_system(self.dt, rigid_row(g.kp, g.kd))
