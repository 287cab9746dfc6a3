"""What the app's process pool computes (top-level functions: they are pickled by name).

Arrays and dataclasses in, JSON-ready dicts out: the identification analyses, the PD gain
surface in slices of the Kp axis, the LQR design and the loop margins.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.control.registry import build_controller
from backend.design.pd_gains import LINEAR, NONLINEAR, PDSurface, optimise_pd
from backend.identification.gate import strain_reasons
from backend.simulation.runner import COLUMNS, Signals
from hardware.params import FRICTION, Friction, PayloadModel


def number(x: float) -> float | None:
    """A float for JSON: None for NaN and infinities."""
    x = float(x)
    return x if math.isfinite(x) else None


def numbers(values: Any) -> list[float | None]:
    return [number(v) for v in np.asarray(values, dtype=float).ravel()]


def bode(
    frequency_hz: np.ndarray, response: np.ndarray, valid: Any = None, dft: Any = None
) -> dict[str, Any]:
    """Points of one response: magnitude [dB], phase [deg], real and imaginary parts
    (+ `valid`; + `dft_magnitude_db`, `dft_phase_deg`: the plain-DFT cross-check)."""
    response = np.asarray(response, dtype=complex)
    out = {
        "frequency_hz": numbers(frequency_hz),
        "magnitude_db": numbers(20.0 * np.log10(np.abs(response))),
        "phase_deg": numbers(np.degrees(np.angle(response))),
        "re": numbers(response.real),
        "im": numbers(response.imag),
    }
    if valid is not None:
        out["valid"] = [bool(v) for v in valid]
    if dft is not None:
        dft = np.asarray(dft, dtype=complex)
        out["dft_magnitude_db"] = numbers(20.0 * np.log10(np.abs(dft)))
        out["dft_phase_deg"] = numbers(np.degrees(np.angle(dft)))
    return out


def _signals(columns: dict[str, np.ndarray]) -> Signals:
    return Signals(*(np.asarray(columns[name], dtype=float) for name in COLUMNS))


def analyse_identification(
    kind: str, config: dict[str, Any], plan: Any, columns: dict[str, np.ndarray]
) -> dict[str, Any]:
    """The analysis of one identification run: `frequency_response`, `parameters`,
    `residuals`, `goodness`, `rejection_reasons` (the quality gate's, strain and multisine;
    empty: it passed), `analysis_s` (the ValueError of the analysis if it fails)."""
    from backend.identification.analysis import identify_friction, identify_rigid, identify_strain

    start = time.perf_counter()
    s = _signals(columns)
    given = config.get("delay_samples")
    delay = int(given or 0)
    if kind == "rigid":
        used = config.get("friction") or {"source": "thesis Eq 2-19 default"}
        friction = Friction(
            FRICTION.breakaway_a,
            used.get("kinetic_a", FRICTION.kinetic_a),
            used.get("viscous_a_per_rad_s", FRICTION.viscous_a_per_rad_s),
        )
        r = identify_rigid(
            s,
            config["kp"],
            config["kd"],
            config["period_s"],
            config["max_frequency_hz"],
            config["settle_periods"],
            delay,
            friction,
        )
        assert r.compensated is not None  # a friction was given
        f = r.frequency_hz
        out = {
            "frequency_response": {
                "speed_response": bode(f, r.speed_response),
                "angle_response": bode(f, r.angle_response),
                "closed_loop_predicted": bode(f, r.closed_loop_predicted),
            },
            "parameters": {
                "first_order": {"b1": r.first_order.b1, "a1": r.first_order.a1},
                "second_order": {
                    "b1": r.second_order.b1,
                    "a2": r.second_order.a2,
                    "a3": r.second_order.a3,
                },
                "friction_compensated": {
                    "b1": r.compensated.b1,
                    "a2": r.compensated.a2,
                    "a3": r.compensated.a3,
                    "friction": {
                        "kinetic_a": friction.kinetic_a,
                        "viscous_a_per_rad_s": friction.viscous_a_per_rad_s,
                        "source": used.get("source"),
                        "viscous_source": used.get("viscous_source", "thesis Eq 2-19 default"),
                    },
                },
            },
            "residuals": {
                "first_order": r.first_order.goodness.residual,
                "second_order": r.second_order.goodness.residual,
                "friction_compensated_rms_angle_error_rad": r.compensated.rms_angle_error_rad,
                "closed_loop_rms_error": number(r.closed_loop_rms_error),
            },
            "goodness": {
                "first_order": r.first_order.goodness.as_dict(),
                "second_order": r.second_order.goodness.as_dict(),
                "friction_compensated": {
                    "fit_percent": r.compensated.fit_percent,
                    "rms_angle_error_rad": r.compensated.rms_angle_error_rad,
                    "segments": r.compensated.segments,
                },
            },
        }
    elif kind in ("strain", "multisine"):
        r = identify_strain(s, plan, config["base_modes"], config["second_modes"], given)
        fr = r.response
        out = {
            "frequency_response": {
                "base": bode(fr.frequency_hz, fr.response[0], fr.valid[0], fr.dft[0]),
                "second": bode(fr.frequency_hz, fr.response[1], fr.valid[1], fr.dft[1]),
            },
            "parameters": {
                "base_modes": [_mode(m) for m in r.base.modes],
                "second_modes": [_mode(m) for m in r.second.modes],
                "delay_samples": r.delay_samples,
                "delay_estimated": r.delay_estimated,
            },
            "residuals": {"base": r.base.goodness.residual, "second": r.second.goodness.residual},
            "goodness": {"base": r.base.goodness.as_dict(), "second": r.second.goodness.as_dict()},
            "rejection_reasons": strain_reasons(r, config["min_fit_percent"]),
        }
    elif kind == "friction":
        r = identify_friction(s, config["settle_s"])
        out = {
            "frequency_response": None,
            "parameters": {
                "breakaway_a": r.breakaway_a,
                "kinetic_a": r.kinetic_a,
                "directions": [vars(d) for d in r.directions],
            },
            "residuals": None,
            "goodness": None,
        }
    else:
        raise ValueError(f"unknown identification kind {kind!r}")
    out.setdefault("rejection_reasons", [])
    out["analysis_s"] = time.perf_counter() - start
    return out


def _mode(m: Any) -> dict[str, float]:
    return {
        "frequency_hz": float(m.frequency_hz),
        "damping": float(m.damping),
        "gain": float(m.gain),
    }


# -- design ---------------------------------------------------------------------------------


def pd_surface_part(
    model: PayloadModel,
    friction: Friction,
    linear: bool,
    step_deg: float,
    kp: list[float],
    kd: list[float],
    current_limit_a: float,
    duration_s: float,
) -> PDSurface:
    """One slice of the Kp axis of the gain surface."""
    from dataclasses import replace

    options = LINEAR if linear else replace(NONLINEAR, friction_params=friction)
    return optimise_pd(
        model,
        step_deg,
        kp=np.asarray(kp),
        kd=np.asarray(kd),
        options=options,
        current_limit_a=current_limit_a,
        duration_s=duration_s,
    )


def pd_surface_combine(parts: list[PDSurface]) -> dict[str, Any]:
    """The slices as one surface, the global feasible optimum, as JSON."""
    kp = np.concatenate([p.kp for p in parts])
    kd = parts[0].kd

    def stack(name: str) -> np.ndarray:
        return np.concatenate([getattr(p, name) for p in parts], axis=0)

    cost, feasible = stack("cost"), stack("feasible")
    best = None
    if feasible.any():
        i, j = np.unravel_index(np.argmin(np.where(feasible, cost, np.inf)), cost.shape)
        best = {
            "kp": float(kp[i]),
            "kd": float(kd[j]),
            "cost": float(cost[i, j]),
            "iae": float(stack("iae")[i, j]),
            "peak_current_a": float(stack("peak_current_a")[i, j]),
            "overshoot": float(stack("overshoot")[i, j]),
            "settling_time_s": number(stack("settling_time_s")[i, j]),
        }

    def grid(values: np.ndarray) -> list[list[float | None]]:
        return [numbers(row) for row in values]

    return {
        "kp": numbers(kp),
        "kd": numbers(kd),
        "cost": grid(cost),
        "iae": grid(stack("iae")),
        "peak_current_a": grid(stack("peak_current_a")),
        "overshoot": grid(stack("overshoot")),
        "settling_time_s": grid(stack("settling_time_s")),
        "feasible": [[bool(v) for v in row] for row in feasible],
        "best": best,
    }


def lqr_design(model: PayloadModel, Q: list, R: float, dt: float) -> dict[str, Any]:
    from backend.control.lqr import design_lqr

    design = design_lqr(model, np.asarray(Q, dtype=float), [[R]], dt)
    poles = design.closed_loop_poles
    return {
        "K": numbers(design.K),
        "Q": [numbers(row) for row in design.Q],
        "R": float(R),
        "dt": dt,
        "closed_loop_poles": [[float(p.real), float(p.imag)] for p in poles],
    }


def loop_margins(
    controller: str, gains: dict[str, Any], model: PayloadModel, points: int
) -> dict[str, Any]:
    """Margins, Nyquist / Bode data, closed-loop poles and mode damping of controller + model."""
    from backend.design.frequency import analyse_loop, frequency_grid

    built = build_controller(controller, gains, model=model)
    result = analyse_loop(built, model, frequency_grid(model, built.dt, points))
    response = result.response
    return {
        "stable": result.stable,
        "gain_margin": number(result.gain_margin),
        "phase_margin_deg": number(result.phase_margin_deg),
        "stability_margin": number(result.stability_margin),
        "phase_crossover_hz": number(result.phase_crossover_hz),
        "gain_crossover_hz": number(result.gain_crossover_hz),
        "closed_loop_poles": [[float(p.real), float(p.imag)] for p in result.closed_loop_poles],
        "mode_damping": [
            {"frequency_hz": m.frequency_hz, "damping": m.damping} for m in result.mode_damping
        ],
        "loop": bode(result.frequency_hz, response),
    }


# -- benchmark -------------------------------------------------------------------


def benchmark_part(
    controller: str, payload_g: int, step_deg: float, seeds: int, duration_s: float
) -> list[dict[str, Any]]:
    """One benchmark row: `controller` (its registry defaults) on the payload's thesis model
    for the step, once per noise seed (the first seed's step response kept: the page
    overlays it)."""
    from backend.simulation.benchmark import benchmark_row

    return [
        benchmark_row(
            controller, payload_g, step_deg, seed, duration_s=duration_s, responses=seed == 0
        )
        for seed in range(seeds)
    ]


DITHER_FIELDS = {"amplitude_a": "dither_a", "frequency_hz": "dither_hz"}
"""A dither's gains as a benchmark row reports them (under "dither") -> the registry's keys."""


def controller_spec(controller: str, gains: dict[str, Any]) -> dict[str, Any]:
    """The body of `PUT /api/controller` that selects `controller` with a row's `gains`:
    the gains the registry takes by name (a wrapper's nested ones flattened, a dither's
    renamed); the others (a gain set's fixed parts, e.g. VSSMC's switching surface) are the
    registry's defaults anyway, which the benchmark ran."""
    from backend.control.registry import CHOICE_GAINS, VECTOR_GAINS, gain_names

    settable = {
        *gain_names(controller),
        *VECTOR_GAINS.get(controller, {}),
        *CHOICE_GAINS.get(controller, {}),
    }
    spec: dict[str, Any] = {"type": controller}
    for key, value in gains.items():
        if isinstance(value, dict):
            names = DITHER_FIELDS if key == "dither" else {k: k for k in value}
            spec.update({names[k]: v for k, v in value.items() if names.get(k) in settable})
        elif key in settable:
            spec[key] = value
    return spec


def benchmark_combine(
    parts: list[Any],
    payloads: list[int],
    steps_deg: list[float],
    robustness_parts: int = 0,
    robustness_combine: Callable[[list[Any]], dict[str, Any]] | None = None,
) -> dict[str, Any]:
    """The rows (means over seeds) against the time-optimal limit, with the responses; each
    row also has `use`, the `PUT /api/controller` body of its controller with its gains.
    The last `robustness_parts` results are the robustness study's
    (`backend.simulation.benchmark.robustness_job`): `robustness_combine` of them is the
    result's "robustness", as `flexlab benchmark --robustness-draws N` reports it."""
    from backend.simulation.benchmark import combine_rows

    split = len(parts) - robustness_parts
    rows = [row for part in parts[:split] for row in part]
    result = combine_rows(rows, payloads, steps_deg)
    for row in result["rows"]:
        row["use"] = controller_spec(row["controller"], row["gains"])
    if robustness_combine is not None:
        result["robustness"] = robustness_combine(parts[split:])
    return result
