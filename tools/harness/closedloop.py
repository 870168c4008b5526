"""One-process closed loop: plant, road observer and a controller, stepped per ECU period.

This is the engine behind `abs-sim simulate`: the plant node and the ECU
node (plant/node.py, ecu/node.py) with their frames passed in memory through
one BusLink (tools/harness/link.py: the third node and the fault injector, as in the
two processes of `abs-sim run`), each period by the nodes' period functions
(`run_period`). The plant is stepped one PWM period (= ECU period) at a
time; the controller sees the plant's outputs at the start of the period and
its duties act during the period (`delay_periods` = 1 adds one period
between sampling and actuation).
"""
from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from dbc import secoc
from dbc.codec import Codec
from dbc.rx import secoc_report
from dbc.wheels import HALF, column_names
from ecu import registry
from ecu.calibration import CAR_CALIBRATIONS, OdafncCalibration
from ecu.floatref.fuzzy_basis import FuzzyBasis
from ecu.node import EcuNode
from plant.bounds import BOUNDS as BOUND_SPECS, NAMES as BOUND_NAMES, TrackOnReach, make_bound
from plant.node import PlantNode, row_fields
from plant.scenario import Scenario
from tools.harness.faults import DEFAULT_BITRATE, sensor_faults
from tools.harness.link import BusLink

#: The bounds: the plant alone, no ECU (plant/bounds.py).
BOUNDS = BOUND_NAMES
#: The --ecu values: the implementations of a controller with several (odafnc: fixed, float).
ECUS = registry.ecu_variants()


def controller_names() -> tuple[str, ...]:
    """Every --controller name: the registered ECU controllers (ecu/registry.py, installed
    plug-ins included), then the bounds."""
    return ecu_controllers() + BOUNDS


def ecu_controllers() -> tuple[str, ...]:
    """The --controller names that run in an ECU (every one but the bounds; a plug-in that
    takes a bound's name is left out)."""
    return tuple(name for name in registry.families() if name not in BOUNDS)


def declares(controller: str, prop: str) -> bool:
    """Whether `--controller controller` declares `prop` in its spec (ecu/contract.py:
    is_abs, onboard_reference, allocation_free, has_theta); False for a bound."""
    return controller not in BOUNDS and registry.declares(controller, prop)


def ecu_variants(controller: str) -> tuple[str, ...]:
    """The --ecu values `controller` tells apart (odafnc: fixed, float); () if it has one."""
    return () if controller in BOUNDS else registry.variants(controller)


def controller_table() -> tuple[list[dict], list[str]]:
    """Every registered controller as a row (name, ecu, kind, description, declared
    properties, source), the ECU's then the bounds', and one line per unusable plug-in."""
    specs, problems = registry.specs()
    problems += [f"controller plug-in {s.name!r}: the name of a bound; ignored"
                 for s in specs if s.name in BOUNDS]
    specs = [s for s in specs if s.name not in BOUNDS]
    rows = [{"name": s.family, "ecu": s.variant or None, "kind": s.kind,
             "description": s.description, "abs": s.is_abs, "allocation_free": s.allocation_free,
             "onboard_reference": s.onboard_reference,
             "source": registry.source(s.name)} for s in specs]
    rows += [{"name": b.name, "ecu": None, "kind": b.kind, "description": b.description,
              "abs": False, "allocation_free": False, "onboard_reference": False,
              "source": "built-in"} for b in BOUND_SPECS]
    return rows, problems


