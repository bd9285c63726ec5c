"""`pkmlab bench`: the numerical core's speed on this machine, and its printout."""

from __future__ import annotations

import json
import math
import os
import sys
from pathlib import Path

import typer

from ..errors import PkmlabError
from ..exits import err, fail as _fail, out, run_errors as _run_errors
from .common import _progress

bench_app = typer.Typer()
"""`pkmlab bench`."""


@bench_app.command()
def bench(
    json_path: Path = typer.Option(None, "--json", help="Also write the figures to this JSON file."),
    quick: bool = typer.Option(False, "--quick", help="Skip the reproduce timings (cold + warm, about a minute)."),
    baseline: Path = typer.Option(None, "--baseline", metavar="DIR", help="Also time the closed loops of another pkmlab source tree (e.g. a checkout of an earlier commit) side by side with this one, in alternating fresh processes."),
    realtime: bool = typer.Option(False, "--realtime", help="Instead: the real-time soaks against the virtual target over UDP on 127.0.0.1 (r4-30g's adaptive at 10 kHz for --r4-seconds, then par2-20g's Dual Mode at 2 kHz for --seconds), beside the same runs in simulation, each with its verdict."),
    seconds: float = typer.Option(600.0, "--seconds", help="With --realtime: seconds of par2-20g trajectory (whole cycles; issue 18: 10 min)."),
    r4_seconds: float = typer.Option(60.0, "--r4-seconds", help="With --realtime: seconds of r4-30g trajectory at 10 kHz (whole cycles; issue 18: 60 s)."),
):
    """Measure the numerical core on this machine: closed-loop speed, controller step latency, batch
    throughput over all cores, reproduce time (cold and warm). Medians over repeats, with spreads."""
    from .. import bench as B

    if realtime:
        return _bench_realtime(json_path, seconds, r4_seconds)
    parts = ("closed_loop", "controller_step", "realtime_step", "target_period", "batch", "supervisor",
             "identification", "mujoco") + \
        (() if quick else ("reproduce",))
    n_parts = len(parts) + (baseline is not None)
    with _progress() as bar:
        task = bar.add_task("starting", total=n_parts)
        started = [0]

        def tick(label):
            if started[0]:
                bar.advance(task)
            started[0] += 1
            bar.update(task, description=label)

        try:
            res = B.run_bench(parts, tick, baseline)
        except PkmlabError as e:
            bar.stop()
            _fail(e)
        bar.update(task, completed=n_parts, description="done")
    if json_path is not None:
        from ..report.measured import stamp  # where and when (docs/measured/bench.json)

        B.write_json({**res, "stamp": stamp()}, json_path)
    _print_bench(res)


SOAK_TARGETS = {"on_time": 0.999, "exec_p99_s": 50e-6, "jitter_p99_s": 20e-6, "rmse_rel": 0.01}
"""Issue 18's soak targets: the share of periods on time, the execution and start-jitter p99 [s], and
the tracking RMSE's relative distance to the simulation's."""


def soak_verdict(r: dict, judged=None) -> dict:
    """Each of SOAK_TARGETS measured on a soak's result (``realtime.soak.soak``) and whether it holds,
    plus "finished" (the run ended without a stop): {name: {"value", "target", "holds"}}. ``judged``:
    the names held to their target (default all; the others report their value with holds None)."""
    t = r["timing"]
    n = max(int(t["periods_run"]), 1)
    on_time = 1.0 - t["overruns"] / n
    rm = [k for k in ("rmse_mm", "rmse_deg") if k in r["metrics"]["target"]]
    rel = None
    if rm and r["metrics"]["simulation"].get(rm[0]):
        a, b = r["metrics"]["target"][rm[0]], r["metrics"]["simulation"][rm[0]]
        rel = abs(a - b) / abs(b) if a is not None and b else None
    T = SOAK_TARGETS
    v = {"finished": {"value": r["result"], "target": "ok", "holds": r["result"] == "ok"},
            "on_time": {"value": on_time, "target": T["on_time"], "holds": on_time >= T["on_time"]},
            "exec_p99_s": {"value": t["exec_time_s"]["p99"], "target": T["exec_p99_s"],
                           "holds": t["exec_time_s"]["p99"] <= T["exec_p99_s"]},
            "jitter_p99_s": {"value": t["start_jitter_s"]["p99"], "target": T["jitter_p99_s"],
                             "holds": t["start_jitter_s"]["p99"] <= T["jitter_p99_s"]},
            "rmse_rel": {"value": rel, "target": T["rmse_rel"], "holds": rel is not None and rel <= T["rmse_rel"]}}
    if judged is not None:
        for name, d in v.items():
            if name not in judged:
                d["holds"] = None
    return v


