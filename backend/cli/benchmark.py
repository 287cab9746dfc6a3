"""`flexlab benchmark`: every controller against the physical limit."""

from __future__ import annotations

import argparse
import json
import sys
from typing import Any

from backend.cli.args import at_most, non_negative_int, non_zero_float, positive_float, positive_int
from backend.cli.simulate import MAX_DURATION_S
from backend.control.names import CONTROLLERS
from backend.simulation.executor import SCHEDULER_ENV, executor_from, scheduler_address
from hardware.params import PAYLOADS


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "benchmark",
        help="every controller on the full nonlinear model, against the time-optimal move",
        description="Step responses of every controller (thesis gains) on the full nonlinear"
        " model with noise, per payload and step; settling as a ratio to the time-optimal"
        " rest-to-rest move. Rows run in parallel on the local process pool, or on a Dask"
        f" cluster (--scheduler, or ${SCHEDULER_ENV}).",
    )
    p.add_argument(
        "--payload",
        type=int,
        nargs="+",
        choices=sorted(PAYLOADS),
        default=None,
        metavar="P",
        help="tip payloads [g] (default: 0 75 150 380)",
    )
    p.add_argument(
        "--step-deg",
        type=non_zero_float,
        nargs="+",
        default=None,
        metavar="S",
        help="step sizes [deg] (default: 30 100)",
    )
    p.add_argument(
        "--controller",
        nargs="+",
        choices=CONTROLLERS,
        default=None,
        metavar="NAME",
        help=f"controllers (default: all of {', '.join(CONTROLLERS)})",
    )
    p.add_argument(
        "--seeds", type=positive_int, default=1, help="noise seeds 0..N-1 per row (mean)"
    )
    p.add_argument(
        "--duration",
        type=at_most(positive_float, MAX_DURATION_S),
        default=10.0,
        help="run length [s]",
    )
    p.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help=f"Dask scheduler address (default ${SCHEDULER_ENV}; unset: the local pool)",
    )
    p.add_argument(
        "--workers",
        type=positive_int,
        default=None,
        help="local pool processes (default: CPUs - 1)",
    )
    p.add_argument(
        "--robustness-draws",
        type=non_negative_int,
        default=0,
        metavar="N",
        help="Monte Carlo draws of model uncertainty per payload (0: no robustness study)",
    )
    p.add_argument(
        "--robustness-controller",
        choices=CONTROLLERS,
        default=None,
        metavar="NAME",
        help="the controller of the robustness study (default: the first --controller)",
    )
    p.add_argument("--robustness-seed", type=non_negative_int, default=0, help="its seed")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _shown(value: Any, fmt: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return format(value, fmt)


COLUMNS = (
    ("controller", "controller", "10s"),
    ("payload_g", "g", "4d"),
    ("step_deg", "step", "5g"),
    ("settle_1deg_s", "settle s", ".2f"),
    ("settle_ratio_to_optimal", "ratio", ".2f"),
    ("overshoot", "overshoot", ".1%"),
    ("final_error_deg", "final deg", ".2f"),
    ("second_strain_residual_rms_v", "resid V", ".4f"),
    ("peak_current_a", "peak A", ".2f"),
    ("adc_saturated_ticks", "A/D sat", "g"),
    ("stable_linear", "stable", ""),
    ("gain_margin", "GM", ".2f"),
    ("phase_margin_deg", "PM deg", ".1f"),
)


def print_table(data: dict[str, Any], out: Any = None) -> None:
    """The benchmark as a table: the physical limits, one line per row, the robustness."""
    out = sys.stdout if out is None else out
    print("time-optimal move [s]:", file=out)
    for payload, steps in data["time_optimal_s"].items():
        shown = ", ".join(f"{s} deg {v:.3f}" for s, v in steps.items())
        print(f"  {payload:>4s} g: {shown}", file=out)
    widths = [max(len(title), 9 if key != "controller" else 10) for key, title, _ in COLUMNS]
    print("  ".join(t.rjust(w) for (_, t, _), w in zip(COLUMNS, widths, strict=True)), file=out)
    for row in data["rows"]:
        cells = [_shown(row[k], fmt) for k, _, fmt in COLUMNS]
        print("  ".join(c.rjust(w) for c, w in zip(cells, widths, strict=True)), file=out)
    robust = data.get("robustness")
    if robust:
        print(
            f"robustness of {robust['controller']} over {robust['draws']} draws"
            " (share meeting every target; per target):",
            file=out,
        )
        for payload, share in robust["payloads"].items():
            per = ", ".join(f"{k} {v:.0%}" for k, v in share["per_target"].items())
            print(f"  {payload:>4s} g: {share['share_meeting_targets']:.0%} ({per})", file=out)


def run(args: argparse.Namespace) -> int:
    from backend.simulation.benchmark import BENCHMARK_PAYLOADS, BENCHMARK_STEPS_DEG, run_benchmark

    address = scheduler_address(args.scheduler)
    try:
        executor = executor_from(address, args.workers)
    except (OSError, ValueError) as exc:
        print(f"flexlab benchmark: error: --scheduler {address}: {exc}", file=sys.stderr)
        return 2
    try:
        data = run_benchmark(
            payloads=args.payload or BENCHMARK_PAYLOADS,
            steps_deg=args.step_deg or BENCHMARK_STEPS_DEG,
            seeds=args.seeds,
            controllers=args.controller,
            executor=executor,
            duration_s=args.duration,
            robustness_draws=args.robustness_draws,
            robustness_controller=args.robustness_controller,
            robustness_seed=args.robustness_seed,
        )
    finally:
        executor.shutdown()
    if args.json:
        print(json.dumps(data))
    else:
        print_table(data)
    return 0
