"""The digital closed loop: sample -> estimate -> control -> (delay, saturate, lag) -> integrate.

Every control period k (t_k = k Ts):
  1. the encoders are read (plant.measure), quantised, at t_k;
  2. the observer turns them into a velocity estimate;
  3. the controller computes the torque command from the measurement, the estimate and the
     reference at t_k;
  4. the safety supervisor (control/supervisor.py) checks the period and limits the command;
  5. the plant takes the supervised command and advances to t_{k+1} (its actuators add the delay,
     the saturation and the current-loop lag).
A non-finite measurement, estimate or command, a failed estimator or controller, or a limit of the
supervisor stops the robot in that period: the supervisor latches the stop and applies its stop law
(zero torque or braking), the estimator and controller are no longer run, the loop goes on for the
supervisor's hold_time so that the log shows the stop, and ends with result "emergency stop: <cause>"
and ``Log.estop`` = {"time_s", "cause", "code", "values"}.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..control.supervisor import (
    SUP_CONTROLLER_ERROR, SUP_CONTROLLER_FAILED, SUP_ESTIMATOR_FAILED, Supervisor, SupervisorLimits,
    supervised_estimates,
)
from ..plant.base import PLANT_OK, STATUS_NAMES
from ..validation import check_reference

RESULT_OK = "ok"
RESULT_NONFINITE_MEASUREMENT = "non-finite measurement"
RESULT_NONFINITE_COMMAND = "non-finite command"
RESULT_ESTIMATOR_FAILED = "state estimator failed (forward kinematics of the encoder angles)"
RESULT_SINGULAR_CONTROL = "controller met a singular pose (J_m rank-deficient at the measured pose)"
RESULT_ESTOP = "emergency stop"
"""A run the supervisor stopped: its result is "emergency stop: <cause>"."""


def qualname(obj) -> str:
    """``module.Class`` of an object: how a stop names the controller or estimator that failed."""
    cls = type(obj)
    return f"{cls.__module__}.{cls.__qualname__}"


def _short(v, width: int = 60) -> str:
    r = repr(v)
    return r if len(r) <= width else r[:width - 3] + "..."


def as_command(c, n: int) -> tuple[np.ndarray | None, str | None]:
    """A controller's output as the torque vector (n,) [N.m], or (None, what is wrong with it): not
    None, a string, a scalar or another shape. Non-finite values pass: the supervisor's
    non-finite-command check names the element."""
    if c is None:
        return None, "returned None, expected one torque per joint"
    if isinstance(c, (str, bytes)):
        return None, f"returned a {type(c).__name__} ({_short(c)}), expected one torque per joint"
    try:
        a = np.asarray(c, dtype=float)
    except (TypeError, ValueError):
        return None, f"returned {type(c).__name__} {_short(c)}, expected one number per joint"
    if a.shape != (n,):
        return None, f"returned shape {a.shape} ({_short(c)}), expected ({n},): one torque per joint"
    return a, None


class FailedController:
    """Stands for a controller (or its estimator) that could not be built, e.g. a plug-in whose
    factory raised: ``simulate`` stops its run in the first period with ``detail`` as the cause, so
    that the scenario's other runs are kept."""

    def __init__(self, detail: str):
        self.detail = str(detail)

    def reset(self):
        raise RuntimeError(self.detail)

    def signals(self):
        return {}


def raised(obj, method: str, e: Exception) -> str:
    """The stop's words for an exception of a controller's or estimator's method."""
    if isinstance(obj, FailedController):
        return obj.detail
    return f"{qualname(obj)}.{method} raised {type(e).__name__}: {e}"


def default_supervisor(plant) -> Supervisor:
    """The supervisor a run gets when it is given none: the drives' torque limit and the robot's joint
    limits, nothing else switched on (a scenario's [supervisor] table sets the rest)."""
    lim = SupervisorLimits(torque_limit=plant.torque_limit, joint_limits=plant.robot.params.joint_limits)
    return Supervisor(lim, plant.n_joints, plant.Ts)


