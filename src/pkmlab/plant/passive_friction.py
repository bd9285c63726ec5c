"""Friction in the passive joints of the Delta family (elbows and plate joints) and of the five-bar PAR2
(elbows and plate joints, or the one end joint), mapped through the kinematics: a plant option, off by
default (``DeltaFamilyPlant(passive_friction=...)``, ``ElasticDeltaPlant(..., passive_friction=...)``,
``Par2Plant(..., passive_friction=...)``, ``ElasticPar2Plant(..., passive_friction=...)``, a scenario's
``[plant.passive_friction]``). The five-bar's model is in its own section below ("The five-bar").

Units: N m, N m s/rad, rad/s, W. The motor-side friction of ``delta_parameters`` (f_v, f_d) acts on
the actuated joints; this acts on the 2 n passive joints, which the thin-rod forearm of
``delta_dynamics`` (a rod from the elbow B_i to the plate joint C_i) treats as spherical joints.

Passive joint rates. Leg i: arm axis a_i = (-sin alpha_i, cos alpha_i, 0) (t_i = dB_i/dq_i =
a_i x (B_i - A_i)), forearm r_i = C_i - B_i (|r_i| = l), its rate r_i' = x' - t_i q_i' (q_i' = J_i x').
The forearm's angular velocity is taken as the one without spin about its own axis,
omega_f,i = r_i x r_i' / l^2 [rad/s] (the least-norm angular velocity that moves the rod; its spin is
idle in the rigid model). The plate only translates (Delta family), so the relative angular velocities
are

    elbow (forearm relative to arm):         w_E,i = omega_f,i - q_i' a_i
    plate joint (forearm relative to plate): w_P,i = omega_f,i

both linear in x': w_k = A_k x'.

Friction law (each joint isotropic, as a ball joint's; the 1-D law along the relative rotation):

    tau_k = -[ (f_c + f_s exp(-(|w_k| / v_st)^2)) tanh(|w_k| / v_s) / |w_k| + f_v ] w_k     [N m]

f_c Coulomb torque [N m] (smoothed by tanh over v_s [rad/s], like the motor friction), f_v viscous
[N m s/rad], f_s the Stribeck excess (breakaway torque f_c + f_s at rest, decaying over v_st [rad/s];
0: no Stribeck term). At w_k = 0 the factor tanh(|w| / v_s) / |w| is its limit 1 / v_s (smooth).

Generalised force on the plate coordinates (virtual power): Q = sum_k A_k^T tau_k, per leg
    Q_i = g_i - J_i^T (t_i . g_i + tau_E,i . a_i),   g_i = (tau_E,i + tau_P,i) x r_i / l^2,
so Q . x' = sum_k tau_k . w_k = -sum_k c_k |w_k|^2 <= 0 (c_k >= 0, the bracket above): the joints only
dissipate. The plants add Q to the plate's equation (``delta_dynamics``) by subtracting it from each
leg's row W_BX..W_BZ, and integrate the dissipated energy in the state: the rigid plant in a last
entry (``passive_loss``), the elastic one in its ``loss`` (with the transmission's), so work =
kinetic + potential (+ spring) energy change + the motor-side losses + the passive loss.

Plausible ranges (the paper gives no number; estimates from catalogue friction coefficients, at a
representative joint load, since the model's torques do not depend on the joint force):
- ball joints / rod ends (spherical plain bearings, tau = mu F r_ball): mu ~ 0.03-0.2 (PTFE liner to
  steel on steel, e.g. SKF "Spherical plain bearings and rod ends" catalogue), r_ball 3-8 mm, F of
  50-500 N on a small fast Delta: f_c ~ 0.01-0.1 N m;
- needle or ball bearings at an elbow (tau = mu F d / 2, mu ~ 0.001-0.005: SKF rolling bearings
  catalogue, "Friction"): f_c ~ 1e-3 - 1e-2 N m per bearing, more with seals and preload;
- viscous: grease shear in such joints, of the order of 1e-4 - 1e-3 N m s/rad.
Default: all 0 (off: every plant unchanged bit for bit). ``TYPICAL``, the values the docs and tests
use as "plausible": f_c = 0.03 N m and f_v = 3e-4 N m s/rad at both kinds, no Stribeck, v_s = 0.02 rad/s
(the motor friction's smoothing velocity of R4) -- the middle of the ranges above, chosen, not measured.

The five-bar (PAR2, robots/par2.py; state q = (q_1, q_2), side s_1 = -1, s_2 = +1). Every passive joint
is a revolute joint about the plane's normal, so each relative rate is a scalar [rad/s]. Angles are
measured in the plane xOz from +x towards +z (one convention for every link): the arm's angle alpha_i of
B_i - A_i = L (s_i cos q_i, -sin q_i) has rate

    alpha_i' = -s_i q_i'                                                                  (F1)

(q_i is positive downwards on both sides, mirrored on the left). The rod r_i = C_i - B_i (|r_i| = l,
C_i = x + (s_i b, 0), x = FK(q)) has the absolute angle theta_i = atan2(r_iz, r_ix). Differentiating the
closure |r_i| = l is what gives the plate velocity x' = J q' (par2.py, J = A^-1 B); the rod's rate is
then r_i' = x' - t_i q_i' (t_i = dB_i/dq_i) and, the plane's cross product r x v = r_x v_z - r_z v_x,

    theta_i' = r_i x r_i' / |r_i|^2 = (r_i x J q') / |r_i|^2 - k_i q_i',   k_i = (r_i x t_i) / |r_i|^2      (F2)

linear in q'. The passive joints and their relative rates w_k = A_k q' (A_k (1, 2) rows):

    elbow i (rod i relative to arm i):              w_E,i = theta_i' - alpha_i' = theta_i' + s_i q_i'
    plate joint i (rod i relative to the plate):    w_P,i = theta_i'          (b > 0: the plate translates)
    end joint (rod 1 relative to rod 2):            w_P   = theta_1' - theta_2'  (b = 0)              (F3)

In the leg's own convention (phi_i the rod's angle measured as q_i is) w_E,i = -s_i (phi_i' - q_i'):
the same magnitude. Which joints exist at the plate depends on the geometry: with b > 0 the rods end
on a plate that only translates (par2.py: on the real robot two passive arms keep it in its plane), at
two joints C_i, each turning by theta_i'; with b = 0 (the classic five-bar, par2.py) the two rods meet
at one joint, which turns by theta_1' - theta_2'. The parameters: ``elbow_*`` at both elbows, ``ball_*``
at the plate joints (each) or the end joint; the same friction law as above, in one dimension,

    tau_k = -c_k(|w_k|) w_k,   c_k the bracket above (f_c, f_v, f_s of the joint's kind)          (F4)

The generalised torques on the joint-space dynamics D q'' + h = tau_m + Q (eq. 1 of par2.py; the elastic
plant: tau_s + Q in E3) by virtual power, Q = sum_k A_k^T tau_k: with T_i the torque on theta_i'
(T_i = tau_E,i + tau_P,i at plate joints; T_1 = tau_E,1 + tau_P, T_2 = tau_E,2 - tau_P at the end joint)
and m = sum_i T_i (-r_iz, r_ix) / |r_i|^2,

    Q_j = (J^T m)_j - T_j k_j + s_j tau_E,j                                                         (F5)
    Q . q' = sum_k tau_k w_k = -sum_k c_k w_k^2 <= 0                                                (F6)

The rigid plant adds Q to the motor torques the mechanism sees and integrates -Q . q' in a last state
entry (``Par2Plant.passive_loss``: y = [q, q', tau, work, loss]), the elastic plant adds it to the spring
torques and to its ``loss`` (E5), so work = kinetic + gravity (+ spring) energy change + the losses.
The kinematics are evaluated again for Q (FK, J) at each RK4 stage: about 1.7-1.9 x the cost of a
period with the option on, nothing with it off.

Plausible ranges for PAR2 (direct drives of ~500 N m, arms of 0.28 m: joint loads F of ~0.2-1.5 kN
over a 20 G cycle; the paper gives no number): PAR2's passive joints are revolute, on rolling bearings
(ball or needle bearings, shaft d of 10-20 mm), whose running torque is M = mu F d / 2 with mu ~
0.0015 (deep groove ball), 0.0020 (angular contact), 0.0025 (needle roller with cage) (SKF rolling
bearings catalogue, "Friction", the constant-coefficient estimate): 1.5e-3 - 4e-2 N m per joint, plus
the seals' M_seal = K_S1 d_s^beta + K_S2 (same catalogue; of the order of 5e-3 - 1.5e-2 N m per
contact seal at d_s of 12-20 mm) and more with preloaded pairs: f_c ~ 2e-3 - 5e-2 N m; viscous (grease
drag) 1e-4 - 1e-3 N m s/rad; no Stribeck data (a rolling bearing's breakaway torque is close to its
running torque: f_s 0). ``TYPICAL_PAR2``: f_c = 0.02 N m, f_v = 5e-4 N m s/rad at every joint, chosen in
these ranges, not measured. The torque does not grow with the joint load here (a limitation, as for
the Delta family).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..robots.delta_dynamics import (LEG_PITCH, TANH_ONE, TANH_SMALL, W_BT, W_BX, W_BY, W_BZ, W_J0, W_J1, W_J2, W_TX,
                                     W_TY, W_TZ, W_W, _TP, _TQ, leg_scratch, plant_legs_kernel)
from ..robots.delta_parameters import LG_CA, LG_SA, N_LEG, N_SCALAR, OK, P_N
from ..robots.par2 import OK as P2_OK, P_B as P2_B
from ..robots.par2 import _closure_leg as _p2_closure_leg, _fk_elbows as _p2_fk_elbows
from ..robots.par2 import _jacobian_scalars as _p2_jacobian_scalars, _leg as _p2_leg
from ..errors import ConfigError
from ..validation import check_in_range, check_positive

# the packed vector of ``PassiveFrictionParams.vector()``
PF_EC, PF_EV, PF_ES, PF_BC, PF_BV, PF_BS, PF_VST, PF_VS = range(8)
N_PF = 8
_FIELDS = ("elbow_coulomb", "elbow_viscous", "elbow_stribeck", "ball_coulomb", "ball_viscous", "ball_stribeck")


@dataclass(frozen=True)
class PassiveFrictionParams:
    """Friction of the passive joints (module docstring): per joint kind, ``elbow_*`` (forearm-arm)
    and ``ball_*`` (forearm-plate). On the five-bar: ``elbow_*`` at both elbows (rod-arm), ``ball_*`` at
    each rod-plate joint (plate_half_width b > 0) or at the one end joint between the rods (b = 0).

    *_coulomb: f_c [N m] in [0, 10]; *_viscous: f_v [N m s/rad] in [0, 1]; *_stribeck: f_s [N m] in
    [0, 10], the breakaway torque's excess over f_c; stribeck_velocity v_st [rad/s] and
    smoothing_velocity v_s [rad/s] (the tanh of the Coulomb term), in (0, 100]. All coefficients 0:
    off (``active`` False)."""

    elbow_coulomb: float = 0.0
    elbow_viscous: float = 0.0
    elbow_stribeck: float = 0.0
    """The elbows' (forearm-arm) f_c [N m], f_v [N m s/rad] and f_s [N m]; plausible f_c 0.01-0.1 (ball
    joints) or 1e-3 - 1e-2 (rolling bearings), f_v 1e-4 - 1e-3; f_s 0: no Stribeck term."""
    ball_coulomb: float = 0.0
    ball_viscous: float = 0.0
    ball_stribeck: float = 0.0
    """The plate joints' (forearm-plate) f_c, f_v, f_s, in the same units and ranges."""
    stribeck_velocity: float = 0.1
    smoothing_velocity: float = 0.02
    """v_st [rad/s]: the Stribeck excess decays as exp(-(|w| / v_st)^2), chosen (no data); v_s [rad/s]: the
    Coulomb term's tanh(|w| / v_s), as R4's motor friction's (``dry_friction_velocity``)."""

    def __post_init__(self):
        """Coulomb and Stribeck torques in [0, 10] N.m, viscous in [0, 1] N.m.s/rad, velocities in (0, 100] rad/s."""
        for name in _FIELDS:
            hi, unit = (1.0, "N.m.s/rad") if name.endswith("viscous") else (10.0, "N.m")
            check_in_range(self, name, getattr(self, name), 0.0, hi, unit)
        for name in ("stribeck_velocity", "smoothing_velocity"):
            check_positive(self, name, getattr(self, name), "rad/s")
            check_in_range(self, name, getattr(self, name), 0.0, 100.0, "rad/s")

    @property
    def active(self) -> bool:
        """Whether any coefficient is non-zero (inactive: the plant runs without the option)."""
        return any(getattr(self, f) > 0.0 for f in _FIELDS)

    def vector(self) -> np.ndarray:
        """The packed vector the kernels read (PF_* indices)."""
        return np.array([self.elbow_coulomb, self.elbow_viscous, self.elbow_stribeck, self.ball_coulomb,
                         self.ball_viscous, self.ball_stribeck, self.stribeck_velocity, self.smoothing_velocity])


