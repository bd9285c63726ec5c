"""Safety supervisor: the layer between every controller and the actuators.

Once per control period ``supervise_kernel`` receives what the loop knows (the measured joint
angles, the velocity estimate, the joint reference, the adaptive estimates with their bounds,
the controller's command and the previous applied command) and writes the torque to apply:

1. latched (``state[S_CODE] != 0``): the stop law, and the latched code is returned;
2. checks, in this order, the first failure latching (code, time, which input, which element,
   the offending value) and giving the stop law in the SAME period:

   - non-finite q_meas                               -> SUP_NONFINITE_MEASUREMENT
   - non-finite qd_est                               -> SUP_NONFINITE_ESTIMATE
   - non-finite q_ref                                -> SUP_NONFINITE_REFERENCE
   - non-finite theta, theta_lo, theta_hi, lim_vector -> SUP_NONFINITE_PARAMETER
   - non-finite tau_cmd, tau_prev                    -> SUP_NONFINITE_COMMAND
   - non-finite t or Ts, or Ts <= 0                  -> SUP_NONFINITE_TIME
   - q_meas[j] < low or q_meas[j] > high             -> SUP_JOINT_LIMIT (at the bound is allowed)
   - |qd_est[j]| > joint_velocity_limit (if > 0)      -> SUP_VELOCITY_LIMIT
   - |q_ref[j] - q_meas[j]| > tracking_error_limit (if > 0) -> SUP_TRACKING_ERROR
   - x_est outside the workspace box or radius (if set and x_est given) -> SUP_WORKSPACE_LIMIT
   - stale encoder (if stale_samples > 0)            -> SUP_STALE_ENCODER: joint j's reading has been
     equal (``==``) to the previous period's for stale_samples consecutive periods, and its
     reference has moved away from that reading by more than stale_motion since the reading last
     changed (``|q_ref - q_meas| - |q_ref - q_meas| at the last change > stale_motion``; 0: moved
     away at all). A still reference, or one coming back towards a robot that is ahead of it (a
     reversal), never stops; a reading that changes restarts the count and the anchor; the first
     period after a reset has no previous reading and counts nothing. With stale_samples = N the
     stop comes at the earliest in the period where N such periods in a row have been seen, i.e.
     the (N+1)-th identical reading. A reading the hardware reports as not fresh (a STATE the link
     missed: ``hold_stale_count``, set by ControlLoop for that period) holds the count and the
     anchor: the loop's link watchdog (stale_timeout_s) judges missing readings, this check a sensor
     that keeps sending one value;
3. otherwise clips the command to +-torque_limit, then (if torque_rate_limit > 0) to
   tau_prev +- torque_rate_limit * Ts, then once more to +-torque_limit (so the output is inside
   the torque limit whatever tau_prev is, and the rate limit holds whenever tau_prev was inside it,
   which a previous output always is);
4. warnings (never a stop): theta[i] <= theta_lo[i] or theta[i] >= theta_hi[i] counts as pinned;
   once a theta has been pinned without a break for t - t_pinned >= pinned_time (pinned_time > 0)
   the WARN_PINNED bit of state[S_WARN] is set (sticky until the state is reset).

Stop law: "zero" gives tau = 0; "damping" gives tau_j = -brake_damping * qd_est[j] clipped to
+-torque_limit, and tau = 0 on every joint if any qd_est is non-finite (the estimator is not to
be trusted) or the limits vector itself is. The stop law is not rate-limited (it is the stop).

Stops found outside the kernel (the estimator or the controller failed, a watchdog, overruns
of a real-time loop) latch through ``latch_external`` / ``Supervisor.trigger`` and then meet
the same stop law in the same period.

Only ``Supervisor.reset_stop`` (or ``reset``) clears a latch: the kernel never does.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numba import njit

from ..validation import check_bounds, check_choice, check_fields, check_int, check_period, fail

# Result codes (returned by supervise_kernel, latched in state[S_CODE]).
SUP_OK = 0
SUP_NONFINITE_MEASUREMENT = 1
SUP_NONFINITE_ESTIMATE = 2
SUP_NONFINITE_COMMAND = 3
SUP_NONFINITE_PARAMETER = 4
SUP_JOINT_LIMIT = 5
SUP_VELOCITY_LIMIT = 6
SUP_TRACKING_ERROR = 7
SUP_STALE_ENCODER = 8
SUP_NONFINITE_REFERENCE = 9
SUP_NONFINITE_TIME = 10
SUP_ESTIMATOR_FAILED = 11
SUP_CONTROLLER_FAILED = 12
SUP_WORKSPACE_LIMIT = 13
SUP_WATCHDOG = 14
SUP_OVERRUN = 15
SUP_CONTROLLER_ERROR = 16
"""A controller (or state estimator) run from Python raised, or returned something that is not one
finite torque per joint: a plug-in's bug stops its own run, never pkmlab (``closed_loop.simulate``)."""

