"""The third node on the bus: a babbling node, a spoofer, a fuzzer and the attackers who watch.

`ThirdNode.frames(k)` gives the frames the third node puts on the bus in
period k, ahead of the plant's frames; both receivers get them (in `abs-sim
run` the plant process transmits them). The watching attackers (follow,
replay) see the genuine frames through `ThirdNode.observe`.

Each kind is one class (its syntax, help and parse) whose `attach(node)` gives
its `Attacker`: the per-run state and the frames it sends. Within a period the
wire carries the babbling attackers' frames first (flood, fuzz), then the
scheduled ones (spoof), then the watching ones (follow, replay), each group in
the order the faults are given. One seeded stream (`seed`:THIRD) serves the
node: the spoofers' counter offsets are drawn when they attach, the fuzz
frames period by period.

The babbling node sends at most what fits in a period at the bus's bit rate;
the fuzzer is not held to the bus capacity: it tests the receivers.
"""
from __future__ import annotations

import random
import re
from dataclasses import dataclass
from typing import ClassVar

from dbc import wheels
from dbc.codec import data_id, load
from dbc.e2e import COUNTER_MODULO
from dbc.frames import EFF_FLAG, RTR_FLAG, SFF_MASK, wire_bits
from tools.harness.faults.args import (MAX_DIGITS, FaultError, num, rate, seconds, whole_number,
                                       window)
from tools.harness.faults.injector import DEFAULT_BITRATE
from tools.harness.faults.registry import THIRD_NODE, FaultKind, register

REPLAY_START = 2.0  # s: replay:MSG starts here unless given
FUZZ_RATE = 20_000.0  # frames/s
FLOOD_PAYLOAD = bytes(8)  # a babbling controller repeats one frame
#: follow:MSG's frame content, raw, by message (other messages: every signal raw 0)
ADVERSARIAL = {"VALVE_CMD": {name: raw for build, dump in zip(wheels.signal_names("DutyBuild"),
                                                              wheels.signal_names("DutyDump"))
                             for name, raw in ((build, 0), (dump, 255))},
               "WHEEL_SPEEDS": dict.fromkeys(wheels.signal_names("WheelSpeed"), 0)}
#: signals that carry the plant's period number (lockstep binding): the attacker predicts them
PERIOD_SIGNALS = ("AnswersPeriod", "PlantPeriod")
#: on the wire within a period: the babbling attackers, the scheduled, the watching ones
BABBLING, SCHEDULED, WATCHING = 0, 1, 2


def _message_names() -> tuple[str, ...]:
    """The database's message names (a spoof:MSG, follow:MSG or replay:MSG must be one)."""
    return tuple(m.name for m in load().messages)


def _per_period(k: int, rate_: float, period: float) -> int:
    """Frames of a RATE-per-second source in period k (whole frames, no drift)."""
    return int((k + 1) * rate_ * period) - int(k * rate_ * period)


class Attacker:
    """One third-node fault in one run: what it sends each period, what it watches."""

    phase: ClassVar[int] = BABBLING
    watches: ClassVar[bool] = False

    def frames(self, k: int) -> list:
        """[(can_id, payload), ...] it sends at the start of period k."""
        raise NotImplementedError

    def observe(self, frames) -> None:
        """The genuine frames of one sender in one period (watching attackers only)."""


class ThirdNodeFault(FaultKind):
    """A kind that adds a node of its own to the bus."""

    where = THIRD_NODE

    def attach(self, node: ThirdNode) -> Attacker:
        """Its attacker on `node` (called once, in the order the faults are given)."""
        raise NotImplementedError


