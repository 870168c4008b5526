"""Fuzzy basis (28)-(29) and the filtered basis (34), firmware.

Memberships are Gaussian, mu_a(x) = exp(-z_a^2/2) with z_a = |x - c_a| / sigma.
Only their ratios matter in (29), so each is computed relative to the nearest
set: e_a = exp(-(z_a^2 - z_min^2)/2), from a Q15 table of exp(-r) in steps of
1/64 for r < 16 (0 beyond), linearly interpolated with rounding (measured
error 1.6 LSB at most, tests/test_firmware_blocks.py). The nearest set always has e = 1,
so the sum is never 0 and far inputs keep their exact limit (the outer rule).

Normalisation (29) in integers. The rules are the full grid of the two
inputs' sets, so sum_ab mu_a mu_b = (sum_a mu_a)(sum_b mu_b) and
varphi_ab = n1_a n2_b with n_a = e_a / sum e: each input is normalised
(n = (e << 15) // sum, Q15), then the outer product is shifted back to Q15.
The truncations make sum varphi slightly below 1 (at most 2 sets + h LSB).

| paper   | code          | unit | range        | format                 |
|---------|---------------|------|--------------|------------------------|
| e_hat_1 | x (input 1)   | -    | clamped to 64 sigma beyond the outer centres | Q15 |
| e_hat_2 | x (input 2)   | 1/s  | likewise     | Q10                    |
| z^2     | w.mu (first)  | -    | < 2^38       | Q26, Python ints       |
| mu / mu_nearest | w.mu  | -    | (0, 1]       | Q15, Python ints       |
| varphi  | varphi        | -    | [0, 1]       | Q15, int64 (h)         |
| b1 phi  | psi           | -    | [0, 1]       | Q15, int64 (h)         |

Scaling and overflow: z_q13 = (|x - c| * inv_sigma) >> 16 with |x - c| <
2^22 and inv_sigma < 2^24: below 2^46; after the clamp z < 2^19 (Q13 of 64),
z^2 < 2^38. r = (z^2 - z_min^2) >> 1 in Q26; index r >> 20, interpolation
weight (r >> 12) & 255, (delta * w + 128) >> 8 with |delta| < 2^15. The
normalisation e << 15 < 2^31 over a sum >= 2^15. Outer product n1 n2 < 2^30,
shifted by 15. Filter: psi[k+1] = (a psi + (2^15 - a) varphi + 2^14) >> 15
with a = exp(-b1 T) in Q15; every term < 2^30.
"""
from __future__ import annotations

import numpy as np

from ecu.firmware.operands import ROUND_Q15, SHIFT_Q15, operand
from ecu.firmware.qformat import Q15, Q15_SHIFT
from ecu.firmware.satmath import sat
EXP_LUT_ENTRIES = 16 * 64  # exp(-r) tabulated for r in [0, 16) in steps of 1/64
EXP_INDEX_SHIFT = 20  # Q26 -> steps of 1/64
EXP_FRAC_SHIFT = 12  # the 8 bits below the index


class BasisWork:
    """Buffers for one evaluation of the basis, allocated once (init)."""

    def __init__(self, sets: int) -> None:
        self.n1 = np.zeros(sets, dtype=np.int64)
        self.n2 = np.zeros(sets, dtype=np.int64)
        self.mu = [0] * sets  # Python ints: z^2, then the relative memberships
        self.varphi = np.zeros(sets * sets, dtype=np.int64)
        self.varphi_grid = self.varphi.reshape(sets, sets)  # a view, made once
        self.n1_col = self.n1.reshape(sets, 1)  # views for the outer product, made once
        self.n2_row = self.n2.reshape(1, sets)


def exp_neg(r_q26: int, lut) -> int:
    """exp(-r) in Q15 for r >= 0 in Q26: LUT in steps of 1/64, rounded linear interpolation."""
    j = r_q26 >> EXP_INDEX_SHIFT
    if j >= EXP_LUT_ENTRIES:
        return 0
    a = lut[j]
    return a + (((lut[j + 1] - a) * ((r_q26 >> EXP_FRAC_SHIFT) & 255) + 128) >> 8)


def normalised_memberships(x: int, centres, inv_sigma: int, lo: int, hi: int, lut,
                           w: BasisWork, out: np.ndarray) -> None:
    """mu_a(x) / sum_a mu_a(x) in Q15 into `out`, for one input (centres, lut: tuples).

    Relative to the nearest set: mu_a / sum mu = e_a / sum e with
    e_a = exp(-(z_a^2 - z_min^2)/2), so the nearest set has e = 1 (32768) and
    the normalisation is accurate however far x lies from the centres."""
    x = sat(x, lo, hi)
    zz = w.mu
    q_min = -1
    for i, c in enumerate(centres):
        d = x - c if x >= c else c - x
        z = (d * inv_sigma) >> 16  # z = |x - c| / sigma in Q13
        q = z * z  # z^2 in Q26
        zz[i] = q
        if q_min < 0 or q < q_min:
            q_min = q
    total = 0
    for i, q in enumerate(zz):
        r = (q - q_min) >> 1  # exp_neg(r, lut), inlined: this loop is the step's hottest
        j = r >> EXP_INDEX_SHIFT
        if j >= EXP_LUT_ENTRIES:
            m = 0
        else:
            a = lut[j]
            m = a + (((lut[j + 1] - a) * ((r >> EXP_FRAC_SHIFT) & 255) + 128) >> 8)
        zz[i] = m
        total += m
    # (29), one input: n = (e << 15) // sum e
    for i, m in enumerate(zz):
        out[i] = (m << Q15_SHIFT) // total


