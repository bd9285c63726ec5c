"""PAR2 model: kinematic identities, Jacobians against finite differences, dynamics identities."""

import numpy as np
import pytest

from pkmlab.errors import WorkspaceError
from pkmlab.robots import Par2

ROBOT = Par2()
RNG = np.random.default_rng(1)
XS = ROBOT.workspace.sample(200, RNG)


def test_fk_of_ik_is_identity_on_workspace_samples():
    for x in XS:
        assert np.linalg.norm(ROBOT.forward_kinematics(ROBOT.inverse_kinematics(x)) - x) < 1e-9


def test_ik_of_fk_is_identity():
    for x in XS:
        q = ROBOT.inverse_kinematics(x)
        assert np.linalg.norm(ROBOT.inverse_kinematics(ROBOT.forward_kinematics(q)) - q) < 1e-9


def _knee_signs(robot, x):
    """sign of s_i (arm x rod) per leg: which side of the arm the rod folds to."""
    p = robot.params
    q = robot.inverse_kinematics(x)
    out = []
    for i, s in enumerate((-1.0, 1.0)):
        a = np.array([s * p.base_half_width, 0.0])
        b = a + p.arm_length * np.array([s * np.cos(q[i]), -np.sin(q[i])])
        c = x + np.array([s * p.plate_half_width, 0.0])
        u, r = b - a, c - b
        out.append(np.sign(s * (u[0] * r[1] - u[1] * r[0])))
    return np.array(out)


def test_working_mode_is_explicit_and_consistent():
    signs = np.array([_knee_signs(ROBOT, x) for x in XS])
    assert np.all(signs == signs[0])  # one working mode over the whole workspace
    other = Par2(ROBOT.params.replace(working_mode=(-1, -1), joint_limits=(-np.pi, np.pi)))  # (-1, -1) reaches nothing within the stops
    x = np.array([0.0, -0.7])
    assert np.all(_knee_signs(other, x) == -signs[0])
    assert np.allclose(other.forward_kinematics(other.inverse_kinematics(x)), x, atol=1e-9)


def _rel(a, b):
    return np.linalg.norm(a - b) / max(np.linalg.norm(b), 1e-12)


def test_jacobian_matches_central_differences():
    h = 1e-6
    for x in XS[:50]:
        q = ROBOT.inverse_kinematics(x)
        J = ROBOT.jacobian(q)
        Jfd = np.column_stack([(ROBOT.forward_kinematics(q + h * e) - ROBOT.forward_kinematics(q - h * e)) / (2 * h) for e in np.eye(2)])
        assert _rel(J, Jfd) < 1e-6


def test_jacobian_derivative_matches_central_differences():
    h = 1e-6
    for x in XS[:50]:
        q = ROBOT.inverse_kinematics(x)
        qd = RNG.normal(0, 5, 2)
        Jd = ROBOT.jacobian_derivative(q, qd)
        Jfd = (ROBOT.jacobian(q + h * qd) - ROBOT.jacobian(q - h * qd)) / (2 * h)
        assert _rel(Jd, Jfd) < 1e-6


def test_unreachable_point_raises_naming_it():
    with pytest.raises(WorkspaceError, match=r"0\.0000, -2\.0000"):
        ROBOT.inverse_kinematics(np.array([0.0, -2.0]))
    assert not ROBOT.workspace.contains(np.array([0.0, -2.0]))
    with pytest.raises(WorkspaceError):
        ROBOT.workspace.check(np.array([0.0, 0.05]))


def test_bad_shapes_and_nans_are_rejected():
    with pytest.raises(ValueError):
        ROBOT.inverse_kinematics(np.array([0.0, -0.7, 0.0]))
    with pytest.raises(ValueError, match="non-finite"):
        ROBOT.forward_kinematics(np.array([np.nan, 0.5]))


def test_mass_matrix_symmetric_positive_definite():
    for x in XS:
        D = ROBOT.mass_matrix(ROBOT.inverse_kinematics(x))
        assert np.allclose(D, D.T, atol=1e-14)
        assert np.all(np.linalg.eigvalsh(D) > 0)


