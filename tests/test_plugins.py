"""A controller defined outside the package registers itself and runs from a scenario file, through
the CLI, in the Python closed loop (the compiled loops only know pkmlab's own controllers)."""

import json
import textwrap

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from pkmlab.cli import app
from pkmlab.scenarios import Scenario, registry

runner = CliRunner()

PLUGIN = '''
"""A user's controller: joint PD plus the nominal inertia times the reference acceleration."""
from dataclasses import dataclass
import numpy as np
from pkmlab.scenarios.registry import ControllerKind, register_controller


@dataclass(frozen=True)
class InertiaPDGains:
    kp: float = 2500.0
    kd: float = 50.0
    inertia: float = 0.25  # [kg m^2] nominal joint inertia for the feedforward

    def __post_init__(self):
        if not (self.kp > 0 and self.kd >= 0 and self.inertia >= 0):
            raise ValueError("InertiaPD gains: kp > 0, kd >= 0, inertia >= 0")


class InertiaPD:
    def __init__(self, gains):
        self.g = gains
        self.calls = 0

    def reset(self):
        self.calls = 0

    def step(self, q, qd_hat, ref):
        self.calls += 1
        g = self.g
        return g.inertia * ref.qdd - g.kp * (q - ref.q) - g.kd * (qd_hat - ref.qd)

    def signals(self):
        return {"calls": np.array([float(self.calls)])}


register_controller(ControllerKind("five_bar", "inertia_pd", InertiaPDGains,
                                   lambda g, m, Ts, robot: InertiaPD(g), estimator="hgo",
                                   description="PD + nominal inertia feedforward (a user's plug-in)"))
'''


def _scenario_file(tmp_path, module="user_inertia_pd"):
    (tmp_path / f"{module}.py").write_text(textwrap.dedent(PLUGIN))
    base = Scenario.builtin("par2-20g").to_dict()
    base.update(name="par2-user-controller", imports=[module], steps=[], comparison={})
    base["trajectory"]["cycles"] = 1
    pd = next(c for c in base["controllers"] if c["name"] == "pd")
    user = {"name": "inertia_pd", "kind": "inertia_pd", "description": "plug-in",
            "gains": {"kp": 2500.0, "kd": 50.0, "inertia": 0.25}, "estimator": pd["estimator"]}
    base["controllers"] = [pd, user]
    import tomli_w

    path = tmp_path / "user.toml"
    path.write_text(tomli_w.dumps(base))
    return path


def test_a_plugin_controller_runs_from_a_scenario_file(tmp_path):
    path = _scenario_file(tmp_path)
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["result"] == "ok"
    user, pd = m["controllers"]["inertia_pd"], m["controllers"]["pd"]
    assert user["finished"] and not user["saturated"]
    # the inertia feedforward must help over the same PD without it (could be false if the plug-in
    # were not the controller that ran)
    assert user["rmse_deg"] < 0.8 * pd["rmse_deg"]
    calls = pq.read_table(out / "signals-inertia_pd.parquet").column("calls_1").to_numpy()
    assert calls[-1] == len(calls)  # its step ran once per control period, in the Python loop
    assert "inertia_pd" in (out / "report.md").read_text()


def test_a_plugin_gets_the_same_validation(tmp_path):
    path = _scenario_file(tmp_path, "user_inertia_pd2")
    sc = Scenario.from_toml(path)
    try:
        sc.override(["controllers.inertia_pd.gains.inertai=0.3"])
    except Exception as e:  # noqa: BLE001 - the message is the point
        assert "did you mean 'inertia'" in str(e)
    else:
        raise AssertionError("an unknown gain of a plug-in was accepted")
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(tmp_path / "x"),
                            "--set", "controllers.inertia_pd.gains.kp=-1"])
    assert r.exit_code == 2 and "kp > 0" in r.output and "Traceback" not in r.output


def test_a_missing_plugin_module_is_named(tmp_path):
    base = Scenario.builtin("par2-20g").to_dict()
    base["imports"] = ["no_such_pkmlab_plugin"]
    import tomli_w

    path = tmp_path / "bad.toml"
    path.write_text(tomli_w.dumps(base))
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "imports[0]" in r.output and "no_such_pkmlab_plugin" in r.output


