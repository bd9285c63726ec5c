"""pkmlab's state of a robot as MuJoCo's (qpos, qvel) of the model ``mjcf`` exports, and MuJoCo's exact
constrained acceleration of it (docs/mujoco.md, "The exact solve").

The exact solve: with M = mj_fullM, b = qfrc_bias (Coriolis, centrifugal, gravity), f = the applied and
passive generalised forces, and the loop closures g(qpos) = p_rod,i - p_plate,i = 0 (their Jacobian
J = jac(rod end on the rod) - jac(the same point on the plate), from mj_jac; J' v from mj_jacDot)::

    M a + b = f + J^T lambda,        J a = -J' v

solved in the null space of J (a = a_p + N z, a_p = -J^+ J' v, N^T M N z = N^T (f - b - M a_p)): exact
where MuJoCo's own solver softens the constraints, and well posed with the lumped model's near-massless
links. Imports mujoco (an optional part of pkmlab's import graph: only interop and the MuJoCo plant).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from .mjcf import Leg, legs, robot_kind


@dataclass
class Layout:
    """Where pkmlab's coordinates sit in a MuJoCo model of ``mjcf``: the addresses (qpos, dof) of the motor,
    twist (elastic; -1 otherwise), elbow and plate joints, the bodies and sites of each loop, the legs at the
    reference pose."""

    kind: str
    n: int
    legs: list[Leg]
    x_ref: np.ndarray
    motor_q: np.ndarray
    motor_v: np.ndarray
    twist_q: np.ndarray
    twist_v: np.ndarray
    elbow_q: np.ndarray
    elbow_v: np.ndarray
    plate_q: np.ndarray
    plate_v: np.ndarray
    rod_body: np.ndarray
    plate_body: int
    rod_site: np.ndarray
    plate_site: np.ndarray

    @classmethod
    def of(cls, model, robot, x_ref) -> "Layout":
        kind = robot_kind(robot)
        lg = legs(robot, x_ref)
        n = len(lg)

        def adr(names, what):
            out = []
            for nm in names:
                jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, nm)
                out.append(-1 if jid < 0 else (model.jnt_qposadr[jid] if what == "q" else model.jnt_dofadr[jid]))
            return np.array(out, dtype=int)

        motors = [f"motor_{i}" for i in range(n)]
        twists = [f"twist_{i}" for i in range(n)]
        elbows = [f"elbow_{i}" for i in range(n)]
        plate = ["plate_x", "plate_y", "plate_z"] if kind == "delta" else ["plate_x", "plate_z"]
        xr = np.asarray(x_ref, float)
        return cls(kind, n, lg, xr, adr(motors, "q"), adr(motors, "v"), adr(twists, "q"), adr(twists, "v"),
                   adr(elbows, "q"), adr(elbows, "v"), adr(plate, "q"), adr(plate, "v"),
                   np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, f"rod_{i}") for i in range(n)]),
                   mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "plate"),
                   np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"rod_end_{i}") for i in range(n)]),
                   np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, f"plate_att_{i}") for i in range(n)]))

    @property
    def elastic(self) -> bool:
        return bool(self.twist_q[0] >= 0)


def _cross(a, b) -> np.ndarray:
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _quat(axis, angle: float) -> np.ndarray:
    """The unit quaternion (w, x, y, z) of a rotation by ``angle`` [rad] about the unit ``axis``."""
    q = np.empty(4)
    mujoco.mju_axisAngle2Quat(q, np.asarray(axis, float), float(angle))
    return q


def _minimal_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The quaternion of the rotation of smallest angle taking the unit a to the unit b."""
    ax = _cross(a, b)
    s = math.sqrt(float(ax @ ax))
    if s < 1e-300:
        return np.array([1.0, 0.0, 0.0, 0.0])
    return _quat(ax / s, math.atan2(s, float(a @ b)))


def _rotate(q, v) -> np.ndarray:
    out = np.empty(3)
    mujoco.mju_rotVecQuat(out, np.asarray(v, float), q)
    return out


def _conj(q) -> np.ndarray:
    return np.array([q[0], -q[1], -q[2], -q[3]])


