"""Replay of a log through the receivers' own validation: every frame of a known message
goes through dbc/rx.py's RxValidator (DLC, CRC, alive counter, the counter window against
a second sender, the DBC timeout), one validator per log channel, as a node on that bus
that receives every message would run it; nothing of that state machine is copied here.

What the log adds to the receivers' view: the statistics per message, the plausibility
of unprotected frames (DBC ranges, Cycle / SimTime in step), the ECU's mode changes and the
rows of the periods: the plant sends REFERENCE_SLIP, BRAKE_DEMAND, [PLANT_TRUTH_A,
PLANT_TRUTH_B] and WHEEL_SPEEDS last, so an accepted WHEEL_SPEEDS frame opens period k
(together with the periods its counter gap says were lost); the ECU's frames after it
belong to period k. The validators' clock is the period count (k times the DBC cycle time
of WHEEL_SPEEDS), so the DBC timeout holds in simulated time whatever the log's clock:
an ECU message older than its timeout at the end of a period is not carried into it (a
killed ECU's last ACTIVE mode is not carried forward).
"""
from __future__ import annotations

from dataclasses import dataclass, field

from dbc.codec import data_id
from dbc.rx import (ACCEPTED, COUNTER_WINDOW, CRC, DLC, LOST, REPEATED, SUSPECT, WRONGSEQUENCE,
                    RxValidator)
from tools.analysis.inspection.columns import NO_MODE, PLANT_COLUMNS
from tools.analysis.inspection.reading import LogData, _reason

#: The receiving node of the log's validators: every message of the database.
LISTENER = "LOG"


class _Heard:
    """A DBC message as the log hears it: received by LISTENER, the rest as in the DBC."""

    def __init__(self, message) -> None:
        self._message = message
        self.receivers = {LISTENER}

    def __getattr__(self, name):
        return getattr(self._message, name)


class _Listening:
    """The database seen by a node that receives every message (RxValidator's input)."""

    def __init__(self, db) -> None:
        self.messages = [_Heard(m) for m in db.messages]


class MessageStats:
    """What the log shows of one message (or unknown identifier): arrivals and verdicts."""

    def __init__(self, message=None, key=None) -> None:
        self.message = message
        self.key = key
        self.times: list[float] = []
        self.sim: list[int] = []  # the period of each frame
        self.dlc = self.crc = self.repeated = self.sequence = self.lost = self.implausible = 0
        self.checked = 0  # frames that passed the DLC and CRC (the counter window's frames)
        self.suspect = False
        self.suspect_episodes = 0


@dataclass
class Replayed:
    """The outcome of a replay: statistics, period rows, mode events, warnings."""

    stats: dict
    unknown: dict
    special: dict
    plant_rows: list
    ecu_rows: list
    ecu_valid: list  # per ECU row: message name -> valid at the end of the period (dbc/rx.py)
    fresh_rows: list
    ws_ok: list
    mode_events: list
    rx_stats: dict | None
    periods: int
    period: float | None
    warnings: list = field(default_factory=list)


#: unprotected periodic messages with signals that step from frame to frame: (signal, lowest
#: and highest step as a multiple of the unit, the unit: 1 or the WHEEL_SPEEDS period, modulo);
#: the protected messages (the ECU's included) have their alive counter instead
SEQUENCES = {"PLANT_TRUTH_B": (("SimTime", 1, 12, "period", None),)}


