"""Design summary of a robot of either family: workspace, conditioning, torque needs over a region.

``design_summary(robot, region)`` answers the questions a designer asks of a geometry before
anything is simulated: is the region inside the workspace (and if not, where and why not), how
well conditioned is the Jacobian over it, how much motor torque does a given Cartesian
acceleration need in the worst place and the worst direction, how far do the joints swing, and how
heavy does the robot feel at the plate (the Cartesian mass matrix). ``conditioning_map_figure``
draws the inverse condition number around the region. Both back the ``pkmlab robot`` command.

Regions (``Region``): a vertical ``Cylinder`` for the Delta family (R4, Delta, any
``DeltaFamilyParams``), a ``Rectangle`` of the plane xOz for PAR2. ``default_region(robot)``:

* R4: the paper's workspace cylinder, r = 300 mm, h = 100 mm, centred on z = -0.54 m
  (``R4_CYLINDER``; paper section III-B and the height of Figs 12 and 18-19).
* Delta: the Adept cycle of ``delta_adept_cycle`` (305 mm across, 25 mm high, bottom at
  ``DELTA_PICK_PLACE_Z`` = -0.80 m) run in any horizontal direction, with a 25 mm margin all round:
  r = 152.5 + 25 = 177.5 mm, z from -0.825 to -0.750 m.
* PAR2: the 20 G pick-and-place path of ``par2_pick_and_place`` (x within +-197.7 mm, z from
  -700 to -660.5 mm: stroke 395 mm, arch 39.5 mm, centred at (0, -0.70) m) with a margin of at
  least 20 mm: x in [-220, 220] mm, z in [-720, -640] mm.
* Any other geometry (the nominal ones are recognised by their geometry, whatever their masses or
  gravity): the largest region of the default's proportions centred on the robot's axis (x = y = 0
  for the Delta family, x = 0 for PAR2, whose pivots are symmetric about it) over which the inverse
  condition number stays at least ``max(min_conditioning, c_best / 2)``, c_best the best the robot
  reaches anywhere, and every joint stays 10 % of its range away from its limits. Delta family: a
  cylinder of height = radius / 3 (the paper's 300 x 100 mm); PAR2: a rectangle of height =
  width x 2/11 (the default's 440 x 80 mm). Found on a lattice over the geometric reach, rounded
  down to whole mm and checked on the summary's default grid (shrunk until every grid point passes).
  Half the best conditioning keeps the region where the robot is good, not only where it can go.
  Check of the rule (``derived_region``): on the nominal R4 it gives r = 323 mm, h = 108 mm centred
  on z = -0.533 m (worst conditioning 0.66), next to the paper's r = 300, h = 100 mm at -0.54 m; on
  the nominal PAR2, x within +-330 mm, z from -708 to -588 mm, around the path's region.

Torques. With the plate at rest (x' = 0: no Coriolis or centrifugal term, and no friction, whose
smooth dry term is 0 at rest), the torque of the robot's full inverse dynamics (Delta family:
``inverse_dynamics_lumped``, eq. (5) + gravity + friction; PAR2: ``inverse_dynamics``, eq. (1)-(2)
with gravity and friction) is affine in the plate acceleration: tau(x, 0, a u) = a T(x) u + g(x).
The worst direction u for joint i is then exact, not sampled: max over |u| = 1 of |tau_i| is
a |T_i(x)| + |g_i(x)| (u along sign(g_i) T_i). T and g are obtained from the model's own kernels
(so the summary follows the model if it changes) and the test file checks the closed form against
``inverse_dynamics_lumped`` on a Fibonacci sphere of directions. For R4 (redundant), the torque is
the model's minimum-norm distribution through H = (J_m^T)^+, the one the paper's controllers use.
Velocity zero is exact where a motion's acceleration peaks at rest, as at the ends of an
oscillation: the paper's 100 G test (z = -0.55 m +- 50 mm) peaks at z = -0.60 m, where this gives
90.4 N.m (the README's ~90 N.m; 88.5 N.m at the cylinder's centre). Elsewhere the velocity terms
(J_m' x', friction) come on top and are not in this summary.

Grid: Delta family ``cylinder_grid(radius, z_min, z_max, n)`` (n = 20: 30 420 points, the grid of
``worst_conditioning_over_cylinder``); PAR2 a rectangular grid of n points along the longer side
(n = 61). Points outside the workspace count as conditioning 0 in the worst conditioning (as in
``worst_conditioning_over_cylinder``) and are left out of the torque, joint and mass figures.

Computations use numpy and the models' compiled kernels; matplotlib is imported only inside
``conditioning_map_figure``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import ConfigError, WorkspaceError
from . import delta_family as _df
from . import par2 as _p2
from .delta_family import DELTA_PICK_PLACE_Z, G_EARTH, R4_CYLINDER, DeltaFamily, delta_params, r4_params
from .par2 import Par2, Par2Params

# ---------------------------------------------------------------------------
# Regions
# ---------------------------------------------------------------------------


def _finite(value, what: str) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"region: {what} must be a number, got {value!r}") from None
    if not math.isfinite(v):
        raise ConfigError(f"region: {what} must be finite, got {v}")
    return v


def _pair(value, what: str) -> tuple[float, float]:
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ConfigError(f"region: {what} must be a (low, high) pair, got {value!r}") from None
    lo, hi = _finite(lo, f"{what}[0]"), _finite(hi, f"{what}[1]")
    if not lo <= hi:
        raise ConfigError(f"region: {what} must be (low, high) with low <= high, got ({lo}, {hi})")
    return lo, hi


class Region:
    """A named region of a robot's workspace: ``Cylinder`` (Delta family) or ``Rectangle`` (PAR2).

    ``grid(n)`` gives the points the summary evaluates, ``centre`` the point distances are measured
    from, ``to_dict()`` a JSON-friendly description (lengths in m)."""

    name: str

    def grid(self, n: int) -> np.ndarray:  # pragma: no cover - abstract
        raise NotImplementedError

    def to_dict(self) -> dict:  # pragma: no cover - abstract
        raise NotImplementedError


@dataclass(frozen=True)
class Cylinder(Region):
    """Vertical cylinder (axis along z) for the Delta family. Lengths in m.

    ``centre`` is the centre of the cylinder's *mid-plane* (x, y, z): it spans
    z_min = z - height / 2 to z_max = z + height / 2. height = 0 is a horizontal disk."""

    centre: tuple[float, float, float]
    radius: float
    height: float
    name: str = "cylinder"
    note: str = ""
    """Where the region comes from (one sentence; empty for a region given by the user)."""

    def __post_init__(self):
        try:
            c = tuple(self.centre)
        except TypeError:
            raise ConfigError(f"region: centre must be (x, y, z) [m], got {self.centre!r}") from None
        if len(c) != 3:
            raise ConfigError(f"region: centre must be (x, y, z) [m], got {self.centre!r}")
        object.__setattr__(self, "centre", tuple(_finite(v, f"centre[{i}]") for i, v in enumerate(c)))
        r = _finite(self.radius, "radius")
        h = _finite(self.height, "height")
        if not r > 0.0:
            raise ConfigError(f"region: radius must be > 0 m, got {r}")
        if h < 0.0:
            raise ConfigError(f"region: height must be >= 0 m, got {h}")
        object.__setattr__(self, "radius", r)
        object.__setattr__(self, "height", h)
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "note", str(self.note))

    @classmethod
    def from_z_range(cls, radius: float, z_min: float, z_max: float, centre_xy=(0.0, 0.0),
                     name: str = "cylinder", note: str = "") -> "Cylinder":
        """The cylinder of ``radius`` between the heights z_min and z_max [m] (e.g. ``R4_CYLINDER``)."""
        z_min, z_max = _pair((z_min, z_max), "z range")
        try:
            cx, cy = centre_xy
        except (TypeError, ValueError):
            raise ConfigError(f"region: centre_xy must be (x, y) [m], got {centre_xy!r}") from None
        return cls((cx, cy, 0.5 * (z_min + z_max)), radius, z_max - z_min, name, note)

    @property
    def z_min(self) -> float:
        return self.centre[2] - 0.5 * self.height

    @property
    def z_max(self) -> float:
        return self.centre[2] + 0.5 * self.height

    def grid(self, n: int) -> np.ndarray:
        """The points of ``cylinder_grid(radius, z_min, z_max, n, centre)`` (k x 3), in its order,
        vectorised: per height the axis point, then n - 1 rings of 4n angles; n heights (one for a disk)."""
        if n < 2:
            raise ValueError("n must be >= 2")
        zs = np.linspace(self.z_min, self.z_max, n) if self.height > 0.0 else np.array([self.centre[2]])
        rho = np.linspace(self.radius / (n - 1), self.radius, n - 1)
        th = np.linspace(0.0, 2.0 * math.pi, 4 * n, endpoint=False)
        ring_x = (self.centre[0] + rho[:, None] * np.cos(th)).ravel()  # same order as cylinder_grid
        ring_y = (self.centre[1] + rho[:, None] * np.sin(th)).ravel()
        layer = np.column_stack([np.r_[self.centre[0], ring_x], np.r_[self.centre[1], ring_y]])
        X = np.empty((len(zs), len(layer), 3))
        X[:, :, :2] = layer
        X[:, :, 2] = zs[:, None]
        return X.reshape(-1, 3)

    def to_dict(self) -> dict:
        return {"kind": "cylinder", "name": self.name, "note": self.note, "centre_m": list(self.centre),
                "radius_m": self.radius, "height_m": self.height, "z_min_m": self.z_min, "z_max_m": self.z_max}


@dataclass(frozen=True)
class Rectangle(Region):
    """Rectangle of the plane xOz for PAR2: x in x_range, z in z_range [m] (bounds included)."""

    x_range: tuple[float, float]
    z_range: tuple[float, float]
    name: str = "rectangle"
    note: str = ""
    """Where the region comes from (one sentence; empty for a region given by the user)."""

    def __post_init__(self):
        object.__setattr__(self, "x_range", _pair(self.x_range, "x_range"))
        object.__setattr__(self, "z_range", _pair(self.z_range, "z_range"))
        object.__setattr__(self, "name", str(self.name))
        object.__setattr__(self, "note", str(self.note))

    @property
    def centre(self) -> tuple[float, float]:
        return 0.5 * (self.x_range[0] + self.x_range[1]), 0.5 * (self.z_range[0] + self.z_range[1])

    def grid(self, n: int) -> np.ndarray:
        """Rectangular grid (k x 2, rows (x, z)): n points along the longer side, as many along the
        shorter as keep the spacing (at least 3 unless the side is 0), both edges included."""
        wx = self.x_range[1] - self.x_range[0]
        wz = self.z_range[1] - self.z_range[0]
        longest = max(wx, wz)

        def count(w):
            if w == 0.0:
                return 1
            if longest == 0.0:
                return 1
            return max(3, int(math.ceil((n - 1) * w / longest - 1e-9)) + 1)

        xs = np.linspace(*self.x_range, count(wx))
        zs = np.linspace(*self.z_range, count(wz))
        Xg, Zg = np.meshgrid(xs, zs, indexing="ij")
        return np.column_stack([Xg.ravel(), Zg.ravel()])

    def to_dict(self) -> dict:
        return {"kind": "rectangle", "name": self.name, "note": self.note, "x_range_m": list(self.x_range),
                "z_range_m": list(self.z_range), "centre_m": list(self.centre)}


R4_REGION = Cylinder.from_z_range(
    *R4_CYLINDER, name="R4 paper workspace cylinder",
    note="the paper's R4 workspace: r = 300 mm, h = 100 mm, centred on z = -0.54 m (R4_CYLINDER)")
"""The paper's R4 workspace: r = 300 mm, h = 100 mm, z from -0.59 to -0.49 m (``R4_CYLINDER``)."""
DELTA_CYCLE_SPAN = 0.305
"""[m] Width of the Adept cycle (``delta_adept_cycle``'s default span)."""
DELTA_CYCLE_HEIGHT = 0.025
"""[m] Height of the Adept cycle (``delta_adept_cycle``'s default height)."""
DELTA_REGION_MARGIN = 0.025
"""[m] Margin around the Adept cycle in the Delta's default region (chosen: the cycle's own height)."""
DELTA_REGION = Cylinder.from_z_range(
    0.5 * DELTA_CYCLE_SPAN + DELTA_REGION_MARGIN,
    DELTA_PICK_PLACE_Z - DELTA_REGION_MARGIN,
    DELTA_PICK_PLACE_Z + DELTA_CYCLE_HEIGHT + DELTA_REGION_MARGIN,
    name="Delta Adept cycle + 25 mm",
    note="the 305 x 25 mm Adept cycle at z = -0.80 m (delta_adept_cycle) in any horizontal direction, "
         "with 25 mm of margin")
