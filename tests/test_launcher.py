"""The launcher's ways out (tools/harness/launcher.py): no work directory is left behind on
any of them, a SIGKILL of the launcher included, and a node killed from outside is a failed
run (exit 1, one line), not a usage error (exit 2)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading

import pytest

from tests.test_system import ROOT, _at_work, _finish, _kill_session, _wait_until


def _start(args: list[str], tmpdir) -> subprocess.Popen:
    """`abs-sim ARGS` in a new session, its temporary files under tmpdir, the work directory
    not kept (as a user runs it)."""
    env = {k: v for k, v in os.environ.items() if k != "ABS_SIM_KEEP_WORK"}
    env["TMPDIR"] = str(tmpdir)
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


def _work_dirs(tmpdir):
    return sorted(tmpdir.glob("abs-run-*"))


def test_a_normal_run_leaves_no_work_directory(tmp_path):
    done = _finish(_start(["run", "--scenario", "paper", "--log", str(tmp_path / "r.log")], tmp_path))
    assert done.rc == 0, done.err
    # the guardian may still be on its way out; the launcher removed the directory itself
    assert _work_dirs(tmp_path) == []


def test_a_launch_error_leaves_no_work_directory(tmp_path):
    done = _finish(_start(["run", "--interface", "no-such-interface", "--log",
                           str(tmp_path / "r.log")], tmp_path))
    assert done.rc == 2 and "logger exited with status 2 while starting" in done.err
    assert _work_dirs(tmp_path) == []


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_a_sigkilled_launcher_leaves_no_work_directory(tmp_path):
    log = tmp_path / "r.log"
    proc = _start(["run", "--scenario", "paper", "--log", str(log)], tmp_path)
    try:
        _at_work(proc, log)
        assert len(_work_dirs(tmp_path)) == 1
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        _wait_until(lambda: not _work_dirs(tmp_path), 20,
                    "the work directory to go after the launcher's SIGKILL")
    finally:
        _kill_session(proc)


def test_a_node_killed_from_outside_is_a_failed_run(tmp_path):
    """SIGKILL of the ECU by its PID (not a --fault): exit 1, one line naming it."""
    log = tmp_path / "r.log"
    proc = _start(["run", "--scenario", "paper", "--log", str(log)], tmp_path)
    try:
        kids = _at_work(proc, log)
        ecu, = [pid for pid, cmd in kids.items() if " -m ecu " in cmd + " "]
        os.kill(ecu, signal.SIGKILL)
        done = _finish(proc)
    finally:
        _kill_session(proc)
    assert done.rc == 1, done.err
    assert "abs-sim: ecu was killed by SIGKILL during the run: no KPIs" in done.err
    assert "Traceback" not in done.err and done.left == []
    assert _work_dirs(tmp_path) == []
