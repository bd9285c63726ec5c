"""Issue 15, item 1: a stop or a failure never loses results.

A user controller that raises, or returns no torque vector, stops its own run through the supervisor
(naming the module, the class and what it did); the scenario's other runs are kept; the run folder is
written (signals and metrics before any figure or section); the CLI exits 3. A figure or report
section that fails is named in the report and in metrics.json, never fatal. The derived steps tune on
the fault-free robot.
"""

import json
import shutil
from pathlib import Path

import pytest
import tomli_w
from hypothesis import HealthCheck, Phase, given, settings, strategies as st
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.control.supervisor import SUP_CONTROLLER_ERROR
from pkmlab.studies import pipeline as P
from pkmlab.report import writer as W
from pkmlab.scenarios import Scenario

runner = CliRunner()
PLUGIN = Path(__file__).parent / "plugins" / "flaky_controller.py"
MODES = ("raises", "wrong shape", "scalar", "None", "string", "NaN", "factory raises", "reset raises", "signals raise")
# what the stop's cause must say for each mode (independent of how the loop words the rest)
CAUSE = {0: "Flaky.step raised ZeroDivisionError: flaky step", 1: "Flaky.step returned shape (3,)",
         2: "Flaky.step returned shape ()", 3: "Flaky.step returned None", 4: "Flaky.step returned a str",
         5: "non-finite command", 6: "could not be built", 7: "Flaky.reset raised RuntimeError: flaky reset",
         8: "Flaky.signals raised KeyError"}


def scenario_with_flaky(tmp_path: Path, base: str, mode: int, fail_at: float, sets=()) -> Path:
    """``base`` with a flaky plug-in controller added beside its own, as a scenario file in tmp_path."""
    shutil.copy(PLUGIN, tmp_path / "flaky_controller.py")
    d = Scenario.builtin(base).override(list(sets)).to_dict()
    family = "five_bar" if base.startswith("par2") else "delta"
    gains = {"kp": 1145.7, "kd": 33.85} if family == "five_bar" else {"kp": 440.0, "kd": 8.6}
    est = {"kind": "hgo"} if family == "five_bar" else {"kind": "fk_difference"}
    d.update(name=f"{base}-flaky", imports=["flaky_controller"])
    d["comparison"] = {}
    d["controllers"].append({"name": "flaky", "kind": "flaky", "description": "fails on purpose",
                             "gains": dict(gains, fail_at_s=float(fail_at), mode=float(mode)), "estimator": est})
    path = tmp_path / "flaky.toml"
    path.write_text(tomli_w.dumps(d))
    return path


RUN_MODES = [m for m in range(len(MODES)) if m != 6]  # 6: the factory raises, which the loader already refuses


def test_a_factory_that_raises_is_refused_at_load(tmp_path):
    from pkmlab.scenarios.tables import ScenarioError

    path = scenario_with_flaky(tmp_path, "par2-20g", 6, 0.0, ["trajectory.cycles=1", "steps=[]"])
    with pytest.raises(ScenarioError, match=r"controllers\[2\] \(flaky\)\.gains.*ValueError: flaky factory"):
        Scenario.from_toml(path)


