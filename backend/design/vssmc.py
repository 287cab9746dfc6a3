"""Design check of the sliding-mode controller (Sec 4.2): surface stability and reaching.

On the surface S = 0 the error obeys c3 x1'' + c2 x1' + c1 x1 = 0, stable iff both roots
of c3 s^2 + c2 s + c1 lie in the left half plane (Eq 4-6: -13.496, -5.1223). Reaching:
S dS/dt < 0 off the surface, with dS/dt = c1 x2 + c2 x3 + c3 (-a3 x2 - a2 x3 + b1 u) on the
rigid body G_R (constant reference), u the switching law of Eq 4-7, checked on a grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from backend.control.vssmc import VSSMCGains
from hardware.params import RigidBody, payload_model


@dataclass(frozen=True)
class SlidingCheck:
    surface_eigenvalues: np.ndarray
    surface_stable: bool
    worst_s_sdot: float
    """Largest S dS/dt over the grid points off the surface (< 0 means reaching holds)."""
    reaching: bool
    grid_points: int


def check_sliding_design(
    gains: VSSMCGains | None = None,
    rigid: RigidBody | None = None,
    angle_rad: float = 2.0,
    speed_rad_s: float = 5.0,
    acceleration_rad_s2: float = 50.0,
    points: int = 21,
) -> SlidingCheck:
    """Eigenvalues of the surface and S dS/dt over a box of (theta - r, omega, alpha)."""
    gains = VSSMCGains() if gains is None else gains
    rigid = payload_model(0).rigid if rigid is None else rigid
    c1, c2, c3 = gains.c
    eig = np.roots([c3, c2, c1])
    x1, x2, x3 = np.meshgrid(
        np.linspace(-angle_rad, angle_rad, points),
        np.linspace(-speed_rad_s, speed_rad_s, points),
        np.linspace(-acceleration_rad_s2, acceleration_rad_s2, points),
        indexing="ij",
    )
    s = gains.surface(x1, x2, x3)
    u = sum(gains.terms(x1, x2, x3, np.sign(s)))
    s_dot = c1 * x2 + c2 * x3 + c3 * (-rigid.a3 * x2 - rigid.a2 * x3 + rigid.b1 * u)
    off = np.abs(s) > 1e-12
    worst = float(np.max((s * s_dot)[off]))
    return SlidingCheck(eig, bool(np.all(eig.real < 0.0)), worst, worst < 0.0, int(off.sum()))
