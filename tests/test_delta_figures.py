"""Figures and report sections of the Delta-family scenarios, on short real closed-loop runs."""

from __future__ import annotations

import re

import matplotlib
import numpy as np
import pytest

import pkmlab
from pkmlab.report import figures as F
from pkmlab.report import figures as FF
from pkmlab.report import paper_sections as R
from pkmlab.analysis.comparison import by_role, paper_results
from pkmlab.scenarios import Scenario

PNG = b"\x89PNG\r\n\x1a\n"


def _is_png(path) -> bool:
    with open(path, "rb") as f:
        head = f.read(8)
    return head == PNG and path.stat().st_size > 2000


SHORT_SETS = ["trajectory.cycles=1", "protocol.settle_time_s=0.05"]


def _result(name, sets):
    """A built-in scenario through the pipeline, as the figure and report sections read it."""
    r = pkmlab.run(Scenario.builtin(name).override(sets))
    d, exp = by_role(r)
    return d, exp


@pytest.fixture
def low_dpi():
    """The tests check that figures are written, not their resolution: render at 50 dpi (faster)."""
    with matplotlib.rc_context({"savefig.dpi": 50}):
        yield


@pytest.fixture(scope="module")
def runs():
    grid = ["steps.kffc_sweep.params.grid=[0.55, 0.75, 0.95]"]
    r20, e20 = _result("r4-20g-payload", SHORT_SETS + grid)
    # r4-30g's not-retuned feedforward at the K_ffc tuned above (the built-in takes the full r4-20g-payload's)
    r30, e30 = _result("r4-30g", SHORT_SETS + grid + [
        f"controllers.dual_space_ff_not_retuned.gains.k_ffc={r20['k_ffc_tuned']}", "comparison.change_from=\"\""])
    # a 1 s version of the 100 G oscillation (the scenario's is 20 s)
    r100, e100 = _result("r4-100g", ["protocol.settle_time_s=0.05", "trajectory.params.duration=1.0"])
    rd, ed = _result("delta-adept", SHORT_SETS)
    return {"r20": (r20, e20), "r30": (r30, e30), "r100": (r100, e100), "delta": (rd, ed)}


def test_envelope_keeps_extremes_in_time_order():
    t = np.linspace(0.0, 20.0, 200_001)
    y = np.sin(2 * np.pi * 22.3 * t) * np.sin(np.pi * t / 20.0) ** 2
    tt, yy = F.envelope(t, y, 1000)
    assert tt.size <= 2 * 1000 + 2 and tt.size >= 1000
    assert np.all(np.diff(tt) >= 0)
    assert yy.max() == y.max() and yy.min() == y.min()
    tc, lo, hi = F.band(t, y, 400)
    assert tc.size == 400 and np.all(lo <= hi)
    assert hi.max() == y.max() and lo.min() == y.min()
    # 50 ms windows hold a full 22.3 Hz period: the band's top is the amplitude envelope
    k = np.argmin(np.abs(tc - 10.0))
    assert hi[k] == pytest.approx(1.0, abs=1e-3)
    # short signals are returned as they are
    tt, yy = F.envelope(t[:100], y[:100], 1000)
    assert np.array_equal(yy, y[:100])


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_figure_functions_options(runs, tmp_path, low_dpi):
    """What the scenario sets do not exercise: explicit labels, the default labels, a bad label."""
    r20, e20 = runs["r20"]
    t0 = r20["reference_info"]["settle_time_s"]
    logs = r20["logs"]
    p = F.cartesian_errors(logs, tmp_path / "b.png", t0, labels=["pd"], stop_windows=r20["cycle"].stop_windows)
    assert _is_png(p) and p == tmp_path / "b.png"
    assert F._labels(logs, None) == ["dual_space_ff", "dual_space_adaptive"]
    assert F._labels({"x": None}, None) == ["x"]
    with pytest.raises(KeyError):
        F.cartesian_tracking(logs, tmp_path / "x.png", t0, labels=["no_such_controller"])
    assert not (tmp_path / "x.png").exists()


