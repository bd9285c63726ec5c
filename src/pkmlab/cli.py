"""The `pkmlab` command. No physics here: it parses, shows progress, and reports errors in one line."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import typer
from rich.console import Console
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


def _run_scenarios(names: list[str], out_dir: Path, force: bool, combined: bool, overrides=None) -> list[dict]:
    from .experiments import outputs, scenarios
    from .experiments.report import HEADER

    chosen = [scenarios.get(n) for n in names]
    total = sum(s.n_runs for s in chosen)
    results = []
    with outputs.staged_dir(out_dir, force) as tmp, _progress() as bar:
        task = bar.add_task("starting (the first run compiles the numerical kernels)", total=total)
        for sc in chosen:
            target = tmp / sc.name if combined else tmp
            target.mkdir(exist_ok=True)

            started = [0]

            def tick(label, sc=sc, started=started):
                """Called as each closed-loop run starts: the previous one is then done."""
                if started[0]:
                    bar.advance(task)
                started[0] += 1
                t = bar.tasks[0]
                if t.completed >= t.total:  # a search took more runs than estimated
                    bar.update(task, total=t.total + 1)
                bar.update(task, description=f"{sc.name}: {label}")

            t0 = time.perf_counter()
            res = sc.run(target, tick, **(overrides or {}))
            bar.advance(task)
            res["name"] = sc.name
            res["seconds"] = time.perf_counter() - t0
            results.append(res)
        bar.update(task, description="done", completed=bar.tasks[0].total)
        if combined:
            body = "\n\n".join(
                r["section"].replace("](figures/", f"]({r['name']}/figures/") for r in results
            )
            (tmp / "report.md").write_text(HEADER + "\n" + body + "\n")
    return results


def _fail(e: Exception) -> None:
    err.print(f"[bold red]error:[/] {e}", highlight=False)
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
        res = _run_scenarios([scenario], out_dir, force, combined=False, overrides=overrides)
    except PkmlabError as e:
        _fail(e)
    r = res[0]
    out.print(f"wrote {out_dir} ({r['seconds']:.1f} s): metrics.json, report.md, figures/")
    _summary(r)


@app.command()
def reproduce(
    out_dir: Path = typer.Option(Path("pkmlab-results"), "--out", "-o", help="Output directory."),
    force: bool = typer.Option(False, "--force", help="Replace a non-empty --out directory."),
):
    """Run every paper scenario and write DIR/report.md: our results beside the paper's, with figures."""
    from .experiments.scenarios import SCENARIOS

    try:
        t0 = time.perf_counter()
        res = _run_scenarios(list(SCENARIOS), out_dir, force, combined=True)
    except PkmlabError as e:
        _fail(e)
    out.print(f"wrote {out_dir / 'report.md'} ({time.perf_counter() - t0:.1f} s)")
    for r in res:
        _summary(r)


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
