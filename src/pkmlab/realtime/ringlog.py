"""A preallocated ring-buffer log for a real-time loop: nothing is allocated, nothing is written
to disk and nothing blocks while the loop runs.

Every column is a NumPy array allocated (and filled, so that its pages are resident and the
loop takes no page fault) before the loop starts: ``(capacity,)`` for a scalar column,
``(capacity, width)`` for a vector one. One row per control period. When the buffer is full,
``on_full`` decides: ``"drop"`` keeps the oldest rows and counts each newer one as dropped,
``"overwrite"`` keeps the newest rows and counts each overwritten one. The loop sizes it for the
whole run by default, so nothing is lost. ``to_log`` turns the rows into a
``pkmlab.simulation.closed_loop.Log`` after the run, so that pkmlab's metrics and run-folder
writer take a real-time run unchanged.
"""

from __future__ import annotations

import numpy as np

from ..simulation.closed_loop import RESULT_OK, Log
from ..validation import check_choice, check_int, fail

ON_FULL = ("drop", "overwrite")

# Bits of the "flags" column of a ControlLoop's log.
FLAG_STALE = 1
"""the period ran on a sample that was not fresh"""
FLAG_OVERRUN = 2
"""the period's work ended after the next period's ideal start"""
FLAG_STOP = 4
"""the supervisor's stop is latched (its stop law is the output from this period, or from the next
for a stop on overruns)"""
FLAG_HOLD = 8
"""a period of the hold after the stop's period"""


