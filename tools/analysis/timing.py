"""`abs-sim timing`: worst-case bus load and response times of the frames in a DBC.

Frame length. A classic CAN frame with s data bytes is at most

    C = 55 + 10 s bits   (11-bit identifier)
    C = 80 + 10 s bits   (29-bit identifier)

with worst-case bit stuffing and the 3-bit interframe space included; the
frame time is C / bitrate (an 8-byte standard frame: 135 bits, 270 us at
500 kbit/s).

A CAN FD frame (the DBC's VFrameFormat StandardCAN_FD / ExtendedCAN_FD) with
n data bytes is at most (dbc/frames.py fd_frame_bits, after Linux
include/linux/can/length.h can_frame_bits(), ISO 11898-1:2015)

    S(L) = L + floor((L - 1) / 4)        worst-case dynamic stuffing of L bits
    C    = S(22 + 8 n) + CRCF + 9 + 3   (41 instead of 22 with a 29-bit identifier)
    CRCF = 28 for n <= 16 (CRC-17), 33 above (CRC-21)

bits (20 bytes: 272). With bit-rate switch (the DBC's CANFD_BRS, default 1)
34 of them go at the nominal rate (SOF .. BRS stuffed, CRC delimiter, ACK,
EOF, intermission) and the rest at the data rate: C = 34 / f_nominal +
(bits - 34) / f_data (20 bytes at 500 k / 2 M: 187 us); without a data
rate every bit goes at the nominal rate (544 us).

Response time. The revised analysis of Davis, Burns, Bril and Lukkien,
"Controller Area Network (CAN) schedulability analysis: Refuted, revisited
and revised", Real-Time Systems 35 (2007) 239-272. For message m with period
T_m, queuing jitter J_m and frame time C_m (lower identifier = higher
priority; hp(m) the messages of higher priority, hep(m) = hp(m) + m):

    B_m   = max C_k over the messages of lower priority (0 for the lowest)
    t_m   = B_m + sum_{k in hep(m)} ceil((t_m + J_k) / T_k) C_k,   from t_m = C_m
    Q_m   = ceil((t_m + J_m) / T_m)
    w(q)  = B_m + q C_m + sum_{k in hp(m)} ceil((w(q) + J_k + tau_bit) / T_k) C_k,
            from w(q) = B_m + q C_m, for q = 0 .. Q_m - 1
    R(q)  = J_m + w(q) - q T_m + C_m
    R_m   = max_q R(q)

tau_bit = 1 / bitrate. The busy period t_m may hold several instances of m
(Q_m > 1), and a later instance can have the longest response time: the flaw
of the original analysis that the paper corrects. The worst-case bus load is
sum C_k / T_k.

Choices:
- Deadline = period (D = T).
- Queuing jitter J = 0 unless given (`jitter_s`: one value in seconds for
  every message, or a mapping name -> seconds).
- Messages without a cycle time (GenMsgCycleTime 0 or absent) have no bound
  on their arrivals: they are left out of the load and of the interference,
  still count as blocking frames for higher-priority messages (a frame on the
  wire is not pre-empted, whatever its period), and are listed with period,
  WCRT, deadline and verdict None.
- Divergence: if the load of hep(m) exceeds 1 the busy period has no bound,
  and m's WCRT is None (unschedulable). Below 1 the busy period is bounded
  by (B_m + sum_{hep} (1 + J_k/T_k) C_k) / (1 - U_hep); at exactly 1 the
  iteration is capped at 1000 times the longest period. A fixed point not
  found within the bound or MAX_ITERATIONS gives WCRT None.
- The verdict `schedulable` needs every analysed R <= D and a total load < 1.

Arithmetic is exact (fractions of a second); results are converted to floats
(ms, us) only at the end.
"""
from __future__ import annotations

import math
from fractions import Fraction
from numbers import Real
from pathlib import Path

import cantools

from dbc.frames import FD_NOMINAL_BITS, fd_frame_bits, frame_bits

MAX_ITERATIONS = 100_000


def load_database(path):
    """The cantools database at path; ValueError with a one-line reason if it cannot be read."""
    p = Path(path)
    if not p.exists():
        raise ValueError(f"DBC file not found: {p}")
    if not p.is_file():
        raise ValueError(f"DBC path is not a file: {p}")
    try:
        db = cantools.database.load_file(str(p), database_format="dbc")
    except (OSError, UnicodeDecodeError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ValueError(f"cannot read DBC file {p}: {reason}") from None
    if not db.messages:
        raise ValueError(f"DBC file {p} defines no messages")
    return db


def _priority(msg) -> tuple:
    """Arbitration order: base identifier, then standard before extended, then the extended bits."""
    fid = msg.frame_id
    if msg.is_extended_frame:
        return (fid >> 18, 1, fid & 0x3FFFF)
    return (fid, 0, 0)


def _jitter(jitter_s, name: str) -> Fraction:
    """Queuing jitter of one message in seconds (exact)."""
    if jitter_s is None:
        return Fraction(0)
    value = jitter_s.get(name, 0) if isinstance(jitter_s, dict) else jitter_s
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value) or value < 0:
        raise ValueError(f"jitter of {name} must be a finite number >= 0 s, got {value!r}")
    return Fraction(value)


