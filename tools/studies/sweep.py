"""Monte-Carlo robustness sweep (`abs-sim sweep`): sampled cars, roads, ECU periods and faults.

The distributions come from a TOML file (tools/studies/data/sweep_default.toml is the built-in one;
docs/ASSUMPTIONS.md, "Sweep distributions"). Sample i of seed s draws from its own
generator, numpy SeedSequence([s, i]), in a fixed order, so its row is the same whichever
worker, process pool or Dask cluster ran it. Each sample brakes its car on its road with the
ECU in memory (tools/harness/closedloop.py, the engine of `abs-sim simulate`) and, for the bound,
with `ideal-actuator` and the `optimizer` reference on the same car and road.
"""
from __future__ import annotations

import csv
import json
import math
import signal
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ecu.calibration import CAR_CALIBRATIONS
from plant.scenario import (CRUISE_RANGE, PEDAL_RISE_RANGE, PRESETS, VEHICLE_KEYS, Scenario,
                            parse_scenario, parse_toml, read_toml_file)
from plant.surfaces import SURFACES
from tools.analysis.report import run_kpis
from tools.harness.closedloop import BOUNDS, RunConfig, run
from tools.harness.faults import LAUNCHER, FaultError, parse_fault

#: The built-in distributions (package data of `tools`).
DEFAULT_CONFIG = "builtin:sweep_default"

#: Each numeric parameter: its TOML section, and the range of values it may take (its unit).
NUMERIC: dict[str, tuple[str, tuple[float, float]]] = {
    "mass_kg": ("vehicle", (300.0, 5000.0)),
    "brake_gain_nm_per_bar": ("vehicle", VEHICLE_KEYS["brake_gain_nm_per_bar"][2]),
    "wheel_inertia_kgm2": ("vehicle", VEHICLE_KEYS["wheel_inertia_kgm2"][2]),
    "v0_mps": ("road", (3.0, 70.0)),
    "segment_duration_s": ("road", (0.05, 30.0)),
    "period_ms": ("ecu", (4.0, 10.0)),
    "grade_percent": ("road", VEHICLE_KEYS["grade_percent"][2]),
    "cruise_s": ("road", CRUISE_RANGE),
}
#: The car's own keys a config may draw in [vehicle] (plant/scenario.py): left out, the car
#: keeps its own value and nothing is drawn for it (the modulator's keys need a car with one).
#: (New keys go at the end: the draws follow this order, so a config's samples stay the same.)
PLANT_KEYS = ("build_valve_delay_ms", "dump_valve_delay_ms", "inlet_flow_scale",
              "outlet_flow_scale", "accumulator_volume_cm3", "pump_flow_cm3_s", "rear_brake_ratio",
              "relaxation_length_m", "pedal_rise_ms", "supply_pressure_bar",
              "accumulator_pressure_bar", "inlet_orifice_mm", "outlet_orifice_mm",
              "caliper_gap_volume_cm3", "caliper_gap_pressure_bar",
              "caliper_compliance_cm3_per_100bar", "rear_caliper_ratio")
NUMERIC.update({k: ("vehicle", PEDAL_RISE_RANGE if k == "pedal_rise_ms" else VEHICLE_KEYS[k][2])
                for k in PLANT_KEYS})
#: Parameters a config may leave out (a config from before them still reads): their fixed value.
OPTIONAL = {"grade_percent": 0.0, "cruise_s": 0.0}
#: The scenario keys of a Sample beyond its car's (written only when not 0): the optional ones.
ROAD_KEYS = tuple(OPTIONAL)
#: The parameters drawn from a list of values: section, and the check of one value.
CHOICES = {"segments": "road", "surface": "road", "fault": "faults", "preset": "vehicle"}
SECTIONS = ("vehicle", "road", "ecu", "faults")
DISTS = {"fixed": ("value",), "uniform": ("low", "high"), "normal": ("mean", "sd", "low", "high"),
         "choice": ("values", "weights")}
