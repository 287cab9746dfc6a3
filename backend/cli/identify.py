"""`flexlab identify`: the thesis's identification experiments, offline.

KIND rigid (Algorithm I), strain (Algorithm II), multisine, friction. The data come from
a recorded run (`--csv FILE` in the columns of `flexlab simulate --csv`) or from running
the experiment's plan on the simulator (`--simulate`, plant flags as for simulate;
`--save FILE` keeps that run). Plan flags must match the run a CSV was recorded with: a
stepped sine from elsewhere is described by `--frequencies-hz` (or --f-min/--f-max/
--points), `--settle` and `--amplitude`. Without `--delay-samples` the strain analyses
estimate the rig delay (0 … 3 ticks, reported as `delay_samples`).

A strain or multisine fit goes through the quality gate (`backend.identification.gate`,
threshold `--min-fit-percent`): the report ends with the verdict, `completed` or
`rejected` with one reason a line, as the app stores it; a rejected fit exits with status 3.
"""

from __future__ import annotations

import argparse
import json
from typing import TYPE_CHECKING, Any

import numpy as np

from backend.cli.args import (
    at_most,
    finite_float,
    non_negative_float,
    non_negative_int,
    positive_float,
)
from backend.cli.simulate import add_plant_arguments, plant_options, print_report
from backend.identification.gate import DEFAULT_MIN_FIT_PERCENT, strain_reasons
from backend.identification.plans import (
    MultisinePlan,
    RampPlan,
    SquareWavePlan,
    SteppedSinePlan,
    algorithm_ii_plan,
)
from hardware.params import FRICTION, SAMPLE_PERIOD_S, Friction

if TYPE_CHECKING:
    from backend.identification.analysis import RigidIdentification, StrainIdentification
    from backend.simulation.runner import Signals

KINDS = ("rigid", "strain", "multisine", "friction")
MAX_SINE_HZ = 0.25 / SAMPLE_PERIOD_S
"""A stepped sine's frequencies stay below a quarter of the sampling rate (plans)."""
SCHEDULE_FLAGS = {
    "strain": "--frequencies-hz (or --f-min/--f-max/--points), --settle, --amplitude",
    "multisine": "--f-min, --f-max, --components, --peak",
}
"""The flags that describe a strain experiment's schedule, for the refusal of a CSV."""


def frequency_list(text: str) -> list[float]:
    """Comma-separated frequencies [Hz], each in (0, MAX_SINE_HZ)."""
    values = []
    for part in text.split(","):
        try:
            f = finite_float(part.strip())
        except argparse.ArgumentTypeError as exc:
            raise argparse.ArgumentTypeError(f"{exc} in {text!r}") from None
        if not 0.0 < f < MAX_SINE_HZ:
            raise argparse.ArgumentTypeError(
                f"frequency {part.strip()} Hz must be in (0, {MAX_SINE_HZ:g}) Hz"
            )
        values.append(f)
    return values


class FrequenciesAction(argparse.Action):
    """Collects repeated --frequencies-hz lists into one; a frequency given twice is an
    argument error (exit 2)."""

    def __call__(self, parser, namespace, values, option_string=None) -> None:
        merged = [*(getattr(namespace, self.dest) or []), *values]
        for i, f in enumerate(merged):
            if f in merged[:i]:
                parser.error(f"argument {option_string}: frequency {f:g} Hz given twice")
        setattr(namespace, self.dest, merged)