TYPICAL = PassiveFrictionParams(elbow_coulomb=0.03, elbow_viscous=3e-4, ball_coulomb=0.03, ball_viscous=3e-4)
"""Plausible values for a small fast Delta (module docstring): chosen, not measured."""
TYPICAL_PAR2 = PassiveFrictionParams(elbow_coulomb=0.02, elbow_viscous=5e-4, ball_coulomb=0.02, ball_viscous=5e-4)
"""Plausible values for the five-bar PAR2's passive revolute joints (rolling bearings; module docstring,
"The five-bar"): chosen, not measured."""


@njit(cache=True, inline="always")
def _friction_factor(fc, fv, fs, vst, vs, w2):
    """c >= 0 with tau = -c w for a joint at |w|^2 = w2 (module docstring's bracket). tanh(|w| / v_s) / |w|
    as the motor friction's tanh (``joint_friction``): 1 / |w| from TANH_ONE on, libm's tanh between,
    and below TANH_SMALL Cephes' rational divided through, (1 + z P(z) / Q(z)) / v_s (z = (|w| / v_s)^2):
    no 0 / 0 at rest."""
    a = math.sqrt(w2)
    r = a / vs
    if r >= TANH_ONE:
        h = 1.0 / a
    elif r < TANH_SMALL:
        z = r * r
        h = (1.0 + z * ((_TP[0] * z + _TP[1]) * z + _TP[2]) / (((z + _TQ[0]) * z + _TQ[1]) * z + _TQ[2])) / vs
    else:
        h = math.tanh(r) / a
    f = fc + fs * math.exp(-(a / vst) ** 2) if fs > 0.0 else fc
    return f * h + fv


