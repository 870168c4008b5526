"""Integer constants of the firmware, derived once from the calibration tables.

`derive` (the ODAFNC), `derive_peak` (the onboard optimal-slip estimator) and
`derive_refspeed` (the reference-speed estimator) turn the SI tables of
ecu/calibration/ into the integers of the step modules. Each field of the
three records is declared with `derived(format, rows...)`: its integer format
and the table rows it comes from (`formats()`), what an A2L entry of the
integer needs beside its row. `derive` is cached per calibration, so the
settings' check (ecu/settings.py) and the ECU's construction share one
record. This module runs at init only and may use floats; the step modules
use only the integers it produces. Formats (see each step module's symbol table):

| quantity              | format                  | storage |
|-----------------------|-------------------------|---------|
| slip, y_m, e_1, e_hat_1, e_tilde_1 | Q15 (1.0 = 32768) | int32 |
| e_hat_2 (1/s)         | Q10 (1.0 1/s = 1024)    | int32   |
| varphi, psi = b1 phi  | Q15 unsigned            | int64 array |
| theta, u, v, rates    | Q8 bar/s (1 bar/s = 256)| int64   |
| pressure P_hat        | Q8 bar                  | int     |
| sqrt of a pressure    | Q12 sqrt(bar)           | int     |
| duties                | raw 0..255              | int     |
| valve dead times      | whole periods + 1/255 of the period (0..254) | int |
| speeds                | raw 0.01 rad/s, 0.01 m/s| int     |
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np

from dbc import scaling
from ecu.calibration.odafnc import BAR, DEFAULT_CALIBRATION, SPEED_FLOOR, OdafncCalibration
from ecu.calibration.peak_slip import DEFAULT_PEAK_SLIP, PeakSlipCalibration
from ecu.calibration.peak_slip import GRAVITY as PEAK_GRAVITY  # 9.80665, the refspeed's is 9.81
from ecu.calibration.refspeed import DEFAULT_REFSPEED, GRAVITY, RefSpeedCalibration
from ecu.firmware.adaptation import TABLE_CLAMP  # the table term's clamp (one_period_move_q8)
from ecu.firmware.fuzzy_basis import EXP_LUT_ENTRIES  # the step's table size
from ecu.firmware.qformat import (BRAKE_DEMAND_SHIFT, DUTY_FULL, Q8, Q10, Q12_SHIFT, Q15, Q16,
                                  Q24_SHIFT, SCHED_SHIFT)
from ecu.floatref.observer import discretise  # the exact discretisation the integers round

E2_Q = Q10  # e_hat_2 scale
THETA_Q = Q8  # bar/s scale of theta, u, v and rates
P_Q = Q8  # bar scale of pressures
OBS_SHIFT = Q24_SHIFT  # observer coefficients in Q24
Z_FRAC_BITS = 13  # z = |x - c| / sigma in Q13
CLAMP_SIGMAS = 64  # inputs clamped to 64 sigma beyond the outer centres (bounds z^2)
SQRT_BITS = Q12_SHIFT  # square roots of pressures in Q12 sqrt(bar)
FORMAT = "format"  # the key of a derived field's metadata: (integer format, source rows)


def derived(fmt: str, *rows: str):
    """A field of a derived record: its integer format (physical value = integer x the format's
    LSB) and the table rows it is derived from (ecu/calibration/), read by `formats`."""
    return field(metadata={FORMAT: (fmt, rows)})


def formats(record) -> dict[str, tuple[str, tuple[str, ...]]]:
    """name -> (integer format, source rows) of every field of a derived record (class or
    instance): what an A2L characteristic of the integer needs beside its table row."""
    return {f.name: f.metadata[FORMAT] for f in fields(record)}


@dataclass(frozen=True)
class FixedCalibration:
    """Every integer constant of the firmware step; derived by `derive()`."""

    channels: int = derived("count", "odafnc.channels")
    sets: int = derived("count", "odafnc.sets_per_input")
    rules: int = derived("count", "odafnc.sets_per_input")
    radius_q16: int = derived("Q16 m", "odafnc.wheel_radius")  # R * 2^16
    speed_floor_raw: int = derived("raw 0.01 m/s")  # the floor of (1)'s denominator (SPEED_FLOOR)
    # observer (24): x[k+1] = A x[k] + B e1[k], coefficients in Q24 with unit rescaling
    obs_a: tuple[tuple[int, int], tuple[int, int]] = derived(
        "Q24, rows Q15 / Q10", "odafnc.omega_c", "odafnc.omega_o", "odafnc.period")
    obs_b: tuple[int, int] = derived("Q24, Q15 / Q10 per Q15", "odafnc.omega_c", "odafnc.omega_o",
                                     "odafnc.period")
    e1_limit: int = derived("Q15")  # |e_1|, |e_hat_1| <= 2.0
    e2_limit: int = derived("Q10 1/s")  # |e_hat_2| <= 2048 1/s
    # fuzzy basis (28)-(29)
    centres_1: np.ndarray = derived("int64 Q15", "odafnc.sets_per_input", "odafnc.e1_span")
    centres_2: np.ndarray = derived("int64 Q10 1/s", "odafnc.sets_per_input", "odafnc.e2_span")
    # z_q13 = |x - c| * inv_sigma >> 16
    inv_sigma_1: int = derived("Q16 of Q13 per Q15", "odafnc.sets_per_input", "odafnc.e1_span")
    inv_sigma_2: int = derived("Q16 of Q13 per Q10", "odafnc.sets_per_input", "odafnc.e2_span")
    clamp_1: tuple[int, int] = derived("Q15", "odafnc.sets_per_input", "odafnc.e1_span")
    clamp_2: tuple[int, int] = derived("Q10 1/s", "odafnc.sets_per_input", "odafnc.e2_span")
    # the same as Python ints, for the step's loops
    centres_1_t: tuple = derived("Q15", "odafnc.sets_per_input", "odafnc.e1_span")
    centres_2_t: tuple = derived("Q10 1/s", "odafnc.sets_per_input", "odafnc.e2_span")
    exp_lut_t: tuple = derived("Q15")  # exp(-r) in Q15, r = k/64, k = 0 .. 1025 (the last two 0)
    # filtered basis (34): psi = b1 phi, psi[k+1] = (a psi + (1 - a) varphi), a in Q15
    filt_a_q15: int = derived("Q15", "odafnc.b1", "odafnc.period")
    # adaptation (36)-(37): d theta = (e_tilde * gain * psi) >> adapt_shift
    adapt_gain: int = derived("Q8 bar/s per Q30, x 2^(adapt_shift - 30)", "odafnc.gamma",
                              "odafnc.b1", "odafnc.period")
    adapt_shift: int = derived("bits", "odafnc.gamma", "odafnc.b1", "odafnc.period",
                               "odafnc.odd_ratio")
    # the extension's odd-part term, same scale as adapt_gain (0 = paper)
    odd_gain: int = derived("as adapt_gain", "odafnc.gamma", "odafnc.b1", "odafnc.period",
                            "odafnc.odd_ratio", "odafnc.odd_ratio_zero_knowledge",
                            "odafnc.theta0_scale")
    # the extension's table-gain term, same scale as adapt_gain (0 = off)
    table_gain: int = derived("as adapt_gain", "odafnc.gamma", "odafnc.b1", "odafnc.period",
                              "odafnc.table_ratio")
    # unit vector of the nominal rule table
    table_q15: np.ndarray = derived("int64 Q15", "odafnc.omega_c", "odafnc.sets_per_input",
                                    "odafnc.e1_span", "odafnc.e2_span", "odafnc.g_nom_speed",
                                    "odafnc.wheel_radius", "odafnc.brake_gain",
                                    "odafnc.wheel_inertia")
    m0: int = derived("Q8 bar/s", "odafnc.m0_factor", "odafnc.omega_c", "odafnc.sets_per_input",
                      "odafnc.e1_span", "odafnc.e2_span", "odafnc.g_nom_speed",
                      "odafnc.wheel_radius", "odafnc.brake_gain", "odafnc.wheel_inertia")
    theta0: np.ndarray = derived("int64 Q8 bar/s", "odafnc.theta0_scale", "odafnc.omega_c",
                                 "odafnc.sets_per_input", "odafnc.e1_span", "odafnc.e2_span",
                                 "odafnc.g_nom_speed", "odafnc.wheel_radius",
                                 "odafnc.brake_gain", "odafnc.wheel_inertia")
    # robust term (42): v = sat((e_tilde * rho_over_alpha) >> 16, +-rho)
    rho: int = derived("Q8 bar/s", "odafnc.rho")
    rho_over_alpha: int = derived("Q16 of Q8 bar/s per Q15", "odafnc.rho", "odafnc.alpha")
    # control (41) and the speed scheduling
    speed_scheduling: bool = derived("bool", "odafnc.speed_scheduling")
    # u * v_raw * sched_gain >> SCHED_SHIFT = u * v / g_nom_speed
    sched_gain: int = derived("2^SCHED_SHIFT per raw 0.01 m/s", "odafnc.g_nom_speed")
    u_limit: int = derived("Q8 bar/s")
    # pressure model and valve map
    supply_q8: int = derived("Q8 bar", "odafnc.supply_pressure")
    reservoir_q8: int = derived("Q8 bar", "odafnc.reservoir_pressure")
    k_build_q8: int = derived("Q8 bar^0.5/s", "odafnc.build_gain")  # rate_q8 = sqrt_q12 * k >> 12
    k_dump_q8: int = derived("Q8 bar^0.5/s", "odafnc.dump_gain")
    # per duty LSB: decrease of sqrt_q12 = duty * this >> 16
    half_kt_build: int = derived("Q16 of Q12 sqrt(bar) per duty LSB", "odafnc.build_gain",
                                 "odafnc.period")
    half_kt_dump: int = derived("Q16 of Q12 sqrt(bar) per duty LSB", "odafnc.dump_gain",
                                "odafnc.period")
    # hold map (True) or the paper's complementary map
    valve_hold: bool = derived("bool", "odafnc.valve_hold")
    # valve dead time, round(delay / T * 255) duty units (1/255 of T, 19.6 us at 5 ms),
    # as whole periods and the remainder 0..254
    build_delay_periods: int = derived("periods", "odafnc.build_valve_delay", "odafnc.period")
    build_delay_duty: int = derived("1/255 period", "odafnc.build_valve_delay", "odafnc.period")
    dump_delay_periods: int = derived("periods", "odafnc.dump_valve_delay", "odafnc.period")
    dump_delay_duty: int = derived("1/255 period", "odafnc.dump_valve_delay", "odafnc.period")
    # mode manager
    cutoff_raw: int = derived("raw 0.01 m/s", "odafnc.cutoff_speed")
    rearm_raw: int = derived("raw 0.01 m/s", "odafnc.cutoff_speed", "odafnc.cutoff_hysteresis")
    min_demand_raw: int = derived("2^-BRAKE_DEMAND_SHIFT of full demand", "odafnc.min_brake_demand")


def _q(x: float, scale: float) -> int:
    return int(round(x * scale))


def _read_only(a: np.ndarray) -> np.ndarray:
    """`a`, no longer writable: a derived table is shared by every user of its calibration."""
    a.setflags(write=False)
    return a


@lru_cache(maxsize=16)
def derive(cal: OdafncCalibration = DEFAULT_CALIBRATION) -> FixedCalibration:
    """The integer constants for a float calibration (init time, floats allowed).

    Computed once per calibration: the settings' validation (ecu/settings.py) and
    the ECU's construction get the same record (its arrays are read-only)."""
    ad, bd = discretise(cal.k_c, cal.k_o, cal.period)
    scale = (Q15, E2_Q)
    obs_a = tuple(tuple(_q(ad[i, j] * scale[i] / scale[j], 1 << OBS_SHIFT) for j in (0, 1))
                  for i in (0, 1))
    obs_b = tuple(_q(bd[i] * scale[i] / Q15, 1 << OBS_SHIFT) for i in (0, 1))
    c1, c2 = cal.centres()
    s1, s2 = c1[1] - c1[0], c2[1] - c2[0]
    r = np.arange(EXP_LUT_ENTRIES + 2) / 64.0
    lut = np.round(np.exp(-r) * Q15).astype(np.int64)
    lut[-2:] = 0
    table_f = cal.nominal_table()  # Pa/s, the float twin's table
    theta0 = np.round(cal.theta0_scale * table_f / BAR * THETA_Q).astype(np.int64)
    m0 = _q(cal.m0_factor * float(np.linalg.norm(table_f)) / BAR, THETA_Q)  # from the table
    # d theta [bar/s] = period * gamma/b1 * e_tilde * psi  (phi = psi / b1)
    gain_q8 = cal.period * cal.gamma / BAR / cal.b1 * THETA_Q  # per unit e_tilde * psi
    # per unit e_tilde * (psi - psi_rev); r_odd derived from theta0_scale unless set
    odd_q8 = gain_q8 * cal.effective_odd_ratio / 2.0
    table_q8 = gain_q8 * cal.table_ratio  # per unit e_tilde * (t^T psi) t
    top = max(gain_q8, odd_q8)  # the table term is a Python int scalar: no bound needed
    adapt_shift = 30 + 10
    while top * 2 ** (adapt_shift - 30) >= 2**30 and adapt_shift > 30:
        adapt_shift -= 1
    if top >= 2**30:  # the overflow analysis of firmware/adaptation.py
        raise ValueError("gamma x max(1, odd_ratio/2) too large for the firmware's "
                         f"adaptation scaling (T gamma/b1 x that = {top / THETA_Q:.3g} "
                         "bar/s, limit 2^22)")
    period = cal.period
    delay_b, delay_d = cal.valve_delays()  # s, checked to [0, 0.1]
    k_b_bar = cal.build_gain / math.sqrt(BAR)
    k_d_bar = cal.dump_gain / math.sqrt(BAR)
    return FixedCalibration(
        channels=cal.channels,
        sets=cal.sets_per_input,
        rules=cal.rules,
        radius_q16=_q(cal.wheel_radius, Q16),
        speed_floor_raw=max(1, _q(SPEED_FLOOR, 1 / scaling.VEHICLE_SPEED_LSB)),
        obs_a=obs_a,
        obs_b=obs_b,
        e1_limit=2 * Q15,
        e2_limit=2048 * E2_Q,
        centres_1=_read_only(np.round(c1 * Q15).astype(np.int64)),
        centres_2=_read_only(np.round(c2 * E2_Q).astype(np.int64)),
        inv_sigma_1=_q((1 << Z_FRAC_BITS) / (s1 * Q15), Q16),
        inv_sigma_2=_q((1 << Z_FRAC_BITS) / (s2 * E2_Q), Q16),
        clamp_1=(_q(c1[0] - CLAMP_SIGMAS * s1, Q15), _q(c1[-1] + CLAMP_SIGMAS * s1, Q15)),
        clamp_2=(_q(c2[0] - CLAMP_SIGMAS * s2, E2_Q), _q(c2[-1] + CLAMP_SIGMAS * s2, E2_Q)),
        centres_1_t=tuple(int(c) for c in np.round(c1 * Q15)),
        centres_2_t=tuple(int(c) for c in np.round(c2 * E2_Q)),
        exp_lut_t=tuple(int(v) for v in lut),
        filt_a_q15=_q(math.exp(-cal.b1 * period), Q15),
        adapt_gain=_q(gain_q8, 2 ** (adapt_shift - 30)),
        adapt_shift=adapt_shift,
        odd_gain=_q(odd_q8, 2 ** (adapt_shift - 30)),
        table_gain=_q(table_q8, 2 ** (adapt_shift - 30)),
        table_q15=_read_only(np.round(table_f / float(np.linalg.norm(table_f)) * Q15)
                             .astype(np.int64)),
        m0=m0,
        theta0=_read_only(theta0),
        rho=_q(cal.rho / BAR, THETA_Q),
        rho_over_alpha=_q(cal.rho / BAR * THETA_Q / (cal.alpha * Q15), Q16),
        speed_scheduling=cal.speed_scheduling,
        sched_gain=_q(scaling.VEHICLE_SPEED_LSB / cal.g_nom_speed, 1 << SCHED_SHIFT),
        u_limit=Q15 * THETA_Q,  # +-32768 bar/s
        supply_q8=_q(cal.supply_pressure / BAR, P_Q),
        reservoir_q8=_q(cal.reservoir_pressure / BAR, P_Q),
        k_build_q8=_q(k_b_bar, Q8),
        k_dump_q8=_q(k_d_bar, Q8),
        half_kt_build=_q(0.5 * k_b_bar * period / DUTY_FULL * (1 << SQRT_BITS), Q16),
        half_kt_dump=_q(0.5 * k_d_bar * period / DUTY_FULL * (1 << SQRT_BITS), Q16),
        valve_hold=bool(cal.valve_hold),
        build_delay_periods=_q(delay_b / period, DUTY_FULL) // DUTY_FULL,
        build_delay_duty=_q(delay_b / period, DUTY_FULL) % DUTY_FULL,
        dump_delay_periods=_q(delay_d / period, DUTY_FULL) // DUTY_FULL,
        dump_delay_duty=_q(delay_d / period, DUTY_FULL) % DUTY_FULL,
        cutoff_raw=_q(cal.cutoff_speed, 1 / scaling.VEHICLE_SPEED_LSB),
        rearm_raw=_q(cal.cutoff_speed + cal.cutoff_hysteresis, 1 / scaling.VEHICLE_SPEED_LSB),
        min_demand_raw=max(1, _q(cal.min_brake_demand, 1 << BRAKE_DEMAND_SHIFT)),
    )


