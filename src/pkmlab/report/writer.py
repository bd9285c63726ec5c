"""One writer for every run folder: signals-<controller>.parquet, figures/, metrics.json, report.md,
report.html (``report/html.py``).

Figures are chosen by the kind of robot, trajectory and controller (never by the scenario's name):
five-bar robots get the joint-space figures (Figs 8-10 style), the estimator study's figures when
the scenario has that step and the adaptive parameters of each Dual Mode controller; Delta-family
robots on a cycle get the Cartesian figures (Figs 12-17 style), the K_ffc sweep when the scenario
has one and the estimates of each adaptive controller; on an oscillation, Figs 18-19.
The folder itself (staging, manifest) is ``rundir``'s business: this module writes into a folder.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..analysis.comparison import paper_entry, ratios
from ..studies.pipeline import Result

UNITS = "SI (rad, rad/s, N.m, m, m/s, m/s^2, J)"


def write_json(obj, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, default=float, allow_nan=True) + "\n")


def write_signals(result: Result, folder: Path) -> list[str]:
    dec = result.scenario.outputs.signals_decimation
    out = []
    for name, r in result.runs.items():
        cols = r.log.columns()
        if dec > 1:
            cols = {k: v[::dec] for k, v in cols.items()}
        meta = {"scenario": result.scenario.name, "controller": name, "kind": r.kind, "estimator": r.estimator,
                "decimation": dec, "units": UNITS, "result": r.log.result}
        if result.resolved.family == "delta":
            meta["x_est"] = "FK of the encoder angles"
        table = pa.table(cols).replace_schema_metadata({"pkmlab": json.dumps(meta)})
        path = folder / f"signals-{name}.parquet"
        pq.write_table(table, path)
        out.append(path.name)
    return out


# -- figures ----------------------------------------------------------------------------------------

def write_figures(result: Result, folder: Path, problems: list[dict] | None = None) -> dict[str, str]:
    """The figures (PNG, plus the scenario's ``outputs.figure_formats``); name -> path of the PNG
    relative to ``folder``. A figure set that fails is left out and recorded in ``problems``
    ({"what", "error"}): a figure never costs the run's results."""
    from .figures.sets import run_figures
    from .figures.style import output_formats

    problems = [] if problems is None else problems
    figs: dict[str, str] = {}
    if not result.scenario.outputs.figures:
        return figs
    with output_formats(tuple(result.scenario.outputs.figure_formats)):
        guarded(problems, "figures", lambda: figs.update(run_figures(result, folder)))
        if result.resolved.faults and any(r.log.n_steps > 1 for r in result.runs.values()):
            from .figures.faults import fault_figure

            def faults():
                fault_figure(result, folder / "figures" / "faults.png")
                figs["faults"] = "figures/faults.png"

            guarded(problems, "fault figure", faults)
    guarded(problems, "animation", lambda: figs.update(write_animation(result, folder)))
    fig_dir = folder / "figures"
    if fig_dir.is_dir() and not any(fig_dir.iterdir()):  # nothing to draw (every run stopped in the hold)
        fig_dir.rmdir()
    return figs


def write_animation(result: Result, folder: Path) -> dict[str, str]:
    """figures/animation.gif (``figures.animation``) as the scenario's ``[outputs]`` asks: {"animation": path
    relative to ``folder``}, or {} when it is off or no run reached the trajectory."""
    from ..analysis.comparison import plottable

    out = result.scenario.outputs
    if not out.animation or not plottable(result):
        return {}
    from .figures.animation import write_animation as draw

    (folder / "figures").mkdir(exist_ok=True)
    draw(result, folder / "figures" / "animation.gif", out.animation_controller, out.animation_frames,
         out.animation_error_scale)
    return {"animation": "figures/animation.gif"}


def guarded(problems: list[dict], what: str, fn):
    """``fn()``, or None with the failure appended to ``problems``. Ctrl-C and SIGTERM pass through."""
    try:
        return fn()
    except Exception as e:  # noqa: BLE001 - a figure or a report section: recorded, never fatal
        if os.environ.get("PKMLAB_DEBUG"):
            raise
        problems.append({"what": what, "error": f"{type(e).__name__}: {e}"})
        return None


# -- metrics.json -------------------------------------------------------------------------------

def metrics_document(result: Result, figures: dict) -> dict:
    sc = result.scenario
    doc = {
        "scenario": sc.name,
        "result": result.code,
        "unfinished": result.unfinished,
        "robot": result.resolved.robot_name,
        "family": result.resolved.family,
        "payload_kg": sc.protocol.payload_kg,
        "peak_acceleration_g": sc.trajectory.peak_acceleration_g,
        "controllers": result.metrics,
        "paper": paper_entry(result),
        "reference": result.reference_info,
        "figures": figures,
    }
    if result.truth is not None:
        doc["truth"] = result.truth
        doc["rmse_definition"] = ("sqrt(mean |x_d - x_meas|^2) over the trajectory (t >= settle time), "
                                  "x_meas = FK(encoders), in mm")
    for name, s in result.steps.items():
        if s["kind"] == "kffc_sweep":
            doc.setdefault("steps", {})[name] = {"kind": s["kind"], "controller": s["controller"],
                                                 "k_ffc_kg": s["value"], "rows": s["rows"],
                                                 **({"failed": s["failed"]} if "failed" in s else {})}
            doc["kffc_sweep"], doc["k_ffc_tuned_kg"] = s["rows"], s["value"]
        else:
            doc.setdefault("steps", {})[name] = {"kind": s["kind"], "controller": s["controller"], "rows": s["rows"]}
            doc["estimator_study"] = s["rows"]
    for other, res in result.related.items():
        doc.setdefault("related", {})[other] = {k: {"rmse_mm": v.get("rmse_mm"), "finished": v["finished"]}
                                                for k, v in res.metrics.items()}
    doc["ratios"] = ratios(result)
    if sc.outputs.signals_decimation > 1:
        doc["signals_decimation"] = sc.outputs.signals_decimation
    return doc


# -- report.md -------------------------------------------------------------------------------------

def report_section(result: Result, figures: dict, prefix: str = "", problems: list[dict] | None = None) -> str:
    """The run's section of report.md: what happened first (stops, faults), then the robot family's
    section. A section that fails is replaced by the generic one (every run's metrics), and the
    failure is recorded in ``problems`` and said under the heading."""
    from . import paper_sections as PS
    from . import status as ST

    problems = [] if problems is None else problems
    build = PS.five_bar_section if result.resolved.family == "five_bar" else PS.delta_family_section
    section = guarded(problems, "report section", lambda: build(result, figures, prefix))
    if section is None:
        section = guarded(problems, "generic report section", lambda: PS.generic_section(result, figures, prefix)) \
            or f"## {result.scenario.name}\n\nSee metrics.json.\n"
    status = guarded(problems, "status lines", lambda: "\n".join(
        x for x in [ST.status_block(result), *ST.fault_lines(result)] if x)) or ""
    status = "\n".join([status, *(problem_lines(problems))]) if problems else status
    unlinked = [(k, v) for k, v in figures.items() if f"({prefix}{v})" not in section]
    if unlinked:  # every figure written is linked from the report, whichever section drew the rest
        section = section.rstrip("\n") + "\n\n" + "\n".join(f"![{_caption(result, k)}]({prefix}{v})\n"
                                                             for k, v in unlinked)
    if not status:
        return section
    head, _, rest = section.partition("\n")  # what happened comes first, under the section's heading
    return f"{head}\n\n{status}\n{rest}"


def _caption(result: Result, key: str) -> str:
    """A figure's caption: the robot's name and what it draws."""
    if key == "animation":
        return f"{result.resolved.robot_name}: animation of the robot following its trajectory"
    return f"{result.resolved.robot_name}: {key.replace('_', ' ')}"


def problem_lines(problems: list[dict]) -> list[str]:
    """What could not be drawn or written, in the report (the results themselves are in metrics.json
    and the signals)."""
    return [f"> **Not written: {p['what']}** ({p['error']}). The results are complete in metrics.json and "
            "the signals files; please report this." for p in problems]


def write_run(result: Result, folder: Path, extra: dict | None = None, html: bool = True, tail: str = "") -> dict:
    """Write ``result`` into ``folder`` (which exists and is empty: a staging folder); ``extra`` keys
    go into metrics.json (e.g. the gains file a run applied); ``tail``: more of report.md after the
    run's section (e.g. the real-time run's). Returns {"metrics", "section", "figures", "problems",
    "plots"} ("plots": the interactive plots of report.html, ``html.run_plots``, for a combined
    report.html; None when they failed).

    The results come first: the signals, scenario.toml and metrics.json are written before any
    figure or report section, and a figure or section that fails is left out, named in report.md and
    in metrics.json's "problems", never fatal. ``html``: also write report.html (``report/html.py``;
    False: a combined report's sub-folder, whose plots go into the combined page)."""
    from . import html as H
    from .paper_sections import HEADER

    folder = Path(folder)
    write_signals(result, folder)
    (folder / "scenario.toml").write_text(result.scenario.to_toml())
    metrics = metrics_document(result, {})
    metrics.update(extra or {})
    write_json(metrics, folder / "metrics.json")
    problems: list[dict] = []
    figs = write_figures(result, folder, problems)
    renderer = guarded(problems, "report.html", H.check_renderer) if html else None
    plots = guarded(problems, "interactive plots", lambda: H.run_plots(result))  # before report.md: a failure is said there
    section = report_section(result, figs, problems=problems)
    if extra and "gains_file" in extra:  # the heading's run used a gains file: say so under it
        g = extra["gains_file"]
        used = ", ".join(f"{k} = {v:.6g}" for k, v in g.get("used", g["file"]).items())
        head, _, rest = section.partition("\n")
        section = f"{head}\n\nGains from `{g['path']}` (tuned on {g.get('tuned_on') or 'an unnamed scenario'}): {used}.\n{rest}"
    text = HEADER + "\n" + section + "\n" + (f"\n{tail}\n" if tail else "")
    (folder / "report.md").write_text(text)
    if renderer:
        guarded(problems, "report.html", lambda: H.write_html(folder, text, [(section, plots or [])],
                                                              f"pkmlab: {result.scenario.name}"))
    metrics["figures"] = figs
    if problems:
        metrics["problems"] = problems
    write_json(metrics, folder / "metrics.json")
    return {"metrics": metrics, "section": section, "figures": figs, "problems": problems, "plots": plots}
