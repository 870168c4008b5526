"""The half car on a realistic tyre and modulator: what a production car has, not the paper.

The same car as plant/model.py's Plant (wheels dbc.wheels.HALF, load transfer (8)-(9),
vehicle (10), wheel dynamics (15), the road under each wheel's contact point, valves with
dead times) with three parts a production car has instead of the paper's:

* the tyre is a plant/tyres.py model bound to each surface (the Magic Formula with its load
  dependence, or the paper's Dugoff), and its force follows a transient slip s_t with a
  relaxation length sigma (Pacejka, 3rd ed., ch. 7), written without dividing by v so
  that it holds down to standstill:

      sigma ds_t/dt = (v - omega R) - |v| s_t          (= |v| (s - s_t) for v > 0)

* the normal loads solve (8) with forces that depend on the load: F_i = F(s_t,i, N_i) is
  not N_i times a ratio of the slip alone, so (8) is solved numerically (`_loads`);
* the modulator is plant/modulator.py's: orifice flows into each caliper's P-V curve, a
  low-pressure accumulator of finite volume that one return pump empties, and a check valve
  across each inlet. The pressures and the accumulator are integrated with the wheels.

Within a period the valve phases (with their dead times) and the road's surface changes
split the period into intervals, as in Plant; each interval is integrated with classic RK4
on (x, v, omega, s_t, P per wheel, accumulator volume), substeps at most `max_substep`
(the tyre's relaxation keeps the wheel's mode bounded at low speed, about 30 Hz, so the
substep need not shrink there), and shorter where the modulator's pressure mode is faster
than one over it (large orifices on a stiff caliper: `_stable_substep`). A pure step: it
never reads a clock.
"""
from __future__ import annotations

import math

from plant import hydraulics
from plant.model import SLIP_SPEED_FLOOR, Plant, slip_of
from plant.modulator import LAMINAR_PRESSURE, caliper_stiffness, orifice_flow
from plant.params import DEFAULT_PARAMS, VehicleParams
from plant.road import Road
from plant.tyres import DugoffPaper, TyreModel
from plant.vehicle import PlantInputs, PlantOutputs, PlantState

_OPEN_INLET = (hydraulics.BUILD, hydraulics.BOTH)
_OPEN_OUTLET = (hydraulics.DUMP, hydraulics.BOTH)
#: N m: (8)'s residual the load solve stops at, and the most secant steps it takes
_RESIDUAL, _SECANT_STEPS = 1.0e-6, 6


