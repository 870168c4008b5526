"""Receive validation (dbc/rx.py) in the style of opendbc's safety/tests/common.py:
the generic checks (DLC, CRC, counter, timeout, held values, unknown ids) are
written once in `RxCases` against an abstract frame builder and inherited by
every protected message a node receives. Time is injected, never read."""
from __future__ import annotations

import abc
import random

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import e2e, rx, secoc
from dbc.codec import Codec, FastLayout, authentic_length, data_id, load

DB = load()


class RxCases(abc.ABC):
    """Generic receive checks of one protected message; subclasses supply the builder."""

    #: DBC message name, and the node that receives it
    message_name: str
    node: str
    #: a payload signal and two distinct legal raw values of it (to see what is held)
    value_signal: str
    value_a: int
    value_b: int

    @abc.abstractmethod
    def make_frame(self, counter: int, **overrides) -> bytes:
        """A correctly protected frame with this alive counter; overrides are raw signal values."""

    # -- helpers -------------------------------------------------------------------------

    def setup_method(self) -> None:
        self.message = DB.get_message_by_name(self.message_name)
        self.data_id = data_id(self.message)
        self.period = self.message.cycle_time / 1000.0
        self.rx = rx.RxValidator(DB, self.node)
        self.t = 0.0

    def feed(self, data: bytes, dt: float | None = None) -> str:
        self.t += self.period if dt is None else dt
        return self.rx.feed(self.message.frame_id, data, self.t)

    def held(self) -> int:
        return self.rx.raw(self.message_name, self.value_signal)

    def accept_first(self, counter: int = 0, value: int | None = None) -> None:
        value = self.value_a if value is None else value
        assert self.feed(self.make_frame(counter, **{self.value_signal: value})) == e2e.OK
        assert self.held() == value

    def assert_only_counted(self, **expected) -> None:
        assert {r: self.rx.counts[r] for r in rx.REASONS} == {r: expected.get(r, 0) for r in rx.REASONS}

    # -- the builder itself --------------------------------------------------------------

    def test_builder_makes_a_protected_frame_of_the_right_length(self):
        assert self.data_id > 0, "RxCases is for protected messages"
        frame = self.make_frame(7, **{self.value_signal: self.value_b})
        assert len(frame) == self.message.length
        assert e2e.crc_ok(self.data_id, frame) and e2e.counter_of(frame) == 7
        decoded = self.message.decode(frame, scaling=False, decode_choices=False)
        assert decoded[self.value_signal] == self.value_b

    # -- generic checks ------------------------------------------------------------------

    def test_good_frames_are_accepted_and_values_available(self):
        for i in range(40):  # wraps the counter 14 -> 0 twice
            value = self.value_a if i % 2 else self.value_b
            frame = self.make_frame(i % e2e.COUNTER_MODULO, **{self.value_signal: value})
            assert self.feed(frame) == e2e.OK, i
            assert self.held() == value
            assert self.rx.valid(self.message_name, self.t)
        expected = self.message.decode(frame, scaling=False, decode_choices=False)
        for name, raw in expected.items():
            if not name.startswith("SecOC"):  # dbc/secoc.py's fields, not held as signals
                assert self.rx.raw(self.message_name, name) == raw
        self.assert_only_counted()

    def test_wrong_dlc_is_dropped_and_counted(self):
        good = self.make_frame(0, **{self.value_signal: self.value_b})
        bad = [good[:-1], good + b"\x00", b"", good[:1], good + bytes(9)]
        for n, frame in enumerate(bad, 1):
            assert self.feed(frame) == rx.DLC
            self.assert_only_counted(dlc=n)
        assert not self.rx.valid(self.message_name, self.t)
        # the counter state was not touched: counter 0 is still a first frame
        assert self.feed(good) == e2e.OK

    def test_corrupted_crc_is_dropped_and_counted(self):
        self.accept_first(0)
        good = bytearray(self.make_frame(1, **{self.value_signal: self.value_b}))
        wrong_crc = bytearray(good)
        wrong_crc[0] ^= 0x01
        wrong_payload = bytearray(good)
        wrong_payload[e2e.PDU_BYTES - 1] ^= 0x80  # data changed, CRC not recomputed
        wrong_counter = bytearray(good)
        wrong_counter[1] ^= 0x01  # counter changed, CRC not recomputed
        for n, frame in enumerate((wrong_crc, wrong_payload, wrong_counter), 1):
            assert self.feed(bytes(frame)) == rx.CRC
            self.assert_only_counted(crc=n)
            assert self.held() == self.value_a
        assert self.feed(bytes(good)) == e2e.OK  # counter 1 after 0: unaffected by the drops

    def test_frame_of_another_data_id_is_a_crc_error(self):
        self.accept_first(0)
        frame = e2e.protect(self.data_id ^ 0x0001,
                            bytearray(self.make_frame(1, **{self.value_signal: self.value_b})), 1)
        assert self.feed(bytes(frame)) == rx.CRC
        assert self.held() == self.value_a

    def test_repeated_counter_is_dropped(self):
        self.accept_first(3)
        assert self.feed(self.make_frame(3, **{self.value_signal: self.value_b})) == rx.REPEATED
        self.assert_only_counted(repeated=1)
        assert self.held() == self.value_a
        assert self.feed(self.make_frame(4)) == e2e.OK

    @pytest.mark.parametrize("first, jump", [(0, 7), (0, 10), (0, 14), (13, 5), (14, 7), (5, 12)])
    def test_counter_jump_is_dropped_then_resynchronised(self, first, jump):
        self.accept_first(first)
        assert self.feed(self.make_frame(jump, **{self.value_signal: self.value_b})) == \
            rx.WRONGSEQUENCE
        self.assert_only_counted(sequence=1)
        assert self.held() == self.value_a
        nxt = (jump + 1) % e2e.COUNTER_MODULO
        assert self.feed(self.make_frame(nxt, **{self.value_signal: self.value_b})) == e2e.OK
        assert self.held() == self.value_b
        self.assert_only_counted(sequence=1)

    def test_counter_15_is_dropped_and_does_not_resynchronise(self):
        self.accept_first(4)
        frame = bytearray(self.make_frame(0, **{self.value_signal: self.value_b}))
        frame[1] = (frame[1] & 0xF0) | 15
        frame[0] = e2e.crc8(self.data_id, frame[1:e2e.PDU_BYTES])  # a valid CRC over counter 15
        assert self.feed(bytes(frame)) == rx.WRONGSEQUENCE
        assert self.held() == self.value_a
        assert self.feed(self.make_frame(5)) == e2e.OK  # still in step with counter 4

    @pytest.mark.parametrize("first, second", [(0, 2), (13, 0), (14, 1)])
    def test_one_lost_frame_is_accepted(self, first, second):
        self.accept_first(first)
        status = self.feed(self.make_frame(second, **{self.value_signal: self.value_b}))
        assert status == e2e.OKSOMELOST
        assert self.held() == self.value_b
        self.assert_only_counted()
        assert self.rx.counts[rx.LOST] == 1  # bridged, and counted

    def test_valid_only_within_the_timeout(self):
        name, limit = self.message_name, rx.TIMEOUT_PERIODS * self.period
        assert not self.rx.valid(name, 0.0)
        assert not self.rx.valid(name, 100.0)
        self.assert_only_counted()  # never received is not an outage
        self.accept_first(0)
        t0 = self.t
        assert self.rx.valid(name, t0)
        assert self.rx.valid(name, t0 + limit)
        assert not self.rx.valid(name, t0 + limit + 1e-6)
        self.assert_only_counted(timeout=1)
        for k in range(2, 10):  # the same outage is counted once
            assert not self.rx.valid(name, t0 + k * limit)
        self.assert_only_counted(timeout=1)
        # recovery: the next good frame makes it valid again
        assert self.feed(self.make_frame(1), dt=10 * limit) == e2e.OK
        assert self.rx.valid(name, self.t)
        # a second outage is a second timeout
        assert not self.rx.valid(name, self.t + limit + 1e-3)
        self.assert_only_counted(timeout=2)

    def test_dropped_frames_do_not_keep_the_message_alive(self):
        self.accept_first(0)
        t0 = self.t
        good = self.make_frame(1)
        for _ in range(2 * rx.TIMEOUT_PERIODS):
            self.feed(good[:-1])
            self.feed(bytes([good[0] ^ 0xFF]) + good[1:])
            self.feed(self.make_frame(0))  # repeated
        assert self.t > t0 + rx.TIMEOUT_PERIODS * self.period
        assert not self.rx.valid(self.message_name, self.t)

    def test_dropped_frames_never_change_the_held_values(self):
        self.accept_first(0, value=self.value_a)
        held = [self.rx.raw(self.message_name, s.name) for s in self.message.signals
                if not s.name.startswith("SecOC")]
        b = {self.value_signal: self.value_b}
        bad_crc = bytearray(self.make_frame(1, **b))
        bad_crc[0] ^= 0x5A
        c15 = bytearray(self.make_frame(1, **b))
        c15[1] = (c15[1] & 0xF0) | 15
        c15[0] = e2e.crc8(self.data_id, c15[1:e2e.PDU_BYTES])
        drops = [
            (self.make_frame(1, **b)[:-1], rx.DLC),
            (self.make_frame(1, **b) + b"\x00", rx.DLC),
            (bytes(bad_crc), rx.CRC),
            (self.make_frame(0, **b), rx.REPEATED),
            (bytes(c15), rx.WRONGSEQUENCE),
        ]
        for frame, reason in drops:
            assert self.feed(frame) == reason
            assert [self.rx.raw(self.message_name, s.name) for s in self.message.signals
                    if not s.name.startswith("SecOC")] == held
        assert self.rx.slots[self.message.frame_id].accepted == 1

    def test_unknown_identifiers_are_counted_and_dropped(self):
        """Ids outside the database are counted as unknown; the database's other frames
        (the node's own, or frames for other nodes) are ignored without counting."""
        known = {m.frame_id for m in DB.messages}
        received = {m.frame_id for m in DB.messages if self.node in m.receivers}
        own = [m.frame_id for m in DB.messages if self.node in m.senders]
        strangers = [i for i in (0x000, 0x7FF, 0x101, self.message.frame_id + 1) if i not in known]
        others = [i for i in known - received]
        assert own and strangers and set(own) <= set(others)
        for n, frame_id in enumerate(strangers, 1):
            assert self.rx.feed(frame_id, self.make_frame(0), 0.0) == rx.UNKNOWN
            self.assert_only_counted(unknown=n)
        for frame_id in others:
            assert self.rx.feed(frame_id, self.make_frame(0), 0.0) == rx.NOT_FOR_US
            self.assert_only_counted(unknown=len(strangers))
        assert not self.rx.valid(self.message_name, 0.0)
        assert self.rx.slots[self.message.frame_id].accepted == 0


