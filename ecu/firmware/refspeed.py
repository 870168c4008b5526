"""Vehicle reference speed from the wheel speeds and the accelerometer, firmware (init / reset / step).

No sensor measures the vehicle speed v that the slip (1) needs: the ECU
estimates it, after the published ABS practice. EP 0 348 072 ("Vehicle
speed estimation in anti-lock braking systems"): the reference follows the
fastest wheel (a braked wheel is never faster than the car) with slew-rate
limits set by the physically possible decelerations; ESC units add a
longitudinal accelerometer, which carries the reference through the phases
where every wheel slips (which, under a slip controller holding y_m of 0.1
to 0.28, is the whole stop). Per period:

  a_c   = sat(a_raw x 1/(1 + k_pitch g), -max_decel, 0)   pitch compensation; never > 0
  v_p   = v + a_c T                                       prediction (accelerometer)
  v_w   = max over the plausible wheels of R w_i          wheel reference
  v     = max(v_p, min(v_w, v + max_rise T))              never below a wheel, rising slowly
                                                          (v_p + max_rise T: rise_from_prediction)
  a_hat = a_hat + (a_c - a_hat) / 2^shift                 the deceleration estimate

Coasting (a_hat weaker than coast_decel: the tyres carry no brake force, so
the wheels roll at the car's speed) pulls v down to v_w at anchor_rate.
(a_c <= 0: the car is braking, so the accelerometer, whose bias would lift v
at a standstill, never raises the reference; the wheels do. With every
wheel at 0 below check_min the reference falls at max_decel: the car stands.)

Probe window (the anchor; docs/ASSUMPTIONS.md "Reference speed"): every wheel
slips for the whole stop, so the accelerometer's offset integrates. While
regulating, once the possible drift probe_drift x (time since the last
anchor) reaches probe_rel of v, `probe_channel` names the rear wheel:
controller.py releases its brake (dump) and holds its error at 0. When the
wheel has followed the car for probe_quiet (its reading within probe_margin
of its highest reading carried at a_c; with probe_settled, of its last reading
carried at a_c: a light wheel overshoots the car and rings), the anchor:

  v     = win                                             the wheel rolls at v
  b     = b + (p - win) / (N T) / 2^bias_shift            if |p - win| > probe_tol v
  p     = v                                               p: integral of a_c since the anchor

with N the periods since the last anchor, and a_c = a_raw / (1 + k g) - b.

Rolling window (before the stop): while the driver's brake is released and
every wheel is within roll_agree of the reference, all roll at the car's
speed, and over the window's N periods

  b     = sum(a_m) / N - (mean_w - mean_w(start)) / (N T)   from roll_min on

is the offset, a grade included (a car held at speed on a grade reads
g sin(grade)); a_m = a_raw / (1 + k g) before the offset. The window closes
on the brake, a fault or a wheel off the reference, and restarts after
roll_max.

Plausibility (a real ECU's checks), each latched until reset:
a wheel reading below (1 - implausible_slip) v for dead_periods while v is
above check_min and the ABS regulates (a dead sensor, one that dropped out;
without ABS a wheel may lock), if the reading fell into that band within
jump_memory of a step larger than max_step (no wheel slows so; a dead
edge-timed sensor's reading decays in a few periods), or whose surface
speed jumps by more than max_step in one period too often (leaky counter:
a noisy sensor) is dropped from v_w and named in `fault`; the node then
hands the ECU to FAILSAFE (plain braking). A wheel that slowed into the band
as a wheel does (no such step) and stays there is locked under regulation:
not its sensor but the modulator that does not answer (FAULT_WHEEL_LOCKED,
latched; FAILSAFE as well, and the wheel stays in v_w). An accelerometer whose raw output
has not changed for stuck_periods (its own noise moves it every sample) is
stuck: the prediction then uses the last deceleration estimate, held, and
raised by 0.05 m/s^2 per period while a wheel shows the car faster than the
reference (the fallback of docs/ASSUMPTIONS.md).

| quantity       | code             | format                                      |
|----------------|------------------|---------------------------------------------|
| w_i            | wheel_raw        | raw 0.01 rad/s (WHEEL_SPEEDS)               |
| a (sensor)     | accel_raw        | raw 0.001 m/s^2 (LONG_ACCEL), signed        |
| R w_i, v, v_w  | *_q16            | raw 0.01 m/s in Q16 (1 m/s = 100 x 2^16)    |
| v (estimate)   | v_ref_raw        | raw 0.01 m/s (what slip.py's (1) takes)     |
| a_hat          | accel_q8, accel_raw | raw 0.001 m/s^2 in Q8; rounded: accel_raw |
| deceleration   | decel_raw        | -accel_raw: > 0 while braking               |
| tyre force / M | force_decel_raw  | -(a_hat + b) rounded, >= 0: the specific force, raw 0.001 m/s^2 |
| fault          | fault            | ECU_DIAG.SensorFault code (FAULT_*)         |
| b (offset)     | bias_q8          | raw 0.001 m/s^2 in Q8                       |
| p, win, drift  | pure_q16, win_q16, drift_q16 | Q16 raw 0.01 m/s                |
| probed wheel   | probe_channel    | channel index, -1: no window                |
| sum(a_m)       | roll_sum         | raw 0.001 m/s^2, summed over the window     |
| mean_w(start)  | roll_start_q16   | Q16 raw 0.01 m/s                            |

Scaling and overflow: R w = w_raw x radius_q16 < 65536 x 2^15: 31 bits;
a_c T = a_c x accel_to_dv_q8 >> 8 with |a_c| < 2^15 and the factor ~8389:
< 2^29; the pitch product a_raw x pitch_comp_q15 < 2^30; the offset
(p - win) x 2^16 // (N accel_to_dv_q8): |p - win| < 2^28 (40 m/s), so the
product < 2^44 and the divisor < 2^30 (N saturates at 2^16). Python ints
hold them exactly; every speed is kept >= 0.
"""
from __future__ import annotations

