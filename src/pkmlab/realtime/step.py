"""One compiled call per real-time period for pkmlab's own blocks: observer + controller + supervisor
+ the ring-log row (issue 18).

``ControlLoop`` (realtime/loop.py) runs a period as Python calls of the blocks' objects: their
``update`` / ``step`` methods, the supervisor's argument checks, a ``RefSample`` and the ring-log
writes cost ~40-60 µs on the 2-core machine, against the ~3 µs of arithmetic in their kernels.
``CompiledStep`` does the same period in one numba call on the objects' own arrays (their state is
updated in place, so the objects stay what the Python path would leave), in the same order and with
the same kernels, so the signals are those of the Python path bit for bit (tests/test_realtime_step.py):

1. q'_diff = (q_k - q_{k-1}) / Ts, the supervisor's joint velocity once stopped;
2. if ``run`` (not stopped and no watchdog this period) and q_k is finite: the observer's estimate
   (FK + backward difference z_k = [x_k, x'_k] for the Delta family; the high-gain observer or the
   backward difference q'_k for the five-bar), a non-finite z_k latching SUP_ESTIMATOR_FAILED;
   then the controller's command (a failed dual-space step latching SUP_CONTROLLER_FAILED);

   ``periods``: how many control periods the reading q_k spans since the last fresh one (1 on
   time; ``ControlLoop`` counts them on a real link). 0: a stale reading (the hardware gave nothing
   new): q'_diff and the observer's estimate are held, not recomputed from a difference of zero,
   and the controller runs on them; m > 1: the differences in 1 and in the observers are over m Ts.
   Without it one missed STATE read as a stop then a double step: at R4's joint speeds the
   backward difference jumped to twice the speed and tripped the supervisor's velocity limit;
3. the supervisor's output tau_k (``supervise_kernel``) into ``tau`` (the loop writes it to the
   hardware; the same array every period);
4. row i of the ring log (i < 0: dropped): q_meas, the estimate, qd_sup, tau_cmd, tau_out and the
   controller's logged signal (theta_hat, a_hat), NaN where a block did not run.

The watchdog, the overrun count, the clock, the hardware's read/write and the truth columns stay in
the loop (Python). Nothing is allocated per call. Supported: a ``Supervisor`` with an
``FKDifferentiator`` and a dual-space controller (``DualSpaceFeedforward``, ``DualSpaceAdaptive``,
``DeltaJointPD``), or a ``HighGainObserver`` / ``BackwardDifference`` with ``JointPD`` or
``DualModeController``. ``CompiledStep.build`` returns None for anything else (a user's block): the
loop then keeps the Python path.

Units: s, rad, rad/s, m, m/s, N.m.
"""

from __future__ import annotations

import math
import time

import numpy as np
from numba import njit

from ..control.dual_mode import DualModeController, dual_mode_step
from ..control.dual_space import _DualSpaceBase, dual_space_step
from ..control.pd import JointPD, pd_step
from ..control.supervisor import SUP_CONTROLLER_FAILED, SUP_ESTIMATOR_FAILED, Supervisor, hold_stale_count, \
    latch_external, supervise_kernel
from ..estimation.cartesian import FKDifferentiator, fk_differentiator_update
from ..estimation.velocity import BackwardDifference, HighGainObserver, backward_difference_update, hgo_update, \
    hgo_update_over
from ..robots.delta_parameters import OK

OBS_HGO, OBS_BD = 0, 1
CTRL_PD, CTRL_DUAL_MODE = 0, 1
SIG_NONE, SIG_STATE, SIG_A_HAT = 0, 1, 2
"""The controller's logged signal: none, its state's first entries (theta_hat), a_nom + theta (a_hat)."""

# ``_nrt=False``: no reference counting in a kernel called every period (robots/delta_kinematics.py).


@njit(cache=True, _nrt=False)
def _finite(a) -> bool:
    for v in a:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True, _nrt=False)
def _differences(periods, q, q_prev, qd_diff, inv_Ts):
    """Step 1 over ``periods`` periods (0: q'_diff held); returns 1 / (periods Ts), the observers'."""
    if periods <= 0:
        return inv_Ts
    inv = inv_Ts / periods
    for a in range(q.shape[0]):
        qd_diff[a] = (q[a] - q_prev[a]) * inv
    return inv


