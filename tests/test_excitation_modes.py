"""Issue 19, parts 2-4: exciting trajectories (the fourier kind, the design, `pkmlab identify design`) and
the modal identification of the elastic transmissions (`identify design --modal`, `pkmlab identify modes`)."""

import json
import math

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import tomli_w
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.identification.estimators import COND_LIMIT
from pkmlab.identification.excitation import DesignLimits, design_excitation, trajectory_cond
from pkmlab.identification.modal import check_drive_log, identify_modes
from pkmlab.identification.regressor import IdentificationError
from pkmlab.plant.elastic_params import ElasticParams
from pkmlab.robots.par2 import Par2
from pkmlab.scenarios import Scenario, resolve
from pkmlab.studies import pipeline as P
from pkmlab.trajectories.cartesian import G_EARTH
from pkmlab.trajectories.fourier import fourier_delta

runner = CliRunner()


def test_the_fourier_series_is_periodic_starts_at_rest_and_reaches_its_peak():
    """Random coefficients made to start at rest: x'(0) = x''(0) = 0, x(T) = x(0) and the same at every
    period, zero mean velocity, x' and x'' the derivatives of x (central differences), max |x''| the
    peak_acceleration_g asked; coefficients that do not start at rest are refused."""
    rng = np.random.default_rng(0)
    a, b = rng.normal(0, 0.1, (3, 4)), rng.normal(0, 0.1, (3, 4))
    a[:, 0] -= a.sum(axis=1)
    b[:, 0] -= (b * np.arange(1, 5)).sum(axis=1)
    cyc = fourier_delta(12.0, 3, 2.0, 4, a.ravel(), b.ravel(), (0.0, 0.0, -0.54))
    tr = cyc.trajectory
    assert cyc.cycle_time == 0.5 and tr.duration == 1.5
    t = np.linspace(0.0, tr.duration, 3001)
    x, xd, xdd = tr.sample(t)
    assert np.abs(xd[0]).max() < 1e-12 and np.abs(xdd[0]).max() < 1e-9
    assert np.allclose(x[[1000, 2000, 3000]], x[0], atol=1e-12)
    assert np.abs(xd[:1000].mean(axis=0)).max() < 1e-3 * np.abs(xd).max()
    h = 1e-6
    xp, xdp, _ = tr.sample(t[1:-1] + h)
    xm, xdm, _ = tr.sample(t[1:-1] - h)
    assert np.allclose((xp - xm) / (2 * h), xd[1:-1], atol=1e-6 * np.abs(xd).max())
    assert np.allclose((xdp - xdm) / (2 * h), xdd[1:-1], atol=1e-5 * np.abs(xdd).max())
    assert tr.peak_acceleration() == pytest.approx(12.0 * G_EARTH, rel=1e-9)
    assert np.linalg.norm(xdd, axis=1).max() <= 12.0 * G_EARTH * (1 + 1e-9)
    b[0, 1] += 0.01
    with pytest.raises(ValueError, match="does not start at rest"):
        fourier_delta(12.0, 1, 2.0, 4, a.ravel(), b.ravel())


@pytest.fixture(scope="module")
def r4_design(tmp_path_factory):
    """`pkmlab identify design --robot r4` (a small budget, 0.5 s of data), the scenario it wrote, its
    closed-loop run (the pipeline) and the 30 G pick-and-place reference of r4-30g."""
    out = tmp_path_factory.mktemp("design") / "r4-excitation.toml"
    args = ["identify", "design", "--robot", "r4", "--out", str(out), "--budget", "200", "--seconds", "0.5"]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    sc = Scenario.from_toml(out)
    b = P.build(sc)
    log = P.closed_loop(b, b.resolved.controllers[0])
    pp = P.build(Scenario.builtin("r4-30g")).reference()
    return out, args, sc, b, log, pp


def test_the_designed_trajectory_is_exciting_and_within_every_limit(r4_design):
    """cond(W_b) of the written design (its comment) below COND_LIMIT and below 0.7 x the 30 G pick-and-place's;
    the reference starts at rest and repeats; the simulated run finishes, its drive torques within the torque
    limit, its arm angles within the joint limits with the design's margin, its joint speeds within the
    supervisor's limit; the file is not written over without --force."""
    out, args, sc, b, log, pp = r4_design
    robot = b.model
    ref = b.reference()
    k = slice(None, None, 10)
    c_design = trajectory_cond(robot, ref.q[k], ref.qd[k], ref.qdd[k])
    c_pp = trajectory_cond(robot, pp.q[k], pp.qd[k], pp.qdd[k])
    assert c_design < COND_LIMIT and c_design < 0.7 * c_pp, (c_design, c_pp)
    print(f"cond design {c_design:.3g}, pick-and-place {c_pp:.3g}, peak tau {np.abs(log.tau_applied).max():.3g} N m")
    assert np.abs(ref.qd[0]).max() < 1e-9 and np.abs(ref.xdd[0]).max() < 1e-6
    T = b.cycle.cycle_time
    i0 = int(round(b.settle / b.Ts))
    i1 = i0 + int(round(T / b.Ts))
    assert np.allclose(ref.x[i0], ref.x[i1], atol=1e-12) and b.cycle.n_cycles == 2
    assert log.ok
    lim = b.resolved.actuator.torque_limit
    assert np.abs(log.tau_applied).max() < lim
    lo, hi = robot.params.joint_limits
    assert lo + math.radians(5.0) - 1e-3 < log.q_true.min() and log.q_true.max() < hi - math.radians(5.0) + 1e-3
    assert np.abs(log.qd_true).max() < b.resolved.supervisor.joint_velocity_limit
    r = runner.invoke(app, args)  # an existing file is refused, nothing changed
    assert r.exit_code == 2 and "exists" in r.output and Scenario.from_toml(out) == sc


