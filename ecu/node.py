"""The ECU node: frames in, the controller's cycle, frames out (no bus here).

The same object runs inside `abs-sim simulate` (frames handed over in
memory) and in `python -m ecu` (frames from a python-can bus), so both see
the same encode/decode and the same quantisation. Received frames are
validated (dbc/rx.py); the firmware gets the raw values and one valid bit
per input. In lockstep the cycle runs when WHEEL_SPEEDS arrives (the plant
sends it last in each period).

Sends per cycle: VALVE_CMD first; every second cycle ECU_CTRL_FRONT /
ECU_CTRL_REAR; every twentieth ECU_RX_STATS (the DBC cycle times at 5 ms);
ECU_DIAG last, which closes the cycle. Before every input has arrived once
(power-up) only ECU_DIAG goes out, STANDBY with the missing inputs as its
fault reason: no valve command, so the plant's valves stay de-energised;
the same, with PeriodMismatch, while the plant's period
(BRAKE_DEMAND.PlantPeriodUs) is not the calibration's.

The controller is any registered one (ecu/registry.py), built by name and
run through the contract of ecu/contract.py. The vehicle speed of every
controller is the ECU's own estimate: each cycle the estimator the
controller owns (`refspeed`: the firmware's ecu/firmware/refspeed.py for
`fixed`, its float twin for the float controllers) is stepped on the
wheel speeds and LONG_ACCEL, and its v_ref_raw is the controller's speed. A
wheel-speed sensor it finds implausible clears the wheel-speed valid bit:
FAILSAFE (plain braking, the documented fallback), ECU_DIAG.SensorFault
names it; a stuck accelerometer only degrades the estimate (SensorFault 4).
ECU_REFSPEED carries the estimate every cycle, before ECU_DIAG, with its
validity qualifier. Every frame the ECU sends is E2E-protected and, with a
key, SecOC-authenticated; ECU_DIAG carries the plant period it answers
(AnswersPeriod, as VALVE_CMD), which is what closes the lockstep period.

Every controller returns the firmware's raw record (EcuOutput, Q formats);
the float ones are quantised into it once (ecu/contract.py). The record goes into
the frames by integer conversions built from the DBC (dbc/signals.py): no
scale factor is typed here (tests/test_scaling.py).
"""
from __future__ import annotations

from dbc.codec import Codec
from dbc.rx import (ACCEPTED, AUTH, CRC, DLC, FRESHNESS, REPEATED, SUSPECT, TIMEOUT, TRIGGER,
                    UNKNOWN, WRONGSEQUENCE, RxValidator)
from dbc.secoc import Verifier
from dbc.signals import message_signals
from dbc.wheels import HALF, message_names, signal_names
from ecu.calibration import BAR
from ecu import registry
from ecu.contract import Controller, ControllerInputs
from ecu.firmware import mode as fw_modes
from ecu.firmware.qformat import Q8_SHIFT, Q15_SHIFT

#: The ECU's inputs and their valid bits; ready() needs every one (issue 12: the
#: accelerometer's LONG_ACCEL beside the wheel speeds, no vehicle speed).
INPUTS = (("WHEEL_SPEEDS", fw_modes.VALID_WHEEL_SPEED),
          ("LONG_ACCEL", fw_modes.VALID_ACCEL),
          ("REFERENCE_SLIP", fw_modes.VALID_REFERENCE),
          ("BRAKE_DEMAND", fw_modes.VALID_BRAKE_DEMAND))
#: The registered controllers' names (ecu/registry.py: the built-ins, then installed plug-ins).
ECU_KINDS = registry.names()
#: The ECU's channels, one per wheel of the half car (dbc/wheels.py), and their signals.
WHEELS = HALF
CTRL_FRAMES = message_names("ECU_CTRL_", WHEELS)
WHEEL_SPEEDS, REF_SLIPS = signal_names("WheelSpeed", WHEELS), signal_names("RefSlip", WHEELS)
DIAG_SLIPS = signal_names("Slip", WHEELS)  # ECU_DIAG's slip per channel
DUTY_BUILDS, DUTY_DUMPS = signal_names("DutyBuild", WHEELS), signal_names("DutyDump", WHEELS)
RX_STATS = (("DlcErrors", DLC), ("CrcErrors", CRC), ("RepeatedErrors", REPEATED),
            ("SequenceErrors", WRONGSEQUENCE), ("Timeouts", TIMEOUT), ("UnknownFrames", UNKNOWN),
            ("SuspectEpisodes", SUSPECT), ("AuthErrors", AUTH), ("FreshnessErrors", FRESHNESS))


