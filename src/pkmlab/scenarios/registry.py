"""What a scenario file may name: robot presets and families, controllers, estimators, trajectories,
plant models.

One record per building block (``pkmlab.blocks``), no factories beyond a ``build`` callable per
record. pkmlab's own blocks are declared next to their code, in the ``BLOCKS`` tuple of their module
(``control/``, ``estimation/``, ``plant/``, ``trajectories/``), and collected here: adding a
controller is one module in ``control/``, a plant variant one module in ``plant/``. A controller or
trajectory defined outside the package registers itself with the ``register_*`` functions, either

- from a module a scenario names in its ``imports = ["my_module"]`` list (imported before the
  scenario is checked; the scenario file's folder is searched first), or
- by a Python entry point in the group ``pkmlab.controllers`` / ``pkmlab.trajectories`` whose
  object is a callable taking no argument that calls the ``register_*`` functions below.

Families: ``five_bar`` (planar, 2 joints, joint-space controllers: PAR2) and ``delta`` (the Delta
family: n >= 3 legs, 3 translations, Cartesian-space controllers: R4, Delta).
"""

from __future__ import annotations

import importlib
import importlib.metadata
import inspect
import pkgutil
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..blocks import ControllerKind, EstimatorKind, PlantKind, TrajectoryKind
from ..robots.delta_family import DeltaFamily, DeltaFamilyParams, delta_params, r4_params
from ..robots.par2 import Par2, Par2Params
from .tables import ScenarioError, closest

FAMILIES = ("five_bar", "delta")


@dataclass(frozen=True)
class RobotFamily:
    name: str
    params: type  # the frozen parameter dataclass
    make: Callable  # make(params, name) -> robot model
    required: tuple[str, ...]  # fields a robot given without preset must list


@dataclass(frozen=True)
class RobotPreset:
    name: str
    family: str
    params: Callable  # () -> params


ROBOT_FAMILIES: dict[str, RobotFamily] = {}
ROBOT_PRESETS: dict[str, RobotPreset] = {}
CONTROLLERS: dict[tuple[str, str], ControllerKind] = {}
ESTIMATORS: dict[tuple[str, str], EstimatorKind] = {}
TRAJECTORIES: dict[tuple[str, str], TrajectoryKind] = {}
PLANTS: dict[tuple[str, str], PlantKind] = {}


def register_controller(rec: ControllerKind) -> None:
    CONTROLLERS[(rec.family, rec.kind)] = rec


def register_estimator(rec: EstimatorKind) -> None:
    ESTIMATORS[(rec.family, rec.kind)] = rec


def register_trajectory(rec: TrajectoryKind) -> None:
    TRAJECTORIES[(rec.family, rec.kind)] = rec


def register_plant(rec: PlantKind) -> None:
    PLANTS[(rec.family, rec.kind)] = rec


_REGISTER = {ControllerKind: register_controller, EstimatorKind: register_estimator,
             TrajectoryKind: register_trajectory, PlantKind: register_plant}


def register(rec) -> None:
    """Register any block record (ControllerKind, EstimatorKind, TrajectoryKind, PlantKind)."""
    try:
        _REGISTER[type(rec)](rec)
    except KeyError:
        raise TypeError(f"not a pkmlab block record: {rec!r}") from None


def collect(package) -> None:
    """Register the ``BLOCKS`` every module of ``package`` declares (pkmlab's own blocks live next to
    their code: a controller module in control/ lists its ControllerKind records, and so on)."""
    for info in pkgutil.iter_modules(package.__path__):
        mod = importlib.import_module(f"{package.__name__}.{info.name}")
        for rec in getattr(mod, "BLOCKS", ()):
            register(rec)


def trajectory_params(rec: TrajectoryKind) -> dict[str, inspect.Parameter]:
    """The keyword parameters of a trajectory kind beyond the acceleration and the cycles."""
    sig = inspect.signature(rec.make)
    return {k: p for k, p in sig.parameters.items()
            if k not in ("peak_acceleration_g", "n_cycles", "law") and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}


# -- built-in blocks ----------------------------------------------------------------------------

OPTIONAL_ROBOT_FIELDS = ("leg_heights", "base_radii", "plate_radii", "gravity", "payload_mass", "dry_friction_velocity", "working_mode",
                        "assembly_mode")
"""Fields a robot given without preset may leave out (their defaults are conventions, not a robot's
values); every other field must be listed, so that no preset's mass or friction slips in unseen."""


