"""Calibration of the onboard optimal-slip estimator (peak seeking on the tyre force): one table.

Rows as in ecu/calibration/table.py; the method and the role of each value:
ecu/floatref/peak_slip.py (the float twin, which uses them as they are) and
docs/ASSUMPTIONS.md "Onboard optimal slip"; ecu/firmware/calibration_q.py
`derive_peak()` turns them into the firmware's integers. The estimator
serves the ODAFNC's onboard reference (`--reference onboard`), so its table
sits beside the ODAFNC's.
"""
from __future__ import annotations

from dataclasses import dataclass

from ecu.calibration.table import param, positive

GRAVITY = 9.80665  # m/s^2: mu_veh = a / g
_WHY = "docs/ASSUMPTIONS.md, Onboard optimal slip"


@dataclass(frozen=True)
class PeakSlipCalibration:
    """Dither, slope estimate, peak seeking and surface-change watch of the estimator (SI)."""

    forget_s: float = positive(0.3, "s", "time constant of the forgetting over the blocks", _WHY)
    kappa: float = positive(16.0, "1/s", "d ln s_hat / dt per unit elasticity", _WHY)
    g_max: float = positive(0.5, "1", "|elasticity| used at most", _WHY)
    s_min: float = positive(0.03, "1 (slip)", "the lowest plausible optimal slip", _WHY, high=1.0)
    s_max: float = positive(0.40, "1 (slip)", "the highest plausible optimal slip", _WHY, high=1.0)
    dither: float = positive(0.15, "1", "relative dither amplitude", _WHY, high=1.0)
    dither_half: int = param(20, "periods", "cycles per half period of the dither (100 ms at "
                             "5 ms: 5 Hz)", _WHY, low=1)
    smooth_rate: float = positive(20.0, "1/s", "y_m approaches the dithered s_hat at this rate "
                                  "(2 beta of (43))", "(43); " + _WHY)
    box_shift: int = param(2, "1", "the force and slip are running means over 2^this cycles",
                           _WHY, low=0, high=8)
    mu_slow_s: float = positive(0.5, "s", "time constant of the slow mean of mu_veh", _WHY)
    jump_ratio: float = positive(0.35, "1", "relative change of mu_veh that counts as a "
                                 "surface change", _WHY)
    mu_floor: float = param(0.05, "1", "mu_veh's slow mean below this: no surface-change watch",
                            _WHY, low=0.0)
    prior: tuple = param(((0.19, 0.06), (0.80, 0.13), (1.17, 0.17)), "(1, 1 (slip))",
                         "the prior's peak (mu, slip) points of snow, wet and dry asphalt",
                         "Burckhardt's published curves (../shared/REFERENCES.md sets)")
    s_start: float = positive(0.20, "1 (slip)", "the desired slip before anything is known",
                              "mid-range of s_min..s_max", high=1.0)
    gate: float = positive(0.5, "1", "a block counts only if the slip stayed within +-this "
                           "s_hat of y_m (tracking)", _WHY)
    settle: int = param(100, "periods", "cycles after the start or a re-seed before a surface "
                        "change is looked for", _WHY, low=0)
    early_settle: int = param(60, "periods", "the first seed already then if mu_veh < early_mu "
                              "(low grip)", _WHY, low=0)
    early_mu: float = param(0.5, "1", "mu_veh below this at early_settle: low grip", _WHY,
                            low=0.0)
    skip: int = param(4, "periods", "cycles at the start of each block's window left out (the "
                      "slip's transition)", _WHY, low=0)
    lag: int = param(12, "periods", "cycles from a dither switch to the start of its window "
                     "(the slip's response)", _WHY, low=0)
    d_floor: float = positive(1.0e-4, "1", "the slip excursion sum D below this (relative to "
                              "s_hat): no slope yet", _WHY)
    tol_mu: float = param(0.5, "1", "the tolerances below apply while mu_veh's slow mean is "
                          "below this (low grip)", _WHY, low=0.0)
    gain_tol: float = param(0.2, "1", "the brake gain K_b is known to +-this (pad friction): "
                            "N is shrunk by it", _WHY, low=0.0, high=1.0)
    inertia_tol: float = param(0.2, "1", "the wheel's inertia I is known to +-this (rim and "
                               "tyre): the inertia term's part", _WHY, low=0.0, high=1.0)

    @property
    def box(self) -> int:
        """Cycles of the force's and the slip's running means."""
        return 1 << self.box_shift


DEFAULT_PEAK_SLIP = PeakSlipCalibration()
