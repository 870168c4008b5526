"""`abs-sim inspect` (tools/analysis/inspection/): a log of a real `abs-sim run` reproduces the run's
KPIs, hand-made logs give the right E2E counts, damaged logs give one line and status 2."""
from __future__ import annotations

import itertools
import json
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import can
import pytest

from dbc.codec import Codec
from tools.analysis import inspection as inspect_log
from tools.cli import main

ROOT = Path(__file__).resolve().parents[1]
SCENARIO = """\
name = "short-dry"
v0 = 12.0

[[segment]]
surface = "dry"
"""
KPI_KEYS = {"stopping_distance_m", "stopping_time_s", "slip_rms_error", "wheel_lock_s",
            "slip_overshoot_at_jumps", "scenario", "controller", "reference", "ecu"}


def _cli(*args, timeout=60):
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout)


def _run_with_fault(tmp_path: Path, fault: str, name: str, *extra: str) -> tuple[Path, dict]:
    """`abs-sim run --fault FAULT` of the short scenario: its log and its KPIs (exit 0)."""
    scenario = tmp_path / "short-dry.toml"
    scenario.write_text(SCENARIO)
    log = tmp_path / name
    r = _cli("run", "--scenario", str(scenario), "--preset", "paper", "--reference", "table", "--fault", fault,
             "--log", str(log), "--json", *extra, timeout=120)
    assert r.returncode == 0, r.stderr
    return log, json.loads(r.stdout)


