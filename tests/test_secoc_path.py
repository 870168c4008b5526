"""SecOC on the data path (issue 10 item 1): dbc/rx.py verifies before E2E, so a forgery never
moves the E2E state; the codec secures; the keys reach the nodes by pipe or a private file;
--no-secoc is the old E2E-only behaviour; a node with the wrong key says so and the run exits 1.
Keys are made at test time (dbc/secoc.new_key); none is stored."""
from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from dbc import e2e, rx, secoc
from dbc.codec import AUTHENTIC_BYTES, Codec, authentic_length, data_id, load
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.node import EcuNode

ROOT = Path(__file__).resolve().parents[1]
DB = load()
PAPER_DISTANCE_M = 82.48167618565512  # abs-sim simulate --scenario paper --json (issue 12 sensors and estimate, issue 9 law)


def _genuine(codec: Codec, name: str = "WHEEL_SPEEDS", value: int = 100) -> bytes:
    m = codec.by_name[name]
    signal = next(s.name for s in m.signals if s.name not in ("CRC", "AliveCounter")
                  and not s.name.startswith("SecOC"))
    return codec.encode(name, {s.name: 0 for s in m.signals if s.name not in ("CRC", "AliveCounter")
                               and not s.name.startswith("SecOC")} | {signal: value},
                        scaling=False)[1]


def _forge_next_counter(genuine: bytes, did: int, value_byte: int = 0x00) -> bytes:
    """The counter-following attacker's frame: the next alive counter, a valid E2E CRC, its
    own payload, and a MAC it cannot compute (the genuine one copied, or zeros)."""
    pdu = bytearray(genuine[:AUTHENTIC_BYTES])
    pdu[2] = value_byte  # its own value (wheel speed 0)
    pdu[3] = value_byte
    e2e.protect(did, pdu, (e2e.counter_of(genuine) + 1) % e2e.COUNTER_MODULO)
    fv = int.from_bytes(genuine[8:12], "big") + 1  # even a fresh FV
    return bytes(pdu) + fv.to_bytes(4, "big") + genuine[12:]


def _state(v: rx.RxValidator, name: str) -> tuple:
    slot = v.by_name[name]
    return (slot.last_counter, slot.last_ok, slot.accepted, tuple(slot.raw), tuple(slot.window),
            slot.window_errors, slot.suspect)


def test_a_forged_frame_with_a_valid_crc_and_a_wrong_mac_is_auth_and_leaves_the_e2e_state():
    key = secoc.new_key()
    sender = Codec(key=key)
    v = rx.RxValidator(DB, "ECU", secoc.Verifier(key))
    ws = sender.by_name["WHEEL_SPEEDS"]
    did = data_id(ws)
    first = _genuine(sender, value=1000)
    assert v.feed(ws.frame_id, first, 0.005) == e2e.OK
    before = _state(v, "WHEEL_SPEEDS")
    forged = _forge_next_counter(first, did)
    assert e2e.crc_ok(did, forged) and e2e.counter_of(forged) == e2e.counter_of(first) + 1
    assert v.feed(ws.frame_id, forged, 0.0075) == rx.AUTH
    assert _state(v, "WHEEL_SPEEDS") == before  # counter, time, values, window: untouched
    assert v.counts[rx.AUTH] == 1 and v.counts[rx.REPEATED] == v.counts[rx.CRC] == 0
    # the genuine frame after it has the same counter as the forgery: accepted, not REPEATED
    second = _genuine(sender, value=1001)
    assert e2e.counter_of(second) == e2e.counter_of(forged)
    assert v.feed(ws.frame_id, second, 0.010) == e2e.OK
    assert v.raw("WHEEL_SPEEDS", "WheelSpeedFront") == 1001