def test_entry_points_register_blocks(monkeypatch):
    calls = []

    class EP:
        name = "demo"

        def load(self):
            return lambda: calls.append("registered")

    monkeypatch.setattr(registry, "_ENTRY_POINTS_LOADED", False)
    monkeypatch.setattr(registry.importlib.metadata, "entry_points",
                        lambda group: [EP()] if group == "pkmlab.controllers" else [])
    registry.load_entry_points()
    assert calls == ["registered"]
    registry.load_entry_points()  # loaded once
    assert calls == ["registered"]


@pytest.mark.slow(reason="about 6 s on the 2-core machine")
def test_a_plugin_controller_runs_in_sweep_and_tune_workers(tmp_path):
    """Sweep workers are fresh interpreters (forkserver): the scenario's imports are imported there too."""
    path = _scenario_file(tmp_path, "user_inertia_pd3")
    out = tmp_path / "sw"
    r = runner.invoke(app, ["sweep", str(path), "--param", "controllers.inertia_pd.gains.inertia=0,0.25",
                            "--workers", "2", "--out", str(out)])
    assert r.exit_code == 0, r.output
    t = pq.read_table(out / "sweep.parquet").to_pylist()
    user = {row["controllers.inertia_pd.gains.inertia"]: row["rmse_deg"] for row in t if row["controller"] == "inertia_pd"}
    assert set(user) == {0.0, 0.25} and user[0.25] < user[0.0]  # the feedforward helps: the plug-in ran
    assert all(row["result"] == "ok" for row in t)
    tuned = tmp_path / "t.json"
    r = runner.invoke(app, ["tune", str(path), "--controller", "inertia_pd", "--params", "inertia", "--budget", "6",
                            "--payloads", "0", "--workers", "2", "--out", str(tuned)])
    assert r.exit_code == 0, r.output
    doc = json.loads(tuned.read_text())
    assert doc["controller"] == "inertia_pd" and "inertia_pd.inertia" in doc["gains"]


TRAJECTORY = '''
"""A user's trajectory: a horizontal back-and-forth of the five-bar's plate, one arch per way."""
import numpy as np
from pkmlab.scenarios.registry import TrajectoryKind, register_trajectory
from pkmlab.trajectories import PickAndPlace, Polynomial7, Segment, dwell
from pkmlab.trajectories.cartesian import CartesianTrajectory


def shuttle(peak_acceleration_g=5.0, n_cycles=1, x0=-0.1, x1=0.1, z=-0.7):
    law = Polynomial7()
    a, b = np.array([x0, z]), np.array([x1, z])
    move = float(np.sqrt(law.peak_acceleration * abs(x1 - x0) / (peak_acceleration_g * 9.81)))  # peak exactly as asked
    segs = []
    for _ in range(int(n_cycles)):
        segs += [Segment(a, b, move, law=law), dwell(b, 0.05), Segment(b, a, move, law=law), dwell(a, 0.05)]
    cycle = 2 * move + 0.1
    stops = tuple((k * cycle + move, k * cycle + move + 0.05) for k in range(int(n_cycles)))
    return PickAndPlace(CartesianTrajectory(tuple(segs)), stops, cycle, int(n_cycles))


register_trajectory(TrajectoryKind("five_bar", "shuttle", shuttle, True, "cycle", "a user's shuttle"))
'''


def test_a_plugin_trajectory_runs_from_a_scenario_file(tmp_path):
    import tomli_w

    (tmp_path / "user_shuttle.py").write_text(textwrap.dedent(TRAJECTORY))
    base = Scenario.builtin("par2-20g").to_dict()
    base.update(name="par2-shuttle", imports=["user_shuttle"], steps=[], comparison={})
    base["trajectory"] = {"kind": "shuttle", "peak_acceleration_g": 5.0, "cycles": 1,
                          "params": {"x0": -0.12, "x1": 0.12, "z": -0.70}}
    path = tmp_path / "shuttle.toml"
    path.write_text(tomli_w.dumps(base))
    out = tmp_path / "run"
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(out)])
    assert r.exit_code == 0, r.output
    m = json.loads((out / "metrics.json").read_text())
    assert m["result"] == "ok" and m["reference"]["x_range_m"] == pytest.approx([-0.12, 0.12], abs=1e-9)
    assert m["reference"]["peak_acceleration_g_on_samples"] == pytest.approx(5.0, rel=0.01)
    bad = dict(base, trajectory=dict(base["trajectory"], params={"x9": 1.0}))
    path.write_text(tomli_w.dumps(bad))
    r = runner.invoke(app, ["run", "--config", str(path), "--out", str(tmp_path / "x")])
    assert r.exit_code == 2 and "trajectory.params.x9" in r.output and "did you mean 'x" in r.output
