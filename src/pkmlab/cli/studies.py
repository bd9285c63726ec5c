"""Studies over parameters and gains: `pkmlab sweep`, `tune`, `gains` (the margins design), `calibrate`."""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import typer
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from ..errors import ConfigError, PkmlabError
from ..exits import err, fail as _fail, out, run_errors as _run_errors
from .common import _check_out_file, _floats, _plural, _progress, _scenario, _write_json_file

studies_app = typer.Typer()
"""Studies over parameters and gains."""


@studies_app.command()
def sweep(
    scenario: str = typer.Argument(None, metavar="[SCENARIO|FILE]", help="Built-in scenario name (see `pkmlab list`) or a scenario file."),
    config: Path = typer.Option(None, "--config", "-c", metavar="FILE", help="Scenario file (TOML) to sweep, instead of a built-in name (as `pkmlab run --config`)."),
    param: list[str] = typer.Option(None, "--param", "-p", metavar="NAME=VALUES", help="An axis, repeatable: NAME=START:STOP:COUNT (linspace), NAME=V1,V2,... or 'NAME=~LOW:HIGH' (uniform random, quoted: bash expands an unquoted ~0) or NAME=uniform:LOW:HIGH, --samples draws, each combined with every grid point. NAME: any dotted scenario path, as --set takes (e.g. protocol.payload_kg, controllers.dual_mode.gains.lam), or a short name: payload_kg, peak_acceleration_g, n_cycles, mass_error, inertia_error, encoder_bits, encoder_noise_counts, <controller>.<gain>[i]."),
    yes: bool = typer.Option(False, "--yes", help="Run even when the sweep is above the size or time limits."),
    set_: list[str] = typer.Option(None, "--set", metavar="KEY.PATH=VALUE", help="Change the scenario first (as `pkmlab run --set`), repeatable."),
    samples: int = typer.Option(0, "--samples", "-n", help="Number of random draws of the ~LOW:HIGH ranges."),
    seed: int = typer.Option(0, "--seed", help="Seed of the random draws and of each point's seed."),
    out_dir: Path = typer.Option(..., "--out", "-o", help="Output directory: sweep.parquet, sweep.json, figures/."),
    backend: str = typer.Option("local", "--backend", help="local (all cores, process pool) or dask (dask.distributed)."),
    scheduler: str = typer.Option(None, "--scheduler", help="Dask scheduler address, e.g. tcp://host:8786 (default: a LocalCluster)."),
    workers: int = typer.Option(None, "--workers", help="Worker processes (local: all cores; dask LocalCluster: 2)."),
    resume: bool = typer.Option(False, "--resume", help="Continue an interrupted sweep in --out (same arguments): run only the missing points."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out directory."),
):
    """Run a scenario over a grid or random sample of parameters; write DIR/sweep.parquet, sweep.json, figures/."""
    from rich.progress import TimeRemainingColumn

    from ..studies import sweep as sw
    from ..studies.runs import controllers_of

    try:
        if (scenario is None) == (config is None):
            raise ConfigError("give a scenario name (see `pkmlab list`) or --config FILE, not both" if scenario else
                              "give a scenario name (see `pkmlab list`) or --config FILE")
        source = scenario if config is None else str(config)
        if config is not None and not config.is_file():
            from ..scenarios import Scenario

            Scenario.from_toml(config)  # its one-line error: no such file, a folder, ...
        spec = sw.make_spec(source, list(param or ()), samples=samples, seed=seed, yes=yes, workers=workers,
                            overrides=tuple(set_ or ()))
    except PkmlabError as e:
        _fail(e)
    scenario = spec.scenario.name
    n_ctrl = len(controllers_of(spec.scenario))
    bar = Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                   TextColumn("runs"), TextColumn("{task.fields[rate]}"), TimeElapsedColumn(), TextColumn("left"),
                   TimeRemainingColumn(), console=err)
    state = {}

    def progress(done: int, total: int) -> None:
        now = time.perf_counter()
        if "task" not in state:
            state.update(task=bar.add_task(f"{scenario}: starting workers", total=total * n_ctrl, completed=done * n_ctrl,
                                           rate="-- runs/s"), t0=now, done0=done)
            return
        dt = now - state["t0"]
        rate = (done - state["done0"]) * n_ctrl / dt if dt > 0 else 0.0
        bar.update(state["task"], completed=done * n_ctrl, rate=f"{rate:.1f} runs/s",
                   description=f"{scenario}: {done}/{total} points")

    from .._process import terminate_on_sigterm

    t0 = time.perf_counter()
    try:
        with terminate_on_sigterm(), bar:
            table = sw.run_sweep(spec, out_dir, backend=backend, scheduler=scheduler, workers=workers,
                                 resume=resume, force=force, progress=progress)
    except PkmlabError as e:
        _fail(e)
    except (KeyboardInterrupt, SystemExit) as e:
        kept = len(list((out_dir / sw.PARTIAL).glob("point-*.jsonl")))
        err.print(f"interrupted: {_plural(kept, 'finished point')} kept in {out_dir / sw.PARTIAL}; "
                  f"rerun the same command with --resume to finish", highlight=False)
        raise typer.Exit(130 if isinstance(e, KeyboardInterrupt) else (e.code if isinstance(e.code, int) else 143))
    import json as _json

    info = _json.loads((out_dir / "sweep.json").read_text())
    rate = info["throughput"]["runs_per_s"]
    out.print(f"wrote {out_dir} ({time.perf_counter() - t0:.1f} s, {_plural(info['n_points'], 'point')}, {_plural(table.num_rows, 'row')}"
              + (f", {info['n_points_run']} run now at {rate:.1f} runs/s on {_plural(info['workers'], 'worker')}" if rate else "")
              + (f", {info['n_points_resumed']} resumed" if info["n_points_resumed"] else "")
              + (f", {info['n_points_failed']} failed (see the error column)" if info["n_points_failed"] else "")
              + f"): sweep.parquet, sweep.json, figures/ ({len(info.get('figures', []))} PNG)", highlight=False)
    try:
        ycol = sw.rmse_column(table)
    except PkmlabError:
        return
    ctrl, y = table.column("controller").to_pylist(), table.column(ycol).to_pylist()
    res = table.column("result").to_pylist() if "result" in table.column_names else ["ok"] * len(ctrl)
    sat = table.column("saturated").to_pylist() if "saturated" in table.column_names else [False] * len(ctrl)
    for name in dict.fromkeys(ctrl):
        rows = [(b, r, s) for a, b, r, s in zip(ctrl, y, res, sat) if a == name]
        v = [b for b, r, s in rows if r == "ok" and b is not None and b == b]
        bad = sum(1 for _, r, _ in rows if r != "ok")
        ns = sum(1 for _, r, s in rows if r == "ok" and s)
        note = (f"  ({bad} not finished, left out)" if bad else "") + (f"  ({ns} saturated)" if ns else "")
        if v:
            out.print(f"  {name:<30} {ycol} min {min(v):.3f}  mean {sum(v) / len(v):.3f}  max {max(v):.3f}  "
                      f"over {_plural(len(v), 'finished run')}{note}", highlight=False)
        else:
            out.print(f"  {name:<30} no run finished{note}", highlight=False)


