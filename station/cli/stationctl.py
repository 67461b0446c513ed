"""`stationctl`: the operator's and commissioning engineer's command line."""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Sequence

from station.cli import calib, check_config, drift, live, ops, quality, robot

SUBCOMMAND_MODULES = (check_config, robot, calib, ops, live, quality, drift)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="stationctl", description="Control and commission a BIW inspection station."
    )
    subparsers = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for module in SUBCOMMAND_MODULES:
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Parse `argv` (default: sys.argv[1:]), run the subcommand, return its exit code."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except BrokenPipeError:  # the reader of the output left (`stationctl results | head`)
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())  # no error at exit
        return 1


if __name__ == "__main__":
    sys.exit(main())
