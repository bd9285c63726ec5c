"""Design summary (pkmlab.robots.design): regions, workspace check, conditioning, torque needs, figure."""

import json
import math

import numpy as np
import pytest

from pkmlab.errors import ConfigError, WorkspaceError
from pkmlab.robots import Delta, DeltaFamily, Par2, R4, R4Params
from pkmlab.robots.delta_family import DELTA_PICK_PLACE_Z, R4_CYLINDER, worst_conditioning_over_cylinder
from pkmlab.robots.design import (
    DELTA_REGION,
    PAR2_PATH_X,
    PAR2_PATH_Z,
    PAR2_REGION,
    R4_REGION,
    REASONS,
    Cylinder,
    Rectangle,
    conditioning_map_figure,
    default_region,
    derived_region,
    design_summary,
    format_summary,
    nominal_geometry,
    workspace_codes,
)

G = 9.81
PNG = b"\x89PNG\r\n\x1a\n"
R4_WORST_CONDITIONING = 0.675  # README: the paper's cylinder, nominal R4
PAR2_LIMIT = 500.0  # N.m, paper: admissible torque of PAR2
PAR2_PATH_Q_DEG = (22.4, 59.9)  # README: joint swing of the 20 G cycle (paper: about 20-60 deg)
R4_100G_NM = 90.0  # README: "the 100 G oscillation needs 90 N.m"


def fibonacci_sphere(k: int) -> np.ndarray:
    i = np.arange(k) + 0.5
    z = 1.0 - 2.0 * i / k
    r = np.sqrt(1.0 - z * z)
    phi = math.pi * (3.0 - math.sqrt(5.0)) * i
    return np.column_stack([r * np.cos(phi), r * np.sin(phi), z])


def user_robot() -> DeltaFamily:
    return DeltaFamily(R4Params().replace(leg_angles=tuple(math.radians(a) for a in (0.0, 80.0, 190.0, 270.0)),
                                          forearm_length=0.9), name="uneven")


@pytest.fixture(scope="module")
def r4():
    return R4()


@pytest.fixture(scope="module")
def r4_100g(r4):
    return design_summary(r4, peak_acceleration_g=100.0, torque_limit=127.0)


@pytest.fixture(scope="module")
def par2_20g():
    return design_summary(Par2(), peak_acceleration_g=20.0, torque_limit=PAR2_LIMIT)


# -- regions ---------------------------------------------------------------------


def test_default_regions_of_the_nominal_robots(r4):
    assert default_region(r4) == R4_REGION
    assert (R4_REGION.radius, R4_REGION.z_min, R4_REGION.z_max) == pytest.approx(R4_CYLINDER, abs=1e-12)
    assert R4_REGION.centre == pytest.approx((0.0, 0.0, -0.54))
    assert default_region(Delta()) == DELTA_REGION
    assert default_region(Par2()) == PAR2_REGION
    # recognised by the geometry, whatever the masses or gravity
    assert nominal_geometry(r4.with_params(payload_mass=0.2, gravity=0.0)) == "r4"
    assert nominal_geometry(Par2().with_params(payload_mass=0.3)) == "par2"
    assert nominal_geometry(r4.with_params(forearm_length=0.71)) is None


def test_delta_region_contains_the_adept_cycle_in_every_direction():
    from pkmlab.trajectories.pick_and_place import delta_adept_cycle

    X = delta_adept_cycle(10.0, n_cycles=1).trajectory.sample(np.linspace(0.0, 0.33, 2001))[0]
    rho = np.hypot(X[:, 0], X[:, 1])  # any horizontal direction: the radius is what counts
    assert rho.max() <= DELTA_REGION.radius - 0.025 + 1e-9
    assert X[:, 2].min() >= DELTA_REGION.z_min + 0.025 - 1e-9
    assert X[:, 2].max() <= DELTA_REGION.z_max - 0.025 + 1e-9
    assert DELTA_REGION.z_min == pytest.approx(DELTA_PICK_PLACE_Z - 0.025)


