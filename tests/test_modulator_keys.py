"""The modulator's scenario keys (plant/scenario.py VEHICLE_KEYS): orifice diameters, the
caliper's P-V curve, the accumulator's and the master cylinder's pressures. Each physical
claim is checked against the orifice equation integrated here on the P-V curve, written
out again from docs/ASSUMPTIONS.md ("Hydraulics": C_d 0.62, 1,060 kg/m^3, the laminar
0.5 bar), not against plant/modulator.py's functions; the plant runs at standstill with a
1 ms period so that a crossing time is read to well under a percent."""
from __future__ import annotations

import math
import subprocess
import sys
import tomllib
from dataclasses import replace
from pathlib import Path

import pytest

from plant.model import Plant
from plant.params import BAR, CM3, COMPACT, DEFAULT_PARAMS
from plant.realistic import make_plant
from plant.road import Road
from plant.scenario import MODULATOR_KEYS, VEHICLE_KEYS, ScenarioError, parse_scenario
from plant.surfaces import SURFACES
from plant.tyres import ROAD_SURFACES
from plant.vehicle import PlantInputs
from tools.studies import sweep

ROOT = Path(__file__).resolve().parents[1]
PERIOD = 0.001  # s
C_D, RHO, DP_LAM = 0.62, 1060.0, 0.5 * BAR
#: a value inside each new key's range (not the car's own), in the key's unit
NEW_KEYS = {"inlet_orifice_mm": 0.8, "outlet_orifice_mm": 0.4, "caliper_gap_volume_cm3": 0.6,
            "caliper_gap_pressure_bar": 8.0, "caliper_compliance_cm3_per_100bar": 1.4,
            "rear_caliper_ratio": 0.8, "accumulator_pressure_bar": 2.0,
            "supply_pressure_bar": 180.0}


def _k(diameter: float) -> float:
    """C_d A sqrt(2 / rho) of a sharp orifice of this diameter (m)."""
    return C_D * math.pi * diameter**2 / 4.0 * math.sqrt(2.0 / RHO)


def _flow(k: float, dp: float) -> float:
    return k * dp / math.sqrt(abs(dp) + DP_LAM)


def _dvdp(p: float, gap: float, gap_p: float, comp: float) -> float:
    """V'(P) of V(P) = V_gap (1 - exp(-P / P_gap)) + C P."""
    return gap / gap_p * math.exp(-p / gap_p) + comp


def _time(p0: float, p1: float, flow, curve, n: int = 20000) -> float:
    """s from p0 to p1: the integral of V'(P) / |Q(P)| dP (midpoint rule)."""
    h = (p1 - p0) / n
    return sum(abs(h) * _dvdp(p0 + (i + 0.5) * h, *curve) / abs(flow(p0 + (i + 0.5) * h))
               for i in range(n))


def _scenario(**keys):
    data = {"name": "keys", "v0": 20.0, "car": "compact", **keys,
            "segment": [{"surface": "dry"}]}
    return parse_scenario(data, "test")


def _params(**keys):
    return _scenario(**keys).vehicle_params()


def _pressures(params, p0: tuple, build: tuple, dump: tuple, seconds: float, demand=1.0):
    """The front and rear pressures (Pa) at every period end, valves without dead time."""
    params = replace(params, build_valve_delay=0.0, dump_valve_delay=0.0)
    plant = make_plant(Road((ROAD_SURFACES["magic-formula"]["dry"],), (0.0,)), params,
                       period=PERIOD)
    s = replace(plant.initial_state(0.0), pressure=p0)
    out = []
    for _ in range(round(seconds / PERIOD)):
        s, _ = plant.step(s, PlantInputs(build, dump, demand))
        out.append(s.pressure)
    return out


def _crossing(trace, wheel: int, level: float) -> float:
    """s at which the wheel's pressure first crosses `level`, linear between period ends."""
    prev = None
    for k, ps in enumerate(trace):
        p = ps[wheel]
        if prev is not None and (prev - level) * (p - level) <= 0.0:
            return PERIOD * (k + (level - prev) / (p - prev))
        prev = p
    raise AssertionError(f"never crossed {level / BAR} bar")


def _curve(c, wheel=0):
    r = 1.0 if wheel == 0 else c.rear_caliper_ratio
    return c.caliper_gap_volume * r, c.caliper_gap_pressure, c.caliper_compliance * r