def _required(cls) -> tuple[str, ...]:
    import dataclasses

    return tuple(f.name for f in dataclasses.fields(cls) if f.init and f.name not in OPTIONAL_ROBOT_FIELDS)


ROBOT_FAMILIES["five_bar"] = RobotFamily("five_bar", Par2Params, lambda p, name: Par2(p), _required(Par2Params))
ROBOT_FAMILIES["delta"] = RobotFamily("delta", DeltaFamilyParams, lambda p, name: DeltaFamily(p, name=name),
                                      _required(DeltaFamilyParams))
for _p in (RobotPreset("par2", "five_bar", Par2Params), RobotPreset("r4", "delta", r4_params),
           RobotPreset("delta", "delta", delta_params)):
    ROBOT_PRESETS[_p.name] = _p

from .. import control, estimation, plant, trajectories  # noqa: E402

for _pkg in (control, estimation, plant, trajectories):
    collect(_pkg)

_BUILTIN = {id(r) for r in (*CONTROLLERS.values(), *ESTIMATORS.values(), *TRAJECTORIES.values(), *PLANTS.values())}


def is_builtin(rec) -> bool:
    """Whether ``rec`` is one of pkmlab's own blocks (compiled loops exist for those)."""
    return id(rec) in _BUILTIN


# -- lookups (entry points loaded once, on the first miss) ---------------------------------------

_ENTRY_POINTS_LOADED = False


def load_entry_points() -> None:
    global _ENTRY_POINTS_LOADED
    if _ENTRY_POINTS_LOADED:
        return
    _ENTRY_POINTS_LOADED = True
    for group in ("pkmlab.controllers", "pkmlab.trajectories"):
        for ep in importlib.metadata.entry_points(group=group):
            try:
                ep.load()()
            except Exception as e:  # a broken plug-in must not break pkmlab
                print(f"pkmlab: warning: entry point {ep.name!r} of {group} failed: {e}", file=sys.stderr)


def import_modules(names, folder: Path | None, path: str = "imports") -> None:
    """Import the modules a scenario lists (they register their blocks); ``folder`` is searched first."""
    added = folder is not None and str(folder) not in sys.path
    if added:
        sys.path.insert(0, str(folder))
    try:
        for i, name in enumerate(names):
            try:
                importlib.import_module(name)
            except Exception as e:
                raise ScenarioError(f"{path}[{i}]", "an importable Python module that registers pkmlab blocks", name,
                                    hint=f"{type(e).__name__}: {e}") from None
    finally:
        if added:  # the modules stay imported; the folder does not stay on everyone's path
            sys.path.remove(str(folder))


def _lookup(table: dict, family: str, kind: str, what: str, path: str):
    if (family, kind) not in table:
        load_entry_points()
    if (family, kind) in table:
        return table[(family, kind)]
    valid = [k for f, k in table if f == family]
    other = [f for f, k in table if k == kind]
    a = "an" if what[0] in "aeiou" else "a"
    guess = closest(kind, valid)
    hint = (f"{kind!r} is a {other[0]} {what}, not a {family} one" if other
            else f"unknown {what} {kind!r} for the {family} family" + (f"; {guess}" if guess.startswith("did") else ""))
    raise ScenarioError(path, f"{a} {what} of the {family} family ({', '.join(valid)})", kind, hint=hint)


def controller(family: str, kind: str, path: str = "kind") -> ControllerKind:
    return _lookup(CONTROLLERS, family, kind, "controller", path)


def estimator(family: str, kind: str, path: str = "kind") -> EstimatorKind:
    return _lookup(ESTIMATORS, family, kind, "estimator", path)


def trajectory(family: str, kind: str, path: str = "kind") -> TrajectoryKind:
    return _lookup(TRAJECTORIES, family, kind, "trajectory", path)


def plant_kind(family: str, kind: str, path: str = "plant.model") -> PlantKind:
    return _lookup(PLANTS, family, kind, "plant model", path)


def describe() -> dict[str, Any]:
    """Everything registered, for `pkmlab list --blocks` and the docs."""
    load_entry_points()
    return {
        "robots": {k: v.family for k, v in ROBOT_PRESETS.items()},
        "controllers": {f"{f}:{k}": r.description for (f, k), r in CONTROLLERS.items()},
        "estimators": {f"{f}:{k}": r.label for (f, k), r in ESTIMATORS.items()},
        "trajectories": {f"{f}:{k}": r.description for (f, k), r in TRAJECTORIES.items()},
        "plants": {f"{f}:{k}": r.description for (f, k), r in PLANTS.items()},
    }
