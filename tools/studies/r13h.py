"""UN Regulation No 13-H, Annex 6 (vehicles with anti-lock systems), in simulation.

The procedure of Annex 6 on the half-vehicle plant (docs/REGULATION.md cites
the paragraphs and says what is and is not simulated):

* adhesion utilisation, para. 5.2 with Appendix 2: k per axle from
  single-axle braking without ABS from 50 km/h at constant line-pressure
  steps (z = 0.566 / t over 40 -> 20 km/h, t_m from the three smallest t
  within 1.05 t_min, rolling resistance of the unbraked axle, dynamic axle
  loads with h and E), k_M from the axles' k, z_AL with the ABS from 55 km/h
  (z_AL = 0.849 / t over 45 -> 15 km/h), epsilon = z_AL / k_M >= 0.75, on a
  high-adhesion (dry) and a low-adhesion surface (k <= 0.3: ice on the paper's car,
  snow on the realistic one);
* no lock of the directly controlled wheels on a sudden full application,
  para. 5.3.1 (40 km/h and 0.8 v_max <= 120 km/h), on the passage from high
  to low adhesion, para. 5.3.2 (at high and at low speed), and from low to
  high adhesion, para. 5.3.3 (about 50 km/h, with the deceleration rise);
* the part of the energy-consumption test of para. 5.1 a plant with an ideal
  supply can show: the ABS in control for the whole full application time t.

| symbol (Appendix 2) | code       | unit |
|---------------------|------------|------|
| z, z_m, z_AL        | z, z_al    | -    |
| t, t_min, t_m       | t_s, t_m   | s    |
| P g                 | weight     | N (the half vehicle: M g / 2, the plant's load) |
| F_f, F_r (static)   | f_front, f_rear | N |
| h, E                | cg_height, wheelbase | m |
| k_f, k_r, k_M       | k_f, k_r, k_m | - |
| epsilon             | epsilon    | -    |
"""
from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from functools import lru_cache

import numpy as np

from plant.model import PlantInputs
from plant.params import GRAVITY, VehicleParams
from plant.realistic import make_plant
from plant.scenario import DEFAULT_PRESET, PRESETS, Scenario, parse_scenario
from tools.analysis.kpi import LOCK_SLIP, pressure_cycle_rate
from tools.harness.closedloop import RunConfig, Trace, declares, ecu_controllers, ecu_variants, run

KMH = 1.0 / 3.6  # m/s per km/h
#: How far each number was checked against a text (read / not re-read): docs/REGULATION.md.
#: Appendix 2, para. 1.1.3 (read): z = 0.566 / t, t from 40 to 20 km/h (0.566 = 20 km/h / 3.6 / g).
K_SPEEDS_KMH = (40.0, 20.0)
K_INITIAL_KMH = 50.0  # para. 1.1.2 (read)
#: Appendix 2, z_AL = 0.849 / t_m, t from 45 to 15 km/h (read), from 55 km/h (not re-read)
#: (0.849 = 30 / 3.6 / g).
ZAL_SPEEDS_KMH = (45.0, 15.0)
ZAL_INITIAL_KMH = 55.0
#: para. 1.1.3.2 (read): the three t values within t_min and 1.05 t_min.
T_SPREAD = 1.05
T_COUNT = 3
#: para. 1.1.4 (read): rolling resistance of the unbraked axle, fraction of its static load.
ROLLING_DRIVEN = 0.015
ROLLING_NON_DRIVEN = 0.010
EPSILON_MIN = 0.75  # para. 5.2.1 (not re-read)
LOW_K_MAX = 0.3  # para. 5.2.2: the low-adhesion surface (not re-read; 0.3 read in 5.1)
HIGH_K_MIN = 0.5  # paras. 5.3.2 / 5.3.3: k_H >= 0.5 ... (read for 5.3.3 only)
RATIO_MIN = 2.0  # ... and k_H / k_L >= 2
#: para. 5.3.1 (not re-read): 40 km/h and 0.8 v_max but not above 120 km/h; the plant's car has no
#: v_max, we take v_max >= 150 km/h, so the high speed is 120 km/h (docs/REGULATION.md).
LOW_SPEED_KMH = 40.0
HIGH_SPEED_KMH = 120.0
V_MAX_KMH = 150.0
#: 5.3.2 at high and at low speed: passage speeds and the speeds the brakes are applied at
#: (ours: 20 km/h of fully cycling ABS on the high surface before the passage).
HIGH_TO_LOW = ((120.0, 100.0), (60.0, 40.0))  # (initial, passage) km/h
LOW_TO_HIGH = (70.0, 50.0)  # 5.3.3: passage at about 50 km/h (not re-read)
#: Wheel lock (para. 5.3, not re-read: brief locking allowed, none counted below 15 km/h):
#: slip >= 0.95 (tools/analysis/kpi.py) for longer than LOCK_BRIEF_S above LOCK_MIN_KMH; the duration is ours.
LOCK_MIN_KMH = 15.0
LOCK_BRIEF_S = 0.1
#: 5.3.3: "within a reasonable time" has no number in the text; ours: 1 s to reach
#: RISE_FRACTION of the braking rate 5.2 requires on the high surface (0.75 k_M,H).
RISE_LIMIT_S = 1.0
#: The low-adhesion surface (k <= 0.3, para. 5.2.2) of each preset: the paper's ice (k about
#: 0.13); on the realistic car Burckhardt's snow (peak mu about 0.2), since its ice (peak
#: 0.05) is glare ice far below the test surfaces and its stops from 120 km/h last a minute
#: (docs/REGULATION.md, "Which surfaces").
LOW_SURFACE = {"paper": "ice", "realistic": "snow"}
RISE_WINDOW_S = 0.05  # s, the deceleration is averaged over this window
#: 5.1: the full application lasts t = v_max / 7 (km/h -> s), at least 15 s, v_max (the maximum
#: design speed) taken at most 160 km/h (UN R13 Annex 13 para. 5.1.2.3, read; docs/REGULATION.md).
ENERGY_MIN_S = 15.0
ENERGY_VMAX_CAP_KMH = 160.0
#: Full cycling (EU 2015/68 Annex XI point 1, read): the ABS repeatedly modulates the brake force,
#: a stop where it modulates only once does not count. Reported per wheel as pressure cycles
#: (tools/analysis/kpi.py) in the z_AL window; FULL_CYCLING_MIN cycles on every wheel count as full cycling.
FULL_CYCLING_MIN = 2
#: k steps: line pressure as a fraction of the full supply (PlantInputs.brake_demand).
K_BISECTIONS = 7
K_BELOW = (0.97, 0.94)  # extra steps below the highest non-locking one, fractions of it
K_MAX_TIME = 60.0  # s of simulated time per step (a step that never reaches 20 km/h)

