"""`python -m ecu`: the ECU node on a python-can bus (one OS process).

Lockstep: the frames off the bus go to the node's period function through
tools/harness/link.py (`EcuPort`, `BusLink`), the same as in `abs-sim simulate`: a
cycle runs when WHEEL_SPEEDS arrives; with --fault (bus faults,
tools/harness/faults/) the frames of each plant period are collected up to the
plant's WHEEL_SPEEDS, the third node's frames (the first ones of the period;
their number follows from the same seed) are kept apart, the injector acts
on the plant's frames, and the cycle runs on the ECU's period clock. Realtime: a cycle runs on the ECU's own
schedule every period (time.monotonic), from the arrival of the plant's
first WHEEL_SPEEDS, on the latest valid inputs; a cycle that starts more
than one period late counts as a deadline miss, and the start jitter is
measured (bus faults need lockstep). Stops on SIGTERM; --stats writes the
counts and timing as JSON. SecOC (dbc/secoc.py): the key comes from --key-fd
(abs-sim run's inherited pipe) or --key-file (by hand; refused if group or
others can read it); --no-secoc (unsafe) turns authentication off.
"""
from __future__ import annotations

import argparse
import statistics
import sys
import time
from dataclasses import replace

from dbc.bus import BusError, close_bus, frame_receiver, open_bus, send_frames
from dbc.rx import ACCEPTED, secoc_report, wrong_key
from dbc.secoc import KeyFileError
from ecu.calibration import CAR_CALIBRATIONS, DEFAULT_CALIBRATION
from ecu import registry
from ecu.node import TRIGGER, EcuNode
from ecu.numbers import decimal
from ecu.settings import apply_settings
from tools.harness.faults import FaultError, node_faults
from tools.harness.link import BusLink, EcuPort
from tools.harness.proc import (OneLineParser, add_bus_arguments, add_key_arguments, exit_now, node_key,
                        non_negative_number, positive_number, stop_flag, write_report)


def reference(text: str) -> str:
    """argparse type of --reference: the plant's choices (plant/road_observer.py parse_source);
    the ECU only tells onboard (its own estimate) from the others (REFERENCE_SLIP read)."""
    if text in ("onboard", "table", "optimizer"):
        return text
    if text.startswith("fixed:"):
        value = decimal(text[len("fixed:"):])
        if value is not None and 0.0 < value < 1.0:
            return text
    raise argparse.ArgumentTypeError(f"must be table, optimizer, onboard or fixed:X with 0 < X < 1, "
                                     f"got {text!r}")


def parse(argv):
    p = OneLineParser(prog="python -m ecu", description=__doc__.splitlines()[0])
    add_bus_arguments(p)
    p.add_argument("--ecu", choices=registry.names(), default="fixed",
                   help="the controller, any registered one (ecu/registry.py): fixed (the "
                        "firmware ODAFNC), float (its float64 reference), a baseline or an "
                        "installed plug-in's name")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep",
                   help="lockstep: a cycle per WHEEL_SPEEDS (default); realtime: its own period clock")
    p.add_argument("--period", type=positive_number, default=DEFAULT_CALIBRATION.period,
                   help="s, the ECU cycle (default: the calibration's 0.005)")
    p.add_argument("--stats", help="write counts and timing (JSON) here on exit")
    p.add_argument("--ready", help="touch this file once the bus is open")
    p.add_argument("--fault", action="append", default=[], metavar="KIND[:ARGS]",
                   help="bus fault on the frames this node receives (lockstep only; tools/harness/faults/)")
    p.add_argument("--seed", type=int, default=0, help="seed of the fault injector")
    p.add_argument("--fault-origin", type=non_negative_number, default=0.0, metavar="S",
                   help="s of the run before the brake application (the scenario's cruise_s, "
                        "in whole periods as the plant counts them): fault start times count "
                        "from the brake (abs-sim run passes it)")
    p.add_argument("--calibration", choices=tuple(CAR_CALIBRATIONS), default="compact",
                   help="the car the ECU is calibrated for (its nominal model; default: compact, "
                        "the default preset's car; abs-sim run passes its scenario's)")
    p.add_argument("--ecu-set", action="append", default=[], metavar="NAME=VALUE",
                   help="override one calibration value in its SI unit (repeatable; ecu/settings.py)")
    p.add_argument("--reference", type=reference, default="onboard",
                   help="table | optimizer | onboard | fixed:X, as the plant's --reference and abs-sim "
                        "run's (default: onboard): onboard, the ODAFNC estimates its own reference "
                        "slip (ecu/*/peak_slip.py) and reads no REFERENCE_SLIP; any other, it reads "
                        "the plant's REFERENCE_SLIP")
    add_key_arguments(p)
    return p.parse_args(argv)


def _fault_report(link: BusLink) -> dict:
    """The report's entries of the bus faults: faults_applied, third_node_accepted (ECU side)."""
    if not link.faults:
        return {}
    return {"faults_applied": link.report("ecu")["faults_applied"], "third_node_accepted": link.accepted["ecu"]}


