"""Friction in the passive joints (plant/passive_friction.py): off is the plant bit for bit, the
joints only dissipate and the energy balances, the joint rates are the kinematics', the Python and
compiled loops agree, more friction tracks worse, and bad input is refused in one line."""

import math

import numpy as np
import pytest

from pkmlab.errors import ConfigError
from pkmlab.plant import elastic as E
from pkmlab.plant.delta_plant import DeltaFamilyPlant, plant_kinetic_energy
from pkmlab.plant.drive_errors import DriveErrorParams, pack, packed_end
from pkmlab.plant.passive_friction import (TYPICAL, PassiveFrictionParams, passive_friction_force,
                                           passive_joint_rates)
from pkmlab.robots.delta_family import R4
from pkmlab.robots.delta_kinematics import _leg
from pkmlab.robots.delta_parameters import LG_CA, LG_SA, N_LEG, N_SCALAR
from pkmlab.scenarios import Scenario, resolve
from pkmlab.simulation.closed_loop import simulate
from pkmlab.simulation.delta_loop import simulate_delta
from pkmlab.studies import delta_family as D
from pkmlab.trajectories import Reference
from pkmlab.validation import REFERENCE_FIELDS

X_R4 = np.array([0.05, -0.03, -0.54])  # off the axis: no symmetry hides an index error
SIGNALS = ("q_meas", "q_true", "qd_true", "tau_cmd", "tau_applied", "x_true", "xd_true", "xdd_true", "work", "x_est",
           "xd_est")
STRONG = PassiveFrictionParams(elbow_coulomb=0.5, elbow_viscous=0.01, elbow_stribeck=0.3, ball_coulomb=0.3,
                               ball_viscous=0.02, ball_stribeck=0.1)


@pytest.fixture(scope="module")
def r4():
    """R4 at 30 G: its first 900 periods (the hold and the first move's acceleration phase)."""
    exp = D.r4_30g(settle_time=0.01)
    full = exp.reference()[1]
    return exp, Reference(**{f: getattr(full, f)[:900] for f in REFERENCE_FIELDS})


def _plant(exp, pf=None, **kw):
    return DeltaFamilyPlant(exp.true_robot, exp.Ts, exp.substeps, exp.actuator, exp.encoder, exp.seed,
                            passive_friction=pf, **kw)


def _same(a, b):
    assert a.n_steps == b.n_steps and a.result == b.result
    for f in SIGNALS:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


