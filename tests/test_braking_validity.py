"""Braking validity (issue 9): mu-jumps, the actuator bound, scenarios not tuned on.

Each scenario runs the firmware ODAFNC as `abs-sim simulate` does (table
reference) and the actuator bound `--controller ideal-actuator --reference
optimizer` (full build from the real valves until the slip first reaches
the optimum, ideal tracking after). The targets: no wheel lock above the
cut-off, within 1.05 x the bound (the paper's own scenario within 1.01 x).
The held-out scenarios (tests/data/scenarios/) were written after the
tuning and never used for it.
"""
from __future__ import annotations

from pathlib import Path

import pytest

from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run
from tools.analysis.kpi import trace_kpis

JUMPS = ("jump-dry-ice-early", "jump-dry-ice", "jump-dry-snow-fast", "jump-ice-dry",
         "jump-dry-ice-wet")
HELD_OUT = tuple(sorted(str(p) for p in (Path(__file__).parent / "data" / "scenarios").glob("*.toml")))


def _kpis(spec: str, **kw) -> dict:
    cfg = RunConfig(load_scenario(spec, "paper"), ecu="fixed", max_time=60.0, **kw)
    return trace_kpis(run(cfg))


def _ratio(spec: str) -> tuple[float, dict]:
    odafnc = _kpis(spec)
    bound = _kpis(spec, controller="ideal-actuator", reference="optimizer")
    assert odafnc["stopping_distance_m"] is not None, f"{spec}: the vehicle did not stop"
    return odafnc["stopping_distance_m"] / bound["stopping_distance_m"], odafnc


@pytest.mark.parametrize("spec", JUMPS + HELD_OUT, ids=lambda s: Path(s).stem)
def test_mu_jumps_and_held_out_roads_brake_without_lock_near_the_actuator_bound(spec):
    ratio, k = _ratio(spec)
    assert k["wheel_lock_s"] == 0.0, f"{spec}: {k['wheel_lock_s']} s of wheel lock"
    assert 1.0 < ratio <= 1.05, f"{spec}: {ratio:.4f} x the actuator bound"


def test_paper_within_one_percent_of_the_actuator_bound():
    ratio, k = _ratio("paper")
    assert k["wheel_lock_s"] == 0.0
    assert 1.0 < ratio <= 1.01, f"paper: {ratio:.4f} x the actuator bound"


def test_held_out_scenarios_exist():
    assert len(HELD_OUT) >= 3
