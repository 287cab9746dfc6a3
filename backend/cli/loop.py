"""`flexlab loop`: one step-response run on the real-time loop, in the hardware worker."""

from __future__ import annotations

import argparse
import dataclasses
import sys
from typing import TYPE_CHECKING, Any

from backend.cli.gains import controller_from_args, gains_from_args
from backend.cli.serve import HARDWARE, load_settings
from backend.cli.simulate import (
    add_controller_arguments,
    add_plant_arguments,
    add_run_arguments,
    plant_options,
    print_report,
    write_csv,
)
from hardware.params import payload_model

if TYPE_CHECKING:
    from backend.control.base import Controller
    from backend.worker import WorkerConfig
    from backend.worker.recorder import RunRecord

TIMING_KEYS = ("lateness_p50_ms", "lateness_p99_ms", "lateness_max_ms", "overruns", "ticks")
RUN_MARGIN_S = 30.0
"""How much longer than --duration the run may take (start-up, a loaded machine) before
the command gives up."""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("loop", help="run a step response on the real-time loop")
    p.add_argument("--backend", choices=HARDWARE, default="sim", help="DAQ backend")
    add_plant_arguments(p)
    add_controller_arguments(p)
    add_run_arguments(p)
    return p


def worker_config(args: argparse.Namespace) -> WorkerConfig:
    """The DAQ as the server configures it (`FLEXLAB_*` settings, `--backend` as
    FLEXLAB_HARDWARE); the plant flags apply to the simulated backends."""
    from hardware.daq import SimConfig

    settings = load_settings({"hardware": args.backend})
    daq = settings.daq_config()
    options = dataclasses.replace(plant_options(args), calibration=daq.calibration)
    sim = SimConfig(payload_g=args.payload, seed=args.seed, plant_options=options)
    # The loop's safety settings (watchdogs, hold) as the server's too.
    return dataclasses.replace(settings.worker_config(), daq=dataclasses.replace(daq, sim=sim))


def report(args: argparse.Namespace, controller: Controller, record: RunRecord) -> dict:
    from backend.simulation.benchmark import gains_of
    from backend.simulation.metrics import step_metrics
    from backend.worker import WorkerConfig

    dt = WorkerConfig().period_s
    metrics = step_metrics(
        dt,
        record.signal("reference"),
        record.signal("angle"),
        record.signal("effort"),
        record.signal("base_strain"),
        record.signal("second_strain"),
    )[0]
    return {
        "backend": args.backend,
        "payload_g": args.payload,
        "controller": record.controller,
        "gains": gains_of(controller),  # the gains in effect, defaults included
        "step_deg": args.step_deg,
        "duration_s": args.duration,
        "status": record.status,
        "reason": record.reason,
        **metrics.as_dict(),
        "timing": {key: record.timing[key] for key in TIMING_KEYS},
    }


def run(args: argparse.Namespace) -> int:
    from backend.simulation.reference import Reference
    from backend.worker import HardwareWorker, SelectController, WorkerStartupError

    config = worker_config(args)
    refusal = Reference("step", args.step_deg).limit_refusal(config.angle_limits_rad)
    if refusal is not None:
        print(f"flexlab loop: error: --step-deg: {refusal}", file=sys.stderr)
        return 2
    controller = controller_from_args(args, payload_model(args.payload))  # bad gain: its flag
    gains = gains_from_args(args)
    if gains.get("shaper", "none") != "none":  # shaped on --payload's modes, as simulate
        gains.setdefault("shaper_payload", args.payload)
    select = SelectController(args.controller, gains)
    worker = HardwareWorker(config)
    try:
        worker.start()
    except WorkerStartupError as exc:
        print(
            f"flexlab loop: error: the {args.backend} backend cannot start: {exc}", file=sys.stderr
        )
        return 1
    try:
        worker.command(select)
        run_id = worker.start_run(Reference("step", args.step_deg), duration_s=args.duration)
        record = worker.wait_for_run(run_id, timeout_s=args.duration + RUN_MARGIN_S)
    finally:
        worker.stop()
    if args.csv:
        write_csv(args.csv, record.table())
    print_report(report(args, controller, record), args.json)
    if record.status != "completed":
        print(f"flexlab loop: error: the run was {record.status}: {record.reason}", file=sys.stderr)
        return 1
    return 0
