"""The fault kinds as a registry (tools/harness/faults/): every kind reads back, the CLI's help
and `abs-sim faults` are generated from the registry, and a kind planted from outside the
package parses, shows in the help and acts where it says (the link, the third node, the sensors)."""
from __future__ import annotations

import json
from dataclasses import dataclass

import pytest

from dbc.codec import Codec
from plant.sensors import DEFAULT_SENSORS, Sensors
from tools.cli import build_parser, main
from tools.harness import faults as F
from tools.harness.faults import (LINK, REGISTRY, SENSORS, THIRD_NODE, FaultError, FaultInjector,
                                  FaultKind, LinkFault, SensorFault, ThirdNode, ThirdNodeFault,
                                  parse_fault, register)
from tools.harness.faults.third_node import SCHEDULED, Attacker

#: the kinds in the order of the help and of the unknown-kind error (the order before the registry)
ORDER = ("drop", "burst", "dup", "reorder", "corrupt", "stale", "delay", "flood", "spoof", "fuzz",
         "follow", "replay", "kill", "wheel-dead", "wheel-noise", "wheel-dropout", "accel-stuck")


def _help(command: str) -> str:
    sub = next(a for a in build_parser()._actions if a.dest == "command").choices[command]
    return " ".join(next(a for a in sub._actions if "--fault" in a.option_strings).help.split())


def test_the_registry_holds_every_kind_in_the_order_of_the_messages():
    assert tuple(REGISTRY) == ORDER
    with pytest.raises(FaultError, match="one of " + ", ".join(ORDER) + r"\)$"):
        parse_fault("drip:1")


@pytest.mark.parametrize("kind", ORDER)
def test_every_kind_has_help_and_an_example_that_reads_back(kind):
    cls = REGISTRY[kind]
    f = parse_fault(cls.example)
    assert type(f) is cls and f.kind == kind and f.where == cls.where
    assert str(f) == cls.example and parse_fault(str(f)) == f
    assert cls.usage.startswith(kind) and cls.summary() and cls.help().startswith(cls.summary())


def test_a_fault_is_in_exactly_one_group():
    every = tuple(parse_fault(REGISTRY[k].example) for k in ORDER)
    bus, sensors, kills = F.bus_faults(every), F.sensor_faults(every), F.kills(every)
    assert len(bus) + len(sensors) + len(kills) == len(every)
    assert {f.where for f in bus} == {LINK, THIRD_NODE} and {f.where for f in sensors} == {SENSORS}
    assert kills == (("ecu", 2.0),)


def test_wheel_faults_name_wheels_by_position():
    assert [parse_fault(f"wheel-dead:{w}").index for w in ("front", "rear")] == [0, 1]
    with pytest.raises(FaultError, match="with WHEEL one of front, rear$"):
        parse_fault("wheel-dead:FL")  # the half vehicle has no FL


def test_the_cli_help_lists_every_kind():
    for kind in ORDER:
        usage = REGISTRY[kind].usage
        assert usage in _help("run"), usage
        assert (usage in _help("simulate")) == (kind != "kill"), usage  # simulate has no processes