TESTS = ("adhesion-high", "adhesion-low", "lock-high-40", "lock-high-120", "lock-low-40",
         "lock-low-120", "high-to-low-100", "high-to-low-40", "low-to-high-50", "energy")


# -- the formulas of Appendix 2 ---------------------------------------------------------------
def braking_rate(t_s: float, v_hi_kmh: float = 40.0, v_lo_kmh: float = 20.0) -> float:
    """z = (v_hi - v_lo) / (3.6 g t): 0.566 / t for 40 -> 20 km/h (para. 1.1.3), 0.849 / t for 45 -> 15."""
    return (v_hi_kmh - v_lo_kmh) * KMH / (GRAVITY * t_s)


def mean_time(times) -> tuple[float, list[float]]:
    """t_m of para. 1.1.3.2: the mean of the three smallest t within [t_min, 1.05 t_min].

    With fewer than three such values, t_min itself (the paragraph's alternative).
    Returns (t_m, the values used)."""
    ts = sorted(float(t) for t in times)
    if not ts:
        raise ValueError("no valid time")
    chosen = [t for t in ts if t <= T_SPREAD * ts[0]][:T_COUNT]
    if len(chosen) < T_COUNT:
        chosen = ts[:1]
    return sum(chosen) / len(chosen), chosen


@dataclass(frozen=True)
class Axles:
    """Static axle loads and geometry: weight P g, F_f, F_r (N), h and E (m)."""

    weight: float
    f_front: float
    f_rear: float
    cg_height: float
    wheelbase: float

    @classmethod
    def of(cls, prm: VehicleParams) -> "Axles":
        """The plant's half vehicle: its load M g / 2 split by the CG position."""
        w = prm.half_weight
        return cls(w, w * prm.b_r / prm.wheelbase, w * prm.a_f / prm.wheelbase,
                   prm.cg_height, prm.wheelbase)

    def transfer(self, z: float) -> float:
        """Dynamic load transfer (h / E) z P g to the front axle at braking rate z, N."""
        return self.cg_height / self.wheelbase * z * self.weight


def k_front(z: float, ax: Axles, rolling_rear: float) -> float:
    """k_f: braking force z P g less the rear axle's rolling resistance, over F_f + (h/E) z P g."""
    return (z * ax.weight - rolling_rear * ax.f_rear) / (ax.f_front + ax.transfer(z))


def k_rear(z: float, ax: Axles, rolling_front: float) -> float:
    """k_r: braking force z P g less the front axle's rolling resistance, over F_r - (h/E) z P g."""
    return (z * ax.weight - rolling_front * ax.f_front) / (ax.f_rear - ax.transfer(z))


def k_vehicle(k_f: float, k_r: float, z_al: float, ax: Axles) -> float:
    """k_M = (k_f F_fdyn + k_r F_rdyn) / (P g), the dynamic loads at z_AL."""
    return (k_f * (ax.f_front + ax.transfer(z_al))
            + k_r * (ax.f_rear - ax.transfer(z_al))) / ax.weight


