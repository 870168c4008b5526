"""The CLI's layout (tools/cli/, one module per subcommand as cantools' subparsers), no import
circle among tools/ modules, plain text when not on a terminal, `run --log-time`."""
from __future__ import annotations

import ast
import dataclasses
import io
import pkgutil
import re
import subprocess
import sys
from pathlib import Path

import pytest

import tools.cli
from tools.cli import SUBCOMMANDS, build_parser

ROOT = Path(__file__).resolve().parents[1]
SHARED = {"common", "__main__"}


def test_each_subcommand_module_has_add_subparser_and_its_do_function():
    names = {m.name for m in pkgutil.iter_modules(tools.cli.__path__)} - SHARED
    assert names == {m.__name__.rsplit(".", 1)[1] for m in SUBCOMMANDS}
    for module in SUBCOMMANDS:
        short = module.__name__.rsplit(".", 1)[1]
        assert callable(module.add_subparser), short
        assert callable(getattr(module, f"_do_{short}")), short
    sub = next(a for a in build_parser()._actions if a.dest == "command")
    assert set(sub.choices) == {m.__name__.rsplit(".", 1)[1].replace("_", "-") for m in SUBCOMMANDS}


def _module_name(path: Path) -> str:
    parts = list(path.relative_to(ROOT).with_suffix("").parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def _import_graph() -> dict[str, set[str]]:
    """tools/ module -> the tools/ modules it imports (anywhere in the file, also in functions)."""
    files = {_module_name(p): p for p in (ROOT / "tools").rglob("*.py")}
    graph = {}
    for name, path in files.items():
        package = name if path.name == "__init__.py" else name.rsplit(".", 1)[0]
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    base = ".".join(package.split(".")[: len(package.split(".")) - node.level + 1]
                                    + ([base] if base else []))
                targets = [f"{base}.{a.name}" if f"{base}.{a.name}" in files else base
                           for a in node.names]
            else:
                continue
            deps |= {t for t in targets if t in files and t != name}
        graph[name] = deps
    return graph


def _check(graph: dict[str, set[str]]) -> None:
    """pytest.fail naming the first import circle of the graph (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done

    def visit(n: str, path: list[str]) -> None:
        state[n] = 1
        for d in sorted(graph[n]):
            if state.get(d) == 1:
                pytest.fail("import circle: " + " -> ".join(path[path.index(d):] + [d]))
            if d not in state:
                visit(d, path + [d])
        state[n] = 2

    for n in sorted(graph):
        if n not in state:
            visit(n, [n])


def test_no_import_circle_among_tools_modules():
    graph = _import_graph()
    assert "tools.analysis.report" in graph["tools.analysis.inspection.report"]  # kpi_table, not from the CLI
    _check(graph)


def test_the_check_finds_a_circle():
    """The check above can fail: the old inspect_log -> cli edge written back is found."""
    graph = _import_graph()
    graph["tools.analysis.report"] = graph["tools.analysis.report"] | {"tools.cli"}
    with pytest.raises(pytest.fail.Exception, match="import circle: .*tools.cli"):
        _check(graph)


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_tables_are_plain_off_a_terminal_and_styled_on_one():
    from tools.analysis.tables import render, table

    t = table(("name", "value"), [("a", "1.723"), ("b", "2002.904")])
    plain = render(t, stream=io.StringIO())
    assert "\x1b" not in plain
    assert plain.splitlines() == ["name      value", "---------------", "a         1.723",
                                  "b      2002.904"]
    assert "\x1b[" in render(t, stream=_Terminal())


def test_piped_simulate_text_has_no_escape_codes():
    r = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--scenario", "paper", "--preset", "paper"],
                       cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    assert "\x1b" not in r.stdout + r.stderr
    # the default since issue 12: the onboard optimal slip (with the sensors, the ECU's estimate)
    assert re.search(r"^reference\s+onboard$", r.stdout, re.M), r.stdout
    assert re.search(r"^stopping distance\s+83\.943 m$", r.stdout, re.M), r.stdout


@pytest.mark.parametrize("choice", ["sim", "wall"])
def test_run_log_time_reaches_the_system_config(monkeypatch, choice):
    from tools.harness import launcher
    from tools.cli.run import system_config

    args = build_parser().parse_args(["run", "--log-time", choice])
    assert args.log_time == choice
    real = system_config(args, (), ())  # the launcher as it is: with or without the field
    names = {f.name for f in dataclasses.fields(launcher.SystemConfig)}
    assert ("log_time" in names) == hasattr(real, "log_time")

    @dataclasses.dataclass
    class WithLogTime(launcher.SystemConfig):
        log_time: str = "sim"

    monkeypatch.setattr(launcher, "SystemConfig", WithLogTime)
    assert system_config(args, (), ()).log_time == choice


def test_run_log_time_default_is_sim_and_a_bad_one_is_refused(capsys):
    assert build_parser().parse_args(["run"]).log_time == "sim"
    assert tools.cli.main(["run", "--log-time", "gps"]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "--log-time" in err
