"""Friction in the five-bar's passive joints (plant/passive_friction.py, "The five-bar"): off is the plant
bit for bit, the joints only dissipate and the energy balances (rigid and elastic), the joint rates are
the kinematics', the compiled loop is the Python plant bit for bit, a scenario reaches the plant and the
friction shows in its errors, and bad input is refused in one line."""

import math
from dataclasses import replace

import numpy as np
import pytest

from pkmlab.errors import ConfigError
from pkmlab.plant import elastic as E
from pkmlab.plant.drive_errors import DriveErrorParams
from pkmlab.plant.par2_plant import Par2Plant
from pkmlab.plant.passive_friction import (TYPICAL_PAR2, PassiveFrictionParams, par2_passive_friction_force,
                                           par2_passive_joint_rates)
from pkmlab.plant.play import PlayParams
from pkmlab.robots.par2 import Par2
from pkmlab.scenarios import Scenario, resolve
from pkmlab.simulation.closed_loop import simulate
from pkmlab.simulation.par2_loop import simulate_par2
from pkmlab.studies.par2_20g import Par2Experiment
from pkmlab.trajectories import Reference
from pkmlab.validation import REFERENCE_FIELDS

X_PAR2 = np.array([0.08, -0.68])  # off the axis: no symmetry hides an index error
FIELDS = ("q_meas", "q_true", "qd_true", "qd_est", "tau_cmd", "tau_applied", "x_true", "xdd_true", "work")
STRONG = PassiveFrictionParams(elbow_coulomb=2.0, elbow_viscous=0.05, elbow_stribeck=1.0, ball_coulomb=1.0,
                               ball_viscous=0.1, ball_stribeck=0.5)
PAR2_MODE = E.ElasticParams.from_mode(40.0, 0.03)


@pytest.fixture(scope="module")
def par2():
    """PAR2 at 20 G: the first 1200 periods (0.6 s: the first cycle's moves and a stop)."""
    exp = Par2Experiment()
    full = exp.reference()[1]
    return exp, Reference(**{f: getattr(full, f)[:1200] for f in REFERENCE_FIELDS})


def _plant(exp, pf=None, elastic=False, actuator=None, play=None):
    act = actuator or exp.actuator
    if elastic:
        return E.ElasticPar2Plant(exp.true_robot, exp.Ts, exp.substeps, act, exp.encoder, exp.seed, PAR2_MODE,
                                  passive_friction=pf, play=play)
    return Par2Plant(exp.true_robot, exp.Ts, exp.substeps, act, exp.encoder, exp.seed, passive_friction=pf)


def _same(a, b):
    assert a.n_steps == b.n_steps and a.result == b.result
    for f in FIELDS:
        assert np.array_equal(getattr(a, f), getattr(b, f), equal_nan=True), f


# -- off is the plant, and the loops agree bit for bit ----------------------------------------------

@pytest.mark.parametrize("elastic", [False, True])
def test_off_is_the_plant_bit_for_bit(par2, elastic):
    """Absent, or present with every coefficient 0: the same signals bit for bit, in both loops; and the
    friction path itself, forced on with zero coefficients, adds exactly nothing either."""
    exp, ref = par2
    runs = {}
    for run in (simulate_par2, simulate):
        a = runs[run] = run(_plant(exp, elastic=elastic), exp.observer(), exp.controller("dual_mode"), ref)
        b = run(_plant(exp, PassiveFrictionParams(), elastic), exp.observer(), exp.controller("dual_mode"), ref)
        assert a.ok
        _same(a, b)
    if elastic:
        forced = _plant(exp, None, elastic)
        forced._e = np.concatenate([forced._e, PassiveFrictionParams().vector()])  # the active path, all 0
    else:
        forced = _plant(exp, PassiveFrictionParams(elbow_coulomb=1e-300), elastic)  # active: the state has the loss
        forced._e[-8:] = PassiveFrictionParams().vector()  # then every coefficient 0
    _same(runs[simulate_par2], simulate_par2(forced, exp.observer(), exp.controller("dual_mode"), ref))
    if not elastic:
        assert forced.y.size == 8 and forced.passive_loss == 0.0


