"""The reference-speed estimator's table per car (ecu/calibration/refspeed.py CAR_REFSPEEDS):
which table an ECU calibration gets, the wheel-step check scaled to the car, and the firmware
against its float twin with the compact car's rows (rise_from_prediction on)."""
from __future__ import annotations

import math
from dataclasses import replace

from dbc import scaling
from ecu.calibration import BAR, CAR_CALIBRATIONS, COMPACT_CALIBRATION, DEFAULT_CALIBRATION
from ecu.calibration.refspeed import (COMPACT_REFSPEED, DEFAULT_REFSPEED, RefSpeedCalibration,
                                      from_odafnc, full_torque_step)
from ecu.firmware import refspeed as fw
from ecu.firmware.calibration_q import derive_refspeed
from ecu.floatref.refspeed import FloatRefSpeed
from plant.scenario import load_scenario
from tools.harness.closedloop import RunConfig, run

BOUND = 0.02  # m/s: the firmware's roundings, as tests/test_refspeed.py


def test_the_paper_car_keeps_its_estimator():
    """The paper's ECU gets the table it had: the defaults with its period and radius."""
    assert from_odafnc(DEFAULT_CALIBRATION) == RefSpeedCalibration(
        period=DEFAULT_CALIBRATION.period, wheel_radius=DEFAULT_CALIBRATION.wheel_radius)
    assert not from_odafnc(DEFAULT_CALIBRATION).rise_from_prediction


def test_the_compact_car_gets_its_own_table_whatever_its_gains():
    rc = from_odafnc(COMPACT_CALIBRATION)
    assert (rc.probe_margin, rc.probe_gap, rc.rise_from_prediction) == (
        COMPACT_REFSPEED.probe_margin, COMPACT_REFSPEED.probe_gap, True)
    assert from_odafnc(replace(COMPACT_CALIBRATION, omega_c=30.0, gamma=0.0)).probe_gap == 2.0
    # a car the ECU does not know (another brake gain): the default table
    other = replace(COMPACT_CALIBRATION, brake_gain=20.0 / BAR)
    assert from_odafnc(other).probe_gap == DEFAULT_REFSPEED.probe_gap


def test_the_wheel_step_check_is_the_cars_full_torque_step():
    """R K_b P_s T / I by hand: 0.31 m x 17.5 N m/bar x 150 bar x 5 ms / 1 kg m^2 = 4.07 m/s
    on the compact car; the paper's 0.3 x 15 x 150 x 0.005 / 3 = 1.125 m/s keeps the row's 1.5."""
    assert abs(full_torque_step(COMPACT_CALIBRATION) - 0.31 * 17.5 * 150 * 0.005 / 1.0) < 1e-9
    assert abs(full_torque_step(CAR_CALIBRATIONS["paper"]) - 1.125) < 1e-9
    assert from_odafnc(CAR_CALIBRATIONS["paper"]).max_wheel_step == 1.5
    assert from_odafnc(COMPACT_CALIBRATION).max_wheel_step > 4.07 * 1.25


def _speeds(rc: RefSpeedCalibration, seq) -> tuple[list[float], list[float]]:
    """The firmware's and the float twin's reference speed (m/s) over recorded raw inputs."""
    f = fw.RefSpeed(derive_refspeed(rc))
    g = FloatRefSpeed(rc)
    vf, vg = [], []
    for wheel, accel in seq:
        vf.append(f.step(wheel, accel, True, True) * scaling.VEHICLE_SPEED_LSB)
        vg.append(g.step([w * scaling.WHEEL_SPEED_LSB for w in wheel], accel * scaling.ACCEL_LSB,
                         True, True, accel))
    return vf, vg