def plausible(m, decoded: dict, seq_last: dict, seq_rejected: dict, period: float | None) -> bool:
    """An unprotected frame within its DBC ranges and, for SEQUENCES, in step with the last
    accepted one (or with the last rejected one: two in step resynchronise)."""
    for sig in m.signals:
        v = decoded.get(sig.name)
        if v is None:
            continue
        if (sig.minimum is not None and v < sig.minimum - 1e-6 * max(1.0, abs(sig.minimum))) or \
                (sig.maximum is not None and v > sig.maximum + 1e-6 * max(1.0, abs(sig.maximum))):
            return False
    rules = SEQUENCES.get(m.name)
    if rules is None or any(r[0] not in decoded for r in rules):
        return True
    values = tuple(decoded[r[0]] for r in rules)

    def in_step(last) -> bool:
        for (_, lo, hi, unit, modulo), v, before in zip(rules, values, last):
            step = (period or 0.005) if unit == "period" else 1
            d = v - before
            if modulo:
                d %= modulo
            if not lo * step - 1e-9 <= d <= hi * step + 1e-9:
                return False
        return True

    if m.name not in seq_last or in_step(seq_last[m.name]) or \
            (m.name in seq_rejected and in_step(seq_rejected[m.name])):
        seq_last[m.name] = values
        seq_rejected.pop(m.name, None)
        return True
    seq_rejected[m.name] = values
    return False


