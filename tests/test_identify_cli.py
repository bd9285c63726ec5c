"""`pkmlab identify dynamics` end to end (issue 19): a run folder and the example CSV to a report and a
robot.toml that `pkmlab run --config` takes, the identified robot against its source on a held-out
scenario, the elastic robot's bias, and the refusals (one line, nothing written)."""

import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pkmlab import bench
from pkmlab.cli import app
from pkmlab.cli.identify_dynamics import identify_dynamics
from pkmlab.cli.robot import _robot_and_limit
from pkmlab.identification import base_parameters, true_base_parameters
from pkmlab.report import rundir
from pkmlab.scenarios import Scenario
from pkmlab.studies import pipeline as P
from pkmlab.studies.identification import log_columns, rigid_scenario

runner = CliRunner()
ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "examples" / "identification"
EXAMPLE_ARGS = ["--robot", "r4", "--columns", "time=time_s,q=enc*_deg,tau=torque*_Nm", "--angle-unit", "deg"]
"""The command line examples/identification/make_example.py documents for r4-log.csv."""
TAU_NOISE = 0.3
"""[N m] white noise on the drives' torques, as tests/test_identification.py."""
HELD_OUT = {"peak_acceleration_g": 20.0, "centre": [0.03, -0.02]}
"""The held-out trajectory: r4-30g's pick-and-place at 20 G about another centre."""


def _run_folder(folder: Path, sc: Scenario, logs: dict, noise: float = TAU_NOISE) -> Path:
    """A pkmlab run folder as `pkmlab run` writes it, its signals and manifest only (the figures are not
    what identification reads): one signals-<controller>.parquet per log, the drives' torques + noise."""
    with rundir.staged_run_dir(folder, False) as stage:
        for k, (name, log) in enumerate(logs.items()):
            cols = {**log.columns(), **log_columns(log, noise, seed=k)}
            meta = {"scenario": sc.name, "controller": name, "decimation": 1}
            pq.write_table(pa.table(cols).replace_schema_metadata({"pkmlab": json.dumps(meta)}),
                           stage / f"signals-{name}.parquet")
        rundir.write_manifest(stage, scenario_toml=sc.to_toml(), seed=0, command=["test"], started=time.time(),
                              ended=time.time())
    return folder


def _held_out(sc: Scenario) -> Scenario:
    return sc.override([f"trajectory.peak_acceleration_g={HELD_OUT['peak_acceleration_g']}",
                        f"trajectory.params.centre={HELD_OUT['centre']}"])


def _rmse_mm(sc: Scenario) -> float:
    b = P.build(sc)
    return P.metrics_of(b, P.closed_loop(b, b.resolved.controllers[0]))["rmse_mm"]


@pytest.fixture(scope="module")
def r4(tmp_path_factory):
    """r4-30g's adaptive controller on the rigid plant (2 cycles, quantised encoders): its run folder
    (torques + 0.3 N m noise) and a held-out run folder (20 G about another centre)."""
    tmp = tmp_path_factory.mktemp("identify")
    sc = rigid_scenario("r4-30g", "dual_space_adaptive")
    b = P.build(sc)
    run = _run_folder(tmp / "run", sc, {"dual_space_adaptive": P.closed_loop(b, b.resolved.controllers[0])})
    hb = P.build(_held_out(sc))
    held_log = P.closed_loop(hb, hb.resolved.controllers[0])
    held = _run_folder(tmp / "held", hb.scenario, {"dual_space_adaptive": held_log})
    return {"tmp": tmp, "sc": sc, "b": b, "run": run, "held": held}


def _invoke(args):
    r = runner.invoke(app, ["identify", "dynamics", *map(str, args)])
    return r, r.output  # stdout and stderr, as a terminal shows them


