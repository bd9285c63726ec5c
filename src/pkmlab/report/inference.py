"""Markdown of a calibration as inference (``studies/inference.py``'s result, or the file
``pkmlab calibrate`` writes): the hypothesis table, each hypothesis' fitted values with their 95 %
intervals, the chosen one's leave-one-out and Sobol tables, and its prediction item by item."""

from __future__ import annotations

import math


def _g(v, d: int = 3) -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else f"{v:.{d}g}"


def _holds(s: dict | None, split: str) -> str:
    if not s:
        return "-"
    x = s["summary"][split]
    return f"{x['hold']} of {x['items']}"


def _item(rec: dict | None, item_id: str):
    if not rec:
        return None
    return next((r["predicted"] for r in rec["items"] if r["id"] == item_id), None)


def hypothesis_table(res: dict) -> str:
    """One row per hypothesis: unknowns, fitted values, training and held-out hold / loss, the best K_ffc
    and the 100 G claims (when the robot has them)."""
    r4 = res["robot"] == "r4"
    head = ["hypothesis", "unknowns", "fitted", "train: hold / loss", "held-out: hold / loss"]
    if r4:
        head += ["best K_ffc (paper 0.625 / 0.825 kg)", "100 G: encoder peak / Z error"]
    L = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for h in res["hypotheses"]:
        units = {u["name"]: u["unit"] for u in h["unknowns"]}
        fitted = ", ".join(f"{k} = {_g(v, 4)}{' ' + units[k] if units[k] and not units[k].startswith('of') else ''}"
                           for k, v in (h["fitted"] or {}).items()) or "-"
        t, a = h["train"], h["all"]
        cells = [h["hypothesis"] + (" (**chosen**)" if h["hypothesis"] == res.get("chosen") else "")
                 + (" (interrupted)" if h["interrupted"] else ""),
                 str(len(h["unknowns"])), fitted,
                 f"{_holds(t, 'train')} / {_g(t['train_loss']) if t else '-'}",
                 f"{_holds(a, 'heldout')} / {_g(a['heldout_loss']) if a else '-'}"]
        if r4:
            cells += [f"{_g(_item(t, 'kffc-best-no-payload'))} / {_g(_item(t, 'kffc-best-payload'))}",
                      f"{_g(_item(a, '100g-encoder-peak-acceleration'))} G / {_g(_item(a, '100g-encoder-z-error'))} mm"]
        L.append("| " + " | ".join(cells) + " |")
    return "\n".join(L) + "\n"


def intervals_table(h: dict) -> str:
    """A hypothesis' fitted values, 95 % intervals and stated ranges."""
    L = ["| unknown | fitted | 95 % interval (linearised) | stated range | identified | range's source |",
         "|---|---|---|---|---|---|"]
    iv = {r["name"]: r for r in (h.get("intervals") or [])}
    for u in h["unknowns"]:
        v = (h["fitted"] or {}).get(u["name"])
        r = iv.get(u["name"])
        unit = f" {u['unit']}" if u["unit"] else ""
        L.append(f"| {u['name']} | {_g(v, 4)}{unit} | "
                 + (f"{_g(r['lo'], 4)} - {_g(r['hi'], 4)}" if r else "-") + f" | {_g(u['lo'], 4)} - {_g(u['hi'], 4)}{unit} | "
                 + ("-" if not r else "yes" if r["identified"] else "**no** (spans the range)")
                 + f" | {u['source'].replace('|', '/')} |")
    return "\n".join(L) + "\n"


def loo_table(h: dict) -> str:
    """The PRESS leave-one-out table of a hypothesis' training items."""
    L = ["| training item | paper | in the fit | left out (PRESS) | leverage | holds: fit / left out |",
         "|---|---|---|---|---|---|"]
    yn = {True: "yes", False: "**no**", None: "-"}
    for r in h.get("loo") or []:
        left = "- (leverage 1: it alone fixes a direction)" if r["left_out_residual"] is None else _g(r["left_out"])
        L.append(f"| {r['id']} | {_g(r['paper'])} | {_g(r['fit'])} | {left} | {r['leverage']:.2f} | "
                 f"{yn[r['fit_holds']]} / {yn[r['left_out_holds']]} |")
    return "\n".join(L) + "\n"


def sensitivity_table(res: dict) -> str:
    """Sobol total indices ST (S1 in brackets) of the chosen hypothesis, one row per item."""
    s = res.get("sensitivity")
    if not s or not s.get("items"):
        return "(no sensitivity table: " + ("interrupted" if s else "not computed") + ")\n"
    names = next((list(r["ST"]) for r in s["items"] if r["ST"]), [])
    L = ["| item | split | " + " | ".join(names) + " | runs that could not measure it |",
         "|---|---|" + "---|" * len(names) + "---|"]
    for r in s["items"]:
        fails = str(r.get("failed", "-"))
        if r["ST"] is None:
            L.append(f"| {r['id']} | {r['split']} | " + " | ".join("-" for _ in names) + f" | {fails} |")
            continue
        L.append(f"| {r['id']} | {r['split']} | " + " | ".join(
            f"{max(r['ST'][n][0], 0):.2f} ({max(r['S1'][n][0], 0):.2f})" for n in names) + f" | {fails} |")
    return "\n".join(L) + "\n"


