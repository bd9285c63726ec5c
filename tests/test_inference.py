"""Calibration as inference (issue 17, item 4): unknowns with stated ranges, the training loss, the
fit (CMA-ES / bounded scalar), its cache (resumable) and Ctrl-C (the best so far kept)."""

import json
import math

import pytest

from pkmlab.analysis import inference as I
from pkmlab.analysis.evidence import load_evidence
from pkmlab.errors import ConfigError

EV = load_evidence("r4")


@pytest.mark.parametrize("kw, msg", [
    (dict(lo=2.0, hi=1.0), "lo < hi"),
    (dict(lo=1.0, hi=1.0), "lo < hi"),
    (dict(lo=float("nan"), hi=1.0), "finite"),
    (dict(lo=0.0, hi=float("inf")), "finite"),
    (dict(lo=0.0, hi=1.0), "lo > 0"),
    (dict(lo=-1.0, hi=1.0, log=True), "lo > 0"),
])
def test_a_bad_range_is_refused(kw, msg):
    with pytest.raises(ConfigError, match=msg):
        I.Unknown("u", "plant.params.x", **kw)


def test_a_hypothesis_has_one_to_six_unique_unknowns_and_a_start_inside():
    u = I.Unknown("a", "plant.params.a", 1.0, 10.0)
    with pytest.raises(ConfigError, match="1 to 6"):
        I.Hypothesis("h", "r4", "", ())
    with pytest.raises(ConfigError, match="1 to 6"):
        I.Hypothesis("h", "r4", "", tuple(I.Unknown(f"u{i}", f"p.{i}", 1.0, 2.0) for i in range(7)))
    with pytest.raises(ConfigError, match="unique"):
        I.Hypothesis("h", "r4", "", (u, u))
    with pytest.raises(ConfigError, match="start"):
        I.Hypothesis("h", "r4", "", (u,), start={"a": 11.0})


def test_the_unit_box_maps_onto_the_range_and_back():
    u = I.Unknown("f", "plant.params.first_mode_hz", 20.0, 150.0)
    assert u.value(0.0) == pytest.approx(20.0) and u.value(1.0) == pytest.approx(150.0)
    assert u.value(0.5) == pytest.approx(math.sqrt(20.0 * 150.0))  # log scale: the geometric middle
    assert u.unit_of(u.value(0.3)) == pytest.approx(0.3)
    lin = I.Unknown("s", "controllers.pd.bandwidth", 0.3, 1.0, log=False)
    assert lin.value(0.5) == pytest.approx(0.65) and lin.value(7.0) == 1.0  # clipped


def _gains(assignments, name):
    pre = f"controllers.{name}.gains."
    return {k[len(pre):]: v for k, v in (x.split("=", 1) for x in assignments) if k.startswith(pre)}


def test_a_bandwidth_fraction_re_places_the_pid_on_its_design():
    """k_p s^2, k_d s, k_i s^3 for every controller of the kind; other keys pass as assignments."""
    from pkmlab.scenarios import resolve
    from pkmlab.scenarios.schema import load

    sc = load("r4-20g-payload")
    h = I.HYPOTHESES["r4-stiffness-and-gains"]
    a = I.assignments(sc, h, {"first_mode_hz": 87.5, "ff_bandwidth": 0.5, "adaptive_bandwidth": 1.0})
    assert "plant.params.first_mode_hz=87.5" in a
    sc = sc.override(I.BASELINES["r4"][h.base]["r4-20g-payload"])  # the fraction is of the base robot's gains
    g = next(c for c in resolve(sc).controllers if c.name == "dual_space_ff_tuned").gains
    assert g.kp == 22930.0
    got = _gains(a, "dual_space_ff_tuned")
    assert float(got["kp"]) == pytest.approx(g.kp * 0.25) and float(got["kd"]) == pytest.approx(g.kd * 0.5)
    assert float(got["ki"]) == pytest.approx(g.ki * 0.125)
    ad = next(c for c in resolve(sc).controllers if c.name == "dual_space_adaptive").gains
    got = _gains(a, "dual_space_adaptive")
    assert float(got["kp"]) == pytest.approx(ad.kp) and float(got["ki"]) == pytest.approx(ad.ki)  # s = 1: unchanged
    assert not any(x.startswith("controllers.pd.") for x in a)  # not of either kind


