"""Generator of the firmware golden vectors, tests/data/golden_firmware.json.

    .venv/bin/python tests/golden_firmware.py

Regenerate ONLY on an intended change of the firmware's behaviour (or of
DEFAULT_CALIBRATION), and say so in the commit: tests/test_firmware_golden.py
asserts that a fresh FixedOdafnc(derive()) reproduces every stored output bit
for bit, so an unintended change of any integer operation shows up there.

The input sequence (raw integers exactly as the ECU node, ecu/node.py,
passes them to FixedOdafnc.step) is recorded from a real closed-loop run of the
firmware ECU on scenario "paper" by wrapping FixedOdafnc.step; windows of that
run (the start, the three surface changes, the cut-off) are concatenated with
spliced steps that drive FAILSAFE / STANDBY transitions and edge values. The
expected outputs are those of a fresh FixedOdafnc(derive()) replaying the
whole spliced sequence from reset (so the splices need no physical
continuity); for the first window, which starts from reset as the live run
does, record() also checks the replay against the live outputs.

Two files: golden_firmware.json for DEFAULT_CALIBRATION (the hold valve map
and the valve dead times of issue 9) and golden_firmware_paper_map.json for
PAPER_MAP, the paper's complementary valve map without valve delays
(valve_hold = False, both delays 0), which is the firmware as it was before
issue 9: its steps were checked to be bit for bit those of the earlier
golden_firmware.json when it was introduced.
"""
from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np

from ecu.firmware import mode as modes
from ecu.firmware.calibration_q import derive
from ecu.firmware.controller import FixedOdafnc
from ecu.calibration import DEFAULT_CALIBRATION
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run

PATH = Path(__file__).resolve().parent / "data" / "golden_firmware.json"
PAPER_MAP_PATH = PATH.with_name("golden_firmware_paper_map.json")
PAPER_MAP = dataclasses.replace(DEFAULT_CALIBRATION, valve_hold=False, build_valve_delay=0.0,
                                dump_valve_delay=0.0,
                                gamma=1.0e12, table_ratio=0.0)  # the law before issue 9 item 4
INPUT_FIELDS = ("tick", "wheel_raw", "speed_raw", "ref_raw", "demand_raw", "valid_mask")
OUTPUT_FIELDS = ("duty_build", "duty_dump", "mode", "fault_reason", "slip", "u", "theta_norm",
                 "observer_error", "p_hat", "tick")
#: windows of the live "paper" run: (first step, count, what happens there)
WINDOWS = (
    (0, 120, "entry into ACTIVE at 120 km/h from reset, first pressure build"),
    (410, 80, "dry -> wet at step 420 (2.1 s), reference falling 0.28 -> 0.25"),
    (640, 60, "wet -> snow, reference 0.25 -> 0.13"),
    (935, 50, "snow -> ice, reference 0.13 -> 0.10"),
    (1050, 50, "ACTIVE -> STANDBY at the cut-off speed (step 1081), then plain braking"),
)


def constants(fc) -> dict:
    """The integer constants of a FixedCalibration as JSON values."""
    def plain(v):
        if isinstance(v, np.ndarray):
            return v.tolist()
        if isinstance(v, (tuple, list)):
            return [plain(x) for x in v]
        if isinstance(v, (bool, np.bool_)):
            return bool(v)
        return int(v)
    return {f.name: plain(getattr(fc, f.name)) for f in dataclasses.fields(fc)}


