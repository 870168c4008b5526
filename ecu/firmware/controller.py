"""The firmware ODAFNC: the blocks composed in one cyclic step (init / reset / step).

Inputs are raw integers as the frames carry them (dbc/abs.dbc) plus the
tick; outputs are raw duties per channel and diagnostics, written into
buffers allocated at init. The step allocates no arrays: every ndarray is
created in __init__ with dtype int64 and the step works in place with
`out=`; scalars are Python ints. Per channel and period:

  slip (1) -> e_1 -> e_tilde_1 (25) -> varphi (28)-(29) -> v (42)
  -> u (41), scheduled by v -> theta (36)-(37) with psi (34) -> e_hat (24)
  -> build and dump duties (valve map: hold or complementary, error feedback)
  -> P_hat (11) with the valve dead times (the last commands kept per channel)

| paper     | code            | format |
|-----------|-----------------|--------|
| lambda    | out.slip_q15    | Q15    |
| u         | out.u_q8        | Q8 bar/s |
| ||theta|| | out.theta_norm_q8 | Q8 bar/s |
| e_tilde_1 | out.observer_error_q15 | Q15 |
| P_hat     | out.p_hat_q8    | Q8 bar |
| d_b, d_d  | out.duty_build, out.duty_dump | raw 0..255 |

`out` is an EcuOutput (ecu/firmware/output.py), the record the node encodes.

The vehicle speed v of (1) is the reference-speed estimate (refspeed.py,
issue 12): `self.refspeed` (given the estimator's integers `rc`) is stepped
by the node just before `step`, which then takes its v_ref_raw as speed_raw;
inside `step` its state (v_ref_q16, v_ref_raw, accel_raw, decel_raw, fault)
is this period's. Its probe window (refspeed.py) is the one hook here: while
`refspeed.probe_channel` names a wheel, that wheel's y_m is its own slip
(e_1 = 0, so theta and the observer hold) and its valves dump (build 0, dump
full), so that the wheel runs up to the car's speed.
"""
from __future__ import annotations

import numpy as np

from ecu.firmware import mode as modes
from ecu.firmware.adaptation import adapt_rows
from ecu.firmware.control_law import control_acc_q8, dot_rows, schedule_q8
from ecu.firmware.fuzzy_basis import (BasisBatch, BasisWork, basis, basis_rows, filter_update,
                                      filter_weights, set_inputs)
from ecu.firmware.observer import output_error, update
from ecu.firmware.operands import operand
from ecu.firmware.output import EcuOutput
from ecu.firmware.peak_slip import PeakSlip
from ecu.firmware.pressure_estimate import advance_q8
from ecu.firmware.refspeed import RefSpeed
from ecu.firmware.qformat import BRAKE_DEMAND_SHIFT, DUTY_FULL, SCHED_SHIFT
from ecu.firmware.robust import robust_term
from ecu.firmware.satmath import isqrt_nonneg
from ecu.firmware.slip import error_q15, slip_q15
from ecu.firmware.valve_map import duties_hold, duty_build, rates_q8


