"""The controller's side of the link (UdpHardware) against a stand-in target: a plain UDP socket of
this test on 127.0.0.1 that answers what the test says, when it says.

- a connect that is not answered at once says it waits, once, and is answered late;
- no target: the error says whether the port is closed or silent, and what to do;
- a target whose port closes mid-session is a lost link at once (port unreachable), not after the
  watchdog; refusals before the session (a target not yet bound) do not count;
- after a stop, the link's verdict waits out the watchdog for a silent target, and is "alive" at
  once for one that still sends.
"""

import socket
import threading
import time

import numpy as np
import pytest

from pkmlab.realtime import protocol as P
from pkmlab.realtime.target import TargetError, UdpHardware

HOST = "127.0.0.1"
T = 5e-4
WATCHDOG = 0.05


class StandIn:
    """A UDP socket that answers HELLOs with STATEs of a 2-joint robot (period T)."""

    def __init__(self, port=0):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind((HOST, port))
        self.sock.settimeout(2.0)
        self.port = self.sock.getsockname()[1]
        self.seq = 0
        self.peer = None

    def state(self):
        self.seq += 1
        self.sock.sendto(P.encode_state(self.seq, 0, time.monotonic(), 0.0, T, [0.1, 0.2]), self.peer)

    def answer_hello(self):
        _, self.peer = self.sock.recvfrom(4096)
        self.state()

    def close(self):
        self.sock.close()


def _hw(port, **kw):
    return UdpHardware(HOST, port, 2, 10.0, period_s=T, watchdog_s=WATCHDOG, scenario="par2-20g", **kw)


def _free_port():
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind((HOST, 0))
    port = s.getsockname()[1]
    s.close()
    return port


def test_a_late_answer_is_waited_for_and_said_once():
    t = StandIn()
    notes = []
    late = threading.Timer(0.6, t.answer_hello)  # like a target building its plant: HELLOs wait meanwhile
    late.start()
    hw = _hw(t.port)
    try:
        s0 = hw.connect(timeout_s=10.0, notice=notes.append)
    finally:
        late.join()
        hw.close()
        t.close()
    assert np.array_equal(s0.q, [0.1, 0.2])
    assert notes[0] == f"waiting for the target at {HOST}:{t.port} (up to 10 s)..."
    assert len(notes) == 2 and notes[1].startswith(f"the target at {HOST}:{t.port} answered after 0.")
    rep = hw.connect_report
    assert 0.55 <= rep["waited_s"] < 5.0 and rep["hellos"] >= 8 and rep["refused"] == 0


def test_no_target_is_said_with_what_to_do():
    free = _free_port()
    hw = _hw(free)
    notes = []
    t0 = time.monotonic()
    with pytest.raises(TargetError) as e:
        hw.connect(timeout_s=0.4, notice=notes.append)
    hw.close()
    assert 0.4 <= time.monotonic() - t0 < 3.0
    assert notes == [f"waiting for the target at {HOST}:{free} (up to 0.4 s)..."]
    msg = str(e.value)
    assert msg.startswith(f"no target at udp://{HOST}:{free} after waiting 0.4 s: nothing listens on that port; ")
    assert f"`pkmlab target serve par2-20g --port {free}`" in msg and "--connect-timeout" in msg
    silent = StandIn()  # bound, never answers
    hw = _hw(silent.port)
    with pytest.raises(TargetError) as e:
        hw.connect(timeout_s=0.3)
    hw.close()
    silent.close()
    assert "its port is open but nothing answered" in str(e.value) and "'serving' line" in str(e.value)


def test_a_closed_target_port_is_a_lost_link_at_once():
    port = _free_port()
    hw = _hw(port)
    stand_in = {}

    def start_late():  # a target bound 0.2 s after the controller's first HELLO: those were refused
        stand_in["t"] = StandIn(port)
        stand_in["t"].answer_hello()

    late = threading.Timer(0.2, start_late)
    late.start()
    try:
        hw.connect(timeout_s=5.0)
        late.join()
        assert hw.connect_report["refused"] >= 1  # the kernel refused the HELLOs sent before it was bound
        hw.write(np.zeros(2))
        assert hw.link_lost is None  # ...which are no lost link
        stand_in["t"].close()  # the target process ends
        t0 = time.monotonic()
        hw.write(np.zeros(2))  # answered port-unreachable by the kernel
        while hw.read().fresh is False and hw.link_lost is None and time.monotonic() - t0 < 1.0:
            time.sleep(T)
            hw.write(np.zeros(2))
        lost = hw.link_lost
        waited = time.monotonic() - t0
    finally:
        late.cancel()
        hw.close()
    assert lost == f"link lost: the target at udp://{HOST}:{port} is gone (its port is closed: the target " \
                   f"process ended)"
    assert waited < WATCHDOG / 2  # told by the kernel, long before the watchdog could
    assert hw.link_report()["port_unreachable"] >= 1


def test_the_link_verdict_waits_out_the_watchdog_for_a_silent_target():
    t = StandIn()
    hw = _hw(t.port)
    try:
        threading.Timer(0.05, t.answer_hello).start()
        hw.connect(timeout_s=5.0)
        assert hw.link_lost is None  # just answered
        t0 = time.monotonic()
        verdict = hw.link_verdict()
        waited = time.monotonic() - t0
    finally:
        hw.close()
        t.close()
    assert verdict.startswith(f"link lost: no valid packet from the target at udp://{HOST}:{t.port} for ")
    assert verdict.endswith(f"ms (watchdog {WATCHDOG * 1e3:g} ms)")
    assert WATCHDOG * 0.8 <= waited < WATCHDOG + 0.2, waited


def test_the_link_verdict_is_alive_at_once_for_a_target_that_still_sends():
    t = StandIn()
    hw = _hw(t.port)
    stop = threading.Event()

    def keep_sending():  # an e-stopped target still sends a STATE every period
        while not stop.is_set():
            t.state()
            time.sleep(0.002)

    try:
        threading.Timer(0.05, t.answer_hello).start()
        hw.connect(timeout_s=5.0)
        th = threading.Thread(target=keep_sending, daemon=True)
        th.start()
        t0 = time.monotonic()
        verdict = hw.link_verdict()
        waited = time.monotonic() - t0
    finally:
        stop.set()
        hw.close()
    th.join(2)
    t.close()
    assert verdict is None and waited < WATCHDOG * 0.8, waited
