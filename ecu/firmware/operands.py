"""Integer operands of the firmware's numpy calls, as read-only 0-d int64 arrays made once.

numpy converts a Python int operand of a ufunc to an array on every call; a 0-d int64
array skips that (np.add of a (2, 25) int64 array and an int: 0.6-0.7 us, and a 0-d
array: 0.3 us, on this project's bench machine; docs/BENCHMARKS.md). The values are the
same integers, so every result is bit-identical.
"""
from __future__ import annotations

import numpy as np

from ecu.firmware.qformat import Q15_SHIFT


def operand(x: int) -> np.ndarray:
    """x as a read-only 0-d int64 array (init time: allocates)."""
    a = np.array(x, dtype=np.int64)
    a.setflags(write=False)
    return a


SHIFT_Q15 = operand(Q15_SHIFT)  # >> 15
ROUND_Q15 = operand(1 << (Q15_SHIFT - 1))  # rounding term of a >> 15
SHIFT_Q30 = operand(30)  # >> 30
ROUND_Q30 = operand(1 << 29)  # rounding term of a >> 30