def basis(x1_q15: int, x2_q10: int, fc, w: BasisWork) -> np.ndarray:
    """Eq. (29): varphi(e_hat) in Q15 into w.varphi (returned)."""
    normalised_memberships(x1_q15, fc.centres_1_t, fc.inv_sigma_1, fc.clamp_1[0], fc.clamp_1[1],
                           fc.exp_lut_t, w, w.n1)
    normalised_memberships(x2_q10, fc.centres_2_t, fc.inv_sigma_2, fc.clamp_2[0], fc.clamp_2[1],
                           fc.exp_lut_t, w, w.n2)
    # product inference (28): varphi_ab = n1_a n2_b, as a (sets x 1) @ (1 x sets) product
    # (exact in int64; np.multiply.outer with out= allocates an h-sized buffer per call)
    np.matmul(w.n1_col, w.n2_row, out=w.varphi_grid)
    np.right_shift(w.varphi, SHIFT_Q15, out=w.varphi)
    return w.varphi


def filter_weights(a_q15: int) -> tuple:
    """The weights (a, 1 - a) of (34) in Q15 as numpy operands (init time: allocates)."""
    return operand(a_q15), operand(Q15 - a_q15)


def filter_update(psi: np.ndarray, varphi: np.ndarray, weights: tuple, tmp: np.ndarray) -> None:
    """Eq. (34): psi = b1 L^-1(s)[varphi] one period on, in place (Q15):
    psi = (a psi + (1 - a) varphi + 2^14) >> 15, weights = filter_weights(a_q15)."""
    a, b = weights
    np.multiply(psi, a, out=psi)
    np.multiply(varphi, b, out=tmp)
    np.add(psi, tmp, out=psi)
    np.add(psi, ROUND_Q15, out=psi)
    np.right_shift(psi, SHIFT_Q15, out=psi)


# -- both channels in one set of numpy calls: (29) by table lookup ------------------------
#
# normalised_memberships is an integer function of one clamped integer input, so it is
# tabulated once at init over the whole clamp range [lo, hi], evaluated there with the same
# integer operations in int64 (every intermediate is below 2^46, see the module docstring),
# and the constant runs at both ends are trimmed: beyond the table the function equals its
# edge row, so looking up sat(x, first, last) is bit-exact for every x
# (tests/test_firmware_vector.py compares it with the scalar code over the whole range).
TABLE_CHUNK = 1 << 14  # rows evaluated per numpy pass at init (bounds the init memory)
_TABLES: dict = {}  # init-time cache: one table per (centres, inv_sigma, lo, hi, lut)


def _memberships_block(x: np.ndarray, centres: np.ndarray, inv_sigma: int, lut: np.ndarray
                       ) -> np.ndarray:
    """normalised_memberships for every x of a block (init time: allocates), Q15 rows."""
    d = np.abs(x[:, None] - centres[None, :])
    z = (d * inv_sigma) >> 16  # Q13
    q = z * z  # Q26
    r = (q - q.min(axis=1, keepdims=True)) >> 1
    j = np.minimum(r >> EXP_INDEX_SHIFT, EXP_LUT_ENTRIES)  # lut[1024] = lut[1025] = 0
    a = lut[j]
    m = a + (((lut[j + 1] - a) * ((r >> EXP_FRAC_SHIFT) & 255) + 128) >> 8)
    return (m << Q15_SHIFT) // m.sum(axis=1, keepdims=True)


