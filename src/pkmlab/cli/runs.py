"""Run and inspect: `pkmlab list`, `show`, `run`, `reproduce`, `check` (a run folder against its manifest, --rerun)."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import typer
from rich.markup import escape

from ..errors import ConfigError, PkmlabError
from ..exits import err, fail as _fail, out, run_errors as _run_errors
from .common import _scenario, _summary
from .runner import _run_scenarios

runs_app = typer.Typer()
"""Run and inspect."""


@runs_app.command("list")
def list_scenarios(blocks: bool = typer.Option(False, "--blocks", help="List what a scenario file can name instead: robots, controllers, estimators, trajectories, plant models (plug-ins included)."),
                   gains: bool = typer.Option(False, "--gains", help="With --blocks (or alone): under each controller, its gains: name, unit, default, what it is (as [[controllers]] gains = {...} takes them).")):
    """List the built-in scenarios, one line each, with what they reproduce."""
    from ..scenarios import Scenario, builtin_names

    if blocks or gains:
        from ..scenarios import registry as R

        for section, items in R.describe().items():
            if gains and not blocks and section != "controllers":
                continue
            out.print(f"[bold]{section}[/]", highlight=False)
            for k, v in items.items():
                out.print(f"  {k:<34} {escape(str(v))}", highlight=False)
                if gains and section == "controllers":
                    _print_gains(R.CONTROLLERS[tuple(k.split(":", 1))].gains)
        return
    scs = [Scenario.builtin(name) for name in builtin_names()]
    w_name = max(len(s.name) for s in scs)
    w_rep = max(len(s.reproduces) for s in scs)
    for s in scs:  # columns as wide as their longest entry
        out.print(f"[bold]{escape(s.name):<{w_name}}[/]  {escape(s.reproduces):<{w_rep}}  {escape(s.description)}",
                  highlight=False)


def _print_gains(cls) -> None:
    """The gains of one controller kind, one line each: name, default, [unit], its note (shortened)."""
    from ..gain_docs import format_default, gain_fields

    rows = gain_fields(cls)
    if not rows:
        out.print("      (no gains)", highlight=False)
    for f in rows:
        unit = f"[{f['unit']}]" if f["unit"] else "[-]"
        doc = f["doc"] if len(f["doc"]) <= 90 else f["doc"][:87].rstrip() + "..."
        out.print(f"      {f['name']:<14} = {format_default(f['default']):<24} {unit:<12} {doc}".rstrip(), highlight=False,
                  markup=False)


@runs_app.command()
def show(scenario: str = typer.Argument(..., metavar="SCENARIO|FILE", help="A built-in scenario name or a scenario file."),
         set_: list[str] = typer.Option(None, "--set", metavar="KEY.PATH=VALUE", help="KEY.PATH=VALUE override, repeatable.")):
    """Print a scenario as TOML (the resolved file, with any --set applied): copy it to start your own."""
    from ..scenarios import load

    try:
        sc = load(scenario)
        if set_:
            sc = sc.override(set_)
    except PkmlabError as e:
        _fail(e)
    sys.stdout.write(sc.to_toml())


@runs_app.command()
def run(
    scenario: str = typer.Argument(None, metavar="[SCENARIO|FILE]", help="Built-in scenario name (see `pkmlab list`) or a scenario file (.toml)."),
    out_dir: Path = typer.Option(..., "--out", "-o", metavar="DIR", help="Output folder (must not exist or be empty; --force replaces a pkmlab run folder)."),
    config: Path = typer.Option(None, "--config", "-c", metavar="FILE", help="Scenario file (TOML) to run, instead of a built-in name."),
    set_: list[str] = typer.Option(None, "--set", metavar="KEY.PATH=VALUE", help="Override any field: KEY.PATH=VALUE, repeatable, e.g. --set trajectory.peak_acceleration_g=25 --set controllers.dual_mode.gains.lam=80."),
    force: bool = typer.Option(False, "--force", help="Replace --out if it is a pkmlab run folder (never anything else)."),
    yes: bool = typer.Option(False, "--yes", help="Run even when the estimated memory or time is above the limits."),
    peak_acceleration_g: float = typer.Option(None, "--peak-acceleration-g", metavar="G", help="Shorthand for --set trajectory.peak_acceleration_g=G [G]."),
    payload_kg: float = typer.Option(None, "--payload-kg", metavar="KG", help="Shorthand for --set protocol.payload_kg=KG (the controllers are not told)."),
    cycles: int = typer.Option(None, "--cycles", metavar="N", help="Shorthand for --set trajectory.cycles=N."),
    gains_file: Path = typer.Option(None, "--gains", metavar="FILE", help="Apply the gains in FILE (a `pkmlab tune` result) to the scenario's controllers."),
    variant: str = typer.Option(None, "--variant", metavar="NAME", help="Run on a named robot variant instead of the default robot: r4-rigid, r4-soft-30.8hz (the elastic R4 before issue 17's calibration), par2-rigid, par2-zeta-0.033 (analysis/inference.py's BASELINES); --set applies after it."),
    formats: str = typer.Option(None, "--format", metavar="pdf,svg", help="Also write every figure in these formats (shorthand for --set outputs.figure_formats=[...]); PNG is always written."),
):
    """Run one scenario in simulation and write DIR: metrics.json, signals-*.parquet, figures/, report.md, report.html, manifest.json.

    Exit codes: 0 every controller's run finished; 3 one did not (see report.md); 2 bad input."""
    legacy = {"trajectory.peak_acceleration_g": peak_acceleration_g, "protocol.payload_kg": payload_kg,
              "trajectory.cycles": cycles}
    if formats is not None:
        fmts = ["png"] + [f.strip().lower() for f in formats.split(",") if f.strip() and f.strip().lower() != "png"]
        set_ = list(set_ or ()) + ["outputs.figure_formats=[" + ", ".join(f'"{f}"' for f in fmts) + "]"]
    with _run_errors():
        sc, extra = _scenario(scenario, config, set_, legacy, gains_file, variant)
        res = _run_scenarios([sc], out_dir, force, combined=False, yes=yes, extra=extra)
    r = res[0]
    html = ", report.html" if (out_dir / "report.html").exists() else ""  # not written without plotly: report.md says so
    out.print(f"wrote {out_dir} ({r['seconds']:.1f} s): metrics.json, report.md{html}, figures/, manifest.json")
    _summary(r)
    if r["code"] != "ok":
        err.print("[bold red]not finished:[/] " + "; ".join(f"{k}: {v}" for k, v in r["unfinished"].items()), highlight=False)
        raise typer.Exit(3)


