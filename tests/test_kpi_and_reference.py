"""Tests for the reference slip (43) in plant.road_observer and the KPIs in tools.analysis.kpi."""
from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.road_observer import (
    TRANSITION_DELAY,
    TRANSITION_RATE,
    ReferenceSlip,
    Transition,
    parse_source,
)
from plant.scenario import load_scenario
from tools.analysis.kpi import LOCK_SLIP, LOCK_SPEED, SETTLE_TIME, abs_engaged, kpis, stop_index
from tools.analysis.report import LONG_STOP_RATIO, SPEED_ERROR_LIMIT, health

# -- reference (43) -------------------------------------------------------------
levels = st.floats(0.02, 0.6)


def test_transition_weight_shape():
    tr = Transition(2.1, 0.28, 0.25)
    assert tr.weight(0.0) == 0.0
    assert tr.weight(math.nextafter(2.1, 0.0)) == 0.0
    assert tr.weight(2.1 + TRANSITION_DELAY) == pytest.approx(0.5, abs=1e-12)
    assert tr.weight(2.1 + TRANSITION_DELAY - 1e-3) < 0.5 < tr.weight(2.1 + TRANSITION_DELAY + 1e-3)
    assert tr.weight(2.1 + 10 * TRANSITION_DELAY) == pytest.approx(1.0, abs=1e-8)
    # the documented causal start: a jump of (1 + tanh(-2)) / 2 = 1.8 % at the change
    assert tr.weight(2.1) == pytest.approx(0.5 * (1.0 + math.tanh(-TRANSITION_RATE * TRANSITION_DELAY)))
    assert tr.weight(2.1) < 0.02


@settings(deadline=None, max_examples=100)
@given(st.floats(0.0, 10.0))
def test_transition_weight_is_monotone(t_change):
    tr = Transition(t_change, 0.1, 0.3)
    t = np.linspace(t_change - 0.5, t_change + 1.0, 3001)
    w = np.array([tr.weight(x) for x in t])
    assert np.all(np.diff(w) >= 0.0)
    assert np.all((0.0 <= w) & (w <= 1.0))


@pytest.mark.parametrize("y_from, y_to", [(0.28, 0.25), (0.25, 0.13), (0.13, 0.10),
                                          (0.10, 0.28)])
def test_tanh_solves_eq_43(y_from, y_to):
    """y_m'' = -(2 c2 / c1) y_m' (y_m - c3) with c1 = 1, by finite differences."""
    tr = Transition(1.0, y_from, y_to)
    c1, c2, c3 = 1.0, tr.c2, tr.c3
    assert c3 == pytest.approx(0.5 * (y_from + y_to))

    def y(t):
        return y_from + (y_to - y_from) * tr.weight(t)

    h = 1e-4
    t = np.linspace(1.0 + 1e-3, 1.0 + 0.3, 2001)  # after the change (the jump at it)
    ym = np.array([y(x - h) for x in t])
    y0 = np.array([y(x) for x in t])
    yp = np.array([y(x + h) for x in t])
    d1 = (yp - ym) / (2 * h)
    d2 = (yp - 2 * y0 + ym) / (h * h)
    rhs = -(2.0 * c2 / c1) * d1 * (y0 - c3)
    scale = np.abs(d2).max()
    assert scale > 1.0  # a real transition, not a flat line
    assert np.abs(d2 - rhs).max() < 1e-4 * scale
    # levels: from y_from to y_to
    assert y(0.5) == y_from and y(5.0) == pytest.approx(y_to, abs=1e-12)


def test_table_reference_on_the_paper_road():
    road = load_scenario("paper", "paper").road()
    checks = []  # (time, expected y_m, tolerance)
    checks.append((0.0, 0.28, 0.0))
    for start, before, after in zip(road.starts[1:], (0.28, 0.25, 0.13), (0.25, 0.13, 0.10)):
        checks.append((math.nextafter(start, 0.0), before, 0.0))
        checks.append((start + TRANSITION_DELAY, 0.5 * (before + after), 1e-9))
        checks.append((start + 0.5, after, 1e-6))
    ref = ReferenceSlip(road, "table")
    times = sorted(set(np.arange(0.0, 6.0, 0.005)) | {c[0] for c in checks})
    y = {t: ref.update(t, 20.0) for t in times}  # in time order, as the runner calls it
    for t, want, tol in checks:
        assert y[t] == pytest.approx(want, abs=tol), t
    assert [(tr.y_from, tr.y_to) for tr in ref.transitions()] == [
        (0.28, 0.25), (0.25, 0.13), (0.13, 0.10)]


def test_fixed_reference_is_constant():
    ref = ReferenceSlip(load_scenario("paper", "paper").road(), "fixed:0.2")
    assert {ref.update(t, 20.0) for t in (0.0, 2.2, 5.0)} == {0.2}


@pytest.mark.parametrize("text", ["fixed:abc", "fixed:1.5", "foo", "fixed:", "fixed:0",
                                  "fixed:1", "fixed:-0.1", "fixed:nan", "Table", "", "fixed"])
