"""The kinds that fail the plant's sensors: a dead or noisy wheel-speed sensor, a widened
air gap, a frozen accelerometer.

The plant's sensors (plant/sensors.py, `Sensors`) call a sensor fault's `act(sensors)`
once, in the first period at or after its `start` (the plant's time: 0 at the brake
application; a start of 0 is the run's first period, a drive before the stop
included); `act` sets the failure on the sensor it names. A wheel is named by its
position (dbc/wheels.py), of the half vehicle's wheels today.
"""
from __future__ import annotations

from dataclasses import dataclass

from dbc import wheels
from tools.harness.faults.args import FaultError, num, number, seconds
from tools.harness.faults.registry import SENSORS, FaultKind, register

#: the wheels a sensor fault may name: the half vehicle's
WHEELS = wheels.HALF
ACCEL_STUCK_START = 2.0  # s: accel-stuck starts here unless given


class SensorFault(FaultKind):
    """A kind that acts in the plant's sensors."""

    where = SENSORS

    def act(self, sensors) -> None:
        """Set the failure on plant/sensors.py's `Sensors` (called once, at `start`)."""
        raise NotImplementedError


@dataclass(frozen=True)
class _WheelFault(SensorFault):
    """A fault of one wheel's speed sensor: WHEEL[:VALUE][:START]."""

    wheel: str
    #: the VALUE argument: its name in an error, or "" for a kind without one
    value_name = ""
    #: whether the kind takes a START
    timed = True

    @classmethod
    def parse(cls, args, spec):
        """KIND:WHEEL[:VALUE][:START]."""
        n_value = 1 if cls.value_name else 0
        n_max = 1 + n_value + cls.timed
        if not 1 + n_value <= len(args) <= n_max or not _is_wheel(args[0]):
            raise FaultError(f"{spec}: {cls.kind} needs {cls.usage.partition(':')[2]} "
                             f"with WHEEL one of {', '.join(WHEELS)}")
        values = [number(args[1], spec, cls.value_name, lambda x: 0 < x <= 1000,
                         "a number in (0, 1000]")] if n_value else []
        if cls.timed:
            values.append(seconds(args[1 + n_value], spec, "START") if len(args) > 1 + n_value else 0.0)
        return cls(args[0], *values)

    @property
    def index(self) -> int:
        """The wheel's index in the per-wheel arrays."""
        return wheels.index(self.wheel, WHEELS)

    def _start_text(self) -> str:
        return "" if self.start == 0.0 else f":{num(self.start)}"


def _is_wheel(name: str) -> bool:
    try:
        wheels.index(name, WHEELS)
    except ValueError:
        return False
    return True


@register
@dataclass(frozen=True)
class WheelDead(_WheelFault):
    """The wheel-speed sensor of WHEEL (front, rear) gives no edges from
    START s (default 0): it reads 0 after the dropout time."""

    kind = "wheel-dead"
    usage = "wheel-dead:WHEEL[:START]"
    example = "wheel-dead:front:2"
    start: float = 0.0

    def __str__(self) -> str:
        return f"wheel-dead:{self.wheel}{self._start_text()}"

    def act(self, sensors):
        """No more edges."""
        sensors.wheels[self.index].dead = True


@register
@dataclass(frozen=True)
class WheelNoise(_WheelFault):
    """That sensor's reading gets white noise of SIGMA rad/s rms from START
    (default 0)."""

    kind = "wheel-noise"
    usage = "wheel-noise:WHEEL:SIGMA[:START]"
    example = "wheel-noise:rear:5:2"
    value_name = "SIGMA (rad/s)"
    sigma: float = 0.0
    start: float = 0.0

    def __str__(self) -> str:
        return f"wheel-noise:{self.wheel}:{num(self.sigma)}{self._start_text()}"

    def act(self, sensors):
        """The noise on."""
        sensors.wheels[self.index].noise = self.sigma


@register
@dataclass(frozen=True)
class WheelDropout(_WheelFault):
    """That sensor drops out below a wheel surface speed of SPEED m/s (a
    widened air gap) instead of the nominal dropout speed, from the start."""

    kind = "wheel-dropout"
    usage = "wheel-dropout:WHEEL:SPEED"
    example = "wheel-dropout:front:5"
    value_name = "SPEED (m/s)"
    timed = False
    speed: float = 0.0

    def __str__(self) -> str:
        return f"wheel-dropout:{self.wheel}:{num(self.speed)}"

    def act(self, sensors):
        """The dropout speed raised (the sensor's limit is a wheel speed: over its radius)."""
        sensor = sensors.wheels[self.index]
        sensor.dropout_omega = self.speed / sensor.radius


@register
@dataclass(frozen=True)
class AccelStuck(SensorFault):
    """The accelerometer's output frozen from START s (default 2)."""

    kind = "accel-stuck"
    usage = "accel-stuck[:START]"
    example = "accel-stuck:0.5"
    start: float = ACCEL_STUCK_START

    @classmethod
    def parse(cls, args, spec):
        """accel-stuck[:START]."""
        if len(args) > 1:
            raise FaultError(f"{spec}: accel-stuck takes at most START, e.g. accel-stuck:2")
        return cls(seconds(args[0], spec, "START") if args else ACCEL_STUCK_START)

    def __str__(self) -> str:
        return "accel-stuck" + ("" if self.start == ACCEL_STUCK_START else f":{num(self.start)}")

    def act(self, sensors):
        """The output held at its last value."""
        sensors.accel.stuck = sensors.accel.value
