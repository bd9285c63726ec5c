"""One pipeline for every scenario, whatever its robot: scenario -> reference -> closed loops -> metrics.

``pkmlab.run(scenario)`` (this module's ``run``) builds the nominal robot (the controllers' model
and the reference planner) and the plant's robot (payload and model errors added), samples the
reference on the control grid (checking every sample against the workspace, before anything
runs), estimates the run's memory and time, runs the derived steps the controllers' gains refer to,
then every controller in its own closed loop, and returns a ``Result``. ``writer.write_run`` turns a
Result into a run folder.

Protocol (every run): the plant starts at rest at the first reference point, its drives holding it
against gravity; the controller holds that point for ``protocol.settle_time_s`` (the real robot is
steered to its initial position first), then the trajectory starts. Cartesian metrics cover the
trajectory only (t >= settle time); joint metrics (PAR2, Table III) cover the whole run, their stop
points the trajectory's stop windows.

The compiled loops (``simulate_par2``, ``simulate_delta``) run the built-in plants, observers and
controllers; any other controller (registered from outside the package) runs in the Python loop
``simulate``, which gives the same signals for the built-in ones (tested).
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
from scipy.optimize import minimize_scalar

from ..control.supervisor import Supervisor
from ..errors import ConfigError
from ..plant.faults import FaultyPlant
from ..plant.delta_plant import DeltaFamilyPlant, plant_acceleration
from ..plant.elastic import ElasticDeltaPlant, ElasticPar2Plant
from ..plant.mujoco_plant import MujocoPlant
from ..plant.par2_plant import Par2Plant
from ..scenarios import Scenario, resolve
from ..scenarios.consistency import check_run
from ..scenarios.resolution import Resolved, ResolvedController
from ..scenarios.tables import ScenarioError
from ..simulation.closed_loop import FailedController, Log
from ..simulation.dispatch import run_closed_loop
from ..trajectories import Reference, joint_reference
from ..trajectories.reference import HeldStart
from ..analysis.metrics import G_EARTH, cartesian_metrics, joint_metrics, stop_metrics, velocity_rms_error

RUN_OK = "ok"
RUN_INCOMPLETE = "incomplete"

MEMORY_LIMIT_BYTES = 4e9
"""A run whose logs are estimated above this is refused unless ``yes`` (``--yes``)."""
TIME_LIMIT_S = 3600.0
"""... and one estimated to take longer than this."""

# measured on the 2-core development machine (pkmlab bench), per control period, compiled loops;
# the Python loop is ~20x slower. Used only for the estimate shown before a run.
_US_PER_PERIOD = {"five_bar": 4.5, "delta": 5.0}
_PYTHON_FACTOR = 20.0


@dataclass
class ControllerRun:
    """One controller's closed loop: its log, its metrics, and whether it finished."""

    name: str
    kind: str
    log: Log
    metrics: dict
    gains: Any
    estimator: str
    seconds: float

    @property
    def finished(self) -> bool:
        return self.log.ok

    @property
    def stopped_by_fault(self) -> bool:
        """The supervisor stopped the run after an injected fault had started: the safety layer did
        its job (the scenario's point), not a failure of the run."""
        e = self.log.estop
        return e is not None and any(ev["what"] == "started" and ev["time_s"] <= e["time_s"] + 1e-12
                                     for ev in self.log.fault_events)


@dataclass
class Result:
    """What ``run`` returns: the scenario as run, each controller's run, the derived steps'
    outputs, the reference and what it covers."""

    scenario: Scenario
    resolved: Resolved
    runs: dict[str, ControllerRun]
    steps: dict[str, dict]
    reference: Reference
    cycle: Any
    reference_info: dict
    truth: dict | None
    started: float
    ended: float
    related: dict[str, "Result"] = field(default_factory=dict)

    @property
    def code(self) -> str:
        """"ok" when every controller's run finished or was stopped by the supervisor after an
        injected fault, "incomplete" otherwise."""
        return RUN_OK if not self.unfinished else RUN_INCOMPLETE

    @property
    def unfinished(self) -> dict[str, str]:
        """The runs that did not finish, for no injected fault: name -> why."""
        return {k: r.log.result for k, r in self.runs.items() if not r.finished and not r.stopped_by_fault}

    @property
    def fault_stops(self) -> dict[str, str]:
        """The runs the supervisor stopped after an injected fault: name -> the stop."""
        return {k: r.log.result for k, r in self.runs.items() if r.stopped_by_fault}

    @property
    def metrics(self) -> dict[str, dict]:
        return {k: r.metrics for k, r in self.runs.items()}


# -- building ------------------------------------------------------------------------------------

