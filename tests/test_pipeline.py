"""The scenario files and the one pipeline: the built-in TOML scenarios give the signals of the
Python experiment objects (and so of the stored reference runs), round-trip through TOML, and take
dotted overrides; derived gains are computed once and held by ``freeze``."""

import json
from dataclasses import replace

import numpy as np
import pytest

import pkmlab
from pkmlab.errors import ConfigError
from pkmlab.studies import delta_family as D
from pkmlab.studies import pipeline as P
from pkmlab.studies.par2_20g import Par2Experiment
from pkmlab.scenarios import Scenario, builtin_names

FIELDS = ("q_meas", "tau_cmd", "tau_applied", "x_true", "xdd_true")


def _same(a, b):
    n = a.n_steps
    assert n == b.n_steps
    for f in FIELDS:
        assert np.array_equal(getattr(a, f)[:n], getattr(b, f)[:n]), f


def _with_gains_of(sc: Scenario, gains: dict) -> Scenario:
    """``sc`` with each listed controller's TOML gains set to an experiment object's gains (a
    dataclass): every gain the TOML writes takes the object's value, the others stay at the defaults
    both share."""
    sets = []
    for name, g in gains.items():
        spec = next(c for c in sc.controllers if c.name == name)
        for key in spec.gains:
            value = getattr(g, key)
            sets.append(f"controllers.{name}.gains.{key}={json.dumps(list(value) if isinstance(value, tuple) else value)}")
    return sc.override(sets)


def _like_the_objects(sc: Scenario, exp) -> Scenario:
    """``sc``'s rigid twin (the objects are the rigid robot) of the robot before issue 17 (the objects'
    robot parameters: the default robots since are fitted ones), integrated as the object integrates its
    plant (its substeps: the elastic default may take others)."""
    from pkmlab.analysis.inference import before_issue_17

    before = before_issue_17(sc.name) or []
    return P.rigid_twin(sc.override(before + ["trajectory.cycles=1", f"plant.substeps={exp.substeps}"]))


def test_par2_toml_gives_the_experiment_objects_signals_bitwise():
    """The experiment object is the rigid robot with the rigid-era gains (it makes the stored reference
    runs): par2-20g's rigid twin with the object's gains (and substeps) gives its signals bit for bit."""
    exp = Par2Experiment(n_cycles=1)
    sc = _like_the_objects(Scenario.builtin("par2-20g"), exp)
    sc = _with_gains_of(sc, {"pd": exp.pd, "dual_mode": exp.dual_mode})
    assert sc.plant.model == "rigid" and sc.get("controllers.pd.gains.kp") == exp.pd.kp
    b = P.build(sc)
    _, ref = exp.reference()
    assert np.array_equal(b.reference().q, ref.q)
    assert {rc.name for rc in b.resolved.controllers} == {"pd", "dual_mode"}
    for rc in b.resolved.controllers:
        _same(P.closed_loop(b, rc), exp.run_one(rc.name, ref))


R4 = D.r4_30g(n_cycles=1)


@pytest.mark.parametrize("name, exp, runs", [
    # r4-30g (elastic by default) on its rigid twin, its gains set to the object's (rigid-era) ones:
    # the adaptive with the object's gains, and with the object's PID and the TOML's paper gamma and
    # lambda_0 (what dual_space_adaptive_paper_gains checked)
    ("r4-30g", R4, [("dual_space_adaptive", {"dual_space_adaptive": R4.adaptive}, {}),
                    ("dual_space_adaptive", {"dual_space_adaptive": replace(R4.adaptive, gamma=D.PAPER_GAMMA,
                                                                            lambda0=D.PAPER_LAMBDA0)},
                     {"gamma": D.PAPER_GAMMA, "lambda0": D.PAPER_LAMBDA0}),
                    ("pd", {"pd": R4.pd}, {})]),
    ("delta-adept", D.delta_adept(n_cycles=1), [("dual_space_ff", {}, {}), ("dual_space_adaptive", {}, {}),
                                                ("pd", {}, {})]),
], ids=["r4-30g", "delta-adept"])
def test_delta_family_tomls_give_the_experiment_objects_signals_bitwise(name, exp, runs):
    """Each run: (controller, the object's gains put into the TOML, the object's gain changes).
    r4-30g runs on its rigid twin with the object's substeps (the objects are the rigid robot; delta-adept
    is rigid as it is, and kept as it is)."""
    sc = Scenario.builtin(name).override(["trajectory.cycles=1"])
    if sc.plant.model != "rigid":
        sc = _like_the_objects(sc, exp)
    _, ref = exp.reference()
    for controller, toml_gains, changes in runs:
        b = P.build(_with_gains_of(sc, toml_gains))
        assert b.scenario.plant.model == "rigid"
        assert np.array_equal(b.reference().x, ref.x)
        rc = next(rc for rc in b.resolved.controllers if rc.name == controller)
        _same(P.closed_loop(b, rc), exp.run_one(controller, ref, **changes))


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