@njit(cache=True, error_model="numpy", inline="always")
def _leg_rates(p, W, i, n):
    """(omega_f (3), q', a (2: the arm axis' x, y; a_z = 0), r (3), l^2) of leg i from the scratch W."""
    P = LEG_PITCH
    S = N_SCALAR + N_LEG * n
    bt = W[W_BT * P + i]
    rx, ry, rz = W[W_J0 * P + i] * bt, W[W_J1 * P + i] * bt, W[W_J2 * P + i] * bt  # J_i = r / (r . t)
    w = W[W_W * P + i]
    return rx, ry, rz, w, -p[S + LG_SA * n + i], p[S + LG_CA * n + i], rx * rx + ry * ry + rz * rz


@njit(cache=True, error_model="numpy")
def passive_rates_kernel(p, s, W, out):
    """The passive joint rates at the state s = (x, x'): out[i, 0:3] = w_E,i (elbow), out[i, 3:6] =
    w_P,i (plate joint) [rad/s]. Leaves the legs in W. Returns the legs' status."""
    st = plant_legs_kernel(p, s, W)
    if st != OK:
        return st
    n = int(p[P_N])
    P = LEG_PITCH
    for i in range(n):
        rx, ry, rz, w, ax, ay, l2 = _leg_rates(p, W, i, n)
        dx = s[3] - W[W_TX * P + i] * w
        dy = s[4] - W[W_TY * P + i] * w
        dz = s[5] - W[W_TZ * P + i] * w
        ox = (ry * dz - rz * dy) / l2
        oy = (rz * dx - rx * dz) / l2
        oz = (rx * dy - ry * dx) / l2
        out[i, 0] = ox - w * ax
        out[i, 1] = oy - w * ay
        out[i, 2] = oz
        out[i, 3] = ox
        out[i, 4] = oy
        out[i, 5] = oz
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def passive_friction_legs(p, e, eo, v0, v1, v2, W):
    """Add each leg's generalised passive friction force Q_i (module docstring) at the plate velocity
    (v0, v1, v2) to the plate equation's right-hand side, by subtracting it from W's rows W_BX..W_BZ
    (the legs of ``plant_legs_kernel``); e[eo:eo + N_PF]: ``PassiveFrictionParams.vector()`` (in the
    plants' vectors after the drive errors: eo = ``drive_errors.packed_end``). Returns the friction power
    sum_k tau_k . w_k <= 0 [W]."""
    n = int(p[P_N])
    P = LEG_PITCH
    ec, ev, es, bc, bv, bs = e[eo + PF_EC], e[eo + PF_EV], e[eo + PF_ES], e[eo + PF_BC], e[eo + PF_BV], e[eo + PF_BS]
    vst, vs = e[eo + PF_VST], e[eo + PF_VS]
    power = 0.0
    for i in range(n):
        rx, ry, rz, w, ax, ay, l2 = _leg_rates(p, W, i, n)
        tx, ty, tz = W[W_TX * P + i], W[W_TY * P + i], W[W_TZ * P + i]
        dx = v0 - tx * w
        dy = v1 - ty * w
        dz = v2 - tz * w
        il2 = 1.0 / l2
        ox = (ry * dz - rz * dy) * il2  # omega_f = r x r' / l^2 = w_P
        oy = (rz * dx - rx * dz) * il2
        oz = (rx * dy - ry * dx) * il2
        ex_, ey_, ez_ = ox - w * ax, oy - w * ay, oz  # w_E
        wE2 = ex_ * ex_ + ey_ * ey_ + ez_ * ez_
        wP2 = ox * ox + oy * oy + oz * oz
        cE = _friction_factor(ec, ev, es, vst, vs, wE2)
        cP = _friction_factor(bc, bv, bs, vst, vs, wP2)
        power -= cE * wE2 + cP * wP2
        # g = (tau_E + tau_P) x r / l^2 with tau = -c w; Q = g - J^T (t . g + tau_E . a)
        sx = -(cE * ex_ + cP * ox)
        sy = -(cE * ey_ + cP * oy)
        sz = -(cE * ez_ + cP * oz)
        gx = (sy * rz - sz * ry) * il2
        gy = (sz * rx - sx * rz) * il2
        gz = (sx * ry - sy * rx) * il2
        k = tx * gx + ty * gy + tz * gz - cE * (ex_ * ax + ey_ * ay)
        W[W_BX * P + i] -= gx - W[W_J0 * P + i] * k
        W[W_BY * P + i] -= gy - W[W_J1 * P + i] * k
        W[W_BZ * P + i] -= gz - W[W_J2 * P + i] * k
    return power


