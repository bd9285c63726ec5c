"""Issue 20: pkmlab's robots in MuJoCo. The export loads in plain MuJoCo, `pkmlab validate` agrees with
MuJoCo's exact constrained solve to 1e-9 on every built-in robot and on a user's robot written here, a
planted +10 % plate mass is caught, the MuJoCo plant follows pkmlab's elastic plant, and bad input is one
line."""

import json
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.interop.mjcf import ExportError, mjcf
from pkmlab.interop.urdf import urdf
from pkmlab.interop.validate import ACCEL_TOL, DRIFT_TOL, validate
from pkmlab.plant.elastic import ElasticDeltaPlant, ElasticParams
from pkmlab.plant.faults import FaultyPlant
from pkmlab.plant.passive_friction import PassiveFrictionParams
from pkmlab.plant.mujoco_plant import MujocoPlant
from pkmlab.robots.delta_family import Delta, R4
from pkmlab.robots.par2 import Par2

runner = CliRunner()

USER_ROBOT = """\
[robot]
family = "delta"

[robot.params]
leg_angles = [0.0, 1.2566370614359172, 2.5132741228718345, 3.7699111843077517, 5.026548245743669]
leg_heights = [0.0, 0.01, -0.01, 0.02, 0.0]
base_radius = 0.25
plate_radius = 0.06
arm_length = 0.28
forearm_length = 0.65
plate_mass = 0.4
plate_extra_mass = 0.05
forearm_mass = 0.08
actuator_inertia = 0.002
arm_inertia = 0.006
arm_mass = 0.2
arm_com_ratio = 0.45
viscous_friction = 0.05
dry_friction = 0.3
joint_limits = [-1.0, 1.7]
"""


def _assert_report(rep):
    by = {c.name.split(" (")[0] + (" rotors" if "rotors" in c.name else ""): c for c in rep.checks}
    for name, c in by.items():
        if name.startswith(("accelerations", "inverse dynamics")):
            assert c.worst <= ACCEL_TOL, c.line()
    drift = next(c for c in rep.checks if c.name.startswith("loop closure"))
    assert drift.worst <= DRIFT_TOL
    planted = next(c for c in rep.checks if c.name.startswith("planted"))
    assert planted.median > 1e3 * ACCEL_TOL and planted.passed  # the +10 % plate mass is caught
    assert rep.passed


def test_validate_agrees_with_mujoco_exact_solve():
    _assert_report(validate(R4(), n_states=200))


def test_validate_a_user_robot_file(tmp_path):
    """`pkmlab validate FILE` on a user's robot (five legs on an uneven base): every check passes."""
    f = tmp_path / "user5.toml"
    f.write_text(USER_ROBOT)
    r = runner.invoke(app, ["validate", str(f), "--json", str(tmp_path / "v.json")])
    assert r.exit_code == 0, r.output
    rep = json.loads((tmp_path / "v.json").read_text())
    assert rep["passed"] and rep["n_states"] == 200 and rep["robot"] == "user5"
    acc = [c for c in rep["checks"] if c["name"].startswith("accelerations")]
    assert len(acc) == 4 and all(c["worst"] <= ACCEL_TOL for c in acc)
    assert "all checks passed" in r.output


@pytest.mark.slow
@pytest.mark.parametrize("robot", [Delta(), Par2()], ids=["delta", "par2"])
def test_validate_agrees_on_the_other_builtins(robot):
    _assert_report(validate(robot, n_states=200))


def test_a_wrong_mass_fails_the_validation(monkeypatch):
    """The planted error is not only a line of the report: a MuJoCo model 10 % heavier fails the checks."""
    from pkmlab.interop import validate as V

    heavy = R4().with_params(plate_mass=R4().params.plate_mass * 1.1)
    errs, _ = V.accelerations(heavy, "rods", 20, 0)  # heavy on both sides: agree
    assert max(errs) <= ACCEL_TOL
    real = V.Engine  # pkmlab's nominal robot against the heavy MuJoCo model

    monkeypatch.setattr(V, "Engine", lambda robot, *a, **k: real(heavy, *a, **k))
    errs, _ = V.accelerations(R4(), "rods", 20, 0)
    assert np.median(errs) > 1e-3


