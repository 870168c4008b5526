"""`abs-sim params`: derived figures of the plant parameters and surfaces, the --ecu-set
names (tools/analysis/params_report.py), and with --calibration every calibration table."""
from __future__ import annotations

import json

from tools.analysis import params_report
from tools.cli.common import add_json


def _do_params(args) -> int:
    if args.calibration:
        print(params_report.calibration_markdown())
    elif args.json:
        print(json.dumps(params_report.report()))
    elif args.markdown:
        print(params_report.markdown())
    else:
        print(params_report.text())
    return 0


def add_subparser(subparsers) -> None:
    """The `params` subcommand and its options."""
    p = subparsers.add_parser("params", help="derived figures of the plant parameters and surfaces")
    add_json(p)
    p.add_argument("--markdown", action="store_true",
                   help="the tables as Markdown (for docs/ASSUMPTIONS.md)")
    p.add_argument("--calibration", action="store_true",
                   help="every calibration table of ecu/calibration/ as Markdown (name, unit, "
                        "default, range, source)")
    p.set_defaults(func=_do_params)
