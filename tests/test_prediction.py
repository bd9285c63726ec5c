"""The prediction table of Tables III-V, the rigid twins reproduce runs beside the elastic default, and
the calibration (issue 9, item 4)."""

import math

import pytest

from pkmlab.analysis import calibration as CAL
from pkmlab.analysis import prediction as PR
from pkmlab.studies.pipeline import RIGID_SUFFIX, _memo_key, on_plant_of, rigid_twin
from pkmlab.scenarios import Scenario


def _paper_like(scale: float) -> dict:
    """Metrics in our layout equal to the paper's values times ``scale``."""
    p = PR.paper_results()
    m = PR._paper_as_metrics(p)
    out = {}
    for sc, ctrls in m.items():
        out[sc] = {}
        for c, d in ctrls.items():
            out[sc][c] = {k: ([scale * x for x in v] if isinstance(v, list) else scale * v)
                          for k, v in d.items() if isinstance(v, (list, float, int))}
    # the not-retuned feedforward at 30 G is the paper's dual_space_ff there; the tuned one at 20 G likewise
    return out


def test_rows_cover_every_row_of_tables_iii_to_v():
    rows = PR.prediction_rows(_paper_like(1.0), _paper_like(2.0))
    # Table III: 2 controllers x (peaks, stop points) x (min, max); IV and V: 2 controllers x (xy, z) x 2 + RMSE
    assert len(rows) == 8 + 10 + 10
    assert {r["table"] for r in rows} == {"III", "IV", "V"}
    for r in rows:
        assert r["elastic_ratio"] == pytest.approx(1.0)
        assert r["rigid_ratio"] == pytest.approx(2.0)
    cal = [r for r in rows if r["calibrated"]]
    assert {(r["table"], r["controller"], r["calibrated"]) for r in cal} == {  # the training rows (issue 17)
        ("IV", "dual_space_ff_tuned", "r4"), ("IV", "dual_space_adaptive", "r4"), ("III", "pd", "par2")}
    assert len(cal) == 10 + 4
    s = PR.summary(rows, PR.comparisons(_paper_like(1.0), _paper_like(2.0)))
    assert s["predicted_rows"] == len(rows) - len(cal)
    assert s["elastic_within"] == s["predicted_rows"] and s["rigid_within"] == 0


def test_comparisons_sides():
    paper = _paper_like(1.0)
    comps = PR.comparisons(paper, paper)
    want = {"dm_pd_stop": 1.4 / 4.6, "dm_pd_peak": 2.8 / 4.15, "adaptive_ff_20g": 1.33 / 1.7,
            "adaptive_ff_30g": 1.4 / 2.4, "ff_20_30": 2.4 / 1.7, "adaptive_20_30": 1.4 / 1.33}
    for c in comps:
        assert c["paper"] == pytest.approx(want[c["key"]], rel=1e-9)
        assert c["elastic_same"] is True
    # a robot on which the adaptive loses to the feedforward at 20 G is on the other side there
    worse = _paper_like(1.0)
    worse["r4-20g-payload"]["dual_space_adaptive"]["rmse_mm"] = 2.0
    c = next(c for c in PR.comparisons(worse, paper) if c["key"] == "adaptive_ff_20g")
    assert c["elastic_same"] is False and c["rigid_same"] is True


def test_markdown_marks_rows_outside_the_goal():
    md = PR.markdown(PR.prediction_rows(_paper_like(1.0), _paper_like(2.0)),
                     PR.comparisons(_paper_like(1.0), _paper_like(2.0)), PR.transmissions_text())
    assert "**2**" in md and "*training*" in md  # 2 is outside x1.5
    assert "Predicted rows within x1.5 of the paper's: **14 of 14** on the elastic robot, 0 of 14" in md
    assert "R4 (r4-parts-gains-friction-drives): first_mode_hz = 69.4 Hz" in md


def test_missing_metrics_are_dashes_not_errors():
    rows = PR.prediction_rows({}, {})
    assert all(math.isnan(r["elastic"]) for r in rows)
    md = PR.markdown(rows, PR.comparisons({}, {}))
    assert "| - |" in md and "0 of 14" in md


