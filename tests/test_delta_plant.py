"""The simulated Delta-family robot: thin-rod dynamics, energy balance, actuators, sensors."""

import numpy as np
import pytest

from pkmlab.plant.delta_plant import DeltaFamilyPlant, plant_acceleration, plant_kinetic_energy
from pkmlab.plant.hardware import ActuatorParams, EncoderParams
from pkmlab.robots import R4, Delta

X0 = {"r4": np.array([0.0, 0.0, -0.54]), "delta": np.array([0.0, 0.0, -0.80])}


def _frictionless(robot):
    return robot.with_params(gravity=0.0, viscous_friction=0.0, dry_friction=0.0)


@pytest.mark.parametrize("make", [R4, Delta], ids=["r4", "delta"])
@pytest.mark.parametrize("lag", [0.0, 0.2e-3])
def test_power_balance_frictionless_gravity_free(make, lag):
    """Work of the motor torques = change of the plant's kinetic energy over 1 s of random torques."""
    robot = _frictionless(make())
    x0 = X0[robot.name]
    plant = DeltaFamilyPlant(robot, actuator=ActuatorParams(torque_limit=1e4, current_loop_time_constant=lag))
    plant.reset_cartesian(x0)
    rng = np.random.default_rng(5)
    H = robot.jacobian_pinv_transpose(x0)
    T_max = 0.0
    u = np.zeros(robot.n_joints)
    for k in range(int(1.0 / plant.Ts)):
        if k % 100 == 0:  # random force every 10 ms plus a spring towards x0, mapped through H
            s = plant.true_state()
            T_max = max(T_max, plant_kinetic_energy(robot, s.x, s.xd))
            u = H @ (rng.normal(0, 20.0, 3) - 2000.0 * (s.x - x0) - 20.0 * s.xd) + rng.normal(0, 2.0, robot.n_joints)
        assert plant.step(u) == 0
    s = plant.true_state()
    dT = plant_kinetic_energy(robot, s.x, s.xd)  # started at rest
    assert T_max > 0.05 and abs(dT) > 0.01  # the run really moved the robot
    assert abs(s.work - dT) / T_max < 1e-6


def test_rod_model_reduces_to_lumped_model_without_forearm_mass():
    """With massless forearms the thin-rod plant equals eq. (3) + friction + gravity exactly."""
    robot = R4().with_params(forearm_mass=0.0)
    rng = np.random.default_rng(1)
    for x in robot.workspace.sample(5, rng):
        xd = rng.normal(0, 2.0, 3)
        tau = rng.normal(0, 20.0, 4)
        assert np.allclose(plant_acceleration(robot, x, xd, tau), robot.forward_dynamics_lumped(x, xd, tau),
                           rtol=1e-12, atol=1e-9)


def test_rods_carry_less_inertia_than_h2():
    """The rods' kinetic energy is (m/12) |v_B - v_C|^2 below H2's lumped halves (never above)."""
    robot = R4()
    rng = np.random.default_rng(2)
    for x in robot.workspace.sample(20, rng):
        xd = rng.normal(0, 1.0, 3)
        T_h2 = robot.kinetic_energy(x, xd)
        T_rod = plant_kinetic_energy(robot, x, xd)
        assert T_rod <= T_h2 + 1e-15
        assert T_rod > 0.9 * T_h2  # a correction, not a different robot


def test_encoders_quantise_the_true_angles():
    robot = R4()
    plant = DeltaFamilyPlant(robot, encoder=EncoderParams(counts_per_rev=2**12))
    plant.reset_cartesian(X0["r4"])
    q = plant.true_state().q
    qm = plant.measure()
    quantum = 2 * np.pi / 2**12
    assert np.all(qm <= q) and np.all(q - qm < quantum)
    assert np.allclose(qm / quantum, np.round(qm / quantum))


def test_starts_holding_against_gravity_and_saturates():
    robot = R4()
    plant = DeltaFamilyPlant(robot, actuator=ActuatorParams(torque_limit=127.0, current_loop_time_constant=0.0))
    plant.reset_cartesian(X0["r4"])
    hold = plant.true_state().tau.copy()
    for _ in range(50):  # holding torque (through the one-sample delay): the plate does not move
        plant.step(hold)
    assert np.linalg.norm(plant.true_state().x - X0["r4"]) < 1e-9
    plant.step(np.full(4, 500.0))
    plant.step(np.zeros(4))
    assert plant.saturated and np.allclose(plant.true_state().tau, 127.0)


@pytest.mark.parametrize("make", [R4, Delta], ids=["r4", "delta"])
def test_plant_joint_angles_are_the_ik_of_the_plate(make):
    """The plant takes q from its legs' tangents (no acos): the IK's angles, to rounding."""
    robot = make()
    plant = DeltaFamilyPlant(robot)
    for x in robot.workspace.sample(50, np.random.default_rng(7)):
        plant.reset_cartesian(x, np.array([0.3, -0.2, 0.5]))
        assert np.allclose(plant.true_state().q, robot.inverse_kinematics(x), rtol=0, atol=1e-14)
        assert np.allclose(plant.true_state().qd, robot.inverse_jacobian(x) @ [0.3, -0.2, 0.5], rtol=1e-12)
