"""CAN timing (tools/analysis/timing.py, `abs-sim timing`) against hand-computed cases (docs/CAN_TIMING.md).

Frame times C in the comments are 55 + 10 s bits / bitrate (11-bit ids);
tau = 1 / bitrate. All jitters are 0 unless stated.
"""
from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import cantools
import pytest
from cantools.database.can import Database, Message

from dbc.frames import fd_frame_bits
from tools.analysis import timing
from tools.cli import main

ROOT = Path(__file__).resolve().parents[1]


def bus(*frames) -> Database:
    """A database of (name, id, dlc, cycle ms or None) frames without signals."""
    return Database(messages=[Message(frame_id=fid, name=name, length=dlc, signals=[], cycle_time=cycle)
                              for name, fid, dlc, cycle in frames])


def by_name(report: dict) -> dict:
    return {m["name"]: m for m in report["messages"]}


# --- frame length -------------------------------------------------------------------------

@pytest.mark.parametrize("s", range(9))
def test_frame_bits_is_55_plus_10_s(s):
    assert timing.frame_bits(s) == 55 + 10 * s
    assert timing.frame_bits(s, extended=True) == 80 + 10 * s


def test_an_8_byte_frame_is_135_bits_270_us_at_500k():
    assert timing.frame_bits(8) == 135
    r = timing.analyse(bus(("X", 0x100, 8, 10)), bitrate=500000)
    assert r["messages"][0]["frame_bits"] == 135
    assert r["messages"][0]["frame_time_us"] == pytest.approx(270.0, abs=1e-9)


@pytest.mark.parametrize("dlc", [-1, 9, 64, 8.0, True])
def test_frame_bits_rejects_non_classic_lengths(dlc):
    with pytest.raises(ValueError):
        timing.frame_bits(dlc)


# --- hand-computed response times ------------------------------------------------------------

def test_two_messages_blocking_and_tau_bit():
    # 500 kbit/s, tau = 2 us.
    # A: id 0x100, 8 bytes, C = 135 bits = 270 us, T = 1 ms.
    # B: id 0x200, 4 bytes, C =  95 bits = 190 us, T = 2 ms.
    # A: B_A = C_B = 190 (the only lower-priority frame).
    #    busy t: 270 -> 190 + ceil(270/1000) 270 = 460 -> 190 + ceil(460/1000) 270 = 460. Q = 1.
    #    w(0) = B_A = 190 (no higher priority); R = 0 + 190 - 0 + 270 = 460 us.
    # B: lowest, B_B = 0.
    #    busy t: 190 -> ceil(190/1000) 270 + ceil(190/2000) 190 = 460 -> 460. Q = 1.
    #    w(0): 0 -> ceil((0 + 0 + 2)/1000) 270 = 270 -> ceil(272/1000) 270 = 270.
    #    R = 270 + 190 = 460 us. (Without tau_bit w(0) would stay 0 and R = 190 us.)
    r = timing.analyse(bus(("A", 0x100, 8, 1), ("B", 0x200, 4, 2)), bitrate=500000)
    a, b = r["messages"]
    assert (a["name"], b["name"]) == ("A", "B")
    assert a["blocking_us"] == pytest.approx(190.0) and b["blocking_us"] == 0.0
    assert a["wcrt_ms"] == pytest.approx(0.460, abs=1e-9)
    assert b["wcrt_ms"] == pytest.approx(0.460, abs=1e-9)
    assert a["deadline_ms"] == 1.0 and b["deadline_ms"] == 2.0
    # load = 270/1000 + 190/2000 = 0.365
    assert r["bus_load_worst_case"] == pytest.approx(0.365, abs=1e-12)
    assert r["schedulable"] is True and a["schedulable"] is True and b["schedulable"] is True


