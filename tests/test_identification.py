"""Identification (issue 19, the numerical core): the regressor against the robots' own dynamics, the
base parameters, and the IDIM estimators on pkmlab's own closed-loop runs with a known truth."""

import dataclasses
import math

import numpy as np
import pytest
import tomli_w

from pkmlab.errors import PkmlabError
from pkmlab.identification import (IdentificationError, Samples, base_parameters, data_equation, identify,
                                   identify_log, prepare, regressor, standard_parameters, true_base_parameters)
from pkmlab.identification.base import find_base_parameters, random_states
from pkmlab.identification.data import exact_samples, from_log
from pkmlab.identification.estimators import check_excitation, idim_ols, idim_wls, idim_wls_bounded
from pkmlab.identification.iv import idim_iv, robot_of
from pkmlab.plant.delta_plant import plant_acceleration
from pkmlab.robots.delta_family import R4, Delta, DeltaFamily, r4_params
from pkmlab.robots.par2 import Par2
from pkmlab.scenarios import Scenario
from pkmlab.studies import pipeline as P

PENTA = DeltaFamily(r4_params(leg_angles=tuple(math.radians(a) for a in (0.0, 70.0, 150.0, 215.0, 290.0)),
                              plate_mass=0.3, forearm_mass=0.08, viscous_friction=0.05, dry_friction=0.3),
                    name="penta")
"""A user's 5-leg Delta (uneven leg angles, its own masses and friction), as the robot-file API builds one."""


def _delta_states(robot, n, rng):
    """(x, x', x'', q, q', q'') of n random workspace states."""
    out = []
    for x in robot.workspace.sample(n, rng):
        xd = rng.normal(0.0, 1.0, 3)
        xdd = rng.normal(0.0, 50.0, 3)
        Jm = robot.inverse_jacobian(x)
        qd = Jm @ xd
        qdd = Jm @ xdd + robot.inverse_jacobian_derivative(x, xd) @ xd
        out.append((x, xd, xdd, robot.inverse_kinematics(x), qd, qdd))
    return out


# ---------------------------------------------------------------------------------------------------
# The regressor is the model
# ---------------------------------------------------------------------------------------------------


@pytest.mark.parametrize("robot", [R4(), Delta(), PENTA], ids=["r4", "delta", "penta"])
def test_the_lumped_regressor_is_the_lumped_inverse_dynamics(robot):
    """Y beta_true = ``DeltaFamily.inverse_dynamics_lumped`` (eq. (5) + gravity + friction, H2) to 1e-10."""
    beta = standard_parameters(robot)[0]
    rng = np.random.default_rng(1)
    for x, xd, xdd, q, qd, qdd in _delta_states(robot, 25, rng):
        tau = robot.inverse_dynamics_lumped(x, xd, xdd)
        Y, names = regressor(robot, q, qd, qdd, "lumped")
        assert Y.shape == (robot.n_joints, 5 + 2 * robot.n_joints) and len(names) == Y.shape[1]
        assert np.allclose(Y @ beta, tau, rtol=0, atol=1e-10 * np.abs(tau).max())


@pytest.mark.parametrize("robot", [R4(), Delta(), PENTA], ids=["r4", "delta", "penta"])
def test_the_plant_regressor_is_the_plant_s_dynamics(robot):
    """The thin-rod plant (the simulated robot): under random torques tau its acceleration x''
    (``plant_acceleration``) gives q''; then J_m^T Y beta_true = J_m^T tau to 1e-10 (the whole torque for
    n = 3; for n > 3 only its part in the range of J_m moves the plate), and the projected data
    equation holds."""
    beta = standard_parameters(robot)[0]
    rng = np.random.default_rng(2)
    for x, xd, _, q, qd, _ in _delta_states(robot, 25, rng):
        tau = rng.normal(0.0, 20.0, robot.n_joints)
        xdd = plant_acceleration(robot, x, xd, tau)
        Jm = robot.inverse_jacobian(x)
        qdd = Jm @ xdd + robot.inverse_jacobian_derivative(x, xd) @ xd
        Y, _ = regressor(robot, q, qd, qdd, "plant")
        scale = np.abs(Jm.T @ tau).max()
        assert np.allclose(Jm.T @ (Y @ beta), Jm.T @ tau, rtol=0, atol=1e-10 * scale)
        if robot.n_joints == 3:
            assert np.allclose(Y @ beta, tau, rtol=0, atol=1e-10 * np.abs(tau).max())
        W, y = data_equation(robot, q, qd, qdd, tau[None])
        assert np.allclose(W @ beta, y, rtol=0, atol=1e-10 * np.abs(tau).max())


