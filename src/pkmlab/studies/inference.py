"""A calibration as inference, end to end (issue 17, items 4-5): every hypothesis of a robot fitted by
the same protocol on the training half of the paper's evidence, each with its uncertainty and
leave-one-out table, the held-out half predicted, and a Sobol sensitivity table of the chosen one.
``pkmlab calibrate ROBOT`` runs it; ``pkmlab reproduce`` shows its stored result.

The protocol, fixed before fitting (``analysis/inference.py``, ``analysis/inference_stats.py``):

1. CMA-ES on the training loss, ``budget`` evaluations per hypothesis, from the hypothesis' start;
2. the training residuals' Jacobian at the best candidate (2 p evaluations), its linearised 95 %
   intervals and PRESS leave-one-out table;
3. the best candidate run on every item (training and held out): the held-out prediction;
4. the choice: the hypothesis with the lowest held-out loss whose every fitted value is inside its
   stated range (always true of a box-bounded fit; checked all the same), ties to the fewer unknowns;
5. Sobol indices of the chosen hypothesis over its whole box (N (p + 2) evaluations, every item).

All evaluations go through one JSON-lines cache (``Evaluator``): a rerun with the same cache
evaluates nothing twice. Ctrl-C stops the step under way and returns what is done so far, marked
interrupted (the best candidate of an interrupted fit is kept).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Callable

from ..analysis import inference as INF
from ..analysis import inference_stats as ST
from ..analysis.evidence import Evidence, load_evidence
from ..analysis.inference import STOPS


def hypotheses_of(robot: str) -> list[INF.Hypothesis]:
    """The built-in hypotheses of ``robot``, in their order."""
    return [h for h in INF.HYPOTHESES.values() if h.robot == robot]


def _summary(rec: dict) -> dict:
    return {"train_loss": rec["train_loss"], "heldout_loss": rec["heldout_loss"], "summary": rec["summary"]}


def fit_hypothesis(hyp: INF.Hypothesis, ev: Evidence, budget: int, cache: Path | None, seed: int = 0,
                   progress: Callable[[str, dict], None] | None = None, uncertainty: bool = True,
                   run: Callable[[dict], dict] | None = None, x0=None) -> dict:
    """Steps 1-3 of the protocol for one hypothesis: {"hypothesis", "description", "unknowns", "fitted",
    "train" (the best record), "all" (the best candidate on every item), "intervals", "loo",
    "evaluations", "interrupted"}. ``run(values)`` replaces the scenario runs ({scenario: {controller:
    metrics}}, tests); ``x0`` the start (a point of the unit box)."""
    tick = (lambda d: progress(hyp.name, d)) if progress else None
    res = INF.fit(hyp, ev, budget=budget, seed=seed, cache=cache, progress=tick, evaluate=run, x0=x0)
    best = res["best"]
    out = {"hypothesis": hyp.name, "description": hyp.description, "fixed": list(hyp.fixed),
           "unknowns": [{"name": u.name, "path": u.path, "lo": u.lo, "hi": u.hi, "unit": u.unit, "log": u.log,
                         "source": u.source} for u in hyp.unknowns],
           "evaluations": len(res["evaluations"]), "cached": res["cached"], "interrupted": res["interrupted"],
           "fitted": None if best is None else best["values"], "train": best, "all": None, "intervals": None,
           "loo": None}
    if best is None or res["interrupted"]:
        return out
    try:
        if uncertainty:
            E = INF.Evaluator(hyp, ev, ("train",), cache, run, tick)
            jac = ST.jacobian(hyp, best, E)
            out["intervals"] = ST.intervals(hyp, jac)
            out["loo"] = ST.leave_one_out(jac, ev)
        out["all"] = INF.Evaluator(hyp, ev, ("train", "heldout"), cache, run, tick)(best["values"])
    except STOPS:
        out["interrupted"] = True
    return out


def inside(result: dict) -> bool:
    """Every fitted value of a hypothesis' result inside its stated range."""
    f = result.get("fitted") or {}
    return bool(f) and all(u["lo"] <= f[u["name"]] <= u["hi"] for u in result["unknowns"])


