"""The tables in docs/ and README.md that the code produces, regenerated between markers.

A generated block in a Markdown file is

    <!-- generated: NAME (abs-sim docs --write) -->
    ...what TABLES[NAME] renders...
    <!-- end generated -->

`write(root)` replaces every block's body by what its table renders now;
`check(root)` names the blocks whose committed body differs (and the tables
whose marker is missing), so a test fails when the docs go stale
(tests/test_docs_tables.py). Everything between the markers belongs to the
command: prose goes outside them.

The slow tables (the reproduction, the onboard estimator, the ablation,
R13-H and the fault campaign) share one computation per kind (`Runs`): the
fourteen scenario reports of the reproduction feed five tables, one
campaign run feeds three. Measured timing figures (docs/BENCHMARKS.md) depend
on the machine and are not regenerated here.
"""
from __future__ import annotations

import re
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Callable

import dbc
from plant.scenario import BUILTIN_NAMES, load_scenario
from tools.analysis import params_report, timing
from tools.analysis.kpi import pressure_cycle_rate, trace_kpis
from tools.analysis.report import kpi_table, run_kpis
from tools.harness.faults import registry as fault_registry
from tools.harness.closedloop import RunConfig, run
from tools.studies import campaign, r13h, reproduction

#: The marker pair around a generated block.
BEGIN = "<!-- generated: {name} (abs-sim docs --write) -->"
END = "<!-- end generated -->"
_BLOCK = re.compile(r"<!-- generated: (?P<name>[\w.-]+) \(abs-sim docs --write\) -->\n"
                    r"(?P<body>.*?)" + re.escape(END), re.S)

#: The held-out scenarios of the reproduction (written after the tuning, never used for it).
HELDOUT = ("heldout-wet-ice", "heldout-snow-dry", "heldout-heavy-mixed")
#: The built-in mu-jump scenarios.
JUMPS = tuple(n for n in BUILTIN_NAMES if n.startswith("jump-"))
#: The paper's own figures (Section 6, Fig. 7 e): distance m, time s.
PAPER = {"odafnc/table": (75.33, 6.16), "odafnc/fixed:0.2": (88.88, 7.88)}
#: The ECU of R13-H's table: every controller the command lists.
R13H_CONTROLLERS = ("odafnc", "threshold", "bang-bang", "no-abs")
#: The scenarios of the realistic-bench table: the built-ins but custom-split, whose custom
#: surface is the Dugoff tyre's, and the two whose stops on Burckhardt's ice (peak 0.05) last
#: 40-90 s, too long for the table's check in CI.
BENCH_SCENARIOS = tuple(n for n in BUILTIN_NAMES
                        if n not in ("custom-split", "jump-dry-ice-early", "snow-ice"))
#: The runs of the realistic-bench table, (label, controller, reference): the bound first.
BENCH_RUNS = (("bound", "ideal-actuator", "optimizer"), ("no ABS", "no-abs", "table"),
              ("fixed 0.2", "odafnc", "fixed:0.2"), ("bang-bang", "bang-bang", "table"),
              ("threshold", "threshold", "table"), ("ODAFNC table", "odafnc", "table"),
              ("ODAFNC onboard", "odafnc", "onboard"))
#: Bit rates of the CAN timing table: (nominal, data phase or None for no bit-rate switch).
TIMING_RATES = ((500_000, 2_000_000), (500_000, 4_000_000), (500_000, None),
                (250_000, 2_000_000), (125_000, 2_000_000), (1_000_000, 5_000_000))


def _docs_data_path(name: str) -> Path:
    """A scenario file of the checkout's docs/data/ (the weak-brake cars of the oracle check)."""
    return Path(__file__).resolve().parents[2] / "docs" / "data" / f"{name}.toml"


def _heldout_path(name: str) -> Path:
    """A held-out scenario file of the checkout's tests/data/scenarios/."""
    return Path(__file__).resolve().parents[2] / "tests" / "data" / "scenarios" / f"{name}.toml"


