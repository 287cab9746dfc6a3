"""The state observer of a discrete design model, shared by the LQR's "model" and "kalman"
observers and the full-model LQG: each step corrects the predicted state with the measured
outputs, x = x_pred + M (y - C x_pred), and after the effort is known predicts the next,
x_pred = Ad x + Bd u, from the APPLIED (saturated) current. The controller's state vector
is the deviation from the set point in its first entry, x[0] = theta - r.

`StateObserver` works in preallocated buffers (the loop's hot path allocates nothing);
`observer_system` is the same observer with its feedback u = -K x as one linear system of
the measurement, for the analyses.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from backend.control.base import SAMPLE_FIELDS
from backend.control.lti import Path, channel_system

if TYPE_CHECKING:
    import control


def kalman_update_gain(Ad: np.ndarray, G: np.ndarray, C: np.ndarray, RN: np.ndarray) -> np.ndarray:
    """The steady-state Kalman filter's measurement-update gain M (x = x_pred + M (y -
    C x_pred)) of x+ = Ad x + G w, y = C x + v, w and v white with covariances I and RN
    (P as python-control's dlqe finds it, by scipy's Riccati solver)."""
    QN = 0.5 * (G @ G.T + (G @ G.T).T)  # exactly symmetric, as dare insists
    P = scipy.linalg.solve_discrete_are(Ad.T, C.T, QN, RN)
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + RN)


class StateObserver:
    """Observer of (Ad, Bd) measured through C with update gain M. The first step after a
    reset starts from `prime` @ y (default C^T y: the measured states, the others zero)."""

    def __init__(
        self,
        Ad: np.ndarray,
        Bd: np.ndarray,
        C: np.ndarray,
        M: np.ndarray,
        prime: np.ndarray | None = None,
    ) -> None:
        self.Ad = np.ascontiguousarray(Ad)
        self.Bd = np.ascontiguousarray(np.asarray(Bd).reshape(-1))
        self.C = np.ascontiguousarray(C)
        self.M = np.ascontiguousarray(M)
        self.prime = np.ascontiguousarray(self.C.T if prime is None else prime)
        n, m = self.Ad.shape[0], self.C.shape[0]
        self.y = np.zeros(m)
        """The measurement of this step, filled by the controller before `correct`."""
        self._innovation = np.zeros(m)
        self._predicted = np.zeros(n)
        self._input_step = np.zeros(n)
        self.primed = False

    @property
    def predicted(self) -> np.ndarray:
        """The state predicted for this step (valid once primed; read-only use)."""
        return self._predicted

    def reset(self) -> None:
        self.primed = False

    def correct(self, x: np.ndarray, reference: float) -> None:
        """x = x_pred + M (y - C x_pred), then x[0] made theta - r."""
        predicted = self._predicted
        if not self.primed:
            np.dot(self.prime, self.y, out=predicted)
            self.primed = True
        innovation = self._innovation
        np.dot(self.C, predicted, out=innovation)
        np.subtract(self.y, innovation, out=innovation)
        np.dot(self.M, innovation, out=x)
        x += predicted
        x[0] -= reference

    def predict(self, x: np.ndarray, reference: float, u: float) -> None:
        """x_pred = Ad x + Bd u of the absolute state (x[0] + r); x is left absolute."""
        x[0] += reference
        np.dot(self.Ad, x, out=self._predicted)
        np.multiply(self.Bd, u, out=self._input_step)
        self._predicted += self._input_step


def observer_system(
    observer: StateObserver,
    K: np.ndarray,
    dt: float,
    pre: control.StateSpace,
    integrator_paths: list[Path],
) -> control.StateSpace:
    """Observer + feedback u = -K x (+ I) as one system of the five sample channels:
    `pre` maps them to (r, y) (filters of the measurement, identity where none), and the
    conditional integral I of `integrator_paths` (as running inside its window), when
    there is one, enters the effort and, through it, the observer's prediction."""
    import control

    Ad, Bd, C, M = observer.Ad, observer.Bd.reshape(-1, 1), observer.C, observer.M
    K = np.asarray(K).reshape(1, -1)
    n = Ad.shape[0]
    closed = Ad - Bd @ K
    update = np.eye(n) - M @ C
    e1 = np.eye(n)[:, :1]  # X1 = theta - r
    A = closed @ update
    B = np.hstack([Bd @ K @ e1, closed @ M])
    Cs = -K @ update
    D = np.hstack([K @ e1, -K @ M])
    if integrator_paths:
        B, D = np.hstack([B, Bd]), np.hstack([D, [[1.0]]])
        k = len(SAMPLE_FIELDS)
        integral = channel_system(dt, np.zeros(k), integrator_paths)
        split = control.ss([], [], [], np.vstack([np.eye(k), np.eye(k)]), dt)
        pre = control.append(pre, integral) * split
    return control.ss(A, B, Cs, D, dt) * pre
