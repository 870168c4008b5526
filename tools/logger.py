"""`python -m tools.logger`: writes every frame on the bus with python-can's writers.

The format follows the suffix (python-can's can.Logger): .log candump
(default), .asc, .blf, ... Stops on SIGTERM, flushing the file; --stats
writes the number of frames logged per can_id (identifier and flags,
dbc/frames.py; JSON).
"""
from __future__ import annotations

import argparse
import sys

import can

from dbc.bus import BusError, add_bus_arguments, can_id, close_bus, open_bus, stop_flag, write_report


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m tools.logger", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--log", default="run.log", help="output file; format by suffix")
    p.add_argument("--stats")
    p.add_argument("--ready", help="touch this file once the bus is open")
    args = p.parse_args(argv)
    try:
        bus = open_bus(args.interface, args.channel, args.bitrate)
        writer = can.Logger(args.log)
    except (BusError, ValueError, OSError) as exc:
        print(f"logger: {exc}", file=sys.stderr)
        return 2
    stop = stop_flag()
    if args.ready:
        open(args.ready, "w").close()
    counts: dict[str, int] = {}
    status = 0
    try:
        while not stop["now"]:
            msg = bus.recv(timeout=0.05)
            if msg is not None:
                writer.on_message_received(msg)
                key = str(can_id(msg))
                counts[key] = counts.get(key, 0) + 1
        # drain what is still queued after the stop request
        while (msg := bus.recv(timeout=0.05)) is not None:
            writer.on_message_received(msg)
            counts[str(can_id(msg))] = counts.get(str(can_id(msg)), 0) + 1
    except Exception as exc:  # noqa: BLE001 - the bus has gone (hub killed): keep what we have
        print(f"logger: lost the bus ({type(exc).__name__}); the log is complete up to here",
              file=sys.stderr)
        status = 3
    finally:
        writer.stop()
        close_bus(bus)
    write_report(args.stats, counts)
    return status


if __name__ == "__main__":
    sys.exit(main())
