"""The virtual target's compiled period (realtime/target_kernels.py, target_period.py) against its
Python path, on TargetServers of this process driven period by period (127.0.0.1, no real time):

- a datagram parsed on the receive buffer is ``protocol.decode``'s: the same code for garbage of every
  kind, the same fields and payload for valid messages of every type; the CRC is zlib's;
- a session's STATEs are the Python path's bit for bit (but their timestamps and so CRCs) on PAR2 and
  R4, rigid and elastic (the scenarios' default plants, a plate mount, noisy encoders), through
  saturated commands, an e-stop and the end of the session; the plants end in the same state;
- a plant's fault ends the session as on the Python path (its last STATE, non-finite values included,
  and the BYE), and so do two sessions in a row (the plant reset between them) without the truth block;
- a plant with injected faults, or a user's plant, keeps the Python path;
- the compiled period allocates nothing per packet that lives on, and no datagram-sized object.
"""

import gc
import select
import socket
import struct
import time
import tracemalloc
import zlib

import numpy as np
import pytest

from pkmlab.plant.delta_plant import DeltaFamilyPlant
from pkmlab.plant.faults import FaultyPlant
from pkmlab.plant.hardware import EncoderParams
from pkmlab.plant.par2_plant import Par2Plant
from pkmlab.plant.structure import StructureParams
from pkmlab.realtime import protocol as P
from pkmlab.realtime import target_kernels as TK
from pkmlab.realtime.target_period import CompiledPeriod, Receiver
from pkmlab.realtime.target_server import TargetServer, scenario_plant


# -- parsing -------------------------------------------------------------------------------------

def _valid_messages(rng):
    yield P.encode_hello(1, 0, 1.5, 2)
    yield P.encode_estop(7, 3, 2.0, 4)
    for reason in (P.BYE_DONE, P.BYE_SHUTDOWN, P.BYE_PLANT_FAULT):
        yield P.encode_bye(9, 2, 3.0, reason, 2)
    for n in (2, 4):
        yield P.encode_command(int(rng.integers(1, 2**32)), 5, 4.0, rng.normal(size=n), estop=bool(n == 4))
        truth = {"q": rng.normal(size=n), "qd": rng.normal(size=n), "tau": rng.normal(size=n), "u": rng.normal(size=n),
                 "x": rng.normal(size=3), "xdd": np.array([np.nan, 1.0, 2.0]), "work": 1.0, "xd": rng.normal(size=3)}
        yield P.encode_state(2**32 - 1, 0, 5.0, 0.25, 1e-4, rng.normal(size=n), truth, P.RUNNING | P.WATCHDOG)
        yield P.encode_state(3, 0, 5.0, 0.25, 1e-4, rng.normal(size=n), None, 0)
        del truth["xd"]
        yield P.encode_state(4, 1, 5.0, 0.25, 5e-4, rng.normal(size=n), truth, P.PLANT_FAULT)


def _mutations(rng, good):
    b = bytearray(good)
    yield bytes(b[:int(rng.integers(0, len(b)))])  # truncated
    yield good + b"\0"  # too long
    yield rng.bytes(int(rng.integers(0, 120)))  # random
    for at, value in ((0, 0x51), (2, 2), (3, 9), (20, 0xFF), (21, 0x80), (22, 0), (22, 7), (23, b[23] + 1)):
        m = bytearray(good)
        m[at] = value
        yield bytes(m)  # a bad CRC
        m[-4:] = struct.pack("<I", zlib.crc32(bytes(m[:-4])))
        yield bytes(m)  # the field's own check
    if len(b) > 28:  # a non-finite or non-positive value in the payload (its CRC right)
        for v in (np.nan, np.inf, -np.inf, 0.0, -1.0):
            for at in (12, 24, 32):
                m = bytearray(good)
                m[at:at + 8] = struct.pack("<d", v)
                m[-4:] = struct.pack("<I", zlib.crc32(bytes(m[:-4])))
                yield bytes(m)


def _same(a, b):
    return (a.type, a.seq, a.echo, a.flags, a.n_joints) == (b.type, b.seq, b.echo, b.flags, b.n_joints) and \
        struct.pack("<d", a.timestamp) == struct.pack("<d", b.timestamp) and \
        np.array(a.values).tobytes() == np.array(b.values).tobytes()


def test_a_datagram_parsed_in_place_is_decodes_message_and_the_crc_zlibs():
    rng = np.random.default_rng(3)
    r = Receiver()
    seen = set()
    for good in _valid_messages(rng):
        for data in [good, *_mutations(rng, good)]:
            r.rx[:len(data)] = np.frombuffer(data, np.uint8)
            code, msg = P.decode(data)
            assert r.parse(len(data)) == code, (data, P.CODE_NAMES[code])
            seen.add(code)
            if code == P.OK:
                assert _same(r.message(), msg)
    assert seen == set(P.CODE_NAMES)  # every rejection met
    for size in (0, 1, 7, 8, 9, 100, 281):
        data = rng.bytes(size)
        buf = np.frombuffer(data, np.uint8).copy()
        assert TK.crc32(buf, size) == zlib.crc32(data)