@njit(cache=True, _nrt=False)
def _supervise_and_log(periods, t_k, j, q, q_prev, qd_sup, u, ran, Qr, lim, sstate, x_sup, th, th_lo, th_hi, tau_prev,
                       Ts, tau, zeros, i, c_q, c_qdsup, c_cmd, c_out):
    """Steps 3-4 shared by both families: the supervisor on (q, qd_sup, q_d, u or zeros; a stale reading,
    periods 0, holding its stale-encoder count), tau_prev and q_prev moved on, and the ring's q_meas,
    qd_sup, tau_cmd, tau_out columns."""
    n = q.shape[0]
    if periods <= 0:
        hold_stale_count(sstate)
    supervise_kernel(lim, sstate, t_k, q, qd_sup, Qr[j], x_sup, th, th_lo, th_hi, u if ran else zeros, tau_prev, Ts,
                     tau)
    for a in range(n):
        tau_prev[a] = tau[a]
        q_prev[a] = q[a]
    if i >= 0:
        for a in range(n):
            c_q[i, a] = q[a]
            c_qdsup[i, a] = qd_sup[a]
            c_cmd[i, a] = u[a] if ran else np.nan
            c_out[i, a] = tau[a]


@njit(cache=True, _nrt=False)
def delta_step(run, periods, t_k, j, q, q_prev, qd_diff, inv_Ts, p_obs, a_filt, ox, oxd, oxp, fC, fA, fAm, fg, fd, fx, z,
               kind, p_ctl, g, cstate, Ts, Jm, H, u, Xr, Xdr, Xddr, Qr, Qdr, Qddr, lim, sstate, th, th_lo, th_hi,
               tau_prev, tau, x_for_sup, no_x, zeros, n_sig, i, c_q, c_x, c_xd, c_qdsup, c_cmd, c_out, c_sig):
    """One period of a Delta-family robot (module docstring): ``FKDifferentiator.update`` (p_obs,
    a_filt, its x, x', previous x and FK scratch, z its [x, x'] output), ``_DualSpaceBase.step``
    (kind, p_ctl, g, cstate, Ts, Jm, H; u its output) and ``Supervisor.step`` (lim, sstate, the
    estimates th within [th_lo, th_hi], tau_prev; tau its output), the first n_sig entries of cstate
    logged in c_sig. Returns 1 if the controller ran (u is this period's command), else 0."""
    n = q.shape[0]
    inv = _differences(periods, q, q_prev, qd_diff, inv_Ts)
    ran = False
    est = False
    if run and _finite(q):
        est = True
        if periods > 0:  # a stale reading: z_k = z_{k-1}
            st = fk_differentiator_update(p_obs, q, inv, a_filt, ox, oxd, oxp, fC, fA, fAm, fg, fd, fx)
            if st != OK:
                for c in range(6):
                    z[c] = np.nan
            else:
                for c in range(3):
                    z[c] = ox[c]
                    z[3 + c] = oxd[c]
        if not _finite(z):
            latch_external(sstate, SUP_ESTIMATOR_FAILED, t_k, np.nan)
        else:
            st = dual_space_step(kind, p_ctl, g, cstate, q, z, Xr[j], Xdr[j], Xddr[j], Qr[j], Qdr[j], Qddr[j], Ts, Jm,
                                 H, u)
            if st != OK:
                for a in range(n):
                    u[a] = np.nan
                latch_external(sstate, SUP_CONTROLLER_FAILED, t_k, np.nan)
            else:
                ran = True
    x_sup = z[0:3] if (est and x_for_sup) else no_x
    _supervise_and_log(periods, t_k, j, q, q_prev, qd_diff, u, ran, Qr, lim, sstate, x_sup, th, th_lo, th_hi,
                       tau_prev, Ts, tau, zeros, i, c_q, c_qdsup, c_cmd, c_out)
    if i >= 0:
        for c in range(3):
            c_x[i, c] = z[c] if est else np.nan
            c_xd[i, c] = z[3 + c] if est else np.nan
        for c in range(n_sig):
            c_sig[i, c] = cstate[c] if ran else np.nan
    return 1 if ran else 0


