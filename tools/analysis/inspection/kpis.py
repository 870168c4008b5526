"""The KPIs of a replayed log and what the log says about the run: the scenario (a built-in
one matching v0 and the surface changes), the controller, the reference.

The KPIs are tools.analysis.kpi.kpis on the per-period arrays: distance by the trapezoid
rule over the logged vehicle speed (checked against PLANT_TRUTH_B.Distance), slip
from the logged wheel and vehicle speeds, active periods from ECU_DIAG.Mode (a
period without a valid ECU_DIAG, e.g. after the ECU died, is not active).
"""
from __future__ import annotations

import math

import numpy as np

from dbc import scaling
from ecu.firmware.mode import ACTIVE, STANDBY
from plant.model import SLIP_SPEED_FLOOR, STOP_SPEED
from plant.params import BAR, CARS
from plant.road_observer import ReferenceSlip
from plant.scenario import BUILTIN_NAMES, DEFAULT_PRESET, PRESETS, ScenarioError, load_scenario
from plant.tyres import ROAD_SURFACES
from tools.analysis.inspection.columns import WHEELS, wheel_columns
from tools.analysis.inspection.periods import ffill, with_stop
from tools.analysis.kpi import LOCK_SPEED, abs_engaged, kpis, speed_error_rms

#: Reference sources tried when the scenario is known (a fixed reference is recognised directly).
REFERENCE_SOURCES = ("table", "optimizer")
#: Largest difference between the logged and a recomputed reference to call them equal.
REFERENCE_TOLERANCE = 0.005
#: ... compared above this logged speed, m/s.
REFERENCE_MIN_SPEED = 1.0


def kpis_of(p: dict, axis: dict, meta: dict, warnings: list, has_ecu: bool,
            preset: str | None = None):
    """The KPI dictionary (tools.analysis.kpi keys) and the distance cross-check, for a run
    on `preset`'s car (its wheel radius, its built-in scenarios' surfaces; None: each
    built-in's own preset, else the default's)."""
    none = {"stopping_distance_m": None, "stopping_time_s": None,
            "slip_rms_error": dict.fromkeys(WHEELS), "wheel_lock_s": None,
            "slip_overshoot_at_jumps": None}
    ident = {k: meta[k] for k in ("scenario", "controller", "reference", "ecu")}
    if axis["periods"] < 2 or np.isnan(p["v"]).all():
        warnings.append("fewer than two WHEEL_SPEEDS frames: no KPIs")
        return {**none, **ident}, {"distance_check": None}
    q = with_stop(p, axis)
    t, v = q["t"], q["v"]
    x = np.concatenate(([0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))))
    dist = q["distance"]
    ok = ~np.isnan(dist[: axis["periods"]])
    if ok.any():  # a log that starts late: the plant's distance at the first truth frame
        i0 = int(np.flatnonzero(ok)[0])
        x += dist[i0] - x[i0]
    _infer(q, meta, has_ecu, axis, preset)
    scenario = meta.pop("_scenario", None)
    # the log has the wheels' omega, not the car's radius: the matched built-in's car, else
    # the preset's (None: the default's)
    prm = (scenario.vehicle_params() if scenario is not None
           else CARS[PRESETS[preset or DEFAULT_PRESET].car])
    r = prm.wheel_radius
    meta["wheel_radius"], meta["tyre"] = r, prm.tyre

    def each(name: str, fill: float | None = None) -> np.ndarray:
        """(n, wheels): the per-wheel columns of `name`, each held (ffill) from its last frame."""
        return np.column_stack([ffill(q[c]) if fill is None else ffill(q[c], fill)
                                for c in wheel_columns(name)])

    omega = each("omega")
    slip = 1.0 - r * omega / np.maximum(v, SLIP_SPEED_FLOOR)[:, None]
    reference = each("ref")
    mode = np.nan_to_num(q["mode"], nan=float(STANDBY)).astype(int)  # no valid ECU_DIAG: not active
    surface = ffill(q["surface"]).astype(int)
    if meta["controller"] == "ideal":  # no ECU: the plant's trace counts every period active
        mode = np.full_like(mode, ACTIVE)
    starts = _segment_starts(q, axis, scenario)
    active = mode == ACTIVE
    k = kpis(t, v, x, slip, reference, active, starts, WHEELS)
    if meta["reference"] == "onboard":  # the ECU's own y_m is not on the bus: nothing to compare
        k["slip_rms_error"] = dict.fromkeys(WHEELS)
        k["slip_overshoot_at_jumps"] = None
        warnings.append("no REFERENCE_SLIP in the log while the ODAFNC regulated: the ECU used "
                        "its own estimate (--reference onboard), which is not on the bus, so "
                        "no slip RMS error or overshoot")
    if has_ecu and k["wheel_lock_s"] and not abs_engaged(v, active):
        # the log cannot tell a no-abs run from an ECU calibrated never to engage
        warnings.append(f"a wheel locked for {k['wheel_lock_s']:.2f} s above {3.6 * LOCK_SPEED:g} "
                        "km/h and the ABS never engaged (ECU_DIAG.Mode never ACTIVE during the "
                        "stop): plain braking, from --controller no-abs or a calibration that "
                        "keeps the ABS off (e.g. --ecu-set cutoff_speed above the speeds of the stop)")
    v_est = q.get("v_est")
    if v_est is not None and np.isfinite(v_est).any():  # the ECU's ECU_REFSPEED
        k["vehicle_speed_error_rms"] = speed_error_rms(v, v_est, active)
    if k["stopping_distance_m"] is None:
        warnings.append("the vehicle does not stop in the log: no stopping distance/time")
    check = _distance_check(q, x, k, axis)
    u = each("u") * BAR
    pressure = each("pressure") * BAR
    # de-energised valves (build open, dump closed) before the first VALVE_CMD and after it
    # timed out (the plant's receiver, dbc/rx.py); in between the last command is held
    held = q["valve_cmd_valid"][:, None] > 0
    duty = np.where(held, each("duty_build", 1.0), 1.0)
    # the Trace's duty_dump / theta_norm / observer_error from VALVE_CMD and ECU_CTRL_*:
    # NaN before the first ECU_CTRL_*
    dump = np.where(held, each("duty_dump", 0.0), 0.0)
    theta_norm = each("theta_norm", np.nan) * BAR
    obs_err = each("observer_error", np.nan)
    meta["arrays"] = {"t": t, "v": v, "x": x, "omega": omega, "slip": slip,
                      "reference": reference, "u": u, "pressure": pressure, "duty_build": duty,
                      "duty_dump": dump, "theta_norm": theta_norm, "observer_error": obs_err,
                      "mode": mode, "surface": surface, "segment_starts": tuple(starts),
                      "stopped": k["stopping_distance_m"] is not None}
    ident = {kk: meta[kk] for kk in ("scenario", "controller", "reference", "ecu")}
    return {**k, **ident}, {"distance_check": check}


