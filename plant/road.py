"""The road: which surface is under each wheel, laid out in time (the paper's schedule) or in
space (patches along the road, each wheel reading the one under its own contact point).

A plant asks every road the same three things, per wheel contact position x_i (m, along
the road from the brake point; the front wheel's is the car's x, the rear's a wheelbase
behind): `surfaces_under(t, xs)`, `indices_under(t, xs)` and `changes(t0, span, xs, v)`, the
instants within (t0, t0 + span) at which a wheel's surface changes.

`Road` (time): every wheel changes surface at the same instant, segment i from starts[i].
`SpatialRoad` (space): patch i covers [starts[i], starts[i + 1]) metres; the first starts at
0 and also covers the run-up before the brake point (a scenario's cruise). A wheel at x
crosses a patch start b within the span at (b - x) / v (the speed at the span's start:
over one 5 ms period of a 10 m/s^2 stop the crossing moves by under 0.2 mm).
"""
from __future__ import annotations

from bisect import bisect_right
from dataclasses import dataclass

from plant.surfaces import Surface

#: The sides a patch may cover. The half car has no sides: it takes only "both".
SIDES = ("both", "left", "right")


@dataclass(frozen=True)
class Road:
    """Surfaces in time order; segment i starts at starts[i] (starts[0] = 0)."""

    surfaces: tuple[Surface, ...]
    starts: tuple[float, ...]

    spatial = False

    @classmethod
    def from_durations(cls, surfaces: list[Surface], durations: list[float]) -> "Road":
        """Build a schedule from per-segment durations (the last segment lasts forever)."""
        starts = [0.0]
        for d in durations:
            starts.append(starts[-1] + d)
        return cls(tuple(surfaces), tuple(starts[: len(surfaces)]))

    def index_at(self, t: float) -> int:
        """The segment in force at time t."""
        return max(0, bisect_right(self.starts, t) - 1)

    def surface_at(self, t: float) -> Surface:
        """The surface under every wheel at time t."""
        return self.surfaces[self.index_at(t)]

    def surfaces_under(self, t: float, xs) -> tuple[Surface, ...]:
        """The surface under each wheel (one per contact position): the same for all."""
        return (self.surfaces[self.index_at(t)],) * len(xs)

    def indices_under(self, t: float, xs) -> tuple[int, ...]:
        """The segment under each wheel."""
        return (self.index_at(t),) * len(xs)

    def changes(self, t0: float, span: float, xs, v: float) -> set[float]:
        """The instants (s after t0) within (0, span) at which a segment begins."""
        return {start - t0 for start in self.starts if t0 < start < t0 + span}


@dataclass(frozen=True)
class SpatialRoad:
    """Patches along the road: patch i, `surfaces[i]`, from starts[i] m (starts[0] = 0) to the
    next one's start; every patch covers both sides (a half car's road)."""

    surfaces: tuple[Surface, ...]
    starts: tuple[float, ...]

    spatial = True

    def __post_init__(self) -> None:
        if not self.starts or self.starts[0] != 0.0 or len(self.starts) != len(self.surfaces):
            raise ValueError("a spatial road needs one start per patch, the first at 0 m")
        if any(b <= a for a, b in zip(self.starts, self.starts[1:])):
            raise ValueError("patch starts must increase")

    def index_at_x(self, x: float) -> int:
        """The patch under a contact point at x (m); before 0, the first."""
        return max(0, bisect_right(self.starts, x) - 1)

    def surfaces_under(self, t: float, xs) -> tuple[Surface, ...]:
        """The surface under each wheel's contact point."""
        return tuple(self.surfaces[self.index_at_x(x)] for x in xs)

    def indices_under(self, t: float, xs) -> tuple[int, ...]:
        """The patch under each wheel's contact point."""
        return tuple(self.index_at_x(x) for x in xs)

    def changes(self, t0: float, span: float, xs, v: float) -> set[float]:
        """The instants (s after t0) within (0, span) at which a wheel reaches a patch start,
        at the speed v of the span's start."""
        if v <= 0.0:
            return set()
        reach = v * span
        return {(b - x) / v for x in xs for b in self.starts[1:] if x < b < x + reach}
