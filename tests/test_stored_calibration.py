"""The calibrations pkmlab ships (``pkmlab/data/calibration/*.json``, written by ``pkmlab calibrate``)
agree with the code: their split is the evidence files', their chosen hypothesis exists with every
fitted value inside its stated range, and the default robots *are* that hypothesis at its fitted
values (issue 17, item 5: the default becomes the chosen hypothesis)."""

import math

import pytest

from pkmlab.analysis import inference as I
from pkmlab.analysis.evidence import load_evidence
from pkmlab.analysis.inference import stored
from pkmlab.scenarios.schema import load

ROBOTS = ("r4", "par2")


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_stored_result_matches_the_evidence_and_the_hypotheses(robot):
    res = stored(robot)
    assert res is not None and res["robot"] == robot and not res["interrupted"]
    ev = load_evidence(robot)
    assert res["protocol"]["split"] == {s: [i.id for i in ev.split(s)] for s in ("train", "heldout")}
    chosen = res["chosen"]
    assert chosen in I.HYPOTHESES and I.HYPOTHESES[chosen].robot == robot
    for h in res["hypotheses"]:
        hyp = I.HYPOTHESES[h["hypothesis"]]
        assert [u["name"] for u in h["unknowns"]] == [u.name for u in hyp.unknowns]
        for u in hyp.unknowns:
            assert u.inside(h["fitted"][u.name]), (h["hypothesis"], u.name)
    best = {h["hypothesis"]: h for h in res["hypotheses"]}
    held = {k: h["all"]["heldout_loss"] for k, h in best.items() if h["all"]}
    assert held[chosen] == min(held.values())


def _numbers(d, prefix=""):
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_numbers(v, f"{prefix}{k}."))
        elif isinstance(v, list) and v and all(isinstance(x, dict) for x in v):
            for x in v:
                out.update(_numbers(x, f"{prefix}{k}[{x.get('name', '')}]."))
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[prefix + k] = float(v)
        elif isinstance(v, list) and all(isinstance(x, (int, float)) for x in v):
            out.update({f"{prefix}{k}[{i}]": float(x) for i, x in enumerate(v)})
    return out


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_default_robot_is_the_chosen_hypothesis_at_its_fitted_values(robot):
    res = stored(robot)
    hyp = I.HYPOTHESES[res["chosen"]]
    fitted = next(h for h in res["hypotheses"] if h["hypothesis"] == res["chosen"])["fitted"]
    for name in (n for n in I.BASELINES[robot]["rigid"] if I.before_issue_17(n) is not None):
        default = load(name)
        fit = default.override(I.assignments(default, hyp, fitted))
        a, b = _numbers(default.to_dict()), _numbers(fit.to_dict())
        keys = set(a) | set(b)
        off = {k: (a.get(k), b.get(k)) for k in keys if k.split(".")[0] in ("robot", "plant", "controllers")
               and not (k in a and k in b and math.isclose(a[k], b[k], rel_tol=2e-4, abs_tol=1e-12))}
        # the fit integrates at 6 sub-steps: a default may use fewer where its accuracy allows
        off.pop("plant.substeps", None)
        assert not off, (name, off)