@dataclass
class Built:
    """The scenario's objects before any closed loop: robots, the cycle and its reference."""

    scenario: Scenario
    resolved: Resolved
    model: Any  # the nominal robot: the controllers' kinematic model and the reference planner
    true_robot: Any  # the plant's robot: payload and model errors included
    cycle: Any  # a PickAndPlace (stop windows) or a trajectory
    trajectory: Any
    held: HeldStart
    Ts: float

    @property
    def family(self) -> str:
        return self.resolved.family

    @property
    def settle(self) -> float:
        return self.scenario.protocol.settle_time_s

    @property
    def n_steps(self) -> int:
        return int(math.floor((self.held.duration + self.Ts / 2) / self.Ts)) + 1

    def reference(self) -> Reference:
        if not hasattr(self, "_ref"):
            t = np.arange(0.0, self.held.duration + self.Ts / 2, self.Ts)
            self._ref = joint_reference(self.model, self.held, t)
        return self._ref


def _plant_params(res: Resolved, sc: Scenario):
    """The plant's robot parameters: the nominal ones with the payload and the model errors."""
    p = res.robot_params
    km, ki = 1.0 + sc.plant.mass_error, 1.0 + sc.plant.inertia_error
    if res.family == "five_bar":
        if km != 1.0 or ki != 1.0:
            p = p.replace(plate_mass=p.plate_mass * km, rod_mass=p.rod_mass * km, arm_mass=p.arm_mass * km,
                          arm_inertia=p.arm_inertia * ki, drive_inertia=p.drive_inertia * ki)
        return p.replace(payload_mass=sc.protocol.payload_kg) if sc.protocol.payload_kg else p
    if km != 1.0 or ki != 1.0:
        p = p.replace(plate_mass=p.plate_mass * km, plate_extra_mass=p.plate_extra_mass * km,
                      forearm_mass=p.forearm_mass * km, arm_mass=p.arm_mass * km,
                      actuator_inertia=p.actuator_inertia * ki, arm_inertia=p.arm_inertia * ki)
    return p.replace(payload_mass=p.payload_mass + sc.protocol.payload_kg)


def build(scenario: Scenario) -> Built:
    """The scenario's robots and cycle (cheap: nothing is sampled yet). ConfigError on bad values."""
    res = resolve(scenario)
    model = res.robot
    true_robot = dataclasses.replace(model, params=_plant_params(res, scenario)) if res.family == "delta" else \
        type(model)(_plant_params(res, scenario))
    tr = scenario.trajectory
    args = dict(res.trajectory_params)
    try:
        if res.trajectory.cycles:
            cyc = res.trajectory.make(tr.peak_acceleration_g, tr.cycles, **args)
        else:
            cyc = res.trajectory.make(tr.peak_acceleration_g, **args)
    except (ValueError, TypeError, ArithmeticError) as e:  # a plug-in trajectory's own refusal
        raise ScenarioError("trajectory.params", f"parameters {tr.kind!r} accepts", None, where=scenario.where,
                            hint=f"{type(e).__name__}: {e}") from None
    traj = getattr(cyc, "trajectory", cyc)
    dim = model.n_dof if hasattr(model, "n_dof") else 2
    if traj.dim != dim:
        raise ConfigError(f"{scenario.where}: trajectory.kind: {tr.kind!r} is {traj.dim}-D, the robot moves in {dim}-D")
    return Built(scenario, res, model, true_robot, cyc, traj, HeldStart(traj, scenario.protocol.settle_time_s),
                 scenario.plant.Ts)


def estimate(b: Built) -> dict:
    """Memory [bytes] and time [s] the run needs, from the reference's length (before sampling it)."""
    n = b.model.n_joints
    dim = 3 if b.family == "delta" else 2
    per_sample = 8 * (7 * n + 8 * dim + 4)  # references, measurements, torques, states, estimates, work
    n_runs = len(b.resolved.controllers) + sum(_step_runs(s) for s in b.resolved.steps.values())
    compiled = all(_compiled(b, c) for c in b.resolved.controllers)
    us = _US_PER_PERIOD[b.family] * (1.0 if compiled else _PYTHON_FACTOR)
    return {
        "control_periods": b.n_steps,
        "closed_loop_runs": n_runs,
        "memory_bytes": float(b.n_steps * per_sample * (len(b.resolved.controllers) + 2)),
        "seconds": float(b.n_steps * n_runs * us * 1e-6),
        "trajectory_s": float(b.held.duration),
    }


def _step_runs(step) -> int:
    if step.kind == "kffc_sweep":
        return len(step.params.get("grid", [0, 0])) + 10
    return 2 * len(step.params.get("encoder_bits", []))