def _bench_realtime(json_path: Path | None, seconds: float, r4_seconds: float = 60.0) -> None:
    """`pkmlab bench --realtime`: the soaks of realtime/soak.py, printed with their verdicts and
    optionally saved."""
    from ..realtime.soak import soak

    for name, v in (("--seconds", seconds), ("--r4-seconds", r4_seconds)):
        if not (math.isfinite(v) and 0 < v <= 3600):
            _fail(ValueError(f"{name} {v!r}: expected a duration in (0, 3600] s"))
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}, "soaks": []}
    with _run_errors():
        # issue 18: R4 held to every target; PAR2 to no stop, its figures reported
        for label, kw, judged in ((f"r4-30g, adaptive, 10 kHz, {r4_seconds:g} s",
                                   dict(scenario="r4-30g", controller="dual_space_adaptive", seconds=r4_seconds), None),
                                  (f"par2-20g, Dual Mode, 2 kHz, {seconds:g} s",
                                   dict(scenario="par2-20g", controller="dual_mode", seconds=seconds), ("finished",))):
            err.print(f"soak: {label} ...", highlight=False)
            r = soak(**kw)
            r["verdict"] = soak_verdict(r, judged)
            res["soaks"].append(r)
            _print_soak(r)
    if json_path is not None:
        json_path.write_text(json.dumps(res, indent=2, default=str) + "\n")