def test_a_run_folder_to_a_robot_that_reproduces_its_source_on_a_held_out_scenario(r4):
    """The CLI on R4's run folder with --validate: a verified run folder (estimate.json, report.md with its
    figures, robot.toml); the base parameters near the plant's truth (the plate mass within 1 %, the joint
    inertia within 2 %, the Coulomb frictions within 5 %) with their sigma % and bias; and robot.toml -- a
    whole scenario on the identified robot -- runs the held-out trajectory with the source robot's closed-loop
    RMSE within 5 % (measured: the ratio 1.000x, docs/identification.md)."""
    out = r4["tmp"] / "id"
    r, text = _invoke([r4["run"], "--out", out, "--validate", r4["held"]])
    assert r.exit_code == 0, text
    assert rundir.verify_run_dir(out) == []
    assert {p.name for p in out.iterdir()} == {"estimate.json", "report.md", "figures", "robot.toml", "manifest.json"}
    doc = json.loads((out / "estimate.json").read_text())
    p = {q["name"]: q for q in doc["parameters"]}
    assert abs(p["M_p"]["bias_pct"]) < 1 and abs(p["I_act + I_arm"]["bias_pct"]) < 2, text
    assert all(abs(p[f"f_c{j}"]["bias_pct"]) < 5 for j in range(1, 5)), text
    assert all(q["sigma_pct"] > 0 for q in doc["parameters"]) and doc["cond"] < 100
    assert doc["residual_rms_nm"] < 2 * TAU_NOISE and doc["validation"]["relative_pct"] < 3
    assert doc["residual_pct"] < 5 and "model_warning" not in doc
    report = (out / "report.md").read_text()
    for fig in doc["figures"].values():
        assert (out / fig).is_file() and f"({fig})" in report
    # robot.toml: `pkmlab robot` reads it, and `pkmlab run --config` runs it (the same Scenario.from_toml)
    robot, _ = _robot_and_limit(str(out / "robot.toml"))
    base = dict(zip(base_parameters(robot).names, true_base_parameters(robot, base_parameters(robot))))
    for name in ("M_p", "I_act + I_arm", "mr_a", "M_f"):  # the identified values (the frictions: their mean)
        assert base[name] == pytest.approx(p[name]["value"], rel=1e-9)
    assert base["f_c1"] == pytest.approx(np.mean([p[f"f_c{j}"]["value"] for j in range(1, 5)]), rel=1e-9)
    identified = Scenario.from_toml(out / "robot.toml")
    src, ident = _rmse_mm(_held_out(r4["sc"])), _rmse_mm(_held_out(identified))
    print(f"held-out RMSE: source {src:.4f} mm, identified {ident:.4f} mm, ratio {ident / src:.4f}")
    assert abs(ident / src - 1) < 0.05


@pytest.mark.slow
def test_idim_iv_from_the_cli_on_the_run_folder(r4):
    """--method iv: three simulated closed loops of the run folder's scenario as instruments; it converges
    and keeps WLS's accuracy (the truth is the rigid plant's)."""
    doc, fits, _ = identify_dynamics(str(r4["run"]), None, "iv")
    assert doc["method"] == "IDIM-IV" and doc["iv"]["last_change"] < 1e-6 and len(doc["iv"]["history"]) == 4
    p = {q["name"]: q for q in doc["parameters"]}
    assert abs(p["M_p"]["bias_pct"]) < 1 and abs(p["I_act + I_arm"]["bias_pct"]) < 2
    assert fits["fit"][1].shape[1] == 4


def test_the_example_csv_is_what_its_script_writes_and_identifies(tmp_path):
    """examples/identification/r4-log.csv is make_example.py's output byte for byte, and the documented
    command identifies it (a 2 kHz log in degrees: the plate mass within 1 %); its robot.toml is a [robot]
    table (no scenario known) that `pkmlab robot` reads."""
    sys.path.insert(0, str(EXAMPLE))
    try:
        import make_example
    finally:
        sys.path.remove(str(EXAMPLE))
    assert make_example.main(tmp_path / "again.csv").read_bytes() == (EXAMPLE / "r4-log.csv").read_bytes()
    doc, _, text = identify_dynamics(str(EXAMPLE / "r4-log.csv"), "r4", columns=EXAMPLE_ARGS[3], angle_unit="deg")
    assert doc["filter"]["cutoff_hz"] == 100 and doc["filter"]["decimation"] == 4  # the 2 kHz defaults
    m_p = next(q["value"] for q in doc["parameters"] if q["name"] == "M_p")
    assert m_p == pytest.approx(0.495, rel=0.01)
    assert "trajectory" not in text and "[robot]" in text  # no scenario known: the [robot] table alone
    (tmp_path / "robot.toml").write_text(text)
    robot, _ = _robot_and_limit(str(tmp_path / "robot.toml"))
    assert robot.params.moving_mass == pytest.approx(m_p + 2 * robot.params.forearm_mass, rel=1e-9)


def _csv(path: Path, rows: int | None = None, edit=None) -> Path:
    """The example CSV, its first ``rows`` rows, lines changed by ``edit(lines)``."""
    lines = (EXAMPLE / "r4-log.csv").read_text().splitlines()
    lines = lines[:1 + rows] if rows else lines
    if edit:
        edit(lines)
    path.write_text("\n".join(lines) + "\n")
    return path


def _robot_file(folder: Path, **params) -> str:
    """A robot file: R4 with ``params`` changed."""
    path = folder / "robot.toml"
    path.write_text("[robot]\npreset = \"r4\"\n[robot.params]\n" + "".join(f"{k} = {v}\n" for k, v in params.items()))
    return str(path)


def _set_cell(row: int, col: int, value: str):
    def edit(lines):
        cells = lines[row].split(",")
        cells[col] = value
        lines[row] = ",".join(cells)
    return edit