class CodecBuilt(RxCases):
    """Frames built with the Codec (raw values), protected with an explicit counter."""

    def make_frame(self, counter: int, **overrides) -> bytes:
        m = DB.get_message_by_name(self.message_name)
        values = {s.name: 0 for s in m.signals}
        values.update(overrides)
        _, payload = Codec(DB).encode(self.message_name, values, scaling=False)
        return bytes(e2e.protect(data_id(m), bytearray(payload), counter))


class TestWheelSpeedsRx(CodecBuilt):
    message_name, node = "WHEEL_SPEEDS", "ECU"
    value_signal, value_a, value_b = "WheelSpeedFront", 10_000, 65_535


class TestReferenceSlipRx(CodecBuilt):
    message_name, node = "REFERENCE_SLIP", "ECU"
    value_signal, value_a, value_b = "RefSlipRear", 9_175, 32_768


class TestValveCmdRx(CodecBuilt):
    message_name, node = "VALVE_CMD", "PLANT"
    value_signal, value_a, value_b = "DutyDumpFront", 0, 255


class TestBrakeDemandRx(RxCases):
    """Built by hand from the DBC layout (bytes 2..3 little-endian; PlantPeriod in bytes 4..5,
    zero up to byte 7, then the 12 SecOC bytes, zero without a key), independent of cantools."""

    message_name, node = "BRAKE_DEMAND", "ECU"
    value_signal, value_a, value_b = "BrakeDemand", 256, 1

    def make_frame(self, counter: int, **overrides) -> bytes:
        demand = overrides.pop("BrakeDemand", 0)
        period = overrides.pop("PlantPeriod", 0)
        assert not overrides
        frame = bytearray([0, counter & 0x0F, demand & 0xFF, demand >> 8, period & 0xFF,
                           period >> 8]) + bytes(14)
        frame[0] = e2e.crc8(2564, frame[1:e2e.PDU_BYTES])
        return bytes(frame)