class ThirdNode:
    """The frames of the babbling, spoofing, fuzzing and watching attackers, period by period.

    `codec` is a dbc.codec.Codec of the node's own (its own alive counters);
    frames(k) must be called for k = 0, 1, 2, ... in order."""

    def __init__(self, faults, seed: int, codec, period: float, bitrate: int = DEFAULT_BITRATE) -> None:
        self.faults = tuple(f for f in faults if f.where == THIRD_NODE)
        self.codec = codec
        self.period = period
        self.capacity_bits = int(bitrate * period)
        self.rng = random.Random(f"{seed}:THIRD")
        self.fuzz_sent = 0  # every fuzz fault's frames: N counts them all
        self.sent = 0
        self.known_ids = sorted(m.frame_id for m in codec.db.messages)
        self.counter_offsets: dict[str, int] = {}  # a spoofed message's first alive counter
        self.attackers = sorted((f.attach(self) for f in self.faults), key=lambda a: a.phase)
        self.watchers = [a for a in self.attackers if a.watches]

    def frames(self, k: int) -> list:
        """[(can_id, payload), ...] the third node sends at the start of period k."""
        out = []
        for a in self.attackers:
            out += a.frames(k)
        self.sent += len(out)
        return out

    def observe(self, frames) -> None:
        """The genuine frames of one sender in one period, as sent on the wire (before any
        receiver's injector): what the watching attackers (follow, replay) see of the bus."""
        for w in self.watchers:
            w.observe(frames)


@dataclass(frozen=True)
class _Windowed(ThirdNodeFault):
    """A third node sending from START for DURATION s (0: to the end of the run)."""

    start: float = 0.0
    duration: float = 0.0

    def active(self, t: float) -> bool:
        """Whether it sends at time t."""
        return self.start - 1e-12 <= t and not (self.duration and t >= self.start + self.duration - 1e-12)

    def window_text(self) -> str:
        """The [:START[:DURATION]] of its spec."""
        return (f":{num(self.start)}" if self.start or self.duration else "") + \
            (f":{num(self.duration)}" if self.duration else "")


@register
@dataclass(frozen=True)
class Flood(_Windowed):
    """A babbling node sends ID (11 bit, e.g. 0x000) RATE times a second
    (from START for DURATION s; default from t = 0 to the end); it wins
    arbitration against every higher identifier, and a scheduled
    frame that no longer fits in its period is lost."""

    kind = "flood"
    usage = "flood:ID:RATE[:START[:DURATION]]"
    example = "flood:0x000:4000:2"
    starves = True
    frame_id: int = 0
    rate: float = 0.0

    @classmethod
    def parse(cls, args, spec):
        """flood:ID:RATE[:START[:DURATION]]."""
        if not 2 <= len(args) <= 4:
            raise FaultError(f"{spec}: flood needs ID:RATE[:START[:DURATION]], e.g. flood:0x000:4000")
        if not re.fullmatch(r"0[xX][0-9a-fA-F]{1,8}|[0-9]{1,10}", args[0], re.ASCII):
            raise FaultError(f"{spec}: ID must be an integer such as 0x000 or 16")
        fid = int(args[0], 0) if not re.fullmatch(r"0[0-9]+", args[0]) else int(args[0])
        if not 0 <= fid <= SFF_MASK:
            raise FaultError(f"{spec}: ID must be an 11-bit identifier 0x000..0x7FF")
        start, dur = window(args[2:], spec)
        return cls(start=start, duration=dur, frame_id=fid, rate=rate(args[1], spec))

    def __str__(self) -> str:
        return f"flood:0x{self.frame_id:03X}:{num(self.rate)}{self.window_text()}"

    def attach(self, node):
        """A babbler."""
        return _Babbler(self, node)


class _Babbler(Attacker):
    """flood: one identifier, as often as the rate and the wire allow."""

    def __init__(self, fault: Flood, node: ThirdNode) -> None:
        self.fault = fault
        self.period = node.period
        self.most = node.capacity_bits // wire_bits(len(FLOOD_PAYLOAD))  # the wire's limit

    def frames(self, k):
        """Its frames of period k inside its window."""
        f = self.fault
        if not f.active(k * self.period):
            return []
        return [(f.frame_id, FLOOD_PAYLOAD)] * min(_per_period(k, f.rate, self.period), self.most)


@register
@dataclass(frozen=True)
class Spoof(_Windowed):
    """A third node sends MSG (a DBC message) at its cycle time (from
    START for DURATION s; default from t = 0 to the end), well formed,
    E2E-protected with its own alive counter (starting at a seeded
    random value), every signal raw 0."""

    kind = "spoof"
    usage = "spoof:MSG[:START[:DURATION]]"
    example = "spoof:VALVE_CMD:2"
    message: str = ""

    @classmethod
    def parse(cls, args, spec):
        """spoof:MSG[:START[:DURATION]]."""
        names = _message_names()
        if not 1 <= len(args) <= 3 or args[0] not in names:
            raise FaultError(f"{spec}: spoof needs MSG[:START[:DURATION]], MSG one of {', '.join(names)}")
        start, dur = window(args[1:], spec)
        return cls(start=start, duration=dur, message=args[0])

    def __str__(self) -> str:
        return f"spoof:{self.message}{self.window_text()}"

    def attach(self, node):
        """A spoofer with its own alive counter."""
        return _Spoofer(self, node)