def epsilon(z_al: float, k_m: float) -> float:
    """epsilon = z_AL / k_M (para. 5.2.1 and Appendix 2)."""
    return z_al / k_m


# -- trace measures ---------------------------------------------------------------------------
def crossing_time(t, v, speed: float) -> float | None:
    """First time the speed falls to `speed` (m/s), linearly interpolated; None if it never does."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    idx = np.flatnonzero(v <= speed)
    if idx.size == 0:
        return None
    i = int(idx[0])
    if i == 0:
        return float(t[0])
    v0, v1 = v[i - 1], v[i]
    return float(t[i - 1] + (t[i] - t[i - 1]) * (v0 - speed) / (v0 - v1))


def interval_time(t, v, hi_kmh: float, lo_kmh: float) -> float | None:
    """Time for the speed to fall from hi_kmh to lo_kmh, s; None if the run does not cover it."""
    a, b = crossing_time(t, v, hi_kmh * KMH), crossing_time(t, v, lo_kmh * KMH)
    if a is None or b is None or b <= a:
        return None
    return b - a


def lock_episodes(t, v, slip, min_kmh: float = LOCK_MIN_KMH) -> list[tuple[int, float, float]]:
    """Wheel-lock episodes (wheel, start s, duration s): slip >= 0.95 above min_kmh.

    A sample counts for its period (to the next sample); slip is (n, wheels)."""
    t = np.asarray(t, dtype=float)
    slip = np.asarray(slip, dtype=float)
    dt = np.diff(t, append=t[-1])
    above = np.asarray(v, dtype=float) > min_kmh * KMH
    out = []
    for w in range(slip.shape[1]):
        locked = (slip[:, w] >= LOCK_SLIP) & above
        start, dur = None, 0.0
        for i, flag in enumerate(locked):
            if flag:
                if start is None:
                    start, dur = float(t[i]), 0.0
                dur += float(dt[i])
            elif start is not None:
                out.append((w, start, dur))
                start = None
        if start is not None:
            out.append((w, start, dur))
    return out


def lock_summary(trace: Trace) -> dict:
    """wheel_lock (an episode longer than LOCK_BRIEF_S above 15 km/h); locked time summed over
    the wheels and the longest episode, s."""
    eps = lock_episodes(trace.t, trace.v, trace.slip)
    longest = max((d for _, _, d in eps), default=0.0)
    return {"wheel_lock": longest > LOCK_BRIEF_S + 1e-9,
            "wheel_lock_s": round(sum(d for _, _, d in eps), 3),
            "longest_lock_s": round(longest, 3)}


def deceleration(t, v, window: float = RISE_WINDOW_S) -> np.ndarray:
    """-dv/dt averaged over `window` (backward difference over the window), m/s^2."""
    t = np.asarray(t, dtype=float)
    v = np.asarray(v, dtype=float)
    n = max(1, int(round(window / float(t[1] - t[0])))) if len(t) > 1 else 1
    a = np.full(len(t), np.nan)
    a[n:] = -(v[n:] - v[:-n]) / (t[n:] - t[:-n])
    return a


# -- scenarios --------------------------------------------------------------------------------
def scenario(name: str, v0_kmh: float, surfaces, durations=(), mass_kg: float | None = None,
             preset: str = DEFAULT_PRESET) -> Scenario:
    """A braking scenario through plant.scenario.parse_scenario: surfaces in order, durations
    (s), on `preset`'s car (plant/scenario.py PRESETS)."""
    segs = []
    for i, s in enumerate(surfaces):
        seg = {"surface": s}
        if i < len(surfaces) - 1:
            seg["duration"] = float(durations[i])
        segs.append(seg)
    data = {"name": name, "v0": v0_kmh * KMH, "segment": segs, "preset": preset}
    if mass_kg is not None:
        data["mass_kg"] = mass_kg
    return parse_scenario(data, f"r13h:{name}")


