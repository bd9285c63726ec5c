"""What a scenario resolves to, and the checks ``resolve`` (schema.py) makes table by table.

- ``Resolved`` / ``ResolvedController``: a scenario with every table built into the model's frozen
  dataclasses (what ``resolve`` returns);
- ``resolve_robot``: the ``[robot]`` table (a preset changed by ``params``, or a family with its
  whole parameter table; also used for robot files);
- gains tables: ``gains = "auto"`` expanded to every field (``_expand_auto``), "@STEP" references
  and "auto" fields taken apart from the values (``_gains``), the robot's own defaults of the
  dual-space kinds (``_robot_defaults``); the "auto" gains themselves are placed by
  ``schema._place_auto``;
- the built-in trajectories' bounds (``TRAJECTORY_RULES``: lengths and coordinates [m], durations
  [s]) and their own rules (``_trajectory_checks``);
- the derived steps: which kinds give a value a gain can take (``VALUE_STEPS``), a built-in
  scenario's steps, each kind's parameters (``_step_params``: masses [kg], encoder bits);
- ``_built``: a built object's own error re-raised at its key;
- ``passive_friction``: the ``[plant.passive_friction]`` table, where the plant has it (the built-in plants);
- ``play``: the ``[plant.play]`` table, where the plant has it (the elastic plants);
- ``structure``: the ``[plant.structure]`` table, where the plant has it (the Delta plants).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources
from typing import Any

from ..errors import PkmlabError
from ..control.supervisor import SupervisorLimits
from ..plant.faults import FaultParams
from ..plant.hardware import ActuatorParams, EncoderParams
from ..plant.passive_friction import PassiveFrictionParams
from ..plant.play import PlayParams
from ..plant.structure import StructureParams
from ..trajectories.cartesian import G_EARTH
from . import registry as R
from .sections import RobotSpec, StepSpec, TrajectorySpec
from .tables import ScenarioError, build, check_error, closest, field_names, is_number, unknown_key


@dataclass(frozen=True)
class ResolvedController:
    name: str
    kind: R.ControllerKind
    gains: Any
    model: Any
    estimator: R.EstimatorKind
    estimator_params: Any
    refs: dict[str, str] = field(default_factory=dict)  # gain field -> "@step" / "@scenario/step"
    description: str = ""
    auto: dict = field(default_factory=dict)  # the gains placed by the margins design ("auto"): ``_place_auto``


@dataclass(frozen=True)
class Resolved:
    """A scenario with every table turned into the model's frozen dataclasses."""

    family: str
    robot_name: str
    robot_params: Any  # Par2Params | DeltaFamilyParams, the nominal robot
    plant: R.PlantKind
    plant_params: Any
    metrics_space: str  # "joint" | "cartesian"
    metrics_window: str  # "run" | "trajectory"
    actuator: ActuatorParams
    encoder: EncoderParams
    trajectory: R.TrajectoryKind
    trajectory_params: dict
    controllers: tuple[ResolvedController, ...]
    steps: dict[str, StepSpec]
    supervisor: SupervisorLimits | None = None
    faults: tuple[FaultParams, ...] = ()
    passive_friction: PassiveFrictionParams | None = None  # [plant.passive_friction] (the built-in plants)
    play: PlayParams | None = None  # [plant.play] (the elastic plants)
    structure: StructureParams | None = None  # [plant.structure] (the Delta plants)

    @property
    def robot(self):
        return R.ROBOT_FAMILIES[self.family].make(self.robot_params, self.robot_name)


