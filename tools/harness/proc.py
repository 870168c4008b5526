"""Plumbing of the node processes: the one-line argument parser, the typed options, the stop flag
and the end-of-run report (python -m ecu, python -m plant, the logger, the hub, abs-sim)."""
from __future__ import annotations

import argparse
import json
import math
import os
import signal
import sys

from dbc import secoc
from ecu.numbers import decimal, whole


class OneLineParser(argparse.ArgumentParser):
    """argparse with one line for a usage error (`prog: error: ...; see prog --help`), exit 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def positive_number(text: str) -> float:
    """argparse type: a finite number > 0 in ASCII digits (nan, inf, 0 and '１' are refused)."""
    x = decimal(text) if not text.startswith("-") else None
    if x is None:
        raise argparse.ArgumentTypeError(f"must be a number > 0, got {text[:20]!r}")
    if not (math.isfinite(x) and x > 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text[:20]!r}")
    return x


def non_negative_number(text: str) -> float:
    """argparse type: a finite number >= 0 in ASCII digits (nan, inf and '１' are refused)."""
    x = decimal(text) if not text.startswith("-") else None
    if x is None or not (math.isfinite(x) and x >= 0.0):
        raise argparse.ArgumentTypeError(f"must be a finite number >= 0, got {text[:20]!r}")
    return x


def bitrate(text: str) -> int:
    """argparse type: a whole bit rate 1000..10000000 bit/s (CAN FD data phases included)."""
    n = whole(text, 9)
    if n is None or not 1000 <= n <= 10_000_000:
        raise argparse.ArgumentTypeError(f"must be a whole number of bit/s, 1000 to 10000000, "
                                         f"got {text[:20]!r}")
    return n


def add_bus_arguments(parser) -> None:
    """--interface/--channel/--bitrate as python-can's own tools have them (dbc/bus.py open_bus
    takes them; the bit rate is also the fault model's, tools/harness/faults/)."""
    parser.add_argument("-i", "--interface", help="python-can interface (socketcan, remote, virtual, ...); "
                        "default: python-can's configuration")
    parser.add_argument("-c", "--channel", help="channel (vcan0, ws://127.0.0.1:PORT/, ...)")
    parser.add_argument("-b", "--bitrate", type=bitrate,
                        help="bitrate in bit/s (also the bus capacity of the flood model; default 500000 there)")


def add_key_arguments(parser) -> None:
    """The SecOC key options of a node process: --key-fd (from abs-sim run), --key-file (by
    hand), --no-secoc (unsafe); exactly one of them (dbc/secoc.py)."""
    g = parser.add_mutually_exclusive_group()
    g.add_argument("--key-fd", type=int, metavar="N",
                   help="read the run's 16-byte SecOC key from this inherited pipe (abs-sim run)")
    g.add_argument("--key-file", metavar="PATH",
                   help="the SecOC key: a 16-byte file only you can read (chmod 600)")
    g.add_argument("--no-secoc", action="store_true",
                   help="UNSAFE: control frames not authenticated; any node on the bus can forge them")


def node_key(args, prog: str) -> bytes | None:
    """The node's SecOC key from its options (None with --no-secoc); secoc.KeyFileError (one
    line) if it cannot be had or none was given."""
    if args.no_secoc:
        print(f"{prog}: SecOC off (--no-secoc): control frames are not authenticated; a node on "
              "the bus can forge them", file=sys.stderr)
        return None
    if args.key_fd is not None:
        try:
            return secoc.key_from_fd(args.key_fd)
        finally:
            try:
                os.close(args.key_fd)
            except OSError:
                pass
    if args.key_file is not None:
        return secoc.read_key_file(args.key_file)
    raise secoc.KeyFileError("SecOC needs --key-file PATH or --key-fd N (or --no-secoc, unsafe)")


def stop_flag() -> dict:
    """{"now": False}, set to True by SIGTERM or SIGINT: a node's loop checks it."""
    flag = {"now": False}
    for sig in (signal.SIGTERM, signal.SIGINT):
        signal.signal(sig, lambda *_: flag.update(now=True))
    return flag


def write_report(path: str | None, report) -> None:
    """A node's end-of-run report as JSON, if a path was given."""
    if path:
        text = json.dumps(report)  # one shot: the C encoder (json.dump streams in Python)
        with open(path, "w") as f:
            f.write(text)


def exit_now(status: int | None) -> None:
    """End a node process with `status` (None: 0) once its work is done, its files closed and
    its report written: the standard streams flushed, then os._exit, which skips the
    interpreter's teardown of numpy, cantools and the rest (about 0.08 s a process, at every
    stop of `abs-sim run`, where the launcher waits for each in turn)."""
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # closed or gone: nothing more to say
            pass
    os._exit(0 if status is None else status)