def test_parse_source_rejects(text):
    with pytest.raises(ValueError):
        parse_source(text)


def test_parse_source_accepts():
    assert parse_source("table") == ("table", None)
    assert parse_source("optimizer") == ("optimizer", None)
    assert parse_source("fixed:0.2") == ("fixed", 0.2)


# -- KPIs ---------------------------------------------------------------------------
DT = 0.01


def braking_run(v0=20.0, decel=8.0):
    """Constant deceleration from v0: v = v0 - a t, x = v0 t - a t^2 / 2, sampled at DT."""
    n = int(math.ceil(v0 / decel / DT)) + 20
    t = np.arange(n) * DT
    v = np.maximum(v0 - decel * t, 0.0)
    x = np.where(v > 0.0, v0 * t - 0.5 * decel * t * t, v0 * v0 / (2 * decel))
    slip = np.full((n, 2), 0.2)
    ref = np.full((n, 2), 0.2)
    active = np.ones(n, dtype=bool)
    return t, v, x, slip, ref, active


def test_stopping_distance_and_time():
    t, v, x, slip, ref, active = braking_run()
    i = stop_index(v)
    assert v[i] < 0.1 <= v[i - 1]
    k = kpis(t, v, x, slip, ref, active, (0.0,))
    assert k["stopping_time_s"] == pytest.approx(t[i]) == pytest.approx(2.49, abs=1e-9)
    assert k["stopping_distance_m"] == pytest.approx(x[i])
    assert k["stopping_distance_m"] == pytest.approx(20.0 * 2.49 - 4.0 * 2.49**2, rel=1e-12)
    assert k["stopping_distance_m"] == pytest.approx(25.0, abs=0.01)  # v0^2 / (2 a)
    assert k["wheel_lock_s"] == 0.0
    assert k["slip_rms_error"] == {"front": 0.0, "rear": 0.0}


def test_no_stop_gives_none():
    t = np.arange(100) * DT
    v = np.full(100, 5.0)
    k = kpis(t, v, np.cumsum(v) * DT, np.zeros((100, 2)), np.zeros((100, 2)),
             np.ones(100, bool), (0.0,))
    assert k["stopping_distance_m"] is None and k["stopping_time_s"] is None
    assert stop_index(v) is None


def test_slip_rms_leaves_out_the_settle_windows_and_inactive_samples():
    t, v, x, slip, ref, active = braking_run()
    starts = (0.0, 1.0)
    rng = np.random.default_rng(0)
    # huge errors where they must not count: settle windows and inactive samples
    in_window = ((t >= 0.0) & (t < SETTLE_TIME)) | ((t >= 1.0) & (t < 1.0 + SETTLE_TIME))
    slip[in_window] += 0.5 * rng.standard_normal((int(in_window.sum()), 2))
    inactive = (t >= 2.0) & (t < 2.2)
    active[inactive] = False
    slip[inactive] = 0.9
    # a known error elsewhere: front +0.03, rear alternating +-0.04
    counted = ~in_window & ~inactive
    slip[counted, 0] += 0.03
    alternating = np.where(np.arange(int(counted.sum())) % 2 == 0, 0.04, -0.04)
    slip[counted, 1] += alternating
    k = kpis(t, v, x, slip, ref, active, starts)
    assert k["slip_rms_error"]["front"] == pytest.approx(0.03, rel=1e-9)
    assert k["slip_rms_error"]["rear"] == pytest.approx(0.04, rel=1e-9)
    # counting the windows would change it: the exclusion is real
    k_all = kpis(t, v, x, slip, ref, np.ones_like(active), ())
    assert k_all["slip_rms_error"]["front"] > 0.05


def test_slip_rms_is_none_without_active_samples():
    t, v, x, slip, ref, active = braking_run()
    k = kpis(t, v, x, slip, ref, np.zeros_like(active), (0.0,))
    assert k["slip_rms_error"] == {"front": None, "rear": None}


def test_wheel_lock_counts_only_above_the_lock_speed():
    t, v, x, slip, ref, active = braking_run()  # v = 20 - 8 t: LOCK_SPEED at t = 2.153 s
    k = np.arange(len(t))  # sample k is at t = k DT; each sample counts DT
    slip[(k >= 50) & (k < 80), 0] = 1.0  # 0.30 s locked front, at speed
    slip[(k >= 100) & (k < 110), 1] = LOCK_SLIP  # 0.10 s rear exactly at the threshold
    slip[(k >= 105) & (k < 120), 0] = 0.97  # overlaps the rear: any wheel counts once
    slip[(k >= 150) & (k < 160), 1] = math.nextafter(LOCK_SLIP, 0.0)  # just below: not locked
    slip[k >= 210] = 1.0  # locked to the stop: counted only while faster than LOCK_SPEED
    above = int(np.count_nonzero((k >= 210) & (v > LOCK_SPEED)))
    assert above == 6 and v[215] > LOCK_SPEED > v[216]
    res = kpis(t, v, x, slip, ref, active, (0.0,))
    assert res["wheel_lock_s"] == pytest.approx(0.30 + 0.20 + above * DT, abs=1e-9)