STOP_NAMES = {
    SUP_OK: "no stop",
    SUP_NONFINITE_MEASUREMENT: "non-finite measurement",
    SUP_NONFINITE_ESTIMATE: "non-finite velocity estimate",
    SUP_NONFINITE_COMMAND: "non-finite command",
    SUP_NONFINITE_PARAMETER: "non-finite parameter",
    SUP_JOINT_LIMIT: "joint limit",
    SUP_VELOCITY_LIMIT: "joint velocity limit",
    SUP_TRACKING_ERROR: "tracking error limit",
    SUP_STALE_ENCODER: "stale encoder",
    SUP_NONFINITE_REFERENCE: "non-finite reference",
    SUP_NONFINITE_TIME: "non-finite time or control period",
    SUP_ESTIMATOR_FAILED: "state estimator failed",
    SUP_CONTROLLER_FAILED: "controller failed (singular pose)",
    SUP_WORKSPACE_LIMIT: "workspace limit",
    SUP_WATCHDOG: "watchdog: no fresh encoder sample",
    SUP_OVERRUN: "consecutive overruns of the control period",
    SUP_CONTROLLER_ERROR: "controller error",
}
"""Code -> readable cause."""

# Warning bits (state[S_WARN]).
WARN_PINNED = 1
WARNING_NAMES = {WARN_PINNED: "adaptive estimate pinned at a bound"}

# Which input a stop names (state[S_ARG]).
ARG_NONE, ARG_Q_MEAS, ARG_QD_EST, ARG_Q_REF, ARG_THETA, ARG_THETA_LO, ARG_THETA_HI, ARG_LIMITS, \
    ARG_TAU_CMD, ARG_TAU_PREV, ARG_T, ARG_TS, ARG_TRACKING, ARG_X_EST, ARG_EXTERNAL = range(15)
ARG_NAMES = ("", "q_meas", "qd_est", "q_ref", "theta", "theta_lo", "theta_hi", "lim_vector", "tau_cmd",
             "tau_prev", "t", "Ts", "q_ref - q_meas", "x_est", "value")
_NO_INDEX = (ARG_T, ARG_TS, ARG_EXTERNAL)

# Layout of the packed limits vector.
L_TAU, L_RATE, L_QLO, L_QHI, L_QD, L_ETRACK, L_STALE, L_PINNED, L_BRAKE, L_DAMP, L_STALE_MOTION, L_WS_BOX, \
    L_XLO, L_XHI, L_YLO, L_YHI, L_ZLO, L_ZHI, L_WS_R = range(19)
N_LIMITS = 19
BRAKE_ZERO = 0
BRAKE_DAMPING = 1
BRAKES = ("zero", "damping")
# ``_nrt=False`` on the kernels a loop calls every period: see robots/delta_kinematics.py, "Compiled kernels".

# Layout of the state vector: a header, then per joint (prev q_meas, |q_ref - q_meas| when the reading last
# changed, stale count),
# then per adaptive estimate the time it became pinned (NaN: not pinned).
S_CODE, S_TIME, S_ARG, S_INDEX, S_VALUE, S_WARN, S_HAS_PREV = range(7)
N_HEADER = 7
HOLD_STALE = 2.0
"""state[S_HAS_PREV] for one period: this reading is the link's repeat, not the sensor's (the stale
count holds); the kernel puts it back to 1 (``hold_stale_count``)."""


