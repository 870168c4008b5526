"""Braking scenarios: initial speed, the plant's vehicle and the road, from TOML.

A scenario is a built-in name (a file in plant/scenarios/) or a path to a .toml file.
The vehicle keys set the plant only; the ECU keeps its own nominal calibration.
The road is either a time schedule (`[[segment]]`: every wheel changes surface at
the same instant, the paper's road) or laid out in space (`[[patch]]`: from a
distance in metres from the brake point, each wheel reading the patch under its
own contact point, plant/road.py); a file has one or the other.
"""
from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any, Callable

from plant.params import BAR, CARS, CM3, GRAVITY, VehicleParams, orifice_coefficient
from plant.sensors import DEFAULT_SENSORS, SensorParams
from plant.road import SIDES, Road, SpatialRoad
from plant.surfaces import DEFAULT_LOCKED_RATIO, Surface
from plant.tyres import ROAD_SURFACES, custom_magic_surface


@dataclass(frozen=True)
class Preset:
    """What a scenario gets unless it says otherwise: its car and the driver's pedal rise."""

    name: str
    car: str  # plant/params.py CARS
    pedal_rise_ms: float  # the driver's rise to full demand (docs/ASSUMPTIONS.md, "Driver")
    description: str


#: The presets (`--preset`, or a scenario's `preset` key).
PRESETS: dict[str, Preset] = {p.name: p for p in (
    Preset("paper", "paper", 0.0, "the paper's car, Dugoff tyre and eq. (11) hydraulics, a "
           "150 bar step at t = 0 (abs-sim reproduce)"),
    Preset("realistic", "compact", 200.0, "a compact car on the Magic Formula tyre with a "
           "production modulator, the driver's pedal rising over 200 ms"),
)}
#: The preset of a scenario that names none: the realistic car, on which the bench tells
#: controllers apart (docs/REPRODUCTION.md, "On the realistic car"); the paper's plant is
#: `--preset paper`, which abs-sim reproduce uses.
DEFAULT_PRESET = "realistic"

def _orifice_mm(diameter_mm: float) -> float:
    """C_d A sqrt(2 / rho) (m^3/(s Pa^0.5)) of a valve orifice of this diameter in mm."""
    return orifice_coefficient(diameter_mm * 1.0e-3)


#: Optional vehicle keys: (VehicleParams field, from the key's unit to SI: a factor or a
#: function, range in the key's unit).  Ranges: docs/ASSUMPTIONS.md ("Scenario vehicle keys").
VEHICLE_KEYS: dict[str, tuple[str, float | Callable[[float], float], tuple[float, float]]] = {
    "brake_gain_nm_per_bar": ("brake_gain", 1.0 / BAR, (1.0, 50.0)),
    "wheel_inertia_kgm2": ("wheel_inertia", 1.0, (0.1, 20.0)),
    "wheel_radius_m": ("wheel_radius", 1.0, (0.15, 0.6)),
    "build_valve_delay_ms": ("build_valve_delay", 1.0e-3, (0.0, 10.0)),
    "dump_valve_delay_ms": ("dump_valve_delay", 1.0e-3, (0.0, 10.0)),
    "grade_percent": ("grade", 1.0e-2, (-15.0, 15.0)),
    "rear_brake_ratio": ("rear_brake_ratio", 1.0, (0.2, 1.5)),
    # the master cylinder at full demand and the pressure a dump goes to: P_p and P_low of
    # eq. (11) on the paper's car, the inlet's and the outlet's far side on the modulator's
    "supply_pressure_bar": ("supply_pressure", BAR, (50.0, 250.0)),
    # up to the pads' release point, 5 kgf/cm^2 (the paper car's own P_low)
    "accumulator_pressure_bar": ("reservoir_pressure", BAR, (0.0, 4.903325)),
    # the modulator's (a car with hydraulics = "modulator": plant/modulator.py); an orifice's
    # diameter sets its valve's flow coefficient, the flow scale multiplies that
    "inlet_flow_scale": ("inlet_flow_scale", 1.0, (0.3, 3.0)),
    "outlet_flow_scale": ("outlet_flow_scale", 1.0, (0.3, 3.0)),
    "accumulator_volume_cm3": ("accumulator_volume", CM3, (0.1, 20.0)),
    "pump_flow_cm3_s": ("pump_flow", CM3, (0.0, 50.0)),
    "relaxation_length_m": ("relaxation_length", 1.0, (0.0, 1.0)),
    "inlet_orifice_mm": ("inlet_flow_coefficient", _orifice_mm, (0.3, 1.0)),
    "outlet_orifice_mm": ("outlet_flow_coefficient", _orifice_mm, (0.3, 1.0)),
    "caliper_gap_volume_cm3": ("caliper_gap_volume", CM3, (0.0, 1.0)),
    "caliper_gap_pressure_bar": ("caliper_gap_pressure", BAR, (1.0, 20.0)),
    "caliper_compliance_cm3_per_100bar": ("caliper_compliance", CM3 / (100.0 * BAR), (0.3, 3.0)),
    "rear_caliper_ratio": ("rear_caliper_ratio", 1.0, (0.3, 1.0)),
}
#: The vehicle keys only a car with the modulator has.
MODULATOR_KEYS = ("inlet_flow_scale", "outlet_flow_scale", "accumulator_volume_cm3",
                  "pump_flow_cm3_s", "relaxation_length_m", "inlet_orifice_mm",
                  "outlet_orifice_mm", "caliper_gap_volume_cm3", "caliper_gap_pressure_bar",
                  "caliper_compliance_cm3_per_100bar", "rear_caliper_ratio")
