"""The logger's simulated-time stamps (tools/harness/logger.py SimClock) and the launcher's choice of them.

Frames are made with the DBC codec in the order a lockstep run puts them on
the bus (plant/node.py outgoing(), then the ECU's cycle up to ECU_DIAG); the
clock sees only that order, as the logger does.
"""
from __future__ import annotations

import can
import pytest

from dbc.codec import Codec
from dbc.frames import frame_bits, wire_bits
from tools.harness.launcher import LaunchError, SystemConfig, _log_time_args, run_system
from tools.harness.logger import SimClock, main

PERIOD = 0.005
BITRATE = 500_000


def _msg(frame: tuple[int, bytes]) -> can.Message:
    fid, data = frame
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def _zeros(codec: Codec, name: str) -> tuple[int, bytes]:
    m = codec.by_name[name]
    return codec.encode(name, {s.name: 0 for s in m.signals}, scaling=False)


def _period(plant: Codec, ecu: Codec | None, k: int) -> list[can.Message]:
    """The frames of lockstep period k: the plant's (truth every second period), the ECU's cycle."""
    names = ["REFERENCE_SLIP", "BRAKE_DEMAND"]
    if k % 2 == 0:
        names += ["PLANT_TRUTH_A", "PLANT_TRUTH_B"]
    frames = [_zeros(plant, n) for n in names + ["WHEEL_SPEEDS"]]
    if ecu is not None:
        frames += [_zeros(ecu, n) for n in ("VALVE_CMD", "ECU_CTRL_FRONT", "ECU_DIAG")]
    return [_msg(f) for f in frames]


def _bits_before(msgs: list[can.Message], i: int) -> int:
    return sum(wire_bits(len(m.data)) for m in msgs[:i])


def test_periods_start_at_k_times_the_period_with_bus_order_offsets():
    clock = SimClock(PERIOD, BITRATE, origin=0.0)
    plant, ecu = Codec(), Codec()
    stamps = []
    for k in range(6):
        msgs = _period(plant, ecu, k)
        got = [clock.stamp(m) for m in msgs]
        assert got[0] == pytest.approx(k * PERIOD, abs=1e-12)  # the first frame of the period
        for i, t in enumerate(got):  # the worst-case wire time of the frames before it
            assert t == pytest.approx(k * PERIOD + _bits_before(msgs, i) / BITRATE, abs=1e-12)
        assert got[-1] < (k + 1) * PERIOD
        stamps += got
    assert stamps == sorted(stamps) and stamps[0] == 0.0
    assert clock.k == 5


def test_without_an_ecu_the_plant_frames_alone_count_the_periods():
    clock = SimClock(PERIOD, BITRATE, origin=0.0)
    plant = Codec()
    firsts = [[clock.stamp(m) for m in _period(plant, None, k)][0] for k in range(5)]
    assert firsts == pytest.approx([k * PERIOD for k in range(5)], abs=1e-12)


def test_a_third_node_s_wheel_speeds_does_not_open_a_period():
    """A spoofer's WHEEL_SPEEDS (its own alive counter) and fuzz junk on 0x100, sent ahead of
    the plant's frames as the third node does, leave the period count alone."""
    clock = SimClock(PERIOD, BITRATE, origin=0.0)
    plant, ecu, spoofer = Codec(), Codec(), Codec()
    ws_id = plant.by_name["WHEEL_SPEEDS"].frame_id
    spoofer.sender.counters[ws_id] = 6  # its counter runs 7, 8, ... beside the plant's 0, 1, ...
    for k in range(20):
        third = [_msg(_zeros(spoofer, "WHEEL_SPEEDS")), _msg((ws_id, bytes(8))),
                 _msg((ws_id, b"\x01\x02"))]
        msgs = third + _period(plant, ecu, k)
        got = [clock.stamp(m) for m in msgs]
        assert got[0] == pytest.approx(k * PERIOD, abs=1e-12), k
        assert got[-1] < (k + 1) * PERIOD
    assert clock.k == 19


def test_an_overfull_period_stays_inside_its_period_and_never_goes_back():
    clock = SimClock(PERIOD, BITRATE, origin=0.0)
    plant, ecu = Codec(), Codec()
    flood = [can.Message(arbitration_id=0x000, data=bytes(8), is_extended_id=False)] * 100
    got0 = [clock.stamp(m) for m in flood + _period(plant, ecu, 0)]  # 100 x 135 bits > 5 ms
    got1 = [clock.stamp(m) for m in _period(plant, ecu, 1)]
    assert got0 == sorted(got0) and max(got0) < PERIOD
    assert got1[0] == pytest.approx(PERIOD, abs=1e-12)


def test_remote_error_and_extended_frames_are_stamped_too():
    clock = SimClock(PERIOD, BITRATE, origin=0.0)
    odd = [can.Message(arbitration_id=0x300, is_remote_frame=True, dlc=8, is_extended_id=False),
           can.Message(arbitration_id=0x1ABCDEF, data=bytes(3), is_extended_id=True),
           can.Message(is_error_frame=True)]
    got = [clock.stamp(m) for m in odd]
    assert got == [0.0, frame_bits(0) / BITRATE, (frame_bits(0) + frame_bits(3, True)) / BITRATE]


def test_the_origin_is_the_first_frame_s_own_stamp_by_default():
    clock = SimClock(PERIOD, BITRATE)
    plant, ecu = Codec(), Codec()
    t0 = 1797290663.233098  # a wall-clock stamp, as the bus gives it
    msgs = [m for k in range(3) for m in _period(plant, ecu, k)]
    for i, m in enumerate(msgs):
        m.timestamp = t0 + 0.0007 * i  # the arrival times (lockstep: faster than real time)
    got = [clock.stamp(m) for m in msgs]
    assert got[0] == t0
    assert got[len(_period(Codec(), Codec(), 0))] == pytest.approx(t0 + PERIOD, abs=1e-6)
    assert got == sorted(got)


def test_the_launcher_asks_for_sim_time_in_lockstep_only():
    assert _log_time_args(SystemConfig()) == ["--time", "sim"]
    assert _log_time_args(SystemConfig(log_time="wall")) == ["--time", "wall"]
    assert _log_time_args(SystemConfig(mode="realtime")) == ["--time", "wall"]  # its sim time is wall time
    assert _log_time_args(SystemConfig(extra_plant_args=["--period", "0.01"])) == \
        ["--time", "sim", "--period", "0.01"]


def test_a_bad_log_time_is_one_line(tmp_path):
    with pytest.raises(LaunchError, match="log time must be one of sim, wall"):
        run_system(SystemConfig(log=str(tmp_path / "x.log"), log_time="simulated"))
    assert not (tmp_path / "x.log").exists()


@pytest.mark.parametrize("args", [["--time", "sim", "--period", "0"], ["--time", "monotonic"]])
def test_bad_logger_options_exit_2(args, capsys):
    with pytest.raises(SystemExit) as exc:
        main(args)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
