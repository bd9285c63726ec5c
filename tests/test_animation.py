"""The run folder's animation (report/figures/animation.py): the robot drawn is the log's true state,
the GIF is what it says (frames, size, scales on the frame), and a missing renderer or a broken log
costs the animation only, said in one line."""

from __future__ import annotations

import copy
import json
import sys
from types import SimpleNamespace

import numpy as np
import pytest
from PIL import Image

from pkmlab.errors import ConfigError
from pkmlab.report import writer as W
from pkmlab.report.figures import animation as A
from pkmlab.robots.delta_family import R4, Delta, DeltaFamily
from pkmlab.robots.delta_parameters import delta_params
from pkmlab.robots.par2 import Par2
from pkmlab.robots.points import leg_points
from pkmlab.scenarios.schema import Scenario
from pkmlab.studies import pipeline as P


@pytest.fixture(scope="module")
def par2():
    return P.run(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"]))


@pytest.fixture(scope="module")
def delta():
    return P.run(Scenario.builtin("delta-adept").override(["trajectory.cycles=1"]))


@pytest.mark.parametrize("robot, points", [
    (R4(), [[0.05, -0.03, -0.54], [-0.1, 0.1, -0.5]]),
    (Delta(), [[0.1, 0.0, -0.8], [0.0, -0.12, -0.78]]),
    (Delta(delta_params(leg_heights=(0.0, 0.02, -0.01), base_radii=(0.2, 0.21, 0.19))), [[0.05, 0.02, -0.8]]),
    (Par2(), [[0.1, -0.68], [-0.15, -0.7]]),
])
def test_the_legs_drawn_close_at_the_models_joint_angles(robot, points):
    """Pivot -> elbow is an arm, elbow -> attachment a forearm, at the angles the model's IK gives."""
    x = np.array(points)
    q = np.array([robot.inverse_kinematics(p) for p in x])
    pivots, elbows, attach = leg_points(robot, x, q)
    p = robot.params
    lf = p.forearm_length if isinstance(robot, DeltaFamily) else p.rod_length
    np.testing.assert_allclose(np.linalg.norm(elbows - pivots, axis=-1), p.arm_length, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(attach - elbows, axis=-1), lf, rtol=1e-9)
    np.testing.assert_allclose(attach.mean(axis=1), x, atol=1e-12)  # symmetric attachments about the plate


def test_each_frame_draws_the_logged_true_state(delta):
    fr = A.frames(delta, n_frames=8)
    log = delta.runs["dual_space_ff"].log
    cv = A.Canvas(fr)
    P3 = fr.projection
    L = delta.resolved.robot_params.arm_length
    for k in (0, 5):
        cv.draw(k)
        row = fr.rows[k]
        assert abs(log.t[row] - fr.t[k]) <= log.t[1] - log.t[0]
        np.testing.assert_allclose(fr.plate[k], log.x_true[row])
        # the plate drawn: its attachments about the true plate, projected
        drawn = np.column_stack(cv.plate.get_data())[:-1]
        np.testing.assert_allclose(drawn.mean(axis=0), P3 @ log.x_true[row], atol=1e-12)
        np.testing.assert_allclose(np.column_stack(cv.ref_mark.get_data())[0], P3 @ log.x_ref[row], atol=1e-12)
        # the arms drawn: the robot's arm length in 3D, no longer than it once projected
        arms = np.column_stack(cv.arms.get_data()).reshape(-1, 3, 2)
        np.testing.assert_allclose(np.linalg.norm(fr.elbows[k] - fr.pivots, axis=1), L)
        assert np.all(np.linalg.norm(arms[:, 1] - arms[:, 0], axis=1) <= L + 1e-12)
        # the error vector: from the reference to reference + N (true - reference), in mm
        i, j = fr.axes
        end = 1e3 * (log.x_ref[row] + fr.error_scale * (log.x_true[row] - log.x_ref[row]))
        np.testing.assert_allclose(np.column_stack(cv.err.get_data())[1], end[[i, j]])
    assert fr.axis_names == ("X", "Z")  # the Adept cycle moves in the X-Z plane
    assert fr.controller == "Dual-space feedforward" and fr.error_scale >= 10  # 0.1 mm errors on a 305 mm path


def test_the_gif_has_its_frames_and_states_its_scales(par2, tmp_path):
    path = A.write_animation(par2, tmp_path / "a.gif", n_frames=12, error_scale=5.0)
    assert path.stat().st_size <= 5e6
    with Image.open(path) as im:
        assert im.n_frames == 12
        first = np.asarray(im.convert("L"), dtype=float)
        assert first.shape == (320, 480) and first.std() > 10  # not blank
        assert im.info["duration"] == A.FRAME_MS
    fr = A.frames(par2, n_frames=12, error_scale=5.0)
    cv = A.Canvas(fr)
    texts = " ".join(t.get_text() for t in cv.fig.texts)
    t0, t1 = A.window(par2, par2.runs["pd"].log)
    assert (t0, t1) == (0.0, pytest.approx(0.4))  # one cycle of the 0.4 s pick-and-place
    assert "errors x 5" in texts and f"slowed x {12 * A.FRAME_MS / 1000 / (t1 - t0):.3g}" in texts
    assert "par2-20g" in texts and "PD" in texts  # the comparison's first column
    assert cv.clock(3) == f"t = {fr.t[3]:.4f} s"


def test_the_window_is_the_cycle_of_the_fault_or_the_oscillations_peak():
    t = np.arange(0.0, 2.0, 1e-3)
    log = SimpleNamespace(t=t, estop=None, xdd_ref=np.column_stack([0 * t, 0 * t, np.exp(-(t - 1.0) ** 2)]))
    cyc = SimpleNamespace(cycle_time=0.4, n_cycles=4)
    res = SimpleNamespace(scenario=SimpleNamespace(protocol=SimpleNamespace(settle_time_s=0.3)), cycle=cyc,
                          reference_info={}, resolved=SimpleNamespace(faults=()))
    assert A.window(res, log) == (0.3, pytest.approx(0.7))
    res.resolved.faults = (SimpleNamespace(start_s=1.25),)  # in the third cycle
    assert A.window(res, log) == (pytest.approx(1.1), pytest.approx(1.5))
    res.resolved.faults, res.cycle, res.reference_info = (), None, {"frequency_hz": 10.0}
    assert A.window(res, log) == (pytest.approx(0.85), pytest.approx(1.15))  # three periods about the peak at 1 s
    log.xdd_ref = np.column_stack([0 * t, 0 * t, t])  # the peak at the end: the last three periods
    assert A.window(res, log) == (pytest.approx(t[-1] - 0.3), pytest.approx(t[-1]))


def test_animation_off_or_a_missing_renderer(par2, tmp_path, monkeypatch):
    off = copy.copy(par2)
    off.scenario = par2.scenario.override(["outputs.animation=false"])
    assert W.write_animation(off, tmp_path) == {} and not (tmp_path / "figures" / "animation.gif").exists()
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(A.RendererMissing, match="Pillow") as e:
        A.write_animation(par2, tmp_path / "a.gif", n_frames=4)
    assert "\n" not in str(e.value) and not (tmp_path / "a.gif").exists()
    problems = []  # in a run folder: one line in its problems, the run's other files unaffected
    W.guarded(problems, "animation", lambda: W.write_animation(par2, tmp_path))
    assert [p["what"] for p in problems] == ["animation"] and problems[0]["error"].startswith(
        "RendererMissing: animation: Pillow (PIL) is not installed")


def test_a_broken_log_costs_the_animation_only(par2, tmp_path):
    broken = copy.copy(par2)
    broken.runs = dict(par2.runs)
    run = copy.copy(par2.runs["pd"])
    run.log = copy.copy(run.log)
    run.log.x_true = run.log.x_true.copy()
    run.log.x_true[100:200] = np.nan
    broken.runs["pd"] = run
    w = W.write_run(broken, tmp_path)
    probs = [p for p in w["problems"] if p["what"] == "animation"]
    assert len(probs) == 1 and "no finite true state" in probs[0]["error"] and "\n" not in probs[0]["error"]
    assert json.loads((tmp_path / "metrics.json").read_text())["problems"] == w["problems"]
    assert "Not written: animation" in (tmp_path / "report.md").read_text()
    assert not (tmp_path / "figures" / "animation.gif").exists()
    assert (tmp_path / "figures" / "fig08_tracking.png").exists()  # the other figures are written


def test_a_good_run_folder_links_its_animation(par2, tmp_path):
    res = copy.copy(par2)
    res.scenario = par2.scenario.override(["outputs.animation_frames=6", "outputs.animation_controller=dual_mode"])
    figs = W.write_animation(res, tmp_path)
    assert figs == {"animation": "figures/animation.gif"}
    with Image.open(tmp_path / figs["animation"]) as im:
        assert im.n_frames == 6
    section = W.report_section(res, figs)
    assert "(figures/animation.gif)" in section


@pytest.mark.parametrize("setting, field", [
    ("outputs.animation_frames=1", "outputs.animation_frames"),
    ("outputs.animation_error_scale=-2", "outputs.animation_error_scale"),
    ("outputs.animation=1", "outputs.animation"),
    ("outputs.animation_controller=nobody", "outputs.animation_controller"),
])
def test_a_bad_animation_option_is_one_line_naming_it(setting, field):
    with pytest.raises(ConfigError) as e:
        Scenario.builtin("par2-20g").override([setting])
    assert field in str(e.value) and "\n" not in str(e.value)
    assert Scenario.builtin("par2-20g").outputs.animation_frames == A.FRAMES  # the schema's default is the module's
