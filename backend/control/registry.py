"""Build any controller from its name and a flat dict of gain values (CLI, API, sliders).

Keys: kp, kd (pd and up); ki, e_window_rad (pid, pidp, lqr: the conditional integral of
Sec 3.1; lqr's ki defaults to 0, Eq 4-5's LQR exactly); kb, ks, lpf_hz (pidp; lpf_hz None
means no low-pass); lpf_hz (lqr, needs the filter); boundary_layer (vssmc); dither_a,
dither_hz (any: either key adds a dither, thesis values for the other; dither_a 0 adds
none); K (lqr: nine state-feedback gains given outright instead of the designed ones);
q_angle, q_speed, q_strain, r, kalman_input_a (lqg: the weights of its full-model design,
`backend.design.lqg.LQGWeights`; with ki, e_window_rad its conditional integral);
scheduled: the fast move's currents, times, feedback and friction feed-forward, its
shaper's mode (shaper_hz, shaper_damping) and the fixed model model_b1, model_a2, model_a3
(numbers, or null: estimate the payload; `NULLABLE_GAINS`, not sliders)
(`backend.control.scheduled.ScheduledGains`);
observer (lqr: "model", the default, the states propagated by the design model from the
applied current and corrected by the measured outputs as on the rig (Sec 4.1);
"difference", backward differences; or "kalman", the steady-state Kalman observer);
prefilter (any: the sample channels - angle, speed, base_strain, second_strain - that
pass the Eq 3-2 noise pre-filter before the controller sees them); shaper (any: None or
"none", no shaper, or "zv", "zvd", "ei", the input shaper of backend.design.shaping on the
reference, outermost) and shaper_payload (any, with a shaper: the thesis payload [g] whose
model's modes are shaped; default the `model` given, else 0 g).
Missing keys take the thesis values.
A key that does not apply, or a bad value, raises ValueError naming the gain.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace
from functools import lru_cache
from typing import Any

from backend.control.base import Controller
from backend.control.dither import Dithered, DitherGains
from backend.control.filters import LPF_HZ
from backend.control.lqg import LQG, WEIGHT_KEYS, LQGGains
from backend.control.lqr import LQR, N_STATES, OBSERVERS
from backend.control.names import CONTROLLERS, NO_SHAPER, SHAPER_CHOICES
from backend.control.pd import PD, PDGains
from backend.control.pid import PID, PIDP, PIDGains, PIDPGains
from backend.control.prefilter import Prefiltered
from backend.control.scheduled import MODEL_GAINS, Scheduled, ScheduledGains
from backend.control.shaped import Shaped
from backend.control.vssmc import VSSMC, VSSMCGains
from backend.design.shaping import Shaper, shaper_for_model
from hardware.params import (
    MOTOR_CURRENT_LIMIT_A,
    PAYLOADS,
    SAMPLE_PERIOD_S,
    PayloadModel,
    payload_model,
)

DITHER_KEYS = ("dither_a", "dither_hz")
VECTOR_GAINS = {"lqr": {"K": N_STATES}}
"""Gains that are a list of numbers (not sliders): their length, per controller."""
LQR_TUNING = ("K", "ki", "e_window_rad")
"""The LQR's gains that are not its design: set on a designed LQR without a new one."""
NULLABLE_GAINS = {"scheduled": MODEL_GAINS}
"""Gains that are a number or None and have no default number (not sliders), per
controller: the scheduled move's fixed model (None: estimate the payload)."""
CHOICE_GAINS = {"lqr": {"observer": OBSERVERS}}
"""Gains that are one of a few names (not sliders): the names, per controller."""
SHAPER_KEYS = ("shaper", "shaper_payload")
"""Gains every controller takes: the reference shaper in front of it."""
COMMON_CHOICE_GAINS = {"shaper": SHAPER_CHOICES}
"""Choice gains of every controller (beside its own `CHOICE_GAINS`)."""
_KEYS = {
    "pd": ("kp", "kd"),
    "pid": ("kp", "kd", "ki", "e_window_rad"),
    "pidp": ("kp", "kd", "ki", "e_window_rad", "kb", "ks", "lpf_hz"),
    "lqr": ("lpf_hz", "ki", "e_window_rad"),
    "vssmc": ("boundary_layer",),
    "lqg": (*WEIGHT_KEYS, "ki", "e_window_rad"),
    "scheduled": tuple(f.name for f in fields(ScheduledGains) if f.name not in MODEL_GAINS),
}


def gain_names(name: str) -> tuple[str, ...]:
    """The number keys `build_controller` accepts for a controller (the sliders; beside
    them its `VECTOR_GAINS`, `CHOICE_GAINS`, `NULLABLE_GAINS` and the shaper's)."""
    if name not in _KEYS:
        raise ValueError(f"unknown controller {name!r} (known: {', '.join(CONTROLLERS)})")
    return (*_KEYS[name], *DITHER_KEYS)


def check_vector_gain(name: str, key: str, value: Any) -> tuple[float, ...]:
    """A list gain (`VECTOR_GAINS`) as a tuple of floats; ValueError naming it otherwise."""
    n = VECTOR_GAINS[name][key]
    if (
        not isinstance(value, list | tuple)
        or len(value) != n
        or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
        or not all(math.isfinite(v) for v in value)
    ):
        raise ValueError(f"gain {key} must be a list of {n} finite numbers, got {value!r}")
    return tuple(float(v) for v in value)


def check_choice_gain(name: str, key: str, value: Any) -> None:
    """ValueError naming a `CHOICE_GAINS` gain whose value is not one of its names."""
    names = CHOICE_GAINS[name][key]
    if value not in names:
        raise ValueError(f"gain {key} must be one of {', '.join(names)}, got {value!r}")


