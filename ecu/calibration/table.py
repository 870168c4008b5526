"""The calibration entry: one value with its name, unit, physical range, default and source.

A calibration is a frozen dataclass whose fields are declared with `param()`;
the field is the table row (the way panda/opendbc keep every safety limit as
a named constant with its reason, and an ASAP2/A2L file describes each
characteristic by name, unit, physical limits and conversion). `table(cls)`
reads the rows back; `--ecu-set` (ecu/settings.py), `abs-sim params` and the
docs' tables (tools/analysis/params_report.py) read them from there, so a
value, its unit and its range are typed once, beside each other.

A range is inclusive unless `low_open` (strictly above `low`); None: no bound
on that side. `fixed` names why a value cannot be set from the command line.
"""
from __future__ import annotations

from dataclasses import MISSING, dataclass, field, fields

PARAM = "param"  # the key of a field's metadata that holds its Param


@dataclass(frozen=True)
class Param:
    """One row of a calibration table (the field's name and default are added by `table`)."""

    unit: str
    description: str
    source: str  # paper equation, standard, or the written reason (docs/ASSUMPTIONS.md)
    low: float | None = None
    high: float | None = None
    low_open: bool = False  # the value must be strictly above `low`
    fixed: str | None = None  # why it cannot be set from the command line (None: settable)
    name: str = ""
    default: object = None

    def contains(self, value: float) -> bool:
        """True when `value` lies in the range."""
        if self.low is not None and (value < self.low or (self.low_open and value == self.low)):
            return False
        return self.high is None or value <= self.high


def param(default, unit: str, description: str, source: str, *, low: float | None = None,
          high: float | None = None, low_open: bool = False, fixed: str | None = None):
    """A dataclass field holding `default`, with its table row as metadata."""
    row = Param(unit, description, source, low, high, low_open, fixed)
    return field(default=default, metadata={PARAM: row})


def positive(default, unit: str, description: str, source: str, *, high: float | None = None):
    """A `param` that must be strictly above 0 (the code divides by it or takes its log)."""
    return param(default, unit, description, source, low=0.0, high=high, low_open=True)


def table(cal) -> tuple[Param, ...]:
    """The rows of a calibration class (its defaults) or instance (its values), in field order."""
    rows = []
    for f in fields(cal):
        row = f.metadata.get(PARAM)
        if row is None:
            raise TypeError(f"{f.name} of {cal!r} is not declared with param()")
        value = f.default if isinstance(cal, type) else getattr(cal, f.name)
        if value is MISSING:
            raise TypeError(f"{f.name} of {cal!r} has no default")
        rows.append(Param(row.unit, row.description, row.source, row.low, row.high, row.low_open,
                          row.fixed, f.name, value))
    return tuple(rows)


def rows(cal) -> dict[str, Param]:
    """`table(cal)` keyed by name."""
    return {p.name: p for p in table(cal)}
