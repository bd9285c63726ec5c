"""Sampled references: Cartesian x_d and joint q_d with their derivatives, consistent with each other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import WorkspaceError
from .cartesian import CartesianTrajectory


@dataclass(frozen=True)
class Reference:
    """References on the control grid t (N,): Cartesian (N x m) and joint (N x n) samples.

    Joint references come from the robot's inverse kinematics, q_d' = J^-1 x_d' and
    q_d'' = J^-1 (x_d'' - J' q_d') (non-redundant, forward Jacobian J), or q_d' = J_m x_d'
    and q_d'' = J_m x_d'' + J_m' x_d' (inverse Jacobian J_m, redundant robots).
    """

    t: np.ndarray
    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray

    def __len__(self) -> int:
        return self.t.size


@dataclass(frozen=True)
class HeldStart:
    """``trajectory`` delayed by ``hold`` seconds, resting at its first point meanwhile (the robot
    holds its initial position under feedback before the motion starts)."""

    trajectory: object
    hold: float

    def __post_init__(self):
        if self.hold < 0:
            raise ValueError(f"hold must be >= 0 s, got {self.hold}")

    @property
    def duration(self) -> float:
        return self.trajectory.duration + self.hold

    @property
    def dim(self) -> int:
        return self.trajectory.dim

    def sample(self, t):
        return self.trajectory.sample(np.maximum(np.asarray(t, dtype=float) - self.hold, 0.0))


def joint_reference(robot, traj: CartesianTrajectory, t: np.ndarray) -> Reference:
    """Sample ``traj`` (a CartesianTrajectory, VerticalOscillation or anything with ``sample``) at t
    and map it to the joints of ``robot``.

    Robots with a compiled ``joint_motion`` (the Delta family, PAR2) map all samples in one call (~1.5 us
    per sample, with the same workspace checks); any other robot goes sample by sample in Python.
    Raises WorkspaceError naming the first sample (time and point) outside the robot's workspace.
    """
    t = np.asarray(t, dtype=float)
    x, xd, xdd = traj.sample(t)
    if hasattr(robot, "joint_motion"):
        q, qd, qdd = robot.joint_motion(x, xd, xdd, t=t)
        return Reference(t, x, xd, xdd, q, qd, qdd)
    n = robot.n_joints
    q = np.empty((t.size, n))
    qd = np.empty_like(q)
    qdd = np.empty_like(q)
    ws = robot.workspace
    for k in range(t.size):
        if not ws.contains(x[k]):
            pt = ", ".join(f"{v:.4f}" for v in x[k])
            raise WorkspaceError(
                f"{robot.name}: the trajectory leaves the workspace at t = {t[k]:.4f} s, point ({pt}) m"
            )
        q[k] = robot.inverse_kinematics(x[k])
        if hasattr(robot, "inverse_jacobian"):
            Jm = robot.inverse_jacobian(x[k])
            qd[k] = Jm @ xd[k]
            qdd[k] = Jm @ xdd[k] + robot.inverse_jacobian_derivative(x[k], xd[k]) @ xd[k]
        else:
            J = robot.jacobian(q[k])
            qd[k] = np.linalg.solve(J, xd[k])
            qdd[k] = np.linalg.solve(J, xdd[k] - robot.jacobian_derivative(q[k], qd[k]) @ qd[k])
    return Reference(t, x, xd, xdd, q, qd, qdd)
