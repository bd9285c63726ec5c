"""Tests of the Delta-family model (R4, n = 4, and Delta, n = 3): kinematics, Jacobians, eq. (3)/(5),
energy balance, workspace and the torque requirements the paper gives for R4."""

import dataclasses
import math

import numpy as np
import pytest

from pkmlab.errors import ConvergenceError, SingularityError, WorkspaceError
from pkmlab.robots.delta_family import (
    DELTA_PICK_PLACE_Z,
    R4_CYLINDER,
    FK_RESIDUAL_TOL,
    OK,
    Delta,
    DeltaFamily,
    R4,
    R4Params,
    cylinder_grid,
    fk_kernel,
    state_derivative_kernel,
    worst_conditioning_over_cylinder,
)

# What the paper gives for R4 (section III-B) and the test trajectories.
CYL_RADIUS, CYL_ZMIN, CYL_ZMAX = 0.30, -0.59, -0.49
assert R4_CYLINDER == (CYL_RADIUS, CYL_ZMIN, CYL_ZMAX)
CYL_CENTRE = np.array([0.0, 0.0, -0.54])
TORQUE_LIMIT = 127.0  # N.m per motor
DELTA_CYCLE_Z = DELTA_PICK_PLACE_Z  # m, bottom of the 25/305/25 mm cycle of the nominal Delta (chosen)


@pytest.fixture(scope="module")
def r4():
    return R4()


@pytest.fixture(scope="module")
def delta():
    return Delta()


@pytest.fixture(scope="module", params=["r4", "delta"])
def robot(request):
    return R4() if request.param == "r4" else Delta()


def rel_err(a, b):
    return np.linalg.norm(a - b) / np.linalg.norm(b)


# -- construction -------------------------------------------------------------


def test_members(r4, delta):
    assert (r4.n_joints, r4.n_dof, r4.name) == (4, 3, "r4")
    assert (delta.n_joints, delta.n_dof, delta.name) == (3, 3, "delta")
    assert isinstance(r4, DeltaFamily) and r4.params == R4Params()
    assert r4.params.working_mode == 1 and r4.params.assembly_mode == -1
    with pytest.raises(dataclasses.FrozenInstanceError):
        r4.params.arm_length = 1.0


def test_r4_moving_mass_and_joint_inertia(r4):
    pr = r4.params
    # Table I values kept as given
    assert (pr.plate_mass, pr.forearm_mass, pr.actuator_inertia, pr.arm_inertia) == (0.2, 0.065, 0.003, 0.005)
    assert pr.moving_mass == pytest.approx(0.625, rel=0.01)
    assert pr.replace(payload_mass=0.2).moving_mass == pytest.approx(0.825, rel=0.01)  # scenario A's K_ffc
    assert 0.006 <= pr.joint_inertia <= 0.018  # the paper's adaptation bounds for I_tot
    assert r4.mass_matrix(CYL_CENTRE) == pytest.approx(
        pr.moving_mass * np.eye(3) + pr.joint_inertia * r4.inverse_jacobian(CYL_CENTRE).T @ r4.inverse_jacobian(CYL_CENTRE))


def test_input_validation(r4):
    with pytest.raises(ValueError, match="1-D array of 3"):
        r4.inverse_kinematics([0.0, -0.5])
    with pytest.raises(ValueError, match="non-finite"):
        r4.inverse_kinematics([0.0, np.nan, -0.5])
    with pytest.raises(ValueError, match="1-D array of 4"):
        r4.forward_kinematics(np.zeros(3))
    with pytest.raises(ValueError):
        r4.forward_dynamics(CYL_CENTRE, np.zeros(3), np.zeros(3))


# -- kinematics -----------------------------------------------------------------


def test_fk_ik_roundtrip(robot):
    rng = np.random.default_rng(1)
    X = robot.workspace.sample(200, rng)
    for x in X:
        q = robot.inverse_kinematics(x)
        assert np.max(np.abs(robot.forward_kinematics(q) - x)) < 1e-9
        assert np.max(np.abs(robot.inverse_kinematics(robot.forward_kinematics(q)) - q)) < 1e-9


def test_delta_ik_of_fk_random_joints(delta):
    """For n = 3 any joint vector is consistent: IK(FK(q)) = q for q around the workspace."""
    rng = np.random.default_rng(2)
    ws = delta.workspace
    n_checked = 0
    for x in ws.sample(100, rng):
        q = delta.inverse_kinematics(x) + rng.uniform(-0.1, 0.1, 3)
        xf = delta.forward_kinematics(q)
        if not ws.contains(xf):
            continue
        assert np.max(np.abs(delta.inverse_kinematics(xf) - q)) < 1e-9
        n_checked += 1
    assert n_checked > 50


