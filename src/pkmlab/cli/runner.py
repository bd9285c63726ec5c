"""Running scenarios for `pkmlab run` and `pkmlab reproduce`: grouped so that runs on the same plant share their work, in parallel, with a progress line per scenario, into run folders and one report.md with the paper's figures beside ours."""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

from rich.markup import escape

from ..errors import PkmlabError
from ..exits import err
from .common import _plural, _progress


def _start_label() -> str:
    from .._kernel_cache import kernels_cached

    return "starting" if kernels_cached() else "starting (the first run compiles the numerical kernels, about 20 s)"


def _groups(scenarios: list) -> list[list]:
    """The scenarios in groups that run in one process each. A scenario that needs another's result
    (its comparison's change_from, a gain "@other/step") runs in the same group, after it, so that the
    other's result is computed once. Longest first (by estimated time): a pool of fewer processes that
    takes them in this order keeps its processes busy until the end (longest-processing-time first)."""
    by_name = {s.name: s for s in scenarios}
    parent = {}
    for s in scenarios:
        deps = [s.comparison.change_from] + [v[1:].split("/")[0] for c in s.controllers for v in c.gains.values()
                                            if isinstance(v, str) and v.startswith("@") and "/" in v]
        deps = [_on_same_plant(d, s, by_name) for d in deps]
        parent[s.name] = next((d for d in deps if d in by_name), s.name)
    groups: dict[str, list] = {}
    for s in scenarios:
        root = s.name
        while parent[root] != root:
            root = parent[root]
        groups.setdefault(root, []).append(s)
    order = {s.name: i for i, s in enumerate(scenarios)}
    from ..studies import pipeline as P

    def cost(g):
        return sum(P.estimate(P.build(s))["seconds"] for s in g)

    return [sorted(g, key=lambda s: order[s.name]) for g in sorted(groups.values(), key=lambda g: -cost(g))]


def _on_same_plant(dep: str, s, by_name: dict) -> str:
    """The scenario of ``by_name`` that runs ``dep`` on ``s``'s plant: its rigid twin (reproduce's
    <name>-rigid) when ``s`` is rigid and ``dep`` is not (``pipeline.on_plant_of``)."""
    from ..studies.pipeline import RIGID_SUFFIX

    if dep is None:  # no change_from
        return dep
    twin = by_name.get(dep + RIGID_SUFFIX)
    if dep in by_name and by_name[dep].plant.model != s.plant.model and twin is not None \
            and twin.plant.model == s.plant.model:
        return twin.name
    return dep


def _run_group(scenarios: list, root, combined: bool, yes: bool, queue, extra: dict | None = None) -> list[dict]:
    """Run ``scenarios`` in order (in a worker process or this one), each into root/<name> (combined)
    or root; each closed-loop run start is reported as (name, label) on ``queue``."""
    from ..studies import pipeline as P
    from ..report import writer as W

    out = []
    for sc in scenarios:
        target = Path(root) / sc.name if combined else Path(root)
        target.mkdir(exist_ok=True)
        t0 = time.perf_counter()
        try:
            result = P.run(sc, lambda label, name=sc.name: queue.put((name, label)), yes=yes)
        except PkmlabError:
            raise
        except Exception as e:  # a bug in one scenario of a reproduce: the others' results are kept
            if not combined or os.environ.get("PKMLAB_DEBUG"):
                raise
            out.append(_failed_scenario(sc, e, target, time.perf_counter() - t0))
            queue.put((sc.name, None))
            continue
        t1 = time.perf_counter()
        res = W.write_run(result, target, extra, html=not combined)  # combined: one report.html, at the top
        res.update(name=sc.name, seconds=time.perf_counter() - t0, write_seconds=time.perf_counter() - t1,
                   code=result.code, unfinished=result.unfinished,
                   seed=sc.protocol.seed, toml=sc.to_toml(), faults=bool(result.resolved.faults))
        queue.put((sc.name, None))
        out.append(res)
    return out