def test_without_secoc_the_same_forgery_takes_the_counter_and_the_genuine_frame_is_repeated():
    """The attack SecOC stops (issue 10): E2E alone accepts the counter + 1 forgery."""
    sender = Codec()
    v = rx.RxValidator(DB, "ECU")
    ws = sender.by_name["WHEEL_SPEEDS"]
    first = _genuine(sender, value=1000)
    assert v.feed(ws.frame_id, first, 0.005) == e2e.OK
    assert v.feed(ws.frame_id, _forge_next_counter(first, data_id(ws)), 0.0075) == e2e.OK
    assert v.raw("WHEEL_SPEEDS", "WheelSpeedFront") == 0  # the attacker's wheel speed
    assert v.feed(ws.frame_id, _genuine(sender, value=1001), 0.010) == rx.REPEATED


@pytest.mark.parametrize("name, node", [("WHEEL_SPEEDS", "ECU"), ("REFERENCE_SLIP", "ECU"),
                                        ("BRAKE_DEMAND", "ECU"), ("VALVE_CMD", "PLANT")])
def test_a_replayed_genuine_frame_fails_freshness_and_leaves_the_e2e_state(name, node):
    key = secoc.new_key()
    sender = Codec(key=key)
    v = rx.RxValidator(DB, node, secoc.Verifier(key))
    fid = sender.by_name[name].frame_id
    recorded = [_genuine(sender, name, value=i) for i in range(1, 4)]
    for i, frame in enumerate(recorded):
        assert v.feed(fid, frame, 0.005 * i) == e2e.OK
    before = _state(v, name)
    for frame in recorded:  # a replay of the whole sequence, CRCs and MACs all genuine
        assert v.feed(fid, frame, 0.02) == rx.FRESHNESS
    assert _state(v, name) == before
    assert v.counts[rx.FRESHNESS] == 3 and v.counts[rx.REPEATED] == 0
    assert v.feed(fid, _genuine(sender, name, value=9), 0.025) == e2e.OK


def test_a_reordered_pair_the_late_frame_fails_freshness():
    key = secoc.new_key()
    sender = Codec(key=key)
    v = rx.RxValidator(DB, "ECU", secoc.Verifier(key))
    fid = sender.by_name["WHEEL_SPEEDS"].frame_id
    a, b = _genuine(sender, value=1), _genuine(sender, value=2)
    assert v.feed(fid, b, 0.005) == e2e.OK  # b first (a lost on the way, then late)
    assert v.feed(fid, a, 0.006) == rx.FRESHNESS


def test_the_codec_secures_bytes_8_to_19_and_without_a_key_leaves_them_zero():
    key = secoc.new_key()
    for codec, secured in ((Codec(key=key), True), (Codec(), False)):
        for name in ("WHEEL_SPEEDS", "VALVE_CMD", "REFERENCE_SLIP", "BRAKE_DEMAND"):
            m = codec.by_name[name]
            frame = _genuine(codec, name)
            assert len(frame) == m.length == 20 and m.is_fd
            assert e2e.crc_ok(data_id(m), frame)
            if secured:
                assert int.from_bytes(frame[8:12], "big") == 1  # the first FV
                assert secoc.Verifier(key).verify(data_id(m), frame) == secoc.OK
                decoded = m.decode(frame, scaling=False)
                assert decoded["SecOCFreshness"] == 1
                assert decoded["SecOCMac"] == int.from_bytes(frame[12:20], "big")
            else:
                assert frame[8:] == bytes(12)