@pytest.mark.slow(reason="about 5 s on the 2-core machine")
def test_scenario_figure_sets(runs, tmp_path, low_dpi):
    """Every figure function, through the per-scenario writers; what the real runs' figures show."""
    fig_dir = tmp_path / "figures"
    with FF.capture_figures() as figs:
        f20 = F.write_r4_figures(*runs["r20"], fig_dir, "r4_20g_payload_")
        f30 = F.write_r4_figures(*runs["r30"], fig_dir, "r4_30g_")
        f100 = F.write_r4_100g_figures(*runs["r100"], fig_dir, "r4_100g_")
        fd = F.write_delta_figures(*runs["delta"], fig_dir, "delta_adept_", formats=("pdf",))
        by_name = {p.name: f for p, f in figs}
        _check_real_figures(by_name, runs)
    # the adaptive runs the paper's gains: no second adaptive ("paper gains") figure
    assert set(f20) == {"tracking", "errors", "torques", "kffc_sweep", "adaptation"}
    assert f20["tracking"] == "figures/r4_20g_payload_fig12_tracking.png"
    assert f20["errors"].endswith("fig13_errors.png") and f20["torques"].endswith("fig14_torques.png")
    assert f30["tracking"].endswith("r4_30g_fig15_tracking.png") and f30["errors"].endswith("fig16_errors.png")
    assert f30["torques"].endswith("fig17_torques.png")
    assert f100["tracking"].endswith("fig18_vertical_tracking.png")
    assert f100["acceleration"].endswith("fig19_vertical_acceleration.png")
    assert {"tracking", "errors", "torques", "adaptation"} <= set(fd)
    all_paths = [*f20.values(), *f30.values(), *f100.values(), *fd.values()]
    assert len(set(all_paths)) == len(all_paths)  # two scenarios share the directory without clashes
    for rel in all_paths:
        assert _is_png(tmp_path / rel), rel
        pdf = (tmp_path / rel).with_suffix(".pdf")
        if "delta_adept_" in rel:  # formats=("pdf",) for this one only
            assert pdf.read_bytes()[:5] == b"%PDF-" and pdf.stat().st_size < 1_000_000, rel
        else:
            assert not pdf.exists(), rel


def _check_real_figures(figs: dict, runs):
    """The Delta's plane motion: its Y error and Y position panels are noted as identically ~0, not
    autoscaled to the 1e-13 mm of rounding noise; the R4's 3D motion keeps every axis; labels are
    readable; the 100 G torques have a panel per motor and a zoom."""
    for name in ("delta_adept_errors.png", "delta_adept_tracking.png"):
        ax_x, ax_y, ax_z = figs[name].axes
        assert any(FF.NEAR_ZERO_TAG in t.get_text() for t in ax_y.texts), name
        assert np.diff(ax_y.get_ylim())[0] == pytest.approx(np.diff(ax_x.get_ylim())[0], rel=0.05)
        assert not ax_x.texts and not ax_z.texts
    for name in ("r4_20g_payload_fig13_errors.png", "r4_20g_payload_fig12_tracking.png"):
        assert not any(ax.texts for ax in figs[name].axes), name
    for name, fig in figs.items():
        for ax in fig.axes:
            leg = ax.get_legend()
            for t in (leg.get_texts() if leg else []):
                assert "_" not in re.sub(r"\$[^$]*\$", "", t.get_text()), (name, t.get_text())
    tau = figs["r4_100g_torques.png"]
    n_motors = runs["r100"][0]["logs"]["dual_space_ff"].tau_applied.shape[1]
    assert len(tau.axes) == n_motors + 1
    zoom = tau.axes[-1]
    assert [ln.get_label() for ln in zoom.lines if ln.get_label().startswith("motor")] == [
        f"motor {i + 1}" for i in range(n_motors)]
    f_hz = runs["r100"][0]["reference_info"]["frequency_hz"]
    assert np.diff(zoom.get_xlim())[0] == pytest.approx(3 / f_hz, rel=0.05)


