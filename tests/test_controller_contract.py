"""The controller contract (ecu/contract.py), held against every registered controller.

In the manner of opendbc's safety/tests/common.py: the tests are written once
in base classes, and one test class per registered controller (the built-ins,
installed plug-ins and the example of examples/pid-slip, registered here from
its source) inherits the ones its spec's declarations call for:

- every controller: valid outputs every period (duties 0..DUTY_FULL per channel,
  a known mode, de-energised valves outside ACTIVE) on a braking run and on
  boundary-dense garbage; FAILSAFE handling on lost inputs (a valid bit cleared:
  de-energised at once, FAILSAFE for an ABS, kept while the brake stays applied);
- `is_abs`: no wheel lock above the cut-off on each of its `abs_scenarios`
  (closed loop, table reference; every built-in ABS was measured on all eleven
  built-in scenarios: wheel_lock_s = 0);
- `allocation_free`: the period (the estimator and the step, as the node runs
  them) retains nothing and its peak does not grow with the number of steps
  (the approach of tests/test_firmware_alloc.py);
- `onboard_reference` / `has_theta`: the diagnostics the node reads exist.

The cycle here is the node's (ecu/node.py EcuNode.cycle): the controller's own
reference-speed estimator first, its implausibility verdict clearing the
wheel-speed bit, then the step.
"""
from __future__ import annotations

import gc
import sys
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from dbc.signals import message_signals
from ecu import registry
from ecu.calibration import DEFAULT_CALIBRATION
from ecu.contract import (ACTIVE, FAILSAFE, MODES, VALID_ACCEL, VALID_ALL, VALID_BRAKE_DEMAND,
                          VALID_REFERENCE, VALID_WHEEL_SPEED, Controller, ControllerInputs,
                          ControllerSpec, fault_reason, fixed_refspeed, raw_mode_limits,
                          raw_next_mode)
from ecu.firmware.output import EcuOutput
from ecu.firmware.qformat import DUTY_FULL, Q15
from plant.scenario import load_scenario
from tools.analysis.kpi import trace_kpis
from tools.harness.closedloop import RunConfig, run

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "pid-slip"
if str(EXAMPLE) not in sys.path:  # the example plug-in from its source, installed or not
    sys.path.insert(0, str(EXAMPLE))
import pid_slip  # noqa: E402 - after its path

CAL = DEFAULT_CALIBRATION
T = CAL.period
R = CAL.wheel_radius
N = CAL.channels
_WHEEL = message_signals("WHEEL_SPEEDS")
WHEEL = (_WHEEL["WheelSpeedFront"], _WHEEL["WheelSpeedRear"])
ACCEL = message_signals("LONG_ACCEL")["LongAccel"]
_REF = message_signals("REFERENCE_SLIP")
REF = (_REF["RefSlipFront"], _REF["RefSlipRear"])
DEMAND = message_signals("BRAKE_DEMAND")["BrakeDemand"]
MIN_DEMAND_RAW = DEMAND.to_raw_si(CAL.min_brake_demand)
WHEEL_MAX_RAW = 65535
FULL_DEMAND_RAW = DEMAND.to_raw_si(1.0)


class RawBangBang:
    """A fixed-point controller written on the contract's raw record alone, with no adapter:
    bang-bang on the slip in Q15, the firmware's estimator (its probe window honoured), the
    shared raw mode manager; allocation-free (ints, the record's lists rewritten)."""

    R_Q16 = round(CAL.wheel_radius * 65536)  # m in Q16: wheel 0.01 rad/s -> 0.01 m/s

    def __init__(self, cal, onboard: bool = False) -> None:
        self.cal = cal
        self.refspeed = fixed_refspeed(cal)
        self.limits = raw_mode_limits(cal)
        self.out = EcuOutput(cal.channels)
        self.channels = range(cal.channels)

    def step(self, inputs: ControllerInputs) -> EcuOutput:
        out = self.out
        mode = raw_next_mode(out.mode, inputs, self.limits)
        v = inputs.v_ref_raw
        probe = self.refspeed.probe_channel
        for ch in self.channels:
            circ = (inputs.wheel_raw[ch] * self.R_Q16) >> 16  # R omega, raw 0.01 m/s
            slip = ((v - circ) << 15) // v if v > 0 else 0  # (1) in Q15
            out.slip_q15[ch] = min(Q15, max(-Q15, slip))
            build = mode != ACTIVE or (ch != probe and slip < inputs.ref_raw[ch])
            out.duty_build[ch] = DUTY_FULL if build else 0
            out.duty_dump[ch] = 0 if build else DUTY_FULL
        out.mode, out.tick = mode, inputs.tick
        out.fault_reason = fault_reason(inputs.valid)
        return out

    def theta_si(self):
        return None

    def onboard_reference(self):
        return None