def resolve_robot(r: RobotSpec, default_name: str):
    """(family, name, params) of a [robot] table: a preset changed by ``params``, or a family with its
    whole parameter table; ScenarioError at its key otherwise. Used for scenarios and robot files."""
    if r.preset is not None:
        if r.preset not in R.ROBOT_PRESETS:
            raise ScenarioError("robot.preset", f"a built-in robot ({', '.join(R.ROBOT_PRESETS)})", r.preset,
                                hint=closest(r.preset, R.ROBOT_PRESETS))
        pre = R.ROBOT_PRESETS[r.preset]
        if r.family is not None and r.family != pre.family:
            raise ScenarioError("robot.family", f"{pre.family!r} (the family of preset {r.preset!r})", r.family)
        fam = R.ROBOT_FAMILIES[pre.family]
        params = build(fam.params, r.params, "robot.params", base=pre.params(), label=f"{pre.family} robot")
        return pre.family, r.name or r.preset, params
    if r.family is None:
        raise ScenarioError("robot", "a preset (par2, r4, delta) or a family (five_bar, delta) with its params", None)
    if r.family not in R.ROBOT_FAMILIES:
        raise ScenarioError("robot.family", f"one of {', '.join(R.ROBOT_FAMILIES)}", r.family,
                            hint=closest(r.family, R.ROBOT_FAMILIES))
    fam = R.ROBOT_FAMILIES[r.family]
    missing = [k for k in fam.required if k not in r.params]
    if missing:
        raise ScenarioError(f"robot.params.{missing[0]}", "a value: a robot without preset lists its whole geometry "
                            "and masses (" + ", ".join(fam.required) + ")", None)
    params = build(fam.params, r.params, "robot.params", label=f"{r.family} robot")
    return r.family, r.name or default_name, params


AUTO = "auto"
"""A gain's value (or the whole ``gains``) that the margins design places for the scenario's robot."""


def _expand_auto(data: dict) -> dict:
    """``gains = "auto"`` of a controller as every field of its kind's gains "auto" (a per-field "auto",
    like a "@step" reference, is the same thing for one field). Left as is when the family or the kind
    is unknown (the validation then says so)."""
    ctrls = data.get("controllers")
    if not isinstance(ctrls, list) or not any(isinstance(c, dict) and c.get("gains") == AUTO for c in ctrls):
        return data
    robot = data.get("robot") if isinstance(data.get("robot"), dict) else {}
    pre = R.ROBOT_PRESETS.get(robot.get("preset")) if isinstance(robot.get("preset"), str) else None
    family = pre.family if pre is not None else robot.get("family")
    out = []
    for c in ctrls:
        if isinstance(c, dict) and c.get("gains") == AUTO and isinstance(c.get("kind"), str):
            try:
                rec = R.controller(family, c["kind"])
            except (ScenarioError, KeyError, TypeError):
                out.append(c)
                continue
            c = {**c, "gains": {k: AUTO for k in field_names(rec.gains)}}
        out.append(c)
    return {**data, "controllers": out}


def _robot_defaults(family: str, rec: R.ControllerKind, params):
    """The gains dataclass with the fields that model the robot at the scenario robot's values (the
    dual-space feedforward's K_ffc / K_ffj, the adaptive's bounds: ``dual_space.robot_gain_defaults``);
    None (the dataclass defaults) for the other kinds."""
    from ..control import dual_space as DS

    if family == "delta" and R.is_builtin(rec) and rec.gains in (DS.DualSpaceFFGains, DS.DualSpaceAdaptiveGains):
        return rec.gains(**DS.robot_gain_defaults(rec.kind, params))
    return None


def _gains(rec: R.ControllerKind, table: dict, path: str, base=None):
    """(gains, refs, auto fields) of a controller's table: "@STEP" values are references, "auto" values
    placed later (``_place_auto``; here their dataclass values, ``base``'s or the defaults, hold)."""
    refs, plain, auto = {}, {}, []
    names = field_names(rec.gains)
    for k, v in table.items():
        if isinstance(v, str) and (v.startswith("@") or v == AUTO):
            if k not in names:
                raise unknown_key(path, k, names)
            if v == AUTO:
                auto.append(k)
            else:
                refs[k] = v
        else:
            plain[k] = v
    return build(rec.gains, plain, path, base=base, label=f"{rec.kind} gains"), refs, tuple(auto)


# The built-in trajectories' own checks (trajectories/), made here so that the message names the key and
# the file, plus bounds that keep their arithmetic finite: lengths in [1e-9, 100] m, heights in [0, 100] m,
# coordinates in [-100, 100] m, durations in (0, 1e6] s.
TRAJECTORY_RULES = {
    "par2_pick_and_place": {"move_time": "duration", "cycle_time": "duration", "lift_ratio": "ratio", "centre": "point"},
    "r4_pick_and_place": {"half_side": "length", "lift": "height", "dwell": "duration", "z": "coordinate",
                          "centre": "point"},
    "adept_cycle": {"span": "length", "height": "height", "dwell": "duration", "z": "coordinate", "centre": "point"},
    "vertical_oscillation": {"peak_to_peak": "length", "duration": "duration", "centre": "point"},
}
_RULES = {"length": (1e-9, 100.0, "a length in [1e-09, 100] m"), "height": (0.0, 100.0, "a height in [0, 100] m"),
          "coordinate": (-100.0, 100.0, "a coordinate in [-100, 100] m"),
          "point": (-100.0, 100.0, "coordinates in [-100, 100] m"),
          "ratio": (-100.0, 100.0, "a ratio (of the stroke) in [-100, 100]"),
          "duration": (0.0, 1e6, "a duration > 0 and <= 1e6 s")}
