"""`abs-sim inspect`'s analysis of one log: the replay through the receive validation, the
periods, the KPIs and the report dictionary (the JSON of `inspect --json`)."""
from __future__ import annotations

from dataclasses import dataclass

from dbc import secoc as _secoc
from dbc.codec import authentic_length, data_id, secured
from ecu.firmware.mode import FAILSAFE
from tools.analysis.inspection.attack import attack_signs
from tools.analysis.inspection.columns import MODE_NAMES, fault_names
from tools.analysis.inspection.kpis import kpis_of
from tools.analysis.inspection.periods import message_stats, periods, sim_timeouts
from tools.analysis.inspection.reading import LogData, LogError
from tools.analysis.inspection.replay import replay


@dataclass
class Inspection:
    """The report (JSON-ready) and the per-period signal arrays of one log."""

    report: dict
    periods: dict  # name -> np.ndarray, one entry per period
    meta: dict


def secoc_counts(log: LogData, db, key: bytes | None = None) -> dict:
    """Per secured message: its frames with SecOC fields present (non-zero bytes 8..), zero
    (--no-secoc) or of another length; with the run's `key` also each frame's verdict (one
    Verifier per log channel, in log order: ok, auth, freshness)."""
    by_key = {(m.frame_id, False): m for m in db.messages if secured(m)}
    out: dict = {}
    verifiers: dict = {}
    for fr in log.frames:
        m = by_key.get((fr.arbitration_id, fr.extended))
        if m is None or fr.error or fr.remote:
            continue
        c = out.setdefault(m.name, {"frames": 0, "present": 0, "zero": 0, "wrong_length": 0,
                                    **({"ok": 0, "auth": 0, "freshness": 0} if key else {})})
        c["frames"] += 1
        if len(fr.data) != m.length:
            c["wrong_length"] += 1
            continue
        c["present" if any(fr.data[authentic_length(m):]) else "zero"] += 1
        if key is not None:
            v = verifiers.setdefault(fr.channel, _secoc.Verifier(key))
            verdict = v.verify(data_id(m), bytes(fr.data))
            c["ok" if verdict == _secoc.OK else verdict] += 1
    return out


#: A run in a log: at least this many PLANT_TRUTH_B frames whose SimTime rises step by step.
MIN_RUN_FRAMES = 20
#: The largest SimTime step (s) between two frames of one run (PLANT_TRUTH_B comes every
#: 10 ms; a lost frame or two, or a drive, leave it far below this).
MAX_STEP = 1.0
#: Candidate runs kept at once (a fuzzer's stray frames each open one).
MAX_CHAINS = 64


def runs_in(log: LogData, db) -> list[int]:
    """The frame indices at which a run starts. Each PLANT_TRUTH_B extends the run whose last
    SimTime it follows by a step in (0, MAX_STEP], else it opens a candidate; a candidate of
    MIN_RUN_FRAMES frames is a run. So a second run (SimTime from 0 again) counts, and a stray
    or forged frame in the middle of one neither splits it nor counts."""
    msg = db.get_message_by_name("PLANT_TRUTH_B")
    sig = msg.get_signal_by_name("SimTime").name
    chains: list[list] = []  # [first frame index, last SimTime, frames]
    for i, f in enumerate(log.frames):
        if f.arbitration_id != msg.frame_id or f.extended or len(f.data) != msg.length:
            continue
        t = msg.decode(f.data, decode_choices=False)[sig]
        fits = [c for c in chains if 0.0 < t - c[1] <= MAX_STEP]
        if fits:
            chain = min(fits, key=lambda c: t - c[1])
            chain[1] = t
            chain[2] += 1
            continue
        if len(chains) >= MAX_CHAINS:  # forget the shortest candidate
            chains.remove(min(chains, key=lambda c: c[2]))
        chains.append([i, t, 1])
    return sorted(c[0] for c in chains if c[2] >= MIN_RUN_FRAMES)


