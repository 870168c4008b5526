"""The kinds the injector applies on the link: lost, repeated, reordered, damaged and late frames.

Each is one class: its syntax and help, its parse and its effect at one stage of
the injector (injector.py: FRAME, ORDER, PERIOD). The chances are drawn from the
sender's seeded stream in the order the faults are given.
"""
from __future__ import annotations

from dataclasses import dataclass

from tools.harness.faults.args import FaultError, num, probability, whole_number, window
from tools.harness.faults.injector import NODES, ORDER, PERIOD, LinkFault, hit
from tools.harness.faults.registry import register


@dataclass(frozen=True)
class _ByChance(LinkFault):
    """A fault of one probability P per frame."""

    p: float

    @classmethod
    def parse(cls, args: list[str], spec: str) -> _ByChance:
        """KIND:P."""
        if len(args) != 1:
            raise FaultError(f"{spec}: {cls.kind} needs one probability, e.g. {cls.kind}:0.05")
        return cls(probability(args[0], spec))

    def __str__(self) -> str:
        return f"{self.kind}:{num(self.p)}"


@register
@dataclass(frozen=True)
class Drop(_ByChance):
    """Each frame lost with probability P."""

    kind = "drop"
    usage = "drop:P"
    example = "drop:0.05"

    def on_frame(self, deliver, sender, t, rng, last):
        """Lost."""
        return [] if hit(rng, self.p) else None


@register
@dataclass(frozen=True)
class Burst(LinkFault):
    """Every frame of NODE (PLANT, ECU) lost for START <= t < START + DURATION (s)."""

    kind = "burst"
    usage = "burst:NODE:START:DURATION"
    example = "burst:PLANT:2:0.1"
    node: str
    start: float = 0.0
    duration: float = 0.0

    @classmethod
    def parse(cls, args, spec):
        """burst:NODE:START:DURATION."""
        if len(args) != 3 or args[0] not in NODES:
            raise FaultError(f"{spec}: burst needs NODE:START:DURATION with NODE one of {', '.join(NODES)}")
        start, dur = window(args[1:], spec)
        if dur <= 0:
            raise FaultError(f"{spec}: START must be >= 0 and DURATION > 0")
        return cls(args[0], start, dur)

    def __str__(self) -> str:
        return f"burst:{self.node}:{num(self.start)}:{num(self.duration)}"

    def on_frame(self, deliver, sender, t, rng, last):
        """Lost inside the window."""
        return [] if self.node == sender and self.start <= t < self.start + self.duration else None


@register
@dataclass(frozen=True)
class Dup(_ByChance):
    """A frame delivered twice, with probability P."""

    kind = "dup"
    usage = "dup:P"
    example = "dup:0.05"

    def on_frame(self, deliver, sender, t, rng, last):
        """The last copy once more."""
        return deliver + deliver[-1:] if hit(rng, self.p) else None


@register
@dataclass(frozen=True)
class Reorder(_ByChance):
    """A frame swapped with the next one of the same sender, with probability P."""

    kind = "reorder"
    usage = "reorder:P"
    example = "reorder:0.05"
    stage = ORDER

    def on_item(self, item, state, rng):
        """A held frame goes after this one; otherwise this one may be held."""
        held = state.pop("held", None)
        if held is not None:
            return [item, held], 0
        if hit(rng, self.p):
            state["held"] = item
            return [], 1
        return [item], 0


@register
@dataclass(frozen=True)
class Corrupt(_ByChance):
    """One random bit of the frame flipped (the CRC no longer matches), with probability P."""

    kind = "corrupt"
    usage = "corrupt:P"
    example = "corrupt:0.01"

    def on_frame(self, deliver, sender, t, rng, last):
        """A bit of the first copy flipped (a frame without data has none to flip)."""
        if not (hit(rng, self.p) and deliver[0][1]):
            return None
        fid, data = deliver[0]
        bit = rng.randrange(8 * len(data))
        flipped = bytearray(data)
        flipped[bit // 8] ^= 1 << (bit % 8)
        return [(fid, bytes(flipped))] + deliver[1:]


@register
@dataclass(frozen=True)
class Stale(_ByChance):
    """The previous frame of that identifier sent again (a repeated counter), with probability P."""

    kind = "stale"
    usage = "stale:P"
    example = "stale:0.05"

    def on_frame(self, deliver, sender, t, rng, last):
        """The identifier's previous frame instead (none before its first)."""
        fid = deliver[0][0]
        return [(fid, last[fid])] if hit(rng, self.p) and fid in last else None


@register
@dataclass(frozen=True)
class Delay(LinkFault):
    """Every frame delivered N periods late."""

    kind = "delay"
    usage = "delay:N"
    example = "delay:1"
    stage = PERIOD
    periods: int

    @classmethod
    def parse(cls, args, spec):
        """delay:N."""
        message = "delay needs a whole number of periods >= 1"
        if len(args) != 1:
            raise FaultError(f"{spec}: {message}")
        return cls(whole_number(args[0], spec, message))

    def __str__(self) -> str:
        return f"delay:{self.periods}"

    def on_period(self, out, state):
        """This period's frames queued; the ones of N periods ago delivered."""
        queue = state.setdefault("delayed", [])
        queue.append(out)
        return (queue.pop(0) if len(queue) > self.periods else []), len(out)
