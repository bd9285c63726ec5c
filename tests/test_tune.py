"""`pkmlab tune`: CMA-ES gain search, its result file, and `pkmlab run --gains` applying it."""

import json
import math

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.errors import ConfigError
from pkmlab.studies import tune as T
from pkmlab.scenarios import Scenario

runner = CliRunner()

# the Delta on one Adept cycle: ~0.1 s a run (compiled loop)
SMALL = ["tune", "delta-adept", "--controller", "dual_space_adaptive", "--payloads", "0", "--cycles", "1",
         "--seed", "3", "--workers", "2"]


def _before(name: str):
    """A built-in scenario on its robot before issue 17's fit (analysis/inference.py's variants)."""
    from pkmlab.analysis.inference import before_issue_17

    return Scenario.builtin(name).override(before_issue_17(name))


def _one_line_error(r):
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip() and "━" not in x]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert "Traceback" not in r.output


@pytest.fixture(scope="module")
def tuned(tmp_path_factory):
    path = tmp_path_factory.mktemp("tune") / "gains.json"
    r = runner.invoke(app, SMALL + ["--budget", "14", "--out", str(path)])
    assert r.exit_code == 0, r.output
    return path, json.loads(path.read_text())


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_small_tune_improves_and_never_saturates(tuned):
    """The start gains are the first candidate, so "after <= before" holds by construction; what can fail: the
    search moves the gains and strictly improves the objective (this seeded search on this task finds ~14 %
    better; 5 % is asked), and the reported before/after are what the start and the best gains really give
    when run again."""
    _, doc = tuned
    assert doc["scenario"] == "delta-adept" and doc["controller"] == "dual_space_adaptive"
    assert doc["evaluations"] == doc["candidates"] * doc["runs_per_candidate"] <= doc["budget"] == 14
    assert set(doc["gains"]) == {f"dual_space_adaptive.{k}" for k in T.DEFAULT_PARAMS["dual_space_adaptive"]}
    o = doc["objective"]
    assert o["feasible_before"] and o["feasible_after"] and o["before"] < 1.0
    assert o["after"] < 0.95 * o["before"]
    assert set(doc["gains_before"]) == set(doc["gains"])
    assert max(abs(math.log(doc["gains"][k] / doc["gains_before"][k])) for k in doc["gains"]) > 0.05
    assert doc["cma"]["objective_history"][0] == o["before"]
    # re-evaluated: the start gains and the best gains, each run again at the task point with the same seed
    (pt,) = doc["points"]
    for gains, rows, value in ((doc["gains_before"], doc["metrics_before"], o["before"]),
                               (doc["gains"], doc["metrics_after"], o["after"])):
        again = T.runs.run_point("delta-adept", {**pt, **gains}, seed=doc["seed"], controllers=("dual_space_adaptive",))
        assert again[0]["rmse_mm"] == pytest.approx(rows[0]["rmse_mm"], rel=1e-12)
        assert rows[0]["rmse_mm"] == value  # one point: the objective is its RMSE
    for rows in (doc["metrics_before"], doc["metrics_after"]):
        assert len(rows) == len(doc["points"]) == 1
        assert all(r["result"] == "ok" and not r["saturated"] and math.isfinite(r["rmse_mm"]) for r in rows)
    assert o["after"] == pytest.approx(sum(r["rmse_mm"] for r in doc["metrics_after"]) / len(doc["metrics_after"]))
    assert len(doc["cma"]["objective_history"]) == doc["candidates"]
    assert min(doc["cma"]["objective_history"]) == o["after"]


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_result_file_round_trips_into_run(tuned, tmp_path):
    path, doc = tuned
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "delta-adept", "--gains", str(path), "--cycles", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["gains_file"]["path"] == str(path) and m["gains_file"]["used"] == doc["gains"]
    assert f"Gains from `{path}`" in (out / "report.md").read_text()
    import tomllib

    ran = tomllib.loads((out / "scenario.toml").read_text())
    ad = next(c for c in ran["controllers"] if c["name"] == "dual_space_adaptive")["gains"]
    assert ad["lambda0"] == doc["gains"]["dual_space_adaptive.lambda0"] != T.runs.gains_of("delta-adept", "dual_space_adaptive").lambda0
    assert ad["gamma"][1] == doc["gains"]["dual_space_adaptive.gamma[1]"]
    # the same run as the tuner's final candidate (one cycle, no payload, same seed)
    assert m["controllers"]["dual_space_adaptive"]["rmse_mm"] == pytest.approx(doc["metrics_after"][0]["rmse_mm"], rel=1e-9)


