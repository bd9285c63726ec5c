"""Input checks shared by the robot models."""

import numpy as np


def as_vec(v, n: int, name: str) -> np.ndarray:
    """``v`` as a float 1-D array of n finite values, or a ValueError naming it."""
    a = np.asarray(v, dtype=float)
    if a.shape != (n,):
        raise ValueError(f"{name} must be a 1-D array of {n} values, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} has a non-finite value: {a}")
    return a


# -- a workspace that is not empty (the Python constructors refuse a robot the scenario files would) ----------

import dataclasses  # noqa: E402
import math  # noqa: E402

from ..validation import fail  # noqa: E402

AXIS_SAMPLES = 201
"""Points of the robot's axis where a workspace is looked for (``check_workspace``)."""
_GOOD: set = set()
"""(class name, params) of the robots found to have a workspace (the parameters are frozen and hashable:
a robot's copies, with_params or a payload, cost nothing more); (class name, the ``KINEMATIC`` fields'
values) where the parameters name them (PAR2: a calibration's candidates differ in masses only)."""


def check_workspace(robot) -> None:
    """ConfigError unless ``robot`` (a DeltaFamily or a Par2, called from its constructor) has a usable
    workspace: at least one of AXIS_SAMPLES points of its axis where the parameters' own check says the
    plate can close (Delta family: the heights where every leg closes; PAR2: the symmetric poses
    q1 = q2 = q over the joint limits) inside ``robot.workspace`` (reached in the working and assembly
    modes, within the joint limits, J's inverse condition number >= the workspace's min_conditioning:
    0.2 for the Delta family, 0.1 for PAR2). The parameters alone only check that the plate can close
    somewhere on the axis; e.g. R4 with forearm_length = 0.01 m closes only on a thin shell where every
    point is beyond its joint limits or singular, and every trajectory would then be refused point by
    point. The message names the field (joint_limits when every point is beyond them, else the
    forearm's or the rods' length), the workspace's bound and the best point found."""
    kin = getattr(type(robot.params), "KINEMATIC", None)  # the fields the workspace depends on, where known
    try:
        key = (type(robot).__name__, robot.params if kin is None else tuple(getattr(robot.params, f) for f in kin))
        if key in _GOOD:
            return
    except TypeError:  # a list inside the parameters: not cached
        key = None
    _check(robot)
    if key is not None:
        if len(_GOOD) > 4096:
            _GOOD.clear()
        _GOOD.add(key)


def _check(robot) -> None:
    pr = robot.params
    ws = robot.workspace
    if hasattr(pr, "leg_angles"):  # the Delta family: the plate's centre on the z axis
        L, l = pr.arm_length, pr.forearm_length
        ds = [abs(rb - rp) for rb, rp in zip(pr.leg_base_radii, pr.leg_plate_radii)]
        h = tuple(pr.leg_heights) if pr.leg_heights is not None else (0.0,) * pr.n_legs
        lowest = max(hi - math.sqrt((L + l) ** 2 - d * d) for hi, d in zip(h, ds))
        highest = min(hi - math.sqrt(max(0.0, (L - l) ** 2 - d * d)) for hi, d in zip(h, ds))
        zs = np.linspace(lowest, highest, AXIS_SAMPLES + 2)[1:-1]
        c = ws.conditioning_map(np.column_stack([np.zeros_like(zs), np.zeros_like(zs), zs]))
        points = [f"(0, 0, {z:.4g}) m" for z in zs]
        owner, length = "DeltaFamilyParams", "forearm_length"
    else:  # PAR2: the plate on the axis x = 0, both arms at q
        lo, hi = pr.joint_limits
        c = np.full(AXIS_SAMPLES, -1.0)
        points = ["?"] * AXIS_SAMPLES
        for i, q in enumerate(np.linspace(lo, hi, AXIS_SAMPLES + 2)[1:-1]):
            try:
                x = robot.forward_kinematics(np.array([q, q]))
                if ws.contains(x):
                    c[i] = robot.conditioning(robot.inverse_kinematics(x))
                else:
                    qq = robot.inverse_kinematics(x)
                    c[i] = -2.0 if np.any(qq < lo) or np.any(qq > hi) else 0.0
                points[i] = f"({x[0]:.4g}, {x[1]:.4g}) m"
            except (ValueError, ArithmeticError):
                continue
        owner, length = "Par2Params", "rod_length"
    best = int(np.argmax(c))
    if c[best] >= ws.min_conditioning:
        return
    geometry = f"arm_length = {pr.arm_length:g} m, {length} = {getattr(pr, length):g} m"
    if np.all(c < 0) and np.any(c == -2.0):
        span = f"{points[int(np.flatnonzero(c == -2.0)[0])]} to {points[int(np.flatnonzero(c == -2.0)[-1])]}"
        # the joint limits are named when they are what changed: the geometry has a workspace with the default ones
        default = next(f.default for f in dataclasses.fields(pr) if f.name == "joint_limits")
        wide = tuple(pr.joint_limits) != tuple(default) and _reached(type(robot), pr.replace(joint_limits=default))
        field, value = ("joint_limits", pr.joint_limits) if wide else (length, getattr(pr, length))
        raise fail(owner, field, f"a geometry whose axis the plate reaches within the joint limits: every point of "
                   f"the axis where it closes, {span}, needs a joint beyond joint_limits = ({pr.joint_limits[0]:.4g}, "
                   f"{pr.joint_limits[1]:.4g}) rad ({geometry})", value)
    found = f"; the best point of the axis, {points[best]}, has {c[best]:.3g}" if c[best] >= 0 else \
        "; no point of the axis is reached within them"
    raise fail(owner, length, f"a geometry with a workspace: a point of the robot's axis reached within the joint limits "
               f"with J's inverse condition number >= {ws.min_conditioning:g} (the workspace's min_conditioning)"
               f"{found} ({geometry})", getattr(pr, length))


def _reached(cls, params) -> bool:
    """Whether a robot of these parameters has a workspace (``check_workspace`` passes)."""
    try:
        cls(params)
        return True
    except ValueError:
        return False