def live_inputs(cal=DEFAULT_CALIBRATION) -> tuple[list[dict], list[dict]]:
    """Raw inputs of every FixedOdafnc.step call of the closed-loop "paper" run, and the
    outputs the firmware gave there."""
    inputs, outputs = [], []
    original = FixedOdafnc.step

    def spy(self, tick, wheel_raw, speed_raw, ref_raw, demand_raw, valid_mask):
        inputs.append({"tick": int(tick), "wheel_raw": [int(w) for w in wheel_raw],
                       "speed_raw": int(speed_raw), "ref_raw": [int(r) for r in ref_raw],
                       "demand_raw": int(demand_raw), "valid_mask": int(valid_mask)})
        out = original(self, tick, wheel_raw, speed_raw, ref_raw, demand_raw, valid_mask)
        outputs.append(snapshot(self, out))
        return out

    FixedOdafnc.step = spy
    try:
        run(RunConfig(load_scenario("paper"), ecu="fixed", calibration=cal))
    finally:
        FixedOdafnc.step = original
    return inputs, outputs


def snapshot(fw: FixedOdafnc, out) -> dict:
    """The outputs of one step (copies of the reused buffers) plus P_hat."""
    n = fw.fc.channels
    return {"duty_build": list(out.duty_build[:n]), "duty_dump": list(out.duty_dump[:n]),
            "mode": int(out.mode), "fault_reason": int(out.fault_reason),
            "slip": list(out.slip_q15[:n]), "u": list(out.u_q8[:n]), "theta_norm": list(out.theta_norm_q8[:n]),
            "observer_error": list(out.observer_error_q15[:n]), "p_hat": list(fw.p_hat[:n]),
            "tick": int(out.tick)}


def step(wheel, speed, ref, demand=256, valid=modes.VALID_ALL) -> dict:
    return {"wheel_raw": list(wheel), "speed_raw": speed, "ref_raw": list(ref),
            "demand_raw": demand, "valid_mask": valid}


def faults_after(last: dict) -> list[dict]:
    """FAILSAFE entry, latched reason, the way out via a brake release, STANDBY for a
    low demand, re-entries into ACTIVE; at the inputs of `last` (high speed)."""
    w, v, r = last["wheel_raw"], last["speed_raw"], last["ref_raw"]
    all_ok = modes.VALID_ALL
    seq = [step(w, v, r, valid=all_ok & ~modes.VALID_WHEEL_SPEED)] * 3  # FAILSAFE, reason 1
    seq += [step(w, v, r, valid=all_ok & ~(modes.VALID_VEHICLE_SPEED | modes.VALID_REFERENCE))] * 3
    seq += [step(w, v, r)] * 3  # valid again but still braking: stays FAILSAFE, reason kept
    seq += [step(w, v, r, demand=0)] * 2  # brake released: STANDBY
    seq += [step(w, v, r, demand=12)] * 2  # below the minimum demand (13): STANDBY
    seq += [step(w, v, r, demand=13)]  # ACTIVE again (theta kept)
    seq += [step(w, v, r, valid=all_ok & ~modes.VALID_BRAKE_DEMAND)]  # FAILSAFE, reason 8
    seq += [step(w, v, r, demand=0)]  # STANDBY
    return seq


def edges() -> list[dict]:
    """Low-speed hysteresis, the speed floor, saturated slips, all inputs invalid."""
    ref = [3277, 3277]
    seq = [step([1000, 1000], 300, ref)] * 2  # above cut-off, below re-arm: STANDBY
    seq += [step([1333, 1330], 400, ref)] * 2  # above re-arm: ACTIVE
    seq += [step([1000, 990], 300, ref)]  # between: stays ACTIVE
    seq += [step([920, 920], 277, ref)]  # below the cut-off: STANDBY
    seq += [step([0, 0], 0, ref)]  # speed 0: the floor, slip 1 - 2^-15
    seq += [step([65535, 0], 0, ref)]  # wheel far faster than the car: slip -1
    seq += [step([65535, 65535], 5000, ref)] * 2  # ACTIVE at slip -1: e_1 = 1.1
    seq += [step([65535, 65535], 5000, ref, valid=0)]  # FAILSAFE, reason 15
    seq += [step([65535, 65535], 5000, ref, demand=0, valid=0)]  # still invalid: FAILSAFE
    seq += [step([16000, 16000], 5000, ref, demand=0)]  # valid, released: STANDBY
    seq += [step([16000, 15000], 5000, [32768, 0])] * 3  # ACTIVE, references at the ends
    return seq


