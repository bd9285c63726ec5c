"""A corpus of bad scenarios, each refused with a message that says where and what.

Each case is a small TOML document made from a built-in scenario, either by a textual edit of its
file (``Edit``: replace a line, add a table, ...) or by ``Scenario.override`` (``Sets``), or written
out (``Raw``). The case names the stage that must refuse it:

- "load": ``Scenario.from_toml`` / ``override`` (the schema and ``resolve``);
- "size": ``pipeline.check_size(b, yes=False)`` (a run above the memory/time limits);
- "reference": ``Built.reference()`` (the trajectory leaves the workspace or nears a singularity);
- "limits": ``consistency.check_run(b)``, which ``pipeline.run`` calls once the reference is sampled
  (the supervisor's limits do not hold the reference, a fault starts after the run's end);

and the message must be one line, hold the case's fragment and, for "load", name the file, the key
path (``<file>: <key.path>: expected ...``) and what was expected. A handful also go through the
command line (``pkmlab run --config FILE --out DIR``): exit code 2, one ``error:`` line, no traceback,
and no --out folder.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.errors import ConfigError, PkmlabError, SingularityError, WorkspaceError
from pkmlab.studies import pipeline as P
from pkmlab.scenarios import Scenario, ScenarioError
from pkmlab.scenarios.consistency import check_run


def builtin_text(name: str) -> str:
    return resources.files("pkmlab.scenarios").joinpath(f"builtin/{name}.toml").read_text(encoding="utf-8")


def ctrl_index(scenario: str, name: str) -> int:
    """The index of a built-in scenario's controller in its list, read from the scenario."""
    return [c.name for c in Scenario.builtin(scenario).controllers].index(name)


def ctrl(scenario: str, name: str) -> str:
    """The key path of a built-in scenario's controller, "controllers[i] (name)"."""
    return f"controllers[{ctrl_index(scenario, name)}] ({name})"


def line_of(scenario: str, text: str) -> int:
    """The (1-based) line of a built-in scenario's file where ``text`` (found once) starts."""
    body = builtin_text(scenario)
    assert body.count(text) == 1, f"{scenario}.toml has {text!r} {body.count(text)} times"
    return body[:body.index(text)].count("\n") + 1


R4_PD = ctrl("r4-30g", "pd")
R4_PD_KP = Scenario.builtin("r4-30g").controllers[ctrl_index("r4-30g", "pd")].gains["kp"]
"""r4-30g's PD kp, as its file writes it ("kp = {R4_PD_KP!r}", once in the file)."""


@dataclass(frozen=True)
class Edit:
    """A built-in scenario's file with textual edits: (old, new) pairs, each ``old`` found exactly
    once (or the n-th occurrence with (old, new, n)), then ``append`` added at the end."""

    name: str
    subs: tuple = ()
    append: str = ""

    def text(self) -> str:
        text = builtin_text(self.name)
        for sub in self.subs:
            old, new, nth = (*sub, None) if len(sub) == 2 else sub
            count = text.count(old)
            assert count >= 1, f"{self.name}.toml has no {old!r}: update the corpus"
            if nth is None:
                assert count == 1, f"{self.name}.toml has {old!r} {count} times: give which one"
                nth = 0
            at = -1
            for _ in range(nth + 1):
                at = text.index(old, at + 1)
            text = text[:at] + new + text[at + len(old):]
        return text + self.append

    def load(self, folder: Path) -> tuple[Scenario, str]:
        path = folder / f"bad-{self.name}.toml"
        path.write_text(self.text(), encoding="utf-8")
        return Scenario.from_toml(path), str(path)

    def where(self, folder: Path) -> str:
        return str(folder / f"bad-{self.name}.toml")


@dataclass(frozen=True)
class Raw:
    """A document written out."""

    body: str

    def text(self) -> str:
        return self.body

    def load(self, folder: Path):
        path = folder / "bad.toml"
        path.write_text(self.body, encoding="utf-8")
        return Scenario.from_toml(path), str(path)

    def where(self, folder: Path) -> str:
        return str(folder / "bad.toml")


@dataclass(frozen=True)
class Sets:
    """A built-in scenario with --set assignments."""

    name: str
    sets: tuple

    def load(self, folder: Path):
        return Scenario.builtin(self.name).override(list(self.sets)), None

    def where(self, folder: Path) -> str:
        return f"{self.name}.toml (built-in) with --set"


@dataclass(frozen=True)
class Case:
    id: str
    source: Edit | Raw | Sets
    path: str | None  # the key path the message names: "<where>: <path>: expected"; None: the file only
    fragment: str
    stage: str = "load"
    error: type = ScenarioError
    cli: bool = False


R4_NO_PRESET = '''[robot]
family = "delta"
name = "my_delta"

[robot.params]
leg_angles = [0.0, 2.0943951023931953, 4.1887902047863905]
base_radius = 0.2
plate_radius = 0.05
arm_length = 0.3
plate_mass = 0.2
forearm_mass = 0.065
actuator_inertia = 0.003
arm_inertia = 0.005
arm_mass = 0.167
'''

