"""Attackers who read the bus (issue 10 item 2): the counter-following injector
(`--fault follow:MSG:N`), a replayed recording (`--fault replay:MSG[:START]`), and an
earlier run's frames replayed into a live `abs-sim run` through the hub by a plain
python-can client.

Without authentication (`--no-secoc`) the E2E checks cannot stop an attacker who follows
the counter: these tests hold what the attack does then and that the run says so (the
third node's accepted frames, inspect's warnings, a non-zero exit when a live run is
ruined), never a silently wrong result. With SecOC (the default) none of the attackers'
frames is accepted and the stop is the nominal one.
"""
from __future__ import annotations

import json
import socket
import time
from dataclasses import replace
from pathlib import Path

import can
import pytest

from dbc.bus import can_id, close_bus
from dbc.codec import Codec
from dbc import e2e
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import ADVERSARIAL, FaultError, parse_fault
from tools.analysis.kpi import trace_kpis
from tests.test_system import _children_of, _cli_start, _finish, _wait_until

PAPER = RunConfig(load_scenario("paper", "paper"), "odafnc", "table", "fixed")
NOMINAL = 82.48167618565512  # m, abs-sim simulate --scenario paper (issue 12 sensors and estimate, after issue 9's law)
GOLDEN = Path(__file__).parent / "data" / "golden_ecu.log"
ID = {m.name: m.frame_id for m in Codec().db.messages}


def attacked(spec: str, seed: int = 1, secoc: bool = True):
    trace = run(replace(PAPER, faults=(parse_fault(spec),), seed=seed, secoc=secoc))
    return trace, trace_kpis(trace)


@pytest.mark.parametrize("spec", ["follow:VALVE_CMD:2", "follow:WHEEL_SPEEDS:1", "follow:BRAKE_DEMAND:3",
                                  "replay:VALVE_CMD", "replay:WHEEL_SPEEDS:0.5", "replay:ECU_DIAG:0"])
def test_attack_specs_read_back(spec):
    f = parse_fault(spec)
    assert parse_fault(str(f)) == f and str(f) == spec


def test_replay_starts_at_2_s_unless_told():
    assert parse_fault("replay:VALVE_CMD").start == 2.0
    with pytest.raises(FaultError, match="replay needs MSG"):
        parse_fault("replay:NOPE")


@pytest.mark.parametrize("msg, receiver", [("VALVE_CMD", "plant"), ("WHEEL_SPEEDS", "ecu")])
def test_a_counter_follower_passes_every_e2e_check_and_the_run_counts_it(msg, receiver):
    """Every injected frame is accepted and each genuine frame after it counts as REPEATED:
    one bad counter in three stays under the counter window (no suspect episode). E2E only."""
    trace, k = attacked(f"follow:{msg}:2", secoc=False)
    third = trace.meta["third_node"]
    rejected = trace.meta[f"{receiver}_rejected_frames"]
    assert third["sent"] > 1000 and third["accepted"][receiver] == {msg: third["sent"]}
    assert rejected["repeated"] == third["sent"] and rejected["suspect"] == 0
    # issue 12: the forged zero wheel speeds fail the ECU's wheel plausibility check (a wheel
    # below 10 % of the reference for 0.5 s while regulating): FAILSAFE; E2E alone saw nothing
    assert trace.meta["failsafe_entries"] == (1 if msg == "WHEEL_SPEEDS" else 0)
    # without authentication the stop is ruined (measured: 185.1 m and 199.8 m; nominal 82.5 m;
    # issue 12: WHEEL_SPEEDS 115.2 m, the FAILSAFE after the plausibility check ends it sooner)
    d = k["stopping_distance_m"]
    assert d is None or d > (1.3 if msg == "WHEEL_SPEEDS" else 1.5) * NOMINAL


@pytest.mark.parametrize("spec, receiver", [("follow:VALVE_CMD:2", "plant"),
                                             ("follow:WHEEL_SPEEDS:2", "ecu"),
                                             ("replay:VALVE_CMD", "plant"),
                                             ("replay:WHEEL_SPEEDS", "ecu")])
def test_with_secoc_no_attacker_frame_is_accepted_and_the_stop_is_nominal(spec, receiver):
    """SecOC verifies before E2E: the follower has no key and the replayer's freshness values
    are old, so every frame of theirs is dropped (counted) and the genuine stream is untouched
    (the "Done when" of issue 10: within 1 % of nominal; measured: exactly nominal)."""
    trace, k = attacked(spec)
    third = trace.meta["third_node"]
    rejected = trace.meta[f"{receiver}_rejected_frames"]
    assert third["sent"] > 700 and third["accepted"][receiver] == {}
    assert rejected["auth"] + rejected["freshness"] == third["sent"]
    assert rejected["repeated"] == 0 and rejected["suspect"] == 0
    assert trace.meta["failsafe_entries"] == 0 and trace.meta["fallback_periods"] == 0
    assert abs(k["stopping_distance_m"] / NOMINAL - 1) < 0.01


