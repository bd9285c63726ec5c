"""A scenario: one study as data (a TOML file), typed and validated before anything runs.

A scenario describes, top to bottom of the data flow:

- ``robot``: a built-in ``preset`` ("par2", "r4", "delta"), optionally changed by ``params``, or a
  ``family`` ("five_bar", "delta") with a full parameter table (``Par2Params`` / ``DeltaFamilyParams``
  fields, SI units);
- ``plant``: the simulated robot's control period ``Ts`` [s], RK4 ``substeps``, ``actuator`` and
  ``encoder`` tables, and the plant's model errors against the nominal robot (``mass_error``,
  ``inertia_error``: 0.1 = 10 % heavier than the controllers believe);
- ``trajectory``: its ``kind`` (a registered trajectory), ``peak_acceleration_g``, ``cycles`` and the
  kind's own parameters (where it sits in the workspace: ``z``, ``centre``, ...);
- ``controllers``: a list, each with a ``name`` (the label in tables, figures and signal files), a
  registered ``kind``, its ``gains`` table (a value "@STEP" or "@SCENARIO/STEP" takes the result of a
  derived step), its own ``model`` where it has one, and its ``estimator`` (kind + parameters);
- ``protocol``: payload carried by the plate [kg] (unknown to the controllers), hold at the start
  point before the trajectory [s], random seed;
- ``steps``: derived steps, by kind: "kffc_sweep" (the feedforward's K_ffc minimising its RMSE),
  "estimator_study" (a controller with each velocity estimator over encoder resolutions);
- ``comparison``: which entry of the paper's results to set beside, the paper's table and figure
  numbers, which paper column each controller stands beside, and ratios to derive;
- ``outputs``: signal decimation, figure formats, the animation (on/off, frames, error scale, controller).

Python: ``Scenario.from_toml(path)``, ``Scenario.builtin("r4-30g")``, ``scenario.replace(...)``,
``scenario.override(["trajectory.peak_acceleration_g=25"])``, ``scenario.to_toml()``.

Where the code is: the section tables (``RobotSpec``, ``PlantSpec``, ...) in ``sections.py``;
dotted ``--set`` paths in ``dotted.py``; what a scenario resolves to (``Resolved``) and the checks
``resolve`` makes table by table in ``resolution.py``. Here: ``Scenario`` (loading, copies,
overrides), ``load``, errors as one line, ``resolve`` and the "auto" gains' placement. Every name
is importable from here as before.
"""

from __future__ import annotations

import dataclasses
import math
import os
import re
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import tomli_w
from pydantic import BaseModel, Field, PrivateAttr, ValidationError

from ..errors import ConfigError, PkmlabError
from ..control.supervisor import SupervisorLimits
from ..plant.drive_errors import DriveErrorParams
from ..plant.faults import FaultParams, overlap, overlap_text
from ..plant.hardware import ActuatorParams, EncoderParams
from . import registry as R
from .consistency import check_torque_limit
from .dotted import _named, _walk, get_path, parse_assignment, set_path
from .resolution import (AUTO, PAR2_MAX_TRAJECTORY_S, STEP_PARAMS, TRAJECTORY_RULES, VALUE_STEPS, _RULES, Resolved,
                         ResolvedController, _built, _builtin_steps, _expand_auto, _gains, _robot_defaults,
                         _step_params, _trajectory_checks, passive_friction, play, resolve_robot,
                         structure)
from .sections import (NAME_RE, ComparisonSpec, ControllerSpec, EstimatorSpec, MetricsSpec, OutputSpec, PlantSpec,
                       ProtocolSpec, RatioSpec, RobotSpec, Spec, StepSpec, Table, TrajectorySpec)
from .tables import ScenarioError, build, check_error, closest, convert, field_names, is_number, key_text, unknown_key