CASES = [
    # -- NaN and inf, at several depths ---------------------------------------------------------
    Case("nan-peak-acceleration", Edit("r4-30g", [("peak_acceleration_g = 30.0", "peak_acceleration_g = nan")]),
         "trajectory.peak_acceleration_g", "a finite number, found nan", cli=True),
    Case("inf-forearm-length", Edit("r4-30g", [('[robot.params]\n', '[robot.params]\nforearm_length = inf\n')]),
         "robot.params.forearm_length", "a finite number, found inf"),
    Case("nan-gain-kp", Sets("r4-30g", ["controllers.pd.gains.kp=nan"]), f"{R4_PD}.gains.kp",
         "a finite number, found nan"),
    Case("inf-torque-limit", Edit("par2-20g", [("torque_limit = 500.0", "torque_limit = inf")]),
         "plant.actuator.torque_limit", "a finite number, found inf"),
    Case("nan-observer-eps", Sets("par2-20g", ["controllers.dual_mode.estimator.params.eps=nan"]),
         "controllers[1] (dual_mode).estimator.params.eps", "a finite number, found nan"),
    Case("nan-payload", Edit("r4-20g-payload", [("payload_kg = 0.2", "payload_kg = nan")]), "protocol.payload_kg",
         "a finite number, found nan"),
    Case("minus-inf-in-gamma", Sets("delta-adept", ["controllers.dual_space_adaptive.gains.gamma=[-inf, 0.01]"]),
         "controllers[1] (dual_space_adaptive).gains.gamma[0]", "a finite number, found -inf"),
    Case("nan-in-centre", Edit("r4-100g", [("    -0.55,\n]", "    nan,\n]")]), "trajectory.params.centre",
         "finite numbers"),
    # -- negative masses and lengths ------------------------------------------------------------
    Case("negative-plate-mass", Sets("r4-30g", ["robot.params.plate_mass=-0.2"]), "robot.params.plate_mass",
         "a finite value >= 0, got -0.2"),
    Case("negative-arm-length", Edit("par2-20g", [('[robot.params]\n', '[robot.params]\narm_length = -0.28\n')]),
         "robot.params.arm_length", "a finite value > 0 m, got -0.28", cli=True),
    Case("negative-model-mass", Sets("par2-20g", ["controllers.dual_mode.model.arm_mass=-1.9"]),
         "controllers[1] (dual_mode).model.arm_mass", "a finite value >= 0, got -1.9"),
    Case("negative-half-side", Edit("r4-30g", [("half_side = 0.1", "half_side = -0.1")]), "trajectory.params.half_side",
         "a length in [1e-09, 100] m, found -0.1"),
    Case("negative-payload", Sets("r4-30g", ["protocol.payload_kg=-0.2"]), "protocol.payload_kg", "a value >= 0"),
    # -- the control period and the plant's integration ----------------------------------------------
    Case("zero-Ts", Edit("par2-20g", [("Ts = 0.0005", "Ts = 0.0")]), "plant.Ts", "found 0.0"),
    Case("negative-Ts", Sets("r4-100g", ["plant.Ts=-1e-4"]), "plant.Ts", "found -0.0001"),
    Case("Ts-of-a-second", Sets("r4-100g", ["plant.Ts=1.0"]), "plant.Ts", "a value <= 0.1"),
    Case("zero-substeps", Sets("r4-30g", ["plant.substeps=0"]), "plant.substeps", "a value >= 1, found 0"),
    Case("negative-delay", Sets("r4-30g", ["plant.actuator.delay_samples=-1"]), "plant.actuator.delay_samples",
         "an integer >= 0"),
    Case("model-error-of-minus-100-percent", Sets("r4-30g", ["plant.mass_error=-1"]), "plant.mass_error", "a value > -1"),
    # -- elastic transmissions outside physical sense (plant/elastic.py, ElasticParams.check_against) ------------
    Case("elastic-stiffness-of-1e-9", Sets("r4-30g", ["plant.params={stiffness=1e-9}"]), "plant.params.stiffness",
         "expected a transmission whose first mode f_1 >= 5 Hz (here k = 1e-09 N.m/rad, f_1 = 2.53877e-05 Hz (locked "
         "motors); stiffness >= 38.79 N.m/rad), got 1e-09", cli=True),
    Case("elastic-first-mode-of-a-hundredth-hz", Edit("r4-30g", [("first_mode_hz = 69.401", "first_mode_hz = 0.01")]),
         "plant.params.first_mode_hz", "expected a transmission whose first mode f_1 >= 5 Hz", cli=True),
    Case("elastic-twist-under-gravity", Sets("r4-20g-payload", ["plant.params={stiffness=50.0}"]), "plant.params.stiffness",
         "expected a transmission that holds the robot against gravity with a twist <= 1 deg (0.01745 rad): here the "
         "holding torque 1.122 N.m at the reference pose twists it 1.285 deg (k = 50 N.m/rad, f_1 = 5.67685 Hz (locked "
         "motors)); stiffness >= 64.27 N.m/rad, first_mode_hz >= 6.436 Hz, got 50.0"),
    Case("elastic-first-mode-beyond-the-substeps", Sets("r4-100g", ["plant.params.first_mode_hz=3000.0"]),
         "plant.params.first_mode_hz", "expected a transmission the plant's RK4 sub-steps resolve: its fastest eigenvalue "
         "7.094e+04 1/s times the sub-step Ts / substeps = 1.667e-05 s must stay <= 1 (here 1.18; k = 1.39636e+07 N.m/rad, "
         "f_1 = 3000 Hz (locked motors)): at plant.substeps = 6, f_1 <= about 2537 Hz; or plant.substeps >= 8, got 3000.0"),
    # -- observers ---------------------------------------------------------------------------------
    Case("zero-observer-eps", Edit("par2-20g", [("eps = 0.002", "eps = 0.0", 0)]), "controllers[0] (pd).estimator.params.eps",
         "a finite value > 0 s, got 0.0"),
    Case("negative-observer-eps", Sets("par2-20g", ["controllers.dual_mode.estimator.params.eps=-0.002"]),
         "controllers[1] (dual_mode).estimator.params.eps", "a finite value > 0 s"),
    Case("unstable-euler-observer", Sets("par2-20g", ["controllers.pd.estimator.params.method=euler",
                                                      "controllers.pd.estimator.params.eps=1e-4"]),
         "controllers[0] (pd).estimator.params", "stable forward-Euler HGO"),
    Case("cutoff-above-nyquist", Sets("r4-30g", ["controllers.pd.estimator.params.velocity_cutoff_hz=6000"]),
         f"{R4_PD}.estimator.params.velocity_cutoff_hz", "below the Nyquist frequency"),
    Case("params-for-backward-difference", Sets("par2-20g", ["controllers.pd.estimator.kind=backward_difference"]),
         "controllers[0] (pd).estimator.params", "no parameters"),
    # -- bounds ----------------------------------------------------------------------------------------
    Case("m-tot-bounds-swapped", Edit("r4-30g", [("m_tot_bounds = [\n    0.525,\n    1.0,\n]", "m_tot_bounds = [1.0, 0.525]", 0)]),
         "controllers[2] (dual_space_adaptive).gains.m_tot_bounds", "low < high, got (1.0, 0.525)", cli=True),
    Case("i-tot-bounds-swapped", Sets("delta-adept", ["controllers.dual_space_adaptive.gains.i_tot_bounds=[0.16, 0.06]"]),
         "controllers[1] (dual_space_adaptive).gains.i_tot_bounds", "low < high"),
    Case("theta0-outside-bounds", Sets("r4-30g", ["controllers.dual_space_adaptive.gains.theta0=[5.0, 0.01]"]),
         "controllers[2] (dual_space_adaptive).gains.theta0", "inside the bounds"),
    # -- geometries that cannot be assembled --------------------------------------------------------------
    Case("forearm-too-short", Sets("r4-30g", ["robot.params.arm_length=0.1", "robot.params.forearm_length=0.1"]),
         "robot.params.forearm_length", "a plate that can close on the z axis"),
    Case("two-legs", Sets("r4-30g", ["robot.params.leg_angles=[0.0, 3.14159]"]), "robot.params.leg_angles",
         "at least 3 values"),
    Case("two-legs-at-one-angle", Edit("r4-30g", [('[robot.params]\n', '[robot.params]\nleg_angles = [0.0, 0.0, 2.0, 4.0]\n')]),
         "robot.params.leg_angles", "distinct legs (legs 0 and 1 are at the same angle"),
    Case("rods-too-short", Sets("par2-20g", ["robot.params.rod_length=0.02"]), "robot.params.rod_length",
         "a geometry that can close on the axis"),
    Case("family-robot-missing-a-length", Edit("r4-30g", [('[robot]\npreset = "r4"\n\n[robot.params]\n', R4_NO_PRESET)]),
         "robot.params.forearm_length", "a robot without preset lists its whole geometry"),
    Case("preset-of-another-family", Sets("r4-30g", ["robot.family=five_bar"]), "robot.family", "the family of preset 'r4'"),
    Case("no-preset-no-family", Edit("r4-30g", [('[robot]\npreset = "r4"\n', '[robot]\nname = "r4"\n')]), "robot",
         "a preset (par2, r4, delta) or a family"),
    # -- unknown keys, at every level, with the closest name -------------------------------------------------
    Case("unknown-top-key", Edit("r4-30g", [("reproduces = ", "reproduce = ")]), "reproduce",
         "did you mean 'reproduces'?"),
    Case("unknown-trajectory-key", Edit("r4-30g", [("peak_acceleration_g = 30.0", "peak_acceleraton_g = 30.0")]),
         "trajectory.peak_acceleraton_g", "did you mean 'peak_acceleration_g'?", cli=True),
    Case("unknown-table", Edit("r4-30g", [("[trajectory]", "[trajectori]")]), "trajectori", "did you mean 'trajectory'?"),
    Case("unknown-actuator-key", Edit("r4-30g", [("torque_limit = 127.0", "torque_limt = 127.0")]),
         "plant.actuator.torque_limt", "did you mean 'torque_limit'?"),
    Case("unknown-encoder-key", Sets("r4-30g", ["plant.encoder.counts_per_revolution=4096"]),
         "plant.encoder.counts_per_revolution", "did you mean 'counts_per_rev'?"),
    Case("unknown-robot-param", Sets("r4-30g", ["robot.params.forearm_lenght=0.7"]), "robot.params.forearm_lenght",
         "did you mean 'forearm_length'?"),
    Case("unknown-gain", Edit("r4-30g", [(f"kp = {R4_PD_KP!r}", f"kpp = {R4_PD_KP!r}")]), f"{R4_PD}.gains.kpp",
         "did you mean 'kp'?"),
    Case("unknown-controller-key", Sets("r4-30g", ["controllers.pd.estimatr.kind=fk_difference"]),
         f"{R4_PD}.estimatr", "did you mean 'estimator'?"),
    Case("unknown-estimator-param", Sets("par2-20g", ["controllers.pd.estimator.params.epsilon=0.002"]),
         "controllers[0] (pd).estimator.params.epsilon", "did you mean 'eps'?"),
    Case("unknown-trajectory-param", Sets("r4-30g", ["trajectory.params.half_sid=0.1"]), "trajectory.params.half_sid",
         "did you mean 'half_side'?"),
    Case("unknown-step-param", Sets("r4-30g", ["steps.kffc_sweep.params.gird=[0.5, 1.0]"]),
         "steps[0] (kffc_sweep).params.gird", "did you mean 'grid'?"),
    Case("unknown-protocol-key", Sets("r4-30g", ["protocol.payload=0.2"]), "protocol.payload", "did you mean 'payload_kg'?"),
    Case("unknown-output-key", Sets("r4-100g", ["outputs.signal_decimation=10"]), "outputs.signal_decimation",
         "did you mean 'signals_decimation'?"),
    Case("unknown-comparison-key", Sets("r4-100g", ["comparison.colums.dual_space_ff=dual_space_ff"]),
         "comparison.colums", "did you mean 'columns'?"),
    Case("unknown-model-key", Sets("par2-20g", ["controllers.dual_mode.model.motor_inertai=0.2"]),
         "controllers[1] (dual_mode).model.motor_inertai", "did you mean 'motor_inertia'?"),
    Case("unknown-estimator-key", Sets("r4-30g", ["controllers.pd.estimator.parms.velocity_cutoff_hz=1"]),
         f"{R4_PD}.estimator.parms", "did you mean 'params'?"),
    Case("unknown-step-key", Edit("r4-30g", [('controller = "dual_space_ff_retuned"', 'controler = "dual_space_ff_retuned"')]),
         "steps[0] (kffc_sweep).controler", "did you mean 'controller'?"),
    Case("unknown-plant-key", Sets("r4-30g", ["plant.substep=4"]), "plant.substep", "did you mean 'substeps'?"),
    Case("unknown-ratio-key", Sets("par2-20g", ["comparison.ratios[0].nm=x"]), "comparison.ratios[0].nm",
         "did you mean 'num'?"),
    # -- unknown names of blocks ------------------------------------------------------------------------------
    Case("unknown-controller-kind", Sets("r4-30g", ["controllers.pd.kind=pid"]), f"{R4_PD}.kind",
         "found 'pid'"),
    Case("unknown-estimator-kind", Sets("r4-30g", ["controllers.pd.estimator.kind=kalman"]),
         f"{R4_PD}.estimator.kind", "unknown estimator 'kalman' for the delta family"),
    Case("unknown-trajectory-kind", Edit("r4-30g", [('kind = "r4_pick_and_place"', 'kind = "r4_pick_place"')]),
         "trajectory.kind", "did you mean 'r4_pick_and_place'?"),
    Case("unknown-plant-model", Sets("r4-30g", ["plant.model=flexible"]), "plant.model", "found 'flexible'"),
    Case("ratio-of-a-missing-controller", Sets("par2-20g", ["comparison.ratios[0].num=pid.rmse_deg"]),
         "comparison.ratios[0].num", "CONTROLLER.METRIC or paper.ENTRY.METRIC, found 'pid.rmse_deg'"),
    Case("unknown-robot-preset", Sets("r4-30g", ["robot.preset=r5"]), "robot.preset", "did you mean 'r4'?"),
    Case("unknown-family", Edit("r4-30g", [('[robot]\npreset = "r4"\n\n[robot.params]\n', R4_NO_PRESET.replace('"delta"', '"delat"'))]),
         "robot.family", "did you mean 'delta'?"),
    Case("controller-of-the-other-family", Sets("r4-30g", ["controllers.pd.kind=dual_mode"]), f"{R4_PD}.kind",
         "'dual_mode' is a five_bar controller, not a delta one", cli=True),
    Case("estimator-of-the-other-family", Sets("delta-adept", ["controllers.pd.estimator.kind=hgo"]),
         "controllers[2] (pd).estimator.kind", "'hgo' is a five_bar estimator, not a delta one"),
    Case("trajectory-of-the-other-family", Sets("par2-20g", ["trajectory.kind=r4_pick_and_place"]), "trajectory.kind",
         "'r4_pick_and_place' is a delta trajectory, not a five_bar one"),
    Case("step-estimator-unknown", Sets("par2-20g", ["steps.estimators.params.estimators=['hgo', 'kalman']"]),
         "steps[0] (estimators).params.estimators[1]", "unknown estimator 'kalman'"),
    # -- names: duplicates, references between blocks ----------------------------------------------------------
    Case("duplicate-controller-names", Edit("par2-20g", [('name = "dual_mode"', 'name = "pd"')]), "controllers[1] (pd).name",
         "a name no other controller of the scenario has, found 'pd'", cli=True),
    Case("duplicate-step-names", Edit("r4-20g-payload", append='\n[[steps]]\nname = "kffc_sweep"\nkind = "kffc_sweep"\n'
                                                               'controller = "dual_space_ff_tuned"\n'),
         "steps[1] (kffc_sweep).name", "a name no other step has"),
    Case("step-of-a-missing-controller", Edit("r4-20g-payload", [('controller = "dual_space_ff_tuned"', 'controller = "dual_space_ff"')]),
         "steps[0] (kffc_sweep).controller", "did you mean 'dual_space_ff_tuned'?"),
    Case("sweep-of-a-pd", Sets("r4-20g-payload", ["steps.kffc_sweep.controller=pd"]), "steps[0] (kffc_sweep).controller",
         "a dual_space_ff controller"),
    Case("reference-to-a-missing-step", Edit("r4-20g-payload", [('k_ffc = "@kffc_sweep"', 'k_ffc = "@kffc_swep"')]),
         "controllers[0] (dual_space_ff_tuned).gains.k_ffc", "did you mean 'kffc_sweep'?"),
    Case("reference-to-an-unknown-scenario", Edit("r4-30g", [('"@r4-20g-payload/kffc_sweep"', '"@r4-20g/kffc_sweep"')]),
         "controllers[0] (dual_space_ff_not_retuned).gains.k_ffc",
         "a built-in scenario, found '@r4-20g/kffc_sweep' (did you mean 'r4-20g-payload'?)"),
    Case("reference-to-a-missing-step-elsewhere", Sets("r4-30g", ["controllers.dual_space_ff_not_retuned.gains.k_ffc=@r4-20g-payload/sweep"]),
         "controllers[0] (dual_space_ff_not_retuned).gains.k_ffc", "did you mean 'kffc_sweep'?"),
    Case("reference-to-a-step-without-value", Sets("par2-20g", ["controllers.pd.gains.kp=@estimators"]),
         "controllers[0] (pd).gains.kp", "a kffc_sweep step of this scenario (none)"),
    Case("reference-for-an-unknown-gain", Sets("r4-20g-payload", ["controllers.dual_space_ff_tuned.gains.kff=@kffc_sweep"]),
         "controllers[0] (dual_space_ff_tuned).gains.kff", "did you mean"),
    Case("column-of-a-missing-controller", Sets("r4-100g", ["comparison.columns.nobody=dual_space_ff"]),
         "comparison.columns.nobody", "the name of a controller"),
    Case("change-from-unknown", Sets("r4-30g", ["comparison.change_from=r4-20g"]), "comparison.change_from",
         "a built-in scenario"),
    Case("model-for-a-pd", Sets("r4-30g", ["controllers.pd.model.arm_mass=1.0"]), f"{R4_PD}.model",
         "no table: controller kind 'pd' has no model"),
    # -- cycles ---------------------------------------------------------------------------------------------------
    Case("cycles-for-the-oscillation", Edit("r4-100g", [("peak_acceleration_g = 100.0\n", "peak_acceleration_g = 100.0\ncycles = 2\n")]),
         "trajectory.cycles", "no value: trajectory 'vertical_oscillation' has no cycles"),
    Case("no-cycles-for-a-pick-and-place", Edit("r4-30g", [("cycles = 2\n", "")]), "trajectory.cycles",
         "a number of cycles"),
    Case("zero-cycles", Sets("par2-20g", ["trajectory.cycles=0"]), "trajectory.cycles", "a value >= 1"),
    # -- trajectory parameters ---------------------------------------------------------------------------------------
    Case("move-longer-than-half-a-cycle", Sets("par2-20g", ["trajectory.params.move_time=0.3"]),
         "trajectory.params.move_time", "shorter than half the cycle_time"),
    Case("oscillation-too-short", Sets("r4-100g", ["trajectory.params.duration=0.1"]), "trajectory.params.duration",
         "at least 5 carrier periods"),
    Case("zero-dwell", Sets("delta-adept", ["trajectory.params.dwell=0"]), "trajectory.params.dwell", "a duration > 0"),
    Case("centre-a-kilometre-away", Sets("r4-100g", ["trajectory.params.centre=[0.0, 0.0, -1000.0]"]),
         "trajectory.params.centre", "coordinates in [-100, 100] m, found [0.0, 0.0, -1000.0]"),
    Case("list-for-a-number", Sets("delta-adept", ["trajectory.params.span=[0.3]"]), "trajectory.params.span",
         "a number, found [0.3]"),
    Case("par2-run-of-1000-cycles", Sets("par2-20g", ["trajectory.cycles=1000"]), "trajectory.cycles",
         "cycles x cycle_time <= 120 s"),
    # -- wrong types ---------------------------------------------------------------------------------------------------
    Case("string-for-a-number", Edit("r4-30g", [("peak_acceleration_g = 30.0", 'peak_acceleration_g = "30"')]),
         "trajectory.peak_acceleration_g", "a valid number, found '30'"),
    Case("string-for-a-gain", Sets("r4-30g", ["controllers.pd.gains.kd=fast"]), f"{R4_PD}.gains.kd",
         "a number, found 'fast'"),
    Case("bool-for-a-number", Edit("par2-20g", [("torque_limit = 500.0", "torque_limit = true")]),
         "plant.actuator.torque_limit", "a number, found True"),
    Case("table-for-a-number", Edit("r4-30g", [(f"kp = {R4_PD_KP!r}", f"kp = {{ value = {R4_PD_KP!r} }}")]),
         f"{R4_PD}.gains.kp", f"a number, found {{'value': {R4_PD_KP!r}}}"),
    Case("string-for-a-table", Sets("r4-30g", ["plant=fast"]), "plant", "a table, found 'fast'"),
    Case("centre-of-one-value", Edit("r4-30g", [("centre = [0.0, 0.0]", "centre = [0.0]")]), "trajectory.params.centre",
         "a list of 2 numbers"),
    Case("gamma-of-two-values", Sets("par2-20g", ["controllers.dual_mode.gains.gamma=[1e-4, 1e-4]"]),
         "controllers[1] (dual_mode).gains.gamma", "a list of 4 values"),
    Case("float-counts", Sets("r4-30g", ["plant.encoder.counts_per_rev=1.5"]), "plant.encoder.counts_per_rev",
         "an integer, found 1.5"),
    Case("no-controllers", Sets("r4-30g", ["controllers=[]"]), "controllers", "a list of at least 1 item"),
    Case("name-with-a-space", Edit("r4-30g", [('name = "r4-30g"', 'name = "r4 30g"')]), "name", "a name: a letter"),
    Case("figure-format", Sets("r4-30g", ["outputs.figure_formats=['jpg']"]), "outputs.figure_formats[0]",
         "'png', 'pdf' or 'svg'"),
    Case("negative-seed", Sets("r4-30g", ["protocol.seed=-1"]), "protocol.seed", "a value >= 0"),
    # -- not a scenario at all ---------------------------------------------------------------------------------------------
    Case("toml-missing-value", Edit("r4-30g", [("peak_acceleration_g = 30.0", "peak_acceleration_g = ")]), None,
         f"expected a valid TOML document, found a syntax error at line {line_of('r4-30g', 'peak_acceleration_g = 30.0')}, "
         "column 23: invalid value", error=ConfigError, cli=True),
    Case("toml-unclosed-table", Edit("r4-30g", [("[plant.encoder]", "[plant.encoder")]), None,
         f"a syntax error at line {line_of('r4-30g', '[plant.encoder]')}, column 15: expected ']' at the end of a table declaration", error=ConfigError),
    Case("toml-duplicate-key", Edit("r4-30g", [("cycles = 2\n", "cycles = 2\ncycles = 3\n")]), None,
         "cannot overwrite a value", error=ConfigError),
    Case("empty-file", Raw(""), None, "expected a scenario: name, [robot], [plant], [trajectory] and [[controllers]]",
         cli=True),
    Case("comments-only", Raw("# a scenario, one day\n"), None, "the document is empty"),
    Case("import-of-a-missing-module", Edit("r4-30g", [("[robot]\n", 'imports = ["pkmlab_no_such_plugin"]\n\n[robot]\n')]),
         "imports[0]", "ModuleNotFoundError: No module named 'pkmlab_no_such_plugin'", cli=True),
    # -- too large a run: refused by check_size unless yes=True ---------------------------------------------------------
    Case("run-too-large", Sets("r4-30g", ["trajectory.peak_acceleration_g=1e-6"]), None,
         "expected a run within the limits (4 GB of memory, 60 min), found one that would need about", stage="size",
         error=ConfigError),
    Case("run-too-large-by-cycles", Edit("r4-30g", [("cycles = 2\n", "cycles = 2000\n")]), None,
         "expected a run within the limits (4 GB of memory, 60 min)", stage="size", error=ConfigError, cli=True),
    # -- references the robot cannot follow (sampling the reference) ------------------------------------------------------------
    Case("z-above-the-base", Edit("r4-30g", [("z = -0.55", "z = 0.1")]), None,
         "leaves the workspace at t = 0.0000 s, point (-0.1000, -0.1000, 0.1000) m", stage="reference",
         error=WorkspaceError, cli=True),
    Case("square-off-the-axis", Sets("r4-30g", ["trajectory.params.centre=[0.6, 0.0]"]), None,
         "point (0.5000, -0.1000, -0.5500) m (beyond the joint limits)", stage="reference", error=WorkspaceError),
    Case("par2-stroke-too-long", Sets("par2-20g", ["trajectory.peak_acceleration_g=70"]), None,
         "par2: the trajectory leaves the workspace at t = 0.0000 s, point (", stage="reference", error=WorkspaceError),
    Case("near-a-singularity", Sets("delta-adept", ["trajectory.params.z=-1.1"]), None,
         "too close to a singularity", stage="reference", error=SingularityError),
    Case("forearms-too-short-for-any-workspace", Sets("r4-30g", ["robot.params.forearm_length=0.01"]),
         "robot.params.forearm_length", "expected a geometry whose axis the plate reaches within the joint limits: every "
         "point of the axis where it closes, (0, 0, -0.1831) m to (0, 0, -0.1471) m, needs a joint beyond joint_limits = "
         "(-1.047, 1.745) rad (arm_length = 0.3 m, forearm_length = 0.01 m), got 0.01", cli=True),
    Case("forearms-too-short-for-the-cycle", Sets("r4-30g", ["robot.params.forearm_length=0.4"]), None,
         "point (-0.1000, -0.1000, -0.5500) m (beyond the joint limits)", stage="reference", error=WorkspaceError),
    Case("joint-limits-without-a-workspace", Sets("r4-30g", ["robot.params.joint_limits=[1.74, 1.745]"]),
         "robot.params.joint_limits", "expected a geometry whose axis the plate reaches within the joint limits"),
    # -- the supervisor's limits against the reference (consistency.check_run, after sampling it) ------------
    Case("box-not-holding-the-start", Sets("delta-adept", ["trajectory.params.z=-0.55"]), "supervisor.workspace_box",
         "found the reference at the start point, at t = 0 s (held for protocol.settle_time_s = 0.3 s), point "
         "(-0.1525, 0.0000, -0.5500) m, outside it: z = -0.55 m above z_high = -0.65 m (the reference spans x in "
         "[-0.1525, 0.1525], y in [0.0000, 0.0000], z in [-0.5500, -0.5250] m: e.g. workspace_box = [[-0.203, 0.203], "
         "[-0.05, 0.05], [-0.601, -0.475]] holds it", stage="limits", cli=True),
    Case("box-left-mid-cycle", Sets("delta-adept", ["trajectory.params.centre=[0.1, 0.0]"]), "supervisor.workspace_box",
         "found the reference at t = 0.4337 s, point (0.2500, 0.0000, -0.7994) m, outside it: x = 0.250019 m above "
         "x_high = 0.25 m", stage="limits"),
    Case("radius-not-holding-the-start", Sets("delta-adept", ["supervisor.workspace_radius=0.1"]),
         "supervisor.workspace_radius", "point (-0.1525, 0.0000, -0.8000) m, 0.1525 m from the axis through (x, y) = "
         "(0, 0) m (the centre of the box's x and y ranges), beyond workspace_radius = 0.1 m", stage="limits"),
    Case("radius-about-the-box-centre", Sets("r4-30g", ["supervisor.workspace_box=[[-0.2, 0.2], [-0.1, 0.3], [-0.65, -0.45]]"]),
         "supervisor.workspace_radius", "0.223607 m from the axis through (x, y) = (0, 0.1) m", stage="limits"),
    Case("supervisor-joint-limits-tighter", Sets("delta-adept", ["supervisor.joint_limits=[-0.5, 0.5]"]),
         "supervisor.joint_limits", "found joint 0's reference q = 0.727047 rad (41.66 deg) at the start point, at "
         "t = 0 s (held for protocol.settle_time_s = 0.3 s), point (-0.1525, 0.0000, -0.8000) m, outside (-0.5, 0.5) rad",
         stage="limits"),
    Case("supervisor-joint-limits-left-mid-cycle", Sets("par2-20g", ["supervisor.joint_limits=[0.4, 1.6]"]),
         "supervisor.joint_limits", "found joint 0's reference q = 0.399711 rad (22.9 deg) at t = 0.0235 s, point "
         "(-0.1871, -0.6967) m, outside (0.4, 1.6) rad (the joint reference spans [0.3911, 1.0460] rad)", stage="limits",
         cli=True),
    Case("elastic-motor-start-outside-joint-limits", Sets("par2-20g", ["supervisor.joint_limits=[0.4042, 1.6]"]),
         "supervisor.joint_limits", "found motor 0 starting at theta_0 = 0.404106 rad (23.15 deg), the arm's 0.404208 rad "
         "plus the elastic transmission's twist holding gravity, outside (0.4042, 1.6) rad", stage="limits"),
    Case("supervisor-torque-above-the-drives", Sets("delta-adept", ["supervisor.torque_limit=200"]),
         "supervisor.torque_limit", "a limit <= the drives' plant.actuator.torque_limit = 150 N.m", cli=True),
    # -- faults ------------------------------------------------------------------------------------------------
    Case("fault-without-its-value", Edit("par2-actuator-fault", [("value = 0.5\n", "")]), "plant.faults[0].value",
         "expected a value for an actuator_gain fault (the fraction of the torque the drive delivers, 0 .. 1), got nothing",
         cli=True),
    Case("faults-of-one-kind-overlapping", Edit("par2-actuator-fault", append='\n[[plant.faults]]\nkind = "actuator_gain"\n'
                                                'start_s = 1.0\nend_s = 1.2\nvalue = 0.8\n'), "plant.faults[1]",
         "expected one actuator_gain fault at a time (two of a kind at a time on a common joint compose ambiguously: "
         "spikes would add, gains multiply, frozen readings clash, payloads overwrite), but it overlaps plant.faults[0]: "
         "actuator_gain on joint 0, active from 0.5 s on, found actuator_gain on every joint, active from 1 s to 1.2 s",
         cli=True),
    Case("fault-after-the-run", Sets("r4-encoder-fault", ["plant.faults[0].start_s=5.0"]), "plant.faults[0].start_s",
         "a start within the run, 0 .. 0.6565 s (the last control period: protocol.settle_time_s 0.3 s + the "
         "trajectory's 0.356466 s; a fault after it never acts), found 5.0", stage="limits", cli=True),
]