@pytest.mark.slow
def test_the_written_scenario_shows_and_runs(r4_design, tmp_path):
    """`pkmlab show` and `pkmlab run` take the written scenario; --force replaces it with a valid one."""
    out = r4_design[0]
    r = runner.invoke(app, ["show", str(out)])
    assert r.exit_code == 0 and 'kind = "fourier"' in r.output
    r = runner.invoke(app, ["run", "--config", str(out), "--out", str(tmp_path / "run")])
    assert r.exit_code == 0, r.output
    assert (tmp_path / "run" / "signals-dual_space_ff.parquet").is_file()
    other = tmp_path / "other.toml"
    r = runner.invoke(app, ["identify", "design", "--robot", "par2", "--out", str(other), "--budget", "10"])
    assert r.exit_code == 0
    r = runner.invoke(app, ["identify", "design", "--robot", "par2", "--out", str(other), "--budget", "10", "--force"])
    assert r.exit_code == 0 and Scenario.from_toml(other).trajectory.kind == "fourier"


def test_a_par2_design_within_its_limits_and_seeded():
    """PAR2 in its plane: cond(W_b) below COND_LIMIT within its limits (every margin at most 1); the same
    seed gives the same coefficients, another seed others."""
    robot = Par2()
    lim = DesignLimits(box=(0.2, 0.08), torque_limit=500.0, joint_velocity_limit=30.0)
    kw = dict(frequency_hz=2.0, harmonics=3, evaluations=40, samples=32)
    d = design_excitation(robot, (0.0, -0.70), lim, **kw)
    assert d.cond < COND_LIMIT and max(d.margins.values()) <= 1.0
    assert d.trajectory.dim == 2
    assert np.array_equal(design_excitation(robot, (0.0, -0.70), lim, **kw).trajectory.a, d.trajectory.a)
    assert not np.array_equal(design_excitation(robot, (0.0, -0.70), lim, seed=1, **kw).trajectory.a, d.trajectory.a)


def test_bad_drive_logs_are_refused_in_one_line(tmp_path):
    t = np.arange(2000) * 1e-4
    u, y = np.zeros((2000, 2)), np.zeros((2000, 2))
    r = np.zeros((2000, 2))
    r[500:, 0] = np.sin(2 * np.pi * 50 * t[500:])
    cases = [
        ((t[:10], u[:10], y[:10], r[:10]), "too short"),
        ((t, u, y[:, :1], r), "mismatched"),
        ((t, np.where(t[:, None] > 0.1, np.nan, u), y, r), "NaN"),
        ((np.r_[t[:1000], t[:1000]], u, y, r), "not strictly increasing"),
        ((t, u, y, np.zeros_like(r)), "not exciting"),
        ((t, np.full_like(u, 127.0), y, r), "saturated"),
    ]
    for (tt, uu, yy, rr), match in cases:
        with pytest.raises(IdentificationError, match=match) as e:
            check_drive_log(tt, uu, yy, rr, torque_limit=127.0)
        assert "\n" not in str(e.value)
    (tmp_path / "empty").mkdir()
    for args, match in ((["identify", "modes", str(tmp_path / "empty"), "--out", str(tmp_path / "o")],
                         "not a pkmlab run"),
                        (["identify", "design", "--robot", "nonsense", "--out", str(tmp_path / "x.toml")],
                         "not a robot")):
        r = runner.invoke(app, args)
        assert r.exit_code == 2 and match in r.output and "Traceback" not in r.output
    assert not (tmp_path / "o").exists() and not (tmp_path / "x.toml").exists()


