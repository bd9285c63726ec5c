"""The closed-chain inverse-dynamics regressor tau = Y(q, q', q'') beta of the Delta family and PAR2.

Every model pkmlab simulates is linear in its mass, inertia and friction parameters once the
geometry (lengths, radii, leg angles), gravity g and the friction's smoothing velocity v_s are
fixed. ``regressor`` returns Y, one column per entry of the *standard parameter vector* beta
(``standard_parameters``: names, units, the robot's true values), built directly from the model's
own equations (written out below) and checked against the robot's own dynamics
(``tests/test_identification.py``: Y beta equals the inverse dynamics to 1e-10).

Standard parameters (the names as in the identification literature: Gautier & Khalil, BIRDy):

Delta family, n legs (p = 5 + 2 n)::

    M_p     [kg]       plate + extra hardware + payload (without the forearms)
    I_act   [kg m^2]   rotor of one motor
    mr_a    [kg m]     first moment of one arm about its pivot, c_a M_arm L (gravity only)
    f_v,i   [N m s/rad] viscous friction of motor i  (i = 1 .. n)
    f_c,i   [N m]      Coulomb friction of motor i, smoothed as f_c tanh(q' / v_s)
    M_f     [kg]       one forearm (the rod pair of one leg)
    I_arm   [kg m^2]   one arm about its pivot

PAR2 (p = 9): M_p (plate + payload), I_drv, mr_a (c_a M_a L), f_v,1, f_v,2, f_c,1, f_c,2, M_f (the
rod pair of one side), I_a.

The order is the base-parameter step's preference (``base.base_parameters`` keeps the earlier of
two dependent columns): plate, rotor, gravity moment and friction first, forearm and arm last, so a
regrouped parameter reads "M_p + 2 M_f" rather than "M_f + 0.5 M_p".

Models (``model=``):

* ``"plant"`` (Delta family): the simulated robot's rigid model, thin-rod forearms
  (``robots/delta_dynamics.py``, comment above ``plant_legs_kernel``). Its plate equation is
  linear in beta::

      sum_i J_i^T tau_i = F(x, x', x'')                       (J_i: row i of J_m, q' = J_m x')
      F = M_p (x'' + g e_z) + (I_act + I_arm) J_m^T q'' + J_m^T (tau_f + G_q)
          + M_f [ sum_i (R~_i x'' + c~_i) + (n / 2) g e_z ]
      R~_i x'' = L^2 / 3 J_i^T (J_i x'') + x'' / 3 + (t_i (J_i x'') + J_i^T (t_i . x'')) / 6
      c~_i = J_i^T (t_i . b_i) / 3 + b_i / 6,   b_i = t_i (J_i' x') - e_i q_i'^2
      G_q,i = -g cos q_i (mr_a + M_f L / 2),   tau_f,i = f_v,i q_i' + f_c,i tanh(q_i' / v_s)

  and the regressor's torque splits it as tau = H F_plate + (joint terms), H = (J_m^T)^+: the
  joint-space terms (rotor and arm inertia, friction, arm gravity) on their joint, the plate's and
  forearms' through H.
* ``"lumped"`` (Delta family): ``DeltaFamily.inverse_dynamics_lumped``, H2's half forearms,
  tau = H M_tot (x'' + g e_z) + I_tot q'' + tau_f + G_q, M_tot = M_p + n M_f / 2,
  I_tot = I_act + I_arm + M_f L^2 / 2.
* PAR2 (eq. (1)-(2) of Chemori et al. 2013, ``robots/par2.py``, the plant's own model):
  tau = m J^T (J q'' + J' q' + g e_z) + I_eq q'' - g (mr_a + M_f L / 2) cos q + tau_f,
  m = M_p + M_f, I_eq = I_drv + I_a + M_f L^2 / 2 (x' = J q').

A redundant robot (n > 3: R4) has one torque vector per motion only up to the null space of J_m^T:
the internal preload the controller chooses moves nothing. ``data_equation`` therefore projects
both sides on the range of J_m (P = H J_m^T), which is all the dynamics can tell.

Arrays: q, q', q'' (N, n) [rad, rad/s, rad/s^2]; Y (N n, p), rows sample-major (row k n + i is
joint i of sample k).
"""

from __future__ import annotations

import numpy as np

from ..errors import PkmlabError
from ..robots.delta_family import DeltaFamily
from ..robots.delta_kinematics import fk_kernel
from ..robots.delta_parameters import OK as DELTA_OK
from ..robots.par2 import OK as PAR2_OK
from ..robots.par2 import Par2, _kinematics


class IdentificationError(PkmlabError, ValueError):
    """Data or a model that identification cannot use (too short, NaN, not exciting, ...)."""


MODELS = ("plant", "lumped")


