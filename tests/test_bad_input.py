"""Bad input from a user: one clear line on stderr, exit status 2, never a traceback.

One table of cases (the command line, the files it names, what the line must say);
each case runs the real command in a subprocess.
"""
from __future__ import annotations

import subprocess
import os
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _deep_arrays(path: Path) -> None:
    path.write_text('name = "x"\nv0 = 1\nsegment = ' + "[" * 5000 + "]" * 5000 + "\n")


def _deep_tables(path: Path) -> None:
    path.write_text('name = "x"\nv0 = 1\nsegment = ' + "{a=" * 3000 + "1" + "}" * 3000 + "\n")


CASES = [
    # (id, argv with {tmp} for the test's folder, a file to make first, text the line must hold)
    ("fault-5000-digits", ["simulate", "--fault", "fuzz:" + "9" * 5000], None, "fuzz needs N"),
    ("fault-full-width-digits", ["simulate", "--fault", "drop:\uff10.\uff15"], None,
     "must be a number"),
    ("fault-kill-full-width", ["run", "--fault", "kill:ecu@\uff11"], None, "must be a number"),
    ("follow-no-n", ["simulate", "--fault", "follow:VALVE_CMD"], None, "follow needs MSG:N"),
    ("follow-n-zero", ["simulate", "--fault", "follow:VALVE_CMD:0"], None, "follow needs MSG:N"),
    ("follow-5000-digits", ["simulate", "--fault", "follow:VALVE_CMD:" + "9" * 5000], None,
     "follow needs MSG:N"),
    ("follow-unknown-message", ["simulate", "--fault", "follow:NOPE:2"], None, "follow needs MSG:N"),
    ("replay-unknown-message", ["run", "--fault", "replay:NOPE"], None, "replay needs MSG[:START]"),
    ("replay-start-nan", ["simulate", "--fault", "replay:VALVE_CMD:nan"], None, "START must be"),
    ("replay-start-negative", ["simulate", "--fault", "replay:VALVE_CMD:-1"], None, "START must be"),
    ("replay-too-many", ["simulate", "--fault", "replay:VALVE_CMD:1:2"], None, "replay needs MSG[:START]"),
    ("run-reply-timeout-zero", ["run", "--reply-timeout", "0"], None,
     "--reply-timeout: must be a finite number > 0"),
    ("plant-reply-timeout-nan", ["@plant", "--reply-timeout", "nan"], None,
     "--reply-timeout: must be a number > 0"),
    ("run-interface-virtual", ["run", "--interface", "virtual"], None, "private to each process"),
    ("run-timeout-nan", ["run", "--timeout", "nan"], None, "--timeout: must be a number > 0"),
    ("run-timeout-zero", ["run", "--timeout", "0"], None, "--timeout: must be a finite number > 0"),
    ("run-bitrate-negative", ["run", "--bitrate", "-5"], None, "--bitrate: must be a whole number"),
    ("timing-bitrate-full-width", ["timing", "--bitrate", "\uff15\uff10\uff10\uff10\uff10\uff10"], None,
     "--bitrate: must be a whole number"),
    ("bench-bus-bogus-scenario", ["bench-bus", "--scenario", "bogus"], None,
     "unknown built-in scenario"),
    ("plot-is-a-file", ["simulate", "--plot", "{tmp}/afile"], ("afile", lambda p: p.write_text("x")),
     "exists and is not a folder"),
    ("plot-cannot-be-made", ["simulate", "--plot", "/proc/no/such/folder"], None,
     "cannot make the folder"),
    ("kill-twice", ["run", "--fault", "kill:ecu@1", "--fault", "kill:ecu@2"], None,
     "ecu is killed twice"),
    ("bad-choice", ["simulate", "--controller", "pid"], None, "invalid choice: 'pid'"),
    ("ecu-period-nan", ["@ecu", "--period", "nan"], None, "--period: must be a number > 0"),
    ("plant-period-zero", ["@plant", "--period", "0"], None, "--period: must be a finite number > 0"),
    ("plant-bitrate", ["@plant", "--bitrate", "x"], None, "--bitrate: must be a whole number"),
    ("log-is-a-fifo", ["run", "--log", "{tmp}/fifo.log"], ("fifo.log", lambda p: os.mkfifo(p)),
     "a FIFO, socket or folder, not a file"),
    ("log-is-a-folder", ["run", "--log", "{tmp}/dir.log"], ("dir.log", lambda p: p.mkdir()),
     "a FIFO, socket or folder, not a file"),
    ("log-folder-missing", ["run", "--log", "{tmp}/no/such/run.log"], None,
     "does not exist"),
    ("toml-deep-arrays", ["simulate", "--scenario", "{tmp}/deep.toml"], ("deep.toml", _deep_arrays),
     "nested too deeply"),
    ("toml-deep-tables", ["simulate", "--scenario", "{tmp}/deep.toml"], ("deep.toml", _deep_tables),
     "nested too deeply"),
]


@pytest.mark.parametrize("argv, make, needle", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input_is_one_line_and_exit_2(tmp_path, argv, make, needle):
    if make is not None:
        name, writer = make
        writer(tmp_path / name)
    args = [a.replace("{tmp}", str(tmp_path)) for a in argv]
    module = args.pop(0)[1:] if args[0].startswith("@") else "tools.cli"  # @ecu: python -m ecu
    proc = subprocess.run([sys.executable, "-m", module, *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0] and len(lines[0]) < 300, proc.stderr