def _print_soak(r: dict) -> None:
    t = r["timing"]
    e = {k: 1e6 * v for k, v in t["exec_time_s"].items()}
    j = {k: 1e6 * v for k, v in t["start_jitter_s"].items()}
    out.print(f"  {r['scenario']} / {r['controller']}: {t['periods_run']} periods at {t['achieved_rate_hz']:.1f} Hz "
              f"(period {1e6 * t['period_s']:.0f} us), {r['scheduling']['policy']} on CPUs {r['scheduling']['cpus']}",
              highlight=False)
    out.print(f"    execution time \\[us]: min {e['min']:.1f}, mean {e['mean']:.1f}, p99 {e['p99']:.1f}, p99.9 {e['p99_9']:.1f}, "
              f"max {e['max']:.1f}; start jitter p99 {j['p99']:.1f}, max {j['max']:.1f}", highlight=False)
    out.print(f"    overruns {t['overruns']} (longest run {t['max_consecutive_overruns']}), stale samples {t['stale_samples']}; "
              f"link: {r['link']['valid']} valid, {r['link']['malformed_total']} malformed, {r['link']['late']} late, "
              f"{r['link']['missing']} missing; result: {r['result']}", highlight=False)
    tg = r.get("target") or {}
    w = tg.get("work_us") or {}
    if w.get("count"):
        out.print(f"    the target's work per period \\[us] ({'compiled' if tg.get('compiled_period') else 'Python'} period, "
                  f"{(tg.get('scheduling') or {}).get('policy', '?')}): p50 {w['p50']:.1f}, p99 {w['p99']:.1f}, "
                  f"max {w['max']:.1f}", highlight=False)
    for k in sorted(set(r["metrics"]["target"]) | set(r["metrics"]["simulation"])):
        out.print(f"    {k}: target {r['metrics']['target'].get(k)}, simulation {r['metrics']['simulation'].get(k)}",
                  highlight=False)
    v = r.get("verdict")
    if v:
        def show(name, d):
            x = d["value"]
            if name.endswith("_s") and isinstance(x, float):
                return f"{name[:-2]} {1e6 * x:.1f} us (<= {1e6 * d['target']:.0f})"
            if name == "on_time":
                return f"on time {100 * x:.3f} % (>= {100 * d['target']:.1f})"
            if name == "rmse_rel":
                return f"RMSE vs simulation {'-' if x is None else f'{100 * x:.2f} %'} (<= {100 * d['target']:.0f} %)"
            return f"{name} {x}"
        bad = [show(k, d) for k, d in v.items() if d["holds"] is False]
        ok = [show(k, d) for k, d in v.items() if d["holds"]]
        info = [show(k, d) for k, d in v.items() if d["holds"] is None]
        out.print("    verdict: " + ("every target judged holds" if not bad else "misses " + "; ".join(bad)) +
                  " (" + "; ".join(ok) + ")" + (f"; reported: {'; '.join(info)}" if info else ""), highlight=False)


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
    if "realtime_step_us" in res:
        t = Table(title="real-time period from Python: observer + controller + supervisor + log row [us]")
        for c in ("case", "compiled p50", "compiled p99", "Python p50", "Python p99", "Python / compiled"):
            t.add_column(c)
        for name, r in res["realtime_step_us"].items():
            c, p = r["compiled"], r["python"]
            t.add_row(name, f"{c['p50']:.2f}", f"{c['p99']:.2f}", f"{p['p50']:.2f}", f"{p['p99']:.2f}",
                      f"x{r['ratio_p50']:.1f}")
        out.print(t)
    if "target_period_us" in res:
        t = Table(title="virtual target's work per period: COMMAND received to STATE sent \\[us] (socket calls: of which)")
        for c in ("case", "compiled p50", "p99", "socket p50", "own p50", "Python p50", "p99", "Python / compiled"):
            t.add_column(c)
        for name, r in res["target_period_us"].items():
            c, p = r["compiled"], r["python"]
            t.add_row(f"{name}, {1e-3 / r['period_s']:g} kHz", f"{c['work']['p50']:.1f}", f"{c['work']['p99']:.1f}",
                      f"{c['socket']['p50']:.1f}", f"{c['own']['p50']:.1f}", f"{p['work']['p50']:.1f}",
                      f"{p['work']['p99']:.1f}", f"x{r['ratio_p50']:.1f}")
        out.print(t)
    if "mujoco" in res:
        r = res["mujoco"]
        t = Table(title=f"{r['scenario']} ({r['controller']}) on pkmlab's {r['plant']} plant and on MuJoCo, per "
                  f"{1e-3 / r['Ts_s']:g} kHz period \\[us] (MuJoCo: {r['mujoco_steps_per_period']} steps a period)")
        for c in ("plant", "step p50", "step p99", "closed loop / period"):
            t.add_column(c)
        for label, loop in (("pkmlab", "compiled"), ("mujoco", "Python loop")):
            s, lp = r[f"{label}_step_us"], r.get(f"{label}_loop_us_per_period")
            t.add_row(label, f"{s['p50']:.1f}", f"{s['p99']:.1f}", "-" if lp is None else f"{lp:.1f} ({loop})")
        out.print(t)
    if "batch" in res:
        b = res["batch"]
        out.print(f"batch: {b['batch_size']} runs of {b['scenario']} ({b['controller']}) over {b['workers']} processes: "
                  f"{b['robot_steps_per_s']:,.0f} robot steps/s vs {b['single_run_steps_per_s']:,.0f} one run at a time "
                  f"(x{b['speedup']:.2f})", highlight=False)
    if "run_point" in res:
        r = res["run_point"]
        out.print(f"whole runs: {r['scenario']} run_point {r['run_point_s']:.3f} s, its closed loops {r['loops_s']:.3f} s: "
                  f"{100 * r['loop_share']:.0f} % of a sweep's time in the loops", highlight=False)
    if "compare" in res:
        cmp = res["compare"]
        t = Table(title=f"closed loop, this pkmlab vs {cmp['baseline']} (medians of {cmp['rounds']} alternating rounds) [us / period]")
        for col in ("scenario", "controller", "this", "baseline", "baseline / this"):
            t.add_column(col)
        for name, r in cmp["scenarios"].items():
            t.add_row(name, r["controller"], f"{r['us_per_step_this']:.2f}", f"{r['us_per_step_baseline']:.2f}",
                      f"{r['ratio_baseline_over_this']:.3f}")
        out.print(t)
    if "supervisor_soak" in res:
        r = res["supervisor_soak"]
        out.print(f"supervisor soak: {r['inputs']:,} random and adversarial periods ({r['joints']} joints): "
                  f"{r['ns_per_period']:.0f} ns per period, {r['outputs_outside_limits']} outputs outside the limits, "
                  f"{r['nonfinite_inputs_missed']} non-finite inputs missed, {r['stops']:,} stops", highlight=False)
    if "identification" in res:
        r = res["identification"]
        out.print(f"identification: {r['log']}: {r['total_s']:.2f} s (read {r['read_s']:.2f}, filter and regressor "
                  f"{r['filter_regressor_s']:.2f}, estimate {r['estimate_s']:.2f} s; median of {r['total_s_spread']['n']})",
                  highlight=False)
    if "reproduce_s" in res:
        r = res["reproduce_s"]
        out.print(f"pkmlab reproduce: cold (compiling) {r['cold']:.1f} s, warm {r['warm']:.1f} s", highlight=False)