def test_r4_fk_converges_to_1e12(r4):
    rng = np.random.default_rng(3)
    for x in r4.workspace.sample(100, rng):
        q = r4.inverse_kinematics(x)
        assert np.max(np.abs(r4.forward_kinematics(q) - x)) < 1e-12
        # warm start 2 mm off (far more than a 10 kHz sample moves)
        x0 = x + rng.uniform(-2e-3, 2e-3, 3)
        assert np.max(np.abs(r4.forward_kinematics(q, x0=x0) - x)) < 1e-12


@pytest.mark.parametrize("leg", [0, 1, 2, 3])
def test_r4_fk_inconsistent_raises(r4, leg):
    q = r4.inverse_kinematics(np.array([0.05, -0.08, -0.55]))
    q[leg] += 0.05
    with pytest.raises(ConvergenceError, match="inconsistent") as err:
        r4.forward_kinematics(q)
    assert "configuration q = (" in str(err.value)
    # a small (encoder-size) error is accepted and gives a nearby point
    q[leg] -= 0.05 - 1e-5
    assert np.max(np.abs(r4.forward_kinematics(q) - [0.05, -0.08, -0.55])) < 1e-4
    assert FK_RESIDUAL_TOL == pytest.approx(1e-3)


def test_fk_kernel_warm_start_along_trajectory(r4):
    """The compiled FK, warm-started from the previous sample at 10 kHz, tracks a 30 G-class motion."""
    p = r4.p
    dt = 1e-4
    x_prev = r4.forward_kinematics(r4.inverse_kinematics(CYL_CENTRE))
    x = np.empty(3)
    for k in range(1, 400):
        t = k * dt
        xt = CYL_CENTRE + np.array([0.1 * math.sin(40 * t), 0.1 * (1 - math.cos(40 * t)) - 0.05, 0.01 * math.sin(80 * t)])
        q = r4.inverse_kinematics(xt)
        assert fk_kernel(p, q, x_prev, True, x) == OK
        assert np.max(np.abs(x - xt)) < 1e-12
        x_prev = x.copy()


def test_far_point_raises(robot):
    far = np.array([0.0, 0.0, -2.0])
    with pytest.raises(WorkspaceError, match=r"\(0\.0000, 0\.0000, -2\.0000\)"):
        robot.inverse_kinematics(far)
    with pytest.raises(WorkspaceError, match=r"\(0\.0000, 0\.0000, -2\.0000\)"):
        robot.workspace.check(far)
    assert not robot.workspace.contains(far)


def test_singular_point_raises(r4):
    """On the boundary of a leg's reach the arm and the forearm are aligned (b_i = 0)."""
    pr = r4.params
    # leg 0 (alpha = 0): C_0 - A_0 of length l + L, straight down-outwards
    d = pr.arm_length + pr.forearm_length
    x = np.array([pr.base_radius - pr.plate_radius + d * math.cos(1.0), 0.0, -d * math.sin(1.0)])
    with pytest.raises((SingularityError, WorkspaceError)):
        r4.inverse_jacobian(x)
    assert not r4.workspace.contains(x)


# -- Jacobians ------------------------------------------------------------------


def test_jacobian_and_derivative_match_finite_differences(robot):
    rng = np.random.default_rng(4)
    h = 1e-6
    for x in robot.workspace.sample(30, rng):
        Jm = robot.inverse_jacobian(x)
        Jfd = np.column_stack([
            (robot.inverse_kinematics(x + h * e) - robot.inverse_kinematics(x - h * e)) / (2 * h) for e in np.eye(3)
        ])
        assert rel_err(Jm, Jfd) < 1e-6
        xd = rng.normal(size=3)
        xd *= rng.uniform(0.5, 5.0) / np.linalg.norm(xd)  # 0.5-5 m/s
        Jmd = robot.inverse_jacobian_derivative(x, xd)
        Jdfd = (robot.inverse_jacobian(x + h * xd) - robot.inverse_jacobian(x - h * xd)) / (2 * h)
        assert rel_err(Jmd, Jdfd) < 1e-6
        assert robot.joint_velocity(x, xd) == pytest.approx(Jm @ xd)


