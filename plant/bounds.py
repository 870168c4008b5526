"""The bounds: controllers that run in the plant, with no ECU.

A bound gives the plant its inputs each period from what the plant knows
(its outputs and the reference slip y_m), with nothing on the bus: the limits
an ECU controller is measured against. Like the ECU's controllers
(ecu/contract.py, ecu/registry.py) each is a small class behind one shape
(`Bound`) and one table (`BOUNDS`: name, kind, one-line description, factory);
the plant node (plant/node.py) takes one instead of the ECU's valve command.

ideal:          both wheels on the reference slip from t = 0 (prescribed slip,
                no actuator, no wheel dynamics): the tyre-only limit.
ideal-actuator: every wheel on full build from the real valves and hydraulics
                until its slip first reaches y_m, ideal tracking from that
                period on (`TrackOnReach`): the actuator's limit.
oracle:         a brute-force receding-horizon valve scheduler with perfect
                information (`Oracle`): every period, for each wheel in turn,
                each of 13 valve commands is tried on a copy of the plant over
                a 20 ms horizon, and the one that leaves the car slowest is
                applied. It uses the real valves, dead times and hydraulics and
                the true tyre (no y_m), so it checks the other two: a bound that
                is one stops no farther than the oracle. Slow (about 100 plant
                periods per period).

`lock_below` (the ECU's cut-off speed, or -1 for none) locks a tracking wheel
below it, as the ECU's hand-back to plain braking does. `TrackOnReach` is also
the reproduction's hybrid: an ECU controller until each wheel first reaches
y_m, ideal tracking after (plant/node.py `track`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

from plant.model import PlantInputs


class Bound(Protocol):
    """A controller inside the plant: the plant's inputs of one period, no ECU."""

    lock_below: float  # m/s: below it the wheels lock (the ECU's cut-off), -1: never
    tracking_from: list | None  # per wheel, the time it began tracking y_m (s); None: n/a

    def inputs(self, out, y_m: tuple[float, ...], brake_demand: float) -> PlantInputs:
        """The plant's inputs for this period from its outputs `out` and y_m per wheel."""

    def mode(self, v: float) -> int:
        """The mode recorded for this period while braking: 1 regulating, 0 not."""

    # A bound that plans on the plant's own model (the oracle) says `needs_plant = True` and
    # gives its inputs by plan(plant, state, out, brake_demand) instead (plant/node.py command).


class TrackOnReach:
    """Each wheel follows y_m exactly from the first period its slip reaches it (at the start
    of that period or before), locked below `lock_below`; until then the given inputs act.
    The switch happens once per wheel; its time is in `tracking_from`."""

    def __init__(self, lock_below: float = -1.0, channels: int = 2) -> None:
        self.lock_below = lock_below
        self.tracking_from: list[float | None] = [None] * channels

    def apply(self, inputs: PlantInputs, out, y_m: tuple[float, ...]) -> PlantInputs:
        """`inputs` with the reached wheels' slip prescribed (unchanged if none has); y_m per
        wheel."""
        above = out.v >= self.lock_below
        for i in range(len(self.tracking_from)):
            if self.tracking_from[i] is None and above and out.slip[i] >= y_m[i]:
                self.tracking_from[i] = out.t
        prescribed = tuple(None if t is None else (y if above else 1.0)
                           for t, y in zip(self.tracking_from, y_m))
        if all(p is None for p in prescribed):
            return inputs
        return PlantInputs(inputs.duty_build, inputs.duty_dump, inputs.brake_demand,
                           prescribed_slip=prescribed)


class Ideal:
    """The tyre-only limit: every wheel's slip prescribed at y_m from t = 0."""

    tracking_from = None

    def __init__(self, lock_below: float = -1.0, channels: int = 2) -> None:
        self.lock_below = lock_below
        self.channels = channels

    def inputs(self, out, y_m: tuple[float, ...], brake_demand: float) -> PlantInputs:
        """Valves closed (unused) and the prescribed slip: y_m, or locked below the cut-off."""
        above = out.v >= self.lock_below
        n = self.channels
        return PlantInputs((0.0,) * n, (0.0,) * n, brake_demand,
                           prescribed_slip=tuple(y if above else 1.0 for y in y_m))

    def mode(self, v: float) -> int:
        """Regulating above the cut-off."""
        return int(v >= self.lock_below)


