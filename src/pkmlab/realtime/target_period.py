"""The virtual target's compiled period, from Python: ``CompiledPeriod`` (the plant's step and its STATE)
and ``Receiver`` (a datagram parsed on the receive buffer). The kernels: realtime/target_kernels.py.

``TargetServer`` uses them unless told not to (``compiled=False``): ``CompiledPeriod.build`` returns
None for a plant other than pkmlab's own four (``Par2Plant``, ``ElasticPar2Plant``, ``DeltaFamilyPlant``,
``ElasticDeltaPlant``; exactly these types), e.g. a ``FaultyPlant`` (injected faults) or a user's plant:
the server then keeps the Python path (``plant.step``, ``measure``, ``true_state``, ``encode_state``).
The plant's objects stay what the Python path leaves: its state vector, outputs and drives' queue are
updated in place by the kernels, its time, status and the drives' head and saturation set here.
"""

from __future__ import annotations

import struct
import sys

import numpy as np

from ..plant.delta_plant import DeltaFamilyPlant
from ..plant.elastic import ElasticDeltaPlant, ElasticPar2Plant
from ..plant.par2_plant import Par2Plant
from . import protocol as P
from . import target_kernels as TK

_parse, _seal = TK.parse, TK.seal
_TS = struct.Struct("<d")
_PAY_AT = P.HEADER_SIZE  # the payload's first byte: a multiple of 8, so a float64 view of it is aligned


def buffer() -> tuple[np.ndarray, np.ndarray]:
    """A datagram buffer (uint8, MAX_SIZE + 1: a longer datagram is seen as such) and the float64 view of
    its payload (from byte 24)."""
    b = np.zeros(P.MAX_SIZE + 1, np.uint8)
    return b, b[_PAY_AT:_PAY_AT + 8 * P.MAX_VALUES].view(np.float64)


class Receiver:
    """``protocol.decode`` on a preallocated buffer: ``rx`` (give it to ``recvfrom_into``), then
    ``parse(nbytes)`` -> the code; if OK the header's fields are ``h[0:6]`` (type, seq, echo, flags,
    n_joints, n_values, as Python ints: ``h`` is a memoryview of ``hdr``) and the payload is
    ``values[:n_values]`` (float64, a view on rx)."""

    def __init__(self):
        self.rx, self.values = buffer()
        self.hdr = np.zeros(6, np.int64)
        self.h = memoryview(self.hdr)  # its items as Python ints, without numpy scalars

    def parse(self, nbytes: int) -> int:
        return _parse(self.rx, nbytes, self.hdr, self.values)

    @property
    def timestamp(self) -> float:
        return _TS.unpack_from(self.rx, 12)[0]

    def message(self) -> P.Message:
        """The Message of the last OK parse (for tests: ``protocol.decode``'s, field by field)."""
        h = self.h
        return P.Message(h[0], h[1], h[2], self.timestamp, h[3], h[4], tuple(self.values[:h[5]].tolist()))


_KINDS = {DeltaFamilyPlant: "delta", ElasticDeltaPlant: "elastic_delta", Par2Plant: "par2",
          ElasticPar2Plant: "elastic_par2"}


