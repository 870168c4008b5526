"""The kind the launcher of `abs-sim run` carries out: a process killed mid-run.

The launcher (tools/harness/launcher.py) takes `kills(faults)`, (process,
simulated time) pairs, and sends SIGKILL once the plant's simulated time reaches
each; `abs-sim simulate` has no processes and refuses the kind.
"""
from __future__ import annotations

from dataclasses import dataclass

from tools.harness.faults.args import FaultError, num, seconds
from tools.harness.faults.registry import LAUNCHER, FaultKind, register

PROCESSES = ("ecu", "plant", "hub", "logger")


@register
@dataclass(frozen=True)
class Kill(FaultKind):
    """(abs-sim run only) SIGKILL the process PROC (ecu, plant, hub,
    logger) once the simulated time reaches T s."""

    kind = "kill"
    usage = "kill:PROC@T"
    example = "kill:ecu@2"
    where = LAUNCHER
    process: str
    at: float

    @classmethod
    def parse(cls, args, spec):
        """kill:PROC@T."""
        proc, at, when = ":".join(args).partition("@")
        if proc not in PROCESSES or not at:
            raise FaultError(f"{spec}: kill needs PROC@T with PROC one of {', '.join(PROCESSES)}")
        return cls(proc, seconds(when, spec, "T"))

    def __str__(self) -> str:
        return f"kill:{self.process}@{num(self.at)}"


def kills(faults) -> tuple[tuple[str, float], ...]:
    """The launcher's kills among `faults`: (process, simulated time s), in the order given."""
    return tuple((f.process, f.at) for f in faults if isinstance(f, Kill))