def run(args, bus, node: EcuNode, stop, sent: dict) -> dict:
    """The node's loop until SIGTERM; its report. `sent` counts the frames sent, per id."""
    late: list[float] = []
    recv = frame_receiver(bus)  # (can_id, payload) or None (dbc/bus.py)

    def transmit(frames):
        send_frames(bus, frames)  # a cycle's frames in one write; CAN FD for the secured ones
        for fid, _ in frames:
            sent[str(fid)] = sent.get(str(fid), 0) + 1

    link = BusLink(args.fault, args.seed, node.codec.db, args.period, args.bitrate,
                   origin=round(args.fault_origin / args.period) * args.period)
    if args.mode == "lockstep":  # the period function with the faults (tools/harness/link.py)
        port = EcuPort(node, link)
        while not stop["now"]:
            frame = recv(0.05)
            if frame is not None:
                transmit(port.push(*frame))
    else:
        # The schedule starts when the plant's first trigger frame (sent last in its period)
        # arrives: a cycle before it would see every input invalid, and FAILSAFE latches
        # for as long as the brake is applied (the whole run).
        trigger_id = node.codec.by_name[TRIGGER].frame_id
        start = None
        while start is None and not stop["now"]:
            frame = recv(0.05)
            if frame is not None:
                status = node.feed(*frame, now=0.0)
                if frame[0] == trigger_id and status in ACCEPTED:  # the plant's, authentic
                    start = time.monotonic()
        k = 0
        while not stop["now"]:
            due = start + k * args.period
            while True:
                frame = recv(max(0.0, due - time.monotonic()))
                if frame is None:
                    break
                node.receive(*frame, now=time.monotonic() - start, lockstep=False)
            now = time.monotonic()
            lateness = now - due
            late.append(lateness)
            if lateness > args.period:
                node.deadline_misses += 1
            transmit(node.cycle(now - start))
            k += 1
    stats = {"cycles": node.tick, "deadline_misses": node.deadline_misses, "rx_counts": node.rx.counts,
             "failsafe_entries": node.failsafe_entries, "sent": sent,
             "theta_initial": node.theta_initial, "theta_final": node.theta_si(),
             "secoc": secoc_report(node.rx), **_fault_report(link)}
    if node.onboard:  # the estimator's y_m and s_hat per cycle (not on the bus)
        stats["onboard_reference"] = node.onboard_log
    if late:
        s = sorted(late)
        stats["start_jitter_ms"] = {"median": 1e3 * statistics.median(s),
                                    "p99": 1e3 * s[int(0.99 * (len(s) - 1))], "max": 1e3 * s[-1]}
    return stats


def main(argv=None) -> int:
    args = parse(argv)
    try:
        cal = replace(apply_settings(CAR_CALIBRATIONS[args.calibration], args.ecu_set),
                      period=args.period)
    except ValueError as exc:
        print(f"ecu: bad --ecu-set: {exc}", file=sys.stderr)
        return 2
    try:
        args.fault = node_faults(args.fault, args.mode)
        key = node_key(args, "ecu")  # the key before the bus (bad options are reported first)
        node = EcuNode(args.ecu, cal, key=key, onboard=args.reference == "onboard")  # a plug-in may not load
        bus = open_bus(args.interface, args.channel, args.bitrate)
    except (KeyFileError, FaultError, BusError, registry.RegistryError) as exc:
        print(f"ecu: {exc}", file=sys.stderr)
        return 2
    stop = stop_flag()
    if args.ready:
        open(args.ready, "w").close()
    sent: dict[str, int] = {}
    try:
        stats = run(args, bus, node, stop, sent)
    except Exception as exc:  # noqa: BLE001 - the bus has gone (hub killed)
        print(f"ecu: lost the bus ({type(exc).__name__}); stopping", file=sys.stderr)
        close_bus(bus)
        write_report(args.stats, {"cycles": node.tick, "bus_lost": True, "rx_counts": node.rx.counts,
                                  "deadline_misses": node.deadline_misses,
                                  "failsafe_entries": node.failsafe_entries,
                                  "sent": sent})
        return 3
    close_bus(bus)
    write_report(args.stats, stats)
    problem = wrong_key(stats["secoc"])
    if problem is None and stats["secoc"] is not None and not stats["secoc"]["accepted"]:
        problem = "nothing authenticated arrived: no input was ever valid"
    if problem is None and node.plant_period_us is not None:
        problem = (f"the plant runs a period of {node.plant_period_us / 1000:g} ms, this ECU "
                   f"{node.period_us / 1000:g} ms (--period): it did not regulate; give both "
                   "nodes the same --period")
    if problem:
        print(f"ecu: {problem}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    exit_now(main())  # tools/harness/proc.py: no interpreter teardown after the report