def test_three_messages_the_lowest_is_hit_twice_by_the_highest():
    # 250 kbit/s, tau = 4 us.
    # H: id 0x10, 8 bytes, C = 135 bits = 540 us, T =  1 ms.
    # M: id 0x20, 6 bytes, C = 115 bits = 460 us, T =  5 ms.
    # L: id 0x30, 4 bytes, C =  95 bits = 380 us, T = 10 ms.
    # C_H + C_M = 1000 us = T_H exactly: the tau_bit term decides the second hit.
    # H: B = max(460, 380) = 460. busy: 540 -> 460 + 540 = 1000 -> 1000, Q = ceil(1000/1000) = 1.
    #    w(0) = 460; R = 460 + 540 = 1000 us (= D, schedulable).
    # M: B = 380. busy: 460 -> 380 + 540 + 460 = 1380 -> 380 + 2*540 + 460 = 1920 -> 1920, Q = 1.
    #    w(0): 380 -> 380 + ceil(384/1000) 540 = 920 -> 920; R = 920 + 460 = 1380 us.
    # L: B = 0. busy: 380 -> 1380 -> 1920 -> 1920, Q = 1.
    #    w(0): 0 -> ceil(4/1000) 540 + ceil(4/5000) 460 = 1000
    #          -> ceil(1004/1000) 540 + ceil(1004/5000) 460 = 1080 + 460 = 1540
    #          -> ceil(1544/1000) 540 + 460 = 1540.
    #    R = 1540 + 380 = 1920 us: two frames of H and one of M before L.
    #    (Without tau_bit the iteration stops at w = 1000 and R = 1380 us.)
    r = timing.analyse(bus(("L", 0x30, 4, 10), ("H", 0x10, 8, 1), ("M", 0x20, 6, 5)), bitrate=250000)
    assert [m["name"] for m in r["messages"]] == ["H", "M", "L"]
    m = by_name(r)
    assert m["H"]["wcrt_ms"] == pytest.approx(1.000, abs=1e-9)
    assert m["M"]["wcrt_ms"] == pytest.approx(1.380, abs=1e-9)
    assert m["L"]["wcrt_ms"] == pytest.approx(1.920, abs=1e-9)
    assert m["L"]["busy_period_ms"] == pytest.approx(1.920, abs=1e-9)
    # load = 0.54 + 0.092 + 0.038
    assert r["bus_load_worst_case"] == pytest.approx(0.67, abs=1e-12)
    assert r["schedulable"] is True


def test_busy_period_with_two_instances_the_second_is_the_worst():
    # After Davis et al. (2007), section 3: three equal frames at a load near 100 %.
    # 67500 bit/s: an 8-byte frame is 135 bits = 2 ms exactly; tau = 14.8 us.
    # A: id 1, T = 5 ms; B: id 2, T = 7 ms; C: id 3, T = 7 ms; C_k = 2 ms, D = T.
    # load = 2/5 + 2/7 + 2/7 = 0.9714.
    # C (lowest, B = 0): busy 2 -> 2+2+2 = 6 -> ceil(6/5) 2 + 2 + 2 = 8 -> 2*2 + 2*2 + 2*2 = 12
    #    -> ceil(12/5)=3: 6 + 4 + 4 = 14 -> 14. Q = ceil(14/7) = 2.
    #    q = 0: w 0 -> ceil(tau/5) 2 + ceil(tau/7) 2 = 4 -> 4; R(0) = 4 + 2 = 6 ms.
    #    q = 1: w 2 -> 2 + 2 + 2 = 6 -> 2 + ceil(6.015/5) 2 + ceil(6.015/7) 2 = 2+4+2 = 8
    #           -> 2 + 4 + 4 = 10 -> 2 + ceil(10.015/5)=3: 6 + 4 = 12 -> 12.
    #           R(1) = 12 - 7 + 2 = 7 ms.
    #    R_C = max(6, 7) = 7 ms = D: the first instance alone (6 ms) understates it.
    # B (B = 2): busy 2 -> 2+2+2 = 6 -> 2+4+2 = 8 -> 2+4+4 = 10 -> 10. Q = ceil(10/7) = 2.
    #    q = 0: w 2 -> 2 + 2 = 4 -> 4; R(0) = 6.  q = 1: w 4 -> 6 -> 8 -> 8; R(1) = 8-7+2 = 3.  R_B = 6.
    # A (B = 2): busy 2 -> 4 -> 4, Q = 1; w(0) = 2, R_A = 4 ms.
    r = timing.analyse(bus(("A", 1, 8, 5), ("B", 2, 8, 7), ("C", 3, 8, 7)), bitrate=67500)
    m = by_name(r)
    assert r["bus_load_worst_case"] == pytest.approx(2 / 5 + 4 / 7, abs=1e-12)
    assert m["A"]["wcrt_ms"] == pytest.approx(4.0, abs=1e-9)
    assert (m["B"]["instances"], m["B"]["worst_instance"]) == (2, 0)
    assert m["B"]["wcrt_ms"] == pytest.approx(6.0, abs=1e-9)
    assert m["C"]["busy_period_ms"] == pytest.approx(14.0, abs=1e-9)
    assert (m["C"]["instances"], m["C"]["worst_instance"]) == (2, 1)
    assert m["C"]["wcrt_ms"] == pytest.approx(7.0, abs=1e-9)
    assert r["schedulable"] is True


