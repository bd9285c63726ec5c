"""PAR2: a planar 2-dof parallel robot, modelled as its equivalent five-bar.

Geometry (plane xOz, z up, gravity along -z). Actuated arm i (i = 1, 2, side
s_i = -1, +1) turns about a horizontal axis through the pivot A_i = (s_i a, 0).
Its angle q_i is measured from the horizontal, positive *downwards*, so that the
elbow is

    B_i = A_i + L (s_i cos q_i, -sin q_i)

(the arms point outwards and down, as on a Delta). A pair of rods of length l
joins each elbow to the travelling plate; the rod ends on the plate sit at
C_i = x + (s_i b, 0), x = (x, z) the plate centre. The plate only translates (on
the real robot the two geared passive arms keep it in the plane xOz). The
closure equations are |C_i - B_i| = l.

Dynamics, eq. (1)-(2) of Chemori et al. 2013, with the signs derived from the
Lagrangian of this geometry (see ``mass_matrix`` and ``gravity``)::

    D(q) q'' + C(q, q') q' + G(q) + f(q') = tau
    D  = I_drv + I_a + I_f + J^T M_p J        I_f = (M_f / 2) L^2
    C q' = J^T M_p J' q'
    G  = -g (c_a M_a + M_f / 2) L [cos q1, cos q2]^T + J^T M_p g e_z
    f  = f_d sign(q') + f_v q'

where M_p here is the whole mass carried by the plate: plate, half of the rods
(hypothesis H2 of the paper, used here for PAR2 too) and the payload.

Every value of ``Par2Params`` is a *chosen* nominal value: the paper gives no
dimension and no numeric dynamic parameter of PAR2. The reasons for each value
are in the field comments and in the README; ``tests/test_par2_choices.py``
checks them against what the paper does give (20-60 deg joint swing on the
20 G pick-and-place, torques under the ~500 N.m limit).

Numerics live in ``@njit`` kernels working on a packed parameter vector, so the
readable methods of :class:`Par2` and the compiled closed loop share one
implementation.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import ClassVar

import numpy as np
from numba import njit

from .validation import as_vec as _as_vec
from .validation import check_workspace as _check_workspace
from ..errors import SingularityError, WorkspaceError
from ..validation import (check_bounds, check_choice, check_fields, check_in_range, check_sequence, cos_range,
                          fail)

G_EARTH = 9.81  # m/s^2, the paper's "1 G"

# Indices of the packed parameter vector (see Par2Params.vector).
P_A, P_B, P_L, P_LR, P_MP, P_MF, P_MA, P_CA, P_IA, P_IDRV, P_FV, P_FD, P_VS, P_G, P_PAY = range(15)
N_PARAMS = 15

# Kernel status codes (ruckig style: explicit results, no exceptions in compiled code).
OK = 0
UNREACHABLE = 1
SINGULAR = 2


@dataclass(frozen=True)
class Par2Params:
    """Nominal geometry and inertial parameters of PAR2 (SI units). All chosen, none measured.

    Copy with changes: ``dataclasses.replace(Par2Params(), payload_mass=0.1)``
    or ``Par2Params().replace(payload_mass=0.1)``.
    """

    base_half_width: float = 0.10
    """a [m]: half the distance between the two actuated pivots. Chosen."""
    plate_half_width: float = 0.05
    """b [m]: half the distance between the rod ends on the plate. Chosen."""
    arm_length: float = 0.28
    """L [m]: actuated arm length (pivot to elbow). Chosen so that the 20 G cycle swings both joints over about 20-60 deg (Fig. 8)."""
    rod_length: float = 0.60
    """l [m]: equivalent rod length (elbow to plate). Chosen: ~2 L as on Delta-like designs, keeps J well conditioned over the cycle."""
    plate_mass: float = 0.5
    """M_tp [kg]: travelling plate with its ball joints and gripper. Chosen."""
    rod_mass: float = 0.20
    """M_f [kg]: mass of the rod pair of one side; half goes to the elbow, half to the plate (H2). Chosen."""
    arm_mass: float = 2.0
    """M_a [kg]: mass of one actuated arm. Chosen (arm built to carry 20 G)."""
    arm_com_ratio: float = 0.5
    """c_a [-]: position of the arm's centre of mass along the arm, as a fraction of L (0.5 in eq. 1)."""
    arm_inertia: float = 0.06
    """I_a [kg m^2]: arm inertia about its pivot (M_a L^2 / 3 = 0.052 for a uniform bar, plus the hub clamp). Chosen."""
    drive_inertia: float = 0.20
    """I_drv [kg m^2]: rotor of the direct-drive torque motor (500 N.m class). Chosen."""
    viscous_friction: float = 1.5
    """f_v [N m s/rad]: viscous friction per joint. Chosen."""
    dry_friction: float = 3.0
    """f_d [N m]: dry (Coulomb) friction per joint. Chosen."""
    dry_friction_velocity: float = 0.02
    """[rad/s]: f_d sign(q') is smoothed as f_d tanh(q'/v) so that RK4 stays stable; v is small against
    the 5-20 rad/s of a cycle."""
    gravity: float = G_EARTH
    """g [m/s^2]: set to 0 for gravity-free checks."""
    payload_mass: float = 0.0
    """[kg]: payload carried by the plate."""
    working_mode: tuple[int, int] = (1, 1)
    """Inverse-kinematics branch of each leg: +1 = elbow outwards (the robot's working mode), -1 = inwards."""
    assembly_mode: int = -1
    """Forward-kinematics branch: -1 = plate below the elbows (the robot's assembly mode), +1 = above."""
    joint_limits: tuple[float, float] = (math.radians(-15.0), math.radians(95.0))
    """[rad]: mechanical stops of each actuated joint (same for both). Chosen."""

    KINEMATIC: ClassVar[tuple[str, ...]] = ("base_half_width", "plate_half_width", "arm_length", "rod_length",
                                            "working_mode", "assembly_mode", "joint_limits")
    """The fields the kinematics and the workspace depend on (``robots.validation.check_workspace``'s cache)."""

    def __post_init__(self):
        """Refuse values without a meaning (ConfigError naming the field, what was expected and
        what was found):

        * every float field finite; base_half_width a, arm_length L, rod_length l,
          dry_friction_velocity > 0; plate_half_width b >= 0 (b = 0: the classic five-bar whose
          rods meet at one joint); masses, inertias, frictions and gravity >= 0 (gravity is along
          -z by convention: g < 0 would hang the robot upside down; 0 = gravity-free);
          arm_com_ratio in [0, 1] (a fraction of L);
        * not inertia-free: I_drv + I_a + M_f L^2 / 2 = 0 with no carried mass leaves
          D(q) = 0;
        * working_mode two entries in {-1, +1}, assembly_mode in {-1, +1};
        * joint_limits (low, high) with -pi <= low < high <= pi (the IK wraps to (-pi, pi]);
        * assembly: the plate must close on the robot's symmetry axis x = 0 at some joint angle
          q in [low, high] (q1 = q2 = q). There the two rod circles are centred at
          x = -+(a - b + L cos q), so they meet iff 0 < |a - b + L cos q| < l for some such q
          (equality: rods aligned, a singular pose). PAR2 is symmetric and its cycles are
          centred on the axis; a geometry that cannot reach its axis is refused (this is the
          rule, not a search for asymmetric poses elsewhere).
        """
        o = self
        check_fields(o, positive=("base_half_width", "arm_length", "rod_length", "dry_friction_velocity"),
                     nonnegative=("plate_half_width", "plate_mass", "rod_mass", "arm_mass", "arm_inertia",
                                  "drive_inertia", "viscous_friction", "dry_friction", "gravity", "payload_mass"),
                     units=dict(base_half_width="m", arm_length="m", rod_length="m", plate_half_width="m",
                                dry_friction_velocity="rad/s", gravity="m/s^2"))
        check_in_range(o, "arm_com_ratio", self.arm_com_ratio, 0.0, 1.0)
        if self.joint_inertia == 0.0 and self.carried_mass == 0.0:
            raise fail(o, "drive_inertia", "a robot with some inertia (drive_inertia + arm_inertia + rod_mass L^2 / 2 "
                       "> 0 or a carried mass > 0; else D(q) = 0)", self.drive_inertia)
        for i, m in enumerate(check_sequence(o, "working_mode", self.working_mode, 2)):
            check_choice(o, f"working_mode[{i}]", m, (-1, 1))
        check_choice(o, "assembly_mode", self.assembly_mode, (-1, 1))
        lo, hi = check_bounds(o, "joint_limits", self.joint_limits, -math.pi, math.pi, "rad")
        c_lo, c_hi = cos_range(lo, hi)
        offset = self.base_half_width - self.plate_half_width
        e_lo, e_hi = offset + self.arm_length * c_lo, offset + self.arm_length * c_hi
        closest = 0.0 if e_lo <= 0.0 <= e_hi else min(abs(e_lo), abs(e_hi))
        if not closest < self.rod_length:
            raise fail(o, "rod_length", f"a geometry that can close on the axis x = 0 within the joint limits: "
                       f"rod_length > min over q in joint_limits of |base_half_width - plate_half_width + "
                       f"arm_length cos q| (here {closest:.6g} m)",
                       self.rod_length)

    def replace(self, **changes) -> "Par2Params":
        return replace(self, **changes)

    def vector(self) -> np.ndarray:
        """Pack into the float vector the compiled kernels read."""
        v = np.empty(N_PARAMS)
        v[P_A] = self.base_half_width
        v[P_B] = self.plate_half_width
        v[P_L] = self.arm_length
        v[P_LR] = self.rod_length
        v[P_MP] = self.plate_mass
        v[P_MF] = self.rod_mass
        v[P_MA] = self.arm_mass
        v[P_CA] = self.arm_com_ratio
        v[P_IA] = self.arm_inertia
        v[P_IDRV] = self.drive_inertia
        v[P_FV] = self.viscous_friction
        v[P_FD] = self.dry_friction
        v[P_VS] = self.dry_friction_velocity
        v[P_G] = self.gravity
        v[P_PAY] = self.payload_mass
        return v

    @property
    def carried_mass(self) -> float:
        """M_p [kg]: mass moving with the plate (plate + half of both rod pairs + payload)."""
        return self.plate_mass + self.rod_mass + self.payload_mass

    @property
    def joint_inertia(self) -> float:
        """I_drv + I_a + I_f [kg m^2]: the constant diagonal of D(q)."""
        return self.drive_inertia + self.arm_inertia + 0.5 * self.rod_mass * self.arm_length**2


