"""`abs-sim faults`: every fault kind of --fault, its syntax and what it does, from the
registry (tools/harness/faults/)."""
from __future__ import annotations

import json

from tools.cli.common import add_json
from tools.harness.faults import describe, kinds


def _do_faults(args) -> int:
    if args.json:
        print(json.dumps([{"kind": k.kind, "usage": k.usage, "acts": k.where, "help": k.help()}
                          for k in kinds()]))
    else:
        print(describe())
    return 0


def add_subparser(subparsers) -> None:
    """The `faults` subcommand and its options."""
    p = subparsers.add_parser("faults", help="the fault kinds of --fault, with their syntax")
    add_json(p, "print a JSON list: each kind's name, syntax, where it acts and its help")
    p.set_defaults(func=_do_faults)
