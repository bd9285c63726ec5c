"""3D trajectories: the R4 pick-and-place (Figs 11-12), the 100 G vertical oscillation (Figs 18-19), the
Delta's Adept cycle, and the compiled joint references of the Delta family."""

import math

import numpy as np
import pytest

from pkmlab.errors import SingularityError, WorkspaceError
from pkmlab.robots.delta_family import DELTA_PICK_PLACE_Z, Delta, R4
from pkmlab.trajectories import (
    CartesianTrajectory,
    Cycloidal,
    Segment,
    VerticalOscillation,
    delta_adept_cycle,
    joint_reference,
    r4_pick_and_place,
    vertical_100g,
)

G = 9.81
TS = 1e-4  # the R4 controllers' 10 kHz


@pytest.fixture(scope="module")
def r4():
    return R4()


@pytest.fixture(scope="module")
def pp20():
    return r4_pick_and_place(20.0)


@pytest.fixture(scope="module")
def ref20(r4, pp20):
    t = np.arange(0.0, pp20.trajectory.duration + TS / 2, TS)
    return joint_reference(r4, pp20.trajectory, t)


@pytest.fixture(scope="module")
def v100():
    return vertical_100g()


def grid(traj, dt):
    return np.arange(0.0, traj.duration + dt / 2, dt)


# -- R4 pick-and-place ----------------------------------------------------------


@pytest.mark.parametrize("g", [20.0, 30.0])
def test_r4_peak_acceleration_is_requested_for_every_move(g):
    pp = r4_pick_and_place(g)
    assert pp.trajectory.peak_acceleration(1e-5) / (g * G) == pytest.approx(1.0, rel=1e-6)
    moves = [s for s in pp.trajectory.segments[:8] if not np.array_equal(s.start, s.end)]
    assert len(moves) == 4
    for m in moves:  # each move on its own reaches the target (same peak, not just the worst one)
        assert CartesianTrajectory((m,)).peak_acceleration(1e-6) / (g * G) == pytest.approx(1.0, rel=1e-6)


@pytest.mark.parametrize("g, expected, tol", [(20.0, 0.40, 0.05), (30.0, 0.35, 0.04)])
def test_r4_cycle_time_is_the_papers(g, expected, tol):
    pp = r4_pick_and_place(g, n_cycles=2)
    assert pp.cycle_time == pytest.approx(expected, abs=tol)
    assert pp.trajectory.duration == pytest.approx(2 * pp.cycle_time, rel=1e-12)
    assert pp.n_cycles == 2


def test_r4_geometry_rest_and_dwells(pp20):
    tr = pp20.trajectory
    t = grid(tr, 1e-5)
    x, xd, xdd = tr.sample(t)
    for j in (0, 1):
        assert x[:, j].min() == pytest.approx(-0.10, abs=1e-12) and x[:, j].max() == pytest.approx(0.10, abs=1e-12)
    assert x[:, 2].min() == pytest.approx(-0.55, abs=1e-12) and x[:, 2].max() == pytest.approx(-0.53, abs=1e-8)
    # PICK 1 -> PLACE 1 -> PICK 2 -> PLACE 2 -> PICK 1
    ends = [s.end for s in tr.segments[:8:2]]
    assert np.allclose(ends, [[0.1, 0.1, -0.55], [0.1, -0.1, -0.55], [-0.1, 0.1, -0.55], [-0.1, -0.1, -0.55]])
    assert np.allclose(tr.segments[0].start, [-0.1, -0.1, -0.55])
    # at rest at both ends, and still during the dwells
    assert np.abs(xd[[0, -1]]).max() < 1e-12 and np.abs(xdd[[0, -1]]).max() < 1e-12
    assert len(pp20.stop_windows) == 8
    assert all(b - a == pytest.approx(0.010) for a, b in pp20.stop_windows)
    m = pp20.stop_mask(t)
    assert m.sum() == pytest.approx(8 * 0.010 / 1e-5, abs=8)  # 8 dwells of 10 ms
    assert np.abs(xd[m]).max() < 1e-12


def test_r4_path_in_workspace(r4):
    ws = r4.workspace
    for g in (20.0, 30.0):
        tr = r4_pick_and_place(g, 1).trajectory  # the path does not depend on g
        x = tr.sample(grid(tr, 1e-4))[0]
        assert np.all(ws.conditioning_map(x) >= ws.min_conditioning)


