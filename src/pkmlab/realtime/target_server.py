"""The virtual target's server: a pkmlab plant stepped in real time behind UDP (``TargetServer``), and
``serve`` (``pkmlab target serve``), which serves a scenario's simulated robot with it.

Every control period [s], on ``time.monotonic``, the server steps the plant with the newest valid
COMMAND's torques [N.m] and sends the controller a STATE: encoder angles [rad], and the true state
for the log (messages: ``pkmlab.realtime.protocol``; the controller's side: ``udp_hardware``).

A session, on the target:

1. idle: no controller. The plant is held where it is (not stepped: a robot with its brakes on)
   and nothing is sent.
2. A HELLO from a controller starts a session (the plant is reset at the scenario's start point,
   the controller's address is remembered; datagrams from other addresses are counted as foreign
   and ignored). The plant is still held; the target answers each HELLO with a STATE, and sends
   one every ``HELD_STATE_EVERY_S`` besides.
3. The session's first COMMAND starts the plant: from then on every period is stepped with the
   newest COMMAND's torques (held if none came this period: a drive holds its last setpoint). The
   target's period grid is set then, ``phase`` of a period after that COMMAND's arrival, and then
   follows the COMMANDs' arrivals (``phase_tracking``): every ``PHASE_WINDOW`` COMMANDs the grid
   moves half-way towards putting each period's start ``guard_s`` after the latest usual arrival
   (their circular mean plus the 99th percentile of their spread), so that a COMMAND is applied
   in the period it was meant for and the STATE that answers it goes out as early as possible
   (the controller must have it before its next period starts), as distributed clocks do on a
   fieldbus. With ``start_on_command`` (default) a period also starts as soon as the COMMAND that
   answers the newest STATE has come, before its deadline (at most one early start per half
   period): the grid is then the latest start, and the round trip is the two ends' work, not their
   work plus the guard and the arrivals' spread (at 10 kHz those took half of the 100 us). The
   plant still advances Ts per period and the periods follow the controller's clock.
4. It ends on the controller's BYE (torque off, plant held again), or on its watchdog: no valid
   datagram from the controller for ``watchdog_s`` -> the target applies no torque from that period
   on, by itself (latched for the session; counted), keeps stepping the plant and sending STATEs
   with the WATCHDOG flag for ``coast_s``, then holds the plant and goes idle. An ESTOP (or a
   COMMAND with the e-stop flag) latches zero torque likewise until the session ends. A session
   whose plant never started ends after ``hello_timeout_s`` without a valid datagram.

If the plant's status is not OK (it left its workspace, met a singularity, became non-finite) the
target sends a last STATE (PLANT_FAULT) and a BYE naming it, and stops serving. Malformed and
old datagrams are counted and ignored; the socket is drained every period, at most ``max_drain``
datagrams at a time, so a flood of garbage costs time but does not stop valid ones from being
served. The server binds to 127.0.0.1 unless another address is given explicitly.

The period's work is compiled for pkmlab's own plants (``compiled``, realtime/target_period.py): a
datagram is parsed where ``recvfrom_into`` left it, and the plant's step, its encoders and the STATE are
one numba call writing into a preallocated buffer, sent as is; no bytes, array, Message or dict is made
per packet. A plant with injected faults (``FaultyPlant``) or a user's plant keeps the Python path
(``plant.step``, ``measure``, ``true_state``, ``protocol.encode_state``); the STATEs are the same bit for
bit but for their timestamps (tests/test_target_compiled.py).

Start-up: ``serve`` binds the port first and builds the plant after (seconds: imports, compiled
kernels); a controller's HELLOs sent meanwhile wait in the socket and are answered once it serves,
so a controller started at the same time waits (``UdpHardware.connect``, up to
``DEFAULT_CONNECT_TIMEOUT_S``) instead of failing. A target that dies mid-run is a lost link at
once (the kernel answers the next COMMAND port-unreachable); one that freezes, after the watchdog.
"""

from __future__ import annotations

import gc
import json
import math
import os
import select
import socket
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from ..errors import ConfigError
from .._process import Terminated
from ..plant.base import PLANT_OK, STATUS_NAMES
from . import protocol as P
from .address import bind_udp, resolve_address
from .link import DEFAULT_WATCHDOG_S, _is_loopback, _Ring
from .loop import DEFAULT_PRIORITY, SPIN_WHOLE_PERIOD_S, _Scheduling, rt_throttle
from .target_kernels import phase_stats
from .target_period import CompiledPeriod, Receiver, _seal

