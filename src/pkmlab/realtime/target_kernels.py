"""The virtual target's period compiled (issue 18): parse a datagram, step the plant, build its STATE.

``TargetServer`` (realtime/target_server.py) spent ~65 µs of Python per period on the 2-core machine:
``protocol.decode`` (a Message, a tuple of floats, an array per COMMAND), ``plant.step`` (the drives'
copies, the kernels' argument checks), ``measure`` and ``true_state`` (new arrays), a truth dict and
``protocol.encode_state`` (lists of floats and a new bytes object). Here the same work is a few numba
calls on preallocated buffers, for pkmlab's own plants (``Par2Plant``, ``ElasticPar2Plant``,
``DeltaFamilyPlant``, ``ElasticDeltaPlant``; an elastic plant with a rigid setting is its rigid plant
inside):

* ``parse(rx, size, hdr, values)``: the checks of ``protocol.decode`` in its order, on the receive
  buffer ``rx`` (uint8) where ``recvfrom_into`` left the datagram; the header's fields go into
  ``hdr`` (int64: type, seq, echo, flags, n_joints, n_values) and the payload stays where it is
  (``values``, the float64 view of ``rx`` from byte 24). Returns the code (``protocol.OK`` or why it is
  rejected).
* ``*_period(...)``: one period of a plant, what ``plant.step`` and the server's ``_send_state`` do:
  the drives (clip, the delay queue: ``hardware.drive_command``), the plant's RK4 sub-steps and
  outputs (the plant's own kernels, on its own arrays, updated in place), the encoders
  (``hardware.quantize``), and the STATE's header (all but the timestamp) and payload written into
  the transmit buffer ``tx``.
* ``seal(tx, end, ts, tsv)``: the timestamp [s] (taken after the period, as the Python path does)
  and the CRC32 (zlib's) of bytes [0, end), written after them. Returns the datagram's size.

The arithmetic is the plants' own kernels in the same order, so the STATEs are the Python path's bit
for bit but for the timestamp (tests/test_target_compiled.py). Nothing is allocated per call.
Byte order: the protocol's little-endian is the machine's (``TargetServer`` uses these only then).
Units: s, rad, rad/s, m, m/s, m/s^2, N.m, J.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from ..plant.delta_plant import delta_advance, delta_outputs
from ..plant.elastic_kernels import (elastic_delta_advance, elastic_delta_outputs, elastic_par2_advance,
                                     elastic_par2_outputs)
from ..plant.hardware import drive_command, quantize
from ..plant.par2_plant import par2_advance, par2_driven_outputs
from . import protocol as P

_OK = P.OK
_STATE, _COMMAND, _BYE = P.STATE, P.COMMAND, P.BYE
_STATE_FLAGS = P._STATE_FLAGS
_TRUTH, _TRUTH_XD = P.TRUTH, P.TRUTH_XD
_MIN, _HDR = P.MIN_SIZE, P.HEADER_SIZE
_VERSION = P.VERSION
_SEQ_MASK = P.SEQ_MOD - 1
_PLANT_OK = 0


def _crc_tables() -> np.ndarray:
    """zlib's CRC-32 (polynomial 0xEDB88320, reflected) by 8 bytes at a time ("slicing by 8"): row 0 the
    byte-wise table, row k the CRC of a byte followed by k zero bytes."""
    t = np.empty((8, 256), np.int64)
    for i in range(256):
        c = i
        for _ in range(8):
            c = (c >> 1) ^ 0xEDB88320 if c & 1 else c >> 1
        t[0, i] = c
    for k in range(1, 8):
        for i in range(256):
            t[k, i] = (t[k - 1, i] >> 8) ^ t[0, t[k - 1, i] & 0xFF]
    return t


_CRC = _crc_tables()

# ``_nrt=False``: no reference counting in kernels called every period (robots/delta_kinematics.py).


@njit(cache=True, _nrt=False)
def crc32(buf, end) -> int:
    """``zlib.crc32(buf[:end])`` (buf: uint8)."""
    c = 0xFFFFFFFF
    i = 0
    while i + 8 <= end:
        lo = c ^ (buf[i] | (buf[i + 1] << 8) | (buf[i + 2] << 16) | (np.int64(buf[i + 3]) << 24))
        c = (_CRC[7, lo & 0xFF] ^ _CRC[6, (lo >> 8) & 0xFF] ^ _CRC[5, (lo >> 16) & 0xFF] ^ _CRC[4, lo >> 24]
             ^ _CRC[3, buf[i + 4]] ^ _CRC[2, buf[i + 5]] ^ _CRC[1, buf[i + 6]] ^ _CRC[0, buf[i + 7]])
        i += 8
    while i < end:
        c = _CRC[0, (c ^ buf[i]) & 0xFF] ^ (c >> 8)
        i += 1
    return c ^ 0xFFFFFFFF


@njit(cache=True, inline="always")
def _u32(buf, o) -> int:
    return buf[o] | (buf[o + 1] << 8) | (buf[o + 2] << 16) | (np.int64(buf[o + 3]) << 24)


@njit(cache=True, inline="always")
def _put_u32(buf, o, v) -> None:
    buf[o] = v & 0xFF
    buf[o + 1] = (v >> 8) & 0xFF
    buf[o + 2] = (v >> 16) & 0xFF
    buf[o + 3] = (v >> 24) & 0xFF


@njit(cache=True, inline="always")
def _finite_at(buf, o) -> bool:
    """Whether the little-endian float64 at buf[o:o + 8] is finite: its exponent is not all ones."""
    return (buf[o + 7] & 0x7F) != 0x7F or (buf[o + 6] & 0xF0) != 0xF0


@njit(cache=True, _nrt=False)
def parse(rx, size, hdr, values) -> int:
    """``protocol.decode`` of rx[:size] without a Message: the code (OK or the rejection, checked in
    decode's order), the header's type, seq, echo, flags, n_joints, n_values into hdr (int64 (6,),
    set from the first check that reads them on). The payload is ``values``, the float64 view of rx
    from byte 24 on; the timestamp is at bytes 12-19 (checked finite, not read: the target does not use it)."""
    if size < _MIN:
        return P.TRUNCATED
    if rx[0] != 0x50 or rx[1] != 0x4B:
        return P.BAD_MAGIC
    if rx[2] != _VERSION:
        return P.BAD_VERSION
    typ = np.int64(rx[3])
    flags = np.int64(rx[20]) | (np.int64(rx[21]) << 8)
    n = np.int64(rx[22])
    nv = np.int64(rx[23])
    hdr[0] = typ
    hdr[1] = _u32(rx, 4)
    hdr[2] = _u32(rx, 8)
    hdr[3] = flags
    hdr[4] = n
    hdr[5] = nv
    expected = _MIN + 8 * nv
    if size < expected:
        return P.TRUNCATED
    if size > expected:
        return P.BAD_LENGTH
    end = _HDR + 8 * nv
    if crc32(rx, end) != _u32(rx, end):
        return P.BAD_CRC
    if typ < 1 or typ > 5:
        return P.BAD_TYPE
    n_checked = 0
    if typ == _STATE:
        if n == 0 or flags & ~_STATE_FLAGS:
            return P.BAD_PAYLOAD
        if flags & _TRUTH:
            rest = nv - 2 - 5 * n - 1  # protocol._state_dim
            k = 3 if flags & _TRUTH_XD else 2
            if rest <= 0 or rest % k:
                return P.BAD_PAYLOAD
        elif nv != 2 + n or flags & _TRUTH_XD:
            return P.BAD_PAYLOAD
        n_checked = 2 + n
        period = values[1]
        if not period > 0.0 and math.isfinite(period):  # decode's test, as written there
            return P.BAD_PAYLOAD
    elif typ == _COMMAND:
        if n == 0 or nv != n or flags & ~P.F_ESTOP:
            return P.BAD_PAYLOAD
        n_checked = nv
    elif typ == _BYE:
        if nv != 0 or (flags & 0xFF) > P.BYE_PLANT_FAULT:
            return P.BAD_PAYLOAD
    else:  # HELLO, ESTOP
        if nv != 0 or flags:
            return P.BAD_PAYLOAD
    if not _finite_at(rx, 12):
        return P.NONFINITE
    for j in range(n_checked):
        if not math.isfinite(values[j]):
            return P.NONFINITE
    return _OK


@njit(cache=True, _nrt=False)
def seal(tx, end, ts, tsv) -> int:
    """Write the timestamp ts [s] at byte 12 of the datagram tx[:end + 4] (tsv: the float64 view of
    tx[12:20]) and its CRC32 at ``end`` (after the payload); returns the datagram's size."""
    tsv[0] = ts
    _put_u32(tx, end, crc32(tx, end))
    return end + 4


@njit(cache=True, _nrt=False)
def command(tx, pay, seq, echo, estop, tau) -> int:
    """The COMMAND of ``protocol.encode_command`` in tx (pay: the float64 view of tx from byte 24),
    header and payload, not the timestamp nor the CRC (``seal``); returns where the CRC goes."""
    n = tau.shape[0]
    _header(tx, P.COMMAND, seq, echo, P.F_ESTOP if estop else 0, n, n)
    for i in range(n):
        pay[i] = tau[i]
    return _HDR + 8 * n


# -- the STATE ------------------------------------------------------------------------------------

@njit(cache=True, inline="always")
def _header(tx, typ, seq, echo, flags, n, nv) -> None:
    tx[0] = 0x50
    tx[1] = 0x4B
    tx[2] = _VERSION
    tx[3] = typ
    _put_u32(tx, 4, seq & _SEQ_MASK)
    _put_u32(tx, 8, echo & _SEQ_MASK)
    tx[20] = flags & 0xFF
    tx[21] = (flags >> 8) & 0xFF
    tx[22] = n & 0xFF
    tx[23] = nv


@njit(cache=True, inline="always")
def _put(pay, o, a) -> int:
    for i in range(a.shape[0]):
        pay[o + i] = a[i]
    return o + a.shape[0]


@njit(cache=True, inline="always")
def _state(tx, pay, seq, echo, flags, truth, t, period, qm, q, qd, tq, u, x, xdd, work, xd, has_xd) -> None:
    """The STATE of ``protocol.encode_state``: header (not the timestamp) and payload [t, period, q_meas,
    then with ``truth``: q, qd, tau, u, x, xdd, work (and xd if has_xd)]."""
    n = qm.shape[0]
    pay[0] = t
    pay[1] = period
    o = _put(pay, 2, qm)
    flags &= ~(_TRUTH | _TRUTH_XD)
    if truth:
        flags |= _TRUTH
        o = _put(pay, o, q)
        o = _put(pay, o, qd)
        o = _put(pay, o, tq)
        o = _put(pay, o, u)
        o = _put(pay, o, x)
        o = _put(pay, o, xdd)
        pay[o] = work
        o += 1
        if has_xd:
            flags |= _TRUTH_XD
            o = _put(pay, o, xd)
    _header(tx, _STATE, seq, echo, flags, n, o)


@njit(cache=True, inline="always")
def _drives(off, tau, u, lim, delay, queue, head, cmd):
    """u = 0 (off) or tau: what the target gives the drives; then ``drive_command`` into cmd."""
    for i in range(u.shape[0]):
        u[i] = 0.0 if off else tau[i]
    return drive_command(u, lim, delay, queue, head, cmd)


@njit(cache=True, inline="always")
def _plate(y, i, so, o, out) -> None:
    """The true plate's position (i = 0) or velocity (i = 3) into out: y[i:i + 3], with a plate mount
    (so != 0) + the plate body's u (y[o + i:o + i + 3]), as the plants' ``_plate``."""
    for c in range(3):
        out[c] = y[i + c] + y[o + i + c] if so else y[i + c]


# The periods' arguments: first what changes every period or with a reset (the command, the STATE's
# numbers, the drives' queue and the plant's vectors), then what the server keeps (cfg, io, ftab, tx,
# pay: ``CompiledPeriod``), then the plant's own arrays. Few arguments: each costs numba's dispatch
# ~25 ns (a number) to ~50 ns (an array) a call.
C_LIM, C_DELAY, C_DT, C_NSUB, C_QUANTUM, C_TRUTH, C_PERIOD, C_SO, N_CFG = range(9)
"""cfg: the drives' torque limit [N.m] and delay [periods], the RK4 sub-step [s] and count, the encoders'
quantum [rad], whether the STATE has the truth block (1/0), the control period [s], the plate mount's
offset in e (0: none)."""


@njit(cache=True, inline="always")
def io_layout(n, m):
    """The offsets in io of: q_meas (n), the encoders' noise (n), x and xd (3 each), then the RK4 scratch
    yt (m), tau0 and tau (n each); and io's size."""
    o_noise = n
    o_x = 2 * n
    o_xd = o_x + 3
    o_yt = o_xd + 3
    o_t0 = o_yt + m
    o_t = o_t0 + n
    return o_noise, o_x, o_xd, o_yt, o_t0, o_t, o_t + n


@njit(cache=True, inline="always")
def _begin(off, tau, u, head, queue, cmd, cfg, io, y):
    """The drives (``_drives``) and io's parts: returns (head, saturated, dt, nsub, qm, noise, x, xd, yt, tau0,
    taus)."""
    n = u.shape[0]
    o_noise, o_x, o_xd, o_yt, o_t0, o_t, _ = io_layout(n, y.shape[0])
    head, sat = _drives(off, tau, u, cfg[C_LIM], int(cfg[C_DELAY]), queue, head, cmd)
    return (head, sat, cfg[C_DT], int(cfg[C_NSUB]), io[0:n], io[o_noise:o_x], io[o_x:o_xd], io[o_xd:o_yt],
            io[o_yt:o_t0], io[o_t0:o_t], io[o_t:o_t + n])


@njit(cache=True, error_model="numpy", _nrt=False)
def delta_period(off, tau, u, seq, echo, flags, fault_flags, t, head, queue, cmd, p, e, y, cfg, io, ftab, tx, pay, K,
                 W, q, qd, xdd):
    """One period of a ``DeltaFamilyPlant`` and its STATE (module docstring): its ``step`` (the drives,
    ``delta_advance``, ``delta_outputs``), ``measure`` and ``true_state`` into the STATE [t, period,
    q_meas, truth] with seq, echo and flags (fault_flags if the plant fails). Returns (the plant's status,
    the drives' new head, whether u saturated)."""
    head, sat, dt, nsub, qm, noise, x, xd, yt, tau0, taus = _begin(off, tau, u, head, queue, cmd, cfg, io, y)
    st = delta_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, taus, W)
    if st == _PLANT_OK:
        st = delta_outputs(p, e, y, q, qd, xdd, K, W)
    quantize(q, cfg[C_QUANTUM], noise, qm)
    n = q.shape[0]
    so = int(cfg[C_SO])
    _plate(y, 0, so, 8 + n, x)
    _plate(y, 3, so, 8 + n, xd)
    _state(tx, pay, seq, echo, flags if st == _PLANT_OK else fault_flags, cfg[C_TRUTH] != 0.0, t, cfg[C_PERIOD], qm,
           q, qd, y[6:6 + n], u, x, xdd, y[6 + n], xd, True)
    return st, head, sat


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_delta_period(off, tau, u, seq, echo, flags, fault_flags, t, head, queue, cmd, pa, e, y, cfg, io, ftab, tx,
                         pay, K, R, W, q, qd, xdd):
    """``delta_period`` of an ``ElasticDeltaPlant`` (its kernels; the encoders on the motors, theta)."""
    head, sat, dt, nsub, qm, noise, x, xd, yt, tau0, taus = _begin(off, tau, u, head, queue, cmd, cfg, io, y)
    st = elastic_delta_advance(pa, e, y, cmd, ftab, dt, nsub, K, yt, tau0, taus, R, W)
    if st == _PLANT_OK:
        st = elastic_delta_outputs(pa, e, y, R, q, qd, xdd, K, W)
    n = q.shape[0]
    quantize(y[6:6 + n], cfg[C_QUANTUM], noise, qm)
    so = int(cfg[C_SO])
    _plate(y, 0, so, 8 + 3 * n, x)
    _plate(y, 3, so, 8 + 3 * n, xd)
    _state(tx, pay, seq, echo, flags if st == _PLANT_OK else fault_flags, cfg[C_TRUTH] != 0.0, t, cfg[C_PERIOD], qm,
           q, qd, y[6 + 2 * n:6 + 3 * n], u, x, xdd, y[6 + 3 * n], xd, True)
    return st, head, sat


