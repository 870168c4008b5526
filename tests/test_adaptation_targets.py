"""Issue 9, item 4: the adaptive law earns its name (firmware ECU, scenario "paper").

The ECU's law is (36) with a documented extension (docs/ASSUMPTIONS.md,
"Controller tuning: adaptation"): theta' = gamma e_tilde_1 (phi + table_ratio
(t^T phi) t + r_odd phi_odd), t the unit vector of the nominal rule table; r_odd
(the earlier odd-part extension) is derived from the trust in theta(0),
odd_ratio_zero_knowledge x (1 - theta0_scale), and 0 by default.

(a) Zero knowledge, `--ecu-set theta0_scale=0` alone: no wheel lock above the
cut-off, within 1.05 x `--controller ideal-actuator --reference optimizer` and
slip RMS <= 0.02 on both wheels; gamma = 0 from the same start stays far worse.
(b) Mismatched car (plant brake gain -40 %, wheel inertia +50 %, the ECU's
calibration nominal, theta0_scale = 1): the default adaptive ECU is at least as
good as gamma = 0 in stopping distance and in both slip RMS errors (measured:
strictly better), and also on cars it was not tuned on.

Measured (fixed ECU, with the sensors and the reference-speed estimate of issue
12): zero knowledge 83.92 m (bound 82.04 m: 1.023), RMS 0.0040 / 0.0064, no lock;
gamma = 0 from theta = 0: 105.85 m, RMS 0.348 / 0.167, 4.97 s of lock. Mismatched
car: 85.113 m, RMS 0.0088 / 0.0048 against 85.152 m, 0.0098 / 0.0070 for gamma = 0.
(Before issue 12, with exact wheel and vehicle speeds, docs/REPRODUCTION.md
"Adaptation ablation": 83.84 m, 0.0033 / 0.0043; 104.24 m; 85.000 m against 85.046 m.)
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from ecu.calibration import DEFAULT_CALIBRATION
from ecu.settings import apply_settings
from plant.scenario import load_scenario, parse_scenario
from tools.harness.closedloop import RunConfig, controller_names, run
from tools.analysis.kpi import trace_kpis

#: An odd_ratio_zero_knowledge to test the derivation with (the default is 0; 3e4 x gamma
#: 1e11 is the odd gain of the earlier zero-knowledge ECU, 3000 x 1e12).
ZK_ODD_RATIO = 3.0e4
#: What `abs-sim simulate --ecu-set theta0_scale=0` runs (the derived odd_ratio).
ZERO = apply_settings(DEFAULT_CALIBRATION, ["theta0_scale=0"])


def kpis(scenario, cal, ecu="fixed", controller="odafnc") -> dict:
    return trace_kpis(run(RunConfig(scenario, controller=controller, ecu=ecu, calibration=cal)))


def mismatched_paper(brake_factor: float, inertia_factor: float):
    """The paper scenario on a car whose brake gain and wheel inertia differ from the ECU's."""
    cal = DEFAULT_CALIBRATION
    return parse_scenario({
        "name": "paper-mismatched", "v0": 33.33, "preset": "paper",
        "brake_gain_nm_per_bar": cal.brake_gain * 1e5 * brake_factor,
        "wheel_inertia_kgm2": cal.wheel_inertia * inertia_factor,
        "segment": [{"surface": "dry", "duration": 2.1}, {"surface": "wet", "duration": 1.15},
                    {"surface": "snow", "duration": 1.45}, {"surface": "ice"}]}, "test")


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper", "paper")


@pytest.fixture(scope="module")
def bound(paper) -> float:
    if "ideal-actuator" in controller_names():
        return kpis(paper, DEFAULT_CALIBRATION, controller="ideal-actuator",
                    ecu="float")["stopping_distance_m"]
    return kpis(paper, DEFAULT_CALIBRATION)["stopping_distance_m"]


@pytest.fixture(scope="module")
def zero_knowledge(paper) -> dict:
    return kpis(paper, ZERO)


@pytest.fixture(scope="module")
def zero_knowledge_frozen(paper) -> dict:
    return kpis(paper, replace(ZERO, gamma=0.0))


ZK = f"odd_ratio_zero_knowledge={ZK_ODD_RATIO}"


