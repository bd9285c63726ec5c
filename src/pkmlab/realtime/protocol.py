"""The virtual target's UDP protocol: one datagram per message, little-endian, CRC-checked.

Every message is a 24-byte header, ``n_values`` float64s of payload, and a CRC32:

====== ====== ============ =====================================================================
offset size   field        meaning
====== ====== ============ =====================================================================
0      2      magic        ``b"PK"`` (0x50 0x4B)
2      1      version      protocol version, 1
3      1      type         1 HELLO, 2 STATE, 3 COMMAND, 4 ESTOP, 5 BYE
4      4      seq          u32, the sender's sequence number: +1 per message sent (any type),
                           the first message of a session is 1; compared modulo 2^32
8      4      echo         u32, the seq of the newest valid message received from the peer
                           (0: none yet): latency and "computed from an old sample"
12     8      timestamp    f64 [s], the sender's ``time.monotonic()`` when it sent the message
20     2      flags        u16, per type (below)
22     1      n_joints     u8, the robot's number of joints (0 where the type has none)
23     1      n_values     u8, the number of float64s in the payload
24     8 n    payload      n_values float64, per type (below)
24+8n  4      crc          u32, ``zlib.crc32`` of bytes [0, 24 + 8 n)
====== ====== ============ =====================================================================

A datagram is 28 + 8 ``n_values`` bytes; anything else is malformed.

Payloads (n = n_joints, d = the plate's dimension: 2 five-bar, 3 Delta family):

========= ============================================================================= ==========
type      payload                                                                       n_values
========= ============================================================================= ==========
HELLO     none (controller -> target: starts a session)                                 0
STATE     t [s] (the plant's time since the session's start), period [s] (the target's  2 + n
          control period), q (n) [rad] (the encoder angles);                            (+ 4 n +
          then, if flag TRUTH: q_true (n), qd_true (n), tau_applied (n) (the motors'    2 d + 1)
          true torque), u_target (n) (what the target gave the drives this period),     (+ d)
          x_true (d), xdd_true (d), work [J]; then, if flag TRUTH_XD: xd_true (d)
COMMAND   tau (n) [N.m] (controller -> target)                                          n
ESTOP     none (controller -> target: zero torque, latched for the session)             0
BYE       none (either way: the session ends; flags = reason | plant status << 8)       0
========= ============================================================================= ==========

Flags: STATE -- ``TRUTH`` 1, ``TRUTH_XD`` 2, ``RUNNING`` 4 (the plant is being stepped: a COMMAND
was received in this session), ``WATCHDOG`` 8 (the target's watchdog expired: it applies no
torque), ``ESTOPPED`` 16 (the target received an e-stop: it applies no torque), ``PLANT_FAULT`` 32
(the plant's status is not OK: the last STATE before the target's BYE). COMMAND -- ``ESTOP`` 1 (the
same as an ESTOP message). BYE -- the low byte is the reason (``BYE_DONE`` 0: the controller is done;
``BYE_SHUTDOWN`` 1: the target is stopping; ``BYE_PLANT_FAULT`` 2: the plant left its workspace,
met a singularity or became non-finite, whose status code is the high byte).

The truth block is the simulation's true state, sent for the run's log and metrics only: the
observers, controllers and supervisor never see it (``UdpHardware`` puts it in ``Sample.truth``,
which the control loop only logs). A real robot sends no truth block.

``decode`` never raises on bytes from the network: it returns a code (``OK``, or why the datagram
is rejected), checked in this order: ``TRUNCATED`` (shorter than a header and a CRC, or than its
``n_values`` say), ``BAD_MAGIC``, ``BAD_VERSION``, ``BAD_LENGTH`` (longer than its ``n_values``
say), ``BAD_CRC``, ``BAD_TYPE``, ``BAD_PAYLOAD`` (``n_values`` or ``flags`` do not fit the type
and ``n_joints``, or a STATE's period is not > 0), ``NONFINITE`` (a non-finite timestamp, time,
period, angle or torque; the truth block may hold NaN). ``LinkStats.receive`` counts them, and
the sequence numbers of the valid ones (``LinkStats.sequence``): a duplicated, replayed, reordered
or too old message is rejected and counted, and the numbers skipped are counted as missing.
"""

