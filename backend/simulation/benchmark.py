"""The benchmark: every controller against the physical limit, and the Monte
Carlo robustness study.

Each row is one closed-loop step on the full nonlinear simulator with noise (friction,
backlash with the default gear model, sensor noise and A/D: `PlantOptions()`), the plant's
noise seeded by `seed`, the controller built by the registry with its thesis gains (or
`gains`) on that payload's thesis model. `flexlab simulate` reports the same metrics from
the same function (`benchmark_metrics`), so a row equals `flexlab simulate --controller NAME
--payload P --step-deg S --seed K --duration D --json`.

Metrics (t from the start of the run, r_f the reference's final value):
- settle_1deg_s: the time after which |theta - r_f| <= 1 deg for good; null where no
  settling time exists (`backend.simulation.metrics`: outside at the end, or the record
  ends less than 0.5 s after the last entry into the band).
- settle_ratio_to_optimal: settle_1deg_s / the time-optimal rest-to-rest move of G_R
  under |u| <= 5 A for that payload and step (`backend.design.time_optimal`).
- overshoot: the largest excursion beyond r_f as a fraction of the step (as `metrics`).
- final_error_deg: the mean of r - theta over the last 0.5 s (negative: past the target,
  the sign of `steady_state_error_deg`).
- second_strain_residual_rms_v: the residual vibration of the second strain gauge (as
  measured, after the A/D): its RMS about its own mean from the optimal time + 0.5 s to the
  end. The mean is removed so a static strain (a held current, a calibration offset) does
  not count as vibration; null if that window holds fewer than two samples.
- peak_current_a: the largest |commanded effort|.
- adc_saturated_ticks: ticks where either strain channel reads the A/D's end code
  (0 or 4095: -10 V or +9.995 V at +-10 V), i.e. the gauge's signal is clipped.
- stable_linear: every closed-loop pole of the controller's `linear_system()` on that
  payload's full linear model G_L inside the unit circle (`backend.design.frequency`, as
  the pre-flight); null for a controller without a linear form (a switching law).
- gain_margin, phase_margin_deg: the loop's margins on the same model (`loop_margins`, as
  the pre-flight and `flexlab analyze`), to 6 significant digits (`MARGIN_DIGITS`); null where not
  analysable or infinite (the loop never crosses -180 deg / unit gain: not a limit).
"""

from __future__ import annotations

import functools
import json
import math
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, replace
from functools import lru_cache
from typing import Any

import numpy as np

from backend.control.base import Controller, NoLinearForm
from backend.control.dither import Dithered
from backend.control.prefilter import Prefiltered
from backend.control.registry import CONTROLLERS, build_controller
from backend.control.shaped import Shaped
from backend.design.frequency import analyse_loop
from backend.design.time_optimal import time_optimal_move, time_optimal_table
from backend.simulation.executor import executor_from
from backend.simulation.reference import Reference
from backend.simulation.runner import SimulationResult, simulate
from hardware.params import (
    BACKLASH,
    FRICTION,
    GEAR_FILM,
    MOTOR_CURRENT_LIMIT_A,
    Mode,
    PayloadModel,
    payload_model,
)
from hardware.plant import Plant, PlantOptions
from hardware.sensors import ADC_BITS, BASE_STRAIN, SECOND_STRAIN, SensorCalibration, adc_code

BENCHMARK_PAYLOADS = (0, 75, 150, 380)
BENCHMARK_STEPS_DEG = (30.0, 100.0)
FINAL_WINDOW_S = 0.5
RESIDUAL_DELAY_S = 0.5
"""The residual vibration window starts this long after the time-optimal move ends."""
RESPONSE_POINTS = 500
"""At most this many points per step response in `responses` (decimated)."""
MARGIN_DIGITS = 6
"""Significant digits of the reported margins. Their last bits depend on the BLAS's thread
count (a Dask worker runs one thread, a desktop process several: 1e-15 apart), so more
digits would make equal runs differ."""
METRIC_KEYS = (
    "settle_1deg_s",
    "settle_ratio_to_optimal",
    "overshoot",
    "final_error_deg",
    "second_strain_residual_rms_v",
    "peak_current_a",
    "adc_saturated_ticks",
    "stable_linear",
    "gain_margin",
    "phase_margin_deg",
)
"""A row's metrics, in this order (`flexlab simulate --json` reports them too)."""
LINEAR_KEYS = ("stable_linear", "gain_margin", "phase_margin_deg")


