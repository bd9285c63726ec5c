"""The spanning tree of a robot as URDF, its loop closures beside it (the "extended URDF" practice, for
Pinocchio's RigidConstraintModel and the like; docs/mujoco.md).

The tree is ``mjcf``'s: every frame parallel to the world's at the reference pose x_ref, a ball joint as
three revolute joints about x, y, z through massless links (URDF has no ball joint), the plate's three
slides as prismatic joints. URDF joints are 0 at the reference pose, so the closures file gives each
joint's pkmlab value there (``q_ref``), and what URDF cannot say: the motors' armature (the rotor's
inertia), torque limit and friction, the elastic transmissions' stiffness, the loops (a 3-D point
constraint between a point of each rod and a point of the plate). The closures file is JSON, which
every YAML 1.2 reader reads.
"""

from __future__ import annotations

import json

import numpy as np

from .mjcf import (ROD_AXIAL_INERTIA_RATIO, _rod_inertia, arm_inertial, check_fidelity, default_fidelity, inertias,
                   legs, robot_kind)
from ..plant.elastic_parts import reference_pose


def _v(a) -> str:
    return " ".join(repr(float(x)) for x in a)


def _inertial(mass: float, com, I) -> str:
    return (f'    <inertial><origin xyz="{_v(com)}" rpy="0 0 0"/><mass value="{mass!r}"/>'
            f'<inertia ixx="{I[0, 0]!r}" ixy="{I[0, 1]!r}" ixz="{I[0, 2]!r}" iyy="{I[1, 1]!r}" iyz="{I[1, 2]!r}" '
            f'izz="{I[2, 2]!r}"/></inertial>')


def _joint(name, kind, parent, child, xyz, axis=None, limit=None) -> str:
    ax = f'<axis xyz="{_v(axis)}"/>' if axis is not None else ""
    lim = f'<limit effort="{limit[0]!r}" velocity="{limit[1]!r}" lower="-3.1416" upper="3.1416"/>' if limit else (
        '<limit effort="0" velocity="0" lower="-10" upper="10"/>' if kind in ("revolute", "prismatic") else "")
    return (f'  <joint name="{name}" type="{kind}"><parent link="{parent}"/><child link="{child}"/>'
            f'<origin xyz="{_v(xyz)}" rpy="0 0 0"/>{ax}{lim}</joint>')