def test_jitter_adds_to_the_response_and_the_interference():
    # Case of test_two_messages_... with J = 100 us on both.
    # A: w(0) = 190, R = 100 + 190 + 270 = 560 us.
    # B: w(0): 0 -> ceil((0 + 100 + 2)/1000) 270 = 270 -> 270; R = 100 + 270 + 190 = 560 us.
    r = timing.analyse(bus(("A", 0x100, 8, 1), ("B", 0x200, 4, 2)), bitrate=500000, jitter_s=100e-6)
    assert [m["wcrt_ms"] for m in r["messages"]] == pytest.approx([0.560, 0.560], abs=1e-9)
    # Per message: only A jittered by 900 us.
    # A: busy 270 -> 190 + ceil((270+900)/1000) 270 = 730 -> 730, Q = ceil((730+900)/1000) = 2;
    #    w(0) = 190, R(0) = 900 + 190 + 270 = 1360 us; w(1) = 460, R(1) = 900 + 460 - 1000 + 270 = 630.
    #    R_A = 1360 us > 1 ms.
    # B: w(0): 0 -> ceil((0+900+2)/1000) 270 = 270 -> ceil((270+902)/1000) 270 = 540 -> 540:
    #    A's jitter lets two of its frames into B's window; R_B = 540 + 190 = 730 us.
    r = timing.analyse(bus(("A", 0x100, 8, 1), ("B", 0x200, 4, 2)), bitrate=500000, jitter_s={"A": 900e-6})
    a, b = r["messages"]
    assert a["wcrt_ms"] == pytest.approx(1.360, abs=1e-9) and a["schedulable"] is False
    assert (a["instances"], a["worst_instance"]) == (2, 0)
    assert b["wcrt_ms"] == pytest.approx(0.730, abs=1e-9) and b["schedulable"] is True
    assert r["schedulable"] is False


def test_a_frame_without_cycle_time_blocks_but_adds_no_load():
    # The case of test_two_messages_... plus an 8-byte frame at 0x300 without GenMsgCycleTime:
    # A's blocking becomes 270 us, R_A = 270 + 270 = 540 us; B's blocking 270, w(0) = 270 + 270 = 540
    # (ceil((540+2)/1000) = 1), R_B = 540 + 190 = 730 us. The load stays 0.365.
    r = timing.analyse(bus(("A", 0x100, 8, 1), ("B", 0x200, 4, 2), ("EVT", 0x300, 8, None)), bitrate=500000)
    m = by_name(r)
    assert m["A"]["wcrt_ms"] == pytest.approx(0.540, abs=1e-9)
    assert m["B"]["wcrt_ms"] == pytest.approx(0.730, abs=1e-9)
    assert r["bus_load_worst_case"] == pytest.approx(0.365, abs=1e-12)
    assert m["EVT"]["period_ms"] is None and m["EVT"]["wcrt_ms"] is None and m["EVT"]["schedulable"] is None
    assert r["not_analysed"] == ["EVT"]