class Runs:
    """The slow computations, each done once and shared by the tables that need it."""

    @cached_property
    def reports(self) -> list[dict]:
        """The reproduction report of every built-in and held-out scenario (float64 ECU),
        with the pressure-cycle rates of its threshold, bang-bang and ODAFNC runs."""
        # the reproduction is the paper's plant (abs-sim reproduce's preset)
        scenarios = [load_scenario(n, "paper") for n in BUILTIN_NAMES]
        scenarios += [load_scenario(str(_heldout_path(n)), "paper") for n in HELDOUT]
        out = []
        for sc in scenarios:
            r = reproduction.scenario_report(sc, RunConfig(sc))
            traces = r.pop("traces")
            r["cycle_rates"] = {name: pressure_cycle_rate(tr.t, tr.pressure, tr.mode == 1)
                                for name, tr in traces.items()
                                if name in ("threshold", "bang-bang/table", "odafnc/table")}
            out.append(r)
        return out

    def report(self, name: str) -> dict:
        """The reproduction report of one scenario by name."""
        return next(r for r in self.reports if r["scenario"] == name)

    @cached_property
    def onboard(self) -> list[dict]:
        """The onboard optimal-slip estimator against the oracles, every built-in (firmware)."""
        return reproduction.onboard_rows([load_scenario(n, "paper") for n in BUILTIN_NAMES])

    @cached_property
    def ablation(self) -> list[dict]:
        """The adaptation ablation on `paper` (firmware)."""
        return reproduction.ablation_rows()

    @cached_property
    def r13h(self) -> list[dict]:
        """The R13-H report of every controller of the table (table reference, firmware), on
        the paper's car (docs/REGULATION.md reads its numbers)."""
        return [r13h.r13h_report(c, preset="paper") for c in R13H_CONTROLLERS]

    @cached_property
    def campaign(self) -> dict:
        """The fault campaign without the process kills, whose instant varies from run to run."""
        return campaign.campaign(tuple(f for f in campaign.FULL if not f.startswith("kill:")),
                                 preset="paper")  # docs/RELIABILITY.md reads its numbers

    @cached_property
    def oracle(self) -> list[tuple[str, dict]]:
        """(scenario, {controller: stopping distance}) of the oracle and the two bounds, the
        optimizer reference, on ORACLE_SCENARIOS (the paper's plant)."""
        out = []
        for name in ORACLE_SCENARIOS:
            sc = load_scenario(name if name in BUILTIN_NAMES else str(_docs_data_path(name)),
                               "paper")
            out.append((name, {c: trace_kpis(run(RunConfig(sc, c, "optimizer")))
                               ["stopping_distance_m"] for c in ORACLE_CONTROLLERS}))
        return out

    @cached_property
    def bench(self) -> list[tuple[str, dict]]:
        """(scenario, {label: KPIs}) of BENCH_RUNS on BENCH_SCENARIOS on the realistic car (the
        firmware ECU)."""
        out = []
        for name in BENCH_SCENARIOS:
            sc = load_scenario(name, "realistic")
            runs = {}
            for label, controller, reference in BENCH_RUNS:
                cfg = RunConfig(sc, controller, reference, "fixed")
                runs[label] = run_kpis(run(cfg), cfg, controller != "ideal-actuator")
            out.append((name, runs))
        return out

    @cached_property
    def paper_kpis(self) -> dict:
        """The KPIs of `abs-sim simulate --scenario paper` (= `abs-sim run --scenario paper`)."""
        cfg = RunConfig(load_scenario("paper"), ecu="fixed", reference="onboard")
        return run_kpis(run(cfg), cfg, True)


# -- the tables -------------------------------------------------------------------------------

def _m_s(k: dict) -> str:
    return f"{k['stopping_distance_m']:.2f} m, {k['stopping_time_s']:.2f} s"


def _f(x, fmt: str, none: str = "-") -> str:
    return none if x is None else format(x, fmt)