def test_a_factory_that_raises_at_run_time_stops_that_run():
    """A factory that accepted the gains at load but fails later (e.g. other gains in a sweep point)."""
    from pkmlab.simulation.closed_loop import FailedController

    b = P.build(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"]))
    fc = FailedController("controller 'x' could not be built (m.f raised ValueError: no)")
    from pkmlab.simulation.closed_loop import simulate

    log = simulate(P.make_plant(b), P.make_observer(b, b.resolved.controllers[0]), fc, b.reference(),
                   supervisor=P.make_supervisor(b))
    assert log.estop["code"] == SUP_CONTROLLER_ERROR and log.estop["time_s"] == 0.0
    assert "m.f raised ValueError: no" in log.estop["cause"] and log.n_steps >= 1


@pytest.mark.slow(reason="about 9 s on the 2-core machine")
@pytest.mark.parametrize("mode", RUN_MODES, ids=[MODES[m] for m in RUN_MODES])
def test_a_failing_user_controller_stops_only_its_own_run(tmp_path, mode):
    path = scenario_with_flaky(tmp_path, "par2-20g", mode, 0.05, ["trajectory.cycles=1", "steps=[]"])
    res = P.run(Scenario.from_toml(path))
    flaky = res.runs["flaky"]
    assert not flaky.finished
    cause = flaky.log.estop["cause"]
    assert CAUSE[mode] in cause, cause
    if mode != 5:  # NaN torques are the supervisor's own non-finite-command stop
        assert flaky.log.estop["code"] == SUP_CONTROLLER_ERROR and "flaky_controller" in cause, cause
    t_stop = 0.0 if mode == 7 else 0.05
    assert flaky.log.estop["time_s"] == pytest.approx(t_stop, abs=1e-9)
    assert res.runs["pd"].finished and res.runs["dual_mode"].finished  # the other runs are kept
    assert set(res.unfinished) == {"flaky"}
    # the folder is written whole: metrics, signals, report
    out = tmp_path / "out"
    out.mkdir()
    w = W.write_run(res, out)
    assert w["problems"] == []
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["controllers"]["flaky"]["estop"]["cause"] == cause
    assert doc["controllers"]["pd"]["finished"] and (out / "signals-flaky.parquet").exists()
    assert "flaky did not finish" in (out / "report.md").read_text()


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_the_cli_exits_3_and_writes_the_folder_when_a_plugin_raises(tmp_path):
    path = scenario_with_flaky(tmp_path, "par2-20g", 0, 0.1, ["trajectory.cycles=1", "steps=[]"])
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(out)])
    assert r.exit_code == 3, r.output
    assert "internal error" not in r.output and "flaky_controller.Flaky.step raised ZeroDivisionError" in r.output
    assert (out / "manifest.json").exists() and (out / "report.md").exists()
    c = runner.invoke(app, ["check", str(out)])
    assert c.exit_code == 0, c.output