# -- random frames ---------------------------------------------------------------------

NODES = ("ECU", "PLANT")


def _frames_for(node):
    received = [m for m in DB.messages if node in m.receivers]
    protected = [m.frame_id for m in received if data_id(m)]
    # weighted towards the node's own ids, the right DLC and (for protected ids) a valid
    # CRC, so that the counter checks and the held values are exercised, not only "unknown"
    ids = st.one_of(st.sampled_from(protected), st.sampled_from(protected),
                    st.sampled_from([m.frame_id for m in received]), st.integers(0, 0x7FF))
    lengths = {m.frame_id: m.length for m in received}

    @st.composite
    def frame(draw):
        frame_id = draw(ids)
        right = lengths.get(frame_id)
        dlc = draw(st.one_of(st.just(right), st.just(right), st.integers(0, 8))) if right \
            else draw(st.integers(0, 8))
        data = bytearray(draw(st.binary(min_size=dlc, max_size=dlc)))
        did = next((data_id(m) for m in received if m.frame_id == frame_id), 0)
        if did and len(data) >= 2 and draw(st.integers(0, 3)):
            data[1] = (data[1] & 0xF0) | draw(st.integers(0, 15))  # counter, 15 included
            data[0] = e2e.crc8(did, data[1:e2e.PDU_BYTES])  # a valid CRC, to reach the counter checks
        return frame_id, bytes(data)

    return st.lists(frame(), min_size=1, max_size=40)


