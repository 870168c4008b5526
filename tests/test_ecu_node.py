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