# ---------------------------------------------------------------------------
# Compiled kernels. x = (x, z), q = (q1, q2). Side of leg i: s = -1 (i=0), +1 (i=1).
# ---------------------------------------------------------------------------


@njit(cache=True)
def _ik(p, x, mode, q_out):
    """Inverse kinematics into q_out; returns OK or UNREACHABLE."""
    L = p[P_L]
    l = p[P_LR]
    for i in range(2):
        s = -1.0 if i == 0 else 1.0
        dx = x[0] - s * (p[P_A] - p[P_B])
        dz = x[1]
        R = math.sqrt(dx * dx + dz * dz)
        if R < 1e-12:
            return UNREACHABLE
        k = (R * R + L * L - l * l) / (2.0 * L)
        c = k / R
        if c > 1.0 or c < -1.0:
            return UNREACHABLE
        phi = math.atan2(dz, s * dx)
        q_out[i] = -phi - mode[i] * math.acos(c)
        # wrap to (-pi, pi]
        q_out[i] = math.atan2(math.sin(q_out[i]), math.cos(q_out[i]))
    return OK


@njit(cache=True)
def _leg(p, q, i):
    """Leg i at arm angle q_i: side s (-1 left, +1 right), cos q_i, sin q_i and the elbow (bx, bz)."""
    s = -1.0 if i == 0 else 1.0
    L = p[P_L]
    c = math.cos(q[i])
    sn = math.sin(q[i])
    return s, c, sn, s * p[P_A] + L * s * c, -L * sn


