"""The controller's side of the virtual target's link: ``UdpHardware``, the target (or any robot
speaking ``pkmlab.realtime.protocol``) as a ``HardwareInterface`` for ``ControlLoop``, and
``TargetError`` for a link the user has to fix.

The lifecycle (realtime/lifecycle.py): ``configure`` opens the socket and says HELLO until the
first STATE (a session; at most ``DEFAULT_CONNECT_TIMEOUT_S`` [s] by default, telling ``notice``
once after ``WAIT_NOTICE_S`` [s] that it waits), ``activate`` checks the session may drive (alive,
not e-stopped), ``deactivate`` sends zero torque, ``cleanup`` says BYE and closes the socket.
``start_session`` is configure raising TargetError, ``connect`` start_session and activate in one
call (the interface before the lifecycle). While ACTIVE, ``read`` returns the newest STATE's
encoder angles [rad], ``write`` sends a COMMAND's torques [N.m]; ``link_lost`` / ``link_verdict``
tell a target gone, silent or finished from a stale sample.
"""

from __future__ import annotations

import math
import select
import socket
import sys
import time
from typing import Callable

import numpy as np

from ..errors import PkmlabError
from ..plant.base import STATUS_NAMES
from . import protocol as P
from . import target_kernels as TK
from .address import RCVBUF, resolve_address
from .interface import Sample
from .lifecycle import ACTIVE, FAILURE, INACTIVE, SUCCESS, UNCONFIGURED, HardwareLifecycle
from .link import DEFAULT_WATCHDOG_S, _is_loopback, _Ring

DEFAULT_CONNECT_TIMEOUT_S = 30.0
"""[s] how long a controller waits for the target's first STATE: a target started at the same time
binds its port at once but answers only once its plant is built (4-9 s measured on a 2-core VM with
numba's cache warm, 28 s cold: after an edit of a kernel module everything is compiled again)."""
WAIT_NOTICE_S = 0.25
"""[s] a connect not answered within this long says it is waiting (once)."""


class TargetError(PkmlabError):
    """The link to the virtual target failed in a way the user has to fix (no target, a target
    serving another robot or period)."""


# -- the controller's side -------------------------------------------------------------------------

