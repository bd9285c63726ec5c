"""Tables III-V predicted (issue 9, item 4): every row of the paper's tables beside the rigid robot's
and the elastic robot's figure, the ratio of each to the paper's, and the paper's comparisons on both
robots.

The default robots are fitted on the training half of the paper's evidence (issue 17,
``analysis/inference.py``): R4 on Table IV, PAR2 on Table III's PD rows; the table marks those rows
*training*, and every other row is a prediction of the model. The errors compared are the encoder-measured ones (FK of the motor angles
for R4, the motor angles for PAR2): what a robot without an external sensor reports, most likely
what the paper's tables show.

Input: ``{scenario: {controller: metrics}}`` for each plant (``metrics.json``'s "controllers"); the
paper's values are ``pkmlab/data/paper_results.json``.
"""

from __future__ import annotations

import json
import math
from importlib import resources

GOAL = 1.5
"""The issue's goal: every predicted row within a factor of 1.5 of the paper's (not a pass criterion)."""

# (table, scenario, our controller, the paper's controller key, quantity, our metric, index, paper key, index)
_TABLE_III = [("III", "par2-20g", c, c, q, m, i, m, i)
              for c in ("pd", "dual_mode")
              for q, m in (("error peak", "error_peaks_deg"), ("stop-point error", "stop_point_errors_deg"))
              for i in (0, 1)]


def _delta_rows(table, scenario, ours):
    rows = []
    for c, paper_c in ours:
        for q, m, pk in (("XY error peak", "error_peaks_xy_mm", "error_peaks_xy_mm"),
                         ("Z error peak", "error_peaks_z_mm", "error_peaks_z_mm")):
            rows += [(table, scenario, c, paper_c, q, m, i, pk, i) for i in (0, 1)]
        rows.append((table, scenario, c, paper_c, "RMSE", "rmse_mm", None, "rmse_mm", None))
    return rows


ROWS = (_TABLE_III
        + _delta_rows("IV", "r4-20g-payload", (("dual_space_adaptive", "dual_space_adaptive"),
                                                ("dual_space_ff_tuned", "dual_space_ff")))
        + _delta_rows("V", "r4-30g", (("dual_space_adaptive", "dual_space_adaptive"),
                                       ("dual_space_ff_not_retuned", "dual_space_ff"))))
"""Every row of Tables III-V: (table, scenario, controller, paper controller, quantity, metric, index,
paper key, paper index); index None for a scalar, 0/1 for the min/max of a range."""

def fitted_on(table: str, controller: str) -> str:
    """The robot whose default was fitted on this row ("" for a predicted row): R4 on every row of
    Table IV, PAR2 on Table III's PD rows (the evidence files' training split)."""
    return "r4" if table == "IV" else "par2" if (table, controller) == ("III", "pd") else ""

PAPER_SCENARIOS = ("par2-20g", "r4-20g-payload", "r4-30g")


def paper_results() -> dict:
    return json.loads(resources.files("pkmlab").joinpath("data/paper_results.json").read_text(encoding="utf-8"))


def _get(d: dict | None, key: str, index):
    if d is None or key not in d or d[key] is None:
        return math.nan
    v = d[key]
    try:
        return float(v if index is None else v[index])
    except (TypeError, IndexError, ValueError):
        return math.nan


def _ratio(a: float, b: float) -> float:
    return a / b if math.isfinite(a) and math.isfinite(b) and b != 0 else math.nan


def prediction_rows(elastic: dict, rigid: dict, paper: dict | None = None) -> list[dict]:
    """One dict per row of ``ROWS``: table, scenario, controller, quantity, which ("min"/"max"/""),
    paper, rigid, elastic (floats, nan if missing), rigid_ratio, elastic_ratio (ours / paper's),
    calibrated (the robot fitted on the row, ``fitted_on``, or "": a prediction)."""
    paper = paper_results() if paper is None else paper
    out = []
    for table, sc, c, pc, q, m, i, pk, pi in ROWS:
        p = _get(paper.get(sc, {}).get(pc), pk, pi)
        r = _get(rigid.get(sc, {}).get(c), m, i)
        e = _get(elastic.get(sc, {}).get(c), m, i)
        out.append({"table": table, "scenario": sc, "controller": c, "quantity": q,
                    "which": "" if i is None else ("min" if i == 0 else "max"), "paper": p, "rigid": r,
                    "elastic": e, "rigid_ratio": _ratio(r, p), "elastic_ratio": _ratio(e, p),
                    "calibrated": fitted_on(table, c)})
    return out


