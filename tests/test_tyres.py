"""Tests for plant.tyres: the tyre contract, the paper's tyre through it, and the Magic Formula
against Burckhardt's published mu-slip curves (written out here, independently of the module)."""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from plant.surfaces import SURFACES
from plant.tyre import force_ratio
from plant.tyres import (
    LOAD_SENSITIVITY,
    MAGIC_FORMULA_SURFACES,
    NOMINAL_LOAD,
    RELAXATION_LENGTH,
    TYRES,
    DugoffPaper,
    MagicFormula,
    TyreModel,
    make_tyre,
    peak_argument,
    relaxation,
)
from tools.studies.tyre_fit import check_table, fit_all, fit_table

#: Burckhardt's (c1, c2, c3), as quoted by Savaresi and Tanelli 2010 (shared/REFERENCES.md).
BURCKHARDT_SETS = {
    "dry": (1.2801, 23.99, 0.52),
    "wet": (0.857, 33.822, 0.347),
    "snow": (0.1946, 94.129, 0.0646),
    "ice": (0.05, 306.39, 0.0),
}
SPEEDS = (5.0, 10.0, 20.0, 30.0, 40.0)  # m/s
FINE_SLIP = np.linspace(0.0, 1.0, 20001)
NAMES = tuple(BURCKHARDT_SETS)


def burckhardt_mu(slip: np.ndarray, name: str) -> np.ndarray:
    """mu(s) = c1 (1 - exp(-c2 s)) - c3 s, Burckhardt's model."""
    c1, c2, c3 = BURCKHARDT_SETS[name]
    return c1 * (1.0 - np.exp(-c2 * slip)) - c3 * slip


def optimum(slip: np.ndarray, mu: np.ndarray, name: str) -> float:
    """The slip of the peak; on ice (c3 = 0, no interior peak) the first slip reaching 99 % of it."""
    if BURCKHARDT_SETS[name][2] == 0.0:
        return float(slip[np.argmax(mu >= 0.99 * mu.max())])
    return float(slip[np.argmax(mu)])


def magic_mu(name: str, speed: float, load: float = NOMINAL_LOAD) -> np.ndarray:
    """F_x / F_z of the module's Magic Formula over FINE_SLIP."""
    tyre = MagicFormula.for_surface(name)
    return np.array([tyre.longitudinal_force(float(s), speed, load) for s in FINE_SLIP]) / load


@pytest.fixture(scope="module")
def curves():
    """(Burckhardt, Magic Formula) mu over FINE_SLIP per surface and speed."""
    return {(name, v): (burckhardt_mu(FINE_SLIP, name), magic_mu(name, v))
            for name in NAMES for v in SPEEDS}


def test_the_surfaces_are_named_as_the_plant_names_them():
    assert set(MAGIC_FORMULA_SURFACES) == set(SURFACES) == set(NAMES)


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_peak_mu_is_burckhardts_within_5_percent(curves, name, speed):
    ref, mf = curves[name, speed]
    assert mf.max() == pytest.approx(ref.max(), rel=0.05)


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_optimum_slip_is_burckhardts_within_003(curves, name, speed):
    ref, mf = curves[name, speed]
    assert abs(optimum(FINE_SLIP, mf, name) - optimum(FINE_SLIP, ref, name)) <= 0.03


@pytest.mark.parametrize("speed", SPEEDS)
@pytest.mark.parametrize("name", NAMES)
def test_locked_over_peak_is_burckhardts_within_005(curves, name, speed):
    ref, mf = curves[name, speed]
    assert abs(mf[-1] / mf.max() - ref[-1] / ref.max()) <= 0.05


@pytest.mark.parametrize("name", ["dry", "wet", "snow"])
def test_asphalt_and_snow_fall_to_about_065_when_locked(curves, name):
    """The point of the model: a locked wheel has clearly less force than the peak."""
    _, mf = curves[name, 20.0]
    assert 0.6 <= mf[-1] / mf.max() <= 0.72