"""r = 177.5 mm, z from -0.825 to -0.750 m: the 305 x 25 mm Adept cycle at z = -0.80 m, any
horizontal direction, with 25 mm of margin."""
PAR2_PATH_X = (-0.1977, 0.1977)
PAR2_PATH_Z = (-0.7000, -0.6605)
"""[m] Extent of the 20 G ``par2_pick_and_place`` path (measured on 4001 samples of one cycle;
``tests/test_design.py`` checks it)."""
PAR2_REGION_MARGIN = 0.02
"""[m] Least margin around the PAR2 path in its default region (chosen; the bounds are then rounded
outwards to 10 mm)."""
PAR2_REGION = Rectangle(
    (-0.22, 0.22), (-0.72, -0.64), name="PAR2 20 G pick-and-place path + 20 mm",
    note="the 20 G pick-and-place path (par2_pick_and_place: x within +-198 mm, z -700 to -660 mm) with "
         ">= 20 mm of margin")

CUSTOM_ASPECT_DELTA = 1.0 / 3.0
"""height / radius of the default cylinder of a custom Delta-family geometry (the paper's 100 / 300 mm)."""
CUSTOM_ASPECT_PAR2 = 0.08 / 0.44
"""height / width of the default rectangle of a custom PAR2 geometry (``PAR2_REGION``'s 80 / 440 mm)."""
CUSTOM_CONDITIONING_RATIO = 0.5
"""A custom geometry's default region keeps the inverse condition number >= this x the best the
robot reaches (and >= the workspace's ``min_conditioning``)."""
CUSTOM_JOINT_MARGIN = 0.10
"""... and keeps every joint this fraction of its range away from each joint limit (chosen: 16 deg of
R4's 160 deg range; the paper's R4 cylinder keeps >= 22 deg)."""

