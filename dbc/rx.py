"""Receive validation shared by both nodes, modelled on opendbc's CANParser and the
AUTOSAR E2E receiver statuses.

Per expected message a small state (last counter, last good arrival, the
period from the DBC) and one verdict: `valid(name, now)` is true once a good
frame has arrived and the last one is no older than TIMEOUT_PERIODS periods.
A frame is dropped whole, and counted by reason, if its DLC is wrong, its CRC
does not match, its counter repeats (REPEATED) or jumps (WRONGSEQUENCE);
OKSOMELOST (one frame lost) is accepted. Frames of identifiers the node does
not receive are dropped: counted as unknown if the database does not have
them, ignored if it does (another node's frame). Time is passed in (seconds).

A second sender on one identifier (a spoofer with its own alive counter)
passes the CRC but breaks the counter sequence in at least every second
frame. As in AUTOSAR's E2E state machine, a window of the last
COUNTER_WINDOW frames that passed the CRC is kept per protected message;
while MAX_COUNTER_ERRORS or more of them were REPEATED or WRONGSEQUENCE the
message is invalid (counted once per episode as `suspect`), whatever its
last value. CRC and DLC errors (noise) do not count there: they are bridged
or time out.

SecOC (dbc/secoc.py), given a Verifier: a secured frame (the control path,
20 bytes) is verified FIRST, after the DLC check, and one that fails is
dropped and counted as AUTH (wrong MAC) or FRESHNESS (replayed, reordered or
stale freshness value) without touching the E2E state. That order is what
beats a counter-following injector: a forged counter + 1 frame never takes
the E2E counter, so the genuine frame after it is not REPEATED. E2E then runs
on the authentic PDU (bytes 0..7 of a 20-byte frame) of the frames that passed, and every rule
above (CRC, counter window, timeout, fail-safe) applies to that authentic
stream. Without a Verifier (--no-secoc) the SecOC bytes are not checked.
"""
from __future__ import annotations

from dbc import e2e, secoc
from dbc.codec import FastLayout

#: A message is invalid when its last good frame is older than this many periods.
TIMEOUT_PERIODS = 6
#: The plant's frame that closes one of the ECU's periods in lockstep (ecu/node.py, the link).
TRIGGER = "WHEEL_SPEEDS"
#: Counter-anomaly window of a protected message: frames that passed the CRC, and how many
#: REPEATED / WRONGSEQUENCE among them make it invalid (two senders alternate: half of them).
COUNTER_WINDOW = 20
MAX_COUNTER_ERRORS = 8

DLC, CRC, REPEATED, WRONGSEQUENCE, TIMEOUT, UNKNOWN = (
    "dlc", "crc", "repeated", "sequence", "timeout", "unknown")
#: Frames missing between two accepted ones (OKSOMELOST): bridged, and counted.
LOST = "lost"
#: A frame of the database that this node does not receive: ignored, not counted.
NOT_FOR_US = "not-for-us"
#: A protected message whose counter window says a second sender is on its identifier.
SUSPECT = "suspect"
#: SecOC verification failures (dbc/secoc.py): wrong MAC, and a stale / replayed freshness value.
AUTH, FRESHNESS = secoc.AUTH, secoc.FRESHNESS
REASONS = (DLC, CRC, REPEATED, WRONGSEQUENCE, TIMEOUT, UNKNOWN, AUTH, FRESHNESS)
#: Receive statuses of an accepted frame.
ACCEPTED = (e2e.OK, e2e.OKSOMELOST)


class _Slot:
    """State of one expected message."""

    def __init__(self, message) -> None:
        self.layout = FastLayout(message)
        self.name = message.name
        self.period = (message.cycle_time or 0) / 1000.0
        self.raw = [0] * len(self.layout.names)
        self.index = {n: i for i, n in enumerate(self.layout.names)}
        self.last_counter: int | None = None
        self.last_ok: float | None = None
        self.timed_out = False
        self.accepted = 0
        self.secoc_failures = {secoc.AUTH: 0, secoc.FRESHNESS: 0}  # this message's
        self.window = [False] * COUNTER_WINDOW  # counter anomaly of each of the last frames
        self.window_pos = 0
        self.window_errors = 0
        self.suspect = False

    def note_counter(self, anomaly: bool) -> bool:
        """Record one CRC-valid frame in the window; True if the message just became suspect."""
        self.window_errors += anomaly - self.window[self.window_pos]
        self.window[self.window_pos] = anomaly
        self.window_pos = (self.window_pos + 1) % COUNTER_WINDOW
        was = self.suspect
        self.suspect = self.window_errors >= MAX_COUNTER_ERRORS
        return self.suspect and not was


