"""The simulated PAR2: energy balance, actuators, sensors."""

import numpy as np
import pytest

from pkmlab.plant.hardware import ActuatorParams, EncoderParams
from pkmlab.plant.par2_plant import Par2Plant
from pkmlab.robots import Par2


@pytest.mark.parametrize("lag", [0.0, 0.2e-3])
def test_energy_balance_frictionless_gravity_free(lag):
    """Work of the motor torques = change of kinetic energy, 1 s of random torques, 4 RK4 sub-steps."""
    robot = Par2(Par2().params.replace(gravity=0.0, viscous_friction=0.0, dry_friction=0.0))
    plant = Par2Plant(robot, actuator=ActuatorParams(current_loop_time_constant=lag), substeps=4)
    q0 = robot.inverse_kinematics(np.array([0.0, -0.7]))
    plant.reset(q0)
    rng = np.random.default_rng(3)
    T0 = robot.kinetic_energy(plant.true_state().q, plant.true_state().qd)
    n = int(1.0 / plant.Ts)
    u = np.zeros(2)
    T_max = 0.0
    for k in range(n):
        if k % 20 == 0:  # new random torque every 10 ms, with a spring towards q0 to stay in the workspace
            s = plant.true_state()
            u = rng.normal(0, 20.0, 2) - 300.0 * (s.q - q0)
            T_max = max(T_max, robot.kinetic_energy(s.q, s.qd))
        assert plant.step(u) == 0
    s = plant.true_state()
    dT = robot.kinetic_energy(s.q, s.qd) - T0
    assert T_max > 1.0 and abs(dT) > 0.1  # the run really moved the robot
    assert abs(s.work - dT) / abs(dT) < 1e-6


def test_torque_saturation_and_delay():
    robot = Par2()
    plant = Par2Plant(robot, actuator=ActuatorParams(torque_limit=100.0, current_loop_time_constant=0.0, delay_samples=1))
    q0 = robot.inverse_kinematics(np.array([0.0, -0.7]))
    plant.reset(q0)
    g = plant.true_state().tau.copy()
    plant.step(np.array([1000.0, -1000.0]))
    # one sample of delay: the first period still applies the previous (holding) torque
    assert np.allclose(plant.true_state().tau, g)
    plant.step(np.zeros(2))
    assert np.allclose(plant.true_state().tau, [100.0, -100.0])
    assert plant.saturated


def test_current_loop_is_first_order():
    robot = Par2()
    tc = 0.2e-3
    plant = Par2Plant(robot, actuator=ActuatorParams(current_loop_time_constant=tc, delay_samples=0))
    plant.reset(robot.inverse_kinematics(np.array([0.0, -0.7])))
    tau0 = plant.true_state().tau.copy()
    u = tau0 + np.array([50.0, -50.0])
    plant.step(u)
    expected = u + (tau0 - u) * np.exp(-plant.Ts / tc)
    assert np.allclose(plant.true_state().tau, expected, rtol=1e-12)


def test_encoder_quantisation():
    robot = Par2()
    enc = EncoderParams(counts_per_rev=2**10)
    plant = Par2Plant(robot, encoder=enc)
    q0 = robot.inverse_kinematics(np.array([0.05, -0.7]))
    plant.reset(q0)
    qm = plant.measure()
    counts = qm / enc.quantum
    assert np.allclose(counts, np.round(counts), atol=1e-9)
    assert np.all(q0 - qm >= 0) and np.all(q0 - qm < enc.quantum)


def test_needs_a_substep():
    with pytest.raises(ValueError):
        Par2Plant(Par2(), substeps=0)
