"""The points a drawing of a robot needs, from its joint angles and its plate position: the arms'
pivots, the elbows and the forearms' ends on the plate, over many instants at once (numpy, no kernel).

The geometry is the models' own (``delta_family``'s and ``par2``'s docstrings), written here once for
drawings; ``tests/test_animation.py`` checks it against the models' kinematics (the forearms close,
|C_i - B_i| = l, at the joint angles the models' IK gives). Units: m, rad.
"""

from __future__ import annotations

import numpy as np

from .delta_family import DeltaFamily
from .par2 import Par2


def leg_points(robot, x, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pivots A (n, d), elbows B (m, n, d), attachments C (m, n, d)) of ``robot`` at the plate
    positions ``x`` (m, d) [m] and arm angles ``q`` (m, n) [rad]; d = 3 for the Delta family (x, y, z),
    2 for PAR2 (x, z). A_i is fixed; B_i = A_i + L (cos q_i u_i - sin q_i e_z); C_i = x + r_i u_i."""
    x, q = np.atleast_2d(np.asarray(x, float)), np.atleast_2d(np.asarray(q, float))
    if isinstance(robot, DeltaFamily):
        p = robot.params
        a = np.asarray(p.leg_angles, float)
        u = np.stack([np.cos(a), np.sin(a), np.zeros_like(a)], axis=1)  # (n, 3) radial directions
        h = np.zeros_like(a) if p.leg_heights is None else np.asarray(p.leg_heights, float)
        pivots = np.asarray(p.leg_base_radii)[:, None] * u + h[:, None] * np.array([0.0, 0.0, 1.0])
        L = p.arm_length
        r_plate = np.asarray(p.leg_plate_radii)
    elif isinstance(robot, Par2):
        p = robot.params
        u = np.array([[-1.0, 0.0], [1.0, 0.0]])  # side s_i = -1, +1 along x; (x, z) coordinates
        pivots = p.base_half_width * u
        L = p.arm_length
        r_plate = np.full(2, p.plate_half_width)
    else:
        raise TypeError(f"no drawing geometry for a {type(robot).__name__}")
    d = pivots.shape[1]
    down = np.zeros(d)
    down[-1] = -1.0
    elbows = pivots + L * (np.cos(q)[..., None] * u + np.sin(q)[..., None] * down)
    attach = x[:, None, :] + r_plate[:, None] * u
    return pivots, elbows, attach
