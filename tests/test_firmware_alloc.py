"""The firmware step is allocation-free (STYLE.md, "Allocation-free in Python means").

Proof with tracemalloc, which sees every Python object and every numpy data
buffer. The controller is built for h = 9 and h = 441 rules (and h = 2025,
where a buffer of the rule vector's size would stand out five times more
clearly), warmed up, and then run for STEPS cycles on a precomputed input
sequence that keeps it ACTIVE and drives it through all its paths: slip
around the reference with large errors now and then (a locked wheel, a
spinning wheel, bursts of slip jumping between -1 and +1) so that theta
reaches the ball ||theta|| = m0 and is scaled back onto it, the slip
saturates, the build and the dump duty saturate at 255, and both valves hold
(the hold valve map, issue 9).

(a) Nothing is retained: the traced memory after STEPS cycles equals the one
    before, up to RETAINED_SLACK. The state holds Python ints (observer state,
    p_hat, the carried valve error and the output lists), and a new int can
    be a few bytes bigger or smaller than the one it replaces (28 bytes up to
    2^30, 32 bytes up to 2^60); a few dozen ints of state, plus the test's own
    counters (ints above 256 are objects: ~30 bytes each), give a few hundred
    bytes (measured 160-480), and that is all the slack covers.
(b) The peak does not grow with the rule count: what a cycle allocates and
    frees again (measured ~6.1 kB for every h, most of it numpy's internal
    temporaries of np.dot on int64, ~5.4 kB a call whatever the length; plus
    numpy scalars, Python ints, argument tuples) is the same for every h;
    a temporary the size of a rule vector would show as a difference of at
    least 8 h bytes, so the peaks of the h = 441 and h = 9 controllers must
    differ by less than the size of one h = 441 rule vector.

The h = 2025 case is there because the h = 441 vs h = 9 comparison alone is
not sharp: np.multiply.outer(n1, n2, out=grid), which the basis used, runs a
buffered iterator that allocates ~16 bytes per rule each call even with out=
(h = 441: peak 8.9 kB against 6.3 kB at h = 9, a difference of 2.7 kB, under
the 3.5 kB rule vector; h = 2025: 34 kB). The basis now forms the outer product
with np.matmul of a (sets x 1) and a (1 x sets) view: no h-sized buffer.

The measurement loop iterates over a list sliced before tracing (a slice taken
inside the loop would itself allocate a list), and the cyclic garbage
collector is off while tracing: the step makes no reference cycles, so
nothing is lost, and cyclic garbage, if the step made any, would then show
up as retained memory instead of being freed at an arbitrary moment.
"""
from __future__ import annotations

import gc
import math
import tracemalloc
from dataclasses import replace

import numpy as np
import pytest

from ecu.firmware import mode as modes
from ecu.firmware.adaptation import adapt
from ecu.firmware.calibration_q import derive
from ecu.firmware.controller import FixedOdafnc
from ecu.firmware.fuzzy_basis import basis, filter_update, filter_weights
from ecu.calibration import DEFAULT_CALIBRATION

WARMUP = 500
PREROLL = 200  # traced, not measured: lets the ints held in the state become traced ones
STEPS = 10_000
RETAINED_SLACK = 1024  # bytes, see (a) above
SPEED_START_RAW = 2000  # 20 m/s
REF_RAW = (6554, 6254)  # 0.2 and 0.19 in Q15
DEMAND_RAW = 256  # full brake demand
RADIUS = DEFAULT_CALIBRATION.wheel_radius
INT64 = np.dtype(np.int64)