def test_export_loads_in_plain_mujoco_with_pkmlab_joint_names(tmp_path):
    f = tmp_path / "r4.xml"
    r = runner.invoke(app, ["export", "mjcf", "r4", "--fidelity", "elastic", "--payload-kg", "0.2", "--out", str(f)])
    assert r.exit_code == 0, r.output
    m = mujoco.MjModel.from_xml_path(str(f))  # no pkmlab: the file alone
    names = {m.joint(i).name for i in range(m.njnt)}
    assert {f"motor_{i}" for i in range(4)} | {f"twist_{i}" for i in range(4)} <= names
    assert m.neq == 4 and m.nu == 4 and np.allclose(m.actuator_ctrlrange, [[-127.0, 127.0]] * 4)
    k = m.jnt_stiffness[m.joint("twist_0").id]
    assert k > 0 and np.all(m.dof_armature[m.joint("motor_0").dofadr] > 0)
    # the payload is on the plate: its mass is the plate's, the extra hardware's and the payload
    p = R4().params
    assert math.isclose(m.body("plate").mass[0], p.plate_mass + p.plate_extra_mass + 0.2, rel_tol=1e-12)
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    assert np.max(np.abs(d.efc_pos[:d.ne])) < 1e-12  # drawn with the loops closed


def test_urdf_tree_and_loop_closures_name_each_other(tmp_path):
    f = tmp_path / "d.urdf"
    r = runner.invoke(app, ["export", "urdf", "delta", "--out", str(f)])
    assert r.exit_code == 0, r.output
    tree = ET.parse(f).getroot()
    links = {e.get("name") for e in tree.findall("link")}
    joints = tree.findall("joint")
    assert len(links) == len(joints) + 1  # a tree: one parent per link but the root
    closures = json.loads((tmp_path / "d.loops.yaml").read_text())
    assert len(closures["loop_closures"]) == 3
    for c in closures["loop_closures"]:
        assert c["link1"] in links and c["link2"] in links
    assert set(closures["q_ref"]) == {j.get("name") for j in joints}


@pytest.mark.parametrize("args, msg", [
    (["export", "mjcf", "r4", "--fidelity", "stiff"], "--fidelity: expected one of"),
    (["export", "mjcf", "par2", "--fidelity", "rods"], "PAR2's plant is the lumped model"),
    (["export", "stl", "r4"], "FORMAT: expected one of mjcf, urdf"),
    (["export", "mjcf", "r4", "--payload-kg", "nan"], "--payload-kg"),
    (["export", "mjcf", "nosuchrobot"], "not a robot"),
])
def test_bad_input_is_one_line(tmp_path, args, msg):
    out = tmp_path / "x.xml"
    r = runner.invoke(app, [*args, "--out", str(out)])
    assert r.exit_code == 2 and msg in r.output and "Traceback" not in r.output
    assert len(r.output.strip().splitlines()) == 1 and not out.exists()


def test_export_refuses_what_exists_and_what_mujoco_cannot_express(tmp_path):
    out = tmp_path / "x.xml"
    out.write_text("mine")
    r = runner.invoke(app, ["export", "mjcf", "r4", "--out", str(out)])
    assert r.exit_code == 2 and "exists" in r.output and out.read_text() == "mine"
    r = runner.invoke(app, ["export", "mjcf", "r4", "--out", str(tmp_path)])
    assert r.exit_code == 2 and "folder" in r.output
    r = runner.invoke(app, ["export", "mjcf", "r4-30g", "--out", str(tmp_path / "m.xml")])
    assert r.exit_code == 0 and "(MJCF, elastic)" in r.output and "passive_friction] is not in the file" in r.output
    sc = tmp_path / "mount.toml"
    sc.write_text(runner.invoke(app, ["show", "r4-30g", "--set", "plant.structure.vertical_stiffness=1e6", "--set",
                                      "plant.structure.lateral_stiffness=1e6"]).stdout)
    r = runner.invoke(app, ["export", "mjcf", str(sc), "--out", str(tmp_path / "n.xml")])
    assert r.exit_code == 2 and "[plant.structure] has no MuJoCo element" in r.output
    with pytest.raises(ExportError, match="no rigid body has it"):  # an arm lighter about its pivot than its mass
        mjcf(R4().with_params(arm_inertia=0.0001, actuator_inertia=0.0001), "rods")
    with pytest.raises(ExportError, match="knows the Delta family and the five-bar"):
        mjcf(object())
    assert "rod_0" in urdf(Par2())[0]


