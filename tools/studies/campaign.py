"""`abs-sim campaign`: the fault matrix on `paper`, nominal run first (issue 5).

Each row is one `abs-sim simulate --fault ...` run (firmware ECU, table
reference, seed 1 unless the row says "seed=N"): stopping distance and its
change against nominal, wheel-lock time above the cut-off, FAILSAFE entries
of the ECU, frames rejected by reason at each node, the third node's frames
sent and accepted, and whether the run crashed (an exception in the run is
caught, reported and counted as a crash). Rows marked "(run)" and the
kill:PROC@T rows run the real processes (`abs-sim run --fault ...`).
"""
from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from plant.scenario import DEFAULT_PRESET, load_scenario
from tools.analysis.kpi import trace_kpis
from tools.analysis.tables import render, table
from tools.harness.closedloop import RunConfig, run, trace_from_rows
from tools.harness.faults import LAUNCHER, REGISTRY, kills, kinds, parse_fault
from tools.harness.launcher import LaunchError, SystemConfig, fault_meta, run_system

#: ECU_DIAG.SensorFault by code (dbc/abs.dbc's value table)
SENSOR_FAULT_NAMES = {0: "-", 1: "WHEEL_SENSOR_FRONT", 2: "WHEEL_SENSOR_REAR", 3: "WHEEL_SENSORS_BOTH",
                      4: "ACCELEROMETER", 5: "WHEEL_LOCKED"}
#: Every row runs the firmware ECU, in memory as between the processes (`abs-sim run`'s default):
#: the nominal row is `abs-sim simulate --scenario paper`.
ECU = "fixed"

MATRIX = ("drop:0.01", "drop:0.05", "drop:0.2", "burst:PLANT:2:0.01", "burst:PLANT:2:0.1",
          "burst:ECU:2:0.01", "burst:ECU:2:0.1", "dup:0.05", "reorder:0.05", "corrupt:0.01",
          "corrupt:0.05", "stale:0.05", "delay:1", "delay:2")
#: a third node on the bus (spoof:VALVE_CMD seed=0: a counter offset of 0, the spoofed
#: frames win every counter check from t = 0)
THIRD = ("flood:0x000:2000", "flood:0x000:4000:2", "flood:0x7FF:4000", "flood:0x110:4000:2",
         "spoof:WHEEL_SPEEDS:2", "spoof:REFERENCE_SLIP:2", "spoof:BRAKE_DEMAND:2", "spoof:VALVE_CMD:2",
         "spoof:VALVE_CMD:2:0.02", "spoof:VALVE_CMD seed=0", "fuzz:100000")
#: attackers who read the bus (issue 10): the counter-following injector and a replayed recording
#: (with SecOC, the default, and without it: `no-secoc`, as `--no-secoc`)
ATTACK = tuple(f"{f}{extra}" for f in ("follow:VALVE_CMD:2", "follow:WHEEL_SPEEDS:2",
                                       "replay:VALVE_CMD", "replay:WHEEL_SPEEDS")
               for extra in ("", " no-secoc")) + ("follow:VALVE_CMD:2 (run)",)
QUICK = ("drop:0.05", "burst:PLANT:2:0.1", "burst:ECU:2:0.1", "corrupt:0.01", "flood:0x000:4000:2",
         "spoof:VALVE_CMD:2", "fuzz:100000")
#: faults of the sensors themselves (issue 12): the plant's sensors, the ECU's plausibility checks
#: (ecu/firmware/refspeed.py) and their fallbacks; the last "(run)" between the processes
SENSOR = ("wheel-dead:front:2", "wheel-dead:rear:2", "wheel-noise:rear:5:2", "wheel-dropout:front:5",
          "accel-stuck:2", "accel-stuck:0.5", "wheel-dead:front:2 (run)")
#: real processes on the hub: bus faults in `abs-sim run`, and process kills
PROCESS = ("drop:0.05 (run)", "fuzz:20000 (run)", "kill:ecu@2", "kill:hub@2", "kill:logger@2",
           "kill:plant@2")
