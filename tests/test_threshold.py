"""The production-style threshold ABS (ecu/baselines.py ThresholdAbs).

The phase logic on synthetic wheel speeds (the Bosch control cycle: -a ->
hold, lambda_1 -> dump, +a -> hold, +A -> build, below +a -> stepped build,
-a again -> dump at once), the valve states it may command, the mode manager,
and on the `paper` run: no wheel lock above the cut-off, only the documented
valve states, and the node transmitting the hold state on VALVE_CMD.
"""
from __future__ import annotations

from dataclasses import fields, replace

import numpy as np
import pytest

from ecu import baselines as b
from ecu.floatref import mode as modes
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.floatref.controller import EcuInputs
from ecu.node import ECU_KINDS, EcuNode
from tools.harness.closedloop import controller_names
from tools.analysis.kpi import pressure_cycle_rate

CAL = DEFAULT_CALIBRATION
THR = b.DEFAULT_THRESHOLD
R, T = CAL.wheel_radius, CAL.period
V = 30.0  # m/s, vehicle speed of the synthetic inputs


class Driver:
    """Feeds one wheel speed per period (both channels the same) at a given a_w and slip."""

    def __init__(self, ctrl: b.ThresholdAbs, slip: float = 0.05) -> None:
        self.ctrl = ctrl
        self.omega = V * (1.0 - slip) / R

    def step(self, a_w: float = -8.0, slip: float | None = None, v: float = V):
        """One period whose wheel circumferential acceleration is a_w (m/s^2), or a set slip."""
        if slip is not None:
            self.omega = v * (1.0 - slip) / R  # a_w follows from the jump in omega
        else:
            self.omega += a_w * T / R
        return self.ctrl.step(EcuInputs((self.omega, self.omega), v, (0.2, 0.2), 1.0))


def active(thr=THR) -> tuple[b.ThresholdAbs, Driver]:
    """A controller already ACTIVE in its first cycle (phase 1), wheel at slip 0.05."""
    ctrl = b.ThresholdAbs(CAL, thr)
    d = Driver(ctrl)
    out = d.step(a_w=-8.0)
    assert out.mode == modes.ACTIVE
    assert ctrl.phase == [b.BUILD_INITIAL] * 2
    return ctrl, d


def valve_state(d_b: float, d_d: float) -> str:
    """The name of a (d_b, d_d) pair; fails on anything not documented."""
    if (d_b, d_d) == (1.0, 0.0):
        return "build"
    if (d_b, d_d) == (0.0, 0.0):
        return "hold"
    if (d_b, d_d) == (0.0, 1.0):
        return "dump"
    if 0.0 < d_b < 1.0 and d_d == 0.0:
        return "pulsed build"
    if d_b == 0.0 and 0.0 < d_d < 1.0:
        return "pulsed dump"
    raise AssertionError(f"undocumented valve state ({d_b}, {d_d})")


def test_registered_everywhere():
    assert "threshold" in ECU_KINDS
    assert "threshold" in controller_names()


def test_calibration_has_units_and_sane_order():
    assert THR.minus_a < 0.0 < THR.plus_a < THR.plus_A
    assert 0.0 < THR.lambda_1 < 1.0
    assert 0.0 < THR.rebuild_duty <= 1.0 and THR.rebuild_interval >= 1
    # the stepped re-build is 5 to 10 times slower than full build (Bosch)
    assert 5.0 <= THR.rebuild_interval / THR.rebuild_duty <= 10.0
    assert {f.name for f in fields(b.ThresholdCalibration)} >= {
        "minus_a", "plus_a", "plus_A", "lambda_1", "hold_recover_periods"}


def test_full_build_while_the_deceleration_is_below_a():
    ctrl, d = active()
    for _ in range(5):
        out = d.step(a_w=0.5 * THR.minus_a)
        assert ctrl.phase == [b.BUILD_INITIAL] * 2
        assert valve_state(out.duty_build[0], out.duty_dump[0]) == "build"


def test_first_cycle_minus_a_holds_and_no_dump_before_lambda_1():
    ctrl, d = active()
    out = d.step(a_w=THR.minus_a - 5.0)  # -a crossed, slip still small: phase 2, hold
    assert ctrl.phase == [b.HOLD_INITIAL] * 2
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "hold"
    out = d.step(a_w=THR.minus_a - 5.0)
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "hold"


def test_first_cycle_deceleration_recovers_before_lambda_1_builds_again():
    ctrl, d = active()
    d.step(a_w=THR.minus_a - 5.0)
    out = d.step(a_w=-8.0)
    assert ctrl.phase == [b.BUILD_INITIAL] * 2
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "build"