def test_pinv_transpose(robot):
    rng = np.random.default_rng(5)
    for x in robot.workspace.sample(30, rng):
        Jm = robot.inverse_jacobian(x)
        H = robot.jacobian_pinv_transpose(x)
        assert H.shape == (robot.n_joints, 3)
        assert np.max(np.abs(Jm.T @ H - np.eye(3))) < 1e-12
        assert np.max(np.abs(H - np.linalg.pinv(Jm.T))) < 1e-9 * np.max(np.abs(H))
        if robot.n_joints == 3:
            assert np.max(np.abs(H - np.linalg.inv(Jm).T)) < 1e-9 * np.max(np.abs(H))


# -- dynamics -------------------------------------------------------------------


def test_forward_dynamics_is_eq3(robot):
    rng = np.random.default_rng(6)
    pr = robot.params
    for x in robot.workspace.sample(10, rng):
        xd = rng.normal(size=3)
        tau = rng.normal(scale=20.0, size=robot.n_joints)
        Jm = robot.inverse_jacobian(x)
        Jmd = robot.inverse_jacobian_derivative(x, xd)
        M = pr.moving_mass * np.eye(3) + Jm.T @ (pr.joint_inertia * np.eye(robot.n_joints)) @ Jm
        expected = np.linalg.solve(M, Jm.T @ (tau - pr.joint_inertia * Jmd @ xd))
        assert rel_err(robot.forward_dynamics(x, xd, tau), expected) < 1e-12


@pytest.mark.parametrize("full", [False, True])
def test_inverse_and_forward_dynamics_agree(robot, full):
    fd = robot.forward_dynamics_lumped if full else robot.forward_dynamics
    inv = robot.inverse_dynamics_lumped if full else robot.inverse_dynamics
    rng = np.random.default_rng(7)
    for x in robot.workspace.sample(20, rng):
        Jm = robot.inverse_jacobian(x)
        xd = rng.normal(scale=2.0, size=3)
        tau = rng.normal(scale=30.0, size=robot.n_joints)
        tau2 = inv(x, xd, fd(x, xd, tau))
        # J_m^T ID(FD(tau)) = J_m^T tau (tau is only defined up to the internal forces for n = 4)
        assert rel_err(Jm.T @ tau2, Jm.T @ tau) < 1e-10
        xdd = rng.normal(scale=100.0, size=3)
        assert rel_err(fd(x, xd, inv(x, xd, xdd)), xdd) < 1e-10


def test_inverse_dynamics_is_eq5(r4):
    x = np.array([0.1, 0.05, -0.52])
    xd = np.array([1.0, -2.0, 0.5])
    xdd = np.array([50.0, 100.0, -200.0])
    pr = r4.params
    H = r4.jacobian_pinv_transpose(x)
    qdd = r4.inverse_jacobian_derivative(x, xd) @ xd + r4.inverse_jacobian(x) @ xdd
    assert r4.inverse_dynamics(x, xd, xdd) == pytest.approx(H @ (pr.moving_mass * xdd) + pr.joint_inertia * qdd, rel=1e-12)


def test_full_model_reduces_to_eq3_without_gravity_and_friction(robot):
    bare = robot.with_params(gravity=0.0, viscous_friction=0.0, dry_friction=0.0)
    x = robot.workspace.sample(1, np.random.default_rng(8))[0]
    xd = np.array([0.3, -0.2, 0.4])
    tau = np.linspace(-5.0, 5.0, robot.n_joints)
    assert bare.forward_dynamics_lumped(x, xd, tau) == pytest.approx(robot.forward_dynamics(x, xd, tau), rel=1e-12)
    # and the full model does differ (gravity, friction)
    assert np.linalg.norm(robot.forward_dynamics_lumped(x, xd, tau) - robot.forward_dynamics(x, xd, tau)) > 1.0


def test_gravity_is_gradient_of_potential(robot):
    """F_g = M_tot g e_z + J_m^T G_q is dV/dx with V = M_tot g z + sum (c_a M_arm + M_f/2) g z_elbow."""
    pr = robot.params
    k_arm = pr.arm_com_ratio * pr.arm_mass + 0.5 * pr.forearm_mass

    def V(x):
        q = robot.inverse_kinematics(x)
        return pr.moving_mass * pr.gravity * x[2] + np.sum(k_arm * pr.gravity * (-pr.arm_length * np.sin(q)))

    h = 1e-6
    for x in robot.workspace.sample(10, np.random.default_rng(9)):
        grad = np.array([(V(x + h * e) - V(x - h * e)) / (2 * h) for e in np.eye(3)])
        assert rel_err(robot.gravity_force(x), grad) < 1e-6
        # holding still: the full inverse dynamics at rest gives torques whose J_m^T is F_g,
        # and under them the plant stays at rest
        tau = robot.inverse_dynamics_lumped(x, np.zeros(3), np.zeros(3))
        assert rel_err(robot.inverse_jacobian(x).T @ tau, robot.gravity_force(x)) < 1e-10
        assert np.max(np.abs(robot.forward_dynamics_lumped(x, np.zeros(3), tau))) < 1e-9
    # with no torque the plate falls
    assert robot.forward_dynamics_lumped(x, np.zeros(3), np.zeros(robot.n_joints))[2] < -1.0