class RealisticPlant(Plant):
    """The half car with a tyre model and relaxation per wheel and the modulator of
    plant/modulator.py; a plant.vehicle.VehicleModel like Plant."""

    def __init__(self, road: Road, params: VehicleParams = DEFAULT_PARAMS,
                 period: float = 0.005, max_substep: float = 0.0005) -> None:
        if params.hydraulics != "modulator":
            raise ValueError(f"RealisticPlant needs hydraulics = 'modulator', got "
                             f"{params.hydraulics!r} (plant/model.py Plant is the paper's)")
        if not params.relaxation_length >= 0.0:
            raise ValueError(f"relaxation_length = {params.relaxation_length} m must be >= 0")
        super().__init__(road, params, period, max_substep, specialised=False)
        n = len(self.wheels)
        p = params
        self._c_in = p.inlet_flow_coefficient * p.inlet_flow_scale
        self._c_out = p.outlet_flow_coefficient * p.outlet_flow_scale
        # per wheel (V_gap, P_gap, C): the front caliper's curve, the rear's scaled
        scale = (1.0,) + (p.rear_caliper_ratio,) * (n - 1)
        self._calipers = tuple((p.caliper_gap_volume * r, p.caliper_gap_pressure,
                                p.caliper_compliance * r) for r in scale)
        self.max_substep = min(max_substep, self._stable_substep())
        self._sigma = p.relaxation_length
        self._tyres: dict = {}  # Surface -> its TyreModel

    def _stable_substep(self) -> float:
        """s: the longest RK4 substep that keeps the fastest pressure mode within h lambda <= 1
        (accurate; RK4 is stable to 2.8). lambda is largest where an open valve's pressure
        difference vanishes (the laminar slope K / sqrt(dp_lam)) on the stiffest caliper
        (dP/dV <= 1 / C): K / (sqrt(dp_lam) C). The compact car's is 530 1/s (its outlet on the
        rear caliper: h lambda 0.26 at 0.5 ms, so its substep stays max_substep); a larger
        orifice or a stiffer or smaller caliper raises it."""
        stiffest = min(c for _, _, c in self._calipers)
        if stiffest <= 0.0:
            return math.inf
        return math.sqrt(LAMINAR_PRESSURE) * stiffest / max(self._c_in, self._c_out, 1e-300)

    def initial_state(self, v0: float) -> PlantState:
        """Free-rolling wheels at v0, brakes released, no transient slip, accumulator empty."""
        s = super().initial_state(v0)
        return PlantState(s.t, s.x, s.v, s.omega, s.pressure, (), (0.0,) * len(self.wheels),
                          0.0)

    # -- forces -----------------------------------------------------------
    def tyre(self, surface) -> TyreModel:
        """The tyre model on this road surface: its own (Magic Formula), or the paper's."""
        model = self._tyres.get(surface)
        if model is None:
            model = surface.model if surface.model is not None else DugoffPaper(surface)
            kind = "paper" if isinstance(model, DugoffPaper) else "magic-formula"
            if kind != self.params.tyre:  # the reference slip reads the surface's own curve
                raise ValueError(f"surface {surface.name!r} is the {kind} tyre's, the car's "
                                 f"is {self.params.tyre!r} (plant/tyres.py ROAD_SURFACES)")
            self._tyres[surface] = model
        return model

    def _loads(self, tyres, v: float, slips):
        """(8)-(10) with load-dependent forces: (normal forces, longitudinal forces, accel).

        (8), N_f L = W/2 b_r + h (F_f(N_f) + F_r(W/2 - N_f)), is solved for N_f by one step
        that takes each F_i / N_i as fixed (exact for the Dugoff tyre, whose ratio does not
        depend on the load) and then secant steps on the residual, to under 1e-6 N m."""
        hw, b_r, cg, wb = self._half_weight, self._b_r, self._cg, self._wheelbase
        t_f, t_r = tyres
        s_f, s_r = slips

        def residual(n_f):
            f_f, f_r = t_f.longitudinal_force(s_f, v, n_f), t_r.longitudinal_force(s_r, v, hw - n_f)
            return n_f * wb - hw * b_r - cg * (f_f + f_r), f_f, f_r

        n0 = hw * b_r / wb
        g0, f_f, f_r = residual(n0)
        n_r = hw - n0
        phi_f = f_f / n0 if n0 > 0.0 else 0.0
        phi_r = f_r / n_r if n_r > 0.0 else 0.0
        n_f = hw * (b_r + cg * phi_r) / (wb - cg * (phi_f - phi_r))  # (8) with the ratios held
        g1, f_f, f_r = residual(n_f)
        for _ in range(_SECANT_STEPS):
            if abs(g1) < _RESIDUAL or g1 == g0:
                break
            n0, g0, n_f = n_f, g1, n_f - g1 * (n_f - n0) / (g1 - g0)
            g1, f_f, f_r = residual(n_f)
        accel = self._accel_per_force * (f_f + f_r) - self._grade_accel
        return (n_f, hw - n_f), (f_f, f_r), accel

    def _forces(self, surfs, v: float, slips):
        """(normal forces, longitudinal forces, acceleration) with surfs[i] under wheel i, the
        tyres at `slips` (their transient slips; the prescribed ones for a bound)."""
        return self._loads(tuple(self.tyre(s) for s in surfs), v, slips)

    def _tyre_slips(self, state: PlantState):
        """The slips the tyres' forces follow: the transient ones, or the wheels' own."""
        if self._sigma > 0.0 and state.tyre_slip:
            return state.tyre_slip
        r = self._radius
        return tuple(slip_of(state.v, w, r) for w in state.omega)

    # -- step -------------------------------------------------------------
    def step(self, state: PlantState, inputs: PlantInputs) -> tuple[PlantState, PlantOutputs]:
        """Advance one PWM period; event-exact in the valve switching instants. A wheel with a
        prescribed pressure (PlantInputs.prescribed_pressure) starts the period at it and holds
        it, its valves not integrated; one with a prescribed slip follows that slip."""
        T = self.period
        supply, history, commands, pressure = self._period_start(state, inputs)
        fixed = inputs.prescribed_slip
        n = len(self.wheels)
        set_pressure = inputs.prescribed_pressure or (None,) * n
        if fixed is not None and None not in fixed:
            new, _ = self._step_prescribed(state, fixed, commands, pressure)
            new = PlantState(new.t, new.x, new.v, new.omega, new.pressure, new.commands,
                             tuple(fixed), state.accumulator)
            return new, self.outputs(new)
        if fixed is not None and all(s is None for s in fixed):
            fixed = None
        fixed = (None,) * n if fixed is None else tuple(fixed)
        held = tuple(s is not None or q is not None for s, q in zip(fixed, set_pressure))
        t0, x0, v0 = state.t, state.x, state.v
        offsets = self.contact_offsets
        changes = self.road.changes(t0, T, self.contacts(x0), v0)
        y = [state.x, state.v, *state.omega, *self._tyre_slips(state), *pressure,
             state.accumulator]
        for span, mid, phases in self._intervals(history, changes):
            at_mid = x0 + v0 * mid
            surfs = self.road.surfaces_under(t0 + mid, tuple(at_mid + o for o in offsets))
            rhs = self._rhs_of(tuple(self.tyre(s) for s in surfs), phases, supply, fixed, held)
            n_sub = max(1, math.ceil(span / self.max_substep - 1e-9))
            h = span / n_sub
            for _ in range(n_sub):
                y = self._clamped(_rk4_step(rhs, y, h))
        r = self._radius
        omega = tuple(w if s is None else y[1] * (1.0 - s) / r
                      for w, s in zip(y[2:2 + n], fixed))
        tyre_slip = tuple(st if s is None else s for st, s in zip(y[2 + n:2 + 2 * n], fixed))
        new = PlantState(t0 + T, y[0], y[1], omega, tuple(y[2 + 2 * n:2 + 3 * n]), commands,
                         tyre_slip if self._sigma > 0.0 else (0.0,) * n, y[-1])
        return new, self.outputs(new)

    def _clamped(self, y: list) -> list:
        """The state after a substep within its physical range: no negative speed or wheel
        speed, no negative pressure, the accumulator between empty and full."""
        n = len(self.wheels)
        if y[1] < 0.0:
            y[1] = 0.0
        for i in range(2, 2 + n):
            if y[i] < 0.0:
                y[i] = 0.0
        for i in range(2 + 2 * n, 2 + 3 * n):
            if y[i] < 0.0:
                y[i] = 0.0
        y[-1] = min(max(y[-1], 0.0), self.params.accumulator_volume)
        return y

    def _rhs_of(self, tyres, phases, supply: float, fixed, held):
        """rhs(y) -> dy/dt over one interval: these tyres, valve phases and master-cylinder
        pressure; a wheel with a prescribed slip (`fixed`) is held there; a `held` wheel's
        pressure is held (a prescribed slip or pressure)."""
        n = len(self.wheels)
        r, inertia, sigma = self._radius, self._inertia, self._sigma
        gains, p_rel = self._brake_gains, self._release
        c_in, c_out, calipers = self._c_in, self._c_out, self._calipers
        p_acc, v_full = self._res, self.params.accumulator_volume
        pump = self.params.pump_flow
        inlet = tuple(ph in _OPEN_INLET for ph in phases)
        outlet = tuple(ph in _OPEN_OUTLET for ph in phases)
        loads = self._loads
        wheels = range(n)

        def rhs(y):
            v = y[1]
            omega, slips, pressure = y[2:2 + n], y[2 + n:2 + 2 * n], y[2 + 2 * n:2 + 3 * n]
            v_slip = v if v > SLIP_SPEED_FLOOR else SLIP_SPEED_FLOOR
            seen = tuple(
                fixed[i] if fixed[i] is not None
                else slips[i] if sigma > 0.0 else 1.0 - r * omega[i] / v_slip for i in wheels)
            _, force, accel = loads(tyres, v, seen)
            d_omega, d_slip, d_p = [0.0] * n, [0.0] * n, [0.0] * n
            room = y[-1] < v_full
            dumped = 0.0
            for i in wheels:
                if fixed[i] is not None:
                    continue
                p = pressure[i]
                # (15): I dw/dt = F_x R - K_b max(P - P_release, 0)
                torque = gains[i] * (p - p_rel) if p > p_rel else 0.0
                d_omega[i] = (force[i] * r - torque) / inertia
                if sigma > 0.0:
                    d_slip[i] = ((v - omega[i] * r) - abs(v) * slips[i]) / sigma
                if held[i]:
                    continue
                # the inlet both ways while open; closed, its check valve only back to the master
                q = (orifice_flow(c_in, supply - p) if inlet[i]
                     else orifice_flow(c_in, supply - p) if p > supply else 0.0)
                if outlet[i] and room and p > p_acc:
                    out = orifice_flow(c_out, p - p_acc)
                    q -= out
                    dumped += out
                d_p[i] = q * caliper_stiffness(p, *calipers[i])
            d_acc = dumped - (pump if y[-1] > 0.0 else 0.0)
            return [v, 0.0 if v <= 0.0 else accel, *d_omega, *d_slip, *d_p, d_acc]

        return rhs

    def outputs(self, s: PlantState) -> PlantOutputs:
        """Derived signals for a state: the wheels' slips (1), the tyres' forces at theirs."""
        r = self.params.wheel_radius
        lam = tuple(slip_of(s.v, w, r) for w in s.omega)
        contacts = self.contacts(s.x)
        surfs = self.road.surfaces_under(s.t, contacts)
        normal, long_force, accel = self._forces(surfs, s.v, self._tyre_slips(s))
        return PlantOutputs(s.t, s.x, s.v, accel, s.omega, s.pressure, lam, normal, long_force,
                            self.road.indices_under(s.t, contacts)[0])