def beside_paper(runs: Runs) -> str:
    """Our runs of `paper` beside the paper's figures."""
    k = runs.report("paper")["runs"]
    rows = (("ODAFNC tracking the optimal slips (`--reference table`)", "odafnc/table"),
            ("ODAFNC at fixed 0.2 (`--reference fixed:0.2`)", "odafnc/fixed:0.2"),
            ("ODAFNC with the optimizer reference (`--reference optimizer`)", "odafnc/optimizer"),
            ("actuator bound: `--controller ideal-actuator --reference optimizer`",
             "ideal-actuator/optimizer"),
            ("tyre-only limit: `--controller ideal --reference optimizer`", "ideal/optimizer"),
            ("bang-bang on the slip error (table reference)", "bang-bang/table"),
            ("threshold: production-style rule-based ABS (`--controller threshold`)", "threshold"),
            ("no ABS", "no-abs"))
    out = ["| run | paper | ours | slip RMS front / rear |", "|---|---|---|---|"]
    for label, name in rows:
        paper = "-" if name not in PAPER else "%.2f m, %.2f s" % PAPER[name]
        rms = k[name]["slip_rms_error"]
        out.append(f"| {label} | {paper} | {_m_s(k[name])} | "
                   f"{_f(rms['front'], '.3f', 'n/a')} / {_f(rms['rear'], '.3f', 'n/a')} |")
    return "\n".join(out)


def gap(runs: Runs) -> str:
    """The decomposition of `paper`'s gap to the tyre-only limit."""
    r = runs.report("paper")
    out = ["| part | how it is measured | metres |", "|---|---|---|"]
    for part in reproduction.PARTS:
        label, how = reproduction.PART_TEXT[part]
        out.append(f"| {label} | {how} | {r['gap'][part]:+.2f} |")
    out.append(f"| **to the actuator bound** | ODAFNC(table) - ideal-actuator(optimizer): the last "
               f"four | **{r['gap_to_actuator_bound_m']:+.2f}** |")
    out.append(f"| **to the tyre-only limit** | ODAFNC(table) - ideal(optimizer): all five | "
               f"**{r['gap_to_limit_m']:+.2f}** |")
    return "\n".join(out)


#: The scenarios the oracle checks the bounds on: the paper's road, a heavy car (dry, then
#: wet), two mu-jumps, and two heavy cars with 40 % weaker brakes (docs/data/: the supply
#: cannot hold the front wheel on its optimum on dry).
#: The oracle check's rows, on the paper's plant (the realistic car's oracle costs about
#: twice as much a period and is too slow for the table's check in CI: docs/REPRODUCTION.md
#: quotes its figures with their commands).
ORACLE_SCENARIOS = ("paper", "dry-heavy", "jump-dry-ice", "jump-ice-dry", "weak-brakes",
                    "weak-brakes-ice-dry")
ORACLE_CONTROLLERS = ("ideal", "ideal-actuator", "oracle", "no-abs")


def oracle_check(runs: Runs) -> str:
    """The actuator bound against the brute-force oracle (plant/bounds.py Oracle)."""
    lines = ["| scenario | ideal (tyre only) | ideal-actuator (the bound) | oracle | "
             "bound / oracle | no ABS |",
             "|---|---|---|---|---|---|"]
    for name, d in runs.oracle:
        lines.append(f"| {name} | {d['ideal']:.3f} m | {d['ideal-actuator']:.3f} m | "
                     f"{d['oracle']:.3f} m | {d['ideal-actuator'] / d['oracle']:.4f} | "
                     f"{d['no-abs']:.3f} m |")
    return "\n".join(lines)


def mu_jumps(runs: Runs) -> str:
    """The mu-jumps and the held-out scenarios against the actuator bound."""
    out = ["| scenario | actuator bound m | ODAFNC (table) m | / bound | ODAFNC (optimizer) / bound "
           "| lock s |", "|---|---|---|---|---|---|"]
    for name in JUMPS + HELDOUT:
        r = runs.report(name)
        k = r["runs"]["odafnc/table"]
        out.append(f"| {name} | {r['actuator_bound_m']:.2f} | {k['stopping_distance_m']:.2f} | "
                   f"{r['odafnc_ratio_to_actuator_bound']:.3f} | "
                   f"{r['odafnc_optimizer_ratio_to_actuator_bound']:.3f} | {k['wheel_lock_s']:.2f} |")
    return "\n".join(out)