def test_slip_above_lambda_1_dumps_and_dump_lasts_while_beyond_minus_a():
    ctrl, d = active()
    d.step(a_w=THR.minus_a - 5.0)
    out = d.step(slip=THR.lambda_1 + 0.02)  # the jump in omega is also a strong deceleration
    assert ctrl.phase == [b.DUMP] * 2
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "dump"
    assert ctrl.cycles == [1, 1]
    out = d.step(a_w=THR.minus_a - 1.0)
    assert ctrl.phase == [b.DUMP] * 2
    out = d.step(a_w=0.0)  # the deceleration is back above -a: phase 4, hold
    assert ctrl.phase == [b.HOLD_RECOVER] * 2
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "hold"


def _to_hold_recover(thr=THR):
    ctrl, d = active(thr)
    d.step(a_w=thr.minus_a - 5.0)
    d.step(slip=thr.lambda_1 + 0.02)
    d.step(a_w=0.0)
    assert ctrl.phase == [b.HOLD_RECOVER] * 2
    return ctrl, d


def test_plus_a_holds_plus_A_builds_then_holds_then_stepped_build():
    ctrl, d = _to_hold_recover()
    out = d.step(a_w=THR.plus_a + 0.5 * (THR.plus_A - THR.plus_a))
    assert ctrl.phase == [b.HOLD_ACCEL] * 2  # +a: hold
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "hold"
    out = d.step(a_w=THR.plus_A + 5.0)
    assert ctrl.phase == [b.BUILD_ACCEL] * 2  # +A: build
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "build"
    out = d.step(a_w=THR.plus_a + 0.5 * (THR.plus_A - THR.plus_a))
    assert ctrl.phase == [b.HOLD_ACCEL] * 2  # below +A, above +a: hold (phase 6)
    out = d.step(a_w=0.0)
    assert ctrl.phase == [b.STEP_BUILD] * 2  # below +a: phase 7
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == (
        "pulsed build" if THR.rebuild_duty < 1.0 else "build")


def test_stepped_build_pulses_and_minus_a_dumps_at_once():
    thr = replace(THR, rebuild_duty=0.5, rebuild_interval=3)
    ctrl, d = _to_hold_recover(thr)
    d.step(slip=thr.lambda_1 - 0.1)  # the wheel spins up (the jump is far beyond +A)
    assert ctrl.phase == [b.BUILD_ACCEL] * 2
    d.step(a_w=thr.plus_a + 1.0)
    assert ctrl.phase == [b.HOLD_ACCEL] * 2
    states = []
    for _ in range(6):
        out = d.step(a_w=-8.0, slip=None)
        assert ctrl.phase == [b.STEP_BUILD] * 2
        states.append(out.duty_build[0])
    assert states == [0.5, 0.0, 0.0, 0.5, 0.0, 0.0]  # one pulse every 3 periods, hold between
    out = d.step(a_w=thr.minus_a - 1.0)  # phase 8: dump without waiting for lambda_1
    assert ctrl.phase == [b.DUMP] * 2
    assert valve_state(out.duty_build[0], out.duty_dump[0]) == "dump"


def test_no_reacceleration_after_the_hold_dumps_in_pulses_until_the_slip_recovers():
    thr = replace(THR, dump_pulse_duty=0.4, dump_pulse_interval=2)
    ctrl, d = _to_hold_recover(thr)  # the slip stays at lambda_1 + 0.02
    outs = [d.step(a_w=0.0) for _ in range(thr.hold_recover_periods + 3)]
    assert ctrl.phase == [b.DUMP_PULSED] * 2  # low-mu: +a never came, the slip stays high
    assert [valve_state(o.duty_build[0], o.duty_dump[0]) for o in outs[-4:]] == [
        "pulsed dump", "hold", "pulsed dump", "hold"]
    v_low = R * d.omega / (1.0 - (thr.lambda_1 - 0.03))  # same wheel speed, slip under lambda_1
    d.step(a_w=0.0, v=v_low)
    assert ctrl.phase == [b.STEP_BUILD] * 2


def test_deceleration_is_from_two_samples_one_period_apart():
    ctrl, d = active()
    d.step(a_w=-12.0)
    assert ctrl.accel[0] == pytest.approx(-12.0)
    assert ctrl.omega_prev[0] == pytest.approx(d.omega)


def test_below_the_cutoff_and_on_invalid_inputs_the_valves_are_de_energised():
    ctrl, d = active()
    out = d.step(a_w=-8.0, v=CAL.cutoff_speed - 0.5)
    assert out.mode == modes.STANDBY
    assert (out.duty_build, out.duty_dump) == ((1.0, 1.0), (0.0, 0.0))
    out = ctrl.step(EcuInputs((d.omega, d.omega), V, (0.2, 0.2), 1.0, inputs_valid=False))
    assert out.mode == modes.FAILSAFE
    assert (out.duty_build, out.duty_dump) == ((1.0, 1.0), (0.0, 0.0))


