"""Firmware blocks (ecu/firmware/) against the float64 reference (ecu/floatref/), block by block.

In the manner of the CMSIS-DSP tests: each block gets the SAME inputs in both
implementations (the input is drawn or built in the firmware's format, and its
dequantised value is what the float block sees), over many inputs (numpy RNG
with a fixed seed, plus boundary values). The error is measured in LSB of the
firmware's output format, and the SNR = 10 log10(sum ref^2 / sum (ref - fixed)^2)
in dB; every check asserts a max-LSB bound and an SNR floor, chosen from the
measurement below plus a modest margin. Print the measured values with
`pytest tests/test_firmware_blocks.py -s`.

Measured (DEFAULT_CALIBRATION, the seeds in this file):

| block                                         | out format | max LSB | SNR dB | bound LSB / dB |
|-----------------------------------------------|------------|---------|--------|----------------|
| slip (1), realistic + full range + edges      | Q15        | 0.99    | 94.8   | 1.5 / 92       |
| exp(-r) LUT, every r in [0, 17) on a 2^-14 grid | Q15      | 1.58    | 84.8   | 2 / 82         |
| normalised membership n(x), input 1 (e_hat_1) | Q15        | 2.70    | 84.6   | 3.5 / 82       |
| normalised membership n(x), input 2 (e_hat_2) | Q15        | 2.08    | 85.8   | 3.5 / 82       |
| basis (29), outer centres + 1.5 sigma         | Q15        | 3.63    | 72.0   | 6 / 68         |
| basis (29), whole range (+-2, +-2048 1/s)     | Q15        | 3.21    | 90.0   | 5 / 87         |
| filter (34), psi vs b1 phi, 2000 steps        | Q15        | 2.17    | 70.1   | 3 / 67         |
| observer (24) e_hat_1, 3 x 2000 steps         | Q15        | 0.55    | 95.2   | 1 / 92         |
| observer (24) e_hat_2, 3 x 2000 steps         | Q10        | 1.62    | 84.3   | 2.5 / 81       |
| observer (24) saturating, e_hat_1             | Q15        | 0.52    | 106.2  | 1 / 103        |
| observer (24) saturating, e_hat_2             | Q10        | 1.64    | 90.8   | 2.5 / 88       |
| robust term (42), every e_tilde in [-2, 2]    | Q8 bar/s   | 0.50    | 121.8  | 0.5 / 118      |
| control law (41), theta^T varphi + v          | Q8 bar/s   | 1.00    | 125.5  | 1.5 / 122      |
| control law (41) with the speed scheduling    | Q8 bar/s   | 394     | 86.6   | 450 / 83       |
| adaptation (36), one step inside the ball     | Q8 bar/s   | 0.50    | 147.4  | 1.5 / 132      |
|   its ||theta||                               | Q8 bar/s   | 1.33    | 143.9  | 6 / 141        |
| adaptation (37), one step on the ball         | Q8 bar/s   | 2.77    | 136.2  | 3.5 / 135      |
|   its ||theta||                               | Q8 bar/s   | 5.00    | 137.9  | 6 / 136        |
| adaptation, 1500 steps, e_tilde ~ 0.02        | Q8 bar/s   | 69.5    | 102.4  | 150 / 98       |
| adaptation, 1500 steps, e_tilde ~ 0.5         | Q8 bar/s   | 3434    | 74.9   | 4000 / 72      |
| odd extension (odd_ratio 3000), one step inside | Q8 bar/s | 1.99    | 135.1  | 2.5 / 128      |
| odd extension, one step on the ball           | Q8 bar/s   | 2.43    | 132.8  | 4 / 125        |
| odd extension, from 0 to the ball (123 steps) | Q8 bar/s   | 8.78    | 115.3  | 15 / 110       |
| pressure estimate (11), one period            | Q8 bar     | 2.65    | 86.5   | 3.5 / 83       |
| pressure estimate (11), 2000 periods          | Q8 bar     | 11.1    | 66.2   | 14 / 63        |
| valve map rate r_b                            | Q8 bar/s   | 13.9    | 88.3   | 22 / 85        |
| valve map rate r_d                            | Q8 bar/s   | 17.9    | 91.7   | 22 / 88        |
| valve map duty, error feedback reset          | raw 1/255  | 0.50    | 54.2   | 0.504 / 51     |
| valve map duty, any carried error             | raw 1/255  | 1.49    | 47.2   | 1.504 / 44     |
| pressure estimate, delays 2 ms, one period    | Q8 bar     | 4.36    | 81.9   | 5.5 / 79       |
| pressure estimate, unequal delays, one period | Q8 bar     | 6.34    | 78.6   | 8 / 75         |
| pressure estimate, delays, 2000 periods       | Q8 bar     | 21.4    | 65.6   | 28 / 62        |
| hold valve map, error feedback reset          | raw 1/255  | 0.50    | 54.3   | 0.504 / 51     |
| hold valve map, any carried error             | raw 1/255  | 1.49    | 47.3   | 1.504 / 44     |

Notes on the measurement (see also the comments at each test):

* Memberships: computed relative to the nearest set, exp(-(z^2 - z_min^2)/2)
  from a table of exp(-r) in steps of 1/64 (table rounding 0.5 LSB plus the
  interpolation's h^2/8 = 1 LSB). An earlier version with absolute memberships
  exp(-z^2/2) lost the neighbouring sets to underflow beyond ~2 sigma outside
  the outer centres (935 LSB in varphi); this one keeps 3.2 LSB everywhere.
* Control law: the scheduling error is relative, 4.7e-5 of u, from
  sched_gain = round(2^24 * 0.01 / 20) = 8389 (exact: 8388.608). The firmware
  saturates theta^T varphi + v to +-u_limit before the scheduling, the float
  not at all; that difference is invisible at the valves (tested below).
* Adaptation over a sequence: the rate is rounded to nearest (an earlier
  floor drifted theta by -0.5 LSB per step); on the ball both implementations
  move along the sphere, which is neutrally stable, so small differences wander
  (3434 LSB = 13 bar/s, 2.2e-4 of m0, after 1500 large-error steps). The
  scaling back onto the ball keeps ||theta|| <= m0 exactly (tested), at the
  cost of up to 5 LSB in ||theta|| against the float.
* m0_factor 2 -> 1.5 (issue 9) shrank the on-ball signals by 2.5 dB and keeps
  theta on the sphere longer, so the on-ball SNR bounds went 140 -> 136 and
  78 -> 72 dB (same LSB bounds); the earlier values were 140.6 and 83.2 dB.
* Odd extension: its gain is 1500 times the paper's, so once on the sphere the
  two implementations wander apart faster (1.96e-3 of m0 after 1500 steps,
  bounded by 5e-3 of m0); inside the ball they agree to 8.8 LSB.
* Valve map duty: rounding to the nearest raw duty (0.5 LSB) plus the floor of
  the fine duty (1/256 LSB); a carried error (|err| <= 256 fine units) adds up
  to one more LSB, which the error feedback pays back in the following periods.
  The hold map (one valve per period, issue 9) rounds the same way, compared
  as d_b - d_d.
* Pressure estimate with the valve dead times (issue 9): a period has up to
  two build and two dump intervals (the tail of the previous command, then the
  head of this one), each a closed form with its own isqrt floor, so the error
  per period is up to ~1.7 x that of the former two phases (4.4 against 2.6
  LSB), ~2.4 x with unequal delays, whose overlap intervals are split into a
  build and a dump closed form in both implementations. The "delay tail" is
  also checked exactly (test_pressure_estimate_applies_the_tail).
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.firmware import mode as fmodes
from ecu.firmware import observer as fobs
from ecu.firmware.adaptation import adapt as fw_adapt
from ecu.firmware.calibration_q import E2_Q, P_Q, Q15, THETA_Q, derive
from ecu.firmware.control_law import control_q8, schedule_q8
from ecu.firmware.controller import BRAKE_DEMAND_SHIFT, SCHED_SHIFT, FixedOdafnc
from ecu.firmware.fuzzy_basis import (
    BasisWork,
    basis,
    exp_neg,
    filter_update,
    filter_weights,
    normalised_memberships,
)
from ecu.firmware.pressure_estimate import advance_q8, approach_q8
from ecu.firmware.robust import robust_term as fw_robust
from ecu.firmware.slip import slip_q15
from ecu.firmware.valve_map import duties_hold, duty_build, rates_q8
from ecu.floatref.adaptation import adapt as ref_adapt
from ecu.calibration import DEFAULT_CALIBRATION as CAL
from ecu.floatref.control_law import control as ref_control
from ecu.floatref.fuzzy_basis import BasisFilter, FuzzyBasis
from ecu.floatref.observer import Observer
from ecu.floatref.pressure_estimate import advance as ref_advance
from ecu.floatref.pressure_estimate import advance_delayed as ref_advance_delayed
from ecu.floatref.robust import robust_term as ref_robust
from ecu.floatref.valve_map import duties as ref_duties
from ecu.floatref.valve_map import hold_duties as ref_hold_duties
from ecu.floatref.valve_map import rates as ref_rates

FC = derive(CAL)
FB = FuzzyBasis(CAL.sets_per_input, CAL.e1_span, CAL.e2_span)
BAR = 1.0e5
Q8 = THETA_Q  # = P_Q = 256
DUTY = 255
H = FC.rules
M0_PA = FC.m0 / Q8 * BAR  # the firmware's m0, dequantised: the same input for the float


# -- measurement helpers -----------------------------------------------------------------------
def lsb_snr(ref, fixed) -> tuple[float, float]:
    """Max |ref - fixed| (both in LSB of the output format) and the SNR in dB."""
    ref = np.asarray(ref, dtype=float).ravel()
    fixed = np.asarray(fixed, dtype=float).ravel()
    err = ref - fixed
    noise = float(np.sum(err * err))
    snr = math.inf if noise == 0.0 else 10.0 * math.log10(float(np.sum(ref * ref)) / noise)
    return float(np.max(np.abs(err))), snr


def check(block: str, ref, fixed, max_lsb: float, snr_db: float) -> None:
    """Assert the CMSIS-style pair: max error in LSB and the SNR floor."""
    got_lsb, got_snr = lsb_snr(ref, fixed)
    print(f"\n{block:48s} max {got_lsb:10.3f} LSB (<= {max_lsb})   SNR {got_snr:7.2f} dB (>= {snr_db})")
    assert got_lsb <= max_lsb, f"{block}: max error {got_lsb:.3f} LSB > {max_lsb} (SNR {got_snr:.2f} dB)"
    assert got_snr >= snr_db, f"{block}: SNR {got_snr:.2f} dB < {snr_db} (max error {got_lsb:.3f} LSB)"


def supply_q8(demand_raw: int) -> int:
    """The firmware's supply pressure for a brake demand (controller.step)."""
    return FC.reservoir_q8 + ((demand_raw * (FC.supply_q8 - FC.reservoir_q8)) >> BRAKE_DEMAND_SHIFT)