@pytest.mark.parametrize("name", ["ECU_DIAG", "ECU_CTRL_FRONT", "ECU_RX_STATS", "ECU_REFSPEED"])
def test_the_ecu_s_reports_are_secured_in_their_last_12_bytes(name):
    """The ECU's own frames (24, 32 and 20 bytes): E2E over the authentic PDU (the frame less
    12 bytes), the DBC's SecOC fields where dbc/secoc.py writes them, verified by the plant's
    receive path; a bit flipped anywhere in the authentic PDU fails it."""
    key = secoc.new_key()
    m = DB.get_message_by_name(name)
    n = authentic_length(m)
    assert n == m.length - 12 and n >= 8
    frame = _genuine(Codec(key=key), name, value=1)
    assert len(frame) == m.length and m.is_fd
    assert e2e.crc_ok(data_id(m), frame[:n], n)
    decoded = m.decode(frame, scaling=False)
    assert decoded["SecOCFreshness"] == int.from_bytes(frame[n:n + 4], "big") == 1
    assert decoded["SecOCMac"] == int.from_bytes(frame[n + 4:], "big")
    assert rx.RxValidator(DB, "PLANT", secoc.Verifier(key)).feed(m.frame_id, frame, 0.0) == e2e.OK
    for bit in range(8, 8 * n):  # the CRC byte itself aside
        bad = bytearray(frame)
        bad[bit // 8] ^= 1 << (bit % 8)
        v = rx.RxValidator(DB, "PLANT", secoc.Verifier(key))
        assert v.feed(m.frame_id, bytes(bad), 0.0) == rx.AUTH, bit


def test_a_wrong_key_gets_nothing_accepted_and_the_ecu_reports_it_in_ecu_rx_stats():
    plant_codec = Codec(key=secoc.new_key())
    ecu = EcuNode("fixed", DEFAULT_CALIBRATION, key=secoc.new_key())
    frames = []
    for _ in range(40):
        for name in ("REFERENCE_SLIP", "BRAKE_DEMAND", "WHEEL_SPEEDS"):
            frames.append(plant_codec.encode(name, {s.name: 0 for s in plant_codec.by_name[name].signals
                                                    if s.name not in ("CRC", "AliveCounter")
                                                    and not s.name.startswith("SecOC")},
                                             scaling=False))
    sent = []
    for fid, data in frames:
        sent += ecu.receive(fid, data)
    report = rx.secoc_report(ecu.rx)
    assert report == {"accepted": 0, "auth": 120, "freshness": 0, "by_message": {
        name: {"auth": 40, "freshness": 0} for name in ("REFERENCE_SLIP", "BRAKE_DEMAND",
                                                        "WHEEL_SPEEDS")}}
    assert [line.split(" failed")[0] for line in rx.secoc_attacks("ecu", report)] == [
        "ecu: BRAKE_DEMAND", "ecu: REFERENCE_SLIP", "ecu: WHEEL_SPEEDS"]
    assert "nothing accepted: 120 frames failed authentication" in rx.wrong_key(report)
    assert ecu.tick == 0 and sent == []  # never cycled: the trigger was never accepted
    # the counters go out in ECU_RX_STATS (16-bit AuthErrors / FreshnessErrors)
    ecu.rx.by_name["WHEEL_SPEEDS"].last_ok = ecu.rx.by_name["REFERENCE_SLIP"].last_ok = 0.0
    ecu.rx.by_name["BRAKE_DEMAND"].last_ok = 0.0
    ecu.rx.by_name["LONG_ACCEL"].last_ok = 0.0  # issue 12: the fourth input ready() needs
    out = dict(ecu.cycle(0.0))
    stats = Codec().decode(Codec().by_name["ECU_RX_STATS"].frame_id, out[0x303])
    assert stats["AuthErrors"] == 120 and stats["FreshnessErrors"] == 0


def _cli(*args, **kw):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=300, **kw)


def test_simulate_paper_keeps_its_kpis_with_secoc_on_and_off():
    """The frames change with SecOC, the physics not: the same stop bit for bit."""
    on = _cli("simulate", "--scenario", "paper", "--preset", "paper", "--reference", "table", "--json")
    off = _cli("simulate", "--scenario", "paper", "--preset", "paper", "--reference", "table", "--json", "--no-secoc")
    assert on.returncode == 0 and off.returncode == 0, on.stderr + off.stderr
    k_on, k_off = json.loads(on.stdout), json.loads(off.stdout)
    assert k_on["stopping_distance_m"] == k_off["stopping_distance_m"] == PAPER_DISTANCE_M
    assert k_on["secoc"] is True and k_off["secoc"] is False
    assert {k: v for k, v in k_on.items() if k != "secoc"} == {k: v for k, v in k_off.items() if k != "secoc"}
    assert "SecOC off (--no-secoc)" in off.stderr and "SecOC" not in on.stderr