@dataclass(frozen=True)
class PeakCalibration:
    """Integer constants of the onboard optimal-slip estimator (ecu/firmware/peak_slip.py),
    derived by `derive_peak` from its table (ecu/calibration/peak_slip.py) and the ODAFNC's."""

    channels: int = derived("count", "odafnc.channels")
    radius_q16: int = derived("Q16 m", "odafnc.wheel_radius")  # R * 2^16, for slip (1)
    speed_floor_raw: int = derived("raw 0.01 m/s")
    # P_low, the pads bear above it (the plant's release pressure)
    reservoir_q8: int = derived("Q8 bar", "odafnc.reservoir_pressure")
    kb_q8: int = derived("Q8 N m/bar", "odafnc.brake_gain")  # K_b in N m/bar, Q8
    # I x 0.01 / T: N m per raw 0.01 rad/s change in one cycle, Q8
    inertia_q8: int = derived("Q8 N m per raw 0.01 rad/s per period", "odafnc.wheel_inertia",
                              "odafnc.period")
    inv_r_q16: int = derived("Q16 1/m", "odafnc.wheel_radius")  # 2^16 / R
    dither_half: int = derived("periods", "peak_slip.dither_half")  # cycles
    lag: int = derived("periods", "peak_slip.lag")  # cycles
    # cycles of each half period left out of its block
    skip: int = derived("periods", "peak_slip.skip")
    dither_q15: int = derived("Q15", "peak_slip.dither")
    smooth_q15: int = derived("Q15", "peak_slip.smooth_rate", "odafnc.period")  # 1 - exp(-2 beta T)
    # forgetting per block
    lam_q15: int = derived("Q15", "peak_slip.forget_s", "peak_slip.dither_half", "odafnc.period")
    gate_q15: int = derived("Q15", "peak_slip.gate")
    d_floor_q15: int = derived("Q15", "peak_slip.d_floor")
    g_max_q15: int = derived("Q15", "peak_slip.g_max")
    # K_b's uncertainty: N is shrunk by this x |N of the torque term|
    gain_tol_q15: int = derived("Q15", "peak_slip.gain_tol")
    # I's: and by this x |N of the inertia term|
    inertia_tol_q15: int = derived("Q15", "peak_slip.inertia_tol")
    # ... while mu_veh's slow mean is below this
    tol_mu_q15: int = derived("Q15", "peak_slip.tol_mu")
    # KAPPA T H
    step_q15: int = derived("Q15", "peak_slip.kappa", "peak_slip.dither_half", "odafnc.period")
    s_min_q15: int = derived("Q15", "peak_slip.s_min")
    s_max_q15: int = derived("Q15", "peak_slip.s_max")
    s_start_q15: int = derived("Q15", "peak_slip.s_start")
    settle: int = derived("periods", "peak_slip.settle")  # cycles
    # cycles: the first seed this early on low grip
    early: int = derived("periods", "peak_slip.early_settle")
    early_mu_q15: int = derived("Q15", "peak_slip.early_mu")  # mu_veh below this: low grip
    jump_q15: int = derived("Q15", "peak_slip.jump_ratio")
    mu_floor_q15: int = derived("Q15", "peak_slip.mu_floor")
    mu_alpha_q15: int = derived("Q15", "peak_slip.mu_slow_s", "odafnc.period")
    # 0.001 / g x 2^31: mu_q15 = decel_raw (0.001 m/s^2) x it >> 16
    inv_g_milli_q31: int = derived("Q31 per raw 0.001 m/s^2")
    prior_mu_q15: tuple = derived("Q15", "peak_slip.prior")
    prior_s_q15: tuple = derived("Q15", "peak_slip.prior")
    # cycles of the force's running mean (a power of 2)
    box: int = derived("periods", "peak_slip.box_shift")
    box_shift: int = derived("bits", "peak_slip.box_shift")  # log2(box)


