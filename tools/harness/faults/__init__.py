"""Deterministic fault injection (`--fault KIND[:ARGS]`, repeatable): a registry of kinds.

Every kind is one class: its syntax and help text, its parse and its effect,
where it acts (registry.py):

* on the link (link_kinds.py): `FaultInjector.transfer(frames, sender, t, wire)`
  takes the frames one node (PLANT or ECU) puts on the bus in one period and
  returns what the other node receives. It sits in front of each receiver's
  validation, applied in one place (tools/harness/link.py, `BusLink`): in the
  in-memory bus of `abs-sim simulate` and, in `abs-sim run`, inside the
  receiving process (plant/__main__.py, ecu/__main__.py), so both see the same
  frames for the same seed;
* as a third node on the bus (third_node.py): `ThirdNode.frames(k)`, ahead of
  the plant's frames in period k (in `abs-sim run` the plant process sends them);
* in the plant's sensors (sensor_kinds.py): plant/sensors.py calls the fault's
  `act` at its start;
* by the launcher of `abs-sim run` (process_kinds.py): `kills`.

Everything is seeded (random.Random), so a run is reproducible. `describe()`
gives every kind's syntax and help (`abs-sim faults`); the CLI's --fault help
lists `usages()`.

A new kind: one class in the module of where it acts, decorated `@register`
(a frozen dataclass with `kind`, `usage`, `example`, a docstring, `parse`, `__str__` and
its effect: `on_frame`/`on_item`/`on_period`, `attach`, or `act`), and its tests.
A kind acting somewhere new needs a module imported below.
"""
from __future__ import annotations

from tools.harness.faults.args import FaultError
from tools.harness.faults.injector import DEFAULT_BITRATE, NODES, FaultInjector, LinkFault
from tools.harness.faults.registry import (LAUNCHER, LINK, REGISTRY, SENSORS, THIRD_NODE, WHERE,
                                           FaultKind, bus_faults, describe, kinds, node_faults,
                                           parse_fault, register, sensor_faults, usages)
# the kinds register in this order: the order of the help and of an unknown kind's error
from tools.harness.faults.link_kinds import Burst, Corrupt, Delay, Drop, Dup, Reorder, Stale
from tools.harness.faults.third_node import (ADVERSARIAL, Flood, Follow, Fuzz, Replay, Spoof,
                                             ThirdNode, ThirdNodeFault)
from tools.harness.faults.process_kinds import PROCESSES, Kill, kills
from tools.harness.faults.sensor_kinds import (AccelStuck, SensorFault, WheelDead, WheelDropout,
                                               WheelNoise)

__all__ = ["ADVERSARIAL", "DEFAULT_BITRATE", "LAUNCHER", "LINK", "NODES", "PROCESSES", "REGISTRY",
           "SENSORS", "THIRD_NODE", "WHERE", "AccelStuck", "Burst", "Corrupt", "Delay", "Drop", "Dup",
           "FaultError", "FaultInjector", "FaultKind", "Flood", "Follow", "Fuzz", "Kill", "LinkFault",
           "Reorder", "Replay", "SensorFault", "Spoof", "Stale", "ThirdNode", "ThirdNodeFault",
           "WheelDead", "WheelDropout", "WheelNoise", "bus_faults", "describe", "kills", "kinds",
           "node_faults", "parse_fault", "register", "sensor_faults", "usages"]
