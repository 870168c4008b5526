"""The CAN database and the codec both processes share.

`load()` reads dbc/abs.dbc with cantools (the single source of truth).
`Codec` encodes physical values into protected frames (E2E Profile 1 where the
message has an E2EDataID) and decodes them, for the plant and the tools.
With a key the secured frames (E2EDataID > 0, CAN FD, 20 bytes or more) are
also authenticated (dbc/secoc.py): E2E over the authentic PDU (the frame less
the last 12 bytes: bytes 0..7 of a 20-byte frame), then the truncated
freshness value (4 bytes) and MAC (8 bytes); without one (--no-secoc, or a
third node that has no key) those 12 bytes are zero.
`FastLayout` is the ECU's receive path: the bit layout of each message
precomputed once into (start, mask, signed) triples, decoding raw integers
without cantools; tests/test_codec.py proves it equal to cantools' decode.
"""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import cantools

from dbc import e2e, secoc

DBC_PATH = Path(__file__).resolve().parent / "abs.dbc"
#: Bytes of the authentic PDU of a 20-byte secured frame (E2E CRC and counter, signals);
#: SecOC follows. A longer frame has a longer one (authentic_length).
AUTHENTIC_BYTES = 8
#: Signals written and read by dbc/secoc.py, not by the codec's signal layout.
SECOC_PREFIX = "SecOC"


@lru_cache(maxsize=4)
def load(path: str | None = None):
    """The cantools database (cached)."""
    return cantools.database.load_file(str(path or DBC_PATH))


def data_id(message) -> int:
    """The message's E2E Data ID (0: not protected)."""
    attr = message.dbc.attributes.get("E2EDataID") if message.dbc else None
    return int(attr.value) if attr is not None else 0


def secured(message) -> bool:
    """True if the message carries the SecOC fields (SecOCFreshness, SecOCMac)."""
    return any(s.name.startswith(SECOC_PREFIX) for s in message.signals)


def authentic_length(message) -> int:
    """Bytes of the message's authentic PDU: what E2E protects and SecOC authenticates (the
    frame less secoc.FD_PROFILE's 12 bytes if secured, the whole frame if not)."""
    return message.length - secoc.FD_PROFILE.overhead if secured(message) else message.length


class Codec:
    """Encode and decode frames by message name, with E2E protection on the control path and,
    given a key (16 bytes), SecOC authentication of the secured messages (dbc/secoc.py)."""

    def __init__(self, db=None, key: bytes | None = None) -> None:
        self.db = db or load()
        self.sender = e2e.E2ESender()
        self.protector = secoc.Protector(key) if key is not None else None
        self.by_name = {m.name: m for m in self.db.messages}
        self.by_id = {m.frame_id: m for m in self.db.messages}
        self._secured = {m.frame_id for m in self.db.messages if secured(m)}
        self._packers = packers(self.db)
        self._data_ids = {m.name: data_id(m) for m in self.db.messages}
        # name -> (message, data ID, secured, raw packer or None, authentic PDU bytes): one
        # look-up per frame
        self._plan = {m.name: (m, self._data_ids[m.name], m.frame_id in self._secured,
                               self._packers.get(m.frame_id), authentic_length(m))
                      for m in self.db.messages}

    def encode(self, name: str, signals: dict, scaling: bool = True) -> tuple[int, bytes]:
        """(frame id, payload) with CRC and counter filled in for protected messages."""
        m, did, is_secured, packer, n = self._plan[name]
        packed = packer.pack(signals) if packer is not None and not scaling else None
        if packed is None:  # cantools, with CRC, counter and SecOC fields 0 unless given
            packed = self._encode_cantools(m, signals, did, is_secured, scaling)
        payload = bytearray(packed)
        if is_secured:
            pdu = self.sender.protect(m.frame_id, did, payload[:n], n)
            if self.protector is None:  # --no-secoc, or a node without the key: zeros
                return m.frame_id, bytes(pdu) + bytes(len(payload) - n)
            return m.frame_id, self.protector.protect(did, bytes(pdu))
        if did:
            self.sender.protect(m.frame_id, did, payload, n)
        return m.frame_id, bytes(payload)

    @staticmethod
    def _encode_cantools(m, signals: dict, did: int, is_secured: bool, scaling: bool) -> bytes:
        """cantools' strict encode, the protection fields defaulting to 0."""
        values = dict(signals)
        if did:
            values.setdefault("CRC", 0)
            values.setdefault("AliveCounter", 0)
        if is_secured:
            values.setdefault("SecOCFreshness", 0)
            values.setdefault("SecOCMac", 0)
        return m.encode(values, scaling=scaling, strict=True)

    def decode(self, frame_id: int, data: bytes, scaling: bool = True) -> dict:
        """Signals of a frame by id (cantools; no validation)."""
        return self.by_id[frame_id].decode(bytes(data), scaling=scaling, decode_choices=False)


#: Fields Codec.encode sets to 0 when not given: E2E ones (a message with a Data ID) and SecOC
E2E_FIELDS = ("CRC", "AliveCounter")
SECOC_FIELDS = ("SecOCFreshness", "SecOCMac")


