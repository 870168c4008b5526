"""`python -m tools.harness.logger`: writes every frame on the bus with python-can's writers.

The format follows the suffix (python-can's can.Logger): .log candump
(default), .asc, .blf, ...; CAN FD frames (the secured control frames) as
python-can writes them: candump `ID##<flags><data>`, ASC `CANFD` lines, BLF
CAN_FD_MESSAGE records. Stops on SIGTERM, flushing the file; --stats
writes the number of frames logged per can_id (identifier and flags,
dbc/frames.py; JSON). A write error (a full disk, say) is reported as such,
with the number of frames taken from the bus until then, and exit status 4;
a lost bus is exit status 3; a hub that closes the connection (its clean
end, a websocket close frame) ends the log with one line and status 0.

--time wall (default) stamps each frame with the wall clock at which it
arrived; --time sim stamps it with the simulated time of a lockstep run
(SimClock), counted from the first frame's own (wall-clock) stamp: the bus
order of the frames is kept, only the stamps change. The origin is the wall
clock, not 0, because can-utils' log2asc takes a timestamp below 1 s for "no
start time yet" (it repeats its header and shifts every later frame by 1 s),
and so that the ASC and BLF headers carry the real date of the run.
"""
from __future__ import annotations

import math
import sys
import time

import can

from dbc import e2e
from dbc.bus import BusError, can_id, close_bus, open_bus
from dbc.codec import data_id, load
from dbc.frames import MAX_DLC, wire_bits
from dbc.remote import WebsocketClosed
from tools.harness.faults import DEFAULT_BITRATE
from tools.harness.proc import (OneLineParser, add_bus_arguments, exit_now, positive_number, stop_flag,
                        write_report)

PERIOD_MESSAGE = "WHEEL_SPEEDS"  # the plant's last frame of a period; its cycle time is the period
#: Clean ends of a websocket (RFC 6455 status codes): normal closure, going away.
CLEAN_CLOSE = (1000, 1001)
#: s the logger goes on taking frames after it was told to stop (what was still queued).
DRAIN_S = 2.0


class _WriteError(Exception):
    """The log file could not be written (args[0]: the OSError)."""


class SimClock:
    """Simulated-time stamps for the frames of a lockstep run, from their bus order alone.

    In lockstep the plant sends the frames of period k (a third node's, if a
    fault adds one, then REFERENCE_SLIP, BRAKE_DEMAND, [PLANT_TRUTH_A/B] and
    WHEEL_SPEEDS last) and waits for the ECU's cycle (VALVE_CMD ... ECU_DIAG),
    which belongs to period k too. So period k + 1 opens with the first frame
    that is not the ECU's after period k's WHEEL_SPEEDS. A frame of period k
    is stamped origin + k * period + the worst-case transmission time of the
    frames before it in that period at `bitrate` (dbc/frames.py wire_bits: a CAN FD
frame's data phase at 4 times the rate):
    the first frame of a period at exactly origin + k * period, the first of
    the run at origin (None: the first frame's own timestamp).
    The stamps never go backwards and stay inside their period (a period
    whose frames would not fit on the wire gets equal stamps at its end).
    Only the plant's own WHEEL_SPEEDS closes a period: length and E2E CRC
    right, and its alive counter the successor of the last one counted (the
    plant's counter starts at 0, so a third node's copy with its own counter,
    or a fuzzer's junk on the identifier, is not counted). A third node whose
    copy carries the plant's own counter sequence (spoof:WHEEL_SPEEDS with
    counter offset 0, seed 0) is counted instead: its copy, sent ahead of the
    plant's frames, then closes each period, and every later frame is stamped
    one period late (measured on `paper`: the log spans the stop + 1 period).
    """

    def __init__(self, period: float, bitrate: int = DEFAULT_BITRATE, db=None,
                 origin: float | None = None) -> None:
        db = db or load()
        self.origin = origin
        ws = db.get_message_by_name(PERIOD_MESSAGE)
        self.period = period
        self.bitrate = bitrate
        self._ws_id, self._ws_length, self._ws_data_id = ws.frame_id, ws.length, data_id(ws)
        self._ecu_ids = {m.frame_id for m in db.messages
                         if "ECU" in (m.senders or []) and not m.is_extended_frame}
        self.k = 0  # the current period
        self._bits = 0  # bits on the wire in period k before the next frame
        self._replies = False  # period k's WHEEL_SPEEDS has been seen: the ECU's cycle follows
        self._counter: int | None = None  # alive counter of the last WHEEL_SPEEDS counted
        self._last = -math.inf

    def stamp(self, msg: can.Message) -> float:
        """The simulated time of the next frame on the bus, `msg` (frames in bus order)."""
        plain = not (msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame)
        if self._replies and not (plain and msg.arbitration_id in self._ecu_ids):
            self.k += 1  # the first frame after period k's ECU cycle opens period k + 1
            self._bits = 0
            self._replies = False
        if self.origin is None:
            self.origin = float(msg.timestamp)
        start = self.origin + self.k * self.period
        t = min(start + self._bits / self.bitrate, start + self.period * (1.0 - 1e-6))
        t = self._last = max(t, self._last)
        dlc = 0 if msg.is_remote_frame or msg.is_error_frame else len(msg.data)
        if not (msg.is_fd or dlc > MAX_DLC):
            dlc = min(dlc, MAX_DLC)
        self._bits += wire_bits(dlc, bool(msg.is_extended_id))  # FD: bit-rate switched
        if plain and msg.arbitration_id == self._ws_id and self._plant_ws(bytes(msg.data)):
            self._replies = True
        return t

    def _plant_ws(self, data: bytes) -> bool:
        """True if `data` is the plant's next WHEEL_SPEEDS (length, CRC, counter in sequence)."""
        if len(data) != self._ws_length or not e2e.crc_ok(self._ws_data_id, data):
            return False
        counter = e2e.counter_of(data)
        expected = 0 if self._counter is None else (self._counter + 1) % e2e.COUNTER_MODULO
        if counter != expected:
            return False
        self._counter = counter
        return True