@njit(cache=True, error_model="numpy")
def passive_friction_force_kernel(p, e, s, W, Q):
    """The generalised passive friction force Q [N] (3,) at the state s = (x, x'), and its power [W]
    (returned; NaN where the legs do not close). For tests and analysis: the plant folds it into W."""
    if plant_legs_kernel(p, s, W) != OK:
        return np.nan
    n = int(p[P_N])
    P = LEG_PITCH
    b = np.empty((3, n))
    for i in range(n):
        b[0, i], b[1, i], b[2, i] = W[W_BX * P + i], W[W_BY * P + i], W[W_BZ * P + i]
    power = passive_friction_legs(p, e, 0, s[3], s[4], s[5], W)
    for c, row in enumerate((W_BX, W_BY, W_BZ)):
        Q[c] = 0.0
        for i in range(n):
            Q[c] += b[c, i] - W[row * P + i]
    return power


# ---------------------------------------------------------------------------
# The five-bar (PAR2): planar revolute joints, scalar rates
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def _par2_rates(p, mode, src):
    """The five-bar's passive joint rates at src = [q (2), q' (2), ...] (module docstring, "The five-bar"):
    (status, w_E,1, w_E,2, theta_1', theta_2', k_1, k_2, J (4), r_1 / |r_1|^2 (2), r_2 / |r_2|^2 (2)),
    k_i = (r_i x t_i) / |r_i|^2 [-]. Status: the forward kinematics' or the Jacobian's (par2.py)."""
    s0, c0, sn0, bx0, bz0 = _p2_leg(p, src, 0)
    s1, c1, sn1, bx1, bz1 = _p2_leg(p, src, 1)
    st, x0, x1 = _p2_fk_elbows(p, bx0, bz0, bx1, bz1, mode)
    if st != P2_OK:
        return st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    r0x, r0z, t0x, t0z, b0 = _p2_closure_leg(p, s0, c0, sn0, bx0, bz0, x0, x1)
    r1x, r1z, t1x, t1z, b1 = _p2_closure_leg(p, s1, c1, sn1, bx1, bz1, x0, x1)
    st, J00, J01, J10, J11, _ = _p2_jacobian_scalars(p, r0x, r0z, b0, r1x, r1z, b1)
    if st != P2_OK:
        return st, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
    qd0, qd1 = src[2], src[3]
    vx = J00 * qd0 + J01 * qd1  # x' = J q'
    vz = J10 * qd0 + J11 * qd1
    il0 = 1.0 / (r0x * r0x + r0z * r0z)
    il1 = 1.0 / (r1x * r1x + r1z * r1z)
    u0x, u0z, u1x, u1z = r0x * il0, r0z * il0, r1x * il1, r1z * il1
    k0 = u0x * t0z - u0z * t0x
    k1 = u1x * t1z - u1z * t1x
    th0 = u0x * vz - u0z * vx - k0 * qd0  # theta_i' = r_i x (x' - t_i q_i') / |r_i|^2   (F2)
    th1 = u1x * vz - u1z * vx - k1 * qd1
    return (P2_OK, th0 + s0 * qd0, th1 + s1 * qd1, th0, th1, k0, k1, J00, J01, J10, J11,  # w_E,i   (F3)
            u0x, u0z, u1x, u1z)