def set_state(lay: Layout, data, x, xd, q, qd, theta=None, thetad=None) -> None:
    """Write into data.qpos, data.qvel the state of pkmlab's plate x, x' [m, m/s] (PAR2: (x, z)) and arm
    angles q, q' [rad, rad/s] (consistent: q = IK(x), q' = J_m x'), the rotors theta, theta' (elastic; the
    arms otherwise): each rod's orientation the smallest rotation from its reference direction, without
    spin about its own axis (its angular velocity r x r' / |r|^2)."""
    x3 = np.asarray(x, float) if lay.kind == "delta" else np.array([x[0], 0.0, x[1]])
    xd3 = np.asarray(xd, float) if lay.kind == "delta" else np.array([xd[0], 0.0, xd[1]])
    xr3 = lay.x_ref if lay.kind == "delta" else np.array([lay.x_ref[0], 0.0, lay.x_ref[1]])
    for j, a in enumerate(lay.plate_q):
        data.qpos[a] = (x3 if lay.kind == "delta" else x3[[0, 2]])[j]
        data.qvel[lay.plate_v[j]] = (xd3 if lay.kind == "delta" else xd3[[0, 2]])[j]
    th = q if theta is None else theta
    thd = qd if thetad is None else thetad
    ez = np.array([0.0, 0.0, 1.0])
    for i, leg in enumerate(lay.legs):
        data.qpos[lay.motor_q[i]] = th[i]
        data.qvel[lay.motor_v[i]] = thd[i]
        if lay.elastic:
            data.qpos[lay.twist_q[i]] = q[i] - th[i]
            data.qvel[lay.twist_v[i]] = qd[i] - thd[i]
        L = math.sqrt(float((leg.elbow - leg.pivot) @ (leg.elbow - leg.pivot)))
        radial = _cross(leg.axis, ez)  # u_i = w_i x e_z; the arm at q: B = A + L (cos q u - sin q e_z)
        c, sn = math.cos(q[i]), math.sin(q[i])
        B = leg.pivot + L * (c * radial - sn * ez)
        t = L * (-sn * radial - c * ez)
        r = x3 + (leg.attach - xr3) - B
        rd = xd3 - t * qd[i]
        w_rel = _cross(r, rd) / float(r @ r) - leg.axis * qd[i]  # the rod's (no spin) less the arm's
        q_arm = _quat(leg.axis, q[i] - leg.q_ref)
        d_ref = leg.attach - leg.elbow
        d_ref = d_ref / math.sqrt(float(d_ref @ d_ref))
        d = r / math.sqrt(float(r @ r))
        if lay.kind == "delta":
            q_rod = _minimal_rotation(d_ref, d)
            ball = np.empty(4)
            mujoco.mju_mulQuat(ball, _conj(q_arm), q_rod)
            data.qpos[lay.elbow_q[i]:lay.elbow_q[i] + 4] = ball
            data.qvel[lay.elbow_v[i]:lay.elbow_v[i] + 3] = _rotate(_conj(q_rod), w_rel)  # the child's frame
        else:
            a = _rotate(q_arm, d_ref)
            data.qpos[lay.elbow_q[i]] = math.atan2(float(_cross(a, d)[1]), float(a @ d))
            data.qvel[lay.elbow_v[i]] = w_rel[1]


def closure_residuals(data, lay: Layout) -> np.ndarray:
    """The loop closures' residuals (n, 3) [m]: each rod's end minus its plate point (after mj_forward or
    mj_step's kinematics)."""
    return data.site_xpos[lay.rod_site] - data.site_xpos[lay.plate_site]


def closure_jacobians(model, data, lay: Layout):
    """(J, J' v, g): the loop closures' Jacobian (3 n x nv), its derivative times the velocity and the
    closure residuals g (3 n,) [m] (rod end minus plate point), at data's state (after mj_forward)."""
    nv = model.nv
    J = np.zeros((3 * lay.n, nv))
    Jdv = np.zeros(3 * lay.n)
    g = np.zeros(3 * lay.n)
    jr, jp, jdr, jdp = (np.zeros((3, nv)) for _ in range(4))
    for i in range(lay.n):
        p_rod = data.site_xpos[lay.rod_site[i]].copy()
        mujoco.mj_jac(model, data, jr, None, p_rod, int(lay.rod_body[i]))
        mujoco.mj_jac(model, data, jp, None, p_rod, lay.plate_body)
        mujoco.mj_jacDot(model, data, jdr, None, p_rod, int(lay.rod_body[i]))
        mujoco.mj_jacDot(model, data, jdp, None, p_rod, lay.plate_body)
        J[3 * i:3 * i + 3] = jr - jp
        Jdv[3 * i:3 * i + 3] = (jdr - jdp) @ data.qvel
        g[3 * i:3 * i + 3] = p_rod - data.site_xpos[lay.plate_site[i]]
    return J, Jdv, g


def exact_acceleration(model, data, lay: Layout, qfrc_applied) -> np.ndarray:
    """MuJoCo's exact constrained acceleration a (nv,) [SI] at data's state under the generalised forces
    ``qfrc_applied`` (nv,) besides the model's own passive ones (damping, springs): the module docstring's
    null-space solve."""
    data.qfrc_applied[:] = qfrc_applied
    data.ctrl[:] = 0.0
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    f = data.qfrc_applied + data.qfrc_passive - data.qfrc_bias
    J, Jdv, _ = closure_jacobians(model, data, lay)
    U, S, Vt = np.linalg.svd(J)
    r = int(np.sum(S > 1e-10 * S[0]))
    N = Vt[r:].T
    a_p = Vt[:r].T @ ((U[:, :r].T @ -Jdv) / S[:r])
    z = np.linalg.solve(N.T @ M @ N, N.T @ (f - M @ a_p))
    return a_p + N @ z


__all__ = ["Layout", "set_state", "closure_jacobians", "exact_acceleration"]
