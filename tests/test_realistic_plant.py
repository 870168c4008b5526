"""The realistic plant (plant/realistic.py, plant/modulator.py): checked against what does not
come from its own code: Burckhardt's published curves, the caliper's P-V curve in its integral
form (volume conservation), first-order relaxation (the lock pressure, bisected as a test
engineer finds it: tests/test_cars.py); and the bench discriminates (plain braking at least
1.25 x the bound)."""
from __future__ import annotations

import math
from dataclasses import replace

import pytest

from ecu.calibration import COMPACT_CALIBRATION
from plant.modulator import caliper_volume
from plant.params import BAR, CM3, COMPACT, GRAVITY
from plant.realistic import RealisticPlant, make_plant
from plant.road import Road
from plant.scenario import DEFAULT_PRESET, ScenarioError, load_scenario, parse_scenario
from plant.surfaces import SURFACES
from plant.tyres import ROAD_SURFACES
from plant.vehicle import PlantInputs, released
from tools.harness.closedloop import RunConfig, run

MF = ROAD_SURFACES["magic-formula"]
#: Burckhardt's sets (shared/REFERENCES.md): c1, c2, c3 of mu(s) = c1 (1 - exp(-c2 s)) - c3 s
BURCKHARDT = {"dry": (1.2801, 23.99, 0.52), "wet": (0.857, 33.822, 0.347),
              "snow": (0.1946, 94.129, 0.0646), "ice": (0.05, 306.39, 0.0)}


def _burckhardt(name: str, s: float) -> float:
    c1, c2, c3 = BURCKHARDT[name]
    return c1 * (1.0 - math.exp(-c2 * s)) - c3 * s


#: valves without dead time: the de-energised inlet would otherwise feed the first 3.5 ms
NO_DELAY = {"build_valve_delay": 0.0, "dump_valve_delay": 0.0}


def _plant(surface: str = "dry", **changes) -> RealisticPlant:
    return make_plant(Road((MF[surface],), (0.0,)), replace(COMPACT, **changes))


@pytest.mark.parametrize("name", ["dry", "wet", "snow"])
@pytest.mark.parametrize("speed", [5.0, 20.0, 40.0])
def test_the_tyre_on_the_road_has_burckhardts_peak_and_locked_friction(name, speed):
    """Peak F/N, its slip and locked/peak per surface at 5-40 m/s: Burckhardt's within 5 %
    of the peak (the optimum's slip within 0.03: the curves are flat there)."""
    surf = MF[name]
    grid = [i / 2000.0 for i in range(1, 2001)]
    ours = [surf.force_ratio(s, speed) for s in grid]
    theirs = [_burckhardt(name, s) for s in grid]
    peak, ref_peak = max(ours), max(theirs)
    assert peak == pytest.approx(ref_peak, rel=0.05)
    assert abs(grid[ours.index(peak)] - grid[theirs.index(ref_peak)]) < 0.03
    assert ours[-1] / peak == pytest.approx(theirs[-1] / ref_peak, abs=0.05)
    assert 0.6 <= ours[-1] / peak <= 0.75  # locking costs about a third of the grip


def test_a_held_slip_decelerates_the_car_as_the_curves_say():
    """The ideal run at the dry optimum decelerates at mu g with mu the peak of the curve at the
    axles' loads, within 3 % of Burckhardt's 1.17 (load dependence lowers it a little)."""
    plant = _plant()
    s = plant.initial_state(30.0)
    slip = MF["dry"].optimal_slip
    s1, out = plant.step(s, PlantInputs((0.0, 0.0), (0.0, 0.0), 1.0, prescribed_slip=(slip,) * 2))
    for _ in range(100):
        s1, out = plant.step(s1, PlantInputs((0.0, 0.0), (0.0, 0.0), 1.0,
                                             prescribed_slip=(slip,) * 2))
    mu = -out.accel / GRAVITY
    assert mu == pytest.approx(max(_burckhardt("dry", i / 1000) for i in range(1, 1000)), rel=0.03)
    assert sum(out.normal_force) == pytest.approx(0.5 * COMPACT.mass_kg * GRAVITY)
    assert out.normal_force[0] > 0.6 * sum(out.normal_force)  # weight moves to the front


