"""An input shaper on the reference, in front of any controller.

`Shaped` passes the reference channel of each sample through the shaper's taps (an FIR
filter on the sample grid, backend.design.shaping) before `inner` sees it; the measured
channels go through untouched. The history of references is a preallocated ring: a step
allocates nothing.

After a reset the first step fills the ring with that step's measured ANGLE, as if the
reference had been where the arm is: a controller built (or rebuilt: a shaper switched on)
while the arm holds at r0 != 0 sees r0 throughout, not a shaped ramp from 0, and a step
whose first sample already asks for the new angle (a run's step reference, `flexlab
simulate`) is still shaped from where the arm starts. (Filling with the first reference
instead would leave such a step unshaped: the ring would hold its final value.)
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numba
import numpy as np

from backend.control.base import ANGLE, REFERENCE, SAMPLE_FIELDS, Controller, Wrapper
from backend.design.shaping import Shaper

if TYPE_CHECKING:
    import control


@numba.njit("float64(float64[:], float64[:], int64)", cache=True)
def fir(history: np.ndarray, taps: np.ndarray, newest: int) -> float:
    """sum_i taps[i] history[newest - i] over the ring `history` (len(taps) long).
    Compiled: 0.5 us a call for the 111 taps of the 380 g ZVD against 26 us in Python; the
    whole wrapper adds 3.3 us to a PD step (2.7 -> 5.9 us, measured)."""
    n = taps.shape[0]
    acc = 0.0
    j = newest
    for i in range(n):
        acc += taps[i] * history[j]
        j = j - 1 if j > 0 else n - 1
    return acc


class Shaped(Wrapper):
    """`inner` fed with the reference shaped by `shaper` (its taps on `inner`'s grid); the
    gains, terms and term names are `inner`'s (`set_gains` passes them on). `kind` and
    `payload_g` say which shaper it is, for the run records and reports."""

    def __init__(
        self,
        inner: Controller,
        shaper: Shaper,
        kind: str | None = None,
        payload_g: int | None = None,
    ) -> None:
        if not np.isclose(shaper.dt, inner.dt, rtol=1e-9):
            raise ValueError(
                f"the shaper's grid ({shaper.dt} s) differs from the controller's ({inner.dt} s)"
            )
        self.shaper = shaper
        self.kind = kind
        self.payload_g = payload_g
        self._taps = np.ascontiguousarray(shaper.taps(), dtype=np.float64)
        self._history = np.zeros(len(self._taps))
        self._shaped = np.zeros(len(SAMPLE_FIELDS))
        super().__init__(inner)

    def reset(self) -> None:
        super().reset()
        self._history[:] = 0.0
        self._newest = 0
        self._fresh = True

    def _step(self, sample: np.ndarray) -> float:
        history = self._history
        r = sample[REFERENCE]
        if self._fresh:
            history[:] = sample[ANGLE]
            self._fresh = False
        newest = self._newest + 1
        if newest == history.shape[0]:
            newest = 0
        self._newest = newest
        history[newest] = r
        shaped = self._shaped
        shaped[:] = sample
        shaped[REFERENCE] = fir(history, self._taps, newest)
        u = self.inner._step(shaped)  # clamped by our step; the shaped reference within
        self.terms[:] = self.inner.terms
        return u

    def linear_system(self) -> control.StateSpace:
        """The FIR on the reference channel (identity on the others) in series with
        `inner`'s system, discrete at the same dt. The FIR's states are a delay line (its
        poles at z = 0): the closed loop's poles are `inner`'s."""
        import control

        taps = self._taps
        n = len(taps) - 1
        n_in = len(SAMPLE_FIELDS)
        A = np.eye(n, k=-1)  # x[k+1] = (r[k], x[k][0], ..., x[k][n-2]): x_i = r[k-1-i]
        B = np.zeros((n, n_in))
        C = np.zeros((n_in, n))
        D = np.eye(n_in)
        if n > 0:
            B[0, REFERENCE] = 1.0
            C[REFERENCE, :] = taps[1:]
        D[REFERENCE, REFERENCE] = taps[0]
        fir_sys = control.ss(A, B, C, D, self.dt)
        return control.series(fir_sys, self.inner.linear_system())