from __future__ import annotations

import math
import struct
import zlib

import numpy as np

MAGIC = b"PK"
VERSION = 1

HELLO = 1
STATE = 2
COMMAND = 3
ESTOP = 4
BYE = 5
TYPE_NAMES = {HELLO: "HELLO", STATE: "STATE", COMMAND: "COMMAND", ESTOP: "ESTOP", BYE: "BYE"}

# STATE flags
TRUTH = 1
TRUTH_XD = 2
RUNNING = 4
WATCHDOG = 8
ESTOPPED = 16
PLANT_FAULT = 32
_STATE_FLAGS = TRUTH | TRUTH_XD | RUNNING | WATCHDOG | ESTOPPED | PLANT_FAULT
# COMMAND flags
F_ESTOP = 1
# BYE reasons (low byte of the flags)
BYE_DONE = 0
BYE_SHUTDOWN = 1
BYE_PLANT_FAULT = 2
BYE_REASONS = {BYE_DONE: "the controller is done", BYE_SHUTDOWN: "the target is stopping",
               BYE_PLANT_FAULT: "the plant's status is not ok"}

# decode result codes
OK = 0
TRUNCATED = 1
BAD_MAGIC = 2
BAD_VERSION = 3
BAD_LENGTH = 4
BAD_CRC = 5
BAD_TYPE = 6
BAD_PAYLOAD = 7
NONFINITE = 8
CODE_NAMES = {OK: "ok", TRUNCATED: "truncated", BAD_MAGIC: "bad_magic", BAD_VERSION: "bad_version",
              BAD_LENGTH: "bad_length", BAD_CRC: "bad_crc", BAD_TYPE: "bad_type", BAD_PAYLOAD: "bad_payload",
              NONFINITE: "nonfinite"}

HEADER = struct.Struct("<2sBBIIdHBB")
HEADER_SIZE = HEADER.size  # 24
CRC = struct.Struct("<I")
CRC_SIZE = CRC.size
MIN_SIZE = HEADER_SIZE + CRC_SIZE  # 28
MAX_VALUES = 255
MAX_SIZE = MIN_SIZE + 8 * MAX_VALUES
SEQ_MOD = 1 << 32



_PAYLOAD = [struct.Struct(f"<{k}d") for k in range(MAX_VALUES + 1)]
_PACK = [struct.Struct(f"<2sBBIIdHBB{k}d") for k in range(MAX_VALUES + 1)]


class Message:
    """A decoded, valid message; ``values`` is the payload as a tuple of floats."""

    __slots__ = ("type", "seq", "echo", "timestamp", "flags", "n_joints", "values")

    def __init__(self, type_: int, seq: int, echo: int, timestamp: float, flags: int, n_joints: int, values: tuple):
        self.type = type_
        self.seq = seq
        self.echo = echo
        self.timestamp = timestamp
        self.flags = flags
        self.n_joints = n_joints
        self.values = values

    def __repr__(self) -> str:
        return (f"Message({TYPE_NAMES.get(self.type, self.type)}, seq={self.seq}, echo={self.echo}, "
                f"timestamp={self.timestamp!r}, flags={self.flags:#x}, n_joints={self.n_joints}, values={self.values})")

    # -- STATE
    @property
    def t(self) -> float:
        """STATE: the plant's time [s]."""
        return self.values[0]

    @property
    def period(self) -> float:
        """STATE: the target's control period [s]."""
        return self.values[1]

    @property
    def q(self) -> np.ndarray:
        """STATE: the encoder angles [rad] (a new array)."""
        return np.array(self.values[2:2 + self.n_joints])

    def truth(self) -> dict | None:
        """STATE: the truth block as new arrays, keys q, qd, tau, u, x, xdd (arrays), work and t
        (floats) and xd where sent; None without one."""
        if self.type != STATE or not self.flags & TRUTH:
            return None
        n, v = self.n_joints, self.values
        d = _state_dim(n, len(v), self.flags)
        o = 2 + n
        arr = np.array(v[o:])
        out = {"t": v[0], "q": arr[0:n], "qd": arr[n:2 * n], "tau": arr[2 * n:3 * n], "u": arr[3 * n:4 * n],
               "x": arr[4 * n:4 * n + d], "xdd": arr[4 * n + d:4 * n + 2 * d], "work": v[o + 4 * n + 2 * d]}
        if self.flags & TRUTH_XD:
            out["xd"] = arr[4 * n + 2 * d + 1:4 * n + 3 * d + 1]
        return out

    # -- COMMAND
    @property
    def tau(self) -> np.ndarray:
        """COMMAND: the torques [N.m] (a new array)."""
        return np.array(self.values[:self.n_joints])

    @property
    def estop(self) -> bool:
        return self.type == ESTOP or (self.type == COMMAND and bool(self.flags & F_ESTOP))

    # -- BYE
    @property
    def reason(self) -> int:
        return self.flags & 0xFF

    @property
    def plant_status(self) -> int:
        return self.flags >> 8


