"""The controller contract: what an ECU controller gets each period, what it gives back.

Every controller the ECU node runs (ecu/node.py) implements `Controller`:

- it is built by its `ControllerSpec.factory(cal, onboard)` from the ECU's
  calibration (`cal`, an ecu/calibration.py OdafncCalibration; its `period` is
  the controller's period, its `channels` the number of brake channels);
- it owns its reference-speed estimator `refspeed` (the firmware's
  ecu/firmware/refspeed.py RefSpeed, or `FloatRefSpeedRaw` around the float
  twin): the node steps it first in every cycle, takes its plausibility verdict
  (a wheel-speed sensor found implausible clears VALID_WHEEL_SPEED) and sends
  its estimate in ECU_REFSPEED; the controller reads its probe window from it;
- `step(inputs)` gets one `ControllerInputs` (the validated inputs as raw DBC
  integers, one valid bit per input, the estimate, the tick) and returns the
  firmware's raw record `EcuOutput` (ecu/firmware/output.py): per channel the
  valve duties 0..DUTY_FULL, the mode (STANDBY, ACTIVE, FAILSAFE) and the
  diagnostics in their Q formats. With a valid bit cleared it must hand back to
  plain braking: mode FAILSAFE (or STANDBY), build open, dump closed;
- `theta_si()` and `onboard_reference()` are the ODAFNC's diagnostics (None
  for a controller without them).

The spec declares what the contract suite (tests/test_controller_contract.py)
then holds the controller to: `is_abs` (no wheel lock above the cut-off on
its `abs_scenarios`), `allocation_free` (step allocates nothing),
`onboard_reference` (it can estimate its own reference slip, `--reference
onboard`) and `has_theta` (it has the ODAFNC's rule weights).

A fixed-point controller implements `step` on the raw record directly (and
owns a firmware RefSpeed: `fixed_refspeed`); a float one is written in SI units
(`EcuInputs` -> `EcuOutputs`) and put behind the contract by `FloatController`,
which decodes the inputs by the DBC's scales and quantises its outputs once.
Controllers outside this repository declare their spec under the entry-point
group `ENTRY_POINT_GROUP` (ecu/registry.py).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol, runtime_checkable

from dbc.signals import message_signals
from dbc.wheels import HALF, signal_names
from ecu.calibration import BAR
from ecu.firmware import mode as fw_modes
from ecu.firmware.output import EcuOutput
from ecu.firmware.qformat import DUTY_FULL, Q8, Q15
from ecu.firmware.refspeed import RefSpeed
from ecu.floatref import mode as float_modes
from ecu.floatref.refspeed import FloatRefSpeed
from ecu.floatref.slip import slips
from ecu.calibration.refspeed import from_odafnc
from ecu.firmware.calibration_q import derive_refspeed

#: The entry-point group an installed package declares its controllers under (name = ControllerSpec).
ENTRY_POINT_GROUP = "virtual_abs_ecu.controllers"
#: What a registered ECU controller is: a slip-regulating ABS, or a comparison baseline.
KINDS = ("abs", "baseline")
#: The modes a controller may return (ECU_DIAG.Mode); outside ACTIVE the valves are de-energised.
STANDBY, ACTIVE, FAILSAFE = fw_modes.STANDBY, fw_modes.ACTIVE, fw_modes.FAILSAFE
MODES = (STANDBY, ACTIVE, FAILSAFE)
#: The valid bits of ControllerInputs.valid, one per input; VALID_ALL: every input valid.
VALID_WHEEL_SPEED, VALID_ACCEL = fw_modes.VALID_WHEEL_SPEED, fw_modes.VALID_ACCEL
VALID_REFERENCE, VALID_BRAKE_DEMAND = fw_modes.VALID_REFERENCE, fw_modes.VALID_BRAKE_DEMAND
VALID_ALL = fw_modes.VALID_ALL


class ControllerInputs:
    """One period's inputs, as the ECU node hands them to `Controller.step` (made once, rewritten).

    | field      | source                                 | format                         |
    |------------|----------------------------------------|--------------------------------|
    | tick       | the node's cycle count                 | int                            |
    | wheel_raw  | WHEEL_SPEEDS, per channel              | raw DBC integers               |
    | accel_raw  | LONG_ACCEL.LongAccel                   | raw DBC integer                |
    | v_ref_raw  | the controller's `refspeed` estimate   | raw 0.01 m/s (ECU_REFSPEED)    |
    | ref_raw    | REFERENCE_SLIP, per channel (0 onboard)| raw DBC integers               |
    | demand_raw | BRAKE_DEMAND.BrakeDemand               | raw DBC integer                |
    | valid      | one bit per input (VALID_* of mode.py) | VALID_ALL when all are valid   |
    """

    __slots__ = ("tick", "wheel_raw", "accel_raw", "v_ref_raw", "ref_raw", "demand_raw", "valid")

    def __init__(self, channels: int) -> None:
        self.tick = 0
        self.wheel_raw = [0] * channels
        self.accel_raw = 0
        self.v_ref_raw = 0
        self.ref_raw = [0] * channels
        self.demand_raw = 0
        self.valid = 0


class RefSpeedEstimator(Protocol):
    """The reference-speed estimator a controller owns (ecu/firmware/refspeed.py's interface)."""

    v_ref_raw: int  # raw 0.01 m/s
    accel_raw: int  # raw 0.001 m/s^2, < 0 braking
    fault: int  # ECU_DIAG.SensorFault
    probe_channel: int  # the wheel released for the probe window, -1: none
    valid: bool  # ECU_REFSPEED.VehicleSpeedValid: the estimate is supported (refspeed.py)

    def step(self, wheel_raw, accel_raw: int, wheel_valid: bool, accel_valid: bool,
             regulating: bool = True, released: bool = False) -> int:
        """One period; the estimate in raw 0.01 m/s."""

    def wheels_failed(self) -> bool:
        """True once a wheel-speed sensor has been found implausible (latched)."""


@runtime_checkable
class Controller(Protocol):
    """An ECU controller: raw inputs in, the firmware's raw record out, once per period."""

    cal: object  # the OdafncCalibration it was built from (period, channels, cut-off)
    refspeed: RefSpeedEstimator

    def step(self, inputs: ControllerInputs) -> EcuOutput:
        """One period; the (reused) raw record."""

    def theta_si(self) -> list | None:
        """The rule weights theta per channel (Pa/s), None without them."""

    def onboard_reference(self) -> tuple | None:
        """(y_m, s_hat) per channel of an onboard optimal-slip estimator, None without one."""


@dataclass(frozen=True)
class ControllerSpec:
    """A registered controller: its name, what it is, how it is built, what it declares.

    `family` is the `--controller` name it answers to (its own name unless several
    implementations share one, told apart by `variant`, the `--ecu` value: the
    ODAFNC's `fixed` and `float`). `abs_scenarios`: the built-in scenarios on which an
    ABS keeps every wheel unlocked above the cut-off (the contract suite runs them)."""

    name: str
    kind: str
    description: str
    factory: Callable[..., Controller]  # (cal, onboard: bool) -> Controller
    is_abs: bool = True
    allocation_free: bool = False
    onboard_reference: bool = False
    has_theta: bool = False
    family: str = ""
    variant: str = ""
    abs_scenarios: tuple[str, ...] = ("paper",)

    def __post_init__(self) -> None:
        if not self.family:
            object.__setattr__(self, "family", self.name)

    def build(self, cal, onboard: bool = False) -> Controller:
        """The controller for calibration `cal` (`onboard`: its own reference slip)."""
        return self.factory(cal, onboard and self.onboard_reference)


def contract_problem(obj) -> str | None:
    """Why `obj` is not a usable ControllerSpec, or None."""
    if not isinstance(obj, ControllerSpec):
        return f"is a {type(obj).__name__}, not an ecu.contract.ControllerSpec"
    if obj.kind not in KINDS:
        return f"kind {obj.kind!r} is not one of {', '.join(KINDS)}"
    if not callable(obj.factory):
        return "its factory is not callable"
    return None


# --- float controllers behind the contract ------------------------------------------------

@dataclass
class EcuInputs:
    """One cycle's inputs in SI units (what the frames carry, decoded): a float controller's."""

    wheel_speed: tuple[float, ...]  # rad/s per channel
    vehicle_speed: float  # m/s
    reference_slip: tuple[float, ...]  # y_m per channel
    brake_demand: float  # 0..1 of the full supply pressure
    inputs_valid: bool = True
    vehicle_decel: float = 0.0  # m/s^2, > 0 braking: the reference-speed estimator's (onboard y_m)


@dataclass
class EcuOutputs:
    """One cycle's outputs: the firmware EcuOutput's fields in SI units, per channel.

    fault_reason is not here: the float controllers see one valid flag, not the
    firmware's per-input bits; `FloatController` fills it in when it quantises."""

    duty_build: tuple[float, ...]  # 0..1 of the period
    duty_dump: tuple[float, ...]
    mode: int
    slip: tuple[float, ...]  # lambda of (1)
    u: tuple[float, ...]  # Pa/s
    theta_norm: tuple[float, ...]  # Pa/s
    observer_error: tuple[float, ...]  # e_tilde_1
    p_hat: tuple[float, ...]  # Pa


def next_mode(mode: int, inputs: EcuInputs, cal) -> int:
    """The mode manager every built-in controller shares, for a float controller: FAILSAFE on an
    invalid input (kept until the brake is released), ACTIVE while braking above the cut-off
    (re-armed above cut-off + hysteresis), STANDBY otherwise (ecu/floatref/mode.py)."""
    return float_modes.next_mode(mode, inputs.inputs_valid,
                                 inputs.brake_demand >= cal.min_brake_demand,
                                 inputs.vehicle_speed, cal.cutoff_speed, cal.cutoff_hysteresis)


def wheel_slips(inputs: EcuInputs, cal) -> tuple[float, ...]:
    """The slip lambda of (1) per channel, from the wheel speeds and the reference speed."""
    return slips(inputs.wheel_speed, inputs.vehicle_speed, cal.wheel_radius)


def _q(x: float, one: int) -> int:
    """x in units of 1/one, rounded (the float controllers' one quantisation)."""
    return round(x * one)


def quantise(out: EcuOutputs, rec: EcuOutput, fault_reason: int) -> EcuOutput:
    """A float controller's EcuOutputs (SI) into the firmware's raw record `rec`, once."""
    for ch in range(len(rec.duty_build)):
        rec.duty_build[ch] = min(DUTY_FULL, max(0, _q(out.duty_build[ch], DUTY_FULL)))
        rec.duty_dump[ch] = min(DUTY_FULL, max(0, _q(out.duty_dump[ch], DUTY_FULL)))
        rec.slip_q15[ch] = _q(out.slip[ch], Q15)
        rec.u_q8[ch] = _q(out.u[ch] / BAR, Q8)
        rec.theta_norm_q8[ch] = _q(out.theta_norm[ch] / BAR, Q8)
        rec.observer_error_q15[ch] = _q(out.observer_error[ch], Q15)
        rec.p_hat_q8[ch] = _q(out.p_hat[ch] / BAR, Q8)
    rec.mode = out.mode
    rec.fault_reason = fault_reason
    return rec


class FloatRefSpeedRaw:
    """The float reference-speed estimator (ecu/floatref/refspeed.py) behind the firmware's raw
    interface: raw inputs decoded by the DBC's scales, the estimate rounded to raw once.
    `probe`: False for a controller that cannot release a wheel for the probe window."""

    def __init__(self, cal, probe: bool = True) -> None:
        self.est = FloatRefSpeed(from_odafnc(cal), cal.channels)
        self.est.probe_enabled = probe
        wheel = message_signals("WHEEL_SPEEDS")
        self._wheel = tuple(wheel[name] for name in signal_names("WheelSpeed", HALF))
        self._accel = message_signals("LONG_ACCEL")["LongAccel"]
        self._speed = message_signals("ECU_REFSPEED")["VehicleSpeedEstimate"]
        self._accel_est = message_signals("ECU_REFSPEED")["AccelEstimate"]
        self.v_ref_raw = self.accel_raw = self.decel_raw = self.fault = 0
        self.valid = False

    @property
    def probe_channel(self) -> int:
        """The wheel the estimator's probe window releases now, -1: none."""
        return self.est.probe_channel

    def step(self, wheel_raw, accel_raw: int, wheel_valid: bool, accel_valid: bool,
             regulating: bool = True, released: bool = False) -> int:
        """One period; the estimate in raw 0.01 m/s."""
        e = self.est
        e.step(tuple(s.to_phys(w) for s, w in zip(self._wheel, wheel_raw)),
               self._accel.to_phys(accel_raw), wheel_valid, accel_valid, accel_raw, regulating,
               released)
        self.v_ref_raw = self._speed.to_raw(e.v_ref)
        self.accel_raw = self._accel_est.to_raw(e.accel_hat)
        self.decel_raw = -self.accel_raw
        self.fault = e.fault
        self.valid = e.valid
        return self.v_ref_raw

    def wheels_failed(self) -> bool:
        """True once a wheel-speed sensor has been found implausible (latched)."""
        return self.est.wheels_failed()


class FloatController:
    """A float (SI) controller behind the contract: `ctrl.step(EcuInputs) -> EcuOutputs`, with
    the inputs decoded by the DBC's scales and the outputs quantised once into the raw record.

    `ctrl` needs `cal` and `step`; `theta` (per channel, Pa/s) and `peak` (an onboard
    estimator with y_m and s_hat) are its optional diagnostics. `refspeed`: the estimator
    the controller reads its probe window from (the same object), or a new one without
    a probe window."""

    def __init__(self, ctrl, refspeed: FloatRefSpeedRaw | None = None) -> None:
        self.ctrl = ctrl
        self.cal = ctrl.cal
        self.peak = getattr(ctrl, "peak", None)
        self.out = EcuOutput(ctrl.cal.channels)
        self.refspeed = refspeed if refspeed is not None else FloatRefSpeedRaw(ctrl.cal, probe=False)
        wheel = message_signals("WHEEL_SPEEDS")
        self._wheel = tuple(wheel[name] for name in signal_names("WheelSpeed", HALF))
        self._speed = message_signals("ECU_REFSPEED")["VehicleSpeedEstimate"]
        ref = message_signals("REFERENCE_SLIP")
        self._ref = tuple(ref[name] for name in signal_names("RefSlip", HALF))
        self._demand = message_signals("BRAKE_DEMAND")["BrakeDemand"]

    def step(self, inputs: ControllerInputs) -> EcuOutput:
        """One cycle on raw inputs; the (reused) raw record."""
        valid = inputs.valid == fw_modes.VALID_ALL
        out = self.ctrl.step(EcuInputs(
            tuple(s.to_phys(w) for s, w in zip(self._wheel, inputs.wheel_raw)),
            self._speed.to_phys(inputs.v_ref_raw),
            tuple(s.to_phys(r) for s, r in zip(self._ref, inputs.ref_raw)),
            self._demand.to_phys(inputs.demand_raw),
            valid,
            self.refspeed.est.force_decel))  # the tyres' deceleration for the onboard y_m
        self.out.tick = inputs.tick
        return quantise(out, self.out, 0 if valid else fw_modes.fault_reason(inputs.valid))

    def theta_si(self) -> list | None:
        """theta per channel, Pa/s (the float controller's own values), None without them."""
        theta = getattr(self.ctrl, "theta", None)
        return None if theta is None else [[float(x) for x in row] for row in theta]

    def onboard_reference(self) -> tuple | None:
        """(y_m, s_hat) per channel of the onboard estimator (ecu/floatref/peak_slip.py)."""
        if self.peak is None:
            return None
        return tuple(self.peak.y_m), tuple(self.peak.s_hat)


# --- fixed-point controllers: the contract's raw helpers ----------------------------------

@dataclass(frozen=True)
class RawModeLimits:
    """The mode manager's thresholds in the raw units of the inputs (DBC scales)."""

    min_demand_raw: int  # BRAKE_DEMAND: braking at or above it
    cutoff_raw: int  # raw 0.01 m/s: ACTIVE is left below it
    rearm_raw: int  # raw 0.01 m/s: ACTIVE is entered at or above it (cut-off + hysteresis)


def raw_mode_limits(cal) -> RawModeLimits:
    """The mode thresholds of calibration `cal` in raw units."""
    speed = message_signals("ECU_REFSPEED")["VehicleSpeedEstimate"]
    demand = message_signals("BRAKE_DEMAND")["BrakeDemand"]
    return RawModeLimits(max(1, demand.to_raw_si(cal.min_brake_demand)),
                         speed.to_raw_si(cal.cutoff_speed),
                         speed.to_raw_si(cal.cutoff_speed + cal.cutoff_hysteresis))


def raw_next_mode(mode: int, inputs: ControllerInputs, limits: RawModeLimits) -> int:
    """The shared mode manager on raw inputs (ecu/firmware/mode.py), for a fixed-point
    controller: FAILSAFE on any cleared valid bit, kept while the brake stays applied."""
    return fw_modes.next_mode(mode, inputs.valid, inputs.demand_raw, inputs.v_ref_raw,
                              limits.min_demand_raw, limits.cutoff_raw, limits.rearm_raw)


def fault_reason(valid: int) -> int:
    """EcuOutput.fault_reason of the valid bits: the bits of the invalid inputs."""
    return fw_modes.fault_reason(valid)


def fixed_refspeed(cal) -> RefSpeed:
    """The firmware's reference-speed estimator for calibration `cal`: a fixed-point
    controller's `refspeed` (its probe window is the controller's to honour)."""
    return RefSpeed(derive_refspeed(from_odafnc(cal)), cal.channels)
