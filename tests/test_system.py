"""System tests of `abs-sim run`: the hub, the logger, the ECU and the plant as OS processes.

What is checked: lockstep on a bus gives the same KPIs as the in-memory
`abs-sim simulate`, bit for bit; the logs the run writes (.log, .asc, .blf)
are readable by python-can, cantools and can-utils and lose no frame; no
process outlives a run (normal end, timeout, a crashed child, Ctrl-C,
SIGTERM); realtime mode brakes without locking and reports its timing; the
hub listens on 127.0.0.1 only; bad input is one line and exit status 2.

Every process a test starts is started in a session of its own (or is a
child the test holds), found by PID and ended in a `finally`.
"""
from __future__ import annotations

import json
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import can
import pytest

import dbc
from dbc.bus import can_id
from dbc.codec import Codec
from dbc.frames import EFF_FLAG, RTR_FLAG
from ecu.node import INPUTS
from tools.harness.launcher import Children, LaunchError, RunFailed, SystemConfig, run_system

ROOT = Path(__file__).resolve().parents[1]
DBC = Path(dbc.__file__).parent / "abs.dbc"
CANTOOLS = Path(sys.executable).with_name("cantools")
RUN_TIMEOUT = 120.0  # s, wall clock of one CLI call before the test gives up

_CODEC = Codec()
ID = {m.name: m.frame_id for m in _CODEC.db.messages}
PLANT_FRAMES = ("REFERENCE_SLIP", "BRAKE_DEMAND", "PLANT_TRUTH_A", "PLANT_TRUTH_B", "PLANT_TRUTH_C",
                "LONG_ACCEL", "WHEEL_SPEEDS")  # issue 12: the accelerometer and the speed truth
JITTER_LINE = re.compile(r"ECU cycle start jitter: median \d+\.\d+ ms, p99 \d+\.\d+ ms, "
                         r"max \d+\.\d+ ms; deadline misses \d+")


# --- processes ---------------------------------------------------------------------------

