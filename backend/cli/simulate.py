"""`flexlab simulate`: one offline closed-loop step response on the thesis model."""

from __future__ import annotations

import argparse
import contextlib
import json
import math
from typing import TYPE_CHECKING, Any, TextIO

from backend.cli.args import at_most, non_negative_int, non_zero_float, positive_float
from backend.cli.gains import add_gain_arguments, controller_from_args
from backend.control.names import CONTROLLERS
from hardware.params import GEAR_MODELS, PAYLOADS, payload_model

if TYPE_CHECKING:
    import numpy as np

    from backend.control.base import Controller
    from backend.simulation.runner import SimulationResult
    from hardware.plant import PlantOptions


def add_plant_arguments(p: argparse.ArgumentParser) -> None:
    """Flags that choose the plant: payload, nonlinearities, noise seed."""
    p.add_argument(
        "--payload", type=int, choices=sorted(PAYLOADS), default=0, help="tip payload [g]"
    )
    p.add_argument("--no-friction", action="store_true", help="switch Coulomb friction off")
    p.add_argument("--no-backlash", action="store_true", help="switch gear backlash off")
    p.add_argument(
        "--gear-model",
        choices=GEAR_MODELS,
        default=GEAR_MODELS[0],
        help="backlash mechanism: lubricated (a film holds a loaded flank, the default) or"
        " rigid (the thesis's Eq 2-20...2-23 alone)",
    )
    p.add_argument("--no-noise", action="store_true", help="switch sensor noise off")
    p.add_argument("--seed", type=non_negative_int, default=0, help="sensor noise seed")


def add_controller_arguments(p: argparse.ArgumentParser) -> None:
    """The controller and its gains (unset gains: the controller's thesis values)."""
    add_gain_arguments(p, CONTROLLERS)


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("simulate", help="simulate a closed-loop step response offline")
    add_plant_arguments(p)
    add_controller_arguments(p)
    add_run_arguments(p)
    return p


MAX_DURATION_S = 3600.0
"""Longest run (one hour, as the API's runs): 1.2 M ticks, 25 s offline and 0.35 GB measured."""


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    """The step, the run length and the output flags."""
    p.add_argument("--step-deg", type=non_zero_float, default=100.0, help="step size [deg]")
    p.add_argument(
        "--duration",
        type=at_most(positive_float, MAX_DURATION_S),
        default=10.0,
        help=f"run length [s], at most {MAX_DURATION_S:g}",
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument("--csv", metavar="FILE", help="write the signals to FILE")


def plant_options(args: argparse.Namespace) -> PlantOptions:
    from hardware.plant import PlantOptions

    return PlantOptions(
        friction=not args.no_friction,
        backlash=not args.no_backlash,
        noise=not args.no_noise,
        gear_model=args.gear_model,
    )


def build_controller(args: argparse.Namespace) -> Controller:
    return controller_from_args(args, payload_model(args.payload))


def _csv_error(path: str, exc: OSError) -> OSError:
    return OSError(f"--csv {path}: {exc.strerror or exc}")


def open_csv(path: str | None) -> contextlib.AbstractContextManager[TextIO | None]:
    """The --csv file opened before the run, so an unwritable path fails at once."""
    if path is None:
        return contextlib.nullcontext()
    try:
        return open(path, "w", newline="")
    except OSError as exc:
        raise _csv_error(path, exc) from None


def write_csv(target: str | TextIO, table: np.ndarray) -> None:
    """A run's (T, 7) signals in `COLUMNS` order, SI units, one row per tick, to a path or
    an open file; a write error is an OSError naming --csv."""
    import numpy as np

    from backend.simulation.runner import COLUMNS

    try:
        np.savetxt(target, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")
    except OSError as exc:
        raise _csv_error(getattr(target, "name", target), exc) from None


def report(args: argparse.Namespace, controller: Controller, result: SimulationResult) -> dict:
    """The run's options, the step metrics and the benchmark's (`benchmark_metrics`: a
    `flexlab benchmark` row of the same options has the same numbers)."""
    from backend.simulation.benchmark import benchmark_metrics, gains_of

    model = payload_model(args.payload)
    calibration = plant_options(args).calibration
    return {
        "payload_g": args.payload,
        "controller": controller.name,
        "gains": gains_of(controller),
        "step_deg": args.step_deg,
        "duration_s": args.duration,
        "friction": not args.no_friction,
        "backlash": not args.no_backlash,
        "gear_model": args.gear_model,
        "noise": not args.no_noise,
        "seed": args.seed,
        **result.metrics.as_dict(),
        **benchmark_metrics(result, controller, model, args.step_deg, calibration),
    }


def print_report(data: dict, as_json: bool) -> None:
    if as_json:
        print(json.dumps(data))
        return
    for key, value in data.items():
        if isinstance(value, float):
            value = f"{value:.6g}" if math.isfinite(value) else "never"
        print(f"{key:32s} {value}")


def run(args: argparse.Namespace) -> int:
    from backend.simulation.reference import Reference
    from backend.simulation.runner import simulate
    from hardware.plant import Plant

    plant = Plant(args.payload, options=plant_options(args), seed=args.seed)
    controller = build_controller(args)
    with open_csv(args.csv) as csv_file:
        result = simulate(plant, controller, Reference("step", args.step_deg), args.duration)
        if csv_file is not None:
            write_csv(csv_file, result.table())
    print_report(report(args, controller, result), args.json)
    return 0
