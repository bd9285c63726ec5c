"""The target's safety behaviour, on a TargetServer in a thread of this process (127.0.0.1, a free
port) serving a plant that does not move and records nothing but what it is given:

- an e-stop cuts the torque by itself, at once: not the last command held until the watchdog;
- only new datagrams feed the target's watchdog: replays and duplicates of a valid COMMAND do not.

What is checked is what the target says in its STATEs (flags, and the torque it gave the drives
in the truth block), against expectations written here."""

import contextlib
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest

from pkmlab.plant.base import PLANT_OK
from pkmlab.realtime import protocol as P
from pkmlab.realtime.target import TargetServer
from udp_client import RawClient

T = 2e-3
HOLD = np.array([3.0, -4.0])  # [N.m] the torque the controller commands


class StillPlant:
    """Two joints held at (0.1, 0.2) rad whatever the torque: the target's loop without physics."""

    n_joints = 2
    Ts = T
    torque_limit = 10.0

    def __init__(self):
        self.t = 0.0
        self.q = np.array([0.1, 0.2])
        self.u = np.zeros(2)

    def reset(self):
        self.t = 0.0

    def measure(self):
        return self.q.copy()

    def step(self, u):
        self.u = np.array(u, dtype=float)
        self.t += self.Ts
        return PLANT_OK

    def true_state(self):
        z = np.zeros(2)
        return SimpleNamespace(q=self.q, qd=z, tau=self.u, x=z, xdd=z, work=0.0, xd=None)


@contextlib.contextmanager
def served(watchdog_s):
    plant = StillPlant()
    srv = TargetServer(plant, port=0, period_s=T, watchdog_s=watchdog_s, reset=plant.reset, realtime=False,
                       coast_s=1.0)
    stop = threading.Event()
    th = threading.Thread(target=srv.serve, kwargs={"stop": stop.is_set}, daemon=True)
    th.start()
    try:
        yield srv
    finally:
        stop.set()
        th.join(5)
        srv.close()
    assert not th.is_alive()


class Client(RawClient):
    def command(self):
        return super().command(HOLD)


def _u(m):
    return m.truth()["u"]


def test_an_estop_cuts_the_torque_at_once_not_at_the_watchdog():
    with served(watchdog_s=1.0) as srv:  # a watchdog far beyond the test: only the e-stop can cut
        c = Client(srv.address[1])
        c.connect()
        c.for_s(0.1, c.command)
        before = [m for m in c.messages if m.flags & P.RUNNING]
        c.sock.send(P.encode_estop(c.next_seq(), c.messages[-1].seq, time.monotonic(), 2))
        t_estop = time.monotonic()
        n_sent = len(c.states)
        c.for_s(0.2, c.command)  # the controller goes on commanding: ignored from the e-stop on
        c.close()
        counters = srv.counters
    assert len(before) >= 10 and np.array_equal(_u(before[-1]), HOLD)  # the drives had the command
    after = c.messages[n_sent:]
    flagged = [m for m in after if m.flags & P.ESTOPPED]
    # every STATE that says e-stopped reports no torque given to the drives, and the target says so
    # from its first period after the e-stop (allow 20 ms of this machine's scheduling for that)
    assert len(flagged) >= 20, len(flagged)
    assert all(np.array_equal(_u(m), np.zeros(2)) for m in flagged)
    assert all(m.flags & P.ESTOPPED for m in after if m.timestamp > t_estop + 0.02)
    assert not any(m.flags & P.WATCHDOG for m in after)  # the 1 s watchdog never expired: the e-stop did it
    assert counters.estops == 1 and counters.ignored_commands >= 50


def test_replayed_and_duplicated_commands_do_not_feed_the_watchdog():
    watchdog = 0.05
    with served(watchdog_s=watchdog) as srv:
        c = Client(srv.address[1])
        c.connect()
        first = c.command()
        for _ in range(P.WINDOW + 16):  # so that the first is too old by the end
            c.command()
            time.sleep(0.0005)
            c.drain()
        last = c.command()
        t_last = time.monotonic()  # the last new datagram

        def replay():  # the newest COMMAND again (a duplicate) and the first one (a replay, too old)
            c.sock.send(last)
            c.sock.send(first)

        c.for_s(0.25, replay)
        c.close()
        link = srv.stats.to_dict()
    wd = [m for m in c.messages if m.flags & P.WATCHDOG]
    assert wd, "the target's watchdog never expired while only replays came"
    # the first STATE saying so was sent a watchdog period after the last new COMMAND (+ 30 ms of slack)
    assert watchdog - 1e-3 <= wd[0].timestamp - t_last <= watchdog + 0.03, wd[0].timestamp - t_last
    assert all(np.array_equal(_u(m), np.zeros(2)) for m in wd)
    assert link["duplicate"] >= 20 and link["too_old"] >= 20  # the replays were seen, and rejected


def test_a_timed_wait_for_a_datagram_has_sub_millisecond_resolution():
    """The target waits for COMMANDs with ``_readiness``'s ``waiting(timeout)``: epoll's timeout is in
    whole milliseconds, rounded up, so a 100 us wait slept 1 ms and a 2 kHz period started up to a period
    late (22 % of PAR2's periods lost their STATE). Nothing arrives here: the wait must end near its
    timeout (median of 9 well under 1 ms), and a datagram that waits is seen at once, timed or not."""
    import socket
    import statistics

    from pkmlab.realtime.target_server import _readiness

    rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    rx.bind(("127.0.0.1", 0))
    waiting, close = _readiness(rx)
    try:
        spent = []
        for _ in range(9):
            t0 = time.perf_counter()
            assert not waiting(100e-6)
            spent.append(time.perf_counter() - t0)
        assert 90e-6 <= statistics.median(spent) < 700e-6
        assert not waiting(0)
        tx.sendto(b"x", rx.getsockname())
        time.sleep(0.01)
        assert waiting(0) and waiting(100e-6)
    finally:
        close()
        rx.close()
        tx.close()


def test_the_compiled_phase_statistics_are_numpy_s():
    """``target_kernels.phase_stats`` (the phase tracking's circular mean and 99th-percentile spread of
    the COMMANDs' arrivals, compiled: in numpy it stalled the 10 kHz target three periods every 200
    COMMANDs) against numpy's, arrivals bunched mid-period and wrapping round the period's start."""
    import math

    from pkmlab.realtime.target_kernels import phase_stats

    T = 1e-4
    rng = np.random.default_rng(3)
    for centre in (0.3, 0.98):
        a = rng.normal(centre * T, 0.1 * T, 200) % T
        mean, spread = phase_stats(a, 200, T, np.zeros(200))
        ang = a * 2 * math.pi / T
        m = math.atan2(np.mean(np.sin(ang)), np.mean(np.cos(ang))) % (2 * math.pi)
        dev = ((ang - m + math.pi) % (2 * math.pi) - math.pi) * T / (2 * math.pi)
        assert mean == pytest.approx(m * T / (2 * math.pi), abs=1e-15)
        assert spread == pytest.approx(np.percentile(dev, 99), abs=1e-15)
        assert 0.0 < spread < 0.4 * T
