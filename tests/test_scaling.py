"""The DBC is the only source of scaling, Q formats are defined once (issue 11).

* dbc/signals.py converts as cantools does, clamps to the DBC range, and its
  integer Q -> raw converters equal the float formulas the node used before;
* the firmware's own formats (ecu/firmware/qformat.py) are the DBC's;
* no hand-typed DBC factor is left in ecu/node.py and plant/node.py, and no Q
  constant is defined outside qformat.py (syntax-tree checks with teeth);
* the float controllers have the firmware record's shape, FloatOdafnc a reset().
"""
from __future__ import annotations

import ast
from pathlib import Path
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc import scaling
from dbc.codec import load
from dbc.signals import SignalScale, message_signals, round_shift, signal
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.firmware import qformat
from ecu.firmware.calibration_q import derive
from ecu.firmware.output import EcuOutput

ROOT = Path(__file__).resolve().parents[1]
DB = load()
# the SecOC fields are bytes, not scaled values (dbc/secoc.py writes and reads them)
ALL = [(m.name, s.name) for m in DB.messages for s in m.signals if not s.name.startswith("SecOC")]


# -- dbc/signals.py ---------------------------------------------------------------------
@pytest.mark.parametrize("msg, sig", ALL, ids=[f"{m}.{s}" for m, s in ALL])
def test_conversion_is_cantools_and_clamps_to_the_dbc_range(msg, sig):
    s = DB.get_message_by_name(msg).get_signal_by_name(sig)
    g = SignalScale(s)
    lo = s.minimum if s.minimum is not None else -10.0
    hi = s.maximum if s.maximum is not None else 10.0
    for i in range(201):
        x = lo + (hi - lo) * i / 200
        assert g.to_raw(x) == s.conversion.numeric_scaled_to_raw(x)
        raw = g.to_raw(x)
        assert g.to_phys(raw) == s.conversion.raw_to_scaled(raw, decode_choices=False)
    span = hi - lo + 1.0
    assert g.to_raw(hi + span) == g.raw_max and g.to_raw(lo - span) == g.raw_min
    assert g.to_phys(g.raw_max) == pytest.approx(hi) and g.to_phys(g.raw_min) == pytest.approx(lo)
    assert (g.raw_min < 0) == s.is_signed and g.raw_max < (1 << s.length)


def test_si_conversion_uses_the_unit_of_the_dbc():
    p = signal("PLANT_TRUTH_A", "PressureFront")  # 0.01 bar
    assert p.unit == "bar" and p.to_raw_si(1.5e6) == 1500 and p.to_si(1500) == 1.5e6
    assert signal("ECU_CTRL_FRONT", "ThetaNorm").to_si(3) == 6e5  # 2 bar/s per LSB
    assert signal("ECU_REFSPEED", "VehicleSpeedEstimate").to_raw_si(27.78) == 2778


@given(st.integers(-(1 << 40), 1 << 40), st.integers(0, 20))
def test_round_shift_is_round_half_even_of_the_exact_quotient(x, k):
    assert round_shift(x, k) == round(x / (1 << k))


@given(st.one_of(st.integers(-(1 << 26), 1 << 26),
                 st.integers(-(1 << 17), 1 << 17).map(lambda n: n * 128)))  # many ties
def test_q_converters_equal_the_float_formulas_they_replace(x):
    """The node's old expressions on the firmware's Q8 / Q15 values, bit for bit."""
    u = signal("ECU_CTRL_FRONT", "U").from_q(qformat.Q8_SHIFT)
    theta = signal("ECU_CTRL_FRONT", "ThetaNorm").from_q(qformat.Q8_SHIFT)
    p_hat = signal("ECU_CTRL_FRONT", "PressureEstimate").from_q(qformat.Q8_SHIFT)
    slip = signal("ECU_DIAG", "SlipFront").from_q(qformat.Q15_SHIFT)
    assert u(x) == max(-32768, min(32767, round(x / 256)))
    if x >= 0:
        assert theta(x) == min(65535, round((x / 256) / 2))
    assert p_hat(x) == max(0, min(65535, round((x / 256) * 100)))
    assert slip(x) == max(-32768, min(32767, x))


def test_duty_fraction_is_exact_where_the_written_scale_is_not():
    d = signal("VALVE_CMD", "DutyBuildFront")
    assert [d.fraction(r) for r in range(256)] == [r / 255 for r in range(256)]
    assert d.fraction(255) == 1.0 and d.fraction(0) == 0.0
    # why fraction and not to_phys: raw * 0.00392156862745098 is one ulp off for some duties
    assert sum(d.fraction(r) != d.to_phys(r) for r in range(256)) > 0
    with pytest.raises(ValueError):
        signal("ECU_REFSPEED", "VehicleSpeedEstimate").fraction(1)


def _fake(scale: float) -> SignalScale:
    return SignalScale(SimpleNamespace(name="X", scale=scale, offset=0, unit="", length=16,
                                       is_signed=False, minimum=None, maximum=None))


