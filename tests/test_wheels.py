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
