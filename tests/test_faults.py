"""Fault injection on the in-memory bus (tools/harness/faults/, tools/harness/link.py) and what the nodes make of it."""
from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from dbc import e2e, rx
from dbc.codec import Codec, data_id
from dbc.frames import EFF_FLAG, RTR_FLAG
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import FaultError, FaultInjector, ThirdNode, parse_fault
from tools.analysis.kpi import trace_kpis
from tools.harness.link import BusLink

PAPER = RunConfig(load_scenario("paper", "paper"))


def faulty(*specs, seed=0, secoc=True):
    trace = run(replace(PAPER, faults=tuple(parse_fault(s) for s in specs), seed=seed, secoc=secoc))
    return trace, trace_kpis(trace)


@pytest.mark.parametrize("spec, kind", [("drop:0.05", "drop"), ("burst:PLANT:2:0.1", "burst"),
                                        ("dup:1", "dup"), ("reorder:0", "reorder"),
                                        ("corrupt:0.5", "corrupt"), ("stale:0.01", "stale"),
                                        ("delay:3", "delay"), ("flood:0x000:4000", "flood"),
                                        ("flood:0x110:2500:2", "flood"), ("flood:0x7FF:100:1:0.5", "flood"),
                                        ("spoof:VALVE_CMD", "spoof"), ("spoof:WHEEL_SPEEDS:2:0.5", "spoof"),
                                        ("fuzz:100000", "fuzz"),
                                        ("fuzz:10:500", "fuzz"), ("burst:ECU:0.3000001:0.1", "burst"),
                                        ("drop:0.0123456789", "drop"), ("kill:ecu@2.5", "kill")])
def test_parse_good_specs(spec, kind):
    f = parse_fault(spec)
    assert f.kind == kind and str(f) == spec


@pytest.mark.parametrize("spec, needle", [("drip:0.1", "unknown fault kind"), ("drop", "one probability"),
                                          ("drop:x", "must be a number"), ("drop:1.5", "in [0, 1]"),
                                          ("burst:HUB:1:1", "NODE"), ("burst:ECU:1:0", "DURATION > 0"),
                                          ("delay:0", ">= 1"), ("delay:1.5", "whole number"),
                                          ("flood:0x800:10", "11-bit"), ("flood:0x100", "ID:RATE"),
                                          ("flood:zz:10", "ID must be an integer"),
                                          ("flood:0x100:0", "RATE must be in"),
                                          ("flood:0x100:10:1:0", "DURATION > 0"),
                                          ("spoof:NOPE", "MSG one of WHEEL_SPEEDS"),
                                          ("spoof:VALVE_CMD:x", "START must be a number"),
                                          ("burst:ECU:nan:1", "finite"), ("kill:ecu@inf", "finite"),
                                          ("flood:0x000:10:1:nan", "finite"), ("fuzz:\u00b2", "N[:RATE]"),
                                          ("delay:\u00b2", "whole number"),
                                          ("drop:\uff10.\uff15", "must be a number"),  # full-width
                                          ("kill:ecu@\uff11", "must be a number"),
                                          ("delay:\uff13", "whole number"),
                                          ("flood:\uff10x10:100", "ID must be an integer"),
                                          ("fuzz:" + "9" * 5000, "N[:RATE]"),
                                          ("drop:" + "1" * 5000, "must be a number"),
                                          ("fuzz:0", "N[:RATE]"), ("fuzz:10:x", "RATE must be a number")])
def test_parse_bad_specs(spec, needle):
    with pytest.raises(FaultError, match=None) as exc:
        parse_fault(spec)
    message = str(exc.value)
    assert needle in message and "\n" not in message
    if len(spec) <= 60:
        assert spec in message
    else:  # quoted shortened, so the message stays one readable line
        assert message.startswith(spec[:40]) and f"({len(spec)} characters)" in message
        assert len(message) < 200


def frames(n):
    return [(0x100 + (i % 3), bytes([i % 256] * 8)) for i in range(n)]


