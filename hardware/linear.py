"""The identified linear part G_L (Eq 2-1, 2-24) as one state-space plant.

One input, the drive current u_d [A] reaching the arm, and three outputs: shaft angle
[rad] (G_R), base strain [V] (G_2) and second strain [V] (G_3). The realisation is
block diagonal, in physical coordinates, so that the nonlinear parts can act on it:

    x[0:3]  rigid body  (theta, omega, alpha): theta' = omega, omega' = alpha,
            alpha' = -a3 omega - a2 alpha + b1 u_d          (G_R = G_1 / s, Eq 2-2)
    then two states (s_i, s_i') per strain mode, base modes first, then second-gauge modes:
            s_i'' = -w_i^2 s_i - 2 z_i w_i s_i' + A_i w_i^2 u_d   (Eq 2-10)

C has rows (angle, speed, base strain, second strain).

Why each gauge keeps its own modes, though the beam has one first mode that both
gauges see (the 8.5 Hz mode is here twice at 0 g). Tables 2-2 and 2-3 were fitted per gauge
and disagree beyond what one mode can carry: first mode 8.5 vs 8.0 Hz at 75 g, 8.0 vs 7.5 Hz
at 380 g; second-mode damping 0.026 vs 0.201 at 75 g, 0.023 vs 0.207 at 150 g. The best
shared realisation (one frequency and damping per mode pair, the gains of each gauge by
least squares, the base's 46 Hz mode its own; 0.5-50 Hz, the identification's fit %
against each table's own G_2 / G_3) fits 92.7 / 91.7 % (base / second) at 0 g, and
77.5 / 74.6, 80.0 / 76.8 and 87.6 / 86.7 % at 75, 150 and 380 g: below the 90 % an
identification must reach. It would change the analyses little at 0 g (LQR model observer
gain margin 1.66 -> 1.78; differences 0.294 -> 0.292, still a growing 18 Hz pair; PIDP
1.32 both), so it buys nothing for them and loses the tables. The one artefact of separate
modes: under an LQR (K4 = K5 = 0) the base gauge's copy of the first mode keeps its
open-loop damping (0.062), seen on the base strain only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
import scipy.linalg

from hardware.params import PayloadModel

if TYPE_CHECKING:
    import control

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
        import control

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
    """Exact zero-order-hold discretisation (Ad, Bd) at period dt: expm of the augmented
    matrix [[A, B], [0, 0]] dt, as python-control's c2d (scipy's cont2discrete) computes it."""
    if not dt > 0.0:
        raise ValueError(f"period must be positive, got {dt!r}")
    A, B = np.asarray(A, dtype=float), np.asarray(B, dtype=float)
    n, m = B.shape
    augmented = np.vstack((np.hstack((A, B)), np.zeros((m, n + m))))
    phi = scipy.linalg.expm(dt * augmented)[:n, :]
    return np.ascontiguousarray(phi[:, :n]), np.ascontiguousarray(phi[:, n:])
