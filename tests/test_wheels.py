"""Wheel naming (dbc/wheels.py) against the DBC's own signal and message names."""
import pytest

from dbc import wheels
from dbc.codec import Codec


def test_half_car_names_are_the_dbcs():
    db = Codec().db
    assert wheels.signal_names("WheelSpeed") == ("WheelSpeedFront", "WheelSpeedRear")
    signals = {s.name for s in db.get_message_by_name("WHEEL_SPEEDS").signals}
    assert set(wheels.signal_names("WheelSpeed")) <= signals
    for name in wheels.message_names("ECU_CTRL_"):
        db.get_message_by_name(name)  # raises KeyError if absent


def test_full_car_names():
    assert wheels.signal_names("RefSlip", wheels.FULL) == ("RefSlipFL", "RefSlipFR", "RefSlipRL",
                                                           "RefSlipRR")
    assert wheels.message_names("ECU_CTRL_", wheels.FULL)[3] == "ECU_CTRL_RR"


def test_index_refuses_another_cars_wheel_in_one_line():
    assert wheels.index("rear") == 1
    assert wheels.index("RL", wheels.FULL) == 2
    with pytest.raises(ValueError, match="unknown wheel 'FL' .*front, rear"):
        wheels.index("FL")


def test_column_names():
    assert wheels.column_names("omega") == ("omega_f", "omega_r")
    assert wheels.column_names("u", wheels.FULL) == ("u_fl", "u_fr", "u_rl", "u_rr")


def _wheel_signals(db, message: str) -> set[str]:
    """The signals of a DBC message that carry one wheel (named with a wheel's suffix)."""
    suffixes = tuple(wheels.suffix(w) for w in wheels.HALF)
    return {s.name for s in db.get_message_by_name(message).signals if s.name.endswith(suffixes)}


def test_every_wheel_signal_the_plant_sends_is_in_its_table():
    """A wheel-level signal added to a plant message in the DBC is sent once it has its line
    in plant/node.py WHEEL_SIGNALS (the one place); this fails until it has."""
    from plant.node import WHEEL_SIGNALS

    db = Codec().db
    plant_sends = [m.name for m in db.messages if "PLANT" in m.senders]
    for message in plant_sends:
        listed = {name for base, _ in WHEEL_SIGNALS.get(message, ())
                  for name in wheels.signal_names(base)}
        assert _wheel_signals(db, message) == listed, message


def test_the_plants_wheel_frames_carry_each_wheels_value():
    """PlantNode's per-wheel signals come from the output of their own wheel (index order)."""
    from dbc.signals import message_signals
    from plant.node import PlantNode
    from plant.scenario import load_scenario

    node = PlantNode(load_scenario("paper", "paper"), "table", 0.005)
    node.state, node.out = node.plant.step(node.state, node.valve_inputs())
    codec = node.codec
    frames = {codec.db.get_message_by_frame_id(fid).name: data for fid, data in node.outgoing()}
    truth = codec.db.decode_message("PLANT_TRUTH_C", frames["PLANT_TRUTH_C"], scaling=False)
    sig = message_signals("PLANT_TRUTH_C")
    for i, name in enumerate(wheels.signal_names("WheelSpeed")):
        assert truth[name] == sig[name].to_raw_si(node.out.omega[i])
    assert node.out.omega[0] != node.out.omega[1]  # the two wheels tell apart


def test_inspection_reads_every_wheel_signal_the_ecu_and_plant_log():
    """`abs-sim inspect` has a column for each wheel of each per-wheel signal it reads."""
    from tools.analysis.inspection.columns import ECU_COLUMNS, PLANT_COLUMNS

    pairs = {(m, s) for _, _, m, s in PLANT_COLUMNS + ECU_COLUMNS}
    for base in ("WheelSpeed", "RefSlip", "Pressure", "Slip"):
        assert {("PLANT_TRUTH_C" if base == "WheelSpeed" else
                 "REFERENCE_SLIP" if base == "RefSlip" else "PLANT_TRUTH_A", n)
                for n in wheels.signal_names(base)} <= pairs
    for name in wheels.message_names("ECU_CTRL_"):
        assert {(name, s) for s in ("U", "ThetaNorm", "PressureEstimate", "ObserverError")} <= pairs


def test_kpis_and_trace_are_keyed_by_any_cars_wheels():
    """The per-wheel KPIs and Trace columns follow the wheels given, four as well as two."""
    import numpy as np

    from tools.analysis.kpi import kpis
    from tools.harness.closedloop import Trace

    n = 5
    t = np.arange(n) * 0.005
    v = np.array([20.0, 15.0, 10.0, 5.0, 0.0])
    slip = np.tile([0.1, 0.2, 0.3, 0.4], (n, 1))
    k = kpis(t, v, v, slip, np.full((n, 4), 0.1), np.ones(n, bool), (0.5,), wheels.FULL)
    assert list(k["slip_rms_error"]) == list(wheels.FULL)
    assert k["slip_rms_error"]["RR"] == pytest.approx(0.3)
    z = np.zeros((n, 4))
    tr = Trace(t, v, v, z, slip, z, z, z, z, np.ones(n, int), np.zeros(n, int), wheels=wheels.FULL)
    assert tr.duty_dump.shape == tr.omega_meas.shape == (n, 4)