def state_size(n_joints: int, n_theta: int = 0) -> int:
    """Length of the state vector of ``supervise_kernel`` for n joints and n_theta estimates."""
    return N_HEADER + 3 * n_joints + n_theta


def initial_state(n_joints: int, n_theta: int = 0) -> np.ndarray:
    """A cleared state: no latch, no warning, no history, nothing pinned."""
    s = np.zeros(state_size(n_joints, n_theta))
    s[N_HEADER + 3 * n_joints:] = np.nan
    return s


@dataclass(frozen=True)
class SupervisorLimits:
    """Limits of the safety supervisor (SI units; 0 switches a check off where so noted)."""

    torque_limit: float
    """[N.m] per motor: every output is within +-torque_limit. Finite > 0."""
    joint_limits: tuple[float, float]
    """(low, high) [rad], the same for every joint: q_meas outside [low, high] stops."""
    torque_rate_limit: float = 0.0
    """[N.m/s] |tau_k - tau_{k-1}| <= torque_rate_limit * Ts when running (0 = none)."""
    joint_velocity_limit: float = 0.0
    """[rad/s] |qd_est| above it stops (0 = none)."""
    tracking_error_limit: float = 0.0
    """[rad] |q_ref - q_meas| above it stops (0 = none)."""
    stale_samples: int = 0
    """Consecutive periods of an unchanged encoder reading while the reference moves that stop
    (0 = off)."""
    pinned_time: float = 0.0
    """[s] an adaptive estimate at a bound this long raises WARN_PINNED (0 = off)."""
    brake: str = "zero"
    """Stop law: "zero" (tau = 0) or "damping" (tau = -brake_damping qd_est, clipped)."""
    brake_damping: float = 0.0
    """[N.m.s/rad] of the damping stop; finite > 0 when brake == "damping"."""
    stale_motion: float = 0.0
    """[rad] an unchanged reading stops once the reference has moved away from it by more than this
    since the reading last changed (0: any motion away). Set it to several encoder counts: a robot that tracks
    its reference changes its reading within a count or two of motion, so that a slow start or a
    reversal (less than a count per period) is not taken for a lost encoder."""
    workspace_box: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] | None = None
    """((x_lo, x_hi), (y_lo, y_hi), (z_lo, z_hi)) [m]: the estimated plate position outside it
    stops (None: no box; only where the loop has a Cartesian estimate, the Delta family)."""
    workspace_radius: float = 0.0
    """[m] the estimate farther than this from the box's vertical axis (through the centre of its
    x and y ranges) stops (0: off; needs workspace_box)."""
    hold_time: float = 0.1
    """[s] how long a simulated run goes on after a stop, the stop law applied, so that the log
    shows the stop (a real-time loop holds for its own hold time)."""

    def __post_init__(self):
        """torque_limit finite > 0; joint_limits (low, high) finite with low < high;
        torque_rate_limit, joint_velocity_limit, tracking_error_limit, pinned_time, brake_damping
        finite >= 0; stale_samples an integer >= 0; brake "zero" or "damping", and then
        brake_damping > 0 for "damping"."""
        check_fields(self, positive=("torque_limit",),
                     nonnegative=("torque_rate_limit", "joint_velocity_limit", "tracking_error_limit",
                                  "pinned_time", "brake_damping", "stale_motion", "workspace_radius", "hold_time"),
                     units=dict(torque_limit="N.m", torque_rate_limit="N.m/s", joint_velocity_limit="rad/s",
                                tracking_error_limit="rad", pinned_time="s", brake_damping="N.m.s/rad",
                                stale_motion="rad", workspace_radius="m", hold_time="s"))
        lo, hi = check_bounds(self, "joint_limits", self.joint_limits, unit="rad")
        object.__setattr__(self, "joint_limits", (float(lo), float(hi)))
        check_int(self, "stale_samples", self.stale_samples, 0)
        check_choice(self, "brake", self.brake, BRAKES)
        if self.brake == "damping" and not self.brake_damping > 0:
            raise fail(self, "brake_damping", 'a finite value > 0 N.m.s/rad with brake = "damping"',
                       self.brake_damping)
        if self.workspace_box is not None:
            box = self.workspace_box
            if not isinstance(box, (tuple, list)) or len(box) != 3:
                raise fail(self, "workspace_box", "three (low, high) pairs [m], for x, y and z", box)
            pairs = tuple(tuple(float(v) for v in check_bounds(self, f"workspace_box[{i}]", b, unit="m"))
                          for i, b in enumerate(box))
            object.__setattr__(self, "workspace_box", pairs)
        elif self.workspace_radius > 0:
            raise fail(self, "workspace_radius", "0 without a workspace_box (the radius is about the box's axis)",
                       self.workspace_radius)

    def vector(self) -> np.ndarray:
        """The packed limits read by ``supervise_kernel`` (layout L_*)."""
        v = np.zeros(N_LIMITS)
        v[L_TAU] = self.torque_limit
        v[L_RATE] = self.torque_rate_limit
        v[L_QLO], v[L_QHI] = self.joint_limits
        v[L_QD] = self.joint_velocity_limit
        v[L_ETRACK] = self.tracking_error_limit
        v[L_STALE] = self.stale_samples
        v[L_PINNED] = self.pinned_time
        v[L_BRAKE] = BRAKES.index(self.brake)
        v[L_DAMP] = self.brake_damping
        v[L_STALE_MOTION] = self.stale_motion
        if self.workspace_box is not None:
            v[L_WS_BOX] = 1.0
            (v[L_XLO], v[L_XHI]), (v[L_YLO], v[L_YHI]), (v[L_ZLO], v[L_ZHI]) = self.workspace_box
            v[L_WS_R] = self.workspace_radius
        return v