def test_a_q_converter_needs_a_power_of_two_over_an_integer():
    assert _fake(0.25).from_q(8)(1024) == 16  # 1 / 2^2: a shift
    assert _fake(2.0).from_q(8)(1024) == 2  # 2^1 / 1
    with pytest.raises(ValueError):
        _fake(3 / 7).from_q(8)  # 3 is no power of two: not integer shifts


# -- the firmware's formats are the DBC's ------------------------------------------------
def test_firmware_formats_are_the_dbcs():
    for name in ("DutyBuildFront", "DutyDumpFront", "DutyBuildRear", "DutyDumpRear"):
        d = signal("VALVE_CMD", name)
        assert (d.raw_min, d.raw_max) == (0, qformat.DUTY_FULL)
        assert d.scale == pytest.approx(1 / qformat.DUTY_FULL, rel=1e-15)
    demand = signal("BRAKE_DEMAND", "BrakeDemand")
    assert demand.raw_max == 1 << qformat.BRAKE_DEMAND_SHIFT
    assert demand.scale == 2.0 ** -qformat.BRAKE_DEMAND_SHIFT
    for msg, name in (("REFERENCE_SLIP", "RefSlipFront"), ("ECU_DIAG", "SlipFront"),
                      ("ECU_CTRL_FRONT", "ObserverError"), ("PLANT_TRUTH_A", "SlipFront")):
        assert signal(msg, name).scale == 1 / qformat.Q15
    assert signal("REFERENCE_SLIP", "RefSlipFront").raw_max == qformat.Q15
    # slip (1) in the firmware, (w_raw R_q16) // (2 v_raw), needs equal speed LSBs
    assert scaling.WHEEL_SPEED_LSB == scaling.VEHICLE_SPEED_LSB


def test_dbc_scaling_is_read_from_the_dbc():
    assert scaling.WHEEL_SPEED_LSB == signal("WHEEL_SPEEDS", "WheelSpeedFront").scale
    assert scaling.SLIP_LSB == signal("REFERENCE_SLIP", "RefSlipRear").scale
    assert scaling.DUTY_FULL == qformat.DUTY_FULL
    assert scaling.BRAKE_DEMAND_FULL == 1 << qformat.BRAKE_DEMAND_SHIFT
    assert _numbers(ast.parse((ROOT / "dbc/scaling.py").read_text())) == []  # nothing typed


def test_firmware_thresholds_are_the_dbc_raw_values():
    cal = DEFAULT_CALIBRATION
    fc = derive(cal)
    speed = signal("ECU_REFSPEED", "VehicleSpeedEstimate")
    assert fc.cutoff_raw == speed.to_raw_si(cal.cutoff_speed)
    assert fc.rearm_raw == speed.to_raw_si(cal.cutoff_speed + cal.cutoff_hysteresis)
    assert fc.min_demand_raw == max(1, signal("BRAKE_DEMAND", "BrakeDemand").to_raw(
        cal.min_brake_demand))


# -- no hand-typed factor in the nodes, Q constants once ---------------------------------
#: magnitudes of the DBC's factors, full scales and Q formats
FACTORS = {32768, 32767, 65535, 65536, 255, 256, 100, 1000, 1e5, 1e3, 0.01, 0.001, 1e-3,
           3.0517578125e-05, 0.00390625, (1 << 24) - 1, 2 ** -15, 128, 127}
ARITH = (ast.Mult, ast.Div, ast.FloorDiv, ast.LShift, ast.RShift, ast.Pow)


def _numbers(node: ast.AST) -> list:
    return [n.value for n in ast.walk(node) if isinstance(n, ast.Constant)
            and type(n.value) in (int, float)]


def scale_factor_literals(source: str) -> list[int]:
    """Lines with a numeric literal that looks like a scale: a DBC magnitude anywhere, or any
    number as an operand of * / // << >> ** (docstrings are strings, not numbers)."""
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Constant) and type(node.value) in (int, float) \
                and abs(node.value) in FACTORS:
            found.add(node.lineno)
        elif isinstance(node, (ast.BinOp, ast.AugAssign)) and isinstance(node.op, ARITH):
            operands = (node.left, node.right) if isinstance(node, ast.BinOp) else (node.value,)
            if any(isinstance(side, ast.Constant) and type(side.value) in (int, float)
                   for side in operands):
                found.add(node.lineno)
    return sorted(found)


@pytest.mark.parametrize("rel", ["ecu/node.py", "plant/node.py"])
def test_no_hand_typed_dbc_factor_in_the_nodes(rel):
    assert scale_factor_literals((ROOT / rel).read_text()) == []


def test_the_factor_check_catches_planted_factors():
    planted = ("a = round(p / 1e3)\nb = x * 32768\nc = min(255, d)\nd = raw * 2\n"
               "e = t & 0xFF\nf = k % 2\n")
    assert scale_factor_literals(planted) == [1, 2, 3, 4, 5]  # all but the modulo


Q_NAMES = {"Q8", "Q10", "Q15", "Q16", "Q15_SHIFT", "Q8_SHIFT", "Q24_SHIFT", "SCHED_SHIFT",
           "DUTY_FULL", "DUTY_FINE", "BRAKE_DEMAND_SHIFT", "INT16_MIN", "INT16_MAX"}


