"""The seeded injector in front of each receiver: it applies the link's fault kinds.

`FaultInjector.transfer(frames, sender, t, wire, other)` takes the frames one
node (PLANT or ECU) puts on the bus in one period and returns what the other
node receives. Each sender has its own random stream, so the injector in the
ECU process draws exactly what the one in `abs-sim simulate` draws for the
plant's frames (tools/harness/link.py applies it in both).

A link kind (`LinkFault`) acts at one stage of a period's frames:

  FRAME   on each frame, every such fault in the order given (`on_frame`)
  ORDER   on each frame delivered after that (`on_item`): the first such fault only
  PERIOD  on the period's delivered frames (`on_period`): the first such fault only

(one fault holds the bus's order, one its latency). Before them the bus-capacity
model of a starving third node (flood): per period its frames of higher
priority, then the scheduled frames of higher priority of both nodes (the other
node's most recent ones), must leave room for a frame at the bus's bit rate
(`--bitrate`, 500 kbit/s by default and in `abs-sim simulate`); otherwise it is
lost, as a mailbox overwritten by the next period's value.
"""
from __future__ import annotations

import random
from typing import ClassVar

from dbc.frames import EFF_FLAG, RTR_FLAG, wire_bits
from tools.harness.faults.registry import LINK, THIRD_NODE, FaultKind

NODES = ("PLANT", "ECU")
DEFAULT_BITRATE = 500_000
FRAME, ORDER, PERIOD = "frame", "order", "period"


def hit(rng: random.Random, p: float) -> bool:
    """One draw of probability p (no draw at p = 0: a fault of 0 leaves the stream alone)."""
    return p > 0.0 and rng.random() < p


class LinkFault(FaultKind):
    """A kind the injector applies to the frames of one sender (at its `stage`)."""

    where = LINK
    stage: ClassVar[str] = FRAME

    def on_frame(self, deliver: list, sender: str, t: float, rng: random.Random,
                 last: dict[int, bytes]) -> list | None:
        """FRAME: the frames to deliver instead of `deliver` (one frame of `sender` at t, as the
        faults before this one left it, never empty), or None if this fault leaves it alone.
        `last`: the previous frame of each identifier."""
        raise NotImplementedError

    def on_item(self, item: tuple, state: dict, rng: random.Random) -> tuple[list, int]:
        """ORDER: (the frames delivered now for `item`, how many times the fault acted);
        `state`: the sender's, kept between calls."""
        raise NotImplementedError

    def on_period(self, out: list, state: dict) -> tuple[list, int]:
        """PERIOD: (the frames the receiver gets this period for `out`, how many frames the
        fault acted on); `state`: the sender's, kept between periods."""
        raise NotImplementedError


class FaultInjector:
    """Applies the link's faults to each node's frames, period by period."""

    def __init__(self, faults, seed: int = 0, bitrate: int = DEFAULT_BITRATE,
                 period: float = 0.005) -> None:
        self.faults = tuple(f for f in faults if f.where in (LINK, THIRD_NODE))
        link = [f for f in self.faults if f.where == LINK]
        self.per_frame = [f for f in link if f.stage == FRAME]
        self.order = next((f for f in link if f.stage == ORDER), None)
        self.per_period = next((f for f in link if f.stage == PERIOD), None)
        self.rngs = {n: random.Random(f"{seed}:{n}") for n in NODES}
        self.capacity_bits = int(bitrate * period)
        self.last: dict[int, bytes] = {}
        self.state: dict[str, dict] = {n: {} for n in NODES}
        self.starving = any(f.starves for f in self.faults)
        self.counts = {f.kind: 0 for f in link}
        if self.starving:
            self.counts["starved"] = 0

    def _starved(self, frames: list, wire: list, other: list) -> list:
        """The frames that do not fit in the period behind the starving node (flood)."""
        flood = [(cid, wire_bits(len(d))) for cid, d in wire if not cid & (EFF_FLAG | RTR_FLAG)]
        scheduled = [(cid, wire_bits(len(d))) for cid, d in frames + other]
        lost = set()
        for i, (fid, data) in enumerate(frames):
            ahead = sum(b for cid, b in flood if cid < fid) + sum(b for cid, b in scheduled if cid < fid)
            if ahead + wire_bits(len(data)) > self.capacity_bits:
                lost.add(i)
        return [i in lost for i in range(len(frames))]

    def transfer(self, frames: list, sender: str, t: float, wire: list = (), other: list = ()) -> list:
        """The frames of `sender` in this period as the receivers get them. For the
        bus-capacity model of flood: `wire` is what the third node sent in the period, `other`
        the other node's frames sent last before these (the ECU's of the previous period for
        the plant's frames, the plant's of this period for the ECU's); each receiving process
        knows them, it sent them itself."""
        rng = self.rngs[sender]
        state = self.state[sender]
        frames = list(frames)
        starved = self._starved(frames, list(wire), list(other)) if self.starving else [False] * len(frames)
        out: list = []
        for (fid, data), lost in zip(frames, starved):
            if lost:
                self.counts["starved"] += 1
                continue
            deliver = [(fid, bytes(data))]
            for f in self.per_frame:
                if not deliver:
                    break
                changed = f.on_frame(deliver, sender, t, rng, self.last)
                if changed is not None:
                    deliver = changed
                    self.counts[f.kind] += 1
            self.last[fid] = bytes(data)
            for item in deliver:
                if self.order is None:
                    out.append(item)
                    continue
                now, acted = self.order.on_item(item, state, rng)
                out += now
                self.counts[self.order.kind] += acted
        if self.per_period is not None:
            out, acted = self.per_period.on_period(out, state)
            self.counts[self.per_period.kind] += acted
        return out
