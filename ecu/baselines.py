"""Baseline controllers to compare the ODAFNC against (float, same interface).

no-abs:    valves de-energised: build open, dump closed; the wheels lock.
bang-bang: on the slip error as in MATLAB's sldemo_absbrake: build while the
           slip is below the reference, dump while above; the same cut-off
           speed as the ODAFNC.
threshold: a production-style rule-based ABS after the Bosch control cycle
           (wheel-deceleration thresholds -a, +a, +A and a slip threshold
           lambda_1 switching build, hold and dump; a stepped re-build), with
           the same mode manager and cut-off as the ODAFNC.
"""
from __future__ import annotations

from ecu.floatref import mode as modes
from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.calibration.threshold import DEFAULT_THRESHOLD, ThresholdCalibration
from ecu.contract import EcuInputs, EcuOutputs
from ecu.floatref.slip import slips


class NoAbs:
    """Plain braking: full supply pressure through the open build valve."""

    def __init__(self, cal: OdafncCalibration = DEFAULT_CALIBRATION) -> None:
        self.cal = cal

    def step(self, inp: EcuInputs) -> EcuOutputs:
        n = self.cal.channels
        slip = slips(inp.wheel_speed, inp.vehicle_speed, self.cal.wheel_radius)  # (1)
        zeros = (0.0,) * n
        return EcuOutputs((1.0,) * n, zeros, modes.STANDBY, slip, zeros, zeros, zeros, zeros)


class BangBang:
    """Build below the reference slip, dump above it."""

    def __init__(self, cal: OdafncCalibration = DEFAULT_CALIBRATION) -> None:
        self.cal = cal
        self.mode = modes.STANDBY

    def step(self, inp: EcuInputs) -> EcuOutputs:
        cal = self.cal
        n = cal.channels
        v = inp.vehicle_speed
        slip = slips(inp.wheel_speed, v, cal.wheel_radius)  # (1)
        self.mode = modes.next_mode(self.mode, inp.inputs_valid,
                                    inp.brake_demand >= cal.min_brake_demand, v,
                                    cal.cutoff_speed, cal.cutoff_hysteresis)
        if self.mode == modes.ACTIVE:
            d_b = tuple(1.0 if slip[ch] < inp.reference_slip[ch] else 0.0 for ch in range(n))
        else:
            d_b = (1.0,) * n
        zeros = (0.0,) * n
        return EcuOutputs(d_b, tuple(1.0 - d for d in d_b), self.mode, slip, zeros, zeros,
                          zeros, zeros)


# --- threshold: the production-style rule-based ABS -------------------------------------

#: Phases of the threshold controller, per wheel (numbers follow the Bosch control cycle
#: on a high-friction road, Bosch Automotive Handbook, "Antilock braking system": phase 8,
#: the dump at -a in the second and later cycles, reuses DUMP).
BUILD_INITIAL = 1  # phase 1: first application, build valve open (full build)
HOLD_INITIAL = 2  # phase 2: -a crossed in the first cycle: hold until lambda_1 (or back to 1)
DUMP = 3  # phases 3 and 8: dump while the deceleration is beyond -a
HOLD_RECOVER = 4  # phase 4: hold of a set length after the dump; +a expected in it
BUILD_ACCEL = 5  # phase 5: the wheel accelerates beyond +A: full build
HOLD_ACCEL = 6  # phases 4/6: hold while the acceleration is beyond +a
STEP_BUILD = 7  # phase 7: stepped (pulsed) re-build until -a is crossed again
DUMP_PULSED = 9  # low-friction cycle: +a not reached after the hold: dump in pulses
PHASE_NAMES = {BUILD_INITIAL: "build (initial)", HOLD_INITIAL: "hold (initial)", DUMP: "dump",
               HOLD_RECOVER: "hold (recover)", BUILD_ACCEL: "build (+A)", HOLD_ACCEL: "hold (+a)",
               STEP_BUILD: "stepped build", DUMP_PULSED: "pulsed dump"}


