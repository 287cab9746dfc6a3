"""Run every benchmark module, print its figures and write them to bench-output/results.json.

`python -m bench [name ...] [--ticks N] [--seconds S] [--no-realtime]` runs only the named
modules (e.g. `plant`); their figures replace those modules' in results.json, the others'
stay. `--ticks` is the loop and twin-loop benchmarks' tick count per mode (default 20 000);
`--seconds` the busy benchmark's duration per backend (default 60; the target is stated
over 600) and `--no-realtime` runs its worker without SCHED_FIFO.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import pathlib
import platform
import sys

from backend.cli.args import positive_int

MODULES = (
    "plant",
    "control",
    "twin",
    "loop",
    "twin_loop",
    "web",
    "identification",
    "load",
    "benchmark",
    "chatter",
    "startup",
    "stall",
    "busy",
    "estop",
    "simspeed",
)
RESULTS = pathlib.Path("bench-output") / "results.json"


def module_name(text: str) -> str:
    if text not in MODULES:
        raise argparse.ArgumentTypeError(
            f"unknown module {text!r} (choose from {', '.join(MODULES)})"
        )
    return text


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench", description=__doc__.splitlines()[0])
    parser.add_argument("names", nargs="*", type=module_name, metavar="name")
    parser.add_argument("--ticks", type=positive_int, default=None, help="loop: ticks per mode")
    parser.add_argument("--seconds", type=positive_int, default=None, help="busy: duration")
    parser.add_argument("--no-realtime", action="store_true", help="busy: no SCHED_FIFO")
    args = parser.parse_args(argv)
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results["machine"] = {"python": platform.python_version(), "cpus": len(os.sched_getaffinity(0))}
    for name in args.names or MODULES:
        module = importlib.import_module(f"bench.bench_{name}")
        print(f"== {name}: {module.__doc__.strip().splitlines()[0]}", flush=True)
        options = {"ticks": args.ticks} if name in ("loop", "twin_loop") and args.ticks else {}
        if name == "busy":
            options = {"realtime": not args.no_realtime}
            if args.seconds:
                options["seconds"] = float(args.seconds)
        figures = module.run(**options)
        for key, value in figures.items():
            print(
                f"  {key:48s} {value:.6g}" if isinstance(value, float) else f"  {key:48s} {value}"
            )
        results[name] = figures
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=2))  # after each module: nothing lost
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
