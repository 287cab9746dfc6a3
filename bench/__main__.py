"""Run every benchmark module, print its figures and write them to bench-output/results.json.

`python -m bench [name ...]` runs only the named modules (e.g. `plant`); their figures
replace those modules' in results.json, the others' stay.
"""

from __future__ import annotations

import importlib
import json
import pathlib
import platform
import sys

MODULES = ("plant", "control", "loop", "web", "identification", "load")


RESULTS = pathlib.Path("bench-output") / "results.json"


def main(names: list[str]) -> int:
    unknown = sorted(set(names) - set(MODULES))
    if unknown:
        print(f"bench: unknown module {', '.join(unknown)} (choose from {', '.join(MODULES)})")
        return 2
    results = json.loads(RESULTS.read_text()) if RESULTS.exists() else {}
    results["machine"] = {"python": platform.python_version(), "cpus": _cpus()}
    for name in names or MODULES:
        module = importlib.import_module(f"bench.bench_{name}")
        print(f"== {name}: {module.__doc__.strip().splitlines()[0]}", flush=True)
        figures = module.run()
        for key, value in figures.items():
            print(
                f"  {key:48s} {value:.6g}" if isinstance(value, float) else f"  {key:48s} {value}"
            )
        results[name] = figures
        RESULTS.parent.mkdir(exist_ok=True)
        RESULTS.write_text(json.dumps(results, indent=2))  # after each module: nothing lost
    return 0


def _cpus() -> int:
    import os

    return len(os.sched_getaffinity(0))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
