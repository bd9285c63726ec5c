"""The fixed-rate control loop: the simulations' observer, controller and supervisor objects run
against a ``HardwareInterface`` at a period T, timed by a monotonic clock.

The hardware's lifecycle (realtime/lifecycle.py, after ros2_control): ``run`` configures the
hardware if it is UNCONFIGURED, activates it, runs, then deactivates it and cleans up what it
configured itself (hardware the caller configured is left INACTIVE for the caller), also after a
stop, an exception or Ctrl-C. A configure or activate that fails raises ``HardwareError`` with
the hook's cause: nothing was written to the drives. A ``read``/``write`` that raises during the
run (``HardwareError``), or hardware that leaves ACTIVE (its driver's ``error()``), ends the run in
an emergency stop: ``hw.estop()`` at once, no hold (the hardware cannot be trusted to be read),
the cause "hardware failure: ..." in the result and its estop record, then the deactivate and
cleanup as always. An object with only read/write/estop (the interface before the lifecycle) is
run through ``LegacyHardware``: its transitions do nothing, as before.

Period k has the ideal start t0 + k T (time.perf_counter: CLOCK_MONOTONIC on Linux) and the
time t_k on the reference's grid (spacing Ts, the model's control period). Each period, in the
order of ``pkmlab.simulation.closed_loop.simulate``:

1. read the newest encoder sample q_k (a sample that is not fresh counts as stale; none fresh
   for longer than stale_timeout_s trips the watchdog, SUP_WATCHDOG; so does a stale sample while
   the hardware reports a fault, ``hw.fault`` not None -- e.g. UdpHardware's lost link -- at once,
   before the supervisor's own checks could blame the stale encoder);
2. the observer's estimate: q'_k (joint observers) or z_k = [x_k, x'_k] (Cartesian; a
   non-finite z_k latches SUP_ESTIMATOR_FAILED). On a stale sample the estimate and the backward
   difference q'_diff are held, not recomputed from a difference of zero; the next fresh sample's
   differences are over the m periods it spans (pkmlab's observers: ``update(q, m)``; another
   observer is updated on fresh samples only). Otherwise one missed STATE read as a stop and then
   a double step: at R4's joint speeds the difference jumped to twice the speed and tripped the
   supervisor's velocity limit. On time (every sample fresh) the loop is ``simulate`` bit for bit;
3. the controller's command tau_cmd,k from (q_k, estimate, reference row k) (a controller
   status != 0 latches SUP_CONTROLLER_FAILED);
4. the supervisor's output tau_k from (t_k, q_k, q'_k, q_d,k, tau_cmd,k, the adaptive
   estimates and their bounds, x_k): tau_cmd,k clipped and rate-limited, or its stop law. The
   joint velocity it reads is the observer's q'_k, or, for a Cartesian estimate and once
   stopped, the backward difference (q_k - q_{k-1}) / Ts (as in ``simulate``);
5. write tau_k to the hardware; copy the period's signals into the preallocated ring log;
6. sleep (time.sleep) until t0 + (k+1) T - spin_s, then busy-spin to t0 + (k+1) T: sleeping
   alone wakes up tens of µs late, spinning alone burns a core.

A late period starts as soon as the previous one ends (the loop catches up; no period is
skipped, so reference row k always meets the k-th sample). Its work ending after t0 + (k+1) T
is an overrun; with overrun_policy "stop", max_consecutive_overruns of them in a row latch
SUP_OVERRUN. Every stop is latched in the supervisor (``Supervisor.trigger`` for the loop's
own), so its stop law gives the torque: with the "zero" law the loop calls hw.estop() (the
drives' own safe torque off) in the period of the stop; with a braking law ("damping") it writes
the braking torques for hold_s and calls hw.estop() at the end of it. Either way it keeps reading
and writing the stop law's torque for hold_s (the log shows the stop; the observer and the
controller are no longer run), then ends. An exception inside the loop
(KeyboardInterrupt included) e-stops the hardware at once; the log is kept and the exception
re-raised with the LoopResult attached (``exc.loop_result``, also ``ControlLoop.last_result``).

While the loop runs the Python garbage collector is disabled (gc.disable(): a collection pause
would be an overrun) and, with ``realtime``, the thread asks for SCHED_FIFO and is pinned to
one CPU; the original policy, priority and affinity are restored afterwards. Nothing is
allocated for the log and nothing touches the disk inside the loop.

Units: s, rad, rad/s, N.m.
"""

from __future__ import annotations