def run_with_timeout(fn, seconds=20.0):
    """fn() in a thread; fails the test instead of hanging if it does not return in time."""
    box = {}
    th = threading.Thread(target=lambda: box.setdefault("r", fn()), daemon=True)
    th.start()
    th.join(seconds)
    assert not th.is_alive(), "analysis did not terminate"
    return box["r"]


def test_overloaded_bus_is_unschedulable_and_terminates():
    # 125 kbit/s: 8 bytes = 1080 us. Periods 2, 2, 3 ms: load = 0.54 + 0.54 + 0.36 = 1.44.
    # H: B = 1080, busy 1080 -> 2160 -> 3240 -> 3240 (Q = 2); w(0) = 1080, R(0) = 2160 us > 2 ms;
    #    w(1) = 2160, R(1) = 2160 - 2000 + 1080 = 1240.  R_H = 2.16 ms, a miss.
    # M: load of H and M = 1.08 > 1: the busy period has no bound -> WCRT None.  L likewise.
    r = run_with_timeout(lambda: timing.analyse(
        bus(("H", 1, 8, 2), ("M", 2, 8, 2), ("L", 3, 8, 3)), bitrate=125000))
    m = by_name(r)
    assert r["bus_load_worst_case"] == pytest.approx(1.44, abs=1e-12)
    assert r["schedulable"] is False
    assert m["H"]["wcrt_ms"] == pytest.approx(2.160, abs=1e-9) and m["H"]["schedulable"] is False
    assert m["M"]["wcrt_ms"] is None and m["M"]["schedulable"] is False
    assert m["L"]["wcrt_ms"] is None and m["L"]["schedulable"] is False
    json.dumps(r, allow_nan=False)  # no inf/nan in the report


def test_a_hopelessly_overloaded_bus_terminates():
    # 1000 bit/s: an 8-byte frame takes 135 ms, every 1 ms: load 135 per frame.
    r = run_with_timeout(lambda: timing.analyse(
        bus(*[(f"F{i}", i, 8, 1) for i in range(1, 11)]), bitrate=1000))
    assert r["bus_load_worst_case"] == pytest.approx(1350.0)
    assert r["schedulable"] is False
    assert all(m["schedulable"] is False for m in r["messages"])


def test_load_of_exactly_one_is_not_schedulable_even_if_every_r_meets_d():
    # 135000 bit/s: 8 bytes = 1 ms; two frames every 2 ms: load = 1.
    # A: B = 1, busy 1 -> 1 + 1 = 2 -> 2 (Q = 1), w(0) = 1, R = 2 ms = D.
    # B: B = 0, busy 1 -> 1 + 1 = 2 -> 2 (Q = 1), w(0): 0 -> ceil(tau/2) 1 = 1 -> 1, R = 2 ms = D.
    r = run_with_timeout(lambda: timing.analyse(bus(("A", 1, 8, 2), ("B", 2, 8, 2)), bitrate=135000))
    assert r["bus_load_worst_case"] == pytest.approx(1.0, abs=1e-12)
    assert [m["wcrt_ms"] for m in r["messages"]] == pytest.approx([2.0, 2.0], abs=1e-9)
    assert all(m["schedulable"] for m in r["messages"])
    assert r["schedulable"] is False


def test_priority_order_is_by_identifier_not_by_definition_order():
    # The same two frames as test_two_messages_..., defined low id last and with the ids swapped:
    # now the 4-byte frame (id 0x100) is the higher priority: B = 270, R = 270 + 190 = 460 us;
    # the 8-byte frame: w(0): 0 -> ceil(2/2000) 190 = 190 -> 190; R = 190 + 270 = 460 us.
    r = timing.analyse(bus(("A", 0x200, 8, 1), ("B", 0x100, 4, 2)), bitrate=500000)
    assert [m["name"] for m in r["messages"]] == ["B", "A"]
    assert r["messages"][0]["blocking_us"] == pytest.approx(270.0)


@pytest.mark.parametrize("kwargs", [{"bitrate": 0}, {"bitrate": -500000}, {"bitrate": 1.5e5},
                                    {"jitter_s": -1e-6}, {"jitter_s": float("nan")},
                                    {"jitter_s": {"NOPE": 1e-6}}])
