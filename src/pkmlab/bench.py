"""`pkmlab bench`: how fast the numerical core runs on this machine.

Measured (each a median over repeats, with its spread, since shared machines are noisy):

  closed_loop         one compiled closed-loop run per scenario, everything included (plant RK4
                      sub-steps, encoders, observer, controller, drives, logging into the Log):
                      control periods per second and the real-time factor (simulated / wall time)
  controller_step_us  one period of each controller called from Python as a real-time loop would,
                      observer (or FK + differentiation) included: p50 and p99 over many calls
  batch               runs with different parameters over all cores (a process pool, as
                      `pkmlab sweep --backend local`) against the same runs one after another:
                      robot control steps per second and the speed-up
  reproduce_s         `pkmlab reproduce` in a fresh process: cold (empty numba cache, so every
                      kernel compiles) and warm (cache filled)
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

LOOP_SCENARIOS = {
    "par2-20g": ("par2-20g", "dual_mode"),
    "r4-30g": ("r4-30g", "dual_space_adaptive"),
    "r4-100g": ("r4-100g", "dual_space_ff"),
    "delta-adept": ("delta-adept", "dual_space_adaptive"),
}


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def bench_closed_loop(repeats: int = 5, scenarios=None) -> dict:
    from .experiments.runs import experiment

    out = {}
    for label, (scenario, ctrl) in LOOP_SCENARIOS.items():
        if scenarios is not None and label not in scenarios:
            continue
        exp = experiment(scenario, {})
        _, ref = exp.reference()
        exp.run_one(ctrl, ref)  # warm-up (loads the compiled kernels)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            log = exp.run_one(ctrl, ref)
            times.append(time.perf_counter() - t0)
        n = log.n_steps
        sps = [n / t for t in times]
        sim_time = n * exp.Ts
        out[label] = {
            "controller": ctrl, "control_periods": n, "Ts_s": exp.Ts, "substeps": exp.substeps,
            "steps_per_s": float(np.median(sps)), "steps_per_s_spread": _stats(sps),
            "us_per_step": float(np.median(times) / n * 1e6),
            "realtime_factor": float(sim_time / np.median(times)),
            "realtime_factor_spread": _stats([sim_time / t for t in times]),
        }
    return out


def bench_controller_step(calls: int = 20000, repeats: int = 3) -> dict:  # noqa: C901 - one loop per case
    """p50/p99 of observer.update + controller.step from Python, per controller [us]."""
    from .experiments import delta_family as D
    from .experiments.par2_20g import Par2Experiment
    from .simulation.closed_loop import RefSample

    out = {}
    cases = []
    exp = D.r4_30g()
    _, ref = exp.reference()
    for name in ("dual_space_ff", "dual_space_adaptive", "pd"):
        cases.append((f"r4/{name}", exp, ref, name))
    pexp = Par2Experiment()
    _, pref = pexp.reference()
    for name in ("pd", "dual_mode"):
        cases.append((f"par2/{name}", pexp, pref, name))
    for label, e, r, name in cases:
        ctrl = e.controller(name)
        obs = e.observer()
        plant = e.plant()
        plant.reset(r.q[0], r.qd[0])
        ctrl.reset()
        q = plant.measure().copy()
        obs.reset(q)
        m = min(len(r), 4000)
        refs = [RefSample(r.x[k], r.xd[k], r.xdd[k], r.q[k], r.qd[k], r.qdd[k]) for k in range(m)]
        qs = [r.q[k].copy() for k in range(m)]
        samples = []
        for rep in range(repeats + 1):
            ts = np.empty(calls)
            for i in range(calls):
                k = i % m
                t0 = time.perf_counter_ns()
                est = obs.update(qs[k])
                ctrl.step(qs[k], est, refs[k])
                ts[i] = time.perf_counter_ns() - t0
            if rep:  # the first pass warms up
                samples.append(ts / 1000.0)
        p50 = [float(np.percentile(s, 50)) for s in samples]
        p99 = [float(np.percentile(s, 99)) for s in samples]
        out[label] = {"p50": float(np.median(p50)), "p99": float(np.median(p99)),
                      "p50_spread": _stats(p50), "p99_spread": _stats(p99), "calls": calls * repeats}
    return out


def _batch_run(point):
    from .experiments.runs import run_point

    rows = run_point("r4-30g", point, controllers=("dual_space_adaptive",))
    return sum(r["n_steps"] for r in rows)


def _warm(_):
    return _batch_run({"payload_kg": 0.0, "n_cycles": 1})


def bench_batch(batch_size: int = 16, workers: int | None = None, repeats: int = 3) -> dict:
    """Runs of r4-30g (adaptive) at batch_size payloads: one after another vs over a process pool."""
    workers = workers or os.cpu_count() or 1
    points = [{"payload_kg": float(p)} for p in np.linspace(0.0, 0.4, batch_size)]
    _batch_run(points[0])
    serial, parallel = [], []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(_warm, range(workers)))  # each worker loads the kernels once
        for _ in range(repeats):
            t0 = time.perf_counter()
            steps = sum(_batch_run(p) for p in points)
            serial.append(steps / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            steps = sum(pool.map(_batch_run, points))
            parallel.append(steps / (time.perf_counter() - t0))
    return {
        "scenario": "r4-30g", "controller": "dual_space_adaptive", "batch_size": batch_size, "workers": workers,
        "robot_steps_per_s": float(np.median(parallel)), "robot_steps_per_s_spread": _stats(parallel),
        "single_run_steps_per_s": float(np.median(serial)), "single_run_steps_per_s_spread": _stats(serial),
        "speedup": float(np.median(parallel) / np.median(serial)),
    }


def bench_reproduce(warm_repeats: int = 2) -> dict:
    """`pkmlab reproduce` in fresh processes with a private numba cache: cold, then warm."""
    with tempfile.TemporaryDirectory(prefix="pkmlab-bench-") as tmp:
        env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / "numba-cache"))

        def once(i):
            out = Path(tmp) / f"out{i}"
            t0 = time.perf_counter()
            subprocess.run([sys.executable, "-m", "pkmlab.cli", "reproduce", "--out", str(out)], env=env, check=True,
                           stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
            return time.perf_counter() - t0

        cold = once(0)
        warm = [once(i + 1) for i in range(warm_repeats)]
    return {"cold": cold, "warm": float(np.median(warm)), "warm_spread": _stats(warm)}


def run_bench(parts=("closed_loop", "controller_step", "batch", "reproduce"), progress=None) -> dict:
    tick = progress or (lambda label: None)
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    if "closed_loop" in parts:
        tick("closed loop")
        res["closed_loop"] = bench_closed_loop()
    if "controller_step" in parts:
        tick("controller step")
        res["controller_step_us"] = bench_controller_step()
    if "batch" in parts:
        tick("batch")
        res["batch"] = bench_batch()
    if "reproduce" in parts:
        tick("reproduce (cold, then warm)")
        res["reproduce_s"] = bench_reproduce()
    return res


def write_json(res: dict, path: Path) -> None:
    Path(path).write_text(json.dumps(res, indent=2) + "\n")
