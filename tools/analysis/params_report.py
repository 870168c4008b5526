"""Derived figures of the chosen parameters, for docs/ASSUMPTIONS.md (`abs-sim params`), and
the calibration tables of ecu/calibration/ as Markdown (`calibration_markdown`)."""
from __future__ import annotations

from ecu.calibration import DEFAULT_CALIBRATION, TABLES, table as calibration_rows
from ecu.settings import describe
from plant.params import BAR, DEFAULT_PARAMS, VehicleParams
from plant.road_observer import TRANSITION_DELAY, TRANSITION_RATE, Transition
from plant.scenario import load_scenario
from plant.surfaces import CALIBRATION, SURFACES
from tools.analysis.tables import render, table

SPEEDS = (33.33, 25.0, 15.0, 10.0, 5.0, 3.0)


def lock_pressures(surface_name: str, speed: float, p: VehicleParams = DEFAULT_PARAMS) -> tuple[float, float]:
    """Pressure (bar) at which each wheel's brake torque K_b (P - P_release) equals its peak
    tyre torque, both wheels braking at the optimum with the load transfer of (8)-(9)."""
    s = SURFACES[surface_name]
    lam = s.optimum_at(speed)
    phi = s.force_ratio(lam, speed)
    n_f = p.half_weight * (p.b_r + p.cg_height * phi) / p.wheelbase
    n_r = p.half_weight - n_f
    return tuple((n * phi * p.wheel_radius / kb + p.release_pressure) / BAR
                 for n, kb in zip((n_f, n_r), p.brake_gains))


def report() -> dict:
    """All derived figures as a dictionary."""
    p = DEFAULT_PARAMS
    build_max = p.build_gain * (p.supply_pressure - p.reservoir_pressure) ** 0.5 / BAR
    build_at_0 = p.max_build_gradient / BAR
    dump_max = p.dump_gain * (p.supply_pressure - p.reservoir_pressure) ** 0.5 / BAR
    surfaces = []
    for row in CALIBRATION:
        s = SURFACES[row.name]
        surfaces.append({
            "name": row.name, "mu0": s.mu0, "png": s.png, "paper_optimal_slip": row.paper_optimal_slip,
            "reference_speed": row.reference_speed,
            "optimum_at": {v: s.optimum_at(v) for v in SPEEDS},
            "locked_ratio": s.locked_ratio,
            "peak_force_ratio_at_reference": s.force_ratio(s.optimum_at(row.reference_speed),
                                                           row.reference_speed),
        })
    paper = load_scenario("paper", "paper")  # the paper car's figures
    levels = [seg.surface.optimal_slip for seg in paper.segments]
    transitions = [Transition(paper.segment_starts()[i], levels[i - 1], levels[i])
                   for i in range(1, len(levels))]
    return {
        "build_gradient_bar_s": {"at_reservoir_pressure": build_max, "at_0_bar": build_at_0},
        "dump_gradient_bar_s_from_supply": dump_max,
        "lock_pressure_dry_bar": {v: lock_pressures("dry", v) for v in (33.33, 25.0, 10.0)},
        "surfaces": surfaces,
        "transitions": [{"t_change": t.t_change, "from": t.y_from, "to": t.y_to, "c1": 1.0,
                         "c2": t.c2, "c3": t.c3, "beta": TRANSITION_RATE,
                         "midpoint_time": t.t_change + TRANSITION_DELAY} for t in transitions],
        "ecu_settings": describe(DEFAULT_CALIBRATION),  # the names of --ecu-set NAME=VALUE
    }