@dataclass(frozen=True)
class RunConfig:
    """What to simulate."""

    scenario: Scenario
    controller: str = "odafnc"
    reference: str = "table"
    ecu: str = "float"
    # the ECU's; None: the one calibrated for the scenario's car (ecu/calibration CAR_CALIBRATIONS)
    calibration: OdafncCalibration | None = None
    delay_periods: int = 0
    max_substep: float = 0.0005  # s, plant RK4 substep
    max_time: float = 120.0  # s
    # decomposition helpers for the reproduction report (ideal runs only / hybrids):
    ideal_cutoff: bool = False  # ideal, ideal-actuator: lock the wheels below the cut-off, as the ECU does
    # the controller until each wheel's slip first reaches the reference, then ideal tracking
    # of that wheel (with the cut-off), as ideal-actuator after its full build
    track_on_reach: bool = False
    faults: tuple = ()  # tools.harness.faults.Fault, applied on the in-memory bus (tools/harness/link.py)
    seed: int = 0  # of the fault injector
    bitrate: int = DEFAULT_BITRATE  # bit/s, the bus capacity of the flood model
    # SecOC on the control path (dbc/secoc.py): a fresh key per run, in memory only, unless
    # `key` is given (tests); False (--no-secoc, unsafe): frames not authenticated
    secoc: bool = True
    key: bytes | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        if self.calibration is None:  # the ECU calibrated for the scenario's car
            object.__setattr__(self, "calibration", CAR_CALIBRATIONS[self.scenario.car])


@dataclass
class Trace:
    """Per-period samples of a run (arrays of equal length), SI units.

    Per-wheel arrays are (n, wheels): one column per wheel in the order of `wheels`
    (dbc/wheels.py; the half car's front and rear). duty_dump, theta_norm and
    observer_error default to NaN where a source has none (a trace rebuilt from a log
    without those frames); e1 and duty_hold are derived."""

    t: np.ndarray
    v: np.ndarray
    x: np.ndarray
    omega: np.ndarray  # (n, wheels)
    slip: np.ndarray  # (n, wheels)
    reference: np.ndarray  # (n, wheels)
    u: np.ndarray  # (n, wheels) Pa/s
    pressure: np.ndarray  # (n, wheels) Pa
    duty_build: np.ndarray  # (n, wheels)
    mode: np.ndarray  # (n,)
    surface: np.ndarray  # (n,)
    segment_starts: tuple[float, ...] = ()
    stopped: bool = False
    meta: dict = field(default_factory=dict)
    duty_dump: np.ndarray | None = None  # (n, wheels), what the plant applied (VALVE_CMD)
    theta_norm: np.ndarray | None = None  # (n, wheels) Pa/s, ||theta|| from ECU_CTRL_*, held
    observer_error: np.ndarray | None = None  # (n, wheels) e_tilde_1 of (25) from ECU_CTRL_*
    # issue 12: the ECU's estimates (ECU_REFSPEED; NaN without an ECU) and the sensors' readings
    v_est: np.ndarray | None = None  # (n,) m/s, the reference speed
    accel_est: np.ndarray | None = None  # (n,) m/s^2, the acceleration estimate
    omega_meas: np.ndarray | None = None  # (n, wheels) rad/s, the wheel-speed sensors
    accel_meas: np.ndarray | None = None  # (n,) m/s^2, the accelerometer (LONG_ACCEL)
    sensor_fault: np.ndarray | None = None  # (n,) ECU_DIAG.SensorFault
    # --reference onboard in simulate: the ECU's own y_m and desired slip s_hat per period
    # (ecu/*/peak_slip.py; not on the bus); `reference` is then the plant's true optimum
    onboard_y_m: np.ndarray | None = None  # (n, wheels)
    onboard_s_hat: np.ndarray | None = None  # (n, wheels)
    wheels: tuple[str, ...] = HALF  # the positions of the per-wheel columns (dbc/wheels.py)

    def __post_init__(self) -> None:
        for name in ("duty_dump", "theta_norm", "observer_error", "omega_meas"):
            if getattr(self, name) is None:
                setattr(self, name, np.full((len(self.t), len(self.wheels)), np.nan))
        for name in ("v_est", "accel_est", "accel_meas", "sensor_fault"):
            if getattr(self, name) is None:
                setattr(self, name, np.full(len(self.t), np.nan))

    @property
    def e1(self) -> np.ndarray:
        """(n, wheels) tracking error e_1 = y_m - lambda of (25), reference minus slip."""
        return self.reference - self.slip

    @property
    def duty_hold(self) -> np.ndarray:
        """(n, wheels) fraction of the period with both valves closed: 1 - build - dump, >= 0."""
        return np.clip(1.0 - self.duty_build - self.duty_dump, 0.0, 1.0)


