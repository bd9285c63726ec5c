"""Writing a run directory: metrics.json, signals-<controller>.parquet, figures/, report.md.

Everything is written into a hidden staging directory beside the target and moved into place
only when complete, so a failed or interrupted run leaves nothing half-written.
"""

from __future__ import annotations

import json
import shutil
import tempfile
from contextlib import contextmanager
from importlib import resources
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from ..errors import ConfigError


def paper_results() -> dict:
    return json.loads(resources.files("pkmlab").joinpath("data/paper_results.json").read_text())


def check_out_dir(out: Path, force: bool) -> None:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise ConfigError(f"--out {out} exists and is not a directory")
    if out.exists() and any(out.iterdir()) and not force:
        raise ConfigError(f"--out {out} exists and is not empty; choose another directory or pass --force to replace it")


@contextmanager
def staged_dir(out: Path, force: bool):
    """Yield a staging directory; on success it replaces ``out``, on failure it is removed."""
    out = Path(out)
    check_out_dir(out, force)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.partial-", dir=out.parent))
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        shutil.rmtree(out)
    tmp.rename(out)


def write_signals(log, path: Path, meta: dict) -> None:
    table = pa.table(log.columns())
    table = table.replace_schema_metadata({"pkmlab": json.dumps(meta)})
    pq.write_table(table, path)


def write_json(obj, path: Path) -> None:
    path.write_text(json.dumps(obj, indent=2, default=float) + "\n")


def _gains_file(scenario: str, exp, gains: dict | None):
    """``exp`` with the gains of a `pkmlab run --gains` file applied (None: unchanged)."""
    from .tune import apply_gains_file

    return apply_gains_file(scenario, exp, gains)


def _record_gains(metrics: dict, scenario: str, exp, gains: dict | None) -> None:
    if gains:
        from .tune import gains_record

        metrics["gains_file"] = gains_record(scenario, exp, gains)


def _ff_as_given(gains: dict | None) -> bool:
    """A gains file sets the feedforward's K_ffc: run it as given beside the K_ffc-swept one."""
    return bool(gains) and "dual_space_ff.k_ffc" in gains["gains"]


def run_par2_20g(out_dir: Path, progress, gains=None, **overrides) -> dict:
    from . import par2_20g
    from .report import HEADER, par2_section

    exp = par2_20g.Par2Experiment().replace(**{k: v for k, v in overrides.items() if v is not None})
    exp = _gains_file("par2-20g", exp, gains)
    res = par2_20g.run(exp, progress)
    paper = paper_results()["par2-20g"]
    for name, log in res["logs"].items():
        write_signals(log, out_dir / f"signals-{name}.parquet",
                      {"scenario": "par2-20g", "controller": name, "estimator": "hgo", "units": "SI (rad, rad/s, N.m, m, m/s^2, J)"})
    figs = par2_20g.write_figures(res, exp, out_dir / "figures")
    metrics = {
        "scenario": "par2-20g",
        "robot": "par2",
        "payload_kg": exp.payload_kg,
        "peak_acceleration_g": exp.peak_acceleration_g,
        "controllers": res["metrics"],
        "paper": paper,
        "reference": res["reference_info"],
        "estimator_study": res["estimator_study"],
        "gains": {row[0]: {"paper": row[1], "pkmlab": row[2]} for row in par2_20g.gains_table(exp)},
    }
    _record_gains(metrics, "par2-20g", exp, gains)
    write_json(metrics, out_dir / "metrics.json")
    section = par2_section(res["metrics"], paper, res["reference_info"], res["estimator_study"],
                           par2_20g.gains_table(exp), figs)
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}


# -- Delta family (R4, Delta) ------------------------------------------------

_MEMO: dict[str, dict] = {}


def _memo_run(key: str, fn):
    """Results of identical runs within one process (reproduce runs r4-20g-payload once and reuses it
    in r4-30g, which needs the feedforward tuned for the payload)."""
    if key not in _MEMO:
        _MEMO.clear()  # keep at most one result (its logs are large)
        _MEMO[key] = fn()
    return _MEMO[key]


def _overrides(overrides: dict) -> dict:
    return {k: v for k, v in overrides.items() if v is not None}


def _delta_metrics(scenario: str, exp, res: dict, paper: dict | None) -> dict:
    from . import delta_family as D

    out = {
        "scenario": scenario,
        "robot": exp.robot_name,
        "payload_kg": exp.payload_kg,
        "peak_acceleration_g": exp.peak_acceleration_g,
        "controllers": res["metrics"],
        "paper": paper,
        "reference": res["reference_info"],
        "truth": res["truth"],
        "rmse_definition": "sqrt(mean |x_d - x_meas|^2) over the trajectory (t >= settle_time), x_meas = FK(encoders), in mm",
        "config": D.config_dict(exp),
    }
    if "kffc_sweep" in res:
        out["kffc_sweep"] = res["kffc_sweep"]
        out["k_ffc_tuned_kg"] = res["k_ffc_tuned"]
    return out