def test_analyse_rejects_bad_arguments(kwargs):
    with pytest.raises(ValueError):
        timing.analyse(bus(("A", 1, 8, 5)), **kwargs)


# --- the project's DBC ----------------------------------------------------------------------

def test_the_project_dbc_is_schedulable_at_500k_with_load_at_most_half():
    db = cantools.database.load_file(str(ROOT / "dbc" / "abs.dbc"))
    r = timing.analyse(db, bitrate=500000)

    def frame_s(m):  # classic 55 + 10 s bits; FD (bit-rate switch to 2 Mbit/s) 34 + the rest
        if not m.is_fd:
            return (55 + 10 * m.length) / 500000
        return 34 / 500000 + (fd_bits(m.length) - 34) / 2_000_000

    expected_load = sum(frame_s(m) / (m.cycle_time / 1000) for m in db.messages if m.cycle_time)
    assert r["bus_load_worst_case"] == pytest.approx(expected_load, rel=1e-12)
    assert r["bus_load_worst_case"] <= 0.5
    assert r["schedulable"] is True
    assert [m["id"] for m in r["messages"]] == sorted(m.frame_id for m in db.messages)
    for m in r["messages"]:
        assert m["period_ms"] is not None, m["name"]
        assert m["frame_time_us"] / 1000 < m["wcrt_ms"] <= m["deadline_ms"] == m["period_ms"], m["name"]


def fd_bits(n):
    """CAN FD worst case, written out as in Linux include/linux/can/length.h (11-bit id)."""
    payload = 22 + 8 * n
    return payload + (payload - 1) // 4 + (28 if n <= 16 else 33) + 12


@pytest.mark.parametrize("n, bits", [(8, 147), (12, 187), (16, 227), (20, 272), (64, 712)])
def test_fd_frame_bits_follow_the_linux_table(n, bits):
    """712 bits for 64 bytes is the table of include/linux/can/length.h (CANFD_FRAME_LEN_MAX)."""
    assert fd_frame_bits(n) == fd_bits(n) == bits


def test_the_secured_frames_take_187_to_247_us_at_500k_2m_and_544_us_without_brs():
    db = cantools.database.load_file(str(ROOT / "dbc" / "abs.dbc"))
    brs = {m["name"]: m for m in timing.analyse(db, bitrate=500000)["messages"]}
    plain = {m["name"]: m for m in timing.analyse(db, bitrate=500000, data_bitrate=None)["messages"]}
    for name in ("WHEEL_SPEEDS", "VALVE_CMD", "REFERENCE_SLIP", "BRAKE_DEMAND", "ECU_REFSPEED"):
        assert brs[name]["fd"] and brs[name]["brs"] and brs[name]["frame_bits"] == 272
        assert brs[name]["frame_time_us"] == pytest.approx(187.0, abs=1e-9)
        assert plain[name]["frame_time_us"] == pytest.approx(544.0, abs=1e-9)
    # the 24-byte ECU reports: 312 bits, 34 of them at 500 k and 278 at 2 M; the 32-byte
    # ECU_RX_STATS 392 bits; the log's classic 8-byte frames 135 bits at 500 k
    for name, n, us in (("ECU_DIAG", 24, 207.0), ("ECU_CTRL_FRONT", 24, 207.0),
                        ("ECU_RX_STATS", 32, 247.0)):
        assert brs[name]["fd"] and brs[name]["frame_bits"] == fd_bits(n)
        assert brs[name]["frame_time_us"] == pytest.approx(1e6 * (34 / 500e3 + (fd_bits(n) - 34) / 2e6))
        assert brs[name]["frame_time_us"] == pytest.approx(us)
    assert not brs["PLANT_TRUTH_A"]["fd"] and brs["PLANT_TRUTH_A"]["frame_time_us"] == pytest.approx(270.0)


