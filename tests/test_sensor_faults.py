"""Faults of the sensors (issue 12 item 5): the plant's sensors fail, the ECU's plausibility
checks find them, the documented fallback acts and ECU_DIAG.SensorFault names the reason."""
from __future__ import annotations

import numpy as np
import pytest

from ecu.calibration import DEFAULT_CALIBRATION as CAL
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import FaultError, bus_faults, parse_fault, sensor_faults
from tools.analysis.kpi import trace_kpis

FAILSAFE = 2


def faulted(short_toml, spec):
    trace = run(RunConfig(load_scenario(short_toml, "paper"), ecu="fixed", faults=(parse_fault(spec),)))
    return trace, trace_kpis(trace)


@pytest.mark.parametrize("spec", ["wheel-dead:front:2", "wheel-noise:rear:5", "wheel-dropout:front:5",
                                  "accel-stuck", "accel-stuck:0.5", "wheel-dead:rear"])
def test_specs_read_back(spec):
    f = parse_fault(spec)
    assert str(f) == spec and parse_fault(str(f)) == f
    assert bus_faults((f,)) == () and len(sensor_faults((f,))) == 1


@pytest.mark.parametrize("spec", ["wheel-dead", "wheel-dead:left", "wheel-noise:front", "wheel-noise:front:x",
                                  "wheel-dropout:rear:0", "accel-stuck:1:2", "wheel-noise:front:1:-1"])
def test_bad_specs_are_one_line(spec):
    with pytest.raises(FaultError) as exc:
        parse_fault(spec)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("spec, code", [("wheel-dead:front:0.3", 1), ("wheel-dead:rear:0.3", 2),
                                        ("wheel-noise:front:5:0.3", 1)])
def test_a_bad_wheel_sensor_is_found_and_the_ecu_hands_back_to_plain_braking(short_toml, spec, code):
    trace, k = faulted(short_toml, spec)
    codes = trace.sensor_fault[np.isfinite(trace.sensor_fault)]
    assert code in codes and set(np.unique(codes)) <= {0, code}
    first = int(np.flatnonzero(trace.sensor_fault == code)[0])
    assert trace.t[first] >= 0.3  # not before the fault
    assert np.all(trace.mode[first + 1:-1] == FAILSAFE)  # FAILSAFE from then on (the last row: the stop)
    assert np.all(trace.duty_build[first + 2:] == 1.0)
    assert trace.meta["failsafe_entries"] == 1 and k["stopping_distance_m"] is not None


def test_a_stuck_accelerometer_is_found_and_abs_stays_on(short_toml):
    trace, k = faulted(short_toml, "accel-stuck:0.3")
    codes = trace.sensor_fault[np.isfinite(trace.sensor_fault)]
    assert 4 in codes
    assert trace.meta["failsafe_entries"] == 0  # the fallback: the held deceleration, ABS on
    assert k["stopping_distance_m"] is not None


def test_the_nominal_runs_raise_no_sensor_fault(short_toml):
    trace = run(RunConfig(load_scenario(short_toml, "paper"), ecu="fixed"))
    assert np.nanmax(trace.sensor_fault) == 0
    k = trace_kpis(trace)
    assert 0.0 < k["vehicle_speed_error_rms"] <= 0.02


def test_wheels_locked_by_refused_commands_are_not_blamed_on_their_sensors(short_toml):
    """`delay:1`: every valve command lands a period late and the plant refuses it (plain
    braking, issue 10), so the wheels lock while the ECU regulates. They slowed as wheels do,
    so the ECU names a wheel locked under regulation (WHEEL_LOCKED, 5), not a sensor (it named
    WHEEL_SENSOR_REAR before), and hands back to plain braking."""
    trace, k = faulted(short_toml, "delay:1")
    codes = set(np.unique(trace.sensor_fault[np.isfinite(trace.sensor_fault)]))
    assert codes == {0, 5}, codes
    first = int(np.flatnonzero(trace.sensor_fault == 5)[0])
    assert np.all(trace.mode[first + 1:-1] == FAILSAFE)
    assert trace.meta["failsafe_entries"] == 1 and k["wheel_lock_s"] > 0.0
