"""Raw <-> physical conversion of every signal, built once from the DBC (cantools).

The DBC is the only source of scaling: each `SignalScale` takes its factor,
offset and range from the cantools signal, and its clamp from the DBC's
minimum .. maximum intersected with the raw type's range. Nothing here
types a factor; `SI_PER_UNIT` only says how many SI units one DBC unit is
(1 bar = 1e5 Pa), so the plant can hand over its SI values as they are.

    sig = signal("WHEEL_SPEEDS", "WheelSpeedFront")
    sig.to_raw(12.3) -> 1230      sig.to_phys(1230) -> 12.3 (rad/s)
    signal("PLANT_TRUTH_A", "PressureFront").to_raw_si(1.5e6) -> 1500 (0.01 bar)

The conversions reproduce cantools' arithmetic: (x - offset) / scale,
rounded half to even, and raw * scale + offset. `fraction` is raw / raw_max
for signals whose physical range is [0, 1] over 0 .. raw_max (the valve
duties: 1/255 steps), correctly rounded (raw * 0.00392156862745098 is off
by one ulp for 24 of the 256 duties). `from_q` converts a firmware Q value
into the raw unit by integer arithmetic only (a multiply and a shift with
round half to even), exact where the DBC's scale is a power of two over an
integer (1 bar/s, 2 bar/s, 0.01 bar, 2^-15).
"""
from __future__ import annotations

from fractions import Fraction
from functools import lru_cache

from dbc.codec import load

#: SI units per DBC unit ("" and the SI units themselves: 1)
SI_PER_UNIT = {"bar": 1.0e5, "bar/s": 1.0e5, "us": 1.0e-6}


def round_shift(x: int, shift: int) -> int:
    """round(x / 2^shift), ties to even (as Python's round on the exact quotient); integers only."""
    if shift <= 0:
        return x << -shift
    return (x + (1 << (shift - 1)) - 1 + ((x >> shift) & 1)) >> shift


class SignalScale:
    """Scale, offset and clamp of one DBC signal (physical in the DBC's unit; `_si`: SI)."""

    __slots__ = ("name", "scale", "offset", "unit", "si", "scale_si", "offset_si", "raw_min",
                 "raw_max", "mask", "_ratio")

    def __init__(self, sig) -> None:
        self.name = sig.name
        self.scale = sig.scale
        self.offset = sig.offset
        self.unit = sig.unit or ""
        self.si = SI_PER_UNIT.get(self.unit, 1)
        self.scale_si = self.scale * self.si
        self.offset_si = self.offset * self.si
        type_lo = -(1 << (sig.length - 1)) if sig.is_signed else 0
        type_hi = (1 << (sig.length - 1)) - 1 if sig.is_signed else (1 << sig.length) - 1
        lo = type_lo if sig.minimum is None else round((sig.minimum - self.offset) / self.scale)
        hi = type_hi if sig.maximum is None else round((sig.maximum - self.offset) / self.scale)
        if self.scale < 0:
            lo, hi = hi, lo
        self.raw_min = max(type_lo, lo)
        self.raw_max = min(type_hi, hi)
        self.mask = (1 << sig.length) - 1
        self._ratio = Fraction(self.scale).limit_denominator(1 << 20)

    def clamp(self, raw: int) -> int:
        """raw saturated to the signal's range (DBC min .. max within the raw type)."""
        return self.raw_min if raw < self.raw_min else self.raw_max if raw > self.raw_max else raw

    def wrap(self, n: int) -> int:
        """n modulo the raw type (a rolling counter)."""
        return n & self.mask

    def to_raw(self, phys: float) -> int:
        """Physical value (DBC unit) -> raw integer: (phys - offset) / scale, rounded, clamped."""
        return self.clamp(round((phys - self.offset) / self.scale))

    def to_raw_si(self, x: float) -> int:
        """SI value -> raw integer, in one division by the scale in SI units."""
        return self.clamp(round((x - self.offset_si) / self.scale_si))

    def to_phys(self, raw: int) -> float:
        """raw -> physical value (DBC unit): raw * scale + offset, as cantools decodes."""
        return raw * self.scale + self.offset

    def to_si(self, raw: int) -> float:
        """raw -> SI value: raw * scale * SI_PER_UNIT + offset."""
        return raw * self.scale_si + self.offset_si

    def fraction(self, raw: int) -> float:
        """raw / raw_max of a signal with the physical range [0, 1] (the valve duties), exact at
        both ends and correctly rounded in between."""
        if self.raw_min != 0 or self.to_phys(self.raw_max) != 1.0 or self.offset != 0:
            raise ValueError(f"{self.name}: not a 0..1 signal")
        return raw / self.raw_max

    def from_q(self, shift: int):
        """A converter x (Q`shift` in the DBC unit) -> raw, integers only, clamped.

        The DBC scale must be 2^k / m (m, k integers): raw = round(x m / 2^(shift + k))."""
        num, den = self._ratio.numerator, self._ratio.denominator
        k = num.bit_length() - 1
        if num != 1 << k or self.offset != 0:
            raise ValueError(f"{self.name}: scale {self.scale} is not 2^k / m")
        total = shift + k
        clamp = self.clamp
        if den == 1:
            return lambda x: clamp(round_shift(x, total))
        return lambda x: clamp(round_shift(x * den, total))


@lru_cache(maxsize=None)
def signal(message: str, name: str, path: str | None = None) -> SignalScale:
    """The scale of one signal of the DBC (built once per signal)."""
    return SignalScale(load(path).get_message_by_name(message).get_signal_by_name(name))


def message_signals(message: str, db=None) -> dict[str, SignalScale]:
    """{signal name: SignalScale} of one message of `db` (default: dbc/abs.dbc)."""
    m = (db or load()).get_message_by_name(message)
    return {s.name: SignalScale(s) for s in m.signals}