@pytest.mark.slow
def test_modal_identification_recovers_r4_30g_first_mode(tmp_path):
    """The acceptance: r4-30g's elastic plant (f_1 69.401 Hz, zeta_1 0.02, locked, reference pose), the
    drive excitation of `identify design --modal` (one realization per drive), its simulated log through
    `pkmlab identify modes LOG --scenario FILE`: f_1 within 2 %, zeta_1 within 20 %, each joint's k within 2 %
    and c within 20 % of the plant's (the same for every joint), and the written [plant.params] is the
    elastic plant's (it loads)."""
    src = tmp_path / "m.toml"
    r = runner.invoke(app, ["identify", "design", "--robot", "r4-30g", "--modal", "--seconds", "2.3",
                            "--out", str(src)])
    assert r.exit_code == 0, r.output
    sc = Scenario.from_toml(src)
    truth = resolve(Scenario.builtin("r4-30g"), place=False).plant_params.resolve(P.build(sc).true_robot)
    assert truth.first_mode_hz == pytest.approx(69.401) and truth.damping_ratio == pytest.approx(0.02)
    b = P.build(sc)
    log = P.closed_loop(b, b.resolved.controllers[0])
    assert log.ok and np.abs(log.tau_applied).max() < b.resolved.actuator.torque_limit
    cols = log.columns()
    path = tmp_path / "log.parquet"
    keep = {k: v for k, v in cols.items() if k == "t" or k.split("_")[0] in ("tau", "q", "excitation")}
    pq.write_table(pa.table(keep), path)
    out = tmp_path / "modes"
    r = runner.invoke(app, ["identify", "modes", str(path), "--scenario", str(src), "--out", str(out)])
    assert r.exit_code == 0, r.output
    doc = json.loads((out / "modes.json").read_text())
    f1, z1 = doc["plant_params"]["first_mode_hz"], doc["plant_params"]["damping_ratio"]
    assert abs(f1 / truth.first_mode_hz - 1) < 0.02 and abs(z1 / truth.damping_ratio - 1) < 0.2, (f1, z1)
    print(f"f_1 {f1:.4f} Hz (truth {truth.first_mode_hz:.4f}), zeta_1 {z1:.5f} (truth {truth.damping_ratio:.4f})")
    assert doc["drives_excited"] == [1, 2, 3, 4] and (out / "figures" / "frf.png").is_file()
    kj = np.array([j["stiffness_nm_per_rad"] for j in doc["transmission"]["per_joint"]])  # the joints' own fit
    cj = np.array([j["damping_nms_per_rad"] for j in doc["transmission"]["per_joint"]])
    assert np.all(np.abs(kj / truth.stiffness - 1) < 0.02) and np.all(np.abs(cj / truth.damping - 1) < 0.2), (kj, cj)
    d = sc.to_dict()
    d["plant"]["params"] = {k: v for k, v in doc["plant_params"].items()}
    assert isinstance(resolve(Scenario.from_text(tomli_w.dumps(d)), place=False).plant_params, ElasticParams)
    g = b.resolved.controllers[0].gains
    _, fit = identify_modes(check_drive_log(log.t, log.tau_applied, log.q_meas, log.internals["excitation"]),
                            b.model, np.array([0.0, 0.0, -0.54]), g.period_s, g.periods,
                            time_constant=b.resolved.actuator.current_loop_time_constant)
    assert fit.first_mode_hz == pytest.approx(f1, rel=1e-9)


def test_the_drive_excitation_runs_unchanged_in_the_real_time_loop(tmp_path):
    """`identify design --modal` for par2-20g, through the real-time ControlLoop on the simulated hardware
    (200 periods at a relaxed 1 ms): the same signals as the simulation, the excitation among them."""
    from pkmlab.realtime.loop import ControlLoop
    from pkmlab.realtime.simulated import SimulatedHardware
    from pkmlab.simulation.closed_loop import default_supervisor, simulate
    from pkmlab.trajectories import Reference

    src = tmp_path / "p.toml"
    r = runner.invoke(app, ["identify", "design", "--robot", "par2-20g", "--modal", "--out", str(src)])
    assert r.exit_code == 0, r.output
    sc = Scenario.from_toml(src).override(["controllers.excitation.gains.start_s=0.0"])
    b = P.build(sc)
    rc = b.resolved.controllers[0]
    ref = Reference(*(getattr(b.reference(), f)[:200] for f in ("t", "x", "xd", "xdd", "q", "qd", "qdd")))

    def objects():
        return P.make_plant(b), P.make_observer(b, rc), P.make_controller(b, rc)

    sim = simulate(*objects(), ref)
    plant, obs, ctrl = objects()
    hw = SimulatedHardware(plant, q0=ref.q[0], qd0=ref.qd[0])
    res = ControlLoop(hw, obs, ctrl, default_supervisor(plant), ref, period_s=1e-3, realtime=False, hold_s=0.01,
                      overrun_policy="continue").run()
    assert sim.ok and res.ok
    assert np.abs(sim.internals["excitation"][:, 0]).max() > 0
    for f in ("q_meas", "tau_cmd", "tau_applied"):
        np.testing.assert_allclose(getattr(res.log, f)[:200], getattr(sim, f)[:200], rtol=0, atol=1e-12, err_msg=f)
    np.testing.assert_allclose(res.log.internals["excitation"][:200], sim.internals["excitation"][:200], atol=1e-12)