#: Registered here, as a plug-in would be: a fixed-point controller needs no adapter. No wheel
#: lock on all eleven built-in scenarios (measured); the suite holds it to two, to stay short.
RAW_SPEC = ControllerSpec("raw-bang-bang", "baseline", "fixed-point bang-bang (test controller)",
                          RawBangBang, allocation_free=True, abs_scenarios=("paper", "snow-ice"))


def _specs() -> list[ControllerSpec]:
    """Every registered controller, the example if it is not installed, and RAW_SPEC."""
    good, _ = registry.specs()
    if all(s.name != pid_slip.SPEC.name for s in good):
        good.append(pid_slip.SPEC)
    return good + [RAW_SPEC]


SPECS = _specs()


@pytest.fixture(scope="module", autouse=True)
def _registered():
    """The example (unless installed) and RAW_SPEC in the registry for the closed-loop runs,
    and out after."""
    added = [s for s in (pid_slip.SPEC, RAW_SPEC) if s.name not in registry.names()]
    for spec in added:
        registry.register(spec)
    yield
    for spec in added:
        registry.unregister(spec.name)


# --- input sequences (computed before any controller runs) ---------------------------------

def _inputs(v: float, omega, accel: float, ref: float, demand: float, valid: int = VALID_ALL,
            tick: int = 0) -> ControllerInputs:
    """One period's raw inputs from SI values."""
    inp = ControllerInputs(N)
    inp.tick = tick
    inp.wheel_raw = [min(WHEEL_MAX_RAW, max(0, s.to_raw_si(w))) for s, w in zip(WHEEL, omega)]
    inp.accel_raw = ACCEL.to_raw_si(accel)
    inp.ref_raw = [s.to_raw_si(ref) for s in REF]
    inp.demand_raw = DEMAND.to_raw_si(demand)
    inp.valid = valid
    return inp


def braking_run(periods: int, v0: float = 35.0, decel: float = 4.0, valid=None) -> list:
    """A car braking at `decel` from v0 with the wheels' slip swinging around the reference,
    locking and spinning now and then; `valid(k)` the valid bits of period k."""
    seq = []
    for k in range(periods):
        v = max(0.5, v0 - decel * k * T)
        if k % 97 == 0:
            slips = (1.0, 0.15)  # a locked front wheel
        elif k % 211 == 0:
            slips = (-0.3, 0.1)  # a front wheel faster than the car
        else:
            s = 0.15 + 0.12 * np.sin(2 * np.pi * k / 60)
            slips = (s, s * 0.9)
        omega = tuple(v * (1.0 - s) / R for s in slips)
        seq.append(_inputs(v, omega, -decel, 0.2, 1.0, VALID_ALL if valid is None else valid(k), k))
    return seq


def garbage(periods: int, seed: int = 7) -> list:
    """Boundary-dense raw inputs: the extremes of each signal often, anything in between."""
    rng = np.random.default_rng(seed)
    seq = []
    for k in range(periods):
        inp = ControllerInputs(N)
        inp.tick = k
        inp.wheel_raw = [int(rng.choice([0, 1, WHEEL_MAX_RAW - 1, WHEEL_MAX_RAW,
                                         rng.integers(0, 12000)])) for _ in range(N)]
        inp.accel_raw = int(rng.choice([-32768, 32767, 0, rng.integers(-15000, 5000)]))
        inp.ref_raw = [int(rng.choice([0, 32768, rng.integers(0, 32769)])) for _ in range(N)]
        inp.demand_raw = int(rng.choice([0, MIN_DEMAND_RAW, FULL_DEMAND_RAW,
                                         rng.integers(0, FULL_DEMAND_RAW + 1)]))
        inp.valid = int(rng.choice([VALID_ALL, VALID_ALL, VALID_ALL, rng.integers(0, 16)]))
        seq.append(inp)
    return seq


def cycle(ctrl: Controller, src: ControllerInputs, last_mode: int, inp: ControllerInputs):
    """One period as the ECU node runs it: `src` into the node's one record `inp`, the
    controller's estimator, then its step (the record is reused, as in the node: results
    written into the sequence's own records would be kept)."""
    inp.tick, inp.wheel_raw, inp.accel_raw = src.tick, src.wheel_raw, src.accel_raw
    inp.ref_raw, inp.demand_raw, inp.valid = src.ref_raw, src.demand_raw, src.valid
    est = ctrl.refspeed
    valid = inp.valid
    released = bool(valid & VALID_BRAKE_DEMAND) and inp.demand_raw < MIN_DEMAND_RAW
    est.step(inp.wheel_raw, inp.accel_raw, bool(valid & VALID_WHEEL_SPEED),
             bool(valid & VALID_ACCEL), last_mode == ACTIVE, released)
    if est.wheels_failed():
        inp.valid = valid & ~VALID_WHEEL_SPEED
    inp.v_ref_raw = est.v_ref_raw
    return ctrl.step(inp)


