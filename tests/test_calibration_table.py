"""The calibration tables (ecu/calibration/): one row per value, read by every user.

Checked: every field of every table is a row with unit, description and source,
its default inside its range; `--ecu-set`'s table is the ODAFNC table's rows;
derive() runs once for the settings' validation and the ECU built from the
same calibration, and its shared arrays cannot be written; the float twin
and the firmware start from the same nominal rule table; the calibration
imports neither the float twin nor the firmware, and the float twin never
imports the firmware; the Markdown rendering lists every row.
"""
from __future__ import annotations

import ast
import json
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np
import pytest

from ecu.calibration import DEFAULT_CALIBRATION, DEFAULT_PEAK_SLIP, TABLES, table
from ecu.calibration.table import Param, param, rows
from ecu.firmware.calibration_q import (BAR, THETA_Q, FixedCalibration, FixedRefSpeedCalibration,
                                     PeakCalibration, derive, derive_peak, formats)
from ecu.floatref.controller import FloatOdafnc
from ecu.floatref.fuzzy_basis import FuzzyBasis
from ecu.floatref.peak_slip import PeakSlip
from ecu.node import make_controller
from ecu.settings import FIXED, SETTINGS, apply_settings, describe
from tools import cli
from tools.analysis.params_report import calibration_markdown

ECU = Path(__file__).resolve().parent.parent / "ecu"


@pytest.mark.parametrize("key", list(TABLES))
def test_every_field_is_a_row_with_unit_source_and_a_default_in_range(key):
    cal, what = TABLES[key]
    assert what
    got = table(cal)
    assert [p.name for p in got] == [f.name for f in fields(cal)]
    for p in got:
        assert p.unit and p.description and p.source, p.name
        assert p.default == getattr(cal, p.name)
        if isinstance(p.default, (int, float)) and not isinstance(p.default, bool):
            assert p.contains(p.default), f"{key}.{p.name} = {p.default} outside its range"
        if p.low is not None and p.high is not None:
            assert p.low <= p.high, p.name


def test_a_field_without_a_row_is_refused():
    @dataclass(frozen=True)
    class Half:
        a: float = param(1.0, "m", "a", "a reason")
        b: float = 2.0

    with pytest.raises(TypeError, match="b of .* not declared with param"):
        table(Half)


def test_contains_honours_open_and_closed_ends():
    p = Param("m", "d", "s", low=0.0, high=1.0, low_open=True)
    assert not p.contains(0.0) and p.contains(1e-12) and p.contains(1.0) and not p.contains(1.1)
    assert Param("m", "d", "s", low=0.0).contains(0.0)


def test_the_settings_are_the_odafnc_rows():
    odafnc = rows(DEFAULT_CALIBRATION)
    assert set(SETTINGS) | set(FIXED) == set(odafnc)
    for name, s in SETTINGS.items():
        assert s == odafnc[name]
    assert FIXED == {n: p.fixed for n, p in odafnc.items() if p.fixed}
    # a value's range in the table is the range --ecu-set enforces
    with pytest.raises(ValueError, match="sets_per_input must be at most 15"):
        apply_settings(DEFAULT_CALIBRATION, ["sets_per_input=16"])
    assert apply_settings(DEFAULT_CALIBRATION, ["sets_per_input=15"]).sets_per_input == 15