class FixedOdafnc:
    """The fixed-point ODAFNC for fc.channels wheels and fc.rules rules."""

    def __init__(self, fc, rc=None, peak=None) -> None:
        """init: every buffer, once. `rc`: the reference-speed estimator's integers
        (ecu/firmware/calibration_q.py derive_refspeed); None: no estimator (speed_raw given).
        `peak` (a calibration_q.PeakCalibration): y_m from the onboard optimal-slip
        estimator (peak_slip.py) instead of the received reference."""
        self.fc = fc
        self.refspeed = RefSpeed(rc, fc.channels) if rc is not None else None
        self.peak = PeakSlip(peak) if peak is not None else None
        n, h = fc.channels, fc.rules
        self.theta = np.zeros((n, h), dtype=np.int64)
        self.psi = np.zeros((n, h), dtype=np.int64)
        self.theta_rows = [self.theta[i] for i in range(n)]  # views, made once
        self.psi_rows = [self.psi[i] for i in range(n)]
        self.psi_rev_rows = [self.psi[i, ::-1] for i in range(n)]  # mirror rules, for (36)
        self.rate = np.zeros(h, dtype=np.int64)
        self.tmp = np.zeros(h, dtype=np.int64)
        self.work = BasisWork(fc.sets)
        self.e_hat = [[0, 0] for _ in range(n)]
        self.err = [0] * n
        self.p_hat = [0] * n
        # the last max(delay periods) + 2 commands per channel, newest first (valve dead times)
        depth = max(fc.build_delay_periods, fc.dump_delay_periods) + 2
        self.hist_build = [[DUTY_FULL] * depth for _ in range(n)]
        self.hist_dump = [[0] * depth for _ in range(n)]
        self.out = EcuOutput(n)
        # both channels in one set of numpy calls: (n, h) buffers and their views, made once
        self.batch = BasisBatch(fc, n)  # (29) by table lookup
        self.rate2 = np.zeros((n, h), dtype=np.int64)
        self.tmp2 = np.zeros((n, h), dtype=np.int64)
        self.e_gain = np.zeros((n, 1, 1), dtype=np.int64)  # e_tilde * gain per channel (36)
        self.e_odd = [0] * n  # e_tilde * odd_gain per channel
        self.e_table = [0] * n  # e_tilde * table_gain per channel (the table-gain term)
        self.table = (fc.table_q15.reshape(-1, 1), fc.table_q15.reshape(1, 1, -1),
                      np.zeros((n, 1, 1), dtype=np.int64))
        self.acc = np.zeros((n, 1, 1), dtype=np.int64)  # theta^T varphi per channel (41)
        # ||theta||^2 per channel (37), kept by adapt_rows from step to step: whatever
        # writes theta outside adapt_rows must set it too (reset does)
        self.norm2 = np.zeros((n, 1, 1), dtype=np.int64)
        self.dots = np.zeros((n, 1, 1), dtype=np.int64)  # the projection's dot products
        self.theta3 = self.theta.reshape(n, 1, h)
        self.adapt_views = (self.theta3, self.theta.reshape(n, h, 1), self.psi.reshape(n, 1, h),
                            self.rate2.reshape(n, 1, h), self.rate2.reshape(n, h, 1), self.dots,
                            [self.rate2[i] for i in range(n)],
                            self.theta_rows, [self.tmp2[i] for i in range(n)], self.psi_rows,
                            self.tmp2.reshape(n, 1, h), np.zeros((n, 1, 1), dtype=np.int64),
                            operand(1 << (fc.adapt_shift - 1)), operand(fc.adapt_shift))
        self.filter_weights = filter_weights(fc.filt_a_q15)  # (34)
        self.e_tilde = [0] * n
        self.e1 = [0] * n
        self.reset()

    def reset(self) -> None:
        """reset: theta(0), pressures at the reservoir, STANDBY."""
        fc = self.fc
        for ch in range(fc.channels):
            self.theta_rows[ch][:] = fc.theta0
            self.psi_rows[ch][:] = 0
            self.e_hat[ch][0] = 0
            self.e_hat[ch][1] = 0
            self.err[ch] = 0
            self.p_hat[ch] = fc.reservoir_q8
            hb, hd = self.hist_build[ch], self.hist_dump[ch]
            for j in range(len(hb)):  # before t = 0: de-energised
                hb[j] = DUTY_FULL
                hd[j] = 0
        np.matmul(self.theta3, self.adapt_views[1], out=self.norm2)  # ||theta||^2, as (36) keeps it
        norm0 = isqrt_nonneg(int(np.dot(fc.theta0, fc.theta0)))
        for ch in range(fc.channels):
            self.out.theta_norm_q8[ch] = norm0
            self.out.p_hat_q8[ch] = fc.reservoir_q8
        self.mode = modes.STANDBY
        self.reason = 0
        if self.refspeed is not None:
            self.refspeed.reset()
        if self.peak is not None:
            self.peak.reset()

    def _enter_active(self, ch: int, e1: int) -> None:
        """Observer at the measured error, psi at its steady state varphi; theta kept."""
        self.e_hat[ch][0] = e1
        self.e_hat[ch][1] = 0
        varphi = basis(e1, 0, self.fc, self.work)
        self.psi_rows[ch][:] = varphi

    def step(self, tick: int, wheel_raw, speed_raw: int, ref_raw, demand_raw: int,
             valid_mask: int) -> EcuOutput:
        """step: one ECU cycle on raw inputs; returns the (reused) outputs.

        The vector blocks (29), (41), (36)-(37), (34) run for every channel at once on the
        (n, h) arrays; the scalar blocks (1), (25), (42), (24), the valve map and (11) per
        channel in Python ints, in the order of the table in the module docstring."""
        fc = self.fc
        out = self.out
        new_mode = modes.next_mode(self.mode, valid_mask, demand_raw, speed_raw,
                                   fc.min_demand_raw, fc.cutoff_raw, fc.rearm_raw)
        entering = new_mode == modes.ACTIVE and self.mode != modes.ACTIVE
        if new_mode == modes.FAILSAFE:
            if self.mode != modes.FAILSAFE:
                self.reason = modes.fault_reason(valid_mask)
        else:
            self.reason = 0
        self.mode = new_mode
        active = new_mode == modes.ACTIVE
        supply = fc.reservoir_q8 + ((demand_raw * (fc.supply_q8 - fc.reservoir_q8))
                                    >> BRAKE_DEMAND_SHIFT)
        n = fc.channels
        e1s, e_tildes, e_hats = self.e1, self.e_tilde, self.e_hat
        lim1 = fc.e1_limit
        peak = self.peak
        if peak is not None:  # onboard y_m (issue 12 item 4): ref_raw is not read
            # the tyres' deceleration (the friction they use x g): the reference-speed
            # estimator's, with its learnt offset (a grade) added back (none without it)
            peak.begin(self.refspeed.force_decel_raw if self.refspeed is not None else 0, active)
        # the reference-speed estimator's probe window: that wheel's y_m is 0 (refspeed.py)
        probe = self.refspeed.probe_channel if self.refspeed is not None else -1
        for ch in range(n):
            lam = slip_q15(wheel_raw[ch], speed_raw, fc.radius_q16, fc.speed_floor_raw)  # (1)
            out.slip_q15[ch] = lam
            ref = ref_raw[ch] if peak is None else peak.step(
                ch, wheel_raw[ch], speed_raw, self.p_hat[ch], active)
            if ch == probe:  # no error while the wheel is released: theta and e_hat hold
                ref = lam
            e1 = error_q15(ref, lam, lim1)
            e1s[ch] = e1
            if active:
                if entering:
                    self._enter_active(ch, e1)
                e_hat = e_hats[ch]
                e_tildes[ch] = output_error(e1, e_hat[0], lim1)  # (25)
                set_inputs(self.batch, ch, e_hat[0], e_hat[1])
        if active:
            varphi = basis_rows(self.batch)  # (29), (n, h)
            dot_rows(self.theta3, self.batch.varphi_cols, self.acc)  # theta^T varphi (41)
            u_list = out.u_q8
            for ch in range(n):
                v_r = robust_term(e_tildes[ch], fc.rho, fc.rho_over_alpha)  # (42)
                u = control_acc_q8(self.acc.item(ch), v_r, fc.u_limit)  # (41)
                if fc.speed_scheduling:
                    u = schedule_q8(u, speed_raw, fc.sched_gain, SCHED_SHIFT, fc.u_limit)
                u_list[ch] = u
                self.e_gain[ch, 0, 0] = e_tildes[ch] * fc.adapt_gain
                self.e_odd[ch] = e_tildes[ch] * fc.odd_gain
                self.e_table[ch] = e_tildes[ch] * fc.table_gain
            adapt_rows(self.theta, self.e_gain, fc.adapt_shift, fc.m0, self.rate2, self.norm2,
                       self.adapt_views, self.psi_rev_rows, self.e_odd if fc.odd_gain else None,
                       out.theta_norm_q8, self.table,
                       self.e_table if fc.table_gain else None)  # (36)-(37)
            filter_update(self.psi, varphi, self.filter_weights, self.tmp2)  # (34)
        mb, md = fc.build_delay_periods, fc.dump_delay_periods
        for ch in range(n):
            if active:
                update(e_hats[ch], e1s[ch], fc.obs_a, fc.obs_b, lim1, fc.e2_limit)  # (24)
                u = out.u_q8[ch]
                r_b, r_d = rates_q8(self.p_hat[ch], supply, fc.reservoir_q8, fc.k_build_q8,
                                    fc.k_dump_q8)
                if fc.valve_hold:
                    d_b, d_d = duties_hold(u, r_b, r_d, self.err, ch)
                else:
                    d_b = duty_build(u, r_b, r_d, self.err, ch)
                    d_d = DUTY_FULL - d_b
                if ch == probe:  # the probe window: the brake released (dump), refspeed.py
                    d_b, d_d = 0, DUTY_FULL
                e_tilde = e_tildes[ch]
            else:  # de-energised: build valve open, dump closed (plain braking)
                out.u_q8[ch] = 0
                e_tilde, d_b, d_d = 0, DUTY_FULL, 0
                self.err[ch] = 0
            hb, hd = self.hist_build[ch], self.hist_dump[ch]
            for j in range(len(hb) - 1, 0, -1):  # shift in place: no allocation
                hb[j] = hb[j - 1]
                hd[j] = hd[j - 1]
            hb[0] = d_b
            hd[0] = d_d
            p = advance_q8(self.p_hat[ch], hb[mb + 1], hd[md + 1], hb[mb], hd[md],
                           supply, fc.reservoir_q8, fc.half_kt_build,
                           fc.half_kt_dump, fc.build_delay_duty, fc.dump_delay_duty)  # (11)
            self.p_hat[ch] = p
            out.duty_build[ch] = d_b
            out.duty_dump[ch] = d_d
            out.observer_error_q15[ch] = e_tilde
            out.p_hat_q8[ch] = p
        out.mode = self.mode
        out.fault_reason = self.reason
        out.tick = tick
        return out
