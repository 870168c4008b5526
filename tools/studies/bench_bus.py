"""`abs-sim bench-bus`: frame round trip through the hub, and lockstep speed against real time.

Round trip: a ping frame from this process through the hub (a separate
process) to an echo process and back, N times, one at a time.
Lockstep: `abs-sim run` on `paper`: the simulated time over the wall-clock time of the
whole run (tools/harness/launcher.py run_system from start to end: the processes' start, the
lockstep loop and their stop); the plant's loop alone is `loop_wall_s` in its report.
    python -m tools.studies.bench_bus --echo ws://127.0.0.1:PORT/   (the echo node)
"""
from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import can

from dbc.bus import open_bus
from tools.harness.launcher import Children, SystemConfig, _hub_port, run_system

#: The ping and its echo: identifiers of no frame of the DBC and outside the diagnostic range
#: 0x700-0x7FF (OBD-II's 0x7DF / 0x7E0-0x7EF and the UDS addresses vehicles put there), so a
#: tester or a diagnostic node on the same bus is never answered by the bench.
PING, PONG = 0x5E0, 0x5E8


def echo(channel: str) -> int:
    """Echo every PING frame as PONG until SIGTERM."""
    bus = open_bus("remote", channel)
    print("READY", flush=True)
    try:
        while True:
            msg = bus.recv(timeout=1.0)
            if msg is not None and msg.arbitration_id == PING:
                bus.send(can.Message(arbitration_id=PONG, data=msg.data, is_extended_id=False))
    except KeyboardInterrupt:
        return 0
    finally:
        bus.shutdown()


def round_trip(frames: int = 2000) -> dict:
    """Median and p99 round trip (us) of one frame through the hub to the echo node and back."""
    children = Children()
    try:
        hub = children.start("hub", ["tools.harness.hub", "--host", "127.0.0.1", "--port", "0"],
                             stdout=subprocess.PIPE, text=True)
        channel = f"ws://127.0.0.1:{_hub_port(hub)}/"
        node = children.start("echo", ["tools.studies.bench_bus", "--echo", channel],
                              stdout=subprocess.PIPE, text=True)
        if node.stdout.readline().strip() != "READY":
            raise RuntimeError("the echo node did not start")
        bus = open_bus("remote", channel)
        rtts = []
        try:
            for k in range(frames + 100):
                t0 = time.perf_counter_ns()
                bus.send(can.Message(arbitration_id=PING, data=k.to_bytes(4, "little"),
                                     is_extended_id=False))
                while True:
                    msg = bus.recv(timeout=2.0)
                    if msg is None:
                        raise RuntimeError("no echo within 2 s")
                    if msg.arbitration_id == PONG:
                        break
                if k >= 100:  # warm-up
                    rtts.append((time.perf_counter_ns() - t0) / 1000.0)
        finally:
            bus.shutdown()
    finally:
        children.stop_all()
    rtts.sort()
    return {"frames": frames, "median": statistics.median(rtts), "p99": rtts[int(0.99 * (len(rtts) - 1))]}


def lockstep_speed(scenario: str = "paper") -> dict:
    """Wall time of a lockstep `abs-sim run` (launcher start to end) against simulated time, on
    the paper's car (the preset of the measurements in docs/BENCHMARKS.md)."""
    log = str(Path(tempfile.mkdtemp(prefix="abs-bench-")) / "bench.log")
    t0 = time.perf_counter()
    result = run_system(SystemConfig(scenario=scenario, log=log, preset="paper"))
    wall = time.perf_counter() - t0
    sim = result["plant"]["rows"][-1][0]
    # loop_wall_s: the plant's lockstep loop alone (the rest of wall_s is start and stop)
    return {"scenario": scenario, "sim_s": sim, "wall_s": wall, "faster_than_real_time": sim / wall,
            "loop_wall_s": result["plant"].get("loop_wall_s")}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.studies.bench_bus")
    p.add_argument("--echo", metavar="CHANNEL",
                   help="run as the echo node on this hub channel (started by abs-sim bench-bus)")
    args = p.parse_args(argv)
    if args.echo:
        return echo(args.echo)
    print(round_trip())
    return 0


if __name__ == "__main__":
    sys.exit(main())
