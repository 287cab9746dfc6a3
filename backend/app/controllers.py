"""The controllers the API offers: each gain's default and valid range, and the check of a
gain set against them (the registry then builds the controller and judges the rest)."""

from __future__ import annotations

from functools import cache
from typing import Any

from backend.app.errors import InvalidInput
from backend.control.dither import DitherGains
from backend.control.filters import LPF_HZ
from backend.control.registry import (
    CHOICE_GAINS,
    CONTROLLERS,
    NULLABLE_GAINS,
    SHAPER_KEYS,
    VECTOR_GAINS,
    build_controller,
    check_choice_gain,
    check_shaper_gain,
    check_vector_gain,
    choice_gains,
    gain_names,
)

GAIN_RANGES = {
    "kp": (0.0, 20.0),
    "kd": (0.0, 10.0),
    "ki": (0.0, 20.0),
    "e_window_rad": (0.0, 1.0),
    "kb": (0.0, 10.0),
    "ks": (0.0, 10.0),
    "lpf_hz": (1.0, 50.0),
    "boundary_layer": (0.0, 1.0),
    "q_angle": (1.0, 10000.0),
    "q_speed": (0.0, 100.0),
    "q_strain": (0.0, 10000.0),
    "r": (0.01, 100.0),
    "kalman_input_a": (0.1, 100.0),
    "dither_a": (0.0, 1.0),
    "dither_hz": (1.0, 50.0),
    "move_current_a": (0.5, 5.0),
    "takeup_current_a": (0.0, 1.0),
    "takeup_s": (0.0, 0.5),
    "estimate_s": (0.05, 0.5),
    "coulomb_a": (0.0, 1.0),
    "viscous_a_per_rad_s": (0.0, 1.0),
    "min_move_deg": (0.5, 90.0),
    "hold_deadband_deg": (0.0, 5.0),
    "hold_friction_a": (0.0, 1.0),
    "coast_deg": (0.0, 5.0),
    "shaper_hz": (2.0, 40.0),
    "shaper_damping": (0.0, 0.5),
    "model_b1": (0.01, 100.0),
    "model_a2": (0.01, 100.0),
    "model_a3": (0.01, 100.0),
}
"""Valid range of each gain [its unit: A/rad, A·s/rad, A/(rad·s), rad, A/V, Hz, A; the
LQG's weights 1/rad², s²/rad², 1/V², 1/A² and its Kalman disturbance A; the scheduled
move's currents A, times s, angles deg, its shaper's mode Hz and damping ratio, and its
fixed G_R's b1 rad/(A·s²), a2 1/s, a3 1/s² (each also null: estimate the payload)]."""

SPECIAL_DEFAULTS = {"lpf_hz": LPF_HZ, "dither_a": 0.0, "dither_hz": DitherGains().frequency_hz}
"""Defaults not held by a gains dataclass (dither off unless dither_a > 0)."""


@cache
def default_gains(controller_type: str) -> dict[str, float]:
    """Every gain key of the controller with its default (the thesis values)."""
    built = build_controller(controller_type)
    return {
        key: float(SPECIAL_DEFAULTS[key] if key in SPECIAL_DEFAULTS else getattr(built.gains, key))
        for key in gain_names(controller_type)
    }


def full_gains(controller_type: str, gains: dict[str, Any], field_prefix: str = "") -> dict:
    """`gains` checked (`checked_gains`) over the controller's defaults: every gain key."""
    checked_gains(controller_type, gains, field_prefix)
    return {**default_gains(controller_type), **gains}


def catalogue() -> list[dict[str, Any]]:
    """For each controller: its gains with default, min and max (the dashboard's sliders),
    and its `choices` (gains that are one of a few names, the first the default: its own
    and every controller's reference `shaper`)."""
    return [
        {
            "type": name,
            "gains": {
                key: {"default": value, "min": GAIN_RANGES[key][0], "max": GAIN_RANGES[key][1]}
                for key, value in default_gains(name).items()
            },
            "choices": {key: list(names) for key, names in choice_gains(name).items()},
        }
        for name in CONTROLLERS
    ]


def checked_gains(controller_type: str, gains: dict[str, Any], field_prefix: str = "") -> None:
    """InvalidInput naming the first gain that does not apply, is not a number or is out of
    range; then the registry's own check (a controller that cannot be built)."""
    if controller_type not in CONTROLLERS:
        raise InvalidInput(
            f"{field_prefix}type",
            f"unknown controller {controller_type!r} (known: {', '.join(CONTROLLERS)})",
        )
    allowed = gain_names(controller_type)
    vector = VECTOR_GAINS.get(controller_type, {})
    choices = CHOICE_GAINS.get(controller_type, {})
    nullable = NULLABLE_GAINS.get(controller_type, ())
    for key, value in gains.items():
        field = f"{field_prefix}{key}"
        if key in nullable and value is None:
            continue  # scheduled's fixed model: null estimates the payload
        # lqr's K (nine finite numbers) and observer (a name), any's shaper keys: no range
        check = (
            check_vector_gain if key in vector else check_choice_gain if key in choices else None
        )
        if key in SHAPER_KEYS:
            check = _check_shaper
        if check is not None:
            try:
                check(controller_type, key, value)
            except ValueError as exc:
                raise InvalidInput(field, str(exc)) from None
            continue
        if key not in allowed and key not in nullable:
            raise InvalidInput(
                field,
                f"does not apply to {controller_type} (its gains:"
                f" {', '.join((*allowed, *nullable, *vector, *choices, *SHAPER_KEYS))})",
            )
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise InvalidInput(field, f"must be a number, got {value!r}")
        low, high = GAIN_RANGES[key]
        if not low <= value <= high:
            raise InvalidInput(field, f"must be in {low:g}..{high:g}, got {value!r}")
    try:
        build_controller(controller_type, gains)
    except ValueError as exc:
        raise InvalidInput(f"{field_prefix.rstrip('.') or 'gains'}", str(exc)) from None


def _check_shaper(controller_type: str, key: str, value: Any) -> None:
    check_shaper_gain(key, value)