def _dump_time(c, p1: float, p2: float) -> float:
    """Through the plant: the front caliper dumped from p1, the seconds to p2."""
    trace = _pressures(c, (p1, c.reservoir_pressure), (0.0, 0.0), (1.0, 0.0), 1.0)
    return _crossing([(p1, 0.0)] + trace, 0, p2) - PERIOD


def test_halving_the_outlet_diameter_quarters_the_dump_flow():
    """100 -> 10 bar: the plant's dump time is the orifice equation's on the P-V curve at both
    diameters (1 %), so halving the diameter takes four times as long."""
    p1, p2 = 100.0 * BAR, 10.0 * BAR
    times = {}
    for d_mm in (0.6, 0.3):
        c = _params(outlet_orifice_mm=d_mm)
        k = _k(d_mm * 1.0e-3)
        theory = _time(p1, p2, lambda p: _flow(k, p - c.reservoir_pressure), _curve(c))
        times[d_mm] = _dump_time(c, p1, p2)
        assert times[d_mm] == pytest.approx(theory, rel=0.01)
    assert times[0.3] / times[0.6] == pytest.approx(4.0, rel=0.01)
    # the car's own diameter gives the car's own dump
    assert _dump_time(_params(outlet_orifice_mm=0.55), p1, p2) == _dump_time(COMPACT, p1, p2)


def test_the_flow_scale_multiplies_the_diameters_flow():
    """outlet_orifice_mm sets the nominal orifice and outlet_flow_scale multiplies its flow:
    half the diameter at scale 2 dumps as the full one at scale 1/2 (both a 1/2 of the
    full orifice's flow)."""
    p1, p2 = 100.0 * BAR, 10.0 * BAR
    small = _dump_time(_params(outlet_orifice_mm=0.3, outlet_flow_scale=2.0), p1, p2)
    scaled = _dump_time(_params(outlet_orifice_mm=0.6, outlet_flow_scale=0.5), p1, p2)
    assert scaled == pytest.approx(small, rel=1e-6)


def test_a_larger_gap_volume_delays_the_first_pressure_rise_as_the_curve_says():
    """Full build from the accumulator's pressure: the times to 10 and 50 bar with 0.25 and
    0.75 cm^3 of gap are the orifice equation's on each curve (1 %); the larger gap delays
    10 bar by more than half again."""
    k = _k(0.5e-3)
    got = {}
    for gap in (0.25, 0.75):
        c = _params(caliper_gap_volume_cm3=gap)
        trace = _pressures(c, (c.reservoir_pressure,) * 2, (1.0, 1.0), (0.0, 0.0), 0.3)
        for level in (10.0 * BAR, 50.0 * BAR):
            theory = _time(c.reservoir_pressure, level,
                           lambda p: _flow(k, c.supply_pressure - p), _curve(c))
            got[gap, level] = _crossing([(c.reservoir_pressure,) * 2] + trace, 0, level) - PERIOD
            assert got[gap, level] == pytest.approx(theory, rel=0.01)
    assert got[0.75, 10.0 * BAR] > 1.5 * got[0.25, 10.0 * BAR]
    assert COMPACT.caliper_gap_volume == pytest.approx(0.25 * CM3)  # the car's is the first


@pytest.mark.parametrize("key, value", [("caliper_compliance_cm3_per_100bar", 2.0),
                                        ("caliper_gap_pressure_bar", 15.0),
                                        ("rear_caliper_ratio", 0.4),
                                        ("inlet_orifice_mm", 0.7)])
def test_the_build_follows_each_curve_key(key, value):
    """The rear caliper's build from 5 to 120 bar with one key set: the orifice equation's on
    the curve the key gives (1 %), and not the car's default (the key does something)."""
    c = _params(**{key: value})
    d_in = value if key == "inlet_orifice_mm" else 0.5
    k = _k(d_in * 1.0e-3)
    trace = _pressures(c, (5.0 * BAR,) * 2, (1.0, 1.0), (0.0, 0.0), 0.3)
    got = _crossing([(5.0 * BAR,) * 2] + trace, 1, 120.0 * BAR) - PERIOD
    theory = _time(5.0 * BAR, 120.0 * BAR, lambda p: _flow(k, c.supply_pressure - p),
                   _curve(c, 1))
    default = _time(5.0 * BAR, 120.0 * BAR, lambda p: _flow(_k(0.5e-3), c.supply_pressure - p),
                    _curve(COMPACT, 1))
    assert got == pytest.approx(theory, rel=0.01)
    assert abs(theory / default - 1.0) > 0.05


