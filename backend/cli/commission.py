"""`flexlab commission --simulate`: the whole commissioning on the simulator.

The payload is given to the simulator only (`SimulatedRig`); the procedure
(`backend.app.commissioning.procedure.run_commissioning`) identifies friction, G_1 and the
strain modes, assembles the model, designs the controller and verifies it, as the server
does on a rig (`POST /api/commissioning`). `--json` prints the result with `model` (G_R,
the modes, the friction), `controller`, `verification` (the benchmark's metrics of the
predicted and the measured run), `agreement` and `rig_time_s`; a failed procedure exits
with status 1 and its reason.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Any

from backend.cli.args import non_negative_int
from hardware.params import PAYLOADS

NO_RIG = "commissioning a rig runs in the server: POST /api/commissioning"


def step_deg(text: str) -> float:
    """A verification step [deg]: finite, 5 <= |x| <= 120."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(value) and 5.0 <= abs(value) <= 120.0):
        raise argparse.ArgumentTypeError(f"must be within 5..120 deg in size, got {text}")
    return value


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "commission",
        help="identify, design and verify in one procedure (on the simulator)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="run on the simulator (the only rig the command line has)",
    )
    p.add_argument(
        "--payload",
        type=int,
        choices=sorted(PAYLOADS),
        default=0,
        metavar="G",
        help=f"the simulated tip payload [g], one of {', '.join(map(str, PAYLOADS))}; the"
        " procedure is not told it",
    )
    p.add_argument("--seed", type=non_negative_int, default=0, help="sensor noise seed")
    p.add_argument(
        "--verify-step-deg",
        type=step_deg,
        default=100.0,
        metavar="DEG",
        help="the verification step [deg] (5..120 in size, default 100)",
    )
    p.add_argument(
        "--label", default="simulated rig", help="the payload label the procedure is given"
    )
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    return p


def cli_result(outcome: dict[str, Any]) -> dict[str, Any]:
    """run_commissioning's result with the command line's keys: model (G_R, the modes, the
    friction), controller, verification {predicted, measured} (metrics only), agreement."""
    results = outcome["results"]

    def metrics(key: str) -> dict[str, Any] | None:
        found = results.get(key)
        return None if found is None else {k: v for k, v in found.items() if k != "signals"}

    return {
        "status": outcome["status"],
        "step": outcome["step"],
        "reason": outcome["reason"],
        "rig_time_s": outcome["rig_time_s"],
        "model": results.get("model"),
        "payload_estimate_g": results.get("payload_estimate_g"),
        "controller": results.get("controller"),
        "verification": {"predicted": metrics("predicted"), "measured": metrics("measured")},
        "agreement": results.get("agreement"),
        "time_optimal_s": results.get("time_optimal_s"),
        "friction": results.get("friction"),
        "steps": results.get("steps"),
        "results": results,
        "plant_model": outcome["model"],
    }


def _summary(result: dict[str, Any]) -> str:
    from backend.app.commissioning.procedure import STEPS

    lines = [f"commissioning {result['status']} (rig time {result['rig_time_s']:.1f} s)"]
    for step in STEPS:
        entry = (result["steps"] or {}).get(step)
        if entry is not None:
            lines.append(f"  {step:<13} {entry['status']:<10} {entry['rig_time_s']:6.1f} s")
    model = result["model"]
    if model is not None:
        g = model["G_R"]
        lines.append(
            f"G_R = {g['b1']:.4f} / (s (s^2 + {g['a2']:.4f} s + {g['a3']:.4f}))"
            f"  (payload about {result['payload_estimate_g']:.0f} g)"
        )
        f = model["friction"]
        lines.append(
            f"friction: breakaway {f['breakaway_a']:.3f} A, kinetic {f['kinetic_a']:.3f} A"
        )
        for key in ("base_modes", "second_modes"):
            modes = ", ".join(
                f"{m['frequency_hz']:.2f} Hz z {m['damping']:.3f} A {m['gain']:+.3f}"
                for m in model[key]
            )
            lines.append(f"{key.replace('_', ' ')}: {modes}")
    if result["controller"] is not None:
        c = result["controller"]
        lines.append(f"controller: {c['type']} ({c['preflight']['verdict']})")
    for key in ("predicted", "measured"):
        m = result["verification"][key]
        if m is not None:
            settle = m["settle_1deg_s"]
            lines.append(
                f"{key:<9}: settle {'-' if settle is None else f'{settle:.2f} s'},"
                f" overshoot {100 * m['overshoot']:.1f} %, final error"
                f" {m['final_error_deg']:+.2f} deg, peak {m['peak_current_a']:.2f} A"
            )
    if result["agreement"] is not None:
        a = result["agreement"]
        lines.append(
            f"agreement: angle RMS {a['angle_rms_deg']:.2f} deg, max {a['angle_max_deg']:.2f}"
            f" deg ({'within' if a['within_target'] else 'beyond'} the 2 deg target)"
        )
    if result["reason"]:
        lines.append(f"reason: {result['reason']}")
    return "\n".join(lines)


def run(args: argparse.Namespace) -> int:
    if not args.simulate:
        print(f"flexlab commission: error: {NO_RIG}", file=sys.stderr)
        return 2
    from backend.app.commissioning.procedure import CommissioningRequest, run_commissioning
    from backend.app.commissioning.simulated_rig import SimulatedRig

    request = CommissioningRequest(args.label, args.verify_step_deg)
    rig = SimulatedRig(args.payload, args.seed)
    result = cli_result(run_commissioning(rig, request, lambda *_: None))
    print(json.dumps(result) if args.json else _summary(result))
    if result["status"] != "completed":
        print(
            f"flexlab commission: {result['status']} at {result['step']}: {result['reason']}",
            file=sys.stderr,
        )
        return 1
    return 0