def test_the_project_dbc_does_not_fit_at_125k():
    # Control frames at 5 ms and the log frames at 10 ms need more than 125 kbit/s unless the
    # FD data phase is fast (measured: 240 % without bit-rate switch, 125 % at 500 k, 96 % at 2 M).
    db = cantools.database.load_file(str(ROOT / "dbc" / "abs.dbc"))
    assert timing.analyse(db, bitrate=125000, data_bitrate=None)["schedulable"] is False
    assert timing.analyse(db, bitrate=125000, data_bitrate=500000)["schedulable"] is False


# --- command line ---------------------------------------------------------------------------

def test_cli_timing_json_is_one_object_with_the_keys(capsys):
    assert main(["timing", "--json"]) == 0
    out = capsys.readouterr().out
    r = json.loads(out)  # fails on a second object or any other text
    assert {"bitrate", "bus_load_worst_case", "schedulable", "messages"} <= set(r)
    assert r["bitrate"] == 500000 and r["schedulable"] is True
    assert r["messages"] and all({"name", "wcrt_ms", "deadline_ms"} <= set(m) for m in r["messages"])
    assert "WHEEL_SPEEDS" in {m["name"] for m in r["messages"]}


def test_cli_timing_data_bitrate_and_no_brs_change_the_fd_frames(capsys):
    loads = []
    for opts in ([], ["--data-bitrate", "4000000"], ["--no-brs"]):
        assert main(["timing", "--json", *opts]) == 0
        loads.append(json.loads(capsys.readouterr().out)["bus_load_worst_case"])
    assert loads[1] < loads[0] < loads[2]


def test_cli_timing_text_has_the_table_load_and_verdict(capsys):
    assert main(["timing", "--bitrate", "125000"]) == 0
    out = capsys.readouterr().out
    assert "WCRT ms" in out and "WHEEL_SPEEDS" in out and "0x100" in out
    # 125 kbit/s with a 2 Mbit/s data phase: 107 % worst case, PLANT_TRUTH_C misses its
    # deadline (docs/CAN_TIMING.md); 250 kbit/s (64 %) and 500 kbit/s fit
    assert "worst-case bus load:" in out and "verdict: NOT schedulable" in out
    assert main(["timing", "--bitrate", "250000"]) == 0
    assert "verdict: schedulable" in capsys.readouterr().out
    assert main(["timing"]) == 0
    assert "verdict: schedulable" in capsys.readouterr().out


def test_cli_timing_takes_another_dbc(tmp_path, capsys):
    f = tmp_path / "two.dbc"
    f.write_text('VERSION ""\n\nBU_: N\n\nBO_ 256 A: 8 N\n\nBO_ 512 B: 4 N\n\n'
                 'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 10000;\nBA_DEF_DEF_ "GenMsgCycleTime" 0;\n'
                 'BA_ "GenMsgCycleTime" BO_ 256 1;\nBA_ "GenMsgCycleTime" BO_ 512 2;\n')
    assert main(["timing", "--dbc", str(f), "--json"]) == 0
    r = json.loads(capsys.readouterr().out)
    assert [m["wcrt_ms"] for m in r["messages"]] == pytest.approx([0.460, 0.460], abs=1e-9)


@pytest.mark.parametrize("args, needle", [
    (["--bitrate", "0"], "--bitrate"),
    (["--bitrate", "-1"], "--bitrate"),
    (["--dbc", "no/such/file.dbc"], "not found"),
    (["--dbc", "BAD"], "cannot read DBC"),
])
def test_cli_timing_bad_input_exits_2_with_a_message(args, needle, tmp_path, capsys):
    bad = tmp_path / "bad.dbc"
    bad.write_text("this is not a DBC file\n")
    args = [str(bad) if a == "BAD" else a for a in args]
    assert main(["timing", *args]) == 2
    captured = capsys.readouterr()
    assert needle in captured.err and captured.out == ""


def test_cli_timing_bad_bitrate_no_traceback():
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "timing", "--bitrate", "0"],
                          capture_output=True, text=True, timeout=60, cwd=ROOT, check=False)
    assert proc.returncode == 2
    assert "bitrate" in proc.stderr and "Traceback" not in proc.stderr