@runs_app.command()
def reproduce(
    out_dir: Path = typer.Option(Path("pkmlab-results"), "--out", "-o", help="Output folder."),
    force: bool = typer.Option(False, "--force", help="Replace --out if it is a pkmlab run folder (never anything else)."),
    workers: int = typer.Option(None, "--workers", help="Processes to share the scenarios among (default: all cores)."),
):
    """Run every built-in scenario and write DIR/report.md: our results beside the paper's, with figures."""
    if workers is not None and workers < 1:
        _fail(ValueError(f"--workers must be >= 1, got {workers}"))
    from ..studies.pipeline import rigid_twin
    from ..scenarios import Scenario, builtin_names

    from .._kernel_cache import kernels_cached

    cached = kernels_cached()  # before loading the scenarios (their robots' checks compile a kernel of their own)
    with _run_errors():
        t0 = time.perf_counter()
        scs = [Scenario.builtin(n) for n in builtin_names()]
        # the rigid twins feed the prediction table: their figures (a quarter of reproduce's time) are left to
        # `pkmlab run NAME --set 'plant.model="rigid"' --set 'plant.params={}'` (RIGID_HEADING says so)
        scs += [rigid_twin(s).override(["outputs.figures=false"]) for s in scs
                if s.comparison.paper and s.plant.model != "rigid"]
        res = _run_scenarios(scs, out_dir, force, combined=True, workers=workers or os.cpu_count() or 1, cached=cached)
    busy = sum(r.get("seconds", 0.0) for r in res)
    writing = sum(r.get("write_seconds", 0.0) for r in res)
    out.print(f"wrote {out_dir / 'report.md'} ({time.perf_counter() - t0:.1f} s; the workers' time {busy:.1f} s, of "
              f"which writing figures and files {writing:.1f} s, {100 * writing / max(busy, 1e-9):.0f} %)",
              highlight=False)
    for r in res:
        _summary(r)
    failed = [r for r in res if r["code"] == "failed"]
    for r in failed:
        err.print(f"error: {r['name']}: {escape(r['unfinished'][r['name']])} (the other scenarios are written; "
                  "set PKMLAB_DEBUG=1 to see the traceback, and please report it)", highlight=False)
    if failed:
        raise typer.Exit(1)
    if any(r["code"] != "ok" for r in res):
        raise typer.Exit(3)