def q_constant_definitions(source: str) -> list[str]:
    """Where a source defines a Q constant or types 2^15 (32768, 32767, 1 << 15, x << 15)."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Assign):
            for t in node.targets:
                for n in ast.walk(t):
                    if isinstance(n, ast.Name) and n.id in Q_NAMES and \
                            not isinstance(node.value, (ast.Name, ast.Attribute)):
                        found.append(f"line {node.lineno}: {n.id} defined")
        if isinstance(node, ast.Constant) and type(node.value) is int \
                and abs(node.value) in (32768, 32767):
            found.append(f"line {node.lineno}: {node.value}")
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.LShift, ast.RShift)) \
                and isinstance(node.right, ast.Constant) and node.right.value == 15:
            found.append(f"line {node.lineno}: shift by 15")
    return found


ECU_MODULES = sorted(p for p in (ROOT / "ecu").rglob("*.py") if p.name != "qformat.py")


@pytest.mark.parametrize("path", ECU_MODULES, ids=lambda p: str(p.relative_to(ROOT)))
def test_q_constants_are_defined_only_in_qformat(path):
    assert q_constant_definitions(path.read_text()) == []


def test_the_q_check_catches_planted_constants():
    planted = "Q15 = 1 << 15\nDUTY_FULL = 255\nx = y >> 15\nlim = 32767\nQ8 = qformat.Q8\n"
    assert len(q_constant_definitions(planted)) == 5  # a re-export by name is not a definition


# -- one record shape ---------------------------------------------------------------------
def test_float_outputs_have_the_firmware_record_fields():
    from dataclasses import fields

    from ecu.floatref.controller import EcuOutputs

    suffixes = ("_q15", "_q8")
    raw = set()
    for name in EcuOutput.__slots__:
        for s in suffixes:
            if name.endswith(s):
                name = name[:-len(s)]
        raw.add(name)
    # fault_reason, tick and the estimator's fields (issue 12) are the node's to fill in
    node_fields = {"fault_reason", "tick", "v_ref_raw", "accel_ref_raw", "sensor_fault"}
    assert {f.name for f in fields(EcuOutputs)} == raw - node_fields


@pytest.mark.parametrize("kind", ["fixed", "float", "bang-bang", "no-abs", "threshold"])
def test_every_controller_gives_the_raw_record(kind):
    from ecu.contract import ControllerInputs
    from ecu.node import make_controller

    ctl = make_controller(kind, DEFAULT_CALIBRATION)
    v = scaling.encode_vehicle_speed(20.0)
    w = scaling.encode_wheel_speed(20.0 * 0.9 / DEFAULT_CALIBRATION.wheel_radius)
    inp = ControllerInputs(2)  # the contract's record of the raw inputs (ecu/contract.py)
    inp.wheel_raw, inp.v_ref_raw, inp.ref_raw = [w, w], v, [scaling.encode_slip(0.2)] * 2
    inp.demand_raw, inp.valid = scaling.BRAKE_DEMAND_FULL, 15
    o = ctl.step(inp)
    inp.tick = 1
    o2 = ctl.step(inp)
    assert type(o) is EcuOutput and o2 is o  # one record, reused
    for name in EcuOutput.__slots__:
        value = getattr(o, name)
        assert all(type(x) is int for x in value) if isinstance(value, list) else \
            type(value) is int, name
    assert abs(o.slip_q15[0] - scaling.encode_slip(0.1)) <= 1


def test_float_reset_restores_the_initial_state():
    from ecu.floatref.controller import EcuInputs, FloatOdafnc

    ecu = FloatOdafnc()
    inp = EcuInputs((60.0, 60.0), 20.0, (0.2, 0.2), 1.0)
    first = [ecu.step(inp) for _ in range(40)]
    assert ecu.theta[0].tolist() != ecu.theta0.tolist()  # it learned something
    ecu.reset()
    assert [ecu.step(inp) for _ in range(40)] == first


def test_float_slip_block():
    from ecu.floatref.slip import SPEED_FLOOR, error, slip

    assert slip(60.0, 20.0, 0.3) == pytest.approx(0.1)
    assert slip(0.0, 0.0, 0.3) == 1.0
    assert slip(0.1, 0.0, 0.3) == pytest.approx(1.0 - 0.03 / SPEED_FLOOR)
    assert error(0.2, 0.15) == pytest.approx(0.05)
    # the firmware's floor is the same speed
    assert derive().speed_floor_raw == signal("ECU_REFSPEED", "VehicleSpeedEstimate").to_raw(SPEED_FLOOR)


def test_the_calibration_lives_under_ecu():
    """The ECU calibration is ecu/calibration/, not the float reference's."""
    import importlib.util

    assert importlib.util.find_spec("ecu.floatref.calibration") is None
    from ecu.calibration import DEFAULT_CALIBRATION
    from ecu.floatref.controller import FloatOdafnc

    assert FloatOdafnc().cal is DEFAULT_CALIBRATION


def test_message_signals_cover_the_message():
    assert set(message_signals("ECU_DIAG")) == {s.name for s in
                                                DB.get_message_by_name("ECU_DIAG").signals}