@pytest.mark.parametrize("p_acc_bar", [0.5, 4.5])
def test_the_accumulator_pressure_is_where_a_dump_ends(p_acc_bar):
    """A 0.4 s dump from 40 bar: the front's pressure is the orifice equation's at 0.4 s
    (0.05 bar), within 0.1 bar of the accumulator's pressure, never below it."""
    c = _params(accumulator_pressure_bar=p_acc_bar)
    p_acc = p_acc_bar * BAR
    trace = _pressures(c, (40.0 * BAR, p_acc), (0.0, 0.0), (1.0, 0.0), 0.4)
    k, curve = _k(0.55e-3), _curve(c)
    p, dt = 40.0 * BAR, 1.0e-6  # Euler on dP/dt = -Q / V'(P), fine enough at 1 us
    for _ in range(400000):
        p -= dt * _flow(k, p - p_acc) / _dvdp(p, *curve)
    front = [ps[0] for ps in trace]
    assert front[-1] == pytest.approx(p, abs=0.05 * BAR)
    assert abs(front[-1] - p_acc) < 0.1 * BAR and min(front) >= p_acc


def test_the_supply_key_is_the_master_cylinders_full_pressure_on_both_cars():
    """supply_pressure_bar = 100: the compact car's full build stops at 100 bar; on the paper's
    car, eq. (11) in closed form with its orifice gain k_1 = 1500 bar/s / sqrt(150 bar)
    (docs/ASSUMPTIONS.md) unchanged, one 5 ms period of build from P_low."""
    c = _params(supply_pressure_bar=100.0)
    trace = _pressures(c, (c.reservoir_pressure,) * 2, (1.0, 1.0), (0.0, 0.0), 0.3)
    assert trace[-1][0] == pytest.approx(100.0 * BAR, abs=0.05 * BAR)
    assert max(ps[0] for ps in trace) <= 100.0 * BAR + 0.05 * BAR

    sc = parse_scenario({"name": "p", "v0": 20.0, "car": "paper", "supply_pressure_bar": 200.0,
                         "segment": [{"surface": "dry"}]}, "test")
    p = sc.vehicle_params()
    k1 = 1500.0 * BAR / math.sqrt(150.0 * BAR)
    assert p.build_gain == pytest.approx(k1, rel=1e-12)
    plant = Plant(Road((SURFACES["dry"],), (0.0,)), p)
    s = replace(plant.initial_state(0.0), commands=())
    s, _ = plant.step(s, PlantInputs((1.0, 1.0), (0.0, 0.0), 1.0))
    p0, ps, t = DEFAULT_PARAMS.reservoir_pressure, 200.0 * BAR, plant.period
    closed = ps - (math.sqrt(ps - p0) - 0.5 * k1 * t) ** 2
    assert s.pressure[0] == pytest.approx(closed, rel=1e-6)


def test_a_stiff_fast_modulator_settles_at_the_supply_without_chatter():
    """The largest inlet on the stiffest, smallest rear caliper the keys allow (h lambda about
    16 at the 0.5 ms substep): the plant shortens its substep, so a full build stays at or
    below the supply and settles there."""
    c = _params(inlet_orifice_mm=1.0, inlet_flow_scale=3.0, caliper_compliance_cm3_per_100bar=0.3,
                rear_caliper_ratio=0.3)
    trace = _pressures(c, (c.reservoir_pressure,) * 2, (1.0, 1.0), (0.0, 0.0), 0.05)
    rear = [ps[1] for ps in trace[20:]]
    assert all(abs(p - c.supply_pressure) < 0.01 * BAR for p in rear)


def test_each_key_loads_into_its_field_in_si():
    """Every new key on the compact car: its VehicleParams field in SI, from the key's
    engineering unit by hand (the diameters through C_d pi d^2 / 4 sqrt(2 / rho))."""
    c = _params(**NEW_KEYS)
    assert c.inlet_flow_coefficient == pytest.approx(_k(0.8e-3), rel=1e-12)
    assert c.outlet_flow_coefficient == pytest.approx(_k(0.4e-3), rel=1e-12)
    assert c.inlet_flow_scale == 1.0 and c.outlet_flow_scale == 1.0
    assert c.caliper_gap_volume == pytest.approx(0.6e-6)
    assert c.caliper_gap_pressure == pytest.approx(8.0e5)
    assert c.caliper_compliance == pytest.approx(1.4e-6 / 1.0e7)
    assert c.rear_caliper_ratio == 0.8
    assert c.reservoir_pressure == pytest.approx(2.0e5)
    assert c.supply_pressure == pytest.approx(1.8e7)
    assert _params() == replace(COMPACT, mass_kg=COMPACT.mass_kg)  # no key: the car