#: The oracle's valve commands per wheel: (build duty, dump duty), full build to full dump.
ORACLE_COMMANDS = (tuple((k / 6.0, 0.0) for k in range(6, 0, -1)) + ((0.0, 0.0),)
                   + tuple((0.0, k / 6.0) for k in range(1, 7)))
#: The oracle's horizon, periods (20 ms at 5 ms: past the valves' dead times and one
#: pressure swing).
ORACLE_HORIZON = 4


class Oracle:
    """Receding-horizon valve scheduling with perfect information: the plant's own model is
    stepped ahead for each candidate command (ORACLE_COMMANDS, held over ORACLE_HORIZON
    periods), one wheel at a time with the others on their best so far, and the command
    that gives the lowest speed at the horizon is applied; below `lock_below` full build."""

    tracking_from = None
    needs_plant = True  # the node calls plan() with its plant and state

    def __init__(self, lock_below: float = -1.0, channels: int = 2) -> None:
        self.lock_below = lock_below
        self.channels = channels
        self.best = [ORACLE_COMMANDS[0]] * channels  # start from full build

    def inputs(self, out, y_m: tuple[float, ...], brake_demand: float) -> PlantInputs:
        """Not without the plant: see plan()."""
        raise TypeError("the oracle needs the plant and its state: PlantNode calls plan()")

    def plan(self, plant, state, out, brake_demand: float) -> PlantInputs:
        """This period's valve commands, searched on `plant` from `state`."""
        n = self.channels
        if out.v < self.lock_below:
            return PlantInputs((1.0,) * n, (0.0,) * n, brake_demand)
        best = list(self.best)
        for i in range(n):
            scores = []
            for cmd in ORACLE_COMMANDS:
                trial = best[:i] + [cmd] + best[i + 1:]
                inputs = PlantInputs(tuple(c[0] for c in trial), tuple(c[1] for c in trial),
                                     brake_demand)
                s = state
                for _ in range(ORACLE_HORIZON):
                    s, _ = plant.step(s, inputs)
                scores.append((s.v, cmd))
            best[i] = min(scores, key=lambda sc: sc[0])[1]  # ties: the first (more build)
        self.best = best
        return PlantInputs(tuple(c[0] for c in best), tuple(c[1] for c in best), brake_demand)

    def mode(self, v: float) -> int:
        """Regulating above the cut-off."""
        return int(v >= self.lock_below)


class IdealActuator:
    """The actuator's limit: full build from the real valves until a wheel reaches y_m, then
    ideal tracking of that wheel."""

    def __init__(self, lock_below: float = -1.0, channels: int = 2) -> None:
        self.lock_below = lock_below
        self.channels = channels
        self.track = TrackOnReach(lock_below, channels)

    @property
    def tracking_from(self) -> list:
        """Per wheel, the time it began tracking y_m (s), None before."""
        return self.track.tracking_from

    def inputs(self, out, y_m: tuple[float, ...], brake_demand: float) -> PlantInputs:
        """Full build on the wheels that have not reached y_m, y_m on those that have."""
        n = self.channels
        return self.track.apply(PlantInputs((1.0,) * n, (0.0,) * n, brake_demand), out, y_m)

    def mode(self, v: float) -> int:
        """Regulating above the cut-off."""
        return int(v >= self.lock_below)


@dataclass(frozen=True)
class BoundSpec:
    """A bound in the table: its `--controller` name, kind, description and factory."""

    name: str
    description: str
    factory: Callable[..., Bound]  # (lock_below, channels) -> Bound
    kind: str = "bound"


#: The bounds, in the order they are listed. A new bound is one more entry (and its tests).
BOUNDS = (
    BoundSpec("ideal", "the tyre-only limit: both wheels on the reference slip from t = 0, "
                       "no ECU", Ideal),
    BoundSpec("ideal-actuator", "the actuator's limit: full build until a wheel reaches the "
                                "reference, then ideal tracking, no ECU", IdealActuator),
    BoundSpec("oracle", "a check of the bounds: brute-force receding-horizon valve scheduling "
                        "with perfect information (the real valves, 20 ms ahead), no ECU; slow",
              Oracle),
)
NAMES = tuple(b.name for b in BOUNDS)


def make_bound(name: str, lock_below: float = -1.0, channels: int = 2) -> Bound:
    """The bound `name` (ValueError if there is none)."""
    for b in BOUNDS:
        if b.name == name:
            return b.factory(lock_below, channels)
    raise ValueError(f"unknown bound {name!r} (one of {', '.join(NAMES)})")
