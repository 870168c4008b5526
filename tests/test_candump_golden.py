"""Golden candump logs replayed through the ECU node give the recorded ECU frames bit for bit.

tests/data/golden_ecu.log is the first 300 periods (1.5 s of simulated time)
of a lockstep `abs-sim run --scenario paper --no-secoc --log X` with the
firmware ECU, recorded after the merge of issue 10's SecOC and lockstep binding
(the CAN FD layout: 20-byte control frames; BRAKE_DEMAND.PlantPeriod and
VALVE_CMD.AnswersPeriod), re-recorded after the table-gain term of the adaptive
law (issue 9) changed the default firmware, and again after issue 12 (the sensors:
WHEEL_SPEEDS without the vehicle speed, LONG_ACCEL, PLANT_TRUTH_C, the ECU's
ECU_REFSPEED and ECU_DIAG.SensorFault), and again when the ECU's own frames
were secured (ECU_DIAG, ECU_REFSPEED, ECU_CTRL_*, ECU_RX_STATS as CAN FD
frames with E2E and SecOC; ECU_DIAG.AnswersPeriod), now with
`--reference table` (the default became onboard), cut after the 300th
ECU_DIAG (`head -n 3015 X`).
tests/data/golden_ecu_fault.log is the first 200 periods of the same run with
`--fault drop:0.05 --fault corrupt:0.02 --fault spoof:WHEEL_SPEEDS:0.5
--seed 1 --reference table` (`head -n 2110 X`, the 200th ECU_DIAG): the
plant's frames, the third node's spoofed WHEEL_SPEEDS from 0.5 s, and the ECU's answers as they were on the wire.
Both are recorded WITH --no-secoc: a MAC depends on the run's key, which is
fresh per run and never stored, so the golden frames carry zero SecOC bytes
(the last 12 bytes of each secured frame) and the nodes here are made without a key. The SecOC path itself is
replayed by `test_the_golden_input_re_protected_with_a_test_key_gives_the_same_frames`:
the logged inputs re-secured with a key made at test time.

Every frame the ECU does not send (the DBC's senders: PLANT, ROAD_OBSERVER,
and the third node's frames, which carry the plant's identifiers) is fed in
log order to a fresh `EcuNode("fixed", DEFAULT_CALIBRATION)` as the ECU
process does in lockstep; the frames the node sends must equal the ECU's
frames of the log, identifier and payload, in order: through the node
itself, and through the ECU process's own loop (ecu/__main__.py `run`, on a
bus that replays the log). The two nodes' period functions through one
`BusLink` (tools/harness/link.py, the in-memory bus of simulate) put every frame of
the log on the wire, the plant's included. Last, the process's --bitrate
reaches the flood model.
"""
from __future__ import annotations

from pathlib import Path

import can
import pytest

from dbc.bus import can_id, message
from dbc.codec import Codec
from ecu import __main__ as ecu_main
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.node import EcuNode
from plant.node import PlantNode
from plant.scenario import load_scenario
from tools.harness.faults import ThirdNode, parse_fault
from tools.harness.link import BusLink

DATA = Path(__file__).parent / "data"
PLAIN = DATA / "golden_ecu.log"
FAULT = DATA / "golden_ecu_fault.log"
FAULT_ARGS = ["--fault", "drop:0.05", "--fault", "corrupt:0.02", "--fault", "spoof:WHEEL_SPEEDS:0.5",
              "--seed", "1"]


def ecu_ids() -> set[int]:
    """The identifiers the ECU sends (dbc/abs.dbc senders)."""
    return {m.frame_id for m in Codec().db.messages if "ECU" in m.senders}


def read_log(path: Path) -> tuple[list, list]:
    """(frames the ECU receives, frames the ECU sent), each [(can_id, payload), ...] in log order."""
    mine = ecu_ids()
    to_ecu, from_ecu = [], []
    for msg in can.LogReader(str(path)):
        frame = (can_id(msg), bytes(msg.data))
        (from_ecu if frame[0] in mine else to_ecu).append(frame)
    return to_ecu, from_ecu


