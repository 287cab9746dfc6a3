"""The Eq 3-2 noise pre-filter on any chosen measurement channels, in front of any controller.

Sec 3.1 filters the angle and speed before PD 2.9/1.4 feeds them back; PIDP and LQR filter
the strains themselves. `Prefiltered` lets any controller see any channels filtered.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from backend.control.base import SAMPLE_FIELDS, Controller, Wrapper
from backend.control.filters import NOISE_ALPHA, NoiseFilter

if TYPE_CHECKING:
    import control


class Prefiltered(Wrapper):
    """`inner` fed with the chosen channels of each sample through Eq 3-2 (alpha); the
    gains are `inner`'s (`set_gains` passes them on)."""

    def __init__(
        self, inner: Controller, channels: tuple[str, ...], alpha: float = NOISE_ALPHA
    ) -> None:
        unknown = [c for c in channels if c not in SAMPLE_FIELDS[1:]]
        if unknown or not channels:
            known = ", ".join(SAMPLE_FIELDS[1:])
            raise ValueError(f"prefilter channels must be some of {known}, got {channels!r}")
        self.channels = tuple(dict.fromkeys(channels))
        self._index = [SAMPLE_FIELDS.index(c) for c in self.channels]
        self._filters = [NoiseFilter(alpha, inner.dt) for _ in self.channels]
        self._filtered = np.zeros(len(SAMPLE_FIELDS))
        super().__init__(inner)

    def reset(self) -> None:
        super().reset()
        for f in self._filters:
            f.reset()

    def _step(self, sample: np.ndarray) -> float:
        filtered = self._filtered
        filtered[:] = sample
        for k, f in zip(self._index, self._filters, strict=True):
            filtered[k] = f.step(sample[k])
        u = self.inner._step(filtered)  # clamped by our step; a low-pass keeps it within
        self.terms[:] = self.inner.terms
        return u

    def linear_system(self) -> control.StateSpace:
        """The filters (identity on the other channels) in series with `inner`'s system."""
        import control

        parts = []
        for k in range(len(SAMPLE_FIELDS)):
            if k in self._index:
                parts.append(self._filters[self._index.index(k)].ss())
            else:
                parts.append(control.ss([], [], [], [[1.0]], self.dt))
        return control.series(control.append(*parts), self.inner.linear_system())
