"""Run folders from the CLI: the defects found by hostile testing, each pinned, plus the manifest,
`pkmlab check`, bit-identical signals, and a `kill -9` / SIGTERM in the middle of a run."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pkmlab.cli import app

runner = CliRunner()
QUICK = ["--cycles", "1", "--set", "steps=[]"]  # par2-20g without its 14-run estimator study


def _one_line_error(r, code=2):
    assert r.exit_code == code, r.output
    lines = [x for x in r.output.splitlines() if x.strip() and "━" not in x and "starting" not in x]
    assert len(lines) == 1 and lines[0].startswith("error:"), r.output
    assert "Traceback" not in r.output


@pytest.fixture(scope="module")
def quick_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("rf") / "par2"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out), *QUICK])
    assert r.exit_code == 0, r.output
    return out


def test_force_on_the_current_folder_deletes_nothing(tmp_path, monkeypatch):
    (tmp_path / "notes.txt").write_text("mine")
    monkeypatch.chdir(tmp_path)
    for out in (".", "", str(tmp_path), str(tmp_path.parent)):
        r = runner.invoke(app, ["run", "par2-20g", "--out", out, "--force", *QUICK])
        _one_line_error(r)
    assert (tmp_path / "notes.txt").read_text() == "mine" and sorted(p.name for p in tmp_path.iterdir()) == ["notes.txt"]


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_force_never_replaces_a_folder_pkmlab_did_not_write(tmp_path, quick_run):
    theirs = tmp_path / "theirs"
    theirs.mkdir()
    (theirs / "data.csv").write_text("1,2\n")
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(theirs), "--force", *QUICK])
    _one_line_error(r)
    assert (theirs / "data.csv").read_text() == "1,2\n"
    # a pkmlab folder holding a user's file is not pkmlab's alone any more
    import shutil

    mixed = tmp_path / "mixed"
    shutil.copytree(quick_run, mixed)
    (mixed / "my-notes.md").write_text("keep")
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(mixed), "--force", *QUICK])
    _one_line_error(r)
    assert "my-notes.md" in r.output and (mixed / "my-notes.md").read_text() == "keep"


def test_force_replaces_a_pkmlab_run_folder(tmp_path, quick_run):
    import shutil

    out = tmp_path / "again"
    shutil.copytree(quick_run, out)
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out), "--force", *QUICK, "--set", "protocol.payload_kg=0.1"])
    assert r.exit_code == 0, r.output
    assert json.loads((out / "metrics.json").read_text())["payload_kg"] == 0.1


@pytest.mark.parametrize("args,words", [
    (["--payload-kg", "nan"], "protocol.payload_kg: expected a finite number, found nan"),
    (["--payload-kg", "inf"], "protocol.payload_kg: expected a finite number, found inf"),
    (["--peak-acceleration-g", "inf"], "trajectory.peak_acceleration_g: expected a finite number"),
    (["--peak-acceleration-g", "1e-6"], "GB of memory"),
    (["--set", "controllers.dual_mode.gains.lam=nan"], "controllers"),
])
def test_non_finite_and_absurd_values_are_refused(tmp_path, args, words):
    for scenario in ("par2-20g", "r4-30g"):
        if scenario == "r4-30g" and "dual_mode" in " ".join(args):
            continue
        if scenario == "par2-20g" and "1e-6" in args:  # PAR2's timing is fixed: a 20 nm stroke, small and valid
            continue
        r = runner.invoke(app, ["run", scenario, "--out", str(tmp_path / "x"), *args])
        _one_line_error(r)
        assert words in r.output and not (tmp_path / "x").exists()


def test_cycles_on_a_trajectory_without_cycles_is_refused(tmp_path):
    r = runner.invoke(app, ["run", "r4-100g", "--cycles", "3", "--out", str(tmp_path / "x")])
    _one_line_error(r)
    assert "trajectory.cycles" in r.output and "has no cycles" in r.output


def test_an_out_folder_that_cannot_be_created(tmp_path):
    f = tmp_path / "a-file"
    f.write_text("x")
    for out in (str(f / "run"), "/proc/pkmlab-run", "/sys/pkmlab/run"):
        r = runner.invoke(app, ["run", "par2-20g", "--out", out, *QUICK])
        _one_line_error(r)


def test_a_failed_run_leaves_no_parent_folders(tmp_path):
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(tmp_path / "a" / "b" / "c"),
                            "--set", "trajectory.peak_acceleration_g=70"])
    _one_line_error(r)
    assert "workspace" in r.output and list(tmp_path.iterdir()) == []


def test_a_run_that_does_not_finish_is_reported_as_such(tmp_path):
    out = tmp_path / "noisy"
    # an encoder noise of 10^5 counts makes the forward kinematics fail at once: a safe stop
    r = runner.invoke(app, ["run", "r4-100g", "--out", str(out), "--set", "trajectory.params.duration=0.5",
                            "--set", "plant.encoder.noise_counts=100000"])
    assert r.exit_code == 3, r.output
    assert "NOT FINISHED" in r.output and "Traceback" not in r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["result"] == "incomplete" and "dual_space_ff" in m["unfinished"]
    assert m["controllers"]["dual_space_ff"]["finished"] is False
    assert "did not finish" in (out / "report.md").read_text()


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_headings_use_the_values_run(tmp_path):
    out = tmp_path / "25g"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out), *QUICK, "--peak-acceleration-g", "25"])
    assert r.exit_code == 0, r.output
    text = (out / "report.md").read_text()
    assert "at 25 G" in text and "at 20 G" not in text


def test_folders_follow_the_umask(tmp_path, quick_run):
    assert (quick_run.stat().st_mode & 0o777) == 0o777 & ~_umask()
    assert ((quick_run / "figures").stat().st_mode & 0o777) == 0o777 & ~_umask()


def _umask() -> int:
    m = os.umask(0)
    os.umask(m)
    return m


def test_manifest_check_and_tampering(tmp_path, quick_run):
    import shutil

    man = json.loads((quick_run / "manifest.json").read_text())
    assert man["pkmlab"]["version"] and man["seed"] == 0 and "par2-20g" in man["scenario_toml"]
    assert {"metrics.json", "report.md", "signals-pd.parquet", "scenario.toml"} <= set(man["files"])
    r = runner.invoke(app, ["check", str(quick_run)])
    assert r.exit_code == 0, r.output
    bad = tmp_path / "bad"
    shutil.copytree(quick_run, bad)
    with open(bad / "report.md", "a") as f:
        f.write("edited\n")
    r = runner.invoke(app, ["check", str(bad)])
    assert r.exit_code == 1 and "tampered: report.md" in r.output


@pytest.mark.slow(reason="about 2 s on the 2-core machine")
def test_same_scenario_and_seed_give_bit_identical_signals(tmp_path, quick_run):
    r = runner.invoke(app, ["check", str(quick_run), "--rerun"])
    assert r.exit_code == 0 and "bit-identical" in r.output, r.output
    out2 = tmp_path / "twin"
    r = runner.invoke(app, ["run", "par2-20g", "--out", str(out2), *QUICK])
    assert r.exit_code == 0
    for name in ("pd", "dual_mode"):
        a, b = pq.read_table(quick_run / f"signals-{name}.parquet"), pq.read_table(out2 / f"signals-{name}.parquet")
        assert a.column_names == b.column_names
        for c in a.column_names:
            assert a.column(c).to_numpy().tobytes() == b.column(c).to_numpy().tobytes(), c


def test_plurals_and_version():
    r = runner.invoke(app, ["--version"])
    assert r.exit_code == 0 and r.output.startswith("pkmlab ")
    r = runner.invoke(app, ["run", "--help"])
    assert "<bool>" not in r.output and "--force" in r.output
    r = subprocess.run([sys.executable, "-m", "pkmlab", "--version"], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and r.stdout.startswith("pkmlab ")


# -- kill -9 and SIGTERM in the middle of a multi-process run ----------------------------------------

def _start_reproduce(tmp_path: Path, out: Path) -> subprocess.Popen:
    exe = Path(sys.executable).with_name("pkmlab")
    cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "pkmlab"]
    return subprocess.Popen(cmd + ["reproduce", "--out", str(out), "--workers", "2"], cwd=tmp_path,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)


def _wait_for_workers(proc: subprocess.Popen, n: int = 2, timeout: float = 120.0) -> list[int]:
    parent = psutil.Process(proc.pid)
    t0 = time.time()
    while time.time() - t0 < timeout:
        kids = parent.children(recursive=True)
        if len(kids) >= n + 1:  # the pool's workers and the progress queue's manager
            time.sleep(1.0)  # let them start working
            return [k.pid for k in parent.children(recursive=True)]
        if proc.poll() is not None:
            raise AssertionError(f"pkmlab reproduce ended early with {proc.returncode}")
        time.sleep(0.1)
    raise AssertionError("no worker processes appeared")


def _gone(pids, timeout=10.0) -> list[int]:
    t0 = time.time()
    alive = list(pids)
    while alive and time.time() - t0 < timeout:
        alive = [p for p in alive if psutil.pid_exists(p) and psutil.Process(p).status() != psutil.STATUS_ZOMBIE]
        time.sleep(0.1)
    return alive


@pytest.mark.slow(reason="about 10 s on the 2-core machine")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM])
def test_killed_reproduce_leaves_no_process_and_no_complete_folder(tmp_path, sig):
    out = tmp_path / "results"
    proc = _start_reproduce(tmp_path, out)
    try:
        kids = _wait_for_workers(proc)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        assert _gone(kids) == [], "worker processes outlived pkmlab"
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
    assert not out.exists()
    staging = [p for p in tmp_path.iterdir() if p.name.startswith(".pkmlab-staging-")]
    if sig == signal.SIGTERM:
        assert proc.returncode == 143 and staging == []
    else:
        # kill -9 cannot clean up: the next run in the same place removes what it left
        assert staging
        r = runner.invoke(app, ["run", "par2-20g", "--out", str(tmp_path / "next"), *QUICK])
        assert r.exit_code == 0, r.output
        assert not [p for p in tmp_path.iterdir() if p.name.startswith(".pkmlab-staging-")]
