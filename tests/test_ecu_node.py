"""The ECU node's power-up rule (ecu/node.py `ready`): its cycle starts only once every input
it reads has arrived once; until then it sends ECU_DIAG alone, no valve command."""
from __future__ import annotations

import pytest

from dbc.codec import Codec
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from ecu.node import EcuNode
from plant.node import PlantNode
from plant.scenario import load_scenario

KEY = bytes(range(16))


def _plant_frames():
    """One period of the plant's frames, as the plant node sends them (SecOC with KEY)."""
    plant = PlantNode(load_scenario("paper"), "table", 0.005, codec=Codec(key=KEY), key=KEY)
    return plant.outgoing()


@pytest.mark.parametrize("missing", ["WHEEL_SPEEDS", "LONG_ACCEL", "REFERENCE_SLIP",
                                     "BRAKE_DEMAND"])
def test_not_ready_while_any_one_input_has_never_arrived(missing):
    codec = Codec(key=KEY)
    node = EcuNode("fixed", CAL, codec=codec, key=KEY)
    skip = codec.by_name[missing].frame_id
    for fid, data in _plant_frames():
        if fid != skip:
            node.receive(fid, data, now=0.0)
    assert not node.ready()


def test_ready_once_every_input_has_arrived():
    codec = Codec(key=KEY)
    node = EcuNode("fixed", CAL, codec=codec, key=KEY)
    for fid, data in _plant_frames():
        node.receive(fid, data, now=0.0)
    assert node.ready()


def test_onboard_needs_no_reference_slip():
    codec = Codec(key=KEY)
    node = EcuNode("fixed", CAL, codec=codec, key=KEY, onboard=True)
    ref = codec.by_name["REFERENCE_SLIP"].frame_id
    for fid, data in _plant_frames():
        if fid != ref:
            node.receive(fid, data, now=0.0)
    assert node.ready()


def _answers_period(out) -> int:
    """The AnswersPeriod of the ECU_DIAG among an ECU cycle's frames."""
    m = Codec().by_name["ECU_DIAG"]
    data = next(d for fid, d in out if fid == m.frame_id)
    return m.decode(data, scaling=False, decode_choices=False)["AnswersPeriod"]


def test_a_lost_brake_demand_leaves_ecu_diag_answering_the_next_period():
    """ECU_DIAG.AnswersPeriod is the PlantPeriod of the cycle's BRAKE_DEMAND, or one on from the
    last if that frame was lost: the cycle still answers the period it runs in, not an old one
    (which the plant would take for a late reply)."""
    codec = Codec(key=KEY)
    plant = PlantNode(load_scenario("paper"), "table", 0.005, codec=codec, key=KEY)
    node = EcuNode("fixed", CAL, codec=Codec(key=KEY), key=KEY)
    demand = codec.by_name["BRAKE_DEMAND"].frame_id
    out = node.run_period(plant.outgoing())
    assert _answers_period(out) == 0
    for k in (1, 2):
        frames = plant.run_period(out)
        out = node.run_period([f for f in frames if f[0] != demand])
        assert _answers_period(out) == k
    out = node.run_period(plant.run_period(out))  # BRAKE_DEMAND back: its period again
    assert _answers_period(out) == 3


def test_a_rejected_wheel_speeds_runs_no_cycle():
    """Only an accepted WHEEL_SPEEDS starts the lockstep cycle: the same frame replayed, or a
    copy with a bit flipped, is dropped and the ECU sends nothing."""
    codec = Codec(key=KEY)
    node = EcuNode("fixed", CAL, codec=codec, key=KEY)
    wheel = codec.by_name["WHEEL_SPEEDS"].frame_id
    frames = _plant_frames()
    assert node.run_period(frames)
    _, data = next(f for f in frames if f[0] == wheel)
    flipped = bytes([data[0] ^ 1]) + data[1:]
    assert node.receive(wheel, data) == [] and node.receive(wheel, flipped) == []