__all__ = [
    # defined here
    "Scenario", "builtin_names", "load", "resolve", "_strip", "_toml_error", "_with_names", "_loc", "_MODELS",
    "_model_at", "_from_pydantic", "_check_auto", "_AUTO_MEMO", "_place_auto",
    # sections.py
    "NAME_RE", "Table", "Spec", "RobotSpec", "PlantSpec", "TrajectorySpec", "EstimatorSpec", "ControllerSpec",
    "ProtocolSpec", "StepSpec", "RatioSpec", "ComparisonSpec", "MetricsSpec", "OutputSpec",
    # dotted.py
    "parse_assignment", "set_path", "get_path", "_named", "_walk",
    # resolution.py
    "Resolved", "ResolvedController", "resolve_robot", "AUTO", "_expand_auto", "_robot_defaults", "_gains",
    "TRAJECTORY_RULES", "_RULES", "PAR2_MAX_TRAJECTORY_S", "_trajectory_checks", "_built", "VALUE_STEPS",
    "_builtin_steps", "STEP_PARAMS", "_step_params",
]


class Scenario(Spec):
    """One study (see the module docstring). Immutable: ``replace`` / ``override`` return new ones."""

    name: str = Field(pattern=NAME_RE, max_length=64)
    description: str = ""
    reproduces: str = ""
    imports: list[str] = Field(default_factory=list)
    robot: RobotSpec
    plant: PlantSpec
    trajectory: TrajectorySpec
    controllers: list[ControllerSpec] = Field(min_length=1)
    protocol: ProtocolSpec = Field(default_factory=ProtocolSpec)
    steps: list[StepSpec] = Field(default_factory=list)
    metrics: MetricsSpec = Field(default_factory=MetricsSpec)
    supervisor: Table = Field(default_factory=dict)
    comparison: ComparisonSpec = Field(default_factory=ComparisonSpec)
    outputs: OutputSpec = Field(default_factory=OutputSpec)
    _where: str = PrivateAttr(default="")
    _folder: str = PrivateAttr(default="")  # the scenario file's folder: its ``imports`` are searched there

    # -- construction -------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, where: str = "<scenario>", folder: Path | None = None) -> "Scenario":
        """Validate ``data`` (a parsed TOML document); ScenarioError names ``where`` and the key path."""
        if not isinstance(data, dict):
            raise ScenarioError("", "a TOML table at the top level", type(data).__name__, where=where)
        if not data:
            raise ScenarioError("", "a scenario: name, [robot], [plant], [trajectory] and [[controllers]]", where=where,
                                hint="the document is empty")
        if "imports" in data and isinstance(data["imports"], list):
            try:
                R.import_modules(data["imports"], folder)
            except ScenarioError as e:
                raise e.located(where) from None
        data = _expand_auto(data)
        try:
            sc = cls.model_validate(data)
        except ValidationError as e:
            raise _with_names(_from_pydantic(e, where), data) from None
        try:
            resolve(sc, place=False)  # the "auto" gains are placed when the scenario is resolved to run
        except ScenarioError as e:
            raise _with_names(e.located(where), data) from None
        sc._where = where
        sc._folder = str(folder) if folder is not None else ""
        return sc

    @classmethod
    def from_toml(cls, path) -> "Scenario":
        path = Path(path)
        try:
            text = path.read_text(encoding="utf-8-sig")  # a UTF-8 byte-order mark (some Windows editors) is dropped
        except FileNotFoundError:
            raise ConfigError(f"{path}: expected a scenario file, found nothing there (no such file)") from None
        except IsADirectoryError:
            raise ConfigError(f"{path}: expected a scenario file, found a folder") from None
        except (OSError, UnicodeDecodeError) as e:
            raise ConfigError(f"{path}: expected a readable UTF-8 scenario file, cannot read it ({e})") from None
        return cls.from_text(text, str(path), path.parent.resolve())

    @classmethod
    def from_text(cls, text: str, where: str = "<scenario>", folder: Path | None = None) -> "Scenario":
        if not isinstance(text, str):
            raise ConfigError(f"{where}: expected the text of a scenario (a str), found {type(text).__name__}")
        try:
            data = tomllib.loads(text.removeprefix("\ufeff"))  # a byte-order mark is not TOML
        except tomllib.TOMLDecodeError as e:
            raise ConfigError(f"{where}: expected a valid TOML document, found {_toml_error(e)}") from None
        return cls.from_dict(data, where, folder)

    @classmethod
    def builtin(cls, name: str) -> "Scenario":
        if name not in builtin_names():
            hint = closest(name, builtin_names())
            raise ConfigError(f"unknown scenario {name!r}: expected a built-in scenario ({', '.join(builtin_names())}) "
                              "or a scenario file (.toml)" + (f" ({hint})" if hint.startswith("did") else ""))
        text = resources.files("pkmlab.scenarios").joinpath(f"builtin/{name}.toml").read_text(encoding="utf-8")
        return cls.from_text(text, f"{name}.toml (built-in)")

    def __eq__(self, other) -> bool:  # the study, not where it was read from
        return isinstance(other, Scenario) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(self.to_toml())

    # -- copies ---------------------------------------------------------------------------------
    def to_dict(self) -> dict:
        return _strip(self.model_dump(mode="python", exclude_defaults=False))

    def to_toml(self) -> str:
        return tomli_w.dumps(self.to_dict())

    @property
    def folder(self) -> Path | None:
        return Path(self._folder) if self._folder else None

    @property
    def where(self) -> str:
        return self._where or self.name

    def replace(self, **changes) -> "Scenario":
        """A copy with top-level sections replaced (dicts or Spec objects), validated again."""
        d = self.to_dict()
        for k, v in changes.items():
            d[k] = v.model_dump() if isinstance(v, BaseModel) else v
        return Scenario.from_dict(d, self.where, self.folder)

    def override(self, assignments) -> "Scenario":
        """A copy with ``key.path=value`` assignments applied (Hydra-style dotted paths; a controller
        or step is selected by its name: ``controllers.dual_mode.gains.lam=80``). Values are TOML
        values (``25``, ``0.2``, ``[0.1, 0.2]``, ``true``, ``"text"``); a bare word is a string."""
        where = f"{self.where} with --set"
        if isinstance(assignments, (str, bytes)) or not isinstance(assignments, (list, tuple)):
            raise ScenarioError("", "a list of 'key=value' strings, e.g. override(['trajectory.cycles=1'])",
                                assignments, where=where)
        d = self.to_dict()
        for a in assignments:
            try:
                key, value = parse_assignment(a)
                set_path(d, key, value)
            except ScenarioError as e:
                raise e.located(where) from None
        return Scenario.from_dict(d, where, self.folder)

    def get(self, key: str):
        """The value at a dotted path (as in ``override``)."""
        return get_path(self.to_dict(), key)