@pytest.mark.parametrize("kwargs, match", [
    ({"peak_acceleration_g": 0.0}, "peak_acceleration_g"),
    ({"n_cycles": 0}, "n_cycles"),
    ({"n_cycles": 1.5}, "n_cycles"),
    ({"half_side": -0.1}, "half_side"),
    ({"lift": -0.01}, "lift"),
    ({"dwell": 0.0}, "dwell"),
    ({"z": math.nan}, "z must be finite"),
])
def test_r4_pick_and_place_validates(kwargs, match):
    with pytest.raises(ValueError, match=match):
        r4_pick_and_place(**kwargs)


def test_other_law_also_exact():
    pp = r4_pick_and_place(20.0, 1, law=Cycloidal())
    assert pp.trajectory.peak_acceleration(1e-5) / (20 * G) == pytest.approx(1.0, rel=1e-6)


# -- Delta Adept cycle ------------------------------------------------------------


def test_delta_adept_cycle():
    delta = Delta()
    pp = delta_adept_cycle()
    tr = pp.trajectory
    t = grid(tr, 1e-5)
    x, xd, _ = tr.sample(t)
    assert tr.peak_acceleration(1e-5) / (10 * G) == pytest.approx(1.0, rel=1e-6)
    assert x[:, 0].min() == pytest.approx(-0.1525) and x[:, 0].max() == pytest.approx(0.1525)
    assert np.abs(x[:, 1]).max() == 0.0
    assert x[:, 2].min() == pytest.approx(DELTA_PICK_PLACE_Z) and x[:, 2].max() == pytest.approx(
        DELTA_PICK_PLACE_Z + 0.025, abs=1e-8)
    ws = delta.workspace
    assert np.all(ws.conditioning_map(x[::10]) >= ws.min_conditioning)
    assert len(pp.stop_windows) == 4 and np.abs(xd[pp.stop_mask(t)]).max() < 1e-12
    with pytest.raises(ValueError, match="span"):
        delta_adept_cycle(span=0.0)
    # joint references through the compiled path, for n = 3
    ref = joint_reference(delta, tr, t[::10])
    k = len(ref) // 3
    assert np.allclose(ref.q[k], delta.inverse_kinematics(ref.x[k]), rtol=0, atol=1e-12)


# -- 100 G vertical oscillation -------------------------------------------------------


def test_100g_profile(v100):
    target = 100 * G
    T = v100.duration
    assert T == pytest.approx(20.0, abs=0.03)  # rounded to an odd number of carrier half-periods
    assert v100.frequency == pytest.approx(22.29, abs=0.01)  # the paper: "about 22.5 Hz"
    assert v100.dim == 3
    t = T / 2 + np.arange(-50000, 50001) * 1e-5  # 1 s around the envelope's peak
    x, _, xdd = v100.sample(t)
    assert np.max(np.abs(xdd[:, 2])) / target == pytest.approx(1.0, rel=1e-6)
    assert (x[:, 2].max() - x[:, 2].min()) == pytest.approx(0.10, rel=1e-6)
    assert np.all(x[:, :2] == 0.0) and np.all(xdd[:, :2] == 0.0)
    # the whole 20 s on a 1e-5 s grid (2M samples): the peak is the middle's
    assert v100.peak_acceleration(1e-5) / target == pytest.approx(1.0, rel=1e-6)


def test_100g_starts_and_ends_at_rest(v100):
    x, xd, xdd = v100.sample(np.array([-0.1, 0.0, v100.duration, v100.duration + 0.1]))
    assert np.allclose(x, [0.0, 0.0, -0.55], rtol=0, atol=1e-15)
    assert np.abs(xd).max() < 1e-12 and np.abs(xdd).max() < 1e-12


@pytest.mark.parametrize("t0", [0.05, 5.0, 10.0, 19.9])
def test_100g_derivatives_are_exact(v100, t0):
    h = 1e-6
    t = t0 + np.linspace(0.0, 0.05, 501)
    xp, xdp, _ = v100.sample(t + h)
    xm, xdm, _ = v100.sample(t - h)
    _, xd, xdd = v100.sample(t)
    scale_v = max(np.abs(xd).max(), 1e-3)
    scale_a = max(np.abs(xdd).max(), 1e-1)
    assert np.allclose((xp - xm) / (2 * h), xd, rtol=0, atol=1e-6 * scale_v)
    assert np.allclose((xdp - xdm) / (2 * h), xdd, rtol=0, atol=1e-6 * scale_a)


