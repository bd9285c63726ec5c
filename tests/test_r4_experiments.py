"""The R4 and Delta experiments: the paper's comparisons (Tables IV-V, Figs 18-19) on the simulated robots."""

import numpy as np
import pytest

import pkmlab
from pkmlab.experiments import delta_family as D
from pkmlab.experiments.comparison import by_role

LIMIT = 127.0


def _run(name, sets=()):
    """A built-in scenario through the pipeline, keyed by the paper's roles (dual_space_ff is the
    feedforward compared with the paper's: tuned in r4-20g-payload, not retuned in r4-30g)."""
    from pkmlab.scenarios import Scenario

    return by_role(pkmlab.run(Scenario.builtin(name).override(list(sets))))[0]


@pytest.fixture(scope="module")
def scen_a():
    return _run("r4-20g-payload")


@pytest.fixture(scope="module")
def scen_b(scen_a):
    return _run("r4-30g")  # takes the K_ffc tuned in scen_a's run (kept by the pipeline), not retuned


def _rmse(res, name):
    return res["metrics"][name]["rmse_mm"]


# achieved / requested peak acceleration: the feedforward tracks it within 3 %; the adaptive's
# fast estimates add up to ~2 G of ripple (within 10 %); the joint PD overshoots
ACC_TOL = {"pd": 0.2, "dual_space_adaptive": 0.1}


def test_references_reach_the_requested_acceleration(scen_a, scen_b):
    assert scen_a["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(20.0, rel=1e-3)
    assert scen_b["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(30.0, rel=1e-3)
    for res in (scen_a, scen_b):
        for name, m in res["metrics"].items():
            assert m["result"] == "ok", name
            assert m["peak_acceleration_g"] == pytest.approx(res["reference_info"]["peak_acceleration_g_on_samples"],
                                                             rel=ACC_TOL.get(name, 0.03)), name


def test_torques_far_from_the_limit_at_20_30_g(scen_a, scen_b):
    """Figs 14 and 17: about 20-40 N.m, far from 127 N.m."""
    for res in (scen_a, scen_b):
        for name, m in res["metrics"].items():
            assert not m["saturated"] and m["torque_peak_nm"] < 0.5 * LIMIT, name


def test_kffc_sweep_finds_the_plants_effective_mass(scen_a, scen_b):
    """The feedforward's best K_ffc is the mass the plant really moves (thin-rod forearms make it ~0.07 kg
    less than M_tot), with and without payload; the two differ by the payload (paper: 0.825 vs 0.625)."""
    for res in (scen_a, scen_b):
        assert res["k_ffc_tuned"] == pytest.approx(res["truth"]["m_tot_effective_kg"], rel=0.03)
    assert scen_a["k_ffc_tuned"] - scen_b["k_ffc_tuned"] == pytest.approx(0.2, abs=0.02)
    rows = scen_a["kffc_sweep"]
    best = min(r["rmse_mm"] for r in rows)
    assert max(r["rmse_mm"] for r in rows) > 2 * best  # the sweep is not flat: the gain matters


def test_table_iv_adaptive_loses_nothing_against_the_tuned_feedforward(scen_a):
    assert _rmse(scen_a, "dual_space_adaptive") <= 1.1 * _rmse(scen_a, "dual_space_ff")


def test_table_v_not_retuning_costs_the_feedforward_and_not_the_adaptive(scen_b):
    ff, ff_re, ad = (_rmse(scen_b, n) for n in ("dual_space_ff", "dual_space_ff_retuned", "dual_space_adaptive"))
    assert ff >= 1.2 * ff_re  # the cost of not retuning
    assert ad <= 0.8 * ff  # paper: 1.4 vs 2.4 mm
    assert ad <= 1.1 * ff_re  # the adaptive stays within 10 % of the retuned feedforward


def _last_cycle_mass_estimate(exp, res, log):
    """M_hat over the last cycle of the run (the estimate swings within each move: its mean is what converges)."""
    ref = res["reference"]
    t0 = exp.settle_time + res["cycle"].cycle_time * (exp.n_cycles - 1)
    return log.internals["theta_hat"][:log.n_steps][ref.t[:log.n_steps] >= t0, 0]


def test_adaptive_estimate_of_the_moving_mass(scen_a, scen_b):
    """M_hat converges to the plant's effective moving mass, and is not merely pinned at a bound near it: at 30 G
    the effective mass (~0.56 kg) is only ~0.03 kg above the lower bound 0.525 kg, and the estimate touches the
    bound on the low swings of a move (its final sample may sit there), so the last sample cannot tell the two
    apart. Over the last cycle: the mean estimate is within 7 % of the effective mass and at least 0.02 kg inside
    both bounds, the estimate sits at a bound less than a third of the time, and the same holds when the
    adaptation starts from either bound instead of the middle."""
    for exp, res in ((D.r4_20g_payload(), scen_a), (D.r4_30g(), scen_b)):
        m = res["metrics"]["dual_space_adaptive"]
        m_eff = res["truth"]["m_tot_effective_kg"]
        a, b = exp.adaptive.m_tot_bounds
        lo, hi = exp.adaptive.i_tot_bounds
        assert lo - 1e-4 <= m["i_tot_hat_kgm2"] <= hi + 1e-4
        assert a - exp.adaptive.delta <= m["m_tot_hat_kg"] <= b + exp.adaptive.delta
        i_mid = 0.5 * (lo + hi)
        logs = {"middle": res["logs"]["dual_space_adaptive"]}
        for name, m0 in (("lower bound", a), ("upper bound", b)):
            logs[name] = exp.run_one("dual_space_adaptive", res["reference"], theta0=(m0, i_mid))
        for name, log in logs.items():
            assert log.ok, name
            est = _last_cycle_mass_estimate(exp, res, log)
            mean = float(np.mean(est))
            assert mean == pytest.approx(m_eff, rel=0.07), (exp.peak_acceleration_g, name)
            assert a + 0.02 < mean < b - 0.02, (exp.peak_acceleration_g, name)
            at_bound = np.mean((est <= a + 1e-3) | (est >= b - 1e-3))
            assert at_bound < 1 / 3, (exp.peak_acceleration_g, name, at_bound)


def test_dual_space_controllers_beat_the_joint_pd(scen_a, scen_b):
    for res in (scen_a, scen_b):
        assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")


def test_r4_100g_reaches_100_g_without_saturation():
    res = _run("r4-100g")
    m = res["metrics"]["dual_space_ff"]
    assert res["reference_info"]["z_range_m"][1] - res["reference_info"]["z_range_m"][0] == pytest.approx(0.10, rel=1e-3)
    assert m["result"] == "ok" and m["peak_acceleration_g"] >= 99.0
    assert not m["saturated"] and m["torque_peak_nm"] < LIMIT
    assert max(abs(v) for v in m["error_peaks_z_mm"]) < 5.0


def test_delta_adept_cycle_with_dual_space_controllers():
    res = _run("delta-adept")
    assert res["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(10.0, rel=1e-3)
    for name, m in res["metrics"].items():
        assert m["result"] == "ok" and not m["saturated"], name
    assert _rmse(res, "dual_space_ff") < 0.2 * _rmse(res, "pd")
    assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")