def test_abs_sim_faults_describes_every_kind(capsys):
    assert main(["faults"]) == 0
    text = capsys.readouterr().out
    for kind in ORDER:
        cls = REGISTRY[kind]
        assert f"  {cls.usage}    (e.g. {cls.example})" in text and cls.summary() in text
    assert main(["faults", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert [r["kind"] for r in rows] == list(ORDER)
    assert {r["acts"] for r in rows} == set(F.WHERE)


@pytest.fixture
def planted():
    """Kinds registered from outside the package for one test, removed afterwards."""
    before = dict(REGISTRY)
    yield register
    REGISTRY.clear()
    REGISTRY.update(before)


def _plant_mute(register_):
    @register_
    @dataclass(frozen=True)
    class Mute(LinkFault):
        """Every frame of identifier ID lost (a planted test kind)."""

        kind = "mute"
        usage = "mute:ID"
        example = "mute:256"
        frame_id: int

        @classmethod
        def parse(cls, args, spec):
            if len(args) != 1 or not args[0].isdigit():
                raise FaultError(f"{spec}: mute needs ID")
            return cls(int(args[0]))

        def __str__(self):
            return f"mute:{self.frame_id}"

        def on_frame(self, deliver, sender, t, rng, last):
            return [] if deliver[0][0] == self.frame_id else None

    return Mute


def test_a_planted_kind_parses_shows_in_the_help_and_acts_on_the_link(planted, capsys):
    _plant_mute(planted)
    f = parse_fault("mute:256")
    assert str(f) == "mute:256" and F.bus_faults((f,)) == (f,)
    assert "mute:ID" in _help("simulate") and "mute:ID" in _help("run")
    assert main(["faults"]) == 0 and "mute:ID    (e.g. mute:256)" in capsys.readouterr().out
    with pytest.raises(FaultError, match="one of drop, .*, accel-stuck, mute\\)$"):
        parse_fault("nope")
    frames = [(0x100, bytes(8)), (0x101, bytes(8)), (0x100, bytes(8))]
    inj = FaultInjector((f, parse_fault("dup:1")))
    assert inj.transfer(frames, "PLANT", 0.0) == [(0x101, bytes(8))] * 2  # muted before dup
    assert inj.counts == {"mute": 2, "dup": 1}


def test_a_planted_kind_without_its_help_is_refused(planted):
    class Bare(LinkFault):
        kind = "bare"
        usage = "bare:P"
        example = "bare:1"

    with pytest.raises(ValueError, match="needs a docstring"):
        planted(Bare)
    with pytest.raises(ValueError, match="registered twice"):
        planted(REGISTRY["drop"])


def test_a_planted_third_node_kind_sends_on_the_wire(planted):
    class Beacon(Attacker):
        phase = SCHEDULED  # after the babbling ones, whatever the order given

        def __init__(self, fault, node):
            self.fault, self.node = fault, node

        def frames(self, k):
            return [(self.fault.frame_id, bytes([k % 256]))]

    @planted
    @dataclass(frozen=True)
    class Chirp(ThirdNodeFault):
        """One frame of ID each period (a planted test kind)."""

        kind = "chirp"
        usage = "chirp:ID"
        example = "chirp:5"
        frame_id: int

        @classmethod
        def parse(cls, args, spec):
            return cls(int(args[0]))

        def __str__(self):
            return f"chirp:{self.frame_id}"

        def attach(self, node):
            return Beacon(self, node)

    node = ThirdNode((parse_fault("chirp:5"), parse_fault("flood:0x000:400")), 0, Codec(), 0.005)
    assert node.frames(0) == [(0, bytes(8)), (0, bytes(8)), (5, b"\x00")]  # the babbler first
    assert node.frames(1) == [(0, bytes(8)), (0, bytes(8)), (5, b"\x01")] and node.sent == 6


def test_a_planted_sensor_kind_acts_in_the_plant_at_its_start(planted):
    @planted
    @dataclass(frozen=True)
    class Freeze(SensorFault):
        """Both wheel readings held from START (a planted test kind)."""

        kind = "freeze"
        usage = "freeze:START"
        example = "freeze:0.02"
        start: float = 0.0

        @classmethod
        def parse(cls, args, spec):
            return cls(float(args[0]))

        def __str__(self):
            return f"freeze:{self.start}"

        def act(self, sensors):
            for wheel in sensors.wheels:
                wheel.dead = True

    f = parse_fault("freeze:0.02")
    assert F.sensor_faults((f,)) == (f,) and F.bus_faults((f,)) == ()
    s = Sensors(DEFAULT_SENSORS, 0.3, (90.0, 90.0), 0.0, 0.005, (f,))
    readings = []
    for k in range(60):
        s.advance(k * 0.005, (90.0, 90.0), (90.0, 90.0), 27.0, 27.0)
        readings.append(s.omega)
    assert all(r[0] > 80.0 for r in readings[:4])  # before 0.02 s: edges
    assert readings[-1] == (0.0, 0.0)  # dead from 0.02 s: 0 after the dropout time


def test_every_kind_is_a_fault_kind():
    assert all(issubclass(cls, FaultKind) for cls in REGISTRY.values())
