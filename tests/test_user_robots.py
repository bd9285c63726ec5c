"""Robots a user writes: a new Delta-family robot and a new five-bar, given as scenario TOML (family +
full parameter table, no preset), run through `pkmlab run --config FILE --out DIR` with every controller
of their family; and the physics identities of those two parameter sets (FK o IK, Jacobians against
finite differences, the plant's power balance).

The robots (every value chosen here, none is pkmlab's):

* ``skew4``: a Delta-family robot with 4 legs at uneven angles (0, 80, 190, 270 deg), longer forearms
  (0.9 m) and longer arms (0.35 m) than R4, its own masses (a ~1 kg moving mass, geared-servo inertias);
* ``wide5``: a five-bar, wider base (a = 0.15 m), narrower plate (b = 0.04 m), L = 0.35 m, l = 0.75 m,
  heavier arms than PAR2.

Every value of the scenarios that depends on the robot is computed for that robot: the trajectory is
placed where it reaches with its best conditioning (a scan below), the gains are placed on its own
inertia the way pkmlab places the built-ins' (``experiments.delta_family.pid_for`` / ``delta_gains``;
the PAR2 gains' 100 rad/s double pole on the controllers' nominal joint inertia), the torque limit is
twice what its cycle needs. Hardware timing (control period, current loop, delay, encoders) and the
robot-independent gains (adaptation speeds' scaling, the Dual Mode's d, alpha, Gamma, M_theta) are the
built-in scenarios'.
"""

from __future__ import annotations

import functools
import json
import math
import re
import time
import tomllib

import numpy as np
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.control.dual_mode import DEG
from pkmlab.studies.delta_family import GAMMA_SCALE, LAMBDA0, PAPER_GAMMA, nominal_cartesian_mass, pid_for
from pkmlab.plant.delta_plant import DeltaFamilyPlant, plant_acceleration, plant_kinetic_energy
from pkmlab.plant.hardware import ActuatorParams
from pkmlab.plant.par2_plant import Par2Plant
from pkmlab.robots.delta_family import DeltaFamily, DeltaFamilyParams
from pkmlab.robots.par2 import Par2, Par2Params
from pkmlab.scenarios import registry as R
from pkmlab.scenarios.tables import build
from pkmlab.trajectories import par2_pick_and_place, r4_pick_and_place

runner = CliRunner()

# ---------------------------------------------------------------------------------------------------
# The two robots, as a user writes them (the [robot] tables of the scenario files)
# ---------------------------------------------------------------------------------------------------

LEG_ANGLES_DEG = (0.0, 80.0, 190.0, 270.0)

DELTA_ROBOT_TOML = f"""
[robot]
family = "delta"
name = "skew4"

[robot.params]
# legs at {", ".join(f"{a:g}" for a in LEG_ANGLES_DEG)} deg
leg_angles = [{", ".join(repr(math.radians(a)) for a in LEG_ANGLES_DEG)}]
base_radius = 0.25
plate_radius = 0.06
arm_length = 0.35
forearm_length = 0.9
plate_mass = 0.6
plate_extra_mass = 0.15  # listed: left out, it would silently be R4's 0.295 kg (not a required key)
forearm_mass = 0.12
actuator_inertia = 0.012
arm_inertia = 0.02
arm_mass = 0.45
arm_com_ratio = 0.5
viscous_friction = 0.1
dry_friction = 0.5
dry_friction_velocity = 0.02
joint_limits = [{math.radians(-60.0)!r}, {math.radians(100.0)!r}]
"""

FIVE_BAR_ROBOT_TOML = """
[robot]
family = "five_bar"
name = "wide5"

[robot.params]
base_half_width = 0.15
plate_half_width = 0.04
arm_length = 0.35
rod_length = 0.75
plate_mass = 0.4
rod_mass = 0.25
arm_mass = 2.5
arm_com_ratio = 0.5
arm_inertia = 0.11
drive_inertia = 0.25
viscous_friction = 1.0
dry_friction = 2.0
dry_friction_velocity = 0.02
joint_limits = [-0.2617993877991494, 1.6580627893946132]  # -15 to 95 deg (a robot without preset lists them)
"""


def _params(cls, robot_toml: str):
    """The parameter dataclass of a [robot.params] table, converted as the scenario loader does."""
    return build(cls, tomllib.loads(robot_toml)["robot"]["params"], "robot.params")


DELTA_PARAMS: DeltaFamilyParams = _params(DeltaFamilyParams, DELTA_ROBOT_TOML)
FIVE_BAR_PARAMS: Par2Params = _params(Par2Params, FIVE_BAR_ROBOT_TOML)
DELTA = DeltaFamily(DELTA_PARAMS, name="skew4")
FIVE_BAR = Par2(FIVE_BAR_PARAMS, name="wide5")


