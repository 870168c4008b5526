"""Paper-style figures (Fig. 5, 6 and 7 of Section 6) from the tyre model and closed-loop traces.

  fig5_tyre.png        F_x/N against slip for each named surface at three speeds
  fig6_reference.png   the reference slip y_m against time
  fig7.png, fig7_a..d  vehicle speed, wheel speeds, control input u, slip vs reference
  fig7e_distance.png   distance against time for several labelled runs

Beside Fig. 7, for a control engineer (not in the paper):

  fig7f_pressure_valves.png  wheel-cylinder pressure and valve duties (build, hold, dump)
  fig7g_start_zoom.png       the first 0.3 s: slip vs reference, pressure, duties per wheel
  fig7h_adaptation.png       ||theta(t)|| / ||theta(0)||, e_1 and the observer error e_tilde_1
  fig7i_rule_surface.png     the learned rule table theta_final against theta(0) (ODAFNC)
  fig7j_reference_speed.png  the ECU's reference speed against the true vehicle speed, its
                             relative error, the deceleration estimate against the truth
                             (issue 12; runs with an ECU)
  fig7k_sensors.png          what the sensors gave: wheel speeds (edge timing) against the
                             true ones, the accelerometer against dv/dt, ECU_DIAG.SensorFault
  fig7l_onboard_slip.png     --reference onboard: the ECU's estimated optimal slip and its y_m
                             against the true optimum of the plant (issue 12 item 4)

Every function takes a tools.harness.closedloop.Trace (simulate, run, or inspect_log.trace) and a
path; plot_adaptation_comparison and plot_distance_comparison take {label: Trace}, for
ablations. In the time plots the ECU's modes are marked: FAILSAFE red, STANDBY (ABS off,
the low-speed cut-off) grey hatched. Matplotlib runs on the non-interactive Agg backend;
the only I/O is writing PNGs.
Surface names for the segment marks come from `surface_names=` or trace.meta["surface_names"].
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.colors import TwoSlopeNorm  # noqa: E402
import numpy as np  # noqa: E402

from dbc.wheels import HALF  # noqa: E402
from ecu.calibration import DEFAULT_CALIBRATION  # noqa: E402
from plant.model import STOP_SPEED  # noqa: E402
from plant.params import BAR, DEFAULT_PARAMS  # noqa: E402
from plant.surfaces import SURFACES  # noqa: E402
from plant.tyres import NOMINAL_LOAD, ROAD_SURFACES  # noqa: E402
from plant.tyre import force_ratio_array  # noqa: E402

DPI = 110
SPEEDS = (30.0, 15.0, 5.0)  # m/s, Fig. 5 curves
SPEED_STYLES = ("-", "--", ":")
SURFACE_COLOURS = {"dry": "tab:brown", "wet": "tab:blue", "snow": "tab:cyan", "ice": "tab:purple"}
WHEEL_COLOURS = ("tab:red", "tab:blue")  # one per wheel of WHEELS
WHEELS = HALF  # the half car's front and rear (dbc/wheels.py): the plots' per-wheel labels
RUN_COLOURS = ("tab:red", "tab:orange", "tab:gray", "tab:green", "tab:purple", "tab:blue")
DUTY_COLOURS = {"build": "tab:green", "hold": "0.75", "dump": "tab:red"}
FAILSAFE_COLOUR = "tab:red"
ZOOM_END = 0.3  # s, the start zoom
STANDBY, ACTIVE, FAILSAFE = 0, 1, 2  # ECU_DIAG.Mode (ecu/floatref/mode.py)


# --------------------------------------------------------------------------- helpers


def _save(fig, path) -> Path:
    path = Path(path)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI, bbox_inches="tight")
    plt.close(fig)
    return path


def _surface_names(trace, names: Sequence[str] | None) -> list[str]:
    """One name per segment of the trace's road."""
    n = len(trace.segment_starts)
    if names is None:
        names = trace.meta.get("surface_names")
    names = list(names) if names is not None else []
    return [names[i] if i < len(names) else f"segment {i}" for i in range(n)]


def _mark_segments(ax, trace, names: list[str], label: bool = True) -> None:
    """Shade alternate segments, dotted lines at the changes, surface names along the top."""
    starts = list(trace.segment_starts)
    t_end = float(trace.t[-1])
    ends = starts[1:] + [max(t_end, starts[-1])]
    for i, (a, b) in enumerate(zip(starts, ends)):
        if a >= t_end:
            break
        b = min(b, t_end)
        if i % 2:
            ax.axvspan(a, b, color="0.93", zorder=0, lw=0)
        if i > 0:
            ax.axvline(a, color="0.35", ls=":", lw=1.0, zorder=1)
        if label:
            ax.text(0.5 * (a + b), 1.01, names[i], transform=ax.get_xaxis_transform(),
                    ha="center", va="bottom", fontsize=9, color="0.25")


def _mode_runs(mode: np.ndarray, value: int) -> list[tuple[int, int]]:
    """[(first, last) sample index] of each run of `value` in the mode array."""
    on = np.concatenate(([False], mode == value, [False]))
    edges = np.flatnonzero(np.diff(on.astype(int)))
    return [(int(a), int(b) - 1) for a, b in zip(edges[::2], edges[1::2])]


