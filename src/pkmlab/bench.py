"""`pkmlab bench`: how fast the numerical core runs on this machine.

Measured (each a median over repeats, with its spread, since shared machines are noisy):

  closed_loop         one compiled closed-loop run per scenario, everything included (plant RK4
                      sub-steps, encoders, observer, controller, drives, logging into the Log):
                      control periods per second and the real-time factor (simulated / wall time)
  controller_step_us  one period of each controller called from Python as a real-time loop would,
                      observer (or FK + differentiation) included: p50 and p99 over many calls
  realtime_step_us    one real-time period (observer + controller + supervisor + the log row) as the
                      compiled step and as ControlLoop's Python calls, alternately: p50, p99, ratio
  target_period_us    the virtual target's own work per period (realtime/target_server.py): a COMMAND
                      received, parsed and applied, the plant stepped, its STATE built and sent, with
                      the compiled period and the Python path alternately: p50, p99, and the part of
                      it in the socket calls (recvfrom_into, the readiness checks, sendto)
  batch               runs with different parameters over all cores (a process pool, as
                      `pkmlab sweep --backend local`) against the same runs one after another:
                      robot control steps per second and the speed-up
  identification      `pkmlab identify dynamics`'s work on a 10 s, 10 kHz R4 log: read, filter and
                      regressor, estimate, total [s]
  reproduce_s         `pkmlab reproduce` in a fresh process: cold (empty numba cache, so every
                      kernel compiles) and warm (cache filled)
  mujoco              the same scenario (r4-30g's adaptive) on pkmlab's plant and on the MuJoCo plant
                      (plant/mujoco_plant.py), per 10 kHz period: the plant's step alone (the same
                      commands replayed, p50 and p99) and the whole closed loop (pkmlab's compiled,
                      MuJoCo's in the Python loop)
"""

from __future__ import annotations

import functools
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
    "par2-20g": ("par2-20g", "dual_mode", "rigid", 4),
    "par2-20g-elastic": ("par2-20g", "dual_mode", "elastic", 4),
    "r4-30g": ("r4-30g", "dual_space_adaptive", "rigid", 4),
    "r4-30g/2-substeps": ("r4-30g", "dual_space_adaptive", "rigid", 2),
    "r4-30g/1-substep": ("r4-30g", "dual_space_adaptive", "rigid", 1),
    "r4-30g-elastic": ("r4-30g", "dual_space_adaptive", "elastic", 4),
    "r4-30g-elastic/2-substeps": ("r4-30g", "dual_space_adaptive", "elastic", 2),
    "r4-30g-elastic/default": ("r4-30g", "dual_space_adaptive", "elastic", 3),
    "r4-100g": ("r4-100g", "dual_space_ff", "rigid", 4),
    "delta-adept": ("delta-adept", "dual_space_adaptive", "rigid", 4),
}
"""label -> (scenario, controller, plant model, RK4 sub-steps). The plant is set whatever the scenario
file says, so that a label times the same work in every pkmlab (``--baseline``): the rigid labels are
the rigid plant at 4 sub-steps, as the scenarios had it before the elastic plants; the elastic ones
take the scenario's [plant.params] when it is elastic, the transmission's chosen parts otherwise.
The 2- and 1-sub-step labels show what a lower sub-step count would cost. Every label but
"/default" runs the robot before issue 17's fit (the same work as before it); "r4-30g-elastic/default" the
default robot since (f_1 = 69.4 Hz at 3 sub-steps, the motors' friction and cogging, the passive joints'
friction)."""