@pytest.mark.slow(reason="about 14 s on the 2-core machine")
def test_same_seed_same_result_whatever_the_workers():
    sc = Scenario.builtin("par2-20g").override(["trajectory.cycles=1"])  # the cheapest closed loop
    pts = T.task_points(sc, [0.0], None, 1)
    a = T.tune(sc, "pd", 6, points=pts, seed=1, workers=1)
    b = T.tune(sc, "pd", 6, points=pts, seed=1, workers=2)
    assert a["gains"] == b["gains"] and a["cma"]["objective_history"] == b["cma"]["objective_history"]


def test_infeasible_is_worse_than_any_feasible():
    ok = {"result": "ok", "saturated": False, "rmse_mm": 5e4, "torque_peak_nm": 10.0}
    sat = {"result": "ok", "saturated": True, "rmse_mm": 0.01, "torque_peak_nm": 127.0}
    failed = {"result": "error: SafetyStop: non-finite command"}
    nan = {"result": "ok", "saturated": False, "rmse_mm": float("nan"), "torque_peak_nm": 10.0}
    f_ok, feasible = T.objective([ok, ok], "rmse_mm")
    assert feasible and f_ok == 5e4
    for rows in ([ok, sat], [failed, ok], [nan, ok], [sat, failed]):
        f, feasible = T.objective(rows, "rmse_mm")
        assert not feasible and f > f_ok
    assert T.objective([sat, failed], "rmse_mm")[0] > T.objective([ok, sat], "rmse_mm")[0]  # graded


@pytest.mark.parametrize("content, words", [
    (None, "no such file"),
    ("{not json", "not valid JSON"),
    ('{"gains": {}}', "non-empty"),
    ('{"gains": {"dual_space_adaptive.kq": 1.0}}', "no gain 'kq'; did you mean 'kp'"),
    ('{"gains": {"dual_space_adaptive.kp": -1.0}}', "kp = -1: expected a finite value > 0"),
    ('{"gains": {"dual_space_adaptive.gamma[7]": 1.0}}', "has 2 values (indices 0-1)"),
    ('{"gains": {"dual_space_adaptive.gamma": 1.0}}', "write dual_space_adaptive.gamma[0]"),
    ('{"gains": {"dual_mode.lam": 60.0}}', "does not run 'dual_mode'"),
    ('{"scenario": "par2-20g", "gains": {"pd.kp": 3000}}', "robot par2"),
    ('{"gains": {"pd.kp": "big"}}', "finite number"),
])
def test_bad_gains_file_one_line_error_nothing_written(tmp_path, content, words):
    f = tmp_path / "g.json"
    if content is not None:
        f.write_text(content)
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "delta-adept", "--gains", str(f), "--out", str(out)])
    _one_line_error(r)
    assert words in r.output and "error: --gains" in r.output and not out.exists()
    assert [p.name for p in tmp_path.iterdir()] == (["g.json"] if content is not None else [])


@pytest.mark.parametrize("args, words", [
    (["--controller", "dual_mode", "--budget", "10"], "no controller 'dual_mode'"),
    (["--controller", "pd", "--budget", "1"], "too small"),
    (["--controller", "pd", "--budget", "10", "--params", "dual_space_ff.kp"], "not a gain of pd"),
    (["--controller", "pd", "--budget", "10", "--params", "kq"], "kq"),
    (["--controller", "pd", "--budget", "10", "--payloads", "0,x"], "comma-separated"),
    (["--controller", "pd", "--budget", "10", "--accelerations", "-3"], "> 0 G"),
])
def test_bad_tune_input_one_line_error_nothing_written(tmp_path, args, words):
    out = tmp_path / "t.json"
    r = runner.invoke(app, ["tune", "delta-adept", "--cycles", "1", "--out", str(out)] + args)
    _one_line_error(r)
    assert words in r.output and not out.exists() and not list(tmp_path.iterdir())