def threshold_table(runs: Runs) -> str:
    """The production-style threshold ABS beside bang-bang, the ODAFNC and the limit."""
    out = ["| scenario | threshold m | RMS front/rear | lock s | cycles/s front/rear | bang-bang m | "
           "ODAFNC table m | ODAFNC fixed 0.2 m | limit m |", "|---|---|---|---|---|---|---|---|---|"]
    for r in runs.reports:
        k = r["runs"]
        rms = k["threshold"]["slip_rms_error"]
        rates = r["cycle_rates"]["threshold"]
        out.append(f"| {r['scenario']} | {k['threshold']['stopping_distance_m']:.2f} | "
                   f"{_f(rms['front'], '.3f')} / {_f(rms['rear'], '.3f')} | "
                   f"{k['threshold']['wheel_lock_s']:.2f} | "
                   f"{_f(rates[0], '.1f')} / {_f(rates[1], '.1f')} | "
                   f"{k['bang-bang/table']['stopping_distance_m']:.2f} | "
                   f"{k['odafnc/table']['stopping_distance_m']:.2f} | "
                   f"{k['odafnc/fixed:0.2']['stopping_distance_m']:.2f} | {r['limit_m']:.2f} |")
    return "\n".join(out)


def cycle_rates(runs: Runs) -> str:
    """The pressure-cycle rates of the three controllers, lowest and highest over the scenarios."""
    out = ["| controller | cycles/s, lowest | cycles/s, highest |", "|---|---|---|"]
    for name in ("threshold", "bang-bang/table", "odafnc/table"):
        rates = [x for r in runs.reports for x in r["cycle_rates"][name] if x is not None]
        out.append(f"| {name} | {min(rates):.1f} | {max(rates):.1f} |")
    return "\n".join(out)


def reproduce_all(runs: Runs) -> str:
    """`abs-sim reproduce --markdown` over every built-in and held-out scenario."""
    return reproduction.markdown(runs.reports)


def onboard(runs: Runs) -> str:
    """`abs-sim reproduce --onboard --markdown`."""
    return reproduction.onboard_markdown(runs.onboard)


def ablation(runs: Runs) -> str:
    """The adaptation ablation on `paper`."""
    return reproduction.ablation_markdown(runs.ablation)


def r13h_tables(runs: Runs) -> str:
    """`abs-sim r13h` of every controller of the table, one after the other."""
    return "\n\n".join(r13h.markdown(r).rstrip("\n") for r in runs.r13h)


def _campaign_rows(runs: Runs, keep: Callable[[str], bool]) -> dict:
    result = dict(runs.campaign)
    result["rows"] = [r for r in result["rows"] if r["fault"] == "nominal" or keep(r["fault"])]
    return result


def campaign_table(runs: Runs) -> str:
    """`abs-sim campaign --markdown` without the process kills."""
    return campaign.markdown(runs.campaign).rstrip("\n")


def _base(fault: str) -> str:
    return fault.split(" ")[0]


def campaign_sensor(runs: Runs) -> str:
    """The sensor-fault rows of the campaign."""
    kinds = {k.kind for k in fault_registry.kinds(fault_registry.SENSORS)}
    return campaign.markdown(_campaign_rows(runs, lambda f: _base(f).split(":")[0] in kinds)).rstrip("\n")


def campaign_attacks(runs: Runs) -> str:
    """The attack rows of the campaign (`abs-sim campaign --attacks`)."""
    attacks = {_base(f) for f in campaign.ATTACK}
    return campaign.markdown(_campaign_rows(runs, lambda f: _base(f) in attacks)).rstrip("\n")


def sample_output(runs: Runs) -> str:
    """The KPI table `abs-sim run --scenario paper` (and `abs-sim simulate`) prints."""
    return "```\n" + kpi_table(runs.paper_kpis).rstrip("\n") + "\n```"


#: The package's CAN database.
DBC_PATH = Path(dbc.__file__).parent / "abs.dbc"


def _timing(bitrate: int, data_bitrate: int | None) -> dict:
    return timing.analyse(timing.load_database(str(DBC_PATH)), bitrate=bitrate, data_bitrate=data_bitrate)


def timing_text(runs: Runs) -> str:
    """`abs-sim timing` at the default rates."""
    return "```\n" + timing.text(_timing(500_000, 2_000_000)).rstrip("\n") + "\n```"