#: Keys of the optional [sensors] table: (SensorParams field, scale from the key's unit to SI,
#: range in the key's unit, whole number?).  docs/ASSUMPTIONS.md ("Sensors").
SENSOR_KEYS: dict[str, tuple[str, float, tuple[float, float], bool]] = {
    "teeth": ("teeth", 1, (4, 200), True),
    "edges_per_tooth": ("edges_per_tooth", 1, (1, 2), True),
    "timer_tick_us": ("timer_tick", 1.0e-6, (0.01, 100.0), False),
    "edge_jitter_us": ("edge_jitter", 1.0e-6, (0.0, 1000.0), False),
    "dropout_speed_mps": ("dropout_speed", 1.0, (0.05, 10.0), False),
    "wheel_noise_rad_s": ("wheel_noise", 1.0, (0.0, 50.0), False),
    "accel_noise_mps2": ("accel_noise", 1.0, (0.0, 5.0), False),
    "accel_bias_mps2": ("accel_bias", 1.0, (-2.0, 2.0), False),
    "pitch_deg_per_g": ("pitch_gradient", math.radians(1.0) / GRAVITY, (0.0, 10.0), False),
    "pitch_time_constant_s": ("pitch_time_constant", 1.0, (0.0, 2.0), False),
    "seed": ("seed", 1, (0, 2**31 - 1), True),
}
_TOP_KEYS = ("name", "v0", "preset", "car", "mass_kg", "cruise_s", "pedal_rise_ms", *VEHICLE_KEYS, "sensors",
             "segment", "patch")
_SURFACE_KEYS = ("surface", "mu0", "png", "locked_ratio", "optimal_slip")
_SEGMENT_KEYS = (*_SURFACE_KEYS, "duration")
_PATCH_KEYS = ("from_m", "side", *_SURFACE_KEYS)
_PATCH_FROM_MAX = 10000.0  # m
_V0_MAX = 70.0  # m/s
_MASS_RANGE = (300.0, 5000.0)  # kg
_MU0_MAX = 2.0
CRUISE_RANGE = (0.0, 60.0)  # s, of the `cruise_s` key
PEDAL_RISE_RANGE = (0.0, 1000.0)  # ms, of the `pedal_rise_ms` key


class ScenarioError(ValueError):
    """An invalid scenario; the message names the source and the offending key."""


@dataclass(frozen=True)
class Segment:
    """One stretch of road; duration is None only for the last one (until the stop)."""

    surface: Surface
    duration: float | None


@dataclass(frozen=True)
class Patch:
    """One stretch of road in space: its surface from `from_m` metres after the brake point
    until the next patch's start, on `side` ("both" for the half car)."""

    from_m: float
    surface: Surface
    side: str = "both"