# ---------------------------------------------------------------------------------------------------
# Where each robot works: its cycle placed at its best conditioning
# ---------------------------------------------------------------------------------------------------

ACC_G = 10.0
DELTA_CYCLE = dict(half_side=0.08, lift=0.02, dwell=0.01, centre=(0.04, -0.03))  # off-axis square, 160 mm side
FIVE_BAR_CYCLE = dict(lift_ratio=0.1, move_time=0.125, cycle_time=0.4)  # PAR2's timing
JOINT_MARGIN = math.radians(10.0)  # the whole cycle this far from the joint stops
DELTA_Z_GRID = np.round(np.arange(-1.20, -0.395, 0.01), 3)
FIVE_BAR_Z_GRID = np.round(np.arange(-1.10, -0.445, 0.01), 3)


@functools.cache
def _delta_path() -> np.ndarray:
    """DELTA's cycle sampled at z = 0 (the cycle's shape and timing do not depend on its height)."""
    traj = r4_pick_and_place(ACC_G, 1, z=0.0, **DELTA_CYCLE).trajectory
    return traj.sample(np.linspace(0.0, traj.duration, 600))[0]


@functools.cache
def _five_bar_path() -> np.ndarray:
    """FIVE_BAR's cycle sampled with its centre at the origin (translating the centre translates it)."""
    traj = par2_pick_and_place(ACC_G, 1, centre=(0.0, 0.0), **FIVE_BAR_CYCLE).trajectory
    return traj.sample(np.linspace(0.0, traj.duration, 160))[0]


@functools.cache
def delta_worst_conditioning(z: float) -> float:
    """Smallest inverse condition number of J_m over DELTA's cycle at height z; 0 if a sample is
    unreachable, in the other assembly mode or within JOINT_MARGIN of a joint stop."""
    X = _delta_path() + [0.0, 0.0, z]
    c = DELTA.workspace.conditioning_map(X)
    if np.any(c < 0):
        return 0.0
    lo, hi = DELTA_PARAMS.joint_limits
    Q = np.array([DELTA.inverse_kinematics(x) for x in X[::5]])
    if Q.min() < lo + JOINT_MARGIN or Q.max() > hi - JOINT_MARGIN:
        return 0.0
    return float(c.min())


@functools.cache
def five_bar_worst_conditioning(z: float) -> float:
    """The same for FIVE_BAR's cycle centred at (0, z): inverse condition number of J."""
    lo, hi = FIVE_BAR_PARAMS.joint_limits
    worst = 1.0
    for x in _five_bar_path() + [0.0, z]:
        if not FIVE_BAR.workspace.contains(x):
            return 0.0
        q = FIVE_BAR.inverse_kinematics(x)
        if q.min() < lo + JOINT_MARGIN or q.max() > hi - JOINT_MARGIN:
            return 0.0
        worst = min(worst, FIVE_BAR.conditioning(q))
    return worst


@functools.cache
def delta_z() -> float:
    """The height of DELTA's cycle: the best worst-case conditioning over the scan of DELTA_Z_GRID."""
    return float(DELTA_Z_GRID[int(np.argmax([delta_worst_conditioning(float(z)) for z in DELTA_Z_GRID]))])


@functools.cache
def five_bar_z() -> float:
    return float(FIVE_BAR_Z_GRID[int(np.argmax([five_bar_worst_conditioning(float(z)) for z in FIVE_BAR_Z_GRID]))])


def delta_cycle():
    return r4_pick_and_place(ACC_G, 1, z=delta_z(), **DELTA_CYCLE)


def five_bar_cycle():
    return par2_pick_and_place(ACC_G, 1, centre=(0.0, five_bar_z()), **FIVE_BAR_CYCLE)


def _dense(cycle, n=1500):
    traj = cycle.trajectory
    return traj.sample(np.linspace(0.0, traj.duration, n))


@functools.cache
def delta_torque_needed() -> float:
    """Peak |motor torque| of the plant model's inverse dynamics (eq. 5 + gravity + friction) on the cycle."""
    return max(float(np.max(np.abs(DELTA.inverse_dynamics_lumped(x, xd, xdd)))) for x, xd, xdd in zip(*_dense(delta_cycle())))


@functools.cache
def five_bar_torque_needed() -> float:
    peak = 0.0
    for x, xd, xdd in zip(*_dense(five_bar_cycle())):
        q = FIVE_BAR.inverse_kinematics(x)
        J = FIVE_BAR.jacobian(q)
        qd = np.linalg.solve(J, xd)
        qdd = np.linalg.solve(J, xdd - FIVE_BAR.jacobian_derivative(q, qd) @ qd)
        peak = max(peak, float(np.max(np.abs(FIVE_BAR.inverse_dynamics(q, qd, qdd)))))
    return peak