class _Encoders:
    """The record -> raw signal conversions of the ECU's frames, from the DBC's scales."""

    def __init__(self, db) -> None:
        diag = message_signals("ECU_DIAG", db)
        self.slip = tuple(diag[name].from_q(Q15_SHIFT) for name in DIAG_SLIPS)
        self.deadline = diag["DeadlineMisses"].clamp
        self.cycle = diag["Cycle"].wrap
        self.ctrl = []
        for name in CTRL_FRAMES:
            sig = message_signals(name, db)
            self.ctrl.append((sig["U"].from_q(Q8_SHIFT), sig["ThetaNorm"].from_q(Q8_SHIFT),
                              sig["ObserverError"].from_q(Q15_SHIFT),
                              sig["PressureEstimate"].from_q(Q8_SHIFT)))
        est = message_signals("ECU_REFSPEED", db)
        self.v_ref = est["VehicleSpeedEstimate"].clamp
        self.accel_ref = est["AccelEstimate"].clamp
        self.sensor_fault = diag["SensorFault"].clamp
        stats = message_signals("ECU_RX_STATS", db)
        self.stats = tuple((name, stats[name].clamp, reason) for name, reason in RX_STATS)


def make_controller(kind: str, cal, onboard: bool = False) -> Controller:
    """The registered controller `kind` (ecu/registry.py) for calibration `cal`; `onboard`: its
    own optimal-slip estimate, for a controller that declares one (the others ignore it)."""
    return registry.spec(kind).build(cal, onboard)