def _distance_check(q, x, k, axis) -> dict | None:
    """The integrated stopping distance against the plant's own PLANT_TRUTH_B.Distance."""
    dist = q["distance"][: axis["periods"]]
    ok = np.flatnonzero(~np.isnan(dist))
    if not ok.size:
        return None
    t = q["t"]
    v = q["v"]
    i_stop = int(np.flatnonzero(v < STOP_SPEED)[0]) if (v < STOP_SPEED).any() else len(t) - 1
    before = ok[ok <= i_stop]
    j = int(before[-1]) if before.size else int(ok[0])
    # the plant's distance at its last truth frame, carried to the stop with the logged speed
    plant_x = float(dist[j] + (x[i_stop] - x[j]))
    integ = float(x[i_stop])
    return {"integrated_m": integ, "plant_m": plant_x,
            "plant_last_truth_m": float(dist[j]), "plant_last_truth_period": j,
            "relative_difference": (integ - plant_x) / plant_x if plant_x else None,
            "at": "stop" if k["stopping_distance_m"] is not None else "end of log"}


def _segment_starts(q, axis, scenario) -> list[float]:
    """Surface changes: the scenario's time schedule, when it is recognised, else from
    PLANT_TRUTH_B.Surface (the front wheel's: on a road laid out in space the rear's come
    a wheelbase later and are not in the log).

    The plant reports the surface every second period; a change lies after the last
    frame with the old surface, taken as the period after it."""
    if scenario is not None and not scenario.road().spatial:
        return list(scenario.road().starts)
    return [0.0] + [last_old + axis["period_s"] for last_old, _ in _changes(q, axis)]


def _changes(q, axis) -> list[tuple[float, float]]:
    """(last time on the old surface, first time on the new one) of each surface change."""
    out = []
    surf = q["surface"][: axis["periods"]]
    t = q["t"]
    last_i, last_s = None, None
    for i, s in enumerate(surf):
        if math.isnan(s):
            continue
        if last_s is not None and s != last_s:
            out.append((float(t[last_i]), float(t[i])))
        last_i, last_s = i, s
    return out


