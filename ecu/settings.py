"""ECU calibration values by name: `--ecu-set NAME=VALUE` (docs/ASSUMPTIONS.md, "ECU settings").

NAME is a field of OdafncCalibration (ecu/calibration.py), VALUE in
that field's SI unit; bools are true/false/1/0. `SETTINGS` is the table of
units, descriptions and allowed ranges, keyed by field name. A field without
an entry still works (its type comes from its default; the value must be a
finite number); tests/test_settings.py asks every field to have an entry.
Fields that cannot be changed safely from the command line are in `FIXED`
with the reason. No I/O here: this module is ECU code.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

from ecu.numbers import decimal, names_infinity, whole
from ecu.firmware.calibration_q import THETA_Q, derive, one_period_move_q8
from ecu.calibration import OdafncCalibration

#: The firmware's overflow analysis (ecu/firmware/adaptation.py) needs these of derive().
ADAPT_GAIN_LIMIT = 1 << 31  # the integer gain (Q8 per Q30 x 2^(shift - 30)): T gamma / b1 < 2^23 bar/s
M0_LIMIT = 1 << 27  # m0, Q8 bar/s: |theta_i| <= m0 keeps theta^T theta and theta^T varphi in int64
NORM2_LIMIT = float(1 << 63)  # ||theta||^2 (Q16) after one period of (36): int64


@dataclass(frozen=True)
class Setting:
    """Unit, meaning and allowed range of one calibration value (bounds inclusive unless open)."""

    unit: str
    description: str
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # the value must be strictly above `low`


_POS = {"low": 0.0, "low_open": True}  # strictly positive
_NONNEG = {"low": 0.0}

#: Every settable calibration value: unit, description, range.
SETTINGS: dict[str, Setting] = {
    "omega_c": Setting("rad/s", "double pole of the tracking dynamics, K_c of (21)", high=1000.0, **_POS),
    "omega_o": Setting("rad/s", "double pole of the observer (24), K_o", high=5000.0, **_POS),
    "b1": Setting("1/s", "zero of L(s) = s + b1 of (34); needs b1 < 2 omega_o (SPR)", high=5000.0, **_POS),
    "sets_per_input": Setting("1", "Gaussian sets per input of (28)-(29); rules = sets^2", 2, 15),
    "e1_span": Setting("1 (slip)", "outer membership centres of e_hat_1 at +-e1_span", high=1.0, **_POS),
    "e2_span": Setting("1/s", "outer membership centres of e_hat_2 at +-e2_span", high=1000.0, **_POS),
    "g_nom_speed": Setting("m/s", "speed of the nominal g of (16) for theta(0), and of the speed "
                           "scheduling", 1.0, 100.0),
    "speed_scheduling": Setting("bool", "scale u by v / g_nom_speed (our addition, ASSUMPTIONS.md)"),
    "gamma": Setting("(Pa/s)/(slip s)/s", "adaptation gain of the update law (36); 0 freezes theta",
                     0.0, 1.0e18),
    "m0_factor": Setting("1", "projection radius m0 of (37) as a multiple of ||nominal theta(0)||",
                         high=1.0e6, **_POS),
    "rho": Setting("Pa/s", "bound of the robust term (42)", 0.0, 1.0e9),
    "alpha": Setting("1 (slip)", "boundary layer of the robust term (42)", high=1.0, **_POS),
    "cutoff_speed": Setting("m/s", "ABS off (plain braking) below this vehicle speed", 0.0, 50.0),
    "cutoff_hysteresis": Setting("m/s", "re-arm only above cutoff_speed + this", 0.0, 50.0),
    "min_brake_demand": Setting("1", "brake demand (fraction of full) below which the ECU is in "
                                "STANDBY", 0.0, 1.0),
    "wheel_radius": Setting("m", "the ECU's nominal wheel radius (slip (1), g of (16))", 0.1, 1.0),
    "wheel_inertia": Setting("kg m^2", "the ECU's nominal wheel inertia (g of (16))", high=100.0, **_POS),
    "brake_gain": Setting("N m/Pa", "the ECU's nominal brake gain K_b (g of (16))", high=1.0e-2, **_POS),
    "supply_pressure": Setting("Pa", "the ECU's nominal supply pressure at full demand (P_hat, "
                               "valve map); must exceed reservoir_pressure", high=1.0e8, **_POS),
    "reservoir_pressure": Setting("Pa", "the ECU's nominal reservoir pressure (P_hat, valve map)",
                                  0.0, 1.0e8),
    "build_gain": Setting("Pa^0.5/s", "the ECU's nominal build-valve gain of (11)", high=1.0e6, **_POS),
    "dump_gain": Setting("Pa^0.5/s", "the ECU's nominal dump-valve gain of (11)", high=1.0e6, **_POS),
    # valve map, valve dead times and adaptation (issue 9)
    "valve_hold": Setting("bool", "valve map with a hold phase (true) or the paper's complementary "
                          "map d_b + d_d = 1 (false)"),
    "build_valve_delay": Setting("s", "the ECU's model of the build valve's dead time", 0.0, 0.1),
    "dump_valve_delay": Setting("s", "the ECU's model of the dump valve's dead time", 0.0, 0.1),
    "theta0_scale": Setting("1", "theta(0) = this x the nominal rule table (0: no prior knowledge); "
                            "m0 stays derived from the nominal table", 0.0, 100.0),
    "odd_ratio": Setting("1", "weight of the odd part of phi in the extended update law (36) "
                         "(0: no odd term; default: derived, odd_ratio_zero_knowledge x "
                         "(1 - theta0_scale), 0 for theta0_scale >= 1)", 0.0, 1.0e6),
    "odd_ratio_zero_knowledge": Setting("1", "odd_ratio derived for theta0_scale = 0 when "
                                        "odd_ratio is not set (linear down to 0 at "
                                        "theta0_scale = 1; default 0)", 0.0, 1.0e6),
    "table_ratio": Setting("1", "weight of the nominal table's direction in the extended update "
                           "law (36): learns the rules' common gain (0: off)", 0.0, 1.0e5),
}

#: Fields that are not settable, and why.
FIXED: dict[str, str] = {
    "period": "the ECU period is the PWM period and the DBC cycle time (5 ms, dbc/abs.dbc); the "
              "plant runs on it too",
    "channels": "the node and the DBC carry two wheels (the paper's half vehicle)",
}

_TRUE, _FALSE = ("true", "1"), ("false", "0")


def _kind(cal: OdafncCalibration, name: str) -> type:
    """bool, int or float: the type of the field's value."""
    value = getattr(cal, name)  # None: a derived default (odd_ratio), set as a float
    return bool if isinstance(value, bool) else int if isinstance(value, int) else float


def settable(cal: OdafncCalibration) -> list[str]:
    """The names `--ecu-set` accepts for this calibration, in field order."""
    return [f.name for f in fields(cal) if f.name not in FIXED]


def parse_value(name: str, text: str, kind: type, setting: Setting | None):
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


def _check(cal: OdafncCalibration) -> None:
    """Conditions between fields, after all settings are applied."""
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
        changes[name] = parse_value(name, text, _kind(cal, name), SETTINGS.get(name))
    new = replace(cal, **changes)
    _check(new)
    return new


def describe(cal: OdafncCalibration) -> dict:
    """name -> {unit, default, type, description, min, max} of every settable value."""
    out = {}
    for name in settable(cal):
        s = SETTINGS.get(name)
        out[name] = {
            "unit": s.unit if s else "", "default": getattr(cal, name),
            "type": _kind(cal, name).__name__,
            "description": s.description if s else "(no table entry in ecu/settings.py)",
            "min": s.low if s else None, "min_exclusive": bool(s and s.low_open),
            "max": s.high if s else None,
        }
    return out
