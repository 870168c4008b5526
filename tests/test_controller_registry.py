"""The controller registry (ecu/registry.py), `abs-sim controllers` and bad plug-ins.

Plug-ins are faked by entry points of the group (importlib.metadata.EntryPoint,
as an installed package's entry_points.txt gives them): one whose module does
not import, one that is not a ControllerSpec, one that declares another name,
one that takes a built-in's name. Each gives one clear line (a warning in the
list, the error of a command that asks for it), never a traceback.
"""
from __future__ import annotations

import json
import sys
from importlib.metadata import EntryPoint
from pathlib import Path

import pytest

from ecu import __main__ as ecu_main
from ecu import registry
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.contract import ENTRY_POINT_GROUP, ControllerSpec
from ecu.node import EcuNode
from plant.bounds import NAMES as BOUND_NAMES, make_bound
from tools.cli import main
from tools.harness.closedloop import controller_names, ecu_controllers

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pid-slip"
if str(EXAMPLE) not in sys.path:
    sys.path.insert(0, str(EXAMPLE))

FAKES = (EntryPoint("broken", "no_such_module_for_this_test:SPEC", ENTRY_POINT_GROUP),
         EntryPoint("not-a-spec", "os:sep", ENTRY_POINT_GROUP),
         EntryPoint("misnamed", "pid_slip:SPEC", ENTRY_POINT_GROUP),
         EntryPoint("threshold", "pid_slip:SPEC", ENTRY_POINT_GROUP),
         EntryPoint("odafnc", "pid_slip:SPEC", ENTRY_POINT_GROUP))


@pytest.fixture
def fake_plugins(monkeypatch):
    """The entry-point group holds FAKES only (and nothing is cached from before)."""
    monkeypatch.setattr(registry, "entry_points",
                        lambda group: [ep for ep in FAKES if ep.group == group])
    monkeypatch.setattr(registry, "_loaded", {})


def test_the_builtins_are_registered_in_order():
    assert registry.names()[:5] == ("fixed", "float", "bang-bang", "no-abs", "threshold")
    assert ecu_controllers()[:4] == ("odafnc", "bang-bang", "no-abs", "threshold")
    assert controller_names()[-3:] == BOUND_NAMES == ("ideal", "ideal-actuator", "oracle")
    assert registry.variants("odafnc") == ("fixed", "float")
    assert registry.resolve("odafnc", "float") == "float"
    assert registry.resolve("threshold", "float") == "threshold"  # --ecu only picks the ODAFNC's


def test_an_unknown_variant_is_one_line():
    with pytest.raises(registry.RegistryError, match=r"^--ecu must be one of fixed, float, got 'x'$"):
        registry.resolve("odafnc", "x")


def test_every_node_kind_is_built_from_the_registry():
    for name in registry.names():
        node = EcuNode(name, DEFAULT_CALIBRATION)
        assert node.spec is registry.spec(name)


def test_an_unknown_name_is_one_line():
    with pytest.raises(registry.RegistryError, match="unknown ECU controller 'nope'"):
        registry.spec("nope")


def test_bad_plugins_each_give_one_line(fake_plugins):
    with pytest.raises(registry.RegistryError) as broken:
        registry.spec("broken")
    assert str(broken.value) == ("controller plug-in 'broken' (no_such_module_for_this_test:SPEC): "
                                 "cannot be loaded: ModuleNotFoundError: No module named "
                                 "'no_such_module_for_this_test'")
    with pytest.raises(registry.RegistryError, match=r"'not-a-spec' \(os:sep\): is a str, not an "
                                                     r"ecu.contract.ControllerSpec"):
        registry.spec("not-a-spec")
    with pytest.raises(registry.RegistryError, match="declares the name 'pid-slip'"):
        registry.spec("misnamed")
    # a plug-in cannot replace a built-in
    assert registry.spec("threshold") is registry.BUILTINS[4]
    good, bad = registry.specs()
    assert [s.name for s in good] == [s.name for s in registry.BUILTINS]
    assert len(bad) == 5 and all("\n" not in line for line in bad)
    assert any("'threshold'" in line and "built-in" in line for line in bad)
    assert any("'odafnc'" in line and "built-in" in line for line in bad)
    assert registry.names() == tuple(s.name for s in registry.BUILTINS) + (
        "broken", "misnamed", "not-a-spec")


