"""Frames as plain integers: SocketCAN's can_id convention and the worst-case frame length.

A received frame is handled as (can_id, payload) everywhere behind the bus,
with the flags of Linux's <linux/can.h> in the top bits of can_id: a 29-bit
identifier has EFF_FLAG set, a remote frame RTR_FLAG, an error frame
ERR_FLAG. The DBC's identifiers are all 11-bit data frames, so a flagged
can_id never matches one of them: an extended frame 0x100 is not
WHEEL_SPEEDS.
"""
from __future__ import annotations

EFF_FLAG = 0x80000000  # extended (29-bit) identifier
RTR_FLAG = 0x40000000  # remote transmission request
ERR_FLAG = 0x20000000  # error frame
SFF_MASK = 0x000007FF
EFF_MASK = 0x1FFFFFFF
#: Classic CAN: at most 8 data bytes.
MAX_DLC = 8


def make_can_id(arbitration_id: int, extended: bool = False, remote: bool = False,
                error: bool = False) -> int:
    """The SocketCAN can_id of a frame's identifier and flags."""
    return (arbitration_id | (EFF_FLAG if extended else 0) | (RTR_FLAG if remote else 0)
            | (ERR_FLAG if error else 0))


def split_can_id(can_id: int) -> tuple[int, bool, bool, bool]:
    """(arbitration id, extended, remote, error) of a can_id."""
    ext = bool(can_id & EFF_FLAG)
    return (can_id & (EFF_MASK if ext else SFF_MASK), ext, bool(can_id & RTR_FLAG),
            bool(can_id & ERR_FLAG))


def frame_bits(dlc: int, extended: bool = False) -> int:
    """Worst-case bits of a classic frame with dlc data bytes, stuffing and interframe space
    included (Davis et al. 2007: 55 + 10 dlc for 11-bit, 80 + 10 dlc for 29-bit identifiers)."""
    if isinstance(dlc, bool) or not isinstance(dlc, int) or not 0 <= dlc <= MAX_DLC:
        raise ValueError(f"dlc must be an integer 0..{MAX_DLC} (classic CAN), got {dlc!r}")
    return (80 if extended else 55) + 10 * dlc
