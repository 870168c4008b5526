"""Slip (1) and the tracking error e_1, float reference: from physical speeds.

| paper  | code          | unit  |
|--------|---------------|-------|
| lambda | slip()        | -     |
| y_m    | ref           | -     |
| e_1    | error()       | -     |
| R      | radius        | m     |
| omega  | wheel_speed   | rad/s |
| v      | vehicle_speed | m/s   |

The vehicle speed is floored at SPEED_FLOOR so that (1) stays finite at a
stop; the firmware's floor (ecu/firmware/calibration_q.py) is the same value.
"""
from __future__ import annotations

from ecu.calibration.odafnc import SPEED_FLOOR  # m/s: the denominator of (1) near a stop


def slip(wheel_speed: float, vehicle_speed: float, radius: float) -> float:
    """Eq. (1): lambda = 1 - R omega / max(v, SPEED_FLOOR)."""
    return 1.0 - radius * wheel_speed / max(vehicle_speed, SPEED_FLOOR)


def error(ref: float, lam: float) -> float:
    """e_1 = y_m - y (the tracking error of the paper)."""
    return ref - lam


def slips(wheel_speeds, vehicle_speed: float, radius: float) -> tuple[float, ...]:
    """Eq. (1) for every channel."""
    return tuple(slip(w, vehicle_speed, radius) for w in wheel_speeds)