def test_re_entering_active_starts_a_first_cycle():
    ctrl, d = _to_hold_recover()
    d.step(v=CAL.cutoff_speed - 0.5)
    d.step(v=CAL.cutoff_speed + CAL.cutoff_hysteresis + 0.5)
    assert ctrl.mode == modes.ACTIVE
    assert ctrl.phase == [b.BUILD_INITIAL] * 2


def test_node_transmits_hold_as_both_duties_zero():
    from dbc import scaling
    from ecu.firmware import mode as fw_modes

    node = EcuNode("threshold", CAL)
    ctrl = node.ctrl.ctrl
    ctrl.mode = modes.ACTIVE
    ctrl.phase, ctrl.timer = [b.HOLD_RECOVER] * 2, [0, 0]
    inp = node.ctrl_inputs  # the contract's record of the raw inputs (ecu/contract.py)
    inp.tick, inp.wheel_raw = 0, [round(0.9 * V / R / scaling.WHEEL_SPEED_LSB)] * 2
    inp.v_ref_raw, inp.ref_raw = round(V / scaling.VEHICLE_SPEED_LSB), [6554, 6554]
    inp.demand_raw, inp.valid = scaling.BRAKE_DEMAND_FULL, fw_modes.VALID_ALL
    o = node.ctrl.step(inp)
    assert ctrl.phase == [b.HOLD_RECOVER] * 2
    assert (o.duty_build, o.duty_dump) == ([0, 0], [0, 0])  # hold, not 255 - build
    # VALVE_CMD carries d_b = d_d = 0 and the plant's decoding gives both valves closed
    fid, data = node.codec.encode("VALVE_CMD", {
        "DutyBuildFront": o.duty_build[0], "DutyDumpFront": o.duty_dump[0],
        "DutyBuildRear": o.duty_build[1], "DutyDumpRear": o.duty_dump[1], "AnswersPeriod": 0},
        scaling=False)
    raw = node.codec.db.get_message_by_frame_id(fid).decode(data, scaling=False)
    assert [scaling.decode_duty(raw[k]) for k in ("DutyBuildFront", "DutyDumpFront",
                                                   "DutyBuildRear", "DutyDumpRear")] == [0.0] * 4


@pytest.fixture(scope="module")
def paper_threshold():
    from plant.scenario import load_scenario
    from tools.harness.closedloop import RunConfig, run

    log = []
    orig = b.ThresholdAbs.step

    def spy(self, inp):
        out = orig(self, inp)
        log.append((out.duty_build, out.duty_dump))
        return out

    b.ThresholdAbs.step = spy
    try:
        trace = run(RunConfig(load_scenario("paper", "paper"), controller="threshold", ecu="float"))
    finally:
        b.ThresholdAbs.step = orig
    return trace, log


def test_paper_no_wheel_lock_above_the_cutoff(paper_threshold):
    from tools.analysis.kpi import trace_kpis

    trace, _ = paper_threshold
    k = trace_kpis(trace)
    assert k["stopping_distance_m"] is not None
    assert k["wheel_lock_s"] == 0.0


def test_paper_valve_states_are_documented_and_duties_in_range(paper_threshold):
    _, log = paper_threshold
    seen = set()
    for d_b, d_d in log:
        for ch in range(2):
            assert 0.0 <= d_b[ch] <= 1.0 and 0.0 <= d_d[ch] <= 1.0
            seen.add(valve_state(d_b[ch], d_d[ch]))
    assert {"build", "hold", "dump"} <= seen  # it really uses the hold state


def test_paper_cycles_within_the_production_range(paper_threshold):
    trace, _ = paper_threshold
    rates = pressure_cycle_rate(trace.t, trace.pressure, trace.mode == 1)
    assert all(3.0 <= r <= 12.0 for r in rates), rates  # production: about 4-10 Hz


def test_pressure_cycle_rate_counts_peaks_with_hysteresis():
    t = np.arange(0.0, 1.0, 0.005)
    p = 50e5 + 10e5 * np.sin(2 * np.pi * 5.0 * t) + 0.5e5 * np.sin(2 * np.pi * 100.0 * t)
    rates = pressure_cycle_rate(t, np.stack([p, np.full_like(t, 50e5)], axis=1),
                                np.ones_like(t, dtype=bool))
    assert rates[0] == pytest.approx(5.0, abs=1.01)  # the 100 Hz ripple does not count
    assert rates[1] == 0.0
