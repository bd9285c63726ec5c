"""Gains for any robot (issue 15): ``gains = "auto"`` places a controller's feedback by the margins design
the built-in scenarios' gains come from, on the scenario's own robot and plant; ``pkmlab gains`` prints and
writes them; the Dual Mode's model and the dual-space controllers' model gains default to the robot; and
the README's "A robot of your own" recipe, followed as written, runs a Delta-family robot and a five-bar.

The placements cost 5-20 s each (memoised per process): the module shares them through the memo."""

from __future__ import annotations

import dataclasses
import json
import re
import shlex
import tomllib
from pathlib import Path

import pytest
import tomli_w
from typer.testing import CliRunner

from pkmlab.blocks import ControllerKind
from pkmlab.cli import app
from pkmlab.control import margins as mg
from pkmlab.control.dual_mode import DualModeModel
from pkmlab.control.pd import JointPD, PDGains
from pkmlab.analysis import margins as smg
from pkmlab.studies import pipeline as P
from pkmlab.scenarios import Scenario, resolve
from pkmlab.scenarios import registry as R
from pkmlab.scenarios import schema as S
from pkmlab.scenarios.tables import ScenarioError

ROOT = Path(__file__).resolve().parent.parent
runner = CliRunner()

# ---------------------------------------------------------------------------------------------------
# The README's recipe, read from the README
# ---------------------------------------------------------------------------------------------------

_README = (ROOT / "README.md").read_text()
RECIPE = _README[_README.index("**A robot of your own**"):_README.index("**A controller**")]
COMMANDS = [line.split("#", 1)[0].strip() for line in re.findall(r"```sh\n(.*?)```", RECIPE, re.S)[0].splitlines()
            if line.strip()]
EDITS = [tomllib.loads(b) for b in re.findall(r"```toml\n(.*?)```", RECIPE, re.S)]
STEP_3 = 'In every `[[controllers]]`, replace its `[controllers.gains]` table by `gains = "auto"`.'
FIVE_BAR_STEP_3 = "in step 3 also delete the Dual Mode's `[controllers.model]` table"


def _before(name: str):
    """A built-in scenario on its robot before issue 17's fit (analysis/inference.py's variants)."""
    from pkmlab.analysis.inference import before_issue_17

    return Scenario.builtin(name).override(before_issue_17(name))


def _merge(d: dict, patch: dict) -> None:
    """The recipe's TOML block applied to the copy: its tables' keys replace the copy's."""
    for k, v in patch.items():
        if isinstance(v, dict) and isinstance(d.get(k), dict):
            _merge(d[k], v)
        else:
            d[k] = v


def _edit(text: str, patch: dict, five_bar: bool) -> str:
    """Steps 1-3 on the copy: the block's tables, then step 3 (and the five-bar's model table deleted)."""
    d = tomllib.loads(text)
    _merge(d, patch)
    for c in d["controllers"]:
        c["gains"] = "auto"
        if five_bar and c["kind"] == "dual_mode":
            del c["model"]
    return tomli_w.dumps(d)


def test_the_recipe_reads_as_the_test_follows_it():
    """The README holds what the recipe test does: the commands, step 3's words, the two example blocks."""
    assert [c.split()[:2] for c in COMMANDS] == [["pkmlab", "show"], ["pkmlab", "robot"], ["pkmlab", "gains"],
                                                 ["pkmlab", "run"]]
    assert COMMANDS[0] == "pkmlab show delta-adept > my-delta.toml"
    flat = " ".join(RECIPE.split())
    assert STEP_3 in flat and FIVE_BAR_STEP_3 in flat and "from `par2-20g` (`my-five-bar` for `my-delta`" in flat
    assert [(e["name"], e["robot"]["name"]) for e in EDITS] == [("my-delta",) * 2, ("my-five-bar",) * 2]
    assert "workspace_box" in EDITS[0]["supervisor"] and "centre" in EDITS[1]["trajectory"]["params"]


