"""dbc/codec.py: the ECU's precomputed FastLayout decodes exactly as cantools does,
and the Codec's encode/decode round trip holds within half an LSB with strict ranges."""
from __future__ import annotations

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from dbc import e2e
from dbc.codec import Codec, FastLayout, data_id, load

DB = load()
MESSAGES = DB.messages
#: the signals the codec fills in itself: E2E, and SecOC (dbc/secoc.py; zero without a key)
E2E_SIGNALS = {"CRC", "AliveCounter", "SecOCFreshness", "SecOCMac"}
SECOC_SIGNALS = {"SecOCFreshness", "SecOCMac"}


def _laid_out(m):
    """The signals FastLayout decodes: all but the SecOC ones (dbc/secoc.py reads those)."""
    return [s for s in m.signals if s.name not in SECOC_SIGNALS]


def _ids(messages):
    return [m.name for m in messages]


def _raw_limits(s):
    if s.is_signed:
        return -(1 << (s.length - 1)), (1 << (s.length - 1)) - 1
    return 0, (1 << s.length) - 1


def _signal_corners(m):
    """Each signal alone at its raw minimum and maximum (one sign bit set), rest zero / ones."""
    full = (1 << (8 * m.length)) - 1
    for s in _laid_out(m):  # little-endian: start bit = position in the little-endian word
        field = ((1 << s.length) - 1) << s.start
        for raw in _raw_limits(s):
            word = (raw & ((1 << s.length) - 1)) << s.start
            yield word.to_bytes(m.length, "little")
            yield (word | (full & ~field)).to_bytes(m.length, "little")


def _payload(m):
    """Any payload of the message's length, dense at the all-zero / all-one / sign-bit corners."""
    n = m.length
    corners = [bytes(n), b"\xff" * n, b"\x80" * n, b"\x7f" * n, b"\x55" * n, b"\xaa" * n,
               *_signal_corners(m)]
    return st.one_of(st.sampled_from(corners), st.binary(min_size=n, max_size=n))


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_fast_layout_equals_cantools_raw_decode(m):
    layout = FastLayout(m)
    assert layout.names == tuple(s.name for s in _laid_out(m))
    assert (layout.frame_id, layout.length, layout.data_id) == (m.frame_id, m.length, data_id(m))
    out = [None] * len(layout.names)

    @settings(max_examples=150, deadline=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture])
    @given(_payload(m))
    def check(data):
        layout.decode_into(data, out)
        expected = m.decode(data, scaling=False, decode_choices=False)
        assert dict(zip(layout.names, out)) == {k: v for k, v in expected.items()
                                                 if k not in SECOC_SIGNALS}
        assert all(type(v) is int for v in out)

    check()


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_fast_layout_sign_extends_each_signal(m):
    """Each signal alone at its raw minimum and maximum, the rest of the frame zero."""
    layout = FastLayout(m)
    out = [None] * len(layout.names)
    for i, s in enumerate(_laid_out(m)):
        for raw in _raw_limits(s):
            word = (raw & ((1 << s.length) - 1)) << s.start
            layout.decode_into(word.to_bytes(m.length, "little"), out)
            assert out[i] == raw, (s.name, raw)
            assert all(v == 0 for j, v in enumerate(out) if j != i)


def _physical_range(s):
    """The DBC range intersected with what the raw integer can carry."""
    lo, hi = _raw_limits(s)
    raw_lo, raw_hi = lo * s.scale + s.offset, hi * s.scale + s.offset
    lo_f = raw_lo if s.minimum is None else max(s.minimum, raw_lo)
    hi_f = raw_hi if s.maximum is None else min(s.maximum, raw_hi)
    return lo_f, hi_f


def _physical_values(m):
    fields = {}
    for s in m.signals:
        if data_id(m) and s.name in E2E_SIGNALS:
            continue  # the codec fills these in
        lo, hi = _physical_range(s)
        fields[s.name] = st.one_of(st.sampled_from([lo, hi, (lo + hi) / 2]),
                                   st.floats(lo, hi, allow_nan=False, allow_infinity=False))
    return st.fixed_dictionaries(fields)


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_encode_decode_round_trip_within_half_an_lsb(m):
    codec = Codec(DB)
    did = data_id(m)
    counter = [0]

    @settings(max_examples=100, deadline=None)
    @given(_physical_values(m))
    def check(values):
        frame_id, payload = codec.encode(m.name, values)
        assert frame_id == m.frame_id and len(payload) == m.length
        decoded = codec.decode(frame_id, payload)
        for name, v in values.items():
            s = m.get_signal_by_name(name)
            assert abs(decoded[name] - v) <= 0.5 * s.scale * (1 + 1e-9), (name, v, decoded[name])
        if did:
            n = m.length - 12  # the authentic PDU; no key: the 12 SecOC bytes zero
            assert e2e.crc_ok(did, payload[:n], n)
            assert payload[n:] == bytes(12)
            assert decoded["AliveCounter"] == e2e.counter_of(payload) == counter[0]
            assert decoded["CRC"] == payload[0]
            counter[0] = (counter[0] + 1) % e2e.COUNTER_MODULO

    check()


