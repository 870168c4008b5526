"""The bus between the plant node and the ECU node, period by period, with the faults in one place.

`BusLink` is what the bus does to the frames of one period (tools/harness/faults/):
the third node's frames (the kinds acting as a third node), the seeded
injector in front of each receiver's validation (the kinds acting on the
link), and the count of third-node frames each receiver accepted. Every
driver goes through it: the in-memory loop of `abs-sim simulate`
(tools/harness/closedloop.py, one link for both directions), the ECU process
(ecu/__main__.py, through `EcuPort`) and the plant process
(plant/__main__.py), one link each in its receiving direction. Each sender
has its own seeded random stream, so the same seed gives the same draws in
one process or in two.

Period k on the wire: the third node's frames, the plant's (WHEEL_SPEEDS
last), the ECU's (ECU_DIAG last). Without bus faults the link only hands
the frames over: the ECU cycles on WHEEL_SPEEDS. With bus faults the ECU
cycles on its own period clock, t = k times the period.
"""
from __future__ import annotations

from dataclasses import replace
from typing import TYPE_CHECKING

from dbc.codec import Codec
from dbc.rx import TRIGGER, count_accepted
from tools.harness.faults import DEFAULT_BITRATE, THIRD_NODE, FaultInjector, ThirdNode, bus_faults

if TYPE_CHECKING:  # names only: the plant process does not load the ECU's code, nor the ECU's the plant's
    from ecu.node import EcuNode
    from plant.node import PlantNode


class BusLink:
    """The third node, the fault injector and the accepted third-node frames of one bus.

    `db` is the cantools database (the third node encodes with its own Codec of it);
    `bitrate` (bit/s) is the bus capacity of the flood model, 500 kbit/s unless given."""

    def __init__(self, faults=(), seed: int = 0, db=None, period: float = 0.005,
                 bitrate: int | None = None, origin: float = 0.0) -> None:
        """`origin`: s of the run before the stop's t = 0 (a scenario's drive, `cruise_s`): a
        fault's positive start time counts from the brake application, as the traces' time;
        a start of 0 is the run's first period."""
        self.faults = tuple(replace(f, start=f.start + origin) if f.start > 0 else f
                            for f in bus_faults(faults))
        self.period = period
        self.bitrate = bitrate or DEFAULT_BITRATE
        self.injector = FaultInjector(self.faults, seed, self.bitrate, period) if self.faults else None
        self.third = (ThirdNode(self.faults, seed, Codec(db), period, self.bitrate)
                      if any(f.where == THIRD_NODE for f in self.faults) else None)
        self.accepted: dict[str, dict[str, int]] = {"ecu": {}, "plant": {}}  # by receiver, by message
        self.ecu_last: list = []  # the ECU's frames of the previous period (flood model)
        self._wire_k, self._wire = -1, []
        self._watched = {"PLANT": -1, "ECU": -1}  # the last period each sender's frames were watched

    @property
    def clocked(self) -> bool:
        """Whether the ECU cycles on its own period clock (bus faults) instead of on WHEEL_SPEEDS."""
        return self.injector is not None

    def wire(self, k: int) -> list:
        """The third node's frames of period k, [(can_id, payload), ...] ([] without one);
        periods in order 0, 1, 2, ..., each asked for as often as needed."""
        if self.third is None:
            return []
        if k != self._wire_k:
            if k != self._wire_k + 1:  # its random stream and counters go period by period
                raise ValueError(f"the third node's period {k} asked for after {self._wire_k}")
            self._wire_k, self._wire = k, self.third.frames(k)
        return self._wire

    def watch(self, sender: str, k: int, frames: list) -> None:
        """The genuine frames `sender` put on the wire in period k, for the third node's
        watching attackers (follow, replay); once per sender and period, however many
        drivers hand them over (simulate's one link sees both directions)."""
        if self.third is None or not self.third.watchers or self._watched[sender] >= k:
            return
        self._watched[sender] = k
        self.third.observe(frames)

    def to_ecu(self, ecu: EcuNode, k: int, frames: list) -> list:
        """Period k at the ECU: `frames` as they came off the bus (the third node's first, then
        the plant's up to its WHEEL_SPEEDS) -> the ECU's frames of the period."""
        if not self.clocked:
            return ecu.run_period(frames)
        t = k * self.period
        wire = self.wire(k)
        for fid, data in frames[:len(wire)]:
            count_accepted(self.accepted["ecu"], ecu.rx, fid, ecu.feed(fid, data, t))
        self.watch("PLANT", k, frames[len(wire):])
        plant_frames = self.injector.transfer(frames[len(wire):], "PLANT", t, wire, self.ecu_last)
        self.ecu_last = ecu.run_period(plant_frames, t)
        self.watch("ECU", k, self.ecu_last)
        return self.ecu_last

    def to_plant(self, plant: PlantNode, k: int, sent: list, frames: list) -> list:
        """Period k at the plant: it hears the third node's frames, then the ECU's `frames` as
        they came off the bus (after its own `sent` ones, for the flood model) pass the
        injector; PlantNode.run_period -> the plant's frames of period k + 1 ([] once stopped)."""
        wire = self.wire(k)
        self.watch("PLANT", k, sent)
        self.watch("ECU", k, frames)
        for fid, data in wire:
            count_accepted(self.accepted["plant"], plant.rx, fid, plant.receive(fid, data))
        if self.injector is not None:
            frames = self.injector.transfer(frames, "ECU", k * self.period, wire, sent)
        return plant.run_period(frames)

    def report(self, receiver: str | None = None) -> dict:
        """What the faults did: `faults_applied` (by kind) and, with a third node, `third_node`
        {"sent": n, "accepted": ...}: the accepted frames by message of `receiver` ("ecu" or
        "plant": a process's own link), or of both {"ecu": {...}, "plant": {...}} (None: the
        in-memory bus); {} without bus faults."""
        out: dict = {}
        if self.injector is not None:
            out["faults_applied"] = dict(self.injector.counts)
        if self.third is not None:
            accepted = self.accepted if receiver is None else self.accepted[receiver]
            out["third_node"] = {"sent": self.third.sent, "accepted": accepted}
        return out


class EcuPort:
    """The ECU process's side of the link: frames one at a time off the bus. Without bus faults
    each goes to the node at once (its cycle runs on an accepted WHEEL_SPEEDS); with them a
    period closes at the plant's WHEEL_SPEEDS after the third node's frames of it (their number follows from
    the seed), so a frame the injector later drops never stalls the handshake; only an
    authentic one (dbc/rx.py `peek`) closes it, so no other sender can."""

    def __init__(self, node: EcuNode, link: BusLink) -> None:
        self.node = node
        self.link = link
        self.trigger = node.codec.by_name[TRIGGER].frame_id
        self.k = 0
        self.frames: list = []

    def push(self, frame_id: int, data: bytes) -> list:
        """One received frame; the ECU's frames when it closes a period, [] otherwise."""
        if not self.link.clocked:  # no bus faults: each frame as it comes, a cycle on the trigger
            return self.node.receive(frame_id, data)
        self.frames.append((frame_id, data))
        if frame_id != self.trigger or len(self.frames) <= len(self.link.wire(self.k)):
            return []
        if self.node.rx.peek(frame_id, data) is None:  # forged or replayed: not the plant's
            return []
        out = self.link.to_ecu(self.node, self.k, self.frames)
        self.k += 1
        self.frames = []
        return out