def test_vertical_oscillation_validates():
    with pytest.raises(ValueError, match="amplitude"):
        VerticalOscillation((0, 0, -0.55), 0.0, 20.0, 140.0)
    with pytest.raises(ValueError, match="centre"):
        VerticalOscillation((0, 0), 0.05, 20.0, 140.0)
    with pytest.raises(ValueError, match="carrier periods"):
        vertical_100g(duration=0.1)


# -- compiled joint references ----------------------------------------------------------


class _PerSample:
    """R4 without ``joint_motion``: forces joint_reference's per-sample path."""

    def __init__(self, robot):
        self._r = robot

    def __getattr__(self, name):
        if name == "joint_motion":
            raise AttributeError(name)
        return getattr(self._r, name)


def test_joint_motion_equals_per_sample_path(r4, pp20, ref20):
    t = ref20.t[::37]
    slow = joint_reference(_PerSample(r4), pp20.trajectory, t)
    fast = joint_reference(r4, pp20.trajectory, t)
    for a, b in ((fast.q, slow.q), (fast.qd, slow.qd), (fast.qdd, slow.qdd)):
        assert np.allclose(a, b, rtol=1e-12, atol=1e-12 * np.abs(b).max())
    for k in (0, len(ref20) // 5, len(ref20) // 2, 3 * len(ref20) // 4):
        x, xd, xdd = ref20.x[k], ref20.xd[k], ref20.xdd[k]
        Jm = r4.inverse_jacobian(x)
        qdd = Jm @ xdd + r4.inverse_jacobian_derivative(x, xd) @ xd
        assert np.allclose(ref20.q[k], r4.inverse_kinematics(x), rtol=0, atol=1e-12)
        assert np.allclose(ref20.qd[k], Jm @ xd, rtol=1e-12, atol=1e-12)
        assert np.allclose(ref20.qdd[k], qdd, rtol=1e-12, atol=1e-12 * max(1.0, np.abs(qdd).max()))


def test_joint_reference_consistent_with_finite_differences(ref20):
    qd_fd = np.gradient(ref20.q, TS, axis=0)
    qdd_fd = np.gradient(ref20.qd, TS, axis=0)
    assert np.allclose(qd_fd[2:-2], ref20.qd[2:-2], rtol=0, atol=1e-3 * np.abs(ref20.qd).max())
    assert np.allclose(qdd_fd[2:-2], ref20.qdd[2:-2], rtol=0, atol=1e-2 * np.abs(ref20.qdd).max())
    assert np.abs(ref20.qd[[0, -1]]).max() < 1e-12


def test_joint_reference_names_time_of_leaving_the_workspace(r4):
    leave = CartesianTrajectory((Segment(np.array([0.0, 0.0, -0.55]), np.array([0.8, 0.0, -0.55]), 0.5),))
    t = np.arange(0.0, 0.5 + TS / 2, TS)
    x = leave.sample(t)[0]
    ws = r4.workspace
    k = int(np.argmax(ws.conditioning_map(x) < ws.min_conditioning))
    assert k > 0
    with pytest.raises(WorkspaceError, match=rf"t = {t[k]:.4f} s, point \({x[k, 0]:.4f}, "):
        joint_reference(r4, leave, t)


def test_joint_motion_errors(r4):
    X = np.array([[0.0, 0.0, -0.54], [0.0, 0.0, -0.54], [2.0, 0.0, -0.54]])
    Z = np.zeros_like(X)
    with pytest.raises(WorkspaceError, match="at sample 2.*unreachable"):
        r4.joint_motion(X, Z, Z)
    with pytest.raises(SingularityError, match="at sample 0.*too close to a singularity"):
        r4.joint_motion(X, Z, Z, min_conditioning=0.999)
    X[1, 2] = np.nan
    with pytest.raises(WorkspaceError, match="at sample 1.*not a finite point"):
        r4.joint_motion(X, Z, Z)
    with pytest.raises(ValueError, match="Xd must be N x 3"):
        r4.joint_motion(X, Z[:2], Z)


def test_100g_joint_reference_in_r4_workspace(r4, v100):
    # 1 kHz here to stay fast (the 10 kHz reference takes ~0.25 s); z spans -0.60 .. -0.50 m
    t = np.arange(0.0, v100.duration, 1e-3)
    ref = joint_reference(r4, v100, t)
    assert ref.x[:, 2].min() == pytest.approx(-0.60, abs=1e-3) and ref.x[:, 2].max() == pytest.approx(-0.50, abs=1e-3)
    assert np.all(np.isfinite(ref.qdd)) and np.abs(ref.qd[0]).max() < 1e-12
