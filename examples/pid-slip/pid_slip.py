"""pid-slip: a PID slip controller for the virtual ABS ECU bench, an example plug-in.

Written against the bench's controller contract (ecu/contract.py) only: a float
controller in SI units (EcuInputs -> EcuOutputs) put behind the contract by
FloatController, declared to the bench by SPEC under the entry-point group
`virtual_abs_ecu.controllers` (pyproject.toml). Once this package is installed,
`abs-sim controllers` lists it and `abs-sim simulate --controller pid-slip`,
`abs-sim r13h --controller pid-slip` and every study run it.

Per wheel and period, while ACTIVE (the contract's shared mode manager):

    e = y_m - lambda                          slip error (reference minus slip)
    I = clamp(I + e T, -I_max, I_max)         integral, clamped (anti-windup)
    u = K_p e + K_i I + K_d (e - e_prev) / T  duty demand
    u > 0: build valve open for u of the period; u < 0: dump valve for -u

Outside ACTIVE the valves are de-energised (build open, dump closed): plain
braking, as the contract asks on lost inputs (FAILSAFE) and below the cut-off.
"""
from __future__ import annotations

from dataclasses import dataclass

from ecu.contract import (ACTIVE, STANDBY, ControllerSpec, EcuInputs, EcuOutputs, FloatController,
                          next_mode, wheel_slips)


@dataclass(frozen=True)
class PidGains:
    """The controller's calibration: gains on the slip error, chosen by a small grid on
    `paper`, `snow-ice` and `dry-heavy` (the shortest stops without a wheel lock)."""

    k_p: float = 6.0  # duty per unit slip error
    k_i: float = 2.0  # duty per (unit slip error x s)
    k_d: float = 0.005  # duty per (unit slip error / s)
    i_max: float = 0.01  # unit slip x s, the integral's clamp


class PidSlip:
    """One PID per wheel on the slip error; the valve duty from its sign and size."""

    def __init__(self, cal, gains: PidGains = PidGains()) -> None:
        self.cal = cal
        self.gains = gains
        self.mode = STANDBY
        self.reset()

    def reset(self) -> None:
        """Integrals and the last errors at 0 (every entry into ACTIVE)."""
        n = self.cal.channels
        self.integral = [0.0] * n
        self.e_prev = [0.0] * n

    def step(self, inputs: EcuInputs) -> EcuOutputs:
        """One period: mode, then per wheel the PID and its valve duties."""
        cal, g = self.cal, self.gains
        n, period = cal.channels, cal.period
        slip = wheel_slips(inputs, cal)
        mode = next_mode(self.mode, inputs, cal)
        if mode == ACTIVE and self.mode != ACTIVE:
            self.reset()
        self.mode = mode
        build, dump = [1.0] * n, [0.0] * n  # de-energised outside ACTIVE
        if mode == ACTIVE:
            for ch in range(n):
                e = inputs.reference_slip[ch] - slip[ch]
                self.integral[ch] = min(g.i_max, max(-g.i_max, self.integral[ch] + e * period))
                u = g.k_p * e + g.k_i * self.integral[ch] + g.k_d * (e - self.e_prev[ch]) / period
                self.e_prev[ch] = e
                build[ch], dump[ch] = min(1.0, max(0.0, u)), min(1.0, max(0.0, -u))
        zeros = (0.0,) * n
        return EcuOutputs(tuple(build), tuple(dump), mode, slip, zeros, zeros, zeros, zeros)


def build(cal, onboard: bool = False) -> FloatController:
    """The controller behind the contract (no onboard reference: `onboard` is never set)."""
    return FloatController(PidSlip(cal))


SPEC = ControllerSpec(
    "pid-slip", "abs", "a PID on each wheel's slip error (example plug-in, examples/pid-slip)",
    build,
    # the built-in scenarios it stops on without a wheel lock above the cut-off (measured; the
    # bench's contract suite holds it to them)
    abs_scenarios=("custom-split", "dry-heavy", "jump-dry-ice", "jump-dry-ice-early",
                   "jump-dry-ice-wet", "jump-dry-snow-fast", "jump-ice-dry", "paper", "reverse",
                   "snow-ice", "wet-to-dry-60"))
