"""The elastic plants' compiled kernels (numba): the state derivative of the model (E1)-(E5) of
``plant/elastic.py``, the RK4 advance over one control period and the outputs, for the Delta family
and the five-bar, and the parameter vector e they read (``_elastic_vector``, indices ``E_*``)::

    tau_s,i  = k (theta_i - q_i) + c (theta_i' - q_i')                               (E1)
    J_m theta_i'' = tau_m,i - tau_f(theta_i') - tau_s,i                              (E2)
    mechanism: the rigid plant's dynamics on the arm-side robot under tau_s          (E3)
    tau_f(v) = f_v v + f_d tanh(v / v_s)                                             (E4)
    work' = tau_m . theta',  loss' = c |theta' - q'|^2 + tau_f(theta') . theta'      (E5)

tau_m is the motors' torque: the drives' tau (the current loop's state), or with the drive errors
packed in e from E_DRV on, (1 + e_j) tau_j + tau_cog,j(theta_j) (plant/drive_errors.py, D1).

(loss' also - the passive joints' friction power, where e carries it after the drive errors, from
``packed_end(e, E_DRV, n)``: plant/passive_friction.py; on the five-bar its torques Q join tau_s in E3)

With play (plant/play.py) packed last in e from e[E_PLAY] on (E_PLAY: 0 without it), (E1) becomes the
dead-zone spring tau_s,i = k dz(theta_i - q_i) + c g (theta_i' - q_i') (P1) and the loss' term
c g |theta' - q'|^2 (P4); without it the kernels take E1's own branch (bit for bit).

With a compliant plate mount (plant/structure.py, S1-S6) packed last in e from e[E_STRUCT] on
(E_STRUCT: 0 without it), the Delta family's pa is the chain's (no plate mass), the state ends with
[u, u'] (u = x_p - x), the mount's force acts on the chain's end point and its damping loss joins loss'.

States (SI): Delta family (n legs) y = [x (3), x' (3), theta (n), theta' (n), tau (n), work, loss];
five-bar y = [q (2), q' (2), theta (2), theta' (2), tau (2), work, loss]. The mechanism is the rigid
plants' own code (``plant_legs_kernel`` / ``plate_derivative``, ``par2_mechanism_derivative``) and the
integrator theirs (``rk4_advance``). The plants that call these are ``plant/elastic.py``; the
compiled loops call them directly (``simulation.delta_loop``, ``simulation.par2_loop``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..robots.delta_family import LEG_PITCH, OK, W_CQ, W_Q, W_SQ, W_TS, W_W, joint_friction, plant_legs_kernel
from ..robots.par2 import Par2, _fk, _jacobian, _jacobian_dot
from .delta_plant import plate_derivative, rk4_advance
from .drive_errors import drive_errors_on, drive_torque, packed_end
from .elastic_params import Transmission
from .par2_plant import R_PF, par2_mechanism_derivative
from .passive_friction import par2_passive_friction, passive_friction_legs
from .play import dead_zone
from .structure import add_plate, mount_force_legs, mount_rates

def _elastic_vector(robot, tr: Transmission) -> np.ndarray:
    """e = [k, c, J_m, 1 / J_m, f_v, f_d, v_s, mode, play offset, mount offset]: what the kernels read
    besides the arm-side robot (mode: the five-bar's assembly mode; 0 for the Delta family, whose kernels
    do not read it; the play and the plate mount's offsets: 0, set by the plant when it appends them,
    plant/play.py, plant/structure.py)."""
    pr = robot.params
    mode = float(pr.assembly_mode) if isinstance(robot, Par2) else 0.0
    return np.array([tr.stiffness, tr.damping, tr.motor_inertia, 1.0 / tr.motor_inertia, pr.viscous_friction,
                     pr.dry_friction, pr.dry_friction_velocity, mode, 0.0, 0.0])


E_K, E_C, E_JM, E_IJM, E_FV, E_FD, E_VS, E_MODE, E_PLAY, E_STRUCT = range(10)
E_DRV = 10
"""where the drive errors (``drive_errors.pack``) start in the plants' e (``_elastic_vector`` + them); the
passive-joint friction vector may follow them (from ``packed_end(e, E_DRV, n)``)."""
E_RTS = 2
"""the row of the elastic PAR2 kernels' scratch R that holds the spring torques."""