class RxValidator:
    """Validates the frames one node receives; keeps the latest good raw values.

    `verifier`: a dbc/secoc.py Verifier (the run's key) for the secured messages; None:
    SecOC off (--no-secoc), bytes 8.. not checked."""

    def __init__(self, db, node: str, verifier: secoc.Verifier | None = None) -> None:
        self.verifier = verifier
        self.slots = {m.frame_id: _Slot(m) for m in db.messages if node in m.receivers}
        self.known = {m.frame_id for m in db.messages}
        self.by_name = {s.name: s for s in self.slots.values()}
        self.counts = dict.fromkeys(REASONS + (LOST, SUSPECT), 0)

    def feed(self, frame_id: int, data: bytes, now: float) -> str:
        """Validate one frame: e2e.OK / OKSOMELOST if accepted, else the reason it was dropped."""
        slot = self.slots.get(frame_id)
        if slot is None:
            if frame_id in self.known:
                return NOT_FOR_US
            self.counts[UNKNOWN] += 1
            return UNKNOWN
        reason, data = self._authentic(slot, data, dry=False)
        if reason is not None:
            self.counts[reason] += 1
            if reason in secoc.REASONS:
                slot.secoc_failures[reason] += 1
            return reason
        if slot.layout.data_id:
            status = e2e.counter_status(slot.last_counter, e2e.counter_of(data))
            if slot.note_counter(status in (e2e.REPEATED, e2e.WRONGSEQUENCE)):
                self.counts[SUSPECT] += 1
            if status == e2e.REPEATED:
                self.counts[REPEATED] += 1
                return REPEATED
            if status == e2e.WRONGSEQUENCE:
                self.counts[WRONGSEQUENCE] += 1
                if e2e.counter_of(data) < e2e.COUNTER_MODULO:
                    slot.last_counter = e2e.counter_of(data)  # resynchronise on the next one
                return WRONGSEQUENCE
            if status == e2e.OKSOMELOST:
                self.counts[LOST] += (e2e.counter_of(data) - slot.last_counter) % e2e.COUNTER_MODULO - 1
            slot.last_counter = e2e.counter_of(data)
        else:
            status = e2e.OK
        slot.layout.decode_into(data, slot.raw)
        slot.last_ok = now
        slot.timed_out = False
        slot.accepted += 1
        return status

    def peek(self, frame_id: int, data: bytes) -> list | None:
        """The raw signal values (slot order) of a frame this node would accept on its
        authenticity (DLC, SecOC freshness and MAC, E2E CRC), or None; nothing is counted and
        no state changes. For a frame a node acts on before its turn to be received: the
        frame that closes a lockstep period. The alive counter is left to `feed`."""
        slot = self.slots.get(frame_id)
        if slot is None:
            return None
        reason, data = self._authentic(slot, data, dry=True)
        if reason is not None:
            return None
        raw = [0] * len(slot.layout.names)
        slot.layout.decode_into(data, raw)
        return raw

    def _authentic(self, slot: _Slot, data: bytes, dry: bool) -> tuple[str | None, bytes | None]:
        """(None, the authentic PDU) of a frame that passes the DLC, SecOC (before E2E: a
        forgery never reaches the E2E state) and the E2E CRC, else (the reason, None); nothing
        counted here. `dry`: SecOC asked without advancing its freshness (`peek`)."""
        layout = slot.layout
        if len(data) != layout.length:
            return DLC, None
        if layout.secured:
            if self.verifier is not None:
                check = self.verifier.check if dry else self.verifier.verify
                verdict = check(layout.data_id, data)
                if verdict != secoc.OK:
                    return verdict, None
            data = data[:layout.authentic]
        if layout.data_id and not e2e.crc_ok(layout.data_id, data, layout.authentic):
            return CRC, None
        return None, data

    def valid(self, name: str, now: float) -> bool:
        """The one verdict per input: a good frame within TIMEOUT_PERIODS periods, and no
        second sender suspected on the identifier."""
        slot = self.by_name[name]
        if slot.last_ok is None or slot.suspect:
            return False
        ok = now - slot.last_ok <= TIMEOUT_PERIODS * slot.period + 1e-9
        if not ok and not slot.timed_out:
            slot.timed_out = True
            self.counts[TIMEOUT] += 1
        return ok

    def raw(self, name: str, signal: str) -> int:
        """The latest accepted raw value of a signal."""
        slot = self.by_name[name]
        return slot.raw[slot.index[signal]]


def count_accepted(counts: dict, validator: RxValidator, frame_id: int, status: str) -> None:
    """Count, by message name, a frame (of a third node) that `validator` accepted."""
    if status in ACCEPTED:
        name = validator.slots[frame_id].name
        counts[name] = counts.get(name, 0) + 1


#: More authentication or freshness failures than this of one message in one run are an
#: attack, or a node with another key, and fail the run (docs/RELIABILITY.md). A genuine
#: sender never fails: CAN's own CRC drops a frame hit on the wire, and its next freshness
#: value is accepted.
SECOC_FAILURE_LIMIT = 3


def secoc_report(validator: RxValidator) -> dict | None:
    """A node's SecOC counts for its report: {"accepted", "auth", "freshness", and "by_message":
    {name: {"auth", "freshness"}} of the messages that failed}; None if off."""
    v = validator.verifier
    if v is None:
        return None
    by_message = {slot.name: {"auth": slot.secoc_failures[AUTH],
                              "freshness": slot.secoc_failures[FRESHNESS]}
                  for slot in validator.slots.values() if any(slot.secoc_failures.values())}
    return {"accepted": v.accepted, "auth": v.counts[AUTH], "freshness": v.counts[FRESHNESS],
            "by_message": by_message}


def secoc_attacks(node: str, report: dict | None) -> list[str]:
    """One line per message of `node` whose SecOC failures exceed SECOC_FAILURE_LIMIT."""
    lines = []
    for name, n in sorted(((report or {}).get("by_message") or {}).items()):
        total = n["auth"] + n["freshness"]
        if total > SECOC_FAILURE_LIMIT:
            lines.append(f"{node}: {name} failed SecOC {total} times ({n['auth']} authentication, "
                         f"{n['freshness']} freshness; more than {SECOC_FAILURE_LIMIT} is an attack "
                         "or a node with another key): every such frame was dropped")
    return lines


def wrong_key(report: dict | None) -> str | None:
    """One line if a node's SecOC accepted nothing while frames failed their MAC, else None."""
    if not report or report["accepted"] or not report["auth"]:
        return None
    return (f"nothing accepted: {report['auth']} frames failed authentication (wrong key?); "
            "the result is not valid")