def test_the_par2_regressor_is_eq_1_2():
    robot = Par2()
    beta = standard_parameters(robot)[0]
    rng = np.random.default_rng(3)
    for x in robot.workspace.sample(25, rng):
        q = robot.inverse_kinematics(x)
        qd, qdd = rng.normal(0.0, 5.0, 2), rng.normal(0.0, 200.0, 2)
        tau = robot.inverse_dynamics(q, qd, qdd)
        Y, names = regressor(robot, q, qd, qdd)
        assert names == ["M_p", "I_drv", "mr_a", "f_v1", "f_v2", "f_c1", "f_c2", "M_f", "I_a"]
        assert np.allclose(Y @ beta, tau, rtol=0, atol=1e-10 * np.abs(tau).max())


DELTA_DYNAMIC_FIELDS = ("plate_mass", "plate_extra_mass", "payload_mass", "forearm_mass", "actuator_inertia",
                        "arm_inertia", "arm_mass", "viscous_friction", "dry_friction")
PAR2_DYNAMIC_FIELDS = ("plate_mass", "payload_mass", "rod_mass", "arm_mass", "arm_inertia", "drive_inertia",
                       "viscous_friction", "dry_friction")


@pytest.mark.parametrize("robot", [R4(), PENTA, Par2()], ids=["r4", "penta", "par2"])
def test_the_robots_own_inverse_dynamics_is_linear_in_the_dynamic_parameters(robot):
    """The premise of the regressor, checked on the robots' own code (not on Y): with the geometry, g,
    c_a and v_s fixed, the torque of parameters a p1 + b p2 is a tau(p1) + b tau(p2) (to 1e-12), every
    mass, inertia and friction field at once; so each enters linearly and no constant term is left
    (gravity multiplies masses)."""
    rng = np.random.default_rng(10)
    fields = DELTA_DYNAMIC_FIELDS if isinstance(robot, DeltaFamily) else PAR2_DYNAMIC_FIELDS
    p1 = {f: rng.uniform(0.01, 1.0) for f in fields}
    p2 = {f: rng.uniform(0.01, 1.0) for f in fields}
    a, b = 0.7, 1.9
    r1, r2 = robot.with_params(**p1), robot.with_params(**p2)
    r3 = robot.with_params(**{f: a * p1[f] + b * p2[f] for f in fields})
    if isinstance(robot, DeltaFamily):
        for x, xd, xdd, *_ in _delta_states(robot, 10, rng):
            t1, t2, t3 = (r.inverse_dynamics_lumped(x, xd, xdd) for r in (r1, r2, r3))
            assert np.allclose(t3, a * t1 + b * t2, rtol=0, atol=1e-12 * np.abs(t3).max())
    else:
        for x in robot.workspace.sample(10, rng):
            q = robot.inverse_kinematics(x)
            qd, qdd = rng.normal(0.0, 5.0, 2), rng.normal(0.0, 200.0, 2)
            t1, t2, t3 = (r.inverse_dynamics(q, qd, qdd) for r in (r1, r2, r3))
            assert np.allclose(t3, a * t1 + b * t2, rtol=0, atol=1e-12 * np.abs(t3).max())