def _fixed_point(start: Fraction, step, limit: Fraction) -> Fraction | None:
    """Iterate x = step(x) from start to a fixed point; None if x exceeds limit or the iterations run out."""
    x = start
    for _ in range(MAX_ITERATIONS):
        nxt = step(x)
        if nxt == x:
            return x
        if nxt > limit:
            return None
        x = nxt
    return None


def _busy_limit(blocking: Fraction, hep: list[dict]) -> Fraction | None:
    """An upper bound of the level busy period, or None if it has none (load of hep > 1)."""
    u = sum((k["C"] / k["T"] for k in hep), Fraction(0))
    if u > 1:
        return None
    if u == 1:
        return blocking + 1000 * max(k["T"] for k in hep) + sum(k["J"] + k["C"] for k in hep)
    return (blocking + sum(((1 + k["J"] / k["T"]) * k["C"] for k in hep), Fraction(0))) / (1 - u)


def _queue_limit(base: Fraction, hp: list[dict], tau: Fraction) -> Fraction:
    """An upper bound of w(q): the load of hp(m) is below 1 whenever that of hep(m) is at most 1."""
    u = sum((k["C"] / k["T"] for k in hp), Fraction(0))
    return (base + sum(((1 + (k["J"] + tau) / k["T"]) * k["C"] for k in hp), Fraction(0))) / (1 - u)


def _response_time(m: dict, hp: list[dict], blocking: Fraction, tau: Fraction) -> dict:
    """WCRT of one periodic message by the revised analysis; wcrt None if unbounded."""
    hep = hp + [m]
    out = {"busy_period": None, "instances": None, "worst_instance": None, "wcrt": None}
    limit = _busy_limit(blocking, hep)
    if limit is None:
        return out

    def busy(t):
        return blocking + sum((math.ceil((t + k["J"]) / k["T"]) * k["C"] for k in hep), Fraction(0))

    t = _fixed_point(m["C"], busy, limit)
    if t is None:
        return out
    q_count = math.ceil((t + m["J"]) / m["T"])
    out["busy_period"], out["instances"] = t, q_count
    worst, worst_q = None, None
    for q in range(q_count):
        base = blocking + q * m["C"]

        def queue(w, base=base):
            return base + sum((math.ceil((w + k["J"] + tau) / k["T"]) * k["C"] for k in hp), Fraction(0))

        w = _fixed_point(base, queue, _queue_limit(base, hp, tau))
        if w is None:
            return out
        r = m["J"] + w - q * m["T"] + m["C"]
        if worst is None or r > worst:
            worst, worst_q = r, q
    out["wcrt"], out["worst_instance"] = worst, worst_q
    return out


def _brs(msg) -> bool:
    """The DBC's CANFD_BRS of an FD message (default: its BA_DEF_DEF_, else 1)."""
    dbc = getattr(msg, "dbc", None)
    attr = dbc.attributes.get("CANFD_BRS") if dbc is not None else None
    if attr is None:
        return True
    return str(attr.value) not in ("0", "False")