@studies_app.command()
def tune(
    scenario: str = typer.Argument(None, metavar="[SCENARIO|FILE]", help="Scenario name (see `pkmlab list`) or a scenario file."),
    controller: str = typer.Option(..., "--controller", "-c", metavar="NAME", help="The scenario's controller whose gains are tuned (its name in the scenario, see `pkmlab show`), e.g. dual_mode, dual_space_adaptive, dual_space_ff_retuned, pd."),
    budget: int = typer.Option(..., "--budget", "-b", help="Closed-loop runs to spend; each candidate costs one run per task point."),
    out_file: Path = typer.Option(..., "--out", "-o", help="Result JSON file: the tuned gains, objective and metrics before/after."),
    config: Path = typer.Option(None, "--config", metavar="FILE", help="Scenario file (TOML) to tune, instead of a built-in name (as `pkmlab run --config`)."),
    params: str = typer.Option(None, "--params", help="Comma-separated gains to search, e.g. dual_space_adaptive.kp,dual_space_adaptive.gamma[0] (default: the controller's main gains)."),
    payloads: str = typer.Option(None, "--payloads", help="Task payloads [kg], comma-separated (default 0,0.2,0.4)."),
    accelerations: str = typer.Option(None, "--accelerations", help="Task peak accelerations [G], comma-separated (default: the scenario's)."),
    cycles: int = typer.Option(None, "--cycles", help="Pick-and-place cycles per run (default: the scenario's)."),
    seed: int = typer.Option(0, "--seed", help="Seed of CMA-ES and of the runs; the result depends on it only."),
    workers: int = typer.Option(None, "--workers", help="Worker processes (default: all cores)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing --out file (never a folder)."),
    yes: bool = typer.Option(False, "--yes", help="Run even when the tune is estimated above the limits (as `pkmlab sweep`: 1,000,000 runs, 24 h)."),
    set_: list[str] = typer.Option(None, "--set", metavar="KEY.PATH=VALUE", help="Change the scenario first (as `pkmlab run --set`), repeatable."),
):
    """Tune one controller's gains by CMA-ES (log space) for the mean tracking RMSE over task points;
    saturating or failed runs are infeasible. Apply the result with `pkmlab run SCENARIO --gains FILE`.
    Before starting it prints its estimated time (refused above the limits unless --yes)."""
    from ..studies import tune as T

    pay, acc = _floats("--payloads", payloads), _floats("--accelerations", accelerations)
    bar = _progress()
    state = {}

    def progress(done: int, total: int, best: float) -> None:
        if "task" not in state:
            bar.start()
            state["task"] = bar.add_task(f"{name} {controller}: evaluating the start gains", total=total)
        desc = f"{name} {controller}: best {best:.4g}" if best < T.PENALTY else None
        bar.update(state["task"], completed=done, **({"description": desc} if desc else {}))

    from .._process import terminate_on_sigterm

    t0 = time.perf_counter()
    name = scenario or str(config)
    try:
        _check_out_file(out_file, force)
        sc, _ = _scenario(scenario, config, set_, {}, None)
        name = sc.name
        points = T.task_points(sc, pay, acc, cycles)
        with terminate_on_sigterm():  # SIGTERM stops the workers and writes nothing; Ctrl-C keeps the best so far
            doc = T.tune(sc, controller, budget, params=params.split(",") if params else None, points=points,
                         seed=seed, workers=workers, progress=progress, yes=yes, on_estimate=_tune_estimate_line)
        T.write_result(doc, out_file, force=force)
    except PkmlabError as e:
        if "task" in state:  # a Progress never started prints a blank line when stopped
            bar.stop()
        _fail(e)
    except KeyboardInterrupt:  # before the search started (while timing the first run): nothing to keep
        if "task" in state:
            bar.stop()
        err.print("interrupted: nothing was written", highlight=False)
        raise typer.Exit(130)
    if "task" in state:
        bar.stop()
    o = doc["objective"]
    if doc["interrupted"]:
        err.print(f"interrupted after {doc['evaluations']} runs: the best gains found so far are in {out_file}", highlight=False)
    out.print(f"wrote {out_file} ({time.perf_counter() - t0:.1f} s): {doc['candidates']} candidates x "
              f"{_plural(doc['runs_per_candidate'], 'task point')} = {doc['evaluations']} runs on {_plural(doc['workers'], 'worker')}; "
              f"mean {o['metric']} {o['before']:.4g} -> {o['after']:.4g}"
              + ("" if o["feasible_after"] else " (no feasible candidate: every one saturated or failed)"),
              highlight=False)
    for k, v in doc["gains"].items():
        out.print(f"  {k:<36} {doc['gains_before'][k]:<12.5g} -> {v:.5g}", highlight=False)
    if doc["interrupted"]:
        raise typer.Exit(130)


