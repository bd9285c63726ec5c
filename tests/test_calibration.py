"""`calibrate` says when it fails (issue 15, items 9 and 11): the bracketing and convergence logic on
stand-in runs whose answer is known in closed form, and the CLI's exit code, JSON file and wording."""

import json
import math

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.analysis import calibration as CAL

runner = CliRunner()
TARGET = CAL.CALIBRATIONS["r4"].target  # 1.7 mm


def _fake(monkeypatch, metric_of, fails=lambda v: False):
    """Replace the (minutes-long) run of one candidate by ``metric_of(value)``; a value where ``fails``
    is true is a stopped run (no metric). Returns the list of values evaluated."""
    calls = []

    def evaluate(cal, value, scenario=None):
        calls.append(value)
        if fails(value):
            return {"value": float(value), "metric": math.nan, "gains": {}, "estop": "E-STOP: tracking",
                    "failed": "stopped: E-STOP: tracking"}
        return {"value": float(value), "metric": float(metric_of(value)), "gains": {"k": 1.0}, "estop": ""}

    monkeypatch.setattr(CAL, "evaluate", evaluate)
    return calls


def test_a_bracketed_target_lands_on_the_known_root(monkeypatch):
    # metric = target * (42 / f)^2: the root is f = 42 Hz exactly
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2)
    r = CAL.calibrate("r4", bounds=(20.0, 150.0), xtol=1e-4)
    assert r["converged"] is True and r["why"] == ""
    assert r["value"] == pytest.approx(42.0, rel=1e-3)
    assert r["metric"] == pytest.approx(TARGET, rel=1e-2)
    assert r["ends"][0]["metric"] == pytest.approx(TARGET * (42 / 20) ** 2)
    assert r["ends"][1]["metric"] == pytest.approx(TARGET * (42 / 150) ** 2)


def test_a_failed_run_counts_as_above_the_target_not_below(monkeypatch):
    """Too soft a robot stops (below 30 Hz here): its run is the worst, above the target. Counted as
    below, the lower bound (20 Hz) would be on the same side as the upper one and no root found."""
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2, fails=lambda f: f < 30.0)
    r = CAL.calibrate("r4", bounds=(20.0, 150.0), xtol=1e-4)
    assert math.isnan(r["ends"][0]["metric"]) and r["ends"][0]["failed"].startswith("stopped")
    assert r["converged"] is True
    assert r["value"] == pytest.approx(42.0, rel=1e-3)


def test_a_run_that_does_not_finish_has_no_metric(monkeypatch):
    """A run whose result is not "ok" (no E-stop, a finite RMSE) is a failed run, not a small error."""
    from pkmlab.studies import runs

    monkeypatch.setattr(runs, "run_point", lambda sc, point, controllers=None, seed=0: [
        {"rmse_mm": 0.5, "result": "diverged", "finished": False, "estop_code": 0, "estop_cause": ""}])
    r = CAL.evaluate(CAL.CALIBRATIONS["r4"], 40.0)
    assert math.isnan(r["metric"]) and "not finished" in r["failed"]
    monkeypatch.setattr(runs, "run_point", lambda sc, point, controllers=None, seed=0: [
        {"rmse_mm": 0.5, "result": "ok", "finished": True, "estop_code": 0, "estop_cause": ""}])
    assert CAL.evaluate(CAL.CALIBRATIONS["r4"], 40.0)["metric"] == 0.5


def test_a_target_outside_the_bounds_is_not_converged(monkeypatch):
    # below the target everywhere in [200, 1e5] Hz (the root, 42 Hz, is outside)
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2)
    r = CAL.calibrate("r4", bounds=(200.0, 1e5))
    assert r["converged"] is False and "not reached" in r["why"] and "below the target" in r["why"]
    assert len(r["evaluations"]) == 2  # no search without a bracket


def test_a_jump_from_a_failed_run_to_one_below_the_target_is_not_a_calibration(monkeypatch):
    """What `calibrate r4 --lo 200 --hi 100000` did: the stiff end fails, the rest is below the target;
    the bisection closes in on the failure's edge (850 Hz here), which is no root."""
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2, fails=lambda f: f > 850.0)
    r = CAL.calibrate("r4", bounds=(200.0, 1e5))
    assert r["converged"] is False and "not within 10%" in r["why"]
    assert r["value"] == pytest.approx(850.0, rel=0.02)


def test_calibrate_cli_exit_3_json_and_no_plausible_for_given_bounds(monkeypatch, tmp_path):
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2)
    path = tmp_path / "cal.json"
    r = runner.invoke(app, ["calibrate", "r4", "--row", "--lo", "200", "--hi", "100000", "--out", str(path)])
    assert r.exit_code == 3, r.output
    assert "plausible" not in r.output and "given bounds" in r.output
    lo_m, hi_m = TARGET * (42 / 200) ** 2, TARGET * (42 / 1e5) ** 2
    assert f"{lo_m:.4g} at 200 Hz" in r.output and f"{hi_m:.4g} at 100000 Hz" in r.output
    doc = json.loads(path.read_text())
    assert doc["converged"] is False and doc["bounds"] == [200.0, 100000.0] and doc["bounds_given"] is True
    assert doc["target"] == TARGET and doc["pkmlab"]["kind"] == "calibration"
    assert [e["metric"] for e in doc["ends"]] == pytest.approx([lo_m, hi_m])


