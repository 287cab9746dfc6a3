"""The names the controllers and their options go by, importable without the controllers
(no numba, no scipy): the command line's parser offers them before any is built."""

from __future__ import annotations

CONTROLLERS = ("pd", "pid", "pidp", "lqr", "vssmc", "lqg", "scheduled")
SAMPLE_FIELDS = ("reference", "angle", "speed", "base_strain", "second_strain")
"""A measurement sample's channels, in the order of its array (`backend.control.base`)."""
OBSERVERS = ("model", "difference", "kalman")
"""How the LQR builds its unmeasured states (`backend.control.lqr`)."""
SHAPER_KINDS = ("zv", "zvd", "ei")
"""The input shapers `backend.design.shaping` designs."""
NO_SHAPER = "none"
SHAPER_CHOICES = (NO_SHAPER, *SHAPER_KINDS)
"""The `shaper` gain's names (None means "none" too)."""
