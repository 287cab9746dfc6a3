"""`flexlab design pd|lqr`: the thesis's PD gain search (Sec 3.1) and LQR design (Sec 4.1)."""

from __future__ import annotations

import argparse
import json
import os
from typing import TYPE_CHECKING, Any

from backend.cli.args import at_most, finite_float, non_negative_int, non_zero_float, positive_float
from backend.simulation.executor import SCHEDULER_ENV, executor_from, scheduler_address
from hardware.params import MOTOR_CURRENT_LIMIT_A, PAYLOADS, SAMPLE_PERIOD_S, payload_model

if TYPE_CHECKING:
    import numpy as np

MAX_GRID = 100
"""Points per gain axis at most (as the API's pd-surface): 10 000 runs, ~12 s linear."""


def _grid_size(text: str) -> int:
    value = at_most(non_negative_int, MAX_GRID)(text)
    if value < 2:
        raise argparse.ArgumentTypeError(f"must be at least 2, got {text!r}")
    return value


def _numbers(text: str) -> list[float]:
    try:
        return [finite_float(t) for t in text.split(",")]
    except argparse.ArgumentTypeError as exc:
        raise argparse.ArgumentTypeError(f"comma-separated numbers expected: {exc}") from None


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser("design", help="optimise PD gains or design the LQR")
    kinds = p.add_subparsers(dest="kind", required=True, metavar="KIND")
    pd = kinds.add_parser("pd", help="global PD search: F = IAE + penalties (Eq 3-1)")
    lqr = kinds.add_parser("lqr", help="discrete LQR on the nine-state model of Eq 4-3")
    for q in (pd, lqr):
        q.add_argument("--payload", type=int, choices=sorted(PAYLOADS), default=0)
        q.add_argument("--json", action="store_true", help="print one JSON object")
    pd.add_argument("--step-deg", type=non_zero_float, default=100.0, help="step size [deg]")
    pd.add_argument("--linear", action="store_true", help="linear model only (no friction…)")
    pd.add_argument("--current-limit-a", type=positive_float, default=MOTOR_CURRENT_LIMIT_A)
    pd.add_argument(
        "--grid", type=_grid_size, default=50, help=f"points per gain axis, 2 to {MAX_GRID}"
    )
    pd.add_argument(
        "--scheduler",
        default=None,
        metavar="ADDRESS",
        help=f"run the grid on this Dask scheduler (default ${SCHEDULER_ENV}; unset: locally)",
    )
    pd.add_argument("--kp-max", type=positive_float, default=5.0, help="grid end [A/rad]")
    pd.add_argument("--kd-max", type=positive_float, default=3.0, help="grid end [A s/rad]")
    lqr.add_argument("--ts", type=positive_float, default=SAMPLE_PERIOD_S, help="period [s]")
    lqr.add_argument(
        "--q", type=_numbers, help="Q: 9 diagonal or 81 row-major numbers (default Eq 4-4)"
    )
    lqr.add_argument("--r", type=positive_float, help="R (default Eq 4-4)")
    return p


def _q_matrix(values: list[float] | None) -> np.ndarray:
    import numpy as np

    from backend.control.lqr import N_STATES, THESIS_Q

    if values is None:
        return THESIS_Q
    if len(values) == N_STATES:
        return np.diag(values)
    if len(values) == N_STATES**2:
        return np.reshape(values, (N_STATES, N_STATES))
    raise ValueError(f"--q needs {N_STATES} or {N_STATES**2} numbers, got {len(values)}")


def run(args: argparse.Namespace) -> int:
    from backend.control.lqr import THESIS_R, design_lqr
    from backend.design.pd_gains import LINEAR, NONLINEAR, gain_axis, optimise_pd

    model = payload_model(args.payload)
    if args.kind == "lqr":
        Q = _q_matrix(args.q)
        R = THESIS_R if args.r is None else [[args.r]]
        try:
            design = design_lqr(model, Q, R, args.ts)
        except ValueError as exc:
            raise ValueError(f"--q: {exc}") from None
        R_value = float(design.R[0, 0])
        data: dict = {"K": design.K.tolist(), "dt": args.ts, "Q": design.Q.tolist(), "R": R_value}
    else:
        address = scheduler_address(args.scheduler)
        try:
            executor = executor_from(address) if address else None
        except (OSError, ValueError) as exc:
            raise ValueError(f"--scheduler {address}: {exc}") from None
        try:
            surface = optimise_pd(
                model,
                args.step_deg,
                kp=gain_axis(args.kp_max, args.grid),
                kd=gain_axis(args.kd_max, args.grid),
                options=LINEAR if args.linear else NONLINEAR,
                current_limit_a=args.current_limit_a,
                workers=min(2, os.cpu_count() or 1),
                executor=executor,
            )
        finally:
            if executor is not None:
                executor.shutdown()
        if surface.best is None:
            raise ValueError("no feasible gains on the grid (raise --kp-max/--kd-max or the limit)")
        data = vars(surface.best)
    if args.json:
        print(json.dumps(data))
    else:
        for key, value in data.items():
            print(f"{key:20s} {value}")
    return 0
