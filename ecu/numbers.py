"""Numbers a user types (fault specs, command-line options, --ecu-set values): ASCII only.

One parser for every process: it lives in ecu/ because the ECU's own
`--ecu-set` parser (ecu/settings.py) needs it and ecu/ imports no tools/;
tools/harness/faults/ and tools/harness/proc.py use the same one. Pure (re only).

Python's float() and int() also take other scripts' digits ('１', '٣'), words
('nan', 'infinity') and underscores; a typed number here is plain ASCII
decimal notation, and a whole number has a bounded count of digits (int() of
5000 digits raises, of 4000 takes a while).
"""
from __future__ import annotations

import re

#: [+-]digits[.digits][e[+-]digits] in ASCII.
DECIMAL = re.compile(r"[+-]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][+-]?[0-9]+)?", re.ASCII)
#: Longest decimal text taken (beyond it a typo, not a number).
MAX_DECIMAL_CHARS = 64


def decimal(text: str) -> float | None:
    """float(text) if text is an ASCII decimal of at most MAX_DECIMAL_CHARS, else None.

    The result may be infinite ('1e999'); the caller checks the range."""
    if len(text) > MAX_DECIMAL_CHARS or not DECIMAL.fullmatch(text):
        return None
    return float(text)


def whole(text: str, max_digits: int, signed: bool = False) -> int | None:
    """int(text) if text is ASCII digits (with a sign if `signed`), at most max_digits, else None."""
    sign = "[+-]?" if signed else ""
    if not re.fullmatch(f"{sign}[0-9]{{1,{max_digits}}}", text, re.ASCII):
        return None
    return int(text)


def names_infinity(text: str) -> bool:
    """Whether text spells nan or infinity, as float() would take it (for a 'must be finite')."""
    return text.strip().lstrip("+-").lower() in ("nan", "inf", "infinity")
