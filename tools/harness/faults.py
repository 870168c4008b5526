"""Deterministic fault injection on the bus path between senders and receivers.

Two parts, both seeded (random.Random), so a run is reproducible:

* `FaultInjector.transfer(frames, sender, t, wire)` takes the frames one node
  (PLANT or ECU) puts on the bus in one period and returns what the other
  node receives after the faults. It sits in front of each receiver's
  validation, applied in one place (tools/harness/link.py, `BusLink`): in the
  in-memory bus of `abs-sim simulate` and, in `abs-sim run`, inside the
  receiving process (plant/__main__.py, ecu/__main__.py), so both see the
  same frames for the same seed. Each sender has its own random stream: the
  injector in the ECU process draws exactly what the one in simulate draws
  for the plant's frames.
* `ThirdNode.frames(k)`: the frames a third node puts on the bus in period k,
  ahead of the plant's frames (a babbling node, a spoofer, a fuzzer, and the
  attackers who watch the genuine frames through `ThirdNode.observe`: a
  counter follower, a replayer). Both receivers get them; in `abs-sim run`
  the plant process transmits them.

Kinds (`--fault KIND[:ARGS]`, repeatable):

  drop:P                   each frame lost with probability P
  burst:NODE:START:DUR     every frame of NODE lost for START <= t < START + DUR (s)
  dup:P                    a frame delivered twice
  reorder:P                a frame swapped with the next one of the same sender
  corrupt:P                one random bit of the frame flipped (the CRC no longer matches)
  stale:P                  the previous frame of that identifier sent again (a repeated counter)
  delay:N                  every frame delivered N periods late
  flood:ID:RATE[:START[:DUR]]
                           a babbling node sends ID (11 bit, e.g. 0x000) RATE times a second
                           (from START for DUR s; default from t = 0 to the end); it wins
                           arbitration against every higher identifier, and a scheduled
                           frame that no longer fits in its period is lost
  spoof:MSG[:START[:DUR]]  a third node sends MSG (a DBC message) at its cycle time (from
                           START for DUR s; default from t = 0 to the end), well formed,
                           E2E-protected with its own alive counter (starting at a seeded
                           random value), every signal raw 0
  follow:MSG:N             a counter-following attacker: a third node that watches the genuine
                           MSG frames and, after every Nth one, sends at the start of the next
                           period a frame with the next alive counter and a valid E2E CRC, so
                           the genuine frame then counts as REPEATED and is dropped. Content
                           (ADVERSARIAL): VALVE_CMD build 0 / dump full on both wheels;
                           WHEEL_SPEEDS both wheel speeds 0; any other message every signal
                           raw 0. A period number
                           (VALVE_CMD.AnswersPeriod, BRAKE_DEMAND.PlantPeriod) is the genuine
                           one + 1, as an attacker who reads the bus predicts it
  replay:MSG[:START]       an attacker with a recording: the genuine MSG frames are recorded
                           from t = 0 and sent again from START (default 2 s) in their recorded
                           order, one per MSG cycle, ahead of the genuine ones
  fuzz:N[:RATE]            N random frames (any 11- or 29-bit identifier, a quarter of them on
                           the database's, DLC 0..8, random data, some remote frames) at RATE
                           frames a second (default 20000) from t = 0

  wheel-dead:WHEEL[:START] the wheel-speed sensor of WHEEL (front, rear) gives no edges from
                           START s (default 0): it reads 0 after the dropout time
  wheel-noise:WHEEL:SIGMA[:START]
                           that sensor's reading gets white noise of SIGMA rad/s rms from START
  wheel-dropout:WHEEL:SPEED
                           that sensor drops out below a wheel surface speed of SPEED m/s (a
                           widened air gap) instead of the nominal dropout speed
  accel-stuck[:START]      the accelerometer's output frozen from START s (default 2)
                           (the sensor faults act in the plant, plant/sensors.py: `sensor_faults`)

  kill:PROC@T              (abs-sim run only) SIGKILL the process PROC (ecu, plant,
                           hub, logger) once the simulated time reaches T s

The bus-capacity model of flood: per period the babbling frames of higher
priority, then the scheduled frames of higher priority of both nodes (the
other node's most recent ones), must leave room for a frame at the bus's bit
rate (the nodes' --bitrate, `abs-sim run --bitrate`; 500 kbit/s by default
and in `abs-sim simulate`); otherwise it is lost, as a mailbox overwritten by
the next period's value. The babbling node itself sends at most what fits
in a period at that bit rate.
The fuzzer is not held to the bus capacity: it tests the receivers.
"""
from __future__ import annotations