def _tune_estimate_line(est: dict) -> None:
    """`pkmlab tune`'s line before the search: runs, estimated time, what it was measured on."""
    from ..studies.pipeline import _duration

    per = est["runs"] // max(1, est["candidates"])
    margins = f" + its margins check {est['margins_s']:.2g} s a candidate" if est.get("margins_s") else ""
    err.print(f"tune: {est['runs']:,} runs ({est['candidates']:,} candidates x {_plural(per, 'task point')}), "
              f"about {_duration(est['seconds'])} on {_plural(est['workers'], 'worker')} "
              f"(one run measured at {est['run_s']:.2g} s{margins})", highlight=False)


@studies_app.command()
def gains(
    scenario: str = typer.Argument(..., metavar="SCENARIO|FILE", help="A built-in scenario name or a scenario file."),
    controller: str = typer.Option(None, "--controller", "-c", metavar="NAME", help="Only this controller (default: every pkmlab controller of the scenario)."),
    write: Path = typer.Option(None, "--write", "-w", metavar="FILE", help="Also write the placed gains to FILE (JSON), which `pkmlab run SCENARIO --gains FILE` applies."),
    force: bool = typer.Option(False, "--force", help="Replace an existing --write file."),
    set_: list[str] = typer.Option(None, "--set", metavar="KEY.PATH=VALUE", help="Change the scenario first (as `pkmlab run --set`), repeatable."),
):
    """Place the controllers' gains with the margins design (what `gains = "auto"` does): the largest
    bandwidth of each controller's design on this robot and plant with >= 6 dB (both ways) and >= 30 deg
    in every channel at the nominal and the worst pose. Prints the gains and those margins."""
    from ..analysis import margins as MG
    from ..studies.tune import write_result
    from ..scenarios import load

    try:
        if write is not None and write.exists() and (write.is_dir() or not force):
            raise ConfigError(f"--write {write} exists; choose another file or pass --force to replace it")
        t0 = time.perf_counter()
        sc = load(scenario)
        sc = sc.override(list(set_)) if set_ else sc
        doc = MG.auto_gains(sc, [controller] if controller else None)
        if not doc["controllers"]:
            raise ConfigError(f"{sc.name}: no pkmlab controller to place gains for ("
                              + "; ".join(f"{k}: {v}" for k, v in doc["skipped"].items()) + ")")
        doc["controller"] = controller
        if write is not None:
            write_result(doc, write, force=force)
    except PkmlabError as e:
        _fail(e)
    unit = "mm"
    out.print(f"{doc['scenario']} (robot {doc['robot']}, {doc['plant_model']} plant): gains placed by the margins "
              f"design, >= 6 dB both ways and >= 30 deg in every channel ({time.perf_counter() - t0:.1f} s)", highlight=False)
    for name, c in doc["controllers"].items():
        g = ", ".join(f"{k} = {_gain_text(v)}" for k, v in c["gains"].items())
        out.print(f"  {name} ({c['kind']}): w = {c['w_rad_s']:.1f} rad/s, zeta = {c['zeta']:g} on {c['inertia']:.4g} "
                  f"{'kg' if doc['family'] == 'delta' and c['kind'] != 'pd' else 'kg m^2'} (placed in "
                  f"{c['seconds']:.1f} s): {g}", highlight=False)
        for label in ("nominal", "worst"):
            m = c[label]
            pose = ", ".join(f"{1000 * v:.0f}" for v in m["pose"])
            gm = "inf" if m["gm_db"] is None else f"{m['gm_db']:.1f}"
            out.print(f"    {label:<7} pose ({pose}) {unit}: GM {gm} dB / PM {m['pm_deg']:.1f} deg", highlight=False)
    for name, why in doc["skipped"].items():
        out.print(f"  {name}: not placed ({why})", highlight=False)
    if write is not None:
        out.print(f"wrote {write}: apply it with `pkmlab run {scenario} --gains {write}`", highlight=False)