def test_a_column_is_the_torque_of_its_parameter_alone():
    """Column M_p of the lumped regressor is the robot's inverse dynamics with the plate mass at 1 kg and
    every other mass, inertia and friction at 0."""
    robot = R4()
    x, xd, xdd, q, qd, qdd = _delta_states(robot, 1, np.random.default_rng(4))[0]
    Y, _ = regressor(robot, q, qd, qdd, "lumped")
    only_plate = robot.with_params(plate_mass=1.0, plate_extra_mass=0.0, forearm_mass=0.0, actuator_inertia=0.0,
                                   arm_inertia=0.0, arm_mass=0.0, viscous_friction=0.0, dry_friction=0.0)
    assert np.allclose(Y[:, 0], only_plate.inverse_dynamics_lumped(x, xd, xdd), rtol=1e-12, atol=1e-12)


# ---------------------------------------------------------------------------------------------------
# Base parameters
# ---------------------------------------------------------------------------------------------------


def test_r4_base_parameters():
    """The thin-rod R4: 12 of 13 (rotor and arm inertia only as their sum; the forearm mass on its own, its
    thin-rod inertia differs from the plate's); the lumped R4: 11 (M_tot, I_tot and the gravity moment
    absorb the forearm: M_p + 2 M_f, I_act + I_arm + L^2/2 M_f, mr_a + L/2 M_f)."""
    bp = base_parameters(R4(), "plant")
    assert bp.rank == 12 and bp.tol == 1e-8
    assert bp.names[:3] == ["M_p", "I_act + I_arm", "mr_a"] and bp.names[-1] == "M_f"
    assert bp.words[1] == "rotor inertia + arm inertia about the pivot"
    assert sorted(bp.diag)[0] < 1e-12 < 1e-3 < sorted(bp.diag)[1]  # a clear gap at the rank
    lumped = base_parameters(R4(), "lumped")
    assert lumped.rank == 11
    assert lumped.names[:3] == ["M_p + 2 M_f", "I_act + 0.045 M_f + I_arm", "mr_a + 0.15 M_f"]
    beta = standard_parameters(R4())[0]
    assert lumped.of(beta)[0] == pytest.approx(R4().params.moving_mass, rel=1e-12)
    assert lumped.of(beta)[1] == pytest.approx(R4().params.joint_inertia, rel=1e-12)


def test_five_leg_and_par2_base_parameters():
    bp = base_parameters(PENTA)
    assert bp.rank == 5 + 2 * 5 - 1 and bp.names[1] == "I_act + I_arm"
    lumped = base_parameters(PENTA, "lumped")
    assert lumped.names[0] == "M_p + 2.5 M_f"
    par2 = base_parameters(Par2())
    L = Par2().params.arm_length
    assert par2.rank == 7
    assert par2.names[:3] == ["M_p + M_f", f"I_drv + {L * L / 2:.6g} M_f + I_a", f"mr_a + {L / 2:.6g} M_f"]
    beta = standard_parameters(Par2())[0]
    assert par2.of(beta)[0] == pytest.approx(Par2().params.carried_mass, rel=1e-12)
    assert par2.of(beta)[1] == pytest.approx(Par2().params.joint_inertia, rel=1e-12)


def test_the_base_regressor_explains_the_standard_one():
    """W beta = W_b beta_b for any beta (the regrouping is exact)."""
    robot = Par2()
    bp = base_parameters(robot)
    W, _ = regressor(robot, *random_states(robot, 50, np.random.default_rng(5)))
    beta = np.random.default_rng(6).uniform(0.1, 2.0, W.shape[1])
    assert np.allclose(W @ beta, bp.columns(W) @ bp.of(beta), rtol=1e-10, atol=1e-10)


def test_a_parameter_no_data_see_is_not_a_base_parameter():
    W = np.random.default_rng(7).normal(size=(40, 3))
    W = np.column_stack([W, np.zeros(40), W[:, 0] - 2 * W[:, 1]])
    bp = find_base_parameters(W, ["a", "b", "c", "d", "e"])
    assert bp.rank == 3 and list(bp.independent) == [0, 1, 2]
    assert bp.names == ["a + e", "b - 2 e", "c"]


# ---------------------------------------------------------------------------------------------------
# Data preparation and estimators: their refusals
# ---------------------------------------------------------------------------------------------------


def _log_arrays(N=4000, Ts=1e-3):
    t = np.arange(N) * Ts
    q = np.column_stack([np.sin(5 * t), np.cos(3 * t)])
    return t, q, 10 * q