def test_the_follower_sends_the_adversarial_content_with_the_next_counter():
    from tools.harness.faults import ThirdNode

    codec = Codec()
    node = ThirdNode((parse_fault("follow:VALVE_CMD:2"),), 0, Codec(), 0.005)
    genuine = [codec.encode("VALVE_CMD", {"DutyBuildFront": 9, "DutyDumpFront": 0, "DutyBuildRear": 9,
                                          "DutyDumpRear": 0, "AnswersPeriod": k}, scaling=False)
               for k in range(2)]
    node.observe(genuine[:1])
    assert node.frames(0) == []  # after every second genuine frame only
    node.observe(genuine[1:])
    (fid, data), = node.frames(1)
    raw = codec.decode(fid, data, scaling=False)
    assert fid == ID["VALVE_CMD"] and e2e.crc_ok(2562, data)
    assert raw["AliveCounter"] == (e2e.counter_of(genuine[1][1]) + 1) % e2e.COUNTER_MODULO
    assert {s: raw[s] for s in ADVERSARIAL["VALVE_CMD"]} == ADVERSARIAL["VALVE_CMD"]
    assert raw["AnswersPeriod"] == 2  # the period the genuine command of the next period answers


def test_replay_sends_the_recorded_genuine_frames_in_order_from_start():
    trace, k = attacked("replay:WHEEL_SPEEDS:1", secoc=False)
    third = trace.meta["third_node"]
    periods = len(trace.t) - 1
    assert third["sent"] == periods - 200  # one per period from t = 1 s (period 200)
    assert trace.meta["ecu_rejected_frames"]["sequence"] > 0  # old counters: detected, ...
    assert k["stopping_distance_m"] > NOMINAL  # ... but not harmless without authentication


def test_follow_in_run_equals_simulate(tmp_path):
    done = _finish(_cli_start(["run", "--scenario", "paper", "--preset", "paper", "--reference", "table", "--fault",
                               "follow:VALVE_CMD:2", "--seed", "1", "--json", "--log",
                               str(tmp_path / "run.log")], tmp_path))
    r = done.json()
    trace, k = attacked("follow:VALVE_CMD:2")
    assert r["stopping_distance_m"] == k["stopping_distance_m"] == NOMINAL
    assert r["third_node"]["sent"] == trace.meta["third_node"]["sent"] > 700
    assert r["third_node"]["accepted"]["plant"] == trace.meta["third_node"]["accepted"]["plant"] == {}
    from tools.cli import main

    assert main(["inspect", str(tmp_path / "run.log"), "--preset", "paper", "--json"]) == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _simulate_kpis(*argv) -> dict:
    """The KPIs of `abs-sim simulate --json` with these options, in-process."""
    import contextlib
    import io

    from tools.cli import main

    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        assert main(["simulate", "--json", *argv]) == 0
    return json.loads(out.getvalue())


#: The KPIs a live run under attack must share with `simulate` exactly.
KPI_KEYS = ("stopping_distance_m", "stopping_time_s", "wheel_lock_s", "slip_rms_error",
            "vehicle_speed_error_rms", "failsafe_entries")


def _live_run(tmp_path, attack, *argv):
    """`abs-sim run --json` of the paper stop with `attack(bus, proc)` run by a plain python-can
    client on its hub once the run has started: (the finished run, what attack returned)."""
    port = _free_port()
    proc = _cli_start(["run", "--scenario", "paper", "--preset", "paper", "--json", "--hub-port", str(port),
                       "--log", str(tmp_path / "run.log"), *argv], tmp_path)
    try:
        work = _wait_until(lambda: list(tmp_path.glob("abs-run-*")), 60, "the work directory")[0]
        _wait_until(lambda: (work / "go").exists(), 60, "the start of the run")
        bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/", receive_own_messages=False)
        try:
            got = attack(bus, proc)
        finally:
            close_bus(bus)  # the hub may have closed the connection first
    finally:
        done = _finish(proc)
    assert not done.left
    return done, got


def _send(bus, fid: int, data: bytes) -> None:
    fd = len(data) > 8  # the secured frames are CAN FD (a classic frame has at most 8 bytes)
    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd,
                         bitrate_switch=fd))


def _next_counter(m, genuine: bytes) -> bytes:
    """`genuine` with the next alive counter and a valid E2E CRC, and the next freshness value:
    all an attacker without the key can make (its MAC is the genuine one's, for other data)."""
    from dbc.codec import authentic_length, data_id

    n = authentic_length(m)
    pdu = bytearray(genuine[:n])
    e2e.protect(data_id(m), pdu, (e2e.counter_of(genuine) + 1) % e2e.COUNTER_MODULO, n)
    fv = (int.from_bytes(genuine[n:n + 4], "big") + 1) % (1 << 32)
    return bytes(pdu) + fv.to_bytes(4, "big") + genuine[n + 4:]


