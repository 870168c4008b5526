"""`abs-sim inspect`: message statistics, E2E checks, the ECU's modes and the KPIs of a CAN
log of `abs-sim run` (tools/analysis/inspection/)."""
from __future__ import annotations

import json

from dbc.secoc import KeyFileError, read_key_file
from plant.scenario import DEFAULT_PRESET, PRESETS
from tools.analysis import inspection
from tools.analysis.report import finite
from tools.cli.common import UsageError, add_json


def _do_inspect(args) -> int:
    key = None
    if args.key_file:
        try:
            key = read_key_file(args.key_file)
        except KeyFileError as exc:
            raise UsageError(str(exc)) from None
    try:
        ins = inspection.inspect_log(args.log, args.dbc, key, args.preset)
    except (inspection.LogError, ValueError) as exc:  # the log, or the --dbc file
        raise UsageError(str(exc)) from None
    written = []
    try:
        if args.csv:
            written.append(inspection.write_csv(ins, args.csv))
        if args.plot:
            written += inspection.write_plots(ins, args.plot)
    except (OSError, ValueError) as exc:
        raise UsageError(f"cannot write the output: {exc}") from None
    if args.json:
        print(json.dumps(finite(ins.report), allow_nan=False))
    else:
        print(inspection.text(ins))
        if written:
            print("written: " + ", ".join(str(p) for p in written))
    return 0


def add_subparser(subparsers) -> None:
    """The `inspect` subcommand and its options."""
    p = subparsers.add_parser("inspect", help="message statistics, E2E checks and KPIs of a CAN log of `run`")
    p.add_argument("log", metavar="LOG", help="CAN log: .log (candump), .asc or .blf")
    add_json(p, "print one JSON object (KPI keys as simulate)")
    p.add_argument("--plot", metavar="DIR", help="write Fig. 6, Fig. 7 (a)-(d) and the pressure/"
                   "valve, start-zoom and adaptation figures of the logged run to DIR "
                   "(the folder is made if missing)")
    p.add_argument("--csv", metavar="FILE", help="write the decoded signals, one row per period "
                   "(the file's folder must exist)")
    p.add_argument("--preset", choices=tuple(PRESETS), default=None,
                   help="the car the run braked (its wheel radius, its built-in scenarios' "
                        "surfaces; a log does not say; default: the matched built-in "
                        f"scenario's own, else {DEFAULT_PRESET})")
    p.add_argument("--dbc", metavar="PATH", default=None, help="DBC file (default: the package's dbc/abs.dbc)")
    p.add_argument("--key-file", metavar="PATH", help="the run's SecOC key (a 0600 file of 16 bytes): "
                   "verify every control frame of the log (forged or replayed frames are counted)")
    p.set_defaults(func=_do_inspect)
