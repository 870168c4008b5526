"""The controller registry: the built-in controllers and those of installed packages.

The built-ins are the table BUILTINS below; an installed package adds one by
declaring a ControllerSpec (ecu/contract.py) under the entry-point group
`virtual_abs_ecu.controllers` in its pyproject.toml, e.g.

    [project.entry-points."virtual_abs_ecu.controllers"]
    pid-slip = "pid_slip:SPEC"

as python-can finds its interfaces through `can.interface`. The two are merged:
the built-ins first (a plug-in cannot take a built-in's name), then the
plug-ins by name. Plug-ins are imported only when their spec is wanted (their
names are known without importing them); one that fails to import, or is not a
ControllerSpec, is reported as one line (RegistryError, `problems()`), never a
traceback. A new built-in controller is one more BUILTINS entry (and its tests).
"""
from __future__ import annotations

from importlib.metadata import entry_points

from ecu.baselines import BangBang, NoAbs, ThresholdAbs
from ecu.calibration import BAR
from ecu.contract import (ENTRY_POINT_GROUP, ControllerInputs, ControllerSpec, FloatController,
                          FloatRefSpeedRaw, contract_problem)
from ecu.firmware.calibration_q import derive, derive_peak, derive_refspeed
from ecu.firmware.controller import FixedOdafnc
from ecu.firmware.output import EcuOutput
from ecu.firmware.qformat import Q8, Q15
from ecu.floatref.controller import FloatOdafnc
from ecu.calibration.refspeed import from_odafnc

#: Every scenario of plant/scenarios/: the built-in ABS controllers keep every wheel
#: unlocked above the cut-off on all of them (measured: wheel_lock_s = 0 in each).
ALL_SCENARIOS = ("custom-split", "dry-heavy", "jump-dry-ice", "jump-dry-ice-early",
                 "jump-dry-ice-wet", "jump-dry-snow-fast", "jump-ice-dry", "paper", "reverse",
                 "snow-ice", "wet-to-dry-60")


class RegistryError(ValueError):
    """An unknown controller name, or a plug-in that cannot be used: one line."""


class FixedOdafncController:
    """The fixed-point ODAFNC (ecu/firmware/controller.py) in the contract: its step on the
    raw inputs as they are, its record to the frames unchanged."""

    def __init__(self, cal, onboard: bool = False) -> None:
        self.cal = cal
        self.fw = FixedOdafnc(derive(cal), derive_refspeed(from_odafnc(cal)),
                              peak=derive_peak(cal) if onboard else None)
        self.refspeed = self.fw.refspeed

    def step(self, inputs: ControllerInputs) -> EcuOutput:
        """One firmware step; its (reused) raw record."""
        i = inputs
        return self.fw.step(i.tick, i.wheel_raw, i.v_ref_raw, i.ref_raw, i.demand_raw, i.valid)

    def theta_si(self) -> list:
        """theta per channel, Pa/s: the firmware's Q8 bar/s times BAR / Q8."""
        return [[int(x) * BAR / Q8 for x in row] for row in self.fw.theta]

    def onboard_reference(self) -> tuple | None:
        """(y_m, s_hat) per channel of the onboard estimator (ecu/firmware/peak_slip.py)."""
        peak = self.fw.peak
        if peak is None:
            return None
        return tuple(y / Q15 for y in peak.y_m_q15), tuple(s / Q15 for s in peak.s_hat_q15)


def _float_odafnc(cal, onboard: bool = False) -> FloatController:
    """The float64 reference ODAFNC, reading the probe window of its own estimator."""
    refspeed = FloatRefSpeedRaw(cal)
    return FloatController(FloatOdafnc(cal, onboard=onboard, refspeed=refspeed.est), refspeed)


def _baseline(cls):
    """The factory of a float baseline: it cannot release a wheel, so no probe window."""
    def build(cal, onboard: bool = False) -> FloatController:
        return FloatController(cls(cal), FloatRefSpeedRaw(cal, probe=False))
    build.__doc__ = f"The {cls.__name__} baseline behind the contract."
    return build


#: The built-in controllers, by their ECU name (`python -m ecu --ecu NAME`; the ODAFNC's
#: two are `--controller odafnc --ecu fixed|float`), in the order they are listed.
BUILTINS = (
    ControllerSpec("fixed", "abs", "the ODAFNC of the paper, fixed-point firmware (ecu/firmware/)",
                   FixedOdafncController, allocation_free=True, onboard_reference=True,
                   has_theta=True, family="odafnc", variant="fixed", abs_scenarios=ALL_SCENARIOS),
    ControllerSpec("float", "abs", "the ODAFNC of the paper, float64 reference (ecu/floatref/)",
                   _float_odafnc, onboard_reference=True, has_theta=True, family="odafnc",
                   variant="float", abs_scenarios=ALL_SCENARIOS),
    ControllerSpec("bang-bang", "baseline",
                   "build below the reference slip, dump above it (MATLAB's sldemo_absbrake)",
                   _baseline(BangBang), abs_scenarios=ALL_SCENARIOS),
    ControllerSpec("no-abs", "baseline", "plain braking: valves de-energised, the wheels lock",
                   _baseline(NoAbs), is_abs=False, abs_scenarios=()),
    ControllerSpec("threshold", "baseline",
                   "production-style rule-based ABS after the Bosch control cycle",
                   _baseline(ThresholdAbs), abs_scenarios=ALL_SCENARIOS),
)
_BUILTIN = {spec.name: spec for spec in BUILTINS}
#: Names a plug-in cannot take: the built-ins' and their --controller names (odafnc).
RESERVED = frozenset(_BUILTIN) | {spec.family for spec in BUILTINS}
_loaded: dict = {}  # entry-point name -> ControllerSpec or the line saying why not
_registered: dict = {}  # name -> ControllerSpec registered in this process (register)