def test_injector_is_deterministic_by_seed():
    faults = (parse_fault("drop:0.2"), parse_fault("corrupt:0.2"), parse_fault("dup:0.2"))
    a = [FaultInjector(faults, seed=7).transfer(frames(200), "PLANT", 0.0) for _ in range(2)]
    b = FaultInjector(faults, seed=8).transfer(frames(200), "PLANT", 0.0)
    assert a[0] == a[1] and a[0] != b


def test_drop_and_burst_and_delay_do_what_they_say():
    assert FaultInjector((parse_fault("drop:1"),)).transfer(frames(10), "ECU", 0.0) == []
    burst = FaultInjector((parse_fault("burst:ECU:1:0.5"),))
    assert burst.transfer(frames(5), "ECU", 1.2) == [] and burst.transfer(frames(5), "PLANT", 1.2)
    assert burst.transfer(frames(5), "ECU", 1.5) == frames(5)
    delay = FaultInjector((parse_fault("delay:2"),))
    assert delay.transfer(frames(2), "ECU", 0.0) == [] and delay.transfer(frames(3), "ECU", 0.005) == []
    assert delay.transfer(frames(4), "ECU", 0.010) == frames(2)


def test_the_frame_faults_act_in_the_order_given_and_one_reorder_and_one_delay_act():
    """Every frame fault acts on each frame in the order given (each draws from the sender's
    stream); the order and the period stages take the first fault of theirs only."""
    dropped_first = FaultInjector((parse_fault("drop:1"), parse_fault("dup:1")))
    assert dropped_first.transfer(frames(4), "PLANT", 0.0) == [] and dropped_first.counts == {"drop": 4, "dup": 0}
    dup_first = FaultInjector((parse_fault("dup:1"), parse_fault("drop:1")))
    assert dup_first.transfer(frames(4), "PLANT", 0.0) == [] and list(dup_first.counts) == ["dup", "drop"]
    for first, second in (("reorder:0.5", "reorder:1"), ("delay:1", "delay:3")):
        one = FaultInjector((parse_fault(first),), seed=5)
        two = FaultInjector((parse_fault(first), parse_fault(second)), seed=5)
        for k in range(6):
            assert one.transfer(frames(5), "ECU", k * 0.005) == two.transfer(frames(5), "ECU", k * 0.005)
        assert one.counts == two.counts and one.counts[first.split(":")[0]] > 0
    swapped = FaultInjector((parse_fault("reorder:1"),)).transfer(frames(4), "PLANT", 0.0)
    assert swapped == [frames(4)[i] for i in (1, 0, 3, 2)]
    starving = FaultInjector((parse_fault("stale:0.1"), parse_fault("flood:0x000:10"), parse_fault("drop:0.1")))
    assert list(starving.counts) == ["stale", "drop", "starved"]  # the report's order


def test_corrupt_flips_exactly_one_bit():
    out = FaultInjector((parse_fault("corrupt:1"),), seed=3).transfer(frames(50), "PLANT", 0.0)
    for (_, got), (_, sent) in zip(out, frames(50)):
        assert sum(bin(x ^ y).count("1") for x, y in zip(got, sent)) == 1


def test_single_losses_are_bridged_not_a_failsafe():
    """drop:0.05 on paper: no FAILSAFE and no wheel lock above the cut-off (issue 5)."""
    trace, k = faulty("drop:0.05")
    assert trace.meta["failsafe_entries"] == 0
    assert k["wheel_lock_s"] == 0.0
    assert trace.meta["faults_applied"]["drop"] > 0


def test_a_plant_blackout_puts_the_ecu_in_failsafe_within_three_periods_of_the_timeout():
    trace, k = faulty("burst:PLANT:2:0.1")
    assert trace.meta["failsafe_entries"] == 1
    first = trace.t[np.flatnonzero(trace.mode == 2)[0]]
    timeout = rx.TIMEOUT_PERIODS * CAL.period
    assert 2.0 + timeout <= first + 1e-9 <= 2.0 + timeout + 3 * CAL.period
    assert trace.meta["ecu_rejected_frames"]["timeout"] >= 1
    assert k["stopping_distance_m"] is not None  # plain braking still stops the car