class EcuNode:
    """Validation, controller cycle and transmission of one ECU."""

    def __init__(self, kind: str, cal, codec: Codec | None = None, key: bytes | None = None,
                 onboard: bool = False) -> None:
        """`key`: the run's SecOC key (its frames secured, its inputs verified); None: SecOC
        off. A given `codec` must have been made with the same key. `kind`: a registered
        controller's name (ecu/registry.py; RegistryError if unknown). `onboard` (--reference
        onboard): a controller that declares it estimates its own y_m and reads no
        REFERENCE_SLIP."""
        self.codec = codec or Codec(key=key)
        self.rx = RxValidator(self.codec.db, "ECU", Verifier(key) if key is not None else None)
        self.spec = registry.spec(kind)
        self.onboard = onboard and self.spec.onboard_reference
        self.inputs = tuple(i for i in INPUTS if not (self.onboard and i[0] == "REFERENCE_SLIP"))
        self.ctrl = self.spec.build(cal, self.onboard)
        self.ctrl_inputs = ControllerInputs(cal.channels)  # the controller's inputs, rewritten per cycle
        self.onboard_log: list = []  # onboard: ([y_m], [s_hat]) per channel of every cycle
        self.encoders = _Encoders(self.codec.db)
        self.channels = cal.channels
        self.period = cal.period
        self.tick = 0
        self.deadline_misses = 0
        self.failsafe_entries = 0
        self.last_mode = fw_modes.STANDBY
        # the STANDBY threshold in raw BRAKE_DEMAND: below it the driver's brake is released,
        # and the reference speed learns its offset (ecu/firmware/refspeed.py `_roll`)
        self.min_demand_raw = message_signals("BRAKE_DEMAND")["BrakeDemand"].to_raw_si(
            cal.min_brake_demand)
        self.kind = kind
        self.theta_initial = self.theta_si()
        # ECU_DIAG.AnswersPeriod: the plant period of this cycle, from the BRAKE_DEMAND of the
        # cycle, or one on from the last if none came (the ECU still answers that period)
        self.plant_period = -1
        self._demand_slot = self.rx.by_name["BRAKE_DEMAND"]
        self._demand_accepted = 0
        demand = message_signals("BRAKE_DEMAND", self.codec.db)
        self.period_modulo = demand["PlantPeriod"].raw_max + 1
        # the calibration's period against the plant's (BRAKE_DEMAND.PlantPeriodUs): a plant of
        # another period is not regulated (ECU_DIAG.PeriodMismatch); its period, us, once seen
        self.period_us = demand["PlantPeriodUs"].to_raw_si(cal.period)
        self.plant_period_us: int | None = None

    def theta_si(self) -> list | None:
        """The rule weights theta per channel now (Pa/s), None for a controller without them."""
        return self.ctrl.theta_si() if self.spec.has_theta else None

    def receive(self, frame_id: int, data: bytes, now: float | None = None,
                lockstep: bool = True) -> list:
        """Feed one frame; in lockstep, the frames of a cycle when the trigger arrives.

        `now` is the receiver's clock in seconds; in lockstep (None) it is the
        ECU's own cycle count times the period, the same in simulate and on a bus."""
        if now is None:
            now = self.tick * self.period
        status = self.feed(frame_id, data, now)
        slot = self.rx.slots.get(frame_id)
        if lockstep and slot is not None and slot.name == TRIGGER and status in ACCEPTED:
            return self.cycle(now)
        return []

    def run_period(self, frames: list, t: float | None = None) -> list:
        """One lockstep period: the frames received in it, in order -> the frames the ECU sends.

        Without `t` each frame goes through receive() and the cycle runs when the plant's
        WHEEL_SPEEDS is accepted (plain lockstep). With `t` (the ECU's period clock, the mode
        with bus faults) the frames are validated at t and one cycle runs at t on whatever
        arrived, as on a real bus."""
        if t is None:
            out: list = []
            for frame_id, data in frames:
                out += self.receive(frame_id, data)
            return out
        for frame_id, data in frames:
            self.feed(frame_id, data, t)
        return self.cycle(t)

    def feed(self, frame_id: int, data: bytes, now: float) -> str:
        """Validate one frame (dbc/rx.py) without running a cycle; the receive status."""
        return self.rx.feed(frame_id, data, now)

    def ready(self) -> bool:
        """Every input has arrived once: before that the ECU has not started its cycle
        (power-up), so missing first frames are not a fault; the valves stay de-energised."""
        return all(self.rx.by_name[name].last_ok is not None for name, _ in self.inputs)

    def onboard_reference(self) -> tuple | None:
        """(y_m, s_hat) per channel of the onboard estimator after the last cycle, or None."""
        return self.ctrl.onboard_reference() if self.onboard else None

    def period_mismatch(self) -> bool:
        """True if the plant's BRAKE_DEMAND says another period than the calibration's: the
        ECU's timing, filters and gains are for its own period, so it does not regulate."""
        if self._demand_slot.accepted == 0:  # no authentic BRAKE_DEMAND yet: nothing to compare
            return False
        plant = self.rx.raw("BRAKE_DEMAND", "PlantPeriodUs")
        if plant == self.period_us:
            return False
        self.plant_period_us = plant
        return True

    def _track_plant_period(self) -> None:
        """The plant period this cycle answers: the PlantPeriod of a BRAKE_DEMAND accepted since
        the last cycle, else the last one plus one (a lost BRAKE_DEMAND does not make the
        ECU_DIAG answer an old period; the VALVE_CMD still carries its inputs' period)."""
        slot = self._demand_slot
        if slot.accepted != self._demand_accepted:
            self._demand_accepted = slot.accepted
            self.plant_period = self.rx.raw("BRAKE_DEMAND", "PlantPeriod")
        else:
            self.plant_period = (self.plant_period + 1) % self.period_modulo

    def cycle(self, now: float) -> list:
        """One ECU cycle on the latest valid inputs; returns [(frame id, payload), ...].

        The controller's raw record (EcuOutput) goes into the frames by the DBC-derived
        integer conversions of `_Encoders` (Q8 bar/s -> 1 bar/s, Q8 bar -> 0.01 bar, ...)."""
        rx = self.rx
        enc = self.codec.encode
        to = self.encoders
        self._track_plant_period()
        mismatch = self.period_mismatch()
        if mismatch or not self.ready():
            missing = 0
            for name, bits in self.inputs:
                if rx.by_name[name].last_ok is None:
                    missing |= bits
            return [enc("ECU_DIAG", {"Mode": fw_modes.STANDBY, "FaultReason": missing,
                                     "PeriodMismatch": int(mismatch),
                                     "DeadlineMisses": to.deadline(self.deadline_misses),
                                     "Cycle": 0, "AnswersPeriod": self.plant_period,
                                     **dict.fromkeys(DIAG_SLIPS, 0), "SensorFault": 0},
                        scaling=False)]
        valid = fw_modes.VALID_REFERENCE if self.onboard else 0  # onboard: y_m is the ECU's own
        for name, bits in self.inputs:
            if rx.valid(name, now):
                valid |= bits
        wheel = [rx.raw("WHEEL_SPEEDS", name) for name in WHEEL_SPEEDS]
        ref = ([0] * len(REF_SLIPS) if self.onboard else
               [rx.raw("REFERENCE_SLIP", name) for name in REF_SLIPS])
        # the vehicle speed: the ECU's estimate (issue 12); a sensor it finds implausible: FAILSAFE
        est = self.ctrl.refspeed  # the controller's own estimator (ecu/contract.py)
        demand = rx.raw("BRAKE_DEMAND", "BrakeDemand")
        accel = rx.raw("LONG_ACCEL", "LongAccel")
        released = bool(valid & fw_modes.VALID_BRAKE_DEMAND) and demand < self.min_demand_raw
        est.step(wheel, accel, bool(valid & fw_modes.VALID_WHEEL_SPEED),
                 bool(valid & fw_modes.VALID_ACCEL), self.last_mode == fw_modes.ACTIVE, released)
        if est.wheels_failed():
            valid &= ~fw_modes.VALID_WHEEL_SPEED
        inp = self.ctrl_inputs
        inp.tick, inp.wheel_raw, inp.accel_raw, inp.v_ref_raw = (
            self.tick, wheel, accel, est.v_ref_raw)
        inp.ref_raw, inp.demand_raw, inp.valid = ref, demand, valid
        o = self.ctrl.step(inp)
        o.v_ref_raw, o.accel_ref_raw, o.sensor_fault = est.v_ref_raw, est.accel_raw, est.fault
        if self.onboard:
            y_m, s_hat = self.ctrl.onboard_reference()
            self.onboard_log.append((list(y_m), list(s_hat)))
        if o.mode == fw_modes.FAILSAFE and self.last_mode != fw_modes.FAILSAFE:
            self.failsafe_entries += 1
        self.last_mode = o.mode
        frames = [
            enc("VALVE_CMD", {**{name: duty for ch in range(len(WHEELS))
                                 for name, duty in ((DUTY_BUILDS[ch], o.duty_build[ch]),
                                                    (DUTY_DUMPS[ch], o.duty_dump[ch]))},
                              # the plant period these inputs came from: applied then only
                              "AnswersPeriod": rx.raw("BRAKE_DEMAND", "PlantPeriod")},
                scaling=False),
        ]
        if self.tick % 2 == 0:
            for ch, name in enumerate(CTRL_FRAMES):
                u, theta_norm, observer_error, p_hat = to.ctrl[ch]
                frames.append(enc(name, {
                    "U": u(o.u_q8[ch]), "ThetaNorm": theta_norm(o.theta_norm_q8[ch]),
                    "ObserverError": observer_error(o.observer_error_q15[ch]),
                    "PressureEstimate": p_hat(o.p_hat_q8[ch]),
                }, scaling=False))
        if self.tick % 20 == 0:
            c = rx.counts
            frames.append(enc("ECU_RX_STATS", {name: sat(c[reason]) for name, sat, reason in to.stats},
                              scaling=False))
        frames.append(enc("ECU_REFSPEED", {"VehicleSpeedEstimate": to.v_ref(o.v_ref_raw),
                                           "AccelEstimate": to.accel_ref(o.accel_ref_raw),
                                           "VehicleSpeedValid": int(est.valid)},
                          scaling=False))
        # ECU_DIAG last: it closes the cycle (the plant waits for it in lockstep)
        frames.append(enc("ECU_DIAG", {
            "Mode": o.mode, "FaultReason": o.fault_reason, "PeriodMismatch": 0,
            "DeadlineMisses": to.deadline(self.deadline_misses), "Cycle": to.cycle(self.tick),
            "AnswersPeriod": self.plant_period,  # what closes the plant's lockstep period
            **{name: q15(o.slip_q15[ch]) for ch, (name, q15) in enumerate(zip(DIAG_SLIPS, to.slip))},
            "SensorFault": to.sensor_fault(o.sensor_fault)},
            scaling=False))
        self.tick += 1
        return frames