def fw_basis(x1_q15: int, x2_q10: int, work: BasisWork) -> np.ndarray:
    return basis(int(x1_q15), int(x2_q10), FC, work).copy()


def ref_basis_q15(x1_q15: int, x2_q10: int) -> np.ndarray:
    return FB(np.array([x1_q15 / Q15, x2_q10 / E2_Q])) * Q15


# -- slip (1) ----------------------------------------------------------------------------------
def test_slip():
    """slip_q15 vs 1 - R w / v (v floored at 0.05 m/s), saturated to the Q15 range."""
    rng = np.random.default_rng(101)
    n = 20000
    speed = rng.integers(0, 6001, n)  # 0 .. 60 m/s
    lam = rng.uniform(-1.2, 1.0, n)
    wheel = np.clip(np.round(np.maximum(speed, FC.speed_floor_raw) * (1.0 - lam) * 0.01
                             / CAL.wheel_radius / 0.01), 0, 65535).astype(int)
    full_w, full_v = rng.integers(0, 65536, 5000), rng.integers(0, 65536, 5000)
    edge_v = [0, 1, FC.speed_floor_raw - 1, FC.speed_floor_raw, FC.speed_floor_raw + 1, 1000, 65535]
    edge_w = [0, 1, 3333, 6667, 65535]
    ws = [*wheel, *full_w, *[w for w in edge_w for _ in edge_v]]
    vs = [*speed, *full_v, *[v for _ in edge_w for v in edge_v]]
    fixed, ref = [], []
    for w, v in zip(ws, vs):
        fixed.append(slip_q15(int(w), int(v), FC.radius_q16, FC.speed_floor_raw))
        lam_f = 1.0 - CAL.wheel_radius * (w * 0.01) / max(v * 0.01, 0.05)
        ref.append(min(max(lam_f, -1.0), 1.0 - 1.0 / Q15) * Q15)
    assert min(fixed) >= -Q15 and max(fixed) <= Q15 - 1
    check("slip (1)", ref, fixed, 1.5, 92.0)


# -- Gaussian membership LUT -------------------------------------------------------------------
def test_exp_lut_against_exp():
    """exp(-r) from the LUT with its rounded interpolation at every r in [0, 17) (Q26 grid
    of 2^-12) vs the float exp: this isolates the table and its interpolation."""
    r = np.arange(0, 17 << 14) << 12  # Q26, steps of 2^-14
    fixed = [exp_neg(int(q), FC.exp_lut_t) for q in r]
    ref = np.exp(-(r / float(1 << 26))) * Q15
    check("exp LUT, r in [0, 17)", ref, fixed, 2.0, 82.0)
    assert fixed[0] == Q15 and all(m == 0 for m in fixed[16 << 14:])  # exp(0) = 1, 0 from r = 16 on
    assert all(a >= b for a, b in zip(fixed, fixed[1:]))  # monotone


def memberships(x: int, centres, inv_sigma: int, lo: int, hi: int) -> np.ndarray:
    """The firmware's normalised memberships n_a = mu_a / sum mu (Q15) for one input."""
    w = BasisWork(len(centres))
    out = np.zeros(len(centres), dtype=np.int64)
    normalised_memberships(x, centres, inv_sigma, lo, hi, FC.exp_lut_t, w, out)
    return out


@pytest.mark.parametrize("which", [1, 2])
def test_membership_of_an_input(which):
    """n_a(x) = mu_a / sum mu from a Q15 / Q10 input, over the whole clamped range."""
    if which == 1:
        cen, inv, (lo, hi), scale = FC.centres_1_t, FC.inv_sigma_1, FC.clamp_1, Q15
        c_f, sigma = FB.c1, FB.sigma[0]
    else:
        cen, inv, (lo, hi), scale = FC.centres_2_t, FC.inv_sigma_2, FC.clamp_2, E2_Q
        c_f, sigma = FB.c2, FB.sigma[1]
    rng = np.random.default_rng(200 + which)
    near = round((c_f[-1] + 2 * sigma) * scale)
    xs = [*rng.integers(-near, near + 1, 10000), *rng.integers(lo, hi + 1, 2000), lo, hi, 0, *cen]
    fixed, ref = [], []
    for x in xs:
        fixed += list(memberships(int(x), cen, inv, lo, hi))
        z2 = ((x / scale - c_f) / sigma) ** 2
        e = np.exp(-0.5 * (z2 - z2.min()))
        ref += list(e / e.sum() * Q15)
    check(f"normalised membership, input {which}", ref, fixed, 3.5, 82.0)


