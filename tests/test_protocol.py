"""The virtual target's UDP protocol: round trips, and every kind of bad datagram rejected with its
code and counted, never an exception (hypothesis); sequence numbers: duplicates, replays,
reordering and gaps detected and counted."""

import math
import struct
import zlib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from pkmlab.realtime import protocol as P

FAST = dict(deadline=None, database=None, suppress_health_check=[HealthCheck.too_slow])


def _truth(n, d, xd=True, seed=0):
    r = np.random.default_rng(seed)
    t = {k: r.normal(size=n) for k in ("q", "qd", "tau", "u")}
    t.update(x=r.normal(size=d), xdd=r.normal(size=d), work=float(r.normal()), xd=r.normal(size=d) if xd else None)
    return t


def _examples():
    """One valid datagram of every type and STATE layout."""
    tr2, tr3 = _truth(2, 2, xd=False), _truth(4, 3, xd=True)
    return [
        P.encode_hello(1, 0, 12.5, 2),
        P.encode_state(7, 3, 1.25, 0.01, 5e-4, [0.4, 1.0]),
        P.encode_state(8, 3, 1.25, 0.01, 5e-4, [0.4, 1.0], tr2, P.RUNNING | P.WATCHDOG),
        P.encode_state(9, 3, 1.25, 0.01, 1e-4, [0.1, 0.2, 0.3, 0.4], tr3, P.RUNNING),
        P.encode_command(4, 8, 3.5, [10.0, -20.0]),
        P.encode_command(5, 8, 3.5, [1.0, 2.0, 3.0, 4.0], estop=True),
        P.encode_estop(6, 8, 3.5, 2),
        P.encode_bye(7, 9, 3.5, P.BYE_PLANT_FAULT, 2),
    ]


EXAMPLES = _examples()


# -- round trips --------------------------------------------------------------------------------

def test_header_layout_is_as_documented():
    d = P.encode_command(0x01020304, 0x0A0B0C0D, 2.5, [1.5, -2.0])
    assert len(d) == 28 + 16 == P.MIN_SIZE + 8 * 2
    assert d[:2] == b"PK" and d[2] == 1 and d[3] == P.COMMAND
    assert struct.unpack_from("<IIdHBB", d, 4) == (0x01020304, 0x0A0B0C0D, 2.5, 0, 2, 2)
    assert struct.unpack_from("<2d", d, 24) == (1.5, -2.0)
    assert struct.unpack_from("<I", d, 40)[0] == zlib.crc32(d[:40])
    assert P.HEADER_SIZE == 24


def test_round_trip_every_type():
    code, m = P.decode(P.encode_hello(1, 0, 12.5, 2))
    assert code == P.OK and (m.type, m.seq, m.echo, m.timestamp, m.n_joints, m.values) == (P.HELLO, 1, 0, 12.5, 2, ())

    code, m = P.decode(P.encode_state(7, 3, 1.25, 0.01, 5e-4, [0.4, 1.0]))
    assert code == P.OK and m.type == P.STATE and (m.seq, m.echo, m.timestamp) == (7, 3, 1.25)
    assert (m.t, m.period) == (0.01, 5e-4) and np.array_equal(m.q, [0.4, 1.0]) and m.truth() is None

    for n, d, xd in ((2, 2, False), (3, 3, True), (4, 3, True), (2, 2, True)):
        tr = _truth(n, d, xd, seed=n)
        q = np.arange(n) * 0.1
        code, m = P.decode(P.encode_state(2**32 - 1, 5, 9.0, 0.5, 1e-4, q, tr, P.RUNNING | P.ESTOPPED))
        assert code == P.OK and m.seq == 2**32 - 1
        assert m.flags & P.RUNNING and m.flags & P.ESTOPPED and m.flags & P.TRUTH
        assert bool(m.flags & P.TRUTH_XD) == xd
        got = m.truth()
        assert np.array_equal(m.q, q) and got["t"] == 0.5 and got["work"] == tr["work"]
        for k in ("q", "qd", "tau", "u", "x", "xdd") + (("xd",) if xd else ()):
            assert np.array_equal(got[k], tr[k]), k
        assert ("xd" in got) == xd

    code, m = P.decode(P.encode_command(4, 8, 3.5, np.array([10.0, -20.0])))
    assert code == P.OK and m.type == P.COMMAND and np.array_equal(m.tau, [10.0, -20.0]) and not m.estop
    code, m = P.decode(P.encode_command(5, 8, 3.5, [1.0, 2.0, 3.0], estop=True))
    assert code == P.OK and m.estop and m.n_joints == 3
    code, m = P.decode(P.encode_estop(6, 8, 3.5, 2))
    assert code == P.OK and m.type == P.ESTOP and m.estop
    code, m = P.decode(P.encode_bye(7, 9, 3.5, P.BYE_PLANT_FAULT, 2))
    assert code == P.OK and m.type == P.BYE and (m.reason, m.plant_status) == (P.BYE_PLANT_FAULT, 2)
    for e in EXAMPLES:  # bytes, bytearray and memoryview decode alike
        assert P.decode(bytearray(e))[0] == P.OK and P.decode(memoryview(bytearray(e)))[0] == P.OK


