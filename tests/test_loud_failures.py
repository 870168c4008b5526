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

import numpy as np

from plant.scenario import load_scenario
from tools.cli import _report, common, main
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import parse_fault

ROOT = Path(__file__).resolve().parents[1]
SHORT = 'name = "short"\nv0 = 12.0\n[[segment]]\nsurface = "dry"\n'


def _args(**kw):
    return argparse.Namespace(json=True, plot=None, **kw)


def test_json_always_has_failsafe_fallback_and_missed_cycles(capsys):
    assert main(["simulate", "--scenario", "paper", "--preset", "paper", "--json"]) == 0
    k = json.loads(capsys.readouterr().out)
    assert (k["failsafe_entries"], k["plant_fallback_periods"], k["missed_cycles"]) == (0, 0, 0)
    assert k["ecu_answered"] is True


def test_a_failsafe_without_an_injected_fault_exits_1_with_a_warning(capsys):
    cfg = RunConfig(load_scenario("paper", "paper"), ecu="fixed",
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
    assert main(["simulate", "--scenario", "paper", "--preset", "paper"]) == 0
    out = capsys.readouterr().out
    for line in (r"FAILSAFE entries\s+0", r"valve fallback\s+0 periods", r"missed ECU cycles\s+0"):
        assert re.search(rf"^{line}$", out, re.M), out


def test_a_plant_whose_ecu_never_answers_exits_1(tmp_path):
    """python-can's virtual bus is private to a process: a plant on it hears no ECU."""
    scenario = tmp_path / "short.toml"
    scenario.write_text(SHORT)
    proc = subprocess.run([sys.executable, "-m", "plant", "--interface", "virtual", "--channel",
                           "alone", "--scenario", str(scenario), "--preset", "paper", "--reply-timeout", "0.05",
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
        assert main(["simulate", "--scenario", str(path), "--preset", "paper", "--controller", controller,
                     "--json"]) == 0
        err = capsys.readouterr().err
        assert ("a road grade of -5 % braked from t = 0 (no cruise_s)" in err) is warned, err


# --- KPIs that a calibration cannot hide ----------------------------------------------------
SHORT_SCENARIO = str(ROOT / "tests" / "data" / "short.toml")


def _warnings(err: str) -> list[str]:
    return [line for line in err.splitlines() if line.startswith("abs-sim: warning: ")]


def test_a_cut_off_above_every_speed_reports_the_lock_and_warns(capsys):
    """cutoff_speed=50 keeps the ABS off for the whole stop: the lock is measured against the
    fixed 10 km/h, not the ECU's cut-off, so it shows (plain braking's 9 s on `paper`), and one
    line says the ABS never engaged; exit 1."""
    assert main(["simulate", "--preset", "paper", "--ecu-set", "cutoff_speed=50", "--json"]) == 1
    out, err = capsys.readouterr()
    k = json.loads(out)
    assert 8.5 < k["wheel_lock_s"] < 9.5, k
    assert 113.0 < k["stopping_distance_m"] < 114.5  # the no-abs stop
    (line,) = _warnings(err)
    assert "a wheel locked for 9.0" in line and "the ABS never engaged" in line, err
    assert "--ecu-set cutoff_speed=50" in line, err
    # the same calibration in the table: the lock row shows it too
    assert main(["simulate", "--preset", "paper", "--ecu-set", "cutoff_speed=50"]) == 1
    assert re.search(r"^wheel lock above 10 km/h\s+9\.0\d\d s$", capsys.readouterr().out, re.M)


def test_a_wrong_wheel_radius_exits_1_naming_the_cause(capsys):
    """wheel_radius=1 (the car's is about 0.3 m): the stop is 4.7 x plain braking and the speed
    estimate is off by 3 (relative RMS); each says so, naming the setting; exit 1."""
    assert main(["simulate", "--preset", "paper", "--ecu-set", "wheel_radius=1", "--json"]) == 1
    out, err = capsys.readouterr()
    k = json.loads(out)
    assert k["stopping_distance_m"] > 4 * 113.6 and k["vehicle_speed_error_rms"] > 3.0
    lines = _warnings(err)
    assert len(lines) == 2, err
    assert "x plain braking of the same scenario (113.6 m, --controller no-abs" in lines[0]
    assert "vehicle speed estimate is off the truth by 3.04 RMS" in lines[1]
    assert all("(--ecu-set wheel_radius=1)" in line for line in lines), err


def test_a_fault_run_is_not_failed_by_the_calibration_check(capsys):
    """With --fault the same warnings are given, marked, and the exit status is 0."""
    assert main(["simulate", "--scenario", SHORT_SCENARIO, "--preset", "paper", "--ecu-set", "wheel_radius=1",
                 "--fault", "drop:0.001", "--json"]) == 0
    lines = _warnings(capsys.readouterr().err)
    assert any("brakes worse than no ABS (a fault was injected)" in line for line in lines), lines
    assert any("does not fit the car, so every slip the ECU computes is off (a fault was "
               "injected)" in line for line in lines), lines


def test_the_default_calibration_runs_no_plain_braking_comparison(capsys, monkeypatch):
    """Without --ecu-set no no-abs run is made (the test suite checks the default)."""
    def refuse(cfg):
        raise AssertionError("plain braking run without --ecu-set")

    monkeypatch.setattr(common, "plain_braking_m", refuse)
    assert main(["simulate", "--scenario", SHORT_SCENARIO, "--preset", "paper", "--json"]) == 0
    assert _warnings(capsys.readouterr().err) == []


def _failsafe_trace(episodes: list[tuple[int, int]], ecu_count: int, realtime: bool = False):
    """A short run's trace with the ECU's mode rewritten by hand: FAILSAFE (2) over each
    (first, last) sample range, ACTIVE (1) elsewhere, the ECU's own count `ecu_count`, and
    as `abs-sim run --mode realtime` marks it when `realtime`."""
    cfg = RunConfig(load_scenario(SHORT_SCENARIO, "paper"), ecu="fixed", reference="table")
    trace = run(cfg)
    mode = np.ones_like(trace.mode)
    for first, last in episodes:
        mode[first:last + 1] = 2
    trace.mode = mode
    trace.meta["failsafe_entries"] = ecu_count
    trace.meta["ecu_clock_runs_on"] = realtime
    return trace, cfg


def test_the_table_json_and_warning_give_one_failsafe_count(capsys):
    """The plant's trace is the source: two entries seen, one counted by the ECU (ECU_DIAG
    timed out inside a FAILSAFE under load) give 2 in the table, the JSON and the warning."""
    for realtime in (False, True):
        trace, cfg = _failsafe_trace([(100, 120), (150, 200)], ecu_count=1, realtime=realtime)
        assert _report(trace, cfg, argparse.Namespace(json=False, plot=None), intended=False) == 1
        out, err = capsys.readouterr()
        assert re.search(r"^FAILSAFE entries\s+2$", out, re.M), out
        assert "FAILSAFE after the stop" not in out
        assert "the ECU went FAILSAFE 2 time(s) during the stop" in err
        assert _report(trace, cfg, _args(), intended=False) == 1
        k = json.loads(capsys.readouterr().out)
        assert k["failsafe_entries"] == 2 and "failsafe_after_stop" not in k


def test_realtime_entries_after_the_stop_are_given_apart(capsys):
    """Realtime: the ECU counted one entry more than the plant saw (its inputs time out after
    the plant's last period): the stop's count everywhere, the other one apart and named."""
    trace, cfg = _failsafe_trace([(100, 120)], ecu_count=2, realtime=True)
    assert _report(trace, cfg, argparse.Namespace(json=False, plot=None), intended=False) == 1
    out, err = capsys.readouterr()
    assert re.search(r"^FAILSAFE entries\s+1$", out, re.M), out
    assert re.search(r"^FAILSAFE after the stop \(ECU's count\)\s+1$", out, re.M), out
    assert "the ECU went FAILSAFE 1 time(s) during the stop" in err
    _report(trace, cfg, _args(), intended=False)
    k = json.loads(capsys.readouterr().out)
    assert (k["failsafe_entries"], k["failsafe_after_stop"]) == (1, 1)


def test_an_entry_the_plant_never_saw_counts_in_lockstep(capsys):
    """In memory and in lockstep the ECU stops with the plant: an entry it counted whose every
    ECU_DIAG was lost (a flood starving them) is the stop's, in the table and the warning."""
    trace, cfg = _failsafe_trace([], ecu_count=1)
    assert _report(trace, cfg, argparse.Namespace(json=False, plot=None), intended=False) == 1
    out, err = capsys.readouterr()
    assert re.search(r"^FAILSAFE entries\s+1$", out, re.M), out
    assert "FAILSAFE after the stop" not in out
    assert "the ECU went FAILSAFE 1 time(s) during the stop" in err


def test_secoc_failures_read_the_same_number_everywhere(capsys):
    """A spoofing third node: the table's SecOC row, the warning and the receiver's count in
    the fault summary give one number."""
    assert main(["simulate", "--scenario", SHORT_SCENARIO, "--preset", "paper", "--fault", "spoof:VALVE_CMD"]) == 0
    out, err = capsys.readouterr()
    row = re.search(r"^SecOC failures plant VALVE_CMD\s+(\d+) authentication, (\d+) freshness$",
                    out, re.M)
    assert row, out
    auth, fresh = int(row[1]), int(row[2])
    assert auth + fresh > 0
    assert (f"plant: VALVE_CMD failed SecOC {auth + fresh} times ({auth} authentication, "
            f"{fresh} freshness;") in err, err
    receiver = re.search(r"^plant receiver: (.*)$", out, re.M)[1]
    counts = dict(p.split(" ") for p in receiver.split(", "))
    assert int(counts.get("auth", 0)) == auth and int(counts.get("freshness", 0)) == fresh, receiver