def check_size(b: Built, yes: bool) -> dict:
    est = estimate(b)
    if yes:
        return est
    if est["memory_bytes"] > MEMORY_LIMIT_BYTES or est["seconds"] > TIME_LIMIT_S:
        raise ConfigError(
            f"{b.scenario.where}: expected a run within the limits ({MEMORY_LIMIT_BYTES / 1e9:.0f} GB of memory, "
            f"{_duration(TIME_LIMIT_S)}), found one that would need about {est['memory_bytes'] / 1e9:.1f} GB of memory "
            f"and {_duration(est['seconds'])} ({est['control_periods']:,} control periods x {est['closed_loop_runs']} "
            f"closed-loop runs, {est['trajectory_s']:.1f} s of trajectory): check the values, or pass --yes "
            "(run(..., yes=True)) to run it anyway")
    return est


def _duration(s: float) -> str:
    if s < 90:
        return f"{s:.0f} s"
    if s < 5400:
        return f"{s / 60:.0f} min"
    return f"{s / 3600:.1f} h"


# -- one closed loop ----------------------------------------------------------------------------

def make_plant(b: Built, seed: int | None = None, encoder=None, faults: bool = True):
    """The scenario's simulated robot (its ``plant.model``), on the plant's robot (payload, model
    errors), with the scenario's injected faults unless ``faults`` is False (the derived steps tune
    on the fault-free robot)."""
    sc, res = b.scenario, b.resolved
    seed = sc.protocol.seed if seed is None else seed
    plant = res.plant.build(b.true_robot, sc.plant.Ts, sc.plant.substeps, res.actuator, encoder or res.encoder, seed,
                            res.plant_params)
    if res.passive_friction is not None:  # [plant.passive_friction]: resolve admits it on the built-in plants only
        if not isinstance(plant, (DeltaFamilyPlant, ElasticDeltaPlant, Par2Plant, ElasticPar2Plant, MujocoPlant)):
            raise ConfigError(f"{sc.where}: plant.passive_friction: not available on the {sc.plant.model} plant yet")
        plant = dataclasses.replace(plant, passive_friction=res.passive_friction)
    if res.play is not None:  # [plant.play]: resolve admits it on the elastic plants only
        if not isinstance(plant, (ElasticDeltaPlant, ElasticPar2Plant)):
            raise ConfigError(f"{sc.where}: plant.play: not available on the {sc.plant.model} plant (play needs the "
                              "elastic transmission)")
        plant = dataclasses.replace(plant, play=res.play)
    if res.structure is not None:  # [plant.structure]: resolve admits it on the Delta plants only
        if not isinstance(plant, (DeltaFamilyPlant, ElasticDeltaPlant)):
            raise ConfigError(f"{sc.where}: plant.structure: not available on the {sc.plant.model} plant")
        plant = dataclasses.replace(plant, structure=res.structure)
    # faults wrap the plant (the compiled loops apply them, plant/faults.py); their noise has a seed of its own
    return FaultyPlant(plant, res.faults, seed + 1) if res.faults and faults else plant


def make_observer(b: Built, rc: ResolvedController, kind: str | None = None):
    est = rc.estimator
    if kind is not None and kind != est.kind:
        from ..scenarios import registry as R

        est = R.estimator(b.family, kind)
        params = est.params() if est.params is not None else None
        return _guarded(est, "estimator", est.build, params, b.Ts, b.model)
    return _guarded(est, "estimator", est.build, rc.estimator_params, b.Ts, b.model)


def _guarded(kind, what: str, build, *args):
    """``build(*args)``; a plug-in's failure as a FailedController (its run stops in the first period,
    naming the module and the error) instead of losing the scenario's other runs."""
    from ..scenarios import registry as R

    if R.is_builtin(kind):
        return build(*args)
    try:
        return build(*args)
    except Exception as e:  # noqa: BLE001 - a user's factory: any error is its run's stop
        where = f"{getattr(build, '__module__', '?')}.{getattr(build, '__qualname__', type(build).__name__)}"
        return FailedController(f"{what} {kind.kind!r} could not be built ({where} raised {type(e).__name__}: {e})")


STALE_COUNTS = 4
"""The stale-encoder check's reference motion is at least this many counts of the encoder in use: a
tracking robot's reading changes within a count or two, a coarse encoder's can stand still longer."""


def make_supervisor(b: Built, encoder=None):
    """The scenario's safety supervisor (its [supervisor] table; by default the drives' torque limit and
    the robot's joint limits), its stale_motion raised to STALE_COUNTS counts of ``encoder`` (the
    scenario's by default) where that is larger."""
    lim = b.resolved.supervisor
    quantum = (encoder or b.resolved.encoder).quantum
    if lim.stale_samples > 0 and lim.stale_motion < STALE_COUNTS * quantum:
        lim = dataclasses.replace(lim, stale_motion=STALE_COUNTS * quantum)
    return Supervisor(lim, b.model.n_joints, b.Ts)


def make_controller(b: Built, rc: ResolvedController, gains=None):
    return _guarded(rc.kind, "controller", rc.kind.build, gains if gains is not None else rc.gains, rc.model, b.Ts,
                    b.model)