@njit(cache=True, inline="always")
def stop_law_kernel(lim, qd_est, tau_out):
    """The stop law into tau_out; finite and within +-torque_limit whatever qd_est is."""
    n = tau_out.shape[0]
    for j in range(n):
        tau_out[j] = 0.0
    L = lim[L_TAU]
    b = lim[L_DAMP]
    if lim[L_BRAKE] != BRAKE_DAMPING or not (math.isfinite(L) and L > 0.0 and math.isfinite(b)):
        return
    for j in range(n):
        if not math.isfinite(qd_est[j]):
            return  # all zeros: the estimate is not to be trusted
    for j in range(n):
        v = -b * qd_est[j]
        if v > L:
            v = L
        elif v < -L:
            v = -L
        elif not (v == v):
            v = 0.0
        tau_out[j] = v


@njit(cache=True, inline="always")
def _first_nonfinite(a):
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return i
    return -1


@njit(cache=True, inline="always")
def _latch(state, code, t, arg, index, value):
    state[S_CODE] = code
    state[S_TIME] = t
    state[S_ARG] = arg
    state[S_INDEX] = index
    state[S_VALUE] = value
    return code


@njit(cache=True, inline="always")
def _checks(lim, state, t, q_meas, qd_est, q_ref, x_est, theta, theta_lo, theta_hi, tau_cmd, tau_prev, Ts):
    """SUP_OK, or the first failed check, latched."""
    n = q_meas.shape[0]
    i = _first_nonfinite(q_meas)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_MEASUREMENT, t, ARG_Q_MEAS, i, q_meas[i])
    i = _first_nonfinite(qd_est)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_ESTIMATE, t, ARG_QD_EST, i, qd_est[i])
    i = _first_nonfinite(q_ref)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_REFERENCE, t, ARG_Q_REF, i, q_ref[i])
    i = _first_nonfinite(theta)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_PARAMETER, t, ARG_THETA, i, theta[i])
    i = _first_nonfinite(theta_lo)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_PARAMETER, t, ARG_THETA_LO, i, theta_lo[i])
    i = _first_nonfinite(theta_hi)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_PARAMETER, t, ARG_THETA_HI, i, theta_hi[i])
    i = _first_nonfinite(lim)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_PARAMETER, t, ARG_LIMITS, i, lim[i])
    i = _first_nonfinite(tau_cmd)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_COMMAND, t, ARG_TAU_CMD, i, tau_cmd[i])
    i = _first_nonfinite(tau_prev)
    if i >= 0:
        return _latch(state, SUP_NONFINITE_COMMAND, t, ARG_TAU_PREV, i, tau_prev[i])
    if not math.isfinite(t):
        return _latch(state, SUP_NONFINITE_TIME, t, ARG_T, 0, t)
    if not (math.isfinite(Ts) and Ts > 0.0):
        return _latch(state, SUP_NONFINITE_TIME, t, ARG_TS, 0, Ts)
    lo = lim[L_QLO]
    hi = lim[L_QHI]
    for j in range(n):
        if q_meas[j] < lo or q_meas[j] > hi:
            return _latch(state, SUP_JOINT_LIMIT, t, ARG_Q_MEAS, j, q_meas[j])
    vmax = lim[L_QD]
    if vmax > 0.0:
        for j in range(n):
            if abs(qd_est[j]) > vmax:
                return _latch(state, SUP_VELOCITY_LIMIT, t, ARG_QD_EST, j, qd_est[j])
    emax = lim[L_ETRACK]
    if emax > 0.0:
        for j in range(n):
            e = q_ref[j] - q_meas[j]
            if abs(e) > emax:
                return _latch(state, SUP_TRACKING_ERROR, t, ARG_TRACKING, j, e)
    if lim[L_WS_BOX] != 0.0 and x_est.shape[0] == 3:
        i = _first_nonfinite(x_est)
        if i >= 0:
            return _latch(state, SUP_NONFINITE_ESTIMATE, t, ARG_X_EST, i, x_est[i])
        for c in range(3):
            if x_est[c] < lim[L_XLO + 2 * c] or x_est[c] > lim[L_XHI + 2 * c]:
                return _latch(state, SUP_WORKSPACE_LIMIT, t, ARG_X_EST, c, x_est[c])
        r = lim[L_WS_R]
        if r > 0.0:
            dx = x_est[0] - 0.5 * (lim[L_XLO] + lim[L_XHI])
            dy = x_est[1] - 0.5 * (lim[L_YLO] + lim[L_YHI])
            rho = math.sqrt(dx * dx + dy * dy)
            if rho > r:
                return _latch(state, SUP_WORKSPACE_LIMIT, t, ARG_X_EST, 3, rho)
    stale = lim[L_STALE]
    if stale > 0.0:
        pq = N_HEADER
        pr = N_HEADER + n
        pc = N_HEADER + 2 * n
        has_prev = state[S_HAS_PREV] != 0.0
        code = SUP_OK
        if state[S_HAS_PREV] != HOLD_STALE:  # (a repeat of the link's: count and anchor held)
            for j in range(n):
                if has_prev and q_meas[j] == state[pq + j]:
                    state[pc + j] += 1.0
                else:  # a new reading (or the first one): the count and the anchor restart
                    state[pc + j] = 0.0
                    state[pr + j] = abs(q_ref[j] - q_meas[j])
                state[pq + j] = q_meas[j]
        state[S_HAS_PREV] = 1.0
        for j in range(n):
            if state[pc + j] >= stale and abs(q_ref[j] - q_meas[j]) - state[pr + j] > lim[L_STALE_MOTION]:
                code = _latch(state, SUP_STALE_ENCODER, t, ARG_Q_MEAS, j, q_meas[j])
                break
        if code != SUP_OK:
            return code
    return SUP_OK