def _dump(plant: RealisticPlant, p0: float, periods: int):
    """Both wheels from p0 on the dump valve for `periods` at standstill: the final state."""
    s = replace(plant.initial_state(0.0), pressure=(p0, p0))
    for _ in range(periods):
        s, _ = plant.step(s, PlantInputs((0.0, 0.0), (1.0, 1.0), 1.0))
    return s


def test_a_dump_moves_the_calipers_fluid_into_the_accumulator():
    """Volume is conserved: what the calipers lose along their P-V curves (integral form) is
    what the accumulator holds, with the pump off."""
    plant = _plant(pump_flow=0.0, accumulator_volume=20.0 * CM3, **NO_DELAY)
    p0 = 100.0 * BAR
    s = _dump(plant, p0, 6)  # 30 ms: part of the way down
    c = COMPACT
    lost = sum(caliper_volume(p0, c.caliper_gap_volume * r, c.caliper_gap_pressure,
                              c.caliper_compliance * r)
               - caliper_volume(p, c.caliper_gap_volume * r, c.caliper_gap_pressure,
                                c.caliper_compliance * r)
               for p, r in zip(s.pressure, (1.0, c.rear_caliper_ratio)))
    assert lost > 0.5 * CM3
    assert s.accumulator == pytest.approx(lost, rel=1e-3)


def test_a_full_accumulator_stops_the_dump_where_the_volume_says():
    """0.4 cm^3 of room and no pump: the front caliper (alone) stops at the pressure whose
    P-V volume is 0.4 cm^3 below its start, found by bisection on the curve."""
    plant = _plant(pump_flow=0.0, accumulator_volume=0.4 * CM3, **NO_DELAY)
    c = COMPACT
    p0 = 100.0 * BAR
    s = replace(plant.initial_state(0.0), pressure=(p0, c.reservoir_pressure))
    for _ in range(60):
        s, _ = plant.step(s, PlantInputs((0.0, 0.0), (1.0, 0.0), 1.0))
    curve = (c.caliper_gap_volume, c.caliper_gap_pressure, c.caliper_compliance)
    target = caliper_volume(p0, *curve) - 0.4 * CM3
    lo, hi = 0.0, p0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if caliper_volume(mid, *curve) < target else (lo, mid)
    assert s.accumulator == pytest.approx(0.4 * CM3)
    assert s.pressure[0] == pytest.approx(lo, rel=0.02)  # held there: the dump has stopped
    assert s.pressure[0] > 30.0 * BAR


def test_the_pump_empties_the_accumulator_at_its_flow():
    plant = _plant(pump_flow=2.0 * CM3)
    s = replace(plant.initial_state(0.0), accumulator=1.0 * CM3)
    for _ in range(40):  # 0.2 s, valves released: nothing dumps
        s, _ = plant.step(s, released(2, 0.0))
    assert s.accumulator == pytest.approx(1.0 * CM3 - 0.2 * 2.0 * CM3, rel=1e-6)


def test_the_caliper_follows_the_master_cylinder_down_through_the_check_valve():
    """Inlet closed (hold) and the driver easing off: the caliper's pressure may not stay above
    the master cylinder's."""
    plant = _plant()
    s = replace(plant.initial_state(0.0), pressure=(100.0 * BAR, 100.0 * BAR))
    for _ in range(40):
        s, _ = plant.step(s, PlantInputs((0.0, 0.0), (0.0, 0.0), 0.2))
    supply = COMPACT.reservoir_pressure + 0.2 * (COMPACT.supply_pressure
                                                 - COMPACT.reservoir_pressure)
    assert all(p < supply + 1.0 * BAR for p in s.pressure)


