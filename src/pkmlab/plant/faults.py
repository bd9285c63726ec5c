"""Faults injected into a simulated plant at given times: encoder spikes, lost encoders and noise
bursts, a drive that delivers part of its torque (or none), a payload dropped or picked up
mid-run, and delay spikes on the commands.

``FaultyPlant(inner, faults, seed)`` wraps any plant (the ``Plant`` protocol) and applies the
faults at the plant's time. The timing is on the control grid: a fault is active in period k
(t_k = k Ts, the period [t_k, t_k + Ts)) when start_s <= t_k < end_s (to a round-off of 1e-6
periods). A fault that holds no t_k (shorter than a period and off the grid, e.g. 0.04005 ..
0.0401 s at Ts = 0.5 ms) is active in the one period that contains its start (t_k <= start_s <
t_k + Ts): it acts in a period it overlaps, never in none (it would be lost) and never in the next
one (after it has ended). What each kind does:

- encoder faults (``encoder_spike``, ``encoder_stale``, ``encoder_noise``) change what
  ``measure()`` returns in the active periods, on top of the inner plant's own reading (its
  quantisation and noise included): a spike adds ``value`` [rad]; a lost encoder returns the
  joint's last reading before the fault (the one of the previous period; the reading at reset
  if the fault starts there), bit for bit, so that the supervisor's ``==`` test sees it; a noise
  burst adds Gaussian noise of standard deviation ``value`` [rad], drawn from ``seed``. Stale
  first, then spikes and noise, when several overlap.
- actuator faults (``actuator_gain``, ``delay_spike``) change the command the inner plant
  receives, so that the motor torque is affected over the active periods themselves: the inner
  plant's drives apply a command ``d`` = ``actuator.delay_samples`` periods after receiving it,
  so the command given in period k is changed when period k + d is active. ``actuator_gain``:
  the drive delivers ``value`` x its (clipped) torque; ``delay_spike``: the motor receives the
  command of ``value`` periods before the one it would have, the command after reset being the
  holding torque the drives start with.
- ``payload``: the true robot's payload becomes ``value`` [kg] (``inner.set_payload``) for the
  period starting at the first t_k >= start_s (before ``reset`` if start_s = 0, so the drives
  then start holding the new payload).

Several faults at once: faults of different kinds compose in the order above (a stale reading, then
spikes and noise added to it; the delayed command, then the drive's gain). Two faults of the same
kind active in the same period on a common joint (-1 meets every joint), or two payload changes in
the same period, are refused (``check_overlaps``): their composition would be a guess (add two
spikes? multiply two gains? which of two frozen readings?), and a scenario that means the sum says
so with one fault of the summed value.

``inner.true_state()`` stays the truth (the applied torques, the true angles). ``events`` lists
what actually happened in the run, in order: {"time_s", "fault", "joint", "what": "started" |
"ended", "value"} (an event of an actuator fault is recorded once the period it names has been
simulated). ``reset`` restores the inner plant's payload to the one it had when wrapped.

Compiled: a FaultyPlant around one of pkmlab's own plants (Par2Plant, ElasticPar2Plant,
DeltaFamilyPlant, ElasticDeltaPlant) runs in that plant's compiled loop (``simulation/dispatch.py``),
bit for bit the Python loop's run (tests/test_faults_compiled.py; the Delta family's from the same
start: ``simulate`` starts it from q_ref's FK, ``simulate_delta`` from x_ref, equal to roundoff).
``pack`` gives the loop the faults as arrays (``PackedFaults``: kind code, grid window, joint, value;
the noise bursts' draws made in advance from ``seed`` in the order ``measure`` makes them; each
mid-run payload as the plant's packed vectors with that payload, swapped in by the loop at its
period), the loop applies them where the methods above do (plant/fault_kernels.py), and
``finish_compiled`` writes ``events`` (and the wrapper's state) as the Python loop's run would have
left them. Around any other plant the run takes the Python loop
``pkmlab.simulation.closed_loop.simulate``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from ..validation import Found, check_choice, check_in_range, check_int, check_nonnegative, fail, fmt, is_number

FAULT_KINDS = ("encoder_spike", "encoder_stale", "encoder_noise", "actuator_gain", "payload", "delay_spike")
ENCODER_FAULTS = ("encoder_spike", "encoder_stale", "encoder_noise")
ACTUATOR_FAULTS = ("actuator_gain", "delay_spike")
MAX_DELAY_SPIKE = 64
"""[control periods] the longest delay spike."""
_GRID_TOL = 1e-6
"""[periods] round-off allowed when a fault's time is put on the control grid."""
FAULT_CODES = {k: i for i, k in enumerate(FAULT_KINDS)}
"""The kinds' codes in ``PackedFaults.ints`` (their index in FAULT_KINDS; plant/fault_kernels.py)."""
NO_END = 2 ** 62
"""[periods] the end period of a packed fault that has none."""