@pytest.mark.parametrize("case, match", [
    ("short", "too short"), ("nan", "NaN"), ("time", "strictly increasing"), ("uneven", "uniformly"),
    ("shape", "mismatched"), ("saturated", "saturated"), ("nyquist", "Nyquist"), ("slow", "too slow")])
def test_prepare_refuses_bad_logs_in_one_line(case, match):
    t, q, tau = _log_arrays()
    kw = dict(cutoff_hz=20.0, decimation=5)
    if case == "short":
        t, q, tau = t[:10], q[:10], tau[:10]
    elif case == "nan":
        q[100, 1] = np.nan
    elif case == "time":
        t[50] = t[49]
    elif case == "uneven":
        t = t + 1e-5 * (np.arange(t.size) % 2)  # increasing, the steps alternating 0.99 and 1.01 ms
    elif case == "shape":
        tau = tau[:, :1]
    elif case == "saturated":
        kw["torque_limit"] = 9.0
    elif case == "nyquist":
        kw["cutoff_hz"] = 200.0
    elif case == "slow":
        kw["min_speed"] = 50.0
    with pytest.raises(IdentificationError, match=match) as e:
        prepare(t, q, tau, **kw)
    assert isinstance(e.value, PkmlabError) and "\n" not in str(e.value)


def test_a_motion_that_does_not_excite_is_refused():
    robot = Par2()
    bp = base_parameters(robot)
    q = np.tile(robot.inverse_kinematics(robot.workspace.sample(1, np.random.default_rng(8))[0]), (200, 1))
    qd = np.tile([1.0, 1.0], (200, 1))  # constant velocity, no acceleration: inertias unseen
    W, y = data_equation(robot, q, qd, np.zeros_like(q), np.ones_like(q))
    with pytest.raises(IdentificationError, match="not exciting"):
        check_excitation(bp.columns(W))
    with pytest.raises(IdentificationError, match="too few data"):
        idim_ols(bp.columns(W)[:4], y[:4], bp.names, 2)


def test_the_estimators_on_synthetic_data_with_known_noise():
    """PAR2 at random states, tau = Y beta + white noise of a different sigma per joint: OLS, WLS and
    bounded WLS find beta_b, and WLS's sigma is the spread of its error over seeds (coverage)."""
    robot = Par2()
    bp = base_parameters(robot)
    Q, Qd, Qdd = random_states(robot, 300, np.random.default_rng(9))
    W, _ = regressor(robot, Q, Qd, Qdd)
    Wb = bp.columns(W)
    tb = true_base_parameters(robot, bp)
    z = []
    for seed in range(20):
        noise = np.random.default_rng(seed).normal(size=W.shape[0]) * np.tile([0.5, 3.0], Q.shape[0])
        y = Wb @ tb + noise
        wls = idim_wls(Wb, y, bp.names, 2)
        z.append((wls.beta - tb) / wls.sigma)
        assert np.allclose(wls.joint_sigma, [0.5, 3.0], rtol=0.2)
    z = np.array(z)
    assert 0.7 < np.std(z) < 1.3  # sigma is the error's standard deviation
    ols = idim_ols(Wb, y, bp.names, 2)
    bounded = idim_wls_bounded(Wb, y, bp.names, 2)
    assert np.all(bounded.beta >= 0) and ols.cond < 100
    assert np.all(np.abs(ols.beta - tb) < 5 * ols.sigma)


# ---------------------------------------------------------------------------------------------------
# R4 from its own closed-loop log (the rigid plant of r4-30g, the adaptive controller)
# ---------------------------------------------------------------------------------------------------


