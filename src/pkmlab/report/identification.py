"""The folder `pkmlab identify dynamics` writes: estimate.json, report.md, figures/, robot.toml.

``doc`` is estimate.json's content (built by the command: the parameters with sigma and sigma %,
the condition number, the residual, the filter, the validation, the truth and bias when known, the
identified robot's fields); ``fits`` holds the arrays the figures draw: {"fit": (t, y, y_hat),
"validation": (t, y, y_hat) or None}, y (M, n) [N m]. The folder itself (staging, manifest) is
``rundir``'s business, as for a run."""

from __future__ import annotations

import json
import math
from pathlib import Path


def _g(v, fmt: str = ".4g") -> str:
    return "-" if v is None or (isinstance(v, float) and not math.isfinite(v)) else format(v, fmt)


def parameter_table(doc: dict) -> list[str]:
    """The base parameters as a Markdown table (with the truth and the bias when known)."""
    truth = any("truth" in p for p in doc["parameters"])
    head = "| base parameter | what it is | estimate | sigma | sigma % |" + (" truth | bias % |" if truth else "")
    rows = [head, "|" + "---|" * (5 + 2 * truth)]
    for p in doc["parameters"]:
        r = (f"| `{p['name']}` | {p['words']} | {_g(p['value'])} | {_g(p['sigma'], '.2g')} | "
             f"{_g(p['sigma_pct'], '.2g')} |")
        if truth:
            r += f" {_g(p.get('truth'))} | {_g(p.get('bias_pct'), '+.2f')} |"
        rows.append(r)
    return rows


def report_text(doc: dict, figures: dict) -> str:
    f = doc["filter"]
    src = doc["source"]
    ctrl = f", controller {src['controller']}" if src.get("controller") else ""
    lines = [f"# Dynamic identification: {doc['robot']} ({doc['method']}, model \"{doc['model']}\")", "",
             f"Data: `{src['path']}` ({src['kind']}{ctrl}): "
             f"{src['samples']} samples at {src['rate_hz']:.6g} Hz ({src['duration_s']:.4g} s), "
             f"{doc['rows']} rows of the data equation after filtering.", "",
             "Filter (Gautier's parallel filtering, docs/identification.md): q low-passed at "
             f"{f['diff_cutoff_hz']:g} Hz "
             f"and differentiated; every column of the regressor and the torques low-passed at {f['cutoff_hz']:g} Hz "
             f"(zero-phase Butterworth of order {f['order']}), decimated by {f['decimation']}, {f['edge_s']:g} s edges "
             f"trimmed, samples with a joint slower than {f['min_speed']:g} rad/s dropped; drives' time constant "
             f"{_g(f['drive_time_constant'])} s; torque limit {_g(f['torque_limit'])} N.m.", "",
             f"Excitation: cond(W) = {doc['cond']:.3g} on unit-norm columns (limit {doc['cond_limit']:g}). Torque "
             f"residual RMS {doc['residual_rms_nm']:.4g} N.m (per joint: "
             f"{', '.join(_g(v) for v in doc['joint_rms_nm'])} N.m).", ""]
    if doc.get("model_warning"):
        lines += [f"**Warning:** {doc['model_warning']}.", ""]
    v = doc.get("validation")
    if v:
        lines += [f"Validation on the held-out log `{v['path']}`: torque error RMS {v['rms_nm']:.4g} N.m, "
                  f"{v['relative_pct']:.3g} % of its torques' RMS (per joint: "
                  f"{', '.join(_g(x) for x in v['joint_rms_nm'])} N.m).", ""]
    lines += ["## Base parameters", ""] + parameter_table(doc) + [""]
    if any("truth" in p for p in doc["parameters"]):
        lines += [f"Truth: {doc['truth_source']}. Bias = (estimate - truth) / truth.", ""]
    if doc.get("iv"):
        lines += [f"IDIM-IV: {doc['iv']['iterations']} iterations from the IDIM-WLS estimate, the instrument "
                  f"simulated with {doc['iv']['simulation']}; last step's largest relative change "
                  f"{doc['iv']['last_change']:.2g}.", ""]
    lines += ["## The identified robot (robot.toml)", "", "| field | value | how |", "|---|---|---|"]
    for k, val in doc["robot_fields"].items():
        lines.append(f"| `{k}` | {_g(val)} | {doc['robot_notes'].get(k, '')} |")
    lines += ["", doc["robot_toml_use"], ""]
    if figures:
        lines += ["## Figures", ""]
        for name, rel in figures.items():
            lines += [f"![{name}]({rel})", ""]
    return "\n".join(lines)


def write_identification(folder: Path, doc: dict, fits: dict, robot_toml: str) -> None:
    """estimate.json, figures/, report.md and robot.toml into ``folder`` (a staging folder)."""
    import numpy as np

    from .figures.identification import torque_figure

    folder = Path(folder)
    (folder / "figures").mkdir()
    figures = {}
    t, y, yh = fits["fit"]
    what = "torques projected on the range of J_m" if doc.get("projected") else "torques"
    torque_figure(t, y, yh, folder / "figures" / "torques.png",
                  f"{doc['robot']}: measured vs identified {what} (left), residuals (right)")
    figures["measured vs predicted torques, residuals"] = "figures/torques.png"
    if fits.get("validation") is not None:
        tv, yv, yvh = fits["validation"]
        torque_figure(tv, yv, yvh, folder / "figures" / "validation.png",
                      f"{doc['robot']}: held-out log, measured vs predicted {what} (left), errors (right)")
        figures["validation (held-out log)"] = "figures/validation.png"
    doc = {**doc, "figures": figures}
    (folder / "estimate.json").write_text(json.dumps(doc, indent=2, default=lambda o: np.asarray(o).tolist()) + "\n")
    (folder / "report.md").write_text(report_text(doc, figures) + "\n")
    (folder / "robot.toml").write_text(robot_toml)


__all__ = ["parameter_table", "report_text", "write_identification"]
