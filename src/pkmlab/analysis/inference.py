"""Calibration as inference (issue 17, item 4): the prototype's unknowns fitted jointly on the
training half of the paper's evidence (``analysis/evidence.py``), the held-out half predicted.

A **hypothesis** is a mechanism set: scenario assignments that switch mechanisms on (``fixed``) and
at most ``MAX_UNKNOWNS`` **unknowns**, each a number with a range stated before fitting (from parts,
datasheets or literature: ``Unknown.source``). An unknown is either a scenario key (a dotted path,
``plant.params.first_mode_hz``) or the feedback bandwidth of a controller as a fraction ``s`` of the
scenario's (margin-limited) design: ``controllers.<name>.bandwidth``. The fraction re-places the
controller's PID on its own design (``control/gain_placement.gains_at_bandwidth``): with
k_p = M w^2, k_d = 2 zeta M w, k_i = r M w^3, a fraction s gives k_p s^2, k_d s, k_i s^3.

The **loss** of a candidate is over the training items only: for an item compared by ratio, the
squared log of predicted / paper; for an item that must hold a bound (at most, between, within %),
the squared log of how far outside it lies (0 inside); an item the run could not measure (a run
that failed or stopped) counts ``UNMEASURED_LOSS``. The loss is the mean over the items.

The fit is CMA-ES (``cma``, as ``pkmlab tune``) in the unit box of the unknowns (log scale where
``Unknown.log``). Every evaluation is appended to a JSON-lines cache as it finishes, keyed by the
hypothesis and the unknowns' values: a rerun reads it and evaluates nothing twice (resumable), and
Ctrl-C returns the best candidate so far, marked interrupted.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from .._process import Terminated
from ..errors import ConfigError
from .evidence import Evidence, load_evidence, score

STOPS = (KeyboardInterrupt, Terminated)
"""What stops a fit and keeps the best so far: Ctrl-C, or SIGTERM / SIGHUP under
``_process.terminate_on_sigterm`` (a kill -9 keeps the cache, which a rerun reads)."""
MAX_UNKNOWNS = 6
"""The issue's bound: at most 6 unknowns per robot, fitted jointly."""
UNMEASURED_LOSS = 4.0
"""Loss of a training item a run could not measure: (log 7.4)^2, worse than any factor the paper's
rows and a plausible robot differ by."""
BANDWIDTH_SUFFIX = ".bandwidth"