def choose(results: list[dict]) -> str | None:
    """Step 4: the hypothesis with the lowest held-out loss among those with every value inside its
    range and a held-out prediction; ties to the fewer unknowns. None if there is none."""
    ok = [r for r in results if inside(r) and r.get("all") and math.isfinite(r["all"]["heldout_loss"])]
    if not ok:
        return None
    return min(ok, key=lambda r: (r["all"]["heldout_loss"], len(r["unknowns"])))["hypothesis"]


def sensitivity(hyp: INF.Hypothesis, ev: Evidence, n: int, cache: Path | None, seed: int = 0,
                progress: Callable[[str, dict], None] | None = None, run: Callable[[dict], dict] | None = None) -> dict:
    """Step 5: Sobol indices of every item over ``hyp``'s box (``n`` a power of 2): {"n", "samples",
    "items" (``sobol_indices``), "interrupted"}."""
    tick = (lambda d: progress(hyp.name + " (sensitivity)", d)) if progress else None
    E = INF.Evaluator(hyp, ev, ("train", "heldout"), cache, run, tick)
    X = ST.sobol_samples(hyp, n, seed)
    recs = []
    try:
        for x in X:
            recs.append(E(hyp.values(x)))
    except STOPS:
        return {"n": n, "samples": len(X), "evaluated": len(recs), "items": None, "interrupted": True}
    return {"n": n, "samples": len(X), "evaluated": len(recs), "items": ST.sobol_indices(hyp, recs, seed),
            "interrupted": False}


def calibrate(robot: str, hypotheses: list[INF.Hypothesis] | None = None, evidence: Evidence | None = None,
              budget: int = 120, sobol_n: int = 16, cache: Path | None = None, seed: int = 0,
              progress: Callable[[str, dict], None] | None = None, run: Callable[[dict], dict] | None = None,
              baselines_too: bool = True) -> dict:
    """The whole protocol (module docstring) for ``robot``: {"robot", "evidence", "protocol",
    "hypotheses" (``fit_hypothesis`` each), "chosen", "sensitivity", "interrupted"}. ``sobol_n`` = 0
    skips the sensitivity table; ``baselines_too`` runs the robots it is compared with first
    (``inference.BASELINES``: rigid, and the elastic robot before issue 17; not with ``run``)."""
    ev = evidence or load_evidence(robot)
    hyps = hypotheses or hypotheses_of(robot)
    results, interrupted = [], False
    baselines = {}
    try:
        for name in (INF.BASELINES.get(robot, {}) if baselines_too and run is None else {}):
            baselines[name] = INF.baseline_record(robot, name, ev, cache)
            if progress:
                progress(name, baselines[name])
    except STOPS:
        return {"robot": robot, "evidence": ev.path, "protocol": {}, "baselines": baselines, "hypotheses": [],
                "chosen": None, "sensitivity": None, "interrupted": True}
    for h in hyps:
        r = fit_hypothesis(h, ev, budget, cache, seed, progress, run=run)
        results.append(r)
        if r["interrupted"]:
            interrupted = True
            break
    chosen = None if interrupted else choose(results)
    sens = None
    if chosen and sobol_n:
        sens = sensitivity(INF.HYPOTHESES.get(chosen) or next(h for h in hyps if h.name == chosen), ev, sobol_n,
                           cache, seed, progress, run)
        interrupted = sens["interrupted"]
    return {"robot": robot, "evidence": ev.path, "protocol": {"budget": budget, "sobol_n": sobol_n, "seed": seed,
            "loss": "mean squared log-ratio over the training items (analysis/inference.py)",
            "split": {s: [i.id for i in ev.split(s)] for s in ("train", "heldout")}},
            "baselines": baselines, "hypotheses": results, "chosen": chosen, "sensitivity": sens, "interrupted": interrupted}


__all__ = ["hypotheses_of", "fit_hypothesis", "inside", "choose", "sensitivity", "calibrate"]
