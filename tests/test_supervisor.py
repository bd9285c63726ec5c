"""The safety supervisor (pkmlab.control.supervisor): bounded, finite outputs whatever the inputs,
every non-finite input caught in its own period, latched stops, rate limit, the limit stops at
their exact crossing, the pinned warning, and the validation of SupervisorLimits.

Inputs per run: 3000 hypothesis examples (each 1 to 20 periods), plus 2 x 10^4 random, partly
non-finite periods through a compiled (nopython) loop that calls the kernel: over 2.3 x 10^4 in all.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, Phase, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from numba import njit

from pkmlab.control import supervisor as sv
from pkmlab.control.supervisor import (
    STOP_NAMES, SUP_JOINT_LIMIT, SUP_NONFINITE_COMMAND, SUP_NONFINITE_ESTIMATE, SUP_NONFINITE_MEASUREMENT,
    SUP_NONFINITE_PARAMETER, SUP_NONFINITE_REFERENCE, SUP_NONFINITE_TIME, SUP_OK, SUP_STALE_ENCODER,
    SUP_TRACKING_ERROR, SUP_VELOCITY_LIMIT, WARN_PINNED, Supervisor, SupervisorLimits, initial_state,
    supervise_kernel,
)
from pkmlab.errors import ConfigError

NAN, INF = math.nan, math.inf
_E = np.zeros(0)  # no Cartesian estimate
FAST = dict(deadline=None, database=None, phases=(Phase.generate, Phase.shrink),
            suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])

# ---------------------------------------------------------------- strategies and references

WILD = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([NAN, INF, -INF, 1e308, -1e308, 1e300, -1e300, 0.0, -0.0, 5e-324, 1.0, -1.0]),
)
FINITE = st.floats(-1e6, 1e6)


def _limit_pool(size=256, seed=2013):
    """Valid limits covering every option (each check on and off, both brakes, tight and loose
    values), drawn once: a hypothesis draw of one pool entry is far cheaper than nine draws."""
    rng = np.random.default_rng(seed)
    pool = []
    for i in range(size):
        lo = -10.0 ** rng.uniform(-3, 1) if i % 5 else 0.0
        brake = ("zero", "damping")[i % 2]
        pool.append(SupervisorLimits(
            torque_limit=float(10.0 ** rng.uniform(-3, 4)),
            joint_limits=(lo, lo + float(10.0 ** rng.uniform(-3, 1.3))),
            torque_rate_limit=float(rng.choice([0.0, 1e-3, 1.0, 250.0, 1e4, 1e7])),
            joint_velocity_limit=float(rng.choice([0.0, 1e-3, 2.0, 1e3])),
            tracking_error_limit=float(rng.choice([0.0, 1e-3, 0.5, 10.0])),
            stale_samples=int(rng.integers(0, 6)),
            pinned_time=float(rng.choice([0.0, 1e-4, 1e-3, 1.0])),
            brake=brake,
            brake_damping=float(rng.choice([1e-3, 2.5, 1e3])) if brake == "damping" else 0.0,
        ))
    return pool


LIMITS = st.sampled_from(_limit_pool())


def stop_law(lim: SupervisorLimits, qd) -> np.ndarray:
    """The stop law as the module's docstring states it."""
    qd = np.asarray(qd, dtype=float)
    if lim.brake == "zero" or not np.all(np.isfinite(qd)):
        return np.zeros_like(qd)
    with np.errstate(over="ignore"):
        return np.clip(-lim.brake_damping * qd, -lim.torque_limit, lim.torque_limit)


def assert_bounded(tau, L):
    assert np.all(np.isfinite(tau)), tau
    assert np.all(np.abs(tau) <= L), (tau, L)


def benign(n, lim: SupervisorLimits, rng_values):
    """Inputs that trip no check of ``lim``: q at the middle of the joint range, q_ref = q, no velocity."""
    mid = 0.5 * (lim.joint_limits[0] + lim.joint_limits[1])
    q = np.full(n, mid)
    return q, np.zeros(n), q.copy(), np.asarray(rng_values, dtype=float)


# ---------------------------------------------------------------- properties

@pytest.mark.slow(reason="about 2 s on the 2-core machine")
@settings(max_examples=750, **FAST)
@given(lim=LIMITS, Ts=st.sampled_from([1e-4, 1e-3, 0.25]),
       x=arrays(np.float64, st.tuples(st.integers(1, 2), st.sampled_from([5, 9, 13])), elements=WILD),
       th=st.one_of(st.none(), arrays(np.float64, 6, elements=WILD)))