def test_the_training_scenarios_are_the_train_items():
    need = I.training_scenarios(EV)
    assert need == {"r4-20g-payload": {"dual_space_ff_tuned", "dual_space_adaptive"},
                    "r4-30g": {"dual_space_ff_retuned"}}


def _metrics(f_hz: float) -> dict:
    """Synthetic training metrics whose errors scale as (30 / f)^2 and K_ffc as the paper's at 40 Hz
    (a toy robot: the loss has one minimum, near f = 30 Hz for the rows)."""
    s = (30.0 / f_hz) ** 2
    row = lambda rmse, xy, z, k=None: {"finished": True, "result": "ok", "rmse_mm": rmse * s,  # noqa: E731
                                       "error_peaks_xy_mm": [-xy * s, xy * s], "error_peaks_z_mm": [-z * s, z * s],
                                       "torque_command_peak_nm": 40.0, **({"k_ffc": k} if k else {})}
    return {"r4-20g-payload": {"dual_space_ff_tuned": row(1.7, 1.2, 2.6, 0.825), "dual_space_adaptive": row(1.33, 1.0, 1.9)},
            "r4-30g": {"dual_space_ff_retuned": row(2.0, 2.8, 2.5, 0.625)}}


def test_the_loss_is_zero_on_the_paper_and_grows_away_from_it():
    from pkmlab.analysis.evidence import score

    at = I.loss(score(EV, _metrics(30.0)), "train")
    off = I.loss(score(EV, _metrics(45.0)), "train")
    none = I.loss(score(EV, {}), "train")
    assert at < off < none == pytest.approx(I.UNMEASURED_LOSS)


def test_a_fit_finds_the_minimum_and_a_rerun_reads_the_cache(tmp_path):
    h = I.Hypothesis("toy", "r4", "", (I.Unknown("f", "plant.params.first_mode_hz", 10.0, 100.0),))
    calls = []

    def ev(values):
        calls.append(values["f"])
        return _metrics(values["f"])

    cache = tmp_path / "fit.jsonl"
    r = I.fit(h, EV, budget=25, cache=cache, evaluate=ev)
    assert not r["interrupted"] and r["best"]["values"]["f"] == pytest.approx(30.0, rel=0.05)
    n = len(calls)
    assert n == len(cache.read_text().splitlines()) and n <= 25
    r2 = I.fit(h, EV, budget=25, cache=cache, evaluate=ev)
    assert len(calls) == n and r2["cached"] == len(r2["evaluations"])  # nothing evaluated twice
    assert r2["best"]["values"] == r["best"]["values"]


def test_a_two_unknown_fit_and_ctrl_c_keeps_the_best_so_far(tmp_path):
    h = I.Hypothesis("toy2", "r4", "", (I.Unknown("f", "plant.params.first_mode_hz", 10.0, 100.0),
                                        I.Unknown("g", "plant.params.other", 0.1, 1.0, log=False)))
    seen = []

    def ev(values):
        if len(seen) == 7:
            raise KeyboardInterrupt
        seen.append(values)
        return _metrics(values["f"])

    cache = tmp_path / "fit2.jsonl"
    r = I.fit(h, EV, budget=40, cache=cache, evaluate=ev)
    assert r["interrupted"] and len(r["evaluations"]) == 7
    best = min(r["evaluations"], key=lambda d: d["train_loss"])
    assert r["best"] == best and all(h.unknowns[0].inside(d["values"]["f"]) for d in r["evaluations"])
    assert len(cache.read_text().splitlines()) == 7
    cache.write_text(cache.read_text() + '{"key": "half-writ')  # a line a killed run left half written
    assert len(I.read_cache(cache)) == 7
    assert json.loads(cache.read_text().splitlines()[0])["values"].keys() == {"f", "g"}