def supervision_arguments(supervisor: Supervisor | None, plant, controller):
    """(supervisor, lim vector, state, n_theta, theta_lo, theta_hi, hold periods) for a compiled loop;
    the supervisor is reset (a run starts unlatched)."""
    sup = supervisor if supervisor is not None else default_supervisor(plant)
    if sup.n != plant.n_joints:
        raise ValueError(f"the supervisor watches {sup.n} joints, the plant has {plant.n_joints}")
    est = supervised_estimates(controller)
    m = 0 if est is None else est[0].shape[0]
    sup.reset()
    sup.resize(m)
    lo, hi = (np.zeros(0), np.zeros(0)) if est is None else (est[1], est[2])
    hold_n = int(round(sup.limits.hold_time / plant.Ts))
    return sup, sup.limits.vector(), sup.state, m, lo, hi, hold_n


def finish_supervised(log: "Log", sup: Supervisor) -> None:
    """Record the supervisor's stop (if any) and warnings in the log; a stop is the run's result (a
    plant failure during the stop's hold is added to it)."""
    log.estop = sup.record
    log.warnings = sup.warnings
    if log.estop is not None:
        after = "" if log.result == RESULT_OK else f"; then {log.result}"
        log.result = f"{RESULT_ESTOP}: {log.estop['cause']}{after}"


class _Estimates:
    """Stands for the controller when the supervisor is sized: its estimates, taken once (a plug-in's
    ``supervised_estimates`` may raise, and is called under guard)."""

    def __init__(self, est):
        if est is not None:
            est = tuple(np.ascontiguousarray(a, dtype=float).reshape(-1) for a in est)
            if len(est) != 3 or len({a.shape for a in est}) != 1:
                raise ValueError("expected (theta, theta_lo, theta_hi), three vectors of one size")
        self.values = est

    def supervised_estimates(self):
        return self.values


def _estimate(observer, q_m, size: int, t: float, sup) -> np.ndarray:
    """The observer's estimate (size,), or NaNs and a latched SUP_CONTROLLER_ERROR when it raised or
    returned something else."""
    try:
        est = np.asarray(observer.update(q_m), dtype=float)
    except Exception as e:  # noqa: BLE001 - a user's estimator: any error is its stop
        sup.trigger(SUP_CONTROLLER_ERROR, t, detail=raised(observer, "update", e))
        return np.full(size, np.nan)
    if est.shape != (size,):
        sup.trigger(SUP_CONTROLLER_ERROR, t, detail=f"{qualname(observer)}.update returned shape {est.shape}, "
                                                     f"expected ({size},)")
        return np.full(size, np.nan)
    return est


def _controller_step(controller, q_m, est, ref, zeros, t, sup, log, internals, k) -> np.ndarray:
    """One period of the controller: its command (n,) [N.m], logged with its signals; ``zeros`` (the
    loop's) and a latched stop when it failed (singular pose: SUP_CONTROLLER_FAILED; raised or returned
    no torque vector: SUP_CONTROLLER_ERROR)."""
    n = zeros.shape[0]
    try:
        c = controller.step(q_m, est, ref)
    except Exception as e:  # noqa: BLE001
        sup.trigger(SUP_CONTROLLER_ERROR, t, detail=raised(controller, "step", e))
        return zeros
    if getattr(controller, "status", 0) != 0:
        sup.trigger(SUP_CONTROLLER_FAILED, t)
        return zeros
    u, why = as_command(c, n)
    if why is not None:
        sup.trigger(SUP_CONTROLLER_ERROR, t, detail=f"{qualname(controller)}.step {why}")
        return zeros
    log.tau_cmd[k] = u
    try:
        for name, v in controller.signals().items():
            internals[name][k] = v
    except Exception as e:  # noqa: BLE001 - a signal of another size or name than at the start
        sup.trigger(SUP_CONTROLLER_ERROR, t, detail=raised(controller, "signals", e))
    return u


@dataclass
class RefSample:
    """The references of one control period (row views of a Reference)."""

    x: np.ndarray
    xd: np.ndarray
    xdd: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray


@dataclass
class Log:
    """Signals of one closed-loop run, one row per control period (SI units).

    Joint-velocity observers (PAR2) fill qd_est; Cartesian estimators (the Delta family's FK
    and differentiation) fill x_est and xd_est. Fields a run does not produce stay None.
    """

    t: np.ndarray
    q_ref: np.ndarray
    qd_ref: np.ndarray
    x_ref: np.ndarray
    xdd_ref: np.ndarray
    q_meas: np.ndarray
    q_true: np.ndarray
    qd_true: np.ndarray
    tau_cmd: np.ndarray
    tau_applied: np.ndarray
    x_true: np.ndarray
    xdd_true: np.ndarray
    work: np.ndarray
    qd_est: np.ndarray | None = None
    xd_ref: np.ndarray | None = None
    xd_true: np.ndarray | None = None
    x_est: np.ndarray | None = None
    xd_est: np.ndarray | None = None
    internals: dict[str, np.ndarray] = field(default_factory=dict)
    result: str = RESULT_OK
    n_steps: int = 0
    saturated: bool = False
    estop: dict | None = None
    """The supervisor's stop: {"time_s", "cause", "code", "values"}, or None."""
    warnings: tuple[str, ...] = ()
    """The supervisor's warnings (e.g. an adaptive estimate pinned at a bound)."""
    fault_events: list = field(default_factory=list)
    """Faults injected into the plant during the run (``FaultyPlant.events``), in order."""

    @property
    def ok(self) -> bool:
        return self.result == RESULT_OK

    def columns(self) -> dict[str, np.ndarray]:
        """Flat named columns (e.g. q_ref_1, q_ref_2, ...) of the first n_steps rows."""
        n = self.n_steps
        cols = {"t": self.t[:n]}
        for name in ("q_ref", "qd_ref", "x_ref", "xd_ref", "xdd_ref", "q_meas", "q_true", "qd_est", "qd_true",
                     "tau_cmd", "tau_applied", "x_true", "xd_true", "xdd_true", "x_est", "xd_est"):
            if getattr(self, name) is None:
                continue
            a = getattr(self, name)[:n]
            for j in range(a.shape[1]):
                cols[f"{name}_{j + 1}"] = a[:, j]
        cols["work"] = self.work[:n]
        for name, a in self.internals.items():
            for j in range(a.shape[1]):
                cols[f"{name}_{j + 1}"] = a[:n, j]
        return cols