# -- k: single-axle braking without ABS (Appendix 2, para. 1.1) -------------------------------
def k_step(surface: str, axle: int, demand: float, period: float = 0.005,
           mass_kg: float | None = None, preset: str = DEFAULT_PRESET) -> dict:
    """One constant line-pressure stop from 50 km/h with only `axle` (0 front, 1 rear) braked.

    The braked axle's build valve stays open at `demand` (fraction of the full supply);
    the other axle's dump valve stays open, its pressure at the release point, no brake
    torque. The step is invalid ("locked") if the braked wheel locks above 20 km/h
    (para. 1.1.1: without locking; 1.1.3.1: lock allowed below 20 km/h). Returns t
    (40 -> 20 km/h, s), locked, and the braked tyre's mean F_x / N over that interval."""
    sc = scenario(f"k-{surface}", K_INITIAL_KMH, [surface], mass_kg=mass_kg, preset=preset)
    plant = make_plant(sc.road(), sc.vehicle_params(), period=period)
    # the half car's wheel i is axle i: build open on the braked one, dump on the others
    build = tuple(1.0 if i == axle else 0.0 for i in range(len(plant.wheels)))
    dump = tuple(0.0 if i == axle else 1.0 for i in range(len(plant.wheels)))
    inputs = PlantInputs(build, dump, demand)
    state = plant.initial_state(sc.v0)
    out = plant.outputs(state)
    hi, lo = K_SPEEDS_KMH[0] * KMH, K_SPEEDS_KMH[1] * KMH
    ts, vs, ratio = [out.t], [out.v], []
    locked = False
    for _ in range(int(round(K_MAX_TIME / period))):
        state, out = plant.step(state, inputs)
        ts.append(out.t)
        vs.append(out.v)
        if lo < out.v <= hi:
            ratio.append(out.long_force[axle] / out.normal_force[axle])
        if out.slip[axle] >= LOCK_SLIP and out.v > lo:
            locked = True
            break
        if out.v <= lo:
            break
    t = None if locked else interval_time(ts, vs, *K_SPEEDS_KMH)
    return {"demand": demand, "t_s": t, "locked": locked or t is None,
            "tyre_ratio": float(np.mean(ratio)) if ratio and not locked else None}


def _lock_demand_guess(surface: str, axle: int, prm: VehicleParams,
                       preset: str = DEFAULT_PRESET) -> float:
    """The line pressure (fraction of the supply) where the brake torque equals mu0 N R on the
    static load: the test engineer's first step, bracketed by bisection afterwards."""
    ax = Axles.of(prm)
    load = ax.f_front if axle == 0 else ax.f_rear
    mu0 = scenario("k", K_INITIAL_KMH, [surface], preset=preset).surfaces[0].mu0  # the car's tyre
    p = mu0 * load * prm.wheel_radius / prm.brake_gains[axle] + prm.release_pressure
    return min(1.0, (p - prm.reservoir_pressure) / (prm.supply_pressure - prm.reservoir_pressure))


@lru_cache(maxsize=None)
def measure_k_axle(surface: str, axle: int, period: float = 0.005,
                   mass_kg: float | None = None, preset: str = DEFAULT_PRESET) -> dict:
    """The line-pressure steps of para. 1.1.3 for one axle: bisection on the highest
    non-locking pressure from [guess/2, 2 guess], then steps at 97 % and 94 % of it.

    Returns the steps, t_min, the t values used, t_m and z_m = 0.566 / t_m."""
    prm = scenario("k", K_INITIAL_KMH, [surface], mass_kg=mass_kg, preset=preset).vehicle_params()
    guess = _lock_demand_guess(surface, axle, prm, preset)
    hi = min(1.0, 2.0 * guess)
    s = k_step(surface, axle, hi, period, mass_kg, preset)
    steps = [s]
    while not s["locked"] and hi < 1.0:  # the bracket must hold a locking step ...
        hi = min(1.0, 2.0 * hi)
        s = k_step(surface, axle, hi, period, mass_kg, preset)
        steps.append(s)
    hi_locks = s["locked"]
    lo = hi
    if hi_locks:
        lo = 0.5 * guess
        s = k_step(surface, axle, lo, period, mass_kg, preset)
        steps.append(s)
        while s["locked"]:  # ... and a non-locking one
            hi, lo = lo, 0.5 * lo
            s = k_step(surface, axle, lo, period, mass_kg, preset)
            steps.append(s)
        for _ in range(K_BISECTIONS):
            mid = 0.5 * (lo + hi)
            s = k_step(surface, axle, mid, period, mass_kg, preset)
            steps.append(s)
            if s["locked"]:
                hi = mid
            else:
                lo = mid
    for f in K_BELOW:
        steps.append(k_step(surface, axle, f * lo, period, mass_kg, preset))
    valid = [s for s in steps if not s["locked"]]
    t_m, used = mean_time(s["t_s"] for s in valid)
    best = min(valid, key=lambda s: s["t_s"])
    return {"steps": sorted(steps, key=lambda s: s["demand"]), "t_min": best["t_s"],
            "t_used": used, "t_m": t_m, "z_m": braking_rate(t_m, *K_SPEEDS_KMH),
            "tyre_ratio": max(s["tyre_ratio"] for s in valid),
            "highest_demand": lo, "lowest_locking_demand": hi if hi_locks else None}