def _build_time(**changes) -> float:
    """s for the front caliper from the reservoir to 100 bar on full build at standstill."""
    plant = _plant(**changes)
    s = plant.initial_state(0.0)
    for k in range(200):
        s, out = plant.step(s, released(2))
        if out.pressure[0] >= 100.0 * BAR:
            return (k + 1) * plant.period
    raise AssertionError("never reached 100 bar")


def test_the_build_rate_follows_the_orifice_flow():
    """The unit's inlet flow 30 % down makes the build about 30 % slower (1/0.7), within a
    period's rounding."""
    nominal, slow = _build_time(), _build_time(inlet_flow_scale=0.7)
    assert slow / nominal == pytest.approx(1.0 / 0.7, abs=0.12)
    assert 0.03 <= nominal <= 0.12  # 5 -> 100 bar in tens of ms (docs/ASSUMPTIONS.md)


@pytest.mark.parametrize("speed", [10.0, 20.0, 40.0])
def test_the_tyre_force_relaxes_over_its_length(speed):
    """A wheel jumped to 5 % slip (held there by a huge inertia): one period later the slip the
    force sees is 1 - exp(-v T / sigma) of it (first-order relaxation, sigma / v = 5-20 ms)."""
    plant = _plant(wheel_inertia=1.0e5)
    s = plant.initial_state(speed)
    w = speed * 0.95 / COMPACT.wheel_radius
    s = replace(s, omega=(w, w))
    s, out = plant.step(s, PlantInputs((0.0, 0.0), (0.0, 0.0), 0.0))
    expected = 1.0 - math.exp(-speed * plant.period / COMPACT.relaxation_length)
    assert s.tyre_slip[0] / out.slip[0] == pytest.approx(expected, abs=0.01)


def test_the_ecus_lumped_gains_are_fitted_to_the_units_front_caliper():
    """COMPACT_CALIBRATION's eq. (11) gains reproduce the plant's front build (5 -> 100 bar)
    and dump (100 -> 10 bar) times at the car's nominal flows, within 2 %."""
    c = COMPACT
    curve = (c.caliper_gap_volume, c.caliper_gap_pressure, c.caliper_compliance)

    def time_between(p0, p1, build):
        from plant.modulator import caliper_stiffness, orifice_flow
        p, t, dt = p0, 0.0, 1e-6
        while (p < p1) if build else (p > p1):
            q = (orifice_flow(c.inlet_flow_coefficient, c.supply_pressure - p) if build
                 else -orifice_flow(c.outlet_flow_coefficient, p - c.reservoir_pressure))
            p += dt * q * caliper_stiffness(p, *curve)
            t += dt
        return t

    tb = time_between(c.reservoir_pressure, 100.0 * BAR, True)
    td = time_between(100.0 * BAR, 10.0 * BAR, False)
    ps, pr = c.supply_pressure, c.reservoir_pressure
    kb = 2.0 * (math.sqrt(ps - pr) - math.sqrt(ps - 100.0 * BAR)) / tb
    kd = 2.0 * (math.sqrt(100.0 * BAR - pr) - math.sqrt(10.0 * BAR - pr)) / td
    assert COMPACT_CALIBRATION.build_gain == pytest.approx(kb, rel=0.02)
    assert COMPACT_CALIBRATION.dump_gain == pytest.approx(kd, rel=0.02)
    assert COMPACT_CALIBRATION.brake_gain != c.brake_gain  # the ECU does not know the car