@pytest.mark.parametrize("specs, expected", [
    ([], 0.0),  # the default: no odd term at any theta0_scale
    (["theta0_scale=0"], 0.0),
    ([ZK], 0.0),  # theta(0) = the nominal table: full trust, no odd term
    ([ZK, "theta0_scale=0"], ZK_ODD_RATIO),
    ([ZK, "theta0_scale=0.25"], 0.75 * ZK_ODD_RATIO),
    ([ZK, "theta0_scale=1.4"], 0.0),  # beyond the nominal table: no more trust to lose
    ([ZK, "theta0_scale=0", "odd_ratio=0"], 0.0),  # set: overrides the derivation
    (["odd_ratio=500"], 500.0),
])
def test_odd_ratio_derived_from_theta0_scale(specs, expected):
    """r_odd = odd_ratio if set, else odd_ratio_zero_knowledge x max(0, 1 - theta0_scale),
    the same in the float reference and in the firmware's integer gains."""
    from ecu.firmware.calibration_q import derive
    from ecu.floatref.controller import FloatOdafnc

    cal = apply_settings(DEFAULT_CALIBRATION, specs)
    assert cal.effective_odd_ratio == pytest.approx(expected)
    assert FloatOdafnc(cal).odd_ratio == pytest.approx(expected)
    fc = derive(cal)
    assert fc.odd_gain == pytest.approx(fc.adapt_gain * expected / 2.0, rel=1e-6, abs=0.5)


def test_zero_knowledge_meets_the_targets(zero_knowledge, bound):
    k = zero_knowledge
    assert k["wheel_lock_s"] == 0.0
    assert k["stopping_distance_m"] <= 1.05 * bound, (k["stopping_distance_m"], bound)
    assert k["slip_rms_error"]["front"] <= 0.02 and k["slip_rms_error"]["rear"] <= 0.02, k


def test_zero_knowledge_without_adaptation_is_far_worse(zero_knowledge, zero_knowledge_frozen):
    """gamma = 0 also switches both extensions off (they are gamma x ratio): theta stays 0.
    Measured: 105.85 m against 83.92 m, slip RMS front 0.348 against 0.0040, 4.97 s of lock
    (before the sensors of issue 12: 104.24 m against 83.84 m, 0.291 against 0.0033, 0.64 s)."""
    a, f = zero_knowledge, zero_knowledge_frozen
    assert f["stopping_distance_m"] >= 1.15 * a["stopping_distance_m"]
    assert f["slip_rms_error"]["front"] >= 10.0 * a["slip_rms_error"]["front"]
    assert f["wheel_lock_s"] >= 0.2


def test_paper_law_alone_does_not_learn_from_zero(paper, zero_knowledge):
    """The paper's law (odd_ratio = table_ratio = 0) from theta = 0: the motivation of the
    extensions. Measured: 107.21 m, RMS 0.171 / 0.091, 0.24 s of lock (before the sensors of
    issue 12: 105.25 m, 0.173 / 0.096, 0.24 s)."""
    k = kpis(paper, replace(ZERO, odd_ratio=0.0, table_ratio=0.0))
    assert k["slip_rms_error"]["front"] >= 3.0 * zero_knowledge["slip_rms_error"]["front"]
    assert k["stopping_distance_m"] >= 1.1 * zero_knowledge["stopping_distance_m"]


def test_zero_knowledge_fixed_matches_float(paper, zero_knowledge):
    """Firmware vs float of the extended law in closed loop (same bounds as
    tests/test_firmware_closed_loop.py for the distance)."""
    fl = kpis(paper, ZERO, ecu="float")
    rel = abs(zero_knowledge["stopping_distance_m"] - fl["stopping_distance_m"]) / \
        fl["stopping_distance_m"]
    assert rel <= 0.005
    for wheel in ("front", "rear"):
        assert abs(zero_knowledge["slip_rms_error"][wheel] - fl["slip_rms_error"][wheel]) <= 0.002


def assert_at_least_as_good(a: dict, f: dict) -> None:
    """a no worse than f: lock, stopping distance and both slip RMS errors, no tolerance."""
    assert a["wheel_lock_s"] <= f["wheel_lock_s"]
    assert a["stopping_distance_m"] <= f["stopping_distance_m"], (a, f)
    for wheel in ("front", "rear"):
        assert a["slip_rms_error"][wheel] <= f["slip_rms_error"][wheel], (wheel, a, f)