def delta_torque_limit() -> float:
    """Twice what the cycle needs, rounded up to 5 N.m: room for the feedback, not a 127 N.m R4 motor."""
    return float(math.ceil(2.0 * delta_torque_needed() / 5.0) * 5.0)


def five_bar_torque_limit() -> float:
    return float(math.ceil(2.0 * five_bar_torque_needed() / 10.0) * 10.0)


# ---------------------------------------------------------------------------------------------------
# The scenario files
# ---------------------------------------------------------------------------------------------------

W_CART = 300.0  # [rad/s] the Cartesian feedback's double pole (as pkmlab's R4 and Delta)
W_JOINT = 100.0  # [rad/s] the five-bar's joint feedback (as pkmlab's PAR2)


@functools.cache
def delta_gains() -> dict:
    """skew4's gains, placed as ``experiments.delta_family.delta_gains`` places the Delta's: a PID with a
    double pole at -300 rad/s (integral zero at 30 rad/s) on the Cartesian inertia at the cycle's
    centre, K_ffc = M_tot, K_ffj = I_tot, adaptation bounds 0.7-1.6 M_tot and 0.6-1.5 I_tot, gamma
    scaled from R4's with the stiffness and J_m^T J_m; the joint PD with the same Cartesian stiffness
    and damping (K_p, K_d divided by the mean eigenvalue of J_m^T J_m there)."""
    x0 = np.array([*DELTA_CYCLE["centre"], delta_z() + 0.5 * DELTA_CYCLE["lift"]])
    pid = pid_for(nominal_cartesian_mass(DELTA, x0), W_CART)
    Jm = DELTA.inverse_jacobian(x0)
    lam = float(np.mean(np.linalg.eigvalsh(Jm.T @ Jm)))
    M, I = DELTA_PARAMS.moving_mass, DELTA_PARAMS.joint_inertia
    gamma = [PAPER_GAMMA[0] * GAMMA_SCALE * pid["kp"] / 81000.0,
             PAPER_GAMMA[1] * GAMMA_SCALE * pid["kp"] / 81000.0 * (22.0 / lam) ** 2]
    return {
        "ff": dict(pid, k_ffc=M, k_ffj=I),
        "adaptive": dict(pid, lambda0=LAMBDA0, gamma=gamma, m_tot_bounds=[0.7 * M, 1.6 * M],
                         i_tot_bounds=[0.6 * I, 1.5 * I], delta=1e-4),
        "pd": dict(kp=pid["kp"] / lam, kd=pid["kd"] / lam),
    }


def five_bar_model() -> dict:
    """What the Dual Mode controller believes about wide5, its 'datasheet' values: the drive's rotor
    inertia, the bare arm's CAD inertia (no hub clamp: 0.10 against the plant's 0.11 kg m^2) and mass,
    the weighed rods, a friction guess (0.8 against 1.0 N m s/rad); not the plant's values."""
    return dict(motor_inertia=0.25, arm_inertia=0.10, viscous_friction=0.8, arm_mass=2.4, forearm_mass=0.25,
                arm_length=0.35, gravity=9.81)


def five_bar_gains() -> dict:
    """PD and Dual Mode sharing one linear feedback, a double pole at -100 rad/s on the controllers'
    nominal joint inertia I_m + I_a = 0.35 kg m^2 (as pkmlab's PAR2 gains: lambda = w / 2, K = 2 I w,
    K_p = I w^2, K_d = 2 I w); the variable-structure and adaptation gains are PAR2's."""
    m = five_bar_model()
    inom = m["motor_inertia"] + m["arm_inertia"]
    return {
        "pd": dict(kp=inom * W_JOINT**2, kd=2.0 * inom * W_JOINT),
        "dual_mode": dict(lam=W_JOINT / 2.0, K=2.0 * inom * W_JOINT, d=2.5, alpha=0.05 / DEG,
                          gamma=[1e-4, 1e-4, 1e-2, 1.0], m_theta=0.25),
    }


def _table(d: dict) -> str:
    def v(x):
        if isinstance(x, (list, tuple)):
            return "[" + ", ".join(v(e) for e in x) + "]"
        return json.dumps(x) if isinstance(x, str) else repr(x)

    return "\n".join(f"{k} = {v(x)}" for k, x in d.items())