def measure_k(surface: str, period: float = 0.005, mass_kg: float | None = None,
              rolling=(ROLLING_NON_DRIVEN, ROLLING_NON_DRIVEN),
              preset: str = DEFAULT_PRESET) -> dict:
    """k_f and k_r of Appendix 2 on `surface`; rolling: the (front, rear) axles' rolling
    resistance when unbraked (para. 1.1.4; the plant has no driveline: both non-driven)."""
    prm = scenario("k", K_INITIAL_KMH, [surface], mass_kg=mass_kg, preset=preset).vehicle_params()
    ax = Axles.of(prm)
    front = measure_k_axle(surface, 0, period, mass_kg, preset)
    rear = measure_k_axle(surface, 1, period, mass_kg, preset)
    # para. 1.1.6: k rounded to three decimal places
    k_f = round(k_front(front["z_m"], ax, rolling[1]), 3)
    k_r = round(k_rear(rear["z_m"], ax, rolling[0]), 3)
    return {"surface": surface, "k_f": k_f, "k_r": k_r, "front": front, "rear": rear,
            "axles": ax, "tyre_k_f": round(front["tyre_ratio"], 3),
            "tyre_k_r": round(rear["tyre_ratio"], 3)}


# -- the closed-loop tests --------------------------------------------------------------------
@dataclass(frozen=True)
class Setup:
    """What is put through the procedure: controller, reference, ECU, calibration, mass."""

    controller: str = "odafnc"
    reference: str = "table"
    ecu: str = "fixed"
    calibration: object = None  # None: the project's default calibration
    mass_kg: float | None = None
    preset: str = DEFAULT_PRESET  # plant/scenario.py PRESETS: the car and its plant

    def run(self, sc: Scenario, max_time: float = 120.0) -> Trace:
        """One braking run of this setup on scenario `sc` (full application from t = 0)."""
        cfg = RunConfig(sc, controller=self.controller, reference=self.reference, ecu=self.ecu,
                        max_time=max_time)
        if self.calibration is not None:
            cfg = replace(cfg, calibration=self.calibration)
        return run(cfg)

    @property
    def cal(self):
        """The calibration in force (the RunConfig default when None)."""
        if self.calibration is not None:
            return self.calibration
        return RunConfig(scenario("cal", 50.0, ["dry"], preset=self.preset)).calibration

    @property
    def has_abs(self) -> bool:
        """False for plain braking (no-abs: its spec does not declare an ABS): z_AL of
        Appendix 2 needs a cycling ABS."""
        return declares(self.controller, "is_abs")


def _abs_active(trace: Trace) -> float:
    """Seconds of ECU mode ACTIVE (1) in a trace."""
    dt = np.diff(trace.t, append=trace.t[-1])
    return float(np.sum(dt[trace.mode == 1]))


def adhesion_row(setup: Setup, surface: str, low: bool, period: float) -> dict:
    """Para. 5.2 / Appendix 2 on one surface: k, z_AL, k_M, epsilon >= 0.75."""
    k = measure_k(surface, period, setup.mass_kg, preset=setup.preset)
    ax = k["axles"]
    row = {"test": "adhesion-low" if low else "adhesion-high", "paragraph": "5.2, App. 2",
           "surface": surface, "k_f": k["k_f"], "k_r": k["k_r"],
           "t_m_front_s": round(k["front"]["t_m"], 4), "t_m_rear_s": round(k["rear"]["t_m"], 4),
           "k_steps": len(k["front"]["steps"]) + len(k["rear"]["steps"])}
    tr = setup.run(scenario(f"zal-{surface}", ZAL_INITIAL_KMH, [surface], mass_kg=setup.mass_kg,
                            preset=setup.preset))
    row.update(lock_summary(tr))
    t_al = interval_time(tr.t, tr.v, *ZAL_SPEEDS_KMH)
    z_al = braking_rate(t_al, *ZAL_SPEEDS_KMH) if t_al else None
    row["t_al_s"] = round(t_al, 4) if t_al else None
    row["z_al"] = round(z_al, 4) if z_al else None
    # k_M at z_AL; without ABS z_AL is not defined (the ABS must be fully cycling)
    z_for_km = z_al if (setup.has_abs and z_al) else 0.0
    k_m = k_vehicle(k["k_f"], k["k_r"], z_for_km, ax)
    row["k_m"] = round(k_m, 3)
    # the same formula with the plant's own rolling resistance (none: the tyre model has
    # no rolling resistance), and k_M from the braked tyre's measured F_x / N
    k0 = measure_k(surface, period, setup.mass_kg, rolling=(0.0, 0.0), preset=setup.preset)
    row["k_m_no_rolling"] = round(k_vehicle(k0["k_f"], k0["k_r"], z_for_km, ax), 3)
    row["k_m_tyre"] = round(k_vehicle(k["tyre_k_f"], k["tyre_k_r"], z_for_km, ax), 3)
    checks = []
    if low:
        row["surface_ok"] = max(k_m, row["k_m_tyre"]) <= LOW_K_MAX
        checks.append(row["surface_ok"])
    if setup.has_abs and z_al:
        eps = round(epsilon(z_al, k_m), 2)  # Appendix 2: two decimal places
        row["epsilon"] = eps
        row["epsilon_no_rolling"] = round(epsilon(z_al, row["k_m_no_rolling"]), 2)
        row["epsilon_tyre"] = round(epsilon(z_al, row["k_m_tyre"]), 2)
        row["abs_active_s"] = round(_abs_active(tr), 3)
        # Appendix 2 asks for z_AL with the ABS fully cycling: reported, not a pass criterion
        cycles = cycles_in_window(tr, *ZAL_SPEEDS_KMH)
        row["zal_pressure_cycles"] = cycles
        row["full_cycling"] = all(c >= FULL_CYCLING_MIN for c in cycles)
        # Appendix 2: epsilon > 1.00 -> repeat the k measurement (10 % tolerance); a
        # deterministic simulation repeats it identically, so this is only flagged
        row["repeat_k"] = eps > 1.00
        row["k_within_tolerance"] = eps <= 1.10
        # pass under each reading of k (the literal formula credits the plant with a
        # rolling resistance it does not have: docs/REGULATION.md)
        low_eps = min(eps, row["epsilon_no_rolling"], row["epsilon_tyre"])
        checks.append(low_eps >= EPSILON_MIN)
    else:
        row["epsilon"] = None
        row["note"] = ("not applicable: z_AL needs the anti-lock system fully cycling; "
                       "a vehicle without one cannot satisfy para. 5.2")
        if z_al:
            row["z_no_abs"] = row["z_al"]
        checks.append(False)
    row["pass"] = all(checks)
    return row


