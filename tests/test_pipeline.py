"""The scenario files and the one pipeline: the built-in TOML scenarios give the signals of the
Python experiment objects (and so of the stored reference runs), round-trip through TOML, and take
dotted overrides; derived gains are computed once and held by ``freeze``."""

import numpy as np
import pytest

import pkmlab
from pkmlab.errors import ConfigError
from pkmlab.experiments import delta_family as D
from pkmlab.experiments import pipeline as P
from pkmlab.experiments.par2_20g import Par2Experiment
from pkmlab.scenarios import Scenario, builtin_names

FIELDS = ("q_meas", "tau_cmd", "tau_applied", "x_true", "xdd_true")


def _same(a, b):
    n = a.n_steps
    assert n == b.n_steps
    for f in FIELDS:
        assert np.array_equal(getattr(a, f)[:n], getattr(b, f)[:n]), f


def test_par2_toml_gives_the_experiment_objects_signals_bitwise():
    b = P.build(Scenario.builtin("par2-20g").override(["trajectory.cycles=1"]))
    exp = Par2Experiment(n_cycles=1)
    _, ref = exp.reference()
    assert np.array_equal(b.reference().q, ref.q)
    for rc in b.resolved.controllers:
        _same(P.closed_loop(b, rc), exp.run_one(rc.name, ref))


@pytest.mark.parametrize("name, exp, names", [
    ("r4-30g", D.r4_30g(n_cycles=1), {"dual_space_adaptive": {}, "pd": {},
                                      "dual_space_adaptive_paper_gains": {"gamma": D.PAPER_GAMMA, "lambda0": D.PAPER_LAMBDA0}}),
    ("delta-adept", D.delta_adept(n_cycles=1), {"dual_space_ff": {}, "dual_space_adaptive": {}, "pd": {}}),
])
def test_delta_family_tomls_give_the_experiment_objects_signals_bitwise(name, exp, names):
    b = P.build(Scenario.builtin(name).override(["trajectory.cycles=1"]))
    _, ref = exp.reference()
    assert np.array_equal(b.reference().x, ref.x)
    for rc in b.resolved.controllers:
        if rc.name in names:
            kind = "dual_space_adaptive" if "adaptive" in rc.name else rc.name
            _same(P.closed_loop(b, rc), exp.run_one(kind, ref, **names[rc.name]))


@pytest.mark.parametrize("name", builtin_names())
def test_builtin_scenarios_round_trip_through_toml(name):
    sc = Scenario.builtin(name)
    again = Scenario.from_text(sc.to_toml(), "again")
    assert again == sc and again.to_toml() == sc.to_toml()


def test_overrides_select_by_name_and_are_checked():
    sc = Scenario.builtin("r4-30g")
    s2 = sc.override(["controllers.dual_space_adaptive.gains.lambda0=500", "trajectory.params.centre=[0.01, 0.0]",
                      "protocol.payload_kg=0.1"])
    assert s2.get("controllers.dual_space_adaptive.gains.lambda0") == 500
    assert s2.trajectory.params["centre"] == [0.01, 0.0] and s2.protocol.payload_kg == 0.1
    assert sc.protocol.payload_kg == 0.0  # immutable: a new scenario
    with pytest.raises(ConfigError, match="did you mean 'dual_space_adaptive'"):
        sc.override(["controllers.dual_space_adaptve.gains.kp=1"])
    with pytest.raises(ConfigError, match="protocol.sed.*did you mean 'seed'"):
        sc.override(["protocol.sed=1"])
    with pytest.raises(ConfigError, match="KEY.PATH=VALUE"):
        sc.override(["protocol.seed"])


def test_freeze_replaces_derived_gains_by_their_values():
    sc = Scenario.builtin("r4-30g").override(["trajectory.cycles=1", "steps.kffc_sweep.params.grid=[0.5, 0.6]",
                                              "controllers.dual_space_ff_not_retuned.gains.k_ffc=0.7",
                                              'comparison.change_from=""'])
    f = P.freeze(sc)
    k = f.get("controllers.dual_space_ff_retuned.gains.k_ffc")
    assert isinstance(k, float) and 0.5 <= k <= 0.6 and f.steps == []
    assert f.get("controllers.dual_space_ff_not_retuned.gains.k_ffc") == 0.7
    assert P.freeze(sc) is f  # once per process


def test_run_takes_a_name_and_refuses_other_things():
    with pytest.raises(ConfigError, match="takes a Scenario"):
        pkmlab.run(42)
    with pytest.raises(ConfigError, match="unknown scenario 'par3'"):
        pkmlab.run("par3")


def test_size_estimate_refuses_absurd_runs_before_sampling():
    b = P.build(Scenario.builtin("r4-30g").override(["trajectory.peak_acceleration_g=1e-4"]))
    est = P.estimate(b)
    assert est["control_periods"] > 1e6 and est["memory_bytes"] > P.MEMORY_LIMIT_BYTES
    with pytest.raises(ConfigError, match="GB of memory.*--yes"):
        P.check_size(b, yes=False)
    assert not hasattr(b, "_ref")  # nothing was sampled
    assert P.check_size(b, yes=True)["control_periods"] == est["control_periods"]


def test_the_metrics_section_chooses_space_and_window():
    sc = Scenario.builtin("delta-adept").override(["trajectory.cycles=1"])
    b = P.build(sc)
    rc = b.resolved.controllers[0]
    log = P.closed_loop(b, rc)
    cart = P.metrics_of(b, log)
    assert "rmse_mm" in cart and "rmse_deg" not in cart
    bj = P.build(sc.override(['metrics.space="joint"', 'metrics.window="trajectory"']))
    joint = P.metrics_of(bj, log)
    bj_run = P.build(sc.override(['metrics.space="joint"', 'metrics.window="run"']))
    joint_run = P.metrics_of(bj_run, log)
    assert "rmse_deg" in joint and "rmse_mm" not in joint
    # the hold at the start point is nearly error-free: over the whole run the RMS error is smaller
    assert joint_run["rmse_deg"] < joint["rmse_deg"]
    with pytest.raises(ConfigError, match="metrics.space"):
        Scenario.builtin("par2-20g").override(['metrics.space="cartesian"'])