def test_firmware_follows_the_float_twin_with_the_compact_rows(short_toml):
    """On the short stop of the compact car (a lock at the dry-to-wet jump, the wheel spinning
    back up above the car), with rise_from_prediction on and off: the two twins agree, and the
    row changes what they give (the test would see a twin that ignores it)."""
    trace = run(RunConfig(load_scenario(short_toml, "realistic"), ecu="fixed"))
    seq = [([scaling.encode_wheel_speed(w) for w in om], scaling.encode_accel(a))
           for om, a in zip(trace.omega_meas[:-1], trace.accel_meas[:-1])]
    rc = from_odafnc(COMPACT_CALIBRATION)
    on_f, on_g = _speeds(rc, seq)
    off_f, off_g = _speeds(replace(rc, rise_from_prediction=False), seq)
    assert max(abs(a - b) for a, b in zip(on_f, on_g)) <= BOUND
    assert max(abs(a - b) for a, b in zip(off_f, off_g)) <= BOUND
    assert max(abs(a - b) for a, b in zip(on_f, off_f)) > 0.05


def _probe_run(rc: RefSpeedCalibration) -> tuple[list[float], list[float], list[float], int,
                                                 int]:
    """A stop at 2 m/s^2 on snow-like slip (6 %) with a 0.05 m/s^2 accelerometer offset: when
    the firmware opens its probe window the rear wheel, released, runs up past the car and
    rings about it (+0.37 m/s after 7.5 ms, a 30 ms period decaying in 25 ms: the compact
    car's light wheel on its relaxing tyre on snow, plant/realistic.py, as its trace shows on
    jump-dry-snow-fast). The firmware's and the float twin's v_ref and the true speed (m/s)
    per period, the firmware's anchors and the period its window opened."""
    f = fw.RefSpeed(derive_refspeed(rc))
    g = FloatRefSpeed(rc)
    vf, vg, truth = [], [], []
    opened = None
    for k in range(int(7.0 / rc.period)):
        t = k * rc.period
        v = 20.0 - 2.0 * t
        slip = 0.0 if t < 0.1 else 0.06
        front = rear = v * (1.0 - slip)
        if f.probe_channel == 1 and opened is None:
            opened = k
        if opened is not None:  # released: runs up, overshoots, rings down onto the car
            tau = (k - opened) * rc.period
            rear = (v * (1.0 - slip * math.exp(-tau / 0.008))
                    + 0.5 * math.exp(-tau / 0.025) * math.sin(2.0 * math.pi * tau / 0.03))
        accel = -2.0 * (1.0 + rc.pitch_gradient * 9.81) + 0.05 + 0.004 * (-1) ** k
        wheels = [scaling.encode_wheel_speed(w / rc.wheel_radius) for w in (front, rear)]
        a_raw = scaling.encode_accel(accel)
        vf.append(f.step(wheels, a_raw, True, True) * scaling.VEHICLE_SPEED_LSB)
        vg.append(g.step([w * scaling.WHEEL_SPEED_LSB for w in wheels], a_raw * scaling.ACCEL_LSB,
                         True, True, a_raw))
        truth.append(v)
    assert opened is not None, "no probe window opened"
    return vf, vg, truth, f.anchors, opened


def test_the_probe_anchors_on_the_settled_wheel_not_on_its_overshoot():
    """probe_settled (the compact car's): the window closes on the wheel once it moves as the
    car does and the reference lands on the car's speed within the readings' resolution; the
    paper's rule (the highest reading) takes the overshoot for the car or times out, and the
    overshoot lifts the reference meanwhile. The twins agree on both."""
    rc = from_odafnc(COMPACT_CALIBRATION)
    assert rc.probe_settled
    on_f, on_g, truth, anchors, opened = _probe_run(rc)
    off_f, off_g, _, _, _ = _probe_run(replace(rc, probe_settled=False))
    after = opened + round(0.15 / rc.period)  # the window has closed
    assert anchors >= 1
    # the drift of 0.05 m/s^2 x 5.5 s (0.27 m/s) is gone, to the ring's residual
    assert abs(on_f[after] - truth[after]) < 0.05
    assert abs(off_f[after] - truth[after]) > 0.2
    assert max(abs(a - b) for a, b in zip(on_f, on_g)) <= BOUND
    assert max(abs(a - b) for a, b in zip(off_f, off_g)) <= BOUND