def test_the_corpus_is_large_and_covers_both_sources():
    assert len(CASES) >= 45
    assert len({c.id for c in CASES}) == len(CASES)
    kinds = {type(c.source) for c in CASES}
    assert {Edit, Sets, Raw} <= kinds
    assert sum(c.cli for c in CASES) >= 8


def refusal(case: Case, folder: Path) -> tuple[PkmlabError, str]:
    """The error the case's stage raises (and no earlier stage), and the stage."""
    stage = "load"
    try:
        sc, _ = case.source.load(folder)
        stage = "build"
        b = P.build(sc)
        stage = "size"
        P.check_size(b, yes=False)
        if case.stage in ("reference", "limits"):
            stage = "reference"
            b.reference()
        if case.stage == "limits":
            stage = "limits"
            check_run(b)
    except PkmlabError as e:
        assert stage == case.stage, f"refused by {stage}, not {case.stage}: {e}"
        return e, stage
    pytest.fail(f"accepted (up to {stage}): {case.id}")


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_scenario_is_refused_with_a_clear_message(case, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))  # a scenario with imports puts its folder there
    e, stage = refusal(case, tmp_path)
    msg = str(e)
    assert isinstance(e, case.error), f"{type(e).__name__}: {msg}"
    assert len(msg.splitlines()) == 1 and "Traceback" not in msg, msg
    assert case.fragment in msg, msg
    if stage == "reference":
        return  # the robot's message (pipeline.run prefixes the file): time and point, checked above
    where = case.source.where(tmp_path)
    assert msg.startswith(f"{where}: "), f"does not name the file {where}: {msg}"
    if stage == "size":
        assert "--yes" in msg, msg
        return
    assert "expected" in msg, msg
    if case.path is None:
        assert msg.startswith(f"{where}: expected "), msg
    else:
        assert msg.startswith(f"{where}: {case.path}: expected "), msg