def _rigid(scenario: str, controller: str, **changes):
    """A built-in scenario on the rigid plant without cogging or passive friction (what the regressor
    models), one controller, no derived steps: (Built, its Log). ``changes``: top-level tables replaced
    (e.g. robot=...), ``cycles``, or ``_table`` (the scenario's dict to start from)."""
    d = changes.pop("_table", None) or Scenario.builtin(scenario).to_dict()
    pl = d["plant"]
    d["plant"] = {"model": "rigid", "Ts": pl["Ts"], "substeps": pl["substeps"] if scenario != "r4-30g" else 4,
                  "actuator": {k: pl["actuator"][k] for k in ("torque_limit", "current_loop_time_constant",
                                                              "delay_samples")},
                  "encoder": {"counts_per_rev": pl["encoder"]["counts_per_rev"], "noise_counts": 0.0}}
    d["steps"], d["comparison"] = [], {}
    d["controllers"] = [c for c in d["controllers"] if c["name"] == controller]
    if "cycles" in changes:
        d["trajectory"]["cycles"] = changes.pop("cycles")
    d.update(changes)
    b = P.build(Scenario.from_text(tomli_w.dumps(d), f"{scenario} rigid"))
    log = P.closed_loop(b, b.resolved.controllers[0])
    assert log.ok and not log.saturated
    return b, log


def _rigid_r4_30g(**changes):
    """r4-30g's adaptive controller on the rigid plant: the plant's truth is R4 with r4-30g's friction
    (f_c = 4.12 N m, v_s = 0.05 rad/s), the cycle 2 x the 30 G pick-and-place (1 s)."""
    return _rigid("r4-30g", "dual_space_adaptive", **changes)


@pytest.fixture(scope="module")
def r4_run():
    return _rigid_r4_30g()


def test_r4_base_parameters_from_the_noise_free_log(r4_run):
    """The plant's true q, q', q'' and its applied torques: every base parameter to 1e-6 (here ~1e-11)."""
    b, log = r4_run
    robot, n = b.true_robot, log.n_steps
    s = exact_samples(robot, log.t[:n], log.x_true[:n], log.xd_true[:n], log.xdd_true[:n], log.tau_applied[:n])
    for method in ("ols", "wls"):
        est, bp = identify(robot, s, method)
        tb = true_base_parameters(robot, bp)
        assert np.all(np.abs(est.beta - tb) <= 1e-6 * np.abs(tb)), est.table(tb)
        assert est.residual_rms < 1e-9 and est.cond < 50


TAU_NOISE = 0.3
"""[N m] the torque noise of the noisy tests (white, per sample; ~0.5 % of R4's 58 N m peaks)."""


def _noisy_tau(log, seed, sigma=TAU_NOISE):
    n = log.n_steps
    return log.tau_applied[:n] + np.random.default_rng(seed).normal(0.0, sigma, log.tau_applied[:n].shape)


def _identify_noisy(b, log, seed, method="wls", **kw):
    """The log's encoders (quantised: R4 2^20 counts/rev, PAR2 2^17) and its drive torques plus white
    noise, through the parallel filter (200 Hz by default) with the drives' current-loop time constant
    (``data.period_torques``)."""
    n = log.n_steps
    act = b.resolved.actuator
    return identify_log(b.true_robot, log.t[:n], log.q_meas[:n], _noisy_tau(log, seed), method,
                        torque_limit=act.torque_limit, drive_time_constant=act.current_loop_time_constant, **kw)


def _errors(b, est, bp):
    tb = true_base_parameters(b.true_robot, bp)
    return {nm: abs(e - t) / abs(t) for nm, e, t in zip(bp.names, est.beta, tb)}, tb


def test_r4_identified_from_encoders_and_noisy_torques(r4_run):
    """Quantised encoders and 0.3 N m torque noise: the plate mass within 1 %, the joint inertia
    I_act + I_arm (the rotor's base parameter: the rotor alone is not identifiable) within 2 %, each
    Coulomb friction within 5 % (measured over 10 seeds: 0.24 %, 1.2 %, 0.6 %). The viscous friction
    (0.02 N m s/rad: 0.4 N m at 20 rad/s against 58 N m peaks) is not excited enough by the
    pick-and-place to meet 5 % under this noise: within 25 % here (measured up to 12 %, sigma ~3 %)."""
    b, log = r4_run
    robot = b.true_robot
    est, bp = _identify_noisy(b, log, 0)
    tb = true_base_parameters(robot, bp)
    err = np.abs(est.beta - tb) / np.abs(tb)
    i = {nm: k for k, nm in enumerate(bp.names)}
    assert err[i["M_p"]] < 0.01, est.table(tb)
    assert err[i["I_act + I_arm"]] < 0.02, est.table(tb)
    for j in range(4):
        assert err[i[f"f_c{j + 1}"]] < 0.05, est.table(tb)
        assert err[i[f"f_v{j + 1}"]] < 0.25, est.table(tb)
    bounded, _ = _identify_noisy(b, log, 0, "bounded")
    assert np.all(bounded.beta >= 0)