def register(spec: ControllerSpec) -> None:
    """Add a controller in this process, as an installed plug-in would be (a test's, or a
    script's own); RegistryError if it breaks the contract or takes a built-in's name."""
    problem = contract_problem(spec)
    if problem is None and spec.name in RESERVED:
        problem = "the name of a built-in"
    if problem is not None:
        raise RegistryError(f"controller {getattr(spec, 'name', spec)!r}: {problem}")
    _registered[spec.name] = spec


def unregister(name: str) -> None:
    """Take back a controller added by register (no effect on built-ins and plug-ins)."""
    _registered.pop(name, None)


def _plugin_points() -> dict:
    """The entry points of the group by name (not imported), built-in names left out."""
    return {ep.name: ep for ep in entry_points(group=ENTRY_POINT_GROUP)
            if ep.name not in RESERVED and ep.name not in _registered}


def _load(ep) -> ControllerSpec | str:
    """The plug-in's spec, or one line saying why it cannot be used (cached)."""
    if ep.name not in _loaded:
        where = f"controller plug-in {ep.name!r} ({ep.value})"
        try:
            obj = ep.load()
        except Exception as exc:  # noqa: BLE001 - any failure of a third party's import
            _loaded[ep.name] = f"{where}: cannot be loaded: {type(exc).__name__}: {exc}"
        else:
            problem = contract_problem(obj)
            if problem is None and obj.name != ep.name:
                problem = f"declares the name {obj.name!r}"
            _loaded[ep.name] = obj if problem is None else f"{where}: {problem}"
    return _loaded[ep.name]


def source(name: str) -> str:
    """Where controller `name` comes from: built-in, registered (in this process) or its
    entry point's value (package:object)."""
    if name in _BUILTIN:
        return "built-in"
    if name in _registered:
        return "registered"
    ep = _plugin_points().get(name)
    return ep.value if ep is not None else "unknown"


def names() -> tuple[str, ...]:
    """Every registered ECU controller name, built-ins first (plug-ins are not imported)."""
    return tuple(_BUILTIN) + tuple(sorted({*_plugin_points(), *_registered}))


def shadowing() -> list[str]:
    """One line per plug-in that declares a built-in's name (it is ignored)."""
    return [f"controller plug-in {ep.name!r} ({ep.value}): the name of a built-in; ignored"
            for ep in entry_points(group=ENTRY_POINT_GROUP) if ep.name in RESERVED]


def spec(name: str) -> ControllerSpec:
    """The spec of ECU controller `name`; RegistryError (one line) if unknown or unusable."""
    if name in _BUILTIN:
        return _BUILTIN[name]
    if name in _registered:
        return _registered[name]
    ep = _plugin_points().get(name)
    if ep is None:
        raise RegistryError(f"unknown ECU controller {name!r} (one of {', '.join(names())})")
    found = _load(ep)
    if isinstance(found, str):
        raise RegistryError(found)
    return found


def specs() -> tuple[list[ControllerSpec], list[str]]:
    """Every usable spec (built-ins first, then plug-ins by name) and one line per unusable one."""
    good, bad = list(BUILTINS), shadowing()
    points = _plugin_points()
    for name in names()[len(BUILTINS):]:
        found = _registered[name] if name in _registered else _load(points[name])
        (bad if isinstance(found, str) else good).append(found)
    return good, bad


def families() -> tuple[str, ...]:
    """The `--controller` names of the ECU controllers, in registry order (no duplicates)."""
    out: list[str] = []
    for name in names():
        family = _BUILTIN[name].family if name in _BUILTIN else name
        if family not in out:
            out.append(family)
    return tuple(out)


def variants(family: str) -> tuple[str, ...]:
    """The `--ecu` values of a built-in family with several implementations (odafnc: fixed,
    float); () for a controller with one."""
    return tuple(s.variant for s in BUILTINS if s.family == family and s.variant)


def family_specs(family: str) -> list[ControllerSpec]:
    """The specs a `--controller` name stands for (the ODAFNC's two; one otherwise)."""
    found = [s for s in BUILTINS if s.family == family]
    return found or [spec(family)]


def declares(family: str, prop: str) -> bool:
    """Whether every implementation of `--controller family` declares `prop` (is_abs,
    onboard_reference, allocation_free, has_theta)."""
    return all(getattr(s, prop) for s in family_specs(family))


def ecu_variants() -> tuple[str, ...]:
    """Every `--ecu` value of the built-ins (fixed, float)."""
    return tuple(dict.fromkeys(s.variant for s in BUILTINS if s.variant))


def resolve(family: str, variant: str) -> str:
    """The ECU controller name for `--controller family --ecu variant` (the variant matters
    only for a family with several); RegistryError if the variant is not one of them."""
    choices = variants(family)
    if choices:
        if variant not in choices:
            raise RegistryError(f"--ecu must be one of {', '.join(choices)}, got {variant!r}")
        return next(s.name for s in BUILTINS if s.family == family and s.variant == variant)
    return family