# -- the period, compiled and in Python ----------------------------------------------------------

class Driver:
    """A TargetServer of this process stepped period by period by a client socket: each period a
    datagram from the client is handled (``_drain``) and a period run (``_tick``)."""

    def __init__(self, srv):
        self.srv = srv
        self.c = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.c.connect(srv.address)
        self.c.setblocking(False)
        self.seq = 0
        self.got = []

    def period(self, data=None):
        srv = self.srv
        if data is not None:
            self.c.send(data)
            assert select.select([srv.sock], [], [], 2.0)[0]
        now = time.monotonic()
        srv._drain(now + 1.0)
        srv._rephase = None  # the server's _wait would start the period grid here
        srv._next = now
        srv._tick(now)
        while select.select([self.c], [], [], 0)[0]:
            self.got.append(self.c.recv(4096))

    def next_seq(self):
        self.seq += 1
        return self.seq

    def session(self, commands, estop_at=None):
        self.period(P.encode_hello(self.next_seq(), 0, time.monotonic(), self.srv.n))
        for k, tau in enumerate(commands):
            if k == estop_at:
                self.period(P.encode_estop(self.next_seq(), self.srv.seq, time.monotonic(), self.srv.n))
            else:
                self.period(P.encode_command(self.next_seq(), self.srv.seq, time.monotonic(), tau))
        self.period(P.encode_bye(self.next_seq(), 0, time.monotonic()))
        self.c.close()
        return self.got


def _strip(data):
    """A datagram without its timestamp and CRC."""
    return data[:12] + data[20:-4]


def _plants():
    """name -> a function making (plant, reset) afresh: the scenarios' default plants (elastic) and
    rigid ones on their robots (R4 with a plate mount and noisy encoders)."""
    def default(name):
        plant, reset, _ = scenario_plant(name)
        return plant, reset

    def rigid_r4():
        el, _, _ = scenario_plant("r4-30g")
        p = DeltaFamilyPlant(el.robot, el.Ts, 4, el.actuator, EncoderParams(2**20, noise_counts=0.7), 5,
                             structure=StructureParams())
        x0 = el.y[0:3].copy()
        return p, lambda: p.reset_cartesian(x0)

    def rigid_par2():
        el, _, _ = scenario_plant("par2-20g")
        p = Par2Plant(el.robot, el.Ts, el.substeps, el.actuator, el.encoder, 0)
        q0 = el.y[0:2].copy()
        return p, lambda: p.reset(q0)

    return {"r4-30g/elastic": lambda: default("r4-30g"), "par2-20g/elastic": lambda: default("par2-20g"),
            "r4/rigid+mount+noise": rigid_r4, "par2/rigid": rigid_par2}


PLANTS = _plants()


