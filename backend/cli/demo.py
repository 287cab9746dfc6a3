"""`flexlab demo`: the thesis's two PD designs on the full nonlinear 0 g model, side by side."""

from __future__ import annotations

import argparse
from typing import Any

CASES = (("PD 1.3 / 0.62 (Sec 2.2.1)", (1.3, 0.62)), ("PD 2.9 / 1.4 (Sec 3.1)", (2.9, 1.4)))
"""(name, (kp, kd))"""


def add_parser(sub: Any) -> argparse.ArgumentParser:
    return sub.add_parser("demo", help="print the metrics of the thesis's PD designs")


def run(args: argparse.Namespace) -> int:
    from backend.control.pd import PD, PDGains
    from backend.simulation.reference import Reference
    from backend.simulation.runner import simulate
    from hardware.plant import Plant

    print("100 deg step, 0 g payload, friction + backlash + sensor noise, 10 s\n")
    results = [
        (name, simulate(Plant(0), PD(PDGains(*g)), Reference(), 10.0).metrics) for name, g in CASES
    ]
    print(f"{'metric':32s}" + "".join(f"{name:>28s}" for name, _ in results))
    for key in results[0][1].as_dict():
        cells = "".join(f"{getattr(m, key):>28.4g}" for _, m in results)
        print(f"{key:32s}{cells}")
    return 0
