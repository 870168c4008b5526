"""The report of `abs-sim inspect`: the text tables (rich; plain when not on a terminal), the
CSV of the per-period signals, the figures, and the logged run as a Trace for tools.analysis.plots."""
from __future__ import annotations

import csv
import math
from pathlib import Path

from dbc.rx import TIMEOUT_PERIODS
from tools.analysis.inspection.analysis import Inspection
from tools.analysis.inspection.columns import CSV_COLUMNS, WHEELS, wheel_columns
from tools.analysis.report import kpi_rows
from tools.analysis.tables import render, table
from tools.harness.closedloop import Trace


def trace(ins: Inspection):
    """A tools.harness.closedloop.Trace of the logged run (for tools.analysis.plots), or None without KPIs.

    From the log frames: duty_build / duty_dump from VALVE_CMD (held; build open, dump closed
    before the first), theta_norm and observer_error from ECU_CTRL_* (held; NaN before the
    first and in a log without them, e.g. `ideal`); theta_initial / theta_final are None."""
    a = ins.meta.get("arrays")
    if a is None:
        return None
    meta = {k: ins.meta[k] for k in ("scenario", "controller", "reference", "ecu")}
    meta["surface_names"] = list(ins.meta.get("surface_names", []))
    meta["source"] = ins.report["log"]["path"]
    meta.update({k: ins.meta[k] for k in ("wheel_radius", "tyre") if ins.meta.get(k) is not None})
    meta["theta_initial"] = meta["theta_final"] = None  # the rule weights are not on the bus
    return Trace(t=a["t"], v=a["v"], x=a["x"], omega=a["omega"], slip=a["slip"],
                 reference=a["reference"], u=a["u"], pressure=a["pressure"],
                 duty_build=a["duty_build"], mode=a["mode"], surface=a["surface"],
                 duty_dump=a["duty_dump"], theta_norm=a["theta_norm"],
                 observer_error=a["observer_error"],
                 segment_starts=a["segment_starts"], stopped=a["stopped"], meta=meta,
                 wheels=WHEELS)