def _rk4_step(rhs, y: list, h: float) -> list:
    """One classic RK4 step of length h on the flat state y."""
    k1 = rhs(y)
    k2 = rhs([a + 0.5 * h * b for a, b in zip(y, k1)])
    k3 = rhs([a + 0.5 * h * b for a, b in zip(y, k2)])
    k4 = rhs([a + h * b for a, b in zip(y, k3)])
    return [a + h * (b1 + 2.0 * b2 + 2.0 * b3 + b4) / 6.0
            for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4)]


def make_plant(road: Road, params: VehicleParams = DEFAULT_PARAMS, period: float = 0.005,
               max_substep: float = 0.0005) -> Plant:
    """The plant of a car: the paper's Plant for its tyre and eq. (11), RealisticPlant for a
    car with a modulator (plant/params.py `hydraulics`)."""
    if params.hydraulics == "modulator":
        return RealisticPlant(road, params, period, max_substep)
    if params.hydraulics != "paper":
        raise ValueError(f"unknown hydraulics {params.hydraulics!r} (paper, modulator)")
    if params.tyre != "paper" or params.relaxation_length != 0.0:
        raise ValueError("a tyre other than the paper's, or a relaxation length, needs the "
                         "modulator's plant (hydraulics = 'modulator')")
    return Plant(road, params, period, max_substep)