HELD_STATE_EVERY_S = 0.01
"""[s] while a session's plant is held (before its first COMMAND) a STATE goes out this often, and
in answer to each HELLO: the plant does not move, and a controller starting its loop has no
backlog of identical STATEs to read."""
IDLE_POLL_S = 0.02
"""[s] how often an idle target (no session) wakes up to check for --duration."""
PHASE_WINDOW = 200
"""COMMAND arrivals per adjustment of the target's period grid (``phase_tracking``)."""


_OK, _HELLO, _COMMAND, _ESTOP, _BYE, _F_ESTOP = P.OK, P.HELLO, P.COMMAND, P.ESTOP, P.BYE, P.F_ESTOP
_WATCHDOG, _ESTOPPED, _RUNNING, _FAULT_FLAGS = P.WATCHDOG, P.ESTOPPED, P.RUNNING, P.PLANT_FAULT | P.RUNNING
_monotonic = time.monotonic


# -- the target ------------------------------------------------------------------------------------

@dataclass
class TargetCounters:
    sessions: int = 0
    session_timeouts: int = 0
    """sessions ended before the plant started (no valid datagram for hello_timeout_s)"""
    periods: int = 0
    """periods the plant was stepped"""
    held_periods: int = 0
    """periods of a session with the plant held (before its first COMMAND)"""
    commands_applied: int = 0
    """periods stepped with a COMMAND received since the previous period"""
    commands_repeated: int = 0
    """periods stepped with an older COMMAND again (none came in time)"""
    commands_superseded: int = 0
    """COMMANDs replaced by a newer one before they were applied"""
    late_commands: int = 0
    """COMMANDs computed from an older STATE than the newest one sent"""
    ignored_commands: int = 0
    """COMMANDs received after the watchdog or an e-stop (no torque until the session ends)"""
    no_session: int = 0
    """valid datagrams other than a HELLO while idle"""
    wrong_joints: int = 0
    """COMMANDs for another number of joints"""
    zero_torque_periods: int = 0
    """periods stepped without torque (watchdog, e-stop)"""
    estops: int = 0
    overruns: int = 0
    """periods whose work ended after the next period's start"""
    skipped_periods: int = 0
    """periods not run because the target fell more than one period behind (the plant's time then
    lags the wall clock)"""
    phase_adjustments: int = 0
    """times the period grid was moved to follow the COMMANDs' arrivals (``phase_tracking``)"""
    early_starts: int = 0
    """periods started at their COMMAND's arrival, before the deadline (``start_on_command``)"""
    drain_limited: int = 0
    """times the socket still held datagrams when a drain stopped at its bound"""
    events: list = field(default_factory=list)


