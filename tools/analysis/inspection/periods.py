"""Period reconstruction for `abs-sim inspect`: the per-period signal arrays of a replayed
log and its simulated time axis.

The simulated time is not the log's time (lockstep runs faster than real time,
unless the log was written with `--log-time sim`): the k-th opened period is
t = k * (the DBC cycle time of WHEEL_SPEEDS); PLANT_TRUTH_B.SimTime checks
(and, after lost periods, re-anchors) that axis. The plant stops sending once
the vehicle is below 0.1 m/s, so the stop sample itself is not in the log:
when the log ends that close to the stop, it is added one period after the
last WHEEL_SPEEDS (`stop_inferred`), as the plant's own trace has it.
"""
from __future__ import annotations

import math

import numpy as np

from dbc.rx import TIMEOUT_PERIODS
from ecu.firmware.mode import STANDBY
from plant.model import STOP_SPEED
from tools.analysis.inspection.columns import ECU_COLUMNS, HELD, PLANT_COLUMNS, wheel_columns

#: The last logged speed may be this far above STOP_SPEED for the stop to be inferred, m/s.
STOP_MARGIN = 0.05


def message_stats(times: list[float], cycle: float | None) -> dict:
    """Count, rate and period statistics of one message's log timestamps; timeouts: gaps
    longer than TIMEOUT_PERIODS cycle times."""
    n = len(times)
    out = {"count": n, "rate_hz": None, "period_ms": None, "jitter_ms": None,
           "max_gap_ms": None, "timeouts": 0 if cycle else None}
    if n >= 2:
        t = np.asarray(times)
        d = np.diff(t)
        span = float(t[-1] - t[0])
        out["rate_hz"] = (n - 1) / span if span > 0 else None
        out["period_ms"] = {"min": 1e3 * float(d.min()), "mean": 1e3 * float(d.mean()),
                            "max": 1e3 * float(d.max())}
        out["jitter_ms"] = 1e3 * float(d.std())
        out["max_gap_ms"] = 1e3 * float(d.max())
        if cycle:
            out["timeouts"] = int(np.sum(d > TIMEOUT_PERIODS * cycle + 1e-9))
    return out


def sim_timeouts(rows: list[int], cycle: float | None, t: np.ndarray, period: float | None):
    """Gaps longer than TIMEOUT_PERIODS cycles on the simulated time axis (period rows -> t)."""
    if not cycle or not period or len(rows) < 2 or len(t) == 0:
        return 0 if cycle else None
    idx = np.asarray(rows)
    ts = np.where(idx < 0, t[0] + idx * period, t[np.clip(idx, 0, len(t) - 1)])
    return int(np.sum(np.diff(ts) > TIMEOUT_PERIODS * cycle + 1e-9))


def periods(plant_rows, ecu_rows, fresh_rows, ws_ok, period, warnings, ecu_valid=None):
    """Per-period arrays and the time axis (count of WHEEL_SPEEDS, checked against SimTime)."""
    n = len(plant_rows)
    cols: dict[str, np.ndarray] = {}
    for name, _, msg, sig in PLANT_COLUMNS:
        a = np.full(n, np.nan)
        for i, row in enumerate(plant_rows):
            d = row.get(msg)
            if d is None or d.get(sig) is None:
                continue
            if msg in fresh_rows[i] or name not in HELD:
                a[i] = d[sig]
        cols[name] = a
    for name, _, msg, sig in ECU_COLUMNS:
        a = np.full(n, np.nan)
        for i, row in enumerate(ecu_rows):
            d = row.get(msg)
            if d is not None and d.get(sig) is not None:
                a[i] = d[sig]
        cols[name] = a
    # VALVE_CMD valid at the end of each period (dbc/rx.py's timeout, as the plant receives it):
    # after the timeout the plant de-energises its valves
    cols["valve_cmd_valid"] = np.array([float(bool(v.get("VALVE_CMD"))) for v in ecu_valid]
                                       if ecu_valid is not None else np.ones(n), dtype=float)
    # ECU_CTRL_* come every second cycle: mark only the fresh ones in the CSV
    for name, _, msg, _ in ECU_COLUMNS:
        if name in HELD:
            a = cols[name]
            for i in range(1, n):
                if ecu_rows[i].get(msg) is ecu_rows[i - 1].get(msg):
                    a[i] = np.nan
    axis = {"period_s": period, "periods": n, "offset_periods": 0, "resyncs": 0,
            "simtime_max_deviation_ms": None, "consistent": None, "stop_inferred": False}
    k = np.arange(n, dtype=float)
    if n == 0 or period is None:
        cols["k"] = k
        cols["t"] = k * (period or 0.0)
        return cols, axis
    sim = cols["sim_time"]
    ok = ~np.isnan(sim)
    first_offset = next((round(sim[i] / period) - i for i in range(n) if ok[i]), 0)
    offset = first_offset
    resyncs = 0
    dev = 0.0
    t = np.empty(n)
    for i in range(n):
        if ok[i]:
            d = abs(sim[i] - (i + offset) * period)
            dev = max(dev, d)  # before any re-anchoring: how far the count is off
            if d > 0.75 * period:
                offset = round(sim[i] / period) - i
                resyncs += 1
        t[i] = (i + offset) * period
    if ok.any():
        axis["simtime_max_deviation_ms"] = float(1e3 * dev)
        axis["consistent"] = bool(resyncs == 0 and dev <= 0.5e-3 + 1e-9)
    axis["offset_periods"] = int(first_offset)
    axis["resyncs"] = resyncs
    if resyncs:
        warnings.append(f"the WHEEL_SPEEDS count lost step with PLANT_TRUTH_B.SimTime {resyncs} "
                        "time(s) (periods missing from the log): the time axis was re-anchored")
    if not all(ws_ok):
        warnings.append(f"{ws_ok.count(False)} period(s) without a good WHEEL_SPEEDS frame (lost, or "
                        "failed the checks; the counter of the next one tells): they hold the "
                        "previous good values")
    cols["k"] = k
    cols["t"] = t
    return cols, axis


def ffill(a: np.ndarray, initial: float = 0.0) -> np.ndarray:
    """a with each NaN replaced by the last value before it (`initial` before the first)."""
    out = a.copy()
    last = initial
    for i, x in enumerate(out):
        if math.isnan(x):
            out[i] = last
        else:
            last = x
    return out


def with_stop(p: dict, axis: dict) -> dict:
    """The per-period arrays with the stop sample added when the log ends at the stop."""
    n = axis["periods"]
    v = ffill(p["v"], np.nan)
    if n < 2 or math.isnan(v[-1]) or (v < STOP_SPEED).any() or v[-1] >= STOP_SPEED + STOP_MARGIN:
        return {**p, "v": v}
    out = {}
    for name, a in p.items():
        out[name] = np.append(a, a[-1] if name not in ("k", "t") else np.nan)
    period = axis["period_s"]
    out["k"][-1] = p["k"][-1] + 1
    out["t"][-1] = p["t"][-1] + period
    v_next = min(max(0.0, 2.0 * v[-1] - v[-2]), STOP_SPEED - 1e-3)
    out["v"] = np.append(v, v_next)
    for w in wheel_columns("omega"):
        o = p[w]
        out[w][-1] = max(0.0, 2.0 * o[-1] - o[-2]) if len(o) > 1 else o[-1]
    out["mode"][-1] = STANDBY  # the plant's stop row: the ECU's last word is not logged
    axis["stop_inferred"] = True
    return out