def lock_row(setup: Setup, surface: str, v0_kmh: float, test: str) -> dict:
    """Para. 5.3.1: sudden full application from v0 on one surface; no directly controlled
    wheel may lock (brief locking and locking below 15 km/h allowed)."""
    tr = setup.run(scenario(test, v0_kmh, [surface], mass_kg=setup.mass_kg,
                            preset=setup.preset))
    row = {"test": test, "paragraph": "5.3.1", "surface": surface, "v0_kmh": v0_kmh,
           "epsilon": None}
    row.update(lock_summary(tr))
    row["pass"] = not row["wheel_lock"]
    return row


def _passage_time(setup: Setup, first: str, v0_kmh: float, passage_kmh: float) -> float:
    """When the setup, braking on `first` alone from v0, passes `passage_kmh` (s)."""
    horizon = (v0_kmh - passage_kmh) * KMH / (0.05 * GRAVITY) + 1.0
    tr = setup.run(scenario("pre", v0_kmh, [first], mass_kg=setup.mass_kg,
                            preset=setup.preset), max_time=horizon)
    t = crossing_time(tr.t, tr.v, passage_kmh * KMH)
    if t is None:
        raise RuntimeError(f"{setup.controller} on {first} never reached {passage_kmh} km/h")
    return t


def transition_row(setup: Setup, first: str, second: str, v0_kmh: float, passage_kmh: float,
                   test: str, k_high: float, k_low: float, high_km: float | None = None) -> dict:
    """Paras. 5.3.2 / 5.3.3: a full application on `first`, the passage to `second` at
    passage_kmh (the surface changes for both axles at once: the half vehicle has no
    wheelbase delay); no directly controlled wheel may lock. Low to high (high_km given):
    the deceleration must also reach 0.75 k_M,H g within RISE_LIMIT_S of the passage."""
    t_pass = _passage_time(setup, first, v0_kmh, passage_kmh)
    tr = setup.run(scenario(test, v0_kmh, [first, second], [t_pass], mass_kg=setup.mass_kg,
                            preset=setup.preset))
    row = {"test": test, "paragraph": "5.3.3" if high_km is not None else "5.3.2",
           "surface": f"{first}->{second}", "v0_kmh": v0_kmh, "passage_kmh": passage_kmh,
           "passage_s": round(t_pass, 3),
           "v_at_passage_kmh": round(float(np.interp(t_pass, tr.t, tr.v)) / KMH, 2),
           "epsilon": None, "k_high": k_high, "k_low": k_low,
           "ratio": round(k_high / k_low, 2)}
    row.update(lock_summary(tr))
    surfaces_ok = k_high >= HIGH_K_MIN and k_high / k_low >= RATIO_MIN
    row["surfaces_ok"] = surfaces_ok
    ok = surfaces_ok and not row["wheel_lock"]
    if high_km is not None:
        target = EPSILON_MIN * high_km * GRAVITY
        a = deceleration(tr.t, tr.v)
        after = np.flatnonzero((tr.t >= t_pass) & (a >= target))
        rise = float(tr.t[after[0]] - t_pass) if after.size else None
        row["decel_target_ms2"] = round(target, 3)
        row["decel_rise_s"] = round(rise, 3) if rise is not None else None
        ok = ok and rise is not None and rise <= RISE_LIMIT_S
    row["pass"] = bool(ok)
    return row


