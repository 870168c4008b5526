"""dbc/abs.dbc, the single source of truth for frames: it loads in cantools' own tool,
every message is fully described (sender, cycle time, receivers, comment), the
control path carries the E2E Profile 1 layout, the factors are the ones the
firmware's raw formats assume (ecu/firmware/qformat.py), and every signal fits its frame.
"""
from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dbc.codec import DBC_PATH, data_id, load, secured
from ecu.firmware.qformat import BRAKE_DEMAND_SHIFT, DUTY_FULL, Q15

SPEED_LSB = 0.01  # rad/s and m/s: equal, so the firmware's slip (1) cancels them
SLIP_LSB = 1.0 / Q15

NODES = {"ECU", "PLANT", "ROAD_OBSERVER", "SENSOR_CLUSTER"}  # issue 12: the accelerometer
CONTROL_PATH = ("WHEEL_SPEEDS", "VALVE_CMD", "REFERENCE_SLIP", "BRAKE_DEMAND", "LONG_ACCEL")
#: The ECU's reports: the plant reads them (lockstep, mode, estimates), so they are protected too.
ECU_REPORTS = ("ECU_DIAG", "ECU_CTRL_FRONT", "ECU_CTRL_REAR", "ECU_RX_STATS", "ECU_REFSPEED")
PROTECTED = CONTROL_PATH + ECU_REPORTS

DB = load()
MESSAGES = DB.messages
BY_NAME = {m.name: m for m in MESSAGES}


def _ids(messages):
    return [m.name for m in messages]