@pytest.mark.slow(reason="about 12 s on the 2-core machine")
@pytest.mark.parametrize("five_bar", [False, True], ids=["delta", "five_bar"])
def test_readme_recipe_runs_as_written(five_bar, tmp_path, monkeypatch):
    """Copy, edit as steps 1-3 say, `pkmlab robot`, `pkmlab gains`, `pkmlab run`: every command exits 0,
    the run finishes every controller with errors far below the cycle, and the report says the gains were
    placed by the margins design on this robot (no PAR2 inertia)."""
    monkeypatch.chdir(tmp_path)
    cmds = [c.replace("delta-adept", "par2-20g").replace("my-delta", "my-five-bar") if five_bar else c for c in COMMANDS]
    name = "my-five-bar" if five_bar else "my-delta"
    for cmd in cmds:
        args = shlex.split(cmd)[1:]
        target = None
        if ">" in args:
            target = Path(args[args.index(">") + 1])
            args = args[:args.index(">")]
        r = runner.invoke(app, args)
        assert r.exit_code == 0, (cmd, r.output)
        if target is not None:
            target.write_text(_edit(r.stdout, EDITS[int(five_bar)], five_bar))
        if args[0] == "gains":
            assert "GM" in r.output and "worst" in r.output, r.output
    run = tmp_path / f"{name}-run"
    metrics = json.loads((run / "metrics.json").read_text())
    assert metrics["result"] == "ok" and metrics["unfinished"] == {}
    assert set(metrics["controllers"]) == {c["name"] for c in tomllib.loads((tmp_path / f"{name}.toml").read_text())["controllers"]}
    for c, m in metrics["controllers"].items():
        assert m["finished"] and not m["saturated"], c
        # converged: errors far below the cycle's size (five-bar: degrees of a ~40 deg swing; Delta: mm of 250 mm)
        assert (m["rmse_deg"] < 3.0) if five_bar else (m["rmse_mm"] < 1.0), (c, m)
    report = (run / "report.md").read_text()
    assert ("feedback placed by the margins design on this robot, my-five-bar" if five_bar else
            "controllers with gains placed by the margins design on this robot") in report
    assert "0.25 kg m^2" not in report and "the scenario's gains" not in report
    res = resolve(Scenario.from_toml(tmp_path / f"{name}.toml"))
    assert all(rc.auto.get("w_rad_s") for rc in res.controllers) and res.robot_name == name


# ---------------------------------------------------------------------------------------------------
# The design: the same as the built-ins', true on the user's robot, different from PAR2's
# ---------------------------------------------------------------------------------------------------

def _auto(name_or_sc, edit=None, five_bar=False) -> Scenario:
    sc = Scenario.builtin(name_or_sc) if isinstance(name_or_sc, str) else name_or_sc
    text = sc.to_toml()
    if edit is not None:
        return Scenario.from_text(_edit(text, edit, five_bar))
    d = tomllib.loads(text)
    for c in d["controllers"]:
        c["gains"] = "auto"
    return Scenario.from_dict(d)


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_auto_on_par2_reproduces_its_built_in_gains():
    """The design is the one that placed par2-20g's gains (docs/prediction.md section 2): on PAR2, "auto"
    gives them back to the search's tolerance, and their margins meet 6 dB / 30 deg at both poses."""
    res = resolve(_auto(_before("par2-20g")))  # the robot the built-in gains were placed on (before issue 17)
    own = {c.name: c.gains for c in resolve(_before("par2-20g")).controllers}
    for rc in res.controllers:
        for f in mg.FEEDBACK_FIELDS[("five_bar", rc.kind.kind)]:
            assert getattr(rc.gains, f) == pytest.approx(getattr(own[rc.name], f), rel=0.02), (rc.name, f)
        for pose in ("nominal", "worst"):
            assert rc.auto[pose]["gm_db"] >= 6.0 and rc.auto[pose]["pm_deg"] >= 30.0
        assert rc.auto["plant_model"] == "elastic"
    dm = next(c for c in res.controllers if c.kind.kind == "dual_mode")
    assert (dm.gains.d, dm.gains.alpha, dm.gains.gamma) == (own["dual_mode"].d, own["dual_mode"].alpha,
                                                            own["dual_mode"].gamma)