def test_off_is_the_plant_bit_for_bit(r4):
    """Absent, or present with every coefficient 0: the same signals bit for bit, in both loops."""
    exp, ref = r4
    for run in (simulate_delta, simulate):
        a = run(_plant(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
        b = run(_plant(exp, PassiveFrictionParams()), exp.observer(), exp.controller("dual_space_ff"), ref)
        assert a.ok
        _same(a, b)


def test_zero_coefficients_through_the_friction_kernel_change_nothing(r4):
    """The friction path itself (forced on with zero coefficients) adds exactly nothing: the kernels
    of the option leave every signal of the plant without it unchanged."""
    exp, ref = r4
    a = simulate_delta(_plant(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
    forced = _plant(exp, PassiveFrictionParams())
    forced._e = np.concatenate([forced._e, PassiveFrictionParams().vector()])  # the active path, f_c = f_v = f_s = 0
    forced._K = np.empty(4 * (8 + forced.n_joints))
    forced._scratch = (np.empty(8 + forced.n_joints),) + forced._scratch[1:]
    b = simulate_delta(forced, exp.observer(), exp.controller("dual_space_ff"), ref)
    _same(a, b)
    assert forced.y.size == 8 + forced.n_joints and forced.passive_loss == 0.0


def test_python_and_compiled_loops_agree_with_friction(r4):
    exp, ref = r4
    a = simulate(_plant(exp, STRONG), exp.observer(), exp.controller("dual_space_ff"), ref)
    b = simulate_delta(_plant(exp, STRONG), exp.observer(), exp.controller("dual_space_ff"), ref)
    c = simulate_delta(_plant(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert a.ok and b.ok
    for f in ("q_true", "x_true", "tau_applied", "work"):
        x, y = getattr(a, f), getattr(b, f)
        assert float(np.max(np.abs(x - y))) <= 1e-9 * max(float(np.max(np.abs(x))), 1e-300), f
    assert not np.array_equal(b.x_true, c.x_true)  # and the friction acts


def _random_torques(plant, hold, each=None, N=5000):
    """N periods of a random torque (a new N(0, 5) N m value every 10 periods) on top of ``hold`` and a
    weak encoder PD that keeps the robot near its start; ``each(k)`` after period k."""
    rng = np.random.default_rng(1)
    q0 = plant.measure().copy()
    prev, r = q0.copy(), np.zeros(q0.size)
    for k in range(N):
        th = plant.measure().copy()
        if k % 10 == 0:
            r = rng.normal(0.0, 5.0, q0.size)
        assert plant.step(hold + 300.0 * (q0 - th) - 0.3 * (th - prev) / plant.Ts + r) == 0
        prev = th
        if each is not None:
            each(k)


def test_power_balance_frictionless_motors_no_gravity():
    """Random torques under a weak encoder PD on R4 without gravity and motor friction: the motors'
    work is the kinetic energy gained plus the passive joints' loss, to 1e-7 of the work with 4 RK4
    sub-steps and falling as RK4's dt^4 (the integrator's error, not the model's); the friction power
    is <= 0 at every sample and the loss is a large part of the work."""
    robot = R4().with_params(gravity=0.0, viscous_friction=0.0, dry_friction=0.0)
    res = {}
    for nsub in (4, 8):
        plant = DeltaFamilyPlant(robot, substeps=nsub, passive_friction=STRONG)
        plant.reset_cartesian(X_R4)
        powers = []
        _random_torques(plant, np.zeros(4), lambda k: nsub == 4 and k % 5 == 0 and powers.append(
            passive_friction_force(robot, STRONG, plant.y[0:3], plant.y[3:6])[1]))
        assert nsub != 4 or (len(powers) == 1000 and max(powers) <= 0.0)  # every 5th period
        work = plant.true_state().work
        T = plant_kinetic_energy(robot, plant.y[0:3], plant.y[3:6])
        assert plant.passive_loss > 0.5 * work > 0.0 and T > 0.0
        res[nsub] = abs(work - plant.passive_loss - T) / work
    assert res[4] <= 1e-7 and res[8] <= 1e-8, res
    assert res[4] > 8.0 * res[8], res


def test_the_generalised_force_is_the_joints_virtual_power():
    """Q . x' = sum_k tau_k . w_k <= 0, and Q is linear in each joint's torque as the Jacobian maps it:
    with viscous friction only, Q = -sum_k c_k A_k^T A_k x' (A_k from finite differences of the rates)."""
    robot = R4()
    rng = np.random.default_rng(3)
    visc = PassiveFrictionParams(elbow_viscous=2e-3, ball_viscous=5e-4)
    for _ in range(5):
        xd = rng.normal(0.0, 1.0, 3)
        Q, power = passive_friction_force(robot, visc, X_R4, xd)
        w = passive_joint_rates(robot, X_R4, xd)
        assert power == pytest.approx(-(2e-3 * np.sum(w[:, 0] ** 2) + 5e-4 * np.sum(w[:, 1] ** 2)), rel=1e-12)
        assert float(Q @ xd) == pytest.approx(power, rel=1e-12)
        A = np.stack([passive_joint_rates(robot, X_R4, e) for e in np.eye(3)], axis=-1)  # (n, 2, 3, 3): w = A x'
        expect = -sum(c * A[i, j].T @ A[i, j] @ xd for i in range(4) for j, c in enumerate((2e-3, 5e-4)))
        assert np.allclose(Q, expect, rtol=1e-10, atol=1e-15)
    _, power = passive_friction_force(robot, STRONG, X_R4, np.zeros(3))
    assert power == 0.0  # at rest: no loss (the tanh's smooth limit, no 0 / 0)


def _axis_rotation(a, angle):
    """The rotation by ``angle`` about the unit axis a (Rodrigues)."""
    K = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
    return np.eye(3) + math.sin(angle) * K + (1.0 - math.cos(angle)) * K @ K


def test_the_joint_rates_are_the_kinematics_rates():
    """Along a plate path x(t), the forearm's direction u = (C - B) / l from the kinematics (IK, then the
    elbow) turns at the plate joint as du/dt = w_P x u, and seen from the arm (u rotated back by the
    arm angle q about the motor axis) as w_E x u: central differences of the angles match the rates."""
    robot = R4()
    p = robot.p
    n = robot.n_joints
    x0, v, acc = X_R4, np.array([0.3, -0.5, 0.4]), np.array([2.0, 1.0, -3.0])

    def legs(t):
        x = x0 + v * t + 0.5 * acc * t * t
        q = robot.inverse_kinematics(x)
        out = []
        for i in range(n):
            b = N_SCALAR + N_LEG * i
            a = np.array([-p[b + LG_SA], p[b + LG_CA], 0.0])  # the motor axis
            r = np.array(_leg(p, x, q[i], i)[0:3])  # C - B
            u = r / np.linalg.norm(r)
            Rm = _axis_rotation(a, -q[i])  # world to the arm's frame
            out.append((u, Rm @ u, Rm))
        return out, x, v + acc * t

    h = 1e-6
    for t in (0.0, 0.05):
        now, x, xd = legs(t)
        plus, minus = legs(t + h)[0], legs(t - h)[0]
        w = passive_joint_rates(robot, x, xd)
        for i in range(n):
            u, _, Rm = now[i]
            du = (plus[i][0] - minus[i][0]) / (2 * h)
            du_arm = (plus[i][1] - minus[i][1]) / (2 * h)
            assert np.allclose(du, np.cross(w[i, 1], u), rtol=0, atol=1e-7), i
            assert np.allclose(du_arm, Rm @ np.cross(w[i, 0], u), rtol=0, atol=1e-7), i
            assert abs(w[i, 1] @ u) < 1e-12  # no spin of the rod about itself


def test_more_coulomb_friction_tracks_worse(r4):
    """A short r4 run under the joint PD (no model to compensate anything): the Cartesian tracking RMSE
    grows with the passive joints' Coulomb torque (2.0927, 2.0936, 2.0958 mm; direct drives of 127 N m
    make a 0.1 N m joint friction a small disturbance). Under the feedforward the first move's RMSE
    is not monotone in it below ~0.3 N m (the friction also damps), over 0.3 s it is."""
    exp, ref = r4
    rmse = []
    for fc in (0.0, 0.1, 0.3):
        pf = PassiveFrictionParams(elbow_coulomb=fc, ball_coulomb=fc)
        log = simulate_delta(_plant(exp, pf), exp.observer(), exp.controller("pd"), ref)
        assert log.ok
        rmse.append(float(np.sqrt(np.mean(np.sum((log.x_true - log.x_ref) ** 2, axis=1)))))
    assert rmse[0] < rmse[1] < rmse[2], rmse


@pytest.mark.parametrize("field, value, expected", [
    ("elbow_coulomb", -0.01, "PassiveFrictionParams.elbow_coulomb: expected a finite value in [0.0, 10.0] N.m, got -0.01"),
    ("ball_viscous", float("nan"), "PassiveFrictionParams.ball_viscous: expected a finite value in [0.0, 1.0]"),
    ("ball_stribeck", 11.0, "PassiveFrictionParams.ball_stribeck: expected a finite value in [0.0, 10.0] N.m"),
    ("smoothing_velocity", 0.0, "PassiveFrictionParams.smoothing_velocity: expected a finite value > 0 rad/s"),
    ("stribeck_velocity", float("inf"), "PassiveFrictionParams.stribeck_velocity: expected a finite value > 0"),
    ("elbow_viscous", "0.1", "PassiveFrictionParams.elbow_viscous: expected a finite value in [0.0, 1.0]"),
])
def test_bad_parameters(field, value, expected):
    with pytest.raises(ConfigError) as e:
        PassiveFrictionParams(**{field: value})
    assert str(e.value).startswith(expected) and "\n" not in str(e.value)


def test_plausible_values_are_active_and_in_range():
    assert TYPICAL.active and not PassiveFrictionParams().active
    assert 0.01 <= TYPICAL.elbow_coulomb <= 0.1 and 1e-4 <= TYPICAL.ball_viscous <= 1e-3
    with pytest.raises(ConfigError, match="DeltaFamilyPlant.passive_friction: expected PassiveFrictionParams"):
        DeltaFamilyPlant(R4(), passive_friction={"elbow_coulomb": 0.1})


RIGID = ["plant.model=rigid", "plant.params={}"]


@pytest.mark.parametrize("sets, expected", [
    (RIGID + ["plant.passive_friction.elbow_coulomb=-0.03"],
     "plant.passive_friction.elbow_coulomb: expected a finite value in [0.0, 10.0] N.m, got -0.03"),
    (RIGID + ["plant.passive_friction.elbow_colomb=0.03"],
     "plant.passive_friction.elbow_colomb: expected one of the known keys (unknown key 'elbow_colomb'; did you mean"),
    (RIGID + ["plant.passive_friction.ball_viscous=nan"], "plant.passive_friction.ball_viscous: expected a finite number"),
    (RIGID + ["plant.passive_friction=3"], "plant.passive_friction: expected a table"),
])
def test_bad_scenario_tables(sets, expected):
    with pytest.raises(ConfigError) as e:
        resolve(Scenario.builtin("r4-30g").override(sets), place=False)
    msg = str(e.value)
    assert expected in msg and "\n" not in msg, msg


def test_a_scenario_reaches_the_plant():
    """``[plant.passive_friction]`` on the rigid plant: resolved, built into the plant, and written back by
    to_toml; absent, the scenario's TOML has no such table (existing scenarios' text unchanged)."""
    from pkmlab.studies.pipeline import build, make_plant

    assert "passive_friction" not in Scenario.builtin("r4-payload-drop").to_toml()
    sc = Scenario.builtin("r4-30g")
    sc = sc.override(RIGID + ["plant.passive_friction={}","plant.passive_friction.elbow_coulomb=0.03", "plant.passive_friction.ball_viscous=3e-4"])
    assert Scenario.from_text(sc.to_toml()) == sc
    plant = make_plant(build(sc))
    assert plant.passive_friction == PassiveFrictionParams(elbow_coulomb=0.03, ball_viscous=3e-4)
    assert plant.y.size == 8 + plant.n_joints
    plain = make_plant(build(sc.override(["plant.passive_friction={}"])))  # an empty table: all zeros, off
    assert plain.passive_friction == PassiveFrictionParams() and plain.y.size == 7 + plain.n_joints


# -- the elastic plant ----------------------------------------------------------------------------

R4_MODE = E.ElasticParams.from_mode(60.0, 0.03)


def _elastic(exp, pf=None, mode=R4_MODE):
    return E.ElasticDeltaPlant(exp.true_robot, exp.Ts, exp.substeps, exp.actuator, exp.encoder, exp.seed, mode,
                               passive_friction=pf)


def test_elastic_off_is_the_plant_bit_for_bit_and_on_agrees_across_loops(r4):
    exp, ref = r4
    a = simulate_delta(_elastic(exp), exp.observer(), exp.controller("dual_space_ff"), ref)
    b = simulate_delta(_elastic(exp, PassiveFrictionParams()), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert a.ok
    _same(a, b)
    c = simulate_delta(_elastic(exp, STRONG), exp.observer(), exp.controller("dual_space_ff"), ref)
    d = simulate(_elastic(exp, STRONG), exp.observer(), exp.controller("dual_space_ff"), ref)
    assert c.ok and d.ok and not np.array_equal(a.x_true, c.x_true)
    for f in ("q_true", "x_true", "tau_applied", "work"):
        x, y = getattr(c, f), getattr(d, f)
        assert float(np.max(np.abs(x - y))) <= 1e-9 * max(float(np.max(np.abs(x))), 1e-300), f
    # a rigid setting runs the rigid plant inside, with the friction
    rig = simulate_delta(_elastic(exp, STRONG, E.ElasticParams(rigid=True)), exp.observer(),
                         exp.controller("dual_space_ff"), ref)
    _same(rig, simulate_delta(_plant(exp, STRONG), exp.observer(), exp.controller("dual_space_ff"), ref))


def test_elastic_energy_balance_with_passive_friction():
    """The elastic R4 under random torques: work = stored energy change + loss (the transmission's and
    the passive joints'), to 1e-6 of the work; the passive joints add to the loss."""
    from pkmlab.robots.delta_family import R4 as _R4

    losses = {}
    for pf in (None, STRONG):
        plant = E.ElasticDeltaPlant(_R4(), substeps=4, passive_friction=pf)
        plant.reset_cartesian(X_R4)
        e0 = plant.energy()
        _random_torques(plant, plant.true_state().tau.copy())
        e1 = plant.energy()
        stored = sum(e1[k] - e0[k] for k in ("kinetic_mechanism", "kinetic_motors", "gravity", "spring"))
        assert abs(e1["work"] - e1["loss"] - stored) <= 1e-6 * e1["work"]
        losses[pf is None] = e1["loss"] / e1["work"]
    assert losses[False] > losses[True] + 0.005, losses  # of the work: 0.996 against 0.988 (motor friction, damping)


DRIVES = DriveErrorParams((0.03, -0.02, 0.01, 0.0), (1.0, 0.5), (6, 12), (0.3, 1.1))


def test_with_drive_errors_both_loops_agree_and_each_mechanism_acts(r4):
    """Passive friction and drive errors (plant/drive_errors.py) together, rigid and elastic R4: the
    friction follows the drive errors in the plants' vector (at ``packed_end``), the Python and compiled
    loops give the same signals, and both-on differs from each mechanism alone."""
    from dataclasses import replace

    exp, ref = r4
    n = exp.true_robot.n_joints
    for d in (None, DRIVES, DriveErrorParams((0.05,) * n)):
        assert packed_end(pack(d, n), 0, n) == pack(d, n).size
    act = replace(exp.actuator, drive_errors=DRIVES)

    def make(elastic, pf, drives):
        a = act if drives else exp.actuator
        if elastic:
            return E.ElasticDeltaPlant(exp.true_robot, exp.Ts, exp.substeps, a, exp.encoder, exp.seed, R4_MODE,
                                       passive_friction=pf)
        return DeltaFamilyPlant(exp.true_robot, exp.Ts, exp.substeps, a, exp.encoder, exp.seed, passive_friction=pf)

    for elastic in (False, True):
        runs = {}
        for pf, drives in ((STRONG, True), (STRONG, False), (None, True)):
            runs[pf is not None, drives] = simulate_delta(make(elastic, pf, drives), exp.observer(),
                                                          exp.controller("dual_space_ff"), ref)
        plant = make(elastic, STRONG, True)
        py = simulate(plant, exp.observer(), exp.controller("dual_space_ff"), ref)
        both = runs[True, True]
        assert py.ok and all(r.ok for r in runs.values()) and py.n_steps == both.n_steps == len(ref)
        for f in ("q_true", "x_true", "tau_applied", "work"):
            x, y = getattr(both, f), getattr(py, f)
            assert float(np.max(np.abs(x - y))) <= 1e-9 * max(float(np.max(np.abs(x))), 1e-300), (elastic, f)
        for alone in (runs[True, False], runs[False, True]):  # the drive errors act, and the friction
            assert float(np.max(np.abs(both.x_true - alone.x_true))) > 1e-6, elastic  # ~1e-4 m
        if not elastic:
            assert plant.passive_loss > 0.0