def analyse(db, bitrate: int = 500000, jitter_s=None, data_bitrate: int | None = 2_000_000) -> dict:
    """Worst-case bus load and the revised WCRT of every frame of a cantools database (see
    module docstring); CAN FD frames with bit-rate switch send their data phase at
    `data_bitrate` (None: every bit at `bitrate`)."""
    if isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0:
        raise ValueError(f"bitrate must be a positive integer (bit/s), got {bitrate!r}")
    if data_bitrate is not None and (isinstance(data_bitrate, bool) or not isinstance(data_bitrate, int)
                                     or data_bitrate < bitrate):
        raise ValueError(f"data bitrate must be a whole number of bit/s >= the nominal {bitrate}, "
                         f"got {data_bitrate!r}")
    tau = Fraction(1, bitrate)
    msgs = sorted(db.messages, key=_priority)
    seen = {}
    for msg in msgs:
        key = (msg.frame_id, msg.is_extended_frame)
        if key in seen:
            raise ValueError(f"frames {seen[key]} and {msg.name} share the identifier {msg.frame_id:#x}")
        seen[key] = msg.name
    if isinstance(jitter_s, dict):
        unknown = sorted(set(jitter_s) - {m.name for m in msgs})
        if unknown:
            raise ValueError(f"jitter given for unknown messages: {', '.join(map(str, unknown))}")
    rows = []
    for msg in msgs:
        fd = bool(getattr(msg, "is_fd", False))
        brs = fd and data_bitrate is not None and _brs(msg)
        try:
            if fd:
                bits = fd_frame_bits(msg.length, msg.is_extended_frame)
            else:
                bits = frame_bits(msg.length, msg.is_extended_frame)
        except ValueError as exc:
            raise ValueError(f"{msg.name}: {exc}") from None
        if brs:
            c = Fraction(FD_NOMINAL_BITS, bitrate) + Fraction(bits - FD_NOMINAL_BITS, data_bitrate)
        else:
            c = Fraction(bits, bitrate)
        cycle = msg.cycle_time
        period = Fraction(cycle) / 1000 if cycle else None
        if period is not None and period < 0:
            raise ValueError(f"{msg.name} has a negative cycle time {cycle}")
        rows.append({"msg": msg, "bits": bits, "C": c, "T": period, "fd": fd, "brs": brs,
                     "J": _jitter(jitter_s, msg.name)})

    load = sum((r["C"] / r["T"] for r in rows if r["T"] is not None), Fraction(0))
    messages = []
    all_ok = True
    for i, r in enumerate(rows):
        msg = r["msg"]
        blocking = max((lo["C"] for lo in rows[i + 1:]), default=Fraction(0))
        entry = {
            "name": msg.name,
            "id": msg.frame_id,
            "extended": bool(msg.is_extended_frame),
            "dlc": msg.length,
            "fd": r["fd"],
            "brs": r["brs"],
            "period_ms": None,
            "frame_bits": r["bits"],
            "frame_time_us": float(r["C"] * 1_000_000),
            "blocking_us": float(blocking * 1_000_000),
            "busy_period_ms": None,
            "instances": None,
            "worst_instance": None,
            "wcrt_ms": None,
            "deadline_ms": None,
            "schedulable": None,
        }
        if r["T"] is not None:
            hp = [k for k in rows[:i] if k["T"] is not None]
            res = _response_time(r, hp, blocking, tau)
            deadline = r["T"]
            ok = res["wcrt"] is not None and res["wcrt"] <= deadline
            all_ok = all_ok and ok
            entry.update({
                "period_ms": float(r["T"] * 1000),
                "busy_period_ms": None if res["busy_period"] is None else float(res["busy_period"] * 1000),
                "instances": res["instances"],
                "worst_instance": res["worst_instance"],
                "wcrt_ms": None if res["wcrt"] is None else float(res["wcrt"] * 1000),
                "deadline_ms": float(deadline * 1000),
                "schedulable": ok,
            })
        messages.append(entry)
    return {
        "bitrate": bitrate,
        "data_bitrate": data_bitrate,
        "tau_bit_us": float(tau * 1_000_000),
        "bus_load_worst_case": float(load),
        "schedulable": bool(all_ok and load < 1),
        "not_analysed": [m["name"] for m in messages if m["period_ms"] is None],
        "messages": messages,
    }


def _cell(value, fmt: str) -> str:
    """One table cell; None as n/a."""
    return "n/a" if value is None else format(value, fmt)


def text(report: dict) -> str:
    """The report as a table, the load and the verdict."""
    fd = any(m.get("fd") for m in report["messages"])
    rates = f"{report['bitrate']} bit/s"
    if fd:
        data = report.get("data_bitrate")
        rates += f", CAN FD data phase {data} bit/s" if data else ", CAN FD without bit-rate switch"
    title = (f"CAN bus at {rates} (revised analysis, Davis et al. 2007; "
             "J = 0 unless given, deadline = period)")
    header = (f"{'name':<16}{'id':>7}{'dlc':>4}{'period ms':>10}{'C us':>8}{'WCRT ms':>9}"
              f"{'deadline ms':>12}  ok" + ("  frame" if fd else ""))
    lines = [title, header]
    for m in report["messages"]:
        ok = "n/a" if m["schedulable"] is None else ("yes" if m["schedulable"] else "NO")
        fid = f"{m['id']:#x}"
        lines.append(f"{m['name']:<16}{fid:>7}{m['dlc']:>4}"
                     f"{_cell(m['period_ms'], 'g'):>10}{m['frame_time_us']:>8.0f}"
                     f"{_cell(m['wcrt_ms'], '.3f'):>9}{_cell(m['deadline_ms'], 'g'):>12}  {ok:<3}"
                     + (("  FD+BRS" if m.get("brs") else "  FD" if m.get("fd") else "  classic")
                        if fd else ""))
    lines.append(f"worst-case bus load: {100 * report['bus_load_worst_case']:.2f} %")
    if report["not_analysed"]:
        lines.append("not analysed (no cycle time): " + ", ".join(report["not_analysed"]))
    lines.append("verdict: " + ("schedulable" if report["schedulable"] else "NOT schedulable"))
    return "\n".join(lines)