def _gain_text(v) -> str:
    return "(" + ", ".join(f"{e:.5g}" for e in v) + ")" if isinstance(v, (list, tuple)) else f"{v:.5g}"


@studies_app.command()
def calibrate(
    robot: str = typer.Argument(..., metavar="ROBOT", help="r4 or par2."),
    hypothesis: list[str] = typer.Option(None, "--hypothesis", "-H", metavar="NAME", help="Fit only this hypothesis (repeatable; default: every built-in hypothesis of ROBOT, see docs/prediction.md)."),
    budget: int = typer.Option(120, "--budget", "-b", help="CMA-ES evaluations per hypothesis (each runs every training scenario once)."),
    sobol: int = typer.Option(16, "--sobol", help="Sobol base sample N (a power of 2; N (p + 2) runs of every item for the chosen hypothesis); 0 skips the sensitivity table."),
    range_: list[str] = typer.Option(None, "--range", metavar="NAME=LO:HI", help="Another stated range for an unknown (repeatable), in its unit, e.g. motor_coulomb=0.1:3."),
    evidence: Path = typer.Option(None, "--evidence", metavar="FILE", help="An evidence file (TOML, the format of pkmlab/data/evidence/ROBOT.toml) instead of the built-in one."),
    seed: int = typer.Option(0, "--seed", help="Seed of CMA-ES and of the Sobol sample."),
    out_file: Path = typer.Option(None, "--out", "-o", metavar="FILE", help="Result JSON file (default: calibration-ROBOT.json in the current folder)."),
    cache: Path = typer.Option(None, "--cache", metavar="FILE", help="Evaluations cache, JSON lines, appended as each run finishes; a rerun with it evaluates nothing twice (default: the --out file with .evaluations.jsonl)."),
    force: bool = typer.Option(False, "--force", help="Replace the --out file if it exists."),
    row: bool = typer.Option(False, "--row", help="Instead: the single-number calibration of the elastic transmission on one row of the paper (R4: f_1 on Table IV's feedforward RMSE; PAR2: zeta_1 on Table III's PD range), with --lo/--hi."),
    lo: float = typer.Option(None, "--lo", help="With --row: lower bound of the search."),
    hi: float = typer.Option(None, "--hi", help="With --row: upper bound of the search."),
):
    """Fit the prototype's unknowns jointly on the training half of the paper's evidence, for every
    hypothesis (mechanism set) of ROBOT, and predict the held-out half: fitted values with 95 %
    intervals, a leave-one-out table, the hypothesis table and a Sobol sensitivity table
    (studies/inference.py, docs/prediction.md).

    Exit codes: 0 done; 2 bad input (nothing written); 3 no hypothesis has every value inside its
    range; 130 interrupted by Ctrl-C or SIGTERM (the best so far is written, marked interrupted; the
    evaluations cache keeps every run, and the same command, with --force once a result was written,
    resumes from it)."""
    if row:
        with _run_errors():
            if hypothesis or range_ or evidence is not None or cache is not None:
                raise ConfigError("--row is the single-number calibration: it takes --lo/--hi/--out/--force only")
        return _calibrate_row(robot, lo, hi, out_file, force)
    from .._process import terminate_on_sigterm
    from ..analysis.evidence import ROBOTS, load_evidence
    from ..analysis.inference import STOPS
    from ..studies import inference as SI

    with _run_errors():
        if lo is not None or hi is not None:
            raise ConfigError("--lo/--hi go with --row; an unknown's range is --range NAME=LO:HI")
        if robot not in ROBOTS:
            raise ConfigError(f"ROBOT must be one of {', '.join(ROBOTS)}, got {robot!r}")
        if budget < 1:
            raise ConfigError(f"--budget must be at least 1 evaluation, got {budget}")
        if sobol < 0 or (sobol and sobol & (sobol - 1)):
            raise ConfigError(f"--sobol must be 0 or a power of 2 (Saltelli's sample), got {sobol}")
        ev = load_evidence(evidence if evidence is not None else robot)
        if ev.robot != robot:
            raise ConfigError(f"--evidence {evidence} is {ev.robot}'s evidence, not {robot}'s")
        hyps = _calibration_hypotheses(robot, hypothesis, range_)
        path = out_file if out_file is not None else Path(f"calibration-{robot}.json")
        _check_out_file(path, force)
        cache_path = cache if cache is not None else path.with_name(path.stem + ".evaluations.jsonl")
        _check_cache_file(cache_path)
    from ..analysis.inference import BASELINES

    n_total = len(BASELINES.get(robot, {})) + sum(budget + 2 * len(h.unknowns) + 1 for h in hyps) + sobol * (max(len(h.unknowns) for h in hyps) + 2)
    bar = _progress()
    task = bar.add_task(f"calibrating {robot}", total=n_total)
    best: dict[str, float] = {}

    last = [None]

    def tick(name: str, d: dict) -> None:
        if name != last[0]:  # a line per step: visible in a log too, where the bar is not drawn
            last[0] = name
            err.print(f"  {escape(name)}", highlight=False)
        l = d["train_loss"]
        if math.isfinite(l):
            best[name] = min(best.get(name, math.inf), l)
        bar.update(task, advance=1, description=f"{escape(name)}: best training loss {best.get(name, math.nan):.3g}")

    from ..report.measured import stamp

    t_start, started = time.time(), stamp()
    with _run_errors(), terminate_on_sigterm():
        interrupted = False
        try:
            with bar:
                res = SI.calibrate(robot, hyps, ev, budget, sobol, cache_path, seed, tick)
        except STOPS:  # between steps: the fits done so far are in the cache
            err.print(f"interrupted: the evaluations so far are in {cache_path}; rerun the same command to resume "
                      "from them", highlight=False)
            raise typer.Exit(130)
        interrupted = res["interrupted"]
        from .. import __version__

        from ..analysis.inference import code_stamp

        doc = {"pkmlab": {"version": __version__, "kind": "calibration-inference"}, "command": list(sys.argv),
               "stamp": {**stamp(), "wall_s": round(time.time() - t_start, 1), "code_stamp": code_stamp(),
                         "started_at_commit": started["commit"], "started_utc": started["date_utc"]},
               "cache": str(cache_path), **res}
        _write_json_file(path, doc, force)
    from ..report.inference import calibration_markdown

    out.print(calibration_markdown(res), highlight=False, markup=False)
    out.print(f"wrote {path} (evaluations: {cache_path})", highlight=False)
    if interrupted:
        err.print("interrupted: the result holds the best candidates so far, marked interrupted; the same command "
                  "with --force resumes from the cache", highlight=False)
        raise typer.Exit(130)
    if res["chosen"] is None:
        err.print("[bold red]no hypothesis[/] has every fitted value inside its range and a held-out prediction",
                  highlight=False)
        raise typer.Exit(3)