@pytest.mark.parametrize("key", sorted(NEW_KEYS))
def test_out_of_range_is_refused_naming_the_key(key):
    lo, hi = VEHICLE_KEYS[key][2]
    for bad in (lo - 0.01 * (hi - lo) - 1e-9, hi * 1.01 + 1e-9):
        with pytest.raises(ScenarioError, match=rf"^test: {key}: must be in \["):
            _scenario(**{key: bad})


@pytest.mark.parametrize("key", sorted(NEW_KEYS))
def test_the_paper_car_refuses_the_modulators_keys(key):
    """The paper's car has eq. (11): P_p and P_low it has, the orifices and calipers not."""
    data = {"name": "p", "v0": 20.0, "car": "paper", key: NEW_KEYS[key],
            "segment": [{"surface": "dry"}]}
    if key in ("supply_pressure_bar", "accumulator_pressure_bar"):
        assert key not in MODULATOR_KEYS
        field = VEHICLE_KEYS[key][0]
        assert getattr(parse_scenario(data, "test").vehicle_params(), field) == pytest.approx(
            NEW_KEYS[key] * BAR)
    else:
        with pytest.raises(ScenarioError, match=rf"^test: {key}: the car 'paper' has the "):
            parse_scenario(data, "test")


SWEEP = """
[vehicle]
preset = "realistic"
mass_kg = 1350.0
brake_gain_nm_per_bar = 18.5
wheel_inertia_kgm2 = 1.0
%s
[road]
v0_mps = 20.0
segments = 1
surface = "dry"
segment_duration_s = 1.0
[ecu]
period_ms = 5.0
[faults]
fault = "none"
"""


def test_a_sweep_draws_each_new_key_within_its_range_into_the_scenario():
    """A sweep config drawing every new key uniformly over its whole range: each sample's
    values lie in the range and reach the sample's car, and its scenario file reads back."""
    lines = "\n".join(f"{k} = {{ dist = \"uniform\", low = {VEHICLE_KEYS[k][2][0]}, "
                      f"high = {VEHICLE_KEYS[k][2][1]} }}" for k in NEW_KEYS)
    spec = sweep.parse_config(tomllib.loads(SWEEP % lines), "keys")
    for i in range(5):
        s = sweep.draw_sample(spec, 11, i)
        drawn = dict(s.plant)
        assert set(NEW_KEYS) <= set(drawn)
        sc = s.scenario(11)
        p = sc.vehicle_params()
        for key in NEW_KEYS:
            lo, hi = VEHICLE_KEYS[key][2]
            assert lo <= drawn[key] <= hi
        assert p.outlet_flow_coefficient == pytest.approx(_k(drawn["outlet_orifice_mm"] * 1e-3))
        assert p.caliper_gap_pressure == pytest.approx(drawn["caliper_gap_pressure_bar"] * BAR)
        assert p.reservoir_pressure == pytest.approx(drawn["accumulator_pressure_bar"] * BAR)
        assert parse_scenario(tomllib.loads(s.scenario_toml(11)), "file") == sc


def test_simulate_refuses_an_out_of_range_key_in_one_line(tmp_path):
    """`abs-sim simulate --scenario` with a diameter out of range: exit 2, one line naming it."""
    path = tmp_path / "bad.toml"
    path.write_text('name = "bad"\nv0 = 20.0\npreset = "realistic"\noutlet_orifice_mm = 2.0\n'
                    '[[segment]]\nsurface = "dry"\n')
    proc = subprocess.run([sys.executable, "-m", "tools.cli", "simulate", "--scenario",
                           str(path)], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "outlet_orifice_mm: must be in [0.3, 1], got 2.0" in lines[0], proc.stderr


def test_every_vehicle_key_has_its_range_in_the_assumptions_table():
    """docs/ASSUMPTIONS.md "Scenario vehicle keys": a row per VEHICLE_KEYS key with its range."""
    text = (ROOT / "docs" / "ASSUMPTIONS.md").read_text()
    table = text.split("## Scenario vehicle keys", 1)[1].split("\n\n", 2)[2].split("\n\n", 1)[0]
    rows = {cells[1].strip(): cells[3].strip() for cells in
            (line.split("|") for line in table.splitlines()[2:])}
    for key, (_, _, (lo, hi)) in VEHICLE_KEYS.items():
        assert rows.get(key) == f"{lo:g}..{hi:g}", key