def test_a_run_too_large_runs_with_yes():
    b = P.build(Scenario.builtin("r4-30g").override(["trajectory.peak_acceleration_g=1e-6"]))
    est = P.check_size(b, yes=True)
    assert est["memory_bytes"] > P.MEMORY_LIMIT_BYTES or est["seconds"] > P.TIME_LIMIT_S


def test_reference_errors_name_the_file_through_run():
    """pipeline.run (what the CLI calls) prefixes the reference's error with the file."""
    with pytest.raises(ConfigError) as e:
        P.run(Scenario.builtin("par2-20g").override(["trajectory.peak_acceleration_g=70"]))
    assert str(e.value).startswith("par2-20g.toml (built-in) with --set: par2: the trajectory leaves the workspace at t = ")


def test_the_same_error_from_a_file_and_from_set(tmp_path):
    """The textual edit and the override give the same message, but for the file's name."""
    path = tmp_path / "r4.toml"
    text = builtin_text("r4-30g")
    assert text.count(f"kp = {R4_PD_KP!r}") == 1
    path.write_text(text.replace(f"kp = {R4_PD_KP!r}", "kp = -1.0"), encoding="utf-8")
    with pytest.raises(ScenarioError) as by_file:
        Scenario.from_toml(path)
    with pytest.raises(ScenarioError) as by_set:
        Scenario.builtin("r4-30g").override(["controllers.pd.gains.kp=-1.0"])
    assert by_file.value.path == by_set.value.path == f"{R4_PD}.gains.kp"
    assert str(by_file.value).split(": ", 1)[1] == str(by_set.value).split(": ", 1)[1]


