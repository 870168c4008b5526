"""The onboard optimal-slip estimator: firmware (ecu/firmware/peak_slip.py) against its float
twin (ecu/floatref/peak_slip.py), and what the estimator must do on a known tyre curve.

The synthetic wheel: a Burckhardt curve mu(s) = c1 (1 - exp(-c2 s)) - c3 s (the set of
../shared/REFERENCES.md, so the peak is known in closed form) under a normal load, the
vehicle braking at a constant deceleration, the slip following y_m with a first-order
lag (the ODAFNC's tracking), and the readings the ECU gets (the wheel speed as the mean
over the period before the sample, as the edge timing of plant/sensors.py gives it; P_hat
the pressure at the sample, for which the wheel dynamics (15) hold). The firmware runs that
loop; the float twin gets the same inputs, dequantised (the manner of
tests/test_firmware_blocks.py), so both see the same wheel. Measured (600 cycles): the
largest |s_hat firmware - float| is 2.6 LSB of Q15 on dry, 9.8 on wet, 0.5 on snow with the
wheel's inertia (the synthetic slip moves faster than a brake could move it: the estimate
runs to S_MAX), and 8.5, 14.7, 13.5 LSB on the stretched curves without inertia (s_hat 0.1
to 0.4: below 0.2 %); the bound is 1 % of the largest s_hat plus 4 LSB.
"""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ecu.calibration import DEFAULT_CALIBRATION as CAL, DEFAULT_PEAK_SLIP
from ecu.firmware import peak_slip as fw
from ecu.firmware.calibration_q import derive_peak
from ecu.floatref import peak_slip as fl

Q15 = 1 << 15
T = CAL.period


def burckhardt(c1: float, c2: float, c3: float):
    """mu(s) and its peak slip ln(c1 c2 / c3) / c2."""
    return (lambda s: c1 * (1.0 - math.exp(-c2 * s)) - c3 * s), math.log(c1 * c2 / c3) / c2


def synthetic_inputs(mu, n: int, v0: float = 30.0, decel: float | None = None,
                     load: float = 4000.0, lag: float = 0.2, est=None, cal=CAL):
    """Run the synthetic wheel on the firmware estimator `est` (closed loop through its y_m);
    returns [(speed_raw, decel_raw, [(wheel_raw, p_hat_q8)] per channel)] per cycle. The car
    decelerates at `decel` (default: g times the curve's largest mu on 0..0.4, the grip
    the wheels use near the peak). As the sensors give it (plant/sensors.py): the wheel
    reading of cycle k is the mean speed over the period before it, (w_{k-1} + w_k) / 2,
    and P_hat_k the pressure at t_k, for which (15) holds with dw/dt at t_k (the central
    difference, its w_{k+1} from the slip's next step on the y_m of now)."""
    if decel is None:
        decel = 9.80665 * max(mu(i / 1000) for i in range(1, 401))
    r, inertia = cal.wheel_radius, cal.wheel_inertia
    seq = []
    s = [0.0, 0.0]
    w_prev = [v0 / r] * 2
    decel_raw = round(decel * 1000)  # the reference-speed estimator's, raw 0.001 m/s^2
    for k in range(n):
        v = max(v0 - decel * k * T, 3.0)
        v_next = max(v0 - decel * (k + 1) * T, 3.0)
        speed_raw = round(v / 0.01)
        chans = []
        est.begin(decel_raw, True)
        for ch in range(2):
            y = est.y_m_q15[ch] / Q15
            s[ch] += lag * (y - s[ch])
            w = v * (1.0 - s[ch]) / r
            w_next = v_next * (1.0 - (s[ch] + lag * (y - s[ch]))) / r
            p = (r * load * mu(s[ch]) - inertia * (w_next - w_prev[ch]) / (2 * T)) / cal.brake_gain \
                + cal.reservoir_pressure
            wheel_raw = max(0, round(0.5 * (w + w_prev[ch]) / 0.01))
            w_prev[ch] = w
            p_q8 = max(0, round(p / 1e5 * 256))
            chans.append((wheel_raw, p_q8))
            est.step(ch, wheel_raw, speed_raw, p_q8, True)
        seq.append((speed_raw, decel_raw, chans))
    return seq


def replay_float(seq, cal=CAL):
    """The float twin on the same inputs, dequantised; its s_hat per cycle and channel."""
    est = fl.PeakSlip(cal)
    out = []
    for speed_raw, decel_raw, chans in seq:
        est.begin(decel_raw / 1000, True)
        for ch, (wheel_raw, p_q8) in enumerate(chans):
            est.step(ch, wheel_raw * 0.01, speed_raw * 0.01, p_q8 / 256 * 1e5, True)
        out.append(list(est.s_hat))
    return out