@njit(cache=True, error_model="numpy", inline="always")
def par2_passive_friction(p, e, eo, mode, src):
    """The five-bar's generalised passive friction torques (Q_1, Q_2) [N m] on the joint-space dynamics
    (F5) at src = [q (2), q' (2), ...], and their power Q . q' = sum_k tau_k w_k <= 0 [W] (F6):
    (status, Q_1, Q_2, power). e[eo:eo + N_PF]: ``PassiveFrictionParams.vector()`` (in the PAR2 plants'
    vectors after the drive errors, as the Delta plants'); elbow_* at both elbows, ball_* at the plate
    joints (plate_half_width b > 0) or at the one end joint (b = 0); mode: the assembly mode."""
    (st, wE0, wE1, th0, th1, k0, k1, J00, J01, J10, J11,
     u0x, u0z, u1x, u1z) = _par2_rates(p, mode, src)
    if st != P2_OK:
        return st, 0.0, 0.0, 0.0
    ec, ev, es, bc, bv, bs = e[eo + PF_EC], e[eo + PF_EV], e[eo + PF_ES], e[eo + PF_BC], e[eo + PF_BV], e[eo + PF_BS]
    vst, vs = e[eo + PF_VST], e[eo + PF_VS]
    cE0 = _friction_factor(ec, ev, es, vst, vs, wE0 * wE0)
    cE1 = _friction_factor(ec, ev, es, vst, vs, wE1 * wE1)
    tE0, tE1 = -cE0 * wE0, -cE1 * wE1  # (F4)
    if p[P2_B] > 0.0:  # two plate joints, w_P,i = theta_i' (the plate translates)
        cP0 = _friction_factor(bc, bv, bs, vst, vs, th0 * th0)
        cP1 = _friction_factor(bc, bv, bs, vst, vs, th1 * th1)
        T0 = tE0 - cP0 * th0  # the torques on theta_1', theta_2'
        T1 = tE1 - cP1 * th1
        power = -(cE0 * wE0 * wE0 + cE1 * wE1 * wE1 + cP0 * th0 * th0 + cP1 * th1 * th1)
    else:  # one end joint between the two rods, w_P = theta_1' - theta_2'
        wP = th0 - th1
        cP = _friction_factor(bc, bv, bs, vst, vs, wP * wP)
        T0 = tE0 - cP * wP
        T1 = tE1 + cP * wP
        power = -(cE0 * wE0 * wE0 + cE1 * wE1 * wE1 + cP * wP * wP)
    mx = -(T0 * u0z + T1 * u1z)  # sum_i T_i d theta_i' / dx' = sum_i T_i (-r_iz, r_ix) / |r_i|^2
    mz = T0 * u0x + T1 * u1x
    Q0 = J00 * mx + J10 * mz - T0 * k0 - tE0  # + s_i tau_E,i: s_1 = -1, s_2 = +1   (F5)
    Q1 = J01 * mx + J11 * mz - T1 * k1 + tE1
    return P2_OK, Q0, Q1, power