def _is_delta(robot) -> bool:
    return isinstance(robot, DeltaFamily)


def standard_parameters(robot) -> tuple[np.ndarray, list[str], list[str]]:
    """(beta, names, units) of the standard parameter vector (module docstring), beta the robot's own
    (true) values."""
    if _is_delta(robot):
        pr = robot.params
        n = robot.n_joints
        beta = [pr.plate_mass + pr.plate_extra_mass + pr.payload_mass, pr.actuator_inertia,
                pr.arm_com_ratio * pr.arm_mass * pr.arm_length]
        beta += [pr.viscous_friction] * n + [pr.dry_friction] * n + [pr.forearm_mass, pr.arm_inertia]
        names = ["M_p", "I_act", "mr_a"] + [f"f_v{i + 1}" for i in range(n)] + [f"f_c{i + 1}" for i in range(n)] \
            + ["M_f", "I_arm"]
        units = ["kg", "kg m^2", "kg m"] + ["N m s/rad"] * n + ["N m"] * n + ["kg", "kg m^2"]
        return np.array(beta), names, units
    if isinstance(robot, Par2):
        pr = robot.params
        beta = [pr.plate_mass + pr.payload_mass, pr.drive_inertia, pr.arm_com_ratio * pr.arm_mass * pr.arm_length,
                pr.viscous_friction, pr.viscous_friction, pr.dry_friction, pr.dry_friction, pr.rod_mass,
                pr.arm_inertia]
        names = ["M_p", "I_drv", "mr_a", "f_v1", "f_v2", "f_c1", "f_c2", "M_f", "I_a"]
        units = ["kg", "kg m^2", "kg m", "N m s/rad", "N m s/rad", "N m", "N m", "kg", "kg m^2"]
        return np.array(beta), names, units
    raise IdentificationError(f"no regressor for a {type(robot).__name__}: a DeltaFamily or a Par2 robot")


DESCRIPTIONS = {
    "M_p": "plate + payload mass", "I_act": "rotor inertia", "I_drv": "rotor inertia",
    "mr_a": "arm first moment c_a M_a L", "M_f": "forearm (rod pair) mass", "I_arm": "arm inertia about the pivot",
    "I_a": "arm inertia about the pivot",
}
"""Words for the standard parameters (friction: 'viscous / Coulomb friction of motor i')."""


def describe(name: str) -> str:
    if name.startswith("f_v"):
        return f"viscous friction of motor {name[3:]}"
    if name.startswith("f_c"):
        return f"Coulomb friction of motor {name[3:]}"
    return DESCRIPTIONS.get(name, name)


def _as_motion(robot, q, qd, qdd):
    n = robot.n_joints
    out = []
    for name, a in (("q", q), ("qd", qd), ("qdd", qdd)):
        a = np.asarray(a, dtype=float)
        if a.ndim == 1:
            a = a[None, :]
        if a.ndim != 2 or a.shape[1] != n:
            raise IdentificationError(f"{name} must be N x {n} (one column per motor), got shape {a.shape}")
        out.append(a)
    if not out[0].shape == out[1].shape == out[2].shape:
        raise IdentificationError(f"q, qd, qdd must have the same shape, got {out[0].shape}, {out[1].shape}, "
                                  f"{out[2].shape}")
    if not all(np.all(np.isfinite(a)) for a in out):
        raise IdentificationError("q, qd or qdd holds NaN or infinite values")
    return out


def left_inverse(J: np.ndarray) -> np.ndarray:
    """J^+ = (J^T J)^-1 J^T (N, 3, n) of a stack of full-column-rank J (N, n, 3): the pseudo-inverse by the
    normal equations, a batched 3 x 3 solve (~10x faster than numpy's batched SVD over a 10 kHz log);
    numpy's pinv unless every J^T J is well conditioned (cond(G) <= tr(G)^3 / det(G) < 1e8, since
    lambda_min >= det / lambda_max^2: else the normal equations would lose half the digits)."""
    Jt = J.transpose(0, 2, 1)
    G = Jt @ J
    tr = np.trace(G, axis1=1, axis2=2)
    if J.shape[2] == 3 and np.all(np.linalg.det(G) > 1e-8 * tr ** 3):
        return np.linalg.solve(G, Jt)
    return np.linalg.pinv(J)