def _controller(name: str, kind: str, gains: dict, estimator: str, model: dict | None = None) -> str:
    est = {"fk_difference": "velocity_cutoff_hz = 0.0",
           "hgo": 'eps = 0.002\nalpha1 = 1.0\nalpha2 = 1.0\nmethod = "foh"'}[estimator]
    model_table = f"\n[controllers.model]\n{_table(model)}\n" if model else ""
    return (f'[[controllers]]\nname = "{name}"\nkind = "{kind}"\n\n[controllers.gains]\n{_table(gains)}\n'
            f'{model_table}\n[controllers.estimator]\nkind = "{estimator}"\n\n[controllers.estimator.params]\n{est}\n')


DELTA_CONTROLLERS = {"ff": "dual_space_ff", "adaptive": "dual_space_adaptive", "joint_pd": "pd"}
FIVE_BAR_CONTROLLERS = {"pd": "pd", "dual_mode": "dual_mode"}


@functools.cache
def delta_scenario_toml() -> str:
    g = delta_gains()
    ctrls = "\n".join(_controller(name, kind, g[{"ff": "ff", "adaptive": "adaptive", "joint_pd": "pd"}[name]],
                                  "fk_difference") for name, kind in DELTA_CONTROLLERS.items())
    return f"""name = "skew4-pick"
description = "a user's 4-legged Delta-family robot (legs at 0/80/190/270 deg), 1 pick-and-place cycle at 10 G"
{DELTA_ROBOT_TOML}
[plant]
Ts = 0.0001
substeps = 4

[plant.actuator]
torque_limit = {delta_torque_limit()!r}
current_loop_time_constant = 0.0002
delay_samples = 1

[plant.encoder]
counts_per_rev = 1048576
noise_counts = 0.0

[trajectory]
kind = "r4_pick_and_place"
peak_acceleration_g = {ACC_G!r}
cycles = 1

[trajectory.params]
{_table(dict(DELTA_CYCLE, z=delta_z()))}

[protocol]
payload_kg = 0.0
settle_time_s = 0.2
seed = 0

{ctrls}"""


@functools.cache
def five_bar_scenario_toml() -> str:
    g = five_bar_gains()
    ctrls = "\n".join([_controller("pd", "pd", g["pd"], "hgo"),
                       _controller("dual_mode", "dual_mode", g["dual_mode"], "hgo", five_bar_model())])
    return f"""name = "wide5-pick"
description = "a user's five-bar (a = 0.15, b = 0.04, L = 0.35, l = 0.75 m), 1 pick-and-place cycle at 10 G"
{FIVE_BAR_ROBOT_TOML}
[plant]
Ts = 0.0005
substeps = 4

[plant.actuator]
torque_limit = {five_bar_torque_limit()!r}
current_loop_time_constant = 0.0002
delay_samples = 1

[plant.encoder]
counts_per_rev = 131072
noise_counts = 0.0

[trajectory]
kind = "par2_pick_and_place"
peak_acceleration_g = {ACC_G!r}
cycles = 1

[trajectory.params]
{_table(dict(FIVE_BAR_CYCLE, centre=[0.0, five_bar_z()]))}

{ctrls}"""


# ---------------------------------------------------------------------------------------------------
# The runs, through the command line
# ---------------------------------------------------------------------------------------------------


def _run_cli(folder, text: str) -> dict:
    cfg = folder / "scenario.toml"
    cfg.write_text(text)
    out = folder / "run"
    t0 = time.perf_counter()
    r = runner.invoke(app, ["run", "--config", str(cfg), "--out", str(out)])
    seconds = time.perf_counter() - t0
    assert r.exit_code == 0, r.output + (repr(r.exception) if r.exception else "")
    return {"out": out, "metrics": json.loads((out / "metrics.json").read_text()), "seconds": seconds,
            "output": r.output}


@pytest.fixture(scope="module")
def delta_run(tmp_path_factory):
    return _run_cli(tmp_path_factory.mktemp("skew4"), delta_scenario_toml())


@pytest.fixture(scope="module")
def five_bar_run(tmp_path_factory):
    return _run_cli(tmp_path_factory.mktemp("wide5"), five_bar_scenario_toml())


def _family_controllers(family: str) -> set[str]:
    """The family's built-in tracking controllers (the drive excitation holds a point: not one of them)."""
    return {k for (f, k), rec in R.CONTROLLERS.items() if f == family and R.is_builtin(rec) and k != "drive_excitation"}


def _all_finished(m: dict, names) -> None:
    assert m["result"] == "ok" and m["unfinished"] == {}
    assert set(m["controllers"]) == set(names)
    for name, c in m["controllers"].items():
        assert c["finished"] is True and c["result"] == "ok", name
        assert c["saturated"] is False, name
        assert c["n_steps_run"] == c["n_steps_planned"], name


