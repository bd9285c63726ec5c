"""What a fit of the prototype's unknowns is worth (issue 17, item 4): the fitted values' uncertainty,
a leave-one-out table and a global sensitivity table, from the cached evaluations of
``analysis/inference.py``.

**Uncertainty: linearised (Gauss-Newton) intervals.** The training loss is the mean of squared
residuals r_i (``inference.residual``: log(predicted / paper) for an item compared by ratio). About
the best fit u* (in the unit box of the unknowns), r(u) ~ r* + J (u - u*), J by central differences
(one-sided at a bound; 2 p evaluations for p unknowns). With s^2 = |r*|^2 / (N - p) the residuals'
variance (N training residuals), the covariance of u is C = s^2 (J^T J)^+ (pseudo-inverse: a
direction no item sees has an infinite variance), and the 95 % interval of each unknown is
u*_k +- 1.96 sqrt(C_kk), mapped to the unknown's unit (a log-scale unknown's interval is
asymmetric) and clipped to its stated range. It is the Laplace approximation of the posterior under a
flat prior on the box; an unknown whose interval spans its whole range is reported not identified.

**Leave-one-out: PRESS residuals.** For the linearised model the residual of item i when it is left
out of the fit is exactly r_i / (1 - h_ii), h_ii the leverage (the diagonal of
H = J (J^T J)^+ J^T). The table gives, per training item, the in-fit and the left-out prediction
(paper x exp(r)) and whether each is within the item's factor. It costs no evaluation beyond the
Jacobian's; it is the linearised leave-one-out, not a refit per item.

**Sensitivity: Sobol indices** (SALib, Saltelli's sampling without second-order terms): N (p + 2)
candidates drawn over the whole box of the unknowns, each run on every item's scenario (training and
held out). Per item, the first-order index S1 (the share of the variance of the item's loss, the
squared log-ratio to the paper (``inference.item_loss``), that one unknown explains alone) and the
total index ST (with its interactions), with SALib's 95 % confidence half-widths. The loss is defined
for every candidate (a run that could not measure the item counts ``UNMEASURED_LOSS``), so a few
failed corners of the box do not void the table; an item whose loss is the same for every candidate
gets no indices.
"""

from __future__ import annotations

import math
from typing import Callable

import numpy as np

from .inference import Hypothesis

Z95 = 1.959964
MAX_LEVERAGE = 0.99
"""An item whose leverage h_ii exceeds this alone determines a direction of the unknowns: its PRESS
residual r_i / (1 - h_ii) is not a prediction (reported as none)."""
STEP = 0.05
"""[unit box] the central-difference step of the Jacobian: 5 % of each unknown's range (log range
for a log-scale unknown), large enough to step over the runs' discretisation noise."""


def _train_residuals(rec: dict) -> tuple[list[str], np.ndarray]:
    rows = [r for r in rec["items"] if r["split"] == "train"]
    return [r["id"] for r in rows], np.array([r["residual"] for r in rows], float)


def jacobian(hyp: Hypothesis, best: dict, evaluate: Callable[[dict], dict], step: float = STEP) -> dict:
    """The training residuals' Jacobian in the unit box at the best record ``best`` (``inference.record``
    with "values"): {"ids", "r" (N), "J" (N x p), "u" (p), "records" (the 2 p evaluations)}.
    ``evaluate(values)`` gives a record (an ``inference.Evaluator``)."""
    u = np.array([x.unit_of(best["values"][x.name]) for x in hyp.unknowns])
    ids, r = _train_residuals(best)
    J = np.zeros((len(ids), len(u)))
    recs = []
    for k in range(len(u)):
        lo, hi = max(u[k] - step, 0.0), min(u[k] + step, 1.0)
        ends = []
        for uk in (lo, hi):
            x = u.copy()
            x[k] = uk
            rec = evaluate(hyp.values(x)) if uk != u[k] else best
            recs.append(rec)
            ends.append(_train_residuals(rec)[1])
        J[:, k] = (ends[1] - ends[0]) / (hi - lo)
    return {"ids": ids, "r": r, "J": J, "u": u, "records": recs}


