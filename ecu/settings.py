"""ECU calibration values by name: `--ecu-set NAME=VALUE` (docs/ASSUMPTIONS.md, "ECU settings").

NAME is a field of OdafncCalibration (ecu/calibration/odafnc.py), VALUE in
that field's SI unit; bools are true/false/1/0. Units, descriptions and
ranges are the calibration table's rows (ecu/calibration/table.py): `SETTINGS`
holds the settable ones, `FIXED` the others with the reason, both read from
the table, nothing typed here. After the values are applied the firmware's
integers are derived once (ecu/firmware/calibration_q.py `derive`, cached per
calibration) and checked to fit; the ECU built from the same calibration gets
that record. No I/O here: this module is ECU code.
"""
from __future__ import annotations

import math
from dataclasses import replace

from ecu.calibration import OdafncCalibration
from ecu.calibration.table import Param, table
from ecu.firmware.calibration_q import THETA_Q, FixedCalibration, derive, one_period_move_q8
from ecu.numbers import decimal, names_infinity, whole

#: The firmware's overflow analysis (ecu/firmware/adaptation.py) needs these of derive().
ADAPT_GAIN_LIMIT = 1 << 31  # the integer gain (Q8 per Q30 x 2^(shift - 30)): T gamma / b1 < 2^23 bar/s
M0_LIMIT = 1 << 27  # m0, Q8 bar/s: |theta_i| <= m0 keeps theta^T theta and theta^T varphi in int64
NORM2_LIMIT = float(1 << 63)  # ||theta||^2 (Q16) after one period of (36): int64

#: Every settable calibration value: its table row (unit, description, range, source).
SETTINGS: dict[str, Param] = {p.name: p for p in table(OdafncCalibration) if p.fixed is None}

#: Fields that are not settable, and why.
FIXED: dict[str, str] = {p.name: p.fixed for p in table(OdafncCalibration) if p.fixed is not None}

_TRUE, _FALSE = ("true", "1"), ("false", "0")


def _kind(cal: OdafncCalibration, name: str) -> type:
    """bool, int or float: the type of the field's value."""
    value = getattr(cal, name)  # None: a derived default (odd_ratio), set as a float
    return bool if isinstance(value, bool) else int if isinstance(value, int) else float


def settable(cal: OdafncCalibration) -> list[str]:
    """The names `--ecu-set` accepts for this calibration, in field order."""
    return [p.name for p in table(cal) if p.name not in FIXED]


def parse_value(name: str, text: str, kind: type, setting: Param | None = None):
    """VALUE of NAME=VALUE as `kind`, range-checked; ValueError with one line otherwise."""
    t = text.strip().lower()
    if kind is bool:
        if t in _TRUE or t in _FALSE:
            return t in _TRUE
        raise ValueError(f"{name} takes true/false/1/0, got {text!r}")
    unit = f" in {setting.unit}" if setting is not None and setting.unit not in ("1", "bool") else ""
    if kind is not int and names_infinity(t):
        raise ValueError(f"{name} takes a finite number{unit}, got {text!r}")
    value = whole(t, 12, signed=True) if kind is int else decimal(t)
    if value is None:  # ASCII only: float() would take '１' and '1_0'
        what = "an integer" if kind is int else "a number"
        raise ValueError(f"{name} takes {what}{unit}, got {text[:20]!r}")
    if not math.isfinite(value):
        raise ValueError(f"{name} takes a finite number{unit}, got {text!r}")
    if setting is not None:
        lo, hi = setting.low, setting.high
        if lo is not None and (value < lo or (setting.low_open and value == lo)):
            bound = f"above {lo:g}" if setting.low_open else f"at least {lo:g}"
            raise ValueError(f"{name} must be {bound}{unit}, got {text!r}")
        if hi is not None and value > hi:
            raise ValueError(f"{name} must be at most {hi:g}{unit}, got {text!r}")
    return value


