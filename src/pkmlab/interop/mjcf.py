"""pkmlab's robots as MuJoCo models (MJCF): the spanning tree of the mechanism, its loops closed by
``<equality><connect>`` (docs/mujoco.md).

The tree, every body frame parallel to the world's and drawn at the reference pose x_ref
(``reference_pose``), so that each hinge's ``ref`` is its pkmlab angle there and MuJoCo's ``qpos`` of a
hinge or slide *is* pkmlab's coordinate (q_i positive downwards, x in m):

* world -> ``motor_i`` (hinge about w_i = e_z x u_i through the pivot A_i, armature = the rotor's
  inertia, damping = f_v, the actuator ``motor_i`` on it; its angle is what encoder i reads)
  -> [elastic only: ``twist_i``, the arm relative to the rotor, q_i - theta_i, stiffness k, damping c
  (E1 of plant/elastic.py)] -> the arm (mass M_arm at c_a L, inertia I_j about the pivot)
  -> ``rod_i`` (a ball joint at the elbow B_i; a hinge about y for the planar five-bar): the forearm,
  a uniform thin rod of mass M_f (Delta family "rods"/"elastic": the plant's model,
  robots/delta_dynamics.py) or, for the lumped (H2) models, a link of ``LUMPED_LINK_MASS`` kg with the
  halves of M_f at the elbow and on the plate;
* world -> ``plate`` (slides ``plate_x``, ``plate_y``, ``plate_z``; PAR2: ``plate_x``, ``plate_z``): the
  travelling plate only translates (the parallelograms keep it so), mass M_p.

Loop i is closed by a connect between the rod's end (anchor in ``rod_i``) and the plate; with
``solref``/``solimp`` stiff enough for the constraint drift to stay below 1e-8 m (docs/mujoco.md).
pkmlab's smoothed Coulomb friction f_d tanh(v / v_s) is not a MuJoCo element: the file carries it as
``frictionloss`` (MuJoCo's own, non-smooth dry friction) unless ``coulomb="none"``; the MuJoCo plant
builds with "none" and applies pkmlab's tanh as a joint torque.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import ConfigError
from ..plant.elastic_params import ElasticParams, Transmission
from ..plant.elastic_parts import reference_pose
from ..robots.delta_family import DeltaFamily
from ..robots.par2 import Par2

FIDELITIES = ("lumped", "rods", "elastic")
"""What a model holds: the lumped model (H2: half of each forearm at the elbow, half on the plate; PAR2's
plant), the thin-rod forearms (the Delta family's rigid plant) or the elastic transmissions on the plant's
mechanism (plant/elastic.py)."""
LUMPED_LINK_MASS_RATIO = 1e-9
"""The lumped model's links carry this fraction of M_f (taken off the two halves): MuJoCo needs a body with
mass, and at 1e-9 the accelerations change by ~1e-10 relative (docs/mujoco.md)."""
SIM_LINK_MASS_RATIO = 1e-2
"""The lumped model's links' share of M_f when MuJoCo integrates it: its soft closures drift as 1 / the links'
mass (PAR2 over 20 ms: 1.7 mm at 1e-9, 5e-9 m at 1e-3, 5e-10 m at 1e-2); at 1e-2 the plant differs from the
lumped model by that fraction of the rods' mass spread along them instead of at their ends (docs/mujoco.md)."""
ROD_AXIAL_INERTIA_RATIO = 1e-3
"""A thin rod has no inertia about its own axis; MuJoCo needs one: this fraction of the transverse one. Exact
anyway: the rods start without spin, and nothing turns them about their axis (every force on a rod acts on its
axis), so the spin stays 0 and its inertia never enters (docs/mujoco.md)."""
TIMESTEP = 1e-5
"""[s] the exported model's time step: with ``SOLREF``/``SOLIMP`` the loops stay closed to ~1e-10 m."""
SOLREF = (1e-4, 1.0)
"""(time constant [s], damping ratio) of the loop closures' soft constraint (MuJoCo's default 0.02 s drifts
by millimetres in 20 ms at R4's accelerations)."""
SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)
"""The closures' impedance (MuJoCo's solimp): 0.9999 keeps them near-hard."""