def ecu_kind(cfg: "RunConfig") -> str:
    """The ECU node's controller for a run: the firmware or float ODAFNC, or a baseline."""
    if cfg.controller == "odafnc":
        if cfg.ecu not in ECUS:
            raise ValueError(f"--ecu must be one of {', '.join(ECUS)}, got {cfg.ecu!r}")
        return cfg.ecu
    return cfg.controller


def run(cfg: RunConfig) -> Trace:
    """Simulate one braking run until the vehicle stops (v < 0.1 m/s) or max_time.

    The plant node and the ECU node exchange their DBC frames in memory, in the
    order the lockstep mode of `abs-sim run` puts them on the bus."""
    names = controller_names()
    if cfg.controller not in names:
        raise ValueError(f"--controller must be one of {', '.join(names)}, got {cfg.controller!r}")
    cal = cfg.calibration
    key = (cfg.key if cfg.key is not None else secoc.new_key()) if cfg.secoc else None
    codec = Codec(key=key)  # both nodes' senders; the third node has its own, without the key
    lock_below = cal.cutoff_speed if (cfg.ideal_cutoff or cfg.track_on_reach) else -1.0
    bound = make_bound(cfg.controller, lock_below) if cfg.controller in BOUNDS else None
    plant = PlantNode(cfg.scenario, cfg.reference, cal.period, cfg.max_substep, bound=bound,
                      codec=codec, track=TrackOnReach(lock_below) if cfg.track_on_reach else None,
                      delay_periods=cfg.delay_periods, key=key,
                      sensor_faults=sensor_faults(cfg.faults))
    ecu = None if bound is not None else EcuNode(ecu_kind(cfg), cal, codec=codec, key=key,
                                                 onboard=cfg.reference == "onboard")
    n_max = int(round(cfg.max_time / cal.period)) + plant.cruise_periods  # max_time from t = 0
    link = BusLink(cfg.faults, cfg.seed, codec.db, cal.period, cfg.bitrate,
                   origin=plant.cruise_periods * cal.period)
    frames = plant.outgoing()
    for k in range(n_max):
        if ecu is None:  # a bound: the plant alone
            frames = plant.run_period([])
        else:
            wire = link.wire(k)  # the third node's frames go ahead of the plant's
            replies = link.to_ecu(ecu, k, wire + frames)
            frames = link.to_plant(plant, k, frames, replies)
        if not frames:
            break
    trace = trace_from_rows(plant.rows + [plant.final_row()], cfg, plant.stopped, plant.wheels,
                            plant.segment_starts())
    if ecu is not None and ecu.onboard:
        attach_onboard(trace, ecu.onboard_log)
    trace.meta["fallback_periods"] = plant.fallback_periods
    trace.meta["valve_commands_accepted"] = plant.valve_commands
    trace.meta["stale_commands_refused"] = plant.stale_refused
    trace.meta["missed_cycles"] = 0  # frames in memory: no reply can be missed
    if plant.tracking_from is not None:  # ideal-actuator, track_on_reach
        trace.meta["tracking_from_s"] = list(plant.tracking_from)
    if ecu is not None:
        trace.meta["ecu_rejected_frames"] = dict(ecu.rx.counts)
        trace.meta["failsafe_entries"] = ecu.failsafe_entries
        trace.meta.update(theta_meta(cal, ecu.theta_initial, ecu.theta_si()))
    trace.meta["plant_rejected_frames"] = dict(plant.rx.counts)
    trace.meta["secoc"] = key is not None
    trace.meta["secoc_nodes"] = {"plant": secoc_report(plant.rx)}
    if ecu is not None:
        trace.meta["secoc_nodes"]["ecu"] = secoc_report(ecu.rx)
    if cfg.faults:
        trace.meta["faults"] = [str(f) for f in cfg.faults]
    trace.meta.update(link.report())
    return trace