@pytest.mark.parametrize("elastic", [False, True])
def test_compiled_loop_is_the_python_plant_bit_for_bit_with_friction(par2, elastic):
    """Friction on (strong, with Stribeck): the compiled loop gives the Python loop's signals bit for
    bit, and the friction acts (the plate moves differently, the loss grows)."""
    exp, ref = par2
    a = simulate(_plant(exp, STRONG, elastic), exp.observer(), exp.controller("pd"), ref)
    plant = _plant(exp, STRONG, elastic)
    b = simulate_par2(plant, exp.observer(), exp.controller("pd"), ref)
    c = simulate_par2(_plant(exp, None, elastic), exp.observer(), exp.controller("pd"), ref)
    assert a.ok and b.ok and a.n_steps == b.n_steps == len(ref)
    _same(a, b)
    assert float(np.max(np.abs(b.x_true - c.x_true))) > 1e-5
    loss = plant.energy()["loss"] if elastic else plant.passive_loss
    assert loss > 0.0
    if elastic:  # a rigid setting runs the rigid plant inside, with the friction
        rig = E.ElasticPar2Plant(exp.true_robot, exp.Ts, exp.substeps, exp.actuator, exp.encoder, exp.seed,
                                 E.ElasticParams(rigid=True), passive_friction=STRONG)
        _same(simulate_par2(rig, exp.observer(), exp.controller("pd"), ref),
              simulate_par2(_plant(exp, STRONG), exp.observer(), exp.controller("pd"), ref))
        assert rig._rigid.passive_loss > 0.0


def test_with_drive_errors_and_play_the_loops_agree(par2):
    """The friction between the drive errors and the play in the plants' vector (at ``packed_end``,
    the play's offset after it): both loops agree bit for bit, rigid (drive errors) and elastic (drive
    errors and play), and each mechanism still acts."""
    exp, ref = par2
    act = replace(exp.actuator, drive_errors=DriveErrorParams((0.04, -0.03), (3.0, 1.5), (6, 12), (0.3, 1.1)))
    play = PlayParams(width=(1e-3, 5e-4))
    for elastic in (False, True):
        pl = play if elastic else None
        a = simulate(_plant(exp, STRONG, elastic, act, pl), exp.observer(), exp.controller("dual_mode"), ref)
        b = simulate_par2(_plant(exp, STRONG, elastic, act, pl), exp.observer(), exp.controller("dual_mode"), ref)
        assert a.ok and b.ok
        _same(a, b)
        for other in (_plant(exp, None, elastic, act, pl), _plant(exp, STRONG, elastic, None, pl)):
            c = simulate_par2(other, exp.observer(), exp.controller("dual_mode"), ref)
            assert float(np.max(np.abs(b.q_true - c.q_true))) > 1e-6, elastic


# -- energy ----------------------------------------------------------------------------------------

def _random_torques(plant, hold, N=2000, sigma=40.0, kp=3000.0, kd=0.3, every=2, each=None):
    """N periods of a random torque (a new N(0, sigma) N m value every ``every`` periods) on top of
    ``hold`` and a weak encoder PD that keeps the robot near its start; ``each(k)`` after period k."""
    rng = np.random.default_rng(1)
    q0 = plant.measure().copy()
    prev, r = q0.copy(), np.zeros(2)
    for k in range(N):
        th = plant.measure().copy()
        if k % every == 0:
            r = rng.normal(0.0, sigma, 2)
        assert plant.step(hold + kp * (q0 - th) - kd * (th - prev) / plant.Ts + r) == 0
        prev = th
        if each is not None:
            each(k)


def test_rigid_energy_balance():
    """Random torques on the rigid PAR2 with gravity and without motor friction (the rigid plant does not
    integrate the motors' loss): the motors' work is the kinetic and gravity energy gained plus the
    passive joints' loss, to 1e-7 of the work at 8 RK4 sub-steps (measured 1.9e-8; 5.4e-7 at 4), falling
    at least as RK4's dt^4 (the
    integrator's error, not the model's); the loss is a sizeable part of the work; the friction power
    is <= 0 at every sampled state."""
    robot = Par2().with_params(viscous_friction=0.0, dry_friction=0.0)
    res = {}
    for nsub in (4, 8):
        plant = Par2Plant(robot, substeps=nsub, passive_friction=STRONG)
        plant.reset(robot.inverse_kinematics(X_PAR2))
        q0, qd0 = plant.y[0:2].copy(), plant.y[2:4].copy()
        e0 = robot.kinetic_energy(q0, qd0) + E.par2_potential_energy(robot, q0)
        powers = []
        _random_torques(plant, plant.true_state().tau.copy(), each=lambda k: nsub == 4 and powers.append(
            par2_passive_friction_force(robot, STRONG, plant.y[0:2], plant.y[2:4])[1]))
        assert nsub != 4 or (len(powers) == 2000 and max(powers) <= 0.0 and min(powers) < 0.0)
        q, qd = plant.y[0:2], plant.y[2:4]
        stored = robot.kinetic_energy(q, qd) + E.par2_potential_energy(robot, q) - e0
        work = plant.true_state().work
        assert plant.passive_loss > 0.2 * work > 0.0, (plant.passive_loss, work)
        res[nsub] = abs(work - plant.passive_loss - stored) / work
    assert res[8] <= 1e-7 and res[4] <= 2e-6, res
    assert res[4] > 8.0 * res[8], res