@njit(cache=True)
def _elbow(p, q, i):
    _, _, _, bx, bz = _leg(p, q, i)
    return bx, bz


@njit(cache=True)
def _fk_elbows(p, bx0, bz0, bx1, bz1, assembly):
    """Plate centre from the two elbows (intersection of two circles of radius l): (status, x, z)."""
    b = p[P_B]
    l = p[P_LR]
    # centres where the plate centre must lie at distance l from
    c0x, c0z = bx0 + b, bz0
    c1x, c1z = bx1 - b, bz1
    ddx = c1x - c0x
    ddz = c1z - c0z
    d = math.sqrt(ddx * ddx + ddz * ddz)
    h = 0.5 * d
    if d < 1e-12 or h >= l:
        return UNREACHABLE, 0.0, 0.0
    w = math.sqrt(l * l - h * h)
    nx, nz = -ddz / d, ddx / d  # unit normal to c0->c1
    if nz * assembly < 0.0:
        nx, nz = -nx, -nz
    return OK, 0.5 * (c0x + c1x) + w * nx, 0.5 * (c0z + c1z) + w * nz


@njit(cache=True)
def _fk(p, q, assembly, x_out):
    """Forward kinematics into x_out; returns OK or UNREACHABLE."""
    bx0, bz0 = _elbow(p, q, 0)
    bx1, bz1 = _elbow(p, q, 1)
    st, x0, x1 = _fk_elbows(p, bx0, bz0, bx1, bz1, assembly)
    if st == OK:
        x_out[0] = x0
        x_out[1] = x1
    return st