@pytest.mark.parametrize("node", NODES)
def test_random_frames_are_never_acted_upon_unchecked(node):
    @settings(max_examples=150, deadline=None)
    @given(_frames_for(node), st.lists(st.floats(0.0, 0.05), min_size=40, max_size=40))
    def check(frames, gaps):
        v = rx.RxValidator(DB, node)
        held = {fid: list(slot.raw) for fid, slot in v.slots.items()}
        layouts = {fid: FastLayout(DB.get_message_by_frame_id(fid)) for fid in v.slots}
        t, dropped = 0.0, 0
        for (frame_id, data), gap in zip(frames, gaps):
            t += gap
            status = v.feed(frame_id, data, t)
            assert status in (e2e.OK, e2e.OKSOMELOST, rx.NOT_FOR_US) + rx.REASONS
            for slot in v.slots.values():
                v.valid(slot.name, t)
            if status in (e2e.OK, e2e.OKSOMELOST):
                slot = v.slots[frame_id]
                assert len(data) == slot.layout.length
                if slot.layout.data_id:
                    # the CRC covers the authentic PDU: 8, 12 or 20 bytes by message
                    assert e2e.crc_ok(slot.layout.data_id, data, slot.layout.authentic)
                    assert e2e.counter_of(data) < e2e.COUNTER_MODULO
                out = [0] * len(slot.raw)
                layouts[frame_id].decode_into(data, out)
                held[frame_id] = out
            elif status != rx.NOT_FOR_US:  # another node's frame is ignored, not counted
                dropped += 1
            # only the accepted frame's slot changes, and only to that frame's values
            assert {fid: s.raw for fid, s in v.slots.items()} == held
        not_frames = (rx.TIMEOUT, rx.LOST, rx.SUSPECT)  # counts of events, not of dropped frames
        assert sum(n for r, n in v.counts.items() if r not in not_frames) == dropped

    check()


@pytest.mark.parametrize("name", ["WHEEL_SPEEDS", "REFERENCE_SLIP", "BRAKE_DEMAND", "VALVE_CMD"])
def test_random_payloads_of_the_right_length_are_almost_all_dropped(name):
    """Junk of the right id and DLC passes only with the CRC's 1/256 and the counter's odds."""
    m = DB.get_message_by_name(name)
    node = sorted(m.receivers)[0]
    v = rx.RxValidator(DB, node)
    rng = random.Random(1234)
    n = 5000
    accepted = sum(v.feed(m.frame_id, rng.randbytes(m.length), k * 0.005) in (e2e.OK, e2e.OKSOMELOST)
                   for k in range(n))
    assert accepted < 0.005 * n, accepted
    assert v.counts[rx.CRC] > 0.98 * n