def test_existing_out_file_refused(tuned):
    path, _ = tuned
    before = path.read_text()
    r = runner.invoke(app, SMALL + ["--budget", "4", "--out", str(path)])
    _one_line_error(r)
    assert path.read_text() == before


def test_load_gains_file_checks_robot_and_controller(tuned, tmp_path):
    path, doc = tuned
    with pytest.raises(ConfigError, match="robot delta"):
        T.load_gains_file(path, "r4-30g")
    r4 = tmp_path / "r4.json"
    r4.write_text(json.dumps({**doc, "scenario": "r4-30g"}))
    assert T.load_gains_file(r4, "r4-20g-payload")["gains"] == doc["gains"]  # same robot, same controller
    with pytest.raises(ConfigError, match="r4-100g does not run 'dual_space_adaptive'"):
        T.load_gains_file(r4, "r4-100g")


@pytest.mark.slow(reason="about 4 s on the 2-core machine")
def test_on_an_elastic_plant_a_loop_without_margins_is_infeasible():
    """tune's margins check (issue 9): on par2-20g's elastic PAR2 (its default plant), the PD with the
    stiff rigid-era gains (2500 / 50) has no margin and is refused; the bandwidth search's proposed
    gains and the scenario's own have >= 6 dB / 30 deg; the rigid twin is not checked (not elastic); a
    candidate without margins is infeasible whatever its runs gave, and so is a growing oscillation."""
    from pkmlab.analysis.margins import PROPOSED_GAINS
    from pkmlab.studies.pipeline import rigid_twin

    sc = _before("par2-20g")  # the robot of the chosen parts (before issue 17's fit)
    assert T._elastic(sc) and not T._elastic(rigid_twin(sc))
    stiff = T._margins(sc, "pd", {"pd.kp": 2500.0, "pd.kd": 50.0})
    proposed = T._margins(sc, "pd", {f"pd.{k}": v for k, v in PROPOSED_GAINS["par2-20g"]["pd"].items()})
    own = T._margins(sc, "pd", {f"pd.{k}": v for k, v in sc.get("controllers.pd.gains").items()})
    assert not stiff["ok"] and stiff["why"] and proposed["ok"] and proposed["why"] == ""
    assert own["ok"] and own["why"] == ""
    # R4 (r4-30g, elastic): the rigid-era 300 rad/s PID is refused, the scenario's PID accepted
    r4 = _before("r4-30g")
    ad = "dual_space_adaptive"
    stiff = T._margins(r4, ad, {f"{ad}.kp": 81000.0, f"{ad}.ki": 2430000.0, f"{ad}.kd": 540.0})
    own = T._margins(r4, ad, {f"{ad}.{k}": r4.get(f"controllers.{ad}.gains.{k}") for k in ("kp", "ki", "kd")})
    assert not stiff["ok"] and stiff["why"] and own["ok"] and own["why"] == ""
    row = {"result": "ok", "saturated": False, "rmse_deg": 0.5, "torque_peak_nm": 100.0, "cycle_growth": 2.0}
    assert T.objective([row], "rmse_deg")[1] and not T.objective([row], "rmse_deg", elastic=True)[1]


# -- issue 15: the estimate before a tune, its refusal, its progress bar, --config, --force on a folder --------


def test_a_huge_budget_is_refused_before_any_run(tmp_path, monkeypatch):
    """--budget 1e8 on one task point is 1e8 runs, above the sweeps' 1,000,000: refused at once, in one line,
    without running anything (the model's estimate; the measured one needs a run)."""
    monkeypatch.setattr(T, "_evaluate", lambda *a, **k: pytest.fail("a run was made"))
    out = tmp_path / "t.json"
    r = runner.invoke(app, ["tune", "delta-adept", "-c", "pd", "--budget", "100000000", "--payloads", "0",
                            "--cycles", "1", "--workers", "2", "--out", str(out)])
    _one_line_error(r)
    assert "100,000,000 closed-loop runs (100,000,000 candidates x 1 task points)" in r.output
    assert "above the limits (1,000,000 runs, 24 h)" in r.output and "--yes" in r.output
    assert not out.exists()