DEFAULT_N = {"delta_family": 20, "par2": 61}
"""Default grid resolution ``n`` of each family (see ``Region.grid``)."""

_DELTA_GEOMETRY = ("leg_angles", "base_radius", "plate_radius", "arm_length", "forearm_length", "leg_heights",
                   "joint_limits", "working_mode", "assembly_mode")
_PAR2_GEOMETRY = ("base_half_width", "plate_half_width", "arm_length", "rod_length", "working_mode",
                  "assembly_mode", "joint_limits")


def _family(robot) -> str:
    if isinstance(robot, DeltaFamily):
        return "delta_family"
    if isinstance(robot, Par2):
        return "par2"
    raise ConfigError(f"design: expected a DeltaFamily or Par2 robot, got {type(robot).__name__}")


def nominal_geometry(robot) -> str | None:
    """"r4", "delta" or "par2" if the robot has that nominal geometry (masses, gravity, friction and
    payload may differ), else None."""
    fam = _family(robot)
    if fam == "par2":
        ref = Par2Params()
        same = all(getattr(robot.params, f) == getattr(ref, f) for f in _PAR2_GEOMETRY)
        return "par2" if same else None
    for name, ref in (("r4", r4_params()), ("delta", delta_params())):
        if all(getattr(robot.params, f) == getattr(ref, f) for f in _DELTA_GEOMETRY):
            return name
    return None


def _check_region(robot, region) -> str:
    fam = _family(robot)
    want = Cylinder if fam == "delta_family" else Rectangle
    if not isinstance(region, want):
        raise ConfigError(f"design: a {robot.name} region must be a {want.__name__}, got {type(region).__name__}")
    return fam


def _check_n(n, fam: str) -> int:
    if n is None:
        return DEFAULT_N[fam]
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 2:
        raise ConfigError(f"design: n must be an integer >= 2, got {n!r}")
    return int(n)


# ---------------------------------------------------------------------------
# Workspace codes: conditioning (>= 0) or why a point is outside (< 0), both families
# ---------------------------------------------------------------------------

UNREACHABLE_CODE, JOINT_LIMIT_CODE, ASSEMBLY_CODE = -1.0, -2.0, -3.0
REASONS = ("unreachable", "joint_limits", "other_assembly_mode", "near_singular")
_REASON_TEXT = {"unreachable": "unreachable: the closure equations have no solution",
                "joint_limits": "beyond the joint limits",
                "other_assembly_mode": "in the other assembly mode",
                "near_singular": "too close to a singularity"}


def _min_conditioning(robot) -> float:
    return float(robot.workspace.min_conditioning)


def _par2_codes(robot: Par2, X: np.ndarray) -> np.ndarray:
    """Per row (x, z) of X: the inverse condition number of J, or -1 (unreachable), -2 (joint limits),
    -3 (other assembly mode); 0 at a singularity. Same test as ``Par2Workspace.contains``."""
    p = robot.p
    mode = np.asarray(robot.params.working_mode, dtype=float)
    asm = float(robot.params.assembly_mode)
    lo, hi = robot.params.joint_limits
    q, xf, J = np.empty(2), np.empty(2), np.empty((2, 2))
    out = np.empty(len(X))
    Js = np.zeros((len(X), 2, 2))
    todo = np.zeros(len(X), dtype=bool)
    for k in range(len(X)):
        x = X[k]
        if _p2._ik(p, x, mode, q) != _p2.OK:
            out[k] = UNREACHABLE_CODE
            continue
        if q[0] < lo or q[0] > hi or q[1] < lo or q[1] > hi:
            out[k] = JOINT_LIMIT_CODE
            continue
        # np.allclose(FK(q), x, atol=1e-9), as Par2Workspace.contains
        if _p2._fk(p, q, asm, xf) != _p2.OK or np.any(np.abs(xf - x) > 1e-9 + 1e-5 * np.abs(x)):
            out[k] = ASSEMBLY_CODE
            continue
        if _p2._jacobian(p, q, x, J) != _p2.OK:
            out[k] = 0.0
            continue
        Js[k] = J
        todo[k] = True
    if np.any(todo):
        s = np.linalg.svd(Js[todo], compute_uv=False)
        out[todo] = s[:, -1] / s[:, 0]
    return out


def workspace_codes(robot, X) -> np.ndarray:
    """Per point of X (k x 3 for the Delta family, k x 2 (x, z) for PAR2): the inverse condition number
    of the Jacobian in [0, 1] where the robot reaches the point, else -1 (unreachable), -2 (beyond the
    joint limits), -3 (other assembly mode). A point is inside the workspace when its code is >=
    ``robot.workspace.min_conditioning``."""
    fam = _family(robot)
    X = np.ascontiguousarray(np.asarray(X, dtype=float))
    d = 3 if fam == "delta_family" else 2
    if X.ndim != 2 or X.shape[1] != d:
        raise ValueError(f"X must be k x {d}, got shape {X.shape}")
    if fam == "delta_family":
        return robot.workspace.conditioning_map(X)
    return _par2_codes(robot, X)