import gc
import math
import os
import time
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from ..control.supervisor import (SUP_CONTROLLER_FAILED, SUP_ESTIMATOR_FAILED, SUP_OVERRUN, SUP_WATCHDOG, Supervisor,
                                  hold_stale_count, supervised_estimates)
from ..simulation.closed_loop import RESULT_ESTOP, RESULT_OK, Log, RefSample, finish_supervised
from ..validation import check_choice, check_int, check_nonnegative, check_period, check_reference, fail, fmt
from .interface import HardwareInterface
from .lifecycle import (ACTIVE, FINALIZED, INACTIVE, UNCONFIGURED, HardwareError, HardwareLifecycle, LegacyHardware,
                        NotActiveError)
from ..estimation.cartesian import FKDifferentiator
from ..estimation.velocity import BackwardDifference, HighGainObserver
from .step import CompiledStep, reset_blocks
from .ringlog import (FLAG_HOLD, FLAG_OVERRUN, FLAG_STALE, FLAG_STOP, ON_FULL, RingLog)
from .timing import TimingStats

OVERRUN_POLICIES = ("stop", "continue")
DEFAULT_PRIORITY = 80
"""SCHED_FIFO priority asked for (1-99): above the kernel's threaded interrupts (50)."""
DEFAULT_SPIN_S = 200e-6
"""[s] the busy-spin at the end of each period (at most a quarter of the period)."""
THROTTLED_SPIN_S = 40e-6
"""[s] the busy-spin of a period <= SPIN_WHOLE_PERIOD_S under SCHED_FIFO with the kernel's RT
throttling on (``rt_throttle``): the loop sleeps until then (a SCHED_FIFO wake-up is late by ~6 us,
p99 13-26 us, measured on the 2-core machine under load) so that it never uses a whole core."""


def rt_throttle() -> tuple[int, int] | None:
    """The kernel's real-time throttling (sched_rt_runtime_us, sched_rt_period_us) [us], or None when
    it is off (runtime -1) or unknown. With it on (Linux's default: 950000 of 1000000) a SCHED_FIFO
    thread that never sleeps is stopped for the rest of each period (50 ms every second): a loop
    spinning whole periods at 10 kHz then loses 500 periods at once (seen: the target silent for
    86 ms, the link declared lost)."""
    try:
        with open("/proc/sys/kernel/sched_rt_runtime_us") as f:
            runtime = int(f.read())
        with open("/proc/sys/kernel/sched_rt_period_us") as f:
            period = int(f.read())
    except (OSError, ValueError):
        return None
    return None if runtime < 0 or runtime >= period else (runtime, period)


def default_spin(period_s: float, realtime: bool) -> float:
    """ControlLoop's default spin_s [s] for a period [s]: the whole period at T <= SPIN_WHOLE_PERIOD_S
    (a sleep's wake-up and cold caches cost more than the work at such rates), but THROTTLED_SPIN_S
    (at most T / 2) there under SCHED_FIFO with RT throttling on (``rt_throttle``); min(200 us, T / 4)
    above."""
    if period_s > SPIN_WHOLE_PERIOD_S:
        return min(DEFAULT_SPIN_S, period_s / 4)
    if realtime and rt_throttle() is not None:
        return min(THROTTLED_SPIN_S, period_s / 2)
    return period_s
_PERIODS_AWARE = (FKDifferentiator, HighGainObserver, BackwardDifference)
"""Observers whose ``update(q, periods)`` differences over the periods a reading spans (another's
``update(q)`` is called on fresh readings only, and differences over one period)."""

SPIN_WHOLE_PERIOD_S = 250e-6
"""[s] a period this short or shorter is spun whole by default (no sleep): on the 2-core VM a
time.sleep of tens of us wakes up late and the next period's first socket calls run on cold caches
(a STATE's read took ~25 us after a sleep, ~5 us after a spin)."""
DEFAULT_STALE_PERIODS = 10
"""stale_timeout_s = None: the watchdog trips after this many periods without a fresh sample."""
DEFAULT_HOLD_S = 0.05
"""[s] after a stop, the loop goes on this long writing the stop law's torque."""
PROGRESS_EVERY_S = 0.5

RESULT_INTERRUPTED = "interrupted (KeyboardInterrupt)"