# -- placement ---------------------------------------------------------------------------------------


def test_delta_cycle_sits_where_skew4_is_best_conditioned():
    """The height comes from skew4's own geometry: an interior maximum of the worst conditioning of the
    cycle (not R4's z = -0.55 m nor the Delta's -0.80 m), and the whole cycle is well inside."""
    z = delta_z()
    c = delta_worst_conditioning(z)
    assert DELTA_Z_GRID[0] < z < DELTA_Z_GRID[-1]
    assert c >= 0.4
    assert 0.0 < delta_worst_conditioning(round(z - 0.05, 3)) < c and 0.0 < delta_worst_conditioning(round(z + 0.05, 3)) < c
    X = _delta_path() + [0.0, 0.0, z]
    assert np.all(DELTA.workspace.conditioning_map(X) >= 0.4)
    assert abs(np.mean(X[:, 0]) - DELTA_CYCLE["centre"][0]) < 0.02  # off the axis, where it was put
    assert abs(np.mean(X[:, 1]) - DELTA_CYCLE["centre"][1]) < 0.02


def test_five_bar_cycle_sits_where_wide5_is_best_conditioned():
    """wide5's J is best conditioned with the arms near horizontal: the cycle goes as high as the joint
    margin lets it (higher, the arms would come within 10 deg of their up stop, -15 deg), and lower it
    is worse conditioned."""
    z = five_bar_z()
    c = five_bar_worst_conditioning(z)
    assert FIVE_BAR_Z_GRID[0] < z < FIVE_BAR_Z_GRID[-1]
    assert c >= 0.6
    assert five_bar_worst_conditioning(round(z + 0.05, 3)) == 0.0  # beyond the joint margin
    assert five_bar_worst_conditioning(round(z - 0.05, 3)) < c
    lo, hi = FIVE_BAR_PARAMS.joint_limits
    Q = np.array([FIVE_BAR.inverse_kinematics(x) for x in _five_bar_path() + [0.0, z]])
    assert Q.min() >= lo + JOINT_MARGIN and Q.max() <= hi - JOINT_MARGIN


# -- the Delta-family robot ----------------------------------------------------------------------------


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_user_delta_runs_every_delta_controller(delta_run):
    m = delta_run["metrics"]
    assert set(DELTA_CONTROLLERS.values()) == _family_controllers("delta")
    _all_finished(m, DELTA_CONTROLLERS)
    assert m["robot"] == "skew4" and m["family"] == "delta"
    ref = m["reference"]
    assert ref["z_range_m"][0] == pytest.approx(delta_z(), abs=1e-9)
    assert ref["peak_acceleration_g_on_samples"] == pytest.approx(ACC_G, rel=1e-3)
    assert m["truth"]["m_tot_kg"] == pytest.approx(DELTA_PARAMS.moving_mass)
    for f in ("tracking", "errors", "torques", "adaptation"):
        assert (delta_run["out"] / m["figures"][f]).stat().st_size > 10_000
    for name in DELTA_CONTROLLERS:
        assert (delta_run["out"] / f"signals-{name}.parquet").is_file()


def test_user_delta_tracks(delta_run):
    """RMSE far below the cycle's size; the model-based controllers well ahead of the joint PD (the PD has
    no gravity or inertia model), the adaptive ahead of the untuned feedforward; torques inside the limit;
    the adaptive's mass estimate near the plant's effective mass."""
    m = delta_run["metrics"]
    c = {name: m["controllers"][name] for name in DELTA_CONTROLLERS}
    size_mm = 2.0 * math.sqrt(2.0) * DELTA_CYCLE["half_side"] * 1000.0  # the square's diagonal
    for name, v in c.items():
        assert v["rmse_mm"] < 0.01 * size_mm, name
        assert v["torque_peak_nm"] < 0.7 * delta_torque_limit(), name
        assert 0.9 * ACC_G < v["peak_acceleration_g"] < 1.25 * ACC_G, name
    for name in ("ff", "adaptive"):
        assert c[name]["rmse_mm"] < 0.2 < c["joint_pd"]["rmse_mm"]
        assert c[name]["rmse_mm"] < c["joint_pd"]["rmse_mm"] / 5.0, name
    assert c["adaptive"]["rmse_mm"] < c["ff"]["rmse_mm"]
    m_eff = m["truth"]["m_tot_effective_kg"]
    assert c["adaptive"]["m_tot_hat_kg"] == pytest.approx(m_eff, rel=0.15)
    assert 0.7 * DELTA_PARAMS.moving_mass < m_eff < DELTA_PARAMS.moving_mass  # thin rods carry less than H2
    assert 0.6 * DELTA_PARAMS.joint_inertia <= c["adaptive"]["i_tot_hat_kgm2"] <= 1.5 * DELTA_PARAMS.joint_inertia