def simulate(plant, observer, controller, reference, *, q0=None, progress=None, supervisor=None) -> Log:
    """Run ``controller`` with ``observer`` on ``plant`` along ``reference`` (a Reference on the
    control grid, spacing plant.Ts), through ``supervisor`` (a Supervisor; None: the plant's
    torque limit and the robot's joint limits). The plant starts at rest at the first reference
    sample.

    This is the readable loop over Python objects (any Plant, observer and controller with the
    documented methods; e.g. a real robot's I/O). ``simulate_delta`` and ``simulate_par2`` are its
    compiled twins and give the same signals.

    The supervisor reads the encoders' backward difference as joint velocity where the observer is
    Cartesian (the Delta family), the observer's estimate otherwise, and the encoders' difference
    once stopped (the observer is no longer run).

    ``q0``: start the plant at rest at these joint angles instead (e.g. off the reference).
    ``progress``: optional callable(k, n) called about twice a second (and at least every 500 periods).

    Raises ConfigError before the loop if the reference is not on the plant's control grid
    (np.diff(reference.t) != plant.Ts, within a relative 1e-9), has a non-finite value, or does
    not have the plant's number of joints (``pkmlab.validation.check_reference``).
    """
    check_reference(reference, plant.Ts, plant.n_joints)
    N = len(reference)
    n = plant.n_joints
    m = reference.x.shape[1]
    Ts = plant.Ts
    cartesian = getattr(observer, "cartesian", False)
    z = lambda k: np.full((N, k), np.nan)  # noqa: E731 - rows past a safe stop stay NaN
    log = Log(
        t=reference.t.copy(), q_ref=reference.q, qd_ref=reference.qd, x_ref=reference.x, xdd_ref=reference.xdd,
        xd_ref=reference.xd, q_meas=z(n), q_true=z(n), qd_true=z(n), tau_cmd=z(n), tau_applied=z(n),
        x_true=z(m), xdd_true=z(m), work=np.full(N, np.nan),
    )
    if cartesian:
        log.x_est, log.xd_est = z(m), z(m)
    else:
        log.qd_est = z(n)
    if q0 is None:
        plant.reset(reference.q[0], reference.qd[0])
    else:
        plant.reset(np.asarray(q0, dtype=float), np.zeros(n))
    if plant.true_state().xd is not None:
        log.xd_true = z(m)
    # A controller or estimator that raises, or returns no torque vector, stops its own run through the
    # supervisor (SUP_CONTROLLER_ERROR, naming the object and what it did): the run is logged up to
    # there and written like any other stop. pkmlab's own objects never do (they run compiled).
    failed = None
    try:
        controller.reset()
    except Exception as e:  # noqa: BLE001 - a user's controller: any error is its stop
        failed = raised(controller, "reset", e)
    try:
        est0 = _Estimates(None if failed else supervised_estimates(controller))
    except Exception as e:  # noqa: BLE001
        failed, est0 = raised(controller, "supervised_estimates", e), _Estimates(None)
    sup, *_, hold_n = supervision_arguments(supervisor, plant, est0)
    q_prev = plant.measure().copy()
    if failed is None:
        try:
            observer.reset(q_prev.copy(), reference.qd[0])
        except Exception as e:  # noqa: BLE001
            failed = raised(observer, "reset", e)
    internals = {}
    if failed is None:
        try:
            internals = {k: np.full((N, np.size(v)), np.nan) for k, v in controller.signals().items()}
        except Exception as e:  # noqa: BLE001
            failed = raised(controller, "signals", e)
    if failed is not None:
        sup.trigger(SUP_CONTROLLER_ERROR, 0.0, detail=failed)
    log.internals = internals
    zeros = np.zeros(n)
    no_x = m != 3 or not cartesian
    stop_k = -1
    shown = time.perf_counter()
    for k in range(N):
        t = k * Ts
        ref = RefSample(reference.x[k], reference.xd[k], reference.xdd[k], reference.q[k], reference.qd[k],
                        reference.qdd[k])
        state = plant.true_state()
        q_m = plant.measure().copy()
        log.q_meas[k] = q_m
        log.q_true[k] = state.q
        log.qd_true[k] = state.qd
        log.tau_applied[k] = state.tau
        log.x_true[k] = state.x
        if log.xd_true is not None:
            log.xd_true[k] = state.xd
        log.xdd_true[k] = state.xdd
        log.work[k] = state.work
        log.n_steps = k + 1
        u = zeros
        qd_diff = (q_m - q_prev) / Ts  # the encoders' backward difference
        qd_sup = qd_diff
        x_est = None
        if not sup.stopped and np.all(np.isfinite(q_m)):  # a non-finite reading is the supervisor's to catch
            est = _estimate(observer, q_m, 2 * m if cartesian else n, t, sup)
            ok = True
            if cartesian:
                log.x_est[k] = est[:m]
                log.xd_est[k] = est[m:]
                ok = bool(np.all(np.isfinite(est)))
                x_est = None if no_x else est[:m]
            else:
                log.qd_est[k] = est
                qd_sup = est
            if sup.stopped:  # the estimator failed
                pass
            elif not ok:
                sup.trigger(SUP_ESTIMATOR_FAILED, t)
            else:
                u = _controller_step(controller, q_m, est, ref, zeros, t, sup, log, internals, k)
        if sup.stopped:
            qd_sup = qd_diff  # the observer is no longer trusted (nor run)
        try:
            est_b = None if sup.code == SUP_CONTROLLER_ERROR else _Estimates(supervised_estimates(controller)).values
        except Exception as e:  # noqa: BLE001
            sup.trigger(SUP_CONTROLLER_ERROR, t, detail=raised(controller, "supervised_estimates", e))
            est_b = None
        theta, bounds = (None, None) if est_b is None else (est_b[0], est_b[1:])
        try:
            tau = sup.step(t, q_m, qd_sup, ref.q, u, theta, bounds, x_est)
        except ValueError as e:  # the controller's estimates are not vectors of its bounds' size
            sup.trigger(SUP_CONTROLLER_ERROR, t, detail=f"{qualname(controller)}.supervised_estimates: {e}")
            tau = sup.step(t, q_m, qd_sup, ref.q, zeros, None, None, x_est)
        q_prev = q_m
        if sup.stopped and stop_k < 0:
            stop_k = k
        if k == N - 1 or (stop_k >= 0 and k - stop_k >= hold_n):
            break
        st = plant.step(tau)
        if st != PLANT_OK:
            log.result = STATUS_NAMES.get(st, f"plant status {st}")
            break
        if progress is not None and k % 500 == 0 or k % 10 == 0 and progress is not None and \
                time.perf_counter() - shown > 0.5:  # a slow plug-in still shows its progress
            shown = time.perf_counter()
            progress(k, N)
    log.saturated = bool(plant.saturated)
    finish_supervised(log, sup)
    return log