def _compiled(b: Built, rc: ResolvedController) -> bool:
    """Whether the run takes a compiled loop (built-in controller and estimator), for the estimate."""
    from ..scenarios import registry as R

    return R.is_builtin(rc.kind) and R.is_builtin(rc.estimator)  # injected faults run compiled too


class RunProgress(str):
    """A progress label from inside a closed-loop run (the Python loop): the run's name, with
    ``fraction`` of its periods done. A ``progress(label)`` callback that takes any string takes it;
    the CLI shows it without counting a new run."""

    fraction: float = 0.0


def _within(label: str, fraction: float) -> RunProgress:
    p = RunProgress(label)
    p.fraction = float(fraction)
    return p


def closed_loop(b: Built, rc: ResolvedController, gains=None, *, estimator: str | None = None, encoder=None,
                seed: int | None = None, faults: bool = True, progress=None, failed: str | None = None) -> Log:
    """One closed-loop run of controller ``rc`` (its gains, or ``gains``) on the scenario's plant
    (without its injected faults if not ``faults``); ``progress(k, n)`` as the Python loop runs.
    ``failed``: the controller cannot run (why): the run is its stop in the first period."""
    plant = make_plant(b, seed, encoder, faults)
    obs = make_observer(b, rc, estimator)
    ctrl = make_controller(b, rc, gains) if failed is None else FailedController(f"{rc.name}: {failed}")
    if isinstance(obs, FailedController):
        ctrl = obs
    log = run_closed_loop(plant, obs, ctrl, b.reference(), make_supervisor(b, encoder), progress)
    log.fault_events = list(getattr(plant, "events", ()))
    checks = getattr(plant, "run_checks", None)  # a plant's own figures of the run (the MuJoCo plant's closure, energy)
    log.plant_checks = checks() if callable(checks) else None
    return log


def metrics_of(b: Built, log: Log) -> dict:
    """The scenario's metrics of one run (``[metrics]``: joint, as Table III, or Cartesian, as Tables
    IV-V; over the whole run or the trajectory). A run the supervisor stopped is measured up to its
    stop (the braking that follows is in "estop"); per-cycle errors where the trajectory repeats a
    cycle."""
    res = b.resolved
    lim = res.actuator.torque_limit
    ref = b.reference()
    full = log
    if log.estop is not None:  # the errors of the run as it was controlled, not of the braking after the stop
        n = min(log.n_steps, int(round(log.estop["time_s"] / b.Ts)) + 1)
        cmd = np.abs(log.tau_cmd[:n])  # saturated: commanded beyond the limit before the stop (braking may be)
        log = dataclasses.replace(log, n_steps=n, saturated=bool(np.any(cmd[np.isfinite(cmd)] > lim)))
    window = log.t >= b.settle - 1e-12 if res.metrics_window == "trajectory" else np.ones(log.t.shape, bool)
    if res.metrics_space == "joint":
        t = ref.t - b.settle
        stops = getattr(b.cycle, "stop_mask", None)
        mask = stops(t) & (t >= 0) if stops else np.zeros(t.shape, bool)
        m = joint_metrics(log, mask, lim, None if res.metrics_window == "run" else window)
        if log.qd_est is not None:
            m["velocity_rms_error_rad_s"] = velocity_rms_error(log)
    else:
        m = cartesian_metrics(log, window, lim)
    cycles = per_cycle_errors(b, log)
    if cycles:
        m["per_cycle"] = cycles
        key = "rmse_mm" if "rmse_mm" in cycles[0] else "rmse_deg"  # the encoders' error, as rmse_mm / rmse_deg
        first = cycles[0][key]
        m["cycle_growth"] = float(cycles[-1][key] / first) if first > 0 else math.nan  # last cycle / first
    m["finished"] = bool(log.ok)
    m["n_steps_run"] = int(full.n_steps)
    m["n_steps_planned"] = int(len(ref))
    if not log.ok:
        m["stopped_at_s"] = float(log.estop["time_s"] if log.estop else log.t[max(log.n_steps - 1, 0)])
    m["estop"] = stop_metrics(full)
    m["supervisor_warnings"] = list(log.warnings)
    if log.fault_events:
        m["faults"] = log.fault_events
    if getattr(log, "plant_checks", None):
        m["plant_checks"] = log.plant_checks
    return m


