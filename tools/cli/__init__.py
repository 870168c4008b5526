"""`abs-sim`: the command line of the virtual ABS ECU (thin: parse, call, print).

One module per subcommand, as cantools lays out its subparsers: each has
`add_subparser(subparsers)` and its `_do_<command>(args)`; what they share
(the usage error, the run options, the report of one run) is in `common`.
"""
from __future__ import annotations

import sys
from importlib import metadata

from ecu.registry import RegistryError
from tools.cli import (bench, bench_bus, campaign, controllers, docs, faults, inspect, params,
                       r13h, reproduce, run, simulate, sweep, timing)
from tools.cli.common import UsageError, report_run
from tools.harness.proc import OneLineParser

#: The subcommands, in the order of `abs-sim --help`.
SUBCOMMANDS = (simulate, run, reproduce, r13h, sweep, bench, bench_bus, campaign, faults, params, timing,
               inspect, controllers, docs)
#: The report of one run under its old name (tests and other callers import it from here).
_report = report_run

__all__ = ["main", "build_parser", "UsageError", "SUBCOMMANDS"]


def _version() -> str:
    """The installed distribution's version (the checkout's pyproject.toml if not installed)."""
    try:
        return metadata.version("virtual-abs-ecu")
    except metadata.PackageNotFoundError:
        return "unknown (not installed)"


def build_parser() -> OneLineParser:
    """The `abs-sim` parser with every subcommand's subparser."""
    parser = OneLineParser(prog="abs-sim", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"abs-sim {_version()}")
    subparsers = parser.add_subparsers(dest="command", required=True)
    for module in SUBCOMMANDS:
        module.add_subparser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of `abs-sim`; returns the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # a usage error (one line, 2), --help or --version (0)
        return exc.code if isinstance(exc.code, int) else 2
    try:
        return args.func(args)
    except (UsageError, RegistryError) as exc:  # RegistryError: a plug-in that cannot be used
        print(f"abs-sim: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("abs-sim: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:  # e.g. `abs-sim ... | head`: the reader has gone
        sys.stderr.close()
        return 0