# ---------------------------------------------------------------------------
# Delta family: compiled kernels
# ---------------------------------------------------------------------------

# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_family.py, "Compiled kernels".


@njit(cache=True, inline="always")
def _angle_from(q_ref, c_ref, s_ref, cq, sq):
    """q from its cosine and sine, given a nearby angle q_ref (cosine c_ref, sine s_ref):
    q = q_ref + atan2(sin(q - q_ref), cos(q - q_ref)), the atan by its series when
    |tan(q - q_ref)| < 0.1 (15th order: error < 1e-18 rad), which is ~30x cheaper than atan2 and
    the case within a control period (q moves < 0.01 rad)."""
    sn = sq * c_ref - cq * s_ref
    cs = cq * c_ref + sq * s_ref
    if cs > 0.0 and abs(sn) < 0.1 * cs:
        t = sn / cs
        t2 = t * t
        phi = t * (1.0 - t2 * (1.0 / 3.0 - t2 * (0.2 - t2 * (1.0 / 7.0 - t2 * (1.0 / 9.0 - t2 * (
            1.0 / 11.0 - t2 * (1.0 / 13.0 - t2 / 15.0)))))))
    else:
        phi = math.atan2(sn, cs)
    return q_ref + phi


@njit(cache=True, error_model="numpy", inline="always")
def elastic_delta_derivative(pa, e, src, tau, R, K, o, W):
    """K[o:o + 8 + 3n] = dy/dt of the elastic Delta-family state src = [x, x', theta, theta', tau, work,
    loss] under the applied motor torques tau (n,): (x', x'', theta', theta'', 0, tau . theta', loss rate).

    pa: the arm-side robot's packed vector (``arm_side_robot``: J_m off the joint inertia, no
    friction); e: ``_elastic_vector``; R (3, n): a nearby arm angle per leg and its cosine and
    sine (``_angle_from``); W: the per-leg scratch (``leg_scratch``), left holding the legs'
    geometry, the arm angles q (row W_Q), q' (W_W) and the spring torques (W_TS).

    The mechanism is the rigid plant's code (``plant_legs_kernel``, ``plant_plate_kernel``) on pa
    with the spring torques (E1) in place of the motor torques and no friction (E3); between the
    two the spring torques are formed from the legs' q and q'. Returns OK, UNREACHABLE or SINGULAR."""
    n = tau.shape[0]
    st = plant_legs_kernel(pa, src, W)
    if st != OK:
        return st
    # spring torques (E1) and motors (E2)
    k, c, ijm, fv, fd, vs = e[E_K], e[E_C], e[E_IJM], e[E_FV], e[E_FD], e[E_VS]
    drv = e.shape[0] > E_DRV and drive_errors_on(e, E_DRV)
    po = int(e[E_PLAY])  # the play's offset (plant/play.py), 0: none
    P = LEG_PITCH
    pw = 0.0
    loss = 0.0
    for i in range(n):
        qi = _angle_from(R[0, i], R[1, i], R[2, i], W[W_CQ * P + i], W[W_SQ * P + i])
        th = src[6 + i]
        thd = src[6 + n + i]
        dv = thd - W[W_W * P + i]
        fr = joint_friction(fv, fd, vs, thd)
        if po:  # the dead-zone spring (P1) and its damping loss (P4)
            z, g = dead_zone(e, po, n, i, th - qi)
            ts = k * z + c * g * dv
            loss += c * g * dv * dv + fr * thd
        else:
            ts = k * (th - qi) + c * dv
            loss += c * dv * dv + fr * thd
        tm = drive_torque(e, E_DRV, n, i, tau[i], th) if drv else tau[i]  # the motor's torque (D1), at the rotor angle
        K[o + 6 + i] = thd
        K[o + 6 + n + i] = (tm - fr - ts) * ijm
        K[o + 6 + 2 * n + i] = 0.0
        pw += tm * thd
        W[W_Q * P + i] = qi
        W[W_TS * P + i] = ts
    fo = packed_end(e, E_DRV, n) if e.shape[0] > E_DRV else E_DRV  # where the passive friction starts, if any
    so = int(e[E_STRUCT])  # the plate mount's offset (plant/structure.py), 0: none; it follows the play
    if fo < (po if po else so if so else e.shape[0]):  # the passive joints' friction (plant/passive_friction.py)
        loss -= passive_friction_legs(pa, e, fo, src[3], src[4], src[5], W)
    f0 = f1 = f2 = 0.0
    if so:  # the mount's force on the chain's end point (S1, S3) and its damping loss (S5)
        f0, f1, f2, ml = mount_force_legs(e, so, src, W)
        loss += ml
    st = plate_derivative(pa, False, src, K, o, W)  # the mechanism under the spring torques (E3)
    if st != OK:
        return st
    if so:  # the plate body (S2)
        mount_rates(pa, e, so, src, f0, f1, f2, K, o)
    K[o + 6 + 3 * n] = pw
    K[o + 7 + 3 * n] = loss
    return OK


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_delta_advance(pa, e, y, u, ftab, dt, nsub, K, yt, tau0, tau, R, W):
    """nsub RK4 sub-steps of dt on the elastic state y with the command u held (``rk4_advance``, as
    ``delta_advance``: ftab the current loop's factors, K[0:m] holding f(y) on entry when tc > 0).
    K (4 m,), yt (m,), tau0, tau (n,): scratch; R: the reference angles of
    ``elastic_delta_derivative`` (set by ``elastic_delta_outputs``). Returns the first non-OK status."""
    n = u.shape[0]
    return rk4_advance(elastic_delta_derivative, pa, e, y, u, ftab, dt, nsub, 6 + 2 * n, ftab[0] == 1.0, K, yt, tau0,
                       tau, R, W)


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_delta_outputs(pa, e, y, R, q_out, qd_out, xdd_out, K, W):
    """Arm angles q, their velocities q' and the plate acceleration x'' at y; leaves f(y) in K[0:m] for
    the next ``elastic_delta_advance`` and moves the reference angles R to q."""
    n = q_out.shape[0]
    it = 6 + 2 * n
    st = elastic_delta_derivative(pa, e, y, y[it:it + n], R, K, 0, W)
    if st != OK:
        return st
    xdd_out[0] = K[3]
    xdd_out[1] = K[4]
    xdd_out[2] = K[5]
    if e[E_STRUCT]:  # the plate body's x_p'' = x'' + u'' (plant/structure.py)
        add_plate(e, int(e[E_STRUCT]), y, xdd_out, K)
    P = LEG_PITCH
    for i in range(n):
        q_out[i] = W[W_Q * P + i]
        qd_out[i] = W[W_W * P + i]
        R[0, i] = W[W_Q * P + i]
        R[1, i] = W[W_CQ * P + i]
        R[2, i] = W[W_SQ * P + i]
    return OK