#: The row's columns, in order (the CSV header; the JSON rows have the same keys).
COLUMNS = ("sample", "stopping_distance_m", "bound_m", "distance_over_bound", "stopping_time_s",
           "wheel_lock_s", "failsafe_entries", "fallback_periods", "stopped", "mass_kg",
           "brake_gain_nm_per_bar", "wheel_inertia_kgm2", "v0_mps", "surfaces", "jump_times_s",
           "period_ms", "fault", "fault_seed", "grade_percent", "cruise_s", "preset", "plant")


class SweepConfigError(ValueError):
    """A bad sweep TOML: the message names the source and the key."""


@dataclass(frozen=True)
class Dist:
    """One parameter's distribution: kind (fixed, uniform, normal, choice) and its arguments.

    normal is clipped to [low, high]; choice draws from `values` with `weights` (or equal)."""

    kind: str
    args: tuple

    def draw(self, rng: np.random.Generator):
        """One value of this distribution from rng (every kind draws exactly one number)."""
        if self.kind == "fixed":
            rng.random()
            return self.args[0]
        if self.kind == "uniform":
            low, high = self.args
            return float(rng.uniform(low, high))
        if self.kind == "normal":
            mean, sd, low, high = self.args
            return float(min(max(rng.normal(mean, sd), low), high))
        values, weights = self.args
        return values[int(rng.choice(len(values), p=weights))]


@dataclass(frozen=True)
class SweepSpec:
    """The parsed distributions of a sweep, by parameter name, and where they came from."""

    dists: tuple[tuple[str, Dist], ...]
    source: str
    controller: str = "odafnc"
    reference: str = "table"
    ecu: str = "fixed"

    def dist(self, name: str) -> Dist:
        """The distribution of one parameter."""
        return dict(self.dists)[name]

    def has(self, name: str) -> bool:
        """Whether the config draws this parameter (the PLANT_KEYS are optional)."""
        return name in dict(self.dists)


def _fail(source: str, key: str, problem: str) -> SweepConfigError:
    return SweepConfigError(f"{source}: {key}: {problem}")