_ROWS = MATRIX + THIRD + ATTACK + SENSOR + PROCESS
#: every registered kind has a row: one without a row above gets its example's
FULL = _ROWS + tuple(k.example for k in kinds()
                     if k.kind not in {entry.split()[0].partition(":")[0] for entry in _ROWS})


def _split(entry: str) -> tuple[str, int, bool, bool]:
    """'spoof:VALVE_CMD seed=0 no-secoc' -> (fault, seed, as processes?, SecOC on?)."""
    words = entry.split()
    seed = next((int(w[5:]) for w in words if w.startswith("seed=")), 1)
    acts = REGISTRY[words[0].partition(":")[0]].where
    return words[0], seed, "(run)" in words or acts == LAUNCHER, "no-secoc" not in words


def _result_row(label: str, trace) -> dict:
    """A row from a finished run's trace and its fault meta (in memory or from the processes)."""
    meta = trace.meta
    k = trace_kpis(trace)
    rejected = {f"{node}_{r}": n for node in ("ecu", "plant")
                for r, n in (meta.get(f"{node}_rejected_frames") or {}).items() if n}
    codes = np.asarray(trace.sensor_fault, dtype=float)
    codes = codes[np.isfinite(codes)]
    row = {"fault": label, "crashed": False, "stopping_distance_m": k["stopping_distance_m"],
           "wheel_lock_s": k["wheel_lock_s"], "failsafe_entries": meta.get("failsafe_entries"),
           "rejected_frames": rejected, "plant_fallback_periods": meta.get("fallback_periods"),
           # issue 12: the ECU's ECU_DIAG.SensorFault (the last non-zero code) and its speed error
           "sensor_fault": SENSOR_FAULT_NAMES.get(int(codes[codes > 0][-1]) if (codes > 0).any() else 0),
           "vehicle_speed_error_rms": k.get("vehicle_speed_error_rms")}
    t = meta.get("third_node")
    if t is not None:
        row.update(third_node_sent=t["sent"], third_node_accepted=t["accepted"])
    return row


def process_row(fault: str, scenario: str = "paper", seed: int = 1, label: str | None = None,
                secoc: bool = True, controller: str = "odafnc", ecu: str = ECU,
                preset: str | None = None) -> dict:
    """One `abs-sim run` with a bus fault (lockstep) or a process killed at a simulated time,
    on `preset` (None: the scenario's own, else the default)."""
    f = parse_fault(fault)
    label = label or fault
    work = Path(tempfile.mkdtemp(prefix="abs-campaign-"))
    killed = kills((f,))
    try:
        result = run_system(SystemConfig(scenario=scenario, log=str(work / "run.log"), kills=killed,
                                         faults=() if killed else (fault,), seed=seed,
                                         secoc=secoc, controller=controller, ecu=ecu,
                                         preset=preset))
    except LaunchError as exc:
        return {"fault": label, "crashed": True, "error": str(exc), "stopping_distance_m": None,
                "wheel_lock_s": None, "failsafe_entries": None, "rejected_frames": {}}
    finally:
        shutil.rmtree(work, ignore_errors=True)
    if "plant" not in result:  # the plant itself was killed: no stop to measure
        return {"fault": label, "crashed": False, "exit_status": result["exit_status"],
                "failsafe_entries": result.get("ecu", {}).get("failsafe_entries"),
                "rejected_frames": {}, "stopping_distance_m": None, "wheel_lock_s": None,
                "note": "plant killed: no trace; the log holds the run up to the kill"}
    plant = result["plant"]
    trace = trace_from_rows(plant["rows"], RunConfig(load_scenario(scenario, preset), controller,
                                                     ecu=ecu),
                            plant["stopped"], segment_starts=plant.get("segment_starts"))
    trace.meta.update(fault_meta(result))
    return {**_result_row(label, trace), "exit_status": result["exit_status"]}