@njit(cache=True, _nrt=False)
def hold_stale_count(state) -> None:
    """Mark this period's reading as the link's repeat (not fresh) for the stale-encoder check
    (module docstring): once there is a previous reading, the next ``supervise_kernel`` holds the count."""
    if state[S_HAS_PREV] != 0.0:
        state[S_HAS_PREV] = HOLD_STALE


@njit(cache=True, _nrt=False)
def supervise_kernel(lim_vector, state, t, q_meas, qd_est, q_ref, x_est, theta, theta_lo, theta_hi, tau_cmd,
                     tau_prev, Ts, tau_out):
    """One control period of the supervisor (see the module's docstring for the rules).

    lim_vector: SupervisorLimits.vector(); state: state_size(n, m) floats, updated in place;
    t [s]; q_meas, qd_est, q_ref, tau_cmd, tau_prev, tau_out (n,) [rad, rad/s, rad, N.m];
    x_est (3,) [m] the Cartesian estimate for the workspace check, or (0,) where there is none;
    theta, theta_lo, theta_hi (m,), m >= 0; Ts [s]. Writes tau_out (always finite and within
    +-torque_limit); returns SUP_OK or the (latched) stop code.
    """
    if state[S_CODE] != 0.0:
        stop_law_kernel(lim_vector, qd_est, tau_out)
        return int(state[S_CODE])
    code = _checks(lim_vector, state, t, q_meas, qd_est, q_ref, x_est, theta, theta_lo, theta_hi, tau_cmd, tau_prev,
                   Ts)
    if code != SUP_OK:
        stop_law_kernel(lim_vector, qd_est, tau_out)
        return code
    n = q_meas.shape[0]
    L = lim_vector[L_TAU]
    rate = lim_vector[L_RATE]
    d = rate * Ts
    for j in range(n):
        v = tau_cmd[j]
        v = min(max(v, -L), L)
        if rate > 0.0:
            v = min(max(v, tau_prev[j] - d), tau_prev[j] + d)
            v = min(max(v, -L), L)
        tau_out[j] = v
    # warnings
    m = theta.shape[0]
    tp = lim_vector[L_PINNED]
    ps = N_HEADER + 3 * n
    for i in range(m):
        if theta[i] <= theta_lo[i] or theta[i] >= theta_hi[i]:
            if state[ps + i] != state[ps + i]:  # NaN: newly pinned
                state[ps + i] = t
            if tp > 0.0 and t - state[ps + i] >= tp:
                state[S_WARN] = float(int(state[S_WARN]) | WARN_PINNED)
        else:
            state[ps + i] = np.nan
    return SUP_OK