class ExportError(ConfigError):
    """A robot, fidelity or option MuJoCo cannot express (one line, the CLI's ``error: ...``)."""


@dataclass(frozen=True)
class Leg:
    """One closed loop of the tree, at the reference pose (world frame, m): pivot A, hinge axis w (unit),
    elbow B, plate attachment C, the rod joint ("ball" or "hinge"), the arm's centre of mass."""

    pivot: np.ndarray
    axis: np.ndarray
    elbow: np.ndarray
    attach: np.ndarray
    q_ref: float
    arm_com: np.ndarray


@dataclass(frozen=True)
class Inertias:
    """The inertial numbers of one leg and the plate [kg, kg m^2]: the rotor J_m (armature), the arm's mass
    and inertia about its pivot (I_j: everything on the arm hinge but the rotor), the rod's mass and its
    transverse inertia about its centre, the point mass at the elbow (lumped), the plate's mass; friction
    f_v [N m s/rad], f_d [N m]; the transmission k [N m/rad], c [N m s/rad] (elastic; None: rigid)."""

    rotor: float
    arm_mass: float
    arm_pivot_inertia: float
    rod_mass: float
    elbow_mass: float
    plate_mass: float
    viscous: float
    dry: float
    stiffness: float | None = None
    damping: float | None = None


def arm_inertial(leg: Leg, inr: Inertias):
    """(mass [kg], centre of mass relative to the pivot [m], inertia about it [kg m^2]) of arm ``leg``'s body:
    M_arm at c_a L (+ the lumped model's elbow mass at L), the inertia about the pivot I_j (+ the elbow's), put
    about the centre on every axis (only the hinge's matters)."""
    m_arm = inr.arm_mass + inr.elbow_mass
    rel_com, rel_elb = leg.arm_com - leg.pivot, leg.elbow - leg.pivot
    com = (inr.arm_mass * rel_com + inr.elbow_mass * rel_elb) / m_arm if m_arm > 0 else rel_com
    i_axis = inr.arm_pivot_inertia + inr.elbow_mass * float(rel_elb @ rel_elb) - m_arm * float(com @ com)
    return max(m_arm, 1e-9), com, max(i_axis, 1e-12)


def _f(v) -> str:
    return " ".join(repr(float(a)) for a in np.atleast_1d(v))


def robot_kind(robot) -> str:
    """"delta" (the Delta family) or "five_bar" (PAR2); ExportError for anything else."""
    if isinstance(robot, DeltaFamily):
        return "delta"
    if isinstance(robot, Par2):
        return "five_bar"
    raise ExportError(f"cannot export a {type(robot).__name__}: MuJoCo export knows the Delta family and the five-bar")


def default_fidelity(robot) -> str:
    """The fidelity of the robot's rigid plant: "rods" for the Delta family, "lumped" for PAR2."""
    return "rods" if robot_kind(robot) == "delta" else "lumped"


def check_fidelity(robot, fidelity: str) -> str:
    """``fidelity`` if the robot has it (PAR2's plant has no thin-rod model); ExportError otherwise."""
    if fidelity not in FIDELITIES:
        raise ExportError(f"--fidelity: expected one of {', '.join(FIDELITIES)}, got {fidelity!r}")
    if fidelity == "rods" and robot_kind(robot) == "five_bar":
        raise ExportError("--fidelity rods: PAR2's plant is the lumped model (eq. 1-2); use lumped or elastic")
    return fidelity