def _reasons(codes: np.ndarray, mc: float) -> np.ndarray:
    """Per code: "inside" or the reason the point is outside (one of REASONS)."""
    return np.select([codes == UNREACHABLE_CODE, codes == JOINT_LIMIT_CODE, codes == ASSEMBLY_CODE, codes < mc],
                     list(REASONS), default="inside")


# ---------------------------------------------------------------------------
# Default regions
# ---------------------------------------------------------------------------


def default_region(robot) -> Region:
    """The region ``design_summary`` uses when none is given (rules in the module docstring):
    R4 the paper's cylinder, Delta the Adept cycle + 25 mm, PAR2 the 20 G path + 20 mm, any other
    geometry the largest well-conditioned region of the same proportions on the robot's axis.
    Raises WorkspaceError if a custom geometry has no such region."""
    nominal = nominal_geometry(robot)
    if nominal == "r4":
        return R4_REGION
    if nominal == "delta":
        return DELTA_REGION
    if nominal == "par2":
        return PAR2_REGION
    return derived_region(robot)


def derived_region(robot) -> Region:
    """The region derived from the geometry alone (what ``default_region`` gives a custom geometry):
    the largest region of the default's proportions on the robot's axis where the inverse condition
    number is >= max(min_conditioning, c_best / 2) and every joint stays 10 % of its range away from
    its limits. Raises WorkspaceError if there is none."""
    _family(robot)
    lo, hi = robot.params.joint_limits
    m = CUSTOM_JOINT_MARGIN * (hi - lo)
    try:
        probe = robot.with_params(joint_limits=(lo + m, hi - m))  # the same robot with narrower stops
    except ConfigError:  # a geometry valid only with its full joint range: search without the margin
        probe = robot
    if _family(robot) == "delta_family":
        return _custom_cylinder(robot, probe)
    return _custom_rectangle(robot, probe)


def _shrink_to_fit(robot, probe, make, size: float, thr: float, n: int) -> Region:
    """make(size) for the largest size (from ``size`` down, 3 % a step, rounded down to mm) whose grid
    has every point at conditioning >= thr."""
    for _ in range(60):
        s = math.floor(size * 1000.0) / 1000.0
        if s <= 0.0:
            break
        region = make(s)
        if np.all(workspace_codes(probe, region.grid(n)) >= thr):
            return region
        size *= 0.97
    raise WorkspaceError(f"{robot.name}: no well-conditioned region found on the robot's axis "
                         f"(inverse conditioning >= {thr:.3f}); pass a region")


def _custom_cylinder(robot: DeltaFamily, probe: DeltaFamily, n_rho: int = 61, n_theta: int = 48,
                     n_z: int = 121) -> Cylinder:
    pr = robot.params
    heights = pr.leg_heights if pr.leg_heights is not None else (0.0,)
    reach = abs(pr.base_radius - pr.plate_radius) + pr.arm_length + pr.forearm_length
    z = np.linspace(min(heights) - (pr.arm_length + pr.forearm_length), max(heights), n_z)
    rho = np.linspace(0.0, reach, n_rho)
    th = np.linspace(0.0, 2.0 * math.pi, n_theta, endpoint=False)
    Zg, Rg, Tg = np.meshgrid(z, rho, th, indexing="ij")
    X = np.column_stack([(Rg * np.cos(Tg)).ravel(), (Rg * np.sin(Tg)).ravel(), Zg.ravel()])
    c = workspace_codes(probe, X).reshape(n_z, n_rho, n_theta)
    mc = _min_conditioning(robot)
    best = float(c.max())
    if best < mc:
        raise WorkspaceError(f"{robot.name}: no point of the lattice over the robot's reach is inside the "
                             f"workspace (best inverse conditioning {best:.3f} < {mc}); check the geometry")
    thr = max(mc, CUSTOM_CONDITIONING_RATIO * best)
    M = np.minimum.accumulate(c.min(axis=2), axis=1)  # M[i, j]: worst over rho <= rho_j at height z_i
    best_r, best_z, best_c = 0.0, None, -1.0
    for i in range(n_z):
        for j in range(1, n_rho):
            rows = np.abs(z - z[i]) <= 0.5 * CUSTOM_ASPECT_DELTA * rho[j] + 1e-12
            w = float(M[rows, j].min())
            if w < thr:
                break
            if rho[j] > best_r or (rho[j] == best_r and w > best_c):
                best_r, best_z, best_c = float(rho[j]), float(z[i]), w
    if best_z is None:
        raise WorkspaceError(f"{robot.name}: no well-conditioned cylinder on the robot's axis "
                             f"(inverse conditioning >= {thr:.3f}); pass a region")
    zc = round(best_z, 3)
    name = "largest well-conditioned cylinder on the axis"
    note = (f"derived from the geometry: the largest cylinder of height r/3 on the axis with inverse "
            f"conditioning >= {thr:.3f} (half the best, {best:.3f}) and the joints >= "
            f"{100 * CUSTOM_JOINT_MARGIN:.0f} % of their range from the limits")
    return _shrink_to_fit(robot, probe,
                          lambda r: Cylinder((0.0, 0.0, zc), r, round(CUSTOM_ASPECT_DELTA * r, 3), name, note),
                          best_r, thr, DEFAULT_N["delta_family"])