def test_par2_region_contains_the_20g_path_with_margin():
    from pkmlab.trajectories.pick_and_place import par2_pick_and_place

    pp = par2_pick_and_place(20.0, n_cycles=1)
    X = pp.trajectory.sample(np.linspace(0.0, pp.cycle_time, 4001))[0]
    assert X[:, 0].min() == pytest.approx(PAR2_PATH_X[0], abs=1e-4)
    assert X[:, 0].max() == pytest.approx(PAR2_PATH_X[1], abs=1e-4)
    assert X[:, 1].min() == pytest.approx(PAR2_PATH_Z[0], abs=1e-4)
    assert X[:, 1].max() == pytest.approx(PAR2_PATH_Z[1], abs=1e-4)
    (x0, x1), (z0, z1) = PAR2_REGION.x_range, PAR2_REGION.z_range
    margin = min(X[:, 0].min() - x0, x1 - X[:, 0].max(), X[:, 1].min() - z0, z1 - X[:, 1].max())
    assert 0.02 - 1e-9 <= margin <= 0.025


def test_region_grid_is_cylinder_grid():
    from pkmlab.robots.delta_family import cylinder_grid

    reg = Cylinder((0.05, -0.02, -0.5), 0.2, 0.06)
    assert np.allclose(reg.grid(7), cylinder_grid(0.2, -0.53, -0.47, 7, centre=(0.05, -0.02)), atol=1e-15)
    disk = Cylinder((0.0, 0.0, -0.5), 0.2, 0.0)
    assert len(disk.grid(7)) == len(reg.grid(7)) // 7 and np.all(disk.grid(7)[:, 2] == -0.5)
    R = Rectangle((-0.2, 0.2), (-0.7, -0.6)).grid(21)
    assert R[:, 0].min() == -0.2 and R[:, 1].max() == -0.6 and len(np.unique(R[:, 0])) == 21


@pytest.mark.parametrize("make", [
    lambda: Cylinder((0.0, 0.0, math.nan), 0.3, 0.1),
    lambda: Cylinder((0.0, 0.0, -0.5), math.inf, 0.1),
    lambda: Cylinder((0.0, 0.0, -0.5), 0.3, -0.1),
    lambda: Cylinder((0.0, 0.0, -0.5), 0.0, 0.1),
    lambda: Cylinder((0.0, 0.0), 0.3, 0.1),
    lambda: Cylinder((0.0, "a", -0.5), 0.3, 0.1),
    lambda: Cylinder.from_z_range(0.3, -0.4, math.nan),
    lambda: Rectangle((0.0, math.inf), (-0.7, -0.6)),
    lambda: Rectangle((0.2, -0.2), (-0.7, -0.6)),
    lambda: Rectangle((-0.2, 0.2), None),
])
def test_bad_region_values_are_config_errors(make):
    with pytest.raises(ConfigError):
        make()


def test_bad_arguments_are_config_errors(r4):
    with pytest.raises(ConfigError):
        design_summary(r4, PAR2_REGION)  # a rectangle for a Delta-family robot
    with pytest.raises(ConfigError):
        design_summary(Par2(), R4_REGION)
    for bad in (math.nan, -1.0, math.inf, "x"):
        with pytest.raises(ConfigError):
            design_summary(r4, peak_acceleration_g=bad, n=3)
    with pytest.raises(ConfigError):
        design_summary(r4, torque_limit=0.0, n=3)
    with pytest.raises(ConfigError):
        design_summary(r4, n=1)


# -- R4 against the README and the paper ---------------------------------------------


def test_r4_worst_conditioning_is_that_of_the_paper_cylinder(r4, r4_100g):
    c, x = worst_conditioning_over_cylinder(r4, *R4_CYLINDER, return_point=True)
    w = r4_100g["conditioning"]
    assert w["worst"] == pytest.approx(c, abs=1e-9)
    assert w["worst"] == pytest.approx(R4_WORST_CONDITIONING, abs=5e-4)
    xw = np.array(w["worst_point_m"])  # one of the symmetric worst points (4 legs: ties)
    assert r4.conditioning(xw) == pytest.approx(c, abs=1e-9)
    assert np.hypot(xw[0], xw[1]) == pytest.approx(np.hypot(x[0], x[1])) and xw[2] == pytest.approx(x[2])
    ws = r4_100g["workspace"]
    assert ws["inside_fraction"] == 1.0 and ws["nearest_outside"] is None
    assert ws["points_inside"] == r4_100g["grid"]["points"] == 30420
    assert r4_100g["robot"] == "r4" and r4_100g["family"] == "delta_family" and r4_100g["n_legs"] == 4
    assert r4_100g["geometry"] == "r4" and r4_100g["region"]["default"] is True