class _Spoofer(Attacker):
    """spoof: the message at its cycle time, every signal raw 0."""

    phase = SCHEDULED

    def __init__(self, fault: Spoof, node: ThirdNode) -> None:
        m = node.codec.by_name[fault.message]
        self.fault = fault
        self.codec = node.codec
        self.period = node.period
        self.every = max(1, round((m.cycle_time or 0) / 1000.0 / node.period))
        self.zeros = {s.name: 0 for s in m.signals}
        offset = node.rng.randrange(COUNTER_MODULO)  # its own counter, not the sender's
        node.codec.sender.counters[m.frame_id] = offset - 1
        node.counter_offsets[m.name] = offset

    def frames(self, k):
        """One frame every cycle inside its window."""
        if k % self.every == 0 and self.fault.active(k * self.period):
            return [self.codec.encode(self.fault.message, self.zeros, scaling=False)]
        return []


@register
@dataclass(frozen=True)
class Fuzz(ThirdNodeFault):
    """N random frames (any 11- or 29-bit identifier, a quarter of them on
    the database's, DLC 0..8, random data, some remote frames) at RATE
    frames a second (default 20000) from t = 0."""

    kind = "fuzz"
    usage = "fuzz:N[:RATE]"
    example = "fuzz:100000"
    count: int
    rate: float = FUZZ_RATE

    @classmethod
    def parse(cls, args, spec):
        """fuzz:N[:RATE]."""
        message = f"fuzz needs N[:RATE] with N a whole number of frames, 1 to {10**MAX_DIGITS - 1}"
        if len(args) not in (1, 2):
            raise FaultError(f"{spec}: {message}")
        count = whole_number(args[0], spec, message)
        return cls(count, rate(args[1], spec) if len(args) == 2 else FUZZ_RATE)

    def __str__(self) -> str:
        return f"fuzz:{self.count}" + ("" if self.rate == FUZZ_RATE else f":{num(self.rate)}")

    def attach(self, node):
        """A fuzzer drawing from the node's stream."""
        return _Fuzzer(self, node)


class _Fuzzer(Attacker):
    """fuzz: random frames until the node has sent N of them."""

    def __init__(self, fault: Fuzz, node: ThirdNode) -> None:
        self.fault = fault
        self.node = node

    def frames(self, k):
        """Its frames of period k."""
        node = self.node
        n = max(0, min(_per_period(k, self.fault.rate, node.period), self.fault.count - node.fuzz_sent))
        out = [self._frame() for _ in range(n)]
        node.fuzz_sent += n
        return out

    def _frame(self) -> tuple[int, bytes]:
        r = self.node.rng
        x = r.random()
        if x < 0.25:
            can_id = r.choice(self.node.known_ids)
        elif x < 0.625:
            can_id = r.randrange(SFF_MASK + 1)
        else:
            can_id = r.randrange(1 << 29) | EFF_FLAG
        if r.random() < 1 / 32:
            return can_id | RTR_FLAG, b""
        return can_id, r.randbytes(r.randrange(9))


@register
@dataclass(frozen=True)
class Follow(ThirdNodeFault):
    """A counter-following attacker: a third node that watches the genuine
    MSG frames and, after every Nth one, sends at the start of the next
    period a frame with the next alive counter and a valid E2E CRC, so
    the genuine frame then counts as REPEATED and is dropped. Content
    (ADVERSARIAL): VALVE_CMD build 0 / dump full on every wheel;
    WHEEL_SPEEDS every wheel speed 0; any other message every signal
    raw 0. A period number (VALVE_CMD.AnswersPeriod,
    BRAKE_DEMAND.PlantPeriod) is the genuine one + 1, as an attacker
    who reads the bus predicts it."""

    kind = "follow"
    usage = "follow:MSG:N"
    example = "follow:VALVE_CMD:2"
    message: str
    count: int

    @classmethod
    def parse(cls, args, spec):
        """follow:MSG:N."""
        names = _message_names()
        message = ("follow needs MSG:N, MSG a message of the DBC (as for spoof) and N a whole "
                   "number >= 1")
        if len(args) != 2 or args[0] not in names:
            raise FaultError(f"{spec}: {message}")
        return cls(args[0], whole_number(args[1], spec, message))

    def __str__(self) -> str:
        return f"follow:{self.message}:{self.count}"

    def attach(self, node):
        """A follower of the message."""
        return _Follower(self, node)


