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

from ..robots.delta_dynamics import (
    LEG_PITCH,
    W_CQ,
    W_SQ,
    W_TS,
    W_TX,
    W_TY,
    W_TZ,
    W_W,
    inverse_dynamics_kernel,
    leg_scratch,
    plant_dynamics_kernel,
    plant_kinetic_energy_kernel,
    plant_legs_kernel,
    plant_plate_kernel,
)
from ..robots.delta_family import DeltaFamily
from ..robots.delta_parameters import LG_CA, LG_SA, N_LEG, N_SCALAR, OK
from ..errors import SingularityError
from .base import PLANT_NONFINITE, PLANT_OK, PlantState
from .drive_errors import drive_errors_on, drive_torque, has_cogging, pack, packed_end
from .passive_friction import PassiveFrictionParams, checked, passive_friction_legs, vector_of
from . import structure as ST
from .elastic_parts import _resting_point, reference_pose  # noqa: F401 - _resting_point: importable from here as before
from .structure import N_S, StructureParams, add_plate, mount_force_legs, mount_rates, rigid_offset
from .hardware import ActuatorParams, Drives, EncoderParams, check_timing, read_encoders
from ..blocks import PlantKind

R4_TORQUE_LIMIT = 127.0
"""[N m] peak torque of each R4 motor (paper)."""
# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_kinematics.py, "Compiled kernels".


@njit(cache=True, _nrt=False)
def current_loop_factors(tc, dt, nsub, out):
    """out[j] = exp(-t_j / tc) at the RK4 stage times t_j = j dt / 2 of a period (j = 0 ... 2 nsub;
    t_j summed as the stage loop does; tc = 0: all 0): the first-order current loop under a held
    command is tau(t) = u + (tau0 - u) exp(-t / tc), exactly. They are the same every period, so
    a loop computes them once (2 nsub + 1 exponentials instead of 3 nsub a period)."""
    t = 0.0
    for sub in range(nsub):
        out[2 * sub] = math.exp(-t / tc) if tc > 0.0 else 0.0
        out[2 * sub + 1] = math.exp(-(t + 0.5 * dt) / tc) if tc > 0.0 else 0.0
        t += dt
    out[2 * nsub] = math.exp(-t / tc) if tc > 0.0 else 0.0


def current_loop_table(tc: float, dt: float, nsub: int) -> np.ndarray:
    """``current_loop_factors`` as a new array (2 nsub + 1,)."""
    out = np.empty(2 * nsub + 1)
    current_loop_factors(tc, dt, nsub, out)
    return out