def per_cycle_errors(b: Built, log: Log) -> list[dict] | None:
    """The tracking error of each cycle of a repeated trajectory (None for one cycle or no cycles):
    [{"cycle", "start_s", "end_s", "rmse_mm" | "rmse_deg", "peak_mm" | "peak_deg", "rmse_true_mm" |
    "rmse_true_deg", "peak_true_mm" | "peak_true_deg"}], over the samples the run reached; a cycle
    the run did not reach is left out. Cartesian [mm]: the norm of the plate's error, from the
    encoders' estimate (as rmse_mm) and from the true plate (as rmse_true_mm); joint [deg]: the
    largest of the joints' |errors| at each sample, from the encoders (q_d - q_meas) and from the true
    arm angles (q_d - q_true); both over the cycle's rows where the encoders' error is finite."""
    T = getattr(b.cycle, "cycle_time", None)
    n_cycles = getattr(b.cycle, "n_cycles", 1)
    if T is None or n_cycles < 2:
        return None
    n = log.n_steps
    t = log.t[:n] - b.settle
    if b.resolved.metrics_space == "cartesian":
        x = log.x_est if log.x_est is not None else log.x_true
        e, unit, scale = np.linalg.norm(log.x_ref[:n] - x[:n], axis=1), "mm", 1e3
        e_true = np.linalg.norm(log.x_ref[:n] - log.x_true[:n], axis=1)
    else:
        e, unit, scale = np.abs(log.q_ref[:n] - log.q_meas[:n]).max(axis=1), "deg", 180.0 / math.pi
        e_true = np.abs(log.q_ref[:n] - log.q_true[:n]).max(axis=1)

    def rms_peak(err):
        return float(scale * np.sqrt(np.mean(err**2))), float(scale * err.max())

    out = []
    for i in range(n_cycles):
        sel = (t >= i * T - 1e-12) & (t < (i + 1) * T - 1e-12) & np.isfinite(e)
        if not np.any(sel):
            break
        (rmse, peak), (rmse_t, peak_t) = rms_peak(e[sel]), rms_peak(e_true[sel])
        out.append({"cycle": i + 1, "start_s": float(b.settle + i * T), "end_s": float(b.settle + (i + 1) * T),
                    f"rmse_{unit}": rmse, f"peak_{unit}": peak, f"rmse_true_{unit}": rmse_t, f"peak_true_{unit}": peak_t})
    return out


# -- derived steps -----------------------------------------------------------------------------

def kffc_search(rmse: Callable[[float], float], grid, tick=None) -> tuple[list[dict], float | None]:
    """RMSE of the feedforward against K_ffc: the grid, then a bounded scalar search around its best
    point (to 1 g). Returns (rows sorted by K_ffc, the minimising K_ffc [kg]); None for the K_ffc when
    no run of the grid finished (no search then: there is no best point to search around)."""
    seen: dict[float, float] = {}

    def f(k):
        k = float(k)
        if k not in seen:
            if tick:
                tick(f"K_ffc sweep: {k:.3f} kg")
            seen[k] = rmse(k)
        return seen[k]

    grid = tuple(float(g) for g in grid)
    vals = [f(k) for k in grid]
    if np.any(np.isfinite(vals)):
        i = int(np.nanargmin(vals))
        lo, hi = grid[max(i - 1, 0)], grid[min(i + 1, len(grid) - 1)]
        minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-3})
    rows = [{"k_ffc_kg": k, "rmse_mm": v} for k, v in sorted(seen.items())]
    finite = {k: v for k, v in seen.items() if math.isfinite(v)}
    return rows, (float(min(finite, key=finite.get)) if finite else None)


class NoDerivedValue(ConfigError):
    """A controller's gain refers to a derived step ("@step", "@scenario/step") that gave no value (e.g.
    a K_ffc sweep none of whose runs finished): that controller's run is a stop in its first period,
    naming why, and the scenario's other runs are kept."""


def _run_step(b: Built, step, tick) -> dict:
    rc = next(c for c in b.resolved.controllers if c.name == step.controller)
    if step.kind == "kffc_sweep":
        stops = []

        def rmse(k):
            log = closed_loop(b, rc, dataclasses.replace(rc.gains, k_ffc=k), faults=False)
            m = metrics_of(b, log)
            if not log.ok:
                stops.append(log.result)
            return m["rmse_mm"] if log.ok else float("nan")

        rows, best = kffc_search(rmse, step.params.get("grid", (0.525, 1.0)), tick)
        out = {"kind": step.kind, "value": best, "rows": rows, "controller": rc.name}
        if best is None:
            out["failed"] = f"no feedforward run of its grid finished (the first: {stops[0]})" if stops else \
                "no feedforward run of its grid finished"
        return out
    # estimator_study: the controller with each estimator across encoder resolutions
    rows, logs = [], {}
    gains = _resolved_gains(b, rc, {})
    enc0 = b.resolved.encoder
    for bits in step.params.get("encoder_bits", []):
        enc = dataclasses.replace(enc0, counts_per_rev=2**bits)
        for est in step.params.get("estimators", [rc.estimator.kind]):
            if tick:
                tick(f"estimators: {est}, 2^{bits} counts/rev")
            log = closed_loop(b, rc, gains, estimator=est, encoder=enc, faults=False)
            m = metrics_of(b, log)
            rows.append({
                "estimator": est, "counts_per_rev": 2**bits, "velocity_rms_error": m.get("velocity_rms_error_rad_s"),
                "controller": rc.name, "rmse_deg": m.get("rmse_deg"), "error_peaks_deg": m.get("error_peaks_deg"),
                "stop_point_errors_deg": m.get("stop_point_errors_deg"), "peak_acceleration_g": m["peak_acceleration_g"],
                "saturated": m["saturated"], "result": m["result"],
            })
            if enc.counts_per_rev == enc0.counts_per_rev:
                logs[est] = log
    return {"kind": step.kind, "rows": rows, "logs": logs, "controller": rc.name}