def urdf(robot, fidelity: str | None = None, *, transmission=None, torque_limit: float = 127.0, x_ref=None,
         name: str | None = None) -> tuple[str, str]:
    """(the URDF text of the spanning tree, the closures file's text) of ``robot`` at ``fidelity``."""
    fidelity = check_fidelity(robot, fidelity or default_fidelity(robot))
    kind = robot_kind(robot)
    inr = inertias(robot, fidelity, transmission)
    x_ref = reference_pose(robot) if x_ref is None else np.asarray(x_ref, float)
    xr = x_ref if kind == "delta" else np.array([x_ref[0], 0.0, x_ref[1]])
    lg = legs(robot, x_ref)
    name = name or getattr(robot, "name", "robot")
    tiny = np.eye(3) * 1e-12
    lines = [f'<robot name="{name}-{fidelity}">', '  <link name="world"/>']
    q_ref, loops, motors = {}, [], []
    for i, leg in enumerate(lg):
        arm = f"arm_{i}"
        if inr.stiffness is not None:
            lines.append(f'  <link name="rotor_{i}">{_inertial(1e-9, (0, 0, 0), np.eye(3) * inr.rotor)[4:]}</link>')
            lines.append(_joint(f"motor_{i}", "revolute", "world", f"rotor_{i}", leg.pivot, leg.axis,
                                (torque_limit, 100.0)))
            lines.append(_joint(f"twist_{i}", "revolute", f"rotor_{i}", arm, (0, 0, 0), leg.axis))
            q_ref[f"twist_{i}"] = 0.0
        else:
            lines.append(_joint(f"motor_{i}", "revolute", "world", arm, leg.pivot, leg.axis, (torque_limit, 100.0)))
        q_ref[f"motor_{i}"] = leg.q_ref
        motors.append({"joint": f"motor_{i}", "armature": inr.rotor if inr.stiffness is None else 0.0,
                       "torque_limit": torque_limit, "viscous_friction": inr.viscous, "coulomb_friction": inr.dry,
                       **({"rotor_inertia_on_link": f"rotor_{i}", "twist_joint": f"twist_{i}",
                           "twist_stiffness": inr.stiffness, "twist_damping": inr.damping}
                          if inr.stiffness is not None else {})})
        m_arm, com, i_axis = arm_inertial(leg, inr)
        rel_elb = leg.elbow - leg.pivot
        lines.append(f'  <link name="{arm}">\n{_inertial(m_arm, com, np.eye(3) * i_axis)}\n  </link>')
        d = leg.attach - leg.elbow
        ln = float(np.linalg.norm(d))
        parent = arm
        joints = ("x", "y", "z") if kind == "delta" else ("y",)
        for j, a in enumerate(joints):
            child = f"rod_{i}" if j == len(joints) - 1 else f"elbow_{i}_{a}_link"
            if child != f"rod_{i}":
                lines.append(f'  <link name="{child}">\n{_inertial(0.0, (0, 0, 0), tiny)}\n  </link>')
            ax = {"x": (1, 0, 0), "y": (0, 1, 0), "z": (0, 0, 1)}[a]
            lines.append(_joint(f"elbow_{i}_{a}", "revolute", parent, child, rel_elb if j == 0 else (0, 0, 0), ax))
            q_ref[f"elbow_{i}_{a}"] = 0.0
            parent = child
        axial = 1.0 if inr.elbow_mass > 0.0 else ROD_AXIAL_INERTIA_RATIO
        I_rod = _rod_inertia(d / ln, inr.rod_mass, ln, axial)
        lines.append(f'  <link name="rod_{i}">\n{_inertial(inr.rod_mass, 0.5 * d, I_rod)}\n  </link>')
        loops.append({"name": f"loop_{i}", "type": "point_3d", "link1": f"rod_{i}", "point1": d.tolist(),
                      "link2": "plate", "point2": (leg.attach - xr).tolist()})
    parent = "world"
    axes = (("x", (1, 0, 0)), ("y", (0, 1, 0)), ("z", (0, 0, 1))) if kind == "delta" else (("x", (1, 0, 0)),
                                                                                           ("z", (0, 0, 1)))
    for j, (a, ax) in enumerate(axes):
        child = "plate" if j == len(axes) - 1 else f"plate_{a}_link"
        if child != "plate":
            lines.append(f'  <link name="{child}">\n{_inertial(0.0, (0, 0, 0), tiny)}\n  </link>')
        lines.append(_joint(f"plate_{a}", "prismatic", parent, child, xr if j == 0 else (0, 0, 0), ax))
        q_ref[f"plate_{a}"] = float(xr["xyz".index(a)])
        parent = child
    lines.append(f'  <link name="plate">\n{_inertial(inr.plate_mass, (0, 0, 0), np.eye(3) * 1e-3)}\n  </link>')
    lines.append('</robot>')
    closures = {"robot": name, "fidelity": fidelity, "family": kind, "units": "SI (m, rad, kg, N m)",
                "gravity": [0.0, 0.0, -robot.params.gravity],
                "note": "URDF joints are 0 at the reference pose: pkmlab's value = URDF value + q_ref",
                "reference_plate_position": np.asarray(x_ref, float).tolist(), "q_ref": q_ref,
                "motors": motors, "loop_closures": loops}
    return "\n".join(lines) + "\n", json.dumps(closures, indent=2) + "\n"


__all__ = ["urdf"]