def test_r4_100g_peak_torque_against_the_vertical_oscillation(r4, r4_100g):
    a = 100.0 * G
    centre = np.array(R4_REGION.centre)
    vertical = max(np.max(np.abs(r4.inverse_dynamics_lumped(centre, np.zeros(3), s * a * np.array([0.0, 0.0, 1.0]))))
                   for s in (1.0, -1.0))
    assert vertical == pytest.approx(R4_100G_NM, rel=0.05)  # README's ~90 N.m
    # the oscillation's bottom (z = -0.60 m, x'' = +100 G, at rest) is the README's 90 N.m
    bottom = design_summary(r4, Cylinder((0.0, 0.0, -0.60), 1e-4, 0.0), peak_acceleration_g=100.0, n=2)
    low = np.max(np.abs(r4.inverse_dynamics_lumped(np.array([0.0, 0.0, -0.60]), np.zeros(3), np.array([0, 0, a]))))
    assert low == pytest.approx(R4_100G_NM, rel=0.01)
    assert bottom["torque"]["peak_nm"] >= low - 1e-9
    t = r4_100g["torque"]
    assert t["peak_nm"] >= vertical  # worst point and direction of the whole cylinder
    assert t["peak_acceleration_m_s2"] == pytest.approx(a)
    # 100 G in every direction over the whole cylinder is more than the 127 N.m motors give
    assert t["within_limit"] is False and t["margin_nm"] == pytest.approx(127.0 - t["peak_nm"])
    # the reported direction, point and joint reproduce the peak through the model's own inverse dynamics
    u = np.array(t["peak_direction"])
    assert np.linalg.norm(u) == pytest.approx(1.0)
    tau = r4.inverse_dynamics_lumped(np.array(t["peak_point_m"]), np.zeros(3), a * u)
    assert abs(tau[t["peak_joint"]]) == pytest.approx(t["peak_nm"], rel=1e-9)
    assert max(t["peak_per_joint_nm"]) == pytest.approx(t["peak_nm"])


@pytest.mark.parametrize("k, rel", [(100, 0.96), (2000, 0.997)])
def test_worst_direction_is_the_max_over_a_fibonacci_sphere(r4, k, rel):
    """The closed form a |T_i| + |g_i| against inverse_dynamics_lumped over k sampled directions (100
    directions are ~0.35 rad apart: up to ~1.5 % short of the worst; 2000: ~0.08 %)."""
    U = fibonacci_sphere(k)
    a = 30.0 * G
    rng = np.random.default_rng(3)
    for x in rng.choice(R4_REGION.grid(6), 8 if k < 1000 else 3, replace=False):
        reg = Cylinder(tuple(x), 1e-6, 0.0)
        exact = design_summary(r4, reg, peak_acceleration_g=30.0, n=2)["torque"]["peak_nm"]
        sampled = max(np.max(np.abs(r4.inverse_dynamics_lumped(x, np.zeros(3), a * u))) for u in U)
        assert sampled <= exact * (1 + 1e-6) + 1e-6  # nothing beats the exact worst direction
        assert sampled >= rel * exact  # and the sampled maximum converges to it


def test_torque_is_linear_in_the_acceleration_without_gravity(r4):
    r0 = r4.with_params(gravity=0.0)
    s20 = design_summary(r0, peak_acceleration_g=20.0, n=8)["torque"]
    s40 = design_summary(r0, peak_acceleration_g=40.0, n=8)["torque"]
    assert s20["gravity_only_peak_nm"] == 0.0 and s20["gravity_m_s2"] == 0.0
    assert s40["peak_nm"] == pytest.approx(2.0 * s20["peak_nm"], rel=1e-12)
    with_g = design_summary(r4, peak_acceleration_g=20.0, n=8)["torque"]
    assert with_g["peak_nm"] > s20["peak_nm"]  # gravity adds to the worst direction
    assert with_g["peak_nm"] - s20["peak_nm"] <= with_g["gravity_only_peak_nm"] + 1e-9


def test_r4_20g_and_joint_swing(r4):
    s = design_summary(r4, torque_limit=127.0)
    t = s["torque"]
    assert 20.0 < t["peak_nm"] < 60.0  # README: 20-30 G cycles need 38-46 N.m (Figs 14/17: 20-40)
    assert t["within_limit"] and t["utilisation"] == pytest.approx(t["peak_nm"] / 127.0)
    lo, hi = np.radians(-60.0), np.radians(100.0)
    qmin, qmax = np.radians(s["joints"]["min_deg"]), np.radians(s["joints"]["max_deg"])
    # R4Params: the cylinder needs about -38 .. +74 deg
    assert np.all(np.abs(np.degrees(qmin) + 38.0) < 1.0) and np.all(np.abs(np.degrees(qmax) - 74.0) < 1.0)
    assert np.all(qmin > lo) and np.all(qmax < hi)