@njit(cache=True, error_model="numpy")
def par2_period(off, tau, u, seq, echo, flags, fault_flags, t, head, queue, cmd, p, e, y, cfg, io, ftab, tx, pay, K,
                R, x, xdd, tq):
    """``delta_period`` of a ``Par2Plant`` (``par2_advance``, ``par2_driven_outputs``; its outputs allocate
    their Jacobians, hence no ``_nrt=False`` here)."""
    head, sat, dt, nsub, qm, noise, _, _, yt, tau0, taus = _begin(off, tau, u, head, queue, cmd, cfg, io, y)
    st = par2_advance(p, e, y, cmd, ftab, dt, nsub, K, yt, tau0, taus, R)
    if st == _PLANT_OK:
        st = par2_driven_outputs(p, e, y, x, xdd, tq)
    quantize(y[0:2], cfg[C_QUANTUM], noise, qm)
    _state(tx, pay, seq, echo, flags if st == _PLANT_OK else fault_flags, cfg[C_TRUTH] != 0.0, t, cfg[C_PERIOD], qm,
           y[0:2], y[2:4], y[4:6], u, x, xdd, y[6], x, False)
    return st, head, sat


@njit(cache=True, error_model="numpy", _nrt=False)
def elastic_par2_period(off, tau, u, seq, echo, flags, fault_flags, t, head, queue, cmd, pa, e, y, cfg, io, ftab, tx,
                        pay, K, R, J, Jd, x, xdd):
    """``delta_period`` of an ``ElasticPar2Plant`` (its kernels; the encoders on the motors, theta)."""
    head, sat, dt, nsub, qm, noise, _, _, yt, tau0, taus = _begin(off, tau, u, head, queue, cmd, cfg, io, y)
    st = elastic_par2_advance(pa, e, y, cmd, ftab, dt, nsub, K, yt, tau0, taus, R)
    if st == _PLANT_OK:
        st = elastic_par2_outputs(pa, e, y, x, xdd, K, R, J, Jd)
    quantize(y[4:6], cfg[C_QUANTUM], noise, qm)
    _state(tx, pay, seq, echo, flags if st == _PLANT_OK else fault_flags, cfg[C_TRUTH] != 0.0, t, cfg[C_PERIOD], qm,
           y[0:2], y[2:4], y[8:10], u, x, xdd, y[10], x, False)
    return st, head, sat


@njit(cache=True)
def phase_stats(arrivals, n, period, dev):
    """The phase tracking's statistics of the COMMANDs' arrivals (``TargetServer._retune_phase``):
    ``arrivals[:n]`` [s] after the period's start (in [0, period)), their circular mean [s] and the
    99th percentile [s] of their deviations from it (np.percentile's linear rule), sorting in
    ``dev`` (scratch, >= n). A compiled call: in Python (numpy on a list) it took 0.1-0.3 ms, three
    periods at 10 kHz without a STATE every 200 COMMANDs, which the stale-encoder check stopped on."""
    w = 2.0 * math.pi / period
    s = 0.0
    c = 0.0
    for i in range(n):
        s += math.sin(arrivals[i] * w)
        c += math.cos(arrivals[i] * w)
    mean = math.atan2(s / n, c / n) % (2.0 * math.pi)
    for i in range(n):
        dev[i] = ((arrivals[i] * w - mean + math.pi) % (2.0 * math.pi) - math.pi) / w
    d = dev[:n]
    d.sort()
    x = 0.99 * (n - 1)
    lo = int(math.floor(x))
    hi = min(lo + 1, n - 1)
    return mean / w, d[lo] + (x - lo) * (d[hi] - d[lo])
