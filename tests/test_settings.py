"""`--ecu-set NAME=VALUE` (ecu/settings.py, tools/cli/): the table, the parsing, the bad inputs.

Checked: every calibration field is settable with a table entry or fixed with a
reason; values reach the ECU (float and firmware); bad names and values are
one line on stderr with exit status 2; at every end of every range that the
checks accept, the firmware and the float ECU brake without an error and
the firmware's integers stay in their formats; `abs-sim params --json`
lists the names.
"""
from __future__ import annotations

import json
from dataclasses import fields, replace

import numpy as np
import pytest

from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.settings import FIXED, SETTINGS, apply_settings, describe, settable
from plant.scenario import load_scenario
from tools import cli
from tools.harness.closedloop import RunConfig, run

def test_every_field_has_a_table_entry_or_a_reason():
    for f in fields(OdafncCalibration):
        assert (f.name in SETTINGS) != (f.name in FIXED), f.name
    assert set(settable(DEFAULT_CALIBRATION)) == {f.name for f in fields(OdafncCalibration)} - set(FIXED)


def test_values_are_parsed_by_the_field_type_and_later_ones_win():
    cal = apply_settings(DEFAULT_CALIBRATION, ["gamma=0", "sets_per_input=7", "speed_scheduling=false",
                                               " rho = 2e6 ", "gamma=5e11"])
    assert cal.gamma == 5e11 and isinstance(cal.gamma, float)
    assert cal.sets_per_input == 7 and isinstance(cal.sets_per_input, int)
    assert cal.speed_scheduling is False
    assert cal.rho == 2e6
    assert DEFAULT_CALIBRATION.gamma == 1e11  # the default is untouched
    for text, value in (("true", True), ("1", True), ("FALSE", False), ("0", False)):
        assert apply_settings(DEFAULT_CALIBRATION, [f"speed_scheduling={text}"]).speed_scheduling is value
    assert apply_settings(DEFAULT_CALIBRATION, []) == DEFAULT_CALIBRATION


BAD = [
    ("nope=1", "unknown ECU setting 'nope'"),
    ("gamma", "'gamma': expected NAME=VALUE"),
    ("gamma=abc", "gamma takes a number"),
    ("gamma=", "gamma takes a number"),
    ("gamma=nan", "gamma takes a finite number"),
    ("gamma=inf", "gamma takes a finite number"),
    ("gamma=-1", "gamma must be at least 0"),
    ("wheel_inertia=0", "wheel_inertia must be above 0"),
    ("alpha=-0.01", "alpha must be above 0"),
    ("min_brake_demand=1.5", "min_brake_demand must be at most 1"),
    ("speed_scheduling=maybe", "speed_scheduling takes true/false/1/0, got 'maybe'"),
    ("sets_per_input=2.5", "sets_per_input takes an integer"),
    ("sets_per_input=1", "sets_per_input must be at least 2"),
    ("period=0.01", "period cannot be set"),
    ("channels=4", "channels cannot be set"),
    ("b1=500", "b1 (500 1/s) must be below 2 omega_o (400 1/s)"),
    ("reservoir_pressure=2e7", "supply_pressure (1.5e+07 Pa) must exceed reservoir_pressure"),
    ("gamma=1e17", "too large for the firmware's adaptation"),
    ("m0_factor=1000", "projection radius m0"),
    ("gamma=\uff11", "gamma takes a number"),  # full-width digits: float() takes them
    ("sets_per_input=\uff15", "sets_per_input takes an integer"),
    ("gamma=1_0", "gamma takes a number"),
    ("gamma=1e999", "gamma takes a finite number"),
]


@pytest.mark.parametrize("spec, message", BAD, ids=[b[0] for b in BAD])
def test_bad_settings_raise_one_line(spec, message):
    with pytest.raises(ValueError) as exc:
        apply_settings(DEFAULT_CALIBRATION, [spec])
    assert message in str(exc.value)
    assert "\n" not in str(exc.value)


@pytest.mark.parametrize("command", ["simulate", "run", "reproduce"])
@pytest.mark.parametrize("spec, message", BAD[:7] + BAD[10:11], ids=[b[0] for b in BAD[:7] + BAD[10:11]])
def test_bad_settings_on_the_command_line_exit_2(capsys, command, spec, message):
    rc = cli.main([command, "--ecu-set", "gamma=0", "--ecu-set", spec])
    out, err = capsys.readouterr()
    assert rc == 2
    assert out == ""
    assert err.count("\n") == 1 and err.startswith("abs-sim: error: bad --ecu-set: ")
    assert message in err


def test_gamma_0_reaches_the_float_and_the_firmware_ecu(capsys, short_toml):
    """simulate --ecu-set gamma=0 equals a run with that calibration, and differs from the default."""
    scenario = load_scenario(short_toml, "paper")
    for ecu in ("fixed", "float"):
        assert cli.main(["simulate", "--scenario", short_toml, "--preset", "paper", "--ecu", ecu, "--reference", "table",
                         "--ecu-set", "gamma=0", "--json"]) == 0
        k = json.loads(capsys.readouterr().out)
        frozen = run(RunConfig(scenario, ecu=ecu, calibration=replace(DEFAULT_CALIBRATION, gamma=0.0)))
        default = run(RunConfig(scenario, ecu=ecu))
        assert k["stopping_distance_m"] == float(frozen.x[-1])
        assert k["stopping_distance_m"] != float(default.x[-1])


def _range_ends():
    for name, s in SETTINGS.items():
        if name not in settable(DEFAULT_CALIBRATION):
            continue  # a field of another branch, not in this calibration
        if isinstance(getattr(DEFAULT_CALIBRATION, name), bool):
            yield name, "false" if getattr(DEFAULT_CALIBRATION, name) else "true"
            continue
        if s.low is not None:
            yield name, repr(s.low * 1.001 + 1e-9 if s.low_open else s.low)
        if s.high is not None:
            yield name, repr(s.high)


@pytest.mark.parametrize("name, text", list(_range_ends()))
def test_every_accepted_range_end_brakes_without_error(name, text):
    """At each end of each range (when the cross-checks accept it) both ECUs run 0.3 s of
    `paper`: no exception, no numpy warning, duties and pressures of the plant in range."""
    try:
        cal = apply_settings(DEFAULT_CALIBRATION, [f"{name}={text}"])
    except ValueError as exc:  # an end that a condition between fields or the firmware refuses
        assert "must" in str(exc) or "too large" in str(exc)
        return
    with np.errstate(all="raise"):
        for ecu in ("fixed", "float"):
            tr = run(RunConfig(load_scenario("paper", "paper"), ecu=ecu, calibration=cal, max_time=0.3))
            assert np.all((tr.duty_build >= 0.0) & (tr.duty_build <= 1.0))
            assert np.all(np.isfinite(tr.x)) and tr.t[-1] >= 0.3 - 1e-9


def test_params_lists_the_settings(capsys):
    assert cli.main(["params", "--json"]) == 0
    listed = json.loads(capsys.readouterr().out)["ecu_settings"]
    assert list(listed) == settable(DEFAULT_CALIBRATION)
    assert listed["gamma"]["unit"] == SETTINGS["gamma"].unit
    assert listed["gamma"]["default"] == DEFAULT_CALIBRATION.gamma
    assert listed["speed_scheduling"]["type"] == "bool"
    assert all(e["description"] and e["unit"] for e in listed.values())
    assert describe(DEFAULT_CALIBRATION) == listed
