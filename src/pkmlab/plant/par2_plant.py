"""The simulated PAR2: the full model (1) with friction, gravity, payload, actuators and encoders (and,
as options, the drive errors and the passive joints' friction: plant/drive_errors.py,
plant/passive_friction.py)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..robots.par2 import OK, Par2, _fk, _forward_dynamics, _jacobian, _jacobian_dot
from .base import PLANT_OK, PlantState
from .delta_plant import DrivenPlant, rk4_advance
from .drive_errors import drive_errors_on, drive_torque, pack, packed_end
from .passive_friction import PassiveFrictionParams, checked, par2_passive_friction, vector_of
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from ..blocks import PlantKind

# state y = [q1, q2, q1', q2', tau1, tau2, work] (+ [loss] with a passive-joint friction); the kernels'
# e = [assembly mode, the drive errors (``drive_errors.pack``, from P2_DRV on), the passive-joint friction
# (``PassiveFrictionParams.vector()``, from ``packed_end(e, P2_DRV, 2)``, if on)]
P2_DRV = 1
R_PF = 4
"""the row of the PAR2 kernels' scratch R (5, 2) that holds the mechanism's torques with the passive
joints' friction torques Q added (plant/passive_friction.py, F5): rigid and elastic plant."""
# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_kinematics.py, "Compiled kernels".


@njit(cache=True, error_model="numpy", inline="always")
def par2_mechanism_derivative(p, mode, src, tq, R, K, o):
    """K[o:o + 4] = (q', q'') at the state src = [q, q', ...] under the joint torques tq (2,) (eq. 1,
    ``par2._forward_dynamics``): the mechanism's part of the rigid and the elastic plant's
    derivatives. R (5, 2): scratch, rows 0, 1, 3 (q, q', q''; rows 2 and R_PF are the callers'). Returns OK or
    the dynamics' status."""
    qv = R[0]
    qdv = R[1]
    qdd = R[3]
    qv[0] = src[0]
    qv[1] = src[1]
    qdv[0] = src[2]
    qdv[1] = src[3]
    st = _forward_dynamics(p, qv, qdv, tq, mode, qdd)
    if st != OK:
        return st
    K[o] = src[2]
    K[o + 1] = src[3]
    K[o + 2] = qdd[0]
    K[o + 3] = qdd[1]
    return OK


@njit(cache=True, inline="always")
def par2_passive_on(e):
    """Whether the rigid PAR2 vector e carries a passive-joint friction after its drive errors."""
    return e.shape[0] > P2_DRV and e.shape[0] > packed_end(e, P2_DRV, 2)


@njit(cache=True, error_model="numpy", inline="always")
def par2_derivative(p, e, src, tau, R, K, o, W):
    """K[o:o + 7] = dy/dt of y = [q, q', tau, work] under the drives' torques tau: (q', q'', 0,
    tau_m^T q') (the current loop is integrated in closed form), tau_m the motors' torques (D1 of
    plant/drive_errors.py: tau itself without drive errors). e = [assembly mode, drive errors (, passive
    friction)]; with a passive-joint friction the mechanism sees tau_m + Q (F5 of
    plant/passive_friction.py), y = [q, q', tau, work, loss] and K[o + 7] = -Q . q' >= 0, the rate of the
    passive joints' dissipated energy. R (5, 2): scratch (``par2_mechanism_derivative``; row 2 holds
    tau_m with drive errors, row R_PF tau_m + Q); W: unused (``rk4_advance``'s signature)."""
    tq = tau
    if e.shape[0] > P2_DRV and drive_errors_on(e, P2_DRV):
        tq = R[2]
        for i in range(2):
            tq[i] = drive_torque(e, P2_DRV, 2, i, tau[i], src[i])  # the motor angle is the joint angle
    passive = par2_passive_on(e)
    tm = tq
    loss = 0.0
    if passive:  # decided at run time, as the Delta plants': one compiled variant serves both
        st, Q0, Q1, power = par2_passive_friction(p, e, packed_end(e, P2_DRV, 2), e[0], src)
        if st != OK:
            return st
        tm = R[R_PF]
        tm[0] = tq[0] + Q0
        tm[1] = tq[1] + Q1
        loss = -power
    st = par2_mechanism_derivative(p, e[0], src, tm, R, K, o)
    if st != OK:
        return st
    K[o + 4] = 0.0
    K[o + 5] = 0.0
    K[o + 6] = tq[0] * src[2] + tq[1] * src[3]  # power of the motor torques
    if passive:
        K[o + 7] = loss
    return OK


@njit(cache=True, error_model="numpy", _nrt=False)
def par2_advance(p, e, y, u, ftab, dt, nsub, K, yt, tau0, tau, R):
    """nsub RK4 sub-steps of dt on y = [q, q', tau, work] (+ [loss] with a passive-joint friction in e:
    m = 8) with the command u held (``rk4_advance``; ftab: ``current_loop_factors``; every stage
    evaluated); returns the first non-OK status. e: ``Par2Plant._e``; K (4 m,): the four stage
    derivatives end to end; yt (m,), tau0, tau (2,), R (5, 2): scratch."""
    return rk4_advance(par2_derivative, p, e, y, u, ftab, dt, nsub, 4, False, K, yt, tau0, tau, R, R)


@njit(cache=True)
def par2_outputs(p, mode, y, x_out, xdd_out):
    """Plate position and acceleration x'' = J q'' + J' q' at state y."""
    return par2_outputs_at(p, mode, y, y[4:6], x_out, xdd_out)