@dataclass
class LoopResult:
    """What ``ControlLoop.run`` returns.

    log: the run's closed_loop.Log (one row per period, the stop's hold included; the loop's own
    columns in log.internals, see ``RingLog.to_log``); timing: TimingStats; estop: None, or
    {"time_s", "cause", "code", "values"} (the supervisor's record; code None for an exception);
    result: "ok", or why the run stopped ("emergency stop: <cause>", as ``simulate`` says it);
    scheduling: what was requested and obtained ({"requested": {...}, "policy", "priority",
    "cpus", "notes": [...], ...}); interrupted: a KeyboardInterrupt ended the run (re-raised);
    hardware_error: what failed when the hardware failed mid-run (a read/write raised, or it left
    ACTIVE), else None; lifecycle: the hardware's transitions during the run, (transition, outcome,
    state after) as ``HardwareLifecycle.history``."""

    log: Log
    timing: TimingStats
    estop: dict | None
    result: str
    scheduling: dict
    interrupted: bool = False
    hardware_error: str | None = None
    lifecycle: list = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.result == RESULT_OK


@njit(cache=True)
def _all_finite(a) -> bool:
    """np.isfinite(a).all() for a 1-D array, without the temporary (a few µs less per call)."""
    for i in range(a.shape[0]):
        if not math.isfinite(a[i]):
            return False
    return True


_POLICY_NAMES = {getattr(os, p): p for p in ("SCHED_OTHER", "SCHED_FIFO", "SCHED_RR", "SCHED_BATCH", "SCHED_IDLE")
                 if hasattr(os, p)}


class _Scheduling:
    """SCHED_FIFO and CPU pinning for the calling thread where available and permitted, and the
    report of what was obtained; on exit it restores what it changed (policy, priority, affinity)."""

    def __init__(self, realtime: bool, cpu: int | None, priority: int):
        self.realtime, self.cpu, self.priority = realtime, cpu, priority
        self.notes: list[str] = []
        self.requested: dict = {}
        self._policy = self._affinity = None  # what to restore: (policy, param), the CPU set

    def __enter__(self):
        if not self.realtime:
            self.requested = {"policy": "SCHED_OTHER", "priority": 0, "cpus": None}
            self.notes.append("real-time scheduling not requested (realtime=False)")
            return self
        try:
            allowed = os.sched_getaffinity(0)
        except (AttributeError, OSError):
            allowed = None
        cpu = self.cpu if self.cpu is not None else (max(allowed) if allowed else None)  # CPU 0 takes more IRQs
        self.requested = {"policy": "SCHED_FIFO", "priority": self.priority, "cpus": None if cpu is None else [cpu]}
        if cpu is None:
            self.notes.append("CPU pinning not available here (os.sched_setaffinity)")
        else:
            try:
                os.sched_setaffinity(0, {cpu})
                self._affinity = allowed
            except (AttributeError, OSError) as e:
                self.notes.append(f"CPU pinning to CPU {cpu} failed: {e}")
        try:
            saved = (os.sched_getscheduler(0), os.sched_getparam(0))
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(self.priority))
            self._policy = saved
        except PermissionError as e:
            self.notes.append(f"SCHED_FIFO not permitted: {e} (needs CAP_SYS_NICE or an rtprio limit); the loop "
                              "runs under the time-sharing policy, and its jitter shows it")
        except (AttributeError, OSError) as e:
            self.notes.append(f"SCHED_FIFO not available: {e}")
        return self

    def report(self) -> dict:
        """What was requested and what the kernel says was obtained."""
        thr = rt_throttle()
        d = {"requested": self.requested, "policy": "unknown", "priority": None, "cpus": None, "notes": self.notes,
             "rt_throttle_us": None if thr is None else {"runtime": thr[0], "period": thr[1]}}
        try:
            p = os.sched_getscheduler(0)
            d["policy"] = _POLICY_NAMES.get(p, str(p))
            d["priority"] = int(os.sched_getparam(0).sched_priority)
        except (AttributeError, OSError):
            pass
        try:
            d["cpus"] = sorted(os.sched_getaffinity(0))
        except (AttributeError, OSError):
            pass
        return d

    def __exit__(self, *exc):
        if self._policy is not None:
            try:
                os.sched_setscheduler(0, *self._policy)
            except (AttributeError, OSError) as e:
                self.notes.append(f"restoring the scheduling policy failed: {e}")
        if self._affinity is not None:
            try:
                os.sched_setaffinity(0, self._affinity)
            except (AttributeError, OSError) as e:
                self.notes.append(f"restoring the CPU affinity failed: {e}")
        return False