@dataclass(frozen=True)
class Scenario:
    """A braking run: name, initial speed v0 (m/s), mass (kg), road segments, vehicle overrides.

    vehicle: (VehicleParams field, SI value) pairs set by the optional vehicle keys.
    """

    name: str
    v0: float
    mass_kg: float
    segments: tuple[Segment, ...]
    vehicle: tuple[tuple[str, float], ...] = ()
    sensors: tuple[tuple[str, float], ...] = ()  # (SensorParams field, SI value): [sensors]
    # s driven at v0 with the brake released before the driver brakes at t = 0 (the run's
    # trace starts at t = -cruise): the wheels roll free and the accelerometer reads the grade
    cruise: float = 0.0
    patches: tuple[Patch, ...] = ()  # a road in space ([[patch]]); then no segments
    # s the driver's demand takes to rise from 0 to full at the brake application (0: a step,
    # the paper's master cylinder; pedal_rise_ms)
    pedal_rise: float = 0.0
    car: str = "paper"  # plant/params.py CARS: the vehicle the keys above modify
    preset: str = "paper"  # PRESETS: where the car and the pedal rise came from

    def sensor_params(self) -> SensorParams:
        """The sensors of this run: the defaults with this scenario's [sensors] keys."""
        return replace(DEFAULT_SENSORS, **dict(self.sensors))

    def vehicle_params(self) -> VehicleParams:
        """The plant's parameters: the scenario's car with its mass and vehicle keys."""
        car = CARS[self.car]
        changes = dict(self.vehicle)
        if "supply_pressure" in changes and "max_build_gradient" not in changes:
            # the same valves at another master-cylinder pressure: eq. (11)'s orifice gain
            # k_1 stays the car's, so the build from 0 bar goes with sqrt(P_p)
            changes["max_build_gradient"] = car.build_gain * math.sqrt(changes["supply_pressure"])
        return replace(car.with_mass(self.mass_kg), **changes)

    def road(self) -> Road | SpatialRoad:
        """The road of this scenario: its time schedule, or its patches laid out in space."""
        if self.patches:
            return SpatialRoad(tuple(p.surface for p in self.patches),
                               tuple(p.from_m for p in self.patches))
        durations = [s.duration for s in self.segments if s.duration is not None]
        return Road.from_durations([s.surface for s in self.segments], durations)

    def segment_starts(self) -> tuple[float, ...]:
        """Start time (s) of each segment of a time schedule; the first is 0 (a road in space
        has its changes when the wheels get there: the plant node records them)."""
        road = self.road()
        return road.starts if not road.spatial else (0.0,)

    @property
    def surfaces(self) -> tuple[Surface, ...]:
        """The surfaces of the road, in order (segments or patches)."""
        return tuple(x.surface for x in (self.patches or self.segments))


def _fail(source: str, key: str, problem: str) -> ScenarioError:
    return ScenarioError(f"{source}: {key}: {problem}")