def _clean_close(exc: BaseException) -> int | None:
    """The websocket status code if `exc` is python-can-remote's report of a clean close."""
    return exc.code if isinstance(exc, WebsocketClosed) and exc.code in CLEAN_CLOSE else None


def main(argv=None) -> int:
    p = OneLineParser(prog="python -m tools.harness.logger", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--log", default="run.log", help="output file; format by suffix")
    p.add_argument("--stats", help="write the frames logged per can_id here (JSON) at the end")
    p.add_argument("--ready", help="touch this file once the bus is open")
    p.add_argument("--time", choices=("wall", "sim"), default="wall",
                   help="frame timestamps: wall clock at arrival (default) or the simulated "
                        "time of a lockstep run from the frames' order, counted from the first "
                        "frame's wall-clock stamp")
    p.add_argument("--period", type=positive_number, default=None,
                   help="--time sim: the plant's period in s (default: the DBC cycle time of "
                        "WHEEL_SPEEDS)")
    args = p.parse_args(argv)
    clock = None
    try:
        if args.time == "sim":
            db = load()
            period = args.period or db.get_message_by_name(PERIOD_MESSAGE).cycle_time / 1000.0
            clock = SimClock(period, args.bitrate or DEFAULT_BITRATE, db)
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

    def write_error(exc: OSError) -> int:
        frames = sum(counts.values())
        print(f"logger: write error on {args.log}: {exc.strerror or exc}; {frames} frames taken "
              "from the bus, the log holds those written before the error", file=sys.stderr)
        return 4

    def log(msg) -> None:
        key = str(can_id(msg))
        counts[key] = counts.get(key, 0) + 1
        if clock is not None:
            msg.timestamp = clock.stamp(msg)
        try:
            writer.on_message_received(msg)
        except OSError as exc:  # the file's, not the bus's (a lost hub is OSError too)
            raise _WriteError(exc) from None

    def recv(timeout: float):
        """The next frame, or None; a message that is no frame (python-can cannot make one of
        it: more than 64 bytes, say) is counted and skipped, it does not end the log."""
        nonlocal malformed
        while True:
            try:
                return bus.recv(timeout=timeout)
            except ValueError:
                malformed += 1

    malformed = 0
    try:
        while not stop["now"]:
            msg = recv(0.05)
            if msg is not None:
                log(msg)
        # drain what is still queued after the stop request, for DRAIN_S at most: a sender
        # that keeps going would keep the log open for ever
        drain_end = time.monotonic() + DRAIN_S
        while (msg := recv(0.05)) is not None:
            log(msg)
            if time.monotonic() > drain_end:
                print(f"logger: frames still arriving {DRAIN_S:g} s after the stop (a sender "
                      "that did not stop); the log ends here", file=sys.stderr)
                break
    except _WriteError as exc:
        status = write_error(exc.args[0])
    except Exception as exc:  # noqa: BLE001 - the bus has gone (hub killed): keep what we have
        code = _clean_close(exc)
        if code is not None:
            print(f"logger: the hub closed the bus (websocket status {code}); "
                  f"{sum(counts.values())} frames in {args.log}", file=sys.stderr)
        else:
            print(f"logger: lost the bus ({type(exc).__name__}); the log is complete up to here",
                  file=sys.stderr)
            status = 3
    finally:
        try:
            writer.stop()
        except OSError as exc:  # the last buffered frames did not fit either
            if status != 4:
                status = write_error(exc)
        close_bus(bus)
    if malformed:
        print(f"logger: {malformed} message(s) on the bus were no CAN frame: skipped",
              file=sys.stderr)
    write_report(args.stats, counts)
    return status


if __name__ == "__main__":
    exit_now(main())  # tools/harness/proc.py: no interpreter teardown after the report