def test_no_output_ever_leaves_the_torque_limit_nor_is_non_finite(lim, Ts, x, th):
    """Periods of arbitrary (NaN, inf, huge, subnormal) inputs, with and without adaptive estimates;
    a row of x is one period: t, q, qd, q_ref, tau (n each); th = theta, theta_lo, theta_hi (2 each)."""
    k, n = x.shape[0], (x.shape[1] - 1) // 4
    s = Supervisor(lim, n, Ts)
    for i in range(k):
        r = x[i]
        q, qd, qr, tc = (r[1 + j * n:1 + (j + 1) * n] for j in range(4))
        tau = s.step(r[0] if i % 2 else i * Ts, q, qd, qr, tc, None if th is None else th[:2],
                     None if th is None else (th[2:4], th[4:6]))
        assert_bounded(tau, lim.torque_limit)


INPUTS = ("q_meas", "qd_est", "q_ref", "tau_cmd", "theta", "theta_lo", "theta_hi", "t")
EXPECTED = dict(q_meas=SUP_NONFINITE_MEASUREMENT, qd_est=SUP_NONFINITE_ESTIMATE, q_ref=SUP_NONFINITE_REFERENCE,
                tau_cmd=SUP_NONFINITE_COMMAND, theta=SUP_NONFINITE_PARAMETER, theta_lo=SUP_NONFINITE_PARAMETER,
                theta_hi=SUP_NONFINITE_PARAMETER, t=SUP_NONFINITE_TIME)


@settings(max_examples=750, **FAST)
@given(lim=LIMITS, n=st.integers(1, 3), which=st.sampled_from(INPUTS), bad=st.sampled_from([NAN, INF, -INF]),
       before=st.integers(0, 2), cmd=arrays(np.float64, 3, elements=FINITE), pick=st.integers(0, 5))
def test_every_non_finite_input_is_caught_in_the_period_it_appears(lim, n, which, bad, before, cmd, pick):
    Ts = 1e-3
    s = Supervisor(lim, n, Ts)
    theta, bounds = np.array([0.5, 2.0]), (np.array([0.0, 1.0]), np.array([1.0, 3.0]))
    for k in range(before):
        s.step(k * Ts, *benign(n, lim, np.full(n, 0.5)), theta, bounds)
        assert not s.stopped
    q, qd, qr, tc = benign(n, lim, cmd[:n])
    args = dict(q_meas=q, qd_est=qd, q_ref=qr, tau_cmd=tc, theta=theta.copy(), theta_lo=bounds[0].copy(),
                theta_hi=bounds[1].copy())
    t = before * Ts
    if which == "t":
        t = bad
        where = "t ="
    else:
        j = pick % args[which].shape[0]
        args[which][j] = bad
        where = f"{which}[{j}] ="
    tau = s.step(t, args["q_meas"], args["qd_est"], args["q_ref"], args["tau_cmd"], args["theta"],
                 (args["theta_lo"], args["theta_hi"]))
    assert s.stopped and s.code == EXPECTED[which]
    assert s.cause.startswith(STOP_NAMES[EXPECTED[which]] + ": " + where), s.cause
    np.testing.assert_array_equal(tau, stop_law(lim, args["qd_est"]))
    assert_bounded(tau, lim.torque_limit)


@settings(max_examples=450, **FAST)
@given(lim=LIMITS, n=st.integers(1, 4), which=st.sampled_from(["tau_prev", "Ts", "lim_vector"]),
       bad=st.sampled_from([NAN, INF, -INF]), cmd=arrays(np.float64, 4, elements=FINITE), pick=st.integers(0, 9))
def test_the_kernel_catches_a_non_finite_previous_command_period_or_limit(lim, n, which, bad, cmd, pick):
    """The inputs the Python wrapper owns (tau_prev, Ts, the limits), through the kernel directly."""
    vec = lim.vector()
    q, qd, qr, tc = benign(n, lim, cmd[:n])
    prev = np.zeros(n)
    Ts = 1e-3
    j = pick % (n if which == "tau_prev" else vec.shape[0])
    if which == "tau_prev":
        prev[j] = bad
        code = SUP_NONFINITE_COMMAND
    elif which == "Ts":
        Ts = bad
        code = SUP_NONFINITE_TIME
    else:
        vec[j] = bad
        code = SUP_NONFINITE_PARAMETER
    state = initial_state(n)
    out = np.full(n, 123.0)
    e = np.zeros(0)
    assert supervise_kernel(vec, state, 0.0, q, qd, qr, e, e, e, e, tc, prev, Ts, out) == code
    assert state[sv.S_CODE] == code
    assert np.all(np.isfinite(out)) and np.all(np.abs(out) <= lim.torque_limit)
    if which != "lim_vector":
        np.testing.assert_array_equal(out, stop_law(lim, qd))


TRIGGERS = ("nan_q", "inf_tau", "joint_limit", "nan_theta")