def _num(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise _fail(source, key, f"must be a finite number, got {value!r}")
    return float(value)


def _check_value(name: str, value: Any, key: str, source: str):
    """One value of parameter `name`, checked (numbers in range, names known, faults parsed)."""
    if name in NUMERIC:
        x = _num(value, key, source)
        lo, hi = NUMERIC[name][1]
        if not lo <= x <= hi:
            raise _fail(source, key, f"must be in [{lo:g}, {hi:g}], got {x!r}")
        return x
    if name == "segments":
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 6:
            raise _fail(source, key, f"must be a whole number of segments 1..6, got {value!r}")
        return value
    if name == "preset":
        if not isinstance(value, str) or value not in PRESETS:
            raise _fail(source, key, f"unknown preset {value!r} (valid: {', '.join(PRESETS)})")
        return value
    if name == "surface":
        if not isinstance(value, str) or value not in SURFACES:
            raise _fail(source, key, f"unknown surface {value!r} (valid: {', '.join(SURFACES)})")
        return value
    if not isinstance(value, str):
        raise _fail(source, key, f"must be a fault string such as 'drop:0.01' or 'none', got {value!r}")
    if value != "none":
        try:
            fault = parse_fault(value)
        except FaultError as exc:
            raise _fail(source, key, f"bad fault {exc}") from None
        if fault.where == LAUNCHER:
            raise _fail(source, key, f"{value}: a process kill needs processes (abs-sim run)")
    return value


def _dist(name: str, table: Any, key: str, source: str) -> Dist:
    """A Dist from its TOML table (or a bare value: fixed)."""
    if not isinstance(table, dict):
        return Dist("fixed", (_check_value(name, table, key, source),))
    kind = table.get("dist")
    if kind not in DISTS:
        raise _fail(source, f"{key}.dist", f"must be one of {', '.join(DISTS)}, got {kind!r}")
    for k in table:
        if k != "dist" and k not in DISTS[kind]:
            raise _fail(source, f"{key}.{k}", f"unknown key for {kind} (allowed: {', '.join(DISTS[kind])})")
    if kind == "choice":
        values = table.get("values")
        if not isinstance(values, list) or not values:
            raise _fail(source, f"{key}.values", "must be a non-empty list")
        values = tuple(_check_value(name, v, f"{key}.values", source) for v in values)
        weights = table.get("weights", [1.0] * len(values))
        if not isinstance(weights, list) or len(weights) != len(values):
            raise _fail(source, f"{key}.weights", f"must be a list of {len(values)} numbers")
        w = [_num(x, f"{key}.weights", source) for x in weights]
        if min(w) < 0 or sum(w) <= 0:
            raise _fail(source, f"{key}.weights", "must be >= 0 with a positive sum")
        return Dist(kind, (values, tuple(x / sum(w) for x in w)))
    if name not in NUMERIC:
        raise _fail(source, f"{key}.dist", f"{name} takes fixed or choice, got {kind!r}")
    for k in DISTS[kind]:
        if k not in table:
            raise _fail(source, f"{key}.{k}", f"missing (a {kind} needs {', '.join(DISTS[kind])})")
    if kind == "fixed":
        return Dist(kind, (_check_value(name, table["value"], f"{key}.value", source),))
    if kind == "uniform":
        low = _check_value(name, table["low"], f"{key}.low", source)
        high = _check_value(name, table["high"], f"{key}.high", source)
        if high < low:
            raise _fail(source, f"{key}.high", f"must be >= low ({low!r}), got {high!r}")
        return Dist(kind, (low, high))
    mean = _check_value(name, table["mean"], f"{key}.mean", source)
    sd = _num(table["sd"], f"{key}.sd", source)
    if sd < 0:
        raise _fail(source, f"{key}.sd", f"must be >= 0, got {sd!r}")
    low = _check_value(name, table["low"], f"{key}.low", source)
    high = _check_value(name, table["high"], f"{key}.high", source)
    if not low <= mean <= high:
        raise _fail(source, f"{key}.mean", f"must be in [low, high] = [{low!r}, {high!r}], got {mean!r}")
    return Dist(kind, (mean, sd, low, high))


def parse_config(data: dict, source: str) -> SweepSpec:
    """The SweepSpec of a parsed TOML table: every parameter of every section, all required
    but the OPTIONAL ones (fixed at their value when left out)."""
    expected = {**{n: s for n, (s, _) in NUMERIC.items()}, **CHOICES}
    for section in data:
        if section not in SECTIONS:
            raise _fail(source, section, f"unknown section (allowed: {', '.join(SECTIONS)})")
        if not isinstance(data[section], dict):
            raise _fail(source, section, "must be a table")
        for name in data[section]:
            if expected.get(name) != section:
                allowed = [n for n, s in expected.items() if s == section]
                raise _fail(source, f"{section}.{name}", f"unknown key (allowed: {', '.join(allowed)})")
    dists = []
    for name, section in expected.items():
        if name not in data.get(section, {}) and name in PLANT_KEYS:
            continue  # the car's own value, nothing drawn
        if name not in data.get(section, {}) and name == "preset":
            dists.append((name, Dist("fixed", ("paper",))))  # the cars of the sweeps before
            continue
        if name not in data.get(section, {}) and name in OPTIONAL:
            dists.append((name, Dist("fixed", (OPTIONAL[name],))))
            continue
        if name not in data.get(section, {}):
            raise _fail(source, f"{section}.{name}", "missing (required)")
        dists.append((name, _dist(name, data[section][name], f"{section}.{name}", source)))
    return SweepSpec(tuple(dists), source)


def load_config(spec: str | None = None) -> SweepSpec:
    """The SweepSpec of a TOML file path, or the built-in distributions (None)."""
    if spec is None or spec == DEFAULT_CONFIG:
        source = DEFAULT_CONFIG
        text = (resources.files("tools.studies") / "data" / "sweep_default.toml").read_bytes()
    else:
        source = spec
        text = read_toml_file(spec, SweepConfigError, "sweep")
    return parse_config(parse_toml(text, source, SweepConfigError, "a sweep file"), source)


@dataclass(frozen=True)
class Sample:
    """The drawn car, road, ECU period and fault of one sample (SI units but the named ones)."""

    index: int
    mass_kg: float
    brake_gain_nm_per_bar: float
    wheel_inertia_kgm2: float
    v0_mps: float
    surfaces: tuple[str, ...]
    durations_s: tuple[float, ...]  # every segment's but the last
    period_ms: float
    fault: str
    fault_seed: int
    key: bytes
    grade_percent: float = 0.0
    cruise_s: float = 0.0  # the drive before the stop (plant/scenario.py `cruise_s`)
    preset: str = "paper"  # plant/scenario.py PRESETS: the car the keys above modify
    plant: tuple[tuple[str, float], ...] = ()  # the drawn PLANT_KEYS, in that order

    def scenario_table(self, seed: int) -> dict:
        """The sample's scenario as a TOML table (plant/scenario.py keys)."""
        segments = [{"surface": s, "duration": d} for s, d in zip(self.surfaces, self.durations_s)]
        segments.append({"surface": self.surfaces[-1]})
        table = {"name": f"sweep-{seed}-{self.index}", "v0": self.v0_mps, "preset": self.preset,
                 "mass_kg": self.mass_kg, "brake_gain_nm_per_bar": self.brake_gain_nm_per_bar,
                 "wheel_inertia_kgm2": self.wheel_inertia_kgm2, **dict(self.plant)}
        for key in ROAD_KEYS:  # only when set: the scenarios of older configs unchanged
            if getattr(self, key):
                table[key] = getattr(self, key)
        return {**table, "segment": segments}

    def scenario_toml(self, seed: int) -> str:
        """The sample's scenario as the text of a scenario file (`abs-sim simulate --scenario`);
        the floats are written by repr, so they read back exactly."""
        t = self.scenario_table(seed)
        lines = [f"# abs-sim sweep --seed {seed}, sample {self.index}: the car and the road",
                 f'name = "{t["name"]}"', f'preset = "{t["preset"]}"']
        lines += [f"{k} = {t[k]!r}" for k in ("v0", "mass_kg", "brake_gain_nm_per_bar",
                                                "wheel_inertia_kgm2", *PLANT_KEYS, *ROAD_KEYS)
                  if k in t]
        for seg in t["segment"]:
            lines += ["", "[[segment]]", f'surface = "{seg["surface"]}"']
            if "duration" in seg:
                lines.append(f"duration = {seg['duration']!r}")
        return "\n".join(lines) + "\n"

    def simulate_command(self, path: str, reference: str = "table") -> str | None:
        """The `abs-sim simulate` command of the sample's ECU run (the ODAFNC with this
        reference) with its scenario file at `path`, or None when simulate cannot give the
        sample's ECU period (only 5 ms)."""
        if self.period_ms != 5.0:
            return None
        fault = "" if self.fault == "none" else f" --fault {self.fault} --seed {self.fault_seed}"
        return f"abs-sim simulate --scenario {path} --reference {reference}{fault} --json"

    def scenario(self, seed: int) -> Scenario:
        """The sample's car and road as a Scenario."""
        return parse_scenario(self.scenario_table(seed), f"sweep sample {self.index}")

    @property
    def jump_times_s(self) -> list[float]:
        """The times of the surface changes, s."""
        return [float(x) for x in np.cumsum(self.durations_s)]


def draw_sample(spec: SweepSpec, seed: int, index: int) -> Sample:
    """Sample `index` of the sweep `seed`: its generator is SeedSequence([seed, index]) alone,
    and the parameters are drawn in one fixed order."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index]))
    d = spec.dist
    mass, gain, inertia = (d(n).draw(rng) for n in ("mass_kg", "brake_gain_nm_per_bar",
                                                    "wheel_inertia_kgm2"))
    v0 = d("v0_mps").draw(rng)
    n = int(d("segments").draw(rng))
    surfaces = tuple(d("surface").draw(rng) for _ in range(n))
    durations = tuple(float(d("segment_duration_s").draw(rng)) for _ in range(n - 1))
    period = float(d("period_ms").draw(rng))
    fault = d("fault").draw(rng)
    fault_seed = int(rng.integers(0, 2**31 - 1))
    key = rng.bytes(16)
    # drawn last: the draws above are those of a config without these parameters
    grade, cruise = (float(d(n).draw(rng)) for n in ("grade_percent", "cruise_s"))
    preset = d("preset").draw(rng)
    plant = tuple((n, float(d(n).draw(rng))) for n in PLANT_KEYS if spec.has(n))
    return Sample(index, float(mass), float(gain), float(inertia), float(v0), surfaces, durations,
                  period, fault, fault_seed, key, grade, cruise, preset, plant)


def run_configs(spec: SweepSpec, seed: int, sample: Sample):
    """The two runs of a sample: (the ECU's, the bound's) closedloop.RunConfig."""
    scenario = sample.scenario(seed)
    # the ECU calibrated for the sample's car (its nominal values), not for the drawn one
    cal = replace(CAR_CALIBRATIONS[scenario.car], period=sample.period_ms * 1.0e-3)
    faults = () if sample.fault == "none" else (parse_fault(sample.fault),)
    ecu = RunConfig(scenario, spec.controller, spec.reference, spec.ecu, calibration=cal,
                    faults=faults, seed=sample.fault_seed, key=sample.key)
    bound = RunConfig(scenario, "ideal-actuator", "optimizer", spec.ecu, calibration=cal)
    return ecu, bound


def run_sample(spec: SweepSpec, seed: int, index: int) -> dict:
    """One sample's row (COLUMNS): the ECU's stop and its bound on the same car and road."""
    sample = draw_sample(spec, seed, index)
    ecu_cfg, bound_cfg = run_configs(spec, seed, sample)
    trace = run(ecu_cfg)
    k = run_kpis(trace, ecu_cfg, ecu_cfg.controller not in BOUNDS)
    b = run_kpis(run(bound_cfg), bound_cfg, False)
    dist, bound = k["stopping_distance_m"], b["stopping_distance_m"]
    return {"sample": index, "stopping_distance_m": dist, "bound_m": bound,
            "distance_over_bound": dist / bound if dist is not None and bound else None,
            "stopping_time_s": k["stopping_time_s"], "wheel_lock_s": k["wheel_lock_s"],
            "failsafe_entries": int(k["failsafe_entries"] or 0),
            "fallback_periods": int(k["plant_fallback_periods"]), "stopped": dist is not None,
            "mass_kg": sample.mass_kg, "brake_gain_nm_per_bar": sample.brake_gain_nm_per_bar,
            "wheel_inertia_kgm2": sample.wheel_inertia_kgm2, "v0_mps": sample.v0_mps,
            "surfaces": list(sample.surfaces), "jump_times_s": sample.jump_times_s,
            "period_ms": sample.period_ms, "fault": sample.fault, "fault_seed": sample.fault_seed,
            "grade_percent": sample.grade_percent, "cruise_s": sample.cruise_s,
            "preset": sample.preset, "plant": dict(sample.plant)}


#: Called once per finished sample with its row and the CPU seconds it took in its worker.
Each = Callable[[dict, float], None]


def _noop(row: dict, cpu_s: float) -> None:
    return None


def timed_sample(spec: SweepSpec, seed: int, index: int) -> tuple[dict, float]:
    """run_sample's row and the CPU time (s) of its worker process for it: the per-sample
    cost that does not depend on how loaded the machine is."""
    t0 = time.process_time()
    row = run_sample(spec, seed, index)
    return row, time.process_time() - t0


def run_pool(spec: SweepSpec, seed: int, indices, workers: int, each: Each = _noop) -> list[dict]:
    """The rows of `indices` on a local process pool of `workers` processes, in index order."""
    indices = list(indices)
    rows = {}
    pool = ProcessPoolExecutor(max_workers=workers, initializer=_ignore_interrupt)
    try:
        futures = [pool.submit(timed_sample, spec, seed, i) for i in indices]
        for f in as_completed(futures):
            row, cpu_s = f.result()
            rows[row["sample"]] = row
            each(row, cpu_s)
    except BaseException:  # a Ctrl-C or a failed sample: drop what has not started
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return [rows[i] for i in indices]


def _ignore_interrupt() -> None:
    """Pool workers leave a Ctrl-C to the parent (which cancels the sweep): no traceback
    from each worker."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def local_cluster(workers: int):
    """A Dask LocalCluster on loopback only: `workers` processes of one thread, no dashboard
    (the scheduler's own HTTP routes, health and metrics, on a free port of 127.0.0.1); a
    worker that cannot reach its scheduler for 60 s ends itself (no orphans)."""
    from distributed import LocalCluster  # an optional extra: pip install '.[cluster]'

    return LocalCluster(n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                        dashboard_address=None, worker_dashboard_address=None, death_timeout=60,
                        scheduler_kwargs={"dashboard_address": "127.0.0.1:0"})


def run_dask(spec: SweepSpec, seed: int, indices, workers: int, scheduler: str | None = None,
             each: Each = _noop, timeout: float | None = None,
             timings: dict | None = None) -> list[dict]:
    """The rows of `indices` on a Dask cluster: the scheduler at `scheduler`, else a
    LocalCluster of `workers` processes on 127.0.0.1; in index order. `timeout` (s) bounds
    the connection and the whole sweep (TimeoutError). `timings`, if given, gets
    "startup_s": the wall time until the client was connected (the LocalCluster started).
    The cluster and the client this opens are closed in every case."""
    from distributed import Client, as_completed as dask_completed  # optional extra ([cluster])

    indices = list(indices)
    cluster = client = None
    t0 = time.perf_counter()
    try:
        if scheduler is None:
            cluster = local_cluster(workers)
            client = Client(cluster, timeout=timeout or "30s")
        else:
            client = Client(scheduler, timeout=timeout or "30s")
        if timings is not None:
            timings["startup_s"] = time.perf_counter() - t0
        futures = [client.submit(timed_sample, spec, seed, i, pure=False) for i in indices]
        rows = {}
        for f in dask_completed(futures, timeout=timeout):
            row, cpu_s = f.result()
            rows[row["sample"]] = row
            each(row, cpu_s)
        return [rows[i] for i in indices]
    finally:
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()


def _stats(values) -> dict | None:
    x = np.array([v for v in values if v is not None], dtype=float)
    if not x.size:
        return None
    return {"mean": float(x.mean()), "sd": float(x.std()), "min": float(x.min()),
            "p5": float(np.percentile(x, 5)), "median": float(np.median(x)),
            "p95": float(np.percentile(x, 95)), "max": float(x.max())}


def badness(row: dict) -> float:
    """How bad a row is, for the worst list: a stop that never ended first, then the
    distance over the bound, plus a second of wheel lock counting as 0.1."""
    if not row["stopped"] or row["distance_over_bound"] is None:
        return math.inf
    return row["distance_over_bound"] + 0.1 * row["wheel_lock_s"]


def summary(rows: list[dict], worst: int = 5) -> dict:
    """Summary statistics of the rows and the indices of the `worst` samples (badness)."""
    n = len(rows)
    lock = [r for r in rows if r["wheel_lock_s"] > 0]
    fs = [r for r in rows if r["failsafe_entries"] > 0]
    order = sorted(rows, key=lambda r: (-badness(r), r["sample"]))
    return {
        "stopped": sum(r["stopped"] for r in rows),
        "stopping_distance_m": _stats(r["stopping_distance_m"] for r in rows),
        "bound_m": _stats(r["bound_m"] for r in rows),
        "distance_over_bound": _stats(r["distance_over_bound"] for r in rows),
        "wheel_lock_s": _stats(r["wheel_lock_s"] for r in rows),
        "samples_with_wheel_lock": len(lock),
        "samples_with_failsafe": len(fs),
        "fraction_with_wheel_lock": len(lock) / n if n else None,
        "fraction_with_failsafe": len(fs) / n if n else None,
        "worst": [r["sample"] for r in order[:worst]],
    }


def rerun_command(seed: int, index: int, config: str | None = None, controller: str = "odafnc",
                  reference: str = "table") -> str:
    """The command that reruns one sample alone and prints its row."""
    cmd = f"abs-sim sweep --seed {seed} --only {index}"
    if config not in (None, DEFAULT_CONFIG):
        cmd += f" --config {config}"
    if controller != "odafnc":
        cmd += f" --controller {controller}"
    if reference != "table":
        cmd += f" --reference {reference}"
    return cmd + " --json"


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, list):
        return ";".join(str(v) for v in value)
    return str(value)