# ---------------------------------------------------------------------------
# Five-bar (PAR2): compiled kernels
# ---------------------------------------------------------------------------


@njit(cache=True, error_model="numpy", inline="always")
def elastic_par2_derivative(pa, e, src, tau, R, K, o, W):
    """K[o:o + 12] = dy/dt of y = [q, q', theta, theta', tau, work, loss] under the applied torques
    tau (2,): the arm-side robot pa's dynamics (``par2._forward_dynamics``, no friction) under the
    spring torques (E1, E3), the motors (E2). e: ``_elastic_vector`` with the assembly mode at
    E_MODE (+ the drive errors, the passive friction and the play, each if on); with a passive-joint
    friction the mechanism sees tau_s + Q (F5 of plant/passive_friction.py, in R[R_PF]) and its
    dissipation joins the loss. R (5, 2): scratch (q, q', tau_s, q'', tau_s + Q), left holding tau_s in
    R[E_RTS] = R[2]; W: unused (``rk4_advance``'s signature). Returns OK or the dynamics' status."""
    k, c, ijm, fv, fd, vs = e[E_K], e[E_C], e[E_IJM], e[E_FV], e[E_FD], e[E_VS]
    drv = e.shape[0] > E_DRV and drive_errors_on(e, E_DRV)
    po = int(e[E_PLAY])  # the play's offset (plant/play.py), 0: none
    ts = R[E_RTS]
    pw = 0.0
    loss = 0.0
    for i in range(2):
        thd = src[6 + i]
        dv = thd - src[2 + i]
        fr = joint_friction(fv, fd, vs, thd)
        if po:  # the dead-zone spring (P1) and its damping loss (P4)
            z, g = dead_zone(e, po, 2, i, src[4 + i] - src[i])
            ts[i] = k * z + c * g * dv
            loss += c * g * dv * dv + fr * thd
        else:
            ts[i] = k * (src[4 + i] - src[i]) + c * dv
            loss += c * dv * dv + fr * thd
        tm = drive_torque(e, E_DRV, 2, i, tau[i], src[4 + i]) if drv else tau[i]  # the motor's torque (D1)
        K[o + 4 + i] = thd
        K[o + 6 + i] = (tm - fr - ts[i]) * ijm
        K[o + 8 + i] = 0.0
        pw += tm * thd
    mech = ts
    fo = packed_end(e, E_DRV, 2) if e.shape[0] > E_DRV else E_DRV  # where the passive friction starts, if any
    if fo < (po if po else e.shape[0]):  # the passive joints' friction (plant/passive_friction.py), after the drive errors
        st, Q0, Q1, power = par2_passive_friction(pa, e, fo, e[E_MODE], src)
        if st != OK:
            return st
        mech = R[R_PF]
        mech[0] = ts[0] + Q0
        mech[1] = ts[1] + Q1
        loss -= power
    st = par2_mechanism_derivative(pa, e[E_MODE], src, mech, R, K, o)  # under the spring torques (E3)
    if st != OK:
        return st
    K[o + 10] = pw
    K[o + 11] = loss
    return OK


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_par2_advance(pa, e, y, u, ftab, dt, nsub, K, yt, tau0, tau, R):
    """nsub RK4 sub-steps of dt on the elastic PAR2 state y (12,) with the command u held
    (``rk4_advance``, as ``par2_advance``). K (48,), yt (12,), tau0, tau (2,), R (5, 2): scratch.
    Returns the first non-OK status."""
    return rk4_advance(elastic_par2_derivative, pa, e, y, u, ftab, dt, nsub, 8, False, K, yt, tau0, tau, R, R)


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_par2_outputs(pa, e, y, x_out, xdd_out, K, R, J, Jd):
    """Plate position and acceleration x'' = J q'' + J' q' at y (q'' of the elastic dynamics); R (5, 2)
    and K (12 or more,): ``elastic_par2_derivative``'s, left holding tau_s and f(y); J, Jd (2, 2): scratch."""
    st = elastic_par2_derivative(pa, e, y, y[8:10], R, K, 0, R)
    if st != OK:
        return st
    mode = e[E_MODE]
    st = _fk(pa, y[0:2], mode, x_out)
    if st != OK:
        return st
    st = _jacobian(pa, y[0:2], x_out, J)
    if st != OK:
        return st
    _jacobian_dot(pa, y[0:2], y[2:4], x_out, J, Jd)
    for i in range(2):
        xdd_out[i] = J[i, 0] * K[2] + J[i, 1] * K[3] + Jd[i, 0] * y[2] + Jd[i, 1] * y[3]
    return OK