_VALUE_OF = {"encoder_spike": "the angle added to the reading [rad]",
             "encoder_noise": "the noise's standard deviation [rad]",
             "actuator_gain": "the fraction of the torque the drive delivers, 0 .. 1",
             "payload": "the payload from start_s on [kg], 0 for a drop",
             "delay_spike": f"the extra delay in control periods, 1 .. {MAX_DELAY_SPIKE}"}


@dataclass(frozen=True)
class FaultParams:
    """One fault: what (``kind``), when (``start_s`` <= t < ``end_s`` [s]), where (``joint``,
    0-based; -1 = every joint) and how much (``value``, in the kind's unit).

    kind:
      - "encoder_spike": adds ``value`` [rad] (finite) to the joint's reading while active;
      - "encoder_stale": the joint's reading frozen at its last value (a lost encoder); value unused (0);
      - "encoder_noise": adds Gaussian noise of standard deviation ``value`` [rad] (>= 0);
      - "actuator_gain": the drive delivers ``value`` x its torque, 0 <= value <= 1 (0 = lost drive);
      - "payload": the plate's payload becomes ``value`` [kg] (>= 0) at start_s: a drop (0) or a
        pick (> 0); it has no end (end_s stays inf) and no joint (-1);
      - "delay_spike": the commands reach the motors ``value`` extra control periods late, an
        integer 1..64; no joint (-1).
    """

    kind: str
    start_s: float
    end_s: float = math.inf
    joint: int = -1
    value: float | None = None
    """required, in the kind's unit, except for "encoder_stale" (none, or 0): a fault without its
    amount would otherwise be a silent 0 (no spike, a lost drive, a dropped payload)."""

    def __post_init__(self):
        """kind one of FAULT_KINDS; start_s finite >= 0; end_s > start_s (inf = until the end); joint
        an integer >= -1; value per kind (see the class). Raises ConfigError naming the field."""
        check_choice(self, "kind", self.kind, FAULT_KINDS)
        check_nonnegative(self, "start_s", self.start_s, "s")
        if not (is_number(self.end_s) and not math.isnan(self.end_s) and self.end_s > self.start_s):
            raise fail(self, "end_s", f"a time > start_s = {fmt(self.start_s)} s, or inf (until the end)", self.end_s)
        k = self.kind
        if k in ("payload", "delay_spike"):
            if self.joint != -1 or not is_number(self.joint):
                raise fail(self, "joint", f"-1 (a {k} fault has no joint)", self.joint)
        elif not (isinstance(self.joint, numbers.Integral) and not isinstance(self.joint, (bool, np.bool_))
                  and self.joint >= -1):
            raise fail(self, "joint", "an integer joint index >= 0 (0-based), or -1 (every joint)", self.joint)
        v = self.value
        if v is None:
            if k != "encoder_stale":
                an = "an" if k[0] in "aeiou" else "a"
                raise fail(self, "value", f"a value for {an} {k} fault ({_VALUE_OF[k]})", Found("nothing"))
            v = 0.0
            object.__setattr__(self, "value", v)
        if k == "encoder_spike":
            if not (is_number(v) and math.isfinite(v)):
                raise fail(self, "value", "a finite angle [rad] added to the reading", v)
        elif k == "encoder_stale":
            if not (is_number(v) and v == 0):
                raise fail(self, "value", "0 (a lost encoder has no value)", v)
        elif k == "encoder_noise":
            check_nonnegative(self, "value", v, "rad (standard deviation)")
        elif k == "actuator_gain":
            check_in_range(self, "value", v, 0.0, 1.0, "(fraction of the torque delivered)")
        elif k == "payload":
            check_nonnegative(self, "value", v, "kg (the payload from start_s on)")
            if self.end_s != math.inf:
                raise fail(self, "end_s", "inf (a payload change has no end: add another payload fault to "
                           "change it back)", self.end_s)
        else:  # delay_spike
            integral = isinstance(v, numbers.Integral) or (is_number(v) and math.isfinite(v) and float(v).is_integer())
            if not (is_number(v) and integral and 1 <= v <= MAX_DELAY_SPIKE):
                raise fail(self, "value", f"an integer in [1, {MAX_DELAY_SPIKE}] (extra control periods of delay)", v)
            object.__setattr__(self, "value", int(v))

    @classmethod
    def from_dict(cls, d: Mapping) -> "FaultParams":
        """A fault from a mapping of its fields (unknown keys are a ConfigError naming them)."""
        unknown = sorted(set(d) - {"kind", "start_s", "end_s", "joint", "value"})
        if unknown:
            raise fail("FaultParams", unknown[0], "one of the fields kind, start_s, end_s, joint, value", unknown[0])
        if "kind" not in d or "start_s" not in d:
            missing = "kind" if "kind" not in d else "start_s"
            raise fail("FaultParams", missing, "a value (kind and start_s are required)", Found("nothing"))
        return cls(**d)