_MEMO: dict[str, Result] = {}


RIGID_SUFFIX = "-rigid"


def _plant_model(sc: Scenario, model: str, params: dict) -> dict:
    """``sc``'s [plant] table with another plant model and its parameters (Ts, drives, encoders kept)."""
    return {**sc.plant.model_dump(), "model": model, "params": dict(params)}


def rigid_twin(sc: Scenario) -> Scenario:
    """The scenario on the rigid robot, named <name>-rigid: ``plant.model = "rigid"`` without the elastic
    ``[plant.params]``, everything else (gains included) unchanged. What reproduce shows beside the
    elastic default (the rigid column of the prediction table). A ``[plant.play]`` is dropped (the rigid
    robot has no transmission to put it in)."""
    return sc.replace(name=sc.name + RIGID_SUFFIX, plant={**_plant_model(sc, "rigid", {}), "play": None})


def on_plant_of(other: Scenario, sc: Scenario | None) -> Scenario:
    """``other`` on ``sc``'s plant model and parameters (when they differ): r4-30g's not-retuned
    feedforward takes the K_ffc tuned in r4-20g-payload *on the same robot*, rigid or elastic, with
    the same passive-joint friction, play and plate mount."""
    if sc is None or (other.plant.model, other.plant.params, other.plant.passive_friction, other.plant.play,
                      other.plant.structure) == \
            (sc.plant.model, sc.plant.params, sc.plant.passive_friction, sc.plant.play, sc.plant.structure):
        return other
    return other.replace(plant={**_plant_model(other, sc.plant.model, sc.plant.params),
                                "passive_friction": sc.plant.passive_friction, "play": sc.plant.play,
                                "structure": sc.plant.structure})


def _other(name: str, tick, sc: Scenario | None = None) -> Result:
    """A built-in scenario's result on ``sc``'s plant (``on_plant_of``), run once per process (r4-30g's
    not-retuned feedforward takes the K_ffc tuned in r4-20g-payload; reproduce runs that one first and
    it is reused)."""
    other = on_plant_of(Scenario.builtin(name), sc)
    key = _memo_key(other)
    if key not in _MEMO:
        _MEMO.clear()  # keep at most one result: its logs are large
        _MEMO[key] = run(other, tick)
    return _MEMO[key]


def _resolved_gains(b: Built, rc: ResolvedController, steps: dict, tick=None, related=None):
    changes = {}
    for fieldname, ref in rc.refs.items():
        target = ref[1:]
        if "/" in target:
            other, step = target.split("/", 1)
            res = _other(other, tick, b.scenario)
            if related is not None:
                related[other] = res
            if step not in res.steps:
                raise ConfigError(f"{b.scenario.where}: {rc.name}.gains.{fieldname} = {ref!r}: scenario {other!r} has no step {step!r}")
            done = res.steps[step]
        else:
            done = steps[target]
        if done["value"] is None:
            raise NoDerivedValue(f"its gain {fieldname} = {ref!r} has no value: step {target!r}: "
                                 f"{done.get('failed', 'it gave none')}")
        changes[fieldname] = done["value"]
    return dataclasses.replace(rc.gains, **changes) if changes else rc.gains


