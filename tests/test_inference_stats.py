"""What a fit is worth (issue 17, item 4): the linearised intervals are ordinary least squares' on a
linear model, the PRESS leave-one-out residuals are the refits' without each item, the Sobol indices
of an additive model are its variance shares; the protocol chooses by held-out loss and a refit from a
perturbed start lands inside the reported interval."""

import math

import numpy as np
import pytest

from pkmlab.analysis import inference as I
from pkmlab.analysis import inference_stats as ST
from pkmlab.analysis.evidence import load_evidence

EV = load_evidence("r4")
TRAIN = [i.id for i in EV.split("train")]
H = I.Hypothesis("lin", "r4", "", (I.Unknown("a", "plant.params.a", 0.0, 2.0, log=False),
                                   I.Unknown("b", "plant.params.b", 1.0, 100.0)))
RNG = np.random.default_rng(3)
A = RNG.normal(size=(len(TRAIN), 2))
C = -A @ np.array([0.4, 0.6]) + RNG.normal(scale=0.1, size=len(TRAIN))  # optimum near (0.4, 0.6)


def _record(values):
    """Residuals exactly linear in the unit box: r = A u + c."""
    u = np.array([x.unit_of(values[x.name]) for x in H.unknowns])
    r = A @ u + C
    items = [{"id": i, "split": "train", "residual": float(ri), "predicted": float(math.exp(ri))} for i, ri in zip(TRAIN, r)]
    return {"values": values, "items": items, "train_loss": float(np.mean(r * r))}


def _best():
    u, *_ = np.linalg.lstsq(A, -C, rcond=None)
    assert np.all((0 < u) & (u < 1))  # the toy's optimum is inside the box
    return u, _record(H.values(u))


def test_linearised_intervals_are_ordinary_least_squares():
    u, best = _best()
    jac = ST.jacobian(H, best, _record)
    assert np.allclose(jac["J"], A, atol=1e-9)
    r = A @ u + C
    s2 = r @ r / (len(r) - 2)
    sd = np.sqrt(np.diag(s2 * np.linalg.inv(A.T @ A)))
    iv = ST.intervals(H, jac)
    a = iv[0]  # linear scale: value = 2 u
    assert a["value"] == pytest.approx(2 * u[0])
    assert a["lo"] == pytest.approx(2 * max(u[0] - ST.Z95 * sd[0], 0.0))
    assert a["hi"] == pytest.approx(2 * min(u[0] + ST.Z95 * sd[0], 1.0))
    b = iv[1]  # log scale: an asymmetric interval about the value
    assert b["lo"] < b["value"] < b["hi"] and b["value"] / b["lo"] == pytest.approx(b["hi"] / b["value"], rel=1e-9) \
        or b["lo"] == 1.0 or b["hi"] == 100.0


def test_an_unknown_no_item_sees_is_not_identified():
    def flat_b(values):
        rec = _record(values)
        u = H.unknowns[0].unit_of(values["a"])
        for k, it in enumerate(rec["items"]):
            it["residual"] = float(A[k, 0] * u + C[k])  # b does not enter
        return rec

    u, _ = _best()
    iv = ST.intervals(H, ST.jacobian(H, flat_b(H.values(u)), flat_b))
    assert iv[1]["identified"] is False and (iv[1]["lo"], iv[1]["hi"]) == (1.0, 100.0)
    assert iv[0]["identified"] is True


def test_press_residuals_are_the_refits_without_each_item():
    u, best = _best()
    loo = ST.leave_one_out(ST.jacobian(H, best, _record), EV)
    for i, row in enumerate(loo):
        keep = np.arange(len(TRAIN)) != i
        ui, *_ = np.linalg.lstsq(A[keep], -C[keep], rcond=None)
        assert row["left_out_residual"] == pytest.approx(A[i] @ ui + C[i], abs=1e-9)
        if EV[row["id"]].compare == "ratio_within":
            assert row["left_out"] == pytest.approx(EV[row["id"]].paper * math.exp(A[i] @ ui + C[i]))


def test_sobol_indices_of_an_additive_model_are_its_variance_shares():
    X = ST.sobol_samples(H, 256, seed=1)
    assert X.shape == (256 * 4, 2)
    recs = [{"items": [{"id": "x", "split": "train", "loss": 2.0 * x[0] + 0.5 * x[1], "holds": True},
                       {"id": "flat", "split": "train", "loss": 0.0, "holds": True}]} for x in X]
    row, flat = ST.sobol_indices(H, recs)
    share_a = 4.0 / 4.25  # var(2 u) / (var(2 u) + var(u / 2)), u uniform
    assert row["S1"]["a"][0] == pytest.approx(share_a, abs=0.05)
    assert row["ST"]["b"][0] == pytest.approx(1 - share_a, abs=0.03)
    assert flat["S1"] is None and row["failed"] == 0  # a loss no unknown moves: no indices
    recs[3]["items"][0].update(loss=I.UNMEASURED_LOSS, holds=None)  # a candidate that could not measure it
    again = ST.sobol_indices(H, recs)[0]
    assert again["failed"] == 1 and again["S1"] is not None