def _mark_modes(ax, trace, t_end: float | None = None, on_top: bool = False) -> None:
    """The ECU's modes behind the curves: FAILSAFE red, STANDBY grey hatched.

    STANDBY after ACTIVE at low speed is the normal cut-off ("ABS off"); STANDBY
    elsewhere (power-up, ECU_DIAG silent) is labelled as such. The ideal controller
    has no ECU: its trace marks ACTIVE above the cut-off when it has one. `on_top`: drawn
    over opaque plots (the stacked duties), hatches only."""
    t = trace.t
    t_stop = float(t[-1]) if t_end is None else t_end
    n = len(t)

    def span_end(j: int) -> float:
        return float(t[j + 1]) if j + 1 < n else float(t[-1])

    labelled = set()
    rearm = DEFAULT_CALIBRATION.cutoff_speed + DEFAULT_CALIBRATION.cutoff_hysteresis
    for a, b in _mode_runs(trace.mode, STANDBY):
        if b >= n - 2 and a >= n - 2:  # the plant's stop row only
            continue
        t0, t1 = float(t[a]), min(span_end(b), t_stop)
        if t0 >= t_stop:
            continue
        cutoff = a > 0 and float(trace.v[a]) < rearm
        label = ("ABS off (STANDBY, below cut-off %.0f km/h)" % (3.6 * DEFAULT_CALIBRATION.cutoff_speed)
                 if cutoff else "STANDBY (no ABS)")
        ax.axvspan(t0, t1, facecolor="0.9" if cutoff and not on_top else "none",
                   edgecolor="0.25" if on_top else "0.6", hatch="///", lw=0,
                   zorder=3 if on_top else 0, label=None if label in labelled else label)
        labelled.add(label)
    for a, b in _mode_runs(trace.mode, FAILSAFE):
        t0, t1 = float(t[a]), min(span_end(b), t_stop)
        if t0 >= t_stop:
            continue
        label = "FAILSAFE (ECU fault: valves de-energised)"
        if on_top:
            ax.axvspan(t0, t1, facecolor="none", edgecolor=FAILSAFE_COLOUR, hatch="xx", lw=0,
                       zorder=3, label=None if label in labelled else label)
        else:
            ax.axvspan(t0, t1, facecolor=FAILSAFE_COLOUR, alpha=0.18, lw=0, zorder=0,
                       label=None if label in labelled else label)
        labelled.add(label)


def _time_axis(ax, trace) -> None:
    """The stop's time axis, from t = 0 (the brake), or from the drive before it (cruise_s)."""
    ax.set_xlim(min(0.0, float(trace.t[0])), float(trace.t[-1]))
    ax.grid(True, alpha=0.4)


def _title_of(trace) -> str:
    m = trace.meta
    ctrl = m.get("controller", "?")
    if ctrl == "odafnc" and m.get("ecu"):
        ctrl = f"odafnc ({m['ecu']})"
    return f"{ctrl}, reference {m.get('reference', '?')}, scenario {m.get('scenario', '?')}"


def _stop(trace) -> tuple[float, float, bool]:
    """(stopping time, stopping distance, stopped) of a trace."""
    idx = np.flatnonzero(trace.v < STOP_SPEED)
    if idx.size:
        return float(trace.t[idx[0]]), float(trace.x[idx[0]]), True
    return float(trace.t[-1]), float(trace.x[-1]), False


# --------------------------------------------------------------------------- Fig. 5


def plot_tyre_curves(path, speeds: Sequence[float] = SPEEDS, tyre: str = "paper") -> Path:
    """Fig. 5: F_x/N against slip for each named surface of the car's tyre (plant/tyres.py
    ROAD_SURFACES: the paper's Dugoff tyre at three speeds, the Magic Formula at its nominal
    load), optima marked."""
    if tyre != "paper":
        return _plot_magic_formula_curves(path, tyre)
    slip = np.linspace(0.0, 1.0, 2001)
    fig, ax = plt.subplots(figsize=(10.0, 5.2))
    for name, surf in SURFACES.items():
        colour = SURFACE_COLOURS.get(name)
        for speed, style in zip(speeds, SPEED_STYLES):
            f = force_ratio_array(slip, surf.mu0, surf.png, speed, surf.locked_ratio)
            f[0] = 0.0
            (line,) = ax.plot(slip, f, ls=style, color=colour, lw=1.6)
            colour = line.get_color()
            s_opt = surf.optimum_at(speed)
            f_opt = surf.force_ratio(s_opt, speed)
            ax.plot(s_opt, f_opt, "o", ms=5, mfc="white", mec=colour, mew=1.5, zorder=5)
    # two legends: colour = surface, line style = speed
    surf_handles = [plt.Line2D([], [], color=SURFACE_COLOURS.get(n, "k"), lw=2,
                               label=f"{n} (mu0={s.mu0:g}, PNG={s.png:.3g} s/m, r={s.locked_ratio:g})")
                    for n, s in SURFACES.items()]
    speed_handles = [plt.Line2D([], [], color="k", ls=st, lw=1.6, label=f"v = {v:g} m/s")
                     for v, st in zip(speeds, SPEED_STYLES)]
    speed_handles.append(plt.Line2D([], [], ls="", marker="o", mfc="white", mec="k",
                                    label="optimum (peak)"))
    # one legend outside the axes, right (the curves fill the whole plot area)
    spacer = plt.Line2D([], [], ls="", label=" ")
    ax.legend(handles=surf_handles + [spacer] + speed_handles, loc="upper left",
              bbox_to_anchor=(1.02, 1.0), fontsize=8.5, title="colour: surface, style: speed",
              title_fontsize=9)
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(0.0, 1.05 * max(s.mu0 for s in SURFACES.values()) + 0.05)
    ax.set_xlabel("wheel slip ratio lambda (-)")
    ax.set_ylabel("longitudinal force ratio F_x / N (-)")
    ax.set_title("Longitudinal force vs wheel slip, Dugoff model (2)-(4)")
    ax.grid(True, alpha=0.4)
    return _save(fig, path)


def _plot_magic_formula_curves(path, tyre: str) -> Path:
    """Fig. 5 for the realistic car: F_x/N of the Magic Formula per named surface at the
    nominal load (its force does not depend on the speed), optima marked."""
    slip = np.linspace(0.0, 1.0, 1001)
    fig, ax = plt.subplots(figsize=(10.0, 5.2))
    for name, surf in ROAD_SURFACES[tyre].items():
        model = surf.model
        f = np.array([model.longitudinal_force(s, 0.0, NOMINAL_LOAD) for s in slip]) / NOMINAL_LOAD
        (line,) = ax.plot(slip, f, color=SURFACE_COLOURS.get(name), lw=1.6,
                          label=f"{name} (peak {surf.mu0:.3g})")
        s_opt = model.optimal_slip(NOMINAL_LOAD)
        ax.plot(s_opt, model.longitudinal_force(s_opt, 0.0, NOMINAL_LOAD) / NOMINAL_LOAD, "o",
                ms=5, mfc="white", mec=line.get_color(), mew=1.5, zorder=5)
    ax.legend(loc="upper right", fontsize=8.5, title=f"N = {NOMINAL_LOAD:g} N; o: optimum")
    ax.set_xlim(0.0, 1.0)
    ax.set_ylim(bottom=0.0)
    ax.set_xlabel("wheel slip ratio lambda (-)")
    ax.set_ylabel("longitudinal force ratio F_x / N (-)")
    ax.set_title("Longitudinal force vs wheel slip, Magic Formula (plant/tyres.py)")
    ax.grid(True, alpha=0.4)
    return _save(fig, path)


