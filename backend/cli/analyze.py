"""`flexlab analyze`: margins, closed-loop poles and beam-mode damping of a linear loop."""

from __future__ import annotations

import argparse
import json
import math
from typing import Any

from backend.cli.gains import add_gain_arguments, controller_from_args
from hardware.params import PAYLOADS, payload_model

CONTROLLERS = ("pd", "pidp", "lqr", "lqg")


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("analyze", help="frequency analysis of the loop broken at the plant input")
    p.add_argument(
        "--payload", type=int, choices=sorted(PAYLOADS), default=0, help="tip payload [g]"
    )
    add_gain_arguments(p, CONTROLLERS)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def _number(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def run(args: argparse.Namespace) -> int:
    from backend.design.frequency import analyse_loop

    model = payload_model(args.payload)
    result = analyse_loop(controller_from_args(args, model), model)
    data = {
        "stable": result.stable,
        "gain_margin": _number(result.gain_margin),
        "phase_margin_deg": _number(result.phase_margin_deg),
        "closed_loop_poles": [[float(p.real), float(p.imag)] for p in result.closed_loop_poles],
        "mode_damping": [
            {"frequency_hz": m.frequency_hz, "damping": m.damping} for m in result.mode_damping
        ],
    }
    if args.json:
        print(json.dumps(data))
        return 0
    print(f"stable            {result.stable}")
    print(f"gain margin       {result.gain_margin:.4g} at {result.phase_crossover_hz:.4g} Hz")
    print(
        f"phase margin      {result.phase_margin_deg:.4g} deg at {result.gain_crossover_hz:.4g} Hz"
    )
    print(f"stability margin  {result.stability_margin:.4g}")
    print(f"largest |pole|    {max(abs(result.closed_loop_poles)):.6f}")
    for m in result.mode_damping:
        print(f"beam mode         {m.frequency_hz:7.3f} Hz  damping {m.damping:.4f}")
    return 0