def test_friction_torque(r4):
    pr = r4.params
    qd = np.array([-10.0, -1e-4, 0.0, 10.0])
    f = r4.friction_torque(qd)
    assert f == pytest.approx(-r4.friction_torque(-qd))
    assert f[3] == pytest.approx(pr.viscous_friction * 10.0 + pr.dry_friction, rel=1e-9)
    assert f[2] == 0.0 and abs(f[1]) < 0.01 * pr.dry_friction


def test_state_derivative_kernel(r4):
    x = np.array([0.05, 0.1, -0.56])
    xd = np.array([0.5, 0.0, -1.0])
    tau = np.array([3.0, -2.0, 1.0, 0.5])
    ds = np.empty(6)
    for full, fd in ((False, r4.forward_dynamics), (True, r4.forward_dynamics_lumped)):
        assert state_derivative_kernel(r4.p, np.concatenate([x, xd]), tau, full, ds) == OK
        assert ds[:3] == pytest.approx(xd) and ds[3:] == pytest.approx(fd(x, xd, tau), rel=1e-12)


@pytest.mark.parametrize("name", ["r4", "delta"])
def test_power_balance(name):
    """q'^T Gamma = dT/dt on the frictionless, gravity-free model (eq. 3): RK4 over 1 s from rest at the
    cylinder centre (Delta: its cycle height) under a random smooth torque; the work equals Delta T."""
    robot = R4() if name == "r4" else Delta()
    x0 = CYL_CENTRE if name == "r4" else np.array([0.0, 0.0, DELTA_CYCLE_Z + 0.0125])
    rng = np.random.default_rng(10)
    n = robot.n_joints
    amp = rng.uniform(-1.0, 1.0, (3, n)) * (1.0 if name == "r4" else 5.0)  # N.m
    freq = rng.uniform(2.0, 6.0, (3, n))  # Hz

    def tau(t):  # cosines: the velocity they give has no mean, the robot oscillates without drifting away
        return np.sum(amp * np.cos(2 * np.pi * freq * t), axis=0)

    p = robot.p
    ds = np.empty(6)

    def f(t, y):  # y = (x, x', work)
        tq = tau(t)
        assert state_derivative_kernel(p, y[:6], tq, False, ds) == OK
        power = robot.inverse_jacobian(y[:3]) @ y[3:6] @ tq
        return np.concatenate([ds, [power]])

    y = np.concatenate([x0, np.zeros(3), [0.0]])
    dt = 2e-4
    t = 0.0
    max_dev = 0.0
    for _ in range(int(round(1.0 / dt))):
        k1 = f(t, y)
        k2 = f(t + dt / 2, y + dt / 2 * k1)
        k3 = f(t + dt / 2, y + dt / 2 * k2)
        k4 = f(t + dt, y + dt * k3)
        y = y + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        t += dt
        max_dev = max(max_dev, np.linalg.norm(y[:3] - x0))
    assert robot.workspace.contains(y[:3]) and max_dev < 0.15, max_dev
    dT = robot.kinetic_energy(y[:3], y[3:6]) - 0.0
    assert dT > 1e-3  # the test moves the robot
    assert abs(y[6] - dT) < 1e-6 * dT


# -- workspace ------------------------------------------------------------------


