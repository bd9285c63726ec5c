"""The controller end's compiled link path (UdpHardware on a little-endian machine): a datagram parsed
in place and a COMMAND built in place give what protocol.decode / encode_command and the Python drain
give, bit for bit, on a stream with garbage, duplicates, old and reordered datagrams, BYEs and both
truth layouts."""

import socket
import time

import numpy as np
import pytest

from pkmlab.realtime import protocol as P
from pkmlab.realtime import target_kernels as TK
from pkmlab.realtime.udp_hardware import UdpHardware

N = 4


def _truth(rng, xd):
    t = {k: rng.normal(size=N) for k in ("q", "qd", "tau", "u")}
    t.update(x=rng.normal(size=3), xdd=rng.normal(size=3), work=float(rng.normal()))
    if xd:
        t["xd"] = rng.normal(size=3)
    return t


def _stream(seed=0):
    rng = np.random.default_rng(seed)
    out = []
    seq = 0
    for k in range(60):
        seq += 1
        truth = None if k % 3 == 0 else _truth(rng, k % 3 == 2)
        d = P.encode_state(seq, max(seq - 1, 0), time.monotonic(), 1e-4 * k, 1e-4, rng.normal(size=N), truth,
                           flags=P.WATCHDOG if k == 7 else 0)
        out.append(d)
        if k % 11 == 5:
            out.append(d)  # a duplicate
        if k % 13 == 6:
            out.append(d[:-3])  # truncated
            out.append(b"garbage" * 4)
            bad = bytearray(d)
            bad[30] ^= 0xFF
            out.append(bytes(bad))  # bad CRC
        if k % 17 == 8:
            out.append(P.encode_state(seq - 3, 0, time.monotonic(), 0.0, 1e-4, np.zeros(N)))  # reordered
    out.append(P.encode_bye(seq + 1, 0, time.monotonic()))
    return out


def _drained(fast, stream, chunk=5):
    """The client's view after draining ``stream`` in chunks (as periods would): the samples, the stats."""
    target = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    target.bind(("127.0.0.1", 0))
    hw = UdpHardware("127.0.0.1", target.getsockname()[1], N, 100.0)
    hw._open()
    hw._fast = fast
    hw.connected = True
    me = hw.sock.getsockname()
    seen = []
    try:
        for i in range(0, len(stream), chunk):
            for d in stream[i:i + chunk]:
                target.sendto(d, me)
            time.sleep(0.002)
            if hw._drain():
                s = hw._sample
                seen.append((s.t, s.q.copy(), s.seq, None if s.truth is None else
                             {k: np.copy(v) for k, v in s.truth.items()}))
        return seen, hw.stats.to_dict(), hw.bye, hw.target_flags, hw._target_period
    finally:
        hw._release(bye=False)
        target.close()


@pytest.mark.skipif(np.little_endian is False, reason="the compiled path serves little-endian machines")
def test_the_compiled_drain_is_the_python_drain():
    stream = _stream()
    a, b = _drained(True, stream), _drained(False, stream)
    assert len(a[0]) == len(b[0]) > 10
    for (ta, qa, sa, tra), (tb, qb, sb, trb) in zip(a[0], b[0]):
        assert ta == tb and sa == sb and np.array_equal(qa, qb)
        assert (tra is None) == (trb is None)
        if tra is not None:
            assert tra.keys() == trb.keys()
            for k in tra:
                assert np.array_equal(tra[k], trb[k]), k
    sa, sb = a[1], b[1]
    for key in ("latency_s",):
        sa.pop(key, None), sb.pop(key, None)
    assert sa == sb and sa["malformed_total"] > 0 and sa["duplicate"] > 0
    assert a[2:] == b[2:] and a[2] is not None


def test_a_command_built_in_place_is_encode_command_s_datagram():
    rng = np.random.default_rng(1)
    tx = np.zeros(P.MIN_SIZE + 8 * N, np.uint8)
    pay = np.frombuffer(tx.data, np.float64, count=N, offset=P.HEADER_SIZE)
    ts = np.frombuffer(tx.data, np.float64, count=1, offset=12)
    for seq in (1, 2, 2**32 - 1, 2**32 + 5, 12345678901):
        tau = rng.normal(0, 100, N)
        now = time.monotonic()
        size = TK.seal(tx, TK.command(tx, pay, seq, seq // 2, False, tau), now, ts)
        assert bytes(tx[:size]) == P.encode_command(seq, seq // 2, now, tau)