def energy_time(v_max_kmh: float) -> float:
    """t of the energy test, s: v_max / 7 with v_max in km/h capped at 160, at least 15 s."""
    return max(min(v_max_kmh, ENERGY_VMAX_CAP_KMH) / 7.0, ENERGY_MIN_S)


def cycles_in_window(trace: Trace, hi_kmh: float, lo_kmh: float) -> list[int]:
    """Pressure cycles per wheel (tools/analysis/kpi.py) while ACTIVE and the speed falls from hi to lo."""
    window = ((trace.mode == 1) & (trace.v <= hi_kmh * KMH) & (trace.v >= lo_kmh * KMH))
    dt = np.diff(trace.t, append=trace.t[-1])
    act_s = float(np.sum(dt[window]))
    rates = pressure_cycle_rate(trace.t, trace.pressure, window)
    return [int(round(r * act_s)) if r is not None else 0 for r in rates]


def energy_row(setup: Setup, surface: str, k_m_low: float) -> dict:
    """Para. 5.1, the part the plant can show: a full application on the low-adhesion surface
    lasting t = max(v_max / 7, 15 s), all directly controlled wheels under ABS control
    (ACTIVE, no lock) throughout. The depletion part (engine off, four stationary
    applications, the fifth at secondary-braking performance) needs a finite energy store,
    which the plant's ideal supply does not have."""
    t_req = energy_time(V_MAX_KMH)
    cutoff = setup.cal.cutoff_speed
    # from at least 50 km/h; fast enough that the ABS is still above its cut-off after t
    v0 = max(50.0, math.ceil((cutoff + 1.15 * k_m_low * GRAVITY * t_req) / KMH / 5.0) * 5.0)
    tr = setup.run(scenario("energy", v0, [surface], mass_kg=setup.mass_kg,
                            preset=setup.preset))
    row = {"test": "energy", "paragraph": "5.1", "surface": surface, "v0_kmh": v0,
           "epsilon": None, "t_required_s": round(t_req, 2)}
    row.update(lock_summary(tr))
    within = tr.t <= t_req
    first_active = np.flatnonzero(tr.mode == 1)
    start = float(tr.t[first_active[0]]) if first_active.size else None
    in_control = bool(first_active.size and tr.t[-1] >= t_req
                      and np.all(tr.mode[within & (tr.t >= start)] == 1))
    row["abs_from_s"] = round(start, 3) if start is not None else None
    row["abs_active_s"] = round(_abs_active(tr), 3)
    # what the return pump would have to carry: dump-valve open time summed over both
    # wheels, and pressure cycles per wheel (tools/analysis/kpi.py), over the application time t
    row["dump_open_wheel_s"] = round(float(np.nansum(tr.duty_dump[within]) * setup.cal.period), 3)
    active = (tr.mode == 1) & within
    rates = pressure_cycle_rate(tr.t, tr.pressure, active)
    act_s = float(np.sum(np.diff(tr.t, append=tr.t[-1])[active]))
    row["pressure_cycles"] = [int(round(r * act_s)) if r is not None else 0 for r in rates]
    row["in_control"] = in_control
    row["pass"] = in_control and not row["wheel_lock"]
    return row