@settings(max_examples=450, **FAST)
@given(lim=LIMITS, trigger=st.sampled_from(TRIGGERS), calm=st.integers(0, 15),
       x=arrays(np.float64, st.tuples(st.integers(1, 4), st.just(4), st.integers(1, 3)), elements=WILD))
def test_a_stop_stays_latched_over_any_later_inputs_until_reset_stop(lim, trigger, calm, x):
    """x[k] = (q_meas, qd_est, q_ref, tau_cmd) of period k after the stop; bit k of calm: benign instead."""
    K, n = x.shape[0], x.shape[2]
    Ts = 1e-3
    s = Supervisor(lim, n, Ts)
    q, qd, qr, tc = benign(n, lim, np.zeros(n))
    theta, bounds = None, None
    if trigger == "nan_q":
        q[0] = NAN
    elif trigger == "inf_tau":
        tc[-1] = INF
    elif trigger == "joint_limit":
        q[0] = lim.joint_limits[1] + 1.0
    else:
        theta, bounds = [NAN], ([0.0], [1.0])
    s.step(0.0, q, qd, qr, tc, theta, bounds)
    assert s.stopped
    code, cause, t_stop = s.code, s.cause, s.stop_time
    assert t_stop == 0.0
    for k in range(1, K + 1):
        later = list(x[k - 1])
        if calm >> (k - 1) & 1:  # benign inputs too: nothing but reset_stop clears the latch
            later = list(benign(n, lim, np.zeros(n)))
        tau = s.step(k * Ts, *later)
        assert s.stopped and s.code == code and s.cause == cause and s.stop_time == t_stop
        np.testing.assert_array_equal(tau, stop_law(lim, later[1]))
        assert_bounded(tau, lim.torque_limit)
    s.reset_stop()
    assert not s.stopped and s.cause is None and s.stop_time is None
    s.step(1.0, *benign(n, lim, np.zeros(n)))
    assert not s.stopped


@settings(max_examples=450, **FAST)
@given(lim=LIMITS, Ts=st.sampled_from([1e-4, 1e-3, 0.01]), rate=st.floats(1e-2, 1e7),
       cmds=arrays(np.float64, st.tuples(st.integers(1, 6), st.integers(1, 3)),
                   elements=st.one_of(FINITE, st.sampled_from([1e308, -1e308, 0.0, 1.0, -1.0]))))
def test_the_rate_limit_holds_between_consecutive_outputs(lim, Ts, rate, cmds):
    n = cmds.shape[1]
    lim = SupervisorLimits(lim.torque_limit, lim.joint_limits, torque_rate_limit=rate, brake=lim.brake,
                           brake_damping=lim.brake_damping)
    s = Supervisor(lim, n, Ts)
    prev = np.zeros(n)
    dmax = rate * Ts
    for k, tc in enumerate(cmds):
        q, qd, qr, _ = benign(n, lim, tc)
        tau = s.step(k * Ts, q, qd, qr, tc)
        assert not s.stopped
        assert_bounded(tau, lim.torque_limit)
        assert np.all(np.abs(tau - prev) <= dmax * (1 + 1e-12)), (tau, prev, dmax)
        # and the output is the closest value to the clipped command the two limits allow
        want = np.clip(np.clip(tc, -lim.torque_limit, lim.torque_limit), prev - dmax, prev + dmax)
        np.testing.assert_allclose(tau, np.clip(want, -lim.torque_limit, lim.torque_limit), rtol=0, atol=1e-12)
        prev = tau


@settings(max_examples=150, **FAST)
@given(pinned_time=st.sampled_from([0.0, 0.125, 0.5]),
       picks=arrays(np.int64, st.tuples(st.integers(1, 20), st.just(2)), elements=st.integers(0, 3)))
def test_the_pinned_warning_follows_the_time_at_a_bound_and_never_stops(pinned_time, picks):
    Ts = 0.0625  # exact binary times: the reference model below compares exactly
    lim = SupervisorLimits(5.0, (-1.0, 1.0), pinned_time=pinned_time)
    s = Supervisor(lim, 2, Ts)
    lo, hi = np.array([0.0, 10.0]), np.array([1.0, 20.0])
    since = [None, None]
    warned = False
    values = np.array([[-0.5, 10.0], [0.5, 15.0], [1.0, 20.0], [0.0, 25.0]])  # in, at or past a bound
    for k, (a, b) in enumerate(picks):
        t = k * Ts
        theta = np.array([values[a, 0], values[b, 1]])
        for i in range(2):
            if theta[i] <= lo[i] or theta[i] >= hi[i]:
                since[i] = t if since[i] is None else since[i]
                warned |= pinned_time > 0 and t - since[i] >= pinned_time
            else:
                since[i] = None
        tau = s.step(t, [0.0, 0.0], [0.0, 0.0], [0.0, 0.0], [1.0, -1.0], theta, (lo, hi))
        assert not s.stopped
        np.testing.assert_array_equal(tau, [1.0, -1.0])
        assert (s.warning_bits & WARN_PINNED != 0) == warned
        assert s.warnings == (("adaptive estimate pinned at a bound",) if warned else ())


