"""The PAR2 closed loop, compiled: plant sub-steps, encoders, velocity observer, controller,
drives and logging in one numba loop.

It composes the kernels the Python objects call one period at a time (``Par2Plant.step`` or
``ElasticPar2Plant.step``, ``HighGainObserver.update`` / ``BackwardDifference.update``,
``JointPD.step`` / ``DualModeController.step``) in the order of ``simulate`` (closed_loop.py), so
both give the same signals (tests/test_reference_runs.py, tests/test_par2_loop.py,
tests/test_elastic_loops.py). ``elastic`` picks the plant's kernels and its state layout (the
encoders read the motor angles theta of the elastic plant, the joint angles of the rigid one).
"""

from __future__ import annotations

import numpy as np
from numba import njit

import math

from ..control.dual_mode import DualModeController, dual_mode_step, pack_gains
from ..control.supervisor import supervise_kernel
from ..control.pd import JointPD, pd_step
from ..estimation.velocity import BackwardDifference, HighGainObserver, backward_difference_update, hgo_update
from ..plant.base import PLANT_OK, STATUS_NAMES
from ..plant.hardware import drive_command, quantize
from ..plant.delta_plant import current_loop_factors
from ..plant.elastic import ElasticPar2Plant
from ..plant.elastic_kernels import elastic_par2_advance, elastic_par2_outputs
from ..plant.fault_kernels import HISTORY, fault_command, fault_kinds, fault_reading
from ..plant.faults import FaultyPlant, PackedFaults
from ..plant.par2_plant import Par2Plant, par2_advance, par2_driven_outputs
from ..validation import check_reference
from .closed_loop import RESULT_OK, Log, finish_supervised, supervision_arguments

CTRL_PD = 0
CTRL_DUAL_MODE = 1
OBS_HGO = 0
OBS_BD = 1
LOOP_ESTOP = 20

# packed gains: PD (kp, kd); Dual Mode: control.dual_mode.pack_gains


@njit(cache=True)
def par2_control_step(kind, g, a_nom, theta, Ts, q, qd_hat, q_d, qd_d, qdd_d, tau):
    """One period of controller ``kind`` (CTRL_PD or CTRL_DUAL_MODE) from its packed gains g."""
    if kind == CTRL_PD:
        pd_step(g[0], g[1], q, qd_hat, q_d, qd_d, tau)
    else:
        dual_mode_step(g, a_nom, theta, Ts, q, qd_hat, q_d, qd_d, qdd_d, tau)


@njit(cache=True)
def _outputs(elastic, p, e, y, x, xdd, K, R, J, Jd):
    """The plate position x and acceleration xdd at y: ``elastic_par2_outputs`` or ``par2_driven_outputs``
    (``par2_outputs`` under the drive errors in e; J[0]: its scratch)."""
    if elastic:
        return elastic_par2_outputs(p, e, y, x, xdd, K, R, J, Jd)
    return par2_driven_outputs(p, e, y, x, xdd, J[0])


@njit(cache=True)
def _advance(elastic, p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, R):
    """One control period of the plant under the drives' output cmd."""
    if elastic:
        return elastic_par2_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, R)
    return par2_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, R)


