"""The `pkmlab` command. No physics here: it parses, shows progress, and reports errors in one line."""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.progress import BarColumn, MofNCompleteColumn, Progress, SpinnerColumn, TextColumn, TimeElapsedColumn

from .errors import PkmlabError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="pkmlab: simulate and control parallel robots at very high accelerations, and reproduce "
    "Chemori, Sartori Natal & Pierrot (2013). Start with `pkmlab list`, then "
    "`pkmlab run par2-20g --out results/par2` or `pkmlab reproduce --out results`.",
)
err = Console(stderr=True, soft_wrap=True)
out = Console(soft_wrap=True)


def _progress():
    return Progress(SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(),
                    TimeElapsedColumn(), console=err)


def _run_scenarios(names: list[str], out_dir: Path, force: bool, combined: bool, overrides=None,
                   workers: int = 1) -> list[dict]:
    """Run the scenarios into a staged out_dir, over ``workers`` processes (groups kept whole), with one
    progress bar ticking as each closed-loop run starts."""
    import multiprocessing
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor

    from .experiments import outputs, scenarios
    from .experiments.report import HEADER

    chosen = [scenarios.get(n) for n in names]
    total = sum(s.n_runs for s in chosen)
    plan = scenarios.plan_groups(names, workers)
    with outputs.staged_dir(out_dir, force) as tmp, _progress() as bar:
        task = bar.add_task("starting (the first run compiles the numerical kernels)", total=total)
        started = {n: 0 for n in names}

        def on_message(name, label):
            if label is None:  # the scenario finished: its last run is done
                bar.advance(task)
                return
            if started[name]:
                bar.advance(task)
            started[name] += 1
            t = bar.tasks[0]
            if t.completed >= t.total:  # a search took more runs than estimated
                bar.update(task, total=t.total + 1)
            bar.update(task, description=f"{name}: {label}")

        if len(plan) == 1:
            class _Direct:
                def put(self, msg):
                    on_message(*msg)

            results = scenarios.run_group(plan[0], tmp, combined, overrides or {}, _Direct())
        else:
            ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
            with ctx.Manager() as manager, ProcessPoolExecutor(len(plan), mp_context=ctx) as pool:
                q = manager.Queue()
                futures = [pool.submit(scenarios.run_group, group, tmp, combined, overrides or {}, q) for group in plan]
                while not all(f.done() for f in futures):
                    try:
                        on_message(*q.get(timeout=0.1))
                    except queue_mod.Empty:
                        pass
                while not q.empty():
                    on_message(*q.get())
                results = [r for f in futures for r in f.result()]  # raises a worker's error here
            results.sort(key=lambda r: names.index(r["name"]))
        bar.update(task, description="done", completed=bar.tasks[0].total)
        if combined:
            body = "\n\n".join(
                r["section"].replace("](figures/", f"]({r['name']}/figures/") for r in results
            )
            (tmp / "report.md").write_text(HEADER + "\n" + body + "\n")
    return results


def _fail(e: Exception) -> None:
    err.print(f"[bold red]error:[/] {escape(str(e))}", highlight=False)
    raise typer.Exit(2)


@app.command("list")
def list_scenarios():
    """List the scenarios, one line each, with what they reproduce."""
    from .experiments.scenarios import SCENARIOS

    for s in SCENARIOS.values():
        out.print(f"[bold]{s.name:<16}[/] {s.reproduces:<22} {s.description}", highlight=False)