def as_faults(faults) -> tuple[FaultParams, ...]:
    """FaultParams or mappings of their fields, as a tuple of FaultParams."""
    if faults is None:
        return ()
    if isinstance(faults, (FaultParams, Mapping)) or not isinstance(faults, Sequence) or isinstance(faults, str):
        raise fail("FaultyPlant", "faults", "a list of FaultParams (or of mappings of their fields)", faults)
    out = []
    for f in faults:
        if isinstance(f, FaultParams):
            out.append(f)
        elif isinstance(f, Mapping):
            out.append(FaultParams.from_dict(f))
        else:
            raise fail("FaultyPlant", "faults", "a list of FaultParams (or of mappings of their fields)", f)
    return tuple(out)


def grid_window(p: FaultParams, Ts: float) -> tuple[int, int | None]:
    """(k0, k1): the periods k0 <= k < k1 (k1 None: no end) where fault ``p`` is active on the grid
    t_k = k Ts [s]: those with start_s <= t_k < end_s, or, when there is none (a fault shorter than a
    period, off the grid), the period that contains start_s (see the module's docstring)."""
    k0 = math.ceil(p.start_s / Ts - _GRID_TOL)
    if p.end_s == math.inf:
        return k0, None
    k1 = math.ceil(p.end_s / Ts - _GRID_TOL)
    if k1 <= k0:  # no t_k inside [start_s, end_s): the period it overlaps, [t_k, t_k + Ts) holding start_s
        k0 = math.floor(p.start_s / Ts + _GRID_TOL)
        k1 = k0 + 1
    return k0, k1


def overlap(faults, Ts: float) -> tuple[int, int] | None:
    """(i, j), i < j, the first two faults of ``faults`` that may not be active together (module
    docstring: the same kind in a common period on a common joint; two payload changes in the same
    period), or None."""
    wins = [grid_window(f, Ts) for f in faults]
    for j, b in enumerate(faults):
        for i in range(j):
            a = faults[i]
            if a.kind != b.kind:
                continue
            (a0, a1), (b0, b1) = wins[i], wins[j]
            if a.kind == "payload":
                clash = a0 == b0
            else:
                clash = (a1 is None or b0 < a1) and (b1 is None or a0 < b1) and (
                    a.joint == -1 or b.joint == -1 or a.joint == b.joint)
            if clash:
                return i, j
    return None