def _custom_rectangle(robot: Par2, probe: Par2, n_x: int = 121, n_z: int = 121) -> Rectangle:
    pr = robot.params
    reach = abs(pr.base_half_width - pr.plate_half_width) + pr.arm_length + pr.rod_length
    xs = np.linspace(-reach, reach, n_x)  # odd count: a column at x = 0
    zs = np.linspace(-(pr.arm_length + pr.rod_length), pr.arm_length, n_z)
    Xg, Zg = np.meshgrid(xs, zs, indexing="ij")
    c = workspace_codes(probe, np.column_stack([Xg.ravel(), Zg.ravel()])).reshape(n_x, n_z).T  # c[z, x]
    mc = _min_conditioning(robot)
    best = float(c.max())
    if best < mc:
        raise WorkspaceError(f"{robot.name}: no point of the lattice over the robot's reach is inside the "
                             f"workspace (best inverse conditioning {best:.3f} < {mc}); check the geometry")
    thr = max(mc, CUSTOM_CONDITIONING_RATIO * best)
    mid = n_x // 2
    M = np.empty((n_z, mid + 1))  # M[i, j]: worst over |x| <= xs[mid + j] at height zs[i]
    M[:, 0] = c[:, mid]
    for j in range(1, mid + 1):
        M[:, j] = np.minimum(M[:, j - 1], np.minimum(c[:, mid - j], c[:, mid + j]))
    best_w, best_z, best_c = 0.0, None, -1.0
    for i in range(n_z):
        for j in range(1, mid + 1):
            w = float(xs[mid + j])
            rows = np.abs(zs - zs[i]) <= CUSTOM_ASPECT_PAR2 * w + 1e-12
            v = float(M[rows, j].min())
            if v < thr:
                break
            if w > best_w or (w == best_w and v > best_c):
                best_w, best_z, best_c = w, float(zs[i]), v
    if best_z is None:
        raise WorkspaceError(f"{robot.name}: no well-conditioned rectangle on the axis x = 0 "
                             f"(inverse conditioning >= {thr:.3f}); pass a region")
    zc = round(best_z, 3)
    name = "largest well-conditioned rectangle on x = 0"
    note = (f"derived from the geometry: the largest rectangle of height 2/11 of its width centred on x = 0 "
            f"with inverse conditioning >= {thr:.3f} (half the best, {best:.3f}) and the joints >= "
            f"{100 * CUSTOM_JOINT_MARGIN:.0f} % of their range from the limits")

    def make(w):
        h = CUSTOM_ASPECT_PAR2 * w
        return Rectangle((-w, w), (round(zc - h, 3), round(zc + h, 3)), name, note)

    return _shrink_to_fit(robot, probe, make, best_w, thr, DEFAULT_N["par2"])


# ---------------------------------------------------------------------------
# Torque, joint and mass terms at rest
# ---------------------------------------------------------------------------


def _delta_terms(robot: DeltaFamily, X: np.ndarray):
    """At rest at each row of X (inside the workspace): q (N x n), J_m (N x n x 3), T (N x n x 3) and
    g (N x n) with inverse_dynamics_lumped(x, 0, a) = T a + g."""
    p = robot.p
    N, n = len(X), robot.n_joints
    Q, Qd, Qdd = np.empty((N, n)), np.empty((N, n)), np.empty((N, n))
    Jm = np.empty((N, n, 3))
    zero = np.zeros((N, 3))
    for j in range(3):
        A = np.zeros((N, 3))
        A[:, j] = 1.0
        k = _df.joint_motion_kernel(p, X, zero, A, 0.0, Q, Qd, Qdd)  # q'' = J_m e_j at rest
        if k >= 0:
            raise WorkspaceError(f"{robot.name}: point {X[k]} left the workspace while evaluating it")
        Jm[:, :, j] = Qdd
    Tt = np.empty((N, 3, n))  # Tt[k, j] = T[k, :, j], contiguous so that the kernel writes into it
    g = np.empty((N, n))
    z3 = np.zeros(3)
    E = np.eye(3)
    e0, e1, e2 = E[0], E[1], E[2]
    kernel = _df.inverse_dynamics_kernel
    st = 0
    for k in range(N):
        x, Tk = X[k], Tt[k]
        st |= kernel(p, x, z3, z3, True, g[k])
        st |= kernel(p, x, z3, e0, False, Tk[0])  # eq. (5) at rest: the linear part of the full model
        st |= kernel(p, x, z3, e1, False, Tk[1])
        st |= kernel(p, x, z3, e2, False, Tk[2])
    if st != _df.OK:
        raise WorkspaceError(f"{robot.name}: the inverse dynamics failed at a point of the region")
    T = np.swapaxes(Tt, 1, 2)
    return Q, Jm, T, g


def _par2_terms(robot: Par2, X: np.ndarray):
    """At rest at each row (x, z) of X: q (N x 2), J^-1 (N x 2 x 2), T (N x 2 x 2), g (N x 2) with
    inverse_dynamics(q, 0, J^-1 a) = T a + g (x'' = J q'' at rest)."""
    N = len(X)
    Q, Jinv, T, g = np.empty((N, 2)), np.empty((N, 2, 2)), np.empty((N, 2, 2)), np.empty((N, 2))
    zero = np.zeros(2)
    for k in range(N):
        q = robot.inverse_kinematics(X[k])
        Ji = np.linalg.inv(robot.jacobian(q))
        g0 = robot.inverse_dynamics(q, zero, zero)
        for j in range(2):
            T[k, :, j] = robot.inverse_dynamics(q, zero, Ji[:, j]) - g0
        Q[k], Jinv[k], g[k] = q, Ji, g0
    return Q, Jinv, T, g


def _pt(x) -> list[float]:
    return [float(v) for v in x]


# ---------------------------------------------------------------------------
# The summary
# ---------------------------------------------------------------------------