def _state_dim(n: int, nv: int, flags: int) -> int:
    """The plate dimension d of a STATE with the truth block (-1 if n_values does not fit)."""
    rest = nv - 2 - n - 4 * n - 1
    k = 3 if flags & TRUTH_XD else 2
    if rest <= 0 or rest % k:
        return -1
    return rest // k


_ndarray = np.ndarray


def _floats(a) -> list:
    if type(a) is _ndarray:
        return a.tolist() if a.ndim == 1 else a.ravel().tolist()
    if isinstance(a, (int, float)):
        return [float(a)]
    return [float(x) for x in a]


# -- encoding ---------------------------------------------------------------------------------------

def encode(type_: int, seq: int, echo: int, timestamp: float, flags: int = 0, n_joints: int = 0,
           values=()) -> bytes:
    """One datagram (no check of the payload's meaning: the ``encode_*`` helpers build valid ones;
    tests use this one to build invalid ones). ``values``: floats (a list or an array)."""
    vals = _floats(values)
    nv = len(vals)
    if nv > MAX_VALUES:
        raise ValueError(f"a message holds at most {MAX_VALUES} values, got {nv}")
    body = _PACK[nv].pack(MAGIC, VERSION, type_, seq % SEQ_MOD, echo % SEQ_MOD, float(timestamp), flags & 0xFFFF,
                          n_joints & 0xFF, nv, *vals)
    return body + CRC.pack(zlib.crc32(body))


def encode_hello(seq: int, echo: int, timestamp: float, n_joints: int = 0) -> bytes:
    return encode(HELLO, seq, echo, timestamp, 0, n_joints)


def encode_state(seq: int, echo: int, timestamp: float, t: float, period: float, q, truth: dict | None = None,
                 flags: int = 0) -> bytes:
    """STATE; ``truth`` a dict with q, qd, tau, u, x, xdd, work (and xd: TRUTH_XD) or None."""
    qs = _floats(q)
    vals = [float(t), float(period)] + qs
    flags &= ~(TRUTH | TRUTH_XD)
    if truth is not None:
        flags |= TRUTH
        for k in ("q", "qd", "tau", "u", "x", "xdd"):
            vals += _floats(truth[k])
        vals.append(float(truth["work"]))
        if truth.get("xd") is not None:
            flags |= TRUTH_XD
            vals += _floats(truth["xd"])
    return encode(STATE, seq, echo, timestamp, flags, len(qs), vals)


def encode_command(seq: int, echo: int, timestamp: float, tau, estop: bool = False) -> bytes:
    vals = _floats(tau)
    return encode(COMMAND, seq, echo, timestamp, F_ESTOP if estop else 0, len(vals), vals)