from ecu.firmware.qformat import HALF_Q16, Q8_SHIFT, Q15_SHIFT, Q16_SHIFT

FAULT_NONE, FAULT_WHEEL_FRONT, FAULT_WHEEL_REAR, FAULT_WHEELS_BOTH, FAULT_ACCEL = 0, 1, 2, 3, 4
FAULT_WHEEL_LOCKED = 5  # a wheel stays locked while the ABS regulates it: not its sensor
Q8_FRAC = Q8_SHIFT  # fraction bits of accel_q8 and of the dv factor
RAISE_Q8 = 50 << Q8_FRAC  # stuck fallback: the held acceleration rises 0.05 m/s^2 per period
COUNT_MAX = 1 << 16  # the probe's period counters saturate here (328 s)


class RefSpeed:
    """The reference-speed estimator's state for `channels` wheels (rc: FixedRefSpeedCalibration)."""

    def __init__(self, rc, channels: int = 2) -> None:
        """init: every state slot, once."""
        self.rc = rc
        self.channels = channels
        self.vw_q16 = [0] * channels  # this period's surface speed per wheel
        self.prev_q16 = [0] * channels
        self.low_count = [0] * channels
        self.noisy_count = [0] * channels
        self.failed = [False] * channels
        self.locked = [False] * channels  # latched: locked under regulation
        self.in_band = [False] * channels  # the reading below (1 - implausible_slip) v
        self.jumped = [False] * channels  # ... and it got there by a step no wheel makes
        self.jump_recent = [0] * channels  # periods left of the memory of such a step
        self.probe_enabled = True  # False: a controller that cannot release a wheel (no window)
        self.reset()

    def reset(self) -> None:
        """reset: no estimate yet (the first valid wheel speeds start it), no fault."""
        for i in range(self.channels):
            self.vw_q16[i] = 0
            self.prev_q16[i] = 0
            self.low_count[i] = 0
            self.noisy_count[i] = 0
            self.failed[i] = False
            self.locked[i] = False
            self.in_band[i] = False
            self.jumped[i] = False
            self.jump_recent[i] = 0
        self.started = False
        self.valid = False  # ECU_REFSPEED.VehicleSpeedValid: the estimate is supported
        self.v_ref_q16 = 0
        self.v_ref_raw = 0
        self.accel_q8 = 0
        self.accel_raw = 0
        self.decel_raw = 0
        self.force_decel_raw = 0  # the tyres' deceleration: decel_raw less the grade's part
        self.last_accel = 0
        self.same_count = 0
        self.accel_stuck = False
        self.fault = FAULT_NONE
        self.bias_q8 = 0  # the learnt accelerometer offset (or grade), raw 0.001 m/s^2 in Q8
        self.pure_q16 = 0  # the accelerometer integral since the last anchor
        self.since = 0  # periods since the last anchor (or since regulation began)
        self.anchors = 0  # anchors in this regulation
        self.wait = 0  # periods since the last probe ended
        self.drift_q16 = 0  # the drift possible since the last anchor (probe_drift x time)
        self.probe_channel = -1  # the channel in its probe window (y_m 0), -1: none
        self.probe_count = 0
        self.probe_still = 0  # periods the probed wheel has followed the car
        # the probed wheel's highest (probe_settled: last) speed, carried by the accelerometer
        self.win_q16 = 0
        self.roll_count = 0  # periods in the rolling window (0: none open)
        self.roll_sum = 0  # the accelerometer's sum over it, raw 0.001 m/s^2 (pitch-corrected)
        self.roll_start_q16 = 0  # the wheels' mean surface speed at its start

    def _check_wheels(self, v: int, regulating: bool) -> None:
        """Plausibility of each wheel against the reference v (Q16) and its own last reading;
        the low-wheel check only while the ABS regulates (a wheel locks without it)."""
        rc = self.rc
        for i in range(self.channels):
            if self.failed[i]:
                continue
            vw = self.vw_q16[i]
            step = vw - self.prev_q16[i]
            self.prev_q16[i] = vw
            if step > rc.max_step_q16 or -step > rc.max_step_q16:  # not a physical wheel
                self.noisy_count[i] += rc.noisy_up
                if step < 0:
                    self.jump_recent[i] = rc.jump_memory_periods
            elif self.noisy_count[i] > 0:
                self.noisy_count[i] -= 1
            # R w < (1 - implausible_slip) v, in Q15: vw * 2^15 < v * keep_q15
            band = (vw << Q15_SHIFT) < v * rc.keep_q15
            if band and not self.in_band[i]:  # how the reading got there: a jump or a ramp
                self.jumped[i] = self.jump_recent[i] > 0
            if self.jump_recent[i] > 0:
                self.jump_recent[i] -= 1
            self.in_band[i] = band
            if regulating and v >= rc.check_min_q16 and band:
                self.low_count[i] += 1
            else:
                self.low_count[i] = 0
            if self.noisy_count[i] >= rc.noisy_limit:
                self.failed[i] = True
            elif self.low_count[i] >= rc.dead_periods:
                if self.jumped[i]:  # it fell as no wheel can: the sensor
                    self.failed[i] = True
                else:  # it slowed as a wheel does and stays locked under regulation
                    self.locked[i] = True

    def step(self, wheel_raw, accel_raw: int, wheel_valid: bool, accel_valid: bool,
             regulating: bool = True, released: bool = False) -> int:
        """One period: the estimate v_ref_raw (raw 0.01 m/s); accel_raw, decel_raw, fault updated.
        `regulating`: the ABS controls the wheels (the ECU was ACTIVE): the dead-wheel check runs.
        `released`: the driver's brake is released: the rolling window learns the offset."""
        rc = self.rc
        for i in range(self.channels):
            self.vw_q16[i] = wheel_raw[i] * rc.radius_q16  # R w, raw 0.01 m/s in Q16
        if not self.started:
            if not wheel_valid:
                return self.v_ref_raw
            self.started = True
            v0 = 0
            for i in range(self.channels):
                self.prev_q16[i] = self.vw_q16[i]
                if self.vw_q16[i] > v0:
                    v0 = self.vw_q16[i]
            self.v_ref_q16 = v0
            self.pure_q16 = v0
            self.last_accel = accel_raw
        v = self.v_ref_q16
        if wheel_valid:
            self._check_wheels(v, regulating)
        if accel_valid and not self.accel_stuck:
            if accel_raw == self.last_accel:
                self.same_count += 1
                if self.same_count >= rc.stuck_periods:
                    self.accel_stuck = True
            else:
                self.same_count = 0
            self.last_accel = accel_raw
        v_w = -1
        if wheel_valid:
            for i in range(self.channels):
                if not self.failed[i] and self.vw_q16[i] > v_w:
                    v_w = self.vw_q16[i]
        usable = accel_valid and not self.accel_stuck
        # a_m = a_raw / (1 + k_pitch g): Q0 x Q15 >> 15 -> raw 0.001 m/s^2 (before the offset)
        a_m = (accel_raw * rc.pitch_comp_q15) >> Q15_SHIFT
        if released and usable and wheel_valid and not self.wheels_failed():
            self._roll(a_m, v)
        else:
            self.roll_count = 0
        if usable:
            a_c = a_m - (self.bias_q8 >> Q8_FRAC)  # the offset (the grade's part included) off
            if a_c < -rc.max_decel_raw:
                a_c = -rc.max_decel_raw
            elif a_c > 0:  # braking: the accelerometer never raises the reference (its bias would)
                a_c = 0
            # a_hat += (a_c - a_hat) / 2^shift, in Q8
            self.accel_q8 += ((a_c << Q8_FRAC) - self.accel_q8) >> rc.accel_filter_shift
        else:  # the fallback: the last deceleration estimate, held
            a_c = self.accel_q8 >> Q8_FRAC
        # v_p = v + a_c T: raw 0.001 m/s^2 x (T 0.001/0.01 2^16 2^8) >> 8 -> Q16 raw 0.01 m/s
        dv = (a_c * rc.accel_to_dv_q8) >> Q8_FRAC
        v_pred = v + dv
        if v_w == 0 and v < rc.check_min_q16:  # every wheel stands (below dropout): so does the car
            v_pred = v - ((rc.max_decel_raw * rc.accel_to_dv_q8) >> Q8_FRAC)
        v_new = v_pred
        if v_w > v_pred:  # a wheel faster than the car cannot be: rise towards it, slew-limited
            rise = (v_pred if rc.rise_from_prediction else v) + rc.max_rise_q16
            v_new = v_w if v_w < rise else rise
            if v_new < v_pred:
                v_new = v_pred
            if not usable and self.accel_q8 < 0:  # fallback: the held deceleration was too hard
                self.accel_q8 += RAISE_Q8
                if self.accel_q8 > 0:
                    self.accel_q8 = 0
        if v_w >= 0 and v_w < v_new and self.accel_q8 > -rc.coast_q8:
            v_new -= rc.anchor_q16  # coasting: no brake force, the wheels roll at the car's speed
            if v_new < v_w:
                v_new = v_w
        if (regulating and usable and wheel_valid and self.probe_enabled
                and not self.wheels_failed()):
            v_new = self._probe(v_new, dv)
        else:  # not regulating (or no usable sensor, or a baseline): no probe; p follows v
            self.pure_q16 = v_new
            self.since = 0
            self.wait = rc.probe_gap_periods
            self.anchors = 0
            self.drift_q16 = 0
            self.probe_channel = -1
        if v_new < 0:
            v_new = 0
        self.v_ref_q16 = v_new
        self.v_ref_raw = (v_new + HALF_Q16) >> Q16_SHIFT  # round to raw 0.01 m/s
        # the qualifier: regulation (its probe windows anchor v) or a plausible wheel within the
        # band supports v; else (every wheel locked without ABS) v is the accelerometer's alone
        self.valid = wheel_valid and not self.wheels_failed() and (
            regulating or (v_w >= 0 and (v_w << Q15_SHIFT) >= v_new * rc.keep_q15))
        self.accel_raw = (self.accel_q8 + (1 << (Q8_FRAC - 1))) >> Q8_FRAC
        self.decel_raw = -self.accel_raw
        # the tyres' deceleration (the specific force): a_hat with the learnt offset added back,
        # a grade included; the friction the tyres use is this / g (peak_slip.py)
        f = -((self.accel_q8 + self.bias_q8 + (1 << (Q8_FRAC - 1))) >> Q8_FRAC)
        self.force_decel_raw = f if f > 0 else 0
        front, rear = self.failed[0], self.failed[self.channels - 1]
        if front and rear:
            self.fault = FAULT_WHEELS_BOTH
        elif front:
            self.fault = FAULT_WHEEL_FRONT
        elif rear:
            self.fault = FAULT_WHEEL_REAR
        elif self.locked[0] or self.locked[self.channels - 1]:
            self.fault = FAULT_WHEEL_LOCKED
        elif self.accel_stuck:
            self.fault = FAULT_ACCEL
        else:
            self.fault = FAULT_NONE
        return self.v_ref_raw

    def _roll(self, a_m: int, v: int) -> None:
        """The rolling window: with the brake released and every wheel within roll_agree of the
        reference v (Q16; a wheel below it still slips, as after a release during a stop, one
        above it still spins up faster than v may rise), all roll at the car's speed, so over
        the window's N periods

          b = sum(a_m) / N - (mean_w - mean_w(start)) / (N T)

        is the accelerometer's offset, the grade included (a_m: raw 0.001 m/s^2, pitch-
        corrected, before the offset). In Q8: (sum << 8) // N - (dmean x 2^16) // (N
        accel_to_dv_q8); |sum| < 2^15 x roll_max_periods (800) < 2^25, |dmean| < 2^28 (40 m/s):
        the products < 2^33 and < 2^44. The estimate replaces b from roll_min_periods on; a window ends after
        roll_max_periods (the next one opens, b kept)."""
        rc = self.rc
        if v < rc.check_min_q16:
            self.roll_count = 0
            return
        total = 0
        for i in range(self.channels):
            # |R w_i - v| x 2^15 <= v x roll_agree (Q15)
            d = self.vw_q16[i] - v
            if d < 0:
                d = -d
            if (d << Q15_SHIFT) > v * rc.roll_agree_q15:
                self.roll_count = 0
                return
            total += self.vw_q16[i]
        mean = total // self.channels
        if self.roll_count == 0:  # a window opens at this reading
            self.roll_count = 1
            self.roll_sum = 0
            self.roll_start_q16 = mean
            return
        self.roll_sum += a_m
        n = self.roll_count
        self.roll_count += 1
        if n >= rc.roll_min_periods:
            b = ((self.roll_sum << Q8_FRAC) // n
                 - ((mean - self.roll_start_q16) * rc.bias_num) // (n * rc.accel_to_dv_q8))
            if b > rc.bias_max_q8:
                b = rc.bias_max_q8
            elif b < -rc.bias_max_q8:
                b = -rc.bias_max_q8
            self.bias_q8 = b
        if n >= rc.roll_max_periods:
            self.roll_count = 0  # a new window from the next period

    def _probe(self, v: int, dv: int) -> int:
        """The probe window: due once the possible drift (probe_drift x the time since the last
        anchor) reaches probe_rel of v, the rear brake is released (controller.py) until its
        wheel follows the car; then the reference is set to it (the anchor) and the offset
        learnt from the drift since the last anchor. v, dv: this period's v and a_c T (Q16)."""
        rc = self.rc
        self.pure_q16 += dv
        if self.pure_q16 < 0:
            self.pure_q16 = 0
        if self.since < COUNT_MAX:  # saturating counters
            self.since += 1
            self.wait += 1
            self.drift_q16 += rc.probe_drift_q16
        rear = self.channels - 1
        if self.probe_channel < 0:
            # drift x 2^15 >= v x rel_q15: the possible drift is probe_rel of v
            due = (self.wait >= rc.probe_gap_periods
                   and (self.drift_q16 << Q15_SHIFT) >= v * rc.probe_rel_q15)
            # and only if the stop lasts probe_remaining longer (v >= T_rem |a_hat|, in Q16 x 2^4
            # against rem_q4 x Q8): a probe pays for itself over the rest of the stop
            if (due and v >= rc.probe_min_q16
                    and (v << 4) >= -self.accel_q8 * rc.probe_remaining_q4):
                self.probe_channel = rear
                self.probe_count = 0
                self.probe_still = 0
                self.win_q16 = self.vw_q16[rear]
            return v
        self.probe_count += 1
        # the highest reading (probe_settled: the last one), carried at the car's deceleration
        self.win_q16 += dv
        vw = self.vw_q16[rear]
        # the wheel follows the car (within the margin of the carried reading): it rolls free;
        # still running up, ringing, or still braked (falling away): not yet
        if vw > self.win_q16 + rc.probe_margin_q16 or vw < self.win_q16 - rc.probe_margin_q16:
            self.probe_still = 0
        else:
            self.probe_still += 1
        if vw > self.win_q16 or rc.probe_settled:
            self.win_q16 = vw
        if self.probe_count >= rc.probe_min_periods and self.probe_still >= rc.probe_quiet_periods:
            # the anchor: bias += (pure - win) x 2^16 // (N accel_to_dv_q8) >> bias_shift (Q8)
            err = self.pure_q16 - self.win_q16
            b = self.bias_q8
            # a drift beyond the anchor's own error (probe_tol of v, x 2^15) is the offset's
            tol = v * rc.probe_tol_q15
            if (err << Q15_SHIFT) > tol or (-err << Q15_SHIFT) > tol:
                b += (err * rc.bias_num) // (self.since * rc.accel_to_dv_q8) >> rc.bias_shift
            if b > rc.bias_max_q8:
                b = rc.bias_max_q8
            elif b < -rc.bias_max_q8:
                b = -rc.bias_max_q8
            self.bias_q8 = b
            v = self.win_q16
            self.pure_q16 = v
            self.since = 0
            self.drift_q16 = 0
            self.anchors += 1
        elif self.probe_count < rc.probe_max_periods:
            return v
        self.probe_channel = -1  # the window ends (with an anchor, or none: still rising)
        self.wait = 0
        return v

    def wheels_failed(self) -> bool:
        """True once a wheel-speed sensor has been found implausible, or a wheel has stayed
        locked under regulation (latched): the ABS cannot control with these wheels."""
        for i in range(self.channels):
            if self.failed[i] or self.locked[i]:
                return True
        return False