@pytest.mark.slow(reason="about 3 s on the 2-core machine")
def test_running_some_controllers_gives_run_s_metrics():
    """pipeline.run_controllers (what a calibration evaluates) = pipeline.run's metrics of the same
    controllers, its K_ffc sweep included, bit for bit."""
    from pkmlab.scenarios import Scenario
    from pkmlab.studies import pipeline as P

    sc = Scenario.builtin("r4-20g-payload").override(["trajectory.cycles=1"])
    some = P.run_controllers(sc, ["dual_space_ff_tuned"])
    full = P.run(sc).metrics["dual_space_ff_tuned"]
    assert some.keys() == {"dual_space_ff_tuned"} and some["dual_space_ff_tuned"] == full
    assert "k_ffc" in full
    with pytest.raises(ConfigError, match="no controller 'nope'"):
        P.run_controllers(sc, ["nope"])


def test_a_gain_derived_in_another_scenario_comes_from_that_scenario_s_run_on_the_candidate(monkeypatch):
    """r4-30g's not-retuned feedforward takes the K_ffc that r4-20g-payload's sweep finds on the *same*
    candidate: r4-20g-payload runs first and its K_ffc is assigned, whatever the alphabet says."""
    from pkmlab.studies import pipeline as P

    order, seen = [], {}

    def fake(sc, names, tick=None):
        order.append(sc.name)
        if sc.name == "r4-20g-payload":
            return {n: {"k_ffc": 0.777, "first_mode_hz": sc.plant.params["first_mode_hz"]} for n in names}
        seen.update({c.name: c.gains.get("k_ffc") for c in sc.controllers})
        return {n: {} for n in names}

    monkeypatch.setattr(P, "run_controllers", fake)
    h = I.HYPOTHESES["r4-soft-transmission"]
    out = I.run_candidate(h, {"first_mode_hz": 33.0}, {"r4-30g": {"dual_space_ff_not_retuned"},
                                                         "r4-20g-payload": {"dual_space_ff_tuned"}})
    assert order == ["r4-20g-payload", "r4-30g"] and out["r4-20g-payload"]["dual_space_ff_tuned"]["first_mode_hz"] == 33.0
    assert seen["dual_space_ff_not_retuned"] == 0.777
    assert seen["dual_space_ff_retuned"] == "@kffc_sweep"  # its own sweep: untouched


def test_a_hypothesis_is_the_same_robot_whatever_the_built_in_scenario_holds():
    """Its base robot's assignments come first: a built-in scenario with other friction, stiffness and
    gains gives the same candidate (what lets the default robot become a fitted hypothesis)."""
    from pkmlab.scenarios.schema import load

    h = I.HYPOTHESES["r4-stiffness-and-gains"]
    v = {"first_mode_hz": 60.0, "ff_bandwidth": 0.5, "adaptive_bandwidth": 0.8}
    plain = load("r4-30g")
    other = plain.override(["robot.params.dry_friction=3.0", "plant.params.first_mode_hz=70.0", "plant.substeps=6",
                            "controllers.dual_space_ff_retuned.gains.kp=1000.0", "plant.passive_friction.ball_coulomb=0.1"])
    a, b = (s.override(I.assignments(s, h, v)) for s in (plain, other))
    assert a.to_dict() == b.to_dict()
    assert a.plant.params["first_mode_hz"] == 60.0 and a.get("robot.params.dry_friction") == 0.2


@pytest.mark.parametrize("name", [k for k in I.HYPOTHESES])
def test_every_hypothesis_builds_on_every_scenario_of_its_evidence(name):
    """At the middle and the corners of its box, on every scenario its robot's evidence names: a
    candidate the protocol cannot even build would be a fit of nothing (every item unmeasured)."""
    from pkmlab.scenarios.schema import load
    from pkmlab.studies.pipeline import build

    h = I.HYPOTHESES[name]
    for scenario in I.training_scenarios(load_evidence(h.robot), ("train", "heldout")):
        base = load(scenario)
        for u in (0.5, 0.0, 1.0):
            build(base.override(I.assignments(base, h, h.values([u] * len(h.unknowns)))))