@njit(cache=True)
def _closure_leg(p, s, c, sn, bx, bz, x0, x1):
    """Row i of the closure A x' = B q': r_i = (rx, rz), tangent t_i = dB_i/dq_i = (tx, tz), B_ii = r_i . t_i."""
    L = p[P_L]
    rx = x0 + s * p[P_B] - bx
    rz = x1 - bz
    tx = -L * s * sn
    tz = -L * c
    return rx, rz, tx, tz, rx * tx + rz * tz


@njit(cache=True)
def _jacobian_scalars(p, r0x, r0z, b0, r1x, r1z, b1):
    """J = A^-1 B (x' = J q') from the closure rows: (status, J00, J01, J10, J11, det A)."""
    det = r0x * r1z - r0z * r1x
    if abs(det) < 1e-9 * p[P_LR] * p[P_LR]:
        return SINGULAR, 0.0, 0.0, 0.0, 0.0, det
    return OK, r1z / det * b0, -r0z / det * b1, -r1x / det * b0, r0x / det * b1, det


@njit(cache=True)
def _jacobian_dot_scalars(p, s0, c0, sn0, r0x, r0z, t0x, t0z, s1, c1, sn1, r1x, r1z, t1x, t1z, det,
                          J00, J01, J10, J11, qd0, qd1):
    """J' = A^-1 (B' - A' J), from differentiating A x' = B q': (Jd00, Jd01, Jd10, Jd11)."""
    L = p[P_L]
    xd0 = J00 * qd0 + J01 * qd1
    xd1 = J10 * qd0 + J11 * qd1
    a00 = xd0 - t0x * qd0  # rows of A' (r_i')
    a01 = xd1 - t0z * qd0
    a10 = xd0 - t1x * qd1
    a11 = xd1 - t1z * qd1
    bd0 = a00 * t0x + a01 * t0z + r0x * (-L * s0 * c0 * qd0) + r0z * (L * sn0 * qd0)  # B_ii'
    bd1 = a10 * t1x + a11 * t1z + r1x * (-L * s1 * c1 * qd1) + r1z * (L * sn1 * qd1)
    m00 = bd0 - (a00 * J00 + a01 * J10)  # M = B' - A' J
    m01 = 0.0 - (a00 * J01 + a01 * J11)
    m10 = 0.0 - (a10 * J00 + a11 * J10)
    m11 = bd1 - (a10 * J01 + a11 * J11)
    return ((r1z * m00 - r0z * m10) / det, (r1z * m01 - r0z * m11) / det,
            (-r1x * m00 + r0x * m10) / det, (-r1x * m01 + r0x * m11) / det)


@njit(cache=True)
def _kinematics(p, q, qd, assembly):
    """Everything the dynamics needs at (q, q'), without arrays: (status, x0, x1, J (4), J' (4), cos q (2))."""
    s0, c0, sn0, bx0, bz0 = _leg(p, q, 0)
    s1, c1, sn1, bx1, bz1 = _leg(p, q, 1)
    st, x0, x1 = _fk_elbows(p, bx0, bz0, bx1, bz1, assembly)
    if st != OK:
        return st, x0, x1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, c0, c1
    r0x, r0z, t0x, t0z, b0 = _closure_leg(p, s0, c0, sn0, bx0, bz0, x0, x1)
    r1x, r1z, t1x, t1z, b1 = _closure_leg(p, s1, c1, sn1, bx1, bz1, x0, x1)
    st, J00, J01, J10, J11, det = _jacobian_scalars(p, r0x, r0z, b0, r1x, r1z, b1)
    if st != OK:
        return st, x0, x1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, c0, c1
    Jd00, Jd01, Jd10, Jd11 = _jacobian_dot_scalars(p, s0, c0, sn0, r0x, r0z, t0x, t0z, s1, c1, sn1, r1x, r1z, t1x,
                                                   t1z, det, J00, J01, J10, J11, qd[0], qd[1])
    return OK, x0, x1, J00, J01, J10, J11, Jd00, Jd01, Jd10, Jd11, c0, c1


