"""Tests for tools.analysis.plots: every figure is written as a real, non-trivial PNG; FAILSAFE is
drawn apart from the normal low-speed cut-off."""
from __future__ import annotations

import matplotlib.image as mpimg
import matplotlib.pyplot as plt
import numpy as np
import pytest

from plant.scenario import load_scenario
from tools.analysis import plots
from tools.harness.closedloop import RunConfig, run
from tools.harness.faults import parse_fault
from tools.analysis.plots import write_all

ENGINEER = {"fig7f_pressure_valves.png", "fig7g_start_zoom.png", "fig7h_adaptation.png",
            "fig7i_rule_surface.png",
            # issue 12: the reference speed and the sensor signals (runs with an ECU and sensors)
            "fig7j_reference_speed.png", "fig7k_sensors.png"}
EXPECTED = {"fig5_tyre.png", "fig6_reference.png", "fig7.png", "fig7_a.png", "fig7_b.png",
            "fig7_c.png", "fig7_d.png", "fig7e_distance.png"} | ENGINEER
FAILSAFE_LABEL = "FAILSAFE"
CUTOFF_LABEL = "below cut-off"


@pytest.fixture(scope="module")
def short_runs():
    """One second of the paper scenario: ODAFNC, the ideal limit and no ABS."""
    scenario = load_scenario("paper", "paper")
    main = run(RunConfig(scenario, max_time=1.0))
    ideal = run(RunConfig(scenario, controller="ideal", reference="optimizer", max_time=1.0))
    no_abs = run(RunConfig(scenario, controller="no-abs", max_time=1.0))
    return main, {"ODAFNC, table reference": main, "no ABS": no_abs,
                  "limit (ideal + optimizer)": ideal}


@pytest.fixture(scope="module")
def cutoff_run():
    """A short dry stop from 8 m/s: ACTIVE, then STANDBY below the cut-off (10 km/h)."""
    sc = load_scenario("paper", "paper")
    from dataclasses import replace

    return run(RunConfig(replace(sc, v0=8.0), ecu="float"))


@pytest.fixture(scope="module")
def failsafe_run():
    """The ECU's inputs lost for 0.1 s at t = 0.2 s: FAILSAFE for the rest of the stop."""
    sc = load_scenario("paper", "paper")
    from dataclasses import replace

    return run(RunConfig(replace(sc, v0=8.0), ecu="float",
                         faults=(parse_fault("burst:PLANT:0.2:0.1"),)))


def _png_ok(p) -> None:
    data = p.read_bytes()
    assert data.startswith(b"\x89PNG"), p
    assert len(data) > 10_000, (p, len(data))


def test_write_all_writes_pngs(tmp_path, short_runs):
    main, comparison = short_runs
    out = tmp_path / "figs"
    paths = write_all(out, main, comparison)
    assert {p.name for p in paths} == EXPECTED
    for p in paths:
        assert p.parent == out
        assert p.is_file(), p
        _png_ok(p)


def test_write_all_with_explicit_surface_names(tmp_path, short_runs):
    main, comparison = short_runs
    paths = write_all(tmp_path, main, {"ideal": comparison["limit (ideal + optimizer)"]},
                      surface_names=["a", "b", "c", "d"])
    assert len(paths) == len(EXPECTED)
    assert all(p.read_bytes().startswith(b"\x89PNG") for p in paths)


def test_without_an_odafnc_no_adaptation_figures(tmp_path, short_runs):
    """no-abs and ideal have no theta: pressure/valves and the zoom only."""
    _, comparison = short_runs
    # issue 12: the no-ABS ECU sends its reference speed (fig7j); both have the sensors (fig7k)
    extra = {"no ABS": {"fig7j_reference_speed.png", "fig7k_sensors.png"},
             "limit (ideal + optimizer)": {"fig7k_sensors.png"}}
    for label in ("no ABS", "limit (ideal + optimizer)"):
        paths = plots.write_engineer(tmp_path / label.split()[0], comparison[label])
        assert {p.name for p in paths} == {"fig7f_pressure_valves.png",
                                           "fig7g_start_zoom.png"} | extra[label]
        for p in paths:
            _png_ok(p)
    with pytest.raises(ValueError, match="theta_final"):
        plots.plot_rule_surface(comparison["no ABS"], tmp_path / "x.png")


