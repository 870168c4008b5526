"""`abs-sim campaign`: the fault matrix on paper (tools/studies/campaign.py; docs/RELIABILITY.md),
with a progress bar (rich) on a terminal."""
from __future__ import annotations

import json
import sys

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

from plant.scenario import DEFAULT_PRESET, PRESETS
from tools.cli.common import add_json
from tools.harness.closedloop import ECUS, ecu_controllers
from tools.studies import campaign


def _do_campaign(args) -> int:
    faults = campaign.QUICK if args.quick else campaign.ATTACK if args.attacks else campaign.FULL
    if sys.stderr.isatty():
        with Progress(TextColumn("{task.description:<24}"), BarColumn(), MofNCompleteColumn(),
                      TimeElapsedColumn(), console=Console(stderr=True), transient=True) as bar:
            task = bar.add_task("nominal", total=len(faults) + 1)

            def progress(i, n, fault):
                """Before row i of n: the bar at i, the row's fault as its label."""
                bar.update(task, completed=i, description=fault)

            r = campaign.campaign(faults, progress, args.controller, args.ecu, args.preset)
    else:
        r = campaign.campaign(faults, controller=args.controller, ecu=args.ecu,
                              preset=args.preset)
    if args.json:
        print(json.dumps(r))
    else:
        if not args.markdown:  # the Markdown is docs/RELIABILITY.md's table, which says its car
            print(f"scenario {r['scenario']}, preset {r['preset']}")
        print(campaign.markdown(r) if args.markdown else campaign.text(r))
    return 0 if not any(row["crashed"] for row in r["rows"]) else 1


def add_subparser(subparsers) -> None:
    """The `campaign` subcommand and its options."""
    p = subparsers.add_parser("campaign", help="the fault matrix on paper (docs/RELIABILITY.md)")
    add_json(p)
    p.add_argument("--markdown", action="store_true",
                   help="the table as Markdown (docs/RELIABILITY.md)")
    p.add_argument("--quick", action="store_true", help="seven in-memory rows only (CI)")
    p.add_argument("--controller", default="odafnc", choices=ecu_controllers(),
                   help="the ECU's controller in every row, any registered one (default: odafnc)")
    p.add_argument("--ecu", default="fixed", choices=ECUS,
                   help="the ODAFNC's implementation: fixed (the firmware, default) or float")
    p.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                   help=f"the car that brakes `paper` in every row (default: {DEFAULT_PRESET}; "
                        "docs/RELIABILITY.md's tables: paper)")
    p.add_argument("--attacks", action="store_true",
                   help="the nominal row and the attack rows only (follow, replay: docs/RELIABILITY.md)")
    p.set_defaults(func=_do_campaign)