def encode_estop(seq: int, echo: int, timestamp: float, n_joints: int = 0) -> bytes:
    return encode(ESTOP, seq, echo, timestamp, 0, n_joints)


def encode_bye(seq: int, echo: int, timestamp: float, reason: int = BYE_DONE, plant_status: int = 0) -> bytes:
    return encode(BYE, seq, echo, timestamp, (reason & 0xFF) | ((plant_status & 0xFF) << 8))


# -- decoding ---------------------------------------------------------------------------------------

def decode(data) -> tuple[int, Message | None]:
    """(code, message): (OK, the message) or (a rejection code, None). Never raises on any bytes
    (``data``: bytes, bytearray or a memoryview of one)."""
    try:
        return _decode(data)
    except Exception:  # pragma: no cover - every path is checked; a bug must not kill a server
        return BAD_PAYLOAD, None


_isfinite = math.isfinite


def _decode(data) -> tuple[int, Message | None]:
    size = len(data)
    if size < MIN_SIZE:
        return TRUNCATED, None
    magic, version, type_, seq, echo, ts, flags, n, nv = HEADER.unpack_from(data, 0)
    if magic != MAGIC:
        return BAD_MAGIC, None
    if version != VERSION:
        return BAD_VERSION, None
    expected = MIN_SIZE + 8 * nv
    if size < expected:
        return TRUNCATED, None
    if size > expected:
        return BAD_LENGTH, None
    end = HEADER_SIZE + 8 * nv
    if zlib.crc32(data[:end]) != CRC.unpack_from(data, end)[0]:
        return BAD_CRC, None
    if type_ not in TYPE_NAMES:
        return BAD_TYPE, None
    values = _PAYLOAD[nv].unpack_from(data, HEADER_SIZE)
    if type_ == STATE:
        if n == 0 or flags & ~_STATE_FLAGS:
            return BAD_PAYLOAD, None
        if flags & TRUTH:
            if _state_dim(n, nv, flags) < 1:
                return BAD_PAYLOAD, None
        elif nv != 2 + n or flags & TRUTH_XD:
            return BAD_PAYLOAD, None
        checked = values[:2 + n]
        if not values[1] > 0.0 and _isfinite(values[1]):
            return BAD_PAYLOAD, None
    elif type_ == COMMAND:
        if n == 0 or nv != n or flags & ~F_ESTOP:
            return BAD_PAYLOAD, None
        checked = values
    elif type_ == BYE:
        if nv != 0 or (flags & 0xFF) not in BYE_REASONS:
            return BAD_PAYLOAD, None
        checked = ()
    else:  # HELLO, ESTOP
        if nv != 0 or flags:
            return BAD_PAYLOAD, None
        checked = ()
    if not _isfinite(ts) or not all(map(_isfinite, checked)):
        return NONFINITE, None
    return OK, Message(type_, seq, echo, ts, flags, n, values)


# -- counting ---------------------------------------------------------------------------------------

WINDOW = 64
"""Sequence numbers within this many of the newest one are remembered: an older one that was
already received is a duplicate, one not yet received arrives reordered; older still: too old."""

_SEQ_NEW = "new"
SEQ_DUPLICATE = "duplicate"
SEQ_REORDERED = "reordered"
SEQ_TOO_OLD = "too_old"