def _number(value: Any, key: str, source: str) -> float:
    """A finite int or float (not bool), as float."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise _fail(source, key, f"must be a number, got {value!r}")
    if not math.isfinite(value):
        raise _fail(source, key, f"must be finite, got {value!r}")
    return float(value)


def _positive(value: Any, key: str, source: str, upper: float | None = None) -> float:
    """A number in (0, upper] (or > 0 without upper)."""
    x = _number(value, key, source)
    if x <= 0:
        raise _fail(source, key, f"must be > 0, got {x!r}")
    if upper is not None and x > upper:
        raise _fail(source, key, f"must be <= {upper}, got {x!r}")
    return x


def _check_keys(table: dict, allowed: tuple[str, ...], where: str, source: str) -> None:
    for key in table:
        if key not in allowed:
            raise _fail(source, f"{where}{key}", f"unknown key (allowed: {', '.join(allowed)})")


def _optimal_slip(value: Any, key: str, source: str) -> float:
    x = _number(value, key, source)
    if not 0.0 < x < 1.0:
        raise _fail(source, key, f"must be in (0, 1), got {x!r}")
    return x


def _segment(table: Any, i: int, last: bool, source: str, tyre: str) -> Segment:
    where = f"segment[{i}]"
    if not isinstance(table, dict):
        raise _fail(source, where, f"must be a table ([[segment]]), got {table!r}")
    _check_keys(table, _SEGMENT_KEYS, f"{where}.", source)
    surface = _surface(table, where, f"segment{i}", source, tyre)
    if last:
        if "duration" in table:
            raise _fail(source, f"{where}.duration",
                        "the last segment lasts until the stop; remove its duration")
        return Segment(surface, None)
    if "duration" not in table:
        raise _fail(source, f"{where}.duration", "missing (only the last segment may omit it)")
    return Segment(surface, _positive(table["duration"], f"{where}.duration", source))


def _patch(table: Any, i: int, source: str, tyre: str) -> Patch:
    """One [[patch]] table: from_m, side, and a surface as a segment's."""
    where = f"patch[{i}]"
    if not isinstance(table, dict):
        raise _fail(source, where, f"must be a table ([[patch]]), got {table!r}")
    _check_keys(table, _PATCH_KEYS, f"{where}.", source)
    if "from_m" not in table:
        raise _fail(source, f"{where}.from_m", "missing (metres from the brake point)")
    start = _number(table["from_m"], f"{where}.from_m", source)
    if not 0.0 <= start <= _PATCH_FROM_MAX:
        raise _fail(source, f"{where}.from_m", f"must be in [0, {_PATCH_FROM_MAX:g}], got {start!r}")
    side = table.get("side", "both")
    if side not in SIDES:
        raise _fail(source, f"{where}.side", f"must be one of {', '.join(SIDES)}, got {side!r}")
    if side != "both":
        raise _fail(source, f"{where}.side", f"{side!r}: this half car has one wheel per axle and "
                    "no sides; a road whose sides differ needs the full car")
    return Patch(start, _surface(table, where, f"patch{i}", source, tyre), side)


def _surface(table: dict, where: str, custom_name: str, source: str, tyre: str) -> Surface:
    """The surface of a segment or patch table on the car's tyre: a named one, or the custom
    keys (mu0 and png for the paper's tyre, mu0 alone for the Magic Formula)."""
    surfaces = ROAD_SURFACES[tyre]
    if tyre != "paper":
        for key in ("png", "locked_ratio"):
            if key in table:
                raise _fail(source, f"{where}.{key}", f"a key of the paper's tyre; this car's is "
                            f"the {tyre} (give mu0 alone, or preset = \"paper\")")
        if "mu0" in table and "surface" not in table:
            mu0 = _positive(table["mu0"], f"{where}.mu0", source, upper=_MU0_MAX)
            surface = custom_magic_surface(custom_name, mu0)
            if "optimal_slip" in table:
                slip = _optimal_slip(table["optimal_slip"], f"{where}.optimal_slip", source)
                surface = replace(surface, optimal_slip=slip)
            return surface
    custom = [k for k in ("mu0", "png") if k in table]
    if "surface" in table:
        if "locked_ratio" in table:
            raise _fail(source, f"{where}.locked_ratio",
                        "only for a custom surface (mu0/png); named surfaces carry their own")
        if custom:
            raise _fail(source, f"{where}.{custom[0]}", "give either surface or mu0/png, not both")
        name = table["surface"]
        if not isinstance(name, str) or name not in surfaces:
            raise _fail(source, f"{where}.surface",
                        f"unknown surface {name!r} (valid: {', '.join(surfaces)})")
        surface = surfaces[name]
        if "optimal_slip" in table:
            slip = _optimal_slip(table["optimal_slip"], f"{where}.optimal_slip", source)
            surface = replace(surface, optimal_slip=slip)
    elif custom:
        for k in ("mu0", "png"):
            if k not in table:
                raise _fail(source, f"{where}.{k}", "missing (mu0 and png go together)")
        mu0 = _positive(table["mu0"], f"{where}.mu0", source, upper=_MU0_MAX)
        png = _positive(table["png"], f"{where}.png", source)
        ratio = DEFAULT_LOCKED_RATIO
        if "locked_ratio" in table:
            ratio = _number(table["locked_ratio"], f"{where}.locked_ratio", source)
            if not 0.0 <= ratio < 1.0:
                raise _fail(source, f"{where}.locked_ratio",
                            f"must be in [0, 1) (1 leaves the curve without a peak), got {ratio!r}")
        slip = table.get("optimal_slip")
        if slip is not None:
            slip = _optimal_slip(slip, f"{where}.optimal_slip", source)
        surface = Surface(custom_name, mu0, png, slip, ratio)
    else:
        raise _fail(source, f"{where}.surface", "missing (give a surface name or mu0 and png)")
    return surface