PAR2_MAX_TRAJECTORY_S = 120.0
"""par2_pick_and_place scales its cycles on a 10 us grid of the whole trajectory (~6 MB per second of
trajectory, and a time quadratic in its duration: 30 s to build 40 s of trajectory): a longer one is refused
before it is built (and before pipeline.check_size can estimate it)."""


def _trajectory_checks(kind: str, spec: TrajectorySpec, p: dict) -> None:
    rules = {k: r for k, r in TRAJECTORY_RULES.get(kind, {}).items()
             if is_number(p.get(k)) or (isinstance(p.get(k), tuple) and all(map(is_number, p[k])))}
    for k, rule in rules.items():
        low, high, what = _RULES[rule]
        for v in p[k] if isinstance(p[k], tuple) else (p[k],):
            if not ((v > low if rule == "duration" else v >= low) and v <= high):
                raise ScenarioError(f"trajectory.params.{k}", what, list(p[k]) if isinstance(p[k], tuple) else v)
    if len(rules) < len(TRAJECTORY_RULES.get(kind, {})):
        return  # the trajectory's signature changed: its own checks (pipeline.build) stand
    if kind == "par2_pick_and_place":
        if not p["move_time"] < p["cycle_time"] / 2:
            raise ScenarioError("trajectory.params.move_time", f"a move_time shorter than half the cycle_time "
                                f"({p['cycle_time'] / 2:.6g} s: each way and its dwell take half a cycle)", p["move_time"])
        if spec.cycles * p["cycle_time"] > PAR2_MAX_TRAJECTORY_S:
            raise ScenarioError("trajectory.cycles", f"cycles x cycle_time <= {PAR2_MAX_TRAJECTORY_S:g} s for "
                                f"{kind} (its scaling samples the whole trajectory every 10 us)",
                                hint=f"found {spec.cycles} x {p['cycle_time']:g} s")
    if kind == "vertical_oscillation":  # vertical_100g's own rule, with its numbers
        w = math.sqrt(spec.peak_acceleration_g * G_EARTH / (0.5 * p["peak_to_peak"]))
        periods = w * p["duration"] / (2 * math.pi)
        if int(round((w * p["duration"] / math.pi - 1.0) / 2.0)) < 5:
            raise ScenarioError("trajectory.params.duration", f"at least 5 carrier periods (a slowly varying amplitude): "
                                f"the carrier is at {w / (2 * math.pi):.4g} Hz, so a duration of about "
                                f"{10 * math.pi / w:.3g} s or more (or a larger peak_acceleration_g / smaller "
                                f"peak_to_peak)", p["duration"], hint=f"{periods:.1f} periods")


def _built(make, path: str, cls, expected: str) -> None:
    try:
        make()
    except (PkmlabError, ValueError, TypeError, ArithmeticError) as e:
        raise check_error(e, path, field_names(cls) if cls is not None else [], expected) from None


VALUE_STEPS = ("kffc_sweep",)
"""The step kinds whose result is a value a gain can take ("@STEP")."""


def _builtin_steps(name: str) -> dict[str, str]:
    """{step name: kind} of a built-in scenario, read from its file (not validated: no recursion)."""
    text = resources.files("pkmlab.scenarios").joinpath(f"builtin/{name}.toml").read_text(encoding="utf-8")
    return {s["name"]: s["kind"] for s in tomllib.loads(text).get("steps", [])}


STEP_PARAMS = {
    "kffc_sweep": {"grid": list},
    "estimator_study": {"encoder_bits": list, "estimators": list},
}