def run_sequence(ctrl: Controller, seq: list) -> list:
    """(mode, duty_build, duty_dump, fault_reason) of every period, copied out of the record."""
    out, mode, work = [], 0, ControllerInputs(N)
    for inp in seq:
        o = cycle(ctrl, inp, mode, work)
        mode = o.mode
        out.append((o.mode, list(o.duty_build), list(o.duty_dump), o.fault_reason))
    return out


def de_energised(row) -> bool:
    """Build valve open, dump valve closed on every channel: plain braking."""
    _, build, dump, _ = row
    return all(b == DUTY_FULL for b in build) and all(d == 0 for d in dump)


# --- the base classes ----------------------------------------------------------------------

class ControllerContract:
    """What every registered controller must do; a subclass sets SPEC."""

    SPEC: ControllerSpec

    def controller(self, onboard: bool = False) -> Controller:
        """A fresh controller of the spec, on the default calibration."""
        return self.SPEC.build(CAL, onboard)

    def test_it_is_a_controller(self):
        ctrl = self.controller()
        assert isinstance(ctrl, Controller)
        assert ctrl.cal.period == CAL.period and ctrl.cal.channels == N
        assert self.SPEC.kind in ("abs", "baseline")
        assert self.SPEC.description and "\n" not in self.SPEC.description

    def _check_rows(self, rows) -> None:
        for k, row in enumerate(rows):
            mode, build, dump, _ = row
            assert mode in MODES, f"period {k}: mode {mode!r}"
            assert len(build) == N and len(dump) == N
            for d in (*build, *dump):
                assert isinstance(d, int) and 0 <= d <= DUTY_FULL, f"period {k}: duty {d!r}"
            if mode != ACTIVE:
                assert de_energised(row), f"period {k}: mode {mode} with valves {build} {dump}"

    def test_valid_outputs_every_period_of_a_braking_run(self):
        rows = run_sequence(self.controller(), braking_run(1500))
        self._check_rows(rows)
        if self.SPEC.is_abs:  # the run did exercise the regulating paths
            assert sum(r[0] == ACTIVE for r in rows) > 1000
            assert any(not de_energised(r) for r in rows)

    def test_valid_outputs_every_period_on_boundary_inputs(self):
        self._check_rows(run_sequence(self.controller(), garbage(3000)))

    @pytest.mark.parametrize("bit", (VALID_WHEEL_SPEED, VALID_ACCEL, VALID_REFERENCE,
                                     VALID_BRAKE_DEMAND))
    def test_lost_input_hands_back_to_plain_braking(self, bit: int):
        lost_from, back_from = 400, 500  # periods: regulating, then the input lost, then back
        seq = braking_run(700, valid=lambda k: VALID_ALL & ~bit if lost_from <= k < back_from
                          else VALID_ALL)
        rows = run_sequence(self.controller(), seq)
        if self.SPEC.is_abs:
            assert rows[lost_from - 1][0] == ACTIVE
        for k in range(lost_from, back_from):
            assert de_energised(rows[k]), f"period {k}: valves not de-energised"
            if self.SPEC.is_abs:
                assert rows[k][0] == FAILSAFE, f"period {k}: mode {rows[k][0]}"
                assert rows[k][3] != 0, f"period {k}: no fault reason"
        # the input back while the brake stays applied: no re-arming in this application
        assert all(rows[k][0] != ACTIVE for k in range(back_from, len(rows)))


class AbsContract:
    """An ABS (spec.is_abs): no wheel lock above the cut-off on each declared scenario."""

    def test_declares_its_scenarios(self):
        assert self.SPEC.abs_scenarios, "an ABS names the scenarios it keeps the wheels unlocked on"

    def test_no_wheel_lock_above_the_cutoff(self, abs_scenario: str):
        spec = self.SPEC
        cfg = RunConfig(load_scenario(abs_scenario, "paper"), spec.family, "table", spec.variant or "fixed")
        trace = run(cfg)
        k = trace_kpis(trace)
        assert trace.stopped
        assert k["wheel_lock_s"] == 0.0, f"{spec.name} locks a wheel on {abs_scenario}"


