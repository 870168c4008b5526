"""`abs-sim reproduce` (tools/studies/reproduction.py): both bounds, and a gap decomposition whose parts
add up to the gaps by construction."""
from __future__ import annotations

import json
import random

import pytest

from tools import cli
from tools.studies.reproduction import PART_RUNS, PARTS, decompose

def test_the_parts_telescope_for_any_distances():
    """Each part is one run minus the one before: the sum is the total, whatever the runs give."""
    assert tuple(PART_RUNS) == PARTS
    chain = [PART_RUNS[p][1] for p in PARTS] + [PART_RUNS[PARTS[-1]][0]]
    assert chain[0] == "ideal/optimizer" and chain[-1] == "odafnc/table"
    assert all(PART_RUNS[p][0] == chain[i + 1] for i, p in enumerate(PARTS))
    rng = random.Random(9)
    names = {n for pair in PART_RUNS.values() for n in pair}
    for _ in range(20):
        d = {n: rng.uniform(10.0, 200.0) for n in names}
        gap = decompose(d)
        assert sum(gap.values()) == pytest.approx(d["odafnc/table"] - d["ideal/optimizer"], abs=1e-9)
        assert sum(gap[p] for p in PARTS[1:]) == pytest.approx(
            d["odafnc/table"] - d["ideal-actuator/optimizer"], abs=1e-9)


def test_reproduce_reports_both_bounds(short_toml, capsys):
    assert cli.main(["reproduce", "--scenario", short_toml, "--json"]) == 0
    r = json.loads(capsys.readouterr().out)["scenarios"][0]
    runs = r["runs"]
    d = {name: k["stopping_distance_m"] for name, k in runs.items()}
    assert r["limit_m"] == d["ideal/optimizer"]
    assert r["actuator_bound_m"] == d["ideal-actuator/optimizer"]
    assert r["limit_m"] < r["actuator_bound_m"]  # the first application costs distance
    assert r["odafnc_ratio_to_actuator_bound"] == pytest.approx(d["odafnc/table"] / r["actuator_bound_m"])
    assert sum(r["gap"].values()) == pytest.approx(r["gap_to_limit_m"], abs=1e-9)
    assert r["gap_to_limit_m"] == pytest.approx(d["odafnc/table"] - d["ideal/optimizer"], abs=1e-12)
    assert sum(v for k, v in r["gap"].items() if k != "actuator_m") == pytest.approx(
        r["gap_to_actuator_bound_m"], abs=1e-9)
    assert all(t is not None for t in r["first_reach_s"] + r["actuator_first_reach_s"])