@pytest.mark.parametrize("surface", ["dry", "wet"])
def test_plain_braking_is_at_least_a_quarter_longer_than_the_bound(tmp_path, surface):
    """The bench discriminates: locking the wheels on dry and wet costs at least 25 % of the
    stop against the actuator bound (the paper's plant: 7 %)."""
    path = tmp_path / "s.toml"
    path.write_text(f'name = "s"\nv0 = 27.8\n[[segment]]\nsurface = "{surface}"\n')
    sc = load_scenario(str(path), "realistic")
    plain = run(RunConfig(sc, "threshold", "table", "float",
                          calibration=replace(COMPACT_CALIBRATION, cutoff_speed=50.0)))
    bound = run(RunConfig(sc, "ideal-actuator", "optimizer"))
    assert plain.x[-1] >= 1.25 * bound.x[-1]


def test_the_presets_choose_the_car_and_the_pedal():
    paper, real = load_scenario("paper", "paper"), load_scenario("paper", "realistic")
    assert load_scenario("paper").preset == DEFAULT_PRESET  # a scenario that names none
    assert (paper.preset, paper.car, paper.pedal_rise) == ("paper", "paper", 0.0)
    assert (real.preset, real.car, real.pedal_rise) == ("realistic", "compact", 0.2)
    assert paper.surfaces[0] is SURFACES["dry"] and real.surfaces[0] is MF["dry"]
    assert type(make_plant(paper.road(), paper.vehicle_params())).__name__ == "Plant"
    assert isinstance(make_plant(real.road(), real.vehicle_params()), RealisticPlant)


@pytest.mark.parametrize("data, message", [
    ({"preset": "paper", "pump_flow_cm3_s": 2.0}, "pump_flow_cm3_s: the car 'paper' has"),
    ({"png": 3.0}, "segment[0].png: a key of the paper's tyre"),
    ({"preset": "fast"}, "preset: unknown preset 'fast'"),
])
def test_keys_that_do_not_fit_the_car_are_refused_in_one_line(data, message):
    segment = {"mu0": 0.5} if "png" in data else {"surface": "dry"}
    if "png" in data:
        segment["png"] = data.pop("png")
    with pytest.raises(ScenarioError) as e:
        parse_scenario({"name": "x", "v0": 20.0, "preset": "realistic", **data,
                        "segment": [segment]}, "t")
    assert message in str(e.value) and "\n" not in str(e.value)


def test_a_custom_surface_on_the_magic_formula_takes_its_peak():
    sc = parse_scenario({"name": "x", "v0": 20.0, "preset": "realistic",
                         "segment": [{"mu0": 0.5}]}, "t")
    surf = sc.surfaces[0]
    peak = max(surf.force_ratio(i / 1000.0, 20.0) for i in range(1, 1001))
    assert peak == pytest.approx(0.5, rel=1e-3)


def test_each_wheel_of_the_realistic_car_reads_the_patch_under_it():
    """Plain braking from 20 m/s onto ice at 15 m: the rear meets it a wheelbase after the
    front, and between the two each tyre's force is its own surface's curve at its transient
    slip and load."""
    from plant.road import SpatialRoad

    plant = make_plant(SpatialRoad((MF["dry"], MF["ice"]), (0.0, 15.0)), COMPACT)
    state = plant.initial_state(20.0)
    front_at = rear_at = None
    while state.v > 1.0 and rear_at is None:
        state, out = plant.step(state, released(2))
        on_ice = [x >= 15.0 for x in plant.contacts(state.x)]
        if on_ice[0] and front_at is None:
            front_at, v_front = state.t, state.v
        if on_ice[1] and rear_at is None:
            rear_at = state.t
        if front_at is not None and rear_at is None and state.t > front_at:
            for i, name in ((0, "ice"), (1, "dry")):
                expected = MF[name].model.longitudinal_force(state.tyre_slip[i], out.v,
                                                             out.normal_force[i])
                assert out.long_force[i] == pytest.approx(expected, rel=1e-12)
    assert front_at is not None and rear_at is not None
    wheelbase = COMPACT.wheelbase
    assert wheelbase / v_front <= rear_at - front_at + 0.005 <= 1.3 * wheelbase / v_front + 0.01
