"""Issue 15, item 5: reports that say what happened (the 100 G verdict, a user's robot's heading, the
summary at the top of reproduce's report)."""

import json

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.analysis import prediction as PR
from pkmlab.report.notes import heading, verdict_100g

runner = CliRunner()


def _m(g, z_enc, z_true, saturated=False, torque=100.0, g_enc=None):
    return {"finished": True, "peak_acceleration_g": g, "peak_acceleration_encoder_g": g if g_enc is None else g_enc,
            "error_peaks_z_mm": [-z_enc, z_enc], "error_peaks_z_true_mm": [-z_true, z_true], "saturated": saturated,
            "torque_peak_nm": torque}


@pytest.mark.parametrize("m, holds, fails", [
    (_m(103.0, 2.0, 3.0), True, ()),
    (_m(111.6, 3.3, 4.0, g_enc=104.3), True, ()),                              # a stiff R4 (87.5 Hz)
    (_m(146.0, 30.0, 46.5, g_enc=92.7), False, ("acceleration", "tracking")),  # the 30.8 Hz R4: not the torque alone
    (_m(101.0, 6.0, 2.0), False, ("tracking",)),                               # the encoders see 12 % of the amplitude
    (_m(120.0, 2.0, 2.0, g_enc=104.0), False, ("acceleration",)),              # the true plate overshoots past 115 G
    (_m(100.0, 1.0, 1.0, saturated=True, torque=127.0), False, ("torque",)),
    (_m(85.0, 1.0, 1.0), False, ("acceleration",)),
])
def test_the_100g_verdict_judges_acceleration_tracking_and_torque(m, holds, fails):
    """Issue 17's reading of the paper's 100 G evidence: Fig. 19's encoder-side peak within -5/+10 %,
    the true plate at most +15 %, Fig. 18's encoder Z error within 10 % of the amplitude, no
    saturation."""
    text = verdict_100g(m, 100.0, 127.0, 0.05, 100.0, True)
    assert ("claim that 127 N.m motors drive the plate at 100 G holds" in text) == holds, text
    for what in fails:
        assert what in text.split("does not hold")[1], text
    assert "nan" not in text


def test_the_100g_verdict_without_an_encoder_side_value_says_so():
    m = _m(103.0, 2.0, 3.0)
    del m["peak_acceleration_encoder_g"]
    assert "not measured (the true plate's peak stands in)" in verdict_100g(m, 100.0, 127.0, 0.05, 100.0, True)


def test_the_100g_verdict_of_another_case_draws_no_conclusion_on_the_paper():
    text = verdict_100g(_m(150.0, 1.0, 1.0), 150.0, 127.0, 0.05, 100.0, False)
    assert "no conclusion on the paper's claim" in text and "trajectory is tracked" in text


def test_a_stopped_100g_run_has_no_verdict():
    m = dict(_m(float("nan"), float("nan"), float("nan")), finished=False, result="emergency stop: x")
    assert "did not finish" in verdict_100g(m, 100.0, 127.0, 0.05, 100.0, True)


def test_a_title_that_says_its_acceleration_is_not_doubled():
    assert heading("r4-encoder-fault", "R4, a lost encoder at 30 G", 30.0, 0.0, None, ()).count("30 G") == 1
    assert "at 20 G" in heading("x", "R4, pick and place", 20.0, None, None, ())


def test_the_summary_paragraph_counts_what_is_and_is_not_reproduced():
    nan = float("nan")
    rows = [dict(table="IV", controller="ff", quantity="RMSE", which="", calibrated="r4", elastic_ratio=1.0, rigid_ratio=0.1),
             dict(table="IV", controller="ad", quantity="RMSE", which="", calibrated="", elastic_ratio=1.2, rigid_ratio=0.2),
             dict(table="V", controller="ad", quantity="RMSE", which="", calibrated="", elastic_ratio=3.0, rigid_ratio=nan),
             dict(table="V", controller="ff", quantity="RMSE", which="", calibrated="", elastic_ratio=nan, rigid_ratio=1.0)]
    comps = [dict(label="A / B", paper=0.8, rigid=0.9, elastic=1.1, rigid_same=True, elastic_same=False),
             dict(label="C / D", paper=1.4, rigid=2.0, elastic=1.3, rigid_same=True, elastic_same=True)]
    text = PR.summary_paragraph(rows, comps, ("The 100 G run: x.",))
    assert "3 predicted rows" in text and "**1** land within x1.5" in text and ", 1 on the rigid one" in text
    assert "r4 is fitted on 1 row of Table IV" in text
    assert "1 of 2 come out on the paper's side on the elastic robot, 2 of 2 on the rigid one" in text
    assert "Not reproduced on the elastic robot: A / B (paper 0.8, pkmlab 1.1)" in text
    assert "Table V ad RMSE x3" in text and "1 predicted rows were not measured" in text
    assert text.rstrip().endswith("The 100 G run: x.")


def test_a_users_robot_is_headed_by_its_own_name_without_the_papers_columns(tmp_path):
    out = tmp_path / "mine"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out), "--set", "trajectory.cycles=1", "--set", "steps=[]",
                            "--set", "robot.name=\"wide5\"", "--set", "robot.params.arm_mass=2.2"])
    assert r.exit_code in (0, 3), r.output
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["paper"] is None
    text = (out / "report.md").read_text()
    head = next(ln for ln in text.splitlines() if ln.startswith("## "))
    assert "wide5" in head and "PAR2" not in head and "Table III" not in head, head
    assert "(paper)" not in text


def test_a_changed_preset_is_not_called_the_built_in_robot(tmp_path):
    out = tmp_path / "d"
    r = runner.invoke(app, ["run", "delta-adept", "--out", str(out), "--set", "trajectory.cycles=1",
                            "--set", "robot.params.arm_mass=0.5"])
    assert r.exit_code in (0, 3), r.output
    text = (out / "report.md").read_text()
    assert "the delta preset with arm_mass changed" in text and "the built-in delta" not in text