class ReplayBus:
    """A bus for the ECU process's loop: recv() gives the logged frames in order, send() records;
    at the end of the log it sets the stop flag, as SIGTERM does."""

    def __init__(self, frames, stop: dict) -> None:
        self.frames = iter(frames)
        self.stop = stop
        self.sent: list = []

    def recv(self, timeout=None):
        frame = next(self.frames, None)
        if frame is None:
            self.stop["now"] = True
            return None
        return message(*frame)

    def send(self, msg) -> None:
        self.sent.append((can_id(msg), bytes(msg.data)))


def run_process(frames: list, argv: list[str]) -> tuple[list, dict]:
    """The ECU process's loop (ecu/__main__.py run) on `frames`: (frames it sent, its report)."""
    args = ecu_main.parse(argv)
    args.fault = ecu_main.node_faults(args.fault, args.mode)
    stop = {"now": False}
    bus = ReplayBus(frames, stop)
    stats = ecu_main.run(args, bus, EcuNode(args.ecu, DEFAULT_CALIBRATION), stop, {})
    return bus.sent, stats


def replay_process(path: Path, argv: list[str]) -> tuple[list, list]:
    """The ECU process's loop on the log: (frames it sent, the ECU's frames logged)."""
    to_ecu, from_ecu = read_log(path)
    return run_process(to_ecu, argv)[0], from_ecu


def test_the_golden_logs_hold_what_the_docstring_says():
    to_ecu, from_ecu = read_log(PLAIN)
    by_name = Codec().by_name
    diag, ws = by_name["ECU_DIAG"].frame_id, by_name["WHEEL_SPEEDS"].frame_id
    assert sum(fid == diag for fid, _ in from_ecu) == 300
    assert sum(fid == ws for fid, _ in to_ecu) == 300
    to_ecu, from_ecu = read_log(FAULT)
    assert sum(fid == diag for fid, _ in from_ecu) == 200
    assert sum(fid == ws for fid, _ in to_ecu) > 200  # the third node's WHEEL_SPEEDS too


def test_the_node_reproduces_the_golden_log_bit_for_bit():
    to_ecu, from_ecu = read_log(PLAIN)
    node = EcuNode("fixed", DEFAULT_CALIBRATION)
    sent = []
    for fid, data in to_ecu:
        sent += node.receive(fid, data)
    assert sent == from_ecu


@pytest.mark.parametrize("path, argv", [(PLAIN, []), (FAULT, FAULT_ARGS)], ids=["plain", "faults"])
def test_the_ecu_process_loop_reproduces_the_golden_log(path, argv):
    sent, from_ecu = replay_process(path, argv)
    assert sent == from_ecu


def test_the_replay_notices_one_changed_bit():
    to_ecu, from_ecu = read_log(PLAIN)
    ws = Codec().by_name["WHEEL_SPEEDS"].frame_id
    i = next(i for i, (fid, _) in enumerate(to_ecu) if fid == ws and i > 500)
    fid, data = to_ecu[i]
    to_ecu[i] = (fid, data[:2] + bytes([data[2] ^ 1]) + data[3:])  # one bit of WheelSpeedFront
    node = EcuNode("fixed", DEFAULT_CALIBRATION)
    sent = []
    for fid, data in to_ecu:
        sent += node.receive(fid, data)
    assert sent != from_ecu


@pytest.mark.parametrize("path, specs, seed", [(PLAIN, (), 0),
                                               (FAULT, ("drop:0.05", "corrupt:0.02", "spoof:WHEEL_SPEEDS:0.5"), 1)],
                         ids=["plain", "faults"])
