"""The R4 and Delta experiments: the paper's comparisons (Tables IV-V, Figs 18-19) on the simulated robots.

The built-in R4 scenarios run the elastic robot (calibrated transmissions, ``[plant.params]``) with gains
that meet 6 dB / 30 deg on it, and the adaptive with the paper's gamma and lambda_0. Beside them, the
rigid twins (``pipeline.rigid_twin``) with the rigid-era gains and substeps of the experiment objects
(``studies/delta_family.py``: the 300 rad/s PID, the PD 3700 / 25, the adaptive's gamma 5 x the
paper's and lambda_0 = 1000 1/s), which make the stored reference runs: there the claims that are
properties of the rigid robot and of the algorithms (the K_ffc sweep finds the moving mass, the
adaptation converges to it, the torques of Figs 14 and 17) are checked, and Tables IV-V as the paper
states them on both robots; on the elastic robot what holds there, with tolerances from its physics.

Physics of the elastic robot used below: the encoders read the motors, which lead the plate by the
transmissions' twist, the force over the stiffness: in plate terms x_plate'' / omega_1^2 with omega_1 =
2 pi f_1, the plate's mode on its springs with the motors locked (``ElasticParams.first_mode_hz``). For
the encoders' FK to follow x_d at a frequency f below f_1 the plate has to move 1 / (1 - (f / f_1)^2)
times as far, so the force is that many times m_eff x_d''. The pick-and-place's reference acceleration
(moves of 0.2-0.28 m in 70-105 ms) has its power between a few Hz and ``_band_top_hz`` (~19 Hz at 20 G,
~22 Hz at 30 G).
"""

import dataclasses
import json
import math

import numpy as np
import pytest

import pkmlab
from pkmlab.studies import delta_family as D
from pkmlab.studies import pipeline as P
from pkmlab.analysis.comparison import by_role
from pkmlab.scenarios import Scenario

LIMIT = 127.0


def _by_role(result):
    """A result keyed by the paper's roles (dual_space_ff is the feedforward compared with the paper's:
    tuned in r4-20g-payload, not retuned in r4-30g)."""
    d = by_role(result)[0]
    d["scenario"] = result.scenario
    return d


def _run(name, sets=()):
    """A built-in scenario through the pipeline, keyed by the paper's roles."""
    return _by_role(pkmlab.run(Scenario.builtin(name).override(list(sets))))


def _rigid_era(sc: Scenario, exp: D.DeltaExperiment, not_retuned_kffc: float | None = None) -> Scenario:
    """``sc``'s rigid twin with the experiment object's gains (every gain the TOML writes, but a K_ffc
    that is a sweep's): the rigid robot and gains of the stored reference runs. ``not_retuned_kffc``:
    the not-retuned feedforward's K_ffc (the one tuned in r4-20g-payload with these gains)."""
    objs = {"dual_space_ff": exp.ff, "dual_space_adaptive": exp.adaptive, "pd": exp.pd}
    sets = []
    for c in sc.controllers:
        g = objs[c.kind]
        for key, v in c.gains.items():
            if isinstance(v, str) and v.startswith("@"):
                continue
            v = getattr(g, key)
            sets.append(f"controllers.{c.name}.gains.{key}={json.dumps(list(v) if isinstance(v, tuple) else v)}")
    if not_retuned_kffc is not None:
        sets += [f"controllers.dual_space_ff_not_retuned.gains.k_ffc={not_retuned_kffc!r}", 'comparison.change_from=""']
    sets.append(f"plant.substeps={exp.substeps}")
    # the rigid era's robot: the experiment object's friction, no cogging, no passive-joint friction (the
    # default robot since issue 17 has fitted ones)
    sets += ["robot.params.dry_friction=0.2", "robot.params.dry_friction_velocity=0.02", "plant.passive_friction={}",
             "plant.actuator.drive_errors={}"]
    twin = P.rigid_twin(sc).override(sets)
    assert twin.plant.model == "rigid"
    return twin


@pytest.fixture(scope="module")
def scen_a():
    return _run("r4-20g-payload")


@pytest.fixture(scope="module")
def scen_b(scen_a):
    return _run("r4-30g")  # takes the K_ffc tuned in scen_a's run (kept by the pipeline), not retuned


@pytest.fixture(scope="module")
def rigid_a():
    """r4-20g-payload's rigid twin with the rigid-era gains."""
    return _by_role(pkmlab.run(_rigid_era(Scenario.builtin("r4-20g-payload"), D.r4_20g_payload())))


@pytest.fixture(scope="module")
def rigid_b(rigid_a):
    """r4-30g's rigid twin with the rigid-era gains, not retuned: the K_ffc rigid_a's sweep tuned."""
    return _by_role(pkmlab.run(_rigid_era(Scenario.builtin("r4-30g"), D.r4_30g(), rigid_a["k_ffc_tuned"])))