class CompiledPeriod:
    """One period of a pkmlab plant and its STATE in one numba call (realtime/target_kernels.py).

    ``step(off, tau, u, seq, echo, flags, fault_flags)``: u = 0 if off else tau (N.m; u kept, the
    truth's u_target), ``plant.step(u)``, then the STATE ``protocol.encode_state`` would build of
    ``measure()`` and ``true_state()`` written into ``tx`` (flags, or fault_flags if the status is not
    OK; the TRUTH bits are set here as there); returns the plant's status. ``seal(ts)`` then writes
    the timestamp and the CRC; ``view`` is the datagram (a memoryview of tx, the STATE's length)."""

    @classmethod
    def build(cls, plant, period_s: float, truth: bool) -> "CompiledPeriod | None":
        """The compiled period of ``plant``, or None where the Python path stays (any other plant; a
        big-endian machine)."""
        if type(plant) not in _KINDS or sys.byteorder != "little":
            return None
        return cls(plant, period_s, truth)

    def __init__(self, plant, period_s: float, truth: bool):
        s = plant
        if getattr(plant, "_rigid", None) is not None:  # an elastic plant's rigid setting: its rigid plant inside
            s = plant._rigid
        self.plant = plant
        self.stepper = s
        self.kind = _KINDS[type(s)]
        self.elastic = self.kind.startswith("elastic")
        n = int(s.n_joints)
        self.n = n
        self.Ts = float(s.Ts)
        enc = s.encoder
        self.sigma = enc.noise_counts * enc.quantum
        self.noisy = enc.noise_counts > 0
        m = int(s.y.shape[0])
        self.io = np.zeros(4 * n + 6 + m)  # ``target_kernels.io_layout``: q_meas, noise, x, xd, RK4 scratch
        self.qm = self.io[0:n]
        self.noise = self.io[n:2 * n]
        self.tx, self.pay = buffer()
        self.tsv = self.tx[12:20].view(np.float64)  # the timestamp's bytes (not aligned: numpy and numba cope)
        d = 3 if self.kind.endswith("delta") else 2
        nv = 2 + n + ((4 * n + 2 * d + 1 + (d if d == 3 else 0)) if truth else 0)
        if nv > P.MAX_VALUES:
            raise ValueError(f"a STATE of {nv} values: more than a datagram holds ({P.MAX_VALUES})")
        self.end = P.HEADER_SIZE + 8 * nv
        self.view = memoryview(self.tx)[:self.end + P.CRC_SIZE]
        act = s.actuator
        cfg = np.zeros(TK.N_CFG)
        cfg[TK.C_LIM] = act.torque_limit
        cfg[TK.C_DELAY] = act.delay_samples
        cfg[TK.C_DT] = self.Ts / s.substeps  # the plant's own quotient (``step``)
        cfg[TK.C_NSUB] = s.substeps
        cfg[TK.C_QUANTUM] = enc.quantum
        cfg[TK.C_TRUTH] = 1.0 if truth else 0.0
        cfg[TK.C_PERIOD] = period_s
        cfg[TK.C_SO] = getattr(s, "_so", 0)
        common = (cfg, self.io, s.current_loop_table(), self.tx, self.pay)
        if self.kind == "delta":
            rest = (s._K, s._W, s._q, s._qd, s._xdd)
            self._kernel = TK.delta_period
        elif self.kind == "elastic_delta":
            rest = (s._K, s._R, s._W, s._q, s._qd, s._xdd)
            self._kernel = TK.elastic_delta_period
        elif self.kind == "par2":
            rest = (s._K, s._scratch[3], s._x, s._xdd, s._tq)
            self._kernel = TK.par2_period
        else:
            rest = (s._K, s._scratch[3], s._J, s._Jd, s._x, s._xdd)
            self._kernel = TK.elastic_par2_period
        self._static = common + rest

    def step(self, off: bool, tau, u, seq: int, echo: int, flags: int, fault_flags: int) -> int:
        s = self.stepper
        d = s.drives
        if self.elastic:  # the plant's own sum (``step``: t += Ts)
            t = s._t + self.Ts
            s._t = t
        else:
            t = s.t + self.Ts
            s.t = t
        if self.noisy:  # ``read_encoders``' draw, from the plant's generator
            self.noise[:] = s.rng.normal(0.0, self.sigma, self.n)
        st, head, sat = self._kernel(off, tau, u, seq, echo, flags, fault_flags, t, d._head, d._queue, d._cmd,
                                     s._pa if self.elastic else s._p, s._e, s.y, *self._static)
        d._head = head
        if sat:
            d.saturated = True
        if self.elastic:
            s._status = st
        else:
            s.status = st
        return st

    def seal(self, ts: float) -> None:
        """The timestamp ts [s] and the CRC, into the STATE ``step`` built."""
        _seal(self.tx, self.end, ts, self.tsv)