def legs(robot, x_ref=None) -> list[Leg]:
    """The loops at the plate position x_ref (default ``reference_pose``)."""
    x_ref = reference_pose(robot) if x_ref is None else np.asarray(x_ref, float)
    q = robot.inverse_kinematics(x_ref)
    pr = robot.params
    out = []
    if robot_kind(robot) == "delta":
        h = pr.leg_heights if pr.leg_heights is not None else (0.0,) * pr.n_legs
        geo = [(pr.leg_angles[i], pr.leg_base_radii[i], h[i], pr.leg_plate_radii[i]) for i in range(pr.n_legs)]
        xr = x_ref
    else:  # PAR2 in the plane xOz: leg i on the side s = -1, +1 (alpha = pi, 0)
        geo = [(math.pi, pr.base_half_width, 0.0, pr.plate_half_width), (0.0, pr.base_half_width, 0.0,
                                                                          pr.plate_half_width)]
        xr = np.array([x_ref[0], 0.0, x_ref[1]])
    L, ca = pr.arm_length, pr.arm_com_ratio
    for i, (alpha, rb, hi, rp) in enumerate(geo):
        u = np.array([math.cos(alpha), math.sin(alpha), 0.0])
        u[np.abs(u) < 1e-15] = 0.0
        w = np.cross([0.0, 0.0, 1.0], u)
        A = rb * u + np.array([0.0, 0.0, hi])
        arm = np.array([math.cos(q[i]) * u[0], math.cos(q[i]) * u[1], -math.sin(q[i])])
        out.append(Leg(A, w, A + L * arm, xr + rp * u, float(q[i]), A + ca * L * arm))
    return out


def inertias(robot, fidelity: str, transmission: Transmission | None = None,
             link_mass_ratio: float = LUMPED_LINK_MASS_RATIO) -> Inertias:
    """The numbers of ``Inertias`` for ``robot`` at ``fidelity`` (``transmission``: the elastic one, default
    the robot's nominal ``ElasticParams().resolve``; ``link_mass_ratio``: a lumped model's links' share of
    M_f). ExportError where no rigid body has them (an arm whose
    inertia about its pivot is below that of its own mass at c_a L)."""
    pr = robot.params
    kind = robot_kind(robot)
    check_fidelity(robot, fidelity)
    if kind == "delta":
        mf, rotor, arm_i, plate = pr.forearm_mass, pr.actuator_inertia, pr.arm_inertia, pr.moving_mass
        plate -= 0.5 * pr.n_legs * mf
    else:
        mf, rotor, arm_i = pr.rod_mass, pr.drive_inertia, pr.arm_inertia
        plate = pr.plate_mass + pr.payload_mass  # the halves of M_f go on as ``elbow``/plate below
    fv, fd = pr.viscous_friction, pr.dry_friction
    k = c = None
    jm = rotor
    if fidelity == "elastic":
        tr = transmission if transmission is not None else ElasticParams().resolve(robot)
        if tr.rigid:
            raise ExportError("--fidelity elastic: the transmission is rigid (use rods or lumped)")
        jm, k, c = tr.motor_inertia, tr.stiffness, tr.damping
    ij = rotor + arm_i - jm  # on the arm's hinge: what the rotor J_m leaves (arm_side_robot)
    rod, elbow = mf, 0.0
    if fidelity == "lumped" or kind == "five_bar":  # H2: half of M_f at the elbow, half on the plate
        rod = link_mass_ratio * mf
        elbow = 0.5 * (mf - rod)
        plate += 0.5 * (mf - rod) * (pr.n_legs if kind == "delta" else 2)
    com = pr.arm_com_ratio * pr.arm_length
    if ij < pr.arm_mass * com**2 - 1e-15 * max(ij, 1e-300):
        raise ExportError(f"cannot export: the arm's inertia about its pivot ({ij:.6g} kg m^2 besides the rotor) is "
                          f"below that of its own mass at c_a L ({pr.arm_mass * com**2:.6g} kg m^2): no rigid body "
                          "has it")
    if plate <= 0.0:
        raise ExportError("cannot export: the plate carries no mass (MuJoCo needs a body with mass)")
    return Inertias(jm, pr.arm_mass, ij, rod, elbow, plate, fv, fd, k, c)


def _rod_inertia(d: np.ndarray, m: float, length: float, axial: float) -> np.ndarray:
    """The full inertia about the centre [kg m^2] of a uniform thin rod of mass m along the unit d, with
    ``axial`` times its transverse inertia about d."""
    it = m * length**2 / 12.0
    dd = np.outer(d, d)
    return it * (np.eye(3) - dd) + axial * it * dd


