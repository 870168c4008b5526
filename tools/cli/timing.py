"""`abs-sim timing`: worst-case CAN bus load and response times of a DBC (tools/analysis/timing.py)."""
from __future__ import annotations

import json
from pathlib import Path

import dbc
from tools.analysis import timing
from tools.cli.common import UsageError, add_json
from tools.harness.proc import bitrate


def _do_timing(args) -> int:
    if args.bitrate <= 0:
        raise UsageError(f"--bitrate must be a positive number of bit/s, got {args.bitrate}")
    if args.dbc is None:
        args.dbc = str(Path(dbc.__file__).parent / "abs.dbc")
    try:
        r = timing.analyse(timing.load_database(args.dbc), bitrate=args.bitrate,
                           data_bitrate=None if args.no_brs else args.data_bitrate)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(json.dumps(r) if args.json else timing.text(r))
    return 0


def add_subparser(subparsers) -> None:
    """The `timing` subcommand and its options."""
    p = subparsers.add_parser("timing", help="worst-case CAN bus load and response times (docs/CAN_TIMING.md)")
    p.add_argument("--dbc", metavar="PATH", default=None, help="DBC file (default: the package's dbc/abs.dbc)")
    p.add_argument("--bitrate", type=bitrate, default=500000,
                   help="bit/s, the nominal (arbitration) rate (default: 500000)")
    p.add_argument("--data-bitrate", type=bitrate, default=2000000,
                   help="bit/s of the CAN FD data phase with bit-rate switch (default: 2000000)")
    p.add_argument("--no-brs", action="store_true",
                   help="CAN FD frames without bit-rate switch: every bit at --bitrate")
    add_json(p)
    p.set_defaults(func=_do_timing)