def effective_parameters(true_robot, ref: Reference, samples: int = 2000) -> tuple[float, float]:
    """The plant's true effective (M_tot [kg], I_tot [kg m^2]) along ``ref``: the least-squares fit of
    the force the plant needs for the reference's accelerations (gravity- and friction-free, thin-rod
    forearms) on the paper's regressor Y_r = [x_d'', J_m^T q_d''] (19)-(20), the structure the
    controllers assume. What a perfect adaptation would converge to, and a perfect K_ffc sweep find.
    ``samples`` evenly spaced samples suffice for two parameters (a 20 s run has 200 000)."""
    rob = true_robot.with_params(gravity=0.0, viscous_friction=0.0, dry_friction=0.0)
    n = rob.n_joints
    Y, F = [], []
    for k in range(0, len(ref), max(1, len(ref) // samples)):
        x, xd, xdd = ref.x[k], ref.xd[k], ref.xdd[k]
        if np.linalg.norm(xdd) < 1.0:
            continue
        H = rob.jacobian_pinv_transpose(x)
        a0 = plant_acceleration(rob, x, xd, np.zeros(n))
        Ainv = np.empty((3, 3))  # x'' = a0 + A^-1 f for the Cartesian force f = J_m^T tau (tau = H f)
        for c in range(3):
            Ainv[:, c] = plant_acceleration(rob, x, xd, H[:, c]) - a0
        F.append(np.linalg.solve(Ainv, xdd - a0))
        Y.append(np.column_stack([xdd, rob.inverse_jacobian(x).T @ ref.qdd[k]]))
    if not Y:  # a reference that never accelerates (a hold): nothing to fit
        return math.nan, math.nan
    th = np.linalg.lstsq(np.vstack(Y), np.concatenate(F), rcond=None)[0]
    return float(th[0]), float(th[1])


def reference_info(b: Built) -> dict:
    ref = b.reference()
    m = ref.t >= b.settle - 1e-12
    x = ref.x[m]
    info = {
        "peak_acceleration_g_asked": float(b.scenario.trajectory.peak_acceleration_g),
        "peak_acceleration_g_on_samples": float(np.max(np.linalg.norm(ref.xdd[m], axis=1)) / G_EARTH),
        "duration_s": float(ref.t[-1] - b.settle),
        "settle_time_s": float(b.settle),
        "joint_swing_deg": [float(np.degrees(ref.q.min())), float(np.degrees(ref.q.max()))],
        "n_steps": int(len(ref)),
    }
    axes = "xz" if b.family == "five_bar" else "xyz"
    for j, a in enumerate(axes):
        info[f"{a}_range_m"] = [float(x[:, j].min()), float(x[:, j].max())]
    if b.family == "five_bar":
        info["stroke_m"] = float(np.ptp(x[:, 0]))
        info["lift_m"] = float(np.ptp(x[:, 1]))
    if hasattr(b.cycle, "cycle_time"):
        info["cycle_time_s"] = float(b.cycle.cycle_time)
        info["n_cycles"] = int(b.cycle.n_cycles)
    if hasattr(b.cycle, "frequency"):
        info["frequency_hz"] = float(b.cycle.frequency)
    return info


# -- the pipeline --------------------------------------------------------------------------------

def run(scenario: Scenario, progress: Callable[[str], None] | None = None, *, yes: bool = False) -> Result:
    """Run every controller of ``scenario`` (see the module docstring). ``progress(label)`` is called
    as each closed-loop run starts. Refuses (ConfigError) a reference that leaves the workspace or
    passes near a singularity (naming the time and the point), and a run estimated above the memory
    or time limits unless ``yes``."""
    if isinstance(scenario, str) or hasattr(scenario, "__fspath__"):  # a name or a file (str or Path)
        from ..scenarios import load

        scenario = load(scenario)
    if not isinstance(scenario, Scenario):
        raise ConfigError(f"run() takes a Scenario (Scenario.builtin(name), Scenario.from_toml(path)), a built-in "
                          f"scenario name or a .toml file, got {type(scenario).__name__}")
    tick = progress or (lambda label: None)
    t0 = time.time()
    b = build(scenario)
    check_size(b, yes)
    try:
        b.reference()
    except (ValueError, ArithmeticError) as e:
        raise ConfigError(f"{scenario.where}: {e}") from None
    check_run(b)  # faults within the run, the supervisor's limits around the reference (scenarios/consistency.py)
    steps: dict[str, dict] = {}
    related: dict[str, Result] = {}
    for name, step in b.resolved.steps.items():
        steps[name] = _run_step(b, step, tick)
    runs = {}
    for rc in b.resolved.controllers:
        try:
            gains, missing = _resolved_gains(b, rc, steps, tick, related), None
        except NoDerivedValue as e:  # this controller cannot run: its stop in the first period says why
            gains, missing = rc.gains, str(e)
        tick(rc.name)
        c0 = time.perf_counter()
        log = closed_loop(b, rc, gains, progress=lambda k, n, name=rc.name: tick(_within(name, k / n)),
                          failed=missing)
        m = metrics_of(b, log)
        if missing is None:
            _report_gains(m, rc, gains)
        runs[rc.name] = ControllerRun(rc.name, rc.kind.kind, log, m, gains, rc.estimator.kind, time.perf_counter() - c0)
    if scenario.comparison.change_from and scenario.comparison.change_from not in related:
        related[scenario.comparison.change_from] = _other(scenario.comparison.change_from, tick, scenario)
    truth = None
    if b.family == "delta":
        ref = b.reference()
        m_eff, i_eff = effective_parameters(b.true_robot, ref)
        truth = {"m_tot_kg": b.true_robot.params.moving_mass, "i_tot_kgm2": b.true_robot.params.joint_inertia,
                 "m_tot_effective_kg": m_eff, "i_tot_effective_kgm2": i_eff}
    result = Result(scenario, b.resolved, runs, steps, b.reference(), b.cycle, reference_info(b), truth, t0, time.time(),
                    related)
    _remember(result)
    return result


def run_controllers(scenario: Scenario, names, tick: Callable[[str], None] | None = None) -> dict[str, dict]:
    """{name: metrics} of the controllers ``names`` of ``scenario`` alone, each with the derived gains it
    needs (only the steps those need are run; a gain derived in another scenario runs that one, as
    ``run`` does) and the gains its kind reports in its metrics, as in ``run``'s. What calibration
    evaluates (``analysis/inference.py``): a run of the scenario's other controllers would be wasted.
    A controller whose derived gain has no value (no run of its sweep finished) raises
    NoDerivedValue (a ConfigError)."""
    b = build(scenario)
    check_size(b, yes=False)
    by = {c.name: c for c in b.resolved.controllers}
    missing = [n for n in names if n not in by]
    if missing:
        raise ConfigError(f"{scenario.where}: no controller {', '.join(map(repr, missing))}; controllers: "
                          f"{', '.join(by)}")
    steps: dict[str, dict] = {}
    out = {}
    for n in names:
        rc = by[n]
        for step in sorted({r[1:] for r in rc.refs.values() if "/" not in r} - set(steps)):
            steps[step] = _run_step(b, b.resolved.steps[step], tick or (lambda label: None))
        gains = _resolved_gains(b, rc, steps, tick)
        out[n] = _report_gains(metrics_of(b, closed_loop(b, rc, gains)), rc, gains)
    return out


def _report_gains(m: dict, rc: ResolvedController, gains) -> dict:
    """``m`` with the derived gains of ``rc`` and those its controller kind reports (``ControllerKind.reports``)."""
    for fieldname in (*rc.refs, *rc.kind.reports):
        m[fieldname] = float(getattr(gains, fieldname))
    return m


def _remember(result: Result) -> None:
    """Keep an unchanged built-in scenario's result for ``_other`` (r4-30g after r4-20g-payload)."""
    from ..scenarios import builtin_names

    sc = result.scenario
    base = sc.name[:-len(RIGID_SUFFIX)] if sc.name.endswith(RIGID_SUFFIX) else sc.name
    if base not in builtin_names():
        return
    key = _memo_key(sc)
    if key not in _MEMO and key == _memo_key(on_plant_of(Scenario.builtin(base), sc)):
        _MEMO.clear()
        _MEMO[key] = result


def _memo_key(sc: Scenario) -> str:
    """A scenario's text without its name's rigid-twin suffix (a twin and the built-in on its plant agree)."""
    if sc.name.endswith(RIGID_SUFFIX):
        sc = sc.replace(name=sc.name[:-len(RIGID_SUFFIX)])
    return sc.to_toml()


def freeze(scenario: Scenario, progress: Callable[[str], None] | None = None) -> Scenario:
    """The scenario with every derived gain ("@step", "@scenario/step", "auto") replaced by its value, its steps
    and cross-scenario comparison dropped: what sweeps and tuning evaluate at each point (the derived
    values are computed once, at the scenario's own parameters, and then held fixed). Memoised per
    process."""
    key = scenario.to_toml()
    if key in _FROZEN:
        return _FROZEN[key]
    b = build(scenario)
    refs = [rc for rc in b.resolved.controllers if rc.refs]
    if refs:
        check_size(b, yes=False)
    steps: dict[str, dict] = {}
    d = scenario.to_dict()
    for rc in refs:
        needed = {r[1:] for r in rc.refs.values() if "/" not in r}
        for name in needed - set(steps):
            steps[name] = _run_step(b, b.resolved.steps[name], progress)
        try:
            gains = _resolved_gains(b, rc, steps, progress)
        except NoDerivedValue as e:  # a sweep or tune point needs the derived value: nothing to evaluate
            raise ConfigError(f"{scenario.where}: {rc.name}: {e}") from None
        c = next(c for c in d["controllers"] if c["name"] == rc.name)
        for fieldname in rc.refs:
            c["gains"][fieldname] = float(getattr(gains, fieldname))
    for rc in b.resolved.controllers:  # "auto" gains: the values placed at the scenario's own parameters
        c = next(c for c in d["controllers"] if c["name"] == rc.name)
        for fieldname in rc.auto.get("fields", ()):
            v = getattr(rc.gains, fieldname)
            if v is None:  # TOML has no null: left out, the default (None) holds
                del c["gains"][fieldname]
            else:
                c["gains"][fieldname] = list(v) if isinstance(v, tuple) else float(v)
    d["steps"] = []
    d["comparison"] = {k: v for k, v in d.get("comparison", {}).items() if k != "change_from"}
    out = Scenario.from_dict(d, f"{scenario.where} (derived gains fixed)", scenario.folder)
    _FROZEN[key] = out
    return out


_FROZEN: dict[str, Scenario] = {}