def test_the_period_torques_remove_the_aliased_current_loop_ripple(r4_run):
    """Noise-free encoders (the plant's true q) and torques: with point torques the viscous friction
    comes out biased by up to ~8 % (the current loop's ripple within each period, aliased); with
    ``period_torques`` every base parameter within 0.5 %."""
    b, log = r4_run
    robot, n = b.true_robot, log.n_steps
    bp = base_parameters(robot)
    tb = true_base_parameters(robot, bp)
    tc = b.resolved.actuator.current_loop_time_constant
    point, _ = identify_log(robot, log.t[:n], log.q_true[:n], log.tau_applied[:n], base=bp)
    period, _ = identify_log(robot, log.t[:n], log.q_true[:n], log.tau_applied[:n], base=bp, drive_time_constant=tc)
    assert np.max(np.abs(point.beta - tb) / tb) > 0.03
    assert np.max(np.abs(period.beta - tb) / tb) < 5e-3, period.table(tb)


def test_from_log_reads_a_log(r4_run):
    _, log = r4_run
    s = from_log(log, torque="tau_applied")
    assert isinstance(s, Samples) and s.q.shape[1] == 4 and s.t.size > 100
    with pytest.raises(IdentificationError, match="no 'tau_nope'"):
        from_log(log, torque="tau_nope")


@pytest.mark.slow
def test_r4_sigma_coverage_over_seeds(r4_run):
    """Over 10 torque-noise seeds: the fraction of estimates within 2 sigma of the truth, per base
    parameter, sigma from the HAC covariance (the filter correlates the errors of ~5 samples; the
    white-noise formula covers 71 % instead). Measured over 20 seeds: 93 % (1 sigma: 63 %)."""
    b, log = r4_run
    robot = b.true_robot
    errs, sigs = [], []
    for seed in range(10):
        est, bp = _identify_noisy(b, log, seed)
        tb = true_base_parameters(robot, bp)
        errs.append(est.beta - tb)
        sigs.append(est.sigma)
    errs, sigs = np.array(errs), np.array(sigs)
    cover = np.mean(np.abs(errs) <= 2 * sigs, axis=0)
    for nm, c, e in zip(bp.names, cover, np.abs(errs / tb).max(axis=0)):
        print(f"{nm:16s} coverage(2 sigma) {c:.1f}  max error {100 * e:.2f} %")
    assert np.mean(cover) > 0.8


@pytest.mark.slow
def test_r4_viscous_friction_from_a_longer_log():
    """Eight cycles of the 30 G pick-and-place (3.2 s) instead of two: the issue's acceptance on every
    seed of 10 -- plate mass within 1 % (measured 0.11 %), I_act + I_arm within 2 % (0.28 %), each Coulomb
    friction within 5 % (0.24 %) and now each viscous friction within 5 % (4.6 %)."""
    _meets_the_acceptance(*_rigid_r4_30g(cycles=8), seeds=10)


def _meets_the_acceptance(b, log, seeds: int):
    """The issue's acceptance on each seed's noisy torques: the plate mass within 1 %, I_act + I_arm within
    2 %, every motor's Coulomb and viscous friction within 5 %."""
    n = b.true_robot.n_joints
    for seed in range(seeds):
        est, bp = _identify_noisy(b, log, seed)
        err, tb = _errors(b, est, bp)
        assert err["M_p"] < 0.01 and err["I_act + I_arm"] < 0.02, est.table(tb)
        assert max(err[f"f_c{j}"] for j in range(1, n + 1)) < 0.05, est.table(tb)
        assert max(err[f"f_v{j}"] for j in range(1, n + 1)) < 0.05, est.table(tb)