def test_the_item_name_is_only_shown_when_it_is_a_name():
    with pytest.raises(ScenarioError) as e:
        Scenario.builtin("r4-30g").override(["controllers.pd.name=''"])
    i = ctrl_index("r4-30g", "pd")  # no "(name)": the name it would show is the one refused
    assert str(e.value).startswith(f"r4-30g.toml (built-in) with --set: controllers[{i}].name: expected a name"), str(e.value)


def test_set_errors_name_the_scenario():
    with pytest.raises(ScenarioError, match=r"^r4-30g.toml \(built-in\) with --set: --set 'kp': expected KEY.PATH=VALUE"):
        Scenario.builtin("r4-30g").override(["kp"])
    with pytest.raises(ScenarioError, match=r"with --set: controllers.nobody.gains.kp: expected a name of the list controllers"):
        Scenario.builtin("r4-30g").override(["controllers.nobody.gains.kp=1"])


def test_a_key_with_a_line_break_stays_on_one_line():
    text = builtin_text("r4-100g").replace("[plant]\n", '[plant]\n"T\\ns" = 1\n')
    with pytest.raises(ScenarioError) as e:
        Scenario.from_text(text, "f.toml")
    assert str(e.value).startswith('f.toml: plant."T\\ns": expected one of the known keys'), str(e.value)
    assert len(str(e.value).splitlines()) == 1