def _delta_legs(robot, q, qd, qdd):
    """Per sample and leg the kinematics the regressor needs: x (N, 3) from the FK of q, x' and x''
    (least squares on q' = J_m x', q'' = J_m x'' + J_m' x'; exact on consistent data), J_m (N, n, 3),
    the tangents t = dB/dq and elbow offsets e = B - A (N, n, 3), J_i' x' (N, n)."""
    pr = robot.params
    p = robot.p
    N, n = q.shape
    X = np.empty((N, 3))
    x0 = np.zeros(3)
    for k in range(N):  # the FK from the previous sample's point (a sampled motion is continuous)
        st = fk_kernel(p, q[k], x0, k > 0, X[k])
        if st != DELTA_OK and k > 0:  # a jump (random states): from the closed form of legs 0-2
            st = fk_kernel(p, q[k], x0, False, X[k])
        if st != DELTA_OK:
            raise IdentificationError(f"{robot.name}: sample {k}: the forward kinematics of q = {q[k]} failed "
                                      f"(status {st}): not a configuration of this robot")
        x0 = X[k]
    al = np.asarray(pr.leg_angles)
    u = np.stack([np.cos(al), np.sin(al), np.zeros(n)], axis=1)  # (n, 3) radial directions
    h = np.asarray(pr.leg_heights if pr.leg_heights is not None else (0.0,) * n)
    A = np.asarray(pr.leg_base_radii)[:, None] * u + h[:, None] * np.array([0.0, 0.0, 1.0])
    Cp = np.asarray(pr.leg_plate_radii)[:, None] * u
    L = pr.arm_length
    cq, sq = np.cos(q), np.sin(q)
    ez = np.array([0.0, 0.0, 1.0])
    e = L * (cq[..., None] * u - sq[..., None] * ez)  # B - A
    t = L * (-sq[..., None] * u - cq[..., None] * ez)  # dB/dq
    r = X[:, None, :] + Cp[None] - (A[None] + e)  # C - B
    bt = np.einsum("kij,kij->ki", r, t)
    Jm = r / bt[..., None]
    Jp = left_inverse(Jm)  # (N, 3, n) = J_m^+
    Xd = np.einsum("kij,kj->ki", Jp, qd)  # x' = J_m^+ q'
    w = np.einsum("kij,kj->ki", Jm, Xd)  # q' consistent with x'
    rd = Xd[:, None, :] - t * w[..., None]
    btd = np.einsum("kij,kij->ki", rd, t) - np.einsum("kij,kij->ki", r, e) * w
    jdx = (np.einsum("kij,kj->ki", rd, Xd) - w * btd) / bt  # J_i' x'
    Xdd = np.einsum("kij,kj->ki", Jp, qdd - jdx)
    return X, Xd, Xdd, Jm, t, e, w, jdx


def _delta_regressor(robot, q, qd, qdd, model):
    pr = robot.params
    N, n = q.shape
    g = pr.gravity
    L = pr.arm_length
    vs = pr.dry_friction_velocity
    X, Xd, Xdd, Jm, t, e, w, jdx = _delta_legs(robot, q, qd, qdd)
    H = left_inverse(Jm).transpose(0, 2, 1)  # (N, n, 3) = (J_m^T)^+ = (J_m^+)^T
    ez = np.array([0.0, 0.0, 1.0])
    p = 5 + 2 * n
    Y = np.zeros((N, n, p))
    acc = Xdd + g * ez  # x'' + g e_z
    qdd_c = np.einsum("kij,kj->ki", Jm, Xdd) + jdx  # q'' of the motion (x, x', x'')
    cosq = np.cos(q)
    Y[:, :, 0] = np.einsum("kij,kj->ki", H, acc)  # M_p
    Y[:, :, 1] = qdd_c  # I_act
    Y[:, :, 2] = -g * cosq  # mr_a
    idx = np.arange(n)
    Y[:, idx, 3 + idx] = w  # f_v,i
    Y[:, idx, 3 + n + idx] = np.tanh(w / vs)  # f_c,i
    if model == "lumped":
        Y[:, :, 3 + 2 * n] = 0.5 * n * Y[:, :, 0] + 0.5 * L * L * qdd_c - 0.5 * L * g * cosq
    else:
        jx = np.einsum("kij,kj->ki", Jm, Xdd)  # J_i x''
        tx = np.einsum("kij,kj->ki", t, Xdd)  # t_i . x''
        b = t * jdx[..., None] - e * (w * w)[..., None]
        tb = np.einsum("kij,kij->ki", t, b)
        F = (L * L / 3.0 * np.einsum("kij,ki->kj", Jm, jx) + n / 3.0 * Xdd
             + (np.einsum("kij,ki->kj", t, jx) + np.einsum("kij,ki->kj", Jm, tx)) / 6.0
             + np.einsum("kij,ki->kj", Jm, tb) / 3.0 + b.sum(axis=1) / 6.0 + 0.5 * n * g * ez)
        Y[:, :, 3 + 2 * n] = np.einsum("kij,kj->ki", H, F) - 0.5 * L * g * cosq
    Y[:, :, 4 + 2 * n] = qdd_c  # I_arm
    return Y, Jm


