"""The fault kinds by name: the base every kind implements, the registry and `parse_fault`.

A kind is one frozen dataclass registered with `@register`. It carries its name
(`kind`), its syntax (`usage`), a spec of it (`example`), its help (the class
docstring: the first line a summary), where it acts (`where`), `parse` (the
arguments after the name -> an
instance, FaultError naming the problem in one line) and `__str__` (the spec
again, every number at full precision: parse_fault(str(f)) == f). Where it acts
decides who applies it:

  link        the seeded injector in front of each receiver (injector.py, `LinkFault`)
  third node  a node of its own on the bus (third_node.py, `ThirdNodeFault`)
  sensors     the plant's sensors: plant/sensors.py calls its `act` at its start
              (sensor_kinds.py, `SensorFault`)
  launcher    the process launcher of `abs-sim run` (process_kinds.py)

The registry's order is the order of the help and of the error for an unknown
kind: the order in which the kinds' modules register them (faults/__init__.py).
"""
from __future__ import annotations

import inspect
from typing import ClassVar

from tools.harness.faults.args import FaultError

LINK = "link"
THIRD_NODE = "third node"
SENSORS = "sensors"
LAUNCHER = "launcher"
#: where a kind acts, in the order of the help
WHERE = (LINK, THIRD_NODE, SENSORS, LAUNCHER)
#: each place as the help names it
PLACES = {LINK: "on the link (in front of each receiver)", THIRD_NODE: "as a third node on the bus",
          SENSORS: "in the plant's sensors", LAUNCHER: "by the launcher (abs-sim run only)"}
#: a spec longer than this is quoted shortened, so the message stays one readable line
_MAX_QUOTED = 60


class FaultKind:
    """One kind of fault; an instance is one parsed --fault spec (frozen, comparable)."""

    kind: ClassVar[str]
    usage: ClassVar[str]  # the syntax, e.g. "drop:P"
    example: ClassVar[str]  # a spec of it, as str() gives it back, e.g. "drop:0.05"
    where: ClassVar[str]
    #: its frames take the bus's capacity, so scheduled frames behind them can be lost
    #: (the injector's bus-capacity model)
    starves: ClassVar[bool] = False
    #: s: when the fault begins; kinds with a START argument have it as a field
    start: float = 0.0

    @classmethod
    def parse(cls, args: list[str], spec: str) -> FaultKind:
        """The fault of the arguments after the kind's name (`spec` quoted in errors)."""
        raise NotImplementedError

    @classmethod
    def summary(cls) -> str:
        """The help's first line."""
        return cls.help().splitlines()[0]

    @classmethod
    def help(cls) -> str:
        """The help text: the class docstring."""
        return inspect.cleandoc(cls.__doc__ or "")


#: every kind by name, in the order registered
REGISTRY: dict[str, type[FaultKind]] = {}


def register(cls: type[FaultKind]) -> type[FaultKind]:
    """Add a kind to the registry (a class decorator); a name taken twice is a bug."""
    if cls.kind in REGISTRY:
        raise ValueError(f"fault kind {cls.kind!r} registered twice")
    if cls.where not in WHERE or not cls.__doc__ or not (cls.usage.startswith(cls.kind)
                                                         and cls.example.startswith(cls.kind)):
        raise ValueError(f"fault kind {cls.kind!r} needs a docstring, a usage, an example and "
                         f"one of {WHERE}")
    REGISTRY[cls.kind] = cls
    return cls


def kinds(*where: str) -> tuple[type[FaultKind], ...]:
    """The registered kinds acting in `where` (all of them without an argument)."""
    return tuple(k for k in REGISTRY.values() if not where or k.where in where)


def parse_fault(spec: str) -> FaultKind:
    """'drop:0.05' -> its fault; FaultError naming the problem otherwise (in one short line)."""
    kind, _, rest = spec.partition(":")
    if len(spec) > _MAX_QUOTED:
        spec = spec[:40] + f"...({len(spec)} characters)"
    if kind not in REGISTRY:
        raise FaultError(f"{spec}: unknown fault kind {kind!r} (one of {', '.join(REGISTRY)})")
    return REGISTRY[kind].parse(rest.split(":") if rest else [], spec)


def bus_faults(faults) -> tuple[FaultKind, ...]:
    """The faults that act on frames: on the link and by the third node."""
    return tuple(f for f in faults if f.where in (LINK, THIRD_NODE))


def sensor_faults(faults) -> tuple[FaultKind, ...]:
    """The faults of the sensors (for the plant node: plant/sensors.py acts on them)."""
    return tuple(f for f in faults if f.where == SENSORS)


def node_faults(specs, mode: str) -> tuple[FaultKind, ...]:
    """The --fault arguments of a node process; FaultError (one line) if one is bad or if bus
    faults are asked for outside lockstep."""
    try:
        faults = tuple(parse_fault(spec) for spec in specs)
    except FaultError as exc:
        raise FaultError(f"bad --fault {exc}") from None
    if bus_faults(faults) and mode != "lockstep":
        raise FaultError("bus faults (--fault) need --mode lockstep")
    return faults


def usages(*where: str) -> str:
    """The syntax of the kinds acting in `where` (all without an argument), comma-separated:
    the list of the CLI's --fault help."""
    return ", ".join(k.usage for k in kinds(*where))


def describe(*where: str) -> str:
    """Every kind acting in `where` (all without an argument): its syntax, then its help
    indented, grouped by where it acts (`abs-sim faults`)."""
    blocks = []
    for place in WHERE:
        group = [k for k in kinds(*where) if k.where == place]
        if not group:
            continue
        block = [f"acting {PLACES[place]}:"]
        for k in group:
            block.append(f"  {k.usage}    (e.g. {k.example})")
            block += [f"      {line}" if line else "" for line in k.help().splitlines()]
        blocks.append("\n".join(block))
    return "\n\n".join(blocks)