def test_user_delta_report_speaks_of_that_robot(delta_run):
    report = (delta_run["out"] / "report.md").read_text()
    assert "skew4" in report and "A nominal Delta" not in report
    assert "| Performance | ff | adaptive | joint_pd |" in report
    assert f"(limit {delta_torque_limit():g})" in report


# -- the five-bar --------------------------------------------------------------------------------------


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_user_five_bar_runs_every_five_bar_controller(five_bar_run):
    m = five_bar_run["metrics"]
    assert set(FIVE_BAR_CONTROLLERS.values()) == _family_controllers("five_bar")
    _all_finished(m, FIVE_BAR_CONTROLLERS)
    assert m["robot"] == "wide5" and m["family"] == "five_bar"
    ref = m["reference"]
    assert np.mean(ref["z_range_m"]) == pytest.approx(five_bar_z() + 0.5 * ref["lift_m"], abs=1e-6)
    assert ref["peak_acceleration_g_on_samples"] == pytest.approx(ACC_G, rel=1e-3)
    for f in ("tracking", "errors", "torques", "adaptation"):
        assert (five_bar_run["out"] / m["figures"][f]).stat().st_size > 10_000
    assert "wide5" in (five_bar_run["out"] / "report.md").read_text()


def test_user_five_bar_tracks(five_bar_run):
    """Joint RMSE far below the joints' swing, the plate's Cartesian RMSE far below the stroke; the Dual
    Mode ahead of the PD (the paper's Table III result) in RMSE, error peaks and stop-point errors."""
    m = five_bar_run["metrics"]
    pd, dm = m["controllers"]["pd"], m["controllers"]["dual_mode"]
    swing = m["reference"]["joint_swing_deg"][1] - m["reference"]["joint_swing_deg"][0]
    assert swing > 10.0
    stroke_mm = m["reference"]["stroke_m"] * 1000.0
    cart = {}
    for name, v in (("pd", pd), ("dual_mode", dm)):
        assert v["rmse_deg"] < 0.05 * swing, name
        assert v["torque_peak_nm"] < 0.7 * five_bar_torque_limit(), name
        assert 0.9 * ACC_G < v["peak_acceleration_g"] < 1.25 * ACC_G, name
        sig = pq.read_table(five_bar_run["out"] / f"signals-{name}.parquet").to_pydict()
        e = np.column_stack([np.subtract(sig[f"x_ref_{i}"], sig[f"x_true_{i}"]) for i in (1, 2)])
        cart[name] = float(np.sqrt(np.mean(np.sum(e**2, axis=1)))) * 1000.0  # true plate position, mm
        assert cart[name] < 0.05 * stroke_mm, name
    assert cart["dual_mode"] < 0.015 * stroke_mm
    assert dm["rmse_deg"] < 0.6 * pd["rmse_deg"]
    assert max(map(abs, dm["error_peaks_deg"])) < 0.6 * max(map(abs, pd["error_peaks_deg"]))
    assert np.ptp(dm["stop_point_errors_deg"]) < np.ptp(pd["stop_point_errors_deg"])


# -- a robot without preset must list its geometry ------------------------------------------------------


def test_family_robot_without_preset_must_list_its_geometry(tmp_path):
    text = re.sub(r"(?m)^forearm_length = .*\n", "", delta_scenario_toml())
    assert "forearm_length" not in text.split("[plant]")[0]
    cfg = tmp_path / "no-forearm.toml"
    cfg.write_text(text)
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "--config", str(cfg), "--out", str(out)])
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert "robot.params.forearm_length" in r.output and "Traceback" not in r.output
    assert not out.exists()


# ---------------------------------------------------------------------------------------------------
# Physics identities of the two parameter sets
# ---------------------------------------------------------------------------------------------------


def _rel(a, b) -> float:
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / max(np.linalg.norm(b), 1e-12))


@functools.cache
def delta_points() -> np.ndarray:
    """Random points of skew4's workspace and points of its cycle."""
    return np.vstack([DELTA.workspace.sample(150, np.random.default_rng(11)), _delta_path()[::20] + [0, 0, delta_z()]])


@functools.cache
def five_bar_points() -> np.ndarray:
    return np.vstack([FIVE_BAR.workspace.sample(150, np.random.default_rng(12)), _five_bar_path()[::4] + [0, five_bar_z()]])


def test_delta_fk_of_ik_is_the_identity():
    for x in delta_points():
        q = DELTA.inverse_kinematics(x)
        assert np.linalg.norm(DELTA.forward_kinematics(q) - x) < 1e-9
        assert np.linalg.norm(DELTA.inverse_kinematics(DELTA.forward_kinematics(q)) - q) < 1e-9