def test_trace_fields_of_an_odafnc_run(short_runs):
    main, _ = short_runs
    n = len(main.t)
    for name in ("duty_dump", "theta_norm", "observer_error", "e1", "duty_hold"):
        assert getattr(main, name).shape == (n, 2), name
    np.testing.assert_array_equal(main.e1, main.reference - main.slip)
    assert np.all(np.isfinite(main.theta_norm)) and np.all(main.theta_norm > 0)
    assert (main.duty_dump > 0).any()  # the controller dumps after the initial build
    assert np.all(main.duty_hold >= 0) and np.all(main.duty_hold <= 1)
    m = main.meta
    assert len(m["theta_initial"]) == 2 and len(m["theta_final"][0]) == len(m["theta_nominal"])
    assert len(m["theta_nominal"]) == len(m["rule_centres_e1"]) * len(m["rule_centres_e2"])
    # the received ||theta|| (2 bar/s steps) matches the norm of the ECU's own theta
    final = np.linalg.norm(m["theta_final"], axis=1)
    np.testing.assert_allclose(main.theta_norm[-1], final, atol=2e5)
    d = plots.describe(main)
    for k in range(2):  # full build first: the pressure peaks, then the slip reaches y_m
        assert d["peak_pressure_bar"][k] > 50.0 and 0.0 < d["peak_pressure_t_s"][k] < 0.3
        assert d["reach_t_s"][k] is not None and d["slip_peak"][k] >= 0.28
        assert 0.0 <= d["theta_change_rel"][k] < 1.0


def _labels(trace) -> list[str]:
    fig, ax = plt.subplots()
    plots._mark_modes(ax, trace)
    labels = [p.get_label() for p in ax.patches]
    plt.close(fig)
    return labels


def test_failsafe_is_marked_apart_from_the_cutoff(cutoff_run, failsafe_run):
    assert (cutoff_run.mode == 0).any() and not (cutoff_run.mode == 2).any()
    assert (failsafe_run.mode == 2).any()
    normal = _labels(cutoff_run)
    assert any(CUTOFF_LABEL in s for s in normal)
    assert not any(FAILSAFE_LABEL in s for s in normal)
    faulty = _labels(failsafe_run)
    assert any(FAILSAFE_LABEL in s for s in faulty)


def _pink_fraction(path) -> float:
    """Share of the pixels in the FAILSAFE shade (tab:red at alpha 0.18 over white/grey)."""
    img = mpimg.imread(path)[..., :3]
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    pink = (r > 0.88) & (r - g > 0.08) & (r - g < 0.2) & (np.abs(g - b) < 0.03)
    return float(pink.mean())


def test_failsafe_shading_is_drawn(tmp_path, cutoff_run, failsafe_run):
    """The rendered Fig. 7(a) (speed only, black) has the red shading only after a fault."""
    plots.plot_fig7(cutoff_run, tmp_path / "normal")
    plots.plot_fig7(failsafe_run, tmp_path / "fault")
    assert _pink_fraction(tmp_path / "normal_a.png") == 0.0
    assert _pink_fraction(tmp_path / "fault_a.png") > 0.2
    paths = plots.write_engineer(tmp_path / "fault", failsafe_run)
    assert {p.name for p in paths} == ENGINEER
    assert _pink_fraction(tmp_path / "fault" / "fig7f_pressure_valves.png") > 0.05


def test_adaptation_comparison(tmp_path, short_runs):
    main, _ = short_runs
    p = plots.plot_adaptation_comparison({"a": main, "b": main}, tmp_path / "cmp.png")
    _png_ok(p)


def test_the_realistic_cars_figures_are_its_own(tmp_path):
    """A realistic run draws its own tyre (the Magic Formula, not Dugoff's curves) and its
    wheels with its own radius (0.31 m): a free-rolling wheel is drawn at the car's speed."""
    trace = run(RunConfig(load_scenario("paper", "realistic"), max_time=0.3))
    assert trace.meta["tyre"] == "magic-formula" and trace.meta["wheel_radius"] == 0.31
    ax = plt.figure().add_subplot()
    plots._panel_wheels(ax, trace)
    front = ax.get_lines()[0].get_ydata()
    # at t = 0 the brake is still rising (the 200 ms pedal): the wheel rolls at the car's speed
    assert front[0] == pytest.approx(trace.v[0], rel=2e-3)
    plt.close("all")
    path = plots.plot_tyre_curves(tmp_path / "fig5.png", tyre=trace.meta["tyre"])
    assert mpimg.imread(path).shape[0] > 100
