"""The conditional integral of Sec 3.1, shared by PID/PIDP and the LQR.

The integrator of ki e (e = r - theta) runs only while |e| < e_window_rad, where the
effort without it may be too small to break the Coulomb friction; outside the window it
is frozen, or reset if `reset_outside`. Anti-windup: it also stops while the effort is
saturated in the direction the error would push it.
"""

from __future__ import annotations

from backend.control.lti import Path, error_row


def check_window(e_window_rad: float) -> None:
    """ValueError naming e_window_rad unless it is >= 0."""
    if not e_window_rad >= 0.0:
        raise ValueError(f"gain e_window_rad must be >= 0, got {e_window_rad!r}")


class ConditionalIntegral:
    """The integral I [A] of a controller with period `dt` [s]."""

    __slots__ = ("dt", "value")

    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.value = 0.0

    def reset(self) -> None:
        self.value = 0.0

    def update(
        self,
        e: float,
        ki: float,
        e_window_rad: float,
        reset_outside: bool,
        others: float,
        limit_a: float,
    ) -> float:
        """I after this step's error `e`; `others` is the rest of the unsaturated effort,
        `limit_a` the current limit it saturates at."""
        if -e_window_rad < e < e_window_rad:
            candidate = self.value + ki * e * self.dt
            u = others + candidate
            if -limit_a <= u <= limit_a or u * e < 0.0:
                self.value = candidate
        elif reset_outside:
            self.value = 0.0
        return self.value


def integrator_paths(ki: float, e_window_rad: float, dt: float) -> list[Path]:
    """The integrator, as active inside its window, as a path from the error (none when
    ki or the window is zero): I(k) = I(k-1) + ki dt e(k)."""
    import control

    if ki == 0.0 or e_window_rad == 0.0:
        return []
    k = ki * dt
    integrator = control.ss([[1.0]], [[k]], [[1.0]], [[k]], dt)
    return [(error_row(), integrator, [1.0])]