def test_delta_inverse_jacobian_and_its_derivative_match_finite_differences():
    """q' = J_m x': the columns of J_m are dq/dx; J_m' = dJ_m/dt along x'."""
    rng = np.random.default_rng(13)
    h = 1e-6
    for x in delta_points()[::3]:
        Jm = DELTA.inverse_jacobian(x)
        fd = np.column_stack([(DELTA.inverse_kinematics(x + h * e) - DELTA.inverse_kinematics(x - h * e)) / (2 * h)
                              for e in np.eye(3)])
        assert _rel(Jm, fd) < 1e-6
        xd = rng.normal(0.0, 2.0, 3)
        assert DELTA.joint_velocity(x, xd) == pytest.approx(Jm @ xd, rel=1e-12)
        Jmd = DELTA.inverse_jacobian_derivative(x, xd)
        fd = (DELTA.inverse_jacobian(x + h * xd) - DELTA.inverse_jacobian(x - h * xd)) / (2 * h)
        assert _rel(Jmd, fd) < 1e-6


def _delta_potential(robot: DeltaFamily, x) -> float:
    """V = M_tot g z + sum_i (c_a M_arm + M_forearm / 2) g z_elbow,i (the plant's gravity terms)."""
    p = robot.params
    q = robot.inverse_kinematics(x)
    h = np.zeros(p.n_legs) if p.leg_heights is None else np.asarray(p.leg_heights)
    k = p.arm_com_ratio * p.arm_mass + 0.5 * p.forearm_mass
    return p.gravity * (p.moving_mass * x[2] + k * float(np.sum(h - p.arm_length * np.sin(q))))


def test_delta_plant_power_balance_with_gravity_and_friction():
    """At any state and torque, the plant's d(T + V)/dt = Gamma^T q' - tau_f(q')^T q' (T: thin-rod
    kinetic energy, derivative along the plant's own x''; V: plate, arm and rod gravity)."""
    rng = np.random.default_rng(14)
    h = 1e-6
    for x in delta_points()[::4]:
        xd = rng.normal(0.0, 1.5, 3)
        tau = rng.normal(0.0, 15.0, DELTA.n_joints)
        xdd = plant_acceleration(DELTA, x, xd, tau)
        dT = (plant_kinetic_energy(DELTA, x + h * xd, xd + h * xdd)
              - plant_kinetic_energy(DELTA, x - h * xd, xd - h * xdd)) / (2 * h)
        dV = (_delta_potential(DELTA, x + h * xd) - _delta_potential(DELTA, x - h * xd)) / (2 * h)
        qd = DELTA.joint_velocity(x, xd)
        motor, loss = float(tau @ qd), float(DELTA.friction_torque(qd) @ qd)
        assert loss > 0.0
        assert abs(dT + dV - (motor - loss)) < 1e-6 * (abs(motor) + loss + abs(dV))


@pytest.mark.parametrize("lag", [0.0, 0.2e-3])
def test_delta_plant_work_is_the_change_of_energy(lag):
    """Frictionless plant with gravity, 0.5 s of random torques about the holding torques: the motor
    work the plant integrates equals Delta T + Delta V."""
    robot = DELTA.with_params(viscous_friction=0.0, dry_friction=0.0)
    x0 = np.array([*DELTA_CYCLE["centre"], delta_z()])
    plant = DeltaFamilyPlant(robot, actuator=ActuatorParams(torque_limit=1e4, current_loop_time_constant=lag))
    plant.reset_cartesian(x0)
    hold = plant.true_state().tau.copy()
    H = robot.jacobian_pinv_transpose(x0)
    rng = np.random.default_rng(15)
    V0 = _delta_potential(robot, x0)
    T_max = dV_max = 0.0
    u = hold
    for k in range(int(0.5 / plant.Ts)):
        if k % 100 == 0:
            s = plant.true_state()
            T_max = max(T_max, plant_kinetic_energy(robot, s.x, s.xd))
            dV_max = max(dV_max, abs(_delta_potential(robot, s.x) - V0))
            u = hold + H @ (rng.normal(0.0, 40.0, 3) - 3000.0 * (s.x - x0) - 30.0 * s.xd)
        assert plant.step(u) == 0
    s = plant.true_state()
    E = plant_kinetic_energy(robot, s.x, s.xd) + _delta_potential(robot, s.x) - V0
    assert T_max > 0.01 and dV_max > 1e-3  # the run moved the robot, up and down too
    assert robot.workspace.contains(s.x)
    assert abs(s.work - E) < 1e-6 * max(T_max, dV_max)


