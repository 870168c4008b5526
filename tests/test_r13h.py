"""UN R13-H Annex 6 in simulation (tools/studies/r13h.py): the Appendix 2 formulas against hand
calculations, the lock measure, and short reports for the ODAFNC and for plain braking."""
import json
import math
from types import SimpleNamespace

import numpy as np
import pytest

from ecu.calibration import COMPACT_CALIBRATION
from plant.params import CARS, DEFAULT_PARAMS
from plant.realistic import make_plant
from plant.scenario import PRESETS
from tools.studies import r13h
from tools.studies.r13h import (Axles, braking_rate, crossing_time, epsilon, interval_time, k_front,
                        k_rear, k_vehicle, lock_episodes, mean_time, r13h_report)

# -- Appendix 2 formulas -----------------------------------------------------------------------


def test_braking_rate_is_0566_over_t_and_0849_over_t():
    # 0.566 = 20 km/h / 3.6 / g (para. 1.1.3), 0.849 = 30 km/h / 3.6 / g (z_AL)
    for t in (0.5, 1.0, 2.5, 9.0):
        assert braking_rate(t) == pytest.approx(0.566 / t, rel=1e-3)
        assert braking_rate(t, 45.0, 15.0) == pytest.approx(0.849 / t, rel=1e-3)


def test_mean_time_takes_the_three_smallest_within_five_percent():
    t_m, used = mean_time([1.20, 1.06, 1.04, 1.00, 1.02])
    assert used == [1.00, 1.02, 1.04]  # 1.06 > 1.05 t_min is out, and only three are taken
    assert t_m == pytest.approx(1.02)
    t_m, used = mean_time([1.049, 1.01, 1.0, 1.03])
    assert used == [1.0, 1.01, 1.03] and t_m == pytest.approx(3.04 / 3)


def test_mean_time_falls_back_to_t_min_with_fewer_than_three():
    # para. 1.1.3.2: if three values cannot be had, t_min is used
    assert mean_time([1.0, 1.04, 1.2]) == (1.0, [1.0])
    with pytest.raises(ValueError):
        mean_time([])


AX = Axles(weight=10000.0, f_front=6000.0, f_rear=4000.0, cg_height=0.5, wheelbase=2.5)


def test_k_front_and_rear_with_rolling_resistance_and_dynamic_loads():
    # front braked, z = 0.6: (6000 - 0.015 * 4000) / (6000 + 0.5/2.5 * 0.6 * 10000) = 5940 / 7200
    assert k_front(0.6, AX, 0.015) == pytest.approx(5940.0 / 7200.0)
    # rear braked, z = 0.3: (3000 - 0.010 * 6000) / (4000 - 0.2 * 0.3 * 10000) = 2940 / 3400
    assert k_rear(0.3, AX, 0.010) == pytest.approx(2940.0 / 3400.0)
    # k_M at z_AL = 0.5: (0.8 (6000 + 1000) + 0.7 (4000 - 1000)) / 10000
    assert k_vehicle(0.8, 0.7, 0.5, AX) == pytest.approx(0.77)
    assert epsilon(0.5, 0.77) == pytest.approx(0.5 / 0.77)


def test_k_front_recovers_the_plant_tyre_ratio_through_its_load_transfer():
    """Front wheel braked, rear free (slip 0, no force): z P g / (F_f + (h/E) z P g) is the
    front tyre's F_x / N, with the normal load of the plant's eq. (8)."""
    sc = r13h.scenario("k", 50.0, ["dry"])
    plant = make_plant(sc.road(), sc.vehicle_params())
    ax = Axles.of(plant.params)
    for slip in (0.05, 0.15, 0.3):
        (n_f, _), (f_f, f_r), accel = plant.forces(0.0, 10.0, (slip, 0.0))
        assert f_r == 0.0
        z = -accel / 9.81
        assert k_front(z, ax, 0.0) == pytest.approx(f_f / n_f, rel=1e-9)