def test_a_failing_figure_or_section_is_named_and_not_fatal(tmp_path, monkeypatch):
    from pkmlab.report import paper_sections as REP

    res = P.run(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"]))

    def broken(*a, **k):
        raise RuntimeError("a broken section")

    monkeypatch.setattr(REP, "five_bar_section", broken)
    from pkmlab.report.figures import sets as FS

    monkeypatch.setattr(FS, "run_figures", broken)
    w = W.write_run(res, tmp_path)
    assert [p["what"] for p in w["problems"]] == ["figures", "report section"]
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert doc["problems"] == w["problems"] and doc["controllers"]["pd"]["finished"]
    text = (tmp_path / "report.md").read_text()
    assert "Not written: report section" in text and "RuntimeError: a broken section" in text
    assert "| rmse_deg |" in text  # the generic section stands in: the metrics are still in the report
    assert list(tmp_path.glob("signals-*.parquet"))


def test_the_derived_steps_run_on_the_fault_free_robot():
    """A fault in the scenario changes its controllers' runs, not the steps that place their gains."""
    sets = ["trajectory.cycles=1", "steps=[{name=\"study\", kind=\"estimator_study\", controller=\"dual_mode\", "
            "params={encoder_bits=[12], estimators=[\"hgo\"]}}]"]
    clean = Scenario.builtin("par2-20g").override(sets)
    fault = clean.override(['plant.faults=[{kind="actuator_gain", start_s=0.2, joint=0, value=0.3}]'])
    b0, b1 = P.build(clean), P.build(fault)
    s0 = P._run_step(b0, b0.resolved.steps["study"], None)
    s1 = P._run_step(b1, b1.resolved.steps["study"], None)
    assert s0["rows"] == s1["rows"]
    # ... while the scenario's own run of that controller does see the fault
    rc = b1.resolved.controllers[1]
    assert P.closed_loop(b1, rc).fault_events and not P.closed_loop(b1, rc, faults=False).fault_events


# -- the acceptance property: stops anywhere, hold included, and a failing plug-in ----------------------

def _without_nonfinite_causes(text: str) -> str:
    """The report without the causes of non-finite stops ("non-finite command: tau_cmd[0] = nan at ...",
    the offending value itself): every other "nan" would be a metric that was not measured."""
    import re

    return re.sub(r"non-finite [a-z ]+: [\w\[\] -]+ = [-+]?(nan|inf)", "", text)

BASES = {"par2-20g": ["trajectory.cycles=1", "steps=[]"], "delta-adept": ["trajectory.cycles=1"],
         "r4-100g": ["trajectory.params.duration=2.0"],  # the swell over 2 s: still 100 G at its middle
         "r4-payload-drop": []}


@pytest.mark.slow
@pytest.mark.parametrize("base", sorted(BASES))
@settings(max_examples=3, deadline=None, derandomize=True, phases=(Phase.explicit, Phase.generate),  # no shrinking: a run each
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(limit=st.floats(-7.0, -1.0), hold=st.one_of(st.just(0.0), st.floats(0.0, 0.3)),
       mode=st.one_of(st.none(), st.sampled_from(RUN_MODES)), fail_at=st.floats(0.0, 0.5))
def test_every_run_ends_written(tmp_path_factory, base, limit, hold, mode, fail_at):
    tmp = tmp_path_factory.mktemp("prop")
    sets = BASES[base] + [f"supervisor.tracking_error_limit={10.0 ** limit!r}", f"supervisor.hold_time={hold!r}"]
    if mode is None:
        args = [base, *sum((["--set", s] for s in sets), [])]
    else:
        args = ["--config", str(scenario_with_flaky(tmp, base, mode, fail_at, sets))]
    out = tmp / "run"
    r = runner.invoke(app, ["run", *args, "--out", str(out)])
    assert r.exit_code in (0, 3), r.output
    assert "internal error" not in r.output and "warning:" not in r.output, r.output
    doc = json.loads((out / "metrics.json").read_text())
    assert "problems" not in doc
    assert "nan" not in _without_nonfinite_causes((out / "report.md").read_text()).lower()
    assert runner.invoke(app, ["check", str(out)]).exit_code == 0


@pytest.mark.slow(reason="about 5 s on the 2-core machine")
def test_a_failing_plugin_gives_an_error_row_in_a_sweep_and_an_infeasible_tune_candidate(tmp_path):
    import pyarrow.parquet as pq

    path = scenario_with_flaky(tmp_path, "par2-20g", 0, 0.05, ["trajectory.cycles=1", "steps=[]"])
    out = tmp_path / "sw"
    r = runner.invoke(app, ["sweep", str(path), "--param", "protocol.payload_kg=0,0.1", "--workers", "1",
                            "--out", str(out)])
    assert r.exit_code in (0, 3) and "internal error" not in r.output, r.output
    rows = pq.read_table(out / "sweep.parquet").to_pylist()
    flaky = [row for row in rows if row["controller"] == "flaky"]
    assert len(flaky) == 2 and all("ZeroDivisionError" in row["result"] for row in flaky)
    assert all(row["result"] == "ok" for row in rows if row["controller"] != "flaky")
    tuned = tmp_path / "t.json"
    r = runner.invoke(app, ["tune", str(path), "--controller", "flaky", "--params", "kp", "--budget", "4",
                            "--payloads", "0", "--workers", "1", "--out", str(tuned)])
    assert "internal error" not in r.output, r.output
    assert r.exit_code in (0, 3), r.output
    doc = json.loads(tuned.read_text())
    assert doc["objective"]["feasible_before"] is False and doc["objective"]["feasible_after"] is False
    assert doc["evaluations"] == 4 and "ZeroDivisionError" in doc["metrics_after"][0]["estop_cause"]


def test_the_stop_is_marked_on_the_error_figures(tmp_path):
    from pkmlab.report import figures as F

    res = P.run(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]",
                                                       "supervisor.tracking_error_limit=0.03"]))
    stopped = {k: r.log for k, r in res.runs.items() if r.log.estop}
    assert stopped, "the tight tracking limit stops a run"
    with F.capture_figures() as figs:
        F.joint_errors({k: r.log for k, r in res.runs.items()}, tmp_path / "e.png")
    (_, fig), = figs
    for ax in fig.axes[:2]:
        xs = {round(float(ln.get_xdata()[0]), 9) for ln in ax.get_lines() if ln.get_linestyle() == "-."}
        assert {round(log.estop["time_s"], 9) for log in stopped.values()} <= xs
    assert "supervisor stop" in [t.get_text() for t in fig.axes[0].get_legend().get_texts()]


