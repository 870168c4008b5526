"""`abs-sim bench`: step time of the fixed and the float ECU, and transient bytes per step.

Each ECU is driven ACTIVE by the same deterministic raw input sequence (a
slip error sweeping +-0.1 around a 0.2 reference at a slowly falling speed),
warmed up, then timed step by step with perf_counter_ns, the two ECUs in
alternating blocks of 100 steps (time_both: a drift of the machine's speed
falls on both alike).

realtime_factor.in_process: `abs-sim simulate --scenario paper` (the fixed ECU, SecOC on)
as it runs in a fresh process: its simulated time over the wall time of the run itself
(tools/harness/closedloop.run: node set-up, the firmware's tables, the DBC, the closed loop), the
imports excluded, each run in its own child process so no cache of an earlier run helps:
    python -m tools.studies.bench --realtime paper   (one run, one JSON line)
"""
from __future__ import annotations

import argparse
import cProfile
import importlib
import io
import json
import math
import pstats
import statistics
import subprocess
import sys
import time
import tracemalloc
from dataclasses import replace

from dbc import scaling
from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.firmware.calibration_q import derive
from ecu.firmware.controller import FixedOdafnc
from ecu.firmware.mode import VALID_ALL
from ecu.floatref.controller import EcuInputs, FloatOdafnc
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run

RULES = (9, 25, 49, 81)
BLOCK = 100  # steps of one controller before the other's (time_both)
CHANNELS = (2, 4)


def input_sequence(n: int, channels: int) -> list[tuple]:
    """Raw inputs (wheel list, speed, ref list, demand, valid) that keep the ECU ACTIVE."""
    seq = []
    ref = scaling.encode_slip(0.2)
    radius = DEFAULT_CALIBRATION.wheel_radius
    for k in range(n):
        v = 25.0 - 10.0 * k / max(n, 1)
        slips = [0.2 + 0.1 * math.sin(0.05 * k + ch) for ch in range(channels)]
        wheels = [scaling.encode_wheel_speed(v * (1.0 - s) / radius) for s in slips]
        seq.append((wheels, scaling.encode_vehicle_speed(v), [ref] * channels,
                    scaling.BRAKE_DEMAND_FULL, VALID_ALL))
    return seq


def _percentile(xs: list[float], q: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(math.ceil(q * len(s))) - 1)]


def _fixed_stepper(cal: OdafncCalibration, seq):
    """A function k -> the time (us) of the firmware's step on seq[k]."""
    fw = FixedOdafnc(derive(cal))

    def one(k: int) -> float:
        w, v, r, d, ok = seq[k]
        t0 = time.perf_counter_ns()
        fw.step(k, w, v, r, d, ok)
        return (time.perf_counter_ns() - t0) / 1000.0
    return one


def _float_stepper(cal: OdafncCalibration, seq):
    """A function k -> the time (us) of the float reference's step on seq[k] (decoded)."""
    ecu = FloatOdafnc(cal)
    decoded = [EcuInputs(tuple(x * scaling.WHEEL_SPEED_LSB for x in w), v * scaling.VEHICLE_SPEED_LSB,
                         tuple(x * scaling.SLIP_LSB for x in r), d / scaling.BRAKE_DEMAND_FULL)
               for w, v, r, d, _ in seq]

    def one(k: int) -> float:
        inp = decoded[k]
        t0 = time.perf_counter_ns()
        ecu.step(inp)
        return (time.perf_counter_ns() - t0) / 1000.0
    return one


def time_both(cal: OdafncCalibration, seq, warmup: int, block: int = BLOCK) -> tuple[list, list]:
    """Per-step times (us) of the firmware and of the float reference, each over seq after
    `warmup` steps, run in alternating blocks of `block` steps: the machine's speed drifting
    during the run (other load, clock changes) then falls on both alike, and the ratio of
    their medians stays the ratio of the steps."""
    fixed, flt = _fixed_stepper(cal, seq), _float_stepper(cal, seq)
    out_fixed, out_float = [], []
    for start in range(0, len(seq), block):
        for one, out in ((fixed, out_fixed), (flt, out_float)):
            for k in range(start, min(start + block, len(seq))):
                t = one(k)
                if k >= warmup:
                    out.append(t)
    return out_fixed, out_float


