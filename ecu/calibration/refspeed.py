"""Calibration of the vehicle reference-speed estimator and its sensor plausibility checks.

One table (SI, rows as in ecu/calibration/table.py), used by the float twin
(ecu/floatref/refspeed.py) as it is and turned into the firmware's integers
by ecu/firmware/calibration_q.py `derive_refspeed()` (init time). The
estimator is a block of the ECU shell that every controller runs (the node
steps it for each), hence its own table beside the controllers'. Values and
reasons: docs/ASSUMPTIONS.md, "Reference speed".
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

from ecu.calibration.odafnc import CAR_CALIBRATIONS, DEFAULT_CALIBRATION, OdafncCalibration
from ecu.calibration.table import param, positive

GRAVITY = 9.81  # m/s^2
_WHY = "docs/ASSUMPTIONS.md, Reference speed"
_PROBE = "docs/ASSUMPTIONS.md, Reference speed: the probe window"
_ROLL = "docs/ASSUMPTIONS.md, Reference speed: the offset learnt while rolling"
_ODAFNC = "from the controller's calibration (from_odafnc)"
_PERIODS = "whole ECU periods in the firmware"


@dataclass(frozen=True)
class RefSpeedCalibration:
    """Gains, limits and plausibility thresholds of the reference-speed estimator (SI)."""

    period: float = positive(0.005, "s", "the ECU cycle", _ODAFNC)
    wheel_radius: float = positive(0.3, "m", "the ECU's nominal wheel radius R", _ODAFNC)
    # a reading of a (1 + k g ...) is scaled back by 1 / (1 + pitch_gradient g) (small angles)
    pitch_gradient: float = param(
        math.radians(1.0) / GRAVITY, "rad/(m/s^2)", "the ECU's nominal body pitch per unit "
        "deceleration", "the plant's default (plant/sensors.py): 1 degree per g", low=0.0)
    max_decel: float = positive(
        1.5 * GRAVITY, "m/s^2", "the reference falls at most this fast", "EP 0 348 072: slew-rate "
        "limits set by physically possible decelerations; no car brakes harder than 1.5 g")
    # a braked wheel is never faster than the car: drift and sensor noise are corrected, a
    # spinning wheel is not followed
    max_rise: float = positive(3.0, "m/s^2", "the reference rises to the fastest wheel at most "
                               "this fast", _WHY)
    # false: the slew limit counts from the last estimate, so a wheel above the prediction
    # holds the reference up however hard the car brakes; a light wheel that spins back up
    # after a lock overshoots the car for 20-40 ms (the tyre's relaxation), and then held it
    # 0.1-0.3 m/s high for the rest of the stop: true counts from the prediction v + a T
    rise_from_prediction: bool = param(
        False, "bool", "the rise towards a faster wheel is slew-limited from the predicted "
        "speed (true) or from the last estimate (false)", _WHY)
    # below coast_decel the tyres carry no brake force: an over-estimate would otherwise hold
    # the brakes off for good
    coast_decel: float = positive(
        0.3, "m/s^2", "coasting: the deceleration estimate weaker than this", _WHY)
    anchor_rate: float = positive(
        3.0, "m/s^2", "coasting: the reference falls to the fastest wheel at this rate", _WHY)
    accel_filter_shift: int = param(
        3, "1", "deceleration estimate a += (a_meas - a) / 2^shift per period", "time constant "
        "8 periods, 40 ms", low=0, high=15)
    check_min_speed: float = param(3.0, "m/s", "wheel checks only above this reference speed",
                                   _WHY, low=0.0)
    implausible_slip: float = param(
        0.9, "1", "a wheel reading below (1 - this) of the reference ... (dead / dropped out)",
        _WHY, low=0.0, high=1.0)
    dead_time: float = positive(0.5, "s", "... this long: the sensor is dead", _WHY)
    # the largest wheel deceleration, full brake torque on no friction, is ~1.1 m/s per period
    max_wheel_step: float = positive(
        1.5, "m/s", "a wheel's surface speed jumping more than this in one period is not physical",
        _WHY)
    # a dead edge-timed sensor's reading decays as the pitch over the time since its last edge:
    # the first step is the large one; otherwise the wheel slowed as a wheel does and is locked
    jump_memory: float = positive(
        0.04, "s", "a reading fallen into the low band within this of a too large step: the "
        "sensor, not a locked wheel", _WHY)
    noisy_up: int = param(8, "1", "leaky counter: + this per implausible step, - 1 per "
                          "plausible one", _WHY, low=1)
    noisy_limit: int = param(64, "1", "the sensor is noisy at this count", _WHY, low=1)
    # its noise moves the accelerometer's output every sample
    stuck_time: float = positive(0.25, "s", "the accelerometer's raw output unchanged this "
                                 "long: stuck", _WHY)
    # under slip control every wheel slips the whole stop: the rear wheel's y_m is set to 0 for
    # a short window so that it runs up to the car's speed and the reference is re-anchored
    probe_drift: float = positive(0.05, "m/s^2", "the accelerometer offset assumed left after "
                                  "learning (2.5 x the default)", _PROBE)
    probe_rel: float = positive(0.03, "1", "the next probe once probe_drift x time reaches this "
                                "part of v", _PROBE, high=1.0)
    probe_gap: float = param(0.5, "s", "at least this between probes", _PROBE, low=0.0)
    probe_min_speed: float = param(4.0, "m/s", "no probe below this speed (the cut-off is "
                                   "2.78 m/s)", _PROBE, low=0.0)
    # a probe costs distance at once and pays back over the rest of the stop; on a high
    # friction the free wheel's lead also makes the anchor worse
    probe_remaining: float = param(2.5, "s", "no probe when the stop ends sooner than this "
                                   "(v / |a_hat|)", _PROBE, low=0.0)
    probe_min_len: float = param(0.04, "s", "a probe window lasts at least this", _PROBE, low=0.0)
    probe_quiet: float = param(0.02, "s", "... and ends once the wheel has not risen for this "
                               "long", _PROBE, low=0.0)
    probe_margin: float = param(0.02, "m/s", "a rise counts above this (the reading's noise)",
                                _PROBE, low=0.0)
    probe_max_len: float = positive(0.3, "s", "a wheel still rising then: no anchor", _PROBE)
    # false: the window tracks the probed wheel's highest reading and anchors on it; a light
    # wheel on a relaxing tyre spins up past the car (by 0.3-0.5 m/s on snow), so the highest
    # reading is the overshoot, the settled wheel stays below it by more than the margin and
    # the window times out, the overshoot having lifted the reference meanwhile (0.1-0.3 m/s
    # high at the end of a stop on snow). true: the wheel is still once its reading moves as
    # the car's prediction does, and the anchor is its latest reading
    probe_settled: bool = param(
        False, "bool", "the probe anchors on the settled reading (true) or the highest one "
        "(false)", _PROBE)
    # a free wheel on a decelerating car runs ahead of it by I a / (R^2 C_s): 0.5 % at 5 m/s^2
    probe_tol: float = param(0.01, "1", "an anchor is this good: a drift beyond it is learnt",
                             _PROBE, low=0.0, high=1.0)
    bias_shift: int = param(1, "1", "the offset estimate moves 1/2^this of each window's "
                            "measured offset", _PROBE, low=0, high=15)
    bias_max: float = param(1.0, "m/s^2", "the learnt offset is kept within +-this (a 10 % "
                            "grade)", _PROBE, low=0.0)
    # brake released and the wheels together (all roll at the car's speed): the accelerometer's
    # integral against the wheels' speed change is its offset, the grade included
    roll_min: float = positive(0.5, "s", "the rolling window's offset replaces the estimate "
                               "from this long on", _ROLL)
    roll_max: float = positive(4.0, "s", "then a new window starts (the last offset kept "
                               "meanwhile)", _ROLL)
    roll_agree: float = param(0.01, "1", "every wheel within this part of the reference: all "
                              "roll free", _ROLL, low=0.0, high=1.0)


DEFAULT_REFSPEED = RefSpeedCalibration()
#: The estimator for the compact car (plant/params.py COMPACT): its light wheel on the Magic
#: Formula tyre runs up in a probe window, overshoots and rings, and the reading of the free
#: wheel moves by 0.02-0.04 m/s from period to period (measured on snow-ice), so at the
#: paper's 0.02 m/s no window ever saw it still: every window ran its 0.3 s without an anchor
#: and the next began 0.5 s later, the rear brake released a third of a long stop on ice
#: (snow-ice 1.098 x the bound). 0.07 m/s lets the window close on the settled wheel, and
#: 2 s between windows bounds what a failed one costs (snow-ice 1.018, jump-dry-ice 1.028;
#: 0.1 m/s anchored low enough to end the ABS at 3.3 m/s on jump-dry-ice). On snow the wheel's
#: overshoot was still taken for the car (the highest reading) until probe_settled anchored
#: on the settled reading (jump-dry-snow-fast 1.072 -> 1.052; docs/ASSUMPTIONS.md,
#: "Controller on the realistic car").
COMPACT_REFSPEED = replace(DEFAULT_REFSPEED, probe_margin=0.07, probe_gap=2.0,
                           rise_from_prediction=True, probe_settled=True)
#: The estimator's calibration for each car of CAR_CALIBRATIONS, by name.
CAR_REFSPEEDS = {"paper": DEFAULT_REFSPEED, "compact": COMPACT_REFSPEED}
#: The rows of an ODAFNC calibration that describe the ECU's nominal car (not its gains): an
#: ECU whose rows equal a car's calibration there runs that car's estimator (below).
CAR_ROWS = ("wheel_radius", "wheel_inertia", "brake_gain", "supply_pressure",
            "reservoir_pressure", "build_gain", "dump_gain", "build_valve_delay",
            "dump_valve_delay")


#: max_wheel_step is at least this multiple of the car's own full-torque step (full_torque_step)
STEP_MARGIN = 1.3


def full_torque_step(cal: OdafncCalibration) -> float:
    """m/s: how far a wheel's surface speed can fall in one period, the full supply pressure's
    brake torque on no friction, R (K_b P_s / I) T, with the ECU's nominal car of `cal`."""
    return cal.wheel_radius * cal.brake_gain * cal.supply_pressure / cal.wheel_inertia * cal.period


def car_refspeed(cal: OdafncCalibration) -> RefSpeedCalibration:
    """CAR_REFSPEEDS' table of the car whose calibration has `cal`'s CAR_ROWS (the ECU's
    gains may differ, --ecu-set), else the default table."""
    for car, nominal in CAR_CALIBRATIONS.items():
        if all(getattr(cal, row) == getattr(nominal, row) for row in CAR_ROWS):
            return CAR_REFSPEEDS[car]
    return DEFAULT_REFSPEED


def from_odafnc(cal: OdafncCalibration = DEFAULT_CALIBRATION) -> RefSpeedCalibration:
    """The estimator's calibration for an ODAFNC calibration: its car's table (car_refspeed)
    with its period and wheel radius, and a wheel step counted as implausible only beyond
    STEP_MARGIN x the car's full-torque step (a light wheel with a strong brake, the compact
    car's, falls 4 m/s in a period; the paper's car 1.1 m/s, where the row's 1.5 m/s stays)."""
    base = car_refspeed(cal)
    step = max(base.max_wheel_step, STEP_MARGIN * full_torque_step(cal))
    return replace(base, period=cal.period, wheel_radius=cal.wheel_radius, max_wheel_step=step)
