"""`python -m plant`'s choices (plant/__main__.py): in lockstep a valve command is applied only
in the period it answers, in realtime one answering a recent period is applied late, and only
an authentic ECU_DIAG that answers the period ends the lockstep wait for it."""
from __future__ import annotations

from dbc import e2e
from dbc.bus import can_id, message
from dbc.codec import Codec, authentic_length, data_id
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from ecu.node import EcuNode
from plant.__main__ import make_node, parse, run
from plant.node import ROW_FIELDS

KEY = bytes(range(16))
DIAG_ID = Codec().by_name["ECU_DIAG"].frame_id
ID_WHEEL_SPEEDS = Codec().by_name["WHEEL_SPEEDS"].frame_id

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


def test_nodes_of_different_periods_say_so():
    """A 5 ms plant and an ECU calibrated for 10 ms (started by hand with different --period):
    the ECU does not regulate (STANDBY, ECU_DIAG.PeriodMismatch), and the plant names that;
    of the same period both regulate."""
    from dataclasses import replace

    from plant.__main__ import no_command_reason

    for ecu_period, commands in ((0.010, 0), (0.005, 3)):
        args = parse(["--reference", "table"])
        args.period = 0.005
        node = make_node(args, Codec(key=KEY), KEY)
        ecu = EcuNode("fixed", replace(CAL, period=ecu_period), codec=Codec(key=KEY), key=KEY)
        frames = node.outgoing()
        for _ in range(3):
            frames = node.run_period(ecu.run_period(frames))
        assert node.valve_commands == commands and node.diag_frames == 3
        assert node.period_mismatch == (commands == 0)
        assert ecu.plant_period_us == (5000 if commands == 0 else None)
    line = no_command_reason({"ecu_diag_heard": 3, "ecu_period_mismatch": 1}, "table")
    assert "calibrated period is not this plant's" in line and "same --period" in line


class EcuBus:
    """A bus on which a real EcuNode answers every period of the plant, and an attacker's frames
    (`forge(k, ecu_frames)`) go on the wire between the plant's WHEEL_SPEEDS and the ECU's
    answer: the worst moment for the lockstep."""

    def __init__(self, key, forge) -> None:
        self.ecu = EcuNode("fixed", CAL, codec=Codec(key=key), key=key)
        self.forge = forge
        self.queue: list = []
        self.k = 0

    def send(self, msg) -> None:
        out = self.ecu.receive(can_id(msg), bytes(msg.data))
        if out:
            self.queue += self.forge(self.k, out) + out
            self.k += 1

    def recv(self, timeout=None):
        return message(*self.queue.pop(0)) if self.queue else None


def _lockstep(key, forge=lambda k, out: []):
    """`python -m plant`'s run() for 0.5 s of the paper stop against EcuBus."""
    args = parse(["--reference", "table", "--max-time", "0.5", "--reply-timeout", "0.01"]
                 + ([] if key else ["--no-secoc"]))
    return run(args, EcuBus(key, forge), key)


def _diag(out):
    return next(f for f in out if f[0] == DIAG_ID)


def _forged_diag(k: int, genuine: bytes, answers: int) -> tuple:
    """An ECU_DIAG with the alive counter after `genuine`'s, a valid E2E CRC, the period
    `answers`, and a MAC its sender cannot compute (zeros)."""
    m = Codec().by_name["ECU_DIAG"]
    n = authentic_length(m)
    values = m.decode(genuine, scaling=False, decode_choices=False)
    values.update(AnswersPeriod=answers % 65536, SecOCFreshness=0, SecOCMac=0)
    pdu = bytearray(m.encode(values, scaling=False)[:n])
    e2e.protect(data_id(m), pdu, (e2e.counter_of(genuine) + 1) % e2e.COUNTER_MODULO, n)
    return DIAG_ID, bytes(pdu) + genuine[n:n + 4] + bytes(8)


def _fingerprint(result):
    """The run's rows (repr: a NaN equal to a NaN) and its lockstep counts."""
    return (repr(result["rows"]), result["stale_commands_refused"], result["missed_cycles"],
            result["fallback_periods"], result["reply_timeout_at"])