@njit(cache=True, _nrt=False)
def par2_step(run, periods, t_k, j, q, q_prev, qd_diff, inv_Ts, obs, Phi, Gu, Gv, oz, oqp, qd, kind, g, a_nom, theta, Ts, u,
              Qr, Qdr, Qddr, lim, sstate, th, th_lo, th_hi, tau_prev, tau, no_x, zeros, sig, i, c_q, c_qd, c_qdsup,
              c_cmd, c_out, c_sig):
    """One period of the five-bar (module docstring): ``HighGainObserver.update`` (obs OBS_HGO: Phi,
    Gu, Gv, its z and previous sample oz, oqp) or ``BackwardDifference.update`` (OBS_BD: oqp) into
    qd; ``JointPD.step`` (kind CTRL_PD, g = (kp, kd)) or ``DualModeController.step`` (CTRL_DUAL_MODE:
    g its packed gains, a_nom, theta) into u; the supervisor as ``delta_step``'s, th[0] = ||theta||
    for the Dual Mode (its ``supervised_estimates``); sig SIG_A_HAT logs a_nom + theta. Returns 1 if
    the controller ran."""
    n = q.shape[0]
    inv = _differences(periods, q, q_prev, qd_diff, inv_Ts)
    ran = False
    if run and _finite(q):
        if periods <= 0:  # a stale reading: q'_k = q'_{k-1}
            pass
        elif obs == OBS_HGO:
            if periods == 1:
                hgo_update(Phi, Gu, Gv, inv, oz, oqp, q, qd)
            else:  # each missed period on interpolated readings (hgo_update_over)
                hgo_update_over(Phi, Gu, Gv, inv_Ts, oz, oqp, q, qd, periods)
        else:
            backward_difference_update(inv, oqp, q, qd)
        if kind == CTRL_PD:
            pd_step(g[0], g[1], q, qd, Qr[j], Qdr[j], u)
        else:
            dual_mode_step(g, a_nom, theta, Ts, q, qd, Qr[j], Qdr[j], Qddr[j], u)
        ran = True
    if th.shape[0] == 1:
        s = 0.0
        for a in range(theta.shape[0]):
            s += theta[a] * theta[a]
        th[0] = math.sqrt(s)
    _supervise_and_log(periods, t_k, j, q, q_prev, qd if ran else qd_diff, u, ran, Qr, lim, sstate, no_x, th, th_lo,
                       th_hi, tau_prev, Ts, tau, zeros, i, c_q, c_qdsup, c_cmd, c_out)
    if i >= 0:
        for a in range(n):
            c_qd[i, a] = qd[a] if ran else np.nan
        if sig == SIG_A_HAT:
            for a in range(a_nom.shape[0]):
                c_sig[i, a] = a_nom[a] + theta[a] if ran else np.nan
    return 1 if ran else 0


_NONE = np.zeros(0)


