"""Issue 12's Done-when for `--reference onboard` on scenarios the estimator was not tuned on.

tests/data/heldout_onboard/ holds four stops written after the tuning of
ecu/*/peak_slip.py on the built-ins and left out of it (docs/ASSUMPTIONS.md,
"Onboard optimal slip"): a dry stop from 35 m/s, wet then snow, ice then wet,
and a surface of our own (mu0 0.6, PNG 8) then snow in a 1500 kg car with
another sensor seed. Each must stop with no wheel lock above the cut-off and
within 1.05 x the bound (`--controller ideal-actuator --reference optimizer`,
which keeps the truth), with the firmware ECU on the real sensors. Measured
(firmware, in file order dry-35, ice-wet, split-gravel, wet-snow): 1.007, 1.019, 1.031,
1.020 x the bound (ice-wet 1.013, split-gravel 1.015 before the tolerances below).
"""
from __future__ import annotations

from pathlib import Path

import pytest

from ecu.calibration import DEFAULT_CALIBRATION
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run
from tools.analysis.kpi import trace_kpis

HELDOUT = sorted((Path(__file__).parent / "data" / "heldout_onboard").glob("*.toml"))
BOUND_RATIO = 1.05  # issue 12: within 1.05 x the bound


def test_there_are_heldout_scenarios():
    assert len(HELDOUT) >= 3, HELDOUT


def onboard_against_the_bound(scenario) -> dict:
    """The firmware ECU's onboard run of `scenario`, checked for a stop without lock or
    FAILSAFE within BOUND_RATIO x the bound; its KPIs."""
    onboard = run(RunConfig(scenario, reference="onboard", ecu="fixed"))
    bound = run(RunConfig(scenario, controller="ideal-actuator", reference="optimizer"))
    k = trace_kpis(onboard)
    kb = trace_kpis(bound)
    assert onboard.stopped and k["wheel_lock_s"] == 0.0, k
    assert onboard.meta.get("failsafe_entries") == 0
    ratio = k["stopping_distance_m"] / kb["stopping_distance_m"]
    assert ratio <= BOUND_RATIO, ratio
    return k


@pytest.mark.parametrize("path", HELDOUT, ids=[p.stem for p in HELDOUT])
def test_onboard_within_the_bound_without_lock(path):
    k = onboard_against_the_bound(load_scenario(str(path), "paper"))
    assert k["vehicle_speed_error_rms"] <= 0.02, k["vehicle_speed_error_rms"]


#: cars whose brake gain K_b (and wheel inertia I) differ from the ECU's 15 N m/bar and
#: 3 kg m^2 (tests/data/brake_gain/): the estimator's force (15) carries the ECU's K_b and I,
#: and the slope it needs is 2-5 % of the two terms' swings (docs/ASSUMPTIONS.md, "Onboard
#: optimal slip": a brake gain off the calibration). Before the tolerances on low grip, with
#: more gain than calibrated the estimate climbed to S_MAX on ice and snow. Firmware, the
#: bound's ratio, before -> with them: dry -10 % 1.034 -> 1.032 (there the gain pushes the
#: estimate down, the safe side), ice +10 % 1.074 -> 1.012, ice +20 % 1.076 -> 1.012, snow
#: +20 % 1.140 -> 1.021, snow with K_b +21 % and I -17 % 1.150 -> 1.013.
BRAKE_GAIN = sorted((Path(__file__).parent / "data" / "brake_gain").glob("*.toml"))


def test_there_are_brake_gain_cars():
    assert len(BRAKE_GAIN) >= 3, BRAKE_GAIN


@pytest.mark.parametrize("path", BRAKE_GAIN, ids=[p.stem for p in BRAKE_GAIN])
def test_onboard_on_a_car_whose_brake_gain_differs(path):
    scenario = load_scenario(str(path), "paper")
    assert scenario.vehicle_params().brake_gain != DEFAULT_CALIBRATION.brake_gain  # not the ECU's
    onboard_against_the_bound(scenario)