def _write_delta_signals(res: dict, out_dir: Path, scenario: str, decimate: int = 1) -> None:
    for name, log in res["logs"].items():
        if decimate > 1:
            cols = {k: v[::decimate] for k, v in log.columns().items()}
            table = pa.table(cols)
        else:
            table = pa.table(log.columns())
        meta = {"scenario": scenario, "controller": name, "decimation": decimate,
                "units": "SI (rad, rad/s, N.m, m, m/s, m/s^2, J)", "x_est": "FK of the encoder angles"}
        pq.write_table(table.replace_schema_metadata({"pkmlab": json.dumps(meta)}), out_dir / f"signals-{name}.parquet")


def _r4_payload_result(progress, gains=None, ff_as_given=False, **overrides):
    from . import delta_family as D

    exp = _gains_file("r4-20g-payload", D.r4_20g_payload(**_overrides(overrides)), gains)
    return exp, _memo_run(repr((exp, ff_as_given)), lambda: D.run_pick_and_place(exp, progress, ff_as_given=ff_as_given))


def run_r4_20g_payload(out_dir: Path, progress, gains=None, **overrides) -> dict:
    from . import delta_figures, delta_report
    from .report import HEADER

    exp, res = _r4_payload_result(progress, gains, _ff_as_given(gains), **overrides)
    paper = paper_results()["r4-20g-payload"]
    _write_delta_signals(res, out_dir, "r4-20g-payload")
    figs = delta_figures.write_r4_figures(res, exp, out_dir / "figures", "")
    metrics = _delta_metrics("r4-20g-payload", exp, res, paper)
    _record_gains(metrics, "r4-20g-payload", exp, gains)
    write_json(metrics, out_dir / "metrics.json")
    section = delta_report.r4_table_section("r4-20g-payload", res, paper, figs, exp)
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}


def run_r4_30g(out_dir: Path, progress, gains=None, **overrides) -> dict:
    """r4-30g; the not-retuned feedforward takes the K_ffc tuned in r4-20g-payload (the paper's
    scenario A, whatever the overrides given here; a gains file applies to both)."""
    from . import delta_family as D
    from . import delta_figures, delta_report
    from .report import HEADER

    exp_a, res_a = _r4_payload_result(progress, gains)
    exp = _gains_file("r4-30g", D.r4_30g(**_overrides(overrides)), gains)
    res = D.run_pick_and_place(exp, progress, k_ffc_not_retuned=res_a["k_ffc_tuned"], ff_as_given=_ff_as_given(gains))
    paper = paper_results()["r4-30g"]
    _write_delta_signals(res, out_dir, "r4-30g")
    figs = delta_figures.write_r4_figures(res, exp, out_dir / "figures", "")
    metrics = _delta_metrics("r4-30g", exp, res, paper)
    metrics["k_ffc_not_retuned_kg"] = res_a["k_ffc_tuned"]
    metrics["r4_20g_payload_rmse_mm"] = {k: v["rmse_mm"] for k, v in res_a["metrics"].items()}
    _record_gains(metrics, "r4-30g", exp, gains)
    write_json(metrics, out_dir / "metrics.json")
    section = (delta_report.r4_table_section("r4-30g", res, paper, figs, exp) + "\n\n"
               + delta_report.r4_change_section(res_a, res))
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}


def run_r4_100g(out_dir: Path, progress, gains=None, **overrides) -> dict:
    from . import delta_family as D
    from . import delta_figures, delta_report
    from .report import HEADER

    ov = _overrides(overrides)
    ov.pop("n_cycles", None)  # the 100 G profile has no cycles
    exp = _gains_file("r4-100g", D.r4_100g(**ov), gains)
    res = D.run_single(exp, ("dual_space_ff",), progress)
    paper = paper_results()["r4-100g"]
    _write_delta_signals(res, out_dir, "r4-100g", decimate=10)
    figs = delta_figures.write_r4_100g_figures(res, exp, out_dir / "figures", "")
    metrics = _delta_metrics("r4-100g", exp, res, paper)
    metrics["signals_decimation"] = 10
    _record_gains(metrics, "r4-100g", exp, gains)
    write_json(metrics, out_dir / "metrics.json")
    section = delta_report.r4_100g_section(res, paper, figs)
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}


def run_delta_adept(out_dir: Path, progress, gains=None, **overrides) -> dict:
    from . import delta_family as D
    from . import delta_figures, delta_report
    from .report import HEADER

    exp = _gains_file("delta-adept", D.delta_adept(**_overrides(overrides)), gains)
    res = D.run_single(exp, ("dual_space_ff", "dual_space_adaptive", "pd"), progress)
    _write_delta_signals(res, out_dir, "delta-adept")
    figs = delta_figures.write_delta_figures(res, exp, out_dir / "figures", "")
    metrics = _delta_metrics("delta-adept", exp, res, None)
    _record_gains(metrics, "delta-adept", exp, gains)
    write_json(metrics, out_dir / "metrics.json")
    section = delta_report.delta_section(res, figs, exp)
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}
