"""Structure compliance outside the transmissions: a compliant plate mount, a plant option of the
Delta family's plants, off by default (``ElasticDeltaPlant(..., structure=...)``,
``DeltaFamilyPlant(..., structure=...)``, a scenario's ``[plant.structure]``). The five-bar refuses it.
Design note: ``docs/structure.md``.

Without it the only compliance is in the actuated joints' transmissions (plant/elastic.py, E1): the
plate's lateral-to-vertical stiffness ratio is then fixed by the joint springs through the Jacobian.
This lumps what lies between the legs' elbows and the plate -- the forearms' (parallelogram rods')
axial stiffness in series with the ball joints' contact stiffness -- into one constant Cartesian
spring-damper between the chain's end point and the plate.

Model (SI: m, kg, N/m, N.s/m, J). The plate (plate + extra hardware + payload, m_p = M_tp + M_extra +
payload; a translating point mass: the Delta family's plate does not rotate) is its own body at x_p.
The chain (arms and thin-rod forearms, ``delta_dynamics``' model *without* the plate's mass: its end
point x carries only the rods' ends) is today's Cartesian state x. With u = x_p - x::

    F = -K u - C u'                       (the mount's force on the plate)                   (S1)
    m_p x_p'' = F - m_p g e_z                                                                (S2)
    chain: the plant's plate equation (``plant_plate_kernel``) with M_p = 0, M_tot = n m_f / 2
           and the external force -F at its end point x                                      (S3)
    K = diag(k_xy, k_xy, k_z),  C = diag(c_xy, c_xy, c_z),  c = 2 zeta sqrt(k m_p)              (S4)
    V_mount = 1/2 u^T K u,   loss' = u'^T C u'  (>= 0)                                          (S5)
    static sag: u_0 = -m_p g / k_z e_z                                                         (S6)

K is constant (not rotated with the legs' directions) so that (S5) is the exact potential of (S1)
and the energy balance (E5 of plant/elastic.py, or the rigid plant's) closes with V_mount and the
damping loss (``loss``) added.

Stiffness from the parts (``from_parts``; plant/elastic_parts.py's chosen parts, nothing measured):
each leg's rods along their axis, k_leg = rods_per_leg / (l / (E A) + 2 / k_ball) (a rod E A / l in
series with its two ball joints, the rods of a parallelogram in parallel: ``rod_axial_stiffness``),
summed along the forearms' directions n_i at the reference pose and reduced to the diagonal::

    K_full = sum_i k_leg n_i n_i^T,   k_xy = (K_xx + K_yy) / 2,   k_z = K_zz                  (S7)

R4 (R4_PARTS: 12 x 0.75 mm pultruded carbon rods, 130 GPa, l = 0.70 m: E A / l = 4.92e6 N/m, in series
with two 5e6 N/m ball joints) at (0, 0, -0.54), the forearms 50 deg from vertical (n_i = (0.766 radial,
-0.643)): k_leg = 3.32e6 N/m, K_full = diag(3.89e6, 3.89e6, 5.48e6) N/m (diagonal by the four legs'
symmetry), a static sag of 0.89 um. With m_p = 0.495 kg the plate's frequencies on a held chain
sqrt(k / m_p) / 2 pi are 446 Hz (lateral) and 530 Hz (vertical); with the chain free (its end's mass
matrix diag(0.226, 0.226, 0.329) kg on the arm side of the elastic plant, diag(0.281, 0.281, 0.407) kg
with the rotors on the rigid one) the mount's modes are 797 and 838 Hz (elastic; 742 and 789 Hz rigid;
``mount_rate``). Both are an order above the transmissions' 30.8-69 Hz first modes: the structure warrants
the option for the plate's small high-frequency motion, not as a second low mode. The range
(PARTS_RANGE's soft and stiff R4: 1e6 and 3e7 N/m ball joints, softer and stiffer layups) gives k_xy
1.07e6 - 8.70e6 N/m, k_z 1.50e6 - 1.23e7 N/m; accepted: [1e3, 1e10] N/m. The ball joints' contact
stiffness (5e6 N/m for a preloaded ~10 mm steel ball in a lined cup; ~1e6 polymer, ~3e7 steel on steel)
dominates the rods' own (its two joints are 4e-7 of each rod's 6e-7 m/N): catalogue orders of
magnitude for spherical plain bearings and rod ends, from memory, to be checked against the parts'
data sheets; none measured. On r4-30g the parts' mount changes the true plate RMSE by <= 1.2 % and the
encoders' by <= 0.15 % (docs/structure.md).

Note: ``transmission_stiffness`` (plant/elastic_parts.py) already puts the rods' axial compliance in
series in each joint's k (k_rods = k_leg lever^2: 4.6 % of R4's joint compliance). An elastic plant
whose k comes from the parts and that adds this mount counts the rods twice (its first mode ~2 % low); one
whose k comes from a fitted first mode (the built-in scenarios) has it inside the fit.

The user may instead give the stiffness directly (``lateral_stiffness``, ``vertical_stiffness``
[N/m]) or as frequencies with the plate's mass (``lateral_frequency``, ``vertical_frequency`` [Hz]:
k = m_p (2 pi f)^2, the plate's frequency on a held chain, m_p at construction).

The kernels read the packed vector (``pack``, N_S values: S_* indices) that the plants append last to
their e; the elastic plants store its offset in e[E_STRUCT] (0: none), the rigid plant finds it from
e's length (``rigid_offset``). The state gets [u (3), u' (3)] after its existing entries (the rigid
plant's with its loss entry: [x, x', tau, work, loss, u, u']); the plants report the plate body
(x_p = x + u, x_p' = x' + u', x_p'' = x'' + u'') as the true plate; the encoders still read the motors.
RK4's sub-step must resolve the mount's fastest mode: ``check_substeps`` refuses a plant whose
|lambda| dt exceeds RK4_MAX_RATE_STEP (1.0, plant/elastic_params.py).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..errors import ConfigError
from ..robots.delta_dynamics import (LEG_PITCH, W_BX, W_BY, W_BZ, W_M00, W_M01, W_M02, W_M11, W_M12, W_M22,
                                     leg_scratch, plant_legs_kernel)
from ..robots.delta_parameters import OK, P_G
from ..validation import check_in_range, check_positive, fail
from .elastic_parts import nominal_parts, reference_pose, rod_axial_stiffness
from .passive_friction import N_PF

MIN_STIFFNESS = 1e3
"""[N/m] the softest mount accepted: a 0.5 kg plate at 7 Hz (a rubber mount, far softer than any rod)."""
MAX_STIFFNESS = 1e10
"""[N/m] the stiffest accepted (1000 x the parts' R4 k_z; the rigid-mount limit's checks go to 1e9)."""
MAX_FREQUENCY_HZ = 2e4
"""[Hz] the highest frequency accepted (lateral_frequency, vertical_frequency)."""
MAX_DAMPING_RATIO = 1.0
"""[-] the largest damping ratio (critical); plausible 0.005-0.05 (NOMINAL_DAMPING_RATIO's range)."""
DEFAULT_DAMPING_RATIO = 0.02
"""[-] the mount's damping ratio by default: ``elastic_parts.NOMINAL_DAMPING_RATIO`` (bolted and bonded
carbon-steel assemblies 0.01-0.05; chosen, not measured)."""

# the packed vector (``pack``)
S_KXY, S_KZ, S_CXY, S_CZ, S_M, S_IM, S_Y = range(7)
N_S = 7
"""its length: must differ from N_PF and 0 so that the rigid plant's e tells its blocks apart by length."""
assert N_S != N_PF
RK4_MAX_RATE_STEP = 1.0
"""Largest |lambda| dt accepted: the elastic plant's bound (``elastic_params.RK4_MAX_RATE_STEP``, which imports
the plants: tests/test_structure.py checks the two agree)."""


@dataclass(frozen=True)
class StructureParams:
    """The compliant plate mount (module docstring, S1-S7). Give the stiffness (``lateral_stiffness``
    and ``vertical_stiffness`` [N/m], both), or the frequencies (``lateral_frequency`` and
    ``vertical_frequency`` [Hz], both: k = m_p (2 pi f)^2), or neither: from the robot's chosen parts
    (``from_parts``, S7). ``damping_ratio`` zeta [-] in [0, 1] (S4). ``enabled`` False: off (the plant
    as without the option, bit for bit)."""

    lateral_stiffness: float | None = None
    """k_xy [N/m] in [1e3, 1e10] (R4's parts: 3.89e6)."""
    vertical_stiffness: float | None = None
    """k_z [N/m] in [1e3, 1e10] (R4's parts: 5.48e6)."""
    lateral_frequency: float | None = None
    """f_xy [Hz] in (0, 2e4]: sqrt(k_xy / m_p) / 2 pi, the plate on a held chain."""
    vertical_frequency: float | None = None
    """f_z [Hz] in (0, 2e4]."""
    damping_ratio: float = DEFAULT_DAMPING_RATIO
    """zeta [-] of both directions on the plate's mass (S4)."""
    enabled: bool = True

    def __post_init__(self):
        """Stiffness in [1e3, 1e10] N/m, frequencies in (0, 2e4] Hz (finite, > 0), given in pairs, not both
        kinds; damping ratio in [0, 1]."""
        if not isinstance(self.enabled, bool):
            raise fail(self, "enabled", "true or false", self.enabled)
        for name in ("lateral_stiffness", "vertical_stiffness"):
            v = getattr(self, name)
            if v is not None:
                check_positive(self, name, v, "N/m")
                check_in_range(self, name, v, MIN_STIFFNESS, MAX_STIFFNESS, "N/m")
                object.__setattr__(self, name, float(v))
        for name in ("lateral_frequency", "vertical_frequency"):
            v = getattr(self, name)
            if v is not None:
                check_positive(self, name, v, "Hz")
                check_in_range(self, name, v, 0.0, MAX_FREQUENCY_HZ, "Hz")
                object.__setattr__(self, name, float(v))
        k = (self.lateral_stiffness, self.vertical_stiffness)
        f = (self.lateral_frequency, self.vertical_frequency)
        for pair, names, unit in ((k, ("lateral_stiffness", "vertical_stiffness"), "N/m"),
                                  (f, ("lateral_frequency", "vertical_frequency"), "Hz")):
            if (pair[0] is None) != (pair[1] is None):
                missing = names[0] if pair[0] is None else names[1]
                raise fail(self, missing, f"a value [{unit}] too (the stiffness is given in pairs: lateral and "
                           "vertical)", None)
        if k[0] is not None and f[0] is not None:
            raise fail(self, "lateral_frequency", "no frequency when the stiffness is given (one or the other)",
                       self.lateral_frequency)
        check_in_range(self, "damping_ratio", self.damping_ratio, 0.0, MAX_DAMPING_RATIO, "")
        object.__setattr__(self, "damping_ratio", float(self.damping_ratio))

    @property
    def active(self) -> bool:
        return self.enabled

    def mount(self, robot) -> "Mount":
        """The numbers on ``robot`` (a DeltaFamily; its plate and payload mass now)."""
        m = plate_mass(robot)
        if self.lateral_stiffness is not None:
            kxy, kz = self.lateral_stiffness, self.vertical_stiffness
        elif self.lateral_frequency is not None:
            kxy, kz = (m * (2 * math.pi * f) ** 2 for f in (self.lateral_frequency, self.vertical_frequency))
            for name, v in (("lateral_frequency", kxy), ("vertical_frequency", kz)):
                if not MIN_STIFFNESS <= v <= MAX_STIFFNESS:
                    raise fail(self, name, f"a frequency whose stiffness m_p (2 pi f)^2 is in [{MIN_STIFFNESS:g}, "
                               f"{MAX_STIFFNESS:g}] N/m (m_p = {m:.4g} kg)", getattr(self, name))
        else:
            kxy, kz = from_parts(robot)
        z = self.damping_ratio
        return Mount(kxy, kz, 2 * z * math.sqrt(kxy * m), 2 * z * math.sqrt(kz * m), m)


@dataclass(frozen=True)
class Mount:
    """The mount's resolved numbers: k_xy, k_z [N/m], c_xy, c_z [N.s/m] (S4), and the plate's mass m_p [kg]
    they were derived with (the plant's mass, which ``set_payload`` changes, is the one in ``pack``)."""

    lateral_stiffness: float
    vertical_stiffness: float
    lateral_damping: float
    vertical_damping: float
    plate_mass: float

    @property
    def frequencies_hz(self) -> tuple[float, float]:
        """(lateral, vertical) sqrt(k / m_p) / 2 pi [Hz]: the plate's on a held chain."""
        return tuple(math.sqrt(k / self.plate_mass) / (2 * math.pi)
                     for k in (self.lateral_stiffness, self.vertical_stiffness))

    @property
    def sag(self) -> float:
        """[m] the static sag m_p g / k_z (S6), at g = 9.81 (the plant uses its robot's g)."""
        return self.plate_mass * 9.81 / self.vertical_stiffness


def checked(owner, value) -> "StructureParams | None":
    """A plant's ``structure`` field: StructureParams or None, else ConfigError."""
    if value is not None and not isinstance(value, StructureParams):
        raise ConfigError(f"{type(owner).__name__}.structure: expected StructureParams or None, got "
                          f"{type(value).__name__}")
    return value if value is not None and value.active else None


def plate_mass(robot) -> float:
    """m_p [kg]: the plate body's mass, plate + extra hardware + payload (M_tot less the rods' halves)."""
    pr = robot.params
    return pr.plate_mass + pr.plate_extra_mass + pr.payload_mass


def chain_robot(robot):
    """``robot`` without the plate's mass (plate, extra hardware, payload 0): the mechanism (S3) whose
    end point the mount attaches to. Its M_tot is the rods' ends n m_f / 2, its gravity theirs."""
    return dataclasses.replace(robot, params=robot.params.replace(plate_mass=0.0, plate_extra_mass=0.0,
                                                                  payload_mass=0.0))


def forearm_directions(robot, pose) -> np.ndarray:
    """(n, 3) unit vectors n_i along each leg's forearm at the plate position ``pose`` [m]: the rows of the
    inverse Jacobian are r_i^T / (r_i . t_i)."""
    Jinv = robot.inverse_jacobian(np.asarray(pose, float))
    return Jinv / np.linalg.norm(Jinv, axis=1)[:, None]


def stiffness_matrix(robot, parts=None, pose=None) -> np.ndarray:
    """K_full [N/m] (3, 3) of (S7): sum_i k_leg n_i n_i^T, k_leg of ``parts`` (default the robot's chosen
    parts), at ``pose`` (default ``reference_pose``)."""
    parts = parts or nominal_parts(robot)
    pose = reference_pose(robot) if pose is None else pose
    k_leg = rod_axial_stiffness(parts, robot.params.forearm_length)
    N = forearm_directions(robot, pose)
    return k_leg * N.T @ N


def from_parts(robot, parts=None, pose=None) -> tuple[float, float]:
    """(k_xy, k_z) [N/m] of (S7): the lateral mean and the vertical diagonal of ``stiffness_matrix``."""
    K = stiffness_matrix(robot, parts, pose)
    return 0.5 * float(K[0, 0] + K[1, 1]), float(K[2, 2])


def pack(mount: Mount, m_p: float, state_index: int) -> np.ndarray:
    """The kernels' vector (S_* indices): [k_xy, k_z, c_xy, c_z, m_p, 1 / m_p, index of u in the state]."""
    return np.array([mount.lateral_stiffness, mount.vertical_stiffness, mount.lateral_damping, mount.vertical_damping,
                     m_p, 1.0 / m_p, float(state_index)])


def chain_mass_matrix(p, x) -> np.ndarray:
    """[kg] (3, 3) the Cartesian mass matrix of the mechanism p (a chain: ``chain_robot``'s vector) at its
    end point x, at rest: the left side of ``plant_plate_kernel``'s equation."""
    n = int(p[0])
    W = leg_scratch(n)
    s = np.concatenate([np.asarray(x, float), np.zeros(3)])
    if plant_legs_kernel(p, s, W) != OK:
        raise ValueError(f"the chain does not close at x = {s[0:3]}")
    mp = p[1] - 0.5 * n * p[5]  # P_MTOT - n M_f / 2
    P = LEG_PITCH
    r = lambda row: float(np.sum(W[row * P:row * P + n]))  # noqa: E731
    a01, a02, a12 = r(W_M01), r(W_M02), r(W_M12)
    return np.array([[mp + r(W_M00), a01, a02], [a01, mp + r(W_M11), a12], [a02, a12, mp + r(W_M22)]])


def mount_rate(p, vector, x) -> float:
    """[1/s] the largest |lambda| of the mount's relative motion at x with the chain free (its
    transmissions neglected: much softer): u'' = -(M_c^-1 + I / m_p) (K u + C u'), the chain's mass
    matrix M_c from the chain's vector p. What RK4's sub-step must resolve."""
    M = chain_mass_matrix(p, x)
    A = np.linalg.inv(M) + np.eye(3) / vector[S_M]
    Kd = np.diag([vector[S_KXY], vector[S_KXY], vector[S_KZ]])
    Cd = np.diag([vector[S_CXY], vector[S_CXY], vector[S_CZ]])
    S = np.block([[np.zeros((3, 3)), np.eye(3)], [-A @ Kd, -A @ Cd]])
    return float(np.max(np.abs(np.linalg.eigvals(S))))


def check_substeps(plant, p, vector, x) -> float:
    """ConfigError unless the mount's fastest mode (``mount_rate``) times the plant's RK4 sub-step is <=
    RK4_MAX_RATE_STEP; returns the rate [1/s]."""
    rate = mount_rate(p, vector, x)
    dt = plant.Ts / plant.substeps
    if rate * dt > RK4_MAX_RATE_STEP:
        need = math.ceil(rate * plant.Ts / RK4_MAX_RATE_STEP)
        raise ConfigError(f"plant.substeps: expected at least {need} RK4 sub-steps per period for this plate mount "
                          f"(its fastest eigenvalue |lambda| = {rate:.4g} 1/s, {rate / (2 * math.pi):.4g} Hz, times the "
                          f"sub-step {dt:.3g} s must stay <= {RK4_MAX_RATE_STEP}; or a softer mount), got "
                          f"{plant.substeps}")
    return rate


def energy_terms(robot, vector, x, xd, uu) -> dict[str, float]:
    """[J] the plate body's terms of the energy balance at the chain's (x, x') and the mount's state uu =
    [u, u']: "kinetic_plate" 1/2 m_p |x' + u'|^2, "mount" 1/2 u^T K u (S5), "gravity_plate" m_p g (x + u)_z
    (``robot``: its g; m_p, K: the plant's ``vector``)."""
    u, v = np.asarray(uu[0:3], float), np.asarray(xd, float) + np.asarray(uu[3:6], float)
    m = float(vector[S_M])
    k = np.array([vector[S_KXY], vector[S_KXY], vector[S_KZ]])
    return {"kinetic_plate": 0.5 * m * float(v @ v), "mount": 0.5 * float(k @ (u * u)),
            "gravity_plate": m * robot.params.gravity * float(x[2] + u[2])}


# ---------------------------------------------------------------------------
# Compiled kernels
# ---------------------------------------------------------------------------


@njit(cache=True, inline="always")
def rigid_offset(e, end):
    """Where the mount's vector starts in the rigid plant's e (0: none), ``end`` the index past its drive
    errors: what follows them is nothing, the passive friction (N_PF), the mount (N_S), or both, in that
    order, and the lengths tell them apart."""
    rest = e.shape[0] - end
    return e.shape[0] - N_S if rest == N_S or rest == N_PF + N_S else 0


@njit(cache=True, error_model="numpy", inline="always")
def mount_force_legs(e, so, src, W):
    """The mount's force on the chain, -F = K u + C u' (S1) at the state src (u at src[e[so + S_Y]]),
    added to the chain's plate equation (S3) through leg 0's rows W_BX..W_BZ of the scratch W (the
    right-hand side subtracts them, as the passive friction's). Returns (-F (3), the damping's loss
    rate u'^T C u' (S5))."""
    yo = int(e[so + S_Y])
    kxy, kz, cxy, cz = e[so + S_KXY], e[so + S_KZ], e[so + S_CXY], e[so + S_CZ]
    v0, v1, v2 = src[yo + 3], src[yo + 4], src[yo + 5]
    f0 = kxy * src[yo] + cxy * v0
    f1 = kxy * src[yo + 1] + cxy * v1
    f2 = kz * src[yo + 2] + cz * v2
    W[W_BX * LEG_PITCH] -= f0
    W[W_BY * LEG_PITCH] -= f1
    W[W_BZ * LEG_PITCH] -= f2
    return f0, f1, f2, cxy * (v0 * v0 + v1 * v1) + cz * v2 * v2


@njit(cache=True, error_model="numpy", inline="always")
def mount_rates(p, e, so, src, f0, f1, f2, K, o):
    """K[o + yo:o + yo + 6] = (u', u'') with u'' = x_p'' - x'' (S2), x'' in K[o + 3:o + 6] (the chain's,
    already written), -F = (f0, f1, f2) from ``mount_force_legs``."""
    yo = int(e[so + S_Y])
    im = e[so + S_IM]
    g = p[P_G]
    K[o + yo] = src[yo + 3]
    K[o + yo + 1] = src[yo + 4]
    K[o + yo + 2] = src[yo + 5]
    K[o + yo + 3] = -f0 * im - K[o + 3]
    K[o + yo + 4] = -f1 * im - K[o + 4]
    K[o + yo + 5] = -f2 * im - g - K[o + 5]


@njit(cache=True, inline="always")
def add_plate(e, so, y, xdd, K):
    """The plate body's acceleration x_p'' = x'' + u'' into xdd (x'' there already), K holding f(y)."""
    yo = int(e[so + S_Y])
    xdd[0] += K[yo + 3]
    xdd[1] += K[yo + 4]
    xdd[2] += K[yo + 5]


__all__ = ["StructureParams", "Mount", "N_S", "MIN_STIFFNESS", "MAX_STIFFNESS", "DEFAULT_DAMPING_RATIO", "checked",
           "plate_mass", "chain_robot", "forearm_directions", "stiffness_matrix", "from_parts", "pack",
           "chain_mass_matrix", "mount_rate", "check_substeps", "energy_terms", "rigid_offset", "mount_force_legs",
           "mount_rates", "add_plate"]