def test_r4_workspace_contains_cylinder(r4):
    ws = r4.workspace
    X = cylinder_grid(CYL_RADIUS, CYL_ZMIN, CYL_ZMAX, 25)  # axis, 24 rings incl. the rim, 100 angles, 25 heights
    assert len(X) > 50000
    cond = ws.conditioning_map(X)
    assert np.all(cond >= ws.min_conditioning), X[np.argmin(cond)]
    worst, where = worst_conditioning_over_cylinder(r4, CYL_RADIUS, CYL_ZMIN, CYL_ZMAX, 25, return_point=True)
    assert worst == pytest.approx(cond.min())
    assert worst > 0.6  # the chosen geometry's value (~0.675) with a margin
    # the rim really is on the boundary of the grid
    assert np.max(np.hypot(X[:, 0], X[:, 1])) == pytest.approx(CYL_RADIUS)
    assert ws.contains(CYL_CENTRE) and ws.check(CYL_CENTRE).shape == (4,)
    # a larger cylinder is not (everywhere) well conditioned: the check can fail
    assert worst_conditioning_over_cylinder(r4, 0.6, CYL_ZMIN, CYL_ZMAX, 10) < ws.min_conditioning


def test_delta_workspace_contains_pick_and_place_cycle(delta):
    """The standard 25/305/25 mm cycle, at its chosen height, in every horizontal direction."""
    ws = delta.workspace
    pts = []
    for th in np.linspace(0, np.pi, 25):
        u = np.array([np.cos(th), np.sin(th), 0.0])
        for s in np.linspace(-0.1525, 0.1525, 61):
            pts.append(s * u + [0, 0, DELTA_CYCLE_Z + 0.025])
        for hgt in np.linspace(0.0, 0.025, 11):
            pts.append(-0.1525 * u + [0, 0, DELTA_CYCLE_Z + hgt])
            pts.append(0.1525 * u + [0, 0, DELTA_CYCLE_Z + hgt])
    assert np.all(ws.conditioning_map(np.array(pts)) >= ws.min_conditioning)


def test_sample_is_inside(robot):
    X = robot.workspace.sample(50, np.random.default_rng(11))
    assert X.shape == (50, 3) and all(robot.workspace.contains(x) for x in X)
    assert np.all(X[:, 2] < 0.0)


# -- torque requirements (eq. 5) ------------------------------------------------


def vertical_sine_peak_torque(robot, zc, amplitude=0.05, accel=1000.0, n=400):
    w = math.sqrt(accel / amplitude)  # 141 rad/s = 22.5 Hz for 5 cm and 100 G
    peak = 0.0
    for t in np.linspace(0.0, 2 * math.pi / w, n, endpoint=False):
        x = np.array([0.0, 0.0, zc + amplitude * math.sin(w * t)])
        xd = np.array([0.0, 0.0, amplitude * w * math.cos(w * t)])
        xdd = np.array([0.0, 0.0, -accel * math.sin(w * t)])
        assert robot.workspace.contains(x)
        peak = max(peak, np.max(np.abs(robot.inverse_dynamics(x, xd, xdd))))
    return peak


def pick_and_place_peak_torque(robot, g_level, n=40):
    """Straight cycloidal moves (peak acceleration g_level G) between all corners of the box
    X, Y in [-0.1, 0.1] m, Z in [-0.55, -0.53] m (the region of the paper's Fig. 11-12)."""
    corners = [np.array([sx * 0.1, sy * 0.1, z]) for sx in (-1, 1) for sy in (-1, 1) for z in (-0.55, -0.53)]
    a_max = g_level * 9.81
    peak = 0.0
    for a in corners:
        for b in corners:
            D = np.linalg.norm(b - a)
            if D == 0.0:
                continue
            u = (b - a) / D
            T = math.sqrt(2 * math.pi * D / a_max)
            for s in np.linspace(0.0, 1.0, n):
                pos = D * (s - math.sin(2 * math.pi * s) / (2 * math.pi))
                vel = D / T * (1 - math.cos(2 * math.pi * s))
                acc = a_max * math.sin(2 * math.pi * s)
                x = a + pos * u
                assert robot.workspace.contains(x)
                peak = max(peak, np.max(np.abs(robot.inverse_dynamics(x, vel * u, acc * u))))
    return peak


@pytest.mark.parametrize("zc", [-0.55, -0.54])
def test_r4_100g_vertical_within_torque_limit(r4, zc):
    peak = vertical_sine_peak_torque(r4, zc)
    assert 50.0 < peak < TORQUE_LIMIT  # not trivially small either


def test_r4_30g_pick_and_place_far_from_limit(r4):
    peak30 = pick_and_place_peak_torque(r4, 30.0)
    assert 10.0 < peak30 < 60.0
    assert pick_and_place_peak_torque(r4, 20.0, n=20) < peak30


def test_r4_torque_scales_with_payload(r4):
    heavy = r4.with_params(payload_mass=0.2)
    assert vertical_sine_peak_torque(heavy, -0.55, n=100) > vertical_sine_peak_torque(r4, -0.55, n=100)