def parse_scenario(data: dict, source: str, preset: str | None = None) -> Scenario:
    """Validate a parsed TOML table into a Scenario; errors name `source` and the key.

    `preset` (PRESETS) overrides the file's `preset` key; without either, DEFAULT_PRESET."""
    _check_keys(data, _TOP_KEYS, "", source)
    for key in ("name", "v0"):
        if key not in data:
            raise _fail(source, key, "missing (required)")
    if "segment" in data and "patch" in data:
        raise _fail(source, "patch", "give the road either as [[segment]] tables (in time) or "
                    "as [[patch]] tables (in space), not both")
    if "segment" not in data and "patch" not in data:
        raise _fail(source, "segment", "missing (required, or [[patch]] tables: the road in space)")

    name = data["name"]
    if not isinstance(name, str) or not name:
        raise _fail(source, "name", f"must be a non-empty string, got {name!r}")
    v0 = _positive(data["v0"], "v0", source, upper=_V0_MAX)
    cruise = _number(data.get("cruise_s", 0.0), "cruise_s", source)
    lo, hi = CRUISE_RANGE
    if not lo <= cruise <= hi:
        raise _fail(source, "cruise_s", f"must be in [{lo:g}, {hi:g}], got {cruise!r}")
    if preset is None:
        preset = data.get("preset", DEFAULT_PRESET)
        if not isinstance(preset, str) or preset not in PRESETS:
            raise _fail(source, "preset", f"unknown preset {preset!r} (valid: {', '.join(PRESETS)})")
    elif preset not in PRESETS:
        raise ScenarioError(f"--preset: unknown preset {preset!r} (valid: {', '.join(PRESETS)})")
    chosen = PRESETS[preset]
    pedal = _number(data.get("pedal_rise_ms", chosen.pedal_rise_ms), "pedal_rise_ms", source)
    lo, hi = PEDAL_RISE_RANGE
    if not lo <= pedal <= hi:
        raise _fail(source, "pedal_rise_ms", f"must be in [{lo:g}, {hi:g}], got {pedal!r}")
    car = data.get("car", chosen.car)
    if not isinstance(car, str) or car not in CARS:
        raise _fail(source, "car", f"unknown car {car!r} (valid: {', '.join(CARS)})")
    tyre = CARS[car].tyre
    if CARS[car].hydraulics != "modulator":
        for key in MODULATOR_KEYS:
            if key in data:
                raise _fail(source, key, f"the car {car!r} has the paper's eq. (11) hydraulics "
                            "and no modulator to set (car = \"compact\" has one)")
    mass = _number(data.get("mass_kg", CARS[car].mass_kg), "mass_kg", source)
    lo, hi = _MASS_RANGE
    if not lo <= mass <= hi:
        raise _fail(source, "mass_kg", f"must be in [{lo:g}, {hi:g}], got {mass!r}")

    vehicle = []
    for key, (field, scale, (lo, hi)) in VEHICLE_KEYS.items():
        if key in data:
            x = _number(data[key], key, source)
            if not lo <= x <= hi:
                raise _fail(source, key, f"must be in [{lo:g}, {hi:g}], got {x!r}")
            vehicle.append((field, scale(x) if callable(scale) else x * scale))

    sensors = []
    table = data.get("sensors", {})
    if not isinstance(table, dict):
        raise _fail(source, "sensors", f"must be a table ([sensors]), got {table!r}")
    _check_keys(table, tuple(SENSOR_KEYS), "sensors.", source)
    for key, (field, scale, (lo, hi), whole) in SENSOR_KEYS.items():
        if key in table:
            x = _number(table[key], f"sensors.{key}", source)
            if whole and x != int(x):
                raise _fail(source, f"sensors.{key}", f"must be a whole number, got {x!r}")
            if not lo <= x <= hi:
                raise _fail(source, f"sensors.{key}", f"must be in [{lo:g}, {hi:g}], got {x!r}")
            sensors.append((field, int(x) if whole else x * scale))

    if "patch" in data:
        tables = data["patch"]
        if not isinstance(tables, list) or not tables:
            raise _fail(source, "patch", "must be a non-empty list of [[patch]] tables")
        patches = tuple(_patch(t, i, source, tyre) for i, t in enumerate(tables))
        if patches[0].from_m != 0.0:
            raise _fail(source, "patch[0].from_m", f"must be 0 (the road at the brake point), "
                        f"got {patches[0].from_m!r}")
        for i in range(1, len(patches)):
            if patches[i].from_m <= patches[i - 1].from_m:
                raise _fail(source, f"patch[{i}].from_m", "must be greater than the patch "
                            f"before's ({patches[i - 1].from_m:g} m), got {patches[i].from_m!r}")
        return Scenario(name, v0, mass, (), tuple(vehicle), tuple(sensors), cruise, patches,
                        pedal / 1000.0, car, preset)
    tables = data["segment"]
    if not isinstance(tables, list) or not tables:
        raise _fail(source, "segment", "must be a non-empty list of [[segment]] tables")
    n = len(tables)
    segments = tuple(_segment(t, i, i == n - 1, source, tyre) for i, t in enumerate(tables))
    return Scenario(name, v0, mass, segments, tuple(vehicle), tuple(sensors), cruise,
                    pedal_rise=pedal / 1000.0, car=car, preset=preset)


