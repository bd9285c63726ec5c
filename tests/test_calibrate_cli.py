"""`pkmlab calibrate ROBOT` as inference (issue 17, items 4 and 8): bad input is one `error:` line,
exit 2 and nothing written; a run writes its result and cache, prints the tables, and resumes from its
cache without evaluating anything twice."""

import json

import pytest
from typer.testing import CliRunner

from pkmlab.analysis import inference as I
from pkmlab.cli import app

runner = CliRunner()


def _evidence(tmp_path, text_change):
    from pkmlab.analysis.evidence import builtin_path

    src = builtin_path("r4").read_text()
    p = tmp_path / "ev.toml"
    p.write_text(text_change(src))
    return p


@pytest.mark.parametrize("args, msg", [
    (["calibrate", "r5"], "ROBOT must be one of"),
    (["calibrate", "r4", "--range", "motor_coulomb=3:1"], "lo < hi"),
    (["calibrate", "r4", "--range", "motor_coulomb=1:1"], "lo < hi"),
    (["calibrate", "r4", "--range", "motor_coulomb=nan:3"], "finite"),
    (["calibrate", "r4", "--range", "motor_coulomb=0.1:inf"], "finite"),
    (["calibrate", "r4", "--range", "motor_coulomb"], "NAME=LO:HI"),
    (["calibrate", "r4", "--range", "nope=1:2"], "no unknown 'nope'"),
    (["calibrate", "r4", "--hypothesis", "nope"], "has the hypotheses"),
    (["calibrate", "r4", "--budget", "0"], "--budget"),
    (["calibrate", "r4", "--sobol", "12"], "power of 2"),
    (["calibrate", "r4", "--lo", "1"], "--row"),
    (["calibrate", "par2", "--evidence", "EV"], "not par2's"),
    (["calibrate", "r4", "--evidence", "KEY"], "unknown key"),
    (["calibrate", "r4", "--evidence", "CITE"], "cite"),
    (["calibrate", "r4", "--evidence", "NAN"], "finite"),
])
def test_bad_input_is_one_error_line_exit_2_and_nothing_written(tmp_path, monkeypatch, args, msg):
    monkeypatch.chdir(tmp_path)
    edits = {"EV": lambda s: s, "KEY": lambda s: s.replace('kind = "row"', 'kind = "row"\ncolour = "red"', 1),
             "CITE": lambda s: s.replace('cite = "Table IV, Sec. V-B-1"\n', "", 1),
             "NAN": lambda s: s.replace("paper = 1.33", "paper = nan", 1)}
    args = [str(_evidence(tmp_path, edits[a])) if a in edits else a for a in args]
    before = set(tmp_path.iterdir())
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and msg in lines[0], r.output
    assert "Traceback" not in r.output and set(tmp_path.iterdir()) == before


def test_a_cache_pkmlab_did_not_write_is_refused(tmp_path):
    mine = tmp_path / "notes.txt"
    mine.write_text("my notes\nmore\n")
    r = runner.invoke(app, ["calibrate", "r4", "--cache", str(mine), "--out", str(tmp_path / "c.json")])
    assert r.exit_code == 2 and "not a calibration cache" in r.output
    assert mine.read_text() == "my notes\nmore\n" and not (tmp_path / "c.json").exists()


def _toy(values):
    s = (30.0 / values.get("first_mode_hz", 30.0)) ** 2
    row = lambda rmse, xy, z, **kw: {"finished": True, "result": "ok", "rmse_mm": rmse * s,  # noqa: E731
                                     "error_peaks_xy_mm": [-xy * s, xy * s], "error_peaks_z_mm": [-z * s, z * s],
                                     "torque_command_peak_nm": 40.0, **kw}
    return {"r4-20g-payload": {"dual_space_ff_tuned": row(1.7, 1.2, 2.6, k_ffc=0.825),
                               "dual_space_adaptive": row(1.33, 1.0, 1.9)},
            "r4-30g": {"dual_space_ff_retuned": row(2.0, 2.8, 2.5, k_ffc=0.625),
                       "dual_space_ff_not_retuned": row(2.4, 2.8, 2.5), "dual_space_adaptive": row(1.4, 1.5, 1.8)}}


def test_a_calibration_writes_its_result_and_resumes_from_its_cache(tmp_path, monkeypatch):
    calls = []
    monkeypatch.setattr(I, "run_candidate", lambda hyp, values, scen: calls.append(values) or _toy(values))
    monkeypatch.setattr(I, "run_fixed", lambda assigns, scen: calls.append({}) or _toy({}))
    out = tmp_path / "r4.json"
    args = ["calibrate", "r4", "-H", "r4-soft-transmission", "--budget", "6", "--sobol", "0", "--out", str(out)]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    doc = json.loads(out.read_text())
    assert doc["chosen"] == "r4-soft-transmission" and doc["pkmlab"]["kind"] == "calibration-inference"
    assert set(doc["baselines"]) == set(I.BASELINES["r4"])
    (h,) = doc["hypotheses"]
    assert 20.0 <= h["fitted"]["first_mode_hz"] <= 100.0 and h["intervals"] and h["loo"]
    assert "| hypothesis |" in r.output and "Leave-one-out" in r.output
    cache = tmp_path / "r4.evaluations.jsonl"
    n = len(calls)
    assert n == len(cache.read_text().splitlines()) > 6
    r = runner.invoke(app, args + ["--force"])
    assert r.exit_code == 0 and len(calls) == n  # everything from the cache
    assert json.loads(out.read_text())["hypotheses"][0]["fitted"] == h["fitted"]


def test_a_named_variant_is_the_baseline_robot_and_set_applies_after_it():
    from pkmlab.cli.common import _scenario
    from pkmlab.errors import ConfigError

    sc, _ = _scenario("r4-30g", None, ["plant.substeps=3"], {}, None, "r4-soft-30.8hz")
    assert sc.plant.params["first_mode_hz"] == 30.8 and sc.plant.substeps == 3
    ff = next(c for c in sc.controllers if c.name == "dual_space_ff_retuned")
    assert ff.gains["kp"] == 22930.0 and ff.gains["kd"] == 143.6
    rigid, _ = _scenario("r4-30g", None, [], {}, None, "r4-rigid")
    assert rigid.plant.model == "rigid" and not rigid.plant.params
    with pytest.raises(ConfigError, match="defined for the scenarios"):
        _scenario("r4-payload-drop", None, [], {}, None, "r4-soft-30.8hz")