def _calibration_hypotheses(robot: str, names, ranges) -> list:
    """The hypotheses to fit, with the --range changes applied (every hypothesis holding that unknown)."""
    import dataclasses

    from ..studies.inference import hypotheses_of

    hyps = hypotheses_of(robot)
    if names:
        known = {h.name: h for h in hyps}
        bad = [n for n in names if n not in known]
        if bad:
            raise ConfigError(f"--hypothesis {bad[0]!r}: {robot} has the hypotheses {', '.join(known) or 'none'}")
        hyps = [known[n] for n in dict.fromkeys(names)]
    if not hyps:
        raise ConfigError(f"{robot} has no built-in hypothesis yet")
    for text in ranges or ():
        name, sep, rng = text.partition("=")
        a, sep2, b = rng.partition(":")
        try:
            lo_v, hi_v = float(a), float(b)
        except ValueError:
            lo_v = hi_v = math.nan
        if not sep or not sep2 or not (math.isfinite(lo_v) and math.isfinite(hi_v)):
            raise ConfigError(f"--range {text!r}: expected NAME=LO:HI with finite numbers, e.g. motor_coulomb=0.1:3")
        names_all = {u.name for h in hyps for u in h.unknowns}
        if name not in names_all:
            raise ConfigError(f"--range {text!r}: no unknown {name!r}; the unknowns: {', '.join(sorted(names_all))}")
        out_h = []
        for h in hyps:
            us = tuple(dataclasses.replace(u, lo=lo_v, hi=hi_v) if u.name == name else u for u in h.unknowns)
            start = {k: v for k, v in h.start.items() if k != name or lo_v <= v <= hi_v}
            out_h.append(dataclasses.replace(h, unknowns=us, start=start))
        hyps = out_h
    return hyps