def _builtin_dir():
    return resources.files("plant") / "scenarios"


BUILTIN_NAMES: tuple[str, ...] = tuple(sorted(
    f.name.removesuffix(".toml") for f in _builtin_dir().iterdir() if f.name.endswith(".toml")
))


def read_toml_file(path: str, error: type[Exception], kind: str) -> bytes:
    """The bytes of the TOML file a user named; `error` with one line (naming the path and
    the `kind` of file, e.g. "scenario") when it is missing or cannot be read."""
    try:
        return Path(path).read_bytes()
    except FileNotFoundError:
        raise error(f"{path}: no such {kind} file") from None
    except OSError as e:
        raise error(f"{path}: cannot read: {e.strerror or e}") from None


def parse_toml(text: bytes, source: str, error: type[Exception], what: str) -> dict:
    """TOML bytes as a dict; `error` with one line naming `source` for text that is not
    UTF-8, bad syntax, or nesting too deep to be `what` (e.g. "a scenario")."""
    try:
        return tomllib.loads(text.decode("utf-8"))
    except UnicodeDecodeError as e:
        raise error(f"{source}: not UTF-8 text: {e}") from None
    except tomllib.TOMLDecodeError as e:
        raise error(f"{source}: TOML syntax error: {e}") from None
    except RecursionError:  # tomllib parses nested arrays and tables recursively
        raise error(f"{source}: nested too deeply to be {what}") from None


def load_scenario(spec: str, preset: str | None = None) -> Scenario:
    """Load a built-in scenario by name (e.g. "paper") or a .toml file by path; `preset`
    (PRESETS) overrides the file's."""
    is_path = spec.endswith(".toml") or "/" in spec or "\\" in spec
    if is_path:
        source = spec
        text = read_toml_file(spec, ScenarioError, "scenario")
    else:
        if spec not in BUILTIN_NAMES:
            raise ScenarioError(
                f"{spec!r}: unknown built-in scenario (built-ins: {', '.join(BUILTIN_NAMES)};"
                " or give a path to a .toml file)")
        source = f"builtin:{spec}"
        text = (_builtin_dir() / f"{spec}.toml").read_bytes()
    return parse_scenario(parse_toml(text, source, ScenarioError, "a scenario"), source, preset)