def attach_onboard(trace: Trace, log) -> None:
    """The onboard estimator's ([y_m], [s_hat]) per ECU cycle (EcuNode.onboard_log, or the ECU
    process's report) as trace.onboard_y_m / onboard_s_hat, one row per sample (the last held)."""
    if not log:
        return
    n = len(trace.t)
    rows = list(log[:n]) + [log[-1]] * max(0, n - len(log))
    trace.onboard_y_m = np.array([r[0] for r in rows], dtype=float)
    trace.onboard_s_hat = np.array([r[1] for r in rows], dtype=float)


def trace_from_rows(rows, cfg: RunConfig, stopped: bool, wheels: tuple[str, ...] = HALF,
                    segment_starts=None) -> Trace:
    """A Trace from the plant node's rows (plant/node.py row_fields of `wheels`), in memory or
    from a file; `segment_starts`: the instants the surface changed under a wheel
    (PlantNode.segment_starts), by default the scenario's time schedule."""
    a = np.array(rows, dtype=float)
    col = {name: i for i, name in enumerate(row_fields(wheels))}
    car = cfg.scenario.vehicle_params()  # its radius and tyre, for the figures

    def pair(name: str) -> np.ndarray:
        return a[:, [col[c] for c in column_names(name, wheels)]]

    return Trace(t=a[:, col["t"]], v=a[:, col["v"]], x=a[:, col["x"]], omega=pair("omega"),
                 slip=pair("slip"), reference=pair("ref"), u=pair("u"), pressure=pair("p"),
                 duty_build=pair("duty_build"), mode=a[:, col["mode"]].astype(int),
                 surface=a[:, col["surface"]].astype(int), duty_dump=pair("duty_dump"),
                 theta_norm=pair("theta_norm"), observer_error=pair("observer_error"),
                 v_est=a[:, col["v_est"]], accel_est=a[:, col["accel_est"]],
                 omega_meas=pair("omega_meas"), accel_meas=a[:, col["accel_meas"]],
                 sensor_fault=a[:, col["sensor_fault"]],
                 segment_starts=(tuple(segment_starts) if segment_starts is not None
                                 else cfg.scenario.segment_starts()),
                 stopped=stopped, wheels=wheels,
                 meta={"scenario": cfg.scenario.name, "controller": cfg.controller,
                       "reference": cfg.reference, "ecu": cfg.ecu,
                       "surface_names": [surf.name for surf in cfg.scenario.surfaces],
                       "wheel_radius": car.wheel_radius, "tyre": car.tyre,
                       "theta_initial": None, "theta_final": None})


def theta_meta(cal: OdafncCalibration, initial, final) -> dict:
    """trace.meta entries of the rule weights: theta_initial / theta_final per channel (Pa/s,
    lists of h = sets^2 values, None without an ODAFNC), and for the plots the rule grid
    (rule_centres_e1, rule_centres_e2: the centres of e_hat_1 (-) and e_hat_2 (1/s), rule
    i = i1 * sets + i2, ecu/floatref/fuzzy_basis.py) and theta_nominal, the nominal rule
    table of (21) (OdafncCalibration.initial_theta at theta0_scale 1), Pa/s."""
    if initial is None:
        return {"theta_initial": None, "theta_final": None}

    if hasattr(cal, "theta0_scale"):  # the nominal table, whatever the start
        cal = replace(cal, theta0_scale=1.0)
    basis = FuzzyBasis(cal.sets_per_input, cal.e1_span, cal.e2_span)
    return {"theta_initial": initial, "theta_final": final,
            "theta_nominal": [float(x) for x in cal.initial_theta()],
            "rule_centres_e1": [float(c) for c in basis.c1],
            "rule_centres_e2": [float(c) for c in basis.c2]}