def one_period_move_q8(fc: FixedCalibration) -> float:
    """An upper bound of ||theta_new - theta|| (Q8 bar/s) over one period of (36)-(37),
    from the norms (ecu/firmware/adaptation.py): |e_tilde| <= 2 (Q15 units), ||psi|| <=
    1 + h / (2 (1 - a)) / 2^15 (a normalised, filtered basis, >= 0), ||psi - psi_rev|| <=
    sqrt(2) ||psi||, the table term at most its clamp, rounding and the projection's
    floor 2 sqrt(h) (init time: floats)."""
    h = fc.rules
    a = fc.filt_a_q15 / Q15
    psi_norm = 1.0 + h / (2.0 * (1.0 - a)) / Q15
    unit = 2.0 ** (fc.adapt_shift - 30)  # the integer gains' scale: Q8 per unit e_tilde psi
    gain, odd, table = fc.adapt_gain / unit, fc.odd_gain / unit, fc.table_gain / unit
    table_move = min(2.0 * psi_norm * table, TABLE_CLAMP / Q15)  # |a| <= clamp, ||t|| = 1
    return 2.0 * psi_norm * (gain + math.sqrt(2.0) * odd) + table_move + 2.0 * math.sqrt(h)


def derive_peak(cal: OdafncCalibration = DEFAULT_CALIBRATION,
                pc: PeakSlipCalibration = DEFAULT_PEAK_SLIP) -> PeakCalibration:
    """The estimator's integers for the ECU's calibration and its own (init time, floats)."""
    t = cal.period
    return PeakCalibration(
        channels=cal.channels,
        radius_q16=_q(cal.wheel_radius, Q16),
        speed_floor_raw=max(1, _q(SPEED_FLOOR, 1 / scaling.VEHICLE_SPEED_LSB)),
        reservoir_q8=_q(cal.reservoir_pressure / BAR, P_Q),
        kb_q8=_q(cal.brake_gain * BAR, Q8),
        inertia_q8=_q(cal.wheel_inertia * scaling.WHEEL_SPEED_LSB / t, Q8),
        inv_r_q16=_q(1.0 / cal.wheel_radius, Q16),
        dither_half=pc.dither_half,
        lag=pc.lag,
        skip=pc.skip,
        dither_q15=_q(pc.dither, Q15),
        smooth_q15=_q(1.0 - math.exp(-pc.smooth_rate * t), Q15),
        lam_q15=_q(math.exp(-t * pc.dither_half / pc.forget_s), Q15),
        gate_q15=_q(pc.gate, Q15),
        d_floor_q15=_q(pc.d_floor, Q15),
        g_max_q15=_q(pc.g_max, Q15),
        gain_tol_q15=_q(pc.gain_tol, Q15),
        inertia_tol_q15=_q(pc.inertia_tol, Q15),
        tol_mu_q15=_q(pc.tol_mu, Q15),
        step_q15=_q(pc.kappa * t * pc.dither_half, Q15),
        s_min_q15=_q(pc.s_min, Q15),
        s_max_q15=_q(pc.s_max, Q15),
        s_start_q15=_q(pc.s_start, Q15),
        settle=pc.settle,
        early=pc.early_settle,
        early_mu_q15=_q(pc.early_mu, Q15),
        jump_q15=_q(pc.jump_ratio, Q15),
        mu_floor_q15=_q(pc.mu_floor, Q15),
        mu_alpha_q15=_q(1.0 - math.exp(-t / pc.mu_slow_s), Q15),
        inv_g_milli_q31=_q(scaling.ACCEL_LSB / PEAK_GRAVITY, 1 << 31),
        prior_mu_q15=tuple(_q(m, Q15) for m, _ in pc.prior),
        prior_s_q15=tuple(_q(s, Q15) for _, s in pc.prior),
        box=pc.box,
        box_shift=pc.box_shift,
    )