def _width(d, key):
    return _get(d, key, 1) - _get(d, key, 0)


def _peak(d, key):
    return max(abs(_get(d, key, 0)), abs(_get(d, key, 1)))


def _comparison_values(m: dict) -> dict:
    """The comparisons' values of one set of metrics ({scenario: {controller: metrics}})."""
    p2 = m.get("par2-20g", {})
    a, b = m.get("r4-20g-payload", {}), m.get("r4-30g", {})

    def rm(d, c):
        return _get(d.get(c), "rmse_mm", None)

    return {
        "dm_pd_stop": _ratio(_width(p2.get("dual_mode"), "stop_point_errors_deg"),
                             _width(p2.get("pd"), "stop_point_errors_deg")),
        "dm_pd_peak": _ratio(_peak(p2.get("dual_mode"), "error_peaks_deg"), _peak(p2.get("pd"), "error_peaks_deg")),
        "adaptive_ff_20g": _ratio(rm(a, "dual_space_adaptive"), rm(a, "dual_space_ff_tuned")),
        "adaptive_ff_30g": _ratio(rm(b, "dual_space_adaptive"), rm(b, "dual_space_ff_not_retuned")),
        "ff_20_30": _ratio(rm(b, "dual_space_ff_not_retuned"), rm(a, "dual_space_ff_tuned")),
        "adaptive_20_30": _ratio(rm(b, "dual_space_adaptive"), rm(a, "dual_space_adaptive")),
    }


COMPARISONS = (
    ("dm_pd_stop", "PAR2: Dual Mode / PD stop-point error range"),
    ("dm_pd_peak", "PAR2: Dual Mode / PD largest error peak"),
    ("adaptive_ff_20g", "R4 20 G + 200 g: adaptive / feedforward RMSE"),
    ("adaptive_ff_30g", "R4 30 G: adaptive / not-retuned feedforward RMSE"),
    ("ff_20_30", "R4 feedforward RMSE, 30 G (not retuned) / 20 G"),
    ("adaptive_20_30", "R4 adaptive RMSE, 30 G / 20 G"),
)


def _paper_as_metrics(paper: dict) -> dict:
    """The paper's values in our metrics' layout (its feedforward under both of our names)."""
    p2 = paper["par2-20g"]
    a, b = paper["r4-20g-payload"], paper["r4-30g"]
    return {"par2-20g": {"pd": p2["pd"], "dual_mode": p2["dual_mode"]},
            "r4-20g-payload": {"dual_space_adaptive": a["dual_space_adaptive"], "dual_space_ff_tuned": a["dual_space_ff"]},
            "r4-30g": {"dual_space_adaptive": b["dual_space_adaptive"], "dual_space_ff_not_retuned": b["dual_space_ff"]}}


def comparisons(elastic: dict, rigid: dict, paper: dict | None = None) -> list[dict]:
    """The paper's comparisons on both robots: label, paper, rigid, elastic (ratios), and whether each
    robot's ratio is on the paper's side of 1 (rigid_same, elastic_same; None if missing)."""
    paper = paper_results() if paper is None else paper
    pv, rv, ev = _comparison_values(_paper_as_metrics(paper)), _comparison_values(rigid), _comparison_values(elastic)

    def same(x, p):
        if not (math.isfinite(x) and math.isfinite(p)):
            return None
        return (x < 1.0) == (p < 1.0)

    return [{"key": k, "label": label, "paper": pv[k], "rigid": rv[k], "elastic": ev[k],
             "rigid_same": same(rv[k], pv[k]), "elastic_same": same(ev[k], pv[k])} for k, label in COMPARISONS]


def transmissions_text() -> str:
    """The default robots' fitted values (the stored calibrations' chosen hypotheses), in one paragraph."""
    from .inference import stored

    parts = []
    for name in ("r4", "par2"):
        res = stored(name)
        if not res or not res.get("chosen"):
            continue
        h = next(h for h in res["hypotheses"] if h["hypothesis"] == res["chosen"])
        units = {u["name"]: u["unit"] for u in h["unknowns"]}
        vals = ", ".join(f"{k} = {v:.4g}{' ' + units[k] if units[k] and not units[k].startswith('of') else ''}"
                         for k, v in h["fitted"].items())
        parts.append(f"{name.upper()} ({res['chosen']}): {vals}")
    if not parts:
        return ""
    return ("The default robots, fitted on the training rows (`pkmlab calibrate`, docs/prediction.md §8; the "
            "other numbers are chosen from the parts, `docs/elastic.md`): " + "; ".join(parts) + ".")