def run_fixed(mu, n, cal=CAL, **kw):
    pc = derive_peak(cal)
    est = fw.PeakSlip(pc)
    track = []
    orig_step = est.step

    def step(ch, *a):
        r = orig_step(ch, *a)
        if ch == 1:
            track.append([x / Q15 for x in est.s_hat_q15])
        return r

    est.step = step
    seq = synthetic_inputs(mu, n, est=est, cal=cal, **kw)
    return seq, track


#: the wheel without inertia: the pressure sampled at the cycle gives the force of that
#: instant exactly (with inertia, a wheel sampled once a cycle has no exact pressure)
NO_INERTIA = replace(CAL, wheel_inertia=0.0)


@pytest.mark.parametrize("curve", [(1.2801, 23.99, 0.52), (0.857, 33.822, 0.347),
                                   (0.1946, 94.129, 0.0646)], ids=["dry", "wet", "snow"])
def test_firmware_follows_its_float_twin(curve):
    mu, _ = burckhardt(*curve)
    seq, fixed = run_fixed(mu, 600)
    flt = replay_float(seq)
    err = max(abs(a - b) for fr, lr in zip(fixed, flt) for a, b in zip(fr, lr))
    ref = max(abs(b) for lr in flt for b in lr)
    assert err <= 0.01 * ref + 4 / Q15, err


#: Burckhardt's dry, wet and snow sets stretched to twice the slip (c2, c3 halved: the same
#: peak friction at twice the slip), so that the peak lies above the prior of its friction
#: (the floor) and the estimator must find it by the slope: our plant's optima are about
#: twice Burckhardt's (docs/ASSUMPTIONS.md)
STRETCHED = [(1.2801, 23.99 / 2, 0.52 / 2), (0.857, 33.822 / 2, 0.347 / 2),
             (0.1946, 94.129 / 2, 0.0646 / 2)]


@pytest.mark.parametrize("curve", STRETCHED, ids=["dry", "wet", "snow"])
def test_firmware_follows_its_float_twin_while_seeking(curve):
    """The same on the stretched curves without inertia, where the estimate climbs to the
    peak and circles it (the twin test above runs at S_MAX much of the time)."""
    mu, _ = burckhardt(*curve)
    seq, fixed = run_fixed(mu, 600, NO_INERTIA)
    flt = replay_float(seq, NO_INERTIA)
    err = max(abs(a - b) for fr, lr in zip(fixed, flt) for a, b in zip(fr, lr))
    ref = max(abs(b) for lr in flt for b in lr)
    assert err <= 0.01 * ref + 4 / Q15, err


@pytest.mark.parametrize("curve", STRETCHED, ids=["dry", "wet", "snow"])
def test_estimate_settles_near_the_known_peak(curve):
    """From the start value 0.2 the desired slip climbs to the curve's peak (0.34, 0.26,
    0.12, above the floor at 0.17, 0.13, 0.06) and stays within +-25 % of it over the last
    0.5 s of 3 s (the curves are flat there: 25 % off costs < 2 % of the force). Measured:
    1.09, 1.07, 1.23 x the peak (front)."""
    mu, peak = burckhardt(*curve)
    _, fixed = run_fixed(mu, 600, NO_INERTIA)
    late = [row for row in fixed[-100:]]
    for ch in range(2):
        mean = sum(r[ch] for r in late) / len(late)
        assert abs(mean - peak) <= 0.25 * peak, (ch, mean, peak)


def test_clamped_to_the_plausible_range():
    """A curve that rises to s = 1 (Burckhardt's ice: c3 = 0, plus a slope) drives s_hat to
    S_MAX, no further; one that falls from the start drives it down to the floor, the prior
    of the grip the car uses (never below S_MIN)."""
    pc = derive_peak(CAL)
    _, up = run_fixed(lambda s: 0.05 * (1.0 - math.exp(-306.39 * s)) + 0.2 * s, 800, NO_INERTIA)
    assert max(max(r) for r in up) <= pc.s_max_q15 / Q15
    assert up[-1][0] == pytest.approx(pc.s_max_q15 / Q15)
    _, down = run_fixed(lambda s: 0.5 - 0.6 * s, 800, NO_INERTIA)
    floor = max(DEFAULT_PEAK_SLIP.s_min, fl.prior_slip(0.5))
    assert min(min(r) for r in down) >= DEFAULT_PEAK_SLIP.s_min  # before the first seed: s_min
    assert min(min(r) for r in down[pc.settle + 1:]) >= floor - 1e-3  # after it: the floor (mu_veh from the quantised speed)
    assert down[-1][0] == pytest.approx(floor, abs=1e-3)