@dataclass(frozen=True)
class FixedRefSpeedCalibration:
    """The integers of ecu/firmware/refspeed.py (formats in that module's table)."""

    # R * 2^16: wheel raw (0.01 rad/s) x this = surface speed, raw 0.01 m/s in Q16
    radius_q16: int = derived("Q16 raw 0.01 m/s per raw 0.01 rad/s", "refspeed.wheel_radius")
    # 1 / (1 + pitch_gradient g) in Q15
    pitch_comp_q15: int = derived("Q15", "refspeed.pitch_gradient")
    # accel raw (0.001 m/s^2) -> speed change per period, Q16 raw 0.01 m/s, x 2^8
    accel_to_dv_q8: int = derived("Q8 of Q16 raw 0.01 m/s per raw 0.001 m/s^2", "refspeed.period")
    max_decel_raw: int = derived("raw 0.001 m/s^2", "refspeed.max_decel")  # accel raw
    # per period, Q16 raw 0.01 m/s
    max_rise_q16: int = derived("Q16 raw 0.01 m/s per period", "refspeed.max_rise",
                                "refspeed.period")
    accel_filter_shift: int = derived("bits", "refspeed.accel_filter_shift")
    # coast_decel, raw 0.001 m/s^2 in Q8
    coast_q8: int = derived("Q8 raw 0.001 m/s^2", "refspeed.coast_decel")
    # per period, Q16 raw 0.01 m/s
    anchor_q16: int = derived("Q16 raw 0.01 m/s per period", "refspeed.anchor_rate",
                              "refspeed.period")
    check_min_q16: int = derived("Q16 raw 0.01 m/s", "refspeed.check_min_speed")
    keep_q15: int = derived("Q15", "refspeed.implausible_slip")  # 1 - implausible_slip in Q15
    dead_periods: int = derived("periods", "refspeed.dead_time", "refspeed.period")
    max_step_q16: int = derived("Q16 raw 0.01 m/s", "refspeed.max_wheel_step")
    jump_memory_periods: int = derived("periods", "refspeed.jump_memory", "refspeed.period")
    noisy_up: int = derived("count", "refspeed.noisy_up")
    noisy_limit: int = derived("count", "refspeed.noisy_limit")
    stuck_periods: int = derived("periods", "refspeed.stuck_time", "refspeed.period")
    # probe_drift x T, Q16 raw 0.01 m/s
    probe_drift_q16: int = derived("Q16 raw 0.01 m/s per period", "refspeed.probe_drift",
                                   "refspeed.period")
    probe_rel_q15: int = derived("Q15", "refspeed.probe_rel")
    probe_gap_periods: int = derived("periods", "refspeed.probe_gap", "refspeed.period")
    probe_min_q16: int = derived("Q16 raw 0.01 m/s", "refspeed.probe_min_speed")
    # v_q16 x 2^4 >= -accel_q8 x this: v >= probe_remaining |a_hat|
    probe_remaining_q4: int = derived("Q4 of Q16 raw 0.01 m/s per Q8 raw 0.001 m/s^2",
                                      "refspeed.probe_remaining")
    probe_min_periods: int = derived("periods", "refspeed.probe_min_len", "refspeed.period")
    probe_quiet_periods: int = derived("periods", "refspeed.probe_quiet", "refspeed.period")
    probe_margin_q16: int = derived("Q16 raw 0.01 m/s", "refspeed.probe_margin")
    probe_max_periods: int = derived("periods", "refspeed.probe_max_len", "refspeed.period")
    rise_from_prediction: bool = derived("bool", "refspeed.rise_from_prediction")
    probe_settled: bool = derived("bool", "refspeed.probe_settled")
    # the offset from a drift: bias_q8 = drift_q16 x bias_num // (N accel_to_dv_q8)
    bias_num: int = derived("Q16")
    probe_tol_q15: int = derived("Q15", "refspeed.probe_tol")
    bias_shift: int = derived("bits", "refspeed.bias_shift")
    bias_max_q8: int = derived("Q8 raw 0.001 m/s^2", "refspeed.bias_max")
    roll_min_periods: int = derived("periods", "refspeed.roll_min", "refspeed.period")
    roll_max_periods: int = derived("periods", "refspeed.roll_max", "refspeed.period")
    roll_agree_q15: int = derived("Q15", "refspeed.roll_agree")  # roll_agree in Q15


def derive_refspeed(rc: RefSpeedCalibration = DEFAULT_REFSPEED) -> FixedRefSpeedCalibration:
    """The reference-speed estimator's integers for its float calibration (init time)."""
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
        rise_from_prediction=bool(rc.rise_from_prediction),
        probe_settled=bool(rc.probe_settled),
        bias_num=Q8 * Q8,
        probe_tol_q15=round(rc.probe_tol * Q15),
        bias_shift=rc.bias_shift,
        bias_max_q8=round(rc.bias_max / lsb_a * Q8),
        roll_min_periods=round(rc.roll_min / rc.period),
        roll_max_periods=round(rc.roll_max / rc.period),
        roll_agree_q15=round(rc.roll_agree * Q15),
    )
