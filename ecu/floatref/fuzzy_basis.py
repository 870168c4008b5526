"""Fuzzy basis functions of eqs. (28)-(29) and the filtered basis of (34), float64.

Rules: every combination of `sets_per_input` Gaussian sets on e_hat_1 and on
e_hat_2 (h = sets^2 rules, product inference, centre-average defuzzifier,
singleton fuzzifier as in (28)).  Centres are evenly spaced over
[-span, +span] of each input; the width sigma equals the centre spacing, so
neighbouring sets cross at exp(-1/2) = 0.61.

    varphi_i(e) = prod_j mu_ij(e_j) / sum_i prod_j mu_ij(e_j)        (29)
    phi = L^-1(s)[varphi],  L(s) = s + b1                            (34)

| paper    | code      | unit |
|----------|-----------|------|
| varphi   | varphi    | -    |
| phi      | phi       | s    |
| b_1      | b1        | 1/s  |
"""
from __future__ import annotations

import math

import numpy as np

from ecu.calibration.odafnc import membership_centres as centres  # the firmware's centres too


class FuzzyBasis:
    """varphi(e_hat) of (29) for a grid of Gaussian sets on two inputs."""

    def __init__(self, sets: int, e1_span: float, e2_span: float) -> None:
        c1, c2 = centres(sets, e1_span), centres(sets, e2_span)
        self.sigma = (c1[1] - c1[0], c2[1] - c2[0])
        g1, g2 = np.meshgrid(c1, c2, indexing="ij")
        self.rule_centres = np.stack([g1.ravel(), g2.ravel()], axis=1)  # (h, 2)
        self.c1, self.c2 = c1, c2

    @property
    def rules(self) -> int:
        return self.rule_centres.shape[0]

    def membership(self, x: float, c: np.ndarray, sigma: float) -> np.ndarray:
        """Gaussian mu(x) = exp(-(x - c)^2 / (2 sigma^2)) for every centre."""
        return np.exp(-0.5 * ((x - c) / sigma) ** 2)

    @staticmethod
    def _normalised(x: float, c: np.ndarray, sigma: float) -> np.ndarray:
        """mu(x) / sum mu(x) over one input's sets, scaled first so it never underflows.

        x is clipped to 50 sigma beyond the outer centres: further out the outer
        set's share is 1 to double precision (the next one's is below e^-50).
        """
        x = min(max(x, float(c[0]) - 50.0 * sigma), float(c[-1]) + 50.0 * sigma)
        z = 0.5 * ((x - c) / sigma) ** 2
        m = np.exp(z.min() - z)
        return m / m.sum()

    def __call__(self, e_hat: np.ndarray) -> np.ndarray:
        """Eq. (29): the normalised rule strengths.

        The rules are the full grid of the two inputs' sets, so the sum in (29)
        factors: sum_ab mu_a mu_b = (sum_a mu_a)(sum_b mu_b), and varphi is the
        outer product of the per-input normalised memberships.
        """
        m1 = self._normalised(float(e_hat[0]), self.c1, self.sigma[0])
        m2 = self._normalised(float(e_hat[1]), self.c2, self.sigma[1])
        return np.outer(m1, m2).ravel()  # product inference


class BasisFilter:
    """phi = L^-1(s)[varphi] with L(s) = s + b1 (34), exact at the period."""

    def __init__(self, rules: int, b1: float, period: float) -> None:
        self.a = math.exp(-b1 * period)
        self.b = (1.0 - self.a) / b1
        self.phi = np.zeros(rules)

    def reset(self, varphi: np.ndarray, b1: float) -> None:
        """Start in steady state for the current basis: phi = varphi / b1."""
        self.phi[:] = varphi / b1

    def update(self, varphi: np.ndarray) -> None:
        """One period of d/dt phi = -b1 phi + varphi (varphi held over the period)."""
        self.phi = self.a * self.phi + self.b * varphi
