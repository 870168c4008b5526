"""Lockstep that cannot go stale (issue 10 item 4): the period binding and the reply timeout.

The plant sends its period number (BRAKE_DEMAND.PlantPeriod), the ECU echoes it
(VALVE_CMD.AnswersPeriod) and the plant applies a command only in the period it
answers; in lockstep the plant waits up to --reply-timeout for the reply, so a
shorter pause of a node (SIGSTOP, then SIGCONT) leaves the run bit-identical and a
longer one stops it with one line and exit 1. The pauses are real (that is the
point), short, and the assertions are about the results, never about seconds.
"""
from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dbc.codec import Codec
from plant.node import PlantNode
from plant.scenario import load_scenario
from tests.test_system import ROOT, _children_of, _cli_start, _finish, _wait_until, _work_dir

PERIOD = 0.005
RUN = ["run", "--scenario", "paper", "--mode", "lockstep", "--json"]


def test_a_plant_alone_stops_at_the_first_unanswered_period_with_one_line(tmp_path):
    """The default --on-reply-timeout stop: no stale or missing reply is ever gone on with."""
    from dbc import secoc

    key_file = tmp_path / "key"
    secoc.write_key_file(key_file, secoc.new_key())
    proc = subprocess.run([sys.executable, "-m", "plant", "--interface", "virtual", "--channel",
                           "alone", "--reply-timeout", "0.05", "--key-file", str(key_file)],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 3, proc.stderr
    assert proc.stderr.splitlines() == ["plant: no reply from the ECU to the period at t = 0.000 s "
                                        "within --reply-timeout 0.05 s (a node paused or gone): run stopped"]


def _plant_with_command(answers_offset: int) -> PlantNode:
    """A plant node that got, in period 0, a valid VALVE_CMD answering period 0 + offset."""
    plant = PlantNode(load_scenario("paper"), "table", PERIOD)
    plant.outgoing()
    ecu = Codec()  # the ECU's own alive counter
    frame = ecu.encode("VALVE_CMD", {"DutyBuildFront": 0, "DutyDumpFront": 255, "DutyBuildRear": 0,
                                     "DutyDumpRear": 255, "AnswersPeriod": answers_offset % 65536},
                       scaling=False)
    plant.run_period([frame])
    return plant


def test_the_plant_applies_a_command_in_the_period_it_answers():
    plant = _plant_with_command(0)
    assert plant.valve_commands == 1 and plant.stale_refused == 0 and plant.fallback_periods == 0
    assert plant.rows[-1][13:15] == (0.0, 0.0)  # build 0 applied (dump full)


@pytest.mark.parametrize("offset", [-1, 1, 65535])
def test_the_plant_never_applies_a_command_of_another_period(offset):
    plant = _plant_with_command(offset)
    assert plant.valve_commands == 1  # it passed the per-frame checks ...
    assert plant.stale_refused == 1 and plant.fallback_periods == 1  # ... and was refused
    assert plant.rows[-1][13:15] == (1.0, 1.0)  # de-energised valves: build open




@pytest.fixture(scope="module")
def undisturbed(tmp_path_factory) -> dict:
    d = tmp_path_factory.mktemp("undisturbed")
    done = _finish(_cli_start(RUN + ["--log", str(d / "run.log")], d))
    return done.json()


def _paused_run(tmp_path: Path, who: str, pause: float, extra=()) -> tuple:
    """`abs-sim run` with the process `who` (its cmdline has `-m who`) stopped for `pause` s of
    wall clock once the run has started; the finished call and whether the launcher was still
    running when the paused process was continued."""
    proc = _cli_start(RUN + ["--log", str(tmp_path / "run.log"), *extra], tmp_path)
    try:
        work = _wait_until(lambda: list(tmp_path.glob("abs-run-*")), 60, "the work directory")[0]
        _wait_until(lambda: (work / "go").exists(), 60, "the start of the run")
        pid = _wait_until(lambda: next((p for p, cmd in _children_of(proc.pid).items()
                                         if f"-m {who} " in cmd + " "), None), 10, who)
        time.sleep(0.5)  # into the stop (the assertion does not depend on where)
        os.kill(pid, signal.SIGSTOP)
        try:
            time.sleep(pause)
        finally:
            os.kill(pid, signal.SIGCONT)
        running = proc.poll() is None
    except BaseException:
        _finish(proc, 1)
        raise
    return _finish(proc), running


@pytest.mark.parametrize("who", ["ecu", "tools.harness.hub"])
def test_a_pause_shorter_than_the_reply_timeout_leaves_the_run_bit_identical(tmp_path, undisturbed, who):
    done, running = _paused_run(tmp_path, who, 2.0)
    assert running, "the run ended before the pause was over: it did not test the pause"
    assert done.json() == undisturbed
    assert undisturbed["stale_commands_refused"] == 0 and undisturbed["missed_cycles"] == 0
    assert not done.left


def test_a_pause_longer_than_the_reply_timeout_stops_the_run_with_one_line(tmp_path):
    done, running = _paused_run(tmp_path, "ecu", 2.5, ["--reply-timeout", "1"])
    assert running
    assert done.rc == 1, done.err
    lines = [ln for ln in done.err.splitlines() if ln.startswith("abs-sim:")]
    assert lines == ["abs-sim: no reply to a lockstep period within --reply-timeout 1 s (a node "
                     "paused or gone): the run was stopped, no KPIs"], done.err
    assert "Traceback" not in done.err and done.out == ""
    assert not done.left
