"""`abs-sim bench`: the ECU step time, fixed vs float, and its scaling (tools/studies/bench.py)."""
from __future__ import annotations

import json

from tools.cli.common import UsageError, add_json
from tools.studies import bench


def _do_bench(args) -> int:
    if args.steps < 100:
        raise UsageError("--steps must be at least 100")
    r = bench.run_bench(steps=args.steps, scaling_steps=max(100, args.steps // 2))
    print(json.dumps(r) if args.json else bench.text(r))
    return 0


def add_subparser(subparsers) -> None:
    """The `bench` subcommand and its options."""
    p = subparsers.add_parser("bench", help="ECU step time, fixed vs float, and its scaling (docs/BENCHMARKS.md)")
    add_json(p)
    p.add_argument("--steps", type=int, default=5000, help="timed steps at the paper configuration")
    p.set_defaults(func=_do_bench)