def validate(cal: OdafncCalibration) -> FixedCalibration:
    """Conditions between fields and the firmware's integers, after all settings are applied:
    the firmware's record derived once for `cal` (the ECU gets the same); ValueError, one line."""
    if cal.supply_pressure <= cal.reservoir_pressure:
        raise ValueError(f"supply_pressure ({cal.supply_pressure:g} Pa) must exceed "
                         f"reservoir_pressure ({cal.reservoir_pressure:g} Pa)")
    if not cal.b1 < cal.k_o[0]:
        raise ValueError(f"b1 ({cal.b1:g} 1/s) must be below 2 omega_o ({cal.k_o[0]:g} 1/s): "
                         "(34) needs H(s)L(s) SPR")
    fc = derive(cal)  # the same calibration drives the firmware: its integers must fit
    if fc.adapt_gain >= ADAPT_GAIN_LIMIT:
        raise ValueError(f"gamma / b1 too large for the firmware's adaptation gain: T gamma / b1 = "
                         f"{cal.period * cal.gamma / cal.b1:.3g}, at most "
                         f"{ADAPT_GAIN_LIMIT / THETA_Q * 1e5:.3g} (ecu/firmware/adaptation.py)")
    if fc.m0 >= M0_LIMIT:
        raise ValueError(f"projection radius m0 = m0_factor x ||theta(0)|| = {fc.m0 / THETA_Q * 1e5:.3g} "
                         f"Pa/s too large for the firmware (at most {M0_LIMIT / THETA_Q * 1e5:.3g}); "
                         "lower m0_factor or omega_c, or raise the nominal g")
    theta_max = max(abs(int(t)) for t in fc.theta0)
    if theta_max >= M0_LIMIT:  # theta(0) itself must fit where the projection keeps theta
        raise ValueError(f"theta(0) too large for the firmware: its largest entry is "
                         f"{theta_max / THETA_Q * 1e5:.3g} Pa/s, at most {M0_LIMIT / THETA_Q * 1e5:.3g}")
    # one period of (36) from theta's radius must keep ||theta||^2 in int64
    radius = max(fc.m0, math.sqrt(sum(int(t) ** 2 for t in fc.theta0)))
    move = one_period_move_q8(fc)
    if (radius + move) ** 2 >= NORM2_LIMIT:
        raise ValueError(f"the adaptation gains (gamma, odd_ratio, table_ratio) are too large for "
                         f"the firmware: one period of (36) can move theta by "
                         f"{move / THETA_Q * 1e5:.3g} Pa/s, and from theta's radius "
                         f"({radius / THETA_Q * 1e5:.3g} Pa/s) ||theta||^2 would leave int64 "
                         "(ecu/firmware/adaptation.py)")
    return fc


def apply_settings(cal: OdafncCalibration, specs) -> OdafncCalibration:
    """`cal` with each NAME=VALUE of `specs` applied (later ones win); ValueError, one line."""
    names = settable(cal)
    changes = {}
    for spec in specs or ():
        name, sep, text = spec.partition("=")
        name = name.strip()
        if not sep:
            raise ValueError(f"{spec!r}: expected NAME=VALUE")
        if name in FIXED:
            raise ValueError(f"{name} cannot be set: {FIXED[name]}")
        if name not in names:
            raise ValueError(f"unknown ECU setting {name!r} (abs-sim params lists them)")
        changes[name] = parse_value(name, text, _kind(cal, name), SETTINGS[name])
    new = replace(cal, **changes)
    validate(new)  # derives the firmware's integers once; the ECU's construction reuses them
    return new


def describe(cal: OdafncCalibration) -> dict:
    """name -> {unit, default, type, description, min, min_exclusive, max, source} of every
    settable value: its table row, with its value in `cal` as the default."""
    out = {}
    for p in table(cal):
        if p.fixed is None:
            out[p.name] = {"unit": p.unit, "default": p.default, "type": _kind(cal, p.name).__name__,
                           "description": p.description, "min": p.low,
                           "min_exclusive": p.low_open, "max": p.high, "source": p.source}
    return out