def test_interval_time_interpolates_the_crossings():
    t = np.arange(0.0, 12.0, 0.005)
    v = 20.0 - 1.5 * t
    assert crossing_time(t, v, 5.0) == pytest.approx(10.0)
    assert interval_time(t, v, 45.0, 15.0) == pytest.approx(30.0 / 3.6 / 1.5)
    assert interval_time(t, v, 90.0, 80.0) is None  # the run starts below 90 km/h


def test_lock_counts_only_long_episodes_above_15_kmh():
    t = np.arange(0.0, 2.0, 0.005)
    v = np.where(t < 1.5, 10.0, 3.0)  # 36 km/h, then below 15 km/h
    slip = np.zeros((len(t), 2))
    slip[(t >= 0.2) & (t < 0.25), 0] = 1.0  # 0.05 s: brief
    slip[(t >= 1.6), 1] = 1.0  # below 15 km/h: allowed
    eps = lock_episodes(t, v, slip)
    assert [(w, round(d, 3)) for w, _, d in eps] == [(0, 0.05)]
    slip[(t >= 0.5) & (t < 0.7), 1] = 0.96  # 0.2 s above 15 km/h: a lock
    longest = max(d for _, _, d in lock_episodes(t, v, slip))
    assert longest == pytest.approx(0.2) and longest > r13h.LOCK_BRIEF_S


# -- short reports: the ODAFNC and plain braking on dry -----------------------------------------
SHORT = ("adhesion-high", "lock-high-40")


@pytest.fixture(scope="module")
def odafnc():
    return r13h_report("odafnc", only=SHORT)


@pytest.fixture(scope="module")
def no_abs():
    return r13h_report("no-abs", only=SHORT)


def test_report_has_the_issue_json_shape(odafnc):
    rep = json.loads(json.dumps(odafnc))
    assert isinstance(rep["pass"], bool) and rep["controller"] == "odafnc"
    assert [r["test"] for r in rep["rows"]] == list(SHORT)
    for row in rep["rows"]:
        assert isinstance(row["test"], str) and isinstance(row["surface"], str)
        assert row["epsilon"] is None or isinstance(row["epsilon"], float)
        assert isinstance(row["wheel_lock"], bool) and isinstance(row["pass"], bool)
    adh = rep["rows"][0]
    assert adh["surface"] == "dry" and isinstance(adh["epsilon"], float)
    for key in ("k_f", "k_r", "k_m", "z_al", "t_al_s", "t_m_front_s", "t_m_rear_s"):
        assert isinstance(adh[key], float) and adh[key] > 0
    # z_AL = 0.849 / t over 45 -> 15 km/h, epsilon = z_AL / k_M to two decimals
    assert adh["z_al"] == pytest.approx(0.849 / adh["t_al_s"], rel=1e-3)
    assert adh["epsilon"] == pytest.approx(adh["z_al"] / adh["k_m"], abs=0.006)
    assert rep["pass"] == all(r["pass"] for r in rep["rows"])
    md = r13h.markdown(odafnc)
    assert md.count("\n| adhesion-high |") == 1 and "| lock-high-40 |" in md


def test_k_steps_follow_para_1_1_3():
    k = r13h.measure_k_axle("dry", 0)
    valid = [s["t_s"] for s in k["steps"] if not s["locked"]]
    assert k["t_min"] == min(valid) and len(k["t_used"]) == 3
    assert all(k["t_min"] <= t <= 1.05 * k["t_min"] for t in k["t_used"])
    # every step above the highest non-locking line pressure locked the wheel above 20 km/h
    assert all(s["locked"] for s in k["steps"] if s["demand"] > k["highest_demand"])
    assert k["lowest_locking_demand"] > k["highest_demand"]