MODE_SCENARIOS = {"R4": "r4-20g-payload", "PAR2": "par2-20g"}
"""The scenario whose (calibrated) elastic robot each modes figure shows, without payload."""


def modes_figures(folder, n: int = 31) -> tuple[dict, str]:
    """The first-mode maps of the calibrated elastic robots (``figures.modes.plot_first_mode_map``)
    into folder/figures/modes_<robot>.png, and a paragraph with the range of f_1 over each robot's
    region (motors locked). Returns ({robot: path relative to folder}, text)."""
    from pathlib import Path

    from ..plant.modes import first_mode_range
    from ..scenarios import Scenario
    from ..report.figures.modes import plot_first_mode_map
    from ..studies.pipeline import build

    folder = Path(folder)
    (folder / "figures").mkdir(parents=True, exist_ok=True)
    paths, parts = {}, []
    for name, sc in MODE_SCENARIOS.items():
        b = build(Scenario.builtin(sc))
        robot = b.true_robot.with_params(payload_mass=0.0)
        tr = b.resolved.plant_params.resolve(robot)
        rel = f"figures/modes_{name.lower()}.png"
        plot_first_mode_map(robot, tr, folder / rel, n=n, title=f"{name}, calibrated elastic robot: first mode")
        paths[name] = rel
        rng = first_mode_range(robot, tr, motors="locked")
        parts.append(f"{name}: f_1 = {tr.first_mode_hz:.1f} Hz at the reference pose, {rng['min_hz']:.1f}-"
                     f"{rng['max_hz']:.1f} Hz over the workspace (motors locked; {tr.free_hz:.1f} Hz with them free), "
                     f"k = {tr.stiffness:.0f} N.m/rad, c = {tr.damping:.3g} N.m.s/rad, J_m = {tr.motor_inertia:g} kg m^2")
    return paths, "The calibrated robots' first modes (`plant/modes.py`): " + "; ".join(parts) + "."


def _fmt(v: float, digits: int = 3) -> str:
    return "-" if not math.isfinite(v) else f"{v:.{digits}g}"


def _within(r: float) -> bool:
    return math.isfinite(r) and r > 0 and 1.0 / GOAL <= r <= GOAL


def summary(rows: list[dict], comps: list[dict]) -> dict:
    """Counts: predicted rows (not training rows) within the goal, per robot model; comparisons on the
    paper's side."""
    pred = [r for r in rows if not r["calibrated"]]
    return {"predicted_rows": len(pred),
            "rigid_within": sum(_within(r["rigid_ratio"]) for r in pred),
            "elastic_within": sum(_within(r["elastic_ratio"]) for r in pred),
            "comparisons": len(comps),
            "rigid_same_side": sum(bool(c["rigid_same"]) for c in comps),
            "elastic_same_side": sum(bool(c["elastic_same"]) for c in comps)}


def summary_paragraph(rows: list[dict], comps: list[dict], verdicts: tuple[str, ...] = ()) -> str:
    """What was and was not reproduced, in words, from the prediction table and the comparisons (the
    head of reproduce's report): the counts per robot, the comparisons whose side differs from the
    paper's, the predicted rows furthest from the paper's, and ``verdicts`` (e.g. the 100 G run's)."""
    s = summary(rows, comps)
    pred = [r for r in rows if not r["calibrated"]]
    cal = [r for r in rows if r["calibrated"]]
    L = [f"**Summary.** Of the paper's {s['predicted_rows']} predicted rows of Tables III-V, "
         f"**{s['elastic_within']}** land within x{GOAL:g} of the paper's on the elastic robot (the default), "
         f"{s['rigid_within']} on the rigid one"]
    by_robot: dict[str, list[dict]] = {}
    for r in cal:
        by_robot.setdefault(r["calibrated"], []).append(r)
    if by_robot:  # the training rows, per robot
        L[-1] += "; " + ", ".join(f"{robot} is fitted on {len(rs)} row{'s' if len(rs) != 1 else ''} of Table "
                                  f"{rs[0]['table']}" for robot, rs in by_robot.items())
    L[-1] += "."
    L.append(f"The paper's comparisons: {s['elastic_same_side']} of {s['comparisons']} come out on the paper's side on "
             f"the elastic robot, {s['rigid_same_side']} of {s['comparisons']} on the rigid one.")
    missed = [c for c in comps if c["elastic_same"] is False]
    if missed:
        L.append("Not reproduced on the elastic robot: " + "; ".join(
            f"{c['label']} (paper {_fmt(c['paper'])}, pkmlab {_fmt(c['elastic'])})" for c in missed) + ".")
    far = sorted((r for r in pred if math.isfinite(r["elastic_ratio"]) and r["elastic_ratio"] > 0),
                 key=lambda r: -abs(math.log(r["elastic_ratio"])))[:3]
    far = [r for r in far if not _within(r["elastic_ratio"])]
    if far:
        L.append("Furthest from the paper (elastic / paper): " + "; ".join(
            f"Table {r['table']} {r['controller']} {r['quantity']}{' (' + r['which'] + ')' if r['which'] else ''} "
            f"x{_fmt(r['elastic_ratio'])}" for r in far) + ".")
    unmeasured = [r for r in pred if not math.isfinite(r["elastic_ratio"])]
    if unmeasured:
        L.append(f"{len(unmeasured)} predicted rows were not measured (a run did not finish).")
    return " ".join(L + list(verdicts)) + "\n"