# --------------------------------------------------------------------------- Fig. 6


def plot_reference(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """Fig. 6: the reference slip y_m against time."""
    names = _surface_names(trace, surface_names)
    fig, ax = plt.subplots(figsize=(8.0, 4.0))
    _mark_segments(ax, trace, names)
    ax.plot(trace.t, trace.reference[:, 0], color="tab:green", lw=1.8,
            label=f"y_m ({trace.meta.get('reference', '?')})")
    _time_axis(ax, trace)
    top = float(np.max(trace.reference[:, 0]))
    ax.set_ylim(0.0, max(0.05, 1.25 * top))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("reference slip y_m (-)")
    ax.set_title("Optimal (reference) slip ratio curve, smoothed by (43)", pad=18)
    ax.legend(loc="upper right", fontsize=9)
    return _save(fig, path)


# --------------------------------------------------------------------------- Fig. 7 (a)-(d)


def _panel_speed(ax, trace):
    ax.plot(trace.t, trace.v, color="k", lw=1.6, label="vehicle speed v")
    ax.set_ylabel("v (m/s)")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right", fontsize=8.5)


def _panel_wheels(ax, trace):
    r = trace.meta.get("wheel_radius", DEFAULT_PARAMS.wheel_radius)  # the car's
    for k in range(len(WHEELS)):
        ax.plot(trace.t, r * trace.omega[:, k], color=WHEEL_COLOURS[k], lw=1.2,
                label=f"R omega, {WHEELS[k]}")
    ax.plot(trace.t, trace.v, color="k", ls="--", lw=1.0, label="vehicle speed v")
    ax.set_ylabel("wheel speed R omega (m/s)")
    ax.set_ylim(bottom=0.0)
    ax.legend(loc="upper right", fontsize=8.5)


def _panel_input(ax, trace):
    for k in range(len(WHEELS)):
        ax.plot(trace.t, trace.u[:, k] / BAR, color=WHEEL_COLOURS[k], lw=1.0,
                label=f"u, {WHEELS[k]}")
    ax.axhline(0.0, color="0.5", lw=0.6)
    ax.set_ylabel("control input u (bar/s)")
    ax.legend(loc="upper right", fontsize=8.5)


def _panel_slip(ax, trace):
    for k in range(len(WHEELS)):
        ax.plot(trace.t, trace.slip[:, k], color=WHEEL_COLOURS[k], lw=1.1,
                label=f"slip, {WHEELS[k]}")
    ax.plot(trace.t, trace.reference[:, 0], color="tab:green", ls="--", lw=1.6,
            label="reference y_m")
    ax.set_ylabel("wheel slip lambda (-)")
    # scale to the controlled range; a locked tail (slip -> 1) is clipped and labelled
    active = trace.mode == 1
    span = np.concatenate([trace.slip[active].ravel(), trace.reference[:, 0]])
    top = max(0.4, 1.3 * float(np.max(span))) if active.any() else 1.05
    if top < 1.0 and float(np.max(trace.slip)) > top:
        over = (trace.slip > top).any(axis=1)
        i = int(np.flatnonzero(over & ~active)[0] if (over & ~active).any()
                else np.flatnonzero(over)[0])
        ax.annotate("slip up to %.2f (wheels locked), clipped" % float(np.max(trace.slip)),
                    xy=(float(trace.t[i]), top), xytext=(6, -10), textcoords="offset points",
                    ha="left", va="top", fontsize=8.5, color="0.2",
                    bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8))
    ax.set_ylim(0.0, min(top, 1.05))
    ax.legend(loc="upper left", fontsize=8.5)


_PANELS = (
    ("a", "vehicle speed", _panel_speed),
    ("b", "wheel speeds", _panel_wheels),
    ("c", "control input", _panel_input),
    ("d", "wheel slip vs reference", _panel_slip),
)


def plot_fig7(trace, path_prefix, surface_names: Sequence[str] | None = None) -> list[Path]:
    """Fig. 7 (a)-(d): one PNG per panel and a combined PNG with all four stacked."""
    names = _surface_names(trace, surface_names)
    prefix = str(path_prefix)
    paths = []
    for letter, what, draw in _PANELS:
        fig, ax = plt.subplots(figsize=(8.0, 4.0))
        _mark_segments(ax, trace, names)
        _mark_modes(ax, trace)
        draw(ax, trace)
        _time_axis(ax, trace)
        ax.set_xlabel("time t (s)")
        ax.set_title(f"Fig. 7({letter}) {what}: {_title_of(trace)}", fontsize=10, pad=18)
        paths.append(_save(fig, f"{prefix}_{letter}.png"))

    fig, axes = plt.subplots(4, 1, figsize=(8.5, 12.0), sharex=True)
    for i, (ax, (letter, what, draw)) in enumerate(zip(axes, _PANELS)):
        _mark_segments(ax, trace, names, label=(i == 0))
        _mark_modes(ax, trace)
        draw(ax, trace)
        _time_axis(ax, trace)
        ax.set_ylabel(f"({letter}) " + ax.get_ylabel())
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(f"Fig. 7 (a)-(d): {_title_of(trace)}", fontsize=11)
    paths.append(_save(fig, f"{prefix}.png"))
    return paths


# --------------------------------------------------------------------------- Fig. 7 (e)


