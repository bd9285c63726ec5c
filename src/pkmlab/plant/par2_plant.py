"""The simulated PAR2: the full model (1) with friction, gravity, payload, actuators and encoders."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..robots.par2 import OK, Par2, _fk, _forward_dynamics, _jacobian, _jacobian_dot
from .base import PLANT_OK, PlantState
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from .integrate import axpy, rk4_combine

# state y = [q1, q2, q1', q2', tau1, tau2, work]


@njit(cache=True)
def par2_derivative(p, mode, y, tau, dy):
    """dy = f(y) for y = [q, q', tau, work] with the motor torque tau given (the current loop is
    integrated exactly, see par2_advance)."""
    qdd = np.empty(2)
    st = _forward_dynamics(p, y[0:2], y[2:4], tau, mode, qdd)
    if st != OK:
        return st
    dy[0] = y[2]
    dy[1] = y[3]
    dy[2] = qdd[0]
    dy[3] = qdd[1]
    dy[4] = 0.0
    dy[5] = 0.0
    dy[6] = tau[0] * y[2] + tau[1] * y[3]  # power of the motor torques
    return OK


@njit(cache=True)
def _motor_torque(u, tau0, tc, t, out):
    """First-order current loop under a held command: tau(t) = u + (tau0 - u) exp(-t / tc), exact."""
    f = math.exp(-t / tc) if tc > 0.0 else 0.0
    for i in range(u.shape[0]):
        out[i] = u[i] + (tau0[i] - u[i]) * f


@njit(cache=True)
def par2_advance(p, mode, y, u, tc, dt, nsub, k1, k2, k3, k4, yt):
    """nsub RK4 sub-steps of dt with the command u held; returns the first non-OK status.

    The motor torque follows its closed form at every RK4 stage time, so the only
    integration error is RK4's on the mechanics."""
    tau0 = y[4:6].copy()
    tau = np.empty(2)
    t = 0.0
    for _ in range(nsub):
        _motor_torque(u, tau0, tc, t, tau)
        st = par2_derivative(p, mode, y, tau, k1)
        if st != OK:
            return st
        axpy(y, 0.5 * dt, k1, yt)
        _motor_torque(u, tau0, tc, t + 0.5 * dt, tau)
        st = par2_derivative(p, mode, yt, tau, k2)
        if st != OK:
            return st
        axpy(y, 0.5 * dt, k2, yt)
        st = par2_derivative(p, mode, yt, tau, k3)
        if st != OK:
            return st
        axpy(y, dt, k3, yt)
        _motor_torque(u, tau0, tc, t + dt, tau)
        st = par2_derivative(p, mode, yt, tau, k4)
        if st != OK:
            return st
        st = rk4_combine(y, dt, k1, k2, k3, k4)
        if st != OK:
            return st
        t += dt
        y[4] = tau[0]
        y[5] = tau[1]
    return OK


@njit(cache=True)
def par2_outputs(p, mode, y, x_out, xdd_out):
    """Plate position and acceleration x'' = J q'' + J' q' at state y."""
    st = _fk(p, y[0:2], mode, x_out)
    if st != OK:
        return st
    J = np.empty((2, 2))
    st = _jacobian(p, y[0:2], x_out, J)
    if st != OK:
        return st
    Jd = np.empty((2, 2))
    _jacobian_dot(p, y[0:2], y[2:4], x_out, J, Jd)
    qdd = np.empty(2)
    _forward_dynamics(p, y[0:2], y[2:4], y[4:6], mode, qdd)
    for i in range(2):
        xdd_out[i] = J[i, 0] * qdd[0] + J[i, 1] * qdd[1] + Jd[i, 0] * y[2] + Jd[i, 1] * y[3]
    return OK


@dataclass
class Par2Plant:
    """PAR2 as the controller meets it: torque commands in, quantised encoder angles out.

    The true robot (``robot``, payload included) is integrated by RK4 with ``substeps``
    sub-steps per control period Ts (zero-order hold of the command). Between controller and
    robot: one sample of delay, saturation at the torque limit, a first-order current loop
    (``ActuatorParams``). Encoders are quantised (``EncoderParams``); there is no velocity sensor.
    """

    robot: Par2
    Ts: float = 0.5e-3
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    seed: int = 0

    def __post_init__(self):
        check_timing(self.Ts, self.substeps)
        self.n_joints = 2
        self.n_dof = 2
        self._p = self.robot.p
        self._mode = float(self.robot.params.assembly_mode)
        self._scratch = [np.empty(7) for _ in range(5)]
        self._q_meas = np.empty(2)
        self._x = np.empty(2)
        self._xdd = np.empty(2)
        self.reset(np.zeros(2))

    @property
    def torque_limit(self) -> float:
        return self.actuator.torque_limit

    @property
    def saturated(self) -> bool:
        """Whether a command reached the torque limit since reset."""
        return self.drives.saturated

    def reset(self, q0, qd0=None) -> None:
        self.t = 0.0
        self.rng = np.random.default_rng(self.seed)
        self.y = np.zeros(7)
        self.y[0:2] = q0
        if qd0 is not None:
            self.y[2:4] = qd0
        # start in equilibrium: the drives already hold the robot against gravity
        self.y[4:6] = self.robot.gravity_torque(self.y[0:2])
        self.drives = Drives(self.actuator, self.y[4:6])
        self.status = par2_outputs(self._p, self._mode, self.y, self._x, self._xdd)

    def measure(self) -> np.ndarray:
        return read_encoders(self.encoder, self.y[0:2], self.rng, self._q_meas)

    def step(self, u) -> int:
        cmd = self.drives.command(u)
        tc = self.actuator.current_loop_time_constant
        k1, k2, k3, k4, yt = self._scratch
        st = par2_advance(self._p, self._mode, self.y, cmd, tc, self.Ts / self.substeps,
                      self.substeps, k1, k2, k3, k4, yt)
        self.t += self.Ts
        if st == PLANT_OK:
            st = par2_outputs(self._p, self._mode, self.y, self._x, self._xdd)
        self.status = st
        return st

    def true_state(self) -> PlantState:
        y = self.y
        return PlantState(y[0:2].copy(), y[2:4].copy(), y[4:6].copy(), self._x.copy(), self._xdd.copy(), float(y[6]))
