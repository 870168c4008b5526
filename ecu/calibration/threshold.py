"""Calibration of the threshold ABS (ecu/baselines.py `ThresholdAbs`): one table.

The structure (which threshold switches which phase) is the Bosch control
cycle (Bosch Automotive Handbook, "Antilock braking system"); the handbook
gives no numbers, so every value here was chosen by the written reason
beside it and tuned on the `paper` scenario only (docs/ASSUMPTIONS.md,
"Threshold (production-style) baseline"). The mode manager, cut-off and the
ECU's wheel radius come from the ODAFNC's table (ecu/calibration/odafnc.py).
"""
from __future__ import annotations

from dataclasses import dataclass

from ecu.calibration.table import param, positive

G = 9.80665  # m/s^2 per g
_BOSCH = "Bosch control cycle; value tuned on `paper` (ASSUMPTIONS.md Threshold)"


@dataclass(frozen=True)
class ThresholdCalibration:
    """Thresholds and timings of the threshold ABS (rows as in ecu/calibration/table.py)."""

    # wheel circumferential acceleration R d(omega)/dt thresholds
    minus_a: float = param(
        -3.0 * G, "m/s^2", "-a: wheel deceleration threshold (hold, dump)",
        "well beyond the vehicle's ~1 g and the slip build-up; " + _BOSCH, high=0.0)
    plus_a: float = positive(0.8 * G, "m/s^2", "+a: the wheel clearly re-accelerates (hold)",
                             _BOSCH)
    plus_A: float = positive(1.2 * G, "m/s^2", "+A: a strong re-acceleration (full build)",
                             "'relatively high' (high mu); " + _BOSCH)
    lambda_1: float = positive(0.25, "1 (slip)", "slip switching threshold lambda_1 (slip from "
                               "the vehicle speed received)", _BOSCH, high=1.0)
    hold_recover_periods: int = param(4, "periods", "phase 4: hold length after the dump before "
                                      "the low-mu decision", _BOSCH, low=1)
    # the re-build is 5 to 10 times slower than the initial application (Bosch)
    rebuild_duty: float = positive(0.2, "1", "phase 7: duty of one build pulse (fraction of a "
                                   "period)", _BOSCH, high=1.0)
    rebuild_interval: int = param(1, "periods", "phase 7: one build pulse every this many "
                                  "periods (hold between)", _BOSCH, low=1)
    dump_pulse_duty: float = positive(1.0, "1", "low-mu cycle: duty of one dump pulse (fraction "
                                      "of a period)", _BOSCH, high=1.0)
    dump_pulse_interval: int = param(3, "periods", "low-mu cycle: one dump pulse every this many "
                                     "periods", _BOSCH, low=1)


DEFAULT_THRESHOLD = ThresholdCalibration()