@app.command()
def run(
    scenario: str = typer.Argument(..., help="Scenario name (see `pkmlab list`)."),
    out_dir: Path = typer.Option(..., "--out", "-o", help="Output directory (must not exist or be empty)."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out directory."),
    peak_acceleration_g: float = typer.Option(None, "--peak-acceleration-g", help="Override the peak Cartesian acceleration [G] (the PAR2 stroke scales with it)."),
    payload_kg: float = typer.Option(None, "--payload-kg", help="Override the payload carried by the plate [kg] (the controllers are not told)."),
    cycles: int = typer.Option(None, "--cycles", help="Override the number of pick-and-place cycles."),
    gains_file: Path = typer.Option(None, "--gains", help="Apply the gains in FILE (a `pkmlab tune` result) to the scenario's controllers."),
):
    """Run one scenario in simulation and write DIR: metrics.json, signals-*.parquet, figures/, report.md."""
    if peak_acceleration_g is not None and not peak_acceleration_g > 0:
        _fail(ValueError(f"--peak-acceleration-g must be > 0, got {peak_acceleration_g}"))
    if payload_kg is not None and payload_kg < 0:
        _fail(ValueError(f"--payload-kg must be >= 0, got {payload_kg}"))
    if cycles is not None and cycles < 1:
        _fail(ValueError(f"--cycles must be >= 1, got {cycles}"))
    overrides = {"peak_acceleration_g": peak_acceleration_g, "payload_kg": payload_kg, "n_cycles": cycles}
    try:
        if gains_file is not None:
            from .experiments.tune import load_gains_file

            overrides["gains"] = load_gains_file(gains_file, scenario)
        res = _run_scenarios([scenario], out_dir, force, combined=False, overrides=overrides)
    except PkmlabError as e:
        _fail(e)
    r = res[0]
    out.print(f"wrote {out_dir} ({r['seconds']:.1f} s): metrics.json, report.md, figures/")
    _summary(r)


def _floats(option: str, text: str | None) -> list[float] | None:
    if text is None:
        return None
    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        _fail(ValueError(f"{option} must be comma-separated numbers, e.g. 0,0.2,0.4; got {text!r}"))


@app.command()
def tune(
    scenario: str = typer.Argument(..., help="Scenario name (see `pkmlab list`)."),
    controller: str = typer.Option(..., "--controller", "-c", help="The controller whose gains are tuned, e.g. dual_mode, dual_space_adaptive, dual_space_ff, pd."),
    budget: int = typer.Option(..., "--budget", "-b", help="Closed-loop runs to spend; each candidate costs one run per task point."),
    out_file: Path = typer.Option(..., "--out", "-o", help="Result JSON file: the tuned gains, objective and metrics before/after."),
    params: str = typer.Option(None, "--params", help="Comma-separated gains to search, e.g. dual_space_adaptive.kp,dual_space_adaptive.gamma[0] (default: the controller's main gains)."),
    payloads: str = typer.Option(None, "--payloads", help="Task payloads [kg], comma-separated (default 0,0.2,0.4)."),
    accelerations: str = typer.Option(None, "--accelerations", help="Task peak accelerations [G], comma-separated (default: the scenario's)."),
    cycles: int = typer.Option(None, "--cycles", help="Pick-and-place cycles per run (default: the scenario's)."),
    seed: int = typer.Option(0, "--seed", help="Seed of CMA-ES and of the runs; the result depends on it only."),
    workers: int = typer.Option(None, "--workers", help="Worker processes (default: all cores)."),
    force: bool = typer.Option(False, "--force", help="Replace an existing --out file."),
):
    """Tune one controller's gains by CMA-ES (log space) for the mean tracking RMSE over task points;
    saturating or failed runs are infeasible. Apply the result with `pkmlab run SCENARIO --gains FILE`."""
    from .experiments import tune as T

    pay, acc = _floats("--payloads", payloads), _floats("--accelerations", accelerations)
    bar = _progress()
    state = {}

    def progress(done: int, total: int, best: float) -> None:
        if "task" not in state:
            bar.start()
            state["task"] = bar.add_task(f"{scenario} {controller}: evaluating the start gains", total=total)
        desc = f"{scenario} {controller}: best {best:.4g}" if best < T.PENALTY else None
        bar.update(state["task"], completed=done, **({"description": desc} if desc else {}))

    t0 = time.perf_counter()
    try:
        if out_file.exists() and (out_file.is_dir() or not force):
            raise T.ConfigError(f"--out {out_file} exists; choose another file or pass --force to replace it")
        points = T.task_points(scenario, pay, acc, cycles) if scenario in T.runs.CONTROLLERS else None
        doc = T.tune(scenario, controller, budget, params=params.split(",") if params else None, points=points,
                     seed=seed, workers=workers, progress=progress)
        T.write_result(doc, out_file, force=force)
    except PkmlabError as e:
        bar.stop()
        _fail(e)
    bar.stop()
    o = doc["objective"]
    out.print(f"wrote {out_file} ({time.perf_counter() - t0:.1f} s): {doc['candidates']} candidates x "
              f"{doc['runs_per_candidate']} task points = {doc['evaluations']} runs on {doc['workers']} workers; "
              f"mean {o['metric']} {o['before']:.4g} -> {o['after']:.4g}"
              + ("" if o["feasible_after"] else " (no feasible candidate: every one saturated or failed)"),
              highlight=False)
    for k, v in doc["gains"].items():
        out.print(f"  {k:<36} {doc['gains_before'][k]:<12.5g} -> {v:.5g}", highlight=False)


@app.command()
def reproduce(
    out_dir: Path = typer.Option(Path("pkmlab-results"), "--out", "-o", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out directory."),
    workers: int = typer.Option(None, "--workers", help="Processes to share the scenarios among (default: all cores)."),
):
    """Run every paper scenario and write DIR/report.md: our results beside the paper's, with figures."""
    if workers is not None and workers < 1:
        _fail(ValueError(f"--workers must be >= 1, got {workers}"))
    from .experiments.scenarios import SCENARIOS

    try:
        t0 = time.perf_counter()
        res = _run_scenarios(list(SCENARIOS), out_dir, force, combined=True, workers=workers or os.cpu_count() or 1)
    except PkmlabError as e:
        _fail(e)
    out.print(f"wrote {out_dir / 'report.md'} ({time.perf_counter() - t0:.1f} s)")
    for r in res:
        _summary(r)


@app.command()
def sweep(
    scenario: str = typer.Argument(..., help="Scenario name (see `pkmlab list`)."),
    param: list[str] = typer.Option(None, "--param", "-p", help="An axis, repeatable: NAME=START:STOP:COUNT (linspace), NAME=V1,V2,... or 'NAME=~LOW:HIGH' (uniform random, quoted: bash expands an unquoted ~0) or NAME=uniform:LOW:HIGH, --samples draws, each combined with every grid point. Names: payload_kg, peak_acceleration_g, n_cycles, mass_error, inertia_error, encoder_bits, encoder_noise_counts, <controller>.<gain>[i]."),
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

    from .experiments import sweep as sw
    from .experiments.runs import CONTROLLERS

    try:
        spec = sw.make_spec(scenario, list(param or ()), samples=samples, seed=seed)
    except PkmlabError as e:
        _fail(e)
    n_ctrl = len(CONTROLLERS[scenario])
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

    t0 = time.perf_counter()
    try:
        with bar:
            table = sw.run_sweep(spec, out_dir, backend=backend, scheduler=scheduler, workers=workers,
                                 resume=resume, force=force, progress=progress)
    except PkmlabError as e:
        _fail(e)
    except KeyboardInterrupt:
        kept = len(list((out_dir / sw.PARTIAL).glob("point-*.jsonl")))
        err.print(f"interrupted: {kept} finished points kept in {out_dir / sw.PARTIAL}; "
                  f"rerun the same command with --resume to finish", highlight=False)
        raise typer.Exit(130)
    import json as _json

    info = _json.loads((out_dir / "sweep.json").read_text())
    rate = info["throughput"]["runs_per_s"]
    out.print(f"wrote {out_dir} ({time.perf_counter() - t0:.1f} s, {info['n_points']} points, {table.num_rows} rows"
              + (f", {info['n_points_run']} run now at {rate:.1f} runs/s on {info['workers']} workers" if rate else "")
              + (f", {info['n_points_resumed']} resumed" if info["n_points_resumed"] else "")
              + (f", {info['n_points_failed']} failed (see the error column)" if info["n_points_failed"] else "")
              + f"): sweep.parquet, sweep.json, figures/ ({len(info.get('figures', []))} PNG)", highlight=False)
    try:
        ycol = sw.rmse_column(table)
    except PkmlabError:
        return
    ctrl, y = table.column("controller").to_pylist(), table.column(ycol).to_pylist()
    for name in dict.fromkeys(ctrl):
        v = [b for a, b in zip(ctrl, y) if a == name and b is not None and b == b]
        if v:
            out.print(f"  {name:<22} {ycol} min {min(v):.3f}  mean {sum(v) / len(v):.3f}  max {max(v):.3f}", highlight=False)


@app.command()
def bench(
    json_path: Path = typer.Option(None, "--json", help="Also write the figures to this JSON file."),
    quick: bool = typer.Option(False, "--quick", help="Skip the reproduce timings (cold + warm, about a minute)."),
):
    """Measure the numerical core on this machine: closed-loop speed, controller step latency, batch
    throughput over all cores, reproduce time (cold and warm). Medians over repeats, with spreads."""
    from . import bench as B

    parts = ("closed_loop", "controller_step", "batch") + (() if quick else ("reproduce",))
    with _progress() as bar:
        task = bar.add_task("starting", total=len(parts))
        started = [0]

        def tick(label):
            if started[0]:
                bar.advance(task)
            started[0] += 1
            bar.update(task, description=label)

        res = B.run_bench(parts, tick)
        bar.update(task, completed=len(parts), description="done")
    if json_path is not None:
        B.write_json(res, json_path)
    _print_bench(res)


def _print_bench(res: dict) -> None:
    from rich.table import Table

    if "closed_loop" in res:
        t = Table(title="closed loop (compiled, everything included; median of repeats \\[min-max])")
        for c in ("scenario", "controller", "periods", "us / period", "steps/s", "x real time"):
            t.add_column(c)
        for name, r in res["closed_loop"].items():
            sp = r["realtime_factor_spread"]
            t.add_row(name, r["controller"], str(r["control_periods"]), f"{r['us_per_step']:.2f}",
                      f"{r['steps_per_s']:,.0f}", f"{r['realtime_factor']:.0f} [{sp['min']:.0f}-{sp['max']:.0f}]")
        out.print(t)
    if "controller_step_us" in res:
        t = Table(title="controller step from Python, observer included [us]")
        for c in ("controller", "p50", "p99", "p99 \\[min-max]"):
            t.add_column(c)
        for name, r in res["controller_step_us"].items():
            sp = r["p99_spread"]
            t.add_row(name, f"{r['p50']:.2f}", f"{r['p99']:.2f}", f"{sp['min']:.2f}-{sp['max']:.2f}")
        out.print(t)
    if "batch" in res:
        b = res["batch"]
        out.print(f"batch: {b['batch_size']} runs of {b['scenario']} ({b['controller']}) over {b['workers']} processes: "
                  f"{b['robot_steps_per_s']:,.0f} robot steps/s vs {b['single_run_steps_per_s']:,.0f} one run at a time "
                  f"(x{b['speedup']:.2f})", highlight=False)
    if "reproduce_s" in res:
        r = res["reproduce_s"]
        out.print(f"pkmlab reproduce: cold (compiling) {r['cold']:.1f} s, warm {r['warm']:.1f} s", highlight=False)


def _summary(r: dict) -> None:
    m = r["metrics"]
    for name, c in m["controllers"].items():
        keys = [k for k in ("rmse_deg", "rmse_mm") if k in c]
        extra = ("stop [{:+.2f}, {:+.2f}] deg".format(*c["stop_point_errors_deg"]) if "stop_point_errors_deg" in c else "")
        out.print(
            f"  {m['scenario']:<15} {name:<32} {keys[0]}={c[keys[0]]:.3f}  peak |tau|={c['torque_peak_nm']:.0f} N.m  "
            f"peak acc={c['peak_acceleration_g']:.2f} G  {extra}",
            highlight=False,
        )


def main() -> None:
    try:
        app()
    except PkmlabError as e:  # errors raised outside a command body
        err.print(f"error: {e}")
        sys.exit(2)


if __name__ == "__main__":
    main()
