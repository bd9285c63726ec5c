"""A scenario's controllers run against the virtual target (``pkmlab target run``): ``run_against_target``.

Each controller is rehearsed in simulation first (``_rehearse``: its compiled functions are loaded
before the real-time run), then runs in its own session through ``UdpHardware`` and
``ControlLoop``; the run folder is written like a simulation's, with the timing (execution time and
start jitter [us], achieved rate [Hz]), the link counters and the e-stop record in metrics.json,
and a report section on the real-time run (``_realtime_section``).
"""

from __future__ import annotations

import dataclasses
import math
import sys
import time
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from .address import parse_target, resolve_address
from .link import DEFAULT_WATCHDOG_S
from .target_server import load_scenario
from .udp_hardware import DEFAULT_CONNECT_TIMEOUT_S, TargetError, UdpHardware

# -- a scenario's controllers against the target ---------------------------------------------------

def _supervisor(b):
    """The scenario's supervisor: ``pipeline.make_supervisor`` where it exists, else the motors'
    torque limit and joint limits of +-pi."""
    from ..studies import pipeline as PL

    make = getattr(PL, "make_supervisor", None)
    if make is not None:
        return make(b)
    from ..control.supervisor import Supervisor, SupervisorLimits

    return Supervisor(SupervisorLimits(torque_limit=b.resolved.actuator.torque_limit,
                                       joint_limits=(-math.pi, math.pi)), b.model.n_joints, b.Ts)


def _rehearse(b, rc, ref, seconds: float) -> float:
    """Run controller ``rc`` once in simulation (SimulatedHardware on the scenario's plant, through
    ControlLoop, as fast as it goes) over the reference's first ``seconds``: every compiled
    function the real-time run calls is loaded now, not in the middle of it (a first call of a
    numba function costs milliseconds, a first mode switch of an adaptive controller too).
    Returns the time it took [s]."""
    from .loop import ControlLoop
    from .simulated import SimulatedHardware
    from ..trajectories.reference import Reference

    k = int(min(len(ref), max(2, round(seconds / b.Ts) + 1)))
    part = Reference(*(getattr(ref, f.name)[:k] for f in dataclasses.fields(Reference)))
    from ..studies import pipeline as PL

    plant = PL.make_plant(b)
    c0 = time.perf_counter()
    hw = SimulatedHardware(plant, q0=ref.q[0], qd0=ref.qd[0])
    ControlLoop(hw, PL.make_observer(b, rc), PL.make_controller(b, rc), _supervisor(b), part, period_s=1e-6,
                spin_s=0.0, realtime=False, overrun_policy="continue", stale_timeout_s=math.inf, hold_s=0.0).run()
    return time.perf_counter() - c0


STEP_TIMING_PERIODS = 1000
"""Periods of the reference's start the step is timed over before a run (``_check_step``)."""


def _check_step(b, rc, ref, period_given: bool) -> dict | None:
    """The measured time of controller ``rc``'s step at the run's period (``step.time_step``); ConfigError
    when its p99 takes more than ``STEP_SHARE`` of the period (the rest is the link's and the OS's). None
    when the blocks cannot be timed in simulation (a user's block that raises: the run reports it)."""
    from ..studies import pipeline as PL
    from .step import time_step

    try:
        t = time_step(PL.make_observer(b, rc), PL.make_controller(b, rc), _supervisor(b), ref, STEP_TIMING_PERIODS)
    except Exception:  # noqa: BLE001 - the run itself reports a block that fails
        return None
    return check_period_holds(t, b.Ts, rc.name, period_given)


def check_period_holds(t: dict, Ts: float, name: str, period_given: bool) -> dict:
    """``t`` (a ``step.time_step`` result) when its p99 fits in ``STEP_SHARE`` of the period Ts [s];
    ConfigError saying the measured step time and the shortest period otherwise."""
    from .step import STEP_SHARE

    if t["p99"] > STEP_SHARE * Ts:
        what = f"--period-ms {Ts * 1e3:g}" if period_given else f"the scenario's period (plant.Ts = {Ts:g} s)"
        raise ConfigError(f"{what}: {name}'s control step takes p99 {t['p99'] * 1e6:.1f} us on this machine "
                          f"({'compiled' if t['compiled'] else 'Python blocks'}, measured over {t['periods']} "
                          f"periods); a period must leave {100 * (1 - STEP_SHARE):.0f} % of itself to the link and "
                          f"the OS: at least {t['p99'] / STEP_SHARE * 1e3:.3g} ms")
    return t


