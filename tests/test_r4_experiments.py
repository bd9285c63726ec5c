"""The R4 and Delta experiments: the paper's comparisons (Tables IV-V, Figs 18-19) on the simulated robots."""

import pytest

from pkmlab.experiments import delta_family as D

LIMIT = 127.0


@pytest.fixture(scope="module")
def scen_a():
    return D.run_pick_and_place(D.r4_20g_payload())


@pytest.fixture(scope="module")
def scen_b(scen_a):
    return D.run_pick_and_place(D.r4_30g(), k_ffc_not_retuned=scen_a["k_ffc_tuned"])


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


def test_adaptive_estimate_of_the_moving_mass(scen_a, scen_b):
    for res in (scen_a, scen_b):
        m = res["metrics"]["dual_space_adaptive"]
        assert m["m_tot_hat_kg"] == pytest.approx(res["truth"]["m_tot_effective_kg"], rel=0.10)
        lo, hi = D.r4_20g_payload().adaptive.i_tot_bounds
        assert lo - 1e-4 <= m["i_tot_hat_kgm2"] <= hi + 1e-4


def test_dual_space_controllers_beat_the_joint_pd(scen_a, scen_b):
    for res in (scen_a, scen_b):
        assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")


def test_r4_100g_reaches_100_g_without_saturation():
    res = D.run_single(D.r4_100g(), ("dual_space_ff",))
    m = res["metrics"]["dual_space_ff"]
    assert res["reference_info"]["z_range_m"][1] - res["reference_info"]["z_range_m"][0] == pytest.approx(0.10, rel=1e-3)
    assert m["result"] == "ok" and m["peak_acceleration_g"] >= 99.0
    assert not m["saturated"] and m["torque_peak_nm"] < LIMIT
    assert max(abs(v) for v in m["error_peaks_z_mm"]) < 5.0


def test_delta_adept_cycle_with_dual_space_controllers():
    exp = D.delta_adept()
    res = D.run_single(exp, ("dual_space_ff", "dual_space_adaptive", "pd"))
    assert res["reference_info"]["peak_acceleration_g_on_samples"] == pytest.approx(10.0, rel=1e-3)
    for name, m in res["metrics"].items():
        assert m["result"] == "ok" and not m["saturated"], name
    assert _rmse(res, "dual_space_ff") < 0.2 * _rmse(res, "pd")
    assert _rmse(res, "dual_space_adaptive") < 0.2 * _rmse(res, "pd")
