"""`abs-sim controllers`: every registered controller, one line each (name, kind, description).

The built-ins and the bounds, then the controllers of installed packages
(entry-point group `virtual_abs_ecu.controllers`, ecu/registry.py); a plug-in
that cannot be used is one warning line on stderr, and the exit status is 1.
"""
from __future__ import annotations

import json
import sys

from tools.cli.common import add_json
from tools.harness.closedloop import controller_table


def _label(row: dict) -> str:
    """The name as it is given on the command line (the ODAFNC's two with their --ecu)."""
    return row["name"] + (f" --ecu {row['ecu']}" if row["ecu"] else "")


def _do_controllers(args) -> int:
    rows, problems = controller_table()
    if args.json:
        print(json.dumps(rows))
    else:
        width = max(len(_label(r)) for r in rows)
        for r in rows:
            source = "" if r["source"] == "built-in" else f" [{r['source']}]"
            print(f"{_label(r):<{width}}  {r['kind']:<8}  {r['description']}{source}")
    for problem in problems:
        print(f"abs-sim: warning: {problem}", file=sys.stderr)
    return 1 if problems else 0


def add_subparser(subparsers) -> None:
    """The `controllers` subcommand and its options."""
    p = subparsers.add_parser("controllers", help="list every registered controller (built-in and "
                                                  "installed plug-ins)")
    add_json(p, 'print [{"name", "ecu", "kind", "description", "abs", "allocation_free", '
                '"onboard_reference", "source"}, ...] as JSON')
    p.set_defaults(func=_do_controllers)
