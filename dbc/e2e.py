"""AUTOSAR E2E Profile 1 protection of the control-path frames (CRC-8 SAE J1850 and a
4-bit alive counter), with crccheck computing the CRC.

Layout (dbc/abs.dbc): CRC in byte 0, counter 0..14 in the low nibble of byte 1.
CRC-8 with polynomial 0x1D, start value 0x00, no final XOR, over the Data ID
(low byte, then high byte: DataIDMode BOTH) and then bytes 1..DLC-1.

The protected PDU is the first `length` bytes (PDU_BYTES = 8 unless a message
says otherwise): in a secured CAN FD frame that is the authentic PDU (the
frame less the 12 SecOC bytes: 8 of a 20-byte frame, 12 of a 24-byte one,
dbc/codec.py `authentic_length`), and the SecOC freshness value and MAC that
follow are dbc/secoc.py's (the CRC covers bytes 1..length-1 only). Profile 1
protects up to 30 bytes.

Receiver statuses as in AUTOSAR: OK, REPEATED (same counter), OKSOMELOST
(a gap of up to MAX_DELTA_COUNTER), WRONGSEQUENCE (a larger gap), WRONGCRC.
"""
from __future__ import annotations

from crccheck.crc import Crc

COUNTER_MODULO = 15  # Profile 1 counts 0..14
MAX_DELTA_COUNTER = 6  # up to five lost frames in a row are still OKSOMELOST (see rx.TIMEOUT_PERIODS)

OK, REPEATED, OKSOMELOST, WRONGSEQUENCE, WRONGCRC = "OK", "REPEATED", "OKSOMELOST", \
    "WRONGSEQUENCE", "WRONGCRC"

#: Bytes of the E2E-protected PDU (CRC in byte 0) by default: the authentic PDU of a
#: 20-byte secured frame.
PDU_BYTES = 8
#: The longest PDU Profile 1 protects (240 data bits).
MAX_PDU_BYTES = 30

_CRC8_J1850_ZERO = Crc(8, 0x1D, initvalue=0x00, xor_output=0x00)


def _crc8_table() -> tuple[int, ...]:
    """The byte-wise table of CRC-8 polynomial 0x1D (MSB first, no reflection), from
    crccheck itself: entry b is the CRC of the single byte b with start value 0."""
    return tuple(_CRC8_J1850_ZERO.calc(bytes((b,))) for b in range(256))


_TABLE = _crc8_table()


def crc8(data_id: int, body: bytes) -> int:
    """Profile 1 CRC over the Data ID (low, high) and `body` (the frame without byte 0).

    Table-driven (crc = T[crc ^ byte] per byte, start 0, no final XOR): the same values as
    crccheck's Crc(8, 0x1D) (tests/test_e2e.py compares them), at a fraction of its cost."""
    t = _TABLE
    crc = t[data_id & 0xFF]
    crc = t[crc ^ ((data_id >> 8) & 0xFF)]
    for b in body:
        crc = t[crc ^ b]
    return crc


def protect(data_id: int, frame: bytearray, counter: int, length: int = PDU_BYTES) -> bytearray:
    """Write the counter into byte 1's low nibble and the CRC (of bytes 1..length-1) into
    byte 0, in place."""
    frame[1] = (frame[1] & 0xF0) | (counter % COUNTER_MODULO)
    frame[0] = crc8(data_id, frame[1:length])
    return frame


def counter_of(frame: bytes) -> int:
    """The alive counter of a protected frame."""
    return frame[1] & 0x0F


def crc_ok(data_id: int, frame: bytes, length: int = PDU_BYTES) -> bool:
    """True if byte 0 holds the Profile 1 CRC of bytes 1..length-1 (of the rest, if shorter)."""
    return len(frame) >= 2 and frame[0] == crc8(data_id, frame[1:length])


def counter_status(last: int | None, counter: int) -> str:
    """OK / OKSOMELOST / REPEATED / WRONGSEQUENCE of a counter after `last` (None: first)."""
    if counter >= COUNTER_MODULO:
        return WRONGSEQUENCE
    if last is None:
        return OK
    delta = (counter - last) % COUNTER_MODULO
    if delta == 0:
        return REPEATED
    if delta == 1:
        return OK
    if delta <= MAX_DELTA_COUNTER:
        return OKSOMELOST
    return WRONGSEQUENCE


class E2ESender:
    """The sender side: one alive counter per message, incremented per frame sent."""

    def __init__(self) -> None:
        self.counters: dict[int, int] = {}

    def protect(self, frame_id: int, data_id: int, frame: bytearray,
                length: int = PDU_BYTES) -> bytearray:
        """Protect the next frame of frame_id in place: its counter, then the CRC."""
        c = self.counters.get(frame_id, -1) + 1
        self.counters[frame_id] = c % COUNTER_MODULO
        return protect(data_id, frame, self.counters[frame_id], length)