def _strip(v):
    """model_dump output made TOML-ready: None values left out (TOML has no null)."""
    if isinstance(v, dict):
        return {k: _strip(x) for k, x in v.items() if x is not None}
    if isinstance(v, (list, tuple)):
        return [_strip(x) for x in v]
    return v


def builtin_names() -> list[str]:
    order = ["par2-20g", "r4-20g-payload", "r4-30g", "r4-100g", "delta-adept", "r4-payload-drop", "r4-encoder-fault",
             "par2-actuator-fault"]
    names = sorted(p.name[:-5] for p in resources.files("pkmlab.scenarios").joinpath("builtin").iterdir()
                   if p.name.endswith(".toml"))
    return [n for n in order if n in names] + [n for n in names if n not in order]


def load(name_or_path: str | os.PathLike) -> Scenario:
    """A built-in scenario by name, or a scenario file (a path ending in .toml, or any existing file; a
    ``pathlib.Path`` is always a file)."""
    if isinstance(name_or_path, os.PathLike):
        return Scenario.from_toml(Path(name_or_path))
    if not isinstance(name_or_path, str) or not name_or_path.strip():
        raise ConfigError("expected a scenario name (see `pkmlab list`) or a .toml file, got an empty string")
    p = Path(name_or_path)
    if name_or_path.endswith(".toml") or p.is_file() or "/" in name_or_path:
        return Scenario.from_toml(p)
    return Scenario.builtin(name_or_path)


# -- errors as one line -----------------------------------------------------------------------------

def _toml_error(e: tomllib.TOMLDecodeError) -> str:
    """'a syntax error at line 3, column 5: invalid value' from tomllib's 'Invalid value (at line 3, column 5)'."""
    m = re.fullmatch(r"(.*?)\s*\((at line \d+, column \d+|at end of document)\)", str(e), re.S)
    what, at = (m[1], m[2]) if m else (str(e), "")
    what = what[:1].lower() + what[1:]
    return f"a syntax error {at}: {what}" if at else f"a syntax error: {what}"