def write_plots(ins: Inspection, out_dir) -> list[Path]:
    """Fig. 6 (reference), Fig. 7 (a)-(d) and the figures beside it that the log has data
    for (pressure and valves, the start zoom, ||theta|| and the observer error when the log
    has ECU_CTRL_*; no rule table: theta is not on the bus) into out_dir."""
    from tools.analysis import plots  # matplotlib.pyplot on first use: 0.35 s of every abs-sim start

    tr = trace(ins)
    if tr is None:
        raise ValueError("the log has no periods to plot (no WHEEL_SPEEDS frames)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plots.plot_reference(tr, out / "fig6_reference.png")]
    paths += plots.plot_fig7(tr, out / "fig7")
    paths += plots.write_engineer(out, tr)
    return paths


def _csv_value(x) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return ""
    if float(x).is_integer() and abs(x) < 1e15:
        return str(int(x))
    return format(float(x), ".7g")


def write_csv(ins: Inspection, path) -> Path:
    """One row per logged period; truth and ECU_CTRL values only where their frame came."""
    p = ins.periods
    a = ins.meta.get("arrays", {})
    n = len(p.get("k", ()))
    derived = {"x": a.get("x"), **{c: a["slip"][:, i] if "slip" in a else None
                                    for i, c in enumerate(wheel_columns("slip"))}}
    path = Path(path)
    if not path.parent.is_dir():
        raise ValueError(f"--csv {path}: the folder {path.parent} does not exist")
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow([f"{name} [{unit}]" for name, unit in CSV_COLUMNS])
        for i in range(n):
            row = []
            for name, _ in CSV_COLUMNS:
                col = derived.get(name) if name in derived else p.get(name)
                row.append(_csv_value(col[i]) if col is not None and i < len(col) else "")
            w.writerow(row)
    return path


def _f(x, fmt=".2f") -> str:
    return "-" if x is None else format(x, fmt)


UNKNOWN_ROWS = 10  # unknown identifiers listed in the text table (the most frequent)
#: The per-message table's columns.
MESSAGE_COLUMNS = ("message", "id", "count", "rate Hz", "min ms", "mean ms", "max ms", "jitter",
                   "crc", "rep", "seq", "lost", "tmo", "tmo sim", "dlc")


def _message_rows(r: dict) -> list[tuple]:
    """One row per DBC message, then the most frequent unknown identifiers."""
    rows = []
    for m in r["messages"]:
        per = m["period_ms"] or {}
        e2 = m["e2e"]
        rows.append((m["name"], f"{m['id']:#x}", m["count"], _f(m["rate_hz"], ".1f"),
                     _f(per.get("min"), ".3f"), _f(per.get("mean"), ".3f"), _f(per.get("max"), ".3f"),
                     _f(m["jitter_ms"], ".3f"), m["crc_errors"] if e2 else "-",
                     m["repeated"] if e2 else "-", m["wrong_sequence"] if e2 else "-",
                     m["lost"] if e2 else "-", _f(m["timeouts"], "d"), _f(m["timeouts_sim"], "d"),
                     m["dlc_errors"]))
    for u in sorted(r["unknown"], key=lambda u: -u["count"])[:UNKNOWN_ROWS]:
        per = u["period_ms"] or {}
        rows.append(("unknown" + (" (ext)" if u["extended"] else ""), f"{u['id']:#x}", u["count"],
                     _f(u["rate_hz"], ".1f"), _f(per.get("min"), ".3f"), _f(per.get("mean"), ".3f"),
                     _f(per.get("max"), ".3f"), _f(u["jitter_ms"], ".3f")) + ("",) * 7)
    return rows


def text(ins: Inspection) -> str:
    """The per-message table, the KPI table and the ECU's diagnostics (aligned by rich)."""
    r = ins.report
    lg = r["log"]
    items = [f"log: {lg['path']} ({lg['format']}, {lg['frames']} frames"
             + (f", {lg['error_frames']} error frames" if lg["error_frames"] else "")
             + (f", {lg['remote_frames']} remote frames" if lg["remote_frames"] else "") + ")", "",
             table(MESSAGE_COLUMNS, _message_rows(r))]
    lines = []
    unknown = r["unknown"]
    if len(unknown) > UNKNOWN_ROWS:
        rest = sorted(unknown, key=lambda u: -u["count"])[UNKNOWN_ROWS:]
        lines.append(f"... and {len(rest)} more unknown identifiers ({sum(u['count'] for u in rest)} "
                     "frames; all of them in --json)")
    lines.append("periods and jitter from the log timestamps; crc/rep/seq/lost: E2E "
                 f"checks; tmo: gaps > {TIMEOUT_PERIODS} cycle times (tmo sim: on the simulated "
                 "time axis)")
    junk = {m["name"]: m["implausible"] for m in r["messages"] if m.get("implausible")}
    if junk:
        lines.append("frames of unprotected messages outside their DBC ranges or out of step, not "
                     "used: " + ", ".join(f"{k} {v}" for k, v in junk.items()))
    ax = r["time_axis"]
    lines.append("")
    if ax["period_s"]:
        dev = ax["simtime_max_deviation_ms"]
        lines.append(f"simulated time: {ax['periods']} periods of {1e3 * ax['period_s']:g} ms"
                     + (f", starting at period {ax['offset_periods']}" if ax["offset_periods"] else "")
                     + (f"; SimTime agrees within {dev:.3f} ms" if dev is not None else
                        "; no PLANT_TRUTH_B to check against")
                     + ("; stop sample added after the last period" if ax["stop_inferred"] else ""))
    items += ["\n".join(lines), table(None, kpi_rows({**r, "failsafe_entries": len(r["failsafe_entries"])}), right=())]
    lines = []
    dc = r.get("distance_check")
    if dc:
        rel = dc["relative_difference"]
        lines.append(f"distance at the {dc['at']}: integrated {dc['integrated_m']:.3f} m, plant "
                     f"{dc['plant_m']:.3f} m" + (f" ({100 * rel:+.3f} %)" if rel is not None else ""))
    lines.append("")
    items.append("\n".join(lines))
    if r["mode_changes"]:
        rows = []
        for e in r["mode_changes"]:
            t = f"{e['t']:.3f} s" if e["t"] is not None else "after the last period"
            why = f"fault {e['fault_reason']}: {', '.join(e['fault'])}" if e["to"] == "FAILSAFE" else \
                ("no ECU_DIAG within its timeout" if e["to"] == "NONE" else "")
            rows.append((t, e["from"] or "start", e["to"], why))
        items += ["ECU mode changes:", table(("t", "from", "to", "why"), rows, right=(0,))]
    else:
        items.append("ECU mode changes: none (no ECU_DIAG in the log)")
    lines = []
    if r["ecu_rx_stats"] is not None:
        lines.append("ECU_RX_STATS (last): " + ", ".join(f"{k} {v}" for k, v in r["ecu_rx_stats"].items()))
    for name, c in (r.get("secoc") or {}).items():
        verdicts = (f"; verified: {c['ok']} ok, {c['auth']} auth, {c['freshness']} freshness"
                    if "ok" in c else "")
        lines.append(f"SecOC {name}: {c['frames']} frames, {c['present']} with FV/MAC, "
                     f"{c['zero']} without (--no-secoc), {c['wrong_length']} of another length"
                     + verdicts)
    lines += [f"warning: {w}" for w in r["warnings"]]
    if lines:
        items.append("\n".join(lines))
    return render(*items)
