"""Adaptive law (36) with projection (37), firmware (the sign of the paper's
condition corrected as in ecu/floatref/adaptation.py).

    d theta = T gamma e_tilde_1 (phi + r_odd phi_odd + r_tab (t^T phi) t)
            = (T gamma / b1) e_tilde_1 psi + (T gamma r_odd / (2 b1)) e_tilde_1 (psi - psi_rev)
              + (T gamma r_tab / b1) e_tilde_1 (t^T psi) t
    psi = b1 phi, psi_rev = psi in reverse rule order (the mirror rules), t the unit
    vector of the nominal rule table (Q15); r_odd = r_tab = 0 (odd_gain = table_gain = 0)
    is the paper's law, the extensions as in the float reference.
    projected when ||theta|| >= m0 and the update points outward, then
    scaled back onto ||theta|| <= m0.

| paper     | code        | unit  | format              |
|-----------|-------------|-------|---------------------|
| theta     | theta       | bar/s | Q8, int64 array (h) |
| e_tilde_1 | e_tilde_q15 | -     | Q15, |.| <= 2^16   |
| phi       | psi / b1    | s     | psi in Q15          |
| gamma T/b1| gain, shift | bar/s per unit | gain / 2^(shift-30) in Q8 per Q30 |
| gamma T r_odd/(2 b1) | odd_gain | bar/s per unit | same scale as gain |
| gamma T r_tab/b1 | table_gain | bar/s per unit | same scale as gain |
| t         | table_q15   | -     | Q15, |t_i| <= 1 (unit vector) |
| m_0       | m0          | bar/s | Q8                  |

Scaling and overflow: gain, odd_gain < 2^30 with 30 <= shift <= 40
(calibration_q.derive picks the largest such shift, or refuses the gains),
e_tilde * gain < 2^16 * 2^30 = 2^46; times psi <= 2^15: below 2^61; the odd
term likewise (|psi - psi_rev| <= 2^15), so their sum is below 2^62 in int64,
then rounded and shifted right by `shift` (40 for the paper's gamma: Q30 x
2^10 -> Q8; 30 with odd_ratio 3000), so |rate| < 2^32. The table term is one
scalar, a = (e_tilde * table_gain * t^T psi) >> shift with t^T psi in Q30 (a
Python int: table_gain has the gain's scale and needs no bound of its own), in Q8
bar/s x 2^15 per unit of t, clamped to +-2^45 (never reached: 4e6 bar/s per period),
then added as (a t_i + 2^29) >> 30: at most 2^30 per entry (|t_i| <= 2^15), so
|rate| < 2^32 + 2^30. ||theta||^2:
|theta_i| <= m0 < 2^27 (m0 is 1.5 x the nominal table's norm: 1.57e7 at
h = 25, 5.6e7 at h = 441; a theta(0) outside the ball, theta0_scale >
m0_factor, is scaled onto it in the first step, theta0_scale <= 10 keeping
|theta_i| < 2^26 and the sums in int64), so ||theta||^2 <= m0^2 < 2^54 and
int64 holds the dot product. The projection factor outward/||theta||^2 is
formed in Q30 as a Python int; theta * f >> 30 is bounded by |rate| 2^30 < 2^62.
The scaling onto the ball uses s = (m0 << 30) // isqrt(||theta||^2) <= 2^30,
rounded; when that leaves ||theta|| a hair above m0, a second scaling with
(m0 << 30) // (isqrt + 1), truncated toward zero, so ||theta||^2 <= m0^2 holds
exactly afterwards (|theta_i| s <= ||theta|| (m0 << 30) // isqrt(||theta||^2) is
below m0 2^30 (1 + 1/isqrt) < 2^58, for any theta whose ||theta||^2 int64 holds).

||theta + rate||^2 after the update: the per-entry bounds above do not bound it
(h entries of 2^32 would not fit), but the norms do. varphi is a product of two
normalised memberships, so sum(varphi) <= 2^15, and psi, its filter, stays >= 0
with sum(psi) <= 2^15 + h / (2 (1 - a)) (the filter's rounding, at most 1/2 per entry
and period; 2.8 h at the default b1): ||psi|| <= 1 + h / (2 (1 - a)) / 2^15 in Q15
units, ||psi - psi_rev|| <= sqrt(2) ||psi|| (psi . psi_rev >= 0), |t^T psi| <= ||psi||.
One period therefore moves theta by at most 2 ||psi|| (gain + sqrt(2) odd_gain) /
2^(shift - 30) plus the table term (at most 2 ||psi|| table_gain / 2^(shift - 30), and
at most its clamp, 2^30) plus 2 sqrt(h) of rounding, in Q8 (|e_tilde| <= 2^16: 2 in Q15
units; the projection only shortens the step): calibration_q.one_period_move_q8.
ecu/settings.py refuses a calibration for which that, added to max(m0, ||theta(0)||),
squares to 2^63 or more. The shift rule alone let such gains through: odd_ratio 65000
passes it, and its worst period carries ||theta||^2 past 2^63
(tests/test_adaptation_targets.py, which also checks the bound against the worst period
of the accepted calibrations).
"""
from __future__ import annotations