@pytest.mark.slow
def test_a_user_five_leg_delta_meets_the_acceptance_on_a_longer_log():
    """The 5-leg Delta's friction is small (f_c = 0.3 N m, about 1 % of its torques): 16 cycles (6.4 s at
    10 kHz) bring every item of the issue's acceptance within its bound on every seed, as R4's 8 do (worst
    of 10 seeds measured: M_p 0.10 %, I_act + I_arm 0.38 %, Coulomb 3.4 %, viscous 2.0 %; 3 seeds here)."""
    _meets_the_acceptance(*_rigid_r4_30g(robot=PENTA_TABLE, cycles=16), seeds=3)


PENTA_TABLE = {"family": "delta", "name": "penta", "params": dict(
    leg_angles=list(PENTA.params.leg_angles), plate_mass=0.3, plate_extra_mass=0.295, forearm_mass=0.08,
    actuator_inertia=0.003, arm_inertia=0.005, arm_mass=0.167, arm_com_ratio=0.5, viscous_friction=0.05,
    dry_friction=0.3, dry_friction_velocity=0.05, base_radius=0.3, plate_radius=0.05, arm_length=0.3,
    forearm_length=0.7, joint_limits=[math.radians(-60.0), math.radians(100.0)])}
"""The 5-leg Delta as a user's [robot] table (PENTA's parameters, every field listed)."""


def test_a_user_five_leg_delta_from_its_log():
    """The 5-leg Delta of a [robot] table under r4-30g's adaptive controller (2 cycles), 0.3 N m torque
    noise: 14 base parameters (15 standard, I_act + I_arm regrouped); the plate mass within 1 %
    (measured 0.16 %), I_act + I_arm within 2 % (0.3 %); its small friction (f_c = 0.3 N m, 1 % of the
    torques) within 15 % (measured up to 13 % over 10 seeds, 0.9 % on this one)."""
    b, log = _rigid_r4_30g(robot=PENTA_TABLE)
    assert b.true_robot.n_joints == 5
    assert np.allclose(standard_parameters(b.true_robot)[0], standard_parameters(PENTA)[0])
    est, bp = _identify_noisy(b, log, 0)
    err, tb = _errors(b, est, bp)
    assert bp.rank == 14
    assert err["M_p"] < 0.01 and err["I_act + I_arm"] < 0.02, est.table(tb)
    assert max(err[f"f_c{j}"] for j in range(1, 6)) < 0.15, est.table(tb)
    assert max(err[f"f_v{j}"] for j in range(1, 6)) < 0.15, est.table(tb)


def test_par2_from_its_log():
    """PAR2's 20 G cycle under the dual-mode controller on the rigid plant (2 kHz, 2^17 counts/rev), 0.3
    N m torque noise, filtered at 100 Hz into a 500 Hz data set: the 7 base parameters, the carried mass
    M_p + M_f and the joint inertia within 0.1 % (measured 0.04 %), the friction within 5 % (3.1 %)."""
    b, log = _rigid("par2-20g", "dual_mode")
    est, bp = _identify_noisy(b, log, 0, cutoff_hz=100.0, decimation=4)
    err, tb = _errors(b, est, bp)
    assert bp.rank == 7 and est.cond < 20
    assert err["M_p + M_f"] < 1e-3 and err[bp.names[1]] < 1e-3, est.table(tb)
    assert max(err[nm] for nm in ("f_v1", "f_v2", "f_c1", "f_c2")) < 0.05, est.table(tb)


def _simulator(b):
    """simulate(robot) -> (t, q_true) of the scenario's closed loop with ``robot`` as the plant's robot (the
    same controller, its nominal model, and the same reference): IDIM-IV's instrument."""
    rc = b.resolved.controllers[0]

    def simulate(robot):
        log = P.closed_loop(dataclasses.replace(b, true_robot=robot), rc)
        return log.t[:log.n_steps], log.q_true[:log.n_steps]

    return simulate