def _stats(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": float(np.median(v)), "min": float(v.min()), "max": float(v.max()), "n": int(v.size)}


def _plant_variant(sc, model: str, substeps: int, default: bool = False):
    """The scenario with its plant's model and sub-steps set (a rigid plant takes no [plant.params]), on
    the robot before issue 17's fit (``analysis.inference``'s variants) so that a label times the same
    work in every pkmlab; ``default``: on the default robot instead (its fitted friction and cogging)."""
    from .analysis.inference import before_issue_17
    from .scenarios.schema import Scenario

    before = None if default else before_issue_17(sc.name)
    if before is not None:
        sc = sc.override(before)
    d = sc.to_dict()
    plant = d["plant"]
    if plant.get("model", "rigid") != model:
        plant["model"] = model
        plant.pop("params", None)
    plant["substeps"] = substeps
    return Scenario.from_dict(d, sc.where, sc.folder)


def bench_closed_loop(repeats: int = 5, scenarios=None) -> dict:
    """One controller's closed loop of each LOOP_SCENARIOS label, through the pipeline
    (``pipeline.closed_loop``: the plant, observer and controller built from the scenario, then the
    compiled loop)."""
    from .studies.pipeline import build, closed_loop
    from .studies.runs import scenario_of
    from .scenarios.schema import load

    out = {}
    for label, (scenario, ctrl, model, substeps) in LOOP_SCENARIOS.items():
        if scenarios is not None and label not in scenarios:
            continue
        b = build(scenario_of(_plant_variant(load(scenario), model, substeps, label.endswith("/default"))))
        rc = next(c for c in b.resolved.controllers if c.name == ctrl)
        b.reference()
        closed_loop(b, rc)  # warm-up (loads the compiled kernels)
        times = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            log = closed_loop(b, rc)
            times.append(time.perf_counter() - t0)
        n = log.n_steps
        sps = [n / t for t in times]
        sim_time = n * b.Ts
        out[label] = {
            "controller": ctrl, "plant": model, "control_periods": n, "Ts_s": b.Ts, "substeps": substeps,
            "result": log.result,
            "steps_per_s": float(np.median(sps)), "steps_per_s_spread": _stats(sps),
            "us_per_step": float(np.median(times) / n * 1e6),
            "realtime_factor": float(sim_time / np.median(times)),
            "realtime_factor_spread": _stats([sim_time / t for t in times]),
        }
    return out


def bench_controller_step(calls: int = 20000, repeats: int = 3) -> dict:  # noqa: C901 - one loop per case
    """p50/p99 of observer.update + controller.step from Python, per controller [us]."""
    from .studies.pipeline import build, make_controller, make_observer, make_plant
    from .studies.runs import scenario_of
    from .simulation.closed_loop import RefSample

    out = {}
    cases = []
    for robot, scenario, names in (("r4", "r4-30g", ("dual_space_ff_retuned", "dual_space_adaptive", "pd")),
                                   ("par2", "par2-20g", ("pd", "dual_mode"))):
        b = build(scenario_of(scenario))
        for name in names:
            rc = next(c for c in b.resolved.controllers if c.name == name)
            cases.append((f"{robot}/{rc.kind.kind}", b, rc))
    for label, b, rc in cases:
        r = b.reference()
        ctrl = make_controller(b, rc)
        obs = make_observer(b, rc)
        plant = make_plant(b)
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


REALTIME_STEP_CASES = (("r4/dual_space_adaptive", "r4-30g", "dual_space_adaptive"),
                       ("par2/dual_mode", "par2-20g", "dual_mode"))
"""label -> (scenario, controller) of ``bench_realtime_step``: issue 18's two step targets."""


def bench_realtime_step(periods: int = 4000, repeats: int = 3) -> dict:
    """One ControlLoop period of observer + controller + supervisor + the ring-log row, from Python, per
    case of REALTIME_STEP_CASES [us]: the compiled step (``realtime.step.CompiledStep``, one call) and,
    measured alternately in the same run, the Python calls ControlLoop makes without it
    (``realtime.step.period_times``). The encoder readings are a closed-loop run's, replayed along its
    reference; p50 / p99 of each, and their ratio."""
    from .realtime.step import period_times
    from .simulation.closed_loop import default_supervisor, simulate
    from .studies.pipeline import build, make_controller, make_observer, make_plant
    from .studies.runs import scenario_of

    out = {}
    for label, scenario, name in REALTIME_STEP_CASES:
        b = build(scenario_of(scenario))
        rc = next(c for c in b.resolved.controllers if c.name == name)
        r = b.reference()
        plant, obs, ctrl = make_plant(b), make_observer(b, rc), make_controller(b, rc)
        sup = default_supervisor(plant)
        readings = simulate(plant, obs, ctrl, r, supervisor=sup).q_meas
        res = {"python": [], "compiled": []}
        m = 0
        for _ in range(repeats):
            for key in ("python", "compiled"):
                ts, _ = period_times(obs, ctrl, sup, r, periods, compiled=key == "compiled", readings=readings)
                ts = ts * 1e6
                m = ts.size
                res[key].append((float(np.percentile(ts, 50)), float(np.percentile(ts, 99))))
        row = {"periods": m * repeats}
        for key, v in res.items():
            p50, p99 = [x[0] for x in v], [x[1] for x in v]
            row[key] = {"p50": float(np.median(p50)), "p99": float(np.median(p99)), "p99_spread": _stats(p99)}
        row["ratio_p50"] = row["python"]["p50"] / row["compiled"]["p50"]
        out[label] = row
    return out


TARGET_PERIOD_CASES = (("r4-30g", "r4-30g"), ("par2-20g", "par2-20g"))
"""label -> scenario of ``bench_target_period``: the scenarios' default plants (elastic), R4 at 10 kHz and
PAR2 at 2 kHz."""


def bench_target_period(periods: int = 3000, repeats: int = 3, realtime: bool = True) -> dict:
    """The virtual target's own work per period [us], per case of TARGET_PERIOD_CASES: from the start of
    the drain that finds the period's COMMAND to its STATE sent (``TargetServer._drain`` then ``_tick``,
    their own steps: the readiness check, ``recvfrom_into``, ``_handle``, the check that ends the drain,
    ``_tick``), the waiting before excluded. A client socket of this process sends a COMMAND (the
    drives' holding torque) each period and the server handles it at once, not on a real-time grid;
    the compiled period (``compiled=True``) and the Python path alternately, one session each pass, on
    the same plant. p50 / p99 of the whole ("work"), of its socket calls ("socket": the two readiness
    checks, recvfrom_into and sendto) and of the rest ("own": parse, session logic, plant, STATE).
    ``realtime``: SCHED_FIFO and one CPU, as ``pkmlab target serve`` asks (``report()["scheduling"]``), so
    that a time-sharing neighbour's 4 ms tick does not land in the percentiles; what was obtained is
    in each row's "scheduling"."""
    import select
    import socket

    from .realtime import protocol as P
    from .realtime.loop import DEFAULT_PRIORITY, _Scheduling
    from .realtime.target_server import TargetServer, scenario_plant

    out = {}
    for label, scenario in TARGET_PERIOD_CASES:
        plant, reset, _ = scenario_plant(scenario)
        servers = {key: TargetServer(plant, reset=reset, realtime=False, compiled=key == "compiled",
                                     watchdog_s=10.0) for key in ("python", "compiled")}
        hold = plant.true_state().tau.copy()

        def one_pass(srv):
            c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            c.connect(srv.address)
            sent = []

            def timed_send(data, send=srv._send):
                t0 = time.perf_counter_ns()
                send(data)
                sent.append(time.perf_counter_ns() - t0)

            srv._send = timed_send
            waiting, sock, view = srv._waiting, srv.sock, srv._view
            work, sock_ns = np.empty(periods), np.empty(periods)
            try:
                seq = 1
                c.send(P.encode_hello(seq, 0, time.monotonic(), srv.n))
                select.select([sock], [], [], 2.0)
                srv._drain(time.monotonic() + 1.0)
                srv._next = time.monotonic()
                for k in range(periods + 1):
                    seq += 1
                    c.send(P.encode_command(seq, srv.seq, time.monotonic(), hold))
                    select.select([sock], [], [], 2.0)
                    del sent[:]
                    t0 = time.perf_counter_ns()
                    waiting(0)
                    nbytes, addr = sock.recvfrom_into(view)
                    t1 = time.perf_counter_ns()
                    now = time.monotonic()
                    srv._handle(nbytes, addr, now)
                    t2 = time.perf_counter_ns()
                    waiting(0)
                    t3 = time.perf_counter_ns()
                    srv._rephase = None  # (the period grid: what _wait does)
                    srv._tick(now)
                    t4 = time.perf_counter_ns()
                    srv._next += srv.period
                    srv._n_arrivals = 0  # (no phase retune inside the timed periods)
                    while select.select([c], [], [], 0)[0]:
                        c.recv(4096)
                    if k:  # the first period starts the plant (and the grid): not a usual one
                        work[k - 1] = t4 - t0
                        sock_ns[k - 1] = (t1 - t0) + (t3 - t2) + sum(sent)
                assert srv.counters.commands_applied >= periods and srv.stats.send_errors == 0
                c.send(P.encode_bye(seq + 1, 0, time.monotonic()))
                select.select([sock], [], [], 2.0)
                srv._drain(time.monotonic() + 1.0)
            finally:
                del srv._send
                c.close()
            return work / 1e3, sock_ns / 1e3

        res = {"python": [], "compiled": []}
        cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
        sched = _Scheduling(realtime, min(cpus) if cpus else None, DEFAULT_PRIORITY)  # serve's CPU
        try:
            sched.__enter__()
            for rep in range(repeats + 1):
                for key, srv in servers.items():
                    w, sk = one_pass(srv)
                    if rep:  # the first pass warms up
                        res[key].append([float(np.percentile(v, q)) for v in (w, sk, w - sk) for q in (50, 99)])
        finally:
            scheduling = sched.report()
            sched.__exit__(None, None, None)
            for srv in servers.values():
                srv.close()
        row = {"periods": periods * repeats, "plant": type(plant).__name__, "period_s": float(plant.Ts),
               "scheduling": scheduling}
        for key, v in res.items():
            m = np.median(np.array(v), axis=0)
            row[key] = {part: {"p50": float(m[2 * i]), "p99": float(m[2 * i + 1])}
                        for i, part in enumerate(("work", "socket", "own"))}
        row["ratio_p50"] = row["python"]["work"]["p50"] / row["compiled"]["work"]["p50"]
        out[label] = row
    return out


def _batch_run(point, scenario: str = "r4-30g"):
    from .studies.runs import run_point

    rows = run_point(scenario, point, controllers=("dual_space_adaptive",))
    return sum(r["n_steps"] for r in rows)


def _warm(_, scenario: str = "r4-30g"):
    return _batch_run({"payload_kg": 0.0, "n_cycles": 1}, scenario)


def bench_batch(batch_size: int = 16, workers: int | None = None, repeats: int = 3, scenario: str = "r4-30g") -> dict:
    """Runs of ``scenario`` (its dual_space_adaptive) at batch_size payloads: one after another vs over a
    process pool. r4-30g by default (its derived K_ffc values are computed once per process, in the warm-up)."""
    workers = workers or os.cpu_count() or 1
    points = [{"payload_kg": float(p)} for p in np.linspace(0.0, 0.4, batch_size)]
    run = functools.partial(_batch_run, scenario=scenario)
    run(points[0])
    serial, parallel = [], []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        list(pool.map(functools.partial(_warm, scenario=scenario), range(workers)))  # each worker loads the kernels once
        for _ in range(repeats):
            t0 = time.perf_counter()
            steps = sum(run(p) for p in points)
            serial.append(steps / (time.perf_counter() - t0))
            t0 = time.perf_counter()
            steps = sum(pool.map(run, points))
            parallel.append(steps / (time.perf_counter() - t0))
    return {
        "scenario": scenario, "controller": "dual_space_adaptive", "batch_size": batch_size, "workers": workers,
        "robot_steps_per_s": float(np.median(parallel)), "robot_steps_per_s_spread": _stats(parallel),
        "single_run_steps_per_s": float(np.median(serial)), "single_run_steps_per_s_spread": _stats(serial),
        "speedup": float(np.median(parallel) / np.median(serial)),
    }


def bench_run_point(scenario: str = "r4-30g", repeats: int = 5) -> dict:
    """Whole runs as a sweep makes them (``runs.run_point``: build, every controller's closed loop,
    metrics) against the closed loops alone (``pipeline.closed_loop`` on an already built scenario),
    one after the other in this process, the scenario's derived gains fixed once. The ratio is the
    share of a sweep's time spent in the loops (issue 9's target: >= 0.85)."""
    from .studies.pipeline import build, closed_loop
    from .studies.runs import run_point, scenario_of

    sc = scenario_of(scenario)
    run_point(sc, {})  # kernels and caches warm
    whole, loops = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_point(sc, {})
        whole.append(time.perf_counter() - t0)
        b = build(sc)
        t0 = time.perf_counter()
        for rc in b.resolved.controllers:
            closed_loop(b, rc)
        loops.append(time.perf_counter() - t0)
    w, lp = float(np.median(whole)), float(np.median(loops))
    return {"scenario": scenario, "run_point_s": w, "loops_s": lp, "loop_share": lp / w,
            "run_point_s_spread": _stats(whole), "loops_s_spread": _stats(loops)}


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


_CLOSED_LOOP_JSON = ("import json, sys; from pkmlab.bench import bench_closed_loop; "
                     "print(json.dumps(bench_closed_loop(repeats=int(sys.argv[1]))))")


def _closed_loop_in(src: Path | None, repeats: int, env: dict) -> dict:
    """bench_closed_loop of the pkmlab at ``src`` (a folder holding the ``pkmlab`` package; None: this
    one), in a fresh process."""
    env = dict(env)
    if src is not None:
        env["PYTHONPATH"] = str(src)
    r = subprocess.run([sys.executable, "-c", _CLOSED_LOOP_JSON, str(repeats)], env=env, capture_output=True,
                       text=True, check=False)
    if r.returncode != 0:
        raise RuntimeError(f"the closed-loop benchmark of {src or 'this pkmlab'} failed: {r.stderr.strip()[-400:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def bench_compare(baseline, rounds: int = 3, repeats: int = 3) -> dict:
    """The closed loops of this pkmlab and of ``baseline`` (another pkmlab's source: a checkout, or its
    ``src`` folder), side by side: ``rounds`` alternating fresh processes each (this, baseline, this,
    ...), each the median of ``repeats`` runs; the medians over the rounds and their ratio
    (baseline / this: > 1 means this one is faster). Both sides warm their own kernel caches first."""
    base = Path(baseline)
    src = base / "src" if (base / "src" / "pkmlab").is_dir() else base
    if not (src / "pkmlab" / "bench.py").is_file():
        from .errors import ConfigError

        raise ConfigError(f"--baseline {baseline}: not a pkmlab source tree (no pkmlab/bench.py under it or its src/)")
    clean = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_CACHE_DIR", "PKMLAB_"))}
    here = Path(__file__).resolve().parent.parent
    sides = {"this": (here, dict(os.environ)), "baseline": (src, clean)}
    for s, env in sides.values():  # compile / load each side's kernels once
        _closed_loop_in(s, 1, env)
    runs = {k: [] for k in sides}
    for _ in range(rounds):
        for k, (s, env) in sides.items():
            runs[k].append(_closed_loop_in(s, repeats, env))
    out = {"baseline": str(src), "rounds": rounds, "repeats": repeats, "scenarios": {}}
    for label in runs["this"][0]:
        if label not in runs["baseline"][0]:
            continue
        this = [r[label]["us_per_step"] for r in runs["this"]]
        old = [r[label]["us_per_step"] for r in runs["baseline"]]
        out["scenarios"][label] = {"controller": runs["this"][0][label]["controller"],
                                   "us_per_step_this": float(np.median(this)), "us_per_step_baseline": float(np.median(old)),
                                   "this_spread": _stats(this), "baseline_spread": _stats(old),
                                   "ratio_baseline_over_this": float(np.median(old) / np.median(this))}
    return out


def bench_supervisor_soak(n_inputs: int = 1_000_000, n_joints: int = 4, seed: int = 2013) -> dict:
    """The supervisor's kernel over ``n_inputs`` random and adversarial periods (issue 10's soak): values
    over 9 decades with 1 % NaN / inf / +-1e308 in every input (half the periods with the joints,
    velocities and tracking inside the limits, the commands still wild), every check switched on. Counts the
    outputs outside the torque limit or non-finite (must be 0) and the non-finite inputs not caught in
    their period (must be 0); times the compiled kernel per period."""
    from .control.supervisor import SUP_OK, SupervisorLimits, supervise_rows

    rng = np.random.default_rng(seed)
    lim = SupervisorLimits(50.0, (-2.0, 2.0), torque_rate_limit=1e5, joint_velocity_limit=40.0,
                           tracking_error_limit=0.5, stale_samples=2, stale_motion=1e-3, brake="damping",
                           brake_damping=10.0)
    chunk = 100_000
    bad_out = missed = stops = 0
    seconds = 0.0
    for start in range(0, n_inputs, chunk):
        N = min(chunk, n_inputs - start)

        def wild():
            a = rng.normal(0.0, 1.0, (N, n_joints)) * 10.0 ** rng.integers(-4, 5, (N, n_joints))
            pick = rng.random((N, n_joints)) < 0.01
            a[pick] = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308], int(pick.sum()))
            return a

        q, qd, qr, tc = wild(), wild(), wild(), wild()
        calm = rng.random(N) < 0.5  # half the periods inside the limits, so that the clip and rate limit run
        q[calm] = rng.uniform(-1.5, 1.5, (int(calm.sum()), n_joints))
        qr[calm] = q[calm] + rng.normal(0.0, 0.01, q[calm].shape)
        qd[calm] = rng.normal(0.0, 5.0, q[calm].shape)
        codes = np.zeros(N, dtype=np.int64)
        tau = np.zeros((N, n_joints))
        supervise_rows(lim.vector(), 1e-4, q[:1], qd[:1], qr[:1], tc[:1], codes[:1], tau[:1])  # compile
        t0 = time.perf_counter()
        supervise_rows(lim.vector(), 1e-4, q, qd, qr, tc, codes, tau)
        seconds += time.perf_counter() - t0
        bad_out += int(np.sum(~np.all(np.isfinite(tau) & (np.abs(tau) <= lim.torque_limit), axis=1)))
        nonfinite = ~np.all(np.isfinite(q) & np.isfinite(qd) & np.isfinite(qr) & np.isfinite(tc), axis=1)
        missed += int(np.sum(nonfinite & (codes == SUP_OK)))
        stops += int(np.sum(codes != SUP_OK))
    return {"inputs": n_inputs, "joints": n_joints, "ns_per_period": 1e9 * seconds / n_inputs,
            "outputs_outside_limits": bad_out, "nonfinite_inputs_missed": missed, "stops": stops}


