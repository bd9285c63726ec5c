"""What a scenario file may name: robot presets and families, controllers, estimators, trajectories.

One record per building block, no factories beyond a ``build`` callable per record. Adding a
controller to pkmlab is one module in ``control/`` plus one ``register_controller`` call here;
a controller or trajectory defined outside the package registers itself the same way, either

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
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from ..control.dual_mode import DualModeController, DualModeGains, DualModeModel
from ..control.dual_space import (
    DeltaJointPD, DualSpaceAdaptive, DualSpaceAdaptiveGains, DualSpaceFeedforward, DualSpaceFFGains, JointPDGains,
)
from ..control.pd import JointPD, PDGains
from ..estimation import BackwardDifference, HGOGains, HighGainObserver
from ..estimation.cartesian import FKDifferentiator, FKDifferentiatorParams
from ..robots.delta_family import DeltaFamily, DeltaFamilyParams, delta_params, r4_params
from ..robots.par2 import Par2, Par2Params
from ..trajectories import delta_adept_cycle, par2_pick_and_place, r4_pick_and_place, vertical_100g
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


@dataclass(frozen=True)
class ControllerKind:
    """A controller a scenario can name: ``build(gains, model, Ts, robot)`` -> an object with
    reset / step(q, estimate, ref) / signals (see simulation.closed_loop.simulate); ``model`` is
    the controller's own model dataclass (or None); ``robot`` the nominal robot model."""

    family: str
    kind: str
    gains: type
    build: Callable
    model: type | None = None
    estimator: str = ""
    description: str = ""


@dataclass(frozen=True)
class EstimatorKind:
    """``build(params, Ts, robot)`` -> an observer with reset / update(q)."""

    family: str
    kind: str
    params: type | None
    build: Callable
    label: str


@dataclass(frozen=True)
class TrajectoryKind:
    """``make(peak_acceleration_g, n_cycles, **params)`` -> a PickAndPlace (pick-and-place cycles,
    with stop windows) or a trajectory with ``sample(t)`` and ``duration``. ``shape`` chooses the
    figures: "cycle" or "oscillation"."""

    family: str
    kind: str
    make: Callable
    cycles: bool
    shape: str
    description: str = ""


ROBOT_FAMILIES: dict[str, RobotFamily] = {}
ROBOT_PRESETS: dict[str, RobotPreset] = {}
CONTROLLERS: dict[tuple[str, str], ControllerKind] = {}
ESTIMATORS: dict[tuple[str, str], EstimatorKind] = {}
TRAJECTORIES: dict[tuple[str, str], TrajectoryKind] = {}


def register_controller(rec: ControllerKind) -> None:
    CONTROLLERS[(rec.family, rec.kind)] = rec


def register_estimator(rec: EstimatorKind) -> None:
    ESTIMATORS[(rec.family, rec.kind)] = rec


def register_trajectory(rec: TrajectoryKind) -> None:
    TRAJECTORIES[(rec.family, rec.kind)] = rec


def trajectory_params(rec: TrajectoryKind) -> dict[str, inspect.Parameter]:
    """The keyword parameters of a trajectory kind beyond the acceleration and the cycles."""
    sig = inspect.signature(rec.make)
    return {k: p for k, p in sig.parameters.items()
            if k not in ("peak_acceleration_g", "n_cycles", "law") and p.kind in (p.KEYWORD_ONLY, p.POSITIONAL_OR_KEYWORD)}


# -- built-in blocks ----------------------------------------------------------------------------