def test_elastic_energy_balance():
    """The elastic PAR2 under random torques: work = stored energy change (mechanism, motors, gravity,
    spring) + loss (damping, motor friction and the passive joints), to 1e-6 of the work at 8 sub-steps;
    the passive joints add to the loss."""
    res, share = {}, {}
    for pf in (None, STRONG):
        plant = E.ElasticPar2Plant(Par2(), substeps=8, passive_friction=pf)
        plant.reset(Par2().inverse_kinematics(X_PAR2))
        e0 = plant.energy()
        _random_torques(plant, plant.true_state().tau.copy())
        e1 = plant.energy()
        stored = sum(e1[k] - e0[k] for k in ("kinetic_mechanism", "kinetic_motors", "gravity", "spring"))
        res[pf is None] = abs(e1["work"] - e1["loss"] - stored) / e1["work"]
        share[pf is None] = e1["loss"] / e1["work"]
    assert max(res.values()) <= 1e-6, res
    assert share[False] > share[True] + 0.01, share


# -- the mapping ------------------------------------------------------------------------------------

def _robots():
    """PAR2 (b > 0: two plate joints) and the classic five-bar (b = 0: one end joint)."""
    return Par2(), Par2().with_params(plate_half_width=0.0)


@pytest.mark.parametrize("b_zero", [False, True])
def test_the_generalised_force_is_the_joints_virtual_power(b_zero):
    """Q . q' = sum_k tau_k w_k <= 0, and with viscous friction only Q = -sum_k c_k A_k^T A_k q' with the
    rows A_k (w_k = A_k q') from the rates at unit joint velocities; at rest no loss (no 0 / 0)."""
    robot = _robots()[b_zero]
    q = robot.inverse_kinematics(X_PAR2)
    visc = PassiveFrictionParams(elbow_viscous=2e-3, ball_viscous=5e-4)
    A = np.stack([par2_passive_joint_rates(robot, q, e) for e in np.eye(2)], axis=-1)  # (4, 2)
    rows = [(A[0], 2e-3), (A[1], 2e-3)] + ([(A[2] - A[3], 5e-4)] if b_zero else [(A[2], 5e-4), (A[3], 5e-4)])
    rng = np.random.default_rng(3)
    for _ in range(5):
        qd = rng.normal(0.0, 5.0, 2)
        Q, power = par2_passive_friction_force(robot, visc, q, qd)
        w = [a @ qd for a, _ in rows]
        assert power == pytest.approx(-sum(c * wk * wk for (_, c), wk in zip(rows, w)), rel=1e-12)
        assert float(Q @ qd) == pytest.approx(power, rel=1e-12)
        assert np.allclose(Q, -sum(c * np.outer(a, a) @ qd for a, c in rows), rtol=1e-10, atol=1e-15)
        Q, power = par2_passive_friction_force(robot, STRONG, q, qd)  # the full law: still Q . q' = power < 0
        assert float(Q @ qd) == pytest.approx(power, rel=1e-12) and power < 0.0
    Q, power = par2_passive_friction_force(robot, STRONG, q, np.zeros(2))
    assert power == 0.0 and np.all(Q == 0.0)


@pytest.mark.parametrize("b_zero", [False, True])
def test_the_joint_rates_are_the_kinematics_rates(b_zero):
    """Along a joint path q(t), the rods' and the arms' absolute angles from the kinematics (FK, then
    atan2 of C_i - B_i and of B_i - A_i): central differences give theta_i' and the elbows' relative
    rates w_E,i = theta_i' - alpha_i' (alpha_i' = -s_i q_i', the arm's angle measured as the rod's)."""
    robot = _robots()[b_zero]
    pr = robot.params
    q0 = robot.inverse_kinematics(X_PAR2)
    v, acc = np.array([3.0, -2.0]), np.array([40.0, 25.0])

    def angles(t):
        q = q0 + v * t + 0.5 * acc * t * t
        x = robot.forward_kinematics(q)
        out = []
        for i, s in enumerate((-1.0, 1.0)):
            A = np.array([s * pr.base_half_width, 0.0])
            B = A + pr.arm_length * np.array([s * math.cos(q[i]), -math.sin(q[i])])
            r = x + np.array([s * pr.plate_half_width, 0.0]) - B
            assert abs(np.linalg.norm(r) - pr.rod_length) < 1e-12
            out += [math.atan2(r[1], r[0]), math.atan2(B[1] - A[1], B[0] - A[0])]
        return np.array(out), q

    h = 1e-6
    for t in (0.0, 0.05):
        (a1, _), (a0, _) = angles(t + h), angles(t - h)
        d = (np.unwrap(np.array([a0, a1]), axis=0)[1] - np.unwrap(np.array([a0, a1]), axis=0)[0]) / (2 * h)
        _, q = angles(t)
        w = par2_passive_joint_rates(robot, q, v + acc * t)
        expect = [d[0] - d[1], d[2] - d[3], d[0], d[2]]  # w_E,1, w_E,2, theta_1', theta_2'
        assert np.allclose(w, expect, rtol=0, atol=1e-6), (w, expect)
        assert np.max(np.abs(w)) > 1.0  # a real motion, not a trivially small one


