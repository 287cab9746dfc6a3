"""Full-model LQG controller: state feedback from a Kalman estimate of all of G_L.

The design is `backend.design.lqg.design_lqg` on the `model` given (a thesis payload model
or an identified `PayloadModel`; 0 g by default): 13 states (G_R's theta, omega, alpha and
the state pairs of the three base and two second-gauge modes). Each step:

- the estimate is corrected by the four measurements as the A/D delivers them (angle,
  speed, base strain, second strain: no pre-filter, no low-pass), x = x_pred + L (y - C x_pred);
  a strain at the A/D's end code is clipped and carries no information: it reads its
  prediction (no correction from that gauge this tick; a heavy payload's first 5 A clips
  the second gauge: 380 g's first mode is -2.07 V/A),
- u = -K (x - r e1) + I, I the conditional integral of Sec 3.1 for the Coulomb friction
  (`backend.control.integral`, as the LQR's: ki (r - theta) integrated only while
  |r - theta| < e_window_rad and not saturated),
- the next state is predicted from the APPLIED (saturated) current, x_pred = Ad x + Bd u
  (`backend.control.observer.StateObserver`, the LQR's model observer).

The first step after a reset starts the estimate from the measured angle and speed at rest
in the beam's modes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import ANGLE, BASE_STRAIN, REFERENCE, SECOND_STRAIN, SPEED, Controller
from backend.control.integral import ConditionalIntegral, check_window, integrator_paths
from backend.control.observer import StateObserver, observer_system
from backend.design.lqg import LQGDesign, LQGWeights, check_weight, design_lqg
from hardware.linear import OMEGA, RIGID_STATES, THETA
from hardware.params import MOTOR_CURRENT_LIMIT_A, SAMPLE_PERIOD_S, PayloadModel, payload_model
from hardware.sensors import ADC_LSB_V, ADC_RANGE_V

if TYPE_CHECKING:
    import control

ADC_LIMIT_V = ADC_RANGE_V - 1.5 * ADC_LSB_V
"""A strain reading at or beyond this [V] is the A/D's end code (9.995 / -10 V): clipped."""

RECOMMENDED_KI = 4.0
"""ki [A/(rad s)] of the default LQG: removes the friction's final error (README)."""


@dataclass(frozen=True)
class LQGGains:
    """The design weights (`LQGWeights`: q_angle, q_speed, q_strain, r, kalman_input_a) and
    the conditional integral of ki [A/(rad s)] inside e_window_rad [rad] (ki 0: none)."""

    q_angle: float = LQGWeights.q_angle
    q_speed: float = LQGWeights.q_speed
    q_strain: float = LQGWeights.q_strain
    r: float = LQGWeights.r
    kalman_input_a: float = LQGWeights.kalman_input_a
    ki: float = RECOMMENDED_KI
    e_window_rad: float = 0.1

    def __post_init__(self) -> None:
        self.weights  # noqa: B018 - ValueError naming a bad weight
        check_weight("ki", self.ki)
        check_window(self.e_window_rad)

    @property
    def weights(self) -> LQGWeights:
        return LQGWeights(**{f.name: getattr(self, f.name) for f in fields(LQGWeights)})


WEIGHT_KEYS = tuple(f.name for f in fields(LQGWeights))
"""The gains that are the design's weights: changing one designs anew."""


@lru_cache(maxsize=32)
def cached_design(model: PayloadModel, weights: LQGWeights, dt: float) -> LQGDesign:
    """`design_lqg`, once per (model, weights, dt): a retune built off the loop (the worker's
    command preparer) is found here when the loop applies it (do not modify the result)."""
    return design_lqg(model, weights, dt)


class LQG(Controller):
    """u = -K (x - r e1) + I on the Kalman estimate x of the full model (module docstring)."""

    name = "lqg"
    term_names = ("rigid", "base_modes", "second_modes", "i")
    """The effort of the rigid-body states, of the base and second-gauge mode states, and
    the integral."""

    def __init__(
        self,
        gains: LQGGains = LQGGains(),
        model: PayloadModel | None = None,
        dt: float = SAMPLE_PERIOD_S,
        current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
    ) -> None:
        self.model = payload_model(0) if model is None else model
        design = self.design = cached_design(self.model, gains.weights, dt)
        n = design.n_states
        prime = np.zeros((n, design.C.shape[0]))
        prime[THETA, ANGLE - 1] = prime[OMEGA, SPEED - 1] = 1.0  # the modes at rest
        self._observer = StateObserver(design.Ad, design.Bd, design.C, design.L, prime)
        self._C_rows = tuple(np.ascontiguousarray(row) for row in design.C)
        self._x = np.zeros(n)
        products = self._products = np.zeros(n)
        n_base = RIGID_STATES + 2 * len(self.model.base_modes)
        self._parts = (products[:RIGID_STATES], products[RIGID_STATES:n_base], products[n_base:])
        self._integral = ConditionalIntegral(dt)
        super().__init__(gains, dt, current_limit_a)

    def set_gains(self, gains: LQGGains) -> None:
        """New weights take their design (the same model: the observer keeps its state)."""
        if not isinstance(gains, LQGGains):
            raise ValueError(f"lqg gains must be LQGGains, got {type(gains).__name__}")
        if gains.weights != self.design.weights:
            design = cached_design(self.model, gains.weights, self.dt)
            self.design, self._observer.M = design, design.L
        self._K = self.design.K
        super().set_gains(gains)

    def reset(self) -> None:
        super().reset()
        self._x[:] = 0.0
        self._observer.reset()
        self._integral.reset()

    def _step(self, sample: np.ndarray) -> float:
        observer, x = self._observer, self._x
        y = observer.y
        y[0], y[1], y[2], y[3] = (
            sample[ANGLE],
            sample[SPEED],
            sample[BASE_STRAIN],
            sample[SECOND_STRAIN],
        )
        # A strain at the A/D's limit is clipped: it reads its prediction (no correction).
        for k in (2, 3):
            if not -ADC_LIMIT_V < y[k] < ADC_LIMIT_V:
                y[k] = self._C_rows[k] @ observer.predicted
        observer.correct(x, sample[REFERENCE])
        np.multiply(self._K, x, out=self._products)
        terms = self.terms
        rigid, base, second = self._parts
        terms[0] = -rigid.sum()
        terms[1] = -base.sum()
        terms[2] = -second.sum()
        feedback = terms[0] + terms[1] + terms[2]
        g = self._gains
        e = sample[REFERENCE] - sample[ANGLE]
        i = self._integral.update(e, g.ki, g.e_window_rad, False, feedback, self.current_limit_a)
        terms[3] = i
        u = self.saturate(feedback + i if i else feedback)
        observer.predict(x, sample[REFERENCE], u)
        return u

    def linear_system(self) -> control.StateSpace:
        """Observer + feedback + the integral (as running inside its window) of the five
        sample channels; the measurements enter unfiltered."""
        import control

        dt = self.dt
        pre = control.ss([], [], [], np.eye(5), dt)
        g = self._gains
        paths = integrator_paths(g.ki, g.e_window_rad, dt)
        return observer_system(self._observer, self._K, dt, pre, paths)