def _full(I: np.ndarray) -> str:
    return _f([I[0, 0], I[1, 1], I[2, 2], I[0, 1], I[0, 2], I[1, 2]])


def mjcf(robot, fidelity: str | None = None, *, transmission: Transmission | None = None, torque_limit: float = 127.0,
         x_ref=None, coulomb: str = "frictionloss", timestep: float = TIMESTEP, name: str | None = None,
         link_mass_ratio: float = LUMPED_LINK_MASS_RATIO) -> str:
    """The MJCF text of ``robot`` (DeltaFamily or Par2, its params' payload on the plate) at ``fidelity``
    (default ``default_fidelity``), the motors limited to +-``torque_limit`` [N m], drawn at ``x_ref``
    (default ``reference_pose``). ``coulomb``: "frictionloss" (MuJoCo's dry friction f_d on the motor
    joints) or "none". ``link_mass_ratio``: the lumped model's links' share of M_f (``LUMPED_LINK_MASS_RATIO``
    for the exact solve; MuJoCo's own integrator needs more, ``SIM_LINK_MASS_RATIO``). See the module
    docstring for the tree. Loads in plain MuJoCo."""
    fidelity = check_fidelity(robot, fidelity or default_fidelity(robot))
    if coulomb not in ("frictionloss", "none"):
        raise ExportError(f"coulomb: expected frictionloss or none, got {coulomb!r}")
    if not (math.isfinite(torque_limit) and torque_limit > 0.0):
        raise ExportError(f"torque_limit: expected a finite value > 0 N m, got {torque_limit!r}")
    kind = robot_kind(robot)
    pr = robot.params
    inr = inertias(robot, fidelity, transmission, link_mass_ratio)
    lg = legs(robot, x_ref)
    x_ref = reference_pose(robot) if x_ref is None else np.asarray(x_ref, float)
    xr = x_ref if kind == "delta" else np.array([x_ref[0], 0.0, x_ref[1]])
    name = name or getattr(robot, "name", "robot")
    elastic = fidelity == "elastic"
    axial = 1.0 if inr.elbow_mass > 0.0 else ROD_AXIAL_INERTIA_RATIO  # a lumped model's links: isotropic (any is exact)
    eps = 1e-9 * inr.rotor  # the rotor body's own inertia (MuJoCo wants a body with some), taken off the armature
    fl = f' frictionloss="{_f(inr.dry)}"' if coulomb == "frictionloss" and inr.dry > 0.0 else ""
    out = [f'<mujoco model="{name}-{fidelity}">',
           f'  <!-- pkmlab {kind} robot "{name}", fidelity {fidelity}: the spanning tree, loops closed by connect '
           'equalities (docs/mujoco.md) -->',
           '  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>',
           f'  <option timestep="{_f(timestep)}" gravity="0 0 {_f(-pr.gravity)}" integrator="RK4">',
           '    <flag contact="disable"/>', '  </option>',
           '  <default><geom contype="0" conaffinity="0" rgba="0.6 0.6 0.7 1"/></default>', '  <worldbody>']
    for i, leg in enumerate(lg):
        d = leg.attach - leg.elbow
        ln = float(np.linalg.norm(d))
        dn = d / ln
        ind = "    "
        arm_name = f"arm_{i}"
        if elastic:  # the rotor's own body, the arm on it through the twist joint (E1)
            out.append(f'{ind}<body name="rotor_{i}" pos="{_f(leg.pivot)}">')
            out.append(f'{ind}  <joint name="motor_{i}" type="hinge" axis="{_f(leg.axis)}" ref="{_f(leg.q_ref)}" '
                       f'armature="{_f(inr.rotor - eps)}" damping="{_f(inr.viscous)}"{fl}/>')
            out.append(f'{ind}  <inertial pos="0 0 0" mass="{_f(max(eps, 1e-9))}" diaginertia="{_f([eps] * 3)}"/>')
            ind += "  "
            out.append(f'{ind}<body name="{arm_name}">')
            out.append(f'{ind}  <joint name="twist_{i}" type="hinge" axis="{_f(leg.axis)}" ref="0" springref="0" '
                       f'stiffness="{_f(inr.stiffness)}" damping="{_f(inr.damping)}"/>')
        else:
            out.append(f'{ind}<body name="{arm_name}" pos="{_f(leg.pivot)}">')
            out.append(f'{ind}  <joint name="motor_{i}" type="hinge" axis="{_f(leg.axis)}" ref="{_f(leg.q_ref)}" '
                       f'armature="{_f(inr.rotor)}" damping="{_f(inr.viscous)}"{fl}/>')
        m_arm, com, i_axis = arm_inertial(leg, inr)
        rel_elb = leg.elbow - leg.pivot
        out.append(f'{ind}  <inertial pos="{_f(com)}" mass="{_f(m_arm)}" diaginertia="{_f([i_axis] * 3)}"/>')
        out.append(f'{ind}  <geom type="capsule" size="0.01" fromto="0 0 0 {_f(rel_elb)}" mass="0"/>')
        out.append(f'{ind}  <body name="rod_{i}" pos="{_f(rel_elb)}">')
        if kind == "delta":
            out.append(f'{ind}    <joint name="elbow_{i}" type="ball"/>')
        else:
            out.append(f'{ind}    <joint name="elbow_{i}" type="hinge" axis="0 1 0"/>')
        out.append(f'{ind}    <inertial pos="{_f(0.5 * d)}" mass="{_f(inr.rod_mass)}" '
                   f'fullinertia="{_full(_rod_inertia(dn, inr.rod_mass, ln, axial))}"/>')
        out.append(f'{ind}    <geom type="capsule" size="0.006" fromto="0 0 0 {_f(d)}" mass="0"/>')
        out.append(f'{ind}    <site name="rod_end_{i}" pos="{_f(d)}" size="0.005"/>')
        out.append(f'{ind}  </body>')
        out.append(f'{ind}</body>')
        if elastic:
            out.append('    </body>')
    out.append(f'    <body name="plate" pos="{_f(xr)}">')
    axes = (("x", (1, 0, 0), 0), ("y", (0, 1, 0), 1), ("z", (0, 0, 1), 2)) if kind == "delta" else (
        ("x", (1, 0, 0), 0), ("z", (0, 0, 1), 2))
    for a, ax, j in axes:
        out.append(f'      <joint name="plate_{a}" type="slide" axis="{_f(ax)}" ref="{_f(xr[j])}"/>')
    out.append(f'      <inertial pos="0 0 0" mass="{_f(inr.plate_mass)}" diaginertia="{_f([1e-3] * 3)}"/>')
    out.append('      <geom type="cylinder" size="0.05 0.005" mass="0"/>')
    for i, leg in enumerate(lg):
        out.append(f'      <site name="plate_att_{i}" pos="{_f(leg.attach - xr)}" size="0.005"/>')
    out.append('    </body>')
    out.append('  </worldbody>')
    out.append('  <equality>')
    for i, leg in enumerate(lg):
        d = leg.attach - leg.elbow
        out.append(f'    <connect name="loop_{i}" body1="rod_{i}" body2="plate" anchor="{_f(d)}" '
                   f'solref="{_f(SOLREF)}" solimp="{_f(SOLIMP)}"/>')
    out.append('  </equality>')
    out.append('  <actuator>')
    for i in range(len(lg)):
        lim = _f([-torque_limit, torque_limit])
        out.append(f'    <motor name="motor_{i}" joint="motor_{i}" gear="1" ctrlrange="{lim}"/>')
    out.append('  </actuator>')
    out.append('  <sensor>')
    for i in range(len(lg)):
        out.append(f'    <jointpos name="encoder_{i}" joint="motor_{i}"/>')
    out.append('  </sensor>')
    out.append('</mujoco>')
    return "\n".join(out) + "\n"


__all__ = ["FIDELITIES", "ExportError", "mjcf", "legs", "inertias", "default_fidelity", "check_fidelity",
           "robot_kind", "SIM_LINK_MASS_RATIO", "LUMPED_LINK_MASS_RATIO", "TIMESTEP", "SOLREF", "SOLIMP"]