@njit(cache=True, _nrt=False)
def latch_external(state, code, t, value):
    """Latch a stop found outside the kernel (SUP_ESTIMATOR_FAILED, SUP_CONTROLLER_FAILED,
    SUP_WATCHDOG, SUP_OVERRUN) unless one is latched already; returns the latched code. The next
    ``supervise_kernel`` call applies the stop law."""
    if state[S_CODE] == 0.0:
        _latch(state, code, t, ARG_EXTERNAL, 0, value)
    return int(state[S_CODE])


def stop_record(state, n_joints: int) -> dict | None:
    """The latched stop as metrics.json records it: {"time_s", "cause", "code", "values": {input,
    index, value}}, or None when running."""
    code = int(state[S_CODE])
    if code == 0:
        return None
    arg = int(state[S_ARG])
    value = float(state[S_VALUE])
    values = {"input": ARG_NAMES[arg], "value": value if math.isfinite(value) else str(value)}
    if arg not in _NO_INDEX:
        values["index"] = int(state[S_INDEX])
    return {"time_s": float(state[S_TIME]), "cause": describe_stop(state), "code": code, "values": values}


_EXTERNAL_VALUE = {SUP_WATCHDOG: "for {:.6g} s", SUP_OVERRUN: "({:.0f} in a row)"}


def describe_stop(state) -> str | None:
    """The latched stop in words, e.g. "non-finite command: tau_cmd[1] = nan at t = 0.25 s"."""
    code = int(state[S_CODE])
    if code == 0:
        return None
    arg = int(state[S_ARG])
    name = STOP_NAMES.get(code, f"code {code}")
    value = float(state[S_VALUE])
    when = f"at t = {float(state[S_TIME]):.9g} s"  # 9 digits: a 10 kHz period of an hour-long run
    if arg == ARG_EXTERNAL:  # a stop found outside the kernel: its value (if any) qualifies it
        if not math.isfinite(value):
            return f"{name} {when}"
        return f"{name} {_EXTERNAL_VALUE.get(code, '({:.6g})').format(value)} {when}"
    what = ARG_NAMES[arg] if arg in _NO_INDEX else f"{ARG_NAMES[arg]}[{int(state[S_INDEX])}]"
    return f"{name}: {what} = {value:.6g} {when}"


_EMPTY = np.zeros(0)


