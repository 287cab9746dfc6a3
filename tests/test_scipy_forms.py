"""The loop's designs computed without python-control or scipy.signal (so the worker never
imports them) equal theirs: zoh as c2d, dlqr, the Kalman gain as dlqe (bit for bit: the same
scipy calls), the Butterworth low- and high-pass as butter (closed form, to rounding)."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import signal

from backend.control.filters import butterworth2
from backend.control.lqr import dlqr, state_model
from backend.control.observer import kalman_update_gain
from hardware.linear import linear_plant, zoh
from hardware.params import PAYLOADS, payload_model

DTS = (0.001, 0.003, 0.01)


def systems(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """The thesis models (plant and LQR design model per payload) and random (A, B)."""
    rng = np.random.default_rng(seed)
    found = []
    for g in PAYLOADS:
        plant = linear_plant(payload_model(g))
        found += [(plant.A, plant.B), state_model(payload_model(g))]
    for _ in range(20):
        n, m = int(rng.integers(1, 10)), int(rng.integers(1, 3))
        found.append((10.0 * rng.normal(size=(n, n)), rng.normal(size=(n, m))))
    return found


@pytest.mark.parametrize("dt", DTS)
def test_zoh_is_c2d(dt: float) -> None:
    for A, B in systems(1):
        n = A.shape[0]
        sysd = control.c2d(control.ss(A, B, np.eye(n), np.zeros((n, B.shape[1]))), dt, "zoh")
        Ad, Bd = zoh(A, B, dt)
        assert np.array_equal(Ad, sysd.A) and np.array_equal(Bd, sysd.B)


@pytest.mark.parametrize("dt", DTS)
def test_dlqr_and_kalman_gain_are_python_controls(dt: float) -> None:
    rng = np.random.default_rng(2)
    for A, B in systems(2):
        Ad, Bd = zoh(A, B, dt)
        n = len(Ad)
        Q = np.diag(rng.uniform(0.1, 10.0, n))
        R = np.diag(rng.uniform(0.1, 10.0, Bd.shape[1]))
        K, poles = dlqr(Ad, Bd, Q, R)
        K_ref, _, poles_ref = control.dlqr(Ad, Bd, Q, R)
        assert np.array_equal(K, K_ref) and np.array_equal(poles, poles_ref)
        C = np.eye(n)[: max(1, n // 2)]
        RN = np.diag(rng.uniform(1e-4, 1e-2, len(C)))
        QN = 0.5 * (Bd @ Bd.T + (Bd @ Bd.T).T)
        _, P, _ = control.dlqe(Ad, np.eye(n), C, QN, RN)
        M_ref = P @ C.T @ np.linalg.inv(C @ P @ C.T + RN)
        assert np.array_equal(kalman_update_gain(Ad, Bd, C, RN), M_ref)


@settings(max_examples=200, deadline=None)
@given(
    st.floats(0.01, 0.45),  # the cut-off as a fraction of the sampling rate (below Nyquist)
    st.sampled_from(DTS),
    st.booleans(),
)
def test_the_butterworth_filters_are_scipys(fraction: float, dt: float, high_pass: bool) -> None:
    """The twin's low-pass and the chatter watch's high-pass."""
    hz = fraction / dt
    b, a = signal.butter(2, hz, btype="highpass" if high_pass else "lowpass", fs=1.0 / dt)
    np.testing.assert_allclose(
        butterworth2(hz, dt, high_pass), (b[0], b[1], b[2], a[1], a[2]), rtol=1e-12, atol=1e-15
    )