def plot_distance_comparison(traces: dict, path) -> Path:
    """Fig. 7(e): distance against time for labelled runs, each end annotated with its stop."""
    fig, ax = plt.subplots(figsize=(8.5, 5.0))
    ends = []
    i = 0
    for label, tr in traces.items():
        if tr.meta.get("controller") == "ideal":  # the limit: black dashed
            colour, style = "black", "--"
        else:
            colour, style = RUN_COLOURS[i % len(RUN_COLOURS)], "-"
            i += 1
        ax.plot(tr.t, tr.x, color=colour, ls=style, lw=1.6, label=label)
        t_s, x_s, stopped = _stop(tr)
        ax.plot(t_s, x_s, "o", color=colour, ms=5, zorder=5)
        ends.append((t_s, x_s, stopped, colour))
    t_max = max(e[0] for e in ends) if ends else 1.0
    x_max = max(e[1] for e in ends) if ends else 1.0
    ax.set_xlim(0.0, 1.12 * t_max)
    ax.set_ylim(0.0, 1.12 * x_max)
    # labels below the end points (under the curves), in two aligned columns: right of
    # the early stops, left of the late ones; pushed down so they do not collide and
    # so that the leader lines, all ending on the column edge, do not cross the texts
    gap = 0.075 * x_max
    groups = {True: [], False: []}
    for e in ends:
        groups[e[0] < 0.75 * t_max].append(e)
    for right, group in groups.items():
        if not group:
            continue
        if right:
            column = max(e[0] for e in group) + 0.05 * t_max
        else:
            column = min(e[0] for e in group) - 0.03 * t_max
        previous = None
        for t_s, x_s, stopped, colour in sorted(group, key=lambda e: -e[1]):
            y = x_s - (0.15 if right else 0.3) * x_max
            if previous is not None:
                y = min(y, previous - gap)
            y = max(y, 0.04 * x_max)
            previous = y
            text = f"{x_s:.1f} m, {t_s:.2f} s" + ("" if stopped else " (not stopped)")
            ax.annotate(text, xy=(t_s, x_s), xytext=(column, y), color=colour, fontsize=9,
                        ha="left" if right else "right", va="center",
                        bbox=dict(boxstyle="round,pad=0.2", fc="white", ec="none", alpha=0.8),
                        arrowprops=dict(arrowstyle="-", color=colour, lw=0.8, shrinkA=0,
                                        shrinkB=3, relpos=(0.0 if right else 1.0, 0.5)))
    ax.set_xlabel("time t (s)")
    ax.set_ylabel("distance travelled x (m)")
    ax.set_title("Fig. 7(e) stopping distance (stop at v < %.1f m/s)" % STOP_SPEED)
    ax.grid(True, alpha=0.4)
    ax.legend(loc="upper left", fontsize=9)
    return _save(fig, path)


# --------------------------------------------------------------------------- beside Fig. 7


def _duties(ax, trace, k: int, sl=slice(None)) -> None:
    """Stacked build / hold / dump fractions of each period (steps), wheel k."""
    t = trace.t[sl]
    build, dump = trace.duty_build[sl, k], trace.duty_dump[sl, k]
    hold = trace.duty_hold[sl, k]
    if np.isnan(dump).all():  # a source without dump duties: build only
        ax.step(t, build, where="post", color=DUTY_COLOURS["build"], lw=1.0, label="build")
        ax.text(0.99, 0.04, "dump duty not recorded", transform=ax.transAxes, ha="right",
                fontsize=8, color="0.3")
    else:
        ax.stackplot(t, build, hold, dump, step="post", lw=0,
                     colors=(DUTY_COLOURS["build"], DUTY_COLOURS["hold"], DUTY_COLOURS["dump"]),
                     labels=("build (inlet open)", "hold (both closed)", "dump (outlet open)"))
        over = build + dump > 1.0 + 1e-9
        if over.any():
            ax.text(0.99, 0.04, "build + dump > 1 in %d periods (both open)" % int(over.sum()),
                    transform=ax.transAxes, ha="right", fontsize=8, color="0.3")
    ax.set_ylim(0.0, 1.0)
    ax.set_ylabel("duty of the period (-)")


def _pressure(ax, trace, k: int, sl=slice(None), colour=None) -> None:
    ax.plot(trace.t[sl], trace.pressure[sl, k] / BAR, color=colour or WHEEL_COLOURS[k], lw=1.2,
            label=f"wheel-cylinder pressure P, {WHEELS[k]}")
    ax.set_ylabel("pressure P (bar)")
    ax.set_ylim(bottom=0.0)


def _legend_outside(ax) -> None:
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0)