@pytest.fixture(scope="module")
def plants():
    """The MuJoCo plant and pkmlab's elastic plant of R4 at r4-30g's transmission, side by side, with a passive
    joints' friction 70x r4-30g's (so that it moves the plate by ~1 mm in 30 ms)."""
    ep = ElasticParams(first_mode_hz=69.401, damping_ratio=0.02)
    pf = PassiveFrictionParams(elbow_coulomb=0.3, ball_coulomb=0.3)
    return (MujocoPlant(R4(), 1e-4, 3, elastic=ep, passive_friction=pf),
            ElasticDeltaPlant(R4(), 1e-4, 3, elastic=ep, passive_friction=pf))


def test_mujoco_plant_follows_pkmlab_elastic_plant(plants):
    """30 ms of exciting torques (a 30 Hz sine of 10 N m on the holding torques): the plate and the motors
    agree, so do the losses (transmissions, motors' and passive joints' friction), the loops stay closed to
    1e-8 m and MuJoCo's energy balances the motors' work and the losses."""
    mp, pp = plants
    x0 = np.array([0.02, -0.01, -0.55])
    mp.reset_cartesian(x0)
    pp.reset_cartesian(x0)
    hold = mp.tau.copy()
    for k in range(300):
        u = hold + 10.0 * np.sin(2 * np.pi * 30 * k * 1e-4 + np.arange(4))
        assert mp.step(u) == 0 and pp.step(u) == 0
    sm, sp = mp.true_state(), pp.true_state()
    moved = np.linalg.norm(sp.x - x0)
    assert moved > 1e-4  # the plate moved
    assert np.linalg.norm(sm.x - sp.x) < 1e-3 * moved
    assert np.max(np.abs(sm.theta - sp.theta)) < 1e-5
    assert math.isclose(sm.work, sp.work, rel_tol=1e-3) and math.isclose(sm.loss, sp.loss, rel_tol=1e-3)
    assert mp.closure_drift <= DRIFT_TOL
    e = mp.energy()
    assert abs(e["residual"]) < 1e-4 * abs(e["work"]) and e["loss"] > 0
    c = mp.run_checks()  # what a run's metrics carry
    assert c["closure_drift_m"] == mp.closure_drift and c["energy_residual_rel"] == abs(e["residual"]) / abs(e["work"])
    assert np.array_equal(mp.measure(), mp.measure())  # noise-free encoders: the same reading


def test_faults_wrap_the_mujoco_plant(plants):
    """pkmlab's fault wrapper around the MuJoCo plant: a payload picked mid-run makes the plate heavier."""
    mp, _ = plants
    fp = FaultyPlant(mp, [{"kind": "payload", "start_s": 0.002, "value": 0.5}])
    fp.reset_cartesian(np.array([0.0, 0.0, -0.54]))
    hold = mp.tau.copy()
    for _ in range(40):
        fp.step(hold)
    assert mp.robot.params.payload_mass == 0.5
    assert mp.true_state().x[2] < -0.54 - 1e-6  # the held plate sags under the new payload


@pytest.mark.slow
def test_bench_part_times_both_plants_on_the_same_commands():
    from pkmlab import bench
    from pkmlab.cli.bench import _print_bench

    r = bench.bench_mujoco_plant("delta-adept", periods=50, repeats=1, loop=False)  # no derived gains: short
    assert r["periods"] == 50 and r["mujoco_steps_per_period"] == 10  # 1e-5 s steps at 10 kHz
    for k in ("pkmlab_step_us", "mujoco_step_us"):
        assert 0 < r[k]["p50"] <= r[k]["p99"]
    assert r["step_ratio"] == r["mujoco_step_us"]["p50"] / r["pkmlab_step_us"]["p50"]
    _print_bench({"mujoco": r})  # the table renders


def test_scenarios_name_the_mujoco_plant_and_what_it_refuses():
    from pkmlab.scenarios import load, resolve
    from pkmlab.scenarios.tables import ScenarioError

    res = resolve(load("r4-30g").override(["plant.model='mujoco'"]), place=False)
    assert res.plant.kind == "mujoco" and res.passive_friction.active  # honoured (on the plate's slides)
    assert res.plant_params.first_mode_hz == 69.401  # the elastic plant's [plant.params]
    with pytest.raises(ScenarioError, match="plant.passive_friction: expected no table"):
        resolve(load("par2-20g").override(["plant.model='mujoco'", "plant.passive_friction.elbow_coulomb=0.01"]),
                place=False)
    with pytest.raises(ScenarioError, match="plant.play: expected no table"):
        resolve(load("r4-30g").override(["plant.model='mujoco'", "plant.play.width=0.001"]), place=False)
