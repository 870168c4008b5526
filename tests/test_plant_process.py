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
    args = parse(["--mode", mode])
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
