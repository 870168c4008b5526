"""Wheel positions: the one naming of per-wheel arrays, signals, messages and faults.

Every per-wheel array in every layer (plant state, sensors, the ECU's channels,
the trace, the KPIs) is indexed in the order of its car's tuple here. A DBC
signal of one wheel is its base name with the wheel's suffix (`WheelSpeed` +
`Front`), a message of one wheel its base with the upper-case position
(`ECU_CTRL_` + `FRONT`).
"""
from __future__ import annotations

#: The half vehicle of the paper: one wheel per axle.
HALF = ("front", "rear")
#: The two-track car: front left, front right, rear left, rear right.
FULL = ("FL", "FR", "RL", "RR")
#: Every known position, for parsing names a user types.
ALL = HALF + FULL


def suffix(wheel: str) -> str:
    """The signal-name suffix of a wheel: `Front`, `Rear`, `FL`, ..."""
    return wheel.capitalize() if wheel in HALF else wheel


def signal_names(base: str, wheels: tuple[str, ...] = HALF) -> tuple[str, ...]:
    """The per-wheel signals of one quantity, in wheel order: `WheelSpeedFront`, ..."""
    return tuple(base + suffix(w) for w in wheels)


def message_names(base: str, wheels: tuple[str, ...] = HALF) -> tuple[str, ...]:
    """The per-wheel messages of one kind, in wheel order: `ECU_CTRL_FRONT`, ..."""
    return tuple(base + w.upper() for w in wheels)


def index(wheel: str, wheels: tuple[str, ...] = HALF) -> int:
    """The array index of a wheel named by a user; ValueError (one line) for another name."""
    try:
        return wheels.index(wheel)
    except ValueError:
        raise ValueError(f"unknown wheel {wheel!r} (this car's wheels: {', '.join(wheels)})") from None


def column_names(base: str, wheels: tuple[str, ...] = HALF) -> tuple[str, ...]:
    """The per-wheel columns of a table (rows, CSV), in wheel order: `omega_f`, `omega_r`
    for the half car (the position's initial), `omega_fl`, ... for the two-track car."""
    return tuple(f"{base}_{w[0] if w in HALF else w.lower()}" for w in wheels)