class AllocationFreeContract:
    """spec.allocation_free: the period allocates nothing it keeps, and its peak is the same
    over a few hundred and a few thousand periods (tests/test_firmware_alloc.py's measure)."""

    WARMUP, PREROLL = 300, 200
    RETAINED_SLACK = 1024  # bytes: Python ints of the state a little bigger or smaller
    # bytes a period may allocate and free again: the firmware measured 912 (numpy scalars and
    # ints); the float ODAFNC's tuples and arrays of a period come to 3.5 kB
    PEAK_LIMIT = 2048

    def _measure(self, steps: int) -> tuple[int, int]:
        ctrl = self.controller()
        seq = braking_run(self.WARMUP + self.PREROLL + steps, v0=40.0, decel=2.0)
        warm, pre, measured = (seq[:self.WARMUP], seq[self.WARMUP:self.WARMUP + self.PREROLL],
                               seq[self.WARMUP + self.PREROLL:])
        mode, work = 0, ControllerInputs(N)
        for inp in warm:
            mode = cycle(ctrl, inp, mode, work).mode
        gc.disable()
        tracemalloc.start()
        try:
            for inp in pre:
                mode = cycle(ctrl, inp, mode, work).mode
            before, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            for inp in measured:
                mode = cycle(ctrl, inp, mode, work).mode
            after, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
            gc.enable()
        assert mode == ACTIVE  # measured while regulating
        return after - before, peak - before

    def test_the_period_allocates_nothing(self):
        retained_short, peak_short = self._measure(300)
        retained_long, peak_long = self._measure(3000)
        assert retained_short < self.RETAINED_SLACK and retained_long < self.RETAINED_SLACK
        assert peak_long < self.PEAK_LIMIT
        assert abs(peak_long - peak_short) < self.RETAINED_SLACK


class OnboardContract:
    """spec.onboard_reference: the onboard estimator's (y_m, s_hat) per channel after a step."""

    def test_onboard_reference_per_channel(self):
        ctrl = self.controller(onboard=True)
        run_sequence(ctrl, braking_run(50))
        y_m, s_hat = ctrl.onboard_reference()
        assert len(y_m) == N and len(s_hat) == N
        assert all(0.0 <= y <= 1.0 for y in (*y_m, *s_hat))


class ThetaContract:
    """spec.has_theta: the rule weights per channel, in Pa/s."""

    def test_theta_per_channel(self):
        theta = self.controller().theta_si()
        assert len(theta) == N and all(len(row) > 0 for row in theta)
        assert all(isinstance(x, float) for row in theta for x in row)


def _test_class(spec: ControllerSpec) -> type:
    """The test class of one spec: the base tests and those its declarations call for."""
    bases = [ControllerContract]
    if spec.is_abs:
        bases.append(AbsContract)
    if spec.allocation_free:
        bases.append(AllocationFreeContract)
    if spec.onboard_reference:
        bases.append(OnboardContract)
    if spec.has_theta:
        bases.append(ThetaContract)
    name = "TestContract_" + "".join(c if c.isalnum() else "_" for c in spec.name)
    return type(name, tuple(bases), {"SPEC": spec})


for _spec in SPECS:
    _cls = _test_class(_spec)
    globals()[_cls.__name__] = _cls


def pytest_generate_tests(metafunc):
    """abs_scenario: each scenario the class's controller declares."""
    if "abs_scenario" in metafunc.fixturenames:
        metafunc.parametrize("abs_scenario", metafunc.cls.SPEC.abs_scenarios)


def test_every_registered_controller_has_a_test_class():
    names = {cls.SPEC.name for cls in globals().values()
             if isinstance(cls, type) and issubclass(cls, ControllerContract) and hasattr(cls, "SPEC")}
    assert names >= set(registry.names()) | {"pid-slip"}


def test_the_suite_catches_an_allocating_controller():
    """The float ODAFNC (tuples, arrays and dataclasses every period), declared allocation-free,
    fails the allocation test."""
    spec = registry.spec("float")
    test = _test_class(ControllerSpec(spec.name, spec.kind, spec.description, spec.factory,
                                      allocation_free=True))()
    with pytest.raises(AssertionError):
        test.test_the_period_allocates_nothing()


def test_the_suite_catches_a_controller_that_breaks_the_contract():
    """A controller that keeps regulating on lost inputs fails the FAILSAFE test."""
    class Stubborn:
        def __init__(self, cal, onboard=False):
            self.inner = registry.spec("bang-bang").build(cal)
            self.cal, self.refspeed = cal, self.inner.refspeed

        def step(self, inputs):
            inputs.valid = VALID_ALL  # ignores the lost input
            return self.inner.step(inputs)

        def theta_si(self):
            return None

        def onboard_reference(self):
            return None

    spec = ControllerSpec("stubborn", "abs", "ignores lost inputs", Stubborn)
    test = _test_class(spec)()
    with pytest.raises(AssertionError):
        test.test_lost_input_hands_back_to_plain_braking(VALID_BRAKE_DEMAND)