def test_r4_table_sections(runs):
    paper = paper_results()
    r20, e20 = runs["r20"]
    r30, e30 = runs["r30"]
    figs = {"kffc_sweep": "figures/k.png", "tracking": "figures/t.png"}
    s20 = R.r4_table_section("r4-20g-payload", r20, paper["r4-20g-payload"], figs, e20)
    m = r20["metrics"]
    ad, ff = m["dual_space_adaptive"]["rmse_mm"], m["dual_space_ff"]["rmse_mm"]
    assert "Table IV" in s20
    assert "| Performance | Adaptive (paper) | Adaptive (pkmlab) | FF (paper) | FF (pkmlab) |\n" in s20
    assert "paper gains" not in s20
    assert "FF retuned" not in s20
    assert f"| RMSE [mm] | 1.33 | {ad:.3f} | 1.70 | {ff:.3f} |" in s20
    assert "paper 1.33 / 1.70 = 0.78" in s20
    assert f"pkmlab {ad:.3f} / {ff:.3f} = {ad / ff:.2f}" in s20
    line = next(x for x in s20.splitlines() if x.startswith("- Adaptive RMSE / tuned FF RMSE"))
    verdict = line.split(f"= {ad / ff:.2f}:")[1]
    assert ("beats it" if ad / ff < 0.995 else "does not beat" if ad / ff > 1.005 else "matches") in verdict
    assert f"| K_ffc [kg] | - | - | 0.825 | {r20['k_ffc_tuned']:.3f} |" in s20
    assert f"{m['pd']['rmse_mm']:.3f} mm" in s20
    # the elastic robot's absolute errors are fitted on the training evidence, not "not comparable"
    assert ("fitted jointly on the training half" in s20 and "not comparable" not in s20) if e20.elastic \
        else "not comparable" in s20
    assert "![Feedforward RMSE against K_ffc](figures/k.png)" in s20
    assert f"{m['dual_space_adaptive']['m_tot_hat_kg']:.3f}" in s20
    assert f"{r20['reference_info']['cycle_time_s']:.3f} s" in s20

    # the whole paper dict is accepted too; the table and figure numbers are the caller's (the scenario's)
    s30 = R.r4_table_section("r4-30g", r30, paper, {}, e30, table="V", fig_numbers=(15, 16, 17))
    m = r30["metrics"]
    assert "Table V" in s30 and "| FF retuned (pkmlab) |" in s30
    ad, ff, rt = (m[k]["rmse_mm"] for k in ("dual_space_adaptive", "dual_space_ff", "dual_space_ff_retuned"))
    assert "paper 1.40 / 2.40 = 0.58" in s30
    assert f"{ad:.3f} / {ff:.3f} = {ad / ff:.2f}" in s30
    assert f"{ff:.3f} / {rt:.3f} = {ff / rt:.2f}" in s30
    assert f"{ad:.3f} / {rt:.3f} = {ad / rt:.2f}" in s30
    assert f"| K_ffc [kg] | - | - | 0.825 | {r20['k_ffc_tuned']:.3f} | {r30['k_ffc_tuned']:.3f} |\n" in s30


def test_change_100g_and_delta_sections(runs):
    paper = paper_results()
    r20, _ = runs["r20"]
    r30, _ = runs["r30"]
    s = R.r4_change_section(r20, r30, paper)
    a20, a30 = r20["metrics"]["dual_space_adaptive"]["rmse_mm"], r30["metrics"]["dual_space_adaptive"]["rmse_mm"]
    f20, f30 = r20["metrics"]["dual_space_ff"]["rmse_mm"], r30["metrics"]["dual_space_ff"]["rmse_mm"]
    assert "1.33 -> 1.40 (x1.05)" in s and "1.70 -> 2.40 (x1.41)" in s
    assert f"{a20:.3f} -> {a30:.3f} (x{a30 / a20:.2f})" in s
    assert f"{f20:.3f} -> {f30:.3f} (x{f30 / f20:.2f})" in s
    assert ("as in the paper" if a30 / a20 < f30 / f20 else "unlike the paper") in s

    r100, _ = runs["r100"]
    m = r100["metrics"]["dual_space_ff"]
    s = R.r4_100g_section(r100, paper["r4-100g"], {"tracking": "figures/18.png"})
    assert "Figs 18-19" in s and "(limit 127)" in s
    assert f"| Peak plate acceleration as the encoders see it [G] (asked 100; Fig. 19) | 100 | " \
           f"{m['peak_acceleration_encoder_g']:.2f}" in s
    assert f"| Achieved peak acceleration of the true plate [G] (asked 100) | - (no figure shows it) | " \
           f"{m['peak_acceleration_g']:.2f}" in s
    assert f"| RMSE [mm] | - | {m['rmse_mm']:.3f} |" in s
    assert f"{m['torque_peak_nm']:.1f}" in s and "![Fig. 18: vertical tracking](figures/18.png)" in s
    assert f"{r100['reference_info']['frequency_hz']:.2f}" in s

    rd, ed = runs["delta"]
    s = R.delta_section(rd, {}, ed)
    m = rd["metrics"]
    assert "| Performance | FF | Adaptive | Joint PD |" in s
    assert f"(limit {ed.actuator.torque_limit:g})" in s
    assert (f"| RMSE [mm] | {m['dual_space_ff']['rmse_mm']:.3f} | {m['dual_space_adaptive']['rmse_mm']:.3f} | "
            f"{m['pd']['rmse_mm']:.3f} |") in s
    assert f"effective {rd['truth']['m_tot_effective_kg']:.3f} kg" in s