class _Watcher(Attacker):
    """An attacker who watches the genuine frames of one message."""

    phase = WATCHING
    watches = True

    def __init__(self, fault, node: ThirdNode) -> None:
        self.fault = fault
        self.codec = node.codec
        self.message = node.codec.by_name[fault.message]
        self.seen = 0  # genuine frames watched

    def observe(self, frames) -> None:
        """Each genuine frame of its message, in order, to `watched`."""
        fid = self.message.frame_id
        for cid, data in frames:
            if cid == fid:
                self.seen += 1
                self.watched(bytes(data))

    def watched(self, data: bytes) -> None:
        """One genuine frame of its message."""
        raise NotImplementedError


class _Follower(_Watcher):
    """follow: after every Nth genuine frame, the adversarial one with the next counter."""

    def __init__(self, fault: Follow, node: ThirdNode) -> None:
        super().__init__(fault, node)
        self.protected = bool(data_id(self.message))
        self.due: tuple[int, bytes] | None = None  # the frame for the next period

    def watched(self, data):
        """Every Nth: the next period's frame."""
        if self.seen % self.fault.count == 0:
            self.due = self._follow(data)

    def _follow(self, genuine: bytes) -> tuple[int, bytes]:
        """The adversarial frame after `genuine`: its counter + 1, a valid CRC (ADVERSARIAL)."""
        m = self.message
        raw = self.codec.decode(m.frame_id, genuine, scaling=False)
        values = {s.name: 0 for s in m.signals}
        for name in PERIOD_SIGNALS:
            if name in values:
                values[name] = (int(raw[name]) + 1) % (1 << m.get_signal_by_name(name).length)
        values.update(ADVERSARIAL.get(m.name, {}))
        values.pop("CRC", None)
        values.pop("AliveCounter", None)
        if self.protected:
            self.codec.sender.counters[m.frame_id] = int(raw["AliveCounter"])  # the next is + 1
        return self.codec.encode(m.name, values, scaling=False)

    def frames(self, k):
        """The frame due, once."""
        out, self.due = ([self.due] if self.due is not None else []), None
        return out


@register
@dataclass(frozen=True)
class Replay(ThirdNodeFault):
    """An attacker with a recording: the genuine MSG frames are recorded
    from t = 0 and sent again from START (default 2 s) in their recorded
    order, one per MSG cycle, ahead of the genuine ones."""

    kind = "replay"
    usage = "replay:MSG[:START]"
    example = "replay:VALVE_CMD"
    message: str
    start: float = REPLAY_START

    @classmethod
    def parse(cls, args, spec):
        """replay:MSG[:START]."""
        names = _message_names()
        if not 1 <= len(args) <= 2 or args[0] not in names:
            raise FaultError(f"{spec}: replay needs MSG[:START], MSG one of {', '.join(names)}")
        return cls(args[0], seconds(args[1], spec, "START") if len(args) == 2 else REPLAY_START)

    def __str__(self) -> str:
        return f"replay:{self.message}" + ("" if self.start == REPLAY_START else f":{num(self.start)}")

    def attach(self, node):
        """A recorder and replayer of the message."""
        return _Replayer(self, node)


class _Replayer(_Watcher):
    """replay: the recording, one frame per cycle of the message from START."""

    def __init__(self, fault: Replay, node: ThirdNode) -> None:
        super().__init__(fault, node)
        self.every = max(1, round((self.message.cycle_time or 0) / 1000.0 / node.period))
        self.start_k = round(fault.start / node.period)
        self.recording: list[bytes] = []
        self.played = 0

    def watched(self, data):
        """Recorded."""
        self.recording.append(data)

    def frames(self, k):
        """The next recorded frame, once per cycle from START."""
        if k < self.start_k or (k - self.start_k) % self.every or self.played >= len(self.recording):
            return []
        self.played += 1
        return [(self.message.frame_id, self.recording[self.played - 1])]
