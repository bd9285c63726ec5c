"""The pkmlab command: outputs of `run`, and bad input as one-line errors with nothing half-written."""

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pkmlab.cli import app

runner = CliRunner()


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("cli") / "par2"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out)])
    assert r.exit_code == 0, r.output
    return out


def test_list_names_the_scenarios():
    r = runner.invoke(app, ["list"])
    assert r.exit_code == 0 and "par2-20g" in r.output and "Table III" in r.output


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_run_writes_metrics_signals_figures_report(run_dir):
    m = json.loads((run_dir / "metrics.json").read_text())
    assert m["scenario"] == "par2-20g" and m["robot"] == "par2" and m["peak_acceleration_g"] == 20
    for c in ("pd", "dual_mode"):
        for k in ("error_peaks_deg", "stop_point_errors_deg", "rmse_deg", "torque_peak_nm", "peak_acceleration_g", "saturated"):
            assert k in m["controllers"][c]
        cols = pq.read_table(run_dir / f"signals-{c}.parquet").column_names
        for k in ("t", "q_ref_1", "q_meas_2", "q_true_1", "qd_est_1", "qd_true_2", "tau_applied_1"):
            assert k in cols
    assert "a_hat_4" in pq.read_table(run_dir / "signals-dual_mode.parquet").column_names
    assert m["paper"]["pd"]["error_peaks_deg"] == [-4.15, 3.3]
    for f in ("fig08_tracking", "fig09_errors", "fig10_torques", "velocity_estimates", "estimator_sweep"):
        assert (run_dir / "figures" / f"{f}.png").stat().st_size > 10_000
    report = (run_dir / "report.md").read_text()
    assert "Table III" in report and "[-4.15, +3.30]" in report


def _one_line_error(r):
    assert r.exit_code != 0
    lines = [x for x in r.output.splitlines() if x.strip() and "━" not in x and "starting" not in x]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert "Traceback" not in r.output


def test_unknown_scenario(tmp_path):
    r = runner.invoke(app, ["run", "par3-99g", "--out", str(tmp_path / "x")])
    _one_line_error(r)
    assert "par3-99g" in r.output and not (tmp_path / "x").exists()


def test_non_empty_out_refused_unless_force(run_dir):
    before = (run_dir / "metrics.json").read_text()
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(run_dir)])
    _one_line_error(r)
    assert "--force" in r.output and (run_dir / "metrics.json").read_text() == before


def test_unreachable_point_leaves_nothing(tmp_path):
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(tmp_path / "far"), "--peak-acceleration-g", "70"])
    _one_line_error(r)
    assert "workspace" in r.output and "point (" in r.output
    assert list(tmp_path.iterdir()) == []


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_r4_run_writes_tables_iv_outputs(tmp_path):
    out = tmp_path / "r4"
    r = runner.invoke(app, ["run", "r4-20g-payload", "--out", str(out), "--cycles", "1"])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["scenario"] == "r4-20g-payload" and m["robot"] == "r4" and m["payload_kg"] == 0.2
    for c in ("dual_space_ff_tuned", "dual_space_adaptive"):
        for k in ("error_peaks_xy_mm", "error_peaks_z_mm", "rmse_mm", "torque_peak_nm", "peak_acceleration_g", "saturated"):
            assert k in m["controllers"][c]
    assert {"m_tot_hat_kg", "i_tot_hat_kgm2"} <= set(m["controllers"]["dual_space_adaptive"])
    assert m["controllers"]["dual_space_ff_tuned"]["k_ffc"] == m["k_ffc_tuned_kg"]
    cols = pq.read_table(out / "signals-dual_space_adaptive.parquet").column_names
    for k in ("t", "x_ref_1", "x_est_3", "x_true_2", "xd_est_1", "tau_applied_4", "theta_hat_1", "theta_hat_2"):
        assert k in cols
    for f in ("fig12_tracking", "fig13_errors", "fig14_torques", "kffc_sweep", "adaptive_estimates"):
        assert (out / "figures" / f"{f}.png").stat().st_size > 10_000
    report = (out / "report.md").read_text()
    assert "Table IV" in report and "1.33" in report


def test_list_names_every_paper_scenario():
    r = runner.invoke(app, ["list"])
    for name in ("par2-20g", "r4-20g-payload", "r4-30g", "r4-100g", "delta-adept"):
        assert name in r.output