@pytest.mark.parametrize("m", MESSAGES, ids=_ids(MESSAGES))
def test_encode_rejects_out_of_range_values(m):
    codec = Codec(DB)
    base = {s.name: _physical_range(s)[0] for s in m.signals
            if not (data_id(m) and s.name in E2E_SIGNALS)}
    codec.encode(m.name, base)  # the base itself is legal
    for s in m.signals:
        if s.name not in base:
            continue
        for bad in (s.minimum - s.scale if s.minimum is not None else None,
                    s.maximum + s.scale if s.maximum is not None else None):
            if bad is None:
                continue
            with pytest.raises(Exception):
                codec.encode(m.name, {**base, s.name: bad})


@given(st.sampled_from([m for m in MESSAGES if data_id(m)]), st.data())
@settings(max_examples=100, deadline=None)
def test_encode_rejects_values_just_above_the_maximum(m, data):
    """Including values between the maximum and the next raw step."""
    codec = Codec(DB)
    # signals with a value table are left out: cantools skips the range check of a physical
    # value there (it may be a choice name); their raw ranges are checked by
    # test_raw_fast_path_encodes_as_cantools_or_falls_back
    s = data.draw(st.sampled_from([s for s in m.signals if s.name not in E2E_SIGNALS
                                   and not s.conversion.choices]))
    # cantools tolerates 1e-6 LSB beyond the limits (float noise); anything further is out
    over = data.draw(st.floats(s.maximum + 1e-5 * s.scale, s.maximum + 100 * s.scale,
                               allow_nan=False))
    values = {x.name: 0 for x in m.signals if x.name not in E2E_SIGNALS}
    with pytest.raises(Exception):
        codec.encode(m.name, {**values, s.name: over})


@pytest.mark.parametrize("m", [m for m in MESSAGES if data_id(m)], ids=_ids(
    [m for m in MESSAGES if data_id(m)]))
def test_encode_rejects_an_alive_counter_of_15(m):
    values = {s.name: 0 for s in m.signals if s.name not in E2E_SIGNALS}
    with pytest.raises(Exception):
        Codec(DB).encode(m.name, {**values, "AliveCounter": 15})


@example("REFERENCE_SLIP", 32768)
@example("BRAKE_DEMAND", 256)
@given(st.sampled_from(["REFERENCE_SLIP", "BRAKE_DEMAND"]), st.integers(0, 0xFFFF))
def test_raw_encode_is_range_checked_too(name, raw):
    """The nodes encode raw (scaling=False); strict mode still enforces the physical range."""
    m = DB.get_message_by_name(name)
    values = {s.name: raw for s in m.signals if s.name not in E2E_SIGNALS}
    in_range = all(raw * s.scale <= s.maximum for s in m.signals if s.name in values)
    codec = Codec(DB)
    if in_range:
        _, payload = codec.encode(name, values, scaling=False)
        decoded = codec.decode(m.frame_id, payload, scaling=False)
        assert all(decoded[k] == raw for k in values)
    else:
        with pytest.raises(Exception):
            codec.encode(name, values, scaling=False)


def test_raw_fast_path_encodes_as_cantools_or_falls_back():
    """dbc/codec.py RawPacker: for raw values in and out of every signal's range, the fast
    path gives cantools' bytes, or None where cantools is asked (and may raise)."""
    import random

    from dbc.codec import load, packers

    db = load()
    table = packers(db)
    assert {m.frame_id for m in db.messages} == set(table)  # the whole DBC is covered
    rnd = random.Random(11)
    fast = 0
    for m in db.messages:
        p = table[m.frame_id]
        for _ in range(1500):
            values = {}
            for s in m.signals:
                lo = -(1 << (s.length - 1)) if s.is_signed else 0
                hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
                values[s.name] = rnd.choice([lo, hi, lo - 1, hi + 1, 0, 1, rnd.randint(lo, hi)])
            for name in p.zeros:
                values[name] = 0 if rnd.random() < 0.8 else values[name]
            try:
                want = m.encode(values, scaling=False, strict=True)
            except Exception:  # noqa: BLE001 - cantools refuses: the fast path must not encode
                want = None
            got = p.pack(values)
            if got is not None:
                assert got == want, (m.name, values)
                fast += 1
    assert fast > 1000
    with pytest.raises(Exception):  # an unknown signal still reaches cantools' error
        Codec(db).encode("ECU_DIAG", {"Mode": 0, "Bogus": 1}, scaling=False)
