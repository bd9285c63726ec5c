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


def run_par2_20g(out_dir: Path, progress, **overrides) -> dict:
    from . import par2_20g
    from .report import HEADER, par2_section

    exp = par2_20g.Par2Experiment().replace(**{k: v for k, v in overrides.items() if v is not None})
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
    write_json(metrics, out_dir / "metrics.json")
    section = par2_section(res["metrics"], paper, res["reference_info"], res["estimator_study"],
                           par2_20g.gains_table(exp), figs)
    (out_dir / "report.md").write_text(HEADER + "\n" + section + "\n")
    return {"metrics": metrics, "section": section, "figures": figs}
