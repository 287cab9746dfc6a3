"""Pre-flight: the closed loop of a requested controller on the current plant model.

The same analysis as `POST /api/analysis/margins`, the benchmark and `flexlab analyze`
(backend.design.frequency: the controller's own `linear_system()` around the linear model
G_L, zero-order hold at the loop's period), cached per controller, gains and model:
what decides is the closed-loop poles (stable iff all inside the unit circle); the margins
come along for the verdict shown beside the gains.
"""

from __future__ import annotations

import cmath
import copy
import json
import math
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from backend.control.base import Controller, NoLinearForm
from backend.control.registry import DITHER_KEYS, LQR_TUNING, build_controller
from hardware.params import PayloadModel

STABLE = "stable"
UNSTABLE = "predicted unstable"
NOT_ANALYSABLE = "not analysable"


@dataclass(frozen=True)
class Verdict:
    verdict: str
    """stable, predicted unstable or not analysable."""
    detail: str
    analysis: dict[str, Any] | None
    """{stable, gain_margin, phase_margin_deg, unstable_modes: [{frequency_hz, damping}]}."""
    model: str
    """The plant model judged on ("thesis:380")."""

    @property
    def refused(self) -> bool:
        return self.verdict == UNSTABLE

    def public(self) -> dict[str, Any]:
        return {
            "analysis": self.analysis,
            "verdict": self.verdict,
            "detail": self.detail,
            "model": self.model,
        }


def preflight(
    controller_type: str,
    gains: dict[str, Any],
    model: PayloadModel,
    model_id: str,
    design_model: PayloadModel | None = None,
    dt: float | None = None,
    margins: bool = True,
) -> Verdict:
    """The verdict on `controller_type` with its full `gains` on `model` (`model_id` names
    it in the detail); an LQR without `K` designs its own on `design_model` (the worker's).
    `margins` False (the gates of PUT, PATCH and a run's start): a stable verdict from the
    closed-loop poles alone, its analysis without margins (null)."""
    frozen = json.dumps(gains, sort_keys=True)
    return _preflight(controller_type, frozen, model, model_id, design_model or model, dt, margins)


@lru_cache(maxsize=256)
def _preflight(
    controller_type: str,
    gains_json: str,
    model: PayloadModel,
    model_id: str,
    design_model: PayloadModel,
    dt: float | None,
    margins: bool,
) -> Verdict:
    from backend.design.frequency import analyse_loop, closed_loop_poles

    gains = json.loads(gains_json)
    built = _built(controller_type, gains, design_model, dt)
    try:
        poles = closed_loop_poles(built, model)
    except NoLinearForm:
        return Verdict(
            NOT_ANALYSABLE,
            f"{controller_type} has no linear form: the closed loop on {model_id} cannot be"
            " predicted (allowed)",
            None,
            model_id,
        )
    if not margins and np.all(np.abs(poles) < 1.0):
        analysis = {"stable": True, "gain_margin": None, "phase_margin_deg": None}
        detail = f"{controller_type} on {model_id}: stable (every closed-loop pole inside"
        analysis["unstable_modes"] = []
        return Verdict(STABLE, detail + " the unit circle)", analysis, model_id)
    result = analyse_loop(built, model)
    modes = _unstable_modes(result.closed_loop_poles, built.dt)
    analysis = {
        "stable": result.stable,
        "gain_margin": _number(result.gain_margin),
        "phase_margin_deg": _number(result.phase_margin_deg),
        "unstable_modes": modes,
    }
    margins = f"gain margin {_shown(result.gain_margin)}, phase margin" + (
        f" {_shown(result.phase_margin_deg)} deg"
    )
    if result.stable:
        detail = f"{controller_type} on {model_id}: stable ({margins})"
        return Verdict(STABLE, detail, analysis, model_id)
    shown = ", ".join(f"{m['frequency_hz']:.1f} Hz (damping {m['damping']:.3f})" for m in modes)
    return Verdict(
        UNSTABLE,
        f"predicted unstable: {controller_type} on {model_id} has {len(modes)} closed-loop"
        f' mode(s) growing: {shown}; {margins}. Send "force": true to apply it anyway',
        analysis,
        model_id,
    )


def _built(
    controller_type: str, gains: dict[str, Any], design_model: PayloadModel, dt: float | None
) -> Controller:
    """The controller as the worker builds it. An LQR without dither is its cached design
    (per filter, observer, model) with the requested K, ki and window: a new K or integral
    costs no new design."""
    timing = {} if dt is None else {"dt": dt}
    if controller_type != "lqr" or gains.get("dither_a"):
        return build_controller(controller_type, gains, model=design_model, **timing)
    tuned = {k: gains[k] for k in LQR_TUNING if k in gains}
    structure = {k: v for k, v in gains.items() if k not in (*LQR_TUNING, *DITHER_KEYS)}
    built = _copied(_lqr_design(json.dumps(structure, sort_keys=True), design_model, dt))
    if tuned:
        if "K" in tuned:
            tuned["K"] = tuple(tuned["K"])
        built.set_gains(replace(built.gains, **tuned))
    return built


def _copied(controller: Controller) -> Controller:
    """A copy of the controller and of each layer inside it (a shaper's, pre-filter's
    `inner`): new gains on the copy leave the cached design's as they are."""
    top = layer = copy.copy(controller)
    while getattr(layer, "inner", None) is not None:
        layer.inner = copy.copy(layer.inner)
        layer = layer.inner
    return top


@lru_cache(maxsize=16)
def _lqr_design(structure_json: str, design_model: PayloadModel, dt: float | None) -> Controller:
    timing = {} if dt is None else {"dt": dt}
    return build_controller("lqr", json.loads(structure_json), model=design_model, **timing)


def _unstable_modes(poles_z: Any, dt: float) -> list[dict[str, float]]:
    """The closed-loop poles outside the unit circle (one per conjugate pair), as s-plane
    natural frequency [Hz] and damping ratio (negative: growing)."""
    modes = []
    for z in sorted(poles_z, key=abs, reverse=True):
        if abs(z) < 1.0 or z.imag < 0.0:
            continue
        s = cmath.log(complex(z)) / dt
        modes.append({"frequency_hz": abs(s) / (2.0 * math.pi), "damping": -s.real / abs(s)})
    return modes


def _number(value: float) -> float | None:
    return value if math.isfinite(value) else None


def _shown(value: float) -> str:
    return f"{value:.3g}" if math.isfinite(value) else "inf"