def test_import_of_a_module_that_fails(tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))  # the scenario's folder is put on the path
    (tmp_path / "pkmlab_broken_plugin.py").write_text("raise RuntimeError('no licence\\nfor this controller')\n")
    path = tmp_path / "s.toml"
    path.write_text('imports = ["pkmlab_broken_plugin"]\n' + builtin_text("r4-100g"), encoding="utf-8")
    with pytest.raises(ScenarioError) as e:
        Scenario.from_toml(path)
    msg = str(e.value)
    assert msg.startswith(f"{path}: imports[0]: expected an importable Python module") and len(msg.splitlines()) == 1
    assert "RuntimeError: no licence\\nfor this controller" in msg


# -- the command line -----------------------------------------------------------------------------------

runner = CliRunner()


@pytest.mark.parametrize("case", [c for c in CASES if c.cli], ids=[c.id for c in CASES if c.cli])
def test_cli_refuses_with_one_error_line(case, tmp_path, monkeypatch):
    monkeypatch.setattr(sys, "path", list(sys.path))
    src = tmp_path / "src"
    src.mkdir()
    if isinstance(case.source, Sets):
        args = ["run", case.source.name] + [a for s in case.source.sets for a in ("--set", s)]
    else:
        config = src / "bad.toml"
        config.write_text(case.source.text(), encoding="utf-8")
        args = ["run", "--config", str(config)]
    out = tmp_path / "out"
    r = runner.invoke(app, args + ["--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip()]
    if case.stage in ("reference", "limits"):
        # the reference is sampled once the progress bar has started: its last frame stays above the
        # error (cli._run_scenarios could sample it before starting the bar)
        lines = [x for x in lines if not x.lstrip("⠋⠙⠹⠸⠼⠴⠦⠧⠇⠏ ").startswith("starting")]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit), (r.output, r.exception)
    assert case.fragment in " ".join(lines), r.output
    assert not out.exists(), "the --out folder was created"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["src"], "something was written beside --out"