def design_summary(robot, region: Region | None = None, peak_acceleration_g: float = 20.0, n: int | None = None,
                   torque_limit: float | None = None) -> dict:
    """Design summary of ``robot`` (DeltaFamily or Par2) over ``region`` (default ``default_region``).

    peak_acceleration_g [G, 1 G = 9.81 m/s^2]: the Cartesian acceleration, in every direction, the
    torque figures are for. The plate is at rest (x' = 0: no Coriolis/centrifugal term, no friction)
    and gravity is included (the models' full inverse dynamics). n: grid resolution (Delta family:
    ``cylinder_grid``'s n, default 20; PAR2: points along the longer side, default 61).
    torque_limit [N.m], optional: the motors' peak torque, to report the margin against.

    Returns a JSON-friendly dict (lengths in m, points (x, y, z) or for PAR2 (x, z), angles in deg):

    - ``robot``, ``family`` ("delta_family" | "par2"), ``geometry`` ("r4" | "delta" | "par2" | None:
      the nominal geometry it has), ``n_legs``, ``n_joints``, ``n_dof``
    - ``region``: ``Region.to_dict()`` (``kind``, ``name``, ``note``: where it comes from, ``centre_m``,
      and ``radius_m``, ``height_m``, ``z_min_m``, ``z_max_m`` or ``x_range_m``, ``z_range_m``) plus
      ``default`` (True when the region was not given)
    - ``grid``: ``n`` and ``points`` (number of grid points)
    - ``workspace``: ``min_conditioning`` (the workspace's threshold), ``points_inside``,
      ``inside_fraction``, ``points_outside`` {reason: count} with reasons "unreachable",
      "joint_limits", "other_assembly_mode", "near_singular", and ``nearest_outside``
      (None or {``point_m``, ``reason``, ``why``, ``distance_m`` from the region's centre})
    - ``conditioning``: ``worst`` inverse condition number of the Jacobian (points outside count 0,
      as ``worst_conditioning_over_cylinder``) and ``worst_point_m``; ``best``, ``best_point_m``
    - ``torque`` (over the points inside): ``peak_acceleration_g``, ``peak_acceleration_m_s2``,
      ``gravity_m_s2``, ``peak_nm`` (max over points, joints and directions of |tau_i|),
      ``peak_point_m``, ``peak_joint`` (0-based), ``peak_direction`` (unit acceleration direction),
      ``peak_per_joint_nm``, ``gravity_only_peak_nm`` (holding still), ``torque_limit_nm``,
      ``margin_nm`` (limit - peak), ``utilisation`` (peak / limit), ``within_limit`` (the last four
      None without a limit)
    - ``joints`` (over the points inside): ``min_deg``, ``max_deg``, ``swing_deg`` per joint
    - ``cartesian_mass`` (over the points inside): ``min_eigenvalue_kg``, ``min_point_m``,
      ``max_eigenvalue_kg``, ``max_point_m`` of M_T + J_m^T I_T J_m (Delta family) or
      J^-T D J^-1 (PAR2): the inertia felt at the plate, lightest and heaviest direction

    Raises ConfigError for a bad argument (non-finite or negative acceleration or limit, a region of
    the other family) and WorkspaceError if no grid point of the region is inside the workspace.
    """
    fam = _family(robot)
    a_g = _finite_arg(peak_acceleration_g, "peak_acceleration_g", allow_zero=True)
    lim = None if torque_limit is None else _finite_arg(torque_limit, "torque_limit")
    n = _check_n(n, fam)
    given = region is not None
    region = default_region(robot) if region is None else region
    _check_region(robot, region)

    X = region.grid(n)
    codes = workspace_codes(robot, X)
    mc = _min_conditioning(robot)
    inside = codes >= mc
    centre = np.asarray(region.centre, dtype=float)
    reasons = _reasons(codes, mc)
    counts = {r: int(np.sum(reasons == r)) for r in REASONS}
    nearest = None
    if not np.all(inside):
        out_idx = np.flatnonzero(~inside)
        dist = np.linalg.norm(X[out_idx] - centre, axis=1)
        k = int(out_idx[np.argmin(dist)])
        why = _REASON_TEXT[reasons[k]]
        if reasons[k] == "near_singular":
            why += f": inverse conditioning {codes[k]:.3f} < {mc}"
        nearest = {"point_m": _pt(X[k]), "reason": str(reasons[k]), "why": why,
                   "distance_m": float(np.linalg.norm(X[k] - centre))}
    if not np.any(inside):
        worst = max(counts, key=counts.get)
        detail = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items() if v)
        raise WorkspaceError(
            f"{robot.name}: the region '{region.name}' ({_describe(region)}) is entirely outside the "
            f"workspace: none of its {len(X)} grid points is inside ({detail}; mostly {worst.replace('_', ' ')})")

    cc = np.maximum(codes, 0.0)
    kw, kb = int(np.argmin(cc)), int(np.argmax(cc))

    Xin = np.ascontiguousarray(X[inside])
    if fam == "delta_family":
        Q, Jm, T, g = _delta_terms(robot, Xin)
        Lam = np.einsum("kni,knj->kij", Jm, T)  # J_m^T T = M_T + J_m^T I_T J_m (J_m^T H = I)
    else:
        Q, Jinv, T, g = _par2_terms(robot, Xin)
        Lam = np.einsum("kni,knj->kij", Jinv, T)  # J^-T D J^-1
    Lam = 0.5 * (Lam + np.swapaxes(Lam, 1, 2))
    a = a_g * G_EARTH
    Tn = np.linalg.norm(T, axis=2)  # |T_i| per point and joint
    tmax = a * Tn + np.abs(g)  # exact max over unit directions of |a T_i u + g_i|
    kp, ip = np.unravel_index(int(np.argmax(tmax)), tmax.shape)
    Ti = T[kp, ip]
    s = 1.0 if g[kp, ip] >= 0.0 else -1.0
    u = s * Ti / np.linalg.norm(Ti) if np.linalg.norm(Ti) > 0.0 else np.eye(len(Ti))[-1]
    peak = float(tmax[kp, ip])
    ev = np.linalg.eigvalsh(Lam)
    kmin, kmax = int(np.argmin(ev[:, 0])), int(np.argmax(ev[:, -1]))
    qdeg = np.degrees(Q)

    return {
        "robot": robot.name,
        "family": fam,
        "geometry": nominal_geometry(robot),
        "n_legs": int(robot.n_joints),
        "n_joints": int(robot.n_joints),
        "n_dof": int(robot.n_dof),
        "region": {**region.to_dict(), "default": not given},
        "grid": {"n": n, "points": int(len(X))},
        "workspace": {
            "min_conditioning": mc,
            "points_inside": int(np.sum(inside)),
            "inside_fraction": float(np.mean(inside)),
            "points_outside": counts,
            "nearest_outside": nearest,
        },
        "conditioning": {"worst": float(cc[kw]), "worst_point_m": _pt(X[kw]),
                         "best": float(cc[kb]), "best_point_m": _pt(X[kb])},
        "torque": {
            "peak_acceleration_g": a_g,
            "peak_acceleration_m_s2": a,
            "gravity_m_s2": float(robot.params.gravity),
            "peak_nm": peak,
            "peak_point_m": _pt(Xin[kp]),
            "peak_joint": int(ip),
            "peak_direction": _pt(u),
            "peak_per_joint_nm": _pt(tmax.max(axis=0)),
            "gravity_only_peak_nm": float(np.abs(g).max()),
            "torque_limit_nm": lim,
            "margin_nm": None if lim is None else lim - peak,
            "utilisation": None if lim is None else peak / lim,
            "within_limit": None if lim is None else bool(peak <= lim),
        },
        "joints": {"min_deg": _pt(qdeg.min(axis=0)), "max_deg": _pt(qdeg.max(axis=0)),
                   "swing_deg": _pt(qdeg.max(axis=0) - qdeg.min(axis=0))},
        "cartesian_mass": {"min_eigenvalue_kg": float(ev[kmin, 0]), "min_point_m": _pt(Xin[kmin]),
                           "max_eigenvalue_kg": float(ev[kmax, -1]), "max_point_m": _pt(Xin[kmax])},
    }