class CompiledStep:
    """The arrays of one run's blocks bound to ``delta_step`` or ``par2_step`` (module docstring).
    Build it after the blocks' resets (their state arrays are the ones it updates) with ``build``;
    ``__call__(run, t_k, j, q, i)`` runs one period and returns whether the controller ran; the
    supervisor's output is ``tau`` (the same array every period)."""

    def __init__(self, kernel, head: tuple, tail: tuple):
        self._kernel, self._head, self._tail = kernel, head, tail

    @staticmethod
    def build(observer, controller, supervisor: Supervisor, reference, ring, q_prev: np.ndarray,
              x_for_sup: bool) -> "CompiledStep | None":
        """The step for these blocks (reset, the supervisor resized) and the loop's ring log (a
        ``RingLog.for_loop``) and q_{k-1} array; None when a block is not one of pkmlab's own."""
        sup = supervisor
        if type(sup) is not Supervisor:
            return None
        A = ring.arrays
        n = sup.n
        qd_diff, zeros, tau = np.zeros(n), np.zeros(n), np.zeros(n)
        r = reference
        sup_args = (sup._lim, sup.state)
        if type(observer) is FKDifferentiator and isinstance(controller, _DualSpaceBase) \
                and type(controller).step is _DualSpaceBase.step:
            sig = controller.signals()
            if len(sig) > 1 or (sig and next(iter(sig.values())) is not None and not np.shares_memory(
                    next(iter(sig.values())), controller.state)):
                return None
            name = next(iter(sig), None)
            n_sig = 0 if name is None else int(np.size(sig[name]))
            est = getattr(controller, "supervised_estimates", None)
            th, lo, hi = (_NONE, _NONE, _NONE) if est is None else est()
            o = observer
            head = (o._inv_Ts, o._p, o._a, o.x, o.xd, o._x_prev, *o._fk_scratch, o._z, controller.kind, controller._p,
                    controller._g, controller.state, controller.Ts, controller._Jm, controller._H, controller._tau,
                    r.x, r.xd, r.xdd, r.q, r.qd, r.qdd, *sup_args, th, lo, hi, sup._tau_prev, tau, bool(x_for_sup),
                    _NONE, zeros, n_sig)
            c_sig = A[name] if name is not None else np.zeros((1, 1))
            tail = (A["q_meas"], A["x_est"], A["xd_est"], A["qd_sup"], A["tau_cmd"], A["tau_out"],
                    c_sig if c_sig.ndim == 2 else c_sig.reshape(-1, 1))
            step = CompiledStep(delta_step, head, tail)
        elif type(observer) in (HighGainObserver, BackwardDifference) and type(controller) in (JointPD,
                                                                                               DualModeController):
            o = observer
            if type(o) is HighGainObserver:
                ob = (OBS_HGO, o.Phi, o.Gu, o.Gv, o.z, o.q_prev, o._qd)
            else:
                ob = (OBS_BD, np.zeros((2, 2)), np.zeros(2), np.zeros(2), np.zeros((2, n)), o.q_prev, o._qd)
            if type(controller) is JointPD:
                ct = (CTRL_PD, np.array([controller.gains.kp, controller.gains.kd]), _NONE, _NONE)
                th, lo, hi, sig, name = _NONE, _NONE, _NONE, SIG_NONE, None
            else:
                ct = (CTRL_DUAL_MODE, controller._g, controller._a_nom, controller.theta)
                th, lo, hi = controller.supervised_estimates()
                sig, name = SIG_A_HAT, "a_hat"
            head = (o._inv_Ts, *ob, *ct, getattr(controller, "Ts", sup.Ts), controller._tau, r.q, r.qd, r.qdd,
                    *sup_args, th, lo, hi, sup._tau_prev, tau, _NONE, zeros, sig)
            tail = (A["q_meas"], A["qd_est"], A["qd_sup"], A["tau_cmd"], A["tau_out"],
                    A[name] if name is not None else np.zeros((1, 1)))
            step = CompiledStep(par2_step, head, tail)
        else:
            return None
        step.q_prev, step.qd_diff, step.tau = q_prev, qd_diff, tau
        return step

    def __call__(self, run: bool, t_k: float, j: int, q: np.ndarray, i: int, periods: int = 1) -> bool:
        """One period (module docstring) on the encoder reading q (n,) [rad] at t_k [s], reference row
        j, ring row i (-1: dropped); ``periods`` the periods since the last fresh reading (0: this one
        is stale). Returns True if the controller ran (its command went to the supervisor)."""
        return bool(self._kernel(run, periods, t_k, j, q, self.q_prev, self.qd_diff, *self._head, i, *self._tail))


STEP_SHARE = 0.5
"""A control period must leave at least this share of itself to the link and the OS: the step's p99
may take the rest (``time_step``; ``pkmlab target run`` refuses a shorter --period-ms)."""


