"""Vehicle reference speed from the wheel speeds and the accelerometer, float reference (SI).

The same estimator as ecu/firmware/refspeed.py (its docstring has the
equations and the published practice it follows: EP 0 348 072's
slew-rate-limited fastest-wheel reference, carried by the accelerometer
while the wheels slip, re-anchored by the probe window that also learns the
accelerometer's offset, and the rolling window that learns it before the
stop), in float64 without quantisation; the firmware is
tested against it (tests/test_refspeed.py).

| quantity   | code        | unit          |
|------------|-------------|---------------|
| R w_i      | vw          | m/s           |
| a (sensor) | accel       | m/s^2         |
| v          | v_ref       | m/s           |
| a_hat      | accel_hat   | m/s^2         |
| fault      | fault       | ECU_DIAG.SensorFault code |
| b (offset) | bias        | m/s^2         |
| probed wheel | probe_channel | channel, -1: none |
"""
from __future__ import annotations

from ecu.calibration.refspeed import DEFAULT_REFSPEED, GRAVITY, RefSpeedCalibration

FAULT_NONE, FAULT_WHEEL_FRONT, FAULT_WHEEL_REAR, FAULT_WHEELS_BOTH, FAULT_ACCEL = 0, 1, 2, 3, 4
FAULT_WHEEL_LOCKED = 5  # a wheel stays locked while the ABS regulates it: not its sensor
RAISE = 0.05  # m/s^2 per period: the stuck fallback's held acceleration rises this much
COUNT_MAX = 1 << 16  # the probe's period counters saturate here, as in the firmware