def test_idim_iv_on_r4(r4_run):
    """IDIM-IV from the WLS estimate, the simulated model as instrument (3 iterations): it converges (the
    last step changes beta by < 1e-6 relative) and meets the same bounds as WLS; here the torque noise is
    not fed back (added to the log), so IV and WLS agree (within 0.1 % of each other)."""
    b, log = r4_run
    n = log.n_steps
    act = b.resolved.actuator
    wls, bp = _identify_noisy(b, log, 0)
    iv, hist = idim_iv(b.true_robot, log.t[:n], log.q_meas[:n], _noisy_tau(log, 0), _simulator(b), wls, bp, lags=5,
                       torque_limit=act.torque_limit, drive_time_constant=act.current_loop_time_constant)
    assert iv.method == "IDIM-IV" and len(hist) == 4
    assert np.max(np.abs(hist[-1] - hist[-2]) / np.abs(hist[-1])) < 1e-6
    err, tb = _errors(b, iv, bp)
    assert err["M_p"] < 0.01 and err["I_act + I_arm"] < 0.02, iv.table(tb)
    assert max(err[f"f_c{j}"] for j in range(1, 5)) < 0.05, iv.table(tb)
    assert np.allclose(iv.beta, wls.beta, rtol=1e-3)
    assert np.all(iv.sigma > 0) and np.allclose(iv.sigma, wls.sigma, rtol=0.5)


def test_the_iv_robot_has_the_estimated_base_parameters():
    """``robot_of``: the robot the instrument simulates has the base parameters it was given (the
    regrouped standard parameters at 0, the friction averaged over the motors)."""
    for robot in (R4(), Par2(), PENTA):
        bp = base_parameters(robot)
        target = true_base_parameters(robot, bp) * 1.1
        sim = robot_of(robot, bp, target)
        assert np.allclose(true_base_parameters(sim, bp), target, rtol=1e-12)


@pytest.mark.slow
def test_idim_iv_removes_most_of_the_closed_loop_bias_of_coarse_encoders():
    """PAR2 with 2^14-count encoders: their quantisation is fed back by the controller and is in W, so
    OLS and WLS are biased (errors in the variables, correlated with the torques); IV's instrument is free
    of it. Mean |error| over 5 seeds, measured: carried mass 0.108 % (OLS), 0.102 % (WLS) -> 0.018 % (IV),
    joint inertia 0.073 / 0.066 -> 0.036 %, viscous friction 1.94 / 1.85 -> 1.16 % and 1.20 / 1.11 ->
    0.48 %."""
    d = Scenario.builtin("par2-20g").to_dict()
    d["plant"]["encoder"]["counts_per_rev"] = 2 ** 14
    b, log = _rigid("par2-20g", "dual_mode", _table=d)
    n, act = log.n_steps, b.resolved.actuator
    kw = dict(cutoff_hz=100.0, decimation=4, torque_limit=act.torque_limit,
              drive_time_constant=act.current_loop_time_constant)
    e_ols, e_wls, e_iv = [], [], []
    for seed in range(5):
        tau = _noisy_tau(log, seed)
        ols, bp = identify_log(b.true_robot, log.t[:n], log.q_meas[:n], tau, method="ols", **kw)
        wls, _ = identify_log(b.true_robot, log.t[:n], log.q_meas[:n], tau, base=bp, **kw)
        iv, _ = idim_iv(b.true_robot, log.t[:n], log.q_meas[:n], tau, _simulator(b), wls, bp, lags=3, **kw)
        for errs, est in ((e_ols, ols), (e_wls, wls), (e_iv, iv)):
            errs.append(list(_errors(b, est, bp)[0].values()))
    e_ols, e_wls, e_iv = np.mean(e_ols, axis=0), np.mean(e_wls, axis=0), np.mean(e_iv, axis=0)
    print("mean |error| %: OLS", np.round(e_ols, 3), "WLS", np.round(e_wls, 3), "IV", np.round(e_iv, 3))
    for e in (e_ols, e_wls):
        assert np.all(e_iv[:2] < e[:2]) and np.all(e_iv[3:5] < e[3:5]), (e, e_iv)