def _is_vector(x) -> bool:
    """x is a contiguous 1-D float64 ndarray, which the kernel takes as it is."""
    return type(x) is np.ndarray and x.dtype == np.float64 and x.ndim == 1 and x.flags.c_contiguous


def supervised_estimates(controller):
    """(theta, theta_lo, theta_hi) of a controller's adaptive estimates for the pinned-bound warning
    (its ``supervised_estimates()`` method), or None for a controller without any. The loops call it
    every period: a controller should return arrays of its own, made once and kept current in place
    (as ``DualSpaceAdaptive`` does), valid until its next step."""
    f = getattr(controller, "supervised_estimates", None)
    return None if f is None else f()


class Supervisor:
    """The supervisor of one robot: ``step`` once per control period, between the controller and
    the actuators. tau_prev is the supervisor's own previous output (zero after ``reset``)."""

    def __init__(self, limits: SupervisorLimits, n_joints: int, Ts: float):
        if not isinstance(limits, SupervisorLimits):
            raise fail("Supervisor", "limits", "a SupervisorLimits", limits)
        check_int("Supervisor", "n_joints", n_joints, 1)
        check_period("Supervisor", Ts)
        self.limits = limits
        self.n = int(n_joints)
        self.Ts = float(Ts)
        self._lim = limits.vector()
        self._m = 0
        self.reset()

    def reset(self) -> None:
        """Everything back to the start: no latch, no warning, no history, tau_prev = 0."""
        self._state = initial_state(self.n, self._m)
        self._tau_prev = np.zeros(self.n)
        self._tau = np.zeros(self.n)
        self._detail = None

    def reset_stop(self) -> None:
        """The explicit reset of a stop (nothing else clears it). Clears the latch and the
        stale-encoder history; warnings, pinned timers and tau_prev are kept."""
        s = self._state
        self._detail = None
        s[S_CODE] = s[S_TIME] = s[S_ARG] = s[S_INDEX] = s[S_VALUE] = 0.0
        s[S_HAS_PREV] = 0.0
        s[N_HEADER:N_HEADER + 3 * self.n] = 0.0

    def _vec(self, name, x, size):
        if _is_vector(x) and x.shape[0] == size:
            return x  # the loops' own arrays: no conversion (this runs every period of a real-time loop)
        a = np.ascontiguousarray(x, dtype=float).reshape(-1)
        if a.shape[0] != size:
            raise ValueError(f"Supervisor.step: {name} has {a.shape[0]} values, expected {size}")
        return a

    def step(self, t, q_meas, qd_est, q_ref, tau_cmd, theta=None, bounds=None, x_est=None) -> np.ndarray:
        """t [s]; q_meas, qd_est, q_ref [rad, rad/s, rad] and tau_cmd [N.m] (n,); theta (m,) the
        adaptive estimates with bounds = (theta_lo, theta_hi), or None; x_est (3,) [m] the
        Cartesian estimate for the workspace check, or None. Returns the torque to apply [N.m] (a
        new array)."""
        n = self.n
        q = self._vec("q_meas", q_meas, n)
        qd = self._vec("qd_est", qd_est, n)
        qr = self._vec("q_ref", q_ref, n)
        tc = self._vec("tau_cmd", tau_cmd, n)
        if theta is None:
            th = lo = hi = _EMPTY
        else:
            th = theta if _is_vector(theta) else np.ascontiguousarray(theta, dtype=float).reshape(-1)
            if bounds is None:
                raise ValueError("Supervisor.step: theta given without bounds = (theta_lo, theta_hi)")
            lo = self._vec("theta_lo", bounds[0], th.shape[0])
            hi = self._vec("theta_hi", bounds[1], th.shape[0])
        self.resize(th.shape[0])
        x = _EMPTY if x_est is None else self._vec("x_est", x_est, 3)
        supervise_kernel(self._lim, self._state, float(t), q, qd, qr, x, th, lo, hi, tc, self._tau_prev, self.Ts,
                         self._tau)
        self._tau_prev[:] = self._tau
        return self._tau.copy()

    def resize(self, m: int) -> None:
        """Make room for m adaptive estimates (their pinned timers start cleared); the latch, the
        warnings and the encoder history are kept. ``step`` calls it with the number it is given."""
        if m != self._m:
            s = initial_state(self.n, m)
            k = N_HEADER + 3 * self.n
            s[:k] = self._state[:k]
            self._state, self._m = s, m

    @property
    def state(self) -> np.ndarray:
        """The kernel's state vector (a compiled loop updates it in place)."""
        return self._state

    def trigger(self, code: int, t: float, value: float = math.nan, detail: str | None = None) -> None:
        """Latch a stop found outside the supervisor (e.g. SUP_WATCHDOG, SUP_OVERRUN at time t [s],
        with the offending value); the next ``step`` applies the stop law. A stop already latched
        is kept (the first cause is the one recorded). ``detail``: words that say what failed (e.g.
        "my_module.MyPD.step raised ValueError: ..."), put into the cause after its name."""
        if code not in STOP_NAMES or code == SUP_OK:
            raise ValueError(f"Supervisor.trigger: code {code} is not a stop code ({sorted(STOP_NAMES)[1:]})")
        if not self.stopped and detail:
            self._detail = str(detail)
        latch_external(self._state, int(code), float(t), float(value))

    @property
    def record(self) -> dict | None:
        """The stop as metrics.json records it (see ``stop_record``), None when running."""
        rec = stop_record(self._state, self.n)
        if rec is not None and self._detail:
            rec["cause"] = self.cause
            rec["detail"] = self._detail
        return rec

    @property
    def code(self) -> int:
        """The latched code (SUP_OK when running)."""
        return int(self._state[S_CODE])

    @property
    def stopped(self) -> bool:
        return self._state[S_CODE] != 0.0

    @property
    def stop_time(self) -> float | None:
        """[s] the t of the period that latched the stop, None when running."""
        return float(self._state[S_TIME]) if self.stopped else None

    @property
    def cause(self) -> str | None:
        """The stop in words, naming the input and element, e.g.
        "non-finite command: tau_cmd[1] = nan at t = 0.25 s"; None when running."""
        cause = describe_stop(self._state)
        if cause is not None and self._detail:
            name = STOP_NAMES.get(self.code, "")
            cause = f"{name}: {self._detail}{cause[len(name):]}" if cause.startswith(name) else f"{cause}: {self._detail}"
        return cause

    @property
    def warnings(self) -> tuple[str, ...]:
        """The warnings raised since the last reset(), in words (empty: none)."""
        bits = int(self._state[S_WARN])
        return tuple(name for bit, name in WARNING_NAMES.items() if bits & bit)

    @property
    def warning_bits(self) -> int:
        return int(self._state[S_WARN])