# ---------------------------------------------------------------- the limit stops, hand-computed

def run(lim, n, Ts, rows):
    """Step through rows of (q_meas, qd_est, q_ref); the index of the period that stopped (or None)."""
    s = Supervisor(lim, n, Ts)
    for k, (q, qd, qr) in enumerate(rows):
        s.step(k * Ts, q, qd, qr, np.zeros(n))
        if s.stopped:
            return k, s
    return None, s


def test_joint_limit_stop_exactly_past_the_bound():
    lim = SupervisorLimits(1.0, (-1.0, 1.0))
    # q = 0, 0.25, ..., 1.0 (at the bound: allowed), 1.25: the stop is the 6th period (k = 5)
    k, s = run(lim, 1, 0.5, [([0.25 * i], [0.0], [0.25 * i]) for i in range(8)])
    assert k == 5 and s.code == SUP_JOINT_LIMIT and s.stop_time == 2.5
    assert s.cause == "joint limit: q_meas[0] = 1.25 at t = 2.5 s"
    # one ulp past either bound stops, the bound itself does not
    assert run(lim, 2, 1e-3, [([1.0, -1.0], [0, 0], [1.0, -1.0])])[0] is None
    k, s = run(lim, 2, 1e-3, [([0.0, 0.0], [0, 0], [0, 0]), ([0.0, np.nextafter(-1.0, -2.0)], [0, 0], [0, 0])])
    assert k == 1 and s.code == SUP_JOINT_LIMIT and "q_meas[1]" in s.cause


def test_velocity_stop_exactly_past_the_limit_and_off_at_zero():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), joint_velocity_limit=2.0)
    k, s = run(lim, 2, 1e-3, [([0, 0], [0.0, -0.5 * i], [0, 0]) for i in range(8)])  # -2.0 ok, -2.5 stops
    assert k == 5 and s.code == SUP_VELOCITY_LIMIT and s.cause.startswith("joint velocity limit: qd_est[1] = -2.5")
    assert run(lim, 1, 1e-3, [([0], [np.nextafter(2.0, 3.0)], [0])])[0] == 0
    assert run(SupervisorLimits(1.0, (-1.0, 1.0)), 1, 1e-3, [([0], [1e300], [0])])[0] is None


def test_tracking_error_stop_exactly_past_the_limit():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), tracking_error_limit=0.5)
    # q_ref - q_meas = 0.125 k: 0.5 at k = 4 is allowed, 0.625 at k = 5 stops
    k, s = run(lim, 1, 0.25, [([0.0], [0.0], [0.125 * i]) for i in range(8)])
    assert k == 5 and s.code == SUP_TRACKING_ERROR and s.stop_time == 1.25
    assert s.cause == "tracking error limit: q_ref - q_meas[0] = 0.625 at t = 1.25 s"
    assert run(lim, 1, 0.25, [([0.25], [0.0], [-0.25])])[0] is None  # |e| = 0.5 exactly
    assert run(lim, 1, 0.25, [([0.25], [0.0], [np.nextafter(0.75, 1.0)])])[0] == 0  # 0.5 + 1 ulp(0.75)


def test_stale_encoder_stop_after_stale_samples_identical_readings_with_a_moving_reference():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), stale_samples=3)
    # joint 1 frozen at 0.1 while its reference moves: periods 1, 2, 3 each repeat the reading
    rows = [([0.01 * i, 0.1], [0, 0], [0.01 * i, 0.1 + 0.01 * i]) for i in range(8)]
    k, s = run(lim, 2, 0.25, rows)
    assert k == 3 and s.code == SUP_STALE_ENCODER and s.stop_time == 0.75
    assert s.cause.startswith("stale encoder: q_meas[1] = 0.1")
    # a still reference is not stale (the robot is meant to stand still)
    assert run(lim, 1, 0.25, [([0.1], [0], [0.2])] * 10)[0] is None
    # a period where the reading changes restarts the count: stop 3 periods after it
    rows = [([0.1], [0], [0.1 + 0.01 * i]) for i in range(3)] + [([0.2], [0], [0.2])] + \
        [([0.2], [0], [0.21 + 0.01 * i]) for i in range(5)]
    assert run(lim, 1, 0.25, rows)[0] == 6
    # a reference that pauses does not: what counts is how far it went from the reading since it last changed
    rows = [([0.1], [0], [0.1]), ([0.1], [0], [0.2]), ([0.1], [0], [0.2]), ([0.1], [0], [0.2]),
            ([0.1], [0], [0.2]), ([0.1], [0], [0.3])]
    assert run(lim, 1, 0.25, rows)[0] == 3
    # a reference coming back towards a robot ahead of it (a reversal) does not stop, however far it moves
    rows = [([0.5], [0], [0.5 - 0.3 + 0.01 * i]) for i in range(30)]
    assert run(lim, 1, 0.25, rows)[0] is None
    # off at 0
    assert run(SupervisorLimits(1.0, (-1.0, 1.0)), 1, 0.25, [([0.1], [0], [0.01 * i]) for i in range(20)])[0] is None
    # reset_stop clears the history: a still-frozen encoder stops again 3 periods later
    s.reset_stop()
    for i in range(3):
        s.step(10.0 + i, [0.5, 0.1], [0, 0], [0.5, 0.5 + i], [0, 0])
        assert not s.stopped
    s.step(13.0, [0.5, 0.1], [0, 0], [0.5, 3.5], [0, 0])
    assert s.code == SUP_STALE_ENCODER and s.stop_time == 13.0


