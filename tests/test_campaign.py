"""The short fault campaign (abs-sim campaign --quick) runs in CI."""
from __future__ import annotations

import json

import pytest

from tools.cli import main


def test_quick_campaign(capsys):
    assert main(["campaign", "--quick", "--json", "--preset", "paper"]) == 0
    rows = {r["fault"]: r for r in json.loads(capsys.readouterr().out)["rows"]}
    assert list(rows)[0] == "nominal" and len(rows) == 8
    for r in rows.values():
        assert set(r) >= {"fault", "crashed", "stopping_distance_m", "wheel_lock_s",
                          "failsafe_entries", "rejected_frames"}
        assert r["crashed"] is False and r["stopping_distance_m"] is not None
    # issue 5: with drop:0.05 no fail-safe and no wheel lock above the cut-off
    assert rows["drop:0.05"]["failsafe_entries"] == 0 and rows["drop:0.05"]["wheel_lock_s"] == 0.0
    assert rows["drop:0.05"]["rejected_frames"].get("ecu_lost", 0) > 0
    # a blackout of the plant's frames: FAILSAFE, plain braking, the car still stops
    assert rows["burst:PLANT:2:0.1"]["failsafe_entries"] == 1
    # the ECU's frames lost: the plant de-energises the valves itself
    assert rows["burst:ECU:2:0.1"]["plant_fallback_periods"] > 0
    # SecOC verifies first (the default): a flipped bit fails the MAC before the E2E CRC
    assert rows["corrupt:0.01"]["rejected_frames"].get("ecu_auth", 0) > 0
    assert rows["corrupt:0.01"]["rejected_frames"].get("ecu_crc", 0) == 0
    # a babbling node on 0x000 from t = 2 s starves every scheduled frame: both nodes time
    # out, the ECU goes FAILSAFE, the plant de-energises the valves, the car still stops
    flood = rows["flood:0x000:4000:2"]
    assert flood["failsafe_entries"] == 1 and flood["plant_fallback_periods"] > 0
    assert flood["rejected_frames"]["ecu_timeout"] > 0 and flood["rejected_frames"]["ecu_unknown"] > 0
    # a spoofer on VALVE_CMD from t = 2 s: with SecOC (no key, zero FV/MAC) every frame is
    # rejected before E2E, so no second sender is suspected and the stop is nominal
    spoof = rows["spoof:VALVE_CMD:2"]
    rej = spoof["rejected_frames"]
    assert rej.get("plant_freshness", 0) + rej.get("plant_auth", 0) == spoof["third_node_sent"] > 1000
    assert rej.get("plant_suspect", 0) == 0 and spoof["plant_fallback_periods"] == 0
    assert spoof["stopping_distance_m"] == rows["nominal"]["stopping_distance_m"]
    # 100,000 random frames: all sent, nearly all rejected by reason, no FAILSAFE, no lock;
    # whatever passed the ECU's E2E checks by chance is counted by message
    fuzz = rows["fuzz:100000"]
    assert fuzz["third_node_sent"] == 100_000
    rejected = fuzz["rejected_frames"]
    assert rejected["ecu_unknown"] + rejected["ecu_dlc"] + rejected.get("ecu_crc", 0) > 80_000
    assert sum(fuzz["third_node_accepted"]["ecu"].values()) <= 10
    assert fuzz["failsafe_entries"] == 0 and fuzz["wheel_lock_s"] == 0.0
    assert abs(fuzz["stopping_distance_m"] / rows["nominal"]["stopping_distance_m"] - 1) < 0.001


def test_the_nominal_row_is_abs_sim_simulate(capsys):
    """One ECU in the table: the campaign's rows run the firmware, like simulate and run."""
    from tools.studies.campaign import row
    from tools.cli import main

    assert main(["simulate", "--scenario", "paper", "--preset", "paper", "--reference", "table", "--json"]) == 0
    simulate = json.loads(capsys.readouterr().out)
    assert row(None, preset="paper")["stopping_distance_m"] == simulate["stopping_distance_m"]


def test_the_preset_reaches_every_row(capsys):
    """`abs-sim campaign --preset realistic` brakes the compact car in memory and between the
    processes: its nominal row is `simulate --preset realistic`, and differs from the paper
    car's."""
    from tools.studies.campaign import campaign

    assert main(["simulate", "--scenario", "paper", "--preset", "realistic", "--reference",
                 "table", "--json"]) == 0
    simulate = json.loads(capsys.readouterr().out)
    result = campaign(("drop:0.05", "drop:0.05 (run)"), preset="realistic")
    assert result["preset"] == "realistic"
    nominal, memory, processes = result["rows"]
    assert nominal["stopping_distance_m"] == simulate["stopping_distance_m"]
    # the processes' row (the launcher, the plant and ECU processes) brakes the same car
    assert processes["stopping_distance_m"] == memory["stopping_distance_m"]
    assert campaign((), preset="paper")["rows"][0]["stopping_distance_m"] != pytest.approx(
        simulate["stopping_distance_m"], rel=0.05)