def test_params_json_carries_each_rows_source(capsys):
    assert cli.main(["params", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["ecu_settings"]
    assert {n: e["source"] for n, e in listed.items()} == {n: s.source for n, s in SETTINGS.items()}
    assert listed == describe(DEFAULT_CALIBRATION)


def test_derive_runs_once_for_the_settings_and_the_ecu():
    derive.cache_clear()
    cal = apply_settings(DEFAULT_CALIBRATION, ["gamma=2e11", "theta0_scale=0.5"])
    assert derive.cache_info().misses == 1
    ecu = make_controller("fixed", cal)
    assert derive.cache_info().misses == 1 and derive.cache_info().hits >= 1
    assert ecu.fw.fc is derive(cal)
    other = replace(cal, gamma=3e11)  # another calibration: derived anew, not the shared record
    assert derive(other) is not derive(cal) and derive(other).adapt_gain != derive(cal).adapt_gain


def test_shared_derived_arrays_are_read_only():
    fc = derive(DEFAULT_CALIBRATION)
    for name in ("theta0", "table_q15", "centres_1", "centres_2"):
        with pytest.raises(ValueError):
            getattr(fc, name)[0] = 0


@pytest.mark.parametrize("change", [{}, {"sets_per_input": 7, "theta0_scale": 0.3},
                                    {"g_nom_speed": 13.0, "e2_span": 2.5, "omega_c": 33.0}])
def test_float_and_firmware_start_from_the_one_nominal_table(change):
    cal = replace(DEFAULT_CALIBRATION, **change)
    fl, fc = FloatOdafnc(cal), derive(cal)
    table_f = cal.nominal_table()
    np.testing.assert_array_equal(fl.theta0, cal.theta0_scale * table_f)
    np.testing.assert_array_equal(fc.theta0, np.round(fl.theta0 / BAR * THETA_Q).astype(np.int64))
    assert fl.m0 == cal.m0_factor * float(np.linalg.norm(table_f))
    basis = FuzzyBasis(cal.sets_per_input, cal.e1_span, cal.e2_span)
    np.testing.assert_array_equal(basis.rule_centres, cal.rule_centres())


def test_a_peak_slip_table_reaches_the_float_twin_and_the_firmware():
    pc = replace(DEFAULT_PEAK_SLIP, dither_half=10, s_start=0.15)
    fixed = derive_peak(DEFAULT_CALIBRATION, pc)
    assert (fixed.dither_half, fixed.s_start_q15) == (10, round(0.15 * 32768))
    est = PeakSlip(DEFAULT_CALIBRATION, pc=pc)
    assert est.s_hat == [0.15, 0.15] and est.sign(0, 10) == -1.0
    assert PeakSlip(DEFAULT_CALIBRATION).sign(0, 10) == 1.0  # the default's half period is 20


def _imports(path: Path) -> set[str]:
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.module:
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return out


@pytest.mark.parametrize("package, banned", [("calibration", ("ecu.floatref", "ecu.firmware")),
                                             ("floatref", ("ecu.firmware",))])
def test_dependency_direction(package, banned):
    files = sorted((ECU / package).glob("*.py"))
    assert files
    for path in files:
        bad = [m for m in _imports(path) if m.startswith(banned)]
        assert bad == [], f"ecu/{package}/{path.name} imports {bad}"


def test_the_firmware_takes_only_the_observer_discretisation_from_the_float_twin():
    """The integers are rounded from the exact discretisation of (24); nothing else of the
    float twin, its calibration included, is read by the firmware."""
    found = {m for path in sorted((ECU / "firmware").glob("*.py")) for m in _imports(path)
             if m.startswith("ecu.floatref")}
    assert found == {"ecu.floatref.observer"}


def test_calibration_markdown_lists_every_row():
    md = calibration_markdown()
    for key, (cal, what) in TABLES.items():
        assert f"### {key}: {what}" in md
        for p in table(cal):
            assert f"| {p.name}" in md, p.name
    assert md.count("| name | unit | default | range | source |") == len(TABLES)
    assert "| gamma | (Pa/s)/(slip s)/s | 1e+11 | >= 0, <= 1e+18 | (36): " in md
    assert "| odd_ratio | 1 | derived | >= 0, <= 1e+06 |" in md
    assert "| period (fixed) | s | 0.005 | - |" in md
    assert "| speed_scheduling | bool | true | - |" in md
    assert "| prior | (1, 1 (slip)) | ((0.19, 0.06), (0.8, 0.13), (1.17, 0.17)) | - |" in md


def test_calibration_markdown_escapes_a_pipe_and_takes_other_tables():
    @dataclass(frozen=True)
    class Tiny:
        k: int = param(3, "1", "k", "a | b", low=1)

    md = calibration_markdown({"tiny": (Tiny(), "a test table")})
    assert md.splitlines() == ["### tiny: a test table", "", "| name | unit | default | range | source |",
                               "|---|---|---|---|---|", "| k | 1 | 3 | >= 1 | a \\| b |"]


def test_params_calibration_prints_the_tables(capsys):
    assert cli.main(["params", "--calibration"]) == 0
    assert capsys.readouterr().out == calibration_markdown() + "\n"


DERIVED = (FixedCalibration, PeakCalibration, FixedRefSpeedCalibration)


@pytest.mark.parametrize("record", DERIVED, ids=[r.__name__ for r in DERIVED])
def test_every_firmware_integer_names_its_format_and_its_rows(record):
    """What an A2L entry of a firmware integer needs: its format and the rows it comes from."""
    got = formats(record)
    assert list(got) == [f.name for f in fields(record)]
    for name, (fmt, sources) in got.items():
        assert fmt, name
        for src in sources:
            key, _, row = src.partition(".")
            assert row in rows(TABLES[key][0]), f"{record.__name__}.{name}: {src}"


@pytest.mark.parametrize("key", ["odafnc", "refspeed", "peak_slip"])
def test_every_row_of_a_firmware_table_reaches_an_integer(key):
    """A row no firmware integer is derived from would be a value the firmware ignores."""
    used = {src for record in DERIVED for _, sources in formats(record).values() for src in sources}
    assert [p.name for p in table(TABLES[key][0]) if f"{key}.{p.name}" not in used] == []