def write_results(out: Path, result: dict) -> list[Path]:
    """sweep.csv (one row per sample, COLUMNS) and sweep.json (the --json object) in out."""
    out.mkdir(parents=True, exist_ok=True)
    csv_path, json_path = out / "sweep.csv", out / "sweep.json"
    with csv_path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(COLUMNS)
        for row in result["rows"]:
            w.writerow([_cell(row[c]) for c in COLUMNS])
    json_path.write_text(json.dumps(result, indent=1) + "\n")
    return [csv_path, json_path]


def plot(rows: list[dict], path: Path) -> Path:
    """The distributions: stopping distance against the actuator bound, distance over the
    bound, wheel lock time, and the samples with FAILSAFE and wheel lock by fault (one
    figure of four panels)."""
    import matplotlib  # here, not at the top: pyplot costs 0.35 s of every abs-sim start

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["stopped"] and r["bound_m"] is not None]
    fs = np.array([r["failsafe_entries"] > 0 for r in ok], dtype=bool)
    d = np.array([r["stopping_distance_m"] for r in ok], dtype=float)
    b = np.array([r["bound_m"] for r in ok], dtype=float)
    fig, ax = plt.subplots(2, 2, figsize=(11, 8.5))
    a = ax[0, 0]
    a.scatter(b[~fs], d[~fs], s=8, alpha=0.6, label="no FAILSAFE")
    if fs.any():
        a.scatter(b[fs], d[fs], s=14, color="tab:red", marker="x", label="FAILSAFE in the stop")
    if b.size:
        lim = [0.0, float(max(b.max(), d.max())) * 1.05]
        a.plot(lim, lim, "k--", lw=0.8, label="= actuator bound")
    a.set_xlabel("actuator bound (ideal-actuator + optimizer), m")
    a.set_ylabel("stopping distance, ECU, m")
    a.set_title("stopping distance against the actuator bound")
    a.legend(fontsize=8)
    a = ax[0, 1]
    if b.size:
        a.hist(d / b, bins=40, color="tab:blue")
    a.set_xlabel("stopping distance / bound")
    a.set_ylabel("samples")
    a.set_title("distance over the bound")
    a = ax[1, 0]
    lock = np.array([r["wheel_lock_s"] for r in rows], dtype=float)
    a.hist(lock, bins=40, color="tab:orange")
    a.set_xlabel("wheel lock above 10 km/h, s")
    a.set_ylabel("samples")
    a.set_yscale("log")
    a.set_title(f"wheel lock ({int(np.count_nonzero(lock > 0))} of {len(rows)} samples > 0)")
    a = ax[1, 1]
    kinds = sorted({r["fault"] for r in rows}, key=lambda f: (f != "none", f))
    n_all = [sum(r["fault"] == f for r in rows) for f in kinds]
    n_fs = [sum(r["fault"] == f and r["failsafe_entries"] > 0 for r in rows) for f in kinds]
    n_lock = [sum(r["fault"] == f and r["wheel_lock_s"] > 0 for r in rows) for f in kinds]
    x = np.arange(len(kinds))
    a.bar(x - 0.27, n_all, 0.27, color="tab:grey", label="samples")
    a.bar(x, n_fs, 0.27, color="tab:red", label="with FAILSAFE")
    a.bar(x + 0.27, n_lock, 0.27, color="tab:orange", label="with wheel lock")
    a.set_xticks(x, kinds, rotation=30, ha="right", fontsize=8)
    a.set_ylabel("samples")
    a.set_title("FAILSAFE and wheel lock by the sample's fault")
    a.legend(fontsize=8)
    fig.suptitle(f"abs-sim sweep: {len(rows)} samples ({len(rows) - len(ok)} without a stop)")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