@njit(cache=True)
def _jacobian(p, q, x, J):
    """Forward Jacobian J = A^-1 B (x' = J q') at (q, x = FK(q)); returns OK or SINGULAR."""
    s0, c0, sn0, bx0, bz0 = _leg(p, q, 0)
    s1, c1, sn1, bx1, bz1 = _leg(p, q, 1)
    r0x, r0z, t0x, t0z, b0 = _closure_leg(p, s0, c0, sn0, bx0, bz0, x[0], x[1])
    r1x, r1z, t1x, t1z, b1 = _closure_leg(p, s1, c1, sn1, bx1, bz1, x[0], x[1])
    st, J[0, 0], J[0, 1], J[1, 0], J[1, 1], _ = _jacobian_scalars(p, r0x, r0z, b0, r1x, r1z, b1)
    return st


@njit(cache=True)
def _jacobian_dot(p, q, qd, x, J, Jd):
    """J' = A^-1 (B' - A' J) at (q, q', x = FK(q)). J must hold J(q)."""
    s0, c0, sn0, bx0, bz0 = _leg(p, q, 0)
    s1, c1, sn1, bx1, bz1 = _leg(p, q, 1)
    r0x, r0z, t0x, t0z, b0 = _closure_leg(p, s0, c0, sn0, bx0, bz0, x[0], x[1])
    r1x, r1z, t1x, t1z, b1 = _closure_leg(p, s1, c1, sn1, bx1, bz1, x[0], x[1])
    det = r0x * r1z - r0z * r1x
    Jd[0, 0], Jd[0, 1], Jd[1, 0], Jd[1, 1] = _jacobian_dot_scalars(
        p, s0, c0, sn0, r0x, r0z, t0x, t0z, s1, c1, sn1, r1x, r1z, t1x, t1z, det, J[0, 0], J[0, 1], J[1, 0], J[1, 1],
        qd[0], qd[1])


@njit(cache=True)
def _dynamics_scalars(p, q, qd, assembly):
    """D(q) and h = C q' + G + f at (q, q') as scalars: (status, D00, D01, D10, D11, h0, h1)."""
    st, x0, x1, J00, J01, J10, J11, Jd00, Jd01, Jd10, Jd11, c0, c1 = _kinematics(p, q, qd, assembly)
    if st != OK:
        return st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    m = p[P_MP] + p[P_MF] + p[P_PAY]
    L = p[P_L]
    ieq = p[P_IDRV] + p[P_IA] + 0.5 * p[P_MF] * L * L
    g = p[P_G]
    a0 = Jd00 * qd[0] + Jd01 * qd[1]  # J' q'
    a1 = Jd10 * qd[0] + Jd11 * qd[1]
    arm_g = g * (p[P_CA] * p[P_MA] + 0.5 * p[P_MF]) * L
    D00 = m * (J00 * J00 + J10 * J10) + ieq
    D01 = m * (J00 * J01 + J10 * J11)
    D10 = m * (J01 * J00 + J11 * J10)
    D11 = m * (J01 * J01 + J11 * J11) + ieq
    h0 = (m * (J00 * a0 + J10 * a1) + (-arm_g * c0 + m * g * J10)
          + (p[P_FV] * qd[0] + p[P_FD] * math.tanh(qd[0] / p[P_VS])))
    h1 = (m * (J01 * a0 + J11 * a1) + (-arm_g * c1 + m * g * J11)
          + (p[P_FV] * qd[1] + p[P_FD] * math.tanh(qd[1] / p[P_VS])))
    return OK, D00, D01, D10, D11, h0, h1


@njit(cache=True)
def _dynamics_terms(p, q, qd, assembly, D, h):
    """D(q) and h = C q' + G + f at (q, q') into D (2 x 2), h (2,); returns a status code."""
    st, D[0, 0], D[0, 1], D[1, 0], D[1, 1], h[0], h[1] = _dynamics_scalars(p, q, qd, assembly)
    return st