def gains_of(controller: Controller) -> dict[str, Any]:
    """The gain set as JSON-ready values (tuples as lists), with a wrapper's: a reference
    shaper's kind and the payload whose modes it shapes ("shaper", "shaper_payload"), a
    dither's under "dither", a pre-filter's channels under "prefilter", any other wrapper's
    (one with an `inner` controller) own gains, where they differ from `inner`'s, under its
    class name in lower case."""
    own = _jsonable(vars(controller.gains))
    inner = getattr(controller, "inner", None)
    if inner is None:
        return own
    if isinstance(controller, Shaped):
        return {
            **gains_of(inner),
            "shaper": controller.kind,
            "shaper_payload": controller.payload_g,
        }
    if isinstance(controller, Prefiltered):
        return {**gains_of(inner), "prefilter": list(controller.channels)}
    if isinstance(controller, Shaped):
        return {
            **gains_of(inner),
            "shaper": controller.kind,
            "shaper_payload": controller.payload_g,
        }
    if isinstance(controller, Dithered):
        return {**gains_of(inner), "dither": own}
    if own == gains_of(inner):
        return own
    return {**gains_of(inner), type(controller).__name__.lower(): own}


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value


def _number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def linear_verdict(controller: Controller, model: PayloadModel) -> dict[str, Any]:
    """stable_linear, gain_margin and phase_margin_deg of `controller` on `model`'s G_L."""
    try:
        analysis = analyse_loop(controller, model)
    except NoLinearForm:
        return {"stable_linear": None, "gain_margin": None, "phase_margin_deg": None}
    return {
        "stable_linear": analysis.stable,
        "gain_margin": _rounded(analysis.gain_margin),
        "phase_margin_deg": _rounded(analysis.phase_margin_deg),
    }


def _rounded(value: float) -> float | None:
    return float(f"{value:.{MARGIN_DIGITS}g}") if math.isfinite(value) else None


@lru_cache(maxsize=256)
def _optimal_s(model: PayloadModel, step_deg: float) -> float:
    return time_optimal_move(model, math.radians(step_deg)).duration_s