import math
import random
import re
from dataclasses import dataclass

from dbc.e2e import COUNTER_MODULO
from dbc.frames import EFF_FLAG, RTR_FLAG, SFF_MASK, wire_bits
from ecu.numbers import decimal, names_infinity, whole

NODES = ("PLANT", "ECU")
KINDS = ("drop", "burst", "dup", "reorder", "corrupt", "stale", "delay", "flood", "spoof",
         "fuzz", "follow", "replay", "kill", "wheel-dead", "wheel-noise", "wheel-dropout",
         "accel-stuck")
#: faults of the sensors themselves (issue 12): applied in the plant, not on the bus
SENSOR_KINDS = ("wheel-dead", "wheel-noise", "wheel-dropout", "accel-stuck")
SENSOR_WHEELS = ("front", "rear")
ACCEL_STUCK_START = 2.0  # s: accel-stuck starts here unless given
#: kinds that add a third node to the bus
THIRD_NODE_KINDS = ("flood", "spoof", "fuzz", "follow", "replay")
#: kinds whose third node watches the genuine frames (ThirdNode.observe)
WATCHING_KINDS = ("follow", "replay")
REPLAY_START = 2.0  # s: replay:MSG starts here unless given
#: follow:MSG's frame content, raw, by message (other messages: every signal raw 0)
ADVERSARIAL = {"VALVE_CMD": {"DutyBuildFront": 0, "DutyDumpFront": 255, "DutyBuildRear": 0,
                             "DutyDumpRear": 255},
               "WHEEL_SPEEDS": {"WheelSpeedFront": 0, "WheelSpeedRear": 0}}
#: signals that carry the plant's period number (lockstep binding): the attacker predicts them
PERIOD_SIGNALS = ("AnswersPeriod", "PlantPeriod")
PROCESSES = ("ecu", "plant", "hub", "logger")
DEFAULT_BITRATE = 500_000
FUZZ_RATE = 20_000.0  # frames/s
MAX_RATE = 1_000_000.0
FLOOD_PAYLOAD = bytes(8)  # a babbling controller repeats one frame


class FaultError(ValueError):
    """A --fault argument that cannot be used; the message says why."""


@dataclass(frozen=True)
class Fault:
    kind: str
    p: float = 0.0
    node: str = ""
    start: float = 0.0
    duration: float = 0.0
    periods: int = 0
    frame_id: int = 0  # flood
    rate: float = 0.0  # flood, fuzz: frames/s
    message: str = ""  # spoof, follow, replay
    count: int = 0  # fuzz; follow: every Nth genuine frame

    def __str__(self) -> str:
        """The spec again, every number at full precision (parse_fault(str(f)) == f)."""
        if self.kind == "kill":
            return f"kill:{self.node}@{_num(self.start)}"
        if self.kind == "burst":
            return f"burst:{self.node}:{_num(self.start)}:{_num(self.duration)}"
        if self.kind == "delay":
            return f"delay:{self.periods}"
        if self.kind in SENSOR_KINDS:
            start = "" if self.start == (ACCEL_STUCK_START if self.kind == "accel-stuck" else 0.0) \
                else f":{_num(self.start)}"
            if self.kind == "accel-stuck":
                return f"accel-stuck{start}"
            value = "" if self.kind == "wheel-dead" else f":{_num(self.p)}"
            return f"{self.kind}:{self.node}{value}" + ("" if self.kind == "wheel-dropout" else start)
        window = (f":{_num(self.start)}" if self.start or self.duration else "") + \
            (f":{_num(self.duration)}" if self.duration else "")
        if self.kind == "flood":
            return f"flood:0x{self.frame_id:03X}:{_num(self.rate)}{window}"
        if self.kind == "spoof":
            return f"spoof:{self.message}{window}"
        if self.kind == "fuzz":
            return f"fuzz:{self.count}" + ("" if self.rate == FUZZ_RATE else f":{_num(self.rate)}")
        if self.kind == "follow":
            return f"follow:{self.message}:{self.count}"
        if self.kind == "replay":
            return f"replay:{self.message}" + ("" if self.start == REPLAY_START else f":{_num(self.start)}")
        return f"{self.kind}:{_num(self.p)}"