def test_an_ecu_blackout_de_energises_the_valves_and_the_run_completes():
    trace, k = faulty("burst:ECU:2:0.1")
    assert trace.meta["fallback_periods"] > 0
    assert k["stopping_distance_m"] is not None


@pytest.mark.parametrize("spec, secoc, reason", [
    ("corrupt:0.02", False, "crc"), ("stale:0.05", False, "repeated"), ("dup:0.05", False, "repeated"),
    # SecOC verifies first (dbc/rx.py): a flipped bit fails the MAC, an old or repeated frame
    # its freshness value, before E2E sees them
    ("corrupt:0.02", True, "auth"), ("stale:0.05", True, "freshness"), ("dup:0.05", True, "freshness")])
def test_rejected_frames_are_counted_by_reason(spec, secoc, reason):
    trace, _ = faulty(spec, secoc=secoc)
    counts = trace.meta["ecu_rejected_frames"]
    assert counts[reason] > 0
    if secoc:  # nothing reached the E2E checks that SecOC should have stopped
        assert counts["crc"] == counts["repeated"] == 0


def test_bad_fault_argument_exits_2_without_traceback():
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--fault", "drop:7"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "drop:7" in proc.stderr and "Traceback" not in proc.stderr


def third(*specs, seed=0):
    return ThirdNode(tuple(parse_fault(s) for s in specs), seed, Codec(), 0.005)


def test_flood_sends_its_rate_within_its_window_and_no_more_than_the_wire_holds():
    node = third("flood:0x000:1000:0.1:0.05")
    counts = [len(node.frames(k)) for k in range(40)]
    assert counts[:20] == [0] * 20 and counts[20:30] == [5] * 10 and counts[30:] == [0] * 10
    assert {f for k in range(40) for f in node.frames(k)} <= {(0, bytes(8))}
    fast = third("flood:0x000:100000")
    assert len(fast.frames(0)) == 2500 // 135  # 18 frames of 8 bytes fill 5 ms at 500 kbit/s


def test_spoofed_frames_are_well_formed_with_their_own_counter():
    codec = Codec()
    m = codec.by_name["VALVE_CMD"]
    for seed in range(6):
        node = third("spoof:VALVE_CMD", seed=seed)
        frames = [f for k in range(30) for f in node.frames(k)]
        assert len(frames) == 30 and all(fid == m.frame_id for fid, _ in frames)
        assert all(e2e.crc_ok(data_id(m), d) and len(d) == m.length for _, d in frames)
        counters = [e2e.counter_of(d) for _, d in frames]
        assert counters[0] == node.counter_offsets["VALVE_CMD"]
        assert all((b - a) % e2e.COUNTER_MODULO == 1 for a, b in zip(counters, counters[1:]))
    # ECU_CTRL_FRONT has a 10 ms cycle: every second period
    assert [len(third("spoof:ECU_CTRL_FRONT").frames(k)) for k in range(4)] == [1, 0, 1, 0]


@pytest.mark.parametrize("seed", [0, 6, 1])  # counter offsets 0, 6, 14: each wins differently
def test_a_spoofer_is_detected_whatever_its_counter_offset_and_the_plant_falls_back(seed):
    """E2E only (--no-secoc): Profile 1 cannot tell a spoofer from the sender, but two counter
    streams on one identifier break the sequence every frame: the counter window marks
    VALVE_CMD invalid and the plant brakes with de-energised valves instead of taking either."""
    trace, k = faulty("spoof:VALVE_CMD", seed=seed, secoc=False)
    periods = len(trace.t)
    assert trace.meta["plant_rejected_frames"]["suspect"] >= 1
    assert trace.meta["fallback_periods"] > 0.95 * periods
    assert 110 < k["stopping_distance_m"] < 125  # plain braking (no ABS: 113.6 m; 204.7 m before issue 9)