def _tables(r: dict) -> tuple[list[str], list[tuple[tuple, list[tuple]]]]:
    """The report's summary lines and its tables as (header, rows)."""
    lines = [
        f"max build gradient: {r['build_gradient_bar_s']['at_0_bar']:.0f} bar/s at 0 bar, "
        f"{r['build_gradient_bar_s']['at_reservoir_pressure']:.0f} bar/s at the reservoir pressure",
        f"max dump gradient (from the full supply pressure): {r['dump_gradient_bar_s_from_supply']:.0f} bar/s",
        "lock pressure on dry (front, rear): " + ", ".join(
            f"{v:g} m/s: {f:.0f} / {b:.0f} bar" for v, (f, b) in r["lock_pressure_dry_bar"].items()),
    ]
    surfaces = (("surface", "mu0", "PNG s/m", "paper optimum", "at speed m/s")
                + tuple(f"opt. at {v:g}" for v in SPEEDS) + ("peak F/N",),
                [(s["name"], f"{s['mu0']:.2f}", f"{s['png']:.3f}", f"{s['paper_optimal_slip']:.2f}",
                  f"{s['reference_speed']:g}") + tuple(f"{s['optimum_at'][v]:.3f}" for v in SPEEDS)
                 + (f"{s['peak_force_ratio_at_reference']:.3f}",) for s in r["surfaces"]])
    transitions = (("change at s", "from", "to", "c1", "c2", "c3", "midpoint at s"),
                   [(f"{t['t_change']:.2f}", f"{t['from']:.2f}", f"{t['to']:.2f}", "1", f"{t['c2']:.1f}",
                     f"{t['c3']:.3f}", f"{t['midpoint_time']:.3f}") for t in r["transitions"]])
    settings = [(name, e["unit"], _default(e["default"]), _range(e["min"], e["max"], e["min_exclusive"]),
                 e["description"]) for name, e in r["ecu_settings"].items()]
    return lines, [surfaces, transitions, (("name", "unit", "default", "range", "meaning"), settings)]


def _range(low, high, low_open: bool) -> str:
    """A table row's range as text: '> 0, <= 1000', '>= 2', '-' when unbounded."""
    lo = "" if low is None else f"{'>' if low_open else '>='} {low:g}"
    hi = "" if high is None else f"<= {high:g}"
    return ", ".join(x for x in (lo, hi) if x) or "-"


def _default(d) -> str:
    """A default as text (None: derived from other values, as odd_ratio; a tuple: its items)."""
    if isinstance(d, tuple):
        return "(" + ", ".join(_default(x) for x in d) + ")"
    return "derived" if d is None else str(d).lower() if isinstance(d, bool) else f"{d:g}"


def _cell(text: str) -> str:
    """Text safe in a Markdown table cell."""
    return text.replace("|", "\\|")


def calibration_markdown(tables: dict | None = None) -> str:
    """Every calibration table (ecu/calibration/ TABLES) as Markdown: per table a heading and
    name | unit | default | range | source, one row per value, in field order; values that
    `--ecu-set` cannot change are marked "(fixed)" after their name."""
    out = []
    for key, (cal, what) in (TABLES if tables is None else tables).items():
        out += ["" if out else None, f"### {key}: {what}", "",
                "| name | unit | default | range | source |", "|---|---|---|---|---|"]
        for p in calibration_rows(cal):
            name = f"{p.name} (fixed)" if p.fixed else p.name
            out.append("| " + " | ".join(_cell(c) for c in (
                name, p.unit, _default(p.default), _range(p.low, p.high, p.low_open), p.source))
                + " |")
    return "\n".join(x for x in out if x is not None)


def markdown() -> str:
    """The report as Markdown tables (docs/ASSUMPTIONS.md)."""
    lines, tables = _tables(report())
    out = list(lines)
    for i, (head, rows) in enumerate(tables):
        out += ["", "ECU settings (--ecu-set NAME=VALUE):", ""] if i == 2 else [""]
        out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        out += ["| " + " | ".join(row) + " |" for row in rows]
    return "\n".join(out)


def text() -> str:
    """The report as aligned text tables (rich; plain when not on a terminal)."""
    lines, tables = _tables(report())
    (s_head, s_rows), (t_head, t_rows), (e_head, e_rows) = tables
    return render("The paper's car (--preset paper) and the ECU calibrated for it; the "
                  "realistic car's figures: docs/ASSUMPTIONS.md, \"Cars\".", "",
                  "\n".join(lines), "", table(s_head, s_rows), "", table(t_head, t_rows), "",
                  "ECU settings (--ecu-set NAME=VALUE; the paper car's defaults, the realistic "
                  "car's: docs/ASSUMPTIONS.md, \"Controller on the realistic car\"):",
                  table(e_head, e_rows, right=(2,)))