@njit(cache=True, error_model="numpy")
def par2_passive_rates_kernel(p, mode, src, out):
    """out = (w_E,1, w_E,2, theta_1', theta_2') [rad/s] at src = [q, q'] (the plate joints' rates are
    theta_i', the end joint's theta_1' - theta_2'); returns the kinematics' status."""
    st, wE0, wE1, th0, th1, _, _, _, _, _, _, _, _, _, _ = _par2_rates(p, mode, src)
    out[0], out[1], out[2], out[3] = wE0, wE1, th0, th1
    return st


@njit(cache=True, error_model="numpy")
def par2_passive_force_kernel(p, e, mode, src, Q):
    """Q [N m] (2,) and the power [W] (returned; NaN off the workspace) of the friction e[0:N_PF] at src."""
    st, Q[0], Q[1], power = par2_passive_friction(p, e, 0, mode, src)
    return power if st == P2_OK else np.nan


def checked(owner, value) -> "PassiveFrictionParams | None":
    """A plant's ``passive_friction`` field: PassiveFrictionParams or None, else ConfigError."""
    if value is not None and not isinstance(value, PassiveFrictionParams):
        raise ConfigError(f"{type(owner).__name__}.passive_friction: expected PassiveFrictionParams or None, got "
                          f"{type(value).__name__}")
    return value