# -- fuzzy basis (29) --------------------------------------------------------------------------
def test_basis_near_the_centres():
    """varphi (29) while both inputs are within 1.5 sigma beyond the outer centres."""
    rng = np.random.default_rng(301)
    w = BasisWork(FC.sets)
    r1 = round((CAL.e1_span + 1.5 * FB.sigma[0]) * Q15)
    r2 = round((CAL.e2_span + 1.5 * FB.sigma[1]) * E2_Q)
    x1 = [*rng.integers(-r1, r1 + 1, 6000), -r1, r1, 0, *FC.centres_1_t, 0, 0]
    x2 = [*rng.integers(-r2, r2 + 1, 6000), r2, -r2, 0, *FC.centres_2_t, -r2, r2]
    fixed = np.array([fw_basis(a, b, w) for a, b in zip(x1, x2)])
    ref = np.array([ref_basis_q15(a, b) for a, b in zip(x1, x2)])
    check("basis (29), outer centres + 1.5 sigma", ref, fixed, 6.0, 68.0)
    # the truncations only lose: sum varphi in [1 - (2 sets + h) LSB, 1] (fuzzy_basis.py)
    sums = fixed.sum(axis=1)
    assert sums.max() <= Q15 and sums.min() >= Q15 - (2 * FC.sets + H)


def test_basis_whole_range():
    """varphi (29) over the whole state range of the observer (+-2, +-2048 1/s).

    The memberships are relative to the nearest set, so far inputs keep the
    float's limit (measured 3.2 LSB; it was 935 LSB with absolute memberships)."""
    rng = np.random.default_rng(302)
    w = BasisWork(FC.sets)
    x1 = [*rng.integers(-FC.e1_limit, FC.e1_limit + 1, 3000),
          *rng.integers(FC.clamp_1[0], FC.clamp_1[1] + 1, 3000),
          -FC.e1_limit, FC.e1_limit, *FC.clamp_1, 0]
    x2 = [*rng.integers(-FC.e2_limit, FC.e2_limit + 1, 3000),
          *rng.integers(FC.clamp_2[0], FC.clamp_2[1] + 1, 3000),
          FC.e2_limit, -FC.e2_limit, *FC.clamp_2, FC.e2_limit]
    fixed = np.array([fw_basis(a, b, w) for a, b in zip(x1, x2)])
    ref = np.array([ref_basis_q15(a, b) for a, b in zip(x1, x2)])
    check("basis (29), whole range", ref, fixed, 5.0, 87.0)
    sums = fixed.sum(axis=1)
    assert sums.max() <= Q15 and sums.min() >= Q15 - (2 * FC.sets + H)