def test_cartesian_mass_range_matches_the_mass_matrix(r4):
    s = design_summary(r4, n=8)["cartesian_mass"]
    lo = np.linalg.eigvalsh(r4.mass_matrix(np.array(s["min_point_m"])))[0]
    hi = np.linalg.eigvalsh(r4.mass_matrix(np.array(s["max_point_m"])))[-1]
    assert s["min_eigenvalue_kg"] == pytest.approx(lo, rel=1e-9)
    assert s["max_eigenvalue_kg"] == pytest.approx(hi, rel=1e-9)
    assert s["min_eigenvalue_kg"] >= r4.params.moving_mass  # M_tot + I_tot sigma^2


# -- outside the workspace -----------------------------------------------------------


def test_region_moved_partly_outside_is_reported(r4):
    moved = Cylinder((0.3, 0.0, -0.54), 0.3, 0.1, name="moved")
    s = design_summary(r4, moved, n=10)
    ws = s["workspace"]
    assert 0.0 < ws["inside_fraction"] < 1.0
    assert sum(ws["points_outside"].values()) == s["grid"]["points"] - ws["points_inside"]
    assert set(ws["points_outside"]) == set(REASONS)
    no = ws["nearest_outside"]
    assert no["reason"] in REASONS and no["distance_m"] > 0.0
    assert not r4.workspace.contains(np.array(no["point_m"]))
    assert s["conditioning"]["worst"] == 0.0  # outside points count 0, as worst_conditioning_over_cylinder
    assert s["region"]["default"] is False and s["region"]["name"] == "moved"


def test_region_fully_outside_is_a_workspace_error(r4):
    with pytest.raises(WorkspaceError, match="entirely outside the workspace"):
        design_summary(r4, Cylinder((0.0, 0.0, -2.0), 0.3, 0.1), n=5)
    with pytest.raises(WorkspaceError, match="entirely outside the workspace"):
        design_summary(Par2(), Rectangle((1.0, 1.2), (-0.7, -0.6)), n=5)


def test_near_singular_reason(r4):
    # well inside the reachable set, below the conditioning threshold: ask for a high threshold
    from pkmlab.robots.delta_family import DeltaFamilyWorkspace

    class Strict(DeltaFamily):
        @property
        def workspace(self):
            return DeltaFamilyWorkspace(self, min_conditioning=0.8)

    s = design_summary(Strict(r4.params, name="strict"), n=6)
    ws = s["workspace"]
    assert ws["points_outside"]["near_singular"] > 0 and ws["nearest_outside"]["reason"] == "near_singular"
    assert "singularity" in ws["nearest_outside"]["why"]


# -- PAR2 ----------------------------------------------------------------------------


def test_par2_20g_torque_and_joint_swing(par2_20g):
    t = par2_20g["torque"]
    assert 150.0 < t["peak_nm"] < PAR2_LIMIT and t["within_limit"]  # README: 216 N.m on the path itself
    assert t["margin_nm"] == pytest.approx(PAR2_LIMIT - t["peak_nm"])
    assert len(t["peak_point_m"]) == 2 and len(t["peak_direction"]) == 2
    j = par2_20g["joints"]
    for lo, hi in zip(j["min_deg"], j["max_deg"]):
        # the region holds the path (22.4-59.9 deg) plus 20 mm: a bit more swing, same range
        assert 5.0 < lo <= PAR2_PATH_Q_DEG[0] and PAR2_PATH_Q_DEG[1] <= hi < 75.0
    assert par2_20g["workspace"]["inside_fraction"] == 1.0
    assert 0.4 < par2_20g["conditioning"]["worst"] < 0.5  # README: >= 0.4 over the cycle
    assert par2_20g["n_joints"] == 2 and par2_20g["n_dof"] == 2 and par2_20g["family"] == "par2"


