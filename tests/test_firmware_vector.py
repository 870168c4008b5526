"""The firmware's batched blocks equal the per-channel ones they replace in the step.

The step (ecu/firmware/controller.py) runs (29) by table lookup and (41), (36)-(37) and
(34) for every channel at once; each is checked here against the scalar block of the same
module (basis, control_q8, adapt, filter_update), which tests/test_firmware_blocks.py checks
against the float reference. The table is compared over its whole domain and beyond.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ecu.calibration import DEFAULT_CALIBRATION
from ecu.firmware.adaptation import adapt, adapt_rows
from ecu.firmware.calibration_q import derive
from ecu.firmware.control_law import control_acc_q8, control_q8, dot_rows
from ecu.firmware.controller import FixedOdafnc
from ecu.firmware.fuzzy_basis import (BasisBatch, BasisWork, basis, basis_rows,
                                      membership_table, normalised_memberships, set_inputs)


@pytest.mark.parametrize("sets", [5, 3, 4])
def test_membership_table_equals_the_scalar_code_everywhere(sets: int):
    fc = derive(replace(DEFAULT_CALIBRATION, sets_per_input=sets))
    w = BasisWork(fc.sets)
    out = np.zeros(fc.sets, dtype=np.int64)
    for centres, inv, (lo, hi) in ((fc.centres_1_t, fc.inv_sigma_1, fc.clamp_1),
                                   (fc.centres_2_t, fc.inv_sigma_2, fc.clamp_2)):
        table, first, last = membership_table(centres, inv, lo, hi, fc.exp_lut_t)
        assert lo <= first < 0 < last <= hi and len(table) == last - first + 1
        xs = np.unique(np.concatenate([np.arange(first - 3, last + 4, 7),  # the table, sampled
                                       np.arange(first - 40, first + 40),
                                       np.arange(last - 40, last + 40),
                                       np.arange(-40, 40), [lo - 5, lo, hi, hi + 5]]))
        for x in xs.tolist():
            normalised_memberships(x, centres, inv, lo, hi, fc.exp_lut_t, w, out)
            row = table[min(max(x, first), last) - first]
            assert (row == out).all(), x


def test_basis_rows_equal_basis_per_channel():
    fc = derive()
    b = BasisBatch(fc, 2)
    w = BasisWork(fc.sets)
    rng = np.random.default_rng(5)
    for _ in range(2000):
        x = [int(v) for v in rng.integers(-80000, 80000, 4)]
        set_inputs(b, 0, x[0], x[1])
        set_inputs(b, 1, x[2], x[3])
        varphi = basis_rows(b)
        assert (varphi[0] == basis(x[0], x[1], fc, w)).all()
        assert (varphi[1] == basis(x[2], x[3], fc, w)).all()


def test_dot_rows_and_control_equal_control_q8():
    fc = derive()
    rng = np.random.default_rng(6)
    h = fc.rules
    theta = rng.integers(-fc.m0 // 8, fc.m0 // 8, (2, h)).astype(np.int64)
    varphi = rng.integers(0, 1 << 12, (2, h)).astype(np.int64)
    acc = np.zeros((2, 1, 1), dtype=np.int64)
    dot_rows(theta.reshape(2, 1, h), varphi.reshape(2, h, 1), acc)
    for ch in range(2):
        assert control_acc_q8(int(acc[ch, 0, 0]), 77, fc.u_limit) == \
            control_q8(theta[ch], varphi[ch], 77, fc.u_limit)


@pytest.mark.parametrize("odd, table", [(0.0, 0.0), (3000.0, 0.0), (0.0, 1e4), (3000.0, 1e4)])
def test_adapt_rows_equal_adapt_per_channel_on_and_off_the_ball(odd: float, table: float):
    """Random theta inside, on and outside the ball, with e_tilde of both signs; the odd
    and the table-gain terms of the extension off and on."""
    fc = derive(replace(DEFAULT_CALIBRATION, odd_ratio=odd, table_ratio=table,
                        theta0_scale=0.0 if odd else 1.0))
    assert (fc.odd_gain > 0) == (odd > 0) and (fc.table_gain > 0) == (table > 0)
    ctl = FixedOdafnc(fc)
    n, h = fc.channels, fc.rules
    rng = np.random.default_rng(7)
    rate1, tmp1 = np.zeros(h, dtype=np.int64), np.zeros(h, dtype=np.int64)
    cases = 0
    for k in range(600):
        scale = (fc.m0 // 5, fc.m0 // 2, fc.m0)[k % 3]
        theta0 = rng.integers(-scale, scale, (n, h)).astype(np.int64)
        if k % 7 == 0:  # exactly on the ball: norm^2 == m0^2 (the projection branch)
            theta0[:] = 0
            theta0[:, h // 2] = fc.m0
        psi0 = rng.integers(0, 1 << 15, (n, h)).astype(np.int64)
        e_t = [int(v) for v in rng.integers(-(1 << 16), 1 << 16, n)]
        ctl.theta[:] = theta0
        ctl.norm2[:, 0, 0] = [int(np.dot(row, row)) for row in theta0]  # as the step keeps it
        ctl.psi[:] = psi0
        for ch in range(n):
            ctl.e_gain[ch, 0, 0] = e_t[ch] * fc.adapt_gain
            ctl.e_odd[ch] = e_t[ch] * fc.odd_gain
            ctl.e_table[ch] = e_t[ch] * fc.table_gain
        norms = [0] * n
        adapt_rows(ctl.theta, ctl.e_gain, fc.adapt_shift, fc.m0, ctl.rate2, ctl.norm2,
                   ctl.adapt_views, ctl.psi_rev_rows, ctl.e_odd if fc.odd_gain else None, norms,
                   ctl.table, ctl.e_table if fc.table_gain else None)
        for ch in range(n):
            th = theta0[ch].copy()
            psi = psi0[ch].copy()
            norm = adapt(th, e_t[ch], psi, fc.adapt_gain, fc.adapt_shift, fc.m0, rate1, tmp1,
                         psi[::-1], fc.odd_gain, fc.table_q15, fc.table_gain)
            assert norm == norms[ch]
            assert (th == ctl.theta[ch]).all()
            cases += int(np.dot(theta0[ch], theta0[ch])) >= fc.m0 * fc.m0
    assert cases > 50  # the projection and the scaling back were exercised