@njit(cache=True)
def par2_closed_loop(elastic, p, e, kind, g, a_nom, theta, obs, Phi, Gu, Gv, Ts, nsub, tc, lim, delay, quantum, noise,
                     y, Qr, Qdr, Qddr, sup_lim, sup_state, th_lo, th_hi, hold_n,
                     L_qm, L_q, L_qd, L_qde, L_x, L_xdd, L_u, L_tau, L_work, L_int, F_i, F_v, F_z, F_pk, F_pp, F_pe):
    """Run len(Qr) periods from the plant state y, updated in place: rigid (elastic False: y = [q, q',
    tau, work] (7,), or [q, q', tau, work, loss] (8,) with a passive-joint friction, p the robot's packed
    vector, e = ``Par2Plant._e``) or elastic (y = [q, q', theta, theta', tau, work, loss] (12,), p the
    arm-side robot's vector, e the elastic vector).

    obs: OBS_HGO (Phi, Gu, Gv: its discrete matrices) or OBS_BD. noise (N + 1 or 1, 2) [rad]. The
    supervisor (sup_lim, sup_state: see delta_closed_loop; the Dual Mode's ||theta|| is its one
    watched estimate, th_lo/th_hi of size 1, none for PD) reads the observer's velocity estimate, the
    encoders' backward difference once stopped. L_q, L_qd: the joint (arm) angles and velocities,
    L_qm: the encoders. F_*: the injected faults, as in ``delta_closed_loop`` (p and e swapped in place
    at a payload change). Returns (code, n_steps, saturated, fault_saturated): code 0 ok, plant
    statuses 1-3, LOOP_ESTOP."""
    N = Qr.shape[0]
    m = y.shape[0]
    it = 8 if elastic else 4  # the applied torques in y; the work follows them
    K = np.empty(4 * m)
    yt = np.empty(m)
    tau0 = np.empty(2)
    taus = np.empty(2)
    R = np.empty((5, 2))  # the PAR2 kernels' scratch (R_PF: the torques with the passive friction)
    J = np.empty((2, 2))
    Jd = np.empty((2, 2))
    ftab = np.empty(2 * nsub + 1)
    current_loop_factors(tc, Ts / nsub, nsub, ftab)
    x = np.empty(2)
    xdd = np.empty(2)
    qm = np.empty(2)
    qm_prev = np.empty(2)
    qd_hat = np.empty(2)
    qd_sup = np.empty(2)
    u = np.empty(2)
    tau_s = np.zeros(2)
    tau_prev = np.zeros(2)
    cmd = np.empty(2)
    z = np.empty((2, 2))
    q_prev = np.empty(2)
    no_x = np.empty(0)
    th_norm = np.zeros(th_lo.shape[0])
    dl = max(delay, 1)
    queue = np.empty((dl, 2))
    for j in range(dl):
        queue[j, 0] = y[it]
        queue[j, 1] = y[it + 1]
    head = 0
    saturated = False
    f_enc, f_act = fault_kinds(F_i)
    f_last = np.empty(2)  # the faults' state: the previous raw reading, the frozen readings, ...
    f_hold = np.empty((F_i.shape[0], 2))
    f_on = np.zeros(F_i.shape[0], np.bool_)
    f_hist = np.empty((HISTORY, 2))  # ... the supervised commands
    f_hold0 = np.empty(2)
    f_hold0[0] = y[it]
    f_hold0[1] = y[it + 1]
    f_cmd = np.empty(2)
    f_sat = False
    f_ip = 0  # the next payload change
    st = _outputs(elastic, p, e, y, x, xdd, K, R, J, Jd)
    if st != PLANT_OK:
        return st, 0, saturated, f_sat
    enc = y[4:6] if elastic else y[0:2]  # what the encoders read: the motor angles, or the joint angles
    noisy = noise.shape[0] == N + 1  # row 0: the reading the observer is reset with, row k + 1: period k
    inv_Ts = 1.0 / Ts
    quantize(enc, quantum, noise[0], qm)
    if f_enc:
        fault_reading(F_i, F_v, F_z, 0, 0, qm, f_last, f_hold, f_on)
    for i in range(2):  # observer reset, at rest on the reference
        z[0, i] = qm[i]
        z[1, i] = Qdr[0, i]
        q_prev[i] = qm[i]
        qm_prev[i] = qm[i]
    stop_k = -1
    for k in range(N):
        t = k * Ts
        quantize(enc, quantum, noise[k + 1 if noisy else 0], qm)
        if f_enc:
            fault_reading(F_i, F_v, F_z, k + 1, k, qm, f_last, f_hold, f_on)
        for i in range(2):
            L_qm[k, i] = qm[i]
            L_q[k, i] = y[i]
            L_qd[k, i] = y[2 + i]
            L_tau[k, i] = y[it + i]
            L_x[k, i] = x[i]
            L_xdd[k, i] = xdd[i]
        L_work[k] = y[it + 2]
        running = sup_state[0] == 0.0
        if running and np.isfinite(qm[0]) and np.isfinite(qm[1]):  # a non-finite reading: the supervisor's
            if obs == OBS_HGO:
                hgo_update(Phi, Gu, Gv, inv_Ts, z, q_prev, qm, qd_hat)
            else:
                backward_difference_update(inv_Ts, q_prev, qm, qd_hat)
            L_qde[k, 0] = qd_hat[0]
            L_qde[k, 1] = qd_hat[1]
            par2_control_step(kind, g, a_nom, theta, Ts, qm, qd_hat, Qr[k], Qdr[k], Qddr[k], u)
            L_u[k, 0] = u[0]
            L_u[k, 1] = u[1]
            for j in range(L_int.shape[1]):
                L_int[k, j] = a_nom[j] + theta[j]
            qd_sup[0] = qd_hat[0]
            qd_sup[1] = qd_hat[1]
            if th_norm.shape[0] == 1:
                th_norm[0] = math.sqrt(theta[0] ** 2 + theta[1] ** 2 + theta[2] ** 2 + theta[3] ** 2)
        else:
            u[0] = 0.0
            u[1] = 0.0
            running = False
        if not running:
            for i in range(2):
                qd_sup[i] = (qm[i] - qm_prev[i]) / Ts  # simulate's (q_m - q_prev) / Ts, bit for bit (not x inv_Ts)
        code = supervise_kernel(sup_lim, sup_state, t, qm, qd_sup, Qr[k], no_x, th_norm, th_lo, th_hi, u, tau_prev,
                                Ts, tau_s)
        for i in range(2):
            tau_prev[i] = tau_s[i]
            qm_prev[i] = qm[i]
        if code != 0 and stop_k < 0:
            stop_k = k
        if k == N - 1 or (stop_k >= 0 and k - stop_k >= hold_n):
            return (LOOP_ESTOP if stop_k >= 0 else PLANT_OK), k + 1, saturated, f_sat
        if f_act:
            f_sat = fault_command(F_i, F_v, k, delay, lim, tau_s, f_hist, f_hold0, f_cmd) or f_sat
            head, sat = drive_command(f_cmd, lim, delay, queue, head, cmd)
        else:
            head, sat = drive_command(tau_s, lim, delay, queue, head, cmd)
        saturated = saturated or sat
        if f_ip < F_pk.shape[0] and F_pk[f_ip] == k:  # set_payload: the new vectors and their outputs
            for i in range(p.shape[0]):
                p[i] = F_pp[f_ip, i]
            for i in range(e.shape[0]):
                e[i] = F_pe[f_ip, i]
            f_ip += 1
            _outputs(elastic, p, e, y, x, xdd, K, R, J, Jd)
        st = _advance(elastic, p, e, y, cmd, ftab, Ts / nsub, nsub, K, yt, tau0, taus, R)
        if st == PLANT_OK:
            st = _outputs(elastic, p, e, y, x, xdd, K, R, J, Jd)
        if st != PLANT_OK:
            return st, k + 1, saturated, f_sat
    return PLANT_OK, N, saturated, f_sat