def test_without_the_counter_window_the_period_binding_still_refuses_the_spoofer(monkeypatch):
    """Before the lockstep binding this spoofer took the valves (no braking, > 600 m): its
    frames still pass every per-frame check, but their AnswersPeriod (raw 0) names another
    period, so the plant refuses them and brakes plainly."""
    monkeypatch.setattr(rx, "MAX_COUNTER_ERRORS", rx.COUNTER_WINDOW + 1)
    trace, k = faulty("spoof:VALVE_CMD", seed=0, secoc=False)  # offset 0: the spoof wins every period
    accepted = trace.meta["third_node"]["accepted"]["plant"]["VALVE_CMD"]
    assert accepted == trace.meta["third_node"]["sent"]
    periods = len(trace.t)
    assert trace.meta["stale_commands_refused"] > 0.95 * periods
    assert trace.meta["fallback_periods"] > 0.95 * periods
    assert 110 < k["stopping_distance_m"] < 125  # plain braking, not none


@pytest.mark.parametrize("seed", [0, 6, 1])
@pytest.mark.parametrize("name", ["VALVE_CMD", "WHEEL_SPEEDS"])
def test_with_secoc_a_spoofer_without_the_key_is_rejected_and_the_stop_is_nominal(name, seed):
    """SecOC on (the default): every spoofed frame fails SecOC before E2E sees it (its zero
    freshness value is stale: FRESHNESS, no CMAC needed; a forged fresh one would fail its
    MAC: AUTH), so the counter state, the window and the stop are the authentic stream's."""
    nominal = run(PAPER)
    trace, k = faulty(f"spoof:{name}", seed=seed)
    receiver = "plant" if name == "VALVE_CMD" else "ecu"
    counts = trace.meta[f"{receiver}_rejected_frames"]
    assert trace.meta["third_node"]["sent"] > 1000
    assert counts["auth"] + counts["freshness"] == trace.meta["third_node"]["sent"]
    assert trace.meta["third_node"]["accepted"][receiver] == {}
    assert counts["suspect"] == counts["repeated"] == counts["sequence"] == 0
    assert trace.meta["fallback_periods"] == 0 and trace.meta["failsafe_entries"] == 0
    assert k["stopping_distance_m"] == trace_kpis(nominal)["stopping_distance_m"]


def test_a_spoofed_input_of_the_ecu_mid_stop_puts_it_in_failsafe():
    """E2E only (--no-secoc): the counter window catches the second sender."""
    trace, k = faulty("spoof:WHEEL_SPEEDS:2", secoc=False)
    assert trace.meta["failsafe_entries"] == 1 and trace.meta["ecu_rejected_frames"]["suspect"] == 1
    first = trace.t[np.flatnonzero(trace.mode == 2)[0]]
    assert 2.0 < first <= 2.0 + (rx.MAX_COUNTER_ERRORS + 3) * CAL.period
    short, k_short = faulty("spoof:WHEEL_SPEEDS:2:0.02", secoc=False)  # four frames: bridged
    assert short.meta["failsafe_entries"] == 0 and k_short["wheel_lock_s"] == 0.0


def test_fuzz_sends_exactly_n_frames_of_every_kind_deterministically():
    a, b = third("fuzz:5000", seed=3), third("fuzz:5000", seed=3)
    fa = [f for k in range(60) for f in a.frames(k)]
    assert fa == [f for k in range(60) for f in b.frames(k)]
    assert len(fa) == 5000 and a.fuzz_sent == 5000 == a.sent
    assert all(len(d) <= 8 for _, d in fa)
    assert any(cid & EFF_FLAG for cid, _ in fa) and any(cid & RTR_FLAG for cid, _ in fa)
    assert {len(d) for cid, d in fa if not cid & RTR_FLAG} == set(range(9))
    known = {m.frame_id for m in Codec().db.messages}
    assert 0.2 < sum(cid in known for cid, _ in fa) / len(fa) < 0.3


def test_the_flood_model_counts_the_other_node_s_frames_ahead():
    """Each receiving process passes the frames it sent itself as `other`."""
    wire = [(0x000, bytes(8))] * 15  # 2025 of the 2500 bits of a period
    inj = FaultInjector((parse_fault("flood:0x000:3000"),))
    plant = [(0x100, bytes(8)), (0x120, bytes(6)), (0x130, bytes(4))]  # 135, 115, 95 bits
    assert inj.transfer(plant, "PLANT", 0.0, wire, other=[]) == plant  # 0x130: 2370 bits, fits
    other = [(0x110, bytes(8))]  # 135 bits more ahead of 0x120 and 0x130
    assert inj.transfer(plant, "PLANT", 0.0, wire, other=other) == plant[:2]  # 0x130: 2505 bits
    assert inj.counts["starved"] == 1