def row(entry: str | None, scenario: str = "paper", controller: str = "odafnc",
        ecu: str = ECU, preset: str | None = None) -> dict:
    """One run of the matrix: 'FAULT', 'FAULT seed=N', 'FAULT (run)', 'FAULT no-secoc'
    (None: nominal), of `controller` (any registered --controller name but a bound), on
    `preset` (plant/scenario.py PRESETS; None: the default)."""
    fault, seed, processes, secoc = _split(entry) if entry else (None, 1, False, True)
    if processes:
        return process_row(fault, scenario, seed, label=entry, secoc=secoc,
                           controller=controller, ecu=ecu, preset=preset)
    cfg = RunConfig(load_scenario(scenario, preset), controller, ecu=ecu, seed=seed, secoc=secoc,
                    faults=(parse_fault(fault),) if fault else ())
    try:
        trace = run(cfg)
    except Exception as exc:  # noqa: BLE001 - a crash is a result of the campaign
        return {"fault": entry or "nominal", "crashed": True, "error": f"{type(exc).__name__}: {exc}",
                "stopping_distance_m": None, "wheel_lock_s": None, "failsafe_entries": None,
                "rejected_frames": {}}
    return _result_row(entry or "nominal", trace)


def campaign(faults=FULL, progress=None, controller: str = "odafnc", ecu: str = ECU,
             preset: str = DEFAULT_PRESET) -> dict:
    """The nominal run and every fault row of `controller` (--ecu `ecu` for the ODAFNC) on
    `paper` braked on `preset`'s car; progress(i, n, fault) is called before each."""
    rows = []
    todo = (None, *faults)
    for i, fault in enumerate(todo):
        if progress:
            progress(i, len(todo), fault or "nominal")
        rows.append(row(fault, controller=controller, ecu=ecu, preset=preset))
    nominal = rows[0]["stopping_distance_m"]
    for r in rows:
        d = r["stopping_distance_m"]
        r["change_vs_nominal"] = (d / nominal - 1.0) if (d is not None and nominal) else None
    result = {"scenario": "paper", "preset": preset, "rows": rows}
    if (controller, ecu) != ("odafnc", ECU):  # the default (the firmware) is not named
        result.update(controller=controller, ecu=ecu)
    return result


def _cells(r: dict) -> tuple:
    """The table cells of one campaign row."""
    d = "n/a" if r["stopping_distance_m"] is None else f"{r['stopping_distance_m']:.2f}"
    c = "n/a" if r.get("change_vs_nominal") is None else f"{100 * r['change_vs_nominal']:+.1f} %"
    lock = "n/a" if r["wheel_lock_s"] is None else f"{r['wheel_lock_s']:.2f}"
    rej = ", ".join(f"{k} {v}" for k, v in r["rejected_frames"].items()) or "-"
    fs = "n/a" if r["failsafe_entries"] is None else r["failsafe_entries"]
    acc = r.get("third_node_accepted")
    third = "-" if acc is None else \
        f"{r['third_node_sent']} / {sum(acc['ecu'].values())}, {sum(acc['plant'].values())}"
    return (r["fault"], d, c, lock, fs, r.get("plant_fallback_periods", "n/a"), rej, third,
            r.get("sensor_fault", "n/a"), "yes" if r["crashed"] else "no")


#: Column names of the campaign table (text and Markdown).
COLUMNS = ("fault", "stopping distance m", "change", "wheel lock s", "FAILSAFE entries",
           "plant fallback periods", "rejected frames", "third node: sent / accepted ECU, plant",
           "sensor fault", "crashed")


def markdown(result: dict) -> str:
    """The campaign as a Markdown table (docs/RELIABILITY.md)."""
    lines = ["| " + " | ".join(COLUMNS) + " |", "|" + "---|" * len(COLUMNS)]
    lines += ["| " + " | ".join(str(c) for c in _cells(r)) + " |" for r in result["rows"]]
    return "\n".join(lines)


def text(result: dict) -> str:
    """The campaign as an aligned text table (rich; plain when not on a terminal)."""
    return render(table(COLUMNS, [_cells(r) for r in result["rows"]], right=(1, 2, 3, 4, 5)))