def _stat(pid: int) -> tuple[str, int, int, int] | None:
    """(state, ppid, process group, session) of a process, None if it is gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError):
        return None
    fields = text.rsplit(")", 1)[1].split()
    return fields[0], int(fields[1]), int(fields[2]), int(fields[3])


def _alive(pid: int) -> bool:
    """Running or stopped (a zombie has ended; it only waits to be reaped)."""
    st = _stat(pid)
    return st is not None and st[0] != "Z"


def _pids():
    return (int(d) for d in os.listdir("/proc") if d.isdigit())


def _session(sid: int) -> list[int]:
    """Live processes of session `sid` (a test's launcher and everything below it)."""
    return [pid for pid in _pids() if (st := _stat(pid)) is not None and st[3] == sid and st[0] != "Z"]


def _children_of(ppid: int) -> dict[int, str]:
    """pid -> command line of the live children of `ppid`."""
    found = {}
    for pid in _pids():
        st = _stat(pid)
        if st is not None and st[1] == ppid and st[0] != "Z":
            try:
                found[pid] = Path(f"/proc/{pid}/cmdline").read_text().replace("\0", " ")
            except OSError:
                pass
    return found


def _kill_session(proc: subprocess.Popen) -> None:
    """SIGKILL whatever is left of a session this test started (by PID), and reap its leader."""
    for pid in _session(proc.pid):
        if pid != os.getpid():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
    if proc.poll() is None:
        proc.kill()
    proc.wait()


def _wait_until(predicate, timeout: float, what: str):
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(0.02)


def _cli_start(args: list[str], tmpdir: Path) -> subprocess.Popen:
    """`abs-sim ARGS` in a new session; the launcher's work directory goes under tmpdir."""
    env = dict(os.environ, TMPDIR=str(tmpdir), ABS_SIM_KEEP_WORK="1")
    return subprocess.Popen([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)


class Done:
    """A finished CLI call: status, output, and the processes of its session still alive."""

    def __init__(self, proc: subprocess.Popen, out: str, err: str, left: list[int]) -> None:
        self.rc, self.out, self.err, self.left = proc.returncode, out, err, left

    def json(self) -> dict:
        assert self.rc == 0, self.err
        return json.loads(self.out)


def _finish(proc: subprocess.Popen, timeout: float = RUN_TIMEOUT) -> Done:
    try:
        out, err = proc.communicate(timeout=timeout)
        left = _session(proc.pid)  # the launcher has exited: nothing of its session may remain
    finally:
        _kill_session(proc)
    return Done(proc, out, err, left)


def cli(args: list[str], tmpdir: Path, timeout: float = RUN_TIMEOUT) -> Done:
    return _finish(_cli_start(args, tmpdir), timeout)


def _work_dir(tmpdir: Path) -> Path:
    """The one work directory (abs-run-*) the launcher made under tmpdir."""
    dirs = sorted(tmpdir.glob("abs-run-*"))
    assert len(dirs) == 1, dirs
    return dirs[0]


def _cleanup_children(children: Children) -> None:
    for _, proc in children.procs:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _assert_all_gone(children: Children) -> None:
    assert children.procs, "the run started no process"
    for name, proc in children.procs:
        assert proc.poll() is not None, f"{name} (pid {proc.pid}) is still running"
        assert not _alive(proc.pid), f"{name} (pid {proc.pid}) is still alive"


# --- lockstep equality and the logs: one batch of runs, in parallel ----------------------

#: name -> (scenario, extra options, log suffix); every run also has a `simulate` twin.
#: The ODAFNC runs pin the paper's table reference (its REFERENCE_SLIP frames are in the
#: logs); "onboard" is the default of simulate and run (issue 12): no REFERENCE_SLIP at all.
RUNS = {
    "fixed": ("short", ["--ecu", "fixed", "--reference", "table"], ".log"),
    "float": ("short", ["--ecu", "float", "--reference", "table"], ".asc"),
    "bang-bang": ("short", ["--controller", "bang-bang"], ".blf"),
    "threshold": ("short", ["--controller", "threshold"], ".log"),
    "paper": ("paper", ["--ecu", "fixed", "--reference", "table"], ".log"),
    "onboard": ("paper", [], ".log"),  # the defaults: the firmware with its onboard estimate
    "ecu-set": ("short", ["--ecu", "fixed", "--reference", "table", "--ecu-set", "gamma=0"], ".log"),  # reaches python -m ecu
    "ideal-actuator": ("short", ["--controller", "ideal-actuator", "--reference", "optimizer"], ".log"),
}


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory, short_toml) -> dict:
    """`abs-sim run --json --log ...` and `abs-sim simulate --json` for every RUNS entry."""
    base = tmp_path_factory.mktemp("lockstep")
    started = {}
    try:
        for name, (scenario, opts, suffix) in RUNS.items():
            spec = short_toml if scenario == "short" else scenario
            d = base / name
            d.mkdir()
            log = d / f"run{suffix}"
            started[name, "run"] = (_cli_start(["run", "--scenario", spec, "--preset", "paper", *opts, "--json",
                                                "--log", str(log), "--timeout", "100"], d), d, log)
            started[name, "simulate"] = (_cli_start(["simulate", "--scenario", spec, "--preset", "paper", *opts,
                                                     "--json"], d), d, None)
        done = {}
        for key, (proc, d, log) in started.items():
            done[key] = (_finish(proc), d, log)
    finally:
        for proc, _, _ in started.values():
            _kill_session(proc)
    return done


@pytest.mark.parametrize("name", list(RUNS))
def test_lockstep_run_equals_simulate(lockstep_runs, name):
    run, _, _ = lockstep_runs[name, "run"]
    sim, _, _ = lockstep_runs[name, "simulate"]
    assert run.rc == 0, run.err
    assert "Traceback" not in run.err, run.err
    assert run.left == [], f"processes left after the run: {run.left}"
    k = run.json()
    assert k == sim.json()
    assert k["stopping_distance_m"] is not None  # the vehicle stopped


def test_the_default_run_is_the_onboard_estimate(lockstep_runs):
    """simulate and run without --reference: the ODAFNC with its onboard optimal slip, so no
    road observer on the bus (no REFERENCE_SLIP in the log)."""
    run, _, log = lockstep_runs["onboard", "run"]
    assert run.json()["reference"] == "onboard"
    ref_id = Codec().by_name["REFERENCE_SLIP"].frame_id
    ids = {m.arbitration_id for m in _frames(log)}
    assert ref_id not in ids and Codec().by_name["WHEEL_SPEEDS"].frame_id in ids


def test_ecu_set_changes_the_run(lockstep_runs):
    """The gamma=0 run differs from the default one: the setting reached the ECU process."""
    assert lockstep_runs["ecu-set", "run"][0].json() != lockstep_runs["fixed", "run"][0].json()


def test_a_calibration_that_keeps_the_abs_off_fails_the_run(tmp_path, short_toml):
    """run --ecu-set cutoff_speed=50 on processes: the lock shows (against the fixed 10 km/h,
    not the ECU's cut-off), one warning says the ABS never engaged, exit 1; inspect of its log
    reports the same lock and warns too."""
    log = tmp_path / "co.log"
    done = cli(["run", "--scenario", short_toml, "--preset", "paper", "--ecu-set", "cutoff_speed=50", "--json",
                "--log", str(log)], tmp_path)
    assert done.rc == 1 and "Traceback" not in done.err, done.err
    assert done.left == []
    k = json.loads(done.out)
    assert k["wheel_lock_s"] > 1.0, k
    (line,) = [w for w in done.err.splitlines() if w.startswith("abs-sim: warning: ")]
    assert "the ABS never engaged" in line and "--ecu-set cutoff_speed=50" in line, done.err
    inspected = cli(["inspect", str(log), "--preset", "paper", "--json"], tmp_path)
    assert inspected.rc == 0, inspected.err
    report = json.loads(inspected.out)
    assert abs(report["wheel_lock_s"] - k["wheel_lock_s"]) <= 0.01, (report["wheel_lock_s"], k)
    assert any("the ABS never engaged" in w for w in report["warnings"]), report["warnings"]


def _frames(path: Path) -> list[can.Message]:
    with can.LogReader(str(path)) as reader:
        return list(reader)


@pytest.mark.parametrize("name", ["fixed", "float", "bang-bang"])
def test_log_readable_and_nothing_lost(lockstep_runs, name):
    run, d, log = lockstep_runs[name, "run"]
    assert run.rc == 0, run.err
    work = _work_dir(d)
    plant = json.loads((work / "plant.json").read_text())
    ecu = json.loads((work / "ecu.json").read_text())
    logged = json.loads((work / "logger.json").read_text())

    frames = _frames(log)
    assert len(frames) == sum(logged.values()) > 0
    per_id = Counter(m.arbitration_id for m in frames)
    assert {str(k): v for k, v in per_id.items()} == logged
    # every frame the plant sent is in the log
    sent = {int(k): v for k, v in plant["sent"].items()}
    assert set(sent) == {ID[n] for n in PLANT_FRAMES}
    for fid, n in sent.items():
        assert per_id[fid] >= n, f"0x{fid:X}: {per_id[fid]} logged, {n} sent"
        assert per_id[fid] == n  # one bus, one sender: exactly, no duplicates either
    # every frame the ECU sent (VALVE_CMD and ECU_DIAG per cycle, the others every 2nd / 20th)
    cycles = ecu["cycles"]
    assert cycles == sent[ID["WHEEL_SPEEDS"]]  # lockstep: one ECU cycle per plant period
    assert per_id[ID["VALVE_CMD"]] == per_id[ID["ECU_DIAG"]] == cycles
    assert per_id[ID["ECU_CTRL_FRONT"]] == per_id[ID["ECU_CTRL_REAR"]] == (cycles + 1) // 2
    assert per_id[ID["ECU_RX_STATS"]] == (cycles + 19) // 20
    assert set(per_id) == set(ID.values())
    assert plant["missed_cycles"] == 0 and plant["fallback_periods"] == 0
    # the frames are the DBC's: every one decodes
    for m in frames:
        _CODEC.db.decode_message(m.arbitration_id, bytes(m.data))


def test_cantools_decodes_every_line_of_the_candump_log(lockstep_runs, tmp_path):
    _, _, log = lockstep_runs["fixed", "run"]
    lines = log.read_text().splitlines()
    assert lines
    with open(log) as stdin:
        p = subprocess.run([str(CANTOOLS), "decode", "--single-line", str(DBC)], stdin=stdin,
                           capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    out = p.stdout.splitlines()
    assert len(out) == len(lines)
    names = {m.frame_id: m.name for m in _CODEC.db.messages}
    for src, dec in zip(lines, out):
        assert dec.startswith(src), (src, dec)
        fid = int(src.split()[2].split("#")[0], 16)
        assert f" :: {names[fid]}(" in dec, dec


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils' log2asc is not installed")
def test_can_utils_log2asc_converts_the_log(lockstep_runs, tmp_path):
    _, _, log = lockstep_runs["fixed", "run"]
    lines = log.read_text().splitlines()
    interface = lines[0].split()[1]  # the log's interface name (log2asc maps it to channel 1)
    out = tmp_path / "out.asc"
    p = subprocess.run(["log2asc", "-I", str(log), "-O", str(out), interface],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    converted = _frames(out)
    original = _frames(log)
    assert len(converted) == len(original) == len(lines)
    assert [(m.arbitration_id, bytes(m.data)) for m in converted] == \
           [(m.arbitration_id, bytes(m.data)) for m in original]


# --- no orphans --------------------------------------------------------------------------

@pytest.fixture
def launcher_tmp(tmp_path, monkeypatch):
    """The launcher's work directory under tmp_path (run_system in this process)."""
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    return tmp_path


def test_normal_run_leaves_no_process(launcher_tmp, short_toml):
    children = Children()
    before = signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)
    try:
        result = run_system(SystemConfig(scenario=short_toml, preset="paper", log=str(launcher_tmp / "r.log")),
                            children=children)
        assert [n for n, _ in children.procs] == ["hub", "logger", "ecu", "plant"]
        assert result["exit_status"] == {"hub": 0, "logger": 0, "ecu": 0, "plant": 0}
        assert result["plant"]["stopped"]
        _assert_all_gone(children)
        assert (signal.getsignal(signal.SIGTERM), signal.getsignal(signal.SIGINT)) == before
    finally:
        _cleanup_children(children)
    _assert_trace_equals_simulate(result, short_toml)


def _assert_trace_equals_simulate(result: dict, scenario: str) -> None:
    """The plant process's rows and the ECU process's theta are simulate's, bit for bit."""
    import numpy as np

    from plant.scenario import load_scenario
    from tools.harness.closedloop import RunConfig, run, theta_meta, trace_from_rows

    cfg = RunConfig(load_scenario(scenario, "paper"), ecu="fixed")
    sim = run(cfg)
    got = trace_from_rows(result["plant"]["rows"], cfg, result["plant"]["stopped"])
    got.meta.update(theta_meta(cfg.calibration, result["ecu"]["theta_initial"],
                               result["ecu"]["theta_final"]))
    for name in ("t", "x", "slip", "pressure", "duty_build", "duty_dump", "theta_norm",
                 "observer_error", "mode"):
        np.testing.assert_array_equal(getattr(got, name), getattr(sim, name), err_msg=name)
    for key in ("theta_initial", "theta_final", "theta_nominal"):
        assert got.meta[key] == sim.meta[key], key


class _Held(Exception):
    """Raised by the test's SIGINT handler: the signal the launcher held during a fork."""


def test_a_signal_held_during_a_fork_leaves_the_child_known(monkeypatch):
    """A Ctrl-C that lands while Children.start forks is held back and delivered when the
    signal mask is restored: the child must already be in `procs` then, or stop_all never
    ends it and it dies of the launcher's death signal after the launcher's last line (the
    hub's PORT line into a closed pipe: a BrokenPipeError traceback after "abs-sim:
    interrupted", 2 in 5 rounds of seven Ctrl-Cs at 0.6-1.2 s under load before the fix)."""
    import tools.harness.launcher as launcher

    real = subprocess.Popen

    def popen(*a, **kw):
        proc = real(*a, **kw)
        # pending on this thread, which start() has SIGINT blocked on during the fork (to this
        # thread, not the process: a test worker has other threads, which would take it; the
        # launcher has none)
        signal.pthread_kill(threading.get_ident(), signal.SIGINT)
        return proc

    def handler(signum, frame):
        raise _Held

    children = Children()
    previous = signal.signal(signal.SIGINT, handler)
    monkeypatch.setattr(launcher.subprocess, "Popen", popen)
    try:
        with pytest.raises(_Held):
            children.start("sleeper", ["timeit", "-n", "1", "import time; time.sleep(30)"])
        assert [n for n, _ in children.procs] == ["sleeper"]
        children.stop_all()
        _assert_all_gone(children)
    finally:
        signal.signal(signal.SIGINT, previous)
        _cleanup_children(children)


def test_timeout_stops_every_process(launcher_tmp):
    children = Children()
    t0 = time.monotonic()
    try:
        with pytest.raises(LaunchError, match=r"did not finish within 0\.5 s"):
            run_system(SystemConfig(scenario="paper", log=str(launcher_tmp / "r.log"), timeout=0.5),
                       children=children)
        assert [n for n, _ in children.procs] == ["hub", "logger", "ecu", "plant"]
        _assert_all_gone(children)
        assert time.monotonic() - t0 < 30
    finally:
        _cleanup_children(children)


def test_crashed_ecu_stops_every_process(launcher_tmp):
    children = Children()
    killed: dict = {}
    stop = threading.Event()

    def kill_ecu():
        # once the plant is started, SIGKILL the ECU (by its PID)
        while not stop.is_set():
            procs = dict(children.procs)
            if "plant" in procs:
                killed["pid"] = procs["ecu"].pid
                os.kill(procs["ecu"].pid, signal.SIGKILL)
                return
            time.sleep(0.02)

    killer = threading.Thread(target=kill_ecu, daemon=True)
    killer.start()
    try:
        # killed from outside, while starting or during the run: a failed run (exit 1), not a
        # usage error
        with pytest.raises(RunFailed, match=r"ecu was killed by SIGKILL (while starting|during "
                                            r"the run)"):
            run_system(SystemConfig(scenario="paper", log=str(launcher_tmp / "r.log"),
                                    timeout=60), children=children)
        assert killed["pid"] == dict(children.procs)["ecu"].pid
        _assert_all_gone(children)
    finally:
        stop.set()
        killer.join(timeout=5)
        _cleanup_children(children)


def _at_work(proc: subprocess.Popen, log: Path) -> dict[int, str]:
    """Wait until the launcher `proc` has all four children and frames are in the log (the
    plant runs its loop; a signal that lands while the launcher is still inside Popen for
    the plant is another matter); their pids and command lines."""
    def under_way():
        # the nodes (python -m ...), not the launcher's work-directory guardian (python -c)
        kids = {pid: c for pid, c in _children_of(proc.pid).items() if " -m " in c}
        started = len(kids) == 4 and any(" -m plant " in c for c in kids.values())
        return kids if started and log.exists() and log.stat().st_size > 0 else None

    return _wait_until(under_way, 30, "the hub, the logger, the ECU and the plant at work")


@pytest.mark.parametrize("how", ["sigint-launcher", "ctrl-c-group", "sigterm-launcher"])
def test_interrupt_stops_every_process(tmp_path, how):
    """Ctrl-C (to the launcher, or to its process group as a terminal does) and SIGTERM."""
    log = tmp_path / "r.log"
    proc = _cli_start(["run", "--scenario", "paper", "--preset", "paper", "--log", str(log)], tmp_path)
    try:
        kids = _at_work(proc, log)
        if how == "sigint-launcher":
            proc.send_signal(signal.SIGINT)
        elif how == "ctrl-c-group":
            os.killpg(proc.pid, signal.SIGINT)  # the launcher leads its session and group
        else:
            proc.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        done = _finish(proc, timeout=30)
        assert time.monotonic() - t0 < 10
        assert done.rc == 130, done.err
        assert "abs-sim: interrupted" in done.err
        assert "Traceback" not in done.err, done.err
        assert done.left == []
        assert not any(_alive(pid) for pid in kids), kids
    finally:
        _kill_session(proc)


@pytest.mark.parametrize("after", [0.05, 0.2, 0.5, 0.9])
def test_ctrl_c_during_start_up_is_one_line(tmp_path, after):
    """Ctrl-C while `abs-sim` still loads its modules or starts its children: the entry
    point (tools/entry.py) answers one line and 130, and nothing of the run is left.
    The delays only spread where the signal lands; every landing must give the same.
    They count from the end of the interpreter's own start-up (its `site` import, seen
    through -X importtime): a signal before that is Python's, before any code of ours runs."""
    env = dict(os.environ, TMPDIR=str(tmp_path))
    proc = subprocess.Popen([sys.executable, "-X", "importtime", "-m", "tools.entry", "run",
                             "--scenario", "paper", "--preset", "paper", "--log", str(tmp_path / "r.log")], cwd=ROOT,
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        for line in proc.stderr:  # the interpreter has imported site: our code runs next
            if line.rstrip().endswith("| site"):
                break
        time.sleep(after)  # to land the signal at some point of the start-up, not to wait
        os.killpg(proc.pid, signal.SIGINT)
        done = _finish(proc, timeout=60)
        # 130, or the end by SIGINT itself, which a shell reports as the same 130: a SIGINT
        # still pending when the interpreter has put the default handler back at exit
        # (seen under load when the signal lands while a child is forked)
        assert done.rc in (130, -signal.SIGINT), done.err
        assert "Traceback" not in done.err and done.err.strip().endswith("abs-sim: interrupted")
        assert done.left == []
    finally:
        _kill_session(proc)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="PR_SET_PDEATHSIG is Linux's")
def test_sigkill_of_the_launcher_leaves_no_process(tmp_path):
    """The children die with the launcher even when it cannot stop them (SIGKILL)."""
    log = tmp_path / "r.log"
    proc = _cli_start(["run", "--scenario", "paper", "--preset", "paper", "--log", str(log)], tmp_path)
    try:
        kids = _at_work(proc, log)
        assert sorted(c.split(" -m ")[1].split()[0] for c in kids.values()) == [
            "ecu", "plant", "tools.harness.hub", "tools.harness.logger"]
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        _wait_until(lambda: not any(_alive(pid) for pid in kids), 20,
                    f"the children {sorted(kids)} to end after the launcher's SIGKILL")
    finally:
        _kill_session(proc)


def test_a_log_another_run_is_writing_is_refused_and_left_alone(tmp_path):
    fcntl = pytest.importorskip("fcntl")
    log = tmp_path / "busy.log"
    log.write_text("(0.000000) abs 100#00\n")
    with open(log, "ab") as other:  # what the other run's launcher holds
        fcntl.flock(other.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        done = cli(["run", "--scenario", "paper", "--preset", "paper", "--log", str(log)], tmp_path, timeout=60)
    assert done.rc == 2, done.err
    assert "is being written by another run" in done.err and "Traceback" not in done.err
    assert log.read_text() == "(0.000000) abs 100#00\n"  # not truncated
    assert done.left == []


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs /dev/full")
def test_a_full_disk_is_reported_as_a_write_error(tmp_path):
    log = tmp_path / "full.log"
    log.symlink_to("/dev/full")  # every write fails with ENOSPC
    done = cli(["run", "--scenario", "paper", "--preset", "paper", "--log", str(log)], tmp_path, timeout=120)
    assert done.rc != 0
    assert re.search(r"logger: write error on .*full\.log: No space left on device; \d+ frames",
                     done.err), done.err
    assert "lost the bus" not in done.err and "Traceback" not in done.err
    assert done.left == []


# --- realtime ----------------------------------------------------------------------------

ATTEMPTS = 3


def _realtime(tmp_path: Path, args: list[str]) -> tuple[Done, dict]:
    """A realtime run on a host that did not stall it, retried up to ATTEMPTS times.

    Realtime runs on the wall clock of a shared machine: if the scheduler holds a node
    for more than three periods (15 ms), its frames time out at the receiver and the
    ECU goes FAILSAFE, which latches while the brake is applied (as designed). Such a
    run shows as an ECU input timeout before the plant stopped (the plant's end itself
    times out the four inputs of ecu/node.py INPUTS) and is run again; any other FAILSAFE fails the test. A reply
    held past the plant's next period is refused (plain braking for that period, a warning
    and exit 1); such a run is also run again."""
    for attempt in range(ATTEMPTS):
        d = tmp_path / f"attempt{attempt}"
        d.mkdir(parents=True)
        done = cli(["run", *args, "--mode", "realtime", "--log", str(d / "rt.log")], d)
        assert "Traceback" not in done.err, done.err
        assert done.left == []
        work = _work_dir(d)
        ecu = json.loads((work / "ecu.json").read_text())
        plant = json.loads((work / "plant.json").read_text())
        # a stalled run went FAILSAFE, or its plant refused a late command: it says so, exit 1
        failsafe = 2 in [row[15] for row in plant["rows"]]
        stale = plant["stale_commands_refused"]
        assert done.rc == (1 if failsafe or stale else 0), done.err
        if failsafe:
            assert "abs-sim: warning: the ECU went FAILSAFE" in done.err, done.err
        if stale:
            assert f"abs-sim: warning: {stale} period(s) whose latest valve command answered" \
                in done.err, done.err
        late = plant["late_commands_applied"]  # commands applied a period or more late
        if "--json" in args:  # the run's JSON says so, when there were any
            k = json.loads(done.out)
            assert k.get("late_commands_applied", 0) == late, done.out
            # FAILSAFE entries: the stop's (the plant's rows), those after its end apart
            modes = [row[15] for row in plant["rows"]]
            in_stop = sum(1 for i, m in enumerate(modes) if m == 2 and (i == 0 or modes[i - 1] != 2))
            assert k["failsafe_entries"] == in_stop, (k, in_stop)
            assert k["failsafe_entries"] + k.get("failsafe_after_stop", 0) == ecu["failsafe_entries"]
        elif late:
            assert re.search(rf"late commands applied\s+{late} periods", done.out), done.out
        if ecu["rx_counts"]["timeout"] <= len(INPUTS) and not stale:
            assert 2 not in [row[15] for row in plant["rows"]], "FAILSAFE without a timeout"
            return done, ecu
    pytest.fail(f"all {ATTEMPTS} realtime runs stalled (ECU input timeouts or late replies: "
                "the host is overloaded)")


def test_realtime_run_brakes_and_reports_timing(tmp_path, short_toml):
    k, ecu = _realtime(tmp_path / "json", ["--scenario", short_toml, "--preset", "paper", "--reference", "table", "--json"])
    assert ecu["cycles"] > 0 and "start_jitter_ms" in ecu
    kpis = k.json()
    assert kpis["stopping_distance_m"] is not None and kpis["stopping_time_s"] is not None
    assert kpis["wheel_lock_s"] == 0.0
    assert kpis["slip_rms_error"]["front"] is not None  # the controller was ACTIVE
    # the ECU runs on its own clock: by its phase against the plant's periods its replies land
    # in the period they answer or one later (plant.json late_commands_applied, measured 10 to
    # 423 of the run's periods on an idle host), so the bound is one period of delay's: the
    # same stop in simulate gives 0.0056 with none, 0.054 with one, 0.14 with two (front)
    assert kpis["slip_rms_error"]["front"] < 0.08 and kpis["slip_rms_error"]["rear"] < 0.08
    # the ECU ran before the driver braked (plant/__main__.py _power_up): its reference speed
    # starts from free-rolling wheels (measured 0.0017, as simulate; without the power-up
    # 0.06..0.14 and up to 0.1 s of wheel lock: the stop began before the ECU's first cycle)
    assert kpis["vehicle_speed_error_rms"] < 0.01

    t, ecu = _realtime(tmp_path / "text", ["--scenario", short_toml, "--preset", "paper", "--reference", "table"])
    m = JITTER_LINE.search(t.out)
    assert m, t.out
    assert m.group(0).endswith(f"deadline misses {ecu['deadline_misses']}")
    assert re.search(r"log: .*rt\.log\s+\(\d+ frames\)", t.out), t.out


# --- the hub -----------------------------------------------------------------------------

def _listeners(port: int) -> list[str]:
    """Local addresses of the LISTEN sockets on `port` (IPv4 and IPv6)."""
    found = []
    for table, width in (("/proc/net/tcp", 4), ("/proc/net/tcp6", 16)):
        try:
            rows = Path(table).read_text().splitlines()[1:]
        except FileNotFoundError:
            continue
        for row in rows:
            local, state = row.split()[1], row.split()[3]
            addr, p = local.split(":")
            if state != "0A" or int(p, 16) != port:
                continue
            raw = bytes.fromhex(addr)
            # the kernel prints each 32-bit word in host order
            raw = b"".join(raw[i:i + 4][::-1] if sys.byteorder == "little" else raw[i:i + 4]
                           for i in range(0, len(raw), 4))
            found.append(socket.inet_ntop(socket.AF_INET if width == 4 else socket.AF_INET6, raw))
    return found


def test_hub_listens_on_loopback_only():
    hub = subprocess.Popen([sys.executable, "-m", "tools.harness.hub", "--port", "0"], cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([hub.stdout], [], [], 30)
        assert ready, "the hub printed nothing"
        line = hub.stdout.readline()
        m = re.fullmatch(r"PORT (\d+)\n", line)
        assert m, line
        port = int(m.group(1))
        assert 0 < port < 65536
        assert _listeners(port) == ["127.0.0.1"]
        hub.terminate()
        assert hub.wait(timeout=10) == 0
    finally:
        if hub.poll() is None:
            hub.kill()
            hub.wait()


# --- SocketCAN ---------------------------------------------------------------------------

@pytest.mark.skipif(not Path("/sys/class/net/vcan0").exists(), reason="no vcan0 (SocketCAN)")
def test_socketcan_vcan0_run_equals_simulate(tmp_path, short_toml):
    run = cli(["run", "--scenario", short_toml, "--preset", "paper", "--interface", "socketcan", "--channel", "vcan0",
               "--json", "--log", str(tmp_path / "vcan.log")], tmp_path)
    sim = cli(["simulate", "--scenario", short_toml, "--preset", "paper", "--json"], tmp_path)
    assert run.left == []
    assert run.json() == sim.json()
    assert "hub:" not in run.err  # no embedded hub on a given interface
    assert _frames(tmp_path / "vcan.log")


# --- bad input ---------------------------------------------------------------------------

@pytest.mark.parametrize("args, message", [
    (["--log", "x.txt"], "--log must end in .log (candump), .asc or .blf, got 'x.txt'"),
    (["--scenario", "nope", "--preset", "paper", "--log", "LOG"], "bad scenario: 'nope': unknown built-in scenario"),
    (["--interface", "no-such-interface", "--log", "LOG"],
     "logger exited with status 2 while starting"),
], ids=["log-suffix", "scenario", "interface"])
def test_bad_input_is_one_line_and_status_2(tmp_path, args, message):
    args = [str(tmp_path / "r.log") if a == "LOG" else a for a in args]
    done = cli(["run", *args], tmp_path, timeout=60)
    assert done.rc == 2, (done.out, done.err)
    assert f"abs-sim: error: {message}" in done.err, done.err
    assert "Traceback" not in done.err, done.err
    assert done.out == ""
    assert done.left == []
    assert not (ROOT / "x.txt").exists() and not (tmp_path / "r.log").exists()


# --- process kills (issue 5) ---------------------------------------------------------------

def test_killed_ecu_the_plant_falls_back_and_the_car_stops(tmp_path):
    """kill:ecu@2: the ECU is SIGKILLed at t = 2 s; the plant's valve command times out,
    it de-energises the valves (plain braking), the stop completes, and the log shows both."""
    log = tmp_path / "kill.log"
    done = cli(["run", "--fault", "kill:ecu@2", "--json", "--log", str(log)], tmp_path)
    k = done.json()
    assert done.left == [] and "Traceback" not in done.err
    m = re.search(r"ecu killed at t = (\d+\.\d+) s", done.err)
    assert m and "'ecu': -9" in done.err, done.err
    killed_at = float(m.group(1))  # the launcher polls: at or a little after 2 s
    assert 2.0 <= killed_at < 2.5
    assert k["stopping_distance_m"] is not None
    plant = json.loads((_work_dir(tmp_path) / "plant.json").read_text())
    assert plant["fallback_periods"] > 0
    codec = Codec()
    valve_id = codec.by_name["VALVE_CMD"].frame_id
    truth_b = codec.by_name["PLANT_TRUTH_B"]
    valve_frames, fallback_from = 0, None
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            if msg.arbitration_id == valve_id:
                valve_frames += 1
            elif msg.arbitration_id == truth_b.frame_id:
                sig = truth_b.decode(bytes(msg.data))
                if sig["ValveFallback"] and fallback_from is None:
                    fallback_from = sig["SimTime"]
    # the ECU answered every period up to the kill, then nothing: the timeout
    assert abs(valve_frames - killed_at / 0.005) <= 5
    # the plant's fallback begins after the receive timeout (6 periods) after the kill
    assert fallback_from is not None and killed_at < fallback_from <= killed_at + 0.05
    # nothing lost: every frame the plant sent is in the log
    counts = Counter()
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            counts[str(msg.arbitration_id)] += 1
    for fid, n in plant["sent"].items():
        assert counts[fid] >= n, fid


def _logged_counts(log: Path) -> Counter:
    """Frames per can_id (identifier and flags, dbc/frames.py) in a log."""
    counts = Counter()
    with can.LogReader(str(log)) as reader:
        for msg in reader:
            counts[str(can_id(msg))] += 1
    return counts


@pytest.mark.parametrize("kill", ["plant", "hub"])
def test_log_is_flushed_and_complete_up_to_the_kill(tmp_path, kill):
    """kill:plant@1 / kill:hub@1: the log is readable to its last line and holds every frame
    the logger received; after a plant kill it also holds every frame the ECU sent."""
    log = tmp_path / "kill.log"
    done = cli(["run", "--fault", f"kill:{kill}@1", "--json", "--log", str(log)], tmp_path)
    assert done.left == [] and "Traceback" not in done.err, done.err
    assert re.search(rf"{kill} killed at t = 1\.\d+ s", done.err), done.err
    work = _work_dir(tmp_path)
    logged = _logged_counts(log)  # LogReader raises on a cut line
    received = json.loads((work / "logger.json").read_text())
    assert logged == Counter(received) and sum(logged.values()) > 100
    if kill == "plant":
        assert done.rc == 1 and "no KPIs" in done.err
        ecu = json.loads((work / "ecu.json").read_text())
        assert ecu["sent"] and all(logged[fid] >= n for fid, n in ecu["sent"].items()), ecu["sent"]
    else:
        # plain braking from the plant's loss of the bus (1.0-1.5 s, by the load): the wheels
        # lock and the stop is longer than ABS's 83.9 m (plain braking throughout: 113.6 m)
        k = done.json()
        assert "logger: lost the bus" in done.err, done.err
        assert k["stopping_distance_m"] > 90 and k["wheel_lock_s"] > 3, k


#: bus faults in `abs-sim run` (lockstep): each must give exactly what simulate gives
RUN_FAULTS = [("drop:0.05", "paper"), ("corrupt:0.05", "short"), ("burst:ECU:0.3000001:0.1", "short"),
              ("spoof:VALVE_CMD", "short"), ("flood:0x000:4000:0.2", "short"),
              ("flood:0x000:3100", "short"), ("fuzz:3000", "short"),
              ("burst:ECU:0.3000001:0.1", "short-cruise")]


@pytest.mark.parametrize("spec, scenario", RUN_FAULTS, ids=[f for f, _ in RUN_FAULTS])
def test_bus_faults_in_run_equal_simulate(tmp_path, short_toml, spec, scenario):
    """The injector sits in front of each receiving process's validation and the third node's
    frames go out from the plant's connection: the two-process run reproduces simulate."""
    scen = short_toml if scenario == "short" else scenario
    if scenario == "short-cruise":  # 0.5 s of driving first: the ECU's process learns it
        scen = tmp_path / "short-cruise.toml"  # from the launcher (--fault-origin)
        scen.write_text(Path(short_toml).read_text().replace("v0 = 15", "v0 = 15\ncruise_s = 0.5"))
        scen = str(scen)
    log = tmp_path / "fault.log"
    args = ["--scenario", scen, "--preset", "paper", "--fault", spec, "--seed", "1", "--json"]
    run = _cli_start(["run", *args, "--log", str(log)], tmp_path)
    sim = _cli_start(["simulate", *args], tmp_path)
    run, sim = _finish(run), _finish(sim)
    assert run.left == [] and "Traceback" not in run.err, run.err
    r = run.json()
    assert r == sim.json()
    assert r["faults"] == [spec]
    if spec == "drop:0.05":  # issue 5: single losses bridged
        assert r["failsafe_entries"] == 0 and r["wheel_lock_s"] == 0.0
    if spec == "flood:0x000:4000:0.2":  # the babbler starves everything below it: plain braking
        assert r["failsafe_entries"] == 1 and r["plant_fallback_periods"] > 0
    if spec.startswith(("spoof", "flood", "fuzz")):
        assert r["third_node"]["sent"] > 0
        # nothing lost: every frame the plant's connection sent (its own and the third
        # node's, extended and remote frames included) is in the log
        plant = json.loads((_work_dir(tmp_path) / "plant.json").read_text())
        logged = _logged_counts(log)
        assert all(logged[fid] >= n for fid, n in plant["sent"].items())
        if spec.startswith("fuzz"):
            assert any(int(fid) & EFF_FLAG for fid in plant["sent"])
            assert any(int(fid) & RTR_FLAG for fid in plant["sent"])


def test_run_rejects_bus_faults_in_realtime_with_a_message(tmp_path):
    done = cli(["run", "--fault", "drop:0.1", "--mode", "realtime", "--log", str(tmp_path / "x.log")],
               tmp_path)
    assert done.rc == 2 and "need --mode lockstep" in done.err and "Traceback" not in done.err
    assert done.left == []


def test_hub_elsewhere_needs_the_option_and_warns(tmp_path, short_toml):
    """--hub-host binds the embedded hub to another address (here 127.0.0.2, still loopback),
    with a warning; the nodes connect there and the run is the same."""
    done = cli(["run", "--scenario", short_toml, "--preset", "paper", "--hub-host", "127.0.0.2",
                "--log", str(tmp_path / "h.log")], tmp_path)
    assert done.rc == 0 and done.left == [], done.err
    assert "warning: the hub listens on 127.0.0.2" in done.err
    assert re.search(r"hub: ws://127\.0\.0\.2:\d+/", done.err), done.err
    sim = cli(["simulate", "--scenario", short_toml, "--preset", "paper", "--json"], tmp_path)
    assert re.search(rf"stopping distance\s+{sim.json()['stopping_distance_m']:.3f} m", done.out), done.out


def test_hub_binds_the_address_it_is_given():
    hub = subprocess.Popen([sys.executable, "-m", "tools.harness.hub", "--host", "127.0.0.2", "--port", "0"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([hub.stdout], [], [], 30)
        assert ready, "the hub printed nothing"
        port = int(re.fullmatch(r"PORT (\d+)\n", hub.stdout.readline()).group(1))
        assert _listeners(port) == ["127.0.0.2"]
    finally:
        hub.terminate()
        try:
            hub.wait(timeout=10)
        except subprocess.TimeoutExpired:
            hub.kill()
            hub.wait()


# --- the log's clock: simulated time in lockstep (tools/harness/logger.py SimClock) --------------

LOG_PERIOD = _CODEC.by_name["WHEEL_SPEEDS"].cycle_time / 1000.0  # s, the plant's period


@pytest.mark.parametrize("name", ["paper", "fixed", "float", "bang-bang"])  # .log, .asc, .blf
def test_lockstep_log_spans_the_simulated_stop(lockstep_runs, name):
    """Stamped in simulated time: the log lasts the stop (the plant's last period, one period
    before its stop sample), whatever the wall clock took; each period starts one period
    after the one before."""
    run, _, log = lockstep_runs[name, "run"]
    assert run.rc == 0, run.err
    frames = _frames(log)
    stamps = [m.timestamp for m in frames]
    assert stamps == sorted(stamps)
    span = stamps[-1] - stamps[0]
    assert span == pytest.approx(run.json()["stopping_time_s"], abs=2 * LOG_PERIOD)
    assert _period_starts_off_grid(frames) < 2.5e-6  # s: candump and ASC round each stamp to 1 us


def _period_starts_off_grid(frames: list[can.Message]) -> float:
    """The largest distance (s) of a REFERENCE_SLIP interval (the plant's first frame of a
    period) from the plant's period."""
    t = [m.timestamp for m in frames if m.arbitration_id == ID["REFERENCE_SLIP"]]
    return max(abs(b - a - LOG_PERIOD) for a, b in zip(t, t[1:]))


def test_inspect_reads_the_sim_time_log(lockstep_runs):
    """`abs-sim inspect` on the sim-time log gives the run's KPIs (the tolerances of
    tests/test_inspect.py) and the DBC's 5 ms period on the log's own clock."""
    from tools.analysis.inspection import inspect_log

    run, _, log = lockstep_runs["paper", "run"]
    kpi = run.json()
    report = inspect_log(log, preset="paper").report
    assert report["stopping_distance_m"] == pytest.approx(kpi["stopping_distance_m"], rel=0.01)
    assert report["stopping_time_s"] == pytest.approx(kpi["stopping_time_s"], abs=0.006)
    assert report["warnings"] == []
    ws = next(m for m in report["messages"] if m["name"] == "WHEEL_SPEEDS")
    # issue 12: paper now stops in an odd period, whose frames lack PLANT_TRUTH_A/B (2 x 270 us
    # of wire time) ahead of WHEEL_SPEEDS: the mean over ~1534 frames is 0.54 ms / 1533 short
    assert ws["period_ms"]["mean"] == pytest.approx(1e3 * LOG_PERIOD, rel=1e-4)
    assert ws["rate_hz"] == pytest.approx(1.0 / LOG_PERIOD, rel=1e-4)


def test_log_time_wall_stamps_by_the_wall_clock_same_frames(lockstep_runs, launcher_tmp, short_toml):
    """log_time "wall": the stamps lie within the run's wall-clock interval, at the pace of
    the processes (lockstep runs faster than the 5 ms period, not on its grid); the frames
    and their order are those of the sim-time log of the same run."""
    log = launcher_tmp / "wall.log"
    before = time.time()
    result = run_system(SystemConfig(scenario=short_toml, preset="paper", log=str(log), log_time="wall"))
    after = time.time()
    assert result["exit_status"]["logger"] == 0
    wall = _frames(log)
    assert before <= wall[0].timestamp <= wall[-1].timestamp <= after
    assert _period_starts_off_grid(wall) > 1e-4
    _, _, sim_log = lockstep_runs["fixed", "run"]
    sim = _frames(sim_log)
    # each run has its own SecOC key: the frames agree up to the MACs (bytes 12.. of FD frames)
    assert [(m.arbitration_id, bytes(m.data)[:12]) for m in wall] == \
           [(m.arbitration_id, bytes(m.data)[:12]) for m in sim]


def test_an_import_error_from_a_ctrl_c_is_an_interrupt(monkeypatch, capsys, request):
    """numpy turns a Ctrl-C inside its own import into an ImportError (seen under load),
    with or without the KeyboardInterrupt in its chain: the entry point still answers one
    line and 130; any other ImportError is raised."""
    import builtins

    from tools import entry

    original = signal.getsignal(signal.SIGINT)  # entry.main() installs its Ctrl-C handler
    request.addfinalizer(lambda: signal.signal(signal.SIGINT, original))

    real = builtins.__import__

    def interrupted_import(name, *args, **kwargs):
        if name == "tools.cli":
            try:
                raise KeyboardInterrupt
            except KeyboardInterrupt as exc:
                raise ImportError("numpy: the C extensions failed to import") from exc
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", interrupted_import)
    assert entry.main() == 130
    assert capsys.readouterr().err.strip() == "abs-sim: interrupted"

    def broken_import(name, *args, **kwargs):
        if name == "tools.cli":
            raise ImportError("a real missing module")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", broken_import)
    with pytest.raises(ImportError, match="a real missing module"):
        entry.main()

    def swallowed_import(name, *args, **kwargs):
        """The C import swallowed the KeyboardInterrupt: only the handler saw the SIGINT."""
        if name == "tools.cli":
            try:
                signal.getsignal(signal.SIGINT)(signal.SIGINT, None)
            except KeyboardInterrupt:
                pass
            raise ImportError('PyCapsule_Import could not import module "datetime"')
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", swallowed_import)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # as in a fresh interpreter
    assert entry.main() == 130
    assert capsys.readouterr().err.strip() == "abs-sim: interrupted"
