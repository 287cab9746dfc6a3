"""The identified linear part G_L (Eq 2-1, 2-24) as one state-space plant.

One input, the drive current u_d [A] reaching the arm, and three outputs: shaft angle
[rad] (G_R), base strain [V] (G_2) and second strain [V] (G_3). The realisation is
block diagonal, in physical coordinates, so that the nonlinear parts can act on it:

    x[0:3]  rigid body  (theta, omega, alpha): theta' = omega, omega' = alpha,
            alpha' = -a3 omega - a2 alpha + b1 u_d          (G_R = G_1 / s, Eq 2-2)
    then two states (s_i, s_i') per strain mode, base modes first, then second-gauge modes:
            s_i'' = -w_i^2 s_i - 2 z_i w_i s_i' + A_i w_i^2 u_d   (Eq 2-10)

C has rows (angle, speed, base strain, second strain).
"""

from __future__ import annotations

from dataclasses import dataclass

import control
import numpy as np

from hardware.params import PayloadModel

THETA, OMEGA, ALPHA = 0, 1, 2
"""Indices of the rigid-body states."""

RIGID_STATES = 3


@dataclass(frozen=True)
class LinearPlant:
    """Continuous state space (A, B, C, D) of G_L and the index ranges of its parts."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    base_slice: slice
    second_slice: slice

    @property
    def n_states(self) -> int:
        return self.A.shape[0]

    def sys(self) -> control.StateSpace:
        """The plant as a python-control system (for analysis and cross-checks)."""
        return control.ss(
            self.A,
            self.B,
            self.C,
            self.D,
            inputs=["u"],
            outputs=["angle", "speed", "base_strain", "second_strain"],
        )


def linear_plant(model: PayloadModel) -> LinearPlant:
    """Assemble G_R, G_2 and G_3 of one payload model into one state-space plant."""
    modes = model.base_modes + model.second_modes
    n = RIGID_STATES + 2 * len(modes)
    A = np.zeros((n, n))
    B = np.zeros((n, 1))
    C = np.zeros((4, n))
    r = model.rigid
    A[THETA, OMEGA] = 1.0
    A[OMEGA, ALPHA] = 1.0
    A[ALPHA, OMEGA] = -r.a3
    A[ALPHA, ALPHA] = -r.a2
    B[ALPHA, 0] = r.b1
    C[0, THETA] = 1.0
    C[1, OMEGA] = 1.0
    n_base = len(model.base_modes)
    for i, m in enumerate(modes):
        k = RIGID_STATES + 2 * i
        w = m.omega
        A[k, k + 1] = 1.0
        A[k + 1, k] = -(w**2)
        A[k + 1, k + 1] = -2.0 * m.damping * w
        B[k + 1, 0] = m.gain * w**2
        C[2 if i < n_base else 3, k] = 1.0
    base = slice(RIGID_STATES, RIGID_STATES + 2 * n_base)
    second = slice(base.stop, n)
    return LinearPlant(A, B, C, np.zeros((4, 1)), base, second)


def zoh(A: np.ndarray, B: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (Ad, Bd) at period dt (python-control c2d)."""
    if not dt > 0.0:
        raise ValueError(f"period must be positive, got {dt!r}")
    n = A.shape[0]
    sysd = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1]))), dt, "zoh")
    return np.ascontiguousarray(sysd.A), np.ascontiguousarray(sysd.B)