def test_inverse_dynamics_inverts_forward_dynamics():
    for x in XS[:50]:
        q = ROBOT.inverse_kinematics(x)
        qd = RNG.normal(0, 5, 2)
        tau = RNG.normal(0, 200, 2)
        qdd = ROBOT.forward_dynamics(q, qd, tau)
        assert np.allclose(ROBOT.inverse_dynamics(q, qd, qdd), tau, rtol=1e-10, atol=1e-9)


def _potential(robot, q):
    p = robot.params
    x = robot.forward_kinematics(q)
    z_arm = -p.arm_length * np.sin(q)
    return p.gravity * (np.sum(p.arm_mass * p.arm_com_ratio * z_arm + 0.5 * p.rod_mass * z_arm) + p.carried_mass * x[1])


def test_gravity_torque_is_gradient_of_potential_energy():
    h = 1e-6
    for x in XS[:30]:
        q = ROBOT.inverse_kinematics(x)
        G = ROBOT.gravity_torque(q)
        Gfd = np.array([(_potential(ROBOT, q + h * e) - _potential(ROBOT, q - h * e)) / (2 * h) for e in np.eye(2)])
        assert _rel(G, Gfd) < 1e-6


def test_plate_acceleration_is_second_derivative_of_fk():
    q0 = ROBOT.inverse_kinematics(XS[0])
    qd, qdd = np.array([3.0, -2.0]), np.array([100.0, 50.0])
    h = 1e-4
    x = lambda t: ROBOT.forward_kinematics(q0 + qd * t + 0.5 * qdd * t**2)  # noqa: E731
    fd = (x(h) - 2 * x(0) + x(-h)) / h**2
    assert _rel(ROBOT.plate_acceleration(q0, qd, qdd), fd) < 1e-5


def _sample_by_sample(robot, X, Xd, Xdd):
    """The joint motion as ``Par2``'s one-point methods give it, and the first sample ``contains`` refuses."""
    ws = robot.workspace
    Q, Qd, Qdd = (np.empty_like(X) for _ in range(3))
    for k in range(len(X)):
        if not ws.contains(X[k]):
            return k, None
        Q[k] = robot.inverse_kinematics(X[k])
        J = robot.jacobian(Q[k])
        Qd[k] = np.linalg.solve(J, Xd[k])
        Qdd[k] = np.linalg.solve(J, Xdd[k] - robot.jacobian_derivative(Q[k], Qd[k]) @ Qd[k])
    return -1, (Q, Qd, Qdd)


def test_joint_motion_is_the_one_point_methods_bit_for_bit_and_refuses_the_same_first_sample():
    robot = Par2()
    rng = np.random.default_rng(3)
    X = robot.workspace.sample(200, rng)
    Xd, Xdd = rng.normal(0, 2.0, X.shape), rng.normal(0, 200.0, X.shape)
    bad, want = _sample_by_sample(robot, X, Xd, Xdd)
    assert bad == -1
    for a, b in zip(robot.joint_motion(X, Xd, Xdd), want):
        assert np.array_equal(a, b)
    # one point outside in each way contains() knows: unreachable, beyond a joint limit, near a singularity
    box = rng.uniform([-0.6, -1.35], [0.6, -0.25], (4000, 2))
    outside = [x for x in box if not robot.workspace.contains(x)]
    assert len(outside) > 100
    for x in outside[:40] + [np.array([np.nan, -0.7])]:
        Y = X.copy()
        Y[57] = x
        if np.all(np.isfinite(x)):  # (the one-point methods refuse a NaN point with a ValueError)
            assert _sample_by_sample(robot, Y, Xd, Xdd)[0] == 57
        with pytest.raises(WorkspaceError, match=r"leaves the workspace at t = 0\.0570 s, point \("):
            robot.joint_motion(Y, Xd, Xdd, t=np.arange(len(Y)) * 1e-3)