class RingLog:
    """Named, preallocated columns; one ``push`` per period (see the module docstring).

    ``columns``: name -> width (0: a scalar column) or (width, dtype). Float columns start as
    NaN, integer ones as 0.
    """

    def __init__(self, columns: dict, capacity: int, *, on_full: str = "drop"):
        check_int("RingLog", "capacity", capacity, 1)
        check_choice("RingLog", "on_full", on_full, ON_FULL)
        self.capacity = int(capacity)
        self.on_full = on_full
        self.arrays: dict[str, np.ndarray] = {}
        for name, spec in columns.items():
            width, dtype = spec if isinstance(spec, tuple) else (spec, np.float64)
            shape = (self.capacity,) if width == 0 else (self.capacity, int(width))
            fill = np.nan if np.issubdtype(np.dtype(dtype), np.floating) else 0
            self.arrays[name] = np.full(shape, fill, dtype=dtype)  # filled: pages touched now, not in the loop
        self._order = tuple(self.arrays.values())
        self.pushed = 0
        """rows offered (one per period)"""
        self.lost = 0
        """rows dropped (on_full="drop") or overwritten (on_full="overwrite")"""

    def claim(self) -> int:
        """The row index to write this period's values into, or -1 (full, dropping: nothing to
        write). Counts the row as pushed (and a loss if the buffer was full)."""
        i = self.pushed
        self.pushed = i + 1
        if i < self.capacity:
            return i
        self.lost += 1
        return -1 if self.on_full == "drop" else i % self.capacity

    def peek(self) -> int:
        """The row index the next ``claim`` will return (-1: it will drop), without claiming it."""
        i = self.pushed
        if i < self.capacity:
            return i
        return -1 if self.on_full == "drop" else i % self.capacity

    def push(self, *values) -> bool:
        """Write one row, the values in the columns' order (arrays are copied into the row,
        no allocation). Returns False when the row was dropped."""
        i = self.claim()
        if i < 0:
            return False
        for a, v in zip(self._order, values):
            a[i] = v
        return True

    def __len__(self) -> int:
        return min(self.pushed, self.capacity)

    def __getitem__(self, name: str) -> np.ndarray:
        """Column ``name``, its rows in chronological order (a copy once the buffer has wrapped)."""
        a = self.arrays[name]
        n = len(self)
        if self.pushed <= self.capacity or self.on_full == "drop":
            return a[:n]
        h = self.pushed % self.capacity  # the oldest row kept
        return np.concatenate([a[h:], a[:h]])

    # -- the ControlLoop's log ----------------------------------------------------------------

    @classmethod
    def for_loop(cls, n_joints: int, capacity: int, *, cartesian: bool, m: int, internals: dict[str, int] | None = None,
                 on_full: str = "drop") -> "RingLog":
        """The columns a ControlLoop writes: k (period index), t [s] (the period's time on the
        reference's grid), t_sample [s] (the sample's timestamp), seq, flags (FLAG_* bits),
        start [s] (the period's start after the loop's clock origin), exec [s]; q_meas [rad];
        the observer's estimate (qd_est [rad/s], or x_est [m] and xd_est [m/s] for a Cartesian
        estimator) and qd_sup [rad/s] (the joint velocity given to the supervisor); tau_cmd (the
        controller's) and tau_out (the supervisor's, what was written) [N.m]; the truth the
        hardware reports (q_true, qd_true, tau_applied, x_true, xd_true, xdd_true, work: NaN where
        it reports none); and the controller's ``signals()`` (``internals``: name -> size)."""
        n = int(n_joints)
        cols = {"k": (0, np.int64), "t": 0, "t_sample": 0, "seq": (0, np.int64), "flags": (0, np.int64),
                "start": 0, "exec": 0, "q_meas": n}
        if cartesian:
            cols.update(x_est=m, xd_est=m)
        else:
            cols["qd_est"] = n
        cols.update(qd_sup=n, tau_cmd=n, tau_out=n, q_true=n, qd_true=n, tau_applied=n, x_true=m, xd_true=m,
                    xdd_true=m, work=0)
        for name, size in (internals or {}).items():
            if name in cols:
                raise fail("RingLog.for_loop", "internals", f"signal names other than the loop's own ({name!r})",
                           name)
            cols[name] = int(size)
        log = cls(cols, capacity, on_full=on_full)
        log.cartesian = bool(cartesian)
        log.internal_names = tuple(internals or ())
        return log

    def to_log(self, reference, *, result: str = RESULT_OK, saturated: bool = False) -> Log:
        """The rows as a closed-loop ``Log`` (one row per period kept; n_steps = the rows): the
        references are those of each row's period k on ``reference`` (its last sample for the
        periods of a hold past its end); the truth NaN where the hardware gave none (xd_true None
        when it never gave one). The controller's signals and the loop's own columns go into
        ``internals``: tau_out, qd_sup, exec_time [s], start [s], t_sample [s], seq, flags."""
        n = len(self)
        g = self.__getitem__
        kk = np.minimum(g("k"), len(reference) - 1)
        xd_true = g("xd_true")
        log = Log(
            t=g("t").copy(), q_ref=reference.q[kk], qd_ref=reference.qd[kk], x_ref=reference.x[kk],
            xdd_ref=reference.xdd[kk], xd_ref=reference.xd[kk], q_meas=g("q_meas").copy(), q_true=g("q_true").copy(),
            qd_true=g("qd_true").copy(), tau_cmd=g("tau_cmd").copy(), tau_applied=g("tau_applied").copy(),
            x_true=g("x_true").copy(), xdd_true=g("xdd_true").copy(), work=g("work").copy(),
            xd_true=xd_true.copy() if np.any(np.isfinite(xd_true)) else None,
        )
        if self.cartesian:
            log.x_est, log.xd_est = g("x_est").copy(), g("xd_est").copy()
        else:
            log.qd_est = g("qd_est").copy()
        col = lambda a: (a[:, None] if a.ndim == 1 else a).astype(float)  # noqa: E731 - internals: (N, size) floats
        log.internals = {name: col(g(name)) for name in self.internal_names}
        log.internals.update(tau_out=col(g("tau_out")), qd_sup=col(g("qd_sup")), exec_time=col(g("exec")),
                             start=col(g("start")), t_sample=col(g("t_sample")), seq=col(g("seq")),
                             flags=col(g("flags")))
        log.n_steps = n
        log.result = result
        log.saturated = bool(saturated)
        return log