class TargetServer:
    """A plant served over UDP in real time (see the module docstring).

    plant: any pkmlab Plant (reset, measure, step, true_state, Ts, n_joints, torque_limit);
    host, port: where to listen (127.0.0.1 by default; port 0 picks a free one: see ``address``);
    sock: a UDP socket already bound (``address.bind_udp``) to serve on instead (host and port are
    then not used; the server closes it);
    period_s: the control period (default plant.Ts; the plant advances plant.Ts per period);
    watchdog_s: no valid datagram from the controller for this long -> no torque (see above);
    peer: (host, port) of the only controller accepted (default: whoever sends the first HELLO);
    reset: called at each session's start to put the plant at its start point (default: none);
    spin_s: the busy-wait before each period, polling the socket (default min(0.1 T, 50 us): the
    target's own jitter matters less than the controller's, its STATE only has to reach the
    controller before the controller's next period; the whole period at T <= 250 us, as ControlLoop
    does: at 10 kHz a wake-up from select takes tens of us of a 100 us round trip, and a COMMAND's
    arrival time, which the phase tracking follows, is then read to about a microsecond; but not
    under SCHED_FIFO with the kernel's RT throttling on: ``loop.rt_throttle``);
    coast_s, hello_timeout_s, phase, phase_tracking, guard_s, max_drain: see the module
    docstring (guard_s default max(20 us, T / 20));
    max_behind_s: a late period is caught up at once (the plant is stepped without waiting, as
    the real robot's time does not stop) unless the target is more than this behind: then the
    missed periods are skipped (counted; the plant's time then lags the wall clock);
    realtime, cpu: ask for SCHED_FIFO and pin the serving thread to ``cpu`` (default: the
    lowest-numbered CPU allowed; ControlLoop takes the highest); what was obtained is in
    ``report()["scheduling"]``;
    truth: send the true state in every STATE (for the controller side's log).
    start_on_command: start a period at the COMMAND that answers the newest STATE, if before the
    deadline (module docstring, step 3; counted as ``early_starts``).
    log: called with a line for each event (session, watchdog, e-stop, fault).
    compiled: parse the datagrams and run each period (the plant's step and its STATE) in numba calls
    on preallocated buffers (realtime/target_period.py), for pkmlab's own plants (any other, e.g. one
    with injected faults, keeps the Python path: ``compiled_period`` says which); False: the Python
    path throughout. The STATEs are the same bit for bit but for their timestamps.
    """

    def __init__(self, plant, *, host: str = "127.0.0.1", port: int = 0, period_s: float | None = None,
                 watchdog_s: float = DEFAULT_WATCHDOG_S, peer: tuple[str, int] | None = None,
                 reset: Callable[[], None] | None = None, spin_s: float | None = None, coast_s: float = 0.5,
                 hello_timeout_s: float = 5.0, phase: float = 0.5, max_drain: int = 256, truth: bool = True,
                 max_behind_s: float = 0.05, realtime: bool = True, cpu: int | None = None,
                 phase_tracking: bool = True, guard_s: float | None = None,
                 log: Callable[[str], None] | None = None, sock: socket.socket | None = None,
                 compiled: bool = True, start_on_command: bool = True):
        self.plant = plant
        self.n = int(plant.n_joints)
        self.period = float(plant.Ts if period_s is None else period_s)
        for name, v in (("period_s", self.period), ("watchdog_s", watchdog_s), ("coast_s", coast_s),
                        ("hello_timeout_s", hello_timeout_s)):
            ok = isinstance(v, (int, float)) and math.isfinite(v) and (v > 0 if name in ("period_s", "watchdog_s")
                                                                        else v >= 0)
            if not ok:
                raise ConfigError(f"TargetServer: {name} = {v!r}: expected a finite number of seconds "
                                  f"{'> 0' if name in ('period_s', 'watchdog_s') else '>= 0'}")
        if not 0.0 <= phase < 1.0:
            raise ConfigError(f"TargetServer: phase = {phase!r}: expected a fraction of a period in [0, 1)")
        self.watchdog_s = float(watchdog_s)
        self.coast_s = float(coast_s)
        self.hello_timeout_s = float(hello_timeout_s)
        self.phase = float(phase)
        self.phase_tracking = bool(phase_tracking)
        self.start_on_command = bool(start_on_command)
        self._cmd_current = False  # the newest COMMAND answers the newest STATE
        self._earliest = -math.inf  # an early start not before this (half a period after the last start)
        self.guard_s = max(20e-6, self.period / 20) if guard_s is None else float(guard_s)
        self._arrivals = np.zeros(PHASE_WINDOW)  # [s] after the period's start, the last PHASE_WINDOW COMMANDs
        self._n_arrivals = 0
        self._dev = np.zeros(PHASE_WINDOW)
        self.phase_log: list[dict] = []
        if spin_s is None:  # the whole period only where a thread that never sleeps is not throttled
            whole = self.period <= SPIN_WHOLE_PERIOD_S and not (realtime and rt_throttle() is not None)
            spin_s = self.period if whole else min(0.1 * self.period, 50e-6)
        self.spin_s = float(spin_s)
        self.max_behind_s = float(max_behind_s)
        self.realtime = bool(realtime)
        self.cpu = cpu
        self.scheduling: dict = {}
        self.max_drain = int(max_drain)
        self.truth = bool(truth)
        self.reset_plant = reset
        self._log = log or (lambda line: None)
        self.fixed_peer = resolve_address(*peer, what="peer") if peer is not None else None
        # a socket bound beforehand (`target serve` binds before it builds the plant): what came
        # meanwhile waits in it and is served like anything else
        self.sock = bind_udp(host, port) if sock is None else sock
        self.sock.setblocking(False)
        self._waiting, self._close_waiting = _readiness(self.sock)
        self.address = self.sock.getsockname()
        self.loopback = _is_loopback(self.address[0])
        self.stats = P.LinkStats()
        self.counters = TargetCounters()
        self.wake_late = _Ring()
        self.work = _Ring()
        self._rcv = Receiver() if compiled else None  # the compiled parse, on its preallocated buffer
        self._buf = self._rcv.rx if compiled else bytearray(P.MAX_SIZE + 1)
        self._view = memoryview(self._buf)
        self._rx_tau = self._rcv.values[:self.n] if compiled else None  # a COMMAND's torques, where they arrive
        self._cp = CompiledPeriod.build(plant, self.period, self.truth) if compiled else None
        self.compiled_period = self._cp is not None
        self._zero = np.zeros(self.n)
        self._tau = np.zeros(self.n)
        self._u = np.zeros(self.n)
        self.result: dict | None = None
        if reset is not None:  # one period's calls now: the plant's compiled kernels load (from numba's
            plant.measure()  # cache, tens of ms each) here, not in a session's first periods
            plant.step(np.array(plant.true_state().tau))
            plant.measure()
            plant.true_state()
            reset()
        if compiled:
            _warm_up(self._rcv, self._cp)
        # the phase tracking's statistics, loaded (or compiled) now: at the first retune of a cold run the
        # compile stalled the target 1-2 s, 200 COMMANDs into its first session
        phase_stats(np.zeros(2), 2, 1.0, np.zeros(2))
        self._end_session()
        self.seq = 0
        self._t0 = time.monotonic()

    # -- session state
    def _end_session(self) -> None:
        self.peer = None
        self.session = False
        self.running = False
        self.watchdog_at: float | None = None
        self.estopped = False
        self._new_cmd = False
        self._have_cmd = False
        self._cmd_current = False
        self.last_rx = 0.0
        self._rephase: float | None = None
        self._hello = False
        self._held_sent = -math.inf

    def _event(self, now: float, text: str) -> None:
        line = f"[{now - self._t0:9.3f} s] {text}"
        self.counters.events.append(line)
        if len(self.counters.events) > 1000:
            del self.counters.events[:500]
        self._log(line)

    def _start_session(self, addr, now: float) -> None:
        self.counters.sessions += 1
        if self.reset_plant is not None:
            self.reset_plant()
        self._end_session()
        self.session = True
        self.peer = addr
        self.last_rx = now
        self.seq = 0
        self.stats.reset_sequence()
        self._tau[:] = 0.0
        self._event(now, f"session {self.counters.sessions}: controller at {addr[0]}:{addr[1]}")

    def _send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.peer)
            self.stats.sent += 1
        except OSError:  # full buffer, unreachable: counted, never fatal
            self.stats.send_errors += 1

    # -- receiving
    def _handle(self, nbytes: int, addr, now: float) -> None:
        st = self.stats
        st.received += 1
        r = self._rcv
        if r is not None:  # parsed in place: no Message, no new array
            code = r.parse(nbytes)
            if code != _OK:
                st.count_malformed(code)
                return
            h = r.h
            t, seq, echo, flags, n = h[0], h[1], h[2], h[3], h[4]
        else:
            code, msg = P.decode(self._view[:nbytes])
            if code != _OK:
                st.count_malformed(code)
                return
            t, seq, echo, flags, n = msg.type, msg.seq, msg.echo, msg.flags, msg.n_joints
        st.valid += 1
        if not self.session:
            if self.fixed_peer is not None and addr != self.fixed_peer:
                st.foreign += 1
                return
            if t != _HELLO:
                self.counters.no_session += 1
                return
            self._start_session(addr, now)
        elif addr != self.peer:
            st.foreign += 1
            return
        if st.sequence(seq) != "new":
            return
        self.last_rx = now
        if t == _HELLO:
            self._hello = True
        elif t == _COMMAND:
            if n != self.n:
                self.counters.wrong_joints += 1
                return
            if flags & _F_ESTOP:
                self._estop(now)
            if self.watchdog_at is not None or self.estopped:
                self.counters.ignored_commands += 1
                return
            if r is not None:  # copied: the receive buffer is the next datagram's
                self._tau[:] = self._rx_tau
            else:
                self._tau[:] = msg.tau
            if self._new_cmd:
                self.counters.commands_superseded += 1
            self._new_cmd = True
            self._have_cmd = True
            self._cmd_current = echo == self.seq
            if not self._cmd_current:
                self.counters.late_commands += 1
            if not self.running:
                self.running = True
                self._rephase = now + self.phase * self.period
                self._n_arrivals = 0
                self._event(now, "first command: the plant runs")
            elif self.phase_tracking and self._rephase is None:
                if self._n_arrivals < PHASE_WINDOW:
                    self._arrivals[self._n_arrivals] = (now - self._next) % self.period
                    self._n_arrivals += 1
        elif t == _ESTOP:
            self._estop(now)
        elif t == _BYE:
            self._event(now, "controller said bye: torque off, plant held")
            self._end_session()

    def _estop(self, now: float) -> None:
        if not self.estopped:
            self.counters.estops += 1
            self.estopped = True
            self._event(now, "e-stop received: no torque until the session ends")

    def _drain(self, deadline: float) -> None:
        """Handle the datagrams waiting (at most max_drain, and not past ``deadline``)."""
        sock, view, waiting = self.sock, self._view, self._waiting
        for _ in range(self.max_drain):
            if not waiting(0):  # asked first: a recv that finds nothing raises, which costs twice as much
                return
            try:
                nbytes, addr = sock.recvfrom_into(view)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. ICMP port unreachable from an earlier send: nothing to read
                continue
            now = _monotonic()
            self._handle(nbytes, addr, now)
            if now > deadline:
                break
        if waiting(0):  # stopped with datagrams still waiting
            self.counters.drain_limited += 1

    def _wait(self, deadline: float) -> None:
        """Until ``deadline`` (which a first COMMAND may move: ``_rephase``): handle datagrams as
        they come, sleeping in select, then for the last spin_s (only while a session runs)
        polling the socket in a busy loop."""
        waiting = self._waiting
        early = self.start_on_command
        while True:
            if self._rephase is not None:
                deadline = self._next = self._rephase
                self._rephase = None
            now = time.monotonic()
            if now >= deadline:
                return
            if early and self._new_cmd and self._cmd_current and self.running and now >= self._earliest:
                self.counters.early_starts += 1
                return
            spin = self.spin_s if self.session else 0.0
            left = deadline - spin - now
            if left > 0:
                if waiting(left):
                    self._drain(deadline - spin)
            elif waiting(0):
                self._drain(deadline)

    # -- one period
    def _tick(self, now: float) -> bool:
        """One period of a session; False when serving must stop (plant fault)."""
        c = self.counters
        st = self.stats
        if not self.running or self._rephase is not None:  # held (a first COMMAND just came: from its grid on)
            c.held_periods += 1
            if not self.running and now - self.last_rx > self.hello_timeout_s:
                c.session_timeouts += 1
                self._event(now, f"no command for {self.hello_timeout_s:g} s: session ended")
                self._end_session()
                return True
            if self._hello or now - self._held_sent >= HELD_STATE_EVERY_S:
                self._hello = False
                self._held_sent = now
                self._send_state(self._zero, 0)
            return True
        if self.watchdog_at is None and now - self.last_rx > self.watchdog_s:
            self.watchdog_at = now
            st.watchdog_expiries += 1
            self._event(now, f"watchdog: no valid datagram for {1e3 * (now - self.last_rx):.1f} ms "
                        f"(limit {1e3 * self.watchdog_s:g} ms): torque off")
        off = self.watchdog_at is not None or self.estopped
        if off:
            u = self._zero
            c.zero_torque_periods += 1
        else:
            u = self._tau
            if self._new_cmd:
                c.commands_applied += 1
            elif self._have_cmd:
                c.commands_repeated += 1
        self._new_cmd = False
        flags = (_WATCHDOG if self.watchdog_at is not None else 0) | (_ESTOPPED if self.estopped else 0)
        cp = self._cp
        if cp is not None:  # the step and its STATE (flags as _send_state's) in one compiled call
            self.seq += 1
            status = cp.step(off, self._tau, self._u, self.seq, st.last_seq or 0, flags | _RUNNING, _FAULT_FLAGS)
            c.periods += 1
            _seal(cp.tx, cp.end, _monotonic(), cp.tsv)  # the timestamp and the CRC (cp.seal, without its call)
            self._send(cp.view)
        else:
            self._u[:] = u
            status = self.plant.step(u)
            c.periods += 1
            if status != PLANT_OK:
                self._send_state(self._u, P.PLANT_FAULT)
            else:
                self._send_state(self._u, flags)
        if status != PLANT_OK:
            why = STATUS_NAMES.get(status, f"plant status {status}")
            self.seq += 1
            self._send(P.encode_bye(self.seq, st.last_seq or 0, time.monotonic(), P.BYE_PLANT_FAULT, status))
            self._event(now, f"plant fault at t = {self.plant.t:.4f} s: {why}; serving stopped")
            self.result = {"result": "plant fault", "cause": why, "plant_status": int(status),
                           "plant_time_s": float(self.plant.t)}
            self._end_session()
            return False
        if self.watchdog_at is not None and now - self.watchdog_at >= self.coast_s:
            self._event(now, f"watchdog: {self.coast_s:g} s without torque, plant held, session ended")
            self._end_session()
        return True

    def _send_state(self, u, flags: int) -> None:
        plant = self.plant
        q = plant.measure()
        truth = None
        if self.truth:
            s = plant.true_state()
            truth = {"q": s.q, "qd": s.qd, "tau": s.tau, "u": u, "x": s.x, "xdd": s.xdd, "work": s.work, "xd": s.xd}
        if self.running:
            flags |= P.RUNNING
        self.seq += 1
        self._send(P.encode_state(self.seq, self.stats.last_seq or 0, time.monotonic(), float(plant.t),
                                  self.period, q, truth, flags))

    # -- serving
    def serve(self, duration_s: float | None = None, *, stop: Callable[[], bool] | None = None) -> dict:
        """Serve until ``duration_s`` [s] have passed (None: until stopped), ``stop()`` returns True,
        the plant fails, or Ctrl-C / SIGTERM (``pkmlab._process.terminate_on_sigterm``); returns the
        result (see ``report``). Sends a BYE to a connected controller when stopping."""
        T = self.period
        start = time.monotonic()
        self._t0 = start
        self._next = start + T
        self.result = None
        self._event(start, f"serving on udp://{self.address[0]}:{self.address[1]}, period {T * 1e3:g} ms, "
                    f"watchdog {self.watchdog_s * 1e3:g} ms")
        cpu = self.cpu
        if cpu is None and self.realtime and hasattr(os, "sched_getaffinity"):
            cpu = min(os.sched_getaffinity(0))
        sched = _Scheduling(self.realtime, cpu, DEFAULT_PRIORITY)
        gc_was_enabled = gc.isenabled()
        collected = False
        try:
            sched.__enter__()
            while True:
                if not self.session:  # idle: wait for a HELLO (at most IDLE_POLL_S), no period grid
                    if not collected:  # the GC runs while no session does (a collection pauses ms: ControlLoop)
                        gc.enable()
                        gc.collect()
                        gc.disable()
                        collected = True
                    now = time.monotonic()
                    r, _, _ = select.select([self.sock], [], [], IDLE_POLL_S)
                    if r:
                        self._drain(now + IDLE_POLL_S)
                    now = time.monotonic()
                    if self._finished(now, start, duration_s, stop):
                        break
                    if self.session:
                        self._next = now + T
                        collected = False
                    continue
                self._wait(self._next)
                now = time.monotonic()
                if now >= self._next:  # (an early start is counted, not timed)
                    self.wake_late.add(now - self._next)
                self._earliest = now + 0.5 * T
                self._drain(now + 0.25 * T)
                if self._finished(now, start, duration_s, stop):
                    break
                if self.session and not self._tick(now):
                    break
                done = time.monotonic()
                self.work.add(done - now)
                self._next += T
                if self._n_arrivals >= PHASE_WINDOW:
                    self._retune_phase()
                if done > self._next:  # late: the next period starts at once (caught up)
                    self.counters.overruns += 1
                    if done - self._next > self.max_behind_s:  # too far behind: skip to the grid
                        behind = int((done - self._next) // T) + 1
                        self.counters.skipped_periods += behind
                        self._next += behind * T
                        self._event(done, f"{1e3 * (done - self._next + behind * T):.1f} ms behind: {behind} periods "
                                    "skipped (the plant's time now lags the wall clock)")
        except (KeyboardInterrupt, Terminated) as e:
            name = "SIGINT (Ctrl-C)" if isinstance(e, KeyboardInterrupt) else str(e).replace("terminated by ", "")
            self.result = {"result": "stopped", "cause": f"stopped by {name}",
                           "exit_code": 130 if isinstance(e, KeyboardInterrupt) else int(e.code)}
        finally:
            if self.session and self.peer is not None:
                self.seq += 1
                self._send(P.encode_bye(self.seq, self.stats.last_seq or 0, time.monotonic(), P.BYE_SHUTDOWN))
                self._end_session()
            if self.result is None:
                self.result = {"result": "error", "cause": "stopped by an exception"}
            self.result["served_s"] = time.monotonic() - start
            self.scheduling = sched.report()
            sched.__exit__(None, None, None)
            if gc_was_enabled:
                gc.enable()
        return self.report()

    def _retune_phase(self) -> None:
        """Move the period grid half-way to ``guard_s`` after the COMMANDs' latest usual arrival (their
        circular mean plus the 99th percentile of their deviation: ``target_kernels.phase_stats``)."""
        T = self.period
        mean, spread = phase_stats(self._arrivals, self._n_arrivals, T, self._dev)
        self._n_arrivals = 0
        hi = mean + spread  # the latest usual arrival
        shift = (hi + self.guard_s - T + T / 2) % T - T / 2  # > 0: start the periods later
        step = max(-T / 4, min(T / 4, 0.5 * shift))
        self._next += step
        self.counters.phase_adjustments += 1
        self.phase_log.append({"lead_us": (T - mean) * 1e6, "spread_p99_us": spread * 1e6, "step_us": step * 1e6})
        if len(self.phase_log) > 200:
            del self.phase_log[:100]

    def _finished(self, now: float, start: float, duration_s, stop) -> bool:
        if duration_s is not None and now - start >= duration_s:
            self.result = {"result": "ok", "cause": f"served for {duration_s:g} s"}
            return True
        if stop is not None and stop():
            self.result = {"result": "ok", "cause": "stopped"}
            return True
        return False

    def report(self) -> dict:
        """The result and every counter (JSON-ready)."""
        c = self.counters
        out = dict(self.result or {"result": "not served"})
        out.update({
            "address": f"{self.address[0]}:{self.address[1]}",
            "scheduling": self.scheduling,
            "compiled_period": self.compiled_period,
            "period_s": self.period,
            "watchdog_s": self.watchdog_s,
            "link": self.stats.to_dict(),
            "counters": {k: v for k, v in vars(c).items() if k != "events"},
            "timing": {"wake_late_us": self.wake_late.stats_us(), "work_us": self.work.stats_us(),
                       "definition": "wake_late: the period's start minus its deadline; work: draining, "
                                     "stepping the plant and sending the STATE (the datagrams handled while "
                                     "waiting for the period's start are not in it)"},
            "phase": {"tracking": self.phase_tracking, "guard_us": self.guard_s * 1e6,
                      "last": self.phase_log[-1] if self.phase_log else None,
                      "definition": "lead: the mean time from a COMMAND's arrival to the start of the period "
                                    "that applies it; spread: the 99th percentile of the arrivals' deviation"},
            "events": list(c.events[-100:]),
        })
        return out

    def write_counters(self, path) -> None:
        Path(path).write_text(json.dumps(self.report(), indent=2, default=float) + "\n")

    def close(self) -> None:
        self._close_waiting()
        try:
            self.sock.close()
        except OSError:  # pragma: no cover
            pass

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _readiness(sock):
    """(waiting, close): ``waiting(timeout_s)`` is true if a datagram (or an error) waits in the socket
    within timeout_s [s] (0: now). The check now (timeout 0, every drained datagram) by epoll, registered
    once where there is one (Linux: it costs half a select's, and nothing is built per call); a timed
    wait by select, whose timeout is in microseconds: epoll's is in whole milliseconds, rounded up
    (CPython's epoll.poll), so a wait of 30 us slept 1 ms and the period started up to 1 ms late
    (measured: 22 % of PAR2's 2 kHz periods missed their STATE; tests/test_realtime_target.py)."""
    readable = [sock]
    if hasattr(select, "epoll"):
        ep = select.epoll()
        ep.register(sock.fileno(), select.EPOLLIN)

        def waiting(timeout_s, poll=ep.poll, sel=select.select):
            if timeout_s <= 0.0:
                return poll(0, 1)  # maxevents 1: else epoll makes room for 1023 events (12 kB) each call
            return sel(readable, (), (), timeout_s)[0]

        return waiting, ep.close
    return (lambda timeout_s: select.select(readable, [], [], timeout_s)[0]), (lambda: None)


def _warm_up(rcv: Receiver, cp: CompiledPeriod | None) -> None:
    """Call the compiled parse, period and seal once now (numba loads them from its cache, tens of ms
    each), not in a session's first periods: the period on a copy of the plant, which stays as it is."""
    rcv.parse(0)
    if cp is None:
        return
    import copy

    try:
        twin = CompiledPeriod(copy.deepcopy(cp.plant), 1.0, True)
    except Exception:  # noqa: BLE001 - a plant that cannot be copied: its kernels load in its first period instead
        return
    twin.step(True, np.zeros(twin.n), np.zeros(twin.n), 1, 0, 0, 0)
    twin.seal(0.0)


# -- serving a scenario ----------------------------------------------------------------------------

def load_scenario(source, sets=None):
    """A Scenario from a built-in name or a TOML file (or a Scenario), with --set assignments."""
    from ..scenarios import Scenario, load

    sc = source if isinstance(source, Scenario) else load(str(source))
    return sc.override(list(sets)) if sets else sc


def scenario_plant(source, sets=None):
    """(plant, reset function, Built) for a scenario: its simulated robot (actuators, encoders,
    payload and model errors as the scenario says) and the reset at its reference's first point
    (Delta family: reset_cartesian(x0, xd0); five-bar and others: reset(q0, qd0))."""
    from ..studies import pipeline as PL

    sc = load_scenario(source, sets)
    b = PL.build(sc)
    try:
        ref = b.reference()
    except (ValueError, ArithmeticError) as e:
        raise ConfigError(f"{sc.where}: {e}") from None
    plant = PL.make_plant(b)
    if b.family == "delta" and hasattr(plant, "reset_cartesian"):
        def reset():
            plant.reset_cartesian(ref.x[0], ref.xd[0])
    else:
        def reset():
            plant.reset(ref.q[0], ref.qd[0])
    reset()
    return plant, reset, b


def serve(source, port: int = 0, host: str = "127.0.0.1", *, sets=None, watchdog_s: float = DEFAULT_WATCHDOG_S,
          duration_s: float | None = None, counters_path=None, log: Callable[[str], None] | None = None,
          ready: Callable[[tuple], None] | None = None, listening: Callable[[tuple], None] | None = None,
          sock: socket.socket | None = None, **options) -> dict:
    """Serve the simulated robot of scenario ``source`` (a built-in name, a TOML file or a
    Scenario; ``sets``: --set assignments) on UDP ``host:port`` until ``duration_s``, Ctrl-C or
    SIGTERM, or a plant fault. The port is bound first (``listening(address)`` is called then),
    the plant built after (seconds the first time: imports, compiled kernels), and ``ready(address)``
    called once it is served; a controller's datagrams sent in between wait in the socket and are
    answered then. ``sock``: a socket already bound (``address.bind_udp``; host and port are then
    not used; it is closed at the end). Writes the counters as JSON to ``counters_path`` at exit
    if given. Returns ``TargetServer.report()``. ``options`` go to ``TargetServer`` (period_s,
    spin_s, coast_s, peer, phase, ...)."""
    from .._process import terminate_on_sigterm

    if duration_s is not None and not (math.isfinite(duration_s) and duration_s > 0):
        raise ConfigError(f"--duration {duration_s!r}: expected a number of seconds > 0")
    if sock is None:
        sock = bind_udp(host, port)  # a taken port: said before building
        if listening is not None:
            listening(sock.getsockname())
    try:
        with terminate_on_sigterm():  # a SIGTERM while building raises Terminated; while serving, a clean stop
            plant, reset, b = scenario_plant(source, sets)
            with TargetServer(plant, sock=sock, watchdog_s=watchdog_s, reset=reset, log=log, **options) as srv:
                if ready is not None:
                    ready(srv.address)
                rep = srv.serve(duration_s)
                rep["scenario"] = b.scenario.name
                if counters_path is not None:
                    Path(counters_path).write_text(json.dumps(rep, indent=2, default=float) + "\n")
    finally:
        sock.close()
    return rep