EXIT_REJECTED = 3
"""The exit status of a fit the quality gate rejects (the analysis ran; its model is not
to be trusted)."""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "identify",
        help="identify the model from an experiment (thesis Ch. 2)",
        description="Identify the model from an experiment (thesis Ch. 2). A strain or"
        " multisine fit that fails the quality gate (fit below --min-fit-percent, a mode"
        " pair that cancels, a mode outside the swept band, over a third of the points"
        " clipped) prints the verdict `rejected` with its reasons.",
        epilog=f"exit status: 0 completed, 1 error, 2 bad flags, {EXIT_REJECTED} the fit was"
        " rejected by the quality gate",
    )
    p.add_argument("kind", choices=KINDS, help="experiment")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--csv", metavar="FILE", help="analyse this recorded run")
    source.add_argument("--simulate", action="store_true", help="run the plan on the simulator")
    p.add_argument("--save", metavar="FILE", help="with --simulate: write the run as CSV")
    add_plant_arguments(p)
    p.add_argument(
        "--delay-samples",
        type=non_negative_int,
        default=None,
        help="ticks from a recorded effort to the motor beyond the hold (rig: often 1); "
        "strain, multisine: estimated (0-3) if not given; rigid: 0 if not given",
    )
    g = p.add_argument_group("rigid (Algorithm I)")
    g.add_argument("--kp", type=positive_float, default=1.3, help="P gain of the run [A/rad]")
    g.add_argument("--kd", type=non_negative_float, default=0.62, help="D gain [A s/rad]")
    g.add_argument("--period", type=positive_float, default=10.0, help="square period [s]")
    g.add_argument("--max-hz", type=positive_float, default=1.0, help="highest harmonic [Hz]")
    g.add_argument(
        "--kinetic-a",
        type=non_negative_float,
        default=None,
        help="Coulomb current while moving, for the compensated fit [A], e.g. the kinetic_a"
        f" of `flexlab identify friction` (default: Eq 2-19's {FRICTION.kinetic_a})",
    )
    g.add_argument(
        "--viscous",
        type=non_negative_float,
        default=None,
        help="viscous friction K [A/(rad/s)] taken off a3 in the compensated fit"
        f" (default: Eq 2-19's {FRICTION.viscous_a_per_rad_s})",
    )
    g = p.add_argument_group("strain and multisine (Algorithm II)")
    g.add_argument("--f-min", type=positive_float, default=0.5, help="lowest frequency [Hz]")
    g.add_argument("--f-max", type=positive_float, default=60.0, help="highest frequency [Hz]")
    g.add_argument("--points", type=non_negative_int, default=80, help="stepped-sine points")
    g.add_argument(
        "--frequencies-hz",
        type=frequency_list,
        action=FrequenciesAction,
        metavar="F[,F...]",
        help="stepped-sine frequencies [Hz] in the order run (comma-separated or repeated; "
        "replaces --f-min/--f-max/--points)",
    )
    g.add_argument("--amplitude", type=positive_float, default=4.0, help="sine amplitude [A]")
    g.add_argument("--settle", type=non_negative_float, default=3.0, help="settling [s]")
    g.add_argument("--components", type=non_negative_int, default=60, help="multisine lines")
    g.add_argument("--peak", type=positive_float, default=4.0, help="multisine peak [A]")
    g.add_argument("--base-modes", type=non_negative_int, default=3, help="modes of G_2")
    g.add_argument("--second-modes", type=non_negative_int, default=2, help="modes of G_3")
    g.add_argument(
        "--min-fit-percent",
        type=at_most(non_negative_float, 100.0),
        default=DEFAULT_MIN_FIT_PERCENT,
        help="quality gate: the lowest median-point fit of each output [%%] (default"
        f" {DEFAULT_MIN_FIT_PERCENT:g}); below it the fit is rejected (exit {EXIT_REJECTED})",
    )
    g = p.add_argument_group("friction")
    g.add_argument("--ramp-peak", type=positive_float, default=0.8, help="ramp peak [A]")
    g.add_argument("--ramp-rate", type=positive_float, default=0.02, help="ramp rate [A/s]")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    return p


def plan_of(args: argparse.Namespace):
    if args.kind == "rigid":
        return SquareWavePlan(period_s=args.period, kp=args.kp, kd=args.kd)
    if args.kind == "strain":
        if args.frequencies_hz:
            return SteppedSinePlan(tuple(args.frequencies_hz), args.amplitude, settle_s=args.settle)
        return algorithm_ii_plan(args.f_min, args.f_max, args.points, args.amplitude, args.settle)
    if args.kind == "multisine":
        return MultisinePlan(args.f_min, args.f_max, args.components, peak_a=args.peak)
    return RampPlan(args.ramp_peak, args.ramp_rate)


def read_csv(path: str) -> Signals:
    """A run in `COLUMNS` order with its header line; a clear error for anything else."""
    from backend.simulation.runner import COLUMNS, Signals

    with open(path, encoding="utf-8") as f:
        header = f.readline().strip().split(",")
    if header != list(COLUMNS):
        raise ValueError(f"{path}: header must be {','.join(COLUMNS)}, got {','.join(header)}")
    data = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    if data.shape[0] < 2:
        raise ValueError(f"{path}: needs at least two rows of samples")
    return Signals(*data.T)


