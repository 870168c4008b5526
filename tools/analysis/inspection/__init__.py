"""`abs-sim inspect`: a CAN log of `abs-sim run` analysed on its own (no plant trace needed).

In four steps, one module each: `reading` (python-can's LogReader, damage as one
line), `replay` (every frame through dbc/rx.py's RxValidator, per-message
statistics, the ECU's modes), `periods` (the per-period arrays and the simulated
time axis) with `kpis` (tools.analysis.kpi on those arrays, the scenario, controller and
reference the log shows), and `report` (text tables, CSV, figures); `analysis`
composes them.

Per message (by DBC name, unknown identifiers by id): count, rate and the
period statistics of the log timestamps; for the E2E-protected messages the
receiver's verdicts (CRC, REPEATED, WRONGSEQUENCE, OKSOMELOST, a second sender
by the counter window); timeouts are gaps longer than rx.TIMEOUT_PERIODS cycle
times, on the log timestamps and on the simulated time axis.
"""
from __future__ import annotations

from dbc.codec import load
from tools.analysis.inspection.analysis import Inspection, analyse
from tools.analysis.inspection.reading import SUFFIXES, Frame, LogData, LogError, read_log
from tools.analysis.inspection.report import text, trace, write_csv, write_plots
from tools.analysis.timing import load_database

__all__ = ["Inspection", "LogError", "LogData", "Frame", "SUFFIXES", "analyse", "inspect_log",
           "read_log", "text", "trace", "write_csv", "write_plots"]


def inspect_log(path, dbc_path=None, key: bytes | None = None,
                preset: str | None = None) -> Inspection:
    """Read and analyse a log (LogError if it is unreadable, ValueError for a bad DBC) of a
    run on `preset`'s car (None: a matched built-in's own, else the default); with the run's
    SecOC key the control frames are verified as well."""
    if dbc_path is None:
        db = load()
    else:
        db = load_database(dbc_path)
    return analyse(read_log(path), db, key, preset)