def _rate(bits: int) -> str:
    return f"{bits // 1_000_000} M" if bits % 1_000_000 == 0 else f"{bits // 1000} k"


def timing_rates(runs: Runs) -> str:
    """Bus load, worst WCRT and verdict of the DBC at other bit rates."""
    out = ["| nominal / data phase | load | worst WCRT | verdict |", "|---|---|---|---|"]
    for nominal, data in TIMING_RATES:
        r = _timing(nominal, data)
        label = f"{_rate(nominal)}, no bit-rate switch" if data is None else f"{_rate(nominal)} / {_rate(data)}"
        if (nominal, data) == TIMING_RATES[0]:
            label += " (default)"
        analysed = [m for m in r["messages"] if m["period_ms"] is not None]
        wcrts = [m["wcrt_ms"] for m in analysed]
        worst = "-" if any(w is None for w in wcrts) else f"{max(wcrts):.3f} ms"
        late = [m["name"] for m in analysed if not m["schedulable"]]
        verdict = "schedulable" if r["schedulable"] else "NOT schedulable"
        if late and r["bus_load_worst_case"] < 1:
            verdict += f" ({', '.join(late)} late)"
        out.append(f"| {label} | {r['bus_load_worst_case'] * 100:.2f} % | {worst} | {verdict} |")
    return "\n".join(out)


def dbc_frames(runs: Runs) -> str:
    """Every frame of dbc/abs.dbc: identifier, length, cycle time, format, senders, receivers."""
    db = timing.load_database(str(DBC_PATH))
    out = ["| frame | id | bytes | cycle ms | format | sender | receivers | signals |",
           "|---|---|---|---|---|---|---|---|"]
    for m in sorted(db.messages, key=lambda m: m.frame_id):
        receivers = sorted({r for s in m.signals for r in s.receivers})
        cycle = m.cycle_time if m.cycle_time else "-"
        fmt = "CAN FD" if m.is_fd else "classic"
        out.append(f"| {m.name} | 0x{m.frame_id:03X} | {m.length} | {cycle} | {fmt} | "
                   f"{', '.join(m.senders) or '-'} | {', '.join(receivers) or '-'} | "
                   f"{', '.join(s.name for s in m.signals)} |")
    return "\n".join(out)


def fault_kinds(runs: Runs) -> str:
    """The fault kinds of `--fault KIND[:ARGS]` with their syntax (`abs-sim faults`, from the
    registry of tools/harness/faults/)."""
    return "```\n" + fault_registry.describe() + "\n```"