def _failed_scenario(sc, e: Exception, target: Path, seconds: float) -> dict:
    """What a reproduce writes for a scenario that raised (a bug): its metrics.json says so, its
    report section says so first, the manifest records it as "failed", and the command exits 1."""
    from ..report.writer import write_json

    why = f"internal error, a bug in pkmlab: {type(e).__name__}: {e}"
    metrics = {"scenario": sc.name, "result": "failed", "error": why, "controllers": {}}
    write_json(metrics, target / "metrics.json")
    section = (f"## {sc.name}\n\n> **{sc.name} failed**: {why}. Its results are lost; the other scenarios' are "
               "complete. Please report it (PKMLAB_DEBUG=1 shows the traceback).\n")
    return {"name": sc.name, "seconds": seconds, "code": "failed", "unfinished": {sc.name: why}, "seed": sc.protocol.seed,
            "toml": sc.to_toml(), "faults": False, "metrics": metrics, "section": section, "figures": {}, "problems": []}


def combined_body(results: list[dict], head: str = "") -> str:
    """The sections of a combined report (reproduce): ``head`` (the prediction table), the paper's
    scenarios, those with injected faults under a heading of their own, then the rigid twins under
    theirs (their headings one level down)."""
    from ..studies.pipeline import RIGID_SUFFIX

    def linked(r):  # the section's figure links, relative to the combined report
        return r["section"].replace("](figures/", f"]({r['name']}/figures/")

    def demoted(r):
        sec = linked(r)
        return "#" + sec if sec.startswith("## ") else sec

    twins = [r for r in results if r["name"].endswith(RIGID_SUFFIX)]
    faults = [r for r in results if r.get("faults") and r not in twins]
    main = [r for r in results if r not in twins and r not in faults]
    parts = ([head] if head else []) + [linked(r) for r in main]
    for heading, group in ((FAULTS_HEADING, faults), (RIGID_HEADING, twins)):
        if group:
            parts.append(heading)
            parts += [demoted(r) for r in group]
    return "\n\n".join(parts)


def prediction_section(results: list[dict], folder=None) -> str:
    """The prediction table of Tables III-V (analysis/prediction.py) from reproduce's results: the
    paper's scenarios (elastic by default) and their rigid twins, and the calibrated robots' modes
    figures written into ``folder`` (None: no figures); "" without those scenarios."""
    from ..analysis import prediction as PR
    from ..studies.pipeline import RIGID_SUFFIX

    by = {r["name"]: r["metrics"]["controllers"] for r in results}
    if not all(n in by and n + RIGID_SUFFIX in by for n in PR.PAPER_SCENARIOS):
        return ""
    elastic = {n: by[n] for n in PR.PAPER_SCENARIOS}
    rigid = {n: by[n + RIGID_SUFFIX] for n in PR.PAPER_SCENARIOS}
    rows, comps = PR.prediction_rows(elastic, rigid), PR.comparisons(elastic, rigid)
    verdicts = []
    m100 = next((r["metrics"] for r in results if r["name"] == "r4-100g"), None)
    paper = (m100 or {}).get("paper") or {}
    if "dual_space_ff" in (m100 or {}).get("controllers", {}) and "torque_limit_nm" in paper:
        from ..report.notes import verdict_100g

        z, g, g_paper = m100["reference"]["z_range_m"], m100["peak_acceleration_g"], paper["peak_acceleration_g"]
        verdicts.append("The 100 G run (r4-100g, elastic robot), " + verdict_100g(
            m100["controllers"]["dual_space_ff"], g, paper["torque_limit_nm"], 0.5 * (z[1] - z[0]), g_paper,
            g == g_paper))
    return PR.summary_paragraph(rows, comps, tuple(verdicts)) + "\n" + PR.markdown(
        rows, comps, PR.transmissions_text(), None if folder is None else PR.modes_figures(folder))


def calibration_section(folder) -> str:
    """The stored calibrations (report/inference.py), shown only when reproduce runs the default robots."""
    from ..report.inference import calibration_section as section

    return section(folder)


