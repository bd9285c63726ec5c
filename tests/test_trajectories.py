"""Motion laws and the PAR2 pick-and-place: peak acceleration, dwells, consistent joint references."""

import numpy as np
import pytest

from pkmlab.robots import Par2
from pkmlab.trajectories import Cycloidal, DoubleS, Polynomial7, joint_reference, par2_pick_and_place

TS = 0.5e-3


@pytest.mark.parametrize("law", [DoubleS(0.5), DoubleS(1.0), Cycloidal(), Polynomial7()])
def test_motion_laws_rest_to_rest(law):
    u = np.linspace(0, 1, 20001)
    assert law(0.0) == pytest.approx(0.0, abs=1e-12) and law(1.0) == pytest.approx(1.0, abs=1e-12)
    for order in (1, 2):
        assert law(np.array([0.0, 1.0]), order) == pytest.approx([0.0, 0.0], abs=1e-9)
    # derivatives are derivatives
    s, sd, sdd = law(u, 0), law(u, 1), law(u, 2)
    assert np.allclose(np.gradient(s, u), sd, atol=1e-3)
    assert np.allclose(np.gradient(sd, u)[5:-5], sdd[5:-5], atol=5e-3 * np.max(np.abs(sdd)))


@pytest.fixture(scope="module")
def cycle():
    pp = par2_pick_and_place(20.0, 3)
    t = np.arange(0, pp.trajectory.duration + TS / 2, TS)
    return pp, joint_reference(Par2(), pp.trajectory, t)


def test_peak_acceleration_on_samples_is_requested(cycle):
    pp, ref = cycle
    assert np.max(np.linalg.norm(ref.xdd, axis=1)) / 9.81 == pytest.approx(20.0, rel=2e-3)


@pytest.mark.parametrize("g", [10.0, 30.0])
def test_scaling_to_other_accelerations(g):
    pp = par2_pick_and_place(g, 1)
    t = np.arange(0, pp.trajectory.duration, TS)
    xdd = pp.trajectory.sample(t)[2]
    assert np.max(np.linalg.norm(xdd, axis=1)) / 9.81 == pytest.approx(g, rel=2e-3)


def test_robot_stands_still_in_stop_windows(cycle):
    pp, ref = cycle
    m = pp.stop_mask(ref.t)
    assert m.sum() > 0.2 * m.size
    assert np.max(np.abs(ref.xd[m])) < 1e-12 and np.max(np.abs(ref.qd[m])) < 1e-9
    assert pp.stop_windows[:2] == ((0.125, 0.175), (0.325, 0.375))


def test_joint_references_are_consistent(cycle):
    _, ref = cycle
    r = Par2()
    for k in range(0, len(ref), 97):
        assert np.allclose(r.forward_kinematics(ref.q[k]), ref.x[k], atol=1e-9)
        assert np.allclose(r.plate_acceleration(ref.q[k], ref.qd[k], ref.qdd[k]), ref.xdd[k], atol=1e-8)
    # q_d' and q_d'' agree with the numerical derivatives of q_d and q_d'
    assert np.allclose(np.gradient(ref.q, TS, axis=0)[2:-2], ref.qd[2:-2], atol=2e-3 * np.max(np.abs(ref.qd)))
    assert np.allclose(np.gradient(ref.qd, TS, axis=0)[2:-2], ref.qdd[2:-2], atol=2e-2 * np.max(np.abs(ref.qdd)))