import numpy as np

from ecu.firmware.operands import ROUND_Q30, SHIFT_Q30
from ecu.firmware.satmath import isqrt_nonneg

TABLE_CLAMP = 1 << 45  # |a| of the table term (Q8 bar/s x 2^15 per unit of t): int64 bound


def adapt(theta: np.ndarray, e_tilde_q15: int, psi: np.ndarray, gain: int, shift: int, m0: int,
          rate: np.ndarray, tmp: np.ndarray, psi_rev: np.ndarray | None = None,
          odd_gain: int = 0, table_q15: np.ndarray | None = None, table_gain: int = 0) -> int:
    """One period of (36)-(37) in place on theta; returns ||theta|| (Q8 bar/s).

    psi_rev: a reversed view of psi (made at init), used when odd_gain != 0;
    table_q15: the nominal table's unit vector, used when table_gain != 0."""
    np.multiply(psi, e_tilde_q15 * gain, out=rate)
    if odd_gain and psi_rev is not None:  # the odd-part term of the extension
        np.subtract(psi, psi_rev, out=tmp)
        np.multiply(tmp, e_tilde_q15 * odd_gain, out=tmp)
        np.add(rate, tmp, out=rate)
    np.add(rate, 1 << (shift - 1), out=rate)  # round to nearest, not down: no drift
    np.right_shift(rate, shift, out=rate)
    if table_gain and table_q15 is not None:  # the table-gain term, along t (Q15)
        # a: Q8 bar/s x 2^15 per unit of t; t^T psi in Q30; a Python int until clamped
        a = (e_tilde_q15 * table_gain * int(np.dot(table_q15, psi))) >> shift
        a = -TABLE_CLAMP if a < -TABLE_CLAMP else TABLE_CLAMP if a > TABLE_CLAMP else a
        np.multiply(table_q15, a, out=tmp)  # |a t_i| <= 2^45 x 2^15 = 2^60
        np.add(tmp, 1 << 29, out=tmp)  # rounded, Q8 bar/s
        np.right_shift(tmp, 30, out=tmp)
        np.add(rate, tmp, out=rate)
    norm2 = int(np.dot(theta, theta))
    m0_2 = m0 * m0
    if norm2 >= m0_2:
        outward = int(np.dot(theta, rate))
        if outward > 0:  # (37): remove the outward component
            f_q30 = (outward << 30) // norm2
            np.multiply(theta, f_q30, out=tmp)
            np.right_shift(tmp, 30, out=tmp)
            np.subtract(rate, tmp, out=rate)
    np.add(theta, rate, out=theta)
    norm2 = int(np.dot(theta, theta))
    if norm2 > m0_2:  # back onto the ball: ||theta|| <= m0 holds exactly
        # rounded scaling first; if rounding left it a hair outside, shrink again
        # with s < m0/||theta|| truncated toward zero, which cannot end outside
        s_q30 = (m0 << 30) // isqrt_nonneg(norm2)
        np.multiply(theta, s_q30, out=theta)
        np.add(theta, 1 << 29, out=theta)
        np.right_shift(theta, 30, out=theta)
        norm2 = int(np.dot(theta, theta))
        if norm2 > m0_2:
            s_q30 = (m0 << 30) // (isqrt_nonneg(norm2) + 1)
            np.multiply(theta, s_q30, out=theta)
            np.absolute(theta, out=tmp)
            np.right_shift(tmp, 30, out=tmp)
            np.sign(theta, out=theta)
            np.multiply(theta, tmp, out=theta)
            norm2 = int(np.dot(theta, theta))
    return isqrt_nonneg(norm2)