def test_ice_does_not_fall_when_locked(curves):
    _, mf = curves["ice", 20.0]
    assert mf[-1] / mf.max() >= 0.95


def test_the_closed_form_optimum_is_the_curves_peak(curves):
    for name in ("dry", "wet", "snow"):
        _, mf = curves[name, 20.0]
        assert MagicFormula.for_surface(name).optimal_slip(NOMINAL_LOAD) == pytest.approx(
            float(FINE_SLIP[np.argmax(mf)]), abs=1e-4)


@pytest.mark.parametrize("load", [1000.0, 2500.0, 4000.0, 6000.0, 8000.0])
@pytest.mark.parametrize("name", NAMES)
def test_slip_stiffness_per_unit_load_is_a_passenger_tyres(name, load):
    """dF_x/ds at s = 0 over F_z: 15-25 per unit slip (Pacejka)."""
    h = 1e-7
    tyre = MagicFormula.for_surface(name)
    stiffness = (tyre.longitudinal_force(h, 20.0, load) - tyre.longitudinal_force(-h, 20.0, load)) / (2 * h)
    assert 15.0 - 1e-4 <= stiffness / load <= 25.0 + 1e-4


def test_the_load_sensitivity_is_bakker_nyborg_pacejkas():
    """mu = (b1 F_z + b2) / 1000 with b1 = -21.3, b2 = 1144 (F_z in kN): relative slope at 4 kN."""
    b1, b2, fz0 = -21.3, 1144.0, 4.0
    assert LOAD_SENSITIVITY == pytest.approx(b1 * fz0 / (b1 * fz0 + b2), abs=0.005)


@pytest.mark.parametrize("name", NAMES)
def test_peak_mu_falls_with_load_as_cited(name):
    peaks = {load: magic_mu(name, 20.0, load).max() for load in (2000.0, 4000.0, 6000.0)}
    assert peaks[2000.0] > peaks[4000.0] > peaks[6000.0]
    mu0 = peaks[4000.0]
    for load, peak in peaks.items():
        # mu(F_z) = mu0 (1 + p_Dx2 dF_z), p_Dx2 = -0.0805 (Bakker et al.'s b1, b2 at 4 kN)
        expected = mu0 * (1.0 - 0.0805 * (load - 4000.0) / 4000.0)
        assert peak == pytest.approx(expected, rel=2e-3)


loads = st.floats(1.0, 10000.0)
slips = st.floats(-1.0, 1.0)
angles = st.floats(-1.4, 1.4)  # rad: tan stays finite
speeds = st.floats(0.0, 60.0)


@settings(max_examples=300, deadline=None)
@given(st.sampled_from(NAMES), slips, speeds, loads)
def test_combined_at_zero_slip_angle_is_the_pure_force(name, slip, speed, load):
    tyre = MagicFormula.for_surface(name)
    f_x, f_y = tyre.combined_force(slip, 0.0, speed, load)
    assert f_x == pytest.approx(tyre.longitudinal_force(slip, speed, load), rel=1e-12, abs=1e-9)
    assert f_y == 0.0


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(NAMES), slips, angles, speeds, loads)
def test_the_resultant_never_exceeds_mu_fz(name, slip, angle, speed, load):
    tyre = MagicFormula.for_surface(name)
    f_x, f_y = tyre.combined_force(slip, angle, speed, load)
    bound = tyre.peak_friction(load) * load
    assert math.hypot(f_x, f_y) <= bound * (1.0 + 1e-12)
    assert (f_x / bound) ** 2 + (f_y / bound) ** 2 <= 1.0 + 1e-12


