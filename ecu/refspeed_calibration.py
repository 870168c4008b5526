"""Calibration of the vehicle reference-speed estimator and its sensor plausibility checks.

One table (SI), used by the float reference (ecu/floatref/refspeed.py) as it
is and turned into the firmware's integers by `derive()` (init time, floats
allowed here; ecu/firmware/refspeed.py uses only the integers). Values and
reasons: docs/ASSUMPTIONS.md, "Reference speed".
"""
from __future__ import annotations

import math
from dataclasses import dataclass

from dbc import scaling
from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.firmware.qformat import Q8, Q15, Q16

GRAVITY = 9.81  # m/s^2


@dataclass(frozen=True)
class RefSpeedCalibration:
    """Gains, limits and plausibility thresholds of the reference-speed estimator (SI)."""

    period: float = 0.005  # s, the ECU cycle
    wheel_radius: float = 0.3  # m, the ECU's nominal R
    # the ECU's nominal body pitch (the plant's default, plant/sensors.py): a reading of
    # a (1 + k g ... ) is scaled back by 1 / (1 + pitch_gradient g) (small angles)
    pitch_gradient: float = math.radians(1.0) / GRAVITY  # rad per m/s^2 of deceleration
    # the physically possible: no car brakes harder than 1.5 g (EP 0 348 072: slew-rate
    # limits set by physically possible decelerations)
    max_decel: float = 1.5 * GRAVITY  # m/s^2
    # a braked wheel is never faster than the car: the reference rises to the fastest wheel,
    # at most this fast (drift and sensor noise are corrected, a spinning wheel is not followed)
    max_rise: float = 3.0  # m/s^2
    # coasting: with the deceleration estimate weaker than coast_decel the tyres carry no brake
    # force, so the wheels roll at the car's speed: the reference falls to the fastest wheel at
    # anchor_rate (an over-estimate would otherwise hold the brakes off for good)
    coast_decel: float = 0.3  # m/s^2
    anchor_rate: float = 3.0  # m/s^2
    # deceleration estimate: first-order filter of the corrected accelerometer, per period
    accel_filter_shift: int = 3  # a += (a_meas - a) / 2^3 (time constant 8 periods, 40 ms)
    # -- plausibility (issue 12 item 5) ---------------------------------------------------
    check_min_speed: float = 3.0  # m/s: wheel checks only above this reference speed
    # a wheel reading below (1 - implausible_slip) of the reference this long: dead / dropped out
    implausible_slip: float = 0.9
    dead_time: float = 0.5  # s
    # a wheel's surface speed jumping more than this in one period is not physical (the
    # largest wheel deceleration, full brake torque on no friction, is ~1.1 m/s per period)
    max_wheel_step: float = 1.5  # m/s per period
    # a reading that fell into the low band within this of a step larger than max_wheel_step got
    # there as no wheel does: the sensor (a dead edge-timed sensor's reading decays as the pitch
    # over the time since its last edge: the first step is the large one); otherwise the wheel
    # slowed as a wheel does and is locked (WHEEL_LOCKED, docs/ASSUMPTIONS.md "Reference speed")
    jump_memory: float = 0.04  # s
    noisy_up: int = 8  # leaky counter: + noisy_up per implausible step, - 1 per plausible one
    noisy_limit: int = 64  # the sensor is noisy at this count
    # the accelerometer's raw output unchanged this long: stuck (its noise moves it every sample)
    stuck_time: float = 0.25  # s
    # -- the probe window and the offset it learns (docs/ASSUMPTIONS.md "Reference speed") --
    # under slip control every wheel slips the whole stop and the accelerometer integral carries
    # the reference: the rear wheel's y_m is set to 0 for a short window so that it runs up to
    # the car's speed, the reference is re-anchored on it and the accelerometer's offset (or a
    # grade) is learnt from the drift since the last anchor
    probe_drift: float = 0.05  # m/s^2: the offset assumed left after learning (2.5 x the default)
    probe_rel: float = 0.03  # the next probe once probe_drift x time reaches this part of v
    probe_gap: float = 0.5  # s, at least this between probes
    probe_min_speed: float = 4.0  # m/s: no probe below (the cut-off is 2.78 m/s)
    # nor when the stop ends sooner than this (v / |a_hat|): a probe costs distance at once and
    # pays back over the rest of the stop; on a high friction the free wheel's lead (below)
    # also makes the anchor worse
    probe_remaining: float = 2.5  # s
    probe_min_len: float = 0.04  # s: a window lasts at least this ...
    probe_quiet: float = 0.02  # s: ... and ends once the wheel has not risen for this long
    probe_margin: float = 0.02  # m/s: a rise counts above this (the reading's noise)
    probe_max_len: float = 0.3  # s: a wheel still rising then: no anchor
    # an anchor is this good (a free wheel on a decelerating car runs ahead of it by
    # I a / (R^2 C_s): 0.5 % at 5 m/s^2 with the plant's tyre); a drift beyond it is learnt
    probe_tol: float = 0.01
    bias_shift: int = 1  # the offset estimate moves 1/2^1 of each window's measured offset
    bias_max: float = 1.0  # m/s^2: the learnt offset is kept within +-this (a 10 % grade)
    # -- the offset learnt while the car rolls before a stop (docs/ASSUMPTIONS.md "Reference
    # speed"): with the brake released and the wheels together (all roll at the car's speed)
    # the accelerometer's integral against the wheels' speed change is its offset, the grade
    # included (a car held at constant speed on a grade reads g sin(grade))
    roll_min: float = 0.5  # s: the window's offset replaces the estimate from this long on
    roll_max: float = 4.0  # s: then a new window starts (the last offset kept meanwhile)
    roll_agree: float = 0.01  # every wheel within this part of the reference: all roll free