def test_pinned_warning_after_pinned_time_only():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), pinned_time=0.5)
    s = Supervisor(lim, 1, 0.125)
    bounds = ([0.0], [1.0])
    for k in range(12):  # theta at its upper bound from k = 2 (t = 0.25): warning at t = 0.75 (k = 6)
        s.step(0.125 * k, [0.0], [0.0], [0.0], [0.5], [1.0 if k >= 2 else 0.5], bounds)
        assert not s.stopped
        assert bool(s.warning_bits & WARN_PINNED) == (k >= 6), k
    s.reset()
    assert s.warnings == ()


def test_stop_law_damping_values_and_zero_on_a_non_finite_estimate():
    lim = SupervisorLimits(2.0, (-1.0, 1.0), brake="damping", brake_damping=3.0)
    s = Supervisor(lim, 3, 1e-3)
    s.step(0.0, [2.0, 0.0, 0.0], [0.5, -0.25, 1.0], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0])  # joint limit
    assert s.code == SUP_JOINT_LIMIT
    np.testing.assert_array_equal(s.step(1e-3, [0.0] * 3, [0.5, -0.25, 1.0], [0.0] * 3, [0.0] * 3), [-1.5, 0.75, -2.0])
    np.testing.assert_array_equal(s.step(2e-3, [0.0] * 3, [1e308, -1e308, 0.0], [0.0] * 3, [0.0] * 3), [-2.0, 2.0, 0.0])
    np.testing.assert_array_equal(s.step(3e-3, [0.0] * 3, [0.5, NAN, 1.0], [0.0] * 3, [0.0] * 3), [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(s.step(4e-3, [0.0] * 3, [0.5, 0.0, -INF], [0.0] * 3, [0.0] * 3), [0.0, 0.0, 0.0])


def test_the_checks_run_in_order_measurement_estimate_reference_parameters_command():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), tracking_error_limit=0.1)
    cases = [
        (dict(q=[NAN], qd=[NAN], qr=[NAN], th=[NAN], tc=[NAN]), SUP_NONFINITE_MEASUREMENT),
        (dict(q=[0.0], qd=[INF], qr=[NAN], th=[NAN], tc=[NAN]), SUP_NONFINITE_ESTIMATE),
        (dict(q=[0.0], qd=[0.0], qr=[-INF], th=[NAN], tc=[NAN]), SUP_NONFINITE_REFERENCE),
        (dict(q=[0.0], qd=[0.0], qr=[0.0], th=[NAN], tc=[NAN]), SUP_NONFINITE_PARAMETER),
        (dict(q=[0.0], qd=[0.0], qr=[0.0], th=[0.5], tc=[NAN]), SUP_NONFINITE_COMMAND),
        (dict(q=[5.0], qd=[0.0], qr=[0.0], th=[0.5], tc=[0.0]), SUP_JOINT_LIMIT),  # before tracking
        (dict(q=[0.0], qd=[0.0], qr=[0.5], th=[0.5], tc=[0.0]), SUP_TRACKING_ERROR),
    ]
    for c, code in cases:
        s = Supervisor(lim, 1, 1e-3)
        s.step(0.0, c["q"], c["qd"], c["qr"], c["tc"], c["th"], ([0.0], [1.0]))
        assert s.code == code, (c, s.cause)
    s = Supervisor(lim, 1, 1e-3)
    assert s.step(0.0, [0.0], [0.0], [0.05], [3.0]).tolist() == [1.0] and s.code == SUP_OK and s.cause is None


# ---------------------------------------------------------------- the kernel in nopython mode