def _drop_column(col: int):
    def edit(lines):
        for i, line in enumerate(lines):
            cells = line.split(",")
            del cells[col]
            lines[i] = ",".join(cells)
    return edit


REFUSALS = {
    "nan": (lambda d: [_csv(d / "a.csv", edit=_set_cell(500, 3, "nan")), *EXAMPLE_ARGS], "NaN"),
    "time back": (lambda d: [_csv(d / "a.csv", edit=_set_cell(600, 0, "0.1000")), *EXAMPLE_ARGS],
                  "strictly increasing"),
    "missing column": (lambda d: [_csv(d / "a.csv", edit=_drop_column(7)), *EXAMPLE_ARGS], "numbered 1..3"),
    "text cell": (lambda d: [_csv(d / "a.csv", edit=_set_cell(9, 2, "oops")), *EXAMPLE_ARGS], "not numeric"),
    "too short": (lambda d: [_csv(d / "a.csv", rows=60), *EXAMPLE_ARGS], "too short"),
    "degrees as radians": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS[:4]], "degrees?"),
    "wrong robot": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS[2:], "--robot", "delta"], "not this robot's log"),
    "other geometry": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS[2:], "--robot", _robot_file(d, forearm_length=0.5)],
                       "geometry does not match"),
    "other geometry that closes": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS[2:], "--robot",
                                              _robot_file(d, arm_length=0.2)], "a negative mass"),
    "mN.m as N.m": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS, "--torque-limit", "0.127"], "above the drives' limit"),
    "saturated": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS, "--torque-limit", "57"], "saturated"),
    "not exciting": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS, "--cond-limit", "10"], "not exciting"),
    "iv without a scenario": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS, "--method", "iv"], "run folder"),
    "no robot for a file": (lambda d: [_csv(d / "a.csv")], "needs --robot"),
    "bad columns option": (lambda d: [_csv(d / "a.csv"), *EXAMPLE_ARGS, "--columns", "angles=q*"], "ROLE=COLUMNS"),
    "not a log": (lambda d: [d / "nope.txt", *EXAMPLE_ARGS], "no such file"),
    "a folder pkmlab did not write": (lambda d: [d], "not a pkmlab run folder"),
}


@pytest.mark.parametrize("case", REFUSALS, ids=list(REFUSALS))
def test_bad_input_is_one_error_line_and_nothing_written(tmp_path, case):
    make, match = REFUSALS[case]
    args = make(tmp_path)
    r, text = _invoke([*args, "--out", tmp_path / "out"])
    assert r.exit_code == 2, text
    assert match in text and "Traceback" not in text and text.strip().startswith("error:"), text
    assert len([line for line in text.splitlines() if line.strip()]) == 1, text
    assert not (tmp_path / "out").exists()


def test_run_folder_refusals(r4, tmp_path):
    """--out . and --out a file; a run folder without signals; several controllers and no --controller;
    --columns given for a run folder; --out the source itself (with --force): each refused in one line, nothing
    written, the user's file and the source intact."""
    afile = tmp_path / "afile.txt"
    afile.write_text("a user's file\n")
    empty = _run_folder(tmp_path / "empty", r4["sc"], {})
    two = _run_folder(tmp_path / "two", r4["sc"], {"a": _log(r4), "b": _log(r4)})
    cases = [([r4["run"], "--out", "."], "--out"), ([r4["run"], "--out", afile], "not a folder"),
             ([empty, "--out", tmp_path / "o"], "no signals"), ([two, "--out", tmp_path / "o"], "--controller"),
             ([r4["run"], "--columns", "q=x*", "--out", tmp_path / "o"], "is for a log file"),
             ([two, "--controller", "c", "--out", tmp_path / "o"], "no log of controller"),
             ([r4["run"], "--out", r4["run"], "--force"], "would replace it")]
    for args, match in cases:
        r, text = _invoke(args)
        assert r.exit_code == 2 and match in text and "Traceback" not in text, (args, text)
        assert not (tmp_path / "o").exists() and afile.read_text() == "a user's file\n"
    assert rundir.verify_run_dir(r4["run"]) == []


def _log(r4):
    return P.closed_loop(r4["b"], r4["b"].resolved.controllers[0])


@pytest.mark.slow
def test_the_bench_part_times_each_step():
    """``bench_identification`` on a short log: the parts add up to the total; the 10 s, 10 kHz figure is
    `pkmlab bench`'s (measured 2.5 s median on the 2-core machine, docs/identification.md)."""
    r = bench.bench_identification(repeats=1, seconds=1.0)
    assert r["samples"] == 10000 and r["rows"] > 0
    assert r["total_s"] == pytest.approx(r["read_s"] + r["filter_regressor_s"] + r["estimate_s"], rel=1e-9)