def test_cantools_dump_runs_as_a_command():
    cantools_exe = Path(sys.executable).parent / "cantools"
    result = subprocess.run([str(cantools_exe), "dump", str(DBC_PATH)],
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    for m in MESSAGES:
        assert m.name in result.stdout, f"{m.name} missing from `cantools dump`"


def test_nodes_are_the_four_of_the_architecture():
    assert {n.name for n in DB.nodes} == NODES
    for n in DB.nodes:
        assert n.comment, f"node {n.name} has no CM_ BU_ comment"


LOG_ONLY = {"PLANT_TRUTH_A", "PLANT_TRUTH_B", "PLANT_TRUTH_C"}


def test_no_signal_the_ecu_receives_carries_the_vehicle_speed():
    """Issue 12: the ECU estimates v (ecu/firmware/refspeed.py); the truth is in PLANT_TRUTH_C only.
    A speed over ground is a signal in m/s: none reaches the ECU, none is named so."""
    received = [(m.name, s) for m in MESSAGES for s in m.signals if "ECU" in s.receivers]
    assert received, "the ECU receives signals"
    assert {m for m, _ in received} == {"WHEEL_SPEEDS", "LONG_ACCEL", "REFERENCE_SLIP",
                                        "BRAKE_DEMAND"}
    for name, s in received:
        assert s.unit != "m/s", f"{name}.{s.name} is a speed over ground"
        assert "vehicle" not in s.name.lower() and "velocity" not in s.name.lower(), s.name
    truth = BY_NAME["PLANT_TRUTH_C"].get_signal_by_name("VehicleSpeed")
    assert truth.unit == "m/s" and not truth.receivers


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_every_message_is_fully_described(m):
    assert len(m.senders) == 1 and m.senders[0] in NODES, m.senders
    cycle = m.dbc.attributes.get("GenMsgCycleTime")
    assert cycle is not None and int(cycle.value) > 0
    assert m.cycle_time == int(cycle.value)
    if m.name in LOG_ONLY:  # truth for the log: no node receives it (Vector__XXX)
        assert not m.receivers
    else:
        assert m.receivers and set(m.receivers) <= NODES
        assert m.senders[0] not in m.receivers, "a node does not receive its own frame"
        for s in m.signals:
            assert s.receivers, f"{m.name}.{s.name} has no receiver"
    assert m.comment and m.comment.strip(), f"{m.name} has no CM_ BO_ comment"


@pytest.mark.parametrize("name", PROTECTED)
def test_control_path_carries_the_e2e_profile_1_layout(name):
    m = BY_NAME[name]
    assert data_id(m) > 0
    crc = m.get_signal_by_name("CRC")
    counter = m.get_signal_by_name("AliveCounter")
    for sig, start, length in ((crc, 0, 8), (counter, 8, 4)):
        assert (sig.start, sig.length, sig.byte_order, sig.is_signed) == \
            (start, length, "little_endian", False), sig.name
        assert (sig.scale, sig.offset) == (1, 0)
    assert (counter.minimum, counter.maximum) == (0, 14), "Profile 1 counts 0..14"
    # the receiver of the frame checks it: CRC and counter go where the values go
    assert set(crc.receivers) == set(counter.receivers) == set(m.receivers)


def test_control_path_data_ids_are_distinct():
    ids = [data_id(BY_NAME[n]) for n in PROTECTED]
    assert len(set(ids)) == len(ids), ids


def test_every_frame_a_node_receives_is_protected_and_secured():
    """Receivers check CRC, counter and MAC exactly where the DBC gives a Data ID: on every
    message some node receives; only the log's truth frames, which none does, go bare."""
    protected = {m.name for m in MESSAGES if data_id(m)}
    assert protected == set(PROTECTED) == {m.name for m in MESSAGES if m.receivers}
    assert all(secured(BY_NAME[name]) for name in PROTECTED)
    assert not any(secured(m) or data_id(m) for m in MESSAGES if m.name in LOG_ONLY)


def _sig(msg, sig):
    return BY_NAME[msg].get_signal_by_name(sig)


@pytest.mark.parametrize("msg, sig, lsb, raw_full, length", [
    ("WHEEL_SPEEDS", "WheelSpeedFront", SPEED_LSB, None, 16),
    ("WHEEL_SPEEDS", "WheelSpeedRear", SPEED_LSB, None, 16),
    ("ECU_REFSPEED", "VehicleSpeedEstimate", SPEED_LSB, None, 16),
    ("REFERENCE_SLIP", "RefSlipFront", SLIP_LSB, Q15, 16),
    ("REFERENCE_SLIP", "RefSlipRear", SLIP_LSB, Q15, 16),
    ("BRAKE_DEMAND", "BrakeDemand", 1.0 / (1 << BRAKE_DEMAND_SHIFT), 1 << BRAKE_DEMAND_SHIFT, 16),
    ("VALVE_CMD", "DutyBuildFront", 1.0 / DUTY_FULL, DUTY_FULL, 8),
    ("VALVE_CMD", "DutyDumpFront", 1.0 / DUTY_FULL, DUTY_FULL, 8),
    ("VALVE_CMD", "DutyBuildRear", 1.0 / DUTY_FULL, DUTY_FULL, 8),
    ("VALVE_CMD", "DutyDumpRear", 1.0 / DUTY_FULL, DUTY_FULL, 8),
])
def test_dbc_factors_agree_with_the_raw_scaling(msg, sig, lsb, raw_full, length):
    s = _sig(msg, sig)
    assert s.scale == pytest.approx(lsb, rel=1e-12, abs=0.0)
    assert s.offset == 0
    assert s.length == length and not s.is_signed
    if raw_full is not None:
        # the DBC's physical maximum is the firmware's raw full scale (1.0)
        assert s.maximum == pytest.approx(raw_full * lsb, rel=1e-12)
        assert raw_full < (1 << s.length)


def test_slips_sent_by_ecu_and_plant_use_the_q15_lsb():
    for msg, sig in (("ECU_DIAG", "SlipFront"), ("ECU_DIAG", "SlipRear"),
                     ("PLANT_TRUTH_A", "SlipFront"), ("PLANT_TRUTH_A", "SlipRear")):
        s = _sig(msg, sig)
        assert s.scale == SLIP_LSB and s.is_signed and s.length == 16


def _bits(message, signal):
    """The bits a signal occupies, numbered byte * 8 + bit; big-endian only for the SecOC
    fields (dbc/secoc.py reads them; FastLayout decodes little-endian signals only)."""
    if signal.name.startswith("SecOC"):
        assert signal.byte_order == "big_endian", f"{message.name}.{signal.name}: frame order"
        bits, pos = set(), signal.start
        for _ in range(signal.length):  # the Motorola walk: MSB first, down a byte, then on
            bits.add(pos)
            pos = pos + 15 if pos % 8 == 0 else pos - 1
        return bits
    assert signal.byte_order == "little_endian", \
        f"{message.name}.{signal.name}: FastLayout decodes little-endian signals only"
    return set(range(signal.start, signal.start + signal.length))


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_signals_fit_their_frame_without_overlap(m):
    if m.is_fd:  # the secured frames (CAN FD lengths): authentic PDU + 12 SecOC bytes
        assert m.length in (20, 24, 32), f"{m.name}: {m.length} bytes"
    else:
        assert 0 < m.length <= 8, "classic CAN frame"
    used: dict[int, str] = {}
    for s in m.signals:
        bits = _bits(m, s)
        assert min(bits) >= 0 and max(bits) < 8 * m.length, f"{m.name}.{s.name} outside the frame"
        clash = {used[b] for b in bits if b in used}
        assert not clash, f"{m.name}.{s.name} overlaps {clash}"
        used.update(dict.fromkeys(bits, s.name))


def _raw_limits(s):
    if s.is_signed:
        return -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    return 0, (1 << s.length) - 1


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_declared_minimum_is_representable(m):
    for s in m.signals:
        lo, _ = _raw_limits(s)
        assert s.minimum is None or s.minimum >= lo * s.scale + s.offset - 1e-12, s.name


def test_declared_maximum_is_representable():
    """A signed Q15 signal tops out at 32767/32768, not 1: a DBC maximum of 1 passes cantools'
    strict range check and then overflows the raw int16 (OverflowError in Codec.encode)."""
    bad = []
    for m in MESSAGES:
        for s in m.signals:
            _, hi = _raw_limits(s)
            if s.maximum is not None and s.maximum > hi * s.scale + s.offset + 1e-12:
                bad.append(f"{m.name}.{s.name}")
    assert not bad, bad


def test_the_sensor_fault_codes_are_the_dbc_value_table():
    """ECU_DIAG.SensorFault: the firmware's and the float twin's codes and the campaign's
    names are the DBC's value table (the single source of truth for the frames)."""
    from ecu.firmware import refspeed as fw
    from ecu.floatref import refspeed as fl
    from tools.studies.campaign import SENSOR_FAULT_NAMES

    sig = DB.get_message_by_name("ECU_DIAG").get_signal_by_name("SensorFault")
    table = {int(k): str(v) for k, v in sig.choices.items()}
    assert {k: v for k, v in SENSOR_FAULT_NAMES.items() if k} == {k: v for k, v in table.items() if k}
    for mod in (fw, fl):
        assert table[mod.FAULT_WHEEL_FRONT] == "WHEEL_SENSOR_FRONT"
        assert table[mod.FAULT_WHEEL_REAR] == "WHEEL_SENSOR_REAR"
        assert table[mod.FAULT_WHEELS_BOTH] == "WHEEL_SENSORS_BOTH"
        assert table[mod.FAULT_ACCEL] == "ACCELEROMETER"
        assert table[mod.FAULT_WHEEL_LOCKED] == "WHEEL_LOCKED"