def plot_pressure_valves(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """Wheel-cylinder pressure and the valve duties (build, hold = 1 - build - dump, dump)
    of each period, per wheel, over the whole run."""
    names = _surface_names(trace, surface_names)
    fig, axes = plt.subplots(4, 1, figsize=(10.0, 10.0), sharex=True,
                             gridspec_kw={"height_ratios": (1.3, 1, 1.3, 1)})
    for k in range(len(WHEELS)):
        ax_p, ax_d = axes[2 * k], axes[2 * k + 1]
        for i, ax in enumerate((ax_p, ax_d)):
            _mark_segments(ax, trace, names, label=(k == 0 and i == 0))
            _mark_modes(ax, trace, on_top=(ax is ax_d))
            _time_axis(ax, trace)
        _pressure(ax_p, trace, k)
        _duties(ax_d, trace, k)
        ax_p.set_ylabel(f"{WHEELS[k]}: P (bar)")
        ax_d.set_ylabel(f"{WHEELS[k]}: duty (-)")
        _legend_outside(ax_p)
        _legend_outside(ax_d)
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(f"Wheel-cylinder pressure and valve duties per period: {_title_of(trace)}",
                 fontsize=11)
    return _save(fig, path)


def plot_start_zoom(trace, path, t_end: float = ZOOM_END) -> Path:
    """The first t_end seconds per wheel (columns): slip vs reference, pressure, duties."""
    sl = trace.t <= t_end + 1e-9
    fig, axes = plt.subplots(3, 2, figsize=(11.0, 8.5), sharex=True)
    top = max(0.05, 1.3 * float(np.nanmax(np.concatenate(
        (trace.slip[sl].ravel(), trace.reference[sl].ravel())))))
    for k in range(len(WHEELS)):
        ax_s, ax_p, ax_d = axes[:, k]
        for ax in axes[:, k]:
            _mark_modes(ax, trace, t_end, on_top=(ax is ax_d))
            ax.grid(True, alpha=0.4)
        ax_s.plot(trace.t[sl], trace.slip[sl, k], color=WHEEL_COLOURS[k], lw=1.3,
                  label=f"slip lambda, {WHEELS[k]}")
        ax_s.plot(trace.t[sl], trace.reference[sl, k], color="tab:green", ls="--", lw=1.5,
                  label="reference y_m")
        ax_s.set_ylim(0.0, min(top, 1.05))
        ax_s.set_ylabel("wheel slip lambda (-)")
        ax_s.set_title(f"{WHEELS[k]} wheel", fontsize=10)
        ax_s.legend(loc="lower right", fontsize=8)
        _pressure(ax_p, trace, k, sl)
        ax_p.legend(loc="lower right", fontsize=8)
        _duties(ax_d, trace, k, sl)
        ax_d.legend(loc="upper right", fontsize=7.5, framealpha=0.9)
        ax_d.set_xlabel("time t (s)")
        ax_d.set_xlim(0.0, t_end)
    fig.suptitle(f"The first {t_end:g} s (initial application): {_title_of(trace)}",
                 fontsize=11)
    return _save(fig, path)


def _norm_reference(trace, k: int = 0) -> tuple[float | None, str]:
    """(||theta(0)|| of wheel k, its name) to scale ||theta(t)|| by: theta(0) from the meta,
    else the first received ||theta||; the nominal table's norm when theta(0) = 0."""
    m = trace.meta
    if m.get("theta_initial") is not None:
        n0 = float(np.linalg.norm(np.asarray(m["theta_initial"][k], dtype=float)))
        if n0 > 0:
            return n0, "||theta(0)||"
        if m.get("theta_nominal") is not None:
            return float(np.linalg.norm(m["theta_nominal"])), "||theta_nominal|| (theta(0) = 0)"
    first = trace.theta_norm[np.isfinite(trace.theta_norm[:, k]), k]
    if first.size and first[0] > 0:
        return float(first[0]), "||theta|| at the first ECU_CTRL frame"
    return None, ""


def _active_ylim(ax, trace, values: np.ndarray) -> None:
    """y range from the ACTIVE samples (rows of `values`; the locked tail is clipped)."""
    active = trace.mode == ACTIVE
    sel = values[active] if active.any() else values
    sel = sel[np.isfinite(sel)]
    if sel.size:
        lo, hi = float(sel.min()), float(sel.max())
        pad = 0.1 * max(hi - lo, 1e-6)
        ax.set_ylim(lo - pad, hi + pad)


def plot_adaptation(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """||theta(t)|| relative to ||theta(0)|| per wheel, and per wheel the tracking error
    e_1 = y_m - lambda with the observer error e_tilde_1 of (25) that drives the law (36)."""
    names = _surface_names(trace, surface_names)
    fig, axes = plt.subplots(3, 1, figsize=(10.0, 9.5), sharex=True)
    for i, ax in enumerate(axes):
        _mark_segments(ax, trace, names, label=(i == 0))
        _mark_modes(ax, trace)
        _time_axis(ax, trace)
    ax = axes[0]
    refs = [_norm_reference(trace, k) for k in range(len(WHEELS))]
    if refs[0][0] is None or np.isnan(trace.theta_norm).all():
        ax.text(0.5, 0.5, "no ||theta|| in this run (no ODAFNC)", transform=ax.transAxes,
                ha="center", va="center", color="0.3")
        ax.set_ylabel("||theta|| (-)")
    else:
        what = refs[0][1]
        finite = np.isfinite(trace.theta_norm[:, 0])
        for k in range(len(WHEELS)):
            rel = trace.theta_norm[:, k] / refs[k][0]
            ax.plot(trace.t, rel, color=WHEEL_COLOURS[k], lw=1.3,
                    label=f"{WHEELS[k]}: {rel[finite][-1]:.5f} at the end")
        ax.axhline(1.0, color="0.4", ls=":", lw=1.0)
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.set_ylabel(f"||theta(t)|| / {what.split(' (')[0]} (-)")
        ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=8, borderaxespad=0.0,
                  title=f"relative to {what}\n(ECU_CTRL_*, 2 bar/s steps)", title_fontsize=8)
    for k in range(len(WHEELS)):
        ax = axes[1 + k]
        ax.plot(trace.t, trace.e1[:, k], color=WHEEL_COLOURS[k], lw=1.1,
                label="tracking error e_1 = y_m - lambda")
        ax.plot(trace.t, trace.observer_error[:, k], color="k", lw=1.0,
                label="observer error e_tilde_1 (25)")
        ax.axhline(0.0, color="0.5", lw=0.6)
        _active_ylim(ax, trace, np.column_stack((trace.e1[:, k], trace.observer_error[:, k])))
        ax.set_ylabel(f"{WHEELS[k]}: error (-)")
        _legend_outside(ax)
    axes[-1].set_xlabel("time t (s)")
    fig.suptitle(f"Adaptation: ||theta||, e_1 and the observer error: {_title_of(trace)}",
                 fontsize=11)
    return _save(fig, path)


def plot_adaptation_comparison(traces: dict, path, wheel: int = 0) -> Path:
    """For an ablation: ||theta(t)|| / ||theta_nominal||, e_1 and e_tilde_1 of one wheel
    for several labelled runs ({label: Trace}), one colour per run."""
    fig, axes = plt.subplots(3, 1, figsize=(10.0, 9.5), sharex=True)
    t_max = 0.0
    for i, (label, tr) in enumerate(traces.items()):
        c = RUN_COLOURS[i % len(RUN_COLOURS)]
        t_max = max(t_max, float(tr.t[-1]))
        nom = tr.meta.get("theta_nominal")
        n0 = float(np.linalg.norm(nom)) if nom is not None else _norm_reference(tr, wheel)[0]
        if n0:
            axes[0].plot(tr.t, tr.theta_norm[:, wheel] / n0, color=c, lw=1.3, label=label)
        active = tr.mode == ACTIVE
        axes[1].plot(tr.t, np.where(active, tr.e1[:, wheel], np.nan), color=c, lw=1.0,
                     label=label)
        axes[2].plot(tr.t, np.where(active, tr.observer_error[:, wheel], np.nan), color=c,
                     lw=1.0, label=label)
    axes[0].ticklabel_format(axis="y", useOffset=False)
    axes[0].set_ylabel("||theta(t)|| / ||theta_nominal|| (-)")
    axes[1].set_ylabel("e_1 = y_m - lambda (-)")
    axes[2].set_ylabel("observer error e_tilde_1 (-)")
    for ax in axes:
        ax.grid(True, alpha=0.4)
        ax.set_xlim(0.0, t_max)
        _legend_outside(ax)
    axes[1].set_title("errors while ACTIVE only", fontsize=9)
    axes[-1].set_xlabel("time t (s)")
    first = next(iter(traces.values()))
    fig.suptitle(f"Adaptation compared, {WHEELS[wheel]} wheel, scenario "
                 f"{first.meta.get('scenario', '?')}", fontsize=11)
    return _save(fig, path)


def _rule_grid(ax, values: np.ndarray, e1c, e2c, norm, cmap, fmt: str, title: str):
    """One heat map of a rule table (rows e_hat_1, columns e_hat_2), values written in."""
    im = ax.imshow(values, origin="lower", cmap=cmap, norm=norm, aspect="auto")
    ax.set_xticks(range(len(e2c)), [f"{c:g}" for c in e2c])
    ax.set_yticks(range(len(e1c)), [f"{c:g}" for c in e1c])
    ax.set_xlabel("e_hat_2 centre (1/s)")
    ax.set_ylabel("e_hat_1 centre (-)")
    ax.set_title(title, fontsize=9.5)
    lim = max(abs(norm.vmin), abs(norm.vmax)) or 1.0
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            v = values[i, j]
            text = format(v, fmt)
            if text.lstrip("-").strip("0.") == "":  # no "-0" for a tiny negative weight
                text = text.lstrip("-")
            ax.text(j, i, text, ha="center", va="center", fontsize=7.5,
                    color="white" if abs(v) > 0.6 * lim else "black")
    return im


def plot_rule_surface(trace, path) -> Path:
    """The rule table theta over the rule grid (e_hat_1 x e_hat_2 centres, bar/s):
    theta(0) and theta_final per wheel on one colour scale, and the change
    theta_final - theta(0) with the nominal table of (21). Needs trace.meta["theta_final"]
    (an ODAFNC run of simulate or run); ValueError otherwise."""
    m = trace.meta
    if m.get("theta_final") is None or m.get("rule_centres_e1") is None:
        raise ValueError("the trace has no theta_final (not an ODAFNC run of simulate/run)")
    e1c, e2c = m["rule_centres_e1"], m["rule_centres_e2"]
    shape = (len(e1c), len(e2c))
    th0 = [np.asarray(x, dtype=float).reshape(shape) / BAR for x in m["theta_initial"]]
    th1 = [np.asarray(x, dtype=float).reshape(shape) / BAR for x in m["theta_final"]]
    nom = np.asarray(m["theta_nominal"], dtype=float).reshape(shape) / BAR
    lim = max(float(np.max(np.abs(a))) for a in (*th0, *th1, nom)) or 1.0
    norm = TwoSlopeNorm(0.0, -lim, lim)
    diffs = [b - a for a, b in zip(th0, th1)]
    dlim = max(float(np.max(np.abs(d))) for d in diffs) or 1.0
    dnorm = TwoSlopeNorm(0.0, -dlim, dlim)
    fig, axes = plt.subplots(2, 3, figsize=(14.0, 9.0), layout="constrained")
    same0 = np.array_equal(th0[0], th0[1])
    n_nom = float(np.linalg.norm(nom))
    im = _rule_grid(axes[0, 0], th0[0], e1c, e2c, norm, "RdBu_r", ".0f",
                    "theta(0)" + (" (both wheels)" if same0 else ", front")
                    + f"\n||theta(0)|| = {np.linalg.norm(th0[0]):.0f} bar/s")
    for k in range(len(WHEELS)):
        _rule_grid(axes[0, 1 + k], th1[k], e1c, e2c, norm, "RdBu_r", ".0f",
                   f"theta_final, {WHEELS[k]}\n||theta_final|| = {np.linalg.norm(th1[k]):.0f} bar/s")
    fig.colorbar(im, ax=list(axes[0]), shrink=0.9, label="rule weight theta_i (bar/s)")
    _rule_grid(axes[1, 0], nom, e1c, e2c, norm, "RdBu_r", ".0f",
               f"nominal table of (21) (theta0_scale 1)\nnorm {n_nom:.0f} bar/s")
    for k in range(len(WHEELS)):
        d = diffs[k]
        base = float(np.linalg.norm(th0[k]))
        rel = float(np.linalg.norm(d)) / (base or n_nom or 1.0)
        imd = _rule_grid(axes[1, 1 + k], d, e1c, e2c, dnorm, "PuOr_r", ".3g",
                         f"learned: theta_final - theta(0), {WHEELS[k]}\n||change|| = "
                         f"{100 * rel:.3g} % of " + ("||theta(0)||" if base else "the nominal norm"))
    for ax in axes[:, 1:].ravel():
        ax.set_ylabel("")
    fig.colorbar(imd, ax=list(axes[1]), shrink=0.9, label="change of theta_i (bar/s)")
    fig.suptitle(f"Rule table theta over the (e_hat_1, e_hat_2) rule centres: {_title_of(trace)}",
                 fontsize=11)
    path = Path(path)
    fig.savefig(path, dpi=DPI, bbox_inches="tight")  # constrained layout: no tight_layout
    plt.close(fig)
    return path


def has_theta_norm(trace) -> bool:
    """The trace carries ||theta|| samples of an ODAFNC (the baselines send 0, `ideal` none)."""
    th = trace.theta_norm
    return bool((np.isfinite(th) & (th > 0)).any())


def describe(trace, t_end: float = ZOOM_END) -> dict:
    """The numbers docs/REPRODUCTION.md quotes beside the figures, per wheel (lists
    front, rear): peak pressure in the first t_end (bar, s), first reach of the reference
    (s), slip peak after it, time from which |e_1| <= 0.01 within 0.5 s, ACTIVE periods
    with a hold phase, RMS e_tilde_1 / RMS e_1 while ACTIVE after t_end, and the rule
    table's change (largest |change| in bar/s, norm of the change / ||theta(0)||)."""
    out = {k: [] for k in ("peak_pressure_bar", "peak_pressure_t_s", "reach_t_s",
                           "slip_peak", "within_0.01_from_s", "hold_periods",
                           "active_periods", "rms_e_tilde_over_e1", "theta_max_change_bar_s",
                           "theta_change_rel")}
    t = trace.t
    active = trace.mode == ACTIVE
    early = t <= t_end + 1e-9
    m = trace.meta
    for k in range(len(WHEELS)):
        i = int(np.argmax(np.where(early, trace.pressure[:, k], -np.inf)))
        out["peak_pressure_bar"].append(float(trace.pressure[i, k] / BAR))
        out["peak_pressure_t_s"].append(float(t[i]))
        hit = np.flatnonzero(trace.slip[:, k] >= trace.reference[:, k])
        out["reach_t_s"].append(float(t[hit[0]]) if hit.size else None)
        out["slip_peak"].append(float(np.max(trace.slip[early, k])))
        big = np.flatnonzero((t < 0.5) & (np.abs(trace.e1[:, k]) > 0.01))
        out["within_0.01_from_s"].append(float(t[big[-1] + 1]) if big.size else 0.0)
        out["hold_periods"].append(int(np.sum(trace.duty_hold[active, k] > 0.01)))
        out["active_periods"].append(int(np.sum(active)))
        late = active & ~early
        e_t = trace.observer_error[late, k]
        e_1 = trace.e1[late, k]
        ratio = (float(np.sqrt(np.nanmean(e_t**2)) / np.sqrt(np.mean(e_1**2)))
                 if late.any() and np.isfinite(e_t).any() else None)
        out["rms_e_tilde_over_e1"].append(ratio)
        if m.get("theta_final") is not None:
            th0 = np.asarray(m["theta_initial"][k], dtype=float)
            d = np.asarray(m["theta_final"][k], dtype=float) - th0
            base = float(np.linalg.norm(th0)) or float(np.linalg.norm(m["theta_nominal"]))
            out["theta_max_change_bar_s"].append(float(np.max(np.abs(d)) / BAR))
            out["theta_change_rel"].append(float(np.linalg.norm(d)) / base)
    return out


def has_estimate(trace) -> bool:
    """True if the trace carries the ECU's reference speed (ECU_REFSPEED, issue 12)."""
    v_est = getattr(trace, "v_est", None)
    return v_est is not None and bool(np.isfinite(v_est).any())


def has_sensors(trace) -> bool:
    """True if the trace carries the sensors' readings (the plant's rows, issue 12)."""
    m = getattr(trace, "omega_meas", None)
    return m is not None and bool(np.isfinite(m).any())


def plot_reference_speed(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """The ECU's vehicle reference speed against the true speed, (estimate - true) / true over
    the stop (ACTIVE periods give vehicle_speed_error_rms), and the ECU's acceleration estimate
    against the true dv/dt."""
    names = _surface_names(trace, surface_names)
    fig, axes = plt.subplots(3, 1, figsize=(10.0, 8.5), sharex=True,
                             gridspec_kw={"height_ratios": (1.6, 1, 1)})
    for i, ax in enumerate(axes):
        _mark_segments(ax, trace, names, label=(i == 0))
        _mark_modes(ax, trace)
        _time_axis(ax, trace)
    ax = axes[0]
    ax.plot(trace.t, trace.v, color="k", lw=1.6, label="true vehicle speed v")
    ax.plot(trace.t, trace.v_est, color="tab:orange", lw=1.2, ls="--",
            label="ECU reference speed (ECU_REFSPEED)")
    r = trace.meta.get("wheel_radius", DEFAULT_PARAMS.wheel_radius)  # the car's
    for k in range(len(WHEELS)):
        ax.plot(trace.t, r * trace.omega_meas[:, k], color=WHEEL_COLOURS[k], lw=0.7, alpha=0.6,
                label=f"R omega measured, {WHEELS[k]}")
    ax.set_ylabel("speed (m/s)")
    ax.set_ylim(bottom=0.0)
    _legend_outside(ax)
    ax = axes[1]
    moving = trace.v > STOP_SPEED
    rel = np.where(moving, (trace.v_est - trace.v) / np.where(moving, trace.v, 1.0), np.nan)
    ax.plot(trace.t, 100.0 * rel, color="tab:orange", lw=1.0, label="(estimate - v) / v")
    ax.axhline(0.0, color="k", lw=0.6)
    for bound in (-2.0, 2.0):
        ax.axhline(bound, color="0.5", lw=0.6, ls=":")
    ax.set_ylabel("error (%)")
    _active_ylim(ax, trace, 100.0 * rel)
    _legend_outside(ax)
    ax = axes[2]
    true_accel = np.gradient(trace.v, trace.t) if len(trace.t) > 1 else trace.v * 0.0
    ax.plot(trace.t, true_accel, color="k", lw=1.2, label="true dv/dt")
    ax.plot(trace.t, trace.accel_est, color="tab:orange", lw=1.0, ls="--",
            label="ECU acceleration estimate")
    ax.set_ylabel("dv/dt (m/s^2)")
    ax.set_xlabel("time t (s)")
    _legend_outside(ax)
    fig.suptitle(f"Vehicle reference speed: estimate against truth: {_title_of(trace)}", fontsize=11)
    return _save(fig, path)


def plot_sensors(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """The sensor signals the ECU received: each wheel's edge-timed speed against its true speed,
    the accelerometer (LONG_ACCEL: bias, noise, pitch, grade) against dv/dt, SensorFault."""
    names = _surface_names(trace, surface_names)
    fig, axes = plt.subplots(4, 1, figsize=(10.0, 10.0), sharex=True,
                             gridspec_kw={"height_ratios": (1.3, 1.3, 1.3, 0.6)})
    for i, ax in enumerate(axes):
        _mark_segments(ax, trace, names, label=(i == 0))
        _mark_modes(ax, trace)
        _time_axis(ax, trace)
    for k in range(len(WHEELS)):
        ax = axes[k]
        ax.plot(trace.t, trace.omega[:, k], color="k", lw=1.2, label=f"true omega, {WHEELS[k]}")
        ax.plot(trace.t, trace.omega_meas[:, k], color=WHEEL_COLOURS[k], lw=0.8,
                drawstyle="steps-post", label=f"sensor (edge timing), {WHEELS[k]}")
        ax.set_ylabel(f"{WHEELS[k]}: omega (rad/s)")
        ax.set_ylim(bottom=0.0)
        _legend_outside(ax)
    ax = axes[2]
    true_accel = np.gradient(trace.v, trace.t) if len(trace.t) > 1 else trace.v * 0.0
    ax.plot(trace.t, trace.accel_meas, color="tab:green", lw=0.6, label="accelerometer (LONG_ACCEL)")
    ax.plot(trace.t, true_accel, color="k", lw=1.2, label="true dv/dt")
    ax.set_ylabel("acceleration (m/s^2)")
    _legend_outside(ax)
    ax = axes[3]
    ax.plot(trace.t, trace.sensor_fault, color="tab:red", lw=1.2, drawstyle="steps-post",
            label="ECU_DIAG.SensorFault")
    ax.set_yticks([0, 1, 2, 3, 4])
    ax.set_yticklabels(["none", "front", "rear", "both", "accel"], fontsize=7)
    ax.set_ylim(-0.3, 4.3)
    ax.set_xlabel("time t (s)")
    _legend_outside(ax)
    fig.suptitle(f"Sensor signals the ECU received: {_title_of(trace)}", fontsize=11)
    return _save(fig, path)


def has_onboard(trace) -> bool:
    """The trace carries the onboard estimator's y_m and s_hat (--reference onboard)."""
    return getattr(trace, "onboard_s_hat", None) is not None


def plot_onboard_slip(trace, path, surface_names: Sequence[str] | None = None) -> Path:
    """--reference onboard: the ECU's estimated optimal slip s_hat (and the y_m it tracks,
    with the dither) against the true optimum of the plant's current surface at the current
    speed, and the wheel slips, per wheel, while ABS is active."""
    names = _surface_names(trace, surface_names)
    fig, axes = plt.subplots(2, 1, figsize=(8.5, 6.5), sharex=True)
    active = trace.mode == 1
    for k, ax in enumerate(axes):
        _mark_segments(ax, trace, names, label=k == 0)
        ax.plot(trace.t, trace.slip[:, k], color="0.6", lw=0.7, label="wheel slip lambda")
        ax.plot(trace.t, trace.onboard_y_m[:, k], color=WHEEL_COLOURS[k], lw=0.7, alpha=0.6,
                label="y_m (with the dither)")
        ax.plot(trace.t, trace.onboard_s_hat[:, k], color=WHEEL_COLOURS[k], lw=1.8,
                label="estimated optimum s_hat")
        ax.plot(trace.t, trace.reference[:, k], color="k", ls="--", lw=1.4,
                label="true optimum (plant)")
        top = float(np.max(trace.onboard_y_m[active, k])) if active.any() else 0.4
        ax.set_ylim(0.0, max(0.1, 1.3 * max(top, float(np.max(trace.reference[active, k]))
                                            if active.any() else top)))
        ax.set_ylabel(f"slip, {WHEELS[k]} (-)")
        ax.legend(loc="upper right", fontsize=8)
        _time_axis(ax, trace)
    axes[-1].set_xlabel("time t (s)")
    axes[0].set_title("Onboard optimal-slip estimate against the true optimum", pad=18)
    return _save(fig, path)


def write_engineer(out_dir, trace, surface_names: Sequence[str] | None = None) -> list[Path]:
    """The figures beside Fig. 7 that the trace has data for, into out_dir (created)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_pressure_valves(trace, out / "fig7f_pressure_valves.png", surface_names),
             plot_start_zoom(trace, out / "fig7g_start_zoom.png")]
    if has_theta_norm(trace):
        paths.append(plot_adaptation(trace, out / "fig7h_adaptation.png", surface_names))
    if trace.meta.get("theta_final") is not None:
        paths.append(plot_rule_surface(trace, out / "fig7i_rule_surface.png"))
    if has_estimate(trace) and has_sensors(trace):
        paths.append(plot_reference_speed(trace, out / "fig7j_reference_speed.png", surface_names))
    if has_sensors(trace):
        paths.append(plot_sensors(trace, out / "fig7k_sensors.png", surface_names))
    if has_onboard(trace):
        paths.append(plot_onboard_slip(trace, out / "fig7l_onboard_slip.png", surface_names))
    return paths


# --------------------------------------------------------------------------- all


def write_all(out_dir, main_trace, comparison: dict,
              surface_names: Sequence[str] | None = None) -> list[Path]:
    """Write Fig. 5, 6, 7(a)-(e) and the figures beside Fig. 7 (write_engineer) into out_dir
    (created) and return their paths."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [plot_tyre_curves(out / "fig5_tyre.png", tyre=main_trace.meta.get("tyre", "paper")),
             plot_reference(main_trace, out / "fig6_reference.png", surface_names)]
    paths += plot_fig7(main_trace, out / "fig7", surface_names)
    paths.append(plot_distance_comparison(comparison, out / "fig7e_distance.png"))
    paths += write_engineer(out, main_trace, surface_names)
    return paths
