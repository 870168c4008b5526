"""The example controller plug-in (examples/pid-slip) installed as a user would install it.

A fresh venv next to the project (without network: a .pth file puts this
interpreter's site-packages and the checkout on its path), `pip install` of
the example's own package into it, and then the bench's command line in that
venv: `abs-sim controllers` lists it, `simulate --controller pid-slip` and
`r13h --controller pid-slip` run it, and `run --controller pid-slip` loads it by
name in the separate ECU process (`python -m ecu --ecu pid-slip`). Nothing in
this repository names it: it comes in through the entry-point group alone.
The contract suite runs on it in tests/test_controller_contract.py.
"""
from __future__ import annotations

import json
import shutil
import subprocess
import sys
import sysconfig
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "pid-slip"


@pytest.fixture(scope="module")
def venv_python(tmp_path_factory) -> Path:
    """The python of a temporary venv with the example installed (removed afterwards)."""
    work = tmp_path_factory.mktemp("plugin")
    try:
        env = work / "venv"
        subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(env)], check=True)
        py = env / "bin" / "python"
        site = subprocess.run([str(py), "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
                              check=True, capture_output=True, text=True).stdout.strip()
        # this interpreter's packages (pip, setuptools, numpy, ...) and the checkout, no network
        Path(site, "bench.pth").write_text(f"{sysconfig.get_paths()['purelib']}\n{ROOT}\n")
        src = work / "pid-slip"  # a copy: the build leaves nothing in the example's folder
        shutil.copytree(EXAMPLE, src, ignore=shutil.ignore_patterns("build", "*.egg-info",
                                                                    "__pycache__"))
        done = subprocess.run([str(py), "-m", "pip", "install", "--quiet", "--no-deps",
                               "--no-build-isolation", "--no-index", str(src)],
                              capture_output=True, text=True)
        assert done.returncode == 0, done.stderr
        yield py
    finally:
        shutil.rmtree(work, ignore_errors=True)


def abs_sim(py: Path, *args: str, timeout: float = 600) -> subprocess.CompletedProcess:
    """`abs-sim ARGS` in the venv, from a folder outside the checkout."""
    return subprocess.run([str(py), "-m", "tools.cli", *args], capture_output=True, text=True,
                          timeout=timeout, cwd=py.parents[2])


def test_the_plugin_is_listed(venv_python):
    done = abs_sim(venv_python, "controllers", "--json")
    assert done.returncode == 0, done.stderr
    rows = {r["name"]: r for r in json.loads(done.stdout)}
    assert rows["pid-slip"]["kind"] == "abs"
    assert rows["pid-slip"]["source"] == "pid_slip:SPEC"
    assert {"odafnc", "threshold", "ideal"} <= set(rows)
    text = abs_sim(venv_python, "controllers").stdout
    assert any(line.startswith("pid-slip ") for line in text.splitlines())


def test_simulate_runs_the_plugin(venv_python):
    done = abs_sim(venv_python, "simulate", "--controller", "pid-slip", "--preset", "paper", "--json")
    assert done.returncode == 0, done.stderr
    k = json.loads(done.stdout)
    assert k["controller"] == "pid-slip" and k["reference"] == "table"
    assert k["wheel_lock_s"] == 0.0
    assert 80.0 < k["stopping_distance_m"] < 95.0  # paper: between the bound and no ABS


def test_r13h_runs_the_plugin(venv_python):
    done = abs_sim(venv_python, "r13h", "--controller", "pid-slip", "--preset", "paper", "--json")
    report = json.loads(done.stdout)
    assert report["controller"] == "pid-slip" and report["ecu"] is None
    assert {r["test"] for r in report["rows"]} >= {"adhesion-high", "lock-high-40", "energy"}
    assert done.returncode == (0 if report["pass"] else 1), done.stderr


def test_the_ecu_process_loads_the_plugin(venv_python, tmp_path):
    """`abs-sim run`: the plug-in in the ECU process, by name, on the embedded hub."""
    done = abs_sim(venv_python, "run", "--controller", "pid-slip", "--scenario", "wet-to-dry-60", "--preset", "paper",
                   "--log", str(tmp_path / "run.log"), "--json")
    assert done.returncode == 0, done.stderr
    k = json.loads(done.stdout)
    assert k["controller"] == "pid-slip" and k["wheel_lock_s"] == 0.0


def test_the_plugin_is_not_there_without_the_install():
    """The control: this interpreter (the example not installed) does not know the name."""
    done = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--controller",
                           "pid-slip"], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2 and "invalid choice: 'pid-slip'" in done.stderr