def test_a_python_loop_run_reports_its_progress_without_counting_a_new_run(tmp_path):
    path = scenario_with_flaky(tmp_path, "par2-20g", 0, 10.0, ["trajectory.cycles=1", "steps=[]"])  # never fails
    labels = []
    res = P.run(Scenario.from_toml(path), labels.append)
    within = [lb for lb in labels if isinstance(lb, P.RunProgress)]
    assert [lb for lb in labels if not isinstance(lb, P.RunProgress)] == ["pd", "dual_mode", "flaky"]
    assert within and all(str(lb) == "flaky" for lb in within)  # the compiled runs take milliseconds: none
    fr = [lb.fraction for lb in within]
    assert fr == sorted(fr) and 0.0 <= fr[0] and fr[-1] < 1.0 and res.runs["flaky"].finished


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_a_scenario_that_raises_in_a_combined_run_keeps_the_others(tmp_path, monkeypatch):
    """reproduce: a bug in one scenario is that scenario's failure (metrics.json, report, manifest say
    so); the other scenarios' results are written."""
    from pkmlab.cli import runner as cli

    real = P.run

    def run(sc, progress=None, **kw):
        if sc.name == "delta-adept":
            raise RuntimeError("a planted bug")
        return real(sc, progress, **kw)

    monkeypatch.setattr(P, "run", run)
    scs = [Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"]),
           Scenario.builtin("delta-adept").override(["trajectory.cycles=1"])]
    out = tmp_path / "both"
    res = cli._run_scenarios(scs, out, force=False, combined=True)
    assert [r["code"] for r in res] == ["incomplete" if res[0]["unfinished"] else "ok", "failed"]
    assert json.loads((out / "par2-20g" / "metrics.json").read_text())["controllers"]["pd"]["finished"]
    failed = json.loads((out / "delta-adept" / "metrics.json").read_text())
    assert failed["result"] == "failed" and "RuntimeError: a planted bug" in failed["error"]
    assert "delta-adept failed" in (out / "report.md").read_text()
    man = json.loads((out / "manifest.json").read_text())
    assert man["result"]["delta-adept"] == "failed"
    assert runner.invoke(app, ["check", str(out)]).exit_code == 0


def test_the_kffc_sweep_tunes_on_the_fault_free_robot():
    """Issue 15: an actuator fault made r4-30g's K_ffc sweep run on the faulted robot (it failed, or
    retuned K_ffc on the faulty robot). The sweep's value is the fault-free one."""
    sets = ["trajectory.cycles=1", "steps.kffc_sweep.params.grid=[0.55, 0.8, 1.05]"]
    clean = Scenario.builtin("r4-20g-payload").override(sets)
    fault = clean.override(['plant.faults=[{kind="actuator_gain", start_s=0.35, joint=1, value=0.0}]'])
    b0, b1 = P.build(clean), P.build(fault)
    s0 = P._run_step(b0, b0.resolved.steps["kffc_sweep"], None)
    s1 = P._run_step(b1, b1.resolved.steps["kffc_sweep"], None)
    assert s1["value"] == s0["value"] and s1["rows"] == s0["rows"]


def test_a_derived_step_with_no_finished_run_stops_only_the_controllers_that_need_it(tmp_path):
    """A supervisor limit that stops every run of r4-20g-payload's K_ffc sweep leaves the tuned
    feedforward without its K_ffc: its run is a stop in the first period that says so; the other
    controllers run; exit 3 and the folder written (it was exit 2, "no feedforward run finished",
    and nothing written)."""
    out = tmp_path / "r"
    r = runner.invoke(app, ["run", "r4-20g-payload", "--set", "trajectory.cycles=1", "--set",
                            "steps.kffc_sweep.params.grid=[0.6, 0.9]", "--set", "supervisor.tracking_error_limit=1e-7",
                            "--out", str(out)])
    assert r.exit_code == 3, r.output
    doc = json.loads((out / "metrics.json").read_text())
    ff = doc["controllers"]["dual_space_ff_tuned"]
    assert ff["estop"]["code"] == SUP_CONTROLLER_ERROR and ff["estop"]["time_s"] == 0.0
    assert "k_ffc = '@kffc_sweep' has no value" in ff["estop"]["cause"] and "tracking error limit" in ff["estop"]["cause"]
    assert doc["k_ffc_tuned_kg"] is None and "no feedforward run" in doc["steps"]["kffc_sweep"]["failed"]
    assert "k_ffc" not in ff and doc["controllers"]["dual_space_adaptive"]["n_steps_run"] >= 1
    assert "problems" not in doc
    assert runner.invoke(app, ["check", str(out)]).exit_code == 0