def overlap_text(a: FaultParams, b: FaultParams, Ts: float, label_a: str) -> tuple[str, str]:
    """(expected, found) of the refusal of fault ``b`` overlapping ``a`` (named ``label_a``)."""
    def span(f):
        k0, k1 = grid_window(f, Ts)
        end = " on" if k1 is None else f" to {k1 * Ts:.6g} s"
        where = "" if f.kind in ("payload", "delay_spike") else (" on every joint" if f.joint == -1 else f" on joint {f.joint}")
        return f"{f.kind}{where}, active from {k0 * Ts:.6g} s{end}"

    what = "in the same period" if a.kind == "payload" else "at a time on a common joint"
    return (f"one {a.kind} fault at a time (two of a kind {what} compose ambiguously: spikes would add, gains "
            f"multiply, frozen readings clash, payloads overwrite), but it overlaps {label_a}: {span(a)}",
            Found(span(b)))


def check_overlaps(faults, Ts: float, owner="FaultyPlant") -> None:
    """ConfigError if two of ``faults`` overlap (``overlap``), naming both."""
    pair = overlap(faults, Ts)
    if pair is not None:
        i, j = pair
        expected, found = overlap_text(faults[i], faults[j], Ts, f"faults[{i}]")
        raise fail(owner, f"faults[{j}]", expected, found)


class _Fault:
    """One fault on this plant's grid, and its state in the run."""

    __slots__ = ("p", "k0", "k1", "joints", "active", "hold", "applied")

    def __init__(self, p: FaultParams, Ts: float, n: int):
        self.p = p
        self.k0, self.k1 = grid_window(p, Ts)
        self.joints = np.arange(n) if p.joint == -1 else np.array([p.joint])
        self.active = False
        self.hold = None
        self.applied = False

    def on(self, k: int) -> bool:
        return self.k0 <= k and (self.k1 is None or k < self.k1)


@dataclass(frozen=True)
class PackedFaults:
    """A fault list on one run's control grid, as the compiled loops read it (``FaultyPlant.pack``).

    ints (nf, 4) int64: per fault, in the list's order, its kind's code (``FAULT_CODES``), first
    period k0, end period k1 (exclusive; ``NO_END``: none) and joint (-1: every joint). values (nf,):
    the fault's value in its kind's unit. noise (N + 1, n) [rad]: the noise bursts' draws, row c for
    the c-th encoder reading (0: the one the estimator is reset with, k + 1: period k's), zero where
    no burst is active (at most one burst per joint and reading: overlaps are refused); (0, n) without
    a burst. pay_k (np,) int64: the periods k0 > 0 of the mid-run payload changes, in increasing
    order (one at k0 = 0 is the reset's); pay_p (np, len p), pay_e (np, len e): the plant's packed
    robot vector and its kernels' extra vector with that payload, swapped in by the loop before it
    advances period pay_k."""

    ints: np.ndarray
    values: np.ndarray
    noise: np.ndarray
    pay_k: np.ndarray
    pay_p: np.ndarray
    pay_e: np.ndarray

    @classmethod
    def none(cls, n: int, p: np.ndarray, e: np.ndarray) -> "PackedFaults":
        """No fault, for a plant of n joints and packed vectors p, e."""
        return cls(np.zeros((0, 4), np.int64), np.zeros(0), np.zeros((0, n)), np.zeros(0, np.int64),
                   np.zeros((0, p.size)), np.zeros((0, e.size)))

    def arrays(self) -> tuple:
        return self.ints, self.values, self.noise, self.pay_k, self.pay_p, self.pay_e