def transient_bytes(cal: OdafncCalibration, seq, warmup: int) -> dict:
    """Peak traced bytes above the resting level during single firmware steps."""
    fw = FixedOdafnc(derive(cal))
    for k, (w, v, r, d, ok) in enumerate(seq[:warmup]):
        fw.step(k, w, v, r, d, ok)
    tracemalloc.start()
    peaks = []
    for k, (w, v, r, d, ok) in enumerate(seq[warmup:]):
        base = tracemalloc.get_traced_memory()[0]
        tracemalloc.reset_peak()
        fw.step(k, w, v, r, d, ok)
        peaks.append(tracemalloc.get_traced_memory()[1] - base)
    retained = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    return {"max": max(peaks), "median": statistics.median(peaks), "traced_after": retained}


def summary(times: list[float]) -> dict:
    return {"median": statistics.median(times), "p99": _percentile(times, 0.99)}


#: Modules tools.harness.closedloop.run imports on first use (the firmware behind ecu/registry.py
#: BUILTINS, the float reference's rule grid for theta_meta, the settings): imported
#: before the clock starts, as "imports excluded" says (this module imports most of them
#: anyway; `imported_in_run` shows any the run still imports, tests/test_bench.py).
RUN_IMPORTS = ("dbc.scaling", "ecu.settings", "ecu.firmware.calibration_q",
               "ecu.firmware.controller", "ecu.floatref.controller", "ecu.floatref.fuzzy_basis",
               "ecu.calibration.refspeed")


def realtime_once(scenario_name: str = "paper") -> dict:
    """One `simulate` run on the paper's car (the preset of the measurements in
    docs/BENCHMARKS.md, whatever the scenario names) in this process (modules imported
    first, not timed): simulated s,
    wall s of tools.harness.closedloop.run and their ratio; `imported_in_run`: the modules still
    imported inside the timed run (none expected)."""
    for name in RUN_IMPORTS:
        importlib.import_module(name)
    cfg = RunConfig(load_scenario(scenario_name, "paper"), "odafnc", "table", "fixed",
                    calibration=DEFAULT_CALIBRATION)  # `simulate --preset paper --reference table`
    before = set(sys.modules)
    t0 = time.perf_counter()
    trace = run(cfg)
    wall = time.perf_counter() - t0
    sim = float(trace.t[-1])
    imported = sorted(m for m in set(sys.modules) - before if m.split(".")[0] in _OURS)
    return {"sim_s": sim, "wall_s": wall, "factor": sim / wall, "imported_in_run": imported}


_OURS = ("dbc", "ecu", "plant", "tools")


def realtime_factor(scenario_name: str = "paper", runs: int = 3) -> dict:
    """realtime_factor of `abs-sim bench --json`: the median of `runs` runs, each in a fresh
    child process (python -m tools.studies.bench --realtime), and every run's figures."""
    rows = []
    for _ in range(runs):
        out = subprocess.run([sys.executable, "-m", "tools.studies.bench", "--realtime", scenario_name],
                             capture_output=True, text=True, check=True).stdout
        rows.append(json.loads(out.strip().splitlines()[-1]))
    return {"in_process": statistics.median(r["factor"] for r in rows), "scenario": scenario_name,
            "runs": rows}