def r13h_report(controller: str = "odafnc", reference: str = "table", ecu: str = "fixed",
                calibration=None, only=None, high: str = "dry", low: str | None = None,
                mass_kg: float | None = None, preset: str = DEFAULT_PRESET) -> dict:
    """The R13-H Annex 6 procedure for one controller on `preset`'s car:
    {"pass", "controller", "preset", "rows": [...]}.

    only: a subset of TESTS (names) to run, None for all; high / low: the surfaces
    (low must give k_M <= 0.3, checked in its row; None: LOW_SURFACE of the preset). Rows
    carry epsilon (or None), wheel_lock, pass and the measured values behind them."""
    runnable = ecu_controllers()
    if controller not in runnable:
        raise ValueError(f"R13-H: --controller must be one of {', '.join(runnable)}, got {controller!r}")
    variants = ecu_variants(controller)
    if variants and ecu not in variants:
        raise ValueError(f"R13-H: --ecu must be one of {', '.join(variants)}, got {ecu!r}")
    names = TESTS if only is None else tuple(only)
    unknown = [n for n in names if n not in TESTS]
    if unknown:
        raise ValueError(f"unknown R13-H test(s) {', '.join(unknown)} (valid: {', '.join(TESTS)})")
    if preset not in PRESETS:
        raise ValueError(f"R13-H: unknown preset {preset!r} (valid: {', '.join(PRESETS)})")
    low = LOW_SURFACE[preset] if low is None else low
    setup = Setup(controller, reference, ecu, calibration, mass_kg, preset)
    setup.has_abs  # loads a plug-in now: a broken one is refused before the k measurement
    period = setup.cal.period
    rows = []
    k_m = {}

    def k_m_of(surface: str) -> float:
        # k_M at z = 0 for the transition checks (k_H, k_L of the surfaces), without ABS
        if surface not in k_m:
            k = measure_k(surface, period, mass_kg, preset=preset)
            k_m[surface] = round(k_vehicle(k["k_f"], k["k_r"], 0.0, k["axles"]), 3)
        return k_m[surface]

    for name in names:
        if name == "adhesion-high":
            rows.append(adhesion_row(setup, high, False, period))
        elif name == "adhesion-low":
            rows.append(adhesion_row(setup, low, True, period))
        elif name.startswith("lock-"):
            _, which, speed = name.split("-")
            rows.append(lock_row(setup, high if which == "high" else low, float(speed), name))
        elif name.startswith("high-to-low"):
            v0, vp = HIGH_TO_LOW[0] if name.endswith("100") else HIGH_TO_LOW[1]
            rows.append(transition_row(setup, high, low, v0, vp, name, k_m_of(high), k_m_of(low)))
        elif name == "low-to-high-50":
            v0, vp = LOW_TO_HIGH
            rows.append(transition_row(setup, low, high, v0, vp, name, k_m_of(high),
                                       k_m_of(low), high_km=k_m_of(high)))
        elif name == "energy":
            rows.append(energy_row(setup, low, k_m_of(low)))
    return {"pass": all(r["pass"] for r in rows), "controller": controller, "preset": preset,
            "reference": reference, "ecu": ecu if variants else None,
            "rows": rows, "not_simulated": NOT_SIMULATED}


#: Annex 6 requirements this half-vehicle plant cannot show (docs/REGULATION.md).
NOT_SIMULATED = [
    "5.3.4/5.3.5 split adhesion (left/right on k_H and k_L) and the braking rate of "
    "Appendix 3: the half vehicle has one wheel per axle, no left and right",
    "5.3.3 course keeping, stability and steerability: no lateral or yaw dynamics",
    "5.1 energy depletion (engine off, four stationary full applications, the fifth at "
    "secondary-braking performance): the supply is ideal (on the paper's car the "
    "low-pressure accumulator too)",
    "5.2 / 5.3 laden and unladen: one mass per run (mass_kg)",
    "4.x failure warning signal and electrical failure behaviour (docs/RELIABILITY.md covers "
    "the ECU's FAILSAFE)",
]


def _fmt(x, digits: int = 3) -> str:
    if x is None:
        return "-"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, float):
        return f"{x:.{digits}f}"
    return str(x)


def markdown(report: dict) -> str:
    """The report as a Markdown table (one row per test) with a pass line."""
    head = ("| test | para. | surface | v0 / passage km/h | k_M | z_AL | epsilon | "
            "epsilon no RR / tyre | longest lock s | wheel lock | pass |")
    lines = [f"**{report['controller']}**, preset {report['preset']}: "
             f"{'PASS' if report['pass'] else 'FAIL'}", "",
             head, "|" + "---|" * 11]
    for r in report["rows"]:
        speed = r.get("v0_kmh")
        if "passage_kmh" in r:
            speed = f"{r['v0_kmh']:g} / {r['passage_kmh']:g}"
        elif r["test"].startswith("adhesion"):
            speed = f"{ZAL_INITIAL_KMH:g}"
        elif speed is not None:
            speed = f"{speed:g}"
        k_m = r.get("k_m", r.get("k_high"))
        variants = "-"
        if r.get("epsilon_tyre") is not None:
            variants = f"{r['epsilon_no_rolling']:.2f} / {r['epsilon_tyre']:.2f}"
        lines.append(
            f"| {r['test']} | {r['paragraph']} | {r['surface']} | {_fmt(speed)} | {_fmt(k_m)} | "
            f"{_fmt(r.get('z_al'))} | {_fmt(r.get('epsilon'), 2)} | {variants} | "
            f"{_fmt(r.get('longest_lock_s'))} | {_fmt(r['wheel_lock'])} | "
            f"{'pass' if r['pass'] else 'FAIL'} |")
    cyc = [f"{r['test']} {' / '.join(str(c) for c in r['zal_pressure_cycles'])}"
           f" ({'full cycling' if r['full_cycling'] else 'not full cycling'})"
           for r in report["rows"] if "zal_pressure_cycles" in r]
    if cyc:
        lines += ["", "Pressure cycles per wheel (front / rear) in the z_AL run, 45 -> 15 km/h: "
                  + "; ".join(cyc) + "."]
    return "\n".join(lines) + "\n"


def render(report: dict, as_json: bool = False) -> str:
    """What `abs-sim r13h` prints: the report as JSON (--json) or as the Markdown table."""
    return json.dumps(report, indent=2) + "\n" if as_json else markdown(report)