def _commands(plant, n, periods):
    hold = plant.true_state().tau.copy()
    lim = plant.torque_limit
    cmds = [hold + 0.02 * lim * np.sin(0.05 * k + np.arange(n)) for k in range(periods)]
    cmds[20] = hold + 3 * lim * np.array([1.0, -1.0] * (n // 2))  # saturated: clipped by the drives
    return cmds


@pytest.mark.parametrize("name", list(PLANTS))
def test_the_compiled_period_sends_the_python_paths_states_bit_for_bit(name):
    runs = {}
    for compiled in (False, True):
        plant, reset = PLANTS[name]()
        srv = TargetServer(plant, reset=reset, realtime=False, compiled=compiled, watchdog_s=10.0)
        try:
            assert srv.compiled_period is compiled
            got = Driver(srv).session(_commands(plant, srv.n, 120), estop_at=100)
            runs[compiled] = (got, plant, srv.report()["counters"], srv.stats.to_dict())
        finally:
            srv.close()
    (py, p_py, c_py, l_py), (nb, p_nb, c_nb, l_nb) = runs[False], runs[True]
    assert len(py) == len(nb) > 120
    for a, b in zip(py, nb):
        assert P.decode(b)[0] == P.OK
        assert _strip(a) == _strip(b)
    states = [P.decode(b)[1] for b in nb]
    assert sum(1 for m in states if m.flags & P.ESTOPPED) >= 19
    assert {m.type for m in states} == {P.STATE}
    assert c_py == c_nb and l_py == l_nb and c_nb["commands_applied"] == 100 and c_nb["estops"] == 1
    assert np.array_equal(p_py.y, p_nb.y) and p_py.t == p_nb.t and p_py.saturated and p_nb.saturated
    assert np.array_equal(p_py.drives._queue, p_nb.drives._queue) and p_py.drives._head == p_nb.drives._head
    s_py, s_nb = p_py.true_state(), p_nb.true_state()
    for k in ("q", "qd", "tau", "x", "xdd", "xd"):
        assert np.array_equal(getattr(s_py, k), getattr(s_nb, k)), k
    assert np.array_equal(p_py.measure(), p_nb.measure())


def _run(name, compiled, drive, **options):
    plant, reset = PLANTS[name]()
    srv = TargetServer(plant, reset=reset, realtime=False, compiled=compiled, watchdog_s=10.0, **options)
    try:
        assert srv.compiled_period is compiled
        got = drive(srv, plant)
        return got, plant, srv.report()
    finally:
        srv.close()


@pytest.mark.parametrize("name", ["par2/rigid", "r4-30g/elastic"])
def test_a_plant_fault_ends_as_on_the_python_path(name):
    def drive(srv, plant):  # the drives at their limits, opposite ways, until the plant fails
        d = Driver(srv)
        d.period(P.encode_hello(d.next_seq(), 0, 0.0, srv.n))
        tau = 3 * plant.torque_limit * np.array([1.0, -1.0] * (srv.n // 2))
        while srv.result is None and srv.counters.periods < 3000:
            d.period(P.encode_command(d.next_seq(), srv.seq, 0.0, tau))
        return d.got

    (py, p_py, r_py), (nb, p_nb, r_nb) = (_run(name, c, drive) for c in (False, True))
    assert r_nb["result"] == "plant fault" and r_nb["plant_time_s"] < 0.2
    for k in ("result", "cause", "plant_status", "plant_time_s", "counters", "link"):
        assert r_py[k] == r_nb[k], k
    assert len(py) == len(nb) and all(_strip(a) == _strip(b) for a, b in zip(py, nb))
    last, bye = P.decode(nb[-2])[1], P.decode(nb[-1])[1]
    assert last.flags & P.PLANT_FAULT and bye.type == P.BYE and bye.reason == P.BYE_PLANT_FAULT
    assert np.array_equal(p_py.y, p_nb.y, equal_nan=True)


def test_two_sessions_without_the_truth_block_as_on_the_python_path():
    def drive(srv, plant):
        got = []
        for _ in range(2):  # the second session resets the plant: new state and drives, the same arrays' roles
            got += Driver(srv).session(_commands(plant, srv.n, 40))
        return got

    (py, _, r_py), (nb, _, r_nb) = (_run("par2-20g/elastic", c, drive, truth=False) for c in (False, True))
    assert len(py) == len(nb) > 80 and all(_strip(a) == _strip(b) for a, b in zip(py, nb))
    assert all(P.decode(b)[1].truth() is None for b in nb) and r_py["counters"] == r_nb["counters"]
    assert r_nb["counters"]["sessions"] == 2


def test_a_plant_with_faults_or_a_users_plant_keeps_the_python_path():
    plant, reset = PLANTS["par2/rigid"]()
    assert CompiledPeriod.build(plant, plant.Ts, True) is not None
    faulty = FaultyPlant(plant, [{"kind": "encoder_stale", "joint": 0, "start_s": 0.01, "end_s": 0.02}])
    assert CompiledPeriod.build(faulty, plant.Ts, True) is None

    class Mine(Par2Plant):  # a subclass may step otherwise
        pass

    assert CompiledPeriod.build(Mine(plant.robot), plant.Ts, True) is None


def _memory_per_packet(compiled):
    """(bytes kept, the peak above them [bytes]) over 300 periods of the r4-30g target, each a COMMAND
    handled, the plant stepped and its STATE sent (the garbage collector off: its own lists)."""
    plant, reset = PLANTS["r4-30g/elastic"]()
    srv = TargetServer(plant, reset=reset, realtime=False, watchdog_s=10.0, compiled=compiled)
    try:
        d = Driver(srv)
        d.period(P.encode_hello(d.next_seq(), 0, 0.0, srv.n))
        hold = plant.true_state().tau.copy()
        cmds = [P.encode_command(k + 2, 0, 0.0, hold) for k in range(600)]  # built beforehand: the client's
        for data in cmds[:100]:
            d.period(data)
        srv.phase_tracking = False  # its list of arrivals grows by design (PHASE_WINDOW, then cleared)

        def periods(block):
            for data in block:
                d.c.send(data)
                select.select([srv.sock], [], [], 2.0)
                now = time.monotonic()
                srv._drain(now + 1.0)
                srv._tick(now)

        first, then = cmds[100:300], cmds[300:]  # (the slices are lists: made before measuring)
        gc.disable()
        tracemalloc.start()
        try:
            periods(first)
            base, _ = tracemalloc.get_traced_memory()
            tracemalloc.reset_peak()
            periods(then)
            current, peak = tracemalloc.get_traced_memory()
        finally:
            tracemalloc.stop()
            gc.enable()
        assert srv.counters.commands_applied >= 590 and srv.stats.send_errors == 0
        return current - base, peak - current
    finally:
        srv.close()


def test_the_compiled_period_keeps_nothing_per_packet():
    kept, peak = _memory_per_packet(True)
    kept_py, peak_py = _memory_per_packet(False)
    # nothing kept (the server's rings are preallocated); at any time less than a STATE's worth of
    # temporaries (the Python path's STATE alone is a 284-byte bytes object, with its truth dict,
    # arrays and lists about 3 kB)
    assert kept < 256 and kept_py < 256, (kept, kept_py)
    assert peak < 1200 and peak_py > 2 * peak, (peak, peak_py)
