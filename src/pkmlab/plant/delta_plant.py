"""The simulated Delta-family robot (R4, Delta): the full model with what eq. (3) neglects,
actuators and encoders.

The robot's state is Cartesian, y = [x (3), x' (3), tau (n), work] (the plate position fixes
every joint through the IK, so (x, x') is a minimal state even for the redundant R4). The
plate moves by ``plant_dynamics_kernel``: the rigid-body dynamics with thin-rod forearms (what
H2 lumps), joint friction (H1), arm, rod and plate gravity (H3) and the payload. The motor
torques follow a first-order current loop under the held command, in closed form at each RK4
stage time, so RK4's only error is on the mechanics. ``work`` integrates tau^T q' (the power
the motors deliver), for the energy balance.

The controller meets the plant only through its I/O: torque commands in (one sample of delay,
saturation, the current loop), quantised encoder angles out (q = IK(x), then the counter's
floor). No velocity sensor, no Cartesian sensor.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..robots.delta_family import (
    OK,
    DeltaFamily,
    LG_CA,
    LG_SA,
    N_LEG,
    N_SCALAR,
    N_W,
    W_TX,
    W_TY,
    W_TZ,
    inverse_dynamics_kernel,
    plant_dynamics_kernel,
    plant_kinetic_energy_kernel,
)
from ..errors import SingularityError
from .base import PLANT_NONFINITE, PLANT_OK, PlantState
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from ..blocks import PlantKind

R4_TORQUE_LIMIT = 127.0
"""[N m] peak torque of each R4 motor (paper)."""


@njit(cache=True)
def _state_derivative(p, src, tau, qd, K, o, W):
    """K[o:o + 7 + n] = dy/dt of the state src = [x, x', tau, work] under the motor torques tau:
    (x', x'', 0, tau^T q') (the current loop is integrated in closed form, so d tau/dt is not used).
    delta_advance has the same lines written out in its stage loop: a call there costs ~10 % of a
    period, and numba's IR inlining of this helper measured slower still. tests/test_delta_plant.py
    checks both through the power balance and the stored runs."""
    n = tau.shape[0]
    st = plant_dynamics_kernel(p, src, tau, qd, K, o + 3, W)
    if st != OK:
        return st
    pw = 0.0
    for i in range(n):
        pw += tau[i] * qd[i]
    K[o] = src[3]
    K[o + 1] = src[4]
    K[o + 2] = src[5]
    for i in range(n):
        K[o + 6 + i] = 0.0
    K[o + 6 + n] = pw
    return OK


@njit(cache=True)
def delta_advance(p, y, u, tc, dt, nsub, K, yt, tau0, tau, qd, W):
    """nsub RK4 sub-steps of dt on y = [x, x', tau, work] with the command u held; returns the first
    non-OK status. K (4 (7 + n),): the four stage derivatives end to end, whose first block must
    hold f(y) on entry (``delta_outputs`` leaves it there: with a current loop, tc > 0, the first
    stage of a period is the state the previous one ended on, under the same torques; with tc = 0
    the torque steps to u at the boundary and the stage is evaluated); yt (7 + n,), tau0, tau,
    qd (n,), W (N_W, n): scratch.

    One flat loop over the stages (k_s = f(y + c_s dt k_{s-1}), c = 0, 1/2, 1/2, 1), with what it
    calls inlined (calls between compiled functions cost tens of ns, 16 times a period). The motor
    torque follows the current loop's closed form at each stage time (``_motor_torque``), and the
    derivative of the work is the motor power tau^T q'."""
    n = u.shape[0]
    m = y.shape[0]
    for i in range(n):
        tau0[i] = y[6 + i]
    t = 0.0
    for sub in range(nsub):
        for stage in range(4):
            if stage == 0 and sub == 0 and tc > 0.0:
                continue  # K[0:m] = f(y) already: the torques are continuous across the period boundary
            if stage != 2:  # the current loop's closed form at the stage time (_motor_torque, inlined)
                ts = t if stage == 0 else (t + 0.5 * dt if stage == 1 else t + dt)
                f = math.exp(-ts / tc) if tc > 0.0 else 0.0
                for i in range(n):
                    tau[i] = u[i] + (tau0[i] - u[i]) * f
            if stage == 0:
                src = y
            else:
                c = dt if stage == 3 else 0.5 * dt
                o = (stage - 1) * m
                for i in range(m):
                    yt[i] = y[i] + c * K[o + i]
                src = yt
            # k_s = (x', x'', 0, tau^T q'), written in place (a helper call here costs ~10 % of the period)
            o = stage * m
            st = plant_dynamics_kernel(p, src, tau, qd, K, o + 3, W)
            if st != OK:
                return st
            pw = 0.0
            for i in range(n):
                pw += tau[i] * qd[i]
            K[o] = src[3]
            K[o + 1] = src[4]
            K[o + 2] = src[5]
            for i in range(n):
                K[o + 6 + i] = 0.0
            K[o + 6 + n] = pw
        check = 0.0
        for i in range(m):
            y[i] += dt / 6.0 * (K[i] + 2.0 * K[m + i] + 2.0 * K[2 * m + i] + K[3 * m + i])
            check += y[i]
        if not np.isfinite(check):  # a NaN or an infinity anywhere in y makes the sum non-finite
            return PLANT_NONFINITE
        t += dt
        for i in range(n):
            y[6 + i] = tau[i]
    return OK


@njit(cache=True)
def delta_outputs(p, y, q_out, qd_out, xdd_out, K, W):
    """True joint angles q = IK(x), velocities q' = J_m x' and plate acceleration x'' at y; leaves
    f(y) in K[0:7 + n] for the next ``delta_advance``. q comes from the legs' tangents the dynamics
    just computed, t = L (-sin q u, -cos q) (the IK's angle, to ~1e-16 rad, without its acos)."""
    n = q_out.shape[0]
    for i in range(n):
        q_out[i] = y[6 + i]  # the applied torques, borrowed as scratch until the angles below
    st = _state_derivative(p, y, q_out, qd_out, K, 0, W)
    if st != OK:
        return st
    xdd_out[0] = K[3]
    xdd_out[1] = K[4]
    xdd_out[2] = K[5]
    S = N_SCALAR + N_LEG * n  # soa_base(n)
    for i in range(n):
        sin_q = -(W[W_TX, i] * p[S + LG_CA * n + i] + W[W_TY, i] * p[S + LG_SA * n + i])
        q_out[i] = math.atan2(sin_q, -W[W_TZ, i])  # both scaled by L > 0
    return OK


def plant_acceleration(robot: DeltaFamily, x, xd, tau) -> np.ndarray:
    """Plate acceleration x'' [m/s^2] of the simulated robot (the plant): thin-rod forearms, friction,
    gravity. ``DeltaFamily.forward_dynamics_lumped`` is the lumped model (H2's half-masses) instead."""
    s = np.concatenate([np.asarray(x, float), np.asarray(xd, float)])
    out = np.empty(3)
    n = robot.n_joints
    st = plant_dynamics_kernel(robot.p, s, np.asarray(tau, float), np.empty(n), out, 0, np.empty((N_W, n)))
    if st != OK:
        robot.workspace.check(s[0:3])
        raise SingularityError(f"{robot.name}: the plant is singular at x = {s[0:3]}")
    return out


def plant_kinetic_energy(robot: DeltaFamily, x, xd) -> float:
    """Kinetic energy [J] of the plant's model (thin-rod forearms) at (x, x')."""
    return float(plant_kinetic_energy_kernel(robot.p, np.asarray(x, float), np.asarray(xd, float),
                                             np.empty(robot.n_joints)))


@njit(cache=True)
def delta_hold_torque(p, x, tau_out):
    """Motor torques that hold the plate still at x against gravity: H (M_tot g e_z) + G_q."""
    z = np.zeros(3)
    return inverse_dynamics_kernel(p, x, z, z, True, tau_out)


def _resting_point(robot: DeltaFamily) -> np.ndarray:
    """A point the robot reaches: the best-conditioned point of its axis (any geometry, uneven bases included)."""
    pr = robot.params
    zs = np.linspace(-(pr.arm_length + pr.forearm_length), 0.0, 201)
    X = np.column_stack([np.zeros_like(zs), np.zeros_like(zs), zs])
    c = robot.workspace.conditioning_map(X)
    return X[int(np.argmax(c))]


def r4_actuator() -> ActuatorParams:
    """R4's drives: 127 N m peak (paper), the same current loop and delay as PAR2's (chosen)."""
    return ActuatorParams(torque_limit=R4_TORQUE_LIMIT)


def r4_encoder() -> EncoderParams:
    """R4's encoders: 2^20 counts/rev (chosen). A direct-drive robot at 100 G needs finer
    encoders than a geared one: through the FK a count is ~1.5 um of plate motion, which the
    numerical differentiation at 10 kHz turns into ~15 mm/s of velocity noise; at 2^17 it would
    be ~0.12 m/s, as large as the velocity errors being corrected."""
    return EncoderParams(counts_per_rev=2**20)


@dataclass
class DeltaFamilyPlant:
    """A Delta-family robot as the controller meets it: torque commands in, encoder angles out.

    The true robot (``robot``: its parameters, payload included, are the plant's truth) is
    integrated by RK4 with ``substeps`` sub-steps per control period Ts (zero-order hold of the
    command), behind one sample of delay, saturation and the current loop (``actuator``).
    Encoders per ``encoder``; the noise (if any) is drawn from ``seed``.
    """

    robot: DeltaFamily
    Ts: float = 1e-4
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=r4_actuator)
    encoder: EncoderParams = field(default_factory=r4_encoder)
    seed: int = 0

    def __post_init__(self):
        check_timing(self.Ts, self.substeps)
        n = self.robot.n_joints
        self.n_joints = n
        self.n_dof = 3
        self._p = self.robot.p
        self._K = np.empty(4 * (7 + n))
        self._W = np.empty((N_W, n))
        self._scratch = (np.empty(7 + n), np.empty(n), np.empty(n), np.empty(n))
        self._q = np.empty(n)
        self._qd = np.empty(n)
        self._xdd = np.empty(3)
        self._q_meas = np.empty(n)
        self.reset_cartesian(_resting_point(self.robot))  # a placeholder state: reset() or reset_cartesian() sets the real one

    @property
    def torque_limit(self) -> float:
        return self.actuator.torque_limit

    @property
    def saturated(self) -> bool:
        """Whether a command reached the torque limit since reset."""
        return self.drives.saturated

    def reset_cartesian(self, x0, xd0=None) -> None:
        """Start at plate position x0 [m] (velocity xd0, default rest), the drives holding it."""
        n = self.n_joints
        self.t = 0.0
        self.rng = np.random.default_rng(self.seed)
        self.y = np.zeros(7 + n)
        self.y[0:3] = x0
        if xd0 is not None:
            self.y[3:6] = xd0
        st = delta_hold_torque(self._p, self.y[0:3].copy(), self.y[6:6 + n])
        if st != OK:
            self.robot.workspace.check(self.y[0:3])  # raises the specific error
        self.drives = Drives(self.actuator, self.y[6:6 + n])
        self.status = delta_outputs(self._p, self.y, self._q, self._qd, self._xdd, self._K, self._W)

    def reset(self, q0, qd0=None) -> None:
        """Plant Protocol: start at the joint angles q0 (FK) with velocity qd0 (least squares
        x' = J_m^+ q0', exact for consistent joint velocities)."""
        x0 = self.robot.forward_kinematics(q0)
        xd0 = None if qd0 is None else np.linalg.lstsq(self.robot.inverse_jacobian(x0), qd0, rcond=None)[0]
        self.reset_cartesian(x0, xd0)

    def measure(self) -> np.ndarray:
        return read_encoders(self.encoder, self._q, self.rng, self._q_meas)

    def step(self, u) -> int:
        cmd = self.drives.command(u)
        yt, tau0, tau, qd = self._scratch
        st = delta_advance(self._p, self.y, cmd, self.actuator.current_loop_time_constant, self.Ts / self.substeps,
                           self.substeps, self._K, yt, tau0, tau, qd, self._W)
        self.t += self.Ts
        if st == PLANT_OK:
            st = delta_outputs(self._p, self.y, self._q, self._qd, self._xdd, self._K, self._W)
        self.status = st
        return st

    def true_state(self) -> PlantState:
        y, n = self.y, self.n_joints
        return PlantState(self._q.copy(), self._qd.copy(), y[6:6 + n].copy(), y[0:3].copy(), self._xdd.copy(),
                          float(y[6 + n]), y[3:6].copy())

    @property
    def plate_velocity(self) -> np.ndarray:
        return self.y[3:6].copy()

    @property
    def payload_kg(self) -> float:
        """[kg] the payload the true robot's plate carries now (``robot.params.payload_mass``)."""
        return self.robot.params.payload_mass

    def set_payload(self, kg: float) -> None:
        """From now on the true robot carries ``kg`` [kg] of payload (a pick, or a drop to 0, mid-run;
        ConfigError if kg is not finite >= 0). ``robot`` becomes a copy with the new payload (the robot
        given, which other plants may share, is not changed); the state, the drives and the time go on.
        The outputs and the first RK4 stage ``delta_advance`` reuses are recomputed with the new mass."""
        self.robot = dataclasses.replace(self.robot, params=self.robot.params.replace(payload_mass=kg))
        self._p = self.robot.p
        st = delta_outputs(self._p, self.y, self._q, self._qd, self._xdd, self._K, self._W)
        if self.status == PLANT_OK:
            self.status = st


__all__ = ["DeltaFamilyPlant", "R4_TORQUE_LIMIT", "r4_actuator", "r4_encoder", "delta_advance", "delta_outputs",
           "delta_hold_torque", "plant_kinetic_energy", "plant_acceleration"]


BLOCKS = (PlantKind("delta", "rigid",
                    lambda robot, Ts, nsub, act, enc, seed, params: DeltaFamilyPlant(robot, Ts, nsub, act, enc, seed),
                    description="rigid Delta family with thin-rod forearms: RK4, drives, quantised encoders"),)
"""What a scenario may name here (see pkmlab.blocks)."""