def adapt_rows(theta: np.ndarray, e_gain: np.ndarray, shift: int, m0: int, rate: np.ndarray,
               norm2: np.ndarray, views, psi_rev_rows=None, e_odd=None, out: list | None = None,
               table=None, e_table=None) -> None:
    """(36)-(37) for every channel at once, in place on theta (n, h); ||theta|| per channel
    (Q8 bar/s) into `out`. Row by row the same integer operations as adapt()
    (tests/test_firmware_vector.py checks it).

    e_gain: (n, 1, 1) buffer of e_tilde_q15 * gain per channel (multiplied in by a batched
    matmul: numpy 2's broadcasting of a column buffers the whole array); e_odd: a list of
    e_tilde_q15 * odd_gain per channel (None: no odd term), with psi_rev_rows the reversed
    rows of psi; norm2: an (n, 1, 1) buffer holding ||theta||^2 per channel on entry and
    the new theta's on return (the caller keeps it between calls and sets it with theta:
    FixedOdafnc.reset); views (made at init): (theta3 (n, 1, h),
    theta_t3 (n, h, 1), psi3 (n, 1, h), rate3 (n, 1, h), and the rows of rate, theta, tmp
    and psi); dots: an (n, 1, 1) buffer for the rare branches' dot products (a batched
    matmul: np.dot of int64 vectors allocates a 5 kB temporary), an (n, 1, h) scratch view,
    an (n, 1, 1) buffer for the scaling onto the ball, and 2^(shift-1) and shift as
    operands (ecu/firmware/operands.py); table: (table_q15 as an
    (h, 1) column and a (1, 1, h) row view, an (n, 1, 1) buffer for the clamped a per
    channel) and e_table: e_tilde_q15 *
    table_gain per channel (Python ints), the table-gain term as in adapt() (None: no table
    term), its a t_i formed for every channel by one batched matmul."""
    (theta3, theta_t3, psi3, rate3, rate_t3, dots, rate_rows, theta_rows, tmp_rows, psi_rows,
     tmp3, scale3, round_op, shift_op) = views
    np.matmul(e_gain, psi3, out=rate3)  # e_tilde gain psi: Q15 x Q30 gain
    n = len(theta_rows)
    if e_odd is not None and psi_rev_rows is not None:  # the odd-part term of the extension
        for ch in range(n):
            tp = tmp_rows[ch]
            np.subtract(psi_rows[ch], psi_rev_rows[ch], out=tp)
            np.multiply(tp, e_odd[ch], out=tp)
            np.add(rate_rows[ch], tp, out=rate_rows[ch])
    np.add(rate, round_op, out=rate)  # + 2^(shift-1): round to nearest, not down: no drift
    np.right_shift(rate, shift_op, out=rate)  # >> shift: Q8 bar/s
    if table is not None and e_table is not None:  # the table-gain term, along t (Q15)
        table_col, table_row3, a3 = table
        np.matmul(psi3, table_col, out=dots)  # t^T psi per channel, Q30
        for ch in range(n):
            a = (e_table[ch] * dots.item(ch)) >> shift  # as adapt(): a Python int
            a3[ch, 0, 0] = -TABLE_CLAMP if a < -TABLE_CLAMP else TABLE_CLAMP if a > TABLE_CLAMP else a
        np.matmul(a3, table_row3, out=tmp3)  # a t_i for every channel at once: <= 2^60
        np.add(tmp3, ROUND_Q30, out=tmp3)  # rounded, Q8 bar/s
        np.right_shift(tmp3, SHIFT_Q30, out=tmp3)
        np.add(rate3, tmp3, out=rate3)
    m0_2 = m0 * m0  # norm2: ||theta||^2 per channel on entry (Q16), the last call's
    projected = False
    for ch in range(n):
        if norm2.item(ch) >= m0_2:  # (37): remove the outward component
            th, rt, tp = theta_rows[ch], rate_rows[ch], tmp_rows[ch]
            if not projected:  # theta^T rate of every channel, once
                np.matmul(theta3, rate_t3, out=dots)
                projected = True
            outward = dots.item(ch)
            if outward > 0:
                f_q30 = (outward << 30) // norm2.item(ch)
                np.multiply(th, f_q30, out=tp)
                np.right_shift(tp, SHIFT_Q30, out=tp)
                np.subtract(rt, tp, out=rt)
    np.add(theta, rate, out=theta)
    np.matmul(theta3, theta_t3, out=norm2)
    # back onto the ball, as adapt(), every channel in one set of calls: a channel inside
    # the ball gets s = 2^30, for which both scalings below are exactly the identity
    # ((theta 2^30 + 2^29) >> 30 = theta; sign(theta) (|theta 2^30| >> 30) = theta)
    if _ball_scales(norm2, scale3, m0, m0_2, 0):  # rounded: s = m0 / ||theta|| in Q30
        np.matmul(scale3, theta3, out=tmp3)  # |theta_i s| < 2^58 (module docstring)
        np.add(tmp3, ROUND_Q30, out=tmp3)
        np.right_shift(tmp3, SHIFT_Q30, out=theta3)
        np.matmul(theta3, theta_t3, out=norm2)
        if _ball_scales(norm2, scale3, m0, m0_2, 1):  # a hair outside: truncated toward 0
            np.matmul(scale3, theta3, out=tmp3)
            np.sign(theta, out=theta)
            np.absolute(tmp3, out=tmp3)
            np.right_shift(tmp3, SHIFT_Q30, out=tmp3)
            np.multiply(theta3, tmp3, out=theta3)
            np.matmul(theta3, theta_t3, out=norm2)
    for ch in range(n):
        out[ch] = isqrt_nonneg(norm2.item(ch))


def _ball_scales(norm2: np.ndarray, scale3: np.ndarray, m0: int, m0_2: int, extra: int) -> bool:
    """Per channel into scale3 (n, 1, 1): (m0 << 30) // (isqrt(||theta||^2) + extra) (Q30,
    at most 2^30) where ||theta||^2 > m0^2, else 2^30 (no change); True if any was outside."""
    outside = False
    for ch in range(len(scale3)):
        n2 = norm2.item(ch)
        if n2 > m0_2:
            scale3[ch, 0, 0] = (m0 << 30) // (isqrt_nonneg(n2) + extra)
            outside = True
        else:
            scale3[ch, 0, 0] = 1 << 30
    return outside
