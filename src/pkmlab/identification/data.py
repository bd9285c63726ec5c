"""From a log to the identification model's data: q, q', q'', tau at the same instants.

A robot's log holds the encoder angles q_meas (quantised, noisy) and the motor torques (the drives'
current times the torque constant, or the commands), one row per control period Ts. The IDIM needs
q' and q'' too, which no sensor gives. Two paths:

``parallel_data_equation`` (what ``identify_log`` uses; Gautier's parallel filtering):

1. q low-passed at ``diff_cutoff_hz`` (zero-phase Butterworth, ``scipy.signal.filtfilt``: no delay)
   so that differentiating does not amplify the quantisation (a count differentiated twice at
   10 kHz is ~1e-6 rad x 1e8 /s^2), then q' by central differences and q'' by the compact second
   difference;
2. the torques as the second difference sees them (``period_torques``, when the drives' current-
   loop time constant is given): the ripple within each period aliases into the samples otherwise;
3. the regressor W (N n, p) at every sample, then the *same* low-pass at ``cutoff_hz`` on every
   column of W and on y: filter(y) = filter(W) beta holds exactly, the model being linear in beta;
4. the filter's edges trimmed (``edge_s``), decimation by slicing every ``decimation``-th sample
   (after the low-pass the band above the new Nyquist frequency is empty; refused if cutoff_hz is
   above it), and the samples where a joint turns slower than ``min_speed`` dropped (around a
   reversal the Coulomb term switches within a few ms, and the tanh model of sticking is the least
   accurate part of any friction model).

``prepare`` (the direct path, robot-free): the same low-pass on q and on tau, the differences,
the decimation; W is then built from the filtered q. Simpler, but biased by the model's nonlinear
terms within the filter's band and by the aliased ripple: on R4's 30 G cycle the viscous friction
by up to ~20 %, against ~5 % noise-limited with the parallel path (tests/test_identification.py).

Defaults (chosen on R4's 30 G pick-and-place at 10 kHz): cutoff 200 Hz, order 4, decimation 10 (a
1 kHz data set, its Nyquist frequency 500 Hz above the cutoff), differentiation low-pass 500 Hz,
edges 0.02 s (~4 periods of the cutoff), min_speed 1 rad/s (20-50 v_s of these models). A lower
cutoff biases the direct path: the cycle's jerk-limited accelerations have content up to ~100 Hz
(at 40 Hz its viscous friction comes out 5x too large, the plate mass within 0.3 %). PAR2's 2 kHz
logs need cutoff_hz < 1000 / decimation (100 Hz and 4 in the tests).

Refusals (``IdentificationError``, one line each): shapes that do not match, NaN or infinite rows,
time that is not strictly increasing or not uniform, a log too short for the filter and the number
of parameters, a cutoff above the decimated Nyquist frequency, saturated torques (the regressor's
torque would not be the one that moved the robot), a motion too slow for ``min_speed``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.ndimage
import scipy.signal

from .regressor import IdentificationError, data_equation

CUTOFF_HZ = 200.0
ORDER = 4
DECIMATION = 10
EDGE_S = 0.02
MIN_SPEED = 1.0
"""[rad/s]: samples with a joint slower than this are dropped (module docstring, step 5)."""
SATURATION_MARGIN = 1e-6
"""A torque within this fraction of the limit counts as saturated."""


@dataclass(frozen=True)
class Samples:
    """The identification data: t (N,) [s], q, qd, qdd, tau (N, n) [rad, rad/s, rad/s^2, N m]."""

    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    tau: np.ndarray


def _check_log(t, q, tau, min_samples):
    t = np.asarray(t, dtype=float).reshape(-1)
    q = np.asarray(q, dtype=float)
    tau = np.asarray(tau, dtype=float)
    if q.ndim != 2 or tau.ndim != 2:
        raise IdentificationError(f"q and tau must be N x n arrays, got shapes {q.shape} and {tau.shape}")
    if not (q.shape == tau.shape and q.shape[0] == t.size):
        raise IdentificationError(f"mismatched shapes: t {t.shape}, q {q.shape}, tau {tau.shape} (one row per "
                                  "sample, one column per motor)")
    bad = ~(np.isfinite(t) & np.all(np.isfinite(q), axis=1) & np.all(np.isfinite(tau), axis=1))
    if bad.any():
        k = int(np.argmax(bad))
        raise IdentificationError(f"{int(bad.sum())} rows hold NaN or infinite values (the first at row {k}): cut "
                                  "the log to a clean window")
    if t.size < min_samples:
        raise IdentificationError(f"the log is too short: {t.size} samples, at least {min_samples} needed (the "
                                  "filter's edges, the decimation and the parameters)")
    dt = np.diff(t)
    if not np.all(dt > 0):
        k = int(np.argmax(~(dt > 0)))
        raise IdentificationError(f"time is not strictly increasing (row {k + 1}: t = {t[k + 1]:.6g} s after "
                                  f"{t[k]:.6g} s)")
    Ts = float(np.median(dt))
    if np.max(np.abs(dt - Ts)) > 1e-6 * Ts + 1e-12:
        raise IdentificationError(f"time is not uniformly sampled (steps from {dt.min():.6g} to {dt.max():.6g} s): "
                                  "the filter and the differences need a fixed period")
    return t, q, tau, Ts


def _check_filter(t, tau, Ts, cutoff_hz, order, decimation, edge_s, torque_limit) -> int:
    """The refusals the filter and the decimation share; returns the edge trimmed, in samples."""
    fs = 1.0 / Ts
    if not cutoff_hz < 0.5 * fs / decimation:
        raise IdentificationError(f"cutoff {cutoff_hz:g} Hz is not below the decimated Nyquist frequency "
                                  f"{0.5 * fs / decimation:g} Hz (fs {fs:g} Hz / 2 / decimation {decimation}): "
                                  "lower it or decimate less")
    if torque_limit is not None:
        lim = np.broadcast_to(np.asarray(torque_limit, dtype=float), (tau.shape[1],))
        sat = np.any(np.abs(tau) >= (1.0 - SATURATION_MARGIN) * lim, axis=1)
        if sat.any():
            k = int(np.argmax(sat))
            raise IdentificationError(f"{int(sat.sum())} samples have a saturated torque (the first at t = {t[k]:.4g} "
                                      "s): the regressor's torque is not the one that moved the robot; cut them")
    edge = int(round(edge_s / Ts))
    if t.size - 2 * edge < 3 * (order + 1) * decimation:
        raise IdentificationError(f"the log is too short: {t.size} samples, {2 * edge} of them the filter's edges "
                                  f"({edge_s:g} s each side)")
    return edge


def prepare(t, q, tau, *, cutoff_hz: float = CUTOFF_HZ, order: int = ORDER, decimation: int = DECIMATION,
            edge_s: float = EDGE_S, min_speed: float = MIN_SPEED, torque_limit=None,
            tau_cutoff_hz: float | None = None) -> Samples:
    """The identification samples of a log (module docstring): t (N,) [s], q (N, n) [rad] (the
    encoders), tau (N, n) [N m]; torque_limit [N m] (scalar or (n,)): refuse saturated samples;
    tau_cutoff_hz: the torque's low-pass (default cutoff_hz, the parallel filter); min_speed [rad/s]
    (0: keep every sample)."""
    if not cutoff_hz > 0 or order < 1 or decimation < 1 or edge_s < 0:
        raise IdentificationError(f"cutoff_hz > 0, order >= 1, decimation >= 1 and edge_s >= 0 expected, got "
                                  f"{cutoff_hz}, {order}, {decimation}, {edge_s}")
    t, q, tau, Ts = _check_log(t, q, tau, 3 * (order + 1) + 3)
    fs = 1.0 / Ts
    edge = _check_filter(t, tau, Ts, cutoff_hz, order, decimation, edge_s, torque_limit)
    b, a = scipy.signal.butter(order, cutoff_hz, fs=fs)
    qf = scipy.signal.filtfilt(b, a, q, axis=0)
    qd = np.gradient(qf, Ts, axis=0, edge_order=2)
    qdd = np.gradient(qd, Ts, axis=0, edge_order=2)
    tc = cutoff_hz if tau_cutoff_hz is None else tau_cutoff_hz
    bt, at = scipy.signal.butter(order, tc, fs=fs)
    tf = scipy.signal.filtfilt(bt, at, tau, axis=0)
    keep = np.zeros(t.size, dtype=bool)
    keep[edge:t.size - edge:decimation] = True
    keep &= np.all(np.abs(qd) >= min_speed, axis=1)
    if keep.sum() < 3 * (order + 1):
        raise IdentificationError(f"only {int(keep.sum())} samples left with every joint faster than min_speed = "
                                  f"{min_speed:g} rad/s: the motion is too slow (lower min_speed)")
    return Samples(t[keep], qf[keep], qd[keep], qdd[keep], tf[keep])


PARALLEL_DIFF_HZ = 500.0
"""[Hz] the differentiation low-pass of ``parallel_data_equation`` (chosen: above the cycle's content, so
that it hardly distorts the motion, well below the 5 kHz Nyquist frequency of a 10 kHz log)."""


def period_torques(tau, Ts: float, time_constant: float) -> np.ndarray:
    """The torque that the second difference of the encoders sees (N, n) [N m], from the sampled torques
    tau (N, n) of a drive whose current loop is first order (time constant ``time_constant`` [s]) under
    a command held over each period Ts.

    The compact second difference (q_{k+1} - 2 q_k + q_{k-1}) / Ts^2 is exactly the triangle-weighted
    mean of q''(t) over [t_{k-1}, t_{k+1}], not q''(t_k). Within each period the torque follows
    tau(t_k + s Ts) = c_k + (tau_k - c_k) e^{-a s} (a = Ts / time_constant, c_k the held command), a
    ripple of the same shape every period that sampling at t_k aliases into a slow error ~ dtau/dt
    Ts^2 / time_constant (R4 at 30 G, 10 kHz, 0.2 ms: ~0.03 N m, 7 % of the viscous friction's
    torque). The held command follows from two samples, c_k = (tau_{k+1} - E tau_k) / (1 - E),
    E = e^{-a}, and the same triangle weights applied to the exponential segments give

        y_k = (c_k + c_{k-1}) / 2 + (tau_k - c_k) A_R + (tau_{k-1} - c_{k-1}) A_L
        A_R = (a - 1 + e^{-a}) / a^2,   A_L = (1 - (1 + a) e^{-a}) / a^2.

    The first and last rows stay the sampled torques (the filter's edges drop them)."""
    tau = np.asarray(tau, dtype=float)
    a = Ts / time_constant
    E = math.exp(-a)
    AR = (a - 1.0 + E) / (a * a)
    AL = (1.0 - (1.0 + a) * E) / (a * a)
    c = (tau[1:] - E * tau[:-1]) / (1.0 - E)  # c_k, k = 0 .. N - 2
    y = tau.copy()
    y[1:-1] = 0.5 * (c[1:] + c[:-1]) + (tau[1:-1] - c[1:]) * AR + (tau[:-2] - c[:-1]) * AL
    return y


def parallel_data_equation(robot, t, q, tau, *, cutoff_hz: float = CUTOFF_HZ, diff_cutoff_hz: float = PARALLEL_DIFF_HZ,
                           order: int = ORDER, decimation: int = DECIMATION, edge_s: float = EDGE_S,
                           min_speed: float = MIN_SPEED, reversal_window_s: float = 0.0, torque_limit=None,
                           drive_time_constant: float | None = None, model: str = "plant", keep=None):
    """(W (M n, p), y (M n,), t (M,)): the data equation of a log with Gautier's parallel filtering.

    The motion q is low-passed at ``diff_cutoff_hz`` (zero phase) and differentiated; the regressor
    (projected for a redundant robot, ``regressor.data_equation``) is built at every sample; then the
    *same* zero-phase Butterworth at ``cutoff_hz`` (the decimation filter) runs on every column of W
    and on the measured torques y before the decimation. The model is linear in beta, so
    filter(y) = filter(W) beta holds exactly whatever the nonlinearity of W in (q, q', q'') -- unlike
    filtering q and tau and building W of the filtered q (``prepare``), which biases the estimates
    by the nonlinear terms' content in the filter's band (on R4's 30 G cycle: the viscous friction by
    up to 18 %, the Coulomb friction by ~1 %). The samples slower than ``min_speed`` are dropped after
    the filter (their rows' filtered values mix the neighbours', which is what the filter is for).
    ``drive_time_constant`` [s]: the torques through ``period_torques`` (None: the sampled torques);
    ``reversal_window_s``: also drop the samples within this time of a slow one (0: none; tried on
    R4, no gain). ``keep`` (N,) bool: use these rows instead (the decimation and the speed test
    skipped: IDIM-IV's instruments on the data's rows)."""
    t, q, tau, Ts = _check_log(t, q, tau, 3 * (order + 1) + 3)
    fs = 1.0 / Ts
    edge = _check_filter(t, tau, Ts, cutoff_hz, order, decimation, edge_s, torque_limit)
    if not 0 < diff_cutoff_hz < 0.5 * fs:
        raise IdentificationError(f"diff_cutoff_hz must be in (0, {0.5 * fs:g}) Hz (below the log's Nyquist "
                                  f"frequency), got {diff_cutoff_hz:g}")
    b, a = scipy.signal.butter(order, diff_cutoff_hz, fs=fs)
    qf = scipy.signal.filtfilt(b, a, q, axis=0)
    qd = np.gradient(qf, Ts, axis=0, edge_order=2)
    qdd = np.empty_like(qf)  # the compact second difference (``period_torques``); the ends: one-sided
    qdd[1:-1] = (qf[2:] - 2.0 * qf[1:-1] + qf[:-2]) / (Ts * Ts)
    qdd[0], qdd[-1] = qdd[1], qdd[-2]
    if drive_time_constant is not None:
        if not drive_time_constant > 0:
            raise IdentificationError(f"drive_time_constant must be > 0 s, got {drive_time_constant}")
        tau = period_torques(tau, Ts, drive_time_constant)
    N, n = q.shape
    W, y = data_equation(robot, qf, qd, qdd, tau, model)
    p = W.shape[1]
    b, a = scipy.signal.butter(order, cutoff_hz, fs=fs)
    Wf = scipy.signal.filtfilt(b, a, W.reshape(N, n * p), axis=0).reshape(N, n, p)
    yf = scipy.signal.filtfilt(b, a, y.reshape(N, n), axis=0)
    if keep is not None:  # the rows another call chose (IDIM-IV: the instruments on the data's rows)
        keep = np.asarray(keep, dtype=bool)
        if keep.shape != (N,):
            raise IdentificationError(f"keep must be a boolean mask of the log's {N} samples, got shape {keep.shape}")
        return Wf[keep].reshape(-1, p), yf[keep].reshape(-1), t[keep]
    keep = np.zeros(N, dtype=bool)
    keep[edge:N - edge:decimation] = True
    # a reversal's error spreads over the filter's impulse response: drop every sample within
    # reversal_window_s of a joint slower than min_speed
    slow = ~np.all(np.abs(qd) >= min_speed, axis=1)
    w = int(round(reversal_window_s / Ts))
    keep &= ~scipy.ndimage.maximum_filter1d(slow, 2 * w + 1) if w > 0 else ~slow
    if keep.sum() * n <= p:
        raise IdentificationError(f"only {int(keep.sum())} samples left with every joint faster than min_speed = "
                                  f"{min_speed:g} rad/s: the motion is too slow (lower min_speed)")
    return Wf[keep].reshape(-1, p), yf[keep].reshape(-1), t[keep]


def from_log(log, *, torque: str = "tau_applied", **kw) -> Samples:
    """``prepare`` on a pkmlab Log (simulation/closed_loop.py): t, q_meas and ``torque`` (its
    "tau_applied", the drives' torque, or "tau_cmd"), the first n_steps rows."""
    n = log.n_steps or len(log.t)
    tau = getattr(log, torque, None)
    if tau is None:
        raise IdentificationError(f"the log has no {torque!r}")
    return prepare(log.t[:n], log.q_meas[:n], tau[:n], **kw)


def exact_samples(robot, t, x, xd, xdd, tau) -> Samples:
    """Samples from a Delta-family plant's true plate motion (x, x', x'') (N, 3) and true torques (no
    filtering): q = IK(x), q' = J_m x', q'' = J_m x'' + J_m' x' (the noise-free reference)."""
    Q, Qd, Qdd = robot.joint_motion(np.asarray(x), np.asarray(xd), np.asarray(xdd), min_conditioning=0.0)
    return Samples(np.asarray(t, float), Q, Qd, Qdd, np.asarray(tau, float))


__all__ = ["CUTOFF_HZ", "ORDER", "DECIMATION", "EDGE_S", "MIN_SPEED", "PARALLEL_DIFF_HZ", "Samples", "prepare",
           "parallel_data_equation", "period_torques", "from_log", "exact_samples", "default_filter"]


def default_filter(rate_hz: float) -> dict:
    """The parallel filter's defaults for a log sampled at ``rate_hz`` [Hz] (the module docstring's choice
    at 10 kHz, scaled for slower logs): cutoff_hz = min(200, rate / 20), decimation = max(1,
    floor(rate / (5 cutoff))) (the decimated Nyquist frequency 2.5 x the cutoff), diff_cutoff_hz =
    min(500, rate / 4). 10 kHz: 200 Hz, 10, 500 Hz; 2 kHz (PAR2): 100 Hz, 4, 500 Hz; 1 kHz: 50 Hz, 4, 250 Hz."""
    rate_hz = float(f"{rate_hz:.9g}")  # a rate read from rounded time stamps: 1999.9999999 Hz is 2 kHz
    cutoff = min(CUTOFF_HZ, rate_hz / 20.0)
    return {"cutoff_hz": cutoff, "decimation": max(1, int(math.floor(rate_hz / (5.0 * cutoff) + 1e-9))),
            "diff_cutoff_hz": min(PARALLEL_DIFF_HZ, rate_hz / 4.0)}