class FloatRefSpeed:
    """The float64 reference-speed estimator for `channels` wheels."""

    def __init__(self, rc: RefSpeedCalibration = DEFAULT_REFSPEED, channels: int = 2) -> None:
        self.rc = rc
        self.channels = channels
        self.probe_enabled = True  # False: a controller that cannot release a wheel (no window)
        self.reset()

    def reset(self) -> None:
        """No estimate yet, no fault."""
        n = self.channels
        self.prev = [0.0] * n
        self.low_count = [0] * n
        self.noisy_count = [0] * n
        self.failed = [False] * n
        self.locked = [False] * n  # latched: locked under regulation (no answer to the valves)
        self.in_band = [False] * n  # the reading below (1 - implausible_slip) v
        self.jumped = [False] * n  # ... and it got there by a step no wheel makes
        self.jump_recent = [0] * n  # periods left of the memory of such a step
        self.started = False
        self.valid = False  # ECU_REFSPEED.VehicleSpeedValid: the estimate is supported
        self.v_ref = 0.0
        self.accel_hat = 0.0
        self.force_decel = 0.0  # m/s^2, the tyres' deceleration: -a_hat less the grade's part
        self.last_accel = None
        self.same_count = 0
        self.accel_stuck = False
        self.fault = FAULT_NONE
        self.bias = 0.0  # m/s^2, the learnt accelerometer offset (or grade)
        self.pure = 0.0  # m/s, the accelerometer integral since the last anchor
        self.since = 0  # periods since the last anchor (or since regulation began)
        self.anchors = 0
        self.wait = 0  # periods since the last probe ended
        self.drift = 0.0  # m/s, the drift possible since the last anchor
        self.probe_channel = -1  # the channel in its probe window, -1: none
        self.probe_count = 0
        self.probe_still = 0
        # m/s, the probed wheel's highest (probe_settled: last) speed, carried by the accelerometer
        self.win = 0.0
        self.roll_count = 0  # periods in the rolling window (0: none open)
        self.roll_sum = 0.0  # m/s^2, the accelerometer's sum over it (pitch-corrected, no offset)
        self.roll_start = 0.0  # m/s, the wheels' mean speed at its start

    def step(self, wheel_speed, accel: float, wheel_valid: bool, accel_valid: bool,
             accel_raw: int | None = None, regulating: bool = True,
             released: bool = False) -> float:
        """One period: wheel speeds (rad/s), the accelerometer (m/s^2) -> v_ref (m/s).

        `accel_raw` (the LONG_ACCEL integer, when there is one) is what the stuck check
        compares; without it the float value is. `regulating`: the ABS controls the wheels
        (the dead-wheel check runs only then). `released`: the driver's brake is released
        (the rolling window learns the offset then)."""
        rc = self.rc
        vw = [rc.wheel_radius * w for w in wheel_speed]
        if not self.started:
            if not wheel_valid:
                return self.v_ref
            self.started = True
            self.prev = list(vw)
            self.v_ref = max(vw)
            self.pure = self.v_ref
            self.last_accel = accel if accel_raw is None else accel_raw
        v = self.v_ref
        if wheel_valid:
            for i in range(self.channels):
                if self.failed[i]:
                    continue
                step = vw[i] - self.prev[i]
                self.prev[i] = vw[i]
                if abs(step) > rc.max_wheel_step:
                    self.noisy_count[i] += rc.noisy_up
                    if step < 0.0:
                        self.jump_recent[i] = round(rc.jump_memory / rc.period)
                elif self.noisy_count[i] > 0:
                    self.noisy_count[i] -= 1
                band = vw[i] < (1.0 - rc.implausible_slip) * v
                if band and not self.in_band[i]:  # how the reading got there: a jump or a ramp
                    self.jumped[i] = self.jump_recent[i] > 0
                if self.jump_recent[i] > 0:
                    self.jump_recent[i] -= 1
                self.in_band[i] = band
                if regulating and v >= rc.check_min_speed and band:
                    self.low_count[i] += 1
                else:
                    self.low_count[i] = 0
                if self.noisy_count[i] >= rc.noisy_limit:
                    self.failed[i] = True
                elif self.low_count[i] >= round(rc.dead_time / rc.period):
                    if self.jumped[i]:  # it fell as no wheel can: the sensor
                        self.failed[i] = True
                    else:  # it slowed as a wheel does and stays locked under regulation
                        self.locked[i] = True
        sample = accel if accel_raw is None else accel_raw
        if accel_valid and not self.accel_stuck:
            if sample == self.last_accel:
                self.same_count += 1
                if self.same_count >= round(rc.stuck_time / rc.period):
                    self.accel_stuck = True
            else:
                self.same_count = 0
            self.last_accel = sample
        wheels = [vw[i] for i in range(self.channels) if wheel_valid and not self.failed[i]]
        v_w = max(wheels) if wheels else -1.0
        usable = accel_valid and not self.accel_stuck
        a_m = accel / (1.0 + rc.pitch_gradient * GRAVITY)  # pitch-compensated, before the offset
        if released and usable and wheel_valid and not self.wheels_failed():
            self._roll(a_m, wheels, v)
        else:
            self.roll_count = 0
        if usable:
            a_c = a_m - self.bias  # the offset off
            a_c = min(max(a_c, -rc.max_decel), 0.0)  # never raises the reference
            self.accel_hat += (a_c - self.accel_hat) / 2**rc.accel_filter_shift
        else:  # the fallback: the last deceleration estimate, held
            a_c = self.accel_hat
        dv = a_c * rc.period
        v_pred = v + dv
        if v_w == 0.0 and v < rc.check_min_speed:  # every wheel stands: so does the car
            v_pred = v - rc.max_decel * rc.period
        v_new = v_pred
        if v_w > v_pred:  # never below a wheel; rise towards it slew-limited
            base = v_pred if rc.rise_from_prediction else v
            v_new = max(v_pred, min(v_w, base + rc.max_rise * rc.period))
            if not usable and self.accel_hat < 0.0:  # fallback: the held deceleration too hard
                self.accel_hat = min(0.0, self.accel_hat + RAISE)
        if wheels and v_w < v_new and self.accel_hat > -rc.coast_decel:
            v_new = max(v_w, v_new - rc.anchor_rate * rc.period)  # coasting: wheels roll at v
        if (regulating and usable and wheel_valid and self.probe_enabled
                and not self.wheels_failed()):
            v_new = self._probe(v_new, dv, vw)
        else:  # not regulating (or no usable sensor, or a baseline): no probe; p follows v
            self.pure = v_new
            self.since = 0
            self.wait = round(rc.probe_gap / rc.period)
            self.anchors = 0
            self.drift = 0.0
            self.probe_channel = -1
        self.v_ref = max(v_new, 0.0)
        # the qualifier (the firmware's): regulation or a plausible wheel within the band
        self.valid = wheel_valid and not self.wheels_failed() and (
            regulating or (bool(wheels) and v_w >= (1.0 - rc.implausible_slip) * self.v_ref))
        # the tyres' deceleration (the specific force): a_hat with the learnt offset added back
        self.force_decel = max(0.0, -(self.accel_hat + self.bias))
        front, rear = self.failed[0], self.failed[-1]
        self.fault = (FAULT_WHEELS_BOTH if front and rear else FAULT_WHEEL_FRONT if front
                      else FAULT_WHEEL_REAR if rear else FAULT_WHEEL_LOCKED if any(self.locked)
                      else FAULT_ACCEL if self.accel_stuck else FAULT_NONE)
        return self.v_ref

    def _roll(self, a_m: float, wheels: list, v: float) -> None:
        """The rolling window (ecu/firmware/refspeed.py `_roll`): with the brake released and
        every wheel within roll_agree of the reference v, the offset is the accelerometer's
        mean less the wheels' speed change over the window."""
        rc = self.rc
        if v < rc.check_min_speed or any(abs(w - v) > rc.roll_agree * v for w in wheels):
            self.roll_count = 0
            return
        mean = sum(wheels) / len(wheels)
        if self.roll_count == 0:  # a window opens at this reading
            self.roll_count = 1
            self.roll_sum = 0.0
            self.roll_start = mean
            return
        self.roll_sum += a_m
        n = self.roll_count
        self.roll_count += 1
        if n >= round(rc.roll_min / rc.period):
            b = self.roll_sum / n - (mean - self.roll_start) / (n * rc.period)
            self.bias = min(max(b, -rc.bias_max), rc.bias_max)
        if n >= round(rc.roll_max / rc.period):
            self.roll_count = 0  # a new window from the next period

    def _probe(self, v: float, dv: float, vw: list) -> float:
        """The probe window (ecu/firmware/refspeed.py `_probe`): the rear wheel released until
        it has run up, then the reference set to it and the offset learnt from the drift."""
        rc = self.rc
        self.pure = max(self.pure + dv, 0.0)
        if self.since < COUNT_MAX:  # the firmware's saturating counters
            self.since += 1
            self.wait += 1
            self.drift += rc.probe_drift * rc.period
        rear = self.channels - 1
        if self.probe_channel < 0:
            due = (self.wait >= round(rc.probe_gap / rc.period)
                   and self.drift >= rc.probe_rel * v)
            if (due and v >= rc.probe_min_speed
                    and v >= -self.accel_hat * rc.probe_remaining):
                self.probe_channel = rear
                self.probe_count = 0
                self.probe_still = 0
                self.win = vw[rear]
            return v
        self.probe_count += 1
        self.win += dv
        self.probe_still = (0 if abs(vw[rear] - self.win) > rc.probe_margin
                            else self.probe_still + 1)
        self.win = vw[rear] if rc.probe_settled else max(self.win, vw[rear])
        if (self.probe_count >= round(rc.probe_min_len / rc.period)
                and self.probe_still >= round(rc.probe_quiet / rc.period)):
            err = self.pure - self.win
            b = self.bias
            if abs(err) > rc.probe_tol * v:  # beyond the anchor's own error: the offset's
                b += err / (self.since * rc.period) / 2**rc.bias_shift
            self.bias = min(max(b, -rc.bias_max), rc.bias_max)
            v = self.win
            self.pure = v
            self.since = 0
            self.drift = 0.0
            self.anchors += 1
        elif self.probe_count < round(rc.probe_max_len / rc.period):
            return v
        self.probe_channel = -1
        self.wait = 0
        return v

    def wheels_failed(self) -> bool:
        """True once a wheel-speed sensor has been found implausible, or a wheel has stayed
        locked under regulation (latched): the ABS cannot control with these wheels."""
        return any(self.failed) or any(self.locked)