@dataclass(frozen=True)
class Unknown:
    """One unknown of the prototype: ``path`` (a dotted scenario key, or
    ``controllers.<name>.bandwidth`` for a feedback bandwidth fraction), its range [lo, hi] in
    ``unit`` (stated before fitting), searched on a log scale when ``log``; ``source``: where the range
    comes from (parts, datasheet, literature, the margins)."""

    name: str
    path: str
    lo: float
    hi: float
    unit: str = ""
    log: bool = True
    source: str = ""
    also: tuple[str, ...] = ()
    """More scenario keys set to the same value (one friction coefficient for two kinds of joint)."""
    listed: bool = False
    """The key takes a list: the value is assigned as ``[v]`` (a one-harmonic cogging amplitude)."""

    def __post_init__(self):
        """lo and hi finite with lo < hi (and lo > 0 on a log scale); a name and a path."""
        for f in ("lo", "hi"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ConfigError(f"unknown {self.name!r}: {f} must be a finite number, got {v!r}")
        if not self.lo < self.hi:
            raise ConfigError(f"unknown {self.name!r}: the range must have lo < hi, got [{self.lo!r}, {self.hi!r}]")
        if self.log and self.lo <= 0:
            raise ConfigError(f"unknown {self.name!r}: a log-scale range must have lo > 0, got {self.lo!r}")
        if not self.name or not self.path:
            raise ConfigError(f"an unknown needs a name and a path, got name={self.name!r}, path={self.path!r}")

    def value(self, u: float) -> float:
        """The value at u in [0, 1] of the search box (clipped)."""
        u = min(max(float(u), 0.0), 1.0)
        if self.log:
            return math.exp(math.log(self.lo) + u * (math.log(self.hi) - math.log(self.lo)))
        return self.lo + u * (self.hi - self.lo)

    def unit_of(self, v: float) -> float:
        """The inverse of ``value``: where v sits in [0, 1]."""
        if self.log:
            return (math.log(v) - math.log(self.lo)) / (math.log(self.hi) - math.log(self.lo))
        return (v - self.lo) / (self.hi - self.lo)

    def inside(self, v: float) -> bool:
        return self.lo <= v <= self.hi


@dataclass(frozen=True)
class Hypothesis:
    """A mechanism set for one robot: ``fixed`` scenario assignments applied to every training
    scenario, and the ``unknowns`` fitted (at most ``MAX_UNKNOWNS``, names unique)."""

    name: str
    robot: str
    description: str
    unknowns: tuple[Unknown, ...]
    fixed: tuple[str, ...] = ()
    start: dict = field(default_factory=dict)
    """Optional starting values {unknown name: value} (default: the middle of each box)."""
    base: str = ""
    """A baseline robot of ``BASELINES`` (its per-scenario assignments applied before ``fixed`` and the
    unknowns), so that a hypothesis means the same robot whatever the built-in scenarios hold; a
    bandwidth fraction is of that robot's gains."""

    def __post_init__(self):
        if not 1 <= len(self.unknowns) <= MAX_UNKNOWNS:
            raise ConfigError(f"hypothesis {self.name!r}: 1 to {MAX_UNKNOWNS} unknowns, got {len(self.unknowns)}")
        names = [u.name for u in self.unknowns]
        if len(set(names)) != len(names):
            raise ConfigError(f"hypothesis {self.name!r}: unknown names must be unique, got {names}")
        for k, v in self.start.items():
            u = next((x for x in self.unknowns if x.name == k), None)
            if u is None or not isinstance(v, (int, float)) or not math.isfinite(v) or not u.inside(v):
                raise ConfigError(f"hypothesis {self.name!r}: start {k} = {v!r} is not a value of an unknown "
                                  "inside its range")

    def values(self, x) -> dict[str, float]:
        """{unknown name: value} at the point x of the unit box."""
        return {u.name: u.value(xi) for u, xi in zip(self.unknowns, x)}

    def x0(self) -> np.ndarray:
        return np.array([u.unit_of(self.start[u.name]) if u.name in self.start else 0.5 for u in self.unknowns])


R4_BEFORE = "elastic before issue 17 (f_1 = 30.8 Hz)"
PAR2_BEFORE = "elastic before issue 17 (zeta_1 = 0.033)"
"""The baselines' labels (``BASELINES``): every hypothesis starts from its robot's, so it is the same
robot whatever the built-in scenarios become."""
R4_SUBSTEPS = "plant.substeps=6"
"""Every R4 hypothesis integrates the transmissions at 6 RK4 sub-steps: enough for f_1 up to about
104 Hz (the plant's eigenvalue check), so no candidate of a range is refused for its step size."""
R4_FIRST_MODE = Unknown(
    "first_mode_hz", "plant.params.first_mode_hz", 20.0, 100.0, "Hz",
    source="light carbon-arm Delta robots: tens of Hz (analysis/calibration.py); the parts' own stiffness "
           "gives 87.5 Hz (plant/elastic_parts.py)")
R4_PARTS_MODE = Unknown(
    "first_mode_hz", "plant.params.first_mode_hz", 50.0, 100.0, "Hz",
    source="the parts' own stiffness, 87.5 Hz (plant/elastic_parts.py: the arm tube, the motor's hub and the "
           "forearms' axial stiffness in series), within -40 % / +15 % for the joints the estimate lumps")
R4_FF_BANDWIDTH = Unknown(
    "ff_bandwidth", "controllers.dual_space_ff.bandwidth", 0.3, 1.0, "of the design", log=False,
    source="from a floor of 30 % (a PID at a third of the bandwidth the margins allow) up to the margin-limited "
           "design (w = 159.6 rad/s, 6 dB / 30 deg on the 30.8 Hz robot; 162.8 rad/s on the 87.5 Hz one, so "
           "every fraction <= 1 meets the margins on every candidate with f_1 >= 30.8 Hz)")
R4_ADAPTIVE_BANDWIDTH = Unknown(
    "adaptive_bandwidth", "controllers.dual_space_adaptive.bandwidth", 0.3, 1.0, "of the design", log=False,
    source="as ff_bandwidth")
R4_MOTOR_FRICTION = Unknown(
    "motor_coulomb", "robot.params.dry_friction", 0.05, 5.0, "N.m",
    source="each actuated joint's Coulomb friction (the direct-drive motor's bearing, seal and the arm's "
           "pivot): preloaded crossed-roller bearings of 100-200 mm bore start at ~0.5-3 N.m (catalogue "
           "figures quoted from memory: to check); today's chosen value 0.2 N.m; at most 4 % of 127 N.m")
R4_PASSIVE_FRICTION = Unknown(
    "passive_coulomb", "plant.passive_friction.elbow_coulomb", 0.003, 0.3, "N.m",
    also=("plant.passive_friction.ball_coulomb",),
    source="each passive joint's Coulomb friction, elbows and plate joints alike (docs/passive-friction.md: "
           "0.01-0.1 N.m for ball joints / rod ends, 1e-3 - 1e-2 N.m for rolling bearings)")
R4_COGGING = Unknown(
    "cogging", "plant.actuator.drive_errors.cogging_amplitude", 0.1, 2.5, "N.m", listed=True,
    source="the motors' cogging + ripple at 48 per revolution (plant/drive_errors.py: 0.5-2 % of the rated "
           "torque; up to 2 % of 127 N.m)")
_FRICTION_SMOOTH = "robot.params.dry_friction_velocity=0.05"
"""The motors' Coulomb friction smoothed over 0.05 rad/s (today 0.02): up to 5 N.m its slope f_d / v_s
stays inside what 6 sub-steps resolve; still small against the 10-50 rad/s of a cycle."""
_ELASTIC = ('plant.model="elastic"', "plant.params.damping_ratio=0.02", R4_SUBSTEPS)

PAR2_DAMPING = Unknown(
    "damping_ratio", "plant.params.damping_ratio", 0.005, 0.2, "",
    source="a transmission's first-mode damping ratio: 0.5-5 % for bolted steel and aluminium structures, "
           "up to ~10-20 % with the drives' own damping (analysis/calibration.py)")
PAR2_DRIVE_INERTIA = Unknown(
    "drive_inertia", "robot.params.drive_inertia", 0.05, 0.5, "kg m^2",
    source="the rotor of a 500 N.m direct-drive torque motor: catalogue rotors of that class are ~0.05-0.4 "
           "kg m^2 (from memory: to check); chosen today 0.2")
PAR2_ARM_INERTIA = Unknown(
    "arm_inertia", "robot.params.arm_inertia", 0.03, 0.12, "kg m^2",
    source="an arm of 0.28 m built for 20 G: 1-3 kg, M L^2 / 3 = 0.026-0.078 kg m^2, plus the hub clamp")
PAR2_PLATE_MASS = Unknown(
    "plate_mass", "robot.params.plate_mass", 0.2, 1.5, "kg",
    source="the travelling plate with its joints and gripper: 0.2-1.5 kg on planar PKMs of this size")
PAR2_DRY = Unknown(
    "dry_friction", "robot.params.dry_friction", 0.3, 15.0, "N.m",
    source="each joint's Coulomb friction: 0.1-3 % of the 500 N.m torque (bearings, seals)")
PAR2_VISCOUS = Unknown(
    "viscous_friction", "robot.params.viscous_friction", 0.1, 5.0, "N.m s/rad",
    source="each joint's viscous friction (bearings, the motor's eddy currents): chosen today 1.5")
_PAR2_ELASTIC = ('plant.model="elastic"',)

HYPOTHESES = {
    "r4-soft-transmission": Hypothesis(
        "r4-soft-transmission", "r4",
        "today's elastic R4: the transmissions' first mode alone, at the scenarios' margin-limited gains",
        (R4_FIRST_MODE,), base=R4_BEFORE, fixed=_ELASTIC, start={"first_mode_hz": 30.8}),
    "r4-stiffness-and-gains": Hypothesis(
        "r4-stiffness-and-gains", "r4",
        "the transmissions' first mode and the Cartesian PID's bandwidth of both dual-space controllers "
        "(a fraction of the margin-limited design: the prototype's gains are not given)",
        (R4_FIRST_MODE, R4_FF_BANDWIDTH, R4_ADAPTIVE_BANDWIDTH), base=R4_BEFORE, fixed=_ELASTIC),
    "r4-parts-gains-friction": Hypothesis(
        "r4-parts-gains-friction", "r4",
        "the parts' stiffness (f_1 near 87.5 Hz), the unknown PID bandwidths and the motors' Coulomb friction",
        (R4_PARTS_MODE, R4_FF_BANDWIDTH, R4_ADAPTIVE_BANDWIDTH, R4_MOTOR_FRICTION),
        base=R4_BEFORE, fixed=(*_ELASTIC, _FRICTION_SMOOTH),
        start={"first_mode_hz": 87.5, "ff_bandwidth": 0.9, "adaptive_bandwidth": 0.9, "motor_coulomb": 2.0}),
    "r4-parts-gains-friction-drives": Hypothesis(
        "r4-parts-gains-friction-drives", "r4",
        "that + the passive joints' Coulomb friction + the motors' cogging",
        (R4_PARTS_MODE, R4_FF_BANDWIDTH, R4_ADAPTIVE_BANDWIDTH, R4_MOTOR_FRICTION, R4_PASSIVE_FRICTION, R4_COGGING),
        base=R4_BEFORE, fixed=(*_ELASTIC, _FRICTION_SMOOTH, "plant.actuator.drive_errors.cogging_harmonic=[48]"),
        start={"first_mode_hz": 87.5, "ff_bandwidth": 0.9, "adaptive_bandwidth": 0.9, "motor_coulomb": 2.0,
               "passive_coulomb": 0.03, "cogging": 1.0}),
    "par2-damping": Hypothesis(
        "par2-damping", "par2",
        "today's elastic PAR2: the chosen dynamic parameters, the transmissions' damping ratio alone",
        (PAR2_DAMPING,), base=PAR2_BEFORE, fixed=_PAR2_ELASTIC, start={"damping_ratio": 0.033}),
    "par2-dynamics": Hypothesis(
        "par2-dynamics", "par2",
        "PAR2's dynamic parameters (the paper gives none): the rotors' and arms' inertias, the plate's mass, "
        "and the transmissions' damping",
        (PAR2_DRIVE_INERTIA, PAR2_ARM_INERTIA, PAR2_PLATE_MASS, PAR2_DAMPING), base=PAR2_BEFORE, fixed=_PAR2_ELASTIC,
        start={"drive_inertia": 0.2, "arm_inertia": 0.06, "plate_mass": 0.5, "damping_ratio": 0.033}),
    "par2-dynamics-friction": Hypothesis(
        "par2-dynamics-friction", "par2",
        "that + the joints' Coulomb and viscous friction",
        (PAR2_DRIVE_INERTIA, PAR2_ARM_INERTIA, PAR2_PLATE_MASS, PAR2_DAMPING, PAR2_DRY, PAR2_VISCOUS),
        base=PAR2_BEFORE, fixed=_PAR2_ELASTIC,
        start={"drive_inertia": 0.2, "arm_inertia": 0.06, "plate_mass": 0.5, "damping_ratio": 0.033,
               "dry_friction": 3.0, "viscous_friction": 1.5}),
}
"""The built-in hypotheses, by name. More mechanisms (passive-joint friction, play, drive errors)
join as they become plant options (issue 17, item 1)."""


def _controller_kind(path: str) -> str:
    return path[len("controllers."):-len(BANDWIDTH_SUFFIX)]


def assignments(scenario, hyp: Hypothesis, values: dict[str, float]) -> list[str]:
    """The scenario assignments of a candidate: the hypothesis' base robot's and ``fixed``, each
    scenario-key unknown, and each bandwidth fraction as the re-placed gains of every controller of
    that kind (on the base robot's gains)."""
    from ..control.gain_placement import design_of, gains_at_bandwidth
    from ..scenarios import resolve

    before = list(BASELINES[hyp.robot][hyp.base].get(scenario.name, ()) if hyp.base else ())
    out = before + list(hyp.fixed)
    res = None
    for u in hyp.unknowns:
        v = values[u.name]
        if not u.path.endswith(BANDWIDTH_SUFFIX):
            text = f"[{float(v)!r}]" if u.listed else f"{float(v)!r}"
            out.extend(f"{p}={text}" for p in (u.path, *u.also))
            continue
        # the gains a fraction is of: the base robot's (fixed may be a partial table, so not with it)
        res = res or resolve(scenario.override(before) if before else scenario)
        kind = _controller_kind(u.path)
        for c in res.controllers:
            if c.kind.kind != kind:
                continue
            d = design_of(kind, c.gains)
            g = gains_at_bandwidth(kind, c.gains, v * d["w"], d)
            for k in ("kp", "kd", "ki"):
                if hasattr(g, k):
                    out.append(f"controllers.{c.name}.gains.{k}={float(getattr(g, k))!r}")
    return out


def training_scenarios(ev: Evidence, splits: tuple[str, ...] = ("train",)) -> dict[str, set[str]]:
    """{scenario: controllers} that the items of ``splits`` need (default: the training items)."""
    need: dict[str, set[str]] = {}
    for it in ev.items:
        if it.split in splits:
            need.setdefault(it.scenario, set()).add(it.controller)
            if it.vs_controller:
                need.setdefault(it.vs_scenario or it.scenario, set()).add(it.vs_controller)
    return need


def run_candidate(hyp: Hypothesis, values: dict[str, float], scenarios: dict[str, set[str]]) -> dict:
    """{scenario: {controller: metrics row}} of the runs at ``values`` (``run_assigned``)."""
    return run_assigned(lambda base: assignments(base, hyp, values), scenarios)


def run_assigned(assigns_of: Callable, scenarios: dict[str, set[str]]) -> dict:
    """{scenario: {controller: metrics row}}: each scenario's controllers run with the assignments
    ``assigns_of(built-in scenario)``. A gain one scenario derives from another's step (r4-30g's
    not-retuned feedforward takes the K_ffc of r4-20g-payload's sweep) is taken from that scenario's
    run *here*, on the same candidate (its plant, drives, friction and gains): the scenarios another
    refers to run first. A scenario that cannot be built or run (ConfigError: e.g. a transmission too
    stiff for its sub-steps, or a sweep none of whose runs finished) is left out (its items: not
    measured)."""
    from ..scenarios import resolve
    from ..scenarios.schema import load
    from ..studies.pipeline import run_controllers

    bases = {n: load(n) for n in scenarios}
    cross = {n: [(c.name, f, ref[1:].split("/", 1)) for c in resolve(b).controllers for f, ref in c.refs.items()
                 if "/" in ref and c.name in scenarios[n]] for n, b in bases.items()}
    referred = {o for refs in cross.values() for _, _, (o, _) in refs}
    out, built = {}, {}
    for name in sorted(scenarios, key=lambda n: (n not in referred, n)):
        try:
            sc = bases[name].override(list(assigns_of(bases[name])))
            extra = []
            for ctrl, f, (other, step) in cross[name]:
                src = next((c.name for c in resolve(built[other]).controllers if c.refs.get(f) == "@" + step), None) \
                    if other in out else None
                v = out[other].get(src, {}).get(f) if src else None
                if isinstance(v, (int, float)) and math.isfinite(v):
                    extra.append(f"controllers.{ctrl}.gains.{f}={float(v)!r}")
            sc = sc.override(extra) if extra else sc
            built[name] = sc
            out[name] = run_controllers(sc, sorted(scenarios[name]))
        except ConfigError:
            continue
    return out


def _gains(names: tuple[str, ...], kp: float, ki: float, kd: float) -> list[str]:
    return [f"controllers.{n}.gains.{k}={v!r}" for n in names for k, v in (("kp", kp), ("ki", ki), ("kd", kd))]


_R4_TODAY_PLANT = ['plant.model="elastic"', "plant.params.first_mode_hz=30.8", "plant.params.damping_ratio=0.02",
                   "robot.params.dry_friction=0.2", "robot.params.dry_friction_velocity=0.02",
                   "plant.passive_friction={}", "plant.actuator.drive_errors={}"]
_R4_TODAY_PICK = ("dual_space_ff_tuned", "dual_space_ff_retuned", "dual_space_ff_not_retuned", "dual_space_adaptive")
BASELINES: dict[str, dict[str, dict[str, list[str]]]] = {
    "r4": {
        "rigid": {s: ['plant.model="rigid"', "plant.params={}"] for s in ("r4-20g-payload", "r4-30g", "r4-100g")},
        R4_BEFORE: {
            "r4-20g-payload": _R4_TODAY_PLANT + ["plant.substeps=2"] + _gains(_R4_TODAY_PICK[:1] + _R4_TODAY_PICK[3:], 22930.0, 366100.0, 143.6),
            "r4-30g": _R4_TODAY_PLANT + ["plant.substeps=2"] + _gains(_R4_TODAY_PICK[1:], 22930.0, 366100.0, 143.6),
            "r4-100g": _R4_TODAY_PLANT + ["plant.substeps=6"] + _gains(("dual_space_ff",), 17360.0, 241200.0, 125.0)},
    },
    "par2": {
        "rigid": {"par2-20g": ['plant.model="rigid"', "plant.params={}"]},
        PAR2_BEFORE: {"par2-20g": ['plant.model="elastic"', "plant.params.damping_ratio=0.033",
                                   "robot.params.drive_inertia=0.2", "robot.params.arm_inertia=0.06",
                                   "robot.params.plate_mass=0.5", "robot.params.dry_friction=3.0",
                                   "robot.params.viscous_friction=1.5"]},
    },
}
"""The robots a calibration's new default is compared with, as per-scenario assignments: "rigid", the
rigid twin of the default robot (its transmissions rigid, its friction, drives and gains the
default's: what the elasticity adds, as reproduce's rigid column), and the elastic robot of the
scenarios before issue 17 (its plant and gains written out, so it stays that robot whatever the
built-in scenarios become)."""


VARIANTS = {"r4-rigid": ("r4", "rigid"), "r4-soft-30.8hz": ("r4", R4_BEFORE),
            "par2-rigid": ("par2", "rigid"), "par2-zeta-0.033": ("par2", PAR2_BEFORE)}
"""The baselines by short name, for ``pkmlab run SCENARIO --variant NAME``."""


def before_issue_17(scenario: str) -> list[str] | None:
    """The assignments that put a built-in paper scenario on its robot before issue 17's fit (the
    ``R4_BEFORE`` / ``PAR2_BEFORE`` baseline); None for a scenario that has none."""
    for robot, label in (("r4", R4_BEFORE), ("par2", PAR2_BEFORE)):
        if scenario in BASELINES[robot][label]:
            return list(BASELINES[robot][label][scenario])
    return None


def variant_assignments(name: str, scenario: str) -> list[str]:
    """The assignments of the named variant (``VARIANTS``) for ``scenario``; a ConfigError names the
    variants, or the scenarios the variant is defined for."""
    if name not in VARIANTS:
        raise ConfigError(f"--variant {name!r}: the variants are {', '.join(VARIANTS)}")
    robot, label = VARIANTS[name]
    table = BASELINES[robot][label]
    if scenario not in table:
        raise ConfigError(f"--variant {name!r} is defined for the scenarios {', '.join(table)}, not {scenario!r}")
    return list(table[scenario])


def stored(robot: str) -> dict | None:
    """The calibration result shipped with pkmlab (``pkmlab/data/calibration/ROBOT.json``, written by
    ``pkmlab calibrate ROBOT``), None if there is none."""
    from importlib import resources

    f = resources.files("pkmlab").joinpath("data").joinpath("calibration").joinpath(f"{robot}.json")
    return json.loads(f.read_text()) if f.is_file() else None


def run_fixed(assigns: dict[str, list[str]], scenarios: dict[str, set[str]]) -> dict:
    """``run_assigned`` for fixed per-scenario assignments (a baseline)."""
    return run_assigned(lambda base: assigns.get(base.name, ()), scenarios)


def baseline_record(robot: str, name: str, evidence: Evidence | None = None, cache: Path | None = None) -> dict:
    """The ``record`` of a baseline robot (``BASELINES``) on every item, through the cache."""
    ev = evidence or load_evidence(robot)
    assigns = BASELINES[robot][name]
    k = hashlib.sha256(json.dumps({"f": CACHE_FORMAT, "baseline": name, "a": assigns, "code": code_stamp(),
                                   "ev": hashlib.sha256(repr(ev.items).encode()).hexdigest()}).encode()).hexdigest()[:20]
    seen = read_cache(cache)
    if k in seen:
        return seen[k]
    d = {"key": k, "baseline": name, **record(score(ev, run_fixed(assigns, training_scenarios(ev, ("train", "heldout")))), {})}
    append(cache, d)
    return d


def predict(hyp: Hypothesis, values: dict[str, float], evidence: Evidence | None = None) -> dict:
    """Every item of the evidence (training and held-out) scored at ``values``: ``score``'s result with
    "train_loss" and "heldout_loss" added."""
    ev = evidence or load_evidence(hyp.robot)
    scored = score(ev, run_candidate(hyp, values, training_scenarios(ev, ("train", "heldout"))))
    scored["train_loss"], scored["heldout_loss"] = loss(scored, "train"), loss(scored, "heldout")
    return scored


def item_loss(r: dict) -> float:
    """One scored item's loss (see the module docstring)."""
    if r["holds"] is None or not math.isfinite(r.get("predicted", math.nan)):
        return UNMEASURED_LOSS
    ratio = r.get("ratio", math.nan)
    if r.get("compare") in ("ratio_within", "same_side") and math.isfinite(ratio) and ratio > 0:
        return math.log(ratio) ** 2
    if r["holds"]:
        return 0.0
    p, q = abs(r.get("paper", math.nan)), abs(r["predicted"])
    if math.isfinite(p) and p > 0 and q > 0:
        return math.log(q / p) ** 2 + 0.01  # outside its bound: at least a little loss
    return 1.0


def loss(scored: dict, split: str = "train") -> float:
    """Mean ``item_loss`` over the items of ``split``."""
    rows = [r for r in scored["items"] if r["split"] == split]
    return float(np.mean([item_loss(r) for r in rows])) if rows else math.nan


def record(scored: dict, values: dict[str, float]) -> dict:
    """What the cache keeps of one evaluation: the values, both losses, the summary and each item's
    prediction (id, split, predicted, ratio, holds, item loss, signed residual)."""
    return {"values": values, "train_loss": loss(scored, "train"), "heldout_loss": loss(scored, "heldout"),
            "summary": scored["summary"],
            "items": [{"id": r["id"], "split": r["split"], "predicted": _finite_or_none(r.get("predicted")),
                       "ratio": _finite_or_none(r.get("ratio")), "holds": r["holds"], "loss": item_loss(r),
                       "residual": residual(r)} for r in scored["items"]]}


def _finite_or_none(v):
    return float(v) if isinstance(v, (int, float)) and math.isfinite(v) else None


def residual(r: dict) -> float:
    """The signed residual of one scored item, whose square is ``item_loss``: log(predicted / paper) for
    an item compared by ratio, +sqrt(loss) for a bound missed, 0 for a bound met."""
    ratio = r.get("ratio", math.nan)
    if (r["holds"] is not None and r.get("compare") in ("ratio_within", "same_side")
            and isinstance(ratio, float) and math.isfinite(ratio) and ratio > 0):
        return math.log(ratio)
    return math.sqrt(item_loss(r))


CACHE_FORMAT = 2


CODE_EXCLUDED = ("cli", "report", "realtime", "analysis/inference_stats.py", "studies/inference.py", "_kernel_cache.py")
"""Code no evaluation runs: the commands, reports, the real-time target, what only reads the
evaluations (the intervals, leave-one-out and Sobol tables, the protocol's driver), and where the
compiled kernels are cached."""


@functools.lru_cache(maxsize=1)
def code_stamp() -> str:
    """What a cached evaluation's result depends on besides the candidate: pkmlab's version and the
    source of every module an evaluation may run (all of the package but ``CODE_EXCLUDED``), the
    built-in scenarios' text included. Any edit of them gives new keys, so a cache never serves a
    result of other code."""
    from importlib import resources

    from .. import __version__

    root = resources.files("pkmlab")
    h = hashlib.sha256(__version__.encode())

    def walk(d, rel=""):
        for f in sorted(d.iterdir(), key=lambda f: f.name):
            name = f"{rel}{f.name}"
            if f.is_dir():
                if name not in CODE_EXCLUDED and f.name != "__pycache__":
                    walk(f, name + "/")
            elif f.name.endswith((".py", ".toml")) and name not in CODE_EXCLUDED:
                h.update(name.encode() + b"\0" + f.read_bytes())

    walk(root)
    return h.hexdigest()[:16]


def _key(hyp: Hypothesis, values: dict[str, float], evidence: Evidence | None = None, splits=("train",)) -> str:
    """The cache key of an evaluation: the hypothesis (name, fixed assignments, unknowns' paths), the
    values, the evidence's items, the splits run and ``code_stamp``."""
    ev = "" if evidence is None else repr(evidence.items)
    blob = json.dumps({"f": CACHE_FORMAT, "h": hyp.name, "base": hyp.base, "fixed": hyp.fixed,
                       "paths": [u.path for u in hyp.unknowns],
                       "v": {k: round(v, 12) for k, v in sorted(values.items())}, "splits": list(splits),
                       "ev": hashlib.sha256(ev.encode()).hexdigest(), "code": code_stamp()})
    return hashlib.sha256(blob.encode()).hexdigest()[:20]


def append(cache: Path | None, d: dict) -> None:
    """One evaluation appended to the cache as one line (a kill mid-write leaves a half line that
    ``read_cache`` skips)."""
    if cache is not None:
        with open(cache, "a") as fh:
            fh.write(json.dumps(d) + "\n")


def read_cache(path: Path | None) -> dict[str, dict]:
    """The evaluations already in a cache file (a line a run wrote half when it was killed is skipped)."""
    out = {}
    if path is None or not Path(path).exists():
        return out
    for line in Path(path).read_text().splitlines():
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(d, dict) and "key" in d:
            out[d["key"]] = d
    return out


class Evaluator:
    """Evaluations of one hypothesis' candidates on the evidence, cached: ``self(values)`` is the
    ``record`` of the runs the items of ``splits`` need (default: the training items), read from the
    JSON-lines ``cache`` when it holds it, else run and appended to it as it finishes (so a killed
    run loses at most the evaluation under way). ``run(values)`` replaces the runs (tests):
    {scenario: {controller: metrics}}. ``progress(record)`` is called after each evaluation;
    ``n_cached`` / ``n_run`` count them."""

    def __init__(self, hyp: Hypothesis, evidence: Evidence | None = None, splits=("train",),
                 cache: Path | None = None, run: Callable[[dict[str, float]], dict] | None = None,
                 progress: Callable[[dict], None] | None = None):
        self.hyp, self.ev, self.splits = hyp, evidence or load_evidence(hyp.robot), tuple(splits)
        scen = training_scenarios(self.ev, self.splits)
        self.run = run or (lambda values: run_candidate(hyp, values, scen))
        self.cache, self.progress = cache, progress
        self.seen = read_cache(cache)
        self.n_cached = self.n_run = 0

    def __call__(self, values: dict[str, float]) -> dict:
        k = _key(self.hyp, values, self.ev, self.splits)
        if k in self.seen and "items" in self.seen[k]:
            d = self.seen[k]
            self.n_cached += 1
        else:
            d = {"key": k, **record(score(self.ev, self.run(values)), values)}
            self.seen[k] = d
            self.n_run += 1
            append(self.cache, d)
        if self.progress:
            self.progress(d)
        return d


def fit(hyp: Hypothesis, evidence: Evidence | None = None, budget: int = 60, seed: int = 0,
        cache: Path | None = None, progress: Callable[[dict], None] | None = None,
        evaluate: Callable[[dict[str, float]], dict] | None = None, sigma0: float = 0.25,
        x0=None) -> dict:
    """Fit ``hyp``'s unknowns on the training items of ``evidence`` (default: the robot's built-in
    file) by CMA-ES (one unknown: scipy's bounded scalar search), for about ``budget`` evaluations
    (CMA-ES stops after the population that reaches it: up to one population more), from ``x0`` (a
    point of the unit box; default ``hyp.x0()``). ``evaluate(values)`` gives the metrics of a
    candidate ({scenario: {controller: metrics}}; default ``run_candidate`` on the training scenarios).

    Returns {"hypothesis", "best" (a ``record`` with its key), "evaluations" (every record, in order),
    "interrupted", "cached" (how many came from the cache)}."""
    import cma

    E = Evaluator(hyp, evidence, ("train",), cache, evaluate, progress)
    evals, interrupted = [], False

    def f(x) -> float:
        d = E(hyp.values(x))
        evals.append(d)
        return d["train_loss"] if math.isfinite(d["train_loss"]) else 1e3

    start = hyp.x0() if x0 is None else np.clip(np.asarray(x0, float), 0.0, 1.0)
    opts = {"bounds": [[0.0] * len(hyp.unknowns), [1.0] * len(hyp.unknowns)], "seed": seed + 1, "verbose": -9,
            "maxfevals": budget}
    try:
        if len(hyp.unknowns) == 1:  # CMA-ES needs two dimensions: a bounded scalar search instead
            from scipy.optimize import minimize_scalar

            minimize_scalar(lambda u: f([u]), bounds=(0.0, 1.0), method="bounded",
                            options={"maxiter": budget, "xatol": 1e-3})
        else:
            es = cma.CMAEvolutionStrategy(start, sigma0, opts)
            while not es.stop() and len(evals) < budget:
                xs = es.ask()
                es.tell(xs, [f(x) for x in xs])
    except STOPS:
        interrupted = True
    best = min(evals, key=lambda d: d["train_loss"] if math.isfinite(d["train_loss"]) else math.inf, default=None)
    return {"hypothesis": hyp.name, "best": best, "evaluations": evals, "interrupted": interrupted,
            "cached": E.n_cached}


__all__ = ["MAX_UNKNOWNS", "UNMEASURED_LOSS", "Unknown", "Hypothesis", "HYPOTHESES", "assignments",
           "training_scenarios", "run_candidate", "predict", "item_loss", "residual", "record", "loss", "read_cache",
           "Evaluator", "fit", "code_stamp", "BASELINES", "VARIANTS", "variant_assignments", "before_issue_17",
           "run_fixed", "run_assigned", "baseline_record", "stored"]