def _finite_arg(value, what: str, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ConfigError(f"design: {what} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0.0 or (v == 0.0 and not allow_zero):
        raise ConfigError(f"design: {what} must be a finite value {'>=' if allow_zero else '>'} 0, got {v}")
    return v


def _mm(x) -> str:
    return "(" + ", ".join(f"{1000.0 * v:.0f}" for v in x) + ") mm"


def _describe(region: Region) -> str:
    if isinstance(region, Cylinder):
        return (f"cylinder r = {1000 * region.radius:.1f} mm, z {1000 * region.z_min:.1f} to "
                f"{1000 * region.z_max:.1f} mm, axis at {_mm(region.centre[:2])}")
    return (f"rectangle x {1000 * region.x_range[0]:.1f} to {1000 * region.x_range[1]:.1f} mm, "
            f"z {1000 * region.z_range[0]:.1f} to {1000 * region.z_range[1]:.1f} mm")


def format_summary(summary: dict) -> str:
    """The summary as a few lines of text (mm, deg, N.m), for a terminal."""
    s = summary
    w, c, t, j, m = s["workspace"], s["conditioning"], s["torque"], s["joints"], s["cartesian_mass"]
    r = s["region"]
    if r["kind"] == "cylinder":
        reg = (f"cylinder r = {1000 * r['radius_m']:.1f} mm, z {1000 * r['z_min_m']:.1f} to "
               f"{1000 * r['z_max_m']:.1f} mm")
    else:
        reg = (f"rectangle x {1000 * r['x_range_m'][0]:.1f} to {1000 * r['x_range_m'][1]:.1f} mm, "
               f"z {1000 * r['z_range_m'][0]:.1f} to {1000 * r['z_range_m'][1]:.1f} mm")
    lines = [
        f"{s['robot']} ({s['family']}, {s['n_joints']} actuated joints, {s['n_dof']} dof"
        + (f", nominal {s['geometry']} geometry)" if s["geometry"] else ", custom geometry)"),
        f"region: {r['name']}: {reg}" + (f" ({r['note']})" if r["note"] else ""),
        f"workspace: {w['points_inside']} of {s['grid']['points']} grid points inside "
        f"({100 * w['inside_fraction']:.1f} %, inverse conditioning >= {w['min_conditioning']})",
    ]
    if w["nearest_outside"]:
        no = w["nearest_outside"]
        lines.append(f"  nearest point outside: {_mm(no['point_m'])}, {1000 * no['distance_m']:.0f} mm from the "
                     f"centre: {no['why']}")
    lines += [
        f"conditioning: worst {c['worst']:.3f} at {_mm(c['worst_point_m'])}, best {c['best']:.3f}",
        f"torque at {t['peak_acceleration_g']:g} G in the worst direction, at rest, gravity "
        f"{t['gravity_m_s2']:g} m/s^2: peak {t['peak_nm']:.1f} N.m (joint {t['peak_joint'] + 1}) at "
        f"{_mm(t['peak_point_m'])}; holding still {t['gravity_only_peak_nm']:.1f} N.m",
    ]
    if t["torque_limit_nm"] is not None:
        lines.append(f"  limit {t['torque_limit_nm']:g} N.m: margin {t['margin_nm']:.1f} N.m "
                     f"({100 * t['utilisation']:.0f} % used){'' if t['within_limit'] else '  EXCEEDED'}")
    lines += [
        "joints [deg]: " + ", ".join(f"q{i + 1} {lo:.1f} to {hi:.1f}" for i, (lo, hi)
                                     in enumerate(zip(j["min_deg"], j["max_deg"]))),
        f"Cartesian mass: {m['min_eigenvalue_kg']:.3f} to {m['max_eigenvalue_kg']:.3f} kg",
    ]
    return "\n".join(lines)


# ---------------------------------------------------------------------------
# Figure
# ---------------------------------------------------------------------------

FIGURE_SUFFIXES = (".png", ".pdf", ".svg")


def _save_figure(fig, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=150)
    return path


def _figure_path(path) -> Path:
    path = Path(path)
    if path.suffix == "":
        path = path.with_suffix(".png")
    if path.suffix.lower() not in FIGURE_SUFFIXES:
        raise ConfigError(f"figure: unsupported file type {path.suffix!r} (use {', '.join(FIGURE_SUFFIXES)})")
    return path


def _threshold_contour(ax, xs, ys, C, level):
    """Dashed white line where the conditioning crosses ``level`` inside the reachable set (not along
    its edge, where the codes jump to negative values)."""
    Cm = np.ma.masked_less(C, 0.0)
    if Cm.count() and Cm.min() < level < Cm.max():
        ax.contour(xs, ys, Cm, levels=[level], colors="white", linestyles="--", linewidths=0.9)


def conditioning_map_figure(robot, region: Region | None, path, resolution: int | None = None,
                            n: int | None = None) -> Path:
    """Map of the Jacobian's inverse condition number around ``region`` (default ``default_region``).

    Delta family: three horizontal slices (the region's bottom, middle and top), a square of
    half-width max(2 r, r + 200 mm) (at most the reach) around the axis; PAR2: one x-z map over the
    reachable part of the plane. Points outside the reachable set or the joint limits are grey,
    the dashed white line is the workspace's ``min_conditioning``, the red outline the region and the
    cross its worst grid point (``design_summary``'s, grid n). Axes in mm, one colour bar.
    resolution: map points per side (default 121 per slice; PAR2 181 in z, twice as many in x). Writes PNG, or PDF / SVG by the suffix of ``path`` (no suffix:
    .png); returns the path written.
    """
    fam = _family(robot)
    region = default_region(robot) if region is None else region
    _check_region(robot, region)
    path = _figure_path(path)
    if resolution is None:
        resolution = 121 if fam == "delta_family" else 181
    if isinstance(resolution, bool) or not isinstance(resolution, (int, np.integer)) or resolution < 10:
        raise ConfigError(f"figure: resolution must be an integer >= 10, got {resolution!r}")
    n = _check_n(n, fam)
    mc = _min_conditioning(robot)
    Xr = region.grid(n)
    cr = np.maximum(workspace_codes(robot, Xr), 0.0)
    kw = int(np.argmin(cr))
    xw, cw = Xr[kw], float(cr[kw])

    import matplotlib
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.patches import Circle
    from matplotlib.patches import Rectangle as RectPatch

    cmap = matplotlib.colormaps["viridis"].with_extremes(bad="0.82")
    style = {"font.size": 9, "axes.titlesize": 9, "axes.grid": False}
    with matplotlib.rc_context(style):
        if fam == "delta_family":
            pr = robot.params
            reach = abs(pr.base_radius - pr.plate_radius) + pr.arm_length + pr.forearm_length
            cx, cy = region.centre[0], region.centre[1]
            slices = [("bottom", region.z_min), ("middle", region.centre[2]), ("top", region.z_max)]
            if region.height == 0.0:
                slices = [("plane", region.centre[2])]
            # window: the reachable part of the slices (scanned along 16 rays), at least 1.25 r
            rho = np.linspace(0.0, reach, 200)
            th = np.linspace(0.0, 2.0 * math.pi, 16, endpoint=False)
            R_, T_ = np.meshgrid(rho, th)
            far = 0.0
            for _, z in slices:
                P = np.column_stack([cx + (R_ * np.cos(T_)).ravel(), cy + (R_ * np.sin(T_)).ravel(),
                                     np.full(R_.size, z)])
                ok = workspace_codes(robot, P) >= 0.0
                if np.any(ok):
                    far = max(far, float(R_.ravel()[ok].max()))
            half = max(1.25 * region.radius, min(reach, 1.1 * far))
            xs = np.linspace(cx - half, cx + half, resolution)
            ys = np.linspace(cy - half, cy + half, resolution)
            Xg, Yg = np.meshgrid(xs, ys, indexing="xy")
            kslice = int(np.argmin([abs(z - xw[2]) for _, z in slices]))
            fig = Figure(figsize=(3.6 * len(slices) + 1.0, 4.5), layout="constrained")
            FigureCanvasAgg(fig)
            axs = np.atleast_1d(fig.subplots(1, len(slices), sharex=True, sharey=True))
            for i, (ax, (label, z)) in enumerate(zip(axs, slices)):
                P = np.column_stack([Xg.ravel(), Yg.ravel(), np.full(Xg.size, z)])
                C = workspace_codes(robot, P).reshape(Xg.shape)
                im = ax.pcolormesh(1000 * xs, 1000 * ys, np.ma.masked_less(C, 0.0), cmap=cmap, vmin=0.0,
                                   vmax=1.0, shading="nearest", rasterized=True)
                _threshold_contour(ax, 1000 * xs, 1000 * ys, C, mc)
                ax.add_patch(Circle((1000 * cx, 1000 * cy), 1000 * region.radius, fill=False, color="red", lw=1.3))
                if i == kslice:
                    ax.plot(1000 * xw[0], 1000 * xw[1], "x", color="red", ms=9, mew=2,
                            label=f"worst {cw:.3f}" + ("" if abs(z - xw[2]) < 1e-9 else f" (z = {1000 * xw[2]:.0f} mm)"))
                    ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
                ax.set_title(f"{label}: z = {1000 * z:.0f} mm")
                ax.set_xlabel("x [mm]")
                ax.set_aspect("equal")
            axs[0].set_ylabel("y [mm]")
            fig.colorbar(im, ax=list(axs), label="inverse condition number of J_m", shrink=0.8)
            fig.suptitle(f"{robot.name}: inverse condition number of J_m around {region.name}\n"
                         f"grey: unreachable, beyond the joint limits or other assembly mode; dashed: workspace "
                         f"threshold {mc:g}; red: the region", fontsize=9)
        else:
            pr = robot.params
            reach = abs(pr.base_half_width - pr.plate_half_width) + pr.arm_length + pr.rod_length
            xs = np.linspace(-reach, reach, 2 * resolution - 1)
            zs = np.linspace(-(pr.arm_length + pr.rod_length), pr.arm_length, resolution)
            Xg, Zg = np.meshgrid(xs, zs, indexing="xy")
            C = workspace_codes(robot, np.column_stack([Xg.ravel(), Zg.ravel()])).reshape(Xg.shape)
            fig = Figure(figsize=(7.5, 4.6), layout="constrained")
            FigureCanvasAgg(fig)
            ax = fig.subplots()
            im = ax.pcolormesh(1000 * xs, 1000 * zs, np.ma.masked_less(C, 0.0), cmap=cmap, vmin=0.0, vmax=1.0,
                               shading="nearest", rasterized=True)
            _threshold_contour(ax, 1000 * xs, 1000 * zs, C, mc)
            (x0, x1), (z0, z1) = region.x_range, region.z_range
            ax.add_patch(RectPatch((1000 * x0, 1000 * z0), 1000 * (x1 - x0), 1000 * (z1 - z0), fill=False,
                                   color="red", lw=1.3))
            ax.plot(1000 * xw[0], 1000 * xw[1], "x", color="red", ms=9, mew=2, label=f"worst {cw:.3f}")
            ax.legend(loc="upper right", fontsize=8, framealpha=0.8)
            reach_pts = C >= 0.0
            if np.any(reach_pts):
                pad = 0.05 * reach
                lo_x = max(xs[0], min(Xg[reach_pts].min(), x0) - pad)
                hi_x = min(xs[-1], max(Xg[reach_pts].max(), x1) + pad)
                lo_z = max(zs[0], min(Zg[reach_pts].min(), z0) - pad)
                hi_z = min(zs[-1], max(Zg[reach_pts].max(), z1) + pad)
                ax.set_xlim(1000 * lo_x, 1000 * hi_x)
                ax.set_ylim(1000 * lo_z, 1000 * hi_z)
            ax.set_aspect("equal")
            ax.set_xlabel("x [mm]")
            ax.set_ylabel("z [mm]")
            fig.colorbar(im, ax=ax, label="inverse condition number of J", shrink=0.7)
            ax.set_title(f"{robot.name}: inverse condition number of J around {region.name}\n"
                         f"grey: unreachable, beyond the joint limits or other assembly mode;\n"
                         f"dashed: workspace threshold {mc:g}; red: the region")
        return _save_figure(fig, path)


__all__ = [
    "Region", "Cylinder", "Rectangle", "default_region", "derived_region", "nominal_geometry", "workspace_codes",
    "design_summary", "format_summary", "conditioning_map_figure",
    "R4_REGION", "DELTA_REGION", "PAR2_REGION", "PAR2_PATH_X", "PAR2_PATH_Z", "DEFAULT_N", "REASONS",
]
