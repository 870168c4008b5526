"""Fit of the longitudinal Magic Formula to Burckhardt's mu-slip sets, one per named surface.

Burckhardt's model mu(s) = c1 (1 - exp(-c2 s)) - c3 s with the sets quoted by
Savaresi and Tanelli ("Active Braking Control Systems Design for Vehicles",
2010) is the target; the Magic Formula mu(s) = mu_0 sin(C atan(B s - E (B s -
atan(B s)))), B = k / (C mu_0), is fitted by least squares over s = 0..1
(1001 points) at the nominal load, by projected Levenberg-Marquardt (numpy
only), with bounds that keep the tyre realistic: C in [1, 2.5], the slip
stiffness per unit load k in [15, 25] (Pacejka's passenger-car range), E <= 1
(so the argument stays monotone in slip).  Several starts; the best is kept.

    python -m tools.studies.tyre_fit     # the rows of plant/tyres.py's table, then the
                                         # two tables of docs/ASSUMPTIONS.md's tyre section

tests/test_tyres.py runs `fit_all` and compares with the committed table, and
compares `fit_table` and `check_table` with the text in docs/ASSUMPTIONS.md.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from plant.tyres import MAGIC_FORMULA_SURFACES, NOMINAL_LOAD, MagicFormula

#: (c1, c2, c3) per surface, Savaresi and Tanelli 2010 (shared/REFERENCES.md).
BURCKHARDT = {
    "dry": (1.2801, 23.99, 0.52),
    "wet": (0.857, 33.822, 0.347),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}
SLIP_GRID = np.linspace(0.0, 1.0, 1001)
#: the finer grid the peak, optimum and locked ratio are read on, and the speeds, m/s
CHECK_GRID = np.linspace(0.0, 1.0, 20001)
CHECK_SPEEDS = (5.0, 20.0, 40.0)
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


def curve_figures(mu: np.ndarray, flat: bool) -> tuple[float, float, float]:
    """(peak mu, optimum slip, locked/peak) of a curve over CHECK_GRID; on a flat curve (no
    interior peak, Burckhardt's ice) the optimum is the first slip reaching 99 % of the peak."""
    peak = float(mu.max())
    i = int(np.argmax(mu >= 0.99 * peak)) if flat else int(np.argmax(mu))
    return peak, float(CHECK_GRID[i]), float(mu[-1]) / peak


def fit_table() -> str:
    """The committed constants of plant/tyres.py with their residuals, as Markdown."""
    lines = ["| surface | mu_0 | C_x | k_x (1/unit slip) | E_x | rms of mu | max abs of mu |",
             "|---|---|---|---|---|---|---|"]
    for row in MAGIC_FORMULA_SURFACES.values():
        lines.append(f"| {row.name} | {row.mu_peak:.4f} | {row.shape:.4f} | {row.slip_stiffness:.2f} "
                     f"| {row.curvature:.4f} | {row.residual_rms:.5f} | {row.residual_max:.4f} |")
    return "\n".join(lines)


def check_table() -> str:
    """Peak mu, optimum slip and locked/peak of the Magic Formula at F_z0 against Burckhardt's."""
    lines = ["| surface | speed m/s | peak mu: Burckhardt / MF | optimum slip: B / MF "
             "| locked/peak: B / MF |", "|---|---|---|---|---|"]
    for name, (c1, c2, c3) in BURCKHARDT.items():
        ref = curve_figures(burckhardt(CHECK_GRID, c1, c2, c3), c3 == 0.0)
        tyre = MagicFormula.for_surface(name)
        for v in CHECK_SPEEDS:
            mu = np.array([tyre.longitudinal_force(float(s), v, NOMINAL_LOAD)
                           for s in CHECK_GRID]) / NOMINAL_LOAD
            mf = curve_figures(mu, c3 == 0.0)
            lines.append(f"| {name} | {v:.0f} | {ref[0]:.3f} / {mf[0]:.3f} | {ref[1]:.3f} / "
                         f"{mf[1]:.3f} | {ref[2]:.3f} / {mf[2]:.3f} |")
    return "\n".join(lines)


def main() -> None:
    """Print the table rows of plant/tyres.py, then the two tables of the docs."""
    for fit in fit_all():
        print(fit.row())
    print()
    print(fit_table())
    print()
    print(check_table())


if __name__ == "__main__":
    main()