def _check_cache_file(path: Path) -> None:
    """An evaluations cache must be a file pkmlab wrote (JSON lines, each with a "key"), or absent."""
    import json

    if path.is_dir():
        raise ConfigError(f"--cache {path} is a folder; give a file name")
    if not path.exists():
        _check_out_file(path, False, "--cache")
        return
    try:
        lines = path.read_text().splitlines()
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"--cache {path}: cannot read it ({e})") from None
    for n, line in enumerate(lines[:-1] if lines else [], 1):  # the last line may be half-written (killed)
        try:
            ok = isinstance(json.loads(line), dict) and "key" in json.loads(line)
        except json.JSONDecodeError:
            ok = False
        if not ok:
            raise ConfigError(f"--cache {path}: line {n} is not a pkmlab evaluation; it is not a calibration cache "
                              "(choose another file)")


def _calibrate_row(robot: str, lo, hi, out_file: Path, force: bool):
    """Rerun a robot's calibration of its elastic transmission on its designated row of the paper
    (R4: f_1 on Table IV's feedforward RMSE; PAR2: zeta_1 on Table III's PD stop-point range).

    Exit codes: 0 calibrated; 3 the target is not reached within the bounds (or the search did not
    converge): the metric at both bounds is printed and the result file says so; 2 bad input."""
    from .._process import terminate_on_sigterm
    from ..analysis import calibration as CAL

    with _run_errors(), terminate_on_sigterm():
        if robot not in CAL.CALIBRATIONS:
            raise CAL.ConfigError(f"ROBOT must be one of {', '.join(CAL.CALIBRATIONS)}, got {robot!r}")
        cal = CAL.CALIBRATIONS[robot]
        bounds = None
        if lo is not None or hi is not None:
            bounds = (cal.bounds[0] if lo is None else lo, cal.bounds[1] if hi is None else hi)
            if not (math.isfinite(bounds[0]) and math.isfinite(bounds[1]) and 0 < bounds[0] < bounds[1]):
                raise CAL.ConfigError(f"--lo/--hi: expected finite bounds 0 < lo < hi, got {bounds[0]!r}, {bounds[1]!r}")
        path = out_file if out_file is not None else Path(f"calibration-{robot}.json")
        _check_out_file(path, force)

        def tick(r):
            err.print(f"  {cal.parameter} = {r['value']:.5g}: {cal.metric} = {CAL._shown(r)}", highlight=False)

        unit = f" {cal.unit}" if cal.unit else ""
        b = bounds or cal.bounds
        err.print(f"calibrating {robot}: {cal.parameter} so that {cal.controller}'s {cal.metric} in {cal.scenario} "
                  f"= {cal.target:g} ({cal.row}), within {b[0]:g}-{b[1]:g}{unit} "
                  f"({'given bounds' if bounds else 'the plausible range'})", highlight=False)
        res = CAL.calibrate(robot, bounds, progress=tick)
        from .. import __version__

        doc = {"pkmlab": {"version": __version__, "kind": "calibration"}, "command": list(sys.argv),
               "documented_value": CAL.CALIBRATED[robot], **res}
        _write_json_file(path, doc, force)
    out.print(CAL.describe(res), highlight=False)
    out.print(f"documented value (CALIBRATED): {CAL.CALIBRATED[robot]:g}; wrote {path}", highlight=False)
    if not res["converged"]:
        e = res["ends"]
        err.print(f"[bold red]not calibrated:[/] {escape(cal.metric)} = {CAL._shown(e[0])} at {e[0]['value']:g}{unit} "
                  f"and {CAL._shown(e[1])} at {e[1]['value']:g}{unit}, target {cal.target:g}", highlight=False)
        raise typer.Exit(3)
