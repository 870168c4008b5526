"""Design conditions of Section 5 checked on the calibration, and the projection (36)-(37).

[Step 1]: A - B K_c^T and A - K_o C^T Hurwitz.  (34): H(s) L(s) strictly positive
real, H(s) = C^T (sI - (A - K_o C^T))^-1 B, L(s) = s + b1.  Lemma 1: the projected
adaptive law keeps ||theta|| <= m0.
"""
from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from ecu.floatref.adaptation import adapt, project
from ecu.calibration import DEFAULT_CALIBRATION, OdafncCalibration
from ecu.floatref.observer import observer_matrix

# eq. (20)
A = np.array([[0.0, 1.0], [0.0, 0.0]])
B = np.array([[0.0], [1.0]])
C = np.array([[1.0], [0.0]])


def gains(cal: OdafncCalibration):
    """K_c = [k2, k1]^T of (21) and K_o = [ko1, ko2]^T of (24) as column vectors."""
    return np.array(cal.k_c, dtype=float).reshape(2, 1), np.array(cal.k_o, dtype=float).reshape(2, 1)


def closed_loop_matrix(cal):
    k_c, _ = gains(cal)
    return A - B @ k_c.T


def observer_error_matrix(cal):
    _, k_o = gains(cal)
    return A - k_o @ C.T


def hl(cal: OdafncCalibration, w: np.ndarray) -> np.ndarray:
    """H(jw) L(jw) from the matrices, one linear solve per frequency."""
    a_c = observer_error_matrix(cal)
    out = np.empty(len(w), dtype=complex)
    for i, wi in enumerate(w):
        s = 1j * wi
        x = np.linalg.solve(s * np.eye(2) - a_c, B.astype(complex))
        out[i] = (C.T @ x)[0, 0] * (s + cal.b1)
    return out


def spr_violations(cal: OdafncCalibration) -> list[str]:
    """Why H(s)L(s) is not strictly positive real ([] when it is).

    Checked: A_c Hurwitz (H stable), Re H(jw)L(jw) > 0 on a dense log grid
    over [1e-3, 1e5] rad/s, relative degree 1 (jw H(jw)L(jw) tends to a finite
    positive real), and lim w^2 Re H(jw)L(jw) > 0.
    """
    bad = []
    if not np.all(np.linalg.eigvals(observer_error_matrix(cal)).real < 0.0):
        bad.append("A - K_o C^T is not Hurwitz")
    w = np.logspace(-3, 5, 4001)
    g = hl(cal, w)
    if not np.all(g.real > 0.0):
        bad.append(f"Re H L <= 0 at w = {w[np.argmax(g.real <= 0.0)]:.4g} rad/s")
    w_hi = np.array([1e6, 1e7, 1e8])
    g_hi = hl(cal, w_hi)
    lead = 1j * w_hi * g_hi  # -> leading coefficient of (s + b1)/(s^2 + ...)
    if not (np.all(np.abs(lead.imag) < 1e-3 * np.abs(lead.real))
            and np.all(lead.real > 0.0)
            and abs(lead[-1] - lead[-2]) < 1e-3 * abs(lead[-1])):
        bad.append(f"relative degree is not 1: jw H L -> {lead[-1]}")
    hf = w_hi**2 * g_hi.real
    if not (hf[-1] > 0.0 and abs(hf[-1] - hf[-2]) < 1e-2 * abs(hf[-1])):
        bad.append(f"lim w^2 Re H L = {hf[-1]:.4g} is not > 0")
    return bad


def test_calibration_gains_match_eq_20():
    """The code's observer matrix is A - B K_c^T - K_o C^T built from (20)."""
    cal = DEFAULT_CALIBRATION
    k_c, k_o = gains(cal)
    m = A - B @ k_c.T - k_o @ C.T
    np.testing.assert_array_equal(observer_matrix(cal.k_c, cal.k_o), m)


@pytest.mark.parametrize("matrix", [closed_loop_matrix, observer_error_matrix],
                         ids=["A-BKc", "A-KoC"])
def test_step1_matrices_are_hurwitz(matrix):
    eig = np.linalg.eigvals(matrix(DEFAULT_CALIBRATION))
    assert np.all(eig.real < 0.0), eig


