"""`python -m plant`'s choices (plant/__main__.py): in lockstep a valve command is applied only
in the period it answers, in realtime one answering a recent period is applied late."""
from __future__ import annotations

from dbc.codec import Codec
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from ecu.node import EcuNode
from plant.__main__ import make_node, parse

KEY = bytes(range(16))

def _late_answer(mode: str):
    """The plant hears nothing in period 0 and the ECU's answer to period 0 in period 1."""
    args = parse(["--mode", mode, "--reference", "table"])
    args.period = 0.005
    node = make_node(args, Codec(key=KEY), KEY)
    ecu = EcuNode("fixed", CAL, codec=Codec(key=KEY), key=KEY)
    answer0 = ecu.run_period(node.outgoing())
    node.run_period([])  # period 0: no answer in time
    node.run_period(answer0)  # period 1: the answer to period 0
    return node

def test_lockstep_refuses_a_command_one_period_late():
    node = _late_answer("lockstep")
    assert node.stale_refused == 1 and node.late_applied == 0

def test_realtime_applies_a_command_one_period_late_and_counts_it():
    node = _late_answer("realtime")
    assert node.stale_refused == 0 and node.late_applied == 1


def test_fault_reason_bits_are_the_firmwares():
    from ecu.firmware import mode
    from plant.__main__ import FAULT_REASON_INPUTS

    assert dict(FAULT_REASON_INPUTS) == {mode.VALID_WHEEL_SPEED: "WHEEL_SPEEDS",
                                         mode.VALID_ACCEL: "LONG_ACCEL",
                                         mode.VALID_REFERENCE: "REFERENCE_SLIP",
                                         mode.VALID_BRAKE_DEMAND: "BRAKE_DEMAND"}


def test_an_onboard_plant_and_a_table_ecu_say_so():
    """The nodes started by hand with different references: the ECU waits for REFERENCE_SLIP,
    which an onboard plant never sends; the plant names that, not "is it on the same bus?"."""
    from plant.__main__ import no_command_reason

    args = parse(["--reference", "onboard"])
    args.period = 0.005
    node = make_node(args, Codec(key=KEY), KEY)
    ecu = EcuNode("fixed", CAL, codec=Codec(key=KEY), key=KEY, onboard=False)
    frames = node.outgoing()
    for _ in range(3):
        answer = ecu.run_period(frames)
        frames = node.run_period(answer)
    assert node.valve_commands == 0 and node.diag_frames == 3
    line = no_command_reason({"ecu_diag_heard": node.diag_frames,
                              "ecu_fault_reason": node.fault_reason}, "onboard")
    assert "waits for REFERENCE_SLIP" in line and "give both nodes the same --reference" in line
    assert "same bus" in no_command_reason({"ecu_diag_heard": 0}, "onboard")
