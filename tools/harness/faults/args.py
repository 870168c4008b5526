"""The arguments of a --fault spec: numbers, seconds, probabilities, rates and time windows.

Every reader takes the spec (already shortened for quoting) and raises FaultError with
one line naming the argument and what is wrong with it. Numbers are ASCII decimals
(ecu/numbers.py), the same parser every process uses.
"""
from __future__ import annotations

import math

from ecu.numbers import decimal, names_infinity, whole

#: Whole numbers (counts, periods) are at most this many digits.
MAX_DIGITS = 12
MAX_RATE = 1_000_000.0  # frames/s


class FaultError(ValueError):
    """A --fault argument that cannot be used; the message says why."""


def num(x: float) -> str:
    """The shortest text that reads back as x ('2' for 2.0, '0.3000001')."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def number(text: str, spec: str, what: str, ok, expected: str) -> float:
    """float(text) if it is an ASCII decimal, finite and ok(value); FaultError naming `what` otherwise."""
    if names_infinity(text):
        raise FaultError(f"{spec}: {what} must be finite, got {text!r}")
    x = decimal(text)
    if x is None:
        raise FaultError(f"{spec}: {what} must be a number, got {text[:20]!r}"
                         + ("..." if len(text) > 20 else ""))
    if not (math.isfinite(x) and ok(x)):
        raise FaultError(f"{spec}: {what} must be {expected}, got {text!r}")
    return x


def whole_number(text: str, spec: str, message: str) -> int:
    """int(text) for ASCII digits, at most MAX_DIGITS of them, >= 1; FaultError(message) otherwise."""
    n = whole(text, MAX_DIGITS)
    if n is None or n < 1:
        raise FaultError(f"{spec}: {message}")
    return n


def seconds(text: str, spec: str, what: str) -> float:
    """A time in s, >= 0."""
    return number(text, spec, what, lambda t: t >= 0.0, "a finite number >= 0 (s)")


def probability(text: str, spec: str) -> float:
    """A probability in [0, 1]."""
    return number(text, spec, "the probability", lambda p: 0.0 <= p <= 1.0, "in [0, 1]")


def rate(text: str, spec: str) -> float:
    """A frame rate in (0, MAX_RATE] frames/s."""
    return number(text, spec, "RATE", lambda r: 0.0 < r <= MAX_RATE, f"in (0, {MAX_RATE:g}] frames/s")


def window(args: list[str], spec: str) -> tuple[float, float]:
    """[START[:DURATION]] in s; DURATION 0: to the end of the run."""
    start = seconds(args[0], spec, "START") if args else 0.0
    dur = seconds(args[1], spec, "DURATION") if len(args) > 1 else 0.0
    if len(args) > 1 and dur <= 0:
        raise FaultError(f"{spec}: START must be >= 0 and DURATION > 0")
    return start, dur