def _with_names(e: ScenarioError, data: dict) -> ScenarioError:
    """The error with its controller or step named: ``controllers[4].gains.kp`` -> ``controllers[4] (pd).gains.kp``
    (the name as the input data gives it, when it is a valid name)."""
    m = re.match(r"(controllers|steps)\[(\d+)\]", e.path)
    items = data.get(m[1]) if m else None
    if not (isinstance(items, list) and int(m[2]) < len(items) and isinstance(items[int(m[2])], dict)):
        return e
    name = items[int(m[2])].get("name")
    if not (isinstance(name, str) and len(name) <= 64 and re.fullmatch(NAME_RE, name)):
        return e
    return ScenarioError(f"{m[0]} ({name}){e.path[m.end():]}", e.expected, e.found, where=e.where, hint=e.hint)


def _loc(loc) -> str:
    out = ""
    for part in loc:
        out += f"[{part}]" if isinstance(part, int) else (f".{key_text(part)}" if out else key_text(part))
    return out


_MODELS = {"": Scenario, "robot": RobotSpec, "plant": PlantSpec, "metrics": MetricsSpec, "trajectory": TrajectorySpec, "controllers": ControllerSpec,
           "protocol": ProtocolSpec, "steps": StepSpec, "comparison": ComparisonSpec, "outputs": OutputSpec,
           "estimator": EstimatorSpec, "ratios": RatioSpec}


def _model_at(loc) -> type[Spec]:
    m = Scenario
    for part in loc:
        if isinstance(part, int):
            continue
        nxt = _MODELS.get(part)
        if nxt is None or part not in m.model_fields:
            break
        m = nxt
    return m


def _from_pydantic(e: ValidationError, where: str) -> ScenarioError:
    errs = e.errors(include_url=False)
    # an unknown key first: a misspelt key is also a missing one, and "did you mean" says what to fix
    err = next((x for x in errs if x["type"] == "extra_forbidden"), errs[0])
    loc, typ, found = err["loc"], err["type"], err.get("input")
    path = _loc(loc)
    more = f"; {len(errs) - 1} more problem(s) after this one" if len(errs) > 1 else ""
    if typ == "extra_forbidden":
        model = _model_at(loc[:-1])
        valid = list(model.model_fields)
        hint = f"unknown key {loc[-1]!r}; " + (closest(str(loc[-1]), valid) or "valid: " + ", ".join(valid))
        return ScenarioError(path, "one of the known keys", None, where=where, hint=hint + more)
    if typ == "missing":
        return ScenarioError(path, "a value (this key is required)", None, where=where, hint=more.lstrip("; "))
    if typ == "finite_number" or (isinstance(found, float) and not math.isfinite(found)):
        return ScenarioError(path, "a finite number", found, where=where, hint=more.lstrip("; "))
    ctx = err.get("ctx") or {}
    if typ in ("dict_type", "model_type", "model_attributes_type"):
        msg = "a table"
    elif typ == "string_pattern_mismatch":
        msg = "a name: a letter, then letters, digits or _ . + -"
    elif typ == "string_too_long":
        msg = f"a string of at most {ctx.get('max_length')} characters"
    elif typ == "too_short":
        msg = f"a list of at least {ctx.get('min_length')} item(s)"
    else:
        msg = re.sub(r"^(Input should be|Value error, )\s*", "", err["msg"])
        if re.match(r"(greater|less) than", msg):
            msg = "a value " + msg
    for words, sign in (("greater than or equal to", ">="), ("less than or equal to", "<="), ("greater than", ">"),
                        ("less than", "<")):
        msg = msg.replace(words, sign)
    return ScenarioError(path, msg, found, where=where, hint=more.lstrip("; "))


# -- resolution: every table built into the model's dataclasses ----------------------------------