@njit
def _fuzz_loop(lim, q, qd, qr, tc, theta, lo, hi, Ts, out):
    """Every row one period, latching cleared after each stop so that every row is checked; the
    worst |tau| / torque_limit seen (must be <= 1) and -1 if any output was non-finite."""
    n = q.shape[1]
    state = np.zeros(sv.N_HEADER + 3 * n + theta.shape[1])
    prev = np.zeros(n)
    tau = np.zeros(n)
    worst = 0.0
    stops = 0
    for k in range(q.shape[0]):
        code = supervise_kernel(lim, state, k * Ts, q[k], qd[k], qr[k], _E, theta[k], lo[k], hi[k], tc[k], prev, Ts, tau)
        if code != 0:
            stops += 1
            state[0] = 0.0
        for j in range(n):
            if not np.isfinite(tau[j]):
                return -1.0, stops
            worst = max(worst, abs(tau[j]) / lim[0])
            prev[j] = tau[j]
        out[k] = code
    return worst, stops


def _wild_array(rng, shape, p_bad):
    a = rng.normal(0.0, 1.0, shape) * 10.0 ** rng.integers(-3, 6, shape)
    pick = rng.random(shape) < p_bad
    a[pick] = rng.choice([np.nan, np.inf, -np.inf, 1e308, -1e308], pick.sum())
    return a


@pytest.mark.parametrize("brake", ["zero", "damping"])
def test_kernel_compiles_in_nopython_mode_and_bounds_10k_random_periods(brake):
    lim = SupervisorLimits(3.0, (-2.0, 2.0), torque_rate_limit=1e4, joint_velocity_limit=50.0,
                           tracking_error_limit=1.0, stale_samples=2, pinned_time=1e-3, brake=brake,
                           brake_damping=4.0 if brake == "damping" else 0.0)
    # direct call with numpy arrays
    n, N = 3, 10_000
    state = initial_state(n, 2)
    out = np.zeros(n)
    code = supervise_kernel(lim.vector(), state, 0.0, np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(0), np.array([0.5, 0.5]),
                            np.zeros(2), np.ones(2), np.array([5.0, -5.0, 0.1]), np.zeros(n), 1e-4, out)
    assert code == SUP_OK and out.tolist() == [1.0, -1.0, 0.1]  # rate limit 1e4 * 1e-4 = 1 N.m
    assert supervise_kernel.nopython_signatures  # compiled, no object-mode fallback
    # a compiled caller: only compiles if the kernel is nopython-callable
    rng = np.random.default_rng(7 if brake == "zero" else 8)
    q = rng.uniform(-2.5, 2.5, (N, n))
    q[rng.random((N, n)) < 0.01] = np.nan
    codes = np.zeros(N, dtype=np.int64)
    worst, stops = _fuzz_loop(lim.vector(), q, _wild_array(rng, (N, n), 0.01), q + rng.normal(0, 0.5, (N, n)),
                              _wild_array(rng, (N, n), 0.01), _wild_array(rng, (N, 2), 0.01),
                              np.zeros((N, 2)), np.ones((N, 2)), 1e-4, codes)
    assert 0.0 <= worst <= 1.0
    assert stops > 0 and (codes == SUP_OK).any()
    assert set(np.unique(codes)) <= set(STOP_NAMES)


# ---------------------------------------------------------------- SupervisorLimits validation