def _infer(q, meta, has_ecu, axis, preset: str | None = None) -> None:
    """Scenario (a built-in one matching v0 and the surface changes), controller, reference."""
    period = axis["period_s"]
    v = q["v"]
    t_end = float(q["t"][-1])
    changes = _changes(q, axis)
    matches = []
    if axis["offset_periods"] == 0 and not math.isnan(v[0]):
        for name in BUILTIN_NAMES:
            try:
                sc = load_scenario(name, preset)
            except ScenarioError:  # a built-in of the other car's tyre (custom-split's png)
                continue
            if abs(sc.v0 - v[0]) > 0.011 or sc.road().spatial:  # matched by time: a schedule
                continue
            starts = [s for s in sc.road().starts[1:] if s <= t_end]
            if len(starts) != len(changes):
                continue
            if all(a - period - 1e-9 <= s <= b + period + 1e-9
                   for s, (a, b) in zip(starts, changes)):
                matches.append(sc)
    scenario = matches[0] if len(matches) == 1 else None
    if scenario is not None:
        meta["scenario"] = scenario.name
        meta["surface_names"] = [surf.name for surf in scenario.surfaces]
        meta["_scenario"] = scenario
    n_seg = int(np.nanmax(q["surface"])) + 1 if (~np.isnan(q["surface"])).any() else 1
    if not meta["surface_names"]:
        meta["surface_names"] = [f"surface {i}" for i in range(n_seg)]

    mode = q["mode"][~np.isnan(q["mode"])]
    build = np.concatenate([q[c] for c in wheel_columns("duty_build")])
    build = build[~np.isnan(build)]
    if not has_ecu:
        meta["controller"] = "ideal"
    elif mode.size and not (mode == ACTIVE).any() and build.size and np.all(build > 0.999):
        meta["controller"] = "no-abs"
    elif (mode == ACTIVE).any():
        u = np.concatenate([q[c] for c in wheel_columns("u") + wheel_columns("theta_norm")])
        u = u[~np.isnan(u)]
        on_off = np.all((build < 1e-3) | (build > 0.999))
        # the baselines send no u / theta; bang-bang's duties are 0 or 1, threshold's
        # stepped re-build sends fractions
        baseline = bool(u.size) and bool(np.all(u == 0))
        meta["controller"] = ("bang-bang" if on_off else "threshold") if baseline else "odafnc"

    # the reference: recomputed for a recognised scenario; a constant one is fixed:X unless it
    # is a surface's table slip (a one-surface road under `table` looks the same)

    first = q[wheel_columns("ref")[0]]  # the road observer gives every wheel the same y_m
    ref = first[~np.isnan(first)]
    if not ref.size and meta["controller"] == "odafnc":  # the plant sends no road observer's
        meta["reference"] = "onboard"  # REFERENCE_SLIP only with --reference onboard
        return
    constant = bool(ref.size) and bool(np.all(ref == ref[0])) and 0.0 < ref[0] < 1.0
    if scenario is not None and ref.size:
        meta["reference"] = _match_reference(q, scenario, axis)
    if meta["reference"] == "unknown" and constant:
        surfaces = ROAD_SURFACES[CARS[PRESETS[preset or DEFAULT_PRESET].car].tyre].values()
        table_levels = {scaling.encode_slip(s.optimal_slip) for s in surfaces if s.optimal_slip}
        if scenario is not None or scaling.encode_slip(float(ref[0])) not in table_levels:
            meta["reference"] = f"fixed:{_short_decimal(float(ref[0]))}"


def _short_decimal(x: float) -> str:
    """The shortest decimal that encodes to the same Q15 value as x."""
    raw = scaling.encode_slip(x)
    for digits in range(1, 7):
        s = round(x, digits)
        if scaling.encode_slip(s) == raw:
            return f"{s:g}"
    return f"{x:g}"


def _match_reference(q, scenario, axis) -> str:
    n = axis["periods"]
    t, v, ref = q["t"][:n], q["v"][:n], q[wheel_columns("ref")[0]][:n]
    # the optimizer's optimum moves fast with the speed near standstill, where the logged
    # (quantised) speed is too coarse: compare above REFERENCE_MIN_SPEED
    ok = ~np.isnan(ref) & ~np.isnan(v) & (np.nan_to_num(v) >= REFERENCE_MIN_SPEED)
    if not ok.any():
        return "unknown"
    for source in REFERENCE_SOURCES:
        rs = ReferenceSlip(scenario.road(), source)
        y = np.array([rs.update(float(ti), float(vi)) for ti, vi in zip(t, np.nan_to_num(v))])
        if np.max(np.abs(y[ok] - ref[ok])) <= REFERENCE_TOLERANCE:
            return source
    return "unknown"
