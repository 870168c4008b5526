"""What a run's result says, apart from the CLI: the KPI dictionary of a trace with the
health counts, the health check, the KPI and fault summaries as text, JSON without NaN."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from dbc.rx import secoc_attacks, wrong_key
from ecu.calibration import DEFAULT_CALIBRATION
from tools.analysis.kpi import LOCK_SPEED, trace_kpis
from tools.analysis.tables import render, table
from tools.harness.closedloop import run


def fmt(value, unit="") -> str:
    """A KPI value as text: floats to three decimals, None as n/a."""
    if value is None:
        return "n/a"
    if isinstance(value, float):
        return f"{value:.3f}{unit}"
    return f"{value}{unit}"


def kpi_rows(k: dict) -> list[tuple[str, str]]:
    """(name, value) rows of one run's KPIs, as the KPI table shows them."""
    rms = k["slip_rms_error"]
    rows = [
        ("scenario", k["scenario"]),
        ("controller", k["controller"]),
        ("reference", k["reference"]),
        ("ECU", k.get("ecu", "")),
        ("stopping distance", fmt(k["stopping_distance_m"], " m")),
        ("stopping time", fmt(k["stopping_time_s"], " s")),
        *((f"slip RMS error {w}", fmt(e)) for w, e in rms.items()),
        ("wheel lock above 10 km/h", fmt(k["wheel_lock_s"], " s")),  # kpi.LOCK_SPEED
        ("FAILSAFE entries", fmt(k.get("failsafe_entries"))),
        ("valve fallback", fmt(k.get("plant_fallback_periods"), " periods")),
        ("missed ECU cycles", fmt(k.get("missed_cycles"))),
        ("stale commands refused", fmt(k.get("stale_commands_refused"))),
    ]
    if k.get("failsafe_after_stop"):  # realtime: counted by the ECU after the plant's end
        rows.append(("FAILSAFE after the stop (ECU's count)", fmt(k["failsafe_after_stop"])))
    if k.get("late_commands_applied"):  # realtime: one period of actuation delay each
        rows.append(("late commands applied", fmt(k["late_commands_applied"], " periods")))
    for node, by_message in (k.get("secoc_failures") or {}).items():
        for name, n in by_message.items():
            rows.append((f"SecOC failures {node} {name}",
                         f"{n['auth']} authentication, {n['freshness']} freshness"))
    if k.get("vehicle_speed_error_rms") is not None:
        rows.append(("vehicle speed error RMS", fmt(k["vehicle_speed_error_rms"])))
    if k.get("slip_overshoot_at_jumps") is not None:
        rows.append(("slip overshoot at jumps", fmt(k["slip_overshoot_at_jumps"])))
    if k.get("optimal_slip_error_rms") is not None:  # --reference onboard
        e = k["optimal_slip_error_rms"]
        rows += [(f"optimal slip rel. RMS {w}", fmt(err)) for w, err in e.items()]
    return rows


def kpi_table(k: dict) -> str:
    """A readable table of one run's KPIs (name, two spaces, value)."""
    return render(table(None, kpi_rows(k), right=()))


def fault_summary(k: dict) -> str:
    """What the faults of a run did, in a few lines (the JSON has the same keys)."""
    lines = [f"faults: {', '.join(k['faults'])}",
             f"ECU FAILSAFE entries {fmt(k['failsafe_entries'])}, plant fallback periods "
             f"{k['plant_fallback_periods']}"]
    for node in ("ecu", "plant"):
        rejected = k["rejected_frames"][node]
        if rejected is None:  # killed: no report
            lines.append(f"{node} receiver: no report (the process was killed)")
            continue
        text = ", ".join(f"{r} {n}" for r, n in rejected.items() if n) or "nothing rejected"
        lines.append(f"{node} receiver: {text}")
    if "third_node" in k:
        t = k["third_node"]
        acc = "; ".join(f"{node} " + ("no report" if by is None else
                                      ", ".join(f"{m} {n}" for m, n in by.items()) or "none")
                        for node, by in t["accepted"].items())
        lines.append(f"third node: {t['sent']} frames sent; passed the per-frame checks: {acc}")
    return "\n".join(lines)


def failsafe_in_stop(trace) -> int:
    """Entries into FAILSAFE during the stop, as the plant saw the ECU's mode (ECU_DIAG)
    each period: an ECU that times out its inputs after the plant has ended is not one."""
    fs = np.asarray(trace.mode) == 2
    return int(fs[0]) + int(np.count_nonzero(fs[1:] & ~fs[:-1])) if fs.size else 0