@pytest.mark.parametrize("kwargs, message", [
    (dict(torque_limit=NAN), r"SupervisorLimits.torque_limit: expected a finite value > 0 N.m, got nan"),
    (dict(torque_limit=-1.0), r"SupervisorLimits.torque_limit: expected a finite value > 0 N.m, got -1.0"),
    (dict(torque_limit=0.0), r"torque_limit: expected a finite value > 0 N.m, got 0.0"),
    (dict(torque_limit=INF), r"torque_limit: expected a finite value > 0 N.m, got inf"),
    (dict(joint_limits=(1.0, -1.0)), r"joint_limits: expected \(low, high\) \[rad\] with low < high, got \(1.0, -1.0\)"),
    (dict(joint_limits=(0.5, 0.5)), r"joint_limits: expected \(low, high\) \[rad\] with low < high"),
    (dict(joint_limits=(NAN, 1.0)), r"joint_limits: expected \(low, high\) \[rad\] finite with low < high, got \(nan, 1.0\)"),
    (dict(joint_limits=(-INF, INF)), r"joint_limits: expected \(low, high\) \[rad\] finite"),
    (dict(joint_limits=1.0), r"joint_limits: expected a sequence of 2"),
    (dict(torque_rate_limit=-5.0), r"torque_rate_limit: expected a finite value >= 0 N.m/s, got -5.0"),
    (dict(torque_rate_limit=NAN), r"torque_rate_limit: expected a finite value >= 0 N.m/s, got nan"),
    (dict(joint_velocity_limit=INF), r"joint_velocity_limit: expected a finite value >= 0 rad/s, got inf"),
    (dict(joint_velocity_limit=-1.0), r"joint_velocity_limit: expected a finite value >= 0 rad/s"),
    (dict(tracking_error_limit=NAN), r"tracking_error_limit: expected a finite value >= 0 rad, got nan"),
    (dict(tracking_error_limit=-0.1), r"tracking_error_limit: expected a finite value >= 0 rad, got -0.1"),
    (dict(stale_samples=-1), r"stale_samples: expected an integer >= 0, got -1"),
    (dict(stale_samples=2.5), r"stale_samples: expected an integer >= 0, got 2.5"),
    (dict(stale_samples=True), r"stale_samples: expected an integer >= 0, got True"),
    (dict(pinned_time=-1.0), r"pinned_time: expected a finite value >= 0 s, got -1.0"),
    (dict(pinned_time=NAN), r"pinned_time: expected a finite value >= 0 s, got nan"),
    (dict(brake="hard"), r"brake: expected one of 'zero', 'damping', got 'hard'"),
    (dict(brake="damping"), r'brake_damping: expected a finite value > 0 N.m.s/rad with brake = "damping", got 0.0'),
    (dict(brake="damping", brake_damping=NAN), r"brake_damping: expected a finite value >= 0 N.m.s/rad, got nan"),
    (dict(brake_damping=-2.0), r"brake_damping: expected a finite value >= 0 N.m.s/rad, got -2.0"),
])
def test_limits_refuse_nan_negative_and_swapped_values(kwargs, message):
    base = dict(torque_limit=1.0, joint_limits=(-1.0, 1.0))
    with pytest.raises(ConfigError, match=message):
        SupervisorLimits(**{**base, **kwargs})


def test_limits_vector_and_supervisor_arguments():
    lim = SupervisorLimits(2.0, [-1, 1], torque_rate_limit=10.0, joint_velocity_limit=3.0, tracking_error_limit=0.2,
                           stale_samples=4, pinned_time=0.5, brake="damping", brake_damping=1.5)
    assert lim.joint_limits == (-1.0, 1.0)
    assert lim.vector().tolist() == [2.0, 10.0, -1.0, 1.0, 3.0, 0.2, 4.0, 0.5, 1.0, 1.5] + [0.0] * 9
    with pytest.raises(ConfigError, match="Supervisor.Ts: expected a finite value > 0 s, got nan"):
        Supervisor(lim, 2, NAN)
    with pytest.raises(ConfigError, match="Supervisor.n_joints: expected an integer >= 1, got 0"):
        Supervisor(lim, 0, 1e-3)
    with pytest.raises(ValueError, match="q_meas has 1 values, expected 2"):
        Supervisor(lim, 2, 1e-3).step(0.0, [0.0], [0.0, 0.0], [0.0, 0.0], [0.0, 0.0])