def intervals(hyp: Hypothesis, jac: dict) -> list[dict]:
    """The linearised 95 % interval of every unknown (module docstring): [{"name", "unit", "value",
    "lo", "hi", "range", "identified", "sd_unit" (the standard deviation in the unit box)}]."""
    r, J, u = jac["r"], jac["J"], jac["u"]
    n, p = J.shape
    s2 = float(r @ r) / max(n - p, 1)
    C = s2 * np.linalg.pinv(J.T @ J)
    out = []
    for k, x in enumerate(hyp.unknowns):
        sd = math.sqrt(C[k, k]) if C[k, k] > 0 and np.any(J[:, k]) else math.inf
        a, b = u[k] - Z95 * sd, u[k] + Z95 * sd
        out.append({"name": x.name, "unit": x.unit, "value": x.value(u[k]),
                    "lo": x.value(max(a, 0.0)) if math.isfinite(a) else x.lo,
                    "hi": x.value(min(b, 1.0)) if math.isfinite(b) else x.hi,
                    "range": [x.lo, x.hi], "sd_unit": sd, "identified": bool(a > 0.0 or b < 1.0)})
    return out


def leave_one_out(jac: dict, evidence) -> list[dict]:
    """PRESS residuals of the training items (module docstring): [{"id", "paper", "fit", "left_out",
    "leverage", "fit_holds", "left_out_holds"}]; predictions in the item's unit (paper x exp(r)) for an
    item compared by ratio; the other items (bounds: r = 0 when met) keep their residual."""
    r, J = jac["r"], jac["J"]
    H = J @ np.linalg.pinv(J.T @ J) @ J.T
    out = []
    for i, item_id in enumerate(jac["ids"]):
        it = evidence[item_id]
        h = float(H[i, i])
        ratio_item = it.compare in ("ratio_within", "same_side")
        if h > MAX_LEVERAGE:  # the item alone fixes a direction of the unknowns: no prediction without it
            out.append({"id": item_id, "paper": it.paper, "leverage": h, "residual": float(r[i]),
                        "left_out_residual": None, "fit": it.paper * math.exp(r[i]) if ratio_item else None,
                        "left_out": None, "fit_holds": None, "left_out_holds": None})
            continue
        rl = r[i] / (1.0 - h)
        row = {"id": item_id, "paper": it.paper, "leverage": h, "residual": float(r[i]), "left_out_residual": float(rl)}
        if ratio_item:
            f = it.factor if it.factor else math.inf
            row.update(fit=it.paper * math.exp(r[i]), left_out=it.paper * math.exp(rl),
                       fit_holds=bool(abs(r[i]) <= math.log(f)) if math.isfinite(f) else None,
                       left_out_holds=bool(abs(rl) <= math.log(f)) if math.isfinite(f) else None)
        else:
            row.update(fit=None, left_out=None, fit_holds=bool(r[i] == 0.0), left_out_holds=bool(rl == 0.0))
        out.append(row)
    return out


def sobol_problem(hyp: Hypothesis) -> dict:
    """SALib's problem over the unit box of the unknowns."""
    return {"num_vars": len(hyp.unknowns), "names": [u.name for u in hyp.unknowns],
            "bounds": [[0.0, 1.0]] * len(hyp.unknowns)}


def sobol_samples(hyp: Hypothesis, n: int, seed: int = 0) -> np.ndarray:
    """Saltelli's N (p + 2) points of the unit box (``n`` a power of 2)."""
    from SALib.sample import sobol as sample

    return sample.sample(sobol_problem(hyp), n, calc_second_order=False, seed=seed)


def sobol_indices(hyp: Hypothesis, records: list[dict], seed: int = 0) -> list[dict]:
    """Per item, S1 and ST of each unknown on the item's loss over the Saltelli ``records`` (in the
    samples' order): [{"id", "split", "S1": {name: (value, conf)}, "ST": {...}, "failed" (how many
    candidates could not measure it)}]; an item whose loss is constant over them gets None indices."""
    from SALib.analyze import sobol as analyze

    prob = sobol_problem(hyp)
    out = []
    for j, item in enumerate(records[0]["items"]):
        y = np.array([rec["items"][j]["loss"] for rec in records], float)
        row = {"id": item["id"], "split": item["split"], "S1": None, "ST": None,
               "failed": sum(rec["items"][j]["holds"] is None for rec in records)}
        if np.all(np.isfinite(y)):
            ly = y
            if np.ptp(ly) > 1e-12:
                res = analyze.analyze(prob, ly, calc_second_order=False, print_to_console=False, seed=seed)
                row["S1"] = {n: (float(res["S1"][k]), float(res["S1_conf"][k])) for k, n in enumerate(prob["names"])}
                row["ST"] = {n: (float(res["ST"][k]), float(res["ST_conf"][k])) for k, n in enumerate(prob["names"])}
        out.append(row)
    return out


__all__ = ["Z95", "MAX_LEVERAGE", "STEP", "jacobian", "intervals", "leave_one_out", "sobol_problem", "sobol_samples", "sobol_indices"]