@pytest.mark.parametrize("angle", [0.005, 0.02, 0.05, 0.1, 0.15])
@pytest.mark.parametrize("name", NAMES)
def test_a_locked_wheel_has_nearly_no_lateral_force(name, angle):
    """Why ABS exists: the locked wheel loses the side force a rolling wheel has at that angle."""
    tyre = MagicFormula.for_surface(name)
    _, locked = tyre.combined_force(1.0, angle, 20.0, NOMINAL_LOAD)
    _, rolling = tyre.combined_force(0.0, angle, 20.0, NOMINAL_LOAD)
    assert 0.0 < locked <= 0.15 * rolling
    # a sliding wheel's force points along its sliding velocity: at most mu F_z sin(alpha) sideways
    assert locked <= math.sin(angle) * tyre.peak_friction(NOMINAL_LOAD) * NOMINAL_LOAD


def test_braking_takes_side_force_away_in_order():
    tyre = MagicFormula.for_surface("dry")
    side = [tyre.combined_force(s, 0.05, 20.0, NOMINAL_LOAD)[1] for s in (0.0, 0.05, 0.1, 0.2, 0.5, 1.0)]
    assert side == sorted(side, reverse=True)


def test_the_lateral_curve_rises_with_the_cornering_stiffness_and_peaks():
    tyre = MagicFormula.for_surface("dry")
    h = 1e-7
    k_y = tyre.combined_force(0.0, h, 20.0, NOMINAL_LOAD)[1] / h
    # Bakker et al.: a3 = 1078 N/deg, a4 = 1.82 kN: K_y = a3 sin(2 atan(F_z / a4))
    assert k_y == pytest.approx(1078.0 * 180.0 / math.pi * math.sin(2 * math.atan(4.0 / 1.82)),
                                rel=1e-5)
    side = [tyre.combined_force(0.0, a, 20.0, NOMINAL_LOAD)[1] for a in np.linspace(0.0, 0.5, 501)]
    assert max(side) == pytest.approx(tyre.peak_friction(NOMINAL_LOAD) * NOMINAL_LOAD, rel=1e-4)


@pytest.mark.parametrize("shape, curvature", [(1.3, -0.71), (1.9, 0.79), (1.65, 0.0), (1.06, 0.38)])
def test_peak_argument_is_where_the_sine_is_one(shape, curvature):
    x = peak_argument(shape, curvature)
    assert math.sin(shape * math.atan(x - curvature * (x - math.atan(x)))) == pytest.approx(1.0, abs=1e-12)


def test_the_fitted_shapes_are_legal():
    for row in MAGIC_FORMULA_SURFACES.values():
        assert 1.0 < row.shape <= 2.5 and row.curvature <= 1.0 and row.mu_peak > 0.0


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(NAMES), st.floats(-1.5, 1.5), speeds, st.floats(0.0, 10000.0))
def test_dugoff_paper_is_plant_tyre_exactly(name, slip, speed, load):
    surface = SURFACES[name]
    tyre = DugoffPaper.for_surface(name)
    expected = force_ratio(slip, surface.mu0, surface.png, speed, surface.locked_ratio) * load
    assert tyre.longitudinal_force(slip, speed, load) == expected
    assert tyre.combined_force(slip, 0.0, speed, load) == (expected, 0.0)


def test_dugoff_paper_refuses_a_slip_angle():
    with pytest.raises(NotImplementedError):
        DugoffPaper.for_surface("dry").combined_force(0.1, 0.05, 20.0, 3000.0)


def test_every_kind_on_every_surface_is_a_tyre_model():
    assert set(TYRES) == {"paper", "magic-formula"}
    for kind in TYRES:
        for name in NAMES:
            tyre = make_tyre(kind, name)
            assert isinstance(tyre, TyreModel)
            assert tyre.longitudinal_force(0.1, 20.0, 3000.0) > 0.0
            assert tyre.longitudinal_force(-0.1, 20.0, 3000.0) == -tyre.longitudinal_force(0.1, 20.0, 3000.0)


def test_a_lifted_wheel_has_no_force():
    tyre = MagicFormula.for_surface("dry")
    assert tyre.longitudinal_force(0.2, 20.0, 0.0) == 0.0
    assert tyre.combined_force(0.2, 0.1, 20.0, -5.0) == (0.0, 0.0)