@pytest.mark.slow(reason="about 5 s on the 2-core machine")
def test_user_five_bar_auto_gains_meet_the_margins_on_it_and_differ_from_par2s():
    """Checked independently of the search: the exact margins (``controller_margins``, the nominal pose and
    the worst of the whole grid) of the placed gains on the user's robot meet 6 dB / 30 deg; its Dual Mode
    model is its own (I_m + I_a = 0.2 kg m^2, not PAR2's 0.25) and the gains are not PAR2's; one placement
    more (at 1.2 x the bandwidth) does not meet them, so the placement is the largest."""
    sc = _auto(_before("par2-20g"), EDITS[1], five_bar=True)
    b = P.build(sc)
    par2 = {c.name: c.gains for c in resolve(_before("par2-20g")).controllers}
    for rc in b.resolved.controllers:
        m = smg.controller_margins(b, rc, "elastic", mimo=False)
        assert mg.margins_ok(m), (rc.name, m["poses"]["worst"]["min"])
        assert rc.auto["inertia"] == pytest.approx(0.15 + 0.05)
        fb = mg.FEEDBACK_FIELDS[("five_bar", rc.kind.kind)]
        assert max(abs(getattr(rc.gains, f) / getattr(par2[rc.name], f) - 1.0) for f in fb) > 0.1, rc.name
        design = dict(rc.auto["design"])
        faster = mg.gains_at_bandwidth(rc.kind.kind, rc.gains, 1.2 * rc.auto["w_rad_s"], design, design["zeta"])
        worse = smg.controller_margins(b, rc, "elastic", gains=faster, mimo=False)
        assert not mg.margins_ok(worse), rc.name
    dm = next(c for c in b.resolved.controllers if c.kind.kind == "dual_mode")
    assert dm.model == DualModeModel(motor_inertia=0.15, arm_inertia=0.05, viscous_friction=1.5, arm_mass=1.6,
                                     forearm_mass=0.2, arm_length=0.3, gravity=9.81)


@pytest.mark.slow(reason="about 7 s on the 2-core machine")
def test_user_delta_auto_gains_every_dual_space_kind():
    """On the README's Delta: every Delta-family kind is placed, the feedforward and the adaptive share one
    Cartesian PID (zeta 0.5, k_i = 0.1 M w^3) on the robot's own Cartesian inertia, the joint PD is
    critically damped, K_ffc / K_ffj are the robot's M_tot / I_tot and the adaptive's bounds surround them;
    the margins hold on that robot (corners of the box, exact)."""
    sc = _auto(Scenario.builtin("delta-adept"), EDITS[0])
    b = P.build(sc)
    rcs = {rc.kind.kind: rc for rc in b.resolved.controllers}
    ff, ad, pd = rcs["dual_space_ff"], rcs["dual_space_adaptive"], rcs["pd"]
    assert (ff.gains.kp, ff.gains.ki, ff.gains.kd) == (ad.gains.kp, ad.gains.ki, ad.gains.kd)
    M, w = ff.auto["inertia"], ff.auto["w_rad_s"]
    assert ff.gains.kp == pytest.approx(M * w**2) and ff.gains.kd == pytest.approx(M * w)
    assert ff.gains.ki == pytest.approx(0.1 * M * w**3)
    assert pd.gains.kd == pytest.approx(2.0 * pd.auto["inertia"] * pd.auto["w_rad_s"])
    p = b.model.params
    assert (ff.gains.k_ffc, ff.gains.k_ffj) == (p.moving_mass, p.joint_inertia)
    assert ad.gains.m_tot_bounds[0] < p.moving_mass < ad.gains.m_tot_bounds[1]
    assert ad.gains.i_tot_bounds[0] < p.joint_inertia < ad.gains.i_tot_bounds[1]
    assert ad.gains.lambda0 == 1000.0 and ad.gains.gamma[0] == pytest.approx(1.0 * ad.gains.kp / 22930.0)
    own = {c.name: c.gains for c in resolve(Scenario.builtin("delta-adept")).controllers}
    assert abs(ff.gains.kp / own["dual_space_ff"].kp - 1.0) > 0.05
    for rc in (ff, pd):
        m = smg.controller_margins(b, rc, "rigid", grid=smg.pose_grid(b, n=2), mimo=False)
        assert mg.margins_ok(m), (rc.name, m["poses"]["worst"]["min"])
        assert rc.auto["plant_model"] == "rigid"


def test_placement_is_deterministic_and_memoised():
    """The memo cleared, the placement gives the same numbers to the bit; kept, the second costs ~nothing."""
    sc = _auto(Scenario.builtin("par2-20g").override(["controllers=[{name='pd', kind='pd', gains={kp=1.0, kd=1.0}}]",
                                                      "steps=[]", "comparison={}"]))
    first = resolve(sc).controllers[0]
    saved = dict(S._AUTO_MEMO)
    S._AUTO_MEMO.clear()
    try:
        again = resolve(sc).controllers[0]
    finally:
        S._AUTO_MEMO.update(saved)
    assert again.gains == first.gains and again.auto["worst"] == first.auto["worst"]
    assert first.auto["seconds"] < 60.0


# ---------------------------------------------------------------------------------------------------
# Syntax and refusals
# ---------------------------------------------------------------------------------------------------