def _varying_window(centres, inv_sigma: int, lo: int, hi: int) -> tuple[int, int]:
    """[lo_w, hi_w] within [lo, hi] outside which normalised_memberships is constant.

    Beyond the outer centre c_l (nearest set) by d: for any other set a, z_a - z_l >=
    floor(s inv_sigma / 2^16) = g (floor(A) - floor(B) >= floor(A - B), s the smallest
    spacing), so r_a = (z_a^2 - z_l^2) >> 1 >= g z_l, and once z_l >= 2^30 / g every other
    set has r_a >> 20 >= 1024: membership 0, the nearest 32768, the row constant."""
    cs = sorted(centres)
    if len(cs) < 2:
        return lo, hi
    s = min(b - a for a, b in zip(cs, cs[1:]))
    g = (s * inv_sigma) >> 16
    if g < 1:
        return lo, hi
    z_needed = -(-(1 << 30) // g)
    d = -(-(z_needed << 16) // inv_sigma)  # the smallest d with (d inv_sigma) >> 16 >= z_needed
    return max(lo, cs[0] - d - 1), min(hi, cs[-1] + d + 1)


def membership_table(centres, inv_sigma: int, lo: int, hi: int, lut) -> tuple:
    """(table, first, last): row x - first is normalised_memberships(sat(x, first, last)) in
    Q15 for every integer x (init time, cached; int64, rows of len(centres))."""
    key = (tuple(centres), inv_sigma, lo, hi, tuple(lut))
    hit = _TABLES.get(key)
    if hit is not None:
        return hit
    c = np.asarray(centres, dtype=np.int64)
    lut_a = np.asarray(lut, dtype=np.int64)
    lo_w, hi_w = _varying_window(centres, inv_sigma, lo, hi)
    # centres symmetric about 0 (the calibration's, ecu/floatref/fuzzy_basis.centres): the
    # row of -x is the row of x reversed (|-x - c_a| = |x - c_(S-1-a)|), so half is computed
    mirror = bool(np.array_equal(c, -c[::-1])) and lo_w == -hi_w and hi_w > 0
    start = 0 if mirror else lo_w
    blocks = [_memberships_block(np.arange(s, min(s + TABLE_CHUNK, hi_w + 1), dtype=np.int64),
                                 c, inv_sigma, lut_a) for s in range(start, hi_w + 1, TABLE_CHUNK)]
    full = np.concatenate(blocks)
    if mirror:  # rows -hi_w .. -1 are rows hi_w .. 1 with the sets reversed
        full = np.concatenate((full[:0:-1, ::-1], full))
    changes = np.flatnonzero(np.any(full[1:] != full[:-1], axis=1))
    first = int(changes[0]) if len(changes) else 0  # rows first.. differ from the row before
    last = int(changes[-1]) + 1 if len(changes) else 0
    table = np.ascontiguousarray(full[first:last + 1])
    hit = _TABLES[key] = (table, lo_w + first, lo_w + last)
    return hit


class BasisBatch:
    """Tables and buffers of (29) for `channels` channels at once, allocated once (init).

    Rows 0..n-1 of `nn` are n1 (input 1) of each channel, rows n..2n-1 n2 (input 2);
    `idx` holds the table rows to take; `varphi` is (n, h), one channel a row."""

    def __init__(self, fc, channels: int) -> None:
        sets = fc.sets
        t1, self.lo1, self.hi1 = membership_table(fc.centres_1_t, fc.inv_sigma_1, fc.clamp_1[0],
                                                  fc.clamp_1[1], fc.exp_lut_t)
        t2, self.lo2, self.hi2 = membership_table(fc.centres_2_t, fc.inv_sigma_2, fc.clamp_2[0],
                                                  fc.clamp_2[1], fc.exp_lut_t)
        self.table = np.concatenate((t1, t2))  # one table: one np.take for both inputs
        self.base2 = len(t1)  # first row of input 2's part
        self.channels = channels
        self.idx = np.zeros(2 * channels, dtype=np.int64)
        self.nn = np.zeros((2 * channels, sets), dtype=np.int64)
        self.varphi = np.zeros((channels, sets * sets), dtype=np.int64)
        # views for the batched outer product, made once
        self.n1_cols = self.nn[:channels].reshape(channels, sets, 1)
        self.n2_rows = self.nn[channels:].reshape(channels, 1, sets)
        self.varphi_grids = self.varphi.reshape(channels, sets, sets)
        self.varphi_cols = self.varphi.reshape(channels, sets * sets, 1)
        self.varphi_rows = [self.varphi[i] for i in range(channels)]


def set_inputs(b: BasisBatch, ch: int, x1_q15: int, x2_q10: int) -> None:
    """Channel ch's inputs e_hat_1 (Q15), e_hat_2 (Q10) of (29) as table rows into b.idx."""
    b.idx[ch] = (b.lo1 if x1_q15 < b.lo1 else b.hi1 if x1_q15 > b.hi1 else x1_q15) - b.lo1
    b.idx[b.channels + ch] = (b.base2 - b.lo2
                              + (b.lo2 if x2_q10 < b.lo2 else b.hi2 if x2_q10 > b.hi2 else x2_q10))


def basis_rows(b: BasisBatch) -> np.ndarray:
    """Eq. (29) for every channel at once, from the inputs set_inputs put into b: varphi
    (n, h) in Q15, equal row by row to basis() (returned: b.varphi)."""
    b.table.take(b.idx, axis=0, out=b.nn, mode="clip")  # n_a, Q15 (29), both inputs
    np.matmul(b.n1_cols, b.n2_rows, out=b.varphi_grids)  # (28): n1_a n2_b, Q30
    np.right_shift(b.varphi, SHIFT_Q15, out=b.varphi)  # Q15
    return b.varphi