OPTIONAL_ROBOT_FIELDS = ("leg_heights", "gravity", "payload_mass", "dry_friction_velocity", "working_mode",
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

register_controller(ControllerKind("five_bar", "pd", PDGains, lambda g, m, Ts, robot: JointPD(g, 2),
                                   estimator="hgo", description="joint PD (the paper's baseline for PAR2)"))
register_controller(ControllerKind("five_bar", "dual_mode", DualModeGains,
                                   lambda g, m, Ts, robot: DualModeController(g, m, Ts), model=DualModeModel,
                                   estimator="hgo", description="Dual Mode adaptive controller, eq. (6)-(17)"))
register_controller(ControllerKind("delta", "dual_space_ff", DualSpaceFFGains,
                                   lambda g, m, Ts, robot: DualSpaceFeedforward(g, robot, Ts), estimator="fk_difference",
                                   description="dual-space feedforward (Fig. 6)"))
register_controller(ControllerKind("delta", "dual_space_adaptive", DualSpaceAdaptiveGains,
                                   lambda g, m, Ts, robot: DualSpaceAdaptive(g, robot, Ts), estimator="fk_difference",
                                   description="dual-space adaptive, eq. (18)-(21)"))
register_controller(ControllerKind("delta", "pd", JointPDGains, lambda g, m, Ts, robot: DeltaJointPD(g, robot, Ts),
                                   estimator="fk_difference", description="joint PD baseline"))

register_estimator(EstimatorKind("five_bar", "hgo", HGOGains, lambda p, Ts, robot: HighGainObserver(p, Ts, 2),
                                 "High-gain observer"))
register_estimator(EstimatorKind("five_bar", "backward_difference", None,
                                 lambda p, Ts, robot: BackwardDifference(Ts, 2), "Backward difference"))
register_estimator(EstimatorKind("delta", "fk_difference", FKDifferentiatorParams,
                                 lambda p, Ts, robot: FKDifferentiator(robot, Ts, p),
                                 "FK of the encoders + backward difference"))

register_trajectory(TrajectoryKind("five_bar", "par2_pick_and_place", par2_pick_and_place, True, "cycle",
                                   "2D arch pick-and-place, the paper's PAR2 timing (Figs 8-10)"))
register_trajectory(TrajectoryKind("delta", "r4_pick_and_place", r4_pick_and_place, True, "cycle",
                                   "3D pick-and-place of Fig. 11 (4 arches)"))
register_trajectory(TrajectoryKind("delta", "adept_cycle", delta_adept_cycle, True, "cycle",
                                   "the 25/305/25 mm Adept cycle"))
register_trajectory(TrajectoryKind("delta", "vertical_oscillation", vertical_100g, False, "oscillation",
                                   "vertical sine with a swelling amplitude (Figs 18-19)"))


_BUILTIN = {id(r) for r in (*CONTROLLERS.values(), *ESTIMATORS.values(), *TRAJECTORIES.values())}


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
    for i, name in enumerate(names):
        if folder is not None and str(folder) not in sys.path:
            sys.path.insert(0, str(folder))
        try:
            importlib.import_module(name)
        except Exception as e:
            raise ScenarioError(f"{path}[{i}]", "an importable Python module that registers pkmlab blocks", name,
                                hint=f"{type(e).__name__}: {e}") from None


def _lookup(table: dict, family: str, kind: str, what: str, path: str):
    if (family, kind) not in table:
        load_entry_points()
    if (family, kind) in table:
        return table[(family, kind)]
    valid = [k for f, k in table if f == family]
    other = [f for f, k in table if k == kind]
    hint = (f"{kind!r} is a {other[0]} {what}, not a {family} one" if other
            else f"unknown {what} {kind!r} for the {family} family; " + (closest(kind, valid) or ", ".join(valid)))
    raise ScenarioError(path, f"a {what} of the {family} family ({', '.join(valid)})", kind, hint=hint)


def controller(family: str, kind: str, path: str = "kind") -> ControllerKind:
    return _lookup(CONTROLLERS, family, kind, "controller", path)


def estimator(family: str, kind: str, path: str = "kind") -> EstimatorKind:
    return _lookup(ESTIMATORS, family, kind, "estimator", path)


def trajectory(family: str, kind: str, path: str = "kind") -> TrajectoryKind:
    return _lookup(TRAJECTORIES, family, kind, "trajectory", path)


def describe() -> dict[str, Any]:
    """Everything registered, for `pkmlab list --blocks` and the docs."""
    load_entry_points()
    return {
        "robots": {k: v.family for k, v in ROBOT_PRESETS.items()},
        "controllers": {f"{f}:{k}": r.description for (f, k), r in CONTROLLERS.items()},
        "estimators": {f"{f}:{k}": r.label for (f, k), r in ESTIMATORS.items()},
        "trajectories": {f"{f}:{k}": r.description for (f, k), r in TRAJECTORIES.items()},
    }