def _rmse(res, name):
    return res["metrics"][name]["rmse_mm"]


def _f1(res) -> float:
    """[Hz] the elastic transmissions' first mode (motors locked) of the scenario's plant."""
    b = P.build(res["scenario"])
    return float(b.resolved.plant_params.resolve(b.true_robot).first_mode_hz)


def _band_top_hz(res, share: float = 0.1) -> float:
    """[Hz] the highest frequency at which the reference's plate acceleration (after the hold) has at least
    ``share`` of the power of its strongest line (Hann window)."""
    ref, t0 = res["reference"], res["scenario"].protocol.settle_time_s
    a = ref.xdd[ref.t >= t0]
    spec = np.sum(np.abs(np.fft.rfft(a * np.hanning(len(a))[:, None], axis=0)) ** 2, axis=1)
    f = np.fft.rfftfreq(len(a), ref.t[1] - ref.t[0])
    return float(f[spec >= share * spec[1:].max()].max())


def _amplification(res) -> float:
    """1 / (1 - (f / f_1)^2) at the top of the reference's band: how much more force than m_eff x_d'' the
    encoders' tracking takes on the elastic robot, at most (module docstring)."""
    return 1.0 / (1.0 - (_band_top_hz(res) / _f1(res)) ** 2)


# achieved / requested peak acceleration on the rigid robot: the feedforward tracks it within 3 %; the
# adaptive's fast estimates add up to ~2 G of ripple (within 10 %); the joint PD overshoots
ACC_TOL = {"pd": 0.2, "dual_space_adaptive": 0.1}
ELASTIC_ACC_MAX = 2.0
"""On the elastic robot the plate goes beyond the request: it moves 1 / (1 - (f / f_1)^2) times as far as
the reference at its frequencies f (module docstring), rings on the lightly damped mode, and under the PD
overshoots as on the rigid robot (1.1-1.2 x). The bound: the plate's mode as an oscillator driven by each
move's acceleration pulse peaks below twice the pulse's peak (the shock response of a rectangular pulse;
smoother pulses less)."""


