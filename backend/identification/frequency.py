"""Frequency response from recorded signals: the bandpass-filter method with RLS (Sec 2.2).

For each excitation frequency, input and output are band-pass filtered alike (zero phase,
so the filter cancels in the ratio), then the phasor of each at that frequency is
estimated by recursive least squares over an analysis window of whole periods:
x_k ~ a cos(w t_k) + b sin(w t_k), phasor a - j b. The response is the ratio of phasors.
A plain single-bin DFT over the same window is the cross-check.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np
from scipy import signal

BAND_RATIO = math.sqrt(2.0)
"""Pass band [f / BAND_RATIO, f * BAND_RATIO] around each excitation frequency."""


@dataclass(frozen=True)
class FrequencyResponse:
    """Output/input at each excitation frequency: `response` (n_outputs, F), complex.

    `dft` is the DFT cross-check; `valid` is False where an output reached its clip level
    (A/D saturation) inside the window; `input_amplitude` is the input phasor's magnitude.
    """

    frequency_hz: np.ndarray
    response: np.ndarray
    dft: np.ndarray
    valid: np.ndarray
    input_amplitude: np.ndarray

    @property
    def omega(self) -> np.ndarray:
        return 2.0 * np.pi * self.frequency_hz


@numba.njit(cache=True)
def _rls_phasor(x, omega, t, forgetting):
    """RLS estimate of (a, b) in x_k = a cos(w t_k) + b sin(w t_k); returns a - j b."""
    a = 0.0
    b = 0.0
    p00 = 1.0e6
    p01 = 0.0
    p11 = 1.0e6
    for k in range(x.shape[0]):
        c = math.cos(omega * t[k])
        s = math.sin(omega * t[k])
        pc0 = p00 * c + p01 * s
        pc1 = p01 * c + p11 * s
        denom = forgetting + c * pc0 + s * pc1
        g0 = pc0 / denom
        g1 = pc1 / denom
        e = x[k] - (a * c + b * s)
        a += g0 * e
        b += g1 * e
        p00 = (p00 - g0 * pc0) / forgetting
        p01 = (p01 - g0 * pc1) / forgetting
        p11 = (p11 - g1 * pc1) / forgetting
    return complex(a, -b)


def rls_phasor(
    x: np.ndarray, frequency_hz: float, t: np.ndarray, forgetting: float = 1.0
) -> complex:
    """Phasor of x at one frequency by RLS (forgetting 1: least squares over the window)."""
    if not 0.0 < forgetting <= 1.0:
        raise ValueError(f"forgetting factor must be in (0, 1], got {forgetting!r}")
    return _rls_phasor(
        np.ascontiguousarray(x, dtype=float), 2.0 * math.pi * frequency_hz, t, forgetting
    )


def dft_phasor(x: np.ndarray, frequency_hz: float, t: np.ndarray) -> complex:
    """Single-bin DFT phasor of x at one frequency (exact over whole periods)."""
    return complex(2.0 / len(x) * np.sum(x * np.exp(-2j * math.pi * frequency_hz * t)))


def bandpass(x: np.ndarray, frequency_hz: float, dt: float, lead_in: int | None) -> np.ndarray:
    """Causal 2nd-order Butterworth band-pass around frequency_hz (last axis).

    The first `lead_in` samples let the filter settle and are dropped. lead_in None: x is
    whole periods of a periodic signal, filtered as such (its mean removed, preceded by
    two copies of itself), so there is no start transient.
    """
    nyquist = 0.5 / dt
    high = min(frequency_hz * BAND_RATIO, 0.95 * nyquist)
    sos = signal.butter(2, [frequency_hz / BAND_RATIO, high], "bandpass", fs=1.0 / dt, output="sos")
    if lead_in is None:
        lead_in = 2 * x.shape[-1]
        centred = x - x.mean(axis=-1, keepdims=True)
        x = np.concatenate([centred, centred, centred], axis=-1)
    return signal.sosfilt(sos, x, axis=-1)[..., lead_in:]


def frequency_response(
    u: np.ndarray,
    ys: np.ndarray,
    frequencies_hz: Sequence[float],
    dt: float,
    windows: Sequence[slice],
    starts: Sequence[int] | None = None,
    clip_levels: Sequence[float] | None = None,
    forgetting: float = 1.0,
) -> FrequencyResponse:
    """Response of each row of `ys` (n_outputs, T) to u (T,) at each frequency.

    Frequency i is estimated over ticks `windows[i]`, which should hold whole periods of
    it. With `starts`, the band-pass runs from tick starts[i] (a stepped sine's segment:
    its settling lets the filter settle too); without, each window is taken as periods
    of a periodic signal (a square wave or multisine in steady state). An output whose
    |value| reaches clip_levels[j] inside a window is marked invalid there.
    """
    u = np.asarray(u, dtype=float)
    ys = np.atleast_2d(np.asarray(ys, dtype=float))
    freqs = np.asarray(frequencies_hz, dtype=float)
    n_out, n = ys.shape[0], len(u)
    if ys.shape[1] != n:
        raise ValueError(f"outputs have {ys.shape[1]} samples, the input {n}")
    if not (np.all(np.isfinite(u)) and np.all(np.isfinite(ys))):
        raise ValueError("signals contain NaN or infinite samples")
    if len(windows) != len(freqs) or (starts is not None and len(starts) != len(freqs)):
        raise ValueError(f"need one window (and start) for each of {len(freqs)} frequencies")
    clip = np.full(n_out, np.inf) if clip_levels is None else np.asarray(clip_levels, float)
    response = np.zeros((n_out, len(freqs)), complex)
    dft = np.zeros_like(response)
    valid = np.ones((n_out, len(freqs)), bool)
    amplitude = np.zeros(len(freqs))
    for i, (f, window) in enumerate(zip(freqs, windows, strict=True)):
        lo, hi, _ = window.indices(n)
        periods = (hi - lo) * dt * f
        if periods < 0.99:
            raise ValueError(
                f"window {lo}:{hi} of a record of {n} samples holds {periods:.2f} periods "
                f"of {f:g} Hz, needs at least one"
            )
        first = lo if starts is None else starts[i]
        if not 0 <= first <= lo:
            raise ValueError(f"start {first} of {f:g} Hz is not before its window {lo}:{hi}")
        t = np.arange(lo, hi) * dt
        lead_in = None if starts is None else lo - first
        part = bandpass(np.vstack([u[first:hi], ys[:, first:hi]]), f, dt, lead_in)
        cu = rls_phasor(part[0], f, t, forgetting)
        du = dft_phasor(u[lo:hi], f, t)
        scale = np.max(np.abs(u[lo:hi]))
        if not abs(cu) > 1e-6 * scale or not abs(du) > 1e-6 * scale:
            raise ValueError(f"the input has no component at {f:g} Hz")
        amplitude[i] = abs(cu)
        for j in range(n_out):
            response[j, i] = rls_phasor(part[1 + j], f, t, forgetting) / cu
            dft[j, i] = dft_phasor(ys[j, lo:hi], f, t) / du
            valid[j, i] = np.max(np.abs(ys[j, lo:hi])) < clip[j]
    return FrequencyResponse(freqs, response, dft, valid, amplitude)


MIN_UNCLIPPED_SHARE = 0.5
"""`unclipped_response` needs at least this share of a window's samples within range."""


