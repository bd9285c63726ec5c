"""Issue 17's acceptance: "a test refits from a perturbed start and lands within the reported
uncertainty" -- on the real PAR2 model, not a toy.

The paper's own PAR2 numbers identify none of its unknowns (every interval of the stored fit spans its
range, src/pkmlab/data/calibration/par2.json), so a refit there would land "inside" whatever it did. A
check that can fail needs evidence that does identify the unknowns: the PD rows of Table III as the
model itself gives them at a known truth, with 5 % multiplicative noise (seeded). The protocol then
fits two unknowns (the rotors' inertia and the joints' viscous friction, the best-conditioned pair of
the PD rows' Jacobian) from its default start, and again from a start moved off that fit by two
standard deviations: both the truth and the refit must land inside the first fit's 95 % intervals."""

import dataclasses
import math

import numpy as np
import pytest

from pkmlab.analysis import inference as I
from pkmlab.analysis.evidence import load_evidence
from pkmlab.studies import inference as SI

pytestmark = pytest.mark.slow

TRUTH = {"drive_inertia": 0.15, "viscous_friction": 1.5}
BUDGET = 40
"""CMA-ES evaluations per fit: at 20 (3 populations of 6) the fit is not converged from the box's middle."""


def _synthetic(hyp, ev, noise=0.05, seed=0):
    """The training items of ``ev`` with each ratio-compared row replaced by the model's own value at
    TRUTH times exp(noise N(0, 1)); bounds kept as they are."""
    scored = I.predict(hyp, TRUTH, ev)
    rng = np.random.default_rng(seed)
    items = []
    for it, r in zip(ev.items, scored["items"]):
        if it.split != "train":
            continue
        if it.compare == "ratio_within":
            it = dataclasses.replace(it, paper=r["predicted"] * math.exp(noise * rng.standard_normal()))
        items.append(it)
    return dataclasses.replace(ev, items=tuple(items))


def test_a_refit_from_a_perturbed_start_lands_within_the_reported_interval(tmp_path):
    hyp = I.Hypothesis("par2-refit-check", "par2", "the rotors' inertia and the viscous friction",
                       (I.PAR2_DRIVE_INERTIA, I.PAR2_VISCOUS), base=I.PAR2_BEFORE, fixed=I._PAR2_ELASTIC)
    ev = _synthetic(hyp, load_evidence("par2"))
    first = SI.fit_hypothesis(hyp, ev, BUDGET, tmp_path / "c.jsonl")
    ivs = {iv["name"]: iv for iv in first["intervals"]}
    for name, v in TRUTH.items():
        iv = ivs[name]
        assert iv["identified"], iv  # the interval is narrower than the range: the check below can fail
        assert iv["lo"] <= v <= iv["hi"], (name, v, iv)  # the truth is inside the reported 95 % interval
    # the start moved off the fit by twice each unknown's standard deviation, to opposite sides
    x0 = [u.unit_of(first["fitted"][u.name]) + s * 2.0 * ivs[u.name]["sd_unit"] for u, s in zip(hyp.unknowns, (1, -1))]
    assert all(0.0 < x < 1.0 for x in x0)
    again = SI.fit_hypothesis(hyp, ev, BUDGET, tmp_path / "c.jsonl", x0=x0, uncertainty=False)
    for name, v in again["fitted"].items():
        assert ivs[name]["lo"] <= v <= ivs[name]["hi"], (name, v, ivs[name], first["fitted"])