def vector_of(value: "PassiveFrictionParams | None") -> np.ndarray:
    """What the kernels read: the packed vector if the friction is active, else an empty array (off)."""
    return value.vector() if value is not None and value.active else np.zeros(0)


def passive_joint_rates(robot, x, xd) -> np.ndarray:
    """(n, 2, 3): the elbow's (index 0) and the plate joint's (1) relative angular velocity [rad/s] of
    each leg of the Delta-family ``robot`` at the plate position x [m] and velocity xd [m/s]."""
    n = robot.n_joints
    out = np.empty((n, 6))
    s = np.concatenate([np.asarray(x, float), np.asarray(xd, float)])
    if passive_rates_kernel(robot.p, s, leg_scratch(n), out) != OK:
        robot.workspace.check(s[0:3])
        raise ValueError(f"{robot.name}: no closure at x = {s[0:3]}")
    return out.reshape(n, 2, 3)


def passive_friction_force(robot, params: PassiveFrictionParams, x, xd) -> tuple[np.ndarray, float]:
    """(Q [N] (3,), power [W]) of the passive friction ``params`` at the plate state (x, x')."""
    Q = np.empty(3)
    s = np.concatenate([np.asarray(x, float), np.asarray(xd, float)])
    power = passive_friction_force_kernel(robot.p, params.vector(), s, leg_scratch(robot.n_joints), Q)
    return Q, float(power)


def par2_passive_joint_rates(robot, q, qd) -> np.ndarray:
    """(4,): the elbows' relative rates w_E,1, w_E,2 and the rods' absolute rates theta_1', theta_2'
    [rad/s] of the five-bar ``robot`` (``Par2``) at the joint angles q [rad] and rates qd [rad/s]
    (module docstring, F2-F3)."""
    out = np.empty(4)
    s = np.concatenate([np.asarray(q, float), np.asarray(qd, float)])
    if par2_passive_rates_kernel(robot.p, float(robot.params.assembly_mode), s, out) != P2_OK:
        raise ValueError(f"{robot.name}: no closure or a singular pose at q = {s[0:2]}")
    return out


def par2_passive_friction_force(robot, params: PassiveFrictionParams, q, qd) -> tuple[np.ndarray, float]:
    """(Q [N m] (2,), power [W]) of the passive friction ``params`` on the five-bar ``robot`` at (q, q')."""
    Q = np.empty(2)
    s = np.concatenate([np.asarray(q, float), np.asarray(qd, float)])
    power = par2_passive_force_kernel(robot.p, params.vector(), float(robot.params.assembly_mode), s, Q)
    return Q, float(power)


__all__ = ["PassiveFrictionParams", "TYPICAL", "N_PF", "checked", "vector_of", "passive_friction_legs", "passive_rates_kernel",
           "passive_friction_force_kernel", "passive_joint_rates", "passive_friction_force", "par2_passive_friction",
           "par2_passive_joint_rates", "par2_passive_friction_force", "TYPICAL_PAR2"]