def controller_arguments(controller) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
    """(kind, packed gains, a_nom, theta state) of a JointPD or DualModeController."""
    if isinstance(controller, JointPD):
        return CTRL_PD, np.array([controller.gains.kp, controller.gains.kd]), np.zeros(0), np.zeros(0)
    if isinstance(controller, DualModeController):
        return CTRL_DUAL_MODE, pack_gains(controller.gains, controller.model), controller._a_nom, controller.theta
    raise TypeError(f"simulate_par2 runs JointPD or DualModeController, not {type(controller).__name__}; "
                    "use simulate() for other controllers")


def _vectors(plant):
    """(p, e): the packed vectors the loop's plant kernels read (``set_payload`` replaces p): the
    arm-side robot's and the elastic vector for the elastic plant, the robot's and ``_e`` for the rigid."""
    return (plant._pa, plant._e) if isinstance(plant, ElasticPar2Plant) else (plant._p, plant._e)


def simulate_par2(plant, observer, controller, reference, supervisor=None) -> Log:
    """The compiled equivalent of ``simulate(plant, observer, controller, reference, supervisor=...)``
    for PAR2: a Par2Plant or an ElasticPar2Plant (q_true, qd_true: the arm's; q_meas: the motor
    encoders').

    The plant starts at rest at the first reference sample, holding against gravity (as
    ``simulate``); the controller's state is left as the run ends. The reference is checked as
    by ``simulate`` (ConfigError off the plant's control grid or non-finite). A FaultyPlant around one
    of these plants runs its faults in the loop (plant/faults.py) and gets its ``events``."""
    faulty = plant if isinstance(plant, FaultyPlant) else None
    if faulty is None and isinstance(plant, ElasticPar2Plant) and plant._rigid is not None:
        return simulate_par2(plant._rigid, observer, controller, reference, supervisor)  # the rigid plant itself
    if faulty is not None:
        plant = faulty.inner
        if isinstance(plant, ElasticPar2Plant) and plant._rigid is not None:
            plant = plant._rigid  # the rigid plant itself; the wrapper resets and re-payloads it through the elastic
    if not isinstance(plant, (Par2Plant, ElasticPar2Plant)):
        raise TypeError(f"simulate_par2 runs a Par2Plant or an ElasticPar2Plant, not {type(plant).__name__}")
    elastic = isinstance(plant, ElasticPar2Plant)
    check_reference(reference, plant.Ts, 2)
    N = len(reference)
    (plant if faulty is None else faulty).reset(reference.q[0], reference.qd[0])  # (a payload at 0 first)
    controller.reset()
    kind, g, a_nom, theta = controller_arguments(controller)
    if isinstance(observer, HighGainObserver):
        obs, Phi, Gu, Gv = OBS_HGO, observer.Phi, observer.Gu, observer.Gv
    elif isinstance(observer, BackwardDifference):
        obs, Phi, Gu, Gv = OBS_BD, np.zeros((2, 2)), np.zeros(2), np.zeros(2)
    else:
        raise TypeError(f"simulate_par2 runs the HGO or the backward difference, not {type(observer).__name__}")
    enc = plant.encoder
    # the Python loop reads the encoders once to reset the observer, then once per period
    noise = plant.rng.normal(0.0, enc.noise_counts * enc.quantum, (N + 1, 2)) if enc.noise_counts > 0 else np.zeros((1, 2))
    nan = lambda *s: np.full(s, np.nan)  # noqa: E731 - rows past a safe stop stay NaN
    log = Log(
        t=reference.t.copy(), q_ref=reference.q, qd_ref=reference.qd, x_ref=reference.x, xdd_ref=reference.xdd,
        xd_ref=reference.xd, q_meas=nan(N, 2), q_true=nan(N, 2), qd_true=nan(N, 2), tau_cmd=nan(N, 2),
        tau_applied=nan(N, 2), x_true=nan(N, 2), xdd_true=nan(N, 2), work=nan(N), qd_est=nan(N, 2),
    )
    L_int = nan(N, a_nom.size) if a_nom.size else nan(N, 0)
    act = plant.actuator
    sup, sup_lim, sup_state, _, lo, hi, hold_n = supervision_arguments(supervisor, plant, controller)
    p, e = _vectors(plant)
    if faulty is None:
        F = PackedFaults.none(2, p, e)
    else:
        F = faulty.pack(N, plant, _vectors)
        if F.pay_k.size:
            p, e = p.copy(), e.copy()  # the loop swaps the payload's vectors in place
    code, n_steps, sat, f_sat = par2_closed_loop(
        elastic, p, e, kind, g, a_nom, theta, obs, Phi, Gu, Gv, plant.Ts, plant.substeps,
        act.current_loop_time_constant, act.torque_limit, act.delay_samples, enc.quantum, noise, plant.y,
        reference.q, reference.qd, reference.qdd, sup_lim, sup_state, lo, hi, hold_n, log.q_meas, log.q_true, log.qd_true, log.qd_est, log.x_true,
        log.xdd_true, log.tau_cmd, log.tau_applied, log.work, L_int, *F.arrays())
    if a_nom.size:
        log.internals = {"a_hat": L_int}
    log.n_steps = int(n_steps)
    log.saturated = bool(sat or f_sat)
    plant.drives.saturated = bool(sat)
    if faulty is not None:
        faulty.finish_compiled(int(n_steps), int(n_steps) - (code in (PLANT_OK, LOOP_ESTOP)), bool(f_sat))
    log.result = RESULT_OK if code in (PLANT_OK, LOOP_ESTOP) else STATUS_NAMES.get(code, f"plant status {code}")
    finish_supervised(log, sup)
    return log
