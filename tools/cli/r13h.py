"""`abs-sim r13h`: the UN R13-H Annex 6 anti-lock tests in simulation (tools/studies/r13h.py,
docs/REGULATION.md); exit 0 when every simulated test passes, 1 when one fails."""
from __future__ import annotations

import sys

from plant.scenario import DEFAULT_PRESET, PRESETS
from tools.cli.common import (UsageError, add_ecu_set, add_json, calibration, check_onboard,
                              reference)
from tools.harness.closedloop import ECUS, ecu_controllers
from tools.studies.r13h import LOW_SURFACE, TESTS, r13h_report, render


def _do_r13h(args) -> int:
    check_onboard(args.controller, args.reference)
    try:
        car = PRESETS[args.preset].car  # the procedure brakes the preset's car
        report = r13h_report(args.controller, args.reference, args.ecu,
                             calibration(args.ecu_set, car), only=args.only or None,
                             preset=args.preset)
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    sys.stdout.write(render(report, args.json))
    if not report["pass"] and not args.json:
        failed = [r["test"] for r in report["rows"] if not r["pass"]]
        print(f"abs-sim: R13-H not passed: {', '.join(failed)}", file=sys.stderr)
    return 0 if report["pass"] else 1


def add_subparser(subparsers) -> None:
    """The `r13h` subcommand and its options."""
    p = subparsers.add_parser("r13h", help="UN R13-H Annex 6 anti-lock tests in simulation")
    p.add_argument("--controller", default="odafnc",
                   choices=ecu_controllers(),
                   help="the controller put through the tests (default: odafnc)")
    p.add_argument("--reference", default="table", type=reference,
                   help="table | optimizer | onboard | fixed:X (default: table)")
    p.add_argument("--ecu", default="fixed", choices=ECUS,
                   help="fixed: the fixed-point firmware (default); float: the float64 reference")
    add_ecu_set(p)
    p.add_argument("--preset", choices=tuple(PRESETS), default=DEFAULT_PRESET,
                   help=f"the car the procedure brakes (default: {DEFAULT_PRESET}; its low-"
                        "adhesion surface: " + ", ".join(f"{k} {v}" for k, v in LOW_SURFACE.items())
                        + ")")
    p.add_argument("--only", action="append", choices=TESTS, metavar="TEST",
                   help=f"run only this test (repeatable): {', '.join(TESTS)}")
    add_json(p, 'print {"pass", "controller", "preset", "rows": [...]} as JSON')
    p.set_defaults(func=_do_r13h)