class RawPacker:
    """cantools' strict raw encode (scaling=False) of one message, precomputed: each signal's
    (name, start, mask, lowest, highest accepted raw value), the range found once by asking
    cantools' own check (Message._assert_signal_values_valid) for the boundaries, so a value
    passes here exactly when cantools would accept it. `pack` returns None for anything it
    does not cover (a missing or extra signal, a non-int value, a value out of range, a
    big-endian signal (the SecOC fields) other than 0); the
    caller then asks cantools, which encodes or raises as before (tests/test_codec.py)."""

    def __init__(self, message) -> None:
        self.length = message.length
        self.optional = frozenset((E2E_FIELDS if data_id(message) else ())
                                  + (SECOC_FIELDS if secured(message) else ()))
        fields, zeros = [], []
        for s in message.signals:
            lo_hi = _accepted_raw_range(message, s)
            if lo_hi is None:
                raise ValueError(f"{message.name}.{s.name}: no accepted raw range")
            if s.byte_order == "little_endian":
                fields.append((s.name, s.start, (1 << s.length) - 1) + lo_hi)
            elif lo_hi[0] <= 0 <= lo_hi[1]:
                zeros.append(s.name)  # big-endian (the SecOC fields): only 0 here
            else:
                raise ValueError(f"{message.name}.{s.name}: 0 not accepted")
        self.fields = tuple(fields)
        self.zeros = tuple(zeros)
        self.count = len(fields) + len(zeros)
        # name -> (start, mask, lo, hi); a zero-only field packs nothing and accepts only 0
        self._by_name = {name: rest for name, *rest in fields}
        self._by_name.update({name: (0, 0, 0, 0) for name in zeros})
        self._required = frozenset(self._by_name) - self.optional

    def pack(self, values: dict) -> bytes | None:
        """The payload for raw int `values` (every signal, no other; the protection fields
        CRC, AliveCounter and the SecOC ones may be left out: 0), or None (ask cantools)."""
        by_name = self._by_name
        word = 0
        for name, v in values.items():
            field = by_name.get(name)
            if field is None or type(v) is not int:  # a name the message does not have, None
                return None
            start, mask, lo, hi = field
            if not lo <= v <= hi:
                return None
            word |= (v & mask) << start
        # every name is the message's and given once: all there, or the missing ones optional
        if len(values) != self.count and not self._required <= values.keys():
            return None
        return word.to_bytes(self.length, "little")


def _accepted_raw_range(message, sig) -> tuple[int, int] | None:
    """[lo, hi]: the raw values of `sig` that fit its bits and pass cantools' range check
    (an interval: the check compares raw * scale + offset against minimum and maximum)."""
    type_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
    type_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1

    def ok(raw: int) -> bool:
        try:
            message._assert_signal_values_valid({sig.name: raw}, scaling=False)
        except Exception:  # cantools' EncodeError
            return False
        return True

    candidates = [0, type_lo, type_hi, (type_lo + type_hi) // 2]
    for bound in (sig.minimum, sig.maximum):
        if bound is not None and sig.scale:
            r = round((bound - sig.offset) / sig.scale)
            candidates += [r - 1, r, r + 1]
    inside = next((c for c in candidates if type_lo <= c <= type_hi and ok(c)), None)
    if inside is None:
        return None
    lo, hi = type_lo, inside  # smallest accepted: ok(hi) holds, find the first ok in [lo, hi]
    while lo < hi:
        mid = (lo + hi) // 2
        if ok(mid):
            hi = mid
        else:
            lo = mid + 1
    first = lo
    lo, hi = inside, type_hi  # largest accepted
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if ok(mid):
            lo = mid
        else:
            hi = mid - 1
    return first, lo


def _choices_inside(message, name: str, lo: int, hi: int) -> bool:
    """True if every value-table entry of the signal lies in [lo, hi] (cantools skips the
    range check for them: outside, the accepted values would not be one interval)."""
    choices = message.get_signal_by_name(name).conversion.choices or {}
    return all(lo <= int(k) <= hi for k in choices)


@lru_cache(maxsize=4)
def _packers_of(db_id: int, db) -> dict:
    out = {}
    for m in db.messages:
        simple = (not m.is_container and not m.is_multiplexed()
                  and all(not s.is_float and s.multiplexer_ids is None for s in m.signals))
        if simple:
            try:
                packer = RawPacker(m)
            except ValueError:  # a layout the fast path does not cover: cantools encodes it
                continue
            if all(_choices_inside(m, name, lo, hi) for name, _, _, lo, hi in packer.fields):
                out[m.frame_id] = packer
    return out


def packers(db) -> dict:
    """frame id -> RawPacker of every message the raw fast path covers (built once per db)."""
    return _packers_of(id(db), db)


class FastLayout:
    """Precomputed bit layout of little-endian signals: raw integer decode without cantools
    (the SecOC signals are dbc/secoc.py's: left out; `secured` says they are there)."""

    def __init__(self, message) -> None:
        self.frame_id = message.frame_id
        self.length = message.length
        self.data_id = data_id(message)
        self.secured = secured(message)
        self.authentic = authentic_length(message)
        signals = [s for s in message.signals if not s.name.startswith(SECOC_PREFIX)]
        self.names = tuple(s.name for s in signals)
        self.fields = tuple((s.start, (1 << s.length) - 1, s.is_signed, 1 << (s.length - 1))
                            for s in signals)
        for s in signals:
            if s.byte_order != "little_endian":
                raise ValueError(f"{message.name}.{s.name}: only little-endian signals are laid out")

    def decode_into(self, data: bytes, out: list) -> None:
        """Raw signal values, in `names` order, into the preallocated list `out`."""
        word = int.from_bytes(data, "little")
        for i, (start, mask, signed, sign_bit) in enumerate(self.fields):
            v = (word >> start) & mask
            if signed and v & sign_bit:
                v -= mask + 1
            out[i] = v