class FaultyPlant:
    """``inner`` (any pkmlab plant) with ``faults`` (FaultParams, or mappings of their fields)
    applied at the plant's time; noise bursts drawn from ``seed`` (kept as ``fault_seed``). See the
    module's docstring.

    Everything the wrapper does not define is the inner plant's (``__getattr__``): Ts, n_joints,
    torque_limit, t, rng, robot, actuator, encoder, status, ... ``saturated`` also counts the
    commands that reached the limit while a fault changed them."""

    def __init__(self, inner, faults=(), seed: int = 0):
        self.inner = inner
        self.faults = as_faults(faults)
        check_int(self, "seed", seed, 0)
        self.fault_seed = seed  # (``seed`` stays the inner plant's: its encoders' noise)
        n = int(inner.n_joints)
        for f in self.faults:
            if f.kind not in ("payload", "delay_spike") and not f.joint < n:
                raise fail(f, "joint", f"a joint index in [0, {n - 1}] or -1 (every joint) for this "
                           f"{n}-joint plant", f.joint)
            if f.kind == "payload" and not callable(getattr(inner, "set_payload", None)):
                raise fail(self, "faults", "a plant with set_payload() and payload_kg for a payload fault",
                           Found(f"a {type(inner).__name__}"))
        Ts = float(inner.Ts)
        check_overlaps(self.faults, Ts, self)
        act = getattr(inner, "actuator", None)
        self._d = int(getattr(act, "delay_samples", 0) or 0)
        all_ = [_Fault(f, Ts, n) for f in self.faults]
        self._all = all_
        self._enc = [f for f in all_ if f.p.kind in ENCODER_FAULTS]
        self._stale = any(f.p.kind == "encoder_stale" for f in self._enc)
        self._act = [f for f in all_ if f.p.kind in ACTUATOR_FAULTS]
        self._pay = [f for f in all_ if f.p.kind == "payload"]
        self._payload0 = inner.payload_kg if self._pay else None
        self._out = np.empty(n)
        self._last = np.empty(n)
        self._hist = np.empty((MAX_DELAY_SPIKE + 1, n))
        self._hold = np.zeros(n)
        self._reset_state()
        self._after_reset()

    # -- delegation ---------------------------------------------------------
    def __getattr__(self, name):
        if name == "inner" or name.startswith("__"):
            raise AttributeError(name)
        return getattr(self.inner, name)

    @property
    def saturated(self) -> bool:
        return bool(self.inner.saturated) or self._sat

    @property
    def n_steps(self) -> int:
        """Control periods stepped since reset."""
        return self._k

    def true_state(self):
        return self.inner.true_state()

    # -- reset --------------------------------------------------------------
    def _reset_state(self):
        self._k = 0
        self._sat = False
        self._have_last = False
        self._pending: list[tuple[int, dict]] = []
        self.events: list[dict] = []
        self._rng = np.random.default_rng(self.fault_seed)
        for f in self._enc + self._act + self._pay:
            f.active, f.hold, f.applied = False, None, False

    def _before_reset(self):
        self._reset_state()
        if self._pay:
            if self.inner.payload_kg != self._payload0:
                self.inner.set_payload(self._payload0)
            for f in self._pay:
                if f.k0 == 0:
                    self._apply_payload(f, 0)

    def _after_reset(self):
        self._hold[:] = self.inner.true_state().tau

    def reset(self, q0, qd0=None) -> None:
        self._before_reset()
        self.inner.reset(q0, qd0)
        self._after_reset()

    def reset_cartesian(self, x0, xd0=None) -> None:
        """The Delta-family plants' Cartesian reset, with the faults' state reset as ``reset``."""
        self._before_reset()
        self.inner.reset_cartesian(x0, xd0)
        self._after_reset()

    # -- events -------------------------------------------------------------
    def _event(self, f: _Fault, k: int, what: str) -> dict:
        return {"time_s": k * float(self.inner.Ts), "fault": f.p.kind, "joint": int(f.p.joint), "what": what,
                "value": f.p.value}

    def _apply_payload(self, f: _Fault, k: int):
        self.inner.set_payload(f.p.value)
        f.applied = f.active = True
        self.events.append(self._event(f, k, "started"))

    # -- I/O ----------------------------------------------------------------
    def measure(self) -> np.ndarray:
        q = self.inner.measure()
        if not self._enc:
            return q
        k = self._k
        any_on = False
        for f in self._enc:
            on = f.on(k)
            if on != f.active:
                f.active = on
                self.events.append(self._event(f, k, "started" if on else "ended"))
                if on and f.p.kind == "encoder_stale":
                    f.hold = (self._last if self._have_last else q)[f.joints].copy()
            any_on = any_on or on
        if self._stale:
            self._last[:] = q
            self._have_last = True
        if not any_on:
            return q
        out = self._out
        out[:] = q
        for f in self._enc:
            if f.active and f.p.kind == "encoder_stale":
                out[f.joints] = f.hold
        for f in self._enc:
            if f.active and f.p.kind == "encoder_spike":
                out[f.joints] += f.p.value
            elif f.active and f.p.kind == "encoder_noise":
                out[f.joints] += self._rng.normal(0.0, f.p.value, f.joints.size)
        return out

    def step(self, u) -> int:
        k = self._k
        if self._act:
            u = self._command(u, k)
        if self._pay:
            for f in self._pay:
                if not f.applied and f.k0 <= k:
                    self._apply_payload(f, k)
        st = self.inner.step(u)
        self._k = k + 1
        return st

    def _command(self, u, k: int):
        """The command the inner plant receives in period k (see the module's docstring)."""
        u = np.asarray(u, dtype=float)
        hist = self._hist
        hist[k % hist.shape[0]] = u
        j = k + self._d  # the period this command reaches the motor
        any_on = False
        for f in self._act:
            on = f.on(j)
            if on != f.active:
                f.active = on
                self._pending.append((j, self._event(f, j, "started" if on else "ended")))
            any_on = any_on or on
        if self._pending:
            keep = []
            for jj, ev in self._pending:
                if jj <= k:
                    self.events.append(ev)
                else:
                    keep.append((jj, ev))
            self._pending = keep
        if not any_on:
            return u
        D = max((f.p.value for f in self._act if f.active and f.p.kind == "delay_spike"), default=0)
        if D == 0:
            v = u.copy()
        elif k - D >= 0:
            v = hist[(k - D) % hist.shape[0]].copy()
        else:
            v = self._hold.copy()
        lim = float(self.inner.torque_limit)
        if np.any(np.abs(u) >= lim):
            self._sat = True
        for f in self._act:
            if f.active and f.p.kind == "actuator_gain":
                v[f.joints] = f.p.value * np.clip(v[f.joints], -lim, lim)
        return v

    # -- the compiled loops ---------------------------------------------------
    def pack(self, N: int, kernel_plant, vectors) -> PackedFaults:
        """The faults of a run of N periods as the compiled loops read them (``PackedFaults``), after
        ``reset``. ``kernel_plant``: the plant the loop integrates (the inner plant, or the rigid
        plant inside an elastic plant of rigid setting); ``vectors(plant)``: its (p, e), the packed
        vectors the loop's kernels read, which a payload change replaces (computed on a copy of the
        plant: the plant itself is not touched)."""
        n = int(self.inner.n_joints)
        p0, e0 = vectors(kernel_plant)
        ints = np.array([[FAULT_CODES[f.p.kind], f.k0, NO_END if f.k1 is None else f.k1, f.p.joint]
                         for f in self._all], dtype=np.int64).reshape(-1, 4)
        values = np.array([float(f.p.value) for f in self._all])
        noise = np.zeros((0, n))
        bursts = [f for f in self._enc if f.p.kind == "encoder_noise"]
        if bursts:
            # measure() is called once to reset the estimator (at k = 0), then once per period: reading c
            # is at period max(c - 1, 0); it draws, for each active burst in the list's order, one value
            # per joint. One vectorised draw in that order (row-major over the active (reading, column)
            # pairs) gives the same numbers: rng.normal draws loc + scale x a standard normal per element.
            kc = np.maximum(np.arange(N + 1) - 1, 0)
            on, scale, joint = [], [], []
            for f in bursts:
                a = (kc >= f.k0) & (True if f.k1 is None else kc < f.k1)
                for j in f.joints:
                    on.append(a)
                    scale.append(float(f.p.value))
                    joint.append(int(j))
            M = np.stack(on, axis=1)
            Z = np.zeros(M.shape)
            Z[M] = np.random.default_rng(self.fault_seed).normal(0.0, np.broadcast_to(np.array(scale), M.shape)[M])
            noise = np.zeros((N + 1, n))
            for col, j in enumerate(joint):
                noise[M[:, col], j] = Z[M[:, col], col]
        later = sorted((f for f in self._pay if f.k0 > 0), key=lambda f: f.k0)
        pay_p, pay_e = np.zeros((len(later), p0.size)), np.zeros((len(later), e0.size))
        if later:
            import copy

            twin = copy.deepcopy(kernel_plant)
            for i, f in enumerate(later):
                twin.set_payload(f.p.value)
                p, e = vectors(twin)
                pay_p[i], pay_e[i] = p, e
        pay_k = np.array([f.k0 for f in later], dtype=np.int64)
        return PackedFaults(ints, values, noise, pay_k, pay_p, pay_e)

    def finish_compiled(self, n_steps: int, n_stepped: int, saturated: bool) -> None:
        """After a compiled run of ``n_steps`` periods that stepped the plant ``n_stepped`` times
        (n_steps - 1, or n_steps when the plant failed in the last step): ``events`` as the Python
        loop records them (``measure`` at reset and in every period, ``step`` in every stepped period:
        an encoder fault's events in the period they name; an actuator fault's change is seen d =
        delay_samples periods ahead, at period max(k0, d), and recorded in the period it names; a
        payload change when applied), the periods stepped, the commands a fault changed at the limit
        (``saturated``), and the inner plant's payload the last one applied (as ``step`` leaves it)."""
        keyed = []  # ((the period it is recorded in, measure 0 / command 1 / payload 2, list index), event)
        last_read = n_steps - 1
        last_step = n_stepped - 1
        for i, f in enumerate(self._all):
            kind = f.p.kind
            if kind in ENCODER_FAULTS:
                if f.k0 <= max(last_read, 0):
                    keyed.append(((f.k0, 0, i), self._event(f, f.k0, "started")))
                    if f.k1 is not None and f.k1 <= last_read:
                        keyed.append(((f.k1, 0, i), self._event(f, f.k1, "ended")))
            elif kind in ACTUATOR_FAULTS:
                js = max(f.k0, self._d)
                if (f.k1 is None or js < f.k1) and js <= last_step:
                    keyed.append(((js, 1, i), self._event(f, js, "started")))
                    if f.k1 is not None and f.k1 <= last_step:
                        keyed.append(((f.k1, 1, i), self._event(f, f.k1, "ended")))
            elif f.k0 == 0 or f.k0 <= last_step:  # payload: the reset's (k0 = 0, first), or applied in step k0
                keyed.append(((f.k0 if f.k0 else -1, 2, i), self._event(f, f.k0, "started")))
        keyed.sort(key=lambda t: t[0])
        self.events = [ev for _, ev in keyed]
        self._k = int(n_stepped)
        self._sat = bool(saturated)
        self._pending = []
        applied = [f for f in self._pay if 0 < f.k0 <= last_step]
        for f in self._pay:
            f.active = f.applied = f.k0 == 0 or f.k0 <= last_step
        if applied:
            self.inner.set_payload(max(applied, key=lambda f: f.k0).p.value)


__all__ = ["FaultParams", "FaultyPlant", "PackedFaults", "FAULT_CODES", "FAULT_KINDS", "NO_END", "MAX_DELAY_SPIKE", "as_faults", "check_overlaps", "grid_window",
           "overlap"]
