"""The float64 reference ODAFNC: the blocks of the paper composed in one cyclic step.

Per channel (wheel) and period:
  slip (1) -> e_1 = y_m - y -> e_tilde_1 = e_1 - e_hat_1 (25)
  -> varphi(e_hat) (29) -> v (42) -> u = theta^T varphi + v (41)
  -> theta by (36)-(37) with the filtered basis phi (34)
  -> observer (24) -> duties from u and P_hat (valve map, hold or the paper's
  complementary one) -> P_hat by (11) with the valve dead times.

The mode manager hands back to plain braking (valves de-energised) below the
cut-off speed, without brake demand, and when an input is invalid. The
reference-speed estimator's probe window (ecu/floatref/refspeed.py, given as
`refspeed` at init) releases one wheel as in the firmware's controller.

The inputs and outputs (EcuInputs, EcuOutputs of ecu/contract.py) are the
firmware's in SI units; ecu/contract.py's FloatController quantises the outputs
once into the firmware's record. init / reset / step as the firmware's.
"""
from __future__ import annotations

import numpy as np

from ecu.floatref import mode as modes
from ecu.floatref.adaptation import adapt
from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.contract import EcuInputs, EcuOutputs
from ecu.floatref.control_law import control
from ecu.floatref.fuzzy_basis import BasisFilter, FuzzyBasis
from ecu.floatref.observer import Observer
from ecu.floatref.peak_slip import PeakSlip
from ecu.floatref.pressure_estimate import advance_delayed, split_delay
from ecu.floatref.robust import robust_term
from ecu.floatref.slip import error, slips
from ecu.floatref.valve_map import duties, hold_duties, rates