def test_a_flood_starves_only_the_frames_above_its_identifier():
    wire = [(0x200, bytes(8))] * 18  # a full period of babbling at 0x200
    inj = FaultInjector((parse_fault("flood:0x200:4000"),))
    frames = [(0x100, bytes(8)), (0x120, bytes(6)), (0x300, bytes(8)), (0x400, bytes(8))]
    assert [f[0] for f in inj.transfer(frames, "PLANT", 0.0, wire)] == [0x100, 0x120]
    assert inj.counts["starved"] == 2
    # half a period of babbling: the scheduled frames still fit
    assert inj.transfer(frames, "PLANT", 0.005, wire[:9]) == frames


@pytest.mark.parametrize("node, args, needle", [
    ("ecu", ["--fault", "drop:7"], "ecu: bad --fault drop:7: the probability must be in [0, 1]"),
    ("plant", ["--fault", "spoof:NOPE"], "plant: bad --fault spoof:NOPE: spoof needs MSG"),
    ("plant", ["--fault", "drop:0.1", "--mode", "realtime"], "need --mode lockstep"),
])
def test_node_processes_reject_bad_faults_in_one_line(node, args, needle):
    proc = subprocess.run([sys.executable, "-m", node, *args], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr and "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("spec, needle", [("kill:ecu@1", "a process kill needs processes"),
                                          ("fuzz:\u00b2", "N[:RATE]"), ("burst:ECU:nan:1", "finite")])
def test_simulate_rejects_faults_it_cannot_do_in_one_line(spec, needle):
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--fault", spec],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and needle in proc.stderr and "Traceback" not in proc.stderr


@pytest.mark.parametrize("secoc", [False, True])
def test_the_text_output_of_a_fault_run_says_what_the_faults_did(capsys, secoc):
    from tools.cli import main

    args = ["simulate", "--fault", "spoof:VALVE_CMD:2", "--fault", "drop:0.01", "--seed", "1"]
    assert main(args + ([] if secoc else ["--no-secoc"])) == 0
    out = capsys.readouterr().out
    assert "faults: spoof:VALVE_CMD:2, drop:0.01" in out
    if secoc:
        assert "ECU FAILSAFE entries 0, plant fallback periods " in out
    else:  # issue 12: the plant falls back to plain braking, a wheel stays locked while the ECU
        # regulates: its plausibility check takes the wheel-speed sensor for dead (FAILSAFE)
        assert "ECU FAILSAFE entries 1, plant fallback periods " in out
    if secoc:  # the spoofed frames fail SecOC (zero FV: stale) and none passes
        assert "plant receiver: freshness " in out and "suspect" not in out
        assert "third node: " in out and "plant none" in out
    else:  # E2E only: the counter window suspects the second sender, some frames pass
        assert "plant receiver: " in out and "suspect 1" in out
        assert "third node: " in out and "plant VALVE_CMD " in out


def test_every_message_of_the_database_can_be_spoofed():
    for m in Codec().db.messages:
        node = third(f"spoof:{m.name}")
        frames = [f for k in range(40) for f in node.frames(k)]
        assert frames and all(fid == m.frame_id and len(d) == m.length for fid, d in frames)


def test_the_flood_model_takes_the_bus_bit_rate(short_toml):
    """flood:0x000:4000 (20 frames of 135 bits per 5 ms) fills a 500 kbit/s bus (2500 bits a
    period): every plant frame is starved and the ECU never answers. At 1 Mbit/s it all fits and
    the stop is the fault-free one. simulate's default is 500 kbit/s."""
    short = RunConfig(load_scenario(short_toml, "paper"), ecu="fixed")
    flood = (parse_fault("flood:0x000:4000"),)
    assert RunConfig(short.scenario).bitrate == 500_000
    slow = run(replace(short, faults=flood))
    assert slow.meta["faults_applied"]["starved"] > 0 and slow.meta["valve_commands_accepted"] == 0
    assert slow.meta["third_node"]["sent"] == 18 * len(slow.t[:-1])  # what fits in 2500 bits
    assert run(replace(short, faults=flood, bitrate=500_000)).x[-1] == slow.x[-1]
    fast = run(replace(short, faults=flood, bitrate=1_000_000))
    assert fast.meta["faults_applied"]["starved"] == 0
    assert fast.meta["third_node"]["sent"] == 20 * len(fast.t[:-1])
    nominal = run(short)
    assert fast.x[-1] == nominal.x[-1] and fast.t[-1] == nominal.t[-1]
    assert fast.meta["valve_commands_accepted"] == nominal.meta["valve_commands_accepted"] > 0