def unclipped_response(
    u: np.ndarray, y: np.ndarray, frequencies_hz: np.ndarray, dt: float, window: slice, clip: float
) -> np.ndarray | None:
    """One output's response at every line of a periodic multi-frequency input, by least
    squares on the samples the A/D did not clip: y_k ~ c + sum_i a_i cos(w_i t_k) +
    b_i sin(w_i t_k) over the samples with |y_k| < clip, each line's phasor over the
    input's (fitted alike on every sample). A saturating A/D loses the samples at its limit
    and no others, so the samples within range are the linear response exactly; where a
    resonance drives the output over the limit for a few per cent of a window, every line
    of it is still measured. None if fewer than MIN_UNCLIPPED_SHARE of the samples, or too
    few for the lines, are left."""
    lo, hi, _ = window.indices(len(u))
    t = np.arange(lo, hi) * dt
    keep = np.abs(y[lo:hi]) < clip
    columns = 2 * len(frequencies_hz) + 1
    if keep.mean() < MIN_UNCLIPPED_SHARE or keep.sum() < 2 * columns:
        return None
    phase = 2.0 * np.pi * np.outer(t, frequencies_hz)
    basis = np.hstack([np.ones((len(t), 1)), np.cos(phase), np.sin(phase)])

    def phasors(rows: np.ndarray, x: np.ndarray) -> np.ndarray:
        coef = np.linalg.lstsq(basis[rows], x[rows], rcond=None)[0]
        k = len(frequencies_hz)
        return coef[1 : k + 1] - 1j * coef[k + 1 :]

    every = np.ones(len(t), bool)
    return phasors(keep, y[lo:hi]) / phasors(every, u[lo:hi])
