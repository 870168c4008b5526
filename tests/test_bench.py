"""tools/studies/bench.py: what `abs-sim bench` times (no speed is asserted here)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_realtime_run_times_no_import():
    """realtime_factor.in_process excludes imports: in a fresh process (as `abs-sim bench`
    runs it), nothing of the project is imported inside the timed `simulate` run
    (tools/studies/bench.py RUN_IMPORTS lists what tools.harness.closedloop.run imports on first use)."""
    out = subprocess.run([sys.executable, "-m", "tools.studies.bench", "--realtime", "paper"], cwd=ROOT,
                         capture_output=True, text=True, check=True, timeout=300).stdout
    r = json.loads(out.strip().splitlines()[-1])
    assert r["imported_in_run"] == []
    assert r["sim_s"] > 5.0 and r["wall_s"] > 0.0 and r["factor"] == r["sim_s"] / r["wall_s"]


def test_bench_bus_identifiers_are_no_frame_of_the_dbc_and_not_diagnostic():
    from dbc.codec import Codec
    from tools.studies.bench_bus import PING, PONG

    ids = {m.frame_id for m in Codec().db.messages}
    for fid in (PING, PONG):
        assert fid not in ids and not 0x700 <= fid <= 0x7FF, hex(fid)