def test_only_an_authentic_ecu_diag_of_this_period_closes_the_lockstep_period():
    """A forged ECU_DIAG (DLC 0, classic 8 bytes, or E2E-valid with the next counter and this
    period but no MAC) or a replayed one (the ECU's previous, genuine) between WHEEL_SPEEDS
    and the ECU's answer leaves the plant's run identical: it waits for the ECU's own. (Before:
    one such frame, on its identifier alone, ended the wait; every later command then came a
    period late and was refused.)"""
    nominal = _fingerprint(_lockstep(KEY))
    assert nominal[1:] == (0, 0, 0, None) and nominal[0].count("), (") == 100, nominal[1:]  # 101 rows
    last = {}

    def replay(k, out):
        old, last["diag"] = last.get("diag"), _diag(out)
        return [old] if old else []

    attacks = {
        "dlc 0": lambda k, out: [(DIAG_ID, b"")],
        "classic": lambda k, out: [(DIAG_ID, bytes(8))],
        "no MAC": lambda k, out: [_forged_diag(k, _diag(out)[1], k)],
        "replay": replay,
    }
    for name, forge in attacks.items():
        result = _lockstep(KEY, forge)
        assert _fingerprint(result) == nominal, name
        assert result["secoc"]["by_message"].get("ECU_DIAG") or name in ("dlc 0", "classic"), name


def test_without_secoc_an_ecu_diag_of_another_period_does_not_close_it():
    """--no-secoc: a frame with a valid E2E CRC and the next counter can be forged, but one
    that answers another period (k - 1: a late or replayed cycle) still does not end the wait:
    the stop and every command are the undisturbed run's. (The forger does take the trace's
    mode column: the genuine frames then repeat its counter and make ECU_DIAG suspect, which
    is what SecOC is for.)"""
    mode = ROW_FIELDS.index("mode")

    def without_mode(result):
        rows = [row[:mode] + row[mode + 1:] for row in result["rows"]]
        return (repr(rows),) + _fingerprint(result)[1:]

    nominal = without_mode(_lockstep(None))
    result = _lockstep(None, lambda k, out: [_forged_diag(k, _diag(out)[1], k - 1)])
    assert without_mode(result) == nominal and nominal[1:] == (0, 0, 0, None)


def test_the_closing_check_is_authenticity_and_the_period():
    """PlantNode.closes_period on its own: the ECU's ECU_DIAG answering period 0 closes it,
    the same after it was received (replayed), a copy with one bit flipped, or one answering
    another period do not."""
    args = parse(["--reference", "table"])
    args.period = 0.005
    node = make_node(args, Codec(key=KEY), KEY)
    ecu = EcuNode("fixed", CAL, codec=Codec(key=KEY), key=KEY)
    fid, diag = _diag(ecu.run_period(node.outgoing()))
    flipped = bytearray(diag)
    flipped[3] ^= 1
    assert node.closes_period(fid, diag)
    assert not node.closes_period(fid, bytes(flipped))
    assert not node.closes_period(fid, _forged_diag(0, diag, 0)[1])
    assert not node.closes_period(ID_WHEEL_SPEEDS, diag)
    node.receive(fid, diag)
    assert not node.closes_period(fid, diag)  # replayed: its freshness is spent
    node.k = 1
    fid, diag1 = _diag(ecu.run_period(node.outgoing()))
    assert node.closes_period(fid, diag1)
    node.k = 2  # the same frame, a period later: it answers period 1
    assert not node.closes_period(fid, diag1)


class PowerUpBus:
    """The realtime power-up's bus, on a simulated clock: a real EcuNode answers the plant's
    period-0 frames, but only from the third round on (it boots late), while a forger answers
    every round at once with an ECU_DIAG of period 0 that has a valid E2E CRC, the next
    counter and no MAC."""

    def __init__(self) -> None:
        self.ecu = EcuNode("fixed", CAL, codec=Codec(key=KEY), key=KEY)
        self.now = 0.0
        self.rounds = 0
        self.queue: list = []

    def monotonic(self) -> float:
        return self.now

    def send(self, msg) -> None:
        out = self.ecu.receive(can_id(msg), bytes(msg.data))
        if out:
            self.rounds += 1
            self.queue.append(_forged_diag(0, _diag(out)[1], 0))
            if self.rounds >= 3:
                self.queue += out

    def recv(self, timeout):
        if self.queue:
            return self.queue.pop(0)
        self.now += timeout  # nothing more this period: the clock runs on to its end
        return None


def test_the_realtime_power_up_ends_only_on_an_authentic_ecu_diag(monkeypatch):
    """`_power_up` repeats period 0 until the ECU has closed a cycle: a forged ECU_DIAG heard
    in the first two rounds does not end it, the ECU's own in the third does."""
    import types

    import plant.__main__ as plant_main

    bus = PowerUpBus()
    monkeypatch.setattr(plant_main, "time", types.SimpleNamespace(monotonic=bus.monotonic))
    args = parse(["--mode", "realtime", "--reference", "table", "--reply-timeout", "1", "--preset", "paper"])
    args.period = 0.005
    node = make_node(args, Codec(key=KEY), KEY)
    sent: dict = {}
    plant_main._power_up(bus, node, bus.recv, sent, args)
    assert bus.rounds == 3 and sent[ID_WHEEL_SPEEDS] == 3
    assert node.brake_demand == 1.0  # the driver's demand is back for the stop