@njit(cache=True)
def _forward_dynamics(p, q, qd, tau, assembly, qdd):
    """q'' = D^-1 (tau - C q' - G - f); returns a status code. Allocation-free (the plant's RK4
    calls it 16 times per control period)."""
    st, D00, D01, D10, D11, h0, h1 = _dynamics_scalars(p, q, qd, assembly)
    if st != OK:
        return st
    r0 = tau[0] - h0
    r1 = tau[1] - h1
    det = D00 * D11 - D01 * D10
    qdd[0] = (D11 * r0 - D01 * r1) / det
    qdd[1] = (-D10 * r0 + D00 * r1) / det
    return OK


@njit(cache=True)
def _motion_kinematics(p, mode, assembly, lo, hi, X, Q, XF, J):
    """Pass 1 of ``Par2.joint_motion``, per sample k: Q[k] = IK(X[k]), the joint limits [lo, hi],
    XF[k] = FK(Q[k]) and J[k] = J(Q[k]) (at XF[k], as ``Par2.jacobian``). Returns the first sample that
    fails one of them (or is not finite), -1 if none."""
    for k in range(X.shape[0]):
        if not (math.isfinite(X[k, 0]) and math.isfinite(X[k, 1])):
            return k
        if _ik(p, X[k], mode, Q[k]) != OK:
            return k
        if Q[k, 0] < lo or Q[k, 0] > hi or Q[k, 1] < lo or Q[k, 1] > hi:
            return k
        if _fk(p, Q[k], assembly, XF[k]) != OK or _jacobian(p, Q[k], XF[k], J[k]) != OK:
            return k
    return -1


@njit(cache=True)
def _motion_jacobian_dot(p, Q, Qd, XF, J, Jd):
    """Pass 2 of ``Par2.joint_motion``: Jd[k] = J'(Q[k], Qd[k]) (as ``Par2.jacobian_derivative``)."""
    for k in range(Q.shape[0]):
        _jacobian_dot(p, Q[k], Qd[k], XF[k], J[k], Jd[k])


def _at_x(x) -> str:
    return f"point x = ({x[0]:.4f}, {x[1]:.4f}) m"


def _at_q(q) -> str:
    return f"configuration q = {np.degrees(q)} deg"


def _check(status: int, where, value) -> None:
    """Raise the error of a non-OK kernel status, naming ``where(value)`` (formatted only then)."""
    if status == OK:
        return
    what = where(value)
    if status == UNREACHABLE:
        raise WorkspaceError(f"PAR2: {what} is outside the workspace (the closure equations have no solution)")
    if status == SINGULAR:
        raise SingularityError(f"PAR2: {what} is at a parallel singularity (rods aligned)")



# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Par2:
    """The PAR2 robot: immutable parameters plus the functions of its model.

    Units: m, rad, s, kg, N.m. Points are 1-D arrays: x = (x, z), q = (q1, q2).
    """

    params: Par2Params = field(default_factory=Par2Params)
    name: str = "par2"
    n_joints: int = 2
    n_dof: int = 2

    def __post_init__(self):
        """ConfigError (naming the field) for a geometry without a workspace (``validation.check_workspace``):
        the Python API refuses what a scenario file would."""
        object.__setattr__(self, "_p", self.params.vector())
        object.__setattr__(self, "_mode", np.asarray(self.params.working_mode, dtype=float))
        _check_workspace(self)

    @property
    def p(self) -> np.ndarray:
        """Packed parameter vector for the compiled kernels (read-only copy semantics: do not mutate)."""
        return self._p

    def with_params(self, **changes) -> "Par2":
        return Par2(self.params.replace(**changes))

    # -- kinematics ---------------------------------------------------------
    def inverse_kinematics(self, x) -> np.ndarray:
        """Joint angles q [rad] of the plate position x = (x, z) [m], in the working mode of ``params``."""
        x = _as_vec(x, 2, "x")
        q = np.empty(2)
        _check(_ik(self._p, x, self._mode, q), _at_x, x)
        return q

    def forward_kinematics(self, q) -> np.ndarray:
        """Plate position x = (x, z) [m] of the joint angles q [rad], in the assembly mode of ``params``."""
        q = _as_vec(q, 2, "q")
        x = np.empty(2)
        _check(_fk(self._p, q, float(self.params.assembly_mode), x), _at_q, q)
        return x

    def jacobian(self, q) -> np.ndarray:
        """Forward Jacobian J(q) (2x2), x' = J q'."""
        q = _as_vec(q, 2, "q")
        x = self.forward_kinematics(q)
        J = np.empty((2, 2))
        _check(_jacobian(self._p, q, x, J), _at_q, q)
        return J

    def jacobian_derivative(self, q, qd) -> np.ndarray:
        """J'(q, q') = dJ/dt (2x2), so that x'' = J q'' + J' q'."""
        q = _as_vec(q, 2, "q")
        qd = _as_vec(qd, 2, "qd")
        x = self.forward_kinematics(q)
        J = self.jacobian(q)
        Jd = np.empty((2, 2))
        _jacobian_dot(self._p, q, qd, x, J, Jd)
        return Jd

    def joint_motion(self, X, Xd, Xdd, t=None):
        """Joint motion (Q, Qd, Qdd) (N x 2) [rad, rad/s, rad/s^2] of the plate motion X, Xd, Xdd (N x 2):
        q = IK(x), q' = J^-1 x', q'' = J^-1 (x'' - J' q') (the forward Jacobian, x' = J q'), every sample
        checked as ``workspace.contains`` does (a solution in the working mode, the joint limits, the
        inverse condition number >= ``workspace.min_conditioning``, FK(q) back at x). The kinematics are
        compiled, the 2x2 solves and the condition numbers batched in numpy: ~100x faster than sample by
        sample. t (N,) [s], optional: only to name the time of a bad sample. Raises WorkspaceError naming
        the first sample outside the workspace (its time or index and its point)."""
        X, Xd, Xdd = (np.ascontiguousarray(np.asarray(a, dtype=float)) for a in (X, Xd, Xdd))
        for name, a in (("X", X), ("Xd", Xd), ("Xdd", Xdd)):
            if a.ndim != 2 or a.shape[1] != 2 or a.shape[0] != X.shape[0]:
                raise ValueError(f"{name} must be N x 2 with the same N as X {X.shape}, got shape {a.shape}")
        if not (np.all(np.isfinite(Xd)) and np.all(np.isfinite(Xdd))):
            raise ValueError(f"{self.name}: non-finite plate velocity or acceleration in the motion")
        N = X.shape[0]
        Q, XF, J, Jd = np.empty((N, 2)), np.empty((N, 2)), np.empty((N, 2, 2)), np.empty((N, 2, 2))
        lo, hi = self.params.joint_limits
        bad = _motion_kinematics(self._p, self._mode, float(self.params.assembly_mode), float(lo), float(hi), X, Q,
                                 XF, J)
        m = N if bad < 0 else bad  # the samples before the first failure: the checks numpy does
        ok = np.ones(m, bool)
        if m:
            sv = np.linalg.svd(J[:m], compute_uv=False)
            ok = (sv[:, -1] / sv[:, 0] >= Par2Workspace.min_conditioning) & np.all(
                np.abs(XF[:m] - X[:m]) <= 1e-9 + 1e-5 * np.abs(X[:m]), axis=1)  # np.allclose(FK(q), x, atol=1e-9)
        if not np.all(ok) or bad >= 0:
            k = int(np.argmin(ok)) if not np.all(ok) else bad
            pt = ", ".join(f"{v:.4f}" for v in X[k])
            where = f"t = {float(np.asarray(t, float).reshape(-1)[k]):.4f} s" if t is not None else f"sample {k}"
            raise WorkspaceError(f"{self.name}: the trajectory leaves the workspace at {where}, point ({pt}) m")
        Qd = np.linalg.solve(J, Xd[:, :, None])[:, :, 0]
        _motion_jacobian_dot(self._p, Q, Qd, XF, J, Jd)
        Qdd = np.linalg.solve(J, Xdd[:, :, None] - Jd @ Qd[:, :, None])[:, :, 0]
        return Q, Qd, Qdd

    # -- dynamics -----------------------------------------------------------
    def _terms(self, q, qd):
        D = np.empty((2, 2))
        h = np.empty(2)
        _check(_dynamics_terms(self._p, q, qd, float(self.params.assembly_mode), D, h), _at_q, q)
        return D, h

    def mass_matrix(self, q) -> np.ndarray:
        """D(q) of eq. (2) [kg m^2]: I_drv + I_a + I_f + J^T M_p J."""
        q = _as_vec(q, 2, "q")
        return self._terms(q, np.zeros(2))[0]

    def bias_torque(self, q, qd) -> np.ndarray:
        """C(q, q') q' + G(q) + f(q') [N.m], everything but D q''."""
        return self._terms(_as_vec(q, 2, "q"), _as_vec(qd, 2, "qd"))[1]

    def gravity_torque(self, q) -> np.ndarray:
        """G(q) [N.m]: the joint torques that hold the robot still against gravity."""
        q = _as_vec(q, 2, "q")
        no_friction = Par2(self.params.replace(viscous_friction=0.0, dry_friction=0.0))
        return no_friction._terms(q, np.zeros(2))[1]

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """tau = D q'' + C q' + G + f [N.m], eq. (1)-(2)."""
        D, h = self._terms(_as_vec(q, 2, "q"), _as_vec(qd, 2, "qd"))
        return D @ _as_vec(qdd, 2, "qdd") + h

    def forward_dynamics(self, q, qd, tau) -> np.ndarray:
        """q'' = D^-1 (tau - C q' - G - f) [rad/s^2], eq. (1)."""
        q = _as_vec(q, 2, "q")
        qd = _as_vec(qd, 2, "qd")
        tau = _as_vec(tau, 2, "tau")
        qdd = np.empty(2)
        _check(_forward_dynamics(self._p, q, qd, tau, float(self.params.assembly_mode), qdd), _at_q, q)
        return qdd

    def kinetic_energy(self, q, qd) -> float:
        """T = 1/2 q'^T D(q) q' [J]."""
        qd = _as_vec(qd, 2, "qd")
        return 0.5 * float(qd @ self.mass_matrix(q) @ qd)

    def plate_acceleration(self, q, qd, qdd) -> np.ndarray:
        """x'' = J q'' + J' q' [m/s^2]."""
        return self.jacobian(q) @ _as_vec(qdd, 2, "qdd") + self.jacobian_derivative(q, qd) @ _as_vec(qd, 2, "qd")

    # -- workspace ----------------------------------------------------------
    @property
    def workspace(self) -> "Par2Workspace":
        return Par2Workspace(self)

    def conditioning(self, q) -> float:
        """Inverse condition number of J(q) in (0, 1]: 0 at a singularity."""
        s = np.linalg.svd(self.jacobian(q), compute_uv=False)
        return float(s[-1] / s[0])