def test_design_poles_are_where_the_calibration_says():
    cal = DEFAULT_CALIBRATION
    np.testing.assert_allclose(np.linalg.eigvals(closed_loop_matrix(cal)), [-cal.omega_c] * 2,
                               rtol=1e-6)
    np.testing.assert_allclose(np.linalg.eigvals(observer_error_matrix(cal)), [-cal.omega_o] * 2,
                               rtol=1e-6)


def test_unstable_gains_are_not_hurwitz():
    """The Hurwitz check itself can fail: negative pole frequencies give RHP poles."""
    cal = replace(DEFAULT_CALIBRATION, omega_c=-5.0, omega_o=-5.0)
    assert np.any(np.linalg.eigvals(closed_loop_matrix(cal)).real >= 0.0)
    assert np.any(np.linalg.eigvals(observer_error_matrix(cal)).real >= 0.0)
    assert "A - K_o C^T is not Hurwitz" in spr_violations(cal)


def test_hl_is_spr_for_the_default_calibration():
    assert spr_violations(DEFAULT_CALIBRATION) == []


def test_hl_matches_its_transfer_function():
    """Cross-check of the numerics: H L = (s + b1) / (s^2 + ko1 s + ko2)."""
    cal = DEFAULT_CALIBRATION
    ko1, ko2 = cal.k_o
    w = np.logspace(-3, 5, 50)
    s = 1j * w
    np.testing.assert_allclose(hl(cal, w), (s + cal.b1) / (s * s + ko1 * s + ko2), rtol=1e-10)


def test_spr_check_fails_when_b1_exceeds_ko1():
    cal = DEFAULT_CALIBRATION
    b1 = 1.25 * cal.k_o[0]  # b1 > ko1 = 2 omega_o
    assert b1 > 2.0 * cal.omega_o
    bad = spr_violations(replace(cal, b1=b1))
    assert any(r.startswith("Re H L <= 0") for r in bad), bad
    assert any(r.startswith("lim w^2 Re H L") for r in bad), bad


def test_spr_boundary_is_b1_equal_ko1():
    cal = DEFAULT_CALIBRATION
    assert spr_violations(replace(cal, b1=0.9 * cal.k_o[0])) == []
    assert spr_violations(replace(cal, b1=1.1 * cal.k_o[0])) != []


# -- projection (36)-(37) ------------------------------------------------------
DIM = DEFAULT_CALIBRATION.rules


def vectors(dim, bound):
    return st.lists(st.floats(-bound, bound), min_size=dim, max_size=dim).map(np.array)


step_inputs = st.tuples(
    st.one_of(st.just(0.0), st.floats(-1.0, 1.0), st.floats(-1e3, 1e3)),  # e_tilde
    vectors(DIM, 1.0),  # phi: the filtered basis is in [0, 1/b1], any sign allowed here
)


@settings(deadline=None, max_examples=300)
@given(
    st.floats(0.0, 1.0),  # ||theta(0)|| / m0
    vectors(DIM, 1.0),  # direction of theta(0)
    st.lists(step_inputs, min_size=1, max_size=40),
    st.sampled_from([1e-3, 1.0, 2e9, DEFAULT_CALIBRATION.gamma, 1e14]),
    st.sampled_from([1e-3, 1.0, 1e6, 5e8]),
    st.sampled_from([DEFAULT_CALIBRATION.period, 1e-4, 0.1]),
)
def test_projection_keeps_theta_in_the_ball(r0, direction, steps, gamma, m0, period):
    norm = np.linalg.norm(direction)
    theta = direction * (r0 * m0 / norm) if norm > 0 else np.zeros(DIM)
    for e_tilde, phi in steps:
        theta = adapt(theta, e_tilde, phi, gamma, m0, period)
        assert np.linalg.norm(theta) <= m0 * (1.0 + 1e-9)
        assert np.all(np.isfinite(theta))


