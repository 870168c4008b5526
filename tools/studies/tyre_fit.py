"""Fit of the longitudinal Magic Formula to Burckhardt's mu-slip sets, one per named surface.

Burckhardt's model mu(s) = c1 (1 - exp(-c2 s)) - c3 s with the sets quoted by
Savaresi and Tanelli ("Active Braking Control Systems Design for Vehicles",
2010) is the target; the Magic Formula mu(s) = mu_0 sin(C atan(B s - E (B s -
atan(B s)))), B = k / (C mu_0), is fitted by least squares over s = 0..1
(1001 points) at the nominal load, by projected Levenberg-Marquardt (numpy
only), with bounds that keep the tyre realistic: C in [1, 2.5], the slip
stiffness per unit load k in [15, 25] (Pacejka's passenger-car range), E <= 1
(so the argument stays monotone in slip).  Several starts; the best is kept.

    python -m tools.studies.tyre_fit     # prints the rows of plant/tyres.py's table

tests/test_tyres.py runs `fit_all` and compares with the committed table.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: (c1, c2, c3) per surface, Savaresi and Tanelli 2010 (shared/REFERENCES.md).
BURCKHARDT = {
    "dry": (1.2801, 23.99, 0.52),
    "wet": (0.857, 33.822, 0.347),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}
SLIP_GRID = np.linspace(0.0, 1.0, 1001)
#: bounds of (mu_0, C, k, E)
LOWER = np.array([1e-3, 1.0, 15.0, -10.0])
UPPER = np.array([2.0, 2.5, 25.0, 1.0])
STARTS_C = (1.2, 1.6, 2.0)
STARTS_E = (-1.0, 0.0, 0.5, 0.9)


@dataclass(frozen=True)
class Fit:
    """The fitted constants of one surface and the residual of mu over the grid."""

    name: str
    mu_peak: float
    shape: float
    slip_stiffness: float
    curvature: float
    residual_rms: float
    residual_max: float

    def row(self) -> str:
        """The line of plant/tyres.py's MAGIC_FORMULA_SURFACES for this fit."""
        return (f'MagicFormulaSurface("{self.name}", {self.mu_peak:.6f}, {self.shape:.6f}, '
                f"{self.slip_stiffness:.6f}, {self.curvature:.6f}, {self.residual_rms:.5f}, "
                f"{self.residual_max:.4f}),")


def burckhardt(slip: np.ndarray, c1: float, c2: float, c3: float) -> np.ndarray:
    """Burckhardt's mu(s) = c1 (1 - exp(-c2 s)) - c3 s."""
    return c1 * (1.0 - np.exp(-c2 * slip)) - c3 * slip


def magic_mu(p: np.ndarray, slip: np.ndarray) -> np.ndarray:
    """mu(s) of the longitudinal Magic Formula with p = (mu_0, C, k, E)."""
    mu, c, k, e = p
    x = k / (c * mu) * slip
    return mu * np.sin(c * np.arctan(x - e * (x - np.arctan(x))))


def _levenberg_marquardt(target: np.ndarray, p0: np.ndarray) -> np.ndarray:
    """Least squares of magic_mu - target from p0, each step projected into the bounds."""
    p = np.clip(p0, LOWER, UPPER)
    r = magic_mu(p, SLIP_GRID) - target
    cost = float(r @ r)
    lam = 1e-3
    for _ in range(500):
        jac = np.empty((SLIP_GRID.size, 4))
        for j in range(4):
            h = 1e-7 * max(1.0, abs(p[j]))
            q = p.copy()
            q[j] += h
            jac[:, j] = (magic_mu(q, SLIP_GRID) - magic_mu(p, SLIP_GRID)) / h
        a, g = jac.T @ jac, jac.T @ r
        improved = False
        while lam < 1e12:
            step = np.linalg.solve(a + lam * np.diag(np.diag(a) + 1e-12), -g)
            q = np.clip(p + step, LOWER, UPPER)
            rq = magic_mu(q, SLIP_GRID) - target
            cq = float(rq @ rq)
            if cq < cost:
                moved = float(np.max(np.abs(q - p)))
                p, r, cost, lam, improved = q, rq, cq, max(lam / 3.0, 1e-12), True
                break
            lam *= 4.0
        if not improved or moved < 1e-12:
            break
    return p


def fit_surface(name: str) -> Fit:
    """The best of the multi-start fits to Burckhardt's set of this surface."""
    c1, c2, c3 = BURCKHARDT[name]
    target = burckhardt(SLIP_GRID, c1, c2, c3)
    k0 = min(max(c1 * c2 - c3, LOWER[2]), UPPER[2])  # Burckhardt's initial slope, within bounds
    best, best_cost = None, math.inf
    for c0 in STARTS_C:
        for e0 in STARTS_E:
            p = _levenberg_marquardt(target, np.array([target.max(), c0, k0, e0]))
            r = magic_mu(p, SLIP_GRID) - target
            if float(r @ r) < best_cost:
                best, best_cost = p, float(r @ r)
    r = magic_mu(best, SLIP_GRID) - target
    return Fit(name, *(float(v) for v in best), math.sqrt(best_cost / SLIP_GRID.size),
               float(np.max(np.abs(r))))


def fit_all() -> list[Fit]:
    """The fit of every named surface, in BURCKHARDT's order."""
    return [fit_surface(name) for name in BURCKHARDT]


def main() -> None:
    """Print the table rows."""
    for fit in fit_all():
        print(fit.row())


if __name__ == "__main__":
    main()