def test_auto_syntax_whole_table_and_per_field():
    """``gains = "auto"`` is every field "auto"; a per-field "auto" is the same for that field and mixes
    with numbers and "@step" references; the feedback's gains go together."""
    d = tomllib.loads(Scenario.builtin("r4-20g-payload").to_toml())
    c = next(c for c in d["controllers"] if c["name"] == "dual_space_ff_tuned")
    assert c["gains"]["k_ffc"] == "@kffc_sweep"
    c["gains"].update(kp="auto", ki="auto", kd="auto")
    sc = Scenario.from_dict(d)
    rc = next(r for r in resolve(sc, place=False).controllers if r.name == "dual_space_ff_tuned")
    assert rc.refs == {"k_ffc": "@kffc_sweep"} and rc.auto["fields"] == ("kp", "ki", "kd")
    assert rc.gains.k_ffj == 0.010925
    c["gains"]["kd"] = 100.0
    with pytest.raises(ScenarioError, match=r"gains\.kd.*places kp, ki, kd together"):
        Scenario.from_dict(d)
    d2 = tomllib.loads(Scenario.builtin("par2-20g").to_toml())
    d2["controllers"][0]["gains"] = "auto"
    assert Scenario.from_dict(d2).controllers[0].gains == {"kp": "auto", "kd": "auto"}


def test_plugin_controller_with_auto_is_refused(monkeypatch):
    class MyPD(JointPD):
        pass

    @dataclasses.dataclass(frozen=True)
    class MyGains(PDGains):
        pass

    rec = ControllerKind("five_bar", "my_auto_pd", MyGains, lambda g, m, Ts, robot: MyPD(g, 2), estimator="hgo",
                         description="a user's PD")
    monkeypatch.setitem(R.CONTROLLERS, ("five_bar", "my_auto_pd"), rec)
    d = tomllib.loads(Scenario.builtin("par2-20g").to_toml())
    d["controllers"][0].update(kind="my_auto_pd", gains="auto")
    with pytest.raises(ScenarioError, match=r"controllers\[0\] \(pd\)\.gains\.kp.*plug-in controller, give its gains"):
        Scenario.from_dict(d)


def test_default_models_are_the_robots_own():
    """Without "auto" too: a five-bar's Dual Mode model is its own, PAR2's stays the datasheet model; a
    Delta's K_ffc, K_ffj default to its M_tot, I_tot (R4's are the old defaults, so no built-in changes)."""
    d = tomllib.loads(Scenario.builtin("par2-20g").to_toml())
    dm = next(c for c in d["controllers"] if c["kind"] == "dual_mode")
    del dm["model"]
    own = next(c for c in resolve(Scenario.from_dict(d)).controllers if c.kind.kind == "dual_mode").model
    p = d["robot"]["params"]  # PAR2's fitted parameters (issue 17): the model is the robot's, not the datasheet's
    assert (own.motor_inertia, own.arm_inertia) == (p["drive_inertia"], p["arm_inertia"]) != \
        (DualModeModel().motor_inertia, DualModeModel().arm_inertia)
    d["robot"]["params"] = {}
    assert next(c for c in resolve(Scenario.from_dict(d)).controllers if c.kind.kind == "dual_mode").model == DualModeModel()
    d["robot"]["params"] = {"drive_inertia": 0.3}
    m = next(c for c in resolve(Scenario.from_dict(d)).controllers if c.kind.kind == "dual_mode").model
    assert m.motor_inertia == 0.3 and m.arm_inertia == 0.06
    d = tomllib.loads(Scenario.builtin("delta-adept").to_toml())
    for c in d["controllers"]:
        for k in ("k_ffc", "k_ffj", "m_tot_bounds", "i_tot_bounds"):
            c["gains"].pop(k, None)
    res = resolve(Scenario.from_dict(d))
    ff = next(c for c in res.controllers if c.kind.kind == "dual_space_ff")
    ad = next(c for c in res.controllers if c.kind.kind == "dual_space_adaptive")
    assert (ff.gains.k_ffc, ff.gains.k_ffj) == (res.robot_params.moving_mass, res.robot_params.joint_inertia)
    assert ad.gains.m_tot_bounds == pytest.approx((0.525 * 1.45 / 0.625, 1.45 / 0.625))


# ---------------------------------------------------------------------------------------------------
# pkmlab gains
# ---------------------------------------------------------------------------------------------------