def test_stale_motion_is_the_reference_motion_since_the_reading_last_changed():
    """A frozen reading stops once the reference has moved by more than stale_motion since the reading
    last changed: in the first period for a fast reference, later for a slow one; a slow robot whose
    reading changes every other period (less than a count per period) never stops."""
    lim = SupervisorLimits(1.0, (-1.0, 1.0), stale_samples=1, stale_motion=1e-3)
    fast = [([0.1], [0], [0.1 + 2e-3 * i]) for i in range(3)]
    k, s = run(lim, 1, 1e-3, fast)
    assert k == 1 and s.cause.startswith("stale encoder: q_meas[0]") and s.cause.endswith("t = 0.001 s")
    slow = [([0.1], [0], [0.1 + 4e-4 * i]) for i in range(20)]
    assert run(lim, 1, 1e-3, slow)[0] == 3  # 1.2e-3 rad since period 0 (0.8e-3 at period 2)
    counting = [([0.1 + 1e-3 * (i // 2)], [0], [0.1 + 4e-4 * i]) for i in range(40)]
    assert run(lim, 1, 1e-3, counting)[0] is None


def test_workspace_box_and_radius_stop_on_the_estimate():
    lim = SupervisorLimits(1.0, (-1.0, 1.0), workspace_box=((-0.2, 0.2), (-0.2, 0.2), (-0.7, -0.4)),
                           workspace_radius=0.15)
    s = Supervisor(lim, 2, 1e-3)
    z = np.zeros(2)
    assert not s.stopped and np.allclose(s.step(0.0, z, z, z, [0.5, -0.5], x_est=[0.1, 0.1, -0.5]), [0.5, -0.5])
    assert not s.stopped  # rho = 0.141 < 0.15
    tau = s.step(1e-3, z, z, z, [0.5, -0.5], x_est=[0.12, 0.12, -0.5])  # rho = 0.170
    assert s.code == sv.SUP_WORKSPACE_LIMIT and tau.tolist() == [0.0, 0.0]
    assert s.record["values"] == {"input": "x_est", "value": pytest.approx(0.12 * 2**0.5), "index": 3}
    s.reset()
    s.step(0.0, z, z, z, z, x_est=[0.0, 0.0, -0.71])
    assert s.code == sv.SUP_WORKSPACE_LIMIT and "x_est[2] = -0.71" in s.cause
    s.reset()
    s.step(0.0, z, z, z, z, x_est=[0.0, NAN, -0.5])
    assert s.code == SUP_NONFINITE_ESTIMATE and "x_est[1] = nan" in s.cause
    s.reset()  # no estimate given: no workspace check
    s.step(0.0, z, z, z, z)
    assert not s.stopped
    with pytest.raises(ConfigError, match="workspace_radius"):
        SupervisorLimits(1.0, (-1.0, 1.0), workspace_radius=0.1)
    with pytest.raises(ConfigError, match="workspace_box"):
        SupervisorLimits(1.0, (-1.0, 1.0), workspace_box=((0.0, 1.0), (0.0, 1.0)))


# the box's centre (0.2, -0.1) against the centres a wrong measure would use: the origin, (0.2, 0.2) (y about x's
# centre), (-0.1, 0.2) (swapped), (-0.1, -0.1) (x about y's centre); each of the last four cases stops only about
# the right centre and is inside about one of the wrong ones, the first is inside only about the right one
RADIUS_CASES = [
    ([0.3, 0.0, -0.5], False),   # 0.141 m from (0.2, -0.1); >= 0.22 m from every wrong centre
    ([0.2, -0.1, -0.5], False),  # on the axis
    ([0.3, -0.2, -0.5], False),  # 0.141 m
    ([0.05, 0.05, -0.5], True),  # 0.212 m; 0.071 m from the origin
    ([0.2, 0.1, -0.5], True),    # 0.2 m; 0.1 m from (0.2, 0.2)
    ([0.0, 0.1, -0.5], True),    # 0.283 m; 0.141 m from (-0.1, 0.2)
    ([0.0, -0.1, -0.5], True),   # 0.2 m; 0.1 m from (-0.1, -0.1)
]


@pytest.mark.parametrize("x_est, stops", RADIUS_CASES)
def test_the_radius_is_about_the_centre_of_the_x_range_and_of_the_y_range(x_est, stops):
    """A box whose x and y centres differ (0.2 and -0.1 m): the radius is measured about (0.2, -0.1), not about
    the origin, (0.2, 0.2) (x's centre for y) or (-0.1, 0.2) (swapped). Every other test box has equal centres."""
    box = ((0.0, 0.4), (-0.3, 0.1), (-0.7, -0.4))
    s = Supervisor(SupervisorLimits(1.0, (-1.0, 1.0), workspace_box=box, workspace_radius=0.15), 2, 1e-3)
    z = np.zeros(2)
    s.step(0.0, z, z, z, z, x_est=x_est)
    rho = math.hypot(x_est[0] - 0.2, x_est[1] + 0.1)
    assert (rho > 0.15) == stops  # the case's own arithmetic
    assert s.stopped == stops, (x_est, s.cause)
    if stops:
        assert s.code == sv.SUP_WORKSPACE_LIMIT and s.record["values"] == {"input": "x_est", "index": 3,
                                                                           "value": pytest.approx(rho)}


def test_trigger_latches_an_outside_stop_and_keeps_the_first_cause():
    lim = SupervisorLimits(2.0, (-1.0, 1.0), brake="damping", brake_damping=1.0)
    s = Supervisor(lim, 2, 1e-3)
    z = np.zeros(2)
    s.step(0.0, z, z, z, [1.0, 1.0])
    s.trigger(sv.SUP_WATCHDOG, 0.002, 0.0035)
    tau = s.step(0.003, z, [0.5, -4.0], z, [1.0, 1.0])
    assert tau.tolist() == [-0.5, 2.0]  # the damping stop law, clipped
    s.trigger(sv.SUP_OVERRUN, 0.004)
    rec = s.record
    assert rec["code"] == sv.SUP_WATCHDOG and rec["time_s"] == 0.002
    assert rec["cause"] == "watchdog: no fresh encoder sample for 0.0035 s at t = 0.002 s"
    with pytest.raises(ValueError, match="not a stop code"):
        s.trigger(99, 0.0)
    s.reset_stop()
    assert s.record is None and np.allclose(s.step(0.005, z, z, z, [1.0, 1.0]), [1.0, 1.0])