def _toy_run(values):
    """Synthetic metrics of every R4 scenario the evidence names, errors scaling as (30 / f)^2."""
    s = (30.0 / values["f"]) ** 2

    def row(rmse, xy, z, **kw):
        return {"finished": True, "result": "ok", "rmse_mm": rmse * s, "error_peaks_xy_mm": [-xy * s, xy * s],
                "error_peaks_z_mm": [-z * s, z * s], "torque_command_peak_nm": 40.0, **kw}

    return {"r4-20g-payload": {"dual_space_ff_tuned": row(1.7, 1.2, 2.6, k_ffc=0.825),
                               "dual_space_adaptive": row(1.33, 1.0, 1.9, torque_command_peak_nm=41.0)},
            "r4-30g": {"dual_space_ff_retuned": row(2.0, 2.8, 2.5, k_ffc=0.625),
                       "dual_space_ff_not_retuned": row(2.4, 2.8, 2.5), "dual_space_adaptive": row(1.4, 1.5, 1.8)},
            "r4-100g": {"dual_space_ff": row(1.0, 0.5, 3.0 / s, peak_acceleration_encoder_g=100.0)}}


def test_the_protocol_fits_each_hypothesis_and_chooses_by_held_out_loss(tmp_path):
    from pkmlab.studies import inference as SI

    f = I.Unknown("f", "plant.params.first_mode_hz", 10.0, 100.0)
    good = I.Hypothesis("toy-f", "r4", "", (f,))
    pinned = I.Hypothesis("toy-pinned", "r4", "", (I.Unknown("f", "plant.params.first_mode_hz", 60.0, 100.0),))
    res = SI.calibrate("r4", [good, pinned], EV, budget=20, sobol_n=0, cache=tmp_path / "c.jsonl", run=_toy_run)
    assert [h["hypothesis"] for h in res["hypotheses"]] == ["toy-f", "toy-pinned"]
    g, p = res["hypotheses"]
    assert g["fitted"]["f"] == pytest.approx(30.0, rel=0.05) and p["fitted"]["f"] == pytest.approx(60.0, rel=0.02)
    assert g["all"]["heldout_loss"] < p["all"]["heldout_loss"] and res["chosen"] == "toy-f"
    assert all(SI.inside(h) for h in res["hypotheses"])
    (iv,) = g["intervals"]
    assert iv["lo"] < g["fitted"]["f"] < iv["hi"]
    # a refit from a perturbed start (the interval's lower end) lands inside the reported interval
    again = SI.fit_hypothesis(good, EV, 20, None, run=_toy_run, x0=[f.unit_of(iv["lo"])])
    assert iv["lo"] <= again["fitted"]["f"] <= iv["hi"]


def test_choose_refuses_a_value_outside_its_range():
    from pkmlab.studies import inference as SI

    def result(name, v, held):
        return {"hypothesis": name, "unknowns": [{"name": "f", "lo": 10.0, "hi": 100.0}], "fitted": {"f": v},
                "all": {"heldout_loss": held}}

    assert SI.choose([result("a", 120.0, 0.1), result("b", 50.0, 0.3)]) == "b"
    assert SI.choose([result("a", 120.0, 0.1)]) is None


def test_the_result_renders_as_tables_and_a_scatter(tmp_path):
    from pkmlab.report import inference as R
    from pkmlab.studies import inference as SI

    f = I.Unknown("f", "plant.params.first_mode_hz", 10.0, 100.0)
    res = SI.calibrate("r4", [I.Hypothesis("toy-f", "r4", "toy", (f,))], EV, budget=8, sobol_n=4, run=_toy_run)
    res["baselines"] = {"rigid": res["hypotheses"][0]["train"]}
    res["pkmlab"] = {"version": "test"}
    md = R.calibration_markdown(res)
    assert "| toy-f (**chosen**) | 1 |" in md and "Leave-one-out" in md and "Sobol" in md
    table = R.prediction_table(res, EV)
    assert table.count("\n| ") == len(EV.items) and "**v-ff-rmse**" in table  # held out in bold
    from pkmlab.report.figures.calibration import prediction_scatter

    p = prediction_scatter([("rigid", "rigid", res["baselines"]["rigid"]),
                            ("new default", "default", res["hypotheses"][0]["all"])], EV, tmp_path / "s.png", "t")
    assert p.stat().st_size > 10_000
    sens = res["sensitivity"]["items"]
    assert len(sens) == len(EV.items) and res["sensitivity"]["samples"] == 4 * 3