#: A calibration whose stop is longer than this times plain braking's (no-abs, the same
#: scenario) brakes worse than no ABS at all: the default calibration stops within 0.74 to
#: 1.0004 x plain braking on every built-in scenario, so 1.2 leaves a margin for the
#: scenarios where the ABS gains little (ice to dry) and still flags a broken calibration.
LONG_STOP_RATIO = 1.2
#: vehicle_speed_error_rms (relative) above this means the ECU's vehicle speed estimate does
#: not describe the car: the default calibration stays below 0.04 on every built-in
#: scenario and controller and below 0.23 on the tests' held-out ones (a grade or a tilted
#: accelerometer braked from t = 0, the estimator's documented limit, warned about on its
#: own); a wrong wheel radius is far above (--ecu-set wheel_radius=1, 3.3 x the car's: 3.04).
SPEED_ERROR_LIMIT = 0.3


def calibration_problems(k: dict, settings: tuple = (), plain_braking_m: float | None = None
                         ) -> list[str]:
    """What says the calibration does not fit the car: the stop much longer than plain braking
    (`plain_braking_m`, when compared) or the ECU's speed estimate far off the truth; each a
    line naming the cause. `settings`: the --ecu-set specifications, named in the lines."""
    what = f"the calibration (--ecu-set {' '.join(settings)})" if settings else "the default calibration"
    problems = []
    d = k.get("stopping_distance_m")
    if plain_braking_m and d is not None and d > LONG_STOP_RATIO * plain_braking_m:
        problems.append(f"the stop took {d:.1f} m, {d / plain_braking_m:.2f} x plain braking of the "
                        f"same scenario ({plain_braking_m:.1f} m, --controller no-abs; more than "
                        f"{LONG_STOP_RATIO:g} x): {what} brakes worse than no ABS")
    err = k.get("vehicle_speed_error_rms")
    if err is not None and err > SPEED_ERROR_LIMIT:
        problems.append(f"the ECU's vehicle speed estimate is off the truth by {err:.2f} RMS "
                        f"(relative; more than {SPEED_ERROR_LIMIT:g}): {what} does not fit the car, "
                        "so every slip the ECU computes is off")
    return problems


def health(k: dict, has_ecu: bool, secoc_nodes: dict | None = None,
           abs_engaged: bool | None = None, settings: tuple = (),
           plain_braking_m: float | None = None) -> list[str]:
    """What went wrong in a run that looks like a result: each a line for the user.

    The counts are the KPI dictionary's (run_kpis), so the lines and the table agree.
    `secoc_nodes`: {node: its SecOC report (dbc/rx.py secoc_report) or None}; a node that
    accepted nothing while frames failed their MAC (a wrong key) is the one line, since
    everything else that went wrong follows from it. `abs_engaged`: for an ABS controller,
    whether the ECU was ever ACTIVE in the stop (kpi.abs_engaged), and only then the
    calibration_problems of `settings` and `plain_braking_m`; None for the others."""
    keys = [f"{node}: {line}" for node, rep in (secoc_nodes or {}).items()
            if (line := wrong_key(rep))]
    if keys:
        return keys
    problems = []
    if "stopping_distance_m" in k and k["stopping_distance_m"] is None:
        problems.append("the vehicle did not stop before the run ended (never below 0.1 m/s): "
                        "no stopping distance")
    answered = not (has_ecu and k.get("ecu_answered") is False)
    if not answered:
        problems.append("the ECU never answered: no valve command reached the plant "
                        "(the stop is plain braking)")
    failsafe = k.get("failsafe_entries") if has_ecu else 0
    if failsafe:
        problems.append(f"the ECU went FAILSAFE {failsafe} time(s) during the stop: plain braking "
                        "from each entry until the brake is released")
    if abs_engaged is False and answered and not failsafe and k.get("wheel_lock_s"):
        problems.append(f"a wheel locked for {k['wheel_lock_s']:.2f} s above {3.6 * LOCK_SPEED:g} "
                        "km/h and the ABS never engaged (the ECU's mode never ACTIVE during the "
                        "stop): the stop is plain braking" + (
                            f"; the calibration (--ecu-set {' '.join(settings)}) keeps the ABS off"
                            if settings else ""))
    if abs_engaged is not None:
        problems += calibration_problems(k, settings, plain_braking_m)
    if k.get("missed_cycles"):
        problems.append(f"{k['missed_cycles']} lockstep ECU cycle(s) missed: the plant went on "
                        "without the ECU's reply (valves de-energised when no valid command)")
    if k.get("stale_commands_refused"):
        problems.append(f"{k['stale_commands_refused']} period(s) whose latest valve command answered "
                        "another period: refused, valves de-energised (plain braking) instead")
    attacks = [line for node, rep in (secoc_nodes or {}).items() for line in secoc_attacks(node, rep)]
    if attacks:
        nominal = not problems and k.get("stopping_distance_m") is not None
        problems += [line + ("; the stop itself is unharmed" if nominal else "")
                     for line in attacks]
    return problems