def test_seeded_at_the_prior_then_reseeded_on_a_surface_change():
    """SETTLE cycles at mu_veh 0.8: s_hat at the prior of 0.8; mu_veh steady: no new seed;
    mu_veh falling to 0.2 SETTLE cycles later: s_hat at the prior of 0.2."""
    pc = derive_peak(CAL)
    est = fw.PeakSlip(pc)
    for _ in range(pc.settle):
        est.begin(round(0.8 * 9.80665 * 1000), True)
    assert est.s_hat_q15[0] == pc.s_start_q15
    est.begin(round(0.8 * 9.80665 * 1000), True)
    assert abs(est.s_hat_q15[0] / Q15 - fl.prior_slip(0.8)) < 3 / Q15
    est.s_hat_q15[0] = est.s_hat_q15[1] = 5000
    for _ in range(2 * pc.settle):
        est.begin(round(0.8 * 9.80665 * 1000), True)
    assert est.s_hat_q15 == [5000, 5000]
    est.begin(round(0.2 * 9.80665 * 1000), True)
    assert abs(est.s_hat_q15[0] / Q15 - fl.prior_slip(0.2)) < 3 / Q15
    assert est.s_hat_q15 == [est.s_hat_q15[0]] * 2


def test_prior_matches_the_float_twin():
    pc = derive_peak(CAL)
    for i in range(0, 1500):
        mu = i / 1000
        assert abs(fw.prior_q15(round(mu * Q15), pc) / Q15 - fl.prior_slip(mu)) < 2 / Q15


# -- the wiring: no REFERENCE_SLIP on the bus, none read -----------------------------------
def test_onboard_is_a_reference_source():
    from plant.road_observer import parse_source

    assert parse_source("onboard") == ("onboard", None)


def test_plant_sends_no_reference_and_ecu_cycles_without_it():
    from dbc.codec import Codec
    from ecu.firmware import mode as modes
    from ecu.node import EcuNode
    from plant.node import PlantNode
    from plant.scenario import load_scenario

    codec = Codec()
    ref_id = codec.by_name["REFERENCE_SLIP"].frame_id
    plant = PlantNode(load_scenario("paper", "paper"), "onboard", CAL.period, codec=codec)
    frames = plant.outgoing()
    assert ref_id not in [fid for fid, _ in frames]
    ecu = EcuNode("fixed", CAL, codec=codec, onboard=True)
    out = ecu.run_period(frames)
    assert out, "the ECU must cycle on BRAKE_DEMAND and WHEEL_SPEEDS alone"
    diag = codec.db.decode_message("ECU_DIAG", out[-1][1], decode_choices=False)
    assert diag["Mode"] == modes.ACTIVE and diag["FaultReason"] == 0
    assert ecu.rx.by_name["REFERENCE_SLIP"].last_ok is None
    y_m, s_hat = ecu.onboard_reference()
    assert len(y_m) == len(s_hat) == 2
    # the same frames to an ECU that expects the reference: it waits for it (power-up)
    plain = EcuNode("fixed", CAL, codec=codec)
    out = plain.run_period(frames)
    assert codec.db.decode_message("ECU_DIAG", out[-1][1], decode_choices=False)["FaultReason"] & modes.VALID_REFERENCE


@pytest.mark.parametrize("ecu", ["fixed", "float"])
def test_closed_loop_on_paper(ecu):
    """The whole stop with --reference onboard: it stops, no wheel lock above the cut-off,
    the estimate within 50 % RMS of the true optimum (the measured values are in
    docs/REPRODUCTION.md)."""
    from plant.scenario import load_scenario
    from tools.harness.closedloop import RunConfig, run
    from tools.analysis.report import run_kpis

    cfg = RunConfig(load_scenario("paper", "paper"), reference="onboard", ecu=ecu)
    tr = run(cfg)
    k = run_kpis(tr, cfg, True)
    assert tr.stopped and k["wheel_lock_s"] == 0.0
    assert k["failsafe_entries"] == 0
    assert all(e < 0.5 for e in k["optimal_slip_error_rms"].values()), k["optimal_slip_error_rms"]
    assert tr.onboard_s_hat.shape == tr.slip.shape


@pytest.mark.parametrize("command", [["simulate"], ["run"], ["r13h"]])
def test_onboard_needs_the_odafnc(command, capsys):
    """Another controller cannot use the ODAFNC's estimator: one line, exit 2."""
    from tools.cli import main

    assert main([*command, "--controller", "threshold", "--reference", "onboard"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reference onboard" in err[0], err