def test_the_link_asks_the_third_node_for_its_periods_in_order():
    """BusLink.wire(k) computes period k once (both receivers of the in-memory bus hear the
    same frames) and refuses to skip one: the third node's random stream goes period by period."""
    link = BusLink((parse_fault("fuzz:100"),), 3, Codec().db)
    first = link.wire(0)
    assert first and link.wire(0) is first
    assert link.wire(1) != first
    with pytest.raises(ValueError, match="period 3 asked for after 1"):
        link.wire(3)
    assert BusLink((parse_fault("drop:0.1"),)).wire(7) == []  # no third node


def test_bus_fault_times_count_from_the_brake_after_a_drive():
    """BusLink's origin (a scenario's cruise_s): a positive start time moves by it, so it
    counts from the brake application as the traces' time does; a start of 0 (a fault for the
    whole run) stays at the run's first period."""
    from tools.harness.faults import parse_fault
    from tools.harness.link import BusLink

    link = BusLink((parse_fault("burst:ECU:0.3:0.1"), parse_fault("drop:0.1")), origin=0.5)
    assert [(f.kind, f.start) for f in link.faults] == [("burst", 0.8), ("drop", 0.0)]
    assert link.injector.faults == link.faults


def _port_and_plant(faults, key):
    """An EcuPort (the ECU process's side of the link) with bus faults, and a plant node."""
    from ecu.node import EcuNode
    from plant.node import PlantNode
    from tools.harness.link import EcuPort

    link = BusLink(tuple(parse_fault(s) for s in faults), 0, Codec().db)
    ecu = EcuNode("fixed", CAL, codec=Codec(key=key), key=key)
    plant = PlantNode(load_scenario("paper", "paper"), "table", 0.005, codec=Codec(key=key), key=key)
    return EcuPort(ecu, link), link, plant


def test_the_ecu_port_closes_a_period_only_on_an_authentic_wheel_speeds():
    """With bus faults the ECU's period closes at the plant's WHEEL_SPEEDS: a copy with a
    flipped MAC bit, arriving first, is dropped and closes nothing; the genuine one does."""
    key = bytes(range(16))
    port, _, plant = _port_and_plant(["drop:0"], key)
    frames = plant.outgoing()
    wheel_id, wheel = frames[-1]
    assert wheel_id == Codec().by_name["WHEEL_SPEEDS"].frame_id
    assert all(port.push(*f) == [] for f in frames[:-1])
    assert port.push(wheel_id, wheel[:-1] + bytes([wheel[-1] ^ 1])) == [] and port.k == 0
    assert port.push(wheel_id, wheel) and port.k == 1


def test_the_ecu_port_does_not_close_a_period_on_the_third_node_s_wheel_speeds():
    """SecOC off, a spoofer's WHEEL_SPEEDS (a valid CRC, its own counter) goes on the wire
    ahead of the plant's frames: the period closes only after the third node's frames of it,
    at the plant's WHEEL_SPEEDS."""
    port, link, plant = _port_and_plant(["spoof:WHEEL_SPEEDS"], None)
    wire = link.wire(0)
    assert [fid for fid, _ in wire] == [Codec().by_name["WHEEL_SPEEDS"].frame_id]
    assert all(port.push(*f) == [] for f in wire) and port.k == 0
    frames = plant.outgoing()
    assert all(port.push(*f) == [] for f in frames[:-1])
    assert port.push(*frames[-1]) and port.k == 1