def test_no_abs_locks_and_has_no_epsilon(no_abs, odafnc):
    adh, lock = no_abs["rows"]
    assert adh["epsilon"] is None and adh["pass"] is False  # z_AL needs a cycling ABS
    assert lock["wheel_lock"] is True and lock["pass"] is False
    assert lock["longest_lock_s"] > r13h.LOCK_BRIEF_S
    assert no_abs["pass"] is False
    # the same k for both: it is measured without ABS, whatever the controller
    assert adh["k_m"] == pytest.approx(
        k_vehicle(adh["k_f"], adh["k_r"], 0.0, Axles.of(r13h.scenario("x", 50, ["dry"]).vehicle_params())),
        abs=1e-3)
    assert odafnc["rows"][1]["wheel_lock"] is False


def test_unknown_test_name_is_refused():
    with pytest.raises(ValueError, match="unknown R13-H test"):
        r13h_report("odafnc", only=("adhesion-mars",))


def test_constants_match_the_regulation_numbers():
    assert math.isclose(braking_rate(1.0), 0.566, abs_tol=5e-4)
    assert r13h.EPSILON_MIN == 0.75 and r13h.LOW_K_MAX == 0.3
    assert (r13h.HIGH_K_MIN, r13h.RATIO_MIN) == (0.5, 2.0)


def test_a_bound_or_unknown_controller_is_refused_before_any_run():
    for bad in ("ideal", "pid"):
        with pytest.raises(ValueError, match="--controller must be one of"):
            r13h_report(bad)
    with pytest.raises(ValueError, match="--ecu must be one of"):
        r13h_report("odafnc", ecu="fpga")


def test_high_to_low_passage_happens_at_the_passage_speed():
    """5.3.2 at low speed: the surface changes when the ODAFNC, braking on dry from 60 km/h,
    passes 40 km/h (placed by a first run on dry alone)."""
    # k_H and k_L given (their measurement on ice is the slow part, covered by the doc run)
    row = r13h.transition_row(r13h.Setup("odafnc"), "dry", "ice", 60.0, 40.0, "high-to-low-40",
                              k_high=0.84, k_low=0.11)
    assert row["surface"] == "dry->ice" and row["passage_kmh"] == 40.0
    assert abs(row["v_at_passage_kmh"] - 40.0) < 0.3  # within one 5 ms period of braking
    assert row["surfaces_ok"] and row["ratio"] == pytest.approx(0.84 / 0.11, abs=0.01)
    assert isinstance(row["wheel_lock"], bool) and row["epsilon"] is None
    low_ratio = r13h.transition_row(r13h.Setup("odafnc"), "dry", "ice", 60.0, 40.0, "x",
                                    k_high=0.84, k_low=0.5)
    assert low_ratio["surfaces_ok"] is False and low_ratio["pass"] is False  # k_H / k_L < 2


def test_render_gives_json_or_the_table(odafnc):
    assert json.loads(r13h.render(odafnc, as_json=True))["rows"][0]["test"] == "adhesion-high"
    assert r13h.render(odafnc) == r13h.markdown(odafnc)


def test_energy_time_is_vmax_over_7_capped_at_160_and_at_least_15_s():
    # UN R13 Annex 13 para. 5.1.2.3 (the same test as 13-H Annex 6 para. 5.1)
    assert r13h.energy_time(150.0) == pytest.approx(150.0 / 7.0)
    assert r13h.energy_time(250.0) == pytest.approx(160.0 / 7.0)  # v_max counted up to 160 km/h
    assert r13h.energy_time(70.0) == 15.0  # 10 s would be below the 15 s floor