@pytest.mark.slow
def test_the_rigid_model_s_bias_on_the_elastic_robot(tmp_path):
    """r4-30g's own plant (elastic transmissions at f_1 = 69.4 Hz, the motors' cogging, the passive joints'
    friction) under the adaptive controller, identified with the rigid model: the truth (the plant robot's
    rigid parameters) and each base parameter's bias are recorded, and the bias is far above the rigid
    plant's (measured: M_p +13 %, I_act + I_arm -105 %, M_f +99 %, docs/identification.md's table), as the
    residual is (1.5 N m against 0.3 N m of noise)."""
    d = Scenario.builtin("r4-30g").to_dict()
    d["steps"], d["comparison"] = [], {}
    d["controllers"] = [c for c in d["controllers"] if c["name"] == "dual_space_adaptive"]
    sc = Scenario.from_dict(d, "r4-30g, adaptive only")
    b = P.build(sc)
    run = _run_folder(tmp_path / "elastic", sc, {"dual_space_adaptive": P.closed_loop(b, b.resolved.controllers[0])},
                      noise=0.0)
    doc, _, _ = identify_dynamics(str(run), None)
    assert doc["truth_source"].startswith("the plant's robot") and "'elastic'" in doc["truth_source"]
    bias = {q["name"]: q["bias_pct"] for q in doc["parameters"]}
    for name, v in bias.items():
        print(f"{name:16s} bias {v:+8.2f} %")
    assert all(math.isfinite(v) for v in bias.values())
    assert abs(bias["M_p"]) > 5 and abs(bias["I_act + I_arm"]) > 20
    assert doc["residual_rms_nm"] > 3 * TAU_NOISE
    # and the command says so: a residual above MODEL_FIT_PCT of the torques is a model that does not fit
    assert doc["residual_pct"] > 5 and "unexplained" in doc["model_warning"]


@pytest.mark.slow
def test_a_user_five_leg_delta_reproduces_its_source_on_a_held_out_scenario(tmp_path):
    """The 5-leg Delta of tests/test_identification.py as a user's [robot] table: identified from its run
    folder (torque noise 0.3 N m), its robot.toml runs the held-out trajectory within 5 % of the source's
    closed-loop RMSE (measured: ratio 1.007)."""
    from test_identification import PENTA_TABLE

    sc = rigid_scenario("r4-30g", "dual_space_adaptive", robot=PENTA_TABLE)
    b = P.build(sc)
    run = _run_folder(tmp_path / "run", sc, {"dual_space_adaptive": P.closed_loop(b, b.resolved.controllers[0])})
    doc, _, text = identify_dynamics(str(run), None)
    assert len(doc["parameters"]) == 14 and abs(doc["parameters"][0]["bias_pct"]) < 1
    (tmp_path / "robot.toml").write_text(text)
    src, ident = _rmse_mm(_held_out(sc)), _rmse_mm(_held_out(Scenario.from_toml(tmp_path / "robot.toml")))
    print(f"5-leg Delta held-out RMSE: source {src:.4f} mm, identified {ident:.4f} mm, ratio {ident / src:.4f}")
    assert abs(ident / src - 1) < 0.05


@pytest.mark.parametrize("robot", ["r4", "par2"])
def test_the_identified_robot_file_has_the_identified_base_parameters(tmp_path, robot):
    """``identified.robot_params`` and ``robot_table``: a [robot] table written as a robot file, read back
    by `pkmlab robot`'s loader, whose base parameters are the given ones (the frictions: their mean over
    the motors; the regrouped standard parameters keep the nominal values), and a negative one keeps
    the nominal value."""
    import tomli_w

    from pkmlab.identification.identified import robot_params, robot_table

    nominal, _ = _robot_and_limit(robot)
    bp = base_parameters(nominal)
    rng = np.random.default_rng(3)
    target = true_base_parameters(nominal, bp) * rng.uniform(0.8, 1.2, bp.rank)
    params, notes = robot_params(nominal, bp, target)
    (tmp_path / "robot.toml").write_text(tomli_w.dumps({"robot": robot_table(nominal, params, "x")}))
    back, _ = _robot_and_limit(str(tmp_path / "robot.toml"))
    got = dict(zip(bp.names, true_base_parameters(back, bp)))
    want = dict(zip(bp.names, target))
    for name in bp.names:
        if name[:3] in ("f_v", "f_c"):
            assert got[name] == pytest.approx(np.mean([want[k] for k in bp.names if k[:3] == name[:3]]), rel=1e-9)
        else:
            assert got[name] == pytest.approx(want[name], rel=1e-9), name
    assert any(v.startswith("nominal") for v in notes.values())
    low = target.copy()
    low[0] = -1.0  # a plate mass that came out negative
    params, notes = robot_params(nominal, bp, low)
    assert params.plate_mass == nominal.params.plate_mass and "< 0" in notes["plate_mass"]