def test_truth_may_be_nan_but_measurements_and_commands_may_not():
    tr = _truth(2, 2, xd=False)
    tr["x"][:] = np.nan
    assert P.decode(P.encode_state(1, 0, 1.0, 0.0, 5e-4, [0.1, 0.2], tr))[0] == P.OK
    for bad in (math.nan, math.inf, -math.inf):
        assert P.decode(P.encode_state(1, 0, 1.0, 0.0, 5e-4, [0.1, bad], tr))[0] == P.NONFINITE
        assert P.decode(P.encode_state(1, 0, 1.0, bad, 5e-4, [0.1, 0.2]))[0] == P.NONFINITE
        assert P.decode(P.encode_state(1, 0, 1.0, 0.0, bad, [0.1, 0.2]))[0] == P.NONFINITE
        assert P.decode(P.encode_command(1, 0, 1.0, [bad, 0.0]))[0] == P.NONFINITE
        assert P.decode(P.encode_hello(1, 0, bad))[0] == P.NONFINITE
    assert P.decode(P.encode_state(1, 0, 1.0, 0.0, 0.0, [0.1, 0.2]))[0] == P.BAD_PAYLOAD  # period 0


def test_payload_must_fit_the_type():
    bad = [
        P.encode(P.COMMAND, 1, 0, 1.0, 0, 3, [1.0, 2.0]),  # n_joints 3, 2 torques
        P.encode(P.COMMAND, 1, 0, 1.0, 0, 0, []),  # no joints
        P.encode(P.COMMAND, 1, 0, 1.0, 0x80, 2, [1.0, 2.0]),  # unknown flag
        P.encode(P.STATE, 1, 0, 1.0, 0, 2, [0.0, 5e-4, 1.0]),  # one angle short
        P.encode(P.STATE, 1, 0, 1.0, P.TRUTH, 2, [0.0, 5e-4, 1.0, 1.0, 1.0]),  # truth flag, no truth
        P.encode(P.STATE, 1, 0, 1.0, 0x400, 2, [0.0, 5e-4, 1.0, 1.0]),  # unknown flag
        P.encode(P.HELLO, 1, 0, 1.0, 0, 0, [1.0]),
        P.encode(P.ESTOP, 1, 0, 1.0, 1, 0),
        P.encode(P.BYE, 1, 0, 1.0, 0x77, 0),  # unknown reason
    ]
    for d in bad:
        assert P.decode(d) == (P.BAD_PAYLOAD, None)


# -- rejection codes, fuzzed --------------------------------------------------------------------

valid_datagrams = st.sampled_from(EXAMPLES)


@settings(max_examples=1000, **FAST)
@given(st.binary(min_size=0, max_size=400))
def test_random_bytes_never_raise_and_are_counted(data):
    stats = P.LinkStats()
    code, msg = P.decode(data)
    assert code in P.CODE_NAMES
    assert (msg is not None) == (code == P.OK)
    out = stats.receive(data)
    assert stats.received == 1
    if code != P.OK:
        assert out is None and stats.malformed == {P.CODE_NAMES[code]: 1} and stats.valid == 0
    # random bytes with the right magic, version and length still need a valid CRC
    forged = b"PK\x01" + data[3:]
    code2, _ = P.decode(forged)
    assert code2 != P.OK or zlib.crc32(forged[:-4]) == struct.unpack_from("<I", forged, len(forged) - 4)[0]


