"""The `flexlab` command line: one module per subcommand, each with add_parser() and run()."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from backend.cli import (
    analyze,
    benchmark,
    commission,
    demo,
    design,
    identify,
    loop,
    serve,
    simulate,
)

SUBCOMMANDS = (simulate, demo, design, analyze, loop, serve, identify, benchmark, commission)


class ArgumentParser(argparse.ArgumentParser):
    """Bad input ends in one line naming the flag, and exit status 2."""

    def error(self, message: str) -> None:  # type: ignore[override]
        self.exit(2, f"{self.prog}: error: {message}\n")


def parser() -> ArgumentParser:
    top = ArgumentParser(prog="flexlab", description=__doc__)
    sub = top.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMANDS:
        module.add_parser(sub).set_defaults(run=module.run)
    return top


def main(argv: Sequence[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, OSError) as exc:
        print(f"flexlab {args.command}: error: {exc}", file=sys.stderr)
        return 1