def _par2_regressor(robot, q, qd, qdd):
    pr = robot.params
    p = robot.p
    N = q.shape[0]
    g, L, vs = pr.gravity, pr.arm_length, pr.dry_friction_velocity
    a = float(pr.assembly_mode)
    Y = np.zeros((N, 2, 9))
    J = np.empty((N, 2, 2))
    for k in range(N):
        st, x0, x1, J00, J01, J10, J11, Jd00, Jd01, Jd10, Jd11, c0, c1 = _kinematics(p, q[k], qd[k], a)
        if st != PAR2_OK:
            raise IdentificationError(f"{robot.name}: sample {k}: q = {q[k]} is outside the workspace or singular "
                                      f"(status {st})")
        J[k] = ((J00, J01), (J10, J11))
        xdd0 = J00 * qdd[k, 0] + J01 * qdd[k, 1] + Jd00 * qd[k, 0] + Jd01 * qd[k, 1]
        xdd1 = J10 * qdd[k, 0] + J11 * qdd[k, 1] + Jd10 * qd[k, 0] + Jd11 * qd[k, 1] + g  # + g e_z
        Y[k, 0, 0] = J00 * xdd0 + J10 * xdd1  # J^T (x'' + g e_z)
        Y[k, 1, 0] = J01 * xdd0 + J11 * xdd1
        Y[k, 0, 2] = -g * c0
        Y[k, 1, 2] = -g * c1
    Y[:, :, 1] = qdd  # I_drv
    Y[:, 0, 3], Y[:, 1, 4] = qd[:, 0], qd[:, 1]
    Y[:, 0, 5], Y[:, 1, 6] = np.tanh(qd[:, 0] / vs), np.tanh(qd[:, 1] / vs)
    Y[:, :, 7] = Y[:, :, 0] + 0.5 * L * L * qdd + 0.5 * L * Y[:, :, 2]  # M_f: on the plate, the elbow, gravity
    Y[:, :, 8] = qdd  # I_a
    return Y, J


def regressor_terms(robot, q, qd, qdd, model: str = "plant") -> tuple[np.ndarray, np.ndarray]:
    """(Y (N, n, p), J) with J the Jacobian of each sample: J_m (N, n, 3) of the Delta family, PAR2's
    forward J (N, 2, 2). ``regressor`` flattens Y."""
    if model not in MODELS:
        raise IdentificationError(f"model must be one of {MODELS}, got {model!r}")
    standard_parameters(robot)  # refuses other robots
    q, qd, qdd = _as_motion(robot, q, qd, qdd)
    if _is_delta(robot):
        return _delta_regressor(robot, q, qd, qdd, model)
    return _par2_regressor(robot, q, qd, qdd)


def regressor(robot, q, qd, qdd, model: str = "plant") -> tuple[np.ndarray, list[str]]:
    """(Y (N n, p), names): tau = Y beta (module docstring), rows sample-major. ``model``: the Delta
    family's "plant" (thin-rod forearms, the simulated robot) or "lumped" (H2); ignored for PAR2."""
    Y, _ = regressor_terms(robot, q, qd, qdd, model)
    return Y.reshape(-1, Y.shape[2]), standard_parameters(robot)[1]


def range_projectors(J: np.ndarray) -> np.ndarray | None:
    """P_k = H_k J_m,k^T (N, n, n), the orthogonal projector on the range of J_m (the torques that move
    the plate), for a redundant Delta (n > 3); None when every torque moves the robot (n = 3, PAR2)."""
    if J.shape[1] <= J.shape[2]:
        return None
    H = left_inverse(J).transpose(0, 2, 1)  # (J_m^T)^+
    return np.einsum("kij,klj->kil", H, J)


def data_equation(robot, q, qd, qdd, tau, model: str = "plant") -> tuple[np.ndarray, np.ndarray]:
    """(W (N n, p), y (N n,)): the observation matrix and the measured torques of the identification
    model y = W beta + residual, projected on the range of J_m for a redundant robot (``range_projectors``:
    the internal preload of R4's four motors carries no information on beta)."""
    Y, J = regressor_terms(robot, q, qd, qdd, model)
    tau = np.asarray(tau, dtype=float)
    if tau.shape != Y.shape[:2]:
        raise IdentificationError(f"tau must be N x {robot.n_joints} like q ({Y.shape[:2]}), got {tau.shape}")
    P = range_projectors(J)
    if P is not None:
        Y = np.einsum("kil,klp->kip", P, Y)
        tau = np.einsum("kil,kl->ki", P, tau)
    return Y.reshape(-1, Y.shape[2]), tau.reshape(-1)


__all__ = ["IdentificationError", "MODELS", "standard_parameters", "describe", "regressor", "regressor_terms",
           "left_inverse",
           "range_projectors", "data_equation"]