def test_par2_reported_peak_through_inverse_dynamics(par2_20g):
    robot = Par2()
    t = par2_20g["torque"]
    x, u = np.array(t["peak_point_m"]), np.array(t["peak_direction"])
    q = robot.inverse_kinematics(x)
    qdd = np.linalg.solve(robot.jacobian(q), 20.0 * G * u)  # x'' = J q'' at rest
    tau = robot.inverse_dynamics(q, np.zeros(2), qdd)
    assert abs(tau[t["peak_joint"]]) == pytest.approx(t["peak_nm"], rel=1e-9)
    m = par2_20g["cartesian_mass"]
    q = robot.inverse_kinematics(np.array(m["max_point_m"]))
    Ji = np.linalg.inv(robot.jacobian(q))
    assert np.linalg.eigvalsh(Ji.T @ robot.mass_matrix(q) @ Ji)[-1] == pytest.approx(m["max_eigenvalue_kg"])


def test_par2_codes_agree_with_the_workspace():
    robot = Par2()
    rng = np.random.default_rng(5)
    X = rng.uniform([-0.6, -1.0], [0.6, -0.2], size=(400, 2))
    inside = workspace_codes(robot, X) >= robot.workspace.min_conditioning
    assert np.array_equal(inside, [robot.workspace.contains(x) for x in X])
    assert 0 < inside.sum() < len(X)


# -- custom geometries ------------------------------------------------------------


def test_user_geometry_gets_a_region_inside_its_workspace():
    robot = user_robot()
    assert nominal_geometry(robot) is None
    reg = default_region(robot)
    assert isinstance(reg, Cylinder) and reg.note.startswith("derived from the geometry")
    assert reg.radius > 0.1 and reg.height == pytest.approx(reg.radius / 3, abs=1e-3)
    s = design_summary(robot, torque_limit=127.0)
    assert s["workspace"]["inside_fraction"] == 1.0
    assert s["conditioning"]["worst"] >= 0.5 * s["conditioning"]["best"] - 0.02
    lo, hi = np.degrees(robot.params.joint_limits)
    assert min(s["joints"]["min_deg"]) >= lo + 15.0 and max(s["joints"]["max_deg"]) <= hi - 15.0
    assert s["geometry"] is None and s["n_legs"] == 4 and s["robot"] == "uneven"


def test_derived_region_of_the_nominal_r4_is_near_the_papers(r4):
    reg = derived_region(r4)
    assert 0.28 < reg.radius < 0.36 and reg.centre[2] == pytest.approx(-0.54, abs=0.02)


def test_user_par2_geometry_gets_a_region():
    robot = Par2().with_params(arm_length=0.30)
    reg = default_region(robot)
    assert isinstance(reg, Rectangle) and reg.centre[0] == 0.0
    assert design_summary(robot, reg)["workspace"]["inside_fraction"] == 1.0


# -- output ----------------------------------------------------------------------------


def test_summary_is_json_and_text(par2_20g, r4_100g):
    for s in (par2_20g, r4_100g):
        back = json.loads(json.dumps(s))
        assert back["torque"]["peak_nm"] == s["torque"]["peak_nm"]
        text = format_summary(s)
        assert s["robot"] in text and "N.m" in text and "kg" in text


def test_delta_summary():
    s = design_summary(Delta(), peak_acceleration_g=10.0, torque_limit=150.0)
    assert s["n_legs"] == 3 and s["workspace"]["inside_fraction"] == 1.0
    assert s["conditioning"]["worst"] > 0.44  # DELTA_PICK_PLACE_Z: >= 0.47 on the cycle itself
    assert s["torque"]["within_limit"]


def test_figures_are_written(tmp_path, r4):
    p = conditioning_map_figure(r4, None, tmp_path / "maps" / "r4.png", resolution=41, n=6)
    assert p == tmp_path / "maps" / "r4.png" and p.read_bytes()[:8] == PNG and p.stat().st_size > 5000
    p = conditioning_map_figure(Par2(), PAR2_REGION, tmp_path / "par2.svg", resolution=31)
    assert p.read_text()[:200].lstrip().startswith("<?xml")
    p = conditioning_map_figure(user_robot(), Cylinder((0.0, 0.0, -0.75), 0.2, 0.0), tmp_path / "u.pdf",
                                resolution=31, n=4)
    assert p.read_bytes()[:4] == b"%PDF"
    assert conditioning_map_figure(Par2(), None, tmp_path / "noext", resolution=21).suffix == ".png"
    with pytest.raises(ConfigError):
        conditioning_map_figure(r4, None, tmp_path / "r4.jpg2")
