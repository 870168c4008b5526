"""The foundation issue's acceptance criteria, through the command line."""
from __future__ import annotations

import json
import subprocess
import sys

import pytest

from tools.cli import main


def simulate_json(capsys, *args) -> dict:
    assert main(["simulate", "--json", *args]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 1, "exactly one JSON object on stdout"
    return json.loads(out[0])


@pytest.fixture(scope="module")
def paper_runs():
    from dataclasses import replace

    from plant.scenario import load_scenario
    from tools.harness.closedloop import RunConfig, run
    from tools.analysis.kpi import trace_kpis

    base = RunConfig(load_scenario("paper", "paper"))
    return {
        name: trace_kpis(run(replace(base, **kw)))
        for name, kw in {
            "odafnc": {},
            "limit": {"controller": "ideal", "reference": "optimizer"},
        }.items()
    }


def test_simulate_json_has_the_keys(capsys):
    k = simulate_json(capsys, "--scenario", "paper", "--preset", "paper")
    for key in ("stopping_distance_m", "stopping_time_s", "slip_rms_error", "wheel_lock_s",
                "scenario", "controller", "reference"):
        assert key in k
    assert set(k["slip_rms_error"]) == {"front", "rear"}
    # the default reference of simulate and run since issue 12: the ECU's onboard estimate
    assert (k["scenario"], k["controller"], k["reference"]) == ("paper", "odafnc", "onboard")
    assert set(k["optimal_slip_error_rms"]) == {"front", "rear"}


def test_paper_odafnc_tracks_without_lock(paper_runs):
    k = paper_runs["odafnc"]
    assert k["wheel_lock_s"] == 0.0
    assert k["slip_rms_error"]["front"] <= 0.02
    assert k["slip_rms_error"]["rear"] <= 0.02


def test_paper_odafnc_within_five_percent_of_the_limit(paper_runs):
    ratio = paper_runs["odafnc"]["stopping_distance_m"] / paper_runs["limit"]["stopping_distance_m"]
    assert 1.0 < ratio <= 1.05


@pytest.mark.parametrize("args, needle", [
    (["--scenario", "no-such-scenario", "--preset", "paper"], "unknown built-in scenario"),
    (["--scenario", "missing.toml", "--preset", "paper"], "missing.toml"),
    (["--reference", "fixed:abc"], "fixed:X"),
    (["--controller", "pid"], "invalid choice"),
])
def test_bad_arguments_give_a_message_and_no_traceback(args, needle):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", *args],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert needle in proc.stderr
    assert "Traceback" not in proc.stderr


def test_bad_scenario_file_names_the_key(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nv0 = 20.0\n[[segment]]\nsurface = "dry"\nduration = -1.0\n'
                   '[[segment]]\nsurface = "ice"\n')
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--scenario", str(bad), "--preset", "paper"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "segment[0].duration" in proc.stderr
    assert "Traceback" not in proc.stderr


def test_fixed_and_float_ecu_agree_through_the_cli(capsys):
    fixed = simulate_json(capsys, "--scenario", "paper", "--preset", "paper", "--ecu", "fixed")
    flt = simulate_json(capsys, "--scenario", "paper", "--preset", "paper", "--ecu", "float")
    assert (fixed["ecu"], flt["ecu"]) == ("fixed", "float")
    rel = abs(fixed["stopping_distance_m"] / flt["stopping_distance_m"] - 1.0)
    assert rel <= 0.005


def test_bench_json_has_the_keys(capsys):
    assert main(["bench", "--json", "--steps", "100"]) == 0
    r = json.loads(capsys.readouterr().out)
    for ecu in ("fixed", "float"):
        assert set(r["ecu_step_us"][ecu]) >= {"median", "p99"}
        assert r["ecu_step_us"][ecu]["median"] > 0
    rows = {(s["rules"], s["channels"]) for s in r["scaling"]}
    assert rows == {(h, c) for h in (9, 25, 49, 81) for c in (2, 4)}
    rt = r["realtime_factor"]  # simulate on paper in fresh processes (a sane value, no speed)
    assert rt["scenario"] == "paper" and len(rt["runs"]) == 3
    for run in rt["runs"]:
        assert 7.0 < run["sim_s"] < 9.0 and run["wall_s"] > 0
        assert run["factor"] == run["sim_s"] / run["wall_s"]
    assert rt["in_process"] == sorted(x["factor"] for x in rt["runs"])[1]
    assert all(s["fixed_median_us"] > 0 and s["float_median_us"] > 0 for s in r["scaling"])