@pytest.mark.parametrize("brake, inertia, measured", [
    # measured with the sensors of issue 12 (before them, with exact wheel and vehicle speeds,
    # in brackets): the car of the issue (tuned on): 85.113 m, RMS 0.0088 / 0.0048 vs 85.152 m,
    # 0.0098 / 0.0070 (85.000 m, 0.0084 / 0.0014 vs 85.046 m, 0.0091 / 0.0038)
    (0.6, 1.5, "tuned"),
    # not tuned on: 84.044 m, 0.0028 / 0.0037 vs 84.070 m, 0.0036 / 0.0043
    # (83.947 m, 0.0008 / 0.0006 vs 83.975 m, 0.0021 / 0.0013)
    (0.7, 1.3, "untuned"),
    # tuned on for the term's gain: 81.629 m, 0.0151 / 0.0124 vs 82.278 m, 0.0576 / 0.0510
    # (81.582 m, 0.0018 / 0.0006 vs 81.602 m, 0.0121 / 0.0046)
    (1.3, 0.7, "tuned"),
    # not tuned on: 84.123 m, 0.0029 / 0.0033 vs 84.150 m, 0.0034 / 0.0035
    # (84.016 m, 0.0007 / 0.0004 vs 84.045 m, 0.0016 / 0.0010)
    (0.6, 1.0, "untuned"),
])
def test_mismatched_car_adaptive_at_least_as_good_as_frozen(brake, inertia, measured):
    """A wrong brake gain or wheel inertia scales g of (16), so the ideal rules are the
    nominal table times g_nom/g; the table-gain term learns that scale (theta(0) nominal).
    Strictly: distance and both RMS errors no larger than with gamma = 0."""
    car = mismatched_paper(brake, inertia)
    a = kpis(car, DEFAULT_CALIBRATION)
    f = kpis(car, replace(DEFAULT_CALIBRATION, gamma=0.0))
    assert_at_least_as_good(a, f)
    if (brake, inertia) == (0.6, 1.5):  # the gain it learns shows: clearly better, not a tie
        # (0.69 x measured; 0.37 x before the sensors' noise floor of issue 12, bound 0.5 then)
        assert a["slip_rms_error"]["rear"] <= 0.75 * f["slip_rms_error"]["rear"]
        assert a["stopping_distance_m"] <= f["stopping_distance_m"] - 0.02


def test_table_gain_term_is_off_at_ratio_0():
    """table_ratio = 0 (and odd_ratio derived 0 at theta0_scale = 1): the paper's law (36)."""
    from ecu.firmware.calibration_q import derive

    fc = derive(replace(DEFAULT_CALIBRATION, table_ratio=0.0))
    assert fc.table_gain == 0 and fc.odd_gain == 0
    fc = derive(DEFAULT_CALIBRATION)
    assert fc.table_gain == pytest.approx(fc.adapt_gain * DEFAULT_CALIBRATION.table_ratio, rel=1e-9)
    assert abs(int(np.dot(fc.table_q15, fc.table_q15)) - 2**30) <= 2**30 * 1e-4  # unit vector


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_table_gain_term_one_step_firmware_vs_float(seed):
    """One step of (36)-(37) with the table-gain term, firmware vs float reference from the
    same (dequantised) inputs, inside the ball and on it: within 4 LSB (Q8 bar/s) per rule,
    the bound of the odd term's block test on the ball (tests/test_firmware_blocks.py)."""
    from ecu.firmware.adaptation import adapt as fw_adapt
    from ecu.firmware.calibration_q import BAR, Q15, THETA_Q, derive
    from ecu.floatref.adaptation import adapt as ref_adapt

    cal = DEFAULT_CALIBRATION
    fc = derive(cal)
    h = fc.rules
    rng = np.random.default_rng(seed)
    rate, tmp = np.zeros(h, np.int64), np.zeros(h, np.int64)
    t = fc.table_q15 / Q15
    worst = 0.0
    for case in range(200):
        psi = rng.dirichlet(np.full(h, 0.3)) * Q15 * rng.uniform(0.2, 1.0)
        psi = np.round(psi).astype(np.int64)
        scale = 1.0 if case % 2 else rng.uniform(0.0, 1.0)  # on the ball / inside
        theta = np.round(fc.theta0 * rng.uniform(-0.5, 1.5, h)).astype(np.int64)
        theta = np.round(theta * (scale * fc.m0 / max(1.0, float(np.linalg.norm(theta))))).astype(np.int64)
        while int(np.dot(theta, theta)) > fc.m0 * fc.m0:
            theta = theta * 999 // 1000
        e = int(rng.integers(-2000, 2000))
        th = theta.copy()
        fw_adapt(th, e, psi, fc.adapt_gain, fc.adapt_shift, fc.m0, rate, tmp, psi[::-1],
                 fc.odd_gain, fc.table_q15, fc.table_gain)
        assert int(np.dot(th, th)) <= fc.m0 * fc.m0  # the bound, exactly
        ref = ref_adapt(theta / THETA_Q * BAR, e / Q15, psi / Q15 / cal.b1, cal.gamma,
                        fc.m0 / THETA_Q * BAR, cal.period, cal.effective_odd_ratio,
                        cal.table_ratio, t) / BAR * THETA_Q
        worst = max(worst, float(np.max(np.abs(ref - th))))
    assert worst <= 4.0, worst