def test_forged_ecu_reports_at_the_worst_moment_leave_the_stop_bit_identical(tmp_path):
    """Right after the 240th WHEEL_SPEEDS (t about 1.2 s), before the ECU answers, a plain
    python-can client sends ECU_DIAG as DLC 0, as a classic 8-byte frame, as the ECU's last
    one with the next counter and a valid CRC, and that last one replayed; and the next-counter
    copy of ECU_REFSPEED, ECU_CTRL_FRONT and ECU_RX_STATS. The lockstep waits for the ECU's own
    ECU_DIAG, nothing forged is accepted, and the run equals `simulate`, exit 0 (at most 3
    SecOC failures of a message are not yet an attack). Before: the first frame alone ended
    the plant's wait, every later command was a period late (102.2 m, FAILSAFE, exit 1)."""
    db = Codec().db
    reports = ("ECU_DIAG", "ECU_REFSPEED", "ECU_CTRL_FRONT", "ECU_RX_STATS")

    def attack(bus, proc):
        last, seen, sent = {}, 0, []
        while seen < 240:
            m = bus.recv(30)
            assert m is not None, "the run's frames did not arrive"
            last[m.arbitration_id] = bytes(m.data)
            seen += m.arbitration_id == ID["WHEEL_SPEEDS"]
        diag = last[ID["ECU_DIAG"]]
        frames = [(ID["ECU_DIAG"], b""), (ID["ECU_DIAG"], bytes(8)),
                  (ID["ECU_DIAG"], _next_counter(db.get_message_by_name("ECU_DIAG"), diag)),
                  (ID["ECU_DIAG"], diag)]
        frames += [(ID[name], _next_counter(db.get_message_by_name(name), last[ID[name]]))
                   for name in reports[1:]]
        for fid, data in frames:
            _send(bus, fid, data)
            sent.append(fid)
        return sent

    done, sent = _live_run(tmp_path, attack)
    assert len(sent) == 7
    assert done.rc == 0, done.err
    r = json.loads(done.out)
    nominal = _simulate_kpis("--scenario", "paper", "--preset", "paper")
    assert {k: r.get(k) for k in KPI_KEYS} == {k: nominal.get(k) for k in KPI_KEYS}
    assert r["plant_fallback_periods"] == 0 and r["stale_commands_refused"] == 0
    # each forged secured frame failed SecOC once (a MAC of other data, or, when the genuine
    # frame of that freshness value had already come, freshness); the short ones their DLC
    failed = r["secoc_failures"]["plant"]
    assert sum(failed["ECU_DIAG"].values()) == 2, failed
    assert all(sum(failed[name].values()) == 1 for name in reports[1:]), failed


def test_an_earlier_runs_frames_replayed_through_the_hub_never_give_a_silent_result(tmp_path):
    """A plain python-can client on the hub replays every frame of the golden log (an earlier
    run: every identifier, the ECU's reports and the plant's truth included) at about 1000
    frames/s into a live lockstep run. With SecOC on (the default) none of them is accepted:
    the stop equals `simulate`, and the run says it was attacked: one line per message that
    failed SecOC more than 3 times, exit 1 (before: 113.6 m, wheel lock 9 s, a FAILSAFE count
    made of forged ECU_DIAG frames)."""
    replayed = [(can_id(m), bytes(m.data)) for m in can.LogReader(str(GOLDEN))]
    assert len({fid for fid, _ in replayed}) == len(ID)  # every identifier of the DBC

    def attack(bus, proc):
        sent = 0
        while proc.poll() is None and sent < 20 * len(replayed):
            fid, data = replayed[sent % len(replayed)]
            try:
                _send(bus, fid, data)
            except Exception:  # noqa: BLE001 - the hub has gone: the run is over
                break
            sent += 1
            time.sleep(0.001)  # the attacker's own pace, ~1000 frames/s
        return sent

    done, sent = _live_run(tmp_path, attack, "--reference", "table")
    assert sent > 1000, "the replay did not reach the run"
    assert done.rc == 1, done.err
    r = json.loads(done.out)
    nominal = _simulate_kpis("--scenario", "paper", "--preset", "paper", "--reference", "table")
    assert {k: r.get(k) for k in KPI_KEYS} == {k: nominal.get(k) for k in KPI_KEYS}
    assert abs(r["stopping_distance_m"] / NOMINAL - 1) < 1e-9
    assert r["plant_fallback_periods"] == 0 and r["stale_commands_refused"] == 0
    failed = r["secoc_failures"]
    assert {"VALVE_CMD", "ECU_DIAG", "ECU_REFSPEED"} <= set(failed["plant"])
    assert {"WHEEL_SPEEDS", "BRAKE_DEMAND", "LONG_ACCEL", "REFERENCE_SLIP"} <= set(failed["ecu"])
    for node, names in failed.items():
        for name, n in names.items():
            if n["auth"] + n["freshness"] > 3:
                assert f"{node}: {name} failed SecOC {n['auth'] + n['freshness']} times" in done.err
    assert "the stop itself is unharmed" in done.err
    print(f"replayed {sent} frames; exit {done.rc}; {done.out[:200]} {done.err[-600:]}")