def replay(inputs: list[dict], cal=DEFAULT_CALIBRATION) -> list[dict]:
    fw = FixedOdafnc(derive(cal))
    return [snapshot(fw, fw.step(s["tick"], s["wheel_raw"], s["speed_raw"], s["ref_raw"],
                                 s["demand_raw"], s["valid_mask"])) for s in inputs]


def record(cal=DEFAULT_CALIBRATION, name: str = "DEFAULT_CALIBRATION") -> dict:
    """The golden-vector document: spliced raw inputs and a fresh firmware's outputs."""
    live, live_out = live_inputs(cal)
    seq, segments = [], []

    def add(steps: list[dict], what: str) -> None:
        segments.append({"first": len(seq), "count": len(steps), "what": what})
        seq.extend({k: v for k, v in s.items() if k != "tick"} for s in steps)

    for i, (first, count, what) in enumerate(WINDOWS):
        add(live[first:first + count], f"paper, live steps {first}..{first + count - 1}: {what}")
        if i == 1:
            add(faults_after(live[first + count - 1]), "spliced: FAILSAFE (reasons 1, 8), "
                "latching, release to STANDBY, low demand, ACTIVE re-entries")
        if i == len(WINDOWS) - 1:
            add(edges(), "spliced: hysteresis, cut-off, speed floor, saturated slips, "
                "all inputs invalid, references 1 and 0")
    for k, s in enumerate(seq):
        s["tick"] = k  # the firmware only echoes the tick; renumbered over the splices
    expected = replay(seq, cal)
    n0 = WINDOWS[0][1]  # the first window starts from reset, as the live run did
    for k in range(n0):
        live_k = dict(live_out[k], tick=k)
        assert expected[k] == live_k, f"replay differs from the live run at step {k}"
    seen = {o["mode"] for o in expected}, {o["fault_reason"] for o in expected}
    assert seen[0] == {modes.STANDBY, modes.ACTIVE, modes.FAILSAFE}, seen
    assert {1, 8, 15} <= seen[1], seen
    return {
        "about": "Firmware ODAFNC golden vectors: raw inputs per step and the outputs of a "
                 f"fresh FixedOdafnc(derive()) ({name}). Generated by "
                 "tests/golden_firmware.py; checked by tests/test_firmware_golden.py. "
                 "Regenerate only on an intended behaviour change.",
        "units": "raw integers: wheel 0.01 rad/s, speed 0.01 m/s, ref and slip and observer_error "
                 "Q15, demand 1/256 of full supply, duties 1/255, u and theta_norm Q8 bar/s, "
                 "p_hat Q8 bar, mode 0 STANDBY 1 ACTIVE 2 FAILSAFE",
        "input_fields": list(INPUT_FIELDS),
        "output_fields": list(OUTPUT_FIELDS),
        "segments": segments,
        "calibration": constants(derive(cal)),
        "steps": [{"in": s, "out": o} for s, o in zip(seq, expected)],
    }


def write(doc: dict, path: Path = PATH) -> None:
    """JSON with one step per line (reviewable diffs)."""
    head = {k: v for k, v in doc.items() if k != "steps"}
    lines = ["{"]
    for key, value in head.items():
        lines.append(f" {json.dumps(key)}: {json.dumps(value)},")
    lines.append(' "steps": [')
    lines.append(",\n".join("  " + json.dumps(s) for s in doc["steps"]))
    lines.append(" ]")
    lines.append("}")
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    for path, cal, name in ((PATH, DEFAULT_CALIBRATION, "DEFAULT_CALIBRATION"),
                            (PAPER_MAP_PATH, PAPER_MAP, "PAPER_MAP: valve_hold False, no "
                             "valve delays")):
        document = record(cal, name)
        write(document, path)
        print(f"wrote {path} ({len(document['steps'])} steps)")