class UdpHardware(HardwareLifecycle):
    """The virtual target (or any robot speaking the protocol) as a ``HardwareInterface``, with the
    lifecycle (configure: a session; cleanup: its end).

    host, port: the target's address; n_joints, torque_limit: the robot's (checked against the
    first STATE: n_joints); period_s: the controller's period, checked against the target's;
    watchdog_s: no valid STATE for this long -> ``link_lost`` says why (the control loop stops on
    stale samples; see ``stale_timeout_s`` of ControlLoop); connect_timeout_s: how long ``connect``
    waits for the first STATE; estop_repeats: ESTOP datagrams sent by ``estop`` (UDP may lose one);
    scenario: the scenario's name, for the hint when no target answers; notice: told (one line)
    when a configure has to wait for the target, and when it is answered.

    ``read`` never blocks: it drains the socket and returns the newest valid STATE as a Sample
    (t: the target's send time on its monotonic clock; seq: the STATE's sequence number; truth:
    the true state the target sent, for the log only), ``fresh`` False when nothing new came.
    ``write`` sends a COMMAND with the next sequence number, ``estop`` ESTOPs (the target then
    applies no torque until the session ends), ``cleanup`` (and ``close``) a BYE.
    ``stats`` (a LinkStats) counts everything; late = a fresh STATE that does not answer the
    previous period's COMMAND yet (it is older than one period).
    """

    def __init__(self, host: str, port: int, n_joints: int, torque_limit: float, *, period_s: float | None = None,
                 watchdog_s: float = DEFAULT_WATCHDOG_S, connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
                 estop_repeats: int = 3, max_drain: int = 256, scenario: str | None = None,
                 notice: Callable[[str], None] | None = None):
        self.address = resolve_address(host, int(port), "--target")
        self.scenario = scenario
        self.n_joints = int(n_joints)
        self.torque_limit = float(torque_limit)
        self.period_s = period_s
        self.watchdog_s = float(watchdog_s)
        self.connect_timeout_s = float(connect_timeout_s)
        self.estop_repeats = int(estop_repeats)
        self.max_drain = int(max_drain)
        self.notice = notice
        self.sock: socket.socket | None = None
        self.stats = P.LinkStats()
        self.seq = 0
        self.connected = False
        self.session_estopped = False
        """an ESTOP was sent in this session: the target applies no torque until it ends"""
        self.first_sample: Sample | None = None
        """the session's first STATE (configure)"""
        self._connect_timeout: float | None = None
        self.refused = 0
        """reads and sends that found the target's port closed (ICMP port unreachable) since the session
        started: the target process is gone (counted from the first STATE on; before it, a target
        still starting)"""
        self._refused_at: float | None = None
        self.connect_report: dict | None = None
        """how the connect went: {"waited_s", "hellos" sent, "refused" (port-unreachable answers, e.g.
        while the target was not yet bound)}"""
        self.target_flags = 0
        """the flags of every STATE received, or-ed (protocol.WATCHDOG, ESTOPPED, PLANT_FAULT)"""
        self.bye: dict | None = None
        self.last_rx: float | None = None
        self._sample: Sample | None = None
        self._target_period = math.nan
        self._last_cmd = 0
        self._sent_at = np.zeros(1024)
        self._buf = bytearray(P.MAX_SIZE + 1)
        self._view = memoryview(self._buf)
        # the compiled path (little-endian machines: the protocol's byte order): a datagram is parsed in
        # place (target_kernels.parse into _hdr, the payload a float64 view), a COMMAND built in _tx
        self._fast = sys.byteorder == "little"
        self._rx = np.frombuffer(self._buf, np.uint8)
        self._rxv = np.frombuffer(self._buf, np.float64, count=P.MAX_VALUES, offset=P.HEADER_SIZE)
        self._rxts = np.frombuffer(self._buf, np.float64, count=1, offset=12)
        self._hdr = np.zeros(6, np.int64)
        self._vals = np.zeros(P.MAX_VALUES)  # the newest STATE's payload, kept past the next datagram
        self._txb = bytearray(P.MIN_SIZE + 8 * self.n_joints)
        self._tx = np.frombuffer(self._txb, np.uint8)
        self._txp = np.frombuffer(self._txb, np.float64, count=self.n_joints, offset=P.HEADER_SIZE)
        self._txts = np.frombuffer(self._txb, np.float64, count=1, offset=12)
        self._txview = memoryview(self._txb)
        self._ep = None
        self._same_clock = _is_loopback(self.address[0])  # the target's timestamps are on our clock
        self._age = _Ring(1 << 18)

    # -- the lifecycle
    def on_configure(self):
        self._open()
        self.first_sample = self._connect(self._connect_timeout, self.notice)
        return SUCCESS

    def on_activate(self):
        if self.session_estopped:
            self.last_error = "the target was e-stopped in this session: cleanup and configure again (a new session)"
            return FAILURE
        lost = self.link_lost
        if lost is not None:
            self.last_error = lost
            return FAILURE
        return SUCCESS

    def on_deactivate(self):
        if self._last_cmd and not self.session_estopped:
            # zero torque now, not the last command until the target's watchdog (and none sent in a
            # session that never commanded: the target's plant starts at its first COMMAND)
            self._send_command(np.zeros(self.n_joints))
        return SUCCESS

    def on_cleanup(self):
        self._release(bye=True)
        return SUCCESS

    def on_error(self, previous_state):
        self._release(bye=True)  # the target ends the session: torque off, plant held
        return SUCCESS

    def on_shutdown(self):
        self._release(bye=True)
        return SUCCESS

    def on_estop(self) -> None:
        if self.sock is None:  # no session: no torque
            return
        self.session_estopped = True
        for _ in range(max(1, self.estop_repeats)):
            self._send(P.encode_estop(self._next_seq(), self._sample.seq if self._sample is not None else 0,
                                      time.monotonic(), self.n_joints))

    def start_session(self, timeout_s: float | None = None, notice: Callable[[str], None] | None = None) -> Sample:
        """``configure`` (waiting at most ``timeout_s`` [s], default connect_timeout_s, for the
        first STATE; ``notice`` instead of the constructor's), raising what made it fail
        (TargetError: no target answers, it serves another robot or period); returns the first
        sample. The hardware is then INACTIVE."""
        self._connect_timeout, saved = timeout_s, self.notice
        self.notice = notice if notice is not None else saved
        try:
            self.configure()
        finally:
            self._connect_timeout, self.notice = None, saved
        if self.state is not INACTIVE:
            e = self.last_exception
            raise e if isinstance(e, TargetError) else TargetError(f"udp://{self.address[0]}:{self.address[1]}: "
                                                                   f"{self.last_error}")
        return self.first_sample

    def connect(self, timeout_s: float | None = None, notice: Callable[[str], None] | None = None) -> Sample:
        """``start_session`` (if UNCONFIGURED) and ``activate``, in one call; returns the first sample.
        Raises TargetError as start_session does, or when the session may not drive."""
        if self.state is UNCONFIGURED:
            self.start_session(timeout_s, notice)
        if self.state is INACTIVE:
            self.activate()
        if self.state is not ACTIVE:
            raise TargetError(f"udp://{self.address[0]}:{self.address[1]}: cannot connect: the hardware is "
                              f"{self.state.name}" + (f" ({self.last_error})" if self.last_error else ""))
        return self.first_sample

    def _open(self) -> None:
        """A fresh socket and session counters."""
        self._release(bye=False)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF)
        sock.connect(self.address)  # the kernel drops datagrams from any other address
        sock.setblocking(False)
        self.sock = sock
        if hasattr(select, "epoll"):  # a poll that says "nothing waiting" costs less than a recv that raises
            self._ep = select.epoll(1)
            self._ep.register(sock.fileno(), select.EPOLLIN)
        if self._fast:  # the compiled functions loaded now, not in the loop's first period (milliseconds)
            TK.seal(self._tx, TK.command(self._tx, self._txp, 0, 0, False, np.zeros(self.n_joints)), 0.0, self._txts)
            TK.parse(self._rx, 0, self._hdr, self._rxv)
        self.stats = P.LinkStats()
        self.connected = self.session_estopped = False
        self.refused, self._refused_at, self.target_flags = 0, None, 0
        self.bye = self.last_rx = self._sample = self.first_sample = None
        self._last_cmd = 0
        self._sent_at[:] = 0.0

    def _release(self, bye: bool) -> None:
        """BYE (if a session is up and ``bye``) and close the socket."""
        if self.sock is None:
            return
        if bye and self.connected:
            for _ in range(2):
                self._send(P.encode_bye(self._next_seq(), self._sample.seq if self._sample else 0, time.monotonic()))
        self.connected = False
        if self._ep is not None:
            self._ep.close()
            self._ep = None
        try:
            self.sock.close()
        except OSError:  # pragma: no cover
            pass
        self.sock = None

    # -- link
    def _send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
            self.stats.sent += 1
        except ConnectionRefusedError:  # the port-unreachable of an earlier datagram, reported here
            self._refusal()
            self.stats.send_errors += 1
        except OSError:
            self.stats.send_errors += 1

    def _refusal(self) -> None:
        self.refused += 1
        self._refused_at = time.monotonic()

    def _next_seq(self) -> int:
        self.seq += 1
        return self.seq

    def _connect(self, timeout_s: float | None = None, notice: Callable[[str], None] | None = None) -> Sample:
        """Start a session: HELLO (repeated every 50 ms) until the first STATE, for at most
        ``timeout_s`` [s] (default connect_timeout_s); check it. ``notice(line)`` is told once when
        no answer came within WAIT_NOTICE_S (the target may still be building its plant: its port
        is bound first, and the HELLOs wait there), and once more when it answers after that.
        Raises TargetError when no target answers (saying whether its port is closed or silent),
        or it serves another robot or period."""
        timeout = self.connect_timeout_s if timeout_s is None else float(timeout_s)
        t_start = time.monotonic()
        seq0 = self.seq
        t_end = t_start + timeout
        host, port = self.address
        waited = False
        while True:
            self._send(P.encode_hello(self._next_seq(), 0, time.monotonic(), self.n_joints))
            t_next = time.monotonic() + 0.05
            while time.monotonic() < t_next:
                r, _, _ = select.select([self.sock], [], [], max(0.0, t_next - time.monotonic()))
                if r:
                    self._drain()
                if self._sample is not None:
                    break
            if self._sample is not None:
                break
            now = time.monotonic()
            if now > t_end:
                raise TargetError(self._no_answer(timeout))
            if not waited and notice is not None and now - t_start >= WAIT_NOTICE_S:
                waited = True
                notice(f"waiting for the target at {host}:{port} (up to {timeout:g} s)...")
        self.connect_report = {"waited_s": time.monotonic() - t_start, "hellos": self.seq - seq0,
                               "refused": self.refused}
        if waited:
            notice(f"the target at {host}:{port} answered after {self.connect_report['waited_s']:.1f} s")
        self.refused = 0  # refusals before the first STATE were a target still starting, not one gone
        self._refused_at = None
        s = self._sample
        if s.q.shape[0] != self.n_joints:
            raise TargetError(f"the target at udp://{host}:{port} serves a robot with {s.q.shape[0]} joints, this "
                              f"controller drives {self.n_joints}: serve the same scenario")
        if self.period_s is not None and not math.isclose(self._target_period, self.period_s, rel_tol=1e-6):
            raise TargetError(f"the target at udp://{host}:{port} runs a period of {self._target_period * 1e3:g} ms, "
                              f"this controller {self.period_s * 1e3:g} ms: serve the same scenario (plant.Ts)")
        self.connected = True
        self._sample = Sample(s.t, s.q, s.seq, True, s.truth)
        return self._sample

    def _no_answer(self, timeout: float) -> str:
        """Why ``connect`` gave up, and what to do."""
        host, port = self.address
        serve = f"`pkmlab target serve {self.scenario or 'SCENARIO'} --port {port}`"
        if self._refused_at is not None and time.monotonic() - self._refused_at < 0.5:
            # ICMP port unreachable for the last HELLOs: no socket on that port
            return (f"no target at udp://{host}:{port} after waiting {timeout:g} s: nothing listens on that port; "
                    f"start one with {serve} and run this again (or give --connect-timeout more seconds)")
        where = ("its port is open but nothing answered (a target still building its plant, or not a pkmlab "
                 "target)" if _is_loopback(host) else
                 "nothing answered (no target there, a firewall, or a target still building its plant)")
        return (f"no answer from a target at udp://{host}:{port} within {timeout:g} s: {where}; start one with "
                f"{serve} and wait for its 'serving' line, or give --connect-timeout more seconds")

    def _recv(self, sock, view) -> int | None:
        """One datagram into ``view``: its size; None when nothing waits (the drain ends); -1 when the
        read failed (the port-unreachable of an earlier datagram counted; the drain goes on)."""
        try:
            return sock.recv_into(view)
        except (BlockingIOError, InterruptedError):
            return None
        except ConnectionRefusedError:
            self._refusal()
            return -1
        except OSError:
            return -1

    def _drain(self) -> bool:
        """Handle the waiting datagrams; True if a new STATE came."""
        if self._fast:
            return self._drain_fast()
        got = None
        view = self._view
        for _ in range(self.max_drain):
            nbytes = self._recv(self.sock, view)
            if nbytes is None:
                break
            if nbytes < 0:
                continue
            msg = self.stats.receive(view[:nbytes])
            if msg is None:
                continue
            now = time.monotonic()
            self.last_rx = now
            if msg.type == P.STATE:
                if msg.n_joints != self.n_joints and self.connected:
                    self.stats.count_malformed(P.BAD_PAYLOAD)
                    continue
                got = msg
                self.target_flags |= msg.flags
                e = msg.echo % 1024
                if msg.echo and self._sent_at[e] > 0:  # the first STATE that answers a COMMAND
                    self.stats.add_latency(now - self._sent_at[e])
                    self._sent_at[e] = 0.0
            elif msg.type == P.BYE:
                self.bye = {"reason": P.BYE_REASONS.get(msg.reason, f"reason {msg.reason}"),
                            "plant_status": msg.plant_status,
                            "plant_status_name": STATUS_NAMES.get(msg.plant_status) if msg.reason == P.BYE_PLANT_FAULT
                            else None}
        if got is None:
            return False
        if self._last_cmd:
            behind = (self._last_cmd - got.echo) % P.SEQ_MOD
            if 0 < behind < P.SEQ_MOD // 2:  # it does not answer the newest COMMAND yet
                self.stats.late += 1
        self._target_period = got.period
        self._sample = Sample(got.timestamp, got.q, got.seq, True, got.truth())  # only the newest is built
        if self._same_clock:
            self._age.add(time.monotonic() - got.timestamp)
        return True

    def _drain_fast(self) -> bool:
        """``_drain`` without a Message or a bytes object per datagram: each is parsed in place
        (``target_kernels.parse``: ``protocol.decode``'s checks, in its order) and counted as
        ``LinkStats.receive`` counts it; only the newest STATE becomes a Sample."""
        ep, view, rx, hdr, vals, st = self._ep, self._view, self._rx, self._hdr, self._rxv, self.stats
        sock, parse = self.sock, TK.parse
        got = False
        echo = 0
        for _ in range(self.max_drain):
            if ep is not None and not ep.poll(0):
                break
            nbytes = self._recv(sock, view)
            if nbytes is None:
                break
            if nbytes < 0:
                continue
            st.received += 1
            code = parse(rx, nbytes, hdr, vals)
            if code != P.OK:
                st.count_malformed(code)
                continue
            st.valid += 1
            if st.sequence(int(hdr[1])) != P._SEQ_NEW:
                continue
            now = time.monotonic()
            self.last_rx = now
            typ = hdr[0]
            if typ == P.STATE:
                if hdr[4] != self.n_joints and self.connected:
                    st.count_malformed(P.BAD_PAYLOAD)
                    continue
                flags, echo = int(hdr[3]), int(hdr[2])
                self.target_flags |= flags
                e = echo % 1024
                if echo and self._sent_at[e] > 0:  # the first STATE that answers a COMMAND
                    st.add_latency(now - self._sent_at[e])
                    self._sent_at[e] = 0.0
                nv = int(hdr[5])
                self._vals[:nv] = vals[:nv]  # the next datagram overwrites the buffer
                got = (float(self._rxts[0]), int(hdr[1]), flags, int(hdr[4]), nv)
            elif typ == P.BYE:
                flags = int(hdr[3])
                reason, status = flags & 0xFF, flags >> 8
                self.bye = {"reason": P.BYE_REASONS.get(reason, f"reason {reason}"), "plant_status": status,
                            "plant_status_name": STATUS_NAMES.get(status) if reason == P.BYE_PLANT_FAULT else None}
        if not got:
            return False
        ts, seq, flags, n, nv = got
        if self._last_cmd:
            behind = (self._last_cmd - echo) % P.SEQ_MOD
            if 0 < behind < P.SEQ_MOD // 2:  # it does not answer the newest COMMAND yet
                st.late += 1
        v = self._vals
        self._target_period = float(v[1])
        truth = None
        if flags & P.TRUTH:  # as Message.truth: one new array, the dict's arrays views of it
            d = P._state_dim(n, nv, flags)
            o = 2 + n
            arr = v[o:nv].copy()
            truth = {"t": float(v[0]), "q": arr[0:n], "qd": arr[n:2 * n], "tau": arr[2 * n:3 * n],
                     "u": arr[3 * n:4 * n], "x": arr[4 * n:4 * n + d], "xdd": arr[4 * n + d:4 * n + 2 * d],
                     "work": float(v[o + 4 * n + 2 * d])}
            if flags & P.TRUTH_XD:
                truth["xd"] = arr[4 * n + 2 * d + 1:4 * n + 3 * d + 1]
        self._sample = Sample(ts, v[2:2 + n].copy(), seq, True, truth)
        if self._same_clock:
            self._age.add(time.monotonic() - ts)
        return True

    # -- HardwareInterface (while ACTIVE)
    def read(self) -> Sample:
        if self._drain():
            return self._sample
        self.stats.stale_reads += 1
        s = self._sample
        return Sample(s.t, s.q, s.seq, False, s.truth)

    def write(self, tau) -> None:
        if self.session_estopped:  # the target ignores COMMANDs after an ESTOP: none sent
            return
        self._send_command(tau)

    def _send_command(self, tau) -> None:
        seq = self._next_seq()
        now = time.monotonic()
        self._sent_at[seq % 1024] = now
        self._last_cmd = seq
        echo = self._sample.seq if self._sample is not None else 0
        if self._fast and type(tau) is np.ndarray and tau.dtype == np.float64 and tau.shape == (self.n_joints,):
            end = TK.command(self._tx, self._txp, seq, echo, False, tau)  # encode_command's bytes, in place
            self._send(self._txview[:TK.seal(self._tx, end, now, self._txts)])
        else:
            self._send(P.encode_command(seq, echo, now, tau))

    # -- diagnosis
    @property
    def link_lost(self) -> str | None:
        """"link lost: " and why (the target said bye, its port is closed since the session started:
        the process is gone, or no valid STATE for watchdog_s), or None."""
        host, port = self.address
        if self.bye is not None:
            why = self.bye["reason"]
            if self.bye.get("plant_status_name"):
                why += f" ({self.bye['plant_status_name']})"
            return f"link lost: the target at udp://{host}:{port} ended the session: {why}"
        if self.connected and self.refused:  # ICMP port unreachable: known at once, not after the watchdog
            return (f"link lost: the target at udp://{host}:{port} is gone (its port is closed: the target "
                    f"process ended)")
        if self.last_rx is not None and time.monotonic() - self.last_rx > self.watchdog_s:
            return (f"link lost: no valid packet from the target at udp://{host}:{port} for "
                    f"{1e3 * (time.monotonic() - self.last_rx):.0f} ms (watchdog {1e3 * self.watchdog_s:g} ms)")
        return None

    def link_verdict(self, wait_s: float | None = None) -> str | None:
        """``link_lost`` after a stop, waiting (at most ``wait_s`` [s], default watchdog_s, past the last
        valid packet) for a packet that shows the target alive: a live target sends a STATE every
        period, stopped or not, so a stop soon after the target died (e.g. on a stale encoder) is
        still told as the lost link it is."""
        wait = self.watchdog_s if wait_s is None else float(wait_s)
        t_end = (self.last_rx if self.last_rx is not None else time.monotonic()) + wait + 1e-3
        accepted = self.stats.accepted
        while self.link_lost is None and self.sock is not None:
            left = t_end - time.monotonic()
            if left <= 0:
                break
            r, _, _ = select.select([self.sock], [], [], left)
            if r:
                self._drain()
                if self.stats.accepted > accepted and self.link_lost is None:
                    return None
        return self.link_lost

    @property
    def fault(self) -> str | None:
        """ControlLoop adds this to the cause of a stop: ``link_lost``."""
        return self.link_lost

    def link_report(self) -> dict:
        d = self.stats.to_dict()
        d.update({
            "target": f"{self.address[0]}:{self.address[1]}",
            "port_unreachable": self.refused,
            "connect": self.connect_report,
            "target_watchdog_seen": bool(self.target_flags & P.WATCHDOG),
            "target_estop_seen": bool(self.target_flags & P.ESTOPPED),
            "target_plant_fault": bool(self.target_flags & P.PLANT_FAULT),
            "bye": self.bye,
            "late_definition": "a STATE that does not answer the previous period's COMMAND yet (older than one period)",
        })
        if self._same_clock and self._age.n:
            d["state_age_us"] = dict(self._age.stats_us(), definition="a fresh STATE's age when read: the read's "
                                     "time minus the target's send time (same machine, same monotonic clock)")
        return d