def resolve(sc: Scenario, place: bool = True) -> Resolved:
    """Check everything the schema alone cannot: the names (robots, controllers, estimators,
    trajectories, steps, references between them) and every parameter table's values; and place the
    "auto" gains (``_place_auto``, memoised; ``place=False``: the check alone, with their fields at
    the defaults for the robot, as loading a scenario does)."""
    if sc.imports:  # again here: a worker process meets the scenario without its plug-ins imported
        R.import_modules(sc.imports, sc.folder)
    family, rname, params = resolve_robot(sc.robot, sc.name)
    plant = R.plant_kind(family, sc.plant.model, "plant.model")
    if plant.params is None:
        if sc.plant.params:
            raise ScenarioError("plant.params", f"no table: plant model {sc.plant.model!r} has no parameters (with --set, "
                                  f"add --set 'plant.params={{}}')", sc.plant.params)
        plant_params = None
    else:
        plant_params = build(plant.params, sc.plant.params, "plant.params", label=f"{sc.plant.model} plant")
    pfriction = passive_friction(family, plant, sc.plant.passive_friction)
    mount = structure(family, plant, sc.plant.structure)
    actuator = build(ActuatorParams, sc.plant.actuator, "plant.actuator", label="actuator")
    encoder = build(EncoderParams, sc.plant.encoder, "plant.encoder", label="encoder")
    if sc.protocol.payload_kg > 0 and family == "five_bar":
        pass  # the plant adds it to the plate mass
    traj = R.trajectory(family, sc.trajectory.kind, "trajectory.kind")
    tparams = {}
    allowed = R.trajectory_params(traj)
    for k, v in sc.trajectory.params.items():
        if k not in allowed:
            raise unknown_key("trajectory.params", k, list(allowed))
        default = allowed[k].default
        if isinstance(default, tuple) or (isinstance(v, list) and not is_number(default)):
            if not isinstance(v, list) or not all(is_number(e) for e in v) or (isinstance(default, tuple) and len(v) != len(default)):
                n = len(default) if isinstance(default, tuple) else "some"
                raise ScenarioError(f"trajectory.params.{k}", f"a list of {n} numbers", v)
            if not all(math.isfinite(e) for e in v):
                raise ScenarioError(f"trajectory.params.{k}", "finite numbers", v)
            tparams[k] = tuple(float(e) for e in v)
        else:
            tparams[k] = convert(v, float, f"trajectory.params.{k}")
    if traj.cycles and sc.trajectory.cycles is None:
        raise ScenarioError("trajectory.cycles", f"a number of cycles (trajectory {traj.kind!r} repeats a cycle)", None)
    if not traj.cycles and sc.trajectory.cycles is not None:
        raise ScenarioError("trajectory.cycles", f"no value: trajectory {traj.kind!r} has no cycles", sc.trajectory.cycles)
    if R.is_builtin(traj):
        _trajectory_checks(traj.kind, sc.trajectory, {k: tparams.get(k, p.default) for k, p in allowed.items()})

    ctrls, seen = [], set()
    step_kinds = {s.name: s.kind for s in sc.steps}
    try:  # the nominal robot, to build each block once (a geometry without a workspace is refused here)
        robot = R.ROBOT_FAMILIES[family].make(params, rname)
    except (PkmlabError, ValueError) as e:
        raise check_error(e, "robot.params", field_names(type(params)), f"a {family} robot with a workspace") from None
    check = getattr(plant_params, "check_against", None)  # a plant's physical bounds (plant/elastic.py)
    if callable(check):
        pay = sc.protocol.payload_kg + (params.payload_mass if family == "delta" else 0.0)
        carried = robot.with_params(payload_mass=pay) if sc.protocol.payload_kg else robot  # as pipeline's plant
        _built(lambda: check(carried, sc.plant.Ts, sc.plant.substeps), "plant.params", plant.params,
               f"{sc.plant.model} plant parameters that work at plant.Ts = {sc.plant.Ts:g} s")
    for i, c in enumerate(sc.controllers):
        path = f"controllers[{i}]"
        if c.name in seen:
            raise ScenarioError(f"{path}.name", "a name no other controller of the scenario has", c.name)
        seen.add(c.name)
        rec = R.controller(family, c.kind, f"{path}.kind")
        gains, refs, auto = _gains(rec, c.gains, f"{path}.gains", _robot_defaults(family, rec, params))
        _check_auto(family, rec, auto, c.gains, f"{path}.gains")
        for k, ref in refs.items():
            target = ref[1:]
            if "/" in target:
                other, step = target.split("/", 1)
                if other not in builtin_names():
                    raise ScenarioError(f"{path}.gains.{k}", "@STEP or @SCENARIO/STEP with a built-in scenario", ref,
                                        hint=closest(other, builtin_names()))
                theirs = _builtin_steps(other)
                if theirs.get(step) not in VALUE_STEPS:
                    valued = [n for n, kind in theirs.items() if kind in VALUE_STEPS]
                    raise ScenarioError(f"{path}.gains.{k}", f"@{other}/ and the name of a {' or '.join(VALUE_STEPS)} step "
                                        f"of scenario {other!r} ({', '.join(valued) or 'none'})", ref,
                                        hint=closest(step, valued) if valued else "")
            elif step_kinds.get(target) not in VALUE_STEPS:
                valued = [n for n, kind in step_kinds.items() if kind in VALUE_STEPS]
                raise ScenarioError(f"{path}.gains.{k}", f"@ and the name of a {' or '.join(VALUE_STEPS)} step of this "
                                    f"scenario ({', '.join(valued) or 'none'})", ref,
                                    hint=closest(target, valued) if valued else "")
        if rec.model is not None:
            # the model defaults to the scenario's own robot (PAR2's datasheet values for PAR2)
            base = rec.model.for_robot(params) if hasattr(rec.model, "for_robot") else None
            model = build(rec.model, c.model, f"{path}.model", base=base, label=f"{rec.kind} model")
        elif c.model:
            raise ScenarioError(f"{path}.model", f"no table: controller kind {c.kind!r} has no model of its own", c.model)
        else:
            model = None
        est_kind = c.estimator.kind if c.estimator else rec.estimator
        est = R.estimator(family, est_kind, f"{path}.estimator.kind")
        est_table = c.estimator.params if c.estimator else {}
        if est.params is None:
            if est_table:
                raise ScenarioError(f"{path}.estimator.params", f"no parameters ({est_kind!r} has none)", est_table)
            est_params = None
        else:
            est_params = build(est.params, est_table, f"{path}.estimator.params", label=f"{est_kind} parameters")
        # what only the built objects check (an observer stable at this Ts, a filter below Nyquist, ...)
        at = f"that work at plant.Ts = {sc.plant.Ts:g} s"
        _built(lambda: est.build(est_params, sc.plant.Ts, robot), f"{path}.estimator.params", est.params,
               f"{est_kind} parameters {at}")
        _built(lambda: rec.build(gains, model, sc.plant.Ts, robot), f"{path}.gains", rec.gains, f"{rec.kind} gains {at}")
        ctrls.append(ResolvedController(c.name, rec, gains, model, est, est_params, refs, c.description,
                                        {"fields": auto} if auto else {}))

    steps = {}
    for i, s in enumerate(sc.steps):
        if s.name in steps:
            raise ScenarioError(f"steps[{i}].name", "a name no other step has", s.name)
        ctrl = next((c for c in ctrls if c.name == s.controller), None)
        if ctrl is None:
            raise ScenarioError(f"steps[{i}].controller", "the name of a controller of the scenario", s.controller,
                                hint=closest(s.controller, [c.name for c in ctrls]))
        need = {"kffc_sweep": "dual_space_ff", "estimator_study": None}[s.kind]
        if need and ctrl.kind.kind != need:
            raise ScenarioError(f"steps[{i}].controller", f"a {need} controller (step {s.kind})", s.controller)
        _step_params(s, f"steps[{i}].params", family)
        steps[s.name] = s

    names = {c.name for c in ctrls}
    for k, v in sc.comparison.columns.items():
        if k not in names:
            raise ScenarioError(f"comparison.columns.{k}", "the name of a controller of the scenario", k,
                                hint=closest(k, names))
    shown = sc.outputs.animation_controller
    if shown is not None and shown not in names:
        raise ScenarioError("outputs.animation_controller", "the name of a controller of the scenario", shown,
                            hint=closest(shown, names))
    for i, r in enumerate(sc.comparison.ratios):
        for end in ("num", "den"):
            ref = getattr(r, end)
            ctrl = ref.split(".", 1)[0]
            if ctrl != "paper" and ctrl not in names:
                raise ScenarioError(f"comparison.ratios[{i}].{end}", "CONTROLLER.METRIC or paper.ENTRY.METRIC", ref,
                                    hint=closest(ctrl, names))
    if sc.comparison.change_from and sc.comparison.change_from not in builtin_names():
        raise ScenarioError("comparison.change_from", "a built-in scenario", sc.comparison.change_from)
    space = sc.metrics.space if sc.metrics.space != "auto" else ("joint" if family == "five_bar" else "cartesian")
    if space == "cartesian" and family == "five_bar":
        raise ScenarioError("metrics.space", '"joint" or "auto" for a five-bar (its estimators are joint-space: '
                            'no Cartesian estimate to measure)', sc.metrics.space)
    window = sc.metrics.window if sc.metrics.window != "auto" else ("run" if space == "joint" else "trajectory")
    # the safety supervisor: the drives' torque limit and the robot's joint limits unless the table says otherwise
    base = SupervisorLimits(torque_limit=actuator.torque_limit, joint_limits=params.joint_limits)
    supervisor = build(SupervisorLimits, sc.supervisor, "supervisor", base=base, label="supervisor limits")
    check_torque_limit(supervisor, actuator)
    if supervisor.workspace_box is not None and family == "five_bar":
        raise ScenarioError("supervisor.workspace_box", "no box for a five-bar (its controllers have no Cartesian "
                            "estimate to check; its joint_limits bound its workspace)", sc.supervisor["workspace_box"])
    if actuator.drive_errors is not None:  # its per-joint lists against the robot's joints
        try:
            actuator.drive_errors.check_joints(robot.n_joints, owner="DriveErrorParams")
        except ConfigError as e:
            raise check_error(e, "plant.actuator.drive_errors", field_names(DriveErrorParams),
                              "valid drive errors") from None
    faults = []
    for i, f in enumerate(sc.plant.faults):
        fp = build(FaultParams, f, f"plant.faults[{i}]", label="fault")
        if fp.joint >= robot.n_joints:
            raise ScenarioError(f"plant.faults[{i}].joint", f"a joint index in 0..{robot.n_joints - 1} (0-based), or -1 "
                                "(every joint)", fp.joint)
        faults.append(fp)
    pair = overlap(faults, sc.plant.Ts)
    if pair is not None:
        i, j = pair
        expected, found = overlap_text(faults[i], faults[j], sc.plant.Ts, f"plant.faults[{i}]")
        raise ScenarioError(f"plant.faults[{j}]", expected, found)
    if place and any(c.auto for c in ctrls):
        ctrls = [_place_auto(sc, family, robot, plant_params, actuator, traj, tparams, c, f"controllers[{i}].gains")
                 if c.auto else c for i, c in enumerate(ctrls)]
    return Resolved(family, rname, params, plant, plant_params, space, window, actuator, encoder, traj, tparams,
                    tuple(ctrls), steps, supervisor, tuple(faults), pfriction,
                    play(family, plant, plant_params, sc.plant.play, robot.n_joints), mount)