def test_calibrate_cli_default_file_and_force(monkeypatch, tmp_path):
    calls = _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2)
    monkeypatch.chdir(tmp_path)
    r = runner.invoke(app, ["calibrate", "r4", "--row"])
    assert r.exit_code == 0, r.output
    assert "plausible range 20-150 Hz" in r.output
    doc = json.loads((tmp_path / "calibration-r4.json").read_text())
    assert doc["converged"] is True and doc["value"] == pytest.approx(42.0, rel=0.01)
    # the file exists now: refused before any run, the file untouched; --force replaces it
    (tmp_path / "calibration-r4.json").write_text("mine\n")
    n = len(calls)
    r = runner.invoke(app, ["calibrate", "r4", "--row"])
    assert r.exit_code == 2 and r.output.startswith("error:") and "--force" in r.output, r.output
    assert len(calls) == n and (tmp_path / "calibration-r4.json").read_text() == "mine\n"
    r = runner.invoke(app, ["calibrate", "r4", "--row", "--force"])
    assert r.exit_code == 0 and json.loads((tmp_path / "calibration-r4.json").read_text())["converged"] is True
    r = runner.invoke(app, ["calibrate", "r4", "--row", "--out", str(tmp_path), "--force"])
    assert r.exit_code == 2 and "is a folder" in r.output
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary file left


def test_a_value_the_plant_refuses_ends_the_search_after_both_bounds(monkeypatch):
    """`calibrate r4 --lo 200 --hi 100000`: at 1e5 Hz the elastic plant needs more RK4 sub-steps than the
    scenario has (a ConfigError about plant.substeps): no run, so no side of the target. Both bounds are
    evaluated, nothing more, and the result says which value cannot be simulated."""
    calls = []

    def evaluate(cal, value, scenario=None):
        calls.append(value)
        if value > 850.0:
            msg = "plant.substeps: expected at least 236 RK4 sub-steps per period for this transmission, got 2"
            return {"value": value, "metric": math.nan, "gains": {}, "error": msg, "failed": msg, "invalid": msg}
        return {"value": value, "metric": TARGET * (42.0 / value) ** 2, "gains": {}, "estop": ""}

    monkeypatch.setattr(CAL, "evaluate", evaluate)
    r = CAL.calibrate("r4", bounds=(200.0, 1e5))
    assert calls == [200.0, 1e5]
    assert r["converged"] is False and "= 100000 cannot be simulated (plant.substeps" in r["why"]
    assert r["ends"][0]["metric"] == pytest.approx(TARGET * (42 / 200) ** 2) and math.isnan(r["ends"][1]["metric"])
    # a refused value met inside the bracket ends the search there too: refused around the root (42 Hz)
    monkeypatch.setattr(CAL, "evaluate", lambda cal, v, scenario=None: evaluate(cal, v) if not 30 < v < 60 else
                        {**evaluate(cal, 1e4), "value": v})
    r = CAL.calibrate("r4", bounds=(20.0, 800.0))
    assert r["converged"] is False and "narrow the bounds" in r["why"]
    assert 30 < r["evaluations"][-1]["value"] < 60 and r["evaluations"][-1].get("invalid")


def test_evaluate_tells_a_refused_value_from_a_failed_run(monkeypatch):
    from pkmlab.errors import ConfigError
    from pkmlab.studies import runs

    def refuse(sc, point, controllers=None, seed=0):
        raise ConfigError("plant.substeps: expected at least 11 RK4 sub-steps per period, got 2")

    monkeypatch.setattr(runs, "run_point", refuse)
    r = CAL.evaluate(CAL.CALIBRATIONS["r4"], 100.0)  # a value the scenario loads: the run refuses it
    assert math.isnan(r["metric"]) and r["invalid"].startswith("plant.substeps")

    def soft(sc, point, controllers=None, seed=0):
        raise ConfigError("K_ffc sweep: no feedforward run finished at any K_ffc of the grid")

    monkeypatch.setattr(runs, "run_point", soft)
    r = CAL.evaluate(CAL.CALIBRATIONS["r4"], 30.0)
    assert math.isnan(r["metric"]) and "invalid" not in r and r["failed"].startswith("K_ffc sweep")


def test_calibrate_out_file_in_new_folders_or_under_a_file(monkeypatch, tmp_path):
    _fake(monkeypatch, lambda f: TARGET * (42.0 / f) ** 2)
    deep = tmp_path / "a" / "b" / "cal.json"
    r = runner.invoke(app, ["calibrate", "r4", "--row", "--out", str(deep)])
    assert r.exit_code == 0 and json.loads(deep.read_text())["converged"] is True, r.output
    (tmp_path / "file").write_text("mine\n")
    r = runner.invoke(app, ["calibrate", "r4", "--row", "--out", str(tmp_path / "file" / "cal.json")])
    assert r.exit_code == 2 and "is a file, not a folder" in r.output
    assert (tmp_path / "file").read_text() == "mine\n"


def test_a_value_the_scenario_refuses_at_load_is_invalid_not_a_failed_run():
    """5000 Hz is too stiff for r4's 2 RK4 sub-steps: refused when the scenario is loaded (its key in
    the ScenarioError), not a run that failed."""
    r = CAL.evaluate(CAL.CALIBRATIONS["r4"], 5000.0)
    assert math.isnan(r["metric"]) and "plant.params.first_mode_hz" in r["invalid"] and "sub-steps" in r["invalid"]