def _step_params(s: StepSpec, path: str, family: str) -> None:
    allowed = STEP_PARAMS[s.kind]
    for k, v in s.params.items():
        if k not in allowed:
            raise unknown_key(path, k, list(allowed))
    if s.kind == "kffc_sweep":
        grid = s.params.get("grid", [0.525, 1.0])
        if not (isinstance(grid, list) and len(grid) >= 2 and all(is_number(g) and math.isfinite(g) and g >= 0 for g in grid)):
            raise ScenarioError(f"{path}.grid", "a list of at least 2 finite masses >= 0 [kg]", grid)
    if s.kind == "estimator_study":
        bits = s.params.get("encoder_bits", [])
        if not (isinstance(bits, list) and all(isinstance(b, int) and not isinstance(b, bool) and 2 <= b <= 32 for b in bits)):
            raise ScenarioError(f"{path}.encoder_bits", "a list of integers in 2..32 (bits per revolution)", bits)
        ests = s.params.get("estimators", [])
        if not isinstance(ests, list):
            raise ScenarioError(f"{path}.estimators", "a list of estimator kinds", ests)
        for j, e in enumerate(ests):
            if not isinstance(e, str):
                raise ScenarioError(f"{path}.estimators[{j}]", "an estimator kind (a string)", e)
            R.estimator(family, e, f"{path}.estimators[{j}]")


PASSIVE_FRICTION_PLANTS = (("delta", "rigid"), ("delta", "elastic"), ("five_bar", "rigid"), ("five_bar", "elastic"),
                           ("delta", "mujoco"))
"""The plants (family, plant.model) that model the passive joints' friction (plant/passive_friction.py)."""


def passive_friction(family: str, plant: R.PlantKind, table: dict | None) -> PassiveFrictionParams | None:
    """The ``[plant.passive_friction]`` table built (None if absent); ScenarioError on a plant that does
    not model it (plug-in plants): a given table is never ignored."""
    if table is None:
        return None
    if (family, plant.kind) not in PASSIVE_FRICTION_PLANTS or not R.is_builtin(plant):
        raise ScenarioError("plant.passive_friction", f"no table: passive-joint friction is not available on the "
                            f"{family} {plant.kind!r} plant (only on the built-in rigid and elastic plants of the "
                            "Delta family and the five-bar, and the Delta family's MuJoCo plant)", table)
    return build(PassiveFrictionParams, table, "plant.passive_friction", label="passive friction")


PLAY_PLANTS = (("delta", "elastic"), ("five_bar", "elastic"))
"""The plants (family, plant.model) that model play in the transmissions (plant/play.py)."""


def play(family: str, plant: R.PlantKind, plant_params, table: dict | None, n_joints: int) -> PlayParams | None:
    """The ``[plant.play]`` table built (None if absent), its per-joint widths against the robot's
    ``n_joints``; ScenarioError on a plant without an elastic transmission (the rigid plants, an elastic
    one with ``rigid = true``, plug-in plants): a given table is never ignored."""
    if table is None:
        return None
    if (family, plant.kind) not in PLAY_PLANTS or not R.is_builtin(plant):
        raise ScenarioError("plant.play", f"no table: play is a dead band in the elastic transmission, not available "
                            f"on the {family} {plant.kind!r} plant (set plant.model = \"elastic\")", table)
    if getattr(plant_params, "is_rigid", False):
        raise ScenarioError("plant.play", "no table with plant.params.rigid = true (play is a dead band in the elastic "
                            "transmission's spring)", table)
    pl = build(PlayParams, table, "plant.play", label="play")
    if isinstance(pl.width, tuple) and len(pl.width) != n_joints:
        raise ScenarioError("plant.play.width", f"one value, or {n_joints} (one per joint of this {n_joints}-joint "
                            "robot)", table.get("width"))
    return pl


STRUCTURE_PLANTS = (("delta", "rigid"), ("delta", "elastic"))
"""The plants (family, plant.model) that model a compliant plate mount (plant/structure.py)."""


def structure(family: str, plant: R.PlantKind, table: dict | None) -> StructureParams | None:
    """The ``[plant.structure]`` table built (None if absent); ScenarioError on a plant that does not model
    it (the five-bar's, plug-in plants): a given table is never ignored."""
    if table is None:
        return None
    if (family, plant.kind) not in STRUCTURE_PLANTS or not R.is_builtin(plant):
        what = "the five-bar plant (its plate is the joint of its two rods)" if family == "five_bar" else \
            f"the {family} {plant.kind!r} plant"
        raise ScenarioError("plant.structure", f"no table: a compliant plate mount is not available on {what} (only "
                            "on the Delta family's rigid and elastic plants)", table)
    return build(StructureParams, table, "plant.structure", label="plate mount")