def test_the_period_functions_put_the_logged_frames_on_the_wire(path, specs, seed):
    """The plant node and the ECU node through one BusLink (the in-memory bus of simulate):
    the third node's, the plant's and the ECU's frames of every period, in the log's order."""
    logged = [(can_id(m), bytes(m.data)) for m in can.LogReader(str(path))]
    plant = PlantNode(load_scenario("paper", "paper"), "table", DEFAULT_CALIBRATION.period)
    ecu = EcuNode("fixed", DEFAULT_CALIBRATION)
    link = BusLink(tuple(parse_fault(x) for x in specs), seed, plant.codec.db, DEFAULT_CALIBRATION.period)
    wire, frames, k = [], plant.outgoing(), 0
    while len(wire) < len(logged):
        on_bus = link.wire(k) + frames
        replies = link.to_ecu(ecu, k, on_bus)
        wire += on_bus + replies
        frames = link.to_plant(plant, k, frames, replies)
        k += 1
    assert wire[:len(logged)] == logged and len(wire) == len(logged)


@pytest.mark.parametrize("bitrate", [500_000, 1_000_000])
def test_the_ecu_process_takes_the_flood_model_s_bus_capacity_from_bitrate(bitrate):
    """flood:0x000:4000 is 20 frames of 135 bits per 5 ms period: at 500 kbit/s (2500 bits) the
    babbler fills the period and no frame of the plant fits; at 1 Mbit/s everything fits and
    the ECU's valve commands are those of the golden log."""
    to_ecu, from_ecu = read_log(PLAIN)
    flood = ThirdNode((parse_fault("flood:0x000:4000"),), 0, Codec(), 0.005, bitrate)
    ws = Codec().by_name["WHEEL_SPEEDS"].frame_id
    frames, k = list(flood.frames(0)), 0
    for frame in to_ecu:  # the babbler's frames ahead of each period's, as the plant process sends them
        frames.append(frame)
        if frame[0] == ws:
            k += 1
            frames += flood.frames(k)
    sent, stats = run_process(frames, ["--fault", "flood:0x000:4000", "--bitrate", str(bitrate)])
    valve = Codec().by_name["VALVE_CMD"].frame_id
    if bitrate == 500_000:
        assert stats["faults_applied"]["starved"] == len(to_ecu)  # every frame of the plant
        assert not any(fid == valve for fid, _ in sent)  # the ECU never had its inputs
    else:
        assert stats["faults_applied"]["starved"] == 0
        assert [f for f in sent if f[0] == valve] == [f for f in from_ecu if f[0] == valve]


def test_the_golden_input_re_protected_with_a_test_key_gives_the_same_frames():
    """SecOC on: each logged input frame re-secured in log order with a key made here (none is
    stored); the ECU node with that key answers with the golden frames' authentic bytes
    (the authentic PDU), and its secured frames pass a Verifier of the same key (fresh FV 1, 2, ...)."""
    from dbc.codec import authentic_length, data_id
    from dbc.secoc import OK, Protector, Verifier, new_key

    key = new_key()
    by_id = Codec().by_id
    protector, verifier = Protector(key), Verifier(key)
    to_ecu, from_ecu = read_log(PLAIN)
    node = EcuNode("fixed", DEFAULT_CALIBRATION, key=key)
    sent, secured = [], 0
    for fid, data in to_ecu:
        m = by_id.get(fid)
        if m is not None and data_id(m) and len(data) == m.length:
            data = protector.protect(data_id(m), data[:authentic_length(m)])
            secured += 1
        sent += node.receive(fid, data)
    # 300 periods x 4 secured inputs (issue 12: LONG_ACCEL beside WHEEL_SPEEDS, REFERENCE_SLIP, BRAKE_DEMAND)
    assert node.rx.verifier.accepted == secured == 1200 and node.rx.verifier.counts == {"auth": 0, "freshness": 0}
    assert [fid for fid, _ in sent] == [fid for fid, _ in from_ecu]
    for (fid, got), (_, golden) in zip(sent, from_ecu):
        if data_id(by_id[fid]):
            n = authentic_length(by_id[fid])
            assert got[:n] == golden[:n]
            assert verifier.verify(data_id(by_id[fid]), got) == OK
        else:
            assert got == golden
    assert verifier.accepted == sum(1 for fid, _ in sent if data_id(by_id[fid])) > 0