class ThresholdAbs:
    """Rule-based ABS after the Bosch control cycle: build / hold / dump per wheel.

    State (per wheel): the phase, the wheel speed of the last period (for the
    deceleration estimate a_w = R (omega_k - omega_{k-1}) / T), and a timer in
    ECU periods since the phase began; no clock. Valve states: build (1, 0),
    hold (0, 0), dump (0, 1), pulsed build (d, 0) and pulsed dump (0, d)."""

    def __init__(self, cal: OdafncCalibration = DEFAULT_CALIBRATION,
                 thr: ThresholdCalibration = DEFAULT_THRESHOLD) -> None:
        self.cal = cal
        self.thr = thr
        n = cal.channels
        self.mode = modes.STANDBY
        self.phase = [BUILD_INITIAL] * n
        self.timer = [0] * n  # periods since the phase began
        self.omega_prev: list[float | None] = [None] * n
        self.cycles = [0] * n  # entries into DUMP (pressure cycles), diagnostics
        self.accel = [0.0] * n  # the last a_w, m/s^2 (diagnostics)

    def reset(self) -> None:
        """Entering ACTIVE: every wheel starts a first cycle (phase 1); the speed history stays."""
        n = self.cal.channels
        self.phase = [BUILD_INITIAL] * n
        self.timer = [0] * n

    def _next_phase(self, phase: int, timer: int, a_w: float, slip: float) -> int:
        """The phase for this period from the last one, a_w (m/s^2) and the slip."""
        t = self.thr
        if phase == BUILD_INITIAL:
            return HOLD_INITIAL if a_w < t.minus_a else BUILD_INITIAL
        if phase == HOLD_INITIAL:  # first cycle: no dump before lambda_1
            if slip > t.lambda_1:
                return DUMP
            return BUILD_INITIAL if a_w >= t.minus_a else HOLD_INITIAL
        if phase == DUMP:
            return HOLD_RECOVER if a_w >= t.minus_a else DUMP
        if phase in (HOLD_RECOVER, DUMP_PULSED):
            if a_w > t.plus_A:
                return BUILD_ACCEL
            if a_w > t.plus_a:
                return HOLD_ACCEL
            if a_w < t.minus_a:
                return DUMP
            if phase == DUMP_PULSED:  # the slip back under lambda_1: the wheel has recovered
                return STEP_BUILD if slip <= t.lambda_1 else DUMP_PULSED
            if timer + 1 >= t.hold_recover_periods:
                return DUMP_PULSED if slip > t.lambda_1 else STEP_BUILD
            return HOLD_RECOVER
        if phase == BUILD_ACCEL:
            return BUILD_ACCEL if a_w > t.plus_A else HOLD_ACCEL
        if phase == HOLD_ACCEL:
            if a_w > t.plus_A:
                return BUILD_ACCEL
            return HOLD_ACCEL if a_w > t.plus_a else STEP_BUILD
        # STEP_BUILD: phase 8 is the dump at -a (no lambda_1 needed); lambda_1 as a backstop
        return DUMP if (a_w < t.minus_a or slip > t.lambda_1) else STEP_BUILD

    def _duties(self, phase: int, timer: int) -> tuple[float, float]:
        """(d_b, d_d) of a phase: build, hold, dump or a pulse of the pulsed phases."""
        t = self.thr
        if phase in (BUILD_INITIAL, BUILD_ACCEL):
            return 1.0, 0.0
        if phase == DUMP:
            return 0.0, 1.0
        if phase == STEP_BUILD:
            return (t.rebuild_duty if timer % t.rebuild_interval == 0 else 0.0), 0.0
        if phase == DUMP_PULSED:
            return 0.0, (t.dump_pulse_duty if timer % t.dump_pulse_interval == 0 else 0.0)
        return 0.0, 0.0  # HOLD_INITIAL, HOLD_RECOVER, HOLD_ACCEL

    def step(self, inp: EcuInputs) -> EcuOutputs:
        """One ECU cycle: mode, then per wheel a_w, the phase and its valve state."""
        cal = self.cal
        n = cal.channels
        v = inp.vehicle_speed
        slip = slips(inp.wheel_speed, v, cal.wheel_radius)  # (1)
        new_mode = modes.next_mode(self.mode, inp.inputs_valid,
                                   inp.brake_demand >= cal.min_brake_demand, v,
                                   cal.cutoff_speed, cal.cutoff_hysteresis)
        if new_mode == modes.ACTIVE and self.mode != modes.ACTIVE:
            self.reset()
        self.mode = new_mode
        d_b, d_d = [1.0] * n, [0.0] * n  # de-energised outside ACTIVE
        for ch in range(n):
            w = inp.wheel_speed[ch]
            prev = self.omega_prev[ch]
            # wheel circumferential acceleration from two samples one period apart
            a_w = 0.0 if prev is None else cal.wheel_radius * (w - prev) / cal.period
            self.omega_prev[ch] = w
            self.accel[ch] = a_w
            if self.mode != modes.ACTIVE:
                continue
            phase = self._next_phase(self.phase[ch], self.timer[ch], a_w, slip[ch])
            if phase != self.phase[ch]:
                if phase == DUMP:
                    self.cycles[ch] += 1
                self.phase[ch], self.timer[ch] = phase, 0
            else:
                self.timer[ch] += 1
            d_b[ch], d_d[ch] = self._duties(phase, self.timer[ch])
        zeros = (0.0,) * n
        return EcuOutputs(tuple(d_b), tuple(d_d), self.mode, slip, zeros, zeros, zeros, zeros)
