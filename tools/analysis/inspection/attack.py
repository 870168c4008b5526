"""Signs of an attacker on the bus that a log shows (issue 10): two frames at one alive counter
with different data, and valve commands that answer another period than the plant's latest.

A genuine E2E sender never sends two different payloads with the same counter back to back
(a repeated frame, fault `stale`, repeats the data too): a counter-following injector
(`--fault follow:MSG:N`) does. In lockstep the ECU's VALVE_CMD answers the PlantPeriod of
the BRAKE_DEMAND just before it; a replayed or injected command answers another one. Only
frames with a valid CRC count (a corrupted frame is a fault, not an attack)."""
from __future__ import annotations

from dbc import e2e
from dbc.codec import authentic_length, data_id


def attack_signs(frames, db) -> tuple[dict, list[str]]:
    """({"twin_counter_frames": {msg: n}, "valve_cmd_other_period": n}, warnings) of a log's
    frames (tools/analysis/inspection/reading.py Frame, in log order)."""
    by_id = {m.frame_id: m for m in db.messages}
    last: dict[int, bytes] = {}
    twins: dict[str, int] = {}
    plant_period = None
    other = 0
    for fr in frames:
        if fr.extended or fr.remote or fr.error:
            continue
        m = by_id.get(fr.arbitration_id)
        data = bytes(fr.data)
        if m is None or len(data) != m.length:
            continue
        did = data_id(m)
        if did:
            if not e2e.crc_ok(did, data, authentic_length(m)):
                continue
            prev = last.get(m.frame_id)
            if prev is not None and e2e.counter_of(prev) == e2e.counter_of(data) and prev != data:
                twins[m.name] = twins.get(m.name, 0) + 1
            last[m.frame_id] = data
        if m.name == "BRAKE_DEMAND" and "PlantPeriod" in m.signal_tree:
            plant_period = m.decode(data, scaling=False, decode_choices=False)["PlantPeriod"]
        elif m.name == "VALVE_CMD" and plant_period is not None and "AnswersPeriod" in m.signal_tree:
            if m.decode(data, scaling=False, decode_choices=False)["AnswersPeriod"] != plant_period:
                other += 1
    warnings = []
    for name, n in twins.items():
        warnings.append(f"{name}: {n} frame(s) with the alive counter of the frame before and other "
                        "data: a second sender that follows the counter (an injector)")
    if other:
        warnings.append(f"VALVE_CMD: {other} frame(s) answer another period than the latest "
                        "BRAKE_DEMAND.PlantPeriod (injected, replayed or stale commands)")
    return {"twin_counter_frames": twins, "valve_cmd_other_period": other}, warnings
