"""Braking KPIs computed from a trace (the same keys for simulate, run and inspect)."""
from __future__ import annotations

import numpy as np

from dbc.wheels import HALF
from plant.model import STOP_SPEED

#: A wheel counts as locked at this slip or above.
LOCK_SLIP = 0.95
#: Wheel lock counts while the vehicle is faster than this, m/s: a physical threshold, not
#: the ECU's calibrated cut-off, so that no calibration can hide a lock from the KPI (a
#: cut-off of 50 m/s would count none). 10 km/h: the default calibration's cut-off frozen,
#: so the KPIs of the default calibration do not change (docs/ASSUMPTIONS.md, KPIs).
LOCK_SPEED = 10.0 / 3.6
#: Samples this long after each reference step are left out of the slip RMS, s.
SETTLE_TIME = 0.3


def stop_index(v: np.ndarray) -> int | None:
    """First sample with the vehicle speed below STOP_SPEED, or None."""
    idx = np.flatnonzero(v < STOP_SPEED)
    return int(idx[0]) if idx.size else None


def kpis(t, v, x, slip, reference, active, segment_starts,
         wheels: tuple[str, ...] = HALF) -> dict:
    """The KPI dictionary of a run; per-wheel arrays (n, wheels), per-wheel KPIs keyed by
    the wheels' names (dbc/wheels.py).

    stopping_distance_m / stopping_time_s: at the first sample below 0.1 m/s;
    slip_rms_error: RMS of slip - reference while the controller is active,
    leaving out SETTLE_TIME after each reference step (the segment starts);
    wheel_lock_s: total time any wheel has slip >= LOCK_SLIP while the vehicle is
    faster than LOCK_SPEED (whatever the ECU's calibrated cut-off);
    slip_overshoot_at_jumps: the largest slip - reference of any wheel within
    SETTLE_TIME after a surface change (the segment starts after the first)
    while the controller is active, or None without a change in the stop.
    """
    i = stop_index(v)
    end = i if i is not None else len(t) - 1
    dt = np.diff(t, append=t[-1])
    keep = active.astype(bool).copy()
    for t0 in segment_starts:
        keep &= ~((t >= t0) & (t < t0 + SETTLE_TIME))
    rms = {}
    for k, name in enumerate(wheels):
        err = slip[keep, k] - reference[keep, k]
        rms[name] = float(np.sqrt(np.mean(err**2))) if err.size else None
    locked = (slip >= LOCK_SLIP).any(axis=1) & (v > LOCK_SPEED)
    overshoot = None
    for t0 in segment_starts[1:]:
        window = active.astype(bool) & (t >= t0) & (t < t0 + SETTLE_TIME) & (t <= t[end])
        if window.any():
            peak = float(np.max(slip[window] - reference[window]))
            overshoot = peak if overshoot is None else max(overshoot, peak)
    return {
        "stopping_distance_m": float(x[end]) if i is not None else None,
        "stopping_time_s": float(t[end]) if i is not None else None,
        "slip_rms_error": rms,
        "wheel_lock_s": float(np.sum(dt[:end][locked[:end]])),
        "slip_overshoot_at_jumps": overshoot,
    }


def speed_error_rms(v, v_est, active) -> float | None:
    """RMS of (v_est - v) / v over the periods the ECU is ACTIVE and has sent an estimate
    (the reference-speed estimator's error); None without such a period."""
    v = np.asarray(v, dtype=float)
    v_est = np.asarray(v_est, dtype=float)
    keep = np.asarray(active, dtype=bool) & np.isfinite(v_est) & (v > STOP_SPEED)
    if not keep.any():
        return None
    rel = (v_est[keep] - v[keep]) / v[keep]
    return float(np.sqrt(np.mean(rel**2)))


def abs_engaged(v, active) -> bool:
    """Whether the ECU was ACTIVE at any sample up to the stop (the end without one)."""
    i = stop_index(np.asarray(v))
    return bool(np.asarray(active, dtype=bool)[: None if i is None else i + 1].any())


def trace_kpis(trace) -> dict:
    """KPIs of a closedloop.Trace, with the run's identification keys; with the ECU's speed
    estimate in the trace also vehicle_speed_error_rms (speed_error_rms)."""
    active = trace.mode == 1
    result = kpis(trace.t, trace.v, trace.x, trace.slip, trace.reference, active,
                  trace.segment_starts, trace.wheels)
    v_est = getattr(trace, "v_est", None)
    if v_est is not None and np.isfinite(v_est).any():
        result["vehicle_speed_error_rms"] = speed_error_rms(trace.v, v_est, active)
    result.update({k: trace.meta[k] for k in ("scenario", "controller", "reference", "ecu")})
    return result


#: A pressure cycle counts once the pressure has risen and then fallen by this much, Pa.
CYCLE_HYSTERESIS = 2.0e5


def pressure_cycle_rate(t, pressure, active, hysteresis: float = CYCLE_HYSTERESIS) -> list:
    """Pressure cycles per second of ACTIVE time, per wheel (production ABS: about 4-10 Hz).

    A cycle is a rise followed by a fall of at least `hysteresis` (a peak
    found with hysteresis, so PWM ripple does not count); None without ACTIVE time."""
    t = np.asarray(t, dtype=float)
    act = np.asarray(active, dtype=bool)
    dt = np.diff(t, append=t[-1])
    active_s = float(np.sum(dt[act]))
    rates = []
    for k in range(pressure.shape[1]):
        p = pressure[act, k]
        count, lo, hi, rising = 0, np.inf, -np.inf, False
        for x in p:
            if rising:
                hi = max(hi, x)
                if x < hi - hysteresis:  # a peak: the cycle ends in a fall
                    count, rising, lo = count + 1, False, x
            else:
                lo = min(lo, x)
                if x > lo + hysteresis:
                    rising, hi = True, x
        rates.append(count / active_s if active_s > 0 else None)
    return rates