@pytest.fixture(scope="module")
def system_run(tmp_path_factory):
    """One short lockstep run of the real system (processes on the embedded hub) and its log."""
    tmp = tmp_path_factory.mktemp("inspect")
    scenario = tmp / "short-dry.toml"
    scenario.write_text(SCENARIO)
    log = tmp / "r.log"
    r = _cli("run", "--scenario", str(scenario), "--preset", "paper", "--reference", "table", "--log", str(log),
             "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    kpi = json.loads(r.stdout.strip().splitlines()[-1])
    return log, kpi


@pytest.fixture(scope="module")
def inspected(system_run):
    log, _ = system_run
    return inspect_log.inspect_log(log, preset="paper")


# --- a real run ------------------------------------------------------------------------------

def test_stopping_distance_within_one_percent_of_the_run(system_run, inspected):
    _, run_kpi = system_run
    r = inspected.report
    assert run_kpi["stopping_distance_m"] is not None
    assert r["stopping_distance_m"] == pytest.approx(run_kpi["stopping_distance_m"], rel=0.01)
    assert r["stopping_time_s"] == pytest.approx(run_kpi["stopping_time_s"], abs=0.006)
    assert r["wheel_lock_s"] == pytest.approx(run_kpi["wheel_lock_s"], abs=0.011)
    # slip from the quantised speeds, not the plant's own: at 12 m/s one 0.01 m/s LSB of the
    # vehicle speed is 8e-4 of slip (RMS ~2.4e-4 uniform), which the relative bound alone no
    # longer covers since the hold valve map (issue 9) brought the RMS error down to ~7e-4
    for wheel in ("front", "rear"):
        assert r["slip_rms_error"][wheel] == pytest.approx(run_kpi["slip_rms_error"][wheel],
                                                           rel=0.1, abs=3e-4)
    # the cross-check against the plant's Distance signal
    dc = r["distance_check"]
    assert dc["at"] == "stop"
    assert abs(dc["relative_difference"]) < 0.005
    assert r["time_axis"]["consistent"] is True
    assert r["time_axis"]["stop_inferred"] is True


def test_json_has_the_keys_of_simulate(system_run, capsys):
    log, run_kpi = system_run
    assert main(["inspect", str(log), "--preset", "paper", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert KPI_KEYS <= set(out) and set(run_kpi) <= set(out)
    assert set(out["slip_rms_error"]) == {"front", "rear"}
    # a scenario file, not a built-in one; on one dry segment `table` is the constant 0.28,
    # which fixed:0.28 would give too
    assert out["scenario"] == "unknown" and out["reference"] == "unknown"
    assert out["controller"] == "odafnc" and out["ecu"] == "unknown"


def test_an_onboard_log_has_no_reference_to_compare(tmp_path):
    """The default `run` (--reference onboard) puts no REFERENCE_SLIP on the bus: inspect
    names the reference onboard and gives no slip RMS error or overshoot (its y_m is the
    ECU's own), instead of one against a reference of 0; the rest as the run's."""
    scenario = tmp_path / "short-dry.toml"
    scenario.write_text(SCENARIO)
    log = tmp_path / "onboard.log"
    r = _cli("run", "--scenario", str(scenario), "--preset", "paper", "--log", str(log), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    run_kpi = json.loads(r.stdout.strip().splitlines()[-1])
    assert run_kpi["reference"] == "onboard"
    rep = inspect_log.inspect_log(log, preset="paper").report
    assert rep["reference"] == "onboard" and rep["controller"] == "odafnc"
    assert rep["slip_rms_error"] == {"front": None, "rear": None}
    assert rep["slip_overshoot_at_jumps"] is None
    assert any("no REFERENCE_SLIP in the log" in w for w in rep["warnings"]), rep["warnings"]
    assert rep["stopping_distance_m"] == pytest.approx(run_kpi["stopping_distance_m"], rel=0.01)
    assert rep["vehicle_speed_error_rms"] == pytest.approx(run_kpi["vehicle_speed_error_rms"],
                                                           rel=0.1, abs=1e-3)


def test_a_realistic_run_is_inspected_with_its_cars_wheel_radius(tmp_path):
    """The log has the wheels' omega, not the car's radius: inspect takes it from --preset
    (the default, realistic: 0.31 m), so its slip RMS error is the run's; with the paper
    car's 0.30 m every slip would be 3 % of the speed off."""
    scenario = tmp_path / "short-dry.toml"
    scenario.write_text(SCENARIO)
    log = tmp_path / "realistic.log"
    r = _cli("run", "--scenario", str(scenario), "--reference", "table", "--log", str(log),
             "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    run_kpi = json.loads(r.stdout.strip().splitlines()[-1])
    right = inspect_log.inspect_log(log).report
    wrong = inspect_log.inspect_log(log, preset="paper").report
    for wheel in ("front", "rear"):
        err = {k: abs(r["slip_rms_error"][wheel] - run_kpi["slip_rms_error"][wheel])
               for k, r in (("right", right), ("wrong", wrong))}
        assert err["right"] < 5e-4 < err["wrong"] and err["wrong"] > 4 * err["right"], err


def test_a_log_with_a_drive_before_the_stop_counts_the_stop_from_the_brake(tmp_path):
    """`cruise_s`: the log holds 1 s of periods before the brake, without PLANT_TRUTH_B (whose
    SimTime starts at the brake): inspect puts them at negative times and measures the stop
    from the brake application, as the run did (not from the first frame, 12 m further)."""
    scenario = tmp_path / "cruise.toml"
    scenario.write_text(SCENARIO.replace('v0 = 12.0', 'v0 = 12.0\ncruise_s = 1.0'))
    log = tmp_path / "cruise.log"
    r = _cli("run", "--scenario", str(scenario), "--preset", "paper", "--log", str(log), "--json", timeout=120)
    assert r.returncode == 0, r.stderr
    run_kpi = json.loads(r.stdout.strip().splitlines()[-1])
    rep = inspect_log.inspect_log(log, preset="paper").report
    assert rep["time_axis"]["offset_periods"] == -200 and rep["time_axis"]["consistent"]
    assert rep["stopping_distance_m"] == pytest.approx(run_kpi["stopping_distance_m"], rel=0.01)
    assert rep["stopping_time_s"] == pytest.approx(run_kpi["stopping_time_s"], abs=0.006)
    assert abs(rep["distance_check"]["relative_difference"]) < 0.005


def test_counts_equal_the_lines_of_the_log(system_run, inspected):
    log, _ = system_run
    lines = [ln for ln in log.read_text().splitlines() if ln.strip()]
    per_id = Counter(int(re.search(r"\s([0-9A-Fa-f]+)#", ln).group(1), 16) for ln in lines)
    r = inspected.report
    assert r["log"]["frames"] == len(lines)
    assert {m["id"]: m["count"] for m in r["messages"]} == dict(per_id)
    assert r["unknown"] == []
    for m in r["messages"]:
        assert m["dlc_errors"] == 0
        if m["e2e"]:
            assert (m["crc_errors"], m["counter_errors"], m["lost"]) == (0, 0, 0), m
        assert m["timeouts_sim"] == 0, m
    ws = next(m for m in r["messages"] if m["name"] == "WHEEL_SPEEDS")
    assert ws["count"] == r["time_axis"]["periods"]
    assert r["ecu_rx_stats"] is not None and r["ecu_rx_stats"]["CrcErrors"] == 0
    assert r["mode_changes"][0]["to"] == "ACTIVE" and r["failsafe_entries"] == []


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_logs_are_read(system_run, inspected, tmp_path, suffix):
    log, _ = system_run
    other = tmp_path / f"r{suffix}"
    writer = can.Logger(str(other))
    for msg in can.LogReader(str(log)):
        writer.on_message_received(msg)
    writer.stop()
    r = inspect_log.inspect_log(other, preset="paper").report
    ref = inspected.report
    assert r["log"]["format"] == suffix
    assert {m["name"]: m["count"] for m in r["messages"]} == \
        {m["name"]: m["count"] for m in ref["messages"]}
    assert r["stopping_distance_m"] == pytest.approx(ref["stopping_distance_m"], rel=1e-9)
    assert r["slip_rms_error"] == ref["slip_rms_error"]


def test_csv_and_plots_are_written(system_run, inspected, tmp_path, capsys):
    log, _ = system_run
    csv_path, plot_dir = tmp_path / "signals.csv", tmp_path / "figs"
    assert main(["inspect", str(log), "--preset", "paper", "--csv", str(csv_path), "--plot", str(plot_dir)]) == 0
    out = capsys.readouterr().out
    assert "WHEEL_SPEEDS" in out and "stopping distance" in out
    rows = csv_path.read_text().splitlines()
    assert rows[0].startswith("k [-],t [s],v [m/s],x [m]")
    assert len(rows) == 1 + inspected.report["time_axis"]["periods"]
    first = dict(zip(rows[0].split(","), rows[1].split(",")))
    assert float(first["v [m/s]"]) == pytest.approx(12.0, abs=0.01)
    pngs = sorted(p.name for p in plot_dir.iterdir())
    assert pngs == ["fig6_reference.png", "fig7.png", "fig7_a.png", "fig7_b.png", "fig7_c.png",
                    "fig7_d.png", "fig7f_pressure_valves.png", "fig7g_start_zoom.png",
                    "fig7h_adaptation.png"]  # no rule table: theta is not in the log
    assert all((plot_dir / p).read_bytes().startswith(b"\x89PNG") for p in pngs)


# --- a hand-made log -------------------------------------------------------------------------

N = 100  # periods of 5 ms (0.5 s: past the 0.3 s settling after t = 0)
CRC_PERIOD, REPEAT_PERIOD, LOST_PERIOD = 10, 50, 5
GAP = range(70, 78)  # REFERENCE_SLIP lost on the bus in these periods (8: past the timeout)


def _hand_log(path: Path) -> None:
    """Plant and ECU frames in the lockstep order, with one corrupted VALVE_CMD CRC, one
    repeated BRAKE_DEMAND, one lost REFERENCE_SLIP and a gap of four, and an unknown id."""
    plant, ecu = Codec(), Codec()
    writer = can.Logger(str(path))
    order = ("REFERENCE_SLIP", "BRAKE_DEMAND", "PLANT_TRUTH_A", "PLANT_TRUTH_B", "WHEEL_SPEEDS",
             "VALVE_CMD", "ECU_DIAG")
    slot = {plant.by_name[name].frame_id: i for i, name in enumerate(order)}
    t0 = [0.0]

    def send(fid, data, extra=0.0):  # each message at its own place in the period
        ts = t0[0] + 0.0003 * slot.get(fid, 12) + extra
        writer.on_message_received(can.Message(timestamp=ts, arbitration_id=fid, data=data,
                                               is_extended_id=False))

    for k in range(N):
        t0[0] = 100.0 + 0.005 * k
        v = 20.0 - 0.04 * k
        ref = plant.encode("REFERENCE_SLIP", {"RefSlipFront": 0.2, "RefSlipRear": 0.2})
        if k != LOST_PERIOD and k not in GAP:  # encoded (counter advances), lost on the bus
            send(*ref)
        demand = plant.encode("BRAKE_DEMAND", {"BrakeDemand": 1.0, "PlantPeriod": k,
                                               "PlantPeriodUs": 5000})
        send(*demand)
        if k == REPEAT_PERIOD:
            send(*demand, extra=0.0001)
        if k % 2 == 0:
            send(*plant.encode("PLANT_TRUTH_A", {"PressureFront": 50, "PressureRear": 40,
                                                 "SlipFront": 0.2, "SlipRear": 0.2}))
            tk = 0.005 * k
            send(*plant.encode("PLANT_TRUTH_B", {"Distance": 20.0 * tk - 4.0 * tk**2,
                                                 "SimTime": tk, "Surface": 0,
                                                 "ValveFallback": 0}))
        send(*plant.encode("PLANT_TRUTH_C", {"VehicleSpeed": v, "WheelSpeedFront": 0.8 * v / 0.3,
                                             "WheelSpeedRear": 0.8 * v / 0.3, "LongAccel": -8.0}))
        send(*plant.encode("LONG_ACCEL", {"LongAccel": -8.0}))
        send(*plant.encode("WHEEL_SPEEDS", {"WheelSpeedFront": 0.8 * v / 0.3,
                                            "WheelSpeedRear": 0.8 * v / 0.3}))
        fid, data = ecu.encode("VALVE_CMD", {"DutyBuildFront": 0.5, "DutyDumpFront": 0.5,
                                             "DutyBuildRear": 0.5, "DutyDumpRear": 0.5,
                                             "AnswersPeriod": k})
        if k == CRC_PERIOD:
            data = bytes([data[0] ^ 0x55]) + data[1:]
        send(fid, data)
        send(*ecu.encode("ECU_DIAG", {"Mode": 1, "FaultReason": 0, "DeadlineMisses": 0,
                                      "Cycle": k, "AnswersPeriod": k, "PeriodMismatch": 0,
                                      "SlipFront": 0.2, "SlipRear": 0.2, "SensorFault": 0}))
        if k == 15:
            send(0x7FF, b"\x01\x02")
    writer.stop()


def test_hand_made_log_counts(tmp_path):
    log = tmp_path / "hand.log"
    _hand_log(log)
    r = inspect_log.inspect_log(log, preset="paper").report
    m = {row["name"]: row for row in r["messages"]}
    assert m["WHEEL_SPEEDS"]["count"] == N
    assert m["REFERENCE_SLIP"]["count"] == N - 1 - len(GAP)
    assert m["BRAKE_DEMAND"]["count"] == N + 1
    assert m["VALVE_CMD"]["count"] == N and m["ECU_DIAG"]["count"] == N
    assert m["PLANT_TRUTH_B"]["count"] == N // 2
    assert m["VALVE_CMD"]["crc_errors"] == 1
    assert m["VALVE_CMD"]["counter_errors"] == 0
    assert m["BRAKE_DEMAND"]["repeated"] == 1 and m["BRAKE_DEMAND"]["wrong_sequence"] == 0
    assert m["BRAKE_DEMAND"]["crc_errors"] == 0
    # one frame lost: OKSOMELOST; eight lost: a counter jump of 9 (WRONGSEQUENCE, more than
    # e2e.MAX_DELTA_COUNTER) and a timeout (more than rx.TIMEOUT_PERIODS periods)
    assert m["REFERENCE_SLIP"]["lost"] == 1
    assert m["REFERENCE_SLIP"]["wrong_sequence"] == 1 and m["REFERENCE_SLIP"]["repeated"] == 0
    assert m["REFERENCE_SLIP"]["timeouts"] == 1 and m["REFERENCE_SLIP"]["timeouts_sim"] == 1
    for name in ("WHEEL_SPEEDS", "VALVE_CMD", "BRAKE_DEMAND", "ECU_DIAG"):
        assert m[name]["timeouts"] == 0, name
    assert m["WHEEL_SPEEDS"]["rate_hz"] == pytest.approx(200.0, rel=1e-6)
    assert m["WHEEL_SPEEDS"]["period_ms"]["mean"] == pytest.approx(5.0, rel=1e-6)
    assert m["WHEEL_SPEEDS"]["jitter_ms"] == pytest.approx(0.0, abs=1e-3)
    assert [(u["id"], u["count"]) for u in r["unknown"]] == [(0x7FF, 1)]
    # no stop in the log; slip 0.2 against a reference 0.2
    assert r["stopping_distance_m"] is None
    assert r["slip_rms_error"]["front"] == pytest.approx(0.0, abs=2e-3)
    assert r["reference"] == "fixed:0.2"
    assert r["time_axis"]["periods"] == N and r["time_axis"]["consistent"] is True


# --- damaged logs ----------------------------------------------------------------------------

def _damaged(kind: str, src: Path, tmp: Path) -> tuple[Path, str]:
    """A damaged copy of the run's log and a pattern the error must contain."""
    lines = src.read_text().splitlines(keepends=True)
    if kind == "truncated":
        p = tmp / "cut.log"
        p.write_text("".join(lines[:100]) + lines[100][:14])
        return p, r"cut\.log:101: "
    if kind == "garbage-line":
        p = tmp / "garbage.log"
        p.write_text("".join(lines[:50]) + "this is not a frame\n" + "".join(lines[51:]))
        return p, r"garbage\.log:51: cannot parse line"
    if kind == "binary":
        p = tmp / "binary.log"
        p.write_bytes("".join(lines[:20]).encode() + bytes(range(128, 256)) * 4)
        return p, r"binary\.log:21: not text"
    if kind == "truncated-blf":
        full = tmp / "full.blf"
        writer = can.Logger(str(full))
        for msg in can.LogReader(str(src)):
            writer.on_message_received(msg)
        writer.stop()
        p = tmp / "cut.blf"
        p.write_bytes(full.read_bytes()[: full.stat().st_size // 2])
        return p, r"cut\.blf: truncated"
    if kind == "not-blf":
        p = tmp / "noise.blf"
        p.write_bytes(b"\x00\x01garbage" * 50)
        return p, r"noise\.blf: not a readable \.blf log"
    if kind == "asc-without-frames":
        p = tmp / "empty.asc"
        p.write_text("date Mon Dec 14 23:30:47 2026\nbase hex  timestamps absolute\n")
        return p, r"empty\.asc:2: no CAN frames and no 'End TriggerBlock'"
    if kind == "missing":
        return tmp / "nothere.log", r"nothere\.log: no such file"
    raise AssertionError(kind)


@pytest.mark.parametrize("kind", ["truncated", "garbage-line", "binary", "truncated-blf",
                                  "not-blf", "asc-without-frames", "missing"])
def test_damaged_log_exits_2_with_one_line(system_run, tmp_path, kind):
    log, _ = system_run
    path, pattern = _damaged(kind, log, tmp_path)
    r = _cli("inspect", str(path), "--preset", "paper")
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert "Traceback" not in r.stderr
    assert r.stderr.startswith("abs-sim: error: ") and len(r.stderr.strip().splitlines()) == 1
    assert re.search(pattern, r.stderr), r.stderr


def test_asc_with_a_foreign_line_is_read_with_a_warning(system_run, tmp_path):
    log, _ = system_run
    asc = tmp_path / "r.asc"
    writer = can.Logger(str(asc))
    for msg in can.LogReader(str(log)):
        writer.on_message_received(msg)
    writer.stop()
    lines = asc.read_text().splitlines(keepends=True)
    asc.write_text("".join(lines[:40]) + "some foreign event\n" + "".join(lines[40:]))
    r = inspect_log.inspect_log(asc, preset="paper").report
    assert any(":41: line ignored" in w for w in r["warnings"]), r["warnings"]
    assert r["stopping_distance_m"] is not None


def test_a_spoofed_run_shows_the_second_sender_and_the_failsafe_reason(tmp_path):
    """`abs-sim run --fault spoof:WHEEL_SPEEDS:0.2 --no-secoc` (E2E only): the ECU's counter
    window trips, it goes FAILSAFE with the wheel-speed inputs as the reason; inspect names the
    second sender and shows the FAILSAFE with its reason and the ECU's SuspectEpisodes."""
    log, run_kpi = _run_with_fault(tmp_path, "spoof:WHEEL_SPEEDS:0.2", "spoof.log", "--no-secoc")
    assert run_kpi["failsafe_entries"] == 1
    rep = inspect_log.inspect_log(log, preset="paper").report
    ws = next(m for m in rep["messages"] if m["name"] == "WHEEL_SPEEDS")
    assert ws["second_sender_episodes"] == 1 and ws["wrong_sequence"] + ws["repeated"] > 10
    assert any("a second sender on 0x100" in w for w in rep["warnings"])
    (fs,) = rep["failsafe_entries"]
    assert set(fs["fault"]) >= {"wheel speed"}
    assert rep["ecu_rx_stats"]["SuspectEpisodes"] == 1


def test_with_secoc_a_spoofed_run_stays_active_and_ecu_rx_stats_count_the_rejects(tmp_path):
    """SecOC on: the spoofer's frames fail SecOC at the ECU (counted in ECU_RX_STATS), no
    FAILSAFE; without the key inspect still sees a second sender on the bus, and that the
    spoofed frames carry no FV/MAC."""
    log, run_kpi = _run_with_fault(tmp_path, "spoof:WHEEL_SPEEDS:0.2", "spoof.log")
    assert run_kpi["failsafe_entries"] == 0 and run_kpi["secoc"] is True
    rep = inspect_log.inspect_log(log, preset="paper").report
    stats = rep["ecu_rx_stats"]
    assert stats["AuthErrors"] + stats["FreshnessErrors"] > 0 and stats["SuspectEpisodes"] == 0
    assert rep["failsafe_entries"] == []
    ws = rep["secoc"]["WHEEL_SPEEDS"]
    assert ws["zero"] > 0 and ws["present"] > 0  # the spoofer's (no key) and the plant's


def test_a_fuzzed_log_still_gives_the_run_s_kpis(tmp_path):
    """20,000 random frames on the bus (fuzz): junk on 0x100 opens no period, junk on the
    protected ECU_DIAG fails its checks (a classic DLC: never the 24-byte frame), junk on
    the unprotected PLANT_TRUTH_B is out of step and not used, so the time axis and the
    stopping distance are the run's."""
    log, run_kpi = _run_with_fault(tmp_path, "fuzz:20000", "fuzz.log")
    ins = inspect_log.inspect_log(log, preset="paper")
    rep = ins.report
    assert abs(rep["stopping_distance_m"] / run_kpi["stopping_distance_m"] - 1) < 0.01
    assert rep["time_axis"]["simtime_max_deviation_ms"] <= 10.0
    junk = {m["name"]: m["implausible"] for m in rep["messages"]}
    dlc = {m["name"]: m["dlc_errors"] for m in rep["messages"]}
    assert junk["PLANT_TRUTH_B"] > 0 and dlc["ECU_DIAG"] > 0 and junk["ECU_DIAG"] == 0
    assert len(rep["unknown"]) > 1000 and "more unknown identifiers" in inspect_log.text(ins)


def _retime(src: Path, dst: Path, change) -> None:
    """Copy a candump log, giving line i the timestamp text change(i, timestamp)."""
    out = []
    for i, line in enumerate(src.read_text().splitlines()):
        stamp, rest = line.split(")", 1)
        out.append(f"({change(i, stamp[1:])}){rest}")
    dst.write_text("\n".join(out) + "\n")


def test_timestamps_going_backwards_are_warned_about(system_run, tmp_path):
    log, _ = system_run
    bad = tmp_path / "back.log"
    _retime(log, bad, lambda i, ts: f"{float(ts) - 5.0:.6f}" if i in (40, 41, 300) else ts)
    warnings = inspect_log.inspect_log(bad, preset="paper").report["warnings"]
    hits = [w for w in warnings if "timestamps go backwards 2 time(s)" in w]
    assert hits and "back.log:41" in hits[0], warnings
    assert not any("go backwards" in w for w in inspect_log.inspect_log(log, preset="paper").report["warnings"])


@pytest.mark.parametrize("value", ["nan", "inf"])
def test_non_finite_timestamps_give_a_warning_and_valid_json(system_run, tmp_path, value):
    log, _ = system_run
    bad = tmp_path / f"{value}.log"
    _retime(log, bad, lambda i, ts: value if i in (10, 200) else ts)
    r = _cli("inspect", str(bad), "--preset", "paper", "--json")
    assert r.returncode == 0, r.stderr
    report = json.loads(r.stdout, parse_constant=lambda c: pytest.fail(f"{c} is not JSON"))
    assert any("2 frame(s) with a timestamp that is not finite" in w for w in report["warnings"])


# --- interop (issue 11, item 4) ----------------------------------------------------------------

def _asc_copy(src: Path, dst: Path) -> None:
    writer = can.Logger(str(dst))
    for msg in can.LogReader(str(src)):
        writer.on_message_received(msg)
    writer.stop()


def test_an_asc_without_end_triggerblock_is_read_with_a_warning(system_run, inspected, tmp_path):
    """python-can reads an ASC file that ends without `End TriggerBlock` (can-utils'
    log2asc writes none, a cut file has none): inspect reads it too, and says so."""
    log, _ = system_run
    full = tmp_path / "full.asc"
    _asc_copy(log, full)
    lines = full.read_text().splitlines(keepends=True)
    assert lines[-1].lower().startswith("end triggerblock")
    cut = tmp_path / "cut.asc"
    cut.write_text("".join(lines[:-1]))
    r = inspect_log.inspect_log(cut, preset="paper").report
    assert any(f"cut.asc:{len(lines) - 1}: no 'End TriggerBlock'" in w for w in r["warnings"]), \
        r["warnings"]
    assert r["log"]["frames"] == inspected.report["log"]["frames"]
    assert r["stopping_distance_m"] == pytest.approx(inspected.report["stopping_distance_m"], rel=1e-9)


@pytest.mark.skipif(shutil.which("log2asc") is None, reason="can-utils' log2asc is not installed")
def test_log2asc_output_is_read(system_run, inspected, tmp_path):
    """The run's candump log through can-utils' log2asc, as a user converts it."""
    log, _ = system_run
    asc = tmp_path / "converted.asc"
    subprocess.run(["log2asc", "-I", str(log), "-O", str(asc), "vcan0"], check=True, timeout=60)
    assert "End TriggerBlock" not in asc.read_text()
    r = _cli("inspect", str(asc), "--preset", "paper", "--json")
    assert r.returncode == 0, r.stderr
    rep = json.loads(r.stdout)
    assert any("no 'End TriggerBlock'" in w for w in rep["warnings"])
    ref = inspected.report
    assert {m["name"]: m["count"] for m in rep["messages"]} == \
        {m["name"]: m["count"] for m in ref["messages"]}
    assert rep["stopping_distance_m"] == pytest.approx(ref["stopping_distance_m"], rel=1e-6)


def test_a_dead_ecu_is_not_active(tmp_path):
    """`abs-sim run --fault kill:ecu@0.4`: after the ECU's last ECU_DIAG, inspect carries its
    ACTIVE mode only for the DBC timeout (rx.TIMEOUT_PERIODS cycles), then the mode is NONE and
    no period is active, so the slip RMS error is the run's, not that of a locked wheel."""
    from dbc.rx import TIMEOUT_PERIODS
    from ecu.firmware.mode import ACTIVE

    log, run_kpi = _run_with_fault(tmp_path, "kill:ecu@0.4", "dead.log")
    ins = inspect_log.inspect_log(log, preset="paper")
    rep = ins.report
    *_, dead = rep["mode_changes"]
    assert (dead["from"], dead["to"]) == ("ACTIVE", "NONE"), rep["mode_changes"]
    # the period of the ECU's last ECU_DIAG: the WHEEL_SPEEDS frames before it, less one
    ids = [re.search(r"\s([0-9A-Fa-f]+)#", ln).group(1).upper() for ln in log.read_text().splitlines()]
    last_diag = max(i for i, x in enumerate(ids) if x == "300")
    last_diag_period = ids[:last_diag].count("100") - 1
    assert dead["period"] == last_diag_period + TIMEOUT_PERIODS + 1
    mode = ins.meta["arrays"]["mode"]
    assert (mode[: dead["period"]] == ACTIVE).any() and not (mode[dead["period"]:] == ACTIVE).any()
    for wheel in ("front", "rear"):
        assert rep["slip_rms_error"][wheel] == pytest.approx(run_kpi["slip_rms_error"][wheel],
                                                             rel=0.1, abs=3e-4)
    text = _cli("inspect", str(log), "--preset", "paper").stdout
    assert re.search(r"ACTIVE +NONE +no ECU_DIAG within its timeout", text), text


def test_csv_into_a_missing_folder_is_one_line(system_run, tmp_path):
    log, _ = system_run
    r = _cli("inspect", str(log), "--preset", "paper", "--csv", str(tmp_path / "nothere" / "s.csv"))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1
    assert re.search(r"nothere.* does not exist", r.stderr), r.stderr


def test_piped_text_is_plain_and_its_columns_never_run_together(system_run, tmp_path):
    """Through a pipe (not a terminal): no escape codes; every row of the message table has
    one field per column, so no two numbers run together (`1.7232002.904`)."""
    from tools.analysis.inspection.report import MESSAGE_COLUMNS

    log, _ = system_run
    r = _cli("inspect", str(log), "--preset", "paper")
    assert r.returncode == 0, r.stderr
    assert "\x1b" not in r.stdout
    lines = r.stdout.splitlines()
    head = next(i for i, ln in enumerate(lines) if ln.startswith("message"))
    assert set(lines[head + 1]) == {"-"}
    rows = list(itertools.takewhile(lambda ln: ln.strip() and not ln.startswith("periods"),
                                    lines[head + 2:]))
    assert len(rows) == 13  # the messages of the DBC in the log (issue 12: +LONG_ACCEL, ECU_REFSPEED, PLANT_TRUTH_C)
    for ln in rows:
        assert len(ln.split()) == len(MESSAGE_COLUMNS), ln
        assert all(re.fullmatch(r"[A-Z_]+|0x[0-9a-f]+|-?\d+(\.\d+)?|-", f) for f in ln.split()), ln


def test_a_log_of_two_runs_is_refused_in_one_line(tmp_path):
    """Two runs back to back (the plant's SimTime starts again) gave a negative stopping
    distance with exit 0; now one line naming where the second run starts, exit 2."""
    golden = (Path(__file__).parent / "data" / "golden_ecu.log").read_text()
    two = tmp_path / "two.log"
    two.write_text(golden + golden)
    second = len(golden.splitlines()) + 1
    done = subprocess.run([sys.executable, "-m", "tools.cli", "inspect", str(two), "--preset", "paper"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr.startswith(f"abs-sim: error: {two}: holds 2 runs") and "Traceback" not in done.stderr
    first = next(i for i, line in enumerate(golden.splitlines(), 1) if " 401#" in line)
    assert f"lines {first}, {second + first - 1}" in done.stderr


def test_a_stray_simtime_of_another_run_is_not_a_second_run(tmp_path):
    """One forged or stray PLANT_TRUTH_B with SimTime 0 in the middle does not split the log."""
    lines = (Path(__file__).parent / "data" / "golden_ecu.log").read_text().splitlines()
    stray = next(line for line in lines if " 401#" in line)  # the first: SimTime 0
    mid = len(lines) // 2
    one = tmp_path / "one.log"
    one.write_text("\n".join(lines[:mid] + [stray] + lines[mid:]) + "\n")
    from tools.analysis.inspection.analysis import runs_in

    assert len(runs_in(inspect_log.read_log(one), Codec().db)) == 1
    assert len(runs_in(inspect_log.read_log(Path(__file__).parent / "data" / "golden_ecu.log"),
                       Codec().db)) == 1
