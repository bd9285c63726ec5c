"""A corpus of hostile command lines (issue 15's acceptance: >= 60, none an internal error).

Each entry is what a user might type; every one must end with a clear outcome: exit 0 (it was fine),
2 (bad input, one `error:` line) or 3 (a run that did not finish, its folder written), never 1 ("a
bug in pkmlab") nor a traceback. The entries are cheap: most are refused before anything runs."""

from pathlib import Path

import pytest
from typer.testing import CliRunner

from pkmlab.cli import app

runner = CliRunner()

S = "par2-20g"
CORPUS = [
    # run: values
    ["run", S, "--out", "{tmp}/a", "--payload-kg", "nan"],
    ["run", S, "--out", "{tmp}/a", "--payload-kg", "inf"],
    ["run", S, "--out", "{tmp}/a", "--payload-kg", "-1"],
    ["run", S, "--out", "{tmp}/a", "--peak-acceleration-g", "0"],
    ["run", S, "--out", "{tmp}/a", "--peak-acceleration-g", "-inf"],
    ["run", S, "--out", "{tmp}/a", "--peak-acceleration-g", "1e9"],
    ["run", S, "--out", "{tmp}/a", "--cycles", "0"],
    ["run", S, "--out", "{tmp}/a", "--cycles", "-3"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.Ts=0"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.Ts=nan"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.substeps=0"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.actuator.torque_limit=-5"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.encoder.counts_per_rev=1"],
    ["run", S, "--out", "{tmp}/a", "--set", "controllers.pd.gains.kp=nan"],
    ["run", S, "--out", "{tmp}/a", "--set", "controllers.pd.gains.kp=-1"],
    ["run", S, "--out", "{tmp}/a", "--set", "controllers.nope.gains.kp=1"],
    ["run", S, "--out", "{tmp}/a", "--set", "controllers.dual_mode.gains.gamma=[1]"],
    ["run", S, "--out", "{tmp}/a", "--set", "trajectory.kind=\"nope\""],
    ["run", S, "--out", "{tmp}/a", "--set", "trajectory.params.centre=[5.0, 5.0]"],
    ["run", S, "--out", "{tmp}/a", "--set", "robot.preset=\"r4\""],
    ["run", S, "--out", "{tmp}/a", "--set", "robot.params.arm_length=0"],
    ["run", S, "--out", "{tmp}/a", "--set", "robot.params.arm_length=nan"],
    ["run", S, "--out", "{tmp}/a", "--set", "supervisor.hold_time=-1"],
    ["run", S, "--out", "{tmp}/a", "--set", "supervisor.tracking_error_limit=inf"],
    ["run", S, "--out", "{tmp}/a", "--set", "supervisor.brake=\"explode\""],
    ["run", S, "--out", "{tmp}/a", "--set", "protocol.seed=-1"],
    ["run", S, "--out", "{tmp}/a", "--set", "nope=1"],
    ["run", S, "--out", "{tmp}/a", "--set", "="],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.Ts"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.faults=[{kind=\"nope\", start_s=0.1}]"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.faults=[{kind=\"actuator_gain\", start_s=-1, value=0.5}]"],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.model=\"nope\""],
    ["run", S, "--out", "{tmp}/a", "--set", "plant.params.damping_ratio=-1"],
    ["run", S, "--out", "{tmp}/a", "--set", "outputs.figure_formats=[\"bmp\"]"],
    ["run", S, "--out", "{tmp}/a", "--format", "exe"],
    ["run", S, "--out", "{tmp}/a", "--gains", "{tmp}/missing.json"],
    ["run", S, "--out", "{tmp}/a", "--gains", "{tmp}/garbage.txt"],
    ["run", S, "--out", "{tmp}/a", "--gains", "{tmp}"],
    # run: where and what
    ["run", "nope", "--out", "{tmp}/a"],
    ["run", "--out", "{tmp}/a"],
    ["run", S],
    ["run", S, "--out", "{tmp}/afile.txt"],
    ["run", S, "--out", "."],
    ["run", S, "--out", "..", "--force"],
    ["run", S, "--out", "{tmp}/garbage.txt/x"],
    ["run", "--config", "{tmp}/missing.toml", "--out", "{tmp}/a"],
    ["run", "--config", "{tmp}/garbage.txt", "--out", "{tmp}/a"],
    ["run", "--config", "{tmp}/empty.toml", "--out", "{tmp}/a"],
    ["run", "--config", "{tmp}", "--out", "{tmp}/a"],
    ["run", "--config", "{tmp}/binary.toml", "--out", "{tmp}/a"],
    ["run", S, "--config", "{tmp}/empty.toml", "--out", "{tmp}/a"],
    # show / list / check / robot
    ["show", "nope"],
    ["show", "{tmp}/garbage.txt"],
    ["show", S, "--set", "plant.Ts=-1"],
    ["list", "--nope"],
    ["check", "{tmp}/missing"],
    ["check", "{tmp}"],
    ["check", "{tmp}/garbage.txt"],
    ["robot", "nope"],
    ["robot", "r4", "--acceleration-g", "nan"],
    ["robot", "r4", "--acceleration-g", "-1"],
    ["robot", "{tmp}/garbage.txt"],
    # sweep / tune / calibrate / reproduce / bench
    ["sweep", S, "--param", "payload_kg=0:nan:3", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "payload_kg=0:1:0", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "payload_kg", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "nope=0:1:3", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "payload_kg=0:1:1e12", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "payload_kg=0:1:3", "--workers", "0", "--out", "{tmp}/s"],
    ["sweep", S, "--param", "payload_kg=0:1:3", "--backend", "spark", "--out", "{tmp}/s"],
    ["tune", S, "--controller", "nope", "--budget", "10", "--out", "{tmp}/t.json"],
    ["tune", S, "--controller", "pd", "--budget", "-1", "--out", "{tmp}/t.json"],
    ["tune", S, "--controller", "pd", "--budget", "10", "--out", "{tmp}/garbage.txt"],
    ["calibrate", "nope"],
    ["calibrate", "r4", "--lo", "nan"],
    ["calibrate", "r4", "--lo", "100", "--hi", "10"],
    ["reproduce", "--workers", "0", "--out", "{tmp}/r"],
    ["reproduce", "--out", "{tmp}/garbage.txt"],
    ["bench", "--nope"],
    ["target", "run", S, "--port", "0"],
    ["target", "serve", "--port", "-1"],
]


@pytest.fixture(scope="module")
def tmp(tmp_path_factory):
    d = tmp_path_factory.mktemp("hostile")
    (d / "garbage.txt").write_text("not toml = = [\n")
    (d / "afile.txt").write_text("a user's file\n")
    (d / "empty.toml").write_text("")
    (d / "binary.toml").write_bytes(bytes(range(256)))
    return d


def test_the_corpus_is_large_enough():
    assert len(CORPUS) >= 60


@pytest.mark.slow(reason="about 4 s on the 2-core machine")
@pytest.mark.parametrize("args", CORPUS, ids=[" ".join(a)[:60] for a in CORPUS])
def test_no_hostile_input_is_an_internal_error(tmp, args):
    argv = [a.replace("{tmp}", str(tmp)) for a in args]
    r = runner.invoke(app, argv)
    text = r.output + (r.stderr if r.stderr_bytes is not None else "")
    assert r.exit_code in (0, 2, 3), (r.exit_code, text, repr(r.exception))
    assert "internal error" not in text and "Traceback" not in text, text
    if r.exit_code == 2:
        assert "error" in text.lower() or "usage" in text.lower(), text
    # nothing of the user's is touched
    assert (tmp / "afile.txt").read_text() == "a user's file\n"
