"""The sensors the ECU reads: toothed-wheel wheel-speed sensors and a longitudinal accelerometer.

The ECU sees no vehicle speed (issue 12): it gets what these sensors give.

Wheel speed (one sensor per wheel): a toothed ring of `teeth` teeth turns
with the wheel; the sensor gives `edges_per_tooth` edges per tooth (2: both
flanks of its pulse, equally spaced here: the flank asymmetry of a real ring
is not modelled) and the ECU's input capture stamps each edge with its timer
(resolution `timer_tick`, jitter `edge_jitter` rms). Per ECU period the
speed is what the edges give ("pitch": the angle between two edges):
n >= 2 edges in the period: (n - 1) pitches over the time between the
first and the last edge; one edge: one pitch over the time since the last
edge before it; none: the last value, but never more than one pitch over the
time since the last edge (the wheel must be slower than that), and 0 once
that time exceeds the pitch time at `dropout_speed`. So the reading is an
average over the last edges (a lag of half an edge interval), its
resolution and update rate fall at low speed, and below `dropout_speed`
(the sensor's signal too weak for a passive sensor, or the ECU's minimum)
it reads 0. Within a period the wheel speed is taken linear between the
plant's values at both ends (the edges are solved from that).

Accelerometer (the longitudinal channel of an ESC sensor cluster): the
specific force along the body's x axis, a cos(phi) + g sin(phi) with
a = dv/dt over the period and phi = atan(grade) - theta, the road grade
(nose up) minus the body's pitch theta (nose down under braking: a first
order lag of `pitch_gradient` x the deceleration), plus `accel_bias` and
white noise `accel_noise` rms per sample.

All parameters: `SensorParams` (docs/ASSUMPTIONS.md, "Sensors"); scenario
keys in the `[sensors]` table (plant/scenario.py). Noise is seeded (`seed`),
one stream per sensor. A fault of the sensors (a `SensorFault`: the
tools/harness/faults/ kinds wheel-dead, wheel-noise, wheel-dropout,
accel-stuck) acts through one hook: its `act(sensors)`, called once at its start.
"""
from __future__ import annotations

import math
import random
from dataclasses import dataclass
from typing import Protocol

from dbc.wheels import HALF
from plant.params import GRAVITY


@dataclass(frozen=True)
class SensorParams:
    """Every sensor parameter, SI (docs/ASSUMPTIONS.md "Sensors" gives the sources)."""

    teeth: int = 48  # teeth of the wheel-speed sensor's ring
    edges_per_tooth: int = 2  # both flanks of each tooth's pulse time-stamped (1: one per tooth)
    timer_tick: float = 1.0e-6  # s, resolution of the ECU's edge time stamps
    edge_jitter: float = 2.0e-6  # s rms, jitter of each edge time (sensor, tooth pitch, capture)
    dropout_speed: float = 0.5  # m/s wheel surface speed below which the sensor gives no edges
    wheel_noise: float = 0.0  # rad/s rms, extra white noise on each wheel-speed reading
    accel_noise: float = 0.05  # m/s^2 rms, white noise per sample
    accel_bias: float = 0.02  # m/s^2, offset left after the ESC's offset learning
    pitch_gradient: float = math.radians(1.0) / GRAVITY  # rad of nose-down pitch per m/s^2 of deceleration
    pitch_time_constant: float = 0.1  # s, first-order lag of the body pitch
    seed: int = 0  # of the sensor noise (one stream per sensor)


DEFAULT_SENSORS = SensorParams()


class SensorFault(Protocol):
    """A fault of the sensors from `start` (s): `act` sets it on the sensors, once."""

    start: float

    def act(self, sensors: Sensors) -> None:
        """Set the failure (a sensor's `dead`, `noise`, `dropout_omega`, the accelerometer's `stuck`)."""