@settings(deadline=None, max_examples=200)
@given(
    st.floats(0.0, 1.0),  # ||theta(0)|| / m0
    vectors(DIM, 1.0),
    st.lists(step_inputs, min_size=1, max_size=40),
    st.sampled_from([1.0, DEFAULT_CALIBRATION.gamma, 1e14]),
    st.sampled_from([1.0, 3000.0, 1e5]),  # odd_ratio of the extension
)
def test_odd_extension_keeps_theta_in_the_ball(r0, direction, steps, gamma, r_odd):
    """The odd-part extension of (36) (docs/ASSUMPTIONS.md) goes through the same
    projection and scaling: ||theta|| <= m0 still holds."""
    m0 = 5e8
    norm = np.linalg.norm(direction)
    theta = direction * (r0 * m0 / norm) if norm > 0 else np.zeros(DIM)
    for e_tilde, phi in steps:
        theta = adapt(theta, e_tilde, phi, gamma, m0, DEFAULT_CALIBRATION.period, r_odd)
        assert np.linalg.norm(theta) <= m0 * (1.0 + 1e-9)
        assert np.all(np.isfinite(theta))


def test_odd_part_is_the_antisymmetric_part_of_the_rule_grid():
    """phi_odd(mirror) = -phi_odd, a symmetric phi has no odd part, and the rule at index
    h-1-i has the centre -c_i (so the nominal table is odd and in that subspace)."""
    from ecu.floatref.adaptation import odd_part
    from ecu.floatref.fuzzy_basis import FuzzyBasis

    cal = DEFAULT_CALIBRATION
    basis = FuzzyBasis(cal.sets_per_input, cal.e1_span, cal.e2_span)
    np.testing.assert_allclose(basis.rule_centres[::-1], -basis.rule_centres, atol=1e-12)
    table = cal.nominal_table()
    np.testing.assert_allclose(odd_part(table), table, rtol=1e-12)
    phi = basis(np.array([0.013, -0.7]))
    np.testing.assert_allclose(odd_part(phi)[::-1], -odd_part(phi), atol=1e-15)
    sym = phi + phi[::-1]
    np.testing.assert_allclose(odd_part(sym), 0.0, atol=1e-15)


@settings(deadline=None, max_examples=300)
@given(
    st.floats(0.0, 0.5),  # ||theta|| / m0
    vectors(DIM, 1.0),
    st.one_of(st.floats(1e-6, 1.0), st.floats(-1.0, -1e-6)),
    vectors(DIM, 1.0),
    st.floats(0.0, 0.45),  # ||step|| / m0
    st.sampled_from([1.0, 1e6, 5e8]),
    st.sampled_from([DEFAULT_CALIBRATION.period, 1e-3]),
)
def test_inside_the_ball_the_update_is_plain_gradient(r, direction, e_tilde, phi, step_frac,
                                                      m0, period):
    norm_d, norm_phi = np.linalg.norm(direction), np.linalg.norm(phi)
    theta = direction * (r * m0 / norm_d) if norm_d > 0 else np.zeros(DIM)
    if norm_phi < 1e-3:
        phi = np.ones(DIM)
        norm_phi = np.linalg.norm(phi)
    # gamma so that the step has the drawn length: it stays well inside the ball
    gamma = step_frac * m0 / (abs(e_tilde) * norm_phi * period)
    new = adapt(theta, e_tilde, phi, gamma, m0, period)
    expected = theta + gamma * e_tilde * phi * period
    np.testing.assert_allclose(new, expected, rtol=1e-12, atol=1e-12 * m0)


def test_on_the_sphere_outward_motion_is_made_tangential():
    m0 = 10.0
    theta = np.array([6.0, 8.0, 0.0])  # ||theta|| = m0
    rate = np.array([3.0, 1.0, 2.0])  # theta . rate > 0: outward
    p = project(theta, rate, m0)
    assert theta @ p == pytest.approx(0.0, abs=1e-12)
    # (37): Pr(r) = r - (theta^T r / ||theta||^2) theta
    np.testing.assert_allclose(p, rate - (theta @ rate) / (theta @ theta) * theta)
    # inward motion is left alone (the direction Lemma 1 needs; see the report on (36))
    np.testing.assert_array_equal(project(theta, -rate, m0), -rate)
    # inside the ball nothing is projected
    np.testing.assert_array_equal(project(0.5 * theta, rate, m0), rate)
    # and adapt lands back on the sphere, not outside
    new = adapt(theta, 1.0, rate, 1.0, m0, 0.1)
    assert np.linalg.norm(new) <= m0 * (1.0 + 1e-12)