@pytest.mark.parametrize("scale", [0.0, 0.5, 1.0, 1.4])
def test_theta0_scale_float_and_firmware(scale):
    """theta(0) = scale x the nominal table in both ECUs; m0 stays derived from the table."""
    import numpy as np

    from ecu.firmware.calibration_q import THETA_Q, derive
    from ecu.floatref.controller import FloatOdafnc

    cal = replace(DEFAULT_CALIBRATION, theta0_scale=scale)
    fl, nominal = FloatOdafnc(cal), FloatOdafnc(DEFAULT_CALIBRATION)
    np.testing.assert_allclose(fl.theta0, scale * nominal.theta0, rtol=1e-12)
    assert fl.m0 == nominal.m0
    fc, fc_nom = derive(cal), derive(DEFAULT_CALIBRATION)
    assert fc.m0 == fc_nom.m0
    assert np.max(np.abs(fc.theta0 - scale * fc_nom.theta0)) <= 1.0  # rounding to Q8
    np.testing.assert_allclose(fc.theta0 / THETA_Q * 1e5, fl.theta0, atol=1e5 / THETA_Q)


def test_firmware_refuses_an_odd_gain_beyond_its_scaling():
    """derive() keeps gain and odd_gain below 2^30 at shift >= 30 or refuses in one line."""
    from ecu.firmware.calibration_q import derive

    fc = derive(ZERO)
    assert 30 <= fc.adapt_shift <= 40 and max(fc.adapt_gain, fc.odd_gain) < 2**30
    with pytest.raises(ValueError, match="too large") as err:
        derive(replace(ZERO, odd_ratio=1e5))
    assert "\n" not in str(err.value)



def _worst_period(fc) -> int:
    """||theta + rate||^2 (Python ints) of the worst period (36) can make from the ball:
    e_tilde at its limit, psi all on one rule (the odd term at its largest: a corner), theta
    at m0 along that rule or along the table; adapt() must end on the ball each time with
    the norm it reports."""
    from math import isqrt

    from ecu.firmware.adaptation import adapt

    h = fc.rules
    rate, tmp = np.zeros(h, dtype=np.int64), np.zeros(h, dtype=np.int64)
    worst = 0
    for e in (fc.e1_limit, -fc.e1_limit):
        for rule in sorted({0, h // 2, h - 1, int(np.argmax(fc.table_q15))}):
            for sign in (1, -1):
                starts = [np.zeros(h, dtype=np.int64), sign * fc.m0 * fc.table_q15 // (1 << 15)]
                starts[0][rule] = sign * fc.m0
                for theta in starts:
                    psi = np.zeros(h, dtype=np.int64)
                    psi[rule] = 1 << 15
                    th = theta.astype(np.int64)
                    norm = adapt(th, e, psi, fc.adapt_gain, fc.adapt_shift, fc.m0, rate, tmp,
                                 psi[::-1], fc.odd_gain, fc.table_q15, fc.table_gain)
                    moved = [int(a) + int(b) for a, b in zip(theta, rate)]  # before the scaling
                    worst = max(worst, sum(x * x for x in moved))
                    if worst < 2**63:  # int64 held it: the result is exact
                        exact = sum(int(x) ** 2 for x in th)
                        assert norm == isqrt(exact) and exact <= fc.m0 ** 2
    return worst


@pytest.mark.parametrize("specs", [[], ["sets_per_input=15"], ["theta0_scale=0", "odd_ratio=3000"],
                                   ["odd_ratio=30000"], ["odd_ratio=50000"],
                                   ["theta0_scale=0", "odd_ratio=3000", "gamma=1e12"]],
                         ids=["default", "h225", "odd3000", "odd3e4", "odd5e4", "blocks-odd"])
def test_one_period_of_the_law_keeps_theta_norm_in_int64(specs):
    """For calibrations the settings accept, the worst period stays inside int64 and
    inside the bound the check uses (one_period_move_q8 from theta's radius)."""
    import math

    from ecu.firmware.calibration_q import derive, one_period_move_q8

    fc = derive(apply_settings(DEFAULT_CALIBRATION, specs))
    worst = _worst_period(fc)
    radius = max(fc.m0, math.sqrt(sum(int(t) ** 2 for t in fc.theta0)))
    assert worst <= (radius + one_period_move_q8(fc)) ** 2 < 2.0**63


def test_gains_whose_worst_period_leaves_int64_are_refused():
    """odd_ratio 65000 passes the shift rule (gain, odd_gain < 2^30) but its worst period
    carries ||theta||^2 past 2^63: the settings refuse it in one line."""
    from ecu.firmware.calibration_q import derive

    assert _worst_period(derive(replace(DEFAULT_CALIBRATION, odd_ratio=65000.0))) >= 2**63
    with pytest.raises(ValueError, match=r"one period of \(36\)") as err:
        apply_settings(DEFAULT_CALIBRATION, ["odd_ratio=65000"])
    assert "\n" not in str(err.value)