DEFAULT_REFSPEED = RefSpeedCalibration()


def from_odafnc(cal: OdafncCalibration = DEFAULT_CALIBRATION) -> RefSpeedCalibration:
    """The estimator's calibration for an ODAFNC calibration (its period and wheel radius)."""
    return RefSpeedCalibration(period=cal.period, wheel_radius=cal.wheel_radius)


@dataclass(frozen=True)
class FixedRefSpeedCalibration:
    """The integers of ecu/firmware/refspeed.py (formats in that module's table)."""

    radius_q16: int  # R * 2^16: wheel raw (0.01 rad/s) x this = surface speed, raw 0.01 m/s in Q16
    pitch_comp_q15: int  # 1 / (1 + pitch_gradient g) in Q15
    accel_to_dv_q8: int  # accel raw (0.001 m/s^2) -> speed change per period, Q16 raw 0.01 m/s, x 2^8
    max_decel_raw: int  # accel raw
    max_rise_q16: int  # per period, Q16 raw 0.01 m/s
    accel_filter_shift: int
    coast_q8: int  # coast_decel, raw 0.001 m/s^2 in Q8
    anchor_q16: int  # per period, Q16 raw 0.01 m/s
    check_min_q16: int
    keep_q15: int  # 1 - implausible_slip in Q15
    dead_periods: int
    max_step_q16: int
    jump_memory_periods: int
    noisy_up: int
    noisy_limit: int
    stuck_periods: int
    probe_drift_q16: int  # probe_drift x T, Q16 raw 0.01 m/s
    probe_rel_q15: int
    probe_gap_periods: int
    probe_min_q16: int
    probe_remaining_q4: int  # v_q16 x 2^4 >= -accel_q8 x this: v >= probe_remaining |a_hat|
    probe_min_periods: int
    probe_quiet_periods: int
    probe_margin_q16: int
    probe_max_periods: int
    bias_num: int  # the offset from a drift: bias_q8 = drift_q16 x bias_num // (N accel_to_dv_q8)
    probe_tol_q15: int
    bias_shift: int
    bias_max_q8: int
    roll_min_periods: int
    roll_max_periods: int
    roll_agree_q15: int  # roll_agree in Q15


def derive(rc: RefSpeedCalibration = DEFAULT_REFSPEED) -> FixedRefSpeedCalibration:
    """The firmware's integers for a float calibration (init time)."""
    lsb_v = scaling.VEHICLE_SPEED_LSB  # m/s per raw
    lsb_a = scaling.ACCEL_LSB  # m/s^2 per raw
    q16 = Q16
    return FixedRefSpeedCalibration(
        radius_q16=round(rc.wheel_radius * q16 * scaling.WHEEL_SPEED_LSB / lsb_v),
        pitch_comp_q15=round(Q15 / (1.0 + rc.pitch_gradient * GRAVITY)),
        accel_to_dv_q8=round(lsb_a * rc.period / lsb_v * q16 * Q8),
        max_decel_raw=round(rc.max_decel / lsb_a),
        max_rise_q16=round(rc.max_rise * rc.period / lsb_v * q16),
        accel_filter_shift=rc.accel_filter_shift,
        coast_q8=round(rc.coast_decel / lsb_a * Q8),
        anchor_q16=round(rc.anchor_rate * rc.period / lsb_v * q16),
        check_min_q16=round(rc.check_min_speed / lsb_v * q16),
        keep_q15=round((1.0 - rc.implausible_slip) * Q15),
        dead_periods=round(rc.dead_time / rc.period),
        max_step_q16=round(rc.max_wheel_step / lsb_v * q16),
        jump_memory_periods=round(rc.jump_memory / rc.period),
        noisy_up=rc.noisy_up,
        noisy_limit=rc.noisy_limit,
        stuck_periods=round(rc.stuck_time / rc.period),
        probe_drift_q16=round(rc.probe_drift * rc.period / lsb_v * q16),
        probe_rel_q15=round(rc.probe_rel * Q15),
        probe_gap_periods=round(rc.probe_gap / rc.period),
        probe_min_q16=round(rc.probe_min_speed / lsb_v * q16),
        probe_remaining_q4=round(rc.probe_remaining * lsb_a / lsb_v * q16 / Q8 * 16),
        probe_min_periods=round(rc.probe_min_len / rc.period),
        probe_quiet_periods=round(rc.probe_quiet / rc.period),
        probe_margin_q16=round(rc.probe_margin / lsb_v * q16),
        probe_max_periods=round(rc.probe_max_len / rc.period),
        bias_num=Q8 * Q8,
        probe_tol_q15=round(rc.probe_tol * Q15),
        bias_shift=rc.bias_shift,
        bias_max_q8=round(rc.bias_max / lsb_a * Q8),
        roll_min_periods=round(rc.roll_min / rc.period),
        roll_max_periods=round(rc.roll_max / rc.period),
        roll_agree_q15=round(rc.roll_agree * Q15),
    )