def test_abs_engaged_looks_at_the_stop_only():
    t, v, x, slip, ref, active = braking_run()
    i = stop_index(v)
    assert abs_engaged(v, active)
    assert not abs_engaged(v, np.zeros_like(active))
    after = np.zeros_like(active)
    after[i + 1:] = True  # ACTIVE only after the stop: not engaged in it
    assert not abs_engaged(v, after)
    after[i] = True  # the stop sample itself counts
    assert abs_engaged(v, after)


def test_slip_overshoot_at_jumps_is_the_peak_after_each_change():
    t, v, x, slip, ref, active = braking_run()
    k = np.arange(len(t))
    assert kpis(t, v, x, slip, ref, active, (0.0,))["slip_overshoot_at_jumps"] is None
    slip[:] = ref  # perfect tracking: overshoot 0
    t1 = float(t[100])
    assert kpis(t, v, x, slip, ref, active, (0.0, t1))["slip_overshoot_at_jumps"] == 0.0
    slip[k == 110, 1] += 0.2  # inside the window after the change at t1: counted
    slip[k == 90, 0] += 0.5  # before the change: not counted
    slip[k == 100 + int(round(0.3 / DT)) + 5, 0] += 0.4  # after the window: not counted
    res = kpis(t, v, x, slip, ref, active, (0.0, t1))
    assert res["slip_overshoot_at_jumps"] == pytest.approx(0.2, abs=1e-12)
    inactive = active.copy()
    inactive[k == 110] = False  # the controller was not active then: not its overshoot
    res = kpis(t, v, x, slip, ref, inactive, (0.0, t1))
    assert res["slip_overshoot_at_jumps"] == 0.0


def test_a_stop_that_never_ended_is_a_problem_not_a_result():
    """A run in which the vehicle never got below 0.1 m/s has no stopping distance, and
    the health check says so (a warning; exit 1 unless a fault was asked for)."""
    t = np.arange(0.0, 2.0, 0.005)
    v = np.full_like(t, 16.0)  # still at 16 m/s when the run ended
    x = np.cumsum(v) * 0.005
    slip = np.zeros((t.size, 2))
    k = kpis(t, v, x, slip, slip, np.ones(t.size), [0.0])
    assert k["stopping_distance_m"] is None
    assert any("did not stop" in p for p in health(k, has_ecu=False))
    k_stop = kpis(t, np.linspace(16.0, 0.0, t.size), x, slip, slip, np.ones(t.size), [0.0])
    assert k_stop["stopping_distance_m"] is not None
    assert health(k_stop, has_ecu=False) == []


def test_the_calibration_checks_and_their_limits():
    """A stop beyond LONG_STOP_RATIO x plain braking, or a speed estimate off by more than
    SPEED_ERROR_LIMIT, is a problem of an ABS run; at the limits it is not; a run that is not
    an ABS (abs_engaged None: no-abs, a bound) is not checked."""
    base = {"stopping_distance_m": 100.0, "wheel_lock_s": 0.0, "failsafe_entries": 0,
            "ecu_answered": True}
    plain = 100.0 / LONG_STOP_RATIO
    assert health(base, True, abs_engaged=True, plain_braking_m=plain) == []
    (line,) = health({**base, "stopping_distance_m": 100.1}, True, abs_engaged=True,
                     settings=("gamma=0",), plain_braking_m=plain)
    assert "x plain braking" in line and "(--ecu-set gamma=0)" in line
    assert health({**base, "vehicle_speed_error_rms": SPEED_ERROR_LIMIT}, True, abs_engaged=True) == []
    off = SPEED_ERROR_LIMIT + 0.05
    (line,) = health({**base, "vehicle_speed_error_rms": off}, True, abs_engaged=True)
    assert f"off the truth by {off:.2f} RMS" in line and "the default calibration" in line
    assert health({**base, "vehicle_speed_error_rms": off, "stopping_distance_m": 1e3}, True,
                  abs_engaged=None, plain_braking_m=plain) == []


def test_a_lock_without_the_abs_engaged_is_a_problem_once():
    """Lock above LOCK_SPEED with the ECU never ACTIVE: one line; not when the ABS engaged, not
    for a controller that is no ABS, and not again beside a FAILSAFE that explains it."""
    k = {"stopping_distance_m": 113.6, "wheel_lock_s": 9.075, "failsafe_entries": 0,
         "ecu_answered": True}
    (line,) = health(k, True, abs_engaged=False)
    assert "a wheel locked for 9.07 s above 10 km/h and the ABS never engaged" in line
    assert health(k, True, abs_engaged=True) == []
    assert health(k, True, abs_engaged=None) == []
    (line,) = health({**k, "failsafe_entries": 1}, True, abs_engaged=False)
    assert "went FAILSAFE 1 time(s)" in line
