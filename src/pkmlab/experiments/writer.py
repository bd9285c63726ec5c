"""One writer for every run folder: signals-<controller>.parquet, figures/, metrics.json, report.md.

Figures are chosen by the kind of robot, trajectory and controller (never by the scenario's name):
five-bar robots get the joint-space figures (Figs 8-10 style), the estimator study's figures when
the scenario has that step and the adaptive parameters of each Dual Mode controller; Delta-family
robots on a cycle get the Cartesian figures (Figs 12-17 style), the K_ffc sweep when the scenario
has one and the estimates of each adaptive controller; on an oscillation, Figs 18-19.
The folder itself (staging, manifest) is ``rundir``'s business: this module writes into a folder.
"""

from __future__ import annotations

import json
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .comparison import by_role, paper_entry, plottable, ratios
from .pipeline import Result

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

def write_figures(result: Result, folder: Path) -> dict[str, str]:
    """The figures (PNG, plus the scenario's ``outputs.figure_formats``); name -> path of the PNG
    relative to ``folder``."""
    from .figures import output_formats

    with output_formats(tuple(result.scenario.outputs.figure_formats)):
        figs = _write_figures(result, folder)
        if result.resolved.faults and any(r.log.n_steps > 1 for r in result.runs.values()):
            from .fault_figures import fault_figure

            fault_figure(result, folder / "figures" / "faults.png")
            figs["faults"] = "figures/faults.png"
        return figs


def _write_figures(result: Result, folder: Path) -> dict[str, str]:
    fig_dir = folder / "figures"
    fig_dir.mkdir(parents=True, exist_ok=True)
    if result.resolved.family == "five_bar":
        return _five_bar_figures(result, fig_dir)
    from . import delta_figures as DF

    names = plottable(result)
    if not names:
        return {}
    d, exp = by_role(result, names)
    if result.resolved.trajectory.shape == "oscillation" and "dual_space_ff" in d["logs"]:
        return DF.write_r4_100g_figures(d, exp, fig_dir)
    figs = tuple(result.scenario.comparison.figures)
    if figs and "dual_space_ff" in d["logs"] and exp.adaptive is not None:
        return DF.write_r4_figures(d, exp, fig_dir, fig_numbers=figs if len(figs) == 3 else None)
    return DF.write_delta_figures(d, exp, fig_dir)


def _five_bar_figures(result: Result, fig_dir: Path) -> dict[str, str]:
    from . import figures as F

    names = plottable(result)
    if not names:
        return {}
    logs = {k: r.log for k, r in result.runs.items() if k in names}
    cyc = result.cycle
    t_max = getattr(cyc, "cycle_time", None)
    if t_max:
        t_max += result.scenario.protocol.settle_time_s
    lim = result.resolved.actuator.torque_limit
    out = {
        "tracking": F.joint_tracking(logs, fig_dir / "fig08_tracking.png", t_max=t_max),
        "errors": F.joint_errors(logs, fig_dir / "fig09_errors.png", getattr(cyc, "stop_windows", ())),
        "torques": F.joint_torques(logs, fig_dir / "fig10_torques.png", lim, t_max=t_max),
    }
    for s in result.steps.values():
        if s["kind"] == "estimator_study":
            rows = [dict(r, dual_mode_rmse_deg=r["rmse_deg"]) for r in s["rows"]]
            if s["logs"]:
                out["velocity"] = F.velocity_estimates(s["logs"], fig_dir / "velocity_estimates.png", t_max=t_max)
            out["estimators"] = F.estimator_sweep(rows, fig_dir / "estimator_sweep.png")
    for name, r in result.runs.items():
        if name in names and r.kind == "dual_mode" and "a_hat" in r.log.internals:
            rc = next(c for c in result.resolved.controllers if c.name == name)
            key = "adaptation" if "adaptation" not in out else f"adaptation_{name}"
            fname = "adaptive_parameters.png" if key == "adaptation" else f"adaptive_parameters_{name}.png"
            out[key] = F.adaptive_parameters(r.log, rc.model.nominal_parameters(), fig_dir / fname)
    return {k: str(Path(v).relative_to(fig_dir.parent)) for k, v in out.items()}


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
                                                 "k_ffc_kg": s["value"], "rows": s["rows"]}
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

def report_section(result: Result, figures: dict, prefix: str = "") -> str:
    from . import report as REP

    if result.resolved.family == "five_bar":
        section = REP.five_bar_section(result, figures, prefix)
    else:
        section = REP.delta_family_section(result, figures, prefix)
    status = REP.status_block(result)
    faults = REP.fault_lines(result)
    if faults:
        status = "\n".join([status, *faults]) if status else "\n".join(faults)
    if not status:
        return section
    head, _, rest = section.partition("\n")  # what happened comes first, under the section's heading
    return f"{head}\n\n{status}\n{rest}"


def write_run(result: Result, folder: Path, extra: dict | None = None) -> dict:
    """Write ``result`` into ``folder`` (which exists and is empty: a staging folder); ``extra`` keys
    go into metrics.json (e.g. the gains file a run applied). Returns {"metrics", "section", "figures"}."""
    from .report import HEADER

    folder = Path(folder)
    write_signals(result, folder)
    figs = write_figures(result, folder)
    metrics = metrics_document(result, figs)
    metrics.update(extra or {})
    write_json(metrics, folder / "metrics.json")
    (folder / "scenario.toml").write_text(result.scenario.to_toml())
    section = report_section(result, figs)
    if extra and "gains_file" in extra:  # the heading's run used a gains file: say so under it
        g = extra["gains_file"]
        used = ", ".join(f"{k} = {v:.6g}" for k, v in g.get("used", g["file"]).items())
        head, _, rest = section.partition("\n")
        section = f"{head}\n\nGains from `{g['path']}` (tuned on {g.get('tuned_on') or 'an unnamed scenario'}): {used}.\n{rest}"
    (folder / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}
