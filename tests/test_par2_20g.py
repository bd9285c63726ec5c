"""par2-20g: the paper's comparison (Table III) and the chosen parameters against what the paper gives."""

import json
from types import SimpleNamespace

import numpy as np
import pytest

import pkmlab
from pkmlab.studies import pipeline as P
from pkmlab.analysis.metrics import joint_metrics
from pkmlab.robots import Par2
from pkmlab.scenarios import Scenario


@pytest.fixture(scope="module")
def result():
    """The built-in par2-20g through the pipeline, its estimator study at three resolutions."""
    sc = Scenario.builtin("par2-20g").override(["steps.estimators.params.encoder_bits=[10, 17, 20]"])
    r = pkmlab.run(sc)
    res = {"reference_info": r.reference_info, "reference": r.reference, "metrics": r.metrics,
           "estimator_study": r.steps["estimators"]["rows"]}
    return SimpleNamespace(actuator=r.resolved.actuator), res


def test_chosen_geometry_swings_joints_over_20_to_60_deg(result):
    _, res = result
    lo, hi = res["reference_info"]["joint_swing_deg"]
    assert 17 < lo < 25 and 55 < hi < 63


def test_20g_needs_torques_under_the_limit_with_margin(result):
    exp, res = result
    ref, r = res["reference"], Par2()
    tau = np.array([r.inverse_dynamics(ref.q[k], ref.qd[k], ref.qdd[k]) for k in range(0, len(ref), 5)])
    assert 100 < np.max(np.abs(tau)) < 0.8 * exp.actuator.torque_limit


def test_dual_mode_beats_pd_as_in_table_iii(result):
    exp, res = result
    pd, dm = res["metrics"]["pd"], res["metrics"]["dual_mode"]
    width = lambda r: r[1] - r[0]  # noqa: E731
    assert width(dm["stop_point_errors_deg"]) <= 0.5 * width(pd["stop_point_errors_deg"])
    assert max(map(abs, dm["error_peaks_deg"])) < max(map(abs, pd["error_peaks_deg"]))
    for m in (pd, dm):
        assert m["result"] == "ok"
        assert not m["saturated"] and m["torque_peak_nm"] < exp.actuator.torque_limit


def _rigid_era_twin() -> Scenario:
    """par2-20g's rigid twin with the rigid-era gains of the experiment object (``Par2Experiment``: PD
    2500 / 50, Dual Mode lambda = K = 50, its substeps; what makes the stored reference runs), without the
    study."""
    from pkmlab.studies.par2_20g import Par2Experiment

    exp = Par2Experiment()
    from pkmlab.analysis.inference import variant_assignments

    before = variant_assignments("par2-zeta-0.033", "par2-20g")  # the rigid era's robot parameters
    sc = P.rigid_twin(Scenario.builtin("par2-20g").override(before + ["steps=[]"]))
    sets = [f"controllers.{c.name}.gains.{k}={json.dumps(list(v) if isinstance(v, tuple) else v)}"
            for c in sc.controllers for k in c.gains for v in [getattr(getattr(exp, c.name), k)]]
    return sc.override(sets + [f"plant.substeps={exp.substeps}"])


def test_plate_reaches_20g_within_2_percent_under_dual_mode():
    """Rigid robot, rigid-era gains (w = 100 rad/s): the Dual Mode's plate reaches the 20 G asked within 2 %.
    The scenario's elastic robot with its gains (w = 44.5 rad/s, to meet the margins): within 5 % = those 2 %
    plus what the transmissions add: the encoders read the motors, which lead the arms by the springs' twist,
    so following the reference at the encoders moves the plate 1 / (1 - (f / f_1)^2) times as far at each
    frequency f of the reference's acceleration (8.5 Hz its power-weighted mean, 15 Hz the top of its band),
    with f_1 = 86.7 Hz at most 1.03 x; and the plate does not fall short of the request."""
    from pkmlab.analysis.inference import variant_assignments

    rigid = pkmlab.run(_rigid_era_twin())
    assert rigid.scenario.plant.model == "rigid"
    assert rigid.metrics["dual_mode"]["peak_acceleration_g"] == pytest.approx(20.0, rel=0.02)
    # the elastic robot of the chosen parts (before issue 17's fit: the default since overshoots by 13 %,
    # a held-out item it misses, docs/prediction.md §8.3)
    before = pkmlab.run(Scenario.builtin("par2-20g").override(variant_assignments("par2-zeta-0.033", "par2-20g")
                                                             + ["steps=[]"]))
    assert 0.98 * 20.0 <= before.metrics["dual_mode"]["peak_acceleration_g"] <= 1.05 * 20.0


def test_estimator_study_covers_both_estimators(result):
    _, res = result
    rows = res["estimator_study"]
    assert {r["estimator"] for r in rows} == {"hgo", "backward_difference"}
    lo = {r["estimator"]: r["velocity_rms_error"] for r in rows if r["counts_per_rev"] == 2**10}
    hi = {r["estimator"]: r["velocity_rms_error"] for r in rows if r["counts_per_rev"] == 2**20}
    # coarse encoder: the differentiator amplifies the quantisation; fine encoder: the HGO's lag dominates
    assert lo["hgo"] < lo["backward_difference"]
    assert hi["backward_difference"] < hi["hgo"]


def test_metrics_definition():
    class L:  # a two-sample log
        n_steps = 2
        q_ref = np.zeros((2, 2))
        q_meas = np.radians([[1.0, -2.0], [0.5, 0.0]])
        tau_applied = np.array([[10.0, -20.0], [0.0, 0.0]])
        tau_cmd = tau_applied
        xdd_true = np.array([[9.81, 0.0], [0.0, 0.0]])
        saturated = False
        result = "ok"

    m = joint_metrics(L(), np.array([False, True]), 500.0)
    assert m["error_peaks_deg"] == pytest.approx([-1.0, 2.0])
    assert m["stop_point_errors_deg"] == pytest.approx([-0.5, 0.0])
    assert m["torque_peak_nm"] == 20.0 and m["peak_acceleration_g"] == pytest.approx(1.0)