class LinkStats:
    """What one end of the link received and sent.

    Counters: ``received`` (datagrams), ``valid`` (decoded OK), ``malformed`` (per rejection code
    name), ``foreign`` (valid, from an address other than the peer's), ``accepted`` (valid and newer
    than every earlier one: the only ones acted upon), ``duplicate`` / ``reordered`` / ``too_old``
    (valid but not newer: rejected; see ``WINDOW``), ``missing`` (sequence numbers skipped over: lost,
    or still to come reordered), ``sent``, ``send_errors``; and, set by the end that uses them,
    ``late`` (an accepted message that answers an older one than expected, see ``UdpHardware`` and
    ``TargetServer``), ``stale_reads``, ``watchdog_expiries``, ``latency`` statistics.
    """

    def __init__(self, latency_capacity: int = 1 << 18):
        self.received = 0
        self.valid = 0
        self.malformed: dict[str, int] = {}
        self.foreign = 0
        self.accepted = 0
        self.duplicate = 0
        self.reordered = 0
        self.too_old = 0
        self.missing = 0
        self.late = 0
        self.stale_reads = 0
        self.watchdog_expiries = 0
        self.sent = 0
        self.send_errors = 0
        self.last_seq: int | None = None
        self._window = 0  # bit i: last_seq - i was received
        self._lat = np.empty(max(int(latency_capacity), 1))
        self._n_lat = 0
        self._lat_max = 0.0

    def reset_sequence(self) -> None:
        """Forget the peer's sequence numbers (a new session starts over at 1)."""
        self.last_seq = None
        self._window = 0

    def count_malformed(self, code: int) -> None:
        name = CODE_NAMES.get(code, f"code_{code}")
        self.malformed[name] = self.malformed.get(name, 0) + 1

    def sequence(self, seq: int) -> str:
        """Classify a valid message's sequence number and count it: "new" (accept it; the numbers
        skipped since the newest are counted missing) or "duplicate", "reordered", "too_old" (drop it)."""
        last = self.last_seq
        if last is None:
            self.last_seq, self._window = seq, 1
            self.accepted += 1
            return _SEQ_NEW
        diff = (seq - last) % SEQ_MOD
        if diff == 0:
            self.duplicate += 1
            return SEQ_DUPLICATE
        if diff < SEQ_MOD // 2:  # newer
            self.missing += diff - 1
            self._window = ((self._window << diff) | 1) & ((1 << WINDOW) - 1) if diff < WINDOW else 1
            self.last_seq = seq
            self.accepted += 1
            return _SEQ_NEW
        back = SEQ_MOD - diff  # how far behind the newest
        if back >= WINDOW:
            self.too_old += 1
            return SEQ_TOO_OLD
        bit = 1 << back
        if self._window & bit:
            self.duplicate += 1
            return SEQ_DUPLICATE
        self._window |= bit
        self.reordered += 1
        return SEQ_REORDERED

    def receive(self, data) -> Message | None:
        """Count one datagram; the message if it is valid and new (None otherwise: counted why)."""
        self.received += 1
        code, msg = decode(data)
        if code != OK:
            self.count_malformed(code)
            return None
        self.valid += 1
        if self.sequence(msg.seq) != _SEQ_NEW:
            return None
        return msg

    def add_latency(self, seconds: float) -> None:
        i = self._n_lat % self._lat.shape[0]
        self._lat[i] = seconds
        self._n_lat += 1
        if seconds > self._lat_max:
            self._lat_max = seconds

    @property
    def rejected(self) -> int:
        """Every datagram received and not acted upon (malformed, foreign, old)."""
        return self.received - self.accepted

    def to_dict(self) -> dict:
        d = {
            "received": self.received, "valid": self.valid, "accepted": self.accepted,
            "malformed": dict(sorted(self.malformed.items())), "malformed_total": sum(self.malformed.values()),
            "foreign": self.foreign, "duplicate": self.duplicate, "reordered": self.reordered,
            "too_old": self.too_old, "missing": self.missing, "late": self.late, "stale_reads": self.stale_reads,
            "watchdog_expiries": self.watchdog_expiries, "sent": self.sent, "send_errors": self.send_errors,
        }
        n = min(self._n_lat, self._lat.shape[0])
        if n:
            lat = self._lat[:n] * 1e6
            d["latency_us"] = {"count": int(self._n_lat), "min": float(lat.min()),
                               "p50": float(np.percentile(lat, 50)), "p99": float(np.percentile(lat, 99)),
                               "max": float(self._lat_max * 1e6),
                               "definition": "a COMMAND's send to the read that first finds a STATE answering "
                                             "it (about one period when the link keeps up: the answer waits in the "
                                             "socket for the next period's read)"}
        return d