@settings(max_examples=500, **FAST)
@given(valid_datagrams, st.data())
def test_truncated_and_padded_datagrams(d, data):
    cut = data.draw(st.integers(0, len(d) - 1))
    assert P.decode(d[:cut]) == (P.TRUNCATED, None)
    extra = data.draw(st.binary(min_size=1, max_size=64))
    assert P.decode(d + extra) == (P.BAD_LENGTH, None)


@settings(max_examples=800, **FAST)
@given(valid_datagrams, st.data())
def test_every_bit_flip_is_rejected_with_the_field_it_hit(d, data):
    bit = data.draw(st.integers(0, 8 * len(d) - 1))
    b = bytearray(d)
    b[bit // 8] ^= 1 << (bit % 8)
    code, msg = P.decode(bytes(b))
    assert msg is None
    byte = bit // 8
    if byte < 2:
        assert code == P.BAD_MAGIC
    elif byte == 2:
        assert code == P.BAD_VERSION
    elif byte == 23:  # n_values: the length no longer fits
        assert code == (P.TRUNCATED if b[23] > d[23] else P.BAD_LENGTH)
    else:  # anything else, the CRC field included
        assert code == P.BAD_CRC
    stats = P.LinkStats()
    assert stats.receive(bytes(b)) is None and sum(stats.malformed.values()) == 1


@settings(max_examples=500, **FAST)
@given(valid_datagrams, st.data())
def test_bursts_up_to_32_bits_are_always_caught(d, data):
    """CRC32 detects every error burst of at most 32 bits: a random change of up to 4 consecutive
    bytes is never accepted."""
    start = data.draw(st.integers(0, len(d) - 1))
    k = data.draw(st.integers(1, min(4, len(d) - start)))
    new = data.draw(st.binary(min_size=k, max_size=k).filter(lambda x: x != d[start:start + k]))
    b = d[:start] + new + d[start + k:]
    assert P.decode(b)[0] != P.OK


@settings(max_examples=300, **FAST)
@given(valid_datagrams, st.integers(0, 255).filter(lambda v: v != P.VERSION))
def test_wrong_version_is_rejected(d, version):
    b = bytearray(d)
    b[2] = version
    b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))  # a consistent datagram of another version
    assert P.decode(bytes(b)) == (P.BAD_VERSION, None)


@settings(max_examples=300, **FAST)
@given(valid_datagrams, st.integers(0, 2**32 - 1))
def test_wrong_crc_is_rejected(d, crc):
    if crc == struct.unpack_from("<I", d, len(d) - 4)[0]:
        return
    assert P.decode(d[:-4] + struct.pack("<I", crc)) == (P.BAD_CRC, None)


@settings(max_examples=200, **FAST)
@given(valid_datagrams, st.integers(0, 255).filter(lambda t: t not in P.TYPE_NAMES))
def test_unknown_type_is_rejected(d, type_):
    b = bytearray(d)
    b[3] = type_
    b[-4:] = struct.pack("<I", zlib.crc32(bytes(b[:-4])))
    assert P.decode(bytes(b)) == (P.BAD_TYPE, None)


@settings(max_examples=200, **FAST)
@given(st.lists(st.floats(allow_nan=True, allow_infinity=True), min_size=1, max_size=6))
def test_commands_with_any_non_finite_torque_are_rejected(tau):
    code, _ = P.decode(P.encode_command(1, 0, 0.0, tau))
    assert code == (P.OK if all(math.isfinite(v) for v in tau) else P.NONFINITE)


def test_the_malformed_counters_name_each_reason():
    s = P.LinkStats()
    good = P.encode_command(1, 0, 0.0, [1.0, 2.0])
    for d in (b"", good[:10], b"XX" + good[2:], good[:2] + b"\x09" + good[3:], good + b"\0",
              good[:-1] + bytes([good[-1] ^ 1]), P.encode(9, 1, 0, 0.0), P.encode_command(2, 0, 0.0, [math.nan, 0.0]),
              P.encode(P.COMMAND, 3, 0, 0.0, 0, 3, [1.0])):
        assert s.receive(d) is None
    assert s.malformed == {"truncated": 2, "bad_magic": 1, "bad_version": 1, "bad_length": 1, "bad_crc": 1,
                           "bad_type": 1, "nonfinite": 1, "bad_payload": 1}
    assert s.to_dict()["malformed_total"] == 9 and s.received == 9 and s.valid == 0 and s.rejected == 9


# -- sequence numbers ---------------------------------------------------------------------------

