"""The injected faults of plant/faults.py in the compiled loops: what ``FaultyPlant.measure`` does to
a reading and ``FaultyPlant._command`` to a command, on the packed faults (``PackedFaults``: ints
(nf, 4) = kind code, first period k0, end period k1 (exclusive), joint (-1: all); values (nf,); the
noise draws (N + 1, n)), bit for bit. The loops keep the state these need (the last reading, the
frozen readings, the command history) and swap the payload's packed vectors themselves."""

from __future__ import annotations

from numba import njit

from .faults import FAULT_CODES, MAX_DELAY_SPIKE

F_SPIKE = FAULT_CODES["encoder_spike"]
F_STALE = FAULT_CODES["encoder_stale"]
F_NOISE = FAULT_CODES["encoder_noise"]
F_GAIN = FAULT_CODES["actuator_gain"]
F_PAYLOAD = FAULT_CODES["payload"]
F_DELAY = FAULT_CODES["delay_spike"]
HISTORY = MAX_DELAY_SPIKE + 1
"""[periods] the command history a delay spike reads back (the rows of ``fault_command``'s hist)."""


@njit(cache=True, _nrt=False)
def fault_kinds(fi):
    """(any encoder fault, any actuator fault) among the packed faults ``fi``."""
    enc = False
    act = False
    for i in range(fi.shape[0]):
        kind = fi[i, 0]
        if kind == F_SPIKE or kind == F_STALE or kind == F_NOISE:
            enc = True
        elif kind == F_GAIN or kind == F_DELAY:
            act = True
    return enc, act


@njit(cache=True, _nrt=False)
def fault_reading(fi, fv, fz, c, k, q, last, hold, was_on):
    """The encoder faults on the reading q (n,) [rad] of period k, the c-th reading of the run (0: the
    estimator's reset reading, at k = 0; k + 1: period k's), in place, as ``FaultyPlant.measure``: a
    lost encoder's reading frozen at the last reading before its first period (``last``, the previous
    raw reading, kept here; the reading itself at c = 0), then the spikes (+ value) and the noise
    bursts (+ fz[c]) in the list's order. hold (nf, n): the frozen readings, was_on (nf,): whether
    each fault was active at the previous reading; both updated."""
    n = q.shape[0]
    any_on = False
    stale = False
    for i in range(fi.shape[0]):
        kind = fi[i, 0]
        if kind != F_SPIKE and kind != F_STALE and kind != F_NOISE:
            continue
        on = fi[i, 1] <= k and k < fi[i, 2]
        if kind == F_STALE:
            stale = True
            if on and not was_on[i]:
                j0, j1 = (0, n) if fi[i, 3] < 0 else (fi[i, 3], fi[i, 3] + 1)
                for j in range(j0, j1):
                    hold[i, j] = last[j] if c > 0 else q[j]
            was_on[i] = on
        any_on = any_on or on
    if stale:
        for j in range(n):
            last[j] = q[j]
    if not any_on:
        return
    for i in range(fi.shape[0]):
        if fi[i, 0] == F_STALE and fi[i, 1] <= k and k < fi[i, 2]:
            j0, j1 = (0, n) if fi[i, 3] < 0 else (fi[i, 3], fi[i, 3] + 1)
            for j in range(j0, j1):
                q[j] = hold[i, j]
    for i in range(fi.shape[0]):
        kind = fi[i, 0]
        if (kind == F_SPIKE or kind == F_NOISE) and fi[i, 1] <= k and k < fi[i, 2]:
            j0, j1 = (0, n) if fi[i, 3] < 0 else (fi[i, 3], fi[i, 3] + 1)
            for j in range(j0, j1):
                if kind == F_SPIKE:
                    q[j] += fv[i]
                else:
                    q[j] += fz[c, j]


@njit(cache=True, _nrt=False)
def fault_command(fi, fv, k, d, lim, u, hist, hold0, v):
    """The command v (n,) [N.m] the drives receive in period k for the supervised command u, as
    ``FaultyPlant._command``: the actuator faults active in period k + d (d: the drives' delay, the
    period this command reaches the motors), the delay spike first (the command of ``value`` periods
    before, hold0 before the first: the drives' holding torque at reset), then the gains (value x the
    command clipped to +-lim). hist (HISTORY, n): the commands, row k % HISTORY, updated. Returns
    whether a fault changed this command while u reached the limit (``FaultyPlant.saturated``)."""
    n = u.shape[0]
    H = hist.shape[0]
    r = k % H
    for j in range(n):
        hist[r, j] = u[j]
    kd = k + d
    any_on = False
    D = 0
    for i in range(fi.shape[0]):
        kind = fi[i, 0]
        if (kind == F_GAIN or kind == F_DELAY) and fi[i, 1] <= kd and kd < fi[i, 2]:
            any_on = True
            if kind == F_DELAY:
                D = max(D, int(fv[i]))
    if not any_on:
        for j in range(n):
            v[j] = u[j]
        return False
    if D == 0:
        for j in range(n):
            v[j] = u[j]
    elif k - D >= 0:
        r = (k - D) % H
        for j in range(n):
            v[j] = hist[r, j]
    else:
        for j in range(n):
            v[j] = hold0[j]
    sat = False
    for j in range(n):
        if abs(u[j]) >= lim:
            sat = True
    for i in range(fi.shape[0]):
        if fi[i, 0] == F_GAIN and fi[i, 1] <= kd and kd < fi[i, 2]:
            j0, j1 = (0, n) if fi[i, 3] < 0 else (fi[i, 3], fi[i, 3] + 1)
            for j in range(j0, j1):
                x = v[j]
                if x > lim:  # np.clip's: a NaN stays NaN
                    x = lim
                elif x < -lim:
                    x = -lim
                v[j] = fv[i] * x
    return sat


__all__ = ["F_DELAY", "F_GAIN", "F_NOISE", "F_PAYLOAD", "F_SPIKE", "F_STALE", "HISTORY", "fault_command", "fault_kinds",
           "fault_reading"]