# -- "auto" gains: the margins design on the scenario's robot ----------------------------------------

def _check_auto(family: str, rec: R.ControllerKind, auto: tuple, table: dict, path: str) -> None:
    """"auto" only for pkmlab's own controllers, and for the linear feedback all together or not at all."""
    from ..control.margins import FEEDBACK_FIELDS

    if not auto:
        return
    fb = FEEDBACK_FIELDS.get((family, rec.kind))
    if fb is None or not R.is_builtin(rec):
        raise ScenarioError(f"{path}.{auto[0]}", f"a value: \"auto\" gains are placed for pkmlab's own controllers "
                            f"only ({', '.join(f'{f}/{k}' for f, k in FEEDBACK_FIELDS)}); {rec.kind!r} is a plug-in "
                            "controller, give its gains", AUTO)
    some = [f for f in fb if f in auto]
    if some and len(some) < len(fb):
        rest = [f for f in fb if f not in auto]
        raise ScenarioError(f"{path}.{rest[0]}", f"\"auto\" too: the margins design places {', '.join(fb)} together "
                            f"(all \"auto\" or none)", table.get(rest[0]))


_AUTO_MEMO: dict[str, dict] = {}
"""Placed gains per process, keyed on everything the design reads (deterministic: a rerun gives the
same numbers, so the memo only saves time)."""


