"""Stability margins of the linearised loops (control/margins.py, issue 9 item 3).

What is checked against something independent of the margin code:
* the linear controller against the kernels' own step functions, the linear plant against the
  nonlinear elastic plant, and the closed loop's growth rate against a nonlinear closed-loop run;
* the gain margin against the closed-loop eigenvalues (the loop marginally stable when the channel's
  gain is multiplied by the GM), the phase margin against an added delay, the crossovers against
  python-control's stability_margins, the disk margin against python-control's disk_margins.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from pkmlab.control import margins as mg
from pkmlab.analysis import margins as smg
from pkmlab.studies import pipeline as P
from pkmlab.plant.elastic import ElasticDeltaPlant, ElasticParams, ElasticPar2Plant
from pkmlab.plant.hardware import EncoderParams
from pkmlab.scenarios import Scenario
from pkmlab.simulation.closed_loop import RefSample


def _before(name: str) -> Scenario:
    """A built-in scenario on the robot of docs/margins.md: the elastic robot before issue 17 (its
    friction, inertias and gains; analysis/inference.py's baseline), which this analysis characterises."""
    from pkmlab.analysis.inference import before_issue_17

    return Scenario.builtin(name).override(before_issue_17(name))


@pytest.fixture(scope="module")
def r4():
    return P.build(_before("r4-30g"))


@pytest.fixture(scope="module")
def par2():
    return P.build(_before("par2-20g"))


def _rc(b, name):
    return next(c for c in b.resolved.controllers if c.name == name)


def _ref(b, x0):
    q0 = b.model.inverse_kinematics(x0)
    n, m = q0.size, x0.size
    return q0, RefSample(x0, np.zeros(m), np.zeros(m), q0, np.zeros(n), np.zeros(n))


def _lsim(ss, U):
    x = np.zeros(ss.n_states)
    Y = []
    for u in U:
        Y.append(ss.C @ x + ss.D @ u)
        x = ss.A @ x + ss.B @ u
    return np.array(Y)


R4_PROPOSED = smg.PROPOSED_GAINS["r4-30g"]["dual_space_ff_not_retuned"]

# The rigid-era (stiff) gains the built-in scenarios had before they met the margins on the elastic robot
# (still the experiment objects' and the stored reference runs'): without margins on the elastic robot.
PAR2_STIFF = {"pd": {"kp": 2500.0, "kd": 50.0}, "dual_mode": {"lam": 50.0, "K": 50.0}}
R4_STIFF_PID = {"kp": 81000.0, "ki": 2430000.0, "kd": 540.0}


def _nominal(b):
    """The elastic transmission of the robot's chosen parts (``ElasticParams()``), not the scenario's
    calibrated one: what PROPOSED_GAINS were made on."""
    return smg.scenario_transmission(b, "elastic", ElasticParams())


# ---------------------------------------------------------------------------------------------
# The blocks against the code they linearise
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("scenario,controller,cutoff,tol", [
    ("r4-30g", "dual_space_ff_not_retuned", 700.0, 1e-4),
    ("r4-30g", "pd", 0.0, 1e-4),
    ("par2-20g", "pd", None, 1e-7),
    ("par2-20g", "dual_mode", None, 2e-3),
])
def test_linear_controller_matches_the_kernels(scenario, controller, cutoff, tol):
    """The estimator + controller objects the closed loop runs, fed small encoder deviations, give
    the torques of the linear K(z) (to the nonlinear terms' size: Dual Mode's Sat and bilinear
    adaptation)."""
    b = P.build(Scenario.builtin(scenario))
    rc = _rc(b, controller)
    x0 = smg.nominal_pose(b)
    q0, ref = _ref(b, x0)
    ep = rc.estimator_params
    if cutoff is not None:
        ep = dataclasses.replace(ep, velocity_cutoff_hz=cutoff)
    K = smg.build_loop(b, rc, x0, "elastic", estimator_params=ep).controller
    obs = rc.estimator.build(ep, b.Ts, b.model)
    ctl = P.make_controller(b, rc)
    dth = 1e-7 * np.cumsum(np.random.default_rng(0).normal(size=(300, q0.size)), axis=0)

    def run(d):
        obs.reset(q0.copy(), None)
        ctl.reset()
        return np.array([ctl.step(q0 + e, obs.update(q0 + e), ref).copy() for e in d])

    du = run(dth) - run(0.0 * dth)
    lin = _lsim(K, dth)
    assert np.abs(du - lin).max() <= tol * np.abs(lin).max()


def test_fk_linear_map_is_the_estimators_fk():
    """W is the derivative of the least-squares FK the R4 estimator runs (central differences)."""
    b = P.build(Scenario.builtin("r4-30g"))
    x0 = np.array([0.05, -0.08, -0.56])
    q0 = b.model.inverse_kinematics(x0)
    W = mg.fk_linear_map(b.model, x0)
    h = 1e-6
    Wfd = np.column_stack([(b.model.forward_kinematics(q0 + h * e, x0) - b.model.forward_kinematics(q0 - h * e, x0))
                           / (2 * h) for e in np.eye(q0.size)])
    assert np.allclose(W, Wfd, rtol=0, atol=1e-7 * np.abs(W).max())
    assert np.allclose(W @ b.model.inverse_jacobian(x0), np.eye(3), atol=1e-12)


@pytest.mark.parametrize("scenario", ["r4-30g", "par2-20g"])
def test_linear_plant_matches_the_elastic_plant(scenario):
    """Torque pulses on the nonlinear elastic plant (exact encoders read from its state) against the
    discrete plant with its delay and current loop: within 2 % (the linearisation leaves out gravity's
    stiffness and the velocity terms)."""
    b = P.build(_before(scenario))
    rob = b.true_robot.with_params(dry_friction=0.0)
    x0 = smg.nominal_pose(b)
    res = b.resolved
    if b.family == "five_bar":
        plant = ElasticPar2Plant(rob, b.Ts, 8, res.actuator, res.encoder, 0, ElasticParams())
        plant.reset(b.model.inverse_kinematics(x0))
        sl = slice(4, 6)
    else:
        plant = ElasticDeltaPlant(rob, b.Ts, 8, res.actuator, res.encoder, 0, ElasticParams())
        plant.reset_cartesian(x0)
        sl = slice(6, 6 + rob.n_joints)
    n = sl.stop - sl.start
    hold = plant.drives._queue[0].copy()
    th0 = plant.y[sl].copy()
    N = int(0.05 / b.Ts)
    dU = np.zeros((N, n))
    dU[5:8, 0] = 1.0
    dU[20:23, -1] = -0.5
    TH = []
    for k in range(N):
        TH.append(plant.y[sl] - th0)
        plant.step(hold + dU[k])
    tr = ElasticParams().resolve(rob)
    A, B, C, D, _ = mg.plant_continuous(rob, x0, tr, res.actuator.current_loop_time_constant, "moving")
    loop = smg.build_loop(b, res.controllers[0], x0, "elastic")
    lin = _lsim(dataclasses.replace(loop, plant=mg._zoh(A, B, C, D, b.Ts)).plant_with_delay(), dU)
    assert np.abs(np.array(TH) - lin).max() <= 0.02 * np.abs(lin).max()


def _hold_run(b, rc, gains, T):
    """The nonlinear closed loop holding the nominal pose (elastic plant, no dry friction, 2^40-count
    encoders so that quantisation does not mask a slow instability), a kick on encoder 1 at period 10:
    max |theta_k+1 - theta_k| in five consecutive windows."""
    rob = b.true_robot.with_params(dry_friction=0.0)
    x0 = smg.nominal_pose(b)
    res = b.resolved
    plant = ElasticPar2Plant(rob, b.Ts, 4, res.actuator, EncoderParams(counts_per_rev=2**40), 0, ElasticParams())
    q0, ref = _ref(b, x0)
    plant.reset(q0)
    obs = P.make_observer(b, rc)
    ctl = P.make_controller(b, rc, gains)
    obs.reset(plant.measure().copy(), None)
    ctl.reset()
    th = []
    for k in range(int(T / b.Ts)):
        qm = plant.measure().copy()
        if k == 10:
            qm[0] += 1e-5
        assert plant.step(ctl.step(qm, obs.update(qm), ref).copy()) == 0
        th.append(plant.y[4:6].copy())
    d = np.abs(np.diff(np.array(th), axis=0)).max(axis=1)
    m = d.size // 5
    return np.array([d[i * m:(i + 1) * m].max() for i in range(5)]), m


def test_nonlinear_closed_loop_grows_at_the_linear_loops_rate(par2):
    """PAR2's PD with the stiff rigid-era gains (2500 / 50) on the elastic robot of the chosen parts (the
    plant _hold_run builds): the linear loop is slightly unstable (spectral radius ~1.0035); the nonlinear
    closed loop's oscillation grows by rho^m per window of m periods, within 15 %. With the proposed gains
    (margins met) it decays instead."""
    rc = _rc(par2, "pd")
    stiff = dataclasses.replace(rc.gains, **PAR2_STIFF["pd"])
    loop = smg.build_loop(par2, rc, smg.nominal_pose(par2), "elastic", stiff, _nominal(par2))
    rho = mg.closed_loop_stability(loop)["spectral_radius"]
    assert 1.001 < rho < 1.02
    amp, m = _hold_run(par2, rc, stiff, 1.0)
    growth = amp[2:] / amp[1:-1]
    assert np.all(np.abs(np.log(growth) / np.log(rho ** m) - 1.0) < 0.15), (growth, rho ** m)
    g = dataclasses.replace(rc.gains, **smg.PROPOSED_GAINS["par2-20g"]["pd"])
    amp, _ = _hold_run(par2, rc, g, 0.5)
    assert amp[-1] < 1e-3 * amp[0]


# ---------------------------------------------------------------------------------------------
# The margins against independent checks
# ---------------------------------------------------------------------------------------------


def _critical_scale(loop, channel, g0, up=True):
    """The channel gain multiplier where the closed loop becomes unstable, from g0 (stable) upwards
    (or downwards), by stepping 2 % and bisection on the spectral radius."""
    def rho(g):
        s = np.ones(loop.n)
        s[channel] = g
        return mg.closed_loop_stability(loop, s)["spectral_radius"]

    lo = g0
    step = 1.02 if up else 1 / 1.02
    hi = lo * step
    while rho(hi) < 1.0:
        lo, hi = hi, hi * step
        assert 1e-3 < hi < 1e3
    for _ in range(40):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if rho(mid) < 1.0 else (lo, mid)
    return math.sqrt(lo * hi)


@pytest.mark.parametrize("case", ["r4-rigid", "r4-elastic-proposed", "par2-rigid-pd", "par2-elastic-dual_mode"])
def test_gain_margin_is_where_the_closed_loop_eigenvalues_cross_the_unit_circle(case, r4, par2):
    """Multiplying one channel's controller output by 10^(GM/20) puts a closed-loop eigenvalue on the
    unit circle (the eigenvalue search and the frequency-response margin agree within 2 %); the same
    for the downward gain margin where there is one."""
    if case.startswith("r4"):
        rc = _rc(r4, "dual_space_ff_not_retuned")
        g = dataclasses.replace(rc.gains, **R4_PROPOSED) if "proposed" in case else None
        loop = smg.build_loop(r4, rc, np.array([0.06, -0.04, -0.55]), case.split("-")[1], g)
    elif case == "par2-rigid-pd":
        loop = smg.build_loop(par2, _rc(par2, "pd"), smg.nominal_pose(par2), "rigid")
    else:
        rc = _rc(par2, "dual_mode")
        g = dataclasses.replace(rc.gains, **smg.PROPOSED_GAINS["par2-20g"]["dual_mode"])
        loop = smg.build_loop(par2, rc, smg.nominal_pose(par2), "elastic", g)
    assert mg.closed_loop_stability(loop)["stable"]
    ch = mg.channel_margins(loop)[0]
    gm = 10 ** (ch["gm_db"] / 20)
    assert _critical_scale(loop, 0, 1.0) == pytest.approx(gm, rel=0.02)
    if math.isfinite(ch["gm_lower_db"]):
        assert _critical_scale(loop, 0, 1.0, up=False) == pytest.approx(10 ** (ch["gm_lower_db"] / 20), rel=0.02)


def test_an_added_delay_takes_w_c_times_the_delay_off_the_phase_margin(par2):
    """One more period of delay in channel 0 turns L_0 by -w Ts: its crossover stays, its phase margin
    falls by w_c Ts (in degrees) and its delay margin by Ts. Also: python-control's stability_margins
    on the same frequency response finds the same crossovers."""
    loop = smg.build_loop(par2, _rc(par2, "pd"), smg.nominal_pose(par2), "rigid")
    a = mg.channel_margins(loop)[0]
    b = mg.channel_margins(loop.with_extra_delay(0, 1))[0]
    assert b["w_pm"] == pytest.approx(a["w_pm"], rel=1e-6)
    assert a["pm_deg"] - b["pm_deg"] == pytest.approx(math.degrees(a["w_pm"] * loop.Ts), abs=1e-5)
    assert a["delay_margin_s"] - b["delay_margin_s"] == pytest.approx(loop.Ts, rel=1e-5)
    c = mg.channel_margins(loop, method="control")[0]
    for k in ("gm_db", "pm_deg", "w_pm", "w_gm"):
        assert c[k] == pytest.approx(a[k], rel=1e-3)


def test_disk_margins_are_within_the_classical_ones(r4, par2):
    """A disk margin is a simultaneous gain and phase change: per channel, disk GM <= classical GM
    (both ways) and disk PM <= PM; the multi-loop disk margin <= every channel's; python-control's
    disk_margins on the channel's loop as a StateSpace gives the same alpha."""
    import control

    loops = [smg.build_loop(r4, _rc(r4, "pd"), np.array([0.1, 0.0, -0.53]), "rigid"),
             smg.build_loop(r4, _rc(r4, "dual_space_ff_not_retuned"), smg.nominal_pose(r4), "elastic",
                           dataclasses.replace(_rc(r4, "dual_space_ff_not_retuned").gains, **R4_PROPOSED)),
             smg.build_loop(par2, _rc(par2, "dual_mode"), smg.nominal_pose(par2), "rigid")]
    for loop in loops:
        m = mg.loop_margins(loop)
        for c in m["channels"]:
            assert c["disk_gm_db"] <= c["gm_db"] + 1e-9
            assert c["disk_gm_db"] <= -c["gm_lower_db"] + 1e-9
            assert c["disk_pm_deg"] <= c["pm_deg"] + 1e-9
            assert m["mimo_disk"]["alpha"] <= c["disk_alpha"] * (1 + 1e-6)
        assert m["mimo_disk"]["alpha_unstructured"] <= m["mimo_disk"]["alpha"] * (1 + 1e-9)
    loop = loops[2]
    w = mg.frequency_grid(loop)
    alpha, _, _ = control.disk_margins(loop.siso_loop(1), w)
    assert alpha == pytest.approx(mg.loop_margins(loop, w, mimo=False)["channels"][1]["disk_alpha"], rel=1e-3)
    assert mg.disk_to_margins(alpha)[1] == pytest.approx(math.degrees(2 * math.atan(alpha / 2)))


def test_elastic_margins_are_smaller_for_the_same_gains(r4, par2):
    """The transmission of the chosen parts costs margin: with the same gains (the proposed ones, and the
    stiff rigid-era ones), the elastic loop is unstable or has less gain and disk margin than the rigid one
    (and no more phase margin)."""
    cases = [(r4, "dual_space_ff_not_retuned", R4_PROPOSED), (r4, "dual_space_ff_not_retuned", R4_STIFF_PID),
             (par2, "pd", smg.PROPOSED_GAINS["par2-20g"]["pd"]), (par2, "pd", PAR2_STIFF["pd"])]
    for b, name, gains in cases:
        rc = _rc(b, name)
        g = dataclasses.replace(rc.gains, **gains)
        x = smg.nominal_pose(b)
        rig = mg.loop_margins(smg.build_loop(b, rc, x, "rigid", g), mimo=False)
        ela = mg.loop_margins(smg.build_loop(b, rc, x, "elastic", g, _nominal(b)), mimo=False)
        assert rig["stable"]
        if ela["stable"]:
            for k in ("gm_db", "disk_alpha"):
                assert ela["min"][k] < rig["min"][k], (name, k)
            # a crossover well below the transmission's modes keeps its phase: no more than 0.1 deg better
            assert ela["min"]["pm_deg"] < rig["min"]["pm_deg"] + 0.1
        else:
            assert gains in (R4_STIFF_PID, PAR2_STIFF["pd"])  # the stiff gains


# ---------------------------------------------------------------------------------------------
# Scenarios, the check for tune, and the proposed gains
# ---------------------------------------------------------------------------------------------


def test_scenario_margins_are_json_and_margins_ok_reads_them(par2):
    """The PAR2 controllers' margins on both robots: plain JSON (no NaN or inf); the rigid PD meets the
    requirements at its nominal pose, and not a gain margin asked above the one it has; the scenario's gains
    meet them on its elastic robot (the calibrated transmission: the scenario's [plant.params]); the stiff
    rigid-era gains on the elastic robot of the chosen parts are unstable (PD) and refused."""
    rig = smg.scenario_margins(par2, "rigid", poses="nominal", controllers=("pd",))
    ela = smg.scenario_margins(par2, "elastic", poses="nominal")
    stiff = smg.scenario_margins(par2, "elastic", poses="nominal", gains=PAR2_STIFF, elastic=ElasticParams())
    for r in (rig, ela, stiff):
        json.dumps(r, allow_nan=False)
    assert mg.margins_ok(rig)
    assert mg.margins_ok(rig["controllers"]["pd"]["poses"]["nominal"])
    gm = rig["controllers"]["pd"]["poses"]["nominal"]["min"]["gm_db"]
    assert mg.margins_ok(rig, gm_db=gm - 0.1) and not mg.margins_ok(rig, gm_db=gm + 0.1)
    assert mg.margins_ok(ela)
    assert not stiff["controllers"]["pd"]["poses"]["nominal"]["stable"]
    assert not mg.margins_ok(stiff) and not mg.margins_ok(stiff["controllers"]["dual_mode"])
    calibrated = ElasticParams(**par2.scenario.plant.params).resolve(par2.true_robot)
    assert ela["transmission"]["stiffness"] == pytest.approx(calibrated.stiffness)
    assert ela["transmission"]["damping"] == pytest.approx(calibrated.damping)
    assert stiff["transmission"]["stiffness"] == pytest.approx(ElasticParams().resolve(par2.true_robot).stiffness)


@pytest.mark.slow(reason="about 7 s on the 2-core machine")
@pytest.mark.parametrize("scenario", ["r4-30g", "par2-20g"])
def test_proposed_gains_meet_the_margins_at_the_nominal_and_worst_poses(scenario):
    """PROPOSED_GAINS (made by propose_gains) are stable with >= 6 dB and >= 30 deg, loop-at-a-time in
    every channel, at the nominal pose and at the worst pose of the grid (R4: its 2 x 2 x 2 corners, to
    keep the test short; docs/margins.md has the full 3 x 3 x 3 grid), on the elastic robot of the chosen
    parts (what they were made on, not the scenario's calibrated transmission). Every controller of the
    scenario has proposed gains (PROPOSED_GAINS may also name controllers the scenario no longer has)."""
    b = P.build(Scenario.builtin(scenario))
    names = {c.name for c in b.resolved.controllers}
    assert names <= set(smg.PROPOSED_GAINS[scenario])
    grid = smg.pose_grid(b, n=2) if b.family == "delta" else None
    seen = []
    for name, changes in smg.PROPOSED_GAINS[scenario].items():
        if name not in names:
            continue
        rc = _rc(b, name)
        if (rc.kind.kind, changes) in seen:  # the same feedback as a controller already checked
            continue
        seen.append((rc.kind.kind, changes))
        ep = rc.estimator_params
        if "velocity_cutoff_hz" in changes:
            changes = dict(changes)
            ep = dataclasses.replace(ep, velocity_cutoff_hz=changes.pop("velocity_cutoff_hz"))
        r = smg.controller_margins(b, rc, "elastic", gains=changes, estimator_params=ep, mimo=False, grid=grid,
                                   transmission=_nominal(b))
        assert mg.margins_ok(r), (name, r["poses"]["worst"]["min"])


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_propose_gains_finds_the_largest_bandwidth_with_margins(par2):
    """The search's answer meets the margins and 3 % more bandwidth does not (on its poses), on the elastic
    robot of the chosen parts (where the scenario's gains, made for the calibrated one, are above it)."""
    X = smg.pose_grid(par2, n=2)
    r = smg.propose_gains(par2, "pd", grid=X, n_scan=10, w_range=(0.2, 1.0), rtol=0.005, elastic=ElasticParams())
    rc = _rc(par2, "pd")
    assert r["ratio"] < 1.0 and mg.margins_ok(r["margins"])
    design = mg.design_of("pd", rc.gains)
    g_more = mg.gains_at_bandwidth("pd", rc.gains, 1.03 * r["w_rad_s"], design)
    worse = [mg.margin_score(mg.loop_margins(smg.build_loop(par2, rc, x, "elastic", g_more, _nominal(par2)), mimo=False))
             for x in [smg.nominal_pose(par2), *X]]
    assert min(worse) < 1.0
    assert r["gains"]["kp"] == pytest.approx(design["inertia"] * r["w_rad_s"] ** 2)
