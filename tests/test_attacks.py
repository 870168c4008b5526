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

PAPER = RunConfig(load_scenario("paper"), "odafnc", "table", "fixed")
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
    done = _finish(_cli_start(["run", "--scenario", "paper", "--reference", "table", "--fault",
                               "follow:VALVE_CMD:2", "--seed", "1", "--json", "--log",
                               str(tmp_path / "run.log")], tmp_path))
    r = done.json()
    trace, k = attacked("follow:VALVE_CMD:2")
    assert r["stopping_distance_m"] == k["stopping_distance_m"] == NOMINAL
    assert r["third_node"]["sent"] == trace.meta["third_node"]["sent"] > 700
    assert r["third_node"]["accepted"]["plant"] == trace.meta["third_node"]["accepted"]["plant"] == {}
    from tools.cli import main

    assert main(["inspect", str(tmp_path / "run.log"), "--json"]) == 0


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_an_earlier_runs_frames_replayed_through_the_hub_never_give_a_silent_result(tmp_path):
    """A plain python-can client on the hub replays the golden log's WHEEL_SPEEDS and VALVE_CMD
    frames (an earlier run) at about 400 frames/s into a live lockstep run: with SecOC on
    (the default) none of them is accepted and the stop is within 1 % of nominal (measured:
    exactly nominal, about 3800 frames replayed)."""
    replayed = [(fid, data) for fid, data in
                ((can_id(m), bytes(m.data)) for m in can.LogReader(str(GOLDEN)))
                if fid in (ID["WHEEL_SPEEDS"], ID["VALVE_CMD"])]
    port = _free_port()
    proc = _cli_start(["run", "--scenario", "paper", "--reference", "table", "--mode", "lockstep", "--json",
                       "--hub-port", str(port), "--log", str(tmp_path / "run.log")], tmp_path)
    sent = 0
    try:
        work = _wait_until(lambda: list(tmp_path.glob("abs-run-*")), 60, "the work directory")[0]
        _wait_until(lambda: (work / "go").exists(), 60, "the start of the run")
        bus = can.Bus(interface="remote", channel=f"ws://127.0.0.1:{port}/")
        try:
            while proc.poll() is None and sent < 20 * len(replayed):
                fid, data = replayed[sent % len(replayed)]
                try:
                    fd = len(data) > 8  # the secured frames are CAN FD (a classic frame has 8 bytes)
                    bus.send(can.Message(arbitration_id=fid, data=data, is_extended_id=False,
                                         is_fd=fd, bitrate_switch=fd))
                except Exception:  # noqa: BLE001 - the hub has gone: the run is over
                    break
                sent += 1
                time.sleep(0.0025)  # the attacker's own pace, ~400 frames/s
        finally:
            close_bus(bus)  # the hub may have closed the connection first
    finally:
        done = _finish(proc)
    assert sent > 100, "the replay did not reach the run"
    assert not done.left
    # SecOC (the run's own fresh key): the earlier run's frames fail authentication, so the
    # stop is the undisturbed one (within 1 % of nominal), and the attack is reported: one
    # line per attacked message with its count, exit 1
    assert done.rc == 1, done.err
    r = json.loads(done.out)
    assert abs(r["stopping_distance_m"] / NOMINAL - 1) < 0.01, done.err
    assert r["failsafe_entries"] == 0 and r["plant_fallback_periods"] == 0
    failed = r["secoc_failures"]
    assert set(failed["plant"]) == {"VALVE_CMD"} and set(failed["ecu"]) == {"WHEEL_SPEEDS"}
    for node, name in (("plant", "VALVE_CMD"), ("ecu", "WHEEL_SPEEDS")):
        n = failed[node][name]
        assert f"{node}: {name} failed SecOC {n['auth'] + n['freshness']} times" in done.err
    assert "the stop itself is unharmed" in done.err
    print(f"replayed {sent} frames; exit {done.rc}; {done.out[:200]} {done.err[-400:]}")
