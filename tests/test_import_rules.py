"""Algorithm modules import no I/O: can, cantools, time, logging, argparse; the layers of the
packages, lowest first: dbc < ecu, plant < harness < analysis < studies < cli (tools/ by job),
every import pointing down, ecu/ and plant/ never importing each other."""
from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = {"can", "cantools", "time", "logging", "argparse"}
#: The algorithm packages; process entry points (__main__.py) are the I/O layer.
ALGORITHM_DIRS = ("plant", "ecu")


def forbidden_imports(source: str) -> list[str]:
    """Top-level names of forbidden modules imported anywhere in the source."""
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module]
        else:
            continue
        found += [n for n in names if n.split(".")[0] in FORBIDDEN]
    return found


def algorithm_modules() -> list[Path]:
    files = []
    for d in ALGORITHM_DIRS:
        files += [p for p in (ROOT / d).rglob("*.py") if p.name != "__main__.py"]
    return sorted(files)


def test_there_are_modules_to_check():
    assert len(algorithm_modules()) >= 15


@pytest.mark.parametrize("path", algorithm_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_algorithm_module_imports_no_io(path: Path):
    assert forbidden_imports(path.read_text()) == []


def test_the_check_catches_a_planted_import():
    planted = "import numpy as np\nfrom can import Message\nimport time\nimport logging.handlers\n"
    assert forbidden_imports(planted) == ["can", "time", "logging.handlers"]


def imported_modules(path: Path) -> set[str]:
    """Every absolute import of a file, as dotted module names (a `from X import y` gives X.y
    and X, so `from tools import cli` is seen as tools.cli)."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            names |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names.add(node.module)
            names |= {f"{node.module}.{a.name}" for a in node.names}
    return names


def imported_packages(path: Path) -> set[str]:
    """First components of every absolute import in a file."""
    return {name.split(".")[0] for name in imported_modules(path)}


#: The layers, lowest first (docs/ARCHITECTURE.md, "Layers"): a module imports only from its
#: own layer and the layers below. ecu/ and plant/ share a layer and never import each other
#: (the pure number parser ecu/numbers.py aside, which plant's process reaches through the
#: harness). The node processes' drivers (ecu/__main__.py, plant/__main__.py) do the bus I/O of
#: the harness: they sit in its layer, so they may use links, faults and process plumbing, and
#: never analysis, studies or the CLI.
LAYERS = ("dbc", "model", "harness", "analysis", "studies", "cli")


def layer_of(module: str) -> str | None:
    """The layer of a dotted module name of this project; None for a third-party module."""
    parts = module.split(".")
    if parts[0] == "dbc":
        return "dbc"
    if parts[0] in ("ecu", "plant"):
        return "harness" if parts[-1] == "__main__" else "model"
    if parts[0] == "tools":
        if len(parts) == 1:
            return "harness"  # the namespace itself holds nothing
        if parts[1] == "entry":
            return "cli"  # the `abs-sim` entry point, kept out of tools.cli so it loads light
        return parts[1] if parts[1] in LAYERS else None
    return None


def module_name(path: Path) -> str:
    rel = path.relative_to(ROOT).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] == "__init__":
        parts.pop()
    return ".".join(parts)


def project_modules() -> list[Path]:
    return sorted(p for d in ("dbc", "ecu", "plant", "tools") for p in (ROOT / d).rglob("*.py"))


def layer_violations(path: Path, name: str) -> list[str]:
    """The imports of a file (module `name`) that point up the layers, or across ecu/plant."""
    own = layer_of(name)
    bad = []
    for imp in sorted(imported_modules(path)):
        target = layer_of(imp)
        if target is None:
            continue
        if LAYERS.index(target) > LAYERS.index(own):
            bad.append(f"{imp} ({target} above {own})")
        elif own == target == "model" and imp.split(".")[0] != name.split(".")[0]:
            bad.append(f"{imp} (ecu/ and plant/ do not import each other)")
    return bad


def test_every_tools_module_is_in_a_layer():
    for path in (ROOT / "tools").rglob("*.py"):
        name = module_name(path)
        assert layer_of(name) is not None, f"{name}: tools/ holds harness, analysis, studies, cli"


@pytest.mark.parametrize("path", project_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_point_down_the_layers(path):
    assert layer_violations(path, module_name(path)) == []


def test_the_layer_check_catches_planted_imports(tmp_path):
    planted = tmp_path / "planted.py"
    planted.write_text("from dbc.codec import Codec\nfrom tools.analysis import kpi\n"
                       "import plant.node\nfrom tools.cli.common import UsageError\n")
    assert layer_violations(planted, "tools.harness.x") == [
        "tools.analysis (analysis above harness)", "tools.analysis.kpi (analysis above harness)",
        "tools.cli.common (cli above harness)",
        "tools.cli.common.UsageError (cli above harness)"]
    assert layer_violations(planted, "ecu.node") != []
    assert layer_violations(planted, "tools.cli.x") == []
    (tmp_path / "p2.py").write_text("from plant.model import Plant\n")
    assert layer_violations(tmp_path / "p2.py", "ecu.node") == [
        "plant.model (ecu/ and plant/ do not import each other)",
        "plant.model.Plant (ecu/ and plant/ do not import each other)"]


def test_the_process_drivers_are_the_ones_that_use_the_harness():
    for package in ("ecu", "plant"):
        assert "tools.harness" in {".".join(m.split(".")[:2])
                                   for m in imported_modules(ROOT / package / "__main__.py")}


@pytest.mark.parametrize("driver, foreign", [("ecu", "plant"), ("plant", "ecu")])
def test_a_node_process_loads_no_code_of_the_other_node(driver, foreign):
    """The shared number parser (ecu/numbers.py, pure) is the one ECU module the plant process loads."""
    code = (f"import sys, {driver}.__main__; print(' '.join(sorted(m for m in sys.modules "
            f"if m == '{foreign}' or m.startswith('{foreign}.'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT).stdout.split()
    assert set(out) <= {"ecu", "ecu.numbers"}, out


@pytest.mark.parametrize("driver", ["ecu", "plant", "tools.harness.hub", "tools.harness.logger"])
def test_a_node_process_loads_no_analysis_study_or_cli(driver):
    """What a node process needs at run time is in the harness or below: loading its driver
    (and everything it imports, also inside functions that run at start-up) pulls in none of
    tools.analysis, tools.studies, tools.cli."""
    code = (f"import sys, runpy, importlib; importlib.import_module('{driver}' if '{driver}'"
            f".startswith('tools') else '{driver}.__main__'); print(' '.join(sorted(m for m in "
            "sys.modules if m.split('.')[:2] in (['tools', 'analysis'], ['tools', 'studies'], "
            "['tools', 'cli']))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         cwd=ROOT).stdout.split()
    assert out == []


#: The imports left inside a function, by (module, imported name), with why; every other import
#: is at the top of its module, so a module's imports are its dependencies. Each has a one-line
#: comment at the import too.
_PYPLOT = "matplotlib.pyplot on first use: 0.35 s of every abs-sim start otherwise"
_CLUSTER = "an optional extra (pip install '.[cluster]'), not a base dependency"
LOCAL_IMPORTS = {
    ("tools.entry", "tools.cli.main"): "the entry point catches a Ctrl-C while the CLI loads",
    ("tools.cli.sweep", "distributed"): _CLUSTER,
    ("tools.studies.sweep", "distributed.LocalCluster"): _CLUSTER,
    ("tools.studies.sweep", "distributed.Client"): _CLUSTER,
    ("tools.studies.sweep", "distributed.as_completed"): _CLUSTER,
    ("tools.studies.sweep", "matplotlib"): _PYPLOT,
    ("tools.studies.sweep", "matplotlib.pyplot"): _PYPLOT,
    ("tools.cli.common", "tools.analysis.plots"): _PYPLOT,
    ("tools.analysis.inspection.report", "tools.analysis.plots"): _PYPLOT,
    ("plant.tyre", "numpy"): "a plant process on the built-in surfaces loads no numpy (0.14 s)",
}


def local_imports(source: str) -> list[tuple[int, str]]:
    """(line, imported name) of every import inside a function or class body: the module of an
    `import`, module.name of a `from module import name`."""
    found = {}
    for scope in ast.walk(ast.parse(source)):
        if not isinstance(scope, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            continue
        for node in ast.walk(scope):
            if isinstance(node, ast.Import):
                for alias in node.names:
                    found[(node.lineno, alias.name)] = None
            elif isinstance(node, ast.ImportFrom):
                module = "." * node.level + (node.module or "")
                for alias in node.names:
                    found[(node.lineno, module + ("" if module.endswith(".") else ".") + alias.name)] = None
    return sorted(found)


def test_the_local_import_check_catches_a_planted_one():
    planted = ("import os\nfrom typing import TYPE_CHECKING\nif TYPE_CHECKING:\n    import json\n"
               "try:\n    import fcntl\nexcept ImportError:\n    fcntl = None\n\n\n"
               "def f():\n    import numpy as np\n    return np\n\n\n"
               "class C:\n    from dbc import codec\n\n    def g(self):\n"
               "        def h():\n            from . import x\n")
    assert local_imports(planted) == [(12, "numpy"), (17, "dbc.codec"), (21, ".x")]


@pytest.mark.parametrize("path", project_modules(), ids=lambda p: str(p.relative_to(ROOT)))
def test_imports_are_at_module_level(path):
    """Imports inside functions hide a module's dependencies: only the listed ones stay."""
    name = module_name(path)
    bad = [f"line {line}: {imp}" for line, imp in local_imports(path.read_text())
           if (name, imp) not in LOCAL_IMPORTS]
    assert bad == []


def test_every_listed_local_import_is_still_there():
    """A listed exception that has gone is struck from the list, so the list stays the truth."""
    found = {(module_name(p), imp) for p in project_modules() for _, imp in local_imports(p.read_text())}
    assert set(LOCAL_IMPORTS) <= found, set(LOCAL_IMPORTS) - found