def test_duplicates_replays_reordering_and_gaps():
    s = P.LinkStats()
    pkt = {k: P.encode_command(k, 0, 0.0, [float(k), 0.0]) for k in range(1, 200)}
    assert s.receive(pkt[1]).seq == 1
    assert s.receive(pkt[1]) is None and s.duplicate == 1  # the same datagram again
    assert s.receive(pkt[2]).seq == 2
    assert s.receive(pkt[5]).seq == 5 and s.missing == 2  # 3 and 4 skipped
    assert s.receive(pkt[4]) is None and s.reordered == 1  # arrives late: dropped, counted
    assert s.receive(pkt[4]) is None and s.duplicate == 2
    assert s.receive(pkt[2]) is None and s.duplicate == 3  # a replay of an old one
    assert s.receive(pkt[3]) is None and s.reordered == 2
    for k in range(6, 150):
        assert s.receive(pkt[k]) is not None
    assert s.receive(pkt[20]) is None and s.too_old == 1  # beyond the window: rejected all the same
    assert s.accepted == 147 and s.missing == 2
    d = s.to_dict()
    assert (d["duplicate"], d["reordered"], d["too_old"], d["missing"]) == (3, 2, 1, 2)
    s.reset_sequence()  # a new session starts over
    assert s.receive(pkt[1]) is not None


def test_sequence_numbers_wrap_around():
    s = P.LinkStats()
    for seq in (2**32 - 2, 2**32 - 1, 0, 1):
        assert s.sequence(seq) == "new"
    assert s.sequence(2**32 - 1) == "duplicate" and s.missing == 0 and s.accepted == 4


@settings(max_examples=200, **FAST)
@given(st.lists(st.integers(0, 300), min_size=1, max_size=200), st.integers(0, 2**32 - 1))
def test_only_newer_sequence_numbers_are_ever_accepted(order, base):
    s = P.LinkStats()
    accepted = []
    for k in order:
        seq = (base + k) % 2**32
        if s.receive(P.encode_hello(seq, 0, 0.0)) is not None:
            accepted.append(k)
    assert accepted == sorted(set(accepted)) and accepted[0] == order[0]
    assert accepted == [k for i, k in enumerate(order) if all(k > j for j in order[:i])]
    assert s.accepted + s.duplicate + s.reordered + s.too_old == s.valid == len(order)
    assert s.missing == sum(b - a - 1 for a, b in zip(accepted, accepted[1:]))


@pytest.mark.parametrize("d", EXAMPLES)
def test_examples_are_valid_and_exactly_sized(d):
    code, m = P.decode(d)
    assert code == P.OK and len(d) == P.MIN_SIZE + 8 * len(m.values) <= P.MAX_SIZE


def test_the_replay_window_edge():
    # WINDOW = 64: the newest sequence number and the 63 before it are remembered, 64 behind is too old
    assert P.WINDOW == 64
    s = P.LinkStats()
    assert all(s.sequence(k) == "new" for k in range(100, 201))
    assert s.sequence(137) == "duplicate"  # 63 behind 200, received: the window's oldest bit
    assert s.sequence(136) == "too_old"  # 64 behind: outside, whether received or not
    assert (s.duplicate, s.too_old, s.reordered, s.missing) == (1, 1, 0, 0)

    s = P.LinkStats()  # a jump of 100: the window restarts at the new number
    assert s.sequence(100) == "new" and s.sequence(200) == "new" and s.missing == 99
    assert s.sequence(137) == "reordered"  # 63 behind, never received: late, dropped
    assert s.sequence(137) == "duplicate"  # and now it was
    assert s.sequence(136) == "too_old"
    assert (s.duplicate, s.too_old, s.reordered) == (1, 1, 1)

    s = P.LinkStats()  # a jump of 63: the number before it stays in the window's last bit
    assert s.sequence(101) == "new" and s.sequence(164) == "new"
    assert s.sequence(101) == "duplicate" and s.sequence(100) == "too_old"
    s = P.LinkStats()  # a jump of 64: the number before it falls out
    assert s.sequence(100) == "new" and s.sequence(164) == "new"
    assert s.sequence(100) == "too_old" and s.sequence(101) == "reordered"

    s = P.LinkStats()  # the same edge across the wrap of the 32-bit numbers
    for k in range(-40, 31):
        assert s.sequence(k % 2**32) == "new"
    assert s.sequence((30 - 63) % 2**32) == "duplicate" and s.sequence((30 - 64) % 2**32) == "too_old"