def test_five_bar_fk_of_ik_is_the_identity():
    for x in five_bar_points():
        q = FIVE_BAR.inverse_kinematics(x)
        assert np.linalg.norm(FIVE_BAR.forward_kinematics(q) - x) < 1e-9
        assert np.linalg.norm(FIVE_BAR.inverse_kinematics(FIVE_BAR.forward_kinematics(q)) - q) < 1e-9


def test_five_bar_jacobian_and_its_derivative_match_finite_differences():
    """x' = J q': the columns of J are dFK/dq; J' = dJ/dt along q'."""
    rng = np.random.default_rng(16)
    h = 1e-6
    for x in five_bar_points()[::2]:
        q = FIVE_BAR.inverse_kinematics(x)
        J = FIVE_BAR.jacobian(q)
        fd = np.column_stack([(FIVE_BAR.forward_kinematics(q + h * e) - FIVE_BAR.forward_kinematics(q - h * e)) / (2 * h)
                              for e in np.eye(2)])
        assert _rel(J, fd) < 1e-6
        qd = rng.normal(0.0, 5.0, 2)
        fd = (FIVE_BAR.jacobian(q + h * qd) - FIVE_BAR.jacobian(q - h * qd)) / (2 * h)
        assert _rel(FIVE_BAR.jacobian_derivative(q, qd), fd) < 1e-6


def _five_bar_potential(robot: Par2, q) -> float:
    """V = g (sum_i (c_a M_a + M_f / 2) z_elbow,i + M_p z_plate) (arms, elbow half-rods, plate + half-rods)."""
    p = robot.params
    z_elbow = -p.arm_length * np.sin(q)
    k = p.arm_com_ratio * p.arm_mass + 0.5 * p.rod_mass
    return p.gravity * (k * float(np.sum(z_elbow)) + p.carried_mass * robot.forward_kinematics(q)[1])


def test_five_bar_plant_power_balance_with_gravity_and_friction():
    """d(T + V)/dt = tau^T q' - f(q')^T q' at any state, along the model's own q''."""
    rng = np.random.default_rng(17)
    p = FIVE_BAR_PARAMS
    h = 1e-6
    for x in five_bar_points()[::4]:
        q = FIVE_BAR.inverse_kinematics(x)
        qd = rng.normal(0.0, 3.0, 2)
        tau = rng.normal(0.0, 100.0, 2)
        qdd = FIVE_BAR.forward_dynamics(q, qd, tau)
        dT = (FIVE_BAR.kinetic_energy(q + h * qd, qd + h * qdd) - FIVE_BAR.kinetic_energy(q - h * qd, qd - h * qdd)) / (2 * h)
        dV = (_five_bar_potential(FIVE_BAR, q + h * qd) - _five_bar_potential(FIVE_BAR, q - h * qd)) / (2 * h)
        motor = float(tau @ qd)
        loss = float((p.viscous_friction * qd + p.dry_friction * np.tanh(qd / p.dry_friction_velocity)) @ qd)
        assert loss > 0.0
        assert abs(dT + dV - (motor - loss)) < 1e-6 * (abs(motor) + loss + abs(dV))


@pytest.mark.parametrize("lag", [0.0, 0.2e-3])
def test_five_bar_plant_work_is_the_change_of_energy(lag):
    """Frictionless plant with gravity, 1 s of random torques about the holding torques: motor work =
    Delta T + Delta V."""
    robot = Par2(FIVE_BAR_PARAMS.replace(viscous_friction=0.0, dry_friction=0.0), name="wide5")
    plant = Par2Plant(robot, actuator=ActuatorParams(torque_limit=1e4, current_loop_time_constant=lag), substeps=4)
    q0 = robot.inverse_kinematics(np.array([0.0, five_bar_z()]))
    plant.reset(q0)
    hold = plant.true_state().tau.copy()
    V0 = _five_bar_potential(robot, q0)
    rng = np.random.default_rng(18)
    T_max = dV_max = 0.0
    u = hold
    for k in range(int(1.0 / plant.Ts)):
        if k % 20 == 0:
            s = plant.true_state()
            T_max = max(T_max, robot.kinetic_energy(s.q, s.qd))
            dV_max = max(dV_max, abs(_five_bar_potential(robot, s.q) - V0))
            u = hold + rng.normal(0.0, 20.0, 2) - 300.0 * (s.q - q0)
        assert plant.step(u) == 0
    s = plant.true_state()
    E = robot.kinetic_energy(s.q, s.qd) + _five_bar_potential(robot, s.q) - V0
    assert T_max > 0.1 and dV_max > 0.01
    assert abs(s.work - E) < 1e-6 * max(T_max, dV_max)