def test_gains_command_prints_writes_and_run_accepts_the_file(tmp_path):
    f = tmp_path / "g.json"
    r = runner.invoke(app, ["gains", "par2-20g", "--controller", "pd", "--write", str(f)])
    assert r.exit_code == 0, r.output
    assert re.search(r"pd \(pd\): w = \d+\.\d rad/s, zeta = 1 on 0\.\d+ kg m\^2 \(placed in [\d.]+ s\): kp = [\d.]+, "
                     r"kd = [\d.]+", r.output), r.output
    assert re.search(r"nominal pose \(0, -680\) mm: GM \d+\.\d dB / PM \d+\.\d deg", r.output), r.output
    doc = json.loads(f.read_text())
    assert set(doc["gains"]) == {"pd.kp", "pd.kd"} and doc["controller"] == "pd"
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out), "--gains", str(f), "--set", "trajectory.cycles=1",
                            "--set", "steps=[]"])
    assert r.exit_code == 0, r.output
    ran = tomllib.loads((out / "scenario.toml").read_text())
    assert ran["controllers"][0]["gains"] == {"kp": doc["gains"]["pd.kp"], "kd": doc["gains"]["pd.kd"]}


@pytest.mark.parametrize("args, words", [
    (["gains", "no-such-scenario"], "unknown scenario"),
    (["gains", "par2-20g", "--controller", "nope"], "has no controller 'nope'"),
    (["gains", "missing.toml"], "no such file"),
    (["gains", "par2-20g", "--set", "trajectory.params.centre=[0.0, -2.0]"], "inside the robot's workspace"),
])
def test_gains_command_bad_input_is_one_error_line(args, words):
    r = runner.invoke(app, args)
    assert r.exit_code == 2, r.output
    lines = [x for x in r.output.splitlines() if x.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:") and words in lines[0], r.output


def test_gains_command_refuses_an_existing_write_file(tmp_path):
    f = tmp_path / "g.json"
    f.write_text("{}")
    r = runner.invoke(app, ["gains", "par2-20g", "--write", str(f)])
    assert r.exit_code == 2 and "exists" in r.output and r.output.startswith("error:")


def test_freeze_fixes_the_auto_gains_for_sweeps_and_tuning():
    """``pipeline.freeze`` (what sweeps and ``tune`` evaluate) writes the placed values in, as for "@step":
    a sweep point (here a heavier payload, a faster cycle) keeps the gains placed at the scenario's own
    parameters instead of placing new ones."""
    sc = _auto(Scenario.builtin("par2-20g"))
    frozen = P.freeze(sc)
    placed = {c.name: c.gains for c in resolve(sc).controllers}
    for c in frozen.controllers:
        assert "auto" not in c.gains.values()
    moved = frozen.override(["trajectory.peak_acceleration_g=15", "protocol.payload_kg=0.2"])
    assert {c.name: c.gains for c in resolve(moved).controllers} == placed


def test_report_says_whose_inertia_and_who_placed_the_gains():
    """The PAR2 section's sentence on the gains: the built-in's is unchanged (PAR2's 0.25 kg m^2, placed by
    the built-in design); a user's five-bar with its own gains names its robot and its own inertia (its
    Dual Mode model defaults to the robot: 0.15 + 0.05 kg m^2) and says pkmlab did not place them."""
    from pkmlab.analysis.comparison import roles
    from pkmlab.report.notes import feedback_note

    d = tomllib.loads(Scenario.builtin("par2-20g").to_toml())
    _merge(d, EDITS[1])
    d["trajectory"]["cycles"], d["steps"] = 1, []
    for c in d["controllers"]:
        c.pop("model", None)
    mine = P.run(Scenario.from_dict(d))
    note = feedback_note(mine, roles(mine))
    assert note.startswith("placed by the scenario for the robot my-five-bar (on the nominal inertia 0.2 kg m^2")
    assert "0.25" not in note and "the built-in scenario places" not in note
    builtin = P.run(Scenario.builtin("par2-20g").override(["trajectory.cycles=1", "steps=[]"]))
    note = feedback_note(builtin, roles(builtin))
    assert note.startswith("on the nominal inertia 0.25 kg m^2") and "the built-in scenario places each" in note


@pytest.mark.slow(reason="about 5 s on the 2-core machine")
def test_a_gains_file_sets_an_auto_tuple_gain():
    """`pkmlab gains --write` lists a tuple gain per index (gamma[0], gamma[1]); applied over "auto" they
    make the whole tuple (not the letters of "auto")."""
    from pkmlab.cli.common import gains_assignments

    sc = _auto(Scenario.builtin("delta-adept"))
    a = gains_assignments(sc, {"gains": {"dual_space_adaptive.gamma[0]": 2.0, "dual_space_adaptive.gamma[1]": 3.0}})
    assert a == ["controllers.dual_space_adaptive.gains.gamma=[2.0, 3.0]"]
    assert resolve(sc.override(a), place=False).controllers[1].gains.gamma == (2.0, 3.0)
