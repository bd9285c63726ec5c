"""The digital closed loop: sample -> estimate -> control -> (delay, saturate, lag) -> integrate.

Every control period k (t_k = k Ts):
  1. the encoders are read (plant.measure), quantised, at t_k;
  2. the observer turns them into a velocity estimate;
  3. the controller computes the torque command from the measurement, the estimate and the
     reference at t_k;
  4. the plant takes the command and advances to t_{k+1} (its actuators add the delay, the
     saturation and the current-loop lag).
A non-finite measurement or command stops the loop safely (no torque is sent) with an explicit
result code; the log keeps everything up to the stop.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..plant.base import PLANT_OK, STATUS_NAMES
from ..validation import check_reference

RESULT_OK = "ok"
RESULT_NONFINITE_MEASUREMENT = "non-finite measurement"
RESULT_NONFINITE_COMMAND = "non-finite command"
RESULT_ESTIMATOR_FAILED = "state estimator failed (forward kinematics of the encoder angles)"
RESULT_SINGULAR_CONTROL = "controller met a singular pose (J_m rank-deficient at the measured pose)"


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


def simulate(plant, observer, controller, reference, *, q0=None, progress=None) -> Log:
    """Run ``controller`` with ``observer`` on ``plant`` along ``reference`` (a Reference on the
    control grid, spacing plant.Ts). The plant starts at rest at the first reference sample.

    This is the readable loop over Python objects (any Plant, observer and controller with the
    documented methods; e.g. a real robot's I/O). ``simulate_delta`` is its compiled twin for
    the Delta family and gives the same signals.

    ``q0``: start the plant at rest at these joint angles instead (e.g. off the reference).
    ``progress``: optional callable(k, n) called every 500 periods.

    Raises ConfigError before the loop if the reference is not on the plant's control grid
    (np.diff(reference.t) != plant.Ts, within a relative 1e-9), has a non-finite value, or does
    not have the plant's number of joints (``pkmlab.validation.check_reference``).
    """
    check_reference(reference, plant.Ts, plant.n_joints)
    N = len(reference)
    n = plant.n_joints
    m = reference.x.shape[1]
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
    controller.reset()
    observer.reset(plant.measure().copy(), reference.qd[0])
    internals = {k: np.full((N, np.size(v)), np.nan) for k, v in controller.signals().items()}
    log.internals = internals
    for k in range(N):
        ref = RefSample(reference.x[k], reference.xd[k], reference.xdd[k], reference.q[k], reference.qd[k],
                        reference.qdd[k])
        state = plant.true_state()
        q_m = plant.measure()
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
        if not np.all(np.isfinite(q_m)):
            log.result = RESULT_NONFINITE_MEASUREMENT
            break
        est = observer.update(q_m)
        if cartesian:
            log.x_est[k] = est[:m]
            log.xd_est[k] = est[m:]
            if not np.all(np.isfinite(est)):
                log.result = RESULT_ESTIMATOR_FAILED
                break
        else:
            log.qd_est[k] = est
        u = controller.step(q_m, est, ref)
        if getattr(controller, "status", 0) != 0:
            log.result = RESULT_SINGULAR_CONTROL
            break
        if not np.all(np.isfinite(u)):
            log.result = RESULT_NONFINITE_COMMAND
            break
        log.tau_cmd[k] = u
        for name, v in controller.signals().items():
            internals[name][k] = v
        if k == N - 1:
            break
        st = plant.step(u)
        if st != PLANT_OK:
            log.result = STATUS_NAMES.get(st, f"plant status {st}")
            break
        if progress is not None and k % 500 == 0:
            progress(k, N)
    log.saturated = bool(plant.saturated)
    return log