def benchmark_metrics(
    result: SimulationResult,
    controller: Controller,
    model: PayloadModel,
    step_deg: float,
    calibration: SensorCalibration | None = None,
    linear: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The benchmark's metrics (`METRIC_KEYS`, see the module) of one step response of
    `step_deg` on a plant of `model` with `calibration` (default the simulator's);
    `linear`: `linear_verdict`'s answer where the caller has it already."""
    calibration = SensorCalibration() if calibration is None else calibration
    dt = float(result.t[1] - result.t[0]) if len(result.t) > 1 else controller.dt
    settle = float(result.metrics.settle_1deg_s)
    optimal = _optimal_s(model, float(step_deg))
    n_final = max(1, round(FINAL_WINDOW_S / dt))
    final_error = np.degrees(np.mean(result.reference[-n_final:] - result.angle[-n_final:]))
    window = result.second_strain[result.t >= optimal + RESIDUAL_DELAY_S - 0.5 * dt]
    residual = float(np.std(window)) if len(window) >= 2 else None
    strains = np.stack([result.base_strain, result.second_strain], axis=-1)
    channels = [BASE_STRAIN, SECOND_STRAIN]
    volts = strains * calibration.gains[channels] + calibration.offsets[channels]
    codes = adc_code(volts)
    clipped = np.any((codes == 0) | (codes == 2**ADC_BITS - 1), axis=-1)
    if linear is None:
        linear = linear_verdict(controller, model)
    return {
        "settle_1deg_s": _number(settle),
        "settle_ratio_to_optimal": _number(settle / optimal),
        "overshoot": float(result.metrics.overshoot),
        "final_error_deg": float(final_error),
        "second_strain_residual_rms_v": residual,
        "peak_current_a": float(result.metrics.peak_current_a),
        "adc_saturated_ticks": int(np.count_nonzero(clipped)),
        **linear,
    }


def _response(result: SimulationResult) -> dict[str, list[float]]:
    stride = max(1, math.ceil(len(result.t) / RESPONSE_POINTS))
    return {
        "t": result.t[::stride].tolist(),
        "angle_deg": np.degrees(result.angle[::stride]).tolist(),
    }


@lru_cache(maxsize=256)
def _linear_cached(
    controller: str, gains_json: str, design: PayloadModel, model: PayloadModel
) -> dict[str, Any]:
    """`linear_verdict` of the controller built on `design`, on `model` (cached: the steps
    and seeds of a payload share one analysis)."""
    built = build_controller(controller, json.loads(gains_json), model=design)
    return linear_verdict(built, model)


def _run(
    controller: str,
    payload_g: int,
    step_deg: float,
    seed: int,
    duration_s: float,
    gains: dict[str, Any] | None,
    plant_model: PayloadModel,
    options: PlantOptions,
    responses: bool,
) -> dict[str, Any]:
    """One row on a plant of `plant_model` with `options`; the controller is designed on the
    payload's thesis model whatever the plant."""
    design = payload_model(payload_g)
    built = build_controller(controller, gains, model=design)
    plant = Plant(plant_model, options=options, seed=seed)
    result = simulate(plant, built, Reference("step", step_deg), duration_s)
    gains_json = json.dumps(gains or {}, sort_keys=True)
    linear = _linear_cached(controller, gains_json, design, plant_model)
    row = {
        "controller": controller,
        "payload_g": payload_g,
        "step_deg": float(step_deg),
        **benchmark_metrics(result, built, plant_model, step_deg, options.calibration, linear),
        "gains": gains_of(built),
        "seed": seed,
    }
    if responses:
        row["response"] = _response(result)
    return row


def benchmark_row(
    controller: str,
    payload_g: int,
    step_deg: float,
    seed: int,
    duration_s: float = 10.0,
    responses: bool = False,
    gains: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One benchmark row (with its "seed", and its decimated "response" if `responses`): a
    top-level function of plain arguments, for any executor."""
    return _run(
        controller,
        payload_g,
        step_deg,
        seed,
        duration_s,
        gains,
        payload_model(payload_g),
        PlantOptions(),
        responses,
    )


def _mean(values: list[Any]) -> Any:
    """The mean over seeds; None if any seed has None (never settled, not analysable), a
    bool if all agree."""
    if any(v is None for v in values):
        return None
    if all(isinstance(v, bool) for v in values):
        return values[0] if len(set(values)) == 1 else None
    return float(np.mean(values))


def combine_rows(
    rows: Iterable[dict[str, Any]], payloads: Sequence[int], steps_deg: Sequence[float]
) -> dict[str, Any]:
    """The benchmark's JSON from `benchmark_row`s: one row per controller, payload and step
    (in the order first met), its metrics the mean over its seeds ("seeds": N when N > 1);
    "responses" (the first seed's) when the rows carry them."""
    groups: dict[tuple, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault((row["controller"], row["payload_g"], row["step_deg"]), []).append(row)
    out_rows = []
    responses: dict[str, dict[str, dict[str, Any]]] = {}
    for (controller, payload_g, step_deg), group in groups.items():
        first = group[0]
        row = {k: v for k, v in first.items() if k not in ("seed", "response")}
        if len(group) > 1:
            for key in METRIC_KEYS:
                if key not in LINEAR_KEYS:  # the linear analysis has no noise: the first's
                    row[key] = _mean([g[key] for g in group])
            row["seeds"] = len(group)
        out_rows.append(row)
        if "response" in first:
            by_step = responses.setdefault(f"{payload_g:g}", {}).setdefault(f"{step_deg:g}", {})
            by_step[controller] = first["response"]
    data: dict[str, Any] = {
        "time_optimal_s": time_optimal_table(payloads, steps_deg),
        "rows": out_rows,
    }
    if responses:
        data["responses"] = responses
    return data


def _checked_grid(
    payloads: Sequence[int],
    steps_deg: Sequence[float],
    seeds: int,
    controllers: Sequence[str],
    duration_s: float,
) -> None:
    for p in payloads:
        payload_model(p)
    for s in steps_deg:
        if not math.isfinite(s) or s == 0.0:
            raise ValueError(f"step must be finite and non-zero, got {s!r} deg")
    if not isinstance(seeds, int) or seeds < 1:
        raise ValueError(f"seeds must be a positive integer, got {seeds!r}")
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown:
        raise ValueError(f"unknown controller {unknown[0]!r} (known: {', '.join(CONTROLLERS)})")
    if not 0.0 < duration_s < math.inf:
        raise ValueError(f"duration must be positive and finite, got {duration_s!r}")


def benchmark_grid(
    payloads: Sequence[int] = BENCHMARK_PAYLOADS,
    steps_deg: Sequence[float] = BENCHMARK_STEPS_DEG,
    seeds: int = 1,
    controllers: Sequence[str] | None = None,
    duration_s: float = 10.0,
    responses: bool = False,
) -> list[tuple]:
    """The `benchmark_row` arguments of a benchmark, one tuple per row and seed (seeds
    0 … seeds - 1): the tasks of a job (`Jobs.submit`) or of `run_benchmark`."""
    controllers = CONTROLLERS if controllers is None else tuple(controllers)
    _checked_grid(payloads, steps_deg, seeds, controllers, duration_s)
    return [
        (c, p, float(s), k, duration_s, responses)
        for c in controllers
        for p in payloads
        for s in steps_deg
        for k in range(seeds)
    ]


def benchmark_job(
    payloads: Sequence[int] = BENCHMARK_PAYLOADS,
    steps_deg: Sequence[float] = BENCHMARK_STEPS_DEG,
    seeds: int = 1,
    controllers: Sequence[str] | None = None,
    duration_s: float = 10.0,
    responses: bool = False,
) -> tuple[list[tuple[Callable[..., Any], tuple]], Callable[[list[Any]], dict[str, Any]]]:
    """The benchmark as a job of the app's pool (`Jobs.submit(kind, parts, combine)`): one
    `benchmark_row` part per row and seed, and the picklable `combine_rows` that makes the
    benchmark's JSON of their results."""
    payloads, steps_deg = tuple(payloads), tuple(float(s) for s in steps_deg)
    grid = benchmark_grid(payloads, steps_deg, seeds, controllers, duration_s, responses)
    combine = functools.partial(combine_rows, payloads=payloads, steps_deg=steps_deg)
    return [(benchmark_row, args) for args in grid], combine


def run_benchmark(
    payloads: Sequence[int] = BENCHMARK_PAYLOADS,
    steps_deg: Sequence[float] = BENCHMARK_STEPS_DEG,
    seeds: int = 1,
    controllers: Sequence[str] | None = None,
    executor: Executor | None = None,
    duration_s: float = 10.0,
    responses: bool = False,
    robustness_draws: int = 0,
    robustness_controller: str | None = None,
    robustness_seed: int = 0,
) -> dict[str, Any]:
    """The benchmark's JSON (`combine_rows`), its rows computed by `executor` (None: one of
    `executor_from()`'s, shut down at the end); with `robustness_draws` > 0 also
    "robustness" (`robustness` of `robustness_controller`, default the first controller,
    on the same payloads, 100 deg steps)."""
    payloads, steps_deg = tuple(payloads), tuple(float(s) for s in steps_deg)
    grid = benchmark_grid(payloads, steps_deg, seeds, controllers, duration_s, responses)
    chosen = robustness_controller or grid[0][0]
    if robustness_draws and chosen not in CONTROLLERS:
        raise ValueError(f"unknown controller {chosen!r} (known: {', '.join(CONTROLLERS)})")
    own = executor is None
    pool = executor_from(None) if executor is None else executor
    try:
        rows = list(pool.map(benchmark_row, *zip(*grid, strict=True)))
        data = combine_rows(rows, payloads, steps_deg)
        if robustness_draws:
            data["robustness"] = robustness(
                chosen, payloads, robustness_draws, robustness_seed, pool, duration_s=duration_s
            )
        return data
    finally:
        if own:
            pool.shutdown()


# --- Targets and the Monte Carlo robustness study ----------------------

SETTLE_RATIO_TARGET = 1.34
OVERSHOOT_TARGET = 0.05
FINAL_ERROR_TARGET_DEG = 0.5
RESIDUAL_TARGET_FRACTION = 1.0 / 3.0
"""Of PIDP's second-strain residual RMS at 0 g (100 deg step, thesis gains)."""
GAIN_MARGIN_TARGET = 2.0
PHASE_MARGIN_TARGET_DEG = 40.0
TARGETS = (
    "settle",
    "overshoot",
    "final_error",
    "peak_current",
    "adc_saturation",
    "residual_vibration",
    "linear_margins",
)
TARGET_STEP_DEG = 100.0


def meets_targets(row: dict[str, Any], pidp_residual_0g_v: float | None) -> dict[str, bool]:
    """Which of the benchmark's targets a row (a 100 deg step) meets, by `TARGETS` name:
    settle within +-1 deg in at most 1.34x the physical limit, overshoot <= 5 %,
    |final error| <= 0.5 deg, peak current <= 5 A, no A/D saturation, second-strain residual
    RMS <= 1/3 of PIDP's at 0 g, stable on the linear model with gain margin >= 2 and phase
    margin >= 40 deg. What cannot be shown (never settled, no residual window, no linear
    form) is not met. A null margin of a stable loop is an infinite one (met)."""
    ratio = row["settle_ratio_to_optimal"]
    residual = row["second_strain_residual_rms_v"]
    gm, pm = row["gain_margin"], row["phase_margin_deg"]
    return {
        "settle": ratio is not None and ratio <= SETTLE_RATIO_TARGET,
        "overshoot": row["overshoot"] <= OVERSHOOT_TARGET,
        "final_error": abs(row["final_error_deg"]) <= FINAL_ERROR_TARGET_DEG,
        "peak_current": row["peak_current_a"] <= MOTOR_CURRENT_LIMIT_A * (1.0 + 1e-9),
        "adc_saturation": row["adc_saturated_ticks"] == 0,
        "residual_vibration": residual is not None
        and pidp_residual_0g_v is not None
        and residual <= RESIDUAL_TARGET_FRACTION * pidp_residual_0g_v,
        "linear_margins": row["stable_linear"] is True
        and (gm is None or gm >= GAIN_MARGIN_TARGET)
        and (pm is None or pm >= PHASE_MARGIN_TARGET_DEG),
    }


FREQUENCY_SPREAD = 0.10
DAMPING_SPREAD = 0.30
FRICTION_SPREAD = 0.30
BACKLASH_MAX_DEG = 4.0


@dataclass(frozen=True)
class Uncertainty:
    """One draw of model uncertainty: the plant's model and options, and what was drawn."""

    model: PayloadModel
    options: PlantOptions
    frequency_factors: tuple[float, ...]
    damping_factors: tuple[float, ...]
    friction_factor: float
    backlash_deg: float
    noise_seed: int


def _scaled(mode: Mode, frequency: float, damping: float) -> Mode:
    return replace(
        mode,
        frequency_hz=float(mode.frequency_hz * frequency),
        damping=float(mode.damping * damping),
    )


def model_uncertainty(payload_g: int, seed: int, draw: int) -> Uncertainty:
    """Draw `draw` of study `seed` for a payload (the same numbers on any machine): every
    mode's frequency x U(0.9, 1.1) and damping x U(0.7, 1.3) - mode i of the base gauge
    and mode i of the second gauge are one beam mode and share its factors - the three
    friction levels together x U(0.7, 1.3), the backlash gap U(0, 4) deg (the gear film's
    tear opening capped at half the gap, as it must be below it; a zero gap: no backlash),
    and the sensor noise seed."""
    nominal = payload_model(payload_g)
    rng = np.random.default_rng([seed, payload_g, draw])
    n = max(len(nominal.base_modes), len(nominal.second_modes))
    f = rng.uniform(1.0 - FREQUENCY_SPREAD, 1.0 + FREQUENCY_SPREAD, n)
    z = rng.uniform(1.0 - DAMPING_SPREAD, 1.0 + DAMPING_SPREAD, n)
    friction_factor = float(rng.uniform(1.0 - FRICTION_SPREAD, 1.0 + FRICTION_SPREAD))
    gap = float(rng.uniform(0.0, BACKLASH_MAX_DEG))
    noise_seed = int(rng.integers(2**31))
    model = replace(
        nominal,
        base_modes=tuple(_scaled(m, f[i], z[i]) for i, m in enumerate(nominal.base_modes)),
        second_modes=tuple(_scaled(m, f[i], z[i]) for i, m in enumerate(nominal.second_modes)),
    )
    friction = replace(
        FRICTION,
        breakaway_a=FRICTION.breakaway_a * friction_factor,
        kinetic_a=FRICTION.kinetic_a * friction_factor,
        viscous_a_per_rad_s=FRICTION.viscous_a_per_rad_s * friction_factor,
    )
    options = PlantOptions(friction_params=friction)
    if gap > 0.0:
        film = replace(GEAR_FILM, break_deg=min(GEAR_FILM.break_deg, 0.5 * gap))
        options = replace(options, backlash_params=replace(BACKLASH, gap_deg=gap), film_params=film)
    else:
        options = replace(options, backlash=False)
    return Uncertainty(
        model, options, tuple(map(float, f)), tuple(map(float, z)), friction_factor, gap, noise_seed
    )


def robustness_row(
    controller: str,
    payload_g: int,
    seed: int,
    draw: int,
    duration_s: float = 10.0,
    gains: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """The 100 deg step row of draw `draw` (`model_uncertainty`): the controller designed
    on the payload's thesis model, the plant and the linear analysis on the drawn one."""
    u = model_uncertainty(payload_g, seed, draw)
    row = _run(
        controller,
        payload_g,
        TARGET_STEP_DEG,
        u.noise_seed,
        duration_s,
        gains,
        u.model,
        u.options,
        False,
    )
    return {**row, "draw": draw}


def robustness_job(
    controller: str,
    payloads: Sequence[int],
    draws: int,
    seed: int,
    gains: dict[str, Any] | None = None,
    duration_s: float = 10.0,
    pidp_residual_0g_v: float | None = None,
) -> tuple[list[tuple[Callable[..., Any], tuple]], Callable[[list[Any]], dict[str, Any]]]:
    """The robustness study as tasks of any executor or a job of the app's pool
    (`Jobs.submit`): PIDP's nominal 0 g row with seed `seed` (the residual target's
    reference; none when `pidp_residual_0g_v` is given), then one `robustness_row` part per
    payload and draw; and the picklable `combine_robustness` that makes the study's JSON of
    their results (in the order of the parts)."""
    payloads = tuple(payloads)
    _checked_grid(payloads, (TARGET_STEP_DEG,), 1, (controller,), duration_s)
    if not isinstance(draws, int) or isinstance(draws, bool) or draws < 1:
        raise ValueError(f"draws must be a positive integer, got {draws!r}")
    parts: list[tuple[Callable[..., Any], tuple]] = []
    if pidp_residual_0g_v is None:
        parts.append((benchmark_row, ("pidp", 0, TARGET_STEP_DEG, seed, duration_s)))
    parts += [
        (robustness_row, (controller, p, seed, k, duration_s, gains))
        for p in payloads
        for k in range(draws)
    ]
    combine = functools.partial(
        combine_robustness,
        controller=controller,
        payloads=payloads,
        draws=draws,
        seed=seed,
        duration_s=duration_s,
        pidp_residual_0g_v=pidp_residual_0g_v,
    )
    return parts, combine


def combine_robustness(
    results: Sequence[dict[str, Any]],
    controller: str,
    payloads: Sequence[int],
    draws: int,
    seed: int,
    duration_s: float,
    pidp_residual_0g_v: float | None = None,
) -> dict[str, Any]:
    """The study's JSON from the results of `robustness_job`'s parts (PIDP's reference row
    first unless `pidp_residual_0g_v` is given): per payload the share of draws meeting
    every target and each target's share (`meets_targets`)."""
    rows = list(results)
    if pidp_residual_0g_v is None:
        pidp_residual_0g_v = rows.pop(0)["second_strain_residual_rms_v"]
    result: dict[str, Any] = {}
    for p in payloads:
        met = [meets_targets(r, pidp_residual_0g_v) for r in rows if r["payload_g"] == p]
        result[f"{p:g}"] = {
            "share_meeting_targets": sum(all(m.values()) for m in met) / len(met),
            "per_target": {t: sum(m[t] for m in met) / len(met) for t in TARGETS},
        }
    return {
        "controller": controller,
        "draws": draws,
        "seed": seed,
        "step_deg": TARGET_STEP_DEG,
        "duration_s": duration_s,
        "pidp_second_strain_residual_rms_0g_v": pidp_residual_0g_v,
        "payloads": result,
    }


def robustness(
    controller: str,
    payloads: Sequence[int],
    draws: int,
    seed: int,
    executor: Executor | None = None,
    gains: dict[str, Any] | None = None,
    duration_s: float = 10.0,
    pidp_residual_0g_v: float | None = None,
) -> dict[str, Any]:
    """The share of `draws` draws of model uncertainty per payload on which `controller`
    meets every target, and each target's share (`meets_targets`; the residual target
    against PIDP's at 0 g on the nominal model with seed `seed`, computed unless given):
    `robustness_job`'s parts on `executor` (None: one of `executor_from()`'s, shut down at
    the end), combined."""
    parts, combine = robustness_job(
        controller, payloads, draws, seed, gains, duration_s, pidp_residual_0g_v
    )
    own = executor is None
    pool = executor_from(None) if executor is None else executor
    try:
        futures = [pool.submit(fn, *args) for fn, args in parts]
        results = [future.result() for future in futures]
    finally:
        if own:
            pool.shutdown()
    return combine(results)