def test_dissipation_sign_over_the_workspace():
    """At 200 random states of the workspace (joint rates up to ~20 rad/s): the friction power is <= 0,
    and < 0 wherever a joint moves, for both the plate joints and the end joint."""
    rng = np.random.default_rng(5)
    for robot in _robots():
        X = robot.workspace.sample(100, rng)
        for x in X:
            q = robot.inverse_kinematics(x)
            for qd in (rng.normal(0.0, 10.0, 2), rng.normal(0.0, 0.01, 2)):  # fast, and inside the tanh's band
                Q, power = par2_passive_friction_force(robot, STRONG, q, qd)
                assert power < 0.0 and float(Q @ qd) == pytest.approx(power, rel=1e-10)


# -- scenarios --------------------------------------------------------------------------------------

def _stop_and_rmse(sets):
    """The PD's stop-point errors [deg] and joint RMSE over one cycle of par2-20g with ``sets``."""
    from pkmlab.studies.pipeline import build, closed_loop, make_plant, metrics_of

    b = build(Scenario.builtin("par2-20g").override(["trajectory.cycles=1"] + sets))
    rc = next(c for c in b.resolved.controllers if c.name == "pd")
    log = closed_loop(b, rc)
    m = metrics_of(b, log)
    return make_plant(b), m


@pytest.mark.parametrize("model", ["elastic", "rigid"])
def test_a_scenario_reaches_the_plant_and_the_friction_shows(model):
    """``[plant.passive_friction]`` on par2-20g (elastic, and rigid): resolved, built into the plant, the
    run finishes, and the passive joints' friction raises the PD's tracking error; the table round-trips
    through the scenario's TOML."""
    sets = [f"plant.model={model}"] + (["plant.params={}"] if model == "rigid" else [])
    pf = ["plant.passive_friction.elbow_coulomb=1.0", "plant.passive_friction.ball_coulomb=1.0",
          "plant.passive_friction.elbow_viscous=0.01"]
    sc = Scenario.builtin("par2-20g").override(sets + pf)
    assert Scenario.from_text(sc.to_toml()) == sc
    plant, m1 = _stop_and_rmse(sets + pf)
    assert plant.passive_friction == PassiveFrictionParams(elbow_coulomb=1.0, ball_coulomb=1.0, elbow_viscous=0.01)
    assert isinstance(plant, Par2Plant if model == "rigid" else E.ElasticPar2Plant)
    assert plant.y.size == (8 if model == "rigid" else 12)
    _, m0 = _stop_and_rmse(sets)
    assert m0["finished"] and m1["finished"]
    assert m1["rmse_deg"] > m0["rmse_deg"], (m0["rmse_deg"], m1["rmse_deg"])


@pytest.mark.parametrize("value, expected", [
    ("elbow_coulomb=-0.03", "plant.passive_friction.elbow_coulomb: expected a finite value in [0.0, 10.0] N.m, got -0.03"),
    ("ball_viscous=nan", "plant.passive_friction.ball_viscous: expected a finite number"),
    ("ball_coulomb=inf", "plant.passive_friction.ball_coulomb: expected a finite"),
    ("elbow_colomb=0.03", "plant.passive_friction.elbow_colomb: expected one of the known keys"),
])
@pytest.mark.parametrize("model", ["elastic", "rigid"])
def test_bad_scenario_tables(model, value, expected):
    sets = [f"plant.model={model}"] + (["plant.params={}"] if model == "rigid" else [])
    with pytest.raises(ConfigError) as e:
        resolve(Scenario.builtin("par2-20g").override(sets + [f"plant.passive_friction.{value}"]), place=False)
    msg = str(e.value)
    assert expected in msg and "\n" not in msg, msg


def test_plausible_values_and_type_check():
    assert TYPICAL_PAR2.active
    assert 2e-3 <= TYPICAL_PAR2.elbow_coulomb <= 0.05 and 1e-4 <= TYPICAL_PAR2.ball_viscous <= 1e-3
    for cls in (Par2Plant, E.ElasticPar2Plant):
        with pytest.raises(ConfigError, match=f"{cls.__name__}.passive_friction: expected PassiveFrictionParams"):
            cls(Par2(), passive_friction={"elbow_coulomb": 0.1})