def _place_auto(sc: Scenario, family: str, robot, plant_params, actuator, traj: R.TrajectoryKind, tparams: dict,
                rc: ResolvedController, path: str) -> ResolvedController:
    """``rc`` with its "auto" gains placed by the built-in scenarios' margins design
    (``control.margins.place_gains``) for the scenario's nominal robot (payload and model errors are
    unknown to a designer) on the scenario's plant: its elastic transmission (``[plant.params]``) when
    the plant is elastic, else the rigid robot; its drives (current loop, delay), control period and
    estimator; at the nominal pose (the centre of the trajectory's bounding box) and the worst of a
    grid over that box (``GRID_POINTS`` per axis, expanded by ``EXPAND``). Feedback fields get the
    placed values; the adaptive's lambda_0 and gamma scale with them (``auto_extras``); other "auto"
    fields keep the robot's defaults. ``rc.auto`` then holds the bandwidth, zeta, inertia and the
    margins at both poses."""
    import time

    from ..control import margins as MG
    from ..plant.elastic import ElasticParams

    auto = rc.auto["fields"]
    kind = rc.kind.kind
    fb = MG.FEEDBACK_FIELDS[(family, kind)]
    placing = fb[0] in auto
    key = repr((family, robot.params, sc.plant.model, plant_params, actuator, sc.plant.Ts, traj.kind, sorted(tparams.items()),
                sc.trajectory.peak_acceleration_g, sc.trajectory.cycles, rc.estimator.kind, rc.estimator_params,
                MG.feedback_identity(family, kind, rc.gains, rc.model) if placing else (kind, rc.gains)))
    if key not in _AUTO_MEMO:
        t0 = time.perf_counter()
        try:
            elastic = isinstance(plant_params, ElasticParams) and not plant_params.is_rigid
            tr = plant_params.resolve(robot) if elastic else None
            t = sc.trajectory
            cyc = traj.make(t.peak_acceleration_g, t.cycles, **tparams) if traj.cycles else \
                traj.make(t.peak_acceleration_g, **tparams)
            path_ = getattr(cyc, "trajectory", cyc)
            X = np.asarray(path_.sample(np.linspace(0.0, path_.duration, 4001))[0], float)
            lo, hi = X.min(axis=0), X.max(axis=0)
            x_nom = 0.5 * (lo + hi)
            if not robot.workspace.contains(x_nom):
                raise ScenarioError("trajectory.params", "a trajectory inside the robot's workspace (the \"auto\" gains "
                                    f"of {rc.name} are placed at the centre of its box)",
                                    [round(float(v), 4) for v in x_nom], hint="`pkmlab robot FILE` shows where it reaches")
            design = MG.auto_design(family, kind, robot, rc.model, x_nom)
            info = {"plant_model": "elastic" if elastic else "rigid", "design": design}
            if placing:
                grid = MG.box_grid(lo, hi, MG.GRID_POINTS[family], MG.EXPAND, robot.workspace.contains)

                plants: dict = {}

                def loop_at(g, x):
                    return MG.make_loop(family, kind, g, x, robot, robot, tr, actuator, sc.plant.Ts, rc.estimator.kind,
                                        rc.estimator_params, rc.model, plant_cache=plants)

                placed = MG.place_gains(family, kind, rc.gains, x_nom, grid, loop_at, sc.plant.Ts,
                                        actuator.current_loop_time_constant, design)
                info.update({k: v for k, v in placed.items() if k != "gains"})
                info["feedback"] = {f: float(getattr(placed["gains"], f)) for f in fb}
            info["seconds"] = time.perf_counter() - t0
            _AUTO_MEMO[key] = info
        except ScenarioError:
            raise
        except (ValueError, ArithmeticError, np.linalg.LinAlgError, PkmlabError) as e:
            raise ScenarioError(path, "gains the margins design can place (\"auto\") for this robot, plant and "
                                "trajectory", None, hint=f"{type(e).__name__}: {e}") from None
    info = dict(_AUTO_MEMO[key])
    g = dataclasses.replace(rc.gains, **info["feedback"]) if placing else rc.gains
    extra = MG.auto_extras(family, kind, g, info["design"])
    values = {f: getattr(g, f) for f in fb if f in auto}
    values.update({f: v for f, v in extra.items() if f in auto})
    values = {f: tuple(float(e) for e in v) if isinstance(v, tuple) else float(v) for f, v in values.items()}
    info.update(fields=auto, values=values)
    return dataclasses.replace(rc, gains=dataclasses.replace(rc.gains, **values) if values else rc.gains, auto=info)