def replay(log: LogData, db) -> Replayed:
    """Every frame of the log through the receive validation, in file order."""
    by_key = {(m.frame_id, bool(m.is_extended_frame)): m for m in db.messages}
    names = {m.name for m in db.messages}
    ws = db.get_message_by_name("WHEEL_SPEEDS") if "WHEEL_SPEEDS" in names else None
    period = (ws.cycle_time or 5) / 1000.0 if ws is not None else None
    ws_key = (ws.frame_id, bool(ws.is_extended_frame)) if ws is not None else None
    ecu_names = {m.name for m in db.messages if "ECU" in (m.senders or [])}
    plant_names = {c[2] for c in PLANT_COLUMNS}
    warnings = list(log.warnings)
    listening = _Listening(db)
    validators: dict = {}  # log channel -> RxValidator (one receiver per bus)

    stats: dict = {}
    unknown: dict = {}
    special = {"error_frames": 0, "remote_frames": 0}
    latest: dict[str, dict] = {}  # message name -> its latest good decoded signals
    fresh: set[str] = set()  # plant messages received since the last WHEEL_SPEEDS
    plant_rows: list[dict] = []
    ecu_rows: list[dict] = []
    ecu_valid: list[dict] = []
    fresh_rows: list[set] = []
    ws_ok: list[bool] = []
    mode_events: list[dict] = []
    last_mode = None
    rx_stats = None
    n_ws = 0  # periods opened so far (accepted WHEEL_SPEEDS frames and the ones they say were lost)
    ecu_open = False  # a period whose ECU values are still to come
    seq_last: dict[str, float] = {}  # the sequence signal of the last accepted unprotected frame
    seq_rejected: dict[str, float] = {}  # ... of the last one out of step (two in step: resync)
    t_log = log.frames[0].timestamp

    def valid(name: str, now: float) -> bool:
        """The validators' verdict on a message at `now` (within its DBC timeout)."""
        return any(v.valid(name, now) for v in validators.values())

    def close_period() -> None:
        """The ECU's values of the period n_ws - 1: each message only within its timeout."""
        nonlocal last_mode
        now = (n_ws - 1) * period if period else t_log
        ok = {n: valid(n, now) for n in ecu_names}
        ecu_rows.append({n: latest.get(n) if ok[n] else None for n in ecu_names})
        ecu_valid.append(ok)
        if last_mode is not None and last_mode != NO_MODE and "ECU_DIAG" in ok and not ok["ECU_DIAG"]:
            mode_events.append({"period": n_ws - 1, "from": last_mode, "to": NO_MODE,
                                "fault_reason": 0, "closing": True, "n_ws": n_ws,
                                "log_time": t_log})
            last_mode = NO_MODE

    for fr in log.frames:
        t_log = fr.timestamp
        if fr.error:
            special["error_frames"] += 1
            continue
        if fr.remote:
            special["remote_frames"] += 1
            continue
        key = (fr.arbitration_id, fr.extended)
        m = by_key.get(key)
        if m is None:
            u = unknown.setdefault(key, MessageStats(key=key))
            u.times.append(fr.timestamp)
            continue
        s = stats.get(m.name)
        if s is None:
            s = stats[m.name] = MessageStats(m)
        is_ws = key == ws_key
        # the period this frame belongs to: the plant's frames open it, the ECU's close it
        s.sim.append(n_ws - 1 if m.name in ecu_names else n_ws)
        s.times.append(fr.timestamp)
        rx = validators.get(fr.channel)
        if rx is None:
            rx = validators[fr.channel] = RxValidator(listening, LISTENER)
        lost_before, suspect_before = rx.counts[LOST], rx.counts[SUSPECT]
        status = rx.feed(m.frame_id, fr.data, s.sim[-1] * period if period else fr.timestamp)
        good = status in ACCEPTED
        lost_here = rx.counts[LOST] - lost_before  # frames missing before this one (counter gap)
        s.lost += lost_here
        if status == DLC:
            s.dlc += 1
        elif status == CRC:
            s.crc += 1
        else:
            s.checked += 1
            if status == REPEATED:
                s.repeated += 1
            elif status == WRONGSEQUENCE:
                s.sequence += 1
        slot = rx.slots[m.frame_id]
        if rx.counts[SUSPECT] > suspect_before:
            s.suspect_episodes += 1
            where = f"{log.path}:{fr.line}" if fr.line else log.path
            warnings.append(
                f"{where}: {m.name}: the alive counter breaks its sequence in "
                f"{slot.window_errors} of the last {min(s.checked, COUNTER_WINDOW)} frames from "
                f"{fr.timestamp - log.frames[0].timestamp:.3f} s of the log on: a second "
                f"sender on 0x{m.frame_id:03X}; its values and the periods counted from "
                "it are not the plant's")
        s.suspect = slot.suspect
        if good:
            try:
                decoded = m.decode(fr.data, decode_choices=False)
            except Exception as exc:  # noqa: BLE001 - a frame cantools cannot decode
                good = False
                where = f"{log.path}:{fr.line}" if fr.line else log.path
                warnings.append(f"{where}: {m.name} not decodable: {_reason(exc)}")
            else:
                if not data_id(m) and not plausible(m, decoded, seq_last, seq_rejected, period):
                    s.implausible += 1  # junk on an unprotected identifier (a third node)
                    good = False
                else:
                    latest[m.name] = decoded
        if good and m.name in plant_names:
            fresh.add(m.name)
        if good and m.name == "ECU_DIAG":
            d = latest["ECU_DIAG"]
            mode, reason = int(d.get("Mode", -1)), int(d.get("FaultReason", 0))
            if mode != last_mode:
                mode_events.append({"period": n_ws - 1, "from": last_mode, "to": mode,
                                    "fault_reason": reason, "closing": ecu_open, "n_ws": n_ws,
                                    "log_time": fr.timestamp})
                last_mode = mode
            if ecu_open:  # the first ECU cycle after WHEEL_SPEEDS k closes period k
                close_period()
                ecu_open = False
        if good and m.name == "ECU_RX_STATS":
            rx_stats = {k: int(v) for k, v in latest["ECU_RX_STATS"].items()}
        if is_ws and good:  # period k opens; so do the ones its counter says were lost
            if s.suspect:  # two senders: a counter gap says nothing about lost periods
                lost_here = 0
            for j in range(lost_here + 1):
                if ecu_open:  # no ECU cycle in the period (or no ECU at all)
                    close_period()
                ecu_open = True
                last = j == lost_here
                plant_rows.append({n: latest.get(n) for n in plant_names})
                fresh_rows.append(fresh if last else set())
                ws_ok.append(last)
                n_ws += 1
            fresh = set()
    if ecu_open:
        close_period()
    for e in mode_events:  # ECU cycles after the plant's last period (realtime: it runs on)
        closing, seen = e.pop("closing"), e.pop("n_ws")
        e["after_last_period"] = bool(n_ws) and seen == n_ws and not closing
    return Replayed(stats, unknown, special, plant_rows, ecu_rows, ecu_valid, fresh_rows, ws_ok,
                    mode_events, rx_stats, n_ws, period, warnings)