def _identification_log(folder: Path, seconds: float = 10.0) -> Path:
    """A ``seconds`` long R4 log at 10 kHz as a Parquet file in ``folder``: r4-30g's pick-and-place under the
    adaptive controller on the rigid plant (enough cycles), pkmlab's own columns, 0.3 N m torque noise."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from .studies import pipeline as P
    from .studies.identification import log_columns, rigid_scenario

    b = P.build(rigid_scenario("r4-30g", "dual_space_adaptive", seconds=seconds))
    log = P.closed_loop(b, b.resolved.controllers[0])
    path = folder / "r4-10s.parquet"
    pq.write_table(pa.table(log_columns(log, 0.3, n=int(round(seconds / b.Ts)))), path)
    return path


def bench_identification(repeats: int = 3, seconds: float = 10.0) -> dict:
    """`pkmlab identify dynamics`'s numerical work on a ``seconds`` long 10 kHz R4 log (issue 19: <= 10 s for
    10 s): reading the Parquet file and checking it against the robot, Gautier's parallel filter with the
    regressor at every sample (the base parameters included), the IDIM-WLS estimate. Median of
    ``repeats`` (the log is simulated once, not timed)."""
    from .identification import base_parameters, check_excitation, default_lags, idim_wls
    from .identification.data import default_filter, parallel_data_equation
    from .identification.logs import check_robot, read_log
    from .robots.delta_family import R4

    robot = R4().with_params(dry_friction=4.1213, dry_friction_velocity=0.05)
    with tempfile.TemporaryDirectory() as tmp:
        path = _identification_log(Path(tmp), seconds)
        parts = {"read_s": [], "filter_regressor_s": [], "estimate_s": [], "total_s": []}
        for _ in range(repeats):
            t0 = time.perf_counter()
            log = read_log(path)
            check_robot(robot, log, 127.0)
            t1 = time.perf_counter()
            f = dict(default_filter(log.rate_hz), torque_limit=127.0, drive_time_constant=2e-4)
            bp = base_parameters(robot)
            W, y, _ = parallel_data_equation(robot, log.t, log.q, log.tau, **f)
            t2 = time.perf_counter()
            Wb = bp.columns(W)
            check_excitation(Wb)
            est = idim_wls(Wb, y, bp.names, robot.n_joints, lags=default_lags(log.t, f))
            t3 = time.perf_counter()
            for k, v in zip(parts, (t1 - t0, t2 - t1, t3 - t2, t3 - t0)):
                parts[k].append(v)
    res = {k: float(np.median(v)) for k, v in parts.items()}
    return {"log": f"R4, {seconds:g} s at 10 kHz ({log.t.size} samples, Parquet)", "samples": int(log.t.size),
            "rows": est.rows, **res, "total_s_spread": _stats(parts["total_s"])}


def bench_mujoco_plant(scenario: str = "r4-30g", controller: str = "dual_space_adaptive", periods: int = 2000,
                       repeats: int = 3, loop: bool = True) -> dict:
    """Per control period [us], pkmlab's plant (the scenario's ``plant.model``) beside the MuJoCo plant
    (``plant.model = "mujoco"``, the same [plant.params]): each plant's ``step`` on the first ``periods``
    commands of pkmlab's closed loop (p50, p99 over ``repeats`` passes), and with ``loop`` the whole closed
    loop once each (pkmlab's compiled loop, the MuJoCo plant in the Python loop). The derived gains (a K_ffc
    sweep) are those of pkmlab's plant on both."""
    from .scenarios.schema import load
    from .studies.pipeline import build, closed_loop, make_plant
    from .studies.runs import scenario_of

    from .scenarios.schema import Scenario

    sc = scenario_of(load(scenario))  # the derived gains fixed on pkmlab's plant, then the same gains on MuJoCo
    b = build(sc)
    d = sc.to_dict()
    d["plant"]["model"] = "mujoco"
    bm = build(Scenario.from_dict(d, sc.where, sc.folder))
    rc = next(c for c in b.resolved.controllers if c.name == controller)
    b.reference()
    log = closed_loop(b, rc)  # the commands to replay (and the compiled kernels loaded)
    cmds = log.tau_cmd[:min(periods, log.n_steps - 1)]
    out = {"scenario": scenario, "controller": controller, "plant": sc.plant.model, "Ts_s": b.Ts,
           "periods": int(len(cmds))}
    for label, bb in (("pkmlab", b), ("mujoco", bm)):
        times = []
        for _ in range(repeats):
            plant = make_plant(bb)
            plant.reset(log.q_true[0], np.zeros(plant.n_joints))
            for u in cmds:
                t0 = time.perf_counter()
                plant.step(u)
                times.append(time.perf_counter() - t0)
        t = 1e6 * np.asarray(times)
        out[f"{label}_step_us"] = {"p50": float(np.percentile(t, 50)), "p99": float(np.percentile(t, 99))}
        if label == "mujoco":
            out["mujoco_steps_per_period"] = int(plant.steps)
    if loop:
        for label, bb in (("pkmlab", b), ("mujoco", bm)):
            bb.reference()
            t0 = time.perf_counter()
            lg = closed_loop(bb, next(c for c in bb.resolved.controllers if c.name == controller))
            out[f"{label}_loop_us_per_period"] = 1e6 * (time.perf_counter() - t0) / lg.n_steps
    out["step_ratio"] = out["mujoco_step_us"]["p50"] / out["pkmlab_step_us"]["p50"]
    return out