def _num(x: float) -> str:
    """The shortest text that reads back as x ('2' for 2.0, '0.3000001')."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


#: Whole numbers (counts, periods) are at most this many digits.
_MAX_DIGITS = 12


def _number(text: str, spec: str, what: str, ok, expected: str) -> float:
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


def _whole(text: str, spec: str, message: str) -> int:
    """int(text) for ASCII digits, at most _MAX_DIGITS of them, >= 1; FaultError(message) otherwise."""
    n = whole(text, _MAX_DIGITS)
    if n is None or n < 1:
        raise FaultError(f"{spec}: {message}")
    return n


def _seconds(text: str, spec: str, what: str) -> float:
    return _number(text, spec, what, lambda t: t >= 0.0, "a finite number >= 0 (s)")


def _prob(text: str, spec: str) -> float:
    return _number(text, spec, "the probability", lambda p: 0.0 <= p <= 1.0, "in [0, 1]")


def _rate(text: str, spec: str) -> float:
    return _number(text, spec, "RATE", lambda r: 0.0 < r <= MAX_RATE,
                   f"in (0, {MAX_RATE:g}] frames/s")


def _window(args: list[str], spec: str) -> tuple[float, float]:
    """[START[:DURATION]] in s; DURATION 0: to the end of the run."""
    start = _seconds(args[0], spec, "START") if args else 0.0
    dur = _seconds(args[1], spec, "DURATION") if len(args) > 1 else 0.0
    if len(args) > 1 and dur <= 0:
        raise FaultError(f"{spec}: START must be >= 0 and DURATION > 0")
    return start, dur


def _active(f: Fault, t: float) -> bool:
    """Whether a windowed third-node fault sends at time t."""
    return f.start - 1e-12 <= t and not (f.duration and t >= f.start + f.duration - 1e-12)


def _message_names() -> tuple[str, ...]:
    from dbc.codec import load  # the database, only to check a spoof:MSG name

    return tuple(m.name for m in load().messages)


def parse_fault(spec: str) -> Fault:
    """'drop:0.05' -> Fault; FaultError naming the problem otherwise (in one short line)."""
    kind, _, rest = spec.partition(":")
    if len(spec) > 60:  # the messages quote the spec: keep them one readable line
        spec = spec[:40] + f"...({len(spec)} characters)"
    args = rest.split(":") if rest else []
    if kind not in KINDS:
        raise FaultError(f"{spec}: unknown fault kind {kind!r} (one of {', '.join(KINDS)})")
    if kind == "kill":
        proc, at, when = rest.partition("@")
        if proc not in PROCESSES or not at:
            raise FaultError(f"{spec}: kill needs PROC@T with PROC one of {', '.join(PROCESSES)}")
        return Fault(kind, node=proc, start=_seconds(when, spec, "T"))
    if kind in SENSOR_KINDS:
        return _sensor_fault(kind, args, spec)
    if kind == "burst":
        if len(args) != 3 or args[0] not in NODES:
            raise FaultError(f"{spec}: burst needs NODE:START:DURATION with NODE one of {', '.join(NODES)}")
        start, dur = _window(args[1:], spec)
        if dur <= 0:
            raise FaultError(f"{spec}: START must be >= 0 and DURATION > 0")
        return Fault(kind, node=args[0], start=start, duration=dur)
    if kind == "delay":
        message = "delay needs a whole number of periods >= 1"
        if len(args) != 1:
            raise FaultError(f"{spec}: {message}")
        return Fault(kind, periods=_whole(args[0], spec, message))
    if kind == "flood":
        if not 2 <= len(args) <= 4:
            raise FaultError(f"{spec}: flood needs ID:RATE[:START[:DURATION]], e.g. flood:0x000:4000")
        if not re.fullmatch(r"0[xX][0-9a-fA-F]{1,8}|[0-9]{1,10}", args[0], re.ASCII):
            raise FaultError(f"{spec}: ID must be an integer such as 0x000 or 16")
        fid = int(args[0], 0) if not re.fullmatch(r"0[0-9]+", args[0]) else int(args[0])
        if not 0 <= fid <= SFF_MASK:
            raise FaultError(f"{spec}: ID must be an 11-bit identifier 0x000..0x7FF")
        start, dur = _window(args[2:], spec)
        return Fault(kind, frame_id=fid, rate=_rate(args[1], spec), start=start, duration=dur)
    if kind == "spoof":
        names = _message_names()
        if not 1 <= len(args) <= 3 or args[0] not in names:
            raise FaultError(f"{spec}: spoof needs MSG[:START[:DURATION]], MSG one of {', '.join(names)}")
        start, dur = _window(args[1:], spec)
        return Fault(kind, message=args[0], start=start, duration=dur)
    if kind == "follow":
        names = _message_names()
        message = ("follow needs MSG:N, MSG a message of the DBC (as for spoof) and N a whole "
                   "number >= 1")
        if len(args) != 2 or args[0] not in names:
            raise FaultError(f"{spec}: {message}")
        return Fault(kind, message=args[0], count=_whole(args[1], spec, message))
    if kind == "replay":
        names = _message_names()
        if not 1 <= len(args) <= 2 or args[0] not in names:
            raise FaultError(f"{spec}: replay needs MSG[:START], MSG one of {', '.join(names)}")
        start = _seconds(args[1], spec, "START") if len(args) == 2 else REPLAY_START
        return Fault(kind, message=args[0], start=start)
    if kind == "fuzz":
        message = f"fuzz needs N[:RATE] with N a whole number of frames, 1 to {10**_MAX_DIGITS - 1}"
        if len(args) not in (1, 2):
            raise FaultError(f"{spec}: {message}")
        count = _whole(args[0], spec, message)
        return Fault(kind, count=count, rate=_rate(args[1], spec) if len(args) == 2 else FUZZ_RATE)
    if len(args) != 1:
        raise FaultError(f"{spec}: {kind} needs one probability, e.g. {kind}:0.05")
    return Fault(kind, p=_prob(args[0], spec))


def _sensor_fault(kind: str, args: list[str], spec: str) -> Fault:
    """A sensor fault from its arguments (SENSOR_KINDS; the syntax in the module docstring)."""
    if kind == "accel-stuck":
        if len(args) > 1:
            raise FaultError(f"{spec}: accel-stuck takes at most START, e.g. accel-stuck:2")
        start = _seconds(args[0], spec, "START") if args else ACCEL_STUCK_START
        return Fault(kind, start=start)
    usage = {"wheel-dead": "WHEEL[:START]", "wheel-noise": "WHEEL:SIGMA[:START]",
             "wheel-dropout": "WHEEL:SPEED"}[kind]
    n_value = 0 if kind == "wheel-dead" else 1
    n_max = 1 + n_value + (kind != "wheel-dropout")
    if not 1 + n_value <= len(args) <= n_max or args[0] not in SENSOR_WHEELS:
        raise FaultError(f"{spec}: {kind} needs {usage} with WHEEL one of {', '.join(SENSOR_WHEELS)}")
    value = 0.0
    if n_value:
        what = "SIGMA (rad/s)" if kind == "wheel-noise" else "SPEED (m/s)"
        value = _number(args[1], spec, what, lambda x: 0 < x <= 1000, "a number in (0, 1000]")
    start = _seconds(args[1 + n_value], spec, "START") if len(args) > 1 + n_value else 0.0
    return Fault(kind, node=args[0], p=value, start=start)


def sensor_faults(faults) -> tuple:
    """The sensor faults among `faults` as plant/sensors.py SensorFaults (for the plant node)."""
    from plant.sensors import SensorFault  # the plant's side only: the ECU process never calls it

    return tuple(SensorFault(f.kind, SENSOR_WHEELS.index(f.node) if f.node in SENSOR_WHEELS else 0,
                             f.p, f.start) for f in faults if f.kind in SENSOR_KINDS)


def bus_faults(faults) -> tuple[Fault, ...]:
    """The faults that act on frames (all but kill and the sensor faults)."""
    return tuple(f for f in faults if f.kind != "kill" and f.kind not in SENSOR_KINDS)


def node_faults(specs, mode: str) -> tuple[Fault, ...]:
    """The --fault arguments of a node process; FaultError (one line) if one is bad or if bus
    faults are asked for outside lockstep."""
    try:
        faults = tuple(parse_fault(spec) for spec in specs)
    except FaultError as exc:
        raise FaultError(f"bad --fault {exc}") from None
    if bus_faults(faults) and mode != "lockstep":
        raise FaultError("bus faults (--fault) need --mode lockstep")
    return faults


def _per_period(k: int, rate: float, period: float) -> int:
    """Frames of a RATE-per-second source in period k (whole frames, no drift)."""
    return int((k + 1) * rate * period) - int(k * rate * period)


class ThirdNode:
    """The frames of the babbling, spoofing and fuzzing nodes, period by period.

    `codec` is a dbc.codec.Codec of the node's own (its own alive counters);
    frames(k) must be called for k = 0, 1, 2, ... in order."""

    def __init__(self, faults, seed: int, codec, period: float, bitrate: int = DEFAULT_BITRATE) -> None:
        self.faults = tuple(f for f in faults if f.kind in THIRD_NODE_KINDS)
        self.codec = codec
        self.period = period
        self.capacity_bits = int(bitrate * period)
        self.rng = random.Random(f"{seed}:THIRD")
        self.fuzz_sent = 0
        self.sent = 0
        self.known_ids = sorted(m.frame_id for m in codec.db.messages)
        self.spoofed = []
        self.counter_offsets: dict[str, int] = {}
        self.watchers = [_Watcher(f, codec, period) for f in self.faults if f.kind in WATCHING_KINDS]
        for f in self.faults:
            if f.kind == "spoof":
                m = codec.by_name[f.message]
                every = max(1, round((m.cycle_time or 0) / 1000.0 / period))
                self.spoofed.append((f, m.name, every, {s.name: 0 for s in m.signals}))
                offset = self.rng.randrange(COUNTER_MODULO)  # its own counter, not the sender's
                codec.sender.counters[m.frame_id] = offset - 1
                self.counter_offsets[m.name] = offset

    def frames(self, k: int) -> list:
        """[(can_id, payload), ...] the third node sends at the start of period k."""
        out = []
        for f in self.faults:
            if f.kind == "flood":
                if not _active(f, k * self.period):
                    continue
                n = _per_period(k, f.rate, self.period)
                n = min(n, self.capacity_bits // wire_bits(len(FLOOD_PAYLOAD)))  # the wire's limit
                out += [(f.frame_id, FLOOD_PAYLOAD)] * n
            elif f.kind == "fuzz":
                n = min(_per_period(k, f.rate, self.period), f.count - self.fuzz_sent)
                out += [self._fuzz_frame() for _ in range(max(0, n))]
                self.fuzz_sent += max(0, n)
        for f, name, every, zeros in self.spoofed:
            if k % every == 0 and _active(f, k * self.period):
                out.append(self.codec.encode(name, zeros, scaling=False))
        for w in self.watchers:
            out += w.frames(k)
        self.sent += len(out)
        return out

    def observe(self, frames) -> None:
        """The genuine frames of one sender in one period, as sent on the wire (before any
        receiver's injector): what the watching nodes (follow, replay) see of the bus."""
        for w in self.watchers:
            w.observe(frames)

    def _fuzz_frame(self) -> tuple[int, bytes]:
        r = self.rng
        x = r.random()
        if x < 0.25:
            can_id = r.choice(self.known_ids)
        elif x < 0.625:
            can_id = r.randrange(SFF_MASK + 1)
        else:
            can_id = r.randrange(1 << 29) | EFF_FLAG
        if r.random() < 1 / 32:
            return can_id | RTR_FLAG, b""
        return can_id, r.randbytes(r.randrange(9))


class _Watcher:
    """One follow:MSG:N or replay:MSG[:START] attacker: it watches the genuine MSG frames."""

    def __init__(self, fault: Fault, codec, period: float) -> None:
        from dbc.codec import data_id  # the database's layout, for the E2E fields

        self.fault = fault
        self.codec = codec
        self.period = period
        m = codec.by_name[fault.message]
        self.message = m
        self.protected = bool(data_id(m))
        self.every = max(1, round((m.cycle_time or 0) / 1000.0 / period))
        self.seen = 0  # genuine frames watched
        self.due: tuple[int, bytes] | None = None  # follow: the frame for the next period
        self.recording: list[bytes] = []  # replay
        self.played = 0
        self.start_k = round(fault.start / period)

    def observe(self, frames) -> None:
        fid = self.message.frame_id
        for cid, data in frames:
            if cid != fid:
                continue
            self.seen += 1
            if self.fault.kind == "replay":
                self.recording.append(bytes(data))
            elif self.seen % self.fault.count == 0:
                self.due = self._follow(bytes(data))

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

    def frames(self, k: int) -> list:
        """What this attacker sends at the start of period k."""
        if self.fault.kind == "follow":
            out, self.due = ([self.due] if self.due is not None else []), None
            return out
        if k < self.start_k or (k - self.start_k) % self.every or self.played >= len(self.recording):
            return []
        self.played += 1
        return [(self.message.frame_id, self.recording[self.played - 1])]


class FaultInjector:
    """Applies the faults to each node's frames, period by period."""

    def __init__(self, faults: tuple[Fault, ...], seed: int = 0, bitrate: int = DEFAULT_BITRATE,
                 period: float = 0.005) -> None:
        self.faults = bus_faults(faults)
        self.rngs = {n: random.Random(f"{seed}:{n}") for n in NODES}
        self.capacity_bits = int(bitrate * period)
        self.last: dict[int, bytes] = {}
        self.held: dict[str, tuple[int, bytes] | None] = {n: None for n in NODES}
        self.delayed: dict[str, list[list]] = {n: [] for n in NODES}
        self.flood = any(f.kind == "flood" for f in self.faults)
        self.counts = {f.kind: 0 for f in self.faults if f.kind not in THIRD_NODE_KINDS}
        if self.flood:
            self.counts["starved"] = 0

    def _hit(self, rng, p: float) -> bool:
        return p > 0.0 and rng.random() < p

    def _starved(self, frames: list, wire: list, other: list) -> list:
        """The frames that do not fit in the period behind the babbling node (flood)."""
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
        frames = list(frames)
        starved = self._starved(frames, list(wire), list(other)) if self.flood else [False] * len(frames)
        out: list = []
        reorder = next((f.p for f in self.faults if f.kind == "reorder"), None)
        for (fid, data), lost in zip(frames, starved):
            if lost:
                self.counts["starved"] += 1
                continue
            deliver = [(fid, bytes(data))]
            for f in self.faults:
                if not deliver:
                    break
                if f.kind == "drop" and self._hit(rng, f.p):
                    deliver = []
                elif f.kind == "burst" and f.node == sender and f.start <= t < f.start + f.duration:
                    deliver = []
                elif f.kind == "dup" and self._hit(rng, f.p):
                    deliver = deliver + deliver[-1:]
                elif f.kind == "corrupt" and self._hit(rng, f.p) and deliver[0][1]:
                    fi, d = deliver[0]
                    bit = rng.randrange(8 * len(d))
                    b = bytearray(d)
                    b[bit // 8] ^= 1 << (bit % 8)
                    deliver[0] = (fi, bytes(b))
                elif f.kind == "stale" and self._hit(rng, f.p) and fid in self.last:
                    deliver = [(fid, self.last[fid])]
                else:
                    continue
                self.counts[f.kind] += 1
            self.last[fid] = bytes(data)
            for item in deliver:
                if reorder is not None:
                    held = self.held[sender]
                    if held is not None:
                        out += [item, held]
                        self.held[sender] = None
                        continue
                    if self._hit(rng, reorder):
                        self.held[sender] = item
                        self.counts["reorder"] += 1
                        continue
                out.append(item)
        delay = next((f.periods for f in self.faults if f.kind == "delay"), 0)
        if delay:
            queue = self.delayed[sender]
            queue.append(out)
            self.counts["delay"] += len(out)
            return queue.pop(0) if len(queue) > delay else []
        return out