class FloatOdafnc:
    """The float64 ODAFNC for `cal.channels` wheels."""

    def __init__(self, cal: OdafncCalibration = DEFAULT_CALIBRATION, onboard: bool = False,
                 refspeed=None) -> None:
        """`onboard`: y_m from the onboard optimal-slip estimator (ecu/floatref/peak_slip.py)
        instead of the received reference slip. `refspeed`: the reference-speed estimator
        the node steps (ecu/floatref/refspeed.py), read for its probe window; None: no probe."""
        self.cal = cal
        self.peak = PeakSlip(cal) if onboard else None
        self.refspeed = refspeed
        self.basis = FuzzyBasis(cal.sets_per_input, cal.e1_span, cal.e2_span)
        # the nominal rule table of (21) and theta(0), from the calibration (the firmware's too)
        self.theta0 = cal.initial_theta()
        table = cal.nominal_table()
        self.m0 = cal.m0_factor * float(np.linalg.norm(table))
        self.table_dir = table / float(np.linalg.norm(table))  # t of the table-gain term
        self.odd_ratio = cal.effective_odd_ratio  # derived from theta0_scale unless set
        n = cal.channels
        self.observers = [Observer(cal.k_c, cal.k_o, cal.period) for _ in range(n)]
        self.filters = [BasisFilter(self.basis.rules, cal.b1, cal.period) for _ in range(n)]
        # valve dead times as (whole periods m, remainder r) per valve
        (self.m_b, self.r_b), (self.m_d, self.r_d) = (split_delay(d, cal.period)
                                                      for d in cal.valve_delays())
        self.reset()

    def reset(self) -> None:
        """reset: theta(0), pressures at the reservoir, observers and filters at 0, STANDBY."""
        cal = self.cal
        n = cal.channels
        for obs in self.observers:
            obs.e_hat = np.zeros(2)
        for filt in self.filters:
            filt.phi = np.zeros(self.basis.rules)
        self.theta = [self.theta0.copy() for _ in range(n)]
        self.p_hat = [cal.reservoir_pressure] * n
        # the last max(m) + 2 commands per channel, newest first (before t = 0: de-energised)
        self.history = [[(1.0, 0.0)] * (max(self.m_b, self.m_d) + 2) for _ in range(n)]
        self.mode = modes.STANDBY
        if self.peak is not None:
            self.peak.reset()

    def _enter_active(self, errors: list[float]) -> None:
        """Entering ACTIVE: observer at the measured error, filter in steady state.

        theta keeps what it has learned (theta(0) at the first entry)."""
        for ch, e1 in enumerate(errors):
            self.observers[ch].reset(e1)
            self.filters[ch].reset(self.basis(self.observers[ch].e_hat), self.cal.b1)

    def step(self, inp: EcuInputs) -> EcuOutputs:
        """One ECU cycle."""
        cal = self.cal
        n = cal.channels
        v = inp.vehicle_speed
        slip = slips(inp.wheel_speed, v, cal.wheel_radius)  # (1)
        braking = inp.brake_demand >= cal.min_brake_demand
        new_mode = modes.next_mode(self.mode, inp.inputs_valid, braking, v,
                                   cal.cutoff_speed, cal.cutoff_hysteresis)
        ref = inp.reference_slip
        if self.peak is not None:  # y_m from the onboard estimator (issue 12 item 4)
            active = new_mode == modes.ACTIVE
            self.peak.begin(inp.vehicle_decel, active)
            ref = tuple(self.peak.step(ch, inp.wheel_speed[ch], v, self.p_hat[ch], active)
                        for ch in range(n))
        # the reference-speed estimator's probe window: that wheel released, no error (refspeed.py)
        probe = self.refspeed.probe_channel if self.refspeed is not None else -1
        if probe >= 0:
            ref = tuple(slip[ch] if ch == probe else ref[ch] for ch in range(n))
        self.reference = ref
        errors = [error(ref[ch], slip[ch]) for ch in range(n)]  # e = y_m - y
        if new_mode == modes.ACTIVE and self.mode != modes.ACTIVE:
            self._enter_active(errors)
        self.mode = new_mode
        supply = cal.reservoir_pressure + inp.brake_demand * (
            cal.supply_pressure - cal.reservoir_pressure)
        d_b_all, d_d_all, u_all, e_t_all = [], [], [], []
        for ch in range(n):
            if self.mode == modes.ACTIVE:
                obs = self.observers[ch]
                e1 = errors[ch]
                e_tilde = obs.output_error(e1)  # (25)
                varphi = self.basis(obs.e_hat)  # (29)
                v_r = robust_term(e_tilde, cal.rho, cal.alpha)  # (42)
                u = control(self.theta[ch], varphi, v_r)  # (41)
                if cal.speed_scheduling:  # 1/g of (21) is proportional to v
                    u *= v / cal.g_nom_speed
                self.theta[ch] = adapt(self.theta[ch], e_tilde, self.filters[ch].phi,
                                       cal.gamma, self.m0, cal.period,
                                       self.odd_ratio, cal.table_ratio,
                                       self.table_dir)  # (36)-(37)
                self.filters[ch].update(varphi)  # (34)
                obs.update(e1)  # (24)
                r_b, r_d = rates(self.p_hat[ch], supply, cal.reservoir_pressure,
                                 cal.build_gain, cal.dump_gain)
                d_b, d_d = (hold_duties if cal.valve_hold else duties)(u, r_b, r_d)
                if ch == probe:  # the probe window: the brake released (dump)
                    d_b, d_d = 0.0, 1.0
            else:  # de-energised: build valve open, dump closed
                u, e_tilde, d_b, d_d = 0.0, 0.0, 1.0, 0.0
            hist = self.history[ch]
            hist.insert(0, (d_b, d_d))
            hist.pop()
            self.p_hat[ch] = advance_delayed(
                self.p_hat[ch], hist[self.m_b + 1][0], hist[self.m_d + 1][1], hist[self.m_b][0],
                hist[self.m_d][1], cal.period, supply, cal.reservoir_pressure, cal.build_gain,
                cal.dump_gain, self.r_b, self.r_d)
            d_b_all.append(d_b)
            d_d_all.append(d_d)
            u_all.append(u)
            e_t_all.append(e_tilde)
        return EcuOutputs(tuple(d_b_all), tuple(d_d_all), self.mode, slip, tuple(u_all),
                          tuple(float(np.linalg.norm(t)) for t in self.theta), tuple(e_t_all),
                          tuple(self.p_hat))