@runs_app.command()
def check(
    run_dir: Path = typer.Argument(..., metavar="DIR", help="A run folder written by pkmlab, or a scenario's sub-folder of a `pkmlab reproduce` folder."),
    rerun: bool = typer.Option(False, "--rerun", help="Also rerun its scenario and check the signals are bit-identical (the user modules it imported must be unchanged)."),
):
    """Verify a run folder against its manifest (every file's SHA-256); with --rerun, reproduce it.

    Exit codes: 0 intact (and bit-identical); 1 a file (or an imported module) missing, changed or
    added, or a signal that differs; 2 bad input (not a run folder)."""
    from ..report import rundir

    try:
        root, under = rundir.find_run(run_dir)
        problems = rundir.verify_run_dir(root, under)
        man = rundir.read_manifest(root)
    except PkmlabError as e:
        _fail(e)
    _exit_on(problems)
    n = sum(1 for f in man["files"] if not under or f.startswith(under + "/"))
    of = f" of {root}" if under else ""
    out.print(f"{run_dir}: {n} files match the manifest{of} (pkmlab {man['pkmlab']['version']})", highlight=False)
    if rerun:
        _exit_on(rundir.verify_imports(man, under))
        try:
            _exit_on(_rerun(root, man, under))
        except PkmlabError as e:
            _fail(e)
        out.print("rerun: every signal is bit-identical")


def _exit_on(problems: list[str]) -> None:
    """Print each problem (one line each) and exit 1, if there is any."""
    for p in problems:
        err.print(f"[bold red]{escape(p)}[/]", highlight=False)
    if problems:
        raise typer.Exit(1)


def _rerun(run_dir: Path, man: dict, under: str = "") -> list[str]:
    """Rerun the scenario(s) of a run folder's manifest (``under``: only that sub-folder's scenario of a
    combined folder); the signal columns that are not bit-identical. A scenario's ``imports`` are
    imported from the files the manifest recorded (checked unchanged before, by the caller)."""
    import re

    from ..report import rundir

    text = man["scenario_toml"]
    if not text.strip():
        raise ConfigError(f"{run_dir}: its manifest holds no scenario (a sweep folder?): nothing to rerun")
    parts = re.split(r"^# ---- (\S+) ----$", text, flags=re.M)
    if len(parts) > 1:  # a combined reproduce folder: each scenario in its own sub-folder
        named = list(zip(parts[1::2], parts[2::2]))
        if under:
            named = [(n, t) for n, t in named if n == under]
            if not named:
                raise ConfigError(f"{run_dir}: its manifest holds no scenario named {under!r}: nothing to rerun")
        bad = []
        for name, toml in named:
            sc = _rerun_scenario(toml, f"{run_dir}/manifest.json ({name})", man, run_dir)
            bad += rundir.check_imported(man, sc.imports) or _rerun_one(Path(run_dir) / name, sc)
        return bad
    sc = _rerun_scenario(text, f"{run_dir}/manifest.json", man, run_dir)
    return rundir.check_imported(man, sc.imports) or _rerun_one(Path(run_dir), sc)


def _rerun_scenario(toml: str, where: str, man: dict, run_dir: Path):
    """The scenario of a manifest, its ``imports`` searched first in the folders the run loaded them from."""
    import tomllib

    from ..scenarios import Scenario

    try:
        names = tomllib.loads(toml).get("imports") or []
    except tomllib.TOMLDecodeError:
        names = []
    recs = {r.get("module"): r for r in man.get("imports") or ()}
    missing = [n for n in names if not (recs.get(n) or {}).get("root")]
    if missing:
        raise ConfigError(f"{run_dir}: the run imports {', '.join(missing)}, but its manifest does not record "
                          f"{'its file' if len(missing) == 1 else 'their files'} (written by an older pkmlab?): "
                          f"cannot rerun it")
    roots = list(dict.fromkeys(recs[n]["root"] for n in names))
    if len(roots) > 1:  # modules from several folders: the others on the path while importing
        sys.path[:0] = roots[1:]
    try:
        return Scenario.from_text(toml, where, Path(roots[0]) if roots else None)
    finally:
        for r in roots[1:]:
            sys.path.remove(r)


def _rerun_one(folder: Path, sc) -> list[str]:
    import pyarrow.parquet as pq

    from ..studies import pipeline as P

    result = P.run(sc, yes=True)
    dec = sc.outputs.signals_decimation
    bad = []
    for name, r in result.runs.items():
        path = folder / f"signals-{name}.parquet"
        stored = pq.read_table(path)
        cols = r.log.columns()
        for k in stored.column_names:
            a = stored.column(k).to_numpy()
            b = cols[k][::dec] if k in cols else None
            if b is None or a.shape != b.shape or not (a.view("u8") == b.astype(float).view("u8")).all():
                bad.append(f"{path.relative_to(folder.parent)}: column {k} differs")
                break
    return bad