def test_the_relaxation_length_is_in_pacejkas_range():
    assert 0.1 <= RELAXATION_LENGTH <= 0.3


@pytest.mark.parametrize("speed", [5.0, 20.0, 40.0])
def test_the_slip_step_reaches_63_percent_after_sigma_metres(speed):
    """Euler steps of 1/5000 of sigma's travel time; 1 - 1/e after sigma metres, at any speed."""
    steps = 5000
    dt = RELAXATION_LENGTH / speed / steps
    s_t = 0.0
    for _ in range(steps):
        s_t += relaxation(0.2, s_t, speed) * dt
    assert s_t / 0.2 == pytest.approx(1.0 - math.exp(-1.0), abs=1e-3)
    # half as far: 1 - exp(-1/2); the lag is a distance, not a time
    s_h = 0.0
    for _ in range(steps // 2):
        s_h += relaxation(0.2, s_h, speed) * dt
    assert s_h / 0.2 == pytest.approx(1.0 - math.exp(-0.5), abs=1e-3)


def test_the_relaxation_decays_back_and_stops_with_the_car():
    assert relaxation(0.0, 0.3, 20.0) == pytest.approx(-20.0 / RELAXATION_LENGTH * 0.3)
    assert relaxation(0.5, 0.1, 0.0) == 0.0


def test_the_table_is_what_the_fit_gives():
    for fit in fit_all():
        row = MAGIC_FORMULA_SURFACES[fit.name]
        for field in ("mu_peak", "shape", "slip_stiffness", "curvature"):
            assert getattr(row, field) == pytest.approx(getattr(fit, field), rel=1e-5), (fit.name, field)
        assert row.residual_rms == pytest.approx(fit.residual_rms, rel=1e-3, abs=1e-5)
        assert row.residual_max == pytest.approx(fit.residual_max, abs=1e-4)


@pytest.mark.parametrize("name", NAMES)
def test_the_stated_residual_is_the_modules_against_burckhardt(name):
    grid = np.linspace(0.0, 1.0, 1001)
    tyre = MagicFormula.for_surface(name)
    err = np.array([tyre.longitudinal_force(float(s), 20.0, NOMINAL_LOAD) / NOMINAL_LOAD
                    for s in grid]) - burckhardt_mu(grid, name)
    row = MAGIC_FORMULA_SURFACES[name]
    assert math.sqrt(float(np.mean(err ** 2))) == pytest.approx(row.residual_rms, rel=2e-3, abs=1e-5)
    assert float(np.max(np.abs(err))) == pytest.approx(row.residual_max, abs=1e-4)


def _generated(name: str) -> str:
    text = (Path(__file__).resolve().parents[1] / "docs" / "ASSUMPTIONS.md").read_text()
    begin = f"<!-- tyre_fit: {name} (python -m tools.studies.tyre_fit) -->\n"
    assert begin in text, name
    return text.split(begin, 1)[1].split("\n<!-- end tyre_fit -->", 1)[0]


def test_the_docs_tables_are_what_the_fit_script_gives():
    assert _generated("fit_table") == fit_table()
    assert _generated("check_table") == check_table()


@pytest.mark.parametrize("name, c4_ratios", [("dry", (0.328, 0.162)), ("wet", (0.313, 0.151)),
                                             ("snow", (0.321, 0.149))])
def test_burckhardts_velocity_factor_would_drop_the_locked_ratio(name, c4_ratios):
    """The docs' reason to leave exp(-c4 s v) out: at 40 m/s, c4 = 0.02 / 0.04 s/m, the locked/peak
    ratio of Burckhardt's own curve falls from about 0.65 to about 0.3 / 0.15."""
    for c4, expected in zip((0.02, 0.04), c4_ratios):
        mu = burckhardt_mu(FINE_SLIP, name) * np.exp(-c4 * FINE_SLIP * 40.0)
        assert mu[-1] / mu.max() == pytest.approx(expected, abs=0.002)