def evidence_section(results: list[dict]) -> str:
    """The paper's evidence item by item (``src/pkmlab/data/evidence/*.toml``, analysis/evidence.py)
    on reproduce's runs of the default robots, training and held-out items marked; "" when no run
    of an evidence file's scenarios is among ``results``."""
    from ..analysis.evidence import evidence_table_markdown, load_evidence, score

    docs = {r["name"]: r["metrics"] for r in results}
    parts = []
    for robot, title in (("r4", "R4"), ("par2", "PAR2")):
        ev = load_evidence(robot)
        if not {it.scenario for it in ev.items} & docs.keys():
            continue
        parts.append(f"### {title}\n\n" + evidence_table_markdown(score(ev, docs)))
    if not parts:
        return ""
    return ("## The paper's evidence, item by item (the default robots)\n\n"
            "Each item cites the paper; the training items are those a calibration may fit, the held-out "
            "ones are predictions (issue 17's split: R4 trains on Table IV and the two best K_ffc, PAR2 on "
            "the PD rows).\n\n" + "\n".join(parts))


def _run_scenarios(scenarios: list, out_dir: Path, force: bool, combined: bool, yes: bool = False,
                   workers: int = 1, extra: dict | None = None, cached: bool | None = None) -> list[dict]:
    """Run the scenarios into a staged out_dir (nothing is left half-written; see rundir), over
    ``workers`` processes (which die with this one), with one progress bar ticking as each
    closed-loop run starts; then the manifest."""
    import multiprocessing
    import queue as queue_mod
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing.managers import SyncManager

    from .. import _process
    from ..studies import pipeline as P
    from ..report import rundir
    from ..report.paper_sections import HEADER

    builts = [P.build(s) for s in scenarios]  # every value checked before anything is created
    imported = rundir.module_records(scenarios)  # the user modules, hashed as loaded (before the run)
    for b in builts:
        P.check_size(b, yes)
    total = sum(P.estimate(b)["closed_loop_runs"] for b in builts)
    started_at = time.time()
    from .._kernel_cache import kernels_cached

    cached_at_start = combined and (kernels_cached() if cached is None else cached)  # for reproduce's measured.json
    if combined:  # a first line at once, in a log too (where the bar is not drawn)
        err.print(f"{len(scenarios)} scenarios, about {total} closed-loop runs, over "
                  f"{_plural(min(workers, len(scenarios)), 'process')}"
                  + ("" if cached_at_start else "; the first runs compile the numerical kernels (about a minute, "
                     "cached afterwards)"), highlight=False)
    with _process.terminate_on_sigterm(), rundir.staged_run_dir(out_dir, force) as tmp, _progress() as bar:
        task = bar.add_task(_start_label(), total=total)
        started = {s.name: 0 for s in scenarios}

        t_start = {}
        done = []

        def on_message(name, label):
            if label is None:  # the scenario finished: its last run is done
                bar.advance(task)
                if combined:  # one line per scenario: visible in a log too, where the bar is not drawn
                    done.append(name)
                    t = bar.tasks[0]
                    spent = time.time() - started_at
                    left = spent * max(t.total - t.completed, 0) / t.completed if t.completed else math.nan
                    err.print(f"[{len(done)}/{len(scenarios)}] {name} done in "
                              f"{time.time() - t_start.get(name, started_at):.1f} s"
                              + (f" (about {P._duration(left)} left)" if len(done) < len(scenarios) and left >= 1.0
                                 else ""), highlight=False)
                return
            t_start.setdefault(name, time.time())
            fraction = getattr(label, "fraction", None)
            if fraction is not None:  # within a run (a Python-loop controller): not a new run
                bar.update(task, description=f"{name}: {label} {100 * fraction:.0f} %")
                return
            if name not in started:  # a related scenario run inside a group (r4-30g's r4-20g-payload)
                started[name] = 0
                bar.update(task, total=bar.tasks[0].total + 1)
            if started[name]:
                bar.advance(task)
            started[name] += 1
            t = bar.tasks[0]
            if t.completed >= t.total:  # a search took more runs than estimated
                bar.update(task, total=t.total + 1)
            bar.update(task, description=f"{name}: {label}")

        plan = _groups(scenarios) if workers > 1 and len(scenarios) > 1 else [scenarios]
        if len(plan) == 1:
            class _Direct:
                def put(self, msg):
                    on_message(*msg)

            results = _run_group(plan[0], tmp, combined, yes, _Direct(), extra)
        else:
            ctx = multiprocessing.get_context("fork" if "fork" in multiprocessing.get_all_start_methods() else "spawn")
            manager = SyncManager(ctx=ctx)
            manager.start(_process.die_with_parent)
            # one task per group, longest first, to as many processes as asked: a process that ends its
            # group takes the next one (the load balances itself, whatever the estimates' errors)
            pool = ProcessPoolExecutor(min(workers, len(plan)), mp_context=ctx, initializer=_process.pool_initializer)
            try:
                q = manager.Queue()
                futures = [pool.submit(_run_group, group, tmp, combined, yes, q) for group in plan]
                while not all(f.done() for f in futures):
                    try:
                        on_message(*q.get(timeout=0.1))
                    except queue_mod.Empty:
                        pass
                while not q.empty():
                    on_message(*q.get())
                results = [r for f in futures for r in f.result()]  # raises a worker's error here
            except BaseException:
                _process.shutdown_pool(pool)
                raise
            finally:
                pool.shutdown(wait=True, cancel_futures=True)
                manager.shutdown()
            order = [s.name for s in scenarios]
            results.sort(key=lambda r: order.index(r["name"]))
        bar.update(task, description="done", completed=bar.tasks[0].total)
        if combined:  # the scenarios' folders are written: what follows may fail without losing them
            from ..report import measured  # the README's figures (docs/measured/, README's generated blocks)
            from ..report.writer import guarded, problem_lines

            problems: list[dict] = []
            head = guarded(problems, "prediction table", lambda: prediction_section(results, tmp)) or ""
            evidence = guarded(problems, "evidence table", lambda: evidence_section(results)) or ""
            calib = guarded(problems, "calibration section", lambda: calibration_section(tmp)) or ""
            head = "\n".join(x for x in (head, evidence, calib) if x)
            from ..report import html as H

            renderer = guarded(problems, "report.html", H.check_renderer)
            text = HEADER + "\n" + "\n".join(problem_lines(problems)) + "\n" + combined_body(results, head) + "\n"
            (tmp / "report.md").write_text(text)
            if renderer:  # one page for every scenario: plotly.js once (the sub-folders have none)
                guarded(problems, "report.html", lambda: H.write_html(
                    tmp, text, [(r["section"], r.get("plots") or []) for r in results], "pkmlab: reproduce"))
            guarded(problems, "measured.json", lambda: measured.write(tmp, results, time.time() - started_at,
                                                                      cached_at_start))
            for p in problems:
                err.print(f"warning: {p['what']} not written ({escape(p['error'])}); the scenarios' results are written",
                          highlight=False)
        toml = "\n".join(f"# ---- {r['name']} ----\n{r['toml']}" for r in results) if combined else results[0]["toml"]
        rundir.write_manifest(tmp, scenario_toml=toml, seed=results[0]["seed"] if len(results) == 1 else
                              {r["name"]: r["seed"] for r in results}, command=list(sys.argv), started=started_at,
                              ended=time.time(), extra={"result": {r["name"]: r["code"] for r in results}},
                              imports=imported)
    return results


FAULTS_HEADING = ("## Faults and the safety supervisor (beyond the paper)\n\n"
                  "Every run goes through the safety supervisor (`[supervisor]`: torque clip, joint, velocity, "
                  "workspace and tracking limits, non-finite values, stale encoders). These scenarios inject "
                  "faults into the simulated robot (`[[plant.faults]]`) to show what it does.\n")


RIGID_HEADING = ("## The same scenarios on the rigid robot\n\n"
                 "The paper's scenarios with `plant.model=\"rigid\"` and the same gains: the rigid column of the "
                 "prediction table above. Their folders hold the signals, metrics and report without figures: "
                 "`pkmlab run NAME --set 'plant.model=\"rigid\"' --set 'plant.params={}'` draws them.\n")
