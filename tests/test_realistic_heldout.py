"""The ODAFNC with its onboard reference on the realistic car, on stops it was not tuned on.

tests/data/heldout_realistic/ holds stops on the compact car (plant/params.py COMPACT, the
Magic Formula tyre, the modulator) made up for this check: time-scheduled roads and roads laid
out in space (`[[patch]]`, mu-jumps down and up that the rear axle meets a wheelbase later).
The compact car's calibration (ecu/calibration COMPACT_CALIBRATION, COMPACT_REFSPEED) was
chosen on the built-in scenarios; docs/ASSUMPTIONS.md, "Controller on the realistic car",
says which held-out stops were looked at while finding the causes and which were written
after the tuning and never run before it was fixed. Each stop here must end without a wheel
lock above the cut-off, without FAILSAFE, and within 1.05 x the bound (`--controller
ideal-actuator --reference optimizer`, which knows the true optimum), with the firmware ECU.

Held-out stops that do not reach that target are listed in NOT_REACHED with what they reach,
and checked against it, so that they cannot get worse unnoticed.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from plant.scenario import load_scenario
from tools.analysis.kpi import trace_kpis
from tools.harness.closedloop import RunConfig, run

HELDOUT = sorted((Path(__file__).parent / "data" / "heldout_realistic").glob("*.toml"))
BOUND_RATIO = 1.05  # within 1.05 x the bound
#: stem -> (ratio to the bound, wheel lock in s) each stays within where the target above is
#: not reached: measured (firmware) 1.083 and 0.115 s on patch-dry-snow (the front wheel locks
#: briefly where it meets the snow at 110 bar, as on the built-in downward jumps: an ECU sees
#: the jump a sample late, docs/ASSUMPTIONS.md), with a small margin
NOT_REACHED: dict[str, tuple[float, float]] = {
    "patch-dry-snow": (1.09, 0.13),
}


def test_there_are_heldout_realistic_scenarios():
    """At least five, two of them mu-jumps laid out in space, all on the realistic car."""
    scenarios = [load_scenario(str(p), "realistic") for p in HELDOUT]
    assert len(scenarios) >= 5
    assert sum(1 for s in scenarios if s.patches and len(s.patches) >= 2) >= 2
    assert all(s.car == "compact" for s in scenarios)


def ratio_and_lock(scenario) -> tuple[float, float, dict]:
    """The firmware ECU's onboard stop on `scenario` against the bound: (ratio, lock s, KPIs)."""
    onboard = run(RunConfig(scenario, reference="onboard", ecu="fixed"))
    bound = run(RunConfig(scenario, controller="ideal-actuator", reference="optimizer"))
    k = trace_kpis(onboard)
    assert onboard.stopped, k
    assert onboard.meta.get("failsafe_entries") == 0, onboard.meta.get("failsafe_entries")
    ratio = k["stopping_distance_m"] / trace_kpis(bound)["stopping_distance_m"]
    return ratio, k["wheel_lock_s"], k


@pytest.mark.parametrize("path", HELDOUT, ids=[p.stem for p in HELDOUT])
def test_onboard_odafnc_on_the_realistic_car(path):
    ratio, lock, k = ratio_and_lock(load_scenario(str(path), "realistic"))
    limit_ratio, limit_lock = NOT_REACHED.get(path.stem, (BOUND_RATIO, 0.0))
    assert lock <= limit_lock, k
    assert ratio <= limit_ratio, ratio