class WheelSensor:
    """One toothed-wheel sensor read by edge timing; `read()` is the last period's speed."""

    def __init__(self, params: SensorParams, radius: float, omega0: float, rng: random.Random,
                 dropout_speed: float | None = None) -> None:
        self.p = params
        self.pitch = 2.0 * math.pi / (params.teeth * params.edges_per_tooth)  # rad between edges
        self.radius = radius
        self.rng = rng
        self.dropout_omega = (params.dropout_speed if dropout_speed is None else dropout_speed) / radius
        self.phase = rng.random()  # fraction of a pitch turned since the last tooth at t = 0
        self.last_edge = -self.phase * self.pitch / omega0 if omega0 > 0 else -math.inf
        self.omega = omega0  # the reading: at t = 0 the wheel has rolled at omega0 for long
        self.dead = False
        self.noise = 0.0

    def advance(self, t0: float, period: float, w0: float, w1: float) -> float:
        """The wheel turned from w0 to w1 (rad/s, linear) over [t0, t0 + period]; the reading."""
        alpha = (w1 - w0) / period
        turned = 0.5 * (w0 + w1) * period  # rad in the period
        to_edge = (1.0 - self.phase) * self.pitch
        edges = []
        s = to_edge
        while s <= turned:
            root = w0 * w0 + 2.0 * alpha * s
            tau = 2.0 * s / (w0 + math.sqrt(root if root > 0.0 else 0.0)) if w0 > 0.0 or root > 0.0 else period
            w_edge = w0 + alpha * tau
            if not self.dead and w_edge >= self.dropout_omega:
                t_edge = t0 + tau + self.rng.gauss(0.0, self.p.edge_jitter)
                edges.append(math.floor(t_edge / self.p.timer_tick) * self.p.timer_tick)
            s += self.pitch
        self.phase = ((turned - to_edge) / self.pitch) % 1.0 if turned >= to_edge else \
            self.phase + turned / self.pitch
        t1 = t0 + period
        if len(edges) >= 2 and edges[-1] > edges[0]:
            omega = (len(edges) - 1) * self.pitch / (edges[-1] - edges[0])
        elif len(edges) == 1 and edges[0] > self.last_edge:
            omega = self.pitch / (edges[0] - self.last_edge)
        else:
            omega = self.omega
        if edges:
            self.last_edge = edges[-1]
        else:
            since = t1 - self.last_edge
            omega = min(omega, self.pitch / since) if since > 0 else omega
            if since * self.dropout_omega > self.pitch:  # no edge for longer than at dropout speed
                omega = 0.0
        if self.noise > 0.0 and omega > 0.0:
            omega = max(0.0, omega + self.rng.gauss(0.0, self.noise))
        elif self.p.wheel_noise > 0.0 and omega > 0.0:
            omega = max(0.0, omega + self.rng.gauss(0.0, self.p.wheel_noise))
        self.omega = omega
        return omega


class Accelerometer:
    """The longitudinal accelerometer: specific force along the pitched body, bias and noise."""

    def __init__(self, params: SensorParams, grade: float, period: float, rng: random.Random) -> None:
        self.p = params
        self.grade_angle = math.atan(grade)
        self.rng = rng
        self.pitch = 0.0  # rad, nose down
        self.keep = math.exp(-period / params.pitch_time_constant) if params.pitch_time_constant > 0 else 0.0
        self.stuck: float | None = None
        self.value = self._reading(0.0)

    def _reading(self, accel: float) -> float:
        phi = self.grade_angle - self.pitch
        return (accel * math.cos(phi) + GRAVITY * math.sin(phi) + self.p.accel_bias
                + self.rng.gauss(0.0, self.p.accel_noise))

    def advance(self, accel: float) -> float:
        """One period with the mean acceleration `accel` (m/s^2, dv/dt); the new reading."""
        target = self.p.pitch_gradient * -accel  # nose down while decelerating
        self.pitch = target + (self.pitch - target) * self.keep
        value = self._reading(accel)
        self.value = value if self.stuck is None else self.stuck
        return self.value


class Sensors:
    """One wheel-speed sensor per wheel and the accelerometer of one run, with their faults."""

    def __init__(self, params: SensorParams, radius: float, omega0: tuple[float, ...],
                 grade: float, period: float, faults: tuple[SensorFault, ...] = (),
                 wheels: tuple[str, ...] = HALF) -> None:
        """`omega0` and `wheels` (dbc/wheels.py positions, which seed the noise streams):
        one entry per wheel."""
        self.params = params
        self.period = period
        self.faults = tuple(faults)
        self._pending = list(self.faults)
        streams = [random.Random(f"{params.seed}:{name}") for name in wheels + ("accel",)]
        self.wheels = [WheelSensor(params, radius, w0, rng) for w0, rng in zip(omega0, streams)]
        self.accel = Accelerometer(params, grade, period, streams[-1])
        self.omega = tuple(omega0)
        self.long_accel = self.accel.value

    def _start_faults(self, t: float) -> None:
        """Start the faults due at t (the plant's time: 0 at the brake application); a start
        of 0 is the run's first period, a drive before the stop included (as bus faults)."""
        for f in list(self._pending):
            if f.start > 0 and t + 1e-12 < f.start:
                continue
            self._pending.remove(f)
            f.act(self)

    def advance(self, t0: float, omega0, omega1, v0: float, v1: float) -> None:
        """The plant went from (omega0, v0) at t0 to (omega1, v1) one period later."""
        self._start_faults(t0)
        self.omega = tuple(sensor.advance(t0, self.period, w0, w1)
                           for sensor, w0, w1 in zip(self.wheels, omega0, omega1))
        self.long_accel = self.accel.advance((v1 - v0) / self.period)