def run_bench(steps: int = 5000, scaling_steps: int = 2000, warmup: int = 500) -> dict:
    """All measurements as the JSON object of `abs-sim bench --json`."""
    cal = DEFAULT_CALIBRATION
    seq = input_sequence(steps + warmup, cal.channels)
    result = {
        "config": {"rules": cal.rules, "channels": cal.channels, "period_ms": cal.period * 1e3,
                   "steps": steps, "warmup": warmup},
        "ecu_step_us": dict(zip(("fixed", "float"), map(summary, time_both(cal, seq, warmup)))),
        "transient_bytes_per_step": transient_bytes(cal, seq[: warmup + 1000], warmup),
        "realtime_factor": realtime_factor(),
        "scaling": [],
    }
    for h in RULES:
        for c in CHANNELS:
            cal_hc = replace(cal, sets_per_input=math.isqrt(h), channels=c)
            seq_hc = input_sequence(scaling_steps + warmup, c)
            fixed, flt = time_both(cal_hc, seq_hc, warmup)
            result["scaling"].append({"rules": h, "channels": c,
                                      "fixed_median_us": statistics.median(fixed),
                                      "float_median_us": statistics.median(flt)})
    return result


def text(r: dict) -> str:
    """The measurements as a readable table."""
    e = r["ecu_step_us"]
    tb = r["transient_bytes_per_step"]
    lines = [
        f"paper configuration: h = {r['config']['rules']} rules, {r['config']['channels']} channels, "
        f"{r['config']['steps']} steps after {r['config']['warmup']} warm-up",
        f"  fixed step: median {e['fixed']['median']:.1f} us, p99 {e['fixed']['p99']:.1f} us",
        f"  float step: median {e['float']['median']:.1f} us, p99 {e['float']['p99']:.1f} us",
        f"  transient bytes per fixed step: median {tb['median']:.0f}, max {tb['max']}",
        f"  simulate on {r['realtime_factor']['scenario']} in process: "
        f"{r['realtime_factor']['in_process']:.1f}x real time (median of "
        f"{len(r['realtime_factor']['runs'])} fresh processes)",
        "",
        "| rules | channels | fixed median us | float median us |",
        "|---|---|---|---|",
    ]
    for s in r["scaling"]:
        lines.append(f"| {s['rules']} | {s['channels']} | {s['fixed_median_us']:.1f} | {s['float_median_us']:.1f} |")
    return "\n".join(lines)


def profile(what: str, top: int = 20) -> str:
    """cProfile's top entries (own time) of the firmware step (3000 steps after 500 warm-up
    on input_sequence) or of one `simulate` run on paper (docs/BENCHMARKS.md)."""
    pr = cProfile.Profile()
    if what == "step":
        seq = input_sequence(3500, DEFAULT_CALIBRATION.channels)
        fw = FixedOdafnc(derive(DEFAULT_CALIBRATION))
        for k, (w, v, r, d, ok) in enumerate(seq[:500]):
            fw.step(k, w, v, r, d, ok)
        pr.enable()
        for k, (w, v, r, d, ok) in enumerate(seq[500:]):
            fw.step(k, w, v, r, d, ok)
        pr.disable()
    else:
        cfg = RunConfig(load_scenario("paper", "paper"), "odafnc", "table", "fixed",
                        calibration=DEFAULT_CALIBRATION)
        pr.enable()
        run(cfg)
        pr.disable()
    out = io.StringIO()
    pstats.Stats(pr, stream=out).sort_stats("tottime").print_stats(top)
    return out.getvalue()


def main(argv=None) -> int:
    """python -m tools.studies.bench --realtime SCENARIO (one in-process run, one JSON line) or
    --profile step|simulate (cProfile's top entries)."""
    p = argparse.ArgumentParser(prog="python -m tools.studies.bench")
    g = p.add_mutually_exclusive_group(required=True)
    g.add_argument("--realtime", metavar="SCENARIO",
                   help="time one `simulate` run of SCENARIO in this process")
    g.add_argument("--profile", choices=("step", "simulate"),
                   help="profile the firmware step or a simulate run on paper")
    args = p.parse_args(argv)
    if args.profile:
        print(profile(args.profile))
    else:
        print(json.dumps(realtime_once(args.realtime)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