@njit(cache=True, error_model="numpy", inline="always")
def rk4_advance(deriv, p, e, y, u, ftab, dt, nsub, it, reuse, K, yt, tau0, tau, R, W):
    """nsub RK4 sub-steps of dt on the state y with the command u held; returns the first non-OK
    status. The plants' one integrator (rigid and elastic Delta family, rigid and elastic PAR2).

    deriv(p, e, src, tau, R, K, o, W) writes dy/dt of the state src under the motor torques tau
    into K[o:o + m] (m = y.size) and returns a status; y[it:it + n] are the applied motor torques
    (the current loop's state), which follow the current loop's closed form at each stage time
    (ftab: ``current_loop_factors``; so RK4's only error is on the mechanics) and are set to the
    last stage's at the end of each sub-step. K (4 m,): the four stage derivatives end to end;
    with ``reuse`` its first block holds f(y) on entry and the first stage is not evaluated (the
    plants' outputs leave it there; valid when the torques are continuous across the period
    boundary, a current loop tc > 0: ftab[0] = 1). yt (m,), tau0, tau (n,): scratch; R, W: the
    derivative's.

    One flat loop over the stages, k_s = f(y + c_s dt k_{s-1}) (c = 0, 1/2, 1/2, 1); inlined into
    each plant's kernel with its derivative (a cached kernel cannot take a function argument)."""
    n = u.shape[0]
    m = y.shape[0]
    for i in range(n):
        tau0[i] = y[it + i]
    for sub in range(nsub):
        for stage in range(4):
            if stage == 0 and sub == 0 and reuse:
                continue  # K[0:m] = f(y) already
            if stage != 2:  # the current loop's closed form at the stage time
                f = ftab[2 * sub + (stage + 1) // 2]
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
            st = deriv(p, e, src, tau, R, K, stage * m, W)
            if st != OK:
                return st
        check = 0.0
        for i in range(m):
            y[i] += dt / 6.0 * (K[i] + 2.0 * K[m + i] + 2.0 * K[2 * m + i] + K[3 * m + i])
            check += y[i]
        if not np.isfinite(check):  # a NaN or an infinity anywhere in y makes the sum non-finite
            return PLANT_NONFINITE
        for i in range(n):
            y[it + i] = tau[i]
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def plate_derivative(p, friction, src, K, o, W):
    """K[o:o + 6] = (x', x'') at the state src = [x, x', ...] whose legs are in W, under the joint
    torques in W's row W_TS (less the joint friction if ``friction``): the mechanism's part of the
    rigid and the elastic plant's derivatives. Returns OK or SINGULAR."""
    st = plant_plate_kernel(p, friction, W, K, o + 3)
    if st != OK:
        return st
    K[o] = src[3]
    K[o + 1] = src[4]
    K[o + 2] = src[5]
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def _rigid_derivative(p, e, src, tau, K, o, W):
    """``delta_derivative``: with a passive-joint friction in e (e longer than its packed drive errors)
    the passive joints' friction is added and its loss rate written in K[o + 7 + n]. e: the rigid
    plant's vector (``rigid_vector``): the drive errors from 0, the friction (if any) from
    ``packed_end(e, 0, n)``. Decided at run time, not by a second compiled variant: one
    specialisation of ``rk4_advance`` and of the compiled loop serves both (half the compile)."""
    n = tau.shape[0]
    end = packed_end(e, 0, n)
    so = rigid_offset(e, end)  # the plate mount's vector (plant/structure.py), 0: none; it ends e
    passive = e.shape[0] - (N_S if so else 0) > end
    st = plant_legs_kernel(p, src, W)
    if st != OK:
        return st
    pw = 0.0
    if e.shape[0] > 0 and drive_errors_on(e, 0):
        cog = has_cogging(e, 0)
        for i in range(n):
            ang = math.atan2(W[W_SQ * LEG_PITCH + i], W[W_CQ * LEG_PITCH + i]) if cog else 0.0
            tm = drive_torque(e, 0, n, i, tau[i], ang)
            W[W_TS * LEG_PITCH + i] = tm
            pw += tm * W[W_W * LEG_PITCH + i]
    else:
        for i in range(n):
            W[W_TS * LEG_PITCH + i] = tau[i]
            pw += tau[i] * W[W_W * LEG_PITCH + i]
    loss = 0.0
    if passive:
        loss = -passive_friction_legs(p, e, packed_end(e, 0, n), src[3], src[4], src[5], W)
    f0 = f1 = f2 = 0.0
    if so:  # the mount's force on the chain's end point (S1, S3) and its damping loss (S5)
        f0, f1, f2, ml = mount_force_legs(e, so, src, W)
        loss += ml
    st = plate_derivative(p, True, src, K, o, W)
    if st != OK:
        return st
    for i in range(n):
        K[o + 6 + i] = 0.0
    K[o + 6 + n] = pw
    if passive or so:
        K[o + 7 + n] = loss
    if so:  # the plate body (S2)
        mount_rates(p, e, so, src, f0, f1, f2, K, o)
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def delta_derivative(p, e, src, tau, R, K, o, W):
    """K[o:o + 7 + n] = dy/dt of the state src = [x, x', tau, work] under the drives' torques tau:
    (x', x'', 0, tau_m^T q') (the current loop is integrated in closed form, so d tau/dt is not used),
    tau_m the motors' torques: tau itself, or with the drive errors packed in e (D1 of
    plant/drive_errors.py; the motor angle is the joint angle, from the legs' cos q, sin q).
    With a passive-joint friction after the drive errors in e, the state is [x, x', tau, work, loss]
    and K[o + 7 + n] the rate of the passive joints' dissipated energy (>= 0).
    R: unused (``rk4_advance``'s signature); W: the per-leg scratch."""
    return _rigid_derivative(p, e, src, tau, K, o, W)


@njit(cache=True, error_model="numpy", _nrt=False)
def delta_advance(p, e, y, u, ftab, dt, nsub, K, yt, tau0, tau, W):
    """nsub RK4 sub-steps of dt on y = [x, x', tau, work] with the command u held (``rk4_advance``;
    ftab: ``current_loop_factors`` of the actuator's tc, dt, nsub); returns the first non-OK
    status. e: ``rigid_vector`` (the drive errors, then any passive-joint friction: then y also holds
    the dissipated energy, [x, x', tau, work, loss], and K, yt are of 8 + n per stage). K (4 (7 + n),): the four stage
    derivatives end to end, whose first block must hold f(y) on entry when tc > 0 (``delta_outputs`` leaves it
    there: with a current loop the first stage of a period is the state the previous one ended on,
    under the same torques; with tc = 0 the torque steps to u at the boundary and the stage is
    evaluated); yt (7 + n,), tau0, tau (n,): scratch; W: the per-leg scratch (``leg_scratch``)."""
    return rk4_advance(delta_derivative, p, e, y, u, ftab, dt, nsub, 6, ftab[0] == 1.0, K, yt, tau0, tau, W, W)




@njit(cache=True, error_model="numpy", inline="always")
def _rigid_outputs(p, e, y, q_out, qd_out, xdd_out, K, W):
    """``delta_outputs``; e: ``rigid_vector`` (with or without a passive-joint friction)."""
    n = q_out.shape[0]
    st = _rigid_derivative(p, e, y, y[6:6 + n], K, 0, W)
    if st != OK:
        return st
    xdd_out[0] = K[3]
    xdd_out[1] = K[4]
    xdd_out[2] = K[5]
    so = rigid_offset(e, packed_end(e, 0, n))
    if so:  # the plate body's x_p'' = x'' + u'' (plant/structure.py)
        add_plate(e, so, y, xdd_out, K)
    S = N_SCALAR + N_LEG * n  # soa_base(n)
    P = LEG_PITCH
    for i in range(n):
        qd_out[i] = W[W_W * P + i]
        sin_q = -(W[W_TX * P + i] * p[S + LG_CA * n + i] + W[W_TY * P + i] * p[S + LG_SA * n + i])
        q_out[i] = math.atan2(sin_q, -W[W_TZ * P + i])  # both scaled by L > 0
    return OK


@njit(cache=True, error_model="numpy", _nrt=False)
def delta_outputs(p, e, y, q_out, qd_out, xdd_out, K, W):
    """True joint angles q = IK(x), velocities q' = J_m x' and plate acceleration x'' at y (e: the
    drive errors, ``rigid_vector``); leaves f(y) in K[0:7 + n] for the next ``delta_advance``. q comes
    from the legs' tangents the dynamics just computed, t = L (-sin q u, -cos q) (the IK's angle, to
    ~1e-16 rad, without its acos). With a passive-joint friction in e, y and K hold 8 + n per stage."""
    return _rigid_outputs(p, e, y, q_out, qd_out, xdd_out, K, W)


def rigid_vector(drive_errors, passive_friction, n: int) -> np.ndarray:
    """The rigid plant's ``e``, what its kernels and the compiled loop read: the drive errors
    (``drive_errors.pack``, always there: [0, 0, 1 x n] without them) from index 0, then the passive
    friction (``PassiveFrictionParams.vector()``, N_PF entries) from ``packed_end(e, 0, n)`` if it is
    active (``vector_of``; nothing after the drive errors: no friction, the state without a loss)."""
    return np.concatenate([pack(drive_errors, n), vector_of(passive_friction)])


def plant_acceleration(robot: DeltaFamily, x, xd, tau) -> np.ndarray:
    """Plate acceleration x'' [m/s^2] of the simulated robot (the plant): thin-rod forearms, friction,
    gravity. ``DeltaFamily.forward_dynamics_lumped`` is the lumped model (H2's half-masses) instead."""
    s = np.concatenate([np.asarray(x, float), np.asarray(xd, float)])
    out = np.empty(3)
    n = robot.n_joints
    st = plant_dynamics_kernel(robot.p, s, np.asarray(tau, float), np.empty(n), out, 0, leg_scratch(n))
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


def r4_actuator() -> ActuatorParams:
    """R4's drives: 127 N m peak (paper), the same current loop and delay as PAR2's (chosen)."""
    return ActuatorParams(torque_limit=R4_TORQUE_LIMIT)


def r4_encoder() -> EncoderParams:
    """R4's encoders: 2^20 counts/rev (chosen). A direct-drive robot at 100 G needs finer
    encoders than a geared one: through the FK a count is ~1.5 um of plate motion, which the
    numerical differentiation at 10 kHz turns into ~15 mm/s of velocity noise; at 2^17 it would
    be ~0.12 m/s, as large as the velocity errors being corrected."""
    return EncoderParams(counts_per_rev=2**20)


class DrivenPlant:
    """What the simulated plants with drives share (``DeltaFamilyPlant``, ``Par2Plant``, the elastic
    plants): ``actuator`` (ActuatorParams), ``drives`` (Drives), ``robot``, ``Ts``, ``substeps``."""

    @property
    def torque_limit(self) -> float:
        return self.actuator.torque_limit

    @property
    def saturated(self) -> bool:
        """Whether a command reached the torque limit since reset."""
        return self.drives.saturated

    @property
    def payload_kg(self) -> float:
        """[kg] the payload the true robot's plate carries now (``robot.params.payload_mass``)."""
        return self.robot.params.payload_mass

    def current_loop_table(self) -> np.ndarray:
        """``current_loop_factors`` of this plant's actuator and sub-steps (recomputed if either changes)."""
        key = (self.actuator.current_loop_time_constant, self.Ts / self.substeps, self.substeps)
        cached = getattr(self, "_ftab", None)
        if cached is None or cached[0] != key:
            cached = self._ftab = (key, current_loop_table(*key))
        return cached[1]


@dataclass
class DeltaFamilyPlant(DrivenPlant):
    """A Delta-family robot as the controller meets it: torque commands in, encoder angles out.

    The true robot (``robot``: its parameters, payload included, are the plant's truth) is
    integrated by RK4 with ``substeps`` sub-steps per control period Ts (zero-order hold of the
    command), behind one sample of delay, saturation and the current loop (``actuator``).
    Encoders per ``encoder``; the noise (if any) is drawn from ``seed``. ``passive_friction``: the
    friction of the passive joints (plant/passive_friction.py; None or all coefficients 0: none, the
    plant as without the option, bit for bit); when active the state carries its dissipated energy
    as a last entry (``passive_loss``). ``structure``: a compliant plate mount (plant/structure.py; None
    or disabled: none): the plate its own body on a Cartesian spring-damper, the state [x, x', tau, work,
    loss, u, u'] (u = x_p - x; loss: the passive joints' and the mount's damping), the true plate reported
    the plate body's; the kernels' mechanism is then the chain without the plate's mass (``_p``).
    """

    robot: DeltaFamily
    Ts: float = 1e-4
    substeps: int = 4
    actuator: ActuatorParams = field(default_factory=r4_actuator)
    encoder: EncoderParams = field(default_factory=r4_encoder)
    seed: int = 0
    passive_friction: PassiveFrictionParams | None = None
    structure: StructureParams | None = None

    def __post_init__(self):
        check_timing(self.Ts, self.substeps)
        pf = checked(self, self.passive_friction)
        mount = ST.checked(self, self.structure)
        n = self.robot.n_joints
        self.n_joints = n
        self.n_dof = 3
        self._mount_on = mount is not None
        self._p = self._mechanism()
        self._e = rigid_vector(self.actuator.drive_errors, pf, n)  # the loops' ``e`` of the rigid plant
        self._fo = int(packed_end(self._e, 0, n))  # where the passive friction starts in _e if on (``_passive``)
        self._so = 0
        m = 7 + n + (1 if self._passive else 0)
        if mount is not None:  # the mount's vector ends e; the state gets a loss entry and [u, u'] (plant/structure.py)
            self.mount = mount.mount(self.robot)
            self._so = self._e.size
            self._e = np.concatenate([self._e, ST.pack(self.mount, ST.plate_mass(self.robot), 8 + n)])
            m = 14 + n
            ST.check_substeps(self, self._p, self._e[self._so:], reference_pose(self.robot))
        self._K = np.empty(4 * m)
        self._W = leg_scratch(n)
        self._scratch = (np.empty(m), np.empty(n), np.empty(n))
        self._q = np.empty(n)
        self._qd = np.empty(n)
        self._xdd = np.empty(3)
        self._q_meas = np.empty(n)
        self.reset_cartesian(_resting_point(self.robot))  # a placeholder state: reset() or reset_cartesian() sets the real one

    def reset_cartesian(self, x0, xd0=None) -> None:
        """Start at plate position x0 [m] (velocity xd0, default rest), the drives holding it."""
        n = self.n_joints
        self.t = 0.0
        self.rng = np.random.default_rng(self.seed)
        self.y = np.zeros(self._size)
        self.y[0:3] = x0
        if xd0 is not None:
            self.y[3:6] = xd0
        st = delta_hold_torque(self.robot.p, self.y[0:3].copy(), self.y[6:6 + n])  # the whole robot's statics
        if st != OK:
            self.robot.workspace.check(self.y[0:3])  # raises the specific error
        if self._so:  # the plate hangs at its static sag (S6), at rest on the chain's end point
            self.y[10 + n] = -ST.plate_mass(self.robot) * self.robot.params.gravity / self._e[self._so + ST.S_KZ]
        self.drives = Drives(self.actuator, self.y[6:6 + n])
        self.status = self._outputs()

    @property
    def _passive(self) -> bool:
        """Whether the passive friction is on: its vector follows the drive errors in _e (before the mount's)."""
        return self._e.size - (N_S if self._so else 0) > self._fo

    @property
    def _size(self) -> int:
        """The state's length: 7 + n, + 1 with a loss entry (passive friction or a mount), + 6 with a mount."""
        return 7 + self.n_joints + (1 if self._passive or self._so else 0) + (6 if self._so else 0)

    def _mechanism(self):
        """The packed vector the kernels integrate: the robot's, or with a plate mount the chain's (no plate
        mass, plant/structure.py)."""
        return ST.chain_robot(self.robot).p if self._mount_on else self.robot.p

    def _plate(self, i: int) -> np.ndarray:
        """The true plate's position (i = 0) or velocity (i = 3): x, or with a mount the plate body's x + u."""
        if self._so:
            o = 8 + self.n_joints + i
            return self.y[i:i + 3] + self.y[o:o + 3]
        return self.y[i:i + 3].copy()

    def _outputs(self) -> int:
        return delta_outputs(self._p, self._e, self.y, self._q, self._qd, self._xdd, self._K, self._W)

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
        yt, tau0, tau = self._scratch
        st = delta_advance(self._p, self._e, self.y, cmd, self.current_loop_table(), self.Ts / self.substeps,
                           self.substeps, self._K, yt, tau0, tau, self._W)
        self.t += self.Ts
        if st == PLANT_OK:
            st = self._outputs()
        self.status = st
        return st

    def true_state(self) -> PlantState:
        y, n = self.y, self.n_joints
        return PlantState(self._q.copy(), self._qd.copy(), y[6:6 + n].copy(), self._plate(0), self._xdd.copy(),
                          float(y[6 + n]), self._plate(3))

    @property
    def plate_velocity(self) -> np.ndarray:
        return self._plate(3)

    @property
    def passive_loss(self) -> float:
        """[J] the energy the passive joints' friction has dissipated since reset (0 without it); with a plate
        mount, the mount's damping loss too (the state's one loss entry)."""
        return float(self.y[7 + self.n_joints]) if self._passive or self._so else 0.0

    def set_payload(self, kg: float) -> None:
        """From now on the true robot carries ``kg`` [kg] of payload (a pick, or a drop to 0, mid-run;
        ConfigError if kg is not finite >= 0). ``robot`` becomes a copy with the new payload (the robot
        given, which other plants may share, is not changed); the state, the drives and the time go on.
        The outputs and the first RK4 stage ``delta_advance`` reuses are recomputed with the new mass."""
        self.robot = dataclasses.replace(self.robot, params=self.robot.params.replace(payload_mass=kg))
        self._p = self._mechanism()
        if self._so:  # the payload is on the plate body (plant/structure.py)
            m = ST.plate_mass(self.robot)
            self._e[self._so + ST.S_M], self._e[self._so + ST.S_IM] = m, 1.0 / m
        st = self._outputs()
        if self.status == PLANT_OK:
            self.status = st


__all__ = ["DeltaFamilyPlant", "DrivenPlant", "R4_TORQUE_LIMIT", "r4_actuator", "r4_encoder", "delta_advance",
           "delta_outputs", "delta_derivative", "rigid_vector", "plate_derivative", "rk4_advance", "current_loop_factors", "current_loop_table",
           "delta_hold_torque", "plant_kinetic_energy", "plant_acceleration"]


BLOCKS = (PlantKind("delta", "rigid",
                    lambda robot, Ts, nsub, act, enc, seed, params: DeltaFamilyPlant(robot, Ts, nsub, act, enc, seed),
                    description="rigid Delta family with thin-rod forearms: RK4, drives, quantised encoders"),)
"""What a scenario may name here (see pkmlab.blocks)."""
