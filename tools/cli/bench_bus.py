"""`abs-sim bench-bus`: the frame round trip through the hub and the lockstep speed
(tools/studies/bench_bus.py)."""
from __future__ import annotations

import json

from tools.cli.common import UsageError, add_json, scenario
from tools.studies import bench_bus


def _do_bench_bus(args) -> int:
    scenario(args.scenario)  # a bad scenario is one line here, not a failed plant process
    if args.frames < 100:
        raise UsageError("--frames must be at least 100")
    r = {"round_trip_us": bench_bus.round_trip(args.frames),
         "lockstep": bench_bus.lockstep_speed(args.scenario)}
    if args.json:
        print(json.dumps(r))
    else:
        rt, ls = r["round_trip_us"], r["lockstep"]
        print(f"frame round trip through the hub: median {rt['median']:.0f} us, p99 {rt['p99']:.0f} us "
              f"({rt['frames']} frames)")
        print(f"lockstep run on {ls['scenario']}: {ls['sim_s']:.2f} s simulated in {ls['wall_s']:.2f} s "
              f"wall: {ls['faster_than_real_time']:.2f}x real time")
    return 0


def add_subparser(subparsers) -> None:
    """The `bench-bus` subcommand and its options."""
    p = subparsers.add_parser("bench-bus", help="frame round trip through the hub; lockstep speed")
    p.add_argument("--frames", type=int, default=2000, help="round trips to time (default 2000)")
    p.add_argument("--scenario", default="paper", help="scenario of the lockstep run (default: paper)")
    add_json(p)
    p.set_defaults(func=_do_bench_bus)
