"""Dugoff tyre of the paper, eqs. (2)-(4), with C_s = 10 N as in (3).

Eq. (4) carries one documented modification, a locked-wheel floor r
(`locked_ratio`, docs/ASSUMPTIONS.md):

    mu = mu0 [r + (1 - r) exp(-PNG v lambda / 100)],

so that mu at lambda = 1 stays at least r mu0 at any speed, as in Burckhardt's
published mu-slip curves; r = 0 (the default of every function here) is the
paper's eq. (4) exactly.

Because C_s is proportional to the normal force N, the ratio F_x / N depends
only on the slip, the surface (mu0, PNG) and the vehicle speed; the normal
force scales the curve.  This module works with that ratio.

| paper | code     | unit  |
|-------|----------|-------|
| lambda| slip     | -     |
| mu0   | mu0      | -     |
| PNG   | png      | s/m   |
| v     | speed    | m/s   |
| r     | locked_ratio | - (ours, not in the paper) |
| F/N   | (return) | -     |
"""
from __future__ import annotations

import math
from functools import lru_cache
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # numpy is imported where it is used: a plant process on the built-in
    import numpy as np  # surfaces needs none of it (0.1-0.2 s of its start, abs-sim run)

#: C_s = STIFFNESS_PER_LOAD * N, eq. (3).
STIFFNESS_PER_LOAD = 10.0


def friction_coefficient(
    slip: float, mu0: float, png: float, speed: float, locked_ratio: float = 0.0
) -> float:
    """Eq. (4) with the locked floor: mu = mu0 [r + (1 - r) exp(-PNG v lambda / 100)]."""
    decay = math.exp(-png * speed * abs(slip) / 100.0)
    if locked_ratio == 0.0:
        return mu0 * decay  # the paper's eq. (4), bit for bit
    return mu0 * (locked_ratio + (1.0 - locked_ratio) * decay)


def force_ratio(
    slip: float, mu0: float, png: float, speed: float, locked_ratio: float = 0.0
) -> float:
    """Eq. (2)-(4): longitudinal force over normal force, F_x / N.

    Negative slip (a wheel faster than the vehicle) gives the mirrored force.
    Slip is clipped just below 1 so that the linear branch stays finite; at
    slip = 1 the second branch gives F = mu N (a locked wheel).
    """
    s = min(abs(slip), 1.0)
    if s == 0.0:
        return 0.0
    decay = math.exp(-png * speed * s / 100.0)  # eq. (4), inlined: this is the hot path
    mu = mu0 * decay if locked_ratio == 0.0 else mu0 * (locked_ratio + (1.0 - locked_ratio) * decay)
    if s < 1.0:
        linear = STIFFNESS_PER_LOAD * s / (1.0 - s)
        if linear < 0.5 * mu:
            return math.copysign(linear, slip)
    # second branch: N [mu - mu^2 N (1 - lambda) / (4 C_s lambda)], C_s = 10 N
    ratio = mu - mu * mu * (1.0 - s) / (4.0 * STIFFNESS_PER_LOAD * s)
    return math.copysign(ratio, slip)


def force_ratio_array(
    slip: np.ndarray, mu0: float, png: float, speed: float, locked_ratio: float = 0.0
) -> np.ndarray:
    """Vectorised eq. (2)-(4) for slip in (0, 1]; used for curves and optimisation."""
    import numpy as np  # on first use: a plant process needs none of it (0.14 s)

    s = np.clip(np.asarray(slip, dtype=float), 1e-9, 1.0)
    decay = np.exp(-png * speed * s / 100.0)
    mu = mu0 * decay if locked_ratio == 0.0 else mu0 * (locked_ratio + (1.0 - locked_ratio) * decay)
    with np.errstate(divide="ignore", invalid="ignore"):
        linear = np.where(s < 1.0, STIFFNESS_PER_LOAD * s / np.maximum(1.0 - s, 1e-12), np.inf)
    second = mu - mu * mu * (1.0 - s) / (4.0 * STIFFNESS_PER_LOAD * s)
    return np.where(linear < 0.5 * mu, linear, second)


@lru_cache(maxsize=None)
def _grid():
    """The slip grid of optimal_slip's first search (made on first use)."""
    import numpy as np  # on first use: a plant process needs none of it (0.14 s)

    return np.linspace(1e-4, 1.0, 4001)


def optimal_slip(mu0: float, png: float, speed: float, locked_ratio: float = 0.0) -> float:
    """Slip at the peak of F_x/N for this surface and speed (grid, then golden-section)."""
    import numpy as np  # on first use: a plant process needs none of it (0.14 s)

    grid = _grid()
    values = force_ratio_array(grid, mu0, png, speed, locked_ratio)
    i = int(np.argmax(values))
    lo = grid[max(i - 1, 0)]
    hi = grid[min(i + 1, len(grid) - 1)]
    invphi = (math.sqrt(5.0) - 1.0) / 2.0
    a, b = lo, hi
    c, d = b - invphi * (b - a), a + invphi * (b - a)
    fc = force_ratio(c, mu0, png, speed, locked_ratio)
    fd = force_ratio(d, mu0, png, speed, locked_ratio)
    for _ in range(60):
        if fc > fd:
            b, d, fd = d, c, fc
            c = b - invphi * (b - a)
            fc = force_ratio(c, mu0, png, speed, locked_ratio)
        else:
            a, c, fc = c, d, fd
            d = a + invphi * (b - a)
            fd = force_ratio(d, mu0, png, speed, locked_ratio)
    return float(0.5 * (a + b))


@lru_cache(maxsize=None)
def _png_scan():
    """The PNG values calibrate_png scans for the smallest optimum (made on first use)."""
    import numpy as np  # on first use: a plant process needs none of it (0.14 s)

    return np.geomspace(1e-3, 1e4, 141)


def calibrate_png(mu0: float, target_slip: float, speed: float, locked_ratio: float = 0.0) -> float:
    """PNG (s/m) that puts the optimum of eq. (2)-(4) at target_slip at this speed.

    With r = 0 the optimum falls monotonically with PNG, so bisection on PNG
    converges.  With r > 0 it falls to a minimum and rises again (a very fast
    decay leaves the floor r mu0 and the rising Dugoff term); the bisection then
    runs on the falling branch, below the PNG of the smallest optimum.
    """
    lo, hi = 1e-3, 500.0
    if locked_ratio != 0.0:
        import numpy as np  # on first use: a plant process needs none of it (0.14 s)

        scan = _png_scan()
        opts = [optimal_slip(mu0, p, speed, locked_ratio) for p in scan]
        i_min = int(np.argmin(opts))
        hi = float(scan[i_min])
    if not (optimal_slip(mu0, hi, speed, locked_ratio) < target_slip
            < optimal_slip(mu0, lo, speed, locked_ratio)):
        raise ValueError(
            f"optimal slip {target_slip} is not reachable with mu0={mu0} at {speed} m/s"
            + (f" and locked ratio {locked_ratio}" if locked_ratio else "")
        )
    for _ in range(80):
        mid = math.sqrt(lo * hi)
        if optimal_slip(mu0, mid, speed, locked_ratio) > target_slip:
            lo = mid
        else:
            hi = mid
    return math.sqrt(lo * hi)