@njit(cache=True)
def par2_outputs_at(p, mode, y, tq, x_out, xdd_out):
    """``par2_outputs`` with the motor torques tq (2,) in place of y's."""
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
    _forward_dynamics(p, y[0:2], y[2:4], tq, mode, qdd)
    for i in range(2):
        xdd_out[i] = J[i, 0] * qdd[0] + J[i, 1] * qdd[1] + Jd[i, 0] * y[2] + Jd[i, 1] * y[3]
    return OK


@njit(cache=True)
def par2_driven_outputs(p, e, y, x_out, xdd_out, tq):
    """``par2_outputs`` under the motor torques of the drive errors in e (from P2_DRV) plus the passive
    joints' friction torques Q if e carries them (tq (2,): scratch): ``par2_outputs`` itself without
    either."""
    drv = e.shape[0] > P2_DRV and drive_errors_on(e, P2_DRV)
    passive = par2_passive_on(e)
    if not (drv or passive):
        return par2_outputs(p, e[0], y, x_out, xdd_out)
    for i in range(2):
        tq[i] = drive_torque(e, P2_DRV, 2, i, y[4 + i], y[i]) if drv else y[4 + i]
    if passive:
        st, Q0, Q1, _ = par2_passive_friction(p, e, packed_end(e, P2_DRV, 2), e[0], y)
        if st != OK:
            return st
        tq[0] += Q0
        tq[1] += Q1
    return par2_outputs_at(p, e[0], y, tq, x_out, xdd_out)


@dataclass
class Par2Plant(DrivenPlant):
    """PAR2 as the controller meets it: torque commands in, quantised encoder angles out.

    The true robot (``robot``, payload included) is integrated by RK4 with ``substeps``
    sub-steps per control period Ts (zero-order hold of the command). Between controller and
    robot: one sample of delay, saturation at the torque limit, a first-order current loop
    (``ActuatorParams``). Encoders are quantised (``EncoderParams``); there is no velocity sensor.
    ``passive_friction``: the friction of the passive joints, elbows and plate (or end) joints
    (plant/passive_friction.py, "The five-bar"; None or all coefficients 0: none, the plant as without
    the option, bit for bit); when active the state carries its dissipated energy as a last entry
    (``passive_loss``).
    """

    robot: Par2
    Ts: float = 0.5e-3
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=ActuatorParams)
    encoder: EncoderParams = field(default_factory=EncoderParams)
    seed: int = 0
    passive_friction: PassiveFrictionParams | None = None

    def __post_init__(self):
        check_timing(self.Ts, self.substeps)
        pf = checked(self, self.passive_friction)
        self.n_joints = 2
        self.n_dof = 2
        self._p = self.robot.p
        self._mode = float(self.robot.params.assembly_mode)
        # + the passive friction, if active, after the drive errors (at packed_end(_e, P2_DRV, 2))
        self._e = np.concatenate([[self._mode], pack(self.actuator.drive_errors, 2), vector_of(pf)])
        self._passive = bool(par2_passive_on(self._e))
        m = 8 if self._passive else 7
        self._tq = np.empty(2)
        self._K = np.empty(4 * m)
        self._scratch = (np.empty(m), np.empty(2), np.empty(2), np.empty((5, 2)))
        self._q_meas = np.empty(2)
        self._x = np.empty(2)
        self._xdd = np.empty(2)
        self.reset(np.zeros(2))

    def reset(self, q0, qd0=None) -> None:
        self.t = 0.0
        self.rng = np.random.default_rng(self.seed)
        self.y = np.zeros(8 if self._passive else 7)
        self.y[0:2] = q0
        if qd0 is not None:
            self.y[2:4] = qd0
        # start in equilibrium: the drives already hold the robot against gravity
        self.y[4:6] = self.robot.gravity_torque(self.y[0:2])
        self.drives = Drives(self.actuator, self.y[4:6])
        self.status = par2_driven_outputs(self._p, self._e, self.y, self._x, self._xdd, self._tq)

    def measure(self) -> np.ndarray:
        return read_encoders(self.encoder, self.y[0:2], self.rng, self._q_meas)

    def step(self, u) -> int:
        cmd = self.drives.command(u)
        st = par2_advance(self._p, self._e, self.y, cmd, self.current_loop_table(), self.Ts / self.substeps,
                          self.substeps, self._K, *self._scratch)
        self.t += self.Ts
        if st == PLANT_OK:
            st = par2_driven_outputs(self._p, self._e, self.y, self._x, self._xdd, self._tq)
        self.status = st
        return st

    def true_state(self) -> PlantState:
        y = self.y
        return PlantState(y[0:2].copy(), y[2:4].copy(), y[4:6].copy(), self._x.copy(), self._xdd.copy(), float(y[6]))

    @property
    def passive_loss(self) -> float:
        """[J] the energy the passive joints' friction has dissipated since reset (0 without it)."""
        return float(self.y[7]) if self._passive else 0.0

    def set_payload(self, kg: float) -> None:
        """From now on the true robot carries ``kg`` [kg] of payload (a pick, or a drop to 0, mid-run;
        ConfigError if kg is not finite >= 0). ``robot`` becomes a copy with the new payload (the robot
        given, which other plants may share, is not changed); the state, the drives and the time go on,
        and the plate acceleration is that of the new mass from this instant. ``reset`` keeps it."""
        self.robot = dataclasses.replace(self.robot, params=self.robot.params.replace(payload_mass=kg))
        self._p = self.robot.p
        st = par2_driven_outputs(self._p, self._e, self.y, self._x, self._xdd, self._tq)
        if self.status == PLANT_OK:
            self.status = st


BLOCKS = (PlantKind("five_bar", "rigid", lambda robot, Ts, nsub, act, enc, seed, params: Par2Plant(robot, Ts, nsub, act, enc, seed),
                    description="rigid five-bar: RK4, drives (delay, saturation, current loop), quantised encoders"),)
"""What a scenario may name here (see pkmlab.blocks)."""