def test_measured_estimate_known_answers():
    model = {"runs": 600, "candidates": 200, "seconds_each": 0.01, "workers": 2, "seconds": 3.0}
    # a run measured at 0.5 s and a margins check of 3 s a candidate (3 runs a candidate): 1.5 s a run
    est = T.measured_estimate(model, run_s=0.5, margins_s=3.0)
    assert est["seconds_each"] == pytest.approx(0.5 + 3.0 / 3) and est["seconds"] == pytest.approx(600 * 1.5 / 2)
    # a measured run faster than the model's estimate: the model's (the larger) is kept
    assert T.measured_estimate(model, run_s=0.001)["seconds"] == pytest.approx(600 * 0.01 / 2)
    # the time already spent is added once
    assert T.measured_estimate(model, run_s=0.5, setup_s=4.0)["seconds"] == pytest.approx(4.0 + 600 * 0.5 / 2)


def test_a_tune_over_the_time_limit_is_refused_unless_yes(monkeypatch, tmp_path):
    """With the limit lowered to 1 ms, a 4-run tune is above it: refused (after the one measured run), and
    run with --yes; the estimate is printed before the search and kept in the result."""
    from pkmlab.studies import sweep

    monkeypatch.setattr(sweep, "TIME_LIMIT_S", 1e-3)
    out = tmp_path / "t.json"
    args = ["tune", "delta-adept", "-c", "pd", "--budget", "4", "--payloads", "0", "--cycles", "1",
            "--workers", "1", "--out", str(out)]
    r = runner.invoke(app, args)
    _one_line_error(r)
    assert "this tune makes 4 closed-loop runs (4 candidates x 1 task points)" in r.output and not out.exists()
    r = runner.invoke(app, args + ["--yes"])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.output.splitlines() if x.startswith("tune: "))
    assert "4 runs (4 candidates x 1 task point), about" in line and "one run measured at" in line
    doc = json.loads(out.read_text())
    est = doc["estimate"]
    assert est["runs"] == 4 == doc["evaluations"] and est["measured"] is True and est["workers"] == 1
    assert est["seconds"] == pytest.approx(est["setup_s"] + 4 * est["seconds_each"]) and doc["wall_s"] > est["setup_s"] > 0


def test_tune_progress_bar_counts_every_run(monkeypatch, tmp_path):
    """The CLI's bar (cli._progress, transient as run's) gets one task of budget runs, ticked to the end."""
    from pkmlab.cli import studies as cli

    events = []

    class Bar:
        def start(self):
            events.append("start")

        def stop(self):
            events.append("stop")

        def add_task(self, description, total):
            events.append(("total", total))
            return 0

        def update(self, task, completed=None, description=None):
            if completed is not None:
                events.append(("done", completed))

    monkeypatch.setattr(cli, "_progress", lambda: Bar())
    r = runner.invoke(app, ["tune", "delta-adept", "-c", "pd", "--budget", "6", "--payloads", "0", "--cycles", "1",
                            "--workers", "1", "--out", str(tmp_path / "t.json")])
    assert r.exit_code == 0, r.output
    done = [e[1] for e in events if isinstance(e, tuple) and e[0] == "done"]
    assert events[0] == "start" and ("total", 6) in events and events[-1] == "stop"
    assert done == sorted(done) and done[0] == 0 and done[-1] == 6


def test_tune_takes_config_and_explains_force_on_a_folder(tmp_path):
    scenario = tmp_path / "mine.toml"
    r = runner.invoke(app, ["show", "delta-adept", "--set", "trajectory.cycles=1"])
    scenario.write_text(r.stdout)
    out = tmp_path / "t.json"
    r = runner.invoke(app, ["tune", "--config", str(scenario), "-c", "pd", "--budget", "4", "--payloads", "0",
                            "--workers", "1", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert json.loads(out.read_text())["scenario"] == "delta-adept"
    r = runner.invoke(app, ["tune", "delta-adept", "--config", str(scenario), "-c", "pd", "--budget", "4",
                            "--out", str(tmp_path / "u.json")])
    _one_line_error(r)
    assert "not both" in r.output
    folder = tmp_path / "results"
    folder.mkdir()
    r = runner.invoke(app, ["tune", "delta-adept", "-c", "pd", "--budget", "4", "--out", str(folder), "--force"])
    _one_line_error(r)
    assert "is a folder" in r.output and "--force replaces a file, never a folder" in r.output
    assert folder.is_dir() and not list(folder.iterdir())