class TestCounterWindow:
    """Two senders on one identifier: the counter window (AUTOSAR E2E state machine in spirit)."""

    def setup_method(self) -> None:
        self.m = DB.get_message_by_name("WHEEL_SPEEDS")
        self.v = rx.RxValidator(DB, "ECU")
        self.codec = Codec()

    def frame(self, counter: int) -> bytes:
        f = bytearray(self.m.length)
        return bytes(e2e.protect(data_id(self.m), f, counter))

    def test_two_interleaved_counter_streams_make_the_message_invalid_and_it_recovers(self):
        t, anomalies = 0.0, 0
        for k in range(40):  # genuine counter k, spoofer k + 7: every frame breaks the sequence
            t += 0.005
            for c in (k, k + 7):
                status = self.v.feed(self.m.frame_id, self.frame(c % 15), t)
                anomalies += status in (rx.REPEATED, rx.WRONGSEQUENCE)
                # invalid exactly from the eighth anomaly on (all frames here are anomalies
                # after the first, so the window holds them all)
                assert self.v.valid("WHEEL_SPEEDS", t) == (anomalies < rx.MAX_COUNTER_ERRORS)
        assert not self.v.valid("WHEEL_SPEEDS", t) and self.v.counts[rx.SUSPECT] == 1
        t += 0.005  # the spoofer stops; the first genuine frame resynchronises the counter
        assert self.v.feed(self.m.frame_id, self.frame(40 % 15), t) == rx.WRONGSEQUENCE
        for k in range(41, 41 + rx.COUNTER_WINDOW):
            t += 0.005
            assert self.v.feed(self.m.frame_id, self.frame(k % 15), t) == e2e.OK
        assert self.v.valid("WHEEL_SPEEDS", t) and self.v.counts[rx.SUSPECT] == 1

    def test_isolated_repeats_do_not_trip_it(self):
        t = 0.0
        for k in range(200):  # every third frame repeated (far more than dup:0.05)
            t += 0.005
            self.v.feed(self.m.frame_id, self.frame(k % 15), t)
            if k % 3 == 0:
                assert self.v.feed(self.m.frame_id, self.frame(k % 15), t) == rx.REPEATED
            assert self.v.valid("WHEEL_SPEEDS", t)
        assert self.v.counts[rx.SUSPECT] == 0 and self.v.counts[rx.REPEATED] == 67


class TestPeek:
    """RxValidator.peek, what a node asks of the frame that closes a lockstep period before it
    receives it: the authenticity checks of feed (DLC, SecOC freshness and MAC, E2E CRC), and
    nothing counted or changed."""

    KEY = bytes(range(16))

    def setup_method(self) -> None:
        self.m = DB.get_message_by_name("WHEEL_SPEEDS")
        self.n = authentic_length(self.m)
        self.protector = secoc.Protector(self.KEY)
        self.v = rx.RxValidator(DB, "ECU", secoc.Verifier(self.KEY))

    def frame(self, counter: int, crc_flip: int = 0) -> bytes:
        """A secured WHEEL_SPEEDS (front speed 1234); crc_flip spoils its CRC under a valid MAC."""
        values = {s.name: 0 for s in self.m.signals} | {"WheelSpeedFront": 1234}
        _, payload = Codec(DB).encode("WHEEL_SPEEDS", values, scaling=False)
        pdu = e2e.protect(data_id(self.m), bytearray(payload[:self.n]), counter, self.n)
        pdu[0] ^= crc_flip
        return self.protector.protect(data_id(self.m), bytes(pdu))

    def front_speed(self, raw: list) -> int:
        return raw[self.v.by_name["WHEEL_SPEEDS"].index["WheelSpeedFront"]]

    def test_a_genuine_frame_gives_its_values_and_spends_nothing(self):
        f = self.frame(0)
        raw = self.v.peek(self.m.frame_id, f)
        assert raw is not None and self.front_speed(raw) == 1234
        assert self.v.peek(self.m.frame_id, f) == raw  # its freshness was not spent
        assert not any(self.v.counts.values())
        assert self.v.feed(self.m.frame_id, f, 0.005) == e2e.OK
        assert self.v.peek(self.m.frame_id, f) is None  # received: now it is a replay

    def test_a_wrong_mac_gives_none(self):
        f = self.frame(0)
        assert self.v.peek(self.m.frame_id, f[:-1] + bytes([f[-1] ^ 0x80])) is None

    def test_a_wrong_crc_under_a_valid_mac_gives_none(self):
        f = self.frame(0, crc_flip=1)
        assert self.v.peek(self.m.frame_id, f) is None
        assert self.v.feed(self.m.frame_id, f, 0.005) == rx.CRC  # SecOC passed it: the CRC is what failed

    @pytest.mark.parametrize("cut", [slice(0, 8), slice(0, 19), slice(0, 21)])
    def test_without_secoc_a_frame_of_another_length_gives_none(self, cut):
        """The authentic PDU alone, a byte short, or a byte long (zero appended): the CRC of
        bytes 0..7 holds in each, so only the DLC check refuses them."""
        f = self.frame(0) + bytes(1)
        plain = rx.RxValidator(DB, "ECU")
        assert plain.peek(self.m.frame_id, f[:20]) is not None
        assert plain.peek(self.m.frame_id, f[cut]) is None