def write_csv(path: str, s: Signals) -> None:
    from backend.simulation.runner import COLUMNS

    table = np.column_stack([getattr(s, c) for c in COLUMNS])
    np.savetxt(path, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.9g")


def _points(
    frequency_hz: np.ndarray, response: np.ndarray, dft: np.ndarray | None = None
) -> dict[str, list[float]]:
    out = {
        "frequency_hz": frequency_hz.tolist(),
        "magnitude_db": (20.0 * np.log10(np.abs(response))).tolist(),
        "phase_deg": np.degrees(np.angle(response)).tolist(),
    }
    if dft is not None:
        out["dft_magnitude_db"] = (20.0 * np.log10(np.abs(dft))).tolist()
        out["dft_phase_deg"] = np.degrees(np.angle(dft)).tolist()
    return out


def rigid_report(r: RigidIdentification) -> dict:
    return {
        "first_order": r.first_order.as_dict(),
        "second_order": r.second_order.as_dict(),
        "friction_compensated": None if r.compensated is None else r.compensated.as_dict(),
        "closed_loop_rms_error": r.closed_loop_rms_error,
        "speed_response": _points(r.frequency_hz, r.speed_response),
        "angle_response": _points(r.frequency_hz, r.angle_response),
    }


def strain_report(r: StrainIdentification) -> dict:
    fr = r.response
    return {
        "experiment_s": r.experiment_s,
        "delay_samples": r.delay_samples,
        "delay_estimated": r.delay_estimated,
        "delay_residuals": {str(d): v for d, v in (r.delay_residuals or {}).items()},
        "base": r.base.as_dict(),
        "second": r.second.as_dict(),
        "clipped_points": {"base": int((~fr.valid[0]).sum()), "second": int((~fr.valid[1]).sum())},
        "base_response": _points(fr.frequency_hz, fr.response[0], fr.dft[0]),
        "second_response": _points(fr.frequency_hz, fr.response[1], fr.dft[1]),
    }


def _flat(data: dict) -> dict:
    """One level of keys for the text report: nested values as compact JSON."""
    return {k: v if isinstance(v, int | float | str) else json.dumps(v) for k, v in data.items()}


def _source(flag: float | None) -> str:
    return "thesis Eq 2-19 default" if flag is None else "command line"


def run(args: argparse.Namespace) -> int:
    from backend.identification.analysis import identify_friction, identify_rigid, identify_strain
    from backend.identification.driver import run_plan
    from hardware.plant import Plant

    if args.save and not args.simulate:
        raise ValueError("--save needs --simulate")
    plan = plan_of(args)
    d = args.delay_samples or 0
    reasons: list[str] = []
    if args.simulate:
        plant = Plant(args.payload, options=plant_options(args), seed=args.seed)
        s = run_plan(plan, plant, delay_samples=d)
        if args.save:
            write_csv(args.save, s)
    else:
        s = read_csv(args.csv)
    if args.kind == "rigid":
        friction = Friction(
            FRICTION.breakaway_a,
            FRICTION.kinetic_a if args.kinetic_a is None else args.kinetic_a,
            FRICTION.viscous_a_per_rad_s if args.viscous is None else args.viscous,
        )
        result = rigid_report(
            identify_rigid(
                s, args.kp, args.kd, args.period, args.max_hz, delay_samples=d, friction=friction
            )
        )
        compensated = result["friction_compensated"]
        compensated["friction_source"] = _source(args.kinetic_a)
        compensated["viscous_source"] = _source(args.viscous)
    elif args.kind == "friction":
        found = identify_friction(s)
        result = vars(found) | {"directions": [vars(x) for x in found.directions]}
    else:
        if len(s.t) != plan.n_ticks:
            raise ValueError(
                f"the run has {len(s.t)} samples, the {args.kind} plan of these flags "
                f"{plan.n_ticks} ({plan.n_ticks * plan.dt:g} s): describe the run's schedule "
                f"with {SCHEDULE_FLAGS[args.kind]}"
            )
        delay = args.delay_samples
        found = identify_strain(s, plan, args.base_modes, args.second_modes, delay_samples=delay)
        result = strain_report(found)
        reasons = strain_reasons(found, args.min_fit_percent)
    verdict = "rejected" if reasons else "completed"
    data = {"kind": args.kind, "samples": len(s.t), **result}
    if args.json:
        print_report(data | {"verdict": verdict, "rejection_reasons": reasons}, True)
    else:
        print_report(_flat(data) | {"verdict": verdict}, False)
        for reason in reasons:
            print(f"  - {reason}")
    return EXIT_REJECTED if reasons else 0
