"""The parts of the elastic transmissions and the joint stiffness they give (design note:
``docs/elastic.md``, section on the parts). Nothing here is measured: every dimension and modulus is
a design choice (the paper gives no dimension of the transmissions).

Each actuated joint's transmission is a chain of series compliances, rotor -> shaft (torsion) ->
hub clamp -> [gearbox] -> arm tube (bending) -> rods and ball joints (axial) -> plate, referred to
the joint angle (``transmission_stiffness``)::

    1/k = 1/k_shaft + 1/k_hub + 1/k_gearbox + 1/k_arm + 1/k_rods                    [N.m/rad]
    k_shaft = G J_p / l_shaft,  k_hub = G J_p / l_hub,  J_p = pi d^4 / 32
    k_arm = 3 E I L^2 / L_b^3,  L_b = L - hub_radius
    k_rods = k_axial lever^2,   lever = |r_hat . t| at the pose

Here: the tube sections (``tube_area``, ``tube_second_moment``, ``tube_polar_moment``, SI), the
parts (``TransmissionParts``) chosen for the built-in robots (``R4_PARTS``, ``PAR2_PARTS``,
``DELTA_PARTS``, their soft and stiff variants ``PARTS_RANGE``), the stiffness budget
(``StiffnessBudget``) and the plate position where a first mode and the rods' lever are defined
(``reference_pose``). ``ElasticParams`` (``plant/elastic_params.py``) turns them into k, c and J_m;
the model (E1-E5) and the plants are ``plant/elastic.py``; ``plant/modes.py`` uses the parts for the
modes the model leaves out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..robots.delta_family import DELTA_PICK_PLACE_Z, R4_CYLINDER
from ..robots.par2 import Par2

STEEL_SHEAR_MODULUS = 80e9
"""[Pa] G of a quenched and tempered steel shaft (42CrMo4 class)."""
NOMINAL_DAMPING_RATIO = 0.02
"""[-] Chosen modal damping ratio of the first transmission mode: bolted/clamped steel-carbon
assemblies are typically 0.01-0.05 (the joints' friction dominates the material loss of carbon
tubes, ~0.5-1 %); plausible range 0.005-0.05."""


# ---------------------------------------------------------------------------
# Parts: what sets the stiffness (all values chosen, none measured)
# ---------------------------------------------------------------------------


def tube_area(D: float, t: float) -> float:
    """[m^2] cross-section of a tube of outer diameter D and wall t."""
    return math.pi / 4.0 * (D**2 - (D - 2 * t) ** 2)


def tube_second_moment(D: float, t: float) -> float:
    """[m^4] bending second moment of area of a tube: pi (D^4 - d^4) / 64."""
    return math.pi / 64.0 * (D**4 - (D - 2 * t) ** 4)


def tube_polar_moment(D: float, t: float) -> float:
    """[m^4] torsion constant of a round tube (or shaft, t = D / 2): pi (D^4 - d^4) / 32."""
    return math.pi / 32.0 * (D**4 - (D - 2 * t) ** 4)


@dataclass(frozen=True)
class TransmissionParts:
    """The parts between a motor's rotor and the plate, whose compliances add in series (SI units).

    Chain: rotor -> shaft (torsion) -> hub clamp -> [gearbox] -> arm tube (bending in the plane of
    the arm's rotation) -> elbow -> ball joints and rods (axial) -> plate. The arm tube's torsion
    and the rods' bending do not act on the joint angle; ``modes.secondary_modes`` uses them to
    estimate the modes the model leaves out. Every value is a design choice (the paper gives no
    dimension of the transmissions).
    """

    name: str
    shaft_diameter: float
    """[m] steel shaft between rotor and hub."""
    shaft_length: float
    """[m] free length of the shaft between the rotor's bearing and the hub."""
    hub_equivalent_length: float
    """[m] the clamp and key (or clamping-ring) interface as an extra length of the same shaft; a
    rule of thumb of ~1 shaft diameter for a keyed or clamped hub (0.5 d for a shrink fit)."""
    hub_radius: float
    """[m] the arm tube is bonded into the hub up to this radius; it bends over L - hub_radius."""
    arm_tube_diameter: float
    """[m] outer diameter of the arm tube."""
    arm_tube_wall: float
    """[m] wall of the arm tube."""
    arm_tube_modulus: float
    """[Pa] axial Young's modulus of the arm tube (bending)."""
    arm_tube_shear_modulus: float
    """[Pa] in-plane shear modulus of the arm tube (its torsion: the plate-tilt check only)."""
    rod_diameter: float
    """[m] outer diameter of a forearm rod."""
    rod_wall: float
    """[m] wall of a forearm rod."""
    rod_modulus: float
    """[Pa] axial Young's modulus of a rod."""
    rod_density: float
    """[kg/m^3] density of the rod tube (its bending-mode estimate)."""
    ball_joint_stiffness: float
    """[N/m] contact stiffness of one ball joint along the rod (two per rod)."""
    elbow_width: float
    """[m] distance between the two rods of a pair (the plate-tilt check)."""
    rods_per_leg: int = 2
    shaft_shear_modulus: float = STEEL_SHEAR_MODULUS
    gearbox_stiffness: float = math.inf
    """[N.m/rad] torsional stiffness of a gearbox at its output (inf: direct drive)."""
    damping_ratio: float = NOMINAL_DAMPING_RATIO
    """[-] modal damping ratio given to the first mode (``ElasticParams``)."""

    def replace(self, **changes) -> "TransmissionParts":
        return replace(self, **changes)


R4_PARTS = TransmissionParts(
    name="r4",
    shaft_diameter=0.020,  # peak shear 16 T / (pi d^3) = 81 MPa at 127 N.m: ~5x under 42CrMo4's shear yield
    shaft_length=0.040,  # rotor bearing to hub of a compact direct-drive motor
    hub_equivalent_length=0.020,  # keyed clamp hub: ~1 d
    hub_radius=0.025,  # a 50 mm hub
    arm_tube_diameter=0.030,
    arm_tube_wall=0.002,  # 30 x 2 mm carbon: 0.08 kg over 0.3 m; with hub and elbow fitting, I_arm ~ 0.005 (Table I)
    arm_tube_modulus=90e9,  # roll-wrapped standard-modulus carbon with some +-45 plies
    arm_tube_shear_modulus=15e9,
    rod_diameter=0.012,
    rod_wall=0.00075,  # 12 x 0.75 mm pultruded carbon: 2 x 29 g + 4 ball cups ~ 0.065 kg (Table I's forearm)
    rod_modulus=130e9,  # pultruded (unidirectional) carbon
    rod_density=1550.0,
    ball_joint_stiffness=5e6,  # preloaded steel ball (~10 mm) in a lined cup; polymer ~1e6, steel-steel ~3e7
    elbow_width=0.050,
)
"""R4's chosen transmission: direct drive, steel shaft and keyed hub, carbon arm and rods."""

PAR2_PARTS = TransmissionParts(
    name="par2",
    shaft_diameter=0.032,  # 78 MPa peak shear at 500 N.m
    shaft_length=0.050,
    hub_equivalent_length=0.032,
    hub_radius=0.035,
    arm_tube_diameter=0.050,
    arm_tube_wall=0.003,  # arm built for 20 G with a 2 kg arm (Par2Params.arm_mass): the tube and heavy fittings
    arm_tube_modulus=90e9,
    arm_tube_shear_modulus=15e9,
    rod_diameter=0.020,
    rod_wall=0.0015,  # 2 x 81 g + ends ~ 0.2 kg (Par2Params.rod_mass)
    rod_modulus=130e9,
    rod_density=1550.0,
    ball_joint_stiffness=1e7,  # larger balls (~16 mm) for the heavier plate
    elbow_width=0.080,
)
"""PAR2's chosen transmission (the paper gives no dimension of PAR2)."""

DELTA_PARTS = TransmissionParts(
    name="delta",
    shaft_diameter=0.032,  # gearbox output shaft
    shaft_length=0.040,
    hub_equivalent_length=0.032,
    hub_radius=0.040,
    arm_tube_diameter=0.060,
    arm_tube_wall=0.003,  # the nominal Delta's ~1 kg, 0.35 m arm (DeltaFamilyParams for delta_params)
    arm_tube_modulus=70e9,  # aluminium tube
    arm_tube_shear_modulus=26e9,
    rod_diameter=0.016,
    rod_wall=0.0015,
    rod_modulus=130e9,
    rod_density=1550.0,
    ball_joint_stiffness=1e7,
    elbow_width=0.080,
    gearbox_stiffness=1.0e5,  # precision planetary, ~29 N.m/arcmin at its output
)
"""The nominal industrial Delta's chosen transmission: a geared servo (30:1 planetary)."""

PARTS_RANGE = {
    "r4": (R4_PARTS.replace(name="r4-soft", shaft_diameter=0.016, hub_equivalent_length=0.032, arm_tube_diameter=0.025,
                            arm_tube_modulus=70e9, ball_joint_stiffness=1e6),
           R4_PARTS.replace(name="r4-stiff", shaft_diameter=0.025, hub_equivalent_length=0.0125,
                            arm_tube_diameter=0.040, arm_tube_modulus=110e9, ball_joint_stiffness=3e7)),
    "par2": (PAR2_PARTS.replace(name="par2-soft", shaft_diameter=0.028, hub_equivalent_length=0.056,
                                arm_tube_diameter=0.040, arm_tube_modulus=70e9, ball_joint_stiffness=2e6),
             PAR2_PARTS.replace(name="par2-stiff", shaft_diameter=0.040, hub_equivalent_length=0.020,
                                arm_tube_diameter=0.060, arm_tube_modulus=110e9, ball_joint_stiffness=3e7)),
    "delta": (DELTA_PARTS.replace(name="delta-soft", gearbox_stiffness=5e4, ball_joint_stiffness=2e6),
              DELTA_PARTS.replace(name="delta-stiff", gearbox_stiffness=2e5, ball_joint_stiffness=3e7)),
}
"""(soft, stiff) variants of each robot's parts: the plausible range of the stiffness. Each changes
the parts within what such a design would use (shaft size and hub type, arm tube size and layup,
polymer-lined to steel-steel ball joints; gearbox catalogue range), not a measured spread."""


def nominal_parts(robot) -> TransmissionParts:
    """The chosen parts of ``robot``: PAR2's for a five-bar, the nominal Delta's for a Delta family
    robot named "delta", R4's for any other Delta family robot (with its own arm and rod lengths)."""
    if isinstance(robot, Par2):
        return PAR2_PARTS
    return DELTA_PARTS if robot.name == "delta" else R4_PARTS


@dataclass(frozen=True)
class StiffnessBudget:
    """The series compliances of one joint's transmission [N.m/rad], referred to the joint angle."""

    shaft: float
    hub: float
    gearbox: float
    arm_bending: float
    rods: float
    """the rods and ball joints of one leg: k_axial lever^2."""
    rod_axial: float
    """[N/m] the leg's rods and ball joints along the rods."""
    lever: float
    """[m] |r_hat . t|: the joint rotation that stretches the rods by one metre is 1 / lever."""
    total: float

    def shares(self) -> dict[str, float]:
        """Each part's share of the total compliance (sums to 1)."""
        parts = {"shaft": self.shaft, "hub": self.hub, "gearbox": self.gearbox, "arm_bending": self.arm_bending,
                 "rods": self.rods}
        return {k: (self.total / v if math.isfinite(v) else 0.0) for k, v in parts.items()}


def _geometry(robot):
    """(arm length, rod length) of a robot."""
    if isinstance(robot, Par2):
        return robot.params.arm_length, robot.params.rod_length
    return robot.params.arm_length, robot.params.forearm_length


def rod_axial_stiffness(parts: TransmissionParts, rod_length: float) -> float:
    """[N/m] one leg's rods along their axis: each rod E A / l in series with its two ball joints, the
    rods of a pair in parallel."""
    k_tube = parts.rod_modulus * tube_area(parts.rod_diameter, parts.rod_wall) / rod_length
    k_rod = 1.0 / (1.0 / k_tube + 2.0 / parts.ball_joint_stiffness)
    return parts.rods_per_leg * k_rod


def joint_levers(robot, pose) -> np.ndarray:
    """[m] |r_hat_i . t_i| of each leg at the plate position ``pose``: the rows of the inverse Jacobian
    are r_i^T / (r_i . t_i), so the lever is 1 / |row i|."""
    if isinstance(robot, Par2):
        q = robot.inverse_kinematics(pose)
        Jinv = np.linalg.inv(robot.jacobian(q))
    else:
        Jinv = robot.inverse_jacobian(pose)
    return 1.0 / np.linalg.norm(Jinv, axis=1)


def transmission_stiffness(robot, parts: TransmissionParts | None = None, pose=None) -> StiffnessBudget:
    """The joint stiffness k [N.m/rad] of ``parts`` (default ``nominal_parts(robot)``) on ``robot``,
    with each part's contribution: 1/k = 1/k_shaft + 1/k_hub + 1/k_gearbox + 1/k_arm + 1/k_rods.

    k_shaft = G J_p / l_shaft, k_hub = G J_p / l_hub (J_p = pi d^4 / 32);
    k_arm = 3 E I L^2 / L_b^3 (a force F at the elbow, normal to the arm, deflects the tube
    cantilevered at the hub by F L_b^3 / (3 E I), L_b = L - hub_radius; the joint sees
    deflection / L); k_rods = k_axial lever^2 (lever = |r_hat . t| at ``pose``, default
    ``reference_pose(robot)``, mean over the legs: it varies over the workspace, see docs/elastic.md).
    """
    parts = parts or nominal_parts(robot)
    L, l = _geometry(robot)
    pose = reference_pose(robot) if pose is None else np.asarray(pose, float)
    Jp = tube_polar_moment(parts.shaft_diameter, parts.shaft_diameter / 2)
    k_shaft = parts.shaft_shear_modulus * Jp / parts.shaft_length
    k_hub = parts.shaft_shear_modulus * Jp / parts.hub_equivalent_length
    Lb = L - parts.hub_radius
    EI = parts.arm_tube_modulus * tube_second_moment(parts.arm_tube_diameter, parts.arm_tube_wall)
    k_arm = 3.0 * EI * L**2 / Lb**3
    k_ax = rod_axial_stiffness(parts, l)
    lever = float(np.mean(joint_levers(robot, pose)))
    k_rods = k_ax * lever**2
    total = 1.0 / (1.0 / k_shaft + 1.0 / k_hub + 1.0 / parts.gearbox_stiffness + 1.0 / k_arm + 1.0 / k_rods)
    return StiffnessBudget(k_shaft, k_hub, parts.gearbox_stiffness, k_arm, k_rods, k_ax, lever, total)


def _resting_point(robot) -> np.ndarray:
    """A point a Delta-family robot reaches: the best-conditioned point of its axis (any geometry, uneven
    bases included). Here, not in plant/delta_plant.py, so that the parts import no plant (the plate
    mount, plant/structure.py, reads the parts and the plants read it)."""
    pr = robot.params
    zs = np.linspace(-(pr.arm_length + pr.forearm_length), 0.0, 201)
    X = np.column_stack([np.zeros_like(zs), np.zeros_like(zs), zs])
    c = robot.workspace.conditioning_map(X)
    return X[int(np.argmax(c))]


def reference_pose(robot) -> np.ndarray:
    """The plate position [m] where a first-mode frequency is defined: the centre of the robot's
    working region. R4 ("r4"): the centre of the paper's cylinder (0, 0, -0.54); the nominal Delta
    ("delta"): the middle of its pick-and-place cycle; PAR2: the middle of its 20 G cycle
    (0, -0.70); any other Delta family robot: its best-conditioned point on the axis."""
    if isinstance(robot, Par2):
        x = np.array([0.0, -0.70])
        return x if robot.workspace.contains(x) else np.array([0.0, -0.55])
    if robot.name == "r4":
        return np.array([0.0, 0.0, 0.5 * (R4_CYLINDER[1] + R4_CYLINDER[2])])
    if robot.name == "delta":
        return np.array([0.0, 0.0, DELTA_PICK_PLACE_Z + 0.0125])
    return _resting_point(robot)