@njit(cache=True)
def supervise_rows(lim_vector, Ts, q_meas, qd_est, q_ref, tau_cmd, codes, tau_out):
    """``supervise_kernel`` over the rows of (N, n) inputs, one row a period of a fresh supervisor
    whose latch is cleared after every stop, so that every row is checked on its own (re-checking a
    logged run against limits, or soaking the kernel with random inputs). Writes codes (N,) and
    tau_out (N, n); returns the worst |tau_out| / torque_limit (-1.0 if an output was non-finite)."""
    N, n = q_meas.shape
    state = initial_state_kernel(n)
    prev = np.zeros(n)
    tau = np.zeros(n)
    none = np.zeros(0)
    worst = 0.0
    L = lim_vector[L_TAU]
    for k in range(N):
        c = supervise_kernel(lim_vector, state, k * Ts, q_meas[k], qd_est[k], q_ref[k], none, none, none, none,
                             tau_cmd[k], prev, Ts, tau)
        codes[k] = c
        if c != SUP_OK:
            state[S_CODE] = 0.0
        for j in range(n):
            v = tau[j]
            tau_out[k, j] = v
            if not math.isfinite(v):
                worst = -1.0
            elif worst >= 0.0:
                worst = max(worst, abs(v) / L)
            prev[j] = v
    return worst


@njit(cache=True)
def initial_state_kernel(n):
    """``initial_state(n, 0)`` inside compiled code."""
    return np.zeros(N_HEADER + 3 * n)