def analyse(log: LogData, db, key: bytes | None = None, preset: str | None = None) -> Inspection:
    """Message statistics, the per-period signals and the KPIs of a log (with the run's
    SecOC `key`, the control frames verified too) of a run on `preset`'s car; LogError for a
    log of several runs."""
    starts = runs_in(log, db)
    if len(starts) > 1:
        lines = ", ".join(str(log.frames[i].line if log.frames[i].line is not None else i + 1)
                          for i in starts)
        raise LogError(f"{log.path}: holds {len(starts)} runs (the plant's SimTime starts again "
                       f"at {'lines' if log.frames[0].line is not None else 'frames'} {lines}): "
                       "inspect one run per log")
    r = replay(log, db)
    warnings = r.warnings
    in_order = [m for m in sorted(db.messages, key=lambda m: m.frame_id) if m.name in r.stats]
    messages = []
    for m in in_order:
        s = r.stats[m.name]
        cycle = (m.cycle_time or 0) / 1000.0 or None
        row = {"name": m.name, "id": m.frame_id, **message_stats(s.times, cycle),
               "dlc_errors": s.dlc, "e2e": bool(data_id(m)), "implausible": s.implausible}
        if data_id(m):
            row.update({"crc_errors": s.crc, "repeated": s.repeated, "wrong_sequence": s.sequence,
                        "counter_errors": s.repeated + s.sequence, "lost": s.lost,
                        "second_sender_episodes": s.suspect_episodes})
        messages.append(row)
    unknown_rows = [{"id": k[0], "extended": k[1], **message_stats(u.times, None)}
                    for k, u in sorted(r.unknown.items())]
    for row in unknown_rows:
        row.pop("timeouts")

    cols, time_axis = periods(r.plant_rows, r.ecu_rows, r.fresh_rows, r.ws_ok, r.period, warnings,
                              r.ecu_valid)
    for row, m in zip(messages, in_order):
        cycle = (m.cycle_time or 0) / 1000.0 or None
        row["timeouts_sim"] = sim_timeouts(r.stats[m.name].sim, cycle, cols["t"], r.period)
    report = {
        "log": {"path": log.path, "format": log.format, "frames": len(log.frames), **r.special},
        "messages": messages,
        "unknown": unknown_rows,
        "time_axis": time_axis,
    }
    meta = {"scenario": "unknown", "controller": "unknown", "reference": "unknown", "ecu": "unknown",
            "surface_names": []}
    has_ecu = "ECU_DIAG" in r.stats or "VALVE_CMD" in r.stats
    kpi, extra = kpis_of(cols, time_axis, meta, warnings, has_ecu, preset)
    report = {**kpi, **report, **extra}
    report["mode_changes"] = mode_changes(r.mode_events, cols, log.frames[0].timestamp)
    report["failsafe_entries"] = [e for e in report["mode_changes"] if e["to"] == "FAILSAFE"]
    # the keys of simulate's health summary; what a log cannot tell is None
    report["ecu_answered"] = "VALVE_CMD" in r.stats
    report["plant_fallback_periods"] = None  # PLANT_TRUTH_B.ValveFallback: see mode_changes/CSV
    report["missed_cycles"] = None  # the plant's lockstep waits are not on the bus
    report["stale_commands_refused"] = None  # the plant's decision; see attack_signs
    report["attack_signs"], attack_warnings = attack_signs(log.frames, db)
    warnings.extend(attack_warnings)
    report["ecu_rx_stats"] = r.rx_stats
    report["secoc"] = secoc_counts(log, db, key)
    if key is not None:
        bad = {n: c["auth"] + c["freshness"] for n, c in report["secoc"].items() if c["auth"] + c["freshness"]}
        if bad:
            warnings.append("SecOC: frames that fail verification with the given key: "
                            + ", ".join(f"{n} {k}" for n, k in bad.items()))
    report["warnings"] = warnings
    return Inspection(report, cols, meta)


def mode_changes(events, cols, t_first) -> list[dict]:
    """ECU_DIAG.Mode transitions: simulated time of the period (None after the plant's last
    period), the log time since the first frame, and the fault reason of a FAILSAFE entry;
    "NONE" when ECU_DIAG timed out (no frame within the DBC timeout: the ECU is silent)."""
    t = cols.get("t")
    out = []
    for e in events:
        i = e["period"]
        late = e["after_last_period"]
        ti = None
        if t is not None and len(t) and not late:
            ti = float(t[i]) if i >= 0 else float(t[0] + i * (t[1] - t[0] if len(t) > 1 else 0.0))
        entry = {"t": ti, "period": None if late else i, "log_time_s": e["log_time"] - t_first,
                 "from": MODE_NAMES.get(e["from"], e["from"]),
                 "to": MODE_NAMES.get(e["to"], e["to"]), "after_last_period": late}
        if e["to"] == FAILSAFE:
            entry["fault_reason"] = e["fault_reason"]
            entry["fault"] = fault_names(e["fault_reason"])
        out.append(entry)
    return out