def plain_braking_m(cfg) -> float | None:
    """The stopping distance of plain braking of cfg's scenario: the no-abs controller with the
    default calibration and no faults, run in process; None if it does not stop."""
    plain = replace(cfg, controller="no-abs", reference="table", calibration=DEFAULT_CALIBRATION,
                    faults=())
    return trace_kpis(run(plain))["stopping_distance_m"]


def run_kpis(trace, cfg, has_ecu: bool) -> dict:
    """The KPI dictionary of one run (the JSON of simulate and run): tools.analysis.kpi's KPIs, the
    FAILSAFE entries of the stop (the plant's trace, and the ECU's entries whose ECU_DIAG never
    reached it; in realtime those are after the stop: failsafe_after_stop), the plant's
    fallback periods, missed cycles and what faults did."""
    k = trace_kpis(trace)
    seen = failsafe_in_stop(trace) if has_ecu else 0  # as the plant saw ECU_DIAG
    counted = trace.meta.get("failsafe_entries") if has_ecu else None  # the ECU's own count
    unseen = counted - seen if counted is not None and counted > seen else 0
    if unseen and trace.meta.get("ecu_clock_runs_on"):
        # realtime: the ECU's inputs time out after the plant's last period; not the stop's
        k["failsafe_entries"], k["failsafe_after_stop"] = seen, unseen
    else:  # the ECU stops with the plant: an entry unseen had every ECU_DIAG lost (a flood)
        k["failsafe_entries"] = seen + unseen
    k["plant_fallback_periods"] = trace.meta.get("fallback_periods", 0)
    k["missed_cycles"] = trace.meta.get("missed_cycles", 0)
    k["stale_commands_refused"] = trace.meta.get("stale_commands_refused", 0)
    if "late_commands_applied" in trace.meta:  # realtime only: a reply answered an earlier period
        k["late_commands_applied"] = trace.meta["late_commands_applied"]
    if has_ecu:
        k["ecu_answered"] = trace.meta.get("valve_commands_accepted", 1) > 0
        k["secoc"] = trace.meta.get("secoc", True)  # False: --no-secoc, frames not authenticated
    if getattr(trace, "onboard_s_hat", None) is not None:  # --reference onboard
        k["optimal_slip_error_rms"] = onboard_error(trace)
    failures = {node: rep["by_message"] for node, rep in (trace.meta.get("secoc_nodes") or {}).items()
                if rep and rep.get("by_message")}
    if failures:  # SecOC failures per receiving node and message (none in a clean run)
        k["secoc_failures"] = failures
    if "faults" in trace.meta:  # what the faults did
        k["faults"] = trace.meta["faults"]
        k["rejected_frames"] = {"ecu": trace.meta.get("ecu_rejected_frames"),
                                "plant": trace.meta.get("plant_rejected_frames")}
        if "third_node" in trace.meta:
            k["third_node"] = trace.meta["third_node"]
    return k


def onboard_error(trace) -> dict:
    """--reference onboard: RMS of (s_hat - optimum) / optimum per wheel over the ACTIVE
    samples, s_hat the ECU's estimated optimal slip, optimum the plant's true one (the
    trace's reference column in an onboard run); None without an ACTIVE sample."""
    active = trace.mode == 1
    out = {}
    for k, name in enumerate(trace.wheels):
        if not active.any():
            out[name] = None
            continue
        rel = (trace.onboard_s_hat[active, k] - trace.reference[active, k]) / trace.reference[active, k]
        out[name] = float(np.sqrt(np.mean(rel * rel)))
    return out


def finite(obj):
    """obj with every NaN or infinite float replaced by None: JSON has no NaN."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [finite(v) for v in obj]
    return obj