def _realtime_section(runs: dict, figs: dict, target: str, watchdog_s: float) -> str:
    """report.md's section on the real-time run: timing, link, stops."""
    L = ["## Real-time run against the virtual target", "",
         f"The controllers ran in `pkmlab target run` against the target at udp://{target} (a separate process "
         f"stepping the plant in real time), one session each; controller-side watchdog {watchdog_s * 1e3:g} ms. "
         "Execution time: the controller's work per period (read, observer, controller, supervisor, write).", "",
         "| | " + " | ".join(runs) + " |", "|---" * (len(runs) + 1) + "|"]

    def row(label, f):
        L.append(f"| {label} | " + " | ".join(f(r) for r in runs.values()) + " |")

    us = lambda v: "-" if v is None else f"{v * 1e6:.1f}"  # noqa: E731
    row("result", lambda r: r["result"])
    row("achieved rate [Hz]", lambda r: "-" if r["timing"]["achieved_rate_hz"] is None else
        f"{r['timing']['achieved_rate_hz']:.1f}")
    row("periods run", lambda r: str(r["timing"]["periods_run"]))
    row("execution p50 / p99 / p99.9 / max [us]", lambda r: " / ".join(
        us(r["timing"]["exec_time_s"][k]) for k in ("p50", "p99", "p99_9", "max")))
    row("start jitter p99 / max [us]", lambda r: " / ".join(us(r["timing"]["start_jitter_s"][k]) for k in ("p99", "max")))
    row("overruns (longest run)", lambda r: f"{r['timing']['overruns']} ({r['timing']['max_consecutive_overruns']})")
    row("stale samples", lambda r: str(r["timing"]["stale_samples"]))
    row("STATE received / accepted", lambda r: f"{r['link']['received']} / {r['link']['accepted']}")
    row("malformed / duplicate / reordered / missing / late",
        lambda r: " / ".join(str(r["link"][k]) for k in ("malformed_total", "duplicate", "reordered", "missing", "late")))
    row("COMMAND-to-STATE latency p50 / p99 [us]", lambda r: " / ".join(
        f"{r['link']['latency_us'][k]:.0f}" for k in ("p50", "p99")) if "latency_us" in r["link"] else "-")
    row("scheduling", lambda r: f"{r['scheduling'].get('policy')} on CPUs {r['scheduling'].get('cpus')}")
    L.append("")
    for name, r in runs.items():
        if r["estop"] is not None:
            lost = r.get("link_lost")
            why = f" {lost[:1].upper()}{lost[1:]}." if lost else ""  # "Link lost: ..."
            L.append(f"> **{name}: emergency stop** at t = {r['estop']['time_s']:.4f} s: {r['estop']['cause']}.{why}\n")
        for note in r["scheduling"].get("notes", []):
            L.append(f"- {name}: {note}")
    L.append("")
    for name, path in figs.items():
        L.append(f"![execution time, {name}]({path})\n")
    return "\n".join(L)


def _only(sc, name: str):
    """The (frozen) scenario with only its controller ``name`` (and the comparison's columns and
    ratios that name no other one)."""
    from ..scenarios import Scenario

    d = sc.to_dict()
    names = [c["name"] for c in d["controllers"]]
    if name not in names:
        raise ConfigError(f"--controller {name!r}: expected one of the scenario's controllers ({', '.join(names)})")
    d["controllers"] = [c for c in d["controllers"] if c["name"] == name]
    cmp = d.get("comparison") or {}
    if "columns" in cmp:
        cmp["columns"] = {k: v for k, v in cmp["columns"].items() if k == name}
    if "ratios" in cmp:
        cmp["ratios"] = [r for r in cmp["ratios"] if all(str(r[k]).split(".")[0] in (name, "paper")
                                                         for k in ("num", "den"))]
    return Scenario.from_dict(d, f"{sc.where} (controller {name} only)", sc.folder)


