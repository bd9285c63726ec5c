"""The closed loop of a Delta-family robot, compiled: plant sub-steps, encoders, FK and
differentiation, controller, actuators and logging in one numba loop.

It composes the same kernels the Python objects call one period at a time
(``DeltaFamilyPlant.step`` or ``ElasticDeltaPlant.step``, ``FKDifferentiator.update``,
``DualSpace*.step``), in the order of ``simulate`` (see closed_loop.py), so both give the same
signals (tested); this one runs a 10 kHz R4 period in microseconds instead of the Python loop's
tens of microseconds. One loop serves both plants: ``elastic`` picks the plant's kernels and
where its state keeps what the encoders read (the motor angles theta of the elastic plant, the
joint angles of the rigid one), the applied torques and the work.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from ..control.dual_space import dual_space_step
from ..control.supervisor import SUP_CONTROLLER_FAILED, SUP_ESTIMATOR_FAILED, latch_external, supervise_kernel
from ..estimation.cartesian import fk_differentiator_update
from ..plant.base import PLANT_OK, STATUS_NAMES
from ..plant.delta_plant import DeltaFamilyPlant, current_loop_factors, delta_advance, delta_outputs
from ..plant.elastic import ElasticDeltaPlant
from ..plant.fault_kernels import HISTORY, fault_command, fault_kinds, fault_reading
from ..plant.faults import FaultyPlant, PackedFaults
from ..plant.drive_errors import packed_end
from ..plant.elastic_kernels import E_STRUCT, elastic_delta_advance, elastic_delta_outputs
from ..plant.structure import S_Y, rigid_offset
from ..plant.hardware import drive_command, quantize
from ..errors import ConfigError
from ..robots.delta_dynamics import leg_scratch
from ..robots.delta_kinematics import fk_kernel
from ..robots.delta_parameters import OK
from ..validation import check_reference
from .closed_loop import RESULT_OK, Log, finish_supervised, supervision_arguments

LOOP_ESTOP = 20
# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_kinematics.py, "Compiled kernels".


@njit(cache=True, _nrt=False)
def _outputs(elastic, p, e, y, R, q, qd, xdd, K, W):
    """The plant's outputs (joint or arm angles q, their velocities qd, plate acceleration xdd) at y:
    ``elastic_delta_outputs``, or for the rigid plant ``delta_outputs`` (e: ``rigid_vector``, with or
    without a passive-joint friction after the drive errors)."""
    if elastic:
        return elastic_delta_outputs(p, e, y, R, q, qd, xdd, K, W)
    return delta_outputs(p, e, y, q, qd, xdd, K, W)


@njit(cache=True, _nrt=False)
def _advance(elastic, p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, R, W):
    """One control period of the plant under the drives' output cmd: ``elastic_delta_advance``, or
    ``delta_advance`` (with or without a passive-joint friction in e)."""
    if elastic:
        return elastic_delta_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, R, W)
    return delta_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, tau, W)


@njit(cache=True)
def delta_closed_loop(elastic, p_true, e, R, p_model, kind, gains, cstate, Ts, nsub, tc, lim, delay, quantum, noise,
                      a_filt, y, Xr, Xdr, Xddr, Qr, Qdr, Qddr, sup_lim, sup_state, n_theta, th_lo, th_hi, hold_n,
                      L_qm, L_q, L_qd, L_x, L_xd, L_xdd, L_xe, L_xde, L_u, L_tau, L_work, L_int,
                      F_i, F_v, F_z, F_pk, F_pp, F_pe):
    """Run len(Xr) control periods from the plant state y, updated in place: rigid (elastic False:
    y = [x, x', tau, work] (7 + n,), p_true the true robot's packed vector, e its drive errors
    (``rigid_vector``), R unused; or with a passive-joint friction after the drive errors in e,
    y = [x, x', tau, work, loss]; with a plate mount (plant/structure.py) at the end of e, y = [x, x', tau,
    work, loss, u, u'] and p_true the chain's, the logged plate the plate body's x + u) or elastic
    (y = [x, x', theta, theta', tau, work, loss] (8 + 3n,), p_true the arm-side robot's vector, e
    the elastic vector + the drive errors (+ the passive-joint friction's), R (3, n) the reference
    angles of ``elastic_delta_derivative``, updated).

    noise (N + 1 or 1, n): encoder noise [rad] of the reset reading and of each period (one row of
    zeros: none). Every period the supervisor (control/supervisor.py: sup_lim its limits vector,
    sup_state its state, updated in place; the first n_theta entries of cstate are the adaptive
    estimates, bounded by th_lo, th_hi) turns the controller's command into the torque sent to the
    drives. Once it has stopped (any cause, the estimator's and the controller's failures included)
    the estimator and the controller are no longer run; the stop law is applied for hold_n more
    periods, then the run ends. The L_* arrays (N rows) receive the log (L_q, L_qd: the joint
    angles and velocities, the arm's for the elastic plant; L_qm: the encoders; L_u: the
    controller's command, NaN once stopped). F_*: the injected faults (plant/faults.py,
    ``PackedFaults.arrays``; none: empty), applied as ``FaultyPlant`` does (plant/fault_kernels.py): to
    every reading, to the command the drives receive, and a payload change as p_true and e replaced by
    F_pp[i], F_pe[i] (in place: pass copies) before period F_pk[i] is advanced. Returns (code, n_steps,
    saturated, fault_saturated): code 0 = ok, plant statuses 1-3, LOOP_ESTOP (the stop is in
    sup_state); fault_saturated: a command a fault changed reached the limit."""
    N = Xr.shape[0]
    n = Qr.shape[1]
    m = y.shape[0]
    it = 6 + 2 * n if elastic else 6  # the applied torques in y; the work follows them
    so = int(e[E_STRUCT]) if elastic else rigid_offset(e, packed_end(e, 0, n))  # a plate mount (plant/structure.py)
    yo = int(e[so + S_Y]) if so else 0  # then the true plate is the plate body, x + y[yo:yo + 3]
    K = np.empty(4 * m)
    Wp = leg_scratch(n)
    yt = np.empty(m)
    tau0 = np.empty(n)
    taus = np.empty(n)
    q = np.empty(n)
    qd = np.empty(n)
    xdd = np.empty(3)
    qm = np.empty(n)
    qm_prev = np.empty(n)
    qd_sup = np.empty(n)  # the joint velocity the supervisor reads: the encoders' backward difference
    u = np.empty(n)
    tau_s = np.zeros(n)
    tau_prev = np.zeros(n)
    cmd = np.empty(n)
    Jc = np.empty((n, 3))
    Hc = np.empty((n, 3))
    ze = np.empty(6)  # the estimate [x, x'], as the controller reads it
    xe = ze[0:3]
    xde = ze[3:6]
    xprev = np.empty(3)
    fC = np.empty((n, 4))  # fk_solve's scratch
    fA = np.empty((3, 3))
    fAm = np.empty((3, 3))
    fg = np.empty(3)
    fd = np.empty(3)
    fx = np.empty(3)
    theta = cstate[0:n_theta]
    ftab = np.empty(2 * nsub + 1)
    current_loop_factors(tc, Ts / nsub, nsub, ftab)
    dl = max(delay, 1)
    queue = np.empty((dl, n))
    for j in range(dl):
        for i in range(n):
            queue[j, i] = y[it + i]  # the drives start holding the plate
    head = 0
    saturated = False
    f_enc, f_act = fault_kinds(F_i)
    f_last = np.empty(n)  # the faults' state: the previous raw reading, the frozen readings, ...
    f_hold = np.empty((F_i.shape[0], n))
    f_on = np.zeros(F_i.shape[0], np.bool_)
    f_hist = np.empty((HISTORY, n))  # ... the supervised commands
    f_hold0 = np.empty(n)
    f_cmd = np.empty(n)
    for i in range(n):
        f_hold0[i] = y[it + i]
    f_sat = False
    f_ip = 0  # the next payload change
    st = _outputs(elastic, p_true, e, y, R, q, qd, xdd, K, Wp)
    if st != OK:
        return st, 0, saturated, f_sat
    enc = y[6:6 + n] if elastic else q  # what the encoders read: the motor angles, or the joint angles
    noisy = noise.shape[0] == N + 1  # row 0: the reading the estimator is reset with, row k + 1: period k
    inv_Ts = 1.0 / Ts
    quantize(enc, quantum, noise[0], qm)
    if f_enc:
        fault_reading(F_i, F_v, F_z, 0, 0, qm, f_last, f_hold, f_on)
    st = fk_kernel(p_model, qm, xprev, False, xe)  # estimator reset: cold-start FK, at rest on the reference
    if st != OK:
        latch_external(sup_state, SUP_ESTIMATOR_FAILED, 0.0, np.nan)
    for c in range(3):
        xde[c] = Xdr[0, c]
    for i in range(n):
        qm_prev[i] = qm[i]
    # this period's references and noise, copied: a row view (Xr[k]) passed to a kernel costs an atomic
    # reference count up and down, ~20 ns each, for 8 rows a period
    xr, xdr, xddr = np.empty(3), np.empty(3), np.empty(3)
    qr, qdr, qddr, nz = np.empty(n), np.empty(n), np.empty(n), np.empty(n)
    stop_k = -1
    for k in range(N):
        t = k * Ts
        kn = k + 1 if noisy else 0
        for i in range(n):
            nz[i] = noise[kn, i]
            qr[i] = Qr[k, i]
            qdr[i] = Qdr[k, i]
            qddr[i] = Qddr[k, i]
        for c in range(3):
            xr[c] = Xr[k, c]
            xdr[c] = Xdr[k, c]
            xddr[c] = Xddr[k, c]
        quantize(enc, quantum, nz, qm)
        if f_enc:
            fault_reading(F_i, F_v, F_z, k + 1, k, qm, f_last, f_hold, f_on)
        for i in range(n):
            L_qm[k, i] = qm[i]
            L_q[k, i] = q[i]
            L_qd[k, i] = qd[i]
            L_tau[k, i] = y[it + i]
        for c in range(3):
            if yo:
                L_x[k, c] = y[c] + y[yo + c]
                L_xd[k, c] = y[3 + c] + y[yo + 3 + c]
            else:
                L_x[k, c] = y[c]
                L_xd[k, c] = y[3 + c]
            L_xdd[k, c] = xdd[c]
        L_work[k] = y[it + n]
        running = sup_state[0] == 0.0
        finite = True
        for i in range(n):
            if not np.isfinite(qm[i]):
                finite = False
        if running and finite:  # a non-finite reading is the supervisor's to catch, below
            st = fk_differentiator_update(p_model, qm, inv_Ts, a_filt, xe, xde, xprev, fC, fA, fAm, fg, fd, fx)
            if st != OK:
                latch_external(sup_state, SUP_ESTIMATOR_FAILED, t, np.nan)
            else:
                for c in range(3):
                    L_xe[k, c] = xe[c]
                    L_xde[k, c] = xde[c]
                st = dual_space_step(kind, p_model, gains, cstate, qm, ze, xr, xdr, xddr, qr, qdr, qddr, Ts, Jc, Hc, u)
                if st != OK:
                    latch_external(sup_state, SUP_CONTROLLER_FAILED, t, np.nan)
                else:
                    for i in range(n):
                        L_u[k, i] = u[i]
                    for j in range(L_int.shape[1]):
                        L_int[k, j] = cstate[j]
        for i in range(n):
            qd_sup[i] = (qm[i] - qm_prev[i]) / Ts  # simulate's (q_m - q_prev) / Ts, bit for bit (not x inv_Ts)
        if sup_state[0] != 0.0:
            for i in range(n):
                u[i] = 0.0  # not read by a latched supervisor
        code = supervise_kernel(sup_lim, sup_state, t, qm, qd_sup, qr, xe, theta, th_lo, th_hi, u, tau_prev, Ts, tau_s)
        for i in range(n):
            tau_prev[i] = tau_s[i]
            qm_prev[i] = qm[i]
        if code != 0 and stop_k < 0:
            stop_k = k
        if k == N - 1 or (stop_k >= 0 and k - stop_k >= hold_n):
            return (LOOP_ESTOP if stop_k >= 0 else OK), k + 1, saturated, f_sat
        if f_act:
            f_sat = fault_command(F_i, F_v, k, delay, lim, tau_s, f_hist, f_hold0, f_cmd) or f_sat
            head, sat = drive_command(f_cmd, lim, delay, queue, head, cmd)
        else:
            head, sat = drive_command(tau_s, lim, delay, queue, head, cmd)
        saturated = saturated or sat
        if f_ip < F_pk.shape[0] and F_pk[f_ip] == k:  # set_payload: the new vectors, their outputs (and K)
            for i in range(p_true.shape[0]):
                p_true[i] = F_pp[f_ip, i]
            for i in range(e.shape[0]):
                e[i] = F_pe[f_ip, i]
            f_ip += 1
            _outputs(elastic, p_true, e, y, R, q, qd, xdd, K, Wp)
        st = _advance(elastic, p_true, e, y, cmd, ftab, Ts / nsub, nsub, K, yt, tau0, taus, R, Wp)
        if st == PLANT_OK:
            st = _outputs(elastic, p_true, e, y, R, q, qd, xdd, K, Wp)
        if st != PLANT_OK:
            return st, k + 1, saturated, f_sat
    return OK, N, saturated, f_sat


def _vectors(plant):
    """(p, e): the packed vectors the loop's plant kernels read (``set_payload`` replaces them): the
    arm-side robot's and the elastic vector for the elastic plant, the robot's (or with a plate mount the
    chain's) and the drive errors' for the rigid one."""
    return (plant._pa, plant._e) if isinstance(plant, ElasticDeltaPlant) else (plant._p, plant._e)


def simulate_delta(plant, observer, controller, reference, supervisor=None) -> Log:
    """The compiled equivalent of ``simulate(plant, observer, controller, reference, supervisor=...)``
    for a DeltaFamilyPlant or an ElasticDeltaPlant, an FKDifferentiator and a dual-space controller
    (or DeltaJointPD).

    The plant starts at rest at the first reference point, holding it against gravity; the
    plant's state vector is left as the run ends. Same Log as ``simulate`` (x_est, xd_est
    filled; for the elastic plant q_true, qd_true are the arm's, q_meas the motor encoders'; with a plate
    mount, plant/structure.py, x_true, xd_true, xdd_true are the plate body's).
    The reference is checked as by ``simulate`` (ConfigError off the plant's control grid or
    non-finite). A FaultyPlant around one of these plants runs its faults in the loop (plant/faults.py)
    and gets its ``events``.
    """
    faulty = plant if isinstance(plant, FaultyPlant) else None
    if faulty is None and isinstance(plant, ElasticDeltaPlant) and plant._rigid is not None:
        return simulate_delta(plant._rigid, observer, controller, reference, supervisor)  # the rigid plant itself
    if faulty is not None:
        plant = faulty.inner
        if isinstance(plant, ElasticDeltaPlant) and plant._rigid is not None:
            plant = plant._rigid  # the rigid plant itself; the wrapper resets and re-payloads it through the elastic
    if not isinstance(plant, (DeltaFamilyPlant, ElasticDeltaPlant)):
        raise TypeError(f"simulate_delta runs a DeltaFamilyPlant or an ElasticDeltaPlant, not {type(plant).__name__}")
    elastic = isinstance(plant, ElasticDeltaPlant)
    check_reference(reference, plant.Ts)
    N = len(reference)
    n = plant.n_joints
    if reference.q.shape[1] != n:
        raise ConfigError(f"reference has {reference.q.shape[1]} joints, the plant {n}")
    if plant.actuator.delay_samples > 64:
        raise ValueError("delay_samples above 64 control periods is not supported")
    (plant if faulty is None else faulty).reset_cartesian(reference.x[0], reference.xd[0])  # (a payload at 0 first)
    controller.reset()
    enc = plant.encoder
    if enc.noise_counts > 0:
        noise = plant.rng.normal(0.0, enc.noise_counts * enc.quantum, (N + 1, n))  # reset reading + N periods
    else:
        noise = np.zeros((1, n))
    nan = lambda *s: np.full(s, np.nan)  # noqa: E731 - rows past a safe stop stay NaN
    log = Log(
        t=reference.t.copy(), q_ref=reference.q, qd_ref=reference.qd, x_ref=reference.x, xdd_ref=reference.xdd,
        xd_ref=reference.xd, q_meas=nan(N, n), q_true=nan(N, n), qd_true=nan(N, n), tau_cmd=nan(N, n),
        tau_applied=nan(N, n), x_true=nan(N, 3), xd_true=nan(N, 3), xdd_true=nan(N, 3), work=nan(N),
        x_est=nan(N, 3), xd_est=nan(N, 3),
    )
    sig = controller.signals()
    n_int = sum(np.size(v) for v in sig.values())
    L_int = nan(N, max(n_int, 1))
    cstate = controller.state
    a = observer.params.smoothing(observer.Ts) if hasattr(observer, "params") else 0.0
    sup, sup_lim, sup_state, n_theta, lo, hi, hold_n = supervision_arguments(supervisor, plant, controller)
    p, e = _vectors(plant)
    R = plant._R if elastic else np.zeros((3, n))
    if faulty is None:
        F = PackedFaults.none(n, p, e)
    else:
        F = faulty.pack(N, plant, _vectors)
        if F.pay_k.size:
            p, e = p.copy(), e.copy()  # the loop swaps the payload's vectors in place
    code, n_steps, sat, f_sat = delta_closed_loop(
        elastic, p, e, R, controller.robot.p, controller.kind, controller._g, cstate, plant.Ts, plant.substeps,
        plant.actuator.current_loop_time_constant, plant.actuator.torque_limit, plant.actuator.delay_samples,
        enc.quantum, noise, a, plant.y, reference.x, reference.xd, reference.xdd, reference.q, reference.qd,
        reference.qdd, sup_lim, sup_state, n_theta, lo, hi, hold_n, log.q_meas, log.q_true, log.qd_true, log.x_true,
        log.xd_true, log.xdd_true, log.x_est, log.xd_est, log.tau_cmd, log.tau_applied, log.work, L_int, *F.arrays())
    if n_int:
        (name,) = sig.keys()
        log.internals = {name: L_int}
    log.n_steps = int(n_steps)
    log.saturated = bool(sat or f_sat)
    plant.drives.saturated = bool(sat)
    if faulty is not None:
        faulty.finish_compiled(int(n_steps), int(n_steps) - (code in (0, LOOP_ESTOP)), bool(f_sat))
    if code < 10:
        if elastic:
            plant._status = code
        else:
            plant.status = code
    log.result = RESULT_OK if code in (0, LOOP_ESTOP) else STATUS_NAMES.get(code, f"plant status {code}")
    finish_supervised(log, sup)
    return log
