"""Small CLI items of issue 15 (item 10): `show` starts with the scenario's first line, `list --gains`
gives each controller's gains with units and defaults, `sweep --config FILE`."""

import dataclasses
import json
import textwrap

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.gain_docs import format_default, gain_fields
from pkmlab.scenarios import builtin_names

runner = CliRunner()


@pytest.mark.parametrize("args", [["par2-20g"], ["r4-30g", "--set", "trajectory.cycles=1"], ["delta-adept"]])
def test_show_prints_the_toml_from_its_first_line(args):
    r = runner.invoke(app, ["show", *args])
    assert r.exit_code == 0, r.output
    assert r.stdout.startswith(f'name = "{args[0]}"\n')  # no blank line, no banner before the TOML
    assert not r.stdout.endswith("\n\n") and r.stderr == ""


def test_show_of_every_builtin_parses_back():
    import tomllib

    for name in builtin_names():
        r = runner.invoke(app, ["show", name])
        assert r.stdout.splitlines()[0] == f'name = "{name}"'
        assert tomllib.loads(r.stdout)["name"] == name


def test_list_gains_names_unit_and_default_of_each_controller():
    r = runner.invoke(app, ["list", "--blocks", "--gains"])
    assert r.exit_code == 0, r.output
    lines = r.stdout.splitlines()
    assert "robots" in lines and "plants" in lines  # --blocks still lists everything

    def gain_line(controller, gain):
        i = next(i for i, x in enumerate(lines) if x.split() and x.split()[0] == controller)
        return next(x for x in lines[i + 1:] if x.split()[0] == gain)

    # known answers from the paper's gains (control/pd.py, dual_mode.py, dual_space.py)
    assert gain_line("five_bar:pd", "kp").split()[:4] == ["kp", "=", "2500", "[N.m/rad]"]
    assert gain_line("five_bar:pd", "kd").split()[:4] == ["kd", "=", "50", "[N.m.s/rad]"]
    assert gain_line("five_bar:dual_mode", "lam").split()[:4] == ["lam", "=", "50", "[1/s]"]
    assert gain_line("delta:dual_space_adaptive", "lambda0").split()[:4] == ["lambda0", "=", "100", "[1/s]"]
    assert "[kg]" in gain_line("delta:dual_space_adaptive", "m_tot_bounds")  # not "[a_1, b_1]"
    assert gain_line("delta:dual_space_adaptive", "gamma").split()[2:5] == ["[0.2,", "0.00015]", "[-]"]
    # --gains alone: the controllers only
    r = runner.invoke(app, ["list", "--gains"])
    assert r.exit_code == 0 and r.stdout.startswith("controllers\n") and "robots" not in r.stdout


def test_gain_fields_reads_docstrings_comments_and_check_fields_units(tmp_path, monkeypatch):
    src = textwrap.dedent('''
        from dataclasses import dataclass

        @dataclass(frozen=True)
        class G:
            kp: float = 2.0
            """[N/m] the stiffness."""
            m: float = 0.25  # [kg] a mass, as a comment
            ki: float = 1.0
            tau: tuple = (1.0, 2.0)
            """no unit here"""

            def __post_init__(self):
                check(self, units=dict(ki="N/(m s)"))
        ''')
    (tmp_path / "gain_docs_sample.py").write_text(src)
    monkeypatch.syspath_prepend(str(tmp_path))
    import gain_docs_sample

    rows = {f["name"]: f for f in gain_fields(gain_docs_sample.G)}
    assert [rows[n]["unit"] for n in ("kp", "m", "ki", "tau")] == ["N/m", "kg", "N/(m s)", ""]
    assert rows["kp"]["doc"] == "the stiffness." and rows["m"]["doc"] == "a mass, as a comment"
    assert rows["tau"]["default"] == (1.0, 2.0) and format_default(rows["tau"]["default"]) == "[1, 2]"
    # a class without source (made at run time): names and defaults still
    Dyn = dataclasses.make_dataclass("Dyn", [("a", float, dataclasses.field(default=3.5))], frozen=True)
    assert gain_fields(Dyn) == [{"name": "a", "unit": "", "default": 3.5, "doc": ""}]


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_sweep_takes_config(tmp_path):
    scenario = tmp_path / "mine.toml"
    scenario.write_text(runner.invoke(app, ["show", "delta-adept", "--set", "trajectory.cycles=1"]).stdout)
    out = tmp_path / "sw"
    r = runner.invoke(app, ["sweep", "--config", str(scenario), "--param", "payload_kg=0,0.1", "--workers", "1",
                            "--out", str(out)])
    assert r.exit_code == 0, r.output
    info = json.loads((out / "sweep.json").read_text())
    assert info["n_points"] == 2
    r = runner.invoke(app, ["sweep", "delta-adept", "--config", str(scenario), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and r.output.startswith("error:") and "not both" in r.output
    r = runner.invoke(app, ["sweep", "--config", str(tmp_path / "missing.toml"), "--out", str(tmp_path / "y")])
    assert r.exit_code == 2 and "no such file" in r.output and not (tmp_path / "y").exists()