def calibration_markdown(res: dict) -> str:
    """The whole result as markdown."""
    L = [f"## Calibration as inference: {res['robot']}", "",
         f"Protocol: {res['protocol']['budget']} CMA-ES evaluations per hypothesis on the "
         f"{len(res['protocol']['split']['train'])} training items ({res['protocol']['loss']}); "
         f"{len(res['protocol']['split']['heldout'])} items held out.", "",
         hypothesis_table(res)]
    L.append(f"Chosen (the best held-out prediction with every value inside its range): "
             f"{res['chosen'] or 'none'}.\n")
    for h in res["hypotheses"]:
        L += [f"### {h['hypothesis']}", "", h["description"], "", intervals_table(h)]
        if h["hypothesis"] == res.get("chosen") and h.get("loo"):
            L += ["Leave-one-out (PRESS residuals of the linearised fit):", "", loo_table(h)]
    if res.get("sensitivity"):
        L += ["### Sensitivity (Sobol total index ST, first-order S1 in brackets, of each item's loss; "
              f"N = {res['sensitivity']['n']}, {res['sensitivity']['samples']} runs)", "", sensitivity_table(res)]
    return "\n".join(L)


def _mark(rec: dict | None, item_id: str) -> str:
    if not rec:
        return "-"
    r = next((x for x in rec["items"] if x["id"] == item_id), None)
    if r is None:
        return "-"
    h = {True: "", False: " ✗", None: " (not measured)"}[r["holds"]]
    return _g(r["predicted"]) + h


def prediction_table(res: dict, evidence) -> str:
    """Every item: paper, then the baselines' and the new default's predictions (✗: outside the item's
    criterion); held-out items in bold."""
    base = res.get("baselines") or {}
    chosen = next((h for h in res["hypotheses"] if h["hypothesis"] == res.get("chosen")), None)
    cols = list(base) + ([f"new default ({chosen['hypothesis']})"] if chosen else [])
    recs = list(base.values()) + ([chosen["all"]] if chosen else [])
    L = ["| item | split | criterion | paper | " + " | ".join(cols) + " |", "|---|---|---|---|" + "---|" * len(cols)]
    for it in evidence.items:
        name = f"**{it.id}**" if it.split == "heldout" else it.id
        L.append(f"| {name} | {it.split} | {it.criterion()} | {_g(it.paper)} | "
                 + " | ".join(_mark(r, it.id) for r in recs) + " |")
    L.append("")
    for split in ("train", "heldout"):
        L.append(f"- {split}: " + "; ".join(f"{c} {_holds(r, split)} hold" for c, r in zip(cols, recs)))
    return "\n".join(L) + "\n"


def calibration_section(folder=None) -> str:
    """reproduce's section on the stored calibrations: per robot, the hypothesis table, the chosen
    hypothesis' values and intervals, every item on the baselines and the new default, the sensitivity
    table, and the predicted-vs-paper scatter (written into ``folder``/figures when given)."""
    from pathlib import Path

    from ..analysis.evidence import load_evidence
    from ..analysis.inference import stored

    parts = []
    for robot, title in (("r4", "R4"), ("par2", "PAR2")):
        res = stored(robot)
        if res is None:
            continue
        ev = load_evidence(robot)
        chosen = next((h for h in res["hypotheses"] if h["hypothesis"] == res.get("chosen")), None)
        P = [f"### {title}", "",
             f"Stored result of `pkmlab calibrate {robot}` (pkmlab {res['pkmlab']['version']}; "
             f"{res['protocol']['budget']} CMA-ES evaluations per hypothesis); rerun it to refit.", "",
             hypothesis_table(res),
             f"Chosen: **{res.get('chosen') or 'none'}**.", ""]
        if chosen:
            P += [intervals_table(chosen)]
        P += ["Every item (held-out ones in bold) on the baselines and the new default:", "", prediction_table(res, ev)]
        if folder is not None:
            from .figures.calibration import prediction_scatter

            keys = {"rigid": "rigid"}
            series = [(n, keys.get(n, "today"), r) for n, r in (res.get("baselines") or {}).items()]
            if chosen and chosen.get("all"):
                series.append(("new default", "default", chosen["all"]))
            fig = Path(folder) / "figures" / f"calibration-{robot}.png"
            fig.parent.mkdir(parents=True, exist_ok=True)
            prediction_scatter(series, ev, fig, f"{title}: pkmlab against the paper, item by item")
            P += [f"![{title} predicted against the paper](figures/{fig.name})", ""]
        if res.get("sensitivity"):
            P += ["Sensitivity of each item to each unknown (Sobol total index ST, first-order S1 in brackets):",
                  "", sensitivity_table(res)]
        parts.append("\n".join(P))
    if not parts:
        return ""
    return ("## Calibration as inference (issue 17)\n\nThe prototypes' unknowns fitted on the training half of "
            "the paper's evidence, the held-out half predicted (docs/prediction.md).\n\n" + "\n".join(parts))


__all__ = ["prediction_table", "calibration_section", "hypothesis_table", "intervals_table", "loo_table", "sensitivity_table", "calibration_markdown"]