def run_against_target(scenario, target, out_dir, *, sets=None, controller: str | None = None, force: bool = False,
                       period_s: float | None = None, watchdog_s: float = DEFAULT_WATCHDOG_S,
                       overrun_policy: str = "stop", max_consecutive_overruns: int = 3, realtime: bool = True,
                       cpu: int | None = None, spin_s: float | None = None,
                       connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                       start_tolerance_rad: float = 1e-3, rehearse_s: float | None = None,
                       progress: Callable | None = None, notice: Callable[[str], None] | None = None,
                       command: list[str] | None = None) -> dict:
    """Run the controllers of ``scenario`` (a built-in name, a TOML file or a Scenario; ``sets``
    --set assignments; ``controller``: only that one) against the virtual target at ``target``
    ("HOST:PORT" or (host, port)), each in its own session, through ``UdpHardware`` and
    ``ControlLoop``, and write the run folder ``out_dir`` (staged: it appears complete or not at
    all) like a simulation's -- signals, figures, metrics.json, report.md, manifest.json -- with,
    per controller, the timing statistics, the link counters and the e-stop record in
    metrics.json (``controllers.<name>.realtime`` and the top-level ``realtime``), the
    execution-time histograms in figures/, and a report section on the real-time run.

    ``period_s`` sets the scenario's plant.Ts (the target must serve the same period: checked).
    ``watchdog_s``: no valid STATE for this long stops the loop (its stale-sample watchdog) and
    e-stops the target. ``rehearse_s``: before connecting, each controller runs this long in
    simulation (default: the settle time and one cycle), so that its compiled functions are loaded
    before the real-time run (0: no rehearsal). ``connect_timeout_s``: how long each connect waits
    for the target's first STATE (a target started at the same time answers once its plant is
    built); ``notice(line)`` is told when a connect has to wait, and when it is answered. A run
    stopped after the link was lost (the target said bye, its process ended, or it fell silent) has
    a result that says so first: "link lost: ...; emergency stop: <the supervisor's cause>".
    Derived gains ("@step") are computed first, in simulation (``pipeline.freeze``). Raises TargetError when no target answers or it serves another robot,
    period or start point, ConfigError for bad input. Returns {"out", "code", "runs": {name:
    {"result", "estop", "timing", "link", "scheduling"}}}."""
    from .._process import terminate_on_sigterm
    from ..studies import pipeline as PL
    from ..report import rundir
    from ..report import writer as W
    from .loop import ControlLoop
    from ..report.figures.timing import histogram

    started = time.time()
    sc = load_scenario(scenario, sets)
    if period_s is not None:
        sc = sc.override([f"plant.Ts={float(period_s)!r}"])
    host, port = parse_target(target) if isinstance(target, str) else resolve_address(target[0], int(target[1]),
                                                                                    "--target")
    if not (math.isfinite(watchdog_s) and watchdog_s > 0):
        raise ConfigError(f"--watchdog-ms {watchdog_s * 1e3!r}: expected a number of milliseconds > 0")
    rundir.check_out_dir(out_dir, force)  # before anything runs
    b0 = PL.build(sc)
    try:  # a period the control step cannot hold is bad input: said before the target is asked
        from ..trajectories.reference import joint_reference

        ref0 = joint_reference(b0.model, b0.held, np.arange(STEP_TIMING_PERIODS) * b0.Ts)
    except (ValueError, ArithmeticError):
        ref0 = None  # (the full reference says what is wrong, below)
    steps = {rc.name: _check_step(b0, rc, ref0, period_s is not None) for rc in b0.resolved.controllers
             if ref0 is not None and (controller is None or rc.name == controller)}
    with UdpHardware(host, port, b0.model.n_joints, b0.resolved.actuator.torque_limit, period_s=b0.Ts,
                     connect_timeout_s=connect_timeout_s, scenario=sc.name) as probe:
        probe.start_session(notice=notice)  # a missing target, or one serving another robot or period: said now (BYE)
    refs = {rc.name: tuple(rc.refs) for rc in b0.resolved.controllers}
    sc = PL.freeze(sc, None)
    if controller is not None:
        sc = _only(sc, controller)
    b = PL.build(sc)
    PL.check_size(b, yes=False)
    try:
        ref = b.reference()
    except (ValueError, ArithmeticError) as e:
        raise ConfigError(f"{sc.where}: {e}") from None
    rcs = list(b.resolved.controllers)
    n = b.model.n_joints
    lim = b.resolved.actuator.torque_limit
    for rc in rcs:  # (those whose gains only the frozen scenario has: timed now)
        if steps.get(rc.name) is None:
            steps[rc.name] = _check_step(b, rc, ref, period_s is not None)
    if rehearse_s is None:  # one cycle of the trajectory (every mode of the motion), after the settle time
        rehearse_s = b.settle + float(getattr(b.cycle, "cycle_time", 1.0))
    tick = progress or (lambda *a: None)
    runs: dict = {}
    rt: dict = {}
    with terminate_on_sigterm(), rundir.staged_run_dir(out_dir, force) as tmp:
        for rc in rcs:
            if rehearse_s > 0:
                _rehearse(b, rc, ref, rehearse_s)
            obs = PL.make_observer(b, rc)
            ctrl = PL.make_controller(b, rc)
            sup = _supervisor(b)
            tick(rc.name, 0, len(ref))
            hw = UdpHardware(host, port, n, lim, period_s=b.Ts, watchdog_s=watchdog_s,
                             connect_timeout_s=connect_timeout_s, scenario=sc.name)
            c0 = time.perf_counter()
            try:
                s0 = hw.start_session(notice=notice)  # configured (INACTIVE): the loop activates it
                off = float(np.max(np.abs(s0.q - ref.q[0])))
                if off > start_tolerance_rad:
                    raise TargetError(f"the target's robot is {off:.4g} rad away from {sc.name}'s start point (more "
                                      f"than {start_tolerance_rad:g} rad): serve the same scenario")
                loop = ControlLoop(hw, obs, ctrl, sup, ref, period_s=b.Ts, overrun_policy=overrun_policy,
                                   max_consecutive_overruns=max_consecutive_overruns, spin_s=spin_s,
                                   realtime=realtime, cpu=cpu, stale_timeout_s=watchdog_s)
                lr = loop.run(lambda k, N, name=rc.name: tick(name, k, N))  # leaves it INACTIVE: the link is ours
                # after a finished run, silence is not a lost link; after a stop, wait for the verdict: a
                # stale encoder seen a period after the target died is that death
                lost = hw.link_verdict() if not lr.ok else None
            finally:
                hw.close()
            log = lr.log
            estop = lr.estop
            if lost is not None:  # why first, then what the supervisor saw (the loop's own "; then ..." dropped)
                log.result = lost if estop is None else f"{lost}; emergency stop: {estop['cause']}"
                if estop is not None:
                    estop = dict(estop, link=lost)
            mlog = log if log.n_steps <= len(ref) else dataclasses.replace(log, n_steps=len(ref))
            m = PL.metrics_of(b, mlog)
            m["n_steps_run"] = int(log.n_steps)
            for fieldname in refs.get(rc.name, ()):  # derived gains, as pipeline.run records them
                m[fieldname] = float(getattr(rc.gains, fieldname))
            if rc.kind.kind == "dual_space_ff" and "k_ffc" not in m:
                m["k_ffc"] = float(rc.gains.k_ffc)
            link = hw.link_report()
            info = {"result": log.result, "estop": estop, "timing": lr.timing.to_dict(), "link": link,
                    "link_lost": lost, "scheduling": lr.scheduling, "step": steps[rc.name]}
            m["estop"] = estop
            m["realtime"] = {k: v for k, v in info.items() if k != "estop"}
            rt[rc.name] = info
            runs[rc.name] = PL.ControllerRun(rc.name, rc.kind.kind, log, m, rc.gains, rc.estimator.kind,
                                             time.perf_counter() - c0)
            tick(rc.name, len(ref), len(ref))
        truth = None
        if b.family == "delta":  # what the adaptive estimates are compared with, as pipeline.run gives it
            m_eff, i_eff = PL.effective_parameters(b.true_robot, ref)
            truth = {"m_tot_kg": b.true_robot.params.moving_mass, "i_tot_kgm2": b.true_robot.params.joint_inertia,
                     "m_tot_effective_kg": m_eff, "i_tot_effective_kgm2": i_eff}
        result = PL.Result(sc, b.resolved, runs, {}, ref, b.cycle, PL.reference_info(b), truth, started, time.time())
        figs = {}
        (tmp / "figures").mkdir(exist_ok=True)
        for name, r in runs.items():
            e = r.log.internals["exec_time"][:, 0]
            path = histogram(e, b.Ts, tmp / "figures" / f"exec_time_{name}.png",
                             title=f"{sc.name}, {name}: execution time per period ({e.size} periods)")
            figs[name] = str(Path(path).relative_to(tmp))
        extra = {"realtime": {"target": f"{host}:{port}", "period_s": b.Ts, "watchdog_s": watchdog_s,
                              "overrun_policy": overrun_policy, "max_consecutive_overruns": max_consecutive_overruns,
                              "controllers": rt, "figures": figs,
                              "note": "the controllers ran against the virtual target (pkmlab target serve) over "
                                      "UDP; the plant's truth in the signals came in its STATE packets"},
                 "estop": {k: v["estop"] for k, v in rt.items()}}
        W.write_run(result, tmp, extra, tail=_realtime_section(rt, figs, f"{host}:{port}", watchdog_s))
        rundir.write_manifest(tmp, scenario_toml=sc.to_toml(), seed=sc.protocol.seed,
                              command=list(command if command is not None else sys.argv), started=started,
                              ended=time.time(), extra={"result": result.code, "realtime_target": f"{host}:{port}"})
    return {"out": str(out_dir), "code": result.code, "unfinished": result.unfinished, "runs": rt}