def slip_pattern(j: int) -> float:
    """The slip a wheel shows at cycle j (computed before tracing: floats are fine here)."""
    if j % 2500 < 1000:  # a burst: slip jumping between -1 and +1 (wheel spinning / locked)
        return 1.0 if (j // 6) % 2 else -1.0
    if j % 211 == 0:  # a wheel far faster than the car: slip saturates at -1
        return -1.5
    if j % 97 == 0:  # a locked wheel
        return 1.0
    return 0.2 + 0.08 * math.sin(2 * math.pi * j / 150) + 0.03 * math.sin(2 * math.pi * j / 17)


def input_sequence(n: int, channels: int) -> list[tuple]:
    """(tick, wheel_raw, speed_raw, ref_raw, demand_raw, valid_mask) for n cycles."""
    seq = []
    for k in range(n):
        speed = SPEED_START_RAW - k // 40  # slowly braking: 20 m/s down to ~17 m/s
        wheels = [min(65535, max(0, round(speed * (1.0 - slip_pattern(k + 900 * ch)) / RADIUS)))
                  for ch in range(channels)]
        refs = [REF_RAW[ch % len(REF_RAW)] for ch in range(channels)]
        seq.append((k, wheels, speed, refs, DEMAND_RAW, modes.VALID_ALL))
    return seq


class Measurement:
    """Traced memory around STEPS cycles, and what those cycles did."""

    def __init__(self, sets: int, steps: int = STEPS) -> None:
        fc = derive(replace(DEFAULT_CALIBRATION, sets_per_input=sets))
        self.fc = fc
        ctl = FixedOdafnc(fc)
        self.ctl = ctl
        seq = input_sequence(WARMUP + PREROLL + steps, fc.channels)
        warm, pre, main = seq[:WARMUP], seq[WARMUP:WARMUP + PREROLL], seq[WARMUP + PREROLL:]
        assert main[-1][2] > fc.rearm_raw  # the speed stays above the re-arm speed
        step = ctl.step
        for args in warm:
            step(*args)
        mode_count = [0, 0, 0]
        ball = fc.m0 - fc.rules  # ||theta|| after the scaling back, to a few LSB
        on_ball = slip_saturated = build_full = build_zero = dump_full = held = 0
        gc.collect()
        gc_was_enabled = gc.isenabled()
        gc.disable()
        tracemalloc.start()
        try:
            for args in pre:
                step(*args)
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for args in main:
                out = step(*args)
                mode_count[out.mode] += 1
                norm = out.theta_norm_q8
                if norm[0] >= ball or norm[1] >= ball:
                    on_ball += 1
                if -32768 in out.slip_q15:
                    slip_saturated += 1
                if 255 in out.duty_build:
                    build_full += 1
                if 0 in out.duty_build:
                    build_zero += 1
                if 255 in out.duty_dump:
                    dump_full += 1
                if out.duty_build[0] == out.duty_dump[0] == 0:
                    held += 1
            after, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
            if gc_was_enabled:
                gc.enable()
        self.steps = steps
        self.retained = after - before
        self.peak = peak - before
        self.mode_count = mode_count
        self.on_ball = on_ball
        self.slip_saturated = slip_saturated
        self.build_full = build_full
        self.build_zero = build_zero
        self.dump_full = dump_full
        self.held = held


_CACHE: dict[int, Measurement] = {}
#: h = 2025 costs ~130 us a cycle; its peak is a per-cycle quantity, fewer cycles do
STEPS_OF = {45: 3000}


def measured(sets: int) -> Measurement:
    if sets not in _CACHE:
        _CACHE[sets] = Measurement(sets, STEPS_OF.get(sets, STEPS))
    return _CACHE[sets]


@pytest.mark.parametrize("sets", [3, 21])
def test_the_run_is_active_and_exercises_every_path(sets: int):
    m = measured(sets)
    assert m.steps >= 10_000
    assert sum(m.mode_count) == m.steps
    assert m.mode_count[modes.ACTIVE] >= 0.99 * m.steps, m.mode_count
    assert m.on_ball > 0  # theta reached ||theta|| = m0 and was scaled back
    assert m.slip_saturated > 0
    assert m.build_full > 0 and m.build_zero > 0  # the valve map saturated both ways
    assert m.dump_full > 0 and m.held > 0  # full dump, and a whole period of hold


@pytest.mark.parametrize("sets", [3, 21, 45])
def test_no_memory_is_retained(sets: int):
    m = measured(sets)
    assert abs(m.retained) < RETAINED_SLACK, m.retained


def test_peak_does_not_grow_with_the_rule_count():
    small, large = measured(3), measured(21)
    assert (small.fc.rules, large.fc.rules) == (9, 441)
    rule_vector = large.fc.rules * INT64.itemsize
    assert abs(large.peak - small.peak) < rule_vector, (small.peak, large.peak)


def test_peak_does_not_grow_with_a_much_larger_rule_base():
    """h = 2025: an h-sized temporary would be 16 kB here, far above any noise."""
    small, huge = measured(3), measured(45)
    assert huge.fc.rules == 2025
    rule_vector = 441 * INT64.itemsize
    assert abs(huge.peak - small.peak) < rule_vector, (small.peak, huge.peak)


# -- the projection branch of (37), which the closed-loop run above reaches only
#    when theta lands exactly on the ball, is checked block by block -----------------
def _traced_peak(fn, repeat: int = 200) -> tuple[int, int]:
    fn()
    gc.collect()
    tracemalloc.start()
    try:
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for _ in range(repeat):
            fn()
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return after - before, peak - before


def _projection_peak(sets: int) -> tuple[int, int]:
    fc = derive(replace(DEFAULT_CALIBRATION, sets_per_input=sets))
    ctl = FixedOdafnc(fc)
    theta, psi = ctl.theta_rows[0], ctl.psi_rows[0]
    varphi = basis(0, 0, fc, ctl.work)
    psi[:] = varphi
    rule = int(np.argmax(psi))  # the central rule
    assert int(psi[rule]) > 0
    weights = filter_weights(fc.filt_a_q15)

    def projected_update():
        theta[:] = 0
        theta[rule] = fc.m0  # exactly on the ball: norm2 == m0^2
        # e_tilde > 0 and psi >= 0 with psi[rule] > 0: the update points outward
        norm = adapt(theta, 20000, psi, fc.adapt_gain, fc.adapt_shift, fc.m0, ctl.rate, ctl.tmp)
        assert norm <= fc.m0
        filter_update(psi, varphi, weights, ctl.tmp)

    return _traced_peak(projected_update)


def test_projection_branch_is_allocation_free():
    (kept_small, peak_small), (kept_large, peak_large) = _projection_peak(3), _projection_peak(21)
    assert abs(kept_small) < RETAINED_SLACK and abs(kept_large) < RETAINED_SLACK
    assert abs(peak_large - peak_small) < 441 * INT64.itemsize, (peak_small, peak_large)


def test_state_arrays_are_int64_and_were_not_reallocated():
    """Every ndarray of the state keeps its dtype and its buffer through the run."""
    fc = derive()
    ctl = FixedOdafnc(fc)
    arrays = {**{f"ctl.{k}": v for k, v in vars(ctl).items() if isinstance(v, np.ndarray)},
              **{f"work.{k}": v for k, v in vars(ctl.work).items() if isinstance(v, np.ndarray)}}
    assert {"ctl.theta", "ctl.psi", "ctl.rate", "ctl.tmp", "work.varphi"} <= set(arrays)
    addresses = {k: a.__array_interface__["data"][0] for k, a in arrays.items()}
    for args in input_sequence(3000, fc.channels):
        ctl.step(*args)
    for k, a in arrays.items():
        assert a.dtype == INT64, k
        assert a.__array_interface__["data"][0] == addresses[k], k
        assert getattr(ctl, k[4:], None) is a or getattr(ctl.work, k[5:], None) is a


def _odd_update_peak(sets: int) -> tuple[int, int]:
    """The odd-part extension of (36) (odd_ratio > 0, theta(0) = 0), with its projection."""
    fc = derive(replace(DEFAULT_CALIBRATION, sets_per_input=sets, theta0_scale=0.0,
                        odd_ratio=3000.0))
    assert fc.odd_gain > 0
    ctl = FixedOdafnc(fc)
    theta, psi, psi_rev = ctl.theta_rows[0], ctl.psi_rows[0], ctl.psi_rev_rows[0]
    varphi = basis(1500, 300, fc, ctl.work)  # off-centre: psi - psi_rev != 0
    psi[:] = varphi
    assert np.any(psi != psi_rev)
    rule = int(np.argmax(psi))
    weights = filter_weights(fc.filt_a_q15)

    def odd_update():
        theta[:] = 0
        theta[rule] = fc.m0  # on the ball, so the projection runs too
        norm = adapt(theta, 20000, psi, fc.adapt_gain, fc.adapt_shift, fc.m0, ctl.rate, ctl.tmp,
                     psi_rev, fc.odd_gain)
        assert norm <= fc.m0
        filter_update(psi, varphi, weights, ctl.tmp)

    return _traced_peak(odd_update)


def test_odd_extension_is_allocation_free():
    (kept_small, peak_small), (kept_large, peak_large) = _odd_update_peak(3), _odd_update_peak(21)
    assert abs(kept_small) < RETAINED_SLACK and abs(kept_large) < RETAINED_SLACK
    assert abs(peak_large - peak_small) < 441 * INT64.itemsize, (peak_small, peak_large)


# -- the reference-speed estimator (issue 12, ecu/firmware/refspeed.py), stepped as the node
#    steps it just before the controller ---------------------------------------------------
def _refspeed_peak(sets: int, steps: int) -> tuple[int, int]:
    from ecu.calibration.refspeed import from_odafnc
    from ecu.firmware.calibration_q import derive_refspeed

    cal = replace(DEFAULT_CALIBRATION, sets_per_input=sets)
    ctl = FixedOdafnc(derive(cal), derive_refspeed(from_odafnc(cal)))
    est = ctl.refspeed
    seq = input_sequence(WARMUP + PREROLL + steps, ctl.fc.channels)
    accel = [-8000 + (k % 7) for k in range(len(seq))]  # raw 0.001 m/s^2, never stuck
    pairs = list(zip(seq, accel))
    warm, pre, main = pairs[:WARMUP], pairs[WARMUP:WARMUP + PREROLL], pairs[WARMUP + PREROLL:]

    def cycle(args, a):
        tick, wheels, _, refs, demand, valid = args
        est.step(wheels, a, True, True)
        ctl.step(tick, wheels, est.v_ref_raw, refs, demand, valid)

    for args, a in warm:
        cycle(args, a)
    gc.collect()
    tracemalloc.start()
    try:
        for args, a in pre:  # traced, not measured: the state's ints become traced ones
            cycle(args, a)
        before, _ = tracemalloc.get_traced_memory()
        tracemalloc.reset_peak()
        for args, a in main:
            cycle(args, a)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    return after - before, peak - before


def test_the_reference_speed_estimator_with_the_step_is_allocation_free():
    (kept_small, peak_small), (kept_large, peak_large) = _refspeed_peak(3, 2000), _refspeed_peak(7, 500)
    assert abs(kept_small) < RETAINED_SLACK and abs(kept_large) < RETAINED_SLACK
    # the peak neither grows with the run's length nor with the rule count (49 vs 9 rules)
    assert abs(peak_large - peak_small) < 49 * INT64.itemsize, (peak_small, peak_large)


def test_onboard_estimator_is_allocation_free():
    """The controller with the onboard optimal-slip estimator (ecu/firmware/peak_slip.py):
    nothing retained over the run, and a cycle's peak no more than 2 kB above the
    controller's without it (the estimator's Python ints and argument tuples)."""
    from ecu.firmware.calibration_q import derive_peak

    fc = derive()
    seq = input_sequence(WARMUP + PREROLL + 2000, fc.channels)
    seq = [(k, [min(65535, max(0, round(s * (1.0 - 0.12 - 0.02 * ((k // 20) % 2)) / RADIUS)))
                for _ in w], s, r, d, m) for (k, w, s, r, d, m) in seq]  # slip near 0.12
    peaks = []
    for peak in (None, derive_peak()):
        ctl = FixedOdafnc(fc, peak=peak)
        for args in seq[:WARMUP]:
            ctl.step(*args)
        main = seq[WARMUP + PREROLL:]
        gc.collect()
        gc.disable()
        tracemalloc.start()
        try:
            for args in seq[WARMUP:WARMUP + PREROLL]:
                ctl.step(*args)
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for args in main:
                ctl.step(*args)
            after, top = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
            gc.enable()
        assert abs(after - before) < RETAINED_SLACK, (peak is not None, after - before)
        peaks.append(top - before)
        if peak is not None:  # the estimator ran: blocks closed and s_hat moved
            assert ctl.peak.k > 2000 and ctl.peak.s_hat_q15 != [peak.s_start_q15] * 2
    assert peaks[1] - peaks[0] < 2048, peaks