def run_bench(parts=("closed_loop", "controller_step", "batch", "reproduce"), progress=None, baseline=None) -> dict:
    tick = progress or (lambda label: None)
    res = {"machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0]}}
    if "closed_loop" in parts:
        tick("closed loop")
        res["closed_loop"] = bench_closed_loop()
    if "controller_step" in parts:
        tick("controller step")
        res["controller_step_us"] = bench_controller_step()
    if "realtime_step" in parts:
        tick("real-time step (compiled vs Python)")
        res["realtime_step_us"] = bench_realtime_step()
    if "target_period" in parts:
        tick("virtual target's period (compiled vs Python)")
        res["target_period_us"] = bench_target_period()
    if "batch" in parts:
        tick("batch")
        res["batch"] = bench_batch()
        tick("whole runs against their loops")
        res["run_point"] = bench_run_point()
    if "supervisor" in parts:
        tick("supervisor soak (10^6 inputs)")
        res["supervisor_soak"] = bench_supervisor_soak()
    if "identification" in parts:
        tick("identification of a 10 s, 10 kHz log")
        res["identification"] = bench_identification()
    if "mujoco" in parts:
        tick("the MuJoCo plant beside pkmlab's")
        res["mujoco"] = bench_mujoco_plant()
    if "reproduce" in parts:
        tick("reproduce (cold, then warm)")
        res["reproduce_s"] = bench_reproduce()
    if baseline is not None:
        tick(f"closed loop against {baseline}")
        res["compare"] = bench_compare(baseline)
    return res


def write_json(res: dict, path: Path) -> None:
    Path(path).write_text(json.dumps(res, indent=2) + "\n")