def test_abs_sim_controllers_lists_every_controller(capsys):
    assert main(["controllers"]) == 0
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert len(lines) == len(registry.specs()[0]) + len(BOUND_NAMES)
    assert lines[0].split()[:4] == ["odafnc", "--ecu", "fixed", "abs"]
    for name in ("bang-bang", "no-abs", "threshold", "ideal", "ideal-actuator", "oracle"):
        line = next(x for x in lines if x.split()[0] == name)
        assert line.split()[1] in ("abs", "baseline", "bound") and len(line.split()) > 2
    assert out.err == ""
    assert main(["controllers", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["name"] for r in rows][:3] == ["odafnc", "odafnc", "bang-bang"]
    fixed = rows[0]
    assert fixed["ecu"] == "fixed" and fixed["allocation_free"] and fixed["onboard_reference"]
    assert next(r for r in rows if r["name"] == "ideal")["kind"] == "bound"


def test_abs_sim_controllers_warns_of_bad_plugins(fake_plugins, capsys):
    assert main(["controllers"]) == 1
    out = capsys.readouterr()
    warnings = out.err.splitlines()
    assert len(warnings) == 5 and all(w.startswith("abs-sim: warning: controller plug-in ") for w in warnings)
    assert "Traceback" not in out.err
    assert "threshold" in out.out  # the list itself is still there


def test_a_command_asking_for_a_bad_plugin_is_one_line(fake_plugins, capsys):
    assert main(["simulate", "--controller", "broken"]) == 2
    err = capsys.readouterr().err
    assert err.splitlines() == ["abs-sim: error: controller plug-in 'broken' "
                                "(no_such_module_for_this_test:SPEC): cannot be loaded: "
                                "ModuleNotFoundError: No module named 'no_such_module_for_this_test'"]
    assert main(["r13h", "--controller", "not-a-spec", "--only", "energy"]) == 2
    assert "is a str, not an ecu.contract.ControllerSpec" in capsys.readouterr().err


def test_the_ecu_process_refuses_a_bad_plugin_in_one_line(fake_plugins, capsys):
    assert ecu_main.main(["--ecu", "broken", "--no-secoc", "--interface", "virtual"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "SecOC off" not in line]
    assert len(err) == 1 and err[0].startswith("ecu: controller plug-in 'broken' ")


def test_register_checks_the_contract():
    with pytest.raises(registry.RegistryError, match="the name of a built-in"):
        registry.register(ControllerSpec("fixed", "abs", "a copy", lambda cal, onboard: None))
    with pytest.raises(registry.RegistryError, match="kind 'pid' is not one of abs, baseline"):
        registry.register(ControllerSpec("x", "pid", "bad kind", lambda cal, onboard: None))
    with pytest.raises(registry.RegistryError, match="not an ecu.contract.ControllerSpec"):
        registry.register("pid-slip")


def test_a_registered_controller_runs_in_simulate(capsys):
    import pid_slip

    registry.register(pid_slip.SPEC)
    try:
        assert "pid-slip" in controller_names()
        assert main(["simulate", "--controller", "pid-slip", "--scenario", "wet-to-dry-60", "--preset", "paper",
                     "--json"]) == 0
        k = json.loads(capsys.readouterr().out)
        assert k["controller"] == "pid-slip" and k["wheel_lock_s"] == 0.0
        # no onboard estimator declared: --reference onboard is refused in one line
        assert main(["simulate", "--controller", "pid-slip", "--reference", "onboard"]) == 2
        assert "--controller pid-slip cannot use it" in capsys.readouterr().err
    finally:
        registry.unregister("pid-slip")
    assert "pid-slip" not in controller_names()


def test_the_bounds_are_their_own_table():
    assert make_bound("ideal").tracking_from is None
    assert make_bound("ideal-actuator", 2.0).tracking_from == [None, None]
    with pytest.raises(ValueError, match="unknown bound 'x'"):
        make_bound("x")


#: A plug-in that takes a bound's name (loaded by its entry point below).
IDEAL_SPEC = ControllerSpec("ideal", "abs", "takes a bound's name", lambda cal, onboard: None)


def test_a_plugin_cannot_take_a_bounds_name(monkeypatch, capsys):
    ep = EntryPoint("ideal", f"{__name__}:IDEAL_SPEC", ENTRY_POINT_GROUP)
    monkeypatch.setattr(registry, "entry_points", lambda group: [ep])
    monkeypatch.setattr(registry, "_loaded", {})
    assert controller_names().count("ideal") == 1 and "ideal" not in ecu_controllers()
    assert main(["controllers"]) == 1
    assert "controller plug-in 'ideal': the name of a bound; ignored" in capsys.readouterr().err