def test_rigid_twin_and_plant_of_dependencies():
    sc = Scenario.builtin("r4-30g")
    assert sc.plant.model == "elastic" and sc.plant.params["first_mode_hz"] == 69.401  # the default since issue 17
    twin = rigid_twin(sc)
    assert twin.name == "r4-30g" + RIGID_SUFFIX and twin.plant.model == "rigid" and twin.plant.params == {}
    assert twin.controllers == sc.controllers and twin.plant.Ts == sc.plant.Ts
    # the not-retuned K_ffc comes from r4-20g-payload on the same robot
    other = on_plant_of(Scenario.builtin("r4-20g-payload"), twin)
    assert other.plant.model == "rigid" and other.name == "r4-20g-payload"
    assert on_plant_of(Scenario.builtin("r4-20g-payload"), sc).plant == Scenario.builtin("r4-20g-payload").plant
    # a twin and the built-in on its plant share a memo entry (reproduce reuses the twin's sweep)
    assert _memo_key(rigid_twin(Scenario.builtin("r4-20g-payload"))) == _memo_key(other)


def test_calibrated_values_sit_in_their_plausible_ranges_and_in_the_robots_before_issue_17():
    """The single-number calibration is of the robots before issue 17 (``--variant r4-soft-30.8hz``,
    ``par2-zeta-0.033``): its documented values are in their ranges and in those robots."""
    from pkmlab.analysis.inference import variant_assignments

    for name, cal in CAL.CALIBRATIONS.items():
        lo, hi = cal.bounds
        assert lo < CAL.CALIBRATED[name] < hi
        sc = Scenario.builtin(cal.scenario)
        sc = sc.override(variant_assignments({"r4": "r4-soft-30.8hz", "par2": "par2-zeta-0.033"}[name], sc.name))
        assert sc.plant.model == "elastic"
        assert sc.plant.params[cal.parameter.rsplit(".", 1)[1]] == CAL.CALIBRATED[name]


def test_calibration_rejects_a_target_out_of_reach():
    with pytest.raises(Exception, match="bounds must be"):
        CAL.calibrate("par2", bounds=(0.2, 0.1))
    with pytest.raises(Exception, match="no calibration"):
        CAL.calibrate("nope")


@pytest.mark.slow(reason="about 5 s on the 2-core machine")
@pytest.mark.parametrize("name", ["r4"])
def test_calibration_reruns_and_lands_on_the_documented_value(name):
    """The single-number calibration (`pkmlab calibrate --row`, superseded by the inference of issue 17),
    rerun within +-8 % of the documented value, lands on it (to the rounding of CALIBRATED and the
    bisection's tolerance). R4 only: PAR2's, the same procedure, took 13 s of the suite."""
    v = CAL.CALIBRATED[name]
    r = CAL.calibrate(name, bounds=(v / 1.08, v * 1.08), xtol=0.01)
    assert r["value"] == pytest.approx(v, rel=0.03)
    assert r["metric"] == pytest.approx(CAL.CALIBRATIONS[name].target, rel=0.05)


def test_modes_figures_of_the_calibrated_robots(tmp_path):
    """reproduce's modes figures: one per robot, and the f_1 range of the calibrated transmission
    (R4's reference-pose f_1 is the calibrated one)."""
    paths, text = PR.modes_figures(tmp_path, n=5)
    assert set(paths) == {"R4", "PAR2"}
    for p in paths.values():
        assert (tmp_path / p).stat().st_size > 1000
    f1 = Scenario.builtin("r4-20g-payload").plant.params["first_mode_hz"]
    assert f"R4: f_1 = {f1:.1f} Hz at the reference pose" in text
    lo, hi = (float(v) for v in text.split("R4: f_1 = ")[1].split("pose, ")[1].split(" Hz")[0].split("-"))
    assert lo < f1 < hi


@pytest.mark.parametrize("args, msg", [(["nope"], "ROBOT must be one of"), (["r4", "--row", "--lo", "nan"], "finite bounds"),
                                       (["par2", "--row", "--lo", "0.2", "--hi", "0.1"], "0 < lo < hi")])
def test_calibrate_cli_refuses_bad_input_in_one_line(args, msg):
    from typer.testing import CliRunner

    from pkmlab.cli import app

    r = CliRunner().invoke(app, ["calibrate", *args])
    assert r.exit_code == 2 and msg in r.output and "Traceback" not in r.output
