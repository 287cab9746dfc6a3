"""Assembling a controller's linear form: effort = sum of paths from the sample channels."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import ANGLE, REFERENCE, SAMPLE_FIELDS, SPEED

if TYPE_CHECKING:
    import control

Path = tuple[np.ndarray, "control.StateSpace", Sequence[float]]
"""(input row over the sample channels, a one-input system driven by row . sample,
weights of its outputs)."""


def channel(index: int) -> np.ndarray:
    """The input row that selects one sample channel."""
    row = np.zeros(len(SAMPLE_FIELDS))
    row[index] = 1.0
    return row


def error_row() -> np.ndarray:
    """The input row of the tracking error r - theta."""
    return channel(REFERENCE) - channel(ANGLE)


def rigid_row(kp: float, kd: float) -> np.ndarray:
    """The static part kp (r - theta) - kd omega as a row over the sample channels."""
    return kp * error_row() - kd * channel(SPEED)


def channel_system(dt: float, static: np.ndarray, paths: Sequence[Path] = ()) -> control.StateSpace:
    """u = static . sample + sum over paths of weights . H(row . sample), one state
    block per path; inputs named by `SAMPLE_FIELDS`, output `effort`."""
    import control

    n = sum(sys.nstates for _, sys, _ in paths)
    A = np.zeros((n, n))
    B = np.zeros((n, len(SAMPLE_FIELDS)))
    C = np.zeros((1, n))
    D = np.array(static, dtype=float).reshape(1, -1)
    i = 0
    for row, sys, weights in paths:
        k = sys.nstates
        w = np.asarray(weights, dtype=float).reshape(1, -1)
        A[i : i + k, i : i + k] = sys.A
        B[i : i + k] = sys.B[:, :1] @ row.reshape(1, -1)
        C[:, i : i + k] = w @ sys.C
        D += (w @ sys.D) * row
        i += k
    return control.ss(A, B, C, D, dt, inputs=list(SAMPLE_FIELDS), outputs=["effort"])