def realistic_bench(runs: Runs) -> str:
    """The built-in scenarios on the realistic car: each controller's stop over the bound, and
    its wheel lock above 10 km/h where it has any."""
    labels = [label for label, _, _ in BENCH_RUNS[1:]]
    lines = ["| scenario | bound m | " + " | ".join(labels) + " |",
             "|---|---|" + "---|" * len(labels)]
    for name, k in runs.bench:
        bound = k["bound"]["stopping_distance_m"]
        cells = []
        for label in labels:
            d, lock = k[label]["stopping_distance_m"], k[label]["wheel_lock_s"] or 0.0
            cell = "-" if d is None else f"{d / bound:.3f}"
            cells.append(cell + (f" (lock {lock:.2f} s)" if lock > 0.0 else ""))
        lines.append(f"| {name} | {bound:.2f} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def params(runs: Runs) -> str:
    """`abs-sim params --markdown`."""
    return params_report.markdown().rstrip("\n")


def calibration(runs: Runs) -> str:
    """The calibration of every controller and block in one table each (`abs-sim params
    --calibration`)."""
    return params_report.calibration_markdown().rstrip("\n")


@dataclass(frozen=True)
class Table:
    """One generated block: its name, the file it lives in, what renders it, whether it is slow."""

    name: str
    path: str
    render: Callable[[Runs], str] = field(repr=False)
    slow: bool = False


#: Every generated block, by name.
TABLES = {t.name: t for t in (
    Table("sample-output", "README.md", sample_output),
    Table("reproduce-beside-paper", "docs/REPRODUCTION.md", beside_paper, True),
    Table("reproduce-gap", "docs/REPRODUCTION.md", gap, True),
    Table("reproduce-mu-jumps", "docs/REPRODUCTION.md", mu_jumps, True),
    Table("reproduce-threshold", "docs/REPRODUCTION.md", threshold_table, True),
    Table("reproduce-cycle-rates", "docs/REPRODUCTION.md", cycle_rates, True),
    Table("reproduce-ablation", "docs/REPRODUCTION.md", ablation, True),
    Table("reproduce-onboard", "docs/REPRODUCTION.md", onboard, True),
    Table("reproduce-all", "docs/REPRODUCTION.md", reproduce_all, True),
    Table("oracle-check", "docs/REPRODUCTION.md", oracle_check, True),
    Table("realistic-bench", "docs/REPRODUCTION.md", realistic_bench, True),
    Table("timing", "docs/CAN_TIMING.md", timing_text),
    Table("timing-rates", "docs/CAN_TIMING.md", timing_rates),
    Table("dbc-frames", "docs/CAN_TIMING.md", dbc_frames),
    Table("params", "docs/ASSUMPTIONS.md", params),
    Table("calibration", "docs/ASSUMPTIONS.md", calibration),
    Table("r13h", "docs/REGULATION.md", r13h_tables, True),
    Table("fault-kinds", "docs/RELIABILITY.md", fault_kinds),
    Table("campaign", "docs/RELIABILITY.md", campaign_table, True),
    Table("campaign-sensor", "docs/RELIABILITY.md", campaign_sensor, True),
    Table("campaign-attacks", "docs/RELIABILITY.md", campaign_attacks, True),
)}


def blocks(text: str) -> dict[str, str]:
    """The generated blocks of a Markdown text: name -> body (without the markers)."""
    return {m["name"]: m["body"] for m in _BLOCK.finditer(text)}


def _body(rendered: str) -> str:
    return rendered.rstrip("\n") + "\n"


def render(names=None, runs: Runs | None = None) -> dict[str, str]:
    """The body every named table (default: all) renders now."""
    runs = runs or Runs()
    return {name: _body(TABLES[name].render(runs)) for name in (names or TABLES)}


def check(root: Path, names=None, runs: Runs | None = None) -> list[str]:
    """The names of the tables whose committed block is stale or missing (empty: all fresh)."""
    names = list(names or TABLES)
    committed = {}
    for path in {TABLES[n].path for n in names}:
        committed.update({(path, k): v for k, v in blocks((root / path).read_text()).items()})
    fresh = render(names, runs)
    return [n for n in names if committed.get((TABLES[n].path, n)) != fresh[n]]


def write(root: Path, names=None, runs: Runs | None = None) -> list[str]:
    """Rewrite every named block (default: all) in place; the names of those that changed.
    A table whose marker is missing in its file is an error (ValueError), not silently added."""
    names = list(names or TABLES)
    paths = sorted({TABLES[n].path for n in names})
    for path in paths:  # before the slow part: a missing marker is found at once
        present = blocks((root / path).read_text())
        missing = [n for n in names if TABLES[n].path == path and n not in present]
        if missing:
            raise ValueError(f"{path}: no generated block for {', '.join(missing)} "
                             f"(add {BEGIN.format(name=missing[0])} ... {END})")
    fresh = render(names, runs)
    changed = []
    for path in paths:
        file = root / path
        text = file.read_text()

        def replace(m: re.Match) -> str:
            name = m["name"]
            if name not in fresh:
                return m[0]
            if m["body"] != fresh[name]:
                changed.append(name)
            return BEGIN.format(name=name) + "\n" + fresh[name] + END

        file.write_text(_BLOCK.sub(replace, text))
    return changed


def unknown_blocks(root: Path) -> list[str]:
    """Blocks in README.md and docs/ that name no table (a typo, or a table that was removed)."""
    out = []
    for file in [root / "README.md", *sorted((root / "docs").glob("*.md"))]:
        out += [f"{file.relative_to(root)}: {n}" for n in blocks(file.read_text()) if n not in TABLES]
    return out
