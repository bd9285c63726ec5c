"""The Delta family: n-legged translational PKMs, with R4 (n = 4, redundant) and Delta (n = 3).

Geometry (z up, the plate hangs below the base, z < 0, gravity along -z). Leg i
(i = 0 .. n-1) sits at the angle alpha_i around z; u_i = (cos alpha_i, sin alpha_i, 0)
is its radial direction. Its actuated arm turns about a horizontal axis tangent to the
circle of radius R_base, through the pivot

    A_i = R_base u_i + h_i e_z                       (h_i: per-leg pivot height, 0 by default)

The arm angle q_i is measured from the horizontal plane, positive *downwards* (as in
``par2.py``), so that the elbow is

    B_i(q_i) = A_i + L (cos q_i u_i - sin q_i e_z)

(elbow outwards = the usual Delta working mode, ``working_mode = +1``). A parallelogram
forearm of length l (two rods on ball joints) joins the elbow to the travelling plate,
which only translates; its attachment on the plate is C_i = x + r_plate u_i, x the plate
centre. The closure equations are

    |C_i - B_i(q_i)|^2 = l^2,        i = 0 .. n-1.

Differentiating them gives r_i . (x' - t_i q_i') = 0 with r_i = C_i - B_i and
t_i = dB_i/dq_i, hence the generalized inverse Jacobian of the paper, q' = J_m x', whose
row i is r_i^T / (r_i . t_i) (n x 3; n = 4 for R4, n = 3 for the Delta).

Dynamics, eq. (3)-(5) of Chemori et al. 2013, under H1-H3 (no friction, no forearm
inertia -- half of each forearm's mass at the elbow, half on the plate --, no gravity)::

    x'' = (M_T + J_m^T I_T J_m)^-1 J_m^T (Gamma - I_T J_m' x')            (3)
    Gamma = H M_T x'' + I_T (J_m' x' + J_m x'') = H M_T x'' + I_T q''     (5)
    M_T = M_tot I_3,   M_tot = M_tp + M_extra + n M_forearm / 2 + payload
    I_T = I_tot I_n,   I_tot = I_act + I_arm + (M_forearm / 2) L^2
    H = (J_m^T)^+ = J_m (J_m^T J_m)^-1          (= J_m^-T for n = 3)

The lumped model with what H1 and H3 neglect (``forward_dynamics_lumped``, ``inverse_dynamics_lumped``):
friction and gravity on eq. (3) and (5), the forearms still lumped as in H2. It is the model a
controller's designer would write (``pkmlab robot`` sizes torques with it), *not* the simulated
robot: the plant integrates the thin-rod model (``pkmlab.plant.delta_plant.plant_acceleration``:
each forearm a uniform rod, H2 dropped too), which carries less inertia than H2's half-masses. On
R4 over 300 workspace points with random torques (sigma 30 N.m) and velocities (2 m/s) their
accelerations differ by 4.7 % (median; 7.3 % p90, 20 % at most), at rest with zero torque by 3.2 %
(7.2 % at most)::

    x'' = (M_T + J_m^T I_T J_m)^-1 (J_m^T (Gamma - I_T J_m' x' - tau_f - G_q) - M_tot g e_z)
    tau_f = f_v q' + f_d tanh(q' / v_s)                                     (smooth dry friction)
    G_q,i = -g (c_a M_arm + M_forearm / 2) L cos q_i                        (arm + elbow half-forearm)

Both follow from the Lagrangian T = 1/2 x'^T M_T x' + 1/2 q'^T I_T q' (``kinetic_energy``),
V = M_tot g z + sum_i (c_a M_arm + M_forearm/2) g z_elbow,i, with the constraint q' = J_m x';
the test file checks them with a power balance.

Every value of the nominal parameters is *chosen* (the paper gives Table I's four
dynamic values for R4 and nothing else): each field says why. ``tests/test_delta_family.py``
checks the choices against what the paper does give (workspace cylinder r = 300 mm,
h = 100 mm around z = -0.54 m; 127 N.m enough for 100 G; M_tot ~ 0.625 kg).

Compiled kernels (``*_kernel``) read the packed parameter vector ``DeltaFamilyParams.vector()``
and write into preallocated outputs; they return a status code (OK, UNREACHABLE, SINGULAR,
NOT_CONVERGED, INCONSISTENT) and never raise, so that a compiled 10 kHz loop can call them.
Points are Cartesian plate positions x (3,), joint vectors have n entries.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numba import njit

from .validation import as_vec as _as_vec
from .validation import check_workspace as _check_workspace
from ..errors import ConvergenceError, SingularityError, WorkspaceError
from ..validation import check_bounds, check_choice, check_fields, check_in_range, check_values, fail

G_EARTH = 9.81  # m/s^2, the paper's "1 G"

# Kernel status codes (same values as par2 for the shared ones).
OK = 0
UNREACHABLE = 1
SINGULAR = 2
NOT_CONVERGED = 3
INCONSISTENT = 4

# Packed parameter vector: scalars, then one block of N_LEG values per leg.
(P_N, P_MTOT, P_ITOT, P_MA, P_CA, P_MF, P_FV, P_FD, P_VS, P_G, P_QMIN, P_QMAX, P_MODE, P_ASSEMBLY) = range(14)
N_SCALAR = 14
# Per-leg block: angle around z, pivot radius, pivot height, arm length, forearm length, plate
# radius, and cos/sin of the angle (precomputed: the 10 kHz loop evaluates the legs ~20 times a period).
LG_ALPHA, LG_RB, LG_H, LG_L, LG_LF, LG_RP, LG_CA, LG_SA, LG_OFF, LG_K0, LG_I2L = range(11)
N_LEG = 11  # the last five are derived: cos, sin of the angle, r_plate - R_base, L^2 - l^2, 1 / (2 L)


def soa_base(n: int) -> int:
    """Start of the field-by-field copy of the per-leg values in the packed vector: field f of leg i
    is at soa_base(n) + f n + i."""
    return N_SCALAR + N_LEG * n


R4_CYLINDER = (0.30, -0.59, -0.49)
"""(radius, z_min, z_max) [m] of the workspace cylinder R4 must contain (paper: r = 300 mm,
h = 100 mm; centred on z = -0.54 m, the height of the paper's Fig. 12 and 18-19)."""
DELTA_PICK_PLACE_Z = -0.80
"""[m] Chosen height of the bottom of the nominal Delta's 25/305/25 mm cycle (top at -0.775 m):
arms ~24 deg down at the cycle's centre, inverse conditioning >= 0.47 on the whole cycle in
every horizontal direction (best would be ~-0.65 m with the arms horizontal, but then the
vertical transmission is poor)."""

FK_STEP_TOL = 1e-13
"""[m] Gauss-Newton stops when the step is below this (consistent data then agree to ~1e-15 m)."""
FK_RESIDUAL_TOL = 1e-3
"""[m] Largest closure residual | |x - P_i| - l | accepted at the least-squares solution of an
overdetermined FK (n >= 4). Chosen: the motor angles of a robot with elastic transmissions are not
those of one plate position (the four rotors twist their springs independently: R4's internal
mode, and the 30 G run's deflections of a few mrad make residuals of ~0.1-0.5 mm), while 0.05 rad
of garbage on one joint makes several mm; 300x the ~3 um of an encoder quantum at the elbow."""
FK_MAX_ITER = 50
"""Iteration cap of the cold-start FK (a warm start at 10 kHz needs 1-3 iterations)."""
SINGULAR_TOL = 1e-9
"""Relative threshold on r_i . t_i / (L l) (serial singularity: arm and forearm aligned)."""


# ---------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------


@dataclass(frozen=True)
class DeltaFamilyParams:
    """Geometry and inertial parameters of one member of the Delta family (SI units).

    The defaults are the nominal R4 (``r4_params()``); ``delta_params()`` gives the nominal
    Delta. Every value is chosen unless marked "paper, Table I". Copy with changes:
    ``r4_params().replace(payload_mass=0.2)``.
    """

    leg_angles: tuple[float, ...] = (0.0, 0.5 * math.pi, math.pi, 1.5 * math.pi)
    """alpha_i [rad]: angular position of each leg around z; n = len(leg_angles). R4: four legs
    at 0/90/180/270 deg. Chosen: the symmetric layout (the paper's Fig. 4 is not dimensioned);
    it makes J_m^T J_m isotropic in x, y on the axis."""
    base_radius: float = 0.30
    """R_base [m]: radius of the circle of the arm pivots. Chosen with L and l from a scan of
    R_base - r_plate in 0.10-0.35 m, L in 0.20-0.35 m, l in 0.50-0.80 m: the net offset 0.25 m
    (with L = 0.30, l = 0.70) gives the best worst-case conditioning of J_m over the 300 mm x
    100 mm cylinder (~0.67) among the geometries whose 100 G peak torque stays below ~100 N.m."""
    plate_radius: float = 0.05
    """r_plate [m]: radius of the forearm attachments on the plate. Chosen (a 100 mm plate)."""
    arm_length: float = 0.30
    """L [m]: actuated arm, pivot to elbow. Chosen: I_arm = 0.005 kg m^2 (Table I) is a 0.167 kg
    uniform bar of 0.30 m. The scan (see base_radius) preferred 0.30 m to 0.25 m for the
    conditioning over the cylinder (0.675 vs 0.56) at the cost of ~10 % more torque at 100 G."""
    forearm_length: float = 0.70
    """l [m]: parallelogram rods, elbow to plate. Chosen (see base_radius): with l = 0.70 m the
    arms are ~17 deg down at the cylinder centre (z = -0.54 m) and the cylinder stays inside the
    reachable annulus l - L < |A_i C_i| < l + L of every leg with a margin (no singularity)."""
    leg_heights: tuple[float, ...] | None = None
    """h_i [m]: height of each pivot (None: all 0, the base plane is z = 0)."""
    base_radii: tuple[float, ...] | None = None
    """R_base,i [m]: radius of each pivot (None: all ``base_radius``). With ``leg_angles`` and
    ``leg_heights`` it places every pivot anywhere around the axis (an uneven base)."""
    plate_radii: tuple[float, ...] | None = None
    """r_plate,i [m]: radius of each forearm attachment on the plate (None: all ``plate_radius``)."""

    plate_mass: float = 0.2
    """M_tp [kg]: travelling plate. Paper, Table I."""
    plate_extra_mass: float = 0.295
    """[kg]: mass moving with the plate that Table I does not list (gripper, ball joints and rod
    ends, fasteners). Chosen so that M_tot = 0.2 + 0.295 + 4 x 0.065 / 2 = 0.625 kg, the
    effective moving mass the paper's best feedforward gain K_ffc = 0.625 kg reveals."""
    forearm_mass: float = 0.065
    """M_forearm [kg]: one forearm (the rod pair of one leg). Paper, Table I. H2: half at the
    elbow (adds M_forearm/2 L^2 to the joint inertia), half on the plate."""
    actuator_inertia: float = 0.003
    """I_act [kg m^2]: rotor of the (direct-drive) motor. Paper, Table I."""
    arm_inertia: float = 0.005
    """I_arm [kg m^2]: arm about its pivot. Paper, Table I."""
    arm_mass: float = 0.167
    """M_arm [kg]: mass of one arm, for the plant's gravity torque only. Chosen: the uniform bar
    of length L with I_arm = M_arm L^2 / 3 = 0.005 kg m^2."""
    arm_com_ratio: float = 0.5
    """c_a [-]: the arm's centre of mass at c_a L from the pivot (0.5: uniform bar). Chosen."""

    gravity: float = G_EARTH
    """g [m/s^2]: used by the plant-side terms only (eq. (3)/(5) neglect it, H3)."""
    payload_mass: float = 0.0
    """[kg]: payload carried by the plate (the paper's scenario A uses 0.2 kg)."""
    viscous_friction: float = 0.02
    """f_v [N m s/rad]: viscous friction of each actuated joint, plant only (H1 neglects it).
    Chosen small: R4's joints are designed for very small friction (H1)."""
    dry_friction: float = 0.2
    """f_d [N m]: dry (Coulomb) friction of each actuated joint, plant only. Chosen, ~0.2 % of
    the 127 N.m peak torque."""
    dry_friction_velocity: float = 0.02
    """v_s [rad/s]: f_d sign(q') is smoothed to f_d tanh(q'/v_s) so that RK4 stays stable;
    small against the 10-50 rad/s of a cycle."""
    joint_limits: tuple[float, float] = (math.radians(-60.0), math.radians(100.0))
    """[rad]: mechanical stops of every actuated joint (arm up 60 deg to down 100 deg). Chosen,
    with >= 20 deg of margin over the range the R4 cylinder needs (about -38 .. +74 deg)."""
    working_mode: int = 1
    """IK branch of every leg: +1 = elbows outwards (the usual Delta mode), -1 = inwards."""
    assembly_mode: int = -1
    """FK branch: -1 = plate below the elbows (the robot's assembly mode), +1 = above."""

    def __post_init__(self):
        """Refuse values without a meaning (ConfigError naming the field, what was expected and
        what was found):

        * leg_angles: at least 3 finite values; no two legs at the same angle (mod 2 pi, within
          1e-9 rad) and the same height (within 1e-9 m): the same leg twice; and not all legs in
          one vertical plane (every u_i = +-u): J_m would have rank 2 everywhere;
        * leg_heights: None or n finite values;
        * every float field finite; base_radius, arm_length, forearm_length,
          dry_friction_velocity > 0; plate_radius, masses, inertias, frictions, payload and
          gravity >= 0 (gravity is along -z by convention; 0 = gravity-free);
          arm_com_ratio in [0, 1] (a fraction of L); not inertia-free (M_tot = I_tot = 0 leaves
          the mass matrix M_T + J_m^T I_T J_m = 0);
        * joint_limits (low, high) with -pi <= low < high <= pi (the IK wraps to (-pi, pi]);
          working_mode and assembly_mode in {-1, +1};
        * assembly: the plate must close with its centre on the z axis below every pivot. There
          leg i's closure in its plane reads |A_i C_i|^2 = d^2 + (z - h_i)^2 with
          d = |base_radius - plate_radius|, and it closes iff |L - l| <= |A_i C_i| <= L + l.
          Hence d < L + l and, with rho = sqrt((L + l)^2 - d^2), sigma = sqrt(max(0, (L - l)^2 - d^2)),
          a common z < min h_i exists iff max h_i - min h_i < rho - sigma (strict: on the
          boundary the arm and forearm are aligned, a serial singularity).
        """
        o = self
        n = len(check_values(o, "leg_angles", self.leg_angles, min_length=3, unit="rad"))
        if self.leg_heights is not None:
            check_values(o, "leg_heights", self.leg_heights, length=n, unit="m")
        if self.base_radii is not None:
            check_values(o, "base_radii", self.base_radii, length=n, unit="m")
            if min(self.base_radii) <= 0.0:
                raise fail(o, "base_radii", "n pivot radii > 0 m", self.base_radii)
        if self.plate_radii is not None:
            check_values(o, "plate_radii", self.plate_radii, length=n, unit="m")
            if min(self.plate_radii) < 0.0:
                raise fail(o, "plate_radii", "n attachment radii >= 0 m", self.plate_radii)
        check_fields(o, positive=("base_radius", "arm_length", "forearm_length", "dry_friction_velocity"),
                     nonnegative=("plate_radius", "plate_mass", "plate_extra_mass", "forearm_mass", "actuator_inertia",
                                  "arm_inertia", "arm_mass", "payload_mass", "viscous_friction", "dry_friction",
                                  "gravity"),
                     units=dict(base_radius="m", arm_length="m", forearm_length="m", plate_radius="m",
                                dry_friction_velocity="rad/s", gravity="m/s^2"))
        check_in_range(o, "arm_com_ratio", self.arm_com_ratio, 0.0, 1.0)
        if self.moving_mass == 0.0 and self.joint_inertia == 0.0:
            raise fail(o, "plate_mass", "a robot with some inertia (moving mass M_tot > 0 or joint inertia "
                       "I_tot > 0; else the mass matrix is 0)", self.plate_mass)
        check_bounds(o, "joint_limits", self.joint_limits, -math.pi, math.pi, "rad")
        check_choice(o, "working_mode", self.working_mode, (-1, 1))
        check_choice(o, "assembly_mode", self.assembly_mode, (-1, 1))
        # legs: distinct, not all in one vertical plane
        h = tuple(self.leg_heights) if self.leg_heights is not None else (0.0,) * n
        a = self.leg_angles
        for i in range(n):
            for j in range(i):
                da = math.atan2(math.sin(a[i] - a[j]), math.cos(a[i] - a[j]))
                if abs(da) < 1e-9 and abs(h[i] - h[j]) < 1e-9:
                    raise fail(o, "leg_angles", f"distinct legs (legs {j} and {i} are at the same angle and height)",
                               self.leg_angles)
        # smallest eigenvalue of (1/n) sum u_i u_i^T (2 x 2): 0 iff every u_i = +-u
        sxx = sum(math.cos(x) ** 2 for x in a) / n
        sxy = sum(math.cos(x) * math.sin(x) for x in a) / n
        if 0.5 - math.hypot(sxx - 0.5, sxy) < 1e-12:
            raise fail(o, "leg_angles", "legs not all in one vertical plane (J_m would have rank 2)",
                       self.leg_angles)
        # assembly on the axis: leg i closes at heights z with sigma_i <= h_i - z <= rho_i
        L, l = self.arm_length, self.forearm_length
        ds = [abs(rb - rp) for rb, rp in zip(self.leg_base_radii, self.leg_plate_radii)]
        d = max(ds)
        if not d < L + l:
            raise fail(o, "forearm_length", f"a plate that can close on the z axis: |base_radius - plate_radius| < "
                       f"arm_length + forearm_length for every leg (here {d:.6g} m >= {L + l:.6g} m)", l)
        rho = [math.sqrt((L + l) ** 2 - di * di) for di in ds]
        sigma = [math.sqrt(max(0.0, (L - l) ** 2 - di * di)) for di in ds]
        spread = max(h) - min(h)
        if len(set(ds)) == 1:  # the same closure for every leg: a common z iff the spread < rho - sigma
            if not spread < rho[0] - sigma[0]:
                raise fail(o, "leg_heights", f"pivot heights that let the plate close on the z axis below every "
                           f"pivot: max - min < {rho[0] - sigma[0]:.6g} m (here {spread:.6g} m)", self.leg_heights)
        else:  # z above every leg's lowest reach and below every leg's highest (strict: aligned = singular)
            lowest = max(hi - r for hi, r in zip(h, rho))
            highest = min(hi - s for hi, s in zip(h, sigma))
            if not lowest < highest - 1e-12 * (L + l):
                raise fail(o, "leg_heights", f"pivot heights and radii that let the plate close on the z axis below "
                           f"every pivot (the legs' reaches along the axis do not overlap; pivot heights spread "
                           f"{spread:.6g} m)", self.leg_heights)

    def replace(self, **changes) -> "DeltaFamilyParams":
        return replace(self, **changes)

    @property
    def n_legs(self) -> int:
        return len(self.leg_angles)

    @property
    def leg_base_radii(self) -> tuple[float, ...]:
        """R_base,i of every leg [m]."""
        return tuple(self.base_radii) if self.base_radii is not None else (self.base_radius,) * self.n_legs

    @property
    def leg_plate_radii(self) -> tuple[float, ...]:
        """r_plate,i of every leg [m]."""
        return tuple(self.plate_radii) if self.plate_radii is not None else (self.plate_radius,) * self.n_legs

    @property
    def moving_mass(self) -> float:
        """M_tot [kg] of eq. (3): plate + extra hardware + n half forearms (H2) + payload."""
        return self.plate_mass + self.plate_extra_mass + 0.5 * self.n_legs * self.forearm_mass + self.payload_mass

    @property
    def joint_inertia(self) -> float:
        """I_tot [kg m^2] of eq. (3): I_act + I_arm + (M_forearm / 2) L^2 (the elbow half of H2)."""
        return self.actuator_inertia + self.arm_inertia + 0.5 * self.forearm_mass * self.arm_length**2

    def vector(self) -> np.ndarray:
        """Pack into the float vector the compiled kernels read: N_SCALAR values, a block of N_LEG per
        leg, then the same per-leg values field by field (n contiguous values per field, from
        soa_base(n)), which the plant's dynamics read in loops the compiler vectorises."""
        n = self.n_legs
        v = np.empty(N_SCALAR + 2 * N_LEG * n)
        v[P_N] = n
        v[P_MTOT] = self.moving_mass
        v[P_ITOT] = self.joint_inertia
        v[P_MA] = self.arm_mass
        v[P_CA] = self.arm_com_ratio
        v[P_MF] = self.forearm_mass
        v[P_FV] = self.viscous_friction
        v[P_FD] = self.dry_friction
        v[P_VS] = self.dry_friction_velocity
        v[P_G] = self.gravity
        v[P_QMIN], v[P_QMAX] = self.joint_limits
        v[P_MODE] = self.working_mode
        v[P_ASSEMBLY] = self.assembly_mode
        heights = self.leg_heights if self.leg_heights is not None else (0.0,) * n
        rbs, rps = self.leg_base_radii, self.leg_plate_radii
        for i in range(n):
            b = N_SCALAR + N_LEG * i
            v[b + LG_ALPHA] = self.leg_angles[i]
            v[b + LG_CA] = math.cos(self.leg_angles[i])
            v[b + LG_SA] = math.sin(self.leg_angles[i])
            v[b + LG_OFF] = rps[i] - rbs[i]
            v[b + LG_K0] = self.arm_length**2 - self.forearm_length**2
            v[b + LG_I2L] = 0.5 / self.arm_length
            v[b + LG_RB] = rbs[i]
            v[b + LG_H] = heights[i]
            v[b + LG_L] = self.arm_length
            v[b + LG_LF] = self.forearm_length
            v[b + LG_RP] = rps[i]
        S = soa_base(n)
        for f in range(N_LEG):
            for i in range(n):
                v[S + f * n + i] = v[N_SCALAR + N_LEG * i + f]
        return v


def r4_params(**changes) -> DeltaFamilyParams:
    """Nominal R4 parameters (n = 4, redundantly actuated): Table I values plus the chosen geometry,
    with ``changes`` (fields of DeltaFamilyParams) applied, e.g. ``r4_params(forearm_length=0.9)``."""
    return DeltaFamilyParams().replace(**changes)


def delta_params(**changes) -> DeltaFamilyParams:
    """Nominal industrial-size Delta parameters (n = 3), with ``changes`` applied. Every value chosen
    (not a model of any product)."""
    return _delta_nominal().replace(**changes)


R4Params = r4_params
"""Deprecated name of ``r4_params`` (it looked like a class)."""
DeltaParams = delta_params
"""Deprecated name of ``delta_params``."""


def _delta_nominal() -> DeltaFamilyParams:
    return DeltaFamilyParams(
        leg_angles=(0.0, 2.0 * math.pi / 3.0, 4.0 * math.pi / 3.0),  # the classic 120 deg layout
        base_radius=0.20,  # 400 mm pivot circle: typical of 1.1-1.3 m reach Delta robots
        plate_radius=0.05,  # 100 mm plate with room for a tool flange
        arm_length=0.35,  # typical industrial arm, ~ l / 2.3
        forearm_length=0.80,  # typical industrial forearm; 0.8 + 0.35 gives ~1.1 m working diameter
        plate_mass=1.0,  # ~1 kg-class plate with tool flange and ball joints
        plate_extra_mass=0.0,  # everything on the plate is already in plate_mass
        forearm_mass=0.30,  # carbon rod pair with ball-joint cups
        actuator_inertia=0.05,  # geared servo: rotor ~6e-5 kg m^2 times a 30:1 ratio squared
        arm_inertia=0.04,  # ~1 kg aluminium arm of 0.35 m: M L^2 / 3
        arm_mass=1.0,  # see arm_inertia
        arm_com_ratio=0.5,  # uniform arm
        viscous_friction=0.5,  # geared joint: larger than R4's direct drive
        dry_friction=2.0,  # geared joint
        joint_limits=(math.radians(-60.0), math.radians(100.0)),  # as R4: arm 60 deg up to 100 deg down
    )


# ---------------------------------------------------------------------------
# Compiled kernels. x (3,), q (n,). All lengths in m, angles in rad.
# ---------------------------------------------------------------------------
#
# The kernels a 10 kHz loop calls every period are compiled with ``_nrt=False`` (numba's option for
# code without its reference counting): they allocate nothing, and with reference counting a call
# of a compiled function counts every array argument up on entry and down on return, each an atomic
# operation behind a call (measured: a supervise_kernel call with its 12 arrays, 470 ns -> 120 ns).
# The kernels that allocate (fk_kernel, par2_outputs, ...) keep it.


@njit(cache=True, _nrt=False)
def _leg(p, x, qi, i):
    """Leg i at plate position x and arm angle qi.

    Returns r = C_i - B_i, t = dB_i/dq_i and e = B_i - A_i (9 floats) and L, l.
    """
    b = N_SCALAR + N_LEG * i
    ca = p[b + LG_CA]
    sa = p[b + LG_SA]
    rb = p[b + LG_RB]
    h = p[b + LG_H]
    L = p[b + LG_L]
    rp = p[b + LG_RP]
    cq = math.cos(qi)
    sq = math.sin(qi)
    ex = L * cq * ca
    ey = L * cq * sa
    ez = -L * sq
    rx = x[0] + (rp - rb) * ca - ex
    ry = x[1] + (rp - rb) * sa - ey
    rz = x[2] - h - ez
    tx = -L * sq * ca
    ty = -L * sq * sa
    tz = -L * cq
    return rx, ry, rz, tx, ty, tz, ex, ey, ez, L, p[b + LG_LF]


@njit(cache=True, error_model="numpy", _nrt=False)
def _leg_plane(p, x, i):
    """Leg i's closure in its plane: d = C_i - A_i = (dx, dy, dz), its radial component a, R = |(a, dz)|
    and cr = k / R with k = (|d|^2 + L^2 - l^2) / (2 L). Returns (ok, dx, dy, dz, a, 1 / R, cr);
    ok is False where the leg cannot close (|cr| > 1, or R = 0)."""
    b = N_SCALAR + N_LEG * i
    ca = p[b + LG_CA]
    sa = p[b + LG_SA]
    off = p[b + LG_OFF]
    dx = x[0] + off * ca
    dy = x[1] + off * sa
    dz = x[2] - p[b + LG_H]
    a = dx * ca + dy * sa
    R = math.sqrt(a * a + dz * dz)
    if R < 1e-12:
        return False, dx, dy, dz, a, 0.0, 0.0
    iR = 1.0 / R
    cr = (dx * dx + dy * dy + dz * dz + p[b + LG_K0]) * p[b + LG_I2L] * iR
    return -1.0 <= cr <= 1.0, dx, dy, dz, a, iR, cr


@njit(cache=True, _nrt=False)
def ik_kernel(p, x, q_out):
    """Inverse kinematics: q_out[i] [rad] of the plate position x [m], working mode p[P_MODE].

    Closure |C_i - B_i|^2 = l^2 in the leg plane: a cos q - c sin q = k with a, c the radial
    and vertical components of d = C_i - A_i and k = (|d|^2 + L^2 - l^2) / (2 L), so
    q = -atan2(c, a) - mode acos(k / sqrt(a^2 + c^2)). Returns OK or UNREACHABLE.
    """
    n = int(p[P_N])
    mode = p[P_MODE]
    for i in range(n):
        ok, dx, dy, dz, a, iR, cr = _leg_plane(p, x, i)
        if not ok:
            return UNREACHABLE
        qi = -math.atan2(dz, a) - mode * math.acos(cr)  # in (-2 pi, 2 pi)
        if qi > math.pi:  # wrap to (-pi, pi]
            qi -= 2.0 * math.pi
        elif qi <= -math.pi:
            qi += 2.0 * math.pi
        q_out[i] = qi
    return OK


@njit(cache=True, _nrt=False)
def _sphere_centre(p, q, i):
    """P_i = B_i(q_i) - r_plate u_i: the plate centre lies on the sphere (P_i, l_i)."""
    b = N_SCALAR + N_LEG * i
    ca = p[b + LG_CA]
    sa = p[b + LG_SA]
    rad = p[b + LG_RB] + p[b + LG_L] * math.cos(q[i]) - p[b + LG_RP]
    return rad * ca, rad * sa, p[b + LG_H] - p[b + LG_L] * math.sin(q[i]), p[b + LG_LF]


@njit(cache=True, _nrt=False)
def _trilaterate(p, q, i0, i1, i2, x_out):
    """Closed-form FK from legs i0, i1, i2: intersection of three spheres, in the assembly mode
    p[P_ASSEMBLY] (-1: the lower of the two points). Returns OK, UNREACHABLE or SINGULAR."""
    ax, ay, az, r1 = _sphere_centre(p, q, i0)
    bx, by, bz, r2 = _sphere_centre(p, q, i1)
    cx, cy, cz, r3 = _sphere_centre(p, q, i2)
    ux, uy, uz = bx - ax, by - ay, bz - az
    d = math.sqrt(ux * ux + uy * uy + uz * uz)
    if d < 1e-12:
        return SINGULAR
    ux, uy, uz = ux / d, uy / d, uz / d
    wx, wy, wz = cx - ax, cy - ay, cz - az
    ii = ux * wx + uy * wy + uz * wz
    vx, vy, vz = wx - ii * ux, wy - ii * uy, wz - ii * uz
    j = math.sqrt(vx * vx + vy * vy + vz * vz)
    if j < 1e-12:
        return SINGULAR
    vx, vy, vz = vx / j, vy / j, vz / j
    nx = uy * vz - uz * vy
    ny = uz * vx - ux * vz
    nz = ux * vy - uy * vx
    X = (r1 * r1 - r2 * r2 + d * d) / (2.0 * d)
    Y = (r1 * r1 - r3 * r3 + ii * ii + j * j) / (2.0 * j) - ii * X / j
    Z2 = r1 * r1 - X * X - Y * Y
    if Z2 < 0.0:
        return UNREACHABLE
    Z = math.sqrt(Z2)
    s = p[P_ASSEMBLY] if nz >= 0.0 else -p[P_ASSEMBLY]
    x_out[0] = ax + X * ux + Y * vx + s * Z * nx
    x_out[1] = ay + X * uy + Y * vy + s * Z * ny
    x_out[2] = az + X * uz + Y * vz + s * Z * nz
    return OK


@njit(cache=True, _nrt=False)
def _solve3(A, rhs, out):
    """out = A^-1 rhs for a 3x3 A (cofactors); returns SINGULAR if A is numerically singular."""
    c00 = A[1, 1] * A[2, 2] - A[1, 2] * A[2, 1]
    c01 = A[1, 2] * A[2, 0] - A[1, 0] * A[2, 2]
    c02 = A[1, 0] * A[2, 1] - A[1, 1] * A[2, 0]
    det = A[0, 0] * c00 + A[0, 1] * c01 + A[0, 2] * c02
    scale = 0.0
    for r in range(3):
        for c in range(3):
            scale = max(scale, abs(A[r, c]))
    if scale == 0.0 or abs(det) <= 1e-14 * scale * scale * scale:
        return SINGULAR
    c10 = A[0, 2] * A[2, 1] - A[0, 1] * A[2, 2]
    c11 = A[0, 0] * A[2, 2] - A[0, 2] * A[2, 0]
    c12 = A[0, 1] * A[2, 0] - A[0, 0] * A[2, 1]
    c20 = A[0, 1] * A[1, 2] - A[0, 2] * A[1, 1]
    c21 = A[0, 2] * A[1, 0] - A[0, 0] * A[1, 2]
    c22 = A[0, 0] * A[1, 1] - A[0, 1] * A[1, 0]
    r0, r1, r2 = rhs[0], rhs[1], rhs[2]
    out[0] = (c00 * r0 + c10 * r1 + c20 * r2) / det
    out[1] = (c01 * r0 + c11 * r1 + c21 * r2) / det
    out[2] = (c02 * r0 + c12 * r1 + c22 * r2) / det
    return OK


@njit(cache=True)
def fk_kernel(p, q, x_guess, use_guess, x_out):
    """Forward kinematics: plate position x_out [m] of the joint angles q [rad] (see fk_solve)."""
    n = int(p[P_N])
    return fk_solve(p, q, x_guess, use_guess, x_out, np.empty((n, 4)), np.empty((3, 3)), np.empty((3, 3)),
                    np.empty(3), np.empty(3), np.empty(3))


@njit(cache=True, _nrt=False)
def fk_solve(p, q, x_guess, use_guess, x_out, C, A, Am, g, dlt, xn):
    """Forward kinematics: plate position x_out [m] of the joint angles q [rad], with the caller's
    scratch (C (n, 4): sphere centres and radii; A, Am (3, 3); g, dlt, xn (3,)), so that the 10 kHz
    estimator allocates nothing.

    n = 3: closed form (three-sphere intersection, assembly mode p[P_ASSEMBLY]); x_guess unused.
    n >= 4: least squares on the n distance residuals e_i = |x - P_i| - l_i (Levenberg-Marquardt,
    pure Gauss-Newton steps while they reduce the cost), started from x_guess if use_guess (the
    previous sample, for the 10 kHz loop: 1-3 iterations) else from the closed form of legs 0-2.
    Stops when the step is below FK_STEP_TOL; returns INCONSISTENT if a residual is then above
    FK_RESIDUAL_TOL (joint angles that no plate position satisfies), NOT_CONVERGED after
    FK_MAX_ITER iterations, otherwise OK (or the closed form's UNREACHABLE / SINGULAR).
    """
    n = int(p[P_N])
    if n == 3:
        return _trilaterate(p, q, 0, 1, 2, x_out)
    if use_guess:
        x_out[0] = x_guess[0]
        x_out[1] = x_guess[1]
        x_out[2] = x_guess[2]
    else:
        st = _trilaterate(p, q, 0, 1, 2, x_out)
        if st != OK:
            # fallback: below the centroid of the sphere centres
            sx = 0.0
            sy = 0.0
            sz = 0.0
            sl = 0.0
            for i in range(n):
                cx, cy, cz, lf = _sphere_centre(p, q, i)
                sx += cx
                sy += cy
                sz += cz
                sl += lf
            x_out[0] = sx / n
            x_out[1] = sy / n
            x_out[2] = sz / n + p[P_ASSEMBLY] * 0.9 * sl / n
    for i in range(n):  # the sphere centres, once: they depend on q only
        C[i, 0], C[i, 1], C[i, 2], C[i, 3] = _sphere_centre(p, q, i)
    cost, emax = _fk_cost(C, x_out, A, g, True)
    mu = 0.0
    for _ in range(FK_MAX_ITER):
        trace = A[0, 0] + A[1, 1] + A[2, 2]
        accepted = False
        small = False
        for _inner in range(12):
            for r in range(3):
                for c in range(3):
                    Am[r, c] = A[r, c]
                Am[r, r] += mu
            st = _solve3(Am, g, dlt)
            if st != OK:
                mu = max(10.0 * mu, 1e-6 * trace)
                continue
            step = max(abs(dlt[0]), max(abs(dlt[1]), abs(dlt[2])))
            for r in range(3):
                xn[r] = x_out[r] - dlt[r]
            small = step < FK_STEP_TOL
            # the trial point's normal equations into Am, dlt (free now): an accepted step (the usual
            # case) needs them next, and evaluating them here saves a second pass over the legs
            cost_new, emax = _fk_cost(C, xn, Am, dlt, True)
            if cost_new <= cost or small:
                accepted = True
                break
            mu = max(10.0 * mu, 1e-6 * trace)
        if not accepted:
            return NOT_CONVERGED
        for r in range(3):
            x_out[r] = xn[r]
            g[r] = dlt[r]
            for c in range(3):
                A[r, c] = Am[r, c]
        mu = 0.0 if mu < 1e-12 * trace else 0.1 * mu
        cost = cost_new
        if small:
            if emax > FK_RESIDUAL_TOL:  # the largest residual |x - P_i| - l_i at x_out
                return INCONSISTENT
            return OK
    return NOT_CONVERGED


@njit(cache=True, _nrt=False)
def _fk_cost(C, x, A, g, build):
    """(sum of squared residuals e_i = |x - P_i| - l_i at x, max |e_i|) (C: rows P_i, l_i); if build,
    also A = N^T N and g = N^T e (N: unit normals)."""
    n = C.shape[0]
    if build:
        for r in range(3):
            g[r] = 0.0
            for c in range(3):
                A[r, c] = 0.0
    cost = 0.0
    emax = 0.0
    for i in range(n):
        dx, dy, dz = x[0] - C[i, 0], x[1] - C[i, 1], x[2] - C[i, 2]
        dist = math.sqrt(dx * dx + dy * dy + dz * dz)
        e = dist - C[i, 3]
        cost += e * e
        emax = max(emax, abs(e))
        if build and dist > 0.0:
            inv = 1.0 / dist
            nv0, nv1, nv2 = dx * inv, dy * inv, dz * inv
            g[0] += nv0 * e
            g[1] += nv1 * e
            g[2] += nv2 * e
            A[0, 0] += nv0 * nv0
            A[0, 1] += nv0 * nv1
            A[0, 2] += nv0 * nv2
            A[1, 1] += nv1 * nv1
            A[1, 2] += nv1 * nv2
            A[2, 2] += nv2 * nv2
    if build:
        A[1, 0] = A[0, 1]
        A[2, 0] = A[0, 2]
        A[2, 1] = A[1, 2]
    return cost, emax


@njit(cache=True, _nrt=False)
def inverse_jacobian_kernel(p, x, q, Jm):
    """J_m (n x 3) with q' = J_m x': row i = r_i^T / (r_i . t_i), from d/dt |C_i - B_i|^2 = 0.

    q must be IK(x). Returns OK or SINGULAR (|r_i . t_i| < SINGULAR_TOL L l: serial singularity).
    """
    n = int(p[P_N])
    for i in range(n):
        rx, ry, rz, tx, ty, tz, ex, ey, ez, L, lf = _leg(p, x, q[i], i)
        bt = rx * tx + ry * ty + rz * tz
        if abs(bt) < SINGULAR_TOL * L * lf:
            return SINGULAR
        Jm[i, 0] = rx / bt
        Jm[i, 1] = ry / bt
        Jm[i, 2] = rz / bt
    return OK


@njit(cache=True)
def inverse_jacobian_dot_kernel(p, x, q, xd, Jmd):
    """dJ_m/dt (n x 3) at (x, x'): row i = r'/b - r b'/b^2, b = r.t, r' = x' - t q_i',
    t' = -(B_i - A_i) q_i', b' = r'.t + r.t'. q must be IK(x). Returns OK or SINGULAR."""
    n = int(p[P_N])
    for i in range(n):
        rx, ry, rz, tx, ty, tz, ex, ey, ez, L, lf = _leg(p, x, q[i], i)
        bt = rx * tx + ry * ty + rz * tz
        if abs(bt) < SINGULAR_TOL * L * lf:
            return SINGULAR
        qd = (rx * xd[0] + ry * xd[1] + rz * xd[2]) / bt
        rdx = xd[0] - tx * qd
        rdy = xd[1] - ty * qd
        rdz = xd[2] - tz * qd
        btd = rdx * tx + rdy * ty + rdz * tz - (rx * ex + ry * ey + rz * ez) * qd
        f = btd / (bt * bt)
        Jmd[i, 0] = rdx / bt - rx * f
        Jmd[i, 1] = rdy / bt - ry * f
        Jmd[i, 2] = rdz / bt - rz * f
    return OK


@njit(cache=True)
def _gram(Jm):
    """J_m^T J_m (3 x 3)."""
    S = np.zeros((3, 3))
    for r in range(3):
        for c in range(3):
            s = 0.0
            for i in range(Jm.shape[0]):
                s += Jm[i, r] * Jm[i, c]
            S[r, c] = s
    return S


@njit(cache=True, _nrt=False)
def pinv_transpose_kernel(Jm, H):
    """H = (J_m^T)^+ = J_m (J_m^T J_m)^-1 (n x 3); J_m^T H = I_3 (H = J_m^-T for n = 3).

    The symmetric 3 x 3 Gram matrix is inverted by cofactors (allocation-free: the 10 kHz
    controllers call this every period). Returns OK or SINGULAR (J_m not of full column rank:
    parallel singularity)."""
    n = Jm.shape[0]
    s00 = 0.0
    s01 = 0.0
    s02 = 0.0
    s11 = 0.0
    s12 = 0.0
    s22 = 0.0
    for i in range(n):
        a, b, c = Jm[i, 0], Jm[i, 1], Jm[i, 2]
        s00 += a * a
        s01 += a * b
        s02 += a * c
        s11 += b * b
        s12 += b * c
        s22 += c * c
    c00 = s11 * s22 - s12 * s12
    c01 = s12 * s02 - s01 * s22
    c02 = s01 * s12 - s11 * s02
    det = s00 * c00 + s01 * c01 + s02 * c02
    scale = max(s00, max(s11, s22))
    if scale == 0.0 or abs(det) <= 1e-14 * scale * scale * scale:
        return SINGULAR
    c11 = s00 * s22 - s02 * s02
    c12 = s01 * s02 - s00 * s12
    c22 = s00 * s11 - s01 * s01
    idet = 1.0 / det
    for i in range(n):
        a, b, c = Jm[i, 0], Jm[i, 1], Jm[i, 2]
        H[i, 0] = (a * c00 + b * c01 + c * c02) * idet
        H[i, 1] = (a * c01 + b * c11 + c * c12) * idet
        H[i, 2] = (a * c02 + b * c12 + c * c22) * idet
    return OK


@njit(cache=True)
def conditioning_kernel(Jm):
    """Inverse condition number sigma_min / sigma_max of J_m in [0, 1] (0: singular).

    Closed-form eigenvalues of the symmetric 3x3 J_m^T J_m (trigonometric method)."""
    S = _gram(Jm)
    p1 = S[0, 1] ** 2 + S[0, 2] ** 2 + S[1, 2] ** 2
    qm = (S[0, 0] + S[1, 1] + S[2, 2]) / 3.0
    if qm <= 0.0:
        return 0.0
    p2 = (S[0, 0] - qm) ** 2 + (S[1, 1] - qm) ** 2 + (S[2, 2] - qm) ** 2 + 2.0 * p1
    pp = math.sqrt(p2 / 6.0)
    if pp <= 1e-15 * qm:
        return 1.0
    b00 = (S[0, 0] - qm) / pp
    b11 = (S[1, 1] - qm) / pp
    b22 = (S[2, 2] - qm) / pp
    b01 = S[0, 1] / pp
    b02 = S[0, 2] / pp
    b12 = S[1, 2] / pp
    detb = b00 * (b11 * b22 - b12 * b12) - b01 * (b01 * b22 - b12 * b02) + b02 * (b01 * b12 - b11 * b02)
    r = min(1.0, max(-1.0, 0.5 * detb))
    phi = math.acos(r) / 3.0
    lmax = qm + 2.0 * pp * math.cos(phi)
    lmin = qm + 2.0 * pp * math.cos(phi + 2.0 * math.pi / 3.0)
    if lmin <= 0.0:
        return 0.0
    return math.sqrt(lmin / lmax)


@njit(cache=True)
def workspace_kernel(p, X, cond_out):
    """For each row of X (k x 3): cond_out = inverse condition number of J_m if the point is
    reachable within the joint limits in the robot's assembly mode, -1 if unreachable, -2 beyond
    the joint limits, -3 in the other assembly mode (the FK of IK(x) is another point), 0 singular."""
    n = int(p[P_N])
    q = np.empty(n)
    Jm = np.empty((n, 3))
    xf = np.empty(3)
    dummy = np.zeros(3)
    for k in range(X.shape[0]):
        x = X[k]
        if ik_kernel(p, x, q) != OK:
            cond_out[k] = -1.0
            continue
        inside = True
        for i in range(n):
            if q[i] < p[P_QMIN] or q[i] > p[P_QMAX]:
                inside = False
        if not inside:
            cond_out[k] = -2.0
            continue
        if inverse_jacobian_kernel(p, x, q, Jm) != OK:
            cond_out[k] = 0.0
            continue
        if fk_kernel(p, q, dummy, False, xf) != OK or (
                abs(xf[0] - x[0]) + abs(xf[1] - x[1]) + abs(xf[2] - x[2]) > 1e-9):
            cond_out[k] = -3.0
            continue
        cond_out[k] = conditioning_kernel(Jm)


@njit(cache=True)
def joint_motion_kernel(p, X, Xd, Xdd, min_cond, Q, Qd, Qdd):
    """Joint motion of a sampled plate motion: for each row k of X, Xd, Xdd (N x 3, [m, m/s, m/s^2])

        q = IK(x),   q' = J_m x',   q'' = J_m x'' + J_m' x'        -> rows k of Q, Qd, Qdd (N x n)

    after the checks of ``workspace_kernel`` at the threshold min_cond: reachable, every q_i within
    [P_QMIN, P_QMAX], inverse conditioning of J_m >= min_cond, and the FK of q giving x back (the
    robot's assembly mode; kept so that the result is exactly that of ``DeltaFamilyWorkspace.contains``,
    it costs about as much as the rest). Comparisons are written so that NaN fails them.
    Returns -1 if every row passed, else the index of the first row that did not (rows from it on
    are not written).
    """
    n = int(p[P_N])
    q = np.empty(n)
    Jm = np.empty((n, 3))
    Jmd = np.empty((n, 3))
    xf = np.empty(3)
    dummy = np.zeros(3)
    qmin = p[P_QMIN]
    qmax = p[P_QMAX]
    for k in range(X.shape[0]):
        x = X[k]
        if ik_kernel(p, x, q) != OK:
            return k
        for i in range(n):
            if not (qmin <= q[i] <= qmax):
                return k
        if inverse_jacobian_kernel(p, x, q, Jm) != OK:
            return k
        if not (conditioning_kernel(Jm) >= min_cond):
            return k
        if fk_kernel(p, q, dummy, False, xf) != OK or not (
                abs(xf[0] - x[0]) + abs(xf[1] - x[1]) + abs(xf[2] - x[2]) <= 1e-9):
            return k
        xd = Xd[k]
        xdd = Xdd[k]
        if inverse_jacobian_dot_kernel(p, x, q, xd, Jmd) != OK:
            return k
        for i in range(n):
            Q[k, i] = q[i]
            Qd[k, i] = Jm[i, 0] * xd[0] + Jm[i, 1] * xd[1] + Jm[i, 2] * xd[2]
            Qdd[k, i] = (Jm[i, 0] * xdd[0] + Jm[i, 1] * xdd[1] + Jm[i, 2] * xdd[2]
                         + Jmd[i, 0] * xd[0] + Jmd[i, 1] * xd[1] + Jmd[i, 2] * xd[2])
    return -1


@njit(cache=True)
def _mass_solve(p, Jm, rhs, xdd):
    """xdd = (M_tot I_3 + I_tot J_m^T J_m)^-1 rhs."""
    n = Jm.shape[0]
    M = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            s = 0.0
            for i in range(n):
                s += Jm[i, r] * Jm[i, c]
            M[r, c] = p[P_ITOT] * s
        M[r, r] += p[P_MTOT]
    return _solve3(M, rhs, xdd)


@njit(cache=True)
def arm_gravity_kernel(p, q, out):
    """G_q,i = -g (c_a M_arm + M_forearm / 2) L_i cos q_i [N m]: the joint torque that holds the
    arm and its elbow half-forearm (H2) still (q positive downwards)."""
    n = int(p[P_N])
    for i in range(n):
        L = p[N_SCALAR + N_LEG * i + LG_L]
        out[i] = -p[P_G] * (p[P_CA] * p[P_MA] + 0.5 * p[P_MF]) * L * math.cos(q[i])


@njit(cache=True)
def friction_kernel(p, qd, out):
    """tau_f,i = f_v q_i' + f_d tanh(q_i' / v_s) [N m] (smooth dry friction)."""
    n = int(p[P_N])
    for i in range(n):
        out[i] = p[P_FV] * qd[i] + p[P_FD] * math.tanh(qd[i] / p[P_VS])


@njit(cache=True)
def _leg_motion(p, x, xd, q, Jm, Jmd):
    """q = IK(x), J_m(x) and J_m'(x, x') into the given arrays; returns OK, UNREACHABLE or SINGULAR."""
    st = ik_kernel(p, x, q)
    if st != OK:
        return st
    st = inverse_jacobian_kernel(p, x, q, Jm)
    if st != OK:
        return st
    inverse_jacobian_dot_kernel(p, x, q, xd, Jmd)
    return OK


@njit(cache=True)
def forward_dynamics_kernel(p, x, xd, tau, full, xdd):
    """Plate acceleration xdd [m/s^2] under the motor torques tau [N m].

    full = False: eq. (3), x'' = (M_T + J_m^T I_T J_m)^-1 J_m^T (Gamma - I_T J_m' x').
    full = True (plant): also joint friction, arm gravity and M_tot g e_z (module docstring).
    Returns OK, UNREACHABLE or SINGULAR.
    """
    n = int(p[P_N])
    q = np.empty(n)
    Jm = np.empty((n, 3))
    Jmd = np.empty((n, 3))
    st = _leg_motion(p, x, xd, q, Jm, Jmd)
    if st != OK:
        return st
    w = np.empty(n)
    for i in range(n):
        w[i] = tau[i] - p[P_ITOT] * (Jmd[i, 0] * xd[0] + Jmd[i, 1] * xd[1] + Jmd[i, 2] * xd[2])
    if full:
        g = np.empty(n)
        arm_gravity_kernel(p, q, g)
        for i in range(n):
            qd = Jm[i, 0] * xd[0] + Jm[i, 1] * xd[1] + Jm[i, 2] * xd[2]
            w[i] -= g[i] + p[P_FV] * qd + p[P_FD] * math.tanh(qd / p[P_VS])
    rhs = np.zeros(3)
    for c in range(3):
        s = 0.0
        for i in range(n):
            s += Jm[i, c] * w[i]
        rhs[c] = s
    if full:
        rhs[2] -= p[P_MTOT] * p[P_G]
    return _mass_solve(p, Jm, rhs, xdd)


@njit(cache=True)
def inverse_dynamics_kernel(p, x, xd, xdd, full, tau):
    """Motor torques tau [N m] for the plate motion (x, x', x'').

    full = False: eq. (5), Gamma = H M_T x'' + I_T (J_m' x' + J_m x'') (H = (J_m^T)^+).
    full = True: Gamma = H (M_T x'' + M_tot g e_z) + I_T q'' + tau_f(q') + G_q(q), the torque
    of minimum plate-force norm that makes the plant (``forward_dynamics_kernel(full=True)``)
    follow the motion. Returns OK, UNREACHABLE or SINGULAR.
    """
    n = int(p[P_N])
    q = np.empty(n)
    Jm = np.empty((n, 3))
    Jmd = np.empty((n, 3))
    st = _leg_motion(p, x, xd, q, Jm, Jmd)
    if st != OK:
        return st
    H = np.empty((n, 3))
    st = pinv_transpose_kernel(Jm, H)
    if st != OK:
        return st
    m = p[P_MTOT]
    f0 = m * xdd[0]
    f1 = m * xdd[1]
    f2 = m * xdd[2]
    if full:
        f2 += m * p[P_G]
    for i in range(n):
        qdd = (Jmd[i, 0] * xd[0] + Jmd[i, 1] * xd[1] + Jmd[i, 2] * xd[2]
               + Jm[i, 0] * xdd[0] + Jm[i, 1] * xdd[1] + Jm[i, 2] * xdd[2])
        tau[i] = H[i, 0] * f0 + H[i, 1] * f1 + H[i, 2] * f2 + p[P_ITOT] * qdd
    if full:
        g = np.empty(n)
        arm_gravity_kernel(p, q, g)
        for i in range(n):
            qd = Jm[i, 0] * xd[0] + Jm[i, 1] * xd[1] + Jm[i, 2] * xd[2]
            tau[i] += g[i] + p[P_FV] * qd + p[P_FD] * math.tanh(qd / p[P_VS])
    return OK


@njit(cache=True)
def state_derivative_kernel(p, s, tau, full, ds):
    """Plant state s = (x, x') (6,) -> ds = (x', x''), for an ODE integrator. Returns a status."""
    xdd = np.empty(3)
    st = forward_dynamics_kernel(p, s[0:3], s[3:6], tau, full, xdd)
    if st != OK:
        return st
    ds[0] = s[3]
    ds[1] = s[4]
    ds[2] = s[5]
    ds[3] = xdd[0]
    ds[4] = xdd[1]
    ds[5] = xdd[2]
    return OK


# ---------------------------------------------------------------------------
# The plant's dynamics: thin-rod forearms instead of H2's lumped halves
# ---------------------------------------------------------------------------
#
# A thin rigid rod between the elbow B_i and the plate attachment C_i has the velocity field
# v(s) = (1 - s) v_B + s v_C and the acceleration field a(s) = (1 - s) a_B + s a_C (s in [0, 1]),
# so its inertial virtual power is exactly
#     m [ a_B . dv_B / 3 + (a_B . dv_C + a_C . dv_B) / 6 + a_C . dv_C / 3 ]
# and its kinetic energy m (|v_B|^2 + v_B . v_C + |v_C|^2) / 6. With v_B = t_i q_i', q_i' = J_i x'
# (J_i: row i of J_m), v_C = x', a_B = t_i q_i'' - e_i q_i'^2 (t_i' = -e_i q_i', e_i = B_i - A_i),
# q_i'' = J_i x'' + J_i' x', the virtual power of the whole robot in the plate's coordinates gives
#
#   [M_p I + I_j sum J_i^T J_i + sum R_i] x'' = sum J_i^T (tau_i - I_j J_i' x' - tau_f,i - G_q,i)
#                                               - sum c_i - M_tot g e_z
#   R_i = (m/3) L^2 J_i^T J_i + (m/3) I + (m/6) (t_i J_i + J_i^T t_i^T)
#   c_i = (m/3) J_i^T (t_i . b_i) + (m/6) b_i,   b_i = t_i (J_i' x') - e_i q_i'^2
#
# with M_p = M_tot - n m/2 (plate, extra hardware, payload), I_j = I_act + I_arm, m = M_forearm.
# H2's lumped model is the same with R_i = (m/2) (L^2 J_i^T J_i + I) and c_i = (m/2) L^2 J_i^T J_i' x';
# the rods carry (m/6) (t_i J_i - I)^T (t_i J_i - I) less inertia, a pose- and direction-dependent
# difference that eq. (3)-(5) (and so the controllers) neglect. Gravity is the same in both (a
# rod's weight acts at its middle: half at each end). ``tests/test_delta_family.py`` checks the
# power balance of this model.


# The plant kernels' per-leg scratch W: a flat array of N_W rows of LEG_PITCH lanes, row r of leg i
# at W[r LEG_PITCH + i]. The constant pitch lets the compiler vectorise the loop over the legs (R4's
# four legs in one AVX2 pass, bit for bit the scalar arithmetic): with rows of n lanes (a (rows, n)
# array) the distance between rows is known only at run time and the loop stays scalar (R4's legs:
# 260 ns scalar, 100 ns vectorised). Rows: the leg's geometry (J_m row, tangent t, elbow offset e,
# J_m' x', q', R, k / R, r . t, cos q, sin q), the per-leg terms of the plate's equations (the mass
# matrix's six, (m/6) b, I_j J_i' x', the arm's gravity, (m/3) t . b), and two rows of the callers:
# W_TS, the joint torques ``plant_plate_kernel`` reads, and W_Q (the elastic plant's arm angles).
(W_J0, W_J1, W_J2, W_TX, W_TY, W_TZ, W_EX, W_EY, W_EZ, W_JDX, W_W, W_R, W_CR, W_BT, W_CQ, W_SQ, W_M00, W_M11, W_M22,
 W_M01, W_M02, W_M12, W_BX, W_BY, W_BZ, W_IJ, W_G, W_TB, W_Q, W_TS) = range(30)
N_W = 30
LEG_PITCH = 16
"""The most legs the plant kernels handle (``leg_scratch`` refuses more)."""
TANH_ONE = 20.0
"""tanh(v) rounds to exactly +-1.0 for |v| >= 19.07 (checked for numba's tanh over [19, 1e20]): the
friction's tanh is skipped there (a moving R4 joint is at |q' / v_s| > 20 about half the time)."""
TANH_SMALL = 0.625
"""Below this |v| the friction's tanh is Cephes' rational approximation (``_tanh_small``), the case of
a joint at rest or reversing (R4 r4-30g: 40 % of the legs' evaluations): a libm call there costs
~20 ns and spills the registers of the loop around it, 16 evaluations x 4 legs a period."""
_TP = (-9.64399179425052238628e-1, -9.92877231001918586564e1, -1.61468768441708447952e3)
_TQ = (1.12811678491632931402e2, 2.23548839060100448583e3, 4.84406305325125486048e3)


@njit(cache=True, inline="always")
def _tanh_small(v):
    """tanh(v) for |v| < TANH_SMALL: v + v^3 P(v^2) / Q(v^2) (Cephes' tanh.c), within 2 ulp of libm's
    (tests/test_elastic_loops.py checks it)."""
    z = v * v
    return v + v * z * ((_TP[0] * z + _TP[1]) * z + _TP[2]) / (((z + _TQ[0]) * z + _TQ[1]) * z + _TQ[2])


@njit(cache=True, inline="always")
def joint_friction(fv, fd, vs, v):
    """The joint friction torque [N m] at the joint velocity v [rad/s]: f_v v + f_d tanh(v / v_s)
    (its tanh: +-1 from TANH_ONE on, ``_tanh_small`` below TANH_SMALL, libm's between; a NaN
    velocity gives NaN)."""
    r = v / vs
    a = abs(r)
    if a >= TANH_ONE:
        th = math.copysign(1.0, r)
    elif a < TANH_SMALL:
        th = _tanh_small(r)
    else:
        th = math.tanh(r)
    return fv * v + fd * th


@njit(cache=True)
def leg_scratch(n):
    """The per-leg scratch W of ``plant_legs_kernel`` (see above; from Python or compiled code).
    Raises ValueError for more than LEG_PITCH legs."""
    if n > LEG_PITCH:
        raise ValueError("the plant kernels handle robots of at most LEG_PITCH = 16 legs")
    return np.empty(N_W * LEG_PITCH)


@njit(cache=True, error_model="numpy", inline="always")
def plant_legs_kernel(p, s, W):
    """Every leg at the state s = (x, x') (at least 6 values) into the per-leg scratch W (all rows
    but W_Q and W_TS; ``leg_scratch``): its closure, forearm, tangent, J_m row and J_m' x', and its
    terms of the plate's equations (``plant_plate_kernel``). Returns OK, or the first leg's (in leg
    order) UNREACHABLE (no closure: R = 0 or |k / R| > 1, NaN included) or SINGULAR
    (|r . t| < SINGULAR_TOL L l: serial singularity).

    The legs are solved without angles: the IK of ``_leg_plane``, with cos q, sin q of
    q = phi_1 + phi_2, phi_1 = -atan2(c, a), phi_2 = -mode acos(k / R), by the angle-sum formulas
    (ik_kernel gives q itself). One branch-free loop over the legs (vectorised, see W) that also
    flags a failing leg; only then are the legs searched in order for the status."""
    n = int(p[P_N])
    S = N_SCALAR + N_LEG * n
    mode = p[P_MODE]
    m = p[P_MF]
    m3 = m / 3.0
    m6 = m / 6.0
    wg = p[P_G] * (p[P_CA] * p[P_MA] + 0.5 * m)
    itot = p[P_ITOT]
    x0, x1, x2, v0, v1, v2 = s[0], s[1], s[2], s[3], s[4], s[5]
    P = LEG_PITCH
    bad = False
    for i in range(n):
        ca = p[S + LG_CA * n + i]
        sa = p[S + LG_SA * n + i]
        L = p[S + LG_L * n + i]
        off = p[S + LG_OFF * n + i]
        dx = x0 + off * ca
        dy = x1 + off * sa
        dz = x2 - p[S + LG_H * n + i]
        a = dx * ca + dy * sa
        R = math.sqrt(a * a + dz * dz)
        iR = 1.0 / R
        cr = (dx * dx + dy * dy + dz * dz + p[S + LG_K0 * n + i]) * p[S + LG_I2L * n + i] * iR
        ms2 = mode * math.sqrt(1.0 - cr * cr)
        cq = (a * cr - dz * ms2) * iR
        sq = -(dz * cr + a * ms2) * iR
        ex = L * cq * ca  # elbow offset e = B - A, forearm r = C - B, tangent t = dB/dq
        ey = L * cq * sa
        ez = -L * sq
        rx = dx - ex
        ry = dy - ey
        rz = dz - ez
        tx = -L * sq * ca
        ty = -L * sq * sa
        tz = -L * cq
        bt = rx * tx + ry * ty + rz * tz
        ib = 1.0 / bt
        j0 = rx * ib
        j1 = ry * ib
        j2 = rz * ib
        w = j0 * v0 + j1 * v1 + j2 * v2
        # J_i' x' (inverse_jacobian_dot_kernel's formula, contracted with x')
        rdx = v0 - tx * w
        rdy = v1 - ty * w
        rdz = v2 - tz * w
        btd = rdx * tx + rdy * ty + rdz * tz - (rx * ex + ry * ey + rz * ez) * w
        jdx = (rdx * v0 + rdy * v1 + rdz * v2 - w * btd) * ib
        W[W_J0 * P + i] = j0
        W[W_J1 * P + i] = j1
        W[W_J2 * P + i] = j2
        W[W_TX * P + i] = tx
        W[W_TY * P + i] = ty
        W[W_TZ * P + i] = tz
        W[W_EX * P + i] = ex
        W[W_EY * P + i] = ey
        W[W_EZ * P + i] = ez
        W[W_JDX * P + i] = jdx
        W[W_W * P + i] = w
        W[W_R * P + i] = R
        W[W_CR * P + i] = cr
        W[W_BT * P + i] = bt
        W[W_CQ * P + i] = cq
        W[W_SQ * P + i] = sq
        # the leg's terms of the mass matrix and right-hand side (see above), b = t (J_i' x') - e q'^2
        Ij = itot - 0.5 * m * L * L
        kj = Ij + m * L * L / 3.0  # coefficient of J_i^T J_i
        W[W_M00 * P + i] = kj * j0 * j0 + m3 + m3 * tx * j0
        W[W_M11 * P + i] = kj * j1 * j1 + m3 + m3 * ty * j1
        W[W_M22 * P + i] = kj * j2 * j2 + m3 + m3 * tz * j2
        W[W_M01 * P + i] = kj * j0 * j1 + m6 * (tx * j1 + ty * j0)
        W[W_M02 * P + i] = kj * j0 * j2 + m6 * (tx * j2 + tz * j0)
        W[W_M12 * P + i] = kj * j1 * j2 + m6 * (ty * j2 + tz * j1)
        bx = tx * jdx - ex * w * w
        by = ty * jdx - ey * w * w
        bz = tz * jdx - ez * w * w
        W[W_BX * P + i] = m6 * bx
        W[W_BY * P + i] = m6 * by
        W[W_BZ * P + i] = m6 * bz
        W[W_IJ * P + i] = Ij * jdx
        W[W_G * P + i] = wg * tz  # -g (c_a M_arm + M_forearm / 2) L cos q, with t_z = -L cos q
        W[W_TB * P + i] = m3 * (tx * bx + ty * by + tz * bz)
        # (non-short-circuit | keeps the loop branch-free; cr != cr: NaN)
        bad |= (R < 1e-12) | (cr < -1.0) | (cr > 1.0) | (cr != cr) | (
            abs(bt) < SINGULAR_TOL * L * p[S + LG_LF * n + i])
    if not bad:
        return OK
    for i in range(n):  # a leg failed: the first one's status, in leg order
        if W[W_R * P + i] < 1e-12 or not -1.0 <= W[W_CR * P + i] <= 1.0:
            return UNREACHABLE
        if abs(W[W_BT * P + i]) < SINGULAR_TOL * p[S + LG_L * n + i] * p[S + LG_LF * n + i]:
            return SINGULAR
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def plant_plate_kernel(p, friction, W, out, o):
    """The plate acceleration x'' [m/s^2] (into out[o:o + 3]) of the legs in W (``plant_legs_kernel``)
    under the joint torques in row W_TS, less the joint friction (``joint_friction``) if
    ``friction``: the symmetric 3x3 mass matrix and the right-hand side of the model above, summed
    in leg order, solved by cofactors. Returns OK or SINGULAR."""
    n = int(p[P_N])
    mp = p[P_MTOT] - 0.5 * n * p[P_MF]
    fv, fd, vs = p[P_FV], p[P_FD], p[P_VS]
    P = LEG_PITCH
    a00 = mp
    a11 = mp
    a22 = mp
    a01 = 0.0
    a02 = 0.0
    a12 = 0.0
    r0 = 0.0
    r1 = 0.0
    r2 = -p[P_MTOT] * p[P_G]
    for i in range(n):
        a00 += W[W_M00 * P + i]
        a11 += W[W_M11 * P + i]
        a22 += W[W_M22 * P + i]
        a01 += W[W_M01 * P + i]
        a02 += W[W_M02 * P + i]
        a12 += W[W_M12 * P + i]
        # u = tau - I_j J_i' x' - tau_f - G_q - (m/3) t . b, in this order
        if friction:
            u = W[W_TS * P + i] - W[W_IJ * P + i] - joint_friction(fv, fd, vs, W[W_W * P + i]) - W[W_G * P + i] \
                - W[W_TB * P + i]
        else:
            u = W[W_TS * P + i] - W[W_IJ * P + i] - W[W_G * P + i] - W[W_TB * P + i]
        r0 += W[W_J0 * P + i] * u - W[W_BX * P + i]
        r1 += W[W_J1 * P + i] * u - W[W_BY * P + i]
        r2 += W[W_J2 * P + i] * u - W[W_BZ * P + i]
    c00 = a11 * a22 - a12 * a12
    c01 = a12 * a02 - a01 * a22
    c02 = a01 * a12 - a11 * a02
    det = a00 * c00 + a01 * c01 + a02 * c02
    if not abs(det) > 1e-14 * a00 * a11 * a22:
        return SINGULAR
    c11 = a00 * a22 - a02 * a02
    c12 = a01 * a02 - a00 * a12
    c22 = a00 * a11 - a01 * a01
    idet = 1.0 / det
    out[o] = (c00 * r0 + c01 * r1 + c02 * r2) * idet
    out[o + 1] = (c01 * r0 + c11 * r1 + c12 * r2) * idet
    out[o + 2] = (c02 * r0 + c12 * r1 + c22 * r2) * idet
    return OK


@njit(cache=True, error_model="numpy", inline="always")
def plant_dynamics_kernel(p, s, tau, qd, out, o, W):
    """The plant's plate acceleration xdd [m/s^2] (thin-rod forearms, friction, gravity; see above).

    The state s = (x, x') (at least 6 values: x = s[0:3], x' = s[3:6]); writes x'' into out[o:o + 3]
    and q' = J_m x' into qd (n,); W: the per-leg scratch (``leg_scratch(n)``), left holding the legs
    (``plant_legs_kernel``). The plant's RK4 calls this 15-16 times per 10 kHz period, so it is
    written for speed: indices instead of slices, no allocation, the legs vectorised, the sums in
    leg order. Returns OK, UNREACHABLE or SINGULAR.
    """
    st = plant_legs_kernel(p, s, W)
    if st != OK:
        return st
    for i in range(tau.shape[0]):
        W[W_TS * LEG_PITCH + i] = tau[i]
        qd[i] = W[W_W * LEG_PITCH + i]
    return plant_plate_kernel(p, True, W, out, o)


@njit(cache=True)
def plant_kinetic_energy_kernel(p, x, xd, q):
    """Kinetic energy [J] of the plant's model: plate, arms + rotors, thin-rod forearms. q: scratch (n,)."""
    n = int(p[P_N])
    if ik_kernel(p, x, q) != OK:
        return np.nan
    m = p[P_MF]
    v2 = xd[0] * xd[0] + xd[1] * xd[1] + xd[2] * xd[2]
    T = 0.5 * (p[P_MTOT] - 0.5 * n * m) * v2
    for i in range(n):
        rx, ry, rz, tx, ty, tz, ex, ey, ez, L, lf = _leg(p, x, q[i], i)
        bt = rx * tx + ry * ty + rz * tz
        w = (rx * xd[0] + ry * xd[1] + rz * xd[2]) / bt
        Ij = p[P_ITOT] - 0.5 * m * L * L
        vb_vc = (tx * xd[0] + ty * xd[1] + tz * xd[2]) * w
        T += 0.5 * Ij * w * w + m / 6.0 * (L * L * w * w + vb_vc + v2)
    return T


# ---------------------------------------------------------------------------
# Public API
# ---------------------------------------------------------------------------


def _fmt_x(x) -> str:
    return f"point x = ({x[0]:.4f}, {x[1]:.4f}, {x[2]:.4f}) m"


def _fmt_q(q) -> str:
    return "configuration q = (" + ", ".join(f"{v:.3f}" for v in np.degrees(q)) + ") deg"


@dataclass(frozen=True)
class DeltaFamily:
    """One robot of the Delta family: immutable parameters plus the functions of its model.

    Units: m, rad, s, kg, N.m. x = (x, y, z) plate centre (3,), q (n,) arm angles.
    """

    params: DeltaFamilyParams = field(default_factory=DeltaFamilyParams)
    name: str = "delta-family"

    def __post_init__(self):
        """ConfigError (naming the field) for a geometry without a workspace (``validation.check_workspace``):
        the Python API refuses what a scenario file would."""
        object.__setattr__(self, "_p", self.params.vector())
        _check_workspace(self)

    @property
    def n_joints(self) -> int:
        return self.params.n_legs

    @property
    def n_dof(self) -> int:
        return 3

    @property
    def p(self) -> np.ndarray:
        """Packed parameter vector for the compiled kernels (do not mutate)."""
        return self._p

    def with_params(self, **changes) -> "DeltaFamily":
        return DeltaFamily(self.params.replace(**changes), name=self.name)

    def _check(self, status: int, what: str) -> None:
        if status == UNREACHABLE:
            raise WorkspaceError(f"{self.name}: {what} is outside the workspace (the closure equations have no solution)")
        if status == SINGULAR:
            raise SingularityError(f"{self.name}: {what} is at a singularity (arm and forearm aligned, or J_m rank-deficient)")
        if status == INCONSISTENT:
            raise ConvergenceError(
                f"{self.name}: {what} is inconsistent: no plate position closes all {self.n_joints} legs "
                f"(least-squares residual above {FK_RESIDUAL_TOL:g} m)")
        if status == NOT_CONVERGED:
            raise ConvergenceError(f"{self.name}: forward kinematics did not converge for {what} in {FK_MAX_ITER} iterations")

    # -- kinematics ---------------------------------------------------------
    def inverse_kinematics(self, x) -> np.ndarray:
        """Arm angles q [rad] (n,) of the plate position x [m], in the working mode (closed form)."""
        x = _as_vec(x, 3, "x")
        q = np.empty(self.n_joints)
        self._check(ik_kernel(self._p, x, q), _fmt_x(x))
        return q

    def forward_kinematics(self, q, x0=None) -> np.ndarray:
        """Plate position x [m] of the arm angles q [rad].

        n = 3: closed form (three spheres, plate below). n >= 4: least squares (Gauss-Newton /
        Levenberg-Marquardt), from x0 if given, else from the closed form of legs 0-2; converges
        to ~1e-15 m on consistent data and raises ConvergenceError if the residual stays above
        FK_RESIDUAL_TOL (inconsistent joint data) or the iteration does not converge.
        """
        q = _as_vec(q, self.n_joints, "q")
        x = np.empty(3)
        if x0 is None:
            st = fk_kernel(self._p, q, np.zeros(3), False, x)
        else:
            st = fk_kernel(self._p, q, _as_vec(x0, 3, "x0"), True, x)
        self._check(st, _fmt_q(q))
        return x

    def _ik_jm(self, x):
        q = self.inverse_kinematics(x)
        Jm = np.empty((self.n_joints, 3))
        self._check(inverse_jacobian_kernel(self._p, x, q, Jm), _fmt_x(x))
        return q, Jm

    def inverse_jacobian(self, x) -> np.ndarray:
        """J_m(x) (n x 3) [rad/m], q' = J_m x' (the paper's generalized inverse Jacobian)."""
        x = _as_vec(x, 3, "x")
        return self._ik_jm(x)[1]

    def inverse_jacobian_derivative(self, x, xd) -> np.ndarray:
        """dJ_m/dt (n x 3) [rad/(m s)] at (x, x'), so that q'' = J_m x'' + J_m' x'."""
        x = _as_vec(x, 3, "x")
        xd = _as_vec(xd, 3, "xd")
        q, _ = self._ik_jm(x)
        Jmd = np.empty((self.n_joints, 3))
        self._check(inverse_jacobian_dot_kernel(self._p, x, q, xd, Jmd), _fmt_x(x))
        return Jmd

    def jacobian_pinv_transpose(self, x) -> np.ndarray:
        """H = (J_m^T)^+ (n x 3) of eq. (5): J_m^T H = I_3; H = J_m^-T for n = 3."""
        x = _as_vec(x, 3, "x")
        _, Jm = self._ik_jm(x)
        H = np.empty((self.n_joints, 3))
        self._check(pinv_transpose_kernel(Jm, H), _fmt_x(x))
        return H

    def joint_velocity(self, x, xd) -> np.ndarray:
        """q' = J_m x' [rad/s]."""
        return self.inverse_jacobian(x) @ _as_vec(xd, 3, "xd")

    def conditioning(self, x) -> float:
        """Inverse condition number of J_m(x), in (0, 1] (0 at a singularity)."""
        x = _as_vec(x, 3, "x")
        return float(conditioning_kernel(self._ik_jm(x)[1]))

    # -- dynamics -----------------------------------------------------------
    def mass_matrix(self, x) -> np.ndarray:
        """M_T + J_m^T I_T J_m (3 x 3) [kg], the Cartesian inertia of eq. (3)-(4)."""
        Jm = self.inverse_jacobian(x)
        pr = self.params
        return pr.moving_mass * np.eye(3) + pr.joint_inertia * Jm.T @ Jm

    def kinetic_energy(self, x, xd) -> float:
        """T = 1/2 x'^T M_T x' + 1/2 q'^T I_T q' [J]."""
        xd = _as_vec(xd, 3, "xd")
        return 0.5 * float(xd @ self.mass_matrix(x) @ xd)

    def _dyn(self, kernel, x, xd, v, vname, full, nout):
        x = _as_vec(x, 3, "x")
        xd = _as_vec(xd, 3, "xd")
        v = _as_vec(v, self.n_joints if vname == "tau" else 3, vname)
        out = np.empty(nout)
        self._check(kernel(self._p, x, xd, v, full, out), _fmt_x(x))
        return out

    def forward_dynamics(self, x, xd, tau) -> np.ndarray:
        """x'' [m/s^2], eq. (3) exactly: (M_T + J_m^T I_T J_m)^-1 J_m^T (Gamma - I_T J_m' x')."""
        return self._dyn(forward_dynamics_kernel, x, xd, tau, "tau", False, 3)

    def inverse_dynamics(self, x, xd, xdd) -> np.ndarray:
        """Gamma [N m], eq. (5): H M_T x'' + I_T (J_m' x' + J_m x'')."""
        return self._dyn(inverse_dynamics_kernel, x, xd, xdd, "xdd", False, self.n_joints)

    def forward_dynamics_lumped(self, x, xd, tau) -> np.ndarray:
        """x'' [m/s^2] of the lumped model: eq. (3) plus joint friction, arm gravity and plate gravity,
        the forearms lumped as H2 has them. Not the plant: the simulated robot integrates the thin-rod
        model, ``pkmlab.plant.delta_plant.plant_acceleration`` (the module docstring says how they differ)."""
        return self._dyn(forward_dynamics_kernel, x, xd, tau, "tau", True, 3)

    def inverse_dynamics_lumped(self, x, xd, xdd) -> np.ndarray:
        """Gamma [N m] that makes the lumped model follow (x, x', x''): eq. (5) + H M_tot g e_z + G_q +
        tau_f (H2's lumped forearms). Not the plant's torque: the simulated robot is the thin-rod model
        (``pkmlab.plant.delta_plant.plant_acceleration``)."""
        return self._dyn(inverse_dynamics_kernel, x, xd, xdd, "xdd", True, self.n_joints)

    def arm_gravity_torque(self, x) -> np.ndarray:
        """G_q [N m] (n,): the joint torques holding the arms (and elbow half-forearms) still."""
        q = self.inverse_kinematics(x)
        out = np.empty(self.n_joints)
        arm_gravity_kernel(self._p, q, out)
        return out

    def gravity_force(self, x) -> np.ndarray:
        """Cartesian gravity load F_g = M_tot g e_z + J_m^T G_q [N]: holding the plate still at x
        takes motor torques Gamma with J_m^T Gamma = F_g (e.g. Gamma = H F_g)."""
        x = _as_vec(x, 3, "x")
        Jm = self.inverse_jacobian(x)
        F = Jm.T @ self.arm_gravity_torque(x)
        F[2] += self.params.moving_mass * self.params.gravity
        return F

    def friction_torque(self, qd) -> np.ndarray:
        """tau_f = f_v q' + f_d tanh(q' / v_s) [N m] (plant only, H1 neglects it)."""
        qd = _as_vec(qd, self.n_joints, "qd")
        out = np.empty(self.n_joints)
        friction_kernel(self._p, qd, out)
        return out

    # -- sampled motions ----------------------------------------------------
    def joint_motion(self, X, Xd, Xdd, t=None, min_conditioning: float | None = None):
        """Joint motion (Q, Qd, Qdd) (N x n) [rad, rad/s, rad/s^2] of the plate motion X, Xd, Xdd (N x 3):
        q = IK(x), q' = J_m x', q'' = J_m x'' + J_m' x', every sample checked against the workspace
        (``joint_motion_kernel``, compiled: ~1.5 us per sample for R4).

        min_conditioning: the workspace threshold (default ``workspace.min_conditioning``). t (N,) [s],
        optional: only to name the time of a bad sample in the error. Raises WorkspaceError naming
        the first sample outside the workspace (its index or time, its point and why), or
        SingularityError (a WorkspaceError) if that sample is too close to a singularity.
        """
        X, Xd, Xdd = (np.ascontiguousarray(np.asarray(a, dtype=float)) for a in (X, Xd, Xdd))
        for name, a in (("X", X), ("Xd", Xd), ("Xdd", Xdd)):
            if a.ndim != 2 or a.shape[1] != 3 or a.shape[0] != X.shape[0]:
                raise ValueError(f"{name} must be N x 3 with the same N as X {X.shape}, got shape {a.shape}")
        if not (np.all(np.isfinite(Xd)) and np.all(np.isfinite(Xdd))):
            raise ValueError(f"{self.name}: non-finite plate velocity or acceleration in the motion")
        if t is not None:
            t = np.asarray(t, dtype=float).reshape(-1)
            if t.size != X.shape[0]:
                raise ValueError(f"t has {t.size} samples for {X.shape[0]} points")
        ws = self.workspace
        mc = ws.min_conditioning if min_conditioning is None else float(min_conditioning)
        N, n = X.shape[0], self.n_joints
        Q, Qd, Qdd = np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
        k = joint_motion_kernel(self._p, X, Xd, Xdd, mc, Q, Qd, Qdd)
        if k >= 0:
            c = float(ws.conditioning_map(X[k:k + 1])[0]) if np.all(np.isfinite(X[k])) else math.nan
            pt = ", ".join(f"{v:.4f}" for v in X[k])
            where = f"at t = {t[k]:.4f} s" if t is not None else f"at sample {k}"
            msg = (f"{self.name}: the trajectory leaves the workspace {where}, point ({pt}) m "
                   f"({_why_outside(c, mc)})")
            raise (SingularityError if 0.0 <= c < mc else WorkspaceError)(msg)
        return Q, Qd, Qdd

    # -- workspace ----------------------------------------------------------
    @property
    def workspace(self) -> "DeltaFamilyWorkspace":
        return DeltaFamilyWorkspace(self)


def _why_outside(c: float, min_conditioning: float) -> str:
    """Reason a point is outside, from its ``workspace_kernel`` code c."""
    if not np.isfinite(c):
        return "not a finite point"
    return {-1.0: "unreachable", -2.0: "beyond the joint limits",
            -3.0: "in the other assembly mode: the plate is not below the elbows"}.get(
        c, f"too close to a singularity: conditioning {c:.3f} < {min_conditioning}")


@dataclass(frozen=True)
class DeltaFamilyWorkspace:
    """Points the robot reaches in its working mode, within its joint limits, away from singularities.

    A point is inside when the IK has a solution, every arm angle is within ``joint_limits``, the
    FK gives the point back (it is in the assembly mode of ``params``) and the inverse condition number of J_m is at least ``min_conditioning``. 0.2 by default (chosen):
    J_m then amplifies a plate velocity at most 5x more in one direction than in another, so that
    no direction needs more than 5x the torque per unit of force of the best one.
    """

    robot: DeltaFamily
    min_conditioning: float = 0.2
    box: tuple[float, float, float, float, float, float] | None = None
    """(x_min, x_max, y_min, y_max, z_min, z_max) [m] that ``sample`` draws from (None: a box
    around the reachable volume computed from the geometry)."""

    def _box(self):
        if self.box is not None:
            return self.box
        pr = self.robot.params
        reach = max(abs(rb - rp) for rb, rp in zip(pr.leg_base_radii, pr.leg_plate_radii)) + pr.arm_length + pr.forearm_length
        return (-reach, reach, -reach, reach, -(pr.arm_length + pr.forearm_length), 0.0)

    def conditioning_map(self, X) -> np.ndarray:
        """Per row of X (k x 3): inverse condition number of J_m, or -1 (unreachable),
        -2 (beyond the joint limits), -3 (other assembly mode); see ``workspace_kernel``."""
        X = np.ascontiguousarray(np.asarray(X, dtype=float))
        if X.ndim != 2 or X.shape[1] != 3:
            raise ValueError(f"X must be k x 3, got shape {X.shape}")
        out = np.empty(X.shape[0])
        workspace_kernel(self.robot.p, X, out)
        return out

    def contains(self, x) -> bool:
        x = _as_vec(x, 3, "x")
        return bool(self.conditioning_map(x[None, :])[0] >= self.min_conditioning)

    def check(self, x) -> np.ndarray:
        """Return q = IK(x), or raise WorkspaceError naming x if it is not inside."""
        x = _as_vec(x, 3, "x")
        c = self.conditioning_map(x[None, :])[0]
        if c >= self.min_conditioning:
            return self.robot.inverse_kinematics(x)
        why = _why_outside(c, self.min_conditioning)
        raise WorkspaceError(f"{self.robot.name}: {_fmt_x(x)} is outside the workspace ({why})")

    def sample(self, n: int, rng: np.random.Generator) -> np.ndarray:
        """n points (n x 3) drawn uniformly from the workspace by rejection in ``box``."""
        lo = np.array(self._box()[0::2])
        hi = np.array(self._box()[1::2])
        out = np.empty((n, 3))
        k = 0
        for _ in range(1000):
            if k == n:
                break
            X = rng.uniform(lo, hi, size=(max(64, 4 * n), 3))
            good = X[self.conditioning_map(X) >= self.min_conditioning]
            take = min(n - k, len(good))
            out[k:k + take] = good[:take]
            k += take
        if k < n:
            raise WorkspaceError(f"{self.robot.name}: could not sample the workspace (is it empty with these parameters?)")
        return out


def R4(params: DeltaFamilyParams | None = None) -> DeltaFamily:
    """The R4 robot (4 legs, redundantly actuated), nominal parameters unless given."""
    return DeltaFamily(r4_params() if params is None else params, name="r4")


def Delta(params: DeltaFamilyParams | None = None) -> DeltaFamily:
    """A nominal industrial-size Delta (3 legs), nominal parameters unless given."""
    return DeltaFamily(delta_params() if params is None else params, name="delta")


def cylinder_grid(radius: float, z_min: float, z_max: float, n: int, centre=(0.0, 0.0)) -> np.ndarray:
    """Points (k x 3) of a vertical cylinder: its axis, n - 1 rings up to the rim, 4n angles, n heights
    (so the rim circles at every height and the top and bottom disks are included)."""
    if n < 2:
        raise ValueError("n must be >= 2")
    pts = []
    for z in np.linspace(z_min, z_max, n):
        pts.append((centre[0], centre[1], z))
        for rho in np.linspace(radius / (n - 1), radius, n - 1):
            for th in np.linspace(0.0, 2.0 * math.pi, 4 * n, endpoint=False):
                pts.append((centre[0] + rho * math.cos(th), centre[1] + rho * math.sin(th), z))
    return np.array(pts)


def worst_conditioning_over_cylinder(robot: DeltaFamily, radius: float, z_min: float, z_max: float, n: int = 20,
                                     return_point: bool = False):
    """Smallest inverse condition number of J_m over the grid ``cylinder_grid(radius, z_min, z_max, n)``.

    A point outside the reachable set or the joint limits counts as 0. With return_point, returns
    (value, x_worst)."""
    X = cylinder_grid(radius, z_min, z_max, n)
    c = np.maximum(robot.workspace.conditioning_map(X), 0.0)
    k = int(np.argmin(c))
    return (float(c[k]), X[k]) if return_point else float(c[k])


__all__ = [
    "DeltaFamilyParams", "r4_params", "delta_params", "R4Params", "DeltaParams", "DeltaFamily", "DeltaFamilyWorkspace", "R4", "Delta",
    "cylinder_grid", "worst_conditioning_over_cylinder",
    "ik_kernel", "fk_kernel", "fk_solve", "plant_dynamics_kernel", "plant_legs_kernel",
    "plant_plate_kernel", "leg_scratch", "joint_friction", "N_W", "LEG_PITCH", "inverse_jacobian_kernel", "inverse_jacobian_dot_kernel", "pinv_transpose_kernel",
    "conditioning_kernel", "workspace_kernel", "joint_motion_kernel", "forward_dynamics_kernel",
    "inverse_dynamics_kernel", "state_derivative_kernel", "arm_gravity_kernel", "friction_kernel",
    "OK", "UNREACHABLE", "SINGULAR", "NOT_CONVERGED", "INCONSISTENT",
    "R4_CYLINDER", "DELTA_PICK_PLACE_Z", "FK_STEP_TOL", "FK_RESIDUAL_TOL", "FK_MAX_ITER", "G_EARTH",
]
