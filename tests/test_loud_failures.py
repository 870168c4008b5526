"""A run that went wrong never looks right: it says so, and exits non-zero unless a fault
was asked for (then it says so and exits 0). The summary and the JSON always carry the
FAILSAFE entries, the plant's fallback periods and the missed lockstep cycles."""
from __future__ import annotations

import argparse
import json
import re
import subprocess
import sys
from pathlib import Path

from plant.scenario import load_scenario
from tools.cli import _report, main
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import parse_fault

ROOT = Path(__file__).resolve().parents[1]
SHORT = 'name = "short"\nv0 = 12.0\n[[segment]]\nsurface = "dry"\n'


def _args(**kw):
    return argparse.Namespace(json=True, plot=None, **kw)


def test_json_always_has_failsafe_fallback_and_missed_cycles(capsys):
    assert main(["simulate", "--scenario", "paper", "--json"]) == 0
    k = json.loads(capsys.readouterr().out)
    assert (k["failsafe_entries"], k["plant_fallback_periods"], k["missed_cycles"]) == (0, 0, 0)
    assert k["ecu_answered"] is True


def test_a_failsafe_without_an_injected_fault_exits_1_with_a_warning(capsys):
    cfg = RunConfig(load_scenario("paper"), ecu="fixed",
                    faults=(parse_fault("burst:PLANT:2:0.1"),), max_time=30.0)
    trace = run(cfg)
    assert trace.meta["failsafe_entries"] == 1
    # as if it had happened on its own (a stalled realtime run, say): exit 1, a warning
    assert _report(trace, cfg, _args(), intended=False) == 1
    out, err = capsys.readouterr()
    assert json.loads(out)["failsafe_entries"] == 1
    assert "abs-sim: warning: the ECU went FAILSAFE 1 time(s) during the stop" in err
    # with the fault asked for, the same run is what was wanted: exit 0, still said
    assert _report(trace, cfg, _args(), intended=True) == 0
    assert "FAILSAFE 1 time(s) during the stop" in capsys.readouterr().err


def test_the_text_summary_shows_the_counts_without_faults(capsys):
    assert main(["simulate", "--scenario", "paper"]) == 0
    out = capsys.readouterr().out
    for line in (r"FAILSAFE entries\s+0", r"valve fallback\s+0 periods", r"missed ECU cycles\s+0"):
        assert re.search(rf"^{line}$", out, re.M), out


def test_a_plant_whose_ecu_never_answers_exits_1(tmp_path):
    """python-can's virtual bus is private to a process: a plant on it hears no ECU."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    proc = subprocess.run([sys.executable, "-m", "plant", "--interface", "virtual", "--channel",
                           "alone", "--scenario", str(scenario), "--reply-timeout", "0.05",
                           "--on-reply-timeout", "fallback",  # go on without it (the default stops)
                           "--no-secoc"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    assert "plant: the ECU never answered" in proc.stderr and "Traceback" not in proc.stderr
    assert "lockstep ECU cycle(s) missed" in proc.stderr


def test_a_grade_braked_from_t_0_is_warned_about(tmp_path, capsys):
    """A graded scenario without a drive before the stop runs, with a warning that the ECU
    cannot learn the grade (docs/ASSUMPTIONS.md, "Reference speed"); with `cruise_s`, or for a
    bound (no ECU), none."""
    graded = 'name = "graded"\nv0 = 8.0\ngrade_percent = -5.0\n[[segment]]\nsurface = "dry"\n'
    for text, controller, warned in ((graded, "odafnc", True),
                                     (graded.replace("v0 = 8.0", "v0 = 8.0\ncruise_s = 1.0"),
                                      "odafnc", False),
                                     (graded, "ideal-actuator", False)):
        path = tmp_path / "graded.toml"
        path.write_text(text)
        assert main(["simulate", "--scenario", str(path), "--controller", controller,
                     "--json"]) == 0
        err = capsys.readouterr().err
        assert ("a road grade of -5 % braked from t = 0 (no cruise_s)" in err) is warned, err