@pytest.mark.slow(reason="about 4 s on the 2-core machine")
def test_references_reach_the_requested_acceleration(scen_a, scen_b, rigid_a, rigid_b):
    """The references reach 20 and 30 G (whatever the plant); the rigid robot's plate follows them within
    ACC_TOL; the elastic robot's plate (every run finished) reaches at least the request and at most
    ELASTIC_ACC_MAX times it."""
    for res, g in ((scen_a, 20.0), (scen_b, 30.0), (rigid_a, 20.0), (rigid_b, 30.0)):
        assert res["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(g, rel=1e-3)
    for res in (rigid_a, rigid_b):
        for name, m in res["metrics"].items():
            assert m["result"] == "ok", name
            assert m["peak_acceleration_g"] == pytest.approx(res["reference_info"]["peak_acceleration_g_on_samples"],
                                                             rel=ACC_TOL.get(name, 0.03)), name
    for res in (scen_a, scen_b):
        asked = res["reference_info"]["peak_acceleration_g_on_samples"]
        for name, m in res["metrics"].items():
            assert m["result"] == "ok", name
            assert asked <= m["peak_acceleration_g"] <= ELASTIC_ACC_MAX * asked, name


def test_torques_far_from_the_limit_at_20_30_g(scen_a, scen_b, rigid_a, rigid_b):
    """Figs 14 and 17: about 20-40 N.m, far from 127 N.m: on the rigid robot under half the limit. On the
    elastic robot no run saturates, and the torque peak stays within that budget scaled by how far the
    plate's peak acceleration exceeds the request (the motors drive the plate's inertia: torque ~ m x'')."""
    for res in (rigid_a, rigid_b):
        for name, m in res["metrics"].items():
            assert not m["saturated"] and m["torque_peak_nm"] < 0.5 * LIMIT, name
    for res in (scen_a, scen_b):
        asked = res["reference_info"]["peak_acceleration_g_on_samples"]
        for name, m in res["metrics"].items():
            overshoot = max(1.0, m["peak_acceleration_g"] / asked)
            assert not m["saturated"] and m["torque_peak_nm"] < 0.5 * LIMIT * overshoot, name


def test_kffc_sweep_finds_the_plants_effective_mass(scen_a, scen_b, rigid_a, rigid_b):
    """On the rigid robot the feedforward's best K_ffc is the mass the plant really moves (thin-rod forearms
    make it ~0.07 kg less than M_tot), with and without payload, and the two differ by the payload (paper:
    0.825 vs 0.625). On the elastic robot it is more: the force the encoders' tracking needs, more than the
    rigid robot's 3 % above m_eff and at most ``_amplification`` x m_eff (module docstring; the sweep's grid
    stops at 1 kg, the adaptive's upper bound); with the payload still more than without. r4-20g-payload's
    sweep has a minimum that matters (not flat) on both robots."""
    for res in (rigid_a, rigid_b):
        assert res["k_ffc_tuned"] == pytest.approx(res["truth"]["m_tot_effective_kg"], rel=0.03)
    assert rigid_a["k_ffc_tuned"] - rigid_b["k_ffc_tuned"] == pytest.approx(0.2, abs=0.02)
    for res in (scen_a, scen_b):
        ratio = res["k_ffc_tuned"] / res["truth"]["m_tot_effective_kg"]
        assert 1.03 < ratio <= _amplification(res), (res["scenario"].name, ratio, _amplification(res))
    assert scen_a["k_ffc_tuned"] > scen_b["k_ffc_tuned"]
    for res in (rigid_a, scen_a):
        rows = res["kffc_sweep"]
        best = min(r["rmse_mm"] for r in rows)
        assert max(r["rmse_mm"] for r in rows) > 2 * best  # the sweep is not flat: the gain matters


def _last_cycle(res, log):
    """theta_hat = (M_hat, I_hat) over the last cycle of the run (the estimate swings within each move:
    its mean is what converges)."""
    ref = res["reference"]
    t0 = res["scenario"].protocol.settle_time_s + res["cycle"].cycle_time * (res["cycle"].n_cycles - 1)
    return log.internals["theta_hat"][:log.n_steps][ref.t[:log.n_steps] >= t0]


def _swing_worst_ff(res, name="dual_space_adaptive"):
    """The feedforward's RMSE (the K_ffc sweep, interpolated) at the worst mass the adaptive's estimate
    passes through in the last cycle."""
    m_hat = _last_cycle(res, res["logs"][name])[:, 0]
    rows = res["kffc_sweep"]
    k, rmse = np.array([r["k_ffc_kg"] for r in rows]), np.array([r["rmse_mm"] for r in rows])
    span = np.linspace(m_hat.min(), m_hat.max(), 50)
    return float(np.max(np.interp(span, k, rmse)))


def test_table_iv_adaptive_loses_nothing_against_the_tuned_feedforward(scen_a, rigid_a):
    """Table IV (paper: adaptive 1.33 mm, tuned feedforward 1.7 mm): the adaptive is within 10 % of the
    tuned feedforward (or better), on the elastic robot with the scenario's gains and on the rigid robot
    with the rigid-era ones. (On the elastic robot with the zeta = 1 PID, 6171 / 51100 / 149, it was not:
    1.96 vs 1.71 mm; docs/prediction.md.) Also on the elastic robot: the adaptive's control law (18) is the
    feedforward's with K_ffc = M_hat, so it does no worse than the feedforward at the worst mass its
    estimate passes through in the last cycle (the K_ffc sweep read there)."""
    for res in (scen_a, rigid_a):
        assert _rmse(res, "dual_space_adaptive") <= 1.1 * _rmse(res, "dual_space_ff"), res["scenario"].name
    assert _rmse(scen_a, "dual_space_adaptive") <= _swing_worst_ff(scen_a)


def test_table_v_not_retuning_costs_the_feedforward_and_not_the_adaptive(scen_b, rigid_b):
    """Table V (paper: adaptive 1.4 vs not-retuned feedforward 2.4 mm), on the elastic robot with the
    scenario's gains and on the rigid robot with the rigid-era ones: not retuning costs the feedforward
    (the 0.2 kg of the payload it still assumes) and not the adaptive, which stays within 10 % of the
    retuned feedforward."""
    for res in (scen_b, rigid_b):
        ff, ff_re, ad = (_rmse(res, n) for n in ("dual_space_ff", "dual_space_ff_retuned", "dual_space_adaptive"))
        where = res["scenario"].name
        assert ff >= 1.2 * ff_re, where  # the cost of not retuning
        assert ad <= 0.8 * ff, where  # paper: 1.4 vs 2.4 mm
        assert ad <= 1.1 * ff_re, where  # the adaptive stays within 10 % of the retuned feedforward


def _estimates_from_the_bounds(res):
    """{start: theta_hat over the last cycle} for the run's adaptive started from the middle (the run's),
    the lower and the upper bound of M_tot (I_tot in the middle of its bounds)."""
    b = P.build(res["scenario"])
    rc = next(c for c in b.resolved.controllers if c.kind.kind == "dual_space_adaptive")
    (a, bb), (lo, hi) = rc.gains.m_tot_bounds, rc.gains.i_tot_bounds
    out = {"middle": res["logs"][rc.name]}
    for name, m0 in (("lower bound", a), ("upper bound", bb)):
        out[name] = P.closed_loop(b, rc, dataclasses.replace(rc.gains, theta0=(m0, 0.5 * (lo + hi))))
    for name, log in out.items():
        assert log.ok, name
    return rc.gains, {name: _last_cycle(res, log)[:, 0] for name, log in out.items()}


def test_adaptive_estimate_of_the_moving_mass(scen_a, scen_b, rigid_a, rigid_b):
    """Rigid robot, rigid-era gains: M_hat converges to the plant's effective moving mass, and is not merely
    pinned at a bound near it: at 30 G the effective mass (~0.56 kg) is only ~0.03 kg above the lower bound
    0.525 kg, and the estimate touches the bound on the low swings of a move (its final sample may sit
    there), so the last sample cannot tell the two apart. Over the last cycle: the mean estimate is within
    7 % of the effective mass and at least 0.02 kg inside both bounds, the estimate sits at a bound less
    than a third of the time, and the same holds when the adaptation starts from either bound instead of
    the middle.

    Elastic robot: the adaptation, like the K_ffc sweep, answers to the encoders' error, so M_hat converges
    to the mass the feedforward needs there (above m_eff, module docstring), not to m_eff: from each start
    its mean is more than 3 % above m_eff and nearer the tuned K_ffc than m_eff, inside the bounds, at a
    bound less than a third of the time."""
    for res in (rigid_a, rigid_b, scen_a, scen_b):
        m = res["metrics"]["dual_space_adaptive"]
        g, est = _estimates_from_the_bounds(res)
        a, b = g.m_tot_bounds
        lo, hi = g.i_tot_bounds
        assert lo - 1e-4 <= m["i_tot_hat_kgm2"] <= hi + 1e-4
        assert a - g.delta <= m["m_tot_hat_kg"] <= b + g.delta
        m_eff = res["truth"]["m_tot_effective_kg"]
        elastic = res["scenario"].plant.model == "elastic"
        where = (res["scenario"].name, res["scenario"].trajectory.peak_acceleration_g)
        for name, e in est.items():
            mean = float(np.mean(e))
            if elastic:
                assert mean > 1.03 * m_eff, (where, name, mean)
                assert abs(mean - res["k_ffc_tuned"]) < abs(mean - m_eff), (where, name, mean)
            else:
                assert mean == pytest.approx(m_eff, rel=0.07), (where, name)
                assert a + 0.02 < mean < b - 0.02, (where, name)
            assert a < mean < b, (where, name)
            at_bound = np.mean((e <= a + 1e-3) | (e >= b - 1e-3))
            assert at_bound < 1 / 3, (where, name, at_bound)


def test_dual_space_controllers_beat_the_joint_pd(scen_a, scen_b):
    for res in (scen_a, scen_b):
        assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_r4_100g_reaches_100_g_without_saturation():
    """Figs 18-19: the 127 N.m motors drive the plate to 100 G without saturating, elastic robot and its
    rigid twin. On the rigid twin the feedforward keeps the z error under 5 mm. On the elastic robot the
    plate lags the motors by the transmissions' twist, x_plate'' / omega_1^2 at most (module docstring):
    its true error is larger than the encoders' (at the 22 Hz carrier, below f_1, the plate swings with
    more amplitude than the motors) and at most the encoders' plus that twist."""
    sc = Scenario.builtin("r4-100g")
    for s in (sc, P.rigid_twin(sc)):
        res = _by_role(pkmlab.run(s))
        m = res["metrics"]["dual_space_ff"]
        assert res["reference_info"]["z_range_m"][1] - res["reference_info"]["z_range_m"][0] == pytest.approx(0.10, rel=1e-3)
        assert m["result"] == "ok" and m["peak_acceleration_g"] >= 99.0
        assert not m["saturated"] and m["torque_peak_nm"] < LIMIT
        z_enc, z_true = (max(abs(v) for v in m[k]) for k in ("error_peaks_z_mm", "error_peaks_z_true_mm"))
        if s.plant.model == "rigid":
            assert z_enc < 5.0
        else:
            twist_mm = 1e3 * m["peak_acceleration_g"] * 9.81 / (2 * math.pi * _f1(res)) ** 2
            assert z_enc < z_true <= z_enc + twist_mm, (z_enc, z_true, twist_mm)


def test_delta_adept_cycle_with_dual_space_controllers():
    res = _run("delta-adept")
    assert res["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(10.0, rel=1e-3)
    for name, m in res["metrics"].items():
        assert m["result"] == "ok" and not m["saturated"], name
    assert _rmse(res, "dual_space_ff") < 0.2 * _rmse(res, "pd")
    assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")