def choice_gains(name: str) -> dict[str, tuple[str, ...]]:
    """Every choice gain of a controller with its names (the first the default)."""
    return {**CHOICE_GAINS.get(name, {}), **COMMON_CHOICE_GAINS}


def check_shaper_gain(key: str, value: Any) -> None:
    """ValueError naming `shaper` or `shaper_payload` when its value is not valid."""
    if key == "shaper":
        if value is not None and value not in SHAPER_CHOICES:
            raise ValueError(
                f"gain shaper must be one of {', '.join(SHAPER_CHOICES)} (or null), got {value!r}"
            )
    elif key == "shaper_payload":
        if isinstance(value, bool) or value not in PAYLOADS:
            known = ", ".join(str(p) for p in PAYLOADS)
            raise ValueError(
                f"gain shaper_payload must be a thesis payload in g ({known}), got {value!r}"
            )
    else:
        raise ValueError(f"gain {key} is not a shaper gain")


@lru_cache(maxsize=64)
def _designed_shaper(kind: str, model: PayloadModel, dt: float) -> Shaper:
    return shaper_for_model(kind, model, dt)


def _shaped(
    controller: Controller, values: dict[str, Any], model: PayloadModel | None
) -> Controller:
    """`controller` behind the shaper the gains ask for (`values` has only shaper keys)."""
    for key, value in values.items():
        check_shaper_gain(key, value)
    kind = values.get("shaper")
    if kind is None or kind == NO_SHAPER:
        return controller
    if values.get("shaper_payload") is not None:
        model = payload_model(values["shaper_payload"])
    elif model is None:
        model = payload_model(0)
    try:
        shaper = _designed_shaper(kind, model, controller.dt)
    except ValueError as exc:
        raise ValueError(f"gain shaper: {exc}") from None
    return Shaped(controller, shaper, kind, model.payload_g)


def _checked(name: str, values: dict[str, Any]) -> dict[str, Any]:
    allowed = gain_names(name)
    vector = VECTOR_GAINS.get(name, {})
    choices = CHOICE_GAINS.get(name, {})
    nullable = NULLABLE_GAINS.get(name, ())
    for key, value in values.items():
        if key in nullable:
            if value is not None and (
                isinstance(value, bool) or not isinstance(value, int | float)
            ):
                raise ValueError(f"gain {key} must be a number or null, got {value!r}")
            continue  # the gains dataclass judges the value
        if key in vector:
            check_vector_gain(name, key, value)
            continue
        if key in choices:
            check_choice_gain(name, key, value)
            continue
        if key not in allowed:
            raise ValueError(f"gain {key} does not apply to controller {name}")
        if value is None and key == "lpf_hz":
            continue
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"gain {key} must be a number, got {value!r}")
        if not math.isfinite(value):
            raise ValueError(f"gain {key} must be finite, got {value!r}")
    return values


def build_controller(
    name: str,
    gains: dict[str, Any] | None = None,
    *,
    model: PayloadModel | None = None,
    dt: float = SAMPLE_PERIOD_S,
    current_limit_a: float = MOTOR_CURRENT_LIMIT_A,
) -> Controller:
    """The controller `name` with `gains`; `model` is the LQR's and the LQG's design model
    and the shaper's (0 g default)."""
    values = dict(gains or {})
    prefilter = values.pop("prefilter", None)
    shaping = {k: values.pop(k) for k in SHAPER_KEYS if k in values}
    values = _checked(name, values)
    dither = {k[len("dither_") :]: values.pop(k) for k in DITHER_KEYS if k in values}
    limits = {"dt": dt, "current_limit_a": current_limit_a}
    if name == "pd":
        controller: Controller = PD(replace(PDGains(), **values), **limits)
    elif name == "pid":
        controller = PID(replace(PIDGains(), **values), **limits)
    elif name == "pidp":
        lpf_hz = values.pop("lpf_hz", LPF_HZ)
        controller = PIDP(replace(PIDPGains(), **values), lpf_hz=lpf_hz, **limits)
    elif name == "lqr":
        lpf_hz = values.pop("lpf_hz", LPF_HZ)
        if lpf_hz is None:
            raise ValueError("gain lpf_hz: lqr needs the low-pass filter (its states X6..X9)")
        K = values.pop("K", None)
        observer = values.pop("observer", OBSERVERS[0])
        controller = LQR(model, lpf_hz=lpf_hz, observer=observer, **limits)
        if K is not None:
            values["K"] = check_vector_gain(name, "K", K)
        if values:
            controller.set_gains(replace(controller.gains, **values))
    elif name == "lqg":
        controller = LQG(replace(LQGGains(), **values), model, **limits)
    elif name == "scheduled":
        controller = Scheduled(replace(ScheduledGains(), **values), **limits, prior=model)
    else:
        controller = VSSMC(replace(VSSMCGains(), **values), **limits)
    if dither:
        d = DitherGains()
        d = DitherGains(dither.get("a", d.amplitude_a), dither.get("hz", d.frequency_hz))
        if d.amplitude_a > 0.0:
            controller = Dithered(controller, d)
    if prefilter:
        if not isinstance(prefilter, list | tuple):
            raise ValueError(f"gain prefilter must be a list of channel names, got {prefilter!r}")
        controller = Prefiltered(controller, tuple(prefilter))
    return _shaped(controller, shaping, model)


def ran_gains(controller: Controller | None) -> dict[str, Any]:
    """The parameters a built controller (or a wrapper around one) runs with beyond the
    gains it was given: an LQR's K as it runs (designed when not given) and its observer;
    {} for the others."""
    while controller is not None and not isinstance(controller, LQR):
        controller = getattr(controller, "inner", None)
    if controller is None:
        return {}
    return {"K": [float(k) for k in controller.gains.K], "observer": controller.observer}