def markdown(rows: list[dict], comps: list[dict], transmissions: str = "", modes: tuple[dict, str] | None = None) -> str:
    """The prediction table and the comparisons, as a report section; ``modes``: ``modes_figures``'
    result, shown at the end."""
    s = summary(rows, comps)
    L = ["## Tables III-V predicted: rigid and elastic robots beside the paper\n",
         "Every row of the paper's Tables III-V, the encoder-measured errors (FK of the motor angles for R4). "
         "The elastic robot is the default plant (`[plant] model = \"elastic\"`); the rigid one is the same scenario "
         "with `plant.model=\"rigid\"` and the same gains. The default robots are fitted on the rows marked "
         "*training* (`pkmlab calibrate`); every other row is a prediction. Ratio = ours / the paper's; the goal is every "
         f"predicted row within x{GOAL:g} (bold: outside).\n"]
    if transmissions:
        L.append(transmissions + "\n")
    L.append("| table | controller | quantity | paper | rigid | elastic | rigid / paper | elastic / paper |")
    L.append("|---|---|---|---|---|---|---|---|")
    for r in rows:
        q = r["quantity"] + (f" ({r['which']})" if r["which"] else "")
        unit = " [deg]" if r["table"] == "III" else " [mm]"

        def rat(v, cal=r["calibrated"]):
            t = _fmt(v, 3)
            return t if cal or _within(v) or t == "-" else f"**{t}**"

        mark = " *training*" if r["calibrated"] else ""
        L.append(f"| {r['table']} | {r['controller']} | {q}{unit}{mark} | {_fmt(r['paper'])} | {_fmt(r['rigid'])} | "
                 f"{_fmt(r['elastic'])} | {rat(r['rigid_ratio'])} | {rat(r['elastic_ratio'])} |")
    L.append("")
    L.append(f"Predicted rows within x{GOAL:g} of the paper's: **{s['elastic_within']} of {s['predicted_rows']}** on "
             f"the elastic robot, {s['rigid_within']} of {s['predicted_rows']} on the rigid one.\n")
    L.append("**The paper's comparisons** (ratios; *same side*: below 1 where the paper's is, or above):\n")
    L.append("| comparison | paper | rigid | elastic | rigid same side | elastic same side |")
    L.append("|---|---|---|---|---|---|")

    def yn(v):
        return "-" if v is None else ("yes" if v else "**no**")

    for c in comps:
        L.append(f"| {c['label']} | {_fmt(c['paper'])} | {_fmt(c['rigid'])} | {_fmt(c['elastic'])} | "
                 f"{yn(c['rigid_same'])} | {yn(c['elastic_same'])} |")
    L.append("")
    L.append(f"On the paper's side: {s['elastic_same_side']} of {s['comparisons']} on the elastic robot, "
             f"{s['rigid_same_side']} of {s['comparisons']} on the rigid one.\n")
    if modes:
        paths, text = modes
        L.append(text + "\n")
        L += [f"![{name}: first mode over the workspace]({p})\n" for name, p in paths.items()]
    return "\n".join(L)


__all__ = ["ROWS", "fitted_on", "PAPER_SCENARIOS", "COMPARISONS", "GOAL", "paper_results", "prediction_rows",
           "comparisons", "summary", "summary_paragraph", "markdown", "transmissions_text", "modes_figures"]