@pytest.mark.parametrize("mode", [0o644, 0o640, 0o604, 0o660])
@pytest.mark.parametrize("node", ["ecu", "plant"])
def test_a_key_file_others_can_read_is_refused_in_one_line(tmp_path, node, mode):
    path = tmp_path / "k"
    secoc.write_key_file(path, secoc.new_key())
    os.chmod(path, mode)
    proc = subprocess.run([sys.executable, "-m", node, "--key-file", str(path), "--interface", "virtual"],
                          cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "group or others may read or write it" in proc.stderr
    assert proc.stderr.startswith(f"{node}: ") and "Traceback" not in proc.stderr


@pytest.mark.parametrize("node", ["ecu", "plant"])
def test_a_node_without_a_key_option_is_refused_in_one_line(node):
    proc = subprocess.run([sys.executable, "-m", node, "--interface", "virtual"], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert proc.stderr == f"{node}: SecOC needs --key-file PATH or --key-fd N (or --no-secoc, unsafe)\n"


def test_the_launcher_hands_the_key_through_an_inherited_pipe_only(monkeypatch):
    """Never on the command line or in the environment: --key-fd N, pass_fds=(N,), the 16 bytes
    in the pipe."""
    from tools.harness import launcher

    seen = []

    class FakePopen:  # keeps its own copy of the read end, as the child's inherited one
        def __init__(self, args, **kw):
            seen.append((args, kw, os.dup(int(args[args.index("--key-fd") + 1]))))

    monkeypatch.setattr(launcher.subprocess, "Popen", FakePopen)
    key = secoc.new_key()
    launcher.Children().start("ecu", ["ecu", "--no-such"], key=key)
    args, kw, child_fd = seen[0]
    got = secoc.key_from_fd(child_fd)
    assert os.read(child_fd, 1) == b""  # the launcher's write end is closed: EOF after the key
    os.close(child_fd)
    assert got == key and kw["pass_fds"] == (int(args[-1]),) and args[-2] == "--key-fd"
    text = " ".join(args)
    assert key.hex() not in text and key.hex().upper() not in text
    assert "env" not in kw or all(key.hex() not in v for v in kw["env"].values())
    with pytest.raises(OSError):  # the launcher closed both ends after the hand-off
        os.fstat(int(args[-1]))


def test_a_run_whose_ecu_has_the_wrong_key_says_so_and_exits_1(tmp_path, short_toml, monkeypatch,
                                                              capfd):
    """abs-sim run with the ECU given another key through its pipe: it accepts nothing and
    never answers, so the lockstep plant's reply timeout stops the run: one line that names
    the wrong key, and exit 1."""
    from tools.cli import main
    from tools.cli import run as cli_run

    real = cli_run.system_config

    def wrong_ecu_key(args, parsed, bus):
        cfg = real(args, parsed, bus)
        cfg.node_keys = {"ecu": secoc.new_key()}
        return cfg

    monkeypatch.setattr(cli_run, "system_config", wrong_ecu_key)
    status = main(["run", "--scenario", short_toml, "--preset", "paper", "--json", "--log", str(tmp_path / "w.log"),
                   "--timeout", "100"])
    err = capfd.readouterr().err
    assert status == 1, err
    lines = [line for line in err.splitlines() if line.startswith("abs-sim:")]
    assert len(lines) == 1, err
    assert lines[0].startswith("abs-sim: no reply to a lockstep period within --reply-timeout")
    assert "ecu: nothing accepted: " in lines[0], err
    assert "frames failed authentication (wrong key?)" in lines[0]
    assert "Traceback" not in err


def test_a_run_with_no_secoc_is_the_e2e_only_layout_and_warns(tmp_path, short_toml, capfd):
    from tools.cli import main

    status = main(["run", "--scenario", short_toml, "--preset", "paper", "--json", "--log", str(tmp_path / "n.log"),
                   "--timeout", "100", "--no-secoc"])
    out, err = capfd.readouterr()
    assert status == 0, err
    assert json.loads(out.splitlines()[-1])["secoc"] is False
    assert "ecu: SecOC off (--no-secoc)" in err and "plant: SecOC off (--no-secoc)" in err
    lines = (tmp_path / "n.log").read_text().splitlines()
    ws = [line for line in lines if " 100##" in line]
    assert ws and all(line.split("##")[1].split()[0][1:].endswith("0" * 24) for line in ws)


def _secured_log(path: Path, key: bytes | None) -> None:
    """40 periods of the four control frames (Codec with `key`), then one replayed
    WHEEL_SPEEDS and one forged VALVE_CMD (zero MAC), as a candump log of FD frames."""
    import can

    from dbc.bus import message

    codec = Codec(key=key)
    writer = can.Logger(str(path))
    t = 100.0
    frames = []
    for _ in range(40):
        for name in ("REFERENCE_SLIP", "BRAKE_DEMAND", "WHEEL_SPEEDS", "VALVE_CMD"):
            frames.append((codec.by_name[name].frame_id, _genuine(codec, name, value=1)))
    ws = next(f for f in frames if f[0] == codec.by_name["WHEEL_SPEEDS"].frame_id)
    valve = frames[-1]
    frames.append(ws)  # a replay
    next_fv = (int.from_bytes(valve[1][8:12], "big") + 1).to_bytes(4, "big")
    frames.append((valve[0], valve[1][:8] + next_fv + bytes(8)))  # a forgery: the next FV, no MAC
    for fid, data in frames:
        msg = message(fid, data)
        msg.timestamp = t
        t += 0.00125
        writer.on_message_received(msg)
    writer.stop()


def test_inspect_counts_the_secoc_fields_and_with_the_key_verifies_them(tmp_path):
    key = secoc.new_key()
    log, key_file = tmp_path / "s.log", tmp_path / "k"
    _secured_log(log, key)
    secoc.write_key_file(key_file, key)
    plain = _cli("inspect", str(log), "--preset", "paper", "--json")
    assert plain.returncode == 0, plain.stderr
    counts = json.loads(plain.stdout)["secoc"]
    assert counts["WHEEL_SPEEDS"] == {"frames": 41, "present": 41, "zero": 0, "wrong_length": 0}
    checked = _cli("inspect", str(log), "--preset", "paper", "--json", "--key-file", str(key_file))
    assert checked.returncode == 0, checked.stderr
    r = json.loads(checked.stdout)
    assert r["secoc"]["WHEEL_SPEEDS"]["ok"] == 40 and r["secoc"]["WHEEL_SPEEDS"]["freshness"] == 1
    assert r["secoc"]["VALVE_CMD"]["ok"] == 40 and r["secoc"]["VALVE_CMD"]["auth"] == 1
    assert any("WHEEL_SPEEDS 1" in w and "VALVE_CMD 1" in w for w in r["warnings"])
    os.chmod(key_file, 0o644)
    refused = _cli("inspect", str(log), "--preset", "paper", "--key-file", str(key_file))
    assert refused.returncode == 2 and "group or others may read" in refused.stderr
    assert refused.stderr.count("\n") == 1


def test_an_ecu_that_never_gets_an_authenticated_frame_exits_1(tmp_path):
    """python -m ecu alone on a private bus, stopped by SIGTERM: nothing authenticated ever
    arrived, so it says so and exits 1 (a node must not end as if it had run)."""
    import signal

    key = tmp_path / "key"
    secoc.write_key_file(key, secoc.new_key())
    ready = tmp_path / "ready"
    proc = subprocess.Popen([sys.executable, "-m", "ecu", "--interface", "virtual", "--channel",
                             "alone", "--key-file", str(key), "--ready", str(ready)], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        from tests.test_system import _wait_until

        _wait_until(ready.exists, 60, "the ECU's bus")
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 1, err
    assert "ecu: nothing authenticated arrived" in err and "Traceback" not in err


def test_secoc_failures_of_one_message_up_to_the_limit_are_not_an_attack():
    report = {"by_message": {"VALVE_CMD": {"auth": rx.SECOC_FAILURE_LIMIT, "freshness": 0}}}
    assert rx.secoc_attacks("plant", report) == []
    report["by_message"]["VALVE_CMD"]["freshness"] = 1
    line, = rx.secoc_attacks("plant", report)
    assert line.startswith(f"plant: VALVE_CMD failed SecOC {rx.SECOC_FAILURE_LIMIT + 1} times")