class ControlLoop:
    """The observer, controller and supervisor of a simulation, run against ``hw`` at the fixed
    period ``period_s`` [s] along ``reference`` (a Reference on the supervisor's control grid
    Ts; see the module docstring for each period's order and the stops).

    overrun_policy: "stop" (default: after ``max_consecutive_overruns`` overruns in a row, a
    supervised stop) or "continue" (count them and go on).
    spin_s [s]: the last part of each period spent busy-spinning (default ``default_spin``: min(200 µs,
    T/4); the whole period when T <= 250 µs, a core is the loop's at such rates, but 40 µs there under
    SCHED_FIFO with the kernel's RT throttling on, which stops a thread that never sleeps).
    realtime: ask for SCHED_FIFO (priority ``priority``) and pin the thread to ``cpu`` (default:
    the highest-numbered CPU it may run on); what was obtained is in LoopResult.scheduling.
    stale_timeout_s [s]: the watchdog: no fresh sample for longer than this (wall-clock time
    since the last fresh one) e-stops (None: 10 periods; math.inf: off).
    hold_s [s]: after a stop, keep writing the stop law's torque for this long of the reference's
    time (ceil(hold_s / Ts) periods; the log shows the stop).
    log_capacity: rows of the ring log (default: every period of the run, the hold included, so
    nothing is dropped); on_full: "drop" (count newer rows) or "overwrite" (keep the newest).
    compiled: run steps 2-4 and the log row of pkmlab's own observer, controller and supervisor as
    one compiled call per period (``realtime.step.CompiledStep``: the same signals bit for bit, ~5x
    less time per period); a user's block always runs through the Python calls (False: always).

    hw: a ``HardwareLifecycle`` (configured and activated by ``run`` as needed, see the module
    docstring), or an object with read, write, estop and n_joints (run as it is, through
    ``LegacyHardware``; ``loop.hw`` is the object given either way).

    The loop resets the observer (at the first sample, with the reference velocity q'_d,0), the
    controller and the supervisor; it does not reset the hardware (a SimulatedHardware resets its
    plant when configured), whose robot must be at rest at the reference's first point. The
    period T is wall-clock time, the reference's grid Ts the model's: on real hardware they must
    be equal; a SimulatedHardware (logical time) may run at any T.
    """

    def __init__(self, hw: HardwareInterface, observer, controller, supervisor: Supervisor, reference, *,
                 period_s: float, overrun_policy: str = "stop", max_consecutive_overruns: int = 3,
                 spin_s: float | None = None, realtime: bool = True, cpu: int | None = None,
                 stale_timeout_s: float | None = None, hold_s: float = DEFAULT_HOLD_S,
                 log_capacity: int | None = None, on_full: str = "drop", priority: int = DEFAULT_PRIORITY,
                 compiled: bool = True):
        if isinstance(hw, HardwareLifecycle):
            managed = hw
        else:
            for name in ("read", "write", "estop", "n_joints"):
                if not hasattr(hw, name):
                    raise fail("ControlLoop", "hw", "a HardwareInterface: a pkmlab.realtime.lifecycle."
                               "HardwareLifecycle (the on_* hooks, read, write) or an object with read, write, "
                               f"estop and n_joints ({name!r} missing)", type(hw).__name__)
            managed = LegacyHardware(hw)
        if not isinstance(supervisor, Supervisor):
            raise fail("ControlLoop", "supervisor", "a pkmlab.control.supervisor.Supervisor", type(supervisor).__name__)
        n = int(hw.n_joints)
        if supervisor.n != n:
            raise fail("ControlLoop", "supervisor", f"a supervisor of the hardware's {n} joints",
                       f"one of {supervisor.n}")
        check_reference(reference, supervisor.Ts, n)
        self.period_s = float(check_period("ControlLoop", period_s, "period_s"))
        self.overrun_policy = check_choice("ControlLoop", "overrun_policy", overrun_policy, OVERRUN_POLICIES)
        self.max_consecutive_overruns = check_int("ControlLoop", "max_consecutive_overruns",
                                                  max_consecutive_overruns, 1)
        if spin_s is None:
            spin_s = default_spin(self.period_s, realtime)
        check_nonnegative("ControlLoop", "spin_s", spin_s, "s")
        if spin_s > self.period_s:
            raise fail("ControlLoop", "spin_s", f"at most the period ({fmt(self.period_s)} s)", spin_s)
        self.spin_s = float(spin_s)
        self.realtime = bool(realtime)
        if cpu is not None:
            check_int("ControlLoop", "cpu", cpu, 0)
            allowed = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else None
            if allowed is not None and cpu not in allowed:
                raise fail("ControlLoop", "cpu", f"one of the CPUs this process may run on {sorted(allowed)}", cpu)
        self.cpu = cpu
        if stale_timeout_s is None:
            stale_timeout_s = DEFAULT_STALE_PERIODS * self.period_s
        if not (isinstance(stale_timeout_s, (int, float)) and not isinstance(stale_timeout_s, bool)
                and stale_timeout_s > 0):
            raise fail("ControlLoop", "stale_timeout_s", "a value > 0 s (math.inf: no watchdog), or None",
                       stale_timeout_s)
        self.stale_timeout_s = float(stale_timeout_s)
        self.hold_s = float(check_nonnegative("ControlLoop", "hold_s", hold_s, "s"))
        if log_capacity is not None:
            check_int("ControlLoop", "log_capacity", log_capacity, 1)
        self.log_capacity = log_capacity
        self.on_full = check_choice("ControlLoop", "on_full", on_full, ON_FULL)
        check_int("ControlLoop", "priority", priority, 1)
        self.priority = int(priority)
        self.compiled = bool(compiled)
        self.hw, self.observer, self.controller, self.supervisor, self.reference = \
            hw, observer, controller, supervisor, reference
        self._hw = managed  # what the loop drives: hw itself, or its LegacyHardware
        self.last_result: LoopResult | None = None

    def _bring_up(self) -> bool:
        """configure (if UNCONFIGURED) and activate the hardware; returns whether the loop
        configured it. Raises HardwareError (the hook's cause) if either fails."""
        hw = self._hw
        if hw.state is FINALIZED:
            raise HardwareError(f"ControlLoop.run: {type(self.hw).__name__} is FINALIZED (closed): nothing to run; "
                                "no torque was written")
        configured = False
        if hw.state is UNCONFIGURED:
            if hw.configure() is not INACTIVE:
                self._start_failed("configure")
            configured = True
        if hw.state is INACTIVE and hw.activate() is not ACTIVE:
            cause = hw.last_error
            self._wind_down(configured)
            self._start_failed("activate", cause)
        return configured

    def _start_failed(self, step: str, cause: str | None = None):
        hw = self._hw
        self.last_result = None
        e = HardwareError(f"ControlLoop.run: {type(self.hw).__name__} did not {step} "
                          f"({cause or hw.last_error}); the loop did not start, no torque was written "
                          f"(the hardware is {hw.state.name})")
        raise e from hw.last_exception

    def _wind_down(self, configured: bool) -> None:
        """deactivate (e-stop if that fails: the run is over, the torque off either way) and cleanup
        if the loop configured the hardware. Idempotent."""
        hw = self._hw
        if hw.state is ACTIVE and hw.deactivate() is ACTIVE:
            try:
                hw.estop()
            except Exception:  # noqa: BLE001 - the deactivate's failure is in hw.last_error already
                pass
        if configured and hw.state is INACTIVE:
            hw.cleanup()

    def run(self, progress=None) -> LoopResult:
        """Run the reference once (see the class and module docstrings); returns a LoopResult.
        ``progress``: optional callable(k, N), called about every 0.5 s between periods (it must
        not block).

        The Python GC is disabled during the loop (gc.disable) and re-enabled after it (if it was
        enabled); with ``realtime`` the thread runs under SCHED_FIFO on one CPU where permitted.
        The hardware goes through its lifecycle (module docstring): HardwareError if it does not
        configure or activate."""
        mark = len(self._hw.history)
        configured = self._bring_up()
        try:
            return self._run_active(progress, lambda: self._wind_down(configured), mark)
        finally:
            self._wind_down(configured)  # (already done on the way out, unless the loop never started)

    def _run_active(self, progress, wind_down, mark: int) -> LoopResult:
        """``run`` on ACTIVE hardware; ``wind_down()`` once the loop has ended."""
        hw, obs, ctrl, sup, ref = self._hw, self.observer, self.controller, self.supervisor, self.reference
        N, n, m = len(ref), int(hw.n_joints), ref.x.shape[1]
        T, Ts, spin = self.period_s, sup.Ts, self.spin_s
        inv_Ts = 1.0 / Ts
        n_hold = int(math.ceil(self.hold_s / Ts - 1e-9))  # on the log's time axis (model time)
        brake_first = sup.limits.brake != "zero"  # a braking law is applied before the drives are switched off
        total = N + n_hold
        cartesian = bool(getattr(obs, "cartesian", False))
        x_for_sup = cartesian and m == 3  # the workspace check reads a Cartesian plate position

        # before the clock starts: first sample, warm-up, resets, every buffer allocated (and touched)
        s0 = hw.read()
        q_prev = np.array(s0.q, dtype=float)
        self._warm_up(q_prev, cartesian, x_for_sup)
        reset_blocks(obs, ctrl, sup, q_prev, ref.qd[0])
        sig_sizes = {name: int(np.size(v)) for name, v in ctrl.signals().items()}
        ring = RingLog.for_loop(n, self.log_capacity or total, cartesian=cartesian, m=m, internals=sig_sizes,
                                on_full=self.on_full)
        starts = np.full(total, np.nan)
        execs = np.full(total, np.nan)
        zeros = np.zeros(n)
        qd_diff = np.zeros(n)
        A = ring.arrays
        c_k, c_t, c_ts, c_seq, c_flags = A["k"], A["t"], A["t_sample"], A["seq"], A["flags"]
        c_start, c_exec, c_q, c_qdsup, c_cmd, c_out = (A["start"], A["exec"], A["q_meas"], A["qd_sup"],
                                                       A["tau_cmd"], A["tau_out"])
        c_x, c_xd = (A["x_est"], A["xd_est"]) if cartesian else (None, None)
        c_qd = None if cartesian else A["qd_est"]
        truth_cols = ((A["q_true"], "q"), (A["qd_true"], "qd"), (A["tau_applied"], "tau"), (A["x_true"], "x"),
                      (A["xdd_true"], "xdd"), (A["xd_true"], "xd"), (A["work"], "work"))
        c_sig = tuple((name, A[name]) for name in sig_sizes)
        cstep = CompiledStep.build(obs, ctrl, sup, ref, ring, q_prev, x_for_sup) if self.compiled else None
        t_ref, rq, rqd, rqdd, rx, rxd, rxdd = ref.t, ref.q, ref.qd, ref.qdd, ref.x, ref.xd, ref.xdd
        stale_timeout = self.stale_timeout_s
        policy_stop, max_consec = self.overrun_policy == "stop", self.max_consecutive_overruns
        progress_every = max(1, int(round(PROGRESS_EVERY_S / T)))
        user_hw = self.hw
        has_fault = hasattr(user_hw, "fault")  # asked only on stale periods: a lost link is why they are stale
        fault_seen = None
        clock, sleep, isfinite, nan = time.perf_counter, time.sleep, _all_finite, np.nan

        stop_k = -1  # the period of the stop (-1: running)
        consec = stale = 0  # overruns in a row, periods on a stale sample
        k_fresh = -1  # the period of the last fresh sample (the reset's reading counts as period -1)
        periods_aware = type(obs) in _PERIODS_AWARE
        est_held = None
        k = -1
        error = hw_failure = None
        gc_was_enabled = gc.isenabled()
        sched = _Scheduling(self.realtime, self.cpu, self.priority)
        with sched:
            gc.collect()
            gc.disable()
            try:
                t0 = clock() + T  # one period of lead: period 0 starts on the grid
                last_fresh = clock() if s0.fresh else t0
                for k in range(total):
                    target = t0 + k * T
                    now = clock()
                    if now < target:
                        w = target - spin - now
                        if w > 0:
                            sleep(w)
                        while clock() < target:
                            pass
                    start = clock()
                    j = k if k < N else N - 1  # the hold past the reference's end keeps its last row
                    t_k = t_ref[j] + (k - j) * Ts
                    s = hw.read()
                    q = s.q
                    flags = 0
                    if s.fresh:
                        last_fresh = start
                    else:
                        stale += 1
                        flags = FLAG_STALE
                        if has_fault and fault_seen is None:
                            fault_seen = user_hw.fault
                    if s.fresh or k == 0:  # the periods this reading spans (module docstring, step 1)
                        periods = k - k_fresh
                        k_fresh = k
                    else:
                        periods = 0
                    run = False  # the blocks run this period: not stopped, and no watchdog on a stale sample
                    if not sup.stopped:
                        if not s.fresh and (fault_seen is not None or start - last_fresh > stale_timeout):
                            sup.trigger(SUP_WATCHDOG, t_k, start - last_fresh)
                        else:
                            run = True
                    if cstep is not None:  # pkmlab's own blocks: one compiled call (realtime/step.py)
                        if type(q) is not np.ndarray or q.dtype != np.float64 or q.shape != (n,) \
                                or not q.flags.c_contiguous:
                            q = np.ascontiguousarray(q, dtype=np.float64).reshape(n)
                        cstep(run, t_k, j, q, ring.peek(), periods)  # the row is claimed after the write, as below
                        tau = cstep.tau
                    else:
                        if periods:  # (a stale reading: held)
                            np.subtract(q, q_prev, out=qd_diff)
                            qd_diff *= inv_Ts if periods == 1 else inv_Ts / periods
                        qd_sup = qd_diff
                        u = est = x_est = None
                        if run and isfinite(q):  # a non-finite reading is the supervisor's to catch
                            if periods == 1 or (periods and not periods_aware):
                                est = est_held = obs.update(q)
                            elif periods:
                                est = est_held = obs.update(q, periods)
                            else:
                                est = est_held if est_held is not None else obs.update(q)
                            ok = True
                            if cartesian:
                                ok = isfinite(est)
                                if x_for_sup:
                                    x_est = est[:m]
                            else:
                                qd_sup = est
                            if not ok:
                                sup.trigger(SUP_ESTIMATOR_FAILED, t_k)
                            else:
                                c = ctrl.step(q, est, RefSample(rx[j], rxd[j], rxdd[j], rq[j], rqd[j], rqdd[j]))
                                if getattr(ctrl, "status", 0) != 0:
                                    sup.trigger(SUP_CONTROLLER_FAILED, t_k)
                                else:
                                    u = c
                        if sup.stopped:
                            qd_sup = qd_diff  # the observer is not trusted (nor run) once stopped
                        est_b = supervised_estimates(ctrl)
                        theta, bounds = (None, None) if est_b is None else (est_b[0], est_b[1:])
                        if not periods:  # the link's repeat: the stale-encoder check holds its count
                            hold_stale_count(sup.state)
                        tau = sup.step(t_k, q, qd_sup, rq[j], zeros if u is None else u, theta, bounds, x_est)
                        q_prev[:] = q
                    if sup.stopped:
                        flags |= FLAG_STOP
                        if stop_k < 0:
                            stop_k = k
                            if not brake_first:
                                hw.estop()  # zero torque: the drives' own stop at once
                        else:
                            flags |= FLAG_HOLD
                    hw.write(tau)
                    i = ring.claim()  # (a write that raised logs no row)
                    if i >= 0:
                        c_k[i] = k
                        c_t[i] = t_k
                        c_ts[i] = s.t
                        c_seq[i] = s.seq
                        truth = s.truth
                        for col, key in truth_cols:
                            col[i] = nan if truth is None else truth.get(key, nan)
                        if cstep is None:  # (the compiled step wrote the rest of the row)
                            c_q[i] = q
                            if cartesian:
                                c_x[i] = nan if est is None else est[:m]
                                c_xd[i] = nan if est is None else est[m:]
                            else:
                                c_qd[i] = nan if est is None else est
                            c_qdsup[i] = qd_sup
                            c_cmd[i] = nan if u is None else u
                            c_out[i] = tau
                            if u is not None:
                                sig = ctrl.signals()
                                for name, col in c_sig:
                                    col[i] = sig[name]
                            else:
                                for name, col in c_sig:
                                    col[i] = nan
                    end = clock()
                    s_rel = start - t0
                    e = end - start
                    starts[k] = s_rel
                    execs[k] = e
                    if s_rel + e > (k + 1) * T:  # as timing.overrun_mask
                        consec += 1
                        flags |= FLAG_OVERRUN
                        if policy_stop and consec >= max_consec and stop_k < 0:
                            sup.trigger(SUP_OVERRUN, t_k, consec)  # the stop law from the next period on
                            stop_k = k
                            flags |= FLAG_STOP
                            if not brake_first:
                                hw.estop()
                    else:
                        consec = 0
                    if i >= 0:
                        c_start[i] = s_rel
                        c_exec[i] = e
                        c_flags[i] = flags
                    if stop_k >= 0:
                        if k - stop_k >= n_hold:
                            if brake_first:
                                hw.estop()  # braked for the hold: now the drives' own stop
                            break
                    elif k == N - 1:
                        break
                    if progress is not None and k % progress_every == 0:
                        progress(k, N)
            except BaseException as exc:  # KeyboardInterrupt included: the drives first, then the report
                if isinstance(exc, (HardwareError, NotActiveError)):  # the hardware's own failure: a stop
                    hw_failure = exc
                else:
                    error = exc
                try:
                    hw.estop()
                except Exception as e2:  # noqa: BLE001 - the original exception is the one to report
                    sched.notes.append(f"hw.estop() after {type(exc).__name__} failed: {e2!r}")
            finally:
                # the hardware's own fault as the loop ended: read now, not after the statistics (a link
                # watchdog would count their time as silence)
                fault = getattr(user_hw, "fault", None) or fault_seen
                if gc_was_enabled:
                    gc.enable()
            scheduling = sched.report()  # inside: what the loop ran with (restore notes join the same list)
        wind_down()  # the torque off (deactivate) before the statistics
        scheduling.update(period_s=T, reference_period_s=Ts, spin_s=spin, gc_disabled=True,
                          compiled_step=cstep is not None,
                          overrun_policy=self.overrun_policy, max_consecutive_overruns=max_consec,
                          stale_timeout_s=stale_timeout, hold_s=self.hold_s)
        out = self._finish(ring, starts, execs, k, stale, error, scheduling, fault, hw_failure, mark)
        if error is not None:
            try:
                error.loop_result = out
            except AttributeError:
                pass
            raise error
        return out

    def _warm_up(self, q0: np.ndarray, cartesian: bool, x_for_sup: bool) -> None:
        """One period's calls of the observer, the controller and a scratch supervisor (normal and
        stopped), so that the compiled (numba) functions are loaded before the clock starts: a first
        call costs tens of ms, an overrun of period 0 otherwise. ``run`` resets the objects after it."""
        obs, ctrl, sup, ref = self.observer, self.controller, self.supervisor, self.reference
        obs.reset(q0.copy(), ref.qd[0])
        ctrl.reset()
        est = obs.update(q0)
        _all_finite(q0)
        u = ctrl.step(q0, est, RefSample(ref.x[0], ref.xd[0], ref.xdd[0], ref.q[0], ref.qd[0], ref.qdd[0]))
        ctrl.signals()
        est_b = supervised_estimates(ctrl)
        theta, bounds = (None, None) if est_b is None else (est_b[0], est_b[1:])
        n = sup.n
        scratch = Supervisor(sup.limits, n, sup.Ts)
        qd = np.zeros(n) if cartesian else est
        x = est[:3] if x_for_sup else None
        tau = np.asarray(u, dtype=float)
        for _ in range(2):  # running, then latched (the stop law)
            scratch.step(0.0, q0, qd, ref.q[0], np.where(np.isfinite(tau), tau, 0.0), theta, bounds, x)
            scratch.trigger(SUP_WATCHDOG, 0.0, 0.0)

    def _finish(self, ring: RingLog, starts, execs, k: int, stale: int, error, scheduling: dict,
                fault: str | None = None, hw_failure=None, mark: int = 0) -> LoopResult:
        """The LoopResult of a run that ended in period k (or raised ``error``, or the hardware
        failed with ``hw_failure``, there)."""
        hw, sup, ref, T = self.hw, self.supervisor, self.reference, self.period_s
        K = max(k + 1, 0)
        if error is not None or hw_failure is not None:
            K = int(np.count_nonzero(np.isfinite(execs[:K])))  # the period that raised has no timing
        timing = TimingStats.from_arrays(starts[:K], execs[:K], T, samples_logged=min(len(ring), K),
                                         stale_samples=stale)
        sat = getattr(hw, "saturated", None)
        if sat is None:  # a command at the torque limit, as a simulated plant's drives record it
            cmd = ring["tau_cmd"]
            sat = bool(np.any(np.abs(cmd[np.isfinite(cmd)]) >= sup.limits.torque_limit))
        log = ring.to_log(ref, result=fault or RESULT_OK, saturated=bool(sat))
        finish_supervised(log, sup)
        interrupted = isinstance(error, KeyboardInterrupt)
        j = min(max(k, 0), len(ref) - 1)
        t_k = float(ref.t[j] + (max(k, 0) - j) * sup.Ts)
        hardware_error = None
        if hw_failure is not None:
            hardware_error = str(hw_failure)
            what = f"hardware failure: {hardware_error}"
            if log.estop is None:
                log.estop = {"time_s": t_k, "cause": f"{what} at t = {fmt(t_k)} s", "code": None, "values": None}
                log.result = f"{RESULT_ESTOP}: {log.estop['cause']}"
            else:
                log.result = f"{log.result}; then {what} at t = {fmt(t_k)} s"
        if error is not None:
            what = RESULT_INTERRUPTED if interrupted else f"error: {type(error).__name__}: {error}"
            if log.estop is None:
                log.estop = {"time_s": t_k, "cause": f"{what} at t = {fmt(t_k)} s", "code": None, "values": None}
                log.result = log.estop["cause"]
            else:
                log.result = f"{log.result}; then {what} at t = {fmt(t_k)} s"
        out = LoopResult(log, timing, log.estop, log.result, scheduling, interrupted, hardware_error,
                         list(self._hw.history[mark:]))
        self.last_result = out
        return out