def reset_blocks(observer, controller, supervisor: Supervisor, q0: np.ndarray, qd0: np.ndarray) -> None:
    """The resets ``ControlLoop.run`` makes before its clock starts: the controller, the supervisor
    (sized for the controller's supervised estimates) and the observer at the first reading q0 [rad]
    with the reference velocity qd0 [rad/s]."""
    from ..control.supervisor import supervised_estimates

    controller.reset()
    est_b = supervised_estimates(controller)
    supervisor.reset()
    supervisor.resize(0 if est_b is None else est_b[0].shape[0])
    observer.reset(np.array(q0, dtype=float), qd0)


def period_times(observer, controller, supervisor: Supervisor, reference, periods: int = 1000, compiled: bool = True,
                 readings: np.ndarray | None = None) -> tuple[np.ndarray, bool]:
    """Per-period times [s] of one ControlLoop period of these blocks, hardware excluded, measured after
    one warm-up pass: the compiled step (``compiled`` and pkmlab's own blocks), else the Python calls
    ControlLoop makes (observer ``update``, controller ``step``, ``supervised_estimates``,
    ``Supervisor.step`` and the log row's column writes). The encoder readings are ``readings`` (N, n)
    [rad] (default: the reference's q_d), replayed along ``reference``'s first ``periods`` rows. The
    blocks are reset before and after. Returns (the times, whether the compiled step ran)."""
    from ..control.supervisor import supervised_estimates
    from ..simulation.closed_loop import RefSample
    from .ringlog import RingLog

    r = reference
    m = int(max(2, min(len(r), periods)))
    src = r.q if readings is None else readings
    qs = [np.ascontiguousarray(src[k], dtype=np.float64) for k in range(m)]
    cart = bool(getattr(observer, "cartesian", False))
    x_for_sup = cart and r.x.shape[1] == 3
    n = supervisor.n
    reset_blocks(observer, controller, supervisor, qs[0], r.qd[0])
    sig = {k: int(np.size(v)) for k, v in controller.signals().items()}
    ring = RingLog.for_loop(n, m, cartesian=cart, m=r.x.shape[1], internals=sig)
    A = ring.arrays
    zeros = np.zeros(n)
    refs = None
    ts = np.empty(m)
    clock = time.perf_counter
    step = None
    for _ in range(2):  # the first pass loads every compiled function
        reset_blocks(observer, controller, supervisor, qs[0], r.qd[0])  # (the blocks' arrays may be new ones)
        ring.pushed = 0
        step = CompiledStep.build(observer, controller, supervisor, r, ring, qs[0].copy(), x_for_sup) \
            if compiled else None
        if step is None and refs is None:
            refs = [RefSample(r.x[k], r.xd[k], r.xdd[k], r.q[k], r.qd[k], r.qdd[k]) for k in range(m)]
        for k in range(m):
            q = qs[k]
            t0 = clock()
            if step is not None:
                step(True, float(r.t[k]), k, q, ring.claim())
            else:
                est = observer.update(q)
                qd = zeros if cart else est
                u = controller.step(q, est, refs[k])
                est_b = supervised_estimates(controller)
                th, bd = (None, None) if est_b is None else (est_b[0], est_b[1:])
                tau = supervisor.step(float(r.t[k]), q, qd, r.q[k], zeros if u is None else u, th, bd,
                                      est[:3] if x_for_sup else None)
                i = ring.claim()
                A["q_meas"][i] = q
                if cart:
                    A["x_est"][i] = est[:3]
                    A["xd_est"][i] = est[3:]
                else:
                    A["qd_est"][i] = est
                A["qd_sup"][i] = qd
                A["tau_cmd"][i] = u
                A["tau_out"][i] = tau
                for key, v in controller.signals().items():
                    A[key][i] = v
            ts[k] = clock() - t0
    reset_blocks(observer, controller, supervisor, qs[0], r.qd[0])
    return ts, step is not None


def time_step(observer, controller, supervisor: Supervisor, reference, periods: int = 1000) -> dict:
    """``period_times`` of these blocks (compiled where they are pkmlab's own) as {"p50", "p99", "max"
    [s], "compiled", "periods"}."""
    ts, compiled = period_times(observer, controller, supervisor, reference, periods)
    return {"p50": float(np.percentile(ts, 50)), "p99": float(np.percentile(ts, 99)), "max": float(ts.max()),
            "compiled": compiled, "periods": int(ts.size)}