def test_cycles_in_window_counts_only_active_cycles_between_45_and_15_kmh():
    """Full cycling (EU 2015/68 Annex XI point 1): repeated modulation; one modulation in the
    stop is not full cycling. Pressure cycles are counted inside the z_AL window only."""
    t = np.arange(0.0, 6.0, 0.005)
    v = 50.0 / 3.6 - 2.5 * t  # 50 km/h down through 15 km/h at 2.5 m/s^2
    p = np.full((len(t), 2), 40e5)
    # front: 4 Hz, +-10 bar saw from 0.5 s on; rear: one dump at 1.0 s only
    p[t >= 0.5, 0] = 40e5 + 10e5 * np.sign(np.sin(2 * np.pi * 4.0 * t[t >= 0.5]))
    p[(t >= 1.0) & (t < 1.2), 1] = 20e5
    mode = np.ones(len(t), dtype=int)
    trace = SimpleNamespace(t=t, v=v, mode=mode, pressure=p)
    inside = (v <= 45 / 3.6) & (v >= 15 / 3.6)
    front, rear = r13h.cycles_in_window(trace, 45.0, 15.0)
    span = float(t[inside][-1] - t[inside][0])
    assert abs(front - 4.0 * span) <= 1.5  # every period in the window counts
    assert rear <= 1  # one dump and re-apply is at most one cycle: below FULL_CYCLING_MIN
    assert rear < r13h.FULL_CYCLING_MIN <= front
    mode[:] = 0  # not ACTIVE: nothing counts
    assert r13h.cycles_in_window(trace, 45.0, 15.0) == [0, 0]


def test_adhesion_row_reports_the_cycling_of_the_zal_run(odafnc):
    adh = odafnc["rows"][0]
    cycles = adh["zal_pressure_cycles"]
    assert len(cycles) == 2 and all(isinstance(c, int) and c >= 0 for c in cycles)
    assert adh["full_cycling"] == all(c >= r13h.FULL_CYCLING_MIN for c in cycles)
    assert "in the z_AL run, 45 -> 15 km/h" in r13h.markdown(odafnc)


def test_the_realistic_preset_brakes_the_compact_car_on_its_low_surface(monkeypatch):
    """--preset realistic: every run and every plant of the procedure is the compact car's,
    with its ECU's calibration, and snow is the low-adhesion surface where the paper's car
    has ice (LOW_SURFACE)."""
    seen = []
    real_run, real_plant = r13h.run, r13h.make_plant

    def run(cfg):
        seen.append(("run", cfg.scenario.car, cfg.calibration))
        return real_run(cfg)

    def make_plant(road, params, **kw):
        seen.append(("plant", params.mass_kg, None))
        return real_plant(road, params, **kw)

    monkeypatch.setattr(r13h, "run", run)
    monkeypatch.setattr(r13h, "make_plant", make_plant)
    rep = r13h_report("odafnc", only=("lock-low-40",), preset="realistic")
    assert rep["preset"] == "realistic" and rep["rows"][0]["surface"] == "snow"
    # one line-pressure step of the k measurement (Appendix 2) on the compact car's snow
    step = r13h.k_step("snow", 0, 0.1, preset="realistic")
    runs = [s for s in seen if s[0] == "run"]
    plants = [s for s in seen if s[0] == "plant"]
    assert runs and plants
    assert all(car == "compact" and cal == COMPACT_CALIBRATION for _, car, cal in runs)
    assert all(mass == CARS["compact"].mass_kg for _, mass, _ in plants)
    # its tyre is the Magic Formula's snow (Burckhardt's peak about 0.19), not the paper's
    # Dugoff snow: at 10 % of the supply the paper car's front tyre pulls F_x / N 0.24
    assert not step["locked"] and 0.1 < step["tyre_ratio"] < 0.21
    seen.clear()
    paper = r13h_report("odafnc", only=("lock-low-40",), preset="paper")
    assert paper["preset"] == "paper" and paper["rows"][0]["surface"] == "ice"
    assert seen and all(s[1] in ("paper", DEFAULT_PARAMS.mass_kg) for s in seen)
    with pytest.raises(ValueError, match="unknown preset"):
        r13h_report("odafnc", only=("lock-low-40",), preset="nope")


def test_every_preset_has_a_low_adhesion_surface():
    assert set(r13h.LOW_SURFACE) == set(PRESETS)