# -- filter (34) -------------------------------------------------------------------------------
def basis_trajectory(n: int, seed: int) -> list[np.ndarray]:
    """Firmware varphi along a smooth e_hat path with a jump and a stretch at the clamps."""
    rng = np.random.default_rng(seed)
    t = np.arange(n)
    x1 = 0.15 * np.sin(0.01 * t) + np.cumsum(rng.standard_normal(n)) * 0.0025
    x2 = 8.0 * np.sin(0.033 * t + 1.0) + rng.standard_normal(n)
    x1q = np.clip(np.round(x1 * Q15), *FC.clamp_1).astype(int)
    x2q = np.clip(np.round(x2 * E2_Q), *FC.clamp_2).astype(int)
    x1q[n // 4: n // 4 + 20], x2q[n // 4: n // 4 + 20] = FC.clamp_1[1], FC.clamp_2[0]
    x1q[n // 2:] = -x1q[n // 2:]  # a jump
    w = BasisWork(FC.sets)
    return [fw_basis(a, b, w) for a, b in zip(x1q, x2q)]


def test_filter_over_a_sequence():
    """psi (Q15, = b1 phi) vs b1 phi of BasisFilter fed the same varphi sequence.

    Rounding each step by <= 1/2 LSB through a pole at a = exp(-b1 T) bounds
    the error by 0.5 / (1 - a) = 2.76 LSB (a dead band)."""
    phis = basis_trajectory(2000, 401)
    psi = phis[0].copy()  # as _enter_active: steady state
    tmp = np.zeros(H, dtype=np.int64)
    bf = BasisFilter(H, CAL.b1, CAL.period)
    bf.reset(phis[0] / Q15, CAL.b1)
    fixed, ref = [], []
    for varphi in phis:
        filter_update(psi, varphi, filter_weights(FC.filt_a_q15), tmp)
        bf.update(varphi / Q15)
        fixed.append(psi.copy())
        ref.append(bf.phi * CAL.b1 * Q15)
    check("filter (34), psi vs b1 phi", ref, fixed, 3.0, 67.0)


# -- observer (24) -----------------------------------------------------------------------------
def run_observer(e1_q15: np.ndarray, saturate_ref: bool):
    obs = Observer(CAL.k_c, CAL.k_o, CAL.period)
    obs.reset(e1_q15[0] / Q15)
    e_hat = [int(e1_q15[0]), 0]
    fixed, ref = [], []
    for e1 in e1_q15:
        fobs.update(e_hat, int(e1), FC.obs_a, FC.obs_b, FC.e1_limit, FC.e2_limit)
        obs.update(e1 / Q15)
        if saturate_ref:  # the firmware's documented state limits, applied to the float too
            obs.e_hat = np.clip(obs.e_hat, [-FC.e1_limit / Q15, -FC.e2_limit / E2_Q],
                                [FC.e1_limit / Q15, FC.e2_limit / E2_Q])
        fixed.append(tuple(e_hat))
        ref.append((obs.e_hat[0] * Q15, obs.e_hat[1] * E2_Q))
    return np.array(fixed), np.array(ref)


def test_observer_over_sequences():
    """e_hat of the firmware update vs floatref Observer on the same e_1 sequence
    (smooth, noisy, steps up to +-1.5: the states stay inside their limits)."""
    rng = np.random.default_rng(501)
    n = 2000
    t = np.arange(n)
    seqs = [0.3 * np.sin(0.02 * t) + 0.02 * rng.standard_normal(n),
            np.repeat(rng.uniform(-1.5, 1.5, n // 50), 50),
            np.repeat(rng.uniform(-0.2, 0.2, n // 10), 10) + 0.1 * rng.standard_normal(n)]
    fixed, ref = [], []
    for s in seqs:
        f, r = run_observer(np.round(s * Q15).astype(int), saturate_ref=False)
        fixed.append(f)
        ref.append(r)
    fixed, ref = np.concatenate(fixed), np.concatenate(ref)
    assert np.abs(ref[:, 0]).max() < FC.e1_limit and np.abs(ref[:, 1]).max() < FC.e2_limit
    check("observer (24) e_hat_1", ref[:, 0], fixed[:, 0], 1.0, 92.0)
    check("observer (24) e_hat_2", ref[:, 1], fixed[:, 1], 2.5, 81.0)


def test_observer_saturates_at_its_limits():
    """Steps between +-2 drive e_hat_1 past +-2: the firmware pins it at the limit
    (no wrap-around), and matches a float observer with the same clamp."""
    rng = np.random.default_rng(502)
    e1 = np.repeat(rng.choice([-2.0, 2.0, -1.9, 1.95], 40), 50)
    e1_q15 = np.clip(np.round(e1 * Q15), -FC.e1_limit, FC.e1_limit).astype(int)
    fixed, ref = run_observer(e1_q15, saturate_ref=True)
    assert np.abs(fixed[:, 0]).max() == FC.e1_limit  # it does saturate
    assert np.abs(fixed[:, 1]).max() <= FC.e2_limit
    check("observer (24) saturating, e_hat_1", ref[:, 0], fixed[:, 0], 1.0, 103.0)
    check("observer (24) saturating, e_hat_2", ref[:, 1], fixed[:, 1], 2.5, 88.0)


# -- robust term (42) --------------------------------------------------------------------------
def test_robust_term_every_input():
    """v (Q8 bar/s) for every e_tilde in [-2, 2] (Q15), i.e. exhaustively."""
    e = np.arange(-FC.e1_limit, FC.e1_limit + 1)
    fixed = [fw_robust(int(x), FC.rho, FC.rho_over_alpha) for x in e]
    ref = [ref_robust(x / Q15, CAL.rho, CAL.alpha) / BAR * Q8 for x in e]
    check("robust term (42)", ref, fixed, 0.5 + 1e-6, 118.0)
    assert max(fixed) == FC.rho and min(fixed) == -FC.rho


# -- control law (41) --------------------------------------------------------------------------
def random_theta(rng, radius_fraction: float) -> np.ndarray:
    th = rng.standard_normal(H)
    return np.round(th * (radius_fraction * FC.m0 / np.linalg.norm(th))).astype(np.int64)


def control_cases(seed: int, n: int):
    """(theta Q8, varphi Q15, v Q8, speed raw) with varphi inside the accurate basis zone."""
    rng = np.random.default_rng(seed)
    w = BasisWork(FC.sets)
    r1 = round((CAL.e1_span + 1.5 * FB.sigma[0]) * Q15)
    r2 = round((CAL.e2_span + 1.5 * FB.sigma[1]) * E2_Q)
    for k in range(n):
        theta = random_theta(rng, rng.uniform(0.0, 1.0)) if k else FC.theta0.copy()
        varphi = fw_basis(rng.integers(-r1, r1 + 1), rng.integers(-r2, r2 + 1), w)
        v = fw_robust(int(rng.integers(-700, 701)), FC.rho, FC.rho_over_alpha)
        speed = int(rng.integers(0, 6001))
        yield theta, varphi, v, speed


def test_control_law():
    """u = theta^T varphi + v (Q8 bar/s), then u v / g_nom_speed, vs floatref control.

    Compared where the float value is inside the firmware's saturation
    (+-u_limit = +-32768 bar/s) both before and after the scheduling."""
    plain_f, plain_r, sched_f, sched_r = [], [], [], []
    for theta, varphi, v, speed in control_cases(601, 20000):
        u0 = control_q8(theta, varphi, v, FC.u_limit)
        u = schedule_q8(u0, speed, FC.sched_gain, SCHED_SHIFT, FC.u_limit)
        r0 = ref_control(theta / Q8 * BAR, varphi / Q15, v / Q8 * BAR) / BAR * Q8
        r = r0 * (speed * 0.01) / CAL.g_nom_speed
        if abs(r0) < FC.u_limit:
            plain_f.append(u0)
            plain_r.append(r0)
            if abs(r) < FC.u_limit:
                sched_f.append(u)
                sched_r.append(r)
    assert len(sched_f) > 15000
    check("control law (41)", plain_r, plain_f, 1.5, 122.0)
    # dominated by sched_gain's quantisation: 4.7e-5 of u (module docstring)
    check("control law (41) + speed scheduling", sched_r, sched_f, 450.0, 83.0)
    sched_r = np.array(sched_r)
    gain_error = FC.sched_gain / (2**SCHED_SHIFT * 0.01 / CAL.g_nom_speed) - 1.0  # 4.67e-5
    # the relative gain error, plus 1 LSB of the dot product times v / 20 m/s <= 3, plus 1
    assert np.all(np.abs(sched_r - sched_f) <= abs(gain_error) * np.abs(sched_r) + 4.0)


def test_pre_schedule_saturation_is_invisible_at_the_valves():
    """The firmware saturates theta^T varphi + v to +-u_limit before scheduling (the
    float does not). Above the cut-off speed (ACTIVE only there) the scheduled
    saturated u still exceeds every achievable rate, so the duty is the same
    saturated duty as for the unsaturated float u."""
    lowest = schedule_q8(FC.u_limit, FC.cutoff_raw, FC.sched_gain, SCHED_SHIFT, FC.u_limit)
    sup = supply_q8(256)
    max_rb = max(rates_q8(p, sup, FC.reservoir_q8, FC.k_build_q8, FC.k_dump_q8)[0]
                 for p in range(FC.reservoir_q8, sup + 1, 64))
    max_rd = max(rates_q8(p, sup, FC.reservoir_q8, FC.k_build_q8, FC.k_dump_q8)[1]
                 for p in range(FC.reservoir_q8, sup + 1, 64))
    assert lowest > max(max_rb, max_rd)
    for p in (FC.reservoir_q8, FC.reservoir_q8 + 1, (FC.reservoir_q8 + sup) // 2, sup - 1, sup):
        r_b, r_d = rates_q8(p, sup, FC.reservoir_q8, FC.k_build_q8, FC.k_dump_q8)
        assert duty_build(lowest, r_b, r_d, [0], 0) == DUTY
        assert duty_build(-lowest, r_b, r_d, [0], 0) == 0


# -- adaptation (36)-(37) ----------------------------------------------------------------------
def ref_adapt_q8(theta_q8: np.ndarray, e_tilde_q15: int, psi_q15: np.ndarray) -> np.ndarray:
    """floatref adapt on the dequantised inputs: theta in Pa/s, phi = psi / b1 (s),
    gamma in Pa/s per (unit slip x s) per s, m0 the firmware's (dequantised)."""
    th = ref_adapt(theta_q8 / Q8 * BAR, e_tilde_q15 / Q15, psi_q15 / Q15 / CAL.b1, CAL.gamma,
                   M0_PA, CAL.period)
    return th / BAR * Q8


class Adapter:
    def __init__(self) -> None:
        self.rate = np.zeros(H, dtype=np.int64)
        self.tmp = np.zeros(H, dtype=np.int64)

    def __call__(self, theta: np.ndarray, e_tilde: int, psi: np.ndarray) -> int:
        return fw_adapt(theta, e_tilde, psi, FC.adapt_gain, FC.adapt_shift, FC.m0, self.rate,
                        self.tmp)


def one_step_cases(seed: int, on_ball: bool, n: int):
    rng = np.random.default_rng(seed)
    w = BasisWork(FC.sets)
    for _ in range(n):
        frac = rng.uniform(0.999, 1.0001) if on_ball else rng.uniform(0.0, 0.99)
        theta = random_theta(rng, frac)
        e = int(rng.integers(-FC.e1_limit, FC.e1_limit + 1) if rng.random() < 0.5
                else rng.integers(-700, 701))
        psi = fw_basis(rng.integers(FC.clamp_1[0], FC.clamp_1[1] + 1),
                       rng.integers(FC.clamp_2[0], FC.clamp_2[1] + 1), w)
        yield theta, e, psi
    yield FC.theta0.copy(), FC.e1_limit, np.full(H, Q15 // H, dtype=np.int64)
    yield FC.theta0.copy(), -FC.e1_limit, np.zeros(H, dtype=np.int64)


@pytest.mark.parametrize("on_ball", [False, True], ids=["inside", "on-the-ball"])
def test_adaptation_one_step(on_ball):
    """theta after one step of (36)-(37) vs floatref adapt from the same theta, e_tilde, phi."""
    step = Adapter()
    fixed, ref, norm_f, norm_r = [], [], [], []
    for theta, e, psi in one_step_cases(701 + on_ball, on_ball, 8000):
        r = ref_adapt_q8(theta, e, psi)
        th = theta.copy()
        norm_f.append(step(th, e, psi))
        fixed.append(th)
        ref.append(r)
        norm_r.append(float(np.linalg.norm(r)))
    name = "adaptation (37), on the ball" if on_ball else "adaptation (36), inside the ball"
    check(name, ref, fixed, 3.5 if on_ball else 1.5, 135.0 if on_ball else 132.0)
    check(name + ", ||theta||", norm_r, norm_f, 6.0, 136.0 if on_ball else 141.0)


def test_adaptation_norm_within_m0_plus_a_few_lsb():
    """||theta|| <= m0 up to the rounding of the firmware's scaling (measured +3.0 LSB)."""
    step = Adapter()
    worst = 0.0
    for theta, e, psi in one_step_cases(703, True, 4000):
        step(theta, e, psi)
        worst = max(worst, math.sqrt(int(np.dot(theta, theta))) - FC.m0)
    assert worst <= 4.0


def test_adaptation_norm_within_m0_exactly():
    step = Adapter()
    for theta, e, psi in one_step_cases(703, True, 4000):
        step(theta, e, psi)
        assert int(np.dot(theta, theta)) <= FC.m0 * FC.m0


@pytest.mark.parametrize("amplitude", [0.02, 0.5], ids=["small-error", "large-error"])
def test_adaptation_over_a_sequence(amplitude):
    """theta over 1500 steps, each implementation integrating its own theta from
    theta(0) on the same e_tilde and psi sequences (psi from the firmware filter).

    The firmware rounds the rate to nearest, so there is no drift (measured
    +0.005 LSB per step); on the ball both move along the sphere, which is
    neutrally stable, so small differences wander: up to 3434 LSB (13 bar/s,
    2.2e-4 of m0) after 1500 large-error steps, at 74.9 dB (m0 = 1.5 ||table||)."""
    rng = np.random.default_rng(801)
    n = 1500
    t = np.arange(n)
    e_seq = np.round((amplitude * np.sin(0.013 * t) + amplitude / 4 * rng.standard_normal(n))
                     * Q15).astype(int)
    e_seq = np.clip(e_seq, -FC.e1_limit, FC.e1_limit)
    phis = basis_trajectory(n, 802)
    psi = phis[0].copy()
    tmp = np.zeros(H, dtype=np.int64)
    step = Adapter()
    theta = FC.theta0.copy()
    theta_r = FC.theta0 / Q8 * BAR
    fixed, ref, norm_f, norm_r = [], [], [], []
    for e, varphi in zip(e_seq, phis):
        norm_f.append(step(theta, int(e), psi))
        theta_r = ref_adapt(theta_r, e / Q15, psi / Q15 / CAL.b1, CAL.gamma, M0_PA, CAL.period)
        filter_update(psi, varphi, filter_weights(FC.filt_a_q15), tmp)
        fixed.append(theta.copy())
        ref.append(theta_r / BAR * Q8)
        norm_r.append(float(np.linalg.norm(theta_r)) / BAR * Q8)
    if amplitude > 0.1:
        assert max(norm_r) > 0.5 * FC.m0  # it gets far from theta(0)
    check(f"adaptation, {n} steps, e_tilde ~ {amplitude}", ref, fixed,
          4000.0 if amplitude > 0.1 else 150.0, 72.0 if amplitude > 0.1 else 98.0)
    drift = float(np.mean(fixed[-1] - ref[-1])) / n
    print(f"  mean drift {drift:.3f} LSB/step")
    if amplitude < 0.1:  # inside the ball: a rounding bias would show as drift
        assert abs(drift) <= 0.05


# -- adaptation with the odd-part extension (odd_ratio, docs/ASSUMPTIONS.md) -------------------
CAL_ODD = replace(CAL, theta0_scale=0.0, odd_ratio=3000.0, gamma=1.0e12)  # as measured (gamma before issue 9 item 4)
FC_ODD = derive(CAL_ODD)


class OddAdapter:
    """The firmware's (36)-(37) with the odd-part term, psi_rev a reversed view as in the step."""

    def __init__(self) -> None:
        self.rate = np.zeros(H, dtype=np.int64)
        self.tmp = np.zeros(H, dtype=np.int64)

    def __call__(self, theta: np.ndarray, e_tilde: int, psi: np.ndarray) -> int:
        return fw_adapt(theta, e_tilde, psi, FC_ODD.adapt_gain, FC_ODD.adapt_shift, FC_ODD.m0,
                        self.rate, self.tmp, psi[::-1], FC_ODD.odd_gain)


def ref_adapt_odd_q8(theta_q8: np.ndarray, e_tilde_q15: int, psi_q15: np.ndarray) -> np.ndarray:
    """floatref adapt with odd_ratio on the dequantised inputs (m0 the firmware's)."""
    th = ref_adapt(theta_q8 / Q8 * BAR, e_tilde_q15 / Q15, psi_q15 / Q15 / CAL_ODD.b1,
                   CAL_ODD.gamma, FC_ODD.m0 / Q8 * BAR, CAL_ODD.period, CAL_ODD.odd_ratio)
    return th / BAR * Q8


def test_odd_extension_constants():
    """The odd gain is odd_ratio / 2 times the paper's gain, and both stay below 2^30."""
    assert FC.odd_gain == 0  # the default is the paper's law
    assert FC_ODD.odd_gain > 0 and max(FC_ODD.adapt_gain, FC_ODD.odd_gain) < 2**30
    assert abs(FC_ODD.odd_gain / FC_ODD.adapt_gain - CAL_ODD.odd_ratio / 2) <= 1e-3 * CAL_ODD.odd_ratio
    assert not FC_ODD.theta0.any()  # theta0_scale = 0
    assert FC_ODD.m0 == FC.m0  # m0 stays derived from the nominal table


@pytest.mark.parametrize("on_ball", [False, True], ids=["inside", "on-the-ball"])
def test_odd_adaptation_one_step(on_ball):
    """One step of the extended (36)-(37), firmware vs float from the same inputs."""
    step = OddAdapter()
    fixed, ref = [], []
    for theta, e, psi in one_step_cases(711 + on_ball, on_ball, 6000):
        r = ref_adapt_odd_q8(theta, e, psi)
        th = theta.copy()
        step(th, e, psi)
        assert int(np.dot(th, th)) <= FC_ODD.m0 * FC_ODD.m0  # the bound, exactly
        fixed.append(th)
        ref.append(r)
    name = "odd adaptation (37), on the ball" if on_ball else "odd adaptation (36), inside"
    check(name, ref, fixed, 4.0 if on_ball else 2.5, 125.0 if on_ball else 128.0)


def test_odd_adaptation_over_a_sequence():
    """theta from 0 over 1500 steps of the extended law (each implementation its own theta),
    e_tilde ~ 0.001 (the median |e_tilde_1| in closed loop is 2e-4, p90 2e-3): theta
    grows from 0 to the ball in ~200 steps. Until then the two agree to a few LSB;
    on the sphere they wander apart (neutrally stable, as for the paper's law, but
    with a 3000 times larger odd gain): bounded by 0.5 % of m0."""
    rng = np.random.default_rng(811)
    n = 1500
    t = np.arange(n)
    e_seq = np.round((0.001 * np.sin(0.013 * t) + 0.00025 * rng.standard_normal(n))
                     * Q15).astype(int)
    phis = basis_trajectory(n, 812)
    psi = phis[0].copy()
    tmp = np.zeros(H, dtype=np.int64)
    step = OddAdapter()
    theta = FC_ODD.theta0.copy()
    theta_r = FC_ODD.theta0 / Q8 * BAR
    fixed, ref, norm_r = [], [], []
    for e, varphi in zip(e_seq, phis):
        step(theta, int(e), psi)
        assert int(np.dot(theta, theta)) <= FC_ODD.m0 * FC_ODD.m0
        theta_r = ref_adapt(theta_r, e / Q15, psi / Q15 / CAL_ODD.b1, CAL_ODD.gamma,
                            FC_ODD.m0 / Q8 * BAR, CAL_ODD.period, CAL_ODD.odd_ratio)
        filter_update(psi, varphi, filter_weights(FC_ODD.filt_a_q15), tmp)
        fixed.append(theta.copy())
        ref.append(theta_r / BAR * Q8)
        norm_r.append(float(np.linalg.norm(ref[-1])))
    inside = int(np.argmax(np.array(norm_r) >= 0.99 * FC_ODD.m0))
    assert inside > 50  # it learns, from 0 to the ball
    check(f"odd adaptation, {inside} steps to the ball", ref[:inside], fixed[:inside], 15.0, 110.0)
    worst = max(float(np.max(np.abs(r - f))) for r, f in zip(ref, fixed))
    print(f"  on the sphere: max {worst:.0f} LSB = {worst / FC_ODD.m0:.2e} of m0")
    assert worst <= 0.005 * FC_ODD.m0


# -- pressure estimate (11) --------------------------------------------------------------------
def ref_advance_q8(p_q8: int, duty: int, sup_q8: int) -> float:
    """floatref advance with the same duty fraction raw/255 and the dequantised pressures."""
    p = ref_advance(p_q8 / P_Q * BAR, duty / DUTY, (DUTY - duty) / DUTY, CAL.period,
                    sup_q8 / P_Q * BAR, FC.reservoir_q8 / P_Q * BAR, CAL.build_gain,
                    CAL.dump_gain)
    return p / BAR * P_Q


def fw_advance(p_q8: int, duty: int, sup_q8: int) -> int:
    """The complementary duties (duty, 255 - duty) without valve delays (prev arbitrary)."""
    return advance_q8(p_q8, DUTY, 0, duty, DUTY - duty, sup_q8, FC.reservoir_q8, FC.half_kt_build,
                      FC.half_kt_dump, 0, 0)


def test_pressure_estimate_one_period():
    rng = np.random.default_rng(901)
    fixed, ref = [], []
    for k in range(30000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        if k % 10:
            p = int(rng.integers(FC.reservoir_q8, sup + 1))
            duty = int(rng.integers(0, DUTY + 1))
        else:  # the edges
            p = int(rng.choice([FC.reservoir_q8, FC.reservoir_q8 + 1, sup - 1, sup]))
            duty = int(rng.choice([0, 1, 254, 255]))
        fixed.append(fw_advance(p, duty, sup))
        ref.append(ref_advance_q8(p, duty, sup))
    check("pressure estimate (11), one period", ref, fixed, 3.5, 83.0)


def test_pressure_estimate_over_a_sequence():
    """P_hat integrated over 2000 periods of random duties by each implementation."""
    rng = np.random.default_rng(902)
    sup = supply_q8(256)
    p, p_r = FC.reservoir_q8, FC.reservoir_q8 / P_Q * BAR
    fixed, ref = [], []
    for _ in range(2000):
        duty = int(rng.integers(0, DUTY + 1))
        p = fw_advance(p, duty, sup)
        p_r = ref_advance(p_r, duty / DUTY, (DUTY - duty) / DUTY, CAL.period, sup / P_Q * BAR,
                          FC.reservoir_q8 / P_Q * BAR, CAL.build_gain, CAL.dump_gain)
        fixed.append(p)
        ref.append(p_r / BAR * P_Q)
    check("pressure estimate (11), 2000 periods", ref, fixed, 14.0, 63.0)


def test_pressure_estimate_without_delays_is_the_former_two_phases():
    """Delays 0: the swept period is exactly the former estimate (build phase for
    duty_build, then, above the reservoir, the dump phase for the rest), whatever
    the previous duties; hold-map pairs give build, hold, dump."""
    rng = np.random.default_rng(903)
    for _ in range(5000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        p = int(rng.integers(FC.reservoir_q8, sup + 1))
        db = int(rng.integers(0, DUTY + 1))
        prev = int(rng.integers(0, DUTY + 1)), int(rng.integers(0, DUTY + 1))
        q = approach_q8(p, sup, db, FC.half_kt_build)
        if q > FC.reservoir_q8:
            q = approach_q8(q, FC.reservoir_q8, DUTY - db, FC.half_kt_dump)
        assert advance_q8(p, *prev, db, DUTY - db, sup, FC.reservoir_q8, FC.half_kt_build,
                          FC.half_kt_dump, 0, 0) == q
        dd = int(rng.integers(0, DUTY - db + 1))  # d_b + d_d <= 1: a hold phase between
        q = approach_q8(p, sup, db, FC.half_kt_build)
        if q > FC.reservoir_q8:
            q = approach_q8(q, FC.reservoir_q8, dd, FC.half_kt_dump)
        assert advance_q8(p, *prev, db, dd, sup, FC.reservoir_q8, FC.half_kt_build,
                          FC.half_kt_dump, 0, 0) == q


def hold_pair(rng) -> tuple[int, int]:
    """A duty pair as the ECU commands it: hold map (one valve), de-energised, or complementary."""
    kind = int(rng.integers(0, 10))
    d = int(rng.integers(0, DUTY + 1)) if kind > 1 else int(rng.choice([0, 1, 254, 255]))
    if kind < 4:
        return d, 0
    if kind < 7:
        return 0, d
    if kind < 8:
        return DUTY, 0
    return d, DUTY - d


def ref_advance_delayed_q8(p_q8, prev, cur, sup_q8, delays) -> float:
    """floatref advance_delayed on the dequantised inputs (delays raw/255 of T)."""
    p = ref_advance_delayed(p_q8 / P_Q * BAR, prev[0] / DUTY, prev[1] / DUTY, cur[0] / DUTY,
                            cur[1] / DUTY, CAL.period, sup_q8 / P_Q * BAR,
                            FC.reservoir_q8 / P_Q * BAR, CAL.build_gain, CAL.dump_gain,
                            delays[0] / DUTY * CAL.period, delays[1] / DUTY * CAL.period)
    return p / BAR * P_Q


def fw_advance_delayed(p_q8, prev, cur, sup_q8, delays) -> int:
    return advance_q8(p_q8, prev[0], prev[1], cur[0], cur[1], sup_q8, FC.reservoir_q8,
                      FC.half_kt_build, FC.half_kt_dump, delays[0], delays[1])


@pytest.mark.parametrize("delays", ["calibration", "unequal"])
def test_pressure_estimate_delayed_one_period(delays):
    """One period with the valve dead times: the tail of the previous period's duties,
    then this period's, per valve. "calibration": the default delays (2 ms = 102
    duty units each); "unequal": random delays 0..255 per valve and the edges, where
    both valves can be open at once (split into build then dump in both)."""
    rng = np.random.default_rng(904 if delays == "calibration" else 905)
    fixed, ref = [], []
    for k in range(30000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        p = int(rng.integers(FC.reservoir_q8, sup + 1)) if k % 10 else \
            int(rng.choice([FC.reservoir_q8, FC.reservoir_q8 + 1, sup - 1, sup]))
        prev, cur = hold_pair(rng), hold_pair(rng)
        if delays == "calibration":
            dl = (FC.build_delay_duty, FC.dump_delay_duty)
        elif k % 10:
            dl = (int(rng.integers(0, DUTY + 1)), int(rng.integers(0, DUTY + 1)))
        else:
            dl = (int(rng.choice([0, 1, 254, 255])), int(rng.choice([0, 1, 254, 255])))
        fixed.append(fw_advance_delayed(p, prev, cur, sup, dl))
        ref.append(ref_advance_delayed_q8(p, prev, cur, sup, dl))
    bound = (5.5, 79.0) if delays == "calibration" else (8.0, 75.0)
    check(f"pressure estimate (11), delays {delays}, one period", ref, fixed, *bound)


def test_pressure_estimate_delayed_over_a_sequence():
    """P_hat over 2000 periods of hold-map duties with the default delays, each
    implementation integrating its own estimate."""
    rng = np.random.default_rng(906)
    sup = supply_q8(256)
    dl = (FC.build_delay_duty, FC.dump_delay_duty)
    p, p_r = FC.reservoir_q8, FC.reservoir_q8 / P_Q * BAR
    prev = (DUTY, 0)
    fixed, ref = [], []
    for _ in range(2000):
        cur = hold_pair(rng)
        p = fw_advance_delayed(p, prev, cur, sup, dl)
        p_r = ref_advance_delayed_q8(p_r / BAR * P_Q, prev, cur, sup, dl) / P_Q * BAR
        prev = cur
        fixed.append(p)
        ref.append(p_r / BAR * P_Q)
    check("pressure estimate (11), delays, 2000 periods", ref, fixed, 28.0, 62.0)


def test_pressure_estimate_applies_the_tail():
    """Full build last period, hold now: the pressure keeps rising for exactly the
    build delay; full dump last period, hold now: it falls for the dump delay."""
    sup = supply_q8(256)
    db, dd = FC.build_delay_duty, FC.dump_delay_duty
    assert db == dd == 102  # 2 ms of 5 ms
    p0 = FC.reservoir_q8 + 20 * P_Q
    assert fw_advance_delayed(p0, (DUTY, 0), (0, 0), sup, (db, dd)) == \
        approach_q8(p0, sup, db, FC.half_kt_build)
    assert fw_advance_delayed(p0, (0, DUTY), (0, 0), sup, (db, dd)) == \
        approach_q8(p0, FC.reservoir_q8, dd, FC.half_kt_dump)
    assert fw_advance_delayed(p0, (DUTY, 0), (0, 0), sup, (0, 0)) == p0  # no delay: hold
    # a build of 200 units starts after the delay and is cut at the period's end
    assert fw_advance_delayed(p0, (0, 0), (200, 0), sup, (db, dd)) == \
        approach_q8(p0, sup, DUTY - db, FC.half_kt_build)


# -- valve map ---------------------------------------------------------------------------------
def fw_rates(p_q8: int, sup_q8: int) -> tuple[int, int]:
    return rates_q8(p_q8, sup_q8, FC.reservoir_q8, FC.k_build_q8, FC.k_dump_q8)


def test_valve_map_rates():
    rng = np.random.default_rng(1001)
    fixed, ref = [], []
    for _ in range(20000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        p = int(rng.integers(FC.reservoir_q8, sup + 1))
        fixed.append(fw_rates(p, sup))
        r = ref_rates(p / P_Q * BAR, sup / P_Q * BAR, FC.reservoir_q8 / P_Q * BAR,
                      CAL.build_gain, CAL.dump_gain)
        ref.append((r[0] / BAR * Q8, r[1] / BAR * Q8))
    fixed, ref = np.array(fixed), np.array(ref)
    check("valve map rate r_b", ref[:, 0], fixed[:, 0], 22.0, 85.0)
    check("valve map rate r_d", ref[:, 1], fixed[:, 1], 22.0, 88.0)


def test_valve_map_duty():
    """duty_build vs floatref duties (x 255) on the same u, r_b, r_d: 1/2 LSB of
    rounding plus < 1/256 from the floor of the fine duty with the error feedback
    reset; a carried error (|err| <= 256 fine units) adds up to 1 LSB more."""
    rng = np.random.default_rng(1002)
    fresh_f, carried_f, ref = [], [], []
    for _ in range(30000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        p = int(rng.integers(FC.reservoir_q8, sup + 1))
        r_b, r_d = fw_rates(p, sup)
        u = int(rng.integers(-r_d - 2000, r_b + 2001))
        fresh_f.append(duty_build(u, r_b, r_d, [0], 0))
        carried_f.append(duty_build(u, r_b, r_d, [int(rng.integers(-256, 257))], 0))
        ref.append(ref_duties(u / Q8 * BAR, r_b / Q8 * BAR, r_d / Q8 * BAR)[0] * DUTY)
    check("valve map duty, error feedback reset", ref, fresh_f, 0.5 + 1 / 256, 51.0)
    check("valve map duty, any carried error", ref, carried_f, 1.5 + 1 / 256, 44.0)


@st.composite
def operating_points(draw):
    """(P_hat, supply, r_b, r_d, u): P_hat in [reservoir, supply], u over its range,
    dense around the achievable interval [-r_d, r_b]."""
    sup = supply_q8(draw(st.integers(FC.min_demand_raw, 256)))
    p = draw(st.one_of(st.integers(FC.reservoir_q8, sup),
                       st.sampled_from([FC.reservoir_q8, FC.reservoir_q8 + 1, sup - 1, sup])))
    r_b, r_d = fw_rates(p, sup)
    u = draw(st.one_of(st.integers(-r_d, r_b), st.integers(-r_d - 300, r_b + 300),
                       st.integers(-FC.u_limit, FC.u_limit),
                       st.sampled_from([-FC.u_limit, -r_d - 1, -r_d, 0, r_b, r_b + 1,
                                        FC.u_limit])))
    return p, sup, r_b, r_d, u


def achieved(raw: float, r_b: int, r_d: int) -> float:
    """Mean rate over the period, d_b r_b - d_d r_d with d = raw/255 (Q8 bar/s)."""
    return raw / DUTY * r_b - (DUTY - raw) / DUTY * r_d


@settings(deadline=None, max_examples=400, derandomize=True)
@given(operating_points())
def test_valve_map_property(point):
    """Legal duty; achieved rate within one duty LSB's worth of u when achievable,
    at the achievable limit otherwise (error feedback reset)."""
    p, sup, r_b, r_d, u = point
    raw = duty_build(u, r_b, r_d, [0], 0)
    dump = DUTY - raw  # what controller.step commands with valve_hold False
    assert 0 <= raw <= DUTY and 0 <= dump <= DUTY and raw + dump == DUTY
    lsb = (r_b + r_d) / DUTY
    if -r_d <= u <= r_b:
        assert abs(achieved(raw, r_b, r_d) - u) <= lsb
    elif u > r_b:
        assert raw == DUTY and achieved(raw, r_b, r_d) == r_b
    else:
        assert raw == 0 and achieved(raw, r_b, r_d) == -r_d


@settings(deadline=None, max_examples=300, derandomize=True)
@given(operating_points())
def test_valve_map_error_feedback_mean(point):
    """Mean achieved rate over 256 cycles at constant P_hat and u.

    Achievable: sum_k raw_k 256 = N wanted + err_0 - err_N (the error feedback
    telescopes), with err_0 = 0 and |err_N| <= 128 fine units once the rounding
    has run (t - 256 round(t / 256) is in [-128, 127]); wanted is the floor of
    the exact fine duty (< 1 fine unit low). So the mean duty is within
    (1 + 128/256)/256 = 1.5/256 raw LSB of the exact duty, i.e. the mean rate
    within 1.5 (r_b + r_d)/255/256 of u: 2.7 x tighter than the 4 (r_b + r_d)/255/256
    asked for, which is asserted alongside. Saturated u: the mean is the limit."""
    p, sup, r_b, r_d, u = point
    err = [0]
    raws = [duty_build(u, r_b, r_d, err, 0) for _ in range(256)]
    assert all(0 <= r <= DUTY for r in raws)
    assert -256 <= err[0] <= 256
    mean = achieved(sum(raws) / 256, r_b, r_d)
    fine = (r_b + r_d) / DUTY / 256
    if -r_d <= u <= r_b:
        assert abs(mean - u) <= 1.5 * fine * (1 + 1e-12)
        assert abs(mean - u) <= 4 * fine
    else:
        assert mean == (r_b if u > r_b else -r_d)


def signed(pair) -> float:
    """d_b - d_d: the hold map's duty on one axis (one of them is 0)."""
    return pair[0] - pair[1]


def test_valve_map_hold_duty():
    """duties_hold vs floatref hold_duties (x 255) on the same u, r_b, r_d, as d_b - d_d:
    the same rounding as the complementary map (1/2 LSB plus the floor of the fine duty
    with the error feedback reset; a carried error adds up to 1 LSB)."""
    rng = np.random.default_rng(1003)
    fresh_f, carried_f, ref = [], [], []
    for _ in range(30000):
        sup = supply_q8(int(rng.integers(FC.min_demand_raw, 257)))
        p = int(rng.integers(FC.reservoir_q8, sup + 1))
        r_b, r_d = fw_rates(p, sup)
        u = int(rng.integers(-r_d - 2000, r_b + 2001))
        fresh_f.append(signed(duties_hold(u, r_b, r_d, [0], 0)))
        carried_f.append(signed(duties_hold(u, r_b, r_d, [int(rng.integers(-256, 257))], 0)))
        ref.append(signed(ref_hold_duties(u / Q8 * BAR, r_b / Q8 * BAR, r_d / Q8 * BAR)) * DUTY)
    check("valve map hold duty, error feedback reset", ref, fresh_f, 0.5 + 1 / 256, 51.0)
    check("valve map hold duty, any carried error", ref, carried_f, 1.5 + 1 / 256, 44.0)


def achieved_hold(pair, r_b: int, r_d: int) -> float:
    """Mean rate over the period of a hold-map pair, d_b r_b - d_d r_d (Q8 bar/s)."""
    return pair[0] / DUTY * r_b - pair[1] / DUTY * r_d


@settings(deadline=None, max_examples=400, derandomize=True)
@given(operating_points(), st.integers(-256, 256))
def test_valve_map_hold_property(point, err0):
    """Legal duties in 0..255, d_b d_d = 0 (one valve, hold for the rest), the valve
    on the side of u; achieved rate within one duty LSB of u when achievable (error
    reset), at the achievable limit otherwise; the carried error stays within 256."""
    p, sup, r_b, r_d, u = point
    for err in ([0], [err0]):
        b, d = duties_hold(u, r_b, r_d, err, 0)
        assert 0 <= b <= DUTY and 0 <= d <= DUTY and b * d == 0
        assert -256 <= err[0] <= 256
        assert d == 0 if u >= 0 else b == 0
    b, d = duties_hold(u, r_b, r_d, [0], 0)
    if u >= 0:
        lsb = r_b / DUTY
        if u <= r_b:
            assert abs(achieved_hold((b, d), r_b, r_d) - u) <= lsb
        else:
            assert (b, d) == (DUTY, 0)
    else:
        lsb = r_d / DUTY
        if -u <= r_d:
            assert abs(achieved_hold((b, d), r_b, r_d) - u) <= lsb
        else:
            assert (b, d) == (0, DUTY)
    if u == 0:
        assert (b, d) == (0, 0)  # no rate wanted: hold


@settings(deadline=None, max_examples=300, derandomize=True)
@given(operating_points())
def test_valve_map_hold_error_feedback_mean(point):
    """Mean achieved rate over 256 cycles at constant P_hat and u, hold map: on one side
    the error feedback telescopes as in the complementary map, so the mean duty is within
    1.5/256 raw LSB of the exact one, the mean rate within 1.5 r/255/256 of u
    (r = r_b or r_d, the open valve's rate). Saturated u: the mean is the limit."""
    p, sup, r_b, r_d, u = point
    err = [0]
    pairs = [duties_hold(u, r_b, r_d, err, 0) for _ in range(256)]
    assert all(0 <= b <= DUTY and 0 <= d <= DUTY and b * d == 0 for b, d in pairs)
    mean = sum(achieved_hold(pr, r_b, r_d) for pr in pairs) / 256
    r = r_b if u >= 0 else r_d
    if -r_d <= u <= r_b:
        assert abs(mean - u) <= 1.5 * r / DUTY / 256 * (1 + 1e-12) + 1e-9
    else:
        assert mean == pytest.approx(r_b if u > r_b else -r_d, rel=1e-12)


# -- the composed step: legal outputs for any raw input -----------------------------------------
raw_u16 = st.one_of(st.integers(0, 65535), st.sampled_from([0, 1, 4, 5, 6, 65535]))


@settings(deadline=None, max_examples=60, derandomize=True)
@given(st.lists(st.tuples(st.lists(raw_u16, min_size=2, max_size=2), raw_u16,
                          st.lists(st.integers(0, 32768), min_size=2, max_size=2),
                          st.integers(0, 256), st.sampled_from([15, 15, 15, 0, 1, 7, 14])),
                min_size=1, max_size=30))
def test_step_outputs_are_legal_for_any_raw_input(seq):
    fw = FixedOdafnc(FC)
    for k, (wheel, speed, ref, demand, valid) in enumerate(seq):
        out = fw.step(k, wheel, speed, ref, demand, valid)
        assert out.mode in (fmodes.STANDBY, fmodes.ACTIVE, fmodes.FAILSAFE)
        for ch in range(FC.channels):
            assert 0 <= out.duty_build[ch] <= DUTY and 0 <= out.duty_dump[ch] <= DUTY
            assert out.duty_build[ch] * out.duty_dump[ch] == 0  # hold map: one valve at a time
            assert -Q15 <= out.slip_q15[ch] < Q15
            assert abs(out.u_q8[ch]) <= FC.u_limit
            assert out.theta_norm_q8[ch] <= FC.m0 + 4
            assert FC.reservoir_q8 <= fw.p_hat[ch] <= FC.supply_q8
            if out.mode != fmodes.ACTIVE:  # de-energised: plain braking
                assert (out.duty_build[ch], out.duty_dump[ch]) == (DUTY, 0)
        if valid != fmodes.VALID_ALL:
            assert out.mode == fmodes.FAILSAFE and out.fault_reason != 0


@pytest.mark.parametrize("period, delays", [(0.005, (0.002, 0.002)), (0.001, (0.0025, 0.0013)),
                                            (0.002, (0.0, 0.004))])
def test_step_estimate_uses_the_commands_delay_periods_back(period, delays):
    """The controller's P_hat follows its own commands with the dead times: per valve the
    command m periods back and the one before it (delay = m T + r), from a test-side
    history of the outputs (de-energised before the first step)."""
    from dataclasses import replace

    fc = derive(replace(CAL, period=period, build_valve_delay=delays[0],
                        dump_valve_delay=delays[1]))
    assert fc.build_delay_periods == int(round(delays[0] / period * DUTY)) // DUTY
    fw = FixedOdafnc(fc)
    rng = np.random.default_rng(1101)
    hist = [(DUTY, 0)] * 8
    p = fc.reservoir_q8
    for k in range(400):
        speed = 2500
        slip = 0.2 + 0.1 * math.sin(k / 7.0) + float(rng.normal(0, 0.02))
        wheel = [round(speed * (1.0 - slip) / CAL.wheel_radius)] * 2
        demand = 256 if k % 150 < 140 else 0
        out = fw.step(k, wheel, speed, [6554, 6554], demand, fmodes.VALID_ALL)
        hist.insert(0, (out.duty_build[0], out.duty_dump[0]))
        mb, md = fc.build_delay_periods, fc.dump_delay_periods
        p = advance_q8(p, hist[mb + 1][0], hist[md + 1][1], hist[mb][0], hist[md][1],
                       supply_q8(demand), fc.reservoir_q8, fc.half_kt_build, fc.half_kt_dump,
                       fc.build_delay_duty, fc.dump_delay_duty)
        assert fw.p_hat[0] == p, f"step {k}"