@dataclass(frozen=True)
class Par2Workspace:
    """Points the robot reaches within its joint limits, away from singularities.

    A point is inside when the inverse kinematics has a solution in the working mode, both
    joints are within ``joint_limits``, and the inverse condition number of J is at least
    ``min_conditioning`` (0.1 by default: J amplifies a joint-rate error at most 10x
    more in one direction than in another).
    """

    robot: Par2
    min_conditioning: float = 0.1
    box: tuple[float, float, float, float] = (-0.6, 0.6, -1.35, -0.25)
    """(x_min, x_max, z_min, z_max) [m]: the box that ``sample`` draws from (contains the workspace)."""

    def contains(self, x) -> bool:
        try:
            q = self.robot.inverse_kinematics(x)
            lo, hi = self.robot.params.joint_limits
            if np.any(q < lo) or np.any(q > hi):
                return False
            if self.robot.conditioning(q) < self.min_conditioning:
                return False
            # the FK must give back the same point (same assembly mode)
            return bool(np.allclose(self.robot.forward_kinematics(q), x, atol=1e-9))
        except WorkspaceError:
            return False

    def check(self, x) -> np.ndarray:
        """Return q = IK(x), or raise WorkspaceError naming x if it is not inside."""
        if not self.contains(x):
            x = np.asarray(x, dtype=float)
            raise WorkspaceError(
                f"PAR2: point x = ({x[0]:.4f}, {x[1]:.4f}) m is outside the workspace "
                f"(unreachable, beyond the joint limits or too close to a singularity)"
            )
        return self.robot.inverse_kinematics(x)

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n x 2) drawn uniformly from the workspace by rejection in ``box``."""
        out = np.empty((n, 2))
        k = 0
        x0, x1, z0, z1 = self.box
        for _ in range(1000 * max(n, 1)):
            if k == n:
                break
            x = np.array([rng.uniform(x0, x1), rng.uniform(z0, z1)])
            if self.contains(x):
                out[k] = x
                k += 1
        if k < n:
            raise WorkspaceError("PAR2: could not sample the workspace (is it empty with these parameters?)")
        return out
